"""Episodes in parallel: worker processes, or Ray (the optional extra ``pip install -e ".[ray]"``).

:func:`run_tasks` runs :class:`~agents.evaluation.runner.EpisodeTask` s in this process, in
worker processes or as Ray tasks; since every episode is fixed by its task (env id, config,
agent, seed, model), the records are the same whatever ran them, and come back in task
order; each is also handed to a callback the moment its episode ends. The worker processes
ignore Ctrl-C: this process terminates them at once and raises the ``KeyboardInterrupt``,
so a stopped evaluation loses only the episodes under way. :func:`ray_map` runs one function over many jobs as Ray tasks (``train.py --sweep``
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

import contextlib
import os
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

__all__ = [
    "WORKER_THREAD_VARIABLES",
    "default_workers",
    "init_ray",
    "ray_map",
    "require_ray",
    "run_tasks",
]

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


def default_workers(n_tasks: int) -> int:
    """Worker processes for ``n_tasks`` episodes: the cores this process may run on, at most
    one per episode."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, n_tasks))


def run_tasks(
    tasks: Sequence[Any],
    workers: int = 1,
    ray_address: str | None = None,
    progress: bool = True,
    on_record: Callable[[int, Any], None] | None = None,
) -> list[Any]:
    """The records of :class:`~agents.evaluation.runner.EpisodeTask` s, in task order.

    :param tasks: the episodes
    :param workers: episodes in this many worker processes (1: in this process)
    :param ray_address: run them as Ray tasks instead: a cluster address ('auto',
        'ray://host:10001') or 'local' for a fresh local Ray
    :param progress: a progress bar on stderr (episodes per second)
    :param on_record: called here as ``on_record(i, record)`` as soon as the episode of
        ``tasks[i]`` finishes (in the order they finish)

    A ``KeyboardInterrupt`` (Ctrl-C) stops the workers at once, their unfinished episodes
    lost, and is raised again here; every episode finished before it went to ``on_record``.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    from tqdm import tqdm

    results: list[Any] = [None] * len(tasks)
    bar = tqdm(
        total=len(tasks),
        desc="episodes",
        unit="ep",
        disable=not progress,
        file=sys.stderr,
        bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}<{remaining}, {rate_noinv_fmt}]",
    )

    def finish(i: int, record: Any) -> None:
        results[i] = record
        if on_record is not None:
            on_record(i, record)
        bar.update()

    try:
        if ray_address is not None:
            _run_on_ray(tasks, ray_address, finish)
        elif workers == 1 or len(tasks) <= 1:
            from agents.evaluation.runner import run_task

            for i, task in enumerate(tasks):
                finish(i, run_task(task))
        else:
            _run_in_processes(tasks, min(workers, len(tasks)), finish)
    finally:
        bar.close()
    return results


def _run_on_ray(tasks: Sequence[Any], address: str, finish: Callable[[int, Any], None]) -> None:
    """Each task a Ray task; ``finish(i, record)`` as they end (unfinished ones cancelled on
    an exception or Ctrl-C)."""
    from agents.evaluation.runner import run_task

    # One thread per task for the numerical libraries, as in the worker processes.
    env_vars = {v: os.environ.get(v, "1") for v in WORKER_THREAD_VARIABLES}
    ray = init_ray(None if address == "local" else address, runtime_env={"env_vars": env_vars})
    remote = ray.remote(num_cpus=1)(run_task)
    index = {remote.remote(task): i for i, task in enumerate(tasks)}
    pending = list(index)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                finish(index[ref], ray.get(ref))
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)


def _worker(inbox, outbox) -> None:
    """A worker process: ``(i, task)`` from ``inbox`` until ``None``, ``(i, record)`` to ``outbox``."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the workers on Ctrl-C
    from agents.evaluation.runner import run_task

    for i, task in iter(inbox.get, None):
        outbox.put((i, run_task(task)))


def _run_in_processes(
    tasks: Sequence[Any], workers: int, finish: Callable[[int, Any], None]
) -> None:
    """The tasks in ``workers`` processes; ``finish(i, record)`` here as they end.

    On any exception here (Ctrl-C included) the workers are terminated at once; a worker
    that dies is a ``RuntimeError``.
    """
    import multiprocessing as mp
    import queue

    # spawn, not fork: torch and numba threads do not survive a fork cleanly. The
    # children inherit the environment, read by each library at its import there;
    # a thread count the user set stays.
    for var in WORKER_THREAD_VARIABLES:
        os.environ.setdefault(var, "1")
    context = mp.get_context("spawn")
    inbox, outbox = context.Queue(), context.Queue()
    for item in [*enumerate(tasks), *([None] * workers)]:
        inbox.put(item)
    processes = [
        context.Process(target=_worker, args=(inbox, outbox), daemon=True) for _ in range(workers)
    ]
    finished = False
    try:
        with _sigint_ignored():  # born ignoring Ctrl-C, even while they start up
            for process in processes:
                process.start()
        for _ in range(len(tasks)):
            while True:
                try:
                    i, record = outbox.get(timeout=0.5)
                    break
                except queue.Empty:
                    _check_alive(processes)
            finish(i, record)
        finished = True
    finally:
        _stop(processes, wait=finished)
        for q in (inbox, outbox):
            q.cancel_join_thread()  # what is left in them is not waited for
            q.close()


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored here meanwhile (a process started then inherits that, and Python
    then raises no ``KeyboardInterrupt`` in it); a no-op outside the main thread."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


def _check_alive(processes) -> None:
    dead = [p for p in processes if p.exitcode not in (None, 0)]
    if dead:
        raise RuntimeError(
            f"an evaluation worker process died (exit code {dead[0].exitcode}); "
            "out of memory? Try fewer --workers"
        )


def _stop(processes, wait: bool) -> None:
    """End the worker processes: after their last task (``wait``), else terminated now."""
    if wait:
        for process in processes:
            process.join(timeout=5.0)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=5.0)
        if process.is_alive():
            process.kill()
            process.join()
