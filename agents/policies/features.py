"""Policy inputs for the learned agents: the ego-frame part of the observation, standardised.

SB3's default ``MultiInputPolicy`` extractor flattens every key, world-frame coordinates
included: the rear axle's ``x / s, y / s`` and both goal vectors. Those move with the scene
(every seed draws another lot), so a network must learn to ignore them, and what decides
the steering (the goal and the parked cars relative to the car, a few cm of them at the
switching point of a manoeuvre) arrives as differences of 1e-3 in inputs of order 1.

:class:`EgoFrameFeatures` keeps only ``observation[4:]``: speed, steering, gear,
acceleration, the goal in the ego frame and the ego-frame rectangles (all, or the nearest
few; :mod:`autopark_env.observation` lists them), optionally the free distance along rays
from the goal pose (:func:`ray_distances`), and standardises each
with a mean and a standard deviation held as buffers. :func:`set_feature_statistics` fits
those to a dataset (behaviour cloning and DAgger do it before their first update); the
buffers are part of the policy's ``state_dict``, so a saved zip restores them. Until they
are set the extractor is the identity on those entries.
"""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

__all__ = [
    "EgoFrameFeatures",
    "EGO_FRAME_START",
    "MIN_STD",
    "goal_ray_distances",
    "with_goal",
    "ray_distances",
    "set_feature_statistics",
]

EGO_FRAME_START = 4
"""``observation[:4]`` is the world-frame pose (x / s, y / s, cos yaw, sin yaw): dropped."""

MIN_STD = 1e-2
"""Floor of a feature's standard deviation (constant inputs: zero-padded rectangle rows)."""


GOAL_RAY_RANGE = 1.0
"""Longest goal-ray distance reported, in observation units (x ``position_scale_m``: 10 m)."""


def ray_distances(
    observation: torch.Tensor,
    origin: tuple[torch.Tensor, torch.Tensor],
    heading: tuple[torch.Tensor, torch.Tensor],
    n_rays: int,
) -> torch.Tensor:
    """Free distance along ``n_rays`` rays from a pose to the nearest obstacle rectangle.

    ``observation``: (B, D) vectors of :mod:`autopark_env.observation` (no scan block).
    ``origin`` (x, y) and ``heading`` (cos, sin): (B, 1) tensors in the ego frame, in
    observation units. Ray k leaves the origin at angle ``2 pi k / n_rays`` from the
    heading (ray 0 straight ahead, then counter-clockwise); each is cut by the slab test
    against every valid obstacle rectangle (oriented boxes). Returns (B, n_rays) distances
    in observation units, at most :data:`GOAL_RAY_RANGE`, 0 for a ray that starts inside a
    rectangle; they do not depend on the order in which the rectangles are listed.
    """
    from autopark_env.observation import EGO_SIZE, RECT_SIZE

    b = observation.shape[0]
    gx, gy = origin
    gc, gs = heading
    rects = observation[:, EGO_SIZE:].reshape(b, -1, RECT_SIZE)
    cx, cy, rc, rs = rects[..., 0], rects[..., 1], rects[..., 2], rects[..., 3]
    hl, hw, valid = 0.5 * rects[..., 4], 0.5 * rects[..., 5], rects[..., 6] > 0.5
    phi = torch.arange(n_rays, dtype=observation.dtype, device=observation.device)
    phi = phi * (2.0 * torch.pi / n_rays)
    # Ray directions in the ego frame: the heading (gc, gs) turned by phi.
    dx = gc * torch.cos(phi) - gs * torch.sin(phi)  # (B, R)
    dy = gs * torch.cos(phi) + gc * torch.sin(phi)
    # Everything in each rectangle's frame: (B, R, M).
    px, py = (gx - cx)[:, None, :], (gy - cy)[:, None, :]
    u0 = px * rc[:, None, :] + py * rs[:, None, :]
    v0 = -px * rs[:, None, :] + py * rc[:, None, :]
    du = dx[..., None] * rc[:, None, :] + dy[..., None] * rs[:, None, :]
    dv = -dx[..., None] * rs[:, None, :] + dy[..., None] * rc[:, None, :]
    eps = 1e-9
    du = torch.where(du.abs() < eps, torch.full_like(du, eps), du)
    dv = torch.where(dv.abs() < eps, torch.full_like(dv, eps), dv)
    t1u, t2u = (-hl[:, None, :] - u0) / du, (hl[:, None, :] - u0) / du
    t1v, t2v = (-hw[:, None, :] - v0) / dv, (hw[:, None, :] - v0) / dv
    t_in = torch.maximum(torch.minimum(t1u, t2u), torch.minimum(t1v, t2v))
    t_out = torch.minimum(torch.maximum(t1u, t2u), torch.maximum(t1v, t2v))
    hit = (t_out >= torch.clamp(t_in, min=0.0)) & valid[:, None, :]
    dist = torch.where(hit, torch.clamp(t_in, min=0.0), torch.full_like(t_in, GOAL_RAY_RANGE))
    return torch.clamp(dist.min(dim=2).values, max=GOAL_RAY_RANGE)


