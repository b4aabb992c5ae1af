"""Projection to the ground and one oriented rectangle per cluster.

Two methods:

- ``"min_area"``: the paper's minimum bounding rectangle, by rotating calipers on the
  convex hull (the minimum-area rectangle has a side on a hull edge, Freeman and Shapira
  1975). On a partial (L-shaped) view of a car it can be tens of degrees off, because the
  hidden far sides leave the hull a triangle-like shape whose tightest box is diagonal.
- ``"l_shape"``: Zhang et al. 2017, "Efficient L-shape fitting for vehicle detection
  using laser scanners": search the heading over [0, 90) deg, score each by the
  closeness criterion (every point's distance to its nearer edge, sum of
  ``1 / max(distance, d0)``), then refine around the best with a finer step. The
  rectangle is the bounding box of the points at that heading.

A rectangle is ``(cx, cy, yaw, length, width)`` [m, rad] with ``length >= width`` and
``yaw`` the direction of the long side, wrapped to (-pi/2, pi/2].
"""

from __future__ import annotations

import math

import numba
import numpy as np

from autopark_env.sorting import stable_argsort

__all__ = [
    "BOX_METHODS",
    "project_to_ground",
    "convex_hull",
    "min_area_rectangle",
    "min_area_rectangles",
    "l_shape_rectangle",
    "l_shape_rectangles",
    "pack_clusters",
    "packed_cluster",
    "fit_rectangle",
]

BOX_METHODS = ("l_shape", "min_area")


