"""One episode's record and the metrics: what ``evaluate.py`` reports and writes.

:class:`EpisodeRecord` holds everything measured in one episode (the runner,
:mod:`agents.evaluation.runner`, fills it from the episode's logs); :func:`summarize` turns
the records of one agent into rates with Wilson intervals and medians with 95th
percentiles; :func:`to_jsonable` is the project's one JSON encoder (NaN and infinities
become ``null``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

__all__ = [
    "EpisodeRecord",
    "summarize",
    "to_jsonable",
    "wilson_interval",
    "minimum_slot_length",
    "wrong_slots",
    "slot_values",
    "SLOT_SHARE",
    "polyline_distance",
    "cumulative_length",
    "count_gear_shifts",
    "SUMMARY_METRICS",
    "TIMING_FIELDS",
]

SUMMARY_METRICS = (
    "final_position_error_m",
    "final_heading_error_deg",
    "max_tracking_error_m",
    "time_to_park_s",
    "path_length_m",
    "gear_shifts",
    "planning_time_s",
    "decision_time_ms",
)
"""Per-episode numbers summarised by median and 95th percentile (over finite values)."""

TIMING_FIELDS = ("planning_time_s", "decision_time_ms", "wall_time_s")
"""Record fields measured with the wall clock: they differ between runs of the same seed."""

MOVING_SPEED = 0.05
"""Below this speed [m/s] the car counts as standing (for gear shifts): the env's default
``success_speed_mps``, and the pedal model's gear-change interlock speed."""

SERIES_DECIMALS = 5
"""Decimals kept of the time series in the JSON records (SI units)."""

Z95 = 1.959963984540054
"""Standard normal quantile for a two-sided 95 % interval."""


@dataclass
class EpisodeRecord:
    """Everything measured in one episode (SI units; NaN where a metric does not apply).

    The arrays in ``series`` are what the plots need, see :func:`run_episode`.
    """

    agent: str
    env_id: str
    seed: int
    kind: str
    slot_length_m: float
    """Free length of the slot along the row [m]."""
    slot_min_length_m: float
    """Smallest slot length the planners' geometry accepts for this car and kind [m]."""
    slot_tightness: float
    """``slot_length_m / slot_min_length_m``: 1 is the tightest slot that can be parked in."""
    success: bool
    """The env's ``is_success`` on the last step."""
    collision: bool
    """The env reported a collision with a static obstacle on any step."""
    out_of_bounds: bool
    """The car left the drivable area (the env ends the episode; not a collision)."""
    truncated: bool
    """The episode hit the time limit."""
    final_position_error_m: float
    final_heading_error_deg: float
    max_tracking_error_m: float
    """Largest distance from a driven rear-axle position to the plan the agent held at
    that step (nearest point of the polyline) [m]; NaN if the agent never had a plan."""
    time_to_park_s: float
    """From ``parking_started_time_s`` (or from reset when the agent does not say) to the
    first step the env counted as parked [s]; NaN if it never parked."""
    path_length_m: float
    """Length of the driven rear-axle path [m]."""
    gear_shifts: int
    """Changes of driving direction (forward <-> reverse) while moving."""
    planning_time_s: float
    """The agent's own ``planning_time_s`` at the end [s]; NaN if it does not plan."""
    decision_time_ms: float
    """Median wall time of one ``predict`` call [ms]."""
    steps: int
    sim_time_s: float
    wall_time_s: float
    """Wall time of the whole episode, env included [s]."""
    scene_key: list
    """``[slot centre x, y, yaw, length, depth, goal x, y, yaw]`` rounded to 1e-6: equal for
    every agent given the same env id, config and seed (checked by ``evaluate.py``)."""
    slots_taken: list | None = None
    """The slots the agent took to park in (its ``slots_taken``), each ``[x, y, yaw, length,
    depth]`` [m, rad] as first measured; None for an agent that does not search for its
    slot."""
    wrong_slots_taken: int | None = None
    """How many of those were not the scene's free slot (:func:`wrong_slots`): a gap too
    small to park in (the scene's free slot is its only gap the size of a slot), or a car
    hidden in what looked from afar like a slot."""
    wrong_slot_attempts: int | None = None
    """How many of those wrong slots the agent planned a parking manoeuvre into (its
    ``slots_attempted``), rather than giving them up on a closer look first."""
    moving_contact: bool | None = None
    """The car touched a moving obstacle (the env's ``info["moving_contact"]``; it ends the
    episode, and is not a collision); None in records written before movers existed."""
    video_path: str | None = None
    error: str | None = None
    """The exception that ended the episode, if one did (then nothing else is measured)."""
    series: dict = field(default_factory=dict)
    """Time series (lists, JSON-ready): ``t`` (T,) [s]; ``driven`` (T + 1, 3) true rear-axle
    poses from reset on; ``speed`` (T,) signed [m/s]; ``desired_speed`` (T,) or None;
    ``plan_id`` (T,) index into ``plans`` of the plan held at each step (-1: none);
    ``plans`` list of (N_i, 3) poses; ``tracking_error`` (T,) [m] (NaN without a plan);
    ``plan_arclength`` (T,) distance along the held plan of the nearest point [m];
    ``slot_polygon`` (4, 2); ``obstacles`` list of (n_i, 2) or None; ``goal`` (3,)."""

    def to_dict(self, include_series: bool = True) -> dict:
        """A JSON-ready dict (NaN becomes None, numpy types become Python numbers).

        The time series are rounded to ``SERIES_DECIMALS`` decimals (10 um, 10 us: far
        below what a plot shows), which halves the file; the scalar metrics are exact.
        """
        out = asdict(self)
        if include_series:
            out["series"] = _rounded(out["series"], SERIES_DECIMALS)
        else:
            out.pop("series")
        return to_jsonable(out)

    @classmethod
    def from_dict(cls, values: dict) -> EpisodeRecord:
        """Inverse of :meth:`to_dict` (None becomes NaN in the float fields)."""
        kwargs = {}
        for f in fields(cls):
            if f.name not in values:
                continue
            value = values[f.name]
            if f.type in ("float",) and value is None:
                value = math.nan
            kwargs[f.name] = value
        return cls(**kwargs)


