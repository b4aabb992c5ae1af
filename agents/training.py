"""Training of the learned baselines: what ``train.py`` calls.

One run = one folder ``<runs_dir>/<run_name>/`` holding

- ``args.json`` (the :class:`TrainArgs` of the run) and ``hyperparams.json`` (what was passed
  to the algorithm, after overrides),
- ``tb/`` TensorBoard logs (``rollout/``, ``train/``, ``eval/``, ``time/`` prefixes),
- ``monitor.csv`` (every training episode: return, length, success; SB3's Monitor format),
- ``eval_curve.csv`` (periodic deterministic evaluation on held-out seeds),
- ``checkpoints/`` (time-based: every ``checkpoint_minutes``; the last three are kept),
  ``best_model.zip`` (best periodic evaluation),
- ``model.zip`` (the final model), ``eval.json`` (final evaluation on held-out seeds),
  ``curve.png`` (training curve).

Seeds: the training env is reset with ``seed`` (PPO's env ``i`` with ``seed + i``) and then
runs on; evaluation episodes use ``reset(seed=eval_seed + k)`` with ``eval_seed = 1_000_000``
by default, seeds no training env is ever reset with.
"""

from __future__ import annotations

import ast
import csv
import dataclasses
import inspect
import json
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.hyperparams import ALGOS, default_timesteps, get_hyperparams, parse_overrides

__all__ = [
    "TrainArgs",
    "TrainResult",
    "EVAL_SEED_BASE",
    "RL_OBS_KEYS",
    "train",
    "make_env",
    "make_env_config",
    "build_model",
    "load_model",
    "algo_class",
    "evaluate_model",
    "plot_training_curve",
    "field_docs",
    "check_env_id",
    "detect_algo",
    "init_policy_from",
    "make_vec_env",
]

EVAL_SEED_BASE = 1_000_000
"""First held-out evaluation seed: no training env is ever reset with a seed this large."""

RL_OBS_KEYS = ("observation", "achieved_goal", "desired_goal")
"""The observation keys the learned policies see (a ``lidar`` key, if exposed, is dropped)."""


