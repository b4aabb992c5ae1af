"""TPCAP 2022 parking cases (``CaseN.csv``): the reader, and the scene of a case.

Format (values V1, V2, ... comma-separated, usually one line):

* V1-V3 start pose, V4-V6 goal pose (rear-axle centre, [m, m, rad]);
* V7 the number N of obstacles, V8..V7+N the vertex count of each;
* then, obstacle after obstacle, ``x1, y1, x2, y2, ...`` of its vertices [m].

The file ends with a line break, as every published case does: the counts cannot tell a
file cut short in the middle of its last number, the missing line break does. Each
obstacle must be a simple polygon (:func:`autopark_env.geometry.as_polygon`: repeated
vertices are dropped; no area, or crossing edges, is an error).

Headings outside (-pi, pi] are wrapped. Three public cases sit near 1e9 m, where a float64
resolves only about 1e-6 m and the collision geometry loses digits: when any coordinate
exceeds :data:`SHIFT_THRESHOLD` in size, the goal position is taken as a local origin and
subtracted, in exact decimal arithmetic before the conversion to float, so no digit of the
file is lost. :attr:`TpcapCase.origin` is that offset: world = local + origin.

Numpy and the standard library only (no gymnasium, no planners): the env builds its
``autopark/TPCAP-v0`` scene from :func:`read_case` and :func:`case_scene`, and
:mod:`planners.tpcap` wraps the same reader into a ``PlanningProblem``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from os import PathLike

import numpy as np

from autopark_env.geometry import as_polygon, body_center_from_pose, wrap_angle
from autopark_env.scene import PolygonObstacle, Scene, Slot
from autopark_env.vehicle_params import VehicleParams

__all__ = ["TpcapCase", "read_case", "case_scene", "SHIFT_THRESHOLD", "BOUNDS_MARGIN"]

SHIFT_THRESHOLD = 1.0e5
"""Coordinates larger than this [m] make the reader shift the case to a local origin."""

BOUNDS_MARGIN = 15.0
"""Planning area: the box around start, goal and obstacles grown by this [m]."""


@dataclass(frozen=True)
class TpcapCase:
    """One TPCAP case in local coordinates (SI units; poses are rear-axle poses)."""

    start: tuple[float, float, float]
    """Start pose (x, y, yaw) [m, m, rad], heading wrapped to (-pi, pi]."""
    goal: tuple[float, float, float]
    """Goal pose (x, y, yaw) [m, m, rad], heading wrapped to (-pi, pi]."""
    obstacles: tuple[np.ndarray, ...]
    """Obstacle polygons, each (n, 2) [m], either winding, convex or not."""
    bounds: tuple[float, float, float, float]
    """(x_min, x_max, y_min, y_max) [m]: start, goal and obstacles grown by BOUNDS_MARGIN."""
    origin: np.ndarray
    """(2,) [m] subtracted from the file's coordinates: world = local + origin."""
    path: str
    """The file read."""


def _parse(text: str, where: str) -> list[Decimal]:
    # A file cut short mid-number still holds as many values as its counts announce:
    # only the missing line break at its end tells.
    body = text.rstrip(" \t")
    if body and not body.endswith(("\n", "\r")):
        last = body.rsplit(",", 1)[-1].strip()
        raise ValueError(
            f"{where}: the file does not end with a line break, so it may be cut short "
            f"(its last value reads {last!r})"
        )
    # Values may run over several lines; a line may end with a comma.
    lines = [ln.strip() for ln in text.splitlines()]
    lines = [ln[:-1] if ln.endswith(",") else ln for ln in lines if ln]
    tokens = [t.strip() for t in ",".join(lines).split(",")] if lines else []
    values = []
    for i, tok in enumerate(tokens, start=1):
        if tok == "":
            raise ValueError(f"{where}: value V{i} is empty")
        try:
            d = Decimal(tok)
        except InvalidOperation:
            raise ValueError(f"{where}: value V{i} is not a number: {tok!r}") from None
        if not d.is_finite():
            raise ValueError(f"{where}: value V{i} is not finite: {tok!r}")
        values.append(d)
    return values


def _count(value: Decimal, where: str, name: str, minimum: int) -> int:
    if value != value.to_integral_value() or value < minimum:
        raise ValueError(f"{where}: {name} must be an integer >= {minimum}, got {value}")
    return int(value)


def _read_text(path: str | PathLike) -> str:
    """The file's text; a missing or unreadable file is a ``ValueError`` naming it."""
    try:
        with open(path, encoding="utf-8") as fh:
            return fh.read()
    except OSError as exc:
        raise ValueError(f"{path}: cannot read the TPCAP case file ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a text file ({exc.reason} at byte {exc.start})") from None


