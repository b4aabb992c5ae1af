"""One training run: what ``train.py`` calls.

One run = one folder ``<runs_dir>/<run_name>/`` holding

- ``args.json`` (the :class:`TrainConfig` of the run) and ``hyperparams.json`` (the env
  config and what was passed to the algorithm, after overrides),
- what the algorithm writes (:func:`agents.learning.rl.train_rl`,
  :func:`agents.learning.bc.train_bc`, :func:`agents.learning.dagger.train_dagger`),
  ``model.zip`` among it,
- ``eval.json``: the final evaluation, the model alone on held-out seeds through
  :func:`agents.evaluation.runner.evaluate` (what ``evaluate.py`` runs), summarised by
  :func:`agents.evaluation.records.summarize`,
- ``curve.png``: the training curve.

Seeds: see :mod:`agents.learning.envs`; the final and periodic evaluations use
``eval_seed + k``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.evaluation.records import summarize, to_jsonable
from agents.evaluation.runner import evaluate
from agents.learning.bc import BCConfig, train_bc
from agents.learning.dagger import DaggerConfig, train_dagger
from agents.learning.envs import EVAL_SEED_BASE, check_env_id, evaluation_seeds, make_env_config
from agents.learning.hyperparams import ALGOS, default_timesteps, get_hyperparams
from agents.learning.rl import RL_ALGOS, plot_training_curve, train_rl
from agents.policies.registry import AGENT_NAMES, LEARNED_AGENTS

__all__ = ["PERCEPTIONS", "STARTS", "TrainConfig", "TrainResult", "train"]

STARTS = ("near", "search")
PERCEPTIONS = ("ground_truth", "lidar")


@dataclass(frozen=True)
class TrainConfig:
    """One training run, validated on construction (``ValueError`` naming the field)."""

    algo: str = "sac-her"
    """sac-her, tqc-her (goal-conditioned, HER 'future' relabelling), ppo, bc, dagger."""
    env: str = "autopark/ParallelParking-v0"
    """Registered Gymnasium id of the environment."""
    seed: int = 0
    """Seed of the algorithm, the networks and the training env's first reset."""
    total_timesteps: int | None = None
    """Environment steps to train for; None: the algorithm's default budget."""
    run_name: str | None = None
    """Name of the run folder; None: f"{env}__{algo}__{seed}__{int(time.time())}" ('/' -> '-')."""
    runs_dir: str = "runs"
    """Folder under which the run folder is made."""
    start: str = "near"
    """Env start mode: 'near' (close to the slot) or 'search' (drive along the row first)."""
    perception: str = "ground_truth"
    """Env perception: 'ground_truth' (exact rectangles) or 'lidar' (the simulated HDL-32E)."""
    env_config: dict[str, Any] = field(default_factory=dict)
    """Further env config entries, e.g. ``{"localization_noise_m": 0.03}``."""
    hyperparams: dict[str, Any] = field(default_factory=dict)
    """Overrides of the algorithm's hyperparameters (:mod:`agents.learning.hyperparams`)."""
    max_episode_steps: int | None = None
    """Time limit of training episodes; None: the registry's."""
    n_envs: int | None = None
    """PPO: number of parallel envs (SubprocVecEnv when > 1); None: its hyperparameter."""
    init_from: str | None = None
    """SAC/TQC/PPO: a behaviour-cloning model whose policy starts the training."""
    demos: str | None = None
    """BC: a demonstration file (.npz, :class:`agents.learning.dataset.Transitions`);
    None: collected."""
    expert: str = "expert"
    """BC: registry name of the demonstrating agent."""
    eval_episodes: int = 20
    """Episodes of the final evaluation on held-out seeds."""
    eval_seed: int = EVAL_SEED_BASE
    """First held-out evaluation seed (episodes use eval_seed, eval_seed + 1, ...)."""
    eval_max_episode_steps: int | None = None
    """Time limit of evaluation episodes; None: the registry's (what evaluate.py uses)."""
    eval_freq: int = 10_000
    """SAC/TQC/PPO: steps between periodic evaluations (0: none); best_model.zip keeps the best."""
    eval_freq_episodes: int = 10
    """Episodes per periodic evaluation."""
    max_minutes: float | None = None
    """Stop training after this many wall-clock minutes (then save and evaluate as usual)."""
    checkpoint_minutes: float = 5.0
    """SAC/TQC/PPO: wall-clock minutes between checkpoints (0: none)."""
    threads: int = 1
    """torch threads."""
    device: str = "cpu"
    """torch device ('cpu', 'cuda', 'auto')."""
    progress: bool = True
    """Show progress."""

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"unknown algo {self.algo!r}; choose one of {list(ALGOS)}")
        check_env_id(self.env)
        if self.start not in STARTS:
            raise ValueError(f"start must be one of {STARTS}, got {self.start!r}")
        if self.perception not in PERCEPTIONS:
            raise ValueError(f"perception must be one of {PERCEPTIONS}, got {self.perception!r}")
        for name in ("env_config", "hyperparams"):
            if not isinstance(getattr(self, name), dict):
                raise ValueError(f"{name} must be a dict, got {getattr(self, name)!r}")
        for name in ("total_timesteps", "max_episode_steps", "eval_max_episode_steps", "n_envs"):
            value = getattr(self, name)
            if value is not None and value < 1:
                raise ValueError(f"{name} must be >= 1, got {value}")
        if self.eval_episodes < 0 or self.eval_freq < 0 or self.eval_freq_episodes < 1:
            raise ValueError("eval_episodes and eval_freq must be >= 0, eval_freq_episodes >= 1")
        if self.max_minutes is not None and self.max_minutes <= 0:
            raise ValueError(f"max_minutes must be > 0, got {self.max_minutes}")
        if self.checkpoint_minutes < 0:
            raise ValueError(f"checkpoint_minutes must be >= 0, got {self.checkpoint_minutes}")
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")
        if self.n_envs not in (None, 1) and self.algo != "ppo":
            raise ValueError(f"n_envs applies to ppo; {self.algo} trains on one env")
        if self.init_from is not None:
            if self.algo not in RL_ALGOS:
                raise ValueError(f"init_from applies to {', '.join(RL_ALGOS)}, not to {self.algo}")
            if not Path(self.init_from).is_file():
                raise ValueError(f"init_from: no such model file {self.init_from!r}")
        if self.demos is not None and self.algo != "bc":
            raise ValueError("demos applies to --algo bc only")
        demonstrators = [a for a in AGENT_NAMES if a not in LEARNED_AGENTS]
        if self.expert not in demonstrators:
            raise ValueError(f"expert must be one of {demonstrators}, got {self.expert!r}")
        self.algorithm_config()  # an unknown or bad hyperparameter fails here

    @property
    def timesteps(self) -> int:
        if self.total_timesteps is not None:
            return self.total_timesteps
        return default_timesteps(self.algo)

    def resolved_run_name(self) -> str:
        if self.run_name:
            return self.run_name
        return f"{self.env}__{self.algo}__{self.seed}__{int(time.time())}".replace("/", "-")

    def full_env_config(self) -> dict[str, Any]:
        """The env config of the run's envs (:func:`~agents.learning.envs.make_env_config`)."""
        return make_env_config(self.start, self.perception, self.env_config)

    def algorithm_config(self) -> dict[str, Any] | BCConfig | DaggerConfig:
        """The algorithm's hyperparameters: SB3 keyword arguments, or BC's / DAgger's config."""
        params = get_hyperparams(self.algo, self.env, self.hyperparams)
        if self.algo == "bc":
            return BCConfig.from_dict(params)
        if self.algo == "dagger":
            return DaggerConfig.from_dict(params)
        return params


