"""Euclidean clustering, as PCL's ``EuclideanClusterExtraction``: two points belong to one
cluster when a chain of points links them with every link at most ``tolerance`` long.

Exact, and fast on dense clouds: space is cut into cubic cells of side
``tolerance / sqrt(D)``, so all the points of one cell are within the tolerance of one
another and join at once; two cells then need only one linking pair, searched with an
early exit and skipped when the cells are already joined or their points' bounding boxes
are farther apart than the tolerance.

Clusters smaller than ``min_size`` are dropped (counted); clusters larger than
``max_size`` do not vanish as in PCL: they are cut in halves across their longest extent
until every piece fits, and counted.

:func:`merge_fragments` then joins clusters that are one object cut apart by the sensor's
sparse rings: on a car's roof or bonnet, seen end-on (a perpendicular car beside the
sensor), the rings lie 0.3-1.1 m apart and no side face links them, so a tolerance small
enough to keep neighbouring cars apart (their gaps go down to ~0.35 m) leaves one
cluster per ring (``benchmarks/perception.py --seed 0``: the L-shape yaw error's 95th
percentile is 87 deg without joining over 10 scenes per kind, 1.0 deg with
``merge_tolerance`` = 1.2 m over 30). Two clusters closer than ``merge_tolerance`` are
joined when one is a thin ring line lying across the other and the minimum-area rectangle around
both still fits a car (``max_length`` x ``max_width``); two neighbouring cars never do.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np

from autopark_env.perception.boxes import (
    hull_unsorted,
    min_area_angle,
    pack_clusters,
    packed_cluster,
    rotated_extents,
)
from autopark_env.sorting import stable_argsort

__all__ = ["ClusteringResult", "euclidean_clustering", "merge_fragments"]


@dataclass(frozen=True)
class ClusteringResult:
    """Clusters as index arrays into the input points, largest first."""

    clusters: list[np.ndarray]
    """Indices (n_i,) of the points of each cluster."""
    labels: np.ndarray
    """Cluster of each input point, shape (N,); -1 for points of a dropped (small) cluster."""
    n_too_small: int
    """Clusters dropped for having fewer than ``min_size`` points."""
    n_split: int
    """Clusters of more than ``max_size`` points that were cut into pieces."""


@numba.njit(cache=True)
def _find(parent, i):
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:  # path compression
        nxt = parent[i]
        parent[i] = root
        i = nxt
    return root


@numba.njit(cache=True)
def _lower_bound(sorted_keys, key):
    """The first index of ``sorted_keys`` whose key is not below ``key`` (``np.searchsorted``
    written out: numba compiles the generic one much more slowly)."""
    lo = 0
    hi = sorted_keys.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if sorted_keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    return lo


@numba.njit(cache=True)
def _cluster_cells(pts, order, cell_keys, starts, tol, offsets, strides, cell_of_key):
    """Union-find over occupied cells; returns the root cell of every cell.

    ``cell_of_key``: the cell of every key (-1: empty) when the grid is small enough to
    be dense, else empty (the neighbours are then found by binary search)."""
    dense = cell_of_key.shape[0] > 0
    n_cells = starts.shape[0] - 1
    dim = pts.shape[1]
    parent = np.empty(n_cells, dtype=np.int64)
    for c in range(n_cells):
        parent[c] = c
    tol2 = tol * tol
    # Bounding box of each cell's points.
    lo = np.empty((n_cells, dim))
    hi = np.empty((n_cells, dim))
    for c in range(n_cells):
        for d in range(dim):
            lo[c, d] = np.inf
            hi[c, d] = -np.inf
        for k in range(starts[c], starts[c + 1]):
            p = order[k]
            for d in range(dim):
                v = pts[p, d]
                lo[c, d] = min(lo[c, d], v)
                hi[c, d] = max(hi[c, d], v)
    for a in range(n_cells):
        key_a = cell_keys[a]
        for o in range(offsets.shape[0]):
            key_b = key_a + offsets[o]
            # Binary search for the neighbour cell (keys are sorted).
            if dense:
                if key_b >= cell_of_key.shape[0]:
                    continue
                b = cell_of_key[key_b]
                if b < 0:
                    continue
            else:
                b = _lower_bound(cell_keys, key_b)
                if b >= n_cells or cell_keys[b] != key_b:
                    continue
            ra = _find(parent, a)
            rb = _find(parent, b)
            if ra == rb:
                continue
            gap2 = 0.0
            for d in range(dim):
                g = max(lo[b, d] - hi[a, d], lo[a, d] - hi[b, d], 0.0)
                gap2 += g * g
            if gap2 > tol2:
                continue
            linked = False
            for ka in range(starts[a], starts[a + 1]):
                pa = order[ka]
                for kb in range(starts[b], starts[b + 1]):
                    pb = order[kb]
                    d2 = 0.0
                    for d in range(dim):
                        diff = pts[pa, d] - pts[pb, d]
                        d2 += diff * diff
                    if d2 <= tol2:
                        linked = True
                        break
                if linked:
                    break
            if linked:
                parent[max(ra, rb)] = min(ra, rb)
    roots = np.empty(n_cells, dtype=np.int64)
    for c in range(n_cells):
        roots[c] = _find(parent, c)
    return roots


@functools.lru_cache(maxsize=3)
def _unit_offsets(dim: int, reach: int) -> np.ndarray:
    """The neighbour cells' offsets (k, dim) in cell units, the half with a positive key."""
    grid = np.stack(np.meshgrid(*[np.arange(-reach, reach + 1)] * dim, indexing="ij"), -1)
    return grid.reshape(-1, dim).astype(np.int64)


