"""Ray Tune sweeps: ``train.py --sweep``, a grid over seeds and hyperparameter values.

One :func:`agents.learning.runs.train` per trial, each in its own run folder; see
:mod:`agents.evaluation.parallel` for pointing Ray at a cluster.
"""

from __future__ import annotations

import ast
import dataclasses
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from agents.evaluation.parallel import init_ray, require_ray
from agents.evaluation.records import to_jsonable
from agents.files import write_json
from agents.learning.runs import TrainConfig, train

__all__ = ["parse_grid", "run_sweep"]


def parse_grid(items: Sequence[str]) -> dict[str, list[Any]]:
    """``["gamma=0.95,0.98", "batch_size=256,512"]`` -> ``{"gamma": [0.95, 0.98], ...}``.

    Values are Python literals (``"policy_kwargs={'net_arch': [64]},{'net_arch': [128]}"``
    works); a list that is not a literal is split on commas as strings.
    """
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or not raw.strip():
            raise ValueError(f"--sweep-grid expects KEY=V1,V2,..., got {item!r}")
        try:
            values = ast.literal_eval(f"[{raw}]")
        except (ValueError, SyntaxError):
            values = [v.strip() for v in raw.split(",") if v.strip()]
        if not values:
            raise ValueError(f"--sweep-grid {key}: no values in {item!r}")
        grid[key] = list(values)
    return grid


def _trial_config(
    config: TrainConfig, values: dict[str, Any], grid_keys: Sequence[str], sweep_name: str
) -> TrainConfig:
    """The :class:`TrainConfig` of one trial: the sweep's, with this trial's seed and values."""
    label = "__".join([f"seed{values['seed']}", *(f"{k}={values[k]}" for k in grid_keys)])
    label = "".join(c if c.isalnum() or c in "._=-" else "-" for c in label)
    return dataclasses.replace(
        config,
        seed=int(values["seed"]),
        hyperparams={**config.hyperparams, **{k: values[k] for k in grid_keys}},
        run_name=f"{sweep_name}__{label}",
        progress=False,
    )


def run_sweep(
    config: TrainConfig,
    seeds: Sequence[int],
    grid: dict[str, list[Any]],
    ray_address: str | None = None,
    cpus_per_trial: float = 1.0,
) -> list[dict[str, Any]]:
    """One :func:`~agents.learning.runs.train` per (seed, grid point) through Ray Tune.

    :param config: the runs' configuration (each trial replaces its seed, run name and
        the grid's hyperparameters)
    :param seeds: the seeds to run (each with every grid point)
    :param grid: hyperparameter -> the values to try (:func:`parse_grid` reads the
        command line's)
    :param ray_address: Ray cluster address ('auto', 'ray://host:10001'); None: a local Ray
    :param cpus_per_trial: CPUs Ray reserves per trial
    :return: one row per trial (its seed, grid values, metrics and run folder), sorted by
        seed and grid values; also written to ``<runs_dir>/<sweep>.json``. Each trial's run
        folder is ``<runs_dir>/<sweep>__seed<S>__<key>=<value>...``; Tune reports
        ``success_rate`` and the final evaluation figures.
    """
    require_ray()
    from ray import tune

    if not seeds:
        raise ValueError("a sweep needs at least one seed")
    grid_keys = sorted(grid)
    # Fail before any trial starts on a key or value the algorithm does not take.
    for key in grid_keys:
        if not grid[key]:
            raise ValueError(f"sweep grid {key}: no values")
        dataclasses.replace(config, hyperparams={**config.hyperparams, key: grid[key][0]})
    # The pid: two sweeps started in the same second do not share trial folders.
    stamp = f"{int(time.time())}-{os.getpid()}"
    sweep_name = f"{config.env}__{config.algo}__sweep__{stamp}".replace("/", "-")
    runs_dir = Path(config.runs_dir).resolve()
    runs_dir.mkdir(parents=True, exist_ok=True)
    base = dataclasses.replace(
        config,
        runs_dir=str(runs_dir),
        init_from=str(Path(config.init_from).resolve()) if config.init_from else None,
        demos=str(Path(config.demos).resolve()) if config.demos else None,
    )

    def trainable(values: dict[str, Any]) -> None:
        result = train(_trial_config(base, values, grid_keys, sweep_name))
        ev = {k: float("nan") if v is None else v for k, v in result.evaluation.items()}
        tune.report(
            {
                "success_rate": float(ev.get("success_rate", float("nan"))),
                "collision_rate": float(ev.get("collision_rate", float("nan"))),
                "episodes": int(ev.get("episodes_count", 0)),
                "timesteps": int(result.timesteps),
                "wall_time_s": float(result.wall_time_s),
                "run_dir": str(result.run_dir),
            }
        )

    init_ray(ray_address)
    param_space = {
        "seed": tune.grid_search([int(s) for s in seeds]),
        **{k: tune.grid_search(grid[k]) for k in grid_keys},
    }
    tuner = tune.Tuner(
        tune.with_resources(trainable, {"cpu": cpus_per_trial}),
        param_space=param_space,
        tune_config=tune.TuneConfig(metric="success_rate", mode="max"),
        run_config=tune.RunConfig(name=sweep_name, storage_path=str(runs_dir / "ray"), verbose=0),
    )
    results = tuner.fit()
    rows = []
    for res in results:
        if res.error is not None:
            raise RuntimeError(f"sweep trial {res.config} failed: {res.error}")
        metrics = {
            k: res.metrics[k]
            for k in (
                "success_rate",
                "collision_rate",
                "episodes",
                "timesteps",
                "wall_time_s",
                "run_dir",
            )
        }
        rows.append({**{k: res.config[k] for k in ("seed", *grid_keys)}, **metrics})
    rows.sort(key=lambda r: (r["seed"], *(repr(r[k]) for k in grid_keys)))
    write_json(runs_dir / f"{sweep_name}.json", to_jsonable(rows))
    return rows
