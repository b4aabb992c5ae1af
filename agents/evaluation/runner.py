"""One seeded episode in, one :class:`~agents.evaluation.records.EpisodeRecord` out.

Importable on its own (worker processes and Ray tasks call :func:`run_task`) and free of
any scheduling: an episode's record depends on ``(env_id, env_config, agent, seed,
model)`` only, so running episodes in any order, in any process, gives the same records
(up to the wall-clock fields :data:`~agents.evaluation.records.TIMING_FIELDS`).

Follow one episode: :func:`run_episode` builds the agent (its ``env_overrides`` merge over
the config), makes the env and hands both to :func:`agents.evaluation.episode.rollout`, the
project's one episode loop. :class:`EpisodeLog` watches the loop: after every step it logs
the true rear-axle pose (``info``, never the noisy observation), the signed speed, the
agent's plan and desired speed; :meth:`EpisodeLog.record` computes the metrics from those
logs at the end.
"""

from __future__ import annotations

import math
import os
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation.episode import Rollout, Step, rollout
from agents.evaluation.records import (
    EpisodeRecord,
    count_gear_shifts,
    cumulative_length,
    minimum_slot_length,
    polyline_distance,
    slot_values,
    wrong_slots,
)
from agents.policies.base import agent_attribute
from autopark_env.geometry import rectangle_polygon
from autopark_env.scene import Slot

__all__ = [
    "REALISTIC_IMPERFECTIONS",
    "EpisodeLog",
    "EpisodeTask",
    "check_learned_agent",
    "evaluate",
    "run_episode",
    "run_task",
    "video_stem",
]

REALISTIC_IMPERFECTIONS = {
    "steering_lag_s": 0.1,
    "pedal_lag_s": 0.2,
    "localization_noise_m": 0.03,
}
"""The paper's car is not ideal: steering lag 0.1 s (the steering rate limit is always on:
``VehicleParams.max_steer_rate``), pedal lag 0.2 s, 3 cm localisation noise. ``evaluate.py``
applies them unless ``--ideal``; benchmarks and tests that score as it does read them here."""


