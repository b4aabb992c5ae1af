"""The one transitions dataset: BC's demonstrations and DAgger's labelled rows.

One row per step, in the layout of D4RL's and Minari's offline datasets. A row holds the
observation a learned policy sees (:func:`~agents.learning.envs.rl_observation`) and the
action it is fitted to; rows are in recording order, so each episode's rows are contiguous
and in step order, and rounds never decrease.

File format (``.npz``)
----------------------
=================================  ============  =============================================
key                                shape         meaning
=================================  ============  =============================================
``observations/<key>``             (N, ...)      observation before the step, ``key`` in
                                                 :data:`~agents.learning.envs.RL_OBS_KEYS`
``actions``                        (N, 2)        the fit target: an ``"acceleration"``-mode
                                                 action (BC: the demonstrator's, converted;
                                                 DAgger: the labeller's)
``episode_ids``                    (N,)          the step's episode, 0 .. E-1 in order
``rounds``                         (N,)          DAgger round of the step (0 for BC)
``metadata``                       ()            JSON: ``format`` (:data:`FORMAT`), env id and
                                                 config, who recorded the rows and how
*optional, per step*
``next_observations/<key>``        (N, ...)      observation after the step
``rewards``                        (N,)          env reward of the step
``terminals``, ``timeouts``        (N,)          terminated / truncated after the step
``successes``, ``collisions``      (N,)          ``info["is_success"]`` / ``info["collision"]``
``agent_actions``                  (N, A)        the action the demonstrator emitted, before
                                                 any noise (pedals: A = 4)
*optional, per episode*
``episode_seeds``                  (E,)          ``reset(seed=...)`` of each episode
``episode_success``                (E,)          whether the episode ended parked
=================================  ============  =============================================
"""

from __future__ import annotations

import dataclasses
import json
import os
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation.episode import Rollout, Step
from agents.evaluation.records import to_jsonable
from agents.files import atomic_write
from agents.learning.envs import RL_OBS_KEYS, rl_observation

__all__ = ["EPISODE_FIELDS", "FORMAT", "STEP_EXTRAS", "EpisodeRecorder", "Transitions"]

FORMAT = "autopark-transitions-v1"
"""``metadata["format"]`` of the files :meth:`Transitions.save` writes."""

STEP_EXTRAS = ("rewards", "terminals", "timeouts", "successes", "collisions", "agent_actions")
"""Optional per-step arrays (with ``next_observations``)."""

EPISODE_FIELDS = ("episode_seeds", "episode_success")
"""Optional per-episode arrays."""

_DTYPES = {
    "actions": np.float32,
    "episode_ids": np.int64,
    "rounds": np.int64,
    "rewards": np.float32,
    "terminals": bool,
    "timeouts": bool,
    "successes": bool,
    "collisions": bool,
    "agent_actions": np.float32,
    "episode_seeds": np.int64,
    "episode_success": bool,
}