@dataclass
class TrainArgs:
    """Arguments of one training run (``train.py`` parses them from the command line)."""

    algo: str = "sac-her"
    """Algorithm: sac-her, tqc-her (goal-conditioned, HER 'future' relabelling), ppo, bc, dagger."""
    env: str = "autopark/ParallelParking-v0"
    """Registered Gymnasium id of the environment."""
    seed: int = 0
    """Seed of the algorithm, the networks and the training env's first reset."""
    total_timesteps: int | None = None
    """Environment steps to train for; default: the budget in agents/hyperparams.py."""
    run_name: str | None = None
    """Name of the run folder; default f"{env_id}__{algo}__{seed}__{int(time.time())}" ('/' -> '-')."""
    runs_dir: str = "runs"
    """Folder under which the run folder is made."""
    start: str = "near"
    """Env start mode: 'near' (close to the slot) or 'search' (drive along the row first)."""
    perception: str = "ground_truth"
    """Env perception: 'ground_truth' (exact rectangles) or 'lidar' (the simulated HDL-32E)."""
    env_config: list[str] = field(default_factory=list)
    """Further env config entries KEY=VALUE (repeatable), e.g. localization_noise_m=0.03."""
    max_episode_steps: int | None = None
    """Time limit of training episodes (evaluation keeps the registry's); default: registry's."""
    n_envs: int | None = None
    """PPO: number of parallel envs (SubprocVecEnv when > 1); default from hyperparams."""
    init_from: str | None = None
    """A behaviour-cloning model (train.py --algo bc) whose policy starts SAC/TQC/PPO."""
    demos: str | None = None
    """BC: an expert demonstration file (.npz, see agents/imitation.py); collected if absent."""
    expert: str = "expert"
    """BC and DAgger: registry name of the demonstrating (labelling) agent."""
    eval_episodes: int = 20
    """Episodes of the final deterministic evaluation on held-out seeds."""
    eval_seed: int = EVAL_SEED_BASE
    """First held-out evaluation seed (episodes use eval_seed, eval_seed + 1, ...)."""
    eval_max_episode_steps: int | None = None
    """Time limit of evaluation episodes; default: the registry's (what evaluate.py uses)."""
    eval_freq: int = 10_000
    """Steps between periodic evaluations (0: none); best_model.zip keeps the best."""
    eval_freq_episodes: int = 10
    """Episodes per periodic evaluation."""
    max_minutes: float | None = None
    """Stop training after this many wall-clock minutes (then save and evaluate as usual)."""
    checkpoint_minutes: float = 5.0
    """Wall-clock minutes between checkpoints (0: none)."""
    config: list[str] = field(default_factory=list)
    """Hyperparameter overrides KEY=VALUE (repeatable; values are Python literals)."""
    threads: int = 1
    """torch threads (the machines are shared: 1 unless you own the machine)."""
    device: str = "cpu"
    """torch device ('cpu', 'cuda', 'auto')."""
    progress: bool = True
    """Show a progress bar."""
    sweep: bool = False
    """Run a Ray Tune sweep over --sweep-seeds x --sweep-grid instead of one run (needs .[ray])."""
    sweep_seeds: list[int] = field(default_factory=list)
    """Sweep: seeds to run (default: just --seed)."""
    sweep_grid: list[str] = field(default_factory=list)
    """Sweep: KEY=V1,V2,... grid over hyperparameters (repeatable; values are Python literals)."""
    ray_address: str | None = None
    """Sweep: Ray cluster address ('auto', 'ray://host:10001'); default: a local Ray."""
    sweep_cpus_per_trial: float = 1.0
    """Sweep: CPUs Ray reserves per trial."""

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; choose one of {list(ALGOS)}")
        if self.total_timesteps is not None and self.total_timesteps < 1:
            raise ValueError(f"total_timesteps must be >= 1, got {self.total_timesteps}")
        if self.start not in ("near", "search"):
            raise ValueError(f"start must be 'near' or 'search', got {self.start!r}")
        if self.perception not in ("ground_truth", "lidar"):
            raise ValueError(
                f"perception must be 'ground_truth' or 'lidar', got {self.perception!r}"
            )
        if self.n_envs is not None and self.n_envs < 1:
            raise ValueError(f"n_envs must be >= 1, got {self.n_envs}")
        if self.eval_episodes < 0 or self.eval_freq < 0 or self.eval_freq_episodes < 1:
            raise ValueError("eval_episodes and eval_freq must be >= 0, eval_freq_episodes >= 1")
        if self.max_minutes is not None and self.max_minutes <= 0:
            raise ValueError(f"max_minutes must be > 0, got {self.max_minutes}")
        if self.checkpoint_minutes < 0:
            raise ValueError(f"checkpoint_minutes must be >= 0, got {self.checkpoint_minutes}")
        if self.max_episode_steps is not None and self.max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {self.max_episode_steps}")
        if self.eval_max_episode_steps is not None and self.eval_max_episode_steps < 1:
            raise ValueError(
                f"eval_max_episode_steps must be >= 1, got {self.eval_max_episode_steps}"
            )
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")
        if self.init_from is not None:
            if self.algo in ("bc", "dagger"):
                raise ValueError(
                    f"init_from applies to sac-her, tqc-her and ppo, not to {self.algo}"
                )
            if not Path(self.init_from).is_file():
                raise ValueError(f"init_from: no such model file {self.init_from!r}")
        if self.demos is not None and self.algo != "bc":
            raise ValueError("demos applies to --algo bc only")
        # Parse once here so a malformed override fails before anything is built.
        parse_overrides(self.config)
        parse_overrides(self.env_config)

    @property
    def timesteps(self) -> int:
        return (
            self.total_timesteps
            if self.total_timesteps is not None
            else default_timesteps(self.algo)
        )

    def resolved_run_name(self) -> str:
        if self.run_name:
            return self.run_name
        return f"{self.env}__{self.algo}__{self.seed}__{int(time.time())}".replace("/", "-")


@dataclass
class TrainResult:
    """What a run leaves behind."""

    run_dir: Path
    model_path: Path
    evaluation: dict[str, Any]
    wall_time_s: float
    timesteps: int


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass (the string literal after each field)."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = nxt.value.value.strip()
    return docs


