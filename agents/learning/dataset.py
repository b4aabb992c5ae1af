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

As a Minari dataset
-------------------
:meth:`Transitions.to_minari` writes the rows as a local Minari dataset (minari 0.5, the
``minari`` extra: ``pip install -e ".[minari]"``) under ``MINARI_DATASETS_PATH`` (default
``~/.minari/datasets``), and :meth:`Transitions.from_minari` reads one back, equal on every
array and the metadata. Nothing is downloaded. One Minari episode per episode of the rows,
in Minari's layout (``observations`` one entry longer than ``actions``; ``infos`` entry 0
belongs to the reset, entry t + 1 to step t):

=================================  ==========================================================
Minari                             from the rows
=================================  ==========================================================
env spec                           the registered ``env_id`` with ``config`` the rows'
                                   ``env_config``, in ``"acceleration"`` mode
observation / action space         the RL keys of that env's ``Dict`` space; ``Box(-1, 1, (2,))``
``observations``                   ``observations``, then the last ``next_observations`` row
                                   (NaN when next observations are not recorded)
``actions``                        ``actions``: the fit targets, which are the executed actions
                                   only for a noise-free acceleration-mode demonstration
                                   (metadata ``autopark.actions``)
``rewards``                        ``rewards`` (NaN when not recorded)
``terminations``                   ``terminals`` (False when not recorded)
``truncations``                    ``timeouts`` (when not recorded: True at the last step of
                                   each episode that does not terminate there)
``infos["is_success"]``,           ``successes``, ``collisions``, ``agent_actions``; entry 0
``infos["collision"]``,            False / NaN
``infos["agent_action"]``
episode seed                       ``episode_seeds``
episode metadata ``round``,        ``rounds`` (one per episode), ``episode_success``
``success``
dataset metadata ``autopark``      this format, the rows' metadata, what the actions are,
                                   which Minari fields were filled and with what
=================================  ==========================================================

From the command line (an existing ``.npz``; ``--help`` lists the options)::

    python -m agents.learning.dataset to-minari runs/RUN/data.npz --id autopark/parallel-dagger-v0
    python -m agents.learning.dataset from-minari autopark/parallel-dagger-v0 --out rows.npz
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import tempfile
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.cli import parse_overrides
from agents.evaluation.episode import Rollout, Step
from agents.evaluation.records import to_jsonable
from agents.files import atomic_write, check_output
from agents.learning.envs import RL_OBS_KEYS, rl_observation
from agents.learning.minari_format import (
    DATASET_ID,
    MINARI_FORMATS,
    MINARI_INFOS,
    MINARI_KEY,
    actions_provenance,
    check_dataset_id,
    describe,
    import_minari,
    minari_env,
    nans,
    origin,
)

