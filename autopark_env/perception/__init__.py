"""The paper's LiDAR perception as a library (numpy and numba; no gymnasium).

Each step is a function that can be tested alone, in the order the paper applies them:
:func:`classify_points` (each return's height class, once per scan: the pass-through
filter's band and the kerb band are classes), :func:`region_of_interest`,
:func:`height_filter`, :func:`euclidean_clustering` (then :func:`merge_fragments`),
:func:`project_to_ground`, :func:`fit_rectangle` (``"min_area"`` or ``"l_shape"``), and
:func:`detect_slots`; :func:`perceive` runs them all on one scan (the region of interest
and the height filter as :func:`select_in_roi` over the classes).
"""

from autopark_env.perception.boxes import (
    BOX_METHODS,
    convex_hull,
    fit_rectangle,
    l_shape_rectangle,
    min_area_rectangle,
    project_to_ground,
)
from autopark_env.perception.classes import CLASS_NAMES, classify_points, select_in_roi
from autopark_env.perception.clustering import (
    ClusteringResult,
    euclidean_clustering,
    merge_fragments,
)
from autopark_env.perception.filters import height_filter
from autopark_env.perception.pipeline import PerceptionConfig, PerceptionResult, perceive
from autopark_env.perception.roi import region_of_interest
from autopark_env.perception.slots import SLOT_KINDS, detect_slots, row_posture

__all__ = [
    "BOX_METHODS",
    "CLASS_NAMES",
    "SLOT_KINDS",
    "ClusteringResult",
    "PerceptionConfig",
    "PerceptionResult",
    "classify_points",
    "convex_hull",
    "detect_slots",
    "euclidean_clustering",
    "fit_rectangle",
    "height_filter",
    "l_shape_rectangle",
    "merge_fragments",
    "min_area_rectangle",
    "perceive",
    "project_to_ground",
    "region_of_interest",
    "row_posture",
    "select_in_roi",
]