class EpisodeLog:
    """The logs of one episode that the metrics and the plots are computed from.

    Pass :meth:`on_reset` and :meth:`on_step` to :func:`~agents.evaluation.episode.rollout`,
    then :meth:`record`. With ``record_video`` it also renders a frame after the reset and
    after every step (the env needs ``render_mode="rgb_array"``), and shows the agent's
    plan in them.
    """

    def __init__(self, env: Any, agent: Any, record_video: bool = False) -> None:
        self.env = env
        self.agent = agent
        self.record_video = record_video
        self.set_display_path = getattr(env.unwrapped, "set_display_path", None)
        self.dt = env.unwrapped.config.policy_dt

    def on_reset(self, observation: Any, info: dict) -> None:
        self.poses = [_true_pose(info)]
        self.speeds: list[float] = []
        self.desired: list[float] = []
        self.plan_ids: list[int] = []
        self.errors: list[float] = []
        self.arclengths: list[float] = []
        self.plans: list[np.ndarray] = []
        self.times: list[float] = []
        self.frames: list[np.ndarray] = []
        self.collision = bool(info.get("collision", False))
        self.moving_contact = bool(info.get("moving_contact", False))
        self.out_of_bounds = bool(info.get("out_of_bounds", False))
        self.parked_time: float | None = None
        self.parking_started: float | None = None
        self.current_plan: np.ndarray | None = None
        self.plan_cache: tuple[np.ndarray, np.ndarray] | None = None  # (xy, arclength)
        if self.record_video:
            self.frames.append(np.asarray(self.env.render()))

    def on_step(self, step: Step) -> None:
        agent, info = self.agent, step.info
        self._note_plan(agent_attribute(agent, "planned_path", None))
        started = agent_attribute(agent, "parking_started_time_s", None)
        if started is not None:
            self.parking_started = float(started)
        want = agent_attribute(agent, "desired_speed", None)
        self.desired.append(math.nan if want is None else float(want))

        pose = _true_pose(info)
        self.poses.append(pose)
        self.speeds.append(float(info.get("speed", math.nan)))
        self.collision = self.collision or bool(info.get("collision", False))
        self.moving_contact = self.moving_contact or bool(info.get("moving_contact", False))
        self.out_of_bounds = self.out_of_bounds or bool(info.get("out_of_bounds", False))
        # The env's own clock when it reports one (its substeps may end early on contact).
        self.times.append(float(info.get("time", (step.index + 1) * self.dt)))
        if self.parked_time is None and bool(info.get("is_success", False)):
            self.parked_time = self.times[-1]
        if self.plan_cache is not None:
            err, s = polyline_distance(pose[None, :2], *self.plan_cache)
            self.errors.append(float(err[0]))
            self.arclengths.append(float(s[0]))
            self.plan_ids.append(len(self.plans) - 1)
        else:
            self.errors.append(math.nan)
            self.arclengths.append(math.nan)
            self.plan_ids.append(-1)
        if self.record_video:
            self.frames.append(np.asarray(self.env.render()))

    def _note_plan(self, path: Any) -> None:
        """The plan the agent holds at this step; a new array (other values) is a new plan."""
        if path is not None:
            path = np.asarray(path, dtype=float).reshape(-1, 3)
            if self.current_plan is None or not _same_array(path, self.current_plan):
                self.current_plan = path.copy()
                self.plans.append(self.current_plan)
                xy = self.current_plan[:, :2]
                self.plan_cache = (xy, cumulative_length(xy))
                if callable(self.set_display_path):
                    self.set_display_path(self.current_plan)
        elif self.current_plan is not None:
            self.current_plan, self.plan_cache = None, None
            if callable(self.set_display_path):
                self.set_display_path(None)

    def record(self, label: str, env_id: str, outcome: Rollout) -> EpisodeRecord:
        """The episode's record from the logs and the loop's ``outcome``."""
        info = outcome.final_info
        slot = info.get("slot") or {}
        kind = str(info.get("kind", slot.get("kind", "")))
        vehicle = self.env.unwrapped.config.vehicle
        slot_length = float(slot.get("length", math.nan))
        slot_min = minimum_slot_length(kind, vehicle, slot.get("angle"))
        centre = tuple(float(v) for v in slot.get("center", (math.nan,) * 3))
        depth = float(slot.get("depth", math.nan))
        goal = np.asarray(info.get("goal", (math.nan,) * 3), dtype=float).reshape(-1)[:3]
        driven = np.asarray(self.poses, dtype=float)
        desired = self.desired
        series = {
            "t": self.times,
            "driven": driven.tolist(),
            "speed": self.speeds,
            "desired_speed": desired if any(math.isfinite(v) for v in desired) else None,
            "plan_id": self.plan_ids,
            "plans": [p.tolist() for p in self.plans],
            "tracking_error": self.errors,
            "plan_arclength": self.arclengths,
            "slot_polygon": (
                rectangle_polygon(centre[0], centre[1], centre[2], slot_length, depth).tolist()
                if slot
                else None
            ),
            "obstacles": _obstacles(self.env.unwrapped),
            "goal": goal.tolist(),
        }
        if self.parked_time is None:
            time_to_park = math.nan
        else:
            time_to_park = self.parked_time - (self.parking_started or 0.0)
        tracking = np.asarray(self.errors, dtype=float)
        planning = agent_attribute(self.agent, "planning_time_s", None)
        taken = agent_attribute(self.agent, "slots_taken", None)
        attempted = agent_attribute(self.agent, "slots_attempted", None)
        true_slot = Slot(*centre, slot_length, depth, kind) if slot else None
        decisions = outcome.decision_times_s
        return EpisodeRecord(
            agent=label,
            env_id=env_id,
            seed=outcome.seed,
            kind=kind,
            slot_length_m=slot_length,
            slot_min_length_m=slot_min,
            slot_tightness=slot_length / slot_min if slot_min > 0 else math.nan,
            success=bool(info.get("is_success", False)),
            collision=self.collision,
            moving_contact=self.moving_contact,
            out_of_bounds=self.out_of_bounds,
            truncated=bool(outcome.truncated and not outcome.terminated),
            final_position_error_m=float(info.get("position_error_m", math.nan)),
            final_heading_error_deg=abs(float(info.get("heading_error_deg", math.nan))),
            max_tracking_error_m=(
                float(np.nanmax(tracking)) if np.any(np.isfinite(tracking)) else math.nan
            ),
            time_to_park_s=float(time_to_park),
            path_length_m=float(np.sum(np.hypot(*np.diff(driven[:, :2], axis=0).T))),
            gear_shifts=count_gear_shifts(np.asarray(self.speeds, dtype=float)),
            planning_time_s=math.nan if planning is None else float(planning),
            decision_time_ms=1e3 * float(np.median(decisions)) if decisions else math.nan,
            steps=outcome.steps,
            sim_time_s=self.times[-1] if self.times else 0.0,
            wall_time_s=outcome.wall_time_s,
            scene_key=[round(v, 6) for v in (*centre, slot_length, depth, *goal.tolist())],
            slots_taken=None if taken is None else [slot_values(t) for t in taken],
            wrong_slots_taken=(
                None if taken is None or true_slot is None else wrong_slots(taken, true_slot)
            ),
            wrong_slot_attempts=(
                None
                if attempted is None or true_slot is None
                else wrong_slots(attempted, true_slot)
            ),
            series=series,
        )


