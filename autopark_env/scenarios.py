"""Seeded generation of parallel and perpendicular parking scenes (numpy only).

One generator, one scene: everything is drawn from the ``numpy.random.Generator`` passed
in, in a fixed order, so ``reset(seed=s)`` always builds the same lot.

Layout (world frame, x along the aisle, y to the left): a kerb with its face at ``y = 0``
and a sidewalk behind it (trees, poles); the parked row at ``0 < y < row_depth`` with one
free slot; the aisle ``row_depth < y < row_depth + aisle_width``; beyond it a wall or a
row of cars (parallel) or the opposite perpendicular row.

Scene families (:data:`FAMILIES`) are named presets of :class:`SceneConfig` for the cases
beyond the paper's two scenes: narrow aisles that need the paper's Fig 3b manoeuvre, slots
down to the one-manoeuvre minimum, rows with gaps too small to park in before the slot, and
rows of bays marked by painted lines whose free bay has no parked car on one side or both,
and rows of angled (echelon) bays, entered forward or in reverse (:func:`_angled`).

Painted lines (``Box`` of kind 'marking', height 0) are :data:`MARKING_WIDTH` (0.12 m)
wide, the middle of the 0.10-0.15 m of road-marking standards, with the reflectivity of
road paint, ``INTENSITY["marking"]`` (0.85), on asphalt of 0.08: the LiDAR's ground returns
on a line are about ten times brighter than beside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from autopark_env.config_utils import check_choice, check_interval, check_range
from autopark_env.geometry import pose_from_body_center
from autopark_env.movers import MOVER_KINDS, draw_movers
from autopark_env.scene import INTENSITY, Box, Cylinder, ParkedCar, Scene, Slot
from autopark_env.vehicle_params import VehicleParams

__all__ = [
    "SceneConfig",
    "SceneFamily",
    "FAMILIES",
    "generate_scene",
    "check_vehicle_fits",
    "slot_goal_pose",
    "angled_entry",
    "KINDS",
    "START_MODES",
    "ENTRIES",
]

KINDS = ("parallel", "perpendicular")
START_MODES = ("search", "near")
ENTRIES = ("forward", "reverse")
"""How an angled bay is entered: nose first or rear first (:attr:`SceneConfig.angled_entry`)."""
BAY_ANGLE_RANGE_DEG = (30.0, 75.0)
"""The angles an angled row may have [deg]: the perception tells such a row from a
parallel or a perpendicular one (:func:`autopark_env.perception.slots.row_posture`)."""

KERB_WIDTH = 0.3  # [m]
KERB_HEIGHT = 0.15  # [m]
WALL_THICKNESS = 0.3  # [m]
MARKING_WIDTH = 0.12  # [m]
_FLOAT_RANGES = (
    ("parallel_slot_length", 0.8, 4.0),
    ("perpendicular_slot_width", 0.8, 4.0),
    ("parallel_aisle_width", 2.5, 20.0),
    ("perpendicular_aisle_width", 2.5, 20.0),
    ("perpendicular_opposite_gap", 0.0, 2.0),
    ("parallel_decoy_length", 0.3, 4.0),
    ("perpendicular_decoy_width", 0.3, 4.0),
    ("near_longitudinal_offset", -5.0, 5.0),
    ("near_lateral_offset", -2.0, 2.0),
    ("search_start_distance", 0.5, 30.0),
    ("angled_slot_width", 0.8, 4.0),
    ("angled_aisle_width", 2.5, 20.0),
)
"""The (min, max) fields of :class:`SceneConfig` and the limits of their values."""
_FLOAT_RANGES += (
    ("parallel_bay_length", 0.8, 4.0),
    ("perpendicular_bay_width", 0.8, 4.0),
    ("parallel_narrow_bay_length", 0.3, 4.0),
    ("perpendicular_narrow_bay_width", 0.3, 4.0),
)
_COUNT_RANGES = (
    "cars_before_slot",
    "cars_after_slot",
    "trees",
    "poles",
    "decoys",
    "narrow_bays",
    "empty_bays_after",
)
"""The (min, max) integer fields of :class:`SceneConfig` (each within [0, 20])."""


@dataclass(frozen=True)
class SceneFamily:
    """A named preset of :class:`SceneConfig` fields and what its scenes test."""

    fields: dict[str, Any]
    """The :class:`SceneConfig` values the family sets (the others keep their defaults)."""
    tests: str
    """What the family's scenes exercise, in one sentence (the README's scenario table)."""


FAMILIES: dict[str, SceneFamily] = {
    "default": SceneFamily(
        {}, "the paper's two scenes: slots 1.07-1.43x the one-manoeuvre minimum, wide aisles"
    ),
    "narrow_aisle": SceneFamily(
        {
            "perpendicular_aisle_width": (4.1, 4.5),
            "perpendicular_slot_width": (1.6, 1.8),
            "perpendicular_opposite_gap": (0.0, 0.0),
        },
        "perpendicular bays off aisles of 4.1-4.5 m, narrower than the 4.56 m that the exit "
        "of eq 5-6 sweeps (DEFAULT_CAR): the turn out starts deeper (Fig 3b, eq 7-8); bays "
        "of 1.6-1.8 car widths (2.86-3.22 m), wider than eq 8's minimum for the aisle (2.45 m "
        "at 4.1 m), some too narrow to turn out of from their centre",
    ),
    "tight": SceneFamily(
        {
            "parallel_slot_length": (1.407, 1.5),
            "perpendicular_slot_width": (1.224, 1.31),
            "exact_slot": True,
        },
        "free slots 1.00-1.07x the one-manoeuvre minimum (eq 3, eq 6; DEFAULT_CAR), measured "
        "between the neighbours' tilted outlines",
    ),
    "decoys": SceneFamily(
        {"decoys": (1, 2), "cars_before_slot": (3, 5)},
        "one or two gaps too small to park in (parallel 1.1-1.3 car lengths, 0.78-0.92x "
        "eq 3; perpendicular 0.9-1.05 car widths, 0.74-0.86x eq 6) before the real slot",
    ),
    "painted": SceneFamily(
        {"painted": True},
        "bays marked only by painted lines (0.12 m wide, reflectivity 0.85 on asphalt 0.08), "
        "the free bay with no parked car on one side or on both: a narrow marked bay before it "
        "(parallel 0.90-1.15 car lengths, <= 0.80x eq 3; perpendicular 0.75-1.0 car widths, "
        "<= 0.76x eq 6) and/or 1-2 empty bays after it; bays of 1.55-1.8 car lengths "
        "(parallel, 1.08-1.26x eq 3 between the lines) or 1.45-1.65 car widths "
        "(perpendicular, 1.13-1.29x eq 6)",
    ),
    "angled": SceneFamily(
        {"angled": True},
        "a row of angled (echelon) bays at 45 or 60 deg to the aisle, the free bay 1.4-1.75 "
        "car widths across (1.14-1.43x eq 6's width, the angled minimum of "
        ":func:`planners.slot_geometry.min_angled_slot`), between parked cars, slanted for "
        "the entry drawn (reverse: bays leaning back, the car backs in; forward: leaning "
        "forward, it drives in nose first), aisles of 5.5-7 m",
    ),
    "moving": SceneFamily(
        {"movers": ("pedestrian", "car"), "parallel_aisle_width": (6.0, 7.0)},
        "a pedestrian crossing the aisle ahead of the car and a car driving along the aisle "
        "toward it, yielding (:mod:`autopark_env.movers`); parallel aisles of 6-7 m, so that "
        "the oncoming car passes the searching car",
    ),
}
"""The scene families, by name: ``SceneConfig(family=name)``, or ``config={"scene":
{"family": name}}`` at ``gym.make``. Sizes are in the generator's units (car lengths, car
widths, metres), so the multiples of the minima quoted hold for ``DEFAULT_CAR``."""

_FAMILY_DEFAULTS: dict[str, Any] = {
    "parallel_slot_length": (1.5, 1.9),
    "perpendicular_slot_width": (1.4, 1.75),
    "perpendicular_aisle_width": (6.0, 7.5),
    "perpendicular_opposite_gap": (0.1, 0.4),
    "cars_before_slot": (2, 4),
    "exact_slot": False,
    "decoys": (0, 0),
    "painted": False,
    "angled": False,
    "movers": (),
    "parallel_aisle_width": (5.0, 7.0),
}
"""Values of the fields a family may set (default None), where the family leaves them."""
START_CLEARANCE = 0.2
"""Least gap [m] a start footprint keeps from the parked row and the far side of the aisle."""
START_ROOM = 2.0
"""Least room [m] the scene bounds leave ahead of and behind the start footprint."""


@dataclass(frozen=True)
class SceneConfig:
    """Ranges the scene generator draws from (uniformly, unless said otherwise).

    A field whose default is None takes its value from ``family`` (:data:`FAMILIES`), or,
    where the family does not set it, the default its docstring names; a value given
    explicitly overrides the family's.
    """

    family: str = "default"
    """Named preset, one of :data:`FAMILIES`."""
    parallel_slot_length: tuple[float, float] | None = None
    """Free length of a parallel slot, in multiples of the ego car's length; default
    (1.5, 1.9). The paper's one-manoeuvre minimum (eq 3, l_s = 0.2 m) is 6.02 m = 1.406 car
    lengths for the default car."""
    perpendicular_slot_width: tuple[float, float] | None = None
    """Free width of a perpendicular slot, in multiples of the ego car's width; default
    (1.4, 1.75). The minimum of eq 6 (l_s = 0.2 m) is 2.19 m = 1.223 car widths for the
    default car."""
    exact_slot: bool | None = None
    """Whether the drawn slot length is the free gap between the neighbours' tilted outlines
    (the cars after the slot move along the row to make it so); default False: it is the gap
    between their untilted extents, and tilted neighbours take up to a few centimetres
    (parallel) or about 0.15 m (perpendicular) off it."""
    parallel_aisle_width: tuple[float, float] | None = None
    """Clear width between the parallel row and the obstacles opposite [m]; default
    (5.0, 7.0)."""
    perpendicular_aisle_width: tuple[float, float] | None = None
    """Clear width between the perpendicular row and the opposite row [m] (the drivable
    bounds end there); default (6.0, 7.5). The wide-aisle exit of eq 5-6 sweeps 4.56 m for
    the default car."""
    perpendicular_opposite_gap: tuple[float, float] | None = None
    """Gap between the far side of a perpendicular aisle (where the drivable bounds end)
    and the nearest bumpers of the opposite row [m]; default (0.1, 0.4)."""
    cars_before_slot: tuple[int, int] | None = None
    """Parked cars passed before the slot (inclusive range); default (2, 4)."""
    decoys: tuple[int, int] | None = None
    """Gaps too small to park in among the cars before the slot (inclusive range), each
    between two of them, at random places; default (0, 0). At most
    ``cars_before_slot[0] - 1``."""
    parallel_decoy_length: tuple[float, float] = (1.1, 1.3)
    """Length of a parallel decoy gap, in multiples of the ego car's length (eq 3's minimum
    is 1.406 for the default car)."""
    perpendicular_decoy_width: tuple[float, float] = (0.9, 1.05)
    """Width of a perpendicular decoy gap, in multiples of the ego car's width (eq 6's
    minimum is 1.223 for the default car)."""
    cars_after_slot: tuple[int, int] = (1, 3)
    """Parked cars after the slot (inclusive range)."""
    trees: tuple[int, int] = (1, 3)
    """Trees on the sidewalk behind the kerb (inclusive range)."""
    poles: tuple[int, int] = (1, 3)
    """Lamp posts on the sidewalk (inclusive range)."""
    painted: bool | None = None
    """Whether the row is laid out in bays marked by painted lines, the free bay with no
    parked car on one side or on both; default False. Every bay of a painted row has the
    same size; the cars stand in bays, at least 0.15 m from the lines where the bay allows.
    Along the row, in the search direction: ``cars_before_slot`` occupied bays, then
    ``narrow_bays`` empty marked bays too small to park in, the free bay (``scene.slot``,
    between the inner edges of its two lines), ``empty_bays_after`` empty bays, and
    ``cars_after_slot`` occupied bays. With no narrow bay drawn, at least one empty bay
    follows the free one, so a car bounds the free bay on one side at most. The free bay is
    thus the first empty bay at least as large as the one-manoeuvre minimum that a driver
    searching along the row passes (the rule ``scene.slot`` follows, and with it the
    evaluator's success and wrong slots). Parallel bays are closed by lines across the
    parking lane that stop 0.3 m short of its edge line (:func:`_painted_parallel`)."""
    parallel_bay_length: tuple[float, float] = (1.55, 1.8)
    """Painted row: bay length along the kerb (line centre to line centre), in multiples
    of the ego car's length."""
    perpendicular_bay_width: tuple[float, float] = (1.45, 1.65)
    """Painted row: bay width along the row (line centre to line centre), in multiples of
    the ego car's width."""
    parallel_narrow_bay_length: tuple[float, float] = (0.9, 1.15)
    """Painted row: length of a narrow parallel bay (a motorcycle or no-parking bay), in
    multiples of the ego car's length."""
    perpendicular_narrow_bay_width: tuple[float, float] = (0.75, 1.0)
    """Painted row: width of a narrow perpendicular bay, in multiples of the ego car's width."""
    narrow_bays: tuple[int, int] = (0, 1)
    """Painted row: empty narrow bays just before the free bay (inclusive range)."""
    empty_bays_after: tuple[int, int] = (0, 2)
    """Painted row: empty bays just after the free bay (inclusive range; at least 1 where no
    narrow bay is drawn)."""
    angled: bool | None = None
    """Whether the row is a row of angled (echelon) bays, whatever the env's ``kind``
    (the scene's kind is then 'angled'); default False. The cars stand at the bay angle to
    the row, their bays marked by painted lines along them in the middle of every gap and
    just outside the free bay, which lies between the facing sides of its two parked
    neighbours (``scene.slot``: the bay's parallelogram between those sides, the kerb and
    the row's aisle edge, see :class:`~autopark_env.scene.Slot`). Bays lean back (the axis out of the bay points
    ahead along the search direction) for a reverse entry and forward for a forward entry,
    so that a car driving along the aisle turns into them by the bay angle."""
    bay_angle_deg: tuple[float, ...] = (45.0, 60.0)
    """Angled row: the bay angles to the row direction [deg], one drawn per scene (uniformly
    among them), each within :data:`BAY_ANGLE_RANGE_DEG`."""
    angled_entry: tuple[str, ...] = ("forward", "reverse")
    """Angled row: the entries, each one of :data:`ENTRIES`, one drawn per scene; the goal
    follows it (reverse: rear in, the nose toward the aisle; forward: nose in)."""
    angled_slot_width: tuple[float, float] = (1.4, 1.75)
    """Angled row: the free bay's width across the car (between its neighbours' facing
    sides), in multiples of the ego car's width (eq 6's minimum, the angled bay's too,
    is 1.223)."""
    angled_aisle_width: tuple[float, float] = (5.5, 7.0)
    """Angled row: clear width of the aisle between the row's aisle edge and the opposite
    row [m]."""
    near_longitudinal_offset: tuple[float, float] = (-0.5, 1.5)
    """'near' start: offset of the rear axle along the aisle from the nominal start point [m]."""
    near_lateral_offset: tuple[float, float] = (-0.3, 0.3)
    """'near' start: lateral offset from the nominal start point [m]."""
    near_yaw_offset_deg: float = 5.0
    """'near' start: heading drawn within +- this many degrees of the aisle direction."""
    search_start_distance: tuple[float, float] = (3.0, 6.0)
    """'search' start: distance of the front bumper behind the first parked car [m]."""
    movers: tuple[str, ...] | None = None
    """Moving obstacles, each one of :data:`autopark_env.movers.MOVER_KINDS` ('pedestrian',
    'car'), at most one of each; default (): none. Drawn after everything static, so a
    scene without movers is the scene the same seed draws without them asked for."""

    def __post_init__(self) -> None:
        check_choice("scene.family", self.family, tuple(FAMILIES))
        preset = FAMILIES[self.family].fields
        for name, default in _FAMILY_DEFAULTS.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, preset.get(name, default))
        movers = self.movers
        if isinstance(movers, str) or not isinstance(movers, (tuple, list)):
            raise ValueError(f"scene.movers must be a list of {list(MOVER_KINDS)}, got {movers!r}")
        for kind in movers:
            check_choice("scene.movers", kind, MOVER_KINDS)
        if len(set(movers)) != len(movers):
            raise ValueError(f"scene.movers may name each kind once, got {list(movers)}")
        object.__setattr__(self, "movers", tuple(str(k) for k in movers))
        # Ranges are stored as checked: tuples of Python floats (ints for the counts).
        for name, low, high in _FLOAT_RANGES:
            value = check_interval(f"scene.{name}", getattr(self, name), low, high)
            object.__setattr__(self, name, value)
        for name in _COUNT_RANGES:
            value = getattr(self, name)
            lo, hi = check_interval(f"scene.{name}", value, 0, 20)
            if lo != int(lo) or hi != int(hi):
                raise ValueError(f"scene.{name} must hold integers, got {value}")
            object.__setattr__(self, name, (int(lo), int(hi)))
        if self.cars_before_slot[0] < 1 or self.cars_after_slot[0] < 1:
            raise ValueError("scene.cars_before_slot and scene.cars_after_slot must start at >= 1")
        if self.decoys[1] > self.cars_before_slot[0] - 1:
            raise ValueError(
                f"scene.decoys must stay below scene.cars_before_slot's minimum (a decoy lies "
                f"between two cars before the slot), got decoys {self.decoys} with "
                f"cars_before_slot {self.cars_before_slot}"
            )
        for name in ("exact_slot", "painted", "angled"):
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"scene.{name} must be True or False, got {value!r}")
            object.__setattr__(self, name, bool(value))
        if self.painted and self.exact_slot:
            raise ValueError("scene.exact_slot cannot be set with scene.painted (lines bound it)")
        if self.painted and self.decoys != (0, 0):
            raise ValueError(
                f"scene.decoys must be (0, 0) with scene.painted (narrow_bays are its too-small "
                f"slots), got {self.decoys}"
            )
        self._check_angled()
        yaw = check_range("scene.near_yaw_offset_deg", self.near_yaw_offset_deg, 0.0, 45.0)
        object.__setattr__(self, "near_yaw_offset_deg", yaw)

    def _check_angled(self) -> None:
        """Validate (and store as tuples) the angled row's angles and entries."""
        angles = self.bay_angle_deg
        if isinstance(angles, (int, float)) and not isinstance(angles, bool):
            angles = (angles,)
        if isinstance(angles, str) or not isinstance(angles, (tuple, list)) or not angles:
            raise ValueError(
                f"scene.bay_angle_deg must be a non-empty list of angles [deg], got {angles!r}"
            )
        lo, hi = BAY_ANGLE_RANGE_DEG
        angles = tuple(check_range("scene.bay_angle_deg", a, lo, hi) for a in angles)
        object.__setattr__(self, "bay_angle_deg", angles)
        entries = self.angled_entry
        if isinstance(entries, str) or not isinstance(entries, (tuple, list)) or not entries:
            raise ValueError(
                f"scene.angled_entry must be a non-empty list of {list(ENTRIES)}, got {entries!r}"
            )
        for entry in entries:
            check_choice("scene.angled_entry", entry, ENTRIES)
        if len(set(entries)) != len(entries):
            raise ValueError(f"scene.angled_entry may name each entry once, got {list(entries)}")
        object.__setattr__(self, "angled_entry", tuple(str(e) for e in entries))
        if self.angled:
            for name in ("painted", "exact_slot"):
                if getattr(self, name):
                    raise ValueError(f"scene.{name} cannot be set with scene.angled")
            if self.decoys != (0, 0):
                raise ValueError(
                    f"scene.decoys must be (0, 0) with scene.angled, got {self.decoys}"
                )


