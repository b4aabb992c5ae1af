"""The static world of one episode: parked cars, kerbs, walls, trees, poles, markings, slot.

Pure data (numpy only). The generator lives in :mod:`autopark_env.scenarios`; the
LiDAR reads the 3-D shapes, the collision checker and the planners the 2-D outlines.

World frame: x along the aisle (the direction the car searches in), y to the left. The
parked row lies at ``0 < y < row_depth`` with its kerb face at ``y = 0``; the aisle above it.
A TPCAP case (:func:`autopark_env.tpcap_case.case_scene`) is a scene of another kind: only
polygon obstacles (:class:`PolygonObstacle`) in the case's own frame, no row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autopark_env.config_utils import check_range
from autopark_env.geometry import as_polygon, rectangle_polygon

__all__ = [
    "ParkedCar",
    "Box",
    "Cylinder",
    "PolygonObstacle",
    "Slot",
    "Scene",
    "INTENSITY",
]

INTENSITY = {
    "asphalt": 0.08,
    "marking": 0.85,
    "kerb": 0.30,
    "wall": 0.35,
    "bark": 0.15,
    "foliage": 0.12,
    "metal": 0.55,
}
"""Reflectivity in [0, 1] of each surface; car paint is drawn per car."""


@dataclass(frozen=True)
class ParkedCar:
    """A parked car: a body box with a cabin box on top, raised above the ground.

    All lengths in metres; (x, y, yaw) is the body centre on the ground.
    """

    x: float
    y: float
    yaw: float
    length: float
    width: float
    height: float
    """Roof height above the ground [m]."""
    body_height: float
    """Height of the bonnet / belt line: top of the lower body box [m]."""
    clearance: float
    """Ground clearance: bottom of the body box [m]; rays pass under it."""
    cabin_length: float
    """Length of the cabin (glasshouse) box [m]."""
    cabin_offset: float
    """Offset of the cabin centre behind the body centre, along the car [m]."""
    paint: float
    """Reflectivity of the paint in [0, 1]."""

    def polygon(self) -> np.ndarray:
        """Ground outline, shape (4, 2) [m]."""
        return rectangle_polygon(self.x, self.y, self.yaw, self.length, self.width)


@dataclass(frozen=True)
class Box:
    """An upright box: kerb, wall, or (``height == 0``) a painted marking on the ground."""

    x: float
    y: float
    yaw: float
    length: float
    width: float
    height: float
    kind: str
    """'kerb', 'wall' or 'marking'."""
    intensity: float

    def polygon(self) -> np.ndarray:
        return rectangle_polygon(self.x, self.y, self.yaw, self.length, self.width)


@dataclass(frozen=True)
class Cylinder:
    """An upright cylinder between ``z_min`` and ``z_max``: a pole, a tree trunk or crown."""

    x: float
    y: float
    radius: float
    z_min: float
    z_max: float
    kind: str
    """'pole', 'trunk' or 'crown'."""
    intensity: float

    def polygon(self, n: int = 12) -> np.ndarray:
        """Ground outline as a regular polygon that contains the circle, shape (n, 2)."""
        r = self.radius / math.cos(math.pi / n)
        a = np.arange(n) * 2.0 * math.pi / n
        return np.stack([self.x + r * np.cos(a), self.y + r * np.sin(a)], axis=1)


@dataclass(frozen=True)
class PolygonObstacle:
    """An obstacle given by its ground outline: any simple polygon (a TPCAP case's).

    It collides as its exact outline (:mod:`autopark_env.collision` cuts a non-convex one
    into triangles); the ground-truth observation shows it as ``rectangle``. The LiDAR sees
    it as an upright prism over the outline, from the ground to ``height``, reflecting
    ``intensity`` (:func:`autopark_env.lidar.scene_primitives`). Validated on construction:
    a degenerate or self-crossing outline, a height that is not positive or an intensity
    outside [0, 1] raises ``ValueError``.
    """

    vertices: tuple[tuple[float, float], ...]
    """The outline's vertices (x, y) [m], either winding, convex or not."""
    rectangle: tuple[float, float, float, float, float]
    """Its minimum-area bounding rectangle ``(cx, cy, yaw, length, width)`` [m, m, rad, m,
    m]: the rectangle of the observation. For a non-convex outline it covers the hollows."""
    height: float = 1.5
    """Top of the prism the LiDAR sees [m]. A TPCAP case gives no heights; 1.5 m is a parked
    car's roof (the generated scenes' parked cars are 1.40-1.70 m tall), below the 2 m
    sensor, so the downward beams see the top face as they see a car's roof."""
    intensity: float = INTENSITY["wall"]
    """Reflectivity of the prism's faces in [0, 1] (a wall's: the renderer draws these
    obstacles as walls)."""

    def __post_init__(self) -> None:
        as_polygon(self.vertices, f"PolygonObstacle vertices {list(self.vertices)}")
        height = check_range("PolygonObstacle.height", self.height, 0.0, 100.0, low_inclusive=False)
        intensity = check_range("PolygonObstacle.intensity", self.intensity, 0.0, 1.0)
        object.__setattr__(self, "height", height)
        object.__setattr__(self, "intensity", intensity)

    def polygon(self) -> np.ndarray:
        """Ground outline, shape (n, 2) [m]."""
        return np.array(self.vertices, dtype=float)


@dataclass(frozen=True)
class Slot:
    """A free parking space, centred at ``(x, y)``, ``length`` along the row (``yaw``) and
    ``depth`` across it.

    For a parallel slot that is the paper's W_p (eq 2) and L_p (eq 1); for a perpendicular
    slot the paper's W_p1 (eq 6) is our ``length`` and L_p1 (eq 5) our ``depth``. Both are
    rectangles.

    An angled (echelon) bay, kind 'angled', is the parallelogram between its two sides
    (lines, or the facing sides of its neighbours), which run at ``angle`` to the row, the
    kerb and the row's aisle edge: ``length`` is measured along the row (between the sides),
    ``depth`` across it (kerb to aisle edge), and ``angle`` is the direction of the bay's
    axis out of the bay, toward the aisle, from the row direction, in (0, pi) (pi / 2 would
    be a perpendicular bay). Across the car the bay is ``length * sin(angle)`` wide. A point at ``(u, v)`` from the centre (along, across the row) lies in
    it when ``|u - v cot(angle)| <= length / 2`` and ``|v| <= depth / 2``.
    """

    x: float
    y: float
    yaw: float
    """Direction of the row (the aisle's driving direction) [rad]."""
    length: float
    depth: float
    kind: str
    """'parallel', 'perpendicular' or 'angled'; 'tpcap': a case has no slot, this is the
    car's footprint at the case's goal."""
    angle: float | None = None
    """Angled bays only: the bay's axis (out of the bay) from the row direction [rad], in
    (0, pi); None for the other kinds."""

    @property
    def shear(self) -> float:
        """``cot(angle)`` for an angled bay (how far its sides run along the row per metre
        across it), else 0."""
        return 0.0 if self.angle is None else math.cos(self.angle) / math.sin(self.angle)

    def polygon(self) -> np.ndarray:
        """Outline, shape (4, 2) [m]: a rectangle, or an angled bay's parallelogram."""
        if self.angle is None:
            return rectangle_polygon(self.x, self.y, self.yaw, self.length, self.depth)
        h, d, k = self.length / 2, self.depth / 2, self.shear
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        uv = np.array([(-h - k * d, -d), (h - k * d, -d), (h + k * d, d), (-h + k * d, d)])
        return np.column_stack(
            [self.x + c * uv[:, 0] - s * uv[:, 1], self.y + s * uv[:, 0] + c * uv[:, 1]]
        )

    def as_dict(self) -> dict:
        out = {
            "center": (self.x, self.y, self.yaw),
            "length": self.length,
            "depth": self.depth,
            "kind": self.kind,
        }
        if self.angle is not None:
            out["angle"] = self.angle
        return out


@dataclass(frozen=True)
class Scene:
    """Everything static in one episode, the movers' specs, the start and goal poses of the ego car."""

    kind: str
    cars: tuple[ParkedCar, ...]
    boxes: tuple[Box, ...]
    cylinders: tuple[Cylinder, ...]
    slot: Slot
    goal: tuple[float, float, float]
    """Rear-axle pose of the ego car parked in the middle of the slot."""
    start: tuple[float, float, float]
    """Rear-axle pose of the ego car at reset."""
    bounds: tuple[float, float, float, float]
    """Drivable area (x_min, x_max, y_min, y_max) [m]; outside it the episode ends."""
    row_depth: float
    """Depth of the parked row from the kerb face [m]; the aisle starts above it (NaN: the
    scene has no row, a TPCAP case)."""
    aisle_width: float
    """Clear width of the aisle between the row and the obstacles opposite [m] (NaN: no row)."""
    polygon_obstacles: tuple[PolygonObstacle, ...] = ()
    """Obstacles known only by their outline (a TPCAP case's)."""
    movers: tuple = ()
    """Moving obstacles (:mod:`autopark_env.movers` specs: a pedestrian, a car), drawn with
    the scene; not part of the static outlines and rectangles below (the env moves them
    and tests them apart)."""
    near_start: tuple[float, float, float] | None = None
    """The nominal ``start="near"`` pose (rear axle, heading along the aisle), the centre of
    the near starts' draws whatever the start mode; None where the scene has no aisle (a
    TPCAP case). A teacher driving from a search start hands over to its planner there
    (:class:`agents.policies.teacher.ReplanningLabeller`)."""
    _polygons: list = field(default=None, repr=False, compare=False)

    def obstacle_polygons(self, max_height: float = 1.5) -> list[np.ndarray]:
        """Ground outlines of everything a car body can hit, each (N, 2) [m].

        Markings are flat and tree crowns start above ``max_height``, so neither counts;
        polygon obstacles always count (they stand on the ground).
        """
        if self._polygons is None:
            polys = [c.polygon() for c in self.cars]
            polys += [b.polygon() for b in self.boxes if b.kind != "marking"]
            polys += [c.polygon() for c in self.cylinders if c.z_min < max_height]
            polys += [p.polygon() for p in self.polygon_obstacles]
            object.__setattr__(self, "_polygons", polys)
        return self._polygons

    def obstacle_rectangles(self) -> np.ndarray:
        """Oriented rectangles ``(cx, cy, yaw, length, width)``, shape (K, 5), of every obstacle.

        Cylinders appear as squares of side 2r, polygon obstacles as their minimum-area
        bounding rectangle; markings and crowns are left out.
        """
        rows = [(c.x, c.y, c.yaw, c.length, c.width) for c in self.cars]
        rows += [(b.x, b.y, b.yaw, b.length, b.width) for b in self.boxes if b.kind != "marking"]
        rows += [
            (c.x, c.y, 0.0, 2 * c.radius, 2 * c.radius) for c in self.cylinders if c.kind != "crown"
        ]
        rows += [p.rectangle for p in self.polygon_obstacles]
        return np.array(rows, dtype=float).reshape(-1, 5)
