"""A uniformly random agent: the floor every other agent must beat."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

__all__ = ["RandomAgent"]


class RandomAgent:
    """Samples actions uniformly from a ``Box`` (or any Gymnasium space), seeded.

    Parameters
    ----------
    action_space : gymnasium.spaces.Space
        The env's action space. A ``Box`` is sampled with numpy's ``Generator.uniform``
        inside its bounds (infinite bounds are not allowed: a random pedal press of
        1e38 says nothing); other spaces through their own seeded ``sample``.
    seed : int
        Seeds the generator; :meth:`reset` re-seeds it, so an episode's actions depend
        on the episode's seed only.
    """

    def __init__(self, action_space: spaces.Space, seed: int = 0) -> None:
        if not isinstance(action_space, spaces.Space):
            raise ValueError(
                f"action_space must be a gymnasium Space, got {type(action_space).__name__}"
            )
        if isinstance(action_space, spaces.Box) and not (
            np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))
        ):
            raise ValueError("RandomAgent needs a Box action space with finite bounds")
        self.action_space = action_space
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Re-seed the generator (the evaluation calls this after every env reset)."""
        self._rng = np.random.default_rng(seed)
        if not isinstance(self.action_space, spaces.Box):
            self.action_space.seed(None if seed is None else int(seed))

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """A random action; ``observation`` and ``deterministic`` are ignored."""
        space = self.action_space
        if isinstance(space, spaces.Box):
            action = self._rng.uniform(space.low, space.high).astype(space.dtype)
        else:
            action = space.sample()
        return action, None
