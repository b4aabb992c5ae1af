"""Train a learned parking agent: ``python train.py --algo sac-her --env autopark/ParallelParking-v0``.

Reads top to bottom: the command line is parsed once into :class:`Args` (a dataclass with a
docstring per field), turned into a :class:`agents.learning.runs.TrainConfig`, and handed
to one run (:func:`agents.learning.runs.train`) or a Ray Tune sweep
(:func:`agents.learning.sweeps.run_sweep`). A bad value (a config or env config key, a
value that is not a Python literal where one is needed, a --run-name folder that exists
without --resume) is a usage error (exit 2) before any run folder is made. A run writes ``<runs_dir>/<run_name>/``: ``args.json``, the model,
``eval.json`` (final evaluation on held-out seeds) and ``curve.png``; see
:mod:`agents.learning.runs`.

Examples::

    python train.py --algo tqc-her --env autopark/PerpendicularParking-v0 --total-timesteps 200000
    python train.py --algo ppo --n-envs 4 --config learning_rate=1e-4
    python train.py --algo bc --expert expert          # collects demonstrations, then clones
    python train.py --algo dagger --env-config localization_noise_m=0.03
    python train.py --algo dagger --run-name d1 --resume  # after the last finished round
    python train.py --algo sac-her --init-from runs/<bc run>/model.zip
    python train.py --algo sac-her-demo --init-from models/perpendicular_dagger.zip \
        --env autopark/PerpendicularParking-v0   # SAC + HER held near the clone (BC term)
    python train.py --algo sac-her --sweep --sweep-seeds 0 1 2 --sweep-grid "gamma=0.95,0.98"
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from agents.cli import dataclass_parser, parse_dataclass
from agents.learning.curriculum import CURRICULA
from agents.learning.hyperparams import ALGOS
from agents.learning.runs import PERCEPTIONS, STARTS, TrainConfig, check_run_dir, train
from agents.learning.sweeps import parse_grid, run_sweep


@dataclass(frozen=True)
class Args(TrainConfig):
    """The command line of ``train.py``: one run's :class:`TrainConfig` (``--config`` sets its
    ``hyperparams``), or a sweep of such runs."""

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
        super().__post_init__()
        if self.sweep_cpus_per_trial <= 0:
            raise ValueError(f"sweep_cpus_per_trial must be > 0, got {self.sweep_cpus_per_trial}")
        if self.sweep:
            from agents.evaluation.parallel import require_ray

            try:
                require_ray()
            except ImportError as exc:
                raise ValueError(str(exc)) from None
            if self.resume:
                raise ValueError("--resume continues one run, not a --sweep")
            config = self.train_config()
            for key, values in self.grid().items():
                dataclasses.replace(config, hyperparams={**config.hyperparams, key: values[0]})
        else:
            check_run_dir(self.train_config())  # a taken --run-name fails here, not after

    def train_config(self) -> TrainConfig:
        """The run these arguments describe."""
        names = [f.name for f in dataclasses.fields(TrainConfig)]
        return TrainConfig(**{name: getattr(self, name) for name in names})

    def grid(self) -> dict[str, list[Any]]:
        """The sweep's grid, from ``--sweep-grid``."""
        return parse_grid(self.sweep_grid)


def parse_args(argv: Sequence[str] | None = None) -> Args:
    """Parse the command line into validated :class:`Args` (bad values: exit 2)."""
    parser = dataclass_parser(
        Args,
        prog="train.py",
        description=__doc__.split("\n\n")[0],
        choices={
            "algo": ALGOS,
            "start": STARTS,
            "perception": PERCEPTIONS,
            "curriculum_starts": tuple(CURRICULA),
        },
        flags={"hyperparams": "config"},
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
