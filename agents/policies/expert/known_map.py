"""The expert on a known map (a TPCAP case): no search, plan to the case's goal, track, park.

The TPCAP competition hands the planner the map: the case's obstacle polygons, its goal pose
and its area. The expert reads them from the case file the env config names
(``case_file``), through the env's own reader (:func:`autopark_env.tpcap_case.read_case`,
hence the same local frame). That is privileged, as in the competition: the car does not
sense the map, it is given it. What the car senses is as on any other scene: its localised
(noisy) pose, its speed and steering angle, through the observation.

The episode starts in phase 'plan' (:func:`plan_step`):

1. Stand ``map_settle_s``, so that the pose filter averages the first fixes: a plan drawn
   from the first fix alone starts a few centimetres off the car, which then tracks it
   faithfully, off by as much, into gaps with no such room.
2. Plan from the filtered pose to the case's goal among the exact polygons, within the
   case's bounds, with the agent's planner (Hybrid A* for ``expert-hybrid-astar``, the
   improved RRT for ``expert``), capped at ``map_planner_time_s``, each clearance of
   ``map_clearances`` in turn until one gives a path. None is smaller than 5 cm: the body's
   corners run 0.1-0.2 m off the planned ones while the wheels flip from lock to lock, and
   Hybrid A* drives a blocked move right up to its clearance. The planner's car steers
   ``map_steer_reserve`` less than the real one (the lagging wheels never quite reach
   full lock, and a car outside a full-lock arc has no steering left to come back: 0.15 m
   off after a few metres); only where that finds no path, with all of it. Where no
   clearance gives a path (a slot a few decimetres longer than the car: TPCAP case 7),
   :class:`planners.shuffle.ShufflePlanner` with ``map_shuffle`` (a smaller clearance,
   and a slack at every stop along the way the car drives, where its errors lie); from
   then on every replan is a shuffle.
3. Drive the plan's first move, up to its first cusp ('park', :mod:`.track`: the path
   tracker and the fuzzy pedals, tuned for these paths by ``map_curvature_window`` and
   ``map_approach_speed``). Standing at the cusp: within ``map_cusp_position`` and
   ``map_cusp_heading_deg`` of it, drive the next move; further off, plan again from
   there, so the errors of one move do not add up over a dozen.

Off the path by more than ``max_deviation``, the car stops and plans again (step 2);
parked too far off the goal, 'parked' (:mod:`.park`) plans a correction. No path after
``plan_attempts`` tries: 'failed', standing.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from agents.policies.expert.episode import Episode
from agents.policies.expert.pedals import hold
from agents.policies.expert.track import set_path
from autopark_env.geometry import wrap_angle
from controllers.tracking import split_at_cusps

__all__ = ["KnownMap", "known_map", "plan_step", "MAP_OVERRIDES"]

MAP_OVERRIDES = {"perception": "ground_truth", "expose_scan": "none", "action_mode": "pedals"}
"""What the expert needs from a TPCAP env: the pedals; no scans (it has the map)."""


@dataclass(frozen=True)
class KnownMap:
    """The map a TPCAP case hands the planner (local frame, SI units)."""

    obstacles: tuple[np.ndarray, ...]
    """Obstacle polygons, each (n, 2) [m]."""
    goal: np.ndarray
    """Goal rear-axle pose (3,) [m, m, rad]."""
    bounds: tuple[float, float, float, float]
    """(x_min, x_max, y_min, y_max) [m] the car body stays inside."""


def known_map(env_config) -> KnownMap | None:
    """The map of the env config's TPCAP case (kind 'tpcap'), else None (the car searches)."""
    if env_config.kind != "tpcap":
        return None
    from autopark_env.tpcap_case import read_case

    case = read_case(env_config.case_file)
    return KnownMap(
        obstacles=case.obstacles, goal=np.array(case.goal, dtype=float), bounds=case.bounds
    )


