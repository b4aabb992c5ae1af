"""The main job's speed against an anchor commit, side by side in one run.

Every measurement runs twice on the same machine, one right after the other: in a checkout
of the anchor commit (a temporary ``git worktree``, default ``9c8afd5``, the commit before
the speed work) and in this tree. Each run is a fresh process with its tree first on
``sys.path``, so the two never share code or numba caches.

1. **Start-up** (wall s, median of ``--startup-repeats`` fresh processes): ``import
   autopark_env``; then the first ``gym.make`` + ``reset`` of a ground-truth env and of a
   LiDAR env (the LiDAR's first reset loads the compiled kernels from numba's cache).
2. **One revolution plus the pipeline** (CPU ms per scan, median; the process pinned to
   one core): ``HDL32E.scan`` (69,408 rays) and ``perceive`` on the points, from the start
   pose of ``--scenes`` scenes per kind (as ``benchmarks/lidar_speed.py``) and from poses
   along the aisle of the search start (the main job's views), with the straightforward
   per-ray reference caster (the tests' oracle) timed on every 31st column in the same run.
3. **Episodes on one core**: ``python evaluate.py --episodes K --workers 1`` (``K`` =
   ``--one-core-episodes`` per kind, the main job's first seeds) in one process pinned to
   one core, twice per tree, alternating, the faster kept: wall seconds per episode, and
   the records compared as below. The quick figure of what an episode costs.
4. **The main job**: ``python evaluate.py --json`` with this tree's defaults, then the
   anchor's with ``--workers`` = the machine's cores (its fastest way). Wall time, and the
   records compared episode by episode: success and collision the same, final position
   error and maximum tracking error within 0.5 cm.

    python benchmarks/speed_vs_anchor.py                 # all three (the main job twice)
    python benchmarks/speed_vs_anchor.py --skip-main-job # start-up and revolution only
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from agents.cli import dataclass_parser, parse_dataclass
from agents.files import write_json

ROOT = Path(__file__).resolve().parent.parent

_IMPORT = (
    "import time; t = time.perf_counter(); import autopark_env; print(time.perf_counter() - t)"
)

_FIRST_RESET = """
import time
t = time.perf_counter()
import gymnasium as gym
import autopark_env
env = gym.make("autopark/PerpendicularParking-v0", config={config})
env.reset(seed=1000000)
print(time.perf_counter() - t)
"""

_REVOLUTION = """
import json, os, time
import numpy as np
import gymnasium as gym
import autopark_env
from autopark_env.lidar import HDL32E, LidarConfig, reference_scan
from autopark_env.perception import perceive
from autopark_env.scenarios import generate_scene
from autopark_env.vehicle_params import DEFAULT_CAR
if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {{sorted(os.sched_getaffinity(0))[0]}})
lidar = HDL32E(LidarConfig())
views = []
for kind in ("parallel", "perpendicular"):
    for i in range({scenes}):
        scene = generate_scene(kind, np.random.default_rng(i), DEFAULT_CAR)
        views.append(("start", scene, lidar.sensor_pose(scene.start)))
    # The main job's views: driving along the aisle from the search start.
    env = gym.make(f"autopark/{{kind.capitalize()}}Parking-v0",
                   config={{"start": "search", "perception": "ground_truth"}})
    for i in range({scenes}):
        env.reset(seed=1000000 + i)
        for t in range(60):
            env.step(np.array([0.3, 0.0]))
            if t % 20 == 19:
                base = env.unwrapped
                views.append(("search", base.scene, lidar.sensor_pose(base.vehicle.rear_axle_pose)))
warm = views[0]
perceive(lidar.scan(warm[1], warm[2], np.random.default_rng(0)), warm[2])
rows = []
for where, scene, pose in views:
    rng = np.random.default_rng(0)
    for _ in range({repeats}):
        c0 = time.thread_time()
        points = lidar.scan(scene, pose, rng)
        c1 = time.thread_time()
        perceive(points, pose)
        c2 = time.thread_time()
        rows.append((where, (c1 - c0) * 1e3, (c2 - c1) * 1e3))
cols = np.arange(0, lidar.config.n_azimuth, 31)
c0 = time.thread_time()
reference_scan(views[0][1], views[0][2], lidar.config, columns=cols)
ref = (time.thread_time() - c0) * 1e3 * lidar.config.n_azimuth / len(cols)
med = lambda xs: float(np.median(xs))
out = {{"reference_ms": ref}}
for where in ("start", "search", "all"):
    sel = [r for r in rows if where in ("all", r[0])]
    out[where] = {{"scan_ms": med([r[1] for r in sel]), "perceive_ms": med([r[2] for r in sel]),
                  "total_ms": med([r[1] + r[2] for r in sel]), "n": len(sel)}}