def _draw_parked_car(
    rng: np.random.Generator, x: float, y: float, yaw: float, length: float, width: float
) -> ParkedCar:
    height = rng.uniform(1.40, 1.70)
    body_height = rng.uniform(0.80, 0.95)
    cabin_length = length * rng.uniform(0.45, 0.60)
    return ParkedCar(
        x=x,
        y=y,
        yaw=yaw,
        length=length,
        width=width,
        height=height,
        body_height=body_height,
        clearance=rng.uniform(0.14, 0.20),
        cabin_length=cabin_length,
        cabin_offset=length * rng.uniform(0.02, 0.10),
        paint=rng.uniform(0.2, 0.7),
    )


def _draw_sizes(rng: np.random.Generator) -> tuple[float, float]:
    return rng.uniform(3.8, 5.0), rng.uniform(1.65, 1.95)


def _integers(rng: np.random.Generator, interval: tuple[int, int]) -> int:
    return int(rng.integers(int(interval[0]), int(interval[1]) + 1))


def generate_scene(
    kind: str,
    rng: np.random.Generator,
    vehicle: VehicleParams,
    config: SceneConfig | None = None,
    start: str = "near",
) -> Scene:
    """Draw one scene of ``kind`` ('parallel' or 'perpendicular') from ``rng``; with
    ``config.angled`` a row of angled bays (scene kind 'angled') instead."""
    check_choice("kind", kind, KINDS)
    check_choice("start", start, START_MODES)
    config = config or SceneConfig()
    if config.angled:
        return _angled(rng, vehicle, config, start)
    if config.painted:
        if kind == "parallel":
            return _painted_parallel(rng, vehicle, config, start)
        return _painted_perpendicular(rng, vehicle, config, start)
    if kind == "parallel":
        return _parallel(rng, vehicle, config, start)
    return _perpendicular(rng, vehicle, config, start)


