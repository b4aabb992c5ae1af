"""The paper's improved RRT (section 3) and a plain car-like RRT as its baseline.

Both grow a tree of drivable edges (curvature <= ``vehicle.max_curvature``, cusps only
where the gear changes), test the car's exact footprint along every edge with
:class:`planners.collision.CollisionChecker`, join the tree to the far end with Reeds-Shepp
paths (:mod:`planners.reeds_shepp`), and shorten the result with drivable Reeds-Shepp
shortcuts. They differ in what the paper changes:

=====================  ============================  =========================================
                       ``RRT`` (plain)               ``ImprovedRRT`` (paper, section 3)
=====================  ============================  =========================================
tree root              the start pose                the parking pose: it plans the drive-out
                                                     and returns it reversed ("parking is
                                                     reversible")
random point           uniform in the bounds         uniform in the start-goal box grown by
                                                     ``region_margin``
nearest node           Euclidean                     Euclidean + ``goal_weight`` x the node's
                                                     distance to the target
new point              one arc of length ``step``    ``candidates`` points drawn in the sector
                       steered toward the sample     of +-70 deg (theta_max) about the parent's
                       (curvature clipped to the     heading, ranked by distance to the target
                       limit)                        (the paper's approach bias); the first
                                                     with a free, drivable edge is kept
heading of new node    end of the arc                eq 9: mean of the parent's heading and
                                                     the parent->node azimuth
edge                   the arc                       shortest Reeds-Shepp path to that pose
                                                     (one gear preferred) no longer than
                                                     ``edge_stretch`` x the chord
=====================  ============================  =========================================

Both try a Reeds-Shepp connection from the root to the far end first, and from every new
node within ``connect_radius`` of it, and shortcut the found path with Reeds-Shepp pieces
that remove cusps or length (half the tries straddle a cusp).

Eq 9 and drivability. A circular arc whose chord leaves at angle phi to the heading ends
with heading ``theta + 2 phi``; eq 9 asks for ``theta + phi / 2``. No single arc reaches
that pose, so the edge to it is a Reeds-Shepp path (full-lock arcs and straights), which is
drivable: one in a single gear when one of the three shortest words is, else one with a
cusp; edges that would need a long detour are rejected.

Determinism: for a given seed the result is identical as long as ``max_iterations`` ends
the search before ``max_time_s`` does (the time cap only guards the caller).
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from autopark_env.config_utils import check_range, is_integer
from autopark_env.geometry import wrap_angle
from planners.collision import CollisionChecker
from planners.problem import Plan, PlanningProblem
from planners.reeds_shepp import reeds_shepp_paths
from planners.slot_geometry import drive_segments

__all__ = ["RRT", "ImprovedRRT", "RRTParams"]


@dataclass(frozen=True)
class RRTParams:
    """Search settings shared by both RRTs."""

    max_iterations: int = 3000
    """Tree extensions tried before giving up."""
    max_time_s: float = 2.0
    """Wall-clock cap [s]; ends the search early (then the result may depend on timing)."""
    step: float = 4.0
    """Distance from the parent to a new node [m] (the new point is at most this far)."""
    goal_bias: float = 0.1
    """Probability of drawing the far end of the search as the random point."""
    connect_radius: float = 12.0
    """Nodes within this distance [m] of the far end try a Reeds-Shepp connection to it."""
    connect_candidates: int = 4
    """Reeds-Shepp words (shortest first) tried per connection."""
    check_step: float = 0.025
    """Spacing of the poses tested for collision and returned [m] (<= 0.1)."""
    margin: float = 0.0
    """Growth of the car's footprint in collision tests [m]."""
    sweep_safe: bool = True
    """Grow the checked body by half the largest displacement of any body point between two
    checked poses (``check_step`` x hypot(R + W/2, L - L_ro) / R at full lock), so that the
    continuous motion, not only the returned poses, is free (0.02 m for DEFAULT_CAR at the
    default ``check_step``; that much slot is lost at the one-manoeuvre minimum)."""
    shortcut_iterations: int = 40
    """Random shortcut attempts on the found path."""

    def __post_init__(self) -> None:
        for name in ("max_iterations", "connect_candidates", "shortcut_iterations"):
            value = getattr(self, name)
            if not is_integer(value) or value < 0:
                raise ValueError(f"RRTParams.{name} must be an integer >= 0, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.connect_candidates < 1:
            raise ValueError(
                f"RRTParams.connect_candidates must be >= 1, got {self.connect_candidates}"
            )
        check_range("RRTParams.max_time_s", self.max_time_s, 0.0, low_inclusive=False)
        check_range("RRTParams.step", self.step, 0.1, 50.0)
        check_range("RRTParams.goal_bias", self.goal_bias, 0.0, 1.0)
        check_range("RRTParams.connect_radius", self.connect_radius, 0.0)
        check_range("RRTParams.check_step", self.check_step, 0.005, 0.1)
        check_range("RRTParams.margin", self.margin, 0.0, 1.0)
        if not isinstance(self.sweep_safe, bool):
            raise ValueError(f"RRTParams.sweep_safe must be a bool, got {self.sweep_safe!r}")


class _Tree:
    """Nodes (poses), their parents and the edge (poses, gears) that reaches each."""

    def __init__(self, root: np.ndarray, capacity: int) -> None:
        self.poses = np.zeros((capacity + 1, 3))
        self.poses[0] = root
        self.parent = np.full(capacity + 1, -1, dtype=np.int64)
        self.edges: list[tuple[np.ndarray, np.ndarray] | None] = [None]
        self.n = 1

    def add(self, pose: np.ndarray, parent: int, edge: tuple[np.ndarray, np.ndarray]) -> int:
        if self.n >= len(self.poses):
            grow = np.zeros_like(self.poses)
            self.poses = np.concatenate([self.poses, grow])
            self.parent = np.concatenate([self.parent, np.full(len(grow), -1, dtype=np.int64)])
        self.poses[self.n] = pose
        self.parent[self.n] = parent
        self.edges.append(edge)
        self.n += 1
        return self.n - 1

    def branch(self, node: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """Edges from the root to ``node``, in driving order."""
        out = []
        while node > 0:
            out.append(self.edges[node])
            node = int(self.parent[node])
        return out[::-1]


class _CarRRT(ABC):
    """Machinery common to both RRTs: connections, edge checks, path assembly, shortcuts."""

    name = "rrt"

    def __init__(self, seed: int | None = 0, params: RRTParams | None = None, **overrides):
        if seed is not None and not is_integer(seed):
            raise ValueError(f"seed must be an integer or None, got {seed!r}")
        if params is not None and not isinstance(params, RRTParams):
            raise ValueError(f"params must be an RRTParams, got {type(params).__name__}")
        base = params or RRTParams()
        try:
            self.params = RRTParams(**{**base.__dict__, **overrides})
        except TypeError as err:
            known = sorted(RRTParams.__dataclass_fields__)
            raise ValueError(
                f"unknown {self.name} setting in {sorted(overrides)}; known: {known}"
            ) from err
        self.seed = seed

    # ------------------------------------------------------------------ primitives
    def _edge_free(self, poses: np.ndarray) -> bool:
        return not self._checker.path_collides(poses)

    def _rs_connect(self, a: np.ndarray, b: np.ndarray, candidates: int, max_length: float):
        """A collision-free Reeds-Shepp path a -> b (poses after a, gears), or None."""
        paths = [q for q in reeds_shepp_paths(a, b, self._radius)[:candidates]]
        # Fewer gear changes first, then shorter: a cusp costs the driver more than metres.
        for path in sorted(paths, key=lambda q: (q.cusps, q.length)):
            if path.length > max_length:
                continue
            poses, dirs = path.sample(a, self.params.check_step)
            self._n_connect += 1
            if self._edge_free(poses[1:]):
                # sample() ends on the exact end of the last segment; pin it to b.
                poses[-1] = b
                return poses[1:], dirs[1:]
        return None

    # ------------------------------------------------------------------ assembly
    @staticmethod
    def _concat(edges, first_pose: np.ndarray):
        poses = [first_pose[None, :]] + [e[0] for e in edges]
        dirs = [e[1] for e in edges]
        p = np.concatenate(poses, axis=0)
        d = np.concatenate(dirs) if dirs else np.zeros(0, dtype=int)
        d = np.concatenate([[d[0] if len(d) else 1], d]).astype(int)
        return p, d

    def _shortcut(self, poses: np.ndarray, dirs: np.ndarray, rng) -> tuple:
        """Replace stretches of the path by Reeds-Shepp paths with fewer cusps or less length.

        ``poses`` (N, 3) and ``dirs`` (N,) as in a :class:`Plan`; every replacement is
        collision-checked, so the result stays drivable and free.
        """
        p = self.params
        min_gap = max(2, int(round(1.0 / p.check_step)))
        for _ in range(p.shortcut_iterations):
            n = len(poses)
            if n < 2 * min_gap:
                break
            cusp_at = np.flatnonzero(np.diff(dirs) != 0)
            if len(cusp_at) and rng.uniform() < 0.5:
                # Half of the tries straddle a cusp: removing gear changes matters most.
                c = int(rng.choice(cusp_at))
                i = max(0, c - int(rng.integers(min_gap, 8 * min_gap)))
                j = min(n - 1, c + int(rng.integers(min_gap, 8 * min_gap)))
            else:
                i, j = sorted(int(v) for v in rng.choice(n, size=2, replace=False))
            if j - i < min_gap:
                continue
            old_len = _length(poses[i + 1 : j + 1], poses[i])
            # Gears into poses i..j+1: the cusps inside the stretch and at both of its ends.
            old_cusps = _cusps(dirs[i : j + 2])
            seg = self._rs_connect(poses[i], poses[j], p.connect_candidates, old_len + 2.0)
            if seg is None:
                continue
            new_len = _length(seg[0], poses[i])
            new_cusps = _cusps(np.concatenate([dirs[i : i + 1], seg[1], dirs[j + 1 : j + 2]]))
            if new_cusps < old_cusps or (new_cusps == old_cusps and new_len < old_len - 0.01):
                poses = np.concatenate([poses[: i + 1], seg[0], poses[j + 1 :]])
                dirs = np.concatenate([dirs[: i + 1], seg[1], dirs[j + 1 :]])
                dirs[0] = dirs[1]
        return poses, dirs

    # ------------------------------------------------------------------ the search
    def plan(self, problem: PlanningProblem) -> Plan:
        """Plan from ``problem.start`` to ``problem.goal``; never raises on a hard problem."""
        t0 = time.perf_counter()
        if not isinstance(problem, PlanningProblem):
            raise ValueError(f"problem must be a PlanningProblem, got {type(problem).__name__}")
        p = self.params
        v = problem.vehicle
        sweep = 0.0
        if p.sweep_safe:
            # Fastest body point at full lock: the outer front corner, r_fo / R per metre.
            reach = np.hypot(v.min_turning_radius + v.width / 2, v.wheelbase + v.front_overhang)
            sweep = 0.5 * p.check_step * float(reach) / v.min_turning_radius
        self._checker = CollisionChecker.from_problem(problem, p.margin + sweep)
        self._radius = problem.vehicle.min_turning_radius
        self._n_connect = 0
        rng = np.random.default_rng(self.seed)
        stats = {"nodes_expanded": 0, "tree_size": 1, "iterations": 0}

        def fail(reason: str) -> Plan:
            stats["collision_checks"] = self._checker.checks
            return Plan.failure(reason, time.perf_counter() - t0, **stats)

        if self._checker.collides(problem.start):
            return fail("start pose collides with an obstacle or leaves the bounds")
        if self._checker.collides(problem.goal):
            return fail("goal pose collides with an obstacle or leaves the bounds")
        root, target = self._root_and_target(problem)
        tree = _Tree(root, min(p.max_iterations, 100000))
        found = None
        direct = self._rs_connect(root, target, p.connect_candidates, math.inf)
        if direct is not None:
            found = (0, direct)
        it = 0
        while found is None and it < p.max_iterations:
            if time.perf_counter() - t0 > p.max_time_s:
                return fail(f"time cap {p.max_time_s} s reached after {it} iterations")
            it += 1
            new = self._extend(tree, target, problem, rng)
            if new is None:
                continue
            stats["nodes_expanded"] += 1
            q = tree.poses[new]
            if np.hypot(*(q[:2] - target[:2])) <= p.connect_radius:
                seg = self._rs_connect(q, target, p.connect_candidates, math.inf)
                if seg is not None:
                    found = (new, seg)
        stats["iterations"] = it
        stats["tree_size"] = tree.n
        stats["connection_paths_checked"] = self._n_connect
        if found is None:
            return fail(f"no path found in {p.max_iterations} iterations ({tree.n} nodes)")
        node, last = found
        edges = tree.branch(node) + [last]
        poses, dirs = self._concat(edges, root)
        stats["cusps_before_shortcut"] = _cusps(dirs)
        stats["length_before_shortcut"] = _length(poses[1:], poses[0])
        poses, dirs = self._shortcut(poses, dirs, rng)
        poses, dirs = self._orient(poses, dirs)
        stats["collision_checks"] = self._checker.checks
        return Plan(
            success=True,
            poses=poses,
            directions=dirs,
            planning_time_s=time.perf_counter() - t0,
            stats=stats,
        )

    # Subclass hooks -----------------------------------------------------------------
    @abstractmethod
    def _root_and_target(self, problem) -> tuple[np.ndarray, np.ndarray]:
        """The tree's root pose and the pose it grows toward."""

    @abstractmethod
    def _extend(self, tree: _Tree, target: np.ndarray, problem, rng) -> int | None:
        """Try one extension; the new node's index, or None."""

    def _orient(self, poses, dirs):
        """Turn the root-to-target path into a start-to-goal path."""
        return poses, dirs


def _length(poses: np.ndarray, start: np.ndarray) -> float:
    pts = np.concatenate([start[None, :2], poses[:, :2]])
    return float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))