# ----------------------------------------------------------------------------------------
# Metrics
# ----------------------------------------------------------------------------------------


def minimum_slot_length(kind: str, vehicle, angle: float | None = None) -> float:
    """Smallest slot length along the row [m] for ``kind`` and ``vehicle``; NaN for another
    kind (or an angled bay without its ``angle``).

    :func:`planners.slot_geometry.min_parallel_slot` / ``min_perpendicular_slot`` with
    their default safety margin (l_s = 0.2 m) and, for perpendicular bays, an aisle wide
    enough (eq 6): the paper's one-manoeuvre minimum, so tightness 1 is the tightest slot
    the paper's method parks in. An angled bay at ``angle`` [rad] (``Slot.angle``):
    ``min_angled_slot``'s length along the row, eq 6's width across the car.
    """
    from planners.slot_geometry import min_parallel_slot, min_perpendicular_slot

    if kind == "parallel":
        return float(min_parallel_slot(vehicle).length)
    if kind == "perpendicular":
        return float(min_perpendicular_slot(vehicle).length)
    if kind == "angled" and angle is not None:
        return _min_angled_length(vehicle, float(angle))
    return math.nan


@functools.lru_cache(maxsize=64)
def _min_angled_length(vehicle, angle: float) -> float:
    """:func:`planners.slot_geometry.min_angled_slot`'s length, once per car and angle (it
    sweeps the exit, some 0.1-0.5 s, for the aisle it also returns)."""
    from planners.slot_geometry import min_angled_slot

    return float(min_angled_slot(vehicle, angle).length)


SLOT_SHARE = 0.8
"""A slot taken is the scene's free slot when at least this share of its length along the
row lies in the free slot, and its centre lies within the free slot's depth."""


