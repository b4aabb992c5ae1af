"""The environment's configuration: one typed, validated dataclass (no gymnasium inside).

``gym.make(id, config={...})`` hands a highway-env style dict to :meth:`EnvConfig.from_dict`,
which converts it once: nested dicts become :class:`VehicleParams` and :class:`SceneConfig`,
an unknown key or an out-of-range value raises a ``ValueError`` that names it. Every field is
documented here; the env's docstring lists them too.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Any

from autopark_env.config_utils import (
    check_choice,
    check_range,
    is_integer,
    is_number,
    plain_number,
)
from autopark_env.scenarios import KINDS as SCENE_KINDS
from autopark_env.scenarios import SceneConfig, check_vehicle_fits
from autopark_env.vehicle_params import DEFAULT_CAR, TPCAP_CAR, VehicleParams

__all__ = [
    "EnvConfig",
    "KINDS",
    "START_MODES",
    "PERCEPTIONS",
    "GOAL_SOURCES",
    "ACTION_MODES",
    "EXPOSE_SCAN",
    "VEHICLE_PRESETS",
]

KINDS = ("parallel", "perpendicular", "random", "tpcap")
"""Scene kinds: the generator's two, 'random' (either, drawn per episode), and 'tpcap' (the
case of ``case_file``)."""
START_MODES = ("search", "near")
PERCEPTIONS = ("ground_truth", "lidar", "scan")
GOAL_SOURCES = ("scene", "perception", "none")
"""Where the observation's ``desired_goal`` comes from (``EnvConfig.goal_source``)."""
ACTION_MODES = ("acceleration", "pedals")
EXPOSE_SCAN = ("none", "info", "observation")
VEHICLE_PRESETS = {"default": DEFAULT_CAR, "tpcap": TPCAP_CAR}
"""Names accepted for ``vehicle`` besides a dict or a :class:`VehicleParams`."""
_FLOAT_FIELDS = (
    "policy_frequency",
    "simulation_frequency",
    "steering_lag_s",
    "pedal_lag_s",
    "localization_noise_m",
    "localization_noise_deg",
    "rectangle_noise_m",
    "lidar_rate_hz",
    "position_scale_m",
    "success_position_m",
    "success_heading_deg",
    "success_speed_mps",
    "slot_tolerance_m",
    "reward_p",
    "collision_penalty",
    "success_reward",
)
"""Fields stored as Python floats once checked (numpy scalars are accepted and converted)."""


def _check_int(where: str, value: Any, low: int, high: int) -> int:
    """Check an integer (or an integral float, Python's or numpy's) in [low, high]."""
    if not is_integer(value):
        if not (is_number(value) and math.isfinite(value) and float(value).is_integer()):
            raise ValueError(f"{where} must be an integer, got {value!r}")
    value = int(value)
    if not low <= value <= high:
        raise ValueError(f"{where} must lie in [{low}, {high}], got {value}")
    return value


