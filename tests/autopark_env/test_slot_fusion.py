"""``SlotFusion``: one slot measured over many scans (the env's perceived goal)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopark_env.perception.slot_fusion import FREEZE_RAD, SlotFusion, carry_poses, carry_slot
from autopark_env.scene import Slot

TRUE = Slot(10.0, 1.1, 0.0, 7.0, 2.2, "parallel")
"""A parallel slot from x = 6.5 to 13.5, from the kerb (y = 0) to y = 2.2."""
SENSOR = (10.0, 4.0, 0.0)


def _detection(rng, hidden_back: bool, slot: Slot = TRUE) -> Slot:
    """One scan's measurement of ``slot``: 3 cm noise on every edge, and with the kerb
    hidden the back seen 0.1-0.35 m short (the neighbours' inner edges instead)."""
    u0, u1 = slot.x - slot.length / 2, slot.x + slot.length / 2
    v0, v1 = slot.y - slot.depth / 2, slot.y + slot.depth / 2
    u0, u1, v0, v1 = np.array([u0, u1, v0, v1]) + rng.normal(0.0, 0.03, 4)
    if hidden_back:
        v0 += rng.uniform(0.1, 0.35)
    yaw = slot.yaw + rng.normal(0.0, math.radians(0.5))
    return Slot((u0 + u1) / 2, (v0 + v1) / 2, yaw, u1 - u0, v1 - v0, slot.kind)


def _centre_error(slot: Slot) -> float:
    return math.hypot(slot.x - TRUE.x, slot.y - TRUE.y)


def test_the_fused_slot_beats_every_single_scan_measure():
    rng = np.random.default_rng(0)
    fusion = SlotFusion()
    singles = []
    for i in range(60):
        q = _detection(rng, hidden_back=i % 4 != 0)  # the kerb seen in one scan of four
        singles.append(_centre_error(q))
        fused = fusion.update([q], SENSOR)
    assert _centre_error(fused) < 0.02
    assert np.median(singles) > 0.08
    assert abs(fused.depth - TRUE.depth) < 0.04 and abs(fused.length - TRUE.length) < 0.03


def test_nothing_before_the_first_detection_and_reset_forgets():
    fusion = SlotFusion()
    assert fusion.update([], SENSOR) is None and fusion.slot is None
    first = fusion.update([TRUE], SENSOR)
    assert first == TRUE
    fusion.reset()
    assert fusion.slot is None
    other = Slot(-5.0, 2.7, 0.0, 2.8, 5.4, "perpendicular")
    # A new episode takes its first detection afresh, kind included.
    assert fusion.update([other], (-5.0, 8.0, 0.0)) == other


def test_detections_of_another_kind_or_row_do_not_move_it():
    rng = np.random.default_rng(1)
    fusion = SlotFusion()
    for _ in range(10):
        held = fusion.update([_detection(rng, False)], SENSOR)
    # What the pipeline reports once the car has turned into the slot: the row's cars read
    # as a row of the other kind along the car's heading, metres away (docs/experiments.md).
    turned = Slot(12.0, 6.0, math.pi / 2, 6.6, 2.0, "perpendicular")
    slanted = Slot(10.0, 1.1, math.radians(40.0), 7.0, 2.2, "parallel")
    assert fusion.update([turned, slanted], SENSOR) is held
    # Within the row's direction it is taken.
    again = Slot(10.3, 1.1, math.radians(5.0), 7.0, 2.2, "parallel")
    assert fusion.update([again], SENSOR) != held


def test_no_scan_is_taken_once_the_heading_leaves_the_row():
    fusion = SlotFusion()
    held = fusion.update([TRUE], SENSOR)
    off = Slot(10.5, 1.4, 0.0, 6.0, 2.0, "parallel")
    x, y, _ = SENSOR
    assert fusion.update([off], (x, y, FREEZE_RAD + 0.01)) is held
    assert fusion.update([off], (x, y, -FREEZE_RAD - 0.01)) is held
    assert fusion.update([off], (x, y, FREEZE_RAD - 0.01)) != held
    # The first detection is taken at any heading (a goal as soon as a slot is seen).
    assert SlotFusion().update([TRUE], (x, y, 0.6)) == TRUE


def test_another_gap_is_a_track_of_its_own():
    rng = np.random.default_rng(2)
    fusion = SlotFusion()
    # First only a short gap beside the slot is seen (perpendicular seed 1 000 001 of the
    # main job does that), then the slot itself, nearer the sensor.
    beside = Slot(14.0, 1.1, 0.0, 1.5, 2.2, "parallel")
    for _ in range(5):
        fusion.update([beside], (14.0, 4.0, 0.0))
    for _ in range(20):
        fused = fusion.update([beside, _detection(rng, False)], SENSOR)
    assert _centre_error(fused) < 0.03 and abs(fused.length - TRUE.length) < 0.03
    # Nearest again, the short gap comes back with its own measurements.
    assert fusion.update([beside, TRUE], (14.0, 4.0, 0.0)).length == pytest.approx(1.5)


def test_a_perpendicular_bay_is_as_deep_as_its_lines():
    # The bay: x 3.6..6.4, y 0..5; the scans see the neighbours' fronts at 4.6 only.
    seen = Slot(5.0, 2.3, 0.0, 2.8, 4.6, "perpendicular")
    rng = np.random.default_rng(3)
    fusion = SlotFusion()
    for _ in range(30):
        # Paint returns on the two bay lines (x 3.55 and 6.45) up to somewhere before their
        # far end at 5.0 (a scan's last ring on them), and a line in the aisle ahead.
        reach = rng.uniform(4.8, 5.0)
        ys = np.linspace(0.5, reach, 12)
        lines = np.concatenate([np.column_stack([np.full(12, x), ys]) for x in (3.55, 6.45)])
        aisle = np.column_stack([np.linspace(3.0, 7.0, 10), np.full(10, 7.5)])
        fused = fusion.update([seen], (5.0, 7.5, 0.0), np.vstack([lines, aisle]))
    assert fused.y + fused.depth / 2 == pytest.approx(5.0, abs=0.04)
    assert fused.y - fused.depth / 2 == pytest.approx(0.0, abs=1e-9)
    # Without paint, the neighbours' fronts.
    plain = SlotFusion()
    assert plain.update([seen], (5.0, 7.5, 0.0)) == seen


def test_carried_poses_keep_their_place_relative_to_the_sensor():
    source, target = (1.0, 2.0, 0.3), (1.5, 1.8, 0.5)
    poses = np.array([[4.0, 3.0, 0.1], [-2.0, 5.0, 3.1]])
    out = carry_poses(poses, source, target)

    def relative(p, s):
        dx, dy = p[0] - s[0], p[1] - s[1]
        c, si = math.cos(s[2]), math.sin(s[2])
        return c * dx + si * dy, c * dy - si * dx, math.remainder(p[2] - s[2], 2 * math.pi)

    for p, q in zip(poses, out, strict=True):
        np.testing.assert_allclose(relative(q, target), relative(p, source), atol=1e-12)
    assert -math.pi < out[1, 2] <= math.pi  # 3.1 + 0.2 wrapped
    np.testing.assert_array_equal(poses, [[4.0, 3.0, 0.1], [-2.0, 5.0, 3.1]])  # not modified
    assert carry_slot(TRUE, source, source) == pytest.approx(TRUE)
