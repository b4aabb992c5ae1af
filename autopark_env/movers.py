"""Moving obstacles: a pedestrian crossing the aisle, a car driving along it (numpy only).

A scene's movers (:attr:`autopark_env.scene.Scene.movers`) are drawn by the scene generator
with the rest of the scene (:func:`draw_movers`, from the same generator, after everything
static, so that a config without movers draws the scenes it always drew). What they do
over the episode is :class:`MoverSim`'s: the env steps it every simulation step, with the
ego's footprint, and asks it for their shapes at the current time (for the LiDAR, the
collision test, the ground-truth rectangles and the picture).

Motion models (world frame, x along the aisle, y across it, as in :mod:`.scenarios`):

**Pedestrian** (:class:`PedestrianSpec`): an upright cylinder (radius about 0.3 m, 1.6-1.8 m
tall) that steps out at one edge of the aisle at ``t_start``, walks straight across it at
``speed`` (0.8-1.5 m/s) and steps out at the other edge, where it leaves the scene (it
walks on between the cars there, which the model leaves out). It waits while the ego
drives (faster than :data:`PEDESTRIAN_STANDING`) with its footprint within
:data:`PEDESTRIAN_CAUTION` of it on the side it walks toward (the ego right in front of
it), and walks on once the ego has stopped or cleared that side. It never walks closer
than :data:`PEDESTRIAN_CLEARANCE` to a car that stands: it waits, and after
:data:`PEDESTRIAN_PATIENCE` steps sideways, away from the car, until its way is clear.
Its crossing lies ahead of the ego's start, timed for a car that drives toward it at about
:data:`MEET_SPEED` to meet it (a 'search' start), or within a few metres of the start in
the first seconds (a 'near' start).

**Car** (:class:`MovingCarSpec`): a car of the parked cars' build (a body and a cabin box)
that enters at the far end of the lot at ``t_start`` and drives along the aisle toward the
ego's start, oncoming, :data:`CAR_SIDE_GAP` off the far side of the aisle, at ``speed``
(2-4 m/s); it leaves the scene past the near end. It yields to the ego: whenever the ego's
footprint, grown by :data:`CAR_YIELD_MARGIN`, lies in the strip it would sweep before
stopping (its braking distance at :data:`CAR_DECELERATION` plus :data:`CAR_YIELD_GAP`
ahead of its front), it brakes to a stop and waits; it accelerates
(:data:`CAR_ACCELERATION`) back to its speed once the strip is clear, passing the ego on
the far side of the aisle. Stopped for :data:`CAR_BACKOFF_AFTER` with the ego still in its
way (the ego wants to go where the car stands: a start point in the car's lane), it backs
off along its lane at :data:`CAR_BACKOFF_SPEED` until :data:`CAR_BACKOFF_GAP` more lies
between them, and waits there. It never drives into the ego: a contact is the ego's doing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from autopark_env.geometry import rectangle_polygon
from autopark_env.scene import Cylinder, ParkedCar

__all__ = [
    "MOVER_KINDS",
    "PedestrianSpec",
    "MovingCarSpec",
    "MoverSim",
    "draw_movers",
    "polygons_touch",
    "distance_to_polygon",
    "MEET_SPEED",
]

MOVER_KINDS = ("pedestrian", "car")
"""The kinds of mover a :class:`~autopark_env.scenarios.SceneConfig` may ask for."""
MEET_SPEED = 1.2
"""Speed [m/s] of the car the pedestrian is timed to meet (a car searching at walking pace)."""
PEDESTRIAN_CAUTION = 0.6
"""A pedestrian waits while the ego's footprint is this close to it [m], ahead of it."""
PEDESTRIAN_CLEARANCE = 0.03
"""A pedestrian never walks closer than this to a standing ego [m] ..."""
PEDESTRIAN_PATIENCE = 1.5
"""... it waits, and after this long [s] steps sideways, away from the car, round it."""
PEDESTRIAN_STANDING = 0.1
"""An ego slower than this [m/s] stands: a pedestrian walks on in front of it."""
PEDESTRIAN_INTENSITY = 0.25
"""Reflectivity of clothing."""
CAR_SIDE_GAP = 0.3
"""Gap between the moving car's flank and the far side of the aisle [m]."""
CAR_YIELD_GAP = 2.0
"""Gap the moving car keeps ahead of its front beyond its braking distance [m]."""
CAR_YIELD_MARGIN = 0.3
"""Growth of the ego's footprint in the moving car's yield test [m]."""
CAR_DECELERATION = 3.0
"""Braking of the moving car [m/s^2]."""
CAR_ACCELERATION = 1.5
"""Acceleration of the moving car back to its speed [m/s^2]."""
CAR_BACKOFF_AFTER = 2.0
"""The moving car, stopped this long for the ego, backs off [s] ..."""
CAR_BACKOFF_SPEED = 1.0
"""... at this speed [m/s] ..."""
CAR_BACKOFF_GAP = 5.0
"""... until the ego is this far ahead of its yield strip's end [m] (or it is back where
it entered)."""


