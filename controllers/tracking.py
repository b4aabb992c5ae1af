"""Path tracking for a car-like robot, forwards and backwards, rear axle as the reference.

A path is a sequence of rear-axle poses ``(N, 3)`` with a driving direction per pose
(``+1`` forward, ``-1`` reverse). :class:`PathTracker` splits it at the cusps, follows one
segment at a time, stops at each cusp (desired speed 0 until the car stands, then the gear of
the next segment), and stops at the end of the path.

Lateral control works in the *travel frame*: in reverse, the car is a car driving forward
with heading ``yaw + pi`` and steering ``-steer`` (the rear axle's path curvature is
``tan(steer) / wheelbase`` in both directions, so the rear axle is the natural reference for
both). Two steering laws are available:

- ``"pure_pursuit"`` (Coulter 1992): aim at the path point a look-ahead distance ahead;
  the arc from the rear axle through it has curvature ``2 y / D^2`` (``y`` the target's
  lateral offset in the travel frame, ``D`` its distance), so ``steer = atan(2 L y / D^2)``.
  On a circle it has no steady-state error, and its look-ahead anticipates curvature changes,
  which a rate-limited, lagging steering needs.
- ``"rear_wheel_feedback"`` (Samson 1995; Paden et al. 2016, section V.B.2):
  ``tan(steer) / L = k cos(th) / (1 - k e) - k_th th - k_e e sin(th) / th`` with ``e`` the
  lateral and ``th`` the heading error in the travel frame, ``k`` the path curvature (read a
  short preview ahead to make up for the steering lag).

``benchmarks/tracking.py`` measures both on the same paths (``python benchmarks/tracking.py
--seed 0 --episodes 30``). Rear-wheel feedback is the
default. With the realistic lags and noise, on shortest Reeds-Shepp paths at the minimum
turning radius (what the planners hand over: full-lock arcs between cusps) its maximum
tracking error is a third of pure pursuit's (median 3.2 cm against 10.3 cm) and its final
heading error a fifth (0.8 deg against 4.6 deg): pure pursuit cuts the full-lock arcs, has no
steering authority left to come back, and aims at a point on the end tangent, leaving an
arc-ending path with degrees of yaw error. On gentler line-arc paths it is still about 25 %
better on the maximum error. Rear-wheel feedback's weakness,
a curvature read off a jagged planner polyline, is handled by averaging the curvature over
``curvature_window`` (1 m), which also makes it start a turn a little early, as the lagging,
rate-limited steering needs.

Speed: a per-segment profile limited by the cruise speed of the direction, the lateral
acceleration, the steering rate (``|d steer / ds| * v <= steer_rate_margin * max_steer_rate``:
at a jump from straight to full lock the car slows to about 0.3 m/s, so that the wheels turn
over a short stretch; it is the largest single lever on the tracking error), and acceleration /
deceleration limits toward a crawl ``approach_speed`` at the segment's end; the car is told to
stop (desired speed 0) once the remaining distance falls under its predicted stopping
distance ``v * stop_delay_s + v^2 / (2 stop_deceleration)``, and creeps again if it stopped
short of ``goal_tolerance``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopark_env.config_utils import check_choice, check_range
from autopark_env.geometry import wrap_angle
from autopark_env.vehicle_params import VehicleParams

__all__ = [
    "TrackerConfig",
    "TrackingCommand",
    "PathSegment",
    "PathTracker",
    "split_at_cusps",
    "TRACKING_METHODS",
]

TRACKING_METHODS = ("pure_pursuit", "rear_wheel_feedback")


@dataclass(frozen=True)
class TrackerConfig:
    """Tuning of :class:`PathTracker` (SI units)."""

    method: str = "rear_wheel_feedback"
    """Steering law: one of ``TRACKING_METHODS``."""
    forward_speed: float = 1.0
    """Cruise speed driving forward [m/s]."""
    reverse_speed: float = 0.8
    """Cruise speed in reverse [m/s] (a positive number)."""
    approach_speed: float = 0.2
    """Crawl speed at the start and toward the end of each segment [m/s]."""
    approach_distance: float = 0.4
    """The last stretch of each segment is driven at ``approach_speed`` [m]."""
    acceleration: float = 0.5
    """Acceleration limit of the speed profile [m/s^2]."""
    deceleration: float = 0.4
    """Deceleration limit of the speed profile [m/s^2]."""
    max_lateral_acceleration: float = 0.6
    """Lateral acceleration limit of the speed profile [m/s^2]."""
    curvature_window: float = 1.0
    """Path length over which the path's curvature is averaged [m] (a planner's polyline
    has its heading change in jumps at the nodes)."""
    steer_rate_margin: float = 0.4
    """Fraction of the vehicle's steering rate the profile may ask for (rest for corrections)."""
    steer_rate_window: float = 1.0
    """Path length over which the steering-rate limit averages the curvature change [m]."""
    lookahead_min: float = 0.9
    """Pure pursuit: look-ahead distance at standstill [m]."""
    lookahead_time: float = 0.4
    """Pure pursuit: look-ahead grows by this many seconds of travel [s]."""
    k_e: float = 0.6
    """Rear-wheel feedback: lateral-error gain [1/m^2]."""
    k_heading: float = 1.0
    """Rear-wheel feedback: heading-error gain [1/m]."""
    preview_time: float = 0.3
    """Rear-wheel feedback: curvature read this many seconds ahead (steering lag) [s]."""
    stop_delay_s: float = 0.15
    """Latency from 'stop' to full braking in the stopping-distance estimate [s]."""
    stop_deceleration: float = 0.9
    """Deceleration of the stopping brake in the stopping-distance estimate [m/s^2]."""
    steer_wait_tolerance: float = 0.03
    """At standstill before a segment, the wheels turn until the modelled steering angle is
    within this of the command [rad] (the steering is not measured) ..."""
    steer_settle_s: float = 0.0
    """... and then for this long more [s], for the real wheels behind the model (a lag
    of 0.1 s trails a turning wheel by 0.05 rad at 0.5 rad/s) ..."""
    steer_wait_max_s: float = 3.0
    """... but no longer than this in all [s]."""
    stop_speed: float = 0.02
    """Speed under which the car counts as standing [m/s] (below the gear interlock's 0.05)."""
    goal_tolerance: float = 0.03
    """Stopped short of a segment's end by more than this, the car creeps on [m]."""
    max_creeps: int = 5
    """How many times per segment the car may creep on after stopping short."""
    search_distance: float = 2.5
    """How far ahead of the last projection the tracker looks for the nearest point [m]."""
    pose_filter_gain: float = 0.15
    """Weight of a new pose measurement against the pose dead-reckoned from the measured speed
    and the modelled steering (a complementary filter: 1 uses the raw measurement). It keeps
    centimetre localisation noise out of the stop point and the steering."""

    def __post_init__(self) -> None:
        check_choice("TrackerConfig.method", self.method, TRACKING_METHODS)
        positive = (
            "forward_speed",
            "reverse_speed",
            "approach_speed",
            "acceleration",
            "deceleration",
            "max_lateral_acceleration",
            "steer_rate_window",
            "lookahead_min",
            "approach_distance",
            "stop_deceleration",
            "stop_speed",
            "goal_tolerance",
            "search_distance",
        )
        for name in positive:
            check_range(f"TrackerConfig.{name}", getattr(self, name), 0.0, low_inclusive=False)
        for name in (
            "curvature_window",
            "lookahead_time",
            "k_e",
            "k_heading",
            "preview_time",
            "stop_delay_s",
            "steer_wait_tolerance",
            "steer_settle_s",
            "steer_wait_max_s",
        ):
            check_range(f"TrackerConfig.{name}", getattr(self, name), 0.0)
        check_range(
            "TrackerConfig.pose_filter_gain", self.pose_filter_gain, 0.0, 1.0, low_inclusive=False
        )
        check_range(
            "TrackerConfig.steer_rate_margin", self.steer_rate_margin, 0.0, 1.0, low_inclusive=False
        )
        if self.approach_speed > min(self.forward_speed, self.reverse_speed):
            raise ValueError(
                "TrackerConfig.approach_speed must not exceed forward_speed and reverse_speed, "
                f"got {self.approach_speed}"
            )
        if (
            isinstance(self.max_creeps, bool)
            or not isinstance(self.max_creeps, int)
            or self.max_creeps < 0
        ):
            raise ValueError(
                f"TrackerConfig.max_creeps must be an int >= 0, got {self.max_creeps!r}"
            )


