"""Compare the steering laws of ``controllers.tracking`` on the same seeded paths.

Each episode draws one parking-like path (line and arc pieces, cusps; see
``controllers.simulation.random_path``) and drives it in closed loop on the car's dynamics
(fuzzy pedals, steering actuator, exact bicycle integration; 20 Hz plant, 10 Hz control)
with every steering law, under three conditions: ideal actuators and sensing; the expert's
"realistic" imperfections (steering lag 0.1 s and rate limit, pedal lag 0.2 s, 3 cm / 0.5 deg
localisation noise); the realistic case on a jagged polyline version of the path (nodes
every 0.5 m, heading constant between nodes, as a tree planner hands it over); and the
realistic case on shortest Reeds-Shepp paths at the car's minimum turning radius to random
goals within 6 m x 4 m (full-lock arcs, as the planners produce). Pure pursuit is the anchor:
the last table gives each method's medians as a ratio to it. Speed tracking: the signed
error |v| - |v_desired| over the steps with a non-zero desired speed.

    python benchmarks/tracking.py --seed 0 --episodes 40 --json runs/tracking.json
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass

import numpy as np

from agents.files import write_text
from autopark_env import DEFAULT_CAR
from controllers.simulation import (
    SimulationConfig,
    as_polyline_path,
    random_path,
    simulate_tracking,
)
from controllers.tracking import TRACKING_METHODS, TrackerConfig
from planners.reeds_shepp import reeds_shepp_shortest


@dataclass
class Args:
    seed: int = 0
    """Seed of the path generator and the sensor noise."""
    episodes: int = 30
    """Paths per condition."""
    json: str | None = None
    """Write the figures here as JSON."""


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=Args.seed)
    parser.add_argument("--episodes", type=int, default=Args.episodes)
    parser.add_argument("--json", type=str, default=None)
    ns = parser.parse_args()
    if ns.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {ns.episodes}")
    return Args(seed=ns.seed, episodes=ns.episodes, json=ns.json)


def summarise(values: list[float]) -> dict[str, float]:
    arr = np.asarray(values, dtype=float)
    return {
        "median": float(np.median(arr)),
        "p95": float(np.percentile(arr, 95)),
        "max": float(np.max(arr)),
    }


def main() -> None:
    args = parse_args()
    conditions = {
        "ideal": (SimulationConfig(), "line_arc"),
        "realistic": (SimulationConfig.realistic(), "line_arc"),
        "realistic_polyline": (SimulationConfig.realistic(), "polyline"),
        "realistic_reeds_shepp": (SimulationConfig.realistic(), "reeds_shepp"),
    }
    path_rng = np.random.default_rng(args.seed)
    line_arc = [random_path(path_rng, DEFAULT_CAR) for _ in range(args.episodes)]
    path_sets = {
        "line_arc": line_arc,
        "polyline": [as_polyline_path(p, d) for p, d in line_arc],
        "reeds_shepp": [],
    }
    while len(path_sets["reeds_shepp"]) < args.episodes:
        goal = (
            path_rng.uniform(-6, 6),
            path_rng.uniform(-4, 4),
            path_rng.uniform(-math.pi, math.pi),
        )
        rs = reeds_shepp_shortest((0.0, 0.0, 0.0), goal, DEFAULT_CAR.min_turning_radius)
        if rs is not None:
            path_sets["reeds_shepp"].append(rs.sample((0.0, 0.0, 0.0), 0.05))
    results: dict[str, dict] = {}
    for cond, (sim, kind) in conditions.items():
        for method in TRACKING_METHODS:
            rows = []
            wall = 0.0
            for i, (poses, dirs) in enumerate(path_sets[kind]):
                rng = np.random.default_rng([args.seed, i])  # same noise for every method
                t0 = time.perf_counter()
                run = simulate_tracking(
                    poses, dirs, DEFAULT_CAR, sim, TrackerConfig(method=method), rng=rng
                )
                wall += time.perf_counter() - t0
                rows.append(run)
            key = f"{cond}/{method}"
            speed_err = np.concatenate(
                [
                    np.abs(r.speed[r.desired_speed != 0])
                    - np.abs(r.desired_speed[r.desired_speed != 0])
                    for r in rows
                ]
            )
            results[key] = {
                "done_rate": float(np.mean([r.done for r in rows])),
                "max_tracking_error_m": summarise([r.max_cross_track_error for r in rows]),
                "final_position_error_m": summarise([r.final_position_error for r in rows]),
                "final_heading_error_deg": summarise(
                    [math.degrees(r.final_heading_error) for r in rows]
                ),
                "time_s": summarise([r.time_s for r in rows]),
                "speed_error_mps": {
                    "mean": float(np.mean(speed_err)),
                    "median_abs": float(np.median(np.abs(speed_err))),
                    "p95_abs": float(np.percentile(np.abs(speed_err), 95)),
                },
                "wall_s_per_episode": wall / len(rows),
            }
    print(f"{args.episodes} paths per condition, seed {args.seed}, DEFAULT_CAR")
    header = (
        f"{'condition/method':42s} {'done':>5s} {'maxXTE med/p95 [cm]':>20s} "
        f"{'final pos med/p95 [cm]':>23s} {'heading med/p95 [deg]':>22s} {'time med [s]':>12s} "
        f"{'speed err mean, |med|, |p95| [m/s]':>36s}"
    )
    print(header)
    for key, r in results.items():
        x, f, h = (
            r["max_tracking_error_m"],
            r["final_position_error_m"],
            r["final_heading_error_deg"],
        )
        v = r["speed_error_mps"]
        print(
            f"{key:42s} {r['done_rate']:5.2f} {100 * x['median']:9.1f} / {100 * x['p95']:6.1f}   "
            f"{100 * f['median']:10.1f} / {100 * f['p95']:6.1f}   "
            f"{h['median']:9.2f} / {h['p95']:6.2f}   {r['time_s']['median']:10.1f}   "
            f"{v['mean']:+13.3f}, {v['median_abs']:.3f}, {v['p95_abs']:.3f}"
        )
    print("\nratio to pure_pursuit (medians; < 1 is better)")
    for cond in conditions:
        anchor = results[f"{cond}/pure_pursuit"]
        for method in TRACKING_METHODS:
            r = results[f"{cond}/{method}"]
            ratios = {
                m: r[m]["median"] / max(anchor[m]["median"], 1e-9)
                for m in (
                    "max_tracking_error_m",
                    "final_position_error_m",
                    "final_heading_error_deg",
                )
            }
            r["ratio_to_pure_pursuit"] = ratios
            print(
                f"{cond + '/' + method:42s} "
                + "  ".join(f"{m} {v:5.2f}" for m, v in ratios.items())
            )
    if args.json:
        report = {"seed": args.seed, "episodes": args.episodes, "results": results}
        write_text(args.json, json.dumps(report, indent=2))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
