"""Compiled helpers of the detector's screening rules (the statistics of a frame's face
correlations), each beside a readable reference.

Like :mod:`~shearseg.imaging.detect._kernels` (the same conventions): every compiled ``foo`` has
a readable twin ``foo_py``, and ``tests/test_speed_kernels.py`` checks that both agree bit for
bit. Units: pixels; arrays are indexed ``[row, col]`` = ``[y_px, x_px]``.

Why compiled: a rule reads a few hundred correlations a frame and takes their median, which
numpy's ``np.median`` does in ~20 us of Python and dispatch (a compiled selection: ~1 us); the
face screening takes three such medians a frame and the face test two.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "compete_tests",
    "compete_tests_py",
    "deep_pairs",
    "deep_pairs_py",
    "face_inner",
    "face_inner_py",
    "median",
    "median_mad",
    "median_mad_py",
    "median_py",
    "row_counts",
    "row_counts_py",
]


@numba.njit(cache=True, nogil=True)
def median(values: NDArray[np.float64]) -> float:
    """Median of a non-empty 1-D float array without NaNs: the same bits as ``np.median``
    (the middle element, or the two middle ones' sum halved)."""
    return np.median(values)


def median_py(values: NDArray[np.float64]) -> float:
    """Readable reference of :func:`median`."""
    return float(np.median(values))


@numba.njit(cache=True, nogil=True)
def median_mad(values: NDArray[np.float64]) -> tuple[float, float]:
    """Median of a non-empty 1-D float array without NaNs and the median of the absolute
    deviations from it (not scaled to a standard deviation): the same bits as ``np.median``
    of the values and of ``np.abs(values - med)``."""
    med = np.median(values)
    return med, np.median(np.abs(values - med))


def median_mad_py(values: NDArray[np.float64]) -> tuple[float, float]:
    """Readable reference of :func:`median_mad`."""
    med = float(np.median(values))
    return med, float(np.median(np.abs(values - med)))


@numba.njit(cache=True, nogil=True)
def row_counts(mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    """How many entries of each row of a 2-D bool array are True (numpy's ``sum(axis=1)`` of
    a bool array casts every entry to int64 first: ~0.1 ms for a frame's 350 beads x 400
    alignment samples, against ~0.01 ms here)."""
    n, m = mask.shape
    out = np.zeros(n, np.int64)
    for i in range(n):
        c = 0
        for j in range(m):
            c += mask[i, j]
        out[i] = c
    return out


def row_counts_py(mask: NDArray[np.bool_]) -> NDArray[np.int64]:
    """Readable reference of :func:`row_counts`."""
    return np.asarray(mask, bool).sum(axis=1).astype(np.int64)



@numba.njit(cache=True, nogil=True)
def face_inner(dist: NDArray[np.float64], idx: NDArray[np.int64], score: NDArray[np.float64],
               large_score: NDArray[np.float64], whole: NDArray[np.bool_],
               deep_px: float) -> NDArray[np.bool_]:
    """The test of ``Detector._on_large_face`` on the neighbour lists of the small detections:
    ``dist, idx`` their nearest large detections (``_kernels.neighbours_within``: ``inf``
    past the reach), ``score`` theirs, ``large_score`` the large ones', ``whole`` whether a
    large one's list of small neighbours is whole, ``deep_px`` the depth (px) inside a large
    one. A small detection is inside where it lies closer than ``deep_px`` to a large one that
    no small detection in reach outscores, outscores none in reach itself, and has none in
    reach whose list is not whole (one pass over the lists instead of ~10 array passes)."""
    n, k = dist.shape
    safe = np.ones(large_score.shape[0], np.bool_)
    better = np.zeros(n, np.bool_)
    for i in range(n):
        for j in range(k):
            if np.isfinite(dist[i, j]) and score[i] > large_score[idx[i, j]]:
                safe[idx[i, j]] = False
                better[i] = True
    out = np.zeros(n, np.bool_)
    for i in range(n):
        if better[i]:
            continue
        deep = False
        crowded = False
        for j in range(k):
            if np.isfinite(dist[i, j]):
                q = idx[i, j]
                deep |= dist[i, j] < deep_px and safe[q]
                crowded |= not whole[q]
        out[i] = deep and not crowded
    return out


def face_inner_py(dist: NDArray[np.float64], idx: NDArray[np.int64], score: NDArray[np.float64],
                  large_score: NDArray[np.float64], whole: NDArray[np.bool_],
                  deep_px: float) -> NDArray[np.bool_]:
    """Readable reference of :func:`face_inner` (the code ``_on_large_face`` had)."""
    near = np.isfinite(dist)
    idx = np.where(near, idx, 0)
    better = near & (score[:, None] > large_score[idx])
    safe = np.ones(large_score.size, bool)  # no small one near it outscores it
    safe[idx[better]] = False
    deep = (near & (dist < deep_px) & safe[idx]).any(axis=1)
    return deep & ~better.any(axis=1) & ~(near & ~whole[idx]).any(axis=1)


@numba.njit(cache=True, nogil=True)
def deep_pairs(dist: NDArray[np.float64], idx: NDArray[np.int64], px: NDArray[np.float64],
               py: NDArray[np.float64], pr: NDArray[np.float64],
               lim_px: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The pairs of ``Detector``'s ``_not_ringed`` whose outlines overlap deeper than
    ``lim_px``: from the neighbour lists ``dist, idx`` (``_kernels.neighbours_within``,
    ``inf`` past the reach) of the first ``dist.shape[0]`` of the points ``(px, py)`` (px,
    radii ``pr``), each pair ``(i, j)`` once with ``i < j`` and ``pr[i] + pr[j] -
    hypot(py[i] - py[j], px[i] - px[j]) > lim_px``, in the lists' row-major order (one pass
    instead of ~8 array passes over the lists)."""
    n, k = dist.shape
    m = 0
    for i in range(n):
        for c in range(k):
            if np.isfinite(dist[i, c]) and idx[i, c] > i:
                m += 1
    pi = np.empty(m, np.int64)
    pj = np.empty(m, np.int64)
    m = 0
    for i in range(n):
        for c in range(k):
            j = idx[i, c]
            if (np.isfinite(dist[i, c]) and j > i
                    and pr[i] + pr[j] - np.hypot(py[i] - py[j], px[i] - px[j]) > lim_px):
                pi[m] = i
                pj[m] = j
                m += 1
    return pi[:m], pj[:m]


def deep_pairs_py(dist: NDArray[np.float64], idx: NDArray[np.int64], px: NDArray[np.float64],
                  py: NDArray[np.float64], pr: NDArray[np.float64],
                  lim_px: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Readable reference of :func:`deep_pairs` (the code ``_not_ringed`` had)."""
    i, col = np.nonzero(np.isfinite(dist) & (idx > np.arange(dist.shape[0])[:, None]))
    j = idx[i, col]
    deep = pr[i] + pr[j] - np.hypot(py[i] - py[j], px[i] - px[j]) > lim_px
    return i[deep].astype(np.int64), j[deep].astype(np.int64)


@numba.njit(cache=True, nogil=True)
def compete_tests(dist: NDArray[np.float64], idx: NDArray[np.int64],
                  small_score: NDArray[np.float64], large_score: NDArray[np.float64],
                  same_margin: float, same_px: float,
                  cluster_margin: float, cluster_px: float
                  ) -> tuple[NDArray[np.int64], NDArray[np.bool_], NDArray[np.bool_]]:
    """The per-large-detection tests at the head of ``Detector._compete``, from the lists
    ``dist, idx`` of each large detection's nearest small ones (``_kernels.neighbours_within``,
    ``inf`` past the reach): how many of them score better (``small_score`` against
    ``large_score``), whether one scores better by ``same_margin`` closer than ``same_px`` (the
    same-place rule), and whether one scores better by ``cluster_margin`` at ``cluster_px`` or
    more (a cluster of small beads); one pass instead of ~12 array passes over the lists."""
    n, k = dist.shape
    n_better = np.zeros(n, np.int64)
    same = np.zeros(n, np.bool_)
    cluster = np.zeros(n, np.bool_)
    for i in range(n):
        li = large_score[i]
        for c in range(k):
            d = dist[i, c]
            if not np.isfinite(d):
                continue
            s = small_score[idx[i, c]]
            if s > li:
                n_better[i] += 1
            if s > li + same_margin and d < same_px:
                same[i] = True
            if s > li + cluster_margin and d >= cluster_px:
                cluster[i] = True
    return n_better, same, cluster


def compete_tests_py(dist: NDArray[np.float64], idx: NDArray[np.int64],
                     small_score: NDArray[np.float64], large_score: NDArray[np.float64],
                     same_margin: float, same_px: float, cluster_margin: float,
                     cluster_px: float
                     ) -> tuple[NDArray[np.int64], NDArray[np.bool_], NDArray[np.bool_]]:
    """Readable reference of :func:`compete_tests` (the code ``_compete`` had)."""
    near = np.isfinite(dist)
    s_score = small_score[np.where(near, idx, 0)]
    better = near & (s_score > large_score[:, None])
    same = (near & (s_score > large_score[:, None] + same_margin) & (dist < same_px)).any(axis=1)
    cluster = np.any(near & (s_score > large_score[:, None] + cluster_margin)
                     & (dist >= cluster_px), axis=1)
    return better.sum(axis=1).astype(np.int64), same, cluster
