"""The reward as a function of the goal vectors (HER-correct), against world geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopark_env.reward import RewardSpec, reward_batch, reward_one, slot_in_goal_frame
from autopark_env.vehicle_params import DEFAULT_CAR

V = DEFAULT_CAR
SPEC = RewardSpec(
    weights=(1.0, 1.0, 0.3, 0.3),
    p=0.5,
    scale=10.0,
    position_m=0.2,
    heading_rad=math.radians(3.0),
    speed_mps=0.05,
    collision_penalty=5.0,
    success_reward=5.0,
    rear=V.rear_overhang,
    front=V.length - V.rear_overhang,
    half_width=V.width / 2,
)
GOAL = (12.0, 1.1, 0.0)
SLOT = (
    (GOAL[0] + V.length / 2 - V.rear_overhang + 0.03, GOAL[1] + 0.03, 0.01),
    V.length / 2 + 0.12,
    V.width / 2 + 0.1,
)
"""A tight slot, 0.24 m longer and 0.2 m wider than the car (half sizes), a little off the
car parked at GOAL and turned by 0.01 rad, so that every term of the slot's frame matters."""


def _vec(pose):
    x, y, yaw = pose
    return [x / SPEC.scale, y / SPEC.scale, math.cos(yaw), math.sin(yaw)]


def _world_success(pose, goal, slot_pose, hl, hd, speed=0.0) -> bool:
    """Success judged in the world frame, as the env judges ``is_success``."""
    x, y, yaw = pose
    if math.hypot(x - goal[0], y - goal[1]) > SPEC.position_m:
        return False
    if abs(math.remainder(yaw - goal[2], 2 * math.pi)) > SPEC.heading_rad or abs(speed) > 0.05:
        return False
    c, s = math.cos(yaw), math.sin(yaw)
    sx, sy, syaw = slot_pose
    sc, ss = math.cos(syaw), math.sin(syaw)
    for px, py in ((-SPEC.rear, -SPEC.half_width), (SPEC.front, -SPEC.half_width),
                   (SPEC.front, SPEC.half_width), (-SPEC.rear, SPEC.half_width)):  # fmt: skip
        dx, dy = x + c * px - s * py - sx, y + s * px + c * py - sy
        if abs(sc * dx + ss * dy) > hl or abs(sc * dy - ss * dx) > hd:
            return False
    return True


def _moved(pose, goal, new_goal):
    """``pose`` carried rigidly with the goal from ``goal`` to ``new_goal``."""
    gx, gy, gyaw = goal
    nx, ny, nyaw = new_goal
    c, s = math.cos(gyaw), math.sin(gyaw)
    dx, dy = pose[0] - gx, pose[1] - gy
    u, v = c * dx + s * dy, c * dy - s * dx
    cn, sn = math.cos(nyaw), math.sin(nyaw)
    return (nx + cn * u - sn * v, ny + sn * u + cn * v, pose[2] - gyaw + nyaw)


def test_success_in_goal_space_equals_the_world_frame_test_for_any_goal():
    # For random poses near a goal, and the whole scene carried to random other goals
    # (what HER's relabelling amounts to), the reward's bonus is the world-frame success.
    rng = np.random.default_rng(0)
    slot_pose, hl, hd = SLOT
    agree = successes = out_of_slot = 0
    for _ in range(3000):
        new_goal = (rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(-math.pi, math.pi))
        # Offsets up to 0.2 m and 4 deg cross the pose tolerances and the slot's edge.
        pose = (GOAL[0] + rng.uniform(-0.2, 0.2), GOAL[1] + rng.uniform(-0.2, 0.2),
                math.radians(rng.uniform(-4, 4)))  # fmt: skip
        pose_n, slot_n = _moved(pose, GOAL, new_goal), _moved(slot_pose, GOAL, new_goal)
        expected = _world_success(pose_n, new_goal, slot_n, hl, hd)
        info = {"speed": 0.0, "slot_in_goal_frame": slot_in_goal_frame(slot_n, hl, hd, new_goal)}
        got = reward_one(SPEC, _vec(pose_n), _vec(new_goal), info) > 0
        # The goal vectors are float32 in the env; here float64, so only rounding at the
        # boundaries (1e-9) could flip a decision.
        agree += got == expected
        successes += expected
        out_of_slot += not expected and _world_success(pose_n, new_goal, slot_n, 9.0, 9.0)
    assert agree == 3000
    assert successes > 100 and out_of_slot > 100  # both tests decide some of the cases


