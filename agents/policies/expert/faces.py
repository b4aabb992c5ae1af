"""Where a surface seen edge-on lies, from the LiDAR returns scattered about it.

The returns of a flat face scatter symmetrically about it (range and pose noise), so a box
that bounds every return is as large as the noisiest return. :func:`face_position` measures
one face; :func:`refine_rectangle` moves each side of a fitted rectangle onto its face.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["face_position", "refine_rectangle"]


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
