"""Slot detection while searching: find a slot on the map, take it once its measurement settles.

The map's rectangles go to :func:`autopark_env.perception.detect_slots` with the planners'
minimum slot sizes (:mod:`planners.slot_geometry`), which also decides parallel /
perpendicular from the parked cars' posture. The nearest slot ahead of the car (or at most
8 m behind: a car starting beside it) is measured
(:func:`agents.policies.expert.slot_estimate.estimate_slot`) and taken once ``confirmations``
measurements in a row put its goal within ``confirm_distance`` and 2 deg of each other, with
a kerb line, a length of at least the minimum and the depth of a car: a slot first seen from
afar, through a few returns, is not acted upon before the car has come close enough to see
it well. A slot that a painted line bounds, or one long enough to span more than one marked
bay, is not taken before the sensor has passed its far end (:func:`unseen_lines`): seen from
afar, a line on the ground falls between the LiDAR's rings, and behind a parked car it lies
in the car's shadow, so a line inside the slot may not show until the sensor is beside it.
The row goes on as far as its painted lines (:func:`_extend_row`).

While the car drives to the start point the slot taken is looked at again (:func:`recheck`),
and measured again when the car stands there (:func:`not_parkable`); one that turns out to
hold an obstacle (a car hidden behind its longer neighbours when seen from afar) or to be
shorter than the minimum is given up (:func:`give_up`), not taken again, and the search
goes on. The minimum is
the one-manoeuvre minimum of the slot's kind (eq 3, eq 6; eq 8 for a bay off
an aisle too narrow for eq 6's exit, :func:`~.start_point.one_manoeuvre_minimum`) less
``slot_tolerance``, the measurement's error: a gap shorter than that is too small, and the
car drives on past it.
"""

from __future__ import annotations

import math

import numpy as np

from agents.policies.expert.episode import Episode, Search, Setup
from agents.policies.expert.lidar_map import RowFrame
from agents.policies.expert.slot_estimate import (
    SlotEstimate,
    estimate_slot,
    intruders,
    line_bounds,
)
from agents.policies.expert.start_point import one_manoeuvre_minimum
from autopark_env.geometry import wrap_angle
from autopark_env.scene import Slot

__all__ = [
    "detect",
    "implausible",
    "occupied",
    "not_parkable",
    "recheck",
    "measure_again",
    "unseen_lines",
    "give_up",
]


def detect(ep: Episode, rects: np.ndarray, row: RowFrame) -> bool:
    """Measure the nearest slot ahead on the map's ``rects`` (k, 5), bounded by them and,
    once the kerb line is fitted, by the painted lines across the row
    (:func:`~.slot_estimate.line_bounds`); True when it is taken (then it is
    ``ep.estimate``)."""
    lines = np.zeros((0, 5)) if ep.search.row is None else line_bounds(ep.map, rects, row)
    _extend_row(ep.search, lines, row)
    slot = _nearest_ahead(ep, np.vstack([rects, lines]), row)
    estimate = None if slot is None else _measure(ep, rects, lines, slot)
    if estimate is None:
        ep.search.candidate, ep.search.agreeing = None, 0
        return False
    if not _agrees(ep.search, estimate, ep.setup):
        return False
    ep.estimate = estimate
    ep.taken.append(estimate)
    ep.event(
        f"slot: {slot.kind}, {estimate.slot.length:.2f} x {estimate.slot.depth:.2f} m, "
        f"kerb {'seen' if estimate.kerb_seen else 'not seen'}"
    )
    return True


def implausible(setup: Setup, estimate: SlotEstimate) -> str:
    """Why a measured slot cannot be the real thing yet ('' when it can)."""
    v, slot = setup.vehicle, estimate.slot
    if not estimate.kerb_seen:
        return "without a kerb line"
    least = one_manoeuvre_minimum(setup, estimate)
    if slot.length < least - setup.config.slot_tolerance:
        aisle = estimate.aisle_width
        where = (
            f" for the {aisle:.2f} m aisle"
            if aisle is not None and slot.kind == "perpendicular"
            else ""
        )
        return f"{slot.length:.2f} m long, under the minimum {least:.2f} m{where}"
    need = v.width + 0.2 if slot.kind == "parallel" else v.length + 0.2
    # An angled bay holds the car along its axis where the car's strip spans the row.
    along = slot.depth
    if slot.kind == "angled":
        along = slot.depth / math.sin(slot.angle) - v.width * abs(slot.shear)
    if along < need:
        return f"{slot.depth:.2f} m deep, too shallow for the car"
    return ""


