"""The 20 public TPCAP cases, every planner we have, every path re-checked with shapely.

For each case (``planners.tpcap.load_case``: the competition's car, huge coordinates
shifted to a local origin) and each planner that imports (``HybridAStar``, and the
paper's ``ImprovedRRT`` and the plain ``RRT``; with ``ompl`` importable also OMPL's
Reeds-Shepp RRT, first solution, and RRT*, both behind the same exact collision checker):
solved or not, wall and CPU planning time, path length, gear shifts, nodes expanded,
collision checks. Every returned path is re-checked independently of the planners' own
checker: each pose's footprint against the exact obstacle polygons and the bounds
(shapely), the motion between consecutive poses (the arc through them rebuilt and
re-checked every centimetre, with the smallest clearance reported), the curvature between samples against
``vehicle.max_curvature``, the largest pose spacing, and the distance of the first and
last pose from start and goal. A path failing any of these counts as unsolved.

The anchor of ``--compare`` is the reference table of ``README.md`` in the cases folder
(PythonRobotics Hybrid A* 15/20 at a median of about 11 s; OMPL RRT 13/20; RRT* 10/20),
measured earlier on this kind of machine; OMPL runs in the same run when installed.

With ``--closed-loop`` each case is also driven closed loop, as the competition scored it:
the agent (default ``expert-hybrid-astar``: Hybrid A* on the case's map, the path tracker
and the fuzzy pedals) in ``autopark/TPCAP-v0`` under ``evaluate.py``'s imperfections
(steering lag 0.1 s, pedal lag 0.2 s, localisation noise 0.03 m; ground-truth perception:
the expert is handed the case's map), one episode per case and seed (``--closed-loop-seeds``
of them from ``--closed-loop-seed``), through the evaluation's own episode runner. Columns:
parked (the env's success: standing within 0.20 m and 3 deg of the goal), collision (or
leaving the bounds), the largest distance of the driven rear axle from the path in hand,
the least distance of the true body from an obstacle over the episode (shapely, every
step), time to park (simulated, from the first plan), gear shifts, final errors, planning
wall time; for a case not parked, the agent's last error or the env's ending.

    python benchmarks/tpcap.py --json runs/tpcap.json
    python benchmarks/tpcap.py --planners HybridAStar --episodes 20 --seed 0
    python benchmarks/tpcap.py --closed-loop --no-open-loop --json runs/tpcap_closed.json
    python benchmarks/tpcap.py --closed-loop --no-open-loop --only 7 --closed-loop-seeds 25
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time

import numpy as np
import shapely

from agents.evaluation.runner import REALISTIC_IMPERFECTIONS
from agents.files import write_text
from autopark_env.geometry import footprint_polygons, wrap_angle
from planners import CollisionChecker, Plan, PlanningProblem
from planners.reeds_shepp import reeds_shepp_paths, sample_segments
from planners.tpcap import load_case_with_origin

_HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT_CASES = os.path.normpath(os.path.join(_HERE, "..", "..", "shared", "benchmarks", "tpcap"))
REFERENCE = {
    "PythonRobotics HybridA* (90 s cap)": "15/20, median ~11 s",
    "OMPL RRT (RS, 20 s cap)": "13/20",
    "OMPL RRT* (RS, 10 s)": "10/20",
    "all three": "none solved cases 7, 19, 20",
}
TPCAP_ENV = "autopark/TPCAP-v0"
CLOSED_LOOP_CONFIG = {"perception": "ground_truth", **REALISTIC_IMPERFECTIONS}
"""evaluate.py's imperfections, with ground-truth perception (the agent has the case's map)."""
TOL_POSE = 0.05  # [m] start / goal position tolerance of the re-check
TOL_YAW = math.radians(2.0)


SWEEP_STEP = 0.01  # [m] sub-sampling of the re-check between returned poses
MAX_SPACING = 0.15  # [m] largest pose spacing accepted (the brief: about 0.1 m)


# ----------------------------------------------------------------------------- re-check
def _sweep_subposes(poses: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Poses every ``step`` [m] along the motion between consecutive poses (N, 3).

    Between two samples a car-like path is an arc (or a straight) tangent to the first
    pose's heading: the arc is rebuilt from the chord and the heading change, so the
    re-check sees the motion, not only the samples. Where the two poses are not joined by
    such an arc (an end error above 1 mm), position and heading are interpolated
    linearly. Returns the sub-poses (M, 3) and the interval index (M,) each belongs to.
    """
    out, owner = [], []
    for i in range(len(poses) - 1):
        a, b = poses[i], poses[i + 1]
        chord = b[:2] - a[:2]
        length = float(np.hypot(*chord))
        if length < 1e-9:
            continue
        n = max(2, math.ceil(length / step) + 1)
        t = np.linspace(0.0, 1.0, n)[1:-1]
        dyaw = float(wrap_angle(b[2] - a[2]))
        gear = 1.0 if chord @ np.array([math.cos(a[2]), math.sin(a[2])]) >= 0 else -1.0
        linear = np.column_stack([a[0] + t * chord[0], a[1] + t * chord[1], a[2] + t * dyaw])
        seg = linear
        if abs(dyaw) >= 1e-9:
            arc = gear * length * (dyaw / 2) / math.sin(dyaw / 2)  # signed arc length [m]
            k = dyaw / arc
            yaw = a[2] + dyaw * t
            s0, c0 = math.sin(a[2]), math.cos(a[2])
            end = (a[0] + (math.sin(a[2] + dyaw) - s0) / k, a[1] - (math.cos(a[2] + dyaw) - c0) / k)
            if math.hypot(end[0] - b[0], end[1] - b[1]) <= 1e-3:
                seg = np.column_stack(
                    [a[0] + (np.sin(yaw) - s0) / k, a[1] - (np.cos(yaw) - c0) / k, yaw]
                )
        out.append(seg)
        owner.append(np.full(len(seg), i))
    if not out:
        return np.zeros((0, 3)), np.zeros(0, dtype=int)
    return np.concatenate(out), np.concatenate(owner)