def _row(rng, n_before, n_after, slot_length, gap_range, place, decoys=()):
    """Lay a row of cars along +x with one free gap of ``slot_length``.

    ``place(rng, x_start)`` makes one car whose row extent starts at ``x_start``; it returns
    the car and its extent along the row. ``decoys``: ``(index, length)`` pairs, the gap
    before car ``index`` (of the cars before the slot) made ``length`` long instead of
    drawn from ``gap_range``. Returns the cars and the x interval of the free slot.
    """
    decoy_lengths = dict(decoys)
    cars = []
    x = 0.0
    slot = None
    for i in range(n_before + n_after):
        if i == n_before:
            slot = (x, x + slot_length)
            x += slot_length
        elif i in decoy_lengths:
            x += decoy_lengths[i]
        elif i > 0:
            x += rng.uniform(*gap_range)
        car, extent = place(rng, x)
        cars.append(car)
        x += extent
    return cars, slot


def _draw_decoys(rng, config, n_before, unit, sizes) -> tuple[tuple[int, float], ...]:
    """``(index, length)`` of the decoy gaps (see :func:`_row`): how many from
    ``config.decoys``, before which of the cars 1 .. n_before - 1, and their lengths,
    ``sizes`` (multiples of ``unit`` [m]). No draw at all when the config has no decoys, so
    that the scenes of a config without them keep their draws."""
    if config.decoys == (0, 0):
        return ()
    count = _integers(rng, config.decoys)  # at most n_before - 1 (SceneConfig checks)
    where = sorted(int(i) + 1 for i in rng.choice(n_before - 1, size=count, replace=False))
    return tuple((i, float(rng.uniform(*sizes)) * unit) for i in where)


