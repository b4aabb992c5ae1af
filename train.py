"""Train a learned parking agent: ``python train.py --algo sac-her --env autopark/ParallelParking-v0``.

Reads top to bottom: the arguments (:class:`agents.training.TrainArgs`, a dataclass with a
docstring per field, kept in the package so Ray workers can import it) are parsed once;
then either one run (``agents.training.train``) or a Ray Tune sweep
(``agents.ray_tools.run_sweep``). A run writes ``<runs_dir>/<run_name>/``: ``args.json``,
TensorBoard logs (``tb/``), checkpoints, ``model.zip``, ``eval.json`` (final evaluation on
held-out seeds) and ``curve.png``; see :mod:`agents.training`.

Examples::

    python train.py --algo tqc-her --env autopark/PerpendicularParking-v0 --total-timesteps 200000
    python train.py --algo ppo --n-envs 4 --config learning_rate=1e-4
    python train.py --algo bc --expert expert          # collects demonstrations, then clones
    python train.py --algo sac-her --init-from runs/<bc run>/model.zip
    python train.py --algo sac-her --sweep --sweep-seeds 0 1 2 --sweep-grid "gamma=0.95,0.98"
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import types
import typing

from agents.hyperparams import ALGOS, get_hyperparams, parse_overrides
from agents.training import TrainArgs, check_env_id, field_docs

_CHOICES = {"algo": ALGOS, "start": ("near", "search"), "perception": ("ground_truth", "lidar")}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    docs = field_docs(TrainArgs)
    hints = typing.get_type_hints(TrainArgs)
    for f in dataclasses.fields(TrainArgs):
        flag = "--" + f.name.replace("_", "-")
        hint = hints[f.name]
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        kwargs: dict[str, typing.Any] = {"help": docs.get(f.name, ""), "default": default}
        args = typing.get_args(hint)
        if hint is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(hint) is list and args[0] is str:
            # KEY=VALUE entries, one per flag: --config a=1 --config b=2
            kwargs.update(action="append", default=None, metavar="KEY=VALUE")
        elif typing.get_origin(hint) is list:
            kwargs.update(nargs="*", type=args[0])
        else:
            # Optional[X] -> X
            if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
                hint = next(a for a in args if a is not type(None))
            kwargs["type"] = hint
        if f.name in _CHOICES:
            kwargs["choices"] = _CHOICES[f.name]
        parser.add_argument(flag, **kwargs)
    return parser


def parse_args(argv: list[str] | None = None) -> TrainArgs:
    """Parse the command line into a validated :class:`TrainArgs` (bad values: exit 2)."""
    parser = _parser()
    ns = vars(parser.parse_args(argv))
    for key, value in ns.items():  # "append" actions start from None
        if value is None and key in ("config", "env_config", "sweep_grid"):
            ns[key] = []
    try:
        args = TrainArgs(**ns)
        check_env_id(args.env)
        get_hyperparams(args.algo, args.env, parse_overrides(args.config))
        if args.sweep:
            from agents.ray_tools import parse_grid, require_ray

            require_ray()
            for key, values in parse_grid(args.sweep_grid).items():
                get_hyperparams(args.algo, args.env, {key: values[0]})
    except (ValueError, FileNotFoundError, ImportError) as exc:
        parser.error(str(exc))
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.sweep:
        from agents.ray_tools import run_sweep

        results = run_sweep(args)
        for row in results:
            print(row)
        return 0
    from agents.training import train

    result = train(args)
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
