"""Policy inputs for the learned agents: the ego-frame part of the observation, standardised.

SB3's default ``MultiInputPolicy`` extractor flattens every key, world-frame coordinates
included: the rear axle's ``x / s, y / s`` and both goal vectors. Those move with the scene
(every seed draws another lot), so a network must learn to ignore them, and what decides
the steering (the goal and the parked cars relative to the car, a few cm of them at the
switching point of a manoeuvre) arrives as differences of 1e-3 in inputs of order 1.

:class:`EgoFrameFeatures` keeps only ``observation[4:]``: speed, steering, gear,
acceleration, the goal in the ego frame and the ego-frame rectangles (all, or the nearest
few)
(:mod:`autopark_env.observation` lists them), and standardises each with a mean and a
standard deviation held as buffers. :func:`set_feature_statistics` fits those to a dataset
(behaviour cloning and DAgger do it before their first update); the buffers are part of
the policy's ``state_dict``, so a saved zip restores them. Until they are set the
extractor is the identity on those entries.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

__all__ = ["EgoFrameFeatures", "EGO_FRAME_START", "MIN_STD", "set_feature_statistics"]

EGO_FRAME_START = 4
"""``observation[:4]`` is the world-frame pose (x / s, y / s, cos yaw, sin yaw): dropped."""

MIN_STD = 1e-2
"""Floor of a feature's standard deviation (constant inputs: zero-padded rectangle rows)."""


class EgoFrameFeatures(BaseFeaturesExtractor):
    """``(observation[4:end] - mean) / std``: the ego-frame entries, standardised.

    ``rectangles``: how many of the observation's nearest-first obstacle rectangles to
    keep (None: all). Fewer inputs leave a network trained on a few hundred scenes less to
    tell them apart by (the far rectangles change with the scene and rarely with the
    manoeuvre).
    """

    def __init__(self, observation_space: spaces.Dict, rectangles: int | None = None) -> None:
        from autopark_env.observation import EGO_SIZE, RECT_SIZE

        if not isinstance(observation_space, spaces.Dict) or "observation" not in (
            observation_space.spaces
        ):
            raise ValueError(
                "EgoFrameFeatures needs a Dict observation space with an 'observation' key, "
                f"got {observation_space}"
            )
        total = int(observation_space.spaces["observation"].shape[0])
        available = (total - EGO_SIZE) // RECT_SIZE
        if total < EGO_SIZE or (total - EGO_SIZE) % RECT_SIZE:
            raise ValueError(f"not an autopark observation vector (size {total})")
        if rectangles is not None and not 0 <= rectangles <= available:
            raise ValueError(f"rectangles must lie in [0, {available}], got {rectangles}")
        keep = available if rectangles is None else int(rectangles)
        self.end = EGO_SIZE + RECT_SIZE * keep
        size = self.end - EGO_FRAME_START
        super().__init__(observation_space, features_dim=size)
        self.register_buffer("mean", torch.zeros(size))
        self.register_buffer("std", torch.ones(size))

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        x = observations["observation"][:, EGO_FRAME_START : self.end]
        return (x - self.mean) / self.std


def set_feature_statistics(model, observations: np.ndarray) -> int:
    """Fit the mean and std of every :class:`EgoFrameFeatures` in ``model``'s policy.

    ``observations``: the ``observation`` vectors of a dataset, shape (N, D). Returns the
    number of extractors set (actor and critics each have one in SAC/TQC); 0 when the
    policy uses another extractor, which is left alone.
    """
    obs = np.asarray(observations, dtype=np.float64)
    if obs.ndim != 2 or len(obs) == 0:
        raise ValueError(f"observations must have shape (N, D) with N > 0, got {obs.shape}")
    count = 0
    for module in model.policy.modules():
        if isinstance(module, EgoFrameFeatures):
            if obs.shape[1] < module.end:
                raise ValueError(
                    f"observation vectors of size {obs.shape[1]} do not fit the policy "
                    f"(expects at least {module.end})"
                )
            part = obs[:, EGO_FRAME_START : module.end]
            mean = torch.as_tensor(part.mean(axis=0), dtype=torch.float32)
            std = torch.as_tensor(np.maximum(part.std(axis=0), MIN_STD), dtype=torch.float32)
            module.mean.copy_(mean.to(module.mean.device))
            module.std.copy_(std.to(module.std.device))
            count += 1
    return count
