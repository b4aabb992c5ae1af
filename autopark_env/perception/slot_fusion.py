"""One parking slot measured over many scans (the env's perceived goal, ``goal_source``).

:func:`~autopark_env.perception.slots.detect_slots` measures a slot from one scan, from one
viewpoint: partly occluded, the far neighbour at a grazing angle, and from inside the slot
once the car has turned in. :class:`SlotFusion` keeps every scan's measurement of the slot
in a fixed row frame (the first detection's: ``u`` along the row, ``v`` across it, toward
the aisle) and reports the slot from robust statistics of each edge:

- along the row, the two neighbours' facing edges: the medians;
- the back (kerb side): a low quantile (``back_quantile``), because what a scan misses
  there (the kerb hidden behind a neighbour, a perpendicular neighbour seen only by its
  front) only ever makes the slot look shallower;
- the front (aisle side): the median; for a perpendicular slot at least the far end of
  the painted bay lines at the slot's two edges (a bay is as deep as its lines, or as
  its deepest car where one reaches further), a high quantile (``front_quantile``) of
  the farthest paint return on them per scan (a scan samples a line no further than its
  last ring on it reaches);
- the row direction: the median of the detections' offsets from the frame's.

An angled bay (kind 'angled', :class:`~autopark_env.scene.Slot`) is fused as the others,
its length along the row between its sides, its angle the first detection's.

Only detections of the first one's kind and row direction (within ``same_row_rad``) are
taken: once the car has turned more than 45 deg from the row, the pipeline, which reads
the row relative to the car's heading, reports slots of the other kind metres away. The
measurements of one gap form a track (centres within ``gate_m`` along the row); the slot
reported is the track of this scan's nearest agreeing detection, held through scans with
none. After the first detection, no scan is taken while the car's heading departs from
the row direction by more than ``freeze_rad`` (it has started its manoeuvre): from there
on the slot's neighbours are seen from within it and the pipeline misreads them (measured
on the main job's episodes, ``docs/experiments.md``, 2026-12-17).

Pure numpy; the state is the measurements of the episode so far; deterministic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from autopark_env.scene import Slot

__all__ = ["SlotFusion", "SAME_ROW_RAD", "FREEZE_RAD", "carry_poses", "carry_slot"]

_TWO_PI = 2.0 * math.pi
SAME_ROW_RAD = math.radians(30.0)
"""A detection joins the fused slot only if its row direction lies within this of the
first detection's (and it is of the same kind)."""
FREEZE_RAD = math.radians(10.0)
"""No scan is taken once the car's heading departs from the row direction by more."""


def carry_poses(poses, source, target) -> np.ndarray:
    """Poses measured from a sensor at ``source``, placed as seen from ``target``.

    :param poses: array, shape (n, 3) ``(x, y, yaw)`` [m, m, rad], world frame through ``source``
    :param source, target: sensor poses ``(x, y, yaw)`` [m, m, rad]
    :returns: array, shape (n, 3): the rigid motion taking ``source`` to ``target``
        applied to ``poses`` (a new array; yaws wrapped to (-pi, pi])
    """
    p = np.array(poses, dtype=float).reshape(-1, 3)
    sx, sy, syaw = (float(v) for v in source)
    tx, ty, tyaw = (float(v) for v in target)
    dyaw = tyaw - syaw
    c, s = math.cos(dyaw), math.sin(dyaw)
    dx, dy = p[:, 0] - sx, p[:, 1] - sy
    out = np.empty_like(p)
    out[:, 0] = tx + c * dx - s * dy
    out[:, 1] = ty + s * dx + c * dy
    out[:, 2] = np.remainder(p[:, 2] + dyaw + math.pi, _TWO_PI) - math.pi
    return out


def carry_slot(slot: Slot, source, target) -> Slot:
    """``slot`` placed by :func:`carry_poses` (its size, kind and angle kept)."""
    x, y, yaw = carry_poses((slot.x, slot.y, slot.yaw), source, target)[0].tolist()
    return Slot(x, y, yaw, slot.length, slot.depth, slot.kind, slot.angle)


class _Track:
    """The measurements of one gap in the row frame, one row per scan."""

    def __init__(self, u: float) -> None:
        self.u = u
        """Median centre along the row [m]."""
        self._edges = np.empty((64, 5))
        self.n = 0
        self.line_ends: list[float] = []
        """Far end across the row of the bay lines at the gap's edges, one per scan [m]."""

    @property
    def edges(self) -> np.ndarray:
        """(u0, u1, v0, v1, dyaw) per scan, shape (n, 5) [m, m, m, m, rad] (a view)."""
        return self._edges[: self.n]

    def add(self, row: tuple[float, float, float, float, float]) -> None:
        if self.n == len(self._edges):
            self._edges = np.concatenate([self._edges, np.empty_like(self._edges)])
        self._edges[self.n] = row
        self.n += 1
        e = self.edges
        self.u = float(np.median((e[:, 0] + e[:, 1]) / 2.0))