@dataclass(frozen=True)
class PedestrianSpec:
    """A pedestrian crossing the aisle along the line ``x`` from ``y_from`` to ``y_to``."""

    x: float
    """Where it crosses, along the aisle [m]."""
    y_from: float
    """Where it steps into the aisle [m]."""
    y_to: float
    """Where it leaves the aisle [m]."""
    speed: float
    """Walking speed [m/s]."""
    t_start: float
    """When it steps into the aisle [s]."""
    radius: float
    """[m]"""
    height: float
    """[m]"""


@dataclass(frozen=True)
class MovingCarSpec:
    """A car driving along the aisle on the line ``y`` from ``x_from`` to ``x_to``."""

    y: float
    """Its lane: the body centre's y [m]."""
    x_from: float
    """Body centre's x where it enters [m]."""
    x_to: float
    """Body centre's x where it leaves [m]."""
    speed: float
    """Cruise speed [m/s]."""
    t_start: float
    """When it enters [s]."""
    body: ParkedCar
    """Its build (length, width, heights, cabin, paint) at the entry pose."""


def _uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def draw_movers(
    rng: np.random.Generator,
    kinds: tuple[str, ...],
    start: tuple[float, float, float],
    start_mode: str,
    vehicle_front: float,
    vehicle_rear: float,
    bounds: tuple[float, float, float, float],
    row_depth: float,
    aisle_width: float,
    draw_car,
) -> tuple:
    """The movers of ``kinds``, in that order, each drawn from ``rng`` in a fixed order.

    ``start``: the ego's rear-axle start pose; ``vehicle_front``, ``vehicle_rear``: rear
    axle to front and rear bumper [m]; ``draw_car(rng, x, y, yaw, length, width)``: the generator's parked car builder.
    """
    out = []
    x0, y0, _ = start
    near_edge, far_edge = row_depth, row_depth + aisle_width
    for kind in kinds:
        if kind == "pedestrian":
            radius = _uniform(rng, 0.25, 0.32)
            height = _uniform(rng, 1.6, 1.8)
            speed = _uniform(rng, 0.8, 1.5)
            from_row = bool(rng.uniform() < 0.5)
            a, b = near_edge + radius, far_edge - radius
            y_from, y_to = (a, b) if from_row else (b, a)
            front = x0 + vehicle_front
            if start_mode == "search":
                x = front + _uniform(rng, 6.0, 14.0)
                meet = (x - front) / MEET_SPEED
            else:  # ahead of the car or behind it, clear of its footprint
                ahead = bool(rng.uniform() < 0.5)
                if ahead:
                    x = front + _uniform(rng, 1.0, 8.0)
                else:
                    x = x0 - vehicle_rear - _uniform(rng, 1.0, 5.0)
                meet = _uniform(rng, 1.0, 6.0)
            walk = abs(y0 - y_from) / speed
            t_start = max(0.0, meet - walk + _uniform(rng, -2.0, 2.0))
            out.append(PedestrianSpec(x, y_from, y_to, speed, t_start, radius, height))
        else:
            length, width = _uniform(rng, 3.8, 5.0), _uniform(rng, 1.65, 1.95)
            speed = _uniform(rng, 2.0, 4.0)
            t_start = _uniform(rng, 0.0, 25.0)
            y = far_edge - CAR_SIDE_GAP - width / 2
            x_from, x_to = bounds[1] + length, bounds[0] - length
            body = draw_car(rng, x_from, y, math.pi, length, width)
            out.append(MovingCarSpec(y, x_from, x_to, speed, t_start, body))
    return tuple(out)