@dataclass(frozen=True)
class TrackingCommand:
    """What the tracker asks for at one control step."""

    steer: float
    """Road-wheel steering angle [rad] (positive left)."""
    desired_speed: float
    """Signed desired speed [m/s] (negative in reverse)."""
    gear: int
    """+1 drive, -1 reverse."""
    segment_index: int
    """Index of the segment being followed."""
    cross_track_error: float
    """Signed lateral offset of the rear axle from the path [m], positive left of the path."""
    heading_error: float
    """Car yaw minus path yaw at the projection [rad], wrapped."""
    at_cusp: bool
    """Stopping or standing at a cusp to change gear."""
    done: bool
    """Stopped at the end of the path."""
    remaining_distance: float = 0.0
    """Distance left to the end of the current segment [m] (negative: past it)."""


@dataclass
class PathSegment:
    """One cusp-free piece of a path, with its precomputed geometry and speed profile.

    ``poses`` (M, 3) [m, m, rad]; ``s`` (M,) arc length [m]; ``curvature`` (M,) d yaw / d s
    along the travel direction [1/m]; ``speed`` (M,) profile magnitude [m/s].
    """

    poses: np.ndarray
    direction: int
    s: np.ndarray
    curvature: np.ndarray
    speed: np.ndarray

    @property
    def length(self) -> float:
        return float(self.s[-1])


