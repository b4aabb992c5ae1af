"""What the phase units share: the agent's fixed setup and one episode's state.

Every phase unit is a function of one :class:`Episode`: it reads what the car senses now and
what the episode has found so far, writes what it decides, and returns the action (or None
when it hands over to another phase that acts at the same step).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.policies.expert.config import ExpertConfig
from agents.policies.expert.lidar_map import LidarMap, RowFrame
from agents.policies.expert.pose_filter import PoseFilter
from agents.policies.expert.slot_estimate import SlotEstimate
from autopark_env.vehicle_params import VehicleParams

__all__ = ["PHASES", "Setup", "Search", "Drive", "Episode"]

PHASES = ("search", "approach", "plan", "park", "nudge", "parked", "stopped", "failed")
"""The expert's phases (see :mod:`agents.policies.expert`)."""


@dataclass(frozen=True)
class Setup:
    """What stays fixed from one episode to the next."""

    config: ExpertConfig
    vehicle: VehicleParams
    planner: str
    """One of :data:`agents.policies.expert.config.PLANNERS`."""
    seed: int
    """The agent's seed (with the episode's, seeds the planner)."""
    dt: float
    """Policy period [s]."""
    lidar: Any
    """The env's :class:`autopark_env.lidar.LidarConfig` (the sensor's mounting)."""
    layout: Any
    """The env's :class:`autopark_env.observation.ObservationLayout` (decodes observations)."""
    min_slot_length: dict[str, float]
    """Shortest slot the planners can park in, per kind ('parallel', 'perpendicular',
    'angled': across the car) [m]."""
    pose_gains: tuple[float, float]
    """Gains of the :class:`PoseFilter` for position and heading."""
    known_map: Any = None
    """The map a TPCAP case hands the planner (:class:`~.known_map.KnownMap`), or None:
    the car searches for a slot with its LiDAR."""


@dataclass
class Search:
    """The search phase's memory: the row, the line driven along it, the slot candidate."""

    line: tuple[float, float, float] | None = None
    """The first pose ``(x, y, yaw)``: the search line's origin and direction."""
    row: RowFrame | None = None
    """The row frame from the fitted kerb line, once it is seen."""
    lateral: float | None = None
    """The row-frame ``v`` the car keeps while searching [m]."""
    locked: bool = False
    """Whether ``lateral`` was taken in the fitted row frame (it then only grows)."""
    row_end: float | None = None
    """Largest ``u`` of the parked row seen so far [m]."""
    candidate: SlotEstimate | None = None
    """The latest measurement of the nearest slot ahead."""
    agreeing: int = 0
    """How many measurements in a row agreed with ``candidate``."""
    given_up: list[np.ndarray] = field(default_factory=list)
    """Centres (x, y) [m] of the slots given up on a closer look: not taken again."""


@dataclass
class Drive:
    """The controllers and the path being followed."""

    tracker: Any = None
    """The :class:`controllers.PathTracker`, made at the first path."""
    pedals: Any = None
    """The :class:`controllers.FuzzySpeedController`, made at the first pedal action."""
    path_kind: str | None = None
    """What the path is for: 'approach', 'park' or 'nudge'."""
    hold_gear: int = 1
    """Gear of the last pedal action, held while braking."""
    rest: tuple[np.ndarray, np.ndarray] | None = None
    """On a known map: the plan after the move being driven, poses (N, 3) and directions (N,)."""
    shuffling: bool = False
    """On a known map: the plan came from :class:`planners.shuffle.ShufflePlanner` (the car
    shuffles into a tight slot; its replans are shuffles too)."""
    guard_points: np.ndarray | None = None
    """The latest scan's obstacle returns (k, 2) [m], world frame (:mod:`.guard`)."""
    guard_sensor: np.ndarray | None = None
    """Sensor pose of the scan of ``guard_points``."""
    blocked_s: float = 0.0
    """How long the way has been blocked [s]."""


@dataclass
class Episode:
    """One episode's state (see the module docstring)."""

    setup: Setup
    seed: int
    """The episode's seed."""
    pose_filter: PoseFilter
    map: LidarMap = field(default_factory=LidarMap)
    phase: str = "search"
    time_s: float = 0.0
    """Simulated time since reset [s]."""
    steps: int = 0
    """Steps taken, this one included."""
    pose: np.ndarray | None = None
    """Filtered rear-axle pose (x, y, yaw) [m, m, rad]."""
    speed: float = 0.0
    """Measured signed speed [m/s]."""
    accel: float = 0.0
    """Speed change over the last step [m/s^2]."""
    steer: float = 0.0
    """Measured steering angle [rad]."""
    last_sensor: np.ndarray | None = None
    """Sensor pose of the last scan added to the map."""
    estimate: SlotEstimate | None = None
    """The slot taken, as last measured."""
    taken: list[SlotEstimate] = field(default_factory=list)
    """Every slot taken, as first measured, in order (a slot given up on a closer look is
    followed by the next one taken)."""
    attempted: list[SlotEstimate] = field(default_factory=list)
    """The slots of ``taken`` that a parking path was planned into, in order."""
    attempts: int = 0
    """Planner calls for the current manoeuvre."""
    corrections: int = 0
    """Correction manoeuvres after the first parking."""
    search: Search = field(default_factory=Search)
    drive: Drive = field(default_factory=Drive)
    planned_path: np.ndarray | None = None
    planning_time_s: float = 0.0
    parking_started_time_s: float | None = None
    desired_speed: float | None = None
    last_error: str | None = None
    events: list[tuple[float, str]] = field(default_factory=list)
    """``(time [s], what happened)``, in order."""

    @property
    def goal(self) -> np.ndarray | None:
        """The goal pose (3,) being parked at: the known map's, else the slot estimate's."""
        if self.setup.known_map is not None:
            return self.setup.known_map.goal
        return None if self.estimate is None else self.estimate.goal

    def event(self, text: str) -> None:
        """Log ``text`` at the current time."""
        self.events.append((round(self.time_s, 2), text))

    def note_once(self, text: str) -> None:
        """Log ``text`` unless it is the last entry already."""
        if not self.events or self.events[-1][1] != text:
            self.event(text)
