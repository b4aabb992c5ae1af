"""Slot detection while searching: find a slot on the map, take it once its measurement settles.

The map's rectangles go to :func:`autopark_env.perception.detect_slots` with the planners'
minimum slot sizes (:mod:`planners.slot_geometry`), which also decides parallel /
perpendicular from the parked cars' posture. The nearest slot ahead of the car (or at most
8 m behind: a car starting beside it) is measured
(:func:`agents.policies.expert.slot_estimate.estimate_slot`) and taken once ``confirmations``
measurements in a row put its goal within ``confirm_distance`` and 2 deg of each other, with
a kerb line, a length of at least the minimum and the depth of a car: a slot first seen from
afar, through a few returns, is not acted upon before the car has come close enough to see
it well.
"""

from __future__ import annotations

import math

import numpy as np

from agents.policies.expert.episode import Episode, Search, Setup
from agents.policies.expert.lidar_map import RowFrame
from agents.policies.expert.slot_estimate import SlotEstimate, estimate_slot
from autopark_env.geometry import wrap_angle
from autopark_env.scene import Slot

__all__ = ["detect", "implausible"]


def detect(ep: Episode, rects: np.ndarray, row: RowFrame) -> bool:
    """Measure the nearest slot ahead on the map's ``rects`` (k, 5); True when it is taken
    (then it is ``ep.estimate``)."""
    slot = _nearest_ahead(ep, rects, row)
    estimate = None if slot is None else _measure(ep, rects, slot)
    if estimate is None:
        ep.search.candidate, ep.search.agreeing = None, 0
        return False
    if not _agrees(ep.search, estimate, ep.setup):
        return False
    ep.estimate = estimate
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
    if slot.length < setup.min_slot_length[slot.kind]:
        return f"{slot.length:.2f} m long, under the minimum"
    need = v.length + 0.2 if slot.kind == "perpendicular" else v.width + 0.2
    if slot.depth < need:
        return f"{slot.depth:.2f} m deep, too shallow for the car"
    return ""


def _nearest_ahead(ep: Episode, rects: np.ndarray, row: RowFrame) -> Slot | None:
    from autopark_env.perception import detect_slots

    slots = detect_slots(rects, ep.pose, ep.setup.min_slot_length)
    ego_u = row.to_row(ep.pose[None, :2])[0, 0]
    ahead = [s for s in slots if row.to_row(np.array([s.x, s.y]))[0] > ego_u - 8.0]
    if not ahead:
        return None
    return min(ahead, key=lambda s: row.to_row(np.array([s.x, s.y]))[0])


def _measure(ep: Episode, rects: np.ndarray, slot: Slot) -> SlotEstimate | None:
    """The slot's estimate, or None (noted) while it is not measurable or implausible."""
    try:
        estimate = estimate_slot(
            ep.map, rects, slot, ep.setup.vehicle, rng=np.random.default_rng(ep.steps)
        )
    except ValueError as exc:
        ep.note_once(f"slot not measurable yet ({exc}); still looking")
        return None
    problem = implausible(ep.setup, estimate)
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
