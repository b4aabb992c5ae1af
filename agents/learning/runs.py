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

Every file is written atomically (:mod:`agents.files`). A run folder belongs to one run:
it is made only where none exists (:func:`make_run_dir`), and a run with ``resume``
continues an existing one (:data:`RESUMABLE`) whose ``args.json`` agrees on
:data:`RUN_KEYS`. Every config and env config key is checked when the :class:`TrainConfig`
is made, before any folder.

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
from agents.files import write_json, write_text
from agents.learning.bc import BCConfig, train_bc
from agents.learning.curriculum import CURRICULA
from agents.learning.dagger import DaggerConfig, train_dagger
from agents.learning.envs import (
    EVAL_SEED_BASE,
    check_env_id,
    evaluation_seeds,
    make_env_config,
    validation_seeds,
)
from agents.learning.finetune import clone_policy_kwargs
from agents.learning.hyperparams import ALGOS, default_timesteps, get_hyperparams
from agents.learning.rl import RL_ALGOS, plot_training_curve, train_rl
from agents.policies.registry import AGENT_NAMES, LEARNED_AGENTS
from agents.policies.sb3 import check_model_format
from autopark_env.config import EnvConfig

__all__ = [
    "PERCEPTIONS",
    "RESUMABLE",
    "RUN_KEYS",
    "STARTS",
    "TrainConfig",
    "TrainResult",
    "check_run_dir",
    "make_run_dir",
    "train",
]

STARTS = ("near", "search")
PERCEPTIONS = ("ground_truth", "lidar")

RESUMABLE = ("bc", "dagger")
"""Algorithms whose run ``resume`` continues."""

RUN_KEYS = (
    "algo",
    "env",
    "seed",
    "total_timesteps",
    "start",
    "perception",
    "env_config",
    "hyperparams",
    "max_episode_steps",
    "demos",
    "expert",
)
"""The fields of :class:`TrainConfig` a resumed run must share with the run it continues."""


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
    resume: bool = False
    """Continue the run in the existing folder --run-name (dagger: after its last finished
    round; bc: from its recorded demonstrations); without it an existing folder is refused."""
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
    """SAC/TQC/PPO: a behaviour-cloning model whose policy starts the training; sac-her-demo
    (required): the clone it starts from and is held near."""
    trust_model: bool = False
    """init_from: also load a pickle-based Stable-Baselines3 zip (loading one can run code it
    holds): only for files you trust."""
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
    """SAC/TQC/PPO: steps between periodic evaluations (0: none), on the run's validation
    seeds (:func:`~agents.learning.envs.validation_seeds`); best_model.zip keeps the best."""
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
    curriculum: bool = False
    """SAC/TQC/PPO: train from loose tolerances and near starts to the env's own
    (:mod:`agents.learning.curriculum`), one level stricter whenever 60 of the last 100
    training episodes succeed; evaluations use the env's own tolerances throughout."""
    curriculum_starts: str = "near"
    """The curriculum's starts: 'near' (offsets around the near start, loose to strict) or
    'drive-out' (a reverse curriculum: first along the slot's drive-out, nearest the goal
    first, then the env's own starts)."""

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
        if self.curriculum and self.algo not in RL_ALGOS:
            raise ValueError(f"curriculum applies to {', '.join(RL_ALGOS)}, not to {self.algo}")
        if self.curriculum_starts not in CURRICULA:
            raise ValueError(
                f"curriculum_starts must be one of {list(CURRICULA)}, "
                f"got {self.curriculum_starts!r}"
            )
        if self.curriculum_starts != "near" and not self.curriculum:
            raise ValueError("curriculum_starts applies with --curriculum")
        if self.init_from is not None:
            if self.algo not in RL_ALGOS:
                raise ValueError(f"init_from applies to {', '.join(RL_ALGOS)}, not to {self.algo}")
            if not Path(self.init_from).is_file():
                raise ValueError(f"init_from: no such model file {self.init_from!r}")
            try:
                check_model_format(self.init_from, trust=self.trust_model)
            except ValueError as exc:
                raise ValueError(f"init_from: {exc}") from None
        if self.algo == "sac-her-demo" and self.init_from is None:
            raise ValueError("init_from: sac-her-demo starts from a clone (--init-from PATH)")
        if self.demos is not None and self.algo != "bc":
            raise ValueError("demos applies to --algo bc only")
        demonstrators = [a for a in AGENT_NAMES if a not in LEARNED_AGENTS]
        if self.expert not in demonstrators:
            raise ValueError(f"expert must be one of {demonstrators}, got {self.expert!r}")
        self.algorithm_config()  # an unknown or bad hyperparameter fails here
        try:
            EnvConfig.from_dict(self.full_env_config())
        except ValueError as exc:
            raise ValueError(f"env_config: {exc}") from None
        if self.resume and not self.run_name:
            raise ValueError("resume needs the run_name of the run folder to continue")
        if self.resume and self.algo not in RESUMABLE:
            raise ValueError(
                f"resume is not possible for {self.algo}: a Stable-Baselines3 run keeps no "
                "replay buffer or optimiser state to go on from; start a new run"
            )

    @property
    def timesteps(self) -> int:
        if self.total_timesteps is not None:
            return self.total_timesteps
        return default_timesteps(self.algo)

    def resolved_run_name(self) -> str:
        """``run_name``, or the default name (a run folder taken already gets a suffix,
        :func:`make_run_dir`)."""
        if self.run_name:
            return self.run_name
        return f"{self.env}__{self.algo}__{self.seed}__{int(time.time())}".replace("/", "-")

    def full_env_config(self) -> dict[str, Any]:
        """The env config of the run's envs (:func:`~agents.learning.envs.make_env_config`)."""
        return make_env_config(self.start, self.perception, self.env_config)

    def algorithm_config(self) -> dict[str, Any] | BCConfig | DaggerConfig:
        """The algorithm's hyperparameters: SB3 keyword arguments, or BC's / DAgger's config."""
        params = get_hyperparams(self.algo, self.env, self.hyperparams)
        if self.algo == "sac-her-demo" and "policy_kwargs" not in self.hyperparams:
            # The clone's network and inputs, so that its actor transfers exactly.
            params["policy_kwargs"] = clone_policy_kwargs(self.init_from, self.trust_model)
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


