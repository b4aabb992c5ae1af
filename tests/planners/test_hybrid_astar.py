"""Hybrid A*: drivable, collision-free paths (shapely), tight slots, quick failures."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from autopark_env.geometry import footprint_polygons, rectangle_polygon, wrap_angle
from autopark_env.vehicle_params import DEFAULT_CAR, TPCAP_CAR
from planners import HybridAStar, Lattice, PlanningProblem
from planners.tpcap import load_case


def parallel_problem(vehicle, slack: float, kerb_gap: float = 0.25) -> PlanningProblem:
    """A kerb, two parked cars of our size ``slack`` [m] apart beyond our length; park between."""
    length, width = vehicle.length, vehicle.width
    slot = length + slack
    yc = kerb_gap + width / 2
    kerb = rectangle_polygon(0.0, -0.5, 0.0, 40.0, 1.0)
    rear = rectangle_polygon(-slot / 2 - length / 2, yc, 0.0, length, width)
    front = rectangle_polygon(slot / 2 + length / 2, yc, 0.0, length, width)[::-1]  # clockwise
    goal = (-length / 2 + vehicle.rear_overhang, yc, 0.0)
    start = (4.0, yc + width + 1.5, 0.0)
    return PlanningProblem(start, goal, [kerb, rear, front], vehicle, bounds=(-20, 20, -1, 9))


def perpendicular_problem(vehicle, slot_width: float) -> PlanningProblem:
    """A bay between two cars parked nose-in, a wall behind; the car parks nose-out."""
    length, width = vehicle.length, vehicle.width
    # A concave U wall round the back and sides of the row.
    wall = np.array([[-12, -1], [12, -1], [12, 6], [11.5, 6], [11.5, -0.5], [-11.5, -0.5],
                     [-11.5, 6], [-12, 6]], dtype=float)  # fmt: skip
    left = rectangle_polygon(
        -slot_width / 2 - width / 2, length / 2 + 0.1, math.pi / 2, length, width
    )
    right = rectangle_polygon(
        slot_width / 2 + width / 2, length / 2 + 0.1, math.pi / 2, length, width
    )
    goal = (0.0, 0.1 + vehicle.rear_overhang, math.pi / 2)
    start = (-6.0, length + 4.0, 0.0)
    return PlanningProblem(start, goal, [wall, left, right], vehicle, bounds=(-12, 12, -1, 13))


def assert_drivable_and_free(plan, problem, step=0.1):
    """Independent checks: shapely on every pose and along every motion, curvature, ends."""
    assert plan.success, plan.reason
    poses, dirs = plan.poses, plan.directions
    v = problem.vehicle
    assert poses.shape[1] == 3 and len(dirs) == len(poses)
    assert set(np.unique(dirs)) <= {-1, 1}
    np.testing.assert_allclose(poses[0], problem.start, atol=1e-9)
    assert np.hypot(*(poses[-1, :2] - problem.goal[:2])) < 1e-6
    assert abs(wrap_angle(poses[-1, 2] - problem.goal[2])) < 1e-6
    d = np.diff(poses[:, :2], axis=0)
    ds = np.hypot(d[:, 0], d[:, 1])
    assert ds.max() <= step + 1e-9
    dyaw = np.abs(wrap_angle(np.diff(poses[:, 2])))
    assert np.all(2 * np.sin(dyaw / 2) <= ds * v.max_curvature + 1e-9)  # chord of an arc >= R_min
    moving = ds > 1e-9
    along = d[:, 0] * np.cos(poses[:-1, 2]) + d[:, 1] * np.sin(poses[:-1, 2])
    assert np.all(np.sign(along[moving]) == dirs[1:][moving])  # the gear drives that way
    obstacles = shapely.union_all([shapely.Polygon(p) for p in problem.obstacles])
    x0, x1, y0, y1 = problem.bounds
    area = shapely.box(x0, y0, x1, y1)
    # The motion between poses: every pose at 1 cm along straight-line interpolation of
    # position and heading, which on these 0.1 m chords is the arc to within 0.4 mm.
    t = np.linspace(0.0, 1.0, 11)[:, None, None]
    a, b = poses[:-1][None], poses[1:][None]
    delta = np.concatenate([b[..., :2] - a[..., :2], wrap_angle(b[..., 2:] - a[..., 2:])], axis=-1)
    dense = (a + t * delta).reshape(-1, 3)
    cars = shapely.polygons(footprint_polygons(dense, v))
    assert not np.any(shapely.intersects(cars, obstacles))
    assert np.all(shapely.covers(area, cars))


@pytest.fixture(scope="module")
def planner():
    return HybridAStar(time_limit_s=20.0)


@pytest.mark.parametrize("vehicle", [DEFAULT_CAR, TPCAP_CAR], ids=["default", "tpcap"])
def test_parallel_slot_with_room(planner, vehicle):
    problem = parallel_problem(vehicle, slack=2.0)
    plan = planner.plan(problem)
    assert_drivable_and_free(plan, problem)
    assert plan.stats["nodes_expanded"] >= 1
    assert plan.stats["collision_checks"] > 0


def test_parallel_slot_below_one_manoeuvre_needs_several_moves(planner):
    # 0.5 m longer than the car: no single reverse arc fits (that needs about 1.5 m more),
    # so the car works its way in with several back-and-forth moves.
    problem = parallel_problem(DEFAULT_CAR, slack=0.5)
    plan = planner.plan(problem)
    assert_drivable_and_free(plan, problem)
    assert plan.gear_shifts >= 3


def test_perpendicular_bay_in_a_concave_wall(planner):
    problem = perpendicular_problem(DEFAULT_CAR, slot_width=DEFAULT_CAR.width + 0.8)
    plan = planner.plan(problem)
    assert_drivable_and_free(plan, problem)
    assert plan.gear_shifts >= 1  # in nose-out from the aisle: reversed in


def test_tpcap_case_file_round_trip(tmp_path, planner):
    # A small case in the competition's format: an angled bay behind a clockwise wall.
    vals = [-6.0, 6.0, 0.0, 0.5, 1.0, 1.2, 2, 4, 4]
    for poly in ([(-10, -3), (10, -3), (10, -2.5), (-10, -2.5)], [(4, 0), (6, 0), (6, 4), (4, 4)]):
        for x, y in poly[::-1]:
            vals += [x, y]
    path = tmp_path / "Case.csv"
    path.write_text(",".join(map(str, vals)) + "\n")
    problem = load_case(str(path))
    assert_drivable_and_free(planner.plan(problem), problem)


def test_deterministic(planner):
    problem = parallel_problem(TPCAP_CAR, slack=0.8)
    a, b = planner.plan(problem), HybridAStar(time_limit_s=20.0).plan(problem)
    assert a.success and b.success
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_array_equal(a.directions, b.directions)
    assert a.stats["nodes_expanded"] == b.stats["nodes_expanded"]


def test_goal_inside_an_obstacle_fails_quickly(planner):
    base = parallel_problem(DEFAULT_CAR, slack=2.0)
    block = rectangle_polygon(base.goal[0] + 1.0, base.goal[1], 0.0, 1.0, 1.0)
    problem = PlanningProblem(
        base.start, base.goal, [*base.obstacles, block], DEFAULT_CAR, base.bounds
    )
    plan = planner.plan(problem)
    assert not plan.success
    assert "goal" in plan.reason and "collides" in plan.reason
    assert plan.stats["nodes_expanded"] == 0
    assert len(plan.poses) == 0


def test_slot_narrower_than_the_car_fails_quickly(planner):
    problem = parallel_problem(DEFAULT_CAR, slack=-0.3)  # the slot is shorter than the car
    plan = planner.plan(problem)
    assert not plan.success
    assert "does not fit" in plan.reason
    assert plan.stats["nodes_expanded"] == 0


def test_start_in_collision_fails(planner):
    base = parallel_problem(DEFAULT_CAR, slack=2.0)
    problem = PlanningProblem((0.0, -0.5, 0.0), base.goal, base.obstacles, DEFAULT_CAR, base.bounds)
    plan = planner.plan(problem)
    assert not plan.success and "start" in plan.reason


def test_goal_walled_off_fails_without_searching(planner):
    # A closed box round a free goal: the 2-D Dijkstra heuristic sees it unreachable.
    walls = [
        rectangle_polygon(2, -3.5, 0, 12, 1),
        rectangle_polygon(2, 3.5, 0, 12, 1),
        rectangle_polygon(-3.5, 0, 0, 1, 8),
        rectangle_polygon(7.5, 0, 0, 1, 8),
    ]
    problem = PlanningProblem(
        (-10.0, 0.0, 0.0), (1.0, 0.0, 0.0), walls, DEFAULT_CAR, (-15, 15, -10, 10)
    )
    plan = planner.plan(problem)
    assert not plan.success
    assert "no route" in plan.reason
    assert plan.stats["nodes_expanded"] == 0


def test_time_limit_gives_a_reason():
    problem = parallel_problem(TPCAP_CAR, slack=0.5)
    plan = HybridAStar(time_limit_s=1e-4).plan(problem)
    assert not plan.success
    assert "time limit" in plan.reason


def test_exhausted_search_gives_a_reason():
    # Only the coarse search from the goal, no fine one: it cannot wiggle out of the tight slot
    # on its 0.5 m lattice, and runs out of cells.
    problem = parallel_problem(TPCAP_CAR, slack=0.5)
    plan = HybridAStar(fine=None, directions=("reverse",), time_limit_s=20.0).plan(problem)
    assert not plan.success
    assert "exhausted" in plan.reason


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"xy_resolution": 0.0}, "xy_resolution"),
        ({"n_steer": 4}, "n_steer"),
        ({"reverse_cost": 0.5}, "reverse_cost"),
        ({"heuristic_weight": 0.9}, "heuristic_weight"),
        ({"check_resolution": 0.5}, "check_resolution"),
        ({"directions": ("sideways",)}, "directions"),
        ({"fine": "fine"}, "fine"),
        ({"time_limit_s": -1.0}, "time_limit_s"),
    ],
)
def test_bad_settings_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        HybridAStar(**kwargs)


def test_lattice_validates():
    with pytest.raises(ValueError, match="Lattice.step_length"):
        Lattice(0.1, 0.1, 0.0)
