"""A simulated Velodyne HDL-32E: 32 lasers spinning about a vertical axis, exact occlusion.

What the rays hit (the scene model of :mod:`autopark_env.scene`):

- the ground plane ``z = 0`` (asphalt), with painted markings (``Box`` of height 0) as
  rectangles of higher intensity on it;
- kerbs and walls: upright boxes from ``z = 0`` to their height;
- parked cars: a body box from ``clearance`` to ``body_height`` plus a cabin box from
  ``body_height`` to ``height``, ``cabin_length`` long, centred ``cabin_offset`` behind the
  body centre and :data:`CABIN_WIDTH_RATIO` (0.85) times the body width (the glasshouse is
  narrower than the body: a roof ledge and the bonnet show as a real scan does). Rays pass
  under the body above the ground;
- cylinders (poles, trunks, crowns) between ``z_min`` and ``z_max``;
- polygon obstacles (a TPCAP case's outlines, convex or not, either winding): upright
  prisms from ``z = 0`` to their ``height``
  (:attr:`~autopark_env.scene.PolygonObstacle.height`, 1.5 m unless set).

Every shape is an upright prism: a 2-D outline extruded over a height interval. The fast
caster uses that: for each primitive it visits only the azimuth columns the outline
subtends from the sensor, intersects the column's horizontal ray with the outline once
(a 2-D slab or circle test giving the horizontal distance interval ``[s_in, s_out]``; for
a polygon, its crossings with every edge, sorted, giving one interval per stretch of the
ray inside the outline), and then each of the 32 beams of that column with the height
interval in closed form (``z(s) = s tan(elevation)``). The ground is analytic. The ego car
is not part of the scene, so no ray can hit it.

:func:`reference_scan` is the straightforward caster: one 3-D ray at a time, every
primitive tested with the textbook 3-D slab (boxes) and quadratic (cylinders) formulas, a
polygon by the ray's crossings with each of its edges and an inside test between them. It
is the oracle of the tests and the anchor of ``benchmarks/lidar_speed.py``.

Cost (``benchmarks/lidar_speed.py --seed 0 --episodes 5``, one core): about 2.9 ms of CPU
per revolution (69,408 rays, ~50 primitives), some 3,000 times less than the reference.
The kernels are compiled by numba on first use and cached on disk (``cache=True``): a
cold compile of the LiDAR and perception kernels takes about 11 s of CPU, loading them
from the cache under 1 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from autopark_env.config_utils import check_range
from autopark_env.scene import INTENSITY, Scene

__all__ = [
    "HDL32E_ELEVATIONS_DEG",
    "CABIN_WIDTH_RATIO",
    "LidarConfig",
    "HDL32E",
    "RayCast",
    "scene_primitives",
    "reference_scan",
]

HDL32E_ELEVATIONS_DEG: tuple[float, ...] = tuple(round((4 * k - 92) / 3, 2) for k in range(32))
"""The 32 laser elevations of the HDL-32E datasheet [deg]: -30.67 to +10.67 in 1.33 deg steps."""

CABIN_WIDTH_RATIO = 0.85
"""Width of a parked car's cabin box as a fraction of its body width."""

# Primitive kinds in the packed table.
_BOX = 0
_CYLINDER = 1
_MARKING = 2
_POLYGON = 3
_VERTEX = 4
_GROUND_ID = -1
_NO_HIT = -2
# Columns of the packed primitive table (world frame).
# box:      kind, cx, cy, cos(yaw), sin(yaw), half_length, half_width, z_lo, z_hi, intensity
# cylinder: kind, cx, cy, radius, 0, 0, 0, z_lo, z_hi, intensity
# marking:  kind, cx, cy, cos(yaw), sin(yaw), half_length, half_width, 0, 0, intensity
# polygon:  kind, cx, cy, radius, n, 0, 0, z_lo, z_hi, intensity; (cx, cy) the centre of
#           the vertices' bounding box, radius the largest distance from it to a vertex;
#           the polygon's n vertices follow it, one row each, in outline order:
# vertex:   kind, x, y, 0, 0, 0, 0, 0, 0, 0
_N_COLS = 10


