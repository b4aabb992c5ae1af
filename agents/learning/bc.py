"""Behaviour cloning (BC): demonstrations of an agent, a policy regressed on them.

Demonstrations
--------------
:func:`collect_demonstrations` runs any agent with ``predict`` (the expert, or a test's
scripted controller) through :func:`~agents.evaluation.episode.rollout` on seeded episodes
and records every step as :class:`~agents.learning.dataset.Transitions` rows: the
observation the learned policies see, the action in the RL agents' ``"acceleration"``
mode, the reward, the episode-end flags and the next observation.

Action conversion. The expert acts in ``action_mode="pedals"`` (accelerator 0-220, brake
0-70, gear, steering target fraction); the learned agents act in ``"acceleration"`` mode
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
that itself.

Behaviour cloning
-----------------
:func:`fit_policy` regresses the rows' actions with the policy network of the target
algorithm (SAC/TQC: the actor's squashed mean ``tanh(mu(s))``; PPO: the Gaussian mean)
with Adam. :func:`train_bc` is ``train.py --algo bc``: demonstrations (loaded or
collected), the fit, a model file of the target algorithm
(:func:`~agents.policies.sb3.save_model`), so ``evaluate.py --agent bc --model PATH`` loads
it and ``train.py --init-from PATH`` copies its policy into a fresh SAC/TQC/PPO
(:func:`agents.learning.rl.init_policy_from`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation.episode import Step, rollout
from agents.evaluation.plots import Line, Panel, plot_curves
from agents.files import write_csv
from agents.learning.dataset import EpisodeRecorder, Transitions
from agents.learning.envs import RL_OBS_KEYS, make_rollout_env, make_vec_env, training_seeds
from agents.policies.registry import make_agent
from agents.policies.sb3 import algo_class, save_model
from autopark_env.config import EnvConfig
from autopark_env.config_utils import check_count, check_range, dataclass_from_dict

__all__ = [
    "BCConfig",
    "FIT_LOSSES",
    "NOISE_HOLD_STEPS",
    "SteeringNoise",
    "TARGETS",
    "acceleration_label",
    "build_bc_model",
    "collect_demonstrations",
    "demonstration_env_config",
    "fit_policy",
    "held_out_episodes",
    "plot_losses",
    "train_bc",
]

FIT_LOSSES = ("mse", "l1")
"""Regression losses of :func:`fit_policy`."""

TARGETS = ("sac-her", "tqc-her", "ppo")
"""Algorithms whose policy BC can fit (and whose zip it saves)."""


@dataclass(frozen=True)
class BCConfig:
    """Hyperparameters of ``train.py --algo bc`` (``--config KEY=VALUE`` sets them)."""

    target: str = "sac-her"
    """Algorithm whose policy is fitted: sac-her, tqc-her or ppo (the weights can start it)."""
    epochs: int = 100
    """Passes over the demonstrations."""
    batch_size: int = 256
    learning_rate: float = 1e-3
    weight_decay: float = 0.0
    validation_fraction: float = 0.1
    """Share of the episodes held out to validate on (:func:`held_out_episodes`)."""
    demo_episodes: int = 50
    """Demonstration episodes to collect when no file is given."""
    steering_noise: float = 0.1
    """DART noise on the demonstrator's executed steering (fraction of full lock, held
    ``NOISE_HOLD_STEPS``): the clone then sees the demonstrator recover."""
    policy_kwargs: dict[str, Any] = field(default_factory=lambda: {"net_arch": [256, 256]})

    def __post_init__(self) -> None:
        if self.target not in TARGETS:
            raise ValueError(f"BCConfig.target must be one of {TARGETS}, got {self.target!r}")
        for name in ("epochs", "batch_size", "demo_episodes"):
            check_count(f"BCConfig.{name}", getattr(self, name), 1)
        check_range("BCConfig.learning_rate", self.learning_rate, 0.0, low_inclusive=False)
        check_range("BCConfig.weight_decay", self.weight_decay, 0.0)
        check_range("BCConfig.validation_fraction", self.validation_fraction, 0.0, 1.0, True, False)
        check_range("BCConfig.steering_noise", self.steering_noise, 0.0, 1.0)
        if not isinstance(self.policy_kwargs, dict):
            raise ValueError(f"BCConfig.policy_kwargs must be a dict, got {self.policy_kwargs!r}")

    @classmethod
    def from_dict(cls, values: dict[str, Any] | None) -> BCConfig:
        """``cls(**values)``; an unknown key is a ``ValueError`` naming it."""
        return dataclass_from_dict(cls, values, "BCConfig")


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

    :param speed: signed rear-axle speed before the action [m/s]
    :param acceleration: lagged longitudinal acceleration before the action [m/s^2] (the
        observation's acceleration entry)
    :param next_speed: speed the demonstrator's action reached [m/s]
    :param steer_fraction: steering target as a fraction of ``max_steer`` (the same in both
        modes)
    :param vehicle: :class:`autopark_env.vehicle_params.VehicleParams`
    :param substeps: the env config's (``EnvConfig``) value, as the next two
    :param simulation_dt: [s]
    :param pedal_lag_s: [s]
    :return: (2,) float32 action, clipped to [-1, 1] (a demonstrated change beyond the car's
        limits is clipped, not extrapolated)
    """
    b = min(1.0, simulation_dt / pedal_lag_s) if pedal_lag_s > 0.0 else 1.0
    keep = [(1.0 - b) ** k for k in range(1, substeps + 1)]
    gain = sum(1.0 - q for q in keep)
    command = ((next_speed - speed) / simulation_dt - acceleration * sum(keep)) / gain
    scale = vehicle.max_deceleration if command * speed < 0.0 else vehicle.max_acceleration
    return np.clip(np.array([command / scale, steer_fraction], dtype=np.float32), -1.0, 1.0)