def project_to_ground(points) -> np.ndarray:
    """Drop the height: shape (N, >=2) -> (N, 2) float64 [m] (a copy)."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] < 2:
        if pts.size == 0:
            return np.zeros((0, 2))
        raise ValueError(f"project_to_ground points must have shape (N, >=2), got {pts.shape}")
    return np.array(pts[:, :2])


def _check_xy(xy, where: str) -> np.ndarray:
    pts = np.asarray(xy, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"{where} points must have shape (N, 2), got {pts.shape}")
    pts = pts[np.isfinite(pts).all(axis=1)]
    if pts.shape[0] == 0:
        raise ValueError(f"{where} needs at least one finite point, got none")
    return pts


def _canonical(cx, cy, yaw, a, b) -> np.ndarray:
    """Rectangle with sides ``a`` along ``yaw`` and ``b`` across, as length >= width."""
    if b > a:
        a, b = b, a
        yaw += math.pi / 2
    yaw = math.pi / 2 - (math.pi / 2 - yaw) % math.pi  # wrap to (-pi/2, pi/2]
    return np.array([cx, cy, yaw, a, b])


@numba.njit(cache=True)
def rotated_extents(xy, theta):
    """``(u_min, u_max, v_min, v_max)`` of the points ``xy`` (N, 2) [m] in a frame turned by
    ``theta`` [rad] (u along ``theta``)."""
    c = math.cos(theta)
    s = math.sin(theta)
    u0 = np.inf
    u1 = -np.inf
    v0 = np.inf
    v1 = -np.inf
    for i in range(xy.shape[0]):
        u = xy[i, 0] * c + xy[i, 1] * s
        v = -xy[i, 0] * s + xy[i, 1] * c
        u0 = min(u0, u)
        u1 = max(u1, u)
        v0 = min(v0, v)
        v1 = max(v1, v)
    return u0, u1, v0, v1


@numba.njit(cache=True)
def _monotone_chain(pts):
    """Hull of points sorted by (x, y) without duplicates; counter-clockwise, (H, 2)."""
    n = pts.shape[0]
    hull = np.empty((2 * n, 2))
    k = 0
    for i in range(n):  # lower hull
        while (
            k >= 2
            and (hull[k - 1, 0] - hull[k - 2, 0]) * (pts[i, 1] - hull[k - 2, 1])
            - (hull[k - 1, 1] - hull[k - 2, 1]) * (pts[i, 0] - hull[k - 2, 0])
            <= 0.0
        ):
            k -= 1
        hull[k, 0] = pts[i, 0]
        hull[k, 1] = pts[i, 1]
        k += 1
    lower = k + 1
    for i in range(n - 2, -1, -1):  # upper hull
        while (
            k >= lower
            and (hull[k - 1, 0] - hull[k - 2, 0]) * (pts[i, 1] - hull[k - 2, 1])
            - (hull[k - 1, 1] - hull[k - 2, 1]) * (pts[i, 0] - hull[k - 2, 0])
            <= 0.0
        ):
            k -= 1
        hull[k, 0] = pts[i, 0]
        hull[k, 1] = pts[i, 1]
        k += 1
    return hull[: k - 1].copy()


@numba.njit(cache=True)
def hull_unsorted(xy):
    """Hull of any points (N, 2): sort by (x, y), drop duplicates, monotone chain."""
    # Akl-Toussaint: the extreme points in 8 directions, in angular order, bound a convex
    # polygon inside the hull; points strictly inside it cannot be hull vertices. It
    # drops most of a car's points (roof, bonnet) before the sort.
    m = xy.shape[0]
    if m == 0:
        return np.empty((0, 2))
    e0 = e1 = e2 = e3 = e4 = e5 = e6 = e7 = 0
    b0 = b1 = b2 = b3 = b4 = b5 = b6 = b7 = -np.inf
    for i in range(m):
        x = xy[i, 0]
        y = xy[i, 1]
        if x > b0:
            b0, e0 = x, i
        if x + y > b1:
            b1, e1 = x + y, i
        if y > b2:
            b2, e2 = y, i
        if y - x > b3:
            b3, e3 = y - x, i
        if -x > b4:
            b4, e4 = -x, i
        if -x - y > b5:
            b5, e5 = -x - y, i
        if -y > b6:
            b6, e6 = -y, i
        if x - y > b7:
            b7, e7 = x - y, i
    ext = (e0, e1, e2, e3, e4, e5, e6, e7)
    # The polygon's edges (those of non-zero length), once per call.
    ax = np.empty(8)
    ay = np.empty(8)
    ex = np.empty(8)
    ey = np.empty(8)
    n_edges = 0
    for k in range(8):
        a = ext[k]
        b = ext[(k + 1) % 8]
        dx = xy[b, 0] - xy[a, 0]
        dy = xy[b, 1] - xy[a, 1]
        if dx == 0.0 and dy == 0.0:
            continue
        ax[n_edges] = xy[a, 0]
        ay[n_edges] = xy[a, 1]
        ex[n_edges] = dx
        ey[n_edges] = dy
        n_edges += 1
    n = 0
    xs = np.empty(m)
    rows = np.empty(m, dtype=np.int64)
    for i in range(m):
        x = xy[i, 0]
        y = xy[i, 1]
        inside = n_edges >= 3
        if inside:
            for k in range(n_edges):
                if ex[k] * (y - ay[k]) - ey[k] * (x - ax[k]) <= 1e-12:
                    inside = False
                    break
        if not inside:
            xs[n] = x
            rows[n] = i
            n += 1
    order = stable_argsort(xs[:n])
    # Element loops, not fancy indexing or row assignment: numba compiles those (and
    # their shape-error messages) slowly, and every fresh checkout pays it.
    pts = np.empty((n, 2))
    for i in range(n):
        pts[i, 0] = xy[rows[order[i]], 0]
        pts[i, 1] = xy[rows[order[i]], 1]
    # Ties in x: order them by y (insertion sort within each run; runs are short).
    i = 0
    while i < n:
        j = i + 1
        while j < n and pts[j, 0] == pts[i, 0]:
            j += 1
        for a in range(i + 1, j):
            k = a
            while k > i and pts[k, 1] < pts[k - 1, 1]:
                tx, ty = pts[k, 0], pts[k, 1]
                pts[k, 0], pts[k, 1] = pts[k - 1, 0], pts[k - 1, 1]
                pts[k - 1, 0], pts[k - 1, 1] = tx, ty
                k -= 1
        i = j
    uniq = np.empty((n, 2))
    m = 0
    for i in range(n):
        if m == 0 or pts[i, 0] != uniq[m - 1, 0] or pts[i, 1] != uniq[m - 1, 1]:
            uniq[m, 0] = pts[i, 0]
            uniq[m, 1] = pts[i, 1]
            m += 1
    if m <= 2:
        return uniq[:m].copy()
    return _monotone_chain(uniq[:m])


def convex_hull(xy) -> np.ndarray:
    """Convex hull (Andrew's monotone chain), counter-clockwise, shape (H, 2) [m].

    Collinear points are left out; one or two distinct points return themselves.
    """
    return hull_unsorted(np.ascontiguousarray(_check_xy(xy, "convex_hull")))


@numba.njit(cache=True)
def min_area_angle(hull):
    """Heading of the hull edge whose bounding rectangle has the least area."""
    h = hull.shape[0]
    best = np.inf
    best_theta = 0.0
    for e in range(h):
        dx = hull[(e + 1) % h, 0] - hull[e, 0]
        dy = hull[(e + 1) % h, 1] - hull[e, 1]
        theta = math.atan2(dy, dx)
        c = math.cos(theta)
        s = math.sin(theta)
        u0 = np.inf
        u1 = -np.inf
        v0 = np.inf
        v1 = -np.inf
        for i in range(h):
            u = hull[i, 0] * c + hull[i, 1] * s
            v = -hull[i, 0] * s + hull[i, 1] * c
            u0 = min(u0, u)
            u1 = max(u1, u)
            v0 = min(v0, v)
            v1 = max(v1, v)
        area = (u1 - u0) * (v1 - v0)
        if area < best:
            best = area
            best_theta = theta
    return best_theta


def min_area_rectangle(xy) -> np.ndarray:
    """Minimum-area bounding rectangle of ``xy`` (N, 2) [m] by rotating calipers.

    Returns ``(cx, cy, yaw, length, width)``. One or two distinct points give a degenerate
    rectangle (zero width, or zero size).
    """
    pts = _check_xy(xy, "min_area_rectangle")
    return min_area_rectangles(pts, [np.arange(pts.shape[0])])[0]


def min_area_rectangles(xy, clusters: list[np.ndarray]) -> np.ndarray:
    """:func:`min_area_rectangle` of every cluster at once: shape (k, 5).

    ``xy`` (N, 2) [m] finite; ``clusters``: index arrays into it, none empty. One compiled
    call does them all, with the single fit's arithmetic, bit for bit.
    """
    pts = np.ascontiguousarray(xy, dtype=np.float64)
    out = np.zeros((len(clusters), 5))
    if not clusters:
        return out
    members, bounds = pack_clusters(clusters)
    if np.any(np.diff(bounds) == 0):
        raise ValueError("min_area_rectangles: every cluster needs at least one point")
    raw, single = _min_area_kernel(pts, members, bounds)
    for i in range(len(clusters)):
        out[i] = raw[i] if single[i] else _canonical(*raw[i])
    return out


@numba.njit(cache=True)
def _min_area_kernel(xy, members, bounds):
    """Per cluster: ``(cx, cy, heading, side along, side across)`` of its minimum-area box
    (before :func:`_canonical`), or the point itself with ``single`` set."""
    k = bounds.shape[0] - 1
    out = np.zeros((k, 5))
    single = np.zeros(k, dtype=np.bool_)
    for ci in range(k):
        hull = hull_unsorted(packed_cluster(xy, members, bounds, ci))
        if hull.shape[0] == 1:
            out[ci, 0] = hull[0, 0]
            out[ci, 1] = hull[0, 1]
            single[ci] = True
            continue
        _put_box(out, ci, hull, min_area_angle(hull))
    return out, single


@numba.njit(cache=True)
def _closeness_scores(xy, thetas, d0):
    """Zhang et al. 2017 closeness criterion of each heading in ``thetas``."""
    n = xy.shape[0]
    scores = np.empty(thetas.shape[0])
    u = np.empty(n)
    v = np.empty(n)
    for k in range(thetas.shape[0]):
        c = math.cos(thetas[k])
        s = math.sin(thetas[k])
        u0 = np.inf
        u1 = -np.inf
        v0 = np.inf
        v1 = -np.inf
        for i in range(n):
            ui = xy[i, 0] * c + xy[i, 1] * s
            vi = -xy[i, 0] * s + xy[i, 1] * c
            u[i] = ui
            v[i] = vi
            u0 = min(u0, ui)
            u1 = max(u1, ui)
            v0 = min(v0, vi)
            v1 = max(v1, vi)
        total = 0.0
        for i in range(n):
            du = min(u1 - u[i], u[i] - u0)
            dv = min(v1 - v[i], v[i] - v0)
            total += 1.0 / max(min(du, dv), d0)
        scores[k] = total
    return scores


def _check_l_shape(angle_step_deg: float, refine_step_deg: float, d0: float) -> None:
    if not 0.0 < angle_step_deg <= 45.0:
        raise ValueError(
            f"l_shape_rectangle angle_step_deg must lie in (0, 45], got {angle_step_deg}"
        )
    if refine_step_deg < 0.0 or refine_step_deg > angle_step_deg:
        raise ValueError(
            f"l_shape_rectangle refine_step_deg must lie in [0, angle_step_deg], got {refine_step_deg}"
        )
    if not d0 > 0.0:
        raise ValueError(f"l_shape_rectangle d0 must be > 0, got {d0}")


def l_shape_rectangle(
    xy,
    angle_step_deg: float = 1.0,
    refine_step_deg: float = 0.1,
    d0: float = 0.01,
    max_points: int = 300,
) -> np.ndarray:
    """L-shape fit (closeness criterion) of ``xy`` (N, 2) [m].

    ``angle_step_deg``: coarse search step over [0, 90) deg; ``refine_step_deg``: the
    second search, +- one coarse step around the best (0 disables it); ``d0`` [m]: the
    criterion's floor on a point's distance to an edge; ``max_points``: larger clusters are
    thinned to this many points (an even stride through them) for the score only; the
    rectangle bounds all points. Returns ``(cx, cy, yaw, length, width)``.
    """
    _check_l_shape(angle_step_deg, refine_step_deg, d0)
    pts = _check_xy(xy, "l_shape_rectangle")
    if pts.shape[0] < 3:
        return min_area_rectangle(pts)
    members = np.arange(pts.shape[0], dtype=np.int64)
    return l_shape_rectangles(
        pts, [members], angle_step_deg, refine_step_deg, d0, max_points, checked=True
    )[0]


def pack_clusters(clusters: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays as one array and its bounds: cluster ``i`` is
    ``members[bounds[i]:bounds[i + 1]]`` (the form the batched kernels take)."""
    bounds = np.zeros(len(clusters) + 1, dtype=np.int64)
    np.cumsum([len(c) for c in clusters], out=bounds[1:])
    members = (
        np.concatenate(clusters).astype(np.int64, copy=False)
        if clusters
        else np.zeros(0, dtype=np.int64)
    )
    return members, bounds


@numba.njit(cache=True)
def packed_cluster(xy, members, bounds, i):
    """The points (n, 2) of cluster ``i`` of a :func:`pack_clusters` packing, as a new array."""
    b0 = bounds[i]
    n = bounds[i + 1] - b0
    pts = np.empty((n, 2))
    for k in range(n):
        pts[k, 0] = xy[members[b0 + k], 0]
        pts[k, 1] = xy[members[b0 + k], 1]
    return pts


@numba.njit(cache=True)
def _put_box(out, i, xy, theta):
    """Row ``i`` of ``out``: the box of ``xy`` with sides along ``theta``, as ``(cx, cy,
    theta, side along, side across)`` (before :func:`_canonical`)."""
    c = math.cos(theta)
    s = math.sin(theta)
    u0, u1, v0, v1 = rotated_extents(xy, theta)
    um = (u0 + u1) / 2
    vm = (v0 + v1) / 2
    out[i, 0] = um * c - vm * s
    out[i, 1] = um * s + vm * c
    out[i, 2] = theta
    out[i, 3] = u1 - u0
    out[i, 4] = v1 - v0


def l_shape_rectangles(
    xy,
    clusters: list[np.ndarray],
    angle_step_deg: float = 1.0,
    refine_step_deg: float = 0.1,
    d0: float = 0.01,
    max_points: int = 300,
    *,
    checked: bool = False,
) -> np.ndarray:
    """:func:`l_shape_rectangle` of every cluster at once: shape (k, 5).

    ``xy`` (N, 2) [m] finite; ``clusters``: index arrays into it. One compiled call fits
    them all (the per-cluster work is the same as the single fit's, bit for bit).
    """
    if not checked:
        _check_l_shape(angle_step_deg, refine_step_deg, d0)
    pts = np.ascontiguousarray(xy, dtype=np.float64)
    k = len(clusters)
    out = np.zeros((k, 5))
    if k == 0:
        return out
    members, bounds = pack_clusters(clusters)
    sizes = np.diff(bounds)
    step = math.radians(angle_step_deg)
    thetas = np.arange(0.0, math.pi / 2, step)
    fine = (
        np.arange(-step, step + 1e-12, math.radians(refine_step_deg))
        if refine_step_deg > 0.0
        else np.zeros(0)
    )
    raw = _l_shape_kernel(pts, members, bounds, thetas, fine, float(d0), int(max_points))
    for i in range(k):
        if sizes[i] < 3:
            out[i] = min_area_rectangle(pts[clusters[i]])
        else:
            out[i] = _canonical(*raw[i])
    return out


@numba.njit(cache=True)
def _l_shape_kernel(xy, members, bounds, thetas, fine, d0, max_points):
    """Per cluster: the best heading and the bounding box at it, as ``(cx, cy, heading,
    side along, side across)`` (clusters of fewer than 3 points are left to the caller)."""
    k = bounds.shape[0] - 1
    out = np.zeros((k, 5))
    for ci in range(k):
        n = bounds[ci + 1] - bounds[ci]
        if n < 3:
            continue
        pts = packed_cluster(xy, members, bounds, ci)
        m = min(n, max_points)
        sample = np.empty((m, 2))
        if n > max_points:
            # np.linspace(0, n - 1, max_points).astype(int64), value for value.
            step = (n - 1) / (max_points - 1)
            for i in range(m - 1):
                j = np.int64(float(i) * step)
                sample[i, 0] = pts[j, 0]
                sample[i, 1] = pts[j, 1]
            sample[m - 1, 0] = pts[n - 1, 0]
            sample[m - 1, 1] = pts[n - 1, 1]
        else:
            for i in range(m):
                sample[i, 0] = pts[i, 0]
                sample[i, 1] = pts[i, 1]
        # Centre first: the projections then stay small and well conditioned.
        sx = 0.0
        sy = 0.0
        for i in range(m):
            sx += sample[i, 0]
            sy += sample[i, 1]
        sx /= m
        sy /= m
        for i in range(m):
            sample[i, 0] -= sx
            sample[i, 1] -= sy
        scores = _closeness_scores(sample, thetas, d0)
        best = thetas[np.argmax(scores)]
        if fine.shape[0] > 0:
            cand = best + fine
            scores = _closeness_scores(sample, cand, d0)
            best = cand[np.argmax(scores)]
        _put_box(out, ci, pts, best)
    return out


def fit_rectangle(xy, method: str = "l_shape", **kwargs) -> np.ndarray:
    """One rectangle ``(cx, cy, yaw, length, width)`` around ``xy`` (N, 2) by ``method``."""
    if method == "l_shape":
        return l_shape_rectangle(xy, **kwargs)
    if method == "min_area":
        if kwargs:
            raise ValueError(f"min_area takes no options, got {sorted(kwargs)}")
        return min_area_rectangle(xy)
    raise ValueError(f"box method must be one of {list(BOX_METHODS)}, got {method!r}")
