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
  goal* (the slot rectangle expressed in the goal's frame, stored in
  ``info["slot_in_goal_frame"]``: the true slot in the true goal's frame, constant over an
  episode, or with ``goal_source="perception"`` the detected slot in the perceived goal's
  frame, refreshed with the goal; None where there is no slot, as in a TPCAP case or before
  the first detection), the car stands (``|info["speed"]| <= speed_mps``), and it has not crashed. At the
  episode's own goal this is the env's ``is_success`` judged on the observed pose (the one
  the goal vector encodes; without localisation noise, the true one);
* **crash** (``info["collision"]``, ``info["out_of_bounds"]`` or ``info["moving_contact"]``)
  and **standing** do not
  depend on the goal, so they are read from ``info``.

A relabelled goal the car did reach earns the bonus; an original success relabelled with
a goal the car missed does not. Missing ``info`` keys read as no crash and not standing.

**The placeholder goal.** With ``goal_source="perception"`` the goal comes from the slot
the LiDAR detects, and before the first detection there is none. The desired goal is then
the placeholder ``[x / s, y / s, 0, 0]`` (the car's own observed position, heading
components zero; :meth:`autopark_env.observation.ObservationLayout.build`): no pose
produces it, since a real goal has ``cos^2 + sin^2 = 1``, and it puts zeros in the
ego-frame goal entries. A desired goal with ``cos^2 + sin^2 < 0.5``
(:func:`is_placeholder_goal`) earns the constant :attr:`RewardSpec.placeholder_reward`,
``-(2 (w0 + w1 + w2 + w3)) ** p`` (-2.28 with the defaults), minus the collision penalty on
a crash, and never the bonus. Why that constant:

* it is a function of the desired goal vector alone, so it is HER-correct: a transition
  taken blind and relabelled with a goal the car later achieved (always a real pose) gets
  the normal reward of that goal;
* it does not reward staying blind: it is the distance term of a goal 2 away in every
  component, 20 m along and 20 m across (s = 10 m) and facing the other way (2 is the
  largest difference of a cos or a sin), so every goal within 20 m of the car along each
  axis earns at least as much, whatever its heading. A detected slot lies within the
  perception's region of interest (16 m ahead, 10 m to the right of the sensor), so the
  step on which the goal appears pays more than the blind step before it (measured in
  ``docs/experiments.md``, 2026-12-17);
* a crash still costs the collision penalty on top, blind or not.

The goal-space tests use only ``+ - * /`` and ``sqrt`` (correctly rounded in Python and in
numpy alike), in the same order in :func:`reward_one` and :func:`reward_batch`, so one
transition and a batch give bit-identical rewards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "RewardSpec",
    "slot_in_goal_frame",
    "is_placeholder_goal",
    "reward_one",
    "reward_batch",
    "PLACEHOLDER_NORM2",
]

PLACEHOLDER_NORM2 = 0.5
"""A desired goal whose heading components have ``cos^2 + sin^2`` below this is the
placeholder (0 exactly; a real goal's is 1 within float32 rounding)."""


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

    @property
    def placeholder_reward(self) -> float:
        """The reward of a step whose desired goal is the placeholder (no crash):
        ``-(2 (w0 + w1 + w2 + w3)) ** p``, the distance term of a goal 2 away in every
        component (the module's doc says why)."""
        return -float(np.power(np.array([2.0 * sum(self.weights)]), self.p)[0])


def is_placeholder_goal(desired) -> bool | np.ndarray:
    """Whether a desired goal (4,) or goals (B, 4) are the placeholder of a goal not yet
    perceived (heading components ``cos^2 + sin^2 <`` :data:`PLACEHOLDER_NORM2`)."""
    d = np.asarray(desired, dtype=np.float64)
    placeholder = d[..., 2] * d[..., 2] + d[..., 3] * d[..., 3] < PLACEHOLDER_NORM2
    return bool(placeholder) if placeholder.ndim == 0 else placeholder


