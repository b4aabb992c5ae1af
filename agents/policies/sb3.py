"""The one Stable-Baselines3 agent and the one model loader.

Every learned agent of the project (SAC/TQC + HER, PPO, the BC and DAgger clones) is an
ordinary SB3 / sb3-contrib zip. :func:`load_model` reads any of them; which algorithm saved
a zip is read from the zip's JSON ``data`` entry (the module of its policy class) without
unpickling anything. :class:`SB3Agent` puts a loaded model behind the
:class:`~agents.policies.base.Agent` protocol.
"""

from __future__ import annotations

import functools
import importlib
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ALGO_CLASSES",
    "SB3Agent",
    "algo_class",
    "detect_algo",
    "load_model",
    "model_path",
]

ALGO_CLASSES: dict[str, tuple[str, str]] = {
    "sac-her": ("stable_baselines3", "SAC"),
    "tqc-her": ("sb3_contrib", "TQC"),
    "ppo": ("stable_baselines3", "PPO"),
}
"""Algorithm name -> (package, class) of the SB3 / sb3-contrib implementation."""

_ALGO_BY_POLICY_MODULE = {
    "stable_baselines3.sac": "sac-her",
    "sb3_contrib.tqc": "tqc-her",
    "stable_baselines3.ppo": "ppo",
    # ActorCriticPolicy: PPO's (shared with A2C; PPO's load reads either for prediction).
    "stable_baselines3.common.policies": "ppo",
}
"""The module of a zip's saved policy class -> the algorithm that saved it."""

_NO_BUFFER = {"replay_buffer_class": None, "replay_buffer_kwargs": {}, "buffer_size": 1}
"""Load options of an off-policy model without its training env: a HerReplayBuffer cannot
be rebuilt without the env, and prediction needs no buffer, so a plain one of size 1."""


def algo_class(algo: str) -> type:
    """The SB3 / sb3-contrib class of algorithm ``algo`` ('sac-her', 'tqc-her', 'ppo')."""
    if algo not in ALGO_CLASSES:
        raise ValueError(f"no SB3 class for algo {algo!r}; choose one of {list(ALGO_CLASSES)}")
    package, name = ALGO_CLASSES[algo]
    return getattr(importlib.import_module(package), name)


def model_path(model: str | os.PathLike) -> Path:
    """The model file ``model``, with SB3's optional ``.zip`` suffix; ``ValueError`` if absent."""
    path = Path(model)
    if not path.is_file() and path.with_name(path.name + ".zip").is_file():
        path = path.with_name(path.name + ".zip")
    if not path.is_file():
        raise ValueError(f"no such model file: {str(model)!r}")
    return path


def detect_algo(path: str | os.PathLike) -> str:
    """Which algorithm saved the SB3 zip at ``path``, from the module of its policy class."""
    path = model_path(path)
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
        f"{str(path)!r}: not a SAC, TQC or PPO model (policy class from module {module!r})"
    )


def load_model(
    path: str | os.PathLike, algo: str | None = None, env: Any = None, device: str = "cpu"
) -> Any:
    """Load the SB3 model saved at ``path`` (``algo`` None: :func:`detect_algo`).

    ``env``: the env to attach (needed to train on; an off-policy model loaded without one
    gets a one-transition plain replay buffer). ``ValueError`` for a missing file or a zip
    that does not load.
    """
    path = model_path(path)
    algo = detect_algo(path) if algo is None else algo
    cls = algo_class(algo)
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    kwargs = _NO_BUFFER if env is None and issubclass(cls, OffPolicyAlgorithm) else {}
    try:
        return cls.load(str(path), env=env, device=device, **kwargs)
    except Exception as exc:  # noqa: BLE001  (SB3 raises many kinds on a bad zip)
        raise ValueError(f"could not load {cls.__name__} model {str(path)!r}: {exc}") from exc


@functools.lru_cache(maxsize=8)
def _cached(path: str, mtime_ns: int, algo: str | None) -> Any:
    """One load per process and file version (loading takes about a second)."""
    return load_model(path, algo)


@dataclass
class SB3Agent:
    """A loaded Stable-Baselines3 model behind the :class:`~agents.policies.base.Agent` protocol.

    ``predict`` is the model's own; keys of a ``Dict`` observation that the model does not
    know (a ``lidar`` scan the env exposes) are dropped first. Deterministic SB3 policies
    keep no state between calls, so one loaded model serves every episode.

    :param model: the loaded SB3 model
    :param name: the agent's name in errors and results
    :param observation_space: the env's, checked against the model's when given
    :param action_space: the env's, checked against the model's when given
    """

    model: Any
    name: str = "sb3"
    observation_space: Any = None
    action_space: Any = None

    @classmethod
    def from_file(
        cls, path: str | os.PathLike, name: str = "sb3", algo: str | None = None, **spaces: Any
    ) -> SB3Agent:
        """The agent of the model zip at ``path`` (loaded once per process and file version)."""
        path = model_path(path)
        model = _cached(str(path.resolve()), path.stat().st_mtime_ns, algo)
        return cls(model, name=name, **spaces)

    @property
    def env_overrides(self) -> dict[str, str]:
        """The action mode the model acts in, read from its action space: 2 numbers are the
        ``"acceleration"`` mode, 4 the ``"pedals"``."""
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


def _same_space(a: Any, b: Any) -> bool:
    try:
        return bool(a == b)
    except Exception:  # noqa: BLE001  (numpy comparisons of odd spaces)
        return False
