"""agents/learning/bc.py: action conversion, demonstrations, behaviour cloning, BC as a start."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import autopark_env  # noqa: F401
from agents.evaluation.episode import rollout
from agents.learning.bc import (
    acceleration_label,
    build_bc_model,
    collect_demonstrations,
    fit_policy,
    held_out_episodes,
)
from agents.learning.dataset import FORMAT, Transitions
from agents.learning.envs import RL_OBS_KEYS, make_vec_env, rl_observation
from agents.learning.hyperparams import get_hyperparams
from agents.learning.rl import build_model, init_policy_from
from agents.policies.random_agent import RandomAgent
from agents.policies.registry import make_agent
from agents.policies.sb3 import load_model, save_model

ROOT = Path(__file__).resolve().parents[2]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


ENV_ID = "autopark/ParallelParking-v0"
# A slot of 3.5-4 car lengths: the scripted demonstrator (which ignores obstacles) gets
# well toward the goal before it touches anything, so it has something worth cloning.
WIDE = {"start": "near", "scene": {"parallel_slot_length": (3.5, 4.0)}}


class PursuitAgent:
    """Drive the rear axle straight at the goal and stop there (``"acceleration"`` mode).

    A scripted demonstrator for BC's plumbing: forward if the goal is ahead, reverse if
    behind, steering toward it (pure-pursuit style), speed proportional to the distance,
    braking near the goal. It ignores obstacles and the goal heading, so it rarely parks;
    it does get much closer to the goal than random actions.
    """

    env_overrides = {"action_mode": "acceleration"}

    def __init__(self, env_config: dict[str, Any], gain: float = 0.5, cruise: float = 1.5):
        from autopark_env.config import EnvConfig
        from autopark_env.observation import ObservationLayout

        cfg = EnvConfig.from_dict(
            {**env_config, "action_mode": "acceleration", "expose_scan": "none"}
        )
        self.layout = ObservationLayout(cfg)
        self.vehicle = cfg.vehicle
        self.gain = gain
        self.cruise = cruise

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        d = self.layout.decode({k: observation[k] for k in RL_OBS_KEYS})
        x, y, yaw = d.ego_pose
        dx, dy = d.goal[0] - x, d.goal[1] - y
        ahead = math.cos(yaw) * dx + math.sin(yaw) * dy  # goal in the ego frame
        left = -math.sin(yaw) * dx + math.cos(yaw) * dy
        direction = 1.0 if ahead >= 0.0 else -1.0
        target_speed = direction * min(self.cruise, self.gain * math.hypot(dx, dy))
        accel = (target_speed - d.speed) * 2.0  # [m/s^2], P control of speed
        v = self.vehicle
        scale = v.max_deceleration if accel * d.speed < 0.0 else v.max_acceleration
        steer = direction * math.atan2(left, abs(ahead)) / v.max_steer
        return np.clip(np.array([accel / scale, steer], dtype=np.float32), -1.0, 1.0), state


class PedalScript:
    """A pedal-mode demonstrator: creep, throttle, brake to a stop, reverse, brake."""

    env_overrides = {"action_mode": "pedals"}
    SEQUENCE = (
        [[0, 0, 1, 0.3]] * 10
        + [[170, 0, 1, 0.3]] * 10
        + [[0, 45, 1, -0.2]] * 8
        + [[0, 70, 1, 0]] * 10
        + [[0, 0, -1, -0.5]] * 15
        + [[150, 0, -1, 0.5]] * 5
        + [[0, 60, -1, 0]] * 10
    )

    def __init__(self):
        self.k = 0

    def reset(self, seed=None):
        self.k = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action = np.array(self.SEQUENCE[min(self.k, len(self.SEQUENCE) - 1)], dtype=np.float32)
        self.k += 1
        return action, state


def test_acceleration_labels_make_an_acceleration_car_follow_a_pedal_car():
    pedal_env = gym.make(ENV_ID, config={"start": "near", "action_mode": "pedals"})
    accel_env = gym.make(ENV_ID, config={"start": "near"})
    pedal_env.reset(seed=4)
    obs, _ = accel_env.reset(seed=4)
    cfg = pedal_env.unwrapped.config
    layout = accel_env.unwrapped.layout
    gaps, speed_gaps, labels = [], [], []
    for pedals in PedalScript.SEQUENCE:
        _, _, _, _, ped_info = pedal_env.step(np.array(pedals, dtype=np.float32))
        d = layout.decode(obs)
        label = acceleration_label(
            d.speed,
            d.acceleration,
            ped_info["speed"],
            pedals[3],
            cfg.vehicle,
            cfg.substeps,
            cfg.simulation_dt,
            cfg.pedal_lag_s,
        )
        obs, _, _, _, acc_info = accel_env.step(label)
        labels.append(label)
        gaps.append(
            np.hypot(*np.subtract(ped_info["rear_axle_pose"][:2], acc_info["rear_axle_pose"][:2]))
        )
        speed_gaps.append(abs(ped_info["speed"] - acc_info["speed"]))
    labels = np.array(labels)
    assert np.all(np.abs(labels) <= 1.0)
    assert labels[:, 0].min() < -0.3 and labels[:, 0].max() > 0.3  # braking and driving
    # The car went forward, stopped, reversed: and the two cars stayed within 2 cm.
    assert max(gaps) < 0.02, max(gaps)
    assert np.median(speed_gaps) < 1e-3
    # Without the lag term the labels would be wrong: a naive "delta v / dt" replay drifts.
    naive_env = gym.make(ENV_ID, config={"start": "near"})
    naive_env.reset(seed=4)
    pedal_env.reset(seed=4)
    drift = 0.0
    prev_speed = 0.0
    for pedals in PedalScript.SEQUENCE:
        _, _, _, _, ped_info = pedal_env.step(np.array(pedals, dtype=np.float32))
        a = (ped_info["speed"] - prev_speed) / 0.1 / cfg.vehicle.max_acceleration
        prev_speed = ped_info["speed"]
        _, _, _, _, info = naive_env.step(np.array([np.clip(a, -1, 1), pedals[3]], np.float32))
        drift = max(
            drift,
            np.hypot(*np.subtract(ped_info["rear_axle_pose"][:2], info["rear_axle_pose"][:2])),
        )
    assert drift > 5 * max(gaps)


def test_collected_pedal_demonstrations_round_trip_through_npz(tmp_path):
    demos = collect_demonstrations(
        PedalScript(), ENV_ID, {"start": "near"}, seeds=[3, 8], agent_name="script", max_steps=30
    )
    assert len(demos) == 60 and demos.n_episodes == 2
    assert demos.actions.shape == (60, 2) and demos.agent_actions.shape == (60, 4)
    np.testing.assert_array_equal(demos.rounds, 0)
    assert demos.metadata["agent_env_config"]["action_mode"] == "pedals"
    assert demos.metadata["action_conversion"].startswith("acceleration_label")
    assert demos.timeouts[29] and demos.timeouts[59] and not demos.timeouts[:29].any()
    np.testing.assert_array_equal(demos.episode_ids, np.repeat([0, 1], 30))
    # next_observations of a step are the observations of the next one, within an episode.
    np.testing.assert_array_equal(
        demos.next_observations["observation"][:29], demos.observations["observation"][1:30]
    )
    path = demos.save(tmp_path / "demos")
    assert path.suffix == ".npz"
    again = Transitions.load(path)
    for key in demos.observations:
        np.testing.assert_array_equal(again.observations[key], demos.observations[key])
    np.testing.assert_array_equal(again.actions, demos.actions)
    np.testing.assert_array_equal(again.episode_seeds, [3, 8])
    np.testing.assert_array_equal(again.agent_actions, demos.agent_actions)
    assert again.metadata == {**json.loads(json.dumps(demos.metadata)), "format": FORMAT}
    assert len(again.successful_only()) == 0  # the script never parks
    np.savez(tmp_path / "other.npz", actions=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="not an autopark transitions file"):
        Transitions.load(tmp_path / "other.npz")
    with pytest.raises(ValueError, match="no such transitions file"):
        Transitions.load(tmp_path / "missing.npz")


def _min_goal_distance(env, agent, seed: int) -> float:
    errors = []
    outcome = rollout(
        env,
        agent,
        seed,
        on_reset=lambda obs, info: errors.append(info["position_error_m"]),
        on_step=lambda step: errors.append(step.info["position_error_m"]),
    )
    assert outcome.steps == len(errors) - 1
    return min(errors)


@pytest.fixture(scope="module")
def pursuit_demos():
    return collect_demonstrations(
        PursuitAgent(WIDE), ENV_ID, WIDE, seeds=range(10, 22), agent_name="pursuit", max_steps=60
    )


def test_bc_reduces_its_loss_and_the_clone_beats_random(pursuit_demos, tmp_path):
    vec = make_vec_env(ENV_ID, WIDE, 1, seed=0, monitor_dir=None)
    model = build_bc_model("sac-her", vec, {"net_arch": [64, 64]}, seed=0)
    history = fit_policy(
        model,
        pursuit_demos,
        epochs=40,
        batch_size=64,
        learning_rate=3e-3,
        validation_fraction=0.2,
        seed=0,
    )
    vec.close()
    assert history["train_loss"][-1] < 0.3 * history["train_loss"][0]
    assert history["val_loss"][-1] < history["val_loss"][0]  # generalises to unseen scenes
    env = gym.make(ENV_ID, config=WIDE, max_episode_steps=60)
    clone = _min_goal_distance(env, model, seed=0)
    demonstrator = _min_goal_distance(env, PursuitAgent(WIDE), seed=0)
    random = _min_goal_distance(env, RandomAgent(env.action_space, seed=0), seed=0)
    assert clone < random - 1.0, (clone, random, demonstrator)
    # Saved as a model file: the registry's "bc" loader and init_from read it.
    save_model(model, tmp_path / "bc.zip")
    agent = make_agent(
        "bc",
        model=tmp_path / "bc.zip",
        action_space=env.action_space,
        observation_space=env.observation_space,
    )
    obs, _ = env.reset(seed=5)
    np.testing.assert_array_equal(agent.predict(obs)[0], model.predict(obs, deterministic=True)[0])


@pytest.mark.parametrize("target", ["sac-her", "ppo"])
def test_cloned_weights_start_an_rl_model(pursuit_demos, tmp_path, target):
    vec = make_vec_env(ENV_ID, WIDE, 1, seed=0, monitor_dir=None, max_episode_steps=20)
    net_arch = [32, 32] if target == "sac-her" else {"pi": [32, 32], "vf": [32, 32]}
    params = get_hyperparams(target, ENV_ID, {"policy_kwargs": {"net_arch": net_arch}})
    # The clone has the RL model's network and inputs (for SAC the table's EgoFrameFeatures).
    bc = build_bc_model(target, vec, params["policy_kwargs"], seed=1)
    history = fit_policy(bc, pursuit_demos, epochs=5, batch_size=128, seed=1)
    assert history["train_loss"][-1] < history["train_loss"][0]
    save_model(bc, tmp_path / "bc.zip")
    if target == "sac-her":
        params["buffer_size"] = 100
    fresh = build_model(target, vec, params, seed=2)
    obs = {k: v[:50] for k, v in pursuit_demos.observations.items()}
    before = fresh.predict(obs, deterministic=True)[0]
    init_policy_from(fresh, tmp_path / "bc.zip")
    after = fresh.predict(obs, deterministic=True)[0]
    expected = load_model(tmp_path / "bc.zip").predict(obs, deterministic=True)[0]
    np.testing.assert_allclose(after, expected, atol=1e-6)
    assert np.abs(before - expected).max() > 1e-3  # it was a different policy before
    # A network of another size is refused with a message, not a torch traceback.
    params = get_hyperparams(target, ENV_ID)
    if target == "sac-her":
        params["buffer_size"] = 100
    with pytest.raises(ValueError, match="does not match"):
        init_policy_from(build_model(target, vec, params, seed=2), tmp_path / "bc.zip")
    vec.close()


def test_train_py_bc_from_a_demonstration_file(pursuit_demos, tmp_path):
    # Only parked episodes are cloned: mark the demonstrations as parked for the plumbing.
    demos = dataclasses.replace(
        pursuit_demos, episode_success=np.ones(pursuit_demos.n_episodes, dtype=bool)
    )
    path = demos.save(tmp_path / "demos.npz")
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "train.py"),
            "--algo",
            "bc",
            "--env",
            ENV_ID,
            "--demos",
            str(path),
            "--runs-dir",
            str(tmp_path),
            "--run-name",
            "bc",
            "--config",
            "epochs=3",
            "--config",
            "policy_kwargs={'net_arch': [32, 32]}",
            "--eval-episodes",
            "1",
            "--eval-max-episode-steps",
            "30",
            "--no-progress",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = tmp_path / "bc"
    for name in ("model.zip", "bc_loss.csv", "curve.png", "eval.json", "args.json"):
        assert (run / name).is_file(), name
    losses = np.loadtxt(run / "bc_loss.csv", delimiter=",", skiprows=1)
    assert losses.shape == (4, 3) and losses[-1, 1] < losses[0, 1]
    assert type(load_model(run / "model.zip")).__name__ == "SAC"


class ScanningPedalScript(PedalScript):
    """The expert's overrides: pedals, the scan in the observation, LiDAR perception."""

    env_overrides = {"action_mode": "pedals", "expose_scan": "observation", "perception": "lidar"}


