"""The expert's memory of the lot: LiDAR returns accumulated in the world frame.

One scan sees a parked car from one side only; the car that drives past sees its rear, its
flank and then its front. :class:`LidarMap` keeps every return of interest on a fine grid
in the world frame (through the car's own pose estimate), so repeated sightings of an
object merge into one outline and the rectangle fitted to it grows as more of it is seen.

Four layers, split by height above the ground (``h = z + sensor height``) and by intensity,
in the sensor frame of each scan. They are taken from the scan's height classes
(:mod:`autopark_env.perception.classes`: the env's fifth column, or :func:`classify_points`
on a scan without it), each layer a band inside its class:

- **obstacles**: OBSTACLE returns with ``0.3 m < h < 1.9 m``: everything a car body can hit,
  above the kerb (0.15 m) and below the sensor (the paper's ``-2 < z < 0`` with a margin for
  the kerb);
- **faces**: the part of the obstacles below the bonnet line of any car, ``0.3 m < h <
  0.75 m``: the vertical faces of car bodies, walls and posts. A car's bonnet and roof fill
  its outline with returns; its faces do not, and they give its edges to a centimetre. Within
  about 2 m of the sensor the lowest laser passes above 0.75 m, so the faces alone would
  miss a car right beside the ego car;
- **kerb**: KERB or OBSTACLE returns with ``0.06 m < h < 0.25 m``, away from any obstacle
  cell: the kerb's face and top (the ground's range noise, about 1 cm in height, stays far
  below 6 cm);
- **markings**: MARKING returns with ``|h| < 0.05 m`` and intensity above 0.5: paint on the
  ground (asphalt reflects about 0.08, paint about 0.85).

Everything here is numpy, numba and scipy; no gymnasium, no ground truth. The edges of the
fitted rectangles are measured by :mod:`agents.policies.expert.faces`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from agents.policies.expert.cells import CellLayer
from agents.policies.expert.clearance import far_from
from agents.policies.expert.faces import refine_rectangle
from autopark_env.perception.classes import KERB, MARKING, NO_RETURN, OBSTACLE, classify_points

__all__ = [
    "MapConfig",
    "LidarMap",
    "RowFrame",
    "CLASS_LOW_MARGIN",
    "CLASS_GROUND_MARGIN",
    "CLASS_MARKING_INTENSITY",
]

CLASS_LOW_MARGIN = 0.05
"""Top of the GROUND and MARKING classes above the ground [m]: the pipeline's
``kerb_low_margin``, :func:`classify_points`' default."""
CLASS_GROUND_MARGIN = 0.2
"""Top of the KERB class, bottom of OBSTACLE [m]: the pipeline's ``ground_margin``."""
CLASS_MARKING_INTENSITY = 0.5
"""Intensity above which a low return is MARKING: :func:`classify_points`' default."""

_OBSTACLES, _FACES, _KERB, _MARKINGS = 1, 2, 4, 8
"""Layer bits of a selected return."""
_LAYER_BITS = (_OBSTACLES, _FACES, _KERB, _MARKINGS)