def goal_ray_distances(observation: torch.Tensor, n_rays: int) -> torch.Tensor:
    """:func:`ray_distances` from the goal rear axle, ray 0 along the goal heading.

    They are the slot's shape as the parked car would see it: the room ahead and behind
    (parallel) or beside (perpendicular) the goal pose, what the manoeuvre depends on, in
    a few numbers.
    """
    return ray_distances(
        observation,
        (observation[:, 8:9], observation[:, 9:10]),
        (observation[:, 10:11], observation[:, 11:12]),
        n_rays,
    )


class EgoFrameFeatures(BaseFeaturesExtractor):
    """The ego-frame entries of the observation and the goal rays, standardised.

    Features, in this order: ``observation[4:end]`` (ego state, goal in the ego frame, the
    first ``rectangles`` rectangles), then, with ``goal_rays > 0``,
    :func:`goal_ray_distances` over all the observation's rectangles; each standardised by
    the buffers ``mean`` and ``std``.

    :param observation_space: the env's ``Dict`` observation space (an ``observation`` key)
    :param rectangles: how many of the observation's nearest-first obstacle rectangles to
        keep (None: all); the goal rays describe the slot with fewer inputs
    :param goal_rays: rays of free distance from the goal pose (0: none)
    :param goal_from_desired: compute the goal in the ego frame (``observation[8:12]``)
        from ``desired_goal`` and the observed pose ``observation[:4]`` instead of reading
        it. Needed with HER: a relabelled transition carries a new ``desired_goal`` but the
        ``observation`` of the original goal, and a policy reading ``observation[8:12]``
        would be told one goal and rewarded for another. Without relabelling the two agree
        up to float32 rounding.
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        rectangles: int | None = None,
        goal_rays: int = 0,
        goal_from_desired: bool = False,
    ) -> None:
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
        if isinstance(goal_rays, bool) or not isinstance(goal_rays, int) or goal_rays < 0:
            raise ValueError(f"goal_rays must be an integer >= 0, got {goal_rays!r}")
        if not isinstance(goal_from_desired, bool):
            raise ValueError(f"goal_from_desired must be True or False, got {goal_from_desired!r}")
        if goal_from_desired and "desired_goal" not in observation_space.spaces:
            raise ValueError(
                "goal_from_desired needs a 'desired_goal' key in the observation space"
            )
        self.goal_from_desired = goal_from_desired
        keep = available if rectangles is None else int(rectangles)
        self.end = EGO_SIZE + RECT_SIZE * keep
        self.goal_rays = int(goal_rays)
        size = self.end - EGO_FRAME_START + self.goal_rays
        super().__init__(observation_space, features_dim=size)
        self.register_buffer("mean", torch.zeros(size))
        self.register_buffer("std", torch.ones(size))

    def raw(self, observation: torch.Tensor) -> torch.Tensor:
        """The features before standardisation, from (B, D) observation vectors."""
        ego = observation[:, EGO_FRAME_START : self.end]
        if not self.goal_rays:
            return ego
        return torch.cat([ego, goal_ray_distances(observation, self.goal_rays)], dim=1)

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        observation = observations["observation"]
        if self.goal_from_desired:
            observation = with_goal(observation, observations["desired_goal"])
        return (self.raw(observation) - self.mean) / self.std


def with_goal(observation: torch.Tensor, desired_goal: torch.Tensor) -> torch.Tensor:
    """``observation`` (B, D) with entries 8-11 (the goal in the observed ego frame) computed
    from ``desired_goal`` (B, 4), ``[x / s, y / s, cos yaw, sin yaw]`` in the world frame,
    and the observed pose ``observation[:, :4]`` in the same units: the layout's formula
    (:meth:`autopark_env.observation.ObservationLayout.build`)."""
    x, y, c, s = (observation[:, k] for k in range(4))
    dx, dy = desired_goal[:, 0] - x, desired_goal[:, 1] - y
    gc, gs = desired_goal[:, 2], desired_goal[:, 3]
    goal = torch.stack([c * dx + s * dy, c * dy - s * dx, gc * c + gs * s, gs * c - gc * s], 1)
    return torch.cat([observation[:, :8], goal, observation[:, 12:]], dim=1)


def set_feature_statistics(model, observations: np.ndarray) -> int:
    """Fit the mean and std of every :class:`EgoFrameFeatures` in ``model``'s policy.

    ``observations``: the ``observation`` vectors of a dataset, shape (N, D). Returns the
    number of extractors set (actor and critics each have one in SAC/TQC); 0 when the
    policy uses another extractor, which is left alone.
    """
    obs = np.asarray(observations, dtype=np.float32)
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
            with torch.no_grad():
                part = module.raw(torch.as_tensor(obs, device=module.mean.device)).double()
            mean = part.mean(dim=0).float()
            std = torch.clamp(part.std(dim=0, unbiased=False), min=MIN_STD).float()
            module.mean.copy_(mean)
            module.std.copy_(std)
            count += 1
    return count