def test_recorded_observations_are_the_learned_policys_view():
    demos = collect_demonstrations(
        ScanningPedalScript(), ENV_ID, {"start": "near"}, seeds=[6], max_steps=12
    )
    assert demos.metadata["agent_env_config"]["perception"] == "ground_truth"
    # The same pedals in an env configured as the RL agents' (no scan): same observations.
    twin = gym.make(ENV_ID, config={"start": "near", "action_mode": "pedals"})
    obs, _ = twin.reset(seed=6)
    assert demos.observations["observation"].shape == (12, *obs["observation"].shape)
    for k in range(12):
        for key in demos.observations:
            np.testing.assert_allclose(demos.observations[key][k], obs[key], atol=1e-6)
        obs, *_ = twin.step(demos.agent_actions[k])


def test_dart_noise_perturbs_the_drive_but_not_the_labels():
    clean = collect_demonstrations(
        PedalScript(), ENV_ID, {"start": "near"}, seeds=[2], max_steps=40
    )

    def noisy_demonstrations():
        return collect_demonstrations(
            PedalScript(),
            ENV_ID,
            {"start": "near"},
            seeds=[2],
            max_steps=40,
            steering_noise=0.3,
            noise_seed=1,
        )

    noisy, again = noisy_demonstrations(), noisy_demonstrations()
    for name, value in noisy.arrays().items():  # the same seeds: the same rows
        np.testing.assert_array_equal(again.arrays()[name], value, err_msg=name)
    # The labels keep the demonstrator's steering, the recorded actions are its own.
    np.testing.assert_array_equal(noisy.actions[:, 1], noisy.agent_actions[:, 3])
    np.testing.assert_array_equal(noisy.agent_actions, clean.agent_actions)
    assert noisy.metadata["steering_noise"] == 0.3
    # The car drove elsewhere (the executed steering was perturbed) ...
    drift = np.abs(noisy.observations["achieved_goal"] - clean.observations["achieved_goal"])
    assert drift.max() > 0.01
    # ... at the same speeds (speed is not perturbed, so the longitudinal labels agree).
    np.testing.assert_allclose(noisy.actions[:, 0], clean.actions[:, 0], atol=1e-4)


