"""agents/files.py and the files written through it: a save cut short leaves the earlier file."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import agents.learning.dataset as dataset
from agents.files import (
    LineLog,
    atomic_path,
    atomic_write,
    check_output,
    interrupts_held,
    write_csv,
    write_json,
)
from agents.learning.dataset import Transitions
from agents.learning.envs import RL_OBS_KEYS

ROOT = Path(__file__).resolve().parents[2]


def _transitions(n: int, seed: int = 0) -> Transitions:
    rng = np.random.default_rng(seed)
    return Transitions(
        observations={k: rng.normal(size=(n, 4)).astype(np.float32) for k in RL_OBS_KEYS},
        actions=rng.uniform(-1, 1, (n, 2)).astype(np.float32),
        episode_ids=np.zeros(n, dtype=np.int64),
        rounds=np.zeros(n, dtype=np.int64),
        metadata={"env_id": "autopark/ParallelParking-v0"},
    )


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_an_exception_inside_the_write_leaves_the_earlier_file(tmp_path):
    path = tmp_path / "results.json"
    write_json(path, {"old": True})
    with pytest.raises(RuntimeError, match="disk on fire"):
        with atomic_write(path, "w") as handle:
            handle.write('{"new": ')
            raise RuntimeError("disk on fire")
    assert path.read_text() == '{\n  "old": true\n}\n'
    assert _leftovers(tmp_path) == []  # the temporary file is gone
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "video.gif") as tmp:
            tmp.write_bytes(b"GIF89a")
            raise RuntimeError
    assert not (tmp_path / "video.gif").exists() and _leftovers(tmp_path) == []


def test_a_transitions_save_cut_short_leaves_the_earlier_file(tmp_path, monkeypatch):
    path = _transitions(50).save(tmp_path / "data.npz")
    before = path.read_bytes()

    def savez_then_fail(handle, **arrays):
        handle.write(b"PK\x03\x04 half an archive")
        raise KeyboardInterrupt

    monkeypatch.setattr(dataset.np, "savez_compressed", savez_then_fail)
    with pytest.raises(KeyboardInterrupt):
        _transitions(500, seed=1).save(path)
    assert path.read_bytes() == before
    assert len(Transitions.load(path)) == 50
    assert _leftovers(tmp_path) == []


def test_a_writer_killed_mid_save_leaves_the_earlier_file(tmp_path):
    """SIGKILL (no clean-up runs) to a process halfway through a large atomic write."""
    path = tmp_path / "data.npz"
    _transitions(20).save(path)
    before = path.read_bytes()
    script = textwrap.dedent(
        f"""
        import sys, time
        from agents.files import atomic_write
        with atomic_write({str(path)!r}) as handle:
            for _ in range(8):
                handle.write(b"x" * 1_000_000)
            handle.flush()
            print("halfway", flush=True)
            time.sleep(60)
        """
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "halfway"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    assert path.read_bytes() == before
    assert len(Transitions.load(path)) == 20
    # At worst a hidden temporary file is left beside it, never a torn data.npz.
    assert all(name.startswith(".data.npz.") for name in _leftovers(tmp_path))


def test_new_files_get_the_usual_permissions_and_replaced_files_keep_theirs(tmp_path):
    umask = os.umask(0o022)
    os.umask(umask)
    path = tmp_path / "a.json"
    write_json(path, [1])
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask
    path.chmod(0o640)
    write_json(path, [2])
    assert path.stat().st_mode & 0o777 == 0o640


def test_write_csv_writes_what_the_csv_module_writes(tmp_path):
    rows = [[0, 1.5, "a,b"], [1, float("nan"), ""]]
    write_csv(tmp_path / "a.csv", ["k", "x", "s"], rows)
    with (tmp_path / "b.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["k", "x", "s"])
        writer.writerows(rows)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()


def test_a_line_log_reads_back_its_complete_lines_only(tmp_path):
    path = tmp_path / "log.jsonl"
    with LineLog(path, ["header"]) as log:
        log.append("one")
        log.append("two")
        with pytest.raises(ValueError, match="line break"):
            log.append("three\nfour")
    assert LineLog.read(path) == ["header", "one", "two"]
    with path.open("a") as fh:
        fh.write('{"torn": ')  # a writer killed mid-line
    assert LineLog.read(path) == ["header", "one", "two"]
    LineLog(path, ["header", "one"]).close()  # starts the file anew, atomically
    assert path.read_text() == "header\none\n"


@pytest.fixture
def ctrl_c_raises():
    """SIGINT raises KeyboardInterrupt here, as in a terminal (a shell's background job, the
    CI's perhaps, starts with SIGINT ignored)."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def test_ctrl_c_inside_interrupts_held_waits_for_its_end(ctrl_c_raises):
    done = []
    with pytest.raises(KeyboardInterrupt):
        with interrupts_held():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # Python would raise here without the hold
            done.append("the whole block")
    assert done == ["the whole block"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_check_output_names_what_is_wrong(tmp_path):
    (tmp_path / "old.json").write_text("{}")
    (tmp_path / "a_file").write_text("")
    assert check_output(tmp_path / "new" / "deeper" / "x.json") == tmp_path / "new/deeper/x.json"
    assert check_output(tmp_path / "old.json", overwrite=True) == tmp_path / "old.json"
    for path, kwargs, message in [
        (tmp_path, {}, "is a directory, not a file"),
        (tmp_path / "old.json", {}, "exists (pass --force"),
        (tmp_path / "a_file", {"folder": True}, "is a file, not a folder"),
        (tmp_path / "a_file" / "x.json", {}, "is a file"),
    ]:
        with pytest.raises(ValueError, match=message.replace("(", r"\(")):
            check_output(path, **kwargs)
    assert not (tmp_path / "new").exists()  # nothing was created


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into any folder")
def test_check_output_refuses_an_unwritable_folder(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    try:
        with pytest.raises(ValueError, match="is not writable"):
            check_output(locked / "results.json")
    finally:
        locked.chmod(0o700)