def polygons_touch(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two convex polygons (n, 2), (m, 2) overlap or touch (separating axes)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
        pa, pb = a @ normals.T, b @ normals.T
        if np.any((pa.max(axis=0) < pb.min(axis=0)) | (pb.max(axis=0) < pa.min(axis=0))):
            return False
    return True


def _grown(polygon: np.ndarray, margin: float) -> np.ndarray:
    """A convex polygon pushed out from its centroid by ``margin`` along each vertex's
    direction (enough for the yield and caution tests, which are not contact tests)."""
    c = polygon.mean(axis=0)
    d = polygon - c
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return polygon + margin * math.sqrt(2.0) * d / np.maximum(n, 1e-9)


def distance_to_polygon(px: float, py: float, polygon: np.ndarray) -> float:
    """Distance from (px, py) to a convex polygon's boundary (0 inside)."""
    p = np.array([px, py])
    a, b = polygon, np.roll(polygon, -1, axis=0)
    ab = b - a
    t = np.clip(
        np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1
    )
    closest = a + t[:, None] * ab
    d = float(np.min(np.hypot(*(closest - p).T)))
    cross = ab[:, 0] * (p[1] - a[:, 1]) - ab[:, 1] * (p[0] - a[:, 0])
    inside = np.all(cross >= 0) or np.all(cross <= 0)
    return 0.0 if inside else d


class MoverSim:
    """The movers of one episode over time (see the module docstring for their behaviour).

    Parameters
    ----------
    specs : tuple of PedestrianSpec and MovingCarSpec
        The scene's movers.
    """

    def __init__(self, specs: tuple) -> None:
        self.specs = tuple(specs)
        self.time = 0.0
        # Pedestrian: walked distance; car: x of the body centre and speed.
        self._progress = [0.0 for _ in self.specs]
        self._speed = [s.speed if isinstance(s, MovingCarSpec) else 0.0 for s in self.specs]
        self._done = [False for _ in self.specs]
        self._waited = [0.0 for _ in self.specs]
        self._blocked = [0.0 for _ in self.specs]
        self._sidestep = [0.0 for _ in self.specs]

    def step(self, dt: float, ego_polygon: np.ndarray, ego_speed: float = 0.0) -> None:
        """Advance every mover by ``dt`` [s]; ``ego_polygon`` (4, 2): the ego's footprint,
        ``ego_speed`` its speed [m/s]."""
        self.time += dt
        for i, spec in enumerate(self.specs):
            if self._done[i] or self.time < spec.t_start:
                continue
            if isinstance(spec, PedestrianSpec):
                self._walk(i, spec, dt, ego_polygon, ego_speed)
            else:
                self._drive(i, spec, dt, ego_polygon)

    def _walk(self, i: int, spec: PedestrianSpec, dt: float, ego: np.ndarray, speed) -> None:
        total = abs(spec.y_to - spec.y_from)
        direction = math.copysign(1.0, spec.y_to - spec.y_from)
        x = spec.x + self._sidestep[i]
        y = spec.y_from + direction * self._progress[i]
        step = max(spec.speed * dt, 0.05)
        gap = distance_to_polygon(x, y, ego) - spec.radius
        ahead = bool(np.any((ego[:, 1] - y) * direction > 0.0))
        if abs(speed) > PEDESTRIAN_STANDING:
            # The ego drives right in front (within the caution distance, on the side
            # walked toward): wait.
            if gap <= PEDESTRIAN_CAUTION and ahead:
                self._blocked[i] = 0.0
                return
        else:
            # In front of a car that stands it walks on, but never into it: where its next
            # step comes closer than the clearance, it waits, and after a while steps
            # sideways, away from the car, to walk round it.
            next_gap = distance_to_polygon(x, y + direction * step, ego) - spec.radius
            if next_gap <= PEDESTRIAN_CLEARANCE and next_gap < gap:
                self._blocked[i] += dt
                if self._blocked[i] > PEDESTRIAN_PATIENCE:
                    side = 1.0 if x >= float(ego[:, 0].mean()) else -1.0
                    self._sidestep[i] += side * spec.speed * dt
                return
        self._blocked[i] = 0.0
        self._progress[i] = min(total, self._progress[i] + spec.speed * dt)
        if self._progress[i] >= total:
            self._done[i] = True

    def _drive(self, i: int, spec: MovingCarSpec, dt: float, ego: np.ndarray) -> None:
        direction = math.copysign(1.0, spec.x_to - spec.x_from)
        x = spec.x_from + direction * self._progress[i]
        v = self._speed[i]
        length, width = spec.body.length, spec.body.width
        backing = self._waited[i] >= CAR_BACKOFF_AFTER
        reach = v * v / (2.0 * CAR_DECELERATION) + CAR_YIELD_GAP
        if backing:
            reach += CAR_BACKOFF_GAP
        # The strip swept before stopping: from its rear to ``reach`` past its front.
        cx = x + direction * reach / 2.0
        strip = rectangle_polygon(cx, spec.y, 0.0, length + reach, width)
        if polygons_touch(strip, _grown(ego, CAR_YIELD_MARGIN)):
            if v > 0.0:
                v = max(0.0, v - CAR_DECELERATION * dt)
            elif backing:
                self._progress[i] = max(0.0, self._progress[i] - CAR_BACKOFF_SPEED * dt)
            else:
                self._waited[i] += dt
        elif backing:
            self._waited[i] = CAR_BACKOFF_AFTER  # backed off: wait there while the ego is near
            if not polygons_touch(
                rectangle_polygon(
                    x + direction * (reach + CAR_BACKOFF_GAP) / 2.0,
                    spec.y,
                    0.0,
                    length + reach + CAR_BACKOFF_GAP,
                    width,
                ),
                _grown(ego, CAR_YIELD_MARGIN),
            ):
                self._waited[i] = 0.0  # the ego has gone: drive on
        else:
            self._waited[i] = 0.0
            v = min(spec.speed, v + CAR_ACCELERATION * dt)
        self._speed[i] = v
        self._progress[i] += v * dt
        if self._progress[i] >= abs(spec.x_to - spec.x_from):
            self._done[i] = True

    def shapes(self) -> tuple[list[ParkedCar], list[Cylinder]]:
        """The movers in the scene now: cars (as :class:`ParkedCar` at their pose) and
        pedestrians (as :class:`Cylinder`); the ones not yet in or already gone left out."""
        cars, people = [], []
        for i, spec in enumerate(self.specs):
            if self._done[i] or self.time < spec.t_start:
                continue
            if isinstance(spec, PedestrianSpec):
                direction = math.copysign(1.0, spec.y_to - spec.y_from)
                y = spec.y_from + direction * self._progress[i]
                people.append(
                    Cylinder(
                        spec.x + self._sidestep[i],
                        y,
                        spec.radius,
                        0.0,
                        spec.height,
                        "pedestrian",
                        PEDESTRIAN_INTENSITY,
                    )
                )
            else:
                direction = math.copysign(1.0, spec.x_to - spec.x_from)
                x = spec.x_from + direction * self._progress[i]
                cars.append(replace(spec.body, x=x))
        return cars, people

    def polygons(self) -> list[np.ndarray]:
        """Ground outlines of the movers in the scene now, each (n, 2) [m]."""
        cars, people = self.shapes()
        return [c.polygon() for c in cars] + [p.polygon() for p in people]

    def rectangles(self) -> np.ndarray:
        """``(cx, cy, yaw, length, width)`` of the movers in the scene now, shape (k, 5)."""
        cars, people = self.shapes()
        rows = [(c.x, c.y, c.yaw, c.length, c.width) for c in cars]
        rows += [(p.x, p.y, 0.0, 2 * p.radius, 2 * p.radius) for p in people]
        return np.array(rows, dtype=float).reshape(-1, 5)

    def touches(self, ego_polygon: np.ndarray) -> bool:
        """Whether the ego's footprint (4, 2) touches a mover now."""
        return any(polygons_touch(ego_polygon, p) for p in self.polygons())
