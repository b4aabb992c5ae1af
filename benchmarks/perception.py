"""Quality of the LiDAR perception against the true scene, for both box-fitting methods.

Seeded scenes of both kinds (``generate_scene(kind, default_rng(seed + i), DEFAULT_CAR)``).
In each, the car is placed in the aisle, heading along it, at the scene's 'near' start
and at search positions that put the slot centre 2 m behind, 3 m and 8 m ahead of the
sensor (lateral offset and heading of the 'near' start). Each view is scanned once
(the same cloud for both methods) and perceived.

- Rectangles: every true parked car whose outline lies inside the region of interest is
  matched to the detected rectangle with the nearest centre (within 1.5 m); errors of the
  centre [m], of the yaw (mod 180 deg) [deg], of length and width [m]; median and p95.
  Unmatched cars count as missed.
- Slots: ``detect_slots`` with the planners' minimum sizes
  (``planners.slot_geometry.min_parallel_slot`` / ``min_perpendicular_slot`` lengths).
  A view "shows" the slot when both of its ends lie inside the ROI with 0.5 m to spare. A
  detection matches the true slot when it has its kind, its centre lies within 1 m of it
  along the row and 1.5 m across. Recall = matched views / views that show the slot;
  precision = matching detections / all detections. Required (issue 3) on slots at least
  1.1 x the minimum length: recall >= 98 %, precision >= 95 %; slot length error median
  < 10 cm; L-shape yaw error median < 2 deg.

    python benchmarks/perception.py --seed 0 --episodes 30 --json runs/perception.json
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agents.files import write_text
from autopark_env.lidar import HDL32E, LidarConfig
from autopark_env.perception import PerceptionConfig, perceive
from autopark_env.perception.slots import detect_slots
from autopark_env.scenarios import generate_scene
from autopark_env.vehicle_params import DEFAULT_CAR
from planners.slot_geometry import min_parallel_slot, min_perpendicular_slot

METHODS = ("l_shape", "min_area")
KINDS = ("parallel", "perpendicular")
SEARCH_OFFSETS = (-2.0, 3.0, 8.0)
"""Slot centre ahead of the sensor at the search positions [m]."""


@dataclass
class Args:
    seed: int = 0
    """Seed of the first scene (scene i of each kind uses seed + i)."""
    episodes: int = 30
    """Scenes per kind."""
    json: str | None = None
    """Write the figures to this JSON file."""


def _yaw_error_deg(a: float, b: float) -> float:
    d = (a - b + math.pi / 2) % math.pi - math.pi / 2
    return abs(math.degrees(d))


def _views(scene, lidar: HDL32E):
    """Rear-axle poses: the near start and the search positions."""
    sx, sy, syaw = scene.start
    yield "near", (sx, sy, syaw)
    for off in SEARCH_OFFSETS:
        # Put the sensor `off` behind the slot centre, along the aisle.
        x = scene.slot.x - off - lidar.config.mount_x * math.cos(syaw)
        yield f"search{off:+.0f}", (x, sy, syaw)


def _rect_errors(rects: np.ndarray, scene, sensor_pose, pcfg: PerceptionConfig) -> dict:
    sx, sy, _, syaw = sensor_pose
    c, s = math.cos(syaw), math.sin(syaw)
    out = {"centre": [], "yaw": [], "length": [], "width": [], "missed": 0, "cars": 0}
    for car in scene.cars:
        poly = car.polygon()
        dx, dy = poly[:, 0] - sx, poly[:, 1] - sy
        u, v = c * dx + s * dy, -s * dx + c * dy
        inside = (
            (u >= -pcfg.roi_back).all()
            and (u <= pcfg.roi_front).all()
            and (v >= -pcfg.roi_right).all()
            and (v <= pcfg.roi_left).all()
        )
        if not inside:
            continue
        out["cars"] += 1
        if rects.shape[0] == 0:
            out["missed"] += 1
            continue
        d = np.hypot(rects[:, 0] - car.x, rects[:, 1] - car.y)
        k = int(np.argmin(d))
        if d[k] > 1.5:
            out["missed"] += 1
            continue
        r = rects[k]
        out["centre"].append(float(d[k]))
        out["yaw"].append(_yaw_error_deg(r[2], car.yaw))
        out["length"].append(float(abs(r[3] - car.length)))
        out["width"].append(float(abs(r[4] - car.width)))
    return out


def _stats(values) -> dict:
    arr = np.asarray(values, dtype=float)
    if arr.size == 0:
        return {"median": None, "p95": None, "n": 0}
    return {
        "median": float(np.median(arr)),
        "p95": float(np.percentile(arr, 95)),
        "n": int(arr.size),
    }


def run(args: Args) -> dict:
    lidar = HDL32E(LidarConfig())
    minimum = {
        "parallel": min_parallel_slot(DEFAULT_CAR).length,
        "perpendicular": min_perpendicular_slot(DEFAULT_CAR).length,
    }
    acc = {
        m: {
            "centre": [],
            "yaw": [],
            "length": [],
            "width": [],
            "missed": 0,
            "cars": 0,
            "slot_len": [],
            "slot_along": [],
            "slot_across": [],
            "slot_yaw": [],
            "slot_depth": [],
            "shown": 0,
            "found": 0,
            "detections": 0,
            "true_detections": 0,
            "shown_all": 0,
            "found_all": 0,
            "detections_all": 0,
            "true_detections_all": 0,
            "by_kind": {k: {"shown": 0, "found": 0, "detections": 0, "true": 0} for k in KINDS},
        }
        for m in METHODS
    }
    configs = {m: PerceptionConfig(box_method=m) for m in METHODS}
    t0 = time.perf_counter()
    n_views = 0
    for kind in KINDS:
        for i in range(args.episodes):
            scene = generate_scene(kind, np.random.default_rng(args.seed + i), DEFAULT_CAR)
            slot = scene.slot
            big = slot.length >= 1.1 * minimum[kind]
            for j, (_, pose) in enumerate(_views(scene, lidar)):
                spose = lidar.sensor_pose(pose)
                rng = np.random.default_rng([args.seed, i, j, KINDS.index(kind)])
                points = lidar.scan(scene, spose, rng)
                n_views += 1
                # Does the view show the whole slot?
                c, s = math.cos(spose[3]), math.sin(spose[3])
                ends = np.array(
                    [[slot.x - slot.length / 2, slot.y], [slot.x + slot.length / 2, slot.y]]
                )
                u = c * (ends[:, 0] - spose[0]) + s * (ends[:, 1] - spose[1])
                pc = configs["l_shape"]
                shown = bool((u >= -pc.roi_back + 0.5).all() and (u <= pc.roi_front - 0.5).all())
                for m in METHODS:
                    a = acc[m]
                    res = perceive(points, spose, configs[m])
                    e = _rect_errors(res.rectangles, scene, spose, configs[m])
                    for key in ("centre", "yaw", "length", "width"):
                        a[key].extend(e[key])
                    a["missed"] += e["missed"]
                    a["cars"] += e["cars"]
                    slots = detect_slots(
                        res.rectangles, (spose[0], spose[1], spose[3]), minimum, kerbs=res.kerbs
                    )
                    matches = []
                    for q in slots:
                        du = (q.x - slot.x) * math.cos(slot.yaw) + (q.y - slot.y) * math.sin(
                            slot.yaw
                        )
                        dv = -(q.x - slot.x) * math.sin(slot.yaw) + (q.y - slot.y) * math.cos(
                            slot.yaw
                        )
                        if q.kind == slot.kind and abs(du) <= 1.0 and abs(dv) <= 1.5:
                            matches.append((q, du, dv))
                    sfx = "" if big else None
                    for suffix in ("_all", sfx):
                        if suffix is None:
                            continue
                        a["detections" + suffix] += len(slots)
                        a["true_detections" + suffix] += min(len(matches), 1)
                        if shown:
                            a["shown" + suffix] += 1
                            a["found" + suffix] += bool(matches)
                    if big:
                        bk = a["by_kind"][kind]
                        bk["detections"] += len(slots)
                        bk["true"] += min(len(matches), 1)
                        if shown:
                            bk["shown"] += 1
                            bk["found"] += bool(matches)
                    if matches:
                        q, du, dv = matches[0]
                        a["slot_len"].append(abs(q.length - slot.length))
                        a["slot_along"].append(abs(du))
                        a["slot_across"].append(abs(dv))
                        a["slot_yaw"].append(_yaw_error_deg(q.yaw, slot.yaw))
                        a["slot_depth"].append(abs(q.depth - slot.depth))
    wall = time.perf_counter() - t0
    report = {
        "seed": args.seed,
        "episodes": args.episodes,
        "views": n_views,
        "min_slot_length": minimum,
        "wall_s": wall,
        "methods": {},
    }
    for m in METHODS:
        a = acc[m]

        def ratio(num, den):
            return None if den == 0 else num / den

        report["methods"][m] = {
            "rect_centre_m": _stats(a["centre"]),
            "rect_yaw_deg": _stats(a["yaw"]),
            "rect_length_m": _stats(a["length"]),
            "rect_width_m": _stats(a["width"]),
            "cars_in_roi": a["cars"],
            "cars_missed": a["missed"],
            "slot_recall": ratio(a["found"], a["shown"]),
            "slot_precision": ratio(a["true_detections"], a["detections"]),
            "slot_views_shown": a["shown"],
            "slot_recall_all_lengths": ratio(a["found_all"], a["shown_all"]),
            "slot_precision_all_lengths": ratio(a["true_detections_all"], a["detections_all"]),
            "slot_by_kind": {
                k: {
                    "recall": ratio(v["found"], v["shown"]),
                    "precision": ratio(v["true"], v["detections"]),
                    "shown": v["shown"],
                }
                for k, v in a["by_kind"].items()
            },
            "slot_length_error_m": _stats(a["slot_len"]),
            "slot_centre_along_error_m": _stats(a["slot_along"]),
            "slot_centre_across_error_m": _stats(a["slot_across"]),
            "slot_yaw_error_deg": _stats(a["slot_yaw"]),
            "slot_depth_error_m": _stats(a["slot_depth"]),
        }
    return report


def _fmt(x, unit="", scale=1.0, digits=3):
    return "n/a" if x is None else f"{x * scale:.{digits}f}{unit}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seed", type=int, default=Args.seed)
    p.add_argument("--episodes", type=int, default=Args.episodes)
    p.add_argument("--json", type=str, default=None)
    ns = p.parse_args()
    args = Args(seed=ns.seed, episodes=ns.episodes, json=ns.json)
    report = run(args)
    print(
        f"{report['views']} views ({args.episodes} scenes per kind), "
        f"min slot length {report['min_slot_length']}, {report['wall_s']:.1f} s"
    )
    header = f"{'':32s}" + "".join(f"{m:>22s}" for m in METHODS)
    print(header)
    rows = [
        ("rect centre err med/p95 [m]", "rect_centre_m", 1.0),
        ("rect yaw err med/p95 [deg]", "rect_yaw_deg", 1.0),
        ("rect length err med/p95 [m]", "rect_length_m", 1.0),
        ("rect width err med/p95 [m]", "rect_width_m", 1.0),
        ("slot length err med/p95 [m]", "slot_length_error_m", 1.0),
        ("slot centre along med/p95 [m]", "slot_centre_along_error_m", 1.0),
        ("slot centre across med/p95 [m]", "slot_centre_across_error_m", 1.0),
        ("slot yaw err med/p95 [deg]", "slot_yaw_error_deg", 1.0),
        ("slot depth err med/p95 [m]", "slot_depth_error_m", 1.0),
    ]
    for label, key, _ in rows:
        cells = []
        for m in METHODS:
            st = report["methods"][m][key]
            cells.append(f"{_fmt(st['median'])} / {_fmt(st['p95'])}")
        print(f"{label:32s}" + "".join(f"{c:>22s}" for c in cells))
    for label, key in (
        ("slot recall (>=1.1 min)", "slot_recall"),
        ("slot precision (>=1.1 min)", "slot_precision"),
        ("slot recall (all)", "slot_recall_all_lengths"),
        ("slot precision (all)", "slot_precision_all_lengths"),
    ):
        cells = [_fmt(report["methods"][m][key], " %", 100.0, 1) for m in METHODS]
        print(f"{label:32s}" + "".join(f"{c:>22s}" for c in cells))
    for k in KINDS:
        cells = []
        for m in METHODS:
            bk = report["methods"][m]["slot_by_kind"][k]
            cells.append(
                f"R {_fmt(bk['recall'], '', 100.0, 1)} P {_fmt(bk['precision'], '', 100.0, 1)}"
            )
        print(f"{'  ' + k + ' (>=1.1 min) [%]':32s}" + "".join(f"{c:>22s}" for c in cells))
    cells = [
        f"{report['methods'][m]['cars_missed']}/{report['methods'][m]['cars_in_roi']}"
        for m in METHODS
    ]
    print(f"{'cars in ROI missed':32s}" + "".join(f"{c:>22s}" for c in cells))
    ls = report["methods"]["l_shape"]
    checks = {
        "l_shape yaw median < 2 deg": (ls["rect_yaw_deg"]["median"] or 99) < 2.0,
        "l_shape slot recall >= 98 %": (ls["slot_recall"] or 0) >= 0.98,
        "l_shape slot precision >= 95 %": (ls["slot_precision"] or 0) >= 0.95,
        "l_shape slot length error median < 0.10 m": (ls["slot_length_error_m"]["median"] or 9)
        < 0.10,
    }
    report["requirements"] = checks
    for name, ok in checks.items():
        print(f"{'PASS' if ok else 'FAIL'}  {name}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        write_text(args.json, json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
