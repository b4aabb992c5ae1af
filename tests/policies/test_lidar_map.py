"""The expert's LiDAR map: layers from the scan's height classes, cells accumulated per scan."""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

from agents.policies.expert import lidar_map
from agents.policies.expert.cells import CellLayer, cell_keys
from agents.policies.expert.lidar_map import LidarMap, MapConfig
from autopark_env.perception import PerceptionConfig
from autopark_env.perception.classes import classify_points

SENSOR_HEIGHT = 2.0


def _scan(rng: np.random.Generator, n: int = 4000) -> np.ndarray:
    """A scan (n, 4) in the sensor frame with returns in every height class, some of them
    paint, some outside the map's region of interest, NaN rows and zero padding."""
    h = np.concatenate(
        [
            rng.normal(0.0, 0.02, n // 2),  # ground and paint
            rng.uniform(0.0, 0.3, n // 4),  # kerbs, the low edges of bodies
            rng.uniform(0.2, 2.3, n - n // 2 - n // 4),  # bodies, walls, above the sensor
        ]
    )
    pts = np.column_stack(
        [
            rng.uniform(-25.0, 20.0, n),
            rng.uniform(-12.0, 10.0, n),
            h - SENSOR_HEIGHT,
            np.where(rng.random(n) < 0.2, 0.85, 0.08) + rng.normal(0.0, 0.01, n),
        ]
    ).astype(np.float32)
    pts[rng.permutation(n)[:20]] = np.nan
    pts[-300:] = 0.0  # padding
    return pts[rng.permutation(n)]


def _with_classes(pts: np.ndarray) -> np.ndarray:
    classes = classify_points(pts, -SENSOR_HEIGHT, 0.0)
    return np.column_stack([pts, classes.astype(np.float32)])


def _poses(rng: np.random.Generator, k: int) -> list[tuple[float, float, float, float]]:
    return [
        (rng.uniform(-3, 3), rng.uniform(-3, 3), SENSOR_HEIGHT, rng.uniform(-math.pi, math.pi))
        for _ in range(k)
    ]


class _ReferenceLayer:
    """The accumulation by sorted unique keys: ``np.unique`` per scan, ``np.insert`` of new
    cells into sorted arrays."""

    def __init__(self) -> None:
        self.keys = np.zeros(0, dtype=np.int64)
        self.counts = np.zeros(0)
        self.sums = np.zeros((0, 2))

    def add(self, xy: np.ndarray, resolution: float) -> None:
        if len(xy) == 0:
            return
        keys, inverse, counts = np.unique(
            cell_keys(xy, resolution), return_inverse=True, return_counts=True
        )
        sums = np.stack(
            [np.bincount(inverse, weights=xy[:, 0]), np.bincount(inverse, weights=xy[:, 1])],
            axis=1,
        )
        idx = np.searchsorted(self.keys, keys)
        found = idx < len(self.keys)
        found[found] = self.keys[idx[found]] == keys[found]
        self.counts[idx[found]] += counts[found]
        self.sums[idx[found]] += sums[found]
        new = ~found
        self.keys = np.insert(self.keys, idx[new], keys[new])
        self.counts = np.insert(self.counts, idx[new], counts[new].astype(float))
        self.sums = np.insert(self.sums, idx[new], sums[new], axis=0)

    def points(self) -> np.ndarray:
        return self.sums / self.counts[:, None] if len(self.keys) else np.zeros((0, 2))


def _reference_layers(scans, poses, cfg: MapConfig) -> dict[str, _ReferenceLayer]:
    """The four layers by masks on the heights of the raw points (no classes)."""
    layers = {name: _ReferenceLayer() for name in ("obstacle", "faces", "kerb", "marking")}
    for points, (sx, sy, sz, syaw) in zip(scans, poses, strict=True):
        pts = np.asarray(points, dtype=float)
        px, py = pts[:, 0], pts[:, 1]
        roi = (
            (px < cfg.roi_front)
            & (px > -cfg.roi_back)
            & (py < cfg.roi_left)
            & (py > -cfg.roi_right)
        )
        pts = pts[roi]
        h = pts[:, 2] + sz
        masks = {
            "obstacle": (h > cfg.obstacle_band[0]) & (h < cfg.obstacle_band[1]),
            "faces": (h > cfg.face_band[0]) & (h < cfg.face_band[1]),
            "kerb": (h > cfg.kerb_band[0]) & (h < cfg.kerb_band[1]),
            "marking": (np.abs(h) < cfg.marking_height) & (pts[:, 3] > cfg.marking_intensity),
        }
        c, s = math.cos(syaw), math.sin(syaw)
        world = np.stack(
            [sx + c * pts[:, 0] - s * pts[:, 1], sy + s * pts[:, 0] + c * pts[:, 1]], axis=1
        )
        for name, mask in masks.items():
            layers[name].add(world[mask], cfg.resolution)
    return layers


def _map_layers(m: LidarMap) -> dict[str, CellLayer]:
    return {"obstacle": m._obstacle, "faces": m._faces, "kerb": m._kerb, "marking": m._marking}


def _assert_same_map(a: LidarMap, b: LidarMap) -> None:
    for (name, la), lb in zip(_map_layers(a).items(), _map_layers(b).values(), strict=True):
        np.testing.assert_array_equal(la.keys, lb.keys, err_msg=name)
        np.testing.assert_array_equal(la.counts, lb.counts, err_msg=name)
        np.testing.assert_array_equal(la.points(), lb.points(), err_msg=name)
    for x, y in zip(a.kerb_points(), b.kerb_points(), strict=True):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(a.marking_points(), b.marking_points(), strict=True):
        np.testing.assert_array_equal(x, y)
    assert len(a.clusters()) == len(b.clusters())
    for ca, cb in zip(a.clusters(), b.clusters(), strict=True):
        for x, y in zip(ca, cb, strict=True):
            np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.rectangles(), b.rectangles())


def test_map_from_classified_points_equals_the_map_from_raw_points():
    rng = np.random.default_rng(0)
    scans = [_scan(rng) for _ in range(4)]
    poses = _poses(rng, len(scans))
    raw, classified = LidarMap(), LidarMap()
    for pts, pose in zip(scans, poses, strict=True):
        assert raw.add_scan(pts, pose)
        assert classified.add_scan(_with_classes(pts), pose)
    _assert_same_map(raw, classified)
    assert raw.scans == classified.scans == 4
    assert len(raw.obstacle_points()) > 100 and len(raw.marking_points()[0]) > 100


def test_layers_hold_exactly_the_returns_in_their_bands():
    rng = np.random.default_rng(1)
    scans = [_scan(rng) for _ in range(5)]
    poses = _poses(rng, len(scans))
    m = LidarMap()
    for pts, pose in zip(scans, poses, strict=True):
        m.add_scan(pts, pose)
    reference = _reference_layers(scans, poses, m.config)
    for name, layer in _map_layers(m).items():
        ref = reference[name]
        assert len(ref.keys) > 20, name
        np.testing.assert_array_equal(layer.keys, ref.keys, err_msg=name)
        np.testing.assert_array_equal(layer.counts, ref.counts, err_msg=name)
        np.testing.assert_array_equal(layer.points(), ref.points(), err_msg=name)


def test_accumulation_equals_sorted_unique_keys_over_many_scans():
    rng = np.random.default_rng(2)
    layer, ref = CellLayer(capacity=16), _ReferenceLayer()
    for k in range(12):
        # Dense clumps (many returns per cell) and a sparse spread (new cells, table growth).
        centre = rng.uniform(-5, 5, 2)
        xy = np.concatenate(
            [centre + rng.normal(0, 0.1, (500, 2)), rng.uniform(-40, 40, (200 * k, 2))]
        )
        layer.add(xy, 0.05)
        ref.add(xy, 0.05)
        np.testing.assert_array_equal(layer.keys, ref.keys)
        np.testing.assert_array_equal(layer.counts, ref.counts)
        np.testing.assert_array_equal(layer.points(), ref.points())
    assert len(layer.keys) > 16 * 64  # grown several times
    with pytest.raises(ValueError, match="read-only"):
        layer.points()[0, 0] = 1.0


def test_a_scan_without_returns_adds_nothing():
    m = LidarMap()
    assert not m.add_scan(np.zeros((100, 4), dtype=np.float32), (0.0, 0.0, 2.0, 0.0))
    assert not m.add_scan(np.zeros((100, 5), dtype=np.float32), (0.0, 0.0, 2.0, 0.0))
    assert m.scans == 0 and len(m.obstacle_points()) == 0
    wall = np.array([[3.0, -3.0, -1.5, 0.3], [0.0, 0.0, 0.0, 0.0]])
    assert m.add_scan(wall, (0.0, 0.0, 2.0, 0.0)) and m.scans == 1
    np.testing.assert_allclose(m.obstacle_points(), [[3.0, -3.0]])


@pytest.mark.parametrize(
    "field, value",
    [
        ("obstacle_band", (0.1, 1.9)),
        ("face_band", (0.15, 0.75)),
        ("kerb_band", (0.02, 0.25)),
        ("marking_height", 0.08),
        ("marking_intensity", 0.3),
    ],
)
def test_bands_outside_their_class_are_rejected(field, value):
    with pytest.raises(ValueError, match=field):
        MapConfig(**{field: value})


def test_a_sensor_below_the_bands_is_rejected():
    with pytest.raises(ValueError, match="at least as high"):
        LidarMap().add_scan(np.ones((3, 4)), (0.0, 0.0, 1.5, 0.0))


def test_class_thresholds_are_those_of_classify_points_and_the_pipeline():
    defaults = inspect.signature(classify_points).parameters
    assert lidar_map.CLASS_LOW_MARGIN == defaults["low_margin"].default
    assert lidar_map.CLASS_GROUND_MARGIN == defaults["ground_margin"].default
    assert lidar_map.CLASS_MARKING_INTENSITY == defaults["marking_intensity"].default
    pipeline = PerceptionConfig()  # what the env classifies its scans with
    assert lidar_map.CLASS_LOW_MARGIN == pipeline.kerb_low_margin
    assert lidar_map.CLASS_GROUND_MARGIN == pipeline.ground_margin
    assert lidar_map.CLASS_MARKING_INTENSITY == pipeline.marking_intensity
