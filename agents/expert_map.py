"""The expert's memory of the lot: LiDAR returns accumulated in the world frame.

One scan sees a parked car from one side only; the car that drives past sees its rear, its
flank and then its front. :class:`LidarMap` keeps every return of interest on a fine grid
in the world frame (through the car's own pose estimate), so repeated sightings of an
object merge into one outline and the rectangle fitted to it grows as more of it is seen.

Three layers, split by height above the ground (``h = z + sensor height``) and by intensity,
in the sensor frame of each scan:

- **obstacles**: ``0.3 m < h < 1.9 m``: everything a car body can hit, above the kerb
  (0.15 m) and below the sensor (the paper's ``-2 < z < 0`` with a margin for the kerb);
- **faces**: the part of the obstacles below the bonnet line of any car, ``0.3 m < h <
  0.75 m``: the vertical faces of car bodies, walls and posts. A car's bonnet and roof fill
  its outline with returns; its faces do not, and they give its edges to a centimetre. Within
  about 2 m of the sensor the lowest laser passes above 0.75 m, so the faces alone would
  miss a car right beside the ego car;
- **kerb**: ``0.06 m < h < 0.25 m`` away from any obstacle cell: the kerb's face and top (the
  ground's range noise, about 1 cm in height, stays far below 6 cm);
- **markings**: ``|h| < 0.05 m`` and intensity above 0.5: paint on the ground (asphalt
  reflects about 0.08, paint about 0.85).

Everything here is numpy and scipy; no gymnasium, no ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopark_env.geometry import pose_from_body_center, rectangle_polygon, wrap_angle
from autopark_env.scene import Slot
from autopark_env.vehicle_params import VehicleParams

__all__ = [
    "MapConfig",
    "LidarMap",
    "RowFrame",
    "SlotEstimate",
    "fit_kerb_line",
    "bay_depth_from_markings",
    "estimate_slot",
]

_OFFSET = 1 << 21
"""Cell index offset: keys stay non-negative for |x|, |y| < 2^21 cells (100 km at 5 cm)."""
_SHIFT = 1 << 22


@dataclass(frozen=True)
class MapConfig:
    """Height bands, region of interest and grid of :class:`LidarMap` (metres)."""

    resolution: float = 0.05
    """Grid cell size [m]."""
    obstacle_band: tuple[float, float] = (0.30, 1.90)
    """Heights above the ground kept as obstacle returns [m]."""
    face_band: tuple[float, float] = (0.30, 0.75)
    """Heights above the ground of the returns that measure the obstacles' edges [m]."""
    kerb_band: tuple[float, float] = (0.06, 0.25)
    """Heights above the ground kept as kerb returns [m]."""
    marking_height: float = 0.05
    """Largest |height| of a ground return that may be paint [m]."""
    marking_intensity: float = 0.5
    """Smallest intensity of paint."""
    roi_front: float = 16.0
    """Region of interest ahead of the sensor [m] (the paper's 16 m)."""
    roi_back: float = 20.0
    """Behind the sensor [m] (the paper's 8 m is one frame's; the map keeps more, so that a
    car starting beside the slot sees the neighbour behind it)."""
    roi_left: float = 8.0
    """Left of the sensor [m] (the paper's 8 m)."""
    roi_right: float = 10.0
    """Right of the sensor [m] (the paper's 10 m)."""
    cluster_tolerance: float = 0.3
    """Two obstacle cells closer than this belong to one object [m] (Euclidean clustering
    on the accumulated grid; parked cars stand at least 0.5 m apart)."""
    min_cluster_cells: int = 4
    """Smaller clusters are dropped as noise."""

    def __post_init__(self) -> None:
        if not 0.005 <= self.resolution <= 0.5:
            raise ValueError(f"map.resolution must lie in [0.005, 0.5] m, got {self.resolution}")
        for name in ("obstacle_band", "face_band", "kerb_band"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"map.{name} must be (low, high) with low < high, got {(lo, hi)}")
        for name in ("roi_front", "roi_back", "roi_left", "roi_right", "cluster_tolerance"):
            if not getattr(self, name) > 0:
                raise ValueError(f"map.{name} must be > 0, got {getattr(self, name)}")
        if self.min_cluster_cells < 1:
            raise ValueError(f"map.min_cluster_cells must be >= 1, got {self.min_cluster_cells}")