def _fit_on_one_state(targets: np.ndarray, episode_ids: np.ndarray, **fit_kwargs):
    """A small SAC actor fitted on ``targets`` (N, 2), every row the same observation.

    Returns its answer there, the model and the rows."""
    vec = make_vec_env(ENV_ID, WIDE, 1, seed=0, monitor_dir=None)
    obs = vec.reset()
    vec.close()
    rows = {k: np.repeat(np.asarray(v), len(targets), axis=0) for k, v in obs.items()}
    model = build_bc_model("sac-her", vec, {"net_arch": [16]}, seed=0)
    data = Transitions(observations=rows, actions=targets, episode_ids=episode_ids)
    fit_policy(model, data, learning_rate=3e-3, **fit_kwargs)
    answer = model.predict({k: v[:1] for k, v in rows.items()}, deterministic=True)[0]
    return answer, model, data


def test_an_l1_fit_answers_one_of_two_labels_and_mse_their_mean():
    """Two answers to one state (70 % "+0.5", 30 % "-0.5": set off forward or in reverse):
    the MSE fit learns their mean, the L1 fit the median, the larger group's answer."""
    n = 200
    targets = np.zeros((n, 2), dtype=np.float32)
    targets[:, 0] = np.where(np.arange(n) % 10 < 7, 0.5, -0.5)
    answers = {}
    for loss in ("mse", "l1"):
        answers[loss], model, data = _fit_on_one_state(
            targets, np.arange(n), epochs=30, batch_size=50, validation_fraction=0.0, loss=loss
        )
    assert abs(answers["mse"][0, 0] - 0.2) < 0.05, answers
    assert abs(answers["l1"][0, 0] - 0.5) < 0.05, answers
    with pytest.raises(ValueError, match="loss must be one of"):
        fit_policy(model, data, epochs=1, loss="huber")
    from agents.learning.dagger import DaggerConfig

    assert DaggerConfig.from_dict(get_hyperparams("dagger", ENV_ID, {"loss": "l1"})).loss == "l1"
    with pytest.raises(ValueError, match="loss must be one of"):  # train.py: exit 2
        DaggerConfig.from_dict(get_hyperparams("dagger", ENV_ID, {"loss": "huber"}))


