"""The parking Gymnasium environment (entry point ``autopark_env.env:ParkingEnv``)."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import fields, replace
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from autopark_env.collision import CONTACT_BOUNDS, CONTACT_OBSTACLE, CollisionChecker
from autopark_env.config import EnvConfig
from autopark_env.config_utils import key_names
from autopark_env.dynamics import ACCEL_MAX, BRAKE_MAX
from autopark_env.ego_vehicle import EgoVehicle
from autopark_env.geometry import as_pose
from autopark_env.movers import MoverSim
from autopark_env.observation import ObservationLayout
from autopark_env.reward import RewardSpec, reward_batch, reward_one, slot_in_goal_frame
from autopark_env.scenarios import KINDS as SCENE_KINDS
from autopark_env.scenarios import START_MODES as SCENE_STARTS
from autopark_env.scenarios import check_vehicle_fits, generate_scene, slot_goal_pose
from autopark_env.scene import Scene, Slot

__all__ = ["ParkingEnv", "MAX_START_DRAWS"]

_TWO_PI = 2.0 * math.pi
_RESET_OPTIONS = ("kind", "start")
MAX_START_DRAWS = 100
"""``reset`` draws at most this many scenes for a start pose that is collision-free."""
_START_KEYS = {
    "near": "scene.near_yaw_offset_deg, scene.near_lateral_offset and scene.{kind}_aisle_width",
    "search": "scene.{kind}_aisle_width",
}
"""The scene keys that place each start mode's pose, named when no start is free."""
_ACTION_KINDS = "iuf"
"""numpy dtype kinds an action may have: signed and unsigned integers, floats."""


RECONFIGURABLE = (
    "success_position_m",
    "success_heading_deg",
    "success_speed_mps",
    "slot_tolerance_m",
    "scene",
)
"""Config keys :meth:`ParkingEnv.reconfigure` may change between episodes."""


def _reward_spec(cfg: EnvConfig) -> RewardSpec:
    vp = cfg.vehicle
    return RewardSpec(
        weights=tuple(float(w) for w in cfg.reward_weights),
        p=float(cfg.reward_p),
        scale=float(cfg.position_scale_m),
        position_m=float(cfg.success_position_m),
        heading_rad=float(cfg.success_heading_rad),
        speed_mps=float(cfg.success_speed_mps),
        collision_penalty=float(cfg.collision_penalty),
        success_reward=float(cfg.success_reward),
        rear=float(vp.rear_overhang),
        front=float(vp.length - vp.rear_overhang),
        half_width=float(vp.width / 2.0),
    )