@dataclass(frozen=True)
class RowFrame:
    """The parked row's frame: origin on the kerb face, ``u`` along the row, ``v`` across.

    ``v`` grows toward the aisle (to the left of a car driving along +u), so the row lies
    at ``v > 0`` and the kerb face at ``v = 0``.
    """

    x0: float
    y0: float
    yaw: float
    """Direction of the row [rad]."""

    def to_row(self, xy: np.ndarray) -> np.ndarray:
        """World points (..., 2) -> row frame (u, v)."""
        xy = np.asarray(xy, dtype=float)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        dx, dy = xy[..., 0] - self.x0, xy[..., 1] - self.y0
        return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)

    def to_world(self, uv: np.ndarray) -> np.ndarray:
        """Row-frame points (..., 2) -> world (x, y)."""
        uv = np.asarray(uv, dtype=float)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.stack(
            [self.x0 + c * uv[..., 0] - s * uv[..., 1], self.y0 + s * uv[..., 0] + c * uv[..., 1]],
            axis=-1,
        )


def _keys(xy: np.ndarray, resolution: float):
    """Sorted unique cell keys of ``xy`` (n, 2), the points in each, and their coordinate sums."""
    ij = np.floor(xy / resolution).astype(np.int64) + _OFFSET
    keys, inverse, counts = np.unique(
        ij[:, 0] * _SHIFT + ij[:, 1], return_inverse=True, return_counts=True
    )
    sums = np.stack(
        [np.bincount(inverse, weights=xy[:, 0]), np.bincount(inverse, weights=xy[:, 1])], axis=1
    )
    return keys, counts, sums


class _Layer:
    """Cells of one layer: sorted keys, the number of returns in each, their coordinate sums.

    A cell's point is the mean of its returns, not its centre, so that a surface on a cell
    boundary is not moved by half a cell.
    """

    def __init__(self) -> None:
        self.keys = np.zeros(0, dtype=np.int64)
        self.counts = np.zeros(0)
        self.sums = np.zeros((0, 2))

    def add(self, xy: np.ndarray, resolution: float) -> None:
        if len(xy) == 0:
            return
        keys, counts, sums = _keys(xy, resolution)
        idx = np.searchsorted(self.keys, keys)
        found = idx < len(self.keys)
        found[found] = self.keys[idx[found]] == keys[found]
        self.counts[idx[found]] += counts[found]
        self.sums[idx[found]] += sums[found]
        new = ~found
        if np.any(new):
            self.keys = np.insert(self.keys, idx[new], keys[new])
            self.counts = np.insert(self.counts, idx[new], counts[new].astype(float))
            self.sums = np.insert(self.sums, idx[new], sums[new], axis=0)

    def points(self) -> np.ndarray:
        """Mean position of the returns of each cell, shape (m, 2) [m]."""
        return self.sums / self.counts[:, None] if len(self.keys) else np.zeros((0, 2))


