"""The evaluation loop and its metrics: one seeded episode in, one :class:`EpisodeRecord` out.

Importable on its own (tests, worker processes and Ray tasks call :func:`run_episode`), and
free of any scheduling: an episode's result depends on ``(env_id, env_config, agent_name,
seed, model)`` only, so running episodes in any order, in any process, gives the same
records (up to the wall-clock fields :data:`TIMING_FIELDS`).

Follow one episode: :func:`run_episode` builds the agent (its ``env_overrides`` merge over
the config), makes the env, resets it with the seed, and steps ``agent.predict`` until the
env ends the episode. After every step it logs the true rear-axle pose (``info``, never the
noisy observation), the signed speed, the agent's plan and desired speed; the metrics are
computed from those logs at the end (:func:`_metrics`). :func:`summarize` turns records of
one agent into rates with Wilson intervals and medians with 95th percentiles.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from agents.base import agent_attribute
from autopark_env.geometry import rectangle_polygon

__all__ = [
    "EpisodeRecord",
    "EpisodeTask",
    "run_episode",
    "run_task",
    "WORKER_THREAD_VARIABLES",
    "summarize",
    "wilson_interval",
    "minimum_slot_length",
    "polyline_distance",
    "count_gear_shifts",
    "SUMMARY_METRICS",
    "TIMING_FIELDS",
]

SUMMARY_METRICS = (
    "final_position_error_m",
    "final_heading_error_deg",
    "max_tracking_error_m",
    "time_to_park_s",
    "path_length_m",
    "gear_shifts",
    "planning_time_s",
    "decision_time_ms",
)
"""Per-episode numbers summarised by median and 95th percentile (over finite values)."""

TIMING_FIELDS = ("planning_time_s", "decision_time_ms", "wall_time_s")
"""Record fields measured with the wall clock: they differ between runs of the same seed."""

MOVING_SPEED = 0.05
"""Below this speed [m/s] the car counts as standing (for gear shifts): the env's default
``success_speed_mps``, and the pedal model's gear-change interlock speed."""

SERIES_DECIMALS = 5
"""Decimals kept of the time series in the JSON records (SI units)."""

Z95 = 1.959963984540054
"""Standard normal quantile for a two-sided 95 % interval."""


