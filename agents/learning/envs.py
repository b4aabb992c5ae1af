"""The envs the learned agents train in, what they observe, and which seeds each use takes.

The learned policies see the keys :data:`RL_OBS_KEYS` of the env's ``Dict`` observation
(a ``lidar`` scan, if exposed, is dropped) and act in ``action_mode="acceleration"``.

Seed ranges. Every episode of the project is fixed by ``reset(seed=...)``; the uses are kept
apart by range, so a reported evaluation is never on a scene a policy trained or was chosen
on:

==========================  ====================================  =============================
range                       used by                               function
==========================  ====================================  =============================
0 ..                        RL training envs (reset with the
                            run's seed, then running on)
``EVAL_SEED_BASE`` ..       ``evaluate.py``'s default episodes,   :func:`evaluation_seeds`
                            held-out evaluation of training runs
``DEMO_SEED_BASE`` ..       BC demonstrations, DAgger rounds      :func:`training_seeds`
``SELECT_SEED_BASE`` ..     DAgger's round selection and refits,  :func:`validation_seeds`
                            RL's periodic evaluation
==========================  ====================================  =============================

A run with ``seed`` S takes ``BASE + 10_000 * S + k`` from the last two ranges, so runs of
different seeds do not share scenes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "DEMO_SEED_BASE",
    "EVAL_SEED_BASE",
    "RL_OBS_KEYS",
    "SELECT_SEED_BASE",
    "check_env_id",
    "evaluation_seeds",
    "make_env",
    "make_env_config",
    "make_rollout_env",
    "make_vec_env",
    "rl_observation",
    "training_seeds",
    "validation_seeds",
]

RL_OBS_KEYS = ("observation", "achieved_goal", "desired_goal")
"""The observation keys the learned policies see."""

EVAL_SEED_BASE = 1_000_000
"""First held-out evaluation seed of a training run."""
DEMO_SEED_BASE = 2_000_000
"""First seed of the episodes BC and DAgger learn from."""
SELECT_SEED_BASE = 3_000_000
"""First seed of the episodes DAgger chooses its model on."""
_SEEDS_PER_RUN_SEED = 10_000


def evaluation_seeds(first: int, episodes: int) -> list[int]:
    """``episodes`` held-out evaluation seeds from ``first`` on (``EVAL_SEED_BASE`` by default)."""
    return [int(first) + k for k in range(episodes)]


def training_seeds(seed: int, episodes: int) -> list[int]:
    """The episode seeds BC and DAgger learn from in a run with ``seed``."""
    return [DEMO_SEED_BASE + _SEEDS_PER_RUN_SEED * int(seed) + k for k in range(episodes)]


def validation_seeds(seed: int, episodes: int) -> list[int]:
    """The episode seeds DAgger's round selection (and a refit) and RL's periodic evaluation
    (``best_model.zip``) of a run with ``seed`` use."""
    return [SELECT_SEED_BASE + _SEEDS_PER_RUN_SEED * int(seed) + k for k in range(episodes)]


def rl_observation(observation: dict[str, Any], layout) -> dict[str, np.ndarray]:
    """The observation as a learned policy sees it: RL keys, no scan block in the vector.

    ``layout`` is the :class:`~autopark_env.observation.ObservationLayout` of the env that
    produced ``observation``; with ``expose_scan="observation"`` its vector holds the
    sensor-pose block between the ego state and the rectangles, which an env with
    ``expose_scan="none"`` (what the policies train in) does not have. Returns copies.
    """
    out = {k: np.asarray(observation[k], dtype=np.float32).copy() for k in RL_OBS_KEYS}
    if layout.has_scan:
        vec = out["observation"]
        out["observation"] = np.concatenate([vec[: layout.scan_offset], vec[layout.rect_offset :]])
    return out


def make_env_config(
    start: str = "near", perception: str = "ground_truth", extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The env config of a training run: ``start``, ``perception``, acceleration mode, ``extra``."""
    return {
        "start": start,
        "perception": perception,
        "action_mode": "acceleration",
        **(extra or {}),
    }


def check_env_id(env_id: str) -> None:
    """Raise ``ValueError`` naming the registered ids if ``env_id`` is not one of them."""
    import gymnasium as gym

    import autopark_env  # noqa: F401  (registers the ids)

    if env_id not in gym.registry:
        known = sorted(k for k in gym.registry if k.startswith("autopark/"))
        raise ValueError(f"unknown env {env_id!r}; registered autopark envs: {known}")


def make_rollout_env(env_id: str, env_config: dict[str, Any], max_episode_steps: int | None = None):
    """``gym.make(env_id, config=env_config)``, all keys kept (for agents that read the scan or
    the scene), with the time limit ``max_episode_steps`` (None: the registry's)."""
    import gymnasium as gym

    import autopark_env  # noqa: F401

    kwargs: dict[str, Any] = {"config": dict(env_config)}
    if max_episode_steps is not None:
        kwargs["max_episode_steps"] = int(max_episode_steps)
    return gym.make(env_id, **kwargs)


def make_env(
    env_id: str,
    env_config: dict[str, Any],
    monitor_file: str | None = None,
    max_episode_steps: int | None = None,
    drive_out: bool = False,
):
    """One env for SB3: :func:`make_rollout_env`, :data:`RL_OBS_KEYS` only, in a ``Monitor``.

    :param monitor_file: SB3 Monitor CSV path (without ``.monitor.csv``); None: no file
    :param max_episode_steps: time limit instead of the registry's (None: the registry's)
    :param drive_out: wrap the env in :class:`~agents.learning.drive_out.DriveOutStarts`
        (its starts off until a curriculum sets them)
    """
    from gymnasium.wrappers import FilterObservation
    from stable_baselines3.common.monitor import Monitor

    from agents.learning.drive_out import DriveOutStarts

    env = make_rollout_env(env_id, env_config, max_episode_steps)
    if drive_out:
        env = DriveOutStarts(env)
    if set(env.observation_space.spaces) - set(RL_OBS_KEYS):
        env = FilterObservation(env, list(RL_OBS_KEYS))
    return Monitor(env, filename=monitor_file, info_keywords=("is_success",))


class _EnvFactory:
    """A picklable ``make_env`` call (SubprocVecEnv sends it to its worker processes)."""

    def __init__(self, *args: Any) -> None:
        self.args = args

    def __call__(self):
        return make_env(*self.args)


def make_vec_env(
    env_id: str,
    env_config: dict[str, Any],
    n_envs: int,
    seed: int,
    monitor_dir: Path | None = None,
    max_episode_steps: int | None = None,
    drive_out: bool = False,
):
    """``n_envs`` :func:`make_env` envs, seeded ``seed``, ``seed + 1``, ...: a ``DummyVecEnv``
    for one, a ``SubprocVecEnv`` (one process each) for more; ``drive_out`` as there."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    fns = [
        _EnvFactory(
            env_id,
            env_config,
            str(monitor_dir / f"{i}") if monitor_dir is not None else None,
            max_episode_steps,
            drive_out,
        )
        for i in range(n_envs)
    ]
    vec = DummyVecEnv(fns) if n_envs == 1 else SubprocVecEnv(fns, start_method="forkserver")
    vec.seed(seed)
    return vec
