"""Moving obstacles: drawn with the scene, moved by the env, seen by the LiDAR, counted apart."""

import math
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest

import autopark_env  # noqa: F401  (registers the envs)
from autopark_env import DEFAULT_CAR
from autopark_env.lidar import HDL32E, LidarConfig, reference_scan
from autopark_env.movers import MoverSim, MovingCarSpec, PedestrianSpec
from autopark_env.scenarios import SceneConfig, generate_scene
from autopark_env.scene import Cylinder


def _static(scene):
    return replace(scene, movers=())


@pytest.mark.parametrize("kind", ["parallel", "perpendicular"])
@pytest.mark.parametrize("start", ["near", "search"])
def test_movers_are_drawn_after_the_static_scene(kind, start):
    for seed in range(5):
        plain = generate_scene(kind, np.random.default_rng(seed), DEFAULT_CAR, start=start)
        cfg = SceneConfig(movers=("pedestrian", "car"))
        moving = generate_scene(kind, np.random.default_rng(seed), DEFAULT_CAR, cfg, start=start)
        assert plain.movers == ()
        assert _static(moving) == plain, "asking for movers leaves the static scene as drawn"
        ped, car = moving.movers
        assert isinstance(ped, PedestrianSpec) and isinstance(car, MovingCarSpec)
        assert 0.8 <= ped.speed <= 1.5 and 2.0 <= car.speed <= 4.0
        top = moving.row_depth + moving.aisle_width
        assert moving.row_depth < min(ped.y_from, ped.y_to) < max(ped.y_from, ped.y_to) < top
        assert car.y + car.body.width / 2 < top and car.x_from > moving.bounds[1] > car.x_to


def test_the_moving_family_turns_them_on():
    cfg = SceneConfig(family="moving")
    assert cfg.movers == ("pedestrian", "car")
    assert SceneConfig().movers == () and SceneConfig().parallel_aisle_width == (5.0, 7.0)
    assert SceneConfig(family="decoys", movers=("pedestrian",)).movers == ("pedestrian",)


@pytest.mark.parametrize(
    "movers, fragment",
    [
        (("bicycle",), "scene.movers"),
        ("pedestrian", "scene.movers"),
        (("car", "car"), "scene.movers"),
        (3, "scene.movers"),
    ],
)
def test_bad_movers_name_the_key(movers, fragment):
    with pytest.raises(ValueError, match=fragment):
        SceneConfig(movers=movers)
    with pytest.raises(ValueError, match=fragment):
        gym.make("autopark/Parking-v0", config={"scene": {"movers": movers}})


def _trajectory(seed, steps=120):
    env = gym.make("autopark/Parking-v0", config={"scene": {"family": "moving"}, "start": "search"})
    env.reset(seed=seed)
    out = []
    for _ in range(steps):
        env.step(np.array([0.4, 0.0], dtype=np.float32))
        out.append(env.unwrapped.movers.rectangles().copy())
    env.close()
    return out