def recheck(plan: Plan, problem: PlanningProblem) -> dict:
    """Independent exact checks of a returned path (shapely, margin 0)."""
    poses = np.asarray(plan.poses, dtype=float)
    v = problem.vehicle
    obstacles = shapely.union_all([shapely.Polygon(p).buffer(0) for p in problem.obstacles])
    x0, x1, y0, y1 = problem.bounds
    area = shapely.box(x0, y0, x1, y1)
    fps = footprint_polygons(poses, v)
    cars = shapely.polygons(fps)
    pose_hits = int(np.count_nonzero(shapely.intersects(cars, obstacles)))
    out_of_bounds = int(np.count_nonzero(~shapely.covers(area, cars)))
    sub, owner = _sweep_subposes(poses, SWEEP_STEP)
    sub_cars = shapely.polygons(footprint_polygons(sub, v))
    sub_hits = shapely.intersects(sub_cars, obstacles)
    sweep_hits = len(set(owner[sub_hits].tolist()))
    all_cars = np.concatenate([cars, sub_cars])
    min_clearance = float(shapely.distance(all_cars, obstacles).min())
    d = np.diff(poses[:, :2], axis=0)
    ds = np.hypot(d[:, 0], d[:, 1])
    dyaw = np.abs(wrap_angle(np.diff(poses[:, 2])))
    moving = ds > 1e-6
    # Chord length ds of an arc with heading change dyaw: radius ds / (2 sin(dyaw / 2)).
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(moving, 2.0 * np.sin(dyaw / 2.0) / ds, 0.0)
    turning_in_place = int(np.count_nonzero(~moving & (dyaw > 1e-6)))
    max_kappa = float(kappa.max()) if len(kappa) else 0.0
    start_err = float(np.hypot(*(poses[0, :2] - problem.start[:2])))
    goal_err = float(np.hypot(*(poses[-1, :2] - problem.goal[:2])))
    start_yaw_err = abs(float(wrap_angle(poses[0, 2] - problem.start[2])))
    goal_yaw_err = abs(float(wrap_angle(poses[-1, 2] - problem.goal[2])))
    ok = (
        pose_hits == 0
        and sweep_hits == 0
        and out_of_bounds == 0
        and turning_in_place == 0
        and (float(ds.max()) if len(ds) else 0.0) <= MAX_SPACING
        and max_kappa <= v.max_curvature * (1 + 1e-3) + 1e-6
        and start_err <= TOL_POSE
        and goal_err <= TOL_POSE
        and start_yaw_err <= TOL_YAW
        and goal_yaw_err <= TOL_YAW
    )
    return {
        "valid": bool(ok),
        "pose_collisions": pose_hits,
        "sweep_collisions": sweep_hits,
        "min_clearance_m": min_clearance,
        "out_of_bounds": out_of_bounds,
        "max_curvature": max_kappa,
        "curvature_limit": v.max_curvature,
        "max_spacing_m": float(ds.max()) if len(ds) else 0.0,
        "start_error_m": start_err,
        "goal_error_m": goal_err,
        "goal_yaw_error_rad": goal_yaw_err,
    }


