"""Geometry helpers: angle wrapping, footprints, frames, polygon tests."""

import math

import numpy as np
import pytest

from autopark_env import DEFAULT_CAR
from autopark_env.geometry import (
    as_pose,
    body_center_from_pose,
    convex_polygons_intersect,
    footprint_polygon,
    footprint_polygons,
    points_in_polygon,
    pose_from_body_center,
    rectangle_polygon,
    transform_points_from_frame,
    transform_points_to_frame,
    wrap_angle,
)


@pytest.mark.parametrize(
    "angle, expected",
    [
        (0.0, 0.0),
        (math.pi, math.pi),
        (-math.pi, math.pi),
        (3 * math.pi, math.pi),
        (2 * math.pi + 0.1, 0.1),
        (-math.pi - 0.1, math.pi - 0.1),
    ],
)
def test_wrap_angle_lands_in_half_open_interval(angle, expected):
    assert wrap_angle(angle) == pytest.approx(expected)


def test_wrap_angle_vectorised():
    out = wrap_angle(np.array([0.0, 4.0, -4.0]))
    assert np.all(out > -math.pi) and np.all(out <= math.pi)
    assert out[1] == pytest.approx(4.0 - 2 * math.pi)


def test_as_pose_rejects_bad_shapes_and_nan():
    with pytest.raises(ValueError, match="shape"):
        as_pose([1.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        as_pose([1.0, float("nan"), 0.0], "goal")


def test_footprint_spans_overhangs_from_the_rear_axle():
    poly = footprint_polygon((0.0, 0.0, 0.0), DEFAULT_CAR)
    assert poly[:, 0].min() == pytest.approx(-DEFAULT_CAR.rear_overhang)
    assert poly[:, 0].max() == pytest.approx(DEFAULT_CAR.wheelbase + DEFAULT_CAR.front_overhang)
    assert poly[:, 1].max() == pytest.approx(DEFAULT_CAR.width / 2)
    batched = footprint_polygons(np.array([[1.0, 2.0, 0.7], [0.0, 0.0, 0.0]]), DEFAULT_CAR)
    single = footprint_polygon((1.0, 2.0, 0.7), DEFAULT_CAR)
    # Same corners (the batched version may start at a different corner).
    assert sorted(map(tuple, np.round(batched[0], 9))) == sorted(map(tuple, np.round(single, 9)))


def test_centre_and_rear_axle_round_trip():
    pose = np.array([3.0, -1.0, 2.5])
    centre = body_center_from_pose(pose, DEFAULT_CAR)
    assert np.hypot(*(centre[:2] - pose[:2])) == pytest.approx(DEFAULT_CAR.center_offset)
    np.testing.assert_allclose(pose_from_body_center(centre, DEFAULT_CAR), pose)


def test_frames_round_trip():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(10, 2))
    frame = (1.0, -2.0, 0.9)
    np.testing.assert_allclose(
        transform_points_from_frame(transform_points_to_frame(pts, frame), frame), pts
    )
    # A point one metre ahead of the frame is at (1, 0) in it.
    ahead = np.array([1.0 + math.cos(0.9), -2.0 + math.sin(0.9)])
    np.testing.assert_allclose(transform_points_to_frame(ahead, frame), [1.0, 0.0], atol=1e-12)


def test_separating_axis_test():
    a = rectangle_polygon(0, 0, 0, 2, 2)
    assert convex_polygons_intersect(a, rectangle_polygon(1.9, 0, 0, 2, 2))
    assert not convex_polygons_intersect(a, rectangle_polygon(2.1, 0, 0, 2, 2))
    # Diamond whose corner almost touches the square's corner region: separated on a diagonal axis.
    assert not convex_polygons_intersect(a, rectangle_polygon(2.3, 2.3, math.pi / 4, 2, 2))
    assert convex_polygons_intersect(a, rectangle_polygon(1.6, 1.6, math.pi / 4, 2, 2))


def test_points_in_concave_polygon_any_winding():
    u_shape = np.array([[0, 0], [3, 0], [3, 3], [2, 3], [2, 1], [1, 1], [1, 3], [0, 3]], float)
    pts = np.array([[0.5, 2.0], [1.5, 2.0], [2.5, 2.0], [1.5, 0.5], [4.0, 1.0]])
    expected = [True, False, True, True, False]
    assert points_in_polygon(pts, u_shape).tolist() == expected
    assert points_in_polygon(pts, u_shape[::-1]).tolist() == expected
