"""train.py, agents/learning/runs.py and rl.py: tiny training runs, reward consistency, reloads,
bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import autopark_env  # noqa: F401  (registers the envs)
from agents.cli import parse_overrides
from agents.learning.envs import make_env_config, make_vec_env
from agents.learning.hyperparams import get_hyperparams
from agents.learning.rl import build_model
from agents.learning.runs import TrainConfig
from agents.learning.sweeps import parse_grid
from agents.policies.registry import make_agent
from agents.policies.sb3 import load_model, save_model

ROOT = Path(__file__).resolve().parents[2]


pytestmark = pytest.mark.usefixtures("one_torch_thread")


ENV_ID = "autopark/ParallelParking-v0"

# 64 steps in episodes of at most 16, updates from step 32: HER has finished episodes to
# relabel, so the run exercises the whole update path, not just the warm-up.
TINY = [
    "--total-timesteps",
    "64",
    "--max-episode-steps",
    "16",
    "--eval-episodes",
    "1",
    "--eval-max-episode-steps",
    "10",
    "--eval-freq",
    "32",
    "--eval-freq-episodes",
    "1",
    "--checkpoint-minutes",
    "0",
    "--no-progress",
]
TINY_CONFIG = {
    "sac-her": ["--config", "learning_starts=32", "--config", "batch_size=16"],
    "tqc-her": ["--config", "learning_starts=32", "--config", "batch_size=16"],
    "ppo": [
        "--n-envs",
        "2",
        "--config",
        "n_steps=16",
        "--config",
        "batch_size=16",
        "--config",
        "n_epochs=1",
    ],
}


def run_train(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *argv],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.parametrize("algo", ["sac-her", "tqc-her", "ppo"])
def test_tiny_training_run_writes_a_loadable_model(tmp_path, algo):
    proc = run_train(
        "--algo",
        algo,
        "--env",
        ENV_ID,
        "--runs-dir",
        str(tmp_path),
        "--run-name",
        "run",
        *TINY,
        *TINY_CONFIG[algo],
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = tmp_path / "run"
    for name in ("args.json", "hyperparams.json", "model.zip", "eval.json", "eval_curve.csv"):
        assert (run / name).is_file(), name
    assert any((run / "tb").rglob("events.out.tfevents.*"))
    args = json.loads((run / "args.json").read_text())
    assert args["algo"] == algo and args["total_timesteps"] == 64
    evaluation = json.loads((run / "eval.json").read_text())
    assert evaluation["episodes_count"] == 1 and evaluation["eval_seeds"] == [1_000_000]
    assert 0.0 <= evaluation["success_rate"] <= 1.0
    assert evaluation["timesteps"] >= 64
    assert evaluation["episodes"][0]["agent"] == algo and evaluation["episodes"][0]["steps"] <= 10
    curve = (run / "eval_curve.csv").read_text().strip().splitlines()
    assert curve[0] == "timesteps,wall_time_s,success_rate,collision_rate," + (
        "median_final_position_error_m"
    )
    assert len(curve) >= 2  # evaluated at step 32 at least
    assert (run / "best_model.zip").is_file()
    # The project's loader (what evaluate.py --agent ALGO --model PATH uses) reads it.
    env = gym.make(ENV_ID, config=make_env_config())
    agent = make_agent(
        algo,
        action_space=env.action_space,
        observation_space=env.observation_space,
        model=run / "model.zip",
    )
    obs, _ = env.reset(seed=3)
    action, _ = agent.predict(obs, deterministic=True)
    assert env.action_space.contains(np.asarray(action, dtype=np.float32))


def test_a_curriculum_run_chooses_no_best_model_before_its_last_level(tmp_path):
    # 64 steps cannot climb the ladder: the periodic evaluations are made (the curve) but
    # none competes for best_model.zip (agents.learning.rl.PeriodicEvaluation).
    proc = run_train(
        "--algo", "sac-her", "--env", ENV_ID, "--runs-dir", str(tmp_path), "--run-name", "run",
        "--curriculum", *TINY, *TINY_CONFIG["sac-her"],
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = tmp_path / "run"
    assert len((run / "eval_curve.csv").read_text().strip().splitlines()) >= 2
    assert (run / "curriculum.csv").is_file() and (run / "model.zip").is_file()
    assert not (run / "best_model.zip").exists()


def test_default_run_name_follows_the_cleanrl_pattern():
    args = TrainConfig(algo="ppo", env=ENV_ID, seed=7)
    name = args.resolved_run_name()
    env_part, algo, seed, stamp = name.split("__")
    assert env_part == ENV_ID.replace("/", "-") and algo == "ppo" and seed == "7"
    assert stamp.isdigit()


def test_compute_reward_batched_equals_the_step_rewards():
    """The HER contract: relabelling recomputes the rewards the env gave, in a batch."""
    vec = make_vec_env(ENV_ID, make_env_config(), 1, seed=5, monitor_dir=None)
    rng = np.random.default_rng(0)
    achieved, desired, infos, rewards = [], [], [], []
    obs = vec.reset()
    for _ in range(60):
        action = rng.uniform(-1.0, 1.0, (1, 2)).astype(np.float32)
        new_obs, reward, done, info = vec.step(action)
        if done[0]:  # the VecEnv already reset: the step's goals are in terminal_observation
            final = info[0]["terminal_observation"]
            achieved.append(final["achieved_goal"])
            desired.append(final["desired_goal"])
        else:
            achieved.append(new_obs["achieved_goal"][0])
            desired.append(new_obs["desired_goal"][0])
        infos.append(info[0])
        rewards.append(reward[0])
        obs = new_obs
    del obs
    # Exactly how SB3's HerReplayBuffer calls it (through the VecEnv and the wrappers).
    batched = vec.env_method(
        "compute_reward",
        np.array(achieved),
        np.array(desired),
        np.array(infos, dtype=object),
        indices=[0],
    )[0]
    np.testing.assert_allclose(batched, np.array(rewards), rtol=1e-5, atol=1e-5)
    # A relabelled goal equal to the achieved one is the best goal reward there is.
    relabelled = vec.env_method(
        "compute_reward",
        np.array(achieved),
        np.array(achieved),
        np.array(infos, dtype=object),
        indices=[0],
    )[0]
    assert np.all(relabelled >= batched - 1e-9)
    vec.close()


def test_saved_model_reloads_and_gives_the_same_actions(tmp_path):
    vec = make_vec_env(ENV_ID, make_env_config(), 1, seed=1, monitor_dir=None, max_episode_steps=10)
    params = get_hyperparams(
        "sac-her", ENV_ID, {"learning_starts": 20, "batch_size": 8, "buffer_size": 500}
    )
    model = build_model("sac-her", vec, params, seed=1)
    model.learn(total_timesteps=40)
    env = gym.make(ENV_ID, config=make_env_config(), max_episode_steps=30)
    observations = []
    obs, _ = env.reset(seed=11)
    for _ in range(20):
        observations.append(obs)
        obs, *_ = env.step(env.action_space.sample())
    before = [model.predict(o, deterministic=True)[0] for o in observations]
    save_model(model, tmp_path / "m.zip")
    vec.close()
    reloaded = load_model(tmp_path / "m.zip")
    assert type(reloaded).__name__ == "SAC"
    after = [reloaded.predict(o, deterministic=True)[0] for o in observations]
    np.testing.assert_array_equal(np.array(before), np.array(after))
    # The actions depend on the observation (a constant policy would pass the above).
    assert np.ptp(np.array(after), axis=0).max() > 0


def _load_train_script():
    import importlib.util

    spec = importlib.util.spec_from_file_location("train_script", ROOT / "train.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclass resolves its annotations there
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--algo", "dqn"], "invalid choice: 'dqn'"),
        (["--env", "autopark/NoSuchParking-v0"], "unknown env 'autopark/NoSuchParking-v0'"),
    ],
)
def test_bad_arguments_exit_with_a_clear_message(argv, message, tmp_path):
    proc = run_train(*argv, "--runs-dir", str(tmp_path), timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not any(tmp_path.iterdir())  # nothing was started


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--init-from", "no/such/model.zip"], "no such model file"),
        (["--algo", "bc", "--init-from", "x.zip"], "init_from applies to sac-her"),
        (["--config", "learning_rat=1e-3"], "unknown hyperparameter 'learning_rat'"),
        (["--config", "oops"], "KEY=VALUE"),
        (["--perception", "radar"], "invalid choice: 'radar'"),
        (["--total-timesteps", "0"], "total_timesteps must be >= 1"),
        (["--sweep", "--sweep-grid", "gamm=0.9,0.95"], "unknown hyperparameter 'gamm'"),
        (["--algo", "dagger", "--config", "rouns=3"], "unknown DaggerConfig key(s) ['rouns']"),
        (["--algo", "dagger", "--config", "loss=huber"], "DaggerConfig.loss must be one of"),
        (["--algo", "bc", "--config", "target='dqn'"], "BCConfig.target must be one of"),
        (["--algo", "bc", "--expert", "sac-her"], "expert must be one of"),
        (["--algo", "ppo", "--demos", "d.npz"], "demos applies to --algo bc only"),
        (["--algo", "sac-her", "--n-envs", "2"], "n_envs applies to ppo"),
        (["--curriculum-starts", "drive-out"], "curriculum_starts applies with --curriculum"),
        (["--curriculum", "--curriculum-starts", "far"], "invalid choice: 'far'"),
    ],
)
def test_more_bad_arguments_are_usage_errors(argv, message, capsys):
    """The same parser in-process (a subprocess each would cost a Python start-up)."""
    with pytest.raises(SystemExit) as exit_info:
        _load_train_script().parse_args(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err


def test_hyperparameter_overrides_and_grid_parsing():
    assert parse_overrides(["gamma=0.9", "policy_kwargs={'net_arch': [8]}", "x=future"]) == {
        "gamma": 0.9,
        "policy_kwargs": {"net_arch": [8]},
        "x": "future",
    }
    params = get_hyperparams("tqc-her", ENV_ID, {"gamma": 0.9})
    assert params["gamma"] == 0.9
    assert params["replay_buffer_kwargs"]["goal_selection_strategy"] == "future"
    assert get_hyperparams("tqc-her", ENV_ID)["gamma"] != 0.9  # the table is not mutated
    # A dict override merges into the table's: the extractor and its goal input stay.
    kwargs = {"policy_kwargs": {"features_extractor_kwargs": {"goal_rays": 8}}}
    policy = get_hyperparams("sac-her", ENV_ID, kwargs)["policy_kwargs"]
    default = get_hyperparams("sac-her", ENV_ID)["policy_kwargs"]
    assert policy["features_extractor_class"] is default["features_extractor_class"]
    assert policy["net_arch"] == default["net_arch"]
    assert policy["features_extractor_kwargs"] == {
        **default["features_extractor_kwargs"],
        "goal_rays": 8,
    }
    assert "goal_rays" not in default["features_extractor_kwargs"]
    with pytest.raises(ValueError, match="unknown algo"):
        get_hyperparams("a2c", ENV_ID)
    assert parse_grid(
        [
            "gamma=0.95,0.98",
            "policy_kwargs={'net_arch': [8]},{'net_arch': [16]}",
            "goal_selection_strategy=future,final",
        ]
    ) == {
        "gamma": [0.95, 0.98],
        "policy_kwargs": [{"net_arch": [8]}, {"net_arch": [16]}],
        "goal_selection_strategy": ["future", "final"],
    }
    with pytest.raises(ValueError, match="KEY=V1,V2"):
        parse_grid(["gamma"])


def test_sweep_without_ray_is_a_clear_usage_error(monkeypatch, capsys):
    train = _load_train_script()
    monkeypatch.setitem(sys.modules, "ray", None)  # "import ray" now raises ImportError
    with pytest.raises(SystemExit) as exit_info:
        train.parse_args(["--sweep", "--sweep-seeds", "0", "1"])
    assert exit_info.value.code == 2
    assert 'pip install -e ".[ray]"' in capsys.readouterr().err


def _write_run_files(run: Path, lengths: list[int], eval_steps: list[int]) -> None:
    (run / "monitor").mkdir(parents=True)
    rows = "".join(f"-1.0,{n},{k + 1.0},False\n" for k, n in enumerate(lengths))
    (run / "monitor" / "0.monitor.csv").write_text('#{"t_start": 0}\nr,l,t,is_success\n' + rows)
    lines = "".join(f"{s},1.0,0.5,0.1,0.2\n" for s in eval_steps)
    (run / "eval_curve.csv").write_text(
        "timesteps,wall_time_s,success_rate,collision_rate,median_final_position_error_m\n" + lines
    )


def test_training_curve_draws_a_demo_runs_evaluations_after_its_prefill(tmp_path, monkeypatch):
    """``learn``'s step counter starts after the prefill episodes that the monitor counts, so
    the periodic evaluations sit ``prefill.json``'s steps later on the monitor's axis."""
    import agents.learning.rl as rl

    drawn = {}

    def capture(panels, out_png, title=""):
        drawn[title] = panels
        return Path(out_png)

    monkeypatch.setattr(rl, "plot_curves", capture)
    for name, prefill in (("plain", None), ("demo", 700)):
        run = tmp_path / name
        _write_run_files(run, [100] * 20, [500, 1000])
        if prefill is not None:
            (run / "prefill.json").write_text(json.dumps({"episodes": 7, "steps": prefill}))
        rl.plot_training_curve(run, run / "curve.png")
    for name, offset in (("plain", 0.0), ("demo", 700.0)):
        evaluation = drawn[name][1].lines[-1]
        assert evaluation.label == "periodic evaluation"
        assert list(evaluation.x) == [500.0 + offset, 1000.0 + offset]
        assert drawn[name][0].lines[0].x[-1] == 2000  # the monitor's own axis, unshifted
