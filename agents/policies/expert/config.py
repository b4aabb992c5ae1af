"""The expert's tuning: one frozen dataclass, validated on construction."""

from __future__ import annotations

from dataclasses import dataclass

from autopark_env.config_utils import check_choice, check_count, check_range, dataclass_from_dict

__all__ = ["ExpertConfig", "PLANNERS"]

PLANNERS = ("improved_rrt", "hybrid_astar")
"""The parking planners the expert can run."""

_POSITIVE = (
    "plan_half_length",
    "one_move_time_s",
    "cusp_clearance",
    "default_aisle",
    "lookahead_min",
    "search_speed",
    "confirm_distance",
    "end_of_row",
    "planner_time_s",
    "map_planner_time_s",
    "nudge_distance",
    "max_deviation",
    "final_position",
    "final_heading_deg",
    "kerb_depth",
    "max_search_time_s",
    "map_curvature_window",
    "map_approach_speed",
    "map_cusp_position",
    "map_cusp_heading_deg",
    "map_settle_s",
    "guard_standoff",
    "guard_deceleration",
    "replan_blocked_s",
)
_CLEARANCES = (
    "search_gap",
    "safety",
    "slot_tolerance",
    "start_lateral_extra",
    "start_lateral_window",
    "obstacle_inflation",
    "planner_margin",
    "guard_margin",
    "guard_explained",
)
_COUNTS = ("detect_every", "confirmations", "plan_attempts", "corrections", "redraws")


