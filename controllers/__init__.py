"""Fuzzy speed control (the paper's brake and accelerator controllers) and path tracking.

Numbers in, numbers out: no gymnasium, no planners.
"""

from controllers.fuzzy import (
    AcceleratorFuzzyController,
    BrakeFuzzyController,
    FuzzySpeedController,
    SugenoController,
)
from controllers.tracking import PathTracker, TrackerConfig, TrackingCommand, split_at_cusps

__all__ = [
    "AcceleratorFuzzyController",
    "BrakeFuzzyController",
    "FuzzySpeedController",
    "SugenoController",
    "PathTracker",
    "TrackerConfig",
    "TrackingCommand",
    "split_at_cusps",
]
