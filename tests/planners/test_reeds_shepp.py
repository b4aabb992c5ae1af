"""Reeds-Shepp paths: every word reaches the goal, the shortest is never beaten, sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopark_env.geometry import wrap_angle
from planners import reeds_shepp as rs


def _random_goals(rng, n, spread=6.0):
    goals = np.column_stack(
        [
            rng.uniform(-spread, spread, n),
            rng.uniform(-spread, spread, n),
            rng.uniform(-np.pi, np.pi, n),
        ]
    )
    goals[: n // 4, :2] *= 0.15  # many close, where the CCCC and CCSCC words matter
    return goals


def test_every_candidate_word_reaches_the_goal():
    rng = np.random.default_rng(0)
    dropped = 0
    for x, y, phi in _random_goals(rng, 3000):
        words, _, n = rs._valid_candidates(x, y, phi, rs.WORD_CODES)
        assert len(words) >= 1
        dropped += n - len(words)
    # The generator's formulas are all right: the re-integration check drops nothing.
    assert dropped == 0


def test_shortest_is_never_longer_than_a_random_composed_path():
    # Drive a random sequence of arcs and straights; the shortest Reeds-Shepp path to
    # where it ends can only be shorter or equal (it is optimal).
    rng = np.random.default_rng(1)
    for _ in range(1500):
        k = int(rng.integers(1, 5))
        segs = tuple(
            (str(rng.choice(list("LSR"))), float(rng.uniform(-2.0, 2.0))) for _ in range(k)
        )
        poses, _ = rs.sample_segments((0.0, 0.0, 0.0), segs, 1.0, 0.5)
        driven = sum(abs(d) for _, d in segs)
        assert rs.reeds_shepp_length((0.0, 0.0, 0.0), poses[-1], 1.0) <= driven + 1e-7


@pytest.mark.parametrize(
    "goal, length",
    [
        ((2.0, 0.0, 0.0), 2.0),
        ((-3.0, 0.0, 0.0), 3.0),
        ((0.0, 2.0, math.pi), math.pi),  # half a left circle
        ((math.sin(1.0), 1.0 - math.cos(1.0), 1.0), 1.0),  # one radian of left arc
    ],
)
def test_known_lengths(goal, length):
    assert rs.reeds_shepp_length((0.0, 0.0, 0.0), goal, 1.0) == pytest.approx(length, abs=1e-9)


def test_symmetric_and_scales_with_radius():
    rng = np.random.default_rng(2)
    for g in _random_goals(rng, 200):
        a = rs.reeds_shepp_length(np.zeros(3), g, 1.0)
        b = rs.reeds_shepp_length(g, np.zeros(3), 1.0)
        assert a == pytest.approx(b, abs=1e-7)
        scaled = np.array([3 * g[0], 3 * g[1], g[2]])
        assert rs.reeds_shepp_length(np.zeros(3), scaled, 3.0) == pytest.approx(3 * a, rel=1e-7)


def test_batch_length_matches_scalar_and_paths():
    rng = np.random.default_rng(3)
    starts = _random_goals(rng, 50)
    goal = np.array([1.0, -2.0, 0.5])
    batch = rs.reeds_shepp_length(starts, goal, 2.5)
    for s, b in zip(starts, batch, strict=True):
        assert b == pytest.approx(rs.reeds_shepp_length(s, goal, 2.5), abs=1e-12)
        assert b == pytest.approx(rs.reeds_shepp_shortest(s, goal, 2.5).length, abs=1e-9)


@pytest.mark.parametrize("seed", [4, 5])
def test_sampled_path_is_drivable(seed):
    rng = np.random.default_rng(seed)
    radius, step = 3.0, 0.1
    for _ in range(40):
        start = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-np.pi, np.pi)])
        goal = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-np.pi, np.pi)])
        path = rs.reeds_shepp_shortest(start, goal, radius)
        poses, dirs = path.sample(start, step)
        np.testing.assert_allclose(poses[0], start, atol=1e-12)
        np.testing.assert_allclose(poses[-1, :2], goal[:2], atol=1e-6)
        assert abs(wrap_angle(poses[-1, 2] - goal[2])) < 1e-6
        ds = np.hypot(*np.diff(poses[:, :2], axis=0).T)
        assert ds.max() <= step + 1e-9
        dyaw = np.abs(wrap_angle(np.diff(poses[:, 2])))
        # Chord ds spans dyaw of an arc of radius >= R: 2 sin(dyaw / 2) / ds <= 1 / R.
        assert np.all(2 * np.sin(dyaw / 2) <= ds / radius + 1e-9)
        # The gear into each pose is the sign of the motion along the heading.
        d = np.diff(poses[:, :2], axis=0)
        along = d[:, 0] * np.cos(poses[:-1, 2]) + d[:, 1] * np.sin(poses[:-1, 2])
        moving = ds > 1e-9
        assert np.all(np.sign(along[moving]) == dirs[1:][moving])
        assert int(np.count_nonzero(np.diff(dirs) != 0)) == path.cusps
        assert np.sum(ds) == pytest.approx(path.length, rel=2e-3)  # chords under arcs


def test_paths_are_sorted_and_distinct():
    paths = rs.reeds_shepp_paths((0.0, 0.0, 0.0), (1.0, 1.5, 2.0), 1.0)
    lengths = [p.length for p in paths]
    assert lengths == sorted(lengths)
    assert len(paths) > 3
    assert len({p.segments for p in paths}) == len(paths)


def test_bad_input_raises():
    with pytest.raises(ValueError, match="radius"):
        rs.reeds_shepp_paths((0, 0, 0), (1, 1, 1), 0.0)
    with pytest.raises(ValueError, match="shape"):
        rs.reeds_shepp_paths((0, 0), (1, 1, 1), 1.0)
    with pytest.raises(ValueError, match="step"):
        rs.sample_segments((0, 0, 0), (("L", 1.0),), 1.0, 0.0)