def _make_agent(
    agent: Any,
    env_config: dict,
    model: Any,
    seed: int,
    action_space=None,
    trust_model: bool = False,
):
    """``agent`` itself, or the registry's agent of that name (None: 'random' before its env)."""
    if not isinstance(agent, str):
        return agent
    from agents.policies.registry import make_agent

    if agent == "random" and action_space is None:
        return None
    return make_agent(
        agent,
        env_config=env_config,
        model=model,
        seed=seed,
        action_space=action_space,
        trust_model=trust_model,
    )


def _make_env(env_id: str, env_config: dict, agent: Any, video: bool, max_steps: int | None):
    """The env of ``env_id`` with ``env_config`` and the agent's ``env_overrides`` over it."""
    import gymnasium as gym

    import autopark_env  # noqa: F401  (registers the envs)

    overrides = dict(agent_attribute(agent, "env_overrides", {}) or {}) if agent else {}
    kwargs: dict[str, Any] = {"config": {**env_config, **overrides}}
    if video:
        kwargs["render_mode"] = "rgb_array"
    if max_steps is not None:
        kwargs["max_episode_steps"] = int(max_steps)
    return gym.make(env_id, **kwargs)


def _label(agent: Any) -> str:
    return agent if isinstance(agent, str) else str(getattr(agent, "name", type(agent).__name__))


def video_stem(label: str, env_id: str, seed: int) -> str:
    """File name (without suffix) of the video of one episode."""
    return f"{label}__{env_id.split('/')[-1]}__seed{int(seed)}"


def _episode(env, env_id: str, agent, seed: int, label: str, video_dir) -> EpisodeRecord:
    check = getattr(agent, "check_spaces", None)
    if callable(check):
        check(env.observation_space, env.action_space)
    log = EpisodeLog(env, agent, record_video=video_dir is not None)
    outcome = rollout(env, agent, seed, on_reset=log.on_reset, on_step=log.on_step)
    record = log.record(label, env_id, outcome)
    if video_dir is not None:
        from agents.evaluation.plots import write_video

        fps = env.unwrapped.config.policy_frequency
        stem = Path(video_dir) / video_stem(label, env_id, seed)
        record.video_path = str(write_video(log.frames, stem, fps=fps))
    return record


