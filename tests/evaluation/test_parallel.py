"""agents/evaluation/parallel.py on a local Ray with 2 CPUs started inside the test (the optional extra)."""

from __future__ import annotations

import importlib.util

import pytest

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("ray") is None,
    reason='ray is not installed (optional extra: pip install -e ".[ray]")',
)

ENV_ID = "autopark/ParallelParking-v0"


def test_ray_map_keeps_job_order_and_both_job_forms(local_ray):
    # Functions of importable modules: Ray workers import them by name (a function of this
    # test module would not import on a worker, nor on a cluster).
    import operator

    from agents.evaluation.parallel import ray_map
    from agents.evaluation.records import wilson_interval

    jobs = [{"successes": k, "trials": 10} for k in (7, 0, 10, 3)]
    assert ray_map(wilson_interval, jobs) == [wilson_interval(**job) for job in jobs]
    assert ray_map(operator.pow, [(2, 5), (3, 2), (5, 0)]) == [32, 9, 1]
    with pytest.raises(TypeError, match="unsupported operand"):
        ray_map(operator.pow, [(2, 1), ("a", 2)])


def test_episodes_on_ray_equal_local_episodes(local_ray):
    from agents.evaluation.parallel import ray_map
    from agents.evaluation.records import TIMING_FIELDS
    from agents.evaluation.runner import run_episode

    jobs = [
        {
            "env_id": ENV_ID,
            "env_config": {"start": "near"},
            "agent": "random",
            "seed": seed,
            "max_steps": 40,
        }
        for seed in (3, 1)
    ]
    remote = ray_map(run_episode, jobs)
    local = [run_episode(**job) for job in jobs]

    def comparable(record):
        d = record.to_dict(include_series=False)
        return {k: v for k, v in d.items() if k not in TIMING_FIELDS}

    assert [r.seed for r in remote] == [3, 1]
    assert [comparable(r) for r in remote] == [comparable(r) for r in local]
