"""Success against the parking tolerance: one curve per agent, from the episodes it drove.

The env scores success at its own tolerances (by default 0.20 m and 3 deg, standing, the
footprint in the slot) and ends the episode there. The same episodes are scored here at a
ladder of tolerances, loose to strict: an episode succeeds at ``(position_m,
heading_deg)`` when its **last state** lies within them of the goal, standing
(``|speed| <= speed_mps``), after an episode without collision, without leaving the
drivable area and without error. The footprint test is left out (at 1 m off the car pokes
out of any slot), so at the env's own tolerances this can count a few more episodes than
``is_success``. The last state, not the closest pass: an agent that drives through the
goal and on is not parked.

With the default ladder this is the curve of success against tolerance that RL papers on
parking quote at a single point (highway-env's parking accepts about 1.4 m and 34 deg).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from agents.evaluation.records import MOVING_SPEED, wilson_interval

__all__ = ["TOLERANCE_LADDER", "success_within", "success_by_tolerance", "tolerance_label"]

TOLERANCE_LADDER = ((1.0, 10.0), (0.5, 5.0), (0.2, 3.0), (0.1, 1.0))
"""``(position [m], heading [deg])`` pairs, loose to strict."""


def tolerance_label(position_m: float, heading_deg: float) -> str:
    """``'0.2 m / 3 deg'``."""
    return f"{position_m:g} m / {heading_deg:g} deg"


def _get(record: Any, name: str) -> Any:
    return record[name] if isinstance(record, dict) else getattr(record, name)


def success_within(
    record: Any, position_m: float, heading_deg: float, speed_mps: float = MOVING_SPEED
) -> bool:
    """Whether the episode of ``record`` (an ``EpisodeRecord`` or its dict) ended parked
    within ``position_m`` and ``heading_deg`` of the goal (see the module docstring).

    ``ValueError`` if the record holds no speed series (records written without series
    cannot be scored here).
    """
    if _get(record, "error") is not None:
        return False
    if _get(record, "collision") or _get(record, "out_of_bounds"):
        return False
    speeds = (_get(record, "series") or {}).get("speed")
    if not speeds:
        raise ValueError(
            f"record of {_get(record, 'agent')} seed {_get(record, 'seed')} has no speed "
            "series: success against tolerance needs the records with their series"
        )
    position = _get(record, "final_position_error_m")
    heading = _get(record, "final_heading_error_deg")
    if position is None or heading is None:  # a record's dict holds NaN as None
        return False
    return bool(
        float(position) <= position_m  # NaN compares False
        and float(heading) <= heading_deg
        and abs(float(speeds[-1])) <= speed_mps
    )


def success_by_tolerance(
    records: Sequence[Any], ladder: Sequence[tuple[float, float]] = TOLERANCE_LADDER
) -> list[dict]:
    """Per rung of ``ladder``: ``position_m``, ``heading_deg``, ``successes``, ``episodes``,
    ``rate`` and its 95 % Wilson interval ``ci95`` (None for no episodes)."""
    out = []
    for position_m, heading_deg in ladder:
        k = sum(success_within(r, position_m, heading_deg) for r in records)
        n = len(records)
        low, high = wilson_interval(k, n)
        out.append(
            {
                "position_m": float(position_m),
                "heading_deg": float(heading_deg),
                "successes": int(k),
                "episodes": n,
                "rate": k / n if n else None,
                "ci95": [low, high] if n else None,
            }
        )
    return out
