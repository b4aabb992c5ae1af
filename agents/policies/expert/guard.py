"""Stopping for what stands in the car's way: the desired speed limited by the free distance.

Every new scan, the obstacle returns (height band of the map's obstacle layer) are taken
to the world frame through the filtered pose (:func:`note_scan`). Before the pedals act
(:func:`limit`), the car's footprint is swept along where it is about to drive: the lane
ahead while searching, the path being tracked otherwise (its current move, in its gear),
grown by ``guard_margin`` on each side (searching: along the arc the wheels are turned to). The first return inside it is at the free distance
``d`` along the way; the desired speed is then at most ``sqrt(2 a (d - standoff))`` (``a``:
``guard_deceleration``), and zero inside ``guard_standoff``. The paper's fuzzy brake (Table
2) reads the speed difference, so a desired speed that falls with the distance makes it
brake for the obstacle, harder the closer it is; inside the standoff the full brake holds
the car.

While parking (phase 'park') the map is not updated, and the path was planned clear of
everything on it, so only returns farther than ``guard_explained`` from every obstacle cell
of the map count: what was not there when the path was planned (a pedestrian, a car
driving by). Blocked for longer than ``replan_blocked_s`` while following a path, the car
plans again from where it stands, from a map that now holds the obstacle.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from agents.policies.expert.clearance import far_from
from agents.policies.expert.episode import Episode
from autopark_env.perception.classes import OBSTACLE

__all__ = ["note_scan", "limit", "GUARDED_PHASES"]

GUARDED_PHASES = ("search", "approach", "park", "nudge")
"""Phases in which the car drives and :func:`limit` watches its way."""
_REACH = 12.0
"""Returns farther than this from the car are not looked at [m]."""
_STEP = 0.2
"""Spacing of the swept footprints along the way [m]."""


def note_scan(ep: Episode, scan: np.ndarray, sensor_pose) -> None:
    """Keep the obstacle returns of ``scan`` (the observation's rows, sensor frame) in the
    world frame, through ``sensor_pose`` (x, y, height, yaw) on the filtered pose."""
    band = ep.setup.config.guard_band
    sx, sy, sz, syaw = (float(v) for v in sensor_pose)
    rows = np.ascontiguousarray(scan)
    ep.drive.guard_points = _world_returns(
        rows, sx, sy, sz, math.cos(syaw), math.sin(syaw), band[0], band[1], _REACH, OBSTACLE
    )


@numba.njit(cache=True)
def _world_returns(rows, sx, sy, sz, c, s, lo, hi, reach, obstacle):  # pragma: no cover
    """World (x, y) of the ``obstacle``-class rows whose height above the ground lies in
    (lo, hi) and that lie within ``reach`` of the sensor: counted in one pass over the scan,
    written in a second (an output the size of the scan, cut down, cost more in page faults
    than the second pass)."""
    k = 0
    for i in range(rows.shape[0]):
        if _guarded(rows, i, sz, lo, hi, reach, obstacle):
            k += 1
    out = np.empty((k, 2))
    k = 0
    for i in range(rows.shape[0]):
        if not _guarded(rows, i, sz, lo, hi, reach, obstacle):
            continue
        px = np.float64(rows[i, 0])
        py = np.float64(rows[i, 1])
        out[k, 0] = sx + c * px - s * py
        out[k, 1] = sy + s * px + c * py
        k += 1
    return out


@numba.njit(cache=True, inline="always")
def _guarded(rows, i, sz, lo, hi, reach, obstacle):  # pragma: no cover (compiled)
    """Whether row ``i`` is an ``obstacle``-class return in the band (lo, hi) within ``reach``."""
    if rows[i, 4] != obstacle:
        return False
    h = np.float64(rows[i, 2]) + sz
    if not (lo < h < hi):
        return False
    px = np.float64(rows[i, 0])
    py = np.float64(rows[i, 1])
    return px * px + py * py < reach * reach


def _way(ep: Episode, gear: int, length: float) -> np.ndarray:
    """Rear-axle poses (k, 3) every ``_STEP`` along where the car drives next, from its
    pose: the tracked path's current move, or (searching) the arc of its steering angle."""
    pose = np.asarray(ep.pose, dtype=float)
    tracker = ep.drive.tracker
    if ep.phase != "search" and tracker is not None and tracker.segments:
        poses = tracker.segments[tracker.segment_index].poses
        i = int(np.argmin(np.hypot(poses[:, 0] - pose[0], poses[:, 1] - pose[1])))
        ahead = poses[i:]
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(ahead[:, :2], axis=0).T))])
        ahead = ahead[s <= length]
        s = s[: len(ahead)]
        picks = np.searchsorted(s, np.arange(0.0, s[-1] + 1e-9, _STEP))
        return np.vstack([pose[None, :], ahead[np.unique(picks)]])
    # Searching: the arc the wheels are turned to (the lane is straight; a car steering
    # back to it is not heading for what lies straight ahead).
    s = np.arange(0.0, length + 1e-9, _STEP) * (1 if gear >= 0 else -1)
    kappa = math.tan(ep.steer) / ep.setup.vehicle.wheelbase
    yaw = pose[2] + kappa * s
    if abs(kappa) < 1e-6:
        xs, ys = pose[0] + math.cos(pose[2]) * s, pose[1] + math.sin(pose[2]) * s
    else:
        xs = pose[0] + (np.sin(yaw) - math.sin(pose[2])) / kappa
        ys = pose[1] - (np.cos(yaw) - math.cos(pose[2])) / kappa
    return np.stack([xs, ys, yaw], axis=1)