@dataclass(frozen=True)
class EnvConfig:
    """Everything that shapes a :class:`~autopark_env.env.ParkingEnv` (SI units)."""

    kind: str = "parallel"
    """Scene kind: 'parallel', 'perpendicular', 'random' (drawn per episode) or 'tpcap' (the
    TPCAP case of ``case_file``, ``autopark/TPCAP-v0``)."""
    start: str = "near"
    """'near': start close to a reachable start point, with random offsets (the usual RL
    task); 'search': start behind the row, driving along the aisle (the paper's task)."""
    perception: str = "ground_truth"
    """'ground_truth': obstacle rectangles from the true scene (plus ``rectangle_noise_m``);
    'lidar': rectangles from the simulated HDL-32E and the perception pipeline; 'scan': the
    HDL-32E's scans only (``expose_scan`` 'info' or 'observation'), for an agent that runs
    its own perception on them: the env runs no pipeline, the observation's rectangle rows
    are zero and no slot is detected (the expert's mode: it maps the scans itself)."""
    goal_source: str | None = None
    """Where the observation's goal (``desired_goal``, the ego-frame goal entries, the
    reward) comes from. 'scene': the true goal of the scene's slot, known from the reset on
    (privileged with ``perception='lidar'``: the agent is told where the slot is before its
    LiDAR has seen it). 'perception': the goal of the slot the LiDAR pipeline detects
    (``info['detected_slot']``), fused over the scans
    (:class:`~autopark_env.perception.slot_fusion.SlotFusion`) and placed by the scene's
    own rule (:func:`~autopark_env.scenarios.slot_goal_pose`), a placeholder before the
    first detection (:mod:`autopark_env.reward`); needs
    ``perception='lidar'`` (ground truth detects no slot). None (default): 'perception'
    with ``perception='lidar'``, else 'scene' (:attr:`resolved_goal_source`); kind 'tpcap'
    always 'scene' (a TPCAP case gives its goal and has no slot to detect). Kept as given,
    so that ``with_(perception=...)`` moves the default along. ``info['is_success']`` and
    the evaluation score against the true slot either way. 'none': no goal, the
    placeholder at every step, for an agent that finds the slot itself (the default with
    ``perception='scan'``)."""
    action_mode: str = "acceleration"
    """'acceleration' (Box(-1, 1, (2,))) or 'pedals' (accelerator, brake, gear, steering)."""
    vehicle: VehicleParams = DEFAULT_CAR
    """The ego car: a dict of :class:`VehicleParams` fields, a VehicleParams, or a preset
    name ('default', 'tpcap')."""
    scene: SceneConfig = field(default_factory=SceneConfig)
    """Ranges of the scene generator: a dict of :class:`SceneConfig` fields."""
    lidar: dict = field(default_factory=dict)
    """Keyword arguments of ``autopark_env.lidar.LidarConfig``, checked there when a LiDAR
    is built (``perception='lidar'`` or ``expose_scan != 'none'``)."""
    policy_frequency: float = 10.0
    """Agent decisions per simulated second [Hz]."""
    simulation_frequency: float = 20.0
    """Integration and collision-check steps per simulated second [Hz]; an integer
    multiple of ``policy_frequency``."""
    steering_lag_s: float = 0.1
    """Time constant of the steering actuator's first-order lag [s] (0: none)."""
    pedal_lag_s: float = 0.2
    """Time constant of the longitudinal response [s] (both action modes; 0: none)."""
    localization_noise_m: float = 0.0
    """Standard deviation of the Gaussian error of the observed rear-axle x and y [m]."""
    localization_noise_deg: float = 0.0
    """Standard deviation of the Gaussian error of the observed yaw [deg]."""
    rectangle_noise_m: float = 0.0
    """Ground-truth perception: standard deviation of the Gaussian error added to each
    rectangle's centre, length and width, drawn anew every step [m]."""
    observation_rectangles: int = 12
    """K: number of nearest obstacle rectangles in the observation (zero-padded)."""
    expose_scan: str = "none"
    """'none'; 'info': ``info['lidar_points']`` and ``info['lidar_pose']``; 'observation':
    an observation key ``'lidar'`` with the latest scan, zero-padded."""
    lidar_rate_hz: float = 10.0
    """Scans per simulated second [Hz]; at most ``policy_frequency`` (scans happen at
    decision times)."""
    position_scale_m: float = 10.0
    """s: every length in the observation and the goals is divided by it, in [0.001, 1000] [m]."""
    success_position_m: float = 0.20
    """Largest rear-axle distance to the goal pose that counts as parked [m]."""
    success_heading_deg: float = 3.0
    """Largest heading error to the goal pose that counts as parked [deg]."""
    success_speed_mps: float = 0.05
    """Largest speed that counts as stopped [m/s]."""
    slot_tolerance_m: float = 0.02
    """How far the footprint may poke out of the slot polygon and still count as inside [m]."""
    reward_weights: tuple[float, float, float, float] = (1.0, 1.0, 0.3, 0.3)
    """Weights of |achieved - desired| goal components [x/s, y/s, cos yaw, sin yaw]."""
    reward_p: float = 0.5
    """Exponent p of the weighted p-norm reward (highway-env parking's 0.5)."""
    collision_penalty: float = 5.0
    """Subtracted from the reward on the step that collides or leaves the bounds."""
    success_reward: float = 5.0
    """Added to the reward on the step that parks successfully."""
    case_file: str | None = None
    """Path of a TPCAP case CSV (:mod:`autopark_env.tpcap_case`): required with kind
    'tpcap', refused with any other. ``from_dict`` takes a ``case_file`` without a ``kind``
    as kind 'tpcap', and defaults the vehicle of kind 'tpcap' to ``TPCAP_CAR``. With a
    LiDAR, a case's obstacles are upright prisms over their outlines, 1.5 m tall
    (:attr:`autopark_env.scene.PolygonObstacle.height`). Kind 'tpcap' does not read
    ``start`` or ``scene`` (the case fixes the start, the goal and the obstacles)."""
    screen_width: int = 900
    """Rendered image width [px]."""
    screen_height: int = 500
    """Rendered image height [px]."""
    trail_length: int = 400
    """Number of past rear-axle positions drawn as the ego car's trail."""

    def __post_init__(self) -> None:
        check_choice("config.kind", self.kind, KINDS)
        check_choice("config.start", self.start, START_MODES)
        check_choice("config.perception", self.perception, PERCEPTIONS)
        if self.goal_source is not None:
            check_choice("config.goal_source", self.goal_source, GOAL_SOURCES)
            if self.goal_source == "perception" and self.perception != "lidar":
                raise ValueError(
                    "config.goal_source='perception' needs perception='lidar': the goal is "
                    "made from the slot the LiDAR pipeline detects, and ground-truth "
                    f"perception detects none; got perception={self.perception!r} (use "
                    "goal_source='scene', or None for the default)"
                )
            if self.goal_source == "perception" and self.kind == "tpcap":
                raise ValueError(
                    "config.goal_source='perception' does not apply to kind 'tpcap': a TPCAP "
                    "case gives its goal pose and has no slot to detect (use 'scene' or None)"
                )
        check_choice("config.action_mode", self.action_mode, ACTION_MODES)
        check_choice("config.expose_scan", self.expose_scan, EXPOSE_SCAN)
        if not isinstance(self.vehicle, VehicleParams):
            raise ValueError(
                f"config.vehicle must be a VehicleParams, got {type(self.vehicle).__name__}"
            )
        if not isinstance(self.scene, SceneConfig):
            raise ValueError(f"config.scene must be a SceneConfig, got {type(self.scene).__name__}")
        if self.kind == "tpcap":
            self._check_case()
        else:
            if self.case_file is not None:
                raise ValueError(
                    f"config.case_file is read only by kind 'tpcap' (autopark/TPCAP-v0), got "
                    f"kind {self.kind!r}"
                )
            kinds = SCENE_KINDS if self.kind == "random" else (self.kind,)
            check_vehicle_fits(self.vehicle, self.scene, kinds)
        if not isinstance(self.lidar, dict):
            raise ValueError(f"config.lidar must be a dict, got {type(self.lidar).__name__}")
        object.__setattr__(self, "lidar", {k: plain_number(v) for k, v in self.lidar.items()})
        if self.lidar:
            # Settings given are checked now, used or not: a misspelled key must not pass.
            self.lidar_config()
        if self.perception == "scan" and self.expose_scan == "none":
            raise ValueError(
                "config.perception='scan' gives the agent the LiDAR scans only: set "
                "expose_scan to 'info' or 'observation' (it is 'none')"
            )
        if self.perception in ("lidar", "scan"):
            self._check_sensor_above_ground_band()
        pf = check_range(
            "config.policy_frequency", self.policy_frequency, 0.0, 100.0, low_inclusive=False
        )
        sf = check_range(
            "config.simulation_frequency",
            self.simulation_frequency,
            0.0,
            1000.0,
            low_inclusive=False,
        )
        ratio = sf / pf
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                "config.simulation_frequency must be an integer multiple of "
                f"config.policy_frequency, got {sf} Hz and {pf} Hz"
            )
        check_range("config.steering_lag_s", self.steering_lag_s, 0.0, 2.0)
        check_range("config.pedal_lag_s", self.pedal_lag_s, 0.0, 2.0)
        check_range("config.localization_noise_m", self.localization_noise_m, 0.0, 5.0)
        check_range("config.localization_noise_deg", self.localization_noise_deg, 0.0, 45.0)
        check_range("config.rectangle_noise_m", self.rectangle_noise_m, 0.0, 5.0)
        _check_int("config.observation_rectangles", self.observation_rectangles, 0, 64)
        # Scans happen at decision times: with a LiDAR, at most one per policy step.
        check_range(
            "config.lidar_rate_hz",
            self.lidar_rate_hz,
            0.0,
            pf if self.uses_lidar else None,
            low_inclusive=False,
        )
        # Below a millimetre, scaled lengths would overflow float32.
        check_range("config.position_scale_m", self.position_scale_m, 1e-3, 1000.0)
        check_range(
            "config.success_position_m", self.success_position_m, 0.0, 5.0, low_inclusive=False
        )
        check_range(
            "config.success_heading_deg", self.success_heading_deg, 0.0, 90.0, low_inclusive=False
        )
        check_range(
            "config.success_speed_mps", self.success_speed_mps, 0.0, 1.0, low_inclusive=False
        )
        check_range("config.slot_tolerance_m", self.slot_tolerance_m, 0.0, 1.0)
        try:
            weights = tuple(self.reward_weights)
        except TypeError:
            raise ValueError(
                f"config.reward_weights must be 4 numbers, got {self.reward_weights!r}"
            ) from None
        if len(weights) != 4:
            raise ValueError(f"config.reward_weights must be 4 numbers, got {len(weights)}")
        for i, w in enumerate(weights):
            check_range(f"config.reward_weights[{i}]", w, 0.0)
        object.__setattr__(self, "reward_weights", tuple(float(w) for w in weights))
        check_range("config.reward_p", self.reward_p, 0.0, 2.0, low_inclusive=False)
        check_range("config.collision_penalty", self.collision_penalty, 0.0, 1e6)
        check_range("config.success_reward", self.success_reward, 0.0, 1e6)
        _check_int("config.screen_width", self.screen_width, 64, 4096)
        _check_int("config.screen_height", self.screen_height, 64, 4096)
        _check_int("config.trail_length", self.trail_length, 0, 100000)
        for name in ("observation_rectangles", "screen_width", "screen_height", "trail_length"):
            object.__setattr__(self, name, int(getattr(self, name)))
        for name in _FLOAT_FIELDS:
            object.__setattr__(self, name, float(getattr(self, name)))

    # Derived ------------------------------------------------------------------------
    @property
    def substeps(self) -> int:
        """Simulation steps per policy step."""
        return int(round(self.simulation_frequency / self.policy_frequency))

    @property
    def policy_dt(self) -> float:
        """Simulated time of one agent step [s]."""
        return 1.0 / self.policy_frequency

    @property
    def simulation_dt(self) -> float:
        """Simulated time of one integration step [s]."""
        return 1.0 / self.simulation_frequency

    @property
    def uses_lidar(self) -> bool:
        """Whether the env builds the LiDAR (for perception or to expose scans)."""
        return self.perception in ("lidar", "scan") or self.expose_scan != "none"

    @property
    def resolved_goal_source(self) -> str:
        """``goal_source``, its default resolved: 'perception' with LiDAR perception and
        'none' with scans only (but kind 'tpcap'), else 'scene'."""
        if self.goal_source is not None:
            return self.goal_source
        if self.kind == "tpcap":
            return "scene"
        return {"lidar": "perception", "scan": "none"}.get(self.perception, "scene")

    @property
    def success_heading_rad(self) -> float:
        return math.radians(self.success_heading_deg)

    def _check_case(self) -> None:
        """Kind 'tpcap': a case file named."""
        if self.case_file is None:
            raise ValueError(
                "config.case_file is required for kind 'tpcap' (autopark/TPCAP-v0): the path "
                "of a TPCAP case CSV"
            )
        if not isinstance(self.case_file, (str, os.PathLike)):
            raise ValueError(
                f"config.case_file must be a path (str), got {type(self.case_file).__name__}"
            )
        object.__setattr__(self, "case_file", os.fspath(self.case_file))

    def _check_sensor_above_ground_band(self) -> None:
        """Raise if the sensor sits so low that LiDAR perception's height filter is empty.

        The filter (:class:`~autopark_env.perception.PerceptionConfig`, the env's defaults)
        keeps returns below the sensor and above ``ground_margin`` over the ground under
        it: a sensor mounted inside that band keeps nothing.
        """
        from autopark_env.perception import PerceptionConfig

        perception = PerceptionConfig()
        height = self.lidar_config().mount_height
        if perception.z_min is None and height + perception.z_max <= perception.ground_margin:
            raise ValueError(
                f"config.lidar mount_height must exceed {perception.ground_margin:g} m "
                "(the ground margin of LiDAR perception, whose height filter would keep no "
                f"return), got {height:g} m"
            )

    def lidar_config(self):
        """The ``autopark_env.lidar.LidarConfig`` of the ``lidar`` dict (imports the LiDAR)."""
        from autopark_env.lidar import LidarConfig

        known = {f.name for f in fields(LidarConfig)}
        unknown = sorted(str(k) for k in self.lidar if k not in known)
        if unknown:
            raise ValueError(f"unknown config.lidar key(s) {unknown}; known keys: {sorted(known)}")
        return LidarConfig(**self.lidar)

    def __getitem__(self, key: str) -> Any:
        """highway-env style read access: ``config["policy_frequency"]``."""
        if key not in {f.name for f in fields(self)}:
            raise KeyError(key)
        return getattr(self, key)

    def with_(self, **changes: Any) -> EnvConfig:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    @classmethod
    def from_dict(cls, values: dict | EnvConfig | None) -> EnvConfig:
        """Build from a highway-env style dict; an unknown key raises a ``ValueError``.

        ``vehicle`` may be a dict, a :class:`VehicleParams` or a preset name; ``scene`` a
        dict or a :class:`SceneConfig`; ``lidar`` stays a dict. A ``case_file`` without a
        ``kind`` means kind 'tpcap', whose vehicle defaults to ``TPCAP_CAR``.
        """
        if values is None:
            return cls()
        if isinstance(values, EnvConfig):
            return values
        if not isinstance(values, dict):
            raise ValueError(f"config must be a dict, got {type(values).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(str(k) for k in values if k not in known)
        if unknown:
            raise ValueError(f"unknown config key(s) {unknown}; known keys: {sorted(known)}")
        kwargs = dict(values)
        if kwargs.get("case_file") is not None and "kind" not in kwargs:
            kwargs["kind"] = "tpcap"
        if kwargs.get("kind") == "tpcap" and "vehicle" not in kwargs:
            kwargs["vehicle"] = TPCAP_CAR
        if "vehicle" in kwargs:
            vehicle = kwargs["vehicle"]
            if isinstance(vehicle, str):
                if vehicle not in VEHICLE_PRESETS:
                    raise ValueError(
                        f"config.vehicle preset must be one of {sorted(VEHICLE_PRESETS)}, "
                        f"got {vehicle!r}"
                    )
                vehicle = VEHICLE_PRESETS[vehicle]
            elif isinstance(vehicle, dict):
                vehicle = VehicleParams.from_dict(vehicle)
            kwargs["vehicle"] = vehicle
        if "scene" in kwargs and isinstance(kwargs["scene"], dict):
            scene = kwargs["scene"]
            known_scene = {f.name for f in fields(SceneConfig)}
            bad = sorted(str(k) for k in scene if k not in known_scene)
            if bad:
                raise ValueError(
                    f"unknown config.scene key(s) {bad}; known keys: {sorted(known_scene)}"
                )
            kwargs["scene"] = SceneConfig(**scene)
        if "lidar" in kwargs:
            lidar = kwargs["lidar"]
            if is_dataclass(lidar) and not isinstance(lidar, type):
                lidar = {f.name: getattr(lidar, f.name) for f in fields(lidar)}
            kwargs["lidar"] = dict(lidar) if isinstance(lidar, dict) else lidar
        return cls(**kwargs)
