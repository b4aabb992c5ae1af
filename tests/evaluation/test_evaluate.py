"""evaluate.py and agents.evaluation: the CLI end to end, the records, the metrics on known numbers."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.evaluation.records import (
    TIMING_FIELDS,
    EpisodeRecord,
    count_gear_shifts,
    polyline_distance,
    summarize,
    wilson_interval,
)
from agents.evaluation.runner import run_episode

ROOT = Path(__file__).resolve().parents[2]
PARALLEL = "autopark/ParallelParking-v0"
PERPENDICULAR = "autopark/PerpendicularParking-v0"
SUMMARY_KEYS = {
    "success_rate",
    "success_rate_ci95",
    "collision_rate",
    "collision_rate_ci95",
    "final_position_error_m",
    "final_heading_error_deg",
    "max_tracking_error_m",
    "time_to_park_s",
    "path_length_m",
    "gear_shifts",
    "planning_time_s",
    "decision_time_ms",
    "episodes",
    "by_env",
}
RECORD_KEYS = {
    "seed",
    "env_id",
    "kind",
    "slot_length_m",
    "slot_tightness",
    "success",
    "collision",
    "final_position_error_m",
    "final_heading_error_deg",
    "max_tracking_error_m",
    "time_to_park_s",
    "path_length_m",
    "gear_shifts",
    "planning_time_s",
    "decision_time_ms",
    "steps",
    "series",
}


def _evaluate(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "evaluate.py"), "--no-progress", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _strict_json(path: Path) -> dict:
    def no_constants(name: str):
        raise ValueError(f"invalid JSON constant {name}")

    return json.loads(path.read_text(), parse_constant=no_constants)


def _without_timing(episodes: list[dict]) -> list[dict]:
    return [{k: v for k, v in e.items() if k not in TIMING_FIELDS} for e in episodes]


SHORT = (
    "--agent",
    "random",
    "--episodes",
    "1",
    "--start",
    "near",
    "--max-steps",
    "40",
    "--seed",
    "7",
)


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory) -> dict:
    path = tmp_path_factory.mktemp("eval") / "one.json"
    proc = _evaluate(*SHORT, "--workers", "1", "--json", str(path))
    assert proc.returncode == 0, proc.stderr
    assert "| random" in proc.stdout  # the table
    return _strict_json(path)


def test_cli_writes_json_with_the_summary_and_one_record_per_episode(one_worker):
    data = one_worker
    assert data["env_ids"] == [PARALLEL, PERPENDICULAR]  # both kinds by default
    assert data["env_config"]["perception"] == "lidar"
    assert data["env_config"]["localization_noise_m"] == pytest.approx(0.03)
    summary = data["agents"]["random"]
    assert SUMMARY_KEYS <= set(summary)
    assert summary["episodes_count"] == 2
    assert [e["env_id"] for e in summary["episodes"]] == [PARALLEL, PERPENDICULAR]
    assert [e["kind"] for e in summary["episodes"]] == ["parallel", "perpendicular"]
    for episode in summary["episodes"]:
        assert RECORD_KEYS <= set(episode)
        assert episode["seed"] == 7
        assert episode["error"] is None
        assert 1 <= episode["steps"] <= 40
        assert len(episode["series"]["driven"]) == episode["steps"] + 1
        assert episode["slot_tightness"] > 1.0  # the generator draws slots above the minimum
    stats = summary["final_position_error_m"]
    assert set(stats) == {"median", "p95", "n"} and stats["n"] == 2
    assert stats["median"] <= stats["p95"]
    assert set(summary["by_env"]) == {PARALLEL, PERPENDICULAR}
    assert data["scene_mismatches"] == []


def test_two_workers_give_the_same_records_as_one(one_worker, tmp_path):
    path = tmp_path / "two.json"
    proc = _evaluate(*SHORT, "--workers", "2", "--json", str(path))
    assert proc.returncode == 0, proc.stderr
    two = _strict_json(path)["agents"]["random"]["episodes"]
    one = one_worker["agents"]["random"]["episodes"]
    assert _without_timing(two) == _without_timing(one)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--agent", "no-such-agent"), "unknown agent 'no-such-agent'"),
        (("--agent", "sac-her", "--model", "missing/model.zip"), "not found"),
        (("--agent", "sac-her"), "need as many --model files"),
        (("--env", "autopark/NoSuchEnv-v0"), "unknown env"),
        (("--episodes", "0"), "--episodes must be >= 1"),
        (("--env-config", "no_such_key=1"), "unknown config key"),
    ],
)
def test_bad_arguments_exit_2_with_a_message_and_no_traceback(args, message):
    proc = _evaluate(*args, timeout=60)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr


def test_run_episode_is_a_function_of_its_seed():
    a = run_episode(
        PARALLEL, {"start": "near", "perception": "ground_truth"}, "random", 3, max_steps=30
    )
    b = run_episode(
        PARALLEL, {"start": "near", "perception": "ground_truth"}, "random", 3, max_steps=30
    )
    c = run_episode(
        PARALLEL, {"start": "near", "perception": "ground_truth"}, "random", 4, max_steps=30
    )
    strip = lambda r: {k: v for k, v in r.to_dict().items() if k not in TIMING_FIELDS}  # noqa: E731
    assert strip(a) == strip(b)
    assert strip(a) != strip(c)
    # The driven path is the true one: it starts at the scene's start pose, not a noisy one.
    assert a.path_length_m == pytest.approx(
        np.sum(np.hypot(*np.diff(np.asarray(a.series["driven"])[:, :2], axis=0).T))
    )


def test_env_overrides_do_not_change_the_scene():
    """The evaluation's promise that every agent gets the same episode rests on this."""
    import gymnasium as gym

    import autopark_env  # noqa: F401

    base = {"start": "search", "perception": "ground_truth"}
    slots = []
    for overrides in (
        {},
        {"action_mode": "pedals"},
        {"action_mode": "pedals", "localization_noise_m": 0.05},
    ):
        env = gym.make(PERPENDICULAR, config={**base, **overrides})
        _, info = env.reset(seed=11)
        slots.append((info["slot"], info["goal"], info["rear_axle_pose"]))
        env.close()
    assert slots[0] == slots[1] == slots[2]