__all__ = [
    "EPISODE_FIELDS",
    "FORMAT",
    "MINARI_FORMATS",
    "MINARI_KEY",
    "STEP_EXTRAS",
    "EpisodeRecorder",
    "Transitions",
    "main",
]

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

    # ---------------------------------------------------------------------------------
    # Minari

    def to_minari(
        self,
        dataset_id: str,
        *,
        env_id: str | None = None,
        env_config: dict[str, Any] | None = None,
        data_format: str = "hdf5",
        overwrite: bool = False,
        description: str | None = None,
        author: str | None = None,
        author_email: str | None = None,
        code_permalink: str | None = None,
    ) -> Path:
        """Write the rows as the local Minari dataset ``dataset_id`` (module docstring) under
        ``MINARI_DATASETS_PATH``; return its folder. The dataset is written beside its place
        and moved there whole: an export cut short leaves no dataset (and the earlier one).

        :param dataset_id: ``(namespace/)name-vN``, e.g. ``"autopark/parallel-dagger-v0"``
        :param env_id: the registered env of the rows (None: ``metadata["env_id"]``)
        :param env_config: its config (None: ``metadata["env_config"]``, else the defaults)
        :param data_format: Minari's storage, one of :data:`MINARI_FORMATS`
        :param overwrite: replace an existing dataset of that id (else ``ValueError``)
        :param description: put before the generated account of what the dataset holds
        :param author: Minari's ``author``
        :param author_email: Minari's ``author_email``
        :param code_permalink: Minari's ``code_permalink``
        """
        check_dataset_id(dataset_id)
        if data_format not in MINARI_FORMATS:
            raise ValueError(f"data_format must be one of {MINARI_FORMATS}, got {data_format!r}")
        if not len(self):
            raise ValueError("no rows to export")
        env_id = env_id if env_id is not None else self.metadata.get("env_id")
        if env_id is None:
            raise ValueError("no env id: pass env_id (the rows' metadata has no 'env_id')")
        if env_config is None:
            env_config = self.metadata.get("env_config") or {}
        minari = import_minari()
        from minari.dataset.minari_storage import MinariStorage
        from minari.namespace import create_namespace, list_local_namespaces
        from minari.storage.datasets_root_dir import get_dataset_path

        spec, observation_space, action_space = minari_env(
            env_id, env_config, self.observations["observation"].shape[1:], self.actions.shape[1:]
        )
        buffers, filled = self._episode_buffers()
        executed, actions = actions_provenance(self.metadata)
        infos = [key for name, key in MINARI_INFOS.items() if getattr(self, name) is not None]
        block = {
            "format": FORMAT,
            "transitions_metadata": self.metadata,
            "actions": actions,
            "actions_executed": executed,
            "filled": filled,
            "infos": infos,
            "episode_metadata": ["round"]
            + (["success"] if self.episode_success is not None else []),
        }
        account = describe(self, env_id, actions, infos, filled)
        metadata: dict[str, Any] = {
            "dataset_id": dataset_id,
            "minari_version": minari.__version__,
            "algorithm_name": origin(self.metadata),
            "description": account if description is None else f"{description}\n\n{account}",
            MINARI_KEY: to_jsonable(block),
        }
        for name, value in (("author", author), ("author_email", author_email)):
            if value is not None:
                metadata[name] = {value}
        if code_permalink is not None:
            metadata["code_permalink"] = code_permalink
        episode_metadata = [{"round": int(r)} for r in self.episode_rounds]
        if self.episode_success is not None:
            for entry, parked in zip(episode_metadata, self.episode_success, strict=True):
                entry["success"] = bool(parked)

        final = get_dataset_path(dataset_id)
        if final.exists():
            if not (final / "data" / "metadata.json").is_file():
                raise ValueError(f"{final} exists and is not a Minari dataset: not replaced")
            if not overwrite:
                raise ValueError(
                    f"Minari dataset {dataset_id!r} exists at {final} (overwrite=True, "
                    "--overwrite, replaces it)"
                )
        final.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}."))
        try:
            storage = MinariStorage.new(
                staging / "data",
                observation_space=observation_space,
                action_space=action_space,
                env_spec=spec,
                data_format=data_format,
            )
            storage.update_metadata(metadata)
            storage.update_episodes(buffers)
            storage.update_episode_metadata(episode_metadata, range(len(buffers)))
            namespace = dataset_id.rpartition("/")[0]
            if namespace and namespace not in list_local_namespaces():
                create_namespace(namespace)
            if final.exists():
                aside = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}.old."))
                os.replace(final, aside)
                os.replace(staging, final)
                shutil.rmtree(aside)
            else:
                os.replace(staging, final)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        return final

    def _episode_buffers(self) -> tuple[list[Any], dict[str, str]]:
        """One Minari ``EpisodeBuffer`` per episode, and the Minari fields filled (what with)."""
        from minari.data_collector.episode_buffer import EpisodeBuffer

        filled: dict[str, str] = {}
        if self.next_observations is None:
            filled["final_observation"] = "NaN: the observation after an episode's last step"
        if self.rewards is None:
            filled["rewards"] = "NaN: no reward recorded"
        if self.terminals is None:
            filled["terminations"] = "False: no termination recorded"
        if self.timeouts is None:
            filled["truncations"] = (
                "True at the last step of each episode that does not terminate there: "
                "no truncation recorded"
            )
        starts = np.flatnonzero(np.r_[True, np.diff(self.episode_ids) != 0])
        ends = np.r_[starts[1:], len(self)]
        buffers = []
        for e, (a, b) in enumerate(zip(starts, ends, strict=True)):
            observations = {}
            for k in RL_OBS_KEYS:
                rows = self.observations[k][a:b]
                if self.next_observations is None:
                    last = np.full((1, *rows.shape[1:]), np.nan, dtype=np.float32)
                else:
                    after = self.next_observations[k][a:b]
                    if not np.array_equal(after[:-1], rows[1:], equal_nan=True):
                        raise ValueError(
                            f"episode {e}: next_observations/{k} differ from the next row's "
                            "observations; Minari's layout holds one trajectory per episode"
                        )
                    last = after[-1:]
                observations[k] = np.concatenate([rows, last])
            steps = b - a
            terminations = np.zeros(steps, bool) if self.terminals is None else self.terminals[a:b]
            if self.timeouts is None:
                truncations = np.zeros(steps, bool)
                truncations[-1] = not terminations[-1]
            else:
                truncations = self.timeouts[a:b]
            infos = {}
            for name, key in MINARI_INFOS.items():
                value = getattr(self, name)
                if value is not None:
                    reset = np.zeros if value.dtype == bool else nans
                    column = np.concatenate([reset((1, *value.shape[1:]), value.dtype), value[a:b]])
                    # minari 0.5.4's arrow storage cannot read back a 1-D array info (its
                    # shape tag is empty); a list of scalars reads back in both storages.
                    infos[key] = column.tolist() if column.ndim == 1 else column
            buffers.append(
                EpisodeBuffer(
                    seed=None if self.episode_seeds is None else int(self.episode_seeds[e]),
                    observations=observations,
                    actions=self.actions[a:b],
                    rewards=nans(steps, np.float32) if self.rewards is None else self.rewards[a:b],
                    terminations=terminations,
                    truncations=truncations,
                    infos=infos,
                )
            )
        return buffers, filled

    @classmethod
    def from_minari(cls, dataset: str | os.PathLike) -> Transitions:
        """The rows of a Minari dataset that :meth:`to_minari` wrote: its id (looked up under
        ``MINARI_DATASETS_PATH``, never downloaded) or its folder. ``ValueError`` naming what
        is wrong."""
        path = Path(dataset)
        if path.is_dir():
            data_path = path / "data" if (path / "data").is_dir() else path
            import_minari()
        else:
            if not DATASET_ID.fullmatch(str(dataset)):
                raise ValueError(
                    f"{str(dataset)!r}: no such folder, nor a Minari dataset id "
                    "'(namespace/)name-vN'"
                )
            import_minari()
            from minari.storage.datasets_root_dir import get_dataset_path

            data_path = get_dataset_path(str(dataset)) / "data"
            if not data_path.is_dir():
                root = get_dataset_path()
                raise ValueError(f"no local Minari dataset {str(dataset)!r} under {root}")
        from minari import MinariDataset
        from minari.dataset.minari_storage import MinariStorage

        raw = MinariStorage.read_raw_metadata(data_path)
        block = raw.get(MINARI_KEY)
        if not isinstance(block, dict) or block.get("format") != FORMAT:
            raise ValueError(
                f"{data_path}: no {MINARI_KEY!r} metadata of format {FORMAT!r}; "
                "not a dataset written by Transitions.to_minari"
            )
        minari_set = MinariDataset(data_path)
        episodes = list(minari_set.iterate_episodes())
        meta = list(minari_set.storage.get_episode_metadata(minari_set.episode_indices))
        filled = block["filled"]
        lengths = [len(ep.actions) for ep in episodes]
        values: dict[str, Any] = {
            "observations": {
                k: np.concatenate([ep.observations[k][:-1] for ep in episodes]) for k in RL_OBS_KEYS
            },
            "actions": np.concatenate([ep.actions for ep in episodes]),
            "episode_ids": np.repeat(np.arange(len(episodes)), lengths),
            "rounds": np.repeat([int(m["round"]) for m in meta], lengths),
            "metadata": block["transitions_metadata"],
        }
        if "final_observation" not in filled:
            values["next_observations"] = {
                k: np.concatenate([ep.observations[k][1:] for ep in episodes]) for k in RL_OBS_KEYS
            }
        for name, field_name in (
            ("rewards", "rewards"),
            ("terminals", "terminations"),
            ("timeouts", "truncations"),
        ):
            if field_name not in filled:
                values[name] = np.concatenate([getattr(ep, field_name) for ep in episodes])
        for name, key in MINARI_INFOS.items():
            if key in block["infos"]:
                values[name] = np.concatenate([ep.infos[key][1:] for ep in episodes])
        if all("seed" in m for m in meta):
            values["episode_seeds"] = [int(m["seed"]) for m in meta]
        if "success" in block["episode_metadata"]:
            values["episode_success"] = [bool(m["success"]) for m in meta]
        try:
            return cls(**values)
        except ValueError as exc:
            raise ValueError(f"{data_path}: {exc}") from None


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