def wrong_slots(taken, true_slot) -> int:
    """How many of the slots ``taken`` (objects with ``x, y, yaw, length, depth``, or such
    lists) are not the scene's free slot ``true_slot`` (see :data:`SLOT_SHARE`): a slot
    reaching far past the free one spans a neighbour, one beside it is another gap."""
    x0, y0, yaw0 = float(true_slot.x), float(true_slot.y), float(true_slot.yaw)
    c, s = math.cos(yaw0), math.sin(yaw0)
    half = 0.5 * float(true_slot.length)
    wrong = 0
    for slot in taken:
        x, y, yaw, length, _ = _slot_values(slot)
        du, dv = c * (x - x0) + s * (y - y0), -s * (x - x0) + c * (y - y0)
        reach = 0.5 * length * abs(math.cos(yaw - yaw0))
        inside = min(du + reach, half) - max(du - reach, -half)
        if length <= 0 or inside < SLOT_SHARE * length or abs(dv) > 0.5 * float(true_slot.depth):
            wrong += 1
    return wrong


def slot_values(slot) -> list[float]:
    """``[x, y, yaw, length, depth]`` of a slot (an object with those attributes)."""
    return [float(slot.x), float(slot.y), float(slot.yaw), float(slot.length), float(slot.depth)]


def _slot_values(slot) -> list[float]:
    return [float(v) for v in slot] if isinstance(slot, (list, tuple)) else slot_values(slot)


def cumulative_length(xy: np.ndarray) -> np.ndarray:
    """Arc length at each vertex of a polyline ``xy`` (N, 2) [m], starting at 0."""
    seg = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(seg)])


