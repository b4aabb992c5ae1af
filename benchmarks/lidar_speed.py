"""Speed of one HDL-32E revolution and of the perception pipeline on it, on one core.

Typical scenes (``generate_scene(kind, default_rng(seed + i), DEFAULT_CAR)``, both kinds,
the car at the 'near' start). Per scene: the scan (``HDL32E.scan``, default resolution:
2169 x 32 = 69,408 rays, noise and dropout on) and ``perceive`` on its points, each timed
``--repeats`` times; medians over all. Numba's compile time (first call, or loading the
on-disk cache) is measured apart and left out of the medians.

Anchor, in the same run: the straightforward per-ray caster ``reference_scan`` (pure
Python, every ray against every primitive). A full revolution takes it tens of seconds,
so it is timed on every ``--ref-stride``-th azimuth column and scaled to the full count
of columns (its cost is the same for every column: it tests every primitive). Printed:
the speed-up of the fast caster over it, in CPU time. Wall-clock medians are printed
with the machine's load average, and CPU time (``time.thread_time``) beside them: on a
shared machine the wall clock counts the time spent waiting for a core. Required (issue 3): scan + perception < 20 ms
median. The process is pinned to one core where the OS allows it.

    python benchmarks/lidar_speed.py --seed 0 --episodes 5 --json runs/lidar_speed.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from cores import pin_to_one_core  # benchmarks/cores.py, beside this script

from agents.files import write_text

t_import = time.perf_counter()
from autopark_env.lidar import HDL32E, LidarConfig, reference_scan  # noqa: E402
from autopark_env.perception import perceive  # noqa: E402
from autopark_env.scenarios import generate_scene  # noqa: E402
from autopark_env.vehicle_params import DEFAULT_CAR  # noqa: E402

t_import = time.perf_counter() - t_import


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seed", type=int, default=0, help="seed of the first scene")
    p.add_argument("--episodes", type=int, default=5, help="scenes per kind")
    p.add_argument("--json", type=str, default=None, help="write the figures here")
    p.add_argument("--repeats", type=int, default=20, help="timed runs per scene")
    p.add_argument(
        "--ref-stride",
        type=int,
        default=31,
        help="reference caster: every n-th azimuth column, scaled up",
    )
    args = p.parse_args()
    pinned = pin_to_one_core()

    lidar = HDL32E(LidarConfig())
    cfg = lidar.config
    # Compile (or load the cache of) every numba kernel once, and time that.
    warm = generate_scene("parallel", np.random.default_rng(10_000), DEFAULT_CAR)
    t0 = time.perf_counter()
    pose = lidar.sensor_pose(warm.start)
    perceive(lidar.scan(warm, pose, np.random.default_rng(0)), pose)
    first_call = time.perf_counter() - t0

    scan_ms, perc_ms, total_ms, ref_ms, n_points, n_prims = [], [], [], [], [], []
    scan_cpu, perc_cpu, total_cpu = [], [], []
    for kind in ("parallel", "perpendicular"):
        for i in range(args.episodes):
            scene = generate_scene(kind, np.random.default_rng(args.seed + i), DEFAULT_CAR)
            pose = lidar.sensor_pose(scene.start)
            rng = np.random.default_rng(args.seed + i)
            for _ in range(args.repeats):
                c0, t0 = time.thread_time(), time.perf_counter()
                points = lidar.scan(scene, pose, rng)
                c1, t1 = time.thread_time(), time.perf_counter()
                perceive(points, pose)
                c2, t2 = time.thread_time(), time.perf_counter()
                scan_ms.append((t1 - t0) * 1e3)
                perc_ms.append((t2 - t1) * 1e3)
                total_ms.append((t2 - t0) * 1e3)
                scan_cpu.append((c1 - c0) * 1e3)
                perc_cpu.append((c2 - c1) * 1e3)
                total_cpu.append((c2 - c0) * 1e3)
            n_points.append(points.shape[0])
            n_prims.append(len(scene.cars) * 2 + len(scene.boxes) + len(scene.cylinders))
            cols = np.arange(0, cfg.n_azimuth, args.ref_stride)
            c0 = time.thread_time()
            reference_scan(scene, pose, cfg, columns=cols)
            ref_ms.append((time.thread_time() - c0) * 1e3 * cfg.n_azimuth / cols.shape[0])

    med = {
        k: float(np.median(v))
        for k, v in (
            ("scan_ms", scan_ms),
            ("perception_ms", perc_ms),
            ("total_ms", total_ms),
            ("reference_scan_cpu_ms", ref_ms),
            ("scan_cpu_ms", scan_cpu),
            ("perception_cpu_ms", perc_cpu),
            ("total_cpu_ms", total_cpu),
        )
    }
    report = {
        "seed": args.seed,
        "episodes": args.episodes,
        "repeats": args.repeats,
        "pinned_to_one_core": pinned,
        "rays": cfg.n_beams * cfg.n_azimuth,
        "points_median": float(np.median(n_points)),
        "primitives_median": float(np.median(n_prims)),
        "import_s": t_import,
        "first_call_s": first_call,
        **med,
        "total_p95_ms": float(np.percentile(total_ms, 95)),
        "scan_min_ms": float(np.min(scan_ms)),
        "perception_min_ms": float(np.min(perc_ms)),
        "total_min_ms": float(np.min(total_ms)),
        "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "speedup_vs_reference": med["reference_scan_cpu_ms"] / med["scan_cpu_ms"],
        "reference_stride": args.ref_stride,
        "meets_20ms_wall": med["total_ms"] < 20.0,
        "meets_20ms_cpu": med["total_cpu_ms"] < 20.0,
    }
    print(
        f"{report['rays']} rays/revolution, median {report['points_median']:.0f} points, "
        f"{report['primitives_median']:.0f} primitives; pinned to one core: {pinned}"
    )
    print(f"first call (numba compile or cache load): {first_call:.2f} s; import {t_import:.2f} s")
    print(f"scan        median {med['scan_ms']:7.2f} ms   (min {report['scan_min_ms']:.2f})")
    print(
        f"perception  median {med['perception_ms']:7.2f} ms   (min {report['perception_min_ms']:.2f})"
    )
    print(
        f"total       median {med['total_ms']:7.2f} ms  (p95 {report['total_p95_ms']:.2f} ms)"
        f"  {'PASS' if report['meets_20ms_wall'] else 'FAIL'} < 20 ms (wall)"
    )
    print(
        f"(1-min load average of the machine: {report['load_average_1min']:.1f}; minima show"
        " the cost without contention)"
    )
    print(
        f"CPU time on its core: scan {med['scan_cpu_ms']:.2f} ms, perception "
        f"{med['perception_cpu_ms']:.2f} ms, total {med['total_cpu_ms']:.2f} ms  "
        f"{'PASS' if report['meets_20ms_cpu'] else 'FAIL'} < 20 ms (CPU)"
    )
    print(
        f"reference   median {med['reference_scan_cpu_ms']:9.0f} ms CPU per revolution "
        f"(every {args.ref_stride}th column, scaled)"
    )
    print(
        "speed-up of the scan over the reference caster (CPU time): "
        f"{report['speedup_vs_reference']:.0f}x"
    )
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        write_text(args.json, json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
