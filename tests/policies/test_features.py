"""agents/policies/features.py: the ego-frame input of the learned policies, the goal rays."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import autopark_env  # noqa: F401
from agents.learning.bc import build_bc_model
from agents.learning.envs import make_vec_env
from agents.policies.features import (
    EGO_FRAME_START,
    EgoFrameFeatures,
    goal_ray_distances,
    set_feature_statistics,
)
from agents.policies.sb3 import load_model, save_model

ENV_ID = "autopark/ParallelParking-v0"
BASE = {"start": "near", "perception": "ground_truth"}

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_goal_rays_agree_with_shapely():
    shapely = pytest.importorskip("shapely.geometry")
    env = gym.make(ENV_ID, config=BASE)
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        o = obs["observation"]
        rays = goal_ray_distances(torch.as_tensor(o[None]), 8).numpy()[0]
        gx, gy, gc, gs = (float(v) for v in o[8:12])
        heading = np.arctan2(gs, gc)
        polys = []
        for r in o[12:].reshape(-1, 7):
            if r[6] < 0.5:
                continue
            u, v = np.array([r[2], r[3]]), np.array([-r[3], r[2]])
            corners = [
                np.array([r[0], r[1]]) + a * r[4] / 2 * u + b * r[5] / 2 * v
                for a, b in ((1, 1), (1, -1), (-1, -1), (-1, 1))
            ]
            polys.append(shapely.Polygon(corners))
        start = shapely.Point(gx, gy)
        for k in range(8):
            a = heading + 2 * np.pi * k / 8
            ray = shapely.LineString([(gx, gy), (gx + np.cos(a), gy + np.sin(a))])
            hits = [start.distance(ray.intersection(p)) for p in polys if ray.intersects(p)]
            assert rays[k] == pytest.approx(min(hits, default=1.0), abs=1e-5)
        assert rays.min() < 0.5  # something bounds the slot
    env.close()


def test_ego_frame_features_ignore_the_world_frame_and_survive_a_reload(tmp_path):
    vec = make_vec_env(ENV_ID, {**BASE, "action_mode": "acceleration"}, 1, 0)
    model = build_bc_model(
        "sac-her", vec, {"net_arch": [32, 32], "features_extractor_class": EgoFrameFeatures}
    )
    env = gym.make(ENV_ID, config=BASE)
    obs, _ = env.reset(seed=4)
    rows = []
    for _ in range(30):
        rows.append(obs["observation"])
        obs, *_ = env.step(env.action_space.sample())
    assert set_feature_statistics(model, np.stack(rows)) == 3  # actor + 2 critics' copies
    extractor = model.actor.features_extractor
    assert float(extractor.std.min()) >= 0.0099 and float(extractor.mean.abs().sum()) > 0
    # Moving the whole scene (world-frame pose and goals) changes nothing the policy sees.
    moved = {k: v.copy() for k, v in obs.items()}
    moved["observation"][:2] += 3.0
    moved["achieved_goal"][:2] += 3.0
    moved["desired_goal"][:2] += 3.0
    a, _ = model.predict(obs, deterministic=True)
    b, _ = model.predict(moved, deterministic=True)
    np.testing.assert_array_equal(a, b)
    # ... and an ego-frame entry does change it.
    nudged = {k: v.copy() for k, v in obs.items()}
    nudged["observation"][EGO_FRAME_START + 4] += 0.5  # goal dx in the ego frame
    c, _ = model.predict(nudged, deterministic=True)
    assert not np.allclose(a, c)
    save_model(model, tmp_path / "m.zip")
    again = load_model(tmp_path / "m.zip")
    np.testing.assert_allclose(again.actor.features_extractor.mean, extractor.mean)
    np.testing.assert_allclose(again.predict(obs, deterministic=True)[0], a, atol=1e-6)
    env.close()
    vec.close()
    with pytest.raises(ValueError, match="shape"):
        set_feature_statistics(model, np.zeros(5))


def test_ego_frame_features_keep_the_nearest_rectangles_only():
    env = gym.make(ENV_ID, config=BASE)
    space = env.observation_space
    full = EgoFrameFeatures(space)
    four = EgoFrameFeatures(space, rectangles=4)
    assert full.features_dim == space["observation"].shape[0] - EGO_FRAME_START
    assert four.features_dim == 8 + 4 * 7
    obs, _ = env.reset(seed=2)
    batch = {k: torch.as_tensor(v[None]) for k, v in obs.items()}
    np.testing.assert_allclose(four(batch).numpy()[0], obs["observation"][4 : 12 + 28])
    with pytest.raises(ValueError, match="rectangles must lie in"):
        EgoFrameFeatures(space, rectangles=13)
    with pytest.raises(ValueError, match="Dict observation space"):
        EgoFrameFeatures(space["observation"])
    env.close()


def test_the_goal_from_desired_goal_is_the_observed_one_and_follows_a_relabelled_goal():
    # HER stores the observation of the episode's goal beside a relabelled desired_goal:
    # with goal_from_desired the policy reads the relabelled one, the layout's way.
    env = gym.make(ENV_ID, config={**BASE, "localization_noise_m": 0.05})
    obs, _ = env.reset(seed=3)
    obs, *_ = env.step(env.action_space.sample())
    space = env.observation_space
    env.close()
    batch = {k: torch.as_tensor(v[None]) for k, v in obs.items()}
    plain = EgoFrameFeatures(space)
    her = EgoFrameFeatures(space, goal_from_desired=True)
    assert torch.allclose(her(batch), plain(batch), atol=1e-5)
    # The achieved goal as desired goal: the goal is where the car stands.
    batch["desired_goal"] = batch["achieved_goal"]
    ego_goal = her(batch)[0, 8 - EGO_FRAME_START : 12 - EGO_FRAME_START]
    assert torch.allclose(ego_goal, torch.tensor([0.0, 0.0, 1.0, 0.0]), atol=1e-6)
    assert not torch.allclose(her(batch), plain(batch), atol=1e-3)
    with pytest.raises(ValueError, match="goal_from_desired"):
        EgoFrameFeatures(space, goal_from_desired=1)
