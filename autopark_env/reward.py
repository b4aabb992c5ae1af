"""The env's reward as a function of the goal vectors: correct under HER relabelling.

A transition's reward is

``-(w . |achieved - desired|) ** p  -  collision_penalty * crash  +  success_reward * success``

with the goal vectors ``[x / s, y / s, cos yaw, sin yaw]`` of the observation. HER
(Andrychowicz et al., 2017) stores transitions and later swaps their ``desired_goal`` for
another goal, recomputing the reward with ``compute_reward(achieved, desired, info)``. So
every goal-dependent term must be computed from the two goal vectors, never read off the
stored ``info`` (where ``is_success`` was judged against the original goal):

* **success** holds when the achieved pose lies within ``position_m`` and ``heading_rad``
  of the desired pose, the car's footprint lies inside the slot *placed at the desired
  goal* (the slot rectangle expressed in the goal's frame, constant over an episode and
  stored in ``info["slot_in_goal_frame"]``; None where there is no slot, as in a TPCAP
  case), the car stands (``|info["speed"]| <= speed_mps``), and it has not crashed. At the
  episode's own goal this is the env's ``is_success`` judged on the observed pose (the one
  the goal vector encodes; without localisation noise, the true one);
* **crash** (``info["collision"]``, ``info["out_of_bounds"]`` or ``info["moving_contact"]``)
  and **standing** do not
  depend on the goal, so they are read from ``info``.

A relabelled goal the car did reach earns the bonus; an original success relabelled with
a goal the car missed does not. Missing ``info`` keys read as no crash and not standing.

The goal-space tests use only ``+ - * /`` and ``sqrt`` (correctly rounded in Python and in
numpy alike), in the same order in :func:`reward_one` and :func:`reward_batch`, so one
transition and a batch give bit-identical rewards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["RewardSpec", "slot_in_goal_frame", "reward_one", "reward_batch"]


@dataclass(frozen=True)
class RewardSpec:
    """Everything the reward needs besides the goals and ``info``."""

    weights: tuple[float, float, float, float]
    """Weights of ``|achieved - desired|``, component by component."""
    p: float
    """Exponent of the weighted distance."""
    scale: float
    """Length scale ``s`` of the goal vectors [m]."""
    position_m: float
    """Success: largest rear-axle distance to the goal [m]."""
    heading_rad: float
    """Success: largest heading error [rad] (below pi)."""
    speed_mps: float
    """Success: largest speed [m/s]."""
    collision_penalty: float
    success_reward: float
    rear: float
    """The footprint behind the rear axle [m] (the rear overhang)."""
    front: float
    """The footprint ahead of the rear axle [m] (length less rear overhang)."""
    half_width: float
    """Half the car's width [m]."""


def slot_in_goal_frame(slot_pose, half_length: float, half_depth: float, goal) -> tuple:
    """The slot rectangle in the frame of the goal pose: ``(u, v, cos, sin, hl, hd)``.

    ``slot_pose`` ``(x, y, yaw)`` is the slot's centre and axis in the world, ``goal`` the
    rear-axle goal pose; ``hl`` / ``hd`` are the half length and half depth the footprint
    must stay within (tolerance included).
    """
    sx, sy, syaw = (float(v) for v in slot_pose)
    gx, gy, gyaw = (float(v) for v in goal)
    c, s = math.cos(gyaw), math.sin(gyaw)
    dx, dy = sx - gx, sy - gy
    rel = syaw - gyaw
    return (
        c * dx + s * dy,
        c * dy - s * dx,
        math.cos(rel),
        math.sin(rel),
        float(half_length),
        float(half_depth),
    )


def _corners(spec: RewardSpec) -> tuple[tuple[float, float], ...]:
    r, f, h = spec.rear, spec.front, spec.half_width
    return ((-r, -h), (f, -h), (f, h), (-r, h))


