"""Run folders of train.py: checked before they are made, never shared, resumed on request."""

from __future__ import annotations

import csv
import importlib.util
import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import agents.learning.dagger as dagger
from agents.learning.dataset import Transitions
from agents.learning.runs import TrainConfig, make_run_dir, train
from agents.policies.sb3 import load_model

ROOT = Path(__file__).resolve().parents[2]
ENV_ID = "autopark/ParallelParking-v0"

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _parse(*argv: str):
    spec = importlib.util.spec_from_file_location("train_script", ROOT / "train.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass resolves its annotations there
    spec.loader.exec_module(module)
    return module.parse_args(list(argv))


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--env-config", "no_such_key=1"], "env_config: unknown config key(s) ['no_such_key']"),
        (["--env-config", "localization_noise_m=abc"], "localization_noise_m must be a number"),
        (["--config", "learning_rate=abc"], "'abc' is not a Python literal"),
        (["--algo", "ppo", "--config", "n_steps=1e3"], "'n_steps' for ppo must be an integer"),
        (["--algo", "sac-her", "--run-name", "r", "--resume"], "resume is not possible for sac"),
        (["--algo", "dagger", "--resume"], "resume needs the run_name"),
        (["--algo", "dagger", "--run-name", "nothing-here", "--resume"], "is not a run folder"),
    ],
)
def test_bad_run_arguments_fail_before_any_folder(tmp_path, capsys, argv, message):
    runs = tmp_path / "runs"
    with pytest.raises(SystemExit) as exit_info:
        _parse(*argv, "--runs-dir", str(runs))
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not runs.exists()


def test_a_run_name_in_use_is_refused_without_resume(tmp_path, capsys):
    (tmp_path / "taken").mkdir()
    with pytest.raises(SystemExit) as exit_info:
        _parse("--run-name", "taken", "--runs-dir", str(tmp_path))
    assert exit_info.value.code == 2
    assert "exists: pass --resume to continue it" in capsys.readouterr().err
    config = TrainConfig(run_name="taken", runs_dir=str(tmp_path))
    with pytest.raises(ValueError, match="exists: pass --resume"):
        make_run_dir(config)  # the library refuses it too


def test_default_run_folders_started_in_the_same_second_differ(tmp_path, monkeypatch):
    monkeypatch.setattr(time, "time", lambda: 1_700_000_000.0)
    config = TrainConfig(algo="dagger", env=ENV_ID, runs_dir=str(tmp_path))
    first, second, third = (make_run_dir(config) for _ in range(3))
    assert first.name == f"{ENV_ID.replace('/', '-')}__dagger__0__1700000000"
    assert second.name == first.name + "-2" and third.name == first.name + "-3"
    assert all(p.is_dir() for p in (first, second, third))


class CountingLabeller:
    """A labeller whose answers are known and take no planning time: creep forward, steer k/100."""

    def __init__(self, env, config=None):
        self.k = 0

    def reset(self, seed=None):
        self.k = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.k += 1
        return np.array([0.3, min(self.k / 100.0, 1.0)], dtype=np.float32), state


def _dagger_config(tmp_path: Path, name: str, resume: bool = False) -> TrainConfig:
    return TrainConfig(
        algo="dagger",
        env=ENV_ID,
        runs_dir=str(tmp_path),
        run_name=name,
        resume=resume,
        hyperparams={
            "rounds": 3,
            "first_round_episodes": 1,
            "episodes_per_round": 1,
            "epochs": 1,
            "stall_steps": 0,
            "select_episodes": 0,
            "policy_kwargs": {"net_arch": [16], "features_extractor_kwargs": {"rectangles": 0}},
        },
        max_episode_steps=12,
        eval_episodes=0,
        progress=False,
    )


def _rounds_without_time(run_dir: Path) -> list[dict]:
    with (run_dir / "dagger.csv").open(newline="") as fh:
        return [{k: v for k, v in row.items() if k != "wall_time_s"} for row in csv.DictReader(fh)]


def test_a_stopped_dagger_run_resumes_after_its_last_finished_round(tmp_path, monkeypatch):
    monkeypatch.setattr(dagger, "ReplanningLabeller", CountingLabeller)
    train(_dagger_config(tmp_path, "whole"))

    fits = []
    fit = dagger.fit_policy

    def fit_then_stop(*args, **kwargs):  # Ctrl-C during round 1's fit
        fits.append(1)
        if len(fits) == 2:
            raise KeyboardInterrupt
        return fit(*args, **kwargs)

    monkeypatch.setattr(dagger, "fit_policy", fit_then_stop)
    with pytest.raises(KeyboardInterrupt):
        train(_dagger_config(tmp_path, "stopped"))
    stopped = tmp_path / "stopped"
    assert json.loads((stopped / "rounds.json").read_text())["rounds"] == 1
    assert len(_rounds_without_time(stopped)) == 1

    resumed_fits = []

    def counted_fit(*args, **kwargs):
        resumed_fits.append(1)
        return fit(*args, **kwargs)

    monkeypatch.setattr(dagger, "fit_policy", counted_fit)
    train(_dagger_config(tmp_path, "stopped", resume=True))
    assert len(resumed_fits) == 2  # rounds 1 and 2: round 0 was kept, not run again
    whole = tmp_path / "whole"
    assert _rounds_without_time(stopped) == _rounds_without_time(whole)
    a, b = Transitions.load(whole / "data.npz"), Transitions.load(stopped / "data.npz")
    assert len(a) == len(b) and a.n_rounds == b.n_rounds == 3
    for name, array in a.arrays().items():
        np.testing.assert_array_equal(array, b.arrays()[name], err_msg=name)
    weights = [load_model(run / "model.zip").policy.state_dict() for run in (whole, stopped)]
    for key, value in weights[0].items():
        assert value.equal(weights[1][key]), key


def test_resume_refuses_a_run_of_other_settings(tmp_path, monkeypatch):
    monkeypatch.setattr(dagger, "ReplanningLabeller", CountingLabeller)
    train(_dagger_config(tmp_path, "run"))
    changed = TrainConfig(**{**_dagger_config(tmp_path, "run", resume=True).__dict__, "seed": 1})
    with pytest.raises(ValueError, match="other settings: seed=0 there, 1 now"):
        make_run_dir(changed)
