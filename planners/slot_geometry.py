"""Parking-space geometry of the paper (section 2.2, eq 1-8) and its start / parking poses
(section 3.1-3.2, eq 10-18), with the garbled formulas re-derived.

Naming. A slot has a **length** along the kerb / the row and a **depth** across it (kerb or
bay back to the aisle), as :class:`autopark_env.scene.Slot`. The paper's symbols map as:

====================  =====================  =====================================
paper                 here                   meaning
====================  =====================  =====================================
W_p (eq 2)            parallel ``length``    along the kerb
L_p (eq 1)            parallel ``depth``     kerb to aisle
W_p1, W_p2 (eq 6, 8)  perpendicular length   along the row (across the car)
L_p1, L_p2 (eq 5, 7)  perpendicular depth    bay back to aisle (along the car)
L_ro                  ``rear_overhang``      rear axle to rear bumper (the paper's
                                             text swaps L_ro and L_fo; every formula
                                             uses L_ro as the rear overhang)
R_min                 ``min_turning_radius`` of the rear-axle centre
l_s                   ``safety``             margin between the parked car and the
                                             slot's boundary
====================  =====================  =====================================

Slot frame. Origin at the slot centre, ``u`` along ``slot.yaw`` (the aisle's driving
direction), ``v`` to the left of it, toward the aisle. The kerb (parallel) or the bay back
(perpendicular) is at ``v = -depth / 2``, the aisle side at ``v = +depth / 2``. The car
arrives driving ``+u``, passes the slot and reverses in. The paper plans the drive-out
(parking is reversible) and drives it backwards; the functions here build that drive-out.

Angled (echelon) bays (:func:`min_angled_slot`, :func:`angled_exit`) are measured in the
bay's own frame: ``u`` across the bay (``slot.yaw``), ``v`` along its axis toward the aisle,
the bay at the angle ``slot.angle`` to the row (:class:`autopark_env.scene.Slot`). The
paper has no angled bays; their exit is the perpendicular one (eq 14-18) turned by the
bay angle instead of 90 deg, its straight found by sweeping the footprint (below).

Every minimum below is a *graze*: with it, the exit manoeuvre touches an obstacle corner
and does not cross it; ``tests/planners/test_slot_geometry.py`` sweeps the footprint along the
exit (exact polygons, shapely) and shows that each minimum is free and 2 cm less is not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopark_env.config_utils import check_range, is_number
from autopark_env.geometry import footprint_polygons, transform_points_from_frame, wrap_angle
from autopark_env.vehicle_params import VehicleParams

__all__ = [
    "SlotSize",
    "ExitManoeuvre",
    "min_parallel_slot",
    "min_perpendicular_slot",
    "parallel_exit",
    "perpendicular_exit",
    "parallel_parking_poses",
    "perpendicular_parking_poses",
    "min_angled_slot",
    "angled_exit",
    "angled_parking_poses",
    "drive_segments",
]


@dataclass(frozen=True)
class SlotSize:
    """Minimum size of a free slot [m], and what its exit manoeuvre needs in front."""

    length: float
    """Along the kerb / the row [m]."""
    depth: float
    """Across it, kerb or bay back to the aisle [m]."""
    aisle_width: float
    """Clear width beyond the slot's aisle side that the exit manoeuvre sweeps [m]."""


