"""DAgger (Ross, Gordon & Bagnell 2011): behaviour cloning on the states the clone visits.

Why. Plain BC (:mod:`agents.imitation`) learns from the expert's own states only; a clone
that drifts a few cm at the switching point of a parallel manoeuvre meets states it never
saw and compounds the error (``models/README.md``: the BC clones collide in 95-100 %).
DAgger lets the clone drive and asks the expert, at every state the clone reaches, what
it would do there; the aggregated data set is re-fitted after every round.

The expert as the oracle. :class:`agents.expert.ExpertAgent` is a closed-loop system
(LiDAR map, slot detection, planner, path tracker): it reads every observation and
decides from the pose it sees, whoever drove the car there. So it runs *in the shadow*:
it gets every observation, its action is recorded as the label, and the executed action
is the expert's with probability ``beta`` (per step) and the clone's otherwise. When the
clone pulls the car more than ``max_deviation`` off its path the expert stops and plans
again from where the car is, which is exactly the label DAgger wants (how to recover from
here). Round 0 has ``beta = 1`` (plain BC data, with DART steering noise so that the first
clone has seen recoveries); ``beta`` then halves each round down to 0.

The clone acts in ``action_mode="acceleration"`` (normalised acceleration, steering) like
the RL baselines. The expert drives pedals; a pedal action has dead zones (no throttle
below 100 of 220, no brake below 30 of 70) and is bimodal where the expert waits or goes
(brake 70 or accelerator 150 at a standstill), and a regression that averages the two
lands in the dead zones with a little brake on: the first pedal-mode clone stood still at
every cusp. So each label is converted, at the state the clone reached, to the
acceleration command that gives the speed the expert's pedals would give from there:
:class:`PedalShadow` steps a copy of the pedal plant (:class:`autopark_env.dynamics.
PedalPowertrain`, its engaged gear tracked along the episode) from the observed speed and
lagged acceleration, and :func:`agents.imitation.acceleration_label` solves for the
command. When the expert drives (round 0, and its share of later rounds), the env executes
that label, so the acceleration car follows the pedal car's speeds.

Two guards against the clone's failure modes. A clone that stands still (at a cusp, where
the expert's labels are "wait" and "go" on nearly the same state) would fill the data set
with that one state; after ``stall_steps`` still steps the expert drives for as long
(:func:`dagger_rollout`). In pedal mode the expert asks for the next gear at one step per
cusp; the fit sees the request ``gear_lookahead_steps`` early
(:func:`anticipate_gear_changes`), or the clone never shifts.

The expert has memory: it answers from the plan it made, and plans standing. When the
clone drives off that plan the expert wants to plan again and, until the car stands,
answers "full brake" at every step; those *waiting* labels were up to 29 % of a
pure-clone round and taught the clones to brake mid-manoeuvre. So the labelling expert
plans again from the moving car (``ExpertConfig.plan_while_moving``), and the fits leave
out what waiting labels remain (:func:`waiting_labels`; ``models/README.md``).

A second labeller, without that memory: hyperparameter ``labeller="replanning"``
(:class:`agents.replanning_labeller.ReplanningLabeller`) plans a deterministic Hybrid A*
path from whatever state the clone reached (the true scene's obstacles privileged) and
answers in the acceleration mode directly, so its action is the label as it is; no pedal
shadow, no waiting labels, no LiDAR to simulate.

The policy reads the ego-frame observation standardised
(:class:`agents.features.EgoFrameFeatures`), the statistics fitted on round 0's data and
kept. The model is an ordinary SB3 SAC zip (the actor does the driving; ``evaluate.py
--agent dagger --model PATH`` loads it, ``train.py --init-from`` can start SAC from it).

Files a run writes (``train.py --algo dagger``): ``dagger.csv`` (one row per round),
``curve.png`` (clone success and loss per round), ``data.npz`` (the aggregated states and
labels), ``round_<k>.zip`` (each round's fit), ``last.zip``, ``select.csv`` (every round's
clone alone on validation seeds, :func:`select_round`) and ``model.zip`` (the best of them).
"""

from __future__ import annotations

import csv
import math
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.imitation import DEMO_SEED_BASE, _rl_obs, fit_policy
from agents.training import RL_OBS_KEYS

# Indices in the observation vector (autopark_env/observation.py).
_SPEED = 4  # speed / max_speed
_GEAR = 6  # engaged gear

__all__ = [
    "DaggerData",
    "RoundStats",
    "PedalShadow",
    "action_targets",
    "anticipate_gear_changes",
    "beta_schedule",
    "dagger_rollout",
    "dagger_env_config",
    "fit_rows",
    "read_rounds",
    "refit_run",
    "smooth_acceleration_labels",
    "train_dagger",
    "train_dagger_run",
    "validation_seeds",
    "waiting_labels",
]


ACTION_MODES = ("acceleration", "pedals")


def dagger_env_config(env_config: dict[str, Any], action_mode: str = "acceleration") -> dict:
    """The env a DAgger round drives: the RL config, the clone's action mode, the scan.

    ``perception`` stays the RL config's (it decides where the clone's rectangles come
    from); the expert reads the LiDAR scan in the observation whatever it is.
    """
    if action_mode not in ACTION_MODES:
        raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
    return {**env_config, "action_mode": action_mode, "expose_scan": "observation"}


