"""The phase unit of 'parked': hold the brake, or plan a correction when parked too far off.

Parked with an error to its goal (its own estimate, or a known map's) above
``final_position`` [m] or ``final_heading_deg`` [deg], standing, the car plans again, up to
``corrections`` times.
"""

from __future__ import annotations

import math

import numpy as np

from agents.policies.expert.episode import Episode
from agents.policies.expert.pedals import hold
from autopark_env.geometry import wrap_angle

__all__ = ["step"]


def step(ep: Episode) -> np.ndarray:
    """Hold the brake; start a correction when it is due (planned from the next step on)."""
    cfg = ep.setup.config
    goal = ep.goal
    err = math.hypot(*(ep.pose[:2] - goal[:2]))
    herr = abs(wrap_angle(ep.pose[2] - goal[2]))
    off = err > cfg.final_position or herr > math.radians(cfg.final_heading_deg)
    if off and ep.corrections < cfg.corrections and abs(ep.speed) < 0.05:
        ep.corrections += 1
        ep.attempts = 0
        ep.event(f"parked {err:.3f} m / {math.degrees(herr):.1f} deg off: correcting")
        ep.phase = "plan"
    return hold(ep)