# --------------------------------------------------------------------------------------
# Envs


def make_env_config(
    start: str = "near",
    perception: str = "ground_truth",
    extra: Sequence[str] | dict[str, Any] = (),
) -> dict[str, Any]:
    """The env config dict of a training run; RL agents act in ``"acceleration"`` mode."""
    config: dict[str, Any] = {
        "start": start,
        "perception": perception,
        "action_mode": "acceleration",
    }
    config.update(extra if isinstance(extra, dict) else parse_overrides(list(extra)))
    return config


def check_env_id(env_id: str) -> None:
    """Raise ``ValueError`` naming the registered ids if ``env_id`` is not one of them."""
    import gymnasium as gym

    import autopark_env  # noqa: F401  (registers the ids)

    if env_id not in gym.registry:
        known = sorted(k for k in gym.registry if k.startswith("autopark/"))
        raise ValueError(f"unknown env {env_id!r}; registered autopark envs: {known}")


def make_env(
    env_id: str,
    env_config: dict[str, Any],
    monitor_file: str | None = None,
    max_episode_steps: int | None = None,
):
    """One env for training: ``gym.make(env_id, config=env_config)``, RL keys only, Monitor.

    ``monitor_file``: SB3 Monitor CSV path (without ``.monitor.csv``); None: no file.
    ``max_episode_steps``: time limit instead of the registry's (None: the registry's).
    """
    import gymnasium as gym
    from gymnasium.wrappers import FilterObservation
    from stable_baselines3.common.monitor import Monitor

    import autopark_env  # noqa: F401

    kwargs: dict[str, Any] = {"config": dict(env_config)}
    if max_episode_steps is not None:
        kwargs["max_episode_steps"] = int(max_episode_steps)
    env = gym.make(env_id, **kwargs)
    extra = set(env.observation_space.spaces) - set(RL_OBS_KEYS)
    if extra:
        env = FilterObservation(env, list(RL_OBS_KEYS))
    return Monitor(env, filename=monitor_file, info_keywords=("is_success",))


def _env_factory(
    env_id: str, env_config: dict[str, Any], monitor_file: str | None, max_episode_steps: int | None
):
    def _make():
        return make_env(env_id, env_config, monitor_file, max_episode_steps)

    return _make


