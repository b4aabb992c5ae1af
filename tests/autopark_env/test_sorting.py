"""The kernels' stable argsort against numpy's stable sort."""

from __future__ import annotations

import numpy as np
import pytest

from autopark_env.sorting import stable_argsort


@pytest.mark.parametrize("n", [0, 1, 2, 15, 16, 17, 31, 32, 33, 100, 1000, 4099])
def test_matches_numpys_stable_argsort(n):
    rng = np.random.default_rng(n)
    floats = rng.normal(size=n)
    ties = rng.integers(0, max(n // 4, 1), size=n)  # many equal keys: order must be kept
    for keys in (floats, ties, ties.astype(np.float64), -ties, np.sort(floats)[::-1].copy()):
        assert np.array_equal(stable_argsort(keys), np.argsort(keys, kind="stable"))


def test_strided_view():
    xy = np.random.default_rng(0).integers(0, 20, size=(500, 2)).astype(np.float64)
    assert np.array_equal(stable_argsort(xy[:, 0]), np.argsort(xy[:, 0], kind="stable"))
