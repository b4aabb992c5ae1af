"""The one protocol for everything that acts: the Stable-Baselines3 ``predict`` shape.

``evaluate.py`` runs the expert, Hybrid A* + tracker, SB3 models and the random agent
through one loop (:mod:`agents.evaluation.episode`). The loop needs only :meth:`Agent.predict`;
the optional attributes below, when an agent has them, are read after every step and
feed the metrics and the plots. Read them with :func:`agent_attribute`, never with
``agent.attr`` directly, so an agent without them still runs.

Optional attributes
-------------------
env_overrides : dict[str, object]
    Env config the agent requires, merged over the evaluation's config before the env is
    made, e.g. ``{"action_mode": "pedals", "expose_scan": "observation"}``. It may change
    what the agent senses and how it acts, never the scene a seed draws (the evaluation
    checks that every agent saw the same slot for the same env id and seed).
planned_path : array, shape (N, 3) [m, m, rad] or None
    The rear-axle poses the agent currently means to drive (None while it has none).
    A new array (another object or other values) means a new plan.
planning_time_s : float
    Wall time spent planning in this episode so far [s].
parking_started_time_s : float or None
    Simulated time since reset at which the final parking manoeuvre began [s] (the
    paper's "from the start point to stopped"); None while it has not begun.
desired_speed : float or None
    The speed the agent's controller is asking for at this step [m/s, signed].
slots_taken : list of autopark_env.scene.Slot
    An agent that finds its own slot: every slot it took to park in this episode so far,
    in order (the evaluation counts those that are not the scene's free slot).
slots_attempted : list of autopark_env.scene.Slot
    Those of ``slots_taken`` that it planned a parking manoeuvre into (not given up before).
reset(seed) : method
    Called after every ``env.reset(seed=seed)``, before the first ``predict``.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["Agent", "agent_attribute", "OPTIONAL_ATTRIBUTES"]

OPTIONAL_ATTRIBUTES = (
    "env_overrides",
    "planned_path",
    "planning_time_s",
    "parking_started_time_s",
    "desired_speed",
    "slots_taken",
    "slots_attempted",
)
"""Attributes the evaluation reads when an agent exposes them (see the module docstring)."""


@runtime_checkable
class Agent(Protocol):
    """Anything with Stable-Baselines3's ``predict``.

    ``observation`` is one (not batched) observation of the env's observation space;
    ``state`` is the recurrent state returned by the previous call (None at first);
    ``episode_start`` is ``np.array([True])`` on the first step of an episode, else
    ``np.array([False])``. Returns the action (one action of the env's action space) and
    the next state.
    """

    def predict(
        self,
        observation: Any,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]: ...


def agent_attribute(agent: object, name: str, default: Any = None) -> Any:
    """The agent's optional attribute ``name`` (see :data:`OPTIONAL_ATTRIBUTES`), or ``default``.

    An attribute that raises while being read counts as absent: a metric must never end
    an episode early.
    """
    if name not in OPTIONAL_ATTRIBUTES:
        raise ValueError(f"unknown optional agent attribute {name!r}; known: {OPTIONAL_ATTRIBUTES}")
    try:
        value = getattr(agent, name, default)
    except Exception:  # noqa: BLE001  (a property that fails is a missing value here)
        return default
    return default if value is None else value
