"""Which points have no other point within a distance: a bucket grid, checked by a k-d tree.

:func:`far_from` answers what ``scipy.spatial.cKDTree(others).query(points,
distance_upper_bound=clearance)`` answers (no neighbour found), on a grid of buckets as
large as the clearance: only the eight neighbouring buckets can hold a point that close.
Where a distance lies within ``MARGIN`` of the clearance the grid's arithmetic is not
trusted and the k-d tree decides, so the answer is the k-d tree's.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["far_from", "MARGIN"]

MARGIN = 1e-9
"""Distances [m] this close to the clearance are left to the k-d tree."""
_MAX_BUCKETS = 1 << 22
"""Larger grids (a scene over about 300 m across at 0.15 m): the k-d tree alone."""


def far_from(points: np.ndarray, others: np.ndarray, clearance: float) -> np.ndarray:
    """Mask (n,) of the ``points`` (n, 2) with no point of ``others`` (m, 2) closer than
    ``clearance`` [m] (as the k-d tree's ``distance_upper_bound`` has it); both finite."""
    pts = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
    oth = np.ascontiguousarray(others, dtype=float).reshape(-1, 2)
    if len(pts) == 0 or len(oth) == 0:
        return np.ones(len(pts), dtype=bool)
    side = clearance + 2.0 * MARGIN
    # One compiled pass: numpy's min and max along the rows of an (m, 2) array took
    # longer than the whole grid test.
    low, high = _extent(oth)
    shape = np.floor((high - low) / side).astype(np.int64) + 1
    if shape[0] * shape[1] > _MAX_BUCKETS:
        return _tree_far_from(pts, oth, clearance)
    status = _grid_status(pts, oth, low, side, int(shape[0]), int(shape[1]), clearance, MARGIN)
    undecided = status < 0
    if np.any(undecided):
        status[undecided] = _tree_far_from(pts[undecided], oth, clearance)
    return status.astype(bool)


def _tree_far_from(pts: np.ndarray, oth: np.ndarray, clearance: float) -> np.ndarray:
    from scipy.spatial import cKDTree

    d, _ = cKDTree(oth).query(pts, distance_upper_bound=clearance)
    return ~np.isfinite(d)


@numba.njit(cache=True)
def _extent(xy):  # pragma: no cover (compiled)
    """The least and the largest x and y of the points ``xy`` (m >= 1, 2), as two (2,)."""
    low = np.empty(2)
    high = np.empty(2)
    for d in range(2):
        low[d] = xy[0, d]
        high[d] = xy[0, d]
    for k in range(1, xy.shape[0]):
        for d in range(2):
            v = xy[k, d]
            if v < low[d]:
                low[d] = v
            if v > high[d]:
                high[d] = v
    return low, high


@numba.njit(cache=True)
def _grid_status(pts, oth, low, side, nx, ny, clearance, margin):  # pragma: no cover (compiled)
    """Per point: 1 far from every other, 0 near one, -1 within ``margin`` of the clearance.

    The others are sorted into ``nx`` x ``ny`` buckets of ``side`` from ``low``; a point's
    nearest other within ``side`` lies in its own bucket or one of the eight around it.
    """
    m = oth.shape[0]
    bucket = np.empty(m, dtype=np.int64)
    starts = np.zeros(nx * ny + 1, dtype=np.int64)
    for k in range(m):
        ix = min(int(math.floor((oth[k, 0] - low[0]) / side)), nx - 1)
        iy = min(int(math.floor((oth[k, 1] - low[1]) / side)), ny - 1)
        bucket[k] = ix * ny + iy
        starts[bucket[k] + 1] += 1
    for c in range(nx * ny):
        starts[c + 1] += starts[c]
    fill = starts[:-1].copy()
    members = np.empty(m, dtype=np.int64)
    for k in range(m):
        members[fill[bucket[k]]] = k
        fill[bucket[k]] += 1
    near2 = (clearance - margin) ** 2
    far2 = (clearance + margin) ** 2
    out = np.empty(pts.shape[0], dtype=np.int8)
    for p in range(pts.shape[0]):
        px, py = pts[p, 0], pts[p, 1]
        ix = int(math.floor((px - low[0]) / side))
        iy = int(math.floor((py - low[1]) / side))
        best = np.inf
        for i in range(max(ix - 1, 0), min(ix + 2, nx)):
            for j in range(max(iy - 1, 0), min(iy + 2, ny)):
                c = i * ny + j
                for t in range(starts[c], starts[c + 1]):
                    k = members[t]
                    dx, dy = oth[k, 0] - px, oth[k, 1] - py
                    best = min(best, dx * dx + dy * dy)
        out[p] = 0 if best < near2 else (1 if best > far2 else -1)
    return out