@dataclass
class EpisodeRecord:
    """Everything measured in one episode (SI units; NaN where a metric does not apply).

    The arrays in ``series`` are what the plots need, see :func:`run_episode`.
    """

    agent: str
    env_id: str
    seed: int
    kind: str
    slot_length_m: float
    """Free length of the slot along the row [m]."""
    slot_min_length_m: float
    """Smallest slot length the planners' geometry accepts for this car and kind [m]."""
    slot_tightness: float
    """``slot_length_m / slot_min_length_m``: 1 is the tightest slot that can be parked in."""
    success: bool
    """The env's ``is_success`` on the last step."""
    collision: bool
    """The env reported a collision on any step."""
    out_of_bounds: bool
    """The car left the drivable area (the env ends the episode; not a collision)."""
    truncated: bool
    """The episode hit the time limit."""
    final_position_error_m: float
    final_heading_error_deg: float
    max_tracking_error_m: float
    """Largest distance from a driven rear-axle position to the plan the agent held at
    that step (nearest point of the polyline) [m]; NaN if the agent never had a plan."""
    time_to_park_s: float
    """From ``parking_started_time_s`` (or from reset when the agent does not say) to the
    first step the env counted as parked [s]; NaN if it never parked."""
    path_length_m: float
    """Length of the driven rear-axle path [m]."""
    gear_shifts: int
    """Changes of driving direction (forward <-> reverse) while moving."""
    planning_time_s: float
    """The agent's own ``planning_time_s`` at the end [s]; NaN if it does not plan."""
    decision_time_ms: float
    """Median wall time of one ``predict`` call [ms]."""
    steps: int
    sim_time_s: float
    wall_time_s: float
    """Wall time of the whole episode, env included [s]."""
    scene_key: list
    """``[slot centre x, y, yaw, length, depth, goal x, y, yaw]`` rounded to 1e-6: equal for
    every agent given the same env id, config and seed (checked by ``evaluate.py``)."""
    video_path: str | None = None
    error: str | None = None
    """The exception that ended the episode, if one did (then nothing else is measured)."""
    series: dict = field(default_factory=dict)
    """Time series (lists, JSON-ready): ``t`` (T,) [s]; ``driven`` (T + 1, 3) true rear-axle
    poses from reset on; ``speed`` (T,) signed [m/s]; ``desired_speed`` (T,) or None;
    ``plan_id`` (T,) index into ``plans`` of the plan held at each step (-1: none);
    ``plans`` list of (N_i, 3) poses; ``tracking_error`` (T,) [m] (NaN without a plan);
    ``plan_arclength`` (T,) distance along the held plan of the nearest point [m];
    ``slot_polygon`` (4, 2); ``obstacles`` list of (n_i, 2) or None; ``goal`` (3,)."""

    def to_dict(self, include_series: bool = True) -> dict:
        """A JSON-ready dict (NaN becomes None, numpy types become Python numbers).

        The time series are rounded to ``SERIES_DECIMALS`` decimals (10 um, 10 us: far
        below what a plot shows), which halves the file; the scalar metrics are exact.
        """
        out = asdict(self)
        if include_series:
            out["series"] = _rounded(out["series"], SERIES_DECIMALS)
        else:
            out.pop("series")
        return _jsonable(out)

    @classmethod
    def from_dict(cls, values: dict) -> EpisodeRecord:
        """Inverse of :meth:`to_dict` (None becomes NaN in the float fields)."""
        kwargs = {}
        for f in fields(cls):
            if f.name not in values:
                continue
            value = values[f.name]
            if f.type in ("float",) and value is None:
                value = math.nan
            kwargs[f.name] = value
        return cls(**kwargs)


# ----------------------------------------------------------------------------------------
# The episode
# ----------------------------------------------------------------------------------------


def run_episode(
    env_id: str,
    env_config: dict[str, Any] | None,
    agent_name: str,
    seed: int,
    model: str | os.PathLike | None = None,
    record_video: str | os.PathLike | None = None,
    max_steps: int | None = None,
) -> EpisodeRecord:
    """Run agent ``agent_name`` for one episode of ``env_id`` reset with ``seed``.

    Parameters
    ----------
    env_id : str
        A registered id, e.g. ``"autopark/ParallelParking-v0"``.
    env_config : dict or None
        The env's ``config``; the agent's ``env_overrides`` are merged over it.
    agent_name : str
        One of :data:`agents.registry.AGENT_NAMES`.
    seed : int
        ``env.reset(seed=seed)`` and the agent's seed: it fixes the whole episode.
    model : path or None
        Model file of a learned agent.
    record_video : directory or None
        Write the rendered episode there (mp4 with imageio + ffmpeg, else GIF with Pillow).
    max_steps : int or None
        Override of the registered time limit (short test episodes).
    """
    import gymnasium as gym

    import autopark_env  # noqa: F401  (registers the envs)
    from agents.registry import make_agent
    from autopark_env.config import EnvConfig

    seed = int(seed)
    base_config = dict(env_config or {})
    # Every agent but the random one is built before the env: the expert states its
    # requirements (pedals, scan) in ``env_overrides``, and a learned agent's model loads
    # without an env; the random agent needs the action space of the env it drives.
    agent = None
    if agent_name != "random":
        agent = make_agent(agent_name, env_config=base_config, model=model, seed=seed)
    overrides = dict(agent_attribute(agent, "env_overrides", {}) or {}) if agent else {}
    config = {**base_config, **overrides}
    typed = EnvConfig.from_dict(config)
    make_kwargs: dict[str, Any] = {"config": config}
    if record_video is not None:
        make_kwargs["render_mode"] = "rgb_array"
    if max_steps is not None:
        make_kwargs["max_episode_steps"] = int(max_steps)
    env = gym.make(env_id, **make_kwargs)
    try:
        if agent is None:
            agent = make_agent(agent_name, action_space=env.action_space, seed=seed)
        check = getattr(agent, "check_spaces", None)
        if callable(check):
            check(env.observation_space, env.action_space)
        return _rollout(env, env_id, agent_name, agent, seed, typed, record_video)
    finally:
        env.close()


