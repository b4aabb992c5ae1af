"""The paper's start point for the slot taken, and the path of the 'approach' phase to it.

The start point is E plus its run of one car length (eq 12-13 for parallel, 16-18 for
perpendicular slots; :func:`planners.slot_geometry.parallel_parking_poses`,
:func:`~planners.slot_geometry.perpendicular_exit`), moved ``start_lateral_extra``
further from the row. A perpendicular bay off an aisle too narrow for the turn of eq 18
gets the exit of Fig 3b (eq 7-8) for the aisle measured (:func:`perpendicular_manoeuvre`),
and its minimum length follows that aisle (:func:`one_manoeuvre_minimum`). The car drives
there along a smooth lane change (a quintic lateral offset), else a Reeds-Shepp path, and
stops.
"""

from __future__ import annotations

import math

import numpy as np

from agents.policies.expert.episode import Episode, Setup
from agents.policies.expert.obstacles import collides, planning_bounds
from agents.policies.expert.paths import quintic_lane_change
from agents.policies.expert.slot_estimate import SlotEstimate
from agents.policies.expert.track import set_path
from autopark_env.geometry import footprint_polygon, wrap_angle
from autopark_env.scene import Slot

__all__ = [
    "parallel_park",
    "perpendicular_manoeuvre",
    "angled_manoeuvre",
    "one_manoeuvre_minimum",
    "start_pose",
    "begin_approach",
]


def parallel_park(setup: Setup, estimate: SlotEstimate) -> tuple[np.ndarray, np.ndarray, bool]:
    """Start point, the paper's parking point S, and whether S may move onto the goal.

    The paper's S sits at the rear of the slot (eq 10), the env's goal at its centre.
    When the slot is long enough for the two-arc drive-out to start from the goal itself
    (its front edge at least the one-manoeuvre minimum ahead of the shifted S, with the
    planners' inflation and margin), S and the start point move forward onto the goal;
    otherwise the car parks at S and pulls forward to the goal.
    """
    from planners.slot_geometry import parallel_parking_poses

    cfg, slot = setup.config, estimate.slot
    ux, uy = math.cos(slot.yaw), math.sin(slot.yaw)
    start, park = parallel_parking_poses(slot, setup.vehicle, cfg.safety)
    shift = float((estimate.goal[0] - park[0]) * ux + (estimate.goal[1] - park[1]) * uy)
    grow = 2.0 * (cfg.obstacle_inflation + cfg.planner_margin)
    room = slot.length - setup.min_slot_length["parallel"] - grow - 0.1
    if 0.0 < shift <= room:
        return start + np.array([shift * ux, shift * uy, 0.0]), estimate.goal.copy(), True
    return start, park, False


def _planner_clearance(setup: Setup) -> float:
    """How much nearer every obstacle is in the planners' world than on the map [m]."""
    return setup.config.obstacle_inflation + setup.config.planner_margin


def _usable_aisle(setup: Setup, estimate: SlotEstimate) -> float | None:
    """The aisle width measured in front of the slot, less the planners' clearance [m];
    None when nothing is seen across."""
    if estimate.aisle_width is None:
        return None
    return estimate.aisle_width - _planner_clearance(setup)


def perpendicular_manoeuvre(setup: Setup, estimate: SlotEstimate):
    """The paper's drive-out of the estimated bay (:class:`planners.slot_geometry.ExitManoeuvre`).

    Eq 14-18 (:func:`~planners.slot_geometry.perpendicular_exit`: S centred in the bay, the
    turn after the shortest straight that clears the right neighbour), unless the aisle
    measured, less the planners' clearance, is too narrow for that turn: then Fig 3b's
    exit for that aisle (eq 7-8: the turn starts deeper and S moves left of centre), on
    the bay narrowed by the planners' clearance on each side, so that the planners, whose
    obstacles are that much nearer, can drive it. Where even that exit does not fit, the
    exit of the bay as measured, then eq 14-18's: the planners must find several moves.
    """
    from planners.slot_geometry import perpendicular_exit

    v, safety, slot = setup.vehicle, setup.config.safety, estimate.slot
    wide = perpendicular_exit(slot, v, safety)
    aisle = _usable_aisle(setup, estimate)
    if aisle is None:
        return wide
    try:
        fitted = perpendicular_exit(slot, v, safety, aisle_width=aisle)
    except ValueError:
        return wide
    if np.array_equal(fitted.park, wide.park) and fitted.segments == wide.segments:
        return wide
    c = _planner_clearance(setup)
    narrowed = Slot(slot.x, slot.y, slot.yaw, slot.length - 2.0 * c, slot.depth, slot.kind)
    try:
        return perpendicular_exit(narrowed, v, safety, aisle_width=aisle)
    except ValueError:
        return fitted


def angled_manoeuvre(setup: Setup, estimate: SlotEstimate):
    """The drive-out of the estimated angled bay (:func:`planners.slot_geometry.angled_exit`:
    the straight out of the bay as long as the worst-case row beside it needs)."""
    from planners.slot_geometry import angled_exit

    return angled_exit(estimate.slot, setup.vehicle, setup.config.safety)


