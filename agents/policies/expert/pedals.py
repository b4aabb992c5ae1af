"""The action ``[accelerator, brake, gear, steering fraction]`` (float32, shape (4,)).

The paper's fuzzy pedals (:class:`controllers.FuzzySpeedController`) drive the speed; the
full brake (Table 2's B) holds the car.
"""

from __future__ import annotations

import numpy as np

from agents.policies.expert.episode import Episode
from agents.policies.expert.guard import limit
from autopark_env.dynamics import BRAKE_MAX

__all__ = ["brake", "hold", "pedal_action"]


def brake(ep: Episode) -> np.ndarray:
    """Full brake, accelerator released, wheels straight, the last gear kept."""
    return np.array([0.0, BRAKE_MAX, float(ep.drive.hold_gear), 0.0], dtype=np.float32)


def hold(ep: Episode) -> np.ndarray:
    """The phase unit of 'stopped' and 'failed' (and a pause of any other): stand braked."""
    ep.desired_speed = 0.0
    return brake(ep)


def pedal_action(ep: Episode, desired: float, gear: int, steer: float) -> np.ndarray:
    """Pedals toward the ``desired`` speed [m/s] in ``gear`` (+1 / -1), ``steer`` [rad],
    no faster than the way ahead allows (:func:`.guard.limit`)."""
    desired, stop = limit(ep, desired, gear)
    ep.desired_speed = float(desired)
    if ep.drive.pedals is None:
        from controllers import FuzzySpeedController

        ep.drive.pedals = FuzzySpeedController()
    accel, brake_ = ep.drive.pedals.step(ep.speed, desired, ep.accel)
    if desired == 0.0 and abs(ep.speed) < 0.05:
        accel, brake_ = 0.0, BRAKE_MAX  # standing: hold it
    ep.drive.hold_gear = int(gear)
    max_steer = ep.setup.vehicle.max_steer
    frac = max(-1.0, min(1.0, steer / max_steer))
    if stop:
        accel, brake_ = 0.0, BRAKE_MAX  # an obstacle inside the standoff: the full brake
    return np.array([accel, brake_, float(gear), frac], dtype=np.float32)