def split_at_cusps(poses: np.ndarray, directions: np.ndarray) -> list[tuple[np.ndarray, int]]:
    """Split a path into cusp-free pieces ``[(poses (M, 3), direction), ...]``.

    The cusp pose ends one piece and starts the next. Where the direction changes between
    poses ``i`` and ``i + 1``: if they coincide (a planner that repeats the cusp) the cut is
    between them; otherwise the step ``i -> i + 1`` goes to the piece whose direction its
    displacement along the heading matches.
    """
    poses = np.asarray(poses, dtype=float)
    directions = np.asarray(directions)
    pieces = []
    start = 0
    n = len(poses)
    i = 0
    while i < n - 1:
        if directions[i + 1] != directions[i]:
            step = poses[i + 1, :2] - poses[i, :2]
            if np.hypot(*step) < 1e-3:
                pieces.append((poses[start : i + 1], int(directions[i])))
                start = i + 1
            else:
                along = step[0] * math.cos(poses[i, 2]) + step[1] * math.sin(poses[i, 2])
                cusp = i if along * directions[i + 1] > 0 else i + 1
                pieces.append((poses[start : cusp + 1], int(directions[i])))
                start = cusp
        i += 1
    pieces.append((poses[start:], int(directions[-1])))
    return [(p, d) for p, d in pieces if len(p) >= 2]


def _moving_average(values: np.ndarray, s: np.ndarray, window: float) -> np.ndarray:
    """Average of ``values`` over ``s +- window / 2`` (``s`` increasing)."""
    if window <= 0 or len(values) < 3:
        return values.copy()
    csum = np.concatenate([[0.0], np.cumsum(values)])
    lo = np.searchsorted(s, s - window / 2.0, side="left")
    hi = np.searchsorted(s, s + window / 2.0, side="right")
    return (csum[hi] - csum[lo]) / np.maximum(hi - lo, 1)


