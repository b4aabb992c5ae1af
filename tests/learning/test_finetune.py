"""agents/learning/finetune.py: SAC + HER started from a clone's actor."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from agents.learning.envs import make_env_config, make_vec_env
from agents.learning.finetune import (
    CriticWarmup,
    clone_policy_kwargs,
    prefill_replay_buffer,
    start_from_clone,
)
from agents.learning.hyperparams import get_hyperparams
from agents.learning.rl import build_model
from agents.policies.features import EgoFrameFeatures
from agents.policies.sb3 import load_model, save_model

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ENV_ID = "autopark/PerpendicularParking-v0"
CLONE_KWARGS = {
    "net_arch": [16, 16],
    "features_extractor_class": EgoFrameFeatures,
    "features_extractor_kwargs": {"rectangles": 0},
}


def _env():
    return make_vec_env(ENV_ID, make_env_config(), 1, 0, None, 12)


def _model(env, policy_kwargs, **overrides):
    params = get_hyperparams(
        "sac-her", ENV_ID, {"policy_kwargs": policy_kwargs, "batch_size": 8, **overrides}
    )
    return build_model("sac-her", env, params, seed=0)


@pytest.fixture(scope="module")
def clone_file(tmp_path_factory):
    """A saved 'clone': a small SAC actor whose input statistics are not the identity."""
    env = _env()
    clone = _model(env, CLONE_KWARGS)
    with torch.no_grad():
        extractor = clone.actor.features_extractor
        extractor.mean.copy_(torch.linspace(-1.0, 1.0, extractor.mean.numel()))
        extractor.std.copy_(torch.linspace(0.5, 2.0, extractor.std.numel()))
    path = save_model(clone, tmp_path_factory.mktemp("clone") / "clone.zip")
    env.close()
    return path


def test_the_started_actor_drives_as_the_clone_with_the_chosen_spread(clone_file):
    kwargs = clone_policy_kwargs(clone_file)
    assert kwargs["net_arch"] == [16, 16]
    assert kwargs["features_extractor_kwargs"] == {"rectangles": 0, "goal_from_desired": True}
    env = _env()
    model = _model(env, kwargs)
    clone = load_model(clone_file)
    start_from_clone(model, clone_file, initial_action_std=0.1)
    obs = env.reset()
    a_model, _ = model.predict(obs, deterministic=True)
    a_clone, _ = clone.predict(obs, deterministic=True)
    np.testing.assert_allclose(a_model, a_clone, atol=1e-5)
    # The critics read the same, standardised inputs.
    for critic in (model.critic, model.critic_target):
        assert torch.equal(critic.features_extractor.std, clone.actor.features_extractor.std)
    _, log_std, _ = model.actor.get_action_dist_params(model.policy.obs_to_tensor(obs)[0])
    assert torch.allclose(log_std, torch.full_like(log_std, math.log(0.1)))
    with pytest.raises(ValueError, match="initial_action_std"):
        start_from_clone(model, clone_file, initial_action_std=0.0)
    env.close()


def test_prefill_stores_whole_episodes_and_the_warmup_trains_only_the_critic(clone_file):
    env = _env()
    model = _model(env, clone_policy_kwargs(clone_file), learning_starts=0)
    start_from_clone(model, clone_file, initial_action_std=0.1)
    steps = prefill_replay_buffer(model, episodes=3)
    assert steps >= 3 and model.replay_buffer.size() == steps
    actor = [p.detach().clone() for p in model.actor.parameters()]
    critic = [p.detach().clone() for p in model.critic.parameters()]
    warmup = CriticWarmup(gradient_steps=5)
    model.learn(total_timesteps=1, callback=warmup)  # the warm-up runs at the start
    assert model._n_updates >= 5
    assert all(p.requires_grad for p in model.actor.parameters())
    moved = [not torch.equal(a, b) for a, b in zip(critic, model.critic.parameters(), strict=True)]
    assert any(moved)
    # One step of learn updates the actor once after the warm-up; the warm-up alone not.
    frozen = _model(env, clone_policy_kwargs(clone_file), learning_starts=0)
    start_from_clone(frozen, clone_file, initial_action_std=0.1)
    prefill_replay_buffer(frozen, episodes=2)
    before = [p.detach().clone() for p in frozen.actor.parameters()]
    frozen.learning_starts = 10**9  # no update of learn's own
    frozen.learn(total_timesteps=1, callback=CriticWarmup(4))
    assert all(torch.equal(a, b) for a, b in zip(before, frozen.actor.parameters(), strict=True))
    assert any(not torch.equal(a, b) for a, b in zip(actor, model.actor.parameters(), strict=True))
    env.close()


def test_finetune_entries_apply_to_off_policy_algorithms_only():
    params = get_hyperparams("tqc-her", ENV_ID, finetune=True)
    assert params["learning_starts"] == 0 and params["critic_warmup_steps"] == 5_000
    with pytest.raises(ValueError, match="SAC/TQC"):
        get_hyperparams("ppo", ENV_ID, finetune=True)
    with pytest.raises(ValueError, match="prefill episodes"):
        prefill_replay_buffer(None, episodes=-1)