# ----------------------------------------------------------------------------- planners
def our_planners(seed: int, time_limit: float) -> dict:
    """Our planners that import, as name -> factory(problem) -> plan callable."""
    found = {}
    try:
        from planners import HybridAStar

        found["HybridAStar"] = lambda: HybridAStar(time_limit_s=time_limit)
    except ImportError as err:  # pragma: no cover - the module is ours
        print(f"HybridAStar unavailable: {err}")
    for name in ("ImprovedRRT", "RRT"):
        try:
            import planners

            cls = getattr(planners, name)
            found[name] = (lambda c: lambda: c(seed=seed, max_time_s=time_limit))(cls)
        except (ImportError, AttributeError, TypeError) as err:
            print(f"{name} unavailable: {err}")
    return found


def _xyyaw(state) -> tuple[float, float, float]:
    # Read at once: a state handle from the bindings may not outlive the next call.
    return float(state.getX()), float(state.getY()), float(state.getYaw())


def _mid_error(word, start, want) -> float:
    """Distance [m + rad] of the pose halfway along ``word`` from ``want`` (3,)."""
    half, segs = word.length / 2.0, []
    for letter, d in word.segments:
        take = min(abs(d), half)
        segs.append((letter, math.copysign(take, d)))
        half -= take
        if half <= 0:
            break
    poses, _ = sample_segments(start, segs, word.radius, 1.0)
    end = poses[-1]
    return float(np.hypot(*(end[:2] - want[:2])) + abs(wrap_angle(end[2] - want[2])))


