"""agents/dagger.py and agents/features.py: labels, mixing, the ego-frame input, train.py."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import autopark_env  # noqa: F401
from agents.dagger import (
    DaggerData,
    PedalShadow,
    action_targets,
    beta_schedule,
    dagger_env_config,
    train_dagger,
    widen_policy_weights,
)
from agents.features import (
    EGO_FRAME_START,
    EgoFrameFeatures,
    ego_ray_distances,
    goal_ray_distances,
    set_feature_statistics,
)
from agents.imitation import _rl_obs, build_bc_model, fit_policy
from agents.training import load_model, make_vec_env

ROOT = Path(__file__).resolve().parents[1]
ENV_ID = "autopark/ParallelParking-v0"
BASE = {"start": "near", "perception": "ground_truth"}

pytestmark = pytest.mark.usefixtures("one_torch_thread")


class CountingOracle:
    """A pedal oracle whose k-th answer of an episode is known: creep with steering k/100."""

    env_overrides = {"action_mode": "pedals"}

    def __init__(self):
        self.k = 0
        self.resets = 0

    def reset(self, seed=None):
        self.k = 0
        self.resets += 1

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        assert "lidar" in observation  # the oracle sees the scan (the expert needs it)
        action = np.array([0.0, 0.0, 1.0, min(self.k / 100.0, 1.0)], dtype=np.float32)
        self.k += 1
        return action, state


def _clone_model(seed=0):
    vec = make_vec_env(ENV_ID, BASE, 1, seed, None)
    model = build_bc_model(
        "sac-her",
        vec,
        {"net_arch": [32, 32], "features_extractor_class": EgoFrameFeatures},
        seed=seed,
    )
    return model, vec


def test_action_targets_scale_pedals_as_sb3_does():
    space = gym.spaces.Box(
        np.array([0, 0, -1, -1], np.float32), np.array([220, 70, 1, 1], np.float32)
    )
    t = action_targets(np.array([[0, 70, -1, 1], [110, 35, 0, 0], [500, -5, 1, -1]]), space)
    np.testing.assert_allclose(t, [[-1, 1, -1, 1], [0, 0, 0, 0], [1, -1, 1, -1]], atol=1e-6)
    with pytest.raises(ValueError, match=r"shape \(N, 4\)"):
        action_targets(np.zeros((3, 2)), space)
    with pytest.raises(ValueError, match="action_mode must be one of"):
        dagger_env_config(BASE, "throttle")


def test_pedal_mode_rounds_record_the_oracles_pedals():
    vec = make_vec_env(ENV_ID, {**BASE, "action_mode": "pedals"}, 1, 0, None)
    model = build_bc_model(
        "sac-her",
        vec,
        {"net_arch": [16], "features_extractor_class": EgoFrameFeatures},
        seed=0,
    )
    env = gym.make(ENV_ID, config=dagger_env_config(BASE, "pedals"), max_episode_steps=15)
    data, history = train_dagger(
        model, CountingOracle(), env, rounds=2, episodes_per_round=1, seeds=[7, 8], epochs=1
    )
    _, labels, ids = data.arrays()
    k = np.arange((ids == 0).sum())
    # accelerator 0 -> -1, brake 0 -> -1, gear +1 -> +1, steering k / 100 as is.
    np.testing.assert_allclose(labels[ids == 0][:, :3], [[-1, -1, 1]] * len(k), atol=1e-6)
    np.testing.assert_allclose(labels[ids == 0][:, 3], k / 100.0, atol=1e-6)
    assert history[1].clone_step_fraction > 0.0
    env.close()
    vec.close()


@pytest.mark.parametrize("origin", ["goal", "ego"])
def test_rays_agree_with_shapely(origin):
    shapely = pytest.importorskip("shapely.geometry")
    env = gym.make(ENV_ID, config=BASE)
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        o = obs["observation"]
        if origin == "goal":
            rays = goal_ray_distances(torch.as_tensor(o[None]), 8).numpy()[0]
            gx, gy, gc, gs = (float(v) for v in o[8:12])
        else:
            rays = ego_ray_distances(torch.as_tensor(o[None]), 8).numpy()[0]
            gx, gy, gc, gs = 0.0, 0.0, 1.0, 0.0  # the rear axle, in its own frame
        heading = np.arctan2(gs, gc)
        polys = []
        for r in o[12:].reshape(-1, 7):
            if r[6] < 0.5:
                continue
            u, v = np.array([r[2], r[3]]), np.array([-r[3], r[2]])
            corners = [
                np.array([r[0], r[1]]) + a * r[4] / 2 * u + b * r[5] / 2 * v
                for a, b in ((1, 1), (1, -1), (-1, -1), (-1, 1))
            ]
            polys.append(shapely.Polygon(corners))
        start = shapely.Point(gx, gy)
        for k in range(8):
            a = heading + 2 * np.pi * k / 8
            ray = shapely.LineString([(gx, gy), (gx + np.cos(a), gy + np.sin(a))])
            hits = [start.distance(ray.intersection(p)) for p in polys if ray.intersects(p)]
            assert rays[k] == pytest.approx(min(hits, default=1.0), abs=1e-5)
        assert rays.min() < 0.5  # something bounds the slot, and the car's surroundings
    env.close()


def test_a_widened_policy_acts_as_its_source_until_a_fit_moves_it():
    vec = make_vec_env(ENV_ID, BASE, 1, 0, None)
    env = gym.make(ENV_ID, config=BASE)

    def build(seed, **features):
        kwargs = {"net_arch": [32, 32], "features_extractor_class": EgoFrameFeatures}
        kwargs["features_extractor_kwargs"] = {"rectangles": 0, **features}
        return build_bc_model("sac-her", vec, kwargs, seed=seed)

    observations = [env.reset(seed=s)[0] for s in range(6)]
    rows = np.stack([o["observation"] for o in observations])
    narrow = build(0, goal_rays=4)
    varied = rows.copy()
    varied[:, 7] = np.linspace(-0.5, 0.3, len(rows))  # the car's acceleration
    set_feature_statistics(narrow, varied)
    wide = build(1, goal_rays=4, ego_rays=8)
    widen_policy_weights(wide, narrow, rows)
    assert wide.actor.features_extractor.blocks[-1] == ("ego_rays", 8)
    for o in observations:
        np.testing.assert_allclose(
            wide.predict(o, deterministic=True)[0],
            narrow.predict(o, deterministic=True)[0],
            atol=1e-6,
        )
    tensors, _ = wide.policy.obs_to_tensor(observations[0])
    action = torch.full((1, 2), 0.3)
    with torch.no_grad():
        for q_wide, q_narrow in zip(
            wide.critic(tensors, action), narrow.critic(tensors, action), strict=True
        ):
            np.testing.assert_allclose(q_wide.numpy(), q_narrow.numpy(), atol=1e-6)
    # The old features keep their statistics; the new ones get those of the rows.
    extractor = wide.actor.features_extractor
    np.testing.assert_allclose(extractor.mean[:-8], narrow.actor.features_extractor.mean)
    rays = ego_ray_distances(torch.as_tensor(rows), 8).double().mean(dim=0).float()
    np.testing.assert_allclose(extractor.mean[-8:], rays, atol=1e-6)
    # The new inputs start with zero weights, and a fit moves them.
    first = wide.actor.latent_pi[0].weight
    old_dim = narrow.actor.features_extractor.features_dim
    assert float(first[:, old_dim:].detach().abs().max()) == 0.0
    obs_dict = {k: np.stack([o[k] for o in observations]) for k in observations[0]}
    targets = np.tile([[0.5, -0.5]], (len(rows), 1)).astype(np.float32)
    fit_policy(wide, obs_dict, targets, np.arange(len(rows)), epochs=2, batch_size=4)
    assert float(wide.actor.latent_pi[0].weight[:, old_dim:].detach().abs().max()) > 0.0
    # The acceleration turned off: the clone acts as before where the car's acceleration
    # is 0 (a standing start), and no longer follows it elsewhere.
    blind = build(4, goal_rays=4, ego_rays=8, acceleration=False)
    widen_policy_weights(blind, narrow, rows)
    np.testing.assert_array_equal(  # the acceleration's kept: 0 reads as it read before
        blind.actor.features_extractor.mean[:4], narrow.actor.features_extractor.mean[:4]
    )
    standing = {k: v.copy() for k, v in observations[0].items()}
    standing["observation"][7] = 0.0
    np.testing.assert_allclose(
        blind.predict(standing, deterministic=True)[0],
        narrow.predict(standing, deterministic=True)[0],
        atol=1e-5,
    )
    braking = {k: v.copy() for k, v in standing.items()}
    braking["observation"][7] = -0.8
    assert not np.allclose(
        narrow.predict(braking, deterministic=True)[0],
        narrow.predict(standing, deterministic=True)[0],
    )
    np.testing.assert_array_equal(
        blind.predict(braking, deterministic=True)[0],
        blind.predict(standing, deterministic=True)[0],
    )
    # What cannot be widened: other features, the same ones, the acceleration turned back
    # on, another network.
    with pytest.raises(ValueError, match="strict prefix"):
        widen_policy_weights(build(5, goal_rays=4, ego_rays=8), blind, rows)
    with pytest.raises(ValueError, match="strict prefix"):
        widen_policy_weights(build(2, rectangles=2, ego_rays=8), narrow, rows)
    with pytest.raises(ValueError, match="strict prefix"):
        widen_policy_weights(build(2, goal_rays=4), narrow, rows)
    other = build_bc_model(
        "sac-her",
        vec,
        {
            "net_arch": [16],
            "features_extractor_class": EgoFrameFeatures,
            "features_extractor_kwargs": {"rectangles": 0, "goal_rays": 4, "ego_rays": 8},
        },
        seed=3,
    )
    with pytest.raises(ValueError, match="net_arch"):
        widen_policy_weights(other, narrow, rows)
    env.close()
    vec.close()


def test_beta_schedule():
    assert beta_schedule(6) == [1.0, 0.5, 0.25, 0.125, 0.0, 0.0]
    assert beta_schedule(3, decay=0.0) == [1.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="rounds must be >= 1"):
        beta_schedule(0)
    with pytest.raises(ValueError, match="decay"):
        beta_schedule(3, decay=1.0)


def test_pedal_shadow_labels_make_an_acceleration_car_follow_the_pedal_car():
    """Drive a pedal car and an acceleration car side by side from the same state: the
    acceleration car, acting on the shadow's labels computed from its own state, keeps the
    pedal car's speed through creep, throttle, braking to a stop, a gear change, reverse."""
    sequence = (
        [[0, 0, 1, 0.3]] * 10
        + [[170, 0, 1, 0.3]] * 10
        + [[0, 45, 1, -0.2]] * 8
        + [[0, 70, 1, 0]] * 10
        + [[0, 0, -1, -0.5]] * 15
        + [[150, 0, -1, 0.5]] * 5
        + [[0, 60, -1, 0]] * 10
    )
    pedal_env = gym.make(ENV_ID, config={**BASE, "action_mode": "pedals"})
    accel_env = gym.make(ENV_ID, config=BASE)
    shadow = PedalShadow(accel_env.unwrapped.config)
    layout = accel_env.unwrapped.layout
    pedal_env.reset(seed=5)
    obs, _ = accel_env.reset(seed=5)
    gaps, speeds = [], []
    for pedals in sequence:
        dec = layout.decode(obs)
        label = shadow.label(dec.speed, dec.acceleration, np.array(pedals, np.float32))
        assert label.shape == (2,) and accel_env.action_space.contains(label)
        assert label[1] == pytest.approx(pedals[3])  # steering is copied
        _, _, _, _, info_p = pedal_env.step(np.array(pedals, np.float32))
        obs, _, _, _, info_a = accel_env.step(label)
        gaps.append(abs(info_p["speed"] - info_a["speed"]))
        speeds.append(info_p["speed"])
    assert max(speeds) > 1.0 and min(speeds) < -0.3  # it did drive both ways
    # Within a few mm/s while driving; the acceleration car cannot stand dead still with
    # a lagged acceleration to cancel (module docstring of agents/imitation.py), so right
    # after the stop it wobbles by a few cm/s, under the 0.05 m/s of "stopped".
    assert np.median(gaps) < 0.02, np.median(gaps)
    assert max(gaps) < 0.1, max(gaps)
    assert max(gaps[31:38]) < 0.05  # the pedal car holds still here
    pedal_env.close()
    accel_env.close()


