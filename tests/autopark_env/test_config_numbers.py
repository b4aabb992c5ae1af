"""Configs take numpy scalars wherever they take Python numbers; bools and odd keys are named."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import autopark_env  # noqa: F401  (registers the envs)
from autopark_env.config import EnvConfig
from autopark_env.config_utils import check_count, check_interval, check_range, dataclass_from_dict
from autopark_env.lidar import LidarConfig
from autopark_env.perception import PerceptionConfig
from autopark_env.scenarios import SceneConfig
from autopark_env.vehicle_params import DEFAULT_CAR, VehicleParams

NUMPY_CONFIG = {
    "policy_frequency": np.float32(10),
    "simulation_frequency": np.int64(20),
    "steering_lag_s": np.float64(0.1),
    "pedal_lag_s": np.float32(0.2),
    "localization_noise_m": np.float32(0.01),
    "observation_rectangles": np.int64(3),
    "position_scale_m": np.float32(10),
    "success_heading_deg": np.int32(3),
    "reward_weights": (np.float32(1), np.int64(1), 0.3, np.float16(0.3)),
    "screen_width": np.int16(640),
    "trail_length": np.uint16(10),
    "vehicle": {"max_speed": np.float32(2.5), "height": np.int64(2)},
    "scene": {"parallel_aisle_width": (np.float32(5), np.int64(7)), "trees": (np.int64(1), 2)},
}


def test_numpy_scalars_build_a_config_of_python_numbers():
    cfg = EnvConfig.from_dict(NUMPY_CONFIG)
    assert cfg.observation_rectangles == 3 and type(cfg.observation_rectangles) is int
    for name in ("policy_frequency", "steering_lag_s", "pedal_lag_s", "position_scale_m"):
        assert type(getattr(cfg, name)) is float, name
    assert cfg.vehicle.max_speed == pytest.approx(2.5) and type(cfg.vehicle.height) is float
    assert cfg.scene.parallel_aisle_width == (5.0, 7.0)
    assert [type(v) for v in cfg.scene.trees] == [int, int]
    assert all(type(w) is float for w in cfg.reward_weights)


def test_an_env_with_numpy_scalars_runs():
    env = gym.make("autopark/ParallelParking-v0", config=NUMPY_CONFIG)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(np.zeros(2, dtype=np.float32))
    assert env.observation_space.contains(obs)


def test_numpy_scalars_in_the_vehicle_scene_lidar_and_perception():
    v = VehicleParams(length=np.float32(4.28), width=np.float64(1.79), wheelbase=np.float32(2.64))
    assert v.length == pytest.approx(4.28) and type(v.length) is float
    assert SceneConfig(near_yaw_offset_deg=np.float32(5)).near_yaw_offset_deg == 5.0
    assert SceneConfig(cars_before_slot=(np.int64(2), np.int32(3))).cars_before_slot == (2, 3)
    lidar = LidarConfig(azimuth_resolution_deg=np.float32(1.0), mount_height=np.int64(2))
    assert lidar.n_azimuth == 360
    perception = PerceptionConfig(cluster_min_size=np.int64(5), cluster_tolerance=np.float32(0.3))
    assert type(perception.cluster_min_size) is int and type(perception.cluster_tolerance) is float
    cfg = EnvConfig.from_dict({"perception": "lidar", "lidar": {"mount_x": np.float32(1.0)}})
    assert type(cfg.lidar["mount_x"]) is float


def test_the_validators_take_numpy_scalars():
    assert check_range("x", np.float32(0.5), 0.0, 1.0) == 0.5
    assert check_count("n", np.int64(3)) == 3 and type(check_count("n", np.uint8(3))) is int
    assert check_interval("r", (np.float32(1), np.int64(2))) == (1.0, 2.0)


@pytest.mark.parametrize("flag", [True, np.bool_(True)])
def test_bools_stay_rejected_where_numbers_are_wanted(flag):
    with pytest.raises(ValueError, match="must be a number"):
        check_range("x", flag)
    with pytest.raises(ValueError, match="must be an integer"):
        check_count("n", flag)
    with pytest.raises(ValueError, match="VehicleParams.height must be a number"):
        DEFAULT_CAR.with_(height=flag)
    with pytest.raises(ValueError, match="config.observation_rectangles must be an integer"):
        EnvConfig(observation_rectangles=flag)
    with pytest.raises(ValueError, match="perception.cluster_min_size must be an integer"):
        PerceptionConfig(cluster_min_size=flag)


def test_position_scale_below_a_millimetre_is_rejected():
    EnvConfig(position_scale_m=1e-3)
    with pytest.raises(ValueError, match="config.position_scale_m must be >= 0.001"):
        EnvConfig(position_scale_m=1e-4)


@pytest.mark.parametrize(
    "values, match",
    [
        ({"vehicle": {"length": 4.28, 1: 2.0}}, r"unknown VehicleParams key\(s\) \['1'\]"),
        (
            {"vehicle": {None: 1, "lenght": 4.0}},
            r"unknown VehicleParams key\(s\) \['None', 'lenght'\]",
        ),
        ({"scene": {2: (1, 2), "trees": (1, 2)}}, r"unknown config.scene key\(s\) \['2'\]"),
        ({1.5: 0, "kind": "parallel"}, r"unknown config key\(s\) \['1.5'\]"),
    ],
)
def test_mixed_key_dicts_name_the_unknown_keys(values, match):
    with pytest.raises(ValueError, match=match):
        EnvConfig.from_dict(values)


def test_vehicle_values_that_are_not_a_dict_are_named():
    with pytest.raises(ValueError, match="VehicleParams values must be a dict, got list"):
        VehicleParams.from_dict([("length", 4.0)])


def test_dataclass_from_dict_names_mixed_keys():
    with pytest.raises(ValueError, match=r"unknown X key\(s\) \['7', 'b'\]"):
        dataclass_from_dict(SceneConfig, {7: 1, "b": 2}, "X")
