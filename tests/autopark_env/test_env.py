"""ParkingEnv: API checkers, determinism, reward, observation decode, success, bad input."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from shapely.geometry import Point, Polygon

import autopark_env
from autopark_env.config import EnvConfig
from autopark_env.env import ParkingEnv
from autopark_env.geometry import rectangle_polygon
from autopark_env.registration import TPCAP_ENV_ID

# The ids that make without a config; autopark/TPCAP-v0 needs a case file, and
# test_env_tpcap.py runs these checks on it.
IDS = tuple(i for i in autopark_env.ENV_IDS if i != TPCAP_ENV_ID)


def _make(env_id="autopark/ParallelParking-v0", **config) -> gym.Env:
    return gym.make(env_id, config=config or None)


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env_without_warnings(env_id):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make(env_id).unwrapped)
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_check_env_without_warnings(env_id):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(gym.make(env_id).unwrapped, warn=True)
    assert [str(w.message) for w in caught] == []


def test_pedal_mode_passes_check_env_with_only_the_action_range_advice():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(_make(action_mode="pedals").unwrapped)
    messages = [str(w.message) for w in caught]
    assert all("symmetric and normalized" in m for m in messages), messages


def test_registry_holds_the_time_limit_and_kinds():
    for env_id, kind in zip(IDS, ("parallel", "perpendicular", "random"), strict=True):
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == 1000
        assert gym.make(env_id).unwrapped.config.kind == kind


def _rollout(env, seed, steps=120):
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, info)]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(
            rng.uniform(-1, 1, 2).astype(np.float32)
        )
        assert env.observation_space.contains(obs)
        out.append((obs, reward, info))
        if terminated or truncated:
            obs, info = env.reset()
    return out


def _assert_same(a, b):
    assert len(a) == len(b)
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        for key in oa:
            np.testing.assert_array_equal(oa[key], ob[key])
        assert ra == rb
        assert ia["rear_axle_pose"] == ib["rear_axle_pose"]
        assert ia["slot"] == ib["slot"]


@pytest.mark.parametrize("env_id", IDS)
def test_two_envs_same_seed_same_rollout(env_id):
    config = {
        "localization_noise_m": 0.05,
        "localization_noise_deg": 0.5,
        "rectangle_noise_m": 0.03,
    }
    a = _rollout(gym.make(env_id, config=config), seed=7)
    b = _rollout(gym.make(env_id, config=config), seed=7)
    _assert_same(a, b)
    c = _rollout(gym.make(env_id, config=config), seed=8, steps=0)
    assert c[0][2]["slot"] != a[0][2]["slot"]


def test_random_kind_draws_both_kinds_and_reset_option_overrides():
    env = gym.make("autopark/Parking-v0")
    kinds = {env.reset(seed=s)[1]["kind"] for s in range(12)}
    assert kinds == {"parallel", "perpendicular"}
    env = gym.make("autopark/ParallelParking-v0")
    assert env.reset(seed=0, options={"kind": "perpendicular"})[1]["kind"] == "perpendicular"
    assert env.reset(seed=0)[1]["kind"] == "parallel"


def test_reset_option_start_overrides_for_one_episode():
    env = ParkingEnv({"kind": "parallel", "start": "near"})
    env.reset(seed=3, options={"start": "search"})
    first_car = min(float(c.polygon()[:, 0].min()) for c in env.scene.cars)
    assert env.vehicle.x < first_car
    env.reset(seed=3)
    assert env.vehicle.x > env.scene.slot.x


def test_config_reads_like_a_highway_env_dict():
    cfg = ParkingEnv({"policy_frequency": 5, "simulation_frequency": 15}).config
    assert cfg["policy_frequency"] == 5.0 and cfg.substeps == 3
    with pytest.raises(KeyError):
        cfg["steering_range"]


def test_config_kind_wins_over_the_id():
    env = gym.make("autopark/ParallelParking-v0", config={"kind": "perpendicular"})
    assert env.reset(seed=1)[1]["kind"] == "perpendicular"


def test_search_start_is_behind_the_row_and_near_start_is_by_the_slot():
    for kind in ("parallel", "perpendicular"):
        env = ParkingEnv({"kind": kind, "start": "search"})
        env.reset(seed=3)
        row = [c for c in env.scene.cars if c.y < env.scene.row_depth]
        front_bumper = (
            env.vehicle.x + env.config.vehicle.wheelbase + env.config.vehicle.front_overhang
        )
        assert front_bumper < min(float(c.polygon()[:, 0].min()) for c in row)
        env = ParkingEnv({"kind": kind, "start": "near"})
        _, info = env.reset(seed=3)
        assert info["position_error_m"] < 12.0
        assert not info["collision"] and env.vehicle.speed == 0.0


def test_step_reward_equals_compute_reward_and_batches_agree():
    env = _make()
    base = env.unwrapped
    obs, info = env.reset(seed=2)
    rng = np.random.default_rng(0)
    ags, dgs, infos, rewards = [], [], [], []
    for _ in range(60):
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2))
        assert reward == base.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        ags.append(obs["achieved_goal"])
        dgs.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(reward)
        if terminated:
            break
    # A crash, and a goal relabelled to the pose reached while standing (HER's relabelling),
    # hand-made, exercise the penalty and the bonus in the batch.
    infos[0] = {**infos[0], "collision": True}
    infos[1] = {**infos[1], "speed": 0.0}
    dgs[1] = ags[1]
    # The stored is_success (judged against the original goal) earns nothing by itself.
    claimed = {**infos[2], "is_success": True}
    assert base.compute_reward(ags[2], dgs[2], claimed) == rewards[2]
    single = [base.compute_reward(a, d, i) for a, d, i in zip(ags, dgs, infos, strict=True)]
    batch_list = base.compute_reward(np.array(ags), np.array(dgs), infos)
    batch_array = base.compute_reward(np.array(ags), np.array(dgs), np.array(infos, dtype=object))
    # Bit-identical, as SB3's check_env and HER require.
    np.testing.assert_array_equal(batch_list, single)
    np.testing.assert_array_equal(batch_array, single)
    rng = np.random.default_rng(1)
    many_a = rng.normal(size=(500, 4)).astype(np.float32)
    many_d = rng.normal(size=(500, 4)).astype(np.float32)
    many_i = [{"collision": bool(rng.integers(2))} for _ in range(500)]
    np.testing.assert_array_equal(
        base.compute_reward(many_a, many_d, many_i),
        [base.compute_reward(a, d, i) for a, d, i in zip(many_a, many_d, many_i, strict=True)],
    )
    assert single[0] == pytest.approx(rewards[0] - base.config.collision_penalty)
    assert single[1] == base.config.success_reward  # at the goal: distance 0, parked
    # highway-env parking's weighted p-norm, recomputed by hand.
    w = np.array(base.config.reward_weights)
    expected = -np.power(np.abs(np.array(ags[5]) - dgs[5]) @ w, base.config.reward_p)
    assert rewards[5] == pytest.approx(expected)


def test_decode_is_the_exact_inverse_of_the_build():
    env = ParkingEnv({"kind": "perpendicular", "observation_rectangles": 6})
    obs, info = env.reset(seed=4)
    for _ in range(8):
        obs, *_, info = env.step(np.array([-0.6, 0.8]))
    dec = env.layout.decode(obs)
    np.testing.assert_allclose(dec.ego_pose[:2], info["rear_axle_pose"][:2], atol=1e-5)
    assert dec.ego_pose[2] == pytest.approx(info["rear_axle_pose"][2], abs=1e-6)
    np.testing.assert_allclose(dec.goal[:2], info["goal"][:2], atol=1e-5)
    assert dec.goal[2] == pytest.approx(info["goal"][2], abs=1e-6)
    assert dec.speed == pytest.approx(info["speed"], abs=1e-6)
    assert dec.steer == pytest.approx(env.vehicle.steering_angle, abs=1e-6)
    assert dec.gear == env.vehicle.gear == -1
    # The K nearest obstacles, ordered by the distance of their outline to the body centre,
    # recomputed independently with shapely.
    truth = env.scene.obstacle_rectangles()
    center = Point(*env.vehicle.position)
    dist = [center.distance(Polygon(rectangle_polygon(*r))) for r in truth]
    nearest = truth[np.argsort(dist, kind="stable")[:6]]
    assert dec.rectangles.shape == (6, 5)
    np.testing.assert_allclose(dec.rectangles[:, [0, 1, 3, 4]], nearest[:, [0, 1, 3, 4]], atol=1e-4)
    dyaw = np.angle(np.exp(1j * (dec.rectangles[:, 2] - nearest[:, 2])))
    np.testing.assert_allclose(dyaw, 0.0, atol=1e-5)
    assert dec.lidar_points.shape == (0, 5) and dec.sensor_pose is None


def test_decode_drops_the_padding():
    env = ParkingEnv({"observation_rectangles": 64})
    obs, _ = env.reset(seed=0)
    n = len(env.scene.obstacle_rectangles())
    assert n < 64
    dec = env.layout.decode(obs)
    assert dec.rectangles.shape == (n, 5)
    tail = obs["observation"][env.layout.rect_offset + 7 * n :]
    assert np.all(tail == 0.0)


def test_localisation_noise_moves_the_pose_but_not_the_relative_geometry():
    env = ParkingEnv({"localization_noise_m": 0.3, "localization_noise_deg": 2.0})
    obs, info = env.reset(seed=5)
    dec = env.layout.decode(obs)
    true = np.array(info["rear_axle_pose"])
    assert np.hypot(*(dec.ego_pose[:2] - true[:2])) > 1e-3
    # Relative to the observed pose, each decoded rectangle sits where the truth is
    # relative to the true pose: sensed geometry is measured from the car.
    truth = env.scene.obstacle_rectangles()

    def rel(pose, pts):
        c, s = math.cos(pose[2]), math.sin(pose[2])
        d = pts - pose[:2]
        return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)

    got = rel(dec.ego_pose, dec.rectangles[:, :2])
    ref = rel(true, truth[:, :2])
    for g in got:
        assert np.min(np.hypot(*(ref - g).T)) < 1e-4
    # The ego block carries the noisy pose, the achieved goal too.
    assert obs["achieved_goal"][0] * env.config.position_scale_m == pytest.approx(
        dec.ego_pose[0], abs=1e-5
    )


def _park_at(env, pose, speed=0.0):
    env.vehicle.set_rear_axle_pose(pose, speed)
    return env.step(np.zeros(env.action_space.shape, dtype=np.float32))


@pytest.mark.parametrize("kind", ["parallel", "perpendicular"])
def test_success_on_hand_built_cases(kind):
    env = ParkingEnv({"kind": kind})
    env.reset(seed=11)
    goal = np.array(env.scene.goal)
    obs, reward, terminated, _, info = _park_at(env, goal)
    assert info["is_success"] and terminated and not info["collision"]
    assert info["position_error_m"] < 1e-9 and info["heading_error_deg"] < 1e-9
    assert reward == pytest.approx(env.config.success_reward, abs=1e-3)
    c, s = math.cos(goal[2]), math.sin(goal[2])
    for pose, why in [
        (goal + [0.25 * c, 0.25 * s, 0.0], "0.25 m off"),
        (goal + [0.0, 0.0, math.radians(4.0)], "4 deg off"),
    ]:
        env.reset(seed=11)
        *_, terminated, _, info = _park_at(env, pose)
        assert not info["is_success"] and not terminated, why
    env.reset(seed=11)
    # Still moving: the car drifts 0.05 m in the step and is not stopped.
    *_, info = _park_at(env, goal - [0.005 * c, 0.005 * s, 0.0], speed=0.3)
    assert not info["is_success"]


def test_success_needs_the_footprint_inside_the_slot():
    env = ParkingEnv({"kind": "parallel", "success_position_m": 2.0})
    env.reset(seed=11)
    goal = np.array(env.scene.goal)
    slot = env.scene.slot
    # Toward the aisle, by more than the slot's margin: within 2 m, but poking out.
    shift = (slot.depth - env.config.vehicle.width) / 2 + 0.1
    *_, info = _park_at(env, goal + [0.0, shift, 0.0])
    assert info["position_error_m"] < 2.0 and not info["collision"]
    assert not info["is_success"]
    env.reset(seed=11)
    *_, info = _park_at(env, goal + [0.0, shift - 0.15, 0.0])
    assert info["is_success"]


def test_collision_with_a_parked_car_is_caught_before_tunnelling():
    env = ParkingEnv({"kind": "parallel", "pedal_lag_s": 0.0})
    env.reset(seed=11)
    env.vehicle.set_rear_axle_pose(env.scene.goal, 0.0)
    polys = [Polygon(p) for p in env.scene.obstacle_polygons()]
    terminated, steps = False, 0
    while not terminated:
        _, reward, terminated, _, info = env.step(np.array([1.0, 0.0]))
        steps += 1
        assert steps < 200
    assert info["collision"] and not info["is_success"]
    assert reward < -env.config.collision_penalty + 1e-9
    footprint = Polygon(env.collision_checker.corners(*env.vehicle.rear_axle_pose))
    hits = [p for p in polys if footprint.intersects(p)]
    assert len(hits) == 1
    # Caught on the first substep of contact: the overlap is shallower than one substep.
    overlap = footprint.intersection(hits[0])
    depth = min(overlap.bounds[2] - overlap.bounds[0], overlap.bounds[3] - overlap.bounds[1])
    assert depth <= abs(env.vehicle.speed) * env.config.simulation_dt + 1e-9


def test_leaving_the_bounds_terminates():
    env = ParkingEnv({"kind": "perpendicular"})
    env.reset(seed=0)
    x_max = env.scene.bounds[1]
    y = env.scene.row_depth + env.scene.aisle_width / 2
    env.vehicle.set_rear_axle_pose((x_max - 6.0, y, 0.0), 2.0)
    terminated = False
    for _ in range(100):
        *_, terminated, _, info = env.step(np.array([1.0, 0.0]))
        if terminated:
            break
    assert terminated and info["out_of_bounds"] and not info["collision"]


def test_out_of_range_actions_are_clipped():
    a, b = ParkingEnv(), ParkingEnv()
    a.reset(seed=1)
    b.reset(seed=1)
    for _ in range(5):
        oa, *_ = a.step(np.array([7.0, -3.0]))
        ob, *_ = b.step(np.array([1.0, -1.0]))
    np.testing.assert_array_equal(oa["observation"], ob["observation"])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("mode", ["acceleration", "pedals"])
def test_non_finite_actions_are_rejected(bad, mode):
    env = ParkingEnv({"action_mode": mode})
    env.reset(seed=0)
    action = env.action_space.sample()
    action[-1] = bad
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(action)


def test_wrong_action_shape_is_rejected():
    env = ParkingEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must have shape \(2,\)"):
        env.step(np.zeros(4))


@pytest.mark.parametrize(
    "config,match",
    [
        ({"kidn": "parallel"}, r"unknown config key\(s\) \['kidn'\]"),
        ({"kind": "diagonal"}, "config.kind"),
        ({"start": "far"}, "config.start"),
        ({"perception": "radar"}, "config.perception"),
        ({"action_mode": "throttle"}, "config.action_mode"),
        ({"expose_scan": "yes"}, "config.expose_scan"),
        ({"policy_frequency": -1}, "config.policy_frequency"),
        ({"simulation_frequency": 25}, "integer multiple"),
        ({"simulation_frequency": 5}, "integer multiple"),
        ({"steering_lag_s": -0.1}, "config.steering_lag_s"),
        ({"localization_noise_m": float("nan")}, "config.localization_noise_m"),
        ({"observation_rectangles": 100}, "config.observation_rectangles"),
        ({"observation_rectangles": 2.5}, "config.observation_rectangles"),
        ({"lidar_rate_hz": 20, "expose_scan": "info"}, "config.lidar_rate_hz"),
        ({"lidar_rate_hz": 0}, "config.lidar_rate_hz"),
        ({"success_position_m": 0}, "config.success_position_m"),
        ({"reward_weights": [1, 2]}, "config.reward_weights"),
        ({"reward_weights": [1, 2, -1, 0]}, r"config.reward_weights\[2\]"),
        ({"screen_width": 10}, "config.screen_width"),
        ({"vehicle": {"lenght": 4.0}}, r"unknown VehicleParams key\(s\) \['lenght'\]"),
        ({"vehicle": {"length": 5.0}}, "length must equal wheelbase"),
        ({"vehicle": {"max_steer": 1.5}}, "max_steer"),
        ({"vehicle": "truck"}, "config.vehicle preset"),
        ({"scene": {"slots": 2}}, r"unknown config.scene key\(s\) \['slots'\]"),
        ({"scene": {"parallel_slot_length": (2.0, 1.5)}}, "parallel_slot_length"),
        ({"lidar": [1, 2]}, "config.lidar must be a dict"),
        ({"lidar": {"max_rnage": 50.0}}, r"unknown config.lidar key\(s\) \['max_rnage'\]"),
    ],
)
def test_bad_config_raises_naming_it(config, match):
    with pytest.raises(ValueError, match=match):
        gym.make("autopark/ParallelParking-v0", config=config)


def test_config_accepts_presets_and_nested_dicts():
    cfg = EnvConfig.from_dict({"vehicle": "tpcap", "scene": {"trees": (0, 0)}})
    assert cfg.vehicle.wheelbase == pytest.approx(2.8)
    assert cfg.scene.trees == (0, 0)
    env = ParkingEnv(cfg)
    env.reset(seed=0)
    assert not any(c.kind == "trunk" for c in env.scene.cylinders)


def test_bad_reset_options_and_render_mode_are_named():
    env = ParkingEnv()
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['seed'\]"):
        env.reset(options={"seed": 1})
    with pytest.raises(ValueError, match="options\\['kind'\\]"):
        env.reset(options={"kind": "diagonal"})
    with pytest.raises(ValueError, match="render_mode"):
        ParkingEnv(render_mode="ascii")


def test_set_display_path_validates():
    env = ParkingEnv()
    env.reset(seed=0)
    env.set_display_path(np.zeros((5, 3)))
    assert env.display_path.shape == (5, 3)
    env.set_display_path(None)
    assert env.display_path is None
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        env.set_display_path(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="finite"):
        env.set_display_path(np.full((2, 3), np.nan))


def test_info_carries_the_documented_keys():
    env = _make()
    _, info = env.reset(seed=0)
    for key in (
        "is_success",
        "collision",
        "out_of_bounds",
        "slot",
        "goal",
        "position_error_m",
        "heading_error_deg",
        "speed",
        "kind",
        "rear_axle_pose",
        "detected_slot",
    ):
        assert key in info
    assert info["detected_slot"] is None
    assert set(info["slot"]) == {"center", "length", "depth", "kind"}
    _, _, _, _, info2 = env.step(env.action_space.sample())
    assert info2["slot"] is not info["slot"]


@pytest.mark.slow
def test_sb3_her_learns_a_few_steps_through_compute_reward():
    """HER relabels goals and calls compute_reward on batches of goals and info dicts."""
    from stable_baselines3 import SAC, HerReplayBuffer

    env = gym.make(
        "autopark/ParallelParking-v0", config={"observation_rectangles": 4}, max_episode_steps=20
    )
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 2, "goal_selection_strategy": "future"},
        learning_starts=40,
        batch_size=16,
        policy_kwargs={"net_arch": [16]},
        seed=0,
        device="cpu",
    )
    model.learn(total_timesteps=64)
    buffer = model.replay_buffer
    assert buffer.size() > 0
    samples = buffer.sample(16)
    assert np.all(np.isfinite(samples.rewards.cpu().numpy()))


@pytest.mark.parametrize("p", [0.5, 0.7, 1.0])
def test_batched_reward_is_bit_identical_for_any_p(p):
    env = ParkingEnv({"reward_p": p})
    rng = np.random.default_rng(2)
    ag = rng.normal(size=(300, 4)).astype(np.float32)
    dg = rng.normal(size=(300, 4)).astype(np.float32)
    infos = [
        {"is_success": bool(rng.integers(2)), "out_of_bounds": bool(rng.integers(2))}
        for _ in range(300)
    ]
    single = [env.compute_reward(a, d, i) for a, d, i in zip(ag, dg, infos, strict=True)]
    np.testing.assert_array_equal(env.compute_reward(ag, dg, infos), single)
    w = np.array(env.config.reward_weights)
    expected = -np.abs(ag[0].astype(float) - dg[0]) @ w
    assert env.compute_reward(ag[0], dg[0], {}) == pytest.approx(-((-expected) ** p))


def test_scan_in_the_observation_decodes_to_the_raw_scan_and_its_pose():
    env = ParkingEnv({"expose_scan": "observation", "lidar_rate_hz": 5})
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    pose0 = env.lidar.sensor_pose(env.vehicle.rear_axle_pose)
    dec = env.layout.decode(obs)
    np.testing.assert_array_equal(dec.lidar_points, env._points)
    assert len(dec.lidar_points) > 1000
    np.testing.assert_allclose(dec.sensor_pose, pose0, atol=1e-5)
    obs, *_ = env.step(np.array([1.0, 0.0]))  # t = 0.1 s: no scan due at 5 Hz
    np.testing.assert_allclose(env.layout.decode(obs).sensor_pose, pose0, atol=1e-5)
    obs, *_ = env.step(np.array([1.0, 0.0]))  # t = 0.2 s: a new scan from the new pose
    dec = env.layout.decode(obs)
    pose2 = env.lidar.sensor_pose(env.vehicle.rear_axle_pose)
    np.testing.assert_allclose(dec.sensor_pose, pose2, atol=1e-5)
    assert pose2[0] > pose0[0]
    np.testing.assert_array_equal(dec.lidar_points, env._points)


def test_scan_in_the_info():
    env = ParkingEnv({"expose_scan": "info"})
    obs, info = env.reset(seed=0)
    assert "lidar" not in obs
    assert info["lidar_points"].shape[1] == 5 and len(info["lidar_pose"]) == 4
    assert info["detected_slot"] is None  # ground-truth perception detects nothing


@pytest.mark.parametrize("mode", ["acceleration", "pedals"])
def test_success_is_reachable_by_driving_through_the_actuators(mode):
    """From 0.8 m ahead of the goal, in the slot, a PD controller reverses onto the goal."""
    env = ParkingEnv({"kind": "parallel", "action_mode": mode})
    env.reset(seed=11)
    gx, gy, gyaw = env.scene.goal
    env.vehicle.set_rear_axle_pose((gx + 0.8, gy, gyaw))
    for _ in range(300):
        v = env.vehicle
        error = gx - v.x  # negative: the goal lies behind
        command = max(-1.0, min(1.0, 1.2 * error - 1.5 * v.speed))
        if mode == "acceleration":
            action = np.array([command, 0.0])
        elif command < 0.0 and v.speed > -0.4:  # reverse gear, some throttle
            action = np.array([100.0 + 120.0 * min(1.0, -command), 0.0, -1.0, 0.0])
        else:  # brake
            action = np.array([0.0, 30.0 + 40.0 * min(1.0, abs(command) + 0.3), -1.0, 0.0])
        *_, terminated, _, info = env.step(action)
        if terminated:
            break
    assert info["is_success"] and not info["collision"], info


def test_restart_from_starts_the_episode_again_at_the_pose():
    env = ParkingEnv({"kind": "parallel", "perception": "ground_truth"})
    with pytest.raises(RuntimeError, match="reset"):
        env.restart_from((0.0, 0.0, 0.0))
    env.reset(seed=4)
    goal = env.scene.goal
    for _ in range(5):
        env.step(np.array([0.5, 0.2], dtype=np.float32))
    obs, info = env.restart_from((goal[0] + 0.5, goal[1], goal[2]))
    assert env.time == 0.0 and env.vehicle.speed == 0.0 and len(env.trail) == 1
    assert env.rear_axle_pose == pytest.approx((goal[0] + 0.5, goal[1], goal[2]))
    assert env.scene.start == pytest.approx((goal[0] + 0.5, goal[1], goal[2]))
    assert info["position_error_m"] == pytest.approx(0.5, abs=0.05)
    assert env.observation_space.contains(obs)
    # The same pose twice gives the same first observation: nothing of the old run leaks.
    again, _ = env.restart_from((goal[0] + 0.5, goal[1], goal[2]))
    assert all(np.array_equal(obs[k], again[k]) for k in obs)
    car = env.scene.cars[0]
    with pytest.raises(ValueError, match="touches an obstacle"):
        env.restart_from((car.x, car.y, car.yaw))
    assert not env.pose_is_free((car.x, car.y, car.yaw)) and env.pose_is_free(goal)
    with pytest.raises(ValueError, match="restart pose"):
        env.restart_from((goal[0], math.nan, 0.0))