def test_ego_frame_features_ignore_the_world_frame_and_survive_a_reload(tmp_path):
    model, vec = _clone_model()
    env = gym.make(ENV_ID, config=BASE)
    obs, _ = env.reset(seed=4)
    rows = []
    for _ in range(30):
        rows.append(obs["observation"])
        obs, *_ = env.step(env.action_space.sample())
    assert set_feature_statistics(model, np.stack(rows)) == 3  # actor + 2 critics' copies
    extractor = model.actor.features_extractor
    assert float(extractor.std.min()) >= 0.0099 and float(extractor.mean.abs().sum()) > 0
    # Moving the whole scene (world-frame pose and goals) changes nothing the policy sees.
    moved = {k: v.copy() for k, v in obs.items()}
    moved["observation"][:2] += 3.0
    moved["achieved_goal"][:2] += 3.0
    moved["desired_goal"][:2] += 3.0
    a, _ = model.predict(obs, deterministic=True)
    b, _ = model.predict(moved, deterministic=True)
    np.testing.assert_array_equal(a, b)
    # ... and an ego-frame entry does change it.
    nudged = {k: v.copy() for k, v in obs.items()}
    nudged["observation"][EGO_FRAME_START + 4] += 0.5  # goal dx in the ego frame
    c, _ = model.predict(nudged, deterministic=True)
    assert not np.allclose(a, c)
    model.save(tmp_path / "m.zip")
    again = load_model(tmp_path / "m.zip")
    np.testing.assert_allclose(again.actor.features_extractor.mean, extractor.mean)
    np.testing.assert_allclose(again.predict(obs, deterministic=True)[0], a, atol=1e-6)
    env.close()
    vec.close()
    with pytest.raises(ValueError, match="shape"):
        set_feature_statistics(model, np.zeros(5))


