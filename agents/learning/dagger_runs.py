"""Working on finished DAgger runs: refit a clone on a run's rows, merge runs, drive the teacher.

``python -m agents.learning.dagger_runs {select,refit,merge,curve,teacher}``:

- ``select RUN``: score every round of a run on its validation seeds; the best -> ``model.zip``
  (:func:`agents.learning.dagger.select_round`, what ``train.py`` does at the end of a run);
- ``refit RUN --rounds K --out DIR [--from MODEL]``: fit a clone on a run's first K rounds,
  scored after every epoch (:func:`refit`);
- ``merge RUN RUN ... --out DIR``: one data set of several runs' rows (:func:`merge`);
- ``curve RUN [RUN ...] --out PNG``: the round curve of runs, one after the other;
- ``teacher --env ID --episodes N``: the Hybrid A* teacher alone on N seeds (:func:`run_teacher`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.cli import parse_overrides
from agents.evaluation.episode import rollout
from agents.evaluation.records import to_jsonable
from agents.files import copy_file, write_csv, write_json
from agents.learning.bc import build_bc_model, fit_policy
from agents.learning.dagger import (
    DaggerConfig,
    plot_rounds,
    read_rounds,
    read_run,
    score_clone,
    select_round,
)
from agents.learning.dataset import Transitions
from agents.learning.envs import EVAL_SEED_BASE, make_rollout_env, make_vec_env, validation_seeds
from agents.policies.features import EgoFrameFeatures, set_feature_statistics
from agents.policies.sb3 import load_model, save_model
from agents.policies.teacher import ReplanningConfig, ReplanningLabeller

__all__ = ["main", "merge", "refit", "run_teacher"]


def refit(
    run_dir: str | Path,
    rounds: int,
    out_dir: str | Path,
    *,
    start_model: str | Path | None = None,
    epochs: int = 5,
    learning_rate: float = 3e-4,
    episodes: int = 100,
    env_overrides: dict[str, Any] | None = None,
    max_episode_steps: int | None = None,
    eval_every: int = 1,
    trust_model: bool = False,
) -> list[dict[str, Any]]:
    """Fit a clone on the rows of a run's first ``rounds`` rounds, scored after each epoch.

    From ``start_model`` (a model reading the same features: fine-tuning) or from scratch
    (the run's policy, feature statistics of its round 0). Every ``eval_every`` epochs, and
    after the last, the clone alone drives ``episodes`` validation episodes
    (:func:`~agents.learning.envs.validation_seeds`, the run's env config with
    ``env_overrides``): early stopping on closed-loop success, which the action MSE does
    not predict. Writes ``epoch_<e>.zip`` and ``refit.csv`` to ``out_dir``; returns the rows.
    ``trust_model``: ``start_model`` may be a pickle-based SB3 zip (it can run code).
    """
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    args, saved = read_run(run_dir)
    if epochs < 1 or episodes < 1 or eval_every < 1:
        raise ValueError(
            f"epochs, episodes and eval_every must be >= 1, got {epochs}, {episodes}, {eval_every}"
        )
    config = DaggerConfig.from_dict(saved["hyperparams"])
    env_config = {**saved["env_config"], **(env_overrides or {}), "action_mode": "acceleration"}
    data = Transitions.load(run_dir / "data.npz").first_rounds(int(rounds))
    seed = int(args["seed"])
    if start_model is not None:
        model = load_model(start_model, trust=trust_model)
        size = model.observation_space["observation"].shape[0]
        if size != data.observations["observation"].shape[1]:
            raise ValueError(
                f"{start_model} reads observation vectors of size {size}, the rows have "
                f"{data.observations['observation'].shape[1]}"
            )
    else:
        vec = make_vec_env(args["env"], env_config, 1, seed)
        try:
            kwargs = {"features_extractor_class": EgoFrameFeatures, **config.policy_kwargs}
            model = build_bc_model("sac-her", vec, kwargs, seed=seed)
        finally:
            vec.close()
        set_feature_statistics(model, data.first_rounds(1).observations["observation"])
    out_dir.mkdir(parents=True, exist_ok=True)
    seeds = validation_seeds(seed, episodes)
    rows = []
    for e in range(1, epochs + 1):
        fit = fit_policy(
            model,
            data,
            epochs=1,
            batch_size=config.batch_size,
            learning_rate=learning_rate,
            seed=seed + e,
            loss=config.loss,
        )
        if e % eval_every and e != epochs:
            continue
        save_model(model, out_dir / f"epoch_{e}.zip")
        result = score_clone(model, args["env"], env_config, seeds, max_episode_steps)
        rows.append(
            {
                "file": f"epoch_{e}.zip",
                "epoch": e,
                "val_mse": fit["val_loss"][-1],
                "success_rate": result["success_rate"],
                "collision_rate": result["collision_rate"],
            }
        )
        print(rows[-1], flush=True)
    header = list(rows[0])
    write_csv(out_dir / "refit.csv", header, [[r[k] for k in header] for r in rows])
    return rows


def _signature(args: dict[str, Any], saved: dict[str, Any]) -> dict[str, Any]:
    """What runs must share to be merged: their rows then label one task the same way."""
    labeller = DaggerConfig.from_dict(saved["hyperparams"]).labeller_config
    return {
        "env": args["env"],
        "seed": args["seed"],
        "env_config": saved["env_config"],
        "labeller_config": dataclasses.asdict(labeller),
    }


def merge(run_dirs: Sequence[str | Path], out_dir: str | Path) -> list[dict[str, Any]]:
    """One DAgger data set from the rows of several runs, for :func:`refit`.

    DAgger's data set is the aggregate of the states its policies visit; runs of one env,
    env config, seed and labeller config that differ in the fit or the rollouts drove
    different clones, so each adds states the others never reached, labelled the same way.
    The first run gives all its rows; every further run the rounds after its round 0 (the
    labeller alone, on the seeds every run of a seed shares). Rounds and episodes are
    renumbered after the rows before them, in order. A ``ValueError`` names what differs
    between the runs. ``out_dir`` gets ``data.npz``, the first run's ``args.json`` and
    ``hyperparams.json``, and ``merge.json``: per run, the rows and rounds it gave (also
    returned).
    """
    dirs = [Path(d) for d in run_dirs]
    if len(dirs) < 2:
        raise ValueError("merge needs at least two run folders")
    out_dir = Path(out_dir)
    if out_dir.resolve() in {d.resolve() for d in dirs}:
        raise ValueError(f"--out {out_dir} is one of the merged runs")
    runs = []
    for run_dir in dirs:
        if not (run_dir / "data.npz").is_file():
            raise ValueError(f"{run_dir}: no data.npz")
        runs.append(read_run(run_dir))
    want = _signature(*runs[0])
    parts: list[Transitions] = []
    report = []
    next_round = 0
    for i, (run_dir, run) in enumerate(zip(dirs, runs, strict=True)):
        got = _signature(*run)
        differ = sorted(k for k in want if got[k] != want[k])
        if differ:
            raise ValueError(
                f"{run_dir} differs from {dirs[0]} in {differ}: "
                + ", ".join(f"{k}={got[k]!r} against {want[k]!r}" for k in differ)
            )
        data = Transitions.load(run_dir / "data.npz")
        own = data if i == 0 else data.select(data.episode_rounds >= 1)
        if len(own):
            _, rounds = np.unique(own.rounds, return_inverse=True)
            own = dataclasses.replace(own, rounds=rounds + next_round)
            next_round = int(own.rounds[-1]) + 1
            parts.append(own)
        report.append({"run": str(run_dir), "rows": len(own), "rounds": len(np.unique(own.rounds))})
    metadata = {**parts[0].metadata, "merged_from": [str(d) for d in dirs]}
    Transitions.concatenate(parts, metadata=metadata).save(out_dir / "data.npz")
    for name, value in (("args", runs[0][0]), ("hyperparams", runs[0][1]), ("merge", report)):
        write_json(out_dir / f"{name}.json", to_jsonable(value))
    return report


def run_teacher(
    env_id: str,
    seeds: Sequence[int],
    env_config: dict[str, Any] | None = None,
    config: dict[str, Any] | ReplanningConfig | None = None,
    max_episode_steps: int | None = None,
) -> list[dict[str, Any]]:
    """Drive :class:`ReplanningLabeller` alone on ``seeds``; one row per episode."""
    env = make_rollout_env(
        env_id, {**(env_config or {}), "action_mode": "acceleration"}, max_episode_steps
    )
    labeller = ReplanningLabeller(env, config)
    rows = []
    try:
        for seed in seeds:
            outcome = rollout(env, labeller, seed)
            info = outcome.final_info
            rows.append(
                {
                    "seed": outcome.seed,
                    "success": outcome.success,
                    "collision": outcome.collision,
                    "steps": outcome.steps,
                    "position_error_m": float(info["position_error_m"]),
                    "heading_error_deg": float(info["heading_error_deg"]),
                    "plans": labeller.plans,
                    "failed_plans": labeller.failed_plans,
                    "planning_s": labeller.planning_time_s,
                    "wall_s": outcome.wall_time_s,
                }
            )
    finally:
        env.close()
    return rows


# --------------------------------------------------------------------------------------
# Command line


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m agents.learning.dagger_runs", description="DAgger runs after training."
    )
    commands = parser.add_subparsers(dest="command", required=True)
    select = commands.add_parser("select", help="score every round of a run; best -> model.zip")
    select.add_argument("run_dir")
    select.add_argument("--episodes", type=int, default=100, help="validation episodes")
    select.add_argument("--max-episode-steps", type=int, default=None)
    fit = commands.add_parser("refit", help="fit on a run's first K rounds, scored per epoch")
    fit.add_argument("run_dir")
    fit.add_argument("--rounds", type=int, required=True, help="the first this many rounds' rows")
    fit.add_argument("--out", required=True, help="output folder")
    fit.add_argument("--from", dest="start_model", help="fine-tune this model (same features)")
    fit.add_argument(
        "--trust-model",
        action="store_true",
        help="--from may be a pickle-based SB3 zip (loading one can run code): files you trust",
    )
    fit.add_argument("--epochs", type=int, default=5)
    fit.add_argument("--learning-rate", type=float, default=3e-4)
    fit.add_argument("--episodes", type=int, default=100, help="validation episodes")
    fit.add_argument("--eval-every", type=int, default=1, help="score every N epochs")
    fit.add_argument("--env-config", action="append", default=[], metavar="KEY=VALUE")
    fit.add_argument("--max-episode-steps", type=int, default=None)
    join = commands.add_parser("merge", help="one data set of several runs' rows")
    join.add_argument("run_dirs", nargs="+")
    join.add_argument("--out", required=True, help="output folder")
    curve = commands.add_parser("curve", help="the round curve of runs, one after the other")
    curve.add_argument("run_dirs", nargs="+")
    curve.add_argument("--out", required=True, help="the PNG")
    teacher = commands.add_parser("teacher", help="the labeller alone on N seeds")
    teacher.add_argument("--env", default="autopark/PerpendicularParking-v0")
    teacher.add_argument("--episodes", type=int, default=20)
    teacher.add_argument("--seed-base", type=int, default=EVAL_SEED_BASE)
    teacher.add_argument(
        "--env-config",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="env config entries over start='near', localization_noise_m=0.03",
    )
    teacher.add_argument(
        "--config", action="append", default=[], metavar="KEY=VALUE", help="ReplanningConfig"
    )
    teacher.add_argument("--max-episode-steps", type=int, default=None)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m agents.learning.dagger_runs COMMAND ...`` (``--help`` lists the commands)."""
    parser = _parser()
    values = vars(parser.parse_args(argv))
    try:
        return _COMMANDS[values.pop("command")](**values)
    except ValueError as exc:
        parser.error(str(exc))


def _select(run_dir: str, episodes: int, max_episode_steps: int | None) -> int:
    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    run_dir = Path(run_dir)
    args, saved = read_run(run_dir)
    config = {**saved["env_config"], "action_mode": "acceleration"}
    seeds = validation_seeds(args["seed"], episodes)
    rows = select_round(run_dir, args["env"], config, seeds, max_episode_steps)
    for row in rows:
        print(row)
    copy_file(run_dir / rows[0]["file"], run_dir / "model.zip")
    print(f"model.zip <- {rows[0]['file']}")
    return 0


def _refit(run_dir: str, out: str, env_config: list[str], **options: Any) -> int:
    refit(run_dir, out_dir=out, env_overrides=parse_overrides(env_config), **options)
    return 0


def _merge(run_dirs: list[str], out: str) -> int:
    report = merge(run_dirs, out)
    for row in report:
        print(f"{row['run']}: {row['rows']} rows, {row['rounds']} rounds")
    print(f"wrote {Path(out) / 'data.npz'} ({sum(r['rows'] for r in report)} rows)")
    return 0


def _curve(run_dirs: list[str], out: str) -> int:
    args, _ = read_run(run_dirs[0])
    history = [h for run in run_dirs for h in read_rounds(run)]
    if not history:
        raise ValueError(f"{run_dirs[0]}: no rounds in dagger.csv")
    title = f"DAgger on {args['env']} ({history[-1].dataset_steps} labelled steps)"
    plot_rounds(history, out, title)
    print(f"wrote {out}")
    return 0


def _teacher(
    env: str,
    episodes: int,
    seed_base: int,
    env_config: list[str],
    config: list[str],
    max_episode_steps: int | None,
) -> int:
    if episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {episodes}")
    overrides = {"start": "near", "localization_noise_m": 0.03, **parse_overrides(env_config)}
    seeds = range(seed_base, seed_base + episodes)
    rows = run_teacher(env, seeds, overrides, parse_overrides(config), max_episode_steps)
    for row in rows:
        print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()}))
    parked = sum(r["success"] for r in rows)
    hit = sum(r["collision"] for r in rows)
    print(f"{env}: parked {parked} / {len(rows)}, collisions {hit} / {len(rows)}")
    return 0


_COMMANDS: dict[str, Callable[..., int]] = {
    "select": _select,
    "refit": _refit,
    "merge": _merge,
    "curve": _curve,
    "teacher": _teacher,
}


if __name__ == "__main__":
    raise SystemExit(main())
