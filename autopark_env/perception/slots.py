"""Free parking slots: gaps between the rectangles of the parked row on the car's right.

The paper drives with traffic on the right, so the row it parks in lies on the right of
the car. Steps:

1. Car-sized rectangles (``car_length`` x ``car_width`` ranges) on the right, within
   ``max_lateral``, give the posture of the row: when their long sides run along the car's
   heading (within 45 deg) the row is parallel, otherwise perpendicular. The row
   direction is their mean long-side direction (parallel) or that plus 90 deg
   (perpendicular), the mean taken on doubled angles (a rectangle's yaw is defined mod pi),
   oriented along the car's heading.
2. The row is the car-sized rectangles whose centre lies within ``row_tolerance`` across
   the row of the one nearest the car; its band (from the aisle-side edge to the far
   edge) is the span of those rectangles across the row.
3. Every rectangle (any size up to ``max_obstacle_length``: a truncated car at the edge of
   the view, a pole in a gap) reaching at least ``min_band_overlap`` into the band is an
   obstacle of the row. Their extents along the row are merged, and each gap between two
   neighbouring extents is a candidate. A gap with no obstacle on one side (the end of
   the row as far as the scan sees) is never a slot.
4. A candidate is a slot when its length along the row is at least ``min_length`` of its
   kind and (when given) its depth at least ``min_depth``. Its depth is the band of its
   two neighbours (their extent across the row), reaching back to a kerb when one of
   ``kerbs`` (rectangles, as :mod:`autopark_env.perception.kerbs` finds them; not
   obstacles of the row) lies at most ``kerb_reach`` behind the gap.

An angled row (step 1 with the row's direction given, the kerb's: cars at
:data:`ANGLED_RANGE` to it) is read in sheared coordinates, along the row parallel to its
cars' sides (:func:`detect_slots`), and its slots are parallelograms (``Slot.angle``).

Slot centre and depth are those of that space. Without a kerb in view, a parallel slot's
depth is the neighbours' width, without the gap between them and the kerb, and a
perpendicular one's is as much of the neighbours' length as the scan shows.
"""

from __future__ import annotations

import math

import numpy as np

from autopark_env.scene import Slot

__all__ = ["SLOT_KINDS", "ANGLED_RANGE", "row_posture", "bay_angle", "detect_slots"]

SLOT_KINDS = ("parallel", "perpendicular", "angled")
ANGLED_RANGE = (math.radians(25.0), math.radians(78.0))
"""A row whose cars stand at an angle to the row direction within this range (either side)
is angled (:func:`row_posture` with a ``row_direction``). The scenes' angled rows are 30-75
deg; their parallel and perpendicular rows' cars stand within 2 deg of 0 or 90 deg."""


def _check_rectangles(rectangles) -> np.ndarray:
    rects = np.asarray(rectangles, dtype=float)
    if rects.size == 0:
        return np.zeros((0, 5))
    if rects.ndim != 2 or rects.shape[1] != 5:
        raise ValueError(
            f"rectangles must have shape (K, 5) as (cx, cy, yaw, length, width), got {rects.shape}"
        )
    keep = np.isfinite(rects).all(axis=1) & (rects[:, 3] >= 0) & (rects[:, 4] >= 0)
    return rects[keep]


def _min_for(kind: str, value, where: str) -> float | None:
    """The minimum of ``kind`` from ``value`` (a number, or a dict by kind; an angled bay
    without its own entry takes the perpendicular one: both are widths across the car)."""
    if value is None:
        return None
    if isinstance(value, dict):
        unknown = sorted(set(value) - set(SLOT_KINDS))
        if unknown:
            raise ValueError(f"{where} has unknown kind(s) {unknown}; kinds: {list(SLOT_KINDS)}")
        if kind == "angled" and kind not in value and "perpendicular" in value:
            kind = "perpendicular"
        if kind not in value:
            raise ValueError(f"{where} has no entry for kind {kind!r}")
        value = value[kind]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{where} must be a finite number (or a dict by kind), got {value!r}")
    if value < 0:
        raise ValueError(f"{where} must be >= 0, got {value}")
    return float(value)