def _free_gap(cars, n_before: int) -> tuple[float, float]:
    """The x interval between the outlines of the slot's neighbours (tilted cars reach a
    little beyond their nominal extent)."""
    return float(cars[n_before - 1].polygon()[:, 0].max()), float(
        cars[n_before].polygon()[:, 0].min()
    )


def _exact_slot(cars, n_before: int, slot_length: float) -> list:
    """The row with the cars after the slot moved along x so that the free gap between the
    neighbours' outlines is ``slot_length``."""
    s0, s1 = _free_gap(cars, n_before)
    shift = slot_length - (s1 - s0)
    return cars[:n_before] + [replace(c, x=c.x + shift) for c in cars[n_before:]]


def _sidewalk(rng, config, x_min, x_max) -> list[Cylinder]:
    items = []
    for _ in range(_integers(rng, config.trees)):
        x, y = rng.uniform(x_min, x_max), -rng.uniform(1.2, 2.5)
        trunk_r = rng.uniform(0.12, 0.25)
        crown_base = rng.uniform(2.4, 3.0)
        items.append(Cylinder(x, y, trunk_r, 0.0, crown_base, "trunk", INTENSITY["bark"]))
        items.append(
            Cylinder(
                x,
                y,
                rng.uniform(1.2, 2.2),
                crown_base,
                crown_base + rng.uniform(2.0, 4.0),
                "crown",
                INTENSITY["foliage"],
            )
        )
    for _ in range(_integers(rng, config.poles)):
        x, y = rng.uniform(x_min, x_max), -rng.uniform(0.6, 1.0)
        items.append(
            Cylinder(
                x,
                y,
                rng.uniform(0.06, 0.10),
                0.0,
                rng.uniform(3.5, 6.0),
                "pole",
                INTENSITY["metal"],
            )
        )
    return items


def _kerb(x_min, x_max) -> Box:
    return Box(
        (x_min + x_max) / 2,
        -KERB_WIDTH / 2,
        0.0,
        x_max - x_min,
        KERB_WIDTH,
        KERB_HEIGHT,
        "kerb",
        INTENSITY["kerb"],
    )


def _lateral_reach(vehicle: VehicleParams, yaw: float) -> tuple[float, float]:
    """How far the footprint at heading ``yaw`` reaches below and above its rear axle [m].

    Valid for ``|yaw| <= 90 deg`` (start headings stay within 45 deg of the aisle).
    """
    s, half = math.sin(yaw), 0.5 * vehicle.width * math.cos(yaw)
    rear, front = -vehicle.rear_overhang * s, (vehicle.wheelbase + vehicle.front_overhang) * s
    return half - min(rear, front), half + max(rear, front)


def _fitting_yaw(yaw: float, vehicle: VehicleParams, aisle_width: float) -> float:
    """``yaw`` turned toward the aisle's direction until the footprint fits across the aisle.

    Across the aisle the footprint spans ``L |sin yaw| + W cos yaw``, which grows with
    ``|yaw|`` up to 45 deg for a car no wider than long; it fills the room ``H`` (the aisle
    less ``START_CLEARANCE`` on each side) at ``asin(H / hypot(L, W)) - atan2(W, L)``.
    ``yaw`` is returned unchanged if the footprint fits already, or if the car is too wide
    for the aisle even straight.
    """
    room = aisle_width - 2.0 * START_CLEARANCE - 1e-9
    length, width = vehicle.length, vehicle.width
    if length * abs(math.sin(yaw)) + width * math.cos(yaw) <= room or width >= room:
        return yaw
    limit = math.asin(room / math.hypot(length, width)) - math.atan2(width, length)
    return math.copysign(min(abs(yaw), max(limit, 0.0)), yaw)