class ParkingEnv(gym.Env):
    """Park a car in a parallel or perpendicular slot of a seeded parking lot.

    The world is a street-side (parallel) or a car park (perpendicular) lot drawn by
    :func:`autopark_env.scenarios.generate_scene`: a kerb, a row of parked cars of varied
    sizes with one free slot, an aisle, a wall or cars opposite, trees and poles. The ego car
    is highway-env's kinematic bicycle with the real wheelbase and the rear axle as reference
    (:class:`~autopark_env.ego_vehicle.EgoVehicle`), a rate-limited, lagged steering
    actuator and a longitudinal plant. Poses are rear-axle poses ``(x, y, yaw)`` in the world
    frame (x along the aisle, y to the left, the kerb face at ``y = 0``).

    ``autopark/TPCAP-v0`` (kind ``'tpcap'``, ``config={"case_file": PATH}``) is a TPCAP
    2022 case instead (:mod:`autopark_env.tpcap_case`): its start and goal poses, its
    obstacle polygons (convex or not, colliding as their exact outlines), its bounds (the
    box around start, goal and obstacles grown by 15 m), in the case's frame shifted to
    the goal for the cases near 1e9 m (``env.unwrapped.case.origin``), and the competition's
    car (``TPCAP_CAR``) unless ``vehicle`` says otherwise. The same every episode; the seed
    draws the noise. A case gives outlines without heights: the LiDAR sees each obstacle
    as an upright prism over its outline, from the ground to 1.5 m (a parked car's roof;
    :class:`~autopark_env.scene.PolygonObstacle`), on bare asphalt (a case has no
    markings, kerbs or trees).

    ## Action Space

    ``action_mode="acceleration"`` (default): ``Box(-1, 1, (2,), float32)``

    | index | action                                                   | unit |
    |-------|----------------------------------------------------------|------|
    | 0     | acceleration: a >= 0 drives along the motion (or from rest) with ``a * max_acceleration``; a < 0 against the motion brakes with ``a * max_deceleration``; from rest or in reverse, a < 0 accelerates backwards with ``a * max_acceleration`` | 1 |
    | 1     | steering target as a fraction of ``max_steer`` (+ left)  | 1    |

    Precisely: the commanded acceleration is ``a * max_deceleration`` when ``a`` and the
    speed at the decision have opposite signs (braking), else ``a * max_acceleration``. Speed passes through
    zero (forward to reverse) and is clipped to ``[-max_reverse_speed, max_speed]``.

    ``action_mode="pedals"``: ``Box([0, 0, -1, -1], [220, 70, 1, 1], float32)`` =
    accelerator 0-220, brake 0-70 (the paper's scales; pedal map, creep and resistance in
    :mod:`autopark_env.dynamics`), gear (>= 0 drive, < 0 reverse; changes only at
    standstill), steering target fraction.

    Out-of-range values are clipped; a NaN or infinite value, or an action that is not real
    numbers (complex, strings, bools, objects), raises ``ValueError``. The steering follows
    its target through the rate limit ``max_steer_rate`` and the lag ``steering_lag_s``; the
    longitudinal response through the lag ``pedal_lag_s``.

    ## Observation Space

    ``Dict`` (layout in :mod:`autopark_env.observation`, decoded by
    :class:`~autopark_env.observation.ObservationLayout`), s = ``position_scale_m``:

    | key             | shape            | content                                          | bounds   |
    |-----------------|------------------|--------------------------------------------------|----------|
    | observation     | (12 [+6] + 7 K,) | ego: x/s, y/s, cos, sin yaw (observed), speed / max_speed, steer / max_steer, gear, acceleration / max_deceleration, goal in the ego frame (dx/s, dy/s, cos, sin); [latest sensor pose: x/s, y/s, z/s, cos, sin, valid]; K nearest obstacle rectangles in the ego frame (dx/s, dy/s, cos, sin dyaw, length/s, width/s, valid), zero-padded | lengths +-B, unit vectors +-1, speed +-V, acceleration +-A, steer and gear +-10 |
    | achieved_goal   | (4,)             | observed rear-axle pose [x/s, y/s, cos yaw, sin yaw], world frame | +-B |
    | desired_goal    | (4,)             | goal rear-axle pose, same encoding (``goal_source``: the scene's or the perceived goal; before the first detection the placeholder [x/s, y/s, 0, 0] of the observed pose) | +-B |
    | goal_detected   | (1,)             | only with ``goal_source="perception"``: 1.0 once a slot has been detected, else 0.0 (HER does not relabel it) | [0, 1] |
    | lidar           | (max_points, 5)  | only with ``expose_scan="observation"``: latest scan, sensor frame [x, y, z, intensity] [m] and each return's height class (``autopark_env.perception.classes``: ground, marking, kerb, obstacle, above; >= 1), zero rows = no return | +-inf |

    The bounds follow the config, so every observation lies in ``observation_space``:
    B = max(1e3, 1e4 m / s), every length being clipped to +-1e4 m before scaling (reached
    only by absurd cars: a scene spans a few hundred metres); V = max(10, max_reverse_speed
    / max_speed); A = max(10, the largest acceleration the action mode's powertrain reaches
    (:func:`autopark_env.dynamics.max_abs_acceleration`) / max_deceleration). With the
    default car and s = 10 they are 1e3, 10 and 10.

    The goal (``goal_source``). ``"scene"`` (the default with ground-truth perception): the
    true goal, the body centred in the scene's slot, from the reset on; with LiDAR
    perception it is privileged, the agent is told where the slot is before the LiDAR has
    seen it. ``"perception"`` (the default with ``perception="lidar"``, refused without
    it): the goal of the slot the pipeline detects (``info["detected_slot"]``: the latest
    scan's), fused over the scans so far
    (:class:`~autopark_env.perception.slot_fusion.SlotFusion`: per edge, the median of
    the measurements, the back's low quantile, a perpendicular bay as deep as its painted
    lines) and placed in it by the scene's own rule
    (:func:`~autopark_env.scenarios.slot_goal_pose`; a perpendicular slot's goal faces
    out of it, to the left of the row direction, as the scene's does). Only detections of
    the first one's kind and row direction (within 30 deg) are taken (but an angled bay,
    which the pipeline reads only against the kerb's direction, replaces a slot of another
    kind; the env passes the pipeline the median kerb direction of the scans so far, as
    an angled row hides its kerb once the car is beside it), and none once the
    car's heading has left the row direction by more than 10 deg (it has begun its
    manoeuvre; from inside the slot, the pipeline, which reads the row relative to the
    car's heading, misreads the neighbours). The detections are carried into the world
    through the reported (noisy) sensor pose, as the car itself would place them, so the
    goal agrees with the observed pose. Before the first
    detection ``desired_goal`` is a placeholder no pose produces (heading components 0)
    and the ego-frame goal entries are zeros; ``goal_detected`` says which. ``"none"``
    (the default with ``perception="scan"``): the placeholder at every step, for an agent
    that finds the slot in the scans itself.

    With ``perception="ground_truth"`` the rectangles are the true obstacles (cars, kerb,
    walls, trunks and poles as squares; a TPCAP polygon as its minimum-area bounding
    rectangle, which for a non-convex one covers its hollows too), plus
    ``rectangle_noise_m``, and the movers where they are now; with ``"lidar"`` those found by
    :func:`autopark_env.perception.perceive` in the latest scan, held between scans: one
    per cluster of returns within its region of interest (8 m behind, 16 m ahead, 10 m to
    the right and 8 m to the left of the sensor), so on a TPCAP case a polygon shows as
    the rectangles of the faces in view, and a large or non-convex one as several. With
    ``"scan"`` the env runs no pipeline at all: the rectangle rows are zero, and the agent
    reads the scans (``expose_scan``) with their height classes; the expert perceives that
    way, mapping the scans itself, so that no scan is processed twice.

    ## Rewards

    ``compute_reward(achieved_goal, desired_goal, info)`` (vectorised; info a dict or a
    sequence of dicts, as SB3's HER passes) is highway-env parking's weighted p-norm
    ``-(w . |achieved - desired|) ** p`` (``reward_weights``, ``reward_p``), minus
    ``collision_penalty`` if ``info["collision"]`` or ``info["out_of_bounds"]``, plus
    ``success_reward`` when the achieved goal is parked at the desired one: within
    ``success_position_m`` and ``success_heading_deg`` of it, the footprint inside the slot
    carried to the desired goal (``info["slot_in_goal_frame"]``, six numbers, seven for an
    angled bay's parallelogram, whose shear is the seventh; no slot test in a TPCAP
    case), standing (``|info["speed"]| <= success_speed_mps``), not crashed. The step reward
    equals ``compute_reward(obs["achieved_goal"], obs["desired_goal"], info)``.

    It is HER-correct (:mod:`autopark_env.reward`): every goal-dependent term is computed
    from the two goal vectors, so a relabelled goal the car reached earns the bonus and an
    original success relabelled with a missed goal does not; only the goal-independent
    flags (crash, speed) come from the stored ``info``. At the episode's own goal the bonus
    is ``is_success`` judged on the observed pose (the achieved goal): without localisation
    noise the two agree, with it the reward follows what the agent observes while
    ``is_success``, the termination and the evaluation use the true pose. Likewise with
    ``goal_source="perception"``: the reward and HER work on the perceived goal (its
    footprint test on the fused slot, ``info["slot_in_goal_frame"]``), ``is_success``
    on the true goal and slot. A placeholder goal (no slot detected yet) earns the constant
    ``RewardSpec.placeholder_reward`` (-2.28 with the defaults; minus the collision
    penalty on a crash) and never the bonus: the first detected goal pays more, so staying
    blind does not pay (:mod:`autopark_env.reward`).

    ## Starting State

    ``start="near"``: at rest near the nominal start point of the slot's manoeuvre, with
    random offsets (``scene.near_*``). ``start="search"``: at rest behind the row of
    parked cars, heading along the aisle, as in the paper (the car must find the slot).
    Steering centred, drive gear. The start lies in the aisle, 0.2 m
    (``scenarios.START_CLEARANCE``) clear of the row and of the far side: where the drawn
    offsets would put the car into either, its heading is turned toward the aisle's
    direction as far as the footprint needs to fit across the aisle, and its lateral
    position moved inside; the scene's bounds reach past the start footprint. A config
    whose car is not 0.4 m narrower than every aisle it can draw is rejected when built.
    Should a start still touch an obstacle or leave the bounds, the whole scene is drawn
    again from the same generator, at most ``MAX_START_DRAWS`` (100) times, after which
    ``reset`` raises a ``ValueError`` naming the scene keys. A free first draw is kept as
    drawn (one scene per episode). A TPCAP case starts at its start pose, at rest; a
    start that touches an obstacle or leaves the bounds raises ``ValueError`` when the env
    is made. Everything is drawn from ``self.np_random``:
    ``reset(seed=s)`` fixes the whole episode (scene, start, noise, scans); ``options``
    (a dict, or None) may set ``kind`` and ``start`` for one episode (neither, for a TPCAP
    case).

    ## Episode End

    Terminated on success (``|speed| <= success_speed_mps``, the footprint inside the slot
    polygon (an angled bay's parallelogram, ``scene={"family": "angled"}``) within ``slot_tolerance_m``, rear-axle distance to the goal
    ``<= success_position_m`` (0.20 m) and heading error ``<= success_heading_deg``
    (3 deg): far stricter than highway-env parking's, which accepts about 1.4 m and 34 deg;
    a TPCAP case has no slot, so there the footprint test is left out),
    on a collision (footprint touches an obstacle, checked every simulation step), on a
    contact with a moving obstacle (``info["moving_contact"]``, not a collision; a crash in
    the reward) or on leaving ``scene.bounds``. Truncated by the registry's ``max_episode_steps`` (1000 = 100 s
    at 10 Hz); an env built without ``gym.make`` never truncates.

    ## Arguments

    ``gym.make(id, config={...}, render_mode=None)``; ``config`` is a highway-env style
    dict (or an :class:`~autopark_env.config.EnvConfig`); unknown keys and out-of-range
    values raise ``ValueError``. An explicit ``config["kind"]`` (or an ``EnvConfig``'s kind)
    wins over the id's kind.

    | key | default | meaning |
    |-----|---------|---------|
    | kind | id's | 'parallel', 'perpendicular', 'random' (drawn per episode), 'tpcap' |
    | case_file | None | path of a TPCAP case CSV: required by kind 'tpcap' (a ``case_file`` alone means that kind), refused by the others; a missing or malformed file raises ``ValueError`` |
    | start | 'near' | 'near' or 'search' (not read by kind 'tpcap') |
    | perception | 'ground_truth' | 'ground_truth', 'lidar' (kind 'tpcap' too: its polygons as 1.5 m prisms) or 'scan' (the scans only, ``expose_scan`` not 'none': no pipeline, no rectangles) |
    | goal_source | None | 'scene' (the true goal; privileged with LiDAR), 'perception' (the goal of the detected slot; needs 'lidar'; not kind 'tpcap') or 'none' (the placeholder throughout); None: 'perception' with 'lidar', 'none' with 'scan' (but kind 'tpcap': 'scene'), else 'scene' |
    | action_mode | 'acceleration' | 'acceleration' or 'pedals' |
    | vehicle | DEFAULT_CAR | dict of VehicleParams fields, or 'default' / 'tpcap' |
    | scene | SceneConfig() | dict of SceneConfig fields |
    | lidar | {} | dict of LidarConfig fields (checked when given, used only with a LiDAR; with LiDAR perception, ``mount_height`` above its 0.2 m ground margin) |
    | policy_frequency | 10 | agent steps per second [Hz] |
    | simulation_frequency | 20 | integration / collision steps per second [Hz], a multiple of the above |
    | steering_lag_s | 0.1 | steering lag [s] |
    | pedal_lag_s | 0.2 | longitudinal lag [s] |
    | localization_noise_m / _deg | 0 / 0 | std of the observed pose error [m] / [deg] |
    | rectangle_noise_m | 0 | std of ground-truth rectangle noise [m] |
    | observation_rectangles | 12 | K nearest rectangles |
    | expose_scan | 'none' | 'none', 'info' (info['lidar_points'], info['lidar_pose']), 'observation' |
    | lidar_rate_hz | 10 | scans per second (at decision times) [Hz] |
    | position_scale_m | 10 | s, the length scale of the observation, in [0.001, 1000] [m] |
    | success_position_m, success_heading_deg, success_speed_mps | 0.20, 3.0, 0.05 | success tolerances |
    | slot_tolerance_m | 0.02 | footprint may leave the slot by this much [m] |
    | reward_weights | (1, 1, 0.3, 0.3) | weights of the goal components |
    | reward_p | 0.5 | p of the p-norm |
    | collision_penalty, success_reward | 5, 5 | terminal penalty and bonus |
    | screen_width, screen_height | 900, 500 | rendered size [px] |
    | trail_length | 400 | past positions drawn |

    ``info``: ``is_success``, ``collision`` (static obstacles), ``moving_contact`` (the
    footprint touched a mover), ``out_of_bounds``, ``slot``
    (``Slot.as_dict()``, the true slot; for a TPCAP case, kind 'tpcap', the car's footprint
    at the goal), ``goal`` (rear-axle pose), ``position_error_m``,
    ``heading_error_deg``, ``speed``, ``kind``, ``rear_axle_pose`` (true), ``time`` [s],
    ``detected_slot`` (``Slot.as_dict()`` or None; None unless ``perception="lidar"``),
    ``perceived_goal`` (the rear-axle goal of the fused slot, as above, or None before the
    first detection; None unless ``perception="lidar"``; the observation's goal with
    ``goal_source="perception"``), ``slot_in_goal_frame`` (the reward's slot, above),
    and with ``expose_scan="info"``: ``lidar_points`` (n, 5) ``[x, y, z, intensity, class]``
    and ``lidar_pose`` (x, y, z, yaw).

    Moving obstacles (``scene.movers``, the ``moving`` family; :mod:`autopark_env.movers`):
    a pedestrian crossing the aisle and a car driving along it, drawn with the scene and
    moved every simulation step (``env.unwrapped.movers``); the LiDAR sees them where they
    are at scan time, the renderer draws them.

    ## Version History

    - v0: initial version; ``goal_source`` added (with LiDAR perception the observation's
      goal now defaults to the perceived one; ``goal_source="scene"`` gives the old one).
      The perceived goal is fused over the scans (it was the latest scan's slot's).

    ## Example

    >>> import gymnasium as gym, autopark_env
    >>> env = gym.make("autopark/ParallelParking-v0", config={"start": "near"})
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> info["is_success"], info["slot"]["kind"]
    (False, 'parallel')
    >>> env = gym.make("autopark/TPCAP-v0", config={"case_file": "Case1.csv"})  # doctest: +SKIP
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self,
        config: dict | EnvConfig | None = None,
        render_mode: str | None = None,
        kind: str | None = None,
    ) -> None:
        explicit_kind = isinstance(config, EnvConfig) or (
            isinstance(config, dict) and "kind" in config
        )
        cfg = EnvConfig.from_dict(config)
        if kind is not None and not explicit_kind:
            cfg = cfg.with_(kind=kind)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.config = cfg
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": cfg.policy_frequency}
        self.lidar = None
        self._perception = None
        max_points = 0
        if cfg.uses_lidar:
            from autopark_env.lidar import HDL32E
            from autopark_env.perception import PerceptionConfig

            self.lidar = HDL32E(cfg.lidar_config())
            self._perception = PerceptionConfig()  # the pipeline's and the classes' settings
            lc = self.lidar.config
            max_points = lc.n_beams * lc.n_azimuth
        self.layout = ObservationLayout(cfg, max_points)
        self.observation_space = self.layout.observation_space()
        if cfg.action_mode == "acceleration":
            self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        else:
            self.action_space = spaces.Box(
                np.array([0.0, 0.0, -1.0, -1.0], dtype=np.float32),
                np.array([ACCEL_MAX, BRAKE_MAX, 1.0, 1.0], dtype=np.float32),
                dtype=np.float32,
            )
        self._action_size = 2 if cfg.action_mode == "acceleration" else 4
        v = cfg.vehicle
        self._max_steer = v.max_steer
        self._max_acc = v.max_acceleration
        self._max_dec = v.max_deceleration
        self._substeps = cfg.substeps
        self._sim_dt = cfg.simulation_dt
        self._reward = _reward_spec(cfg)
        self._pending_config: EnvConfig | None = None
        self._noise_m = cfg.localization_noise_m
        self._noise_rad = math.radians(cfg.localization_noise_deg)
        self._scan_period = 1.0 / cfg.lidar_rate_hz
        self._goal_source = cfg.resolved_goal_source
        self._perceived_slot: Slot | None = None
        self._perceived_goal = None
        self._perceived_slot_in_goal = None
        self._slot_fusion = None
        self._kerb_directions: list[float] = []
        if cfg.perception == "lidar":
            from autopark_env.perception.slot_fusion import SlotFusion

            self._slot_fusion = SlotFusion()
        # Set by reset().
        self.scene: Scene | None = None
        self.vehicle: EgoVehicle | None = None
        self.collision_checker: CollisionChecker | None = None
        self.time = 0.0
        self.trail: deque = deque(maxlen=max(cfg.trail_length, 1))
        self.display_path: np.ndarray | None = None
        self._renderer = None
        self._collision = False
        self._moving_contact = False
        self._out_of_bounds = False
        self.movers: MoverSim | None = None
        """The episode's moving obstacles (None: the scene has none)."""
        self.case = None
        """The :class:`~autopark_env.tpcap_case.TpcapCase` of kind 'tpcap' (None otherwise)."""
        if cfg.kind == "tpcap":
            self._load_case()

    # Gymnasium API ----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self._pending_config is not None:
            self.config, self._pending_config = self._pending_config, None
            self._reward = _reward_spec(self.config)
        if self.case is not None:
            scene, self.collision_checker = self._case_scene(options)
        else:
            kind, start = self._episode_choices(options)
            if kind == "random":
                kind = SCENE_KINDS[int(self.np_random.integers(len(SCENE_KINDS)))]
            scene, self.collision_checker = self._draw_scene(kind, start)
        self.scene = scene
        return self._begin()

    def restart_from(self, pose) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start the current episode again, at rest, from the rear-axle ``pose`` (x, y, yaw).

        The scene (cars, slot, goal) stays the one ``reset`` drew and the random stream goes
        on; the clock, trail and perception start afresh, as at a reset. For start-state curricula: a
        trainer that knows a path into the slot starts the car along it (the env itself
        knows only its two start modes). Returns ``(observation, info)`` like ``reset``.
        Raises ``ValueError`` for a malformed pose or one whose footprint touches an
        obstacle or leaves the bounds (:meth:`pose_is_free`), ``RuntimeError`` before a reset.
        """
        if self.scene is None:
            raise RuntimeError("call reset() before restart_from()")
        x, y, yaw = (float(v) for v in as_pose(pose, "restart pose"))
        if not self.pose_is_free((x, y, yaw)):
            raise ValueError(
                f"restart pose ({x:.3f}, {y:.3f}, {yaw:.3f}) touches an obstacle or leaves "
                "the scene's bounds"
            )
        self.scene = replace(self.scene, start=(x, y, yaw))
        return self._begin()

    def pose_is_free(self, pose) -> bool:
        """Whether the ego footprint at rear-axle ``pose`` is clear of the scene's static
        obstacles and inside its bounds (the test ``step`` applies)."""
        if self.collision_checker is None:
            raise RuntimeError("call reset() before pose_is_free()")
        x, y, yaw = as_pose(pose)
        return self.collision_checker.check(x, y, yaw) == 0

    def _begin(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Put the ego car at rest at ``self.scene.start`` and start the episode's clock,
        trail and perception; the observation and info of the first step."""
        cfg = self.config
        scene = self.scene
        self.vehicle = EgoVehicle(
            cfg.vehicle, scene.start, 0.0, cfg.action_mode, cfg.steering_lag_s, cfg.pedal_lag_s
        )
        self._slot_info = scene.slot.as_dict()
        self._goal = tuple(scene.goal)
        slot = scene.slot
        self._slot_frame = (
            slot.x,
            slot.y,
            math.cos(slot.yaw),
            math.sin(slot.yaw),
            slot.length / 2.0 + cfg.slot_tolerance_m,
            slot.depth / 2.0 + cfg.slot_tolerance_m,
            slot.shear,
        )
        # The slot as the reward sees it: in the goal's frame, so that it moves with a
        # relabelled goal (:mod:`autopark_env.reward`). A TPCAP case has no slot.
        self._slot_in_goal = (
            None if self.case is not None else self._slot_in_frame_of(slot, self._goal)
        )
        self._static_rects = scene.obstacle_rectangles()
        self.movers = MoverSim(scene.movers) if scene.movers else None
        # 'scan': the agent perceives for itself, the observation holds no rectangles.
        self._set_rectangles(
            self._static_rects[:0] if cfg.perception == "scan" else self._static_rects
        )
        if self.movers is not None and cfg.perception == "ground_truth":
            self._set_rectangles(np.concatenate([self._static_rects, self.movers.rectangles()]))
        self.time = 0.0
        self._collision = False
        self._moving_contact = False
        self._out_of_bounds = False
        self.trail.clear()
        self.trail.append((self.vehicle.x, self.vehicle.y))
        self.display_path = None
        self._detected_slot = None
        # The slot fused over the scans, its goal (None until a slot is detected).
        if self._slot_fusion is not None:
            self._slot_fusion.reset()
        self._kerb_directions.clear()  # the row's direction from every scan that saw the kerb
        self._perceived_slot = None
        self._perceived_goal = None
        self._perceived_slot_in_goal = None
        self._points = None
        self._handed_points = None
        self._sensor_pose = None
        self._reported_sensor_pose = None
        self._next_scan = 0.0
        self._observed_pose = self._observe_pose()
        if self.lidar is not None:
            self._scan()
        obs = self._observation()
        info = self._info()
        if self.render_mode == "human":
            self.render()
        return obs, info

    def step(self, action):
        if self.vehicle is None:
            raise RuntimeError("call reset() before step()")
        self._apply_action(action)
        vehicle = self.vehicle
        checker = self.collision_checker
        dt = self._sim_dt
        movers = self.movers
        for _ in range(self._substeps):
            vehicle.step(dt)
            self.time += dt
            contact = checker.check(vehicle.x, vehicle.y, vehicle.yaw)
            if contact:
                self._collision = contact == CONTACT_OBSTACLE
                self._out_of_bounds = contact == CONTACT_BOUNDS
                break
            if movers is not None:
                footprint = checker.corners(vehicle.x, vehicle.y, vehicle.yaw)
                movers.step(dt, footprint, vehicle.speed)
                if movers.touches(footprint):
                    self._moving_contact = True
                    break
        if movers is not None and self.config.perception == "ground_truth":
            self._set_rectangles(np.concatenate([self._static_rects, movers.rectangles()]))
        self.trail.append((vehicle.x, vehicle.y))
        self._observed_pose = self._observe_pose()
        if self.lidar is not None and self.time >= self._next_scan - 1e-9:
            self._scan()
        obs = self._observation()
        info = self._info()
        reward = self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        terminated = (
            info["is_success"] or self._collision or self._out_of_bounds or self._moving_contact
        )
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, False, info

    def reconfigure(self, changes: Mapping[str, Any]) -> None:
        """Change the task from the next ``reset`` on: a training curriculum's tolerances and
        start ranges (:data:`RECONFIGURABLE`; ``scene`` as a dict of the
        :class:`~autopark_env.scenarios.SceneConfig` fields to change).

        Validated at once (``ValueError`` naming the key, as at construction); the
        observation and action spaces stay the same. Reached through a vector env with
        ``env_method("reconfigure", changes)``.
        """
        if not isinstance(changes, Mapping):
            raise ValueError(f"reconfigure takes a dict, got {type(changes).__name__}")
        bad = sorted(str(k) for k in changes if k not in RECONFIGURABLE)
        if bad:
            raise ValueError(
                f"reconfigure cannot change {bad}: only {list(RECONFIGURABLE)} (the others "
                "fix the spaces or the simulation; make a new env for them)"
            )
        values = dict(changes)
        base = self._pending_config or self.config
        if "scene" in values:
            if self.case is not None:
                raise ValueError("reconfigure: a TPCAP case has no scene ranges to change")
            scene = values["scene"]
            if isinstance(scene, Mapping):
                current = {f.name: getattr(base.scene, f.name) for f in fields(base.scene)}
                values["scene"] = {**current, **scene}
        merged = {f.name: getattr(base, f.name) for f in fields(base)}
        merged.update(values)
        new = EnvConfig.from_dict(merged)
        if ObservationLayout(new, self.layout.max_points).observation_space() != (
            self.observation_space
        ):
            raise ValueError(f"reconfigure {sorted(values)} would change the observation space")
        self._pending_config = new

    def compute_reward(self, achieved_goal, desired_goal, info) -> float | np.ndarray:
        """The reward of the class doc, from the goal vectors (:mod:`autopark_env.reward`).

        Parameters
        ----------
        achieved_goal, desired_goal : array, shape (4,) or (B, 4)
        info : dict, or a sequence / array of B dicts
        Returns a float for one transition, an array (B,) for a batch; the two agree bit
        for bit.
        """
        ag = np.asarray(achieved_goal, dtype=np.float64)
        dg = np.asarray(desired_goal, dtype=np.float64)
        if ag.shape != dg.shape or ag.shape[-1:] != (4,):
            raise ValueError(
                "achieved_goal and desired_goal must both have shape (4,) or (B, 4), got "
                f"{ag.shape} and {dg.shape}"
            )
        if ag.ndim == 1:
            if not isinstance(info, dict):
                raise ValueError(
                    f"info must be a dict for one transition, got {type(info).__name__}"
                )
            return reward_one(self._reward, ag.tolist(), dg.tolist(), info)
        batch = ag.shape[:-1]
        n = int(np.prod(batch))
        if isinstance(info, dict):
            infos = [info] * n
        else:
            infos = list(np.asarray(info, dtype=object).ravel())
        if len(infos) != n:
            raise ValueError(f"info must hold {n} dicts, got {len(infos)}")
        rewards = reward_batch(self._reward, ag.reshape(n, 4), dg.reshape(n, 4), infos)
        return rewards.reshape(batch)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array' or "
                "'human' to gym.make"
            )
            return None
        if self.scene is None:
            raise RuntimeError("call reset() before render()")
        from autopark_env.render import Renderer, Snapshot

        if self._renderer is None:
            self._renderer = Renderer(self.config, self.render_mode)
        lidar_perception = self.config.perception == "lidar"
        snapshot = Snapshot(
            scene=self.scene,
            vehicle=self.vehicle,
            time=self.time,
            info=self._info(),
            trail=self.trail,
            display_path=self.display_path,
            perceived_rectangles=self._rects if lidar_perception else None,
            movers=self.movers.shapes() if self.movers is not None else ((), ()),
            detected_slot=self._detected_slot if lidar_perception else None,
        )
        return self._renderer.render(snapshot)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # Agents' hooks ----------------------------------------------------------------------
    def set_display_path(self, poses) -> None:
        """Hand a planned path to draw: rear-axle poses, shape (N, 3) [m, m, rad], or None."""
        if poses is None:
            self.display_path = None
            return
        arr = np.array(poses, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
            raise ValueError(f"poses must have shape (N, 3), got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError("poses must be finite")
        self.display_path = arr

    @property
    def rear_axle_pose(self) -> tuple[float, float, float]:
        """True rear-axle pose (x, y, yaw) of the ego car."""
        return self.vehicle.rear_axle_pose

    # Internals --------------------------------------------------------------------------
    def _episode_choices(self, options) -> tuple[str, str]:
        """The episode's kind and start mode: the config's, or ``reset``'s options."""
        if options is None:
            options = {}
        if not isinstance(options, Mapping):
            raise ValueError(
                f"reset options must be a dict (keys {list(_RESET_OPTIONS)}) or None, "
                f"got {type(options).__name__}"
            )
        unknown = key_names(k for k in options if k not in _RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; known: {list(_RESET_OPTIONS)}")
        kind = options.get("kind", self.config.kind)
        if not isinstance(kind, str) or kind not in (*SCENE_KINDS, "random"):
            raise ValueError(
                f"options['kind'] must be one of {[*SCENE_KINDS, 'random']}, got {kind!r}"
            )
        start = options.get("start", self.config.start)
        if not isinstance(start, str) or start not in SCENE_STARTS:
            raise ValueError(f"options['start'] must be one of {list(SCENE_STARTS)}, got {start!r}")
        return kind, start

    def _load_case(self) -> None:
        """Kind 'tpcap': read the case once, build its scene and checker, check its start."""
        from autopark_env.tpcap_case import case_scene, read_case

        cfg = self.config
        self.case = read_case(cfg.case_file)
        scene = case_scene(self.case, cfg.vehicle)
        checker = CollisionChecker(scene, cfg.vehicle)
        contact = checker.check(*scene.start)
        if contact:
            what = "touches an obstacle" if contact == CONTACT_OBSTACLE else "leaves the bounds"
            raise ValueError(
                f"{cfg.case_file}: the case's start pose {scene.start} {what} for the car "
                f"({cfg.vehicle.length:g} m x {cfg.vehicle.width:g} m)"
            )
        self._tpcap = (scene, checker)

    def _case_scene(self, options) -> tuple[Scene, CollisionChecker]:
        """Kind 'tpcap': the case's scene (the same every episode); no reset option applies."""
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"reset options must be a dict or None, got {type(options).__name__}")
        if options:
            raise ValueError(
                f"reset option(s) {key_names(options)} do not apply to kind 'tpcap': the case "
                "fixes the start, the goal and the obstacles"
            )
        return self._tpcap

    def _draw_scene(self, kind: str, start: str) -> tuple[Scene, CollisionChecker]:
        """Draw scenes from ``self.np_random`` until the start pose is free; its checker too.

        The first draw is kept when its start neither touches an obstacle nor leaves the
        bounds; otherwise the whole scene is drawn again, at most ``MAX_START_DRAWS`` times.
        """
        cfg = self.config
        check_vehicle_fits(cfg.vehicle, cfg.scene, (kind,))
        for _ in range(MAX_START_DRAWS):
            scene = generate_scene(kind, self.np_random, cfg.vehicle, cfg.scene, start)
            checker = CollisionChecker(scene, cfg.vehicle)
            if not checker.check(*scene.start):
                return scene, checker
        keys = _START_KEYS[start].format(kind=kind)
        raise ValueError(
            f"no collision-free {start!r} start in {MAX_START_DRAWS} {kind} scenes: the car "
            f"({cfg.vehicle.length:g} m x {cfg.vehicle.width:g} m), turned by its start "
            f"heading, does not fit across the aisle; check {keys}"
        )

    def _apply_action(self, action) -> None:
        a = np.asarray(action)
        if a.dtype.kind not in _ACTION_KINDS:
            raise ValueError(
                f"action must hold real numbers (ints or floats), got dtype {a.dtype} "
                f"(action={action!r})"
            )
        a = a.astype(np.float64, copy=False)
        if a.shape != (self._action_size,):
            raise ValueError(
                f"action must have shape ({self._action_size},) for action_mode="
                f"{self.config.action_mode!r}, got shape {a.shape}"
            )
        values = a.tolist()
        for v in values:
            if not math.isfinite(v):
                raise ValueError(f"action must be finite, got action={values}")
        if self._action_size == 2:
            acc, steer = values
            acc = -1.0 if acc < -1.0 else (1.0 if acc > 1.0 else acc)
            steer = -1.0 if steer < -1.0 else (1.0 if steer > 1.0 else steer)
            speed = self.vehicle.speed
            # Braking (against the motion) uses the stronger brake limit.
            scale = self._max_dec if acc * speed < 0.0 else self._max_acc
            self.vehicle.act({"steering": steer * self._max_steer, "acceleration": acc * scale})
        else:
            acc, brake, gear, steer = values
            self.vehicle.act(
                {
                    "accelerator": min(max(acc, 0.0), ACCEL_MAX),
                    "brake": min(max(brake, 0.0), BRAKE_MAX),
                    "gear": 1 if gear >= 0.0 else -1,
                    "steering": min(max(steer, -1.0), 1.0) * self._max_steer,
                }
            )

    def _observe_pose(self) -> tuple[float, float, float]:
        x, y, yaw = self.vehicle.x, self.vehicle.y, self.vehicle.yaw
        if self._noise_m > 0.0 or self._noise_rad > 0.0:
            nx, ny, nyaw = self.np_random.normal(0.0, 1.0, 3)
            x += self._noise_m * nx
            y += self._noise_m * ny
            yaw = math.remainder(yaw + self._noise_rad * nyaw, _TWO_PI)
        return (x, y, yaw)

    def _set_rectangles(self, rects: np.ndarray) -> None:
        self._rects = np.asarray(rects, dtype=float).reshape(-1, 5)
        self._rect_cos = np.cos(self._rects[:, 2])
        self._rect_sin = np.sin(self._rects[:, 2])

    def _scan(self) -> None:
        """Take one LiDAR revolution; with LiDAR perception, refresh the rectangles."""
        true_pose = self.vehicle.rear_axle_pose
        sensor_pose = self.lidar.sensor_pose(true_pose)
        shapes = self.movers.shapes() if self.movers is not None else ((), ())
        points = self.lidar.scan(self.scene, sensor_pose, self.np_random, movers=shapes)
        self._sensor_pose = sensor_pose
        # What the car reports: the sensor pose through its own (noisy) localisation.
        self._reported_sensor_pose = self.lidar.sensor_pose(self._observed_pose)
        # Each return's height class is computed once per scan, by the pipeline when it
        # runs: the exposed scan carries it, and the expert's map reads it from there.
        # (Imported here: the perception modules load only for envs with a LiDAR.)
        from autopark_env.perception import classify_points, perceive
        from autopark_env.perception.classes import with_classes
        from autopark_env.perception.pipeline import median_direction

        config = self._perception
        if self.config.perception == "lidar":
            # An angled row hides its kerb once the car drives beside it: the direction
            # seen over the earlier scans still tells the pipeline the row is angled.
            known = median_direction(self._kerb_directions)
            result = perceive(points, sensor_pose, config, row_direction=known)
            if result.kerb_direction is not None:
                self._kerb_directions.append(result.kerb_direction)
            classes = result.classes
            self._set_rectangles(result.rectangles)
            self._detected_slot = None if result.slot is None else result.slot.as_dict()
            self._perceive_goal(result, points, classes)
        else:
            classes = classify_points(
                points,
                -sensor_pose[2],
                config.z_max,
                low_margin=min(config.kerb_low_margin, config.ground_margin),
                ground_margin=config.ground_margin,
                marking_intensity=config.marking_intensity,
            )
        # Only the exposed scan (info or observation) reads the points with their classes.
        self._points = with_classes(points, classes) if self.config.expose_scan != "none" else None
        period = self._scan_period
        self._next_scan += period
        if self._next_scan <= self.time + 1e-9:
            self._next_scan = self.time + period

    def _perceive_goal(self, result, points: np.ndarray, classes: np.ndarray) -> None:
        """Fuse this scan's detections into the perceived slot; its goal, the reward's slot.

        The pipeline ran on the true sensor pose; its detected slots and the
        scan's paint returns are carried into the world as the car localises itself, through
        the reported sensor pose (the observed pose's), so that the goal lies where the car
        would put it. Without ``localization_noise_m`` / ``_deg`` the two agree.
        :class:`~autopark_env.perception.slot_fusion.SlotFusion` takes them; the goal is the
        fused slot's, by the scene's rule (:func:`~autopark_env.scenarios.slot_goal_pose`).
        """
        from autopark_env.perception.classes import MARKING
        from autopark_env.perception.slot_fusion import carry_slot

        tx, ty, _, tyaw = self._sensor_pose
        rx, ry, _, ryaw = self._reported_sensor_pose
        true, reported = (tx, ty, tyaw), (rx, ry, ryaw)
        slots = [carry_slot(q, true, reported) for q in result.slots]
        paint = None
        if self._slot_fusion.reads_markings:
            idx = np.flatnonzero(classes == MARKING)
            px, py = points[idx, 0].astype(np.float64), points[idx, 1].astype(np.float64)
            c, s = math.cos(ryaw), math.sin(ryaw)
            paint = np.column_stack([rx + c * px - s * py, ry + s * px + c * py])
        fused = self._slot_fusion.update(slots, reported, paint)
        if fused is None or fused is self._perceived_slot:
            return
        goal = slot_goal_pose(fused, self.config.vehicle)
        self._perceived_slot = fused
        self._perceived_goal = goal
        self._perceived_slot_in_goal = self._slot_in_frame_of(fused, goal)

    def _slot_in_frame_of(self, slot: Slot, goal) -> tuple:
        """``slot``, grown by ``slot_tolerance_m``, in the frame of ``goal``: the reward's
        footprint test (:func:`~autopark_env.reward.slot_in_goal_frame`)."""
        tol = self.config.slot_tolerance_m
        return slot_in_goal_frame(
            (slot.x, slot.y, slot.yaw),
            slot.length / 2.0 + tol,
            slot.depth / 2.0 + tol,
            goal,
            slot.shear,
        )

    @property
    def observed_goal(self) -> tuple[float, float, float] | None:
        """The goal the observation and the reward use: the scene's, or with
        ``goal_source="perception"`` the perceived one (None before the first detection),
        or with ``goal_source="none"`` None."""
        if self._goal_source == "perception":
            return self._perceived_goal
        if self._goal_source == "none":
            return None
        return self._goal

    def _observation(self) -> dict[str, np.ndarray]:
        rects, rc, rs = self._rects, self._rect_cos, self._rect_sin
        sigma = self.config.rectangle_noise_m
        if sigma > 0.0 and len(rects) and self.config.perception == "ground_truth":
            rects = rects.copy()
            noise = self.np_random.normal(0.0, sigma, (len(rects), 4))
            rects[:, 0] += noise[:, 0]
            rects[:, 1] += noise[:, 1]
            rects[:, 3] = np.maximum(rects[:, 3] + noise[:, 2], 0.05)
            rects[:, 4] = np.maximum(rects[:, 4] + noise[:, 3], 0.05)
        v = self.vehicle
        return self.layout.build(
            self._observed_pose,
            (v.x, v.y, v.yaw),
            v.speed,
            v.steering.angle,
            v.gear,
            v.powertrain.acceleration,
            self.observed_goal,
            rects,
            rc,
            rs,
            self._reported_sensor_pose,
            self._points,
        )

    def _in_slot(self) -> bool:
        """Whether every footprint corner lies in the slot (within the tolerance): its
        rectangle, or an angled bay's parallelogram (``shear``, :attr:`Slot.shear`)."""
        sx, sy, sc, ss, hl, hw, shear = self._slot_frame
        for px, py in self.collision_checker.corners(*self.vehicle.rear_axle_pose).tolist():
            dx, dy = px - sx, py - sy
            across = sc * dy - ss * dx
            if abs(sc * dx + ss * dy - shear * across) > hl or abs(across) > hw:
                return False
        return True

    def _info(self) -> dict[str, Any]:
        cfg = self.config
        v = self.vehicle
        x, y, yaw = v.x, v.y, v.yaw
        gx, gy, gyaw = self._goal
        pos_err = math.hypot(x - gx, y - gy)
        head_err = abs(math.remainder(yaw - gyaw, _TWO_PI))
        # A TPCAP case has no slot, only its goal pose (its "slot" is the car's footprint
        # there, which a car within the tolerances necessarily pokes out of).
        success = (
            not self._collision
            and not self._out_of_bounds
            and not self._moving_contact
            and abs(v.speed) <= cfg.success_speed_mps
            and pos_err <= cfg.success_position_m
            and head_err <= cfg.success_heading_rad
            and (self.case is not None or self._in_slot())
        )
        info = {
            "is_success": bool(success),
            "collision": self._collision,
            "moving_contact": self._moving_contact,
            "out_of_bounds": self._out_of_bounds,
            "slot": dict(self._slot_info),
            "goal": self._goal,
            "position_error_m": pos_err,
            "heading_error_deg": math.degrees(head_err),
            "speed": v.speed,
            "slot_in_goal_frame": {
                "perception": self._perceived_slot_in_goal,
                "none": None,
            }.get(self._goal_source, self._slot_in_goal),
            "kind": self.scene.kind,
            "rear_axle_pose": (x, y, yaw),
            "time": self.time,
            "detected_slot": None if self._detected_slot is None else dict(self._detected_slot),
            "perceived_goal": self._perceived_goal,
        }
        if cfg.expose_scan == "info":
            info["lidar_points"] = self._unshared_points()
            info["lidar_pose"] = self._reported_sensor_pose
        return info

    def _unshared_points(self) -> np.ndarray | None:
        """The latest scan for ``info``: a copy when an earlier info already holds it.

        Between scans (``lidar_rate_hz`` below ``policy_frequency``) the same scan is
        reported again; Gymnasium's contract wants no object shared between two steps.
        """
        points = self._points
        if points is not None and points is self._handed_points:
            return points.copy()
        self._handed_points = points
        return points
