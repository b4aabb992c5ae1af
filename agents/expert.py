"""The paper's car as a policy: LiDAR -> slot -> start point -> plan -> track -> parked.

:class:`ExpertAgent` has Stable-Baselines3's ``predict`` shape and acts only on what the
car senses: the LiDAR scan in the observation (``expose_scan="observation"``), its own
localised (noisy) pose, its speed and steering angle. It never reads the true scene, the
observation's goal entries or ``info``. Its pedals go through the env's ``"pedals"`` action
mode, as the paper's car drives its brake and accelerator.

A state machine, as the paper's car (section 5):

``search``
    Drive along the aisle at ``search_speed``, keeping at least ``search_gap`` between the
    car's right flank and the parked row, and accumulate every scan in the world frame
    (:class:`agents.expert_map.LidarMap`). Every ``detect_every`` steps the map's rectangles
    go to :func:`autopark_env.perception.detect_slots` with the planners' minimum slot sizes
    (:mod:`planners.slot_geometry`), which also decides parallel / perpendicular from the
    parked cars' posture. A slot is measured (:func:`agents.expert_map.estimate_slot`) and
    taken once ``confirmations`` measurements in a row agree on its goal (within
    ``confirm_distance``), with a kerb line, a length of at least the minimum and the depth
    of a car. No slot and the row has ended: ``stopped``.
``approach``
    Drive to the paper's start point (E plus its run of one car length, eq 12-13 / 16-18, from
    :func:`planners.slot_geometry.parallel_parking_poses` /
    :func:`~planners.slot_geometry.perpendicular_parking_poses`) along a smooth lane change
    (quintic lateral offset), and stop there.
``plan``
    Measure the slot once more from everything seen (:func:`agents.expert_map.estimate_slot`:
    the kerb line, the neighbours' facing edges, the bay lines) and plan from the car's pose
    to the goal: the improved RRT (default) or Hybrid A*, with the map's rectangles slightly
    inflated and the kerb as obstacles. No path: move ``nudge_distance`` and plan again, up to
    ``plan_attempts`` times.
``park``
    Track the plan (:class:`controllers.PathTracker` for the steering, the paper's fuzzy
    pedals :class:`controllers.FuzzySpeedController` for the speed). Further from the path
    than ``max_deviation``: stop and plan again from where the car is.
``parked`` / ``stopped``
    Hold the brake. Parked with an error (to its own goal estimate) above ``final_position``
    or ``final_heading_deg``: plan a correction, up to ``corrections`` times.

Nothing inside an episode raises: an exception is caught, written to :attr:`last_error`,
and the car brakes (phase ``failed``).

The goal is the env's: the rear-axle pose of the car body centred in the slot (parallel:
heading along the row; perpendicular: reversed in, heading row + pi / 2), estimated from the
detections. The car's pose is the localisation fused with odometry (:class:`PoseFilter`).
"""

from __future__ import annotations

import math
import time
import traceback
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from agents.expert_map import LidarMap, MapConfig, RowFrame, SlotEstimate, estimate_slot
from autopark_env.config import EnvConfig
from autopark_env.config_utils import check_choice, check_range
from autopark_env.dynamics import BRAKE_MAX, integrate_rear_axle
from autopark_env.geometry import rectangle_polygon, wrap_angle
from autopark_env.vehicle_params import VehicleParams

__all__ = ["ExpertConfig", "ExpertAgent", "PoseFilter", "PLANNERS", "PHASES"]

PLANNERS = ("improved_rrt", "hybrid_astar")
PHASES = ("search", "approach", "plan", "park", "nudge", "parked", "stopped", "failed")