# --- metrics on known numbers --------------------------------------------------------------


@pytest.mark.parametrize(
    ("k", "n", "low", "high"),
    [
        # Wilson 95 % intervals (z = 1.96), e.g. Newcombe 1998, table I: 81/263 -> 0.2553-0.3662.
        (81, 263, 0.2553, 0.3662),
        (8, 10, 0.4902, 0.9433),
        (0, 10, 0.0, 0.2775),
        (10, 10, 0.7225, 1.0),
        (1, 29, 0.0061, 0.1718),
    ],
)
def test_wilson_interval_on_known_numbers(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=1e-4)
    assert hi == pytest.approx(high, abs=1e-4)


def test_wilson_interval_contains_the_rate_exactly():
    # At 0 and n successes rounding once put the bound a hair beyond the rate, which made
    # matplotlib's error bars negative.
    for n in range(1, 300):
        for k in (0, 1, n - 1, n):
            low, high = wilson_interval(k, n)
            assert 0.0 <= low <= k / n <= high <= 1.0


def test_wilson_interval_rejects_impossible_counts():
    with pytest.raises(ValueError, match="successes <= trials"):
        wilson_interval(5, 4)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def _record(seed: int, success: bool, collision: bool = False, **values) -> EpisodeRecord:
    defaults = dict(
        agent="hand",
        env_id=PARALLEL,
        seed=seed,
        kind="parallel",
        slot_length_m=7.0,
        slot_min_length_m=6.0,
        slot_tightness=7.0 / 6.0,
        success=success,
        collision=collision,
        out_of_bounds=False,
        truncated=False,
        final_position_error_m=0.1,
        final_heading_error_deg=1.0,
        max_tracking_error_m=math.nan,
        time_to_park_s=math.nan,
        path_length_m=10.0,
        gear_shifts=1,
        planning_time_s=math.nan,
        decision_time_ms=1.0,
        steps=10,
        sim_time_s=1.0,
        wall_time_s=0.1,
        scene_key=[seed],
    )
    defaults.update(values)
    return EpisodeRecord(**defaults)


