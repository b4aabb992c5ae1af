"""agents/ray_tools.py on a local Ray with 2 CPUs started inside the test (the optional extra)."""

from __future__ import annotations

import importlib.util
import json

import pytest

from agents.training import TrainArgs

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("ray") is None,
    reason='ray is not installed (optional extra: pip install -e ".[ray]")',
)

ENV_ID = "autopark/ParallelParking-v0"


@pytest.fixture(scope="module")
def local_ray():
    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    if started:
        ray.shutdown()


def test_ray_map_keeps_job_order_and_both_job_forms(local_ray):
    # Functions of importable modules: Ray workers import them by name (a function of this
    # test module would not import on a worker, nor on a cluster).
    import operator

    from agents.evaluation import wilson_interval
    from agents.ray_tools import ray_map

    jobs = [{"successes": k, "trials": 10} for k in (7, 0, 10, 3)]
    assert ray_map(wilson_interval, jobs) == [wilson_interval(**job) for job in jobs]
    assert ray_map(operator.pow, [(2, 5), (3, 2), (5, 0)]) == [32, 9, 1]
    with pytest.raises(TypeError, match="unsupported operand"):
        ray_map(operator.pow, [(2, 1), ("a", 2)])


def test_episodes_on_ray_equal_local_episodes(local_ray):
    from agents.evaluation import TIMING_FIELDS, run_episode
    from agents.ray_tools import ray_map

    jobs = [
        {
            "env_id": ENV_ID,
            "env_config": {"start": "near"},
            "agent_name": "random",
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


def test_sweep_over_two_seeds_trains_one_run_each(local_ray, tmp_path):
    from agents.ray_tools import run_sweep

    args = TrainArgs(
        algo="sac-her",
        env=ENV_ID,
        runs_dir=str(tmp_path),
        total_timesteps=48,
        max_episode_steps=16,
        eval_episodes=1,
        eval_max_episode_steps=20,
        eval_freq=0,
        checkpoint_minutes=0,
        progress=False,
        sweep=True,
        sweep_seeds=[1, 0],
        sweep_grid=["gamma=0.9"],
        config=["learning_starts=32", "batch_size=16"],
    )
    rows = run_sweep(args)
    assert [(r["seed"], r["gamma"]) for r in rows] == [(0, 0.9), (1, 0.9)]
    for row in rows:
        assert 0.0 <= row["success_rate"] <= 1.0 and row["timesteps"] >= 48
        run_args = json.loads((tmp_path / row["run_dir"] / "args.json").read_text())
        assert run_args["seed"] == row["seed"]
        assert f"gamma={row['gamma']}" in run_args["config"]
        assert (tmp_path / row["run_dir"] / "model.zip").is_file()
    summaries = list(tmp_path.glob("*sweep*.json"))
    assert len(summaries) == 1 and len(json.loads(summaries[0].read_text())) == 2


def test_sweep_rejects_an_unknown_grid_key_before_starting(local_ray, tmp_path):
    from agents.ray_tools import run_sweep

    args = TrainArgs(
        algo="ppo", env=ENV_ID, runs_dir=str(tmp_path), sweep=True, sweep_grid=["gamm=0.9,0.95"]
    )
    with pytest.raises(ValueError, match="unknown hyperparameter 'gamm'"):
        run_sweep(args)
    assert not list(tmp_path.glob("*"))