@dataclass(frozen=True)
class LidarConfig:
    """Sensor model and mounting. Lengths in metres, angles in degrees."""

    azimuth_resolution_deg: float = 0.166
    """Horizontal step between firings [deg]; 0.166 is the HDL-32E at 10 Hz (2169 columns).
    The step used is 360 / round(360 / this), so a revolution closes exactly."""
    elevation_angles_deg: tuple[float, ...] = HDL32E_ELEVATIONS_DEG
    """Elevation of each laser [deg], strictly increasing, within (-90, 90)."""
    mount_x: float = 1.3
    """Sensor position ahead of the rear axle [m]."""
    mount_y: float = 0.0
    """Sensor position left of the rear axle [m]."""
    mount_height: float = 2.0
    """Sensor height above the ground [m] (the paper: 2 m)."""
    mount_yaw_deg: float = 0.0
    """Sensor yaw relative to the car's heading [deg]."""
    min_range: float = 1.0
    """Returns closer than this are dropped [m] (the HDL-32E's blind zone is about 1 m)."""
    max_range: float = 100.0
    """Returns farther than this are dropped [m]."""
    range_noise_std: float = 0.015
    """Standard deviation of the Gaussian noise added to each range [m]."""
    dropout: float = 0.01
    """Probability that a return is lost (independently per ray)."""
    intensity_noise_std: float = 0.02
    """Standard deviation of the Gaussian noise on intensity (clipped to [0, 1])."""

    def __post_init__(self) -> None:
        check_range("lidar.azimuth_resolution_deg", self.azimuth_resolution_deg, 0.01, 10.0)
        angles = self.elevation_angles_deg
        if isinstance(angles, (str, bytes)) or not hasattr(angles, "__len__"):
            raise ValueError(
                f"lidar.elevation_angles_deg must be a sequence of numbers, got {angles!r}"
            )
        angles = tuple(
            check_range(f"lidar.elevation_angles_deg[{i}]", a, -89.0, 89.0)
            for i, a in enumerate(angles)
        )
        if len(angles) == 0:
            raise ValueError("lidar.elevation_angles_deg must hold at least one angle")
        if any(b <= a for a, b in zip(angles[:-1], angles[1:], strict=True)):
            raise ValueError(
                f"lidar.elevation_angles_deg must be strictly increasing, got {list(angles)}"
            )
        object.__setattr__(self, "elevation_angles_deg", angles)
        check_range("lidar.mount_x", self.mount_x, -10.0, 10.0)
        check_range("lidar.mount_y", self.mount_y, -10.0, 10.0)
        check_range("lidar.mount_height", self.mount_height, 0.0, 10.0, low_inclusive=False)
        check_range("lidar.mount_yaw_deg", self.mount_yaw_deg, -180.0, 180.0)
        check_range("lidar.min_range", self.min_range, 0.0)
        check_range("lidar.max_range", self.max_range, 0.0, 1000.0, low_inclusive=False)
        if self.min_range >= self.max_range:
            raise ValueError(
                f"lidar.min_range ({self.min_range}) must be < lidar.max_range ({self.max_range})"
            )
        check_range("lidar.range_noise_std", self.range_noise_std, 0.0, 1.0)
        check_range("lidar.dropout", self.dropout, 0.0, 1.0, high_inclusive=False)
        check_range("lidar.intensity_noise_std", self.intensity_noise_std, 0.0, 1.0)

    @property
    def n_azimuth(self) -> int:
        """Columns per revolution."""
        return int(round(360.0 / self.azimuth_resolution_deg))

    @property
    def n_beams(self) -> int:
        return len(self.elevation_angles_deg)

    def azimuths(self) -> np.ndarray:
        """Azimuth of each column in the sensor frame, shape (n_azimuth,) [rad], from 0 (ahead)."""
        return np.arange(self.n_azimuth) * (2.0 * math.pi / self.n_azimuth)

    def elevations(self) -> np.ndarray:
        """Elevation of each beam, shape (n_beams,) [rad]."""
        return np.radians(np.asarray(self.elevation_angles_deg, dtype=float))


@dataclass(frozen=True)
class RayCast:
    """Noise-free result of one revolution, one entry per ray (beam, column).

    ``range`` (n_beams, n_azimuth) [m] is ``inf`` where nothing was hit within
    ``max_range``; ``intensity`` the surface's reflectivity there; ``hit_id`` the index of
    the primitive hit in :func:`scene_primitives` order (a polygon's: the index of its first
    row), -1 for the ground, -2 for none.
    """

    range: np.ndarray
    intensity: np.ndarray
    hit_id: np.ndarray


def scene_primitives(scene: Scene, movers=((), ())) -> np.ndarray:
    """The scene's shapes as upright prisms in the world frame, shape (P, 10).

    Rows: each box (kerbs, walls, markings as ``_MARKING``), then for each car its body and
    its cabin box, then each cylinder, then each polygon obstacle (a row, then one row per
    vertex); then the ``movers`` ``(cars, cylinders)`` at their pose now
    (:meth:`autopark_env.movers.MoverSim.shapes`) the same way. See the column layout at the
    top of the module.
    """
    rows = []
    for b in scene.boxes:
        c, s = math.cos(b.yaw), math.sin(b.yaw)
        if b.height <= 0.0:
            rows.append(
                (_MARKING, b.x, b.y, c, s, b.length / 2, b.width / 2, 0.0, 0.0, b.intensity)
            )
        else:
            rows.append(
                (_BOX, b.x, b.y, c, s, b.length / 2, b.width / 2, 0.0, b.height, b.intensity)
            )
    rows += _car_rows(scene.cars) + _cylinder_rows(scene.cylinders)
    rows += _polygon_rows(scene.polygon_obstacles)
    rows += _car_rows(movers[0]) + _cylinder_rows(movers[1])
    return np.array(rows, dtype=np.float64).reshape(-1, _N_COLS)


