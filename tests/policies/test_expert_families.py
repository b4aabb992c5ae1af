"""The expert on the scene families' cases, on synthetic maps: too-small gaps, a car hidden
in a gap, and bays off an aisle too narrow for eq 6's exit (Fig 3b, eq 7-8)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.policies.expert import ExpertAgent
from agents.policies.expert.detect import detect, give_up, recheck
from agents.policies.expert.lidar_map import RowFrame
from agents.policies.expert.plan import planner_target
from agents.policies.expert.slot_estimate import SlotEstimate
from agents.policies.expert.start_point import one_manoeuvre_minimum, perpendicular_manoeuvre
from autopark_env import DEFAULT_CAR
from autopark_env.geometry import pose_from_body_center, rectangle_polygon
from autopark_env.scene import Slot
from planners.slot_geometry import min_parallel_slot, min_perpendicular_slot

ROW = RowFrame(0.0, 0.0, 0.0)
"""The kerb face along y = 0, the row at y > 0, the aisle beyond it."""


def _outline(cx, cy, yaw, length, width, heights=(0.5, 1.0), step=0.02):
    """Points (n, 3) ``x, y, height`` on the four sides of a rectangle, at each height."""
    corners = rectangle_polygon(cx, cy, yaw, length, width)
    pts = []
    for a, b in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        n = max(2, int(np.hypot(*(b - a)) / step))
        t = np.linspace(0.0, 1.0, n)[:, None]
        pts.append(a + t * (b - a))
    xy = np.concatenate(pts)
    return np.concatenate([np.column_stack([xy, np.full(len(xy), h)]) for h in heights])


def _kerb(x0, x1):
    """The kerb's face (y = 0) and top (0.3 m behind it) at kerb height."""
    x = np.arange(x0, x1, 0.02)
    face = np.column_stack([x, np.zeros_like(x), np.full_like(x, 0.1)])
    top = np.column_stack([x, np.full_like(x, -0.15), np.full_like(x, 0.15)])
    return np.concatenate([face, top])


def _episode(points, ego):
    """An expert episode whose map holds ``points`` (n, 3: x, y, height) seen from the car
    at rear-axle pose ``ego`` (x, y, 0), with a kerb line."""
    agent = ExpertAgent({"perception": "lidar"}, seed=0)
    ep = agent.episode
    ep.pose = np.array(ego, dtype=float)
    _see(ep, points)
    return ep


def _see(ep, points):
    """Add ``points`` (n, 3: x, y, height) to the map as one scan from the car's pose."""
    sensor = (ep.pose[0] + 1.0, ep.pose[1], 2.0, 0.0)
    scan = np.column_stack(
        [
            points[:, 0] - sensor[0],
            points[:, 1] - sensor[1],
            points[:, 2] - 2.0,
            np.full(len(points), 0.3),
        ]
    )
    assert ep.map.add_scan(scan, sensor)


def _take(ep, tries=6):
    """Run the detection on the map as the search does; the slot taken, or None."""
    for step in range(tries):
        ep.steps = 3 * (step + 1)
        if detect(ep, ep.map.rectangles(), ROW):
            return ep.estimate
    return None


def _parallel_row(gaps, x0=0.0):
    """Cars 4.4 x 1.8 m along the kerb with free ``gaps`` between them [m]; their points."""
    pts, x = [], x0
    for gap in (*gaps, None):
        pts.append(_outline(x + 2.2, 1.15, 0.0, 4.4, 1.8))
        if gap is not None:
            x += 4.4 + gap
    return np.concatenate([*pts, _kerb(x0 - 5.0, x + 10.0)]), x + 4.4


def test_detection_passes_a_too_small_parallel_gap_and_takes_the_slot_after_it():
    least = min_parallel_slot(DEFAULT_CAR).length  # 6.02 m, eq 3
    decoy, slot = least - 0.25, least + 0.4
    points, _ = _parallel_row([decoy, 1.0, slot])
    ep = _episode(points, (14.0, 3.8, 0.0))  # the decoy at most 8 m behind: still looked at
    taken = _take(ep)
    assert taken is not None
    centre = 3 * 4.4 + decoy + 1.0 + slot / 2
    assert taken.slot.x == pytest.approx(centre, abs=0.1)
    assert taken.slot.length == pytest.approx(slot, abs=0.1)
    assert ep.taken == [taken]


@pytest.mark.parametrize(("shortfall", "taken"), [(0.25, False), (0.05, True)])
def test_a_gap_just_under_the_minimum_is_taken_within_the_tolerance_only(shortfall, taken):
    # Within slot_tolerance (0.1 m) of eq 3 the gap is a slot, parked in several moves
    # where one does not fit; further under it, too small: the car drives on.
    least = min_parallel_slot(DEFAULT_CAR).length
    points, _ = _parallel_row([least - shortfall])
    ep = _episode(points, (0.0, 3.8, 0.0))
    assert (_take(ep) is not None) == taken
    assert len(ep.taken) == int(taken)