# --------------------------------------------------------------------------------------
# Demonstrations

NOISE_HOLD_STEPS = 5
"""Steps a DART steering perturbation is held (0.5 s at 10 Hz)."""


class SteeringNoise:
    """DART (Laskey et al. 2017): an agent whose executed steering carries a held noise.

    ``predict`` returns the agent's action with a Gaussian of standard deviation ``sigma``
    (a fraction of full lock) added to its steering entry, drawn anew every ``hold_steps``
    steps of an episode; :attr:`agent_action` keeps the agent's own action of the step. The
    demonstrator so shows how it recovers from the small deviations a clone will make.

    :param agent: the demonstrator
    :param sigma: noise standard deviation (0: the agent's actions as they are)
    :param steer_index: the steering entry of the action (3 in pedal mode, 1 otherwise)
    :param rng: the noise generator (shared by all the episodes of a collection)
    :param hold_steps: steps each draw is held
    """

    def __init__(
        self,
        agent,
        sigma: float,
        steer_index: int,
        rng: np.random.Generator,
        hold_steps: int = NOISE_HOLD_STEPS,
    ) -> None:
        if sigma < 0.0 or hold_steps < 1:
            raise ValueError(f"need sigma >= 0 and hold_steps >= 1, got {sigma}, {hold_steps}")
        self.agent = agent
        self.sigma = float(sigma)
        self.steer_index = steer_index
        self.rng = rng
        self.hold_steps = hold_steps
        self.agent_action: np.ndarray | None = None
        self._step = 0
        self._noise = 0.0

    @property
    def env_overrides(self) -> dict[str, Any]:
        return dict(getattr(self.agent, "env_overrides", None) or {})

    def reset(self, seed: int | None = None) -> None:
        if callable(getattr(self.agent, "reset", None)):
            self.agent.reset(seed)
        self._step = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action, state = self.agent.predict(
            observation, state=state, episode_start=episode_start, deterministic=deterministic
        )
        self.agent_action = np.asarray(action, dtype=np.float32)
        executed = self.agent_action
        if self.sigma > 0.0:
            if self._step % self.hold_steps == 0:
                self._noise = float(self.rng.normal(0.0, self.sigma))
            executed = executed.copy()
            i = self.steer_index
            executed[i] = np.clip(executed[i] + self._noise, -1.0, 1.0)
        self._step += 1
        return executed, state


def demonstration_env_config(agent, env_config: dict[str, Any]) -> dict[str, Any]:
    """The config of the env ``agent`` demonstrates in: ``env_config`` (the RL training
    config) with the agent's ``env_overrides`` over it, except ``perception``.

    ``perception`` stays the RL config's: it decides only where the observation's
    rectangles come from, and the recorded observations must be the ones the learned policy
    will get (the expert reads the scan, its pose, speed and steering, never the
    rectangles). The scene a seed draws depends on the seed and scene config only, so the
    scenes are the ones of ``env_config``.
    """
    if env_config.get("expose_scan", "none") == "observation":
        raise ValueError("learned policies do not read scans: record with expose_scan 'none'")
    config = {**env_config, **dict(getattr(agent, "env_overrides", None) or {})}
    config["perception"] = env_config.get("perception", EnvConfig().perception)
    return config