def _rollout(env, env_id, agent_name, agent, seed, typed, record_video) -> EpisodeRecord:
    wall_start = time.perf_counter()
    obs, info = env.reset(seed=seed)
    reset = getattr(agent, "reset", None)
    if callable(reset):
        reset(seed)
    dt = typed.policy_dt
    unwrapped = env.unwrapped
    set_display_path = getattr(unwrapped, "set_display_path", None)

    poses = [_true_pose(info)]
    speeds: list[float] = []
    desired: list[float] = []
    plan_ids: list[int] = []
    errors: list[float] = []
    arclengths: list[float] = []
    plans: list[np.ndarray] = []
    predict_s: list[float] = []
    frames: list[np.ndarray] = []
    collision = bool(info.get("collision", False))
    out_of_bounds = bool(info.get("out_of_bounds", False))
    times: list[float] = []
    parked_time: float | None = None
    parking_started: float | None = None
    current_plan: np.ndarray | None = None
    plan_cache: tuple[np.ndarray, np.ndarray] | None = None  # (xy, cumulative arclength)

    if record_video is not None:
        frames.append(np.asarray(env.render()))
    state = None
    episode_start = np.array([True])
    terminated = truncated = False
    steps = 0
    while not (terminated or truncated):
        t0 = time.perf_counter()
        action, state = agent.predict(
            obs, state=state, episode_start=episode_start, deterministic=True
        )
        predict_s.append(time.perf_counter() - t0)
        episode_start = np.array([False])

        # The plan the agent holds for this step (read after predict: it may just have
        # planned). A new array means a new plan.
        path = agent_attribute(agent, "planned_path", None)
        if path is not None:
            path = np.asarray(path, dtype=float).reshape(-1, 3)
            if current_plan is None or not _same_array(path, current_plan):
                current_plan = path.copy()
                plans.append(current_plan)
                plan_cache = (current_plan[:, :2], _cumulative_length(current_plan[:, :2]))
                if callable(set_display_path):
                    set_display_path(current_plan)
        elif current_plan is not None:
            current_plan, plan_cache = None, None
            if callable(set_display_path):
                set_display_path(None)
        started = agent_attribute(agent, "parking_started_time_s", None)
        if started is not None:
            parking_started = float(started)
        want = agent_attribute(agent, "desired_speed", None)
        desired.append(math.nan if want is None else float(want))

        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        pose = _true_pose(info)
        poses.append(pose)
        speeds.append(float(info.get("speed", math.nan)))
        collision = collision or bool(info.get("collision", False))
        out_of_bounds = out_of_bounds or bool(info.get("out_of_bounds", False))
        # The env's own clock when it reports one (its substeps may end early on contact).
        times.append(float(info.get("time", steps * dt)))
        if parked_time is None and bool(info.get("is_success", False)):
            parked_time = times[-1]
        if plan_cache is not None:
            err, s = polyline_distance(pose[None, :2], plan_cache[0], plan_cache[1])
            errors.append(float(err[0]))
            arclengths.append(float(s[0]))
            plan_ids.append(len(plans) - 1)
        else:
            errors.append(math.nan)
            arclengths.append(math.nan)
            plan_ids.append(-1)
        if record_video is not None:
            frames.append(np.asarray(env.render()))
    wall = time.perf_counter() - wall_start

    slot = info.get("slot") or {}
    kind = str(info.get("kind", slot.get("kind", "")))
    vehicle = typed.vehicle
    slot_length = float(slot.get("length", math.nan))
    slot_min = minimum_slot_length(kind, vehicle)
    centre = tuple(float(v) for v in slot.get("center", (math.nan,) * 3))
    goal = np.asarray(info.get("goal", (math.nan,) * 3), dtype=float).reshape(-1)[:3]
    driven = np.asarray(poses, dtype=float)
    series = {
        "t": times,
        "driven": driven.tolist(),
        "speed": speeds,
        "desired_speed": desired if any(math.isfinite(v) for v in desired) else None,
        "plan_id": plan_ids,
        "plans": [p.tolist() for p in plans],
        "tracking_error": errors,
        "plan_arclength": arclengths,
        "slot_polygon": (
            rectangle_polygon(
                centre[0], centre[1], centre[2], slot_length, float(slot.get("depth", math.nan))
            ).tolist()
            if slot
            else None
        ),
        "obstacles": _obstacles(unwrapped),
        "goal": goal.tolist(),
    }
    if parked_time is None:
        time_to_park = math.nan
    else:
        time_to_park = parked_time - (parking_started or 0.0)
    tracking = np.asarray(errors, dtype=float)
    planning = agent_attribute(agent, "planning_time_s", None)
    video_path = None
    if record_video is not None:
        from agents.plots import write_video

        name = f"{agent_name}__{env_id.split('/')[-1]}__seed{seed}"
        video_path = str(write_video(frames, Path(record_video) / name, fps=typed.policy_frequency))
    return EpisodeRecord(
        agent=agent_name,
        env_id=env_id,
        seed=seed,
        kind=kind,
        slot_length_m=slot_length,
        slot_min_length_m=slot_min,
        slot_tightness=slot_length / slot_min if slot_min > 0 else math.nan,
        success=bool(info.get("is_success", False)),
        collision=collision,
        out_of_bounds=out_of_bounds,
        truncated=bool(truncated and not terminated),
        final_position_error_m=float(info.get("position_error_m", math.nan)),
        final_heading_error_deg=abs(float(info.get("heading_error_deg", math.nan))),
        max_tracking_error_m=(
            float(np.nanmax(tracking)) if np.any(np.isfinite(tracking)) else math.nan
        ),
        time_to_park_s=float(time_to_park),
        path_length_m=float(np.sum(np.hypot(*np.diff(driven[:, :2], axis=0).T))),
        gear_shifts=count_gear_shifts(np.asarray(speeds, dtype=float)),
        planning_time_s=math.nan if planning is None else float(planning),
        decision_time_ms=1e3 * float(np.median(predict_s)) if predict_s else math.nan,
        steps=steps,
        sim_time_s=times[-1] if times else 0.0,
        wall_time_s=wall,
        scene_key=[
            round(v, 6)
            for v in (*centre, slot_length, float(slot.get("depth", math.nan)), *goal.tolist())
        ],
        video_path=video_path,
        series=series,
    )


