"""Collision checking speed: the compiled CollisionChecker against shapely, same poses.

For each TPCAP case (its obstacles, bounds and car), ``--episodes`` x 2000 random poses
in the planning area are checked by :class:`planners.CollisionChecker` (numba, exact) and
by shapely 2 (vectorised ``intersects`` of the footprint polygons with the union of the
obstacles, the anchor). Reported: microseconds per pose for both, their ratio, and the
number of disagreements (should be 0: both are exact; touching counts as collision).

    python benchmarks/collision_speed.py --episodes 5 --json runs/collision_speed.json
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
import shapely

from agents.files import write_text
from autopark_env.geometry import footprint_polygons
from planners import CollisionChecker
from planners.tpcap import load_case

_HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_CASES = os.path.normpath(os.path.join(_HERE, "..", "..", "shared", "benchmarks", "tpcap"))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--cases", default=DEFAULT_CASES)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=5, help="batches of 2000 poses per case")
    p.add_argument("--json", default=None)
    args = p.parse_args()
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    rng = np.random.default_rng(args.seed)
    rows = []
    for i in range(1, 21):
        problem = load_case(os.path.join(args.cases, f"Case{i}.csv"))
        checker = CollisionChecker.from_problem(problem)
        obstacles = shapely.union_all([shapely.Polygon(q) for q in problem.obstacles])
        shapely.prepare(obstacles)
        x0, x1, y0, y1 = problem.bounds
        area = shapely.box(x0, y0, x1, y1)
        checker.poses_collide(np.zeros((1, 3)))  # compile / load the kernel
        n = 2000 * args.episodes
        poses = np.column_stack(
            [rng.uniform(x0, x1, n), rng.uniform(y0, y1, n), rng.uniform(-np.pi, np.pi, n)]
        )
        t = time.perf_counter()
        ours = checker.poses_collide(poses)
        t_ours = time.perf_counter() - t
        t = time.perf_counter()
        cars = shapely.polygons(footprint_polygons(poses, problem.vehicle))
        anchor = shapely.intersects(cars, obstacles) | ~shapely.covers(area, cars)
        t_anchor = time.perf_counter() - t
        rows.append(
            {
                "case": i,
                "poses": n,
                "obstacles": len(problem.obstacles),
                "us_per_pose": 1e6 * t_ours / n,
                "shapely_us_per_pose": 1e6 * t_anchor / n,
                "speedup": t_anchor / t_ours,
                "colliding_fraction": float(ours.mean()),
                "disagreements": int(np.count_nonzero(ours != anchor)),
            }
        )
        r = rows[-1]
        print(
            f"case {i:2d} obstacles {r['obstacles']:3d}  ours {r['us_per_pose']:6.3f} us/pose  "
            f"shapely {r['shapely_us_per_pose']:6.2f} us/pose  x{r['speedup']:6.1f}  "
            f"colliding {r['colliding_fraction']:.2f}  disagreements {r['disagreements']}"
        )
    med = float(np.median([r["speedup"] for r in rows]))
    us = float(np.median([r["us_per_pose"] for r in rows]))
    bad = sum(r["disagreements"] for r in rows)
    print(f"median: {us:.3f} us/pose, {med:.0f}x shapely; disagreements in total: {bad}")
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        report = {"args": vars(args), "rows": rows, "median_speedup": med}
        write_text(args.json, json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