def slot_in_goal_frame(
    slot_pose, half_length: float, half_depth: float, goal, shear: float = 0.0
) -> tuple:
    """The slot rectangle in the frame of the goal pose: ``(u, v, cos, sin, hl, hd)``, and
    for an angled bay's parallelogram its ``shear`` too (a 7-tuple).

    ``slot_pose`` ``(x, y, yaw)`` is the slot's centre and axis in the world, ``goal`` the
    rear-axle goal pose; ``hl`` / ``hd`` are the half length and half depth the footprint
    must stay within (tolerance included). ``shear`` (:attr:`autopark_env.scene.Slot.shear`,
    0 for a rectangle): a point at ``(p, q)`` along and across the slot's axis from its
    centre is inside when ``|p - shear q| <= hl`` and ``|q| <= hd``.
    """
    sx, sy, syaw = (float(v) for v in slot_pose)
    gx, gy, gyaw = (float(v) for v in goal)
    c, s = math.cos(gyaw), math.sin(gyaw)
    dx, dy = sx - gx, sy - gy
    rel = syaw - gyaw
    frame = (
        c * dx + s * dy,
        c * dy - s * dx,
        math.cos(rel),
        math.sin(rel),
        float(half_length),
        float(half_depth),
    )
    return frame if shear == 0.0 else (*frame, float(shear))


def _corners(spec: RewardSpec) -> tuple[tuple[float, float], ...]:
    r, f, h = spec.rear, spec.front, spec.half_width
    return ((-r, -h), (f, -h), (f, h), (-r, h))


def reward_one(spec: RewardSpec, achieved, desired, info: dict[str, Any]) -> float:
    """The reward of one transition: goal vectors as sequences of 4 float64 numbers (as
    ``ndarray.tolist()`` gives them; float32 values would make the result differ from
    :func:`reward_batch`'s)."""
    a0, a1, a2, a3 = achieved
    d0, d1, d2, d3 = desired
    placeholder = d2 * d2 + d3 * d3 < PLACEHOLDER_NORM2
    w0, w1, w2, w3 = spec.weights
    dist = abs(a0 - d0) * w0 + abs(a1 - d1) * w1 + abs(a2 - d2) * w2 + abs(a3 - d3) * w3
    # The batch's numpy power for p != 0.5: math.pow may round differently.
    reward = -math.sqrt(dist) if spec.p == 0.5 else -float(np.power(np.array([dist]), spec.p)[0])
    crash = _crashed(info)
    if crash:
        return (spec.placeholder_reward if placeholder else reward) - spec.collision_penalty
    if placeholder:
        return spec.placeholder_reward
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
        su, sv, sc, ss, hl, hd = slot[:6]
        shear = slot[6] if len(slot) > 6 else 0.0
        for px, py in _corners(spec):
            qx = u + cr * px - sr * py - su
            qy = v + sr * px + cr * py - sv
            across = sc * qy - ss * qx
            if abs(sc * qx + ss * qy - shear * across) > hl or abs(across) > hd:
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
    slots = np.zeros((n, 7))  # the 7th, the shear, is 0 for a rectangle's 6-tuple
    for i, info in enumerate(infos):
        crash[i] = _crashed(info)
        speed[i] = abs(float(info.get("speed", math.inf)))
        slot = info.get("slot_in_goal_frame")
        if slot is not None:
            has_slot[i] = True
            slots[i, : len(slot)] = slot
    nd2 = d[:, 2] * d[:, 2] + d[:, 3] * d[:, 3]
    placeholder = nd2 < PLACEHOLDER_NORM2
    na = np.sqrt(a[:, 2] * a[:, 2] + a[:, 3] * a[:, 3])
    # A placeholder's heading is (0, 0): divide by 1 instead (its success is masked below).
    nd = np.sqrt(np.where(placeholder, 1.0, nd2))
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
    su, sv, sc, ss, hl, hd, shear = slots.T
    inside = np.ones(n, dtype=bool)
    for px, py in _corners(spec):
        qx = u + cr * px - sr * py - su
        qy = v + sr * px + cr * py - sv
        across = sc * qy - ss * qx
        inside &= (np.abs(sc * qx + ss * qy - shear * across) <= hl) & (np.abs(across) <= hd)
    success &= (inside | ~has_slot) & ~placeholder
    reward = np.where(placeholder, spec.placeholder_reward, reward)
    return reward - spec.collision_penalty * crash + spec.success_reward * success


def _crashed(info) -> bool:
    """A crash: a collision with a static obstacle, leaving the bounds, or a contact with a
    moving obstacle (``info["moving_contact"]``, absent where the scene has none)."""
    return bool(
        info.get("collision", False)
        or info.get("out_of_bounds", False)
        or info.get("moving_contact", False)
    )