def _true_pose(info: dict) -> np.ndarray:
    pose = info.get("rear_axle_pose")
    if pose is None:
        raise ValueError(
            "the env's info has no 'rear_axle_pose'; the evaluation needs the true pose"
        )
    return np.asarray(pose, dtype=float).reshape(3)


def _same_array(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.array_equal(a, b))


def _obstacles(unwrapped) -> list | None:
    """Ground outlines of the true scene, for the plots (None if the env hides its scene)."""
    scene = getattr(unwrapped, "scene", None)
    if scene is None or not hasattr(scene, "obstacle_polygons"):
        return None
    return [np.asarray(p, dtype=float).tolist() for p in scene.obstacle_polygons()]


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to run, as it travels to a worker process or a Ray task (picklable)."""

    env_id: str
    env_config: dict
    agent_name: str
    seed: int
    model: str | None = None
    label: str | None = None
    """Name of the agent in the results (default ``agent_name``; differs when one
    algorithm is evaluated with several model files)."""
    record_video: str | None = None
    max_steps: int | None = None


def run_task(task: EpisodeTask) -> EpisodeRecord:
    """:func:`run_episode` for ``task``; an exception becomes a failed record with ``error``
    set, so one broken episode does not lose a whole evaluation (``evaluate.py`` reports
    every such episode)."""
    label = task.label or task.agent_name
    try:
        record = run_episode(
            task.env_id,
            task.env_config,
            task.agent_name,
            task.seed,
            model=task.model,
            record_video=task.record_video,
            max_steps=task.max_steps,
        )
    except Exception as exc:  # noqa: BLE001  (reported in the record, counted as failure)
        import traceback

        return _error_record(task, label, f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}")
    record.agent = label
    return record


def _error_record(task: EpisodeTask, label: str, error: str) -> EpisodeRecord:
    nan = math.nan
    short = task.env_id.split("/")[-1].lower()
    kind = (
        "parallel" if "parallel" in short else "perpendicular" if "perpendicular" in short else ""
    )
    return EpisodeRecord(
        agent=label,
        env_id=task.env_id,
        seed=int(task.seed),
        kind=kind,
        slot_length_m=nan,
        slot_min_length_m=nan,
        slot_tightness=nan,
        success=False,
        collision=False,
        out_of_bounds=False,
        truncated=False,
        final_position_error_m=nan,
        final_heading_error_deg=nan,
        max_tracking_error_m=nan,
        time_to_park_s=nan,
        path_length_m=nan,
        gear_shifts=0,
        planning_time_s=nan,
        decision_time_ms=nan,
        steps=0,
        sim_time_s=0.0,
        wall_time_s=nan,
        scene_key=[],
        error=error,
        series={},
    )


WORKER_THREAD_VARIABLES = (
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "NUMBA_NUM_THREADS",
)
"""Thread counts of the numerical libraries, read when each library is first imported: an
evaluation worker (a process or a Ray task) gets these set to 1 *before* it starts, so N
workers use N cores and not N x cores threads."""


# ----------------------------------------------------------------------------------------
# Metrics
# ----------------------------------------------------------------------------------------


def minimum_slot_length(kind: str, vehicle) -> float:
    """Smallest slot length along the row [m] for ``kind`` and ``vehicle``.

    :func:`planners.slot_geometry.min_parallel_slot` / ``min_perpendicular_slot`` with
    their default safety margin (l_s = 0.2 m) and, for perpendicular bays, an aisle wide
    enough (eq 6): the paper's one-manoeuvre minimum, so tightness 1 is the tightest slot
    the paper's method parks in. Without the planners, the car's own length (parallel) or
    width (perpendicular).
    """
    try:
        from planners.slot_geometry import min_parallel_slot, min_perpendicular_slot
    except ImportError:
        min_parallel_slot = min_perpendicular_slot = None
    if kind == "parallel":
        return float(min_parallel_slot(vehicle).length if min_parallel_slot else vehicle.length)
    if kind == "perpendicular":
        if min_perpendicular_slot:
            return float(min_perpendicular_slot(vehicle).length)
        return float(vehicle.width)
    return math.nan


def _cumulative_length(xy: np.ndarray) -> np.ndarray:
    seg = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
    return np.concatenate([[0.0], np.cumsum(seg)])


def polyline_distance(
    points: np.ndarray, polyline: np.ndarray, cumulative: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Distance of each point to a polyline, and the arc length of its nearest point.

    Parameters
    ----------
    points : array, shape (M, 2) [m]
    polyline : array, shape (N, 2) [m], N >= 1 (one vertex: distance to that point)
    cumulative : array, shape (N,) [m] or None
        Arc length at each vertex (computed when None).

    Returns
    -------
    distance : array, shape (M,) [m]
    arclength : array, shape (M,) [m]
        Distance along the polyline from its first vertex to the nearest point.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    line = np.asarray(polyline, dtype=float).reshape(-1, 2)
    if len(line) == 0:
        raise ValueError("polyline must have at least one vertex")
    if cumulative is None:
        cumulative = _cumulative_length(line)
    if len(line) == 1:
        return np.hypot(*(pts - line[0]).T), np.zeros(len(pts))
    a, b = line[:-1], line[1:]
    ab = b - a  # (S, 2)
    len2 = np.einsum("ij,ij->i", ab, ab)
    ap = pts[:, None, :] - a[None, :, :]  # (M, S, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(len2 > 0, np.einsum("msk,sk->ms", ap, ab) / len2, 0.0)
    u = np.clip(u, 0.0, 1.0)
    nearest = a[None] + u[..., None] * ab[None]
    d = np.hypot(*(pts[:, None, :] - nearest).transpose(2, 0, 1))  # (M, S)
    k = np.argmin(d, axis=1)
    rows = np.arange(len(pts))
    seg_len = np.sqrt(len2)
    return d[rows, k], cumulative[k] + u[rows, k] * seg_len[k]


def count_gear_shifts(speeds: np.ndarray, moving: float = MOVING_SPEED) -> int:
    """Changes of driving direction in a signed speed series (samples slower than
    ``moving`` [m/s] are standstill and do not count as either direction)."""
    v = np.asarray(speeds, dtype=float).reshape(-1)
    direction = np.sign(v[np.isfinite(v) & (np.abs(v) >= moving)])
    return int(np.count_nonzero(np.diff(direction) != 0)) if len(direction) > 1 else 0


def wilson_interval(successes: int, trials: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (95 % for the default ``z``).

    Returns ``(nan, nan)`` for zero trials. Unlike the normal approximation it stays in
    [0, 1] and is not empty at 0 or ``trials`` successes.
    """
    if trials < 0 or successes < 0 or successes > trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes} of {trials}")
    if trials == 0:
        return (math.nan, math.nan)
    p = successes / trials
    z2 = z * z
    centre = (p + z2 / (2 * trials)) / (1 + z2 / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z2 / (4 * trials * trials)) / (1 + z2 / trials)
    # Clamped so that low <= p <= high holds exactly, not just up to rounding.
    return (max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half)))


