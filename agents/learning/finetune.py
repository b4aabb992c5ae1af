"""RL from a clone: SAC + HER whose actor starts as a behaviour-cloning policy.

A clone's actor with a fresh critic does not survive stock SAC's first updates: the
random critic's gradients move the actor off the manoeuvre before the critic has learned
anything, SAC's entropy coefficient (initially 1) pays the actor to be random, and the
clone's ``log_std`` head was never trained (a standard deviation near 1 before the tanh,
so sampled actions are mostly noise). Stock SB3 warms up with uniform random actions,
which a parking manoeuvre never survives either. So a ``sac-her-demo`` run
(:func:`agents.learning.rl.train_rl`) does, before ``learn``:

1. :func:`start_from_clone`: the clone's actor weights and input statistics, in the actor
   and the critics' feature extractors (the same inputs), and the ``log_std`` head set to
   ``initial_action_std`` everywhere (weights 0);
2. :func:`prefill_replay_buffer`: ``prefill_episodes`` episodes driven by that policy
   (stochastic, as SAC explores) into the HER replay buffer, instead of random driving;
3. :class:`CriticWarmup`: ``critic_warmup_steps`` gradient steps with the actor frozen, so
   the critic first learns the clone's values;

then training with the behaviour-cloning term that keeps the actor near the clone
(:mod:`agents.learning.sac_bc`: without it the actor leaves the manoeuvre within 500
updates, git tag ``rl-from-clone-collapse``). The entries are ``sac-her-demo``'s in
:data:`agents.learning.hyperparams.HYPERPARAMS`; the policy's architecture is the clone's
(:func:`clone_policy_kwargs`).
"""

from __future__ import annotations

import copy
import math
import os
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

from agents.policies.features import EgoFrameFeatures
from agents.policies.sb3 import load_model

__all__ = [
    "CriticWarmup",
    "clone_policy_kwargs",
    "prefill_replay_buffer",
    "start_from_clone",
]


def clone_policy_kwargs(source_path: str | os.PathLike, trust: bool = False) -> dict[str, Any]:
    """The policy keyword arguments of the model at ``source_path`` (network sizes, feature
    extractor and its arguments), the goal read from ``desired_goal`` for HER
    (:class:`~agents.policies.features.EgoFrameFeatures` ``goal_from_desired``)."""
    source = load_model(source_path, trust=trust)
    kwargs = copy.deepcopy(dict(source.policy_kwargs))
    kwargs.pop("use_sde", None)
    if kwargs.get("features_extractor_class") is EgoFrameFeatures:
        extractor = dict(kwargs.get("features_extractor_kwargs") or {})
        extractor["goal_from_desired"] = True
        kwargs["features_extractor_kwargs"] = extractor
    return kwargs


def start_from_clone(
    model, source_path: str | os.PathLike, initial_action_std: float, trust: bool = False
) -> None:
    """Copy the clone's actor into ``model`` (SAC/TQC), its input statistics into the
    critics' extractors, and set the actor's ``log_std`` head to ``initial_action_std``
    (the standard deviation before the tanh squashing, for every state)."""
    if not (math.isfinite(initial_action_std) and 0.0 < initial_action_std <= 1.0):
        raise ValueError(f"initial_action_std must lie in (0, 1], got {initial_action_std!r}")
    if getattr(model, "actor", None) is None:
        raise ValueError("start_from_clone needs an off-policy model with an actor (SAC/TQC)")
    source = load_model(source_path, trust=trust)
    if not hasattr(source, "actor"):
        raise ValueError(f"{source_path}: a PPO policy cannot start an off-policy actor")
    try:
        model.actor.load_state_dict(source.actor.state_dict())
    except RuntimeError as exc:
        raise ValueError(f"{source_path}: actor does not match ({exc})") from None
    statistics = model.actor.features_extractor.state_dict()
    with torch.no_grad():
        for critic in (model.critic, model.critic_target):
            if isinstance(critic.features_extractor, EgoFrameFeatures):
                critic.features_extractor.load_state_dict(statistics)
        model.actor.log_std.weight.zero_()
        model.actor.log_std.bias.fill_(math.log(initial_action_std))


def prefill_replay_buffer(model, episodes: int) -> int:
    """Drive ``episodes`` whole episodes with ``model``'s own stochastic policy on its
    (single) training env into its replay buffer, the transitions stored as SB3 stores
    them (scaled actions, the terminal observation of a finished episode as its next
    observation). Returns the number of steps; the env is left at a fresh episode."""
    if episodes < 0:
        raise ValueError(f"prefill episodes must be >= 0, got {episodes}")
    env = model.get_env()
    if env.num_envs != 1:
        raise ValueError(f"prefill drives one training env, got {env.num_envs}")
    obs = env.reset()
    steps = finished = 0
    while finished < episodes:
        action, _ = model.predict(obs, deterministic=False)
        new_obs, rewards, dones, infos = env.step(action)
        next_obs = copy.deepcopy(new_obs)
        for i, done in enumerate(dones):
            if done and infos[i].get("terminal_observation") is not None:
                for key in next_obs:
                    next_obs[key][i] = infos[i]["terminal_observation"][key]
        model.replay_buffer.add(
            obs, next_obs, model.policy.scale_action(action), rewards, dones, infos
        )
        obs = new_obs
        steps += 1
        finished += int(np.count_nonzero(dones))
    return steps


class CriticWarmup(BaseCallback):
    """At the start of ``learn``: ``gradient_steps`` updates with the actor frozen, so the
    critic learns the prefilled clone's values before they steer the actor."""

    def __init__(self, gradient_steps: int) -> None:
        super().__init__()
        if gradient_steps < 0:
            raise ValueError(f"critic_warmup_steps must be >= 0, got {gradient_steps}")
        self.gradient_steps = int(gradient_steps)

    def _on_training_start(self) -> None:
        if not self.gradient_steps:
            return
        actor = self.model.actor
        for p in actor.parameters():
            p.requires_grad_(False)
        try:
            self.model.train(gradient_steps=self.gradient_steps, batch_size=self.model.batch_size)
        finally:
            for p in actor.parameters():
                p.requires_grad_(True)

    def _on_step(self) -> bool:
        return True