def test_the_spread_validation_split_trains_on_the_newest_episodes():
    """DAgger numbers its episodes in the order they were driven: the split holds out the
    same share of every round, each episode keeping its side as the data set grows."""
    episodes = np.arange(600)
    spread = held_out_episodes(episodes, 0.1)
    per_round = [len(np.intersect1d(spread, np.arange(k, k + 30))) for k in range(0, 600, 30)]
    assert 40 <= len(spread) <= 80 and min(per_round) >= 1 and max(per_round) <= 6, per_round
    grown = held_out_episodes(np.arange(900), 0.1)
    assert np.array_equal(grown[grown < 600], spread)
    assert held_out_episodes(np.arange(3), 0.0).size == 0
    assert held_out_episodes(np.arange(2), 0.1).size == 1
    # The fit: the newest episode's label reaches the policy.
    n_eps, per_ep = 20, 10
    ids = np.repeat(np.arange(n_eps), per_ep)
    targets = np.zeros((n_eps * per_ep, 2), dtype=np.float32)
    targets[ids == n_eps - 1, 0] = 0.8  # only the newest episode says "go"
    answer, _, _ = _fit_on_one_state(
        targets, ids, epochs=20, batch_size=20, validation_fraction=0.1
    )
    assert answer[0, 0] > 0.02, answer


def test_recorded_observations_drop_the_scan_block():
    env = gym.make(ENV_ID, config={"start": "near", "expose_scan": "observation"})
    plain = gym.make(ENV_ID, config={"start": "near"})
    obs, _ = env.reset(seed=9)
    ref, _ = plain.reset(seed=9)
    rl = rl_observation(obs, env.unwrapped.layout)
    assert set(rl) == {"observation", "achieved_goal", "desired_goal"}
    assert obs["observation"].shape[0] > ref["observation"].shape[0]
    np.testing.assert_allclose(rl["observation"], ref["observation"], atol=1e-6)
    env.close()
    plain.close()
