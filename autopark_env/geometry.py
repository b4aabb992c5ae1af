"""Pose and polygon helpers shared by every package (numpy only).

Conventions: SI units, angles in radians wrapped to (-pi, pi], poses ``(x, y, yaw)`` of the
rear-axle centre. Polygons are ``(N, 2)`` float arrays of vertices in metres, either winding.
"""

from __future__ import annotations

import math

import numpy as np

from autopark_env.vehicle_params import VehicleParams

__all__ = [
    "wrap_angle",
    "as_pose",
    "as_polygon",
    "rectangle_polygon",
    "footprint_polygon",
    "footprint_polygons",
    "body_center_from_pose",
    "pose_from_body_center",
    "transform_points_to_frame",
    "transform_points_from_frame",
    "convex_polygons_intersect",
    "points_in_polygon",
]


def wrap_angle(angle):
    """Wrap an angle (scalar or array) [rad] to (-pi, pi]."""
    wrapped = np.pi - np.mod(np.pi - np.asarray(angle, dtype=float), 2.0 * np.pi)
    if np.ndim(wrapped) == 0:
        return float(wrapped)
    return wrapped


def as_pose(pose, name: str = "pose") -> np.ndarray:
    """Validate a pose ``(x, y, yaw)`` and return it as a float array of shape (3,)."""
    arr = np.asarray(pose, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,) as (x, y, yaw), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return np.array([arr[0], arr[1], wrap_angle(arr[2])])