@dataclass(frozen=True)
class ExitManoeuvre:
    """The drive-out from the parking pose S to the start pose, in world coordinates.

    ``segments`` are ``(curvature [1/m], signed length [m])`` pieces driven from ``park``;
    driving them backwards in reverse gear parks the car.
    """

    park: np.ndarray
    """Parking pose S (rear axle), shape (3,)."""
    start: np.ndarray
    """Start pose (the paper's E plus its straight run of one car length), shape (3,)."""
    segments: tuple[tuple[float, float], ...]

    def sample(self, step: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
        """Poses (N, 3) from S to the start spaced <= ``step`` [m], and gears (N,)."""
        return drive_segments(self.park, self.segments, step)


def drive_segments(start, segments, step: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """Integrate constant-curvature pieces exactly from ``start`` (3,).

    ``segments``: iterable of ``(curvature [1/m], signed length [m])``; a negative length
    drives in reverse. Returns poses (N, 3) including ``start`` and the exact end, spaced at
    most ``step`` [m], and the gear (+1 / -1) driving into each pose (N,).
    """
    if not step > 0:
        raise ValueError(f"step must be > 0, got {step}")
    x, y, yaw = (float(v) for v in start)
    out_p = [np.array([[x, y, yaw]])]
    out_d: list[np.ndarray] = []
    first = None
    for kappa, length in segments:
        if abs(length) < 1e-12:
            continue
        gear = 1 if length > 0 else -1
        first = gear if first is None else first
        n = max(1, math.ceil(abs(length) / step - 1e-9))
        s = np.linspace(0.0, length, n + 1)[1:]
        if abs(kappa) < 1e-12:
            px, py = x + s * math.cos(yaw), y + s * math.sin(yaw)
            pyaw = np.full_like(s, yaw)
        else:
            pyaw = yaw + kappa * s
            px = x + (np.sin(pyaw) - math.sin(yaw)) / kappa
            py = y - (np.cos(pyaw) - math.cos(yaw)) / kappa
        out_p.append(np.column_stack([px, py, pyaw]))
        out_d.append(np.full(n, gear, dtype=int))
        x, y, yaw = float(px[-1]), float(py[-1]), float(pyaw[-1])
    poses = np.concatenate(out_p, axis=0)
    poses[:, 2] = wrap_angle(poses[:, 2])
    dirs = np.concatenate([[first if first is not None else 1], *out_d]).astype(int)
    return poses, dirs


def _check(vehicle: VehicleParams, safety: float) -> float:
    if not isinstance(vehicle, VehicleParams):
        raise ValueError(f"vehicle must be a VehicleParams, got {type(vehicle).__name__}")
    return check_range("safety", safety, 0.0, 1.0)


def _corner_radii(v: VehicleParams) -> tuple[float, float, float]:
    """Radii about the full-lock turning centre: front-outer, rear-outer corners, inner side."""
    r = v.min_turning_radius
    front = v.wheelbase + v.front_overhang
    r_fo = math.hypot(r + v.width / 2, front)  # front corner on the outside of the turn
    r_ro = math.hypot(r + v.width / 2, v.rear_overhang)  # rear corner on the outside
    return r_fo, r_ro, r - v.width / 2


# --------------------------------------------------------------------------- parallel
def _parallel_lateral_offset(v: VehicleParams, safety: float, depth: float) -> float:
    """Lateral offset of E from S (eq 13, corrected) [m].

    Eq 13 reads ``y_E = W_p + y_S``: one slot depth. We place E so that the car's kerb-side
    flank clears the slot's outer edge by l_s, ``dy = depth / 2 + W / 2 + l_s``, which is
    exactly one depth for the minimum depth ``W + 2 l_s`` (eq 1) and stays clear of the
    parked row when the slot is deeper.
    """
    return depth / 2 + v.width / 2 + safety


def _two_arc_angle(v: VehicleParams, dy: float) -> float:
    """Turn angle alpha of each of the two full-lock arcs with lateral offset ``dy``.

    dy = 2 R (1 - cos alpha), dx = 2 R sin alpha (the paper's eq 12 is the alpha = 45 deg
    case, dx = sqrt(2) R; eq 13 fixes dy instead, so alpha follows from it).
    """
    r = v.min_turning_radius
    c = 1.0 - dy / (2.0 * r)
    if c <= 0.0:
        raise ValueError(
            f"lateral offset {dy:.3f} m exceeds 2 R_min = {2 * r:.3f} m: "
            "a two-arc exit cannot reach it"
        )
    return math.acos(c)


def _parallel_segments(v: VehicleParams, dy: float) -> tuple[tuple[float, float], ...]:
    r = v.min_turning_radius
    arc = r * _two_arc_angle(v, dy)
    # Left at full lock to alpha (point T), right at full lock back to the row direction (E),
    # then the paper's straight run of one car length ("the starting place need to add L").
    return ((1.0 / r, arc), (-1.0 / r, arc), (0.0, v.length))


GRAZE_TOLERANCE = 1e-9
"""[m] A footprint within this of an obstacle's edge touches it and does not cross it."""


def _max_reach_below(poses: np.ndarray, v: VehicleParams, top: float) -> float:
    """Largest x of any footprint point below ``top`` over ``poses`` (slot frame).

    A point on the line ``y = top`` only grazes the car ahead, whose top edge it is: with
    l_s = 0 the final straight's flank runs exactly along it, and counting that flank as a
    hit would put the front edge at the end of the straight (13.16 m for the default car
    instead of eq 3's 5.72 m). So the line is lowered by ``GRAZE_TOLERANCE``.
    """
    polys = footprint_polygons(poses, v)  # (M, 4, 2)
    top = top - GRAZE_TOLERANCE
    best = -math.inf
    # A convex polygon cut by y <= top: the largest x is at a vertex below the line or where
    # an edge crosses it.
    for a, b in ((0, 1), (1, 2), (2, 3), (3, 0)):
        pa, pb = polys[:, a], polys[:, b]
        below = pa[:, 1] <= top
        if np.any(below):
            best = max(best, float(pa[below, 0].max()))
        cross = (pa[:, 1] - top) * (pb[:, 1] - top) < 0
        if np.any(cross):
            t = (top - pa[cross, 1]) / (pb[cross, 1] - pa[cross, 1])
            best = max(best, float((pa[cross, 0] + t * (pb[cross, 0] - pa[cross, 0])).max()))
    return best


def _parallel_front_edge(v: VehicleParams, safety: float, depth: float) -> float:
    """Distance from the slot's rear edge to the nearest admissible front edge [m].

    Eq 3, generalised to a slot of depth D with the car parked on its centreline: the
    outer front corner turns on the circle of radius r = hypot(R + W/2, L - L_ro) about the
    centre C = (x_S, D/2 + R); it grazes the corner B = (x_B, D) of the car ahead when
    ``x_B = L_ro + l_s + sqrt(r^2 - (R - D/2)^2)``; with D = W + 2 l_s that is eq 3,
    ``L_ro + l_s + sqrt((2 R - l_s)(W + l_s) + (L - L_ro)^2)``.

    Eq 2 takes ``min(x_B1, x_B2)``, but the car must clear B on both arcs, so the bound is
    a maximum; eq 4 is dimensionally broken as printed. We replace it by the exact test of
    the second arc: all of the car keeps at least R - W/2 from that arc's centre C2, so B
    is safe there when |B - C2| <= R - W/2. Eq 3 holds when B is met on the first arc and
    that test passes (true for ordinary cars, e.g. DEFAULT_CAR and TPCAP_CAR). Otherwise
    the front edge is found by sweeping the exact footprint along the exit (0.5 mm steps).
    """
    r_min = v.min_turning_radius
    r_fo, _, r_in = _corner_radii(v)
    dy = _parallel_lateral_offset(v, safety, depth)
    alpha = _two_arc_angle(v, dy)
    x_s = v.rear_overhang + safety
    h = r_min - depth / 2  # height of the first turning centre above B
    if h > 0 and h < r_fo:
        x_b = x_s + math.sqrt(r_fo**2 - h**2)
        # Rotation at which the corner reaches B: from its start angle to B's angle on the circle.
        start = math.atan2(-(r_min + v.width / 2), v.wheelbase + v.front_overhang)
        at_b = -math.asin(h / r_fo)
        on_first_arc = at_b - start <= alpha
        dx = 2 * r_min * math.sin(alpha)
        c2 = (x_s + dx, depth / 2 + dy - r_min)
        second_arc_clear = math.hypot(x_b - c2[0], depth - c2[1]) <= r_in
        if on_first_arc and second_arc_clear:
            return x_b
    park = np.array([x_s, depth / 2, 0.0])
    poses, _ = drive_segments(park, _parallel_segments(v, dy), step=5e-4)
    return _max_reach_below(poses, v, depth)


def min_parallel_slot(
    vehicle: VehicleParams, safety: float = 0.2, depth: float | None = None
) -> SlotSize:
    """Smallest parallel slot the car leaves (and so enters) in one manoeuvre.

    ``depth = W + 2 l_s`` (eq 1); ``length`` = eq 3 (see :func:`_parallel_front_edge` for
    the corrected eq 2 / eq 4). ``aisle_width`` is how far beyond the slot's outer edge the
    exit, up to the start pose, reaches.

    Parameters
    ----------
    vehicle : VehicleParams
    safety : float
        l_s [m], in [0, 1].
    depth : float or None
        Depth of the slot and of the parked cars around it [m] (the car parks on the
        slot's centreline, E moves out accordingly); None: the minimum, eq 1.
    """
    safety = _check(vehicle, safety)
    if depth is None:
        depth = vehicle.width + 2 * safety
    else:
        depth = check_range("depth", depth, vehicle.width + 2 * safety, 10.0)
    length = _parallel_front_edge(vehicle, safety, depth)
    park = np.array([vehicle.rear_overhang + safety, depth / 2, 0.0])
    dy = _parallel_lateral_offset(vehicle, safety, depth)
    poses, _ = drive_segments(park, _parallel_segments(vehicle, dy), step=0.01)
    top = float(footprint_polygons(poses, vehicle)[:, :, 1].max())
    return SlotSize(length=float(length), depth=float(depth), aisle_width=top - depth)


def _slot_frame(slot) -> tuple[float, float, float]:
    for name in ("x", "y", "yaw", "length", "depth"):
        value = getattr(slot, name, None)
        if not is_number(value) or not math.isfinite(value):
            raise ValueError(f"slot.{name} must be a finite number, got {value!r}")
    if slot.length <= 0 or slot.depth <= 0:
        raise ValueError(f"slot length and depth must be > 0, got {slot.length}, {slot.depth}")
    return (float(slot.x), float(slot.y), float(slot.yaw))


def _to_world(frame, u: float, v: float, yaw: float) -> np.ndarray:
    xy = transform_points_from_frame(np.array([u, v]), frame)
    return np.array([xy[0], xy[1], wrap_angle(frame[2] + yaw)])


def parallel_exit(slot, vehicle: VehicleParams, safety: float = 0.2) -> ExitManoeuvre:
    """The paper's parallel drive-out (Fig 5): S, left arc to T, right arc to E, straight L.

    S (eq 10-11): rear axle ``l_s + L_ro`` from the slot's rear edge, on its centreline,
    heading along the row. E (eq 12-13, corrected): see :func:`_parallel_lateral_offset`
    and :func:`_two_arc_angle` (eq 12's sqrt(2) R assumes 45 deg arcs, which eq 13's offset
    does not give). The start is E plus one car length ahead (the paper's ``+ L``).

    Raises ``ValueError`` when the car does not fit (``length < L + l_s`` or
    ``depth < W``); a slot shorter than :func:`min_parallel_slot` is accepted (the exit then
    hits the car ahead: a planner must find a multi-move path).
    """
    safety = _check(vehicle, safety)
    frame = _slot_frame(slot)
    if slot.length < vehicle.length + safety or slot.depth < vehicle.width:
        raise ValueError(
            f"parallel slot {slot.length:.2f} x {slot.depth:.2f} m cannot hold the car "
            f"({vehicle.length:.2f} x {vehicle.width:.2f} m with l_s = {safety} m)"
        )
    park = _to_world(frame, -slot.length / 2 + vehicle.rear_overhang + safety, 0.0, 0.0)
    segments = _parallel_segments(vehicle, _parallel_lateral_offset(vehicle, safety, slot.depth))
    poses, _ = drive_segments(park, segments, step=1.0)
    return ExitManoeuvre(park=park, start=poses[-1].copy(), segments=segments)


def parallel_parking_poses(slot, vehicle: VehicleParams, safety: float = 0.2):
    """Start point (E plus L, eq 12-13 corrected) and parking point S (eq 10-11), world (3,)."""
    m = parallel_exit(slot, vehicle, safety)
    return m.start, m.park


# ---------------------------------------------------------------------- perpendicular
def _perp_turn_centre_lower_bound(v: VehicleParams, half_gap_right: float, front: float) -> float:
    """Lowest height (slot frame v, measured like ``front``) of the exit arc's centre O.

    The car turns right about O, a distance R to the right of the rear axle. Every body
    point keeps at least R - W/2 from O (the inner flank at the rear wheel is nearest: the
    paper's "right rear wheel collides at B"), so the neighbour's corner B, ``a = max(0,
    R - half_gap)`` to the left of O and ``front - y_O`` above it, is safe iff
    ``a^2 + (front - y_O)^2 <= (R - W/2)^2``; this replaces eq 18's ``sqrt(2) R_rr / 2``.
    """
    r = v.min_turning_radius
    r_in = r - v.width / 2
    a = max(0.0, r - half_gap_right)
    return front - math.sqrt(max(r_in**2 - a**2, 0.0))


def min_perpendicular_slot(
    vehicle: VehicleParams, safety: float = 0.2, aisle_width: float | None = None
) -> SlotSize:
    """Smallest perpendicular bay the car leaves nose first in one manoeuvre.

    With enough aisle (``aisle_width`` None or at least the returned ``aisle_width``):
    ``depth = L + l_s`` (eq 5), ``length = W + 2 l_s`` (eq 6); the car drives straight out
    ``L_z`` (eq 18, corrected in :func:`_perp_turn_centre_lower_bound`) and turns at full
    lock toward ``+u``; its outer front corner sweeps the returned aisle width.

    With a narrower aisle (Fig 3b), the turn must start deeper so that the outer front
    corner (radius hypot(R + W/2, L - L_ro) about O) just grazes the aisle's far side; then
    the right neighbour's corner must sit ``R - sqrt((R - W/2)^2 - d^2)`` right of the rear
    axle, ``d`` the height of the bay's front above O, and the outer rear corner (radius
    hypot(R + W/2, L_ro)) swings ``hypot(R + W/2, L_ro) - R`` left of it. Their sum is the
    corrected eq 8, ``W_p2 = x_C - x_B = hypot(R + W/2, L_ro) - sqrt((R - W/2)^2 - d^2)``.
    As printed, eq 8 reads ``hypot(R + W/2, L_ro) - (2 sqrt(2) R - W) / 4``: that is this
    formula with the corner B met at 45 deg on the inner circle (``d = (R - W/2) / sqrt(2)``,
    whose ``sqrt(...)`` is ``(2 sqrt(2) R - 2 sqrt(2) W / 2) / 4 = (2R - W) / (2 sqrt(2))``),
    with ``sqrt(2) W`` misprinted as ``W``; the paper's fixed 45 deg does not follow the
    aisle, d does. Each side is at least ``W/2 + l_s``. Raises ``ValueError`` when no
    one-manoeuvre exit exists (the turn would have to start behind the parking pose, or
    ``d > R - W/2``).
    """
    safety = _check(vehicle, safety)
    v = vehicle
    r = v.min_turning_radius
    r_fo, r_ro, r_in = _corner_radii(v)
    depth = v.length + safety  # eq 5 / eq 7
    y_s = v.rear_overhang + safety  # eq 15, from the bay back
    left = max(v.width / 2 + safety, r_ro - r)
    right = v.width / 2 + safety
    y_o = max(y_s, _perp_turn_centre_lower_bound(v, right, depth))
    need = y_o + r_fo - depth
    if aisle_width is None or aisle_width >= need:
        return SlotSize(length=left + right, depth=depth, aisle_width=need)
    aisle_width = check_range("aisle_width", aisle_width, 0.0)
    y_o = depth + aisle_width - r_fo
    if y_o < y_s:
        raise ValueError(
            f"aisle_width {aisle_width:.2f} m is too narrow for a one-manoeuvre exit: the turn "
            f"would have to start {y_s - y_o:.2f} m behind the parking pose"
        )
    d = depth - y_o
    if d > r_in:
        raise ValueError(
            f"aisle_width {aisle_width:.2f} m is too narrow: the bay front lies {d:.2f} m above "
            f"the turning centre, more than R_min - W/2 = {r_in:.2f} m"
        )
    right = max(right, r - math.sqrt(r_in**2 - d**2))
    return SlotSize(length=left + right, depth=depth, aisle_width=float(aisle_width))


def perpendicular_exit(
    slot, vehicle: VehicleParams, safety: float = 0.2, aisle_width: float | None = None
) -> ExitManoeuvre:
    """The paper's perpendicular drive-out (Fig 7): S, straight L_z, right arc to E, straight L.

    S (eq 14-15): centred across the bay, rear axle ``L_ro + l_s`` from its back, nose
    toward the aisle (``yaw = slot.yaw + pi/2``). ``L_z`` is the shortest straight that lets
    the full-lock right turn clear the right neighbour's front corner (corrected eq 18).
    With ``aisle_width`` given and too narrow for that turn (Fig 3b, eq 7-8), the turn
    starts as deep as the aisle demands (its outer front corner grazes the far side) and
    the car parks off-centre, to the left by the least shift that gives the turn the room
    ``R - sqrt((R - W/2)^2 - d^2)`` on the right (eq 8's x_B), and no further than its
    swinging rear corner allows on the left (eq 8's x_C); a ``ValueError`` says when no
    shift lets it turn out. E is one R_min ahead of S along the row and ``R + L_z`` toward
    the aisle (eq 16-17); the start is E plus one car length along the row.
    """
    safety = _check(vehicle, safety)
    frame = _slot_frame(slot)
    v = vehicle
    if slot.length < v.width or slot.depth < v.length:
        raise ValueError(
            f"perpendicular slot {slot.length:.2f} x {slot.depth:.2f} m cannot hold the car "
            f"({v.width:.2f} x {v.length:.2f} m)"
        )
    r = v.min_turning_radius
    r_fo, r_ro, _ = _corner_radii(v)
    y_s = v.rear_overhang + safety  # from the bay back
    u_s = 0.0  # eq 14: centred across the bay
    y_o = max(y_s, _perp_turn_centre_lower_bound(v, slot.length / 2, slot.depth))
    if aisle_width is not None:
        latest = slot.depth + check_range("aisle_width", aisle_width, 0.0) - r_fo
        if latest < y_s:
            raise ValueError(
                f"aisle_width {aisle_width:.2f} m is too narrow for a one-manoeuvre exit: the "
                f"turn would have to start {y_s - latest:.2f} m behind the parking pose"
            )
        if y_o > latest:
            # Fig 3b: the turn starts at the latest height the aisle allows; the right
            # neighbour's corner must then lie `right` right of the rear axle (eq 8's x_B),
            # so the car parks left of centre by the least shift that gives it that room,
            # and no further left than its swinging rear corner allows (eq 8's x_C).
            d = slot.depth - latest
            r_in = r - v.width / 2
            if d > r_in:
                raise ValueError(
                    f"aisle_width {aisle_width:.2f} m is too narrow: the bay front lies "
                    f"{d:.2f} m above the turning centre, more than R_min - W/2 = {r_in:.2f} m"
                )
            right = r - math.sqrt(r_in**2 - d**2)
            u_s = min(0.0, slot.length / 2 - right)
            limit = -slot.length / 2 + max(v.width / 2 + safety, r_ro - r)
            if u_s < limit - 1e-9:
                raise ValueError(
                    f"bay {slot.length:.2f} m is too narrow for aisle_width {aisle_width:.2f} m: "
                    f"the turn needs {right:.2f} m right of the rear axle, the bay leaves at "
                    f"most {slot.length / 2 - limit:.2f} m"
                )
            y_o = latest
    l_z = y_o - y_s
    park = _to_world(frame, u_s, -slot.depth / 2 + y_s, math.pi / 2)
    segments = ((0.0, l_z), (-1.0 / r, r * math.pi / 2), (0.0, v.length))
    poses, _ = drive_segments(park, segments, step=1.0)
    return ExitManoeuvre(park=park, start=poses[-1].copy(), segments=segments)


def perpendicular_parking_poses(
    slot, vehicle: VehicleParams, safety: float = 0.2, aisle_width: float | None = None
):
    """Start point (E plus L, eq 16-17) and parking point S (eq 14-15), world poses (3,)."""
    m = perpendicular_exit(slot, vehicle, safety, aisle_width)
    return m.start, m.park


# --------------------------------------------------------------------------- angled
ANGLED_ROW_REACH = 8.0
"""How far either side of an angled bay the worst-case row reaches across the bay [m]
(:func:`_angled_row`): beyond the exit's sweep."""


def _check_angle(angle) -> float:
    if not is_number(angle) or not 0.0 < float(angle) < math.pi:
        raise ValueError(f"slot.angle must be a bay angle in (0, pi) [rad], got {angle!r}")
    return float(angle)


def _entry(angle: float) -> str:
    """Rear in for a bay leaning back (its axis out of the bay ahead along the row), else
    nose in (:func:`autopark_env.scenarios.angled_entry`, the same rule)."""
    return "reverse" if angle <= math.pi / 2 else "forward"


def _aisle_edge(x: float, depth: float, angle: float, side: float) -> float:
    """Bay-frame ``y`` at across-bay ``x`` of the row's aisle edge (``side`` +1) or of the
    kerb (-1), the row ``depth`` deep: a bay-frame point lies at ``y sin(angle) - x
    cos(angle)`` across the row from the bay's centre."""
    return (side * depth / 2 + x * math.cos(angle)) / math.sin(angle)


def _angled_row(width: float, depth: float, angle: float) -> list[np.ndarray]:
    """The worst case of the row beside an angled bay, in the bay frame (origin at the bay's
    centre, ``x`` across it, ``y`` along its axis toward the aisle): everything between the
    kerb and the aisle edge beyond the bay's sides ``x = +-width / 2`` is taken (each
    neighbour fills its bay up to the aisle edge). Two polygons (4, 2) [m]."""
    polys = []
    for a, b in (
        (-width / 2 - ANGLED_ROW_REACH, -width / 2),
        (width / 2, width / 2 + ANGLED_ROW_REACH),
    ):
        low_a, low_b = (_aisle_edge(x, depth, angle, -1.0) - 1.0 for x in (a, b))
        top_a, top_b = (_aisle_edge(x, depth, angle, 1.0) for x in (a, b))
        polys.append(np.array([(a, low_a), (b, low_b), (b, top_b), (a, top_a)]))
    return polys


def _angled_segments(v: VehicleParams, angle: float, l_z: float):
    """The drive-out of an angled bay: straight ``l_z`` along the bay, then a full-lock turn
    to the row direction, ending at E. Rear in (nose toward the aisle): forward, turning
    right by ``angle``; nose in: in reverse, the tail turning back along the row by
    ``pi - angle``. Without the paper's straight run of one car length after E (eq 12-13,
    16-18): at 45 deg E lies some 9 m along the row from the bay already, and L more would
    take the car beyond the expert's planning area (12 m either side of the bay)."""
    r = v.min_turning_radius
    if _entry(angle) == "reverse":
        return ((0.0, l_z), (-1.0 / r, r * angle))
    return ((0.0, -l_z), (-1.0 / r, -r * (math.pi - angle)))


def _angled_park(v: VehicleParams, depth: float, angle: float, safety: float) -> np.ndarray:
    """S in the bay frame: centred across the bay, its end toward the kerb ``l_s`` along the
    axis from the kerb at the car's nearer corner (eq 15's ``L_ro + l_s`` for the rear
    axle of a car parked rear in)."""
    kerb = _aisle_edge(math.copysign(v.width / 2, math.cos(angle)), depth, angle, -1.0)
    if _entry(angle) == "reverse":
        return np.array([0.0, kerb + safety + v.rear_overhang, math.pi / 2])
    return np.array([0.0, kerb + safety + v.wheelbase + v.front_overhang, -math.pi / 2])


_SWEEP_STEP = 0.002
"""[m] Sampling of the angled exit's sweep in :func:`_angled_straight` (and the growth of
the footprint that makes the samples cover it)."""


def _angled_straight(
    v: VehicleParams, angle: float, park: np.ndarray, obstacles, resolution: float
) -> float:
    """The shortest straight ``l_z`` [m] out of the bay (within ``resolution``) after which
    the exit's turn keeps the footprint off ``obstacles`` (bay frame), by bisection on the
    footprint swept at ``_SWEEP_STEP``; ``ValueError`` when none up to 10 m does."""
    from planners.collision import CollisionChecker

    # Between two samples no body point moves more than the step times r / R_min (r up to
    # the outer front corner's radius, under twice R_min for cars), so a footprint grown by
    # the step covers the sweep between them.
    checker = CollisionChecker(obstacles, v, margin=_SWEEP_STEP)

    def hits(l_z: float) -> bool:
        poses, _ = drive_segments(park, _angled_segments(v, angle, l_z), step=_SWEEP_STEP)
        return bool(checker.path_collides(poses))

    if checker.collides(park):
        raise ValueError("the car at the parking pose S touches the angled bay's neighbours")
    if not hits(0.0):
        return 0.0
    lo, hi = 0.0, 10.0
    if hits(hi):
        raise ValueError("no straight up to 10 m lets the car turn out of the angled bay")
    while hi - lo > resolution:
        mid = (lo + hi) / 2
        if hits(mid):
            lo = mid
        else:
            hi = mid
    return hi


def angled_exit(
    slot, vehicle: VehicleParams, safety: float = 0.2, obstacles=None, resolution: float = 1e-3
) -> ExitManoeuvre:
    """The drive-out of an angled bay (the perpendicular exit of Fig 7, eq 14-18, turned by
    the bay angle), world coordinates. ``slot``: an angled bay (:class:`Slot
    <autopark_env.scene.Slot>`: its parallelogram along the row, ``angle``).

    S: centred across the bay, its end toward the kerb ``l_s`` from it along the bay's axis
    (rear in: the rear axle ``L_ro + l_s`` from the kerb, eq 15). A bay leaning back
    (``angle <= pi / 2``, entered in reverse) is left forward: straight ``L_z``, full lock
    right by the bay angle to the row direction (E, the start). A bay leaning forward
    (entered nose first) is left in reverse: straight back ``L_z``, full lock by ``pi -
    angle``; the start then lies before the bay. No straight run of L after E
    (:func:`_angled_segments`).

    ``L_z`` is the shortest straight (within ``resolution`` [m]) that keeps the footprint
    swept along the turn (2 mm steps, the footprint grown by 2 mm) off ``obstacles`` (world polygons, e.g. the measured
    neighbours), by default off the worst-case row: all between the kerb and the aisle edge
    beyond the bay's sides taken (:func:`_angled_row`). At a right angle that is the
    perpendicular bay's neighbours up to its front, and ``L_z`` is eq 18's (corrected; 2-3 mm
    longer, the sweep's growth). Raises ``ValueError`` when the car does not fit the bay or no straight up to
    10 m clears the row.
    """
    safety = _check(vehicle, safety)
    _slot_frame(slot)
    angle = _check_angle(getattr(slot, "angle", None))
    v = vehicle
    width = slot.length * math.sin(angle)
    strip = slot.depth / math.sin(angle) - v.width * abs(math.cos(angle) / math.sin(angle))
    if width < v.width or strip < v.length + safety:
        raise ValueError(
            f"angled bay {width:.2f} m wide, {strip:.2f} m long along the car cannot hold it "
            f"({v.width:.2f} x {v.length:.2f} m with l_s = {safety} m)"
        )
    frame = (float(slot.x), float(slot.y), float(slot.yaw) + angle - math.pi / 2)
    park_local = _angled_park(v, slot.depth, angle, safety)
    if obstacles is None:
        local = _angled_row(width, slot.depth, angle)
    else:
        c, s_ = math.cos(frame[2]), math.sin(frame[2])
        local = []
        for poly in obstacles:
            d = np.asarray(poly, dtype=float) - np.array(frame[:2])
            local.append(np.column_stack([c * d[:, 0] + s_ * d[:, 1], c * d[:, 1] - s_ * d[:, 0]]))
    l_z = _angled_straight(v, angle, park_local, local, resolution)
    park = _to_world(frame, float(park_local[0]), float(park_local[1]), float(park_local[2]))
    segments = _angled_segments(v, angle, l_z)
    poses, _ = drive_segments(park, segments, step=1.0)
    return ExitManoeuvre(park=park, start=poses[-1].copy(), segments=segments)


def angled_parking_poses(slot, vehicle: VehicleParams, safety: float = 0.2, obstacles=None):
    """Start point (the end of :func:`angled_exit`) and parking point S, world poses (3,)."""
    m = angled_exit(slot, vehicle, safety, obstacles)
    return m.start, m.park


def min_angled_slot(vehicle: VehicleParams, angle: float, safety: float = 0.2) -> SlotSize:
    """Smallest angled bay the car leaves (and so enters) in one manoeuvre, at bay angle
    ``angle`` [rad] in (0, pi) (:attr:`autopark_env.scene.Slot.angle`: up to pi / 2 a bay
    entered in reverse, above it one entered nose first).

    Across the car ``W + 2 l_s`` (eq 6), along it ``L + l_s`` (eq 5), as a perpendicular
    bay: beside the worst-case row (:func:`_angled_row`) any bay that holds the car with
    those margins has a one-manoeuvre exit once its straight ``L_z`` is long enough
    (:func:`angled_exit`); what the angle changes is that straight and the aisle it takes.
    Returned in the row's terms (:class:`~autopark_env.scene.Slot`): ``length`` along the
    row ``(W + 2 l_s) / sin(angle)``, ``depth`` across it ``(L + l_s + W |cot angle|)
    sin(angle)`` (the car's strip ``L + l_s`` long between kerb and aisle edge), and
    ``aisle_width``, how far beyond the row's aisle edge the exit sweeps up to the end of
    its turn. At ``angle = pi / 2`` this is :func:`min_perpendicular_slot` (2.19 x 4.48 m and
    4.56 m of aisle for DEFAULT_CAR, to 1 cm: the sweep's 2 mm growth; ``tests/planners/test_slot_geometry.py``).
    """
    from autopark_env.scene import Slot

    safety = _check(vehicle, safety)
    angle = _check_angle(angle)
    sa, cot = math.sin(angle), math.cos(angle) / math.sin(angle)
    length = (vehicle.width + 2 * safety) / sa
    depth = (vehicle.length + safety + vehicle.width * abs(cot)) * sa
    slot = Slot(0.0, 0.0, 0.0, length, depth, "angled", angle)
    m = angled_exit(slot, vehicle, safety, resolution=1e-4)
    poses, _ = drive_segments(m.park, m.segments, step=0.01)
    # The slot's frame is the world's here: the row along +x, its aisle edge at y = depth / 2.
    reach = float(footprint_polygons(poses, vehicle)[:, :, 1].max()) - depth / 2
    return SlotSize(length=float(length), depth=float(depth), aisle_width=reach)
