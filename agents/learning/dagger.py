"""DAgger (Ross, Gordon & Bagnell 2011): behaviour cloning on the states the clone visits.

Plain BC (:mod:`agents.learning.bc`) learns from the demonstrator's own states only; a clone
that drifts a few cm at the switching point of a manoeuvre meets states it never saw and
compounds the error. DAgger lets the clone drive and asks a labeller, at every state the
clone reaches, what it would do there; the aggregated data set is refitted after every
round.

The labeller is :class:`agents.policies.teacher.ReplanningLabeller`: it plans a Hybrid A*
path from whatever state the clone reached (the scene's obstacles privileged) and answers
in the clone's ``"acceleration"`` mode, so its answer is the label as it is. A round's
episodes run through the one episode loop (:func:`~agents.evaluation.episode.rollout`) with
:class:`DaggerMixture` as the agent: per step it executes the labeller's action with
probability ``beta`` (:class:`BetaSchedule`; 1 in round 0, with DART steering noise so
that the first clone has seen recoveries) and the clone's otherwise, and keeps the label
of the step. A clone that stands still (at a cusp) would fill the data set with that one
state: after ``stall_steps`` still steps the labeller drives for as long. The rows of a seed
are the same from run to run as long as the labeller's plans finish within its
``planner_time_s`` (a plan cut short by the wall clock under load can differ).

The policy reads the ego-frame observation standardised
(:class:`agents.policies.features.EgoFrameFeatures`), the statistics fitted on round 0's
rows and kept. The model is an SB3 SAC saved as a project model file
(:func:`~agents.policies.sb3.save_model`; the actor does the driving; ``evaluate.py --agent
dagger --model PATH`` loads it).

Files a run writes (``train.py --algo dagger``, :func:`train_dagger`): ``dagger.csv`` (one
row per round), ``curve.png`` (clone success and loss per round), ``data.npz`` (the labelled
rows, :class:`~agents.learning.dataset.Transitions`), ``round_<k>.zip`` (each round's fit),
``last.zip``, ``select.csv`` (every round's clone alone on validation seeds,
:func:`select_round`) and ``model.zip`` (the best of them); ``rounds.json`` marks the last
finished round, after which ``train.py --resume`` goes on (:func:`finished_rounds`: the
rows, stats, clone and random state of the rounds finished, so the rounds after them are
those of a run never stopped).

:mod:`agents.learning.dagger_runs` works on finished runs (refit, merge, the teacher alone).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation.episode import Step, rollout
from agents.evaluation.plots import Line, Panel, plot_curves
from agents.evaluation.records import summarize
from agents.evaluation.runner import evaluate
from agents.files import copy_file, write_csv, write_json
from agents.learning.bc import FIT_LOSSES, build_bc_model, fit_policy
from agents.learning.dataset import EpisodeRecorder, Transitions
from agents.learning.envs import (
    make_rollout_env,
    make_vec_env,
    rl_observation,
    training_seeds,
    validation_seeds,
)
from agents.policies.features import EgoFrameFeatures, set_feature_statistics
from agents.policies.sb3 import SB3Agent, load_model, save_model
from agents.policies.teacher import ReplanningConfig, ReplanningLabeller
from autopark_env.config_utils import check_count, check_range, dataclass_from_dict
from autopark_env.dynamics import GEAR_CHANGE_SPEED

__all__ = [
    "BetaSchedule",
    "DaggerConfig",
    "DaggerMixture",
    "finished_rounds",
    "NOISE_HOLD_STEPS",
    "ROUNDS_FILE",
    "RoundStats",
    "plot_rounds",
    "read_rounds",
    "read_run",
    "run_rounds",
    "score_clone",
    "select_round",
    "train_dagger",
]

NOISE_HOLD_STEPS = 5
"""Steps a DART steering perturbation is held (0.5 s at 10 Hz)."""

ROUNDS_FILE = "rounds.json"
"""The file of a run folder that marks its last finished round: ``{"rounds": k + 1, "rng":
the state of the run's generator after round k}``."""


def _default_labeller_config() -> ReplanningConfig:
    # A steering answer at most 0.08 rad from the wheels' angle: the same drive, and a
    # label continuous in the observed angle.
    return ReplanningConfig(steer_step_rad=0.08)


def _default_policy_kwargs() -> dict[str, Any]:
    return {"net_arch": [256, 256], "features_extractor_kwargs": {"rectangles": 0}}


@dataclass(frozen=True)
class DaggerConfig:
    """Hyperparameters of ``train.py --algo dagger`` (``--config KEY=VALUE`` sets them)."""

    rounds: int = 12
    """Rounds, round 0 (the labeller driving) included."""
    first_round_episodes: int = 80
    """Episodes of round 0."""
    episodes_per_round: int = 40
    """Episodes of each later round."""
    epochs: int = 20
    """Epochs of each round's fit on all the rows so far (warm: from the last fit's weights)."""
    batch_size: int = 256
    learning_rate: float = 1e-3
    beta_decay: float = 0.7
    """The labeller's share of round k is ``beta_decay**k`` (:class:`BetaSchedule`)."""
    steering_noise: float = 0.1
    """DART noise on the labeller's executed steering (fraction of full lock, held 0.5 s)."""
    stall_steps: int = 20
    """The labeller takes over for as long from a clone that has not moved for this many
    steps (0: never)."""
    select_episodes: int = 100
    """Validation episodes per round's model after the run; the best becomes model.zip
    (0: the last round's)."""
    labeller_config: ReplanningConfig = field(default_factory=_default_labeller_config)
    """The labeller's tuning (:class:`ReplanningConfig` keys)."""
    loss: str = "mse"
    """The fits' regression loss (:func:`agents.learning.bc.fit_policy`): "mse" or "l1"."""
    policy_kwargs: dict[str, Any] = field(default_factory=_default_policy_kwargs)
    """SB3 policy keyword arguments; the features extractor is ``EgoFrameFeatures``."""

    def __post_init__(self) -> None:
        for name, low in (
            ("rounds", 1),
            ("first_round_episodes", 1),
            ("episodes_per_round", 1),
            ("epochs", 1),
            ("batch_size", 1),
            ("stall_steps", 0),
            ("select_episodes", 0),
        ):
            check_count(f"DaggerConfig.{name}", getattr(self, name), low)
        check_range("DaggerConfig.learning_rate", self.learning_rate, 0.0, low_inclusive=False)
        check_range("DaggerConfig.beta_decay", self.beta_decay, 0.0, 1.0, True, False)
        check_range("DaggerConfig.steering_noise", self.steering_noise, 0.0, 1.0)
        if self.loss not in FIT_LOSSES:
            raise ValueError(f"DaggerConfig.loss must be one of {FIT_LOSSES}, got {self.loss!r}")
        if not isinstance(self.policy_kwargs, dict):
            raise ValueError(
                f"DaggerConfig.policy_kwargs must be a dict, got {self.policy_kwargs!r}"
            )
        if not isinstance(self.labeller_config, ReplanningConfig):
            object.__setattr__(
                self, "labeller_config", ReplanningConfig.from_dict(self.labeller_config)
            )

    @classmethod
    def from_dict(cls, values: dict[str, Any] | None) -> DaggerConfig:
        """``cls(**values)``; an unknown key (here or in ``labeller_config``) is a
        ``ValueError`` naming it."""
        return dataclass_from_dict(cls, values, "DaggerConfig")

    @property
    def episodes(self) -> int:
        """Episodes of all the rounds."""
        return self.first_round_episodes + (self.rounds - 1) * self.episodes_per_round


@dataclass(frozen=True)
class BetaSchedule:
    """The labeller's share of the steps of round k: ``decay**k``, 0 once that is below
    ``cutoff`` (round 0: 1, the labeller alone)."""

    decay: float
    cutoff: float = 0.1

    def __post_init__(self) -> None:
        if not 0.0 <= self.decay < 1.0:
            raise ValueError(f"decay must lie in [0, 1), got {self.decay}")

    def __call__(self, round_index: int) -> float:
        return beta if (beta := self.decay**round_index) >= self.cutoff else 0.0


class DaggerMixture:
    """The agent of a DAgger round: the labeller labels every step, the mixture drives.

    ``predict`` asks the labeller (kept as :attr:`label`) and returns, with probability
    ``beta``, the labeller's action with DART steering noise (``steering_noise``, a fraction
    of full lock, drawn every ``NOISE_HOLD_STEPS`` steps), else the clone's action on the
    observation as the clone sees it. Once the clone has driven ``stall_steps`` steps in a
    row without the car moving (below ``GEAR_CHANGE_SPEED``), the labeller drives the next
    ``stall_steps`` steps (0: never).

    :param env: the driven env (its observation layout, the car's true speed)
    :param labeller: an acceleration-mode agent with ``reset`` and ``predict``
    :param clone: an SB3 model, or None in round 0 (then ``beta`` must be 1)
    :param beta: the labeller's share of the steps
    :param rng: draws the mixing and the noise (shared by all the episodes of a run)
    """

    def __init__(
        self,
        env,
        labeller,
        clone,
        beta: float,
        rng: np.random.Generator,
        steering_noise: float = 0.0,
        stall_steps: int = 0,
    ) -> None:
        if clone is None and beta < 1.0:
            raise ValueError("a round without a clone must have beta = 1")
        self.env = env
        self.labeller = labeller
        self.clone = clone
        self.beta = beta
        self.rng = rng
        self.steering_noise = steering_noise
        self.stall_steps = stall_steps
        self.label: np.ndarray | None = None
        """The labeller's answer at the last step."""
        self._new_episode()

    def _new_episode(self) -> None:
        self.clone_steps = 0  # steps of the episode the clone drove
        self.handovers = 0  # times the labeller took over from a stalled clone
        self._step = self._still = self._handover = 0
        self._noise = 0.0

    def reset(self, seed: int | None = None) -> None:
        self.labeller.reset(seed)
        self._new_episode()

    def step_label(self, step: Step) -> np.ndarray:
        """The label of the step just taken (for an :class:`EpisodeRecorder`)."""
        return self.label

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        label, _ = self.labeller.predict(observation, deterministic=True)
        self.label = np.asarray(label, dtype=np.float32)
        clone_drives = self.clone is not None and self.rng.random() >= self.beta
        if self._handover > 0:
            self._handover -= 1
            clone_drives = False
        if clone_drives:
            seen = rl_observation(observation, self.env.unwrapped.layout)
            action = np.asarray(self.clone.predict(seen, deterministic=True)[0], dtype=np.float32)
            self.clone_steps += 1
            moving = abs(self.env.unwrapped.vehicle.speed) >= GEAR_CHANGE_SPEED
            self._still = 0 if moving else self._still + 1
            if self.stall_steps > 0 and self._still >= self.stall_steps:
                self._handover, self._still = self.stall_steps, 0
                self.handovers += 1
        else:
            self._still = 0
            action = self.label.copy()
            if self.steering_noise > 0.0:
                if self._step % NOISE_HOLD_STEPS == 0:
                    self._noise = float(self.rng.normal(0.0, 1.0))
                action[1] = np.clip(action[1] + self.steering_noise * self._noise, -1.0, 1.0)
        self._step += 1
        return action, state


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


def run_rounds(
    config: DaggerConfig,
    model,
    labeller,
    env,
    seeds: Sequence[int],
    *,
    seed: int = 0,
    max_minutes: float | None = None,
    on_round: Callable[[int, Any, RoundStats, Transitions], None] | None = None,
    metadata: dict[str, Any] | None = None,
    rng: np.random.Generator | None = None,
    finished: tuple[Transitions, list[RoundStats]] | None = None,
) -> tuple[Transitions, list[RoundStats]]:
    """The DAgger rounds of ``config`` on ``env``; fits ``model`` after each.

    :param model: the clone (an SB3 model with ``EgoFrameFeatures``), fitted in place
    :param labeller: labels every step (:class:`ReplanningLabeller` of ``env``)
    :param env: an acceleration-mode env, all observation keys kept
    :param seeds: at least ``config.episodes`` episode seeds, used in order
    :param seed: seeds the mixing, the noise and the fits
    :param max_minutes: stop after the round during which this much wall time passed
    :param on_round: called as ``on_round(k, model, stats, data)`` after round k's fit
    :param metadata: the rows' metadata
    :param rng: draws the mixing and the noise (None: ``default_rng(seed)``)
    :param finished: the rows and stats of the rounds a stopped run finished (with ``rng``
        in its state after them, ``model`` their last fit): the rounds go on after them
    :return: the rows of all the rounds run, and their stats
    """
    seeds = list(seeds)
    if len(seeds) < config.episodes:
        raise ValueError(f"need {config.episodes} seeds, got {len(seeds)}")
    counts = [config.first_round_episodes] + [config.episodes_per_round] * (config.rounds - 1)
    bounds = np.concatenate([[0], np.cumsum(counts)])
    schedule = BetaSchedule(config.beta_decay)
    rng = np.random.default_rng(seed) if rng is None else rng
    data, history = (None, []) if finished is None else (finished[0], list(finished[1]))
    t0 = time.monotonic()
    for k in range(len(history), config.rounds):
        t_round = time.monotonic()
        beta = schedule(k)
        mixture = DaggerMixture(
            env,
            labeller,
            model if k > 0 else None,
            beta,
            rng,
            steering_noise=config.steering_noise if beta > 0 else 0.0,
            stall_steps=config.stall_steps,
        )
        recorder = EpisodeRecorder(env.unwrapped.layout, mixture.step_label)
        episodes, outcomes = [], []
        for s in seeds[bounds[k] : bounds[k + 1]]:
            outcome = rollout(env, mixture, s, on_step=recorder)
            episodes.append(recorder.episode(outcome, round_index=k))
            outcomes.append((outcome, mixture.clone_steps, mixture.handovers))
        data = Transitions.concatenate([*([] if data is None else [data]), *episodes], metadata)
        if k == 0:
            set_feature_statistics(model, data.observations["observation"])
        fit = fit_policy(
            model,
            data,
            epochs=config.epochs,
            batch_size=config.batch_size,
            learning_rate=config.learning_rate,
            validation_fraction=0.1,
            seed=seed + k,
            loss=config.loss,
        )
        steps = sum(o.steps for o, _, _ in outcomes)
        stats = RoundStats(
            round=k,
            beta=beta,
            episodes=len(outcomes),
            steps=steps,
            clone_step_fraction=sum(c for _, c, _ in outcomes) / max(steps, 1),
            handovers=sum(h for _, _, h in outcomes),
            success_rate=float(np.mean([o.success for o, _, _ in outcomes])),
            collision_rate=float(np.mean([o.collision for o, _, _ in outcomes])),
            median_final_error_m=float(
                np.nanmedian(
                    [o.final_info.get("position_error_m", math.nan) for o, _, _ in outcomes]
                )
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


def train_dagger(
    config: DaggerConfig,
    env_id: str,
    env_config: dict[str, Any],
    run_dir: Path,
    *,
    seed: int = 0,
    device: str = "cpu",
    progress: bool = False,
    max_episode_steps: int | None = None,
    eval_max_episode_steps: int | None = None,
    max_minutes: float | None = None,
    resume: bool = False,
):
    """``train.py --algo dagger``: the rounds, the round selection, the files of the module
    docstring in ``run_dir``.

    :param env_config: the training env config (acceleration mode)
    :param max_episode_steps: time limit of the rounds' episodes (None: the registry's)
    :param eval_max_episode_steps: time limit of the selection's episodes
    :param resume: go on after the last round the run in ``run_dir`` finished
        (``rounds.json``; from round 0 if it finished none)
    :return: ``(model, model_path, n_transitions)``
    """
    env_config = {**env_config, "action_mode": "acceleration"}
    env = make_rollout_env(env_id, env_config, max_episode_steps)
    policy_env = make_vec_env(env_id, env_config, 1, seed)
    log_path = run_dir / "dagger.csv"
    names = [f.name for f in dataclasses.fields(RoundStats)]
    rng = np.random.default_rng(seed)
    finished = finished_rounds(run_dir) if resume else None
    if finished is not None:
        rng.bit_generator.state = finished[2]
    rows = [[getattr(h, n) for n in names] for h in (finished[1] if finished else [])]
    write_csv(log_path, names, rows)

    def on_round(k: int, model, stats: RoundStats, data: Transitions) -> None:
        save_model(model, run_dir / f"round_{k}.zip")
        data.save(run_dir / "data.npz")  # after every round: a stopped run keeps its rows
        rows.append([getattr(stats, n) for n in names])
        write_csv(log_path, names, rows)
        # Last: marks round k finished (what a resumed run goes on from).
        write_json(run_dir / ROUNDS_FILE, {"rounds": k + 1, "rng": rng.bit_generator.state})
        if progress:
            print(
                f"round {k}: beta {stats.beta:.2f}, clone share {stats.clone_step_fraction:.2f}, "
                f"success {stats.success_rate:.2f}, collisions {stats.collision_rate:.2f}, "
                f"data {stats.dataset_steps}, val MSE {stats.val_loss:.4f}, "
                f"{stats.wall_time_s:.0f} s",
                flush=True,
            )

    try:
        policy_kwargs = {"features_extractor_class": EgoFrameFeatures, **config.policy_kwargs}
        model = build_bc_model("sac-her", policy_env, policy_kwargs, seed=seed, device=device)
        if finished is not None:
            last = run_dir / f"round_{len(finished[1]) - 1}.zip"
            model.policy.load_state_dict(load_model(last).policy.state_dict())
            if progress:
                print(f"resuming {run_dir} after round {len(finished[1]) - 1}", flush=True)
        labeller = ReplanningLabeller(env, config.labeller_config)
        data, history = run_rounds(
            config,
            model,
            labeller,
            env,
            training_seeds(seed, config.episodes),
            seed=seed,
            max_minutes=max_minutes,
            on_round=on_round,
            metadata={
                "env_id": env_id,
                "env_config": env_config,
                "labeller": "ReplanningLabeller",
                "labeller_config": dataclasses.asdict(config.labeller_config),
            },
            rng=rng,
            finished=None if finished is None else finished[:2],
        )
    finally:
        env.close()
        policy_env.close()
    plot_rounds(history, run_dir / "curve.png", f"DAgger on {env_id} ({len(data)} labelled steps)")
    save_model(model, run_dir / "last.zip")
    best = "last.zip"
    if config.select_episodes > 0:
        seeds = validation_seeds(seed, config.select_episodes)
        best = select_round(run_dir, env_id, env_config, seeds, eval_max_episode_steps)[0]["file"]
    model_path = run_dir / "model.zip"
    copy_file(run_dir / best, model_path)
    return load_model(model_path), model_path, len(data)


def finished_rounds(
    run_dir: str | Path,
) -> tuple[Transitions, list[RoundStats], dict[str, Any]] | None:
    """What a stopped run finished: the rows and stats of its rounds up to the last one
    :data:`ROUNDS_FILE` marks finished, and its generator's state then (None: no round
    finished). ``ValueError`` if the run's files disagree."""
    run_dir = Path(run_dir)
    path = run_dir / ROUNDS_FILE
    if not path.is_file():
        return None
    try:
        state = json.loads(path.read_text())
        rounds = int(state["rounds"])
        history = read_rounds(run_dir)[:rounds]
        data = Transitions.load(run_dir / "data.npz").first_rounds(rounds)
    except (OSError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{run_dir}: cannot resume ({exc})") from None
    if len(history) < rounds or not (run_dir / f"round_{rounds - 1}.zip").is_file():
        raise ValueError(f"{run_dir}: cannot resume, the files of round {rounds - 1} are missing")
    return data, history, state["rng"]


# --------------------------------------------------------------------------------------
# Finished runs


def score_clone(model, env_id: str, env_config: dict[str, Any], seeds, max_steps) -> dict[str, Any]:
    """The summary of ``model`` driving alone on ``seeds`` (the evaluation's records)."""
    records = evaluate(SB3Agent(model), env_id, env_config, seeds, max_steps=max_steps)
    return summarize(records, include_series=False)


def read_run(run_dir: str | Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``args.json`` and ``hyperparams.json`` of a ``train.py`` run folder (``ValueError``)."""
    run_dir = Path(run_dir)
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
    run_dir = Path(run_dir)
    files = sorted(run_dir.glob("round_*.zip"), key=lambda p: int(p.stem.split("_")[1]))
    if not files:
        raise ValueError(f"{run_dir}: no round_<k>.zip to select from")
    rows = []
    for path in files:
        result = score_clone(load_model(path), env_id, env_config, seeds, max_episode_steps)
        rows.append(
            {
                "file": path.name,
                "round": int(path.stem.split("_")[1]),
                "success_rate": result["success_rate"],
                "collision_rate": result["collision_rate"],
                "median_final_position_error_m": result["final_position_error_m"]["median"],
            }
        )
    rows.sort(key=lambda r: (-r["success_rate"], r["collision_rate"], -r["round"]))
    header = list(rows[0])
    write_csv(run_dir / "select.csv", header, [[r[k] for k in header] for r in rows])
    return rows


def read_rounds(run_dir: str | Path) -> list[RoundStats]:
    """The rows of a run's ``dagger.csv`` (``ValueError`` without one)."""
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


def plot_rounds(history: Sequence[RoundStats], out_png: str | Path, title: str) -> Path:
    """Per round: how the episodes ended and the clone's share of the steps; the fit's losses."""
    k = [h.round for h in history]
    outcomes = Panel(
        "fraction of the round's episodes",
        [
            Line("success", k, [h.success_rate for h in history], "o-"),
            Line("collision", k, [h.collision_rate for h in history], "s-"),
            Line("clone's share of steps", k, [h.clone_step_fraction for h in history], "^--"),
        ],
        xlabel="round",
        ylim=(-0.05, 1.05),
    )
    losses = Panel(
        "action MSE after the round's fit",
        [
            Line("train", k, [h.train_loss for h in history], "o-"),
            Line("validation", k, [h.val_loss for h in history], "s-"),
        ],
        xlabel="round",
        log_y=True,
    )
    return plot_curves([outcomes, losses], out_png, title=title, columns=True)
