"""An evaluation's episodes and results: the tasks, the scene check, the summaries, the table.

``evaluate.py`` is these steps in order: :func:`make_tasks` (one task per agent, env id and
seed), :func:`agents.evaluation.parallel.run_tasks`, :func:`results_document` (the JSON
document: settings, per agent its summary, per-env summaries and every episode) and
:func:`format_table` (with :func:`format_tolerance_table` below it).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from agents.evaluation.records import EpisodeRecord, summarize
from agents.evaluation.runner import EpisodeTask
from agents.evaluation.tolerance import success_by_tolerance, tolerance_label

__all__ = [
    "TABLE_COLUMNS",
    "agent_labels",
    "format_table",
    "format_tolerance_table",
    "make_tasks",
    "results_document",
    "scene_mismatches",
]


def agent_labels(agents: Sequence[tuple[str, str | None]]) -> list[str]:
    """Agent names, made unique with the model file's name where one name repeats."""
    names = [n for n, _ in agents]
    out: list[str] = []
    for name, model in agents:
        label = name if names.count(name) == 1 or model is None else f"{name}@{Path(model).stem}"
        while label in out:
            label += "'"
        out.append(label)
    return out


def make_tasks(
    agents: Sequence[tuple[str, str | None]],
    env_ids: Sequence[str],
    seeds: Sequence[int],
    env_config: dict[str, Any],
    video_dir: str | None = None,
    video_episodes: int = 0,
    max_steps: int | None = None,
    trust_model: bool = False,
) -> list[EpisodeTask]:
    """One task per (agent, env id, seed), in the order the results are reported.

    :param agents: (registry name, model file or None) of each agent
    :param video_dir: record the first ``video_episodes`` episodes per agent and env id there
    :param trust_model: the workers also load pickle-based SB3 zips (``--trust-model``)
    """
    tasks = []
    for (name, model), label in zip(agents, agent_labels(agents), strict=True):
        for env_id in env_ids:
            for k, seed in enumerate(seeds):
                video = video_dir if video_dir is not None and k < video_episodes else None
                tasks.append(
                    EpisodeTask(
                        env_id=env_id,
                        env_config=dict(env_config),
                        agent_name=name,
                        seed=int(seed),
                        model=model,
                        label=label,
                        record_video=video,
                        max_steps=max_steps,
                        trust_model=trust_model,
                    )
                )
    return tasks


def scene_mismatches(records: Sequence[EpisodeRecord]) -> list[str]:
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


def results_document(
    records: Sequence[EpisodeRecord],
    env_ids: Sequence[str],
    include_series: bool = True,
    **settings: Any,
) -> dict:
    """The JSON document of an evaluation: ``settings`` (command, arguments, env config,
    seeds, ...), ``scene_mismatches``, and ``agents``: per agent its :func:`summarize`
    (episodes included) with ``by_env``, the summary of each env id (without episodes)."""
    by_agent: dict[str, list] = {}
    for r in records:
        by_agent.setdefault(r.agent, []).append(r)
    agents = {}
    for agent, recs in by_agent.items():
        summary = summarize(recs, include_series=include_series)
        summary["success_by_tolerance"] = success_by_tolerance(recs)
        summary["by_env"] = {}
        for env_id in env_ids:
            env_recs = [r for r in recs if r.env_id == env_id]
            sub = summarize(env_recs, include_series=False)
            sub.pop("episodes")
            sub["success_by_tolerance"] = success_by_tolerance(env_recs)
            summary["by_env"][env_id] = sub
        agents[agent] = summary
    return {
        **settings,
        "env_ids": list(env_ids),
        "scene_mismatches": scene_mismatches(records),
        "agents": agents,
    }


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
    ("mover contact [95% CI]", None),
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


def format_tolerance_table(results: dict) -> str:
    """Success against tolerance (markdown) of a :func:`results_document`: one row per agent
    and env id, one column per rung of the ladder (:mod:`agents.evaluation.tolerance`)."""
    rows, head = [], ["agent", "env", "n"]
    for agent, summary in results["agents"].items():
        for env_id, s in summary["by_env"].items():
            rungs = s["success_by_tolerance"]
            if len(head) == 3:
                head += [tolerance_label(r["position_m"], r["heading_deg"]) for r in rungs]
            cells = ["-" if r["rate"] is None else f"{100 * r['rate']:.0f}%" for r in rungs]
            rows.append([agent, env_id.split("/")[-1], str(s["episodes_count"]), *cells])
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    out = [line(head), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    out += [line(r) for r in rows]
    out.append(
        "Success against tolerance: the last state within the position / heading tolerance "
        "of the goal, standing, no collision (no footprint test)."
    )
    return "\n".join(out)


def format_table(results: dict) -> str:
    """The results table (markdown) of a :func:`results_document`, one row per agent and env id."""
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
                _rate(s, "moving_contact_rate") if "moving_contact_rate" in s else "-",
            ]
            row += [_fmt(s[m], scale, d) for _, spec in TABLE_COLUMNS[6:] for m, scale, d in [spec]]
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
