"""Proof by simulation of the slot formulas: sweep the exact footprint along the exit.

Obstacles are built here from the formulas' numbers (not from the module's own scene), and
every footprint along the drive-out is tested against them with shapely; "collides" means
the interiors overlap, so a graze counts as free.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from autopark_env.geometry import footprint_polygons, wrap_angle
from autopark_env.scene import Slot
from autopark_env.vehicle_params import DEFAULT_CAR, TPCAP_CAR, VehicleParams
from planners.slot_geometry import (
    drive_segments,
    min_parallel_slot,
    min_perpendicular_slot,
    parallel_exit,
    parallel_parking_poses,
    perpendicular_exit,
    perpendicular_parking_poses,
)

VAN = VehicleParams(
    length=5.4, width=2.0, wheelbase=3.3, front_overhang=1.0, rear_overhang=1.1, max_steer=0.6
)
"""An invented long van with a modest lock."""
CITY = VehicleParams(
    length=3.0, width=1.6, wheelbase=2.0, front_overhang=0.55, rear_overhang=0.45, max_steer=0.7
)
"""An invented city car with a tight lock."""
VEHICLES = [DEFAULT_CAR, TPCAP_CAR, VAN, CITY]
IDS = ["default", "tpcap", "van", "city"]
L_S = 0.2


def _box(x0, x1, y0, y1):
    return shapely.box(x0, y0, x1, y1)


def _hits(poses, vehicle, obstacles) -> bool:
    """Whether the interior of any footprint along ``poses`` overlaps an obstacle."""
    polys = shapely.polygons(footprint_polygons(poses, vehicle))
    return any(np.any(shapely.relate_pattern(polys, ob, "T********")) for ob in obstacles)


# ------------------------------------------------------------------------- parallel
def _parallel_world(vehicle, length, depth, front_shift=0.0):
    """Kerb at y = 0, slot [0, length] x [0, depth], cars behind and ahead of it at full depth."""
    return [
        _box(-30.0, 40.0, -1.0, 0.0),  # kerb
        _box(-6.0, 0.0, 0.0, depth),  # car behind the slot
        _box(length + front_shift, length + 6.0, 0.0, depth),  # car ahead
    ]


def _parallel_sweep(vehicle, length, depth):
    slot = Slot(length / 2, depth / 2, 0.0, length, depth, "parallel")
    return parallel_exit(slot, vehicle, L_S).sample(step=0.005)[0]


@pytest.mark.parametrize("extra_depth", [0.0, 0.3], ids=["eq1-depth", "deeper"])
@pytest.mark.parametrize("vehicle", VEHICLES, ids=IDS)
def test_parallel_minimum_is_free_and_tight(vehicle, extra_depth):
    depth = vehicle.width + 2 * L_S + extra_depth
    size = min_parallel_slot(vehicle, L_S, depth=depth if extra_depth else None)
    assert size.depth == pytest.approx(depth)  # eq 1 when not deeper
    poses = _parallel_sweep(vehicle, size.length, size.depth)
    assert not _hits(poses, vehicle, _parallel_world(vehicle, size.length, size.depth))
    # The car ahead 2 cm closer: the same exit hits it.
    assert _hits(poses, vehicle, _parallel_world(vehicle, size.length, size.depth, -0.02))
    # The true minimum, by bisection over swept slots, lies within 1 cm of the formula.
    lo, hi = size.length - 0.5, size.length + 0.5
    while hi - lo > 1e-3:
        mid = (lo + hi) / 2
        if _hits(_parallel_sweep(vehicle, mid, size.depth), vehicle,
                 _parallel_world(vehicle, mid, size.depth)):  # fmt: skip
            lo = mid
        else:
            hi = mid
    assert abs(hi - size.length) < 0.01


@pytest.mark.parametrize("vehicle", VEHICLES, ids=IDS)
def test_parallel_minimum_without_margin(vehicle):
    # l_s = 0: the parked car's flank lies on the depth line and the final straight runs
    # along the top edge of the car ahead. That is a graze, not a hit: the minimum is eq 3's
    # (5.72 m for the default car), not the end of the straight (13.16 m before the fix).
    v = vehicle
    size = min_parallel_slot(v, 0.0)
    assert size.depth == pytest.approx(v.width)  # eq 1 with l_s = 0
    r = v.min_turning_radius
    eq3 = v.rear_overhang + math.sqrt(2 * r * v.width + (v.length - v.rear_overhang) ** 2)
    if vehicle in (DEFAULT_CAR, TPCAP_CAR):
        assert size.length == pytest.approx(eq3, abs=1e-3)
    assert size.length < v.length + 2 * r  # far below the straight's end in any case
    slot = Slot(size.length / 2, size.depth / 2, 0.0, size.length, size.depth, "parallel")
    poses = parallel_exit(slot, v, 0.0).sample(step=0.005)[0]
    # The cars only: without a margin the rear corner swings over the kerb (by
    # hypot(R + W/2, L_ro) - (R + W/2), 4-8 cm here), which l_s is there to absorb. The
    # car touches both cars (bumper to bumper behind, flank along the top ahead): they are
    # kept 1 nm away, so that rounding does not count as a hit.
    top, gap = size.depth - 1e-9, 1e-9
    behind = _box(-6.0, -gap, 0.0, top)
    assert not _hits(poses, v, [behind, _box(size.length + gap, size.length + 6.0, 0.0, top)])
    assert _hits(poses, v, [_box(size.length - 0.02, size.length + 6.0, 0.0, top)])


@pytest.mark.parametrize("vehicle", [DEFAULT_CAR, TPCAP_CAR], ids=["default", "tpcap"])
@pytest.mark.parametrize("l_s", [0.1, 0.2, 0.3])
def test_parallel_eq3_closed_form(vehicle, l_s):
    # Eq 3 as printed: for ordinary cars the contact with the car ahead is on the first arc.
    v = vehicle
    r = v.min_turning_radius
    eq3 = (
        v.rear_overhang
        + l_s
        + math.sqrt((2 * r - l_s) * (v.width + l_s) + (v.length - v.rear_overhang) ** 2)
    )
    assert min_parallel_slot(v, l_s).length == pytest.approx(eq3, abs=1e-9)


def test_parallel_poses_match_the_paper():
    v = DEFAULT_CAR
    size = min_parallel_slot(v, L_S)
    slot = Slot(10.0 + size.length / 2, size.depth / 2, 0.0, size.length, size.depth, "parallel")
    start, park = parallel_parking_poses(slot, v, L_S)
    assert park[0] == pytest.approx(10.0 + v.rear_overhang + L_S)  # eq 10
    assert park[1] == pytest.approx(size.depth / 2)  # eq 11
    assert park[2] == pytest.approx(0.0)
    # Eq 13 with the minimum depth: one slot depth out; eq 12 corrected: 2 R sin(alpha) ahead,
    # plus one car length.
    assert start[1] - park[1] == pytest.approx(size.depth)
    r = v.min_turning_radius
    alpha = math.acos(1 - size.depth / (2 * r))
    assert start[0] - park[0] == pytest.approx(2 * r * math.sin(alpha) + v.length)
    assert start[2] == pytest.approx(0.0, abs=1e-12)


def test_parallel_poses_follow_a_rotated_slot():
    v = DEFAULT_CAR
    a = 0.7
    slot0 = Slot(0.0, 0.0, 0.0, 7.0, 2.3, "parallel")
    slot1 = Slot(3.0, -2.0, a, 7.0, 2.3, "parallel")
    s0, p0 = parallel_parking_poses(slot0, v)
    s1, p1 = parallel_parking_poses(slot1, v)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    for q0, q1 in ((s0, s1), (p0, p1)):
        np.testing.assert_allclose(rot @ q0[:2] + [3.0, -2.0], q1[:2], atol=1e-9)
        assert wrap_angle(q1[2] - q0[2] - a) == pytest.approx(0.0, abs=1e-9)


def test_exit_is_drivable_and_ends_at_start():
    v = TPCAP_CAR
    slot = Slot(0.0, 0.0, 0.3, 7.0, 2.4, "parallel")
    m = parallel_exit(slot, v)
    poses, dirs = m.sample(step=0.05)
    np.testing.assert_allclose(poses[0], m.park)
    np.testing.assert_allclose(poses[-1], m.start, atol=1e-9)
    assert np.all(dirs == 1)
    step = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    assert step.max() <= 0.05 + 1e-9
    kappa = np.abs(wrap_angle(np.diff(poses[:, 2]))) / step
    assert kappa.max() <= v.max_curvature * (1 + 1e-4)  # chord vs arc: (k s)^2 / 24


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="safety"):
        min_parallel_slot(DEFAULT_CAR, -0.1)
    with pytest.raises(ValueError, match="depth"):
        min_parallel_slot(DEFAULT_CAR, 0.2, depth=DEFAULT_CAR.width)
    with pytest.raises(ValueError, match="vehicle"):
        min_parallel_slot("car")
    with pytest.raises(ValueError, match="cannot hold"):
        parallel_exit(Slot(0, 0, 0, 4.0, 2.2, "parallel"), DEFAULT_CAR)
    with pytest.raises(ValueError, match="cannot hold"):
        perpendicular_exit(Slot(0, 0, 0, 1.5, 5.0, "perpendicular"), DEFAULT_CAR)
    with pytest.raises(ValueError, match="too narrow"):
        min_perpendicular_slot(DEFAULT_CAR, aisle_width=1.0)
    with pytest.raises(ValueError, match="step"):
        drive_segments((0, 0, 0), ((0.0, 1.0),), step=0.0)


# -------------------------------------------------------------------- perpendicular
def _perp_world(u_left, u_right, depth, aisle):
    """Bay back at y = 0, neighbours left of ``u_left`` and right of ``u_right``, wall across."""
    return [
        _box(-30.0, 30.0, -1.0, 0.0),  # kerb / wall behind the bays
        _box(u_left - 6.0, u_left, 0.0, depth),
        _box(u_right, u_right + 6.0, 0.0, depth),
        _box(-30.0, 30.0, depth + aisle, depth + aisle + 1.0),  # across the aisle
    ]


@pytest.mark.parametrize("vehicle", VEHICLES, ids=IDS)
def test_perpendicular_wide_aisle_minimum(vehicle):
    size = min_perpendicular_slot(vehicle, L_S)
    assert size.depth == pytest.approx(vehicle.length + L_S)  # eq 5
    assert size.length >= vehicle.width + 2 * L_S - 1e-12  # eq 6 (more if the rear swings wider)
    slot = Slot(0.0, size.depth / 2, 0.0, size.length, size.depth, "perpendicular")
    m = perpendicular_exit(slot, vehicle, L_S)
    x_s = float(m.park[0])
    poses = m.sample(step=0.005)[0]
    # Parked pose: l_s from the back and the sides (eq 5, 6, 14, 15).
    body = footprint_polygons(m.park, vehicle)[0]
    assert body[:, 1].min() == pytest.approx(L_S)
    assert body[:, 1].max() == pytest.approx(size.depth)
    assert body[:, 0].min() - (-size.length / 2) >= L_S - 1e-9
    world = _perp_world(-size.length / 2, size.length / 2, size.depth, size.aisle_width)
    assert not _hits(poses, vehicle, world)
    # The far side 2 cm nearer: the outer front corner hits it.
    near = _perp_world(-size.length / 2, size.length / 2, size.depth, size.aisle_width - 0.02)
    assert _hits(poses, vehicle, near)
    # The straight run (corrected eq 18) 2 cm shorter: the inner flank hits the right
    # neighbour's corner.
    (_, l_z), arc, tail = m.segments
    assert l_z > 0.02
    short = drive_segments(m.park, ((0.0, l_z - 0.02), arc, tail), step=0.005)[0]
    assert _hits(short, vehicle, world)
    assert x_s == pytest.approx(0.0)


@pytest.mark.parametrize("vehicle", VEHICLES, ids=IDS)
def test_perpendicular_narrow_aisle_minimum(vehicle):
    wide = min_perpendicular_slot(vehicle, L_S)
    aisle = wide.aisle_width - 0.6
    size = min_perpendicular_slot(vehicle, L_S, aisle_width=aisle)
    assert size.length > wide.length + 0.05
    slot = Slot(0.0, size.depth / 2, 0.0, size.length, size.depth, "perpendicular")
    m = perpendicular_exit(slot, vehicle, L_S, aisle_width=aisle)
    poses = m.sample(step=0.005)[0]
    world = _perp_world(-size.length / 2, size.length / 2, size.depth, aisle)
    assert not _hits(poses, vehicle, world)
    # Corrected eq 8: the right neighbour 2 cm closer is hit by the inner flank.
    closer = _perp_world(-size.length / 2, size.length / 2 - 0.02, size.depth, aisle)
    assert _hits(poses, vehicle, closer)
    # The far side 2 cm nearer is hit by the outer front corner.
    assert _hits(poses, vehicle, _perp_world(-size.length / 2, size.length / 2, size.depth,
                                             aisle - 0.02))  # fmt: skip
    # A bay 2 cm narrower is refused for this aisle.
    with pytest.raises(ValueError, match="too narrow"):
        perpendicular_exit(Slot(0.0, size.depth / 2, 0.0, size.length - 0.02, size.depth,
                                "perpendicular"), vehicle, L_S, aisle_width=aisle)  # fmt: skip


@pytest.mark.parametrize("vehicle", VEHICLES, ids=IDS)
def test_perpendicular_narrow_aisle_exit_parks_as_near_the_centre_as_it_can(vehicle):
    # A bay wider than eq 8's minimum for the aisle, narrower than a turn from its centre
    # needs: S moves left of centre by the least shift that lets the turn out (Fig 3b).
    wide = min_perpendicular_slot(vehicle, L_S)
    aisle = wide.aisle_width - 0.4
    length = min_perpendicular_slot(vehicle, L_S, aisle_width=aisle).length + 0.1
    depth = wide.depth
    slot = Slot(0.0, depth / 2, 0.0, length, depth, "perpendicular")
    m = perpendicular_exit(slot, vehicle, L_S, aisle_width=aisle)
    u_s = float(m.park[0])
    assert u_s < -0.01
    poses = m.sample(step=0.005)[0]
    assert not _hits(poses, vehicle, _perp_world(-length / 2, length / 2, depth, aisle))
    # Any nearer the centre and the turn hits: the right neighbour 2 cm closer to S, or the
    # far side of the aisle 2 cm nearer.
    assert _hits(poses, vehicle, _perp_world(-length / 2, length / 2 - 0.02, depth, aisle))
    assert _hits(poses, vehicle, _perp_world(-length / 2, length / 2, depth, aisle - 0.02))
    # Without the aisle, S is centred (eq 14) and that exit crosses the far side.
    centred = perpendicular_exit(slot, vehicle, L_S)
    assert centred.park[0] == pytest.approx(0.0)
    far_side = [_box(-30.0, 30.0, depth + aisle, depth + aisle + 1.0)]
    assert _hits(centred.sample(step=0.005)[0], vehicle, far_side)


def test_eq8_as_printed_is_the_contact_at_45_degrees():
    # Eq 8 reads W_p2 = hypot(R + W/2, L_ro) - (2 sqrt(2) R - W) / 4. The corrected eq 8 at
    # the aisle where the neighbour's corner B meets the inner circle at 45 deg gives the
    # printed formula with sqrt(2) W for W (l_s = 0, the rear corner's swing binding).
    v = DEFAULT_CAR
    r, w = v.min_turning_radius, v.width
    r_in = r - w / 2
    r_fo = math.hypot(r + w / 2, v.wheelbase + v.front_overhang)
    r_ro = math.hypot(r + w / 2, v.rear_overhang)
    assert r_ro - r > w / 2  # the rear corner's swing, not W/2, bounds the left side
    size = min_perpendicular_slot(v, 0.0, aisle_width=r_fo - r_in / math.sqrt(2))
    assert size.length == pytest.approx(r_ro - (2 * math.sqrt(2) * r - math.sqrt(2) * w) / 4)
    assert size.length - (r_ro - (2 * math.sqrt(2) * r - w) / 4) > 0.15  # the misprint


def test_perpendicular_poses_match_the_paper():
    v = DEFAULT_CAR
    slot = Slot(5.0, 2.75, 0.0, 2.6, 5.5, "perpendicular")
    start, park = perpendicular_parking_poses(slot, v, L_S)
    assert park[0] == pytest.approx(5.0)  # eq 14: centred
    assert park[1] == pytest.approx(v.rear_overhang + L_S)  # eq 15
    assert park[2] == pytest.approx(math.pi / 2)
    m = perpendicular_exit(slot, v, L_S)
    l_z = m.segments[0][1]
    r = v.min_turning_radius
    assert start[0] == pytest.approx(park[0] + r + v.length)  # eq 16 plus the run of L
    assert start[1] == pytest.approx(park[1] + r + l_z)  # eq 17
    assert start[2] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("vehicle", VEHICLES, ids=IDS)
def test_parallel_numeric_fallback_agrees_with_eq3(vehicle):
    # The exact-sweep fallback (used when eq 3's contact assumptions fail) gives the same
    # front edge as eq 3 wherever eq 3 holds.
    from planners.slot_geometry import (
        _max_reach_below,
        _parallel_lateral_offset,
        _parallel_segments,
    )

    size = min_parallel_slot(vehicle, L_S)
    park = np.array([vehicle.rear_overhang + L_S, size.depth / 2, 0.0])
    segs = _parallel_segments(vehicle, _parallel_lateral_offset(vehicle, L_S, size.depth))
    poses = drive_segments(park, segs, step=5e-4)[0]
    assert _max_reach_below(poses, vehicle, size.depth) == pytest.approx(size.length, abs=1e-3)


# ------------------------------------------------------------------------------ angled
def _angled_row(slot) -> list:
    """The worst-case row beside an angled bay, built here from the bay's parallelogram
    (world frame): its neighbours' bays, each the bay shifted one bay along the row, every
    point of them up to the aisle edge taken (shapely)."""
    bay = shapely.Polygon(slot.polygon())
    c, s = math.cos(slot.yaw), math.sin(slot.yaw)
    out = []
    for k in (-3, -2, -1, 1, 2, 3):
        shift = k * slot.length
        out.append(shapely.affinity.translate(bay, shift * c, shift * s))
    return out


def test_angled_minimum_at_a_right_angle_is_the_perpendicular_one():
    from planners.slot_geometry import angled_exit, min_angled_slot

    for vehicle in VEHICLES:
        perp = min_perpendicular_slot(vehicle, L_S)
        angled = min_angled_slot(vehicle, math.pi / 2, L_S)
        assert angled.length == pytest.approx(perp.length, abs=1e-9) or perp.length > (
            vehicle.width + 2 * L_S
        )
        assert angled.depth == pytest.approx(perp.depth, abs=1e-9)
        slot = Slot(0.0, 0.0, 0.0, perp.length, perp.depth, "angled", math.pi / 2)
        straight = angled_exit(slot, vehicle, L_S, resolution=1e-5).segments[0][1]
        eq18 = perpendicular_exit(
            Slot(0.0, 0.0, 0.0, perp.length, perp.depth, "perpendicular"), vehicle, L_S
        ).segments[0][1]
        # Eq 18's graze, under 1 cm longer: the sweep's footprint grows by 2 mm.
        assert eq18 <= straight <= eq18 + 0.01
    perp = min_perpendicular_slot(DEFAULT_CAR, L_S)
    angled = min_angled_slot(DEFAULT_CAR, math.pi / 2, L_S)
    assert (angled.length, angled.depth) == pytest.approx((2.19, 4.48))
    assert angled.aisle_width == pytest.approx(perp.aisle_width, abs=0.01)


@pytest.mark.parametrize("degrees", [45.0, 60.0, 120.0, 135.0])
def test_angled_exit_clears_the_row_and_its_straight_is_the_least(degrees):
    from planners.slot_geometry import angled_exit, min_angled_slot

    angle = math.radians(degrees)
    size = min_angled_slot(DEFAULT_CAR, angle, L_S)
    # The minimum's sizes: W + 2 l_s across the car, the car's strip L + l_s long.
    assert size.length * math.sin(angle) == pytest.approx(DEFAULT_CAR.width + 2 * L_S)
    strip = size.depth / math.sin(angle) - DEFAULT_CAR.width / abs(math.tan(angle))
    assert strip == pytest.approx(DEFAULT_CAR.length + L_S)
    slot = Slot(3.0, 1.0, 0.2, size.length, size.depth, "angled", angle)
    row = _angled_row(slot)
    exit_ = angled_exit(slot, DEFAULT_CAR, L_S, resolution=1e-4)
    poses, _ = exit_.sample(0.005)
    assert not _hits(poses, DEFAULT_CAR, row)
    # The car ends heading along the row (forward out of a bay entered in reverse, in
    # reverse out of one entered nose first), and parks inside the bay (its front on the
    # aisle edge: the minimum's strip is L + l_s, S l_s from the kerb).
    assert wrap_angle(poses[-1, 2] - slot.yaw) == pytest.approx(0.0, abs=1e-9)
    gears = set(np.unique(exit_.sample(0.05)[1]))
    assert gears == ({1} if degrees < 90 else {-1})
    bay = shapely.Polygon(slot.polygon()).buffer(1e-9)
    assert bay.contains(shapely.Polygon(footprint_polygons(exit_.park[None], DEFAULT_CAR)[0]))
    # 2 cm less straight and the turn cuts into the row.
    kappa, straight = exit_.segments[0]
    shorter = ((kappa, straight - math.copysign(0.02, straight)), *exit_.segments[1:])
    poses, _ = drive_segments(exit_.park, shorter, 0.005)
    assert _hits(poses, DEFAULT_CAR, row)


def test_angled_geometry_rejects_bad_input():
    from planners.slot_geometry import angled_exit, min_angled_slot

    with pytest.raises(ValueError, match="slot.angle"):
        min_angled_slot(DEFAULT_CAR, 0.0)
    with pytest.raises(ValueError, match="slot.angle"):
        angled_exit(Slot(0.0, 0.0, 0.0, 3.0, 5.0, "perpendicular"), DEFAULT_CAR)
    with pytest.raises(ValueError, match="cannot hold"):
        angled_exit(Slot(0.0, 0.0, 0.0, 2.0, 5.0, "angled", math.pi / 4), DEFAULT_CAR)