def _corners_uv(
    rects: np.ndarray, origin, u, v, shear: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Extents (K, 2) of each rectangle along unit vectors u (along row) and v (across).

    With ``shear`` the first extents are those of ``p . u - shear (p . v)``: along the row,
    measured parallel to a direction at ``atan(1 / shear)`` to it (an angled row's bay
    axis, ``shear = cot(angle)``), so that cars side by side in angled bays do not overlap.
    """
    if shear:
        u = np.asarray(u, dtype=float) - shear * np.asarray(v, dtype=float)
    c, s = np.cos(rects[:, 2]), np.sin(rects[:, 2])
    hl, hw = rects[:, 3] / 2, rects[:, 4] / 2

    # Half extent of an oriented rectangle along a direction d: |hl (e . d)| + |hw (n . d)|.
    def half(d):
        return np.abs(hl * (c * d[0] + s * d[1])) + np.abs(hw * (-s * d[0] + c * d[1]))

    cu = (rects[:, 0] - origin[0]) * u[0] + (rects[:, 1] - origin[1]) * u[1]
    cv = (rects[:, 0] - origin[0]) * v[0] + (rects[:, 1] - origin[1]) * v[1]
    hu, hv = half(u), half(v)
    return np.stack([cu - hu, cu + hu], 1), np.stack([cv - hv, cv + hv], 1)


def row_posture(yaws, heading: float, row_direction: float | None = None) -> tuple[str, float]:
    """Kind of row and row direction [rad] from the long-side yaws of its cars.

    Mean on doubled angles (a rectangle's yaw is defined mod pi); 'parallel' when the mean
    long side is within 45 deg of ``heading``; the returned direction points along
    ``heading`` (within 90 deg of it). With ``row_direction`` (the kerb's direction, when
    seen) a row whose mean long side lies within :data:`ANGLED_RANGE` of it (either side)
    is 'angled', its direction ``row_direction`` turned to point along ``heading``; the
    other rows get the answer they get without it.
    """
    yaws = np.asarray(yaws, dtype=float)
    if yaws.size == 0:
        raise ValueError("row_posture needs at least one yaw")
    mean = 0.5 * math.atan2(np.sin(2 * yaws).mean(), np.cos(2 * yaws).mean())
    if row_direction is not None:
        if not (isinstance(row_direction, (int, float)) and math.isfinite(row_direction)):
            raise ValueError(f"row_direction must be a finite angle [rad], got {row_direction!r}")
        if _is_angled(bay_angle(mean, row_direction)):
            direction = row_direction
            if math.cos(direction - heading) < 0:
                direction += math.pi
            return "angled", math.pi - (math.pi - direction) % (2 * math.pi)
    diff = (mean - heading + math.pi / 2) % math.pi - math.pi / 2  # in [-pi/2, pi/2)
    if abs(diff) <= math.pi / 4:
        kind, direction = "parallel", heading + diff
    else:
        kind = "perpendicular"
        d = diff - math.copysign(math.pi / 2, diff)  # the row runs across the cars
        direction = heading + d
    direction = math.pi - (math.pi - direction) % (2 * math.pi)
    return kind, direction


def bay_angle(long_side_yaw: float, row_direction: float) -> float:
    """The angle in [0, pi) [rad] from ``row_direction`` to the long side ``long_side_yaw``
    (defined mod pi): for cars on the right of a row driven along ``row_direction``, the
    direction of their bays' axis out of the bay, toward the aisle (:attr:`Slot.angle
    <autopark_env.scene.Slot.angle>`)."""
    return (long_side_yaw - row_direction) % math.pi


def _is_angled(angle: float) -> bool:
    lo, hi = ANGLED_RANGE
    return lo <= angle <= hi or lo <= math.pi - angle <= hi


def detect_slots(
    rectangles,
    ego_pose,
    min_length,
    min_depth=None,
    *,
    max_lateral: float = 12.0,
    car_length: tuple[float, float] = (3.0, 6.5),
    car_width: tuple[float, float] = (1.3, 2.6),
    row_tolerance: float = 1.5,
    min_band_overlap: float = 0.3,
    max_obstacle_length: float = 8.0,
    kerbs=None,
    kerb_reach: float = 1.0,
    row_direction: float | None = None,
) -> list[Slot]:
    """Free slots between the rectangles of the row on the right of ``ego_pose``.

    ``rectangles`` (K, 5) [m, rad]: ``(cx, cy, yaw, length, width)`` in the world frame
    (any rows with a non-finite value are ignored); ``ego_pose`` ``(x, y, yaw)``: the car
    (or its sensor) in the same frame; ``min_length`` [m]: minimum length along the row, a
    number or a dict by kind (``{'parallel': ..., 'perpendicular': ...}``); ``min_depth``:
    likewise, or None to ignore depth; ``kerbs`` (m, 5): kerb pieces, which only deepen a
    slot (see step 4); ``row_direction`` [rad]: the row's direction when known (the kerb
    line's), which lets the row be angled (:func:`row_posture`). Returns the slots
    (``Slot.yaw`` = row direction, ``length`` along the row, ``depth`` across it), ordered
    along the row. No car-sized rectangle on the right: no slot.

    An angled row is read as a perpendicular one in sheared coordinates: along the row,
    extents are measured parallel to the bays' axis (:func:`_corners_uv`'s ``shear``), so a
    gap is the free space between two cars' facing sides; its slot is that parallelogram
    (:class:`~autopark_env.scene.Slot`, kind 'angled', with its ``angle``). The minimum
    length of kind 'angled' (else the perpendicular one) applies to its width across the
    car, ``length * sin(angle)``.
    """
    pose = np.asarray(ego_pose, dtype=float)
    if pose.shape != (3,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"ego_pose must be a finite (x, y, yaw), got {np.asarray(ego_pose)}")
    for where, value in (
        ("max_lateral", max_lateral),
        ("row_tolerance", row_tolerance),
        ("min_band_overlap", min_band_overlap),
        ("max_obstacle_length", max_obstacle_length),
        ("kerb_reach", kerb_reach),
    ):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise ValueError(f"detect_slots {where} must be a finite number >= 0, got {value!r}")
    for where, (lo, hi) in (("car_length", car_length), ("car_width", car_width)):
        if not 0 <= lo <= hi:
            raise ValueError(f"detect_slots {where} must be (min, max) with 0 <= min <= max")
    # Validate the minimum sizes even when nothing is detected.
    for kind in SLOT_KINDS:
        _min_for(kind, min_length, "min_length")
        _min_for(kind, min_depth, "min_depth")
    rects = _check_rectangles(rectangles)
    x0, y0, heading = pose
    hu = np.array([math.cos(heading), math.sin(heading)])
    hv = np.array([-hu[1], hu[0]])
    lateral = (rects[:, 0] - x0) * hv[0] + (rects[:, 1] - y0) * hv[1]
    carlike = (
        (rects[:, 3] >= car_length[0])
        & (rects[:, 3] <= car_length[1])
        & (rects[:, 4] >= car_width[0])
        & (rects[:, 4] <= car_width[1])
        & (lateral < 0)
        & (lateral >= -max_lateral)
    )
    if not carlike.any():
        return []
    # The nearest car-sized rectangle on the right seeds the row.
    seed = np.flatnonzero(carlike)[int(np.argmax(lateral[carlike]))]
    near = carlike & (np.abs(lateral - lateral[seed]) <= row_tolerance)
    kind, direction = row_posture(rects[near, 2], heading, row_direction)
    shear = 0.0
    if kind == "angled":
        yaws = rects[near, 2]
        mean = 0.5 * math.atan2(np.sin(2 * yaws).mean(), np.cos(2 * yaws).mean())
        angle = bay_angle(mean, direction)
        shear = math.cos(angle) / math.sin(angle)
    u = np.array([math.cos(direction), math.sin(direction)])
    v = np.array([-u[1], u[0]])
    along, across = _corners_uv(rects, (x0, y0), u, v, shear)
    centre_v = across.mean(axis=1)
    members = carlike & (np.abs(centre_v - centre_v[seed]) <= row_tolerance)
    band = (across[members, 0].min(), across[members, 1].max())
    overlap = np.minimum(across[:, 1], band[1]) - np.maximum(across[:, 0], band[0])
    obstacle = (overlap >= min_band_overlap) & (rects[:, 3] <= max_obstacle_length)
    idx = np.flatnonzero(obstacle)
    kerb_rects = np.zeros((0, 5)) if kerbs is None else _check_rectangles(kerbs)
    kerb_along, kerb_across = _corners_uv(kerb_rects, (x0, y0), u, v, shear)
    idx = idx[np.argsort(along[idx, 0], kind="stable")]
    min_len = _min_for(kind, min_length, "min_length")
    min_dep = _min_for(kind, min_depth, "min_depth")
    slots: list[Slot] = []
    # Merge overlapping extents; remember which rectangles bound each merged run.
    runs: list[list[int]] = []
    run_end = -math.inf
    for i in idx:
        if runs and along[i, 0] <= run_end:
            runs[-1].append(int(i))
            run_end = max(run_end, along[i, 1])
        else:
            runs.append([int(i)])
            run_end = along[i, 1]
    for prev, nxt in zip(runs[:-1], runs[1:], strict=True):
        a0 = max(along[j, 1] for j in prev)
        a1 = min(along[j, 0] for j in nxt)
        length = a1 - a0
        # The neighbours facing the gap: the rectangle of each run that reaches the gap.
        left = max(prev, key=lambda j: along[j, 1])
        right = min(nxt, key=lambda j: along[j, 0])
        v0 = min(across[left, 0], across[right, 0])
        v1 = max(across[left, 1], across[right, 1])
        v0, v1 = max(v0, band[0]), min(v1, band[1])
        # A kerb seen behind the gap (within ``kerb_reach`` behind the band, under at
        # least 30 % of the gap) bounds the slot.
        behind = (
            (kerb_across[:, 1] <= v0 + 0.1)
            & (kerb_across[:, 1] >= v0 - kerb_reach)
            & (np.minimum(kerb_along[:, 1], a1) - np.maximum(kerb_along[:, 0], a0) >= 0.3 * length)
        )
        if behind.any():
            v0 = float(kerb_across[behind, 1].max())
        depth = v1 - v0
        am, vm = (a0 + a1) / 2, (v0 + v1) / 2
        # An angled bay's minimum length is its width across the car.
        across_car = length * math.sin(angle) if kind == "angled" else length
        if across_car < min_len or (min_dep is not None and depth < min_dep):
            continue
        if kind == "angled":
            slots.append(_angled_slot(x0, y0, direction, angle, am, vm, length, depth))
            continue
        cx = x0 + am * u[0] + vm * v[0]
        cy = y0 + am * u[1] + vm * v[1]
        slots.append(
            Slot(float(cx), float(cy), float(direction), float(length), float(depth), kind)
        )
    return slots


def _angled_slot(x0, y0, direction, angle, am, vm, length, depth) -> Slot:
    """The angled bay whose parallelogram is centred at sheared row coordinates ``(am, vm)``
    from ``(x0, y0)`` (``am`` along the row parallel to the bays' sides), ``length`` long
    along the row and ``depth`` deep across it (:class:`~autopark_env.scene.Slot`)."""
    u_mid = am + vm * math.cos(angle) / math.sin(angle)  # back to plain row coordinates
    c, s = math.cos(direction), math.sin(direction)
    cx, cy = x0 + u_mid * c - vm * s, y0 + u_mid * s + vm * c
    return Slot(
        float(cx), float(cy), float(direction), float(length), float(depth), "angled", angle
    )