def make_vec_env(
    env_id: str,
    env_config: dict[str, Any],
    n_envs: int,
    seed: int,
    monitor_dir: Path | None,
    max_episode_steps: int | None = None,
):
    """``n_envs`` envs: a DummyVecEnv for one, a SubprocVecEnv (one process each) for more."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    fns = [
        _env_factory(
            env_id,
            env_config,
            str(monitor_dir / f"{i}") if monitor_dir is not None else None,
            max_episode_steps,
        )
        for i in range(n_envs)
    ]
    vec = DummyVecEnv(fns) if n_envs == 1 else SubprocVecEnv(fns, start_method="forkserver")
    vec.seed(seed)
    return vec


# --------------------------------------------------------------------------------------
# Models


def algo_class(algo: str):
    """The SB3 / sb3-contrib class of an algorithm name."""
    if algo == "sac-her":
        from stable_baselines3 import SAC

        return SAC
    if algo == "tqc-her":
        from sb3_contrib import TQC

        return TQC
    if algo == "ppo":
        from stable_baselines3 import PPO

        return PPO
    raise ValueError(f"no SB3 class for algo {algo!r}; choose sac-her, tqc-her or ppo")


def build_model(
    algo: str,
    env,
    hyperparams: dict[str, Any],
    seed: int,
    tensorboard_log: str | None = None,
    device: str = "cpu",
    verbose: int = 0,
):
    """Construct the SB3 model of ``algo`` on ``env`` (a VecEnv) from ``hyperparams``."""
    params = dict(hyperparams)
    policy = params.pop("policy", "MultiInputPolicy")
    params.pop("n_envs", None)
    cls = algo_class(algo)
    if algo in ("sac-her", "tqc-her"):
        from stable_baselines3 import HerReplayBuffer

        params["replay_buffer_class"] = HerReplayBuffer
    return cls(
        policy,
        env,
        seed=seed,
        tensorboard_log=tensorboard_log,
        device=device,
        verbose=verbose,
        **params,
    )


_CLASS_BY_POLICY_MODULE = {
    "stable_baselines3.sac.policies": "sac-her",
    "sb3_contrib.tqc.policies": "tqc-her",
    "stable_baselines3.common.policies": "ppo",
    "stable_baselines3.ppo.policies": "ppo",
}


def detect_algo(path: str | os.PathLike) -> str:
    """Which algorithm saved the SB3 zip at ``path`` ('sac-her', 'tqc-her' or 'ppo')."""
    from stable_baselines3.common.save_util import load_from_zip_file

    if not Path(path).is_file():
        raise FileNotFoundError(f"no such model file: {path}")
    data, _, _ = load_from_zip_file(path, load_data=True, device="cpu")
    policy_class = (data or {}).get("policy_class")
    module = getattr(policy_class, "__module__", "")
    if module not in _CLASS_BY_POLICY_MODULE:
        raise ValueError(f"{path}: not a SAC, TQC or PPO model (policy class from {module!r})")
    return _CLASS_BY_POLICY_MODULE[module]


def load_model(path: str | os.PathLike, algo: str | None = None, env=None, device: str = "cpu"):
    """Load a model saved by ``train.py`` (any algo, BC included: its zip is a SAC/TQC/PPO).

    ``algo``: 'sac-her', 'tqc-her', 'ppo', 'bc' or None (detected from the zip). Raises
    ``FileNotFoundError`` for a missing file. Use ``model.predict(obs, deterministic=True)``.
    """
    if not Path(path).is_file():
        raise FileNotFoundError(f"no such model file: {path}")
    if algo in (None, "bc", "dagger"):
        algo = detect_algo(path)
    kwargs: dict[str, Any] = {}
    if env is None and algo in ("sac-her", "tqc-her"):
        # A HerReplayBuffer cannot be rebuilt without the env, and prediction needs no
        # buffer: load with a plain one-transition buffer.
        kwargs = {"replay_buffer_class": None, "replay_buffer_kwargs": {}, "buffer_size": 1}
    return algo_class(algo).load(path, env=env, device=device, **kwargs)


def init_policy_from(model, source_path: str | os.PathLike) -> None:
    """Copy the policy (actor) weights of the BC model at ``source_path`` into ``model``.

    SAC/TQC: the actor (``latent_pi``, ``mu``, ``log_std``); PPO: the policy branch
    (``mlp_extractor.policy_net``, ``action_net``, ``log_std``). The critics stay fresh. The
    two must have the same observation/action spaces and network sizes; else ``ValueError``.
    """
    source = load_model(source_path)
    if hasattr(model, "actor") and getattr(model, "actor", None) is not None:
        if not hasattr(source, "actor"):
            raise ValueError(
                f"{source_path}: a PPO policy cannot start an off-policy actor; "
                "train the BC model with --config target='sac-her'"
            )
        try:
            model.actor.load_state_dict(source.actor.state_dict())
        except RuntimeError as exc:
            raise ValueError(f"{source_path}: actor does not match ({exc})") from None
        return
    if hasattr(source, "actor"):
        raise ValueError(
            f"{source_path}: an off-policy actor cannot start PPO; "
            "train the BC model with --config target='ppo'"
        )
    prefixes = (
        "mlp_extractor.policy_net.",
        "action_net.",
        "log_std",
        "pi_features_extractor.",
        "features_extractor.",
    )
    state = {k: v for k, v in source.policy.state_dict().items() if k.startswith(prefixes)}
    try:
        missing, unexpected = model.policy.load_state_dict(state, strict=False)
    except RuntimeError as exc:
        raise ValueError(f"{source_path}: policy does not match ({exc})") from None
    bad = [k for k in unexpected] + [k for k in missing if k.startswith(prefixes)]
    if bad:
        raise ValueError(f"{source_path}: policy does not match (keys {bad})")


# --------------------------------------------------------------------------------------
# Evaluation


def evaluate_model(
    model,
    env_id: str,
    env_config: dict[str, Any],
    seeds: Sequence[int],
    max_episode_steps: int | None = None,
) -> dict[str, Any]:
    """Deterministic episodes of ``model`` on ``reset(seed=s)`` for each seed.

    Returns ``success_rate``, ``collision_rate``, means of return, length and final errors,
    and ``episodes``: one dict per seed (seed, success, collision, return, steps,
    final_position_error_m, final_heading_error_deg).
    """
    env = make_env(env_id, env_config, max_episode_steps=max_episode_steps)
    episodes = []
    try:
        for seed in seeds:
            obs, info = env.reset(seed=int(seed))
            total, steps, done = 0.0, 0, False
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, info = env.step(action)
                total += float(reward)
                steps += 1
                done = terminated or truncated
            episodes.append(
                {
                    "seed": int(seed),
                    "success": bool(info.get("is_success", False)),
                    "collision": bool(info.get("collision", False)),
                    "return": total,
                    "steps": steps,
                    "final_position_error_m": float(info.get("position_error_m", math.nan)),
                    "final_heading_error_deg": float(info.get("heading_error_deg", math.nan)),
                }
            )
    finally:
        env.close()
    return summarize_episodes(episodes)


def summarize_episodes(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Rates and means over the episode dicts of :func:`evaluate_model`."""
    n = len(episodes)

    def mean(key: str) -> float:
        return float(np.mean([e[key] for e in episodes])) if n else math.nan

    return {
        "episodes_count": n,
        "success_rate": mean("success"),
        "collision_rate": mean("collision"),
        "mean_return": mean("return"),
        "mean_steps": mean("steps"),
        "mean_final_position_error_m": mean("final_position_error_m"),
        "mean_final_heading_error_deg": mean("final_heading_error_deg"),
        "episodes": episodes,
    }