def one_manoeuvre_minimum(setup: Setup, estimate: SlotEstimate) -> float:
    """The shortest slot of the estimate's kind that the car parks in with one manoeuvre [m].

    Parallel: eq 3; angled: eq 6's width across the car (:func:`~planners.slot_geometry.min_angled_slot`),
    along the row; perpendicular: eq 6, or eq 8 where the aisle measured in front of the
    bay (less the planners' clearance) is narrower than eq 6's exit sweeps; infinite when
    that aisle is too narrow for any one-manoeuvre exit.
    """
    from planners.slot_geometry import min_perpendicular_slot

    kind = estimate.slot.kind
    if kind == "angled":  # W + 2 l_s across the car, measured along the row
        return setup.min_slot_length[kind] / math.sin(estimate.slot.angle)
    aisle = _usable_aisle(setup, estimate) if kind == "perpendicular" else None
    if aisle is None:
        return setup.min_slot_length[kind]
    try:
        return min_perpendicular_slot(setup.vehicle, setup.config.safety, aisle).length
    except ValueError:
        return math.inf


def start_pose(setup: Setup, estimate: SlotEstimate) -> np.ndarray:
    """The paper's start point (E plus its run of L) for the estimated slot, (3,).

    Parallel: see :func:`parallel_park`. Perpendicular: :func:`perpendicular_manoeuvre`.
    Angled: :func:`angled_manoeuvre`.
    """
    slot = estimate.slot
    ux, uy = math.cos(slot.yaw), math.sin(slot.yaw)
    if slot.kind == "parallel":
        start, _, _ = parallel_park(setup, estimate)
    elif slot.kind == "angled":
        start = angled_manoeuvre(setup, estimate).start
    else:
        start = perpendicular_manoeuvre(setup, estimate).start
    extra = setup.config.start_lateral_extra
    if slot.kind == "angled":
        extra -= _beyond_the_aisle(setup, estimate, start, extra)
    return np.array([start[0] - uy * extra, start[1] + ux * extra, wrap_angle(start[2])])


ANGLED_FAR_CLEARANCE = 1.2
"""Least room [m] an angled bay's start point leaves between the car's flank and the far
side of the aisle measured: the lane change to it swings the car's front some 0.6 m further
out, and the drivable area may end 0.1-0.4 m before the faces seen across (the scenes'
``perpendicular_opposite_gap``)."""


def _beyond_the_aisle(setup: Setup, estimate: SlotEstimate, start, extra: float) -> float:
    """How far [m] the start ``start`` (3,), moved ``extra`` from the row, lies beyond the
    line ``ANGLED_FAR_CLEARANCE`` plus half the car's width short of the aisle's far side
    (0 when inside it, or nothing is seen across). The exit of a bay entered nose first
    ends 4-5 m out from the row (:func:`planners.slot_geometry.min_angled_slot`), more
    than some aisles leave: the planners then start nearer the row, and find more moves."""
    if estimate.aisle_width is None:
        return 0.0
    far = estimate.slot.depth + estimate.aisle_width
    most = far - setup.vehicle.width / 2 - ANGLED_FAR_CLEARANCE
    v = float(estimate.row.to_row(np.asarray(start[:2], dtype=float))[1]) + extra
    return max(0.0, v - most)


def begin_approach(ep: Episode) -> None:
    """Set the path to the start point (phase 'approach'), or go straight to 'plan' when
    the car is there already or no free path leads there."""
    start = _start_from_lane(ep)
    pose = ep.pose
    ep.phase = "plan"
    if math.hypot(*(start[:2] - pose[:2])) < 0.3 and abs(wrap_angle(start[2] - pose[2])) < 0.05:
        return
    path = _path_to(ep, start)
    if path is None:
        return
    if collides(ep, path[0]):
        if _can_plan_from(ep, pose):
            ep.event("approach path blocked: planning from here")
            return
        # Too far from the slot to plan from here: drive on, stopping for what stands in
        # the way (:mod:`.guard`), which a pedestrian or a car driving by soon leaves.
        ep.event("approach path blocked, the slot out of reach from here: driving on")
    set_path(ep, *path, "approach")
    ep.phase = "approach"


def _can_plan_from(ep: Episode, pose: np.ndarray) -> bool:
    """Whether the car's footprint at ``pose`` lies inside the planners' bounds."""
    x_min, x_max, y_min, y_max = planning_bounds(ep.map, ep.estimate, ep.setup.config)
    corners = footprint_polygon(pose, ep.setup.vehicle)
    return bool(
        np.all((corners[:, 0] >= x_min) & (corners[:, 0] <= x_max))
        and np.all((corners[:, 1] >= y_min) & (corners[:, 1] <= y_max))
    )


def _start_from_lane(ep: Episode) -> np.ndarray:
    """The start point, moved out to the car's lane where the car already drives a little
    further from the row (up to ``start_lateral_window``): no lane change for that."""
    start = start_pose(ep.setup, ep.estimate)
    yaw = ep.estimate.slot.yaw
    nx, ny = -math.sin(yaw), math.cos(yaw)
    out = float((ep.pose[0] - start[0]) * nx + (ep.pose[1] - start[1]) * ny)
    out = min(max(out, 0.0), ep.setup.config.start_lateral_window)
    return start + np.array([out * nx, out * ny, 0.0])


def _path_to(ep: Episode, start: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Poses (N, 3) and directions (N,) from the car to ``start``: the quintic lane change
    when its curvature stays within 0.6 of the car's, else the shortest Reeds-Shepp path
    on 1.3 times the least turning radius (None when there is none)."""
    vehicle = ep.setup.vehicle
    path = quintic_lane_change(ep.pose, start)
    if path is not None and path[2] <= 0.6 * vehicle.max_curvature:
        return path[0], path[1]
    from planners.reeds_shepp import reeds_shepp_shortest

    rs = reeds_shepp_shortest(ep.pose, start, 1.3 * vehicle.min_turning_radius)
    if rs is None:
        return None
    return rs.sample(ep.pose, 0.05)
