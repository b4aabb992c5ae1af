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

Everything here is numpy and scipy; no gymnasium, no ground truth. The edges of the fitted
rectangles are measured by :mod:`agents.policies.expert.faces`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.policies.expert.faces import refine_rectangle

__all__ = ["MapConfig", "LidarMap", "RowFrame"]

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
        """Kerb cells farther than ``clearance`` [m] from any obstacle: points (m, 2), counts (m,).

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
        face (:func:`~agents.policies.expert.faces.refine_rectangle`).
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
