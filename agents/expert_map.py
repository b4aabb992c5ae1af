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
    roi_back: float = 15.0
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


def _keys(xy: np.ndarray, resolution: float) -> np.ndarray:
    ij = np.floor(xy / resolution).astype(np.int64) + _OFFSET
    return np.unique(ij[:, 0] * _SHIFT + ij[:, 1])


def _centres(keys: np.ndarray, resolution: float) -> np.ndarray:
    i = keys // _SHIFT - _OFFSET
    j = keys % _SHIFT - _OFFSET
    return (np.stack([i, j], axis=1).astype(float) + 0.5) * resolution


class LidarMap:
    """Accumulated obstacle, kerb and marking returns in the world frame.

    Parameters
    ----------
    config : MapConfig or None
    """

    def __init__(self, config: MapConfig | None = None) -> None:
        self.config = config or MapConfig()
        self.scans = 0
        self._obstacle = np.zeros(0, dtype=np.int64)
        self._faces = np.zeros(0, dtype=np.int64)
        self._kerb = np.zeros(0, dtype=np.int64)
        self._marking = np.zeros(0, dtype=np.int64)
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
        if np.any(obstacle):
            self._obstacle = np.union1d(self._obstacle, _keys(world[obstacle], res))
        if np.any(faces):
            self._faces = np.union1d(self._faces, _keys(world[faces], res))
        if np.any(kerb):
            self._kerb = np.union1d(self._kerb, _keys(world[kerb], res))
        if np.any(marking):
            self._marking = np.union1d(self._marking, _keys(world[marking], res))
        self.scans += 1
        self._cache.clear()

    # Layers ---------------------------------------------------------------------------
    def obstacle_points(self) -> np.ndarray:
        """Centres of the obstacle cells, shape (m, 2) [m], world frame."""
        return _centres(self._obstacle, self.config.resolution)

    def marking_points(self) -> np.ndarray:
        """Centres of the paint cells, shape (m, 2) [m], world frame."""
        return _centres(self._marking, self.config.resolution)

    def kerb_points(self, clearance: float = 0.15) -> np.ndarray:
        """Centres of the kerb cells farther than ``clearance`` from any obstacle cell (m, 2).

        The lower edge of car bodies and the feet of walls and posts fall in the kerb's
        height band too; dropping cells next to an obstacle cell leaves the kerb itself.
        """
        key = ("kerb", clearance)
        if key not in self._cache:
            kerb = _centres(self._kerb, self.config.resolution)
            obstacles = self.obstacle_points()
            if len(kerb) and len(obstacles):
                from scipy.spatial import cKDTree

                d, _ = cKDTree(obstacles).query(kerb, distance_upper_bound=clearance)
                kerb = kerb[~np.isfinite(d)]
            self._cache[key] = kerb
        return self._cache[key]

    def clusters(self) -> list[np.ndarray]:
        """Obstacle cells grouped into objects: a list of (m_i, 2) arrays [m], world frame.

        The perception library's Euclidean clustering, run on the accumulated cell centres
        instead of one scan's points (``cluster_tolerance`` link length).
        """
        if "clusters" not in self._cache:
            from autopark_env.perception import euclidean_clustering

            cfg = self.config
            pts = self.obstacle_points()
            out: list[np.ndarray] = []
            if len(pts) >= cfg.min_cluster_cells:
                result = euclidean_clustering(
                    pts,
                    tolerance=cfg.cluster_tolerance,
                    min_size=cfg.min_cluster_cells,
                    max_size=max(len(pts), cfg.min_cluster_cells),
                )
                face = np.isin(self._obstacle, self._faces)
                out = [pts[idx] for idx in result.clusters]
                self._cache["cluster_faces"] = [pts[idx[face[idx]]] for idx in result.clusters]
            else:
                self._cache["cluster_faces"] = []
            self._cache["clusters"] = out
        return self._cache["clusters"]

    def rectangles(self, method: str = "l_shape") -> np.ndarray:
        """One rectangle per cluster, shape (k, 5) ``[cx, cy, yaw, length, width]`` [m, rad].

        Fitted by the perception library (``method`` 'l_shape' or 'min_area') to the cell
        centres, then each side moved onto its face (:func:`refine_rectangle`).
        """
        key = ("rectangles", method)
        if key not in self._cache:
            from autopark_env.perception import fit_rectangle

            clusters = self.clusters()
            faces = self._cache["cluster_faces"]
            rects = [
                refine_rectangle(c, fit_rectangle(c, method=method), f)
                for c, f in zip(clusters, faces, strict=True)
            ]
            self._cache[key] = np.array(rects, dtype=float).reshape(-1, 5)
        return self._cache[key]


