"""Fewest-gear-shift plans into a slot too tight for a clearance all round (TPCAP case 7).

A slot a few decimetres longer than the car is entered by shuffling: short moves at a
fixed steering angle, each driven until the car is about to touch what is ahead, then the
other gear. Hybrid A* finds such plans only at a clearance the car cannot keep closed loop:
in TPCAP case 7 (5.19 m for a 4.69 m car) a 5 cm clearance around the body leaves 0.10 m of
the 0.50 m along the slot, and the car at 22 deg across it needs 0.39 m more than at 0 deg,
so the moves shrink to a few centimetres and run into the hundreds.

What a tracked car gets wrong in such a slot is mostly where it stops: it overruns or
falls short of a move's end by a few centimetres, along the way it drives. So the search
keeps two margins apart:

* ``clearance``: the body is grown by this much on every side, for every pose of a move
  (localisation and tracking off the arc);
* ``stop_slack``: each move ends this far (arc length) before the grown body would touch,
  and the car may overrun every stop by that much along the arc it drives.

The search runs from the goal outward (the slot is where the moves are few and short; from
the aisle there are too many), as a Dijkstra on (gear shifts, length). Each node is a pose
and the gear of the move that reached it. From a node, a move in either gear at each of
``n_curvatures`` curvatures (the full range, ``steer_reserve`` kept back) is driven, in
time reversed, until the grown body would touch (then ``stop_slack`` short of it) or for
``piece`` metres where it is free (a piece may be continued in the same gear at no shift).
A pose the car will stop at (a change of gear, or the goal) must leave it
``overrun_share`` of ``stop_slack`` to overrun, along the arc it arrives on. The search
starts from every pose within ``goal_position_tol`` / ``goal_heading_tol`` of the goal (a
grid of 2 cm and 0.5 deg): in such a slot the goal's tolerance is worth many moves (in
case 7, 42 of 67; ``docs/experiments.md``).

It ends at the first node, in the order of the search, that the start reaches:

* from inside the tight space (a replan after a move ended off its cusp): by up to
  ``start_moves`` moves of the same kind driven forward in time from the start, whose end
  lies in the node's cell of ``meet_xy`` / ``meet_yaw`` and arrives in the gear the
  node's move leaves in the other (a stop). The plan then jumps from that end to the
  node, by at most the cell's size;
* from out in the open (the node and the start both keep ``exit_clearance``, and so does
  a piece of a move either way): by Hybrid A* at that clearance (``connect_time_s``
  each, at most ``connect_tries`` nodes).

Cells of ``cell_xy`` / ``cell_yaw`` prune the search; ``time_limit_s`` caps it.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, replace

import numpy as np

from autopark_env.geometry import wrap_angle
from planners.collision import CollisionChecker, pose_on_arc
from planners.hybrid_astar import HybridAStar
from planners.problem import Plan, PlanningProblem

__all__ = ["ShufflePlanner"]

_CHECK_STEP = 0.005
"""Spacing of the checked poses along a move [m]: a body corner moves under 1 cm between two."""


def _arc_poses(pose, kappa: float, d: float, step: float) -> np.ndarray:
    """Poses (n, 3) along the arc from ``pose`` (included) over signed length ``d``."""
    n = max(1, math.ceil(abs(d) / step - 1e-9))
    x, y, yaw = (float(v) for v in pose)
    return np.array([pose_on_arc(x, y, yaw, kappa, d * i / n) for i in range(n + 1)])


@dataclass(frozen=True)
class _Node:
    pose: tuple[float, float, float]
    gear: int
    """Gear of the (time-reversed) move that reached this node; 0 at the goal."""
    kappa: float
    length: float
    """Arc length of that move [m]."""
    parent: int
    shifts: int


@dataclass(frozen=True)
class ShufflePlanner:
    """Fewest-gear-shift plans by moves driven to contact; ``plan(problem) -> Plan``.

    See the module docstring. All lengths in metres, angles in radians.

    Parameters
    ----------
    clearance, stop_slack, overrun_share
        The body's growth on every side; how far short of contact a move ends, along its
        arc; the share of that slack a stop must leave along the arc it arrives on (the
        move that reached it ends the full slack short along its own arc).
    goal_position_tol, goal_heading_tol
        The goal region the search starts from (keep it inside the env's tolerance).
    n_curvatures, steer_reserve
        Curvatures of the moves, evenly over the range the car turns with
        ``steer_reserve`` of its steering kept back for the tracker.
    piece
        A free move is cut into pieces this long (continued at no gear shift).
    cell_xy, cell_yaw
        Cells of the search: one node per cell and gear.
    exit_clearance, connect_time_s, connect_tries
        From out in the open: Hybrid A* at this clearance, each try capped, to this many
        nodes.
    start_moves, meet_xy, meet_yaw
        From inside the tight space: the start's moves, and the cells they meet the tree in.
    time_limit_s
        Cap of the whole plan [s].
    motion_resolution
        Spacing of the returned poses along each move.
    """

    clearance: float = 0.02
    stop_slack: float = 0.02
    overrun_share: float = 0.75
    goal_position_tol: float = 0.12
    goal_heading_tol: float = math.radians(2.0)
    n_curvatures: int = 5
    steer_reserve: float = 0.05
    piece: float = 0.5
    cell_xy: float = 0.01
    cell_yaw: float = math.radians(0.25)
    exit_clearance: float = 0.1
    start_moves: int = 3
    meet_xy: float = 0.015
    meet_yaw: float = math.radians(0.4)
    connect_time_s: float = 2.0
    connect_tries: int = 3
    time_limit_s: float = 20.0
    motion_resolution: float = 0.02

    def __post_init__(self) -> None:
        for name in (
            "clearance", "stop_slack", "goal_position_tol", "goal_heading_tol", "exit_clearance"
        ):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"ShufflePlanner.{name} must be a finite number >= 0, got {value}")
        for name in (
            "piece", "cell_xy", "cell_yaw", "meet_xy", "meet_yaw", "connect_time_s",
            "time_limit_s", "motion_resolution",
        ):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"ShufflePlanner.{name} must be a finite number > 0, got {value}")
        if not (isinstance(self.n_curvatures, int) and self.n_curvatures >= 2):
            raise ValueError(
                f"ShufflePlanner.n_curvatures must be an int >= 2, got {self.n_curvatures}"
            )
        for name in ("start_moves", "connect_tries"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 0):
                raise ValueError(f"ShufflePlanner.{name} must be an int >= 0, got {value!r}")
        if not 0.0 <= self.overrun_share <= 1.0:
            raise ValueError(
                f"ShufflePlanner.overrun_share must be in [0, 1], got {self.overrun_share}"
            )
        if not 0.0 <= self.steer_reserve < 1.0:
            raise ValueError(
                f"ShufflePlanner.steer_reserve must be in [0, 1), got {self.steer_reserve}"
            )

    def plan(self, problem: PlanningProblem) -> Plan:
        t0 = time.perf_counter()
        deadline = t0 + self.time_limit_s
        car = problem.vehicle
        k_max = math.tan((1.0 - self.steer_reserve) * car.max_steer) / car.wheelbase
        kappas = np.linspace(-k_max, k_max, self.n_curvatures)
        grown = CollisionChecker(problem.obstacles, car, problem.bounds, margin=self.clearance)
        clear = CollisionChecker(problem.obstacles, car, problem.bounds, margin=self.exit_clearance)
        start = problem.start
        if grown.collides(start):
            return Plan.failure("start pose inside the clearance", time.perf_counter() - t0)
        open_start = self._is_exit(tuple(start), clear, k_max)
        ends = {} if open_start else self._start_ends(start, kappas, grown)

        nodes: list[_Node] = []
        heap: list = []
        for pose in self._goal_poses(problem.goal, grown):
            heap.append((0, 0.0, len(heap), pose, 0, 0.0, 0.0, -1))
        if not heap:
            return Plan.failure(
                "no pose near the goal keeps the clearance", time.perf_counter() - t0
            )
        heapq.heapify(heap)
        seen: set = set()
        tie = len(heap)
        tries = 0
        while heap:
            if time.perf_counter() > deadline:
                return Plan.failure(
                    f"time limit ({self.time_limit_s} s) after {len(nodes)} nodes",
                    time.perf_counter() - t0,
                    nodes_expanded=len(nodes),
                )
            shifts, length, _, pose, gear, kappa, move, parent = heapq.heappop(heap)
            key = (
                round(pose[0] / self.cell_xy),
                round(pose[1] / self.cell_xy),
                round(wrap_angle(pose[2]) / self.cell_yaw),
                gear,
            )
            if key in seen:
                continue
            seen.add(key)
            nodes.append(_Node(pose, gear, kappa, move, parent, shifts))
            me = len(nodes) - 1
            if open_start:
                exit_ = tries < self.connect_tries and self._is_exit(pose, clear, k_max)
                head = self._open_way(pose, problem, deadline) if exit_ else None
                tries += int(exit_)
            else:
                # The start's moves end in this cell, arriving in the gear this node's
                # move leaves in the other (0 at the goal: any).
                head = ends.get(self._meet_key(pose, gear))
                if head is None and gear == 0:
                    head = ends.get(self._meet_key(pose, 1)) or ends.get(self._meet_key(pose, -1))
            if head is not None:
                return self._assemble(head, nodes, me, t0)
            contact = parent >= 0 and move < self.piece - 1e-9
            pose_arr = np.array(pose)
            for g in (1, -1):
                if gear == g and contact:
                    continue  # it stopped at contact in this direction
                stop_here = gear != g  # a gear change (or the goal): the car stands here
                free = grown.arcs_free_length(
                    pose_arr, kappas, np.full(kappas.shape, float(g)), self.piece, _CHECK_STEP
                )
                for k, f in zip(kappas, free, strict=True):
                    if stop_here and self.stop_slack > 0.0:
                        # Arriving here forward in time the car drives gear -g along k.
                        over = grown.arcs_free_length(
                            pose_arr, [k], [-float(g)], self.stop_slack, _CHECK_STEP
                        )[0]
                        if over < self.overrun_share * self.stop_slack:
                            continue
                    if f >= self.piece - 1e-9:
                        d = self.piece
                    else:
                        d = f - self.stop_slack
                        if d < 0.01:
                            continue
                    q = pose_on_arc(*pose, float(k), g * d)
                    tie += 1
                    ns = shifts + (1 if gear not in (0, g) else 0)
                    heapq.heappush(heap, (ns, length + d, tie, q, g, float(k), d, me))
        return Plan.failure(
            f"search exhausted after {len(nodes)} nodes", time.perf_counter() - t0,
            nodes_expanded=len(nodes),
        )  # fmt: skip

    def _goal_poses(self, goal, grown: CollisionChecker) -> list[tuple[float, float, float]]:
        """Poses within the goal's tolerance that keep the clearance, nearest first."""
        tol_p, tol_h = self.goal_position_tol, self.goal_heading_tol
        offsets = np.arange(-tol_p, tol_p + 1e-9, 0.02) if tol_p > 0 else np.zeros(1)
        turns = np.arange(-tol_h, tol_h + 1e-9, math.radians(0.5)) if tol_h > 0 else np.zeros(1)
        c, s = math.cos(goal[2]), math.sin(goal[2])
        out = []
        for u in offsets:
            for v in offsets:
                if math.hypot(u, v) > tol_p + 1e-9:
                    continue
                for w in turns:
                    pose = (goal[0] + c * u - s * v, goal[1] + s * u + c * v, goal[2] + w)
                    if not grown.collides(np.array(pose)):
                        out.append((math.hypot(u, v) + abs(w), pose))
        out.sort(key=lambda item: item[0])
        return [pose for _, pose in out]

    def _is_exit(self, pose, clear: CollisionChecker, k: float) -> bool:
        """Out in the open: the pose keeps ``exit_clearance``, and so does a move of a piece's
        length in each gear (at full lock either way or straight)."""
        kappas = np.array([-k, 0.0, k, -k, 0.0, k])
        gears = np.array([1.0, 1.0, 1.0, -1.0, -1.0, -1.0])
        free = clear.arcs_free_length(np.array(pose), kappas, gears, self.piece, 0.05)
        ok = free >= self.piece - 1e-9
        return bool(ok[:3].any() and ok[3:].any())

    def _meet_key(self, pose, gear: int) -> tuple[int, int, int, int]:
        return (
            round(pose[0] / self.meet_xy),
            round(pose[1] / self.meet_xy),
            round(wrap_angle(pose[2]) / self.meet_yaw),
            gear,
        )

    def _start_ends(self, start, kappas: np.ndarray, grown: CollisionChecker) -> dict:
        """Where up to ``start_moves`` moves from ``start`` (forward in time, each to contact
        less the stop slack) end: meet cell -> (poses, gears) of the way there, fewest first."""
        ends: dict = {}
        zero = (np.asarray(start, dtype=float)[None, :], np.zeros(1, dtype=int))
        layer = [(tuple(float(v) for v in start), 0, False, zero)]
        for pose, gear, _, way in layer:
            ends.setdefault(self._meet_key(pose, gear), way)
        for _ in range(self.start_moves):
            nxt = []
            for pose, gear, contact, way in layer:
                for g in (1, -1):
                    if gear == g and contact:
                        continue
                    free = grown.arcs_free_length(
                        np.array(pose), kappas, np.full(kappas.shape, float(g)), self.piece,
                        _CHECK_STEP,
                    )  # fmt: skip
                    for k, f in zip(kappas, free, strict=True):
                        full = f >= self.piece - 1e-9
                        d = self.piece if full else f - self.stop_slack
                        if d < 0.01:
                            continue
                        piece = _arc_poses(pose, float(k), g * d, self.motion_resolution)
                        end = tuple(float(v) for v in piece[-1])
                        moved = (
                            np.concatenate([way[0], piece[1:]]),
                            np.concatenate([way[1], np.full(len(piece) - 1, g, dtype=int)]),
                        )
                        ends.setdefault(self._meet_key(end, g), moved)
                        nxt.append((end, g, not full, moved))
            layer = nxt
        return ends

    def _open_way(self, pose, problem, deadline):
        """Hybrid A* from the start to ``pose`` at ``exit_clearance``: poses and gears, or None."""
        budget = min(self.connect_time_s, max(0.1, deadline - time.perf_counter()))
        sub = replace(problem, goal=np.array(pose))
        plan = HybridAStar(time_limit_s=budget, margin=self.exit_clearance).plan(sub)
        if plan.success:
            return plan.poses, plan.directions
        return None

    def _assemble(self, head, nodes: list[_Node], last: int, t0: float) -> Plan:
        """The start's way to node ``last``, then the search's moves back to the goal."""
        poses = [np.asarray(head[0], dtype=float)]
        dirs = [np.asarray(head[1], dtype=int)]
        i = last
        while nodes[i].parent >= 0:
            node = nodes[i]
            # The search drove from the parent in gear node.gear; forward in time the car
            # drives from this node back to the parent, in the other gear.
            piece = _arc_poses(
                node.pose, node.kappa, -node.gear * node.length, self.motion_resolution
            )
            poses.append(piece[1:])
            dirs.append(np.full(len(piece) - 1, -node.gear, dtype=int))
            i = node.parent
        all_poses = np.concatenate(poses, axis=0)
        all_poses[:, 2] = wrap_angle(all_poses[:, 2])
        all_dirs = np.concatenate(dirs)
        return Plan(
            success=True,
            poses=all_poses,
            directions=all_dirs,
            planning_time_s=time.perf_counter() - t0,
            stats={"nodes_expanded": len(nodes), "search_shifts": nodes[last].shifts},
        )
