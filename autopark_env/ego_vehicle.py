"""The ego car: highway-env's ``Vehicle`` with the real wheelbase and the rear axle as reference.

highway-env integrates its bicycle model at the body centre with the body length as the
wheelbase and a slip angle; a parking car turns about its rear axle with its real wheelbase.
:class:`EgoVehicle` keeps highway-env's interface (``position`` = body centre, ``heading``,
``speed``, ``act``, ``step``, ``polygon``, ``LENGTH`` / ``WIDTH`` for its graphics) and
stores the state as plain floats at the rear axle, integrated exactly along arcs by
:func:`autopark_env.dynamics.integrate_rear_axle`. The centre <-> rear-axle conversion
happens only in the ``position`` / ``heading`` properties below, through
:mod:`autopark_env.geometry`.
"""

from __future__ import annotations

import math

import numpy as np
from highway_env.vehicle.kinematics import Vehicle

from autopark_env.dynamics import (
    AccelerationPowertrain,
    PedalPowertrain,
    SteeringActuator,
    integrate_rear_axle,
)
from autopark_env.geometry import body_center_from_pose, pose_from_body_center
from autopark_env.vehicle_params import VehicleParams

__all__ = ["EgoVehicle"]

_TWO_PI = 2.0 * math.pi


class EgoVehicle(Vehicle):
    """A kinematic bicycle with steering actuator and a longitudinal plant.

    Parameters
    ----------
    params : VehicleParams
        Geometry and limits.
    rear_axle_pose : (x, y, yaw) [m, m, rad]
        Initial pose of the rear-axle centre.
    speed : float
        Initial signed rear-axle speed [m/s] (negative in reverse).
    action_mode : 'acceleration' or 'pedals'
        Which longitudinal plant :meth:`act` drives.
    steering_lag_s, pedal_lag_s : float
        First-order lag time constants [s] of the steering and the longitudinal response.
    road : highway-env Road or None
        Not needed: the parking scene is not a road network.

    Actions (:meth:`act`) are dicts, stored and held until the next call:
    ``{"steering": target [rad], "acceleration": a [m/s^2]}`` in acceleration mode,
    ``{"steering": target [rad], "accelerator": 0..220, "brake": 0..70, "gear": +1 | -1}``
    in pedal mode (the pedal map is in :mod:`autopark_env.dynamics`).
    """

    def __init__(
        self,
        params: VehicleParams,
        rear_axle_pose=(0.0, 0.0, 0.0),
        speed: float = 0.0,
        action_mode: str = "acceleration",
        steering_lag_s: float = 0.0,
        pedal_lag_s: float = 0.0,
        road=None,
    ) -> None:
        if action_mode not in ("acceleration", "pedals"):
            raise ValueError(f"action_mode must be 'acceleration' or 'pedals', got {action_mode!r}")
        self.params = params
        self.action_mode = action_mode
        self.x, self.y, self.yaw = (float(v) for v in rear_axle_pose)
        self.steering = SteeringActuator(params.max_steer, params.max_steer_rate, steering_lag_s)
        if action_mode == "acceleration":
            self.powertrain = AccelerationPowertrain(
                params.max_speed, params.max_reverse_speed, pedal_lag_s
            )
        else:
            self.powertrain = PedalPowertrain(
                params.max_acceleration,
                params.max_deceleration,
                params.max_speed,
                params.max_reverse_speed,
                pedal_lag_s,
            )
        center = body_center_from_pose((self.x, self.y, self.yaw), params)
        super().__init__(road, center[:2], float(center[2]), float(speed))
        self.speed = float(speed)
        self._steer_target = 0.0
        self._accel_command = 0.0
        self._accelerator = 0.0
        self._brake = 0.0
        self._gear = 1
        if action_mode == "acceleration":
            self.action = {"steering": 0.0, "acceleration": 0.0}
        else:
            self.action = {"steering": 0.0, "accelerator": 0.0, "brake": 0.0, "gear": 1}

    # highway-env reads LENGTH / WIDTH (graphics, diagonal): the real car's, not class constants.
    @property
    def LENGTH(self) -> float:  # noqa: N802 (highway-env's name)
        """Body length [m]."""
        return self.params.length

    @property
    def WIDTH(self) -> float:  # noqa: N802
        """Body width [m]."""
        return self.params.width

    # The one place where the body centre and the rear axle meet -----------------------
    @property
    def position(self) -> np.ndarray:
        """Body centre (x, y) [m], as in highway-env (a fresh array: assign to move)."""
        return body_center_from_pose((self.x, self.y, self.yaw), self.params)[:2]

    @position.setter
    def position(self, value) -> None:
        cx, cy = (float(v) for v in value)
        yaw = getattr(self, "yaw", 0.0)
        self.x, self.y, _ = (float(v) for v in pose_from_body_center((cx, cy, yaw), self.params))

    @property
    def heading(self) -> float:
        """Heading [rad] (the same at the body centre and the rear axle)."""
        return self.yaw

    @heading.setter
    def heading(self, value: float) -> None:
        # highway-env sets position and heading independently: rotate about the body centre.
        cx, cy = self.position
        self.yaw = math.remainder(float(value), _TWO_PI)
        self.position = (cx, cy)

    @property
    def rear_axle_pose(self) -> tuple[float, float, float]:
        """(x, y, yaw) of the rear-axle centre [m, m, rad]."""
        return (self.x, self.y, self.yaw)

    def set_rear_axle_pose(self, pose, speed: float = 0.0) -> None:
        """Place the car (rear-axle pose) at a signed speed; resets the actuators' state."""
        self.x, self.y = float(pose[0]), float(pose[1])
        self.yaw = math.remainder(float(pose[2]), _TWO_PI)
        self.speed = float(speed)
        self.steering.angle = 0.0
        self.powertrain.acceleration = 0.0
        if isinstance(self.powertrain, PedalPowertrain):
            self.powertrain.gear = 1

    @property
    def steering_angle(self) -> float:
        """Actual road-wheel angle [rad] (after rate limit and lag)."""
        return self.steering.angle

    @property
    def acceleration(self) -> float:
        """Actual longitudinal acceleration [m/s^2] (after the lag)."""
        return self.powertrain.acceleration

    @property
    def gear(self) -> int:
        """+1 drive, -1 reverse: the gearbox in pedal mode, the sign of motion otherwise."""
        if isinstance(self.powertrain, PedalPowertrain):
            return self.powertrain.gear
        return -1 if self.speed < 0.0 else 1

    @property
    def velocity(self) -> np.ndarray:
        """Velocity of the rear axle (vx, vy) [m/s]."""
        return np.array([self.speed * math.cos(self.yaw), self.speed * math.sin(self.yaw)])

    # Control -------------------------------------------------------------------------
    def act(self, action: dict | None = None) -> None:
        """Store an action (see the class docstring); values are clipped, not checked."""
        if not action:
            return
        self.action = action
        self._steer_target = float(action.get("steering", 0.0))
        if self.action_mode == "acceleration":
            self._accel_command = float(action.get("acceleration", 0.0))
        else:
            self._accelerator = float(action.get("accelerator", 0.0))
            self._brake = float(action.get("brake", 0.0))
            self._gear = 1 if action.get("gear", 1) >= 0 else -1

    def step(self, dt: float) -> None:
        """Advance the actuators and the bicycle model by ``dt`` [s] (plain floats)."""
        steer = self.steering.step(self._steer_target, dt)
        v0 = self.speed
        if self.action_mode == "acceleration":
            v1 = self.powertrain.step(v0, self._accel_command, dt)
        else:
            v1 = self.powertrain.step(v0, self._accelerator, self._brake, self._gear, dt)
        # The mean speed gives the exact distance under constant acceleration.
        x, y, yaw = integrate_rear_axle(
            self.x, self.y, self.yaw, 0.5 * (v0 + v1), steer, self.params.wheelbase, dt
        )
        if yaw > math.pi:
            yaw -= _TWO_PI
        elif yaw <= -math.pi:
            yaw += _TWO_PI
        self.x, self.y, self.yaw = x, y, yaw
        self.speed = v1

    def polygon(self) -> np.ndarray:
        """Body outline, shape (5, 2) [m], closed as highway-env's ``polygon`` is."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        front = self.params.wheelbase + self.params.front_overhang
        rear = -self.params.rear_overhang
        hw = self.params.width / 2.0
        pts = [
            (self.x + c * u - s * v, self.y + s * u + c * v)
            for u, v in ((rear, -hw), (rear, hw), (front, hw), (front, -hw))
        ]
        pts.append(pts[0])
        return np.array(pts)
