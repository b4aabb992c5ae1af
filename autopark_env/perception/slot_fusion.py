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
- for an angled bay the back is at most a low quantile (``start_quantile``) of the near
  end of those lines per scan: they start at the kerb;
- the row direction: the median of the detections' offsets from the frame's.

An angled bay (kind 'angled', :class:`~autopark_env.scene.Slot`) is fused in sheared row
coordinates (along the row parallel to its sides, ``u - v cot(angle)``, the shear of the
first angled detection), so that a deeper or shallower back or front moves its centre
along its sides, as the parallelogram does; it is as deep as the far end of its bay
lines, as a perpendicular bay is; its angle is the median of the detections'.

Only detections of the first one's kind and row direction (within ``same_row_rad``) are
taken: once the car has turned more than 45 deg from the row, the pipeline, which reads
the row relative to the car's heading, reports slots of the other kind metres away. One
exception: an angled detection, while the car's heading lies within ``freeze_rad`` of its
row, replaces a parallel or perpendicular fused slot (every measurement is dropped, the
angled one is the first). The pipeline reads a row as angled
only against the kerb's direction; before the kerb is seen it reads an angled row as a
parallel or a perpendicular one, along the wrong direction and at the wrong gaps
(measured on the angled family, ``docs/experiments.md``, 2026-12-17). The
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
        """Median centre along the row [m] (sheared for an angled bay)."""
        self._edges = np.empty((64, 6))
        self.n = 0
        self.line_ends: list[float] = []
        """Far end across the row of the bay lines at the gap's edges, one per scan [m]."""
        self.line_starts: list[float] = []
        """An angled bay's: near end across the row of those lines, one per scan [m]."""

    @property
    def edges(self) -> np.ndarray:
        """(u0, u1, v0, v1, dyaw, angle) per scan, shape (n, 6) [m, m, m, m, rad, rad] (a
        view; ``angle`` 0 but for an angled bay)."""
        return self._edges[: self.n]

    def add(self, row: tuple[float, float, float, float, float, float]) -> None:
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
    :param start_quantile: quantile of an angled bay's lines' near ends (at the kerb)
    :param line_band_m: marking returns within this along the row of a slot edge belong
        to its bay line [m]
    """

    def __init__(
        self,
        gate_m: float = 1.0,
        back_quantile: float = 0.1,
        front_quantile: float = 0.9,
        start_quantile: float = 0.05,
        line_band_m: float = 0.3,
        same_row_rad: float = SAME_ROW_RAD,
        freeze_rad: float = FREEZE_RAD,
    ) -> None:
        self.gate_m = gate_m
        self.back_quantile = back_quantile
        self.front_quantile = front_quantile
        self.start_quantile = start_quantile
        self.line_band_m = line_band_m
        self.same_row_rad = same_row_rad
        self.freeze_rad = freeze_rad
        self.reset()

    def reset(self) -> None:
        """Forget every measurement (a new episode)."""
        self._kind: str | None = None
        self._shear = 0.0
        self._frame: tuple[float, float, float] | None = None
        self._tracks: list[_Track] = []
        self._active: _Track | None = None
        self._slot: Slot | None = None

    @property
    def reads_markings(self) -> bool:
        """Whether :meth:`update` would read paint returns (a perpendicular or angled bay's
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
        if self._kind not in (None, "angled") and any(
            q.kind == "angled" and abs(math.remainder(q.yaw - syaw, math.pi)) <= self.freeze_rad
            for q in slots
        ):
            # The row read against the kerb supersedes the reading without it, while the
            # car drives along that row (not once it has turned to manoeuvre).
            self.reset()
        if self._frame is None:
            if not slots:
                return None
            first = min(slots, key=lambda q: math.hypot(q.x - sx, q.y - sy))
            self._kind = first.kind
            self._shear = first.shear
            self._frame = (first.x, first.y, first.yaw)
        oyaw = self._frame[2]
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
        nearest = min(agree, key=lambda q: math.hypot(q.x - sx, q.y - sy))
        us, vs = self._to_row(np.array([(q.x, q.y) for q in agree]))
        for q, u, v in zip(agree, us.tolist(), vs.tolist(), strict=True):
            track = self._track_at(u)
            track.add(
                (
                    u - q.length / 2.0,
                    u + q.length / 2.0,
                    v - q.depth / 2.0,
                    v + q.depth / 2.0,
                    math.remainder(q.yaw - oyaw, _TWO_PI),
                    0.0 if q.angle is None else q.angle,
                )
            )
            if self._kind != "parallel":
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
        """Row coordinates ``(u, v)`` of points (n, 2) [m]: ``u`` sheared for an angled bay."""
        ox, oy, oyaw = self._frame
        c, s = math.cos(oyaw), math.sin(oyaw)
        dx, dy = xy[:, 0] - ox, xy[:, 1] - oy
        u, v = c * dx + s * dy, c * dy - s * dx
        if self._shear:
            u = u - self._shear * v
        return u, v

    def _measure_front(self, track: _Track, markings) -> None:
        """A perpendicular or angled bay's lines from this scan: the farthest paint return
        across the row on either edge's line (appended to the track when seen); for an
        angled bay also the nearest one within 1 m of the back, the lines' end at the kerb,
        which the neighbours' corners, 0.15-0.4 m out from it, hide from the detections."""
        u0, u1, v0, v1 = track.edges[-1, :4]
        if markings is not None and len(markings):
            mu, mv = self._to_row(np.asarray(markings, dtype=float).reshape(-1, 2))
            band = self.line_band_m
            on_line = ((np.abs(mu - u0) < band) | (np.abs(mu - u1) < band)) & (mv > v0 + 0.5)
            on_line &= mv < v1 + 1.5
            if np.count_nonzero(on_line) >= 2:
                track.line_ends.append(float(mv[on_line].max()))
            if self._shear:
                near = (np.abs(mu - u0) < band) | (np.abs(mu - u1) < band)
                near &= (mv > v0 - 1.0) & (mv < v0 + 1.0)
                if np.count_nonzero(near) >= 2:
                    track.line_starts.append(float(mv[near].min()))

    def _fused(self, track: _Track | None) -> Slot | None:
        if track is None or track.n == 0:
            return self._slot
        e = track.edges
        u0, u1, _, v1, dyaw, angle = np.median(e, axis=0).tolist()
        v0 = float(np.quantile(e[:, 2], self.back_quantile))
        if track.line_ends:
            v1 = max(v1, float(np.quantile(track.line_ends, self.front_quantile)))
        if track.line_starts:
            v0 = min(v0, float(np.quantile(track.line_starts, self.start_quantile)))
        ox, oy, oyaw = self._frame
        c, s = math.cos(oyaw), math.sin(oyaw)
        um, vm = (u0 + u1) / 2.0, (v0 + v1) / 2.0
        if self._shear:
            um += self._shear * vm  # the sheared centre back to plain row coordinates
        return Slot(
            ox + c * um - s * vm,
            oy + s * um + c * vm,
            math.remainder(oyaw + dyaw, _TWO_PI),
            u1 - u0,
            v1 - v0,
            self._kind,
            angle if self._kind == "angled" else None,
        )