@numba.njit(cache=True)
def _components(vpts, tol, cell, reach, unit_offsets):
    """Connected components of the finite points ``vpts`` (n, D) with link length ``tol``.

    Returns the points grouped by component (``point_order``, stable within each
    component, component ``r`` at ``point_order[bounds[r]:bounds[r + 1]]``), the size of
    each component, and the components ranked largest first (ties: the first cell in key
    order first).
    """
    n, dim = vpts.shape
    lo = np.empty(dim)
    for d in range(dim):
        lo[d] = np.inf
    for i in range(n):
        for d in range(dim):
            lo[d] = min(lo[d], vpts[i, d])
    ijk = np.empty((n, dim), dtype=np.int64)
    extent = np.zeros(dim, dtype=np.int64)
    for i in range(n):
        for d in range(dim):
            v = np.int64(np.floor((vpts[i, d] - lo[d]) / cell))
            ijk[i, d] = v
            extent[d] = max(extent[d], v)
    strides = np.ones(dim, dtype=np.int64)
    for d in range(dim):
        extent[d] += 2 * reach + 1
    for d in range(dim - 2, -1, -1):
        strides[d] = strides[d + 1] * extent[d + 1]
    keys = np.empty(n, dtype=np.int64)
    for i in range(n):
        k = 0
        for d in range(dim):
            k += (ijk[i, d] + reach) * strides[d]
        keys[i] = k
    total = 1
    for d in range(dim):
        total *= extent[d]
    dense = total <= max(8 * n, 1 << 16)
    if dense:
        # A dense grid: a counting sort by key (stable, as the sort below) and a direct
        # lookup of each key's cell.
        fill = np.zeros(total + 1, dtype=np.int64)
        for i in range(n):
            fill[keys[i] + 1] += 1
        cell_of_key = np.full(total, -1, dtype=np.int64)
        n_cells = 0
        for key in range(total):
            if fill[key + 1] > 0:
                cell_of_key[key] = n_cells
                n_cells += 1
            fill[key + 1] += fill[key]
        order = np.empty(n, dtype=np.int64)
        for i in range(n):
            order[fill[keys[i]]] = i
            fill[keys[i]] += 1
    else:
        order = stable_argsort(keys)
        cell_of_key = np.empty(0, dtype=np.int64)
    # Occupied cells in key order: their keys and the start of their points in ``order``.
    n_cells = 0
    starts = np.empty(n + 1, dtype=np.int64)
    cell_keys = np.empty(n, dtype=np.int64)
    for j in range(n):
        kj = keys[order[j]]
        if j == 0 or kj != cell_keys[n_cells - 1]:
            cell_keys[n_cells] = kj
            starts[n_cells] = j
            n_cells += 1
    starts[n_cells] = n
    cell_keys = cell_keys[:n_cells]
    starts = starts[: n_cells + 1]
    # Half of the neighbourhood is enough: the link test is symmetric.
    raw = np.zeros(unit_offsets.shape[0], dtype=np.int64)
    for o in range(unit_offsets.shape[0]):
        for d in range(dim):
            raw[o] += unit_offsets[o, d] * strides[d]
    n_pos = 0
    for o in range(raw.shape[0]):
        if raw[o] > 0:
            raw[n_pos] = raw[o]
            n_pos += 1
    positive = raw[:n_pos]
    rank_pos = stable_argsort(positive)
    offs = np.empty(n_pos, dtype=np.int64)
    for o in range(n_pos):
        offs[o] = positive[rank_pos[o]]
    roots = _cluster_cells(vpts, order, cell_keys, starts, tol, offs, strides, cell_of_key)
    # Component of every point (named by its root cell), grouped stably by component.
    counts_all = np.zeros(n_cells, dtype=np.int64)
    for c in range(n_cells):
        counts_all[roots[c]] += starts[c + 1] - starts[c]
    comp_index = np.full(n_cells, -1, dtype=np.int64)
    n_comp = 0
    for c in range(n_cells):
        if counts_all[c] > 0:
            comp_index[c] = n_comp
            n_comp += 1
    counts = np.empty(n_comp, dtype=np.int64)
    for c in range(n_cells):
        if counts_all[c] > 0:
            counts[comp_index[c]] = counts_all[c]
    bounds = np.zeros(n_comp + 1, dtype=np.int64)
    for r in range(n_comp):
        bounds[r + 1] = bounds[r] + counts[r]
    fill = bounds[:-1].copy()
    comp_of_point = np.empty(n, dtype=np.int64)
    for c in range(n_cells):
        r = comp_index[roots[c]]
        for k in range(starts[c], starts[c + 1]):
            comp_of_point[order[k]] = r
    point_order = np.empty(n, dtype=np.int64)
    for i in range(n):
        r = comp_of_point[i]
        point_order[fill[r]] = i
        fill[r] += 1
    negated = np.empty(n_comp, dtype=np.int64)
    for r in range(n_comp):
        negated[r] = -counts[r]
    rank = stable_argsort(negated)
    return point_order, bounds, counts, rank


