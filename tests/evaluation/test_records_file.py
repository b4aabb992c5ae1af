"""evaluate.py keeps what it has done: the records file, Ctrl-C, --resume, output checks."""

from __future__ import annotations

import importlib.util
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import agents.evaluation.runner as runner
from agents.evaluation.record_log import FORMAT, records_path
from agents.evaluation.records import TIMING_FIELDS

ROOT = Path(__file__).resolve().parents[2]
PARALLEL = "autopark/ParallelParking-v0"
BASE = (
    "--agent",
    "random",
    "--env",
    PARALLEL,
    "--episodes",
    "3",
    "--start",
    "near",
    "--perception",
    "ground_truth",
    "--max-steps",
    "10",
    "--seed",
    "7",
    "--workers",
    "1",
    "--no-progress",
)


def _load_evaluate():
    spec = importlib.util.spec_from_file_location("evaluate_cli", ROOT / "evaluate.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def _episodes(path: Path) -> list[dict]:
    episodes = json.loads(path.read_text())["agents"]["random"]["episodes"]
    return [{k: v for k, v in e.items() if k not in TIMING_FIELDS} for e in episodes]


def _record_lines(path: Path) -> list[dict]:
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert lines[0]["format"] == FORMAT
    return lines[1:]


@pytest.fixture(scope="module")
def whole_run(tmp_path_factory) -> Path:
    """The JSON of an uninterrupted run of BASE."""
    path = tmp_path_factory.mktemp("whole") / "results.json"
    assert _load_evaluate().main([*BASE, "--json", str(path)]) == 0
    return path


def _counting_run_task(monkeypatch, fail_at: int | None = None) -> list:
    """Patch the runner's ``run_task`` to count its calls (raise Ctrl-C at call ``fail_at``)."""
    calls: list = []
    original = runner.run_task

    def run_task(task):
        calls.append(task)
        if fail_at is not None and len(calls) == fail_at:
            raise KeyboardInterrupt
        return original(task)

    monkeypatch.setattr(runner, "run_task", run_task)
    return calls


def test_each_record_is_in_the_records_file_when_its_episode_ends(tmp_path, monkeypatch):
    path = tmp_path / "results.json"
    lines_seen = []
    original = runner.run_task

    def run_task(task):  # before each episode: the records of all earlier ones are on disk
        lines_seen.append(len(records_path(path).read_text().splitlines()))
        return original(task)

    monkeypatch.setattr(runner, "run_task", run_task)
    assert _load_evaluate().main([*BASE, "--json", str(path)]) == 0
    assert lines_seen == [1, 2, 3]  # the header, then one record per finished episode
    records = _record_lines(records_path(path))
    assert [r["seed"] for r in records] == [7, 8, 9]
    assert [r["seed"] for r in _episodes(path)] == [7, 8, 9]


def test_an_interrupted_run_keeps_its_records_and_resume_finishes_it(
    tmp_path, monkeypatch, capsys, whole_run
):
    path = tmp_path / "results.json"
    evaluate = _load_evaluate()
    _counting_run_task(monkeypatch, fail_at=3)  # Ctrl-C during the third episode
    assert evaluate.main([*BASE, "--json", str(path)]) == 130
    out, err = capsys.readouterr()
    assert "| random" in out  # the table of the two finished episodes
    assert "interrupted: 2 of 3 episode(s) finished" in err and "--resume" in err
    assert not path.exists()  # the results file is written by a finished run only
    assert [r["seed"] for r in _record_lines(records_path(path))] == [7, 8]

    calls = _counting_run_task(monkeypatch)
    assert evaluate.main([*BASE, "--json", str(path), "--resume"]) == 0
    assert [t.seed for t in calls] == [9]  # only the missing episode ran
    assert _episodes(path) == _episodes(whole_run)
    assert [r["seed"] for r in _record_lines(records_path(path))] == [7, 8, 9]


def test_resume_refuses_a_records_file_of_other_arguments(tmp_path, monkeypatch, capsys):
    path = tmp_path / "results.json"
    evaluate = _load_evaluate()
    _counting_run_task(monkeypatch, fail_at=2)
    assert evaluate.main([*BASE, "--json", str(path)]) == 130
    calls = _counting_run_task(monkeypatch)
    argv = [*BASE, "--json", str(path), "--resume", "--episodes", "4"]
    with pytest.raises(SystemExit) as exit_info:
        evaluate.main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "cannot resume" in err and "seeds" in err
    assert calls == []


@pytest.mark.parametrize(
    ("make", "extra", "message"),
    [
        ("json", (), "exists (pass --force"),
        ("records", (), "pass --resume to continue its run or --force"),
        ("dir", (), "is a directory, not a file"),
        ("none", ("--resume",), "no records file"),
        ("figure", ("--plots", "{tmp}/figures"), "random_parallel_path.png"),
        ("file", ("--plots", "{tmp}/results.json"), "is a file, not a folder"),
        ("none", ("--seed", "-1"), "--seed must be >= 0"),
    ],
)
def test_bad_outputs_are_refused_before_any_episode(
    tmp_path, monkeypatch, capsys, make, extra, message
):
    path = tmp_path / "results.json"
    if make == "json":
        path.write_text("{}")
    elif make == "records":
        records_path(path).write_text("")
    elif make in ("dir",):
        path.mkdir()
    elif make == "figure":
        (tmp_path / "figures").mkdir()
        (tmp_path / "figures" / "random_parallel_path.png").write_bytes(b"")
    elif make == "file":
        path.write_text("{}")
    calls = _counting_run_task(monkeypatch)
    argv = [*BASE, "--json", str(path), *(e.format(tmp=tmp_path) for e in extra)]
    if make == "file":
        argv.append("--force")
    with pytest.raises(SystemExit) as exit_info:
        _load_evaluate().main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert calls == []  # refused before the first episode


def test_force_overwrites_an_existing_output(tmp_path):
    path = tmp_path / "results.json"
    path.write_text("{}")
    argv = [*BASE, "--episodes", "1", "--json", str(path), "--force"]
    assert _load_evaluate().main(argv) == 0
    assert len(_episodes(path)) == 1


@pytest.mark.slow
def test_sigint_to_evaluate_with_two_workers(tmp_path):
    """A real Ctrl-C (SIGINT) to ``evaluate.py --workers 2``: it stops within seconds, exits
    130 and keeps the finished episodes' records."""
    path = tmp_path / "results.json"
    argv = [*BASE[:-3], "--workers", "2", "--episodes", "12", "--max-steps", "150"]
    argv += ["--json", str(path)]
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "evaluate.py"), *argv],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # A shell's background job ignores SIGINT, and a child inherits that; Python then
        # installs no KeyboardInterrupt handler. The test wants a terminal's Ctrl-C.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    records = records_path(path)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if records.is_file() and len(records.read_text().splitlines()) >= 2:
            break
        time.sleep(0.1)
    assert proc.poll() is None, proc.communicate()[1][-2000:]
    t_signal = time.monotonic()
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert time.monotonic() - t_signal < 5.0
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted:" in err and "Traceback" not in err
    assert len(_record_lines(records)) >= 1
    assert "| random" in out
