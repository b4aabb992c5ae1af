"""The planning seam refuses bad input clearly: polygons, argument types, oversized areas."""

from __future__ import annotations

import time

import numpy as np
import pytest

from autopark_env.geometry import as_polygon, rectangle_polygon
from autopark_env.vehicle_params import DEFAULT_CAR
from planners import HybridAStar, PlanningProblem
from planners.rrt import ImprovedRRT

START, GOAL = (0.0, 0.0, 0.0), (8.0, 0.0, 0.0)
BOX = rectangle_polygon(4.0, 6.0, 0.0, 2.0, 1.0)


def _problem(obstacles, **kwargs) -> PlanningProblem:
    return PlanningProblem(START, GOAL, obstacles, DEFAULT_CAR, **kwargs)


@pytest.mark.parametrize(
    "polygon, match",
    [
        ([(0, 0), (1, 0), (2, 0)], "degenerate"),  # collinear: no area
        ([(0, 0), (0, 0), (1, 1)], "degenerate"),  # two distinct vertices
        ([(0, 0), (1, 1), (1, 1), (0, 0)], "degenerate"),
        ([(0, 0), (3, 3), (3, 0), (0, 1)], "crosses itself"),  # a bow tie
        ([(0, 0), (4, 0), (4, 4), (2, 0), (0, 4)], "crosses itself"),  # a vertex on an edge
        ([(0, 0), (3, 0), (3, 3), (1, -1), (0, 3)], "crosses itself"),
        ([(0, 0), (1, 0)], "shape"),
        ([(0, 0), (1, 0), (np.nan, 1)], "non-finite"),
        ([("a", 0), (1, 0), (1, 1)], "array of numbers"),
    ],
)
def test_degenerate_and_self_crossing_obstacles_are_rejected(polygon, match):
    with pytest.raises(ValueError, match=f"obstacles\\[1\\].*{match}"):
        _problem([BOX, polygon])


def test_simple_polygons_pass_and_repeats_are_dropped():
    concave = [(-5, -5), (0, -5), (0, -4), (-4, -4), (-4, 0), (-5, 0)]
    closed = [(10, 10), (12, 10), (12, 12), (12, 12), (10, 12), (10, 10)]
    problem = _problem([concave, closed, BOX[::-1]])
    assert [len(p) for p in problem.obstacles] == [6, 4, 4]
    np.testing.assert_array_equal(as_polygon(concave), np.array(concave, dtype=float))


def test_obstacles_that_are_not_a_sequence_are_named():
    with pytest.raises(ValueError, match="obstacles must be a sequence"):
        _problem(5)


@pytest.mark.parametrize("planner", [HybridAStar(), ImprovedRRT()], ids=["hybrid_astar", "rrt"])
def test_plan_of_something_else_than_a_problem_is_named(planner):
    with pytest.raises(ValueError, match="problem must be a PlanningProblem, got dict"):
        planner.plan({"start": START, "goal": GOAL})


def test_a_goal_kilometres_away_fails_at_once_with_a_reason():
    problem = PlanningProblem(START, (1.0e5, 0.0, 0.0), [BOX], DEFAULT_CAR)
    planner = HybridAStar(time_limit_s=3.0)
    planner.plan(PlanningProblem(START, GOAL, [BOX], DEFAULT_CAR))  # compiled kernels loaded
    t0 = time.perf_counter()
    plan = planner.plan(problem)
    wall = time.perf_counter() - t0
    assert not plan.success
    assert "planning area too large" in plan.reason and "max_grid_cells" in plan.reason
    assert wall < 3 * planner.time_limit_s  # a generous bound: it returns before any grid


def test_the_time_cap_includes_the_set_up():
    # 4 km of aisle: 0.6 million heuristic cells, built twice: far more than 1 ms.
    problem = PlanningProblem(START, (4000.0, 0.0, 0.0), [BOX], DEFAULT_CAR)
    plan = HybridAStar(time_limit_s=1e-3).plan(problem)
    assert not plan.success
    assert "in the set-up" in plan.reason


def test_max_grid_cells_is_validated():
    with pytest.raises(ValueError, match="max_grid_cells must be an integer >= 1"):
        HybridAStar(max_grid_cells=0)


def test_planner_settings_take_numpy_scalars_but_not_bools():
    from planners import Lattice, RRTParams

    lattice = Lattice(np.float32(0.5), np.float64(0.1), np.int64(1), n_steer=np.int64(5))
    assert type(lattice.xy_resolution) is float and type(lattice.n_steer) is int
    planner = HybridAStar(time_limit_s=np.float32(3), analytic_every=np.int64(3), fine=lattice)
    assert planner.analytic_every == 3 and type(planner.analytic_every) is int
    assert RRTParams(max_iterations=np.int64(10)).max_iterations == 10
    ImprovedRRT(seed=np.int64(1))
    with pytest.raises(ValueError, match="analytic_every must be an integer"):
        HybridAStar(analytic_every=True)
    with pytest.raises(ValueError, match="n_steer must be an odd integer"):
        Lattice(0.5, 0.1, 1.0, n_steer=np.bool_(True))
