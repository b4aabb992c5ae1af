"""Agents by name: ``make_agent("expert", ...)``, ``make_agent("sac-her", model=PATH, ...)``.

The expert lives in :mod:`agents.expert` and the learned agents in Stable-Baselines3 /
sb3-contrib zips; both are imported only when asked for, so ``import agents.registry``
stays cheap and works before those parts exist.
"""

from __future__ import annotations

import functools
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.base import Agent

__all__ = [
    "AGENT_NAMES",
    "LEARNED_AGENTS",
    "make_agent",
    "needs_model",
    "check_model_file",
    "SB3Agent",
]

_EXPERTS = {"expert": "improved_rrt", "expert-hybrid-astar": "hybrid_astar"}
"""Expert agent name -> the planner it runs (``ExpertAgent(planner=...)``)."""

_SB3_ALGOS = {
    "sac-her": ("stable_baselines3", "SAC"),
    "tqc-her": ("sb3_contrib", "TQC"),
    "ppo": ("stable_baselines3", "PPO"),
}
"""Learned agent name -> (package, algorithm class) whose ``load`` reads its zip."""

_ALGO_BY_POLICY_MODULE = {
    "stable_baselines3.sac": ("stable_baselines3", "SAC"),
    "stable_baselines3.td3": ("stable_baselines3", "TD3"),
    "stable_baselines3.ddpg": ("stable_baselines3", "DDPG"),
    "sb3_contrib.tqc": ("sb3_contrib", "TQC"),
    "stable_baselines3.ppo": ("stable_baselines3", "PPO"),
    "stable_baselines3.common.policies": ("stable_baselines3", "PPO"),
}
"""For ``bc`` and ``dagger``: the module of the zip's saved policy class names the algorithm that saved it.
``ActorCriticPolicy`` (module ``common.policies``) is shared by PPO and A2C; PPO's
``load`` reads either's policy for prediction."""

LEARNED_AGENTS = ("sac-her", "tqc-her", "ppo", "bc", "dagger")
"""Agents that need ``model=PATH`` (``--model`` on the command line), in this order."""

AGENT_NAMES = ("expert", "expert-hybrid-astar", "random", *LEARNED_AGENTS)
"""Every name :func:`make_agent` accepts."""


def needs_model(name: str) -> bool:
    """True when agent ``name`` is loaded from a model file."""
    _check_name(name)
    return name in LEARNED_AGENTS


