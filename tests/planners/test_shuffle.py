"""ShufflePlanner: fewest-shift plans into a slot 0.5 m longer than the car, with stop slack."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopark_env.geometry import rectangle_polygon, wrap_angle
from autopark_env.vehicle_params import TPCAP_CAR
from controllers.tracking import split_at_cusps
from planners import CollisionChecker, PlanningProblem
from planners.shuffle import ShufflePlanner

CAR = TPCAP_CAR


def tight_slot(start=None) -> PlanningProblem:
    """TPCAP case 7's kind of slot, built here: cars of our size 0.50 m apart beyond our
    length, flush with our sides at the goal, a kerb 0.22 m beyond them; we start in the
    aisle, ahead of the slot."""
    length, width = CAR.length, CAR.width
    slot = length + 0.5
    kerb = rectangle_polygon(slot / 2, width / 2 + 0.22 + 0.1, 0.0, 30.0, 0.2)
    rear = rectangle_polygon(-length / 2, 0.0, 0.0, length, width)
    front = rectangle_polygon(slot + length / 2, 0.0, 0.0, length, width)
    goal = (0.2 + CAR.rear_overhang, 0.0, 0.0)  # 0.2 m behind, 0.3 m ahead
    start = (7.0, -2.8, 0.0) if start is None else start
    return PlanningProblem(start, goal, [kerb, rear, front], CAR, bounds=(-10, 20, -8, 3))


@pytest.fixture(scope="module")
def plan_from_the_aisle():
    problem = tight_slot()
    planner = ShufflePlanner()
    return problem, planner, planner.plan(problem)


def _stops(plan):
    """(pose, arriving gear, arriving curvature) at every cusp and at the end."""
    out = []
    for poses, gear in split_at_cusps(plan.poses, plan.directions):
        if len(poses) < 2:
            continue
        a, b = poses[-2], poses[-1]
        step = math.hypot(*(b[:2] - a[:2]))
        kappa = wrap_angle(b[2] - a[2]) / (gear * step) if step > 0 else 0.0
        out.append((b, gear, kappa))
    return out


def test_it_parks_in_few_moves_keeping_clearance_and_stop_slack(plan_from_the_aisle):
    problem, planner, plan = plan_from_the_aisle
    assert plan.success, plan.reason
    # Hybrid A* at a 5 cm clearance takes hundreds of moves here (docs/experiments.md).
    assert 5 <= plan.gear_shifts <= 40
    end = plan.poses[-1]
    goal = problem.goal
    assert math.hypot(*(end[:2] - goal[:2])) <= planner.goal_position_tol + 1e-9
    assert abs(wrap_angle(end[2] - goal[2])) <= planner.goal_heading_tol + 1e-9
    # The first stretch is Hybrid A*'s at 10 cm, every later pose keeps 2 cm.
    grown = CollisionChecker(problem.obstacles, CAR, problem.bounds, margin=planner.clearance)
    assert not grown.poses_collide(plan.poses).any()
    # Every stop can be overrun by its share of the slack along the arc the car arrives on
    # without the grown body touching.
    for pose, gear, kappa in _stops(plan)[1:]:
        over = grown.arcs_free_length(pose, [kappa], [float(gear)], planner.stop_slack, 0.002)
        assert over[0] >= planner.overrun_share * planner.stop_slack - 1e-3
    # Continuous: the poses never jump by more than the spacing (no meet cell from the aisle).
    gaps = np.hypot(*np.diff(plan.poses[:, :2], axis=0).T)
    assert gaps.max() <= 0.1 + 1e-6


def test_a_replan_from_a_stop_off_the_plan_meets_the_tree(plan_from_the_aisle):
    problem, planner, plan = plan_from_the_aisle
    # The car stands at the plan's fourth stop, 1 cm and 0.5 deg off: no longer on any move.
    pose, _, _ = _stops(plan)[4]
    off = pose + np.array([0.0, 0.01, math.radians(0.5)])
    replan = planner.plan(tight_slot(start=off))
    assert replan.success, replan.reason
    assert np.allclose(replan.poses[0], off)
    assert replan.gear_shifts <= plan.gear_shifts + planner.start_moves
    # The one jump, where the start's moves meet the tree, is within the meet cell.
    gaps = np.hypot(*np.diff(replan.poses[:, :2], axis=0).T)
    assert gaps.max() <= planner.meet_xy * math.sqrt(2) + planner.motion_resolution + 1e-6
    grown = CollisionChecker(problem.obstacles, CAR, problem.bounds, margin=planner.clearance)
    assert not grown.poses_collide(replan.poses).any()


def test_impossible_starts_and_bad_settings_say_why():
    problem = tight_slot()
    inside = tight_slot(start=(problem.goal[0] - 0.19, 0.0, 0.0))  # 1 cm from the rear car
    plan = ShufflePlanner().plan(inside)
    assert not plan.success and "clearance" in plan.reason
    assert not ShufflePlanner(time_limit_s=0.01).plan(problem).success
    for bad in ({"clearance": -0.01}, {"stop_slack": math.nan}, {"n_curvatures": 1},
                {"steer_reserve": 1.0}, {"start_moves": -1}, {"cell_xy": 0.0},
                {"overrun_share": 1.5}, {"connect_tries": 1.5},
                {"exit_clearance": -1.0}, {"motion_resolution": 0.0}):  # fmt: skip
        with pytest.raises(ValueError, match=next(iter(bad))):
            ShufflePlanner(**bad)
