"""Agents by name: ``make_agent("expert", ...)``, ``make_agent("sac-her", model=PATH, ...)``.

The expert (:mod:`agents.policies.expert`) and the learned agents (model files,
:mod:`agents.policies.sb3`) are imported only when asked for, so ``import
agents.policies.registry`` stays free of torch.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from agents.policies.base import Agent

__all__ = [
    "AGENT_NAMES",
    "LEARNED_AGENTS",
    "make_agent",
    "needs_model",
    "check_model_file",
]

_EXPERTS = {"expert": "improved_rrt", "expert-hybrid-astar": "hybrid_astar"}
"""Expert agent name -> the planner it runs (``ExpertAgent(planner=...)``)."""

LEARNED_AGENTS = ("sac-her", "tqc-her", "ppo", "bc", "dagger")
"""Agents that need ``model=PATH`` (``--model`` on the command line), in this order. The
first three name the algorithm of their file; ``bc`` and ``dagger`` files are read as the
algorithm that saved them (:func:`agents.policies.sb3.detect_algo`)."""

AGENT_NAMES = ("expert", "expert-hybrid-astar", "random", *LEARNED_AGENTS)
"""Every name :func:`make_agent` accepts."""


def needs_model(name: str) -> bool:
    """True when agent ``name`` is loaded from a model file."""
    _check_name(name)
    return name in LEARNED_AGENTS


def check_model_file(name: str, model: str | os.PathLike | None, trust_model: bool = False) -> Path:
    """The model path of learned agent ``name``, checked to exist and to be a well-formed
    model file (:func:`agents.policies.sb3.check_model_format`; a pickle-based SB3 zip only
    with ``trust_model``); ``ValueError`` otherwise.

    SB3's ``save("x")`` writes ``x.zip``; a path given without the suffix is accepted
    the same way SB3's ``load`` accepts it.
    """
    from agents.policies.sb3 import check_model_format, model_path

    if model is None:
        raise ValueError(f"agent {name!r} needs a model file (--model PATH), got none")
    try:
        path = model_path(model)
    except ValueError:
        raise ValueError(f"model file for agent {name!r} not found: {str(model)!r}") from None
    check_model_format(path, trust=trust_model)
    return path


def make_agent(
    name: str,
    *,
    action_space: Any = None,
    observation_space: Any = None,
    env_config: dict[str, Any] | None = None,
    model: str | os.PathLike | None = None,
    seed: int = 0,
    expert_config: dict[str, Any] | None = None,
    trust_model: bool = False,
) -> Agent:
    """Build agent ``name`` (one of :data:`AGENT_NAMES`).

    Parameters
    ----------
    name : str
    action_space, observation_space : gymnasium.spaces.Space or None
        The env's spaces. ``random`` needs the action space; the learned agents check
        their model's spaces against both when given (a model trained on another env
        config fails here, with both spaces in the message, not deep inside torch).
    env_config : dict or None
        The evaluation's env config; the expert plans with the same vehicle and reads
        its sensor settings from it.
    model : path or None
        Model zip of a learned agent (required for those, ignored otherwise).
    seed : int
        Seeds whatever randomness the agent has.
    expert_config : dict or None
        The experts' tuning (:class:`agents.policies.expert.ExpertConfig` keys); ignored by
        the other agents.
    trust_model : bool
        Also load a pickle-based Stable-Baselines3 zip as ``model`` (it can run code: only
        files you trust); a project model file loads without it.

    Raises
    ------
    ValueError
        Unknown name, a missing, malformed or untrusted model file, a model of another
        algorithm than ``name``, or spaces that do not match the model.
    """
    _check_name(name)
    if name in _EXPERTS:
        from agents.policies.expert import ExpertAgent

        return ExpertAgent(
            dict(env_config or {}), planner=_EXPERTS[name], seed=seed, config=expert_config
        )
    if name == "random":
        if action_space is None:
            raise ValueError("agent 'random' needs the env's action_space")
        from agents.policies.random_agent import RandomAgent

        return RandomAgent(action_space, seed=seed)
    from agents.policies.sb3 import ALGO_CLASSES, SB3Agent

    return SB3Agent.from_file(
        check_model_file(name, model, trust_model),
        name=name,
        algo=name if name in ALGO_CLASSES else None,
        trust=trust_model,
        observation_space=observation_space,
        action_space=action_space,
    )


def _check_name(name: str) -> None:
    if name not in AGENT_NAMES:
        raise ValueError(f"unknown agent {name!r}; known agents: {', '.join(AGENT_NAMES)}")
