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

import numba
import numpy as np

from autopark_env.perception.boxes import min_area_rectangles
from autopark_env.perception.clustering import euclidean_clustering
from autopark_env.perception.roi import band_mask

__all__ = ["detect_kerbs", "kerb_pieces"]


_DENSE_CELLS = 1 << 22
"""Largest grid (cells) of the occupied box that :func:`_near_cells` allocates."""


def _cell_keys(xy: np.ndarray, cell: float) -> np.ndarray:
    ij = np.floor(xy / cell).astype(np.int64)
    return ij[:, 0] * 1_000_003 + ij[:, 1]


@numba.njit(cache=True)
def _near_cells(occ, xy, cell, max_cells):
    """Whether each point of ``xy`` lies in a grid cell (side ``cell``) occupied by a point
    of ``occ`` or in one of its 8 neighbours, and whether the answer was computed: False
    when the occupied cells' box exceeds ``max_cells`` cells."""
    n = xy.shape[0]
    near = np.zeros(n, dtype=np.bool_)
    if occ.shape[0] == 0 or n == 0:
        return near, True
    i_lo = np.iinfo(np.int64).max
    i_hi = np.iinfo(np.int64).min
    j_lo = i_lo
    j_hi = i_hi
    oi = np.empty(occ.shape[0], dtype=np.int64)
    oj = np.empty(occ.shape[0], dtype=np.int64)
    for k in range(occ.shape[0]):
        oi[k] = np.int64(np.floor(occ[k, 0] / cell))
        oj[k] = np.int64(np.floor(occ[k, 1] / cell))
        i_lo = min(i_lo, oi[k])
        i_hi = max(i_hi, oi[k])
        j_lo = min(j_lo, oj[k])
        j_hi = max(j_hi, oj[k])
    # The occupied cells grown by one cell on a dense grid over their box (plus a margin).
    ni = i_hi - i_lo + 3
    nj = j_hi - j_lo + 3
    if float(ni) * float(nj) > max_cells:
        return near, False
    grid = np.zeros((ni, nj), dtype=np.bool_)
    for k in range(occ.shape[0]):
        a = oi[k] - i_lo + 1
        b = oj[k] - j_lo + 1
        for da in range(-1, 2):
            for db in range(-1, 2):
                grid[a + da, b + db] = True
    for k in range(n):
        a = np.int64(np.floor(xy[k, 0] / cell)) - i_lo + 1
        b = np.int64(np.floor(xy[k, 1] / cell)) - j_lo + 1
        if 0 <= a < ni and 0 <= b < nj:
            near[k] = grid[a, b]
    return near, True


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
    rects, members = kerb_pieces(
        pts[low, :2],
        occupied_xy,
        clearance=clearance,
        tolerance=tolerance,
        min_size=min_size,
        min_length=min_length,
        max_width=max_width,
    )
    return rects, [low[m] for m in members]


def kerb_pieces(
    low_xy,
    occupied_xy=None,
    *,
    clearance: float = 0.3,
    tolerance: float = 0.25,
    min_size: int = 10,
    min_length: float = 0.5,
    max_width: float = 0.6,
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Kerb pieces among ``low_xy`` (N, 2) [m], the ground positions of the points already
    known to lie in the kerb band (:data:`~autopark_env.perception.classes.KERB`).

    The rest of :func:`detect_kerbs`: points near ``occupied_xy`` are left out, the others
    clustered, and the long thin clusters kept. Returns the rectangles (k, 5) and the
    indices into ``low_xy`` of each piece.
    """
    empty = (np.zeros((0, 5)), [])
    low = np.arange(len(low_xy))
    if low.shape[0] < min_size:
        return empty
    xy = np.asarray(low_xy, dtype=np.float64)
    if occupied_xy is not None and len(occupied_xy):
        occ = np.ascontiguousarray(np.asarray(occupied_xy, dtype=np.float64)[:, :2])
        near, dense = _near_cells(occ, np.ascontiguousarray(xy), float(clearance), _DENSE_CELLS)
        if not dense:  # far-flung points: the occupied cells as a sorted set of keys
            base = np.unique(_cell_keys(occ, clearance))
            shifts = np.array([di * 1_000_003 + dj for di in (-1, 0, 1) for dj in (-1, 0, 1)])
            dilated = np.unique((base[:, None] + shifts[None, :]).ravel())
            near = np.isin(_cell_keys(xy, clearance), dilated)
        low, xy = low[~near], xy[~near]
    if low.shape[0] < min_size:
        return empty
    res = euclidean_clustering(xy, tolerance, min_size, max(min_size, xy.shape[0]))
    boxes = min_area_rectangles(xy, res.clusters)
    keep = [i for i, rect in enumerate(boxes) if rect[3] >= min_length and rect[4] <= max_width]
    if not keep:
        return empty
    return boxes[keep], [low[res.clusters[i]] for i in keep]