class OmplPlanner:
    """OMPL's Reeds-Shepp RRT or RRT* behind our exact collision checker.

    The state space is OMPL's ``ReedsSheppStateSpace`` at the car's minimum turning
    radius with the problem's bounds for the rear axle; a state is valid when the
    :class:`CollisionChecker` says the footprint, grown by the same sweep margin as our
    planners use, is free. Motions are checked every ``check_step`` metres (OMPL's
    resolution is a fraction of the space extent); the goal is reached within a
    Reeds-Shepp distance of 0.05 (m, and 0.05 / R_min rad).
    """

    def __init__(self, algorithm: str, time_s: float, seed: int, check_step: float = 0.02):
        self.algorithm = algorithm
        self.time_s = time_s
        self.seed = seed
        self.check_step = check_step

    def plan(self, problem: PlanningProblem) -> Plan:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou

        ou.setLogLevel(ou.LOG_NONE)
        ou.RNG.setSeed(self.seed)
        t0, c0 = time.perf_counter(), time.process_time()
        v = problem.vehicle
        # The same continuous-safety margin as our planners: half the largest body-point
        # displacement between two checked states.
        ratio = max(1.0, v.outer_turning_radius / v.min_turning_radius)
        checker = CollisionChecker.from_problem(problem, margin=0.5 * self.check_step * ratio)
        space = ob.ReedsSheppStateSpace(v.min_turning_radius)
        bounds = ob.RealVectorBounds(2)
        x0, x1, y0, y1 = problem.bounds
        bounds.setLow(0, x0)
        bounds.setHigh(0, x1)
        bounds.setLow(1, y0)
        bounds.setHigh(1, y1)
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        ss.setStateValidityChecker(lambda s: not checker.collides((s.getX(), s.getY(), s.getYaw())))
        start, goal = space.allocState(), space.allocState()
        for st, pose in ((start, problem.start), (goal, problem.goal)):
            st.setX(float(pose[0]))
            st.setY(float(pose[1]))
            st.setYaw(float(pose[2]))
        ss.setStartAndGoalStates(start, goal, 0.05)
        si = ss.getSpaceInformation()
        si.setStateValidityCheckingResolution(self.check_step / space.getMaximumExtent())
        planner = og.RRT(si) if self.algorithm == "RRT" else og.RRTstar(si)
        ss.setPlanner(planner)
        status = ss.solve(self.time_s)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        stats = {"collision_checks": checker.checks, "cpu_time_s": cpu}
        if not ss.haveExactSolutionPath():
            return Plan(False, planning_time_s=wall, reason=f"OMPL: {status}", stats=stats)
        path = ss.getSolutionPath()
        waypoints = np.array([_xyyaw(path.getState(i)) for i in range(path.getStateCount())])
        # Each edge of OMPL's solution is the shortest Reeds-Shepp path between its two
        # states; rebuilt with our sampler, it has a pose exactly at every cusp (OMPL's
        # own uniform interpolation straddles cusps, which reads as a curvature jump).
        pieces = []
        mid = space.allocState()
        for i, (a, b) in enumerate(zip(waypoints[:-1], waypoints[1:], strict=True)):
            # Words of equal length tie; OMPL's pick is the one through OMPL's midpoint.
            space.interpolate(path.getState(i), path.getState(i + 1), 0.5, mid)
            want = np.array(_xyyaw(mid))
            words = reeds_shepp_paths(a, b, v.min_turning_radius)
            ties = [w for w in words if w.length <= words[0].length + 1e-6]
            rs = min(ties, key=lambda w: _mid_error(w, a, want))
            pieces.append(rs.sample(a, 0.05))
        poses = np.concatenate([pieces[0][0]] + [pc[0][1:] for pc in pieces[1:]])
        dirs = np.concatenate([pieces[0][1]] + [pc[1][1:] for pc in pieces[1:]])
        return Plan(True, poses=poses, directions=dirs, planning_time_s=wall, stats=stats)


# ----------------------------------------------------------------------------- closed loop
def least_clearance(driven: np.ndarray, obstacles, vehicle) -> float:
    """Least distance [m] of the body at any of the ``driven`` rear-axle poses (M, 3) from
    the obstacle polygons (0 where it touches one)."""
    bodies = shapely.polygons(footprint_polygons(np.asarray(driven, dtype=float), vehicle))
    return float(min(shapely.distance(bodies, shapely.Polygon(o)).min() for o in obstacles))


