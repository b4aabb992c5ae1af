"""Closed-loop simulation of the tracker and the fuzzy pedals on the car's own dynamics.

For tests and ``benchmarks/tracking.py``: a :class:`PathTracker` and a
:class:`FuzzySpeedController` drive the plant of :mod:`autopark_env.dynamics`
(:class:`SteeringActuator`, :class:`PedalPowertrain`, :func:`integrate_rear_axle`), the
simulation at ``sim_dt`` and the controllers at ``control_dt``, with optional steering and
pedal lag and measurement noise. No gymnasium, no scene: only the car and its path.

Also small path builders (straight lines, arcs, joined pieces) giving ``(poses (N, 3),
directions (N,))`` in the planners' format.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autopark_env.config_utils import check_range
from autopark_env.dynamics import PedalPowertrain, SteeringActuator, integrate_rear_axle
from autopark_env.geometry import as_pose, wrap_angle
from autopark_env.vehicle_params import VehicleParams
from controllers.fuzzy import FuzzySpeedController
from controllers.tracking import PathTracker, TrackerConfig

__all__ = [
    "SimulationConfig",
    "TrackingRun",
    "simulate_tracking",
    "distance_to_path",
    "line_path",
    "arc_path",
    "join_paths",
    "random_path",
    "as_polyline_path",
]


@dataclass(frozen=True)
class SimulationConfig:
    """Plant and sensor settings of a closed-loop run (SI units)."""

    sim_dt: float = 0.05
    """Integration step of the plant [s] (20 Hz)."""
    control_dt: float = 0.1
    """Control period [s] (10 Hz); a whole number of ``sim_dt``."""
    steer_lag_s: float = 0.0
    """First-order lag of the steering actuator [s]."""
    pedal_lag_s: float = 0.0
    """First-order lag of the powertrain's acceleration [s]."""
    position_noise_std: float = 0.0
    """Localisation noise on x and y, per control step [m]."""
    heading_noise_std: float = 0.0
    """Localisation noise on yaw [rad]."""
    speed_noise_std: float = 0.0
    """Wheel-speed noise [m/s]."""
    max_time_s: float = 120.0
    """Give up after this much simulated time [s]."""

    def __post_init__(self) -> None:
        check_range("SimulationConfig.sim_dt", self.sim_dt, 0.0, 1.0, low_inclusive=False)
        check_range("SimulationConfig.control_dt", self.control_dt, 0.0, 1.0, low_inclusive=False)
        ratio = self.control_dt / self.sim_dt
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ValueError(
                f"SimulationConfig.control_dt ({self.control_dt}) must be a whole multiple of "
                f"sim_dt ({self.sim_dt})"
            )
        for name in (
            "steer_lag_s",
            "pedal_lag_s",
            "position_noise_std",
            "heading_noise_std",
            "speed_noise_std",
        ):
            check_range(f"SimulationConfig.{name}", getattr(self, name), 0.0)
        check_range("SimulationConfig.max_time_s", self.max_time_s, 0.0, low_inclusive=False)

    @classmethod
    def realistic(cls, **changes) -> SimulationConfig:
        """The imperfections the expert must cope with: steering lag 0.1 s (the vehicle's
        rate limit always applies), pedal lag 0.2 s, 3 cm / 0.5 deg localisation noise,
        1 cm/s wheel-speed noise."""
        values = dict(
            steer_lag_s=0.1,
            pedal_lag_s=0.2,
            position_noise_std=0.03,
            heading_noise_std=math.radians(0.5),
            speed_noise_std=0.01,
        )
        values.update(changes)
        return cls(**values)


