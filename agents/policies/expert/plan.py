"""The phase unit of 'plan': measure the slot once more and plan from the car to the goal.

Standing, the slot is measured again from everything seen
(:func:`agents.policies.expert.slot_estimate.estimate_slot`: the kerb line, the neighbours'
facing edges, the bay lines), and the improved RRT (default) or Hybrid A* plans from the
car's pose to the goal, with the map's rectangles slightly inflated and the kerb as
obstacles (:mod:`agents.policies.expert.obstacles`). No path: move ``nudge_distance`` and
plan again, up to ``plan_attempts`` times. A slot that, measured again, is shorter than the
minimum or holds an obstacle is given up (:func:`~.detect.give_up`): the car searches on.
"""

from __future__ import annotations

import math
import time

import numpy as np

from agents.policies.expert.detect import give_up, measure_again, not_parkable
from agents.policies.expert.episode import Episode, Setup
from agents.policies.expert.obstacles import collides, planning_bounds, planning_obstacles
from agents.policies.expert.paths import (
    cusp_near,
    last_move_length,
    plan_with_tail,
    straight_between,
    straight_line,
)
from agents.policies.expert.pedals import hold
from agents.policies.expert.slot_estimate import SlotEstimate
from agents.policies.expert.start_point import parallel_park, perpendicular_manoeuvre
from agents.policies.expert.track import set_path

__all__ = ["step", "planner_target", "draw_plan", "begin_nudge"]


def step(ep: Episode) -> np.ndarray | None:
    """Plan standing; with a path, on to 'park' now; without, nudge or give up."""
    if abs(ep.speed) > 0.05:
        return hold(ep)  # plan standing
    if ep.parking_started_time_s is None:
        ep.parking_started_time_s = ep.time_s
    if ep.corrections == 0 and ep.attempts == 0:
        _measure_again(ep)
        problem = not_parkable(ep.setup, ep.estimate, ep.map.rectangles())
        if problem:
            give_up(ep, problem)
            return hold(ep)
    plan = _timed_plan(ep)
    if plan.success and len(plan.poses) >= 2:
        ep.event(
            f"planned {plan.path_length:.1f} m, {plan.gear_shifts} gear shifts "
            f"(last move {last_move_length(plan):.2f} m) in {plan.planning_time_s:.2f} s"
        )
        set_path(ep, plan.poses, plan.directions, "park")
        if not ep.attempted or ep.attempted[-1] is not ep.taken[-1]:
            ep.attempted.append(ep.taken[-1])
        ep.phase = "park"
        return None
    return _no_path(ep, plan.reason)


def _measure_again(ep: Episode) -> None:
    """Measure the slot again with everything seen so far (before the first plan)."""
    if ep.estimate is None:
        return
    try:
        ep.estimate = measure_again(ep, ep.map.rectangles())
    except ValueError as exc:
        ep.event(f"re-measuring the slot failed ({exc}); keeping the first estimate")


def _timed_plan(ep: Episode):
    """One answer of :func:`draw_plan` from the car's pose, its wall time counted."""
    from autopark_env.geometry import footprint_polygon
    from planners.problem import PlanningProblem

    cfg = ep.setup.config
    target, tail = planner_target(ep.setup, ep.estimate, ep.corrections)
    problem = PlanningProblem(
        start=ep.pose,
        goal=target,
        obstacles=planning_obstacles(ep.map, ep.estimate, cfg),
        vehicle=ep.setup.vehicle,
        bounds=planning_bounds(
            ep.map, ep.estimate, cfg, footprint_polygon(ep.pose, ep.setup.vehicle)
        ),
    )
    t0 = time.perf_counter()
    plan = draw_plan(ep, problem, ep.estimate.goal, tail)
    ep.planning_time_s += time.perf_counter() - t0
    ep.attempts += 1
    return plan


def _no_path(ep: Episode, reason: str) -> np.ndarray:
    ep.event(f"no path ({reason})")
    if ep.attempts >= ep.setup.config.plan_attempts:
        ep.phase = "failed"
        ep.last_error = f"no path after {ep.attempts} attempts: {reason}"
        return hold(ep)
    begin_nudge(ep)
    return hold(ep)