class LidarMap:
    """Accumulated obstacle, kerb and marking returns in the world frame.

    Parameters
    ----------
    config : MapConfig or None
    """

    def __init__(self, config: MapConfig | None = None) -> None:
        self.config = config or MapConfig()
        self.scans = 0
        self._obstacle = _Layer()
        self._faces = _Layer()
        self._kerb = _Layer()
        self._marking = _Layer()
        self._cache: dict = {}

    # Input ----------------------------------------------------------------------------
    def add_scan(self, points: np.ndarray, sensor_pose) -> None:
        """Add one scan.

        Parameters
        ----------
        points : array, shape (n, 4)
            ``[x, y, z, intensity]`` in the sensor frame (x forward, y left, z up) [m].
        sensor_pose : (x, y, z, yaw)
            World pose of the sensor when it took the scan; ``z`` is its height above the
            ground [m].
        """
        cfg = self.config
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] < 3:
            raise ValueError(f"points must have shape (n, 4), got {pts.shape}")
        sx, sy, sz, syaw = (float(v) for v in sensor_pose)
        px, py = pts[:, 0], pts[:, 1]
        roi = (
            (px < cfg.roi_front)
            & (px > -cfg.roi_back)
            & (py < cfg.roi_left)
            & (py > -cfg.roi_right)
        )
        pts = pts[roi]
        h = pts[:, 2] + sz
        obstacle = (h > cfg.obstacle_band[0]) & (h < cfg.obstacle_band[1])
        faces = (h > cfg.face_band[0]) & (h < cfg.face_band[1])
        kerb = (h > cfg.kerb_band[0]) & (h < cfg.kerb_band[1])
        marking = (np.abs(h) < cfg.marking_height) & (pts[:, 3] > cfg.marking_intensity)
        c, s = math.cos(syaw), math.sin(syaw)
        world = np.stack(
            [sx + c * pts[:, 0] - s * pts[:, 1], sy + s * pts[:, 0] + c * pts[:, 1]], axis=1
        )
        res = cfg.resolution
        self._obstacle.add(world[obstacle], res)
        self._faces.add(world[faces], res)
        self._kerb.add(world[kerb], res)
        self._marking.add(world[marking], res)
        self.scans += 1
        self._cache.clear()

    # Layers ---------------------------------------------------------------------------
    def obstacle_points(self) -> np.ndarray:
        """Points of the obstacle cells (their returns' mean), shape (m, 2) [m], world frame."""
        return self._obstacle.points()

    def marking_points(self) -> tuple[np.ndarray, np.ndarray]:
        """Points of the paint cells (m, 2) [m], world frame, and their return counts (m,)."""
        return self._marking.points(), self._marking.counts

    def kerb_points(self, clearance: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
        """Kerb cells farther than ``clearance`` from any obstacle cell: centres (m, 2), counts (m,).

        The lower edge of car bodies and the feet of walls and posts fall in the kerb's
        height band too; dropping cells next to an obstacle cell leaves the kerb itself.
        """
        key = ("kerb", clearance)
        if key not in self._cache:
            kerb = self._kerb.points()
            counts = self._kerb.counts
            obstacles = self.obstacle_points()
            if len(kerb) and len(obstacles):
                from scipy.spatial import cKDTree

                d, _ = cKDTree(obstacles).query(kerb, distance_upper_bound=clearance)
                keep = ~np.isfinite(d)
                kerb, counts = kerb[keep], counts[keep]
            self._cache[key] = (kerb, counts)
        return self._cache[key]

    def clusters(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Obstacle cells grouped into objects.

        Each item is ``(cells (m, 2), face cells (f, 2), face counts (f,))`` [m], world
        frame: the object's cell centres, and those of its cells on vertical faces (the
        face band) with their return counts. The perception library's Euclidean clustering,
        run on the accumulated cell centres instead of one scan's points
        (``cluster_tolerance`` link length).
        """
        if "clusters" not in self._cache:
            from autopark_env.perception import euclidean_clustering

            cfg = self.config
            pts = self.obstacle_points()
            out = []
            if len(pts) >= cfg.min_cluster_cells:
                result = euclidean_clustering(
                    pts,
                    tolerance=cfg.cluster_tolerance,
                    min_size=cfg.min_cluster_cells,
                    max_size=max(len(pts), cfg.min_cluster_cells),
                )
                keys = self._obstacle.keys
                faces = self._faces
                pos = np.searchsorted(faces.keys, keys)
                pos = np.minimum(pos, max(len(faces.keys) - 1, 0))
                is_face = faces.keys[pos] == keys if len(faces.keys) else np.zeros(len(keys), bool)
                face_count = np.where(is_face, faces.counts[pos] if len(faces.keys) else 0.0, 0.0)
                for idx in result.clusters:
                    f = idx[is_face[idx]]
                    out.append((pts[idx], pts[f], face_count[f]))
            self._cache["clusters"] = out
        return self._cache["clusters"]

    def rectangles(self, method: str = "l_shape") -> np.ndarray:
        """One rectangle per cluster, shape (k, 5) ``[cx, cy, yaw, length, width]`` [m, rad].

        Fitted by the perception library (``method`` 'l_shape' or 'min_area') to the face
        cells (all cells when fewer than 30 lie on faces), then each side moved onto its
        face (:func:`refine_rectangle`).
        """
        key = ("rectangles", method)
        if key not in self._cache:
            from autopark_env.perception import fit_rectangle

            rects = []
            for cells, faces, counts in self.clusters():
                # The heading from the outline (face cells) when there is one: bonnets and
                # roofs fill a car's footprint, which blunts the L-shape criterion.
                basis = faces if len(faces) >= 30 else cells
                rects.append(
                    refine_rectangle(cells, fit_rectangle(basis, method=method), faces, counts)
                )
            self._cache[key] = np.array(rects, dtype=float).reshape(-1, 5)
        return self._cache[key]


def _weighted_quantile(values: np.ndarray, weights: np.ndarray, q: float) -> float:
    order = np.argsort(values, kind="stable")
    v, w = values[order], weights[order]
    cum = np.cumsum(w)
    return float(v[min(int(np.searchsorted(cum, q * cum[-1])), len(v) - 1)])


def face_position(
    offsets: np.ndarray, weights: np.ndarray | None = None, depth: float = 0.08
) -> float:
    """Position of a surface seen edge-on, from the offsets (n,) [m] of its returns.

    The returns of a flat face scatter symmetrically about it (range and pose noise), so
    their extreme overshoots the face by a few noise widths; the (count-weighted) median of
    the returns within ``depth`` of the weighted 98th percentile does not. Weights are the
    returns per cell: cells hit once by a stray return count little, the face's cells a lot.
    """
    offsets = np.asarray(offsets, dtype=float)
    if len(offsets) == 0:
        raise ValueError("face_position needs at least one offset")
    w = np.ones(len(offsets)) if weights is None else np.asarray(weights, dtype=float)
    top = _weighted_quantile(offsets, w, 0.98)
    near = (offsets > top - depth) & (offsets <= top + depth)
    if not np.any(near):
        return top
    return _weighted_quantile(offsets[near], w[near], 0.5)


def refine_rectangle(
    points: np.ndarray,
    rectangle: np.ndarray,
    faces: np.ndarray | None = None,
    face_counts: np.ndarray | None = None,
) -> np.ndarray:
    """The rectangle (5,) with each side moved onto its face.

    ``points`` (n, 2) are the cluster the rectangle bounds; ``faces`` (m, 2) the cells of it
    on vertical faces (below the bonnet line), ``face_counts`` (m,) their returns. Where
    face cells with at least 5 returns lie within 0.1 m of a side and spread over more than
    0.3 m along it (the face was seen), the side goes to :func:`face_position` of them;
    elsewhere to the 99.8th percentile of the cluster's cells.
    The heading is kept. A box that bounds every return is as large as the noisiest
    return; this one is not.
    """
    pts = np.asarray(points, dtype=float)
    cx, cy, yaw, _, _ = (float(v) for v in rectangle)
    if len(pts) < 8:
        return np.asarray(rectangle, dtype=float).copy()
    c, s = math.cos(yaw), math.sin(yaw)

    def local(xy):
        dx, dy = xy[:, 0] - cx, xy[:, 1] - cy
        return c * dx + s * dy, -s * dx + c * dy

    a, b = local(pts)
    if faces is not None and len(faces):
        fa, fb = local(np.asarray(faces, dtype=float).reshape(-1, 2))
        fw = np.ones(len(fa)) if face_counts is None else np.asarray(face_counts, dtype=float)
    else:
        fa = fb = fw = np.zeros(0)

    def side(all_offsets, face_offsets, across):
        extreme = float(np.percentile(all_offsets, 99.8))
        near = face_offsets > extreme - 0.1
        # A face seen edge-on spreads along the side; the end of the perpendicular face
        # (the side itself unseen) is a short clump at the corner, and its extreme is the
        # corner.
        if np.sum(fw[near]) >= 5 and np.ptp(across[near]) > 0.3:
            return face_position(face_offsets[near], fw[near])
        return extreme

    a1, a0 = side(a, fa, fb), -side(-a, -fa, fb)
    b1, b0 = side(b, fb, fa), -side(-b, -fb, fa)
    am, bm = (a0 + a1) / 2, (b0 + b1) / 2
    return np.array([cx + c * am - s * bm, cy + s * am + c * bm, yaw, a1 - a0, b1 - b0])


def fit_kerb_line(
    points: np.ndarray,
    yaw_hint: float,
    weights: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    iterations: int = 200,
    inlier_distance: float = 0.2,
    min_inliers: int = 40,
) -> tuple[float, float, float] | None:
    """The kerb's face line from kerb cells: ``(x0, y0, yaw)`` of a point on it and its direction.

    RANSAC over point pairs, restricted to directions within 20 deg of ``yaw_hint`` (the
    row's rough direction), then a total-least-squares refit of the inliers. The face (the
    side toward the aisle, on the left of ``yaw_hint``) is found by :func:`face_position`
    on the inliers' offsets weighted by their return counts (``weights``), because the
    kerb's top shows as a 0.3 m wide band behind it.

    Returns None with fewer than ``min_inliers`` supporting cells.
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) < min_inliers:
        return None
    w = np.ones(len(pts)) if weights is None else np.asarray(weights, dtype=float)
    rng = rng or np.random.default_rng(0)
    best = None
    best_count = 0
    n = len(pts)
    for _ in range(iterations):
        a, b = rng.integers(0, n, size=2)
        d = pts[b] - pts[a]
        norm = math.hypot(d[0], d[1])
        if norm < 1.0:
            continue
        yaw = math.atan2(d[1], d[0])
        dyaw = (yaw - yaw_hint + math.pi / 2) % math.pi - math.pi / 2
        if abs(dyaw) > math.radians(20.0):
            continue
        normal = np.array([-d[1], d[0]]) / norm
        dist = np.abs((pts - pts[a]) @ normal)
        count = int(np.count_nonzero(dist < inlier_distance))
        if count > best_count:
            best_count, best = count, (pts[a], normal)
    if best is None or best_count < min_inliers:
        return None
    p0, normal = best
    keep = np.abs((pts - p0) @ normal) < inlier_distance
    inliers, wi = pts[keep], w[keep]
    centre = inliers.mean(axis=0)
    _, _, vt = np.linalg.svd(inliers - centre, full_matrices=False)
    direction = vt[0]
    if direction @ np.array([math.cos(yaw_hint), math.sin(yaw_hint)]) < 0:
        direction = -direction
    yaw = math.atan2(direction[1], direction[0])
    left = np.array([-direction[1], direction[0]])
    offsets = (inliers - centre) @ left
    face = face_position(offsets, wi)
    origin = centre + face * left
    return float(origin[0]), float(origin[1]), yaw


