"""Reinforcement learning with Stable-Baselines3: SAC / TQC + HER and PPO, and SAC + HER
from a clone with a behaviour-cloning term (``sac-her-demo``, :mod:`agents.learning.sac_bc`).

:func:`train_rl` builds the model of the algorithm from its hyperparameters
(:mod:`agents.learning.hyperparams`), optionally starts its policy from a BC clone
(:func:`init_policy_from`; ``sac-her-demo``: :mod:`agents.learning.finetune`), and trains it on vectorised training envs with the callbacks:
a progress bar, time-based checkpoints, a periodic deterministic evaluation on the
run's validation seeds (``eval_curve.csv``, ``best_model.zip``) and a wall-clock limit. Training episodes go
to SB3 ``Monitor`` files; :func:`plot_training_curve` draws them with the evaluation curve.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from agents.evaluation.plots import Line, Panel, plot_curves
from agents.evaluation.records import summarize
from agents.evaluation.runner import evaluate
from agents.files import write_csv, write_json
from agents.learning.curriculum import CURRICULA, Curriculum
from agents.learning.envs import make_vec_env
from agents.learning.finetune import CriticWarmup, prefill_replay_buffer, start_from_clone
from agents.learning.hyperparams import DEMO_KEYS
from agents.learning.sac_bc import SACBC
from agents.policies.sb3 import SB3Agent, algo_class, load_model, save_model
from autopark_env.config import EnvConfig

__all__ = [
    "PeriodicEvaluation",
    "ProgressBar",
    "RL_ALGOS",
    "TimeCheckpoint",
    "WallClockLimit",
    "build_model",
    "init_policy_from",
    "plot_training_curve",
    "read_monitor",
    "train_rl",
]

RL_ALGOS = ("sac-her", "tqc-her", "ppo", "sac-her-demo")
"""The algorithms :func:`train_rl` trains."""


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
    params = {k: v for k, v in hyperparams.items() if k not in DEMO_KEYS}
    policy = params.pop("policy", "MultiInputPolicy")
    params.pop("n_envs", None)
    if algo in ("sac-her", "tqc-her", "sac-her-demo"):
        from stable_baselines3 import HerReplayBuffer

        params["replay_buffer_class"] = HerReplayBuffer
    cls = SACBC if algo == "sac-her-demo" else algo_class(algo)
    return cls(
        policy,
        env,
        seed=seed,
        tensorboard_log=tensorboard_log,
        device=device,
        verbose=verbose,
        **params,
    )


def init_policy_from(model, source_path: str | os.PathLike, trust: bool = False) -> None:
    """Copy the policy (actor) weights of the BC model at ``source_path`` into ``model``.

    SAC/TQC: the actor (``latent_pi``, ``mu``, ``log_std``); PPO: the policy branch
    (``mlp_extractor.policy_net``, ``action_net``, ``log_std``). The critics stay fresh. The
    two must have the same observation/action spaces and network sizes; else ``ValueError``.
    ``trust``: the source may be a pickle-based SB3 zip (:func:`~agents.policies.sb3.load_model`).
    """
    source = load_model(source_path, trust=trust)
    if getattr(model, "actor", None) is not None:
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
    bad = list(unexpected) + [k for k in missing if k.startswith(prefixes)]
    if bad:
        raise ValueError(f"{source_path}: policy does not match (keys {bad})")


# --------------------------------------------------------------------------------------
# Callbacks


class ProgressBar(BaseCallback):
    """A tqdm bar over environment steps."""

    def __init__(self, total: int, desc: str = "") -> None:
        super().__init__()
        self.total = total
        self.desc = desc

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self.bar = tqdm(total=self.total, unit="step", desc=self.desc[:40], mininterval=1.0)

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


class TimeCheckpoint(BaseCallback):
    """Save the model to ``folder`` every ``minutes`` of wall-clock time; keep the last ``keep``.

    Each is a project model file (:func:`~agents.policies.sb3.save_model`): the policy, to
    evaluate or warm-start from, not the optimisers' state SB3 would resume training with.
    """

    def __init__(self, folder: Path, minutes: float, keep: int = 3) -> None:
        super().__init__()
        self.folder = Path(folder)
        self.period_s = minutes * 60.0
        self.keep = keep
        self.saved: list[Path] = []

    def _on_training_start(self) -> None:
        self.last = time.monotonic()
        self.folder.mkdir(parents=True, exist_ok=True)

    def _on_step(self) -> bool:
        if time.monotonic() - self.last >= self.period_s:
            self.last = time.monotonic()
            path = self.folder / f"model_{self.num_timesteps}_steps.zip"
            save_model(self.model, path)
            self.saved.append(path)
            while len(self.saved) > self.keep:
                self.saved.pop(0).unlink(missing_ok=True)
        return True


class PeriodicEvaluation(BaseCallback):
    """Every ``freq`` steps: the model alone on ``seeds`` (the evaluation's episodes).

    Logs ``eval/`` to TensorBoard, appends a row to ``run_dir/eval_curve.csv`` and saves
    ``run_dir/best_model.zip`` when the model is the best so far: the higher success rate,
    then the lower median final position error. With ``selectable``, only evaluations made
    while ``selectable()`` is true compete: with a curriculum, those at its last level (the
    task the evaluation scores); a checkpoint from an earlier level was trained for looser
    tolerances (``docs/experiments.md``, TQC + HER). Without such an evaluation there is no
    ``best_model.zip``.
    """

    COLUMNS = (
        "timesteps",
        "wall_time_s",
        "success_rate",
        "collision_rate",
        "median_final_position_error_m",
    )

    def __init__(
        self,
        run_dir: Path,
        env_id: str,
        env_config: dict[str, Any],
        seeds: Sequence[int],
        freq: int,
        max_episode_steps: int | None = None,
        selectable: Callable[[], bool] | None = None,
    ) -> None:
        super().__init__()
        self.run_dir = Path(run_dir)
        self.selectable = selectable
        self.env_id = env_id
        self.env_config = env_config
        self.seeds = list(seeds)
        self.freq = freq
        self.max_episode_steps = max_episode_steps
        self.next_at = freq
        self.best = (-math.inf, -math.inf)
        self.path = self.run_dir / "eval_curve.csv"

    def _on_training_start(self) -> None:
        self.rows: list[list[Any]] = []
        write_csv(self.path, self.COLUMNS, self.rows)
        self.t0 = time.monotonic()

    def _on_step(self) -> bool:
        if self.num_timesteps < self.next_at:
            return True
        self.next_at += self.freq
        records = evaluate(
            SB3Agent(self.model),
            self.env_id,
            self.env_config,
            self.seeds,
            max_steps=self.max_episode_steps,
        )
        summary = summarize(records, include_series=False)
        error = summary["final_position_error_m"]["median"]
        row = {
            "timesteps": self.num_timesteps,
            "wall_time_s": round(time.monotonic() - self.t0, 1),
            "success_rate": summary["success_rate"],
            "collision_rate": summary["collision_rate"],
            "median_final_position_error_m": error,
        }
        for key in self.COLUMNS[2:]:
            self.logger.record(f"eval/{key}", math.nan if row[key] is None else row[key])
        self.rows.append([row[k] for k in self.COLUMNS])
        write_csv(self.path, self.COLUMNS, self.rows)  # the whole file, atomically
        score = (summary["success_rate"], -error if error is not None else -math.inf)
        if (self.selectable is None or self.selectable()) and score > self.best:
            self.best = score
            save_model(self.model, self.run_dir / "best_model.zip")
        return True


class WallClockLimit(BaseCallback):
    """Stop ``learn`` once ``minutes`` of wall-clock time have passed."""

    def __init__(self, minutes: float) -> None:
        super().__init__()
        self.deadline = time.monotonic() + minutes * 60.0

    def _on_step(self) -> bool:
        return time.monotonic() < self.deadline


# --------------------------------------------------------------------------------------
# The run


def train_rl(
    algo: str,
    env_id: str,
    env_config: dict[str, Any],
    hyperparams: dict[str, Any],
    run_dir: Path,
    *,
    seed: int,
    timesteps: int,
    eval_seeds: Sequence[int],
    n_envs: int | None = None,
    init_from: str | os.PathLike | None = None,
    trust_model: bool = False,
    max_episode_steps: int | None = None,
    eval_freq: int = 10_000,
    eval_max_episode_steps: int | None = None,
    max_minutes: float | None = None,
    checkpoint_minutes: float = 5.0,
    device: str = "cpu",
    progress: bool = True,
    curriculum: bool = False,
    curriculum_starts: str = "near",
):
    """Train ``algo`` (sac-her, tqc-her, ppo) for ``timesteps`` env steps; save ``model.zip``.

    :param env_config: the training env config (acceleration mode)
    :param hyperparams: :func:`~agents.learning.hyperparams.get_hyperparams`'s
    :param run_dir: gets ``tb/``, ``monitor/``, ``checkpoints/``, ``eval_curve.csv``,
        ``best_model.zip`` and ``model.zip``
    :param seed: the algorithm's and the training envs' (env ``i`` is reset with ``seed + i``)
    :param eval_seeds: the episodes of each periodic evaluation (every ``eval_freq`` steps;
        0: none), with the time limit ``eval_max_episode_steps`` (None: the registry's)
    :param n_envs: PPO's number of envs (None: its hyperparameter); the others train on one
    :param init_from: a BC model whose policy starts this one (:func:`init_policy_from`);
        ``sac-her-demo`` (required): the clone, actor and demonstrator, then prefill and
        critic warm-up (:mod:`agents.learning.finetune`, ``prefill.json``)
    :param trust_model: ``init_from`` may be a pickle-based SB3 zip (it can run code)
    :param max_episode_steps: time limit of the training episodes (None: the registry's)
    :param max_minutes: stop after this much wall-clock time (then save as usual)
    :param checkpoint_minutes: wall-clock minutes between checkpoints (0: none)
    :param curriculum: train along a ladder of :data:`agents.learning.curriculum.CURRICULA`
        (writes ``curriculum.csv``); the periodic evaluation keeps ``env_config``'s tolerances
    :param curriculum_starts: that ladder: ``"near"`` (tolerances and near-start offsets) or
        ``"drive-out"`` (first starts along the slot's drive-out, a reverse curriculum)
    :return: ``(model, model_path, timesteps trained)``
    """
    if algo not in RL_ALGOS:
        raise ValueError(f"train_rl trains {RL_ALGOS}, not {algo!r}")
    if algo == "sac-her-demo" and init_from is None:
        raise ValueError("sac-her-demo starts from a clone: give init_from (--init-from)")
    n_envs = (n_envs or int(hyperparams.get("n_envs", 1))) if algo == "ppo" else 1
    monitor_dir = run_dir / "monitor"
    monitor_dir.mkdir(exist_ok=True)
    if curriculum_starts not in CURRICULA:
        raise ValueError(
            f"curriculum_starts must be one of {list(CURRICULA)}, got {curriculum_starts!r}"
        )
    levels = CURRICULA[curriculum_starts]
    # The training envs need the drive-out wrapper when the ladder sets drive-out starts.
    drive_out = curriculum and any(level.drive_out is not None for level in levels)
    env = make_vec_env(env_id, env_config, n_envs, seed, monitor_dir, max_episode_steps, drive_out)
    try:
        model = build_model(
            algo, env, hyperparams, seed, tensorboard_log=str(run_dir / "tb"), device=device
        )
        callbacks: list[BaseCallback] = []
        if algo == "sac-her-demo":
            start_from_clone(model, init_from, hyperparams["initial_action_std"], trust_model)
            model.set_demonstrator(model.actor)  # the clone, frozen
            steps = prefill_replay_buffer(model, hyperparams["prefill_episodes"])
            write_json(
                run_dir / "prefill.json",
                {"episodes": hyperparams["prefill_episodes"], "steps": steps},
            )
            callbacks.append(CriticWarmup(hyperparams["critic_warmup_steps"]))
        elif init_from is not None:
            init_policy_from(model, init_from, trust=trust_model)
        if max_minutes is not None:
            callbacks.append(WallClockLimit(max_minutes))
        if progress:
            callbacks.append(ProgressBar(timesteps, run_dir.name))
        if checkpoint_minutes > 0:
            callbacks.append(TimeCheckpoint(run_dir / "checkpoints", checkpoint_minutes))
        ladder = (
            Curriculum(EnvConfig.from_dict(env_config), run_dir, levels) if curriculum else None
        )
        if ladder is not None:
            callbacks.append(ladder)
        if eval_freq > 0:
            callbacks.append(
                PeriodicEvaluation(
                    run_dir,
                    env_id,
                    env_config,
                    eval_seeds,
                    eval_freq,
                    eval_max_episode_steps,
                    selectable=None if ladder is None else lambda: ladder.at_last_level,
                )
            )
        model.learn(total_timesteps=timesteps, callback=callbacks, tb_log_name="tb")
        model_path = save_model(model, run_dir / "model.zip")
        return model, model_path, int(model.num_timesteps)
    finally:
        env.close()


# --------------------------------------------------------------------------------------
# Curves


def read_monitor(run_dir: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cumulative timesteps, returns, successes) of a run's training episodes, in time order."""
    run_dir = Path(run_dir)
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
    """Episode return and success of training (rolling means) and the periodic evaluation,
    against the environment steps of the run's monitor.

    A ``sac-her-demo`` run's monitor counts its prefill episodes (``prefill.json``) before
    ``learn``, whose step counter (the periodic evaluation's ``timesteps``) starts at 0 after
    them: the evaluations are drawn ``prefill.json``'s steps later, on the monitor's axis."""
    run_dir = Path(run_dir)
    steps, returns, successes = read_monitor(run_dir)
    prefill = run_dir / "prefill.json"
    offset = float(json.loads(prefill.read_text())["steps"]) if prefill.exists() else 0.0
    window = max(1, min(50, len(returns) // 5))
    kernel = np.ones(window) / window
    label = f"training (mean of {window})"
    x = steps[window - 1 :]
    success_lines = [Line(label, x, np.convolve(successes, kernel, "valid"))]
    curve = run_dir / "eval_curve.csv"
    if curve.exists():
        with curve.open() as fh:
            rows = list(csv.DictReader(fh))
        if rows:
            success_lines.append(
                Line(
                    "periodic evaluation",
                    [float(r["timesteps"]) + offset for r in rows],
                    [float(r["success_rate"]) for r in rows],
                    "o-",
                )
            )
    panels = [
        Panel("episode return", [Line(label, x, np.convolve(returns, kernel, "valid"))]),
        Panel("success rate", success_lines, xlabel="environment steps", ylim=(-0.05, 1.05)),
    ]
    return plot_curves(panels, out_png, title=run_dir.name)