@numba.njit(cache=True)
def _finite_rows(pts):
    """Indices of the rows of ``pts`` whose coordinates are all finite."""
    n, dim = pts.shape
    out = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        ok = True
        for d in range(dim):
            if not np.isfinite(pts[i, d]):
                ok = False
                break
        if ok:
            out[m] = i
            m += 1
    return out[:m]


@numba.njit(cache=True)
def _label_points(labels, valid, point_order, bounds, kept):
    """``labels[p] = i`` for every point ``p`` of the ``i``-th kept component."""
    for i in range(kept.shape[0]):
        r = kept[i]
        for k in range(bounds[r], bounds[r + 1]):
            labels[valid[point_order[k]]] = i


def _split(points: np.ndarray, idx: np.ndarray, max_size: int) -> list[np.ndarray]:
    """Cut ``idx`` in halves across its longest extent until every piece has <= max_size."""
    if idx.shape[0] <= max_size:
        return [idx]
    sub = points[idx]
    axis = int(np.argmax(sub.max(axis=0) - sub.min(axis=0)))
    order = np.argsort(sub[:, axis], kind="stable")
    half = idx.shape[0] // 2
    return _split(points, idx[order[:half]], max_size) + _split(points, idx[order[half:]], max_size)


def euclidean_clustering(
    points, tolerance: float = 0.25, min_size: int = 10, max_size: int = 20000
) -> ClusteringResult:
    """Cluster ``points`` (N, D), D in {1, 2, 3} [m], with link length ``tolerance`` [m].

    Rows with a non-finite coordinate are never clustered (label -1). Returns a
    :class:`ClusteringResult`; clusters are sorted largest first, ties by first point.
    """
    if not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance) and tolerance > 0):
        raise ValueError(f"euclidean_clustering tolerance must be a number > 0, got {tolerance!r}")
    for where, value in (("min_size", min_size), ("max_size", max_size)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"euclidean_clustering {where} must be an integer >= 1, got {value!r}")
    if min_size > max_size:
        raise ValueError(
            f"euclidean_clustering min_size ({min_size}) must be <= max_size ({max_size})"
        )
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or not 1 <= pts.shape[1] <= 3:
        if pts.size == 0:
            pts = pts.reshape(0, 3)
        else:
            raise ValueError(
                f"euclidean_clustering points must have shape (N, D), D in 1..3, got {pts.shape}"
            )
    n, dim = pts.shape
    labels = np.full(n, -1, dtype=np.int64)
    pts = np.ascontiguousarray(pts)
    valid = _finite_rows(pts)
    if valid.shape[0] == 0:
        return ClusteringResult([], labels, 0, 0)
    vpts = pts if valid.shape[0] == n else pts[valid]
    # Cells a little under tolerance / sqrt(D): any two points of a cell are linked.
    cell = tolerance / math.sqrt(dim) * (1.0 - 1e-9)
    reach = math.ceil(math.sqrt(dim))  # cells two linked points can be apart, per axis
    point_order, bounds, counts, rank = _components(
        vpts, float(tolerance), cell, reach, _unit_offsets(dim, reach)
    )
    kept = rank[counts[rank] >= min_size]  # ranked largest first
    n_small = int(rank.shape[0] - kept.shape[0])
    if kept.shape[0] == 0 or counts[kept[0]] <= max_size:
        _label_points(labels, valid, point_order, bounds, kept)
        clusters = [valid[point_order[bounds[r] : bounds[r + 1]]] for r in kept]
        return ClusteringResult(clusters, labels, n_small, 0)
    clusters: list[np.ndarray] = []
    n_split = 0
    for r in kept:
        members = valid[point_order[bounds[r] : bounds[r + 1]]]
        if counts[r] > max_size:
            n_split += 1
            clusters.extend(_split(pts, members, max_size))
        else:
            clusters.append(members)
    for i, members in enumerate(clusters):
        labels[members] = i
    return ClusteringResult(clusters, labels, n_small, n_split)


