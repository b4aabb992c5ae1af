"""ParkingEnv keeps its contract at extreme valid configs: spaces, starts, inputs, identity."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import autopark_env
from autopark_env import env as env_module
from autopark_env.config import EnvConfig
from autopark_env.scenarios import SceneConfig, generate_scene
from autopark_env.vehicle_params import DEFAULT_CAR

# Recorded with the code before the start re-draw and the derived bounds: per (id, seed),
# the start pose, the sum of the first observation vector, and after the 5 actions
# rng(seed).uniform(-1, 1, (5, 2)) the true pose, the observation's sum and the rewards'.
RECORDED = {
    ("autopark/ParallelParking-v0", 0): (
        (24.677994542979757, 3.9703144176315566, -0.04017105909984989),
        27.647493556141853,
        (24.660243043979428, 3.9710241482171242, -0.03991257546270958),
        25.855490694055334,
        -4.910670923428329,
    ),
    ("autopark/ParallelParking-v0", 7): (
        (28.35031822370495, 3.8010214100517707, 0.026320864242329545),
        39.036513848695904,
        (28.34736401130091, 3.8009449048943096, 0.02611211836090502),
        37.06732146581635,
        -4.5442313353510775,
    ),
    ("autopark/PerpendicularParking-v0", 0): (
        (12.849592581790404, 7.634766864198482, -0.047939230508526234),
        31.33855322934687,
        (12.83184713164333, 7.635614468670135, -0.047680746871385925),
        29.54630826995708,
        -6.420985510140422,
    ),
    ("autopark/PerpendicularParking-v0", 2): (
        (11.043425269532502, 7.41408813418129, 0.025333721594929477),
        39.44995952746831,
        (11.052699035737819, 7.414321951586713, 0.025049630025625397),
        37.04727052594535,
        -6.569745906463394,
    ),
    ("autopark/Parking-v0", 1): (
        (26.13543073022671, 4.022333852631458, 0.07695753359306742),
        31.13997724466026,
        (26.095036573266576, 4.019232504937295, 0.07667983115363954),
        29.20418736152351,
        -4.793296488575347,
    ),
    ("autopark/Parking-v0", 7): (
        (13.696777626864884, 7.412640323627142, 0.02464912979804531),
        35.116872486512875,
        (13.693823290692663, 7.412568757232907, 0.024440383916620786),
        33.145139671862125,
        -6.5128515464574654,
    ),
}
# The same for autopark/Parking-v0 at seed 3 with a 'search' start, and with noise.
RECORDED_CONFIGS = {
    "search": (
        {"start": "search"},
        (-8.264187005804, 7.504512590172935, 0.0008129762705773412),
        42.27857938897796,
        (-8.277977438100002, 7.504499753989431, 0.001169694712033769),
        40.238855532719754,
    ),
    "noise": (
        {"localization_noise_m": 0.1, "localization_noise_deg": 1.0, "rectangle_noise_m": 0.05},
        (10.392791895684502, 7.504512590172936, 0.002032440676443353),
        37.82147165335482,
        (10.379001489295595, 7.504482937061819, 0.0023891591178997807),
        35.7746038112673,
    ),
}
# A drawn random generator moves these by metres; 1e-9 leaves room for another libm.
TOL = {"rel": 1e-9, "abs": 1e-12}


def _five_steps(env, seed):
    obs, _ = env.reset(seed=seed)
    start, first = env.unwrapped.scene.start, float(np.float64(obs["observation"]).sum())
    rewards = 0.0
    for a in np.random.default_rng(seed).uniform(-1, 1, (5, 2)):
        obs, reward, _, _, info = env.step(a.astype(np.float32))
        rewards += reward
    last = float(np.float64(obs["observation"]).sum())
    return start, first, info["rear_axle_pose"], last, rewards


@pytest.mark.parametrize("env_id, seed", sorted(RECORDED))
def test_default_episodes_draw_what_they_drew_before(env_id, seed):
    got = _five_steps(gym.make(env_id), seed)
    for value, want in zip(got, RECORDED[(env_id, seed)], strict=True):
        assert value == pytest.approx(want, **TOL)


@pytest.mark.parametrize("name", sorted(RECORDED_CONFIGS))
def test_search_and_noisy_episodes_draw_what_they_drew_before(name):
    config, *want = RECORDED_CONFIGS[name]
    got = _five_steps(gym.make("autopark/Parking-v0", config=config), 3)[:4]
    for value, expected in zip(got, want, strict=True):
        assert value == pytest.approx(expected, **TOL)


def test_default_spaces_keep_their_bounds():
    space = gym.make("autopark/Parking-v0").observation_space
    assert space["observation"].high[0] == 1e3 and space["desired_goal"].high[0] == 1e3
    assert space["observation"].high[4] == 10.0 and space["observation"].high[7] == 10.0


# Observation bounds ---------------------------------------------------------------------------
FAST_REVERSE = {"max_speed": 0.5, "max_reverse_speed": 15.0, "max_acceleration": 5.0}
EXTREME = {
    "reverse_30x_forward": {"vehicle": FAST_REVERSE},
    "accel_20x_decel": {"vehicle": {"max_acceleration": 10.0, "max_deceleration": 0.5}},
    "pedals_weak_brake": {"action_mode": "pedals", "vehicle": {"max_deceleration": 0.05}},
    "millimetre_scale": {"position_scale_m": 0.001},
}
# Held actions that reach the limits: straight back at full power, then full throttle.
HELD = {
    "acceleration": [(-1.0, 0.0)] * 25 + [(1.0, 0.0)] * 25,
    "pedals": [(0.0, 0.0, -1.0, 0.0)] * 30 + [(0.0, 70.0, 1.0, 0.0)] * 10 + [(220, 0, 1, 0)] * 10,
}


@pytest.mark.parametrize("name", sorted(EXTREME))
def test_observations_stay_in_the_space_at_extreme_configs(name):
    env = gym.make("autopark/Parking-v0", config=EXTREME[name])
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        assert env.observation_space.contains(obs)
        for action in HELD[env.unwrapped.config.action_mode]:
            obs, _, terminated, _, _ = env.step(np.array(action, dtype=np.float32))
            assert env.observation_space.contains(obs), name
            if terminated:
                break


def test_random_rollout_at_extreme_configs_stays_in_the_space():
    rng = np.random.default_rng(0)
    config = {
        "vehicle": {"max_speed": 0.2, "max_reverse_speed": 10.0, "max_deceleration": 0.1},
        "position_scale_m": 0.002,
        "localization_noise_m": 5.0,
    }
    env = gym.make("autopark/Parking-v0", config=config)
    obs, _ = env.reset(seed=1)
    for _ in range(60):
        obs, _, terminated, _, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        assert env.observation_space.contains(obs)
        if terminated:
            obs, _ = env.reset()


def test_lengths_beyond_the_limit_are_clipped_into_the_space():
    # max_steer 1e-4 rad: R = 26 km, so the perpendicular 'near' start lies 26 km away.
    env = gym.make("autopark/PerpendicularParking-v0", config={"vehicle": {"max_steer": 1e-4}})
    obs, _ = env.reset(seed=0)
    assert env.unwrapped.rear_axle_pose[0] > 2.0e4
    assert env.observation_space.contains(obs)
    assert obs["achieved_goal"][0] == pytest.approx(1e3)  # 1e4 m at s = 10 m


# Start pose ---------------------------------------------------------------------------
WIDE_YAW = {"near_yaw_offset_deg": 45.0, "parallel_aisle_width": (3.0, 6.0)}


def test_wide_heading_and_lateral_offsets_still_start_free_in_the_aisle():
    # Seed 4 draws -38.5 deg in a 3.3 m aisle: turned back to -16.3 deg, where the car fits.
    for scene in (
        WIDE_YAW,
        {"near_lateral_offset": (-2.0, -2.0), "parallel_aisle_width": (3.0, 3.0)},
        {"near_lateral_offset": (2.0, 2.0), "parallel_aisle_width": (3.0, 3.0)},
    ):
        env = gym.make("autopark/ParallelParking-v0", config={"scene": scene})
        for seed in range(6):
            env.reset(seed=seed)
            base = env.unwrapped
            assert base.collision_checker.check(*base.rear_axle_pose) == 0, (scene, seed)


def _first_draws_collide(monkeypatch, n: int) -> list:
    """Make the env's first ``n`` scene draws start on the goal, inside the parked row
    (each still drawn from the episode's generator); return the scenes handed out."""
    real, handed = env_module.generate_scene, []

    def drawn(kind, rng, vehicle, config, start):
        scene = real(kind, rng, vehicle, config, start)
        if len(handed) < n:
            x, y, _ = scene.goal
            scene = dataclasses.replace(scene, start=(x, y - 0.5, 0.0))
        handed.append(scene)
        return scene

    monkeypatch.setattr(env_module, "generate_scene", drawn)
    return handed


def test_a_start_in_collision_is_drawn_again_from_the_episode_generator(monkeypatch):
    handed = _first_draws_collide(monkeypatch, 2)
    env = gym.make("autopark/ParallelParking-v0")
    env.reset(seed=3)
    base = env.unwrapped
    assert len(handed) == 3 and base.scene is handed[2]
    assert base.collision_checker.check(*base.rear_axle_pose) == 0
    rng = np.random.default_rng(3)  # the episode's generator: the third draw from it
    third = [generate_scene("parallel", rng, DEFAULT_CAR, SceneConfig(), "near") for _ in "abc"]
    assert base.scene.start == third[2].start and base.scene.slot == third[2].slot


def test_no_free_start_in_max_draws_raises_naming_the_scene_keys(monkeypatch):
    handed = _first_draws_collide(monkeypatch, 10**6)
    monkeypatch.setattr(env_module, "MAX_START_DRAWS", 3)
    env = gym.make("autopark/ParallelParking-v0")
    with pytest.raises(ValueError, match="scene.near_yaw_offset_deg.*parallel_aisle_width"):
        env.reset(seed=0)
    assert len(handed) == 3


def test_a_car_too_wide_for_an_aisle_is_rejected_at_construction_and_reset():
    with pytest.raises(ValueError, match="scene.parallel_aisle_width must start above 3.4 m"):
        EnvConfig.from_dict(
            {"vehicle": {"width": 3.0}, "scene": {"parallel_aisle_width": (3.3, 9.0)}}
        )
    narrow_perpendicular = {
        "vehicle": {"width": 2.2},
        "scene": {"perpendicular_aisle_width": (2.5, 2.5)},
    }
    env = gym.make("autopark/ParallelParking-v0", config=narrow_perpendicular)
    with pytest.raises(ValueError, match="scene.perpendicular_aisle_width"):
        env.reset(seed=0, options={"kind": "perpendicular"})


def test_lidar_perception_with_a_sensor_in_the_ground_band_is_rejected_at_construction():
    with pytest.raises(ValueError, match="config.lidar mount_height must exceed 0.2 m"):
        EnvConfig.from_dict({"perception": "lidar", "lidar": {"mount_height": 0.15}})
    EnvConfig.from_dict({"expose_scan": "info", "lidar": {"mount_height": 0.15}})  # no perception
    low = {"mount_height": 0.3, "azimuth_resolution_deg": 2.0}  # just above the band
    env = gym.make("autopark/ParallelParking-v0", config={"perception": "lidar", "lidar": low})
    env.reset(seed=0)


def test_a_turning_radius_beyond_the_row_keeps_the_start_inside_the_bounds():
    # max_steer 0.1 rad: R = 26 m, so the perpendicular 'near' start lies past the row.
    env = gym.make("autopark/PerpendicularParking-v0", config={"vehicle": {"max_steer": 0.1}})
    for seed in range(3):
        env.reset(seed=seed)
        base = env.unwrapped
        assert base.collision_checker.check(*base.rear_axle_pose) == 0


# Inputs -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "action",
    [
        np.array([0.5 + 1j, 0.0]),
        ["0.5", "0.1"],
        np.array(["0.5", "0.1"]),
        np.array([True, False]),
        np.array([0.5, None], dtype=object),
    ],
    ids=["complex", "strings", "string-array", "bools", "objects"],
)
def test_actions_that_are_not_real_numbers_are_rejected(action):
    env = gym.make("autopark/ParallelParking-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must hold real numbers"):
        env.step(action)