def occupied(rects: np.ndarray, estimate: SlotEstimate) -> str:
    """Why the estimated slot is not free ('' when it is): a rectangle of ``rects`` (k, 5)
    reaches into it (:func:`~.slot_estimate.intruders`)."""
    inside = intruders(rects, estimate)
    if len(inside) == 0:
        return ""
    r = rects[inside[0]]
    return f"holding an obstacle ({r[3]:.2f} x {r[4]:.2f} m at {r[0]:.2f}, {r[1]:.2f})"


LONG_SLOT = 1.6
"""A slot longer than this many times the minimum of its kind (eq 3, eq 6) may span more
than one marked bay (:func:`unseen_lines`): a narrow bay and the free one of the painted
family make at least 1.74 times it. The other families' free slots are at most 1.47 times it
(bays of 1.8 car widths)."""


def unseen_lines(ep: Episode, estimate: SlotEstimate, lines: np.ndarray) -> str:
    """Why a slot may still hold a painted line not seen yet ('' when it may not): one of
    the painted ``lines`` (m, 5) bounds it, or it is longer than ``LONG_SLOT`` times the
    minimum, and the sensor has not passed its far end along the row."""
    slot = estimate.slot
    bounded = any(
        np.array_equal(line, side) for line in lines for side in (estimate.before, estimate.after)
    )
    if not bounded and (
        slot.kind == "angled"  # its lines run along its sides: none may lie inside it
        or slot.length <= LONG_SLOT * ep.setup.min_slot_length[slot.kind]
    ):
        return ""
    lc, (x, y, yaw) = ep.setup.lidar, ep.pose
    sensor = np.array(
        [
            x + math.cos(yaw) * lc.mount_x - math.sin(yaw) * lc.mount_y,
            y + math.sin(yaw) * lc.mount_x + math.cos(yaw) * lc.mount_y,
        ]
    )
    far_end = float(estimate.row.to_row(np.array([slot.x, slot.y]))[0]) + slot.length / 2
    if float(estimate.row.to_row(sensor)[0]) >= far_end:
        return ""
    why = "bounded by a painted line" if bounded else f"{slot.length:.2f} m long"
    return f"{why}, its far end not passed yet"


def not_parkable(setup: Setup, estimate: SlotEstimate, rects: np.ndarray) -> str:
    """Why a slot taken, measured again as ``estimate``, is no slot after all ('' when it
    still is one): shorter than the minimum less ``slot_tolerance``, or holding one of
    ``rects`` (k, 5)."""
    least = one_manoeuvre_minimum(setup, estimate)
    if estimate.slot.length < least - setup.config.slot_tolerance:
        return f"{estimate.slot.length:.2f} m long, under the minimum {least:.2f} m"
    return occupied(rects, estimate)


def recheck(ep: Episode) -> str:
    """Why the slot taken, seen again on the map as it is now, is no slot after all ('' when
    it may still be one): holding an obstacle (:func:`occupied`, measured afresh;
    ``ep.estimate`` is left as it is).

    Its length is checked again only at the start point (:func:`not_parkable`): seen from
    afar, a bay's depth, and with it the aisle in front of it and eq 8's minimum, may still
    be off by half a metre.
    """
    rects = ep.map.rectangles()
    try:
        estimate = measure_again(ep, rects)
    except ValueError:
        return ""
    return occupied(rects, estimate)


def measure_again(ep: Episode, rects: np.ndarray) -> SlotEstimate:
    """The slot taken (``ep.estimate``) measured on the map as it is now, between the map's
    ``rects`` (k, 5) and, when its row is the kerb line, the painted lines across the row
    (:func:`~.slot_estimate.line_bounds`).

    A line seen since the slot was taken (seen from afar, a line on the ground ahead falls
    between the LiDAR's rings) may lie inside it: the slot is then the first of its parts in
    the search direction that is at least the minimum less ``slot_tolerance`` (the longest
    when none is), as a driver takes the first marked bay that is large enough. Raises
    ``ValueError`` as :func:`~.slot_estimate.estimate_slot` does.
    """
    estimate, slot, lines = ep.estimate, ep.estimate.slot, None
    if estimate.kerb_seen:
        lines = line_bounds(ep.map, rects, estimate.row)
        slot = _first_part(ep.setup, estimate, lines)
    return _estimate(ep, rects, slot, lines)


