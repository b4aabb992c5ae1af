"""Path tracking in closed loop on the car's dynamics (fuzzy pedals, steering actuator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopark_env import DEFAULT_CAR
from controllers.simulation import (
    SimulationConfig,
    arc_path,
    as_polyline_path,
    join_paths,
    line_path,
    simulate_tracking,
)
from controllers.tracking import TRACKING_METHODS, PathTracker, TrackerConfig, split_at_cusps

R = 1.5 * DEFAULT_CAR.min_turning_radius
PATHS = {
    "line_forward": line_path((1.0, 2.0, 0.3), 7.0, 1),
    "line_reverse": line_path((1.0, 2.0, 0.3), 7.0, -1),
    "arc_forward": arc_path((0.0, 0.0, 0.0), R, math.radians(80), 1),
    "arc_reverse": arc_path((0.0, 0.0, math.pi), R, math.radians(-80), -1),
}
CONDITIONS = {"ideal": SimulationConfig(), "realistic": SimulationConfig.realistic()}


@pytest.mark.parametrize("condition", list(CONDITIONS))
@pytest.mark.parametrize("method", TRACKING_METHODS)
@pytest.mark.parametrize("name", list(PATHS))
def test_follows_lines_and_arcs_both_ways(name, method, condition):
    poses, dirs = PATHS[name]
    run = simulate_tracking(
        poses,
        dirs,
        DEFAULT_CAR,
        CONDITIONS[condition],
        TrackerConfig(method=method),
        rng=np.random.default_rng(3),
    )
    assert run.done
    assert np.all(np.sign(run.speed[np.abs(run.speed) > 0.05]) == dirs[0])
    assert run.max_cross_track_error < (0.03 if condition == "ideal" else 0.05)
    assert run.final_position_error < 0.05
    heading_budget = 2.0 if method == "rear_wheel_feedback" else 3.5
    assert math.degrees(run.final_heading_error) < heading_budget
    assert abs(run.speed[-1]) < 0.05


def test_recovers_from_an_offset_start():
    poses, dirs = PATHS["line_forward"]
    start = poses[0] + np.array([0.0, 0.0, 0.0])
    start[:2] += 0.3 * np.array([-math.sin(0.3), math.cos(0.3)])  # 30 cm to the left
    run = simulate_tracking(poses, dirs, DEFAULT_CAR, SimulationConfig(), start_pose=start)
    assert run.done
    assert run.cross_track_error[0] == pytest.approx(0.3, abs=1e-6)
    assert run.cross_track_error[-1] < 0.02


@pytest.mark.parametrize("condition", list(CONDITIONS))
def test_stops_at_the_cusp_to_change_gear(condition):
    cusp = np.array([4.0, 0.0, 0.0])
    poses, dirs = join_paths(
        line_path((0.0, 0.0, 0.0), 4.0, 1), arc_path(cusp, R, math.radians(50), -1)
    )
    run = simulate_tracking(
        poses, dirs, DEFAULT_CAR, CONDITIONS[condition], rng=np.random.default_rng(5)
    )
    assert run.done
    switch = int(np.argmax(run.segment == 1))
    assert switch > 0 and np.all(run.segment[switch:] == 1)
    assert abs(run.speed[switch]) < 0.05  # standing when the segment changes
    assert np.hypot(*(run.poses[switch, :2] - cusp[:2])) < 0.05
    assert np.all(run.gear[:switch] == 1) and run.gear[-1] == -1
    assert np.all(run.desired_speed[:switch] >= 0) and np.all(run.desired_speed[switch:] <= 0)
    assert run.max_cross_track_error < 0.05
    assert run.final_position_error < 0.05


def test_follows_a_jagged_polyline():
    poses, dirs = as_polyline_path(*PATHS["arc_reverse"], spacing=0.5)
    run = simulate_tracking(
        poses, dirs, DEFAULT_CAR, SimulationConfig.realistic(), rng=np.random.default_rng(7)
    )
    assert run.done
    assert run.max_cross_track_error < 0.06
    assert run.final_position_error < 0.05


def test_speed_profile_slows_for_the_end_and_stays_within_limits():
    cfg = TrackerConfig()
    tracker = PathTracker(DEFAULT_CAR, cfg)
    poses, dirs = join_paths(
        line_path((0.0, 0.0, 0.0), 6.0, 1),
        arc_path((6.0, 0.0, 0.0), DEFAULT_CAR.min_turning_radius * 1.1, math.radians(60), 1),
    )
    tracker.set_path(poses, dirs)
    seg = tracker.segments[0]
    assert np.all(seg.speed <= cfg.forward_speed + 1e-9)
    assert np.all(seg.speed >= cfg.approach_speed - 1e-9)
    assert np.all(seg.speed[seg.s > seg.length - cfg.approach_distance] == cfg.approach_speed)
    # Deceleration-limited: v^2 falls by at most 2 a ds between samples.
    dv2 = np.diff(seg.speed**2)
    assert np.all(-dv2 <= 2.0 * cfg.deceleration * np.diff(seg.s) + 1e-9)
    # Slower where the curvature jumps (the steering's rate limit) than on the straight.
    assert seg.speed.max() == pytest.approx(cfg.forward_speed)
    near_joint = (seg.s > 5.0) & (seg.s < 7.0)
    expected = cfg.steer_rate_margin * DEFAULT_CAR.max_steer_rate / 0.6  # about 0.6 rad per m
    assert seg.speed[near_joint].min() < 1.1 * expected < cfg.forward_speed


def test_split_at_cusps_repeated_and_shared_poses():
    a = line_path((0.0, 0.0, 0.0), 1.0, 1, step=0.5)  # x = 0, 0.5, 1
    b = line_path((1.0, 0.0, 0.0), 1.0, -1, step=0.5)  # x = 1, 0.5, 0
    repeated = split_at_cusps(np.vstack([a[0], b[0]]), np.concatenate([a[1], b[1]]))
    assert [len(p) for p, _ in repeated] == [3, 3] and [d for _, d in repeated] == [1, -1]
    shared = split_at_cusps(np.vstack([a[0], b[0][1:]]), np.concatenate([a[1], b[1][1:]]))
    assert [len(p) for p, _ in shared] == [3, 3]
    assert shared[0][0][-1, 0] == pytest.approx(1.0) and shared[1][0][0, 0] == pytest.approx(1.0)


def test_steering_signs_in_both_directions():
    for poses, dirs in (PATHS["arc_forward"], PATHS["arc_reverse"]):
        tracker = PathTracker(DEFAULT_CAR)
        tracker.set_path(poses, dirs)
        cmd = tracker.step(poses[0], 0.0, 0.1)
        # tan(steer) = L * direction * d yaw / d s: backing with the yaw falling steers left.
        k = (poses[5, 2] - poses[0, 2]) * dirs[0]
        assert cmd.steer > 0.0 and np.sign(k) > 0
        assert cmd.gear == dirs[0]


def test_done_latches_and_commands_zero_speed():
    poses, dirs = line_path((0.0, 0.0, 0.0), 2.0, 1)
    tracker = PathTracker(DEFAULT_CAR)
    tracker.set_path(poses, dirs)
    cmd = None
    for _ in range(5):
        cmd = tracker.step(poses[-1], 0.0, 0.1)
    assert cmd.done and cmd.desired_speed == 0.0
    assert tracker.step(poses[-1], 0.0, 0.1).done


def test_bad_input_is_rejected():
    tracker = PathTracker(DEFAULT_CAR)
    with pytest.raises(ValueError, match="before set_path"):
        tracker.step((0.0, 0.0, 0.0), 0.0, 0.1)
    with pytest.raises(ValueError, match="shape"):
        tracker.set_path(np.zeros((5, 2)), np.ones(5))
    with pytest.raises(ValueError, match="directions"):
        tracker.set_path(np.zeros((5, 3)), np.zeros(5))
    with pytest.raises(ValueError, match="method"):
        TrackerConfig(method="stanley")
    with pytest.raises(ValueError, match="approach_speed"):
        TrackerConfig(approach_speed=2.0)
    with pytest.raises(ValueError, match="multiple"):
        SimulationConfig(control_dt=0.12)


def test_plot_control_surfaces(tmp_path):
    from controllers.plots import plot_control_surfaces

    files = plot_control_surfaces(tmp_path)
    assert sorted(f.name for f in files) == ["accelerator_surface.png", "brake_surface.png"]
    for f in files:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 10_000


def test_a_path_taken_over_rolling_sets_off_without_waiting_for_the_wheels():
    poses, dirs = line_path((0.0, 0.0, 0.0), 4.0, 1)
    first = {}
    for wait in (True, False):
        tracker = PathTracker(DEFAULT_CAR)
        tracker.set_path(poses, dirs, initial_steer=0.3, wait_for_steer=wait)
        first[wait] = tracker.step(poses[0], 0.5, 0.1).desired_speed
    # Standing start: hold until the wheels could have turned; rolling: drive on at once.
    assert first[True] == 0.0 and first[False] > 0.0


def _standing_steps(config: TrackerConfig, initial_steer: float) -> int:
    """Steps the tracker stands at the start of an arc at full lock, the wheels at
    ``initial_steer``."""
    poses, dirs = arc_path((0.0, 0.0, 0.0), DEFAULT_CAR.min_turning_radius, math.radians(30), 1)
    tracker = PathTracker(DEFAULT_CAR, config)
    tracker.set_path(poses, dirs, initial_steer=initial_steer)
    for i in range(200):
        if tracker.step(poses[0], 0.0, 0.1).desired_speed != 0.0:
            return i
    raise AssertionError("the tracker never set off")


def test_the_wait_for_the_wheels_follows_its_tolerance_and_settling_time():
    lock = -DEFAULT_CAR.max_steer  # from full lock the other way: a 2.4 s turn at 0.5 rad/s
    default = _standing_steps(TrackerConfig(), lock)
    tight = _standing_steps(TrackerConfig(steer_wait_tolerance=0.005, steer_wait_max_s=9.0), lock)
    settled = _standing_steps(
        TrackerConfig(steer_wait_tolerance=0.005, steer_settle_s=0.3, steer_wait_max_s=9.0), lock
    )
    capped = _standing_steps(TrackerConfig(steer_wait_tolerance=0.005, steer_wait_max_s=1.0), lock)
    # The modelled wheels turn 0.05 rad per step: within 0.03 rad a step before 0.005.
    assert tight == default + 1
    assert settled == tight + 3  # 0.3 s at 0.1 s a step
    assert capped == 10  # 1 s, then it goes whatever the wheels
    with pytest.raises(ValueError, match="steer_settle_s"):
        TrackerConfig(steer_settle_s=-1.0)
