"""Kerbs: the low obstacles the height filter's ground margin removes.

The margin that takes the noisy ground out (0.2 m) takes the 0.15 m kerb with it, yet a
kerb bounds a parallel slot and is an obstacle the ground-truth observation lists. So
the band just above the ground (``low_margin < height <= ground_margin``, 5 cm: 6 sigma
of the ground's height noise at the default 1.5 cm range noise) is searched apart:
points there that are not near a point already kept (the low edge of a car body) are
clustered, and long thin clusters are kerb pieces. Seen from the aisle, a kerb shows
only in the gaps between parked cars, so it comes in pieces.
"""

from __future__ import annotations

import math

import numpy as np

from autopark_env.perception.boxes import min_area_rectangle
from autopark_env.perception.clustering import euclidean_clustering
from autopark_env.perception.roi import band_mask

__all__ = ["detect_kerbs"]


def _cell_keys(xy: np.ndarray, cell: float) -> np.ndarray:
    ij = np.floor(xy / cell).astype(np.int64)
    return ij[:, 0] * 1_000_003 + ij[:, 1]


def detect_kerbs(
    points,
    z_ground: float,
    occupied_xy=None,
    *,
    low_margin: float = 0.05,
    ground_margin: float = 0.2,
    clearance: float = 0.3,
    tolerance: float = 0.25,
    min_size: int = 10,
    min_length: float = 0.5,
    max_width: float = 0.6,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Kerb pieces in ``points`` (N, >=3) [m] (any frame with z up, ground at ``z_ground``).

    ``occupied_xy`` (M, 2): points of the obstacles already found; low points within
    about ``clearance`` [m] of one (the same grid cell or a neighbouring one) belong to
    them and are left out. Returns the rectangles (k, 5) ``(cx, cy, yaw, length, width)``
    of the clusters at least ``min_length`` long and at most ``max_width`` wide, and the
    indices into ``points`` of each.
    """
    for where, value in (
        ("low_margin", low_margin),
        ("ground_margin", ground_margin),
        ("clearance", clearance),
        ("min_length", min_length),
        ("max_width", max_width),
        ("z_ground", z_ground),
    ):
        if not (isinstance(value, (int, float)) and math.isfinite(value)):
            raise ValueError(f"detect_kerbs {where} must be a finite number, got {value!r}")
    if not 0 <= low_margin < ground_margin:
        raise ValueError(
            f"detect_kerbs needs 0 <= low_margin < ground_margin, got {low_margin}, {ground_margin}"
        )
    pts = np.asarray(points)
    empty = (np.zeros((0, 5)), [])
    if pts.ndim != 2 or pts.shape[0] == 0:
        return empty
    inf = np.inf
    low = np.flatnonzero(
        band_mask(
            pts,
            (-inf, inf, -inf, inf, z_ground + low_margin, z_ground + ground_margin),
            closed=False,
        )
    )
    low = low[pts[low, 2] <= z_ground + ground_margin]
    if low.shape[0] < min_size:
        return empty
    xy = np.asarray(pts[low, :2], dtype=np.float64)
    if occupied_xy is not None and len(occupied_xy):
        occ = np.asarray(occupied_xy, dtype=np.float64)[:, :2]
        base = np.unique(_cell_keys(occ, clearance))
        # The occupied cells and their 8 neighbours, then one membership test.
        shifts = np.array([di * 1_000_003 + dj for di in (-1, 0, 1) for dj in (-1, 0, 1)])
        dilated = np.unique((base[:, None] + shifts[None, :]).ravel())
        near = np.isin(_cell_keys(xy, clearance), dilated)
        low, xy = low[~near], xy[~near]
    if low.shape[0] < min_size:
        return empty
    res = euclidean_clustering(xy, tolerance, min_size, max(min_size, xy.shape[0]))
    rects, members = [], []
    for c in res.clusters:
        rect = min_area_rectangle(xy[c])
        if rect[3] >= min_length and rect[4] <= max_width:
            rects.append(rect)
            members.append(low[c])
    if not rects:
        return empty
    return np.array(rects), members