@dataclass(frozen=True)
class MapConfig:
    """Height bands, region of interest and grid of :class:`LidarMap` (metres).

    Each band lies inside the height class its layer is taken from (see the module
    docstring; the classes' thresholds are :data:`CLASS_LOW_MARGIN`,
    :data:`CLASS_GROUND_MARGIN`, :data:`CLASS_MARKING_INTENSITY`, and the sensor's height
    for the top of OBSTACLE), so that a layer holds exactly the returns in its band.
    """

    resolution: float = 0.05
    """Grid cell size [m]."""
    obstacle_band: tuple[float, float] = (0.30, 1.90)
    """Heights above the ground kept as obstacle returns [m]; inside OBSTACLE: the low end
    at least ``CLASS_GROUND_MARGIN``, the high end at most the sensor's height."""
    face_band: tuple[float, float] = (0.30, 0.75)
    """Heights above the ground of the returns that measure the obstacles' edges [m]; inside
    OBSTACLE like ``obstacle_band``."""
    kerb_band: tuple[float, float] = (0.06, 0.25)
    """Heights above the ground kept as kerb returns [m]; inside KERB and OBSTACLE: the low
    end at least ``CLASS_LOW_MARGIN``, the high end at most the sensor's height."""
    marking_height: float = 0.05
    """Largest |height| of a ground return that may be paint [m]; inside MARKING: at most
    ``CLASS_LOW_MARGIN``."""
    marking_intensity: float = 0.5
    """Smallest intensity of paint; inside MARKING: at least ``CLASS_MARKING_INTENSITY``."""
    roi_front: float = 16.0
    """Region of interest ahead of the sensor [m] (the paper's 16 m)."""
    roi_back: float = 20.0
    """Behind the sensor [m] (the paper's 8 m is one frame's; the map keeps more, so that a
    car starting beside the slot sees the neighbour behind it)."""
    roi_left: float = 8.0
    """Left of the sensor [m] (the paper's 8 m)."""
    roi_right: float = 10.0
    """Right of the sensor [m] (the paper's 10 m)."""
    cluster_tolerance: float = 0.3
    """Two obstacle cells closer than this belong to one object [m] (Euclidean clustering
    on the accumulated grid; parked cars stand at least 0.5 m apart)."""
    min_cluster_cells: int = 4
    """Smaller clusters are dropped as noise."""
    clear_band: tuple[float, float] = (0.35, 0.75)
    """Heights above the ground [m] at which every static obstacle of the map is solid
    (car bodies, walls, posts, trunks): a ray that passes an obstacle cell at such a height
    and returns from beyond it has seen through the cell (see :meth:`LidarMap.add_scan`)."""
    clear_margin: float = 0.3
    """A ray sees through a cell when it returns this much beyond it [m]; a cell this close
    to a return of the same scan is kept (a surface seen at a grazing angle)."""
    clear_range: float = 20.0
    """Cells farther than this from the sensor are not cleared [m]."""
    clear_lateral: float = 0.1
    """Every ray that passes within this of a cell, across, must see through it [m]
    (several times the localisation noise, which shifts whole scans)."""
    clear_every: int = 5
    """Every this many scans, the scan clears the map (at 10 Hz: what has moved away is
    forgotten within half a second; clearing costs about as much as adding a scan)."""

    def __post_init__(self) -> None:
        if not 0.005 <= self.resolution <= 0.5:
            raise ValueError(f"map.resolution must lie in [0.005, 0.5] m, got {self.resolution}")
        for name in ("obstacle_band", "face_band", "kerb_band"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"map.{name} must be (low, high) with low < high, got {(lo, hi)}")
        for name in (
            *("roi_front", "roi_back", "roi_left", "roi_right", "cluster_tolerance"),
            *("clear_margin", "clear_range", "clear_lateral"),
        ):
            if not getattr(self, name) > 0:
                raise ValueError(f"map.{name} must be > 0, got {getattr(self, name)}")
        if self.min_cluster_cells < 1:
            raise ValueError(f"map.min_cluster_cells must be >= 1, got {self.min_cluster_cells}")
        if isinstance(self.clear_every, bool) or not (
            isinstance(self.clear_every, int) and self.clear_every >= 1
        ):
            raise ValueError(f"map.clear_every must be an integer >= 1, got {self.clear_every!r}")
        self._check_inside_classes()

    def _check_inside_classes(self) -> None:
        for name, low in (
            ("obstacle_band", CLASS_GROUND_MARGIN),
            ("face_band", CLASS_GROUND_MARGIN),
            ("kerb_band", CLASS_LOW_MARGIN),
        ):
            if getattr(self, name)[0] < low:
                raise ValueError(
                    f"map.{name} must start at or above {low} m (its height class), "
                    f"got {getattr(self, name)}"
                )
        if not 0 < self.marking_height <= CLASS_LOW_MARGIN:
            raise ValueError(
                f"map.marking_height must lie in (0, {CLASS_LOW_MARGIN}] m (the MARKING "
                f"class), got {self.marking_height}"
            )
        if not self.marking_intensity >= CLASS_MARKING_INTENSITY:
            raise ValueError(
                f"map.marking_intensity must be >= {CLASS_MARKING_INTENSITY} (the MARKING "
                f"class), got {self.marking_intensity}"
            )

    @property
    def band_top(self) -> float:
        """Highest height of any band [m]: the sensor must be at least this high."""
        return max(self.obstacle_band[1], self.face_band[1], self.kerb_band[1])


