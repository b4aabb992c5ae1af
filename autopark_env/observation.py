"""The observation layout of :class:`~autopark_env.env.ParkingEnv`: build it, and decode it.

One place knows where each number sits, so the env builds with :meth:`ObservationLayout.build`
and an agent (the expert) reads with :meth:`ObservationLayout.decode`, its exact inverse up
to float32 rounding.

``observation`` (float32 vector), with s = ``config.position_scale_m``:

======  ====================================================================  =========
index   meaning                                                               unit
======  ====================================================================  =========
0, 1    observed rear-axle x / s, y / s (world frame, localisation noise)     1
2, 3    cos yaw, sin yaw of the observed heading                              1
4       signed rear-axle speed / max_speed (negative in reverse)              1
5       actual road-wheel steering angle / max_steer                          1
6       gear: +1 drive, -1 reverse (acceleration mode: sign of the speed)     1
7       actual longitudinal acceleration / max_deceleration                   1
8, 9    goal rear axle in the observed ego frame: dx / s, dy / s              1
10, 11  cos, sin of the goal heading relative to the observed heading         1
[12-17] only with ``expose_scan='observation'``: sensor pose of the latest
        scan in the world frame x / s, y / s, z / s, cos yaw, sin yaw, and a
        valid flag (0 before the first scan)                                  1
then    K rows of 7: obstacle rectangle in the ego frame: centre dx / s,
        dy / s, cos dyaw, sin dyaw, length / s, width / s, valid (1; a zero
        row = no rectangle); nearest first (distance from the body centre
        to the rectangle's outline)                                           1
======  ====================================================================  =========

Bounds (:meth:`ObservationLayout.observation_space`) follow the config, so that every
observation built lies in the space: scaled lengths within ``+-max(1e3, 1e4 m / s)``,
each length clipped to ``+-POSITION_LIMIT_M`` (1e4 m) before scaling (a bound that only an
absurd car reaches); speed within ``+-max(10, max_reverse_speed / max_speed)``; acceleration
within ``+-max(10, max_abs_acceleration / max_deceleration)``
(:func:`autopark_env.dynamics.max_abs_acceleration`); steering and gear within +-10.

Frames: world-anchored quantities (pose, goal) go through the observed, possibly noisy,
pose; sensed ones (rectangles) are measured relative to the car, so they are exact
relative to the true pose (what a sensor on the car measures). Decoding puts the
rectangles in the world through the observed pose: the world as the car believes it is.
With no localisation noise, decode returns the built values exactly (up to float32).

``achieved_goal`` and ``desired_goal``: the observed and the goal rear-axle pose as
``[x / s, y / s, cos yaw, sin yaw]`` in the world frame. The goal is the scene's or the
perceived one (``config.goal_source``); with no goal yet (``goal_source='perception'``
before the first detection) ``desired_goal`` is the placeholder ``[x / s, y / s, 0, 0]`` of
the observed pose and the ego-frame goal entries 8-11 are zeros, so that they agree with
the placeholder as :func:`agents.policies.features.with_goal` computes them from it
(:mod:`autopark_env.reward` says why and how it is rewarded). ``goal_detected`` (only with
``goal_source='perception'``), shape (1,): 1.0 once a slot has been detected, else 0.0;
HER relabels ``desired_goal`` but not this key, so a policy trained with relabelling
should read "no goal yet" from ``desired_goal`` itself (its heading components are zero).
``lidar`` (only with
``expose_scan='observation'``): the latest scan, shape (max_points, 5), raw
``[x, y, z, intensity]`` in the sensor frame and each return's height class
(:mod:`autopark_env.perception.classes`, >= 1), padded with zero rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from gymnasium import spaces

from autopark_env.config import EnvConfig
from autopark_env.dynamics import max_abs_acceleration
from autopark_env.sorting import stable_argsort

__all__ = [
    "ObservationLayout",
    "DecodedObservation",
    "EGO_SIZE",
    "RECT_SIZE",
    "SCAN_SIZE",
    "SCAN_COLUMNS",
]

EGO_SIZE = 12
RECT_SIZE = 7
SCAN_SIZE = 6
SCAN_COLUMNS = 5
"""Columns of an exposed scan: ``[x, y, z, intensity, class]``."""
_POSITION_BOUND = 1.0e3
"""Smallest bound of scaled lengths in the spaces."""
POSITION_LIMIT_M = 1.0e4
"""Lengths are clipped to +- this [m] before scaling (far beyond any scene of a sane car)."""
_NORMALISED_BOUND = 10.0
"""Smallest bound of the normalised speed, steering, gear and acceleration entries."""
_BOUND_MARGIN = 1.0 + 1e-6
"""Relative slack on derived bounds, for the round-off of the actuators' lags."""


