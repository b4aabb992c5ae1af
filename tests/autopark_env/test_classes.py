"""Each return's height class (autopark_env.perception.classes): one pass shared by the
pipeline, the exposed scan and the expert's map."""

import numpy as np
import pytest

from autopark_env.env import ParkingEnv
from autopark_env.lidar import HDL32E, LidarConfig
from autopark_env.perception import (
    PerceptionConfig,
    classify_points,
    height_filter,
    perceive,
    region_of_interest,
    select_in_roi,
)
from autopark_env.perception.classes import (
    ABOVE,
    GROUND,
    KERB,
    MARKING,
    NO_RETURN,
    OBSTACLE,
    with_classes,
)
from autopark_env.scenarios import generate_scene
from autopark_env.vehicle_params import DEFAULT_CAR


def test_each_band_gets_its_class():
    # z_ground = -2: heights 0.01 (ground), 0.01 bright (paint), 0.1 (kerb), 0.2 (kerb: the
    # band is closed above), 0.21 and 1.99 (obstacle), 2.0 (above: the filter is open).
    pts = np.array(
        [
            [1, 0, -1.99, 0.1],
            [1, 0, -1.99, 0.9],
            [1, 0, -1.9, 0.1],
            [1, 0, -1.8, 0.1],
            [1, 0, -1.79, 0.1],
            [1, 0, -0.01, 0.1],
            [1, 0, 0.0, 0.1],
            [0, 0, 0, 0],
            [np.nan, 0, -1.0, 0.1],
        ]
    )
    classes = classify_points(pts, -2.0, 0.0, low_margin=0.05, ground_margin=0.2)
    assert classes.dtype == np.uint8
    expected = [GROUND, MARKING, KERB, KERB, OBSTACLE, OBSTACLE, ABOVE, NO_RETURN, NO_RETURN]
    assert classes.tolist() == expected
    # Without an intensity column nothing is paint.
    assert classify_points(pts[:2, :3], -2.0).tolist() == [GROUND, GROUND]


def test_bad_arguments_are_named():
    pts = np.zeros((3, 4))
    with pytest.raises(ValueError, match="low_margin"):
        classify_points(pts, -2.0, low_margin=0.3, ground_margin=0.2)
    with pytest.raises(ValueError, match="z_max"):
        classify_points(pts, -2.0, z_max=-1.9)
    with pytest.raises(ValueError, match="shape"):
        classify_points(np.zeros((3, 2)), -2.0)
    with pytest.raises(ValueError, match="z_ground"):
        classify_points(pts, float("nan"))
    assert classify_points(np.zeros((0, 4)), -2.0).shape == (0,)


def _scan(seed=3, kind="perpendicular"):
    scene = generate_scene(kind, np.random.default_rng(seed), DEFAULT_CAR)
    lidar = HDL32E(LidarConfig())
    pose = lidar.sensor_pose(scene.start)
    return lidar.scan(scene, pose, np.random.default_rng(seed)), pose


def test_the_roi_over_the_classes_is_the_papers_roi_and_height_filter():
    points, pose = _scan()
    cfg = PerceptionConfig()
    classes = classify_points(points, -pose[2], cfg.z_max)
    obstacles, kerbs, n_roi = select_in_roi(
        points, classes, (cfg.roi_back, cfg.roi_front, cfg.roi_right, cfg.roi_left)
    )
    roi = region_of_interest(points, cfg.roi_left, cfg.roi_right, cfg.roi_front, cfg.roi_back)
    assert n_roi == len(roi)
    kept = height_filter(roi, -pose[2], cfg.z_max, cfg.ground_margin)
    np.testing.assert_array_equal(points[obstacles], kept)
    low = roi[(roi[:, 2] > -pose[2] + 0.05) & (roi[:, 2] < -pose[2] + cfg.ground_margin)]
    np.testing.assert_array_equal(points[kerbs], low)
    assert len(kept) > 1000 and len(low) > 10


@pytest.mark.parametrize("perception", ["lidar", "ground_truth"])
def test_the_exposed_scan_carries_the_pipelines_classes(perception):
    env = ParkingEnv(
        {"kind": "perpendicular", "perception": perception, "expose_scan": "observation"}
    )
    obs, _ = env.reset(seed=5)
    scan = env.layout.decode(obs).lidar_points
    assert scan.shape[1] == 5 and len(scan) > 20000
    assert np.all(scan[:, 4] >= GROUND)  # padding dropped, every row a return
    pose = env.lidar.sensor_pose(env.vehicle.rear_axle_pose)
    expected = classify_points(scan[:, :4], -pose[2])
    np.testing.assert_array_equal(scan[:, 4], expected)
    np.testing.assert_array_equal(perceive(scan[:, :4], pose).classes, expected)
    assert env.observation_space["lidar"].shape == (env.layout.max_points, 5)
    assert env.observation_space.contains(obs)


def test_with_classes_appends_the_class_column_and_names_bad_input():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(500, 4)).astype(np.float32)
    classes = rng.integers(0, 6, 500).astype(np.uint8)
    rows = with_classes(points, classes)
    assert rows.dtype == np.float32 and rows.shape == (500, 5)
    np.testing.assert_array_equal(rows[:, :4], points)
    np.testing.assert_array_equal(rows[:, 4], classes.astype(np.float32))
    assert with_classes(points[:0], classes[:0]).shape == (0, 5)
    with pytest.raises(ValueError, match="points must be"):
        with_classes(points.astype(np.float64), classes)
    with pytest.raises(ValueError, match="classes must be"):
        with_classes(points, classes[:-1])
