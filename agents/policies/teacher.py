"""The Hybrid A* teacher: a DAgger labeller without phases, planning from the state reached.

:class:`ReplanningLabeller` plans a deterministic Hybrid A* path from the observed pose to
the goal whenever the car is off the plan in hand (``keep_lateral_m`` across it,
``keep_heading_deg`` off its heading) or has none, and asks for the first metres of it.
Keeping a plan while the car is on it is the least memory that stops the car dithering
between neighbouring plans; the last metres, in line with the slot, need no plan at all
(:meth:`ReplanningLabeller._dock`: a function of the state alone). Unlike the paper's
expert (:mod:`agents.policies.expert`) it has no phases and no random planner, so two visits
of one state get one label.

It is privileged, a teacher and not an agent of ``evaluate.py``: the obstacles come from
the env's true scene (``env.unwrapped.scene``), which the clone never sees in full, as in
"learning by cheating" (Chen et al., CoRL 2019). Ego state and goal come from the
observation (observed, noisy pose; speed, steering angle), so a label is a function of
what the clone is shown plus the scene.

The answer is an ``action_mode="acceleration"`` action, ``(acceleration, steering)`` in
``[-1, 1]``:

* steering: the road-wheel angle of the plan's curvature a little ahead of the car,
  ``atan(L * kappa(s_p))`` with ``s_p = |v| * preview_time_s`` (the steering lags), plus
  a feedback onto the plan from the car's offset and heading error to it; with
  ``steer_step_rad`` at most that far from the wheels' angle now (the actuator turns at
  ``max_steer_rate`` whatever the target, and the label is continuous in the observed
  angle);
* speed: towards the first stop of the plan (a cusp or the goal), the least of the
  cruise speed, ``sqrt(2 * deceleration * (remaining - |v| * stop_delay_s))`` (a stop
  where the pedal lag lets it), the lateral-acceleration limit of the curvature ahead and
  the steering-rate limit (the wheels turn at ``max_steer_rate`` only), at least
  ``creep_speed`` short of the stop; standing with the wheels far from the angle asked
  for, it waits; the acceleration is ``speed_gain * (v_target - v)``, clipped to the car's
  limits.
* within ``goal_position_m`` / ``goal_heading_deg`` of the goal: brake to a stand.
* from a search start, behind the scene's nominal near start (``Scene.near_start``) on the
  aisle: along the aisle line to it, no plan (:meth:`ReplanningLabeller._approach`); the
  planner takes over ``approach_margin_m`` short of it.
* no plan (the car closer than ``planner_margin`` to something: a plan without the margin;
  the time limit): brake, steering held.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from autopark_env.config_utils import check_range, dataclass_from_dict
from autopark_env.dynamics import GEAR_CHANGE_SPEED
from autopark_env.geometry import wrap_angle

__all__ = ["ReplanningConfig", "ReplanningLabeller", "first_move"]


@dataclass(frozen=True)
class ReplanningConfig:
    """Tuning of :class:`ReplanningLabeller` (SI units)."""

    forward_speed: float = 1.0
    """Cruise speed forward [m/s]."""
    reverse_speed: float = 0.8
    """Cruise speed in reverse [m/s]."""
    creep_speed: float = 0.15
    """Least speed short of a stop, so that the car reaches it [m/s]."""
    deceleration: float = 0.5
    """Planned deceleration into a stop [m/s^2]."""
    stop_delay_s: float = 0.3
    """Dead time before braking bites (pedal lag + one control step) [s]."""
    stop_tolerance_m: float = 0.03
    """A stop is reached this close to it [m]."""
    lateral_acceleration: float = 0.6
    """Speed limit from the curvature ahead [m/s^2]."""
    steer_rate_margin: float = 0.5
    """Share of ``max_steer_rate`` a speed may ask of the steering along the path."""
    wait_steer_rad: float = 0.12
    """Standing, wait while the wheels are further than this from the angle asked [rad];
    above the steering range (10): never wait, the wheels turn while the car creeps off."""
    preview_time_s: float = 0.3
    """Steering look-ahead: the curvature ``|v| * preview_time_s`` ahead [s]."""
    look_ahead_m: float = 1.5
    """Path length ahead read for the curvature and steering-rate limits [m]."""
    speed_gain: float = 2.0
    """Acceleration per speed error [1/s]."""
    goal_position_m: float = 0.12
    """Brake to a stand within this distance of the goal ... [m]"""
    goal_heading_deg: float = 2.0
    """... and this heading error [deg]."""
    dock_length_m: float = 3.0
    """Docking region: at most this far from the goal along its axis ... [m]"""
    dock_lateral_m: float = 0.25
    """... this far across it [m] ..."""
    dock_heading_deg: float = 8.0
    """... and this far off its heading [deg] (:meth:`ReplanningLabeller._dock`)."""
    dock_settle_m: float = 0.8
    """Length scale of the docking steering's return to the axis [m]."""
    dock_speed: float = 0.5
    """Docking cruise speed [m/s]."""
    shuffle_m: float = 0.3
    """Docking with the heading or the offset still off: back and forth within this of the
    goal along its axis [m]."""
    keep_lateral_m: float = 0.08
    """Keep the plan in hand while the car is at most this far across it ... [m]"""
    keep_heading_deg: float = 4.0
    """... and this far off its heading [deg]; else plan again from where it is."""
    steer_step_rad: float = 0.0
    """> 0: the steering answer is at most this far from the wheels' angle now [rad] (0: the
    angle the plan asks for)."""
    planner_time_s: float = 0.5
    """Hybrid A* time limit per plan [s]."""
    planner_margin: float = 0.1
    """Clearance the plans keep from the obstacles [m]."""
    approach_margin_m: float = 0.75
    """Approach (a search start): along the aisle until this far short of the scene's
    nominal near start, then plan (:meth:`ReplanningLabeller._approach`) [m]. Above the
    near starts' draw behind the nominal (0.5 m) by 8 sigma of 3 cm pose noise, so a near
    start is planned from at once, as without the approach."""
    approach_lateral_m: float = 1.0
    """... while the car is at most this far across the aisle line of the near start [m] ..."""
    approach_heading_deg: float = 30.0
    """... this far off its heading [deg] and not reversing."""
    approach_settle_m: float = 3.0
    """Length scale of the approach steering's return to the aisle line [m]."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            check_range(f"ReplanningConfig.{f.name}", value, 0.0, 100.0)
        for name in (
            "forward_speed",
            "reverse_speed",
            "creep_speed",
            "deceleration",
            "planner_time_s",
            "speed_gain",
            "steer_rate_margin",
            "dock_settle_m",
            "dock_speed",
            "approach_settle_m",
        ):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"ReplanningConfig.{name} must be > 0, got {getattr(self, name)}")

    @classmethod
    def from_dict(cls, values: dict | ReplanningConfig | None) -> ReplanningConfig:
        """``cls(**values)``; an unknown key is a ``ValueError`` naming it."""
        return dataclass_from_dict(cls, values, "ReplanningConfig")


def first_move(
    poses: np.ndarray, directions: np.ndarray, min_length: float = 0.01
) -> tuple[np.ndarray, int]:
    """The poses up to the plan's first cusp and their gear; moves shorter than
    ``min_length`` are skipped (a plan may start with a zero-length move, a car may stand
    a few cm short of a cusp).

    The cusp is the first pose of the other gear, which ends this move and starts the
    next. (:func:`controllers.tracking.split_at_cusps` cuts a step between the gears by
    its displacement instead; with it the labels, and the trained clones, would differ.)
    """
    poses = np.asarray(poses, dtype=float)
    directions = np.asarray(directions, dtype=int)
    start = 0
    while True:
        change = np.nonzero(directions[start:] != directions[start])[0]
        end = start + (int(change[0]) if len(change) else len(directions) - start)
        piece = poses[start : min(end + 1, len(poses))]
        length = float(_arc(piece)[-1])
        if length >= min_length or end >= len(directions):
            return piece, int(directions[start])
        start = end


def _arc(poses: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))])


class ReplanningLabeller:
    """Labels every step from a Hybrid A* plan of the observed state (module docstring).

    ``env``: the env the rollouts step (any wrapper; its ``unwrapped`` scene and config
    are read at every call), in ``action_mode="acceleration"``.
    """

    action_mode = "acceleration"
    """What :meth:`predict` answers in (DAgger uses it as the label as it is)."""

    def __init__(self, env, config: dict | ReplanningConfig | None = None) -> None:
        from planners.hybrid_astar import HybridAStar

        self.env = env
        self.config = ReplanningConfig.from_dict(config)
        base = env.unwrapped
        if base.config.action_mode != "acceleration":
            raise ValueError(
                "ReplanningLabeller answers in action_mode='acceleration'; the env has "
                f"{base.config.action_mode!r}"
            )
        # The second, with no clearance kept, for a car already closer than the margin
        # to something (its start pose "collides" for the first).
        self._planners = [
            HybridAStar(time_limit_s=self.config.planner_time_s, margin=m)
            for m in (self.config.planner_margin, 0.0)
        ]
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        self._forget()
        self.planning_time_s = 0.0
        self.desired_speed: float | None = None
        self.plans = 0
        self.failed_plans = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.label(observation), state

    def label(self, observation: dict[str, Any]) -> np.ndarray:
        """The action for ``observation`` (one env observation) in the env's current scene."""
        base = self.env.unwrapped
        if base.scene is None:
            raise ValueError("ReplanningLabeller.label called before env.reset()")
        cfg, car = self.config, base.config.vehicle
        dec = base.layout.decode(observation)
        pose = np.asarray(dec.ego_pose, dtype=float)
        speed, steer = float(dec.speed), float(dec.steer)
        goal = np.asarray(base.scene.goal, dtype=float)
        if math.hypot(*(pose[:2] - goal[:2])) <= cfg.goal_position_m and abs(
            math.remainder(pose[2] - goal[2], 2 * math.pi)
        ) <= math.radians(cfg.goal_heading_deg):
            self._forget()
            return self._action(0.0, speed, steer, steer)
        dock = self._dock(pose, goal, speed, steer)
        if dock is not None:
            self._forget()
            return dock
        approach = self._approach(pose, speed, steer)
        if approach is not None:
            self._forget()
            return approach
        standing = abs(speed) < 0.05
        kept = self._kept_plan(pose)
        if kept is None:
            if not self._replan(pose, goal):
                return self._action(0.0, speed, steer, steer)
            kept = (self._poses, self._directions, 0.0, 0.0)
        poses, directions, lateral, heading = kept
        move, gear = first_move(poses, directions, cfg.stop_tolerance_m if standing else 0.01)
        s = _arc(move)
        remaining = float(s[-1])
        if len(move) < 2 or remaining < 1e-6:
            return self._action(0.0, speed, steer, steer)
        # Curvature along the move (heading change per metre, the same sign convention in
        # both gears: tan(steer) = L * gear * kappa).
        dyaw = wrap_angle(np.diff(move[:, 2]))
        ds = np.maximum(np.diff(s), 1e-9)
        kappa = np.clip(dyaw / ds, -car.max_curvature, car.max_curvature)
        mid = 0.5 * (s[:-1] + s[1:])
        s_p = min(abs(speed) * cfg.preview_time_s, mid[-1])
        # Feedforward from the path, feedback onto it.
        target_steer = self._steer_onto(
            gear, gear * float(np.interp(s_p, mid, kappa)), lateral, heading
        )
        ahead = mid <= cfg.look_ahead_m
        v = cruise = cfg.forward_speed if gear > 0 else cfg.reverse_speed
        if ahead.any():
            k_max = float(np.max(np.abs(kappa[ahead])))
            if k_max > 1e-6:
                v = min(v, math.sqrt(cfg.lateral_acceleration / k_max))
            # The wheels must turn from where they are to each angle ahead in the time the
            # car takes to get there: v <= margin * rate * distance / angle.
            need = np.abs(np.arctan(car.wheelbase * gear * kappa[ahead]) - steer)
            dist = np.maximum(mid[ahead], 0.05)
            bound = cfg.steer_rate_margin * car.max_steer_rate * dist / np.maximum(need, 1e-6)
            v = min(v, float(np.min(bound)))
        gap = remaining - abs(speed) * cfg.stop_delay_s
        v = min(v, math.sqrt(2.0 * cfg.deceleration * max(gap, 0.0)))
        v = max(v, min(cfg.creep_speed, cruise))
        if remaining <= cfg.stop_tolerance_m:
            v = 0.0
        if standing and abs(target_steer - steer) > cfg.wait_steer_rad:
            v = 0.0  # turn the wheels standing before setting off
        return self._action(gear * v, speed, target_steer, steer)

    def _forget(self) -> None:
        self._poses = self._directions = None
        self._index = 0
        self.planned_path = None

    def _replan(self, pose: np.ndarray, goal: np.ndarray) -> bool:
        from planners.problem import PlanningProblem

        base = self.env.unwrapped
        problem = PlanningProblem(
            start=pose,
            goal=goal,
            obstacles=base.scene.obstacle_polygons(),
            vehicle=base.config.vehicle,
            bounds=base.scene.bounds,
        )
        t0 = time.perf_counter()
        for planner in self._planners:
            plan = planner.plan(problem)
            if plan.success:
                break
        self.planning_time_s += time.perf_counter() - t0
        self.plans += 1
        if not plan.success or len(plan.poses) < 2:
            self.failed_plans += 1
            self._forget()
            return False
        self._poses = np.asarray(plan.poses, dtype=float)
        self._directions = np.asarray(plan.directions, dtype=int)
        self._index = 0
        self.planned_path = self._poses
        return True

    def _kept_plan(self, pose: np.ndarray):
        """The rest of the plan in hand from where the car is, with the car's lateral offset
        and heading error to it; None (plan again) without one or off it.

        The car is projected onto the current move only (up to its cusp), so progress is
        monotonic and a manoeuvre that passes the same place twice is not confused.
        """
        cfg = self.config
        if self._poses is None:
            return None
        poses, dirs, i0 = self._poses, self._directions, self._index
        change = np.nonzero(dirs[i0:] != dirs[i0])[0]
        end = i0 + (int(change[0]) if len(change) else len(dirs) - 1 - i0)
        window = poses[i0 : end + 1]
        d2 = np.sum((window[:, :2] - pose[:2]) ** 2, axis=1)
        j = i0 + int(np.argmin(d2))
        ref = poses[j]
        c, s = math.cos(ref[2]), math.sin(ref[2])
        lateral = -s * (pose[0] - ref[0]) + c * (pose[1] - ref[1])
        heading = math.remainder(pose[2] - ref[2], 2 * math.pi)
        if abs(lateral) > cfg.keep_lateral_m or abs(heading) > math.radians(cfg.keep_heading_deg):
            return None
        # At the cusp (j == end) the rest starts with the next move: first_move skips the
        # stub of this one.
        self._index = j
        return poses[j:], dirs[j:], lateral, heading

    def _dock(self, pose, goal, speed: float, steer: float) -> np.ndarray | None:
        """The last metres along the goal's axis, or None outside the docking region.

        Near the goal Hybrid A* answers each step with another short manoeuvre (a different
        cusp, the other gear first), and a car that follows a new one every step dithers in
        place. In line with the slot the car instead drives along the goal's axis, in the
        gear that closes the distance, and steers onto the axis: with the lateral offset
        ``y`` and heading error ``th`` in the goal's frame and ``d`` the gear, the curvature
        ``kappa = -d * a * th - b * y`` gives ``y'' = -a y' - b y`` along the path, a
        damped return to the axis in either gear (``a = 2 sqrt(b)``: critical).
        """
        cfg = self.config
        c, s = math.cos(goal[2]), math.sin(goal[2])
        dx, dy = pose[0] - goal[0], pose[1] - goal[1]
        along = -(c * dx + s * dy)  # goal ahead of the car along the goal's heading: > 0
        y = -s * dx + c * dy
        th = math.remainder(pose[2] - goal[2], 2 * math.pi)
        if (
            abs(along) > cfg.dock_length_m
            or abs(y) > cfg.dock_lateral_m
            or abs(th) > math.radians(cfg.dock_heading_deg)
        ):
            return None
        fine = abs(y) <= cfg.goal_position_m and abs(th) <= math.radians(cfg.goal_heading_deg)
        moving = abs(speed) > 0.03
        if fine or (not moving and abs(along) > cfg.shuffle_m):
            d = 1 if along > 0 else -1
            remaining = abs(along)  # close the distance and stop at the goal
        else:
            # Off the axis or the heading with no length left to mend it: shuffle along the
            # axis within +-shuffle_m of the goal, the steering law mending on every pass;
            # the gear is the one the car moves in (standing: towards the goal), so the
            # answer is a function of the state.
            if moving:
                d = 1 if speed > 0 else -1
            else:
                d = (1 if along > 0 else -1) if abs(along) > 0.02 else 1
            remaining = cfg.shuffle_m + d * along  # to the far end of the shuffle range
        target_steer = self._steer_onto(d, 0.0, y, th)
        gap = remaining - abs(speed) * cfg.stop_delay_s
        v = min(cfg.dock_speed, math.sqrt(2.0 * cfg.deceleration * max(gap, 0.0)))
        v = max(v, cfg.creep_speed) if remaining > cfg.stop_tolerance_m else 0.0
        return self._action(d * v, speed, target_steer, steer)

    def _approach(self, pose, speed: float, steer: float) -> np.ndarray | None:
        """From a search start: along the aisle towards the scene's nominal near start, or
        None once there (or off the aisle line, or reversing, or in a scene without one).

        Hybrid A* asked from far behind the slot plans whatever reaches it first, through
        the row if a gap allows, and the clone, which sees no goal before its LiDAR has
        detected the slot, could not tell one such plan from another. Along the aisle the
        answer depends on the state alone: the car keeps to the aisle line of the near
        start and slows to a stop at it; ``approach_margin_m`` short of it the planner
        takes over, from the states a near start begins in.
        """
        cfg = self.config
        near = self.env.unwrapped.scene.near_start
        if near is None or speed < -GEAR_CHANGE_SPEED:
            return None
        c, s = math.cos(near[2]), math.sin(near[2])
        dx, dy = pose[0] - near[0], pose[1] - near[1]
        along = c * dx + s * dy  # < 0: short of the near start
        lateral = -s * dx + c * dy
        heading = math.remainder(pose[2] - near[2], 2 * math.pi)
        if (
            along >= -cfg.approach_margin_m
            or abs(lateral) > cfg.approach_lateral_m
            or abs(heading) > math.radians(cfg.approach_heading_deg)
        ):
            return None
        target_steer = self._steer_onto(1, 0.0, lateral, heading, cfg.approach_settle_m)
        gap = -along - abs(speed) * cfg.stop_delay_s
        v = min(cfg.forward_speed, math.sqrt(2.0 * cfg.deceleration * max(gap, 0.0)))
        return self._action(max(v, cfg.creep_speed), speed, target_steer, steer)

    def _steer_onto(
        self, gear: int, kappa: float, lateral: float, heading: float, settle_m: float = 0.0
    ) -> float:
        """Road-wheel angle [rad] for the curvature ``kappa`` (tan(steer) / L) of a line,
        plus the return onto it from ``lateral`` [m] and ``heading`` [rad] off it
        (the law of :meth:`_dock`, length scale ``settle_m``; 0: ``dock_settle_m``),
        clipped to the car's curvature."""
        car = self.env.unwrapped.config.vehicle
        b = 1.0 / (settle_m or self.config.dock_settle_m) ** 2
        k = kappa - gear * 2.0 * math.sqrt(b) * heading - b * lateral
        k = max(-car.max_curvature, min(car.max_curvature, k))
        return math.atan(car.wheelbase * k)

    def _action(self, v_target: float, speed: float, steer: float, steer_now: float) -> np.ndarray:
        """The env action for ``v_target`` [m/s] and the road-wheel angle ``steer`` [rad],
        the car at ``speed`` with its wheels at ``steer_now``."""
        car = self.env.unwrapped.config.vehicle
        self.desired_speed = float(v_target)
        acc = self.config.speed_gain * (v_target - speed)
        # The env scales braking (against the motion) by the deceleration limit.
        scale = car.max_deceleration if acc * speed < 0.0 else car.max_acceleration
        a = float(np.clip(acc / scale, -1.0, 1.0))
        step = self.config.steer_step_rad
        if step > 0.0:
            # Ask for the wheels a bounded step from where they are: the actuator turns at
            # max_steer_rate whatever the target, so the car drives nearly the same, and
            # the label is continuous in the observed angle (a clone regresses it well).
            steer = steer_now + max(-step, min(step, steer - steer_now))
        s = float(np.clip(steer / car.max_steer, -1.0, 1.0))
        return np.array([a, s], dtype=np.float32)