def _perpendicular_row(bay, aisle):
    """Cars 1.8 x 4.5 m reversed into bays (fronts at y = 4.8), a free ``bay`` [m] between
    the second and the third, the opposite row's bumpers ``aisle`` beyond the fronts."""
    xs = [0.0, 2.4, 4.2 + bay, 4.2 + bay + 2.4]
    pts = [_outline(x + 0.9, 2.55, math.pi / 2, 4.5, 1.8) for x in xs]
    for x in np.arange(-6.0, 16.0, 2.4):
        pts.append(_outline(x + 0.9, 4.8 + aisle + 2.25, math.pi / 2, 4.5, 1.8))
    return np.concatenate([*pts, _kerb(-8.0, 18.0)]), 4.2 + bay / 2


@pytest.mark.parametrize(("aisle", "taken"), [(6.5, True), (4.1, False)])
def test_a_bay_narrower_than_eq8_for_the_aisle_is_too_small(aisle, taken):
    # A 2.40 m bay is wider than eq 6's 2.19 m, but off a 4.1 m aisle (4.0 m in the
    # planners' world) eq 8 asks for 2.52 m: the car cannot turn out of it in one move.
    wide = min_perpendicular_slot(DEFAULT_CAR)
    narrow = min_perpendicular_slot(DEFAULT_CAR, aisle_width=aisle - 0.1)
    assert wide.length < 2.4 < narrow.length - 0.1 or aisle > wide.aisle_width
    points, centre = _perpendicular_row(2.4, aisle)
    ep = _episode(points, (-1.0, 4.8 + 1.9, 0.0))
    estimate = _take(ep)
    assert (estimate is not None) == taken
    if taken:
        assert estimate.slot.x == pytest.approx(centre, abs=0.1)
        assert estimate.aisle_width == pytest.approx(aisle, abs=0.1)
    else:
        assert any("under the minimum" in text and "aisle" in text for _, text in ep.events)


def test_a_car_hidden_in_a_bay_is_no_slot():
    # Seen from afar, a car shorter than its neighbours shows only its recessed front: a
    # thin rectangle that the slot detector does not count as part of the row.
    points, centre = _perpendicular_row(3.4, 6.5)
    hidden = _outline(centre, 4.3, 0.0, 1.8, 0.2)
    ep = _episode(np.concatenate([points, hidden]), (-1.0, 4.8 + 1.9, 0.0))
    assert _take(ep) is None
    assert any("holding an obstacle" in text for _, text in ep.events)
    # The same row without it: a bay.
    assert _take(_episode(points, (-1.0, 4.8 + 1.9, 0.0))) is not None


def test_a_slot_found_taken_on_a_closer_look_is_given_up_for_good():
    points, centre = _perpendicular_row(3.4, 6.5)
    ep = _episode(points, (-1.0, 4.8 + 1.9, 0.0))
    first = _take(ep)
    assert first is not None and recheck(ep) == ""
    # Closer, the car hidden in it shows its front: the slot is given up, the search goes on.
    _see(ep, _outline(centre, 4.3, 0.0, 1.8, 0.2))
    why = recheck(ep)
    assert "holding an obstacle" in why
    give_up(ep, why)
    assert ep.phase == "search" and ep.estimate is None and ep.search.row_end is None
    assert len(ep.search.given_up) == 1
    # Never taken again, even where the map would show it free.
    ep.map = _episode(points, tuple(ep.pose)).map
    assert _take(ep) is None
    assert ep.taken == [first]


def _estimate(bay, aisle):
    depth = DEFAULT_CAR.length + 0.6
    slot = Slot(10.0, depth / 2, 0.0, bay, depth, "perpendicular")
    goal = pose_from_body_center((10.0, depth / 2, math.pi / 2), DEFAULT_CAR)
    rect = np.zeros(5)
    return SlotEstimate(slot, goal, ROW, True, None, rect, rect, aisle_width=aisle)


def test_off_a_narrow_aisle_the_expert_aims_at_fig3b_parking_pose():
    setup = ExpertAgent({"perception": "lidar"}).setup
    # A wide aisle: eq 14-18, S centred, the planner aims at the goal itself.
    wide = _estimate(2.8, 6.5)
    assert perpendicular_manoeuvre(setup, wide).park[0] == pytest.approx(10.0)
    target, tail = planner_target(setup, wide, 0)
    assert np.array_equal(target, wide.goal) and tail is None
    assert one_manoeuvre_minimum(setup, wide) == pytest.approx(
        min_perpendicular_slot(DEFAULT_CAR).length
    )
    # A 4.1 m aisle: the turn out of the centre of a 2.8 m bay crosses the far side; S
    # (and the planner's target) move left of centre, along the row only.
    narrow = _estimate(2.8, 4.1)
    m = perpendicular_manoeuvre(setup, narrow)
    assert -0.2 < m.park[0] - 10.0 < -0.02
    target, _ = planner_target(setup, narrow, 0)
    assert target[0] == pytest.approx(m.park[0])
    assert target[1:] == pytest.approx(narrow.goal[1:])
    assert one_manoeuvre_minimum(setup, narrow) == pytest.approx(
        min_perpendicular_slot(DEFAULT_CAR, aisle_width=4.0).length
    )
    # The start point lies inside the aisle the exit was made for.
    top = narrow.slot.depth + 4.1
    y_start = m.start[1] + 0.5 * DEFAULT_CAR.width
    assert y_start < top - 0.1