def _inside_aisle(y: float, yaw: float, vehicle, row_depth: float, aisle_width: float) -> float:
    """The rear-axle ``y``, moved to keep the footprint ``START_CLEARANCE`` inside the aisle.

    The aisle runs from the row (``row_depth``) to the far side (``row_depth +
    aisle_width``). ``y`` is returned unchanged when the footprint is inside already, or
    when at heading ``yaw`` it is wider than the aisle.
    """
    below, above = _lateral_reach(vehicle, yaw)
    lo = row_depth + START_CLEARANCE + below
    hi = row_depth + aisle_width - START_CLEARANCE - above
    if lo > hi:
        return y
    return min(max(y, lo), hi)


def check_vehicle_fits(vehicle: VehicleParams, config: SceneConfig, kinds=KINDS) -> None:
    """Raise a ``ValueError`` if the car may not fit its start in the aisle of ``kinds``.

    A start pose lies in the aisle with ``START_CLEARANCE`` on both sides (its heading and
    lateral offset are limited to what fits), so every aisle the config can draw must be
    wider than the car by twice that; then every draw has a free start. An angled row
    (``config.angled``) has its own aisle, whatever the kinds.
    """
    need = vehicle.width + 2.0 * START_CLEARANCE
    if config.angled:
        kinds = ("angled",)
    for kind in kinds:
        name = f"{kind}_aisle_width"
        narrowest = getattr(config, name)[0]
        if narrowest <= need:
            raise ValueError(
                f"scene.{name} must start above {need:g} m for a car {vehicle.width:g} m "
                f"wide (its width plus {START_CLEARANCE:g} m on each side, to start in the "
                f"aisle), got {getattr(config, name)}"
            )


def slot_goal_pose(slot: Slot, vehicle: VehicleParams) -> tuple[float, float, float]:
    """The goal of a slot: the rear-axle pose ``(x, y, yaw)`` [m, m, rad] of ``vehicle``
    with its body centred in the slot.

    Parallel: heading along the slot's axis ``slot.yaw`` (the row direction, the way the
    aisle is driven). Perpendicular: reversed in, the nose out of the slot toward the
    aisle, heading ``slot.yaw + pi / 2``: of the axis's two directions, the one to the left
    of the row direction, which has the row on its right (the scenes' convention and the
    perception's, :func:`autopark_env.perception.slots.detect_slots`). Angled: the body
    centred in the bay's parallelogram, along the bay's axis, rear in (heading out of the
    bay, ``slot.yaw + slot.angle``) for a bay leaning back, nose in (``slot.yaw +
    slot.angle - pi``) for one leaning forward (:func:`angled_entry`).
    The one rule for the
    scene's true goal and the env's perceived goal (``goal_source="perception"``).
    """
    if slot.kind == "parallel":
        yaw = slot.yaw
    elif slot.kind == "perpendicular":
        yaw = slot.yaw + math.pi / 2
    elif slot.kind == "angled":
        yaw = slot.yaw + slot.angle - (0.0 if angled_entry(slot) == "reverse" else math.pi)
    else:
        raise ValueError(
            f"slot.kind must be 'parallel', 'perpendicular' or 'angled' for a goal in the "
            f"slot, got {slot.kind!r}"
        )
    return tuple(float(v) for v in pose_from_body_center((slot.x, slot.y, yaw), vehicle))


def angled_entry(slot: Slot) -> str:
    """How an angled bay is entered, from its slant: 'reverse' when its axis out of the bay
    points ahead along the row (``slot.angle < pi / 2``: a car driving along the row passes
    it and backs in, turning by the angle), else 'forward' (it turns in nose first). The
    scenes lean their bays so (:attr:`SceneConfig.angled`); the perception reads the slant."""
    if slot.angle is None:
        raise ValueError(f"slot.angle must be set for an angled bay, got kind {slot.kind!r}")
    return "reverse" if slot.angle <= math.pi / 2 else "forward"


def _finish(
    kind,
    rng,
    vehicle,
    config,
    start,
    cars,
    boxes,
    cylinders,
    slot,
    row_depth,
    aisle_width,
    x_lo,
    x_hi,
    near_nominal,
):
    goal = slot_goal_pose(slot, vehicle)
    if start == "near":
        dx = rng.uniform(*config.near_longitudinal_offset)
        dy = rng.uniform(*config.near_lateral_offset)
        dyaw = math.radians(rng.uniform(-config.near_yaw_offset_deg, config.near_yaw_offset_deg))
        x, y, yaw = near_nominal[0] + dx, near_nominal[1] + dy, dyaw
    else:
        d = rng.uniform(*config.search_start_distance)
        front_x = x_lo - d
        y = row_depth + rng.uniform(0.9, 1.5) + vehicle.width / 2
        x = front_x - vehicle.wheelbase - vehicle.front_overhang
        yaw = math.radians(rng.uniform(-2.0, 2.0))
    yaw = _fitting_yaw(yaw, vehicle, aisle_width)
    start_pose = (x, _inside_aisle(y, yaw, vehicle, row_depth, aisle_width), yaw)
    # 12 m of room beyond the row and behind the start, and at least START_ROOM beyond the
    # start footprint (a large turning radius puts a perpendicular 'near' start past the row).
    front_reach = math.hypot(vehicle.wheelbase + vehicle.front_overhang, vehicle.width / 2)
    rear_reach = math.hypot(vehicle.rear_overhang, vehicle.width / 2)
    x_min = min(x_lo, x) - max(12.0, rear_reach + START_ROOM)
    x_max = max(x_hi + 12.0, x + front_reach + START_ROOM)
    bounds = (x_min, x_max, -KERB_WIDTH, row_depth + aisle_width)
    movers = ()
    if config.movers:  # no draw at all without movers: the other scenes keep their draws
        movers = draw_movers(
            rng,
            config.movers,
            start_pose,
            start,
            vehicle.wheelbase + vehicle.front_overhang,
            vehicle.rear_overhang,
            bounds,
            row_depth,
            aisle_width,
            _draw_parked_car,
        )
    return Scene(
        kind=kind,
        cars=tuple(cars),
        boxes=tuple(boxes),
        cylinders=tuple(cylinders),
        slot=slot,
        goal=goal,
        start=tuple(float(v) for v in start_pose),
        bounds=bounds,
        row_depth=row_depth,
        aisle_width=aisle_width,
        movers=movers,
        near_start=(float(near_nominal[0]), float(near_nominal[1]), 0.0),
    )


