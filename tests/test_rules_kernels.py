"""The compiled helpers of the detector's screening rules against their readable references
(``shearseg.imaging.detect._rules_kernels``): the same bits."""

from __future__ import annotations

import numpy as np
import pytest

from shearseg.imaging.detect import _rules_kernels as R


def _samples(rng):
    """Correlation-like arrays of odd and even sizes, with ties (rounded) and without."""
    for n in (*range(1, 40), 63, 64, 65, 354, 1001):
        c = rng.uniform(-0.2, 1.0, n)
        yield c
        yield np.round(c, 2)  # ties, and equal middle elements
        yield np.full(n, 0.93)


def test_median_is_numpys_median_bit_for_bit(rng):
    for c in _samples(rng):
        got = R.median(c)
        assert isinstance(got, float)
        assert got == R.median_py(c) == np.median(c)
        # (the two middle elements of an even count: their sum halved, not one of them)
    assert R.median(np.array([0.1, 0.4])) == 0.25


def test_median_mad_is_the_reference_bit_for_bit(rng):
    for c in _samples(rng):
        med, mad = R.median_mad(c)
        ref = R.median_mad_py(c)
        assert (med, mad) == ref
        assert mad == np.median(np.abs(c - np.median(c)))
    med, mad = R.median_mad(np.array([0.9, 0.95, 1.0, 0.2]))
    assert med == pytest.approx(0.925) and mad == pytest.approx(0.05)


def test_row_counts_are_the_row_sums(rng):
    for shape in ((0, 5), (3, 0), (1, 1), (7, 400), (353, 401)):
        mask = rng.random(shape) < rng.random()
        got = R.row_counts(mask)
        assert got.dtype == np.int64
        assert np.array_equal(got, R.row_counts_py(mask))
        assert np.array_equal(got, mask.sum(axis=1))
    # a strided view (every other column)
    mask = rng.random((20, 60)) < 0.3
    assert np.array_equal(R.row_counts(mask[:, ::2]), mask[:, ::2].sum(axis=1))


def test_face_inner_matches_the_numpy_form(rng):
    from shearseg.imaging.detect._kernels import neighbours_within

    hits = 0
    for _ in range(60):
        n_s, n_l = rng.integers(1, 80), rng.integers(1, 20)
        sx, sy = rng.uniform(0, 300, n_s), rng.uniform(0, 200, n_s)
        lx, ly = rng.uniform(0, 300, n_l), rng.uniform(0, 200, n_l)
        ss, ls = rng.random(n_s), rng.random(n_l)
        dist, idx = neighbours_within(sx, sy, lx, ly, min(16, n_l), 45.0)
        whole = rng.random(n_l) < 0.8
        deep_px = float(rng.uniform(10.0, 40.0))
        got = R.face_inner(dist, idx, ss, ls, whole, deep_px)
        assert got.dtype == bool
        assert np.array_equal(got, R.face_inner_py(dist, idx, ss, ls, whole, deep_px))
        hits += int(got.sum())
    assert hits > 0  # (the test reaches small ones inside)


def test_deep_pairs_match_the_numpy_form(rng):
    from shearseg.imaging.detect._kernels import neighbours_within

    hits = 0
    for trial in range(60):
        n_s, n_l = rng.integers(1, 80), rng.integers(0, 20)
        px = rng.uniform(0, 300, n_s + n_l)
        py = rng.uniform(0, 200, n_s + n_l)
        if trial % 3 == 0:  # exact duplicates and ties of distance
            px[: n_s // 2] = np.round(px[: n_s // 2] / 20.0) * 20.0
            py[: n_s // 2] = np.round(py[: n_s // 2] / 20.0) * 20.0
        pr = np.r_[np.full(n_s, 15.0), np.full(n_l, 30.0)]
        lim = 4.5
        k = int(min(16, px.size))
        dist, idx = neighbours_within(px[:n_s], py[:n_s], px, py, k, 15.0 + 30.0 - lim)
        got = R.deep_pairs(dist, idx, px, py, pr, lim)
        want = R.deep_pairs_py(dist, idx, px, py, pr, lim)
        assert got[0].dtype == np.int64 and got[1].dtype == np.int64
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        assert (got[0] < got[1]).all()
        hits += got[0].size
    assert hits > 0  # (the test reaches overlapping pairs)
    # no neighbours: no pairs
    dist = np.full((3, 2), np.inf)
    idx = np.full((3, 2), 3, np.int64)
    z = np.zeros(3)
    assert R.deep_pairs(dist, idx, z, z, z + 15.0, 4.5)[0].size == 0


def test_compete_tests_match_the_numpy_form(rng):
    from shearseg.imaging.detect._kernels import neighbours_within

    hits = np.zeros(3, int)
    for trial in range(60):
        n_s, n_l = rng.integers(1, 80), rng.integers(1, 20)
        sx, sy = rng.uniform(0, 300, n_s), rng.uniform(0, 200, n_s)
        lx, ly = rng.uniform(0, 300, n_l), rng.uniform(0, 200, n_l)
        ss, ls = rng.random(n_s), rng.random(n_l)
        if trial % 3 == 0:  # ties of score
            ss = np.round(ss, 1)
            ls = np.round(ls, 1)
        dist, idx = neighbours_within(lx, ly, sx, sy, int(min(8, n_s)), 24.0)
        got = R.compete_tests(dist, idx, ss, ls, 0.1, 15.0, 0.2, 7.5)
        want = R.compete_tests_py(dist, idx, ss, ls, 0.1, 15.0, 0.2, 7.5)
        assert got[0].dtype == np.int64 and got[1].dtype == bool and got[2].dtype == bool
        for a, b in zip(got, want, strict=True):
            assert np.array_equal(a, b)
        hits += [int((got[0] >= 2).sum()), int(got[1].sum()), int(got[2].sum())]
    assert (hits > 0).all()  # (each test is reached)