@numba.njit(cache=True)
def _vertex_to_edges(p, q):
    best = np.inf
    k = q.shape[0]
    for i in range(p.shape[0]):
        for e in range(k):
            ax, ay = q[e, 0], q[e, 1]
            bx, by = q[(e + 1) % k, 0], q[(e + 1) % k, 1]
            dx, dy = bx - ax, by - ay
            len2 = dx * dx + dy * dy
            t = 0.0
            if len2 > 0.0:
                t = min(1.0, max(0.0, ((p[i, 0] - ax) * dx + (p[i, 1] - ay) * dy) / len2))
            ex = p[i, 0] - (ax + t * dx)
            ey = p[i, 1] - (ay + t * dy)
            best = min(best, math.sqrt(ex * ex + ey * ey))
    return best


@numba.njit(cache=True)
def _polygon_distance(a, b):
    """Distance between two convex polygons (M, 2), (K, 2) [m].

    Overlap is not tested (fragments of one object lie side by side): the distance is the
    smallest vertex-to-edge distance both ways, which is exact for disjoint polygons.
    """
    return min(_vertex_to_edges(a, b), _vertex_to_edges(b, a))


FRAGMENT_WIDTH = 0.6
"""A fragment is thinner than this [m]: one ring across a roof or a bonnet."""


