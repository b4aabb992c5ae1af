"""Actuators and longitudinal plant of autopark_env.dynamics."""

import math

import pytest

from autopark_env import DEFAULT_CAR
from autopark_env.dynamics import (
    CREEP_SPEED,
    AccelerationPowertrain,
    PedalPowertrain,
    SteeringActuator,
    integrate_rear_axle,
)

DT = 0.05


def test_constant_steering_traces_the_analytic_circle():
    steer = 0.4
    radius = DEFAULT_CAR.wheelbase / math.tan(steer)
    x, y, yaw = 0.0, 0.0, 0.0
    for _ in range(300):
        x, y, yaw = integrate_rear_axle(x, y, yaw, 1.5, steer, DEFAULT_CAR.wheelbase, DT)
        # The circle's centre is (0, R) for a left turn from the origin heading +x.
        assert math.hypot(x, y - radius) == pytest.approx(radius, abs=1e-9)


def test_reverse_with_steering_turns_the_other_way():
    x, y, yaw = integrate_rear_axle(0.0, 0.0, 0.0, -1.0, 0.3, DEFAULT_CAR.wheelbase, 1.0)
    assert x < 0 and y > 0 and yaw < 0


def test_steering_respects_rate_limit_and_lag():
    act = SteeringActuator(max_angle=0.6, max_rate=0.5, lag_s=0.0)
    act.step(0.6, DT)
    assert act.angle == pytest.approx(0.5 * DT)
    for _ in range(100):
        act.step(0.6, DT)
    assert act.angle == pytest.approx(0.6)
    lagged = SteeringActuator(max_angle=0.6, max_rate=10.0, lag_s=0.2)
    lagged.step(0.1, DT)
    assert 0.0 < lagged.angle < 0.1 * 0.5  # a first-order lag covers dt/tau of the way


def _drive(pt, seconds, accel, brake, gear, v=0.0):
    for _ in range(int(seconds / DT)):
        v = pt.step(v, accel, brake, gear, DT)
    return v


def _pedals():
    c = DEFAULT_CAR
    return PedalPowertrain(
        c.max_acceleration, c.max_deceleration, c.max_speed, c.max_reverse_speed, lag_s=0.2
    )


def test_idle_creep_settles_below_creep_speed_and_brake_stops():
    pt = _pedals()
    v = _drive(pt, 20.0, 0.0, 0.0, 1)
    assert 0.5 < v < CREEP_SPEED
    assert _drive(pt, 5.0, 0.0, 70.0, 1, v) == 0.0


def test_accelerator_dead_zone_and_full_throttle():
    pt = _pedals()
    creep = _drive(pt, 20.0, 0.0, 0.0, 1)
    pt = _pedals()
    assert _drive(pt, 20.0, 90.0, 0.0, 1) == pytest.approx(creep, abs=1e-6)  # inside dead zone
    pt = _pedals()
    assert _drive(pt, 10.0, 220.0, 0.0, 1) == pytest.approx(DEFAULT_CAR.max_speed)


def test_gear_change_only_at_standstill_and_brake_never_reverses():
    pt = _pedals()
    v = _drive(pt, 5.0, 200.0, 0.0, 1)
    v = pt.step(v, 0.0, 0.0, -1, DT)
    assert pt.gear == 1 and v > 0  # the interlock refuses reverse while rolling
    v = _drive(pt, 10.0, 0.0, 70.0, -1, v)
    assert v == 0.0
    v = _drive(pt, 10.0, 0.0, 0.0, -1, v)
    assert pt.gear == -1 and -CREEP_SPEED < v < -0.5


def test_acceleration_mode_passes_through_zero_and_clips():
    pt = AccelerationPowertrain(max_speed=3.0, max_reverse_speed=2.0)
    v = 1.0
    for _ in range(200):
        v = pt.step(v, -1.0, DT)
    assert v == pytest.approx(-2.0)
