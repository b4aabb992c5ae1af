"""agents/replanning_labeller.py: the memoryless Hybrid A* labeller of DAgger."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import autopark_env  # noqa: F401
from agents.dagger import DaggerData, dagger_rollout
from agents.replanning_labeller import (
    ReplanningConfig,
    ReplanningLabeller,
    first_move,
    run_labeller,
)

BASE = {"start": "near", "perception": "ground_truth", "localization_noise_m": 0.03}


def _env(kind: str = "Perpendicular", **extra):
    return gym.make(
        f"autopark/{kind}Parking-v0",
        config={**BASE, "action_mode": "acceleration", **extra},
    )


def test_first_move_ends_at_the_first_cusp_and_skips_stubs():
    x = np.arange(10) * 0.1
    poses = np.column_stack([x, np.zeros(10), np.zeros(10)])
    dirs = np.array([1, 1, 1, 1, -1, -1, -1, -1, -1, -1])
    move, gear = first_move(poses, dirs)
    assert gear == 1 and len(move) == 5  # up to and including the cusp pose
    np.testing.assert_allclose(move[-1], poses[4])
    # A first move shorter than min_length is skipped: the car stands at the cusp.
    move, gear = first_move(poses[3:], dirs[3:], min_length=0.15)
    assert gear == -1 and np.allclose(move[0], poses[4])
    move, gear = first_move(poses[3:], dirs[3:], min_length=0.05)
    assert gear == 1


def test_config_rejects_unknown_keys_and_bad_values():
    with pytest.raises(ValueError, match="unknown ReplanningConfig key"):
        ReplanningConfig.from_dict({"speed": 1.0})
    with pytest.raises(ValueError, match="forward_speed"):
        ReplanningConfig(forward_speed=0.0)
    with pytest.raises(ValueError, match="planner_margin"):
        ReplanningConfig(planner_margin=-0.1)
    env = gym.make("autopark/ParallelParking-v0", config={**BASE, "action_mode": "pedals"})
    with pytest.raises(ValueError, match="action_mode='acceleration'"):
        ReplanningLabeller(env)
    env.close()
    env = _env()
    with pytest.raises(ValueError, match="before env.reset"):
        ReplanningLabeller(env).label({})
    env.close()


@pytest.mark.parametrize("kind", ["Perpendicular", "Parallel"])
def test_the_labeller_parks_alone_and_repeats_itself(kind):
    seeds = [5, 7]
    rows = run_labeller(f"autopark/{kind}Parking-v0", seeds, BASE)
    assert all(r["success"] for r in rows), rows
    assert all(r["plans"] >= 1 for r in rows)
    again = run_labeller(f"autopark/{kind}Parking-v0", seeds, BASE)
    for a, b in zip(rows, again, strict=True):
        assert (a["steps"], a["position_error_m"]) == (b["steps"], b["position_error_m"])


def test_a_fresh_labeller_answers_a_state_as_one_that_drove_there():
    """Memoryless up to the plan in hand: off its plan the labeller plans again from the
    state, so the label does not depend on who drove the car there."""
    env = _env(localization_noise_m=0.0)
    obs, _ = env.reset(seed=3)
    driver = ReplanningLabeller(env)
    for _ in range(40):  # drive a while, then pull the car off the plan
        obs, *_ = env.step(driver.label(obs))
    obs, *_ = env.step(np.array([0.0, 1.0], dtype=np.float32))
    for _ in range(15):
        obs, *_ = env.step(np.array([0.0, 1.0], dtype=np.float32))
    expected = ReplanningLabeller(env).label(obs)
    np.testing.assert_allclose(driver.label(obs), expected, atol=1e-6)
    env.close()


def test_dagger_records_the_labellers_action_as_the_label():
    env = _env("Parallel")
    env = gym.wrappers.TimeLimit(env.unwrapped, max_episode_steps=30)
    labeller = ReplanningLabeller(env)
    data = DaggerData()
    out = dagger_rollout(env, labeller, None, 4, 1.0, np.random.default_rng(0), data, 0)
    labels = np.asarray(data.labels)
    assert out["steps"] == 30 and labels.shape == (30, 2)
    # Replaying the labels drives the same episode: each was executed as it is.
    obs, _ = env.reset(seed=4)
    check = ReplanningLabeller(env)
    for label in labels:
        np.testing.assert_allclose(check.label(obs), label, atol=1e-6)
        obs, *_ = env.step(label)
    assert np.abs(labels[:, 1]).max() > 0.1  # it steers
    env.close()


def test_train_py_dagger_with_the_replanning_labeller(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    base = [sys.executable, str(root / "train.py"), "--algo", "dagger"]
    base += ["--env", "autopark/PerpendicularParking-v0", "--runs-dir", str(tmp_path)]
    common = ["--config", "rounds=2", "--config", "episodes_per_round=1", "--config", "epochs=1"]
    common += ["--config", "first_round_episodes=1", "--config", "select_episodes=1"]
    common += ["--config", "policy_kwargs={'net_arch': [16]}", "--max-episode-steps", "20"]
    common += ["--eval-episodes", "1", "--eval-max-episode-steps", "10", "--no-progress"]

    def train(name: str, labeller: str):
        cmd = [*base, "--run-name", name, *common, "--config", f"labeller={labeller}"]
        return subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=300)

    proc = train("run", "replanning")
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = DaggerData.load(tmp_path / "run" / "data.npz")
    _, labels, _ = data.arrays()
    assert labels.shape == (40, 2) and np.all(np.abs(labels) <= 1.0)
    assert (tmp_path / "run" / "model.zip").is_file()
    proc = train("bad", "oracle")
    assert proc.returncode == 2 and "labeller must be one of" in proc.stderr


def test_a_bounded_steering_step_keeps_the_drive_and_bounds_the_label():
    env = _env("Parallel")
    step = 0.08
    labeller = ReplanningLabeller(env, {"steer_step_rad": step})
    obs, _ = env.reset(seed=5)
    max_steer = env.unwrapped.config.vehicle.max_steer
    layout = env.unwrapped.layout
    for _ in range(120):
        action = labeller.label(obs)
        now = layout.decode(obs).steer
        assert abs(action[1] * max_steer - now) <= step + 1e-5
        obs, *_ = env.step(action)
    env.close()
    # The wheels turn at max_steer_rate (0.05 rad a step) either way: the same episodes.
    free = run_labeller("autopark/ParallelParking-v0", [5], BASE)
    stepped = run_labeller("autopark/ParallelParking-v0", [5], BASE, {"steer_step_rad": step})
    assert stepped[0]["success"] and stepped[0]["steps"] == free[0]["steps"]


def test_standing_with_the_wheels_off_it_waits_or_creeps_off_as_configured():
    env = _env("Parallel", localization_noise_m=0.0)
    obs, _ = env.reset(seed=5)
    target = ReplanningLabeller(env).label(obs)[1]
    lock = -1.0 if target > 0 else 1.0  # the wheels at the other lock, the car standing
    for _ in range(20):
        obs, *_ = env.step(np.array([0.0, lock], dtype=np.float32))
    assert abs(env.unwrapped.vehicle.speed) < 1e-6
    waits = ReplanningLabeller(env).label(obs)
    goes = ReplanningLabeller(env, {"wait_steer_rad": 10.0}).label(obs)
    assert abs(waits[0]) < 1e-6  # stands while the wheels turn
    assert abs(goes[0]) > 0.05  # creeps off while they turn
    np.testing.assert_allclose(waits[1], goes[1], atol=1e-6)  # towards the same angle
    env.close()


def test_replan_standing_speed_plans_afresh_at_every_standing_step():
    env = _env("Parallel", localization_noise_m=0.0)
    obs, _ = env.reset(seed=5)
    keeps = ReplanningLabeller(env)
    afresh = ReplanningLabeller(env, {"replan_standing_speed": 0.03})
    for _ in range(3):  # the car stands: one plan kept, or a plan per step
        a, b = keeps.label(obs), afresh.label(obs)
        np.testing.assert_allclose(a, b, atol=1e-6)  # the same plan of the same state
    assert (keeps.plans, afresh.plans) == (1, 3)
    env.close()