def run_episode(
    env_id: str,
    env_config: dict[str, Any] | None,
    agent: Any,
    seed: int,
    model: str | os.PathLike | None = None,
    record_video: str | os.PathLike | None = None,
    max_steps: int | None = None,
    trust_model: bool = False,
) -> EpisodeRecord:
    """Run ``agent`` for one episode of ``env_id`` reset with ``seed``.

    :param env_id: a registered id, e.g. ``"autopark/ParallelParking-v0"``
    :param env_config: the env's ``config``; the agent's ``env_overrides`` are merged over it
    :param agent: one of :data:`agents.policies.registry.AGENT_NAMES` (built with this
        seed, which also seeds its randomness), or an agent object
    :param seed: ``env.reset(seed=seed)``: it fixes the whole episode
    :param model: model file of a learned agent given by name
    :param record_video: write the rendered episode into this folder (mp4 with imageio +
        ffmpeg, else GIF with Pillow)
    :param max_steps: override of the registered time limit (short test episodes)
    :param trust_model: also load a pickle-based SB3 zip as ``model`` (it can run code)
    """
    seed = int(seed)
    config = dict(env_config or {})
    # Every agent but the random one is built before the env: the expert states its
    # requirements (pedals, scan) in ``env_overrides``, and a learned agent's model loads
    # without an env; the random agent needs the action space of the env it drives.
    built = _make_agent(agent, config, model, seed, trust_model=trust_model)
    env = _make_env(env_id, config, built, record_video is not None, max_steps)
    try:
        if built is None:
            built = _make_agent(agent, config, model, seed, env.action_space, trust_model)
        return _episode(env, env_id, built, seed, _label(agent), record_video)
    finally:
        env.close()


def evaluate(
    agent: Any,
    env_id: str,
    env_config: dict[str, Any] | None,
    seeds,
    *,
    model: str | os.PathLike | None = None,
    max_steps: int | None = None,
    trust_model: bool = False,
) -> list[EpisodeRecord]:
    """The records of ``agent`` on ``reset(seed=s)`` for each of ``seeds``, in order.

    ``agent`` as in :func:`run_episode`. An agent object drives all the episodes in one
    env (a training run's in-memory model: ``SB3Agent(model)``); an agent given by name
    is built anew for each seed, exactly as ``evaluate.py`` builds it.
    """
    if isinstance(agent, str):
        return [
            run_episode(
                env_id, env_config, agent, s, model, max_steps=max_steps, trust_model=trust_model
            )
            for s in seeds
        ]
    env = _make_env(env_id, dict(env_config or {}), agent, False, max_steps)
    try:
        return [_episode(env, env_id, agent, int(s), _label(agent), None) for s in seeds]
    finally:
        env.close()


def check_learned_agent(
    agent: str,
    model: str | os.PathLike,
    env_ids,
    env_config: dict[str, Any] | None,
    trust_model: bool = False,
) -> None:
    """Load learned agent ``agent`` from ``model`` once and check it against each env's spaces.

    The agent and the envs are built as :func:`run_episode` builds them (the agent's
    ``env_overrides`` over ``env_config``), so a model of another algorithm or of other
    spaces fails here, once, with the model's ``ValueError``, before any episode runs.
    """
    config = dict(env_config or {})
    built = _make_agent(agent, config, model, 0, trust_model=trust_model)
    for env_id in env_ids:
        env = _make_env(env_id, config, built, False, None)
        try:
            built.check_spaces(env.observation_space, env.action_space)
        except ValueError as exc:
            raise ValueError(f"model {str(model)!r} on {env_id}: {exc}") from None
        finally:
            env.close()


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
    trust_model: bool = False
    """Also load a pickle-based SB3 zip as ``model`` (``evaluate.py --trust-model``)."""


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
            trust_model=task.trust_model,
        )
    except Exception as exc:  # noqa: BLE001  (reported in the record, counted as failure)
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