def _car_rows(cars) -> list[tuple]:
    """Body and cabin rows of each car."""
    rows = []
    for car in cars:
        c, s = math.cos(car.yaw), math.sin(car.yaw)
        rows.append(
            (
                _BOX,
                car.x,
                car.y,
                c,
                s,
                car.length / 2,
                car.width / 2,
                car.clearance,
                car.body_height,
                car.paint,
            )
        )
        cx = car.x - car.cabin_offset * c
        cy = car.y - car.cabin_offset * s
        rows.append(
            (
                _BOX,
                cx,
                cy,
                c,
                s,
                car.cabin_length / 2,
                CABIN_WIDTH_RATIO * car.width / 2,
                car.body_height,
                car.height,
                car.paint,
            )
        )
    return rows


def _cylinder_rows(cylinders) -> list[tuple]:
    return [
        (_CYLINDER, cyl.x, cyl.y, cyl.radius, 0.0, 0.0, 0.0, cyl.z_min, cyl.z_max, cyl.intensity)
        for cyl in cylinders
    ]


def _polygon_rows(obstacles) -> list[tuple]:
    """Each polygon obstacle's row, followed by one row per vertex (the module's layout)."""
    rows = []
    for obstacle in obstacles:
        poly = obstacle.polygon()
        lo, hi = poly.min(axis=0), poly.max(axis=0)
        cx, cy = (lo + hi) / 2.0
        radius = float(np.hypot(poly[:, 0] - cx, poly[:, 1] - cy).max())
        n = poly.shape[0]
        rows.append(
            (_POLYGON, cx, cy, radius, n, 0.0, 0.0, 0.0, obstacle.height, obstacle.intensity)
        )
        rows += [(_VERTEX, x, y, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0) for x, y in poly.tolist()]
    return rows


# ----------------------------------------------------------------------------------------
# Fast caster (numba)
# ----------------------------------------------------------------------------------------


@numba.njit(cache=True, inline="always")
def _box_interval_2d(ox, oy, dx, dy, cx, cy, c, s, hl, hw):
    """Horizontal distances (s_in, s_out) where the ray o + s d crosses a rectangle, or s_in > s_out."""
    # Ray in the rectangle's frame.
    rx = ox - cx
    ry = oy - cy
    lx = c * rx + s * ry
    ly = -s * rx + c * ry
    ldx = c * dx + s * dy
    ldy = -s * dx + c * dy
    t0 = -np.inf
    t1 = np.inf
    if abs(ldx) < 1e-15:
        if abs(lx) > hl:
            return 1.0, -1.0
    else:
        a = (-hl - lx) / ldx
        b = (hl - lx) / ldx
        if a > b:
            a, b = b, a
        t0 = max(t0, a)
        t1 = min(t1, b)
    if abs(ldy) < 1e-15:
        if abs(ly) > hw:
            return 1.0, -1.0
    else:
        a = (-hw - ly) / ldy
        b = (hw - ly) / ldy
        if a > b:
            a, b = b, a
        t0 = max(t0, a)
        t1 = min(t1, b)
    return t0, t1


@numba.njit(cache=True, inline="always")
def _circle_interval_2d(ox, oy, dx, dy, cx, cy, r):
    """Horizontal distances (s_in, s_out) where the ray crosses a circle (d is a unit vector)."""
    fx = ox - cx
    fy = oy - cy
    b = fx * dx + fy * dy
    cc = fx * fx + fy * fy - r * r
    disc = b * b - cc
    if disc < 0.0:
        return 1.0, -1.0
    sq = math.sqrt(disc)
    return -b - sq, -b + sq


@numba.njit(cache=True)
def _sector(prim, ox, oy, yaw, step, n_az):
    """Column index range [k_lo, k_hi] (unwrapped) that a primitive subtends from (ox, oy).

    Column k looks along ``yaw + k * step`` in the world.
    """
    kind = prim[0]
    cx = prim[1] - ox
    cy = prim[2] - oy
    if kind == _CYLINDER:
        r = prim[3]
        d = math.hypot(cx, cy)
        if d <= r * 1.000001 + 1e-9:
            return 0, n_az - 1
        half = math.asin(min(1.0, r / d))
        centre = math.atan2(cy, cx) - yaw
        lo = centre - half
        hi = centre + half
    else:
        c = prim[3]
        s = prim[4]
        hl = prim[5]
        hw = prim[6]
        # Sensor inside the outline: every column may hit it.
        lx = -(c * cx + s * cy)
        ly = -(-s * cx + c * cy)
        if abs(lx) <= hl * 1.000001 + 1e-9 and abs(ly) <= hw * 1.000001 + 1e-9:
            return 0, n_az - 1
        centre = math.atan2(cy, cx)
        lo = 0.0
        hi = 0.0
        for i in range(4):
            u = hl if (i == 0 or i == 3) else -hl
            v = hw if i < 2 else -hw
            px = cx + c * u - s * v
            py = cy + s * u + c * v
            a = math.atan2(py, px) - centre
            a = (a + math.pi) % (2.0 * math.pi) - math.pi
            lo = min(lo, a)
            hi = max(hi, a)
        lo += centre - yaw
        hi += centre - yaw
    # One column of slack on each side: the per-column test is exact, the sector a bound.
    k_lo = int(math.floor(lo / step)) - 1
    k_hi = int(math.ceil(hi / step)) + 1
    if k_hi - k_lo >= n_az:
        return 0, n_az - 1
    return k_lo, k_hi


