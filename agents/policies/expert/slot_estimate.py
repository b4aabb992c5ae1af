"""A detected slot measured in the row frame: the kerb line, the neighbours, the bay lines.

:func:`estimate_slot` turns a slot found by :func:`autopark_env.perception.detect_slots` on
the map's rectangles into a :class:`SlotEstimate`: the slot spans the free space from the
kerb face (:func:`fit_kerb_line`) to the row's aisle edge, between the facing edges of its two
neighbours; perpendicular bays are as deep as their painted lines
(:func:`bay_depth_from_markings`) when those are seen. The aisle in front of the slot is as
wide as the nearest face across it (:func:`aisle_far_side`).

Where no car bounds a slot, its painted lines do: :func:`bay_lines` finds the lines across
the row among the map's paint returns (high intensity on the ground), and
:func:`line_bounds` makes them thin rectangles that bound slots (beside the map's rectangles
for :func:`autopark_env.perception.detect_slots`, as the ``lines`` of :func:`estimate_slot`),
never obstacles to the planners. A line within ``line_clearance`` of a car of the row is left
out: the car bounds the slot there, as it did before lines were read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from agents.policies.expert.faces import face_position
from agents.policies.expert.lidar_map import LidarMap, RowFrame
from autopark_env.geometry import pose_from_body_center, rectangle_polygon, wrap_angle
from autopark_env.scene import Slot
from autopark_env.vehicle_params import VehicleParams

__all__ = [
    "SlotEstimate",
    "estimate_slot",
    "aisle_far_side",
    "intruders",
    "fit_kerb_line",
    "bay_depth_from_markings",
    "line_end",
    "bay_lines",
    "line_bounds",
]


def fit_kerb_line(
    points: np.ndarray,
    yaw_hint: float,
    weights: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    iterations: int = 200,
    inlier_distance: float = 0.2,
    min_inliers: int = 40,
) -> tuple[float, float, float] | None:
    """The kerb's face line from kerb cells: ``(x0, y0, yaw)`` of a point on it and its direction.

    RANSAC over point pairs, restricted to directions within 20 deg of ``yaw_hint`` (the
    row's rough direction), then a total-least-squares refit of the inliers. The face (the
    side toward the aisle, on the left of ``yaw_hint``) is found by :func:`~.faces.face_position`
    on the inliers' offsets weighted by their return counts (``weights``), because the
    kerb's top shows as a 0.3 m wide band behind it.

    Returns None with fewer than ``min_inliers`` supporting cells.
    """
    pts = np.asarray(points, dtype=float)
    if len(pts) < min_inliers:
        return None
    w = np.ones(len(pts)) if weights is None else np.asarray(weights, dtype=float)
    best, best_count = _ransac_line(
        pts, yaw_hint, rng or np.random.default_rng(0), iterations, inlier_distance
    )
    if best is None or best_count < min_inliers:
        return None
    p0, normal = best
    keep = np.abs((pts - p0) @ normal) < inlier_distance
    inliers, wi = pts[keep], w[keep]
    centre = inliers.mean(axis=0)
    _, _, vt = np.linalg.svd(inliers - centre, full_matrices=False)
    direction = vt[0]
    if direction @ np.array([math.cos(yaw_hint), math.sin(yaw_hint)]) < 0:
        direction = -direction
    yaw = math.atan2(direction[1], direction[0])
    left = np.array([-direction[1], direction[0]])
    offsets = (inliers - centre) @ left
    face = face_position(offsets, wi)
    origin = centre + face * left
    return float(origin[0]), float(origin[1]), yaw


def _ransac_line(
    pts: np.ndarray,
    yaw_hint: float,
    rng: np.random.Generator,
    iterations: int,
    inlier_distance: float,
) -> tuple[tuple[np.ndarray, np.ndarray] | None, int]:
    """The line through two of ``pts`` (n, 2), at least 1 m apart and within 20 deg of
    ``yaw_hint``, with the most points within ``inlier_distance`` (the first such line
    drawn): ``((point, unit normal), count)``, or ``(None, 0)``."""
    pts = np.ascontiguousarray(pts, dtype=float)
    # One draw of all the pairs: the same numbers as one pair per iteration.
    pairs = rng.integers(0, len(pts), size=(iterations, 2))
    deltas = (pts[pairs[:, 1]] - pts[pairs[:, 0]]).tolist()
    anchors, normals = [], []
    for a, (dx, dy) in zip(pairs[:, 0].tolist(), deltas, strict=True):
        norm = math.hypot(dx, dy)
        if norm < 1.0:
            continue
        yaw = math.atan2(dy, dx)
        dyaw = (yaw - yaw_hint + math.pi / 2) % math.pi - math.pi / 2
        if abs(dyaw) > math.radians(20.0):
            continue
        anchors.append(a)
        normals.append((-dy / norm, dx / norm))
    if not anchors:
        return None, 0
    normals = np.array(normals)
    counts = _inlier_counts(pts, pts[anchors], normals, float(inlier_distance), _INLIER_MARGIN)
    best = None
    best_count = 0
    for a, normal, count in zip(anchors, normals, counts.tolist(), strict=True):
        if count < 0:
            count = _inlier_count(pts, pts[a], normal, inlier_distance)
        if count > best_count:
            best_count, best = count, (pts[a], normal)
    return best, best_count


def _inlier_count(pts: np.ndarray, point: np.ndarray, normal: np.ndarray, distance: float) -> int:
    """Points of ``pts`` (n, 2) closer than ``distance`` to the line (point, unit normal)."""
    return int(np.count_nonzero(np.abs((pts - point) @ normal) < distance))


_INLIER_MARGIN = 1e-9
"""Distances [m] this close to the inlier distance are left to :func:`_inlier_count`: the
compiled sum and numpy's matrix product may round the last bit differently."""


