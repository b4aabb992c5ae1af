"""Top-down pygame rendering of a parking scene (pygame imported lazily).

The env hands the renderer a :class:`Snapshot` of what to draw; the renderer knows nothing
of the env. Draws the lot (asphalt, sidewalk, kerb, walls, markings), the parked cars (body, cabin,
wheels), trees and poles, the free slot and the goal footprint, the ego car with its
steered front wheels, its trail, and the path an agent handed to ``set_display_path``;
with LiDAR perception also the perceived rectangles and the detected slot (yellow). A scene
without a row (a TPCAP case) is drawn as its polygon obstacles, filled, and the view fits
them with the start and the goal. World frame: x to the right, y up on the screen.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from autopark_env.config import EnvConfig
from autopark_env.geometry import rectangle_polygon
from autopark_env.scene import Slot

if TYPE_CHECKING:
    from autopark_env.ego_vehicle import EgoVehicle
    from autopark_env.scene import Scene

__all__ = ["Renderer", "Snapshot"]

ASPHALT = (72, 74, 78)
SIDEWALK = (168, 166, 158)
KERB = (214, 212, 204)
WALL = (128, 112, 96)
OUTLINE_OBSTACLE = (150, 96, 84)
MARKING = (236, 236, 230)
SLOT = (90, 210, 120)
GOAL = (120, 220, 255)
EGO = (40, 110, 230)
TRAIL = (255, 170, 40)
PATH = (235, 70, 200)
PERCEIVED = (255, 230, 0)
TRUNK = (110, 78, 50)
CROWN = (46, 130, 60, 150)
POLE = (40, 40, 44)
TYRE = (20, 20, 20)
GLASS = (40, 52, 66)
MOVER = (230, 60, 50)
PALETTE = [
    (180, 40, 40),
    (220, 220, 225),
    (30, 30, 34),
    (140, 145, 150),
    (40, 70, 130),
    (200, 170, 60),
    (90, 120, 80),
    (150, 60, 30),
    (100, 100, 160),
    (235, 235, 235),
]


@dataclass(frozen=True)
class Snapshot:
    """What the renderer draws at one instant; the env builds one per ``render()``."""

    scene: Scene
    """The lot: boxes, parked cars, cylinders, the free slot and the goal pose."""
    vehicle: EgoVehicle
    """The ego car (body centre, yaw, steering angle, speed, params)."""
    time: float
    """Episode time [s]."""
    info: Mapping[str, Any]
    """The env's step info; the HUD shows its errors, collision and success."""
    trail: Sequence[tuple[float, float]] = ()
    """Past positions (x, y) [m] of the ego, oldest first."""
    display_path: np.ndarray | None = None
    """An agent's path, rear-axle poses, shape (N, 3) [m, m, rad], or None."""
    perceived_rectangles: np.ndarray | None = None
    """Perceived obstacles (x, y, yaw, length, width), shape (M, 5) [m, rad], world frame;
    None where perception is ground truth (nothing perceived to draw)."""
    detected_slot: Mapping[str, Any] | None = None
    """The slot the LiDAR perception found (``center``, ``length``, ``depth``), or None."""
    movers: tuple = ((), ())
    """The moving obstacles now: cars (``ParkedCar``) and pedestrians (``Cylinder``)."""


def _shade(color, factor: float):
    return tuple(max(0, min(255, int(c * factor))) for c in color[:3])


def _has_row(scene: Scene) -> bool:
    """Whether the scene is a generated lot (a kerb-side row), not a TPCAP case."""
    return math.isfinite(scene.row_depth)