def _reach(ep: Episode) -> tuple[float, float, float]:
    """The swept footprint ahead of and behind the rear axle and its half width [m]."""
    vehicle = ep.setup.vehicle
    front = vehicle.wheelbase + vehicle.front_overhang
    return front, vehicle.rear_overhang, vehicle.width / 2 + ep.setup.config.guard_margin


def _within_reach(ep: Episode, way: np.ndarray, points: np.ndarray, grow: float = 0.0):
    """The ``points`` inside the box around every footprint of ``way``, grown by ``grow``
    [m]: the only ones that can lie in one."""
    if len(points) == 0:
        return points
    front, rear, half = _reach(ep)
    reach = math.hypot(max(front, rear), half) + grow
    lo, hi = way[:, :2].min(axis=0) - reach, way[:, :2].max(axis=0) + reach
    pts = np.ascontiguousarray(points, dtype=float)
    return pts[_in_box(pts, lo[0], lo[1], hi[0], hi[1])]


@numba.njit(cache=True)
def _in_box(pts, x0, y0, x1, y1):  # pragma: no cover (compiled)
    out = np.empty(pts.shape[0], dtype=np.bool_)
    for i in range(pts.shape[0]):
        out[i] = x0 <= pts[i, 0] <= x1 and y0 <= pts[i, 1] <= y1
    return out


def _travelled(way: np.ndarray) -> np.ndarray:
    """Distance along ``way`` to each of its poses [m]."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(way[:, :2], axis=0).T))])


@numba.njit(cache=True)
def _first_footprint(way, pts, front, rear, half):  # pragma: no cover (compiled)
    """Per point of ``pts``, the index of the first pose of ``way`` whose footprint holds
    it; -1 where none does."""
    out = np.full(pts.shape[0], -1, dtype=np.int64)
    for w in range(way.shape[0]):
        x, y = way[w, 0], way[w, 1]
        c, s = math.cos(way[w, 2]), math.sin(way[w, 2])
        for i in range(pts.shape[0]):
            if out[i] >= 0:
                continue
            dx, dy = pts[i, 0] - x, pts[i, 1] - y
            u = c * dx + s * dy
            if u < -rear or u > front:
                continue
            if abs(-s * dx + c * dy) <= half:
                out[i] = w
    return out


def limit(ep: Episode, desired: float, gear: int) -> tuple[float, bool]:
    """The desired speed [m/s, signed] allowed by the free distance, and whether the car
    must stop where it is (inside the standoff)."""
    cfg = ep.setup.config
    points = ep.drive.guard_points
    if desired == 0.0 or ep.phase not in GUARDED_PHASES or points is None or len(points) == 0:
        ep.drive.blocked_s = 0.0
        return desired, False
    a, standoff = cfg.guard_deceleration, cfg.guard_standoff
    speed = max(abs(desired), abs(ep.speed))
    length = standoff + speed * speed / (2.0 * a) + 2.0
    way = np.ascontiguousarray(_way(ep, gear, length), dtype=float)
    points = _within_reach(ep, way, points)
    first = _first_footprint(way, points, *_reach(ep))
    held = first >= 0
    if ep.phase == "park" and held.any():
        # Only the map's cells near the way can explain a return in it.
        cells = _within_reach(ep, way, ep.map.obstacle_points(), cfg.guard_explained)
        if len(cells):
            held[held] = far_from(points[held], cells, cfg.guard_explained)
    d = float(_travelled(way)[first[held].min()]) if held.any() else math.inf
    allowed = math.sqrt(2.0 * a * max(0.0, d - standoff)) if math.isfinite(d) else math.inf
    if allowed >= abs(desired):
        ep.drive.blocked_s = 0.0
        return desired, False
    if allowed < 0.1:
        ep.drive.blocked_s += ep.setup.dt
        ep.note_once("waiting: an obstacle in the way")
        return 0.0, True
    return math.copysign(allowed, desired), False