def final_evaluation(
    model,
    model_path: Path,
    algo: str,
    env_id: str,
    env_config: dict[str, Any],
    seeds: Sequence[int],
    max_episode_steps: int | None = None,
) -> dict[str, Any]:
    """The final evaluation: ``agents.evaluation`` (the project's episode loop) if present."""
    try:
        from agents.evaluation import run_episode, summarize
    except ImportError:
        result = evaluate_model(model, env_id, env_config, seeds, max_episode_steps)
        result["evaluator"] = "agents.training.evaluate_model"
        return result
    records = [
        run_episode(
            env_id, env_config, algo, int(s), model=str(model_path), max_steps=max_episode_steps
        )
        for s in seeds
    ]
    summary = summarize(records, include_series=False)
    return {"evaluator": "agents.evaluation", **_jsonable(summary)}


def _jsonable(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _jsonable(dataclasses.asdict(value))
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else str(value)
    return value


# --------------------------------------------------------------------------------------
# Callbacks


def _callbacks(args: TrainArgs, run_dir: Path, env_id: str, env_config: dict[str, Any], total: int):
    from stable_baselines3.common.callbacks import BaseCallback

    class ProgressBar(BaseCallback):
        """A tqdm bar over environment steps."""

        def _on_training_start(self) -> None:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, unit="step", desc=run_dir.name[:40], mininterval=1.0)

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    class TimeCheckpoint(BaseCallback):
        """Save the model every ``minutes`` of wall-clock time; keep the last ``keep``."""

        def __init__(self, minutes: float, keep: int = 3):
            super().__init__()
            self.period_s = minutes * 60.0
            self.keep = keep
            self.saved: list[Path] = []

        def _on_training_start(self) -> None:
            self.last = time.monotonic()
            (run_dir / "checkpoints").mkdir(exist_ok=True)

        def _on_step(self) -> bool:
            if time.monotonic() - self.last >= self.period_s:
                self.last = time.monotonic()
                path = run_dir / "checkpoints" / f"model_{self.num_timesteps}_steps.zip"
                self.model.save(path)
                self.saved.append(path)
                while len(self.saved) > self.keep:
                    self.saved.pop(0).unlink(missing_ok=True)
            return True

    class PeriodicEval(BaseCallback):
        """Evaluate on held-out seeds every ``freq`` steps; log ``eval/``; keep the best."""

        def __init__(self, freq: int, episodes: int):
            super().__init__()
            self.freq = freq
            self.seeds = [args.eval_seed + k for k in range(episodes)]
            self.next_at = freq
            self.best: tuple[float, float] = (-math.inf, -math.inf)
            self.path = run_dir / "eval_curve.csv"

        def _on_training_start(self) -> None:
            with self.path.open("w", newline="") as fh:
                csv.writer(fh).writerow(
                    [
                        "timesteps",
                        "wall_time_s",
                        "success_rate",
                        "collision_rate",
                        "mean_return",
                        "mean_final_position_error_m",
                    ]
                )
            self.t0 = time.monotonic()

        def _on_step(self) -> bool:
            if self.num_timesteps < self.next_at:
                return True
            self.next_at += self.freq
            result = evaluate_model(
                self.model, env_id, env_config, self.seeds, args.eval_max_episode_steps
            )
            for key in (
                "success_rate",
                "collision_rate",
                "mean_return",
                "mean_final_position_error_m",
            ):
                self.logger.record(f"eval/{key}", result[key])
            with self.path.open("a", newline="") as fh:
                csv.writer(fh).writerow(
                    [
                        self.num_timesteps,
                        round(time.monotonic() - self.t0, 1),
                        result["success_rate"],
                        result["collision_rate"],
                        result["mean_return"],
                        result["mean_final_position_error_m"],
                    ]
                )
            score = (result["success_rate"], result["mean_return"])
            if score > self.best:
                self.best = score
                self.model.save(run_dir / "best_model.zip")
            return True

    class WallClockLimit(BaseCallback):
        """Stop ``learn`` once ``minutes`` of wall-clock time have passed."""

        def __init__(self, minutes: float):
            super().__init__()
            self.deadline = time.monotonic() + minutes * 60.0

        def _on_step(self) -> bool:
            return time.monotonic() < self.deadline

    callbacks: list[BaseCallback] = []
    if args.max_minutes is not None:
        callbacks.append(WallClockLimit(args.max_minutes))
    if args.progress:
        callbacks.append(ProgressBar())
    if args.checkpoint_minutes > 0:
        callbacks.append(TimeCheckpoint(args.checkpoint_minutes))
    if args.eval_freq > 0:
        callbacks.append(PeriodicEval(args.eval_freq, args.eval_freq_episodes))
    return callbacks