def closed_loop(
    cases: list[tuple[int, str]], agent_name: str, seed: int, seeds: int = 1
) -> list[dict]:
    """Drive each ``(number, path)`` case closed loop at ``seeds`` seeds from ``seed``; one
    row of figures per case and seed."""
    from agents.evaluation.runner import run_episode
    from agents.policies.registry import make_agent
    from autopark_env.tpcap_case import read_case
    from autopark_env.vehicle_params import TPCAP_CAR

    rows = []
    for (i, path), episode_seed in [(c, seed + k) for c in cases for k in range(seeds)]:
        case = read_case(path)  # the env's frame: the driven poses are in it
        config = {"case_file": path, **CLOSED_LOOP_CONFIG}
        agent = make_agent(agent_name, env_config=config, seed=episode_seed)
        t0 = time.perf_counter()
        record = run_episode(TPCAP_ENV, config, agent, episode_seed)
        wall = time.perf_counter() - t0
        why = ""
        if not record.success:
            last_error = getattr(agent, "last_error", None)
            why = (
                record.error
                or (last_error.splitlines()[0] if last_error else "")
                or ("collision" if record.collision else "")
                or ("out of bounds" if record.out_of_bounds else "")
                or ("time limit" if record.truncated else "")
            )
        driven = np.asarray(record.series.get("driven") or np.zeros((0, 3)), dtype=float)
        row = {
            "case": i,
            "seed": episode_seed,
            "parked": record.success,
            "collision": record.collision or record.out_of_bounds,
            "max_tracking_error_m": record.max_tracking_error_m,
            "least_clearance_m": (
                least_clearance(driven, case.obstacles, TPCAP_CAR) if len(driven) else math.nan
            ),
            "time_to_park_s": record.time_to_park_s,
            "gear_shifts": record.gear_shifts,
            "final_position_error_m": record.final_position_error_m,
            "final_heading_error_deg": record.final_heading_error_deg,
            "path_length_m": record.path_length_m,
            "planning_time_s": record.planning_time_s,
            "sim_time_s": record.sim_time_s,
            "steps": record.steps,
            "wall_time_s": wall,
            "why_not_parked": why,
        }
        rows.append(row)
        print(
            f"closed loop case {i:2d} seed {episode_seed} {'parked' if row['parked'] else 'NOT parked':10s} "
            f"collision {str(row['collision']):5s} track {100 * row['max_tracking_error_m']:5.1f} cm "
            f"clear {100 * row['least_clearance_m']:5.1f} cm "
            f"park {row['time_to_park_s']:6.1f} s  shifts {row['gear_shifts']:3d}  "
            f"final {100 * row['final_position_error_m']:5.1f} cm {row['final_heading_error_deg']:4.2f} deg  "
            f"plan {row['planning_time_s']:5.2f} s  wall {wall:5.1f} s  {why[:70]}",
            flush=True,
        )
    return rows


def _fmt(value: float, scale: float = 1.0, digits: int = 1) -> str:
    return "-" if not math.isfinite(value) else f"{scale * value:.{digits}f}"


def print_closed_loop(rows: list[dict], agent_name: str) -> dict:
    """The closed-loop table (markdown) and its summary."""
    print(f"\nClosed loop ({agent_name}, {TPCAP_ENV}, evaluate.py's imperfections)")
    print(
        "| case | seed | parked | collision | max track err cm | least clearance cm "
        "| time to park s | gear shifts | final err cm / deg | planning s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['case']} | {r['seed']} | {'yes' if r['parked'] else 'no'} | "
            f"{'yes' if r['collision'] else 'no'} | {_fmt(r['max_tracking_error_m'], 100)} | "
            f"{_fmt(r['least_clearance_m'], 100)} | "
            f"{_fmt(r['time_to_park_s'])} | {r['gear_shifts']} | "
            f"{_fmt(r['final_position_error_m'], 100)} / {_fmt(r['final_heading_error_deg'], 1, 2)} "
            f"| {_fmt(r['planning_time_s'], 1, 2)} |"
        )
    parked = [r for r in rows if r["parked"]]
    summary = {
        "parked": len(parked),
        "collision_free": sum(not r["collision"] for r in rows),
        "cases": len(rows),
        "median_time_to_park_s": (
            statistics.median(r["time_to_park_s"] for r in parked) if parked else math.nan
        ),
        "median_max_tracking_error_m": (
            statistics.median(r["max_tracking_error_m"] for r in parked) if parked else math.nan
        ),
        "least_clearance_m": min((r["least_clearance_m"] for r in rows), default=math.nan),
        "not_parked": {
            f"{r['case']}@{r['seed']}": r["why_not_parked"] for r in rows if not r["parked"]
        },
    }
    print(
        f"parked {summary['parked']}/{len(rows)}, collision-free "
        f"{summary['collision_free']}/{len(rows)}, least clearance "
        f"{_fmt(summary['least_clearance_m'], 100)} cm; not parked: {summary['not_parked'] or '-'}"
    )
    return summary