@dataclass(frozen=True)
class DecodedObservation:
    """An observation in SI units, world frame.

    Attributes
    ----------
    ego_pose : array, shape (3,)
        Observed rear-axle pose (x, y, yaw) [m, m, rad].
    speed : float
        Signed rear-axle speed [m/s].
    steer : float
        Road-wheel steering angle [rad].
    gear : int
        +1 drive, -1 reverse.
    acceleration : float
        Longitudinal acceleration [m/s^2].
    goal : array, shape (3,)
        Goal rear-axle pose (x, y, yaw) [m, m, rad] (from ``desired_goal``; the
        placeholder of a goal not yet perceived decodes to the observed position with yaw
        0, :func:`autopark_env.reward.is_placeholder_goal` tells it).
    rectangles : array, shape (k, 5)
        Valid obstacle rectangles ``[cx, cy, yaw, length, width]`` [m, m, rad, m, m].
    lidar_points : array, shape (n, 5)
        The latest scan without its padding, sensor frame ``[x, y, z, intensity, class]``
        (empty unless ``expose_scan='observation'``).
    sensor_pose : array, shape (4,) or None
        World pose ``(x, y, z, yaw)`` of the sensor when it took that scan.
    """

    ego_pose: np.ndarray
    speed: float
    steer: float
    gear: int
    acceleration: float
    goal: np.ndarray
    rectangles: np.ndarray
    lidar_points: np.ndarray
    sensor_pose: np.ndarray | None


def _clip(value: float, limit: float) -> float:
    """``value`` clipped to ``[-limit, limit]`` (a NaN stays NaN)."""
    return -limit if value < -limit else (limit if value > limit else value)


@numba.njit(cache=True, nogil=True)
def _write_rectangles_kernel(out, offset, k, x, y, yaw, center_offset, scale, limit, rects, rc, rs):
    """Write the k nearest of ``rects`` (M, 5) into ``out[offset:]``, as the module says.

    Distance: from the body centre to each rectangle's outline (0 inside); ties keep the
    input order. Scaled lengths are clipped to ``+-limit``. Compiled: numpy's per-call
    overhead dominated this function (about 30 us).
    """  # pragma: no cover (compiled)
    c, sn = math.cos(yaw), math.sin(yaw)
    bx, by = x + center_offset * c, y + center_offset * sn
    m = rects.shape[0]
    dist = np.empty(m)
    for i in range(m):
        dx, dy = rects[i, 0] - bx, rects[i, 1] - by
        u = max(abs(rc[i] * dx + rs[i] * dy) - 0.5 * rects[i, 3], 0.0)
        v = max(abs(rc[i] * dy - rs[i] * dx) - 0.5 * rects[i, 4], 0.0)
        dist[i] = u * u + v * v
    order = stable_argsort(dist)
    n = min(k, m)
    for r in range(n):
        i = order[r]
        # Rectangle centre relative to the rear axle, in the ego frame.
        dx, dy = rects[i, 0] - x, rects[i, 1] - y
        o = offset + 7 * r
        out[o] = min(max((c * dx + sn * dy) / scale, -limit), limit)
        out[o + 1] = min(max((c * dy - sn * dx) / scale, -limit), limit)
        out[o + 2] = rc[i] * c + rs[i] * sn
        out[o + 3] = rs[i] * c - rc[i] * sn
        out[o + 4] = min(rects[i, 3] / scale, limit)
        out[o + 5] = min(rects[i, 4] / scale, limit)
        out[o + 6] = 1.0