@dataclass(frozen=True)
class SlotEstimate:
    """A detected slot measured in the row frame, and the goal pose it implies.

    ``slot`` spans the free space from the kerb (``v = 0``) to the row's aisle edge, between
    the facing edges of its two neighbours, as the env's scenes define a slot; the goal is
    the rear-axle pose of the car body centred in it (parallel: heading along the row;
    perpendicular: reversed in, nose toward the aisle).
    """

    slot: Slot
    goal: np.ndarray
    """Rear-axle goal pose (x, y, yaw), shape (3,) [m, m, rad]."""
    row: RowFrame
    kerb_seen: bool
    """Whether the kerb line was fitted (else the neighbours' far edges stand in for it)."""
    bay_depth: float | None
    """Perpendicular: the bay depth read off the painted bay lines [m], when seen."""
    before: np.ndarray
    """Rectangle (5,) of the neighbour behind the slot (smaller u)."""
    after: np.ndarray
    """Rectangle (5,) of the neighbour ahead of the slot."""


def _uv_extents(rects: np.ndarray, row: RowFrame) -> tuple[np.ndarray, np.ndarray]:
    """(k, 2) extents along u and along v of each rectangle's corners in the row frame."""
    corners = np.array([rectangle_polygon(*r) for r in rects]).reshape(-1, 4, 2)
    uv = row.to_row(corners)
    u, v = uv[..., 0], uv[..., 1]
    return np.stack([u.min(axis=1), u.max(axis=1)], 1), np.stack([v.min(axis=1), v.max(axis=1)], 1)