@dataclass
class TrackingRun:
    """The record of one closed-loop run, one row per control step.

    ``t`` (T,) [s]; ``poses`` (T, 3) true rear-axle poses; ``speed`` (T,) true signed speed
    [m/s]; ``desired_speed`` (T,) [m/s]; ``steer`` (T,) actual road-wheel angle [rad];
    ``accelerator`` (T,), ``brake`` (T,) pedal units; ``gear`` (T,); ``segment`` (T,);
    ``cross_track_error`` (T,) true distance of the rear axle to the path [m].
    """

    t: np.ndarray
    poses: np.ndarray
    speed: np.ndarray
    desired_speed: np.ndarray
    steer: np.ndarray
    accelerator: np.ndarray
    brake: np.ndarray
    gear: np.ndarray
    segment: np.ndarray
    cross_track_error: np.ndarray
    done: bool
    goal: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def time_s(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0

    @property
    def max_cross_track_error(self) -> float:
        return float(np.max(self.cross_track_error)) if len(self.cross_track_error) else 0.0

    @property
    def final_position_error(self) -> float:
        """Distance of the final rear-axle position to the path's last pose [m]."""
        return float(np.hypot(*(self.poses[-1, :2] - self.goal[:2])))

    @property
    def final_heading_error(self) -> float:
        """Absolute final yaw error against the path's last pose [rad]."""
        return abs(float(wrap_angle(self.poses[-1, 2] - self.goal[2])))


def distance_to_path(points: np.ndarray, path_xy: np.ndarray) -> np.ndarray:
    """Distance [m] of each of ``points`` (M, 2) to the polyline ``path_xy`` (N >= 2, 2)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    a = np.asarray(path_xy, dtype=float)[:-1]
    ab = np.asarray(path_xy, dtype=float)[1:] - a
    len2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    out = np.empty(len(p))
    for start in range(0, len(p), 256):  # bound the (M, N) temporaries
        q = p[start : start + 256, None, :]
        t = np.clip(np.einsum("mnj,nj->mn", q - a[None], ab) / len2, 0.0, 1.0)
        proj = a[None] + t[..., None] * ab[None]
        out[start : start + 256] = np.sqrt(np.min(np.sum((q - proj) ** 2, axis=-1), axis=1))
    return out


def simulate_tracking(
    poses,
    directions,
    vehicle: VehicleParams,
    sim: SimulationConfig | None = None,
    tracker_config: TrackerConfig | None = None,
    rng: np.random.Generator | None = None,
    start_pose=None,
    speed_controller: FuzzySpeedController | None = None,
) -> TrackingRun:
    """Drive ``vehicle`` along ``poses`` (N, 3) / ``directions`` (N,) in closed loop.

    The car starts at rest at ``start_pose`` (default: the path's first pose) with straight
    wheels and the gear of the first segment. ``rng`` draws the measurement noise (needed
    when any noise is on). Runs until the tracker reports ``done`` or ``sim.max_time_s``.
    """
    sim = sim or SimulationConfig()
    poses = np.asarray(poses, dtype=float)
    directions = np.asarray(directions)
    noisy = sim.position_noise_std > 0 or sim.heading_noise_std > 0 or sim.speed_noise_std > 0
    if noisy and rng is None:
        raise ValueError("rng is required when SimulationConfig has measurement noise")
    tracker = PathTracker(vehicle, tracker_config)
    tracker.set_path(poses, directions)
    pedals = speed_controller or FuzzySpeedController()
    steering = SteeringActuator(vehicle.max_steer, vehicle.max_steer_rate, sim.steer_lag_s)
    powertrain = PedalPowertrain(
        vehicle.max_acceleration,
        vehicle.max_deceleration,
        vehicle.max_speed,
        vehicle.max_reverse_speed,
        sim.pedal_lag_s,
        gear=tracker.segments[0].direction,
    )
    x, y, yaw = as_pose(poses[0] if start_pose is None else start_pose, "start_pose")
    speed = 0.0
    n_sub = round(sim.control_dt / sim.sim_dt)
    n_steps = int(math.ceil(sim.max_time_s / sim.control_dt))
    rec = {
        k: [] for k in ("t", "poses", "speed", "desired", "steer", "acc", "brake", "gear", "seg")
    }
    last_measured = 0.0
    done = False
    for k in range(n_steps + 1):
        measured_pose = np.array([x, y, yaw])
        measured_speed = speed
        if noisy:
            measured_pose[:2] += (
                rng.normal(0.0, sim.position_noise_std, 2) if sim.position_noise_std > 0 else 0.0
            )
            if sim.heading_noise_std > 0:
                measured_pose[2] += rng.normal(0.0, sim.heading_noise_std)
            if sim.speed_noise_std > 0:
                measured_speed += rng.normal(0.0, sim.speed_noise_std)
        acceleration = (measured_speed - last_measured) / sim.control_dt if k > 0 else 0.0
        last_measured = measured_speed
        cmd = tracker.step(measured_pose, measured_speed, sim.control_dt)
        accel_pedal, brake_pedal = pedals.step(measured_speed, cmd.desired_speed, acceleration)
        rec["t"].append(k * sim.control_dt)
        rec["poses"].append((x, y, yaw))
        rec["speed"].append(speed)
        rec["desired"].append(cmd.desired_speed)
        rec["steer"].append(steering.angle)
        rec["acc"].append(accel_pedal)
        rec["brake"].append(brake_pedal)
        rec["gear"].append(powertrain.gear)
        rec["seg"].append(cmd.segment_index)
        if cmd.done:
            done = True
            break
        for _ in range(n_sub):
            delta = steering.step(cmd.steer, sim.sim_dt)
            new_speed = powertrain.step(speed, accel_pedal, brake_pedal, cmd.gear, sim.sim_dt)
            x, y, yaw = integrate_rear_axle(
                x, y, yaw, 0.5 * (speed + new_speed), delta, vehicle.wheelbase, sim.sim_dt
            )
            speed = new_speed
    traj = np.array(rec["poses"])
    traj[:, 2] = wrap_angle(traj[:, 2])
    return TrackingRun(
        t=np.array(rec["t"]),
        poses=traj,
        speed=np.array(rec["speed"]),
        desired_speed=np.array(rec["desired"]),
        steer=np.array(rec["steer"]),
        accelerator=np.array(rec["acc"]),
        brake=np.array(rec["brake"]),
        gear=np.array(rec["gear"]),
        segment=np.array(rec["seg"]),
        cross_track_error=distance_to_path(traj[:, :2], poses[:, :2]),
        done=done,
        goal=as_pose(poses[-1], "goal"),
    )


# --- path builders ------------------------------------------------------------------------


def line_path(start, length: float, direction: int = 1, step: float = 0.05):
    """A straight path of ``length`` [m] from ``start`` (3,), driven in ``direction`` (+-1).

    Returns ``(poses (N, 3), directions (N,))``; in reverse the car moves against its yaw.
    """
    x, y, yaw = as_pose(start, "start")
    check_range("length", length, 0.0, low_inclusive=False)
    n = max(2, int(math.ceil(length / step)) + 1)
    s = np.linspace(0.0, length, n) * direction
    poses = np.stack([x + s * math.cos(yaw), y + s * math.sin(yaw), np.full(n, yaw)], axis=1)
    return poses, np.full(n, int(direction))


def arc_path(start, radius: float, angle: float, direction: int = 1, step: float = 0.05):
    """A circular arc of the rear axle from ``start`` (3,).

    ``radius`` [m] > 0; ``angle`` [rad] is the signed change of yaw (positive: yaw grows);
    ``direction`` +-1. Returns ``(poses (N, 3), directions (N,))``.
    """
    x, y, yaw = as_pose(start, "start")
    check_range("radius", radius, 0.0, low_inclusive=False)
    length = abs(angle) * radius
    n = max(2, int(math.ceil(length / step)) + 1)
    dyaw = np.linspace(0.0, angle, n)
    # Travelling distance s = |dyaw| R in ``direction``; the centre lies on the side the car
    # turns toward in its travel frame: left if yaw grows while moving forward.
    turn_left = (angle > 0) == (direction > 0)
    side = 1.0 if turn_left else -1.0
    cx, cy = x - side * radius * math.sin(yaw), y + side * radius * math.cos(yaw)
    th = yaw + dyaw
    px = cx + side * radius * np.sin(th)
    py = cy - side * radius * np.cos(th)
    return np.stack([px, py, th], axis=1), np.full(n, int(direction))


def join_paths(*pieces):
    """Join ``(poses, directions)`` pieces end to start (the joint pose is kept once when
    the direction does not change, and repeated at a cusp)."""
    poses = [np.asarray(pieces[0][0], dtype=float)]
    dirs = [np.asarray(pieces[0][1])]
    for p, d in pieces[1:]:
        p = np.asarray(p, dtype=float)
        d = np.asarray(d)
        if d[0] == dirs[-1][-1]:
            p, d = p[1:], d[1:]
        poses.append(p)
        dirs.append(d)
    return np.concatenate(poses), np.concatenate(dirs)


def random_path(
    rng: np.random.Generator,
    vehicle: VehicleParams,
    n_pieces: int = 4,
    cusp_probability: float = 0.4,
    step: float = 0.05,
):
    """A parking-like test path: ``n_pieces`` straight or circular pieces joined tangentially.

    Straights 1-4 m; arcs of radius 1.05-2.5 ``min_turning_radius`` turning 20-90 deg either
    way; each new piece reverses the direction with ``cusp_probability``. Curvature jumps at
    every joint, as in the planners' line-arc paths. Starts at the origin heading +x.
    Returns ``(poses (N, 3), directions (N,))``.
    """
    if n_pieces < 1:
        raise ValueError(f"n_pieces must be >= 1, got {n_pieces}")
    check_range("cusp_probability", cusp_probability, 0.0, 1.0)
    direction = 1 if rng.random() < 0.5 else -1
    pose = np.zeros(3)
    pieces = []
    for i in range(n_pieces):
        if i > 0 and rng.random() < cusp_probability:
            direction = -direction
        if rng.random() < 0.4:
            piece = line_path(pose, float(rng.uniform(1.0, 4.0)), direction, step)
        else:
            radius = float(rng.uniform(1.05, 2.5)) * vehicle.min_turning_radius
            angle = math.radians(float(rng.uniform(20.0, 90.0))) * (1 if rng.random() < 0.5 else -1)
            piece = arc_path(pose, radius, angle, direction, step)
        pieces.append(piece)
        pose = piece[0][-1]
    return join_paths(*pieces)


def as_polyline_path(poses, directions, spacing: float = 0.5):
    """Resample a path as a polyline of nodes ``spacing`` [m] apart, densified back to 5 cm,
    the yaw along each stretch that of its chord (a tree planner's jagged output: the heading
    jumps at every node).

    Returns ``(poses (M, 3), directions (M,))``; cusps are kept as nodes.
    """
    poses = np.asarray(poses, dtype=float)
    directions = np.asarray(directions)
    ds = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(ds)])
    cusp = np.flatnonzero(np.diff(directions) != 0)
    keep = set(np.searchsorted(s, np.arange(0.0, s[-1], spacing)).tolist())
    keep |= set(cusp.tolist()) | set((cusp + 1).tolist()) | {len(poses) - 1}
    nodes = np.array(sorted(keep))
    out_p, out_d = [], []
    for a, b in zip(nodes[:-1], nodes[1:], strict=True):
        d = int(directions[b]) if directions[a] != directions[b] else int(directions[a])
        pa, pb = poses[a, :2], poses[b, :2]
        length = float(np.hypot(*(pb - pa)))
        if length < 1e-6:
            continue
        chord = math.atan2(pb[1] - pa[1], pb[0] - pa[0]) + (0.0 if d > 0 else math.pi)
        n = max(2, int(math.ceil(length / 0.05)) + 1)
        t = np.linspace(0.0, 1.0, n)[:-1]
        xy = pa[None] + t[:, None] * (pb - pa)[None]
        out_p.append(np.column_stack([xy, np.full(len(t), wrap_angle(chord))]))
        out_d.append(np.full(len(t), d))
    out_p.append(poses[-1:].copy())
    out_d.append(directions[-1:].copy())
    p, d = np.concatenate(out_p), np.concatenate(out_d)
    return p, d