class SlotFusion:
    """The slot of the scans so far (see the module doc); :meth:`reset` per episode.

    :param gate_m: a detection whose centre lies within this along the row of a track's
        centre joins it, else it starts another [m]
    :param back_quantile: quantile of the back edges (0: the deepest seen, 0.5: median)
    :param front_quantile: quantile of the bay lines' far ends
    :param line_band_m: marking returns within this along the row of a slot edge belong
        to its bay line [m]
    """

    def __init__(
        self,
        gate_m: float = 1.0,
        back_quantile: float = 0.1,
        front_quantile: float = 0.9,
        line_band_m: float = 0.3,
        same_row_rad: float = SAME_ROW_RAD,
        freeze_rad: float = FREEZE_RAD,
    ) -> None:
        self.gate_m = gate_m
        self.back_quantile = back_quantile
        self.front_quantile = front_quantile
        self.line_band_m = line_band_m
        self.same_row_rad = same_row_rad
        self.freeze_rad = freeze_rad
        self.reset()

    def reset(self) -> None:
        """Forget every measurement (a new episode)."""
        self._kind: str | None = None
        self._angle: float | None = None
        self._frame: tuple[float, float, float] | None = None
        self._tracks: list[_Track] = []
        self._active: _Track | None = None
        self._slot: Slot | None = None

    @property
    def reads_markings(self) -> bool:
        """Whether :meth:`update` would read paint returns (a perpendicular slot's bay
        lines): not once the slot is parallel; the caller may then pass None."""
        return self._kind != "parallel"

    @property
    def slot(self) -> Slot | None:
        """The fused slot (world frame of the poses given), or None before a detection."""
        return self._slot

    def update(
        self,
        slots: Sequence[Slot],
        sensor_pose,
        markings: np.ndarray | None = None,
    ) -> Slot | None:
        """Take one scan's measurements; return the fused slot (None: none yet).

        :param slots: the scan's detected slots (:func:`~autopark_env.perception.detect_slots`)
        :param sensor_pose: ``(x, y, yaw)`` of the sensor at the scan [m, m, rad], the same
            frame as ``slots``
        :param markings: the scan's paint returns, shape (n, 2) [m], same frame, or None
        """
        sx, sy, syaw = (float(v) for v in sensor_pose[:3])
        if self._frame is None:
            if not slots:
                return None
            first = min(slots, key=lambda q: math.hypot(q.x - sx, q.y - sy))
            self._kind = first.kind
            self._angle = first.angle
            self._frame = (first.x, first.y, first.yaw)
        ox, oy, oyaw = self._frame
        # The first detection is taken at any heading: a goal as soon as a slot is seen.
        turned = abs(math.remainder(syaw - oyaw, _TWO_PI)) > self.freeze_rad
        if turned and self._active is not None:
            return self._slot
        agree = [
            q
            for q in slots
            if q.kind == self._kind
            and abs(math.remainder(q.yaw - oyaw, _TWO_PI)) <= self.same_row_rad
        ]
        if not agree:
            return self._slot
        c, s = math.cos(oyaw), math.sin(oyaw)
        nearest = min(agree, key=lambda q: math.hypot(q.x - sx, q.y - sy))
        for q in agree:
            du, dv = q.x - ox, q.y - oy
            u, v = c * du + s * dv, c * dv - s * du
            track = self._track_at(u)
            track.add(
                (
                    u - q.length / 2.0,
                    u + q.length / 2.0,
                    v - q.depth / 2.0,
                    v + q.depth / 2.0,
                    math.remainder(q.yaw - oyaw, _TWO_PI),
                )
            )
            if self._kind == "perpendicular":
                self._measure_front(track, markings)
            if q is nearest:
                self._active = track
        self._slot = self._fused(self._active)
        return self._slot

    def _track_at(self, u: float) -> _Track:
        """The track whose centre lies within ``gate_m`` of ``u`` (the nearest), or a new one."""
        near = [t for t in self._tracks if abs(t.u - u) <= self.gate_m]
        if near:
            return min(near, key=lambda t: abs(t.u - u))
        track = _Track(u)
        self._tracks.append(track)
        return track

    def _to_row(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ox, oy, oyaw = self._frame
        c, s = math.cos(oyaw), math.sin(oyaw)
        dx, dy = xy[:, 0] - ox, xy[:, 1] - oy
        return c * dx + s * dy, c * dy - s * dx

    def _measure_front(self, track: _Track, markings) -> None:
        """A perpendicular slot's bay lines from this scan: the farthest paint return
        across the row on either edge's line (appended to the track when seen)."""
        u0, u1, v0, v1, _ = track.edges[-1]
        if markings is not None and len(markings):
            mu, mv = self._to_row(np.asarray(markings, dtype=float).reshape(-1, 2))
            band = self.line_band_m
            on_line = ((np.abs(mu - u0) < band) | (np.abs(mu - u1) < band)) & (mv > v0 + 0.5)
            on_line &= mv < v1 + 1.5
            if np.count_nonzero(on_line) >= 2:
                track.line_ends.append(float(mv[on_line].max()))

    def _fused(self, track: _Track | None) -> Slot | None:
        if track is None or track.n == 0:
            return self._slot
        e = track.edges
        u0, u1, _, v1, dyaw = np.median(e, axis=0).tolist()
        v0 = float(np.quantile(e[:, 2], self.back_quantile))
        if track.line_ends:
            v1 = max(v1, float(np.quantile(track.line_ends, self.front_quantile)))
        ox, oy, oyaw = self._frame
        c, s = math.cos(oyaw), math.sin(oyaw)
        um, vm = (u0 + u1) / 2.0, (v0 + v1) / 2.0
        return Slot(
            ox + c * um - s * vm,
            oy + s * um + c * vm,
            math.remainder(oyaw + dyaw, _TWO_PI),
            u1 - u0,
            v1 - v0,
            self._kind,
            self._angle,
        )