@dataclass(frozen=True)
class RowFrame:
    """The parked row's frame: origin on the kerb face, ``u`` along the row, ``v`` across.

    ``v`` grows toward the aisle (to the left of a car driving along +u), so the row lies
    at ``v > 0`` and the kerb face at ``v = 0``.
    """

    x0: float
    y0: float
    yaw: float
    """Direction of the row [rad]."""

    def to_row(self, xy: np.ndarray) -> np.ndarray:
        """World points (..., 2) -> row frame (u, v)."""
        xy = np.asarray(xy, dtype=float)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        dx, dy = xy[..., 0] - self.x0, xy[..., 1] - self.y0
        return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)

    def to_world(self, uv: np.ndarray) -> np.ndarray:
        """Row-frame points (..., 2) -> world (x, y)."""
        uv = np.asarray(uv, dtype=float)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.stack(
            [self.x0 + c * uv[..., 0] - s * uv[..., 1], self.y0 + s * uv[..., 0] + c * uv[..., 1]],
            axis=-1,
        )


@numba.njit(cache=True)
def _select(
    pts, classes, pose, roi, bands, marking_intensity, xy, bits
):  # pragma: no cover (compiled)
    """The returns of ``pts`` that go into a layer: their world coordinates and layer bits
    written to the first k rows of ``xy`` (>= n, 2) and ``bits`` (>= n,); returns k, the
    number in each layer (4,) and the number of rows that are returns.

    ``classes`` (n,): each row's height class; ``pose``: ``(x, y, height, cos yaw, sin
    yaw)`` of the sensor; ``roi``: ``(front, back, left, right)``; ``bands``: the obstacle,
    face and kerb bands' ends and the marking height (see :class:`MapConfig`). Rows keep
    their order.
    """
    n = pts.shape[0]
    has_intensity = pts.shape[1] >= 4
    sx, sy, sz, c, s = pose[0], pose[1], pose[2], pose[3], pose[4]
    per_layer = np.zeros(4, dtype=np.int64)
    returns = 0
    k = 0
    for i in range(n):
        cls = classes[i]
        if cls == NO_RETURN:
            continue
        returns += 1
        if cls != OBSTACLE and cls != KERB and cls != MARKING:
            continue
        px = np.float64(pts[i, 0])
        py = np.float64(pts[i, 1])
        if not (px < roi[0] and px > -roi[1] and py < roi[2] and py > -roi[3]):
            continue
        h = np.float64(pts[i, 2]) + sz
        b = 0
        if cls == OBSTACLE:
            if h > bands[0] and h < bands[1]:
                b |= _OBSTACLES
                per_layer[0] += 1
            if h > bands[2] and h < bands[3]:
                b |= _FACES
                per_layer[1] += 1
        if cls != MARKING:
            if h > bands[4] and h < bands[5]:
                b |= _KERB
                per_layer[2] += 1
        elif has_intensity and abs(h) < bands[6] and np.float64(pts[i, 3]) > marking_intensity:
            b |= _MARKINGS
            per_layer[3] += 1
        if b == 0:
            continue
        xy[k, 0] = sx + c * px - s * py
        xy[k, 1] = sy + s * px + c * py
        bits[k] = b
        k += 1
    return k, per_layer, returns


@numba.njit(cache=True)
def _range_image(pts, classes, tan_e, n_az):  # pragma: no cover (compiled)
    """Horizontal range [m] of each ray's return, (beams, columns); -1 where none came back.

    A return's beam is the one of nearest elevation, its column the nearest azimuth step
    (range noise lies along the ray, so neither moves).
    """
    n_beams = tan_e.shape[0]
    image = np.full((n_beams, n_az), -1.0)
    step = 2.0 * math.pi / n_az
    for i in range(pts.shape[0]):
        if classes[i] == NO_RETURN:
            continue
        x = np.float64(pts[i, 0])
        y = np.float64(pts[i, 1])
        h = math.hypot(x, y)
        if h <= 0.0:
            continue
        t = np.float64(pts[i, 2]) / h
        b = np.searchsorted(tan_e, t)
        if b == n_beams or (b > 0 and t - tan_e[b - 1] < tan_e[b] - t):
            b -= 1
        a = math.atan2(y, x)
        if a < 0.0:
            a += 2.0 * math.pi
        j = int(math.floor(a / step + 0.5)) % n_az
        image[b, j] = h
    return image