def _parallel(rng, vehicle, config, start) -> Scene:
    slot_length = rng.uniform(*config.parallel_slot_length) * vehicle.length
    n_before = _integers(rng, config.cars_before_slot)
    n_after = _integers(rng, config.cars_after_slot)

    def place(rng, x0):
        length, width = _draw_sizes(rng)
        kerb_gap = rng.uniform(0.15, 0.35)
        yaw = math.radians(rng.uniform(-1.5, 1.5))
        car = _draw_parked_car(rng, x0 + length / 2, kerb_gap + width / 2, yaw, length, width)
        return car, length

    decoys = _draw_decoys(rng, config, n_before, vehicle.length, config.parallel_decoy_length)
    cars, _ = _row(rng, n_before, n_after, slot_length, (0.8, 2.0), place, decoys)
    if config.exact_slot:
        cars = _exact_slot(cars, n_before, slot_length)
    before, after = cars[n_before - 1], cars[n_before]
    s0, s1 = _free_gap(cars, n_before)
    outer = [float(c.polygon()[:, 1].max()) for c in cars]
    row_depth = max(max(outer), vehicle.width + 0.4)
    slot_depth = max(
        float(before.polygon()[:, 1].max()), float(after.polygon()[:, 1].max()), vehicle.width + 0.3
    )
    slot = Slot((s0 + s1) / 2, slot_depth / 2, 0.0, s1 - s0, slot_depth, "parallel")

    x_lo = float(cars[0].polygon()[:, 0].min())
    x_hi = float(cars[-1].polygon()[:, 0].max())
    aisle = rng.uniform(*config.parallel_aisle_width)
    top = row_depth + aisle
    boxes = [_kerb(x_lo - 25.0, x_hi + 15.0)]
    # A painted edge line along the parking lane.
    boxes.append(
        Box(
            (x_lo + x_hi) / 2 - 5.0,
            row_depth + 0.1,
            0.0,
            x_hi - x_lo + 20.0,
            MARKING_WIDTH,
            0.0,
            "marking",
            INTENSITY["marking"],
        )
    )
    _parallel_far_side(rng, top, x_lo, x_hi, cars, boxes)
    cylinders = _sidewalk(rng, config, x_lo - 20.0, x_hi + 10.0)

    # Nominal 'near' start: alongside the car ahead of the slot, 1 m of lateral gap,
    # rear axle about at that car's rear bumper (the classic parallel-parking start).
    near = (s1 + 0.5, row_depth + 1.0 + vehicle.width / 2)
    return _finish(
        "parallel",
        rng,
        vehicle,
        config,
        start,
        cars,
        boxes,
        cylinders,
        slot,
        row_depth,
        aisle,
        x_lo,
        x_hi,
        near,
    )


def _perpendicular(rng, vehicle, config, start) -> Scene:
    slot_width = rng.uniform(*config.perpendicular_slot_width) * vehicle.width
    n_before = _integers(rng, config.cars_before_slot)
    n_after = _integers(rng, config.cars_after_slot)
    bay_depth = rng.uniform(5.0, 5.5)

    def place(rng, x0):
        length, width = _draw_sizes(rng)
        back_gap = rng.uniform(0.15, 0.5)
        yaw = (math.pi / 2 if rng.uniform() < 0.5 else -math.pi / 2) + math.radians(
            rng.uniform(-2.0, 2.0)
        )
        y = back_gap + length / 2
        car = _draw_parked_car(rng, x0 + width / 2, y, yaw, length, width)
        return car, width

    decoys = _draw_decoys(rng, config, n_before, vehicle.width, config.perpendicular_decoy_width)
    cars, _ = _row(rng, n_before, n_after, slot_width, (0.5, 0.9), place, decoys)
    if config.exact_slot:
        cars = _exact_slot(cars, n_before, slot_width)
    before = cars[n_before - 1]
    s0, s1 = _free_gap(cars, n_before)
    row_depth = max(bay_depth, max(float(c.polygon()[:, 1].max()) for c in cars))
    slot_depth = row_depth
    slot = Slot((s0 + s1) / 2, slot_depth / 2, 0.0, s1 - s0, slot_depth, "perpendicular")

    x_lo = float(cars[0].polygon()[:, 0].min())
    x_hi = float(cars[-1].polygon()[:, 0].max())
    aisle = rng.uniform(*config.perpendicular_aisle_width)
    top = row_depth + aisle
    boxes = [_kerb(x_lo - 25.0, x_hi + 15.0)]
    # Bay lines on the ground at the middle of every gap, and at the slot's edges.
    edges = [s0 - 0.05, s1 + 0.05]
    for a, b in zip(cars[:-1], cars[1:], strict=True):
        if a is before:
            continue
        edges.append((float(a.polygon()[:, 0].max()) + float(b.polygon()[:, 0].min())) / 2)
    for ex in edges:
        boxes.append(
            Box(
                ex,
                bay_depth / 2,
                0.0,
                MARKING_WIDTH,
                bay_depth,
                0.0,
                "marking",
                INTENSITY["marking"],
            )
        )
    _opposite_row(rng, config, top, bay_depth, x_lo, x_hi, cars, boxes)
    cylinders = _sidewalk(rng, config, x_lo - 20.0, x_hi + 10.0)

    # Nominal 'near' start: in the aisle, heading along it, the rear axle one turning
    # radius past the slot centre, so one reverse arc turns the car into the slot.
    near = (slot.x + vehicle.min_turning_radius + 0.5, row_depth + 1.2 + vehicle.width / 2)
    return _finish(
        "perpendicular",
        rng,
        vehicle,
        config,
        start,
        cars,
        boxes,
        cylinders,
        slot,
        row_depth,
        aisle,
        x_lo,
        x_hi,
        near,
    )


def _parallel_far_side(rng, top, x_lo, x_hi, cars, boxes) -> None:
    """Across a parallel aisle (its far side at ``top``): a wall or a row of parked cars,
    appended to ``cars`` or ``boxes``."""
    if rng.uniform() < 0.5:
        boxes.append(
            Box(
                (x_lo + x_hi) / 2 - 5.0,
                top + WALL_THICKNESS / 2,
                0.0,
                x_hi - x_lo + 40.0,
                WALL_THICKNESS,
                rng.uniform(2.0, 3.0),
                "wall",
                INTENSITY["wall"],
            )
        )
    else:
        x = x_lo - 20.0
        while x < x_hi + 10.0:
            length, width = _draw_sizes(rng)
            yaw = math.pi * (rng.uniform() < 0.5) + math.radians(rng.uniform(-1.5, 1.5))
            cars.append(
                _draw_parked_car(rng, x + length / 2, top + width / 2 + 0.05, yaw, length, width)
            )
            x += length + rng.uniform(0.8, 3.0)


