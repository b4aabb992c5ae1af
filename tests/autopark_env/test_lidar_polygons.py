"""Polygon obstacles (a TPCAP case's outlines) as upright prisms in the simulated HDL-32E."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopark_env.lidar import (
    HDL32E,
    HDL32E_ELEVATIONS_DEG,
    LidarConfig,
    reference_scan,
    scene_primitives,
)
from autopark_env.perception.boxes import min_area_rectangle
from autopark_env.scene import INTENSITY, Box, Cylinder, PolygonObstacle, Scene, Slot

NOISELESS = LidarConfig(range_noise_std=0.0, dropout=0.0, intensity_noise_std=0.0)
# Kinds of the packed table (lidar.py): box 0, cylinder 1, marking 2, polygon 3.
POLYGON_KIND = 3
# A U whose hollow opens toward -x: arms at |y| in [1, 3] from x = 10 to 14, its base from
# x = 14 to 15. Counter-clockwise.
U_SHAPE = [(10, -3), (15, -3), (15, 3), (10, 3), (10, 1), (14, 1), (14, -1), (10, -1)]


def _obstacle(vertices, height=1.5, intensity=INTENSITY["wall"]) -> PolygonObstacle:
    vertices = tuple((float(x), float(y)) for x, y in vertices)
    rect = tuple(float(v) for v in min_area_rectangle(np.array(vertices)))
    return PolygonObstacle(vertices, rect, height=height, intensity=intensity)


def _scene(polygons=(), boxes=(), cylinders=()) -> Scene:
    return Scene(
        kind="tpcap",
        cars=(),
        boxes=tuple(boxes),
        cylinders=tuple(cylinders),
        slot=Slot(0.0, 0.0, 0.0, 1.0, 1.0, "tpcap"),
        goal=(0.0, 0.0, 0.0),
        start=(0.0, 0.0, 0.0),
        bounds=(-60.0, 60.0, -60.0, 60.0),
        row_depth=math.nan,
        aisle_width=math.nan,
        polygon_obstacles=tuple(polygons),
    )


def _random_convex(rng, cx, cy) -> np.ndarray:
    """A convex polygon: 5-9 vertices on a circle at sorted random angles."""
    n = int(rng.integers(5, 10))
    a = np.sort(rng.uniform(0.0, 2.0 * math.pi, n))
    r = rng.uniform(1.0, 3.0)
    return np.stack([cx + r * np.cos(a), cy + r * 0.6 * np.sin(a)], axis=1)


def _random_star(rng, cx, cy) -> np.ndarray:
    """A non-convex star-shaped polygon: radii alternating between deep and far."""
    n = 2 * int(rng.integers(4, 8))
    a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False) + rng.uniform(0, 1)
    r = np.where(np.arange(n) % 2 == 0, rng.uniform(2.5, 4.0, n), rng.uniform(0.6, 1.4, n))
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_caster_matches_reference_on_convex_and_non_convex_polygons(seed):
    rng = np.random.default_rng(seed)
    polygons = [
        _obstacle(_random_convex(rng, 8.0, 3.0)),
        _obstacle(_random_convex(rng, -6.0, -7.0)[::-1], height=0.9),  # clockwise
        _obstacle(_random_star(rng, -9.0, 6.0), height=2.6),
        _obstacle(_random_star(rng, 4.0, -9.0)[::-1]),  # clockwise, non-convex
        _obstacle(np.array(U_SHAPE) + (2.0, 8.0), height=1.2),
    ]
    # Other kinds in front of and behind the polygons: the first hit wins among all kinds.
    boxes = [
        Box(16.0, 3.0, 0.3, 0.4, 8.0, 2.0, "wall", INTENSITY["wall"]),
        Box(0.0, -3.5, 0.0, 3.0, 1.0, 0.0, "marking", INTENSITY["marking"]),
    ]
    cylinders = [Cylinder(5.5, 1.5, 0.3, 0.0, 3.0, "pole", INTENSITY["metal"])]
    scene = _scene(polygons, boxes, cylinders)
    lidar = HDL32E(NOISELESS)
    # A sensor at a random height (below and above the prisms' tops) and heading.
    pose = (rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.5, 3.0), rng.uniform(-3, 3))
    fast = lidar.cast(scene, pose)
    cols = np.arange(int(rng.integers(0, 7)), NOISELESS.n_azimuth, 7)
    ref = reference_scan(scene, pose, NOISELESS, columns=cols)
    assert np.array_equal(fast.hit_id[:, cols], ref.hit_id)
    hit = np.isfinite(ref.range)
    assert np.array_equal(np.isfinite(fast.range[:, cols]), hit)
    assert np.allclose(fast.range[:, cols][hit], ref.range[hit], rtol=0, atol=1e-9)
    assert np.array_equal(fast.intensity[:, cols], ref.intensity)
    # Every polygon is hit, as is each other kind.
    prims = scene_primitives(scene)
    polygon_rows = {int(i) for i in np.flatnonzero(prims[:, 0] == POLYGON_KIND)}
    assert len(polygon_rows) == len(polygons)
    hit_ids = {int(i) for i in np.unique(ref.hit_id)}
    assert polygon_rows <= hit_ids
    assert {int(prims[i, 0]) for i in hit_ids if i >= 0} == {0, 1, 2, POLYGON_KIND}


def test_hit_id_points_at_the_polygon_row_and_polygons_follow_the_other_kinds():
    pole = Cylinder(0.0, 8.0, 0.2, 0.0, 3.0, "pole", INTENSITY["metal"])
    u = _obstacle(U_SHAPE, intensity=0.6)
    prims = scene_primitives(_scene([u], cylinders=[pole]))
    # The cylinder, then the polygon's row and its 8 vertex rows in outline order.
    assert prims.shape == (1 + 1 + len(U_SHAPE), 10)
    assert prims[1, 0] == POLYGON_KIND and prims[1, 4] == len(U_SHAPE)
    assert prims[1, 7] == 0.0 and prims[1, 8] == 1.5 and prims[1, 9] == 0.6
    np.testing.assert_array_equal(prims[2:, 1:3], np.array(U_SHAPE, dtype=float))
    cast = HDL32E(NOISELESS).cast(_scene([u], cylinders=[pole]), (0.0, 0.0, 2.0, 0.0))
    assert (cast.hit_id[:, 0] == 1).any()  # straight ahead: the U, as row 1
    assert set(np.unique(cast.hit_id).tolist()) == {-2, -1, 0, 1}


def test_a_ray_through_the_concave_notch_reaches_the_base_and_the_ground_in_it():
    # Looking along +x from (0, 0, 2): the ray at y = 0 runs down the hollow of the U.
    cast = HDL32E(NOISELESS).cast(_scene([_obstacle(U_SHAPE)]), (0.0, 0.0, 2.0, 0.0))
    el = np.radians(HDL32E_ELEVATIONS_DEG)
    ahead = cast.range[:, 0] * np.cos(el)  # horizontal distance, column 0
    on_u = cast.hit_id[:, 0] == 0
    # Nothing at the mouth of the hollow (x = 10), where its bounding rectangle starts:
    # the beams meet the base's face at x = 14 or its top beyond it.
    assert on_u.any()
    assert (ahead[on_u] >= 14.0 - 1e-9).all()
    assert np.isclose(ahead[on_u].min(), 14.0, atol=1e-9)
    # Steeper beams land on the ground inside the hollow, between the arms.
    ground = (cast.hit_id[:, 0] == -1) & (ahead > 10.0) & (ahead < 14.0)
    assert ground.sum() >= 2
    # Aimed at an arm (y = 2 at x = 10), the rays meet its face at x = 10 (or its top).
    az = NOISELESS.azimuths()
    j = int(np.argmin(np.abs(az - math.atan2(2.0, 10.0))))
    arm = cast.hit_id[:, j] == 0
    x = cast.range[arm, j] * np.cos(el[arm]) * math.cos(az[j])
    assert arm.sum() >= 3 and (x >= 10.0 - 1e-9).all()
    assert np.isclose(x, 10.0, atol=1e-9).sum() >= 3


def test_a_ray_across_the_gap_between_two_arms_reaches_the_far_arm():
    # An upside-down U: arms x in [8, 9] and [14, 15] from y = -3, joined at y in [3, 5].
    # The ray at y = 0 enters and leaves the outline twice (four crossings).
    arms = _obstacle([(8, -3), (9, -3), (9, 3), (14, 3), (14, -3), (15, -3), (15, 5), (8, 5)])
    cast = HDL32E(NOISELESS).cast(_scene([arms]), (0.0, 0.0, 2.0, 0.0))
    el = np.radians(HDL32E_ELEVATIONS_DEG)
    on_arms = cast.hit_id[:, 0] == 0
    x = cast.range[on_arms, 0] * np.cos(el[on_arms])
    # Hits on the near arm's face and top, and on the far arm's face (a beam passing 8 cm
    # over the near arm);
    # none in the gap, where the outline's bounding box and hull are solid.
    assert ((x >= 8.0 - 1e-9) & (x <= 9.0 + 1e-9)).any()
    assert np.isclose(x, 14.0, atol=1e-9).any()
    assert not ((x > 9.0 + 1e-9) & (x < 14.0 - 1e-9)).any()


@pytest.mark.parametrize("height", [0.6, 1.0, 1.5])
def test_the_prism_height_is_respected_beams_above_it_pass(height):
    # A square block from x = 10 to 12 straight ahead of a sensor 2 m up.
    block = _obstacle([(10, -1), (12, -1), (12, 1), (10, 1)], height=height)
    cast = HDL32E(NOISELESS).cast(_scene([block]), (0.0, 0.0, 2.0, 0.0))
    tan_e = np.tan(np.radians(HDL32E_ELEVATIONS_DEG))
    col_range, col_id = cast.range[:, 0], cast.hit_id[:, 0]
    for b, t in enumerate(tan_e):
        # Where the beam is within [0, height]: z(s) = 2 + s t.
        if t >= 0.0:
            expected = None
        else:
            lo, hi = max(10.0, (height - 2.0) / t), min(12.0, -2.0 / t)
            expected = lo if lo <= hi else None
        s = col_range[b] * math.cos(math.atan(t))
        if expected is None:
            assert col_id[b] != 0, f"beam {b} passes above the {height} m block"
        else:
            assert col_id[b] == 0 and s == pytest.approx(expected, abs=1e-9)
    # Some beams pass above the block and reach the ground behind it.
    behind = (col_id == -1) & (col_range * np.cos(np.arctan(tan_e)) > 12.0)
    assert behind.any()
    # No return from the block lies above its top.
    points = HDL32E(NOISELESS).scan(_scene([block]), (0.0, 0.0, 2.0, 0.0), np.random.default_rng(0))
    on_block = (points[:, 0] > 9.99) & (points[:, 0] < 12.01) & (np.abs(points[:, 1]) < 1.01)
    z = points[on_block, 2] + 2.0
    assert z.max() == pytest.approx(height, abs=1e-5)


@pytest.mark.parametrize(
    "vertices, kwargs, match",
    [
        ([(0, 0), (1, 0), (2, 0)], {}, "is degenerate"),
        ([(0, 0), (1, 0), (1, 0), (0, 0)], {}, "is degenerate"),
        ([(0, 0), (3, 2), (3, 0), (0, 1)], {}, "crosses itself"),
        ([(0, 0), (1, 0), (0, 1)], {"height": 0.0}, "PolygonObstacle.height must be > 0"),
        ([(0, 0), (1, 0), (0, 1)], {"height": math.nan}, "PolygonObstacle.height must be finite"),
        ([(0, 0), (1, 0), (0, 1)], {"intensity": 1.5}, "PolygonObstacle.intensity must be <= 1"),
    ],
)
def test_bad_polygon_obstacles_raise_naming_them(vertices, kwargs, match):
    with pytest.raises(ValueError, match=match) as err:
        PolygonObstacle(tuple(vertices), (0.0, 0.0, 0.0, 1.0, 1.0), **kwargs)
    if "height" not in kwargs and "intensity" not in kwargs:
        assert "PolygonObstacle vertices" in str(err.value)


def test_scenes_without_polygons_pack_as_before():
    wall = Box(10.15, 0.0, 0.0, 0.3, 40.0, 3.0, "wall", INTENSITY["wall"])
    prims = scene_primitives(_scene(boxes=[wall]))
    # One box row, its columns as the caster reads them (lidar.py's layout): kind, centre,
    # (cos, sin) of the yaw, half length and width, z range, intensity. No polygon rows.
    expected = [0.0, 10.15, 0.0, 1.0, 0.0, 0.15, 20.0, 0.0, 3.0, INTENSITY["wall"]]
    np.testing.assert_allclose(prims, [expected])
    assert not np.any(prims[:, 0] == POLYGON_KIND)
