"""Score agents on the same seeded parking episodes: the project's main job.

    python evaluate.py                      # the expert, both kinds, the paper's whole task
    python evaluate.py --agent expert --agent expert-hybrid-astar \\
        --agent sac-her --model runs/.../model.zip --json results.json --plots figures/

Reads top to bottom: arguments -> the env config -> one task per (agent, env id, seed) ->
the episodes (here, in worker processes, or on a Ray cluster; the seeds alone decide every
result) -> a table, a JSON file, figures. The episode loop and the metrics live in
:mod:`agents.evaluation`, the figures in :mod:`agents.plots`.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

DEFAULT_ENV_IDS = ("autopark/ParallelParking-v0", "autopark/PerpendicularParking-v0")
"""Both kinds of the paper: parallel and perpendicular parking."""

DEFAULT_SEED = 1_000_000
"""First episode seed: the held-out range ``train.py`` evaluates on too (training envs are
reset with small seeds), so learned agents are never scored on scenes they trained on."""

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
    seed: int = DEFAULT_SEED
    """Seed of the first episode."""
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


def build_parser() -> argparse.ArgumentParser:
    from agents.training import field_docs

    docs = field_docs(EvalArgs)
    parser = argparse.ArgumentParser(
        prog="evaluate.py",
        description="Score agents on the same seeded parking episodes.",
    )
    defaults = EvalArgs()
    for f in fields(EvalArgs):
        flag = "--" + f.name.replace("_", "-")
        default = getattr(defaults, f.name)
        if isinstance(default, bool):
            parser.add_argument(
                flag, action=argparse.BooleanOptionalAction, default=default, help=docs[f.name]
            )
        elif isinstance(default, list):
            # None when not given, so the dataclass's default applies (argparse would
            # append to a default list instead of replacing it).
            shown = " ".join(default) if default else "none"
            parser.add_argument(
                flag, action="append", default=None, help=f"{docs[f.name]} (default: {shown})"
            )
        else:
            kind = int if f.type in ("int", "int | None") else str
            parser.add_argument(
                flag, type=kind, default=default, help=f"{docs[f.name]} (default: {default})"
            )
    return parser


def parse_args(argv: Sequence[str] | None = None) -> tuple[EvalArgs, argparse.ArgumentParser]:
    parser = build_parser()
    ns = parser.parse_args(argv)
    # Unset options are None here, so the dataclass's defaults apply.
    values = {k: v for k, v in vars(ns).items() if v is not None}
    try:
        return EvalArgs(**values), parser
    except ValueError as exc:
        parser.error(str(exc))


def env_config_of(args: EvalArgs) -> dict[str, Any]:
    """The env config every agent starts from (its ``env_overrides`` go on top)."""
    from agents.hyperparams import parse_overrides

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
    from agents.registry import AGENT_NAMES, LEARNED_AGENTS, check_model_file
    from autopark_env.config import EnvConfig

    for name in args.agent:
        if name not in AGENT_NAMES:
            parser.error(f"unknown agent {name!r}; known agents: {', '.join(AGENT_NAMES)}")
    if any(a.startswith("expert") for a in args.agent):
        try:
            import agents.expert  # noqa: F401
        except ImportError as exc:
            parser.error(
                f"the expert agents need agents/expert.py, which cannot be imported: {exc}"
            )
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


def make_tasks(args: EvalArgs, config: dict[str, Any]) -> list:
    """One task per (agent, env id, seed), in the order the results are reported."""
    from agents.evaluation import EpisodeTask
    from agents.registry import LEARNED_AGENTS

    models = iter(args.model)
    agents = []
    for name in args.agent:
        model = str(Path(next(models))) if name in LEARNED_AGENTS else None
        agents.append((name, model))
    labels = _labels(agents)
    tasks = []
    for (name, model), label in zip(agents, labels, strict=True):
        for env_id in args.env:
            for k in range(args.episodes):
                video = args.video if args.video is not None and k < args.video_episodes else None
                tasks.append(
                    EpisodeTask(
                        env_id=env_id,
                        env_config=dict(config),
                        agent_name=name,
                        seed=args.seed + k,
                        model=model,
                        label=label,
                        record_video=video,
                        max_steps=args.max_steps,
                    )
                )
    return tasks


def _labels(agents: list[tuple[str, str | None]]) -> list[str]:
    """Agent names, made unique with the model file's name where one name repeats."""
    names = [n for n, _ in agents]
    out = []
    for name, model in agents:
        label = name if names.count(name) == 1 or model is None else f"{name}@{Path(model).stem}"
        while label in out:
            label += "'"
        out.append(label)
    return out


