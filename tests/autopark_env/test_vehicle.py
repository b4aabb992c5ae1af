"""EgoVehicle: the bicycle model against the analytic circle, actuators, highway-env semantics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from highway_env.vehicle.kinematics import Vehicle

from autopark_env.dynamics import CREEP_SPEED
from autopark_env.ego_vehicle import EgoVehicle
from autopark_env.geometry import body_center_from_pose, footprint_polygon, wrap_angle
from autopark_env.vehicle_params import DEFAULT_CAR, TPCAP_CAR


def _circle_run(params, steer, speed, dt, steps, pose=(1.0, -2.0, 0.3)):
    car = EgoVehicle(params, pose, speed=speed)
    car.steering.angle = steer
    car.act({"steering": steer, "acceleration": 0.0})
    xs = []
    for _ in range(steps):
        car.step(dt)
        xs.append(car.rear_axle_pose)
    return car, np.array(xs)


@pytest.mark.parametrize("params", [DEFAULT_CAR, TPCAP_CAR])
@pytest.mark.parametrize("steer", [0.66, 0.3, -0.45, 0.05])
@pytest.mark.parametrize("speed,dt", [(1.0, 0.05), (-0.8, 0.1), (2.5, 0.01)])
def test_constant_steering_traces_the_analytic_circle(params, steer, speed, dt):
    steer = min(steer, params.max_steer)
    x0, y0, yaw0 = (1.0, -2.0, 0.3)
    radius = params.wheelbase / math.tan(steer)  # signed: + turns left
    center = (x0 - radius * math.sin(yaw0), y0 + radius * math.cos(yaw0))
    _, poses = _circle_run(params, steer, speed, dt, 200)
    dist = np.hypot(poses[:, 0] - center[0], poses[:, 1] - center[1])
    np.testing.assert_allclose(dist, abs(radius), rtol=0, atol=1e-9)
    # The heading turns by distance / radius, and stays tangent to the circle.
    travelled = speed * dt * np.arange(1, 201)
    np.testing.assert_allclose(
        wrap_angle(poses[:, 2] - (yaw0 + travelled / radius)), 0.0, atol=1e-9
    )


def test_straight_line_forward_and_reverse():
    car = EgoVehicle(DEFAULT_CAR, (0.0, 0.0, math.pi / 2), speed=-1.0)
    for _ in range(10):
        car.step(0.1)
    x, y, yaw = car.rear_axle_pose
    assert (x, yaw) == pytest.approx((0.0, math.pi / 2), abs=1e-12)
    assert y == pytest.approx(-1.0, abs=1e-12)
    assert car.gear == -1


def test_position_is_the_body_centre_and_heading_turns_about_it():
    pose = (3.0, 4.0, 0.7)
    car = EgoVehicle(DEFAULT_CAR, pose)
    assert isinstance(car, Vehicle)
    np.testing.assert_allclose(car.position, body_center_from_pose(pose, DEFAULT_CAR)[:2])
    assert car.heading == pytest.approx(0.7)
    assert car.LENGTH == DEFAULT_CAR.length and car.WIDTH == DEFAULT_CAR.width
    center = car.position.copy()
    car.heading = -1.2
    np.testing.assert_allclose(car.position, center, atol=1e-12)
    assert car.rear_axle_pose[2] == pytest.approx(-1.2)
    car.position = (10.0, -5.0)
    np.testing.assert_allclose(car.position, (10.0, -5.0), atol=1e-12)
    d = DEFAULT_CAR.center_offset
    assert car.rear_axle_pose[0] == pytest.approx(10.0 - d * math.cos(-1.2))
    # highway-env's closed polygon is our footprint.
    ref = footprint_polygon(car.rear_axle_pose, DEFAULT_CAR)
    got = car.polygon()
    assert got.shape == (5, 2) and np.allclose(got[0], got[-1])
    assert {tuple(np.round(p, 9)) for p in got[:4]} == {tuple(np.round(p, 9)) for p in ref}


def test_steering_rate_limit_and_lag():
    car = EgoVehicle(DEFAULT_CAR, (0, 0, 0), steering_lag_s=0.0)
    car.act({"steering": DEFAULT_CAR.max_steer, "acceleration": 0.0})
    car.step(0.1)
    assert car.steering_angle == pytest.approx(DEFAULT_CAR.max_steer_rate * 0.1)
    lagged = EgoVehicle(DEFAULT_CAR, (0, 0, 0), steering_lag_s=0.5)
    lagged.act({"steering": 0.02, "acceleration": 0.0})
    lagged.step(0.1)
    # Below the rate limit, the lag takes a fraction dt / lag of the remaining error.
    assert lagged.steering_angle == pytest.approx(0.02 * 0.1 / 0.5)
    for _ in range(200):
        lagged.step(0.05)
    assert lagged.steering_angle == pytest.approx(0.02, abs=1e-6)


def test_acceleration_mode_limits_and_reversing_through_zero():
    car = EgoVehicle(DEFAULT_CAR, (0, 0, 0), speed=0.5)
    car.act({"steering": 0.0, "acceleration": -DEFAULT_CAR.max_acceleration})
    for _ in range(100):
        car.step(0.05)
    assert car.speed == pytest.approx(-DEFAULT_CAR.max_reverse_speed)
    car.act({"steering": 0.0, "acceleration": 10.0})
    for _ in range(200):
        car.step(0.05)
    assert car.speed == pytest.approx(DEFAULT_CAR.max_speed)


def test_pedal_mode_creeps_brakes_and_reverses():
    car = EgoVehicle(DEFAULT_CAR, (0, 0, 0), action_mode="pedals")
    car.act({"steering": 0.0, "accelerator": 0.0, "brake": 0.0, "gear": 1})
    for _ in range(400):
        car.step(0.05)
    # Idle creep against the rolling resistance settles just under the creep speed.
    assert 0.8 * CREEP_SPEED < car.speed < CREEP_SPEED
    assert car.rear_axle_pose[0] > 5.0
    car.act({"steering": 0.0, "accelerator": 0.0, "brake": 70.0, "gear": -1})
    for _ in range(40):
        car.step(0.05)
    assert car.speed == 0.0
    car.act({"steering": 0.0, "accelerator": 0.0, "brake": 0.0, "gear": -1})
    for _ in range(40):
        car.step(0.05)
    assert car.gear == -1 and car.speed < -0.3


def test_bad_action_mode_is_named():
    with pytest.raises(ValueError, match="action_mode"):
        EgoVehicle(DEFAULT_CAR, (0, 0, 0), action_mode="throttle")
