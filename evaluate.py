"""Score agents on the same seeded parking episodes: the project's main job.

    python evaluate.py                      # the expert, both kinds, the paper's whole task
    python evaluate.py --agent expert --agent expert-hybrid-astar \\
        --agent sac-her --model runs/.../model.zip --json results.json --plots figures/

Reads top to bottom: arguments -> the env config -> one task per (agent, env id, seed) ->
the episodes (in worker processes, one per core by default, here, or on a Ray cluster; the
seeds alone decide every result) -> a table, a JSON file, figures. The library is
:mod:`agents.evaluation`: the episode loop (``episode``), the records and metrics
(``records``, ``runner``), the scheduling (``parallel``), the records file (``record_log``),
the table and JSON (``report``) and the figures (``plots``).

Nothing finished is lost: every output path is checked before the first episode (an
existing output needs ``--force``); each record goes to the records file (``results.jsonl``
beside ``--json``) as its episode ends; Ctrl-C stops the workers at once, prints the table
of the finished episodes and exits with 130; ``--resume`` runs only the episodes the
records file lacks.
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
from agents.evaluation.record_log import records_path
from agents.files import check_output, interrupts_held, write_text
from agents.learning.envs import EVAL_SEED_BASE
from agents.policies.registry import AGENT_NAMES, LEARNED_AGENTS, check_model_file

DEFAULT_ENV_IDS = ("autopark/ParallelParking-v0", "autopark/PerpendicularParking-v0")
"""Both kinds of the paper: parallel and perpendicular parking."""


@dataclass
class EvalArgs:
    """Arguments of ``evaluate.py`` (every field is a command-line option)."""

    agent: list[str] = field(default_factory=lambda: ["expert"])
    """Agent to evaluate (repeatable): expert, expert-hybrid-astar, random, sac-her, tqc-her, ppo,
    bc, dagger."""
    model: list[str] = field(default_factory=list)
    """Model file of each learned agent (repeatable, in the order the learned agents appear in --agent)."""
    trust_model: bool = False
    """Also load pickle-based Stable-Baselines3 zips as --model (loading one can run code it holds): only for files you trust."""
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
    """Write the summaries and every episode's record (with its time series) to this JSON file
    at the end; each record also goes to the records file beside it (results.jsonl) as its
    episode finishes."""
    records: str | None = None
    """JSON-lines file each episode's record is written to as it finishes (default: beside
    --json, results.json -> results.jsonl; none without --json)."""
    resume: bool = False
    """Continue the run of the records file: its finished episodes are kept, the others run
    (the other arguments must be the file's)."""
    force: bool = False
    """Overwrite existing outputs (the JSON and records files, figures, videos)."""
    series: bool = True
    """Keep each episode's time series (paths, speeds, errors) in the JSON (--no-series: summaries and metrics only)."""
    plots: str | None = None
    """Write the figures (paper figures 12-14 / 16-18 per kind, success against slot tightness) into this folder."""
    video: str | None = None
    """Write videos of the first --video-episodes episodes per agent and env id into this folder."""
    video_episodes: int = 1
    """With --video: how many episodes per agent and env id to record."""
    workers: int | None = None
    """Episodes in parallel processes (default: one per core, at most one per episode; 1: in
    this process); the records are identical whatever the number."""
    ray: str | None = None
    """Run the episodes as Ray tasks on this cluster ('auto', 'ray://host:10001', or 'local' for a fresh local Ray)."""
    progress: bool = True
    """Show a progress bar (--no-progress to hide it)."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {self.episodes}")
        if self.seed < 0:
            raise ValueError(f"--seed must be >= 0 (a reset seed), got {self.seed}")
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"--workers must be >= 1, got {self.workers}")
        if self.video_episodes < 0:
            raise ValueError(f"--video-episodes must be >= 0, got {self.video_episodes}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"--max-steps must be >= 1, got {self.max_steps}")
        if self.ray is not None and self.workers not in (None, 1):
            raise ValueError("--ray and --workers exclude each other (Ray schedules the episodes)")
        if self.resume and self.force:
            raise ValueError("--resume and --force exclude each other (continue or start anew)")
        if self.resume and self.records_path() is None:
            raise ValueError("--resume needs --json or --records: the records file to continue")
        if self.records_path() is not None and self.records_path() == self.json_path():
            raise ValueError(f"--records and --json are the same file {self.records!r}")

    def json_path(self) -> Path | None:
        """The results file (``--json``), if any."""
        return None if self.json is None else Path(self.json)

    def records_path(self) -> Path | None:
        """The records file: ``--records``, else the one beside ``--json``, else none."""
        if self.records is not None:
            return Path(self.records)
        return None if self.json is None else records_path(self.json)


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
    from agents.evaluation.runner import REALISTIC_IMPERFECTIONS

    config: dict[str, Any] = {"start": args.start, "perception": args.perception}
    if args.ideal:
        config.update(dict.fromkeys(REALISTIC_IMPERFECTIONS, 0.0))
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
            check_model_file(name, path, trust_model=args.trust_model)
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
    check_models(args, learned, config, parser)
    return config


def check_models(
    args: EvalArgs, learned: list[str], config: dict[str, Any], parser: argparse.ArgumentParser
) -> None:
    """Load each learned agent's model once, here, and check it against every env's spaces:
    a model of another algorithm or env config is one usage error, not a failed episode each."""
    from agents.evaluation.runner import check_learned_agent

    for name, path in zip(learned, args.model, strict=True):
        try:
            check_learned_agent(name, path, args.env, config, trust_model=args.trust_model)
        except ValueError as exc:
            parser.error(f"--agent {name} --model {path}: {exc}")


def run_settings(
    args: EvalArgs, agents: list[tuple[str, str | None]], config: dict[str, Any], seeds: list[int]
) -> dict[str, Any]:
    """What decides a run's records: the header of its records file (a resumed run must
    have the same)."""
    return {
        "agents": [[name, model] for name, model in agents],
        "env_ids": list(args.env),
        "seeds": list(seeds),
        "env_config": config,
        "max_steps": args.max_steps,
        "series": args.series,
        "video": args.video,
        "video_episodes": args.video_episodes if args.video is not None else None,
    }


def check_outputs(args: EvalArgs, tasks: Sequence[Any], labels: Sequence[str]) -> None:
    """Check every output path before the first episode; ``ValueError`` naming the problem.

    A path that is a folder (or, for --plots and --video, a file), a folder that cannot be
    written, or an output that exists (without --force, or --resume) is refused.
    """
    from agents.evaluation.plots import figure_names, video_backend
    from agents.evaluation.runner import video_stem

    overwrite = args.force or args.resume
    records = args.records_path()
    if records is not None:
        if args.resume and not records.is_file():
            raise ValueError(f"--resume: no records file {str(records)!r} to continue")
        if records.is_file() and not overwrite:
            raise ValueError(
                f"records file {str(records)!r} exists: pass --resume to continue its run "
                "or --force to start anew"
            )
        _check(check_output, "records file", records, overwrite=overwrite)
    if args.json is not None:
        _check(check_output, "--json", args.json, overwrite=overwrite)
    if args.plots is not None:
        names = figure_names(labels, _kinds(args.env))
        _check_folder("--plots", args.plots, names, overwrite)
    if args.video is not None:
        suffix = "." + video_backend()
        names = [
            video_stem(t.label or t.agent_name, t.env_id, t.seed) + suffix
            for t in tasks
            if t.record_video is not None
        ]
        _check_folder("--video", args.video, names, overwrite)


def _check(check, option: str, path: str | Path, **kwargs: Any) -> Path:
    try:
        return check(path, **kwargs)
    except ValueError as exc:
        raise ValueError(f"{option}: {exc}") from None


def _check_folder(option: str, folder: str, names: Sequence[str], overwrite: bool) -> None:
    path = _check(check_output, option, folder, folder=True)
    existing = [name for name in names if (path / name).exists()]
    if existing and not overwrite:
        more = f" (and {len(existing) - 1} more)" if len(existing) > 1 else ""
        raise ValueError(
            f"{option}: {str(path / existing[0])!r}{more} exists (pass --force to overwrite)"
        )


def _kinds(env_ids: Sequence[str]) -> list[str]:
    """The parking kinds the env ids draw (an id naming neither kind draws both)."""
    kinds = set()
    for env_id in env_ids:
        named = [k for k in ("parallel", "perpendicular") if k in env_id.lower()]
        kinds.update(named or ("parallel", "perpendicular"))
    return sorted(kinds)


def open_records(args: EvalArgs, settings: dict[str, Any]):
    """The records already finished (by task key) and the records file to append to (None
    without one): a new file, or the one of ``--resume`` (``ValueError`` if its settings
    differ)."""
    from agents.evaluation.record_log import resume_log, start_log

    path = args.records_path()
    if path is None:
        return {}, None
    if args.resume:
        return resume_log(path, settings)
    return {}, start_log(path, settings)


def report_interrupt(results: dict, finished: int, total: int, records: Path | None) -> int:
    """Print the table of the finished episodes and where their records are; exit code 130."""
    from agents.evaluation.report import format_table

    if finished:
        print(format_table(results))
    kept = (
        f"their records are in {records}; rerun with --resume to finish"
        if records is not None
        else "no records file (--json or --records keeps them)"
    )
    print(f"interrupted: {finished} of {total} episode(s) finished; {kept}", file=sys.stderr)
    return 130


def run_episodes(args: EvalArgs, pending: list, workers: int, finished: dict, log) -> bool:
    """Run the ``pending`` tasks; each record goes into ``finished`` (by task key) and the
    records file ``log`` as its episode ends. True if Ctrl-C cut the run short."""
    from agents.evaluation.parallel import run_tasks
    from agents.evaluation.record_log import append_record, task_key

    def keep(i: int, record) -> None:
        # Ctrl-C meanwhile: the record is in both the table and the file, or in neither.
        with interrupts_held():
            if log is not None:
                append_record(log, record, include_series=args.series)
            finished[task_key(pending[i])] = record

    try:
        run_tasks(
            pending, workers=workers, ray_address=args.ray, progress=args.progress, on_record=keep
        )
    except KeyboardInterrupt:
        return True
    finally:
        if log is not None:
            log.close()
    return False


def main(argv: Sequence[str] | None = None) -> int:
    from agents.evaluation.parallel import default_workers
    from agents.evaluation.plots import video_backend
    from agents.evaluation.record_log import task_key
    from agents.evaluation.report import (
        agent_labels,
        format_table,
        format_tolerance_table,
        make_tasks,
        results_document,
    )

    argv = list(sys.argv[1:] if argv is None else argv)
    args, parser = parse_args(argv)
    config = validate(args, parser)
    models = iter(args.model)
    agents = [(a, str(Path(next(models))) if a in LEARNED_AGENTS else None) for a in args.agent]
    seeds = [args.seed + k for k in range(args.episodes)]
    tasks = make_tasks(
        agents,
        args.env,
        seeds,
        config,
        args.video,
        args.video_episodes,
        args.max_steps,
        trust_model=args.trust_model,
    )
    try:
        check_outputs(args, tasks, agent_labels(agents))
        finished, log = open_records(args, run_settings(args, agents, config, seeds))
    except (ValueError, OSError) as exc:
        parser.error(str(exc))
    pending = [t for t in tasks if task_key(t) not in finished]
    workers = args.workers or default_workers(len(pending))
    print(
        f"evaluate.py: {len(args.agent)} agent(s) x {len(args.env)} env(s) x "
        f"{args.episodes} episode(s), seeds {seeds[0]}..{seeds[-1]}, config {config}"
        + (f"; {len(finished)} episode(s) already done" if args.resume else "")
        + ("" if args.ray else f"; {workers} worker(s)"),
        file=sys.stderr,
    )
    t0 = time.perf_counter()
    interrupted = run_episodes(args, pending, workers, finished, log)
    records = [finished[key] for key in map(task_key, tasks) if key in finished]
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
    if interrupted:
        return report_interrupt(results, len(records), len(tasks), args.records_path())

    print(format_table(results))
    print()
    print(format_tolerance_table(results))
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
        write_text(path, json.dumps(results, allow_nan=False))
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