@dataclass(frozen=True)
class Transitions:
    """Rows of steps (see the module docstring for every array); validated on construction."""

    observations: dict[str, np.ndarray]
    actions: np.ndarray
    episode_ids: np.ndarray
    rounds: np.ndarray | None = None
    """None: every row of round 0."""
    next_observations: dict[str, np.ndarray] | None = None
    rewards: np.ndarray | None = None
    terminals: np.ndarray | None = None
    timeouts: np.ndarray | None = None
    successes: np.ndarray | None = None
    collisions: np.ndarray | None = None
    agent_actions: np.ndarray | None = None
    episode_seeds: np.ndarray | None = None
    episode_success: np.ndarray | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: normalise the arrays once, here
        if self.rounds is None:
            set_(self, "rounds", np.zeros(len(self.episode_ids), dtype=np.int64))
        for name, dtype in _DTYPES.items():
            value = getattr(self, name)
            if value is not None:
                set_(self, name, np.asarray(value, dtype=dtype))
        for which in ("observations", "next_observations"):
            obs = getattr(self, which)
            if obs is None:
                continue
            if set(obs) != set(RL_OBS_KEYS):
                raise ValueError(f"{which} must have keys {list(RL_OBS_KEYS)}, got {sorted(obs)}")
            set_(self, which, {k: np.asarray(obs[k], dtype=np.float32) for k in RL_OBS_KEYS})
        n = len(self.actions)
        if self.actions.ndim != 2:
            raise ValueError(f"actions must have shape (N, A), got {self.actions.shape}")
        per_step = {f"observations/{k}": v for k, v in self.observations.items()}
        if self.next_observations is not None:
            per_step.update(
                {f"next_observations/{k}": v for k, v in self.next_observations.items()}
            )
        for name in ("episode_ids", "rounds", *STEP_EXTRAS):
            if getattr(self, name) is not None:
                per_step[name] = getattr(self, name)
        for name, value in per_step.items():
            if len(value) != n:
                raise ValueError(f"{name} has {len(value)} rows, actions {n}")
        ids, rounds = self.episode_ids, self.rounds
        if n and (ids[0] != 0 or not np.isin(np.diff(ids), (0, 1)).all()):
            raise ValueError("episode_ids must count the episodes 0, 1, ... in row order")
        if n and (rounds[0] < 0 or (np.diff(rounds) < 0).any()):
            raise ValueError("rounds must be >= 0 and never decrease in row order")
        for name in EPISODE_FIELDS:
            value = getattr(self, name)
            if value is not None and len(value) != self.n_episodes:
                raise ValueError(
                    f"{name} has {len(value)} entries, the rows {self.n_episodes} episodes"
                )

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def n_episodes(self) -> int:
        return int(self.episode_ids[-1]) + 1 if len(self) else 0

    @property
    def n_rounds(self) -> int:
        """Rounds recorded (0 when empty)."""
        return int(self.rounds[-1]) + 1 if len(self) else 0

    @property
    def episode_rounds(self) -> np.ndarray:
        """(E,) the round of each episode."""
        first = np.flatnonzero(np.r_[True, np.diff(self.episode_ids) != 0]) if len(self) else []
        return self.rounds[first]

    # ---------------------------------------------------------------------------------
    # Subsets and concatenation

    def select(self, episodes: np.ndarray) -> Transitions:
        """The rows of the episodes where ``episodes`` (E,) bool is true, ids renumbered."""
        keep = np.asarray(episodes, dtype=bool)
        if keep.shape != (self.n_episodes,):
            raise ValueError(f"episodes must have shape ({self.n_episodes},), got {keep.shape}")
        rows = keep[self.episode_ids] if len(self) else np.zeros(0, dtype=bool)
        renumber = np.cumsum(keep) - 1
        changes: dict[str, Any] = {
            "observations": {k: v[rows] for k, v in self.observations.items()},
            "episode_ids": renumber[self.episode_ids[rows]],
        }
        if self.next_observations is not None:
            changes["next_observations"] = {k: v[rows] for k, v in self.next_observations.items()}
        for name in ("actions", "rounds", *STEP_EXTRAS):
            if getattr(self, name) is not None:
                changes[name] = getattr(self, name)[rows]
        for name in EPISODE_FIELDS:
            if getattr(self, name) is not None:
                changes[name] = getattr(self, name)[keep]
        return dataclasses.replace(self, **changes)

    def successful_only(self) -> Transitions:
        """The rows of the episodes that ended parked (needs ``episode_success``)."""
        if self.episode_success is None:
            raise ValueError("these transitions do not record episode_success")
        return self.select(self.episode_success)

    def first_rounds(self, rounds: int) -> Transitions:
        """The rows of rounds ``0 .. rounds - 1``."""
        if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 1:
            raise ValueError(f"rounds must be an integer >= 1, got {rounds!r}")
        if rounds > self.n_rounds:
            raise ValueError(f"the data holds {self.n_rounds} rounds, asked for the first {rounds}")
        return self.select(self.episode_rounds < rounds)

    @classmethod
    def concatenate(
        cls, parts: Sequence[Transitions], metadata: dict[str, Any] | None = None
    ) -> Transitions:
        """``parts`` one after the other: episode ids continue from part to part, rounds are
        kept; an optional array is kept when every part has it (``ValueError`` when only some
        do). ``metadata``: None for the first part's."""
        parts = list(parts)
        if not parts:
            raise ValueError("nothing to concatenate")
        first = parts[0]
        shapes = {p.observations["observation"].shape[1:] for p in parts}
        if len(shapes) > 1:
            raise ValueError(f"observation vectors of different sizes: {sorted(shapes)}")
        offsets = np.cumsum([0] + [p.n_episodes for p in parts[:-1]])
        values: dict[str, Any] = {
            "observations": {
                k: np.concatenate([p.observations[k] for p in parts]) for k in RL_OBS_KEYS
            },
            "episode_ids": np.concatenate(
                [p.episode_ids + off for p, off in zip(parts, offsets, strict=True)]
            ),
            "metadata": dict(first.metadata if metadata is None else metadata),
        }
        for name in ("next_observations", "actions", "rounds", *STEP_EXTRAS, *EPISODE_FIELDS):
            present = [getattr(p, name) is not None for p in parts]
            if any(present) and not all(present):
                raise ValueError(f"{name} is recorded in some of the parts only")
            if not all(present):
                continue
            if name == "next_observations":
                values[name] = {
                    k: np.concatenate([p.next_observations[k] for p in parts]) for k in RL_OBS_KEYS
                }
            else:
                values[name] = np.concatenate([getattr(p, name) for p in parts])
        return cls(**values)

    # ---------------------------------------------------------------------------------
    # Files

    def arrays(self) -> dict[str, np.ndarray]:
        """The ``.npz`` entries of these rows (module docstring), metadata excluded."""
        out = {f"observations/{k}": v for k, v in self.observations.items()}
        if self.next_observations is not None:
            out.update({f"next_observations/{k}": v for k, v in self.next_observations.items()})
        for name in ("actions", "episode_ids", "rounds", *STEP_EXTRAS, *EPISODE_FIELDS):
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        return out

    def save(self, path: str | os.PathLike) -> Path:
        """Write a compressed ``.npz`` (the suffix is added if missing), atomically
        (:func:`agents.files.atomic_write`): a save cut short leaves the earlier file."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        metadata = json.dumps(to_jsonable({**self.metadata, "format": FORMAT}))
        with atomic_write(path) as fh:
            np.savez_compressed(fh, metadata=np.array(metadata), **self.arrays())
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> Transitions:
        """Read a file written by :meth:`save`; ``ValueError`` naming what is wrong."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"no such transitions file: {path}")
        try:
            archive = np.load(path, allow_pickle=False)
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{path}: not an .npz file ({exc})") from None
        with archive:
            if not isinstance(archive, np.lib.npyio.NpzFile) or "metadata" not in archive:
                raise ValueError(f"{path}: no metadata entry, not an autopark transitions file")
            try:
                metadata = json.loads(str(archive["metadata"]))
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}: metadata is not JSON ({exc})") from None
            if not isinstance(metadata, dict) or metadata.get("format") != FORMAT:
                found = metadata.get("format") if isinstance(metadata, dict) else metadata
                raise ValueError(f"{path}: format {found!r}, expected {FORMAT!r}")
            keys = set(archive.files)
            missing = [
                k
                for k in (*(f"observations/{o}" for o in RL_OBS_KEYS), "actions", "episode_ids")
                if k not in keys
            ]
            if missing:
                raise ValueError(f"{path}: missing {missing}")
            values: dict[str, Any] = {
                "observations": {k: archive[f"observations/{k}"] for k in RL_OBS_KEYS},
                "metadata": metadata,
            }
            if any(k.startswith("next_observations/") for k in keys):
                values["next_observations"] = {
                    k: archive[f"next_observations/{k}"]
                    for k in RL_OBS_KEYS
                    if f"next_observations/{k}" in keys
                }
            for name in ("actions", "episode_ids", "rounds", *STEP_EXTRAS, *EPISODE_FIELDS):
                if name in keys:
                    values[name] = archive[name]
        try:
            return cls(**values)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None


