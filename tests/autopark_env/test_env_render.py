"""Rendering: rgb_array images show the lot, the ego car, its trail and the agent's path."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from autopark_env import render as render_module
from autopark_env.env import ParkingEnv


def _pixel(renderer, x, y):
    ((px, py),) = renderer._px((x, y))
    return int(round(py)), int(round(px))


def _count(img, color, tol=12):
    return int(np.sum(np.all(np.abs(img.astype(int) - color) <= tol, axis=-1)))


@pytest.mark.parametrize("kind", ["parallel", "perpendicular"])
def test_rgb_array_draws_the_scene_ego_trail_and_path(kind):
    env = ParkingEnv(
        {"kind": kind, "screen_width": 600, "screen_height": 340}, render_mode="rgb_array"
    )
    env.reset(seed=2)
    img = env.render()
    assert img.shape == (340, 600, 3) and img.dtype == np.uint8
    r = env._renderer
    # The ego's rear axle is marked white on its blue body; the slot is tinted green.
    row, col = _pixel(r, *env.vehicle.position)
    assert tuple(img[row, col]) != tuple(render_module.ASPHALT)
    assert _count(img, render_module.EGO) > 200
    slot_row, slot_col = _pixel(r, env.scene.slot.x, env.scene.slot.y)
    assert img[slot_row, slot_col, 1] > img[slot_row, slot_col, 0]
    assert _count(img, render_module.PATH) == 0
    assert _count(img, render_module.TRAIL) == 0
    for _ in range(25):
        env.step(np.array([1.0, 0.5]))
    goal = np.array(env.scene.goal)
    env.set_display_path(np.linspace(np.array(env.vehicle.rear_axle_pose), goal, 20))
    img2 = env.render()
    assert _count(img2, render_module.PATH) > 50
    assert _count(img2, render_module.TRAIL) > 20
    env.set_display_path(None)
    assert _count(env.render(), render_module.PATH) == 0
    env.close()


def test_human_mode_runs_headless(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = gym.make(
        "autopark/PerpendicularParking-v0",
        render_mode="human",
        config={"screen_width": 200, "screen_height": 120},
    )
    env.reset(seed=0)
    env.step(env.action_space.sample())
    assert env.render() is None
    env.close()


def test_render_without_mode_warns_and_returns_none():
    env = ParkingEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


@pytest.mark.parametrize("mode", ["rgb_array"])
def test_check_env_renders_without_warnings(mode):
    import warnings

    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make("autopark/Parking-v0", render_mode=mode).unwrapped)
    assert [str(w.message) for w in caught] == []


def test_lidar_perception_draws_what_the_car_perceives():
    env = ParkingEnv({"kind": "perpendicular", "perception": "lidar"}, render_mode="rgb_array")
    env.reset(seed=0)
    assert len(env._rects) > 0
    assert _count(env.render(), render_module.PERCEIVED, tol=4) > 100
    truth = ParkingEnv({"kind": "perpendicular"}, render_mode="rgb_array")
    truth.reset(seed=0)
    assert _count(truth.render(), render_module.PERCEIVED, tol=4) == 0