@numba.njit(cache=True)
def _nearest_distance(prim, ox, oy):
    """A lower bound on the horizontal distance from (ox, oy) to the primitive's outline."""
    cx = prim[1] - ox
    cy = prim[2] - oy
    d = math.hypot(cx, cy)
    if prim[0] == _CYLINDER or prim[0] == _POLYGON:
        return max(0.0, d - prim[3])
    return max(0.0, d - math.hypot(prim[5], prim[6]))


@numba.njit(cache=True)
def _polygon_sector(prims, p, ox, oy, yaw, step, n_az):
    """Column index range [k_lo, k_hi] (unwrapped) that the polygon of row ``p`` subtends.

    The vertices' bearings are unwrapped around the outline (each edge turns by less than
    pi as seen from outside it): their range is the outline's. A sensor on or inside the
    outline (the walk winds once around it) gets every column.
    """
    n = int(prims[p, 4])
    x = prims[p + 1, 1] - ox
    y = prims[p + 1, 2] - oy
    if math.hypot(x, y) < 1e-9:
        return 0, n_az - 1
    first = math.atan2(y, x)
    prev = first
    bearing = first
    lo = first
    hi = first
    for i in range(1, n + 1):
        q = p + 1 + i % n
        x = prims[q, 1] - ox
        y = prims[q, 2] - oy
        if math.hypot(x, y) < 1e-9:
            return 0, n_az - 1
        a = math.atan2(y, x)
        turn = (a - prev + math.pi) % (2.0 * math.pi) - math.pi
        if abs(turn) > math.pi - 1e-9:
            return 0, n_az - 1
        bearing += turn
        prev = a
        lo = min(lo, bearing)
        hi = max(hi, bearing)
    if abs(bearing - first) > math.pi:
        return 0, n_az - 1
    k_lo = int(math.floor((lo - yaw) / step)) - 1
    k_hi = int(math.ceil((hi - yaw) / step)) + 1
    if k_hi - k_lo >= n_az:
        return 0, n_az - 1
    return k_lo, k_hi


@numba.njit(cache=True, inline="always")
def _polygon_crossings(prims, p, ox, oy, dx, dy, out):
    """Sorted distances along the line o + s d where it crosses the polygon of row ``p``.

    Written to ``out``; returns their count, always even: the line is inside the outline
    between ``out[0]`` and ``out[1]``, ``out[2]`` and ``out[3]``, ... An edge counts when
    its ends lie strictly on opposite sides of the line, a vertex on the line counting as
    the right side, so a line through a vertex crosses once, or twice, as it should.
    """
    n = int(prims[p, 4])
    m = 0
    x0 = prims[p + n, 1] - ox
    y0 = prims[p + n, 2] - oy
    v0 = dx * y0 - dy * x0  # left of the line: v > 0
    for i in range(n):
        x1 = prims[p + 1 + i, 1] - ox
        y1 = prims[p + 1 + i, 2] - oy
        v1 = dx * y1 - dy * x1
        if (v0 > 0.0) != (v1 > 0.0):
            u0 = dx * x0 + dy * y0
            u1 = dx * x1 + dy * y1
            s = u0 + (u1 - u0) * (v0 / (v0 - v1))
            k = m
            while k > 0 and out[k - 1] > s:
                out[k] = out[k - 1]
                k -= 1
            out[k] = s
            m += 1
        x0 = x1
        y0 = y1
        v0 = v1
    return m


@numba.njit(cache=True)
def _cast_polygon(
    prims, p, ox, oy, oz, yaw, azimuths, tan_e, cos_e, max_range, rng_out, int_out, id_out
):
    """First hits of the polygon prism of row ``p`` where nearer than what is recorded."""
    n_beams = tan_e.shape[0]
    n_az = azimuths.shape[0]
    step = 2.0 * math.pi / n_az
    prim = prims[p]
    z_lo = prim[7] - oz
    z_hi = prim[8] - oz
    crossings = np.empty(int(prim[4]))
    k_lo, k_hi = _polygon_sector(prims, p, ox, oy, yaw, step, n_az)
    for k in range(k_lo, k_hi + 1):
        j = k % n_az
        a = yaw + azimuths[j]
        m = _polygon_crossings(prims, p, ox, oy, math.cos(a), math.sin(a), crossings)
        if m == 0 or crossings[m - 1] < 0.0:
            continue
        for b in range(n_beams):
            # The horizontal distances at which the beam is within the prism's height.
            t = tan_e[b]
            h_lo = 0.0
            h_hi = np.inf
            if t > 0.0:
                h_lo = max(h_lo, z_lo / t)
                h_hi = z_hi / t
            elif t < 0.0:
                h_lo = max(h_lo, z_hi / t)
                h_hi = z_lo / t
            elif z_lo > 0.0 or z_hi < 0.0:
                continue
            # The nearest stretch inside the outline that the beam meets within the height.
            for q in range(0, m, 2):
                lo = max(crossings[q], h_lo)
                hi = min(crossings[q + 1], h_hi)
                if lo <= hi:
                    r = lo / cos_e[b]
                    if r < rng_out[b, j] and r <= max_range:
                        rng_out[b, j] = r
                        int_out[b, j] = prim[9]
                        id_out[b, j] = p
                    break


