"""Parking planners on the environment's own scenes, against slot size / one-manoeuvre minimum.

For each kind (parallel, perpendicular) and each ratio of the free slot length (along the
row) to its one-manoeuvre minimum (``planners.slot_geometry``: eq 3 for parallel, eq 6 for
perpendicular, l_s = 0.2 m), ``--episodes`` scenes are drawn with
``autopark_env.scenarios.generate_scene`` (the ratio forced through ``SceneConfig``), and
each planner plans from the paper's start point to its parking point S (eq 10-18) among
the scene's obstacle polygons. Reported per cell: success rate, planning time (median,
p95), path length, gear shifts, nodes expanded, collision checks, and how many returned
paths fail an independent exact re-check (shapely). The plain RRT is the anchor of the
paper's efficiency claim: the last table gives ImprovedRRT / RRT ratios, measured in the
same run on the same problems.

    python benchmarks/planner_quality.py --seed 0 --episodes 20 --json runs/planner_quality.json
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field

import numpy as np
import shapely

from agents.files import write_text
from autopark_env import DEFAULT_CAR, TPCAP_CAR
from autopark_env.geometry import footprint_polygons
from autopark_env.scenarios import SceneConfig, generate_scene
from planners import RRT, ImprovedRRT, PlanningProblem
from planners.slot_geometry import (
    min_parallel_slot,
    min_perpendicular_slot,
    parallel_parking_poses,
    perpendicular_parking_poses,
)

SAFETY = 0.2  # l_s [m]
VEHICLES = {"default": DEFAULT_CAR, "tpcap": TPCAP_CAR}


@dataclass
class Args:
    seed: int = 0
    """Seed of the scenes (episode i uses seed + i) and of the planners."""
    episodes: int = 20
    """Scenes per kind and ratio."""
    json: str | None = None
    """Write the figures here as JSON."""
    ratios: list[float] = field(default_factory=lambda: [0.9, 1.0, 1.1, 1.2, 1.4, 1.6])
    """Slot length / one-manoeuvre minimum."""
    kinds: list[str] = field(default_factory=lambda: ["parallel", "perpendicular"])
    planners: list[str] = field(default_factory=lambda: ["ImprovedRRT", "RRT", "HybridAStar"])
    vehicle: str = "default"
    """'default' (DEFAULT_CAR) or 'tpcap' (TPCAP_CAR)."""


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=Args.seed)
    parser.add_argument("--episodes", type=int, default=Args.episodes)
    parser.add_argument("--json", type=str, default=None)
    parser.add_argument("--ratios", type=float, nargs="+", default=Args().ratios)
    parser.add_argument("--kinds", nargs="+", default=Args().kinds,
                        choices=["parallel", "perpendicular"])  # fmt: skip
    parser.add_argument("--planners", nargs="+", default=Args().planners,
                        choices=["ImprovedRRT", "RRT", "HybridAStar"])  # fmt: skip
    parser.add_argument("--vehicle", default="default", choices=sorted(VEHICLES))
    ns = parser.parse_args()
    if ns.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {ns.episodes}")
    if any(not 0.5 <= r <= 3.0 for r in ns.ratios):
        parser.error(f"--ratios must lie in [0.5, 3], got {ns.ratios}")
    return Args(ns.seed, ns.episodes, ns.json, ns.ratios, ns.kinds, ns.planners, ns.vehicle)


def make_planner(name: str, seed: int):
    if name == "ImprovedRRT":
        return ImprovedRRT(seed=seed)
    if name == "RRT":
        return RRT(seed=seed)
    from planners.hybrid_astar import HybridAStar  # optional: the other helper's module

    return HybridAStar()


def make_problem(kind: str, ratio: float, seed: int, vehicle=DEFAULT_CAR) -> PlanningProblem:
    rng = np.random.default_rng(seed)
    if kind == "parallel":
        r = ratio * min_parallel_slot(vehicle, SAFETY).length / vehicle.length
        scene = generate_scene(kind, rng, vehicle, SceneConfig(parallel_slot_length=(r, r)))
        start, goal = parallel_parking_poses(scene.slot, vehicle, SAFETY)
    else:
        r = ratio * min_perpendicular_slot(vehicle, SAFETY).length / vehicle.width
        scene = generate_scene(kind, rng, vehicle, SceneConfig(perpendicular_slot_width=(r, r)))
        start, goal = perpendicular_parking_poses(scene.slot, vehicle, SAFETY)
    return PlanningProblem(start, goal, scene.obstacle_polygons(), vehicle, bounds=scene.bounds)


def path_is_valid(plan, problem) -> bool:
    """Independent exact re-check: end poses, spacing, curvature, no footprint overlap."""
    v = problem.vehicle
    poses = plan.poses
    if np.abs(poses[0, :2] - problem.start[:2]).max() > 1e-3:
        return False
    if np.abs(poses[-1, :2] - problem.goal[:2]).max() > 1e-3:
        return False
    step = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    dyaw = np.abs(np.angle(np.exp(1j * np.diff(poses[:, 2]))))
    moving = step > 1e-6
    if step.max() > 0.1 + 1e-6 or np.any(dyaw[moving] / step[moving] > v.max_curvature * 1.001):
        return False
    bodies = shapely.polygons(footprint_polygons(poses, v))
    return not any(
        np.any(shapely.intersects(bodies, shapely.Polygon(ob).buffer(0)))
        for ob in problem.obstacles
    )


def summarise(rows: list[dict]) -> dict:
    ok = [r for r in rows if r["success"]]
    t = np.array([r["time_s"] for r in rows])

    def med(key):
        return float(np.median([r[key] for r in ok])) if ok else float("nan")

    return {
        "episodes": len(rows),
        "success_rate": len(ok) / len(rows),
        "time_median_s": float(np.median(t)),
        "time_p95_s": float(np.percentile(t, 95)),
        "time_median_success_s": med("time_s"),
        "path_length_median_m": med("length"),
        "gear_shifts_mean": float(np.mean([r["shifts"] for r in ok])) if ok else float("nan"),
        "nodes_expanded_median": float(np.median([r["nodes"] for r in rows])),
        "collision_checks_median": float(np.median([r["checks"] for r in rows])),
        "invalid_paths": sum(not r["valid"] for r in ok),
        "failure_reasons": sorted(
            {r["reason"].split(" after")[0] for r in rows if not r["success"]}
        ),
    }


def main() -> None:
    args = parse_args()
    planners = []
    for name in args.planners:
        try:
            make_planner(name, 0)
            planners.append(name)
        except ImportError as err:
            print(f"skipping {name}: {err}")
    # Warm up compiled kernels (numba) outside the timings.
    vehicle = VEHICLES[args.vehicle]
    warm = make_problem("parallel", 1.2, args.seed, vehicle)
    for name in planners:
        make_planner(name, args.seed).plan(warm)

    results: dict = {}
    t_all = time.perf_counter()
    for kind in args.kinds:
        for ratio in args.ratios:
            problems = [
                make_problem(kind, ratio, args.seed + i, vehicle) for i in range(args.episodes)
            ]
            for name in planners:
                rows = []
                for i, problem in enumerate(problems):
                    plan = make_planner(name, args.seed + i).plan(problem)
                    rows.append({
                        "success": bool(plan.success),
                        "time_s": plan.planning_time_s,
                        "length": plan.path_length,
                        "shifts": plan.gear_shifts,
                        "nodes": plan.stats.get("nodes_expanded", 0),
                        "checks": plan.stats.get("collision_checks", 0),
                        "valid": path_is_valid(plan, problem) if plan.success else True,
                        "reason": plan.reason,
                    })  # fmt: skip
                results.setdefault(kind, {}).setdefault(f"{ratio:g}", {})[name] = summarise(rows)

    header = (f"{'kind':<14}{'ratio':>6} {'planner':<12}{'succ':>6}{'t_med':>8}{'t_p95':>8}"
              f"{'len':>7}{'shifts':>7}{'nodes':>8}{'checks':>9}{'bad':>4}")  # fmt: skip
    print(header)
    for kind, by_ratio in results.items():
        for ratio, by_planner in by_ratio.items():
            for name, s in by_planner.items():
                print(
                    f"{kind:<14}{ratio:>6} {name:<12}{s['success_rate']:>6.0%}"
                    f"{s['time_median_s']:>8.3f}{s['time_p95_s']:>8.3f}"
                    f"{s['path_length_median_m']:>7.2f}{s['gear_shifts_mean']:>7.2f}"
                    f"{s['nodes_expanded_median']:>8.0f}{s['collision_checks_median']:>9.0f}"
                    f"{s['invalid_paths']:>4}"
                )
    ratios = {}
    if "ImprovedRRT" in planners and "RRT" in planners:
        print("\nImprovedRRT / RRT (same problems): success difference, median time, median nodes")
        for kind, by_ratio in results.items():
            for ratio, by_planner in by_ratio.items():
                a, b = by_planner["ImprovedRRT"], by_planner["RRT"]
                row = {
                    "success_diff": a["success_rate"] - b["success_rate"],
                    "time_ratio": a["time_median_s"] / max(b["time_median_s"], 1e-9),
                    "nodes_ratio": a["nodes_expanded_median"] / max(b["nodes_expanded_median"], 1),
                    "checks_ratio": a["collision_checks_median"]
                    / max(b["collision_checks_median"], 1),
                }
                ratios.setdefault(kind, {})[ratio] = row
                print(
                    f"{kind:<14}{ratio:>6}  success {row['success_diff']:+.0%}  time x"
                    f"{row['time_ratio']:.2f}  nodes x{row['nodes_ratio']:.2f}"
                    f"  checks x{row['checks_ratio']:.2f}"
                )
    print(f"\ntotal wall time {time.perf_counter() - t_all:.1f} s")
    if args.json:
        report = {"args": args.__dict__, "results": results, "improved_vs_plain": ratios}
        write_text(args.json, json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
