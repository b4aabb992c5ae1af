"""CollisionChecker against an independent exact polygon test (shapely)."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from autopark_env.geometry import footprint_polygons
from autopark_env.vehicle_params import DEFAULT_CAR, TPCAP_CAR
from planners.collision import CollisionChecker


def _random_polygon(rng: np.random.Generator, center, concave: bool) -> np.ndarray:
    """A simple polygon (star-shaped about ``center``), concave when asked, random winding."""
    n = int(rng.integers(5, 10)) if concave else int(rng.integers(3, 7))
    angles = np.sort(rng.uniform(0.0, 2 * np.pi, n))
    if concave:
        radii = np.where(np.arange(n) % 2 == 0, rng.uniform(2.0, 4.0, n), rng.uniform(0.4, 1.2, n))
        pts = np.stack([np.cos(angles) * radii, np.sin(angles) * radii], axis=1)
    else:
        pts = np.stack([np.cos(angles), np.sin(angles)], axis=1) * rng.uniform(1.0, 3.0)
    pts = pts + np.asarray(center)
    if rng.random() < 0.5:
        pts = pts[::-1]
    return pts


def _shapely_collides(poses, obstacles, vehicle, margin=0.0, bounds=None):
    polys = [Polygon(p) for p in obstacles]
    out = []
    area = None if bounds is None else box(bounds[0], bounds[2], bounds[1], bounds[3])
    for fp in footprint_polygons(poses, vehicle, margin):
        car = Polygon(fp)
        hit = any(car.intersects(p) for p in polys)
        if area is not None and not area.covers(car):
            hit = True
        out.append(hit)
    return np.array(out)


@pytest.mark.parametrize("vehicle", [DEFAULT_CAR, TPCAP_CAR], ids=["default", "tpcap"])
@pytest.mark.parametrize("margin", [0.0, 0.25])
def test_matches_shapely_on_random_scenes(vehicle, margin):
    rng = np.random.default_rng(0)
    for _ in range(6):
        obstacles = [
            _random_polygon(rng, rng.uniform(-12, 12, 2), concave=bool(rng.random() < 0.5))
            for _ in range(6)
        ]
        checker = CollisionChecker(obstacles, vehicle, margin=margin)
        poses = np.column_stack(
            [rng.uniform(-15, 15, 400), rng.uniform(-15, 15, 400), rng.uniform(-4, 4, 400)]
        )
        got = checker.poses_collide(poses)
        want = _shapely_collides(poses, obstacles, vehicle, margin)
        np.testing.assert_array_equal(got, want)
        assert 0 < got.sum() < len(got)  # the sample exercises both answers


def test_car_inside_obstacle_and_obstacle_inside_car():
    big = np.array([[-20.0, -20.0], [20.0, -20.0], [20.0, 20.0], [-20.0, 20.0]])
    tiny = np.array([[1.0, -0.1], [1.2, -0.1], [1.2, 0.1], [1.0, 0.1]])  # under the car body
    assert CollisionChecker([big], DEFAULT_CAR).collides((0.0, 0.0, 0.3))
    assert CollisionChecker([tiny], DEFAULT_CAR).collides((0.0, 0.0, 0.0))
    assert not CollisionChecker([tiny], DEFAULT_CAR).collides((0.0, 5.0, 0.0))


def test_concave_pocket_is_free():
    # A U-shaped obstacle: the car parked inside the pocket touches nothing.
    u = np.array([[-2, -2], [8, -2], [8, 2], [7, 2], [7, -1.5], [-1, -1.5], [-1, 2], [-2, 2]])
    checker = CollisionChecker([u], DEFAULT_CAR)
    assert not checker.collides((0.0, 0.5, 0.0))
    assert checker.collides((0.0, -0.7, 0.0))  # the right side dips into the floor
    assert not checker.collides((3.0, 0.0, np.pi / 2))  # turned, it still fits
    assert checker.collides((3.0, -0.9, np.pi / 2))  # the rear bumper dips into the floor


def test_touching_counts_as_collision():
    v = DEFAULT_CAR
    front = v.wheelbase + v.front_overhang
    wall = np.array([[front, -5.0], [front + 1.0, -5.0], [front + 1.0, 5.0], [front, 5.0]])
    checker = CollisionChecker([wall], v)
    assert checker.collides((0.0, 0.0, 0.0))
    assert not checker.collides((-1e-6, 0.0, 0.0))


def test_bounds():
    v = DEFAULT_CAR
    checker = CollisionChecker([], v, bounds=(-10.0, 10.0, -10.0, 10.0))
    assert not checker.collides((0.0, 0.0, 1.0))
    assert checker.collides((9.0, 0.0, 0.0))  # the front overhangs x = 10
    assert not checker.collides((9.0, 0.0, np.pi))  # turned round, it fits
    rng = np.random.default_rng(1)
    poses = np.column_stack(
        [rng.uniform(-12, 12, 300), rng.uniform(-12, 12, 300), rng.uniform(-4, 4, 300)]
    )
    np.testing.assert_array_equal(
        checker.poses_collide(poses),
        _shapely_collides(poses, [], v, bounds=(-10.0, 10.0, -10.0, 10.0)),
    )


def test_path_first_collision_and_counter():
    wall = np.array([[10.0, -5.0], [11.0, -5.0], [11.0, 5.0], [10.0, 5.0]])
    checker = CollisionChecker([wall], DEFAULT_CAR)
    xs = np.linspace(0.0, 10.0, 101)
    path = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
    first = checker.first_collision(path)
    # The front bumper reaches x = 10 when the rear axle passes 10 - 3.5 = 6.5.
    assert first == int(
        np.searchsorted(xs, 10.0 - (DEFAULT_CAR.wheelbase + DEFAULT_CAR.front_overhang))
    )
    assert checker.checks == first + 1
    assert checker.path_collides(path)
    assert not checker.path_collides(path[:first])
    checker.poses_collide(path)
    assert checker.checks == 2 * (first + 1) + first + 101


def test_discs_collide_matches_shapely():
    rng = np.random.default_rng(2)
    obstacles = [_random_polygon(rng, rng.uniform(-8, 8, 2), concave=True) for _ in range(4)]
    checker = CollisionChecker(obstacles, DEFAULT_CAR)
    centers = rng.uniform(-10, 10, (500, 2))
    got = checker.discs_collide(centers, 0.7)
    polys = [Polygon(p) for p in obstacles]
    from shapely.geometry import Point

    want = np.array([any(Point(c).distance(p) <= 0.7 for p in polys) for c in centers])
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"obstacles": [np.zeros((2, 2))]}, "obstacles\\[0\\]"),
        ({"obstacles": [[[0, 0], [1, 0], [np.nan, 1]]]}, "non-finite"),
        ({"margin": -0.1}, "margin"),
        ({"bounds": (1.0, 0.0, 0.0, 1.0)}, "bounds"),
    ],
)
def test_bad_input_raises(kwargs, match):
    args = {"obstacles": [], "vehicle": DEFAULT_CAR} | kwargs
    with pytest.raises(ValueError, match=match):
        CollisionChecker(**args)


def test_bad_pose_shape_raises():
    with pytest.raises(ValueError, match="poses"):
        CollisionChecker([], DEFAULT_CAR).poses_collide(np.zeros((4, 2)))


def test_first_collisions_per_path():
    wall = np.array([[10.0, -5.0], [11.0, -5.0], [11.0, 5.0], [10.0, 5.0]])
    checker = CollisionChecker([wall], DEFAULT_CAR)
    xs = np.linspace(0.0, 10.0, 101)
    toward = np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)])
    away = toward.copy()
    away[:, 0] = -xs
    got = checker.first_collisions(np.stack([toward, away]))
    assert got.tolist() == [checker.first_collision(toward), -1]


def _arc_poses(pose, kappa, s):
    """Poses (len(s), 3) after signed arc lengths ``s`` at curvature ``kappa`` from ``pose``."""
    x, y, yaw = pose
    if abs(kappa) < 1e-12:
        return np.column_stack([x + s * np.cos(yaw), y + s * np.sin(yaw), np.full_like(s, yaw)])
    q = yaw + kappa * s
    return np.column_stack(
        [x + (np.sin(q) - np.sin(yaw)) / kappa, y - (np.cos(q) - np.cos(yaw)) / kappa, q]
    )


def test_arcs_free_length_stops_just_before_contact():
    rng = np.random.default_rng(3)
    obstacles = [_random_polygon(rng, rng.uniform(-8, 8, 2), concave=True) for _ in range(5)]
    checker = CollisionChecker(obstacles, DEFAULT_CAR)
    kappas = np.array([-0.3, -0.1, 0.0, 0.1, 0.3] * 2)
    gears = np.repeat([1.0, -1.0], 5)
    tested = 0
    for _ in range(30):
        pose = np.array([rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-np.pi, np.pi)])
        if checker.collides(pose):
            continue
        free = checker.arcs_free_length(pose, kappas, gears, 4.0, 0.05, tol=1e-3)
        for k in range(len(kappas)):
            # Every sample the kernel tested short of the returned length, and that
            # point itself, are free ...
            grid = 4.0 * np.arange(1, 81) / 80
            samples = np.append(grid[grid < free[k]], free[k])
            assert not checker.path_collides(_arc_poses(pose, kappas[k], gears[k] * samples))
            if free[k] < 4.0:
                # ... and in contact within a sample step beyond it.
                tested += 1
                beyond = np.linspace(free[k], free[k] + 0.05 + 1e-3, 60)
                assert checker.path_collides(_arc_poses(pose, kappas[k], gears[k] * beyond))
    assert tested > 10


def test_segments_first_collision_matches_sampled_path():
    wall = np.array([[10.0, -5.0], [11.0, -5.0], [11.0, 5.0], [10.0, 5.0]])
    checker = CollisionChecker([wall], DEFAULT_CAR)
    # 2 m straight, a quarter left turn at R = 5 m, then straight: hits the wall on the way.
    kappas, lengths = [0.0, 0.2, 0.0], [2.0, 5.0 * np.pi / 4, 3.0]
    hit = checker.segments_first_collision((0.0, 0.0, 0.0), kappas, lengths, 0.01)
    pose, travelled, first = np.array([0.0, 0.0, 0.0]), 0.0, None
    for kap, d in zip(kappas, lengths, strict=True):
        s = np.linspace(0, d, int(np.ceil(abs(d) / 0.01)) + 1)[1:]
        arc = _arc_poses(pose, kap, s)
        hits = checker.poses_collide(arc)
        if first is None and hits.any():
            first = travelled + abs(s[np.argmax(hits)])
        pose, travelled = arc[-1], travelled + abs(d)
    assert first is not None and hit == pytest.approx(first, abs=1e-9)
    # Reversed gear along the same words drives away from the wall: free.
    assert (
        checker.segments_first_collision((0.0, 0.0, 0.0), kappas, [-d for d in lengths], 0.01)
        == -1.0
    )