# --------------------------------------------------------------------------------------
# The run


def train(args: TrainArgs) -> TrainResult:
    """Run one training as ``args`` says; write the run folder; return where things are."""
    import torch

    check_env_id(args.env)
    torch.set_num_threads(args.threads)
    env_config = make_env_config(args.start, args.perception, args.env_config)
    overrides = parse_overrides(args.config)
    hyperparams = get_hyperparams(args.algo, args.env, overrides)
    run_dir = Path(args.runs_dir) / args.resolved_run_name()
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "args.json").write_text(json.dumps(dataclasses.asdict(args), indent=2) + "\n")
    (run_dir / "hyperparams.json").write_text(
        json.dumps({"env_config": env_config, "hyperparams": hyperparams}, indent=2, default=str)
        + "\n"
    )
    t0 = time.monotonic()
    if args.algo == "bc":
        from agents.imitation import train_bc_run

        model, model_path, timesteps = train_bc_run(args, hyperparams, env_config, run_dir)
    elif args.algo == "dagger":
        from agents.dagger import train_dagger_run

        model, model_path, timesteps = train_dagger_run(args, hyperparams, env_config, run_dir)
    else:
        model, model_path, timesteps = _train_rl(args, hyperparams, env_config, run_dir)
    wall = time.monotonic() - t0
    seeds = [args.eval_seed + k for k in range(args.eval_episodes)]
    evaluation = final_evaluation(
        model, model_path, args.algo, args.env, env_config, seeds, args.eval_max_episode_steps
    )
    evaluation["eval_seeds"] = seeds
    evaluation["training_wall_time_s"] = round(wall, 1)
    evaluation["timesteps"] = timesteps
    (run_dir / "eval.json").write_text(json.dumps(_jsonable(evaluation), indent=2) + "\n")
    if args.algo not in ("bc", "dagger"):  # these plot their own curves
        try:
            plot_training_curve(run_dir, run_dir / "curve.png")
        except ValueError as exc:  # no episode finished in a tiny run: no curve
            (run_dir / "curve.txt").write_text(f"no curve: {exc}\n")
    return TrainResult(run_dir, model_path, evaluation, wall, timesteps)