@numba.njit(cache=True)
def _fragment_frame(thin):
    """What :func:`_covers` needs of hull ``thin``, computed once per hull, as ``(kind,
    theta, u0, u1)``: kind 1 (fewer than 2 vertices: a fragment of anything), 0 (not thin:
    its minimum-area width above :data:`FRAGMENT_WIDTH`), or 2 with its long side's heading
    and extent."""
    if thin.shape[0] < 2:
        return 1, 0.0, 0.0, 0.0
    if thin.shape[0] > 2:
        theta = min_area_angle(thin)
    else:
        theta = math.atan2(thin[1, 1] - thin[0, 1], thin[1, 0] - thin[0, 0])
    u0, u1, v0, v1 = rotated_extents(thin, theta)
    if u1 - u0 < v1 - v0:
        theta += math.pi / 2
        u0, u1, v0, v1 = rotated_extents(thin, theta)
    if v1 - v0 > FRAGMENT_WIDTH:
        return 0, 0.0, 0.0, 0.0
    return 2, theta, u0, u1


@numba.njit(cache=True)
def _covers(frames, i, other):
    """Whether hull ``i`` (its row of ``frames``, :func:`_fragment_frame`) is a ring line
    lying across the object of hull ``other``: thin, and ``other`` covers at least half of
    its length along its long side. The rings on one roof are parallel and span the same
    width; a ring of the neighbouring car lies beside, not across."""
    kind = frames[i, 0]
    if kind != 2.0:
        return kind == 1.0
    theta, u0, u1 = frames[i, 1], frames[i, 2], frames[i, 3]
    o0, o1, _, _ = rotated_extents(other, theta)
    return min(u1, o1) - max(u0, o0) >= 0.5 * (u1 - u0)


def _hulls(pts: np.ndarray, clusters: list[np.ndarray]):
    """The convex hulls of the clusters packed as ``vertices`` (H, 2) with ``bounds``
    (cluster ``i``'s hull is ``vertices[bounds[i]:bounds[i + 1]]``), and the corners
    ``lo``, ``hi`` (k, 2) of each hull's box."""
    if not clusters:
        return np.zeros((0, 2)), np.zeros(1, dtype=np.int64), np.zeros((0, 2)), np.zeros((0, 2))
    members, bounds = pack_clusters(clusters)
    return _hulls_kernel(pts, members, bounds)


@numba.njit(cache=True)
def _hulls_kernel(pts, members, bounds):
    k = bounds.shape[0] - 1
    vertices = np.empty((members.shape[0], 2))
    hull_bounds = np.zeros(k + 1, dtype=np.int64)
    lo = np.empty((k, 2))
    hi = np.empty((k, 2))
    for ci in range(k):
        hull = hull_unsorted(packed_cluster(pts, members, bounds, ci))
        h0 = hull_bounds[ci]
        lo[ci, 0] = np.inf
        lo[ci, 1] = np.inf
        hi[ci, 0] = -np.inf
        hi[ci, 1] = -np.inf
        for i in range(hull.shape[0]):
            vertices[h0 + i, 0] = hull[i, 0]
            vertices[h0 + i, 1] = hull[i, 1]
            lo[ci, 0] = min(lo[ci, 0], hull[i, 0])
            lo[ci, 1] = min(lo[ci, 1], hull[i, 1])
            hi[ci, 0] = max(hi[ci, 0], hull[i, 0])
            hi[ci, 1] = max(hi[ci, 1], hull[i, 1])
        hull_bounds[ci + 1] = h0 + hull.shape[0]
    return vertices, hull_bounds, lo, hi