@numba.njit(cache=True)
def _inlier_counts(pts, anchors, normals, distance, margin):  # pragma: no cover (compiled)
    """:func:`_inlier_count` of each line (anchors (k, 2), normals (k, 2)); -1 for a line
    with a point within ``margin`` of ``distance``."""
    lo, hi = distance - margin, distance + margin
    x = np.ascontiguousarray(pts[:, 0])
    y = np.ascontiguousarray(pts[:, 1])
    out = np.empty(anchors.shape[0], dtype=np.int64)
    for j in range(anchors.shape[0]):
        ax, ay, nx, ny = anchors[j, 0], anchors[j, 1], normals[j, 0], normals[j, 1]
        count = 0
        close = 0
        for i in range(x.shape[0]):  # branch-free: the compiler vectorises it
            dist = abs((x[i] - ax) * nx + (y[i] - ay) * ny)
            count += dist < lo
            close += (dist >= lo) & (dist <= hi)
        out[j] = -1 if close else count
    return out


@dataclass(frozen=True)
class SlotEstimate:
    """A detected slot measured in the row frame, and the goal pose it implies.

    ``slot`` spans the free space from the kerb (``v = 0``) to the row's aisle edge, between
    the facing edges of its two neighbours, as the env's scenes define a slot; the goal is
    the rear-axle pose of the car body centred in it (parallel: heading along the row;
    perpendicular: reversed in, nose toward the aisle).
    """

    slot: Slot
    goal: np.ndarray
    """Rear-axle goal pose (x, y, yaw), shape (3,) [m, m, rad]."""
    row: RowFrame
    kerb_seen: bool
    """Whether the kerb line was fitted (else the neighbours' far edges stand in for it)."""
    bay_depth: float | None
    """Perpendicular: the bay depth read off the painted bay lines [m], when seen."""
    before: np.ndarray
    """Rectangle (5,) of the neighbour behind the slot (smaller u)."""
    after: np.ndarray
    """Rectangle (5,) of the neighbour ahead of the slot."""
    aisle_width: float | None = None
    """Clear width of the aisle in front of the slot [m]: from the row's aisle edge (the
    slot's depth) to the nearest face across it (:func:`aisle_far_side`); None when nothing
    is seen across."""