@numba.njit(cache=True)
def _seen_through(cells, pose, tan_e, image, params):  # pragma: no cover (compiled)
    """Whether the rays about each cell (m, 2) pass it at a height of the band and return
    beyond it. ``pose``: ``(x, y, height, cos yaw, sin yaw)`` of the sensor; ``params``:
    band low, band high, margin, largest range, lateral.

    A cell is a point, and the nearest column's rays pass up to half a column beside it;
    scans placed through a noisy pose put a face's returns a few cm off, and a ray grazing
    the face then misses them and returns far beyond. So every column whose ray passes
    within ``lateral`` of the cell (and at least the one on either side) must see through:
    every one of its rays in the band that came back returns more than ``margin`` beyond
    the cell (a ray stopped short of it, or at it, keeps it), and at least one did.
    """
    n_beams, n_az = image.shape
    step = 2.0 * math.pi / n_az
    sx, sy, sz, c, s = pose[0], pose[1], pose[2], pose[3], pose[4]
    lo, hi, margin, far, lateral = params[0], params[1], params[2], params[3], params[4]
    out = np.zeros(cells.shape[0], dtype=np.bool_)
    for i in range(cells.shape[0]):
        dx = cells[i, 0] - sx
        dy = cells[i, 1] - sy
        d = math.hypot(dx, dy)
        if d > far or d <= margin:
            continue
        a = math.atan2(-s * dx + c * dy, c * dx + s * dy)
        if a < 0.0:
            a += 2.0 * math.pi
        j0 = int(math.floor(a / step + 0.5))
        half = max(1, int(math.ceil(lateral / (d * step))))
        through = False
        kept = False
        for dj in range(-half, half + 1):
            j = (j0 + dj) % n_az
            for b in range(n_beams):
                h = sz + d * tan_e[b]
                if h < lo or h > hi:
                    continue
                r = image[b, j]
                if r < 0.0:
                    continue
                if r > d + margin:
                    through = True
                else:
                    kept = True
                    break
            if kept:
                break
        out[i] = through and not kept
    return out


