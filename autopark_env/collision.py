"""The env's collision check: the ego footprint against every obstacle of the scene.

Exact for convex polygons, by the separating-axis theorem: two convex polygons are
disjoint iff their projections are disjoint on one of the edge normals of either. Touching
counts as a collision. The generated scenes' outlines are convex (car and box outlines, the
regular polygons that contain poles and trunks); a non-convex outline (a TPCAP case's
obstacle) is cut into triangles by ear clipping (:func:`convex_pieces`), whose union is the
polygon, so the test stays exact.

Made for the hot path (checked every simulation step):
- per episode, every obstacle is padded to the same vertex count, and its edge normals
  and its own projection intervals on them are precomputed, so a check projects only the
  ego's four corners on them;
- long boxes (kerb, walls) are cut into convex pieces of at most ``max_piece_length``
  (their union is the box: still exact) so that the bounding-circle prefilter stays tight;
- a bounding-circle prefilter keeps only the nearby obstacles, and the SAT runs on them,
  in a numba-compiled loop (:meth:`CollisionChecker.collides_numpy` is the same test
  vectorised with numpy; profiling showed numpy's per-call overhead dominating: about
  30 us a check against 1 us compiled).

No tunnelling: between two simulation steps the rear axle moves at most
``max_speed / simulation_frequency`` (0.15 m by default) along the heading, far less than
the car's length, and turns by at most that over ``min_turning_radius`` (0.044 rad). The
two footprints then cover the swept area except for slivers at the corners whose width is
the arc's sagitta, ``r (1 - cos(dyaw / 2))`` with r ~ 5.5 m: about 1.3 mm, far thinner than
the thinnest obstacle (a pole, >= 0.12 m across). The TPCAP car at its 2.5 m/s limit moves
0.125 m a step, and the public cases' obstacles are decimetres to metres across.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from autopark_env.scene import Scene
from autopark_env.vehicle_params import VehicleParams

__all__ = [
    "CollisionChecker",
    "split_long_rectangle",
    "convex_pieces",
    "CONTACT_OBSTACLE",
    "CONTACT_BOUNDS",
]

CONTACT_OBSTACLE = 1
""":meth:`CollisionChecker.check`: the footprint touches an obstacle."""
CONTACT_BOUNDS = 2
""":meth:`CollisionChecker.check`: the footprint leaves the drivable bounds."""


def split_long_rectangle(polygon: np.ndarray, max_piece_length: float) -> list[np.ndarray]:
    """Cut a rectangle (4, 2) along its long side into pieces no longer than the limit.

    Returns the rectangle itself when it is short enough, or if it is not a rectangle.
    """
    poly = np.asarray(polygon, dtype=float)
    if poly.shape != (4, 2):
        return [poly]
    e0, e1 = poly[1] - poly[0], poly[2] - poly[1]
    if abs(float(e0 @ e1)) > 1e-6 * (float(e0 @ e0) + float(e1 @ e1)):
        return [poly]  # not a rectangle
    # Reorder so that edge p0 -> p1 is a long side.
    if float(e0 @ e0) < float(e1 @ e1):
        poly = np.roll(poly, -1, axis=0)
    p0, p1, p2, p3 = poly
    length = float(np.linalg.norm(p1 - p0))
    n = max(1, math.ceil(length / max_piece_length))
    if n == 1:
        return [poly]
    t = np.linspace(0.0, 1.0, n + 1)
    bottom = p0[None, :] + t[:, None] * (p1 - p0)[None, :]
    top = p3[None, :] + t[:, None] * (p2 - p3)[None, :]
    return [np.array([bottom[i], bottom[i + 1], top[i + 1], top[i]]) for i in range(n)]


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """z of (a - o) x (b - o): > 0 when o -> a -> b turns left."""
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def convex_pieces(polygon: np.ndarray) -> list[np.ndarray]:
    """Convex polygons whose union is ``polygon`` (n, 2), a simple polygon of either winding.

    A convex polygon is returned as it is; a non-convex one as triangles, by ear clipping
    (Meisters 1975: every simple polygon of more than three vertices has an ear, a vertex
    whose triangle with its two neighbours lies inside the polygon; clip it and repeat).
    Collinear vertices are dropped first: they carry no area.
    """
    poly = np.asarray(polygon, dtype=float)
    n = len(poly)
    turns = [_cross(poly[i - 1], poly[i], poly[(i + 1) % n]) for i in range(n)]
    scale = float(np.ptp(poly, axis=0).max()) ** 2
    tol = 1e-12 * scale
    if all(t >= -tol for t in turns) or all(t <= tol for t in turns):
        return [poly]
    # Counter-clockwise, collinear vertices dropped.
    area2 = float(
        np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    )
    ring = [poly[i] for i in (range(n) if area2 > 0 else range(n - 1, -1, -1))]
    ring = [
        p
        for i, p in enumerate(ring)
        if abs(_cross(ring[i - 1], p, ring[(i + 1) % len(ring)])) > tol
    ]
    triangles = []
    while len(ring) > 3:
        m = len(ring)
        for i in range(m):
            a, b, c = ring[i - 1], ring[i], ring[(i + 1) % m]
            if _cross(a, b, c) <= tol:
                continue  # reflex (or flat): not an ear
            others = (ring[j] for j in range(m) if j not in (i - 1 if i else m - 1, i, (i + 1) % m))
            if any(
                _cross(a, b, p) >= -tol and _cross(b, c, p) >= -tol and _cross(c, a, p) >= -tol
                for p in others
            ):
                continue  # another vertex inside or on the triangle: not an ear
            triangles.append(np.array([a, b, c]))
            del ring[i]
            break
        else:  # pragma: no cover - a simple polygon always has an ear
            raise ValueError("convex_pieces: no ear found; is the polygon simple?")
    triangles.append(np.array(ring))
    return triangles


@numba.njit(cache=True, nogil=True)
def _collides_kernel(
    x,
    y,
    yaw,
    front,
    rear,
    half_width,
    center_offset,
    cx,
    cy,
    reach2,
    verts,
    nverts,
    normals,
    own_min,
    own_max,
):  # pragma: no cover (compiled)
    """Bounding-circle prefilter, then SAT on each nearby piece; plain loops, no allocation."""
    c, s = math.cos(yaw), math.sin(yaw)
    ex, ey = x + center_offset * c, y + center_offset * s
    # Ego corners (front-right, front-left, rear-left, rear-right).
    kx = (
        x + c * front + s * half_width,
        x + c * front - s * half_width,
        x + c * rear - s * half_width,
        x + c * rear + s * half_width,
    )
    ky = (
        y + s * front - c * half_width,
        y + s * front + c * half_width,
        y + s * rear + c * half_width,
        y + s * rear - c * half_width,
    )
    a0 = x * c + y * s
    b0 = y * c - x * s
    for i in range(cx.shape[0]):
        dx, dy = cx[i] - ex, cy[i] - ey
        if dx * dx + dy * dy > reach2[i]:
            continue
        n = nverts[i]
        # Ego axes: heading and its left normal, with the ego's own intervals analytic.
        amin, amax, bmin, bmax = 1e300, -1e300, 1e300, -1e300
        for j in range(n):
            px, py = verts[i, j, 0], verts[i, j, 1]
            a = px * c + py * s
            b = py * c - px * s
            amin, amax = min(amin, a), max(amax, a)
            bmin, bmax = min(bmin, b), max(bmax, b)
        if amax < a0 + rear or amin > a0 + front:
            continue
        if bmax < b0 - half_width or bmin > b0 + half_width:
            continue
        separated = False
        for j in range(n):
            nx, ny = normals[i, j, 0], normals[i, j, 1]
            pmin, pmax = 1e300, -1e300
            for k in range(4):
                p = nx * kx[k] + ny * ky[k]
                pmin, pmax = min(pmin, p), max(pmax, p)
            if pmax < own_min[i, j] or pmin > own_max[i, j]:
                separated = True
                break
        if not separated:
            return True
    return False


# fmt: off
@numba.njit(cache=True, nogil=True)
def _check_kernel(x, y, yaw, front, rear, half_width, half_length, center_offset, bounds,
                  cx, cy, reach2, verts, nverts, normals, own_min, own_max):  # pragma: no cover
    """0: free, 1: touches an obstacle, 2: leaves the bounds (obstacles are tested first)."""
    if _collides_kernel(x, y, yaw, front, rear, half_width, center_offset, cx, cy, reach2,
                        verts, nverts, normals, own_min, own_max):
        return 1
    c, s = math.cos(yaw), math.sin(yaw)
    ex, ey = x + center_offset * c, y + center_offset * s
    # Half extents of the footprint's axis-aligned bounding box (exact for a rectangle).
    hx = abs(c) * half_length + abs(s) * half_width
    hy = abs(s) * half_length + abs(c) * half_width
    if ex - hx < bounds[0] or ex + hx > bounds[1] or ey - hy < bounds[2] or ey + hy > bounds[3]:
        return 2
    return 0
# fmt: on


class CollisionChecker:
    """Footprint-vs-scene collision and bounds test for one episode's scene.

    Parameters
    ----------
    scene : Scene
        Obstacles are ``scene.obstacle_polygons()`` (cars, kerbs, walls, trunks, poles,
        polygon obstacles; non-convex ones cut by :func:`convex_pieces`).
    vehicle : VehicleParams
        The ego car (its footprint spans ``[-rear_overhang, wheelbase + front_overhang]``
        along the heading, ``+-width / 2`` across it, from the rear axle).
    max_piece_length : float
        Long boxes are cut into pieces of at most this length [m] for the prefilter.
    """

    def __init__(self, scene: Scene, vehicle: VehicleParams, max_piece_length: float = 4.0):
        pieces: list[np.ndarray] = []
        for poly in scene.obstacle_polygons():
            for piece in convex_pieces(poly):
                pieces.extend(split_long_rectangle(piece, max_piece_length))
        self.polygons = pieces
        """Obstacle pieces checked, each (n_i, 2) [m]."""
        self.vehicle = vehicle
        self._front = vehicle.wheelbase + vehicle.front_overhang
        self._rear = -vehicle.rear_overhang
        self._half_width = vehicle.width / 2.0
        self._center_offset = vehicle.center_offset
        self._half_length = vehicle.length / 2.0
        self._ego_radius = math.hypot(vehicle.length / 2.0, vehicle.width / 2.0)
        self.bounds = tuple(float(b) for b in scene.bounds)
        self._bounds_array = np.array(self.bounds)

        m = len(pieces)
        n_max = max((len(p) for p in pieces), default=3)
        verts = np.zeros((m, n_max, 2))
        normals = np.zeros((m, n_max, 2))
        for i, poly in enumerate(pieces):
            n = len(poly)
            # Pad by repeating the last vertex: the padded edges have zero normals, whose
            # projections (all 0) never separate anything, so the test stays exact.
            verts[i, :n] = poly
            verts[i, n:] = poly[-1]
            edges = np.roll(poly, -1, axis=0) - poly
            normals[i, :n, 0] = -edges[:, 1]
            normals[i, :n, 1] = edges[:, 0]
        self._verts = verts
        self._nverts = np.array([len(p) for p in pieces], dtype=np.int64)
        self._normals = normals
        proj = np.einsum("mnk,mjk->mnj", normals, verts)  # (m, axes, vertices)
        self._own_min = proj.min(axis=2)
        self._own_max = proj.max(axis=2)
        centers = (verts.max(axis=1) + verts.min(axis=1)) / 2.0 if m else np.zeros((0, 2))
        self._cx = centers[:, 0].copy()
        self._cy = centers[:, 1].copy()
        radii = (
            np.linalg.norm(verts - centers[:, None, :], axis=2).max(axis=1) if m else centers[:, 0]
        )
        self._reach2 = (radii + self._ego_radius) ** 2

    def corners(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Footprint corners, shape (4, 2) [m], of the car at rear-axle pose (x, y, yaw)."""
        c, s = math.cos(yaw), math.sin(yaw)
        f, r, w = self._front, self._rear, self._half_width
        return np.array(
            [
                (x + c * f + s * w, y + s * f - c * w),
                (x + c * f - s * w, y + s * f + c * w),
                (x + c * r - s * w, y + s * r + c * w),
                (x + c * r + s * w, y + s * r - c * w),
            ]
        )

    def nearby(self, x: float, y: float, yaw: float) -> np.ndarray:
        """Indices of the pieces whose bounding circle meets the ego's."""
        d = self._center_offset
        ex, ey = x + d * math.cos(yaw), y + d * math.sin(yaw)
        dx = self._cx - ex
        dy = self._cy - ey
        return np.flatnonzero(dx * dx + dy * dy <= self._reach2)

    def check(self, x: float, y: float, yaw: float) -> int:
        """0 if free, else :data:`CONTACT_OBSTACLE` or :data:`CONTACT_BOUNDS` (one compiled call)."""
        return _check_kernel(
            float(x), float(y), float(yaw), self._front, self._rear, self._half_width,
            self._half_length, self._center_offset, self._bounds_array, self._cx, self._cy,
            self._reach2, self._verts, self._nverts, self._normals, self._own_min,
            self._own_max,
        )  # fmt: skip

    def collides(self, x: float, y: float, yaw: float) -> bool:
        """Whether the footprint at rear-axle pose (x, y, yaw) touches an obstacle."""
        return _collides_kernel(
            float(x),
            float(y),
            float(yaw),
            self._front,
            self._rear,
            self._half_width,
            self._center_offset,
            self._cx,
            self._cy,
            self._reach2,
            self._verts,
            self._nverts,
            self._normals,
            self._own_min,
            self._own_max,
        )

    def collides_numpy(self, x: float, y: float, yaw: float) -> bool:
        """The same test vectorised with numpy (the reference of the compiled kernel)."""
        idx = self.nearby(x, y, yaw)
        if idx.size == 0:
            return False
        c, s = math.cos(yaw), math.sin(yaw)
        corners = self.corners(x, y, yaw)
        verts = self._verts[idx]
        # Ego axes: its heading and its left normal; the ego's own intervals are analytic.
        along = verts[..., 0] * c + verts[..., 1] * s
        across = verts[..., 1] * c - verts[..., 0] * s
        a0 = x * c + y * s
        b0 = y * c - x * s
        sep = (along.max(axis=1) < a0 + self._rear) | (along.min(axis=1) > a0 + self._front)
        sep |= (across.max(axis=1) < b0 - self._half_width) | (
            across.min(axis=1) > b0 + self._half_width
        )
        if sep.all():
            return False
        keep = ~sep
        idx = idx[keep]
        # Obstacle axes: project the ego's corners on each obstacle's edge normals.
        proj = self._normals[idx] @ corners.T  # (k, axes, 4)
        sep2 = (proj.max(axis=2) < self._own_min[idx]) | (proj.min(axis=2) > self._own_max[idx])
        return bool((~sep2.any(axis=1)).any())

    def out_of_bounds(self, x: float, y: float, yaw: float) -> bool:
        """Whether any footprint corner leaves the drivable ``scene.bounds``."""
        c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
        d = self._center_offset
        ex, ey = x + d * math.cos(yaw), y + d * math.sin(yaw)
        # Half extents of the footprint's axis-aligned bounding box (exact for a rectangle).
        hx = c * self._half_length + s * self._half_width
        hy = s * self._half_length + c * self._half_width
        x_min, x_max, y_min, y_max = self.bounds
        return ex - hx < x_min or ex + hx > x_max or ey - hy < y_min or ey + hy > y_max
