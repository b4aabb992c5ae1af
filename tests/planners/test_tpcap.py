"""TPCAP case reader on small case files the tests write (never the shared cases)."""

from __future__ import annotations

import math
from decimal import Decimal

import numpy as np
import pytest

from autopark_env.vehicle_params import DEFAULT_CAR, TPCAP_CAR
from planners import PlanningProblem
from planners.tpcap import load_case, load_case_with_origin


def _write(tmp_path, values, name="Case.csv") -> str:
    path = tmp_path / name
    path.write_text(",".join(str(v) for v in values) + "\n")
    return str(path)


# Start, goal (heading beyond pi), two obstacles: a clockwise square, a concave L.
SQUARE_CW = [(10, 10), (10, 12), (12, 12), (12, 10)]
L_SHAPE = [(-5, -5), (0, -5), (0, -4), (-4, -4), (-4, 0), (-5, 0)]


def _case_values(x_off=0.0, y_off=0.0):
    vals = [1.0 + x_off, 2.0 + y_off, 0.5, 6.0 + x_off, 3.0 + y_off, 4.0, 2, 4, 6]
    for poly in (SQUARE_CW, L_SHAPE):
        for x, y in poly:
            vals += [x + x_off, y + y_off]
    return vals


def test_loads_a_small_case(tmp_path):
    problem = load_case(_write(tmp_path, _case_values()))
    assert isinstance(problem, PlanningProblem)
    assert problem.vehicle == TPCAP_CAR
    np.testing.assert_allclose(problem.start, [1.0, 2.0, 0.5])
    np.testing.assert_allclose(problem.goal, [6.0, 3.0, 4.0 - 2 * math.pi])  # wrapped
    assert [len(p) for p in problem.obstacles] == [4, 6]
    np.testing.assert_allclose(problem.obstacles[1], np.array(L_SHAPE, dtype=float))
    # Bounds: start, goal and obstacles, grown by 15 m.
    assert problem.bounds == pytest.approx((-20.0, 27.0, -20.0, 27.0))


def test_other_vehicle_and_newlines(tmp_path):
    path = tmp_path / "Case.csv"
    vals = [str(v) for v in _case_values()]
    path.write_text(",".join(vals[:9]) + ",\n" + ",".join(vals[9:]) + ",\n")
    problem = load_case(str(path), vehicle=DEFAULT_CAR)
    assert problem.vehicle == DEFAULT_CAR
    assert len(problem.obstacles) == 2


def test_huge_coordinates_shift_to_the_goal_exactly(tmp_path):
    # Every coordinate is offset by ~1e9 plus 0.123456 m, written with all its digits:
    # a float64 near 4.5e9 resolves only ~1e-6 m, the decimal shift keeps them all.
    x_off, y_off = Decimal("4484378810.123456"), Decimal("-354286001.123456")
    vals = _case_values()
    is_x = [True, False, None, True, False, None, None, None, None]
    is_x += [k % 2 == 0 for k in range(len(vals) - 9)]
    text = [
        str(v) if flag is None else str(Decimal(str(v)) + (x_off if flag else y_off))
        for v, flag in zip(vals, is_x, strict=True)
    ]
    path = tmp_path / "Case13.csv"
    path.write_text(",".join(text) + "\r\n")
    problem, origin = load_case_with_origin(str(path))
    np.testing.assert_array_equal(origin, [float(x_off + 6), float(y_off + 3)])
    np.testing.assert_array_equal(problem.goal[:2], [0.0, 0.0])
    np.testing.assert_array_equal(problem.start[:2], [-5.0, -1.0])
    np.testing.assert_array_equal(problem.obstacles[0][0], [10.0 - 6.0, 10.0 - 3.0])
    np.testing.assert_array_equal(problem.obstacles[1][1], [0.0 - 6.0, -5.0 - 3.0])


def test_repeated_vertices_are_dropped(tmp_path):
    vals = [0, 0, 0, 5, 5, 0, 1, 5, 1, 1, 3, 1, 3, 1, 3, 3, 1, 1]  # (3,1) twice, ring closed
    problem = load_case(_write(tmp_path, vals))
    assert len(problem.obstacles[0]) == 3


@pytest.mark.parametrize(
    "values, match",
    [
        ([1, 2, 3], "at least 7 values"),
        ([1, 2, "x", 4, 5, 6, 0], "V3 is not a number"),
        ([1, 2, "nan", 4, 5, 6, 0], "V3 is not finite"),
        ([1, 2, 3, "", 5, 6, 0], "V4 is empty"),
        ([1, 2, 3, 4, 5, 6, 1.5], "V7 \\(number of obstacles\\)"),
        ([1, 2, 3, 4, 5, 6, 2, 4], "before all vertex counts"),
        ([1, 2, 3, 4, 5, 6, 1, 2, 0, 0, 1, 1], "V8 \\(vertex count of obstacle 1\\)"),
        ([1, 2, 3, 4, 5, 6, 1, 3, 0, 0, 1, 0, 1], "expected 14 values"),
        ([1, 2, 3, 4, 5, 6, 1, 3, 0, 0, 1, 0, 1, 1, 9], "expected 14 values"),
        (
            [1, 2, 3, 4, 5, 6, 1, 3, 0, 0, 1, 1, 2, 2],
            "obstacle 1 \\(values V9..V14\\) is degenerate",
        ),
    ],
)
def test_malformed_files_say_where(tmp_path, values, match):
    path = _write(tmp_path, values, "Bad.csv")
    with pytest.raises(ValueError, match=match) as info:
        load_case(path)
    assert "Bad.csv" in str(info.value)


@pytest.mark.parametrize("cut", [1, 3, 6])
def test_a_file_cut_short_in_its_last_number_is_rejected(tmp_path, cut):
    text = ",".join(str(v) for v in _case_values(0.123456, 0.654321)) + "\r\n"
    path = tmp_path / "Cut.csv"
    path.write_text(text[: -2 - cut])  # the same count of values, the last one shorter
    with pytest.raises(ValueError, match="Cut.csv: the file does not end with a line break"):
        load_case(str(path))
    path.write_text(text[:-2] + "  \n")  # trailing blanks before the line break are fine
    assert len(load_case(str(path)).obstacles) == 2


def test_a_self_crossing_obstacle_is_rejected_naming_its_values(tmp_path):
    bow_tie = [0, 0, 3, 3, 3, 0, 0, 1]
    path = _write(tmp_path, [1, 2, 3, 4, 5, 6, 1, 4, *bow_tie], "Bow.csv")
    with pytest.raises(ValueError, match=r"obstacle 1 \(values V9..V16\) crosses itself"):
        load_case(path)
