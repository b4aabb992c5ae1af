"""What the planners may not touch: the map's rectangles, the kerb, the part of the lot seen."""

from __future__ import annotations

import numpy as np

from agents.policies.expert.config import ExpertConfig
from agents.policies.expert.episode import Episode
from agents.policies.expert.lidar_map import LidarMap
from agents.policies.expert.slot_estimate import SlotEstimate, aisle_far_side
from autopark_env.geometry import rectangle_polygon

__all__ = ["planning_obstacles", "planning_bounds", "collides"]


def planning_obstacles(
    lidar_map: LidarMap, estimate: SlotEstimate, cfg: ExpertConfig
) -> list[np.ndarray]:
    """Polygons (4, 2) [m]: every rectangle of the map grown by ``obstacle_inflation`` on
    each side, and the kerb (80 m long, ``kerb_depth`` deep behind its face) when seen."""
    rects = lidar_map.rectangles().copy()
    rects[:, 3:5] += 2.0 * cfg.obstacle_inflation
    polys = [rectangle_polygon(*r) for r in rects]
    if estimate.kerb_seen:
        row = estimate.row
        u0 = float(row.to_row(np.array([estimate.slot.x, estimate.slot.y]))[0])
        centre = row.to_world(np.array([u0, -cfg.kerb_depth / 2]))
        polys.append(rectangle_polygon(centre[0], centre[1], row.yaw, 80.0, cfg.kerb_depth))
    return polys


def planning_bounds(
    lidar_map: LidarMap, estimate: SlotEstimate, cfg: ExpertConfig, standing=None
) -> tuple[float, float, float, float]:
    """The part of the lot seen ``(x_min, x_max, y_min, y_max)`` [m]: ``plan_half_length``
    along the row either side of the slot, from behind the kerb to the near face of whatever
    stands across the aisle, and at least past ``standing`` (the car's footprint (4, 2) now,
    if given: where it stands is free, even when a car that stopped in the aisle beside it
    is taken for the far side).

    The planners get it as their bounds, so that no path leaves the aisle for space the
    LiDAR never saw (axis-aligned box around that row-frame rectangle).
    """
    row = estimate.row
    u0 = float(row.to_row(np.array([estimate.slot.x, estimate.slot.y]))[0])
    far = _aisle_far_side(lidar_map.rectangles(), estimate, u0, cfg)
    if standing is not None:
        far = max(far, float(row.to_row(np.asarray(standing))[:, 1].max()) + 0.05)
    h = cfg.plan_half_length
    box = row.to_world(
        np.array(
            [[u0 - h, -cfg.kerb_depth], [u0 + h, -cfg.kerb_depth], [u0 - h, far], [u0 + h, far]]
        )
    )
    return (
        float(box[:, 0].min()),
        float(box[:, 0].max()),
        float(box[:, 1].min()),
        float(box[:, 1].max()),
    )


def _aisle_far_side(rects: np.ndarray, estimate: SlotEstimate, u0: float, cfg: ExpertConfig):
    """Row-frame ``v`` [m] of the nearest face across the aisle from the slot at ``u0``
    (:func:`~.slot_estimate.aisle_far_side`), else the slot's depth plus ``default_aisle``."""
    top = estimate.slot.depth
    far = aisle_far_side(rects, estimate.row, u0, top, cfg.plan_half_length)
    return top + cfg.default_aisle if far is None else min(far, top + cfg.default_aisle)


def collides(ep: Episode, poses: np.ndarray) -> bool:
    """Whether the car's body on any of ``poses`` (N, 3) touches a planning obstacle."""
    from planners.collision import CollisionChecker

    if ep.estimate is None:
        return False
    obstacles = planning_obstacles(ep.map, ep.estimate, ep.setup.config)
    if not obstacles:
        return False
    checker = CollisionChecker(obstacles, ep.setup.vehicle)
    return bool(checker.path_collides(np.asarray(poses, dtype=float)))