print(json.dumps(out))
"""


@dataclass
class Args:
    anchor: str = "9c8afd5"
    """The commit to compare against."""
    skip_main_job: bool = False
    """Measure start-up and the revolution only."""
    scenes: int = 5
    """Scenes per kind for the revolution timing (start pose and 3 search poses each)."""
    repeats: int = 10
    """Timed scans per view."""
    startup_repeats: int = 3
    """Fresh processes per start-up figure (median)."""
    one_core_episodes: int = 3
    """Episodes per kind of the one-core figure (0: skip it)."""
    json: str | None = None
    """Write every figure here."""


def _run(
    tree: Path,
    argv: list[str],
    timeout: float | None = None,
    one_core: bool = False,
    **env_vars: str,
) -> tuple[str, float]:
    """Run ``argv`` in ``tree`` with that tree first on the path (``one_core``: pinned to
    the first core this process may use, where the OS allows it); (stdout, wall seconds)."""
    env = {**os.environ, "PYTHONPATH": str(tree), **env_vars}
    pin = None
    if one_core and hasattr(os, "sched_setaffinity"):
        core = min(os.sched_getaffinity(0))
        pin = lambda: os.sched_setaffinity(0, {core})  # noqa: E731
    t0 = time.perf_counter()
    done = subprocess.run(
        argv,
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        preexec_fn=pin,
    )
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{argv[:3]} in {tree} failed:\n{done.stderr[-3000:]}")
    return done.stdout, wall


def _python(tree: Path, code: str, **env_vars: str) -> str:
    return _run(tree, [sys.executable, "-c", code], **env_vars)[0].strip().splitlines()[-1]


def startup(tree: Path, repeats: int) -> dict[str, float]:
    """Median wall seconds of the import and of each first make + reset (numba's cache
    warm), and the first LiDAR reset with an empty numba cache (a fresh ``NUMBA_CACHE_DIR``:
    the first run after an install, which compiles the kernels)."""
    with tempfile.TemporaryDirectory(prefix="numba_cache_") as cache:
        code = _FIRST_RESET.format(config='{"perception": "lidar"}')
        cold = float(_python(tree, code, NUMBA_CACHE_DIR=cache))
    _python(tree, code)  # fill the tree's own cache
    figures = {
        "import_autopark_env_s": [float(_python(tree, _IMPORT)) for _ in range(repeats)],
        "first_reset_ground_truth_s": [
            float(_python(tree, _FIRST_RESET.format(config="{}"))) for _ in range(repeats)
        ],
        "first_reset_lidar_s": [
            float(_python(tree, _FIRST_RESET.format(config='{"perception": "lidar"}')))
            for _ in range(repeats)
        ],
    }
    return {"cold_first_reset_lidar_s": cold} | {
        k: statistics.median(v) for k, v in figures.items()
    }


def revolution(tree: Path, scenes: int, repeats: int) -> dict:
    return json.loads(_python(tree, _REVOLUTION.format(scenes=scenes, repeats=repeats)))


def main_job(tree: Path, out: Path, anchor: bool) -> tuple[float, list[dict]]:
    argv = [sys.executable, "evaluate.py", "--json", str(out)]
    if anchor:
        argv += ["--workers", str(os.cpu_count() or 1)]
    _, wall = _run(tree, argv)
    return wall, json.loads(out.read_text())["agents"]["expert"]["episodes"]


def one_core_episodes(tree: Path, out: Path, episodes: int) -> tuple[float, list[dict]]:
    """Wall seconds per episode of ``evaluate.py --episodes episodes --workers 1`` on one
    core (both kinds), and its records."""
    argv = [sys.executable, "evaluate.py", "--episodes", str(episodes), "--workers", "1"]
    _, wall = _run(tree, [*argv, "--json", str(out)], one_core=True)
    records = json.loads(out.read_text())["agents"]["expert"]["episodes"]
    return wall / len(records), records


def compare_records(old: list[dict], new: list[dict]) -> list[str]:
    """Episodes whose outcome differs, or whose errors moved by more than 0.5 cm."""
    key = lambda r: (r["env_id"], r["seed"])  # noqa: E731
    by_key = {key(r): r for r in old}
    problems = []
    for r in new:
        o = by_key.get(key(r))
        if o is None:
            problems.append(f"{key(r)}: not in the anchor's records")
            continue
        for field in ("success", "collision"):
            if o[field] != r[field]:
                problems.append(f"{key(r)}: {field} {o[field]} -> {r[field]}")
        for field in ("final_position_error_m", "max_tracking_error_m"):
            a, b = o.get(field), r.get(field)
            if (a is None) != (b is None) or (a is not None and abs(a - b) > 0.005):
                problems.append(f"{key(r)}: {field} {a} -> {b}")
    return problems


def main(argv: list[str] | None = None) -> None:
    parser = dataclass_parser(Args, description=__doc__)
    args = parse_dataclass(parser, Args, sys.argv[1:] if argv is None else argv)
    cores = os.cpu_count() or 1
    print(f"anchor {args.anchor} vs this tree ({ROOT}); {cores} cores")
    report: dict = {"anchor": args.anchor, "cores": cores}
    with tempfile.TemporaryDirectory(prefix="autopark_anchor_") as tmp:
        anchor = Path(tmp) / "anchor"
        subprocess.run(
            ["git", "worktree", "add", "--detach", str(anchor), args.anchor],
            cwd=ROOT,
            check=True,
            capture_output=True,
        )
        try:
            trees = {"anchor": anchor, "new": ROOT}
            report["startup"] = {k: startup(t, args.startup_repeats) for k, t in trees.items()}
            print("\nstart-up, wall s (median of fresh processes)")
            for name in report["startup"]["new"]:
                a, b = report["startup"]["anchor"][name], report["startup"]["new"][name]
                print(f"  {name:28s} anchor {a:6.2f}  new {b:6.2f}  ({a / b:.1f}x)")
            # Twice each, alternating, the lower total kept: load drifts during a run.
            report["revolution"] = {}
            for _ in range(2):
                for name, tree in trees.items():
                    got = revolution(tree, args.scenes, args.repeats)
                    best = report["revolution"].get(name)
                    if best is None or got["all"]["total_ms"] < best["all"]["total_ms"]:
                        report["revolution"][name] = got
            print("\none HDL-32E revolution + the pipeline, CPU ms per scan (median, one core)")
            for where in ("start", "search", "all"):
                a, b = report["revolution"]["anchor"][where], report["revolution"]["new"][where]
                print(
                    f"  {where:6s} scan {a['scan_ms']:5.2f} -> {b['scan_ms']:5.2f}   perceive "
                    f"{a['perceive_ms']:5.2f} -> {b['perceive_ms']:5.2f}   total "
                    f"{a['total_ms']:5.2f} -> {b['total_ms']:5.2f} ms "
                    f"({a['total_ms'] / b['total_ms']:.1f}x; n={b['n']})"
                )
            ref = report["revolution"]["new"]["reference_ms"]
            scan = report["revolution"]["new"]["all"]["scan_ms"]
            print(f"  per-ray reference caster: {ref:.0f} ms CPU a revolution ({ref / scan:.0f}x)")
            if args.one_core_episodes > 0:
                per_episode, one_core = {}, {}
                for run in range(2):
                    for name, tree in trees.items():
                        got, recs = one_core_episodes(
                            tree, Path(tmp) / f"{name}_one_core_{run}.json", args.one_core_episodes
                        )
                        per_episode[name] = min(got, per_episode.get(name, got))
                        one_core[name] = recs
                problems = compare_records(one_core["anchor"], one_core["new"])
                report["one_core_episodes"] = {
                    "s_per_episode": per_episode,
                    "differences": problems,
                }
                a, b = per_episode["anchor"], per_episode["new"]
                print(
                    f"\nepisodes on one core ({len(one_core['new'])}, evaluate.py --workers 1, "
                    f"the faster of 2 runs): {a:.1f} -> {b:.1f} s an episode ({a / b:.2f}x); "
                    f"records: {len(problems)} differences"
                    + "".join(f"\n    {p}" for p in problems)
                )
            if not args.skip_main_job:
                walls, records = {}, {}
                # This tree first: should the machine quieten meanwhile, the anchor gains.
                for name, tree in reversed(trees.items()):
                    walls[name], records[name] = main_job(
                        tree, Path(tmp) / f"{name}.json", anchor=name == "anchor"
                    )
                problems = compare_records(records["anchor"], records["new"])
                report["main_job"] = {"wall_s": walls, "differences": problems}
                print(
                    f"\nmain job ({len(records['new'])} episodes): anchor (--workers {cores}) "
                    f"{walls['anchor']:.0f} s, new (defaults) {walls['new']:.0f} s "
                    f"({walls['anchor'] / walls['new']:.1f}x)"
                )
                print(
                    f"  records: {len(problems)} differences"
                    + "".join(f"\n    {p}" for p in problems)
                )
        finally:
            subprocess.run(
                ["git", "worktree", "remove", "--force", str(anchor)], cwd=ROOT, check=False
            )
    if hasattr(os, "getloadavg"):
        report["load_average_1min"] = os.getloadavg()[0]
        print(f"\n1-min load average at the end: {report['load_average_1min']:.1f}")
    if args.json:
        write_json(args.json, report)


if __name__ == "__main__":
    main()
