"""What one LiDAR scan shows of each public TPCAP case, from the case's start pose.

For each case (``read_case`` + ``case_scene``: the competition's car, each obstacle polygon
an upright prism 1.5 m tall) the HDL-32E of ``autopark/TPCAP-v0`` (default
``LidarConfig``: noise and dropout on) takes one revolution from the sensor pose at the
start, and the env's pipeline (``perceive`` with the env's ``PerceptionConfig()``) turns
it into rectangles: the calls the env's ``reset`` makes with ``perception="lidar"``.
Columns, per case:

- polygons: the case's obstacles;
- hit: those at least one ray hits (noise-free ``HDL32E.cast``);
- in ROI: those reaching into the pipeline's region of interest (8 m behind, 16 m ahead,
  10 m right, 8 m left of the sensor), seen or hidden;
- detected: those with a rectangle whose centre lies within ``--match-m`` (1 m) of the
  polygon, or which overlaps it (one rectangle may match several neighbouring polygons);
  nearest: those that are, for some rectangle, the polygon nearest its centre (a
  rectangle counts once); rects: the rectangles found; unmatched: rectangles near no
  polygon;
- returns: the scan's returns from the prisms (noise-free cast), of about 49,900 rays that
  hit something (every downward ray meets the ground or a prism within 100 m);
- scan and perceive: CPU time per revolution (``time.thread_time``, median of
  ``--repeats``, the process pinned to one core where the OS allows it).

    PYTHONPATH=. python benchmarks/tpcap_lidar.py --seed 0 --repeats 5
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np
import shapely
from cores import pin_to_one_core  # benchmarks/cores.py, beside this script

from agents.files import write_text
from autopark_env.geometry import rectangle_polygon
from autopark_env.lidar import HDL32E, LidarConfig, scene_primitives
from autopark_env.perception import PerceptionConfig, perceive
from autopark_env.tpcap_case import case_scene, read_case
from autopark_env.vehicle_params import TPCAP_CAR

_HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_CASES = os.path.normpath(os.path.join(_HERE, "..", "..", "shared", "benchmarks", "tpcap"))
_POLYGON_KIND = 3  # autopark_env.lidar's packed-table kind of a polygon row


def roi_polygon(sensor_pose, config: PerceptionConfig) -> shapely.Polygon:
    """The pipeline's region of interest in the world frame."""
    sx, sy, _, syaw = sensor_pose
    c, s = np.cos(syaw), np.sin(syaw)
    corners = np.array(
        [
            (-config.roi_back, -config.roi_right),
            (config.roi_front, -config.roi_right),
            (config.roi_front, config.roi_left),
            (-config.roi_back, config.roi_left),
        ]
    )
    world = np.stack(
        [sx + c * corners[:, 0] - s * corners[:, 1], sy + s * corners[:, 0] + c * corners[:, 1]], 1
    )
    return shapely.Polygon(world)


def detected(polygons: list[shapely.Polygon], rectangles: np.ndarray, match_m: float):
    """Which polygons a rectangle matches (centre within ``match_m`` or overlapping), which
    are the polygon nearest a matching rectangle's centre, and how many rectangles match
    none."""
    found = np.zeros(len(polygons), dtype=bool)
    nearest = np.zeros(len(polygons), dtype=bool)
    unmatched = 0
    for r in rectangles:
        rect = shapely.Polygon(rectangle_polygon(*r))
        gaps = shapely.distance(shapely.Point(r[:2]), polygons)
        hits = (gaps <= match_m) | np.array([rect.intersection(p).area > 0 for p in polygons])
        found |= hits
        if hits.any():
            nearest[int(np.argmin(np.where(hits, gaps, np.inf)))] = True
        else:
            unmatched += 1
    return found, nearest, unmatched