@dataclass(frozen=True)
class ExpertConfig:
    """Tuning of :class:`ExpertAgent` (SI units)."""

    search_speed: float = 1.2
    """Speed along the aisle while looking for a slot [m/s]."""
    search_gap: float = 0.8
    """Least lateral gap between the car's right flank and the parked row while searching [m]."""
    detect_every: int = 3
    """Steps between two slot detections on the map while searching."""
    confirmations: int = 3
    """Consecutive agreeing measurements of a slot before it is taken."""
    confirm_distance: float = 0.1
    """Two measurements of a slot whose goals lie within this distance [m] agree."""
    end_of_row: float = 5.0
    """Stop searching when the front bumper is this far past the last object of the row [m]."""
    safety: float = 0.2
    """Safety distance l_s of the slot geometry (paper eq 1-18) [m]."""
    start_lateral_extra: float = 0.3
    """Extra lateral offset of the start point away from the row, over the paper's [m]
    (the paper's E leaves only l_s to the parked cars beside it)."""
    start_lateral_window: float = 0.6
    """The start point may lie up to this much further out [m], where the car already is."""
    obstacle_inflation: float = 0.05
    """Growth of every detected rectangle on each side before planning [m]."""
    plan_half_length: float = 12.0
    """The planners' area reaches this far along the row either side of the slot [m]."""
    default_aisle: float = 8.0
    """Aisle width assumed where nothing is seen across it [m]."""
    planner_margin: float = 0.05
    """Clearance the planners keep around the car's body, on top of the inflation [m]."""
    kerb_depth: float = 0.5
    """Depth of the kerb obstacle behind its face line [m]."""
    planner_time_s: float = 3.0
    """Time cap of one planner call [s]."""
    one_move_time_s: float = 0.5
    """Time cap of the first, forward-only drive-out draw of the improved RRT [s]."""
    plan_attempts: int = 4
    """Planner calls for one parking manoeuvre before giving up."""
    nudge_distance: float = 0.8
    """How far the car moves before planning again when no path was found [m]."""
    max_deviation: float = 0.35
    """Further than this from the path [m], the car stops and plans again."""
    plan_while_moving: bool = False
    """Plan again from where the car is without stopping first, and set off on the new path
    without waiting for the wheels. Off for driving (plan standing, as the paper's car
    does); on for DAgger's labeller (:mod:`agents.dagger`), which shadows a clone that does
    not stop when the expert would: a standing planner answers "full brake" at every step
    the clone rolls on, and those labels taught the clones to brake mid-manoeuvre."""
    final_position: float = 0.10
    """Parked further than this from its goal estimate [m], the car corrects."""
    final_heading_deg: float = 2.0
    """Parked with a heading error above this [deg], the car corrects."""
    corrections: int = 2
    """Correction manoeuvres allowed after the first parking."""
    pose_gain: float = 0.15
    """Weight of one localisation fix against odometry in :class:`PoseFilter` (with noise)."""
    max_search_time_s: float = 80.0
    """Give up searching after this much simulated time [s]."""
    min_last_move: float = 0.4
    """A plan whose last move (after its last cusp) is shorter than this [m] is drawn
    again (improved RRT), up to ``redraws`` times."""
    cusp_clearance: float = 0.3
    """A plan that stops to change gear closer than this to the goal [m] (and within 5 deg)
    is drawn again: the env would take that stop for parked."""
    redraws: int = 4
    """Extra planner draws for a failed plan or one with a too short last move."""
    tracking_method: str = "rear_wheel_feedback"
    """Steering law of the path tracker (see :mod:`controllers.tracking`; rear-wheel feedback
    ended parked 0.7 deg off against pure pursuit's 2.2 deg, median of 6 near-start parallel
    episodes, ``benchmarks/expert.py``)."""
    lookahead_min: float = 0.9
    """Pure pursuit: look-ahead distance at standstill [m]."""
    approach_speed: float = 0.2
    """Crawl speed of the tracker toward a cusp or the end of the path [m/s]."""
    stop_delay_s: float = 0.12
    """Latency from the decision to stop to full braking, for the tracker's stopping
    distance [s] (half a control period plus the pedal lag's effective delay)."""
    stop_deceleration: float = 2.5
    """Deceleration of the full brake in the tracker's stopping distance [m/s^2]."""

    def __post_init__(self) -> None:
        positive = (
            "plan_half_length",
            "one_move_time_s",
            "cusp_clearance",
            "default_aisle",
            "lookahead_min",
            "search_speed",
            "confirm_distance",
            "end_of_row",
            "planner_time_s",
            "nudge_distance",
            "max_deviation",
            "final_position",
            "final_heading_deg",
            "kerb_depth",
            "max_search_time_s",
        )
        for name in positive:
            check_range(f"ExpertConfig.{name}", getattr(self, name), 0.0, low_inclusive=False)
        for name in (
            "search_gap",
            "safety",
            "start_lateral_extra",
            "start_lateral_window",
            "obstacle_inflation",
            "planner_margin",
        ):
            check_range(f"ExpertConfig.{name}", getattr(self, name), 0.0, 5.0)
        check_choice(
            "ExpertConfig.tracking_method",
            self.tracking_method,
            ("pure_pursuit", "rear_wheel_feedback"),
        )
        check_range("ExpertConfig.pose_gain", self.pose_gain, 0.0, 1.0, low_inclusive=False)
        for name in ("detect_every", "confirmations", "plan_attempts", "corrections", "redraws"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int)
                or value < (0 if name == "corrections" else 1)
            ):
                raise ValueError(f"ExpertConfig.{name} must be a positive integer, got {value!r}")

    @classmethod
    def from_dict(cls, values: dict | ExpertConfig | None) -> ExpertConfig:
        if values is None:
            return cls()
        if isinstance(values, ExpertConfig):
            return values
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown ExpertConfig key(s) {unknown}; known: {sorted(known)}")
        return cls(**values)


class PoseFilter:
    """Localisation fused with odometry: a constant-gain (complementary) filter.

    Each step predicts the rear-axle pose by integrating the measured speed and steering
    angle over the bicycle model (exact arcs), then moves the prediction ``gain`` of the way
    toward the localisation fix. With white fix noise of standard deviation sigma the
    estimate's noise is ``sigma * sqrt(gain / (2 - gain))`` (0.28 sigma at 0.15); gain 1
    passes the fix through (no noise to filter). The n-th fix gets at least weight 1 / n, so
    the first ones are averaged instead of trusting the first alone.
    """

    def __init__(self, wheelbase: float, gain: float, heading_gain: float) -> None:
        self.wheelbase = float(wheelbase)
        self.gain = float(gain)
        self.heading_gain = float(heading_gain)
        self.pose: np.ndarray | None = None
        self._speed = 0.0
        self._steer = 0.0
        self._n = 0

    def reset(self) -> None:
        self.pose = None
        self._n = 0

    def update(self, fix: np.ndarray, speed: float, steer: float, dt: float) -> np.ndarray:
        """Fuse one fix ``(x, y, yaw)``; ``speed`` [m/s] and ``steer`` [rad] measured now."""
        fix = np.asarray(fix, dtype=float)
        self._n += 1
        if self.pose is None:
            self.pose = fix.copy()
        else:
            # The car moved from the last step to this one at about the mean of the two
            # measured speeds and steering angles.
            v = 0.5 * (self._speed + speed)
            delta = 0.5 * (self._steer + steer)
            x, y, yaw = integrate_rear_axle(*self.pose, v, delta, self.wheelbase, dt)
            pred = np.array([x, y, yaw])
            # The first fixes are averaged (gain 1/n, a Kalman filter's start from no
            # prior) until the constant gain takes over.
            k = max(self.gain, 1.0 / self._n)
            kh = max(self.heading_gain, 1.0 / self._n)
            pred[:2] += k * (fix[:2] - pred[:2])
            pred[2] = wrap_angle(pred[2] + kh * wrap_angle(fix[2] - pred[2]))
            self.pose = pred
        self._speed, self._steer = float(speed), float(steer)
        return self.pose.copy()


