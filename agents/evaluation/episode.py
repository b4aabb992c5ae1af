"""The one episode loop: every caller that drives an env with an agent runs :func:`rollout`.

``evaluate.py``'s records, the training runs' held-out evaluations, the demonstrations of
behaviour cloning and DAgger's rounds all step an env with something that has the
:class:`~agents.policies.base.Agent` protocol's ``predict``. What they keep of the episode
differs, so the loop hands every step to an observer (``on_step``) and keeps nothing
itself but the outcome. An agent that mixes or perturbs actions (DAgger's mixture of
labeller and clone, DART's steering noise) is an agent wrapper, not another loop.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Rollout", "Step", "rollout"]


@dataclass
class Step:
    """One step of an episode, as :func:`rollout` hands it to ``on_step``."""

    index: int
    """0 for the first step of the episode."""
    observation: Any
    """What the agent was given."""
    action: np.ndarray
    """What the agent answered and the env executed."""
    reward: float
    next_observation: Any
    terminated: bool
    truncated: bool
    info: dict
    """The env's ``info`` after the step."""
    decision_time_s: float
    """Wall time of the agent's ``predict`` [s]."""


@dataclass
class Rollout:
    """How an episode of :func:`rollout` ended."""

    seed: int
    steps: int
    total_reward: float
    terminated: bool
    truncated: bool
    reset_info: dict
    final_info: dict
    """``info`` of the last step (``reset_info`` for an episode of no step)."""
    decision_times_s: list[float] = field(default_factory=list)
    wall_time_s: float = 0.0
    """The whole episode, reset included [s]."""

    @property
    def success(self) -> bool:
        return bool(self.final_info.get("is_success", False))

    @property
    def collision(self) -> bool:
        """The env's ``collision`` on the last step (the env ends an episode on contact)."""
        return bool(self.final_info.get("collision", False))


def rollout(
    env: Any,
    agent: Any,
    seed: int,
    *,
    on_reset: Callable[[Any, dict], None] | None = None,
    on_step: Callable[[Step], None] | None = None,
    deterministic: bool = True,
) -> Rollout:
    """Run ``agent`` for one episode of ``env`` reset with ``seed``; return the outcome.

    The order of one episode: ``env.reset(seed=seed)``, then ``agent.reset(seed)`` (when
    the agent has one), ``on_reset(observation, info)``; then until the env ends the
    episode: ``agent.predict(observation, state, episode_start, deterministic)``,
    ``env.step(action)``, ``on_step(step)``. The time limit is the env's (a ``TimeLimit``
    wrapper truncates).

    :param env: a Gymnasium env (any wrappers)
    :param agent: anything with the SB3 ``predict`` shape (an SB3 model too)
    :param seed: the episode's seed: ``reset(seed=seed)`` and the agent's ``reset``
    :param on_reset: called once after both resets
    :param on_step: called after every ``env.step``
    :param deterministic: passed to ``predict``
    """
    seed = int(seed)
    wall_start = time.perf_counter()
    observation, info = env.reset(seed=seed)
    reset = getattr(agent, "reset", None)
    if callable(reset):
        reset(seed)
    if on_reset is not None:
        on_reset(observation, info)
    reset_info = info
    state = None
    episode_start = np.array([True])
    terminated = truncated = False
    total, index = 0.0, 0
    decisions: list[float] = []
    while not (terminated or truncated):
        t0 = time.perf_counter()
        action, state = agent.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )
        decisions.append(time.perf_counter() - t0)
        episode_start = np.array([False])
        next_observation, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        if on_step is not None:
            on_step(
                Step(
                    index=index,
                    observation=observation,
                    action=action,
                    reward=float(reward),
                    next_observation=next_observation,
                    terminated=bool(terminated),
                    truncated=bool(truncated),
                    info=info,
                    decision_time_s=decisions[-1],
                )
            )
        observation = next_observation
        index += 1
    return Rollout(
        seed=seed,
        steps=index,
        total_reward=total,
        terminated=bool(terminated),
        truncated=bool(truncated),
        reset_info=reset_info,
        final_info=info,
        decision_times_s=decisions,
        wall_time_s=time.perf_counter() - wall_start,
    )
