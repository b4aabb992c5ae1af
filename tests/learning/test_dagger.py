"""agents/learning/dagger.py: the config, the beta schedule, the mixture, the rounds, train.py."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import autopark_env  # noqa: F401
from agents.evaluation.episode import rollout
from agents.learning.bc import build_bc_model
from agents.learning.dagger import (
    BetaSchedule,
    DaggerConfig,
    DaggerMixture,
    read_rounds,
    run_rounds,
)
from agents.learning.dagger_runs import main
from agents.learning.dataset import EpisodeRecorder, Transitions
from agents.learning.envs import make_vec_env
from agents.learning.hyperparams import get_hyperparams
from agents.policies.features import EgoFrameFeatures
from agents.policies.registry import make_agent
from agents.policies.sb3 import load_model

ROOT = Path(__file__).resolve().parents[2]
ENV_ID = "autopark/ParallelParking-v0"
BASE = {"start": "near", "perception": "ground_truth", "action_mode": "acceleration"}

pytestmark = pytest.mark.usefixtures("one_torch_thread")


class CountingOracle:
    """A labeller whose k-th answer of an episode is known: creep forward, steering k/100."""

    def __init__(self):
        self.k = 0
        self.resets = 0

    def reset(self, seed=None):
        self.k = 0
        self.resets += 1

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action = np.array([0.3, min(self.k / 100.0, 1.0)], dtype=np.float32)
        self.k += 1
        return action, state


def _clone_model(seed=0):
    vec = make_vec_env(ENV_ID, BASE, 1, seed)
    model = build_bc_model(
        "sac-her",
        vec,
        {"net_arch": [32, 32], "features_extractor_class": EgoFrameFeatures},
        seed=seed,
    )
    return model, vec


def _config(**values) -> DaggerConfig:
    return DaggerConfig.from_dict({"stall_steps": 0, "select_episodes": 0, **values})


def test_the_config_takes_the_tables_values_and_names_a_bad_key():
    config = DaggerConfig.from_dict(get_hyperparams("dagger", ENV_ID))
    assert (config.first_round_episodes, config.episodes_per_round, config.loss) == (60, 30, "l1")
    assert config.labeller_config.goal_position_m == 0.15
    assert config.labeller_config.wait_steer_rad == 10.0
    assert config.policy_kwargs["features_extractor_kwargs"]["goal_rays"] == 8
    assert config.episodes == 60 + 11 * 30
    default = DaggerConfig.from_dict(get_hyperparams("dagger", "autopark/Parking-v0"))
    assert default == DaggerConfig() and default.labeller_config.steer_step_rad == 0.08
    with pytest.raises(ValueError, match=r"unknown DaggerConfig key\(s\) \['rouns'\]"):
        DaggerConfig.from_dict({"rouns": 3})
    with pytest.raises(ValueError, match=r"unknown DaggerConfig.labeller_config key\(s\)"):
        DaggerConfig.from_dict({"labeller_config": {"speed": 1.0}})
    for key, bad in (("rounds", 0), ("beta_decay", 1.0), ("steering_noise", -0.1), ("loss", "x")):
        with pytest.raises(ValueError, match=f"DaggerConfig.{key}"):
            DaggerConfig.from_dict({key: bad})
    assert (
        DaggerConfig(labeller_config={"steer_step_rad": 0.1}).labeller_config.steer_step_rad == 0.1
    )


def test_beta_schedule():
    assert [BetaSchedule(0.5)(k) for k in range(6)] == [1.0, 0.5, 0.25, 0.125, 0.0, 0.0]
    assert [BetaSchedule(0.0)(k) for k in range(3)] == [1.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="decay"):
        BetaSchedule(1.0)


def test_dagger_rounds_record_the_oracles_label_at_every_state_the_mixture_reaches():
    model, vec = _clone_model(seed=1)
    env = gym.make(ENV_ID, config=BASE, max_episode_steps=40)
    oracle = CountingOracle()
    config = _config(
        rounds=3,
        first_round_episodes=2,
        episodes_per_round=2,
        epochs=2,
        steering_noise=0.0,
        beta_decay=0.5,
    )
    data, history = run_rounds(config, model, oracle, env, range(100, 106), seed=0)
    env.close()
    vec.close()
    assert oracle.resets == 6 and data.n_episodes == 6
    np.testing.assert_array_equal(data.episode_seeds, range(100, 106))
    np.testing.assert_array_equal(data.episode_rounds, [0, 0, 1, 1, 2, 2])
    assert [h.beta for h in history] == [1.0, 0.5, 0.25]
    assert history[0].clone_step_fraction == 0.0
    # Per-step mixing: about half, then about three quarters, of the steps are the clone's.
    assert 0.3 < history[1].clone_step_fraction < 0.7
    assert 0.55 < history[2].clone_step_fraction < 0.95
    assert history[-1].dataset_steps == len(data) == sum(h.steps for h in history)
    for episode in range(6):
        rows = data.actions[data.episode_ids == episode]
        k = np.arange(len(rows))
        # The k-th step of every episode carries the oracle's k-th answer, whoever drove.
        np.testing.assert_allclose(rows[:, 1], np.minimum(k / 100.0, 1.0), atol=1e-6)
        np.testing.assert_allclose(rows[:, 0], 0.3)
    assert np.isfinite([h.val_loss for h in history]).all()


def test_dagger_rounds_are_deterministic_and_the_noise_moves_the_car_only():
    def rows(steering_noise: float) -> Transitions:
        model, vec = _clone_model(seed=2)
        env = gym.make(ENV_ID, config=BASE, max_episode_steps=15)
        config = _config(
            rounds=2,
            first_round_episodes=1,
            episodes_per_round=1,
            epochs=1,
            steering_noise=steering_noise,
        )
        data, _ = run_rounds(config, model, CountingOracle(), env, [7, 8], seed=3)
        env.close()
        vec.close()
        return data

    noisy, again, clean = rows(0.3), rows(0.3), rows(0.0)
    for name, value in noisy.arrays().items():
        np.testing.assert_array_equal(again.arrays()[name], value, err_msg=name)
    # DART: round 0's car drove elsewhere, its labels are the oracle's all the same.
    first, plain = noisy.first_rounds(1), clean.first_rounds(1)
    np.testing.assert_array_equal(first.actions, plain.actions)
    drift = np.abs(first.observations["achieved_goal"] - plain.observations["achieved_goal"])
    assert drift.max() > 1e-3


def test_a_round_without_a_clone_must_be_the_oracles():
    env = gym.make(ENV_ID, config=BASE, max_episode_steps=5)
    with pytest.raises(ValueError, match="beta = 1"):
        DaggerMixture(env, CountingOracle(), None, 0.5, np.random.default_rng(0))
    env.close()


class FrozenClone:
    """A clone that brakes the car to a stand and keeps it there."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        speed = float(observation["observation"][4])
        return np.array([np.clip(-10.0 * speed, -1.0, 1.0), 0.0], dtype=np.float32), state


