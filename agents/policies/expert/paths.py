"""Paths the expert draws itself, and the tests it puts the planners' paths to.

A path is rear-axle poses ``(N, 3)`` [m, m, rad] with a driving direction per pose ``(N,)``
(+1 forward, -1 reverse), as a :class:`planners.Plan` holds them.
"""

from __future__ import annotations

import math

import numpy as np

from autopark_env.geometry import wrap_angle

__all__ = [
    "last_move_length",
    "cusp_near",
    "plan_with_tail",
    "quintic_lane_change",
    "straight_line",
    "straight_between",
]


def last_move_length(plan) -> float:
    """Length [m] of a plan's last cusp-free move (the whole path without cusps)."""
    dirs = np.asarray(plan.directions)
    poses = np.asarray(plan.poses)
    if len(poses) < 2:
        return 0.0
    change = np.flatnonzero(np.diff(dirs) != 0)
    start = int(change[-1]) + 1 if len(change) else 0
    seg = poses[max(start - 1, 0) :, :2]
    return float(np.sum(np.hypot(*np.diff(seg, axis=0).T)))


def cusp_near(plan, goal: np.ndarray, radius: float, heading: float = math.radians(5.0)) -> bool:
    """Whether the plan stops to change gear within ``radius`` [m] and ``heading`` of ``goal``."""
    dirs = np.asarray(plan.directions)
    poses = np.asarray(plan.poses)
    for i in np.flatnonzero(np.diff(dirs) != 0):
        for p in poses[i : i + 2]:
            if np.hypot(*(p[:2] - goal[:2])) < radius and abs(wrap_angle(p[2] - goal[2])) < heading:
                return True
    return False


def plan_with_tail(plan, tail: np.ndarray):
    """The plan followed by ``tail`` (M, 3), driven forward, as a new :class:`planners.Plan`."""
    from planners.problem import Plan

    poses = np.concatenate([plan.poses, tail[1:]], axis=0)
    directions = np.concatenate([plan.directions, np.ones(len(tail) - 1, dtype=int)])
    return Plan(
        success=True,
        poses=poses,
        directions=directions,
        planning_time_s=plan.planning_time_s,
        reason=plan.reason,
        stats=dict(plan.stats),
    )


def quintic_lane_change(start: np.ndarray, target: np.ndarray, step: float = 0.05):
    """A forward or reverse path from ``start`` to ``target`` with a smooth lateral shift.

    Both poses are expressed in the target's frame (u along its heading): the lateral offset
    is a quintic in u with the start's offset and slope and zero slope and curvature at the
    target. Returns ``(poses (N, 3), directions (N,), max |curvature|)``, or None when the
    start is not roughly aligned with the target (more than 30 deg off) or too close along it.
    """
    tx, ty, tyaw = target
    c, s = math.cos(tyaw), math.sin(tyaw)
    dx, dy = start[0] - tx, start[1] - ty
    u0, v0 = c * dx + s * dy, -s * dx + c * dy
    dyaw = wrap_angle(start[2] - tyaw)
    if abs(dyaw) > math.radians(30.0) or abs(u0) < 0.3:
        return None
    direction = 1 if u0 < 0 else -1
    length = abs(u0)
    m0 = math.tan(dyaw)  # dv/du at the start
    # v(t) on t in [0, 1] with u = u0 * (1 - t): dv/dt = -u0 dv/du.
    a0, a1, a2 = v0, -u0 * m0, 0.0
    # Boundary at t = 1: v = 0, dv/dt = 0, d2v/dt2 = 0.
    mat = np.array([[1, 1, 1], [3, 4, 5], [6, 12, 20]], dtype=float)
    rhs = np.array([-(a0 + a1 + a2), -(a1 + 2 * a2), -2 * a2])
    a3, a4, a5 = np.linalg.solve(mat, rhs)
    n = max(2, int(math.ceil(length / step)) + 1)
    t = np.linspace(0.0, 1.0, n)
    v = a0 + a1 * t + a2 * t**2 + a3 * t**3 + a4 * t**4 + a5 * t**5
    dv = a1 + 2 * a2 * t + 3 * a3 * t**2 + 4 * a4 * t**3 + 5 * a5 * t**4
    d2v = 2 * a2 + 6 * a3 * t + 12 * a4 * t**2 + 20 * a5 * t**3
    u = u0 * (1.0 - t)
    du = -u0
    slope = dv / du  # dv/du
    curv = (d2v / du**2) / (1.0 + slope**2) ** 1.5
    yaw_local = np.arctan(slope)
    xs = tx + c * u - s * v
    ys = ty + s * u + c * v
    poses = np.column_stack([xs, ys, wrap_angle(tyaw + yaw_local)])
    poses[0] = start
    poses[-1] = target
    return poses, np.full(n, direction, dtype=int), float(np.max(np.abs(curv)))


def straight_line(pose: np.ndarray, distance: float, direction: int, step: float = 0.05):
    """Poses (N, 3) of a straight drive of ``distance`` [m] from ``pose``, forward
    (``direction`` +1) or in reverse (-1), about every ``step`` [m]."""
    n = int(math.ceil(distance / step)) + 1
    s = np.linspace(0.0, distance, n) * direction
    return np.column_stack(
        [
            pose[0] + s * math.cos(pose[2]),
            pose[1] + s * math.sin(pose[2]),
            np.full(n, pose[2]),
        ]
    )


def straight_between(start: np.ndarray, end: np.ndarray, step: float = 0.05) -> np.ndarray:
    """Poses (N, 3) on the straight from ``start`` to ``end``, about every ``step`` [m],
    all with the heading of ``end``."""
    length = float(np.hypot(*(end[:2] - start[:2])))
    n = int(math.ceil(length / step)) + 1
    t = np.linspace(0.0, 1.0, n)[:, None]
    poses = start[None, :] + t * (end - start)[None, :]
    poses[:, 2] = end[2]
    return poses