def test_integer_and_float32_actions_are_taken():
    env = gym.make("autopark/ParallelParking-v0")
    env.reset(seed=0)
    env.step(np.array([1, 0], dtype=np.int64))
    env.step(np.array([0.5, 0.1], dtype=np.float32))


@pytest.mark.parametrize("options", [5, "kind", [("kind", "parallel")], 1.5])
def test_reset_options_that_are_not_a_dict_are_rejected(options):
    env = gym.make("autopark/ParallelParking-v0")
    with pytest.raises(ValueError, match="reset options must be a dict"):
        env.reset(seed=0, options=options)


def test_reset_options_with_bad_values_or_mixed_keys_are_named():
    env = gym.make("autopark/ParallelParking-v0")
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['1', 'x'\]"):
        env.reset(seed=0, options={1: 2, "x": 3, "kind": "parallel"})
    with pytest.raises(ValueError, match="options\\['start'\\]"):
        env.reset(seed=0, options={"start": ["near"]})


def test_info_shares_no_object_between_steps_between_scans():
    from gymnasium.utils.passive_env_checker import data_shares_objects

    config = {
        "expose_scan": "info",
        "perception": "lidar",
        "lidar_rate_hz": 2.0,
        "lidar": {"azimuth_resolution_deg": 2.0},
    }
    env = autopark_env.env.ParkingEnv(config)
    _, info = env.reset(seed=0)
    infos = [info] + [env.step(np.zeros(2, dtype=np.float32))[4] for _ in range(3)]
    for a, b in zip(infos[:-1], infos[1:], strict=True):
        assert not data_shares_objects(a, b)