class PathTracker:
    """Follow a rear-axle path with cusps: steering, signed desired speed and gear.

    >>> tracker = PathTracker(DEFAULT_CAR)
    >>> tracker.set_path(poses, directions)
    >>> command = tracker.step(pose, speed, dt=0.1)   # every control step
    """

    def __init__(self, vehicle: VehicleParams, config: TrackerConfig | None = None) -> None:
        if not isinstance(vehicle, VehicleParams):
            raise ValueError(f"vehicle must be a VehicleParams, got {type(vehicle).__name__}")
        if config is not None and not isinstance(config, TrackerConfig):
            raise ValueError(f"config must be a TrackerConfig, got {type(config).__name__}")
        self.vehicle = vehicle
        self.config = config or TrackerConfig()
        self.segments: list[PathSegment] = []
        self._reset_state()

    # --- path ---------------------------------------------------------------------------
    def set_path(
        self, poses, directions, initial_steer: float = 0.0, wait_for_steer: bool = True
    ) -> None:
        """Take a new path: ``poses`` (N >= 2, 3) rear-axle poses, ``directions`` (N,) +-1.

        ``initial_steer`` [rad] is the car's steering angle now: the tracker waits at the
        start until a rate-limited steering could have turned to the path's first command
        (``wait_for_steer=False``: it does not, for a path taken over by a moving car).
        """
        poses = np.asarray(poses, dtype=float)
        directions = np.asarray(directions)
        if poses.ndim != 2 or poses.shape[1] != 3 or len(poses) < 2:
            raise ValueError(f"poses must have shape (N >= 2, 3), got shape {poses.shape}")
        if not np.all(np.isfinite(poses)):
            raise ValueError("poses must be finite")
        if directions.shape != (len(poses),):
            raise ValueError(
                f"directions must have shape ({len(poses)},), got shape {directions.shape}"
            )
        if not np.all(np.isin(directions, (-1, 1))):
            raise ValueError("directions must be +1 (forward) or -1 (reverse)")
        pieces = split_at_cusps(poses, directions.astype(int))
        segments = [self._make_segment(p, d) for p, d in pieces]
        segments = [s for s in segments if s.length > 1e-3]
        if not segments:
            raise ValueError("path has zero length")
        self.segments = segments
        self._reset_state()
        self._steer_model = float(initial_steer)
        self._waiting_for_steer = bool(wait_for_steer)

    def _make_segment(self, poses: np.ndarray, direction: int) -> PathSegment:
        cfg, car = self.config, self.vehicle
        poses = poses.copy()
        poses[:, 2] = wrap_angle(poses[:, 2])
        ds = np.hypot(*np.diff(poses[:, :2], axis=0).T)
        keep = np.concatenate([[True], ds > 1e-6])  # drop repeated points
        poses = poses[keep]
        ds = np.hypot(*np.diff(poses[:, :2], axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(ds)])
        if len(poses) < 2:
            return PathSegment(poses, direction, s, np.zeros(len(poses)), np.zeros(len(poses)))
        # Heading change per metre travelled (the same sign convention in both directions:
        # tan(steer) = L * direction * curvature).
        dyaw = wrap_angle(np.diff(poses[:, 2]))
        k_edges = dyaw / np.maximum(ds, 1e-9)
        k_nodes = np.concatenate([[k_edges[0]], 0.5 * (k_edges[:-1] + k_edges[1:]), [k_edges[-1]]])
        curvature = _moving_average(k_nodes, s, cfg.curvature_window)
        curvature = np.clip(curvature, -car.max_curvature, car.max_curvature)

        cruise = cfg.forward_speed if direction > 0 else cfg.reverse_speed
        cruise = min(cruise, car.max_speed if direction > 0 else car.max_reverse_speed)
        v = np.full(len(s), cruise)
        with np.errstate(divide="ignore"):
            v = np.minimum(v, np.sqrt(cfg.max_lateral_acceleration / np.abs(curvature)))
        steer = np.arctan(car.wheelbase * curvature)
        # Steering angle change per metre, averaged over a window (a step in curvature asks
        # for an infinite rate; the look-ahead spreads it over about that length).
        smooth = _moving_average(steer, s, cfg.steer_rate_window)
        dsteer = np.abs(np.gradient(smooth, s)) if len(s) > 2 else np.zeros(len(s))
        with np.errstate(divide="ignore"):
            v = np.minimum(v, cfg.steer_rate_margin * car.max_steer_rate / dsteer)
        v = np.maximum(v, cfg.approach_speed)
        # Acceleration and deceleration limits, from and to the crawl speed.
        v[0] = min(v[0], cfg.approach_speed)
        v[s >= s[-1] - cfg.approach_distance] = cfg.approach_speed
        for i in range(len(v) - 2, -1, -1):
            v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2.0 * cfg.deceleration * ds[i]))
        for i in range(1, len(v)):
            v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2.0 * cfg.acceleration * ds[i - 1]))
        return PathSegment(poses, int(direction), s, curvature, v)

    def _reset_state(self) -> None:
        self.segment_index = 0
        self._progress = 0  # index of the path edge of the last projection
        self._stopping = False
        self._creeps = 0
        self._done = False
        self._hold_time = 0.0
        self._settled_time = 0.0
        self._steer_model = 0.0
        self._waiting_for_steer = False
        self._pose_estimate: np.ndarray | None = None

    @property
    def done(self) -> bool:
        return self._done

    # --- geometry -----------------------------------------------------------------------
    def _project(self, seg: PathSegment, xy: np.ndarray):
        """Nearest point of ``seg`` to ``xy`` searched from the last projection onwards.

        Returns ``(s, edge index, point (2,), path yaw)``.
        """
        pts = seg.poses[:, :2]
        n_edges = len(pts) - 1
        lo = max(0, self._progress - 1)
        hi = int(np.searchsorted(seg.s, seg.s[self._progress] + self.config.search_distance))
        hi = min(max(hi, lo + 1), n_edges)
        a = pts[lo:hi]
        b = pts[lo + 1 : hi + 1]
        ab = b - a
        len2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
        t = np.clip(np.einsum("ij,ij->i", xy - a, ab) / len2, 0.0, 1.0)
        proj = a + t[:, None] * ab
        d2 = np.einsum("ij,ij->i", proj - xy, proj - xy)
        j = int(np.argmin(d2))
        edge = lo + j
        self._progress = edge
        tj = float(t[j])
        s = float(seg.s[edge] + tj * (seg.s[edge + 1] - seg.s[edge]))
        y0, y1 = seg.poses[edge, 2], seg.poses[edge + 1, 2]
        yaw = float(wrap_angle(y0 + tj * wrap_angle(y1 - y0)))
        return s, edge, proj[j], yaw

    def _point_at(self, seg: PathSegment, s: float) -> np.ndarray:
        """Path point (2,) at arc length ``s``; beyond the end, on the end's tangent line."""
        if s <= seg.length:
            return np.array(
                [np.interp(s, seg.s, seg.poses[:, 0]), np.interp(s, seg.s, seg.poses[:, 1])]
            )
        end = seg.poses[-1]
        extra = (s - seg.length) * seg.direction
        return end[:2] + extra * np.array([math.cos(end[2]), math.sin(end[2])])

    # --- control ------------------------------------------------------------------------
    def _steer_command(
        self,
        seg: PathSegment,
        pose: np.ndarray,
        speed: float,
        s: float,
        lateral: float,
        heading_error: float,
    ) -> float:
        """Steering [rad] from the travel-frame errors (see the module docstring)."""
        cfg, car = self.config, self.vehicle
        d = seg.direction
        if cfg.method == "pure_pursuit":
            lookahead = cfg.lookahead_min + cfg.lookahead_time * abs(speed)
            target = self._point_at(seg, s + lookahead)
            dx, dy = target[0] - pose[0], target[1] - pose[1]
            c, sn = math.cos(pose[2]), math.sin(pose[2])
            ty = -sn * dx + c * dy  # lateral offset in the car frame
            dist2 = max(dx * dx + dy * dy, 1e-6)
            # 2 y / D^2 in the travel frame is d * (2 ty / D^2); steer = d * atan(L k_travel).
            return math.atan(2.0 * car.wheelbase * ty / dist2)
        # Rear-wheel feedback in the travel frame: e, th measured against the travel direction.
        e_t = d * lateral
        th = heading_error
        preview = s + cfg.preview_time * abs(speed)
        k = float(np.interp(preview, seg.s, seg.curvature))
        sinc = math.sin(th) / th if abs(th) > 1e-6 else 1.0
        denom = 1.0 - k * e_t
        denom = math.copysign(max(abs(denom), 0.2), denom)
        # d yaw / d s is the same for the travel-frame heading yaw + pi: k needs no flip.
        cmd = k * math.cos(th) / denom - cfg.k_heading * th - cfg.k_e * sinc * e_t
        return d * math.atan(car.wheelbase * cmd)

    def _filter_pose(self, measured: np.ndarray, speed: float, dt: float) -> np.ndarray:
        """Complementary filter: dead-reckon the last estimate, pull it toward ``measured``."""
        est = self._pose_estimate
        gain = self.config.pose_filter_gain
        if est is None or gain >= 1.0:
            self._pose_estimate = measured.copy()
            return measured
        distance = speed * dt
        curvature = math.tan(self._steer_model) / self.vehicle.wheelbase
        mid = est[2] + 0.5 * distance * curvature
        pred = np.array(
            [
                est[0] + distance * math.cos(mid),
                est[1] + distance * math.sin(mid),
                est[2] + distance * curvature,
            ]
        )
        innovation = measured - pred
        innovation[2] = wrap_angle(innovation[2])
        if math.hypot(innovation[0], innovation[1]) > 0.5:  # a jump: not noise, start over
            self._pose_estimate = measured.copy()
            return measured
        est = pred + gain * innovation
        est[2] = wrap_angle(est[2])
        self._pose_estimate = est
        return est

    def stopping_distance(self, speed: float) -> float:
        """Predicted distance [m] to stand still from ``speed`` once told to stop."""
        v = abs(speed)
        cfg = self.config
        return v * cfg.stop_delay_s + v * v / (2.0 * cfg.stop_deceleration)

    def step(self, pose, speed: float, dt: float) -> TrackingCommand:
        """One control step from the measured rear-axle ``pose`` (3,), signed ``speed`` [m/s].

        ``dt`` [s] is the time since the last call (used for the waits at cusps).
        """
        if not self.segments:
            raise ValueError("PathTracker.step called before set_path")
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"pose must be 3 finite numbers (x, y, yaw), got {pose!r}")
        speed = check_range("speed", speed)
        dt = check_range("dt", dt, 0.0, low_inclusive=False)
        cfg, car = self.config, self.vehicle
        pose = self._filter_pose(pose, speed, dt)
        seg = self.segments[self.segment_index]
        last = self.segment_index == len(self.segments) - 1
        d = seg.direction

        s, _, point, path_yaw = self._project(seg, pose[:2])
        tangent = np.array([math.cos(path_yaw), math.sin(path_yaw)])
        offset = pose[:2] - point
        lateral = float(tangent[0] * offset[1] - tangent[1] * offset[0])
        heading_error = float(wrap_angle(pose[2] - path_yaw))
        end = seg.poses[-1]
        to_end = end[:2] - pose[:2]
        along_end = d * (to_end[0] * math.cos(end[2]) + to_end[1] * math.sin(end[2]))
        remaining = seg.length - s if seg.length - s > 0.5 else float(along_end)

        steer = self._steer_command(seg, pose, speed, s, lateral, heading_error)
        steer = max(-car.max_steer, min(car.max_steer, steer))
        standing = abs(speed) < cfg.stop_speed

        def command(desired: float, at_cusp: bool = False) -> TrackingCommand:
            step = car.max_steer_rate * dt
            self._steer_model += max(-step, min(step, steer - self._steer_model))
            return TrackingCommand(
                steer=steer,
                desired_speed=desired,
                gear=self.segments[self.segment_index].direction,
                segment_index=self.segment_index,
                cross_track_error=lateral,
                heading_error=heading_error,
                at_cusp=at_cusp,
                done=self._done,
                remaining_distance=remaining,
            )

        if self._done:
            return command(0.0)

        if self._waiting_for_steer:
            # Turn the wheels at standstill before setting off (start of the path, after a
            # cusp), judged on a rate-limited model of the steering since it is not measured.
            self._hold_time += dt
            if abs(steer - self._steer_model) > cfg.steer_wait_tolerance:
                self._settled_time = 0.0
            else:
                self._settled_time += dt
            if self._hold_time < 0.3 or (
                self._settled_time < cfg.steer_settle_s + 0.5 * dt
                and self._hold_time < cfg.steer_wait_max_s
            ):
                return command(0.0, at_cusp=self.segment_index > 0)
            self._waiting_for_steer = False
            self._hold_time = 0.0
            self._settled_time = 0.0

        if (
            not self._stopping
            and remaining <= self.stopping_distance(speed) + 0.5 * abs(speed) * dt
        ):
            self._stopping = True
        if self._stopping and standing:
            if remaining > cfg.goal_tolerance and self._creeps < cfg.max_creeps:
                self._creeps += 1
                self._stopping = False
            elif last:
                self._done = True
                return command(0.0)
            else:
                # Change gear: next segment, wheels turned before it moves off.
                self.segment_index += 1
                self._progress = 0
                self._creeps = 0
                self._stopping = False
                self._waiting_for_steer = True
                self._hold_time = 0.0
                self._settled_time = 0.0
                nxt = self.segments[self.segment_index]
                s, _, point, path_yaw = self._project(nxt, pose[:2])
                heading_error = float(wrap_angle(pose[2] - path_yaw))
                tangent = np.array([math.cos(path_yaw), math.sin(path_yaw)])
                offset = pose[:2] - point
                lateral = float(tangent[0] * offset[1] - tangent[1] * offset[0])
                remaining = nxt.length - s
                steer = self._steer_command(nxt, pose, 0.0, s, lateral, heading_error)
                steer = max(-car.max_steer, min(car.max_steer, steer))
                return command(0.0, at_cusp=True)
        if self._stopping:
            return command(0.0, at_cusp=not last)
        v = float(np.interp(s, seg.s, seg.speed))
        v = max(v, cfg.approach_speed)
        return command(d * v)
