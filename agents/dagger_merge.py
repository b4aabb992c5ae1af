"""One DAgger data set from several runs: every state any of their clones reached, labelled.

DAgger's data set is the aggregate of the states its policies visit (Ross et al. 2011).
Runs that continue one another from the same labelled rows (``init_data``) and differ in
the fit, the features or the rollouts (another loss, noise on the clone's steering, no
stall hand-over) drove different clones, so each adds states the others never reached,
and the labeller labelled all of them the same way. :func:`merge_runs` gathers them into
one ``data.npz`` that :func:`agents.dagger.refit_run` fits on like a run's own:

- the first run contributes all its rows (its earlier rounds included);
- every further run only the rounds it drove itself: the rows after its ``init_data``
  (cut to ``init_rounds``), or, for a run from scratch, its rounds after round 0 (the
  labeller alone, on the seeds every run of a seed shares);
- their rounds and episodes are renumbered after the rows before them, in order.

The runs must share the env, its config, the seed, the labeller and its config and the
action mode (a ``ValueError`` names what differs): labels of another labeller would teach
another task. The merged folder gets the first run's ``args.json`` and ``hyperparams.json``
(validation split ``"spread"``: ``"last"`` would hold out the last run's episodes only)
and ``merge.json``, the rows each run gave.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.dagger import DaggerData, _read_run

__all__ = ["MATCHED_KEYS", "merge_runs"]

MATCHED_KEYS = ("labeller", "labeller_config", "action_mode")
"""Hyperparameters every merged run must share (with the env id, env config and seed)."""


def _read(run_dir: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    if not (run_dir / "data.npz").is_file():
        raise ValueError(f"{run_dir}: no data.npz")
    return _read_run(run_dir)


def _own_rows(run_dir: Path, hyper: dict[str, Any], arrays: dict[str, np.ndarray]) -> int:
    """Index of the first row ``run_dir`` drove itself (after its ``init_data``)."""
    source, rounds = hyper.get("init_data"), hyper.get("init_rounds")
    if not source:
        return int(np.searchsorted(arrays["rounds"], 1, side="left"))
    prefix = DaggerData.read_arrays(source)["rounds"]
    n = len(prefix) if rounds is None else int(np.searchsorted(prefix, rounds, side="left"))
    if n > len(arrays["rounds"]):
        raise ValueError(f"{run_dir}: fewer rows than its init_data {source}")
    return n


def _signature(args: dict[str, Any], saved: dict[str, Any]) -> dict[str, Any]:
    hyper = saved["hyperparams"]
    out = {"env": args["env"], "seed": args["seed"], "env_config": saved["env_config"]}
    out.update({k: hyper.get(k) for k in MATCHED_KEYS})
    return out


def merge_runs(run_dirs: list[str | Path], out_dir: str | Path) -> list[dict[str, Any]]:
    """Merge the rows of ``run_dirs`` (module docstring) into ``out_dir``; returns, per run,
    the rows and rounds it gave (also in ``out_dir/merge.json``)."""
    dirs = [Path(d) for d in run_dirs]
    if len(dirs) < 2:
        raise ValueError("merge needs at least two run folders")
    out_dir = Path(out_dir)
    if out_dir.resolve() in {d.resolve() for d in dirs}:
        raise ValueError(f"--out {out_dir} is one of the merged runs")
    base_args, base_saved = _read(dirs[0])
    want = _signature(base_args, base_saved)
    parts, report = [], []
    next_round = next_episode = 0
    for i, run_dir in enumerate(dirs):
        args, saved = _read(run_dir)
        got = _signature(args, saved)
        differ = sorted(k for k in want if got[k] != want[k])
        if differ:
            raise ValueError(
                f"{run_dir} differs from {dirs[0]} in {differ}: "
                + ", ".join(f"{k}={got[k]!r} against {want[k]!r}" for k in differ)
            )
        arrays = DaggerData.read_arrays(run_dir / "data.npz")
        start = 0 if i == 0 else _own_rows(run_dir, saved["hyperparams"], arrays)
        if (
            parts
            and arrays["observations/observation"].shape[1:]
            != (parts[0]["observations/observation"].shape[1:])
        ):
            raise ValueError(f"{run_dir}: observation vectors of another size")
        own = {k: v[start:] for k, v in arrays.items()}
        n = len(own["labels"])
        if n:
            # Renumber in recording order (ids and rounds only grow within a file).
            _, rounds = np.unique(own["rounds"], return_inverse=True)
            _, episodes = np.unique(own["episode_ids"], return_inverse=True)
            own["rounds"] = (rounds + next_round).astype(np.int64)
            own["episode_ids"] = episodes + next_episode
            next_round = int(own["rounds"].max()) + 1
            next_episode = int(own["episode_ids"].max()) + 1
            parts.append(own)
        report.append(
            {"run": str(run_dir), "rows": n, "rounds": int(len(np.unique(own["rounds"])))}
        )
    merged = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    out_dir.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(out_dir / "data.npz", **merged)
    (out_dir / "args.json").write_text(json.dumps(base_args, indent=2))
    saved = copy.deepcopy(base_saved)
    saved["hyperparams"]["validation_split"] = "spread"
    (out_dir / "hyperparams.json").write_text(json.dumps(saved, indent=2))
    (out_dir / "merge.json").write_text(json.dumps(report, indent=2))
    return report