def polyline_distance(
    points: np.ndarray, polyline: np.ndarray, cumulative: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each point to a polyline, and the arc length of its nearest point.

    Parameters
    ----------
    points : array, shape (M, 2) [m]
    polyline : array, shape (N, 2) [m], N >= 1 (one vertex: distance to that point)
    cumulative : array, shape (N,) [m] or None
        Arc length at each vertex (computed when None).

    Returns
    -------
    distance : array, shape (M,) [m]
    arclength : array, shape (M,) [m]
        Distance along the polyline from its first vertex to the nearest point.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    line = np.asarray(polyline, dtype=float).reshape(-1, 2)
    if len(line) == 0:
        raise ValueError("polyline must have at least one vertex")
    if cumulative is None:
        cumulative = cumulative_length(line)
    if len(line) == 1:
        return np.hypot(*(pts - line[0]).T), np.zeros(len(pts))
    a, b = line[:-1], line[1:]
    ab = b - a  # (S, 2)
    len2 = np.einsum("ij,ij->i", ab, ab)
    ap = pts[:, None, :] - a[None, :, :]  # (M, S, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(len2 > 0, np.einsum("msk,sk->ms", ap, ab) / len2, 0.0)
    u = np.clip(u, 0.0, 1.0)
    nearest = a[None] + u[..., None] * ab[None]
    d = np.hypot(*(pts[:, None, :] - nearest).transpose(2, 0, 1))  # (M, S)
    k = np.argmin(d, axis=1)
    rows = np.arange(len(pts))
    seg_len = np.sqrt(len2)
    return d[rows, k], cumulative[k] + u[rows, k] * seg_len[k]


def count_gear_shifts(speeds: np.ndarray, moving: float = MOVING_SPEED) -> int:
    """Changes of driving direction in a signed speed series (samples slower than
    ``moving`` [m/s] are standstill and do not count as either direction)."""
    v = np.asarray(speeds, dtype=float).reshape(-1)
    direction = np.sign(v[np.isfinite(v) & (np.abs(v) >= moving)])
    return int(np.count_nonzero(np.diff(direction) != 0)) if len(direction) > 1 else 0


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % for the default ``z``).

    Returns ``(nan, nan)`` for zero trials. Unlike the normal approximation it stays in
    [0, 1] and is not empty at 0 or ``trials`` successes.
    """
    if trials < 0 or successes < 0 or successes > trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes} of {trials}")
    if trials == 0:
        return (math.nan, math.nan)
    p = successes / trials
    z2 = z * z
    centre = (p + z2 / (2 * trials)) / (1 + z2 / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z2 / (4 * trials * trials)) / (1 + z2 / trials)
    # Clamped so that low <= p <= high holds exactly, not just up to rounding.
    return (max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half)))


def summarize(records: list[EpisodeRecord] | list[dict], include_series: bool = True) -> dict:
    """Summary of one agent's episodes.

    Returns a dict with ``episodes_count``; ``success_rate``, ``collision_rate`` and their
    95 % Wilson intervals ``success_rate_ci95``, ``collision_rate_ci95`` (``[low, high]``);
    ``wrong_slots_taken`` and ``wrong_slot_attempts``, totals over the episodes that count
    them (None if none does); ``moving_contacts``, ``moving_contact_rate`` and its
    ``moving_contact_rate_ci95``, over every episode (a record without the field counts as
    no contact);
    for each of :data:`SUMMARY_METRICS` a dict ``{"median", "p95", "n"}`` over the episodes
    where that metric is finite (``None`` where there are none; an episode that ended in an
    exception counts as a failure and adds to no metric); and ``episodes``, one
    record dict each, in the order given.
    """
    recs = [r if isinstance(r, EpisodeRecord) else EpisodeRecord.from_dict(r) for r in records]
    n = len(recs)
    successes = sum(bool(r.success) for r in recs)
    collisions = sum(bool(r.collision) for r in recs)
    contacts = sum(bool(r.moving_contact) for r in recs)
    out: dict[str, Any] = {
        "episodes_count": n,
        "successes": successes,
        "collisions": collisions,
        "errors": sum(r.error is not None for r in recs),
        "success_rate": successes / n if n else math.nan,
        "success_rate_ci95": list(wilson_interval(successes, n)),
        "collision_rate": collisions / n if n else math.nan,
        "collision_rate_ci95": list(wilson_interval(collisions, n)),
        "moving_contacts": contacts,
        "moving_contact_rate": contacts / n if n else math.nan,
        "moving_contact_rate_ci95": list(wilson_interval(contacts, n)),
        "wrong_slots_taken": _total(r.wrong_slots_taken for r in recs),
        "wrong_slot_attempts": _total(r.wrong_slot_attempts for r in recs),
    }
    measured = [r for r in recs if r.error is None]
    for name in SUMMARY_METRICS:
        values = np.array([_as_float(getattr(r, name)) for r in measured], dtype=float)
        values = values[np.isfinite(values)]
        out[name] = {
            "median": float(np.median(values)) if len(values) else math.nan,
            "p95": float(np.percentile(values, 95)) if len(values) else math.nan,
            "n": int(len(values)),
        }
    out["episodes"] = [r.to_dict(include_series=include_series) for r in recs]
    return to_jsonable(out)


def _rounded(value: Any, decimals: int) -> Any:
    if isinstance(value, dict):
        return {k: _rounded(v, decimals) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_rounded(v, decimals) for v in value]
    if isinstance(value, (float, np.floating)) and math.isfinite(value):
        return round(float(value), decimals)
    return value


def _total(values) -> int | None:
    """Sum of the values that are not None; None when all are."""
    known = [int(v) for v in values if v is not None]
    return sum(known) if known else None


def _as_float(value: Any) -> float:
    return math.nan if value is None else float(value)


def to_jsonable(value: Any) -> Any:
    """``value`` as nested containers of Python scalars (for ``json.dumps(allow_nan=False)``).

    Dataclasses become dicts, numpy arrays lists, numpy scalars Python numbers, classes
    their dotted names (a policy's features extractor); NaN and infinities become None
    (JSON has no such numbers).
    """
    if isinstance(value, type):
        return f"{value.__module__}.{value.__qualname__}"
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return to_jsonable(asdict(value))
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    return value
