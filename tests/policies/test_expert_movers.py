"""The expert and moving obstacles: it stops for a pedestrian in its way, its map forgets movers."""

import math

import gymnasium as gym
import numpy as np
import pytest

import autopark_env  # noqa: F401  (registers the envs)
from agents.evaluation.records import EpisodeRecord, summarize
from agents.policies.expert import ExpertAgent
from agents.policies.expert.lidar_map import LidarMap, MapConfig
from autopark_env import DEFAULT_CAR
from autopark_env.lidar import HDL32E, LidarConfig
from autopark_env.movers import MoverSim, PedestrianSpec, distance_to_polygon
from autopark_env.scenarios import generate_scene
from autopark_env.scene import Cylinder

CONFIG = {
    "kind": "parallel",
    "start": "search",
    "perception": "lidar",
    "expose_scan": "observation",
    "action_mode": "pedals",
    "localization_noise_m": 0.03,
    "steering_lag_s": 0.1,
    "pedal_lag_s": 0.2,
}


def test_the_expert_stops_for_a_pedestrian_crossing_in_front_and_drives_on():
    env = gym.make("autopark/ParallelParking-v0", config=CONFIG)
    agent = ExpertAgent(env_config=CONFIG)
    obs, _ = env.reset(seed=1)
    agent.reset(1)
    u = env.unwrapped
    x, y, _ = u.vehicle.rear_axle_pose
    front = DEFAULT_CAR.wheelbase + DEFAULT_CAR.front_overhang
    row, top = u.scene.row_depth, u.scene.row_depth + u.scene.aisle_width
    # Slowly across the car's lane, 6 m ahead of its bumper: in its way for some 5 s.
    u.movers = MoverSim(
        (PedestrianSpec(x + front + 6.0, row + 0.3, top - 0.3, 0.5, 0.0, 0.3, 1.7),)
    )
    gaps, speeds = [], []
    for _ in range(150):
        action, _ = agent.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        assert not info["moving_contact"] and not info["collision"]
        ego = u.collision_checker.corners(*u.vehicle.rear_axle_pose)
        for p in u.movers.shapes()[1]:
            gaps.append(distance_to_polygon(p.x, p.y, ego) - p.radius)
        speeds.append(u.vehicle.speed)
        assert not terminated
    assert min(gaps) > 0.3, "it kept its distance"
    assert min(speeds[30:100]) < 0.05, "it stopped for the pedestrian"
    assert speeds[-1] > 0.5, "and drove on once the way was clear"
    assert any("waiting" in text for _, text in agent.events)
    env.close()


def _scan(lidar, scene, pose, people, seed):
    return lidar.scan(scene, pose, np.random.default_rng(seed), movers=((), people))


def test_the_map_forgets_where_a_mover_was():
    scene = generate_scene("parallel", np.random.default_rng(0), DEFAULT_CAR, start="search")
    config = LidarConfig()
    lidar = HDL32E(config)
    pose = lidar.sensor_pose(scene.start)
    c, s = math.cos(pose[3]), math.sin(pose[3])
    first = np.array([pose[0] + 7.0 * c, pose[1] + 7.0 * s])
    second = first + np.array([-s, c]) * 1.5  # it walked 1.5 m across the aisle
    people = [Cylinder(*p, 0.3, 0.0, 1.7, "pedestrian", 0.25) for p in (first, second)]

    def mapped(clear: bool) -> np.ndarray:
        lidar_map = LidarMap(MapConfig(clear_every=1))
        lidar_map.add_scan(_scan(lidar, scene, pose, (people[0],), 1), pose)
        lidar_map.add_scan(
            _scan(lidar, scene, pose, (people[1],), 2), pose, config if clear else None
        )
        return lidar_map.obstacle_points()

    kept, cleared = mapped(False), mapped(True)
    near = lambda pts, p: np.hypot(*(pts - p).T) < 0.45  # noqa: E731
    assert near(kept, first).sum() > 10, "without clearing, the old position stays"
    assert near(cleared, first).sum() == 0, "cleared: nothing where it stood"
    assert near(cleared, second).sum() > 10, "where it stands now is mapped"
    static = ~near(kept, first) & ~near(kept, second)
    assert len(cleared) - near(cleared, second).sum() >= 0.99 * static.sum(), "the lot stays"
    # By default only every clear_every-th scan clears: the map's second scan does not.
    lidar_map = LidarMap()
    lidar_map.add_scan(_scan(lidar, scene, pose, (people[0],), 1), pose)
    lidar_map.add_scan(_scan(lidar, scene, pose, (people[1],), 2), pose, config)
    assert near(lidar_map.obstacle_points(), first).sum() > 10
    with pytest.raises(ValueError, match="clear_every"):
        MapConfig(clear_every=0)


def test_a_static_lot_keeps_every_cell_when_the_map_clears():
    # Driving along the aisle, every scan clearing, each scan placed through a pose 3 cm off
    # (localisation noise): rays grazing a car's face then miss its returns of other scans
    # and return far beyond. A static lot must keep every cell all the same.
    scene = generate_scene("perpendicular", np.random.default_rng(1), DEFAULT_CAR, start="search")
    config = LidarConfig()
    lidar = HDL32E(config)
    x0, y0, yaw = scene.start
    maps = LidarMap(MapConfig(clear_every=1)), LidarMap()
    grazing = LidarMap(MapConfig(clear_every=1, clear_lateral=1e-9))
    for k in range(30):
        pose = lidar.sensor_pose((x0 + 0.7 * k * math.cos(yaw), y0 + 0.7 * k * math.sin(yaw), yaw))
        rng = np.random.default_rng(k)
        scan = lidar.scan(scene, pose, rng)
        noisy = (pose[0] + rng.normal(0, 0.03), pose[1] + rng.normal(0, 0.03), *pose[2:])
        maps[0].add_scan(scan, noisy, config)
        maps[1].add_scan(scan, noisy)
        grazing.add_scan(scan, noisy, config)
    cleared, kept = (m.obstacle_points() for m in maps)
    assert len(kept) > 10_000
    np.testing.assert_array_equal(cleared, kept)
    # Without the lateral test the same drive empties cells of the parked cars.
    assert len(grazing.obstacle_points()) < len(kept) - 20


def test_records_count_moving_contacts_and_old_ones_load():
    base = {
        "agent": "expert",
        "env_id": "autopark/Parking-v0",
        "seed": 0,
        "kind": "parallel",
        "slot_length_m": 7.0,
        "slot_min_length_m": 6.0,
        "slot_tightness": 1.1,
        "success": False,
        "collision": False,
        "out_of_bounds": False,
        "truncated": False,
        "final_position_error_m": 1.0,
        "final_heading_error_deg": 1.0,
        "max_tracking_error_m": 0.1,
        "time_to_park_s": math.nan,
        "path_length_m": 10.0,
        "gear_shifts": 0,
        "planning_time_s": 0.1,
        "decision_time_ms": 5.0,
        "steps": 10,
        "sim_time_s": 1.0,
        "wall_time_s": 1.0,
        "scene_key": [],
    }
    old = EpisodeRecord.from_dict(base)
    assert old.moving_contact is None
    hit = EpisodeRecord.from_dict({**base, "moving_contact": True})
    summary = summarize([old, hit, EpisodeRecord.from_dict({**base, "moving_contact": False})])
    assert summary["moving_contacts"] == 1 and summary["collisions"] == 0
    assert summary["moving_contact_rate"] == 1 / 3