@numba.njit(cache=True)
def _boxes_near(lo, hi, a, b, tolerance):
    """Whether the boxes ``lo``, ``hi`` of hulls ``a`` and ``b`` are within ``tolerance``."""
    gx = max(max(lo[b, 0] - hi[a, 0], lo[a, 0] - hi[b, 0]), 0.0)
    gy = max(max(lo[b, 1] - hi[a, 1], lo[a, 1] - hi[b, 1]), 0.0)
    return math.hypot(gx, gy) <= tolerance


@numba.njit(cache=True)
def _frame_once(frames, framed, vertices, hull_bounds, i):
    """Row ``i`` of ``frames``: :func:`_fragment_frame` of original hull ``i``, once."""
    if not framed[i]:
        kind, theta, u0, u1 = _fragment_frame(vertices[hull_bounds[i] : hull_bounds[i + 1]])
        frames[i, 0] = kind
        frames[i, 1] = theta
        frames[i, 2] = u0
        frames[i, 3] = u1
        framed[i] = True


@numba.njit(cache=True)
def _merge_kernel(vertices, hull_bounds, lo, hi, merge_tolerance, max_length, max_width):
    """The joining of :func:`merge_fragments` on packed hulls: the root of every cluster
    (a joined group is named by its lowest cluster), the number of joins, and each root's
    group hull, packed as the input. (Arrays only, no lists of arrays: numba compiles
    those slowly, and a fresh checkout pays for it.)"""
    k = lo.shape[0]
    # Candidate pairs, in the order a < b: boxes first (most pairs are far apart), then
    # hull to hull. The boxes are tested twice, to count before allocating.
    n_near = 0
    for a in range(k):
        for b in range(a + 1, k):
            n_near += _boxes_near(lo, hi, a, b, merge_tolerance)
    pair_a = np.empty(n_near, dtype=np.int64)
    pair_b = np.empty(n_near, dtype=np.int64)
    dist = np.empty(n_near)
    n_pairs = 0
    for a in range(k):
        for b in range(a + 1, k):
            if not _boxes_near(lo, hi, a, b, merge_tolerance):
                continue
            d = _polygon_distance(
                vertices[hull_bounds[a] : hull_bounds[a + 1]],
                vertices[hull_bounds[b] : hull_bounds[b + 1]],
            )
            if d <= merge_tolerance:
                pair_a[n_pairs] = a
                pair_b[n_pairs] = b
                dist[n_pairs] = d
                n_pairs += 1
    order = stable_argsort(dist[:n_pairs])  # nearest first; ties keep the (a, b) order
    # Each group's hull: rows start[i]:end[i] of ``store``, which grows as joins add hulls.
    store = vertices.copy()
    used = store.shape[0]
    start = hull_bounds[:-1].copy()
    end = hull_bounds[1:].copy()
    parent = np.arange(k)
    frames = np.empty((k, 4))
    framed = np.zeros(k, dtype=np.bool_)  # each original hull's frame, once
    joins = 0
    for j in range(n_pairs):
        a = pair_a[order[j]]
        b = pair_b[order[j]]
        ra = _find(parent, a)
        rb = _find(parent, b)
        if ra == rb:
            continue
        _frame_once(frames, framed, vertices, hull_bounds, a)
        _frame_once(frames, framed, vertices, hull_bounds, b)
        # The thin one is an original cluster (a ring), lying across the other's group.
        if not (
            _covers(frames, a, store[start[rb] : end[rb]])
            or _covers(frames, b, store[start[ra] : end[ra]])
        ):
            continue
        na = end[ra] - start[ra]
        nb = end[rb] - start[rb]
        both = np.empty((na + nb, 2))
        for r in range(na):
            both[r, 0] = store[start[ra] + r, 0]
            both[r, 1] = store[start[ra] + r, 1]
        for r in range(nb):
            both[na + r, 0] = store[start[rb] + r, 0]
            both[na + r, 1] = store[start[rb] + r, 1]
        hull = hull_unsorted(both)
        u0, u1, v0, v1 = rotated_extents(hull, min_area_angle(hull))
        length = max(u1 - u0, v1 - v0)
        width = min(u1 - u0, v1 - v0)
        if length <= max_length and width <= max_width:
            keep = min(ra, rb)
            parent[max(ra, rb)] = keep
            h = hull.shape[0]
            if used + h > store.shape[0]:
                grown = np.empty((2 * (used + h), 2))
                for r in range(used):
                    grown[r, 0] = store[r, 0]
                    grown[r, 1] = store[r, 1]
                store = grown
            for r in range(h):
                store[used + r, 0] = hull[r, 0]
                store[used + r, 1] = hull[r, 1]
            start[keep] = used
            end[keep] = used + h
            used += h
            joins += 1
    roots = np.empty(k, dtype=np.int64)
    out_bounds = np.zeros(k + 1, dtype=np.int64)
    for i in range(k):
        roots[i] = _find(parent, i)
        size = end[i] - start[i] if roots[i] == i else 0
        out_bounds[i + 1] = out_bounds[i] + size
    out = np.empty((out_bounds[k], 2))
    for i in range(k):
        if roots[i] == i:
            for r in range(end[i] - start[i]):
                out[out_bounds[i] + r, 0] = store[start[i] + r, 0]
                out[out_bounds[i] + r, 1] = store[start[i] + r, 1]
    return roots, joins, out, out_bounds