def _first_part(setup: Setup, estimate: SlotEstimate, lines: np.ndarray) -> Slot:
    """``estimate.slot`` cut by the thin rectangles ``lines`` (m, 5) that lie inside it:
    its first part along the row at least the minimum less ``slot_tolerance`` long, or its
    longest part (the slot itself when no line lies inside)."""
    row, slot = estimate.row, estimate.slot
    if slot.kind == "angled":
        return slot  # its lines run along the bays: bay_lines reads lines across the row only
    u_mid, v_mid = (float(c) for c in row.to_row(np.array([slot.x, slot.y])))
    s0, s1 = u_mid - slot.length / 2, u_mid + slot.length / 2
    u = row.to_row(lines[:, :2])[:, 0] if len(lines) else np.zeros(0)
    half = lines[:, 3] / 2 if len(lines) else np.zeros(0)
    inside = (u - half > s0 + 0.05) & (u + half < s1 - 0.05)
    if not np.any(inside):
        return slot
    order = np.argsort(u[inside])
    cuts = np.column_stack([(u - half)[inside][order], (u + half)[inside][order]])
    parts = list(zip([s0, *cuts[:, 1]], [*cuts[:, 0], s1], strict=True))
    least = setup.min_slot_length[slot.kind] - setup.config.slot_tolerance
    a, b = next(((a, b) for a, b in parts if b - a >= least), max(parts, key=lambda p: p[1] - p[0]))
    centre = row.to_world(np.array([(a + b) / 2, v_mid]))
    return Slot(float(centre[0]), float(centre[1]), slot.yaw, float(b - a), slot.depth, slot.kind)


def give_up(ep: Episode, why: str) -> None:
    """Forget the slot taken (it is not taken again) and search on: phase 'search', the
    row's end to be measured anew from the map before the search may end."""
    ep.event(f"slot given up: {why}; searching on")
    ep.search.given_up.append(np.array([ep.estimate.slot.x, ep.estimate.slot.y]))
    ep.search.candidate, ep.search.agreeing = None, 0
    ep.search.row_end = None
    ep.estimate = None
    ep.parking_started_time_s = None
    ep.planned_path = None
    ep.phase = "search"


def _extend_row(search: Search, lines: np.ndarray, row: RowFrame) -> None:
    """The row goes on as far as its painted lines (empty marked bays past its last car):
    extend the row's seen end to the farthest of ``lines`` (m, 5)."""
    if len(lines):
        end = float(row.to_row(lines[:, :2])[:, 0].max())
        search.row_end = end if search.row_end is None else max(search.row_end, end)


def _nearest_ahead(ep: Episode, rects: np.ndarray, row: RowFrame) -> Slot | None:
    from autopark_env.perception import detect_slots

    tolerance = ep.setup.config.slot_tolerance
    least = {kind: length - tolerance for kind, length in ep.setup.min_slot_length.items()}
    # The kerb line's direction, once fitted, tells an angled row (its cars at 25-78 deg).
    row_direction = None if ep.search.row is None else row.yaw
    slots = detect_slots(rects, ep.pose, least, row_direction=row_direction)
    ego_u = row.to_row(ep.pose[None, :2])[0, 0]
    given_up = ep.search.given_up
    ahead = [
        s
        for s in slots
        if row.to_row(np.array([s.x, s.y]))[0] > ego_u - 8.0
        and not any(math.hypot(s.x - c[0], s.y - c[1]) < 1.0 for c in given_up)
    ]
    if not ahead:
        return None
    return min(ahead, key=lambda s: row.to_row(np.array([s.x, s.y]))[0])


def _measure(ep: Episode, rects: np.ndarray, lines: np.ndarray, slot: Slot) -> SlotEstimate | None:
    """The slot's estimate between the map's ``rects`` (k, 5) and the painted ``lines``
    (m, 5), or None (noted) while it is not measurable, implausible or holding one of
    ``rects``."""
    try:
        estimate = _estimate(ep, rects, slot, lines)
    except ValueError as exc:
        ep.note_once(f"slot not measurable yet ({exc}); still looking")
        return None
    problem = (
        implausible(ep.setup, estimate)
        or occupied(rects, estimate)
        or unseen_lines(ep, estimate, lines)
    )
    if problem:
        # Seen from afar a row shows only its cars' ends: keep driving and looking.
        ep.note_once(f"slot {problem}; still looking")
        return None
    return estimate


def _agrees(search: Search, estimate: SlotEstimate, setup: Setup) -> bool:
    """Count ``estimate`` against the last candidate; True at ``confirmations`` in a row."""
    cfg = setup.config
    last = search.candidate
    if (
        last is not None
        and last.slot.kind == estimate.slot.kind
        and math.hypot(*(estimate.goal[:2] - last.goal[:2])) < cfg.confirm_distance
        and abs(wrap_angle(estimate.goal[2] - last.goal[2])) < math.radians(2.0)
    ):
        search.agreeing += 1
    else:
        search.agreeing = 1
    search.candidate = estimate
    return search.agreeing >= cfg.confirmations


def _estimate(ep: Episode, rects: np.ndarray, slot, lines):
    """:func:`estimate_slot` of ``slot`` on the episode's map, seeded by its step count."""
    return estimate_slot(
        ep.map,
        rects,
        slot,
        ep.setup.vehicle,
        rng=np.random.default_rng(ep.steps),
        aisle_reach=ep.setup.config.plan_half_length,
        lines=lines,
    )