def test_relabelled_goal_reached_earns_the_bonus_and_a_missed_one_does_not():
    slot = slot_in_goal_frame(*SLOT, GOAL)
    standing = {"speed": 0.0, "slot_in_goal_frame": slot, "is_success": False}
    here = (3.0, 4.0, 0.7)  # far from GOAL: the original goal was missed
    assert reward_one(SPEC, _vec(here), _vec(GOAL), standing) < 0
    # Relabelled with the pose reached, the slot carried along: parked there.
    assert reward_one(SPEC, _vec(here), _vec(here), standing) == pytest.approx(5.0)
    # An original success relabelled with a goal 1 m off gets no bonus.
    parked = {"speed": 0.0, "slot_in_goal_frame": slot, "is_success": True}
    off = (GOAL[0] + 1.0, GOAL[1], 0.0)
    assert reward_one(SPEC, _vec(GOAL), _vec(off), parked) == pytest.approx(-math.sqrt(0.1))
    # Moving, crashed, or with no speed in info: no bonus.
    assert reward_one(SPEC, _vec(here), _vec(here), {**standing, "speed": 0.3}) == 0.0
    crashed = {**standing, "collision": True}
    assert reward_one(SPEC, _vec(here), _vec(here), crashed) == -5.0
    assert reward_one(SPEC, _vec(here), _vec(here), {}) == 0.0
    # No slot (a TPCAP case): pose, heading and standing decide.
    assert reward_one(SPEC, _vec(here), _vec(here), {"speed": 0.0}) == 5.0


@pytest.mark.parametrize("p", [0.5, 0.7])
def test_one_and_batch_are_bit_identical(p):
    spec = RewardSpec(**{**SPEC.__dict__, "p": p})
    rng = np.random.default_rng(1)
    n = 2000
    poses = np.column_stack([GOAL[0] + rng.uniform(-0.2, 0.2, n), GOAL[1] + rng.uniform(-0.2, 0.2, n),
                             np.radians(rng.uniform(-4, 4, n))])  # fmt: skip
    ag = np.array([_vec(p_) for p_ in poses], dtype=np.float32).astype(np.float64)
    dg = np.repeat(np.array([_vec(GOAL)], dtype=np.float32).astype(np.float64), n, axis=0)
    slot = slot_in_goal_frame(*SLOT, GOAL)
    infos = [
        {"speed": float(rng.choice([0.0, 0.04, 0.2])), "slot_in_goal_frame": slot,
         "collision": bool(rng.uniform() < 0.05)}
        for _ in range(n)
    ]  # fmt: skip
    batch = reward_batch(spec, ag, dg, infos)
    one = np.array(
        [reward_one(spec, a.tolist(), d.tolist(), i) for a, d, i in zip(ag, dg, infos, strict=True)]
    )
    np.testing.assert_array_equal(batch, one)
    assert 50 < np.sum(batch > 0) < n - 50


@pytest.mark.parametrize("kind", ["parallel", "perpendicular"])
def test_the_envs_reward_at_its_own_goal(kind):
    from autopark_env.env import ParkingEnv

    env = ParkingEnv({"kind": kind, "start": "near"})
    obs, info = env.reset(seed=4)
    goal = obs["desired_goal"]
    standing = {**info, "speed": 0.0}
    bonus = env.config.success_reward
    # Parked at the goal: the footprint lies in the slot; the reward is the bonus alone.
    assert env.compute_reward(goal, goal, standing) == bonus
    gx, gy, gyaw = info["goal"]
    off = np.float32(_vec((gx + 0.3 * math.cos(gyaw), gy + 0.3 * math.sin(gyaw), gyaw)))
    assert env.compute_reward(off, goal, standing) < 0.0  # beyond the 0.2 m tolerance
    if kind == "parallel":
        # Across the slot the parked car has less room than the position tolerance: a
        # shift toward the aisle within 0.2 m leaves the slot and earns no bonus.
        _, _, _, _, _, half_depth = info["slot_in_goal_frame"]
        room = half_depth - V.width / 2
        assert room < 0.19
        for shift, parked in ((room - 0.01, True), (room + 0.01, False)):
            pose = (gx - shift * math.sin(gyaw), gy + shift * math.cos(gyaw), gyaw)
            reward = env.compute_reward(np.float32(_vec(pose)), goal, standing)
            assert (reward > 0.0) == parked