def merge_fragments(
    xy,
    clusters: list[np.ndarray],
    merge_tolerance: float = 1.2,
    max_length: float = 6.0,
    max_width: float = 2.2,
    return_hulls: bool = False,
):
    """Join clusters of ``xy`` (N, 2) [m] that are fragments of one car-sized object.

    ``clusters``: index arrays into ``xy``. Candidate pairs are those closer than
    ``merge_tolerance`` [m] (convex hull to convex hull), taken nearest first; a pair is
    joined when one of the two is a fragment lying across the other (see
    :func:`_covers`) and the minimum-area rectangle around both is at most
    ``max_length`` x ``max_width`` [m]. Returns the clusters (largest first) and the number
    of joins, and with ``return_hulls`` also the convex hull (H, 2) of each cluster.
    """
    for where, value in (
        ("merge_tolerance", merge_tolerance),
        ("max_length", max_length),
        ("max_width", max_width),
    ):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ValueError(f"merge_fragments {where} must be a finite number >= 0, got {value!r}")
    pts = np.ascontiguousarray(xy, dtype=np.float64)
    k = len(clusters)
    vertices, bounds, lo, hi = _hulls(pts, clusters)
    joins = 0
    if k >= 2 and merge_tolerance > 0:
        roots, joins, group_vertices, group_bounds = _merge_kernel(
            vertices, bounds, lo, hi, float(merge_tolerance), float(max_length), float(max_width)
        )
    if joins == 0:
        hulls = [vertices[bounds[i] : bounds[i + 1]] for i in range(k)]
        return (list(clusters), 0, hulls) if return_hulls else (list(clusters), 0)
    groups: dict[int, list[np.ndarray]] = {}
    for i, c in enumerate(clusters):
        groups.setdefault(int(roots[i]), []).append(c)
    merged = [
        (
            np.sort(np.concatenate(g)) if len(g) > 1 else g[0],
            group_vertices[group_bounds[root] : group_bounds[root + 1]],
        )
        for root, g in groups.items()
    ]
    merged.sort(key=lambda item: (-item[0].shape[0], int(item[0][0])))
    out = [m for m, _ in merged]
    return (out, joins, [h for _, h in merged]) if return_hulls else (out, joins)