@dataclass
class TrainResult:
    """What a run leaves behind."""

    run_dir: Path
    model_path: Path
    evaluation: dict[str, Any]
    wall_time_s: float
    timesteps: int


def _write_json(path: Path, value: Any) -> None:
    path.write_text(json.dumps(to_jsonable(value), indent=2) + "\n")


def train(config: TrainConfig) -> TrainResult:
    """Run one training as ``config`` says; write the run folder; return where things are."""
    import torch

    torch.set_num_threads(config.threads)
    env_config = config.full_env_config()
    params = config.algorithm_config()
    run_dir = Path(config.runs_dir) / config.resolved_run_name()
    run_dir.mkdir(parents=True, exist_ok=True)
    _write_json(run_dir / "args.json", dataclasses.asdict(config))
    _write_json(run_dir / "hyperparams.json", {"env_config": env_config, "hyperparams": params})
    t0 = time.monotonic()
    if isinstance(params, BCConfig):
        model, model_path, timesteps = train_bc(
            params,
            config.env,
            env_config,
            run_dir,
            seed=config.seed,
            expert=config.expert,
            demos=config.demos,
            device=config.device,
            progress=config.progress,
        )
    elif isinstance(params, DaggerConfig):
        model, model_path, timesteps = train_dagger(
            params,
            config.env,
            env_config,
            run_dir,
            seed=config.seed,
            device=config.device,
            progress=config.progress,
            max_episode_steps=config.max_episode_steps,
            eval_max_episode_steps=config.eval_max_episode_steps,
            max_minutes=config.max_minutes,
        )
    else:
        model, model_path, timesteps = train_rl(
            config.algo,
            config.env,
            env_config,
            params,
            run_dir,
            seed=config.seed,
            timesteps=config.timesteps,
            eval_seeds=evaluation_seeds(config.eval_seed, config.eval_freq_episodes),
            n_envs=config.n_envs,
            init_from=config.init_from,
            max_episode_steps=config.max_episode_steps,
            eval_freq=config.eval_freq,
            eval_max_episode_steps=config.eval_max_episode_steps,
            max_minutes=config.max_minutes,
            checkpoint_minutes=config.checkpoint_minutes,
            device=config.device,
            progress=config.progress,
        )
    wall = time.monotonic() - t0
    seeds = evaluation_seeds(config.eval_seed, config.eval_episodes)
    # By name and file, as evaluate.py builds the agent.
    records = evaluate(
        config.algo,
        config.env,
        env_config,
        seeds,
        model=model_path,
        max_steps=config.eval_max_episode_steps,
    )
    evaluation = {
        **summarize(records, include_series=False),
        "eval_seeds": seeds,
        "training_wall_time_s": round(wall, 1),
        "timesteps": timesteps,
    }
    _write_json(run_dir / "eval.json", evaluation)
    if config.algo in RL_ALGOS:  # BC and DAgger plot their own curves
        try:
            plot_training_curve(run_dir, run_dir / "curve.png")
        except ValueError as exc:  # no episode finished in a tiny run: no curve
            (run_dir / "curve.txt").write_text(f"no curve: {exc}\n")
    return TrainResult(run_dir, model_path, evaluation, wall, timesteps)
