"""The car's actuators and longitudinal plant (pure Python, no gymnasium, no highway-env).

The lateral motion is highway-env's kinematic bicycle model with the rear axle as the
reference point and the real wheelbase (highway-env uses the body length); see
:func:`integrate_rear_axle`. Speeds are signed and measured at the rear axle (what a wheel
encoder on the rear wheels reads): positive forward, negative in reverse.

Pedal map (the ``"pedals"`` action mode, on the paper's scales)
----------------------------------------------------------------
- Accelerator ``u_a`` in [0, 220] (paper, Table 3). The first ``ACCEL_DEAD_ZONE = 100``
  units are pedal travel without throttle; above it the drive acceleration grows
  linearly: ``a_drive = max_acceleration * (u_a - 100) / 120``. So the paper's output
  levels 150 / 170 / 220 (MS / MB / B) give 0.42 / 0.58 / 1.0 of the car's maximum.
- Brake ``u_b`` in [0, 70] (paper, Table 2). The first ``BRAKE_DEAD_ZONE = 30`` units take
  up the pedal's free play; above it ``a_brake = max_deceleration * (u_b - 30) / 40``
  (levels 40 / 60 / 70 give 0.25 / 0.75 / 1.0 of the maximum: 40 is the light brake the
  paper's Table 2 holds on target against the creep). Braking opposes motion and never
  drives the car backwards.
- Gear ``+1`` (drive) or ``-1`` (reverse): the drive force acts along the gear. A gear
  change is accepted only at standstill (``|v| < GEAR_CHANGE_SPEED``); otherwise the car
  stays in its gear, as an automatic gearbox's interlock does.
- Idle creep: with the gear engaged and the brake released the torque converter pushes
  the car toward ``CREEP_SPEED = 1.2`` m/s with gain ``CREEP_GAIN = 1 /s`` (an automatic car's
  crawl, about 4 km/h on the flat: why the paper's accelerator is 0 and its brake light
  when the speed is on target).
- Resistance: rolling resistance ``ROLLING_RESISTANCE = 0.15`` m/s^2 (c_rr = 0.015) against
  the motion, and aerodynamic drag, negligible at parking speeds but modelled.
- Lag: the net acceleration follows its command with a first-order lag ``pedal_lag_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopark_env.vehicle_params import VehicleParams

__all__ = [
    "integrate_rear_axle",
    "SteeringActuator",
    "PedalPowertrain",
    "AccelerationPowertrain",
    "max_abs_acceleration",
    "ACCEL_MAX",
    "BRAKE_MAX",
]

ACCEL_MAX = 220.0
"""Full-scale accelerator pedal (paper, Table 3)."""
BRAKE_MAX = 70.0
"""Full-scale brake pedal (paper, Table 2)."""
ACCEL_DEAD_ZONE = 100.0
BRAKE_DEAD_ZONE = 30.0
CREEP_SPEED = 1.2  # [m/s]
CREEP_GAIN = 1.0  # [1/s]
ROLLING_RESISTANCE = 0.15  # [m/s^2]
DRAG_COEFFICIENT = 4.0e-4  # [1/m]: a = k v^2, about 0.004 m/s^2 at 3 m/s
GEAR_CHANGE_SPEED = 0.05  # [m/s]


def integrate_rear_axle(
    x: float, y: float, yaw: float, speed: float, steer: float, wheelbase: float, dt: float
) -> tuple[float, float, float]:
    """Advance the kinematic bicycle model by ``dt`` at constant speed and steering.

    Integrated exactly along the arc (not by Euler), so constant steering traces the circle
    of radius ``wheelbase / tan(steer)`` for any step size.
    """
    distance = speed * dt
    curvature = math.tan(steer) / wheelbase
    dyaw = distance * curvature
    if abs(dyaw) < 1e-9:
        mid = yaw + 0.5 * dyaw
        return x + distance * math.cos(mid), y + distance * math.sin(mid), yaw + dyaw
    radius = 1.0 / curvature
    new_yaw = yaw + dyaw
    return (
        x + radius * (math.sin(new_yaw) - math.sin(yaw)),
        y - radius * (math.cos(new_yaw) - math.cos(yaw)),
        new_yaw,
    )


@dataclass
class SteeringActuator:
    """Road-wheel steering with a rate limit and a first-order lag.

    The actual angle chases the target through a lag of time constant ``lag_s`` (0: none),
    and never moves faster than ``max_rate`` nor beyond ``+-max_angle``.
    """

    max_angle: float
    max_rate: float
    lag_s: float = 0.0
    angle: float = 0.0

    def step(self, target: float, dt: float) -> float:
        target = max(-self.max_angle, min(self.max_angle, target))
        if self.lag_s > 0.0:
            desired_rate = (target - self.angle) / max(self.lag_s, dt)
        else:
            desired_rate = (target - self.angle) / dt
        rate = max(-self.max_rate, min(self.max_rate, desired_rate))
        self.angle = max(-self.max_angle, min(self.max_angle, self.angle + rate * dt))
        return self.angle


def max_abs_acceleration(vehicle: VehicleParams, action_mode: str) -> float:
    """Largest |acceleration| [m/s^2] the powertrain of ``action_mode`` reaches with ``vehicle``.

    Acceleration mode: the larger of the two command scales (the lag only averages
    commands). Pedal mode: the strongest drive (full throttle, or the creep pushing against
    a car rolling the wrong way at top speed) plus every resistance at full brake.
    """
    if action_mode == "acceleration":
        return max(vehicle.max_acceleration, vehicle.max_deceleration)
    v = max(vehicle.max_speed, vehicle.max_reverse_speed)
    drive = max(vehicle.max_acceleration, CREEP_GAIN * (CREEP_SPEED + v))
    return drive + ROLLING_RESISTANCE + DRAG_COEFFICIENT * v * v + vehicle.max_deceleration


def _clamp_speed(speed: float, max_speed: float, max_reverse: float) -> float:
    return max(-max_reverse, min(max_speed, speed))


@dataclass
class AccelerationPowertrain:
    """``"acceleration"`` mode: the commanded signed acceleration, through the lag.

    Speed passes through zero freely (forward to reverse), clipped to the speed limits.
    """

    max_speed: float
    max_reverse_speed: float
    lag_s: float = 0.0
    acceleration: float = 0.0

    def step(self, speed: float, command: float, dt: float) -> float:
        if self.lag_s > 0.0:
            self.acceleration += (command - self.acceleration) * min(1.0, dt / self.lag_s)
        else:
            self.acceleration = command
        return _clamp_speed(speed + self.acceleration * dt, self.max_speed, self.max_reverse_speed)


@dataclass
class PedalPowertrain:
    """``"pedals"`` mode: accelerator, brake and gear, as documented in the module."""

    max_acceleration: float
    max_deceleration: float
    max_speed: float
    max_reverse_speed: float
    lag_s: float = 0.0
    gear: int = 1
    acceleration: float = 0.0

    def commanded_acceleration(self, speed: float, accelerator: float, brake: float) -> float:
        """Net acceleration [m/s^2] (signed, along +x of the car) before the lag."""
        throttle = max(
            0.0, min(1.0, (accelerator - ACCEL_DEAD_ZONE) / (ACCEL_MAX - ACCEL_DEAD_ZONE))
        )
        braking = max(0.0, min(1.0, (brake - BRAKE_DEAD_ZONE) / (BRAKE_MAX - BRAKE_DEAD_ZONE)))
        along = speed * self.gear  # speed along the engaged gear
        drive = self.max_acceleration * throttle
        if braking == 0.0 and along < CREEP_SPEED:
            drive = max(drive, CREEP_GAIN * (CREEP_SPEED - along))
        a_gear = drive  # along the gear direction
        resist = ROLLING_RESISTANCE + DRAG_COEFFICIENT * speed * speed
        resist += self.max_deceleration * braking
        return (
            self.gear * a_gear - math.copysign(resist, speed)
            if speed != 0.0
            else (self.gear * max(0.0, a_gear - resist))
        )

    def step(self, speed: float, accelerator: float, brake: float, gear: int, dt: float) -> float:
        if gear != self.gear and abs(speed) < GEAR_CHANGE_SPEED:
            self.gear = gear
        command = self.commanded_acceleration(speed, accelerator, brake)
        if self.lag_s > 0.0:
            self.acceleration += (command - self.acceleration) * min(1.0, dt / self.lag_s)
        else:
            self.acceleration = command
        new_speed = speed + self.acceleration * dt
        # Resistance and brakes stop the car; they never push it the other way.
        drive_sign = self.gear if self.acceleration * self.gear > 0 else 0
        if speed != 0.0 and new_speed * speed < 0.0 and drive_sign * new_speed <= 0:
            new_speed = 0.0
            self.acceleration = 0.0
        return _clamp_speed(new_speed, self.max_speed, self.max_reverse_speed)
