"""Score agents on the same seeded parking episodes: the project's main job.

    python evaluate.py                      # the expert, both kinds, the paper's whole task
    python evaluate.py --agent expert --agent expert-hybrid-astar \\
        --agent sac-her --model runs/.../model.zip --json results.json --plots figures/

Reads top to bottom: arguments -> the env config -> one task per (agent, env id, seed) ->
the episodes (here, in worker processes, or on a Ray cluster; the seeds alone decide every
result) -> a table, a JSON file, figures. The library is
:mod:`agents.evaluation`: the episode loop (``episode``), the records and metrics
(``records``, ``runner``), the scheduling (``parallel``), the table and JSON (``report``)
and the figures (``plots``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from agents.cli import dataclass_parser, parse_dataclass, parse_overrides
from agents.learning.envs import EVAL_SEED_BASE
from agents.policies.registry import AGENT_NAMES, LEARNED_AGENTS, check_model_file

DEFAULT_ENV_IDS = ("autopark/ParallelParking-v0", "autopark/PerpendicularParking-v0")
"""Both kinds of the paper: parallel and perpendicular parking."""


REALISTIC_IMPERFECTIONS = {
    "steering_lag_s": 0.1,
    "pedal_lag_s": 0.2,
    "localization_noise_m": 0.03,
}
"""The paper's car is not ideal: steering lag 0.1 s (the steering rate limit is always on:
``VehicleParams.max_steer_rate``), pedal lag 0.2 s, 3 cm localisation noise."""


@dataclass
class EvalArgs:
    """Arguments of ``evaluate.py`` (every field is a command-line option)."""

    agent: list[str] = field(default_factory=lambda: ["expert"])
    """Agent to evaluate (repeatable): expert, expert-hybrid-astar, random, sac-her, tqc-her, ppo,
    bc, dagger."""
    model: list[str] = field(default_factory=list)
    """Model file of each learned agent (repeatable, in the order the learned agents appear in --agent)."""
    env: list[str] = field(default_factory=lambda: list(DEFAULT_ENV_IDS))
    """Registered env id (repeatable); default: both kinds."""
    episodes: int = 20
    """Episodes per env id (seeds seed, seed + 1, ...); every agent gets the same ones."""
    seed: int = EVAL_SEED_BASE
    """Seed of the first episode: the held-out range (training envs are reset with small seeds,
    DAgger and BC learn from 2_000_000 on), so learned agents are never scored on scenes they
    trained on."""
    start: str = "search"
    """'search': the car starts behind the row and must find the slot (the paper's task); 'near': near the start point."""
    perception: str = "lidar"
    """'lidar' (the simulated HDL-32E, the paper's) or 'ground_truth' (true obstacle rectangles)."""
    ideal: bool = False
    """Switch the realistic imperfections off (no steering or pedal lag, no localisation noise)."""
    env_config: list[str] = field(default_factory=list)
    """Further env config entries KEY=VALUE (repeatable; Python literals), e.g. localization_noise_m=0.05."""
    max_steps: int | None = None
    """Time limit in steps per episode; default: the registered one."""
    json: str | None = None
    """Write the summaries and every episode's record (with its time series) to this JSON file."""
    series: bool = True
    """Keep each episode's time series (paths, speeds, errors) in the JSON (--no-series: summaries and metrics only)."""
    plots: str | None = None
    """Write the figures (paper figures 12-14 / 16-18 per kind, success against slot tightness) into this folder."""
    video: str | None = None
    """Write videos of the first --video-episodes episodes per agent and env id into this folder."""
    video_episodes: int = 1
    """With --video: how many episodes per agent and env id to record."""
    workers: int = 1
    """Episodes in parallel processes; results are identical to one worker."""
    ray: str | None = None
    """Run the episodes as Ray tasks on this cluster ('auto', 'ray://host:10001', or 'local' for a fresh local Ray)."""
    progress: bool = True
    """Show a progress bar (--no-progress to hide it)."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {self.episodes}")
        if self.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {self.workers}")
        if self.video_episodes < 0:
            raise ValueError(f"--video-episodes must be >= 0, got {self.video_episodes}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"--max-steps must be >= 1, got {self.max_steps}")
        if self.ray is not None and self.workers != 1:
            raise ValueError("--ray and --workers exclude each other (Ray schedules the episodes)")


def parse_args(argv: Sequence[str]) -> tuple[EvalArgs, argparse.ArgumentParser]:
    """The command line as :class:`EvalArgs` (a bad value: an argparse error, exit 2)."""
    parser = dataclass_parser(
        EvalArgs,
        prog="evaluate.py",
        description="Score agents on the same seeded parking episodes.",
    )
    return parse_dataclass(parser, EvalArgs, argv), parser


def env_config_of(args: EvalArgs) -> dict[str, Any]:
    """The env config every agent starts from (its ``env_overrides`` go on top)."""
    config: dict[str, Any] = {"start": args.start, "perception": args.perception}
    if args.ideal:
        config.update({"steering_lag_s": 0.0, "pedal_lag_s": 0.0, "localization_noise_m": 0.0})
    else:
        config.update(REALISTIC_IMPERFECTIONS)
    config.update(parse_overrides(list(args.env_config)))
    return config


def validate(args: EvalArgs, parser: argparse.ArgumentParser) -> dict[str, Any]:
    """Check everything before the first episode; a bad argument is an argparse error (exit 2)."""
    import gymnasium as gym

    import autopark_env  # noqa: F401  (registers the envs)
    from autopark_env.config import EnvConfig

    for name in args.agent:
        if name not in AGENT_NAMES:
            parser.error(f"unknown agent {name!r}; known agents: {', '.join(AGENT_NAMES)}")
    learned = [a for a in args.agent if a in LEARNED_AGENTS]
    if len(args.model) != len(learned):
        parser.error(
            f"{len(learned)} learned agent(s) {learned} need as many --model files, "
            f"got {len(args.model)}"
        )
    for name, path in zip(learned, args.model, strict=True):
        try:
            check_model_file(name, path)
        except ValueError as exc:
            parser.error(str(exc))
    known_envs = sorted(k for k in gym.registry if k.startswith("autopark/"))
    for env_id in args.env:
        if env_id not in gym.registry:
            parser.error(f"unknown env {env_id!r}; registered autopark envs: {known_envs}")
    if args.ray is not None:
        try:
            import ray  # noqa: F401
        except ImportError:
            parser.error("--ray needs Ray, an optional extra: pip install -e '.[ray]'")
    try:
        config = env_config_of(args)
        EnvConfig.from_dict(config)
    except ValueError as exc:
        parser.error(f"bad env config: {exc}")
    return config


def main(argv: Sequence[str] | None = None) -> int:
    from agents.evaluation.parallel import run_tasks
    from agents.evaluation.plots import video_backend
    from agents.evaluation.report import format_table, make_tasks, results_document

    argv = list(sys.argv[1:] if argv is None else argv)
    args, parser = parse_args(argv)
    config = validate(args, parser)
    models = iter(args.model)
    agents = [(a, str(Path(next(models))) if a in LEARNED_AGENTS else None) for a in args.agent]
    seeds = [args.seed + k for k in range(args.episodes)]
    tasks = make_tasks(
        agents, args.env, seeds, config, args.video, args.video_episodes, args.max_steps
    )
    print(
        f"evaluate.py: {len(args.agent)} agent(s) x {len(args.env)} env(s) x "
        f"{args.episodes} episode(s), seeds {seeds[0]}..{seeds[-1]}, config {config}",
        file=sys.stderr,
    )
    t0 = time.perf_counter()
    ray = args.ray
    records = run_tasks(tasks, workers=args.workers, ray_address=ray, progress=args.progress)
    results = results_document(
        records,
        args.env,
        include_series=args.series,
        command=["evaluate.py", *argv],
        args=asdict(args),
        env_config=config,
        seeds=seeds,
        wall_time_s=time.perf_counter() - t0,
        video_format=video_backend() if args.video is not None else None,
    )

    print(format_table(results))
    for r in records:
        if r.error is not None:
            print(
                f"ERROR in {r.agent} {r.env_id} seed {r.seed}: {r.error.splitlines()[0]}",
                file=sys.stderr,
            )
    for line in results["scene_mismatches"]:
        print(f"WARNING: {line}", file=sys.stderr)
    if args.json is not None:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(results, allow_nan=False))
        print(f"wrote {path}", file=sys.stderr)
    if args.plots is not None:
        from agents.evaluation.plots import make_all_plots

        by_agent: dict[str, list] = {}
        for r in records:  # the records, not the JSON: it may hold no series
            by_agent.setdefault(r.agent, []).append(r)
        for p in make_all_plots(by_agent, args.plots):
            print(f"wrote {p}", file=sys.stderr)
    if args.video is not None:
        fmt = results["video_format"]
        note = (
            "mp4 (imageio + ffmpeg)" if fmt == "mp4" else "GIF (Pillow; imageio[ffmpeg] gives mp4)"
        )
        for r in records:
            if r.video_path:
                print(f"wrote {r.video_path} [{note}]", file=sys.stderr)
    # Results are written either way; a broken episode still fails the run.
    return 1 if any(r.error is not None for r in records) else 0


if __name__ == "__main__":
    raise SystemExit(main())