def as_polygon(vertices, name: str = "polygon") -> np.ndarray:
    """Validate a simple polygon; return its vertices as a new float array, shape (n, 2) [m].

    Vertices repeated one after the other (a ring closed by its first vertex, too) are
    dropped: they carry no geometry. Raises ``ValueError`` naming ``name`` when the
    vertices are not finite (N, 2) numbers, when fewer than 3 distinct vertices or no area
    remain (degenerate), or when two edges that are not neighbours meet (self-crossing).
    """
    try:
        arr = np.array(vertices, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an (N >= 3, 2) array of numbers") from None
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3:
        raise ValueError(f"{name} must have shape (N >= 3, 2), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has non-finite vertices")
    step = np.hypot(*(np.roll(arr, -1, axis=0) - arr).T)
    poly = arr[step > 0]
    if len(poly) < 3 or abs(_twice_area(poly)) < 1e-12:
        raise ValueError(f"{name} is degenerate: fewer than 3 distinct vertices or zero area")
    crossing = _first_crossing(poly)
    if crossing is not None:
        i, j = crossing
        raise ValueError(
            f"{name} crosses itself: edge {i} ({poly[i].tolist()} -> "
            f"{poly[(i + 1) % len(poly)].tolist()}) meets edge {j} ({poly[j].tolist()} -> "
            f"{poly[(j + 1) % len(poly)].tolist()})"
        )
    return poly


def _twice_area(poly: np.ndarray) -> float:
    """Twice the signed area of a polygon (n, 2) (shoelace): > 0 counter-clockwise."""
    nxt = np.roll(poly, -1, axis=0)
    return float(np.sum(poly[:, 0] * nxt[:, 1] - nxt[:, 0] * poly[:, 1]))


def _first_crossing(poly: np.ndarray) -> tuple[int, int] | None:
    """The first pair (i, j) of edges that are not neighbours and meet (touching counts)."""
    n = len(poly)
    if n < 4:
        return None
    a, b = poly, np.roll(poly, -1, axis=0)
    i, j = np.triu_indices(n, k=2)
    keep = ~((i == 0) & (j == n - 1))  # the first and the last edge share vertex 0
    i, j = i[keep], j[keep]
    tol = 1e-12 * float(np.ptp(poly, axis=0).max()) ** 2

    def orient(p, q, r):
        u, v = q - p, r - p
        value = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
        return np.where(np.abs(value) <= tol, 0.0, np.sign(value))

    def on_segment(p, q, r):
        """Whether r, collinear with p-q, lies within the box of p-q."""
        lo, hi = np.minimum(p, q), np.maximum(p, q)
        return np.all((r >= lo - 1e-12) & (r <= hi + 1e-12), axis=1)

    p1, q1, p2, q2 = a[i], b[i], a[j], b[j]
    o1, o2 = orient(p1, q1, p2), orient(p1, q1, q2)
    o3, o4 = orient(p2, q2, p1), orient(p2, q2, q1)
    meet = (o1 * o2 < 0) & (o3 * o4 < 0)
    meet |= (o1 == 0) & on_segment(p1, q1, p2)
    meet |= (o2 == 0) & on_segment(p1, q1, q2)
    meet |= (o3 == 0) & on_segment(p2, q2, p1)
    meet |= (o4 == 0) & on_segment(p2, q2, q1)
    hits = np.flatnonzero(meet)
    return None if hits.size == 0 else (int(i[hits[0]]), int(j[hits[0]]))


def rectangle_polygon(cx: float, cy: float, yaw: float, length: float, width: float) -> np.ndarray:
    """Corners, shape (4, 2) [m], counter-clockwise, of a rectangle centred at (cx, cy)."""
    c, s = math.cos(yaw), math.sin(yaw)
    hl, hw = length / 2.0, width / 2.0
    local = ((hl, -hw), (hl, hw), (-hl, hw), (-hl, -hw))
    return np.array([(cx + c * u - s * v, cy + s * u + c * v) for u, v in local])


def body_center_from_pose(pose, vehicle: VehicleParams) -> np.ndarray:
    """Body centre ``(x, y, yaw)`` of a car whose rear-axle pose is ``pose``."""
    x, y, yaw = pose
    d = vehicle.center_offset
    return np.array([x + d * math.cos(yaw), y + d * math.sin(yaw), yaw])


def pose_from_body_center(center, vehicle: VehicleParams) -> np.ndarray:
    """Rear-axle pose of a car whose body centre is ``center = (x, y, yaw)``."""
    x, y, yaw = center
    d = vehicle.center_offset
    return np.array([x - d * math.cos(yaw), y - d * math.sin(yaw), wrap_angle(yaw)])


def footprint_polygon(pose, vehicle: VehicleParams, margin: float = 0.0) -> np.ndarray:
    """Body outline, shape (4, 2) [m], of the car at rear-axle ``pose``, grown by ``margin``."""
    cx, cy, yaw = body_center_from_pose(pose, vehicle)
    return rectangle_polygon(
        cx, cy, yaw, vehicle.length + 2.0 * margin, vehicle.width + 2.0 * margin
    )


def footprint_polygons(
    poses: np.ndarray, vehicle: VehicleParams, margin: float = 0.0
) -> np.ndarray:
    """Body outlines, shape (M, 4, 2), of the car at each rear-axle pose of ``poses`` (M, 3)."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    front = vehicle.wheelbase + vehicle.front_overhang + margin
    rear = -vehicle.rear_overhang - margin
    hw = vehicle.width / 2.0 + margin
    local = np.array([(front, -hw), (front, hw), (rear, hw), (rear, -hw)])
    xs = poses[:, 0:1] + c[:, None] * local[None, :, 0] - s[:, None] * local[None, :, 1]
    ys = poses[:, 1:2] + s[:, None] * local[None, :, 0] + c[:, None] * local[None, :, 1]
    return np.stack([xs, ys], axis=-1)


def transform_points_to_frame(points: np.ndarray, frame) -> np.ndarray:
    """Express world points (..., 2) in the frame ``(x, y, yaw)``."""
    pts = np.asarray(points, dtype=float)
    x, y, yaw = frame
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = pts[..., 0] - x, pts[..., 1] - y
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def transform_points_from_frame(points: np.ndarray, frame) -> np.ndarray:
    """Express points (..., 2) given in the frame ``(x, y, yaw)`` in the world."""
    pts = np.asarray(points, dtype=float)
    x, y, yaw = frame
    c, s = math.cos(yaw), math.sin(yaw)
    return np.stack(
        [x + c * pts[..., 0] - s * pts[..., 1], y + s * pts[..., 0] + c * pts[..., 1]], axis=-1
    )


def convex_polygons_intersect(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two convex polygons (touching counts as intersecting)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
        pa = a @ normals.T
        pb = b @ normals.T
        if np.any((pa.max(axis=0) < pb.min(axis=0)) | (pb.max(axis=0) < pa.min(axis=0))):
            return False
    return True


def points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd rule: which of ``points`` (M, 2) lie inside ``polygon`` (N, 2), any winding."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    poly = np.asarray(polygon, dtype=float)
    x, y = pts[:, 0:1], pts[:, 1:2]
    x1, y1 = poly[:, 0][None, :], poly[:, 1][None, :]
    x2, y2 = np.roll(poly[:, 0], -1)[None, :], np.roll(poly[:, 1], -1)[None, :]
    crosses = (y1 > y) != (y2 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
    inside = np.logical_and(crosses, x < x_at)
    return np.count_nonzero(inside, axis=1) % 2 == 1