def face_position(offsets: np.ndarray, depth: float = 0.08) -> float:
    """Position of a surface seen edge-on, from the offsets (n,) [m] of its returns.

    The returns of a flat face scatter symmetrically about it (range and pose noise), so
    their extreme overshoots the face by a few noise widths; the median of the returns
    within ``depth`` of the (98th percentile) extreme does not.
    """
    offsets = np.asarray(offsets, dtype=float)
    if len(offsets) == 0:
        raise ValueError("face_position needs at least one offset")
    top = float(np.percentile(offsets, 98.0))
    near = offsets[(offsets > top - depth) & (offsets <= top + depth)]
    return float(np.median(near)) if len(near) else top


def refine_rectangle(
    points: np.ndarray, rectangle: np.ndarray, faces: np.ndarray | None = None
) -> np.ndarray:
    """The rectangle (5,) with each side moved onto its face.

    ``points`` (n, 2) are the cluster the rectangle bounds; ``faces`` (m, 2) the part of it
    on vertical faces (below the bonnet line). Where at least 5 face returns lie within
    0.1 m of a side, the side goes to :func:`face_position` of them; elsewhere to the 99th
    percentile of all the cluster's returns. The heading is kept. A box that bounds every
    return is as large as the noisiest return; this one is not.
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
    fa, fb = (
        local(np.asarray(faces, dtype=float).reshape(-1, 2))
        if faces is not None
        else (np.zeros(0), np.zeros(0))
    )

    def side(all_offsets, face_offsets):
        extreme = float(np.percentile(all_offsets, 99.0))
        near = face_offsets[face_offsets > extreme - 0.1]
        if len(near) >= 5:
            return face_position(near)
        return extreme

    a1, a0 = side(a, fa), -side(-a, -fa)
    b1, b0 = side(b, fb), -side(-b, -fb)
    am, bm = (a0 + a1) / 2, (b0 + b1) / 2
    return np.array([cx + c * am - s * bm, cy + s * am + c * bm, yaw, a1 - a0, b1 - b0])


def fit_kerb_line(
    points: np.ndarray,
    yaw_hint: float,
    rng: np.random.Generator | None = None,
    iterations: int = 200,
    inlier_distance: float = 0.2,
    min_inliers: int = 40,
) -> tuple[float, float, float] | None:
    """The kerb's face line from kerb cells: ``(x0, y0, yaw)`` of a point on it and its direction.

    RANSAC over point pairs, restricted to directions within 20 deg of ``yaw_hint`` (the
    row's rough direction), then a total-least-squares refit of the inliers. The face (the
    side toward the aisle, on the left of ``yaw_hint``) is found by :func:`face_position`
    on the inliers' offsets, because the kerb's top shows as a 0.3 m wide band behind it.

    Returns None with fewer than ``min_inliers`` supporting cells.
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) < min_inliers:
        return None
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
    inliers = pts[np.abs((pts - p0) @ normal) < inlier_distance]
    centre = inliers.mean(axis=0)
    _, _, vt = np.linalg.svd(inliers - centre, full_matrices=False)
    direction = vt[0]
    if direction @ np.array([math.cos(yaw_hint), math.sin(yaw_hint)]) < 0:
        direction = -direction
    yaw = math.atan2(direction[1], direction[0])
    left = np.array([-direction[1], direction[0]])
    offsets = (inliers - centre) @ left
    face = face_position(offsets)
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


def bay_depth_from_markings(
    points: np.ndarray, row: RowFrame, u_range: tuple[float, float], v_max: float
) -> float | None:
    """Depth of perpendicular bays from their painted lines [m], or None.

    Bay lines run across the row from the kerb; the aisle end of each line (its largest
    ``v``) is the bay's depth. Lines are told apart along ``u`` (clustering with a 0.15 m
    link); a cluster counts as a bay line when it is narrow along the row (< 0.4 m) and
    at least 0.8 m long across it. The median of their ends is returned.
    """
    if len(points) == 0:
        return None
    from autopark_env.perception import euclidean_clustering

    uv = row.to_row(points)
    keep = (uv[:, 0] > u_range[0]) & (uv[:, 0] < u_range[1]) & (uv[:, 1] > 0.3) & (uv[:, 1] < v_max)
    uv = uv[keep]
    if len(uv) < 5:
        return None
    result = euclidean_clustering(uv[:, :1], tolerance=0.15, min_size=5, max_size=len(uv))
    ends = []
    for idx in result.clusters:
        line = uv[idx]
        if np.ptp(line[:, 0]) < 0.4 and np.ptp(line[:, 1]) > 0.8:
            ends.append(float(line[:, 1].max()))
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
    kerb_pts = lidar_map.kerb_points()
    kerb = None
    if len(kerb_pts):
        uv = guess.to_row(kerb_pts)
        near = (np.abs(uv[:, 0]) < 25.0) & (uv[:, 1] > -3.0) & (uv[:, 1] < 1.0)
        kerb = fit_kerb_line(kerb_pts[near], detected.yaw, rng=rng)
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
        bay = bay_depth_from_markings(
            lidar_map.marking_points(), row, (u_slot - 20.0, u_slot + 20.0), depth + 1.0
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
