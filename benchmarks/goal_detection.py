"""When the perceived goal appears, and how far it lies from the true one (``goal_source``).

The expert drives the main job's episodes (``evaluate.py``'s defaults: ``start="search"``,
LiDAR perception, the realistic imperfections); the env's observation carries the goal of
the slot its pipeline detects, fused over the scans (``goal_source="perception"``, the
default with LiDAR). Per episode: the step and simulated time of the first detection, the
perceived goal's error against the true goal (position [m], heading [deg]) at that step,
when the expert starts its manoeuvre (its first plan at the start point,
``parking_started_time_s``) and at the episode's end, the largest error after the first
detection, how often the goal jumps by more than 0.5 m between two steps, and the reward of
the first detected step against the placeholder's. Per kind: median, 95th percentile and
worst of each error.

    python benchmarks/goal_detection.py --episodes 10 --json runs/goal_detection.json

``--family NAME`` runs a scene family of ``autopark_env.scenarios.FAMILIES`` instead of the
default scenes (``--family angled``: the angled bays, whatever the kind).
"""

from __future__ import annotations

import argparse
import json
import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from agents.files import write_text

ENV_IDS = {
    "parallel": "autopark/ParallelParking-v0",
    "perpendicular": "autopark/PerpendicularParking-v0",
}


def _error(goal, true) -> tuple[float, float]:
    """Position [m] and heading [deg] error of ``goal`` against ``true`` (rear-axle poses)."""
    dyaw = math.remainder(goal[2] - true[2], 2.0 * math.pi)
    return math.hypot(goal[0] - true[0], goal[1] - true[1]), abs(math.degrees(dyaw))


def _start_error(seen: list[tuple], started: float | None) -> tuple[float, float] | None:
    """The error at the first detected step at or after ``started`` [s] (None: never)."""
    if started is None:
        return None
    at = next((row for row in seen if row[1] >= started - 1e-9), None)
    return None if at is None else _error(at[2], at[3])


def run(kind: str, seed: int, family: str = "default") -> dict:
    import gymnasium as gym

    import autopark_env  # noqa: F401  (registers the envs)
    from agents.evaluation.episode import rollout
    from agents.evaluation.runner import REALISTIC_IMPERFECTIONS
    from agents.policies.registry import make_agent

    config = {"start": "search", "perception": "lidar", **REALISTIC_IMPERFECTIONS}
    if family != "default":
        config["scene"] = {"family": family}
    agent = make_agent("expert", env_config=config, seed=seed)
    env = gym.make(ENV_IDS[kind], config={**config, **agent.env_overrides})
    trace: list[tuple] = []

    def on_reset(obs, info):
        trace.append((0, info["time"], info["perceived_goal"], info["goal"], None))

    def on_step(step):
        info = step.info
        trace.append(
            (step.index + 1, info["time"], info["perceived_goal"], info["goal"], step.reward)
        )

    out = rollout(env, agent, seed, on_reset=on_reset, on_step=on_step)
    started = agent.parking_started_time_s
    placeholder = env.unwrapped._reward.placeholder_reward
    env.close()
    seen = [row for row in trace if row[2] is not None]
    record = {
        "kind": kind,
        "family": family,
        "seed": seed,
        "success": out.success,
        "steps": out.steps,
        "detected": bool(seen),
        "placeholder_reward": placeholder,
    }
    if seen:
        first, last = seen[0], trace[-1]
        errors = [_error(g, t) for _, _, g, t, _ in seen]
        jumps = sum(
            1
            for a, b in zip(seen[:-1], seen[1:], strict=True)
            if math.hypot(a[2][0] - b[2][0], a[2][1] - b[2][1]) > 0.5
        )
        record.update(
            first_step=first[0],
            first_time_s=first[1],
            first_error=errors[0],
            start_time_s=started,
            start_error=_start_error(seen, started),
            final_error=_error(last[2], last[3]),
            max_error=(max(e[0] for e in errors), max(e[1] for e in errors)),
            jumps=jumps,
            first_reward=first[4],
        )
    return record


def _summary(records: list[dict]) -> str:
    lines = [
        "| kind | seed | ok | steps | first step | first t [s] | err at first [m, deg] | "
        "err at start [m, deg] | err at end [m, deg] | max err [m, deg] | jumps | "
        "reward at first |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in records:
        if not r["detected"]:
            lines.append(f"| {r['kind']} | {r['seed']} | {r['success']} | {r['steps']} | never |")
            continue
        e0, es, e1, em = r["first_error"], r["start_error"], r["final_error"], r["max_error"]
        reward = "-" if r["first_reward"] is None else f"{r['first_reward']:.2f}"
        start = "-" if es is None else f"{es[0]:.3f}, {es[1]:.2f}"
        lines.append(
            f"| {r['kind']} | {r['seed']} | {r['success']} | {r['steps']} | {r['first_step']} | "
            f"{r['first_time_s']:.1f} | {e0[0]:.3f}, {e0[1]:.2f} | {start} | "
            f"{e1[0]:.3f}, {e1[1]:.2f} | {em[0]:.3f}, {em[1]:.2f} | {r['jumps']} | {reward} |"
        )
    for kind in ENV_IDS:
        rs = [r for r in records if r["kind"] == kind and r["detected"]]
        if not rs:
            continue
        n = sum(r["kind"] == kind for r in records)
        lines.append(
            f"{kind}: detected {len(rs)}/{n}; median first step "
            f"{np.median([r['first_step'] for r in rs]):.0f} "
            f"({np.median([r['first_time_s'] for r in rs]):.1f} s)"
        )
        for key, name in (
            ("first_error", "first"),
            ("start_error", "start"),
            ("final_error", "end"),
        ):
            errs = np.array([r[key] for r in rs if r[key] is not None]).reshape(-1, 2)
            if len(errs) == 0:
                continue
            med, p95 = np.median(errs, axis=0), np.percentile(errs, 95, axis=0)
            worst = errs.max(axis=0)
            lines.append(
                f"  at {name} ({len(errs)}): median {med[0]:.3f} m, {med[1]:.2f} deg; "
                f"p95 {p95[0]:.3f} m, {p95[1]:.2f} deg; worst {worst[0]:.3f} m, {worst[1]:.2f} deg"
            )
    lines.append(f"placeholder reward {records[0]['placeholder_reward']:.3f}")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--episodes", type=int, default=10, help="episodes per kind")
    p.add_argument("--seed", type=int, default=1_000_000, help="first seed")
    p.add_argument("--kind", choices=["parallel", "perpendicular", "both"], default="both")
    p.add_argument("--family", default="default", help="scene family (scenarios.FAMILIES)")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--json", default=None)
    args = p.parse_args()
    if args.episodes < 1 or args.workers < 1:
        p.error("--episodes and --workers must be >= 1")
    from autopark_env.scenarios import FAMILIES

    if args.family not in FAMILIES:
        p.error(f"--family must be one of {sorted(FAMILIES)}, got {args.family!r}")
    kinds = list(ENV_IDS) if args.kind == "both" else [args.kind]
    jobs = [(k, args.seed + i, args.family) for k in kinds for i in range(args.episodes)]
    if args.workers == 1:
        records = []
        for job in jobs:
            records.append(run(*job))
            print(json.dumps(records[-1]), flush=True)
    else:
        with ProcessPoolExecutor(args.workers) as pool:
            records = list(pool.map(run, *zip(*jobs, strict=True)))
    print(_summary(records))
    if args.json:
        write_text(args.json, json.dumps(records, indent=1))


if __name__ == "__main__":
    main()