def reward_one(spec: RewardSpec, achieved, desired, info: dict[str, Any]) -> float:
    """The reward of one transition: goal vectors as sequences of 4 float64 numbers (as
    ``ndarray.tolist()`` gives them; float32 values would make the result differ from
    :func:`reward_batch`'s)."""
    a0, a1, a2, a3 = achieved
    d0, d1, d2, d3 = desired
    w0, w1, w2, w3 = spec.weights
    dist = abs(a0 - d0) * w0 + abs(a1 - d1) * w1 + abs(a2 - d2) * w2 + abs(a3 - d3) * w3
    # The batch's numpy power for p != 0.5: math.pow may round differently.
    reward = -math.sqrt(dist) if spec.p == 0.5 else -float(np.power(np.array([dist]), spec.p)[0])
    crash = _crashed(info)
    if crash:
        return reward - spec.collision_penalty
    if abs(float(info.get("speed", math.inf))) > spec.speed_mps:
        return reward
    # The achieved pose in the desired goal's frame.
    na = math.sqrt(a2 * a2 + a3 * a3)
    nd = math.sqrt(d2 * d2 + d3 * d3)
    ca, sa, cd, sd = a2 / na, a3 / na, d2 / nd, d3 / nd
    ex, ey = (a0 - d0) * spec.scale, (a1 - d1) * spec.scale
    u = cd * ex + sd * ey
    v = cd * ey - sd * ex
    cr = cd * ca + sd * sa  # cos and sin of the heading error
    sr = cd * sa - sd * ca
    if u * u + v * v > spec.position_m * spec.position_m or cr < math.cos(spec.heading_rad):
        return reward
    slot = info.get("slot_in_goal_frame")
    if slot is not None:
        su, sv, sc, ss, hl, hd = slot
        for px, py in _corners(spec):
            qx = u + cr * px - sr * py - su
            qy = v + sr * px + cr * py - sv
            if abs(sc * qx + ss * qy) > hl or abs(sc * qy - ss * qx) > hd:
                return reward
    return reward + spec.success_reward


def reward_batch(spec: RewardSpec, achieved: np.ndarray, desired: np.ndarray, infos) -> np.ndarray:
    """The rewards of a batch: goal vectors (B, 4) float64, ``infos`` B dicts."""
    a = achieved
    d = desired
    w0, w1, w2, w3 = spec.weights
    diff = np.abs(a - d)
    dist = diff[:, 0] * w0 + diff[:, 1] * w1 + diff[:, 2] * w2 + diff[:, 3] * w3
    reward = -np.sqrt(dist) if spec.p == 0.5 else -np.power(dist, spec.p)
    n = dist.shape[0]
    crash = np.zeros(n, dtype=bool)
    speed = np.full(n, np.inf)
    has_slot = np.zeros(n, dtype=bool)
    slots = np.zeros((n, 6))
    for i, info in enumerate(infos):
        crash[i] = _crashed(info)
        speed[i] = abs(float(info.get("speed", math.inf)))
        slot = info.get("slot_in_goal_frame")
        if slot is not None:
            has_slot[i] = True
            slots[i] = slot
    na = np.sqrt(a[:, 2] * a[:, 2] + a[:, 3] * a[:, 3])
    nd = np.sqrt(d[:, 2] * d[:, 2] + d[:, 3] * d[:, 3])
    ca, sa, cd, sd = a[:, 2] / na, a[:, 3] / na, d[:, 2] / nd, d[:, 3] / nd
    ex, ey = (a[:, 0] - d[:, 0]) * spec.scale, (a[:, 1] - d[:, 1]) * spec.scale
    u = cd * ex + sd * ey
    v = cd * ey - sd * ex
    cr = cd * ca + sd * sa
    sr = cd * sa - sd * ca
    success = (
        ~crash
        & (speed <= spec.speed_mps)
        & (u * u + v * v <= spec.position_m * spec.position_m)
        & (cr >= math.cos(spec.heading_rad))
    )
    su, sv, sc, ss, hl, hd = slots.T
    inside = np.ones(n, dtype=bool)
    for px, py in _corners(spec):
        qx = u + cr * px - sr * py - su
        qy = v + sr * px + cr * py - sv
        inside &= (np.abs(sc * qx + ss * qy) <= hl) & (np.abs(sc * qy - ss * qx) <= hd)
    success &= inside | ~has_slot
    return reward - spec.collision_penalty * crash + spec.success_reward * success


def _crashed(info) -> bool:
    """A crash: a collision with a static obstacle, leaving the bounds, or a contact with a
    moving obstacle (``info["moving_contact"]``, absent where the scene has none)."""
    return bool(
        info.get("collision", False)
        or info.get("out_of_bounds", False)
        or info.get("moving_contact", False)
    )
