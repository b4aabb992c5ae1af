"""``goal_source``: the observation's goal from the scene or from the LiDAR's detected slot."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest

import autopark_env  # noqa: F401  (registers the envs)
from autopark_env.config import EnvConfig
from autopark_env.reward import is_placeholder_goal, slot_in_goal_frame
from autopark_env.scenarios import generate_scene, slot_goal_pose
from autopark_env.scene import Slot
from autopark_env.vehicle_params import DEFAULT_CAR

PERP = "autopark/PerpendicularParking-v0"
PARALLEL = "autopark/ParallelParking-v0"


def _lidar(env_id=PERP, **config) -> gym.Env:
    return gym.make(env_id, config={"perception": "lidar", **config})


def _slot(info_slot: dict) -> Slot:
    x, y, yaw = info_slot["center"]
    return Slot(x, y, yaw, info_slot["length"], info_slot["depth"], info_slot["kind"])


# Configuration ----------------------------------------------------------------------------
def test_the_default_is_perception_with_lidar_and_scene_otherwise():
    assert EnvConfig().resolved_goal_source == "scene"
    assert EnvConfig(perception="lidar").resolved_goal_source == "perception"
    assert EnvConfig(perception="lidar", goal_source="scene").resolved_goal_source == "scene"
    # Kept as given, so that changing the perception moves the default along.
    assert EnvConfig().with_(perception="lidar").resolved_goal_source == "perception"
    assert EnvConfig.from_dict({"perception": "lidar"}).goal_source is None


@pytest.mark.parametrize("value", ["sky", "Perception", 1, ""])
def test_a_bad_goal_source_is_named(value):
    with pytest.raises(ValueError, match="config.goal_source"):
        EnvConfig.from_dict({"perception": "lidar", "goal_source": value})


def test_a_perceived_goal_without_lidar_perception_is_refused():
    with pytest.raises(ValueError, match="goal_source='perception' needs perception='lidar'"):
        EnvConfig(goal_source="perception")
    with pytest.raises(ValueError, match="goal_source"):
        gym.make(PERP, config={"goal_source": "perception"})


def test_the_flag_key_exists_only_with_a_perceived_goal():
    # The shipped models' (ground-truth) observation keeps its keys.
    keys = {"observation", "achieved_goal", "desired_goal"}
    assert set(gym.make(PERP).observation_space.spaces) == keys
    assert set(_lidar(goal_source="scene").observation_space.spaces) == keys
    assert set(_lidar().observation_space.spaces) == keys | {"goal_detected"}


# The goal's rule -----------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["parallel", "perpendicular"])
def test_the_scene_goal_is_the_shared_rule_of_its_slot(kind):
    for seed in range(5):
        scene = generate_scene(kind, np.random.default_rng(seed), DEFAULT_CAR)
        assert slot_goal_pose(scene.slot, DEFAULT_CAR) == scene.goal
    # Perpendicular: reversed in, the nose to the left of the row direction.
    slot = Slot(0.0, 0.0, 0.3, 3.0, 5.0, "perpendicular")
    assert slot_goal_pose(slot, DEFAULT_CAR)[2] == pytest.approx(0.3 + math.pi / 2)
    with pytest.raises(ValueError, match="slot.kind"):
        slot_goal_pose(Slot(0.0, 0.0, 0.0, 3.0, 5.0, "tpcap"), DEFAULT_CAR)


@pytest.mark.parametrize("env_id, seed", [(PARALLEL, 3), (PERP, 3), (PERP, 4)])
def test_the_goal_and_the_reward_slot_are_the_fused_slots(env_id, seed):
    # Near starts where one scan sees the slot and both its neighbours.
    env = _lidar(env_id)
    obs, info = env.reset(seed=seed)
    goal, true = info["perceived_goal"], info["goal"]
    assert obs["goal_detected"][0] == 1.0 and goal is not None
    # One scan from a near start: the fusion has one view (0.21 m at PERP seed 4, whose
    # back the scan does not see; the drive-by below measures the fusion).
    assert math.hypot(goal[0] - true[0], goal[1] - true[1]) < 0.25
    # The same one of the perpendicular axis's two directions as the scene's.
    assert abs(math.degrees(math.remainder(goal[2] - true[2], 2 * math.pi))) < 1.5
    layout = env.unwrapped.layout
    np.testing.assert_array_equal(obs["desired_goal"], layout.goal_vector(goal))
    # The goal and the reward's slot are the fused slot's, by the scene's rule.
    fused = env.unwrapped._slot_fusion.slot
    assert env.unwrapped._perceived_slot is fused
    assert slot_goal_pose(fused, DEFAULT_CAR) == goal
    tol = env.unwrapped.config.slot_tolerance_m
    want = slot_in_goal_frame(
        (fused.x, fused.y, fused.yaw), fused.length / 2 + tol, fused.depth / 2 + tol, goal
    )
    assert info["slot_in_goal_frame"] == want
    env.close()


def _drive_by(env, seed: int, steps: int, past_m: float | None = None) -> list:
    """Drive along the aisle at about 1.5 m/s, straight; the perceived goal per step."""
    obs, info = env.reset(seed=seed)
    goals = [info["perceived_goal"]]
    slot_x = env.unwrapped.scene.slot.x
    for _ in range(steps):
        acc = float(np.clip(2.0 * (1.5 - info["speed"]), -1.0, 1.0))
        obs, _, terminated, _, info = env.step(np.array([acc, 0.0], dtype=np.float32))
        goals.append(info["perceived_goal"])
        if terminated or (past_m is not None and info["rear_axle_pose"][0] > slot_x + past_m):
            break
    return goals, info


def test_a_drive_by_fuses_a_goal_closer_than_one_scan():
    # The main job's first perpendicular episode (search start, 3 cm localisation noise),
    # driven straight past the slot; the single-scan goal is that of the scan's slot.
    env = _lidar(start="search", lidar_rate_hz=5.0, localization_noise_m=0.03)
    goals, info = _drive_by(env, 1_000_000, 250, past_m=3.0)
    true = info["goal"]
    assert info["rear_axle_pose"][0] > env.unwrapped.scene.slot.x + 3.0
    fused = goals[-1]
    single = slot_goal_pose(_slot(info["detected_slot"]), DEFAULT_CAR)
    fused_err = math.hypot(fused[0] - true[0], fused[1] - true[1])
    single_err = math.hypot(single[0] - true[0], single[1] - true[1])
    assert fused_err < 0.05 < single_err
    assert abs(math.degrees(math.remainder(fused[2] - true[2], 2 * math.pi))) < 1.0
    env.close()


def test_the_goal_sequence_is_deterministic_and_reset_forgets_the_last_slot():
    config = {"start": "search", "lidar_rate_hz": 5.0, "localization_noise_m": 0.03}
    first, _ = _drive_by(_lidar(**config), 1_000_000, 40)
    again, _ = _drive_by(_lidar(**config), 1_000_000, 40)
    assert any(g is not None for g in first) and first == again
    # An env that drove another episode first starts this one as a fresh env does.
    env = _lidar(**config)
    _drive_by(env, 1_000_003, 40)
    assert env.unwrapped._slot_fusion.slot is not None
    assert _drive_by(env, 1_000_000, 40)[0] == first


def test_the_flag_before_and_after_detection_on_a_search_start():
    # Scans at 2.5 Hz keep this short; the car creeps along the aisle until it sees the slot.
    env = _lidar(start="search", lidar_rate_hz=2.5)
    obs, info = env.reset(seed=1_000_000)
    spec = env.unwrapped._reward
    assert obs["goal_detected"][0] == 0.0 and info["perceived_goal"] is None
    assert is_placeholder_goal(obs["desired_goal"])
    np.testing.assert_array_equal(obs["desired_goal"][:2], obs["achieved_goal"][:2])
    assert np.all(obs["observation"][8:12] == 0.0)  # no goal in the ego frame either
    assert info["slot_in_goal_frame"] is None
    assert info["goal"] == env.unwrapped.scene.goal  # info still names the true goal
    action = np.array([0.3, 0.0], dtype=np.float32)
    for _ in range(60):
        obs, reward, _, _, info = env.step(action)
        assert env.observation_space.contains(obs)
        if obs["goal_detected"][0] == 1.0:
            break
        assert reward == spec.placeholder_reward
    else:
        pytest.fail("no slot detected in 60 steps")
    assert info["perceived_goal"] is not None and not is_placeholder_goal(obs["desired_goal"])
    # The first detected step pays more than a blind one (the reward's doc).
    assert spec.placeholder_reward < reward < 0.0
    # A scan that detects nothing keeps the goal: the flag never falls back.
    held = info["perceived_goal"]
    for _ in range(8):
        obs, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
        assert obs["goal_detected"][0] == 1.0
        if info["detected_slot"] is None:
            assert info["perceived_goal"] == held
        held = info["perceived_goal"]
    env.close()


def test_scene_goal_source_with_lidar_keeps_the_true_goal_from_reset():
    env = _lidar(start="search", goal_source="scene")
    obs, info = env.reset(seed=1_000_000)
    np.testing.assert_array_equal(
        obs["desired_goal"], env.unwrapped.layout.goal_vector(env.unwrapped.scene.goal)
    )
    assert "goal_detected" not in obs
    env.close()


# Reward ---------------------------------------------------------------------------------------
def _env():
    env = gym.make(PERP, config={"perception": "lidar", "lidar_rate_hz": 0.1})
    env.reset(seed=3)
    return env.unwrapped


def test_a_placeholder_goal_costs_a_constant_and_a_relabelled_real_goal_is_rewarded():
    env = _env()
    spec = env._reward
    assert spec.placeholder_reward == pytest.approx(-math.sqrt(2 * 2.6))
    achieved = np.array([1.0, 0.5, 1.0, 0.0])
    placeholder = np.array([1.0, 0.5, 0.0, 0.0])  # at the car, heading (0, 0)
    standing = {"speed": 0.0, "collision": False, "slot_in_goal_frame": None}
    crashed = {**standing, "collision": True}
    # Standing on the placeholder's position: no bonus, the constant cost.
    assert env.compute_reward(achieved, placeholder, standing) == spec.placeholder_reward
    assert env.compute_reward(achieved, placeholder, crashed) == (
        spec.placeholder_reward - spec.collision_penalty
    )
    far = np.array([-40.0, 30.0, 0.0, 0.0])
    assert env.compute_reward(achieved, far, standing) == spec.placeholder_reward
    # A blind transition relabelled with a real goal the car reached: the normal reward.
    assert env.compute_reward(achieved, achieved, standing) == spec.success_reward
    missed = np.array([1.3, 0.5, 1.0, 0.0])
    assert env.compute_reward(achieved, missed, standing) == pytest.approx(-math.sqrt(0.3))
    # Every real goal within 2 s along both axes pays more than the placeholder.
    rng = np.random.default_rng(0)
    yaw = rng.uniform(-math.pi, math.pi, 500)
    goals = np.column_stack(
        [achieved[0] + rng.uniform(-2, 2, 500), achieved[1] + rng.uniform(-2, 2, 500)]
        + [np.cos(yaw), np.sin(yaw)]
    )
    rewards = env.compute_reward(np.tile(achieved, (500, 1)), goals, {"speed": 1.0})
    assert np.all(rewards >= spec.placeholder_reward)


def test_batch_and_single_agree_with_placeholders_in_the_batch():
    env = _env()
    rng = np.random.default_rng(1)
    n = 64
    yaw_a, yaw_d = rng.uniform(-math.pi, math.pi, (2, n))
    achieved = np.column_stack([rng.normal(0, 0.02, (n, 2)), np.cos(yaw_a), np.sin(yaw_a)])
    desired = np.column_stack([rng.normal(0, 0.02, (n, 2)), np.cos(yaw_d), np.sin(yaw_d)])
    desired[::3, 2:] = 0.0  # every third a placeholder
    desired[1::6] = achieved[1::6]  # some reached
    frame = env._info()["slot_in_goal_frame"]
    infos = [
        {
            "speed": float(rng.choice([0.0, 0.5])),
            "collision": bool(rng.uniform() < 0.2),
            "slot_in_goal_frame": frame if i % 2 else None,
        }
        for i in range(n)
    ]
    batch = env.compute_reward(achieved.astype(np.float32), desired.astype(np.float32), infos)
    single = [
        env.compute_reward(a, d, info)
        for a, d, info in zip(
            achieved.astype(np.float32), desired.astype(np.float32), infos, strict=True
        )
    ]
    assert batch.tolist() == single
    assert np.sum(batch == env._reward.placeholder_reward) > 0


def test_is_success_scores_the_true_slot_while_the_reward_follows_the_perceived_goal():
    env = _env()  # one scan per 10 s: the goals set here are not rescanned
    true = env.scene.goal
    env.vehicle.set_rear_axle_pose(true)
    # The perception put the goal 0.5 m off, along the car (out of the slot, toward the aisle).
    off = (true[0], true[1] + 0.5, true[2])
    env._perceived_goal = off
    obs, reward, terminated, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["is_success"] and terminated
    assert info["position_error_m"] < 0.01  # against the true goal
    assert reward < 0.0  # no bonus: parked 0.5 m from the goal the agent was given
    assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
    # The reverse: parked at the perceived goal, which lies off the true slot.
    env = _env()
    env._perceived_goal = off
    env.vehicle.set_rear_axle_pose(off)
    obs, reward, terminated, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert not info["is_success"] and not terminated
    assert reward > 0.0  # the bonus at its own (perceived) goal


# The env's contract with a perceived goal ----------------------------------------------------
def test_check_env_passes_with_a_perceived_goal():
    from gymnasium.utils.env_checker import check_env

    env = _lidar(lidar_rate_hz=1.0).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    assert [str(w.message) for w in caught] == []


def test_sb3_check_env_passes_with_a_perceived_goal():
    # SB3's checker also calls compute_reward on the goal keys, as HER does.
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = _lidar(lidar_rate_hz=1.0).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env, warn=True)
    assert [str(w.message) for w in caught] == []


def test_no_goal_source_gives_the_placeholder_from_reset_on():
    env = gym.make(PERP, config={"goal_source": "none"})
    obs, info = env.reset(seed=3)
    assert "goal_detected" not in obs
    for _ in range(5):
        assert is_placeholder_goal(obs["desired_goal"])
        assert info["slot_in_goal_frame"] is None
        obs, reward, _, _, info = env.step(np.zeros(2, dtype=np.float32))
        assert reward == env.unwrapped._reward.placeholder_reward
    # The evaluation still scores against the true slot.
    assert info["goal"] == env.unwrapped.scene.goal
    env.close()