# ----------------------------------------------------------------------------- main
def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--cases", default=DEFAULT_CASES, help="folder of Case1.csv .. Case20.csv")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampling planners")
    p.add_argument("--episodes", type=int, default=20, help="how many cases, from Case1")
    p.add_argument("--only", type=int, nargs="+", default=None,
                   help="these case numbers instead (1..20)")  # fmt: skip
    p.add_argument("--json", default=None, help="write all figures here")
    p.add_argument("--planners", nargs="+", default=None,
                   help="subset of HybridAStar ImprovedRRT RRT OMPL-RRT OMPL-RRTstar")  # fmt: skip
    p.add_argument("--time-limit", type=float, default=10.0,
                   help="planning cap of our planners [s] (the target is 2 s)")  # fmt: skip
    p.add_argument("--ompl-rrt-time", type=float, default=20.0, help="OMPL RRT cap [s]")
    p.add_argument("--ompl-rrtstar-time", type=float, default=10.0, help="OMPL RRT* budget [s]")
    p.add_argument("--open-loop", action=argparse.BooleanOptionalAction, default=True,
                   help="plan every case with every planner and re-check the paths")  # fmt: skip
    p.add_argument("--closed-loop", action="store_true",
                   help="also drive every case closed loop in autopark/TPCAP-v0")  # fmt: skip
    p.add_argument("--agent", default="expert-hybrid-astar",
                   help="the agent of --closed-loop (an evaluate.py agent name)")  # fmt: skip
    p.add_argument("--closed-loop-seed", type=int, default=1_000_000,
                   help="reset seed of each closed-loop episode (evaluate.py's first)")  # fmt: skip
    p.add_argument("--closed-loop-seeds", type=int, default=1,
                   help="episodes per case, at seeds from --closed-loop-seed on")  # fmt: skip
    args = p.parse_args()
    if not 1 <= args.episodes <= 20:
        p.error(f"--episodes must lie in 1..20, got {args.episodes}")
    if not os.path.isdir(args.cases):
        p.error(f"--cases {args.cases!r} is not a folder")

    if not (args.open_loop or args.closed_loop):
        p.error("--no-open-loop without --closed-loop leaves nothing to run")
    numbers = args.only if args.only is not None else range(1, args.episodes + 1)
    if any(not 1 <= i <= 20 for i in numbers):
        p.error(f"--only takes case numbers in 1..20, got {args.only}")
    if args.closed_loop_seeds < 1:
        p.error(f"--closed-loop-seeds must be >= 1, got {args.closed_loop_seeds}")
    paths = [(i, os.path.join(args.cases, f"Case{i}.csv")) for i in numbers]
    report: dict = {"args": vars(args)}
    if args.open_loop:
        report.update(open_loop(p, args, paths))
    if args.closed_loop:
        from agents.policies.registry import AGENT_NAMES

        if args.agent not in AGENT_NAMES:
            p.error(f"unknown --agent {args.agent!r}; known: {', '.join(AGENT_NAMES)}")
        t0 = time.perf_counter()
        rows = closed_loop(paths, args.agent, args.closed_loop_seed, args.closed_loop_seeds)
        summary = print_closed_loop(rows, args.agent)
        summary["wall_time_s"] = time.perf_counter() - t0
        print(f"closed loop: {summary['wall_time_s']:.0f} s of wall clock")
        report["closed_loop"] = {"agent": args.agent, "summary": summary, "results": rows}
    if args.json:
        os.makedirs(os.path.dirname(os.path.abspath(args.json)), exist_ok=True)
        write_text(args.json, json.dumps(report, indent=1))
        print(f"wrote {args.json}")


