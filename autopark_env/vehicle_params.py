"""Vehicle geometry and limits: the one place where the car's sizes live.

Imports neither gymnasium nor highway-env, so planners and controllers can use it
without the simulator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from autopark_env.config_utils import is_number, key_names

__all__ = ["VehicleParams", "DEFAULT_CAR", "TPCAP_CAR"]


@dataclass(frozen=True)
class VehicleParams:
    """Geometry and limits of a car-like vehicle (SI units, radians).

    The reference point of every pose is the centre of the rear axle (the paper's
    point S, and TPCAP's). The body spans ``[-rear_overhang, wheelbase + front_overhang]``
    along the heading and ``[-width / 2, width / 2]`` across it.
    """

    length: float = 4.28
    """Body length, bumper to bumper [m]. Must equal the sum of wheelbase and overhangs."""
    width: float = 1.79
    """Body width, without mirrors [m]."""
    wheelbase: float = 2.64
    """Distance between the front and the rear axle [m]."""
    front_overhang: float = 0.86
    """Front axle to front bumper [m]."""
    rear_overhang: float = 0.78
    """Rear axle to rear bumper [m]."""
    max_steer: float = 0.66
    """Maximum road-wheel steering angle [rad] (about 37.8 deg)."""
    max_steer_rate: float = 0.5
    """Maximum steering rate of the road wheels [rad/s]."""
    max_speed: float = 3.0
    """Forward speed limit in the parking lot [m/s]."""
    max_reverse_speed: float = 2.0
    """Reverse speed limit [m/s] (a positive number)."""
    max_acceleration: float = 1.5
    """Largest commanded acceleration magnitude [m/s^2]."""
    max_deceleration: float = 3.0
    """Largest braking deceleration magnitude [m/s^2] (a positive number)."""
    height: float = 1.45
    """Roof height [m]; used only by the LiDAR's view of the car."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not is_number(value):
                raise ValueError(f"VehicleParams.{f.name} must be a number, got {value!r}")
            try:
                value = float(value)
            except OverflowError:  # an int beyond float range
                value = math.inf
            object.__setattr__(self, f.name, value)
            if not math.isfinite(value):
                raise ValueError(f"VehicleParams.{f.name} must be finite, got {value}")
            if f.name != "rear_overhang" and f.name != "front_overhang" and value <= 0:
                raise ValueError(f"VehicleParams.{f.name} must be > 0, got {value}")
            if value < 0:
                raise ValueError(f"VehicleParams.{f.name} must be >= 0, got {value}")
        if not 0 < self.max_steer < math.radians(80):
            raise ValueError(
                f"VehicleParams.max_steer must lie in (0, 80 deg), got {math.degrees(self.max_steer):.1f} deg"
            )
        total = self.wheelbase + self.front_overhang + self.rear_overhang
        if abs(total - self.length) > 1e-3:
            raise ValueError(
                "VehicleParams.length must equal wheelbase + front_overhang + rear_overhang "
                f"({self.wheelbase} + {self.front_overhang} + {self.rear_overhang} = {total:.3f}), "
                f"got {self.length}"
            )
        if self.width > self.length:
            raise ValueError(
                f"VehicleParams.width ({self.width}) must not exceed length ({self.length})"
            )

    # Derived quantities -------------------------------------------------------------
    @property
    def min_turning_radius(self) -> float:
        """Turning radius of the rear-axle centre at full lock [m]: wheelbase / tan(max_steer)."""
        return self.wheelbase / math.tan(self.max_steer)

    @property
    def max_curvature(self) -> float:
        """Largest path curvature of the rear-axle centre [1/m]."""
        return math.tan(self.max_steer) / self.wheelbase

    @property
    def center_offset(self) -> float:
        """Distance from the rear axle to the body centre, along the heading [m]."""
        return self.length / 2.0 - self.rear_overhang

    @property
    def outer_turning_radius(self) -> float:
        """Radius swept by the outer front corner at full lock [m] (kerb-to-kerb circle / 2)."""
        r = self.min_turning_radius
        return math.hypot(r + self.width / 2.0, self.wheelbase + self.front_overhang)

    def with_(self, **changes: float) -> VehicleParams:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    @classmethod
    def from_dict(cls, values: dict) -> VehicleParams:
        """Build from a dict, naming any unknown key."""
        if not isinstance(values, dict):
            raise ValueError(f"VehicleParams values must be a dict, got {type(values).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = key_names(k for k in values if k not in known)
        if unknown:
            raise ValueError(f"unknown VehicleParams key(s) {unknown}; known keys: {sorted(known)}")
        return cls(**values)


DEFAULT_CAR = VehicleParams()
"""A compact hatchback (VW Golf class): 4.28 m x 1.79 m, wheelbase 2.64 m, 37.8 deg lock:
rear-axle R_min = 3.40 m and a body-swept turning circle of 2 x 5.54 = 11.1 m (the
Golf's published kerb-to-kerb figure is 10.9 m)."""

TPCAP_CAR = VehicleParams(
    length=4.689,
    width=1.942,
    wheelbase=2.8,
    front_overhang=0.96,
    rear_overhang=0.929,
    max_steer=0.75,
    max_steer_rate=0.5,
    max_speed=2.5,
    max_reverse_speed=2.5,
    max_acceleration=1.0,
    max_deceleration=1.0,
)
"""The vehicle of the TPCAP 2022 competition (R_min = 2.8 / tan 0.75 = 3.006 m)."""
