"""Training starts along the slot's drive-out: the states of a reverse curriculum.

A reverse curriculum (Florensa et al., 2017) starts training episodes near the goal and
moves the starts back as the policy learns. The starts here lie on the paper's drive-out
of the episode's slot (:mod:`planners.slot_geometry`): from the goal, straight along the
slot's axis to the parking point S (eq 10-11, eq 14-15), then the exit to the paper's E
(Fig 5, Fig 7), without the straight of one car length beyond it (the env's near start
lies by E). Driven backwards that path parks the car, so every start on it can reach the
goal. Only its poses are used, never the controls that drive it: the policy gets states
to start from, not actions to copy.

:class:`DriveOutStarts` wraps a training env; :class:`~agents.learning.curriculum.Curriculum`
sets the share of the path its starts are drawn from, level by level.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np

from autopark_env.config_utils import check_range
from autopark_env.scene import Scene
from autopark_env.vehicle_params import VehicleParams
from planners.slot_geometry import drive_segments, parallel_exit, perpendicular_exit

__all__ = ["DriveOutStarts", "drive_out_path"]

_BACK_OFF = 0.25
"""Step toward the goal [m] when a drawn start touches an obstacle."""


def drive_out_path(
    scene: Scene, vehicle: VehicleParams, step: float = 0.05
) -> tuple[np.ndarray, np.ndarray]:
    """Poses (N, 3) from the scene's goal out of the slot to the paper's E, spaced
    at most ``step`` [m], and their distance along the path from the goal (N,) [m].

    Parallel and perpendicular slots (the scenes of the registered ids); another kind is a
    ``ValueError``. The exit assumes the paper's safety margin (0.2 m) and no aisle limit;
    where the scene's neighbours are closer than it assumes, some poses touch them
    (:meth:`DriveOutStarts.reset` backs off toward the goal).
    """
    slot = scene.slot
    if slot.kind == "parallel":
        exit_ = parallel_exit(slot, vehicle)
    elif slot.kind == "perpendicular":
        exit_ = perpendicular_exit(slot, vehicle)
    else:
        raise ValueError(
            f"drive-out starts cover parallel and perpendicular slots, not {slot.kind!r}"
        )
    goal = np.asarray(scene.goal, dtype=float)
    # The goal and S share the slot's axis and heading: one straight joins them.
    to_park = exit_.park[:2] - goal[:2]
    along = float(to_park @ (math.cos(goal[2]), math.sin(goal[2])))
    segments = ((0.0, along), *exit_.segments[:-1])  # the last: E's straight
    poses, _ = drive_segments(goal, segments, step)
    distance = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))])
    return poses, distance


class DriveOutStarts(gym.Wrapper):
    """Start each episode at a pose drawn along the slot's drive-out (:func:`drive_out_path`).

    ``share = (lo, hi)``: the start lies a uniform ``[lo, hi]`` share of the path's length
    from the goal (the draw from the env's own ``np_random``, so a seeded env stays
    deterministic); None: the env's own start. A drawn pose that touches an obstacle moves
    toward the goal in steps of 0.25 m until it is free (the goal always is).
    """

    def __init__(self, env: gym.Env, share: tuple[float, float] | None = None) -> None:
        super().__init__(env)
        self.share: tuple[float, float] | None = None
        self.set_drive_out(share)

    def set_drive_out(self, share: tuple[float, float] | None) -> None:
        """The share of the path the next episodes start on (None: the env's start)."""
        if share is not None:
            if len(share) != 2:
                raise ValueError(f"drive-out share must be (lo, hi), got {share!r}")
            lo = check_range("drive-out share lo", share[0], 0.0, 1.0)
            hi = check_range("drive-out share hi", share[1], lo, 1.0)
            share = (lo, hi)
        self.share = share

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        if self.share is None:
            return obs, info
        base = self.env.unwrapped
        poses, distance = drive_out_path(base.scene, base.config.vehicle)
        target = base.np_random.uniform(*self.share) * distance[-1]
        while True:
            i = int(np.searchsorted(distance, target, side="right")) - 1
            if i <= 0 or base.pose_is_free(poses[i]):
                break
            target -= _BACK_OFF
        return base.restart_from(poses[max(i, 0)])
