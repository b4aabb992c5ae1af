"""The planning seam: a problem in, a plan out. Knows nothing of Gymnasium."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from autopark_env.geometry import as_polygon, as_pose
from autopark_env.vehicle_params import VehicleParams

__all__ = ["PlanningProblem", "Plan"]


@dataclass(frozen=True)
class PlanningProblem:
    """Park a car from ``start`` to ``goal`` among polygonal obstacles.

    Parameters
    ----------
    start, goal : array, shape (3,)
        Rear-axle poses ``(x, y, yaw)`` [m, m, rad]; yaw is wrapped to (-pi, pi].
    obstacles : list of array, shape (n_i, 3 <= n_i, 2) [m]
        Polygon vertices, either winding, convex or not, checked by
        :func:`autopark_env.geometry.as_polygon`: consecutive repeats are dropped; a
        polygon without area or whose edges cross raises ``ValueError``.
    vehicle : VehicleParams
    bounds : (x_min, x_max, y_min, y_max) or None
        Area the car body must stay inside; None: the obstacles' bounding box grown by
        15 m, together with start and goal.
    """

    start: np.ndarray
    goal: np.ndarray
    obstacles: tuple
    vehicle: VehicleParams
    bounds: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", as_pose(self.start, "start"))
        object.__setattr__(self, "goal", as_pose(self.goal, "goal"))
        if not isinstance(self.vehicle, VehicleParams):
            raise ValueError(f"vehicle must be a VehicleParams, got {type(self.vehicle).__name__}")
        try:
            obstacles = list(self.obstacles)
        except TypeError:
            raise ValueError(
                f"obstacles must be a sequence of (N, 2) polygons, got {type(self.obstacles).__name__}"
            ) from None
        polys = []
        for i, poly in enumerate(obstacles):
            arr = as_polygon(poly, f"obstacles[{i}]")
            arr.setflags(write=False)
            polys.append(arr)
        object.__setattr__(self, "obstacles", tuple(polys))
        if self.bounds is None:
            pts = [self.start[None, :2], self.goal[None, :2]] + list(polys)
            allpts = np.concatenate(pts, axis=0)
            lo, hi = allpts.min(axis=0) - 15.0, allpts.max(axis=0) + 15.0
            bounds = (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
        else:
            try:
                bounds = tuple(float(b) for b in self.bounds)
            except (TypeError, ValueError):
                raise ValueError(
                    f"bounds must be (x_min, x_max, y_min, y_max), got {self.bounds!r}"
                ) from None
            if len(bounds) != 4 or not np.all(np.isfinite(bounds)):
                raise ValueError(f"bounds must be 4 finite numbers, got {self.bounds!r}")
            if bounds[0] >= bounds[1] or bounds[2] >= bounds[3]:
                raise ValueError(f"bounds must have x_min < x_max and y_min < y_max, got {bounds}")
        object.__setattr__(self, "bounds", bounds)


@dataclass
class Plan:
    """A planner's answer.

    ``poses`` (N, 3) are rear-axle poses spaced along the path; ``directions`` (N,) the
    gear at each pose (+1 forward, -1 reverse); a change of sign is a cusp. On failure
    ``success`` is False, ``reason`` says why and the arrays are empty.
    """

    success: bool
    poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    directions: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    planning_time_s: float = 0.0
    reason: str = ""
    stats: dict = field(default_factory=dict)
    """Planner-specific counters, e.g. ``nodes_expanded``, ``collision_checks``."""

    @property
    def path_length(self) -> float:
        """Length of the rear-axle path [m]."""
        if len(self.poses) < 2:
            return 0.0
        return float(np.sum(np.hypot(*np.diff(self.poses[:, :2], axis=0).T)))

    @property
    def gear_shifts(self) -> int:
        """Number of changes of driving direction along the path."""
        if len(self.directions) < 2:
            return 0
        return int(np.count_nonzero(np.diff(self.directions) != 0))

    @classmethod
    def failure(cls, reason: str, planning_time_s: float = 0.0, **stats) -> Plan:
        return cls(success=False, reason=reason, planning_time_s=planning_time_s, stats=stats)
