"""Tune and diagnose the expert agent: success, errors and where its goal estimate goes wrong.

``evaluate.py`` gives the official figures; this script adds what tuning needs: the error
of the expert's own goal estimate (from the LiDAR) against the env's goal, the phase it
ended in, its last error and its event log for every failure, and the expert's decision
time per step against the env's step time in the same run (the anchor).

    python benchmarks/expert.py --episodes 10 --start near --kind both --workers 2

Every run uses the paper's task settings by default: LiDAR perception, steering lag 0.1 s,
pedal lag 0.2 s, localisation noise 0.03 m.
"""

from __future__ import annotations

import argparse
import ast
import json
import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from agents.files import write_text

ENV_IDS = {
    "parallel": "autopark/ParallelParking-v0",
    "perpendicular": "autopark/PerpendicularParking-v0",
}


def run(
    kind: str, seed: int, start: str, planner: str, noise: float, expert_config: dict | None = None
) -> dict:
    import gymnasium as gym

    import autopark_env  # noqa: F401
    from agents.evaluation.episode import rollout
    from agents.policies.expert import ExpertAgent

    config = {
        "start": start,
        "perception": "lidar",
        "steering_lag_s": 0.1,
        "pedal_lag_s": 0.2,
        "localization_noise_m": noise,
    }
    agent = ExpertAgent(config, planner=planner, config=expert_config)
    env = gym.make(ENV_IDS[kind], config={**config, **agent.env_overrides})
    max_track = 0.0
    collided = False

    def watch(step) -> None:
        nonlocal max_track, collided
        info = step.info
        collided = collided or bool(info["collision"]) or bool(info.get("out_of_bounds"))
        path = agent.planned_path
        if path is not None:
            pose = np.asarray(info["rear_axle_pose"])
            max_track = max(max_track, float(np.min(np.hypot(*(path[:, :2] - pose[:2]).T))))

    outcome = rollout(env, agent, seed, on_step=watch)
    env.close()
    info, steps = outcome.final_info, outcome.steps
    t_predict = sum(outcome.decision_times_s)
    t_env = outcome.wall_time_s - t_predict  # the env's steps and reset
    goal = np.asarray(info["goal"], dtype=float)
    est = agent.estimate
    est_pos = est_head = math.nan
    if est is not None:
        est_pos = float(np.hypot(*(est.goal[:2] - goal[:2])))
        est_head = math.degrees(abs(math.remainder(est.goal[2] - goal[2], 2 * math.pi)))
    started = agent.parking_started_time_s
    success = bool(info["is_success"])
    return {
        "kind": kind,
        "seed": seed,
        "success": success,
        "collision": collided,
        "final_position_error_m": float(info["position_error_m"]),
        "final_heading_error_deg": float(info["heading_error_deg"]),
        "max_tracking_error_m": max_track,
        "time_to_park_s": float(info["time"] - started)
        if success and started is not None
        else math.nan,
        "episode_time_s": float(info["time"]),
        "planning_time_s": float(agent.planning_time_s),
        "goal_estimate_error_m": est_pos,
        "goal_estimate_heading_error_deg": est_head,
        "phase": agent.phase,
        "last_error": agent.last_error,
        "events": agent.events,
        "predict_ms_per_step": 1e3 * t_predict / steps,
        "env_ms_per_step": 1e3 * t_env / steps,
    }


def _median(records, key):
    vals = [r[key] for r in records if math.isfinite(r[key])]
    return (float(np.median(vals)), float(np.percentile(vals, 95))) if vals else (math.nan,) * 2


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1_000_000, help="first episode seed")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per kind")
    parser.add_argument("--json", default=None, help="write the records to this file")
    parser.add_argument("--start", default="search", choices=("search", "near"))
    parser.add_argument("--kind", default="both", choices=("both", "parallel", "perpendicular"))
    parser.add_argument(
        "--planner", default="improved_rrt", choices=("improved_rrt", "hybrid_astar")
    )
    parser.add_argument("--noise", type=float, default=0.03, help="localisation noise [m]")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument(
        "--expert-config",
        action="append",
        default=[],
        help="ExpertConfig KEY=VALUE (repeatable; Python literals)",
    )
    args = parser.parse_args()
    kinds = ("parallel", "perpendicular") if args.kind == "both" else (args.kind,)
    expert_config = {}
    for item in args.expert_config:
        key, _, value = item.partition("=")
        try:
            expert_config[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            expert_config[key] = value
    jobs = [
        (k, args.seed + i, args.start, args.planner, args.noise, expert_config)
        for k in kinds
        for i in range(args.episodes)
    ]
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            records = list(pool.map(run, *zip(*jobs, strict=True)))
    else:
        records = [run(*job) for job in jobs]
    summary = {}
    for kind in kinds:
        rec = [r for r in records if r["kind"] == kind]
        s = {
            "episodes": len(rec),
            "success_rate": float(np.mean([r["success"] for r in rec])),
            "collision_rate": float(np.mean([r["collision"] for r in rec])),
        }
        for key in (
            "final_position_error_m",
            "final_heading_error_deg",
            "max_tracking_error_m",
            "time_to_park_s",
            "planning_time_s",
            "goal_estimate_error_m",
            "goal_estimate_heading_error_deg",
            "predict_ms_per_step",
            "env_ms_per_step",
        ):
            s[key] = _median(rec, key)
        s["predict_to_env_time_ratio"] = s["predict_ms_per_step"][0] / s["env_ms_per_step"][0]
        summary[kind] = s
        print(
            f"== {kind} ({args.start} start, {args.planner}, noise {args.noise} m): "
            f"success {s['success_rate']:.0%}, collisions {s['collision_rate']:.0%}"
        )
        for key, value in s.items():
            if isinstance(value, tuple):
                print(f"   {key:34s} median {value[0]:8.3f}   p95 {value[1]:8.3f}")
        print(f"   expert decision time / env step time: {s['predict_to_env_time_ratio']:.2f}")
        for r in rec:
            if not r["success"]:
                print(
                    f"   FAILED seed {r['seed']}: phase {r['phase']}, "
                    f"pos {r['final_position_error_m']:.3f} m, "
                    f"error {r['last_error'] and r['last_error'].splitlines()[0]}"
                )
                for t, e in r["events"]:
                    print(f"      {t:6.1f} s  {e}")
    if args.json:
        report = {"args": vars(args), "summary": summary, "episodes": records}
        write_text(args.json, json.dumps(report, indent=1, default=str))


if __name__ == "__main__":
    main()