def test_ego_frame_features_keep_the_nearest_rectangles_only():
    env = gym.make(ENV_ID, config=BASE)
    space = env.observation_space
    full = EgoFrameFeatures(space)
    four = EgoFrameFeatures(space, rectangles=4)
    assert full.features_dim == space["observation"].shape[0] - EGO_FRAME_START
    assert four.features_dim == 8 + 4 * 7
    obs, _ = env.reset(seed=2)
    batch = {k: torch.as_tensor(v[None]) for k, v in obs.items()}
    np.testing.assert_allclose(four(batch).numpy()[0], obs["observation"][4 : 12 + 28])
    with pytest.raises(ValueError, match="rectangles must lie in"):
        EgoFrameFeatures(space, rectangles=13)
    with pytest.raises(ValueError, match="Dict observation space"):
        EgoFrameFeatures(space["observation"])
    env.close()


def test_dagger_rounds_record_the_oracles_label_at_every_state_the_mixture_reaches():
    model, vec = _clone_model(seed=1)
    env = gym.make(ENV_ID, config=dagger_env_config(BASE), max_episode_steps=40)
    oracle = CountingOracle()
    data, history = train_dagger(
        model,
        oracle,
        env,
        rounds=3,
        episodes_per_round=2,
        seeds=range(100, 106),
        epochs=2,
        steering_noise=0.0,
        seed=0,
    )
    env.close()
    vec.close()
    assert oracle.resets == 6 and data.n_episodes == 6
    assert [h.beta for h in history] == [1.0, 0.5, 0.25]
    assert history[0].clone_step_fraction == 0.0
    # Per-step mixing: about half, then about three quarters, of the steps are the clone's.
    assert 0.3 < history[1].clone_step_fraction < 0.7
    assert 0.55 < history[2].clone_step_fraction < 0.95
    assert history[-1].dataset_steps == len(data) == sum(h.steps for h in history)
    _, labels, ids = data.arrays()
    for episode in range(6):
        rows = labels[ids == episode]
        k = np.arange(len(rows))
        # The k-th step of every episode carries the oracle's k-th answer, whoever drove:
        # its steering, and a creep from rest (positive, forward) as the acceleration.
        np.testing.assert_allclose(rows[:, 1], np.minimum(k / 100.0, 1.0), atol=1e-6)
        assert rows[0, 0] > 0.0
    assert np.isfinite([h.val_loss for h in history]).all()