def planner_target(
    setup: Setup, estimate: SlotEstimate, corrections: int
) -> tuple[np.ndarray, np.ndarray | None]:
    """Where the planner aims (3,), and the straight pull-forward (M, 3) from there to the goal.

    Parallel, slot too short for S to sit on the goal: the planner parks at S (the
    paper's one manoeuvre) and the car then pulls forward along the slot's centreline
    to the goal, a last move of at least ``min_last_move`` (a cusp near the goal would
    already count as parked, centimetres short). Perpendicular, off an aisle too narrow
    to turn out of the bay's centre (Fig 3b): the goal moved along the row to the S of
    :func:`~.start_point.perpendicular_manoeuvre`, as far off centre as the one manoeuvre
    needs. Otherwise (an angled bay, a correction) the goal itself.
    """
    goal = estimate.goal
    if corrections > 0 or estimate.slot.kind == "angled":
        return goal, None
    if estimate.slot.kind == "perpendicular":
        park = perpendicular_manoeuvre(setup, estimate).park
        ux, uy = math.cos(estimate.slot.yaw), math.sin(estimate.slot.yaw)
        shift = float((park[0] - goal[0]) * ux + (park[1] - goal[1]) * uy)
        if abs(shift) < 1e-9:
            return goal, None
        return goal + np.array([shift * ux, shift * uy, 0.0]), None
    _, park, on_goal = parallel_park(setup, estimate)
    length = float(np.hypot(*(goal[:2] - park[:2])))
    if on_goal or length < setup.config.min_last_move:
        return goal, None
    return park, straight_between(park, goal)


def _make_planner(ep: Episode, attempt: int, one_move: bool = False, time_s: float | None = None):
    setup, cfg = ep.setup, ep.setup.config
    if setup.planner == "hybrid_astar":
        from planners.hybrid_astar import HybridAStar

        return HybridAStar(time_limit_s=cfg.planner_time_s, margin=cfg.planner_margin)
    from planners.rrt import ImprovedRRT

    extra = {"reverse_probability": 0.0} if one_move else {}
    return ImprovedRRT(
        seed=ep.seed * 100 + setup.seed * 10 + attempt,
        max_time_s=cfg.planner_time_s if time_s is None else time_s,
        margin=cfg.planner_margin,
        **extra,
    )


def draw_plan(ep: Episode, problem, goal: np.ndarray, tail: np.ndarray | None):
    """One planner answer with the pull-forward ``tail`` appended; for the improved RRT
    the best of a few draws.

    The first draw grows the drive-out forward only (the paper's one-manoeuvre parking,
    with a short time cap); when it fails, or the path stops at a cusp within
    ``cusp_clearance`` of the goal (the env would count that stop as parked, short of
    the goal), up to ``redraws`` further draws allow reversing, and the best plan is kept:
    no cusp near the goal first, then the longest last move.
    """
    cfg = ep.setup.config

    def finish(plan):
        return plan_with_tail(plan, tail) if plan.success and tail is not None else plan

    def good(plan):
        return plan.success and not cusp_near(plan, goal, cfg.cusp_clearance)

    def score(plan):
        if not plan.success:
            return (0, 0.0)
        return (2 if good(plan) else 1, last_move_length(plan))

    if ep.setup.planner != "improved_rrt":
        return finish(_make_planner(ep, ep.attempts).plan(problem))
    first = _make_planner(ep, ep.attempts, one_move=True, time_s=cfg.one_move_time_s)
    best = finish(first.plan(problem))
    draws = 0
    while not good(best) and draws < cfg.redraws:
        draws += 1
        other = finish(_make_planner(ep, ep.attempts + 100 * draws).plan(problem))
        if score(other) > score(best):
            best = other
    return best


def begin_nudge(ep: Episode) -> None:
    """Set a straight path of ``nudge_distance`` (forward, else backward) to plan again
    from (phase 'nudge'); with both blocked (by an obstacle, or leaving the planners'
    bounds, from where no plan can start), plan again from here."""
    cfg = ep.setup.config
    for direction in (1, -1):
        poses = straight_line(ep.pose, cfg.nudge_distance, direction)
        if not collides(ep, poses) and _inside_bounds(ep, poses[-1]):
            set_path(ep, poses, np.full(len(poses), direction, dtype=int), "nudge")
            ep.phase = "nudge"
            ep.event(f"nudging {'forward' if direction > 0 else 'backward'}")
            return
    ep.phase = "plan"


def _inside_bounds(ep: Episode, pose: np.ndarray) -> bool:
    """Whether the car's footprint at ``pose`` (3,) lies inside the planners' bounds (no
    slot taken: no bounds)."""
    from autopark_env.geometry import footprint_polygon

    if ep.estimate is None:
        return True
    x_min, x_max, y_min, y_max = planning_bounds(ep.map, ep.estimate, ep.setup.config)
    corners = footprint_polygon(pose, ep.setup.vehicle)
    return bool(
        np.all((corners[:, 0] >= x_min) & (corners[:, 0] <= x_max))
        and np.all((corners[:, 1] >= y_min) & (corners[:, 1] <= y_max))
    )
