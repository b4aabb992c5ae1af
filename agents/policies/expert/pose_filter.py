"""The car's pose: localisation fused with odometry."""

from __future__ import annotations

import numpy as np

from autopark_env.dynamics import integrate_rear_axle
from autopark_env.geometry import wrap_angle

__all__ = ["PoseFilter"]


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
