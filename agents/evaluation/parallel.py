"""Episodes in parallel: worker processes, or Ray (the optional extra ``pip install -e ".[ray]"``).

:func:`run_tasks` runs :class:`~agents.evaluation.runner.EpisodeTask` s in this process, in
worker processes or as Ray tasks; since every episode is fixed by its task (env id, config,
agent, seed, model), the records are the same whatever ran them, and come back in task
order. :func:`ray_map` runs one function over many jobs as Ray tasks (``train.py --sweep``
starts its trials through :func:`init_ray` too: :mod:`agents.learning.sweeps`).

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

import os
import sys
from collections.abc import Callable, Iterable, Sequence
from typing import Any

__all__ = ["WORKER_THREAD_VARIABLES", "init_ray", "ray_map", "require_ray", "run_tasks"]

WORKER_THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMBA_NUM_THREADS",
)
"""Thread counts of the numerical libraries, read when each library is first imported: an
evaluation worker (a process or a Ray task) gets these set to 1 *before* it starts, so N
workers use N cores and not N x cores threads."""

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


def run_tasks(
    tasks: Sequence[Any],
    workers: int = 1,
    ray_address: str | None = None,
    progress: bool = True,
) -> list[Any]:
    """The records of :class:`~agents.evaluation.runner.EpisodeTask` s, in task order.

    :param tasks: the episodes
    :param workers: episodes in this many worker processes (1: in this process)
    :param ray_address: run them as Ray tasks instead: a cluster address ('auto',
        'ray://host:10001') or 'local' for a fresh local Ray
    :param progress: a progress bar on stderr
    """
    from agents.evaluation.runner import run_task

    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if ray_address is not None:
        # One thread per task for the numerical libraries, as in the worker processes.
        env_vars = {v: os.environ.get(v, "1") for v in WORKER_THREAD_VARIABLES}
        return ray_map(
            run_task,
            [(t,) for t in tasks],
            address=None if ray_address == "local" else ray_address,
            runtime_env={"env_vars": env_vars},
            progress=progress,
        )
    from tqdm import tqdm

    bar = tqdm(total=len(tasks), desc="episodes", unit="ep", disable=not progress, file=sys.stderr)
    results: list[Any] = [None] * len(tasks)
    if workers == 1:
        for i, task in enumerate(tasks):
            results[i] = run_task(task)
            bar.update()
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # spawn, not fork: torch and numba threads do not survive a fork cleanly. The
        # children inherit the environment, read by each library at its import there;
        # a thread count the user set stays.
        for var in WORKER_THREAD_VARIABLES:
            os.environ.setdefault(var, "1")
        with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(run_task, t): i for i, t in enumerate(tasks)}
            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
                bar.update()
    bar.close()
    return results
