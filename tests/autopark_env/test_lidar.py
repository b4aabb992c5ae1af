"""The simulated HDL-32E: agreement with the per-ray oracle, known geometry, noise, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopark_env.geometry import points_in_polygon
from autopark_env.lidar import (
    CABIN_WIDTH_RATIO,
    HDL32E,
    HDL32E_ELEVATIONS_DEG,
    LidarConfig,
    reference_scan,
    scene_primitives,
)
from autopark_env.scenarios import generate_scene
from autopark_env.scene import INTENSITY, Box, Cylinder, ParkedCar, Scene, Slot
from autopark_env.vehicle_params import DEFAULT_CAR

NOISELESS = LidarConfig(range_noise_std=0.0, dropout=0.0, intensity_noise_std=0.0)


def _scene(cars=(), boxes=(), cylinders=()) -> Scene:
    return Scene(
        kind="parallel",
        cars=tuple(cars),
        boxes=tuple(boxes),
        cylinders=tuple(cylinders),
        slot=Slot(0.0, 0.0, 0.0, 1.0, 1.0, "parallel"),
        goal=(0.0, 0.0, 0.0),
        start=(0.0, 0.0, 0.0),
        bounds=(-50.0, 50.0, -50.0, 50.0),
        row_depth=2.0,
        aisle_width=6.0,
    )


def _car(x, y, yaw, **kw) -> ParkedCar:
    values = dict(
        length=4.4,
        width=1.8,
        height=1.5,
        body_height=0.9,
        clearance=0.16,
        cabin_length=2.2,
        cabin_offset=0.3,
        paint=0.5,
    )
    values.update(kw)
    return ParkedCar(x=x, y=y, yaw=yaw, **values)


def test_elevations_are_the_hdl32e_datasheet_angles():
    assert len(HDL32E_ELEVATIONS_DEG) == 32
    assert HDL32E_ELEVATIONS_DEG[0] == -30.67 and HDL32E_ELEVATIONS_DEG[-1] == 10.67
    assert np.allclose(np.diff(HDL32E_ELEVATIONS_DEG), 4 / 3, atol=0.011)
    cfg = LidarConfig()
    assert cfg.n_azimuth == 2169 and cfg.n_beams * cfg.n_azimuth == 69408


@pytest.mark.parametrize("kind", ["parallel", "perpendicular"])
@pytest.mark.parametrize("seed", [3, 11])
def test_fast_caster_matches_reference_on_random_scenes(kind, seed):
    rng = np.random.default_rng(seed)
    scene = generate_scene(kind, rng, DEFAULT_CAR, start="search" if seed % 2 else "near")
    lidar = HDL32E(NOISELESS)
    # A random pose in the aisle, any heading: exercises sectors across the wrap-around.
    x = rng.uniform(scene.bounds[0] + 10, scene.bounds[1] - 10)
    pose = lidar.sensor_pose((x, scene.row_depth + 2.0, rng.uniform(-math.pi, math.pi)))
    fast = lidar.cast(scene, pose)
    cols = np.arange(int(rng.integers(0, 17)), NOISELESS.n_azimuth, 17)
    ref = reference_scan(scene, pose, NOISELESS, columns=cols)
    assert np.array_equal(fast.hit_id[:, cols], ref.hit_id)
    hit = np.isfinite(ref.range)
    assert np.array_equal(np.isfinite(fast.range[:, cols]), hit)
    assert np.allclose(fast.range[:, cols][hit], ref.range[hit], rtol=0, atol=1e-9)
    assert np.array_equal(fast.intensity[:, cols], ref.intensity)
    # The scene is not trivially ground: cars, markings and sidewalk objects are all hit.
    prims = scene_primitives(scene)
    kinds_hit = {int(prims[i, 0]) for i in np.unique(ref.hit_id) if i >= 0}
    assert {0, 2} <= kinds_hit


def test_lowest_beam_meets_flat_ground_where_trigonometry_says():
    lidar = HDL32E(NOISELESS)
    cast = lidar.cast(_scene(), (0.0, 0.0, 2.0, 0.3))
    horizontal = cast.range[0] * math.cos(math.radians(-30.67))
    expected = 2.0 / math.tan(math.radians(30.67))
    assert expected == pytest.approx(3.372, abs=1e-3)  # the paper's "3.4 m"
    assert np.allclose(horizontal, expected, atol=1e-9)
    # Upward beams see nothing on an empty lot; every downward one sees the ground.
    up = np.asarray(HDL32E_ELEVATIONS_DEG) >= 0
    assert np.isinf(cast.range[up]).all()
    assert (cast.hit_id[~up] == -1).all()


def test_wall_at_known_distance_gives_right_ranges_and_beam_rings():
    # A 3 m high wall whose face is 10 m ahead of a sensor 2 m up.
    wall = Box(10.15, 0.0, 0.0, 0.3, 40.0, 3.0, "wall", INTENSITY["wall"])
    lidar = HDL32E(NOISELESS)
    cast = lidar.cast(_scene(boxes=[wall]), (0.0, 0.0, 2.0, 0.0))
    el = np.radians(HDL32E_ELEVATIONS_DEG)
    z_at_wall = 2.0 + 10.0 * np.tan(el)
    on_wall = (z_at_wall >= 0.0) & (z_at_wall <= 3.0)
    # Beams that reach the ground before the wall, and those passing over it, miss it:
    # atan(-2 / 10) = -11.31 deg to atan(1 / 10) = 5.71 deg holds -10.67 ... 5.33: 13 beams.
    assert on_wall.sum() == 13
    col0 = cast.range[:, 0]
    assert np.allclose(col0[on_wall], 10.0 / np.cos(el[on_wall]), atol=1e-9)
    assert (cast.hit_id[on_wall, 0] == 0).all()
    assert (cast.hit_id[~on_wall & (el < 0), 0] == -1).all()
    assert np.isinf(col0[~on_wall & (el > 0)]).all()
    assert np.allclose(cast.intensity[on_wall, 0], INTENSITY["wall"])
    # Off-axis columns: range grows as 1 / cos(azimuth).
    az = lidar.config.azimuths()
    j = 60
    beam = int(np.flatnonzero(on_wall)[-1])
    assert cast.range[beam, j] == pytest.approx(10.0 / math.cos(az[j]) / math.cos(el[beam]))


def test_car_shape_body_cabin_and_ground_under_the_body():
    # A parked car broadside, its near side 3.3 m to the right of the sensor.
    car = _car(0.0, -4.2, 0.0)
    scene = _scene(cars=[car])
    lidar = HDL32E(NOISELESS)
    pose = (0.0, 0.0, 2.0, 0.0)
    pts = lidar.scan(scene, pose, np.random.default_rng(0))
    world = pts[:, :3] + np.array([0.0, 0.0, 2.0])
    on_car = points_in_polygon(world[:, :2], car.polygon())
    z = world[on_car, 2]
    # Roof and bonnet tops, and side faces; nothing between clearance and the ground...
    assert np.isclose(z, car.height, atol=1e-4).any()
    assert np.isclose(z, car.body_height, atol=1e-4).any()
    assert not ((z > 1e-6) & (z < car.clearance - 1e-6)).any()
    # ... except the ground itself, seen under the body by the lowest beams.
    assert (np.abs(z) < 1e-6).any()
    # The cabin is narrower than the body: no roof return beyond its half width.
    roof = world[on_car & np.isclose(world[:, 2], car.height, atol=1e-4)]
    assert np.abs(roof[:, 1] - car.y).max() <= CABIN_WIDTH_RATIO * car.width / 2 + 1e-6
    assert np.allclose(pts[on_car & (world[:, 2] > 0.1), 3], car.paint)


def test_markings_trees_and_poles_have_their_intensity():
    mark = Box(6.0, 0.0, 0.0, 0.5, 4.0, 0.0, "marking", INTENSITY["marking"])
    trunk = Cylinder(0.0, 8.0, 0.3, 0.0, 2.6, "trunk", INTENSITY["bark"])
    crown = Cylinder(0.0, 8.0, 1.8, 2.6, 6.0, "crown", INTENSITY["foliage"])
    pole = Cylinder(-6.0, 0.0, 0.1, 0.0, 5.0, "pole", INTENSITY["metal"])
    lidar = HDL32E(NOISELESS)
    pts = lidar.scan(
        _scene(boxes=[mark], cylinders=[trunk, crown, pole]),
        (0, 0, 2.0, 0.0),
        np.random.default_rng(0),
    )
    x, y, z, i = pts.T
    in_mark = (np.abs(x - 6.0) < 0.25) & (np.abs(y) < 2.0) & (np.abs(z + 2.0) < 1e-6)
    assert in_mark.sum() > 10 and np.allclose(i[in_mark], INTENSITY["marking"])
    assert np.allclose(i[(np.abs(z + 2.0) < 1e-6) & ~in_mark], INTENSITY["asphalt"])
    near_trunk = np.hypot(x, y - 8.0) < 0.31
    assert np.allclose(i[near_trunk & (z < 0.5)], INTENSITY["bark"])
    crown_hits = (z > 0.65) & (np.hypot(x, y - 8.0) < 1.81)  # the crown, above the sensor
    assert crown_hits.sum() > 10 and np.allclose(i[crown_hits], INTENSITY["foliage"])
    pole_hits = (np.hypot(x + 6.0, y) < 0.11) & (z > -1.99)
    assert pole_hits.sum() > 10 and np.allclose(i[pole_hits], INTENSITY["metal"])


def test_sensor_pose_mount_and_sensor_frame():
    lidar = HDL32E(LidarConfig())
    assert lidar.sensor_pose((1.0, 2.0, math.pi / 2)) == pytest.approx((1.0, 3.3, 2.0, math.pi / 2))
    # A car heading +y sees a wall at world y = 13.3 straight ahead in its own frame.
    wall = Box(0.0, 13.45, 0.0, 40.0, 0.3, 3.0, "wall", 0.35)
    lidar = HDL32E(NOISELESS)
    pose = lidar.sensor_pose((0.0, 2.0, math.pi / 2))
    pts = lidar.scan(_scene(boxes=[wall]), pose, np.random.default_rng(0))
    ahead = pts[np.abs(pts[:, 1]) < 0.05]
    assert pts.dtype == np.float32 and pts.shape[1] == 4
    assert np.isclose(ahead[ahead[:, 2] > -1.9, 0].max(), 10.0, atol=1e-4)
    assert np.isclose(pts[:, 2].min(), -2.0, atol=1e-5)  # the ground 2 m below


def test_noise_dropout_and_range_limits():
    cfg = LidarConfig(
        range_noise_std=0.02, dropout=0.1, intensity_noise_std=0.0, min_range=4.0, max_range=30.0
    )
    lidar = HDL32E(cfg)
    pose = (0.0, 0.0, 2.0, 0.0)
    exact = lidar.cast(_scene(), pose)
    pts = lidar.scan(_scene(), pose, np.random.default_rng(1))
    r = np.linalg.norm(pts[:, :3], axis=1)
    n_true = int(((exact.range >= 4.0) & (exact.range <= 30.0)).sum())
    assert abs(pts.shape[0] / n_true - 0.9) < 0.01
    assert r.min() > 4.0 - 0.2 and r.max() < 30.0 + 0.2
    # Range noise along the ray: the ground's z spreads by noise * sin(elevation).
    el = np.arcsin(pts[:, 2] / r)
    ring = pts[np.abs(np.degrees(el) + 10.67) < 0.3]
    assert ring.shape[0] > 1500
    true_r = 2.0 / math.sin(math.radians(10.67))
    assert np.std(np.linalg.norm(ring[:, :3], axis=1) - true_r) == pytest.approx(0.02, rel=0.1)


def test_scan_is_deterministic_under_a_seed():
    scene = generate_scene("perpendicular", np.random.default_rng(5), DEFAULT_CAR)
    lidar = HDL32E(LidarConfig())
    pose = lidar.sensor_pose(scene.start)
    a = lidar.scan(scene, pose, np.random.default_rng(42))
    b = HDL32E(LidarConfig()).scan(scene, pose, np.random.default_rng(42))
    c = lidar.scan(scene, pose, np.random.default_rng(43))
    assert np.array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"min_range": -1.0}, "min_range"),
        ({"max_range": -5.0}, "max_range"),
        ({"min_range": 50.0, "max_range": 40.0}, "min_range"),
        ({"range_noise_std": float("nan")}, "range_noise_std"),
        ({"dropout": 1.0}, "dropout"),
        ({"elevation_angles_deg": (0.0, -1.0)}, "increasing"),
        ({"elevation_angles_deg": ()}, "at least one"),
        ({"azimuth_resolution_deg": 0.0}, "azimuth_resolution_deg"),
        ({"mount_height": 0.0}, "mount_height"),
    ],
)
def test_bad_config_raises_naming_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LidarConfig(**kwargs)


def test_bad_inputs_raise_clear_errors():
    lidar = HDL32E(LidarConfig())
    scene = _scene()
    with pytest.raises(ValueError, match="sensor_pose"):
        lidar.scan(scene, (0.0, float("nan"), 2.0, 0.0), np.random.default_rng(0))
    with pytest.raises(ValueError, match="sensor_pose"):
        lidar.scan(scene, (0.0, 0.0, 2.0), np.random.default_rng(0))
    with pytest.raises(ValueError, match="above the ground"):
        lidar.scan(scene, (0.0, 0.0, -1.0, 0.0), np.random.default_rng(0))
    with pytest.raises(ValueError, match="Generator"):
        lidar.scan(scene, (0.0, 0.0, 2.0, 0.0), 0)
    with pytest.raises(ValueError, match="rear_axle_pose"):
        lidar.sensor_pose((0.0, 0.0))
    # A list of angles from a config dict is accepted and stored as a tuple.
    assert LidarConfig(elevation_angles_deg=[-10, 0, 10]).elevation_angles_deg == (-10.0, 0.0, 10.0)
