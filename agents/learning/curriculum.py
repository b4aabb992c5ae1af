"""A curriculum for RL training: parking tolerances and start offsets from loose to strict.

The env's default tolerances (0.20 m, 3 deg, standing, the footprint in the slot within
2 cm) are right for scoring and very hard to learn from scratch: a random policy never
meets them, so the success bonus is never seen. highway-env's parking accepts about
1.4 m and 34 deg; HOPE (Jiang et al., 2024) trains on levels of difficulty. Here the
training envs start loose, on :data:`LADDER`'s first level, and move one level stricter
whenever the training episodes' success rate over the last ``window`` episodes reaches
``advance_at``. The last level is the env's own defaults, so the policy ends on the task it
is scored on. What ``evaluate.py`` scores, and the periodic evaluation of
:mod:`agents.learning.rl`, always use the env's defaults.

A level sets ``success_position_m``, ``success_heading_deg`` and ``slot_tolerance_m`` (a car
1 m off the goal pokes out of any slot, so the slot test loosens with the position) and
scales the ``start="near"`` offsets (``scene.near_*``) of the base config. The env applies a
new level at its next reset (``ParkingEnv.reconfigure``); HER's relabelled rewards are
computed with the env's current tolerances, so old transitions are scored by the level
being trained.

:data:`DRIVE_OUT_LADDER` is a reverse curriculum: its first levels start the car along the
slot's drive-out (:mod:`agents.learning.drive_out`), near the goal first, and its last
level is the env's own starts and defaults. The near ladder's starts are all a whole
manoeuvre from the goal, and on parallel slots SAC + HER learnt to stop beside the slot
(``docs/experiments.md``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from agents.files import write_csv
from autopark_env.config import EnvConfig
from autopark_env.config_utils import check_range

__all__ = [
    "CURRICULA",
    "DRIVE_OUT_LADDER",
    "CurriculumLevel",
    "LADDER",
    "level_overrides",
    "Curriculum",
]


@dataclass(frozen=True)
class CurriculumLevel:
    """One level: tolerances [m, deg, m] and the share of the base start offsets."""

    position_m: float
    heading_deg: float
    slot_tolerance_m: float
    start_offsets: float
    """Multiplies every ``scene.near_*`` range and the yaw offset (1: the base config's)."""
    drive_out: tuple[float, float] | None = None
    """Start along this ``(lo, hi)`` share of the slot's drive-out instead of near the
    nominal start (:class:`~agents.learning.drive_out.DriveOutStarts`); None: the env's."""


LADDER = (
    CurriculumLevel(1.0, 15.0, 1.0, 0.25),
    CurriculumLevel(0.6, 8.0, 0.5, 0.5),
    CurriculumLevel(0.35, 5.0, 0.2, 0.75),
    CurriculumLevel(0.2, 3.0, 0.02, 1.0),
)
"""Loose to strict; the last level is the env's defaults (0.20 m, 3 deg, 2 cm)."""

DRIVE_OUT_LADDER = (
    CurriculumLevel(1.0, 15.0, 1.0, 1.0, drive_out=(0.1, 0.25)),
    CurriculumLevel(0.6, 8.0, 0.5, 1.0, drive_out=(0.25, 0.6)),
    CurriculumLevel(0.35, 5.0, 0.2, 1.0, drive_out=(0.5, 1.0)),
    CurriculumLevel(0.35, 5.0, 0.2, 1.0),
    CurriculumLevel(0.2, 3.0, 0.02, 1.0),
)
"""A reverse curriculum: starts along the slot's drive-out, from near the goal to the
paper's E, as the tolerances tighten to 0.35 m / 5 deg; then the env's own starts, at those
tolerances and at the env's defaults. The defaults are asked only from the env's own starts:
from drive-out starts they held SAC + HER at 3-9 % for 100 k steps (``docs/experiments.md``)."""

CURRICULA = {"near": LADDER, "drive-out": DRIVE_OUT_LADDER}
"""The ladders ``train.py --curriculum-starts`` names."""

_OFFSET_RANGES = ("near_longitudinal_offset", "near_lateral_offset")


def level_overrides(base: EnvConfig, level: CurriculumLevel) -> dict[str, Any]:
    """The env config entries of ``level`` on top of the training env's ``base`` config."""
    share = check_range("start_offsets", level.start_offsets, 0.0, 1.0)
    scene = {f.name: getattr(base.scene, f.name) for f in fields(base.scene)}
    for name in _OFFSET_RANGES:
        lo, hi = scene[name]
        scene[name] = (lo * share, hi * share)
    scene["near_yaw_offset_deg"] = base.scene.near_yaw_offset_deg * share
    return {
        "success_position_m": level.position_m,
        "success_heading_deg": level.heading_deg,
        "slot_tolerance_m": level.slot_tolerance_m,
        "scene": scene,
    }


class Curriculum(BaseCallback):
    """Advance the training envs along ``levels`` by their measured success.

    Counts the training episodes' ``info["is_success"]`` at each episode end (all envs of
    the VecEnv together); once the last ``window`` episodes reach ``advance_at`` success,
    every training env gets the next level (applied at its next reset) and the count
    starts again. Writes ``run_dir/curriculum.csv``: the step, episode count and success
    rate at which each level began, and logs ``curriculum/level``.
    """

    COLUMNS = ("timesteps", "episodes", "level", "position_m", "heading_deg", "success_rate")

    def __init__(
        self,
        base: EnvConfig,
        run_dir: Path,
        levels: tuple[CurriculumLevel, ...] = LADDER,
        window: int = 100,
        advance_at: float = 0.6,
    ) -> None:
        super().__init__()
        if not levels:
            raise ValueError("the curriculum needs at least one level")
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"curriculum window must be an integer >= 1, got {window!r}")
        check_range("curriculum advance_at", advance_at, 0.0, 1.0)
        self.base = base
        self.levels = tuple(levels)
        self.drive_out = any(level.drive_out is not None for level in self.levels)
        """Whether the levels set drive-out starts (the training envs then need the
        :class:`~agents.learning.drive_out.DriveOutStarts` wrapper)."""
        self.window = window
        self.advance_at = float(advance_at)
        self.path = Path(run_dir) / "curriculum.csv"
        self.level = 0
        self.episodes = 0
        self.outcomes: deque[bool] = deque(maxlen=window)
        self.rows: list[list[Any]] = []

    @property
    def at_last_level(self) -> bool:
        """Whether the training envs are on the last level: the env's own tolerances."""
        return self.level == len(self.levels) - 1

    def _apply(self, success_rate: float) -> None:
        level = self.levels[self.level]
        self.training_env.env_method("reconfigure", level_overrides(self.base, level))
        if self.drive_out:
            self.training_env.env_method("set_drive_out", level.drive_out)
        self.rows.append(
            [
                self.num_timesteps,
                self.episodes,
                self.level,
                level.position_m,
                level.heading_deg,
                success_rate,
            ]  # fmt: skip
        )
        write_csv(self.path, self.COLUMNS, self.rows)
        self.logger.record("curriculum/level", self.level)

    def _on_training_start(self) -> None:
        self._apply(math.nan)

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if done:
                self.episodes += 1
                self.outcomes.append(bool(info.get("is_success", False)))
        full = len(self.outcomes) == self.window
        if self.level + 1 < len(self.levels) and full:
            rate = sum(self.outcomes) / self.window
            if rate >= self.advance_at:
                self.level += 1
                self.outcomes.clear()
                self._apply(rate)
        return True
