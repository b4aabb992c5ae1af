"""The paper's perception pipeline in one call: ROI -> height filter -> Euclidean
clustering -> joining of ring fragments -> projection to the ground -> one rectangle per
cluster -> slots.

Deviation from the paper, checked on the benchmark scenes: the clustering links points
by their distance on the ground (x, y), not in 3-D. The HDL-32E's lasers are 1.33 deg
apart, so the rings on a car's side are ``r * 0.023`` m apart vertically (0.3 m at 13 m,
0.44 m at the ROI's far corner): 3-D clustering with a tolerance small enough to keep
neighbouring perpendicular cars apart (gaps down to about 0.35 m) breaks distant cars
into one cluster per ring. Every obstacle here is upright, and the height filter has
already cut the slab between the ground and the sensor, so the ground projection loses
nothing that separates objects.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, fields

import numba
import numpy as np

from autopark_env.config_utils import check_choice, check_range, plain_number
from autopark_env.perception.boxes import (
    BOX_METHODS,
    l_shape_rectangles,
    min_area_rectangle,
)
from autopark_env.perception.classes import classify_points, select_in_roi
from autopark_env.perception.clustering import euclidean_clustering, merge_fragments
from autopark_env.perception.kerbs import kerb_pieces
from autopark_env.perception.roi import as_points
from autopark_env.perception.slots import detect_slots
from autopark_env.scene import Slot
from autopark_env.vehicle_params import DEFAULT_CAR

__all__ = [
    "PerceptionConfig",
    "PerceptionResult",
    "perceive",
    "kerb_direction",
    "median_direction",
]


KERB_DIRECTION_MIN_LENGTH = 3.0
"""Least length [m] of a kerb piece whose direction is taken for the row's
(:func:`kerb_direction`): the kerb beside the car before an angled row is seen in pieces
of 3.1-3.6 m on some scenes (angled seed 1 000 002), and the longer pieces between its
cars are rarer still."""
KERB_DIRECTION_MAX_OFF = math.radians(30.0)
"""A kerb direction, this scan's or an earlier one's (``perceive(row_direction=)``), is
taken for the row's only within this of the sensor's heading."""


def kerb_direction(kerbs: np.ndarray, sensor_pose) -> float | None:
    """The direction [rad] of the kerb on the right of ``sensor_pose``, pointing along the
    heading; None when none is seen. The longest piece at least
    :data:`KERB_DIRECTION_MIN_LENGTH` long and within :data:`KERB_DIRECTION_MAX_OFF` of the
    heading gives it; without one, the line through the centres of the pieces on the right
    (:func:`_kerb_line`). The row's direction, which tells an angled row
    (:func:`~autopark_env.perception.slots.row_posture`); the car's own heading cannot, as
    it turns."""
    kerbs = np.asarray(kerbs, dtype=float).reshape(-1, 5)
    x, y, yaw = (float(v) for v in sensor_pose[:3])
    c, s = math.cos(yaw), math.sin(yaw)
    lateral = -s * (kerbs[:, 0] - x) + c * (kerbs[:, 1] - y)
    off = np.abs(np.remainder(kerbs[:, 2] - yaw + math.pi / 2, math.pi) - math.pi / 2)
    right = (lateral < 0) & (off < KERB_DIRECTION_MAX_OFF)
    keep = right & (kerbs[:, 3] >= KERB_DIRECTION_MIN_LENGTH)
    if np.any(keep):
        direction = float(kerbs[np.flatnonzero(keep)[int(np.argmax(kerbs[keep, 3]))], 2])
    else:
        direction = _kerb_line(kerbs[right, :2])
        if (
            direction is None
            or abs(math.remainder(direction - yaw, math.pi)) > KERB_DIRECTION_MAX_OFF
        ):
            return None
    if math.cos(direction - yaw) < 0:
        direction += math.pi
    return math.remainder(direction, 2 * math.pi)


KERB_LINE_MIN_PIECES = 4
"""Least number of kerb pieces whose centres give the kerb's line (:func:`_kerb_line`)."""
KERB_LINE_MIN_SPAN = 6.0
"""Least span [m] of those centres along the line."""
KERB_LINE_MAX_RESIDUAL = 0.08
"""Largest distance [m] of any of those centres from the line."""