def _cusps(dirs: np.ndarray) -> int:
    return int(np.count_nonzero(np.diff(dirs) != 0)) if len(dirs) > 1 else 0


class RRT(_CarRRT):
    """Plain car-like RRT from the start: uniform samples, one steered arc per extension.

    Parameters
    ----------
    seed : int or None
        Seed of the planner's own ``numpy.random.Generator``.
    params : RRTParams, optional; keyword overrides of its fields are accepted.
    """

    name = "RRT"

    def _root_and_target(self, problem):
        return problem.start, problem.goal

    def _extend(self, tree, target, problem, rng):
        p = self.params
        x0, x1, y0, y1 = problem.bounds
        if rng.uniform() < p.goal_bias:
            sample = target[:2]
        else:
            sample = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        d2 = np.sum((tree.poses[: tree.n, :2] - sample) ** 2, axis=1)
        near = int(np.argmin(d2))
        q = tree.poses[near]
        dist = math.sqrt(float(d2[near]))
        if dist < 1e-6:
            return None
        az = math.atan2(sample[1] - q[1], sample[0] - q[0]) - q[2]
        gear = 1 if math.cos(az) >= 0 else -1
        phi = wrap_angle(az if gear > 0 else az - math.pi)  # chord angle in the gear's frame
        length = min(p.step, dist)
        # The arc whose chord points at the sample has curvature 2 sin(phi) / chord.
        kappa = float(np.clip(2.0 * math.sin(phi) / max(dist, 1e-9), -1 / self._radius,
                              1 / self._radius))  # fmt: skip
        poses, dirs = drive_segments(q, ((kappa * gear, gear * length),), p.check_step)
        if not self._edge_free(poses[1:]):
            return None
        return tree.add(poses[-1], near, (poses[1:], dirs[1:]))


