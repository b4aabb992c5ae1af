"""Parking planners: slot geometry, the paper's improved RRT, a plain RRT, Hybrid A*, and
the shuffle into a slot too tight for a clearance all round.

A library that knows nothing of Gymnasium: a :class:`PlanningProblem` in, a :class:`Plan` out.
"""

from planners import slot_geometry, tpcap
from planners.collision import CollisionChecker
from planners.hybrid_astar import HybridAStar, Lattice
from planners.problem import Plan, PlanningProblem
from planners.rrt import RRT, ImprovedRRT, RRTParams
from planners.shuffle import ShufflePlanner

__all__ = ["CollisionChecker", "HybridAStar", "Lattice", "Plan", "PlanningProblem", "tpcap"]
__all__ += ["RRT", "ImprovedRRT", "RRTParams", "ShufflePlanner", "slot_geometry"]
