"""One step's sensing: the observation decoded, the pose filtered, the scan added to the map.

The expert reads only what the car senses (``expose_scan="observation"``): its localised
(noisy) pose, speed and steering angle, and the raw LiDAR scan with the sensor's pose. The
observation's vector is decoded by the env's layout; the scan goes to the map as the
``lidar`` key's rows, padding included (the map skips the NO_RETURN rows), and only when a
new scan is to be mapped.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from agents.policies.expert.episode import Episode
from agents.policies.expert.guard import GUARDED_PHASES, note_scan
from autopark_env.geometry import wrap_angle

__all__ = ["sense", "MAPPING_PHASES"]

MAPPING_PHASES = ("search", "approach", "plan", "nudge")
"""Phases in which the scans go into the map (not while parking: the slot is measured)."""


def sense(ep: Episode, observation: Any) -> None:
    """Advance the clock, filter the pose, read speed, acceleration and steering."""
    dec = ep.setup.layout.decode(_without_scan(observation))
    dt = ep.setup.dt
    if ep.steps > 0:
        ep.time_s += dt
    ep.steps += 1
    ep.pose = ep.pose_filter.update(dec.ego_pose, dec.speed, dec.steer, dt)
    ep.accel = (dec.speed - ep.speed) / dt if ep.steps > 1 else 0.0
    ep.speed = dec.speed
    ep.steer = dec.steer
    scan = observation.get("lidar") if isinstance(observation, Mapping) else None
    if ep.phase in MAPPING_PHASES:
        add_scan(ep, dec, scan)
    # Also while planning, standing: the next step may drive off on the plan.
    if ep.phase in (*GUARDED_PHASES, "plan") and scan is not None and dec.sensor_pose is not None:
        taken_at = np.array(dec.sensor_pose)
        last = ep.drive.guard_sensor
        if last is None or not _same_pose(taken_at, last):
            note_scan(ep, scan, _anchored(ep, dec))
            ep.drive.guard_sensor = taken_at


def _without_scan(observation: Any) -> Any:
    """The observation without its ``lidar`` key (the layout then decodes no scan)."""
    if isinstance(observation, Mapping) and "lidar" in observation:
        return {k: v for k, v in observation.items() if k != "lidar"}
    return observation


def add_scan(ep: Episode, dec, scan: np.ndarray | None) -> None:
    """Add ``scan`` (the observation's ``lidar`` rows) to the map, once, through the filtered
    pose; ``dec`` is the decoded observation (its sensor pose)."""
    sp = dec.sensor_pose
    if sp is None or scan is None:
        return
    if ep.last_sensor is not None and _same_pose(sp, ep.last_sensor):
        return  # the same scan as last step (LiDAR slower than the policy)
    taken_at = np.array(sp)
    if ep.map.add_scan(scan, _anchored(ep, dec), ep.setup.lidar):  # False: no return in it
        ep.last_sensor = taken_at


def _anchored(ep: Episode, dec) -> tuple:
    """The scan's sensor pose; re-anchored on the filtered pose when the scan was taken at
    this step's pose."""
    sp = dec.sensor_pose
    lc = ep.setup.lidar
    ox, oy, oyaw = dec.ego_pose
    c, s = math.cos(oyaw), math.sin(oyaw)
    expect = (ox + c * lc.mount_x - s * lc.mount_y, oy + s * lc.mount_x + c * lc.mount_y)
    if math.hypot(sp[0] - expect[0], sp[1] - expect[1]) < 1e-3:
        x, y, yaw = ep.pose
        c, s = math.cos(yaw), math.sin(yaw)
        sp = (
            x + c * lc.mount_x - s * lc.mount_y,
            y + s * lc.mount_x + c * lc.mount_y,
            sp[2],
            wrap_angle(yaw + math.radians(lc.mount_yaw_deg)),
        )
    return sp


def _same_pose(a, b) -> bool:
    """``np.allclose(a, b, atol=1e-9)`` for two short vectors, in scalar arithmetic."""
    return all(abs(x - y) <= 1e-9 + 1e-5 * abs(y) for x, y in zip(a, b, strict=True))
