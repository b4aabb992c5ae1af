"""SAC with a behaviour-cloning term in the actor loss: RL from a clone that stays a driver.

Stock SAC started from a DAgger clone (:mod:`agents.learning.finetune`) leaves the manoeuvre
within 500 updates: its actor climbs a critic learned from one narrow policy's data, to
actions that data never showed (``docs/experiments.md``, "RL on the HER-correct reward").
:class:`SACBC` adds to SAC's actor loss a pull toward a frozen demonstrator's action, as
TD3+BC does (Fujimoto & Gu 2021, eq. 3) but with SAC's loss left as it is::

    actor_loss = mean(ent_coef * log_pi - Q(s, a_pi))
                 + bc_weight * mean|Q(s, a_pi)| * mean ||tanh(mu(s)) - a_demo(s)||^2

- ``mean|Q|`` (detached) scales the pull to the critic's values, as TD3+BC's
  ``lambda / mean|Q|``, so ``bc_weight`` does not depend on the reward's scale (``bc_weight``
  is TD3+BC's ``1 / alpha``: its 2.5 is 0.4 here); ``bc_weight=0`` is SAC's loss exactly.
- ``tanh(mu(s))`` is the actor's deterministic action (what ``predict`` and the evaluator
  drive with); the pull on it leaves the spread to SAC's entropy term.
- The demonstrator is the frozen clone itself (:meth:`SACBC.set_demonstrator`), asked on the
  states of each replay batch, HER's relabelled goals included: it labels every state the
  actor is trained on, needs no dataset, and costs one forward pass. The teacher's labels
  (Hybrid A*) would be better where the clone errs but cost a plan per state.
- No Q-filter (Nair et al. 2018: clone only where ``Q(s, a_demo) > Q(s, pi(s))``): that trusts
  the critic exactly where the measured collapse shows it wrong, off the demonstrations.

The critic's update is SAC's. The actor and the saved model are SAC's: a model file of an
:class:`SACBC` is a ``sac-her`` one (:func:`agents.policies.sb3.save_model`).
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import SAC
from stable_baselines3.common.utils import polyak_update

__all__ = ["SACBC", "actor_loss_with_bc"]


def actor_loss_with_bc(
    log_prob: th.Tensor,
    min_qf_pi: th.Tensor,
    policy_actions: th.Tensor,
    demo_actions: th.Tensor,
    ent_coef: th.Tensor | float,
    bc_weight: float,
) -> tuple[th.Tensor, th.Tensor]:
    """SAC's actor loss plus the behaviour-cloning term; returns ``(loss, bc)``.

    :param log_prob: shape (B, 1), log-probability of the sampled actions ``a_pi``
    :param min_qf_pi: shape (B, 1), the smallest of the critics' ``Q(s, a_pi)``
    :param policy_actions: shape (B, A), the actor's deterministic actions (scaled to [-1, 1])
    :param demo_actions: shape (B, A), the demonstrator's actions on the same states
    :param ent_coef: SAC's entropy coefficient (detached)
    :param bc_weight: weight of ``bc`` relative to ``mean|Q|`` (0: SAC's loss)
    :return: the loss, and ``bc``: the mean squared distance ``||policy - demo||^2`` (summed
        over the action's entries)
    """
    sac_loss = (ent_coef * log_prob - min_qf_pi).mean()
    bc = (policy_actions - demo_actions.detach()).pow(2).sum(dim=1).mean()
    if bc_weight == 0.0:
        return sac_loss, bc.detach()
    return sac_loss + bc_weight * min_qf_pi.detach().abs().mean() * bc, bc.detach()


class SACBC(SAC):
    """SB3's SAC whose actor loss holds a behaviour-cloning term (:func:`actor_loss_with_bc`).

    :param bc_weight: weight of the pull toward the demonstrator's action, relative to the
        critic's mean ``|Q|`` (TD3+BC's ``1 / alpha``; 0: SAC)
    :param kwargs: SAC's arguments (``use_sde`` is not supported)

    Call :meth:`set_demonstrator` before training with ``bc_weight > 0``.
    """

    def __init__(self, *args: Any, bc_weight: float = 0.4, **kwargs: Any) -> None:
        if isinstance(bc_weight, bool) or not isinstance(bc_weight, (int, float)):
            raise ValueError(f"bc_weight must be a number >= 0, got {bc_weight!r}")
        if not (math.isfinite(bc_weight) and bc_weight >= 0.0):
            raise ValueError(f"bc_weight must be a finite number >= 0, got {bc_weight!r}")
        if kwargs.get("use_sde"):
            raise ValueError("use_sde is not supported by SACBC (the clone's actor has no gSDE)")
        self.bc_weight = float(bc_weight)
        self.demonstrator: th.nn.Module | None = None
        super().__init__(*args, **kwargs)

    def set_demonstrator(self, actor: th.nn.Module) -> None:
        """Keep a frozen copy of ``actor`` (an SB3 SAC actor of the same spaces, whose
        ``forward(obs, deterministic=True)`` gives scaled actions) as the demonstrator."""
        demonstrator = copy.deepcopy(actor).to(self.device)
        demonstrator.set_training_mode(False)
        for p in demonstrator.parameters():
            p.requires_grad_(False)
        self.demonstrator = demonstrator

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        # SB3's SAC.train (stable-baselines3 2.x), the actor loss replaced; no gSDE.
        if self.bc_weight > 0.0 and self.demonstrator is None:
            raise ValueError("SACBC with bc_weight > 0 needs set_demonstrator() before training")
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers += [self.ent_coef_optimizer]
        self._update_learning_rate(optimizers)

        ent_coef_losses, ent_coefs = [], []
        actor_losses, critic_losses, bc_losses = [], [], []

        for gradient_step in range(gradient_steps):
            replay_data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = replay_data.discounts if replay_data.discounts is not None else self.gamma

            # actor.action_log_prob, split to keep the deterministic action tanh(mu)
            mean_actions, log_std, kwargs = self.actor.get_action_dist_params(
                replay_data.observations
            )
            actions_pi, log_prob = self.actor.action_dist.log_prob_from_params(
                mean_actions, log_std, **kwargs
            )
            log_prob = log_prob.reshape(-1, 1)

            ent_coef_loss = None
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                ent_coef = th.exp(self.log_ent_coef.detach())
                assert isinstance(self.target_entropy, float)
                ent_coef_loss = -(
                    self.log_ent_coef * (log_prob + self.target_entropy).detach()
                ).mean()
                ent_coef_losses.append(ent_coef_loss.item())
            else:
                ent_coef = self.ent_coef_tensor
            ent_coefs.append(ent_coef.item())
            if ent_coef_loss is not None and self.ent_coef_optimizer is not None:
                self.ent_coef_optimizer.zero_grad()
                ent_coef_loss.backward()
                self.ent_coef_optimizer.step()

            with th.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(
                    replay_data.next_observations
                )
                next_q_values = th.cat(
                    self.critic_target(replay_data.next_observations, next_actions), dim=1
                )
                next_q_values, _ = th.min(next_q_values, dim=1, keepdim=True)
                next_q_values = next_q_values - ent_coef * next_log_prob.reshape(-1, 1)
                target_q_values = (
                    replay_data.rewards + (1 - replay_data.dones) * discounts * next_q_values
                )

            current_q_values = self.critic(replay_data.observations, replay_data.actions)
            critic_loss = 0.5 * sum(
                F.mse_loss(current_q, target_q_values) for current_q in current_q_values
            )
            assert isinstance(critic_loss, th.Tensor)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            q_values_pi = th.cat(self.critic(replay_data.observations, actions_pi), dim=1)
            min_qf_pi, _ = th.min(q_values_pi, dim=1, keepdim=True)
            if self.demonstrator is not None:
                with th.no_grad():
                    demo_actions = self.demonstrator(replay_data.observations, deterministic=True)
            else:
                demo_actions = th.tanh(mean_actions).detach()
            actor_loss, bc = actor_loss_with_bc(
                log_prob, min_qf_pi, th.tanh(mean_actions), demo_actions, ent_coef, self.bc_weight
            )
            actor_losses.append(actor_loss.item())
            bc_losses.append(bc.item())
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()

            if gradient_step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(ent_coefs))
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        self.logger.record("train/bc_distance", np.mean(bc_losses))
        if len(ent_coef_losses) > 0:
            self.logger.record("train/ent_coef_loss", np.mean(ent_coef_losses))
