"""Where a surface seen edge-on lies, from the LiDAR returns scattered about it.

The returns of a flat face scatter symmetrically about it (range and pose noise), so a box
that bounds every return is as large as the noisiest return. :func:`face_position` measures
one face; :func:`refine_rectangle` moves each side of a fitted rectangle onto its face.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["face_position", "refine_rectangle"]


@numba.njit(cache=True)
def _weighted_quantile(values, weights, q):  # pragma: no cover (compiled)
    """The value at which the cumulated weights (in value order, ties in input order)
    first reach the fraction ``q`` of their total."""
    order = np.argsort(values, kind="mergesort")
    cum = np.cumsum(weights[order])
    i = np.searchsorted(cum, q * cum[-1])
    return values[order[min(i, len(values) - 1)]]


@numba.njit(cache=True)
def _face_position(offsets, weights, depth):  # pragma: no cover (compiled)
    top = _weighted_quantile(offsets, weights, 0.98)
    near = (offsets > top - depth) & (offsets <= top + depth)
    if not np.any(near):
        return top
    return _weighted_quantile(offsets[near], weights[near], 0.5)


def face_position(
    offsets: np.ndarray, weights: np.ndarray | None = None, depth: float = 0.08
) -> float:
    """Position of a surface seen edge-on, from the offsets (n,) [m] of its returns.

    The returns of a flat face scatter symmetrically about it (range and pose noise), so
    their extreme overshoots the face by a few noise widths; the (count-weighted) median of
    the returns within ``depth`` of the weighted 98th percentile does not. Weights are the
    returns per cell: cells hit once by a stray return count little, the face's cells a lot.
    """
    offsets = np.ascontiguousarray(offsets, dtype=float).reshape(-1)
    if len(offsets) == 0:
        raise ValueError("face_position needs at least one offset")
    w = np.ones(len(offsets)) if weights is None else np.asarray(weights, dtype=float)
    return float(_face_position(offsets, np.ascontiguousarray(w).reshape(-1), float(depth)))


@numba.njit(cache=True)
def _percentile(values, q):  # pragma: no cover (compiled)
    """``np.percentile(values, 100 q)`` (its 'linear' method, the same arithmetic) of the
    1-D ``values``."""
    n = values.shape[0]
    virtual = (n - 1) * q
    if virtual >= n - 1:
        return values.max()
    below = int(math.floor(virtual))
    part = np.partition(values, below)
    lo = part[below]
    hi = part[below + 1 :].min()
    gamma = virtual - below
    diff = hi - lo
    if gamma >= 0.5:
        return hi - diff * (1 - gamma)
    return lo + diff * gamma


@numba.njit(cache=True)
def _sides(a, b, fa, fb, fw, q):  # pragma: no cover (compiled)
    """The four sides ``(a0, a1, b0, b1)`` of :func:`refine_rectangle` from the cells'
    offsets ``a``, ``b`` and the face cells' ``fa``, ``fb`` with their returns ``fw``."""
    a1 = _side(_percentile(a, q), fa, fb, fw)
    a0 = -_side(_percentile(-a, q), -fa, fb, fw)
    b1 = _side(_percentile(b, q), fb, fa, fw)
    b0 = -_side(_percentile(-b, q), -fb, fa, fw)
    return a0, a1, b0, b1


@numba.njit(cache=True)
def _side(extreme, face_offsets, across, weights):  # pragma: no cover (compiled)
    """Where the side whose cells reach ``extreme`` lies (see :func:`refine_rectangle`)."""
    near = face_offsets > extreme - 0.1
    if not np.sum(weights[near]) >= 5:
        return extreme
    along = across[near]
    # A face seen edge-on spreads along the side; the end of the perpendicular face (the
    # side itself unseen) is a short clump at the corner, and its extreme is the corner.
    if not along.max() - along.min() > 0.3:
        return extreme
    return _face_position(face_offsets[near], weights[near], 0.08)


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
        fw = np.ascontiguousarray(fw).reshape(-1)
    else:
        fa = fb = fw = np.zeros(0)

    a0, a1, b0, b1 = _sides(a, b, fa, fb, fw, 99.8 / 100)
    am, bm = (a0 + a1) / 2, (b0 + b1) / 2
    return np.array([cx + c * am - s * bm, cy + s * am + c * bm, yaw, a1 - a0, b1 - b0])
