"""Region of interest: the box around the car the paper keeps (8 m left, 10 m right, 16 m
ahead, 8 m behind), in the sensor frame."""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["as_points", "region_of_interest", "band_mask"]


def as_points(points, name: str = "points", min_columns: int = 3) -> np.ndarray:
    """Validate a cloud, shape (N, C) with C >= ``min_columns``; drop rows with a NaN or inf.

    Returns a float array (a new one when rows were dropped; the input is never modified).
    An empty cloud (shape (0, C) or size 0) is valid and returns shape (0, max(C, 3)).
    """
    arr = np.asarray(points)
    if arr.size == 0:
        cols = arr.shape[1] if arr.ndim == 2 else min_columns
        return np.zeros((0, max(cols, min_columns)), dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] < min_columns:
        raise ValueError(
            f"{name} must have shape (N, >={min_columns}) as [x, y, z, ...], got shape {arr.shape}"
        )
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{name} must be numeric, got dtype {arr.dtype}")
    finite = np.isfinite(arr[:, :min_columns]).all(axis=1)
    if not finite.all():
        arr = arr[finite]
    return arr


def region_of_interest(
    points, left: float = 8.0, right: float = 10.0, front: float = 16.0, back: float = 8.0
) -> np.ndarray:
    """Points inside ``-back <= x <= front`` and ``-right <= y <= left`` (sensor frame).

    ``points``: shape (N, C), C >= 2, [m]; rows with a non-finite x or y are dropped.
    Returns shape (M, C), the same dtype. The four extents [m] must be >= 0.
    """
    for where, value in (("left", left), ("right", right), ("front", front), ("back", back)):
        if not np.isfinite(value) or value < 0:
            raise ValueError(
                f"region_of_interest {where} must be a finite number >= 0, got {value}"
            )
    pts = np.asarray(points)
    if pts.size == 0 or pts.ndim != 2 or pts.shape[1] < 2 or pts.dtype.kind not in "fiu":
        pts = as_points(pts, min_columns=2)  # raises, or returns an empty cloud
    # One pass instead of five temporary masks: this runs on every scan.
    inf = np.inf
    return pts[band_mask(pts, (-back, front, -right, left, -inf, inf), closed=True)]


def band_mask(pts: np.ndarray, limits, closed: bool) -> np.ndarray:
    """Rows of ``pts`` (N, >=2, or >=3 when z is limited) within ``limits``
    ``(x_lo, x_hi, y_lo, y_hi, z_lo, z_hi)``; bounds included when ``closed``, else
    excluded. A NaN coordinate fails every bound. One pass, no temporaries: it runs on
    every scan."""
    use_z = bool(np.isfinite(limits[4]) or np.isfinite(limits[5]))
    return _band(pts, np.asarray(limits, dtype=np.float64), closed, use_z)


@numba.njit(cache=True)
def _band(pts, lim, closed, use_z):
    n = pts.shape[0]
    keep = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        x = pts[i, 0]
        y = pts[i, 1]
        z = pts[i, 2] if use_z else 0.0
        if closed:
            ok = lim[0] <= x <= lim[1] and lim[2] <= y <= lim[3] and lim[4] <= z <= lim[5]
        else:
            ok = lim[0] < x < lim[1] and lim[2] < y < lim[3] and lim[4] < z < lim[5]
        keep[i] = ok
    return keep