class Renderer:
    """Draw an env's state to an image (``rgb_array``) or a window (``human``)."""

    def __init__(self, config: EnvConfig, render_mode: str) -> None:
        if render_mode == "rgb_array" and not os.environ.get("DISPLAY"):
            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame

        self.pygame = pygame
        self.mode = render_mode
        self.size = (config.screen_width, config.screen_height)
        # Only what drawing needs: pygame.init() would also open the audio device.
        pygame.display.init()
        pygame.font.init()
        self.window = None
        self.clock = None
        if render_mode == "human":
            self.window = pygame.display.set_mode(self.size)
            pygame.display.set_caption("autopark")
            self.clock = pygame.time.Clock()
        self.surface = pygame.Surface(self.size)
        self.overlay = pygame.Surface(self.size, pygame.SRCALPHA)
        try:
            self.font = pygame.font.Font(None, 20)
        except Exception:  # a pygame build without font support: no HUD
            self.font = None
        self._view_scene = None
        self._fps = config.policy_frequency
        self._vehicle_params = config.vehicle

    # View -----------------------------------------------------------------------------
    def _fit_view(self, scene: Scene) -> None:
        if _has_row(scene):
            row = [c for c in scene.cars if c.y < scene.row_depth]
            xs = [float(c.polygon()[:, 0].min()) for c in row] + [
                float(c.polygon()[:, 0].max()) for c in row
            ]
            xs += [scene.start[0] - 3.0, scene.start[0] + 6.0, scene.goal[0]]
            x0, x1 = min(xs) - 3.0, max(xs) + 3.0
            y0 = -4.0
            y1 = scene.row_depth + scene.aisle_width + 3.0
        else:
            pts = np.concatenate(
                [np.array([scene.start[:2], scene.goal[:2]])]
                + [p.polygon() for p in scene.polygon_obstacles]
            )
            (x0, y0), (x1, y1) = pts.min(axis=0) - 3.0, pts.max(axis=0) + 3.0
        w, h = self.size
        self.scale = min(w / (x1 - x0), h / (y1 - y0))
        # Centre the fitted region on the screen.
        self.x0 = (x0 + x1) / 2.0 - w / (2.0 * self.scale)
        self.y0 = (y0 + y1) / 2.0 - h / (2.0 * self.scale)
        self._view_scene = scene

    def _px(self, pts) -> list[tuple[float, float]]:
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        h = self.size[1]
        sx = (pts[:, 0] - self.x0) * self.scale
        sy = h - (pts[:, 1] - self.y0) * self.scale
        return list(zip(sx.tolist(), sy.tolist(), strict=True))

    def _poly(self, surface, color, pts, width: int = 0) -> None:
        self.pygame.draw.polygon(surface, color, self._px(pts), width)

    # Drawing --------------------------------------------------------------------------
    def _draw_car(
        self,
        x,
        y,
        yaw,
        length,
        width,
        color,
        cabin_length=None,
        cabin_offset=0.0,
        steer=0.0,
        wheelbase=None,
        outline=(15, 15, 15),
    ) -> None:
        """A car seen from above: wheels, body, glasshouse; (x, y) is the body centre."""
        pg = self.pygame
        c, s = math.cos(yaw), math.sin(yaw)
        wb = wheelbase if wheelbase is not None else 0.6 * length
        tyre_l, tyre_w = min(0.65, 0.16 * length), min(0.24, 0.13 * width)
        for ax, steered in ((wb / 2.0, True), (-wb / 2.0, False)):
            for side in (-1.0, 1.0):
                u, v = ax, side * (width / 2.0 - tyre_w * 0.3)
                cx, cy = x + c * u - s * v, y + s * u + c * v
                ang = yaw + (steer if steered else 0.0)
                self._poly(self.surface, TYRE, rectangle_polygon(cx, cy, ang, tyre_l, tyre_w))
        body = rectangle_polygon(x, y, yaw, length, width)
        self._poly(self.surface, color, body)
        # Bonnet and boot, slightly darker than the roof, make the car read as a car.
        cabin_length = cabin_length or 0.5 * length
        cx, cy = x - c * cabin_offset, y - s * cabin_offset
        glass = rectangle_polygon(cx, cy, yaw, cabin_length, 0.85 * width)
        self._poly(self.surface, GLASS, glass)
        roof = rectangle_polygon(
            cx - c * 0.05 * cabin_length,
            cy - s * 0.05 * cabin_length,
            yaw,
            0.6 * cabin_length,
            0.72 * width,
        )
        self._poly(self.surface, _shade(color, 0.85), roof)
        self._poly(self.surface, outline, body, 1)
        # Headlights at the front corners.
        for side in (-1.0, 1.0):
            u, v = length / 2.0 - 0.12, side * (width / 2.0 - 0.25)
            hx, hy = x + c * u - s * v, y + s * u + c * v
            pg.draw.circle(
                self.surface, (250, 240, 200), self._px((hx, hy))[0], max(1, int(0.1 * self.scale))
            )

    def _draw_static(self, scene: Scene) -> None:
        pg = self.pygame
        surf = self.surface
        surf.fill(ASPHALT)
        if _has_row(scene):
            x_far0, x_far1 = self.x0 - 100.0, self.x0 + 1000.0
            self._poly(
                surf, SIDEWALK, [(x_far0, -0.3), (x_far1, -0.3), (x_far1, -50.0), (x_far0, -50.0)]
            )
        for obstacle in scene.polygon_obstacles:
            # pygame fills non-convex polygons as they are (even-odd scanlines).
            self._poly(surf, WALL, obstacle.polygon())
            self._poly(surf, OUTLINE_OBSTACLE, obstacle.polygon(), 1)
        for box in scene.boxes:
            color = {"kerb": KERB, "wall": WALL, "marking": MARKING}.get(box.kind, WALL)
            self._poly(surf, color, box.polygon())
            if box.kind != "marking":
                self._poly(surf, _shade(color, 0.7), box.polygon(), 1)
        # The slot: a green outline with a tinted fill, and the goal footprint.
        self.overlay.fill((0, 0, 0, 0))
        self._poly(self.overlay, (*SLOT, 60), scene.slot.polygon())
        surf.blit(self.overlay, (0, 0))
        self._poly(surf, SLOT, scene.slot.polygon(), 2)
        v = self._vehicle_params
        d = v.center_offset
        gx, gy, gyaw = scene.goal
        goal_body = rectangle_polygon(
            gx + d * math.cos(gyaw), gy + d * math.sin(gyaw), gyaw, v.length, v.width
        )
        self._poly(surf, GOAL, goal_body, 1)
        tip = (gx + (v.wheelbase + 0.5) * math.cos(gyaw), gy + (v.wheelbase + 0.5) * math.sin(gyaw))
        pg.draw.line(surf, GOAL, self._px((gx, gy))[0], self._px(tip)[0], 1)
        for i, car in enumerate(scene.cars):
            color = PALETTE[(i * 7 + int(car.paint * 100)) % len(PALETTE)]
            self._draw_car(
                car.x,
                car.y,
                car.yaw,
                car.length,
                car.width,
                color,
                car.cabin_length,
                car.cabin_offset,
            )
        self.overlay.fill((0, 0, 0, 0))
        for cyl in scene.cylinders:
            center = self._px((cyl.x, cyl.y))[0]
            radius = max(1, int(cyl.radius * self.scale))
            if cyl.kind == "trunk":
                pg.draw.circle(surf, TRUNK, center, max(2, radius))
            elif cyl.kind == "pole":
                # A lamp post is a few centimetres thick: draw it at least 4 px wide.
                pg.draw.circle(surf, POLE, center, max(4, radius + 1))
                pg.draw.circle(surf, (230, 220, 120), center, max(2, radius - 1))
            else:  # crown: translucent, above everything on the ground
                pg.draw.circle(self.overlay, CROWN, center, radius)
                pg.draw.circle(self.overlay, (30, 90, 40, 180), center, radius, 1)
        surf.blit(self.overlay, (0, 0))

    def _draw_movers(self, cars, people) -> None:
        """Moving cars in the mover colour, pedestrians as a body disc with a head."""
        pg = self.pygame
        for car in cars:
            self._draw_car(
                car.x,
                car.y,
                car.yaw,
                car.length,
                car.width,
                MOVER,
                car.cabin_length,
                car.cabin_offset,
                outline=(255, 255, 255),
            )
        for person in people:
            center = self._px((person.x, person.y))[0]
            radius = max(5, int(person.radius * self.scale))
            pg.draw.circle(self.surface, MOVER, center, radius)
            pg.draw.circle(self.surface, (255, 255, 255), center, radius, 1)
            pg.draw.circle(self.surface, (240, 200, 160), center, max(2, radius // 2))

    def render(self, snap: Snapshot):
        """Draw ``snap``; an RGB image, shape (H, W, 3) uint8, in ``rgb_array`` mode, else None."""
        pg = self.pygame
        scene = snap.scene
        if scene is not self._view_scene:
            self._fit_view(scene)
        self._draw_static(scene)
        surf = self.surface
        if len(snap.trail) > 1:
            pg.draw.lines(surf, TRAIL, False, self._px(list(snap.trail)), 2)
        path = snap.display_path
        if path is not None and len(path) > 1:
            pts = self._px(path[:, :2])
            pg.draw.lines(surf, PATH, False, pts, 2)
            for p in pts[:: max(1, len(pts) // 40)]:
                pg.draw.circle(surf, PATH, p, 3)
        # What the car perceives (world frame, held between scans) and the slot it found.
        if snap.perceived_rectangles is not None:
            for rect in snap.perceived_rectangles:
                self._poly(surf, PERCEIVED, rectangle_polygon(*rect), 2)
        if snap.detected_slot is not None:
            d = snap.detected_slot
            cx, cy, yaw = d["center"]
            slot = Slot(cx, cy, yaw, d["length"], d["depth"], d["kind"], d.get("angle"))
            self._poly(surf, PERCEIVED, slot.polygon(), 1)
        self._draw_movers(*snap.movers)
        veh = snap.vehicle
        v = veh.params
        cx, cy = veh.position
        self._draw_car(
            cx,
            cy,
            veh.yaw,
            v.length,
            v.width,
            EGO,
            0.5 * v.length,
            0.1 * v.length,
            steer=veh.steering_angle,
            wheelbase=v.wheelbase,
            outline=(230, 230, 255),
        )
        pg.draw.circle(surf, (255, 255, 255), self._px((veh.x, veh.y))[0], 3)
        if self.font is not None:
            info = snap.info
            text = (
                f"{scene.kind}  t={snap.time:5.1f}s  v={veh.speed:+.2f} m/s  "
                f"steer={math.degrees(veh.steering_angle):+5.1f} deg  "
                f"err={info['position_error_m']:.2f} m / {info['heading_error_deg']:.1f} deg"
            )
            if info["collision"]:
                text += "  COLLISION"
            if info.get("moving_contact"):
                text += "  CONTACT"
            if info["is_success"]:
                text += "  PARKED"
            label = self.font.render(text, True, (255, 255, 255), (0, 0, 0))
            surf.blit(label, (6, 6))
        if self.mode == "human":
            self.window.blit(surf, (0, 0))
            pg.event.pump()
            pg.display.flip()
            self.clock.tick(self._fps)
            return None
        return np.transpose(pg.surfarray.array3d(surf), (1, 0, 2)).copy()

    def close(self) -> None:
        if self.window is not None:
            self.pygame.display.quit()
            self.window = None
