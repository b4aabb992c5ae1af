"""The env's ``perception="lidar"`` mode: the pipeline fills the observation and info."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import autopark_env  # noqa: F401  (registers the envs)
from autopark_env.perception import perceive


def _make(env_id="autopark/PerpendicularParking-v0", **config) -> gym.Env:
    return gym.make(env_id, config={"perception": "lidar", "expose_scan": "info", **config})


@pytest.mark.parametrize(
    "env_id", ["autopark/PerpendicularParking-v0", "autopark/ParallelParking-v0"]
)
def test_lidar_perception_reports_what_the_pipeline_sees(env_id):
    env = _make(env_id)
    obs, info = env.reset(seed=3)
    points, pose = info["lidar_points"], info["lidar_pose"]
    assert points.ndim == 2 and points.shape[1] == 5 and points.shape[0] > 20000
    result = perceive(points[:, :4], pose)
    expected = None if result.slot is None else result.slot.as_dict()
    assert info["detected_slot"] == expected
    assert result.rectangles.shape[0] > 3
    # The observation's obstacle rows are filled (a zero row means no rectangle).
    assert np.isfinite(obs["observation"]).all()
    env.close()


def test_detected_slot_near_the_true_one_at_the_perpendicular_start():
    env = _make()
    _, info = env.reset(seed=3)
    slot, true = info["detected_slot"], info["slot"]
    assert slot is not None and slot["kind"] == "perpendicular"
    assert abs(slot["center"][0] - true["center"][0]) < 0.3
    assert abs(slot["length"] - true["length"]) < 0.2
    env.close()


def test_lidar_mode_is_deterministic_under_a_seed_and_rescans_while_driving():
    a, b = _make(), _make()
    oa, ia = a.reset(seed=11)
    ob, ib = b.reset(seed=11)
    assert np.array_equal(oa["observation"], ob["observation"])
    assert ia["detected_slot"] == ib["detected_slot"]
    first = ia["lidar_points"]
    action = np.zeros(a.action_space.shape, dtype=np.float32)
    for _ in range(3):
        oa, _, _, _, ia = a.step(action)
        ob, _, _, _, ib = b.step(action)
    assert np.array_equal(oa["observation"], ob["observation"])
    assert np.array_equal(ia["lidar_points"], ib["lidar_points"])
    assert not np.array_equal(ia["lidar_points"], first)  # a new revolution, new noise
    a.close()
    b.close()


def test_lidar_config_reaches_the_sensor_and_bad_keys_are_named():
    env = _make(lidar={"azimuth_resolution_deg": 1.0, "dropout": 0.0})
    _, info = env.reset(seed=0)
    assert info["lidar_points"].shape[0] <= 360 * 32
    env.close()
    with pytest.raises(ValueError, match="azimuth"):
        _make(lidar={"azimuth_resolution": 1.0}).reset(seed=0)
