"""The phase unit of 'search': drive along the aisle and look for a slot.

The car drives at ``search_speed`` (pure pursuit on a line along the row), keeping at least
``search_gap`` between its right flank and the parked row; every scan goes into the map
(:mod:`agents.policies.expert.sense`). Every ``detect_every`` steps the map's rectangles are
searched for a slot (:mod:`agents.policies.expert.detect`); a slot taken starts the approach
to the paper's start point. No slot and the row has ended (or ``max_search_time_s`` passed):
'stopped'. On the way to the start point the slot is checked again (:func:`approach`).
"""

from __future__ import annotations

import math

import numpy as np

from agents.policies.expert import track
from agents.policies.expert.detect import detect, give_up, recheck
from agents.policies.expert.episode import Episode
from agents.policies.expert.lidar_map import RowFrame
from agents.policies.expert.pedals import hold, pedal_action
from agents.policies.expert.slot_estimate import fit_kerb_line
from agents.policies.expert.start_point import begin_approach
from autopark_env.geometry import rectangle_polygon, wrap_angle

__all__ = ["step", "approach", "row_frame"]

_ROW_REACH = 1.0
"""The parked row's objects reach within this of the kerb face [m] (parked cars stand
0.15-0.5 m from it): what stays farther out is in the aisle, not in the row."""


def step(ep: Episode) -> np.ndarray | None:
    """One search step; a slot taken hands over to 'approach' (or 'plan') at once."""
    if ep.search.line is None:
        ep.search.line = (float(ep.pose[0]), float(ep.pose[1]), float(ep.pose[2]))
    row = row_frame(ep)
    ego_uv = row.to_row(ep.pose[None, :2])[0]
    _choose_lane(ep, ego_uv)
    if ep.steps % ep.setup.config.detect_every == 0:
        rects = ep.map.rectangles()
        if len(rects):
            _keep_gap(ep, row, ego_uv, rects)
            if detect(ep, rects, row):
                begin_approach(ep)
                return None
    if _stop_searching(ep, ego_uv[0]):
        return hold(ep)
    return _drive_along(ep, row, ego_uv)


def approach(ep: Episode) -> np.ndarray | None:
    """The unit of 'approach': follow the path to the start point (:func:`.track.step`);
    every ``detect_every`` steps look at the slot again on the growing map, and give up one
    that holds an obstacle after all (:func:`.detect.recheck`), handing over to 'search' at
    once."""
    if ep.estimate is not None and ep.steps % ep.setup.config.detect_every == 0:
        problem = recheck(ep)
        if problem:
            give_up(ep, problem)
            return None
    return track.step(ep)


def row_frame(ep: Episode) -> RowFrame:
    """The row's frame as far as seen: the kerb line (refitted every 10 steps), else the
    search line."""
    s = ep.search
    if s.row is None or ep.steps % 10 == 0:
        fitted = _fit_row(ep)
        if fitted is not None:
            s.row = fitted
    return s.row if s.row is not None else RowFrame(*s.line)


def _fit_row(ep: Episode) -> RowFrame | None:
    """The kerb line right of the search line (within 15 deg of it), its origin the foot of
    the first pose on it, so that row coordinates keep their meaning from one fit to the
    next; None when no kerb line is seen."""
    line = ep.search.line
    yaw_hint = line[2]
    pts, counts = ep.map.kerb_points()
    if len(pts):
        v = RowFrame(*line).to_row(pts)[:, 1]
        keep = (v < -0.5) & (v > -12.0)
        pts, counts = pts[keep], counts[keep]
    fit = fit_kerb_line(pts, yaw_hint, counts, rng=np.random.default_rng(ep.steps))
    if fit is None or not abs(wrap_angle(fit[2] - yaw_hint)) < math.radians(15.0):
        return None
    fitted = RowFrame(*fit)
    u0 = fitted.to_row(np.array(line[:2]))[0]
    x0, y0 = fitted.to_world(np.array([u0, 0.0]))
    return RowFrame(float(x0), float(y0), fitted.yaw)


def _choose_lane(ep: Episode, ego_uv: np.ndarray) -> None:
    """Keep the car's own row-frame ``v`` as the lane, taken anew once the kerb is fitted."""
    s = ep.search
    if s.lateral is None or (s.row is not None and not s.locked):
        s.lateral = float(ego_uv[1])
        s.locked = s.row is not None


def _keep_gap(ep: Episode, row: RowFrame, ego_uv: np.ndarray, rects: np.ndarray) -> None:
    """Move the lane out to ``search_gap`` beyond the parked row's aisle-side envelope on the
    right, and extend the row's seen end."""
    s = ep.search
    corners = row.to_row(np.array([rectangle_polygon(*r) for r in rects]))
    u, v = corners[..., 0], corners[..., 1]
    near = (u.max(axis=1) > ego_uv[0] - 10) & (u.min(axis=1) < ego_uv[0] + 15)
    right = near & (v.max(axis=1) < ego_uv[1] - 0.3) & (v.min(axis=1) > ego_uv[1] - 12.0)
    if s.row is not None:
        # The row stands on the kerb: what stands clear of it in the aisle (a pedestrian
        # crossing, a car driving by) is not part of the row's envelope.
        right &= v.min(axis=1) < _ROW_REACH
    if not np.any(right):
        return
    envelope = float(v[right].max())
    need = envelope + ep.setup.config.search_gap + ep.setup.vehicle.width / 2
    s.lateral = max(s.lateral, need)
    end = float(u[right].max())
    s.row_end = end if s.row_end is None else max(s.row_end, end)


def _stop_searching(ep: Episode, ego_u: float) -> bool:
    """Whether to brake: past the row's end (giving up, 'stopped', once standing with no
    slot in sight) or searching for longer than ``max_search_time_s`` ('stopped')."""
    s, cfg, vehicle = ep.search, ep.setup.config, ep.setup.vehicle
    front_u = ego_u + vehicle.wheelbase + vehicle.front_overhang
    if s.row is not None and s.row_end is not None and front_u > s.row_end + cfg.end_of_row:
        if abs(ep.speed) < 0.05 and s.candidate is None:
            ep.event("end of the row, no slot")
            ep.phase = "stopped"
        return True
    if ep.time_s > cfg.max_search_time_s:
        ep.event("search timed out")
        ep.phase = "stopped"
        return True
    return False


def _drive_along(ep: Episode, row: RowFrame, ego_uv: np.ndarray) -> np.ndarray:
    """Pure pursuit on the lane at ``search_speed``, looking 2.5 m (or 1.5 s) ahead."""
    vehicle, pose, speed = ep.setup.vehicle, ep.pose, ep.setup.config.search_speed
    lookahead = max(2.5, 1.5 * abs(ep.speed))
    target = row.to_world(np.array([ego_uv[0] + lookahead, ep.search.lateral]))
    dx, dy = target[0] - pose[0], target[1] - pose[1]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    lat = -s * dx + c * dy
    steer = math.atan(2.0 * vehicle.wheelbase * lat / max(dx * dx + dy * dy, 1e-6))
    steer = max(-vehicle.max_steer, min(vehicle.max_steer, steer))
    ep.desired_speed = speed
    return pedal_action(ep, speed, 1, steer)