def test_summary_maths_on_hand_made_records():
    records = [
        _record(0, True, final_position_error_m=0.01, time_to_park_s=20.0, gear_shifts=1),
        _record(1, True, final_position_error_m=0.03, time_to_park_s=30.0, gear_shifts=3),
        _record(2, True, final_position_error_m=0.02, time_to_park_s=25.0, gear_shifts=2),
        _record(3, False, collision=True, final_position_error_m=4.0, gear_shifts=0),
        _record(4, False, error="RuntimeError: boom"),
    ]
    s = summarize(records)
    assert s["episodes_count"] == 5
    assert s["success_rate"] == pytest.approx(0.6)
    assert s["collision_rate"] == pytest.approx(0.2)
    assert s["errors"] == 1
    assert s["success_rate_ci95"] == pytest.approx(list(wilson_interval(3, 5)))
    # The errored episode is a failure but adds to no metric; NaN times are left out.
    assert s["final_position_error_m"]["n"] == 4
    assert s["final_position_error_m"]["median"] == pytest.approx(0.025)
    assert s["final_position_error_m"]["p95"] == pytest.approx(
        np.percentile([0.01, 0.03, 0.02, 4.0], 95)
    )
    assert s["time_to_park_s"] == {"median": 25.0, "p95": pytest.approx(29.5), "n": 3}
    assert s["gear_shifts"]["median"] == pytest.approx(1.5)
    # No finite value at all: None, which JSON can hold.
    assert s["max_tracking_error_m"] == {"median": None, "p95": None, "n": 0}
    json.dumps(s, allow_nan=False)
    assert [e["seed"] for e in s["episodes"]] == [0, 1, 2, 3, 4]


def test_summary_reads_back_its_own_json_records():
    records = [_record(0, True, time_to_park_s=12.0), _record(1, False)]
    again = summarize(json.loads(json.dumps(summarize(records)["episodes"])))
    first = summarize(records)
    assert again["time_to_park_s"] == first["time_to_park_s"]
    assert again["success_rate"] == first["success_rate"]


def test_polyline_distance_and_arclength():
    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 5.0]])
    pts = np.array([[5.0, 1.0], [12.0, 3.0], [-3.0, 4.0], [10.0, 5.0]])
    d, s = polyline_distance(pts, line)
    np.testing.assert_allclose(d, [1.0, 2.0, 5.0, 0.0])
    np.testing.assert_allclose(s, [5.0, 13.0, 0.0, 15.0])
    d1, s1 = polyline_distance(pts[:1], line[:1])
    np.testing.assert_allclose(d1, [math.hypot(5.0, 1.0)])
    np.testing.assert_allclose(s1, [0.0])


def test_gear_shifts_count_direction_changes_while_moving():
    assert count_gear_shifts(np.array([0.0, 0.5, 1.0, 0.02, -0.3, -0.5, 0.0, 0.4])) == 2
    # Creeping through zero with noise below the standstill speed is no shift.
    assert count_gear_shifts(np.array([0.5, 0.01, -0.01, 0.02, 0.6])) == 0
    assert count_gear_shifts(np.array([])) == 0


def _load_evaluate():
    import importlib.util

    spec = importlib.util.spec_from_file_location("evaluate_cli", ROOT / "evaluate.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_ray_gives_the_same_records_as_a_local_run(one_worker, tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is an optional extra: pip install -e '.[ray]'")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        path = tmp_path / "ray.json"
        rc = _load_evaluate().main([*SHORT, "--no-progress", "--ray", "auto", "--json", str(path)])
    finally:
        ray.shutdown()
    assert rc == 0
    got = _strict_json(path)["agents"]["random"]["episodes"]
    assert _without_timing(got) == _without_timing(one_worker["agents"]["random"]["episodes"])


def test_ray_missing_is_a_clear_error(monkeypatch, capsys):
    # A None entry in sys.modules makes `import ray` raise ImportError, as on a machine
    # without the extra, whether or not Ray is installed here.
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(SystemExit) as exc:
        _load_evaluate().main([*SHORT, "--no-progress", "--ray", "auto"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--ray needs Ray" in err and "Traceback" not in err


def test_the_expert_parks_through_the_cli(tmp_path):
    path = tmp_path / "expert.json"
    proc = _evaluate(
        "--agent",
        "expert",
        "--episodes",
        "1",
        "--start",
        "near",
        "--workers",
        "2",
        "--json",
        str(path),
        timeout=400,
    )
    assert proc.returncode == 0, proc.stderr
    summary = _strict_json(path)["agents"]["expert"]
    assert [e["kind"] for e in summary["episodes"]] == ["parallel", "perpendicular"]
    for episode in summary["episodes"]:
        assert episode["error"] is None
        # The expert plans, so every plan-based metric is measured.
        assert episode["series"]["plans"], "the expert exposed no planned path"
        assert episode["max_tracking_error_m"] is not None
        assert episode["planning_time_s"] is not None and episode["planning_time_s"] > 0
        assert episode["series"]["desired_speed"] is not None
        if episode["success"]:
            assert 0 < episode["time_to_park_s"] <= episode["sim_time_s"]
            assert episode["final_position_error_m"] <= 0.2
    assert summary["success_rate"] > 0
