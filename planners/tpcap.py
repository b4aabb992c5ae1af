"""TPCAP 2022 parking cases (``CaseN.csv``) as :class:`PlanningProblem` s.

The reader is :func:`autopark_env.tpcap_case.read_case` (format, origin shift and errors
documented there), shared with the env's ``autopark/TPCAP-v0``; this module hands its case
to the planners with the competition's car (:data:`autopark_env.TPCAP_CAR`) by default.
"""

from __future__ import annotations

from os import PathLike

import numpy as np

from autopark_env.tpcap_case import BOUNDS_MARGIN, SHIFT_THRESHOLD, read_case
from autopark_env.vehicle_params import TPCAP_CAR, VehicleParams
from planners.problem import PlanningProblem

__all__ = ["load_case", "load_case_with_origin", "SHIFT_THRESHOLD", "BOUNDS_MARGIN"]


def load_case_with_origin(
    path: str | PathLike, vehicle: VehicleParams = TPCAP_CAR
) -> tuple[PlanningProblem, np.ndarray]:
    """Read a TPCAP case: the problem in local coordinates, and the origin (2,) [m] subtracted.

    The origin is ``(0, 0)`` unless the case uses huge coordinates (see
    :mod:`autopark_env.tpcap_case`); world coordinates are ``local + origin``. A missing or
    malformed file raises ``ValueError`` naming the file and the value index (V1 is the
    first value) or obstacle at fault.
    """
    case = read_case(path)
    problem = PlanningProblem(case.start, case.goal, list(case.obstacles), vehicle, case.bounds)
    return problem, case.origin.copy()


def load_case(path: str | PathLike, vehicle: VehicleParams = TPCAP_CAR) -> PlanningProblem:
    """Read a TPCAP case file into a :class:`PlanningProblem` (see :func:`load_case_with_origin`)."""
    return load_case_with_origin(path, vehicle)[0]