def open_loop(p: argparse.ArgumentParser, args: argparse.Namespace, paths) -> dict:
    """Every planner on every case, each path re-checked; the summary printed."""
    factories = our_planners(args.seed, args.time_limit)
    try:
        import ompl  # noqa: F401

        factories["OMPL-RRT"] = lambda: OmplPlanner("RRT", args.ompl_rrt_time, args.seed)
        factories["OMPL-RRTstar"] = lambda: OmplPlanner(
            "RRTstar", args.ompl_rrtstar_time, args.seed
        )
    except ImportError:
        print("ompl not importable: OMPL planners skipped (pip install ompl, the bench extra)")
    if args.planners:
        unknown = sorted(set(args.planners) - set(factories))
        if unknown:
            p.error(f"unknown or unavailable planners {unknown}; available: {sorted(factories)}")
        factories = {k: v for k, v in factories.items() if k in args.planners}

    problems = []
    for i, path in paths:
        problem, origin = load_case_with_origin(path)
        problems.append((i, problem, origin))
    # Warm-up: numba kernels compile (or load from cache) outside the timings.
    warm = problems[0][1]
    for name in factories:
        if not name.startswith("OMPL"):
            factories[name]().plan(warm)

    results: dict[str, list[dict]] = {}
    for name, factory in factories.items():
        planner = factory()
        rows = []
        for i, problem, origin in problems:
            c0 = time.process_time()
            plan = planner.plan(problem)
            cpu = plan.stats.get("cpu_time_s", time.process_time() - c0)
            row = {
                "case": i,
                "solved": False,
                "returned": bool(plan.success),
                "time_s": plan.planning_time_s,
                "cpu_time_s": cpu,
                "nodes_expanded": plan.stats.get("nodes_expanded"),
                "collision_checks": plan.stats.get("collision_checks"),
                "reason": plan.reason,
                "origin_shift": origin.tolist(),
            }
            if plan.success:
                check = recheck(plan, problem)
                row.update(
                    solved=check["valid"],
                    path_length_m=plan.path_length,
                    gear_shifts=plan.gear_shifts,
                    check=check,
                    search=plan.stats.get("search", ""),
                )
                if not check["valid"]:
                    row["reason"] = f"path failed the re-check: {check}"
            rows.append(row)
            mark = "ok " if row["solved"] else ("BAD" if plan.success else "-- ")
            extra = (
                f"len {row['path_length_m']:6.1f} m  shifts {row['gear_shifts']:3d}"
                if plan.success
                else row["reason"][:60]
            )
            nodes = row["nodes_expanded"] if row["nodes_expanded"] is not None else "-"
            print(
                f"{name:13s} case {i:2d} {mark} wall {plan.planning_time_s:6.2f} s  cpu {cpu:6.2f} s  "
                f"nodes {nodes!s:>6}  {extra}",
                flush=True,
            )
        results[name] = rows

    print("\nSummary (solved = returned and passed the shapely re-check)")
    print(f"{'planner':14s} {'solved':>7s} {'<2s':>5s} {'median s':>9s} {'max s':>7s} {'unsolved'}")
    summary = {}
    for name, rows in results.items():
        solved = [r for r in rows if r["solved"]]
        times = [r["time_s"] for r in solved]
        under2 = sum(r["time_s"] < 2.0 for r in solved)
        med = statistics.median(times) if times else float("nan")
        mx = max(times) if times else float("nan")
        unsolved = [r["case"] for r in rows if not r["solved"]]
        summary[name] = {
            "solved": len(solved),
            "cases": len(rows),
            "solved_under_2s": under2,
            "median_time_s": med,
            "max_time_s": mx,
            "unsolved": unsolved,
            "invalid_returned": [r["case"] for r in rows if r["returned"] and not r["solved"]],
        }
        print(
            f"{name:14s} {len(solved):3d}/{len(rows):<3d} {under2:5d} {med:9.2f} {mx:7.2f} {unsolved}"
        )
    print("Reference (README of the cases, earlier runs):")
    for k, val in REFERENCE.items():
        print(f"  {k}: {val}")
    return {"summary": summary, "results": results}


if __name__ == "__main__":
    main()
