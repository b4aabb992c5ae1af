"""Every figure of the project: an evaluation's (the paper's figures 12-14 and 16-18 per
kind, success against slot tightness for every agent), episode videos, and the training
curves of a run (:func:`plot_curves`).

The evaluation figures read the JSON-ready record dicts of :mod:`agents.evaluation.records`
(so a saved ``--json`` file can be plotted again: ``python -m agents.evaluation.plots
results.json figures/``).
matplotlib is imported lazily with the Agg backend: importing this module opens no window
and costs nothing.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation.records import wilson_interval
from agents.evaluation.tolerance import TOLERANCE_LADDER, success_by_tolerance, tolerance_label
from agents.files import atomic_path, atomic_write

__all__ = [
    "plot_path",
    "plot_path_error",
    "plot_speed",
    "plot_success_vs_tightness",
    "plot_success_vs_tolerance",
    "pick_episode",
    "figure_names",
    "make_all_plots",
    "write_video",
    "video_backend",
]

PLANNED_COLOR = "tab:red"  # the paper's planned path is red ...
DRIVEN_COLOR = "tab:green"  # ... and the driven one green (figures 12 and 16)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _as_dict(record: Any) -> dict:
    return record if isinstance(record, dict) else record.to_dict()


def _final_plan(record: dict) -> tuple[np.ndarray | None, np.ndarray]:
    """The last plan the agent held, and the mask of the steps that held it."""
    series = record["series"]
    plans = series.get("plans") or []
    plan_id = np.asarray(series.get("plan_id") or [], dtype=int)
    if not plans:
        return None, np.zeros(len(plan_id), dtype=bool)
    last = len(plans) - 1
    return np.asarray(plans[last], dtype=float).reshape(-1, 3), plan_id == last


def _title(record: dict, what: str) -> str:
    return f"{record['agent']}, {record['kind']} (seed {record['seed']}): {what}"


def plot_path(record: Any, path: str | Path) -> Path:
    """Planned against driven rear-axle path, with the slot and the obstacles (fig 12 / 16)."""
    plt = _pyplot()
    from matplotlib.patches import Polygon

    rec = _as_dict(record)
    series = rec["series"]
    fig, ax = plt.subplots(figsize=(9, 5))
    for poly in series.get("obstacles") or []:
        ax.add_patch(Polygon(np.asarray(poly), closed=True, color="0.75", zorder=1))
    if series.get("slot_polygon"):
        ax.add_patch(
            Polygon(
                np.asarray(series["slot_polygon"]),
                closed=True,
                fill=False,
                ls="--",
                ec="tab:blue",
                lw=1.2,
                label="slot",
                zorder=2,
            )
        )
    plans = series.get("plans") or []
    for i, plan in enumerate(plans[:-1]):
        p = np.asarray(plan)
        ax.plot(
            p[:, 0],
            p[:, 1],
            color=PLANNED_COLOR,
            alpha=0.3,
            lw=1,
            label="earlier plans" if i == 0 else None,
            zorder=3,
        )
    final, _ = _final_plan(rec)
    if final is not None:
        ax.plot(final[:, 0], final[:, 1], color=PLANNED_COLOR, lw=2, label="planned", zorder=4)
    driven = np.asarray(series["driven"], dtype=float)
    ax.plot(driven[:, 0], driven[:, 1], color=DRIVEN_COLOR, lw=1.5, label="driven", zorder=5)
    ax.plot(*driven[0, :2], "o", color=DRIVEN_COLOR, ms=5, zorder=6)
    goal = series.get("goal")
    if goal and all(g is not None for g in goal):
        ax.plot(goal[0], goal[1], "x", color="k", ms=8, mew=2, label="goal", zorder=6)
    # Frame the manoeuvre (the paper's figures show the parking area, not the whole lot).
    shown = [driven[:, :2]] + ([final[:, :2]] if final is not None else [])
    if series.get("slot_polygon"):
        shown.append(np.asarray(series["slot_polygon"], dtype=float))
    pts = np.concatenate(shown)
    lo, hi = np.nanmin(pts, axis=0) - 3.0, np.nanmax(pts, axis=0) + 3.0
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(_title(rec, "planned and driven rear-axle path"))
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_path_error(record: Any, path: str | Path) -> Path:
    """Distance of the driven rear axle from the final plan, along the plan (fig 13 / 17)."""
    plt = _pyplot()
    rec = _as_dict(record)
    series = rec["series"]
    _, held = _final_plan(rec)
    err = np.asarray(series.get("tracking_error") or [], dtype=float)
    s = np.asarray(series.get("plan_arclength") or [], dtype=float)
    fig, ax = plt.subplots(figsize=(8, 4))
    if held.any():
        ax.plot(s[held], 100.0 * err[held], color=DRIVEN_COLOR, lw=1.5)
        ax.axhline(
            100.0 * np.nanmax(err[held]),
            color="0.5",
            ls=":",
            lw=1,
            label=f"max {100.0 * np.nanmax(err[held]):.1f} cm",
        )
        final = rec.get("final_position_error_m")
        if final is not None:
            # As text, not a line: a failed episode's final error would squash the curve.
            ax.plot([], [], " ", label=f"final position error {100.0 * final:.1f} cm")

        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "the agent exposes no planned path", ha="center", transform=ax.transAxes)
    ax.set_xlabel("distance along the planned path [m]")
    ax.set_ylabel("path error [cm]")
    ax.set_title(_title(rec, "path error"))
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_speed(record: Any, path: str | Path) -> Path:
    """Desired against actual (signed) speed over time (fig 14 / 18)."""
    plt = _pyplot()
    rec = _as_dict(record)
    series = rec["series"]
    t = np.asarray(series["t"], dtype=float)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t, np.asarray(series["speed"], dtype=float), color=DRIVEN_COLOR, lw=1.5, label="actual")
    if series.get("desired_speed") is not None:
        want = np.array([np.nan if v is None else v for v in series["desired_speed"]], float)
        ax.plot(t, want, color=PLANNED_COLOR, lw=1.2, ls="--", label="desired")
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("speed [m/s] (negative: reverse)")
    ax.set_title(_title(rec, "desired and actual speed"))
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_success_vs_tightness(
    records_by_agent: dict[str, Sequence[Any]], path: str | Path, bins: int = 5
) -> Path:
    """Success rate against slot tightness (slot length / minimum), one line per agent and
    one panel per kind, with 95 % Wilson intervals as error bars.

    The bin edges are shared by all agents (they saw the same slots); a bin's x is the
    mean tightness of its episodes.
    """
    plt = _pyplot()
    by_agent = {a: [_as_dict(r) for r in recs] for a, recs in records_by_agent.items()}
    kinds = sorted({r["kind"] for recs in by_agent.values() for r in recs})
    fig, axes = plt.subplots(
        1, max(1, len(kinds)), figsize=(6 * max(1, len(kinds)), 4), squeeze=False
    )
    for ax, kind in zip(axes[0], kinds, strict=False):
        tight = [
            r["slot_tightness"]
            for recs in by_agent.values()
            for r in recs
            if r["kind"] == kind and r["slot_tightness"] is not None
        ]
        if not tight:
            continue
        lo, hi = min(tight), max(tight)
        edges = np.linspace(lo, hi if hi > lo else lo + 1e-6, bins + 1)
        for offset, (agent, recs) in enumerate(by_agent.items()):
            rows = [r for r in recs if r["kind"] == kind and r["slot_tightness"] is not None]
            x = np.array([r["slot_tightness"] for r in rows], dtype=float)
            ok = np.array([bool(r["success"]) for r in rows])
            idx = np.clip(np.digitize(x, edges[1:-1]), 0, bins - 1)
            xs, ys, yerr = [], [], [[], []]
            for b in range(bins):
                sel = idx == b
                if not sel.any():
                    continue
                k, n = int(ok[sel].sum()), int(sel.sum())
                low, high = wilson_interval(k, n)
                xs.append(float(x[sel].mean()))
                ys.append(k / n)
                yerr[0].append(max(0.0, k / n - low))
                yerr[1].append(max(0.0, high - k / n))
            # A small horizontal shift per agent keeps overlapping error bars readable.
            shift = (offset - (len(by_agent) - 1) / 2) * 0.004
            ax.errorbar(np.array(xs) + shift, ys, yerr=yerr, marker="o", capsize=3, label=agent)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel("slot tightness: slot length / minimum length")
        ax.set_ylabel("success rate")
        ax.set_title(f"{kind}: success against slot tightness")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def plot_success_vs_tolerance(records_by_agent: dict[str, Sequence[Any]], path: str | Path) -> Path:
    """Success rate against the parking tolerance (:mod:`agents.evaluation.tolerance`'s
    ladder, loose to strict), one line per agent and one panel per kind, with 95 % Wilson
    intervals as error bars."""
    plt = _pyplot()
    by_agent = {a: [_as_dict(r) for r in recs] for a, recs in records_by_agent.items()}
    kinds = sorted({r["kind"] for recs in by_agent.values() for r in recs})
    fig, axes = plt.subplots(
        1, max(1, len(kinds)), figsize=(6 * max(1, len(kinds)), 4), squeeze=False
    )
    labels = [tolerance_label(p, h) for p, h in TOLERANCE_LADDER]
    for ax, kind in zip(axes[0], kinds, strict=False):
        for offset, (agent, recs) in enumerate(by_agent.items()):
            rungs = success_by_tolerance([r for r in recs if r["kind"] == kind])
            if not rungs[0]["episodes"]:
                continue
            ys = np.array([r["rate"] for r in rungs])
            yerr = np.array(
                [[y - r["ci95"][0], r["ci95"][1] - y] for y, r in zip(ys, rungs, strict=True)]
            ).T
            shift = (offset - (len(by_agent) - 1) / 2) * 0.05
            ax.errorbar(np.arange(len(rungs)) + shift, ys, yerr=np.maximum(yerr, 0.0), marker="o",
                        capsize=3, label=agent)  # fmt: skip
        ax.set_xticks(np.arange(len(labels)), labels, fontsize=8)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel("tolerance (position / heading), loose to strict")
        ax.set_ylabel("success rate")
        ax.set_title(f"{kind}: success against tolerance")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def pick_episode(records: Sequence[Any], kind: str) -> dict | None:
    """The episode to draw for ``kind``: the first success with a plan (as the paper shows
    a successful parking), else the first with a plan, else the first of that kind."""
    rows = [_as_dict(r) for r in records if _as_dict(r)["kind"] == kind]
    with_plan = [r for r in rows if r["series"].get("plans")]
    for group in ([r for r in with_plan if r["success"]], with_plan, rows):
        if group:
            return group[0]
    return None


def figure_names(agents: Sequence[str], kinds: Sequence[str]) -> list[str]:
    """The files :func:`make_all_plots` can write for these agent labels and kinds."""
    per_kind = ("path", "path_error", "speed")
    names = [f"{a}_{k}_{what}.png" for a in agents for k in kinds for what in per_kind]
    return [*names, "success_vs_tightness.png", "success_vs_tolerance.png"]


def make_all_plots(records_by_agent: dict[str, Sequence[Any]], out_dir: str | Path) -> list[Path]:
    """Every figure of an evaluation into ``out_dir``; returns the files written.

    Per agent and kind: ``<agent>_<kind>_path.png``, ``..._path_error.png``,
    ``..._speed.png`` (one episode, see :func:`pick_episode`); and
    ``success_vs_tightness.png`` and ``success_vs_tolerance.png`` for all agents.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    records_by_agent = {a: [_as_dict(r) for r in recs] for a, recs in records_by_agent.items()}
    written = []
    for agent, recs in records_by_agent.items():
        kinds = sorted({_as_dict(r)["kind"] for r in recs})
        for kind in kinds:
            rec = pick_episode(recs, kind)
            if rec is None or not rec.get("series"):
                continue
            stem = f"{agent}_{kind}"
            written.append(plot_path(rec, out / f"{stem}_path.png"))
            written.append(plot_path_error(rec, out / f"{stem}_path_error.png"))
            written.append(plot_speed(rec, out / f"{stem}_speed.png"))
    written.append(plot_success_vs_tightness(records_by_agent, out / "success_vs_tightness.png"))
    written.append(plot_success_vs_tolerance(records_by_agent, out / "success_vs_tolerance.png"))
    return written


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    with atomic_write(path) as handle:
        fig.savefig(handle, dpi=120, format=path.suffix.lstrip(".") or "png")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