def test_a_stalled_clone_hands_the_car_to_the_labeller():
    env = gym.make(ENV_ID, config=BASE, max_episode_steps=60)
    mixtures, datas = [], []
    for stall in (0, 10):
        mixture = DaggerMixture(
            env, CountingOracle(), FrozenClone(), 0.0, np.random.default_rng(0), stall_steps=stall
        )
        recorder = EpisodeRecorder(env.unwrapped.layout, mixture.step_label)
        datas.append(recorder.episode(rollout(env, mixture, 7, on_step=recorder)))
        mixtures.append(mixture)
    env.close()
    off, on = mixtures
    # Without the hand-over the clone drives all 60 steps and the car stands still.
    assert off.handovers == 0 and off.clone_steps == 60
    speeds = datas[0].observations["observation"][:, 4]
    assert np.all(np.abs(speeds) < 1e-6)
    # With it: 10 stalled clone steps, then 10 of the labeller's (its creep moves the car),
    # then the clone again until the car has stood still for 10 steps, ...
    assert on.handovers >= 2 and on.clone_steps <= 60 - 10 * (on.handovers - 1)
    speeds = datas[1].observations["observation"][:, 4]
    assert np.all(np.abs(speeds[:11]) < 1e-6) and np.abs(speeds[11:21]).min() > 0.0
    # The labels are the labeller's answers at every step, whoever drove.
    np.testing.assert_allclose(datas[1].actions[:, 1], np.arange(60) / 100.0, atol=1e-6)


