"""agents/policies/teacher.py: the memoryless Hybrid A* labeller of DAgger (driven alone by
``python -m agents.learning.dagger_runs teacher``)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import autopark_env  # noqa: F401
from agents.evaluation.episode import rollout
from agents.learning.dagger import DaggerMixture
from agents.learning.dagger_runs import main, run_teacher
from agents.learning.dataset import EpisodeRecorder
from agents.policies.teacher import ReplanningConfig, ReplanningLabeller, first_move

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
    rows = run_teacher(f"autopark/{kind}Parking-v0", seeds, BASE)
    assert all(r["success"] for r in rows), rows
    assert all(r["plans"] >= 1 for r in rows)
    again = run_teacher(f"autopark/{kind}Parking-v0", seeds, BASE)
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
    mixture = DaggerMixture(env, labeller, None, 1.0, np.random.default_rng(0))
    recorder = EpisodeRecorder(env.unwrapped.layout, mixture.step_label)
    out = rollout(env, mixture, 4, on_step=recorder)
    labels = recorder.episode(out).actions
    assert out.steps == 30 and labels.shape == (30, 2)
    # Replaying the labels drives the same episode: each was executed as it is.
    obs, _ = env.reset(seed=4)
    check = ReplanningLabeller(env)
    for label in labels:
        np.testing.assert_allclose(check.label(obs), label, atol=1e-6)
        obs, *_ = env.step(label)
    assert np.abs(labels[:, 1]).max() > 0.1  # it steers
    env.close()


def test_the_teacher_command_prints_one_line_per_episode_and_the_rates(capsys):
    argv = ["teacher", "--env", "autopark/ParallelParking-v0", "--episodes", "2"]
    argv += ["--seed-base", "5", "--env-config", "localization_noise_m=0.0"]
    assert main([*argv, "--config", "steer_step_rad=0.08", "--max-episode-steps", "30"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 3 and '"seed": 5' in lines[0] and '"seed": 6' in lines[1]
    assert lines[2].startswith("autopark/ParallelParking-v0: parked ")
    with pytest.raises(SystemExit):
        main(["teacher", "--episodes", "0"])
    with pytest.raises(SystemExit):
        main(["teacher", "--config", "speed=1.0"])  # not a ReplanningConfig key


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
    free = run_teacher("autopark/ParallelParking-v0", [5], BASE)
    stepped = run_teacher("autopark/ParallelParking-v0", [5], BASE, {"steer_step_rad": step})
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


@pytest.mark.parametrize("kind", ["Perpendicular", "Parallel"])
def test_from_a_search_start_it_keeps_to_the_aisle_then_plans_and_parks(kind):
    env = _env(kind, start="search")
    labeller = ReplanningLabeller(env)
    obs, _ = env.reset(seed=3)
    labeller.reset()
    base = env.unwrapped
    near = np.asarray(base.scene.near_start)
    margin = labeller.config.approach_margin_m
    assert base.scene.start[0] < near[0] - 5.0  # a search start: far behind the near start
    first_plan_x, lateral = None, []
    for _ in range(900):
        x, y, _ = base.layout.decode(obs).ego_pose  # the observed rear axle, as labelled
        action = labeller.label(obs)
        if labeller.plans and first_plan_x is None:
            first_plan_x = x
        if first_plan_x is None:
            lateral.append(y - near[1])
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert info["is_success"] and not info["collision"]
    # No plan until the car stood ``margin`` short of the near start: it drove the aisle
    # line there (within a few cm of it once settled) ...
    assert near[0] - margin - 0.15 < first_plan_x < near[0] - margin + 0.15
    assert abs(lateral[-1]) < 0.1
    env.close()


@pytest.mark.parametrize("kind", ["Perpendicular", "Parallel"])
def test_a_near_start_is_planned_from_at_once(kind):
    # The approach must leave the near starts' labels as they were: none of them lies
    # behind the hand-over line, whatever the pose noise.
    env = _env(kind)
    labeller = ReplanningLabeller(env)
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        labeller.reset()
        pose = np.asarray(env.unwrapped.layout.decode(obs).ego_pose)
        assert labeller._approach(pose, 0.0, 0.0) is None
    env.close()
