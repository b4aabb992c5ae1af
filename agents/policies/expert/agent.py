"""The expert as an agent: the ``predict`` protocol and the dispatch to the phase units."""

from __future__ import annotations

import math
import traceback
from typing import Any

import numpy as np

from agents.policies.expert import known_map, park, plan, search, track
from agents.policies.expert.config import PLANNERS, ExpertConfig
from agents.policies.expert.episode import PHASES, Episode, Setup
from agents.policies.expert.pedals import brake, hold
from agents.policies.expert.pose_filter import PoseFilter
from agents.policies.expert.sense import sense
from agents.policies.expert.slot_estimate import SlotEstimate
from autopark_env.config import EnvConfig
from autopark_env.config_utils import check_choice
from autopark_env.vehicle_params import VehicleParams

__all__ = ["ExpertAgent"]

_UNITS = {
    "search": search.step,
    "approach": search.approach,
    "park": track.step,
    "nudge": track.step,
    "plan": plan.step,
    "parked": park.step,
    "stopped": hold,
    "failed": hold,
}
"""The phase unit of each of :data:`PHASES`: ``unit(episode) -> action``, or None after
handing over to the phase it set, which acts at the same step."""
_KNOWN_MAP_UNITS = {**_UNITS, "plan": known_map.plan_step}
"""The same on a known map (a TPCAP case, :mod:`.known_map`): plan to the map's goal."""


class ExpertAgent:
    """The paper's automatic parking system as a policy (see :mod:`agents.policies.expert`).

    Parameters
    ----------
    env_config : dict or EnvConfig or None
        The env's configuration (the evaluation's): the expert reads the vehicle, the
        LiDAR mounting, the policy frequency, the localisation noise level and the
        observation layout from it. :attr:`env_overrides` are applied on top.
    planner : {"improved_rrt", "hybrid_astar"}
        The parking planner.
    seed : int
        Seeds the planner (the RRT is random).
    vehicle : VehicleParams or None
        Overrides the env config's vehicle.
    config : ExpertConfig or dict or None
        Tuning.

    Attributes read by the evaluation: :attr:`env_overrides`, :attr:`planned_path`,
    :attr:`planning_time_s`, :attr:`parking_started_time_s`, :attr:`desired_speed`,
    :attr:`slots_taken`, :attr:`slots_attempted`; and for
    diagnosis :attr:`phase`, :attr:`last_error`, :attr:`events`, :attr:`estimate`. The
    whole episode's state is :attr:`episode`.
    """

    env_overrides = {"perception": "scan", "expose_scan": "observation", "action_mode": "pedals"}
    """What the expert needs from the env: the LiDAR's scans in the observation (it maps and
    perceives them itself, so the env runs no pipeline of its own), the pedals."""

    def __init__(
        self,
        env_config: dict | EnvConfig | None = None,
        planner: str = "improved_rrt",
        seed: int = 0,
        vehicle: VehicleParams | None = None,
        config: ExpertConfig | dict | None = None,
    ) -> None:
        check_choice("planner", planner, PLANNERS)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise ValueError(f"seed must be an integer, got {seed!r}")
        base = env_config if isinstance(env_config, EnvConfig) else None
        if base is None:
            base = EnvConfig.from_dict(dict(env_config or {}))
        if base.kind == "tpcap":
            self.env_overrides = dict(known_map.MAP_OVERRIDES)
        env_cfg = base.with_(**self.env_overrides)
        if vehicle is not None:
            if not isinstance(vehicle, VehicleParams):
                raise ValueError(f"vehicle must be a VehicleParams, got {type(vehicle).__name__}")
            env_cfg = env_cfg.with_(vehicle=vehicle)
        self.env_config = env_cfg
        self.setup = _make_setup(env_cfg, planner, int(seed), ExpertConfig.from_dict(config))
        self.vehicle = self.setup.vehicle
        self.config = self.setup.config
        self.planner_name = planner
        self.seed = self.setup.seed
        self.episode: Episode
        self.reset(self.seed)

    def reset(self, seed: int | None = None) -> None:
        """Forget the episode (called after every ``env.reset``); ``seed`` is the episode's
        (None: the last one's), which with the agent's seeds the planner."""
        episode_seed = int(seed) if seed is not None else self.episode.seed
        setup = self.setup
        pose_filter = PoseFilter(setup.vehicle.wheelbase, *setup.pose_gains)
        self.episode = Episode(
            setup=setup,
            seed=episode_seed,
            pose_filter=pose_filter,
            phase="search" if setup.known_map is None else "plan",
        )
        self._started = False

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """One action ``[accelerator, brake, gear, steering fraction]`` (float32, shape (4,))."""
        if episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0]):
            if self._started:
                self.reset(None)
        self._started = True
        ep = self.episode
        try:
            sense(ep, observation)
            action = _act(ep)
        except Exception as exc:  # noqa: BLE001  (never raise inside an episode)
            ep.last_error = f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"
            ep.event(f"error: {type(exc).__name__}: {exc}")
            ep.phase = "failed"
            ep.desired_speed = 0.0
            action = brake(ep)
        return action, state

    # What the evaluation and a diagnosis read (see the class docstring).
    @property
    def phase(self) -> str:
        """The current phase, one of :data:`PHASES`."""
        return self.episode.phase

    @property
    def planned_path(self) -> np.ndarray | None:
        """Rear-axle poses (N, 3) of the path being driven; a new array for a new path."""
        return self.episode.planned_path

    @property
    def planning_time_s(self) -> float:
        """Wall time spent in the planners this episode [s]."""
        return self.episode.planning_time_s

    @property
    def parking_started_time_s(self) -> float | None:
        """Simulated time at which the first plan was made (at the start point) [s]."""
        return self.episode.parking_started_time_s

    @property
    def desired_speed(self) -> float | None:
        """The speed asked for at this step [m/s, signed]."""
        return self.episode.desired_speed

    @property
    def last_error(self) -> str | None:
        """Why the episode failed ('failed' phase), with the traceback of an exception."""
        return self.episode.last_error

    @property
    def events(self) -> list[tuple[float, str]]:
        """``(time [s], what happened)`` of the episode, in order."""
        return self.episode.events

    @property
    def estimate(self) -> SlotEstimate | None:
        """The slot taken, as last measured (None before one is taken)."""
        return self.episode.estimate

    @property
    def slots_taken(self) -> list:
        """Every slot taken this episode (:class:`autopark_env.scene.Slot`, as first measured)."""
        return [e.slot for e in self.episode.taken]

    @property
    def slots_attempted(self) -> list:
        """The slots of :attr:`slots_taken` that a parking path was planned into."""
        return [e.slot for e in self.episode.attempted]


