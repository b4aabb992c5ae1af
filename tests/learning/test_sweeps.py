"""agents/learning/sweeps.py on a local Ray with 2 CPUs started inside the test (the optional extra)."""

from __future__ import annotations

import importlib.util
import json

import pytest

from agents.learning.runs import TrainConfig

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("ray") is None,
    reason='ray is not installed (optional extra: pip install -e ".[ray]")',
)

ENV_ID = "autopark/ParallelParking-v0"


def test_sweep_over_two_seeds_trains_one_run_each(local_ray, tmp_path):
    from agents.learning.sweeps import run_sweep

    config = TrainConfig(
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
        hyperparams={"learning_starts": 32, "batch_size": 16},
    )
    rows = run_sweep(config, seeds=[1, 0], grid={"gamma": [0.9]})
    assert [(r["seed"], r["gamma"]) for r in rows] == [(0, 0.9), (1, 0.9)]
    for row in rows:
        assert 0.0 <= row["success_rate"] <= 1.0 and row["timesteps"] >= 48
        run_args = json.loads((tmp_path / row["run_dir"] / "args.json").read_text())
        assert run_args["seed"] == row["seed"]
        assert run_args["hyperparams"] == {"learning_starts": 32, "batch_size": 16, "gamma": 0.9}
        assert (tmp_path / row["run_dir"] / "model.zip").is_file()
    summaries = list(tmp_path.glob("*sweep*.json"))
    assert len(summaries) == 1 and len(json.loads(summaries[0].read_text())) == 2


def test_sweep_rejects_an_unknown_grid_key_before_starting(local_ray, tmp_path):
    from agents.learning.sweeps import run_sweep

    config = TrainConfig(algo="ppo", env=ENV_ID, runs_dir=str(tmp_path))
    with pytest.raises(ValueError, match="unknown hyperparameter 'gamm'"):
        run_sweep(config, seeds=[0], grid={"gamm": [0.9, 0.95]})
    assert not list(tmp_path.glob("*"))