def test_a_run_continues_from_saved_data_without_rerunning_its_rounds(tmp_path):
    model, vec = _clone_model(seed=2)
    env = gym.make(ENV_ID, config=dagger_env_config(BASE), max_episode_steps=20)
    seeds = list(range(200, 206))
    data, history = train_dagger(
        model, CountingOracle(), env, rounds=2, episodes_per_round=2, seeds=seeds, epochs=1
    )
    data.save(tmp_path / "data.npz")
    loaded = DaggerData.load(tmp_path / "data.npz")
    assert len(loaded) == len(data) and loaded.n_rounds == 2 and loaded.n_episodes == 4
    oracle = CountingOracle()
    more, history = train_dagger(
        model, oracle, env, rounds=3, episodes_per_round=2, seeds=seeds, epochs=1, data=loaded
    )
    assert [h.round for h in history] == [2] and oracle.resets == 2  # round 2 only
    assert history[0].beta == 0.25 and len(more) == len(data) + history[0].steps
    assert sorted(set(more.rounds)) == [0, 1, 2]
    env.close()
    vec.close()
    np.savez(tmp_path / "bad.npz", labels=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="not a DAgger data file"):
        DaggerData.load(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="no such DAgger data file"):
        DaggerData.load(tmp_path / "missing.npz")