def check_run_dir(config: TrainConfig) -> Path | None:
    """The folder of ``config.run_name``, checked before anything is trained (None for a
    default name, always new).

    ``ValueError``: the folder exists and ``config.resume`` is false; or ``resume`` and it
    is not a run folder, or its ``args.json`` differs in a field of :data:`RUN_KEYS`.
    """
    if not config.run_name:
        return None
    run_dir = Path(config.runs_dir) / config.run_name
    if run_dir.exists() and not config.resume:
        raise ValueError(
            f"run folder {str(run_dir)!r} exists: pass --resume to continue it, or another "
            "--run-name"
        )
    if config.resume:
        try:
            saved = json.loads((run_dir / "args.json").read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"resume: {str(run_dir)!r} is not a run folder ({exc})") from None
        now = json.loads(json.dumps(to_jsonable(dataclasses.asdict(config))))
        differ = [k for k in RUN_KEYS if saved.get(k) != now.get(k)]
        if differ:
            raise ValueError(
                f"resume: {str(run_dir)!r} is a run with other settings: "
                + "; ".join(f"{k}={saved.get(k)!r} there, {now.get(k)!r} now" for k in differ)
            )
    return run_dir


def make_run_dir(config: TrainConfig) -> Path:
    """Create the run folder (or, with ``resume``, check the existing one) and return it.

    A folder is created only if none exists (``mkdir`` without ``exist_ok``: two runs never
    share one); a default name taken already, by a run started in the same second, gets
    the suffix ``-2``, ``-3``, ...
    """
    run_dir = check_run_dir(config)
    if run_dir is not None:
        if not config.resume:
            run_dir.parent.mkdir(parents=True, exist_ok=True)
            try:
                run_dir.mkdir()
            except FileExistsError:
                check_run_dir(config)  # raises: it was made meanwhile
        return run_dir
    base = Path(config.runs_dir) / config.resolved_run_name()
    base.parent.mkdir(parents=True, exist_ok=True)
    k = 1
    while True:
        run_dir = base if k == 1 else base.with_name(f"{base.name}-{k}")
        try:
            run_dir.mkdir()
            return run_dir
        except FileExistsError:
            k += 1


_AGENT_OF = {"sac-her-demo": "sac-her"}
"""The agent name (:data:`~agents.policies.registry.AGENT_NAMES`) of an algorithm's model
where the two differ: a ``sac-her-demo`` model is a SAC one."""


def _write_json(path: Path, value: Any) -> None:
    write_json(path, to_jsonable(value))


def _demonstrations(config: TrainConfig, run_dir: Path) -> str | Path | None:
    """BC's demonstrations: ``config.demos``, else, resuming, those the run recorded
    (``demos.npz`` is written once the collection is complete), else None (collect)."""
    recorded = run_dir / "demos.npz"
    if config.demos is None and config.resume and recorded.is_file():
        return recorded
    return config.demos


def train(config: TrainConfig) -> TrainResult:
    """Run one training as ``config`` says; write the run folder; return where things are."""
    import torch

    torch.set_num_threads(config.threads)
    env_config = config.full_env_config()
    params = config.algorithm_config()
    run_dir = make_run_dir(config)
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
            demos=_demonstrations(config, run_dir),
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
            resume=config.resume,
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
            # best_model.zip is chosen on these: validation scenes, not the held-out ones.
            eval_seeds=validation_seeds(config.seed, config.eval_freq_episodes),
            n_envs=config.n_envs,
            init_from=config.init_from,
            trust_model=config.trust_model,
            max_episode_steps=config.max_episode_steps,
            eval_freq=config.eval_freq,
            eval_max_episode_steps=config.eval_max_episode_steps,
            max_minutes=config.max_minutes,
            checkpoint_minutes=config.checkpoint_minutes,
            device=config.device,
            progress=config.progress,
            curriculum=config.curriculum,
            curriculum_starts=config.curriculum_starts,
        )
    wall = time.monotonic() - t0
    seeds = evaluation_seeds(config.eval_seed, config.eval_episodes)
    # By name and file, as evaluate.py builds the agent.
    records = evaluate(
        _AGENT_OF.get(config.algo, config.algo),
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
            write_text(run_dir / "curve.txt", f"no curve: {exc}\n")
    return TrainResult(run_dir, model_path, evaluation, wall, timesteps)
