"""Expert demonstrations and behaviour cloning (BC), and the cloned weights as an RL start.

Demonstrations
--------------
:func:`collect_demonstrations` runs any agent with ``predict`` (the expert, or a test's
scripted controller) on seeded episodes and records, at every step, the observation the
learned policies see (``observation``, ``achieved_goal``, ``desired_goal``; a ``lidar`` key is
not kept), the action in the RL agents' ``"acceleration"`` mode, the reward, the episode
end flags and the next observation.

Action conversion. The expert acts in ``action_mode="pedals"`` (accelerator 0-220, brake
0-70, gear, steering target fraction); RL agents act in ``"acceleration"`` mode
(``[c / d_max if c brakes (opposes the motion) else c / a_max, steering target fraction]``,
``c`` the commanded net acceleration [m/s^2], ``a_max = max_acceleration``,
``d_max = max_deceleration``, as :class:`ParkingEnv` scales it). The label of a pedal step
is the acceleration command that, from the same speed and lagged acceleration (both in the
observation), reaches the speed the pedals reached (``info["speed"]`` after the step):
:func:`acceleration_label` solves the acceleration plant's lag recursion for it (it is
linear in the command). Steering is the same quantity in both modes and is copied. This
records what the pedals *did* (creep, rolling resistance, brakes, the gear interlock
included) rather than re-deriving it from the pedal map, so it stays right if the pedal map
in :mod:`autopark_env.dynamics` changes. What acceleration mode cannot copy: the pedal
car's brakes stop it dead at zero speed and reset its lagged acceleration, so right after
a stop the acceleration car may carry a few cm/s of residual speed; a policy must correct
that itself. ``tests/test_imitation.py`` drives an acceleration-mode car with labels
computed from its own state toward a pedal car's speeds and checks the two paths agree.

File format (``.npz``, the layout of D4RL's offline datasets, one row per step)
-------------------------------------------------------------------------------
=================================  ============  =============================================
key                                shape         meaning
=================================  ============  =============================================
``observations/<key>``             (N, ...)      observation before the step, ``key`` in
                                                 observation, achieved_goal, desired_goal
``next_observations/<key>``        (N, ...)      observation after the step
``actions``                        (N, 2)        acceleration-mode action (see above)
``expert_actions``                 (N, A)        the action the agent emitted (pedals: A = 4)
``rewards``                        (N,)          env reward of the step
``terminals``, ``timeouts``        (N,)          terminated / truncated after the step
``successes``, ``collisions``      (N,)          ``info["is_success"]`` / ``info["collision"]``
``episode_ids``                    (N,)          index of the step's episode (0..E-1)
``episode_seeds``                  (E,)          ``reset(seed=...)`` of each episode
``episode_success``                (E,)          whether the episode ended parked
``metadata``                       ()            JSON string: format, env_id, env_config,
                                                 agent, action_conversion, obs keys
=================================  ============  =============================================

Behaviour cloning
-----------------
:func:`train_bc` regresses the demonstrated actions with the policy network of the target
algorithm (SAC/TQC: the actor's squashed mean ``tanh(mu(s))``; PPO: the Gaussian mean), by
mean squared error with Adam. The result is saved as an ordinary SB3 zip of that algorithm,
so ``evaluate.py --agent bc --model PATH`` loads it and ``train.py --init-from PATH`` copies
its policy into a fresh SAC/TQC/PPO (:func:`agents.training.init_policy_from`).
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.training import RL_OBS_KEYS

__all__ = [
    "Demonstrations",
    "PursuitAgent",
    "DEMO_SEED_BASE",
    "FORMAT",
    "acceleration_label",
    "collect_demonstrations",
    "build_bc_model",
    "FIT_LOSSES",
    "fit_policy",
    "train_bc",
    "train_bc_run",
]

FORMAT = "autopark-demos-v1"
"""Value of ``metadata["format"]`` in files written by this module."""

DEMO_SEED_BASE = 2_000_000
"""Demonstration episodes of ``train.py --algo bc --seed S`` use seeds
``DEMO_SEED_BASE + 10_000 * S + k``: disjoint from evaluation seeds (0.., and 1_000_000..)."""


@dataclass
class Demonstrations:
    """A set of demonstration steps (see the module docstring for every array)."""

    observations: dict[str, np.ndarray]
    next_observations: dict[str, np.ndarray]
    actions: np.ndarray
    expert_actions: np.ndarray
    rewards: np.ndarray
    terminals: np.ndarray
    timeouts: np.ndarray
    successes: np.ndarray
    collisions: np.ndarray
    episode_ids: np.ndarray
    episode_seeds: np.ndarray
    episode_success: np.ndarray
    metadata: dict[str, Any]

    def __post_init__(self) -> None:
        n = len(self.actions)
        if self.actions.ndim != 2:
            raise ValueError(f"actions must have shape (N, A), got {self.actions.shape}")
        for name in (
            "expert_actions",
            "rewards",
            "terminals",
            "timeouts",
            "successes",
            "collisions",
            "episode_ids",
        ):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name} has {len(getattr(self, name))} rows, actions {n}")
        for which in ("observations", "next_observations"):
            obs = getattr(self, which)
            if set(obs) != set(RL_OBS_KEYS):
                raise ValueError(f"{which} must have keys {list(RL_OBS_KEYS)}, got {sorted(obs)}")
            for key, value in obs.items():
                if len(value) != n:
                    raise ValueError(f"{which}/{key} has {len(value)} rows, actions {n}")
        if len(self.episode_seeds) != len(self.episode_success):
            raise ValueError("episode_seeds and episode_success differ in length")

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def n_episodes(self) -> int:
        return len(self.episode_seeds)

    def save(self, path: str | os.PathLike) -> Path:
        """Write a compressed ``.npz`` (the suffix is added if missing)."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, np.ndarray] = {}
        for key in RL_OBS_KEYS:
            arrays[f"observations/{key}"] = self.observations[key]
            arrays[f"next_observations/{key}"] = self.next_observations[key]
        for name in (
            "actions",
            "expert_actions",
            "rewards",
            "terminals",
            "timeouts",
            "successes",
            "collisions",
            "episode_ids",
            "episode_seeds",
            "episode_success",
        ):
            arrays[name] = getattr(self, name)
        arrays["metadata"] = np.array(json.dumps(self.metadata, default=str))
        np.savez_compressed(path, **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Demonstrations:
        """Read a file written by :meth:`save`; ``ValueError`` if it is not one."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no such demonstration file: {path}")
        with np.load(path, allow_pickle=False) as data:
            try:
                metadata = json.loads(str(data["metadata"]))
                if metadata.get("format") != FORMAT:
                    raise ValueError(
                        f"{path}: format {metadata.get('format')!r}, expected {FORMAT!r}"
                    )
                return cls(
                    observations={k: data[f"observations/{k}"] for k in RL_OBS_KEYS},
                    next_observations={k: data[f"next_observations/{k}"] for k in RL_OBS_KEYS},
                    **{
                        name: data[name]
                        for name in (
                            "actions",
                            "expert_actions",
                            "rewards",
                            "terminals",
                            "timeouts",
                            "successes",
                            "collisions",
                            "episode_ids",
                            "episode_seeds",
                            "episode_success",
                        )
                    },
                    metadata=metadata,
                )
            except KeyError as exc:
                raise ValueError(f"{path}: not an autopark demonstration file ({exc})") from None

    def successful_only(self) -> Demonstrations:
        """The steps of the episodes that ended parked (episode ids renumbered)."""
        keep_eps = np.flatnonzero(self.episode_success)
        mask = np.isin(self.episode_ids, keep_eps)
        remap = np.full(self.n_episodes, -1, dtype=np.int64)
        remap[keep_eps] = np.arange(len(keep_eps))
        return Demonstrations(
            observations={k: v[mask] for k, v in self.observations.items()},
            next_observations={k: v[mask] for k, v in self.next_observations.items()},
            actions=self.actions[mask],
            expert_actions=self.expert_actions[mask],
            rewards=self.rewards[mask],
            terminals=self.terminals[mask],
            timeouts=self.timeouts[mask],
            successes=self.successes[mask],
            collisions=self.collisions[mask],
            episode_ids=remap[self.episode_ids[mask]],
            episode_seeds=self.episode_seeds[keep_eps],
            episode_success=self.episode_success[keep_eps],
            metadata=dict(self.metadata),
        )


# --------------------------------------------------------------------------------------
# Action conversion


def acceleration_label(
    speed: float,
    acceleration: float,
    next_speed: float,
    steer_fraction: float,
    vehicle,
    substeps: int,
    simulation_dt: float,
    pedal_lag_s: float,
) -> np.ndarray:
    """The ``"acceleration"`` action that takes the car from ``speed`` to ``next_speed``.

    The acceleration-mode plant (:class:`autopark_env.dynamics.AccelerationPowertrain`)
    runs ``substeps`` steps of ``simulation_dt`` per action, each
    ``alpha <- alpha + (c - alpha) * b`` with ``b = min(1, dt / pedal_lag_s)``, then
    ``v <- v + alpha * dt``. From the lagged acceleration ``alpha0`` the speed after the
    action is ``v + dt * sum_k [alpha0 (1 - b)^k + c (1 - (1 - b)^k)]``, linear in the
    command ``c``: solved for ``c``, then scaled as :class:`ParkingEnv` scales its action
    (by ``max_deceleration`` when ``c`` opposes the motion, else by ``max_acceleration``).

    Parameters
    ----------
    speed : signed rear-axle speed before the action [m/s]
    acceleration : lagged longitudinal acceleration before the action [m/s^2] (the
        observation's acceleration entry)
    next_speed : speed the demonstrator's action reached [m/s]
    steer_fraction : steering target as a fraction of ``max_steer`` (the same in both modes)
    vehicle : :class:`autopark_env.vehicle_params.VehicleParams`
    substeps, simulation_dt, pedal_lag_s : the env config's (``EnvConfig``) values

    Returns
    -------
    (2,) float32 action, clipped to [-1, 1] (a demonstrated change beyond the car's limits
    is clipped, not extrapolated).
    """
    b = min(1.0, simulation_dt / pedal_lag_s) if pedal_lag_s > 0.0 else 1.0
    keep = [(1.0 - b) ** k for k in range(1, substeps + 1)]
    gain = sum(1.0 - q for q in keep)
    command = ((next_speed - speed) / simulation_dt - acceleration * sum(keep)) / gain
    scale = vehicle.max_deceleration if command * speed < 0.0 else vehicle.max_acceleration
    return np.clip(np.array([command / scale, steer_fraction], dtype=np.float32), -1.0, 1.0)


# --------------------------------------------------------------------------------------
# A scripted demonstrator


class PursuitAgent:
    """Drive the rear axle straight at the goal and stop there (``"acceleration"`` mode).

    A deliberately simple demonstrator for BC's plumbing and tests (the real demonstrator
    is the expert): forward if the goal is ahead, reverse if behind, steering toward it
    (pure-pursuit style), speed proportional to the distance, braking near the goal. It
    ignores obstacles and the goal heading, so it rarely parks; it does get much closer to
    the goal than random actions.

    Parameters
    ----------
    env_config : the env's config dict (for the observation layout and the vehicle)
    gain : speed per metre of distance [1/s]; cruise : speed limit [m/s]
    """

    env_overrides = {"action_mode": "acceleration"}

    def __init__(
        self, env_config: dict[str, Any] | None = None, gain: float = 0.5, cruise: float = 1.5
    ) -> None:
        from autopark_env.config import EnvConfig
        from autopark_env.observation import ObservationLayout

        cfg = EnvConfig.from_dict(
            {**(env_config or {}), "action_mode": "acceleration", "expose_scan": "none"}
        )
        self.layout = ObservationLayout(cfg)
        self.vehicle = cfg.vehicle
        self.gain = gain
        self.cruise = cruise

    def reset(self, seed: int | None = None) -> None:
        """Stateless."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = {k: observation[k] for k in ("observation", "achieved_goal", "desired_goal")}
        d = self.layout.decode(obs)
        x, y, yaw = d.ego_pose
        dx, dy = d.goal[0] - x, d.goal[1] - y
        ahead = math.cos(yaw) * dx + math.sin(yaw) * dy  # goal in the ego frame
        left = -math.sin(yaw) * dx + math.cos(yaw) * dy
        distance = math.hypot(dx, dy)
        direction = 1.0 if ahead >= 0.0 else -1.0
        target_speed = direction * min(self.cruise, self.gain * distance)
        accel = (target_speed - d.speed) * 2.0  # [m/s^2], P control of speed
        scale = (
            self.vehicle.max_deceleration
            if accel * d.speed < 0.0
            else self.vehicle.max_acceleration
        )
        heading_to_goal = math.atan2(left, abs(ahead))  # reversing: mirror the steering
        steer = direction * heading_to_goal / self.vehicle.max_steer
        action = np.clip(np.array([accel / scale, steer], dtype=np.float32), -1.0, 1.0)
        return action, state


# --------------------------------------------------------------------------------------
# Collection


def _rl_obs(obs: dict[str, Any], layout) -> dict[str, np.ndarray]:
    """The observation as a learned policy sees it: RL keys, no scan block in the vector.

    ``layout`` is the demonstrator env's :class:`ObservationLayout`; with
    ``expose_scan="observation"`` its vector holds the sensor-pose block between the ego
    state and the rectangles, which an env with ``expose_scan="none"`` does not have.
    """
    out = {k: np.asarray(obs[k], dtype=np.float32).copy() for k in RL_OBS_KEYS}
    if layout.has_scan:
        vec = out["observation"]
        out["observation"] = np.concatenate([vec[: layout.scan_offset], vec[layout.rect_offset :]])
    return out


def collect_demonstrations(
    agent,
    env_id: str,
    env_config: dict[str, Any],
    seeds: Sequence[int],
    agent_name: str = "agent",
    max_steps: int | None = None,
    progress: bool = False,
    steering_noise: float = 0.0,
    noise_hold_steps: int = 5,
    noise_seed: int = 0,
) -> Demonstrations:
    """Run ``agent`` on ``reset(seed=s)`` for every seed and record its steps.

    ``steering_noise`` (DART, Laskey et al. 2017): the executed steering target is the
    agent's plus a noise of this standard deviation (a fraction of ``max_steer``), drawn anew
    every ``noise_hold_steps`` steps, while the recorded label keeps the agent's own
    steering. The demonstrator then shows how it recovers from the small deviations a clone
    will make, where noise-free demonstrations only show its own perfect path. Speed is not
    perturbed, so the longitudinal label (from the realised speed) is the agent's too.

    ``env_config`` is the RL training config; the agent's ``env_overrides`` (the expert's
    ``{"action_mode": "pedals", "expose_scan": "observation", "perception": "lidar"}``) are
    merged over it for the env it drives, except ``perception``, which stays the RL
    config's: it decides only where the observation's rectangles come from, and the
    recorded observations must be the ones the learned policy will get (the expert itself
    reads the scan, its pose, speed and steering, never the rectangles). The scene draw
    depends on the seed and scene config only, so the scenes are the ones of ``env_config``.
    The scan block is cut from the recorded vectors (:func:`_rl_obs`); actions of a
    ``"pedals"`` env are converted with :func:`acceleration_label`.
    """
    import gymnasium as gym

    import autopark_env  # noqa: F401
    from autopark_env.config import EnvConfig

    overrides = dict(getattr(agent, "env_overrides", None) or {})
    config = {**env_config, **overrides}
    config["perception"] = env_config.get("perception", EnvConfig().perception)
    if env_config.get("expose_scan", "none") == "observation":
        raise ValueError("learned policies do not read scans: record with expose_scan 'none'")
    typed = EnvConfig.from_dict(config)
    pedals = typed.action_mode == "pedals"
    kwargs: dict[str, Any] = {"config": config}
    if max_steps is not None:
        kwargs["max_episode_steps"] = int(max_steps)
    env = gym.make(env_id, **kwargs)
    layout = env.unwrapped.layout  # decodes speed and acceleration for the conversion
    steer_index = 3 if pedals else 1
    if steering_noise < 0.0 or noise_hold_steps < 1:
        raise ValueError("steering_noise must be >= 0 and noise_hold_steps >= 1")
    noise_rng = np.random.default_rng(noise_seed)
    buffers: dict[str, list] = {
        name: []
        for name in (
            "obs",
            "next_obs",
            "actions",
            "expert_actions",
            "rewards",
            "terminals",
            "timeouts",
            "successes",
            "collisions",
            "episode_ids",
        )
    }
    episode_success = []
    iterator = seeds
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(seeds, desc="demonstrations", unit="episode")
    try:
        for episode, seed in enumerate(iterator):
            if hasattr(agent, "reset"):
                agent.reset(int(seed))
            obs, info = env.reset(seed=int(seed))
            done, step, noise = False, 0, 0.0
            while not done:
                raw, _ = agent.predict(obs, deterministic=True)
                raw = np.asarray(raw, dtype=np.float32)
                before = layout.decode(obs) if pedals else None
                executed = raw
                if steering_noise > 0.0:
                    if step % noise_hold_steps == 0:
                        noise = float(noise_rng.normal(0.0, steering_noise))
                    executed = raw.copy()
                    executed[steer_index] = np.clip(raw[steer_index] + noise, -1.0, 1.0)
                step += 1
                next_obs, reward, terminated, truncated, info = env.step(executed)
                if pedals:
                    action = acceleration_label(
                        before.speed,
                        before.acceleration,
                        float(info["speed"]),
                        float(raw[3]),
                        typed.vehicle,
                        typed.substeps,
                        typed.simulation_dt,
                        typed.pedal_lag_s,
                    )
                else:
                    action = np.clip(raw, -1.0, 1.0).astype(np.float32)
                buffers["obs"].append(_rl_obs(obs, layout))
                buffers["next_obs"].append(_rl_obs(next_obs, layout))
                buffers["actions"].append(action)
                buffers["expert_actions"].append(raw)
                buffers["rewards"].append(float(reward))
                buffers["terminals"].append(bool(terminated))
                buffers["timeouts"].append(bool(truncated))
                buffers["successes"].append(bool(info.get("is_success", False)))
                buffers["collisions"].append(bool(info.get("collision", False)))
                buffers["episode_ids"].append(episode)
                obs = next_obs
                done = terminated or truncated
            episode_success.append(bool(info.get("is_success", False)))
    finally:
        env.close()
    if not buffers["actions"]:
        raise ValueError("no steps recorded: give at least one seed")

    def stack(items: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
        return {k: np.stack([it[k] for it in items]) for k in RL_OBS_KEYS}

    metadata = {
        "format": FORMAT,
        "env_id": env_id,
        "env_config": env_config,
        "agent_env_config": config,
        "agent": agent_name,
        "action_conversion": (
            "acceleration_label (agents/imitation.py)"
            if pedals
            else "none (agent acts in acceleration mode)"
        ),
        "observation_keys": list(RL_OBS_KEYS),
        "steering_noise": steering_noise,
        "noise_hold_steps": noise_hold_steps,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    return Demonstrations(
        observations=stack(buffers["obs"]),
        next_observations=stack(buffers["next_obs"]),
        actions=np.stack(buffers["actions"]).astype(np.float32),
        expert_actions=np.stack(buffers["expert_actions"]).astype(np.float32),
        rewards=np.array(buffers["rewards"], dtype=np.float32),
        terminals=np.array(buffers["terminals"], dtype=bool),
        timeouts=np.array(buffers["timeouts"], dtype=bool),
        successes=np.array(buffers["successes"], dtype=bool),
        collisions=np.array(buffers["collisions"], dtype=bool),
        episode_ids=np.array(buffers["episode_ids"], dtype=np.int64),
        episode_seeds=np.array([int(s) for s in seeds], dtype=np.int64),
        episode_success=np.array(episode_success, dtype=bool),
        metadata=metadata,
    )


# --------------------------------------------------------------------------------------
# Behaviour cloning

_SQUASH_LIMIT = 0.99
"""SAC/TQC actions are tanh-squashed: targets at exactly +-1 (full lock, full brake) would
push the pre-squash mean to infinity, so they are regressed to +-0.99 (atanh = 2.65)."""


def build_bc_model(
    target: str,
    env,
    policy_kwargs: dict[str, Any] | None = None,
    seed: int = 0,
    device: str = "cpu",
):
    """An untrained SB3 model of ``target`` ('sac-her', 'tqc-her', 'ppo') whose policy BC fits.

    Off-policy models get a one-transition plain replay buffer: BC never fills it, and the
    saved zip then loads without the training env (HER needs one).
    """
    from agents.training import algo_class

    cls = algo_class(target)
    kwargs: dict[str, Any] = {
        "policy_kwargs": dict(policy_kwargs or {}),
        "seed": seed,
        "device": device,
        "verbose": 0,
    }
    if target in ("sac-her", "tqc-her"):
        kwargs.update(buffer_size=1, learning_starts=0)
    return cls("MultiInputPolicy", env, **kwargs)


def _policy_action(model, obs_t):
    """The deterministic action tensor of ``model``'s policy for a batch of observations."""
    if getattr(model, "actor", None) is not None:
        return model.actor(obs_t, deterministic=True)
    return model.policy.get_distribution(obs_t).distribution.mean


def train_bc(
    model,
    demos: Demonstrations,
    epochs: int = 50,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    weight_decay: float = 0.0,
    validation_fraction: float = 0.1,
    seed: int = 0,
    progress: bool = False,
) -> dict[str, list[float]]:
    """Fit ``model``'s policy to ``demos.actions`` by MSE; return per-epoch losses.

    Validation holds out whole episodes (the last ``validation_fraction`` of them, at least
    one when there are two or more), so it measures generalisation to unseen scenes.
    Returns ``{"train_loss": [...], "val_loss": [...]}``; the first entry of each is the
    loss before any update.
    """
    if len(demos) == 0:
        raise ValueError("no demonstration steps to clone")
    return fit_policy(
        model,
        demos.observations,
        demos.actions,
        demos.episode_ids,
        epochs=epochs,
        batch_size=batch_size,
        learning_rate=learning_rate,
        weight_decay=weight_decay,
        validation_fraction=validation_fraction,
        seed=seed,
        progress=progress,
    )


FIT_LOSSES = ("mse", "l1")
"""Regression losses of :func:`fit_policy`."""

VALIDATION_SPLITS = ("last", "spread")
"""Which episodes :func:`fit_policy` holds out: the last ones, or ones spread by their id."""


def held_out_episodes(episodes: np.ndarray, fraction: float, split: str) -> np.ndarray:
    """The episode ids of ``episodes`` (sorted, unique) that a fit validates on.

    ``"last"``: the last ``fraction`` of them (at least one of two or more). Right for a
    fixed set of demonstrations; wrong for DAgger, whose episodes are numbered in the order
    they were driven: there the last tenth is the newest rounds, the clone's own latest
    mistakes, which its fits then never learned from until three or four rounds later.
    ``"spread"``: each episode is held out when a multiplicative hash of its id falls
    below ``fraction``, so the share is the same in every round and an episode keeps its
    side as the data set grows (at least one of two or more, the last, when none falls).
    """
    episodes = np.asarray(episodes)
    if split not in VALIDATION_SPLITS:
        raise ValueError(f"validation split must be one of {VALIDATION_SPLITS}, got {split!r}")
    n = int(math.floor(fraction * len(episodes)))
    if fraction > 0 and len(episodes) >= 2:
        n = max(1, n)
    if n == 0:
        return episodes[:0]
    if split == "last":
        return episodes[len(episodes) - n :]
    # Knuth's multiplicative hash of the id, as a fraction of 2^32.
    u = (episodes.astype(np.uint64) * np.uint64(2654435761)) % np.uint64(2**32)
    chosen = episodes[u.astype(np.float64) / 2.0**32 < fraction]
    return chosen if len(chosen) else episodes[-1:]


def fit_policy(
    model,
    observations: dict[str, np.ndarray],
    targets: np.ndarray,
    episode_ids: np.ndarray,
    epochs: int = 50,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    weight_decay: float = 0.0,
    validation_fraction: float = 0.1,
    seed: int = 0,
    progress: bool = False,
    loss: str = "mse",
    validation_split: str = "last",
) -> dict[str, list[float]]:
    """Regress ``model``'s deterministic policy output on ``targets`` (N, A).

    ``loss``: ``"mse"`` (the conditional mean) or ``"l1"`` (the conditional median: where
    the labels of similar states fall into two groups, such as "set off forward" and "set
    off in reverse" at a cusp, the median lies in the larger group, the mean between them,
    at "stand still"). The reported train / validation losses are the MSE either way.

    ``targets`` are in the policy's own output units: [-1, 1] per action dimension for
    SAC/TQC (SB3 rescales to the action box afterwards), the Gaussian mean for PPO.
    ``episode_ids`` (N,) group the rows into episodes for the validation split
    (``validation_split``, :func:`held_out_episodes`: "last" for BC, "spread" for DAgger).
    Used by BC and by DAgger (:mod:`agents.dagger`).
    """
    import torch

    targets = np.asarray(targets, dtype=np.float32)
    episode_ids = np.asarray(episode_ids)
    if len(targets) == 0:
        raise ValueError("no steps to fit")
    if epochs < 1 or batch_size < 1:
        raise ValueError(f"epochs and batch_size must be >= 1, got {epochs}, {batch_size}")
    if loss not in FIT_LOSSES:
        raise ValueError(f"loss must be one of {FIT_LOSSES}, got {loss!r}")
    if len(episode_ids) != len(targets):
        raise ValueError(f"episode_ids has {len(episode_ids)} rows, targets {len(targets)}")
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    held_out = held_out_episodes(np.unique(episode_ids), validation_fraction, validation_split)
    val_mask = np.isin(episode_ids, held_out)
    train_idx = np.flatnonzero(~val_mask)
    val_idx = np.flatnonzero(val_mask)
    policy = model.policy
    obs_t, _ = policy.obs_to_tensor({k: v for k, v in observations.items()})
    target = torch.as_tensor(targets, dtype=torch.float32, device=policy.device)
    if getattr(model, "actor", None) is not None:
        target = target.clamp(-_SQUASH_LIMIT, _SQUASH_LIMIT)
        params = list(model.actor.parameters())
    else:
        params = [
            p
            for n, p in policy.named_parameters()
            if not n.startswith(("mlp_extractor.value_net", "value_net", "vf_features"))
        ]
    optimizer = torch.optim.Adam(params, lr=learning_rate, weight_decay=weight_decay)

    def loss_on(idx: np.ndarray) -> float:
        if len(idx) == 0:
            return math.nan
        with torch.no_grad():
            total = 0.0
            for start in range(0, len(idx), 4096):
                chunk = torch.as_tensor(idx[start : start + 4096], device=policy.device)
                pred = _policy_action(model, {k: v[chunk] for k, v in obs_t.items()})
                total += float(((pred - target[chunk]) ** 2).sum())
            return total / (len(idx) * target.shape[1])

    policy.set_training_mode(False)
    history = {"train_loss": [loss_on(train_idx)], "val_loss": [loss_on(val_idx)]}
    epochs_iter = range(epochs)
    if progress:
        from tqdm.auto import tqdm

        epochs_iter = tqdm(epochs_iter, desc="behaviour cloning", unit="epoch")
    for _ in epochs_iter:
        policy.set_training_mode(True)
        order = rng.permutation(train_idx)
        for start in range(0, len(order), batch_size):
            batch = torch.as_tensor(order[start : start + batch_size], device=policy.device)
            pred = _policy_action(model, {k: v[batch] for k, v in obs_t.items()})
            error = pred - target[batch]
            objective = torch.mean(error**2) if loss == "mse" else torch.mean(error.abs())
            optimizer.zero_grad()
            objective.backward()
            optimizer.step()
        policy.set_training_mode(False)
        history["train_loss"].append(loss_on(train_idx))
        history["val_loss"].append(loss_on(val_idx))
    return history


def _plot_bc(history: dict[str, list[float]], out_png: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for key, colour in (("train_loss", "tab:blue"), ("val_loss", "tab:red")):
        values = np.array(history[key], dtype=float)
        if np.isfinite(values).any():
            ax.plot(np.arange(len(values)), values, color=colour, label=key.replace("_", " "))
    ax.set_xlabel("epoch (0: before training)")
    ax.set_ylabel("action MSE")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out_png, dpi=100)
    plt.close(fig)


def train_bc_run(args, hyperparams: dict[str, Any], env_config: dict[str, Any], run_dir: Path):
    """``train.py --algo bc``: demonstrations (loaded or collected), BC, saved model.

    Returns ``(model, model_path, n_transitions)``.
    """
    from agents.training import make_vec_env

    if args.demos is not None:
        demos = Demonstrations.load(args.demos)
        if demos.metadata.get("env_id") != args.env:
            raise ValueError(
                f"demonstrations {args.demos} were recorded on "
                f"{demos.metadata.get('env_id')!r}, not {args.env!r}"
            )
    else:
        from agents.registry import make_agent

        agent = make_agent(args.expert, env_config=env_config, seed=args.seed)
        n = int(hyperparams["demo_episodes"])
        seeds = [DEMO_SEED_BASE + 10_000 * args.seed + k for k in range(n)]
        demos = collect_demonstrations(
            agent,
            args.env,
            env_config,
            seeds,
            agent_name=args.expert,
            progress=args.progress,
            steering_noise=float(hyperparams["steering_noise"]),
            noise_seed=args.seed,
        )
        demos.save(run_dir / "demos.npz")
    clean = demos.successful_only()
    if len(clean) == 0:
        raise ValueError(
            f"none of the {demos.n_episodes} demonstration episodes ended parked: nothing to clone"
        )
    env = make_vec_env(args.env, env_config, 1, args.seed, None)
    try:
        model = build_bc_model(
            hyperparams["target"],
            env,
            hyperparams.get("policy_kwargs"),
            seed=args.seed,
            device=args.device,
        )
        history = train_bc(
            model,
            clean,
            epochs=int(hyperparams["epochs"]),
            batch_size=int(hyperparams["batch_size"]),
            learning_rate=float(hyperparams["learning_rate"]),
            weight_decay=float(hyperparams["weight_decay"]),
            validation_fraction=float(hyperparams["validation_fraction"]),
            seed=args.seed,
            progress=args.progress,
        )
    finally:
        env.close()
    with (run_dir / "bc_loss.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["epoch", "train_loss", "val_loss"])
        for i, (a, b) in enumerate(zip(history["train_loss"], history["val_loss"], strict=True)):
            writer.writerow([i, a, b])
    _plot_bc(
        history,
        run_dir / "curve.png",
        f"BC on {clean.n_episodes} expert episodes ({len(clean)} steps), {args.env}",
    )
    model_path = run_dir / "model.zip"
    model.save(model_path)
    return model, model_path, len(clean)
