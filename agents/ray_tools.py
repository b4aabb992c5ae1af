"""Scale-out with Ray (the optional extra ``pip install -e ".[ray]"``): episodes and sweeps.

- :func:`ray_map` runs one function over many jobs as Ray tasks (``evaluate.py --ray``
  spreads :func:`agents.evaluation.run_episode` with it). Results come back in job order, and
  since every episode is fixed by its arguments (env id, config, agent, seed, model), they
  equal a local run's.
- :func:`run_sweep` is ``train.py --sweep``: a Ray Tune grid over seeds and hyperparameter
  values, one :func:`agents.training.train` per trial, each in its own run folder.

Pointing them at a cluster: start one (``ray start --head`` on one machine, ``ray start
--address HEAD:6379`` on the others, with autopark installed on every node, e.g. ``pip
install -e ".[ray]"`` from the same checkout), then pass ``address="auto"`` on a node of the
cluster or ``address="ray://HEAD:10001"`` (Ray Client) from outside it:
``python evaluate.py --ray ray://HEAD:10001 ...``, ``python train.py --sweep --ray-address
ray://HEAD:10001 ...``. Without installing autopark on the nodes, pass
``runtime_env={"working_dir": "."}`` to ship the checkout. Model and run paths must be
reachable from every node (a shared file system), or use a one-node cluster.
"""

from __future__ import annotations

import ast
import dataclasses
import json
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["require_ray", "init_ray", "ray_map", "parse_grid", "run_sweep"]

_INSTALL_HINT = 'Ray is not installed: pip install -e ".[ray]" (or pip install "ray[tune]")'


def require_ray():
    """Import and return ``ray``; ``ImportError`` with the install command if it is missing."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(_INSTALL_HINT) from exc
    return ray


def init_ray(
    address: str | None = None,
    num_cpus: int | None = None,
    runtime_env: dict[str, Any] | None = None,
):
    """Connect to Ray once per process: ``address`` None starts a local one (``num_cpus``)."""
    ray = require_ray()
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "configure_logging": False,
        }
        if address is None:
            kwargs["num_cpus"] = num_cpus
        else:
            kwargs["address"] = address
        if runtime_env is not None:
            kwargs["runtime_env"] = runtime_env
        ray.init(**kwargs)
    return ray


def ray_map(
    fn: Callable[..., Any],
    jobs: Iterable[dict[str, Any] | Sequence[Any]],
    address: str | None = None,
    num_cpus: int | None = None,
    num_cpus_per_job: float = 1.0,
    runtime_env: dict[str, Any] | None = None,
    progress: bool = False,
) -> list[Any]:
    """``[fn(**job) or fn(*job) for job in jobs]``, each call a Ray task; results in job order.

    Parameters
    ----------
    fn : a module-level function (Ray pickles it by reference where it can)
    jobs : keyword dicts or positional sequences
    address : Ray address ('auto', 'ray://host:10001', 'host:6379'); None: a local Ray
        with ``num_cpus`` CPUs (all of the machine's if None). An already initialised Ray
        (``ray.init`` by the caller) is used as it is.
    num_cpus_per_job : CPUs Ray reserves per task
    progress : a tqdm bar while tasks finish

    An exception inside a task is raised here (the first failing job's, in job order).
    """
    ray = init_ray(address, num_cpus, runtime_env)
    jobs = list(jobs)

    @ray.remote(num_cpus=num_cpus_per_job)
    def _call(job):
        if isinstance(job, dict):
            return fn(**job)
        return fn(*job)

    refs = [_call.remote(job) for job in jobs]
    if progress:
        from tqdm.auto import tqdm

        pending = list(refs)
        with tqdm(total=len(refs), unit="job") as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                bar.update(len(done))
    return ray.get(refs)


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


def _trial_args(args, config: dict[str, Any], grid_keys: Sequence[str], sweep_name: str):
    """The :class:`TrainArgs` of one trial: the sweep's, with this trial's seed and values."""
    overrides = [f"{k}={config[k]!r}" for k in grid_keys]
    label = "__".join([f"seed{config['seed']}", *(f"{k}={config[k]}" for k in grid_keys)])
    label = "".join(c if c.isalnum() or c in "._=-" else "-" for c in label)
    return dataclasses.replace(
        args,
        sweep=False,
        seed=int(config["seed"]),
        config=[*args.config, *overrides],
        run_name=f"{sweep_name}__{label}",
        runs_dir=str(Path(args.runs_dir).resolve()),
        progress=False,
        sweep_seeds=[],
        sweep_grid=[],
    )


def run_sweep(args) -> list[dict[str, Any]]:
    """``train.py --sweep``: one trial per (seed, grid point) through Ray Tune.

    Each trial is :func:`agents.training.train` with its run folder
    ``<runs_dir>/<sweep>__seed<S>__<key>=<value>...``; Tune reports ``success_rate`` and
    the final evaluation figures. Returns one row per trial (its seed, grid values,
    metrics and run folder), sorted by seed and grid values; also written to
    ``<runs_dir>/<sweep>.json``.
    """
    require_ray()
    from ray import tune

    from agents.hyperparams import get_hyperparams
    from agents.training import train

    seeds = [int(s) for s in (args.sweep_seeds or [args.seed])]
    grid = parse_grid(args.sweep_grid)
    # Fail before any trial starts on a key the algorithm does not have.
    for key, values in grid.items():
        get_hyperparams(args.algo, args.env, {key: values[0]})
    sweep_name = f"{args.env}__{args.algo}__sweep__{int(time.time())}".replace("/", "-")
    runs_dir = Path(args.runs_dir).resolve()
    runs_dir.mkdir(parents=True, exist_ok=True)
    base = dataclasses.replace(
        args,
        init_from=str(Path(args.init_from).resolve()) if args.init_from else None,
        demos=str(Path(args.demos).resolve()) if args.demos else None,
    )
    grid_keys = sorted(grid)

    def trainable(config: dict[str, Any]) -> None:
        result = train(_trial_args(base, config, grid_keys, sweep_name))
        ev = result.evaluation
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

    init_ray(args.ray_address)
    param_space = {
        "seed": tune.grid_search(seeds),
        **{k: tune.grid_search(grid[k]) for k in grid_keys},
    }
    tuner = tune.Tuner(
        tune.with_resources(trainable, {"cpu": args.sweep_cpus_per_trial}),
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
    (runs_dir / f"{sweep_name}.json").write_text(json.dumps(rows, indent=2, default=str) + "\n")
    return rows