@numba.njit(cache=True)
def _cast_kernel(
    prims, ox, oy, oz, yaw, azimuths, tan_e, cos_e, max_range, rng_out, int_out, id_out
):
    n_beams = tan_e.shape[0]
    n_az = azimuths.shape[0]
    step = 2.0 * math.pi / n_az
    # Ground: analytic, the first candidate of every downward ray.
    for b in range(n_beams):
        if tan_e[b] < 0.0:
            s_g = oz / -tan_e[b]
            r_g = s_g / cos_e[b]
            if r_g <= max_range:
                for j in range(n_az):
                    rng_out[b, j] = r_g
                    int_out[b, j] = _ASPHALT
                    id_out[b, j] = _GROUND_ID
    max_s = max_range  # horizontal distance never exceeds the range
    n_prims = prims.shape[0]
    for p in range(n_prims):
        prim = prims[p]
        kind = int(prim[0])
        if kind == _MARKING or kind == _VERTEX:
            continue
        if _nearest_distance(prim, ox, oy) > max_s:
            continue
        if kind == _POLYGON:
            _cast_polygon(
                prims,
                p,
                ox,
                oy,
                oz,
                yaw,
                azimuths,
                tan_e,
                cos_e,
                max_range,
                rng_out,
                int_out,
                id_out,
            )
            continue
        z_lo = prim[7] - oz
        z_hi = prim[8] - oz
        k_lo, k_hi = _sector(prim, ox, oy, yaw, step, n_az)
        for k in range(k_lo, k_hi + 1):
            j = k % n_az
            a = yaw + azimuths[j]
            dx = math.cos(a)
            dy = math.sin(a)
            if kind == _BOX:
                s_in, s_out = _box_interval_2d(
                    ox, oy, dx, dy, prim[1], prim[2], prim[3], prim[4], prim[5], prim[6]
                )
            else:
                s_in, s_out = _circle_interval_2d(ox, oy, dx, dy, prim[1], prim[2], prim[3])
            if s_in < 0.0:
                s_in = 0.0
            if s_in > s_out:
                continue
            for b in range(n_beams):
                t = tan_e[b]
                lo = s_in
                hi = s_out
                if t > 0.0:
                    lo = max(lo, z_lo / t)
                    hi = min(hi, z_hi / t)
                elif t < 0.0:
                    lo = max(lo, z_hi / t)
                    hi = min(hi, z_lo / t)
                elif z_lo > 0.0 or z_hi < 0.0:
                    continue
                if lo > hi:
                    continue
                r = lo / cos_e[b]
                if r < rng_out[b, j] and r <= max_range:
                    rng_out[b, j] = r
                    int_out[b, j] = prim[9]
                    id_out[b, j] = p
    # Markings recolour the ground where the ground is what the ray hit.
    for p in range(n_prims):
        prim = prims[p]
        if int(prim[0]) != _MARKING:
            continue
        if _nearest_distance(prim, ox, oy) > max_s:
            continue
        k_lo, k_hi = _sector(prim, ox, oy, yaw, step, n_az)
        for k in range(k_lo, k_hi + 1):
            j = k % n_az
            a = yaw + azimuths[j]
            dx = math.cos(a)
            dy = math.sin(a)
            s_in, s_out = _box_interval_2d(
                ox, oy, dx, dy, prim[1], prim[2], prim[3], prim[4], prim[5], prim[6]
            )
            if s_in > s_out or s_out < 0.0:
                continue
            for b in range(n_beams):
                hit = id_out[b, j]
                # The ground, or a marking painted on it (a later marking paints over).
                if hit != _GROUND_ID and (hit < 0 or int(prims[hit, 0]) != _MARKING):
                    continue
                s_g = oz / -tan_e[b]
                if s_in <= s_g <= s_out:
                    int_out[b, j] = prim[9]
                    id_out[b, j] = p


_ASPHALT = INTENSITY["asphalt"]


