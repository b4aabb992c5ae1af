"""``perception="scan"``: the LiDAR's scans for an agent that perceives them itself.

The env runs no pipeline: no rectangles, no detected slot, no goal (``goal_source="none"``
by default); the scans are the same as with ``perception="lidar"``, and so is every action
of the expert, which reads only the scans, its pose, speed and steering.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import autopark_env  # noqa: F401  (registers the envs)
from agents.evaluation.runner import REALISTIC_IMPERFECTIONS
from agents.policies.expert import ExpertAgent
from autopark_env.config import EnvConfig
from autopark_env.reward import is_placeholder_goal

PERP = "autopark/PerpendicularParking-v0"
PARALLEL = "autopark/ParallelParking-v0"


def test_scan_perception_needs_the_scans_exposed_and_has_no_goal_by_default():
    with pytest.raises(ValueError, match="perception='scan'.*expose_scan"):
        EnvConfig(perception="scan")
    cfg = EnvConfig(perception="scan", expose_scan="info")
    assert cfg.resolved_goal_source == "none"
    assert cfg.uses_lidar
    scene = EnvConfig(perception="scan", expose_scan="info", goal_source="scene")
    assert scene.resolved_goal_source == "scene"


def test_the_observation_holds_the_scan_and_no_rectangles_no_slot_no_goal():
    env = gym.make(
        PERP, config={"perception": "scan", "expose_scan": "observation", "start": "search"}
    )
    obs, info = env.reset(seed=1_000_000)
    assert "goal_detected" not in obs
    layout = env.unwrapped.layout
    for _ in range(30):
        obs, reward, _, _, info = env.step(np.array([0.3, 0.0], dtype=np.float32))
        rects = obs["observation"][layout.rect_offset :]
        assert not rects.any()
        assert is_placeholder_goal(obs["desired_goal"])
        assert reward == env.unwrapped._reward.placeholder_reward
        assert info["detected_slot"] is None and info["perceived_goal"] is None
        assert info["slot_in_goal_frame"] is None
    # The scan is there, with its classes.
    rows = obs["lidar"]
    assert (rows[:, 4] > 0).sum() > 10_000
    env.close()


@pytest.mark.parametrize("env_id", [PERP, PARALLEL])
def test_the_scans_and_the_experts_actions_are_those_of_lidar_perception(env_id):
    base = {"start": "search", **REALISTIC_IMPERFECTIONS}
    actions, scans = {}, {}
    for perception in ("lidar", "scan"):
        agent = ExpertAgent(base)
        config = {**base, **agent.env_overrides, "perception": perception}
        env = gym.make(env_id, config=config)
        obs, _ = env.reset(seed=1_000_001)
        agent.reset(1_000_001)
        got = []
        for _ in range(120):
            action, _ = agent.predict(obs)
            got.append(action)
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
        actions[perception], scans[perception] = np.array(got), obs["lidar"]
        env.close()
    np.testing.assert_array_equal(actions["scan"], actions["lidar"])
    np.testing.assert_array_equal(scans["scan"], scans["lidar"])
    # The expert drove: it did not stand for 120 steps.
    assert np.abs(actions["scan"][:, 0]).max() > 0.0