class ImprovedRRT(_CarRRT):
    """The paper's improved RRT: drive-out tree from the parking pose, returned reversed.

    Parameters
    ----------
    seed : int or None
        Seed of the planner's own ``numpy.random.Generator``.
    params : RRTParams, optional; keyword overrides of its fields are accepted.
    theta_max_deg : float
        Half-angle of the sector about the parent's heading that new points are drawn in
        (the paper's maximum turning angle, 70 deg).
    goal_weight : float
        Weight of a node's distance to the target in the nearest-node choice.
    reverse_probability : float
        Probability that an extension drives in reverse (lets the drive-out shuffle in a
        slot below the one-manoeuvre minimum).
    edge_stretch : float
        Longest accepted edge, as a multiple of its chord.
    region_margin : float
        Random points are drawn in the start-goal bounding box grown by this [m]
        (clipped to the bounds).
    candidates : int
        New points drawn in the sector per extension; the one nearest the target whose
        edge is drivable and free is kept.
    min_step : float
        Shortest parent-to-node distance drawn [m] (the longest is ``params.step``).
    """

    name = "ImprovedRRT"

    def __init__(
        self,
        seed: int | None = 0,
        params: RRTParams | None = None,
        theta_max_deg: float = 70.0,
        goal_weight: float = 0.5,
        reverse_probability: float = 0.2,
        edge_stretch: float = 1.6,
        region_margin: float = 6.0,
        candidates: int = 6,
        min_step: float = 0.5,
        **overrides,
    ) -> None:
        super().__init__(seed, params, **overrides)
        self.theta_max = math.radians(check_range("theta_max_deg", theta_max_deg, 1.0, 90.0))
        self.goal_weight = check_range("goal_weight", goal_weight, 0.0, 10.0)
        self.reverse_probability = check_range("reverse_probability", reverse_probability, 0, 1)
        self.edge_stretch = check_range("edge_stretch", edge_stretch, 1.0, 10.0)
        self.region_margin = check_range("region_margin", region_margin, 0.0)
        if not is_integer(candidates) or candidates < 1:
            raise ValueError(f"candidates must be an integer >= 1, got {candidates!r}")
        self.candidates = int(candidates)
        self.min_step = check_range("min_step", min_step, 0.05, self.params.step)

    def _root_and_target(self, problem):
        # Parking is reversible: grow the drive-out from the parking pose toward the start.
        m = self.region_margin
        lo = np.minimum(problem.start[:2], problem.goal[:2]) - m
        hi = np.maximum(problem.start[:2], problem.goal[:2]) + m
        x0, x1, y0, y1 = problem.bounds
        self._region = (max(lo[0], x0), min(hi[0], x1), max(lo[1], y0), min(hi[1], y1))
        return problem.goal, problem.start

    def _extend(self, tree, target, problem, rng):
        p = self.params
        x0, x1, y0, y1 = self._region
        if rng.uniform() < p.goal_bias:
            sample = target[:2]
        else:
            sample = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        pts = tree.poses[: tree.n, :2]
        score = np.hypot(*(pts - sample).T) + self.goal_weight * np.hypot(*(pts - target[:2]).T)
        near = int(np.argmin(score))
        q = tree.poses[near]
        gear = -1 if rng.uniform() < self.reverse_probability else 1
        heading = q[2] if gear > 0 else q[2] + math.pi
        # theta_max bounds the space of new points: a sector about the parent's heading
        # (in the gear's direction), from which the candidates are drawn.
        k = self.candidates
        az = rng.uniform(-self.theta_max, self.theta_max, size=k)
        dist = rng.uniform(self.min_step, p.step, size=k)
        cand = q[:2] + dist[:, None] * np.column_stack([np.cos(heading + az), np.sin(heading + az)])
        # The distance to the target ranks the candidates (the paper's approach bias).
        order = np.argsort(np.hypot(*(cand - target[:2]).T))
        # First pass: edges in one gear only; second pass: edges with a cusp. Eq 9 headings
        # often need an S-bend that only a cusp makes short (see the module docstring).
        for max_cusps in (0, 2):
            for i in order:
                # Eq 9: the new heading is the mean of the parent's and the parent->node azimuth.
                new = np.array([cand[i, 0], cand[i, 1], wrap_angle(q[2] + az[i] / 2.0)])
                if max_cusps == 0 and self._checker.collides(new):
                    dist[i] = -1.0  # remember: the node itself is blocked
                if dist[i] < 0:
                    continue
                limit = self.edge_stretch * dist[i]
                paths = [
                    w
                    for w in reeds_shepp_paths(q, new, self._radius)[:3]
                    if w.length <= limit and w.cusps <= max_cusps
                ]
                if not paths:
                    continue
                path = min(paths, key=lambda w: (w.cusps, w.length))
                poses, dirs = path.sample(q, p.check_step)
                poses[-1] = new
                if not self._edge_free(poses[1:]):
                    continue
                return tree.add(new, near, (poses[1:], dirs[1:]))
        return None

    def _orient(self, poses, dirs):
        # The tree holds the drive-out S -> start; the parking path is it driven backwards:
        # reversed order, and the gear into pose j is minus the gear into pose n - j + 1.
        rp = poses[::-1].copy()
        rd = -dirs[::-1]
        rd = np.concatenate([[rd[0]], rd[:-1]]) if len(rd) > 1 else rd
        return rp, rd.astype(int)