def plan_step(ep: Episode) -> np.ndarray | None:
    """Standing, drive on: the plan's next move if the car stopped on its cusp, else plan
    again from the car's pose to the map's goal; with a move, on to 'park' now."""
    if ep.parking_started_time_s is None:
        ep.parking_started_time_s = ep.time_s
    if abs(ep.speed) > 0.05 or ep.time_s < ep.setup.config.map_settle_s:
        return hold(ep)  # plan standing, from a pose estimate averaged over the first fixes
    rest, ep.drive.rest = ep.drive.rest, None
    if rest is not None and _on_cusp(ep, rest[0][0]):
        _drive(ep, *rest)
        return None
    t0 = time.perf_counter()
    plan = _plan(ep)
    ep.planning_time_s += time.perf_counter() - t0
    if plan.success and len(plan.poses) >= 2:
        ep.attempts = 0
        ep.event(
            f"planned {plan.path_length:.1f} m, {plan.gear_shifts} gear shifts "
            f"in {plan.planning_time_s:.2f} s"
        )
        _drive(ep, plan.poses, plan.directions)
        return None
    ep.attempts += 1
    ep.event(f"no path ({plan.reason})")
    if ep.attempts >= ep.setup.config.plan_attempts:
        ep.phase = "failed"
        ep.last_error = f"no path after {ep.attempts} attempts: {plan.reason}"
    return hold(ep)


def _drive(ep: Episode, poses: np.ndarray, directions: np.ndarray) -> None:
    """Track the path's first move (phase 'park'); keep the rest for the stop at its cusp."""
    moves = split_at_cusps(poses, directions)
    if len(moves) > 1:
        move, direction = moves[0]
        cusp = len(move) - 1
        # A path kind other than 'park' hands back to 'plan' at its end (.track).
        set_path(ep, move, np.full(len(move), direction, dtype=int), "move")
        # The rest starts at the cusp (split_at_cusps shares it between the two moves).
        start = int(np.flatnonzero(np.all(poses == move[cusp], axis=1))[0])
        ep.drive.rest = (poses[start:], np.asarray(directions)[start:])
    else:
        set_path(ep, poses, directions, "park")
    ep.phase = "park"


def _on_cusp(ep: Episode, cusp: np.ndarray) -> bool:
    """Whether the car stands within ``map_cusp_position`` / ``map_cusp_heading_deg`` of the
    cusp it drove to (then the plan's next move starts where the car is)."""
    cfg = ep.setup.config
    off = math.hypot(ep.pose[0] - cusp[0], ep.pose[1] - cusp[1])
    turn = abs(wrap_angle(ep.pose[2] - cusp[2]))
    return off <= cfg.map_cusp_position and turn <= math.radians(cfg.map_cusp_heading_deg)


def _plan(ep: Episode):
    """The first plan found for the car with ``map_steer_reserve`` of its steering kept
    back, each clearance of ``map_clearances`` in turn; then the same with all of it."""
    from planners.problem import PlanningProblem

    setup, cfg = ep.setup, ep.setup.config
    world = setup.known_map
    problem = PlanningProblem(
        start=ep.pose,
        goal=world.goal,
        obstacles=world.obstacles,
        vehicle=setup.vehicle,
        bounds=world.bounds,
    )
    plan = None
    if not ep.drive.shuffling:
        for reserve in dict.fromkeys((cfg.map_steer_reserve, 0.0)):
            car = replace(setup.vehicle, max_steer=(1.0 - reserve) * setup.vehicle.max_steer)
            for margin in cfg.map_clearances:
                plan = _planner(ep, margin).plan(replace(problem, vehicle=car))
                if plan.success:
                    return plan
    if cfg.map_shuffle is not None:
        # A slot too tight for any clearance all round (TPCAP case 7): shuffle in. Once
        # in it, every replan is a shuffle: the car stands inside the other clearances.
        from planners.shuffle import ShufflePlanner

        clearance, slack = cfg.map_shuffle
        shuffle = ShufflePlanner(
            clearance=clearance,
            stop_slack=slack,
            steer_reserve=cfg.map_steer_reserve,
            exit_clearance=max(cfg.map_clearances),
            time_limit_s=4.0 * cfg.map_planner_time_s,
        ).plan(problem)
        if shuffle.success:
            ep.drive.shuffling = True
            return shuffle
        plan = shuffle if plan is None else plan
    return plan


def _planner(ep: Episode, margin: float):
    setup, cfg = ep.setup, ep.setup.config
    if setup.planner == "hybrid_astar":
        from planners.hybrid_astar import HybridAStar

        return HybridAStar(time_limit_s=cfg.map_planner_time_s, margin=margin)
    from planners.rrt import ImprovedRRT

    return ImprovedRRT(
        seed=ep.seed * 100 + setup.seed * 10 + ep.attempts,
        max_time_s=cfg.map_planner_time_s,
        margin=margin,
    )