def read_case(path: str | PathLike) -> TpcapCase:
    """Read a TPCAP case file (see the module doc) into local coordinates.

    A missing, unreadable or malformed file raises ``ValueError`` naming the file and the
    value index (V1 is the first value) or obstacle at fault.
    """
    if not isinstance(path, (str, PathLike)):
        raise ValueError(f"a TPCAP case path must be a str or os.PathLike, got {path!r}")
    where = os.fspath(path)
    values = _parse(_read_text(path), where)
    if len(values) < 7:
        raise ValueError(f"{where}: needs at least 7 values (start, goal, N), got {len(values)}")
    n_obs = _count(values[6], where, "V7 (number of obstacles)", 0)
    if len(values) < 7 + n_obs:
        raise ValueError(
            f"{where}: V7 says {n_obs} obstacles but the file ends after {len(values)} values, "
            "before all vertex counts"
        )
    counts = [
        _count(values[7 + k], where, f"V{8 + k} (vertex count of obstacle {k + 1})", 3)
        for k in range(n_obs)
    ]
    expected = 7 + n_obs + 2 * sum(counts)
    if len(values) != expected:
        raise ValueError(
            f"{where}: expected {expected} values for {n_obs} obstacles with {sum(counts)} "
            f"vertices, got {len(values)}"
        )
    coords = [values[0], values[1], values[3], values[4]] + values[7 + n_obs :]
    if max(abs(c) for c in coords) > SHIFT_THRESHOLD:
        ox, oy = values[3], values[4]
    else:
        ox, oy = Decimal(0), Decimal(0)

    def local(xv: Decimal, yv: Decimal) -> tuple[float, float]:
        return float(xv - ox), float(yv - oy)

    start = (*local(values[0], values[1]), wrap_angle(float(values[2])))
    goal = (*local(values[3], values[4]), wrap_angle(float(values[5])))
    obstacles = []
    pos = 7 + n_obs
    for k, n in enumerate(counts):
        flat = values[pos : pos + 2 * n]
        pos += 2 * n
        poly = np.array([local(flat[2 * i], flat[2 * i + 1]) for i in range(n)])
        # Some published cases repeat a vertex (or close the ring explicitly): as_polygon
        # drops the repeats, which carry no geometry, and rejects a polygon left without
        # area or whose edges cross.
        name = f"{where}: obstacle {k + 1} (values V{pos - 2 * n + 1}..V{pos})"
        poly = as_polygon(poly, name)
        poly.setflags(write=False)
        obstacles.append(poly)
    for name, val in (("start heading V3", start[2]), ("goal heading V6", goal[2])):
        if not math.isfinite(val):
            raise ValueError(f"{where}: {name} is not finite")
    pts = np.concatenate([np.array([start[:2], goal[:2]])] + obstacles, axis=0)
    lo, hi = pts.min(axis=0) - BOUNDS_MARGIN, pts.max(axis=0) + BOUNDS_MARGIN
    return TpcapCase(
        start=start,
        goal=goal,
        obstacles=tuple(obstacles),
        bounds=(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])),
        origin=np.array([float(ox), float(oy)]),
        path=where,
    )


def case_scene(case: TpcapCase, vehicle: VehicleParams) -> Scene:
    """The env's scene of ``case`` for ``vehicle``: its polygons, start, goal and bounds.

    A case has no parked row and no slot: ``row_depth`` and ``aisle_width`` are NaN and
    the slot (kind ``'tpcap'``) is the car's footprint at the goal pose. Each obstacle is a
    :class:`~autopark_env.scene.PolygonObstacle` carrying its minimum-area bounding
    rectangle (rotating calipers on its convex hull), which is what the ground-truth
    observation shows, and the default height (1.5 m) of the prism the LiDAR sees.
    """
    from autopark_env.perception.boxes import min_area_rectangle

    polygons = tuple(
        PolygonObstacle(
            vertices=tuple((float(x), float(y)) for x, y in poly),
            rectangle=tuple(float(v) for v in min_area_rectangle(poly)),
        )
        for poly in case.obstacles
    )
    cx, cy, yaw = body_center_from_pose(case.goal, vehicle)
    slot = Slot(
        x=float(cx),
        y=float(cy),
        yaw=float(yaw),
        length=vehicle.length,
        depth=vehicle.width,
        kind="tpcap",
    )
    return Scene(
        kind="tpcap",
        cars=(),
        boxes=(),
        cylinders=(),
        slot=slot,
        goal=tuple(float(v) for v in case.goal),
        start=tuple(float(v) for v in case.start),
        bounds=case.bounds,
        row_depth=math.nan,
        aisle_width=math.nan,
        polygon_obstacles=polygons,
    )
