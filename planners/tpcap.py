"""Reader for the TPCAP 2022 parking benchmark cases (``CaseN.csv``).

Format (values V1, V2, ... comma-separated, usually one line):

* V1-V3 start pose, V4-V6 goal pose (rear-axle centre, [m, m, rad]);
* V7 the number N of obstacles, V8..V7+N the vertex count of each;
* then, obstacle after obstacle, ``x1, y1, x2, y2, ...`` of its vertices [m].

The file ends with a line break, as every published case does: the counts cannot tell a
file cut short in the middle of its last number, the missing line break does. Each
obstacle must be a simple polygon (:func:`autopark_env.geometry.as_polygon`: repeated
vertices are dropped; no area, or crossing edges, is an error).

The cars are the competition's (:data:`autopark_env.TPCAP_CAR`). Headings outside
(-pi, pi] are wrapped. Three public cases sit near 1e9 m, where a float64 resolves only
about 1e-6 m and the collision geometry loses digits: when any coordinate exceeds
:data:`SHIFT_THRESHOLD` in size, the goal position is taken as a local origin and
subtracted, in exact decimal arithmetic before the conversion to float, so no digit of
the file is lost. :func:`load_case_with_origin` returns that offset.
"""

from __future__ import annotations

import math
from decimal import Decimal, InvalidOperation
from os import PathLike

import numpy as np

from autopark_env.geometry import as_polygon
from autopark_env.vehicle_params import TPCAP_CAR, VehicleParams
from planners.problem import PlanningProblem

__all__ = ["load_case", "load_case_with_origin", "SHIFT_THRESHOLD", "BOUNDS_MARGIN"]

SHIFT_THRESHOLD = 1.0e5
"""Coordinates larger than this [m] make the reader shift the case to a local origin."""

BOUNDS_MARGIN = 15.0
"""Planning area: the box around start, goal and obstacles grown by this [m]."""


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


def load_case_with_origin(
    path: str | PathLike, vehicle: VehicleParams = TPCAP_CAR
) -> tuple[PlanningProblem, np.ndarray]:
    """Read a TPCAP case: the problem in local coordinates, and the origin (2,) [m] subtracted.

    The origin is ``(0, 0)`` unless the case uses huge coordinates (see the module doc);
    world coordinates are ``local + origin``. A malformed file raises ``ValueError``
    naming the file and the value index (V1 is the first value) or obstacle at fault.
    """
    where = str(path)
    with open(path, encoding="utf-8") as fh:
        values = _parse(fh.read(), where)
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

    start = (*local(values[0], values[1]), float(values[2]))
    goal = (*local(values[3], values[4]), float(values[5]))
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
        obstacles.append(as_polygon(poly, name))
    pts = np.concatenate([np.array([start[:2], goal[:2]])] + obstacles, axis=0)
    lo, hi = pts.min(axis=0) - BOUNDS_MARGIN, pts.max(axis=0) + BOUNDS_MARGIN
    bounds = (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
    for name, val in (("start heading V3", start[2]), ("goal heading V6", goal[2])):
        if not math.isfinite(val):
            raise ValueError(f"{where}: {name} is not finite")
    problem = PlanningProblem(start, goal, obstacles, vehicle, bounds)
    return problem, np.array([float(ox), float(oy)])


def load_case(path: str | PathLike, vehicle: VehicleParams = TPCAP_CAR) -> PlanningProblem:
    """Read a TPCAP case file into a :class:`PlanningProblem` (see :func:`load_case_with_origin`)."""
    return load_case_with_origin(path, vehicle)[0]