def action_targets(actions: np.ndarray, space) -> np.ndarray:
    """Pedal actions (N, 4) in the env's units -> the policy's [-1, 1] outputs (SB3's scaling)."""
    low = np.asarray(space.low, dtype=np.float64)
    high = np.asarray(space.high, dtype=np.float64)
    a = np.asarray(actions, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != low.shape[0]:
        raise ValueError(f"actions must have shape (N, {low.shape[0]}), got {a.shape}")
    return np.clip(2.0 * (a - low) / (high - low) - 1.0, -1.0, 1.0).astype(np.float32)


class PedalShadow:
    """What the expert's pedals would do from the state the car is in, as an acceleration.

    Holds a :class:`~autopark_env.dynamics.PedalPowertrain` whose engaged gear follows the
    expert's gear requests along the episode (a change is accepted at a standstill only,
    as in the pedal car). :meth:`label` sets its lagged acceleration to the observed one,
    steps it ``substeps`` times with the pedals from the observed speed, and returns the
    ``"acceleration"`` action reaching the same speed (:func:`acceleration_label`).
    """

    def __init__(self, env_config) -> None:
        from autopark_env.config import EnvConfig

        cfg = env_config if isinstance(env_config, EnvConfig) else EnvConfig.from_dict(env_config)
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        from autopark_env.dynamics import PedalPowertrain

        v = self.cfg.vehicle
        self.plant = PedalPowertrain(
            v.max_acceleration,
            v.max_deceleration,
            v.max_speed,
            v.max_reverse_speed,
            lag_s=self.cfg.pedal_lag_s,
        )

    def label(self, speed: float, acceleration: float, pedals: np.ndarray) -> np.ndarray:
        """(2,) float32 acceleration-mode action for the pedal action ``pedals`` (4,)."""
        from agents.imitation import acceleration_label

        cfg = self.cfg
        accelerator, brake, gear, steer = (float(x) for x in pedals)
        self.plant.acceleration = float(acceleration)
        v = float(speed)
        for _ in range(cfg.substeps):
            v = self.plant.step(v, accelerator, brake, 1 if gear >= 0.0 else -1, cfg.simulation_dt)
        return acceleration_label(
            speed,
            acceleration,
            v,
            steer,
            cfg.vehicle,
            cfg.substeps,
            cfg.simulation_dt,
            cfg.pedal_lag_s,
        )


def beta_schedule(rounds: int, decay: float = 0.5, floor: float = 0.0) -> list[float]:
    """``beta`` of each round: 1 for round 0, then ``decay**k``; rounds after the first two
    whose beta falls below 0.1 drive with the clone alone (beta = ``floor``)."""
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    if not 0.0 <= decay < 1.0:
        raise ValueError(f"decay must lie in [0, 1), got {decay}")
    out = []
    for k in range(rounds):
        b = decay**k
        out.append(b if b >= 0.1 else floor)
    return out


@dataclass
class DaggerData:
    """Aggregated DAgger rows: the clone's observation and the expert's label."""

    observations: dict[str, list[np.ndarray]] = field(
        default_factory=lambda: {k: [] for k in RL_OBS_KEYS}
    )
    labels: list[np.ndarray] = field(default_factory=list)
    episode_ids: list[int] = field(default_factory=list)
    rounds: list[int] = field(default_factory=list)
    n_episodes: int = 0

    def __len__(self) -> int:
        return len(self.labels)

    def arrays(self) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        obs = {k: np.stack(v).astype(np.float32) for k, v in self.observations.items()}
        return obs, np.stack(self.labels).astype(np.float32), np.array(self.episode_ids)

    @staticmethod
    def read_arrays(path: str | Path) -> dict[str, np.ndarray]:
        """The arrays of a ``data.npz`` written by :meth:`save`, under its keys
        (``observations/<key>``, ``labels``, ``episode_ids``, ``rounds``); ``ValueError``
        if it is not one."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"no such DAgger data file: {path}")
        keys = [f"observations/{k}" for k in RL_OBS_KEYS] + ["labels", "episode_ids", "rounds"]
        with np.load(path, allow_pickle=False) as archive:
            try:
                arrays = {k: archive[k] for k in keys}
            except KeyError as exc:
                raise ValueError(f"{path}: not a DAgger data file ({exc})") from None
        n = len(arrays["labels"])
        if arrays["labels"].ndim != 2 or any(len(a) != n for a in arrays.values()):
            raise ValueError(f"{path}: arrays of different lengths")
        return arrays

    @classmethod
    def load(cls, path: str | Path) -> DaggerData:
        """Read a ``data.npz`` written by :meth:`save` (``ValueError`` if it is not one)."""
        arrays = cls.read_arrays(path)
        ids = arrays["episode_ids"]
        data = cls()
        for k in RL_OBS_KEYS:
            data.observations[k] = list(arrays[f"observations/{k}"])
        data.labels = list(arrays["labels"])
        data.episode_ids = [int(i) for i in ids]
        data.rounds = [int(r) for r in arrays["rounds"]]
        data.n_episodes = int(ids.max()) + 1 if len(ids) else 0
        return data

    def first_rounds(self, rounds: int) -> DaggerData:
        """The rows of rounds ``0 .. rounds - 1`` only (rows are recorded in round order)."""
        if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 1:
            raise ValueError(f"rounds must be an integer >= 1, got {rounds!r}")
        if rounds > self.n_rounds:
            raise ValueError(f"the data holds {self.n_rounds} rounds, asked for the first {rounds}")
        n = int(np.searchsorted(np.asarray(self.rounds), rounds, side="left"))
        out = DaggerData()
        for k in RL_OBS_KEYS:
            out.observations[k] = self.observations[k][:n]
        out.labels = self.labels[:n]
        out.episode_ids = self.episode_ids[:n]
        out.rounds = self.rounds[:n]
        out.n_episodes = max(out.episode_ids) + 1
        return out

    @property
    def n_rounds(self) -> int:
        """Rounds recorded (0 when empty)."""
        return max(self.rounds) + 1 if self.rounds else 0

    def save(self, path: Path) -> Path:
        obs, labels, ids = self.arrays()
        np.savez_compressed(
            path,
            **{f"observations/{k}": v for k, v in obs.items()},
            labels=labels,
            episode_ids=ids,
            rounds=np.array(self.rounds, dtype=np.int64),
        )
        return path


@dataclass
class RoundStats:
    """One DAgger round: who drove, how the episodes ended, the fit."""

    round: int
    beta: float
    episodes: int
    steps: int
    clone_step_fraction: float
    handovers: int
    success_rate: float
    collision_rate: float
    median_final_error_m: float
    dataset_steps: int
    train_loss: float
    val_loss: float
    wall_time_s: float


def dagger_rollout(
    env,
    expert,
    policy,
    seed: int,
    beta: float,
    rng: np.random.Generator,
    data: DaggerData,
    round_index: int,
    steering_noise: float = 0.0,
    noise_hold_steps: int = 5,
    stall_steps: int = 0,
    clone_steering_noise: float = 0.0,
) -> dict[str, Any]:
    """One episode on ``reset(seed)``: the expert labels every step, the mixture drives.

    ``env``: a :func:`dagger_env_config` env. ``expert``: a pedal-mode agent (reads the
    full observation, scan included). ``policy``: an SB3 model (or None in round 0, when
    ``beta`` must be 1). Per step the expert's label (its pedals as an acceleration, see
    :class:`PedalShadow`) is executed with probability ``beta``, else the clone's action;
    DART steering noise (fraction of full lock, held ``noise_hold_steps``) is added to the
    expert's executed steering only, and ``clone_steering_noise`` (the same, held as long)
    to the clone's: with ``beta = 0`` the clone's own path is all the data, and the noise
    shows the labeller the states just beside it, where a clone that drifts must recover
    (DART, Laskey et al. 2017, applied to the learner). Every step appends (clone
    observation, label) to ``data``. Returns the episode's outcome.

    ``stall_steps`` (0: off): once the clone has driven that many steps in a row without
    the car moving (below ``GEAR_CHANGE_SPEED``, and not parked: a parked car ends the
    episode), the expert drives the next ``stall_steps`` steps. A clone stuck at a cusp
    would otherwise fill the data set with one state a thousand times (pure-clone rounds
    were 86 % standstill rows) and never show the expert the rest of the manoeuvre.
    """
    from autopark_env.dynamics import GEAR_CHANGE_SPEED

    if policy is None and beta < 1.0:
        raise ValueError("a round without a clone must have beta = 1")
    layout = env.unwrapped.layout
    pedals_mode = env.unwrapped.config.action_mode == "pedals"
    # A labeller that answers in the env's acceleration mode (ReplanningLabeller) is its own
    # label; the paper's expert answers in pedals, converted at the clone's state.
    direct = not pedals_mode and getattr(expert, "action_mode", "pedals") == "acceleration"
    shadow = None if pedals_mode or direct else PedalShadow(env.unwrapped.config)
    steer_index = 3 if pedals_mode else 1
    expert.reset(int(seed))
    obs, info = env.reset(seed=int(seed))
    episode = data.n_episodes
    data.n_episodes += 1
    done, steps, clone_steps, noise = False, 0, 0, 0.0
    still, handover, handovers = 0, 0, 0
    while not done:
        pedals, _ = expert.predict(obs, deterministic=True)
        pedals = np.asarray(pedals, dtype=np.float32)
        if pedals_mode:
            expert_action = pedals
            label = action_targets(pedals[None], env.action_space)[0]
        elif direct:
            expert_action = label = pedals
        else:
            dec = layout.decode(obs)
            expert_action = label = shadow.label(dec.speed, dec.acceleration, pedals)
        rl = _rl_obs(obs, layout)
        clone_drives = policy is not None and rng.random() >= beta
        if handover > 0:
            handover -= 1
            clone_drives = False
        noisy = steering_noise
        if clone_drives:
            action, _ = policy.predict(rl, deterministic=True)
            action = np.asarray(action, dtype=np.float32)
            clone_steps += 1
            noisy = clone_steering_noise
            moving = abs(env.unwrapped.vehicle.speed) >= GEAR_CHANGE_SPEED
            still = 0 if moving else still + 1
            if stall_steps > 0 and still >= stall_steps:
                handover, still, handovers = stall_steps, 0, handovers + 1
        else:
            still = 0
            action = expert_action.copy()
        if noisy > 0.0:
            if steps % noise_hold_steps == 0:
                noise = float(rng.normal(0.0, 1.0))
            action[steer_index] = np.clip(action[steer_index] + noisy * noise, -1.0, 1.0)
        for k in RL_OBS_KEYS:
            data.observations[k].append(rl[k])
        data.labels.append(label)
        data.episode_ids.append(episode)
        data.rounds.append(round_index)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        done = terminated or truncated
    return {
        "seed": int(seed),
        "steps": steps,
        "clone_steps": clone_steps,
        "handovers": handovers,
        "success": bool(info.get("is_success", False)),
        "collision": bool(info.get("collision", False)),
        "final_position_error_m": float(info.get("position_error_m", math.nan)),
    }


def anticipate_gear_changes(
    labels: np.ndarray, gears: np.ndarray, episode_ids: np.ndarray, steps: int
) -> np.ndarray:
    """Pedal labels with each gear change asked for up to ``steps`` steps early.

    The expert asks for the next gear at the one step where the car has stopped at a cusp
    (``gears``, the observed engaged gear, differs from the label's there): about 1 % of the
    steps, on observations nearly identical to the step before, where it still asked for
    the old gear. A regression averages the two and the clone never shifts (it stood at
    the first cusp, brake on: ``models/README.md``). Asking early changes nothing on the
    car (:class:`~autopark_env.dynamics.PedalPowertrain` accepts a change only below
    ``GEAR_CHANGE_SPEED``), and makes the gear label a function of where the car is: the
    next gear from ``steps`` steps before the cusp on. The look-back stays in the episode
    and stops at the previous change. Returns a copy; ``labels`` (N, 4) in
    :func:`action_targets` units, the gear in column 2; each episode's rows contiguous and
    in step order (as :class:`DaggerData` records them).
    """
    out = np.array(labels, dtype=np.float32, copy=True)
    if steps <= 0 or len(out) == 0:
        return out
    engaged = np.where(np.asarray(gears) >= 0.0, 1.0, -1.0)
    wanted = np.where(out[:, 2] >= 0.0, 1.0, -1.0)
    changes = np.flatnonzero(wanted != engaged)
    for i in changes:
        j = i - 1
        while (
            j >= 0
            and i - j <= steps
            and episode_ids[j] == episode_ids[i]
            and wanted[j] == engaged[j]
        ):
            out[j, 2] = wanted[i]
            j -= 1
    return out


def smooth_acceleration_labels(
    labels: np.ndarray, episode_ids: np.ndarray, window: int
) -> np.ndarray:
    """Acceleration-mode labels with column 0 (acceleration) averaged over ``window`` steps.

    A centred moving average within each episode (shorter at its ends). Why: at creep
    speeds the expert's fuzzy pedals alternate between accelerator and brake from one step
    to the next (its first 30 steps: +0.7, +0.67, -1, +0.34, +0.29, -0.23, ...), a cycle it
    leaves through its own speed-profile state. A memoryless clone fitted on those labels
    learned "go" at a standstill and "brake" at +0.01 m/s and dithered at the start for the
    whole episode (``models/README.md``); the average is the expert's creep. Returns a copy;
    each episode's rows contiguous and in step order (as :class:`DaggerData` records them).
    """
    out = np.array(labels, dtype=np.float32, copy=True)
    if window <= 1 or len(out) == 0:
        return out
    ids = np.asarray(episode_ids)
    half = window // 2
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])
    ends = np.r_[starts[1:], len(ids)]
    for a, b in zip(starts, ends, strict=True):
        col = out[a:b, 0].astype(np.float64)
        csum = np.concatenate([[0.0], np.cumsum(col)])
        i = np.arange(b - a)
        lo, hi = np.maximum(i - half, 0), np.minimum(i + half + 1, b - a)
        out[a:b, 0] = (csum[hi] - csum[lo]) / (hi - lo)
    return out


def launch_labels(labels: np.ndarray, speeds: np.ndarray, launch: float) -> np.ndarray:
    """Acceleration-mode labels with each set-off from a standstill at least ``launch``.

    A row stands when the car is slower than ``GEAR_CHANGE_SPEED`` (``speeds`` in m/s); its
    label sets off when its acceleration is at least 0.05 either way, and that one gets
    the magnitude ``max(|a|, launch)``, its sign kept. Why: the replanning labeller sets off
    towards its creep speed with ``speed_gain * creep_speed``, 0.2 of full acceleration,
    and a clone whose answer is 0.1 off then stands, or dithers between the gears (the
    parallel clone's time-outs: 22-83 % of their steps standing while nearly every label said
    go; ``models/README.md``). A stronger set-off leaves the clone's sign far from 0; the
    labeller's own labels take the speed back once the car moves. Measured on parallel: no
    gain (72-78 % of validation; off by default, ``launch_acceleration=0``). Returns a copy.
    """
    from autopark_env.dynamics import GEAR_CHANGE_SPEED

    out = np.array(labels, dtype=np.float32, copy=True)
    if launch <= 0.0 or len(out) == 0:
        return out
    a = out[:, 0]
    sets_off = (np.abs(np.asarray(speeds)) < GEAR_CHANGE_SPEED) & (np.abs(a) >= 0.05)
    out[sets_off, 0] = np.sign(a[sets_off]) * np.maximum(np.abs(a[sets_off]), launch)
    return out


def waiting_labels(labels: np.ndarray, speeds: np.ndarray, pedals_mode: bool) -> np.ndarray:
    """Rows whose label is the expert waiting, not driving: (N,) bool.

    The expert plans standing: once it decides to plan again (the car more than
    ``max_deviation`` off its path, which is most of the time when the clone drives its own
    way) it answers with its hold action (full brake, wheels centred:
    ``ExpertAgent._brake``) until the car stands, and a clone that keeps moving gets that
    answer at every step. Rounds driven by the perpendicular clone alone were 11-29 %
    such rows (0-0.4 % in rounds 0-3); fitted on, they taught the clone to brake in the
    middle of its manoeuvres (``models/README.md``). They are what the expert says when it
    has no answer for this state, so the fit leaves them out. A row waits when its
    steering label is exactly 0 (the tracker's steering never is, to float precision)
    while the car moves (``speeds``, m/s, above ``GEAR_CHANGE_SPEED``). ``labels`` in the
    fit's units: acceleration mode (acceleration, steering), pedal mode
    :func:`action_targets` (steering in column 3).
    """
    from autopark_env.dynamics import GEAR_CHANGE_SPEED

    labels = np.asarray(labels)
    steer = labels[:, 3] if pedals_mode else labels[:, 1]
    return (steer == 0.0) & (np.abs(np.asarray(speeds)) > GEAR_CHANGE_SPEED)


def fit_rows(
    obs: dict[str, np.ndarray],
    labels: np.ndarray,
    ids: np.ndarray,
    *,
    pedals_mode: bool,
    max_speed: float,
    smoothing_steps: int = 0,
    gear_lookahead_steps: int = 0,
    drop_waiting: bool = False,
    launch_acceleration: float = 0.0,
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """The rows and targets a fit sees: the label transforms, then no waiting labels.

    Acceleration mode: :func:`smooth_acceleration_labels` over ``smoothing_steps``, then
    :func:`launch_labels` with ``launch_acceleration``; pedal mode:
    :func:`anticipate_gear_changes` by ``gear_lookahead_steps``. With ``drop_waiting`` the
    rows of :func:`waiting_labels` are left out. ``max_speed`` [m/s] turns the observed
    speed back into m/s. Returns ``(observations, targets, ids)``.
    """
    speeds = obs["observation"][:, _SPEED] * max_speed
    if not pedals_mode:
        targets = smooth_acceleration_labels(labels, ids, smoothing_steps)
        targets = launch_labels(targets, speeds, launch_acceleration)
    elif gear_lookahead_steps > 0:
        targets = anticipate_gear_changes(
            labels, obs["observation"][:, _GEAR], ids, gear_lookahead_steps
        )
    else:
        targets = labels
    if not drop_waiting:
        return obs, targets, ids
    keep = ~waiting_labels(labels, speeds, pedals_mode)
    return {k: v[keep] for k, v in obs.items()}, targets[keep], ids[keep]


def train_dagger(
    model,
    expert,
    env,
    rounds: int,
    episodes_per_round: int,
    seeds: Sequence[int],
    epochs: int,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    beta_decay: float = 0.5,
    steering_noise: float = 0.1,
    seed: int = 0,
    max_minutes: float | None = None,
    on_round=None,
    first_round_episodes: int | None = None,
    data: DaggerData | None = None,
    gear_lookahead_steps: int = 0,
    stall_steps: int = 0,
    smoothing_steps: int = 0,
    resume_fit: str = "fresh",
    drop_waiting: bool = False,
    loss: str = "mse",
    launch_acceleration: float = 0.0,
    validation_split: str = "spread",
    clone_steering_noise: float = 0.0,
) -> tuple[DaggerData, list[RoundStats]]:
    """Run the DAgger rounds on ``env`` (a :func:`dagger_env_config` env); fit ``model``.

    ``seeds``: enough episode seeds for every round, used in order; round 0 (the expert
    alone) runs ``first_round_episodes`` (default ``episodes_per_round``).
    ``on_round(k, model, stats, data)`` is called after each round's fit (checkpoints).
    ``data``: the rows of an earlier run (:meth:`DaggerData.load`) to continue from: its
    rounds are not run again, the feature statistics come from its round 0, ``model`` is
    fitted on them before the next round (whose clone drives), and the seeds of each
    round stay the ones of an uninterrupted run. Stops
    early, after a complete round, once ``max_minutes`` of wall clock have passed.
    ``gear_lookahead_steps`` (pedal mode): the fit sees each gear change asked for that
    many steps early (:func:`anticipate_gear_changes`); ``data`` keeps the expert's labels.
    ``stall_steps``: the expert takes over from a stalled clone (:func:`dagger_rollout`).
    ``smoothing_steps`` (acceleration mode): the fit sees the acceleration labels averaged
    over that many steps (:func:`smooth_acceleration_labels`).
    ``resume_fit`` (with ``data``): how ``model`` meets the earlier rows before the next
    round: ``"fresh"`` (feature statistics from their round 0, then a fit), ``"warm"``
    (``model`` is an earlier run's round model, statistics included: fitted on from its
    weights) or ``"none"`` (``model`` is already the fit of ``data``: it drives as it is).
    A fresh fit does not reproduce a run's warm fits (``models/README.md``).
    ``drop_waiting``: the fits leave out the expert's waiting labels
    (:func:`waiting_labels`); ``data`` keeps them.
    ``loss``: the fits' regression loss (:func:`agents.imitation.fit_policy`).
    ``launch_acceleration`` (acceleration mode): the fits see every set-off from a
    standstill at least this strong (:func:`launch_labels`); ``data`` keeps the labels.
    ``validation_split``: which episodes the fits hold out
    (:func:`agents.imitation.held_out_episodes`; "last" was the newest rounds).
    ``clone_steering_noise``: DART noise on the clone's executed steering
    (:func:`dagger_rollout`).
    """
    from agents.features import set_feature_statistics

    if episodes_per_round < 1 or epochs < 1:
        raise ValueError("episodes_per_round and epochs must be >= 1")
    seeds = list(seeds)
    first = episodes_per_round if first_round_episodes is None else int(first_round_episodes)
    if first < 1:
        raise ValueError(f"first_round_episodes must be >= 1, got {first}")
    counts = [first] + [episodes_per_round] * (rounds - 1)
    if len(seeds) < sum(counts):
        raise ValueError(f"need {sum(counts)} seeds, got {len(seeds)}")
    bounds = np.concatenate([[0], np.cumsum(counts)])
    betas = beta_schedule(rounds, beta_decay)
    rng = np.random.default_rng(seed)
    pedals_mode = env.unwrapped.config.action_mode == "pedals"
    max_speed = float(env.unwrapped.config.vehicle.max_speed)

    def rows(obs: dict[str, np.ndarray], labels: np.ndarray, ids: np.ndarray):
        return fit_rows(
            obs,
            labels,
            ids,
            pedals_mode=pedals_mode,
            max_speed=max_speed,
            smoothing_steps=smoothing_steps,
            gear_lookahead_steps=gear_lookahead_steps,
            drop_waiting=drop_waiting,
            launch_acceleration=launch_acceleration,
        )

    resumed = data is not None and len(data) > 0
    if data is None:
        data = DaggerData()
    start = data.n_rounds
    if resume_fit not in ("fresh", "warm", "none"):
        raise ValueError(f"resume_fit must be 'fresh', 'warm' or 'none', got {resume_fit!r}")
    if resumed and resume_fit != "none":
        # Continue an earlier run: its labels, then the next round. "fresh": the feature
        # statistics of its round 0 and a fit of ``model`` from where it is; "warm": the
        # model (an earlier run's, statistics included) is fitted on as it is.
        obs, labels, ids = data.arrays()
        if resume_fit == "fresh":
            set_feature_statistics(model, obs["observation"][np.array(data.rounds) == 0])
        fit_policy(
            model,
            *rows(obs, labels, ids),
            epochs=epochs,
            batch_size=batch_size,
            learning_rate=learning_rate,
            validation_fraction=0.1,
            seed=seed + start - 1,
            loss=loss,
            validation_split=validation_split,
        )
    if resumed:
        rng = np.random.default_rng([seed, start])
    history: list[RoundStats] = []
    t0 = time.monotonic()
    for k, beta in enumerate(betas):
        if k < start:
            continue
        t_round = time.monotonic()
        policy = model if k > 0 else None
        outcomes = [
            dagger_rollout(
                env,
                expert,
                policy,
                s,
                beta,
                rng,
                data,
                k,
                steering_noise=steering_noise if beta > 0 else 0.0,
                stall_steps=stall_steps,
                clone_steering_noise=clone_steering_noise,
            )
            for s in seeds[bounds[k] : bounds[k + 1]]
        ]
        obs, labels, ids = data.arrays()
        if k == 0:
            set_feature_statistics(model, obs["observation"])
        fit = fit_policy(
            model,
            *rows(obs, labels, ids),
            epochs=epochs,
            batch_size=batch_size,
            learning_rate=learning_rate,
            validation_fraction=0.1,
            seed=seed + k,
            loss=loss,
            validation_split=validation_split,
        )
        steps = sum(o["steps"] for o in outcomes)
        stats = RoundStats(
            round=k,
            beta=beta,
            episodes=len(outcomes),
            steps=steps,
            clone_step_fraction=sum(o["clone_steps"] for o in outcomes) / max(steps, 1),
            handovers=sum(o["handovers"] for o in outcomes),
            success_rate=float(np.mean([o["success"] for o in outcomes])),
            collision_rate=float(np.mean([o["collision"] for o in outcomes])),
            median_final_error_m=float(
                np.nanmedian([o["final_position_error_m"] for o in outcomes])
            ),
            dataset_steps=len(data),
            train_loss=float(fit["train_loss"][-1]),
            val_loss=float(fit["val_loss"][-1]),
            wall_time_s=round(time.monotonic() - t_round, 1),
        )
        history.append(stats)
        if on_round is not None:
            on_round(k, model, stats, data)
        if max_minutes is not None and time.monotonic() - t0 > 60.0 * max_minutes:
            break
    return data, history


def read_rounds(run_dir: str | Path) -> list[RoundStats]:
    """The rows of a run's ``dagger.csv`` (``ValueError`` without one)."""
    import dataclasses

    path = Path(run_dir) / "dagger.csv"
    if not path.is_file():
        raise ValueError(f"{run_dir}: no dagger.csv")
    types = {f.name: f.type for f in dataclasses.fields(RoundStats)}
    with path.open(newline="") as fh:
        return [
            RoundStats(
                **{k: int(float(v)) if types[k] in (int, "int") else float(v) for k, v in r.items()}
            )
            for r in csv.DictReader(fh)
        ]


def _plot_rounds(history: list[RoundStats], out_png: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = [h.round for h in history]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.5))
    ax1.plot(k, [h.success_rate for h in history], "o-", label="success")
    ax1.plot(k, [h.collision_rate for h in history], "s-", label="collision")
    ax1.plot(k, [h.clone_step_fraction for h in history], "^--", label="clone's share of steps")
    ax1.set_xlabel("round")
    ax1.set_ylabel("fraction of the round's episodes")
    ax1.set_ylim(-0.05, 1.05)
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    ax2.plot(k, [h.train_loss for h in history], "o-", label="train")
    ax2.plot(k, [h.val_loss for h in history], "s-", label="validation")
    ax2.set_yscale("log")
    ax2.set_xlabel("round")
    ax2.set_ylabel("action MSE after the round's fit")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(out_png, dpi=100)
    plt.close(fig)


def train_dagger_run(args, hyperparams: dict[str, Any], env_config: dict[str, Any], run_dir: Path):
    """``train.py --algo dagger``: the rounds, the files of the module docstring.

    Returns ``(model, model_path, n_transitions)``.
    """
    import dataclasses

    import gymnasium as gym

    from agents.features import EgoFrameFeatures
    from agents.imitation import build_bc_model
    from agents.registry import make_agent
    from agents.training import make_vec_env

    action_mode = str(hyperparams["action_mode"])
    labeller = str(hyperparams["labeller"])  # checked by get_hyperparams
    if labeller == "replanning":
        # It reads the scene, not the scan: no LiDAR to simulate.
        config = {**env_config, "action_mode": action_mode}
    else:
        config = dagger_env_config(env_config, action_mode)
    kwargs: dict[str, Any] = {"config": config}
    if args.max_episode_steps is not None:
        kwargs["max_episode_steps"] = int(args.max_episode_steps)
    env = gym.make(args.env, **kwargs)
    policy_env = make_vec_env(
        args.env, {**env_config, "action_mode": action_mode}, 1, args.seed, None
    )
    rounds = int(hyperparams["rounds"])
    per_round = int(hyperparams["episodes_per_round"])
    first = int(hyperparams["first_round_episodes"])
    seeds = [DEMO_SEED_BASE + 10_000 * args.seed + i for i in range(first + rounds * per_round)]
    log_path = run_dir / "dagger.csv"
    names = [f.name for f in dataclasses.fields(RoundStats)]
    with log_path.open("w", newline="") as fh:
        csv.writer(fh).writerow(names)

    def on_round(k: int, model, stats: RoundStats, data: DaggerData) -> None:
        model.save(run_dir / f"round_{k}.zip")
        data.save(run_dir / "data.npz")  # after every round: a stopped run keeps its labels
        with log_path.open("a", newline="") as fh:
            csv.writer(fh).writerow([getattr(stats, n) for n in names])
        if args.progress:
            print(
                f"round {k}: beta {stats.beta:.2f}, clone share {stats.clone_step_fraction:.2f}, "
                f"success {stats.success_rate:.2f}, collisions {stats.collision_rate:.2f}, "
                f"data {stats.dataset_steps}, val MSE {stats.val_loss:.4f}, "
                f"{stats.wall_time_s:.0f} s",
                flush=True,
            )

    try:
        policy_kwargs = dict(hyperparams.get("policy_kwargs") or {})
        policy_kwargs.setdefault("features_extractor_class", EgoFrameFeatures)
        model = build_bc_model(
            "sac-her", policy_env, policy_kwargs, seed=args.seed, device=args.device
        )
        init_data = _initial_data(hyperparams)
        init_model = hyperparams.get("init_model")
        if init_model:
            if init_data is None:
                raise ValueError("init_model needs init_data (the rows it was fitted on or drove)")
            _load_policy_weights(
                model, init_model, init_data.first_rounds(1).arrays()[0]["observation"]
            )
            # The starting point is a candidate of the round selection like the new rounds:
            # the fit of init_data's rounds, or (init_fit) of all but the last.
            fitted = init_data.n_rounds - (2 if hyperparams["init_fit"] else 1)
            if fitted >= 0:
                shutil.copyfile(init_model, run_dir / f"round_{fitted}.zip")
        if labeller == "replanning":
            from agents.replanning_labeller import ReplanningLabeller

            expert = ReplanningLabeller(env, hyperparams.get("labeller_config"))
        else:
            expert = make_agent(
                args.expert,
                env_config=env_config,
                seed=args.seed,
                expert_config={"plan_while_moving": bool(hyperparams["shadow_plans_moving"])},
            )
        data, history = train_dagger(
            model,
            expert,
            env,
            rounds=rounds,
            episodes_per_round=per_round,
            seeds=seeds,
            epochs=int(hyperparams["epochs"]),
            batch_size=int(hyperparams["batch_size"]),
            learning_rate=float(hyperparams["learning_rate"]),
            beta_decay=float(hyperparams["beta_decay"]),
            steering_noise=float(hyperparams["steering_noise"]),
            seed=args.seed,
            max_minutes=args.max_minutes,
            on_round=on_round,
            first_round_episodes=first,
            data=init_data,
            gear_lookahead_steps=int(hyperparams["gear_lookahead_steps"]),
            stall_steps=int(hyperparams["stall_steps"]),
            smoothing_steps=int(hyperparams["smoothing_steps"]),
            resume_fit=("warm" if hyperparams["init_fit"] else "none") if init_model else "fresh",
            drop_waiting=bool(hyperparams["drop_waiting_labels"]) and _expert_labels(hyperparams),
            loss=str(hyperparams["loss"]),
            launch_acceleration=float(hyperparams["launch_acceleration"]),
            validation_split=str(hyperparams["validation_split"]),
            clone_steering_noise=float(hyperparams["clone_steering_noise"]),
        )
    finally:
        env.close()
        policy_env.close()
    data.save(run_dir / "data.npz")
    _plot_rounds(
        history, run_dir / "curve.png", f"DAgger on {args.env} ({len(data)} labelled steps)"
    )
    model.save(run_dir / "last.zip")
    episodes = int(hyperparams["select_episodes"])
    if episodes > 0:
        rows = select_round(
            run_dir,
            args.env,
            {**env_config, "action_mode": action_mode},
            validation_seeds(args.seed, episodes),
            max_episode_steps=args.eval_max_episode_steps,
        )
        best = rows[0]["file"]
    else:
        best = "last.zip"
    model_path = run_dir / "model.zip"
    shutil.copyfile(run_dir / best, model_path)
    from agents.training import load_model

    return load_model(model_path), model_path, len(data)


def _initial_data(hyperparams: dict[str, Any]) -> DaggerData | None:
    """``init_data`` (a ``data.npz``), cut to its first ``init_rounds`` rounds if given."""
    path, rounds = hyperparams.get("init_data"), hyperparams.get("init_rounds")
    if not path:
        if rounds is not None:
            raise ValueError("init_rounds needs init_data")
        return None
    data = DaggerData.load(path)
    return data if rounds is None else data.first_rounds(rounds)


def _load_policy_weights(model, path: str | Path, observations: np.ndarray | None = None) -> None:
    """Copy the policy of the SB3 zip ``path`` (weights and feature statistics) into ``model``.

    A policy whose features are a prefix of ``model``'s (fewer rays, the acceleration read)
    is widened into it (:func:`widen_policy_weights`, the new features' statistics from
    ``observations``).
    """
    from agents.training import load_model

    if not Path(path).is_file():
        raise ValueError(f"init_model: no such model file: {path}")
    source = load_model(path)
    target = model.policy.state_dict()
    shapes = {k: tuple(v.shape) for k, v in target.items()}
    same_features = [(e.blocks, e.acceleration) for e in _extractors(source)] == [
        (e.blocks, e.acceleration) for e in _extractors(model)
    ]
    if same_features and {k: tuple(v.shape) for k, v in source.policy.state_dict().items()} == (
        shapes
    ):
        model.policy.load_state_dict(source.policy.state_dict())
        return
    if observations is None or not _extractors(source):
        raise ValueError(
            f"init_model {path}: its policy does not match this run's (net_arch, features)"
        )
    try:
        widen_policy_weights(model, source, observations)
    except ValueError as exc:
        raise ValueError(f"init_model {path}: {exc}") from None


def _extractors(model) -> list:
    """The :class:`~agents.features.EgoFrameFeatures` of ``model``'s policy (actor,
    critics); [] when it uses another extractor."""
    from agents.features import EgoFrameFeatures

    return [m for m in model.policy.modules() if isinstance(m, EgoFrameFeatures)]


def widen_policy_weights(model, source, observations: np.ndarray) -> None:
    """Start ``model`` as ``source`` (an SB3 model) does, reading more, or fewer, features.

    ``source``'s features (:attr:`EgoFrameFeatures.blocks`) must be a prefix of
    ``model``'s: the same observation slice and goal rays, with ego rays added, or the
    acceleration entry turned off (``acceleration=False``), or both; its networks otherwise
    the same. Every weight is copied; the first layer reading the features (actor and
    critics) gets zero columns for the new features, so the widened policy acts exactly as
    ``source`` until a fit moves them; the new features' statistics are fitted to
    ``observations`` (:func:`set_feature_statistics`), the old ones kept (the acceleration
    turned off reads as a constant 0 through ``source``'s statistics: the policy acts as
    ``source`` does where the car's acceleration is 0, as at a standing start). A DAgger
    continuation can so keep a warm-fitted clone and still change what it reads, where a
    fit from scratch starts about 20 points lower (``models/README.md``).
    """
    import torch

    from agents.features import set_feature_statistics

    old, new = _extractors(source), _extractors(model)
    if not old or len(old) != len(new):
        raise ValueError("both policies need EgoFrameFeatures extractors (as many of them)")
    for o, n in zip(old, new, strict=True):
        prefix = tuple(n.blocks[: len(o.blocks)]) == tuple(o.blocks)
        reads_more = len(n.blocks) > len(o.blocks)
        blinded = o.acceleration and not n.acceleration
        unblinded = n.acceleration and not o.acceleration
        if not prefix or unblinded or not (reads_more or blinded):
            raise ValueError(
                f"its features {list(o.blocks)} (acceleration {o.acceleration}) are not a "
                f"strict prefix of this run's {list(n.blocks)} (acceleration {n.acceleration})"
            )
    old_dim, delta = old[0].features_dim, new[0].features_dim - old[0].features_dim
    set_feature_statistics(model, observations)
    src, tgt = source.policy.state_dict(), model.policy.state_dict()
    if set(src) != set(tgt):
        raise ValueError("its policy has other modules than this run's (algorithm, net_arch)")
    out = {}
    for key, t in tgt.items():
        s = src[key]
        if s.shape == t.shape:
            out[key] = s.clone()
        elif key.endswith(("features_extractor.mean", "features_extractor.std")):
            out[key] = torch.cat([s, t[old_dim:]])  # the new features' fitted statistics
        elif (
            s.ndim == 2
            and t.ndim == 2
            and s.shape[0] == t.shape[0]
            and (t.shape[1] - s.shape[1] == delta)
        ):
            # A first layer: [old features, new features, (critic: action)] inputs.
            zeros = torch.zeros(s.shape[0], delta, dtype=s.dtype, device=s.device)
            out[key] = torch.cat([s[:, :old_dim], zeros, s[:, old_dim:]], dim=1)
        else:
            raise ValueError(
                f"its {key} has shape {tuple(s.shape)}, this run's {tuple(t.shape)} "
                "(another net_arch?)"
            )
    model.policy.load_state_dict(out)


SELECT_SEED_BASE = 3_000_000
"""Validation seeds of the round selection: disjoint from training (2_000_000..) and from
evaluation (1_000_000..) seeds, so the reported evaluation stays held out."""


def validation_seeds(seed: int, episodes: int) -> list[int]:
    """The round selection's validation seeds of a run trained with ``seed``."""
    return [SELECT_SEED_BASE + 10_000 * int(seed) + k for k in range(episodes)]


def _expert_labels(hyperparams: dict[str, Any]) -> bool:
    """Whether a run's labels are the paper's expert's, the only ones with waiting labels
    (its hold while it plans standing; runs from before the ``labeller`` key were)."""
    return hyperparams.get("labeller", "expert") == "expert"


def _read_run(run_dir: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``args.json`` and ``hyperparams.json`` of a ``train.py`` run folder (``ValueError``)."""
    import json

    try:
        args = json.loads((run_dir / "args.json").read_text())
        saved = json.loads((run_dir / "hyperparams.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{run_dir} is not a train.py run folder ({exc})") from None
    return args, saved


def select_round(
    run_dir: str | Path,
    env_id: str,
    env_config: dict[str, Any],
    seeds: Sequence[int],
    max_episode_steps: int | None = None,
) -> list[dict[str, Any]]:
    """Score every ``round_<k>.zip`` of a run, the clone driving alone, on ``seeds``.

    DAgger's rounds do not improve monotonically (each refit sees new, harder states), so
    the run keeps the round that parks most often on validation seeds (ties: fewer
    collisions, then the later round), as SB3's ``EvalCallback`` keeps a best model.
    Writes ``select.csv`` and returns its rows, best first.
    """
    from agents.training import evaluate_model, load_model

    run_dir = Path(run_dir)
    files = sorted(run_dir.glob("round_*.zip"), key=lambda p: int(p.stem.split("_")[1]))
    if not files:
        raise ValueError(f"{run_dir}: no round_<k>.zip to select from")
    rows = []
    for path in files:
        result = evaluate_model(
            load_model(path), env_id, env_config, seeds, max_episode_steps=max_episode_steps
        )
        rows.append(
            {
                "file": path.name,
                "round": int(path.stem.split("_")[1]),
                "success_rate": result["success_rate"],
                "collision_rate": result["collision_rate"],
                "mean_final_position_error_m": result["mean_final_position_error_m"],
            }
        )
    rows.sort(key=lambda r: (-r["success_rate"], r["collision_rate"], -r["round"]))
    with (run_dir / "select.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return rows


def refit_run(
    run_dir: str | Path,
    rounds: int,
    out_dir: str | Path,
    start_model: str | Path | None = None,
    epochs: int = 5,
    learning_rate: float = 3e-4,
    episodes: int = 100,
    drop_waiting: bool = True,
    env_overrides: dict[str, Any] | None = None,
    max_episode_steps: int | None = None,
    policy_kwargs: dict[str, Any] | None = None,
    eval_every: int = 1,
    launch_acceleration: float | None = None,
) -> list[dict[str, Any]]:
    """Fit a clone on the first ``rounds`` rounds of a run's rows, scored after every epoch.

    From ``start_model`` (a round model: fine-tuning) or from scratch (the run's policy,
    feature statistics of its round 0). After each epoch the clone alone drives
    ``episodes`` validation episodes (:data:`SELECT_SEED_BASE`, the run's env config with
    ``env_overrides``): early stopping on closed-loop success, which the action MSE does not
    predict here (``models/README.md``). ``drop_waiting`` applies to the paper's expert's
    labels only (:func:`waiting_labels`). ``policy_kwargs`` replaces the run's network and
    features: the rows hold whole observation vectors, so a clone that reads other
    features is fitted on the same states; with ``start_model`` too, that model is widened
    into it (:func:`widen_policy_weights`: more rays, the same network). ``eval_every``: score (and save)
    only every this many epochs, and the last. ``launch_acceleration``: the fit's
    :func:`launch_labels` (None: the run's). Writes ``epoch_<e>.zip`` and ``refit.csv`` to
    ``out_dir``; returns the rows.
    """
    from agents.features import EgoFrameFeatures, set_feature_statistics
    from agents.imitation import build_bc_model
    from agents.training import evaluate_model, load_model, make_vec_env
    from autopark_env.config import EnvConfig

    run_dir, out_dir = Path(run_dir), Path(out_dir)
    args, saved = _read_run(run_dir)
    if epochs < 1 or episodes < 1 or eval_every < 1:
        raise ValueError(
            f"epochs, episodes and eval_every must be >= 1, got {epochs}, {episodes}, {eval_every}"
        )
    hyper = saved["hyperparams"]
    config = {**saved["env_config"], **(env_overrides or {})}
    config["action_mode"] = hyper.get("action_mode", "acceleration")
    data = DaggerData.load(run_dir / "data.npz").first_rounds(int(rounds))
    obs, labels, ids = data.arrays()
    if start_model is not None and not Path(start_model).is_file():
        raise ValueError(f"--from: no such model file: {start_model}")
    if start_model is not None and policy_kwargs is None:
        model = load_model(start_model)
    else:
        if policy_kwargs is None:
            policy_kwargs = hyper.get("policy_kwargs")
        kwargs = dict(policy_kwargs or {})
        kwargs.setdefault("features_extractor_class", EgoFrameFeatures)
        vec = make_vec_env(args["env"], config, 1, int(args["seed"]), None)
        try:
            model = build_bc_model("sac-her", vec, kwargs, seed=int(args["seed"]))
        finally:
            vec.close()
        round0 = obs["observation"][np.array(data.rounds) == 0]
        if start_model is None:
            set_feature_statistics(model, round0)
        else:
            widen_policy_weights(model, load_model(start_model), round0)
    fit_obs, targets, fit_ids = fit_rows(
        obs,
        labels,
        ids,
        pedals_mode=config["action_mode"] == "pedals",
        max_speed=float(EnvConfig.from_dict(config).vehicle.max_speed),
        smoothing_steps=int(hyper.get("smoothing_steps", 0)),
        gear_lookahead_steps=int(hyper.get("gear_lookahead_steps", 0)),
        drop_waiting=drop_waiting and _expert_labels(hyper),
        launch_acceleration=float(
            hyper.get("launch_acceleration", 0.0)
            if launch_acceleration is None
            else launch_acceleration
        ),
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    seeds = validation_seeds(args["seed"], episodes)
    rows = []
    for e in range(1, epochs + 1):
        fit = fit_policy(
            model,
            fit_obs,
            targets,
            fit_ids,
            epochs=1,
            batch_size=int(hyper.get("batch_size", 256)),
            learning_rate=learning_rate,
            seed=int(args["seed"]) + e,
            loss=str(hyper.get("loss", "mse")),
            validation_split=str(hyper.get("validation_split", "last")),
        )
        if e % eval_every and e != epochs:
            continue
        model.save(out_dir / f"epoch_{e}.zip")
        result = evaluate_model(
            model, args["env"], config, seeds, max_episode_steps=max_episode_steps
        )
        rows.append(
            {
                "file": f"epoch_{e}.zip",
                "epoch": e,
                "val_mse": fit["val_loss"][-1],
                "success_rate": result["success_rate"],
                "collision_rate": result["collision_rate"],
            }
        )
        print(rows[-1], flush=True)
    with (out_dir / "refit.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return rows


def main(argv: list[str] | None = None) -> int:
    """``python -m agents.dagger select RUN_DIR``: the round selection of a finished run;
    ``python -m agents.dagger refit RUN_DIR --rounds K --out DIR [--from MODEL]``: a fit
    on the run's rows scored after every epoch (:func:`refit_run`);
    ``python -m agents.dagger curve RUN_DIR [RUN_DIR ...] --out PNG``: the curve of a run
    and its continuations (their ``dagger.csv`` in order);
    ``python -m agents.dagger merge RUN_DIR RUN_DIR [...] --out DIR``: one data set of the
    runs' rows, for ``refit`` (:func:`agents.dagger_merge.merge_runs`)."""
    import argparse

    from agents.hyperparams import parse_overrides

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("command", choices=["select", "refit", "curve", "merge"])
    parser.add_argument("run_dir")
    parser.add_argument(
        "more_runs", nargs="*", help="curve: continuations of run_dir; merge: the runs to add"
    )
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--rounds", type=int, help="refit: the first this many rounds' rows")
    parser.add_argument("--out", help="refit, merge: output folder; curve: the PNG")
    parser.add_argument(
        "--from",
        dest="start_model",
        help="refit: fine-tune this model (widened, with --policy-kwargs)",
    )
    parser.add_argument("--epochs", type=int, default=5)
    parser.add_argument("--learning-rate", type=float, default=3e-4)
    parser.add_argument("--keep-waiting", action="store_true", help="refit: keep waiting labels")
    parser.add_argument(
        "--policy-kwargs",
        help="refit: another network / features (a literal); with --from: more rays only",
    )
    parser.add_argument("--eval-every", type=int, default=1, help="refit: score every N epochs")
    parser.add_argument(
        "--launch-acceleration", type=float, help="refit: launch_labels (default: the run's)"
    )
    parser.add_argument("--env-config", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--max-episode-steps", type=int, default=None)
    ns = parser.parse_args(argv)
    run_dir = Path(ns.run_dir)
    if ns.command == "curve":
        if ns.out is None:
            parser.error("curve needs --out")
        try:
            args, _ = _read_run(run_dir)
            history = [h for run in [run_dir, *ns.more_runs] for h in read_rounds(run)]
        except ValueError as exc:
            parser.error(str(exc))
        if not history:
            parser.error(f"{run_dir}: no rounds in dagger.csv")
        title = f"DAgger on {args['env']} ({history[-1].dataset_steps} labelled steps)"
        _plot_rounds(history, Path(ns.out), title)
        print(f"wrote {ns.out}")
        return 0
    if ns.command == "merge":
        from agents.dagger_merge import merge_runs

        if ns.out is None:
            parser.error("merge needs --out")
        try:
            report = merge_runs([run_dir, *ns.more_runs], ns.out)
        except ValueError as exc:
            parser.error(str(exc))
        for row in report:
            print(f"{row['run']}: {row['rows']} rows, {row['rounds']} rounds")
        print(f"wrote {Path(ns.out) / 'data.npz'} ({sum(r['rows'] for r in report)} rows)")
        return 0
    if ns.command == "refit":
        if ns.rounds is None or ns.out is None:
            parser.error("refit needs --rounds and --out")
        try:
            policy_kwargs = None
            if ns.policy_kwargs is not None:
                policy_kwargs = parse_overrides([f"policy_kwargs={ns.policy_kwargs}"])[
                    "policy_kwargs"
                ]
                if not isinstance(policy_kwargs, dict):
                    raise ValueError(
                        f"--policy-kwargs must be a dict literal, got {ns.policy_kwargs!r}"
                    )
            refit_run(
                run_dir,
                ns.rounds,
                ns.out,
                start_model=ns.start_model,
                epochs=ns.epochs,
                learning_rate=ns.learning_rate,
                episodes=ns.episodes,
                drop_waiting=not ns.keep_waiting,
                env_overrides=parse_overrides(ns.env_config),
                max_episode_steps=ns.max_episode_steps,
                policy_kwargs=policy_kwargs,
                eval_every=ns.eval_every,
                launch_acceleration=ns.launch_acceleration,
            )
        except ValueError as exc:
            parser.error(str(exc))
        return 0
    try:
        args, saved = _read_run(run_dir)
    except ValueError as exc:
        parser.error(str(exc))
    mode = saved["hyperparams"].get("action_mode", "acceleration")
    config = {**saved["env_config"], "action_mode": mode}
    rows = select_round(run_dir, args["env"], config, validation_seeds(args["seed"], ns.episodes))
    for row in rows:
        print(row)
    shutil.copyfile(run_dir / rows[0]["file"], run_dir / "model.zip")
    print(f"model.zip <- {rows[0]['file']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
