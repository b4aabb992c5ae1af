"""The improved and the plain RRT on the environment's own scenes, checked independently.

Every returned path is re-checked with shapely against the exact obstacle polygons, for
curvature, spacing, gear consistency and end poses.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from autopark_env.geometry import footprint_polygons, wrap_angle
from autopark_env.scenarios import SceneConfig, generate_scene
from autopark_env.vehicle_params import DEFAULT_CAR, TPCAP_CAR
from planners import RRT, ImprovedRRT, PlanningProblem, RRTParams
from planners.slot_geometry import (
    min_parallel_slot,
    parallel_parking_poses,
    perpendicular_parking_poses,
)

PLANNERS = [ImprovedRRT, RRT]


def _scene_problem(kind: str, seed: int, vehicle=DEFAULT_CAR, ratio: float = 1.1):
    rng = np.random.default_rng(seed)
    if kind == "parallel":
        r = ratio * min_parallel_slot(vehicle).length / vehicle.length
        scene = generate_scene(kind, rng, vehicle, SceneConfig(parallel_slot_length=(r, r)))
        start, goal = parallel_parking_poses(scene.slot, vehicle)
    else:
        scene = generate_scene(kind, rng, vehicle)
        start, goal = perpendicular_parking_poses(scene.slot, vehicle)
    return PlanningProblem(start, goal, scene.obstacle_polygons(), vehicle, bounds=scene.bounds)


def _assert_valid(plan, problem):
    v = problem.vehicle
    assert plan.success, plan.reason
    poses, dirs = plan.poses, plan.directions
    assert poses.ndim == 2 and poses.shape[1] == 3 and dirs.shape == (len(poses),)
    assert set(np.unique(dirs)) <= {-1, 1}
    np.testing.assert_allclose(poses[0], problem.start, atol=1e-6)
    np.testing.assert_allclose(poses[-1, :2], problem.goal[:2], atol=1e-6)
    assert abs(wrap_angle(poses[-1, 2] - problem.goal[2])) < 1e-6
    step = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    assert step.max() <= 0.1 + 1e-9
    moving = step > 1e-6
    kappa = np.abs(wrap_angle(np.diff(poses[:, 2])))[moving] / step[moving]
    assert kappa.max() <= v.max_curvature * (1 + 1e-3)
    # The gear into each pose matches the way the car actually moved.
    delta = np.diff(poses[:, :2], axis=0)
    along = delta[:, 0] * np.cos(poses[:-1, 2]) + delta[:, 1] * np.sin(poses[:-1, 2])
    assert np.all(np.sign(along[moving]) == dirs[1:][moving])
    # Independent exact check: no footprint meets any obstacle, all inside the bounds.
    bodies = shapely.polygons(footprint_polygons(poses, v))
    for ob in problem.obstacles:
        assert not np.any(shapely.intersects(bodies, shapely.Polygon(ob).buffer(0)))
    x0, x1, y0, y1 = problem.bounds
    assert np.all(shapely.within(bodies, shapely.box(x0, y0, x1, y1)))


@pytest.mark.parametrize("planner", PLANNERS, ids=lambda c: c.__name__)
@pytest.mark.parametrize(
    "kind, seed, vehicle",
    [
        ("parallel", 0, DEFAULT_CAR),
        ("parallel", 1, TPCAP_CAR),
        ("perpendicular", 2, DEFAULT_CAR),
        ("perpendicular", 3, TPCAP_CAR),
    ],
)
def test_paths_are_free_drivable_and_reach_the_goal(planner, kind, seed, vehicle):
    problem = _scene_problem(kind, seed, vehicle)
    plan = planner(seed=seed).plan(problem)
    _assert_valid(plan, problem)
    # sweep_safe (default): every pose keeps half a step's body motion clear of obstacles,
    # so the continuous motion between returned poses is free too.
    p = RRTParams()
    reach = np.hypot(vehicle.min_turning_radius + vehicle.width / 2,
                     vehicle.wheelbase + vehicle.front_overhang)  # fmt: skip
    clearance = 0.5 * p.check_step * reach / vehicle.min_turning_radius
    bodies = shapely.polygons(footprint_polygons(plan.poses, vehicle))
    obstacles = shapely.union_all([shapely.Polygon(ob).buffer(0) for ob in problem.obstacles])
    assert shapely.distance(bodies, obstacles).min() >= clearance - 1e-6
    assert plan.stats["collision_checks"] > 0
    assert plan.stats["nodes_expanded"] >= 0
    assert plan.planning_time_s > 0


def test_improved_rrt_at_the_one_manoeuvre_minimum():
    # Slot exactly at eq 3: only near-full-lock exits fit; the path parks in reverse.
    problem = _scene_problem("parallel", 4, ratio=1.0)
    plan = ImprovedRRT(seed=4).plan(problem)
    _assert_valid(plan, problem)
    assert plan.directions[-1] == -1


@pytest.mark.parametrize("planner", PLANNERS, ids=lambda c: c.__name__)
def test_deterministic_under_a_seed(planner):
    problem = _scene_problem("parallel", 5)
    a = planner(seed=7).plan(problem)
    b = planner(seed=7).plan(problem)
    assert a.success and b.success
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_array_equal(a.directions, b.directions)
    assert a.stats["nodes_expanded"] == b.stats["nodes_expanded"]


@pytest.mark.parametrize("planner", PLANNERS, ids=lambda c: c.__name__)
def test_goal_inside_an_obstacle_fails_at_once(planner):
    problem = _scene_problem("parallel", 6)
    box = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) + problem.goal[:2]
    blocked = PlanningProblem(
        problem.start, problem.goal, [*problem.obstacles, box], problem.vehicle, problem.bounds
    )
    plan = planner(seed=0).plan(blocked)
    assert not plan.success
    assert "goal" in plan.reason
    assert plan.stats["iterations"] == 0
    assert len(plan.poses) == 0


def test_slot_narrower_than_the_car_fails_with_a_reason():
    v = DEFAULT_CAR
    # Parked cars 0.2 m less apart than the car is long.
    gap = v.length - 0.2
    cars = [
        np.array([[-5.0, 0.0], [0.0, 0.0], [0.0, 2.0], [-5.0, 2.0]]),
        np.array([[gap, 0.0], [gap + 5, 0.0], [gap + 5, 2.0], [gap, 2.0]]),
    ]
    goal = (v.rear_overhang - 0.1, 1.0, 0.0)
    problem = PlanningProblem((12.0, 3.5, 0.0), goal, cars, v, bounds=(-10, 25, -0.5, 8))
    for planner in PLANNERS:
        plan = planner(seed=0).plan(problem)
        assert not plan.success and "goal pose collides" in plan.reason


@pytest.mark.parametrize("planner", PLANNERS, ids=lambda c: c.__name__)
def test_unreachable_goal_returns_failure_not_exception(planner):
    v = DEFAULT_CAR
    # The goal sits in a closed garage: free, but no way in.
    walls = [
        np.array([[-4.0, -3.0], [6.0, -3.0], [6.0, -2.8], [-4.0, -2.8]]),
        np.array([[-4.0, 2.8], [6.0, 2.8], [6.0, 3.0], [-4.0, 3.0]]),
        np.array([[-4.0, -3.0], [-3.8, -3.0], [-3.8, 3.0], [-4.0, 3.0]]),
        np.array([[5.8, -3.0], [6.0, -3.0], [6.0, 3.0], [5.8, 3.0]]),
    ]
    problem = PlanningProblem((15.0, 0.0, 0.0), (0.0, 0.0, 0.0), walls, v, (-10, 25, -8, 8))
    plan = planner(seed=0, max_iterations=150).plan(problem)
    assert not plan.success
    assert "no path" in plan.reason
    assert plan.stats["iterations"] == 150


def test_settings_are_validated():
    with pytest.raises(ValueError, match="step"):
        RRTParams(step=0.0)
    with pytest.raises(ValueError, match="max_iterations"):
        RRT(max_iterations=-1)
    with pytest.raises(ValueError, match="unknown"):
        ImprovedRRT(stepp=1.0)
    with pytest.raises(ValueError, match="theta_max_deg"):
        ImprovedRRT(theta_max_deg=120.0)
    with pytest.raises(ValueError, match="seed"):
        RRT(seed=1.5)
    with pytest.raises(ValueError, match="PlanningProblem"):
        RRT().plan("problem")