def run_tasks(tasks: list, args: EvalArgs) -> list:
    """All episodes; the records come back in the order of ``tasks`` whatever ran them."""
    from tqdm import tqdm

    from agents.evaluation import WORKER_THREAD_VARIABLES, run_task

    if args.ray is not None:
        from agents.ray_tools import ray_map

        # One thread per task for the numerical libraries, as in the worker processes.
        env_vars = {v: os.environ.get(v, "1") for v in WORKER_THREAD_VARIABLES}
        return ray_map(
            run_task,
            [(t,) for t in tasks],
            address=None if args.ray == "local" else args.ray,
            runtime_env={"env_vars": env_vars},
            progress=args.progress,
        )  # its own progress bar; results in task order
    bar = tqdm(
        total=len(tasks), desc="episodes", unit="ep", disable=not args.progress, file=sys.stderr
    )
    results: list = [None] * len(tasks)
    if args.workers == 1:
        for i, task in enumerate(tasks):
            results[i] = run_task(task)
            bar.update()
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # spawn, not fork: torch and numba threads do not survive a fork cleanly. The
        # children inherit the environment, read by each library at its import there;
        # a thread count the user set stays.
        for var in WORKER_THREAD_VARIABLES:
            os.environ.setdefault(var, "1")
        with ProcessPoolExecutor(
            max_workers=args.workers, mp_context=mp.get_context("spawn")
        ) as pool:
            futures = {pool.submit(run_task, t): i for i, t in enumerate(tasks)}
            for fut in as_completed(futures):
                results[futures[fut]] = fut.result()
                bar.update()
    bar.close()
    return results


def scene_mismatches(records: list) -> list[str]:
    """(env id, seed) pairs where agents saw different scenes: must be empty."""
    seen: dict[tuple[str, int], tuple[str, list]] = {}
    bad = []
    for r in records:
        if r.error is not None:
            continue
        key = (r.env_id, r.seed)
        if key not in seen:
            seen[key] = (r.agent, r.scene_key)
        elif seen[key][1] != r.scene_key:
            bad.append(
                f"{r.env_id} seed {r.seed}: {seen[key][0]} and {r.agent} saw different slots"
            )
    return bad


def _fmt(stat: dict, scale: float = 1.0, digits: int = 1) -> str:
    if stat["median"] is None:
        return "-"
    return f"{scale * stat['median']:.{digits}f} ({scale * stat['p95']:.{digits}f})"


def _rate(summary: dict, name: str) -> str:
    rate, ci = summary[name], summary[f"{name}_ci95"]
    if rate is None:
        return "-"
    return f"{100 * rate:.0f}% [{100 * ci[0]:.0f}-{100 * ci[1]:.0f}]"


TABLE_COLUMNS = (
    ("agent", None),
    ("env", None),
    ("n", None),
    ("success [95% CI]", None),
    ("collision [95% CI]", None),
    ("pos err cm", ("final_position_error_m", 100.0, 1)),
    ("heading err deg", ("final_heading_error_deg", 1.0, 2)),
    ("max track err cm", ("max_tracking_error_m", 100.0, 1)),
    ("time to park s", ("time_to_park_s", 1.0, 1)),
    ("path m", ("path_length_m", 1.0, 1)),
    ("gear shifts", ("gear_shifts", 1.0, 0)),
    ("planning s", ("planning_time_s", 1.0, 2)),
    ("decision ms", ("decision_time_ms", 1.0, 2)),
)
"""Columns of the results table: median (95th percentile) for the metrics."""


def format_table(results: dict) -> str:
    """The results table (markdown), one row per agent and env id."""
    head = [c for c, _ in TABLE_COLUMNS]
    rows = []
    for agent, summary in results["agents"].items():
        for env_id, s in summary["by_env"].items():
            row = [
                agent,
                env_id.split("/")[-1],
                str(s["episodes_count"]),
                _rate(s, "success_rate"),
                _rate(s, "collision_rate"),
            ]
            row += [_fmt(s[m], scale, d) for _, spec in TABLE_COLUMNS[5:] for m, scale, d in [spec]]
            if s["errors"]:
                row[2] += f" ({s['errors']} errors)"
            rows.append(row)
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    out = [line(head), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    out += [line(r) for r in rows]
    out.append(
        "Metrics: median (95th percentile) over the episodes where they apply; "
        "time to park over parked episodes, tracking error over episodes with a plan."
    )
    return "\n".join(out)


def collect(
    records: list, args: EvalArgs, config: dict[str, Any], wall_s: float, argv: Sequence[str]
) -> dict:
    """The JSON document: the run's settings, and per agent its summary, per-env summaries
    and every episode."""
    from agents.evaluation import summarize
    from agents.plots import video_backend

    by_agent: dict[str, list] = {}
    for r in records:
        by_agent.setdefault(r.agent, []).append(r)
    agents = {}
    for agent, recs in by_agent.items():
        summary = summarize(recs, include_series=args.series)
        summary["by_env"] = {}
        for env_id in args.env:
            sub = summarize([r for r in recs if r.env_id == env_id], include_series=False)
            sub.pop("episodes")
            summary["by_env"][env_id] = sub
        agents[agent] = summary
    return {
        "command": ["evaluate.py", *argv],
        "args": asdict(args),
        "env_config": config,
        "env_ids": list(args.env),
        "seeds": [args.seed + k for k in range(args.episodes)],
        "wall_time_s": wall_s,
        "video_format": video_backend() if args.video is not None else None,
        "scene_mismatches": scene_mismatches(records),
        "agents": agents,
    }


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args, parser = parse_args(argv)
    config = validate(args, parser)
    tasks = make_tasks(args, config)
    print(
        f"evaluate.py: {len(args.agent)} agent(s) x {len(args.env)} env(s) x "
        f"{args.episodes} episode(s), seeds {args.seed}..{args.seed + args.episodes - 1}, "
        f"config {config}",
        file=sys.stderr,
    )
    t0 = time.perf_counter()
    records = run_tasks(tasks, args)
    results = collect(records, args, config, time.perf_counter() - t0, argv)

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
        from agents.plots import make_all_plots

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