# ----------------------------------------------------------------------------------------
# Videos
# ----------------------------------------------------------------------------------------


@dataclass
class Line:
    """One curve of a :class:`Panel`: ``y`` against ``x``, a matplotlib format string."""

    label: str
    x: Sequence[float]
    y: Sequence[float]
    style: str = "-"


@dataclass
class Panel:
    """One axes of :func:`plot_curves`."""

    ylabel: str
    lines: list[Line]
    xlabel: str = ""
    log_y: bool = False
    ylim: tuple[float, float] | None = None


def plot_curves(
    panels: Sequence[Panel], path: str | Path, title: str = "", columns: bool = False
) -> Path:
    """The training curves of a run: one panel per :class:`Panel`, stacked (or side by side
    with ``columns``), sharing the x axis when stacked. Lines without a finite value are
    left out (a validation loss of a fit with no held-out episode)."""
    plt = _pyplot()
    n = max(1, len(panels))
    shape, size = ((1, n), (4.5 * n, 3.5)) if columns else ((n, 1), (7, 3 * n))
    fig, axes = plt.subplots(*shape, figsize=size, sharex=not columns, squeeze=False)
    for ax, panel in zip(axes.reshape(-1), panels, strict=False):
        for line in panel.lines:
            y = np.asarray(line.y, dtype=float)
            if np.isfinite(y).any():
                ax.plot(np.asarray(line.x, dtype=float), y, line.style, label=line.label)
        ax.set_ylabel(panel.ylabel)
        if panel.xlabel:
            ax.set_xlabel(panel.xlabel)
        if panel.log_y:
            ax.set_yscale("log")
        if panel.ylim is not None:
            ax.set_ylim(*panel.ylim)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    return _save(fig, path)