def test_same_seed_same_movers_bit_for_bit():
    a, b, c = _trajectory(4), _trajectory(4), _trajectory(5)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert any(len(x) for x in a), "a mover shows up within 12 s"
    assert not all(x.shape == y.shape and np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def _scene():
    return generate_scene("parallel", np.random.default_rng(0), DEFAULT_CAR, start="search")


def test_lidar_hits_a_mover_where_it_is_at_scan_time():
    scene = _scene()
    lidar = HDL32E(LidarConfig(range_noise_std=0.0, dropout=0.0))
    pose = lidar.sensor_pose(scene.start)
    # A pedestrian 6 m straight ahead of the sensor, in the aisle, then 1.5 m further on.
    results = []
    c, s = math.cos(pose[3]), math.sin(pose[3])
    for ahead in (6.0, 7.5):
        person = Cylinder(
            pose[0] + ahead * c, pose[1] + ahead * s, 0.3, 0.0, 1.7, "pedestrian", 0.25
        )
        cast = lidar.cast(scene, pose, movers=((), (person,)))
        column = 0  # straight ahead
        n_static = len(lidar._primitives(scene))
        # The -8 deg laser meets the pedestrian about 1 m above the ground.
        beam = int(np.argmin(np.abs(np.asarray(lidar.config.elevation_angles_deg) - (-8.0))))
        assert cast.hit_id[beam, column] == n_static, "the ray ahead hits the pedestrian"
        horizontal = cast.range[beam, column] * math.cos(
            math.radians(lidar.config.elevation_angles_deg[beam])
        )
        assert horizontal == pytest.approx(ahead - 0.3, abs=1e-6)
        ref = reference_scan(scene, pose, lidar.config, columns=[0, 1, 2], movers=((), (person,)))
        np.testing.assert_allclose(ref.range, cast.range[:, :3])
        results.append(horizontal)
    assert results[1] - results[0] == pytest.approx(1.5, abs=1e-6)
    # Without it the same ray runs on.
    assert lidar.cast(scene, pose).range[beam, 0] > results[1] / math.cos(0.1) + 1.0


def test_the_env_scans_movers_at_their_pose_then():
    env = gym.make(
        "autopark/ParallelParking-v0",
        config={"start": "search", "perception": "lidar", "expose_scan": "info"},
    )
    env.reset(seed=0)
    u = env.unwrapped
    x, y, yaw = u.vehicle.rear_axle_pose
    spec = PedestrianSpec(x + 9.0, y - 2.0, y + 2.0, 1.0, 0.0, 0.3, 1.7)
    u.movers = MoverSim((spec,))
    for _ in range(10):
        _, _, _, _, info = env.step(np.array([0.0, 0.0], dtype=np.float32))
    person = u.movers.shapes()[1][0]
    sx, sy, sz, syaw = info["lidar_pose"]
    pts = info["lidar_points"]
    c, s = math.cos(syaw), math.sin(syaw)
    wx = sx + c * pts[:, 0] - s * pts[:, 1]
    wy = sy + s * pts[:, 0] + c * pts[:, 1]
    h = pts[:, 2] + sz
    d = np.hypot(wx - person.x, wy - person.y)
    on_it = (np.abs(d - person.radius) < 0.1) & (h > 0.3) & (h < 1.6)
    assert on_it.sum() > 20, "the scan holds the pedestrian's surface where it stands now"
    env.close()


def test_a_contact_with_a_mover_is_not_a_collision():
    env = gym.make("autopark/ParallelParking-v0", config={"start": "search"})
    env.reset(seed=0)
    u = env.unwrapped
    x, y, yaw = u.vehicle.rear_axle_pose
    front = DEFAULT_CAR.wheelbase + DEFAULT_CAR.front_overhang
    # A pedestrian standing (almost) still in the lane 2 m ahead of the bumper.
    u.movers = MoverSim((PedestrianSpec(x + front + 2.3, y - 0.5, y + 3.0, 0.01, 0.0, 0.3, 1.7),))
    for _ in range(60):
        _, reward, terminated, _, info = env.step(np.array([0.6, 0.0], dtype=np.float32))
        if terminated:
            break
    assert terminated and info["moving_contact"] and not info["collision"]
    assert not info["is_success"] and reward < -4.0  # the crash penalty
    env.close()


def test_ground_truth_lists_movers_at_their_pose():
    env = gym.make("autopark/ParallelParking-v0", config={"start": "search"})
    env.reset(seed=0)
    u = env.unwrapped
    n_static = len(u.scene.obstacle_rectangles())
    x, y, _ = u.vehicle.rear_axle_pose
    u.movers = MoverSim((PedestrianSpec(x + 12.0, y - 1.0, y + 3.0, 1.0, 0.0, 0.3, 1.7),))
    env.step(np.array([0.0, 0.0], dtype=np.float32))
    assert len(u._rects) == n_static + 1
    np.testing.assert_allclose(u._rects[-1, :2], u.movers.rectangles()[0, :2])
    env.close()


def test_the_moving_car_yields_to_the_ego():
    ego = np.array([[0.0, 5.0], [4.3, 5.0], [4.3, 6.8], [0.0, 6.8]])
    body = _scene().cars[0]
    spec = MovingCarSpec(6.5, 30.0, -30.0, 3.0, 0.0, replace(body, x=30.0, y=6.5, yaw=math.pi))
    sim = MoverSim((spec,))
    for _ in range(400):
        sim.step(0.05, ego)
        assert not sim.touches(ego)
    car = sim.shapes()[0][0]
    assert car.x - car.length / 2 > 4.3, "stopped (or backed off) ahead of the ego"
    # The ego moves out of its lane: it drives past.
    away = ego - np.array([0.0, 4.0])
    for _ in range(600):
        sim.step(0.05, away)
    assert sim.shapes() == ([], [])


def test_a_pedestrian_waits_for_a_driving_car_and_never_walks_into_one():
    ego = np.array([[0.0, 5.0], [4.3, 5.0], [4.3, 6.8], [0.0, 6.8]])
    across = PedestrianSpec(2.0, 2.5, 9.0, 1.2, 0.0, 0.3, 1.7)  # its line runs under the car
    sim = MoverSim((across,))
    ys = []
    for _ in range(300):
        sim.step(0.05, ego, 0.0)
        assert not sim.touches(ego)
        people = sim.shapes()[1]
        ys.append(people[0].y if people else None)
    assert 5.0 - 0.3 - 0.1 < ys[40] < 5.0 - 0.3, "it waits just short of a standing car"
    assert ys[-1] is None, "then walks round it and leaves the aisle"
    # Beside the car's front, 0.5 m clear: it waits while the car drives, not once it stands.
    beside = PedestrianSpec(4.3 + 0.5 + 0.3, 2.5, 9.0, 1.2, 0.0, 0.3, 1.7)
    driving, standing = MoverSim((beside,)), MoverSim((beside,))
    for _ in range(150):
        driving.step(0.05, ego, 1.0)
        standing.step(0.05, ego, 0.0)
    assert driving.shapes()[1][0].y < 5.0 and standing.shapes() == ([], [])
