"""evaluate.py checks each --model once, before any episode runs."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import autopark_env  # noqa: F401  (registers the envs)
from agents.evaluation import parallel
from agents.evaluation.runner import check_learned_agent
from agents.policies.sb3 import save_model

ROOT = Path(__file__).resolve().parents[2]
ENV_ID = "autopark/ParallelParking-v0"
CONFIG = {"start": "near", "perception": "ground_truth"}
ARGS = ["--env", ENV_ID, "--start", "near", "--perception", "ground_truth", "--no-progress"]


@pytest.fixture(scope="module")
def sac_files(tmp_path_factory):
    """A tiny SAC as a model file and as SB3's own zip."""
    from stable_baselines3 import SAC

    folder = tmp_path_factory.mktemp("models")
    env = gym.make(ENV_ID, config=CONFIG)
    sac = SAC("MultiInputPolicy", env, buffer_size=10, policy_kwargs={"net_arch": [8]}, seed=0)
    env.close()
    sac.save(folder / "sb3.zip")
    return save_model(sac, folder / "sac.zip"), folder / "sb3.zip"


@pytest.fixture
def evaluate_cli(monkeypatch):
    """evaluate.py's module, its episodes refused: a check must fail before them."""

    def no_episodes(*args, **kwargs):
        raise AssertionError("an episode ran")

    monkeypatch.setattr(parallel, "run_tasks", no_episodes)
    spec = importlib.util.spec_from_file_location("evaluate_checks_cli", ROOT / "evaluate.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--agent", "ppo"], "holds a sac-her model, not a ppo one"),
        (["--agent", "sac-her", "--env-config", "observation_rectangles=4"], "does not match"),
    ],
)
def test_a_wrong_model_is_one_usage_error_before_any_episode(
    sac_files, evaluate_cli, capsys, extra, message
):
    path, _ = sac_files
    with pytest.raises(SystemExit) as exit_:
        evaluate_cli.main([*ARGS, *extra, "--model", str(path)])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err


def test_a_foreign_sb3_zip_needs_trust_model(sac_files, evaluate_cli, capsys):
    _, foreign = sac_files
    with pytest.raises(SystemExit):
        evaluate_cli.main([*ARGS, "--agent", "sac-her", "--model", str(foreign)])
    assert "pickle-based Stable-Baselines3 zip" in capsys.readouterr().err
    # Trusted, it passes the checks (and loads in this process).
    check_learned_agent("sac-her", foreign, [ENV_ID], CONFIG, trust_model=True)