def video_backend() -> str:
    """'mp4' when imageio with an ffmpeg plugin is installed, else 'gif' (Pillow)."""
    try:
        import imageio.v2  # noqa: F401
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return "gif"
    return "mp4"


def write_video(frames: Sequence[np.ndarray], stem: str | Path, fps: float = 10.0) -> Path:
    """Write rgb frames (each (H, W, 3) uint8) as ``stem.mp4`` or ``stem.gif``; return the path.

    mp4 (imageio + ffmpeg) when available, else an animated GIF with Pillow (always there,
    matplotlib needs it).
    """
    if not frames:
        raise ValueError("write_video needs at least one frame")
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    if video_backend() == "mp4":
        import imageio.v2 as imageio

        path = stem.with_suffix(".mp4")
        with atomic_path(path) as tmp:
            imageio.mimwrite(tmp, [np.asarray(f, dtype=np.uint8) for f in frames], fps=fps)
        return path
    from PIL import Image

    path = stem.with_suffix(".gif")
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    duration_ms = max(20, int(round(1000.0 / fps)))
    with atomic_write(path) as handle:
        images[0].save(
            handle,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=duration_ms,
            loop=0,
        )
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m agents.evaluation.plots RESULTS.json OUT_DIR``: redraw the figures of a saved run."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 2:
        print("usage: python -m agents.evaluation.plots RESULTS.json OUT_DIR", file=sys.stderr)
        return 2
    data = json.loads(Path(args[0]).read_text())
    by_agent = {name: s["episodes"] for name, s in data["agents"].items()}
    for p in make_all_plots(by_agent, args[1]):
        print(p)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
