"""Minari's side of the transitions dataset: ids, the env spec, what the actions are.

The helpers :meth:`agents.learning.dataset.Transitions.to_minari` and
:meth:`~agents.learning.dataset.Transitions.from_minari` build on (the mapping of the
rows to Minari's fields is tabulated in :mod:`agents.learning.dataset`). ``minari`` itself
is imported only by :func:`import_minari`, when a dataset is written or read.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any

import numpy as np

from agents.evaluation.records import to_jsonable
from agents.learning.envs import RL_OBS_KEYS, check_env_id

__all__ = [
    "DATASET_ID",
    "MINARI_FORMATS",
    "MINARI_INFOS",
    "MINARI_KEY",
    "actions_provenance",
    "check_dataset_id",
    "describe",
    "import_minari",
    "minari_env",
    "nans",
    "origin",
]

MINARI_KEY = "autopark"
"""Key of the Minari dataset metadata under which :meth:`Transitions.to_minari` writes its own."""

MINARI_FORMATS = ("hdf5", "arrow")
"""Minari storages :meth:`Transitions.to_minari` writes (``"arrow"`` needs pyarrow)."""

MINARI_INFOS = {
    "successes": "is_success",
    "collisions": "collision",
    "agent_actions": "agent_action",
}
"""Per-step arrays of the rows -> their ``infos`` key in a Minari episode."""

DATASET_ID = re.compile(r"(?:[-\w][-\w/]*[-\w]/)?[-\w]+-v\d+")
"""A Minari dataset id with its version: ``(namespace/)name-vN``."""


def import_minari():
    """The ``minari`` module; ``ImportError`` naming the extra when it is not installed."""
    try:
        import minari
    except ImportError as exc:
        raise ImportError(
            'Minari datasets need the minari extra: pip install -e ".[minari]" '
            f"(minari[hdf5] >= 0.5.4; {exc})"
        ) from None
    return minari


def check_dataset_id(dataset_id: str) -> None:
    """``ValueError`` unless ``dataset_id`` is a Minari id with its version."""
    if not isinstance(dataset_id, str) or not DATASET_ID.fullmatch(dataset_id):
        raise ValueError(
            f"Minari dataset id must be '(namespace/)name-vN' with its version, e.g. "
            f"'autopark/parallel-dagger-v0', got {dataset_id!r}"
        )


def nans(shape, dtype=np.float32) -> np.ndarray:
    """An array of NaN: a float Minari field the rows do not record."""
    return np.full(shape, np.nan, dtype=dtype)


def minari_env(env_id: str, env_config: dict[str, Any], observation_shape, action_shape):
    """The env spec, observation space and action space of rows recorded on ``env_id``.

    The spec's config is ``env_config`` in ``"acceleration"`` mode (the rows' actions) and
    without a scan in the observation (the rows' vectors have none); ``ValueError`` when the
    rows' shapes are not those of that env.
    """
    import gymnasium as gym
    from gymnasium import spaces

    from autopark_env.config import EnvConfig
    from autopark_env.observation import ObservationLayout

    check_env_id(env_id)
    config = {**env_config, "action_mode": "acceleration"}
    if config.get("expose_scan") == "observation":
        config["expose_scan"] = "none"
    space = ObservationLayout(EnvConfig.from_dict(config)).observation_space()
    if tuple(observation_shape) != space["observation"].shape:
        raise ValueError(
            f"the rows' observation vectors have shape {tuple(observation_shape)}, "
            f"{env_id} with config {config} gives {space['observation'].shape}: pass the "
            "env_config the rows were recorded with"
        )
    action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
    if tuple(action_shape) != action_space.shape:
        raise ValueError(
            f"the rows' actions have shape {tuple(action_shape)}, acceleration mode (2,)"
        )
    registered = gym.spec(env_id)
    spec = dataclasses.replace(
        registered, kwargs={**registered.kwargs, "config": to_jsonable(config)}
    )
    observation_space = spaces.Dict({k: space[k] for k in RL_OBS_KEYS})
    return spec, observation_space, action_space


def origin(metadata: dict[str, Any]) -> str:
    """Who made the rows, for Minari's ``algorithm_name``."""
    if "labeller" in metadata:
        return f"DAgger, labels by {metadata['labeller']}"
    if "agent" in metadata:
        return f"demonstrations of {metadata['agent']}"
    return "unknown (the rows' metadata names no demonstrator or labeller)"


def actions_provenance(metadata: dict[str, Any]) -> tuple[bool, str]:
    """Whether the rows' actions are the actions the env executed, and what they are."""
    if "labeller" in metadata:
        return False, (
            f"labels: {metadata['labeller']}'s action at each state reached; the executed "
            "action (the labeller's or the clone's, drawn per step with DAgger's beta) is not "
            "recorded"
        )
    if "agent" not in metadata:
        return False, "fit targets of unknown origin; not known to be the executed actions"
    converted = not str(metadata.get("action_conversion", "none")).startswith("none")
    noise = float(metadata.get("steering_noise") or 0.0)
    if not converted and noise == 0.0:
        return True, (
            f"executed: {metadata['agent']}'s action as the env received it (acceleration "
            "mode, clipped to [-1, 1])"
        )
    text = f"labels: {metadata['agent']}'s own action"
    if converted:
        text += (
            ", its pedal action converted to acceleration mode "
            f"({metadata.get('action_conversion')}; the pedal action is infos['agent_action'])"
        )
    if noise:
        text += f"; the executed steering carried DART noise (steering_noise={noise}), not recorded"
    return False, text


def describe(data: Any, env_id: str, actions: str, infos: list[str], filled: dict[str, str]) -> str:
    """Minari's ``description``: what the dataset holds, what its actions are, what is filled."""
    lines = [
        f"autopark rows on {env_id}: {len(data)} steps in {data.n_episodes} episodes "
        f"({data.n_rounds} round{'s' if data.n_rounds != 1 else ''}), {origin(data.metadata)}.",
        f"actions: {actions}.",
        f"observations: {', '.join(RL_OBS_KEYS)} as a learned policy sees them (no scan); "
        "episode metadata: round"
        + (", success" if data.episode_success is not None else "")
        + (", seed" if data.episode_seeds is not None else "")
        + ".",
    ]
    if infos:
        lines.append(
            f"infos: {', '.join(infos)} (entry t + 1 after step t; entry 0, the reset's, "
            "False or NaN)."
        )
    if filled:
        lines.append(
            "Not recorded, filled: " + "; ".join(f"{k}: {v}" for k, v in filled.items()) + "."
        )
    return "\n".join(lines)