def test_train_py_dagger_writes_a_clone_model_and_the_commands_read_the_run(tmp_path):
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
            "rounds=2",
            "--config",
            "first_round_episodes=1",
            "--config",
            "episodes_per_round=1",
            "--config",
            "epochs=1",
            "--config",
            "policy_kwargs={'net_arch': [16]}",
            "--config",
            "select_episodes=2",
            "--max-episode-steps",
            "20",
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
    data = Transitions.load(run / "data.npz")
    assert data.actions.shape == (40, 2) and np.all(np.abs(data.actions) <= 1.0)
    assert data.metadata["labeller"] == "ReplanningLabeller" and data.n_rounds == 2
    chosen = (run / "select.csv").read_text().strip().splitlines()
    assert len(chosen) == 3 and chosen[0].startswith("file,round,success_rate")
    best = chosen[1].split(",")[0]
    assert (run / "model.zip").read_bytes() == (run / best).read_bytes()
    rows = (run / "dagger.csv").read_text().strip().splitlines()
    assert len(rows) == 3 and rows[0].startswith("round,beta")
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
    # A refit of round 0's rows, fine-tuning round 0's model, scored after each epoch.
    out = tmp_path / "refit"
    args = ["refit", str(run), "--rounds", "1", "--out", str(out), "--epochs", "2"]
    args += ["--episodes", "1", "--max-episode-steps", "10", "--from", str(run / "round_0.zip")]
    assert main(args) == 0
    rows = (out / "refit.csv").read_text().strip().splitlines()
    assert rows[0].startswith("file,epoch,val_mse,success_rate") and len(rows) == 3
    assert load_model(out / "epoch_2.zip") is not None
    with pytest.raises(SystemExit):
        main(["refit", str(run), "--rounds", "5", "--out", str(out)])  # 2 rounds held
    with pytest.raises(SystemExit):
        main([*args[:-1], str(tmp_path / "x.zip")])  # no such model
    # From scratch (the run's policy), scored every 2 epochs and after the last.
    args = ["refit", str(run), "--rounds", "2", "--out", str(tmp_path / "new"), "--epochs", "3"]
    args += ["--episodes", "1", "--max-episode-steps", "10", "--eval-every", "2"]
    assert main(args) == 0
    rows = (tmp_path / "new" / "refit.csv").read_text().strip().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == ["epoch_2.zip", "epoch_3.zip"]
    assert not (tmp_path / "new" / "epoch_1.zip").exists()
    extractor = load_model(tmp_path / "new" / "epoch_3.zip").policy.actor.features_extractor
    original = load_model(run / "round_0.zip").policy.actor.features_extractor
    assert (extractor.end, extractor.goal_rays) == (original.end, original.goal_rays)
    assert not np.allclose(extractor.mean.numpy(), 0.0)  # statistics of round 0's rows
    # The round selection again, and the curve of the run (twice over: runs in order).
    assert main(["select", str(run), "--episodes", "1", "--max-episode-steps", "10"]) == 0
    assert [r.round for r in read_rounds(run) + read_rounds(run)] == [0, 1, 0, 1]
    assert main(["curve", str(run), str(run), "--out", str(tmp_path / "c.png")]) == 0
    assert (tmp_path / "c.png").stat().st_size > 1000
    with pytest.raises(SystemExit):
        main(["curve", str(tmp_path / "refit"), "--out", str(tmp_path / "d.png")])
