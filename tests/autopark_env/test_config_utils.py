"""autopark_env.config_utils: the validators every typed config uses."""

from __future__ import annotations

import pytest

from autopark_env.config_utils import check_count


def test_check_count_takes_integers_from_its_lower_bound():
    assert check_count("X.n", 0) == 0
    assert check_count("X.n", 3, low=1) == 3
    for bad in (-1, 1.0, True, "2", None):
        with pytest.raises(ValueError, match=r"X\.n must be an integer >= 0"):
            check_count("X.n", bad)
    with pytest.raises(ValueError, match=r"X\.n must be an integer >= 1, got 0"):
        check_count("X.n", 0, low=1)
