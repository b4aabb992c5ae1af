"""Pass-through filter on height, with a margin above the ground.

The paper keeps ``-2 m < z < 0 m`` (sensor frame, sensor 2 m up): everything between the
ground and the sensor. With range noise of 1-2 cm the ground returns scatter about
``z = -2`` (the noise along a ray of elevation e moves z by noise * sin e), so about half of
them pass ``z > -2`` and flood the clustering with ground. We keep
``z_min + ground_margin < z < z_max`` instead: with the default 0.2 m margin the ground
(1.5 cm range noise is at most 0.77 cm in z, at the steepest beam, so 0.2 m is 26 sigma) is gone,
and so are the 0.15 m kerbs (found apart, by :mod:`autopark_env.perception.kerbs`) and
painted markings, while car bodies (ground clearance about
0.15 m, bodies up to 1.7 m), walls, trunks and poles stay. The flat ground is not fitted:
the lot is flat in this simulator; a ground-plane fit would be the fix on sloped ground.
"""

from __future__ import annotations

import numpy as np

from autopark_env.perception.roi import as_points, band_mask

__all__ = ["height_filter"]


def height_filter(
    points, z_min: float = -2.0, z_max: float = 0.0, ground_margin: float = 0.2
) -> np.ndarray:
    """Points with ``z_min + ground_margin < z < z_max`` (sensor frame, [m]).

    ``points``: shape (N, C), C >= 3. ``ground_margin = 0`` is the paper's filter.
    Returns shape (M, C).
    """
    for where, value in (("z_min", z_min), ("z_max", z_max), ("ground_margin", ground_margin)):
        if not np.isfinite(value):
            raise ValueError(f"height_filter {where} must be finite, got {value}")
    if ground_margin < 0:
        raise ValueError(f"height_filter ground_margin must be >= 0, got {ground_margin}")
    if z_min + ground_margin >= z_max:
        raise ValueError(
            f"height_filter needs z_min + ground_margin < z_max, got {z_min} + {ground_margin}"
            f" >= {z_max}"
        )
    pts = np.asarray(points)
    if pts.size == 0 or pts.ndim != 2 or pts.shape[1] < 3 or pts.dtype.kind not in "fiu":
        pts = as_points(pts)  # raises, or returns an empty cloud
    # x and y are only checked for NaN here (open bounds at infinity).
    inf = np.inf
    return pts[band_mask(pts, (-inf, inf, -inf, inf, z_min + ground_margin, z_max), closed=False)]
