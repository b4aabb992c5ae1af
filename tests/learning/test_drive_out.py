"""Drive-out starts: the path out of the slot, the wrapper's starts, the curriculum's levels."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import autopark_env  # noqa: F401  (registers the ids)
from agents.learning.curriculum import DRIVE_OUT_LADDER, Curriculum, level_overrides
from agents.learning.drive_out import DriveOutStarts, drive_out_path
from autopark_env.config import EnvConfig
from planners.slot_geometry import parallel_exit, perpendicular_exit

IDS = ("autopark/ParallelParking-v0", "autopark/PerpendicularParking-v0")
CONFIG = {"perception": "ground_truth", "action_mode": "acceleration"}


@pytest.mark.parametrize("env_id", IDS)
def test_the_path_runs_from_the_goal_to_the_papers_e_and_is_free(env_id):
    env = gym.make(env_id, config=CONFIG).unwrapped
    for seed in range(3):
        env.reset(seed=seed)
        vehicle = env.config.vehicle
        poses, distance = drive_out_path(env.scene, vehicle)
        exit_ = (parallel_exit if env.scene.kind == "parallel" else perpendicular_exit)(
            env.scene.slot, vehicle
        )
        assert poses[0] == pytest.approx(env.scene.goal)
        # E: the paper's start point less its last straight of one car length.
        kappa, length = exit_.segments[-1]
        assert kappa == 0.0 and length == pytest.approx(vehicle.length)
        heading = np.array([np.cos(exit_.start[2]), np.sin(exit_.start[2])])
        assert poses[-1][:2] == pytest.approx(exit_.start[:2] - length * heading, abs=1e-9)
        assert poses[-1][2] == pytest.approx(exit_.start[2], abs=1e-9)
        # It passes through S, and the distance is the rear axle's, spaced <= 5 cm.
        assert np.min(np.linalg.norm(poses[:, :2] - exit_.park[:2], axis=1)) < 1e-9
        steps = np.diff(distance)
        assert distance[0] == 0.0 and np.all(steps > 0) and np.all(steps <= 0.05 + 1e-9)
        assert all(env.pose_is_free(p) for p in poses[::10])


def test_starts_lie_in_the_share_asked_for_and_repeat_with_the_seed():
    env = DriveOutStarts(gym.make(IDS[0], config=CONFIG), (0.4, 0.6))
    starts = []
    for seed in (0, 1, 0):
        obs, info = env.reset(seed=seed)
        base = env.unwrapped
        poses, distance = drive_out_path(base.scene, base.config.vehicle)
        i = int(np.argmin(np.linalg.norm(poses - np.asarray(base.scene.start), axis=1)))
        assert poses[i] == pytest.approx(base.scene.start)
        assert 0.4 * distance[-1] - 0.05 <= distance[i] <= 0.6 * distance[-1]
        assert base.rear_axle_pose == pytest.approx(base.scene.start)
        assert env.observation_space.contains(obs) and not info["is_success"]
        starts.append(base.scene.start)
    assert starts[0] == starts[2] and starts[0] != starts[1]
    # None: the env's own start, the same draw as without the wrapper.
    env.set_drive_out(None)
    env.reset(seed=5)
    plain = gym.make(IDS[0], config=CONFIG)
    plain.reset(seed=5)
    assert env.unwrapped.scene.start == plain.unwrapped.scene.start


def test_a_start_that_touches_backs_off_toward_the_goal():
    env = DriveOutStarts(gym.make(IDS[0], config=CONFIG), (1.0, 1.0))
    env.reset(seed=0)
    base = env.unwrapped
    goal = np.asarray(base.scene.goal)
    poses, distance = drive_out_path(base.scene, base.config.vehicle)
    near = {tuple(p) for p, d in zip(poses, distance, strict=True) if d <= 1.0}
    base.pose_is_free = lambda pose: tuple(pose) in near  # everything beyond 1 m "touches"
    env.reset(seed=0)
    i = int(np.argmin(np.linalg.norm(poses - np.asarray(base.scene.start), axis=1)))
    assert 0.75 <= distance[i] <= 1.0
    assert np.linalg.norm(np.asarray(base.scene.start[:2]) - goal[:2]) <= 1.0


def test_bad_shares_and_kinds_are_value_errors():
    env = DriveOutStarts(gym.make(IDS[0], config=CONFIG))
    for bad in ((0.5,), (0.6, 0.4), (-0.1, 0.5), (0.2, 1.5)):
        with pytest.raises(ValueError, match="drive-out share"):
            env.set_drive_out(bad)
    angled = gym.make(IDS[1], config={**CONFIG, "scene": {"angled": True}}).unwrapped
    angled.reset(seed=0)
    with pytest.raises(ValueError, match="not 'angled'"):
        drive_out_path(angled.scene, angled.config.vehicle)


def test_the_curriculum_sets_the_wrapped_training_envs_starts_level_by_level(tmp_path):
    from agents.learning.envs import make_vec_env

    envs = make_vec_env(IDS[0], CONFIG, 1, seed=0, monitor_dir=None, drive_out=True)
    try:
        cb = Curriculum(EnvConfig.from_dict(CONFIG), tmp_path, DRIVE_OUT_LADDER, window=1)
        cb.model = type("M", (), {"get_env": lambda self: envs, "logger": _Logger()})()
        cb.num_timesteps = 0
        cb._on_training_start()
        wrapper = envs.envs[0].get_wrapper_attr("set_drive_out").__self__
        assert wrapper.share == DRIVE_OUT_LADDER[0].drive_out
        envs.reset()
        base = envs.envs[0].unwrapped
        poses, distance = drive_out_path(base.scene, base.config.vehicle)
        i = int(np.argmin(np.linalg.norm(poses - np.asarray(base.scene.start), axis=1)))
        lo, hi = DRIVE_OUT_LADDER[0].drive_out
        assert lo * distance[-1] - 0.05 <= distance[i] <= hi * distance[-1]
        for _ in range(len(DRIVE_OUT_LADDER) - 1):
            cb.locals = {"dones": [True], "infos": [{"is_success": True}]}
            cb._on_step()
        assert cb.at_last_level and wrapper.share is None  # the env's own starts
        assert level_overrides(EnvConfig(), DRIVE_OUT_LADDER[-1])["success_position_m"] == 0.2
    finally:
        envs.close()


class _Logger:
    def record(self, *a):
        pass
