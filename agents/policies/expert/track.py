"""The phase unit of 'approach', 'park' and 'nudge': follow the path set for it.

:class:`controllers.PathTracker` steers and asks for a signed speed, the paper's fuzzy pedals
(:mod:`agents.policies.expert.pedals`) drive it. Further from the path than
``max_deviation``: stop and plan again from where the car is.
"""

from __future__ import annotations

import numpy as np

from agents.policies.expert.episode import Episode
from agents.policies.expert.pedals import hold, pedal_action
from autopark_env.dynamics import BRAKE_MAX

__all__ = ["set_path", "step"]


def set_path(ep: Episode, poses: np.ndarray, directions: np.ndarray, kind: str) -> None:
    """Hand the tracker a new path (N, 3) with its directions (N,); ``kind`` says what for
    ('approach', 'park', 'nudge')."""
    if ep.drive.tracker is None:
        ep.drive.tracker = _make_tracker(ep)
    ep.drive.tracker.set_path(poses, directions, initial_steer=ep.steer)
    ep.planned_path = np.asarray(poses, dtype=float).copy()
    ep.drive.path_kind = kind


def _make_tracker(ep: Episode):
    from controllers import PathTracker
    from controllers.tracking import TrackerConfig

    cfg, vehicle = ep.setup.config, ep.setup.vehicle
    # On a known map (a TPCAP case) the paths flip the wheels in tight gaps: short windows
    # and a slower crawl (see ExpertConfig.map_curvature_window).
    on_map = ep.setup.known_map is not None
    windows = {
        "curvature_window": cfg.map_curvature_window,
        "steer_rate_window": cfg.map_curvature_window,
        # Moves of a few decimetres: the wheels must stand where the plan turns them
        # before the car sets off, or every move turns the car short of the plan.
        "steer_wait_tolerance": 0.005,
        "steer_settle_s": 0.3,
        "steer_wait_max_s": 5.0,
    }
    return PathTracker(
        vehicle,
        TrackerConfig(
            method=cfg.tracking_method,
            # The expert hands over its own filtered pose (PoseFilter).
            pose_filter_gain=1.0,
            lookahead_min=cfg.lookahead_min,
            approach_speed=cfg.map_approach_speed if on_map else cfg.approach_speed,
            stop_delay_s=cfg.stop_delay_s,
            # No car stops harder than its brakes: the TPCAP car brakes at 1 m/s^2.
            stop_deceleration=min(cfg.stop_deceleration, vehicle.max_deceleration),
            **(windows if on_map else {}),
        ),
    )


def step(ep: Episode) -> np.ndarray | None:
    """One tracking step; at the end of the path, on to the next phase."""
    cmd = ep.drive.tracker.step(ep.pose, ep.speed, ep.setup.dt)
    if cmd.done:
        return _at_the_end(ep)
    if abs(cmd.cross_track_error) > ep.setup.config.max_deviation and not cmd.at_cusp:
        ep.event(f"off the path by {cmd.cross_track_error:.2f} m: replanning")
        ep.phase = "plan"
        return hold(ep)
    ep.desired_speed = float(cmd.desired_speed)
    action = pedal_action(ep, cmd.desired_speed, cmd.gear, cmd.steer)
    if ep.drive.blocked_s > ep.setup.config.replan_blocked_s:
        ep.event(f"blocked for {ep.drive.blocked_s:.1f} s: replanning")
        ep.drive.blocked_s = 0.0
        ep.phase = "plan"
        return hold(ep)
    if cmd.desired_speed == 0.0 and abs(ep.speed) > 0.0:
        # Stopping at a cusp or at the end: the full brake (Table 2's B), so that the car
        # stands where the tracker's stopping distance says, not a few cm further on.
        action[0], action[1] = 0.0, BRAKE_MAX
    return action


def _at_the_end(ep: Episode) -> np.ndarray | None:
    """Approach or nudge done: plan (from the next step on). Parking done: 'parked' now."""
    ep.desired_speed = 0.0
    if ep.drive.path_kind == "park":
        ep.event("stopped at the end of the path")
        ep.phase = "parked"
        return None
    if ep.drive.path_kind == "approach":
        ep.event("at the start point")
    ep.phase = "plan"
    return hold(ep)