def _last_move_length(plan) -> float:
    """Length [m] of a plan's last cusp-free move (the whole path without cusps)."""
    dirs = np.asarray(plan.directions)
    poses = np.asarray(plan.poses)
    if len(poses) < 2:
        return 0.0
    change = np.flatnonzero(np.diff(dirs) != 0)
    start = int(change[-1]) + 1 if len(change) else 0
    seg = poses[max(start - 1, 0) :, :2]
    return float(np.sum(np.hypot(*np.diff(seg, axis=0).T)))


def _cusp_near(plan, goal: np.ndarray, radius: float, heading: float = math.radians(5.0)) -> bool:
    """Whether the plan stops to change gear within ``radius`` [m] and ``heading`` of ``goal``."""
    dirs = np.asarray(plan.directions)
    poses = np.asarray(plan.poses)
    for i in np.flatnonzero(np.diff(dirs) != 0):
        for p in poses[i : i + 2]:
            if np.hypot(*(p[:2] - goal[:2])) < radius and abs(wrap_angle(p[2] - goal[2])) < heading:
                return True
    return False


def _with_tail(plan, tail: np.ndarray):
    """The plan followed by ``tail`` (M, 3), driven forward, as a new :class:`planners.Plan`."""
    from planners.problem import Plan

    poses = np.concatenate([plan.poses, tail[1:]], axis=0)
    directions = np.concatenate([plan.directions, np.ones(len(tail) - 1, dtype=int)])
    return Plan(
        success=True,
        poses=poses,
        directions=directions,
        planning_time_s=plan.planning_time_s,
        reason=plan.reason,
        stats=dict(plan.stats),
    )


def _quintic_lane_change(start: np.ndarray, target: np.ndarray, step: float = 0.05):
    """A forward or reverse path from ``start`` to ``target`` with a smooth lateral shift.

    Both poses are expressed in the target's frame (u along its heading): the lateral offset
    is a quintic in u with the start's offset and slope and zero slope and curvature at the
    target. Returns ``(poses (N, 3), directions (N,), max |curvature|)``, or None when the
    start is not roughly aligned with the target (more than 30 deg off) or too close along it.
    """
    tx, ty, tyaw = target
    c, s = math.cos(tyaw), math.sin(tyaw)
    dx, dy = start[0] - tx, start[1] - ty
    u0, v0 = c * dx + s * dy, -s * dx + c * dy
    dyaw = wrap_angle(start[2] - tyaw)
    if abs(dyaw) > math.radians(30.0) or abs(u0) < 0.3:
        return None
    direction = 1 if u0 < 0 else -1
    length = abs(u0)
    m0 = math.tan(dyaw)  # dv/du at the start
    # v(t) on t in [0, 1] with u = u0 * (1 - t): dv/dt = -u0 dv/du.
    a0, a1, a2 = v0, -u0 * m0, 0.0
    # Boundary at t = 1: v = 0, dv/dt = 0, d2v/dt2 = 0.
    mat = np.array([[1, 1, 1], [3, 4, 5], [6, 12, 20]], dtype=float)
    rhs = np.array([-(a0 + a1 + a2), -(a1 + 2 * a2), -2 * a2])
    a3, a4, a5 = np.linalg.solve(mat, rhs)
    n = max(2, int(math.ceil(length / step)) + 1)
    t = np.linspace(0.0, 1.0, n)
    v = a0 + a1 * t + a2 * t**2 + a3 * t**3 + a4 * t**4 + a5 * t**5
    dv = a1 + 2 * a2 * t + 3 * a3 * t**2 + 4 * a4 * t**3 + 5 * a5 * t**4
    d2v = 2 * a2 + 6 * a3 * t + 12 * a4 * t**2 + 20 * a5 * t**3
    u = u0 * (1.0 - t)
    du = -u0
    slope = dv / du  # dv/du
    curv = (d2v / du**2) / (1.0 + slope**2) ** 1.5
    yaw_local = np.arctan(slope)
    xs = tx + c * u - s * v
    ys = ty + s * u + c * v
    poses = np.column_stack([xs, ys, wrap_angle(tyaw + yaw_local)])
    poses[0] = start
    poses[-1] = target
    return poses, np.full(n, direction, dtype=int), float(np.max(np.abs(curv)))