def _uv_extents(
    rects: np.ndarray, row: RowFrame, shear: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(k, 2) extents along u and along v of each rectangle's corners in the row frame;
    with ``shear`` (an angled row's ``cot(angle)``, :attr:`Slot.shear`) the first are
    those of ``u - shear v``: along the row, parallel to the bays' sides."""
    corners = np.array([rectangle_polygon(*r) for r in rects]).reshape(-1, 4, 2)
    uv = row.to_row(corners)
    u, v = uv[..., 0], uv[..., 1]
    if shear:
        u = u - shear * v
    return np.stack([u.min(axis=1), u.max(axis=1)], 1), np.stack([v.min(axis=1), v.max(axis=1)], 1)


def line_end(values: np.ndarray, weights: np.ndarray, bin_size: float = 0.01) -> float:
    """Far end [m] of a painted line from its returns' positions along it (n,) and counts.

    A line is a filled strip: its returns are spread evenly along it and blurred at the end
    by the noise, so the end is where the return density falls to half of the line's
    (median over the inner part), found on ``bin_size`` bins smoothed over 5 cm.
    """
    values = np.asarray(values, dtype=float)
    weights = np.asarray(weights, dtype=float)
    lo, hi = float(values.min()), float(values.max())
    n = max(int(math.ceil((hi - lo) / bin_size)) + 1, 2)
    hist = np.bincount(((values - lo) / bin_size).astype(int), weights=weights, minlength=n)
    kernel = np.ones(5) / 5.0
    smooth = np.convolve(hist, kernel, mode="same")
    inner = smooth[: max(int(0.7 * len(smooth)), 1)]
    level = 0.5 * float(np.median(inner[inner > 0])) if np.any(inner > 0) else 0.0
    above = np.flatnonzero(smooth >= level)
    return lo + (float(above[-1]) + 0.5) * bin_size if len(above) else hi


def bay_depth_from_markings(
    points: np.ndarray,
    counts: np.ndarray,
    row: RowFrame,
    u_range: tuple[float, float],
    v_max: float,
) -> float | None:
    """Depth of perpendicular bays from their painted lines [m], or None.

    Bay lines run across the row from the kerb; the aisle end of each line (:func:`line_end`
    of its returns along ``v``) is the bay's depth. Lines are told apart along ``u``
    (clustering with a 0.15 m link); a cluster counts as a bay line when it is narrow along
    the row (< 0.4 m) and at least 0.8 m long across it. The median of their ends is returned.
    """
    if len(points) == 0:
        return None
    from autopark_env.perception import euclidean_clustering

    uv = row.to_row(points)
    keep = (uv[:, 0] > u_range[0]) & (uv[:, 0] < u_range[1]) & (uv[:, 1] > 0.3) & (uv[:, 1] < v_max)
    uv, w = uv[keep], np.asarray(counts, dtype=float)[keep]
    if len(uv) < 5:
        return None
    result = euclidean_clustering(uv[:, :1], tolerance=0.15, min_size=5, max_size=len(uv))
    ends = []
    for idx in result.clusters:
        line = uv[idx]
        if np.ptp(line[:, 0]) < 0.4 and np.ptp(line[:, 1]) > 0.8:
            ends.append(line_end(line[:, 1], w[idx]))
    return float(np.median(ends)) if ends else None


def bay_lines(
    points: np.ndarray,
    counts: np.ndarray,
    row: RowFrame,
    v_range: tuple[float, float] = (-0.5, 8.0),
    tolerance: float = 0.12,
    max_width: float = 0.35,
    min_length: float = 0.5,
) -> np.ndarray:
    """Painted lines running across the row: their extents ``(u0, u1, v0, v1)`` (k, 4) [m].

    The paint cells (``points`` (n, 2), world frame, with their return ``counts`` (n,))
    within ``v_range`` of the row are clustered in the plane (``tolerance`` link: the map's
    5 cm cells of one line touch, two lines lie a bay apart). The fragments narrower than
    ``max_width`` along the row are pieces of lines across it: the LiDAR's rings cross a
    line 0.2-0.7 m apart and parked cars shade parts of it, so one line shows as pieces
    until the car has driven past it. Pieces whose extents along the row overlap (within
    ``tolerance``) are one line; a line at least ``min_length`` long across the row is
    kept. A line along the row (a parallel lane's edge line) is far wider along the row and
    is left out, as is a line joined to it. A line's far end is :func:`line_end` of its
    returns across the row. Sorted by ``u0``.
    """
    if len(points) < 3:
        return np.zeros((0, 4))
    from autopark_env.perception import euclidean_clustering

    uv = row.to_row(points)
    keep = (uv[:, 1] > v_range[0]) & (uv[:, 1] < v_range[1])
    uv, w = uv[keep], np.asarray(counts, dtype=float)[keep]
    if len(uv) < 3:
        return np.zeros((0, 4))
    result = euclidean_clustering(uv, tolerance=tolerance, min_size=3, max_size=len(uv))
    pieces = [idx for idx in result.clusters if np.ptp(uv[idx, 0]) < max_width]
    pieces.sort(key=lambda idx: float(uv[idx, 0].min()))
    merged: list[np.ndarray] = []
    for idx in pieces:
        if merged and uv[idx, 0].min() < uv[merged[-1], 0].max() + tolerance:
            merged[-1] = np.concatenate([merged[-1], idx])
        else:
            merged.append(idx)
    lines = []
    for idx in merged:
        u, v = uv[idx, 0], uv[idx, 1]
        if np.ptp(u) < max_width and np.ptp(v) >= min_length:
            lines.append((float(u.min()), float(u.max()), float(v.min()), line_end(v, w[idx])))
    return np.array(lines, dtype=float).reshape(-1, 4)


def line_bounds(
    lidar_map: LidarMap, rects: np.ndarray, row: RowFrame, line_clearance: float = 0.1
) -> np.ndarray:
    """The painted lines across the row that bound slots where no car does: one thin
    rectangle ``(cx, cy, yaw, length, width)`` (m, 5) [m, rad], world frame (along the row
    as wide as the paint, across it as long), per line of :func:`bay_lines` that comes no
    closer than ``line_clearance`` [m] along the row to one of the map's rectangles
    ``rects`` (k, 5) it lies beside."""
    rects = np.asarray(rects, dtype=float).reshape(-1, 5)
    lines = bay_lines(*lidar_map.marking_points(), row)
    if len(lines) == 0:
        return np.zeros((0, 5))
    if len(rects):
        ue, ve = _uv_extents(rects, row)
        beside = (
            (
                np.minimum(ve[:, None, 1], lines[None, :, 3])
                > np.maximum(ve[:, None, 0], lines[None, :, 2])
            )
            & (ue[:, None, 0] - line_clearance < lines[None, :, 1])
            & (ue[:, None, 1] + line_clearance > lines[None, :, 0])
        )
        lines = lines[~beside.any(axis=0)]
    centres = row.to_world(np.column_stack([lines[:, :2].mean(1), lines[:, 2:].mean(1)]))
    thin = np.column_stack(
        [
            centres,
            np.full(len(lines), row.yaw),
            lines[:, 1] - lines[:, 0],
            lines[:, 3] - lines[:, 2],
        ]
    )
    return thin


def aisle_far_side(
    rects: np.ndarray, row: RowFrame, u0: float, top: float, reach: float
) -> float | None:
    """Row-frame ``v`` [m] of the nearest face across the aisle from the row's aisle edge
    ``top``, among the rectangles (k, 5) within ``reach`` along the row of ``u0``, or None.

    A face counts as across the aisle when all of its rectangle lies more than 2.5 m beyond
    ``top`` (no aisle is narrower than a car is wide, so nothing of the row itself).
    """
    if len(rects) == 0:
        return None
    corners = row.to_row(np.array([rectangle_polygon(*r) for r in rects]))
    u, v = corners[..., 0], corners[..., 1]
    across = (
        (u.max(axis=1) > u0 - reach) & (u.min(axis=1) < u0 + reach) & (v.min(axis=1) > top + 2.5)
    )
    return float(v.min(axis=1)[across].min()) if np.any(across) else None


def intruders(rects: np.ndarray, estimate: SlotEstimate, inset: float = 0.15) -> np.ndarray:
    """Indices of the rectangles (k, 5) that reach into the estimated slot's free space.

    A car standing in what looks like a slot from afar, its front recessed behind its
    longer neighbours, shows only a few returns of its front face: a short line or a blob
    that the slot detector does not count as part of the row. Any rectangle that reaches
    into the slot inset by ``inset`` [m] on every side (against the neighbours' edge noise),
    by more than 5 cm along the row, marks the slot as taken.
    """
    rects = np.asarray(rects, dtype=float).reshape(-1, 5)
    if len(rects) == 0:
        return np.zeros(0, dtype=int)
    row, slot = estimate.row, estimate.slot
    u_mid, v_mid = (float(c) for c in row.to_row(np.array([slot.x, slot.y])))
    if slot.kind == "angled":
        u_mid -= slot.shear * v_mid  # along the row parallel to the bay's sides
    ue, ve = _uv_extents(rects, row, slot.shear)
    along = np.minimum(ue[:, 1], u_mid + slot.length / 2 - inset) - np.maximum(
        ue[:, 0], u_mid - slot.length / 2 + inset
    )
    across = np.minimum(ve[:, 1], slot.depth - inset) - np.maximum(ve[:, 0], inset)
    return np.flatnonzero((along > 0.05) & (across > 0.0))


def estimate_slot(
    lidar_map: LidarMap,
    rectangles: np.ndarray,
    detected: Slot,
    vehicle: VehicleParams,
    min_parallel_depth: float | None = None,
    rng: np.random.Generator | None = None,
    aisle_reach: float = 12.0,
    lines: np.ndarray | None = None,
) -> SlotEstimate:
    """Measure ``detected`` (a ``detect_slots`` slot) in the row frame; see :class:`SlotEstimate`.

    Parameters
    ----------
    lidar_map : LidarMap
        The accumulated returns (kerb and marking layers are read).
    rectangles : array, shape (k, 5)
        Obstacle rectangles of the map, world frame.
    detected : Slot
        The slot found by the perception library (its centre, row direction, length).
    vehicle : VehicleParams
    min_parallel_depth : float or None
        A parallel slot is taken at least this deep [m] (default: the car's width plus
        0.15 m on each side), when its neighbours are narrower.
    rng : numpy.random.Generator or None
        For the kerb line's RANSAC (:func:`fit_kerb_line`).
    aisle_reach : float
        How far along the row either side of the slot the aisle's far side is looked for [m].
    lines : array, shape (m, 5), or None
        Painted lines across the row (:func:`line_bounds`): they bound the slot like the
        rectangles do, and take no part in its depth or the aisle's width.

    Raises
    ------
    ValueError
        When the slot's two neighbours are not both among the rectangles.
    """
    rects = np.asarray(rectangles, dtype=float).reshape(-1, 5)
    thin = np.zeros((0, 5)) if lines is None else np.asarray(lines, dtype=float).reshape(-1, 5)
    bounds = np.vstack([rects, thin])
    row, kerb_seen = _row_frame(lidar_map, detected, rng)
    u_slot = float(row.to_row(np.array([detected.x, detected.y]))[0])
    ue, ve = _uv_extents(bounds, row)
    if detected.kind == "angled":
        return _estimate_angled(rects, bounds, row, kerb_seen, detected, vehicle, aisle_reach)
    in_row, b, a = _neighbours(bounds, ue, ve, u_slot, detected.length, detected.depth)
    s0, s1 = float(ue[b, 1]), float(ue[a, 0])
    bay = None
    if detected.kind == "parallel":
        depth = max(float(ve[b, 1]), float(ve[a, 1]))
        floor = vehicle.width + 0.3 if min_parallel_depth is None else min_parallel_depth
        depth = max(depth, floor)
        yaw = row.yaw
    else:
        n = len(rects)
        depth, bay = _bay_depth(lidar_map, row, ue[:n], ve[:n], in_row[:n], u_slot, ve[[b, a]])
        yaw = row.yaw + math.pi / 2
    centre = row.to_world(np.array([(s0 + s1) / 2, depth / 2]))
    goal = pose_from_body_center((float(centre[0]), float(centre[1]), yaw), vehicle)
    slot = Slot(float(centre[0]), float(centre[1]), float(row.yaw), s1 - s0, depth, detected.kind)
    far = aisle_far_side(rects, row, (s0 + s1) / 2, depth, aisle_reach)
    return SlotEstimate(
        slot=slot,
        goal=goal,
        row=row,
        kerb_seen=kerb_seen,
        bay_depth=bay,
        before=bounds[b].copy(),
        after=bounds[a].copy(),
        aisle_width=None if far is None else far - depth,
    )


def _row_frame(
    lidar_map: LidarMap, detected: Slot, rng: np.random.Generator | None
) -> tuple[RowFrame, bool]:
    """The row frame and whether it is the kerb line (within 8 deg of the slot's direction);
    else the detected slot's far edge stands in for the kerb."""
    c, s = math.cos(detected.yaw), math.sin(detected.yaw)
    far_edge = np.array([detected.x + s * detected.depth / 2, detected.y - c * detected.depth / 2])
    guess = RowFrame(float(far_edge[0]), float(far_edge[1]), float(detected.yaw))
    kerb_pts, kerb_counts = lidar_map.kerb_points()
    kerb = None
    if len(kerb_pts):
        uv = guess.to_row(kerb_pts)
        near = (np.abs(uv[:, 0]) < 25.0) & (uv[:, 1] > -3.0) & (uv[:, 1] < 1.0)
        kerb = fit_kerb_line(kerb_pts[near], detected.yaw, kerb_counts[near], rng=rng)
    if kerb is not None and abs(wrap_angle(kerb[2] - detected.yaw)) < math.radians(8.0):
        return RowFrame(*kerb), True
    return guess, False


def _neighbours(
    rects: np.ndarray, ue: np.ndarray, ve: np.ndarray, u_slot: float, length: float, depth: float
) -> tuple[np.ndarray, int, int]:
    """Which rectangles are car-sized and stand in the row (k,) bool, and the indices of
    the slot's neighbours behind and ahead: the row's obstacles nearest the slot (``length``
    long along the row, ``depth`` deep: the row's depth where no car of it is seen) on
    either side, overlapping its ends by at most 0.5 m."""
    s0, s1 = u_slot - length / 2, u_slot + length / 2
    carlike = (rects[:, 3] > 3.0) & (rects[:, 3] < 6.5) & (rects[:, 4] > 1.3) & (rects[:, 4] < 2.6)
    in_row = carlike & (ve[:, 0] > -0.5) & (ve[:, 0] < 2.0) & (ve[:, 1] < 7.5)
    top = float(ve[in_row, 1].max()) if np.any(in_row) else depth
    overlap = np.minimum(ve[:, 1], top - 0.2) - np.maximum(ve[:, 0], 0.2)
    row_obstacle = (overlap > 0.2) & (rects[:, 3] < 8.0)
    centre_u = ue.mean(axis=1)
    before_idx = np.flatnonzero(row_obstacle & (centre_u < u_slot) & (ue[:, 1] < s0 + 0.5))
    after_idx = np.flatnonzero(row_obstacle & (centre_u > u_slot) & (ue[:, 0] > s1 - 0.5))
    if len(before_idx) == 0 or len(after_idx) == 0:
        raise ValueError("the slot's two neighbours are not both among the rectangles")
    b = before_idx[int(np.argmax(ue[before_idx, 1]))]
    a = after_idx[int(np.argmin(ue[after_idx, 0]))]
    return in_row, b, a


def _bay_depth(
    lidar_map: LidarMap,
    row: RowFrame,
    ue: np.ndarray,
    ve: np.ndarray,
    in_row: np.ndarray,
    u_slot: float,
    neighbours_v: np.ndarray,
) -> tuple[float, float | None]:
    """Perpendicular bays: their depth [m] (the row's cars within 20 m, parts of cars that
    reach the row's front, the painted bay lines) and the depth from the bay lines alone.
    ``ue``, ``ve``, ``in_row``: the map's rectangles'; ``neighbours_v`` (2, 2): the extents
    across the row of the slot's two neighbours, when no car of the row is near."""
    centre_u = ue.mean(axis=1)
    near_row = in_row & (np.abs(centre_u - u_slot) < 20.0)
    depth = float(ve[near_row, 1].max()) if np.any(near_row) else float(neighbours_v[:, 1].max())
    # Parts of cars (seen from afar or cut by the view) reach the row's front too.
    part = (
        (np.abs(centre_u - u_slot) < 20.0)
        & (np.minimum(ve[:, 1], depth) - np.maximum(ve[:, 0], 0.5) > 0.5)
        & (ve[:, 1] < depth + 1.0)
    )
    if np.any(part):
        depth = max(depth, float(ve[part, 1].max()))
    bay = bay_depth_from_markings(
        *lidar_map.marking_points(), row, (u_slot - 20.0, u_slot + 20.0), depth + 1.0
    )
    if bay is not None:
        depth = max(depth, bay)
    return depth, bay


def _estimate_angled(
    rects: np.ndarray,
    bounds: np.ndarray,
    row: RowFrame,
    kerb_seen: bool,
    detected: Slot,
    vehicle: VehicleParams,
    aisle_reach: float,
) -> SlotEstimate:
    """An angled bay measured in the row frame ``row``: the bay angle from the row's cars
    near it (their mean long side, on doubled angles), the neighbours' facing sides in
    sheared coordinates ``u - v cot(angle)`` (along the row, parallel to the bays' sides),
    the row's depth from its cars within 20 m. ``rects`` (k, 5) are the map's, ``bounds``
    (k + m, 5) those and the lines that bound slots. The goal follows the bay's slant
    (:func:`autopark_env.scenarios.slot_goal_pose`)."""
    from autopark_env.perception.slots import ANGLED_RANGE, bay_angle
    from autopark_env.scenarios import slot_goal_pose

    u_slot, v_slot = (float(c) for c in row.to_row(np.array([detected.x, detected.y])))
    ue, ve = _uv_extents(bounds, row)
    carlike = (
        (bounds[:, 3] > 3.0) & (bounds[:, 3] < 6.5) & (bounds[:, 4] > 1.3) & (bounds[:, 4] < 2.6)
    )
    near = carlike & (np.abs(ue.mean(axis=1) - u_slot) < 12.0) & (ve[:, 0] < 2.0)
    angle = float(detected.angle) + float(wrap_angle(detected.yaw - row.yaw))
    if np.any(near):
        yaws = bounds[near, 2]
        mean = 0.5 * math.atan2(np.sin(2 * yaws).mean(), np.cos(2 * yaws).mean())
        measured = bay_angle(mean, row.yaw)
        if ANGLED_RANGE[0] <= min(measured, math.pi - measured) <= ANGLED_RANGE[1]:
            angle = measured
    shear = math.cos(angle) / math.sin(angle)
    se, ve = _uv_extents(bounds, row, shear)
    s_slot = u_slot - shear * v_slot
    in_row, b, a = _neighbours(bounds, se, ve, s_slot, detected.length, detected.depth)
    s0, s1 = float(se[b, 1]), float(se[a, 0])
    n = len(rects)
    row_cars = in_row[:n] & (np.abs(se[:n].mean(axis=1) - s_slot) < 20.0)
    depth = float(ve[:n][row_cars, 1].max()) if np.any(row_cars) else float(ve[[b, a], 1].max())
    u_mid = (s0 + s1) / 2 + shear * depth / 2
    centre = row.to_world(np.array([u_mid, depth / 2]))
    slot = Slot(float(centre[0]), float(centre[1]), float(row.yaw), s1 - s0, depth, "angled", angle)
    goal = np.array(slot_goal_pose(slot, vehicle))
    far = aisle_far_side(rects, row, u_mid, depth, aisle_reach)
    return SlotEstimate(
        slot=slot,
        goal=goal,
        row=row,
        kerb_seen=kerb_seen,
        bay_depth=None,
        before=bounds[b].copy(),
        after=bounds[a].copy(),
        aisle_width=None if far is None else far - depth,
    )