def _opposite_row(rng, config, top, bay_depth, x_lo, x_hi, cars, boxes) -> None:
    """Across a perpendicular aisle (its far side at ``top``): the opposite row, nose or tail
    toward the aisle, with a wall behind it, appended to ``cars`` and ``boxes``."""
    x = x_lo - 20.0
    while x < x_hi + 10.0:
        length, width = _draw_sizes(rng)
        yaw = (math.pi / 2 if rng.uniform() < 0.5 else -math.pi / 2) + math.radians(
            rng.uniform(-2.0, 2.0)
        )
        cars.append(
            _draw_parked_car(
                rng,
                x + width / 2,
                top + rng.uniform(*config.perpendicular_opposite_gap) + length / 2,
                yaw,
                length,
                width,
            )
        )
        x += width + rng.uniform(0.5, 1.2)
    boxes.append(
        Box(
            (x_lo + x_hi) / 2 - 5.0,
            top + bay_depth + WALL_THICKNESS / 2,
            0.0,
            x_hi - x_lo + 40.0,
            WALL_THICKNESS,
            2.5,
            "wall",
            INTENSITY["wall"],
        )
    )


def _marking(x: float, y: float, length: float, width: float) -> Box:
    """A painted line on the ground, ``length`` along x and ``width`` along y [m]."""
    return Box(x, y, 0.0, length, width, 0.0, "marking", INTENSITY["marking"])


LINE_CLEARANCE = 0.15
"""Least gap [m] a parked car of a painted row keeps from its bay's lines, where the bay is
wide enough (else it stands in the middle)."""
PARALLEL_LINE_GAP = 0.3
"""Least gap [m] between the ends of a painted parallel row's lines across the lane and the
near edge of the lane's edge line (apart, the expert tells the lines across from the line
along the row)."""


def _painted_bays(rng, config, unit, bay_range, narrow_range, n_before, n_after):
    """The bays of a painted row along +x from 0: their edges (line centres) and which hold
    a car; the index of the free bay. Draws the bay size, the narrow bays' count and sizes,
    then the empty bays after, in that order."""
    bay = rng.uniform(*bay_range) * unit
    n_narrow = _integers(rng, config.narrow_bays)
    narrow = [rng.uniform(*narrow_range) * unit for _ in range(n_narrow)]
    n_empty = _integers(rng, config.empty_bays_after)
    if n_narrow == 0:
        n_empty = max(n_empty, 1)  # a car bounds the free bay on one side at most
    sizes = [bay] * n_before + narrow + [bay] * (1 + n_empty) + [bay] * n_after
    occupied = [True] * n_before + [False] * (n_narrow + 1 + n_empty) + [True] * n_after
    edges = np.concatenate([[0.0], np.cumsum(sizes)])
    return edges, occupied, n_before + n_narrow


def _in_bay(rng, a: float, b: float, half_extent: float) -> float:
    """Centre [m] of a car ``half_extent`` wide along the row in the bay between the line
    centres ``a`` and ``b``: drawn so that it keeps ``LINE_CLEARANCE`` from the lines'
    inner edges, or the bay's middle where it cannot."""
    room = (b - a) / 2 - MARKING_WIDTH / 2 - half_extent - LINE_CLEARANCE
    return (a + b) / 2 + rng.uniform(-1.0, 1.0) * max(room, 0.0)


def _painted_parallel(rng, vehicle, config, start) -> Scene:
    """A parallel row in painted bays: lines across the lane from the kerb face to
    ``PARALLEL_LINE_GAP`` short of the lane's edge line; the free bay, between the inner
    edges of its lines, is as deep as they are long."""
    n_before = _integers(rng, config.cars_before_slot)
    n_after = _integers(rng, config.cars_after_slot)
    edges, occupied, free = _painted_bays(
        rng,
        config,
        vehicle.length,
        config.parallel_bay_length,
        config.parallel_narrow_bay_length,
        n_before,
        n_after,
    )
    line_length = max(2.4, vehicle.width + 0.4)
    cars = []
    for a, b, taken in zip(edges[:-1], edges[1:], occupied, strict=True):
        if not taken:
            continue
        length, width = _draw_sizes(rng)
        kerb_gap = rng.uniform(0.15, 0.35)
        yaw = math.radians(rng.uniform(-1.5, 1.5))
        half = 0.5 * (length * abs(math.cos(yaw)) + width * abs(math.sin(yaw)))
        cars.append(
            _draw_parked_car(
                rng, _in_bay(rng, a, b, half), kerb_gap + width / 2, yaw, length, width
            )
        )
    outer = max(float(c.polygon()[:, 1].max()) for c in cars)
    # The edge line (centred 0.1 m beyond row_depth) starts PARALLEL_LINE_GAP beyond the lines.
    row_depth = max(outer, line_length + PARALLEL_LINE_GAP + MARKING_WIDTH / 2 - 0.1)
    s0, s1 = edges[free] + MARKING_WIDTH / 2, edges[free + 1] - MARKING_WIDTH / 2
    slot = Slot((s0 + s1) / 2, line_length / 2, 0.0, s1 - s0, line_length, "parallel")

    x_lo = float(cars[0].polygon()[:, 0].min())
    x_hi = float(cars[-1].polygon()[:, 0].max())
    aisle = rng.uniform(*config.parallel_aisle_width)
    top = row_depth + aisle
    boxes = [_kerb(x_lo - 25.0, x_hi + 15.0)]
    boxes.append(
        _marking((x_lo + x_hi) / 2 - 5.0, row_depth + 0.1, x_hi - x_lo + 20.0, MARKING_WIDTH)
    )
    boxes += [_marking(float(e), line_length / 2, MARKING_WIDTH, line_length) for e in edges]
    _parallel_far_side(rng, top, x_lo, x_hi, cars, boxes)
    cylinders = _sidewalk(rng, config, x_lo - 20.0, x_hi + 10.0)
    near = (s1 + 0.5, row_depth + 1.0 + vehicle.width / 2)
    return _finish(
        "parallel",
        rng,
        vehicle,
        config,
        start,
        cars,
        boxes,
        cylinders,
        slot,
        row_depth,
        aisle,
        x_lo,
        x_hi,
        near,
    )


