"""The expert agent: it parks from what the car senses, and never raises inside an episode."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import autopark_env  # noqa: F401  (registers the envs)
from agents.evaluation.runner import REALISTIC_IMPERFECTIONS
from agents.policies.expert import ExpertAgent, ExpertConfig, PoseFilter
from agents.policies.expert.faces import face_position
from agents.policies.expert.lidar_map import LidarMap, RowFrame
from agents.policies.expert.paths import quintic_lane_change
from agents.policies.expert.slot_estimate import bay_depth_from_markings, fit_kerb_line
from autopark_env import DEFAULT_CAR

REALISTIC = {"perception": "lidar", **REALISTIC_IMPERFECTIONS}
ENV_IDS = {
    "parallel": "autopark/ParallelParking-v0",
    "perpendicular": "autopark/PerpendicularParking-v0",
}


def run_episode(
    kind: str,
    seed: int,
    start: str,
    max_steps: int = 1000,
    scene=None,
    planner: str = "improved_rrt",
):
    config = {**REALISTIC, "start": start}
    if scene is not None:
        config["scene"] = scene
    agent = ExpertAgent(config, planner=planner, seed=0)
    env = gym.make(
        ENV_IDS[kind], config={**config, **agent.env_overrides}, max_episode_steps=max_steps
    )
    obs, info = env.reset(seed=seed)
    agent.reset(seed)
    collided = False
    for step in range(max_steps):
        action, _ = agent.predict(obs, episode_start=np.array([step == 0]))
        assert env.action_space.contains(action), action
        obs, _, terminated, truncated, info = env.step(action)
        collided = collided or info["collision"] or info["out_of_bounds"]
        if terminated or truncated or agent.phase in ("stopped", "failed"):
            break
    env.close()
    return agent, info, collided


@pytest.mark.slow
@pytest.mark.parametrize(
    ("kind", "seed"),
    [("parallel", 3), ("parallel", 11), ("perpendicular", 5), ("perpendicular", 12)],
)
def test_expert_parks_from_near_start(kind, seed):
    agent, info, collided = run_episode(kind, seed, "near")
    assert agent.last_error is None, agent.last_error
    assert not collided
    assert info["is_success"], (info["position_error_m"], info["heading_error_deg"], agent.events)
    # Within the env's tolerance, and in fact well inside it.
    assert info["position_error_m"] < 0.10
    assert info["heading_error_deg"] < 3.0
    # What the evaluation reads.
    assert agent.planned_path is not None and agent.planned_path.shape[1] == 3
    assert agent.parking_started_time_s is not None and agent.planning_time_s > 0
    # The goal came from the LiDAR: close to the env's, never equal to it.
    est_error = float(np.hypot(*(agent.estimate.goal[:2] - np.asarray(info["goal"][:2]))))
    assert 0.0 < est_error < 0.08


@pytest.mark.slow
def test_expert_stops_at_the_end_of_a_row_without_slot():
    # Every gap shorter than the car: the expert searches the whole row, then stops.
    scene = {
        "parallel_slot_length": (0.85, 0.9),
        "cars_before_slot": (1, 1),
        "cars_after_slot": (1, 1),
    }
    agent, info, collided = run_episode("parallel", 2, "search", max_steps=400, scene=scene)
    assert agent.last_error is None, agent.last_error
    assert not collided
    assert agent.phase == "stopped", agent.events
    assert not info["is_success"]
    assert abs(info["speed"]) < 0.05
    assert agent.planned_path is None


def test_expert_never_raises_on_a_broken_observation():
    agent = ExpertAgent({"start": "near"})
    action, state = agent.predict({"observation": np.zeros(3, dtype=np.float32)})
    assert state is None
    assert action.shape == (4,) and action.dtype == np.float32
    assert action[0] == 0.0 and action[1] == 70.0  # accelerator released, full brake
    assert agent.phase == "failed" and "ValueError" in agent.last_error
    # The next episode starts clean.
    agent.reset(1)
    assert agent.phase == "search" and agent.last_error is None


def test_expert_env_overrides_and_bad_arguments():
    agent = ExpertAgent()
    assert agent.env_overrides == {
        "perception": "scan",
        "expose_scan": "observation",
        "action_mode": "pedals",
    }
    with pytest.raises(ValueError, match="planner"):
        ExpertAgent(planner="astar")
    with pytest.raises(ValueError, match="search_speed"):
        ExpertAgent(config={"search_speed": 0.0})
    with pytest.raises(ValueError, match="unknown ExpertConfig"):
        ExpertConfig.from_dict({"serch_speed": 1.0})
    with pytest.raises(ValueError, match="seed"):
        ExpertAgent(seed=1.5)


def test_pose_filter_reduces_localisation_noise():
    rng = np.random.default_rng(0)
    f = PoseFilter(DEFAULT_CAR.wheelbase, gain=0.15, heading_gain=1.0)
    x, y, yaw = 0.0, 0.0, 0.0
    errors, raw = [], []
    for k in range(300):
        steer = 0.2 * math.sin(0.05 * k)
        from autopark_env.dynamics import integrate_rear_axle

        if k:
            x, y, yaw = integrate_rear_axle(x, y, yaw, 1.0, steer, DEFAULT_CAR.wheelbase, 0.1)
        fix = np.array([x, y, yaw]) + np.array([*rng.normal(0, 0.03, 2), 0.0])
        est = f.update(fix, 1.0, steer, 0.1)
        if k > 50:
            errors.append(math.hypot(est[0] - x, est[1] - y))
            raw.append(math.hypot(fix[0] - x, fix[1] - y))
    assert np.sqrt(np.mean(np.square(errors))) < 0.5 * np.sqrt(np.mean(np.square(raw)))


def test_face_position_is_not_biased_by_noise():
    rng = np.random.default_rng(1)
    offsets = rng.normal(1.0, 0.02, 2000)  # a face at 1.0 m, 2 cm noise
    assert abs(face_position(offsets) - 1.0) < 0.005
    assert offsets.max() - 1.0 > 0.04  # what a bounding box would have taken


def test_kerb_line_fit_on_noisy_kerb_with_clutter():
    rng = np.random.default_rng(2)
    x = rng.uniform(-10, 10, 1500)
    yaw = math.radians(3.0)
    # Face at offset 0 (dense), top behind it (sparser), a pole off the line.
    face = np.column_stack([x, rng.normal(0.0, 0.01, x.size)])
    top = np.column_stack([rng.uniform(-10, 10, 300), rng.uniform(-0.3, 0.0, 300)])
    pole = rng.normal([2.0, -0.9], 0.05, (60, 2))
    pts = np.concatenate([face, top, pole])
    c, s = math.cos(yaw), math.sin(yaw)
    world = pts @ np.array([[c, s], [-s, c]])
    line = fit_kerb_line(world, yaw_hint=0.0, rng=np.random.default_rng(0))
    assert line is not None
    x0, y0, fitted = line
    assert abs(fitted - yaw) < math.radians(0.3)
    # The fitted origin lies on the face line (offset 0), not inside the top band.
    assert abs(-s * x0 + c * y0) < 0.02


def test_bay_depth_from_painted_lines():
    rng = np.random.default_rng(3)
    pts = []
    for u in (0.0, 2.6, 5.3, 8.0):
        v = rng.uniform(0.0, 5.2, 800)
        pts.append(np.column_stack([u + rng.uniform(-0.06, 0.06, v.size), v]))
    pts = np.concatenate(pts) + rng.normal(0.0, 0.01, (3200, 2))
    row = RowFrame(0.0, 0.0, 0.0)
    depth = bay_depth_from_markings(pts, np.ones(len(pts)), row, (-5.0, 15.0), 7.0)
    assert depth == pytest.approx(5.2, abs=0.03)
    assert bay_depth_from_markings(np.zeros((0, 2)), np.zeros(0), row, (-5, 5), 7.0) is None


def test_lidar_map_merges_repeated_sightings():
    m = LidarMap()
    # A wall face 3 m to the right, 6 m of it seen from each of two poses 0.5 m apart.
    xs = np.linspace(-2.0, 4.0, 300)
    for sx in (0.0, 0.5):
        pts = np.column_stack(
            [xs, np.full_like(xs, -3.0), np.full_like(xs, -1.5), np.full_like(xs, 0.3)]
        )
        m.add_scan(pts, (sx, 0.0, 2.0, 0.0))
    assert m.scans == 2
    rects = m.rectangles()
    assert len(rects) == 1  # one object, not one per sighting
    cx, cy, _, length, _ = rects[0]
    assert cy == pytest.approx(-3.0, abs=0.03)
    assert length == pytest.approx(6.5, abs=0.1)  # the union of both views
    assert cx == pytest.approx(1.25, abs=0.05)
    # Returns below the obstacle band (ground at z = -2) are no obstacle.
    m.add_scan(np.array([[5.0, -3.0, -1.99, 0.1]]), (0.0, 0.0, 2.0, 0.0))
    assert len(m.rectangles()) == 1


def test_quintic_lane_change_reaches_the_target_smoothly():
    start = np.array([0.0, 0.5, 0.02])
    target = np.array([8.0, 0.0, 0.0])
    poses, dirs, curvature = quintic_lane_change(start, target)
    assert np.all(dirs == 1)
    np.testing.assert_allclose(poses[0], start)
    np.testing.assert_allclose(poses[-1], target)
    assert curvature < DEFAULT_CAR.max_curvature
    assert np.max(np.hypot(*np.diff(poses[:, :2], axis=0).T)) <= 0.06
    back = quintic_lane_change(np.array([9.0, 0.3, 0.0]), target)
    assert back is not None and np.all(back[1] == -1)
    assert quintic_lane_change(np.array([0.0, 0.0, 1.2]), target) is None