class HDL32E:
    """The sensor. ``scan`` returns one revolution as raw points in the sensor frame.

    >>> lidar = HDL32E(LidarConfig())
    >>> pose = lidar.sensor_pose(scene.start)            # world (x, y, z, yaw)
    >>> points = lidar.scan(scene, pose, np.random.default_rng(0))   # (N, 4) float32
    """

    def __init__(self, config: LidarConfig | None = None) -> None:
        if config is not None and not isinstance(config, LidarConfig):
            raise ValueError(f"config must be a LidarConfig, got {type(config).__name__}")
        self.config = config or LidarConfig()
        cfg = self.config
        self._azimuths = cfg.azimuths()
        el = cfg.elevations()
        self._tan_e = np.tan(el)
        self._cos_e = np.cos(el)
        self._sin_e = np.sin(el)
        self._cos_a = np.cos(self._azimuths)
        self._sin_a = np.sin(self._azimuths)
        self._scene: Scene | None = None
        self._prims = np.zeros((0, _N_COLS))
        self._buffers: _ScanBuffers | None = None

    def sensor_pose(self, rear_axle_pose) -> tuple[float, float, float, float]:
        """World pose ``(x, y, z, yaw)`` [m, rad] of the sensor on a car at ``rear_axle_pose``."""
        arr = np.asarray(rear_axle_pose, dtype=float)
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise ValueError(
                f"rear_axle_pose must be a finite (x, y, yaw), got {np.asarray(rear_axle_pose)}"
            )
        x, y, yaw = arr
        c, s = math.cos(yaw), math.sin(yaw)
        cfg = self.config
        sx = x + c * cfg.mount_x - s * cfg.mount_y
        sy = y + s * cfg.mount_x + c * cfg.mount_y
        syaw = yaw + math.radians(cfg.mount_yaw_deg)
        syaw = math.pi - (math.pi - syaw) % (2.0 * math.pi)
        return (float(sx), float(sy), float(cfg.mount_height), float(syaw))

    def _primitives(self, scene: Scene, movers=((), ())) -> np.ndarray:
        # Scenes are frozen: pack once per scene, not once per revolution; the movers,
        # where there are any, are packed at every revolution, at their pose then.
        if scene is not self._scene:
            self._prims = scene_primitives(scene)
            self._scene = scene
        if movers[0] or movers[1]:
            rows = _car_rows(movers[0]) + _cylinder_rows(movers[1])
            return np.concatenate([self._prims, np.array(rows, dtype=np.float64)])
        return self._prims

    def cast(self, scene: Scene, sensor_pose, movers=((), ())) -> RayCast:
        """Noise-free first hits of every ray (see :class:`RayCast`); ``movers``: the moving
        obstacles ``(cars, cylinders)`` where they are at scan time (their ``hit_id`` follow
        the scene's, in :func:`scene_primitives` order)."""
        shape = (self.config.n_beams, self.config.n_azimuth)
        out = RayCast(np.empty(shape), np.empty(shape), np.empty(shape, dtype=np.int64))
        return self._cast_into(out, scene, sensor_pose, movers)

    def _cast_into(self, out: RayCast, scene: Scene, sensor_pose, movers) -> RayCast:
        """:meth:`cast` into the arrays of ``out`` (overwritten)."""
        ox, oy, oz, yaw = _check_sensor_pose(sensor_pose)
        out.range.fill(np.inf)
        out.intensity.fill(0.0)
        out.hit_id.fill(_NO_HIT)
        _cast_kernel(
            self._primitives(scene, movers),
            ox,
            oy,
            oz,
            yaw,
            self._azimuths,
            self._tan_e,
            self._cos_e,
            self.config.max_range,
            out.range,
            out.intensity,
            out.hit_id,
        )
        return out

    def scan(
        self, scene: Scene, sensor_pose, rng: np.random.Generator, movers=((), ())
    ) -> np.ndarray:
        """One revolution: returns, shape (N, 4) float32 ``[x, y, z, intensity]``, sensor frame.

        Sensor frame: x ahead, y left, z up, origin at the sensor (the ground under it is at
        ``z = -mount_height``). Rays with no hit within ``max_range``, hits closer than
        ``min_range`` and dropped-out returns are left out. Noise: Gaussian on the range
        (along the ray) and on the intensity; ``rng`` draws, in this order, the range
        noise, the dropout and the intensity noise of the hit rays. ``movers``: as in
        :meth:`cast`.

        The returned array is new; the ray cast and the noise draws go into buffers the
        sensor keeps from one revolution to the next (allocating them anew made page faults
        the largest cost of a scan), so one sensor must not scan from two threads at once.
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if self._buffers is None:
            self._buffers = _ScanBuffers.allocate(self.config.n_beams, self.config.n_azimuth)
        buf = self._buffers
        cast = self._cast_into(buf.cast, scene, sensor_pose, movers)
        cfg = self.config
        flat_range = cast.range.reshape(-1)
        # inf (no hit) fails the comparison too.
        n = _count_hits(flat_range, cfg.max_range)
        noise_r, u_drop, noise_i = buf.noise_r[:n], buf.u_drop[:n], buf.noise_i[:n]
        if cfg.range_noise_std > 0.0:
            rng.standard_normal(dtype=np.float32, out=noise_r)
            noise_r *= np.float32(cfg.range_noise_std)
        else:
            noise_r.fill(0.0)
        if cfg.dropout > 0.0:
            rng.random(dtype=np.float32, out=u_drop)
        else:
            u_drop.fill(1.0)
        if cfg.intensity_noise_std > 0.0:
            rng.standard_normal(dtype=np.float32, out=noise_i)
            noise_i *= np.float32(cfg.intensity_noise_std)
        else:
            noise_i.fill(0.0)
        return _assemble_points(
            flat_range,
            cast.intensity.reshape(-1),
            cfg.max_range,
            noise_r,
            u_drop,
            noise_i,
            cfg.dropout,
            cfg.min_range,
            self._cos_e,
            self._sin_e,
            self._cos_a,
            self._sin_a,
        )


@dataclass
class _ScanBuffers:
    """What one revolution computes on the way to its points, kept between revolutions."""

    cast: RayCast
    noise_r: np.ndarray
    u_drop: np.ndarray
    noise_i: np.ndarray

    @classmethod
    def allocate(cls, n_beams: int, n_azimuth: int) -> _ScanBuffers:
        shape = (n_beams, n_azimuth)
        n = n_beams * n_azimuth
        return cls(
            RayCast(np.empty(shape), np.empty(shape), np.empty(shape, dtype=np.int64)),
            np.empty(n, dtype=np.float32),
            np.empty(n, dtype=np.float32),
            np.empty(n, dtype=np.float32),
        )


@numba.njit(cache=True)
def _count_hits(flat_range, max_range):
    """The number of rays that hit within ``max_range`` (inf, no hit, fails the test)."""
    n = 0
    for i in range(flat_range.shape[0]):
        if flat_range[i] <= max_range:
            n += 1
    return n


@numba.njit(cache=True)
def _assemble_points(
    flat_range,
    flat_intensity,
    max_range,
    noise_r,
    u_drop,
    noise_i,
    dropout,
    min_range,
    cos_e,
    sin_e,
    cos_a,
    sin_a,
):
    """Noisy points (M, 4) float32 from the flattened (beam, column) grid: the k-th ray that
    hits within ``max_range`` takes the k-th entry of the noise draws.

    The kept rays are counted first and the output allocated at its size: a full-size
    buffer cut down by a copy made two large blocks per scan, whose freeing and refaulting
    cost more than the assembly itself."""
    n_az = cos_a.shape[0]
    m = 0
    k = 0
    for i in range(flat_range.shape[0]):
        r_true = flat_range[i]
        if r_true <= max_range:
            if _kept_return(r_true, noise_r[k], u_drop[k], dropout, min_range):
                m += 1
            k += 1
    out = np.empty((m, 4), dtype=np.float32)
    m = 0
    k = -1
    for i in range(flat_range.shape[0]):
        r_true = flat_range[i]
        if not r_true <= max_range:
            continue
        k += 1
        if not _kept_return(r_true, noise_r[k], u_drop[k], dropout, min_range):
            continue
        r = r_true + noise_r[k]
        b = i // n_az
        j = i - b * n_az
        h = r * cos_e[b]
        out[m, 0] = h * cos_a[j]
        out[m, 1] = h * sin_a[j]
        out[m, 2] = r * sin_e[b]
        out[m, 3] = min(1.0, max(0.0, flat_intensity[i] + noise_i[k]))
        m += 1
    return out


@numba.njit(cache=True, inline="always")
def _kept_return(r_true, noise_r, u_drop, dropout, min_range):
    """Whether a hit ray gives a return: the blind zone acts on the true range, and noise
    cannot bring a hit back (nor make its range non-positive)."""
    if r_true < min_range or u_drop < dropout:
        return False
    return r_true + noise_r > 0.0


def _check_sensor_pose(sensor_pose) -> tuple[float, float, float, float]:
    arr = np.asarray(sensor_pose, dtype=float)
    if arr.shape != (4,) or not np.all(np.isfinite(arr)):
        raise ValueError(
            f"sensor_pose must be a finite (x, y, z, yaw) [m, rad], got {np.asarray(sensor_pose)}"
        )
    if arr[2] <= 0.0:
        raise ValueError(f"sensor_pose z must be above the ground (> 0), got {arr[2]}")
    return float(arr[0]), float(arr[1]), float(arr[2]), float(arr[3])


# ----------------------------------------------------------------------------------------
# Reference caster: one 3-D ray at a time, pure Python
# ----------------------------------------------------------------------------------------


def _ref_box(o, d, prim) -> float:
    """3-D slab test against an oriented box; the entry distance along the ray or inf."""
    _, cx, cy, c, s, hl, hw, z_lo, z_hi, _ = prim
    rx, ry = o[0] - cx, o[1] - cy
    lo = (c * rx + s * ry, -s * rx + c * ry, o[2])
    ld = (c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2])
    bounds = ((-hl, hl), (-hw, hw), (z_lo, z_hi))
    t_near, t_far = -math.inf, math.inf
    for axis in range(3):
        a, b = bounds[axis]
        if ld[axis] == 0.0:
            if not a <= lo[axis] <= b:
                return math.inf
            continue
        t1 = (a - lo[axis]) / ld[axis]
        t2 = (b - lo[axis]) / ld[axis]
        t_near = max(t_near, min(t1, t2))
        t_far = min(t_far, max(t1, t2))
    if t_near > t_far or t_far < 0.0:
        return math.inf
    return max(t_near, 0.0)


def _ref_cylinder(o, d, prim) -> float:
    """Ray against an upright capped cylinder; the entry distance along the ray or inf."""
    _, cx, cy, r, _, _, _, z_lo, z_hi, _ = prim
    fx, fy = o[0] - cx, o[1] - cy
    a = d[0] ** 2 + d[1] ** 2
    t_near, t_far = -math.inf, math.inf
    if a == 0.0:
        if fx * fx + fy * fy > r * r:
            return math.inf
    else:
        b = fx * d[0] + fy * d[1]
        disc = b * b - a * (fx * fx + fy * fy - r * r)
        if disc < 0.0:
            return math.inf
        sq = math.sqrt(disc)
        t_near, t_far = (-b - sq) / a, (-b + sq) / a
    if d[2] == 0.0:
        if not z_lo <= o[2] <= z_hi:
            return math.inf
    else:
        t1, t2 = (z_lo - o[2]) / d[2], (z_hi - o[2]) / d[2]
        t_near = max(t_near, min(t1, t2))
        t_far = min(t_far, max(t1, t2))
    if t_near > t_far or t_far < 0.0:
        return math.inf
    return max(t_near, 0.0)


def _ref_polygon(o, d, prim, vertices) -> float:
    """Ray against an upright polygon prism; the entry distance along the ray or inf.

    The ray's horizontal trace meets each edge where the two 2-D lines cross; between
    consecutive crossings it is inside the outline or not (an even-odd test at the
    midpoint); the first inside stretch that the ray's height interval meets is the hit.
    """
    z_lo, z_hi = prim[7], prim[8]
    n = len(vertices)
    ts = [0.0]
    for i in range(n):
        (ax, ay), (bx, by) = vertices[i], vertices[(i + 1) % n]
        ex, ey = bx - ax, by - ay
        denom = d[0] * ey - d[1] * ex
        if denom == 0.0:
            continue
        wx, wy = ax - o[0], ay - o[1]
        t = (wx * ey - wy * ex) / denom
        w = (wx * d[1] - wy * d[0]) / denom
        if t > 0.0 and 0.0 <= w <= 1.0:
            ts.append(t)
    ts.sort()
    ts.append(math.inf)
    if d[2] == 0.0:
        if not z_lo <= o[2] <= z_hi:
            return math.inf
        z_near, z_far = -math.inf, math.inf
    else:
        t1, t2 = (z_lo - o[2]) / d[2], (z_hi - o[2]) / d[2]
        z_near, z_far = min(t1, t2), max(t1, t2)
    for t_a, t_b in zip(ts[:-1], ts[1:], strict=True):
        mid = t_a + 1.0 if math.isinf(t_b) else (t_a + t_b) / 2.0
        if not _ref_in_polygon(o[0] + mid * d[0], o[1] + mid * d[1], vertices):
            continue
        near, far = max(t_a, z_near), min(t_b, z_far)
        if near <= far:
            return near
    return math.inf


def _ref_in_polygon(px, py, vertices) -> bool:
    """Even-odd test: whether (px, py) lies inside the outline."""
    inside = False
    n = len(vertices)
    for i in range(n):
        (ax, ay), (bx, by) = vertices[i], vertices[(i + 1) % n]
        if (ay > py) != (by > py) and px < ax + (py - ay) * (bx - ax) / (by - ay):
            inside = not inside
    return inside


def _ref_in_rectangle(px, py, prim) -> bool:
    _, cx, cy, c, s, hl, hw = prim[:7]
    u = c * (px - cx) + s * (py - cy)
    v = -s * (px - cx) + c * (py - cy)
    return abs(u) <= hl and abs(v) <= hw


def reference_scan(
    scene: Scene, sensor_pose, config: LidarConfig | None = None, columns=None, movers=((), ())
) -> RayCast:
    """Straightforward caster: every ray against every primitive, one ray at a time.

    ``columns``: indices of the azimuth columns to cast (all by default; the pure-Python
    loop takes seconds for a full revolution). Returns a :class:`RayCast` of shape
    (n_beams, len(columns)), noise-free, with ``hit_id`` in :func:`scene_primitives` order.
    """
    config = config or LidarConfig()
    ox, oy, oz, yaw = _check_sensor_pose(sensor_pose)
    prims = [tuple(row) for row in scene_primitives(scene, movers)]
    outlines = {
        p: [prims[p + 1 + i][1:3] for i in range(int(prim[4]))]
        for p, prim in enumerate(prims)
        if int(prim[0]) == _POLYGON
    }
    azimuths = config.azimuths()
    cols = np.arange(config.n_azimuth) if columns is None else np.asarray(columns, dtype=int)
    elevations = config.elevations()
    shape = (config.n_beams, cols.shape[0])
    ranges = np.full(shape, np.inf)
    intensity = np.zeros(shape)
    hit_id = np.full(shape, _NO_HIT, dtype=np.int64)
    o = (ox, oy, oz)
    for jj, j in enumerate(cols):
        a = yaw + azimuths[j]
        for b, e in enumerate(elevations):
            d = (math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e))
            best, best_i, best_id = math.inf, 0.0, _NO_HIT
            if d[2] < 0.0:
                best, best_i, best_id = -oz / d[2], _ASPHALT, _GROUND_ID
            for p, prim in enumerate(prims):
                kind = int(prim[0])
                if kind == _MARKING or kind == _VERTEX:
                    continue
                if kind == _BOX:
                    t = _ref_box(o, d, prim)
                elif kind == _CYLINDER:
                    t = _ref_cylinder(o, d, prim)
                else:
                    t = _ref_polygon(o, d, prim, outlines[p])
                if t < best:
                    best, best_i, best_id = t, prim[9], p
            if best_id == _GROUND_ID:
                px, py = ox + best * d[0], oy + best * d[1]
                for p, prim in enumerate(prims):
                    if int(prim[0]) == _MARKING and _ref_in_rectangle(px, py, prim):
                        best_i, best_id = prim[9], p
            if best <= config.max_range:
                ranges[b, jj], intensity[b, jj], hit_id[b, jj] = best, best_i, best_id
    return RayCast(ranges, intensity, hit_id)