def collect_demonstrations(
    agent,
    env_id: str,
    env_config: dict[str, Any],
    seeds: Sequence[int],
    agent_name: str = "agent",
    max_steps: int | None = None,
    progress: bool = False,
    steering_noise: float = 0.0,
    noise_seed: int = 0,
) -> Transitions:
    """Run ``agent`` on ``reset(seed=s)`` for every seed and record its steps.

    The env is :func:`demonstration_env_config`'s; the scan block is cut from the recorded
    vectors (:func:`~agents.learning.envs.rl_observation`); the actions of a ``"pedals"``
    env are converted with :func:`acceleration_label`. ``steering_noise``: DART noise
    (:class:`SteeringNoise`, seeded ``noise_seed``) on the executed steering while the
    recorded label keeps the agent's own; speed is not perturbed, so the longitudinal label
    (from the realised speed) is the agent's too.
    """
    config = demonstration_env_config(agent, env_config)
    typed = EnvConfig.from_dict(config)
    pedals = typed.action_mode == "pedals"
    env = make_rollout_env(env_id, config, max_steps)
    layout = env.unwrapped.layout
    driver = SteeringNoise(
        agent, steering_noise, 3 if pedals else 1, np.random.default_rng(noise_seed)
    )

    def label(step: Step) -> np.ndarray:
        raw = driver.agent_action
        if not pedals:
            return np.clip(raw, -1.0, 1.0)
        before = layout.decode(step.observation)
        return acceleration_label(
            before.speed,
            before.acceleration,
            float(step.info["speed"]),
            float(raw[3]),
            typed.vehicle,
            typed.substeps,
            typed.simulation_dt,
            typed.pedal_lag_s,
        )

    recorder = EpisodeRecorder(layout, label, agent_action=lambda _: driver.agent_action, full=True)
    iterator = seeds
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(seeds, desc="demonstrations", unit="episode")
    episodes = []
    try:
        for seed in iterator:
            episodes.append(recorder.episode(rollout(env, driver, seed, on_step=recorder)))
    finally:
        env.close()
    if not episodes:
        raise ValueError("no steps recorded: give at least one seed")
    metadata = {
        "env_id": env_id,
        "env_config": env_config,
        "agent_env_config": config,
        "agent": agent_name,
        "action_conversion": "acceleration_label" if pedals else "none (acceleration mode)",
        "observation_keys": list(RL_OBS_KEYS),
        "steering_noise": steering_noise,
        "noise_hold_steps": driver.hold_steps,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    return Transitions.concatenate(episodes, metadata=metadata)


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
    kwargs: dict[str, Any] = {
        "policy_kwargs": dict(policy_kwargs or {}),
        "seed": seed,
        "device": device,
        "verbose": 0,
    }
    if target in ("sac-her", "tqc-her"):
        kwargs.update(buffer_size=1, learning_starts=0)
    return algo_class(target)("MultiInputPolicy", env, **kwargs)


def _policy_action(model, obs_t):
    """The deterministic action tensor of ``model``'s policy for a batch of observations."""
    if getattr(model, "actor", None) is not None:
        return model.actor(obs_t, deterministic=True)
    return model.policy.get_distribution(obs_t).distribution.mean


def held_out_episodes(episodes: np.ndarray, fraction: float) -> np.ndarray:
    """The episode ids of ``episodes`` (sorted, unique) that a fit validates on.

    Each episode is held out when a multiplicative hash of its id falls below
    ``fraction``, so the share is the same in every DAgger round and an episode keeps its
    side as the data set grows; at least one of two or more (the last, when none falls).
    """
    episodes = np.asarray(episodes)
    n = int(math.floor(fraction * len(episodes)))
    if fraction > 0 and len(episodes) >= 2:
        n = max(1, n)
    if n == 0:
        return episodes[:0]
    # Knuth's multiplicative hash of the id, as a fraction of 2^32.
    u = (episodes.astype(np.uint64) * np.uint64(2654435761)) % np.uint64(2**32)
    chosen = episodes[u.astype(np.float64) / 2.0**32 < fraction]
    return chosen if len(chosen) else episodes[-1:]


def fit_policy(
    model,
    data: Transitions,
    epochs: int = 50,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    weight_decay: float = 0.0,
    validation_fraction: float = 0.1,
    seed: int = 0,
    progress: bool = False,
    loss: str = "mse",
) -> dict[str, list[float]]:
    """Regress ``model``'s deterministic policy output on ``data.actions`` (N, A).

    The actions are in the policy's own output units: [-1, 1] per action dimension for
    SAC/TQC (SB3 rescales to the action box afterwards), the Gaussian mean for PPO.
    Validation holds out whole episodes (:func:`held_out_episodes`), so it measures
    generalisation to unseen scenes.

    :param loss: ``"mse"`` (the conditional mean) or ``"l1"`` (the conditional median:
        where the labels of similar states fall into two groups, such as "set off forward"
        and "set off in reverse" at a cusp, the median lies in the larger group, the mean
        between them, at "stand still"); the reported losses are the MSE either way
    :return: ``{"train_loss": [...], "val_loss": [...]}``, the first entry of each the loss
        before any update
    """
    import torch

    if len(data) == 0:
        raise ValueError("no steps to fit")
    if epochs < 1 or batch_size < 1:
        raise ValueError(f"epochs and batch_size must be >= 1, got {epochs}, {batch_size}")
    if loss not in FIT_LOSSES:
        raise ValueError(f"loss must be one of {FIT_LOSSES}, got {loss!r}")
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    held_out = held_out_episodes(np.unique(data.episode_ids), validation_fraction)
    val_mask = np.isin(data.episode_ids, held_out)
    train_idx = np.flatnonzero(~val_mask)
    val_idx = np.flatnonzero(val_mask)
    policy = model.policy
    obs_t, _ = policy.obs_to_tensor(dict(data.observations))
    target = torch.as_tensor(data.actions, dtype=torch.float32, device=policy.device)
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


def plot_losses(history: dict[str, list[float]], out_png: Path, title: str) -> Path:
    """The train and validation MSE of a fit per epoch (log scale)."""
    lines = [
        Line(key.replace("_", " "), list(range(len(history[key]))), history[key])
        for key in ("train_loss", "val_loss")
        if np.isfinite(np.asarray(history[key], dtype=float)).any()
    ]
    panel = Panel("action MSE", lines, xlabel="epoch (0: before training)", log_y=True)
    return plot_curves([panel], out_png, title=title)


def train_bc(
    config: BCConfig,
    env_id: str,
    env_config: dict[str, Any],
    run_dir: Path,
    *,
    seed: int = 0,
    expert: str = "expert",
    demos: str | Path | None = None,
    device: str = "cpu",
    progress: bool = False,
):
    """``train.py --algo bc``: demonstrations, the fit on their parked episodes, the model.

    :param demos: a demonstration file (:meth:`Transitions.load`; recorded on ``env_id``);
        None: ``config.demo_episodes`` episodes of agent ``expert`` on
        :func:`~agents.learning.envs.training_seeds`, saved to ``run_dir/demos.npz``
    :return: ``(model, model_path, n_transitions)``; writes ``bc_loss.csv``, ``curve.png``
        and ``model.zip`` to ``run_dir``
    """
    if demos is not None:
        data = Transitions.load(demos)
        if data.metadata.get("env_id") != env_id:
            raise ValueError(
                f"demonstrations {demos} were recorded on "
                f"{data.metadata.get('env_id')!r}, not {env_id!r}"
            )
    else:
        agent = make_agent(expert, env_config=env_config, seed=seed)
        data = collect_demonstrations(
            agent,
            env_id,
            env_config,
            training_seeds(seed, config.demo_episodes),
            agent_name=expert,
            progress=progress,
            steering_noise=config.steering_noise,
            noise_seed=seed,
        )
        data.save(run_dir / "demos.npz")
    clean = data.successful_only()
    if len(clean) == 0:
        raise ValueError(
            f"none of the {data.n_episodes} demonstration episodes ended parked: nothing to clone"
        )
    env = make_vec_env(env_id, env_config, 1, seed)
    try:
        model = build_bc_model(config.target, env, config.policy_kwargs, seed=seed, device=device)
        history = fit_policy(
            model,
            clean,
            epochs=config.epochs,
            batch_size=config.batch_size,
            learning_rate=config.learning_rate,
            weight_decay=config.weight_decay,
            validation_fraction=config.validation_fraction,
            seed=seed,
            progress=progress,
        )
    finally:
        env.close()
    losses = zip(history["train_loss"], history["val_loss"], strict=True)
    rows = [[i, a, b] for i, (a, b) in enumerate(losses)]
    write_csv(run_dir / "bc_loss.csv", ["epoch", "train_loss", "val_loss"], rows)
    title = f"BC on {clean.n_episodes} episodes of {expert} ({len(clean)} steps), {env_id}"
    plot_losses(history, run_dir / "curve.png", title)
    model_path = save_model(model, run_dir / "model.zip")
    return model, model_path, len(clean)