def case_row(path: str, number: int, seed: int, repeats: int, match_m: float) -> dict:
    """One case: the scan and the pipeline from its start pose, timed; the matches."""
    case = read_case(path)
    scene = case_scene(case, TPCAP_CAR)
    lidar = HDL32E(LidarConfig())
    config = PerceptionConfig()
    pose = lidar.sensor_pose(scene.start)
    scan_cpu, perceive_cpu = [], []
    for _ in range(repeats):
        rng = np.random.default_rng(seed)
        c0 = time.thread_time()
        points = lidar.scan(scene, pose, rng)
        c1 = time.thread_time()
        result = perceive(points, pose, config)
        c2 = time.thread_time()
        scan_cpu.append((c1 - c0) * 1e3)
        perceive_cpu.append((c2 - c1) * 1e3)
    prims = scene_primitives(scene)
    rows = np.flatnonzero(prims[:, 0] == _POLYGON_KIND)
    hit_id = lidar.cast(scene, pose).hit_id
    hit_rows = set(np.unique(hit_id).tolist())
    polygons = [shapely.Polygon(p.polygon()) for p in scene.polygon_obstacles]
    roi = roi_polygon(pose, config)
    in_roi = np.array([roi.intersects(p) for p in polygons])
    found, nearest, unmatched = detected(polygons, result.rectangles, match_m)
    return {
        "case": number,
        "polygons": len(polygons),
        "hit": int(sum(int(r) in hit_rows for r in rows)),
        "in_roi": int(in_roi.sum()),
        "detected": int(found.sum()),
        "detected_in_roi": int((found & in_roi).sum()),
        "nearest": int(nearest.sum()),
        "rectangles": int(result.rectangles.shape[0]),
        "unmatched_rectangles": unmatched,
        "points": int(points.shape[0]),
        "prism_returns": int(np.isin(hit_id, rows).sum()),
        "scan_cpu_ms": statistics.median(scan_cpu),
        "perceive_cpu_ms": statistics.median(perceive_cpu),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--cases", default=DEFAULT_CASES, help="folder of Case1.csv .. Case20.csv")
    p.add_argument("--episodes", type=int, default=20, help="how many cases, from Case1")
    p.add_argument("--seed", type=int, default=0, help="seed of the scan's noise")
    p.add_argument("--repeats", type=int, default=5, help="timed scans per case")
    p.add_argument("--match-m", type=float, default=1.0, help="centre-to-polygon match [m]")
    p.add_argument("--json", default=None, help="write the figures here")
    args = p.parse_args()
    if not 1 <= args.episodes <= 20:
        p.error(f"--episodes must lie in 1..20, got {args.episodes}")
    if args.repeats < 1:
        p.error(f"--repeats must be >= 1, got {args.repeats}")
    if not args.match_m >= 0.0:
        p.error(f"--match-m must be >= 0, got {args.match_m}")
    if not os.path.isdir(args.cases):
        p.error(f"--cases {args.cases!r} is not a folder")
    pinned = pin_to_one_core()
    # Compile (or load the cache of) the kernels before anything is timed.
    t0 = time.perf_counter()
    case_row(os.path.join(args.cases, "Case1.csv"), 1, args.seed, 1, args.match_m)
    first_call = time.perf_counter() - t0

    rows = []
    print(
        "case  polygons  hit  in ROI  detected (in ROI)  nearest  rects  unmatched  returns  "
        "scan ms  perceive ms"
    )
    for i in range(1, args.episodes + 1):
        row = case_row(
            os.path.join(args.cases, f"Case{i}.csv"), i, args.seed, args.repeats, args.match_m
        )
        rows.append(row)
        print(
            f"{i:4d}  {row['polygons']:8d}  {row['hit']:3d}  {row['in_roi']:6d}  "
            f"{row['detected']:8d} ({row['detected_in_roi']:2d})      {row['nearest']:7d}  "
            f"{row['rectangles']:5d}  {row['unmatched_rectangles']:9d}  "
            f"{row['prism_returns']:7d}  {row['scan_cpu_ms']:7.1f}  "
            f"{row['perceive_cpu_ms']:11.1f}",
            flush=True,
        )
    keys = ("polygons", "hit", "in_roi", "detected", "detected_in_roi", "nearest", "rectangles")
    total = {k: sum(r[k] for r in rows) for k in keys}
    scan = statistics.median(r["scan_cpu_ms"] for r in rows)
    perc = statistics.median(r["perceive_cpu_ms"] for r in rows)
    print(
        f"all   {total['polygons']:8d}  {total['hit']:3d}  {total['in_roi']:6d}  "
        f"{total['detected']:8d} ({total['detected_in_roi']:2d})      {total['nearest']:7d}  "
        f"{total['rectangles']:5d}"
    )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"median over the cases: scan {scan:.1f} ms, perceive {perc:.1f} ms of CPU per "
        f"revolution; first call (numba compile or cache load) {first_call:.1f} s; pinned to "
        f"one core: {pinned}; 1-min load average {load:.1f}"
    )
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        report = {
            "args": vars(args),
            "pinned_to_one_core": pinned,
            "load_average_1min": load,
            "first_call_s": first_call,
            "total": total,
            "median_scan_cpu_ms": scan,
            "median_perceive_cpu_ms": perc,
            "cases": rows,
        }
        write_text(args.json, json.dumps(report, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