class LidarMap:
    """Accumulated obstacle, kerb and marking returns in the world frame.

    Parameters
    ----------
    config : MapConfig or None
    """

    def __init__(self, config: MapConfig | None = None) -> None:
        self.config = config or MapConfig()
        self.scans = 0
        self._obstacle = CellLayer()
        self._faces = CellLayer()
        self._kerb = CellLayer()
        self._marking = CellLayer()
        self._cache: dict = {}
        # Scratch rows of add_scan: the selected returns of one scan.
        self._xy = np.empty((0, 2))
        self._bits = np.empty(0, dtype=np.uint8)

    # Input ----------------------------------------------------------------------------
    def add_scan(self, points: np.ndarray, sensor_pose, sensor=None) -> bool:
        """Add one scan; False (nothing added, not counted) when it holds no return.

        With ``sensor`` (the scan's :class:`autopark_env.lidar.LidarConfig`: its beams and
        columns), every ``clear_every``-th scan first clears the map of what it sees
        through: an obstacle cell that every ray passing within ``clear_lateral`` of it
        (across) at a height of ``clear_band`` sees through, returning ``clear_margin``
        beyond it, with no return of this scan within ``clear_margin`` of it, is emptied in
        every layer. Static obstacles are solid there, so what is cleared is what has moved
        away (a pedestrian, a car driving by): the map keeps only where things are now.

        Parameters
        ----------
        points : array, shape (n, 4) or (n, 5)
            ``[x, y, z, intensity(, class)]`` in the sensor frame (x forward, y left, z up)
            [m]; the class is a code of :mod:`autopark_env.perception.classes`, and without
            it the points are classified here (:func:`classify_points`, the ground the
            sensor's height below it). Rows of class NO_RETURN (all-zero padding, NaN) are
            skipped.
        sensor_pose : (x, y, z, yaw)
            World pose of the sensor when it took the scan; ``z`` is its height above the
            ground [m].
        """
        cfg = self.config
        pts = np.asarray(points)
        if pts.ndim != 2 or pts.shape[1] < 3:
            raise ValueError(f"points must have shape (n, 4) or (n, 5), got {pts.shape}")
        if pts.dtype.kind not in "fiu":
            raise ValueError(f"points must be numeric, got dtype {pts.dtype}")
        sx, sy, sz, syaw = (float(v) for v in sensor_pose)
        if not sz >= cfg.band_top:
            raise ValueError(
                f"the sensor ({sz} m) must be at least as high as the map's bands "
                f"({cfg.band_top} m): the OBSTACLE class ends at the sensor"
            )
        if pts.shape[1] >= 5:
            classes = pts[:, 4]
        else:
            classes = classify_points(
                pts,
                -sz,
                0.0,
                low_margin=CLASS_LOW_MARGIN,
                ground_margin=CLASS_GROUND_MARGIN,
                marking_intensity=CLASS_MARKING_INTENSITY,
            )
        if len(self._bits) < len(pts):
            # Kept from scan to scan: a fresh block per scan was a page fault per 4 kB.
            self._xy, self._bits = np.empty((len(pts), 2)), np.empty(len(pts), dtype=np.uint8)
        k, per_layer, returns = _select(
            pts,
            classes,
            np.array([sx, sy, sz, math.cos(syaw), math.sin(syaw)]),
            np.array([cfg.roi_front, cfg.roi_back, cfg.roi_left, cfg.roi_right], dtype=float),
            np.array([*cfg.obstacle_band, *cfg.face_band, *cfg.kerb_band, cfg.marking_height]),
            float(cfg.marking_intensity),
            self._xy,
            self._bits,
        )
        xy, bits = self._xy[:k], self._bits[:k]
        if returns == 0:
            return False
        if sensor is not None and self._obstacle.keys.size and self.scans % cfg.clear_every == 0:
            self._clear_seen_through(pts, classes, (sx, sy, sz, syaw), sensor, xy[bits & 1 > 0])
        layers = (self._obstacle, self._faces, self._kerb, self._marking)
        for layer, bit, count in zip(layers, _LAYER_BITS, per_layer, strict=True):
            layer.add(xy, cfg.resolution, bits, bit, count)
        self.scans += 1
        self._cache.clear()
        return True

    def _clear_seen_through(self, pts, classes, sensor_pose, sensor, hits) -> None:
        """Empty the cells this scan sees through (see :meth:`add_scan`); ``hits``: the
        scan's obstacle returns, world frame (k, 2)."""
        cfg = self.config
        sx, sy, sz, syaw = sensor_pose
        tan_e = np.tan(np.radians(np.asarray(sensor.elevation_angles_deg, dtype=float)))
        image = _range_image(pts, classes, tan_e, int(sensor.n_azimuth))
        cells = self._obstacle.points()
        through = _seen_through(
            cells,
            np.array([sx, sy, sz, math.cos(syaw), math.sin(syaw)]),
            tan_e,
            image,
            np.array([*cfg.clear_band, cfg.clear_margin, cfg.clear_range, cfg.clear_lateral]),
        )
        if not through.any():
            return
        idx = np.flatnonzero(through)
        if len(hits):
            idx = idx[far_from(cells[idx], hits, cfg.clear_margin)]
        if len(idx) == 0:
            return
        keys = self._obstacle.keys[idx].copy()
        for layer in (self._obstacle, self._faces, self._kerb):
            layer.erase(keys)
        self._cache.clear()

    # Layers ---------------------------------------------------------------------------
    def obstacle_points(self) -> np.ndarray:
        """Points of the obstacle cells (their returns' mean), shape (m, 2) [m], world frame."""
        return self._obstacle.points()

    def marking_points(self) -> tuple[np.ndarray, np.ndarray]:
        """Points of the paint cells (m, 2) [m], world frame, and their return counts (m,)."""
        return self._marking.points(), self._marking.counts

    def kerb_points(self, clearance: float = 0.15) -> tuple[np.ndarray, np.ndarray]:
        """Kerb cells farther than ``clearance`` [m] from any obstacle: points (m, 2), counts (m,).

        The lower edge of car bodies and the feet of walls and posts fall in the kerb's
        height band too; dropping cells next to an obstacle cell leaves the kerb itself.
        """
        key = ("kerb", clearance)
        if key not in self._cache:
            kerb = self._kerb.points()
            counts = self._kerb.counts
            obstacles = self.obstacle_points()
            if len(kerb) and len(obstacles):
                keep = far_from(kerb, obstacles, clearance)
                kerb, counts = kerb[keep], counts[keep]
            self._cache[key] = (kerb, counts)
        return self._cache[key]

    def clusters(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Obstacle cells grouped into objects.

        Each item is ``(cells (m, 2), face cells (f, 2), face counts (f,))`` [m], world
        frame: the object's cell centres, and those of its cells on vertical faces (the
        face band) with their return counts. The perception library's Euclidean clustering,
        run on the accumulated cell centres instead of one scan's points
        (``cluster_tolerance`` link length).
        """
        if "clusters" not in self._cache:
            from autopark_env.perception import euclidean_clustering

            cfg = self.config
            pts = self.obstacle_points()
            out = []
            if len(pts) >= cfg.min_cluster_cells:
                result = euclidean_clustering(
                    pts,
                    tolerance=cfg.cluster_tolerance,
                    min_size=cfg.min_cluster_cells,
                    max_size=max(len(pts), cfg.min_cluster_cells),
                )
                keys = self._obstacle.keys
                faces = self._faces
                pos = np.searchsorted(faces.keys, keys)
                pos = np.minimum(pos, max(len(faces.keys) - 1, 0))
                is_face = faces.keys[pos] == keys if len(faces.keys) else np.zeros(len(keys), bool)
                face_count = np.where(is_face, faces.counts[pos] if len(faces.keys) else 0.0, 0.0)
                for idx in result.clusters:
                    f = idx[is_face[idx]]
                    out.append((pts[idx], pts[f], face_count[f]))
            self._cache["clusters"] = out
        return self._cache["clusters"]

    def rectangles(self, method: str = "l_shape") -> np.ndarray:
        """One rectangle per cluster, shape (k, 5) ``[cx, cy, yaw, length, width]`` [m, rad].

        Fitted by the perception library (``method`` 'l_shape' or 'min_area') to the face
        cells (all cells when fewer than 30 lie on faces), then each side moved onto its
        face (:func:`~agents.policies.expert.faces.refine_rectangle`).
        """
        key = ("rectangles", method)
        if key not in self._cache:
            clusters = self.clusters()
            # The heading from the outline (face cells) when there is one: bonnets and
            # roofs fill a car's footprint, which blunts the L-shape criterion.
            bases = [faces if len(faces) >= 30 else cells for cells, faces, _ in clusters]
            fits = _fit_rectangles(bases, method)
            rects = [
                refine_rectangle(cells, fit, faces, counts)
                for (cells, faces, counts), fit in zip(clusters, fits, strict=True)
            ]
            self._cache[key] = np.array(rects, dtype=float).reshape(-1, 5)
        return self._cache[key]


def _fit_rectangles(bases: list[np.ndarray], method: str) -> np.ndarray:
    """:func:`~autopark_env.perception.fit_rectangle` of each of ``bases`` (m_i, 2), shape
    (k, 5); the L-shape fits in one compiled call (the same fits, bit for bit)."""
    from autopark_env.perception import fit_rectangle
    from autopark_env.perception.boxes import l_shape_rectangles

    if method != "l_shape" or not bases:
        return np.array([fit_rectangle(b, method=method) for b in bases]).reshape(-1, 5)
    bounds = np.cumsum([0] + [len(b) for b in bases])
    members = [
        np.arange(a, b, dtype=np.int64) for a, b in zip(bounds[:-1], bounds[1:], strict=True)
    ]
    return l_shape_rectangles(np.concatenate(bases), members)