@dataclass(frozen=True)
class ExpertConfig:
    """Tuning of :class:`agents.policies.expert.ExpertAgent` (SI units)."""

    search_speed: float = 1.2
    """Speed along the aisle while looking for a slot [m/s]."""
    search_gap: float = 0.8
    """Least lateral gap between the car's right flank and the parked row while searching [m]."""
    detect_every: int = 3
    """Steps between two slot detections on the map while searching."""
    confirmations: int = 3
    """Consecutive agreeing measurements of a slot before it is taken."""
    confirm_distance: float = 0.1
    """Two measurements of a slot whose goals lie within this distance [m] agree."""
    end_of_row: float = 5.0
    """Stop searching when the front bumper is this far past the last object of the row [m]."""
    safety: float = 0.2
    """Safety distance l_s of the slot geometry (paper eq 1-18) [m]."""
    slot_tolerance: float = 0.1
    """A slot measured up to this much shorter than the one-manoeuvre minimum (eq 3, eq 6,
    or eq 8 for the aisle measured) is still taken, and parked in several moves where one
    does not fit: the measurement's error [m]. Shorter slots are too small."""
    start_lateral_extra: float = 0.3
    """Extra lateral offset of the start point away from the row, over the paper's [m]
    (the paper's E leaves only l_s to the parked cars beside it)."""
    start_lateral_window: float = 0.6
    """The start point may lie up to this much further out [m], where the car already is."""
    obstacle_inflation: float = 0.05
    """Growth of every detected rectangle on each side before planning [m]."""
    plan_half_length: float = 12.0
    """The planners' area reaches this far along the row either side of the slot [m]."""
    default_aisle: float = 8.0
    """Aisle width assumed where nothing is seen across it [m]."""
    planner_margin: float = 0.05
    """Clearance the planners keep around the car's body, on top of the inflation [m]."""
    map_clearances: tuple[float, ...] = (0.1, 0.05)
    """On a known map (a TPCAP case, :mod:`.known_map`): the clearances [m] the planner
    keeps around the car's body, tried in turn until one gives a path."""
    map_shuffle: tuple[float, float] | None = (0.02, 0.02)
    """On a known map where no clearance of ``map_clearances`` gives a path: the clearance
    and the stop slack [m] of :class:`planners.shuffle.ShufflePlanner` (moves driven to
    contact, fewest gear shifts, for a slot too tight to keep a clearance all round); None:
    the car stands instead."""
    map_steer_reserve: float = 0.05
    """On a known map: the share of the steering range the plans leave for the tracker's
    feedback (the planner's car turns no tighter than ``(1 - reserve) * max_steer``)."""
    map_planner_time_s: float = 5.0
    """On a known map: time cap of one planner call [s] (the car stands while it plans)."""
    map_settle_s: float = 1.0
    """On a known map: stand this long before the first plan [s], so that the pose filter
    averages that many fixes (10 at 10 Hz: a third of the localisation noise)."""
    map_cusp_position: float = 0.05
    """On a known map: a stop at a cusp further than this from the plan's cusp [m] ..."""
    map_cusp_heading_deg: float = 1.0
    """... or with a heading further off than this [deg] plans again from there."""
    map_curvature_window: float = 0.3
    """On a known map: the tracker's curvature and steering-rate windows [m] (elsewhere the
    tracker's default, 1 m). A planner path that flips from full lock to full lock, as
    Hybrid A*'s Reeds-Shepp shots do, averaged over 1 m is a path 5 deg off in heading
    halfway through the flip: a body corner 0.3 m off, more than a case's gaps allow."""
    map_approach_speed: float = 0.1
    """On a known map: the tracker's least speed while moving [m/s] (``approach_speed``
    elsewhere), so that its steering-rate limit can slow the car through a flip of the
    wheels; above the env's 0.05 m/s of standing still."""
    kerb_depth: float = 0.5
    """Depth of the kerb obstacle behind its face line [m]."""
    planner_time_s: float = 3.0
    """Time cap of one planner call [s]."""
    one_move_time_s: float = 0.5
    """Time cap of the first, forward-only drive-out draw of the improved RRT [s]."""
    plan_attempts: int = 4
    """Planner calls for one parking manoeuvre before giving up."""
    nudge_distance: float = 0.8
    """How far the car moves before planning again when no path was found [m]."""
    max_deviation: float = 0.35
    """Further than this from the path [m], the car stops and plans again."""
    final_position: float = 0.10
    """Parked further than this from its goal estimate [m], the car corrects."""
    final_heading_deg: float = 2.0
    """Parked with a heading error above this [deg], the car corrects."""
    corrections: int = 2
    """Correction manoeuvres allowed after the first parking."""
    pose_gain: float = 0.15
    """Weight of one localisation fix against odometry in :class:`PoseFilter` (with noise)."""
    max_search_time_s: float = 80.0
    """Give up searching after this much simulated time [s]."""
    min_last_move: float = 0.4
    """A plan whose last move (after its last cusp) is shorter than this [m] is drawn
    again (improved RRT), up to ``redraws`` times."""
    cusp_clearance: float = 0.3
    """A plan that stops to change gear closer than this to the goal [m] (and within 5 deg)
    is drawn again: the env would take that stop for parked."""
    redraws: int = 4
    """Extra planner draws for a failed plan or one with a too short last move."""
    tracking_method: str = "rear_wheel_feedback"
    """Steering law of the path tracker (see :mod:`controllers.tracking`)."""
    lookahead_min: float = 0.9
    """Pure pursuit: look-ahead distance at standstill [m]."""
    approach_speed: float = 0.2
    """Crawl speed of the tracker toward a cusp or the end of the path [m/s]."""
    stop_delay_s: float = 0.12
    """Latency from the decision to stop to full braking, for the tracker's stopping
    distance [s] (half a control period plus the pedal lag's effective delay)."""
    stop_deceleration: float = 2.5
    """Deceleration of the full brake in the tracker's stopping distance [m/s^2]."""

    guard_margin: float = 0.15
    """The footprint swept along the way ahead grows by this much on each side when looking
    for obstacles in it (:mod:`.guard`) [m]."""
    guard_standoff: float = 1.0
    """The car stops this far (along its way) before an obstacle in it [m]."""
    guard_deceleration: float = 1.0
    """The desired speed is at most ``sqrt(2 * this * (free distance - standoff))``
    [m/s^2]."""
    guard_band: tuple[float, float] = (0.3, 1.9)
    """Heights above the ground of the returns that can stand in the way [m]."""
    guard_explained: float = 0.3
    """While parking, a return this close to the map's obstacles is one the plan went clear
    of, not in the way [m]."""
    replan_blocked_s: float = 5.0
    """Following a path, blocked this long by an obstacle: plan again from there [s]."""

    def __post_init__(self) -> None:
        lo, hi = (
            check_range(f"ExpertConfig.guard_band[{i}]", v, 0.0, 5.0)
            for i, v in enumerate(self.guard_band)
        )
        if not lo < hi:
            raise ValueError(
                f"ExpertConfig.guard_band must be (low, high) with low < high, got {self.guard_band}"
            )
        object.__setattr__(self, "guard_band", (lo, hi))
        for name in _POSITIVE:
            check_range(f"ExpertConfig.{name}", getattr(self, name), 0.0, low_inclusive=False)
        for name in _CLEARANCES:
            check_range(f"ExpertConfig.{name}", getattr(self, name), 0.0, 5.0)
        check_choice(
            "ExpertConfig.tracking_method",
            self.tracking_method,
            ("pure_pursuit", "rear_wheel_feedback"),
        )
        check_range("ExpertConfig.pose_gain", self.pose_gain, 0.0, 1.0, low_inclusive=False)
        check_range("ExpertConfig.map_steer_reserve", self.map_steer_reserve, 0.0, 0.5)
        try:
            clearances = tuple(self.map_clearances)
        except TypeError:
            raise ValueError(
                f"ExpertConfig.map_clearances must be a sequence of numbers, got "
                f"{self.map_clearances!r}"
            ) from None
        if not clearances:
            raise ValueError("ExpertConfig.map_clearances must hold at least one clearance")
        for i, value in enumerate(clearances):
            check_range(f"ExpertConfig.map_clearances[{i}]", value, 0.0, 5.0)
        object.__setattr__(self, "map_clearances", tuple(float(v) for v in clearances))
        if self.map_shuffle is not None:
            try:
                shuffle = tuple(float(v) for v in self.map_shuffle)
            except (TypeError, ValueError):
                shuffle = ()
            if len(shuffle) != 2:
                raise ValueError(
                    "ExpertConfig.map_shuffle must be None or (clearance, stop slack) in m, "
                    f"got {self.map_shuffle!r}"
                )
            check_range("ExpertConfig.map_shuffle[0]", shuffle[0], 0.0, 0.5)
            check_range("ExpertConfig.map_shuffle[1]", shuffle[1], 0.0, 0.5)
            object.__setattr__(self, "map_shuffle", shuffle)
        for name in _COUNTS:
            least = 0 if name == "corrections" else 1
            check_count(f"ExpertConfig.{name}", getattr(self, name), least)

    @classmethod
    def from_dict(cls, values: dict | ExpertConfig | None) -> ExpertConfig:
        """``cls(**values)``; an unknown key is a ``ValueError`` naming it."""
        return dataclass_from_dict(cls, values, "ExpertConfig")
