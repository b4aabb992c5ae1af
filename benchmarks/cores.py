"""Pinning a benchmark process to one core, so its timings are those of one core."""

from __future__ import annotations

import os


def pin_to_one_core() -> bool:
    """Pin this process to the lowest-numbered core it may run on; False where the OS
    does not allow it (the timings are then those of a process free to migrate)."""
    if not hasattr(os, "sched_setaffinity"):
        return False
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    except OSError:
        return False
    return True