def test_a_round_without_a_clone_must_be_the_oracles():
    from agents.dagger import dagger_rollout

    env = gym.make(ENV_ID, config=dagger_env_config(BASE), max_episode_steps=5)
    with pytest.raises(ValueError, match="beta = 1"):
        dagger_rollout(
            env, CountingOracle(), None, 0, 0.5, np.random.default_rng(0), DaggerData(), 0
        )
    env.close()


def test_train_py_dagger_with_the_expert_writes_a_clone_model(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "train.py"),
            "--algo",
            "dagger",
            "--env",
            ENV_ID,
            "--runs-dir",
            str(tmp_path),
            "--run-name",
            "run",
            "--config",
            "labeller=expert",
            "--config",
            "rounds=2",
            "--config",
            "episodes_per_round=1",
            "--config",
            "epochs=1",
            "--config",
            "policy_kwargs={'net_arch': [16]}",
            "--config",
            "select_episodes=2",
            "--max-episode-steps",
            "15",
            "--eval-episodes",
            "1",
            "--eval-max-episode-steps",
            "10",
            "--no-progress",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = tmp_path / "run"
    for name in ("model.zip", "round_0.zip", "round_1.zip", "dagger.csv", "data.npz", "eval.json"):
        assert (run / name).is_file(), name
    chosen = (run / "select.csv").read_text().strip().splitlines()
    assert len(chosen) == 3 and chosen[0].startswith("file,round,success_rate")
    best = chosen[1].split(",")[0]
    assert (run / "model.zip").read_bytes() == (run / best).read_bytes()
    rows = (run / "dagger.csv").read_text().strip().splitlines()
    assert len(rows) == 3 and rows[0].startswith("round,beta")
    from agents.registry import make_agent

    env = gym.make(ENV_ID, config=BASE)
    agent = make_agent(
        "dagger",
        action_space=env.action_space,
        observation_space=env.observation_space,
        model=run / "model.zip",
    )
    assert agent.env_overrides == {"action_mode": "acceleration"}
    obs, _ = env.reset(seed=3)
    action, _ = agent.predict(obs, deterministic=True)
    assert env.action_space.contains(np.asarray(action, dtype=np.float32))
    env.close()
    # Continue from round 0's model and rows: round 1 only, round 0 kept as a candidate.
    again = [a.replace("run", "again") if a == "run" else a for a in proc.args] + [
        "--config",
        f"init_data={run / 'data.npz'}",
        "--config",
        "init_rounds=1",
        "--config",
        f"init_model={run / 'round_0.zip'}",
    ]
    proc = subprocess.run(again, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    cont = tmp_path / "again"
    assert (cont / "round_0.zip").read_bytes() == (run / "round_0.zip").read_bytes()
    rows = (cont / "dagger.csv").read_text().strip().splitlines()
    assert len(rows) == 2 and rows[1].startswith("1,")
    assert len((cont / "select.csv").read_text().strip().splitlines()) == 3
    # A refit of round 0's rows, fine-tuning round 0's model, scored after each epoch.
    from agents.dagger import main as dagger_main

    out = tmp_path / "refit"
    args = ["refit", str(run), "--rounds", "1", "--out", str(out), "--epochs", "2"]
    args += ["--episodes", "1", "--max-episode-steps", "10", "--from", str(run / "round_0.zip")]
    assert dagger_main(args) == 0
    rows = (out / "refit.csv").read_text().strip().splitlines()
    assert rows[0].startswith("file,epoch,val_mse,success_rate") and len(rows) == 3
    assert load_model(out / "epoch_2.zip") is not None
    with pytest.raises(SystemExit):
        dagger_main(["refit", str(run), "--rounds", "5", "--out", str(out)])  # 2 rounds held
    # From scratch with other features (the rows hold whole observations), scored every 2.
    other = "{'net_arch': [16], 'features_extractor_kwargs': {'rectangles': 0, 'goal_rays': 4}}"
    args = ["refit", str(run), "--rounds", "2", "--out", str(tmp_path / "rays"), "--epochs", "3"]
    args += ["--episodes", "1", "--max-episode-steps", "10", "--eval-every", "2"]
    assert dagger_main([*args, "--policy-kwargs", other]) == 0
    rows = (tmp_path / "rays" / "refit.csv").read_text().strip().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["epoch_2.zip", "epoch_3.zip"]
    assert not (tmp_path / "rays" / "epoch_1.zip").exists()
    extractor = load_model(tmp_path / "rays" / "epoch_3.zip").policy.actor.features_extractor
    assert extractor.goal_rays == 4 and extractor.end == 12
    # Round 0's model widened to read ego rays too, then fine-tuned.
    wider = "{'net_arch': [16], 'features_extractor_kwargs': {'ego_rays': 4}}"
    args = ["refit", str(run), "--rounds", "2", "--out", str(tmp_path / "wide"), "--epochs", "1"]
    args += ["--episodes", "1", "--max-episode-steps", "10", "--from", str(run / "round_0.zip")]
    assert dagger_main([*args, "--policy-kwargs", wider]) == 0
    extractor = load_model(tmp_path / "wide" / "epoch_1.zip").policy.actor.features_extractor
    assert extractor.ego_rays == 4 and extractor.blocks[-1] == ("ego_rays", 4)
    for bad in (
        ["--policy-kwargs", "[16]"],
        ["--policy-kwargs", other],  # the goal rays replace the rectangles: not a prefix
        ["--policy-kwargs", wider, "--from", str(tmp_path / "x.zip")],
    ):
        with pytest.raises(SystemExit):
            dagger_main([*args, *bad])
    # The curve of a run and its continuation: rounds 0-1, then the continuation's 1.
    from agents.dagger import read_rounds

    assert [r.round for r in read_rounds(run) + read_rounds(cont)] == [0, 1, 1]
    assert dagger_main(["curve", str(run), str(cont), "--out", str(tmp_path / "c.png")]) == 0
    assert (tmp_path / "c.png").stat().st_size > 1000
    with pytest.raises(SystemExit):
        dagger_main(["curve", str(tmp_path / "refit"), "--out", str(tmp_path / "d.png")])


def test_recorded_observations_drop_the_scan_block():
    env = gym.make(ENV_ID, config=dagger_env_config(BASE))
    plain = gym.make(ENV_ID, config=BASE)
    obs, _ = env.reset(seed=9)
    ref, _ = plain.reset(seed=9)
    rl = _rl_obs(obs, env.unwrapped.layout)
    assert set(rl) == {"observation", "achieved_goal", "desired_goal"}
    np.testing.assert_allclose(rl["observation"], ref["observation"], atol=1e-6)
    env.close()
    plain.close()


def test_gear_changes_are_taught_early_within_the_episode_and_window():
    from agents.dagger import anticipate_gear_changes

    # Two episodes; in the first, drive -> reverse at step 4 and reverse -> drive at step 7;
    # the second starts with a change at its second step (the look-back must not cross
    # into the first episode).
    engaged = np.array([1, 1, 1, 1, 1, -1, -1, -1, 1, 1, 1, -1], dtype=np.float32)
    wanted = np.array([1, 1, 1, 1, -1, -1, -1, 1, 1, 1, -1, -1], dtype=np.float32)
    ids = np.array([0] * 9 + [1] * 3)
    labels = np.zeros((12, 4), dtype=np.float32)
    labels[:, 2] = wanted
    labels[:, 0] = np.arange(12)
    out = anticipate_gear_changes(labels, engaged, ids, steps=2)
    assert out[:, 2].tolist() == [1, 1, -1, -1, -1, 1, 1, 1, 1, -1, -1, -1]
    np.testing.assert_array_equal(out[:, [0, 1, 3]], labels[:, [0, 1, 3]])
    np.testing.assert_array_equal(labels[:, 2], wanted)  # the input is untouched
    np.testing.assert_array_equal(anticipate_gear_changes(labels, engaged, ids, 0), labels)


class FrozenClone:
    """A pedal-mode clone that holds the brake (70 of 70, drive): it never moves the car."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.array([0.0, 70.0, 1.0, 0.0], dtype=np.float32), state


def _frozen_clone_episode(env, **kwargs):
    """One pure-clone episode (seed 7) of :class:`FrozenClone` labelled by
    :class:`CountingOracle`: the outcome and the rows."""
    from agents.dagger import dagger_rollout

    data = DaggerData()
    rng = np.random.default_rng(0)
    out = dagger_rollout(env, CountingOracle(), FrozenClone(), 7, 0.0, rng, data, 1, **kwargs)
    return out, data


def test_a_stalled_clone_hands_the_car_to_the_expert():
    config = dagger_env_config(BASE, "pedals")
    env = gym.make(ENV_ID, config=config, max_episode_steps=60)
    outcomes, datas = [], []
    for stall in (0, 10):
        out, data = _frozen_clone_episode(env, stall_steps=stall)
        outcomes.append(out)
        datas.append(data)
    env.close()
    off, on = outcomes
    # Without the hand-over the clone drives all 60 steps and the car stands still.
    assert off["handovers"] == 0 and off["clone_steps"] == 60
    speeds = datas[0].arrays()[0]["observation"][:, 4]
    assert np.all(np.abs(speeds) < 1e-6)
    # With it: 10 stalled clone steps, then 10 of the oracle's (its creep moves the car),
    # then the clone again until the car has stood still for 10 steps, ...
    assert on["handovers"] >= 2 and on["clone_steps"] <= 60 - 10 * (on["handovers"] - 1)
    speeds = datas[1].arrays()[0]["observation"][:, 4]
    assert np.all(np.abs(speeds[:11]) < 1e-6) and np.abs(speeds[11:21]).min() > 0.0


def test_clone_steering_noise_turns_the_clones_wheels_and_leaves_the_labels():
    env = gym.make(ENV_ID, config=dagger_env_config(BASE, "pedals"), max_episode_steps=30)
    steering = {}
    for sigma in (0.0, 0.3):
        out, data = _frozen_clone_episode(env, clone_steering_noise=sigma)
        obs, labels, _ = data.arrays()
        assert out["clone_steps"] == 30
        np.testing.assert_allclose(labels[:, 3], np.arange(30) / 100.0, atol=1e-6)
        steering[sigma] = obs["observation"][:, 5]
    env.close()
    assert np.all(steering[0.0] == 0.0)  # the frozen clone steers straight
    assert np.abs(steering[0.3]).max() > 0.05
    from agents import hyperparams

    for bad in (-0.1, 2.0, True):
        with pytest.raises(ValueError, match="clone_steering_noise"):
            hyperparams.get_hyperparams("dagger", ENV_ID, {"clone_steering_noise": bad})


def test_acceleration_labels_are_averaged_within_each_episode_only():
    from agents.dagger import smooth_acceleration_labels

    labels = np.zeros((7, 2), dtype=np.float32)
    labels[:, 0] = [0.7, -1.0, 0.7, -1.0, 0.7, 5.0, 5.0]  # a bang-bang creep, then episode 1
    labels[:, 1] = np.arange(7)
    ids = np.array([0, 0, 0, 0, 0, 1, 1])
    out = smooth_acceleration_labels(labels, ids, window=3)
    np.testing.assert_allclose(out[:5, 0], [-0.15, 0.4 / 3, -1.3 / 3, 0.4 / 3, -0.15], atol=1e-6)
    np.testing.assert_allclose(out[5:, 0], [5.0, 5.0])  # episode 0's rows do not leak in
    np.testing.assert_array_equal(out[:, 1], labels[:, 1])  # steering untouched
    assert labels[1, 0] == -1.0  # the input is untouched
    np.testing.assert_array_equal(smooth_acceleration_labels(labels, ids, 1), labels)


def test_a_run_continues_from_a_round_model_without_refitting_it(tmp_path, monkeypatch):
    import agents.dagger as dagger

    model, vec = _clone_model(seed=3)
    env = gym.make(ENV_ID, config=dagger_env_config(BASE), max_episode_steps=20)
    seeds = list(range(300, 308))
    data, _ = train_dagger(
        model, CountingOracle(), env, rounds=3, episodes_per_round=2, seeds=seeds, epochs=1
    )
    first_two = data.first_rounds(2)
    assert first_two.n_rounds == 2 and first_two.n_episodes == 4
    assert len(first_two) == sum(1 for r in data.rounds if r < 2)
    np.testing.assert_array_equal(
        np.stack(first_two.labels), np.stack(data.labels[: len(first_two)])
    )
    with pytest.raises(ValueError, match="holds 3 rounds"):
        data.first_rounds(4)
    with pytest.raises(ValueError, match="integer >= 1"):
        data.first_rounds(0)
    fits = []
    real_fit = dagger.fit_policy
    monkeypatch.setattr(dagger, "fit_policy", lambda *a, **k: fits.append(1) or real_fit(*a, **k))
    for resume_fit, expected in (("fresh", 2), ("warm", 2), ("none", 1)):
        fits.clear()
        _, history = train_dagger(
            model,
            CountingOracle(),
            env,
            rounds=3,
            episodes_per_round=2,
            seeds=seeds,
            epochs=1,
            data=data.first_rounds(2),
            resume_fit=resume_fit,
        )
        # Round 2 only; the continued model is fitted once more before it unless "none".
        assert [h.round for h in history] == [2] and len(fits) == expected
    env.close()
    vec.close()


def test_init_model_must_match_the_runs_policy(tmp_path):
    from agents.dagger import _initial_data, _load_policy_weights

    model, vec = _clone_model(seed=4)
    model.save(tmp_path / "clone.zip")
    other = build_bc_model(
        "sac-her", vec, {"net_arch": [32], "features_extractor_class": EgoFrameFeatures}
    )
    with pytest.raises(ValueError, match="does not match"):
        _load_policy_weights(other, tmp_path / "clone.zip")
    with pytest.raises(ValueError, match="no such model file"):
        _load_policy_weights(model, tmp_path / "missing.zip")
    twin, _ = _clone_model(seed=5)
    _load_policy_weights(twin, tmp_path / "clone.zip")
    for a, b in zip(
        twin.policy.state_dict().values(), model.policy.state_dict().values(), strict=True
    ):
        assert torch.equal(a, b)
    with pytest.raises(ValueError, match="init_rounds needs init_data"):
        _initial_data({"init_data": None, "init_rounds": 3})
    vec.close()


def test_waiting_labels_are_the_experts_centred_full_brake_while_the_car_rolls():
    from agents.dagger import waiting_labels

    acc = np.array([[-1.0, 0.0], [-1.0, 0.0], [-1.0, 0.02], [0.5, 0.0]], dtype=np.float32)
    speeds = np.array([0.8, 0.01, 0.8, -0.3])
    assert waiting_labels(acc, speeds, pedals_mode=False).tolist() == [True, False, False, True]
    pedals = np.zeros((2, 4), dtype=np.float32)
    pedals[1, 3] = 0.4
    assert waiting_labels(pedals, np.array([0.5, 0.5]), pedals_mode=True).tolist() == [
        True,
        False,
    ]


def test_launch_labels_strengthen_set_offs_from_a_standstill_only():
    from agents import hyperparams
    from agents.dagger import fit_rows, launch_labels

    # Standing set-off forward and back, standing stop, rolling creep, weak standing go.
    acc = np.array([[0.2, 0.3], [-0.1, -0.5], [0.0, 0.1], [0.2, 0.0], [0.04, 0.0]], np.float32)
    speeds = np.array([0.0, 0.02, 0.0, 0.3, 0.0])
    out = launch_labels(acc, speeds, 0.5)
    assert out[:, 0].tolist() == pytest.approx([0.5, -0.5, 0.0, 0.2, 0.04])
    assert np.array_equal(out[:, 1], acc[:, 1]) and acc[0, 0] == pytest.approx(0.2)
    assert launch_labels(acc, speeds, 0.1)[:, 0].tolist() == pytest.approx(
        [0.2, -0.1, 0.0, 0.2, 0.04]
    )
    assert np.array_equal(launch_labels(acc, speeds, 0.0), acc)
    # fit_rows applies it in acceleration mode, reading the speed from the observation.
    max_speed = 2.0
    obs = {"observation": np.zeros((5, 20), np.float32)}
    obs["observation"][:, 4] = speeds / max_speed
    ids = np.zeros(5, dtype=np.int64)
    _, targets, _ = fit_rows(
        obs, acc, ids, pedals_mode=False, max_speed=max_speed, launch_acceleration=0.5
    )
    assert targets[:, 0].tolist() == pytest.approx(out[:, 0].tolist())
    with pytest.raises(ValueError, match="launch_acceleration"):
        hyperparams.get_hyperparams("dagger", ENV_ID, {"launch_acceleration": 1.5})


class VeeringClone:
    """An acceleration-mode clone that crawls on, veering left: off any path the expert
    plans, and never stopping."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        speed = float(observation["observation"][4])
        return np.array([0.3 if speed < 0.1 else 0.0, 0.4], dtype=np.float32), state


def test_the_labelling_expert_plans_again_from_the_rolling_car():
    """With plan_while_moving the shadow expert answers from its new plan while the clone
    rolls on; the standing planner answers "full brake" (waiting labels) until it stands."""
    from agents.dagger import dagger_rollout, waiting_labels
    from agents.registry import make_agent

    env_id = "autopark/PerpendicularParking-v0"
    config = {**BASE, "action_mode": "acceleration"}
    env = gym.make(env_id, config=dagger_env_config(config), max_episode_steps=150)
    max_speed = env.unwrapped.config.vehicle.max_speed
    share = {}
    for moving in (False, True):
        expert = make_agent(
            "expert", env_config=config, expert_config={"plan_while_moving": moving}
        )
        data = DaggerData()
        dagger_rollout(
            env, expert, VeeringClone(), 1_000_003, 0.0, np.random.default_rng(0), data, 1
        )
        obs, labels, _ = data.arrays()
        share[moving] = waiting_labels(
            labels, obs["observation"][:, 4] * max_speed, pedals_mode=False
        ).mean()
    env.close()
    assert share[False] > 0.2 and share[True] < 0.05, share
