"""Success against tolerance, scored from the records' last states."""

from __future__ import annotations

import json

import pytest

from agents.evaluation.plots import plot_success_vs_tolerance
from agents.evaluation.report import format_tolerance_table, results_document
from agents.evaluation.tolerance import TOLERANCE_LADDER, success_by_tolerance, success_within
from tests.evaluation.test_evaluate import PARALLEL, _record


def _parked(seed, position, heading, speed=0.0, **values):
    return _record(
        seed,
        False,
        final_position_error_m=position,
        final_heading_error_deg=heading,
        series={"speed": [0.5, speed]},
        **values,
    )


def test_each_rung_counts_the_last_state_within_it():
    records = [
        _parked(0, 0.05, 0.5),  # within every rung
        _parked(1, 0.15, 2.0),  # 0.2 m / 3 deg and looser
        _parked(2, 0.45, 4.0),  # 0.5 m / 5 deg and looser
        _parked(3, 0.45, 7.0),  # the heading fails 0.5 m / 5 deg: only 1 m / 10 deg
        _parked(4, 0.05, 0.5, speed=0.3),  # still moving at the end: nowhere
        _parked(5, 0.05, 0.5, collision=True),  # a collision: nowhere
        _parked(6, 0.05, 0.5, error="RuntimeError: boom"),
    ]
    rungs = success_by_tolerance(records)
    assert [(r["position_m"], r["heading_deg"]) for r in rungs] == list(TOLERANCE_LADDER)
    assert [r["successes"] for r in rungs] == [4, 3, 2, 1]
    assert all(r["episodes"] == 7 for r in rungs)
    assert rungs[0]["rate"] == pytest.approx(4 / 7)
    assert rungs[0]["ci95"][0] < 4 / 7 < rungs[0]["ci95"][1]
    # A record's JSON dict scores the same (NaN stored as None: not parked).
    dicts = [json.loads(json.dumps(r.to_dict())) for r in records]
    assert [r["successes"] for r in success_by_tolerance(dicts)] == [4, 3, 2, 1]
    assert not success_within({**dicts[0], "final_position_error_m": None}, 1.0, 10.0)


def test_a_record_without_its_speed_series_is_refused():
    with pytest.raises(ValueError, match="no speed series"):
        success_within(_record(0, True), 1.0, 10.0)


def test_results_table_and_plot(tmp_path):
    records = [_parked(0, 0.05, 0.5), _parked(1, 0.45, 4.0)]
    results = results_document(records, [PARALLEL])
    table = format_tolerance_table(results)
    head, _, row = table.splitlines()[:3]
    assert "1 m / 10 deg" in head and "0.1 m / 1 deg" in head
    assert [c.strip() for c in row.split("|")[4:8]] == ["100%", "100%", "50%", "50%"]
    json.dumps(results, allow_nan=False)
    path = plot_success_vs_tolerance({"hand": records}, tmp_path / "tol.png")
    assert path.stat().st_size > 1000