# --------------------------------------------------------------------------------------
# Minari helpers


# --------------------------------------------------------------------------------------
# Command line


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m agents.learning.dataset",
        description="Transitions files as Minari datasets (the minari extra).",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    out = commands.add_parser("to-minari", help="write an .npz as a local Minari dataset")
    out.add_argument("path", help="a transitions file (.npz)")
    out.add_argument("--id", required=True, dest="dataset_id", help="(namespace/)name-vN")
    out.add_argument("--env", dest="env_id", help="the rows' env id (default: the file's)")
    out.add_argument(
        "--env-config",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="env config entries over the file's env_config (repeatable)",
    )
    out.add_argument("--format", dest="data_format", choices=MINARI_FORMATS, default="hdf5")
    out.add_argument("--overwrite", action="store_true", help="replace a dataset of that id")
    out.add_argument("--description", help="put before the generated description")
    out.add_argument("--author")
    out.add_argument("--author-email")
    out.add_argument("--code-permalink")
    back = commands.add_parser("from-minari", help="write a Minari dataset's rows as an .npz")
    back.add_argument("dataset", help="a dataset id (under MINARI_DATASETS_PATH) or folder")
    back.add_argument("--out", required=True, help="the .npz to write")
    back.add_argument("--force", action="store_true", help="overwrite --out")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m agents.learning.dataset {to-minari,from-minari} ...``."""
    parser = _parser()
    args = vars(parser.parse_args(argv))
    command = args.pop("command")
    try:
        if command == "to-minari":
            _to_minari(**args)
        else:
            _from_minari(**args)
    except ValueError as exc:
        parser.error(str(exc))
    except ImportError as exc:
        parser.exit(1, f"{parser.prog}: {exc}\n")
    return 0


def _to_minari(path: str, env_config: list[str], **options: Any) -> None:
    data = Transitions.load(path)
    config = None
    if env_config:
        config = {**(data.metadata.get("env_config") or {}), **parse_overrides(env_config)}
    folder = data.to_minari(env_config=config, **options)
    block = json.loads((folder / "data" / "metadata.json").read_text())[MINARI_KEY]
    print(
        f"wrote {options['dataset_id']} ({len(data)} steps, {data.n_episodes} episodes): {folder}"
    )
    print(f"actions: {block['actions']}")
    for name, how in block["filled"].items():
        print(f"filled {name}: {how}")


def _from_minari(dataset: str, out: str, force: bool) -> None:
    out_path = Path(out)
    if out_path.suffix != ".npz":
        out_path = out_path.with_name(out_path.name + ".npz")
    check_output(out_path, overwrite=force)
    data = Transitions.from_minari(dataset)
    print(f"wrote {data.save(out_path)} ({len(data)} steps, {data.n_episodes} episodes)")


if __name__ == "__main__":
    raise SystemExit(main())