def _painted_perpendicular(rng, vehicle, config, start) -> Scene:
    """A perpendicular row in painted bays: lines from the kerb face across the bay's depth
    at every bay's edges; the free bay lies between the inner edges of its lines."""
    n_before = _integers(rng, config.cars_before_slot)
    n_after = _integers(rng, config.cars_after_slot)
    bay_depth = rng.uniform(5.0, 5.5)
    edges, occupied, free = _painted_bays(
        rng,
        config,
        vehicle.width,
        config.perpendicular_bay_width,
        config.perpendicular_narrow_bay_width,
        n_before,
        n_after,
    )
    cars = []
    for a, b, taken in zip(edges[:-1], edges[1:], occupied, strict=True):
        if not taken:
            continue
        length, width = _draw_sizes(rng)
        back_gap = rng.uniform(0.15, 0.5)
        tilt = math.radians(rng.uniform(-2.0, 2.0))
        yaw = (math.pi / 2 if rng.uniform() < 0.5 else -math.pi / 2) + tilt
        half = 0.5 * (width * abs(math.cos(tilt)) + length * abs(math.sin(tilt)))
        x = _in_bay(rng, a, b, half)
        cars.append(_draw_parked_car(rng, x, back_gap + length / 2, yaw, length, width))
    row_depth = max(bay_depth, max(float(c.polygon()[:, 1].max()) for c in cars))
    s0, s1 = edges[free] + MARKING_WIDTH / 2, edges[free + 1] - MARKING_WIDTH / 2
    slot = Slot((s0 + s1) / 2, row_depth / 2, 0.0, s1 - s0, row_depth, "perpendicular")

    x_lo = float(cars[0].polygon()[:, 0].min())
    x_hi = float(cars[-1].polygon()[:, 0].max())
    aisle = rng.uniform(*config.perpendicular_aisle_width)
    top = row_depth + aisle
    boxes = [_kerb(x_lo - 25.0, x_hi + 15.0)]
    boxes += [_marking(float(e), bay_depth / 2, MARKING_WIDTH, bay_depth) for e in edges]
    _opposite_row(rng, config, top, bay_depth, x_lo, x_hi, cars, boxes)
    cylinders = _sidewalk(rng, config, x_lo - 20.0, x_hi + 10.0)
    near = (slot.x + vehicle.min_turning_radius + 0.5, row_depth + 1.2 + vehicle.width / 2)
    return _finish(
        "perpendicular",
        rng,
        vehicle,
        config,
        start,
        cars,
        boxes,
        cylinders,
        slot,
        row_depth,
        aisle,
        x_lo,
        x_hi,
        near,
    )


ANGLED_END_MARGIN = 0.25
"""Least room [m] along the bay's axis an angled row leaves at each end of the ego car
parked in the middle of the free bay (the row is made that deep at least)."""


def _angled(rng, vehicle, config, start) -> Scene:
    """A row of angled bays along +x (the kerb face at y = 0), one free bay between two
    parked cars; the opposite row across the aisle.

    Bay frame: ``a`` the bay's axis out of the bay, at ``phi`` from the row (``phi`` the bay
    angle for a reverse entry, pi less it for a forward one), ``c`` across it (with +x in
    it). A point ``c e_c + t a`` lies at ``y = t sin phi - c cos phi``: the kerb face is at
    ``t = c cot phi``. Cars are laid side by side along ``c`` (gaps of 0.5-0.9 m, the free
    bay's width drawn), each 0.15-0.4 m out from the kerb at its nearer corner; the row is
    as deep as its farthest car reaches, or as the ego car centred in the free bay needs
    with ``ANGLED_END_MARGIN`` at both ends, whichever is deeper.
    """
    theta = math.radians(config.bay_angle_deg[int(rng.integers(len(config.bay_angle_deg)))])
    entry = config.angled_entry[int(rng.integers(len(config.angled_entry)))]
    phi = theta if entry == "reverse" else math.pi - theta
    sp, cp = math.sin(phi), math.cos(phi)
    cot = cp / sp
    e_c, e_a = np.array([sp, -cp]), np.array([cp, sp])
    slot_width = rng.uniform(*config.angled_slot_width) * vehicle.width
    n_before = _integers(rng, config.cars_before_slot)
    n_after = _integers(rng, config.cars_after_slot)

    cars = []
    sides = []  # each car's extent along c (tilted outline)
    c = 0.0
    free = None
    for i in range(n_before + n_after):
        if i == n_before:
            free = (c, c + slot_width)
            c += slot_width
        elif i > 0:
            c += rng.uniform(0.5, 0.9)
        length, width = _draw_sizes(rng)
        tilt = math.radians(rng.uniform(-1.5, 1.5))
        yaw = phi + (0.0 if rng.uniform() < 0.5 else math.pi) + tilt
        across = width * abs(math.cos(tilt)) + length * abs(math.sin(tilt))
        along = length * abs(math.cos(tilt)) + width * abs(math.sin(tilt))
        t_back = max(c * cot, (c + across) * cot) + rng.uniform(0.15, 0.4)
        centre = (c + across / 2) * e_c + (t_back + along / 2) * e_a
        cars.append(_draw_parked_car(rng, float(centre[0]), float(centre[1]), yaw, length, width))
        sides.append((c, c + across))
        c += across
    s0, s1 = free
    # The ego car centred in the free bay (its strip's length along a is depth / sin phi
    # less its width times |cot phi|) keeps ANGLED_END_MARGIN at both ends.
    need = (vehicle.length + 2 * ANGLED_END_MARGIN + vehicle.width * abs(cot)) * sp
    row_depth = max(need, max(float(car.polygon()[:, 1].max()) for car in cars))
    # The free bay's parallelogram: along the row between the neighbours' facing sides.
    # Its centre: on the line across the bay's middle, c = (s0 + s1) / 2, at mid-depth.
    c_mid = (s0 + s1) / 2
    t_mid = (row_depth / 2 + c_mid * cp) / sp
    u_mid = c_mid * sp + t_mid * cp
    slot = Slot(u_mid, row_depth / 2, 0.0, (s1 - s0) / sp, row_depth, "angled", phi)

    x_lo = min(float(car.polygon()[:, 0].min()) for car in cars)
    x_hi = max(float(car.polygon()[:, 0].max()) for car in cars)
    aisle = rng.uniform(*config.angled_aisle_width)
    top = row_depth + aisle
    boxes = [_kerb(x_lo - 25.0, x_hi + 15.0)]
    # Bay lines along the bays from the kerb to the aisle edge: in the middle of every gap
    # between cars, and just outside the free bay.
    edges = [s0 - 0.05, s1 + 0.05]
    for (_, a1), (b0, _) in zip(sides[:-1], sides[1:], strict=True):
        if a1 != s0:
            edges.append((a1 + b0) / 2)
    line_length = row_depth / sp
    for ce in edges:
        mid = ce * e_c + (ce * cot + line_length / 2) * e_a
        boxes.append(
            Box(
                float(mid[0]),
                float(mid[1]),
                phi,
                line_length,
                MARKING_WIDTH,
                0.0,
                "marking",
                INTENSITY["marking"],
            )
        )
    _opposite_row(rng, config, top, 5.25, x_lo, x_hi, cars, boxes)
    cylinders = _sidewalk(rng, config, x_lo - 20.0, x_hi + 10.0)
    # Nominal 'near' start: in the aisle, heading along it, past the bay (reverse) or
    # before it (forward) by about a turning radius.
    ahead = vehicle.min_turning_radius + 0.5
    near_x = slot.x + (ahead if entry == "reverse" else -ahead - vehicle.length)
    near = (near_x, row_depth + 1.2 + vehicle.width / 2)
    return _finish(
        "angled",
        rng,
        vehicle,
        config,
        start,
        cars,
        boxes,
        cylinders,
        slot,
        row_depth,
        aisle,
        x_lo,
        x_hi,
        near,
    )