class ExpertAgent:
    """The paper's automatic parking system as a policy (see the module docstring).

    Parameters
    ----------
    env_config : dict or EnvConfig or None
        The env's configuration (the evaluation's): the expert reads the vehicle, the
        LiDAR mounting, the policy frequency, the localisation noise level and the
        observation layout from it. :attr:`env_overrides` are applied on top.
    planner : {"improved_rrt", "hybrid_astar"}
        The parking planner.
    seed : int
        Seeds the planner (the RRT is random).
    vehicle : VehicleParams or None
        Overrides the env config's vehicle.
    config : ExpertConfig or dict or None
        Tuning.

    Attributes read by the evaluation: :attr:`env_overrides`, :attr:`planned_path`,
    :attr:`planning_time_s`, :attr:`parking_started_time_s`, :attr:`desired_speed`; and for
    diagnosis :attr:`phase`, :attr:`last_error`, :attr:`events`, :attr:`estimate`.
    """

    env_overrides = {"perception": "lidar", "expose_scan": "observation", "action_mode": "pedals"}
    """What the expert needs from the env: LiDAR scans in the observation, the pedals."""

    def __init__(
        self,
        env_config: dict | EnvConfig | None = None,
        planner: str = "improved_rrt",
        seed: int = 0,
        vehicle: VehicleParams | None = None,
        config: ExpertConfig | dict | None = None,
    ) -> None:
        check_choice("planner", planner, PLANNERS)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise ValueError(f"seed must be an integer, got {seed!r}")
        if isinstance(env_config, EnvConfig):
            base = env_config
        else:
            base = EnvConfig.from_dict(dict(env_config or {}))
        env_cfg = base.with_(**self.env_overrides)
        if vehicle is not None:
            if not isinstance(vehicle, VehicleParams):
                raise ValueError(f"vehicle must be a VehicleParams, got {type(vehicle).__name__}")
            env_cfg = env_cfg.with_(vehicle=vehicle)
        self.env_config = env_cfg
        self.vehicle = env_cfg.vehicle
        self.planner_name = planner
        self.seed = int(seed)
        self.config = ExpertConfig.from_dict(config)

        from autopark_env.lidar import LidarConfig
        from autopark_env.observation import ObservationLayout

        self.lidar_config = LidarConfig(**env_cfg.lidar)
        lc = self.lidar_config
        self.layout = ObservationLayout(env_cfg, lc.n_beams * lc.n_azimuth)
        self.dt = env_cfg.policy_dt
        noisy = env_cfg.localization_noise_m > 0
        noisy_heading = env_cfg.localization_noise_deg > 0
        self._pose_filter = PoseFilter(
            self.vehicle.wheelbase,
            self.config.pose_gain if noisy else 1.0,
            self.config.pose_gain if noisy_heading else 1.0,
        )
        from planners.slot_geometry import min_parallel_slot, min_perpendicular_slot

        self.min_slot_length = {
            "parallel": min_parallel_slot(self.vehicle, self.config.safety).length,
            "perpendicular": min_perpendicular_slot(self.vehicle, self.config.safety).length,
        }
        self.reset(self.seed)

    # ------------------------------------------------------------------ protocol
    def reset(self, seed: int | None = None) -> None:
        """Forget the episode (called after every ``env.reset``)."""
        if seed is not None:
            self._episode_seed = int(seed)
        else:
            self._episode_seed = getattr(self, "_episode_seed", self.seed)
        self.phase = "search"
        self.map = LidarMap(MapConfig())
        self._pose_filter.reset()
        self.pose: np.ndarray | None = None
        self.time_s = 0.0
        self.steps = 0
        self.planned_path: np.ndarray | None = None
        self.planning_time_s = 0.0
        self.parking_started_time_s: float | None = None
        self.desired_speed: float | None = None
        self.last_error: str | None = None
        self.events: list[tuple[float, str]] = []
        self.estimate: SlotEstimate | None = None
        self._row: RowFrame | None = None
        self._search_line: tuple[float, float, float] | None = None  # x, y, yaw of the line
        self._search_v: float | None = None
        self._candidate: SlotEstimate | None = None
        self._candidate_count = 0
        self._last_sensor: np.ndarray | None = None
        self._speed_prev = 0.0
        self._tracker = None
        self._pedals = None
        self._path_kind = None
        self._attempts = 0
        self._corrections = 0
        self._nudge_target = None
        self._started = False
        self._hold_gear = 1
        self._row_end_u: float | None = None
        self._obstacles: list[np.ndarray] | None = None
        self._search_locked = False

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """One action ``[accelerator, brake, gear, steering fraction]`` (float32, shape (4,))."""
        if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
            if self._started:
                self.reset(None)
        self._started = True
        try:
            action = self._step(observation)
        except Exception as exc:  # noqa: BLE001  (never raise inside an episode)
            self.last_error = f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"
            self._event(f"error: {type(exc).__name__}: {exc}")
            self.phase = "failed"
            self.desired_speed = 0.0
            action = self._brake()
        return action, state

    # ------------------------------------------------------------------ helpers
    def _event(self, text: str) -> None:
        self.events.append((round(self.time_s, 2), text))

    def _brake(self) -> np.ndarray:
        return np.array([0.0, BRAKE_MAX, float(self._hold_gear), 0.0], dtype=np.float32)

    def _pedal_action(
        self, speed: float, desired: float, gear: int, steer: float, acceleration: float
    ) -> np.ndarray:
        if self._pedals is None:
            from controllers import FuzzySpeedController

            self._pedals = FuzzySpeedController()
        accel, brake = self._pedals.step(speed, desired, acceleration)
        if desired == 0.0 and abs(speed) < 0.05:
            accel, brake = 0.0, BRAKE_MAX  # standing: hold it
        self._hold_gear = int(gear)
        frac = max(-1.0, min(1.0, steer / self.vehicle.max_steer))
        return np.array([accel, brake, float(gear), frac], dtype=np.float32)

    # ------------------------------------------------------------------ the step
    def _step(self, observation: Any) -> np.ndarray:
        dec = self.layout.decode(observation)
        dt = self.dt
        if self.steps > 0:
            self.time_s += dt
        self.steps += 1
        pose = self._pose_filter.update(dec.ego_pose, dec.speed, dec.steer, dt)
        self.pose = pose
        self._speed = dec.speed
        self._accel = (dec.speed - self._speed_prev) / dt if self.steps > 1 else 0.0
        self._speed_prev = dec.speed
        self._steer = dec.steer
        if self.phase in ("search", "approach", "plan", "nudge"):
            self._ingest(dec, pose)
        handler = {
            "search": self._search,
            "approach": self._follow,
            "park": self._follow,
            "nudge": self._follow,
            "plan": self._plan,
            "parked": self._parked,
            "stopped": self._hold,
            "failed": self._hold,
        }[self.phase]
        return handler()

    def _ingest(self, dec, pose: np.ndarray) -> None:
        """Add the observation's scan to the map, once, through the filtered pose."""
        sp = dec.sensor_pose
        if sp is None or len(dec.lidar_points) == 0:
            return
        if self._last_sensor is not None and np.allclose(sp, self._last_sensor, atol=1e-9):
            return  # the same scan as last step (LiDAR slower than the policy)
        self._last_sensor = np.array(sp)
        lc = self.lidar_config
        mount_yaw = math.radians(lc.mount_yaw_deg)
        # Was the scan taken at this step's pose? Then re-anchor it on the filtered pose.
        ox, oy, oyaw = dec.ego_pose
        c, s = math.cos(oyaw), math.sin(oyaw)
        expect = (ox + c * lc.mount_x - s * lc.mount_y, oy + s * lc.mount_x + c * lc.mount_y)
        if math.hypot(sp[0] - expect[0], sp[1] - expect[1]) < 1e-3:
            x, y, yaw = pose
            c, s = math.cos(yaw), math.sin(yaw)
            sp = (
                x + c * lc.mount_x - s * lc.mount_y,
                y + s * lc.mount_x + c * lc.mount_y,
                sp[2],
                wrap_angle(yaw + mount_yaw),
            )
        self.map.add_scan(dec.lidar_points, sp)

    def _hold(self) -> np.ndarray:
        self.desired_speed = 0.0
        return self._brake()

    # ------------------------------------------------------------------ search
    def _row_frame(self) -> RowFrame:
        """The row's frame as far as seen: the kerb line, else the first pose's heading."""
        from agents.expert_map import fit_kerb_line

        if self._row is None or self.steps % 10 == 0:
            yaw_hint = self._search_line[2]
            pts, counts = self.map.kerb_points()
            if len(pts):
                # Only kerb cells on the right of the search line.
                line = RowFrame(*self._search_line)
                v = line.to_row(pts)[:, 1]
                keep = (v < -0.5) & (v > -12.0)
                pts, counts = pts[keep], counts[keep]
            line_fit = fit_kerb_line(pts, yaw_hint, counts, rng=np.random.default_rng(self.steps))
            if line_fit is not None and abs(wrap_angle(line_fit[2] - yaw_hint)) < math.radians(
                15.0
            ):
                # Origin: the foot of the first pose on the kerb line, so that row
                # coordinates keep their meaning from one fit to the next.
                fitted = RowFrame(*line_fit)
                u0 = fitted.to_row(np.array(self._search_line[:2]))[0]
                x0, y0 = fitted.to_world(np.array([u0, 0.0]))
                self._row = RowFrame(float(x0), float(y0), fitted.yaw)
        return self._row if self._row is not None else RowFrame(*self._search_line)

    def _search(self) -> np.ndarray:
        cfg = self.config
        pose = self.pose
        if self._search_line is None:
            self._search_line = (float(pose[0]), float(pose[1]), float(pose[2]))
        row = self._row_frame()
        ego_uv = row.to_row(pose[None, :2])[0]
        if self._search_v is None or (self._row is not None and not self._search_locked):
            self._search_v = float(ego_uv[1])
            self._search_locked = self._row is not None
        # Keep the gap to the parked row on the right (its aisle-side envelope).
        rects = self.map.rectangles() if self.steps % cfg.detect_every == 0 else None
        if rects is not None and len(rects):
            corners = row.to_row(np.array([rectangle_polygon(*r) for r in rects]))
            u, v = corners[..., 0], corners[..., 1]
            near = (u.max(axis=1) > ego_uv[0] - 10) & (u.min(axis=1) < ego_uv[0] + 15)
            right = near & (v.max(axis=1) < ego_uv[1] - 0.3) & (v.min(axis=1) > ego_uv[1] - 12.0)
            if np.any(right):
                envelope = float(v[right].max())
                need = envelope + cfg.search_gap + self.vehicle.width / 2
                self._search_v = max(self._search_v, need)
                end = float(u[right].max())
                self._row_end_u = end if self._row_end_u is None else max(self._row_end_u, end)
            self._detect(rects)
            if self.phase != "search":
                return self._hold_or_follow()
        # End of the row, or searching too long: stop.
        front_u = ego_uv[0] + self.vehicle.wheelbase + self.vehicle.front_overhang
        if (
            self._row is not None
            and self._row_end_u is not None
            and front_u > self._row_end_u + cfg.end_of_row
        ):
            # Past the row: stop; give up once standing with no slot in sight.
            if abs(self._speed) < 0.05 and self._candidate is None:
                self._event("end of the row, no slot")
                self.phase = "stopped"
            return self._hold()
        if self.time_s > cfg.max_search_time_s:
            self._event("search timed out")
            self.phase = "stopped"
            return self._hold()
        # Pure pursuit on the search line.
        lookahead = max(2.5, 1.5 * abs(self._speed))
        target = row.to_world(np.array([ego_uv[0] + lookahead, self._search_v]))
        dx, dy = target[0] - pose[0], target[1] - pose[1]
        c, s = math.cos(pose[2]), math.sin(pose[2])
        lat = -s * dx + c * dy
        steer = math.atan(2.0 * self.vehicle.wheelbase * lat / max(dx * dx + dy * dy, 1e-6))
        steer = max(-self.vehicle.max_steer, min(self.vehicle.max_steer, steer))
        self.desired_speed = cfg.search_speed
        return self._pedal_action(self._speed, cfg.search_speed, 1, steer, self._accel)

    def _hold_or_follow(self) -> np.ndarray:
        if self.phase in ("approach", "park", "nudge"):
            return self._follow()
        if self.phase == "plan":
            return self._plan()
        return self._hold()

    def _detect(self, rects: np.ndarray) -> None:
        """Look for a slot on the map; take it once its measurement has settled.

        A slot found by :func:`detect_slots` ahead of the car (or at most 8 m behind: a
        car starting beside it) is measured (:func:`estimate_slot`); it is taken when
        ``confirmations`` measurements in a row put the goal within ``confirm_distance``
        and 2 deg of each other, so that a slot first seen from afar, through a few
        returns, is not acted upon before the car has come close enough to see it well.
        """
        from autopark_env.perception import detect_slots

        cfg = self.config
        pose = self.pose
        slots = detect_slots(rects, pose, self.min_slot_length)
        row = self._row_frame()
        ego_u = row.to_row(pose[None, :2])[0, 0]
        ahead = [s for s in slots if row.to_row(np.array([s.x, s.y]))[0] > ego_u - 8.0]
        if not ahead:
            self._candidate, self._candidate_count = None, 0
            return
        slot = min(ahead, key=lambda s: row.to_row(np.array([s.x, s.y]))[0])
        try:
            estimate = estimate_slot(
                self.map, rects, slot, self.vehicle, rng=np.random.default_rng(self.steps)
            )
        except ValueError as exc:
            self._note_once(f"slot not measurable yet ({exc}); still looking")
            self._candidate, self._candidate_count = None, 0
            return
        problem = self._implausible(estimate)
        if problem:
            # Seen from afar a row shows only its cars' ends: keep driving and looking.
            self._note_once(f"slot {problem}; still looking")
            self._candidate, self._candidate_count = None, 0
            return
        last = self._candidate
        if (
            last is not None
            and last.slot.kind == estimate.slot.kind
            and math.hypot(*(estimate.goal[:2] - last.goal[:2])) < cfg.confirm_distance
            and abs(wrap_angle(estimate.goal[2] - last.goal[2])) < math.radians(2.0)
        ):
            self._candidate_count += 1
        else:
            self._candidate_count = 1
        self._candidate = estimate
        if self._candidate_count < cfg.confirmations:
            return
        self.estimate = estimate
        self._event(
            f"slot: {slot.kind}, {estimate.slot.length:.2f} x {estimate.slot.depth:.2f} m, "
            f"kerb {'seen' if estimate.kerb_seen else 'not seen'}"
        )
        self._start_approach()

    def _implausible(self, estimate: SlotEstimate) -> str:
        """Why a measured slot cannot be the real thing yet ('' when it can)."""
        v, slot = self.vehicle, estimate.slot
        if not estimate.kerb_seen:
            return "without a kerb line"
        if slot.length < self.min_slot_length[slot.kind]:
            return f"{slot.length:.2f} m long, under the minimum"
        need = v.length + 0.2 if slot.kind == "perpendicular" else v.width + 0.2
        if slot.depth < need:
            return f"{slot.depth:.2f} m deep, too shallow for the car"
        return ""

    def _note_once(self, text: str) -> None:
        if not self.events or self.events[-1][1] != text:
            self._event(text)

    # ------------------------------------------------------------------ approach
    def _parallel_park(self, estimate: SlotEstimate) -> tuple[np.ndarray, np.ndarray, bool]:
        """Start point, the paper's parking point S, and whether S may move onto the goal.

        The paper's S sits at the rear of the slot (eq 10), the env's goal at its centre.
        When the slot is long enough for the two-arc drive-out to start from the goal itself
        (its front edge at least the one-manoeuvre minimum ahead of the shifted S, with the
        planners' inflation and margin), S and the start point move forward onto the goal;
        otherwise the car parks at S and pulls forward to the goal.
        """
        from planners.slot_geometry import parallel_parking_poses

        slot = estimate.slot
        ux, uy = math.cos(slot.yaw), math.sin(slot.yaw)
        start, park = parallel_parking_poses(slot, self.vehicle, self.config.safety)
        shift = float((estimate.goal[0] - park[0]) * ux + (estimate.goal[1] - park[1]) * uy)
        grow = 2.0 * (self.config.obstacle_inflation + self.config.planner_margin)
        room = slot.length - self.min_slot_length["parallel"] - grow - 0.1
        if 0.0 < shift <= room:
            return start + np.array([shift * ux, shift * uy, 0.0]), estimate.goal.copy(), True
        return start, park, False

    def _start_pose(self, estimate: SlotEstimate) -> np.ndarray:
        """The paper's start point (E plus its run of L) for the estimated slot.

        Parallel: see :meth:`_parallel_park`. Perpendicular: S and the goal lie on the same
        line out of the bay, so the start point serves both.
        """
        from planners.slot_geometry import perpendicular_parking_poses

        slot = estimate.slot
        ux, uy = math.cos(slot.yaw), math.sin(slot.yaw)
        if slot.kind == "parallel":
            start, _, _ = self._parallel_park(estimate)
        else:
            start, _ = perpendicular_parking_poses(slot, self.vehicle, self.config.safety)
        extra = self.config.start_lateral_extra
        return np.array([start[0] - uy * extra, start[1] + ux * extra, wrap_angle(start[2])])

    def _planner_target(self, estimate: SlotEstimate) -> tuple[np.ndarray, np.ndarray | None]:
        """Where the planner aims, and the straight pull-forward (M, 3) from there to the goal.

        Parallel, slot too short for S to sit on the goal: the planner parks at S (the
        paper's one manoeuvre) and the car then pulls forward along the slot's centreline
        to the goal, a last move of at least ``min_last_move`` (a cusp near the goal would
        already count as parked, centimetres short). Otherwise the goal itself.
        """
        goal = estimate.goal
        if estimate.slot.kind != "parallel" or self._corrections > 0:
            return goal, None
        _, park, on_goal = self._parallel_park(estimate)
        length = float(np.hypot(*(goal[:2] - park[:2])))
        if on_goal or length < self.config.min_last_move:
            return goal, None
        n = int(math.ceil(length / 0.05)) + 1
        t = np.linspace(0.0, 1.0, n)[:, None]
        tail = park[None, :] + t * (goal - park)[None, :]
        tail[:, 2] = goal[2]
        return park, tail

    def _start_approach(self) -> None:
        start = self._start_pose(self.estimate)
        pose = self.pose
        # Where the car already drives a little further out than the start point, the
        # start point moves out to it (up to start_lateral_window): no lane change for it.
        yaw = self.estimate.slot.yaw
        nx, ny = -math.sin(yaw), math.cos(yaw)
        out = float((pose[0] - start[0]) * nx + (pose[1] - start[1]) * ny)
        out = min(max(out, 0.0), self.config.start_lateral_window)
        start = start + np.array([out * nx, out * ny, 0.0])
        self._approach_target = start
        if math.hypot(*(start[:2] - pose[:2])) < 0.3 and abs(wrap_angle(start[2] - pose[2])) < 0.05:
            self.phase = "plan"
            return
        path = _quintic_lane_change(pose, start)
        if path is not None and path[2] <= 0.6 * self.vehicle.max_curvature:
            poses, dirs, _ = path
        else:
            from planners.reeds_shepp import reeds_shepp_shortest

            rs = reeds_shepp_shortest(pose, start, 1.3 * self.vehicle.min_turning_radius)
            if rs is None:
                self.phase = "plan"
                return
            poses, dirs = rs.sample(pose, 0.05)
        if self._collides(poses):
            self._event("approach path blocked: planning from here")
            self.phase = "plan"
            return
        self._set_path(poses, dirs, "approach")
        self.phase = "approach"

    # ------------------------------------------------------------------ obstacles
    def _planning_obstacles(self, estimate: SlotEstimate) -> list[np.ndarray]:
        cfg = self.config
        rects = self.map.rectangles().copy()
        rects[:, 3:5] += 2.0 * cfg.obstacle_inflation
        polys = [rectangle_polygon(*r) for r in rects]
        if estimate.kerb_seen:
            row = estimate.row
            u0 = float(row.to_row(np.array([estimate.slot.x, estimate.slot.y]))[0])
            centre = row.to_world(np.array([u0, -cfg.kerb_depth / 2]))
            polys.append(rectangle_polygon(centre[0], centre[1], row.yaw, 80.0, cfg.kerb_depth))
        return polys

    def _planning_bounds(self, estimate: SlotEstimate) -> tuple[float, float, float, float]:
        """The part of the lot seen: ``plan_half_length`` along the row either side of the
        slot, from behind the kerb to the near face of whatever stands across the aisle.

        The planners get it as their bounds, so that no path leaves the aisle for space the
        LiDAR never saw (axis-aligned box around that row-frame rectangle).
        """
        cfg = self.config
        row = estimate.row
        u0 = float(row.to_row(np.array([estimate.slot.x, estimate.slot.y]))[0])
        top = estimate.slot.depth
        rects = self.map.rectangles()
        far = top + cfg.default_aisle
        if len(rects):
            corners = row.to_row(np.array([rectangle_polygon(*r) for r in rects]))
            u, v = corners[..., 0], corners[..., 1]
            across = (
                (u.max(axis=1) > u0 - cfg.plan_half_length)
                & (u.min(axis=1) < u0 + cfg.plan_half_length)
                & (v.min(axis=1) > top + 2.5)
            )
            if np.any(across):
                far = min(far, float(v.min(axis=1)[across].min()))
        h = cfg.plan_half_length
        box = row.to_world(
            np.array(
                [[u0 - h, -cfg.kerb_depth], [u0 + h, -cfg.kerb_depth], [u0 - h, far], [u0 + h, far]]
            )
        )
        return (
            float(box[:, 0].min()),
            float(box[:, 0].max()),
            float(box[:, 1].min()),
            float(box[:, 1].max()),
        )

    def _collides(self, poses: np.ndarray) -> bool:
        from planners.collision import CollisionChecker

        if self.estimate is None:
            return False
        obstacles = self._planning_obstacles(self.estimate)
        if not obstacles:
            return False
        checker = CollisionChecker(obstacles, self.vehicle)
        return bool(checker.path_collides(np.asarray(poses, dtype=float)))

    # ------------------------------------------------------------------ plan
    def _make_planner(self, attempt: int, one_move: bool = False, time_s: float | None = None):
        if self.planner_name == "hybrid_astar":
            from planners.hybrid_astar import HybridAStar

            return HybridAStar(
                time_limit_s=self.config.planner_time_s, margin=self.config.planner_margin
            )
        from planners.rrt import ImprovedRRT

        extra = {"reverse_probability": 0.0} if one_move else {}
        return ImprovedRRT(
            seed=self._episode_seed * 100 + self.seed * 10 + attempt,
            max_time_s=self.config.planner_time_s if time_s is None else time_s,
            margin=self.config.planner_margin,
            **extra,
        )

    def _draw_plan(self, problem, goal: np.ndarray, tail: np.ndarray | None):
        """One planner answer with the pull-forward ``tail`` appended; for the improved RRT
        the best of a few draws.

        The first draw grows the drive-out forward only (the paper's one-manoeuvre parking,
        with a short time cap); when it fails, or the path stops at a cusp within
        ``cusp_clearance`` of the goal (the env would count that stop as parked, short of
        the goal), further draws allow reversing, and the best plan is kept: no cusp near
        the goal first, then the longest last move.
        """
        cfg = self.config

        def finish(plan):
            return _with_tail(plan, tail) if plan.success and tail is not None else plan

        def good(plan):
            return plan.success and not _cusp_near(plan, goal, cfg.cusp_clearance)

        def score(plan):
            if not plan.success:
                return (0, 0.0)
            return (2 if good(plan) else 1, _last_move_length(plan))

        if self.planner_name != "improved_rrt":
            return finish(self._make_planner(self._attempts).plan(problem))
        first = self._make_planner(self._attempts, one_move=True, time_s=cfg.one_move_time_s)
        best = finish(first.plan(problem))
        draws = 0
        while not good(best) and draws < cfg.redraws:
            draws += 1
            other = finish(self._make_planner(self._attempts + 100 * draws).plan(problem))
            if score(other) > score(best):
                best = other
        return best

    def _plan(self) -> np.ndarray:
        from planners.problem import PlanningProblem

        cfg = self.config
        if abs(self._speed) > 0.05 and not cfg.plan_while_moving:
            return self._hold()  # plan standing
        if self.parking_started_time_s is None:
            self.parking_started_time_s = self.time_s
        # Measure the slot again with everything seen so far.
        rects = self.map.rectangles()
        if self.estimate is not None and self._corrections == 0 and self._attempts == 0:
            try:
                self.estimate = estimate_slot(
                    self.map,
                    rects,
                    self.estimate.slot,
                    self.vehicle,
                    rng=np.random.default_rng(self.steps),
                )
            except ValueError as exc:
                self._event(f"re-measuring the slot failed ({exc}); keeping the first estimate")
        goal = self.estimate.goal
        target, tail = self._planner_target(self.estimate)
        obstacles = self._planning_obstacles(self.estimate)
        problem = PlanningProblem(
            start=self.pose,
            goal=target,
            obstacles=obstacles,
            vehicle=self.vehicle,
            bounds=self._planning_bounds(self.estimate),
        )
        t0 = time.perf_counter()
        plan = self._draw_plan(problem, goal, tail)
        self.planning_time_s += time.perf_counter() - t0
        self._attempts += 1
        if plan.success and len(plan.poses) >= 2:
            self._event(
                f"planned {plan.path_length:.1f} m, {plan.gear_shifts} gear shifts "
                f"(last move {_last_move_length(plan):.2f} m) in {plan.planning_time_s:.2f} s"
            )
            self._set_path(plan.poses, plan.directions, "park")
            self.phase = "park"
            return self._follow()
        self._event(f"no path ({plan.reason})")
        if self._attempts >= cfg.plan_attempts:
            self.phase = "failed"
            self.last_error = f"no path after {self._attempts} attempts: {plan.reason}"
            return self._hold()
        self._start_nudge()
        return self._hold()

    def _start_nudge(self) -> None:
        """Move a little (forward, else backward) before planning again."""
        cfg = self.config
        pose = self.pose
        for direction in (1, -1):
            n = int(math.ceil(cfg.nudge_distance / 0.05)) + 1
            s = np.linspace(0.0, cfg.nudge_distance, n) * direction
            poses = np.column_stack(
                [
                    pose[0] + s * math.cos(pose[2]),
                    pose[1] + s * math.sin(pose[2]),
                    np.full(n, pose[2]),
                ]
            )
            if not self._collides(poses):
                self._set_path(poses, np.full(n, direction, dtype=int), "nudge")
                self.phase = "nudge"
                self._event(f"nudging {'forward' if direction > 0 else 'backward'}")
                return
        self.phase = "plan"

    # ------------------------------------------------------------------ follow
    def _set_path(self, poses: np.ndarray, directions: np.ndarray, kind: str) -> None:
        from controllers import PathTracker

        if self._tracker is None:
            from controllers.tracking import TrackerConfig

            cfg = self.config
            self._tracker = PathTracker(
                self.vehicle,
                TrackerConfig(
                    method=cfg.tracking_method,
                    # The expert hands over its own filtered pose (PoseFilter).
                    pose_filter_gain=1.0,
                    lookahead_min=cfg.lookahead_min,
                    approach_speed=cfg.approach_speed,
                    stop_delay_s=cfg.stop_delay_s,
                    stop_deceleration=cfg.stop_deceleration,
                ),
            )
        rolling = self.config.plan_while_moving and abs(self._speed) > 0.05
        self._tracker.set_path(
            poses, directions, initial_steer=self._steer, wait_for_steer=not rolling
        )
        self.planned_path = np.asarray(poses, dtype=float).copy()
        self._path_kind = kind

    def _follow(self) -> np.ndarray:
        cfg = self.config
        cmd = self._tracker.step(self.pose, self._speed, self.dt)
        if cmd.done:
            self.desired_speed = 0.0
            if self._path_kind == "approach":
                self._event("at the start point")
                self.phase = "plan"
                return self._hold()
            if self._path_kind == "nudge":
                self.phase = "plan"
                return self._hold()
            self._event("stopped at the end of the path")
            self.phase = "parked"
            return self._parked()
        if abs(cmd.cross_track_error) > cfg.max_deviation and not cmd.at_cusp:
            self._event(f"off the path by {cmd.cross_track_error:.2f} m: replanning")
            self.phase = "plan" if self._path_kind != "approach" else "plan"
            return self._hold()
        self.desired_speed = float(cmd.desired_speed)
        action = self._pedal_action(
            self._speed, cmd.desired_speed, cmd.gear, cmd.steer, self._accel
        )
        if cmd.desired_speed == 0.0 and abs(self._speed) > 0.0:
            # Stopping at a cusp or at the end: the full brake (Table 2's B), so that the car
            # stands where the tracker's stopping distance says, not a few cm further on.
            action[0], action[1] = 0.0, BRAKE_MAX
        return action

    def _parked(self) -> np.ndarray:
        cfg = self.config
        goal = self.estimate.goal
        err = math.hypot(*(self.pose[:2] - goal[:2]))
        herr = abs(wrap_angle(self.pose[2] - goal[2]))
        if (
            (err > cfg.final_position or herr > math.radians(cfg.final_heading_deg))
            and (self._corrections < cfg.corrections)
            and abs(self._speed) < 0.05
        ):
            self._corrections += 1
            self._attempts = 0
            self._event(f"parked {err:.3f} m / {math.degrees(herr):.1f} deg off: correcting")
            self.phase = "plan"
            return self._hold()
        return self._hold()
