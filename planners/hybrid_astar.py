"""Hybrid A* (Dolgov, Thrun, Montemerlo, Diebel 2008) for parking, with Reeds-Shepp shots.

The search runs over continuous poses binned into (x, y, yaw) cells. A node expands by
arcs at a few steering angles, forward and in reverse, checked every
``check_resolution`` with the exact :class:`~planners.collision.CollisionChecker`.
An arc blocked part-way is also kept up to its contact point, located by bisection
("drive until contact"): those short moves are what a car does in a slot shorter than
its one-manoeuvre minimum, several back-and-forth moves that each gain a little heading.

Heuristic: the larger of two lower bounds, weighted by ``heuristic_weight``:

* holonomic with obstacles: 2-D Dijkstra distance of the rear-axle point on a grid
  whose blocked cells are those where the car's rear-axle disc (radius
  ``min(width / 2, rear_overhang)``, inside the body) would touch an obstacle;
* non-holonomic without obstacles: the Reeds-Shepp length to the target.

Analytic expansion: from expanded nodes, the Reeds-Shepp words to the target are tried,
cheapest first; the first collision-free one ends the search.

Several searches run interleaved, one expansion each in turn; the first to finish wins:

* coarse, from the start to the goal;
* coarse, from the goal to the start: a car that parks in reverse is a car that drives
  out forwards, so the path found is reversed in time and its gears flipped;
* fine (3 cm, 0.5 deg cells, full-lock and straight moves only), one from each end
  that needs it: for a slot below the one-manoeuvre minimum, where the way out is a
  sequence of moves that each gain centimetres. A fine search joins at once when the
  car at its end is boxed in, when the coarse search from that end runs out of cells,
  or (goal end) after ``fine_after`` coarse expansions; if its own lattice runs out, it
  restarts with cells halved.

Searches of opposite time direction also meet: from an expanded node, Reeds-Shepp shots
go to the nearest closed nodes of the other search, and a collision-free one joins the
two trees into a path.

Continuous safety: poses are checked with the body grown by ``sweep_margin`` = half the
largest distance any body point moves between two checked samples, so the motion between
samples is covered too (a point that moves at most d lies within d / 2 of one of the two
sampled positions). The returned poses, ``motion_resolution`` apart, lie on the checked
arcs; the clearance of the whole motion is at least the margin less 1e-9 m.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from autopark_env.config_utils import is_integer, is_number
from autopark_env.geometry import wrap_angle
from planners.collision import CollisionChecker
from planners.problem import Plan, PlanningProblem
from planners.reeds_shepp import WORD_CODES, lengths_to, reeds_shepp_paths

__all__ = ["HybridAStar", "Lattice"]


@dataclass
class _Node:
    pose: np.ndarray
    g: float
    gear: int  # +1 / -1 in the search's own time direction
    steer: float
    parent: int
    prim: int  # index of the primitive driven from the parent (-1 at the root)
    length: float  # arc length driven along it [m]
    cell: int


def _grid_shape(bounds, resolution: float) -> tuple[int, int]:
    """Cells (nx, ny) of a grid of ``resolution`` [m] over ``bounds``."""
    x0, x1, y0, y1 = bounds
    return int(math.ceil((x1 - x0) / resolution)) + 1, int(math.ceil((y1 - y0) / resolution)) + 1


class _HolonomicGrid:
    """Dijkstra distance [m] of the rear-axle point to a target, around obstacles."""

    def __init__(self, checker: CollisionChecker, bounds, vehicle, target_xy, resolution: float):
        self.res = resolution
        self.x0, _, self.y0, _ = bounds
        self.nx, self.ny = _grid_shape(bounds, resolution)
        cx = self.x0 + resolution * np.arange(self.nx)
        cy = self.y0 + resolution * np.arange(self.ny)
        gx, gy = np.meshgrid(cx, cy, indexing="ij")
        centers = np.column_stack([gx.ravel(), gy.ravel()])
        # The disc of this radius about the rear axle lies inside the body, so a rear
        # axle anywhere in a blocked cell means a collision: blocking never cuts a route.
        radius = max(
            0.0, min(vehicle.width / 2.0, vehicle.rear_overhang) - resolution / math.sqrt(2)
        )
        free = ~checker.discs_collide(centers, radius)
        x_lo, x_hi, y_lo, y_hi = bounds
        free &= (centers[:, 0] >= x_lo + radius) & (centers[:, 0] <= x_hi - radius)
        free &= (centers[:, 1] >= y_lo + radius) & (centers[:, 1] <= y_hi - radius)
        target = self.index(target_xy[0], target_xy[1])
        free[target] = True
        idx = np.arange(self.nx * self.ny).reshape(self.nx, self.ny)
        rows, cols, w = [], [], []
        for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
            i_lo, i_hi = max(0, -di), self.nx - max(0, di)
            j_lo, j_hi = max(0, -dj), self.ny - max(0, dj)
            a = idx[i_lo:i_hi, j_lo:j_hi].ravel()
            b = idx[i_lo + di : i_hi + di, j_lo + dj : j_hi + dj].ravel()
            ok = free[a] & free[b]
            rows.append(a[ok])
            cols.append(b[ok])
            w.append(np.full(ok.sum(), resolution * math.hypot(di, dj)))
        n = self.nx * self.ny
        graph = coo_matrix(
            (np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
        ).tocsr()
        self.dist = dijkstra(graph, directed=False, indices=target)
        self.dist[~free] = np.inf

    def index(self, x, y):
        i = np.clip(np.rint((np.asarray(x) - self.x0) / self.res).astype(np.int64), 0, self.nx - 1)
        j = np.clip(np.rint((np.asarray(y) - self.y0) / self.res).astype(np.int64), 0, self.ny - 1)
        return i * self.ny + j

    def lookup(self, xy: np.ndarray) -> np.ndarray:
        return self.dist[self.index(xy[:, 0], xy[:, 1])]


@dataclass(frozen=True)
class Lattice:
    """Discretisation of one search: cells and motion primitives.

    ``xy_resolution`` [m] and ``yaw_resolution`` [rad] bin the poses; each node expands
    by ``n_steer`` arcs (odd, evenly over [-max_steer, max_steer]) of ``step_length`` [m],
    forward and in reverse.
    """

    xy_resolution: float
    yaw_resolution: float
    step_length: float
    n_steer: int = 5

    def __post_init__(self) -> None:
        for name in ("xy_resolution", "yaw_resolution", "step_length"):
            val = getattr(self, name)
            if not (is_number(val) and math.isfinite(val) and val > 0):
                raise ValueError(f"Lattice.{name} must be a finite number > 0, got {val!r}")
            object.__setattr__(self, name, float(val))
        if not (is_integer(self.n_steer) and self.n_steer >= 3 and self.n_steer % 2 == 1):
            raise ValueError(f"Lattice.n_steer must be an odd integer >= 3, got {self.n_steer!r}")
        object.__setattr__(self, "n_steer", int(self.n_steer))


@dataclass(frozen=True)
class _Primitives:
    curvatures: np.ndarray  # (P,) [1/m]
    gears: np.ndarray  # (P,) +1 / -1
    steers: np.ndarray  # (P,) [rad]
    local: np.ndarray  # (P, n, 3) output samples of the full arcs, relative to the node
    step: float
    max_steer: float

    @classmethod
    def build(cls, lattice: Lattice, vehicle, spacing: float) -> _Primitives:
        n = max(1, math.ceil(lattice.step_length / spacing - 1e-9))
        s = lattice.step_length * np.arange(1, n + 1) / n
        steers = np.linspace(-vehicle.max_steer, vehicle.max_steer, lattice.n_steer)
        kap, gears, st, local = [], [], [], []
        for gear in (1, -1):
            for delta in steers:
                k = math.tan(delta) / vehicle.wheelbase
                kap.append(k)
                gears.append(gear)
                st.append(delta)
                local.append(_arc_local(k, gear * s))
        return cls(
            np.array(kap), np.array(gears), np.array(st), np.array(local),
            lattice.step_length, vehicle.max_steer,
        )  # fmt: skip


def _arc_local(k: float, d: np.ndarray) -> np.ndarray:
    """Poses (len(d), 3) after signed arc lengths ``d`` [m] at curvature ``k``, from the origin."""
    if abs(k) < 1e-12:
        return np.column_stack([d, np.zeros_like(d), np.zeros_like(d)])
    return np.column_stack([np.sin(k * d) / k, (1 - np.cos(k * d)) / k, k * d])


def _arcs_end(kappas: np.ndarray, d: np.ndarray) -> np.ndarray:
    """End poses (K, 3) of arcs of curvatures ``kappas`` (K,) and signed lengths ``d`` (K,)."""
    straight = np.abs(kappas) < 1e-12
    k = np.where(straight, 1.0, kappas)
    x = np.where(straight, d, np.sin(k * d) / k)
    y = np.where(straight, 0.0, (1 - np.cos(k * d)) / k)
    return np.column_stack([x, y, np.where(straight, 0.0, k * d)])


def _to_world(pose, local: np.ndarray) -> np.ndarray:
    c, s = math.cos(pose[2]), math.sin(pose[2])
    out = np.empty_like(local)
    out[..., 0] = pose[0] + c * local[..., 0] - s * local[..., 1]
    out[..., 1] = pose[1] + s * local[..., 0] + c * local[..., 1]
    out[..., 2] = pose[2] + local[..., 2]
    return out


_LETTER_SIGN = {"L": 1.0, "S": 0.0, "R": -1.0}
_MEET_BUCKET = 2.0
"""Bucket size [m] of the closed-node index used to meet the opposite search."""
_MEET_PER_BUCKET = 3


def _orient(poses: np.ndarray, gears: np.ndarray, flip: bool) -> tuple[np.ndarray, np.ndarray]:
    """Search-time poses (N, 3) and gears into each pose (N,) -> real time.

    A flipped search drives the real path backwards in time: the poses run in reverse
    order and every move is driven in the other gear.
    """
    poses = poses.copy()
    gears = gears.astype(int).copy()
    if flip:
        poses = poses[::-1].copy()
        gears = np.concatenate([[0], -gears[1:][::-1]])
    if len(gears) > 1:
        gears[0] = gears[1]
    return poses, gears


def _join(pieces) -> tuple[np.ndarray, np.ndarray]:
    """Concatenate real-time pieces that share end poses; wrap the headings."""
    poses = [pieces[0][0]]
    gears = [pieces[0][1]]
    for p, g in pieces[1:]:
        poses.append(p[1:])
        gears.append(g[1:])
    poses = np.concatenate(poses)
    gears = np.concatenate(gears).astype(int)
    if len(gears) > 1:
        gears[0] = gears[1]
    poses[:, 2] = wrap_angle(poses[:, 2])
    return poses, gears


class _Search:
    """One Hybrid A* search from ``source`` to ``target``; ``flip`` when driven backwards."""

    def __init__(self, planner, lattice, problem, checker, holo, source, target, flip, name):
        self.p = planner
        self.lattice = lattice
        self.name = name
        self.checker = checker
        self.source = np.asarray(source, dtype=float)
        self.target = np.asarray(target, dtype=float)
        self.flip = flip
        self.radius = problem.vehicle.min_turning_radius
        self.kmax = problem.vehicle.max_curvature
        self.holo = holo
        self.prims = _Primitives.build(lattice, problem.vehicle, planner.motion_resolution)
        self.nyaw = int(round(2 * math.pi / lattice.yaw_resolution))
        self.yaw_res = 2 * math.pi / self.nyaw
        x0, x1, y0, y1 = problem.bounds
        self.x0, self.y0 = x0, y0
        self.ny = int(math.ceil((y1 - y0) / lattice.xy_resolution)) + 1
        self.nodes: list[_Node] = []
        self.best_g: dict[int, float] = {}
        self.closed: set[int] = set()
        self.heap: list[tuple[float, int, int]] = []
        self.counter = 0
        self.expanded = 0
        self.result: np.ndarray | None = None
        self.result_dirs: np.ndarray | None = None
        self.buckets: dict[tuple[int, int, int], list[int]] = {}
        self.opposite: list[_Search] = []  # searches of the other time direction, to meet
        self.met = ""
        start_h = self._heuristic(self.source[None, :])[0]
        self.unreachable = not math.isfinite(start_h)
        self.exhausted = self.unreachable
        if self.unreachable:
            return
        cell = int(self._cells(self.source[None, :])[0])
        self.nodes.append(_Node(self.source, 0.0, 0, 0.0, -1, -1, 0.0, cell))
        self.best_g[cell] = 0.0
        heapq.heappush(self.heap, (start_h, 0, 0))

    # Costs are those of the real (time-forward) car: in a flipped search, a search
    # "forward" move is a real reverse move.
    def _gear_factor(self, gear: int) -> float:
        real = -gear if self.flip else gear
        return 1.0 if real > 0 else self.p.reverse_cost

    def _cells(self, poses: np.ndarray) -> np.ndarray:
        r = self.lattice.xy_resolution
        ix = np.floor((poses[:, 0] - self.x0) / r).astype(np.int64)
        iy = np.floor((poses[:, 1] - self.y0) / r).astype(np.int64)
        iyaw = np.floor(np.mod(poses[:, 2], 2 * math.pi) / self.yaw_res).astype(np.int64)
        iyaw = np.minimum(iyaw, self.nyaw - 1)
        return (ix * self.ny + iy) * self.nyaw + iyaw

    def _heuristic(self, poses: np.ndarray) -> np.ndarray:
        h_holo = self.holo.lookup(poses[:, :2])
        h_rs = np.empty(poses.shape[0])
        t = self.target
        lengths_to(np.ascontiguousarray(poses), t[0], t[1], t[2], self.radius, WORD_CODES, h_rs)
        return self.p.heuristic_weight * np.maximum(h_holo, h_rs)

    def _word_cost(self, path, gear0: int) -> float:
        c = 0.0
        prev = gear0
        for _, d in path.segments:
            if abs(d) < 1e-9:
                continue
            gear = 1 if d > 0 else -1
            c += abs(d) * self._gear_factor(gear)
            if prev != 0 and gear != prev:
                c += self.p.gear_change_cost
            prev = gear
        return c

    def _try_analytic(self, node_idx: int) -> bool:
        node = self.nodes[node_idx]
        paths = reeds_shepp_paths(node.pose, self.target, self.radius)
        paths.sort(key=lambda path: self._word_cost(path, node.gear))
        for path in paths[: self.p.analytic_candidates]:
            kap = [_LETTER_SIGN[ch] / self.radius for ch, _ in path.segments]
            lens = [d for _, d in path.segments]
            hit = self.checker.segments_first_collision(
                node.pose, kap, lens, self.p.check_resolution
            )
            if hit < 0:
                poses, dirs = path.sample(node.pose, self.p.motion_resolution)
                self._finish(node_idx, poses[1:], dirs[1:])
                return True
        return False

    def real_piece(self, node_idx: int) -> tuple[np.ndarray, np.ndarray]:
        """The tree path to a node in real (driving) time: poses (N, 3), gears (N,).

        A forward search gives start -> node, a flipped one node -> goal. ``gears[i]`` is
        the gear driving into pose ``i``; ``gears[0]`` repeats ``gears[1]``.
        """
        chain = []
        i = node_idx
        while i >= 0:
            chain.append(i)
            i = self.nodes[i].parent
        chain.reverse()
        poses = [self.source[None, :]]
        dirs = [np.zeros(1, dtype=int)]
        for i in chain[1:]:
            nd = self.nodes[i]
            samples = self._move_samples(self.nodes[nd.parent].pose, nd.prim, nd.length)
            poses.append(samples)
            dirs.append(np.full(len(samples), nd.gear, dtype=int))
        return _orient(np.concatenate(poses), np.concatenate(dirs), self.flip)

    def _finish(self, node_idx: int, tail_poses: np.ndarray, tail_dirs: np.ndarray) -> None:
        """Store tree path + analytic tail (search time, tail without its first pose)."""
        poses, dirs = self.real_piece(node_idx)
        tail_p = np.concatenate([self.nodes[node_idx].pose[None, :], tail_poses])
        tail_d = np.concatenate([[0], tail_dirs.astype(int)])
        tail_p, tail_d = _orient(tail_p, tail_d, self.flip)
        pieces = (
            [(tail_p, tail_d), (poses, dirs)] if self.flip else [(poses, dirs), (tail_p, tail_d)]
        )
        self.result, self.result_dirs = _join(pieces)

    def register_closed(self, node_idx: int) -> None:
        """Index a closed node for meetings: at most a few per 2 m bucket and 45 deg of heading.

        The cap keeps a meeting attempt cheap where a search has crowded a small area
        (a fine search in a slot): more nodes there add little that a Reeds-Shepp shot
        from another pose could not reach.
        """
        pose = self.nodes[node_idx].pose
        key = (
            int(pose[0] // _MEET_BUCKET),
            int(pose[1] // _MEET_BUCKET),
            int((pose[2] % (2 * math.pi)) // (math.pi / 4)),
        )
        bucket = self.buckets.setdefault(key, [])
        if len(bucket) < _MEET_PER_BUCKET:
            bucket.append(node_idx)

    def closed_near(self, pose) -> list[int]:
        bx, by = int(pose[0] // _MEET_BUCKET), int(pose[1] // _MEET_BUCKET)
        out: list[int] = []
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for yb in range(8):
                    out.extend(self.buckets.get((bx + dx, by + dy, yb), ()))
        return out

    def try_meet(self, node_idx: int, other: _Search) -> bool:
        """Reeds-Shepp shot from this search's node to closed nodes of the opposite search."""
        near = other.closed_near(self.nodes[node_idx].pose)
        if not near:
            return False
        node = self.nodes[node_idx]
        cand = np.array([other.nodes[j].pose for j in near])
        d = np.empty(len(near))
        # Reeds-Shepp distance is symmetric, so one call measures node -> each candidate.
        lengths_to(cand, node.pose[0], node.pose[1], node.pose[2], self.radius, WORD_CODES, d)
        fwd, rev = (self, other) if not self.flip else (other, self)
        for j in np.argsort(d, kind="stable")[: self.p.meet_candidates]:
            m = near[int(j)]
            n_idx, r_idx = (node_idx, m) if not self.flip else (m, node_idx)
            a, b = fwd.nodes[n_idx], rev.nodes[r_idx]
            paths = reeds_shepp_paths(a.pose, b.pose, self.radius)
            paths.sort(key=lambda path: fwd._word_cost(path, a.gear))
            for path in paths[: self.p.meet_words]:
                kap = [_LETTER_SIGN[ch] / self.radius for ch, _ in path.segments]
                lens = [dd for _, dd in path.segments]
                if (
                    self.checker.segments_first_collision(
                        a.pose, kap, lens, self.p.check_resolution
                    )
                    < 0
                ):
                    mid_p, mid_d = path.sample(a.pose, self.p.motion_resolution)
                    self.result, self.result_dirs = _join(
                        [fwd.real_piece(n_idx), (mid_p, mid_d), rev.real_piece(r_idx)]
                    )
                    self.met = other.name
                    return True
        return False

    def step(self) -> bool:
        """Expand one node; True when the search has ended (found or exhausted)."""
        while self.heap:
            _, _, idx = heapq.heappop(self.heap)
            node = self.nodes[idx]
            if node.cell in self.closed:
                continue
            self.closed.add(node.cell)
            self.register_closed(idx)
            self.expanded += 1
            if self.expanded == 1 or self.expanded % self.p.analytic_every == 0:
                if self._try_analytic(idx):
                    return True
                for other in self.opposite:
                    if self.try_meet(idx, other):
                        return True
            self._expand(idx)
            return False
        self.exhausted = True
        return True

    def _move_samples(self, pose, k: int, length: float) -> np.ndarray:
        """Output poses (m, 3) of primitive ``k`` driven ``length`` [m] from ``pose``.

        A full move gives the precomputed samples; a move cut at contact the full move's
        samples short of the contact point, then the contact point itself. All of them
        lie on the part of the arc the collision kernel checked free.
        """
        prims = self.prims
        if length >= prims.step:
            return _to_world(pose, prims.local[k])
        ds = prims.step / prims.local.shape[1]
        m = int(math.floor(length / ds - 1e-9))
        d = prims.gears[k] * np.append(ds * np.arange(1, m + 1), length)
        return _to_world(pose, _arc_local(prims.curvatures[k], d))

    def _expand(self, idx: int) -> None:
        node = self.nodes[idx]
        prims = self.prims
        free = self.checker.arcs_free_length(
            node.pose, prims.curvatures, prims.gears, prims.step, self.p.check_resolution,
            self.p.contact_tolerance,
        )  # fmt: skip
        ok = (free >= prims.step) | (free >= self.p.min_truncated_length)
        if not np.any(ok):
            return
        ks = np.flatnonzero(ok)
        lengths = np.minimum(free[ks], prims.step)
        # End poses of the (possibly cut) moves; their samples are rebuilt only for the
        # final path (see _move_samples).
        ends = _to_world(node.pose, _arcs_end(prims.curvatures[ks], prims.gears[ks] * lengths))
        cells = self._cells(ends)
        hs = None
        for j, k in enumerate(ks.tolist()):
            length = float(lengths[j])
            cell = int(cells[j])
            if cell == node.cell or cell in self.closed:
                continue
            gear = int(prims.gears[k])
            steer = float(prims.steers[k])
            g = node.g + length * self._gear_factor(gear)
            if node.gear != 0 and gear != node.gear:
                g += self.p.gear_change_cost
            g += self.p.steer_cost * abs(steer) / prims.max_steer * length
            g += self.p.steer_change_cost * abs(steer - node.steer) / prims.max_steer
            if g >= self.best_g.get(cell, math.inf):
                continue
            if hs is None:
                hs = self._heuristic(ends)
            h = hs[j]
            if not math.isfinite(h):
                continue
            self.best_g[cell] = g
            self.nodes.append(_Node(ends[j], g, gear, steer, idx, k, length, cell))
            self.counter += 1
            heapq.heappush(self.heap, (g + h, self.counter, len(self.nodes) - 1))


