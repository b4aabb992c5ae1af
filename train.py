"""Train a learned parking agent: ``python train.py --algo sac-her --env autopark/ParallelParking-v0``.

Reads top to bottom: the command line is parsed once into :class:`Args` (a dataclass with a
docstring per field), turned into a :class:`agents.learning.runs.TrainConfig`, and handed
to one run (:func:`agents.learning.runs.train`) or a Ray Tune sweep
(:func:`agents.learning.sweeps.run_sweep`). A bad value is a usage error (exit 2) before
any run folder is made. A run writes ``<runs_dir>/<run_name>/``: ``args.json``, the model,
``eval.json`` (final evaluation on held-out seeds) and ``curve.png``; see
:mod:`agents.learning.runs`.

Examples::

    python train.py --algo tqc-her --env autopark/PerpendicularParking-v0 --total-timesteps 200000
    python train.py --algo ppo --n-envs 4 --config learning_rate=1e-4
    python train.py --algo bc --expert expert          # collects demonstrations, then clones
    python train.py --algo dagger --env-config localization_noise_m=0.03
    python train.py --algo sac-her --init-from runs/<bc run>/model.zip
    python train.py --algo sac-her --sweep --sweep-seeds 0 1 2 --sweep-grid "gamma=0.95,0.98"
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from agents.cli import dataclass_parser, parse_dataclass
from agents.learning.envs import EVAL_SEED_BASE
from agents.learning.hyperparams import ALGOS, parse_overrides
from agents.learning.runs import PERCEPTIONS, STARTS, TrainConfig, train
from agents.learning.sweeps import parse_grid, run_sweep


@dataclass
class Args:
    """The command line of ``train.py``."""

    algo: str = "sac-her"
    """Algorithm: sac-her, tqc-her (goal-conditioned, HER 'future' relabelling), ppo, bc, dagger."""
    env: str = "autopark/ParallelParking-v0"
    """Registered Gymnasium id of the environment."""
    seed: int = 0
    """Seed of the algorithm, the networks and the training env's first reset."""
    total_timesteps: int | None = None
    """Environment steps to train for; default: the budget in agents/learning/hyperparams.py."""
    run_name: str | None = None
    """Name of the run folder; default f"{env_id}__{algo}__{seed}__{int(time.time())}"."""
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
    """BC: a demonstration file (.npz, agents/learning/dataset.py); collected if absent."""
    expert: str = "expert"
    """BC: registry name of the demonstrating agent."""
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
        config = self.train_config()
        if self.sweep:
            from agents.evaluation.parallel import require_ray

            try:
                require_ray()
            except ImportError as exc:
                raise ValueError(str(exc)) from None
            for key, values in self.grid().items():
                dataclasses.replace(config, hyperparams={**config.hyperparams, key: values[0]})
        if self.sweep_cpus_per_trial <= 0:
            raise ValueError(f"sweep_cpus_per_trial must be > 0, got {self.sweep_cpus_per_trial}")

    def train_config(self) -> TrainConfig:
        """The run these arguments describe (``ValueError`` for a bad value)."""
        skip = {"env_config", "config", "sweep", "sweep_seeds", "sweep_grid", "ray_address"}
        skip.add("sweep_cpus_per_trial")
        values: dict[str, Any] = {
            f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name not in skip
        }
        return TrainConfig(
            **values,
            env_config=parse_overrides(self.env_config),
            hyperparams=parse_overrides(self.config),
        )

    def grid(self) -> dict[str, list[Any]]:
        """The sweep's grid, from ``--sweep-grid``."""
        return parse_grid(self.sweep_grid)


def parse_args(argv: Sequence[str] | None = None) -> Args:
    """Parse the command line into validated :class:`Args` (bad values: exit 2)."""
    parser = dataclass_parser(
        Args,
        prog="train.py",
        description=__doc__.split("\n\n")[0],
        choices={"algo": ALGOS, "start": STARTS, "perception": PERCEPTIONS},
    )
    return parse_dataclass(parser, Args, sys.argv[1:] if argv is None else argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    config = args.train_config()
    if args.sweep:
        rows = run_sweep(
            config,
            args.sweep_seeds or [args.seed],
            args.grid(),
            ray_address=args.ray_address,
            cpus_per_trial=args.sweep_cpus_per_trial,
        )
        for row in rows:
            print(row)
        return 0
    result = train(config)
    ev = result.evaluation
    print(f"run folder: {result.run_dir}")
    print(f"model: {result.model_path}  ({result.timesteps} steps, {result.wall_time_s:.0f} s)")
    print(
        f"held-out evaluation ({ev.get('episodes_count', 0)} episodes): "
        f"success {ev.get('success_rate')}, collision {ev.get('collision_rate')}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