def _kerb_line(centres: np.ndarray) -> float | None:
    """The direction [rad] of the line through kerb pieces' centres (n, 2) [m] (principal
    axis), or None unless at least :data:`KERB_LINE_MIN_PIECES` of them span
    :data:`KERB_LINE_MIN_SPAN` and lie within :data:`KERB_LINE_MAX_RESIDUAL` of it.

    Beside an angled row the kerb is seen in short pieces, arcs of single rings, each a
    few degrees off the kerb's direction (the two either side of the car's nearest point
    turned opposite ways), but their centres lie on the kerb's line.
    """
    if len(centres) < KERB_LINE_MIN_PIECES:
        return None
    d = centres - centres.mean(axis=0)
    _, _, vt = np.linalg.svd(d, full_matrices=False)
    along, across = d @ vt[0], d @ vt[1]
    if np.ptp(along) < KERB_LINE_MIN_SPAN or np.abs(across).max() > KERB_LINE_MAX_RESIDUAL:
        return None
    return math.atan2(vt[0, 1], vt[0, 0])


def median_direction(directions: list[float]) -> float | None:
    """The median of line directions [rad] (each defined mod pi, within 90 deg of the
    first), in the first one's sense; None for none. Robust to the few kerb pieces that
    give a direction degrees off (a piece passing out of view)."""
    if not directions:
        return None
    first = directions[0]
    offsets = [math.remainder(d - first, math.pi) for d in directions]
    return math.remainder(first + float(np.median(offsets)), 2 * math.pi)


