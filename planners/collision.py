"""Exact, fast collision checking of the car's rectangular footprint against polygons.

The hot path of every planner. A pose collides when the body rectangle (closed, grown by
``margin``) shares at least one point with an obstacle polygon (closed, any winding, convex
or not), or when a body corner leaves the bounds. The test is exact, up to a 1e-9 m
safety inflation that makes round-off err on the side of "collides":

* the rectangle meets a polygon iff some polygon edge meets the rectangle, or the
  rectangle lies wholly inside the polygon. The first case is a segment-vs-box clip
  (Liang-Barsky) done in the car's frame, where the box is axis-aligned; it also covers
  a polygon wholly inside the rectangle, since its edges then lie inside the box. In the
  second case no edge meets the box, so one body point (the rear-axle centre) decides,
  by the even-odd rule.
* a per-obstacle bounding box prefilter skips the polygons far from the pose.

Compiled with numba (``cache=True``, so the first import of a fresh checkout pays a few
seconds once).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from autopark_env.vehicle_params import VehicleParams

__all__ = ["CollisionChecker", "pose_on_arc"]

_EPS = 1e-9
"""Safety inflation [m]: round-off may call a pose that just touches 'collides', never 'free'."""


@njit(cache=True)
def _segment_meets_box(u0, v0, u1, v1, umin, umax, vmin, vmax):
    """Liang-Barsky: does the closed segment (u0, v0)-(u1, v1) meet the closed box?"""
    du = u1 - u0
    dv = v1 - v0
    t0 = 0.0
    t1 = 1.0
    # Four half-planes: -du*t <= u0-umin, du*t <= umax-u0, same for v.
    for k in range(4):
        if k == 0:
            p = -du
            q = u0 - umin
        elif k == 1:
            p = du
            q = umax - u0
        elif k == 2:
            p = -dv
            q = v0 - vmin
        else:
            p = dv
            q = vmax - v0
        if p == 0.0:
            if q < 0.0:
                return False
        else:
            r = q / p
            if p < 0.0:
                if r > t1:
                    return False
                if r > t0:
                    t0 = r
            else:
                if r < t0:
                    return False
                if r < t1:
                    t1 = r
    return True


@njit(cache=True)
def _point_in_polygon(px, py, verts, start, stop):
    """Even-odd rule for the polygon whose vertices are ``verts[start:stop]``."""
    inside = False
    j = stop - 1
    for i in range(start, stop):
        xi = verts[i, 0]
        yi = verts[i, 1]
        xj = verts[j, 0]
        yj = verts[j, 1]
        if (yi > py) != (yj > py):
            x_at = xi + (py - yi) * (xj - xi) / (yj - yi)
            if px < x_at:
                inside = not inside
        j = i
    return inside


@njit(cache=True)
def _pose_collides(x, y, yaw, front, rear, hw, verts, starts, bboxes, bounds, use_bounds):
    """One pose; see :meth:`CollisionChecker.poses_collide` for the geometry."""
    c = np.cos(yaw)
    s = np.sin(yaw)
    # Body corners in the world, for the bounds test and the bounding-box prefilter.
    xmin = np.inf
    xmax = -np.inf
    ymin = np.inf
    ymax = -np.inf
    for k in range(4):
        u = front if k < 2 else rear
        v = hw if (k == 1 or k == 2) else -hw
        cx = x + c * u - s * v
        cy = y + s * u + c * v
        xmin = min(xmin, cx)
        xmax = max(xmax, cx)
        ymin = min(ymin, cy)
        ymax = max(ymax, cy)
    if use_bounds:
        if xmin < bounds[0] or xmax > bounds[1] or ymin < bounds[2] or ymax > bounds[3]:
            return True
    for k in range(starts.shape[0] - 1):
        if (
            bboxes[k, 0] > xmax + _EPS
            or bboxes[k, 1] < xmin - _EPS
            or bboxes[k, 2] > ymax + _EPS
            or bboxes[k, 3] < ymin - _EPS
        ):
            continue
        a = starts[k]
        b = starts[k + 1]
        # Obstacle edges in the car frame, where the body is the box [rear, front] x [-hw, hw].
        dx = verts[b - 1, 0] - x
        dy = verts[b - 1, 1] - y
        pu = c * dx + s * dy
        pv = -s * dx + c * dy
        for i in range(a, b):
            dx = verts[i, 0] - x
            dy = verts[i, 1] - y
            qu = c * dx + s * dy
            qv = -s * dx + c * dy
            if _segment_meets_box(pu, pv, qu, qv, rear, front, -hw, hw):
                return True
            pu = qu
            pv = qv
        # No edge meets the body: it is either wholly inside this polygon or outside it.
        if _point_in_polygon(x, y, verts, a, b):
            return True
    return False


@njit(cache=True)
def _poses_collide(poses, front, rear, hw, verts, starts, bboxes, bounds, use_bounds, out):
    for m in range(poses.shape[0]):
        out[m] = _pose_collides(
            poses[m, 0], poses[m, 1], poses[m, 2], front, rear, hw,
            verts, starts, bboxes, bounds, use_bounds,
        )  # fmt: skip


@njit(cache=True)
def _first_collision(poses, front, rear, hw, verts, starts, bboxes, bounds, use_bounds):
    for m in range(poses.shape[0]):
        if _pose_collides(
            poses[m, 0], poses[m, 1], poses[m, 2], front, rear, hw,
            verts, starts, bboxes, bounds, use_bounds,
        ):  # fmt: skip
            return m
    return -1


@njit(cache=True)
def _first_collisions(poses, front, rear, hw, verts, starts, bboxes, bounds, use_bounds, out):
    """For each row k of ``poses`` (K, n, 3): the first colliding index, or -1; returns checks."""
    checks = 0
    for k in range(poses.shape[0]):
        out[k] = -1
        for m in range(poses.shape[1]):
            checks += 1
            if _pose_collides(
                poses[k, m, 0], poses[k, m, 1], poses[k, m, 2], front, rear, hw,
                verts, starts, bboxes, bounds, use_bounds,
            ):  # fmt: skip
                out[k] = m
                break
    return checks


@njit(cache=True)
def pose_on_arc(x, y, yaw, kappa, d):
    """Pose after signed arc length ``d`` [m] at curvature ``kappa`` [1/m] from (x, y, yaw)."""
    if abs(kappa) < 1e-12:
        return x + d * np.cos(yaw), y + d * np.sin(yaw), yaw
    q = yaw + kappa * d
    return (
        x + (np.sin(q) - np.sin(yaw)) / kappa,
        y - (np.cos(q) - np.cos(yaw)) / kappa,
        q,
    )


@njit(cache=True)
def _arcs_free_length(
    x, y, yaw, kappas, gears, length, ds, tol,
    front, rear, hw, verts, starts, bboxes, bounds, use_bounds, out,
):  # fmt: skip
    """Per arc: the free length up to the first contact (bisected to ``tol``), or ``length``."""
    checks = 0
    n = max(1, int(np.ceil(length / ds - 1e-9)))
    step = length / n
    for k in range(kappas.shape[0]):
        out[k] = length
        for j in range(1, n + 1):
            px, py, pyaw = pose_on_arc(x, y, yaw, kappas[k], gears[k] * j * step)
            checks += 1
            if _pose_collides(
                px, py, pyaw, front, rear, hw, verts, starts, bboxes, bounds, use_bounds
            ):
                lo = (j - 1) * step
                hi = j * step
                while hi - lo > tol:
                    mid = 0.5 * (lo + hi)
                    px, py, pyaw = pose_on_arc(x, y, yaw, kappas[k], gears[k] * mid)
                    checks += 1
                    if _pose_collides(
                        px, py, pyaw, front, rear, hw, verts, starts, bboxes, bounds, use_bounds
                    ):
                        hi = mid
                    else:
                        lo = mid
                out[k] = lo
                break
    return checks


@njit(cache=True)
def _segments_first_collision(
    x, y, yaw, kappas, lengths, ds,
    front, rear, hw, verts, starts, bboxes, bounds, use_bounds,
):  # fmt: skip
    """Walk arcs/straights (signed lengths) in steps <= ds; arc length of the first hit or -1."""
    travelled = 0.0
    checks = 0
    for i in range(kappas.shape[0]):
        d = lengths[i]
        if abs(d) < 1e-12:
            continue
        n = max(1, int(np.ceil(abs(d) / ds - 1e-9)))
        for j in range(1, n + 1):
            px, py, pyaw = pose_on_arc(x, y, yaw, kappas[i], d * j / n)
            checks += 1
            if _pose_collides(
                px, py, pyaw, front, rear, hw, verts, starts, bboxes, bounds, use_bounds
            ):
                return travelled + abs(d) * j / n, checks
        x, y, yaw = pose_on_arc(x, y, yaw, kappas[i], d)
        travelled += abs(d)
    return -1.0, checks


@njit(cache=True)
def _discs_collide(centers, radius, verts, starts, bboxes, out):
    """Discs (closed) of one radius vs the polygons: centre inside, or an edge within reach."""
    r2 = radius * radius
    for m in range(centers.shape[0]):
        px = centers[m, 0]
        py = centers[m, 1]
        hit = False
        for k in range(starts.shape[0] - 1):
            if (
                bboxes[k, 0] > px + radius + _EPS
                or bboxes[k, 1] < px - radius - _EPS
                or bboxes[k, 2] > py + radius + _EPS
                or bboxes[k, 3] < py - radius - _EPS
            ):
                continue
            a = starts[k]
            b = starts[k + 1]
            j = b - 1
            for i in range(a, b):
                ax = verts[j, 0]
                ay = verts[j, 1]
                ex = verts[i, 0] - ax
                ey = verts[i, 1] - ay
                e2 = ex * ex + ey * ey
                t = 0.0
                if e2 > 0.0:
                    t = ((px - ax) * ex + (py - ay) * ey) / e2
                    t = min(1.0, max(0.0, t))
                qx = ax + t * ex - px
                qy = ay + t * ey - py
                if qx * qx + qy * qy <= r2 + _EPS:
                    hit = True
                    break
                j = i
            if hit or _point_in_polygon(px, py, verts, a, b):
                hit = True
                break
        out[m] = hit


class CollisionChecker:
    """Exact footprint-vs-polygons collision test for a car among fixed obstacles.

    Parameters
    ----------
    obstacles : sequence of array, shape (n_i >= 3, 2) [m]
        Obstacle polygons, either winding, convex or not (touching counts as collision).
    vehicle : VehicleParams
        Body geometry; the pose reference point is the rear-axle centre.
    bounds : (x_min, x_max, y_min, y_max) or None
        Area every body corner must stay inside [m]; None: unbounded.
    margin : float
        Growth of the body rectangle on every side [m], >= 0.

    Attributes
    ----------
    checks : int
        Number of poses tested so far (a planner's cost counter; reset it by assignment).
    """

    def __init__(
        self,
        obstacles: Sequence[np.ndarray],
        vehicle: VehicleParams,
        bounds: tuple[float, float, float, float] | None = None,
        margin: float = 0.0,
    ) -> None:
        if not isinstance(vehicle, VehicleParams):
            raise ValueError(f"vehicle must be a VehicleParams, got {type(vehicle).__name__}")
        margin = float(margin)
        if not np.isfinite(margin) or margin < 0.0:
            raise ValueError(f"margin must be a finite number >= 0, got {margin}")
        polys = []
        for i, poly in enumerate(obstacles):
            arr = np.asarray(poly, dtype=float)
            if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 3:
                raise ValueError(f"obstacles[{i}] must have shape (N >= 3, 2), got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"obstacles[{i}] has non-finite vertices")
            polys.append(arr)
        if bounds is not None:
            b = np.asarray(bounds, dtype=float)
            if b.shape != (4,) or not np.all(np.isfinite(b)) or b[0] >= b[1] or b[2] >= b[3]:
                raise ValueError(
                    f"bounds must be (x_min, x_max, y_min, y_max) with min < max, got {bounds!r}"
                )
            self.bounds: tuple[float, float, float, float] | None = tuple(float(v) for v in b)
        else:
            self.bounds = None
        self.vehicle = vehicle
        self.margin = margin
        self.obstacles: tuple[np.ndarray, ...] = tuple(p.copy() for p in polys)
        # Flattened polygons for the compiled kernels: vertices of obstacle k are
        # verts[starts[k]:starts[k+1]]; bboxes[k] = (x_min, x_max, y_min, y_max).
        counts = np.array([len(p) for p in polys], dtype=np.int64)
        self._starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self._verts = np.concatenate(polys, axis=0) if polys else np.zeros((0, 2))
        self._bboxes = np.array(
            [(p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max()) for p in polys]
        ).reshape(-1, 4)
        self._bounds_arr = np.array(
            self.bounds if self.bounds is not None else (0.0, 0.0, 0.0, 0.0)
        )
        self._use_bounds = self.bounds is not None
        self._front = vehicle.wheelbase + vehicle.front_overhang + margin + _EPS
        self._rear = -vehicle.rear_overhang - margin - _EPS
        self._hw = vehicle.width / 2.0 + margin + _EPS
        self.checks = 0

    @classmethod
    def from_problem(cls, problem, margin: float = 0.0) -> CollisionChecker:
        """A checker for a :class:`planners.PlanningProblem` (its obstacles, car and bounds)."""
        return cls(problem.obstacles, problem.vehicle, problem.bounds, margin)

    @staticmethod
    def _as_poses(poses) -> np.ndarray:
        arr = np.ascontiguousarray(np.asarray(poses, dtype=float))
        if arr.ndim == 1 and arr.shape[0] == 3:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise ValueError(f"poses must have shape (M, 3) as (x, y, yaw), got {arr.shape}")
        return arr

    def poses_collide(self, poses) -> np.ndarray:
        """Which of the rear-axle ``poses`` (M, 3) collide or leave the bounds: bool (M,)."""
        arr = self._as_poses(poses)
        out = np.zeros(arr.shape[0], dtype=np.bool_)
        _poses_collide(
            arr, self._front, self._rear, self._hw, self._verts, self._starts,
            self._bboxes, self._bounds_arr, self._use_bounds, out,
        )  # fmt: skip
        self.checks += arr.shape[0]
        return out

    def collides(self, pose) -> bool:
        """Whether the car at one rear-axle ``pose`` (3,) collides or leaves the bounds."""
        return self.first_collision(pose) >= 0

    def first_collision(self, poses) -> int:
        """Index of the first colliding pose of ``poses`` (M, 3), or -1 if all are free.

        Stops at the first hit, so ``checks`` grows only by the poses actually tested.
        """
        arr = self._as_poses(poses)
        idx = int(
            _first_collision(
                arr, self._front, self._rear, self._hw, self._verts, self._starts,
                self._bboxes, self._bounds_arr, self._use_bounds,
            )
        )  # fmt: skip
        self.checks += arr.shape[0] if idx < 0 else idx + 1
        return idx

    def first_collisions(self, paths) -> np.ndarray:
        """First colliding index along each of ``paths`` (K, n, 3), or -1 where free: int (K,).

        Each path stops at its first hit (``checks`` counts the poses actually tested); a
        planner uses it to test all motion primitives of a node in one call.
        """
        arr = np.ascontiguousarray(np.asarray(paths, dtype=float))
        if arr.ndim != 3 or arr.shape[2] != 3:
            raise ValueError(f"paths must have shape (K, n, 3), got {arr.shape}")
        out = np.empty(arr.shape[0], dtype=np.int64)
        self.checks += int(
            _first_collisions(
                arr, self._front, self._rear, self._hw, self._verts, self._starts,
                self._bboxes, self._bounds_arr, self._use_bounds, out,
            )
        )  # fmt: skip
        return out

    def arcs_free_length(
        self, pose, curvatures, gears, length: float, step: float, tol: float = 1e-3
    ) -> np.ndarray:
        """How far the car can drive along each arc from ``pose`` before its first contact.

        Arc ``k`` has curvature ``curvatures[k]`` [1/m] and gear ``gears[k]`` (+1 / -1);
        it is sampled every ``step`` [m] (evenly, at most ``step``) up to ``length`` [m].
        Returns (K,) lengths [m]: ``length`` where every sample is free, else the arc
        length of the last free point before the first colliding sample, found by
        bisection to ``tol`` [m]. Every sample before that point and the point itself
        were checked free.
        """
        kap = np.ascontiguousarray(np.asarray(curvatures, dtype=float).ravel())
        gr = np.ascontiguousarray(np.asarray(gears, dtype=float).ravel())
        if kap.shape != gr.shape:
            raise ValueError(f"curvatures {kap.shape} and gears {gr.shape} must match")
        if not (length > 0 and step > 0 and tol > 0):
            raise ValueError(f"length, step and tol must be > 0, got {length}, {step}, {tol}")
        out = np.empty(kap.shape[0])
        x, y, yaw = (float(v) for v in pose)
        self.checks += int(
            _arcs_free_length(
                x, y, yaw, kap, gr, float(length), float(step), float(tol),
                self._front, self._rear, self._hw, self._verts, self._starts,
                self._bboxes, self._bounds_arr, self._use_bounds, out,
            )
        )  # fmt: skip
        return out

    def segments_first_collision(self, pose, curvatures, lengths, step: float) -> float:
        """Drive arcs/straights from ``pose``: arc length [m] of the first colliding sample, or -1.

        Segment ``i`` has curvature ``curvatures[i]`` [1/m] (0: straight) and signed
        length ``lengths[i]`` [m] (negative: reverse); each is sampled evenly at most
        ``step`` apart, its end included. Used to test Reeds-Shepp / Dubins steering
        without building the pose array.
        """
        kap = np.ascontiguousarray(np.asarray(curvatures, dtype=float).ravel())
        lens = np.ascontiguousarray(np.asarray(lengths, dtype=float).ravel())
        if kap.shape != lens.shape:
            raise ValueError(f"curvatures {kap.shape} and lengths {lens.shape} must match")
        if not step > 0:
            raise ValueError(f"step must be > 0, got {step}")
        x, y, yaw = (float(v) for v in pose)
        hit, checks = _segments_first_collision(
            x, y, yaw, kap, lens, float(step), self._front, self._rear, self._hw,
            self._verts, self._starts, self._bboxes, self._bounds_arr, self._use_bounds,
        )  # fmt: skip
        self.checks += int(checks)
        return float(hit)

    def path_collides(self, poses) -> bool:
        """Whether any pose of the path ``poses`` (M, 3) collides (stops at the first hit)."""
        return self.first_collision(poses) >= 0

    def discs_collide(self, centers, radius: float) -> np.ndarray:
        """Which closed discs of ``radius`` [m] at ``centers`` (M, 2) touch an obstacle: bool (M,).

        Bounds are ignored; used for grid heuristics, not counted in ``checks``.
        """
        pts = np.ascontiguousarray(np.asarray(centers, dtype=float).reshape(-1, 2))
        if not np.isfinite(radius) or radius < 0:
            raise ValueError(f"radius must be a finite number >= 0, got {radius}")
        out = np.zeros(pts.shape[0], dtype=np.bool_)
        _discs_collide(pts, float(radius), self._verts, self._starts, self._bboxes, out)
        return out
