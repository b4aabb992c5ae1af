"""The perception steps one by one, then the whole pipeline on generated scenes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from autopark_env.geometry import rectangle_polygon
from autopark_env.lidar import HDL32E, LidarConfig
from autopark_env.perception import (
    PerceptionConfig,
    convex_hull,
    detect_slots,
    euclidean_clustering,
    fit_rectangle,
    height_filter,
    l_shape_rectangle,
    min_area_rectangle,
    perceive,
    region_of_interest,
    row_posture,
)
from autopark_env.perception.clustering import merge_fragments
from autopark_env.scenarios import generate_scene
from autopark_env.scene import Scene, Slot
from autopark_env.vehicle_params import DEFAULT_CAR

MIN_LENGTH = {"parallel": DEFAULT_CAR.length + 0.4, "perpendicular": DEFAULT_CAR.width + 0.4}


def _yaw_diff_deg(a, b):
    return abs(math.degrees((a - b + math.pi / 2) % math.pi - math.pi / 2))


def _empty_scene() -> Scene:
    return Scene(
        "parallel",
        (),
        (),
        (),
        Slot(0, 0, 0, 1, 1, "parallel"),
        (0, 0, 0),
        (0, 0, 0),
        (-50, 50, -50, 50),
        2.0,
        6.0,
    )


# --- region of interest and height filter ------------------------------------------------


def test_region_of_interest_keeps_the_papers_box_and_drops_nan():
    pts = np.array(
        [
            [16.0, 0.0, -1.0, 0.1],  # front edge: kept
            [16.01, 0.0, -1.0, 0.1],  # beyond
            [-8.0, 8.0, -1.0, 0.1],  # back-left corner: kept
            [0.0, -10.0, -1.0, 0.1],  # right edge: kept
            [0.0, -10.5, -1.0, 0.1],  # too far right
            [0.0, 8.5, -1.0, 0.1],  # too far left
            [np.nan, 0.0, -1.0, 0.1],
        ],
        dtype=np.float32,
    )
    out = region_of_interest(pts)
    assert out.shape == (3, 4) and out.dtype == np.float32
    assert np.array_equal(out[:, 0], [16.0, -8.0, 0.0])
    assert region_of_interest(pts, left=0, right=0, front=100, back=100).shape[0] == 2
    assert region_of_interest(np.zeros((0, 4))).shape == (0, 4)
    with pytest.raises(ValueError, match="left"):
        region_of_interest(pts, left=-1.0)
    with pytest.raises(ValueError, match="shape"):
        region_of_interest(np.zeros((5,)))


def test_papers_height_filter_lets_half_the_noisy_ground_through_the_margin_none():
    lidar = HDL32E(LidarConfig(range_noise_std=0.015, dropout=0.0))
    ground = lidar.scan(_empty_scene(), (0.0, 0.0, 2.0, 0.0), np.random.default_rng(0))
    ground = region_of_interest(ground)
    paper = height_filter(ground, -2.0, 0.0, ground_margin=0.0)
    assert 0.4 < paper.shape[0] / ground.shape[0] < 0.6
    assert height_filter(ground, -2.0, 0.0, ground_margin=0.2).shape[0] == 0
    with pytest.raises(ValueError, match="z_max"):
        height_filter(ground, -2.0, 0.0, ground_margin=3.0)
    with pytest.raises(ValueError, match="ground_margin"):
        height_filter(ground, ground_margin=-0.1)


# --- clustering ----------------------------------------------------------------------------


@pytest.mark.parametrize("gap", [0.249, 0.251])
def test_clustering_merges_below_and_splits_above_the_tolerance(gap):
    line = np.stack([np.arange(0.0, 2.0, 0.05), np.zeros(40)], axis=1)
    pts = np.vstack([line, line + [line[-1, 0] + gap, 0.0]])
    res = euclidean_clustering(pts, tolerance=0.25, min_size=5)
    assert len(res.clusters) == (1 if gap <= 0.25 else 2)
    assert (res.labels >= 0).all()


@pytest.mark.parametrize("dim", [2, 3])
def test_clustering_equals_connected_components_of_the_tolerance_graph(dim):
    rng = np.random.default_rng(dim)
    pts = np.vstack([rng.uniform(0, 6, (900, dim)), rng.normal(3, 0.1, (300, dim))])
    tol = 0.3
    res = euclidean_clustering(pts, tol, min_size=1, max_size=10**6)
    pairs = cKDTree(pts).query_pairs(tol, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(1200, 1200))
    n, labels = connected_components(graph, directed=False)
    assert len(res.clusters) == n
    for members in res.clusters:
        assert len(set(labels[members])) == 1
    sizes = [len(c) for c in res.clusters]
    assert sizes == sorted(sizes, reverse=True)


def test_clustering_drops_small_and_splits_oversized_clusters_and_counts_them():
    rng = np.random.default_rng(0)
    big = rng.uniform(0, 1, (500, 2)) * [10.0, 0.5]
    small = rng.uniform(0, 0.1, (3, 2)) + 20.0
    pts = np.vstack([big, small, [[np.nan, 0.0]]])
    res = euclidean_clustering(pts, 0.3, min_size=5, max_size=120)
    assert res.n_too_small == 1 and res.n_split == 1
    assert all(len(c) <= 120 for c in res.clusters)
    assert sum(len(c) for c in res.clusters) == 500  # nothing vanished
    assert (res.labels[500:] == -1).all()
    assert euclidean_clustering(np.zeros((0, 3))).clusters == []
    with pytest.raises(ValueError, match="tolerance"):
        euclidean_clustering(pts, tolerance=0.0)
    with pytest.raises(ValueError, match="min_size"):
        euclidean_clustering(pts, min_size=10, max_size=5)


def test_merge_fragments_joins_ring_lines_of_one_car_never_two_cars():
    # Perpendicular cars seen end-on: car A's end face and bonnet (a 1.6 x 1.0 blob) with
    # two roof rings 0.8 m apart behind it; car B, 0.5 m beside it, the same.
    rng = np.random.default_rng(0)

    def car(x0):
        blob = rng.uniform(0, 1, (200, 2)) * [1.6, 1.0] + [x0, 0.0]
        rings = [
            np.stack([np.linspace(x0 + 0.1, x0 + 1.5, 40), np.full(40, y)], 1) for y in (1.8, 2.6)
        ]
        return [blob, *rings]

    parts = car(0.0) + car(2.1)
    xy = np.vstack(parts)
    sizes = np.cumsum([0] + [len(p) for p in parts])
    clusters = [np.arange(a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True)]
    merged, joins = merge_fragments(
        xy, clusters, merge_tolerance=1.2, max_length=6.0, max_width=2.2
    )
    assert joins == 4 and [len(c) for c in merged] == [280, 280]
    assert all(np.ptp(xy[c, 0]) < 1.7 for c in merged)  # each car on its own
    # The hull returned for each joined group is its points' hull.
    again, _, hulls = merge_fragments(xy, clusters, return_hulls=True)
    assert [c.tolist() for c in again] == [c.tolist() for c in merged]
    for c, hull in zip(again, hulls, strict=True):
        assert np.array_equal(hull, convex_hull(xy[c]))
    unmerged, joins = merge_fragments(xy, clusters, merge_tolerance=0.5)
    assert joins == 0 and len(unmerged) == 6


# --- rectangles ----------------------------------------------------------------------------


def _l_view(yaw_deg, length=4.5, width=1.8, centre=(5.0, 3.0), noise=0.01, seed=0):
    """Points along two sides of a car (a partial L view), rotated and shifted."""
    rng = np.random.default_rng(seed)
    side = np.stack([np.linspace(-length / 2, length / 2, 200), np.full(200, -width / 2)], 1)
    end = np.stack([np.full(60, -length / 2), np.linspace(-width / 2, width / 2, 60)], 1)
    local = np.vstack([side, end]) + rng.normal(0, noise, (260, 2))
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    return local @ np.array([[c, s], [-s, c]]) + centre


@pytest.mark.parametrize("yaw_deg", [20.0, -35.0, 89.0])
def test_l_shape_recovers_yaw_on_a_partial_view_where_min_area_is_far_off(yaw_deg):
    xy = _l_view(yaw_deg)
    ls = l_shape_rectangle(xy)
    ma = min_area_rectangle(xy)
    assert _yaw_diff_deg(ls[2], math.radians(yaw_deg)) < 1.0
    assert ls[3] == pytest.approx(4.5, abs=0.06) and ls[4] == pytest.approx(1.8, abs=0.06)
    assert _yaw_diff_deg(ma[2], math.radians(yaw_deg)) > 15.0


def test_min_area_rectangle_is_exact_on_a_full_outline():
    poly = rectangle_polygon(2.0, -1.0, 0.7, 4.0, 1.5)
    t = np.linspace(0, 1, 30)[:, None]
    xy = np.vstack([poly[i] + t * (poly[(i + 1) % 4] - poly[i]) for i in range(4)])
    # The L-shape search is exact to its 0.1 deg step and its criterion's d0 = 1 cm floor.
    for rect, tol in ((min_area_rectangle(xy), 1e-6), (fit_rectangle(xy, "l_shape"), 1e-2)):
        assert rect[:2] == pytest.approx([2.0, -1.0], abs=tol)
        assert rect[3:] == pytest.approx([4.0, 1.5], abs=tol)
        assert _yaw_diff_deg(rect[2], 0.7) < max(tol, 0.15)
    inside = np.random.default_rng(0).uniform(0.05, 0.95, (50, 2))
    interior = poly[0] + inside[:, :1] * (poly[1] - poly[0]) + inside[:, 1:] * (poly[3] - poly[0])
    hull = convex_hull(np.vstack([interior, poly, poly[:2]]))
    assert hull.shape == (4, 2)
    assert {tuple(np.round(p, 9)) for p in hull} == {tuple(np.round(p, 9)) for p in poly}
    with pytest.raises(ValueError, match="box method"):
        fit_rectangle(xy, "mbr")
    with pytest.raises(ValueError, match="at least one finite point"):
        min_area_rectangle(np.full((3, 2), np.nan))


def test_min_area_rectangles_fits_every_cluster_as_the_single_fit_does():
    from autopark_env.perception.boxes import min_area_rectangles

    rng = np.random.default_rng(3)
    xy = rng.normal(0.0, 1.0, (400, 2)) * [3.0, 0.4]
    xy[7] = xy[8]  # a duplicate point
    clusters = [
        np.arange(0, 120),
        np.arange(120, 121),  # one point: a degenerate rectangle
        np.array([7, 8]),  # two equal points
        np.arange(121, 123),  # two points: zero width
        rng.permutation(np.arange(123, 400)),
    ]
    batch = min_area_rectangles(xy, clusters)
    assert batch.shape == (5, 5)
    for row, c in zip(batch, clusters, strict=True):
        assert np.array_equal(row, min_area_rectangle(xy[c]))  # bit for bit
    assert batch[1, 2:].tolist() == [0.0, 0.0, 0.0]
    assert batch[3, 4] == pytest.approx(0.0, abs=1e-12) and batch[3, 3] > 0.0
    assert min_area_rectangles(xy, []).shape == (0, 5)
    with pytest.raises(ValueError, match="at least one point"):
        min_area_rectangles(xy, [np.arange(3), np.zeros(0, dtype=np.int64)])


# --- slots -----------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["parallel", "perpendicular"])
def test_row_posture_infers_the_kind_from_the_cars(kind):
    yaws = (
        [0.02, -0.01, math.pi - 0.01] if kind == "parallel" else [math.pi / 2, -math.pi / 2 + 0.03]
    )
    got, direction = row_posture(yaws, heading=0.05)
    assert got == kind
    assert abs(direction) < 0.05


@pytest.mark.parametrize("kind", ["parallel", "perpendicular"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_detect_slots_on_true_rectangles_finds_the_one_free_slot(kind, seed):
    scene = generate_scene(kind, np.random.default_rng(seed), DEFAULT_CAR)
    rects = scene.obstacle_rectangles()
    slots = detect_slots(rects, scene.start, MIN_LENGTH)
    assert len(slots) == 1
    (slot,) = slots
    assert slot.kind == kind
    # The row direction is the mean of the cars' tilted postures (+-2 deg each), so the
    # gap is measured along an axis a little off the true row (x).
    assert abs(slot.yaw) < math.radians(1.5)
    assert slot.length == pytest.approx(scene.slot.length, abs=0.12)
    assert slot.x == pytest.approx(scene.slot.x, abs=0.1)
    # Asking for more than the gap: no slot.
    assert detect_slots(rects, scene.start, slot.length + 0.01) == []


def test_detect_slots_row_end_is_not_a_slot_and_left_row_is_ignored():
    # Two parallel cars on the right with a 7 m gap, then open space; cars on the left.
    rects = np.array(
        [
            [0.0, -3.0, 0.0, 4.5, 1.8],
            [11.5, -3.0, 0.0, 4.5, 1.8],
            [30.0, 4.0, 0.0, 4.5, 1.8],
            [45.0, 4.0, 0.0, 4.5, 1.8],
        ]
    )
    slots = detect_slots(rects, (5.0, 0.0, 0.0), {"parallel": 5.0, "perpendicular": 2.2})
    assert len(slots) == 1
    assert slots[0].length == pytest.approx(7.0) and slots[0].x == pytest.approx(5.75)
    assert slots[0].y == pytest.approx(-3.0) and slots[0].depth == pytest.approx(1.8)
    assert detect_slots(rects, (5.0, 0.0, 0.0), 5.0, min_depth=2.0) == []
    assert detect_slots(np.zeros((0, 5)), (0.0, 0.0, 0.0), 5.0) == []
    with pytest.raises(ValueError, match="min_length"):
        detect_slots(rects, (5.0, 0.0, 0.0), {"parallel": 5.0})
    with pytest.raises(ValueError, match="ego_pose"):
        detect_slots(rects, (5.0, np.nan, 0.0), 5.0)


# --- the pipeline ---------------------------------------------------------------------------


def _search_view(scene, ahead=3.0):
    """Rear-axle pose in the aisle with the slot centre ``ahead`` of the sensor."""
    x, y, yaw = scene.start
    return (scene.slot.x - ahead - 1.3, y, yaw)


@pytest.mark.parametrize("kind", ["parallel", "perpendicular"])
@pytest.mark.parametrize("method", ["l_shape", "min_area"])
def test_pipeline_finds_the_slot_and_the_cars_in_a_generated_scene(kind, method):
    scene = generate_scene(kind, np.random.default_rng(7), DEFAULT_CAR)
    lidar = HDL32E(LidarConfig())
    pose = lidar.sensor_pose(_search_view(scene))
    res = perceive(
        lidar.scan(scene, pose, np.random.default_rng(1)), pose, PerceptionConfig(box_method=method)
    )
    slots = detect_slots(res.rectangles, (pose[0], pose[1], pose[3]), MIN_LENGTH)
    assert len(slots) == 1
    assert slots[0].kind == kind
    assert slots[0].length == pytest.approx(scene.slot.length, abs=0.15)
    assert slots[0].x == pytest.approx(scene.slot.x, abs=0.15)
    assert res.slot is not None and res.slot.kind == kind
    # The two neighbours of the slot are seen with their true posture.
    for car in scene.cars:
        if abs(car.x - scene.slot.x) < scene.slot.length / 2 + 3.0 and car.y < scene.row_depth:
            d = np.hypot(res.rectangles[:, 0] - car.x, res.rectangles[:, 1] - car.y)
            k = int(np.argmin(d))
            assert d[k] < 1.0
            assert _yaw_diff_deg(res.rectangles[k, 2], car.yaw) < 3.0
    assert all(np.isfinite(c).all() and c.shape[1] == 3 for c in res.clusters)
    assert len(res.clusters) == res.rectangles.shape[0]


def test_pipeline_is_deterministic_and_handles_empty_and_nan_clouds():
    scene = generate_scene("perpendicular", np.random.default_rng(3), DEFAULT_CAR)
    lidar = HDL32E(LidarConfig())
    pose = lidar.sensor_pose(scene.start)
    points = lidar.scan(scene, pose, np.random.default_rng(5))
    a, b = perceive(points, pose), perceive(points.copy(), pose)
    assert np.array_equal(a.rectangles, b.rectangles)
    noisy = points.copy()
    noisy[::50, :3] = np.nan
    c = perceive(noisy, pose)
    assert c.rectangles.shape[1] == 5 and np.isfinite(c.rectangles).all()
    empty = perceive(np.zeros((0, 4), dtype=np.float32), pose)
    assert empty.rectangles.shape == (0, 5) and empty.clusters == [] and empty.slot is None
    all_nan = perceive(np.full((10, 4), np.nan), pose)
    assert all_nan.rectangles.shape == (0, 5)
    with pytest.raises(ValueError, match="sensor_pose"):
        perceive(points, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="shape"):
        perceive(np.zeros((10, 2)), pose)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"roi_left": -1.0}, "roi_left"),
        ({"cluster_tolerance": 0.0}, "cluster_tolerance"),
        ({"cluster_min_size": 0}, "cluster_min_size"),
        ({"cluster_min_size": 50, "cluster_max_size": 10}, "cluster_min_size"),
        ({"box_method": "mbr"}, "box_method"),
        ({"z_min": -2.0, "z_max": -2.1}, "z_min"),
        ({"slot_min_length": {"parallel": 5.0}}, "slot_min_length"),
        ({"merge_tolerance": float("nan")}, "merge_tolerance"),
    ],
)
def test_bad_perception_config_raises_naming_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PerceptionConfig(**kwargs)


# --- kerbs ----------------------------------------------------------------------------------


def test_kerbs_are_found_in_the_band_the_ground_margin_removes():
    from autopark_env.perception.kerbs import detect_kerbs
    from autopark_env.scene import INTENSITY, Box

    kerb = Box(0.0, -3.15, 0.0, 30.0, 0.3, 0.15, "kerb", INTENSITY["kerb"])
    scene = Scene(
        "parallel",
        (),
        (kerb,),
        (),
        Slot(0, 0, 0, 1, 1, "parallel"),
        (0, 0, 0),
        (0, 0, 0),
        (-50, 50, -50, 50),
        2.0,
        6.0,
    )
    lidar = HDL32E(LidarConfig())
    pose = (0.0, 0.0, 2.0, 0.0)
    pts = lidar.scan(scene, pose, np.random.default_rng(0))
    res = perceive(pts, pose)
    assert res.rectangles.shape == (0, 5)  # the ground margin removed it from the objects
    assert res.kerbs.shape[0] >= 1
    long = res.kerbs[np.argmax(res.kerbs[:, 3])]
    assert long[3] > 10.0 and abs(long[1] + 3.1) < 0.15 and _yaw_diff_deg(long[2], 0.0) < 2
    # Low points next to an object already found are the object's, not a kerb.
    roi = region_of_interest(pts)
    near_all = roi[:, :2]
    rects, members = detect_kerbs(roi, -2.0, near_all)
    assert rects.shape == (0, 5) and members == []
    with pytest.raises(ValueError, match="low_margin"):
        detect_kerbs(roi, -2.0, low_margin=0.3)


def test_a_kerb_behind_the_gap_deepens_the_slot():
    cars = np.array([[0.0, -3.0, 0.0, 4.5, 1.8], [11.5, -3.0, 0.0, 4.5, 1.8]])
    kerb = np.array([[5.75, -4.25, 0.0, 6.0, 0.2]])  # its face 0.25 m behind the cars
    pose = (5.0, 0.0, 0.0)
    (plain,) = detect_slots(cars, pose, 5.0)
    (deep,) = detect_slots(cars, pose, 5.0, kerbs=kerb)
    assert plain.depth == pytest.approx(1.8)
    assert deep.depth == pytest.approx(2.05) and deep.y == pytest.approx(-3.0 - 0.125)
    far = kerb + [0.0, -2.0, 0.0, 0.0, 0.0]
    assert detect_slots(cars, pose, 5.0, kerbs=far)[0].depth == pytest.approx(1.8)


def test_convex_hull_matches_qhull_on_random_clouds():
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(0)
    for _ in range(50):
        pts = rng.normal(0, 1, (int(rng.integers(3, 300)), 2)) * [rng.uniform(0.1, 5), 1]
        ours = {tuple(p) for p in np.round(convex_hull(pts), 12)}
        ref = {tuple(p) for p in np.round(pts[ConvexHull(pts).vertices], 12)}
        assert ours == ref
