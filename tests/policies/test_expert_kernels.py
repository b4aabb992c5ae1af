"""The expert's compiled geometry against plain numpy and scipy references, to the bit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from agents.policies.expert import clearance
from agents.policies.expert.faces import _percentile, face_position, refine_rectangle
from agents.policies.expert.slot_estimate import _inlier_counts, _ransac_line, fit_kerb_line


def _reference_far_from(points, others, distance):
    d, _ = cKDTree(others).query(points, distance_upper_bound=distance)
    return ~np.isfinite(d)


def test_far_from_answers_what_the_kd_tree_answers():
    rng = np.random.default_rng(0)
    others = rng.uniform(-10, 10, (3000, 2))
    points = np.concatenate(
        [
            rng.uniform(-12, 12, (3000, 2)),
            others[:300] + rng.normal(0, 0.1, (300, 2)),  # near the clearance
            others[:50] + [0.15, 0.0],  # on it, to the last bit or nearly
            others[50:100] + [0.0, -0.15],
        ]
    )
    np.testing.assert_array_equal(
        clearance.far_from(points, others, 0.15), _reference_far_from(points, others, 0.15)
    )
    assert clearance.far_from(points, np.zeros((0, 2)), 0.15).all()
    assert clearance.far_from(np.zeros((0, 2)), others, 0.15).shape == (0,)


def test_far_from_leaves_distances_at_the_clearance_to_the_kd_tree(monkeypatch):
    others = np.array([[0.0, 0.0], [5.0, 5.0]])
    points = np.array([[0.15, 0.0], [0.0, 0.3], [0.1, 0.0]])
    asked = []
    tree = clearance._tree_far_from

    def spy(pts, oth, distance):
        asked.append(len(pts))
        return tree(pts, oth, distance)

    monkeypatch.setattr(clearance, "_tree_far_from", spy)
    got = clearance.far_from(points, others, 0.15)
    np.testing.assert_array_equal(got, _reference_far_from(points, others, 0.15))
    assert asked == [1]  # only the point at the clearance


def _reference_ransac(pts, yaw_hint, rng, iterations, inlier_distance):
    """The RANSAC loop with one pair drawn and counted per iteration, in numpy."""
    best, best_count = None, 0
    for _ in range(iterations):
        a, b = rng.integers(0, len(pts), size=2)
        d = pts[b] - pts[a]
        norm = math.hypot(d[0], d[1])
        if norm < 1.0:
            continue
        dyaw = (math.atan2(d[1], d[0]) - yaw_hint + math.pi / 2) % math.pi - math.pi / 2
        if abs(dyaw) > math.radians(20.0):
            continue
        normal = np.array([-d[1], d[0]]) / norm
        count = int(np.count_nonzero(np.abs((pts - pts[a]) @ normal) < inlier_distance))
        if count > best_count:
            best_count, best = count, (pts[a], normal)
    return best, best_count


@pytest.mark.parametrize("seed", range(4))
def test_ransac_line_is_the_one_pair_per_iteration_loop(seed):
    rng = np.random.default_rng(seed)
    u = rng.uniform(-10, 10, 600)
    kerb = np.column_stack([u, 0.05 * u + rng.normal(0, 0.05, 600)])
    pts = np.concatenate([kerb, rng.uniform(-10, 10, (300, 2))])
    # Points exactly on the band's edge of one line: counted by numpy's own arithmetic.
    edge = np.array([[0.0, 0.2], [3.0, -0.2], [0.0, 0.0], [3.0, 0.0]])
    pts = np.concatenate([pts, edge])
    for hint in (0.0, 0.3, 1.2):
        got = _ransac_line(pts, hint, np.random.default_rng(seed), 200, 0.2)
        want = _reference_ransac(pts, hint, np.random.default_rng(seed), 200, 0.2)
        assert got[1] == want[1]
        if want[0] is not None:
            np.testing.assert_array_equal(got[0][0], want[0][0])
            np.testing.assert_array_equal(got[0][1], want[0][1])
    weights = rng.integers(1, 6, len(pts)).astype(float)
    assert fit_kerb_line(pts, 0.0, weights, rng=np.random.default_rng(seed)) is not None


def test_ransac_line_counts_points_at_the_inlier_distance_with_numpy(monkeypatch):
    from agents.policies.expert import slot_estimate

    line = np.column_stack([np.arange(50.0), np.zeros(50)])
    pts = np.concatenate([line, [[0.0, 0.2], [10.0, -0.2]]])  # on the band's edges
    calls = []
    count = slot_estimate._inlier_count

    def spy(*args):
        calls.append(1)
        return count(*args)

    monkeypatch.setattr(slot_estimate, "_inlier_count", spy)
    got = _ransac_line(pts, 0.0, np.random.default_rng(0), 50, 0.2)
    want = _reference_ransac(pts, 0.0, np.random.default_rng(0), 50, 0.2)
    assert calls and got[1] == want[1] >= 50
    np.testing.assert_array_equal(got[0][1], want[0][1])


def test_inlier_counts_flag_points_at_the_inlier_distance():
    pts = np.array([[0.0, 0.2], [1.0, 0.0], [2.0, 0.5]])
    counts = _inlier_counts(pts, np.zeros((2, 2)), np.array([[0.0, 1.0], [1.0, 0.0]]), 0.2, 1e-9)
    assert counts.tolist() == [-1, 1]  # (0, 0.2) lies on the first line's band edge


def test_percentile_is_numpys():
    rng = np.random.default_rng(1)
    for n in [*range(1, 60), 1000, 3001]:
        x = rng.normal(0, 3, n)
        if n % 2:
            x = np.round(x, 1)  # ties
        for q in (0.0, 0.2, 50.0, 99.8, 100.0):
            assert _percentile(x, q / 100) == np.percentile(x, q)


def _reference_face_position(offsets, weights, depth=0.08):
    def quantile(v, w, q):
        order = np.argsort(v, kind="stable")
        cum = np.cumsum(w[order])
        return float(v[order][min(int(np.searchsorted(cum, q * cum[-1])), len(v) - 1)])

    top = quantile(offsets, weights, 0.98)
    near = (offsets > top - depth) & (offsets <= top + depth)
    return quantile(offsets[near], weights[near], 0.5) if np.any(near) else top


def test_face_position_is_the_numpy_weighted_quantiles():
    rng = np.random.default_rng(2)
    for n in [*range(1, 40), 500]:
        offsets = np.round(rng.normal(0, 0.05, n), 3)
        for weights in (np.ones(n), rng.integers(1, 9, n).astype(float), rng.uniform(0.1, 3, n)):
            assert face_position(offsets, weights) == _reference_face_position(offsets, weights)


def test_refine_rectangle_moves_sides_onto_seen_faces():
    rng = np.random.default_rng(3)
    # A 4.5 x 1.8 m car outline, its long face (b = -0.9) seen densely, with noise.
    u = rng.uniform(-2.25, 2.25, 2000)
    face = np.column_stack([u, -0.9 + rng.normal(0, 0.02, 2000)])
    body = np.column_stack([rng.uniform(-2.25, 2.25, 800), rng.uniform(-0.9, 0.9, 800)])
    cells = np.concatenate([face, body])
    rect = refine_rectangle(cells, np.array([0.0, 0.0, 0.0, 5.0, 2.2]), face, np.full(2000, 6.0))
    assert rect[1] - rect[4] / 2 == pytest.approx(-0.9, abs=0.02)
    assert rect[3] == pytest.approx(4.5, abs=0.05)