class EpisodeRecorder:
    """The rows of one episode, recorded from the steps of
    :func:`~agents.evaluation.episode.rollout` (pass the recorder as its ``on_step``).

    :param layout: the driven env's observation layout (for :func:`rl_observation`)
    :param label: the fit target of a step, from the step
    :param agent_action: the demonstrator's own action at a step (None: not recorded)
    :param full: also record next observations, rewards and the episode-end flags
    """

    def __init__(
        self,
        layout,
        label: Callable[[Step], np.ndarray],
        agent_action: Callable[[Step], np.ndarray] | None = None,
        full: bool = False,
    ) -> None:
        self.layout = layout
        self.label = label
        self.agent_action = agent_action
        self.full = full
        self._steps: dict[str, list] = {}

    def __call__(self, step: Step) -> None:
        rows = self._steps
        rows.setdefault("observations", []).append(rl_observation(step.observation, self.layout))
        rows.setdefault("actions", []).append(np.asarray(self.label(step), dtype=np.float32))
        if self.agent_action is not None:
            rows.setdefault("agent_actions", []).append(self.agent_action(step))
        if self.full:
            rows.setdefault("next_observations", []).append(
                rl_observation(step.next_observation, self.layout)
            )
            rows.setdefault("rewards", []).append(step.reward)
            rows.setdefault("terminals", []).append(step.terminated)
            rows.setdefault("timeouts", []).append(step.truncated)
            rows.setdefault("successes", []).append(bool(step.info.get("is_success", False)))
            rows.setdefault("collisions", []).append(bool(step.info.get("collision", False)))

    def episode(self, outcome: Rollout, round_index: int = 0) -> Transitions:
        """The recorded steps as the rows of one episode (id 0), and a fresh recorder."""
        rows, self._steps = self._steps, {}
        if not rows:
            raise ValueError(f"no step recorded in the episode of seed {outcome.seed}")
        n = len(rows["actions"])
        values: dict[str, Any] = {
            "episode_ids": np.zeros(n, dtype=np.int64),
            "rounds": np.full(n, round_index, dtype=np.int64),
            "episode_seeds": [outcome.seed],
            "episode_success": [outcome.success],
        }
        for name, items in rows.items():
            if name in ("observations", "next_observations"):
                values[name] = {k: np.stack([it[k] for it in items]) for k in RL_OBS_KEYS}
            else:
                values[name] = np.stack(items) if name.endswith("actions") else items
        return Transitions(**values)