@dataclass(frozen=True)
class PerceptionConfig:
    """Parameters of every step (SI units)."""

    roi_left: float = 8.0
    """Region of interest: extent to the left of the sensor [m] (the paper: 8 m)."""
    roi_right: float = 10.0
    """... to the right [m] (10 m)."""
    roi_front: float = 16.0
    """... ahead [m] (16 m)."""
    roi_back: float = 8.0
    """... behind [m] (8 m)."""
    z_min: float | None = None
    """Lower bound of the pass-through filter in the sensor frame [m]; None: the ground
    under the sensor, ``-sensor_pose z`` (the paper: -2 m for its 2 m mount)."""
    z_max: float = 0.0
    """Upper bound of the pass-through filter in the sensor frame [m] (the paper: 0)."""
    ground_margin: float = 0.2
    """Kept points lie this far above ``z_min`` [m]; 0 is the paper's filter, which lets
    about half the noisy ground through (see :mod:`autopark_env.perception.filters`)."""
    cluster_tolerance: float = 0.25
    """Largest link between two points of one cluster, on the ground [m]."""
    cluster_min_size: int = 10
    """Smaller clusters are dropped [points]."""
    cluster_max_size: int = 20000
    """Larger clusters are cut into pieces of at most this size [points]."""
    merge_tolerance: float = 1.2
    """Clusters closer than this [m] are joined when both fit one car (0: never); see
    :func:`~autopark_env.perception.clustering.merge_fragments`."""
    merge_max_length: float = 6.0
    """Largest joined object, along its long side [m]."""
    merge_max_width: float = 2.2
    """Largest joined object, across [m]."""
    detect_kerbs: bool = True
    """Also look for kerbs in the band the ground margin removes (see
    :mod:`autopark_env.perception.kerbs`); they go to ``PerceptionResult.kerbs``."""
    kerb_low_margin: float = 0.05
    """Kerb points lie more than this above ``z_min`` (and up to ``ground_margin``) [m]."""
    marking_intensity: float = 0.5
    """Ground returns brighter than this are paint (class MARKING; asphalt reflects about
    0.08, paint about 0.85); the pipeline itself does not use them."""
    box_method: str = "l_shape"
    """'l_shape' (Zhang et al. 2017) or 'min_area' (the paper's rotating calipers)."""
    l_shape_angle_step_deg: float = 1.0
    """Coarse heading step of the L-shape search [deg]; refined to a tenth of it."""
    slot_min_length: dict = field(
        default_factory=lambda: {
            "parallel": DEFAULT_CAR.length,
            "perpendicular": DEFAULT_CAR.width,
        }
    )
    """Minimum slot length along the row by kind [m] for ``PerceptionResult.slot``. The
    default just means "the default car fits": its length (parallel) or width
    (perpendicular), no manoeuvring margin; callers pass their planners' minimum to
    :func:`~autopark_env.perception.slots.detect_slots` directly."""

    def __post_init__(self) -> None:
        # numpy scalars are stored as Python numbers, so the steps receive plain ints/floats.
        for f in fields(self):
            object.__setattr__(self, f.name, plain_number(getattr(self, f.name)))
        for name in ("roi_left", "roi_right", "roi_front", "roi_back"):
            check_range(f"perception.{name}", getattr(self, name), 0.0, 200.0)
        if self.z_min is not None:
            check_range("perception.z_min", self.z_min, -50.0, 50.0)
        check_range("perception.z_max", self.z_max, -50.0, 50.0)
        check_range("perception.ground_margin", self.ground_margin, 0.0, 5.0)
        if self.z_min is not None and self.z_min + self.ground_margin >= self.z_max:
            raise ValueError(
                f"perception.z_min + ground_margin ({self.z_min} + {self.ground_margin}) must be"
                f" < z_max ({self.z_max})"
            )
        check_range(
            "perception.cluster_tolerance", self.cluster_tolerance, 0.0, 10.0, low_inclusive=False
        )
        for name in ("cluster_min_size", "cluster_max_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"perception.{name} must be an integer >= 1, got {value!r}")
        if self.cluster_min_size > self.cluster_max_size:
            raise ValueError(
                f"perception.cluster_min_size ({self.cluster_min_size}) must be <= "
                f"cluster_max_size ({self.cluster_max_size})"
            )
        if not isinstance(self.detect_kerbs, bool):
            raise ValueError(f"perception.detect_kerbs must be a bool, got {self.detect_kerbs!r}")
        check_range("perception.kerb_low_margin", self.kerb_low_margin, 0.0, 5.0)
        if self.detect_kerbs and self.kerb_low_margin >= self.ground_margin:
            raise ValueError(
                f"perception.kerb_low_margin ({self.kerb_low_margin}) must be < ground_margin "
                f"({self.ground_margin}) when detect_kerbs is on"
            )
        check_range("perception.marking_intensity", self.marking_intensity, 0.0, 1.0)
        check_range("perception.merge_tolerance", self.merge_tolerance, 0.0, 10.0)
        check_range("perception.merge_max_length", self.merge_max_length, 0.0, 50.0)
        check_range("perception.merge_max_width", self.merge_max_width, 0.0, 50.0)
        check_choice("perception.box_method", self.box_method, BOX_METHODS)
        check_range(
            "perception.l_shape_angle_step_deg",
            self.l_shape_angle_step_deg,
            0.0,
            45.0,
            low_inclusive=False,
        )
        if not isinstance(self.slot_min_length, dict) or set(self.slot_min_length) != {
            "parallel",
            "perpendicular",
        }:
            raise ValueError(
                "perception.slot_min_length must be a dict with keys 'parallel' and "
                f"'perpendicular', got {self.slot_min_length!r}"
            )
        lengths = {
            kind: check_range(f"perception.slot_min_length[{kind!r}]", value, 0.0, 50.0)
            for kind, value in self.slot_min_length.items()
        }
        object.__setattr__(self, "slot_min_length", lengths)


@dataclass(frozen=True)
class PerceptionResult:
    """What one scan yields, in the world frame."""

    rectangles: np.ndarray
    """One per cluster, shape (k, 5): ``(cx, cy, yaw, length, width)`` [m, rad], with
    ``length >= width`` and ``yaw`` the long side's direction in (-pi/2, pi/2]."""
    slots: list[Slot]
    """Every slot found with ``config.slot_min_length``, ordered along the row."""
    slot: Slot | None
    """The slot nearest the sensor, or None."""
    n_roi: int
    """Points left after the region of interest."""
    n_filtered: int
    """Points left after the height filter."""
    n_small_clusters: int
    """Clusters dropped for being smaller than ``cluster_min_size``."""
    n_split_clusters: int
    """Clusters larger than ``cluster_max_size`` that were cut into pieces."""
    n_joined: int
    """Joins of fragments into one object (``merge_tolerance``)."""
    kerbs: np.ndarray
    """Kerb pieces (low, thin; not in ``rectangles``), shape (m, 5), same layout; an
    obstacle like the others, and what bounds a slot's depth (``detect_slots(kerbs=)``)."""
    classes: np.ndarray
    """The height class of every input point, shape (N,) uint8
    (:mod:`autopark_env.perception.classes`): what the env exposes with the scan."""
    _kept: np.ndarray = field(repr=False)
    """The pass-through filter's points in the region of interest, sensor frame (n, 3)."""
    _members: list[np.ndarray] = field(repr=False)
    """Indices into ``_kept`` of each cluster."""
    _low: np.ndarray = field(repr=False)
    """The kerb band's points in the region of interest, sensor frame (m, 3)."""
    _kerb_members: list[np.ndarray] = field(repr=False)
    """Indices into ``_low`` of each kerb piece."""
    _pose: tuple[float, float, float, float] = field(repr=False)
    """The sensor's world pose."""
    kerb_direction: float | None = None
    """This scan's row direction from its kerbs [rad] (:func:`kerb_direction`), or None:
    what a caller keeps to pass as a later scan's ``row_direction``."""

    @functools.cached_property
    def clusters(self) -> list[np.ndarray]:
        """The points of each cluster, each (n_i, 3) [m] world ``(x, y, z)``, same order as
        ``rectangles`` (transformed when first read: the env never reads them)."""
        return [np.asarray(_to_world(self._kept[m], self._pose), float) for m in self._members]

    @functools.cached_property
    def kerb_clusters(self) -> list[np.ndarray]:
        """The points of each kerb piece, each (n_i, 3) [m] world."""
        return [_to_world(self._low[m], self._pose) for m in self._kerb_members]


def _to_world(local: np.ndarray, pose: tuple[float, float, float, float]) -> np.ndarray:
    """Sensor-frame points (n, 3) -> world frame, in the points' own precision."""
    sx, sy, sz, syaw = pose
    c, s = math.cos(syaw), math.sin(syaw)
    return np.stack(
        [
            sx + c * local[:, 0] - s * local[:, 1],
            sy + s * local[:, 0] + c * local[:, 1],
            sz + local[:, 2],
        ],
        axis=1,
    )


def perceive(
    points,
    sensor_pose,
    config: PerceptionConfig | None = None,
    row_direction: float | None = None,
) -> PerceptionResult:
    """Run the pipeline on one scan.

    ``points``: (N, >=3) [m] sensor frame (x ahead, y left, z up), as
    :meth:`autopark_env.lidar.HDL32E.scan` returns; rows with NaN or inf are dropped.
    ``sensor_pose``: the sensor's world pose ``(x, y, z, yaw)`` [m, rad]. An empty cloud
    gives an empty result. ``row_direction`` [rad, world]: the row's direction when the
    caller knows it (the env: the median of the earlier scans' ``kerb_direction``), taken
    instead of this scan's kerb's when it lies within :data:`KERB_DIRECTION_MAX_OFF` of the
    heading; None: this scan's kerb's. It only ever changes the answer for a row that reads
    angled against it (:func:`~autopark_env.perception.slots.row_posture`).
    """
    config = config or _default_config()
    if not isinstance(config, PerceptionConfig):
        raise ValueError(f"config must be a PerceptionConfig, got {type(config).__name__}")
    pose = np.asarray(sensor_pose, dtype=float)
    if pose.shape != (4,) or not np.all(np.isfinite(pose)):
        raise ValueError(
            f"sensor_pose must be a finite (x, y, z, yaw) [m, rad], got {np.asarray(sensor_pose)}"
        )
    sx, sy, sz, syaw = (float(v) for v in pose)
    pts = np.asarray(points)
    if pts.size == 0 or pts.ndim != 2 or pts.shape[1] < 3 or pts.dtype.kind not in "fiu":
        pts = as_points(pts)  # raises on a bad shape, or gives an empty cloud
    z_min = -sz if config.z_min is None else config.z_min
    if z_min + config.ground_margin >= config.z_max:
        raise ValueError(
            f"the height filter is empty: z_min ({z_min}) + ground_margin "
            f"({config.ground_margin}) >= z_max ({config.z_max})"
        )
    # One pass sorts every point into its height class (NaN rows: no return); the region
    # of interest then picks the pass-through filter's points and the kerb band's.
    classes = classify_points(
        pts,
        z_min,
        config.z_max,
        low_margin=min(config.kerb_low_margin, config.ground_margin),
        ground_margin=config.ground_margin,
        marking_intensity=config.marking_intensity,
    )
    obstacle_idx, kerb_idx, n_roi = select_in_roi(
        pts, classes, (config.roi_back, config.roi_front, config.roi_right, config.roi_left)
    )
    kept, xy = _gather(pts, obstacle_idx)
    result = euclidean_clustering(
        xy, config.cluster_tolerance, config.cluster_min_size, config.cluster_max_size
    )
    members_list, n_joined, hulls = merge_fragments(
        xy,
        result.clusters,
        config.merge_tolerance,
        config.merge_max_length,
        config.merge_max_width,
        return_hulls=True,
    )
    if config.box_method == "l_shape":
        step = config.l_shape_angle_step_deg
        local = l_shape_rectangles(xy, members_list, step, step / 10.0)
    else:
        # The hull is what the calipers need, and the joining step has it already.
        local = np.array([min_area_rectangle(h) for h in hulls]).reshape(-1, 5)
    rectangles = _rectangles_to_world(local, sx, sy, syaw)
    low, low_xy = _gather(pts, kerb_idx)
    kerbs = np.zeros((0, 5))
    kerb_members: list[np.ndarray] = []
    if config.detect_kerbs:
        kerb_rects, kerb_members = kerb_pieces(low_xy, xy)
        kerbs = _rectangles_to_world(kerb_rects, sx, sy, syaw)
    seen = kerb_direction(kerbs, (sx, sy, syaw))
    slots = detect_slots(
        rectangles,
        (sx, sy, syaw),
        config.slot_min_length,
        kerbs=kerbs,
        row_direction=_row_direction(seen, row_direction, syaw),
    )
    slot = None
    if slots:
        slot = min(slots, key=lambda q: math.hypot(q.x - sx, q.y - sy))
    return PerceptionResult(
        rectangles=rectangles,
        slots=slots,
        slot=slot,
        n_roi=int(n_roi),
        n_filtered=int(kept.shape[0]),
        n_small_clusters=result.n_too_small,
        n_split_clusters=result.n_split,
        n_joined=n_joined,
        kerbs=kerbs,
        classes=classes,
        _kept=kept,
        _members=members_list,
        _low=low,
        _kerb_members=kerb_members,
        _pose=(sx, sy, sz, syaw),
        kerb_direction=seen,
    )


@functools.cache
def _default_config() -> PerceptionConfig:
    """The default settings, built (and validated) once: a call without a config would
    otherwise spend about 0.08 ms on the checks."""
    return PerceptionConfig()


def _row_direction(seen: float | None, known: float | None, heading: float) -> float | None:
    """The known row direction when it runs along ``heading``, else this scan's kerb's.

    An angled row hides its kerb behind its cars once the car drives beside it (the kerb
    pieces between them are too short to give a direction), and a piece passing out of
    view gives a direction degrees off: the kerb seen over the earlier scans, before the
    row or through its gaps, still gives the row's direction.
    """
    if known is None:
        return seen
    if not (isinstance(known, (int, float)) and math.isfinite(known)):
        raise ValueError(f"row_direction must be a finite angle [rad] or None, got {known!r}")
    off = abs(math.remainder(known - heading, math.pi))
    return float(known) if off < KERB_DIRECTION_MAX_OFF else seen


@numba.njit(cache=True)
def _gather(pts, idx):
    """Rows ``idx`` of ``pts``: their ``(x, y, z)`` in the points' dtype and their ``(x, y)``
    as float64 (what ``pts[idx, :3]`` and its ground projection give, in one pass)."""
    n = idx.shape[0]
    xyz = np.empty((n, 3), dtype=pts.dtype)
    xy = np.empty((n, 2))
    for k in range(n):
        i = idx[k]
        for d in range(3):
            xyz[k, d] = pts[i, d]
        xy[k, 0] = pts[i, 0]
        xy[k, 1] = pts[i, 1]
    return xyz, xy


def _rectangles_to_world(local: np.ndarray, sx: float, sy: float, syaw: float) -> np.ndarray:
    """Sensor-frame rectangles (k, 5) -> world frame, yaw wrapped to (-pi/2, pi/2]."""
    c, s = math.cos(syaw), math.sin(syaw)
    out = np.zeros((len(local), 5))
    for i, (cx, cy, yaw, length, width) in enumerate(local):
        yaw = yaw + syaw
        out[i] = (
            sx + c * cx - s * cy,
            sy + s * cx + c * cy,
            math.pi / 2 - (math.pi / 2 - yaw) % math.pi,
            length,
            width,
        )
    return out