def line_end(values: np.ndarray, weights: np.ndarray, bin_size: float = 0.01) -> float:
    """Far end [m] of a painted line from its returns' positions along it (n,) and counts.

    A line is a filled strip: its returns are spread evenly along it and blurred at the end
    by the noise, so the end is where the return density falls to half of the line's
    (median over the inner part), found on ``bin_size`` bins smoothed over 5 cm.
    """
    values = np.asarray(values, dtype=float)
    weights = np.asarray(weights, dtype=float)
    lo, hi = float(values.min()), float(values.max())
    n = max(int(math.ceil((hi - lo) / bin_size)) + 1, 2)
    hist = np.bincount(((values - lo) / bin_size).astype(int), weights=weights, minlength=n)
    kernel = np.ones(5) / 5.0
    smooth = np.convolve(hist, kernel, mode="same")
    inner = smooth[: max(int(0.7 * len(smooth)), 1)]
    level = 0.5 * float(np.median(inner[inner > 0])) if np.any(inner > 0) else 0.0
    above = np.flatnonzero(smooth >= level)
    return lo + (float(above[-1]) + 0.5) * bin_size if len(above) else hi


def bay_depth_from_markings(
    points: np.ndarray,
    counts: np.ndarray,
    row: RowFrame,
    u_range: tuple[float, float],
    v_max: float,
) -> float | None:
    """Depth of perpendicular bays from their painted lines [m], or None.

    Bay lines run across the row from the kerb; the aisle end of each line (:func:`line_end`
    of its returns along ``v``) is the bay's depth. Lines are told apart along ``u``
    (clustering with a 0.15 m link); a cluster counts as a bay line when it is narrow along
    the row (< 0.4 m) and at least 0.8 m long across it. The median of their ends is returned.
    """
    if len(points) == 0:
        return None
    from autopark_env.perception import euclidean_clustering

    uv = row.to_row(points)
    keep = (uv[:, 0] > u_range[0]) & (uv[:, 0] < u_range[1]) & (uv[:, 1] > 0.3) & (uv[:, 1] < v_max)
    uv, w = uv[keep], np.asarray(counts, dtype=float)[keep]
    if len(uv) < 5:
        return None
    result = euclidean_clustering(uv[:, :1], tolerance=0.15, min_size=5, max_size=len(uv))
    ends = []
    for idx in result.clusters:
        line = uv[idx]
        if np.ptp(line[:, 0]) < 0.4 and np.ptp(line[:, 1]) > 0.8:
            ends.append(line_end(line[:, 1], w[idx]))
    return float(np.median(ends)) if ends else None


