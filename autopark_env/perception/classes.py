"""Each return's height class: the one pass over a scan that every consumer shares.

The pipeline's pass-through filter, its kerb band and the paint on the ground are all
height bands of the same scan. :func:`classify_points` sorts every point into one of them
in a single pass; the pipeline (:func:`~autopark_env.perception.perceive`) takes its
obstacles and kerb candidates from the classes, the env exposes them with the scan
(``expose_scan``: a fifth column), and the expert's multi-scan map accumulates the
classified points instead of filtering the scan again.

Heights are above the ground under the sensor, ``h = z - z_ground`` (sensor frame z up,
``z_ground`` the ground's z, ``-mount_height`` on flat ground):

=========  =====  ==========================================================================
class      code   points
=========  =====  ==========================================================================
NO_RETURN  0      padding rows (all zero) and rows with a NaN or infinite coordinate
GROUND     1      ``h <= low_margin``, intensity at most ``marking_intensity``
MARKING    2      ``h <= low_margin`` with intensity above ``marking_intensity``: paint
KERB       3      ``low_margin < h <= ground_margin``: kerbs and the low edges of bodies
OBSTACLE   4      ``ground_margin < h < z_max - z_ground``: the pass-through filter's points
ABOVE      5      ``z >= z_max``: above the filter (branches, anything over the sensor)
=========  =====  ==========================================================================
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = [
    "NO_RETURN",
    "GROUND",
    "MARKING",
    "KERB",
    "OBSTACLE",
    "ABOVE",
    "CLASS_NAMES",
    "classify_points",
    "select_in_roi",
    "with_classes",
]

NO_RETURN, GROUND, MARKING, KERB, OBSTACLE, ABOVE = range(6)
CLASS_NAMES = ("no_return", "ground", "marking", "kerb", "obstacle", "above")
"""Name of each class code, in code order."""


def classify_points(
    points,
    z_ground: float,
    z_max: float = 0.0,
    *,
    low_margin: float = 0.05,
    ground_margin: float = 0.2,
    marking_intensity: float = 0.5,
) -> np.ndarray:
    """The class code (uint8, see the module table) of every row of ``points`` (N, >=3).

    ``points``: ``[x, y, z, (intensity)]`` [m]; without an intensity column no point is
    paint. ``z_ground``, ``z_max`` [m]: the ground's z and the filter's top in the
    points' frame; ``low_margin <= ground_margin`` [m] above the ground bound the kerb band
    (empty when they are equal).
    """
    for where, value in (
        ("z_ground", z_ground),
        ("z_max", z_max),
        ("low_margin", low_margin),
        ("ground_margin", ground_margin),
        ("marking_intensity", marking_intensity),
    ):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
            raise ValueError(f"classify_points {where} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"classify_points {where} must be finite, got {value}")
    if not 0.0 <= low_margin <= ground_margin:
        raise ValueError(
            "classify_points needs 0 <= low_margin <= ground_margin, got "
            f"{low_margin}, {ground_margin}"
        )
    if z_ground + ground_margin >= z_max:
        raise ValueError(
            f"classify_points needs z_ground + ground_margin < z_max, got {z_ground} + "
            f"{ground_margin} >= {z_max}"
        )
    pts = np.asarray(points)
    if pts.ndim != 2 or pts.shape[1] < 3:
        if pts.size == 0:
            return np.zeros(0, dtype=np.uint8)
        raise ValueError(f"classify_points points must have shape (N, >=3), got {pts.shape}")
    if pts.dtype.kind not in "fiu":
        raise ValueError(f"classify_points points must be numeric, got dtype {pts.dtype}")
    return _classify(
        pts,
        float(z_ground + low_margin),
        float(z_ground + ground_margin),
        float(z_max),
        float(marking_intensity),
    )


@numba.njit(cache=True)
def _classify(pts, z_low, z_kerb, z_max, marking_intensity):
    n = pts.shape[0]
    has_intensity = pts.shape[1] >= 4
    out = np.empty(n, dtype=np.uint8)
    for i in range(n):
        x = pts[i, 0]
        y = pts[i, 1]
        z = pts[i, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            out[i] = 0
        elif x == 0.0 and y == 0.0 and z == 0.0:
            out[i] = 0  # padding: no return lies at the sensor's origin
        elif z <= z_low:
            out[i] = 2 if has_intensity and pts[i, 3] > marking_intensity else 1
        elif z <= z_kerb:
            out[i] = 3
        elif z < z_max:
            out[i] = 4
        else:
            out[i] = 5
    return out


def with_classes(points: np.ndarray, classes: np.ndarray) -> np.ndarray:
    """The scan with its classes as a fifth column: (N, 5) float32 ``[x, y, z, intensity,
    class]`` from ``points`` (N, 4) float32 and ``classes`` (N,) (the exposed scan's rows)."""
    if points.dtype != np.float32 or points.ndim != 2 or points.shape[1] != 4:
        raise ValueError(f"points must be (N, 4) float32, got {points.shape} {points.dtype}")
    if classes.shape != (points.shape[0],):
        raise ValueError(f"classes must be ({points.shape[0]},), got {classes.shape}")
    return _with_classes(np.ascontiguousarray(points), np.ascontiguousarray(classes))


@numba.njit(cache=True)
def _with_classes(points, classes):  # pragma: no cover (compiled)
    # One pass: numpy's two strided column copies took five times as long.
    out = np.empty((points.shape[0], 5), dtype=np.float32)
    for i in range(points.shape[0]):
        for d in range(4):
            out[i, d] = points[i, d]
        out[i, 4] = classes[i]
    return out


def select_in_roi(points, classes, roi) -> tuple[np.ndarray, np.ndarray, int]:
    """Indices of the OBSTACLE and of the KERB points inside ``roi`` and the count of
    returns inside it (any class but NO_RETURN).

    ``roi``: ``(back, front, right, left)`` [m], the closed box ``-back <= x <= front``,
    ``-right <= y <= left`` of the sensor frame. Indices keep the points' order.
    """
    back, front, right, left = (float(v) for v in roi)
    return _select(np.asarray(points), np.asarray(classes), -back, front, -right, left)


@numba.njit(cache=True)
def _select(pts, classes, x_lo, x_hi, y_lo, y_hi):
    n = pts.shape[0]
    obstacles = np.empty(n, dtype=np.int64)
    kerbs = np.empty(n, dtype=np.int64)
    n_obs = 0
    n_kerb = 0
    n_roi = 0
    for i in range(n):
        c = classes[i]
        if c == 0:
            continue
        x = pts[i, 0]
        y = pts[i, 1]
        if not (x_lo <= x <= x_hi and y_lo <= y <= y_hi):
            continue
        n_roi += 1
        if c == 4:
            obstacles[n_obs] = i
            n_obs += 1
        elif c == 3:
            kerbs[n_kerb] = i
            n_kerb += 1
    return obstacles[:n_obs].copy(), kerbs[:n_kerb].copy(), n_roi