class ObservationLayout:
    """Sizes, spaces, build and decode of the observation for one :class:`EnvConfig`.

    Parameters
    ----------
    config : EnvConfig
    max_points : int
        Rows of the ``lidar`` key (the sensor's rays per revolution); needed only with
        ``expose_scan='observation'``.
    """

    def __init__(self, config: EnvConfig, max_points: int = 0) -> None:
        self.config = config
        self.scale = config.position_scale_m
        self.n_rectangles = config.observation_rectangles
        self.has_scan = config.expose_scan == "observation"
        if self.has_scan and max_points <= 0:
            raise ValueError(
                f"max_points must be > 0 with expose_scan='observation', got {max_points}"
            )
        self.max_points = int(max_points) if self.has_scan else 0
        self.has_goal_flag = config.resolved_goal_source == "perception"
        """Whether the observation has the ``goal_detected`` key."""
        self.scan_offset = EGO_SIZE
        self.rect_offset = EGO_SIZE + (SCAN_SIZE if self.has_scan else 0)
        self.size = self.rect_offset + RECT_SIZE * self.n_rectangles
        v = config.vehicle
        self._speed_scale = v.max_speed
        self._steer_scale = v.max_steer
        self._accel_scale = v.max_deceleration
        self._center_offset = v.center_offset
        self.length_limit = POSITION_LIMIT_M / self.scale
        """Scaled lengths are clipped to +- this."""
        self.length_bound = max(_POSITION_BOUND, self.length_limit)
        """Bound of the scaled lengths in the spaces."""
        self.speed_bound = max(_NORMALISED_BOUND, _BOUND_MARGIN * v.max_reverse_speed / v.max_speed)
        """Bound of speed / max_speed (reverse may be faster than forward)."""
        self.acceleration_bound = max(
            _NORMALISED_BOUND,
            _BOUND_MARGIN * max_abs_acceleration(v, config.action_mode) / v.max_deceleration,
        )
        """Bound of acceleration / max_deceleration."""

    # Spaces ---------------------------------------------------------------------------
    def observation_space(self) -> spaces.Dict:
        b = self.length_bound
        low = np.full(self.size, -b, dtype=np.float32)
        high = np.full(self.size, b, dtype=np.float32)
        unit = [2, 3, 10, 11]  # cos / sin entries
        low[unit], high[unit] = -1.0, 1.0
        # Normalised speed, steering, gear and acceleration.
        low[4:8], high[4:8] = -_NORMALISED_BOUND, _NORMALISED_BOUND
        low[4], high[4] = -self.speed_bound, self.speed_bound
        low[7], high[7] = -self.acceleration_bound, self.acceleration_bound
        if self.has_scan:
            o = self.scan_offset
            low[o + 3 : o + 5], high[o + 3 : o + 5] = -1.0, 1.0
            low[o + 5], high[o + 5] = 0.0, 1.0
        rect = low[self.rect_offset :].reshape(-1, RECT_SIZE)
        rect_high = high[self.rect_offset :].reshape(-1, RECT_SIZE)
        rect[:, 2:4], rect_high[:, 2:4] = -1.0, 1.0
        rect[:, 4:6] = 0.0
        rect[:, 6], rect_high[:, 6] = 0.0, 1.0
        goal_low = np.array([-b, -b, -1.0, -1.0], dtype=np.float32)
        goal_space = spaces.Box(goal_low, -goal_low, dtype=np.float32)
        entries = {
            "observation": spaces.Box(low, high, dtype=np.float32),
            "achieved_goal": goal_space,
            "desired_goal": spaces.Box(goal_low, -goal_low, dtype=np.float32),
        }
        if self.has_scan:
            entries["lidar"] = spaces.Box(
                -np.inf, np.inf, (self.max_points, SCAN_COLUMNS), dtype=np.float32
            )
        if self.has_goal_flag:
            entries["goal_detected"] = spaces.Box(0.0, 1.0, (1,), dtype=np.float32)
        return spaces.Dict(entries)

    def goal_vector(self, pose, placeholder: bool = False) -> np.ndarray:
        """``[x / s, y / s, cos yaw, sin yaw]``, shape (4,) float32, of a rear-axle pose;
        with ``placeholder``, ``[x / s, y / s, 0, 0]`` (the goal not yet perceived)."""
        x, y, yaw = pose
        s, lim = self.scale, self.length_limit
        c, sn = (0.0, 0.0) if placeholder else (math.cos(yaw), math.sin(yaw))
        return np.array([_clip(x / s, lim), _clip(y / s, lim), c, sn], dtype=np.float32)

    # Build ----------------------------------------------------------------------------
    def build(
        self,
        observed_pose,
        true_pose,
        speed: float,
        steer: float,
        gear: int,
        acceleration: float,
        goal,
        rectangles: np.ndarray,
        rect_cos: np.ndarray | None = None,
        rect_sin: np.ndarray | None = None,
        sensor_pose=None,
        points: np.ndarray | None = None,
    ) -> dict[str, np.ndarray]:
        """The observation dict.

        Parameters
        ----------
        observed_pose, true_pose : (x, y, yaw) [m, m, rad]
            Rear-axle pose as localised (noisy) and as it is.
        speed, steer, gear, acceleration : float [m/s, rad, -, m/s^2]
        goal : (x, y, yaw) or None
            Goal rear-axle pose [m, m, rad]; None: no goal yet, the placeholder (the
            module's doc). ``goal_detected`` (with the key) is 1.0 when it is not None.
        rectangles : array, shape (M, 5)
            Obstacle rectangles ``[cx, cy, yaw, length, width]`` in the world frame.
        rect_cos, rect_sin : array, shape (M,), optional
            cos / sin of the rectangles' yaw (precomputed per episode in the hot path).
        sensor_pose : (x, y, z, yaw) or None
            World pose of the sensor at the latest scan (``expose_scan='observation'``).
        points : array, shape (n, 5) or None
            The latest scan, sensor frame, with each return's height class.
        """
        s, lim = self.scale, self.length_limit
        ox, oy, oyaw = observed_pose
        oc, os_ = math.cos(oyaw), math.sin(oyaw)
        if goal is None:
            goal_ego = [0.0, 0.0, 0.0, 0.0]
        else:
            gx, gy, gyaw = goal
            gdx, gdy = gx - ox, gy - oy
            dgyaw = gyaw - oyaw
            goal_ego = [
                _clip((oc * gdx + os_ * gdy) / s, lim),
                _clip((oc * gdy - os_ * gdx) / s, lim),
                math.cos(dgyaw),
                math.sin(dgyaw),
            ]
        ego = [
            _clip(ox / s, lim),
            _clip(oy / s, lim),
            oc,
            os_,
            speed / self._speed_scale,
            steer / self._steer_scale,
            float(gear),
            acceleration / self._accel_scale,
            *goal_ego,
        ]
        out = np.zeros(self.size, dtype=np.float32)
        out[:EGO_SIZE] = ego
        if self.has_scan and sensor_pose is not None:
            sx, sy, sz, syaw = sensor_pose
            o = self.scan_offset
            out[o : o + SCAN_SIZE] = (
                _clip(sx / s, lim),
                _clip(sy / s, lim),
                _clip(sz / s, lim),
                math.cos(syaw),
                math.sin(syaw),
                1.0,
            )
        k = self.n_rectangles
        m = len(rectangles)
        if k > 0 and m > 0:
            if rect_cos is None or rect_sin is None:
                rect_cos, rect_sin = np.cos(rectangles[:, 2]), np.sin(rectangles[:, 2])
            x, y, yaw = true_pose
            _write_rectangles_kernel(
                out,
                self.rect_offset,
                k,
                float(x),
                float(y),
                float(yaw),
                self._center_offset,
                float(s),
                lim,
                np.ascontiguousarray(rectangles, dtype=float),
                rect_cos,
                rect_sin,
            )
        obs = {
            "observation": out,
            "achieved_goal": self.goal_vector(observed_pose),
            "desired_goal": (
                self.goal_vector(observed_pose, placeholder=True)
                if goal is None
                else self.goal_vector(goal)
            ),
        }
        if self.has_scan:
            lidar = np.zeros((self.max_points, SCAN_COLUMNS), dtype=np.float32)
            if points is not None and len(points):
                n = min(len(points), self.max_points)
                lidar[:n] = points[:n]
            obs["lidar"] = lidar
        if self.has_goal_flag:
            obs["goal_detected"] = np.array([0.0 if goal is None else 1.0], dtype=np.float32)
        return obs

    # Decode ---------------------------------------------------------------------------
    def decode(self, obs: dict) -> DecodedObservation:
        """Invert :meth:`build`: SI units, world frame (see :class:`DecodedObservation`)."""
        try:
            vec = np.asarray(obs["observation"], dtype=np.float64)
            desired = np.asarray(obs["desired_goal"], dtype=np.float64)
        except (KeyError, TypeError, IndexError):
            raise ValueError(
                "obs must be a dict with 'observation' and 'desired_goal' (one env's "
                "observation, not a batch)"
            ) from None
        if vec.shape != (self.size,):
            raise ValueError(f"obs['observation'] must have shape ({self.size},), got {vec.shape}")
        s = self.scale
        x, y = vec[0] * s, vec[1] * s
        yaw = math.atan2(vec[3], vec[2])
        goal = np.array([desired[0] * s, desired[1] * s, math.atan2(desired[3], desired[2])])
        sensor_pose = None
        points = np.zeros((0, SCAN_COLUMNS), dtype=np.float32)
        if self.has_scan:
            o = self.scan_offset
            if vec[o + 5] > 0.5:
                sensor_pose = np.array(
                    [vec[o] * s, vec[o + 1] * s, vec[o + 2] * s, math.atan2(vec[o + 4], vec[o + 3])]
                )
            if "lidar" in obs:
                raw = np.asarray(obs["lidar"], dtype=np.float32)
                points = raw[: _returns(raw)]
        rows = vec[self.rect_offset :].reshape(-1, RECT_SIZE)
        rows = rows[rows[:, 6] > 0.5]
        c, sn = math.cos(yaw), math.sin(yaw)
        lx, ly = rows[:, 0] * s, rows[:, 1] * s
        rects = np.empty((len(rows), 5))
        rects[:, 0] = x + c * lx - sn * ly
        rects[:, 1] = y + sn * lx + c * ly
        rects[:, 2] = np.arctan2(rows[:, 3], rows[:, 2]) + yaw
        rects[:, 2] = np.pi - np.mod(np.pi - rects[:, 2], 2.0 * np.pi)
        rects[:, 3] = rows[:, 4] * s
        rects[:, 4] = rows[:, 5] * s
        return DecodedObservation(
            ego_pose=np.array([x, y, yaw]),
            speed=float(vec[4] * self._speed_scale),
            steer=float(vec[5] * self._steer_scale),
            gear=1 if vec[6] >= 0.0 else -1,
            acceleration=float(vec[7] * self._accel_scale),
            goal=goal,
            rectangles=rects,
            lidar_points=points,
            sensor_pose=sensor_pose,
        )


def _returns(lidar: np.ndarray) -> int:
    """The number of returns in a zero-padded ``lidar`` observation: its rows are the
    returns first (class column non-zero), then zero padding; found by bisection."""
    lo, hi = 0, lidar.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if lidar[mid, -1] != 0.0:
            lo = mid + 1
        else:
            hi = mid
    return lo