def check_model_file(name: str, model: str | os.PathLike | None) -> Path:
    """The model path of learned agent ``name``, checked to exist; ``ValueError`` otherwise.

    SB3's ``save("x")`` writes ``x.zip``; a path given without the suffix is accepted
    the same way SB3's ``load`` accepts it.
    """
    if model is None:
        raise ValueError(f"agent {name!r} needs a model file (--model PATH), got none")
    path = Path(model)
    if not path.is_file() and path.with_name(path.name + ".zip").is_file():
        path = path.with_name(path.name + ".zip")
    if not path.is_file():
        raise ValueError(f"model file for agent {name!r} not found: {str(model)!r}")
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
        The experts' tuning (:class:`agents.expert.ExpertConfig` keys); ignored by the
        other agents.

    Raises
    ------
    ValueError
        Unknown name, a missing model file, spaces that do not match the model, or the
        expert module not written yet.
    """
    _check_name(name)
    if name in _EXPERTS:
        try:
            from agents.expert import ExpertAgent
        except ImportError as exc:
            raise ValueError(
                f"agent {name!r} needs agents/expert.py (class ExpertAgent), which could not "
                f"be imported: {exc}"
            ) from exc
        return ExpertAgent(
            dict(env_config or {}), planner=_EXPERTS[name], seed=seed, config=expert_config
        )
    if name == "random":
        if action_space is None:
            raise ValueError("agent 'random' needs the env's action_space")
        from agents.random_agent import RandomAgent

        return RandomAgent(action_space, seed=seed)
    path = check_model_file(name, model)
    package, algo = _SB3_ALGOS[name] if name in _SB3_ALGOS else _algo_of_zip(path)
    loaded = _load_sb3(package, algo, str(path.resolve()), path.stat().st_mtime_ns)
    return SB3Agent(
        loaded, name=name, observation_space=observation_space, action_space=action_space
    )


@dataclass
class SB3Agent:
    """A loaded Stable-Baselines3 model behind the :class:`~agents.base.Agent` protocol.

    ``predict`` is the model's own. Learned agents are trained on the observation keys of
    :data:`agents.training.RL_OBS_KEYS` (a ``lidar`` key, if the env exposes one, is
    dropped), so keys of a ``Dict`` observation that the model does not know are dropped
    here too. The model is shared (cached per process): SB3's deterministic ``predict``
    keeps no state between calls.
    """

    model: Any
    name: str = "sb3"
    observation_space: Any = None
    action_space: Any = None

    @property
    def env_overrides(self) -> dict[str, str]:
        """The action mode the model was trained in, read from its action space.

        RL baselines act through normalised acceleration and steering (2 numbers);
        DAgger clones of the expert act through its pedals (4: accelerator, brake, gear,
        steering; :mod:`agents.dagger`).
        """
        shape = getattr(getattr(self.model, "action_space", None), "shape", None)
        return {"action_mode": "pedals" if shape == (4,) else "acceleration"}

    def __post_init__(self) -> None:
        if self.observation_space is not None or self.action_space is not None:
            self.check_spaces(self.observation_space, self.action_space)

    def check_spaces(self, observation_space: Any, action_space: Any) -> None:
        """Raise ``ValueError`` if the env's spaces (None: not checked) differ from the model's."""
        from gymnasium import spaces

        model_obs = self.model.observation_space
        if isinstance(observation_space, spaces.Dict) and isinstance(model_obs, spaces.Dict):
            missing = sorted(set(model_obs.spaces) - set(observation_space.spaces))
            if not missing:
                observation_space = spaces.Dict(
                    {k: observation_space.spaces[k] for k in model_obs.spaces}
                )
        for which, env_space in (
            ("observation_space", observation_space),
            ("action_space", action_space),
        ):
            model_space = getattr(self.model, which)
            if env_space is not None and not _same_space(env_space, model_space):
                raise ValueError(
                    f"agent {self.name!r}: the model's {which} {model_space} does not match the "
                    f"env's {env_space}; evaluate it with the env config it was trained with "
                    "(perception, observation_rectangles, action_mode)"
                )

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset: deterministic SB3 policies are stateless."""

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        keys = getattr(self.model.observation_space, "spaces", None)
        if isinstance(observation, dict) and isinstance(keys, dict):
            observation = {k: observation[k] for k in keys}
        return self.model.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )


def _check_name(name: str) -> None:
    if name not in AGENT_NAMES:
        raise ValueError(f"unknown agent {name!r}; known agents: {', '.join(AGENT_NAMES)}")


def _same_space(a: Any, b: Any) -> bool:
    try:
        return bool(a == b)
    except Exception:  # noqa: BLE001  (numpy comparisons of odd spaces)
        return False


def _algo_of_zip(path: Path) -> tuple[str, str]:
    """Which SB3 algorithm saved this zip, from the module of its policy class."""
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
        module = data["policy_class"]["__module__"]
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, TypeError) as exc:
        raise ValueError(f"{str(path)!r} is not a Stable-Baselines3 model zip ({exc})") from exc
    for prefix, algo in _ALGO_BY_POLICY_MODULE.items():
        if module == prefix or module.startswith(prefix + "."):
            return algo
    raise ValueError(
        f"{str(path)!r}: cannot tell which algorithm saved a policy of module {module!r}"
    )


@functools.lru_cache(maxsize=8)
def _load_sb3(package: str, algo: str, path: str, mtime_ns: int) -> Any:
    """Load once per process and file version (loading takes about a second)."""
    import importlib

    cls = getattr(importlib.import_module(package), algo)
    kwargs: dict[str, Any] = {}
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    if issubclass(cls, OffPolicyAlgorithm):
        # A HerReplayBuffer cannot be rebuilt without the training env, and prediction
        # needs no buffer at all: let SB3 pick a plain one of size 1.
        kwargs = {"replay_buffer_class": None, "replay_buffer_kwargs": {}, "buffer_size": 1}
    try:
        return cls.load(path, device="cpu", **kwargs)
    except Exception as exc:  # noqa: BLE001  (SB3 raises many kinds on a bad zip)
        raise ValueError(f"could not load {algo} model {path!r}: {exc}") from exc