def summarize(records: list[EpisodeRecord] | list[dict], include_series: bool = True) -> dict:
    """Summary of one agent's episodes.

    Returns a dict with ``episodes_count``; ``success_rate``, ``collision_rate`` and their
    95 % Wilson intervals ``success_rate_ci95``, ``collision_rate_ci95`` (``[low, high]``);
    for each of :data:`SUMMARY_METRICS` a dict ``{"median", "p95", "n"}`` over the episodes
    where that metric is finite (``None`` where there are none; an episode that ended in an
    exception counts as a failure and adds to no metric); and ``episodes``, one
    record dict each, in the order given.
    """
    recs = [r if isinstance(r, EpisodeRecord) else EpisodeRecord.from_dict(r) for r in records]
    n = len(recs)
    successes = sum(bool(r.success) for r in recs)
    collisions = sum(bool(r.collision) for r in recs)
    out: dict[str, Any] = {
        "episodes_count": n,
        "successes": successes,
        "collisions": collisions,
        "errors": sum(r.error is not None for r in recs),
        "success_rate": successes / n if n else math.nan,
        "success_rate_ci95": list(wilson_interval(successes, n)),
        "collision_rate": collisions / n if n else math.nan,
        "collision_rate_ci95": list(wilson_interval(collisions, n)),
    }
    measured = [r for r in recs if r.error is None]
    for name in SUMMARY_METRICS:
        values = np.array([_as_float(getattr(r, name)) for r in measured], dtype=float)
        values = values[np.isfinite(values)]
        out[name] = {
            "median": float(np.median(values)) if len(values) else math.nan,
            "p95": float(np.percentile(values, 95)) if len(values) else math.nan,
            "n": int(len(values)),
        }
    out["episodes"] = [r.to_dict(include_series=include_series) for r in recs]
    return _jsonable(out)


def _rounded(value: Any, decimals: int) -> Any:
    if isinstance(value, dict):
        return {k: _rounded(v, decimals) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_rounded(v, decimals) for v in value]
    if isinstance(value, (float, np.floating)) and math.isfinite(value):
        return round(float(value), decimals)
    return value


def _as_float(value: Any) -> float:
    return math.nan if value is None else float(value)


def _jsonable(value: Any) -> Any:
    """Nested containers of Python scalars only; NaN and infinities become None."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    return value