def _train_rl(
    args: TrainArgs, hyperparams: dict[str, Any], env_config: dict[str, Any], run_dir: Path
):
    n_envs = 1
    if args.algo == "ppo":
        n_envs = args.n_envs or int(hyperparams.get("n_envs", 1))
    elif args.n_envs not in (None, 1):
        raise ValueError(f"n_envs applies to ppo; {args.algo} trains on one env")
    monitor_dir = run_dir / "monitor"
    monitor_dir.mkdir(exist_ok=True)
    env = make_vec_env(args.env, env_config, n_envs, args.seed, monitor_dir, args.max_episode_steps)
    try:
        model = build_model(
            args.algo,
            env,
            hyperparams,
            args.seed,
            tensorboard_log=str(run_dir / "tb"),
            device=args.device,
        )
        if args.init_from:
            init_policy_from(model, args.init_from)
        total = args.timesteps
        callbacks = _callbacks(args, run_dir, args.env, env_config, total)
        model.learn(total_timesteps=total, callback=callbacks, tb_log_name="tb", progress_bar=False)
        model_path = run_dir / "model.zip"
        model.save(model_path)
        return model, model_path, int(model.num_timesteps)
    finally:
        env.close()


# --------------------------------------------------------------------------------------
# Curves


def _read_monitor(run_dir: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cumulative timesteps, returns, successes) of all training episodes, in time order."""
    rows = []
    for path in sorted((run_dir / "monitor").glob("*.monitor.csv")):
        with path.open() as fh:
            fh.readline()  # the JSON header line
            for row in csv.DictReader(fh):
                rows.append(
                    (
                        float(row["t"]),
                        int(row["l"]),
                        float(row["r"]),
                        float(row.get("is_success") in ("True", "1", "1.0")),
                    )
                )
    if not rows:
        raise ValueError(f"no finished training episode in {run_dir / 'monitor'}")
    rows.sort()
    lengths = np.array([r[1] for r in rows])
    return np.cumsum(lengths), np.array([r[2] for r in rows]), np.array([r[3] for r in rows])


def plot_training_curve(run_dir: str | os.PathLike, out_png: str | os.PathLike) -> Path:
    """Plot episode return and success (training, rolling mean) and periodic evaluation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    steps, returns, successes = _read_monitor(run_dir)
    window = max(1, min(50, len(returns) // 5))
    kernel = np.ones(window) / window
    fig, (ax_r, ax_s) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ax_r.plot(steps, returns, alpha=0.3, color="tab:blue", lw=0.8)
    if len(returns) >= window:
        ax_r.plot(
            steps[window - 1 :],
            np.convolve(returns, kernel, "valid"),
            color="tab:blue",
            label=f"training (mean of {window})",
        )
    ax_r.set_ylabel("episode return")
    ax_s.plot(
        steps[window - 1 :],
        np.convolve(successes, kernel, "valid"),
        color="tab:blue",
        label=f"training (mean of {window})",
    )
    curve = run_dir / "eval_curve.csv"
    if curve.exists():
        with curve.open() as fh:
            rows = list(csv.DictReader(fh))
        if rows:
            t = [float(r["timesteps"]) for r in rows]
            ax_s.plot(
                t,
                [float(r["success_rate"]) for r in rows],
                "o-",
                color="tab:red",
                label="held-out eval (deterministic)",
            )
            ax_r.plot(
                t,
                [float(r["mean_return"]) for r in rows],
                "o-",
                color="tab:red",
                label="held-out eval (deterministic)",
            )
    ax_s.set_ylabel("success rate")
    ax_s.set_ylim(-0.05, 1.05)
    ax_s.set_xlabel("environment steps")
    for ax in (ax_r, ax_s):
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(run_dir.name, fontsize=9)
    fig.tight_layout()
    out = Path(out_png)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