def estimate_slot(
    lidar_map: LidarMap,
    rectangles: np.ndarray,
    detected: Slot,
    vehicle: VehicleParams,
    min_parallel_depth: float | None = None,
    rng: np.random.Generator | None = None,
) -> SlotEstimate:
    """Measure ``detected`` (a :func:`detect_slots` slot) in the row frame; see :class:`SlotEstimate`.

    Parameters
    ----------
    lidar_map : LidarMap
        The accumulated returns (kerb and marking layers are read).
    rectangles : array, shape (k, 5)
        Obstacle rectangles of the map, world frame.
    detected : Slot
        The slot found by the perception library (its centre, row direction, length).
    vehicle : VehicleParams
    min_parallel_depth : float or None
        A parallel slot is taken at least this deep [m] (default: the car's width plus
        0.15 m on each side), when its neighbours are narrower.
    """
    rects = np.asarray(rectangles, dtype=float).reshape(-1, 5)
    # The row frame: the kerb when its line is seen, else the detected slot's far edge.
    c, s = math.cos(detected.yaw), math.sin(detected.yaw)
    far_edge = np.array([detected.x + s * detected.depth / 2, detected.y - c * detected.depth / 2])
    guess = RowFrame(float(far_edge[0]), float(far_edge[1]), float(detected.yaw))
    kerb_pts, kerb_counts = lidar_map.kerb_points()
    kerb = None
    if len(kerb_pts):
        uv = guess.to_row(kerb_pts)
        near = (np.abs(uv[:, 0]) < 25.0) & (uv[:, 1] > -3.0) & (uv[:, 1] < 1.0)
        kerb = fit_kerb_line(kerb_pts[near], detected.yaw, kerb_counts[near], rng=rng)
    if kerb is not None and abs(wrap_angle(kerb[2] - detected.yaw)) < math.radians(8.0):
        row = RowFrame(*kerb)
        kerb_seen = True
    else:
        row = guess
        kerb_seen = False

    u_slot = float(row.to_row(np.array([detected.x, detected.y]))[0])
    s0, s1 = u_slot - detected.length / 2, u_slot + detected.length / 2
    ue, ve = _uv_extents(rects, row)
    carlike = (rects[:, 3] > 3.0) & (rects[:, 3] < 6.5) & (rects[:, 4] > 1.3) & (rects[:, 4] < 2.6)
    in_row = carlike & (ve[:, 0] > -0.5) & (ve[:, 0] < 2.0) & (ve[:, 1] < 7.5)
    top = float(ve[in_row, 1].max()) if np.any(in_row) else detected.depth
    overlap = np.minimum(ve[:, 1], top - 0.2) - np.maximum(ve[:, 0], 0.2)
    row_obstacle = (overlap > 0.2) & (rects[:, 3] < 8.0)
    centre_u = ue.mean(axis=1)
    before_idx = np.flatnonzero(row_obstacle & (centre_u < u_slot) & (ue[:, 1] < s0 + 0.5))
    after_idx = np.flatnonzero(row_obstacle & (centre_u > u_slot) & (ue[:, 0] > s1 - 0.5))
    if len(before_idx) == 0 or len(after_idx) == 0:
        raise ValueError("the slot's two neighbours are not both among the rectangles")
    b = before_idx[int(np.argmax(ue[before_idx, 1]))]
    a = after_idx[int(np.argmin(ue[after_idx, 0]))]
    s0, s1 = float(ue[b, 1]), float(ue[a, 0])

    bay = None
    if detected.kind == "parallel":
        depth = max(float(ve[b, 1]), float(ve[a, 1]))
        floor = vehicle.width + 0.3 if min_parallel_depth is None else min_parallel_depth
        depth = max(depth, floor)
        yaw = row.yaw
    else:
        near_row = in_row & (np.abs(centre_u - u_slot) < 20.0)
        depth = float(ve[near_row, 1].max()) if np.any(near_row) else float(max(ve[b, 1], ve[a, 1]))
        # Parts of cars (seen from afar or cut by the view) reach the row's front too.
        part = (
            (np.abs(centre_u - u_slot) < 20.0)
            & (np.minimum(ve[:, 1], depth) - np.maximum(ve[:, 0], 0.5) > 0.5)
            & (ve[:, 1] < depth + 1.0)
        )
        if np.any(part):
            depth = max(depth, float(ve[part, 1].max()))
        bay = bay_depth_from_markings(
            *lidar_map.marking_points(), row, (u_slot - 20.0, u_slot + 20.0), depth + 1.0
        )
        if bay is not None:
            depth = max(depth, bay)
        yaw = row.yaw + math.pi / 2
    centre = row.to_world(np.array([(s0 + s1) / 2, depth / 2]))
    goal = pose_from_body_center((float(centre[0]), float(centre[1]), yaw), vehicle)
    slot = Slot(float(centre[0]), float(centre[1]), float(row.yaw), s1 - s0, depth, detected.kind)
    return SlotEstimate(
        slot=slot,
        goal=goal,
        row=row,
        kerb_seen=kerb_seen,
        bay_depth=bay,
        before=rects[b].copy(),
        after=rects[a].copy(),
    )