def _act(ep: Episode) -> np.ndarray:
    """Run the phase units from the current phase until one returns the action."""
    units = _UNITS if ep.setup.known_map is None else _KNOWN_MAP_UNITS
    for _ in PHASES:
        action = units[ep.phase](ep)
        if action is not None:
            return action
    raise RuntimeError(f"the phase units handed over without acting (now {ep.phase!r})")


def _make_setup(env_cfg: EnvConfig, planner: str, seed: int, config: ExpertConfig) -> Setup:
    """What stays fixed over the episodes, read off the env's configuration."""
    from autopark_env.lidar import LidarConfig
    from autopark_env.observation import ObservationLayout
    from planners.slot_geometry import min_angled_slot, min_parallel_slot, min_perpendicular_slot

    vehicle = env_cfg.vehicle
    lidar = LidarConfig(**env_cfg.lidar)
    return Setup(
        config=config,
        vehicle=vehicle,
        planner=planner,
        seed=seed,
        dt=env_cfg.policy_dt,
        lidar=lidar,
        layout=ObservationLayout(env_cfg, lidar.n_beams * lidar.n_azimuth),
        min_slot_length={
            "parallel": min_parallel_slot(vehicle, config.safety).length,
            "perpendicular": min_perpendicular_slot(vehicle, config.safety).length,
            # Across the car (W + 2 l_s at every bay angle; the angle sets the exit's straight).
            "angled": min_angled_slot(vehicle, math.pi / 4, config.safety).length
            * math.sin(math.pi / 4),
        },
        # Without localisation noise there is nothing to filter: gain 1 passes the fix.
        pose_gains=(
            config.pose_gain if env_cfg.localization_noise_m > 0 else 1.0,
            config.pose_gain if env_cfg.localization_noise_deg > 0 else 1.0,
        ),
        known_map=known_map.known_map(env_cfg),
    )