DEFAULT_FINE_LATTICE = Lattice(0.03, math.radians(0.5), 0.5, 3)
"""Fine lattice for tight slots: 3 cm cells, 0.5 deg bins, 0.5 m moves at full lock or straight
(the bang-bang steering of shortest paths; three arcs expand far faster than five)."""


class HybridAStar:
    """Hybrid A* with Reeds-Shepp analytic expansion; ``plan(problem) -> Plan``.

    Several searches run interleaved, one expansion each in turn, and the first to reach
    its target (or to meet a search of the other time direction) wins: from the start
    and from the goal on a coarse lattice, and (unless ``fine=None``) fine searches from
    the ends that need them, for slots below the one-manoeuvre minimum, where the car
    gains position centimetre by centimetre. See the module docstring.

    Parameters
    ----------
    xy_resolution, yaw_resolution, step_length, n_steer
        The coarse lattice: cell size [m], heading bin [rad], primitive arc length [m],
        number of steering angles (odd).
    fine : Lattice or None
        The lattice of the fine searches; None: none.
    fine_after : int
        The goal-end fine search joins after this many coarse expansions (counted, not
        timed, so that plans are reproducible), if not earlier because the car at the
        goal is boxed in (no coarse move free for its full length) or the coarse search
        from the goal ran out of cells. The start-end one joins only for those reasons.
    fine_share : int
        Expansions of a fine search per expansion of each other search, when it is the
        only way out of its end (boxed in, or the coarse search from there ran out).
    fine_refinements : int
        How many times an exhausted fine search restarts with cells and heading bins
        halved.
    motion_resolution : float
        Spacing of the returned poses along the path [m].
    check_resolution : float
        Spacing of the collision-checked poses along every move [m] (<= motion_resolution).
    contact_tolerance : float
        Precision of the contact point of a blocked move [m].
    reverse_cost : float
        Multiplier on the length driven in reverse (>= 1).
    gear_change_cost : float
        Cost of each change of gear [m-equivalent].
    steer_cost : float
        Cost per metre at full lock, proportional to |steer| [m-equivalent / m].
    steer_change_cost : float
        Cost of a lock-to-lock change of steering between moves [m-equivalent].
    heuristic_weight : float
        Weight (>= 1) on the heuristic; above 1 trades optimality for speed.
    heuristic_resolution : float
        Cell size of the 2-D Dijkstra grid [m].
    analytic_every : int
        Try the Reeds-Shepp shot every this many expansions (and at the first).
    analytic_candidates : int
        How many of the cheapest Reeds-Shepp words to try per shot.
    meet_candidates, meet_words : int
        Searches of opposite time direction meet: at each shot, the ``meet_candidates``
        closed nodes of the other search nearest (Reeds-Shepp distance, within about
        2-4 m) are tried, with ``meet_words`` cheapest words each.
    min_truncated_length : float
        A blocked move is kept up to contact only if at least this much of it is free [m].
    directions : tuple of {"forward", "reverse"}
        Which coarse searches run: from the start, from the goal (path reversed). A
        missing one is replaced by the fine search of that end.
    margin : float
        Clearance added around the body [m], on top of the sweep margin.
    sweep_safe : bool
        Grow the checked body by half the largest displacement of any body point between
        two checked samples, so that the continuous motion, not only the samples, is
        collision-free.
    time_limit_s : float
        Planning time cap [s], set-up included; past it the plan fails with a reason.
        The clock is read between the set-up's stages and between expansions.
    max_grid_cells : int
        Largest heuristic grid (``bounds`` at ``heuristic_resolution``) the set-up builds;
        a larger planning area (a goal kilometres away) fails at once with a reason, as
        two grids of that size would take longer to build than a time cap allows (about
        1 s per million cells).
    """

    def __init__(
        self,
        xy_resolution: float = 0.5,
        yaw_resolution: float = math.radians(5.0),
        step_length: float = 0.8,
        n_steer: int = 5,
        fine: Lattice | None = DEFAULT_FINE_LATTICE,
        fine_after: int = 1000,
        fine_share: int = 2,
        fine_refinements: int = 2,
        motion_resolution: float = 0.1,
        check_resolution: float = 0.01,
        contact_tolerance: float = 1e-3,
        reverse_cost: float = 1.5,
        gear_change_cost: float = 2.0,
        steer_cost: float = 0.2,
        steer_change_cost: float = 0.3,
        heuristic_weight: float = 3.0,
        heuristic_resolution: float = 0.5,
        analytic_every: int = 3,
        analytic_candidates: int = 8,
        meet_candidates: int = 2,
        meet_words: int = 4,
        min_truncated_length: float = 0.05,
        directions: tuple[str, ...] = ("forward", "reverse"),
        margin: float = 0.0,
        sweep_safe: bool = True,
        time_limit_s: float = 5.0,
        max_grid_cells: int = 1_000_000,
    ) -> None:
        self.coarse = Lattice(xy_resolution, yaw_resolution, step_length, n_steer)
        if fine is not None and not isinstance(fine, Lattice):
            raise ValueError(f"HybridAStar.fine must be a Lattice or None, got {fine!r}")
        self.fine = fine
        self.fine_after = fine_after
        self.fine_share = fine_share
        if not (is_integer(fine_refinements) and fine_refinements >= 0):
            raise ValueError(
                f"HybridAStar.fine_refinements must be an integer >= 0, got {fine_refinements!r}"
            )
        self.fine_refinements = int(fine_refinements)
        for name, val in (
            ("motion_resolution", motion_resolution),
            ("check_resolution", check_resolution),
            ("contact_tolerance", contact_tolerance),
            ("heuristic_resolution", heuristic_resolution),
            ("time_limit_s", time_limit_s),
        ):
            if not (is_number(val) and math.isfinite(val) and val > 0):
                raise ValueError(f"HybridAStar.{name} must be a finite number > 0, got {val!r}")
        for name, val in (
            ("gear_change_cost", gear_change_cost),
            ("steer_cost", steer_cost),
            ("steer_change_cost", steer_change_cost),
            ("margin", margin),
            ("min_truncated_length", min_truncated_length),
        ):
            if not (is_number(val) and math.isfinite(val) and val >= 0):
                raise ValueError(f"HybridAStar.{name} must be a finite number >= 0, got {val!r}")
        if not reverse_cost >= 1.0:
            raise ValueError(f"HybridAStar.reverse_cost must be >= 1, got {reverse_cost}")
        if not heuristic_weight >= 1.0:
            raise ValueError(f"HybridAStar.heuristic_weight must be >= 1, got {heuristic_weight}")
        for name, val in (
            ("analytic_every", analytic_every),
            ("analytic_candidates", analytic_candidates),
            ("meet_candidates", meet_candidates),
            ("meet_words", meet_words),
            ("fine_share", fine_share),
            ("fine_after", fine_after),
            ("max_grid_cells", max_grid_cells),
        ):
            if not (is_integer(val) and val >= 1):
                raise ValueError(f"HybridAStar.{name} must be an integer >= 1, got {val!r}")
        directions = tuple(directions)
        if not set(directions) <= {"forward", "reverse"} or (not directions and fine is None):
            raise ValueError(
                "HybridAStar.directions must be a tuple of 'forward' / 'reverse' (and not empty "
                f"without a fine search), got {directions!r}"
            )
        if check_resolution > motion_resolution:
            raise ValueError(
                f"HybridAStar.check_resolution ({check_resolution}) must not exceed "
                f"motion_resolution ({motion_resolution})"
            )
        for lat in (self.coarse, fine):
            if lat is not None and motion_resolution > lat.step_length:
                raise ValueError(
                    f"HybridAStar.motion_resolution ({motion_resolution}) must not exceed "
                    f"a lattice step_length ({lat.step_length})"
                )
        self.motion_resolution = float(motion_resolution)
        self.check_resolution = float(check_resolution)
        self.contact_tolerance = float(contact_tolerance)
        self.reverse_cost = float(reverse_cost)
        self.gear_change_cost = float(gear_change_cost)
        self.steer_cost = float(steer_cost)
        self.steer_change_cost = float(steer_change_cost)
        self.heuristic_weight = float(heuristic_weight)
        self.heuristic_resolution = float(heuristic_resolution)
        self.analytic_every = int(analytic_every)
        self.analytic_candidates = int(analytic_candidates)
        self.meet_candidates = int(meet_candidates)
        self.meet_words = int(meet_words)
        self.min_truncated_length = float(min_truncated_length)
        self.directions = directions
        self.margin = float(margin)
        self.sweep_safe = bool(sweep_safe)
        self.time_limit_s = float(time_limit_s)
        self.max_grid_cells = int(max_grid_cells)

    def _grid_too_large(self, bounds) -> str:
        """Why the heuristic grid over ``bounds`` is too large to build, or '' if it is not."""
        nx, ny = _grid_shape(bounds, self.heuristic_resolution)
        if nx * ny <= self.max_grid_cells:
            return ""
        x0, x1, y0, y1 = bounds
        return (
            f"planning area too large: {x1 - x0:.0f} m x {y1 - y0:.0f} m is {nx * ny} heuristic "
            f"cells of {self.heuristic_resolution:g} m, more than max_grid_cells = "
            f"{self.max_grid_cells}; give tighter bounds (is the goal far from the start?)"
        )

    def sweep_margin(self, vehicle) -> float:
        """Half the largest displacement [m] of a body point between two checked samples.

        On an arc of curvature k a point at distance rho from the turning centre moves
        rho * k * ds; the body point farthest from the centre at full lock is the outer
        front corner (``vehicle.outer_turning_radius``), and arcs below full lock give a
        smaller ratio. On a straight every point moves ds.
        """
        if not self.sweep_safe:
            return 0.0
        ratio = max(1.0, vehicle.outer_turning_radius / vehicle.min_turning_radius)
        return 0.5 * self.check_resolution * ratio

    def plan(self, problem: PlanningProblem) -> Plan:
        """Plan from ``problem.start`` to ``problem.goal``; never raises for an unsolvable problem.

        Raises ``ValueError`` only when ``problem`` is not a :class:`PlanningProblem`.
        """
        t0 = time.perf_counter()
        if not isinstance(problem, PlanningProblem):
            raise ValueError(f"problem must be a PlanningProblem, got {type(problem).__name__}")
        vehicle = problem.vehicle
        margin = self.margin + self.sweep_margin(vehicle)
        checker = CollisionChecker.from_problem(problem, margin=margin)
        stats = {"nodes_expanded": 0, "collision_checks": 0, "search": ""}

        def fail(reason):
            stats["collision_checks"] = checker.checks
            return Plan(False, reason=reason, planning_time_s=time.perf_counter() - t0, stats=stats)

        def out_of_time() -> bool:
            return time.perf_counter() - t0 > self.time_limit_s

        if checker.collides(problem.start):
            return fail(f"start pose collides or leaves the bounds (body grown by {margin:.3f} m)")
        if checker.collides(problem.goal):
            return fail(
                f"goal pose collides or leaves the bounds (body grown by {margin:.3f} m): "
                "the car does not fit there"
            )
        too_large = self._grid_too_large(problem.bounds)
        if too_large:
            return fail(too_large)
        to_goal = _HolonomicGrid(
            checker, problem.bounds, vehicle, problem.goal[:2], self.heuristic_resolution
        )
        if out_of_time():
            return fail(f"time limit of {self.time_limit_s:.1f} s reached in the set-up")
        to_start = _HolonomicGrid(
            checker, problem.bounds, vehicle, problem.start[:2], self.heuristic_resolution
        )
        if out_of_time():
            return fail(f"time limit of {self.time_limit_s:.1f} s reached in the set-up")
        if not math.isfinite(to_goal.lookup(problem.start[None, :2])[0]):
            return fail(
                "no route: the goal is unreachable even for a disc of the car's half-width "
                "(2-D Dijkstra on the obstacle grid)"
            )
        searches = []
        if "forward" in self.directions:
            searches.append(
                _Search(
                    self,
                    self.coarse,
                    problem,
                    checker,
                    to_goal,
                    problem.start,
                    problem.goal,
                    False,
                    "coarse-forward",
                )  # fmt: skip
            )
        if "reverse" in self.directions:
            searches.append(
                _Search(
                    self,
                    self.coarse,
                    problem,
                    checker,
                    to_start,
                    problem.goal,
                    problem.start,
                    True,
                    "coarse-reverse",
                )  # fmt: skip
            )
        # Fine searches, one per end, join when that end needs them: at once if the car
        # is boxed in there, when the coarse search from that end runs out of cells, or
        # (the goal end only) after ``fine_after`` coarse expansions.
        ends = {
            "reverse": (problem.goal, problem.start, to_start, True),
            "forward": (problem.start, problem.goal, to_goal, False),
        }
        coarse = {s.name.split("-")[1]: s for s in searches}
        fine_state: dict[str, dict] = {}
        if self.fine is not None:
            prims = _Primitives.build(self.coarse, vehicle, self.motion_resolution)
            for end, (source, _, _, _) in ends.items():
                free = checker.arcs_free_length(
                    source, prims.curvatures, prims.gears, self.coarse.step_length,
                    self.check_resolution,
                )  # fmt: skip
                boxed = bool(np.all(free < self.coarse.step_length))
                fine_state[end] = {"boxed": boxed, "search": None, "refinements": 0}
            stats["goal_boxed_in"] = fine_state["reverse"]["boxed"]
            stats["start_boxed_in"] = fine_state["forward"]["boxed"]

        def link() -> None:
            live = [x for x in searches if not x.exhausted]
            for x in searches:
                x.opposite = [o for o in live if o.flip != x.flip]

        def start_fine(end: str, lattice: Lattice, tag: str) -> None:
            source, target, holo, flip = ends[end]
            search = _Search(self, lattice, problem, checker, holo, source, target, flip,
                             f"fine-{end}{tag}")  # fmt: skip
            fine_state[end]["search"] = search
            searches.append(search)
            if not search.exhausted:
                active.append(search)
            link()

        def fine_due(end: str) -> bool:
            st = fine_state.get(end)
            if st is None or st["search"] is not None:
                return False
            sibling = coarse.get(end)
            return (
                st["boxed"]
                or sibling is None
                or sibling.exhausted
                or (
                    end == "reverse" and sum(c.expanded for c in coarse.values()) >= self.fine_after
                )
            )

        active = [s for s in searches if not s.exhausted]
        link()
        winner = None
        while winner is None:
            for end in fine_state:
                if fine_due(end):
                    start_fine(end, self.fine, "")
            if not active or time.perf_counter() - t0 > self.time_limit_s:
                break
            for s in list(active):
                end = "reverse" if s.flip else "forward"
                st = fine_state.get(end)
                # A fine search that is the only way out of its end gets the larger share.
                alone = (st is not None and s is st["search"]
                         and (st["boxed"] or end not in coarse or coarse[end].exhausted))  # fmt: skip
                if any(s.step() for _ in range(self.fine_share if alone else 1)):
                    if s.result is not None:
                        winner = s
                        break
                    active.remove(s)
                    link()
                    if (
                        st is not None
                        and s is st["search"]
                        and st["refinements"] < self.fine_refinements
                    ):
                        # Exhausted: the lattice pruned the way out. Halve its cells.
                        st["refinements"] += 1
                        lat = s.lattice
                        finer = Lattice(lat.xy_resolution / 2, lat.yaw_resolution / 2,
                                        lat.step_length, lat.n_steer)  # fmt: skip
                        start_fine(end, finer, f"/{2 ** st['refinements']}")
        stats["nodes_expanded"] = sum(s.expanded for s in searches)
        stats["nodes_by_search"] = {s.name: s.expanded for s in searches}
        stats["collision_checks"] = checker.checks
        if winner is None:
            if not active:
                return fail("search space exhausted: no collision-free path on these lattices")
            return fail(f"time limit of {self.time_limit_s:.1f} s reached")
        poses, dirs = winner.result, winner.result_dirs
        poses[0] = problem.start
        stats["search"] = winner.name + (f"+{winner.met}" if winner.met else "")
        # Belt and braces: every returned pose once more through an exact checker
        # without the sweep margin (the margin already covered what lies between samples).
        exact = CollisionChecker.from_problem(problem, margin=self.margin)
        if exact.path_collides(poses):
            return fail("internal error: the assembled path collides")
        stats["collision_checks"] = checker.checks
        return Plan(
            True,
            poses=poses,
            directions=dirs,
            planning_time_s=time.perf_counter() - t0,
            stats=stats,
        )
