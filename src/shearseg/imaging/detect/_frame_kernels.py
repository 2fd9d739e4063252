"""Compiled kernels of the detector's per-frame steps: the block mean of the search grid, the
sub-pixel peaks of a response, and the alignment of a bead to its learned template, each beside a
readable reference.

Like :mod:`~shearseg.imaging.detect._kernels` (the same conventions): every compiled ``foo`` has
a readable twin ``foo_py``, and ``tests/test_speed_kernels.py`` checks that both agree. Units:
pixels; arrays are indexed ``[row, col]`` = ``[y_px, x_px]``.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "TUKEY_C",
    "bin_mean",
    "bin_mean_into",
    "bin_mean_py",
    "grid_peaks",
    "peak_subpixel",
    "peak_subpixel_py",
    "template_align",
    "template_align_py",
    "template_align_robust",
    "tukey_normal_equations32",
    "tukey_normal_equations32_py",
]


# --- alignment of a bead to its learned template (translation, Gauss-Newton) ------------------
#
# The model and the normal equations are those of ``_align_kernels`` (module docstring): per step,
# the image is sampled bilinearly at the trial centre plus the template's sample offsets, and the
# three sums  s_t = sum tc v,  s_y = sum gy v,  s_x = sum gx v  give the gain a = s_t / stt and the
# shift -minv (s_y, s_x) / a. The compiled kernel reads the frame through flat offsets (computed
# once per call) in a loop of its own, so the sums vectorise; the reference is plain numpy.


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"}, inline="always")
def _template_sums(
    flat: NDArray[np.float32], base: int, off: NDArray[np.int64], w: int,
    tc: NDArray[np.float64], gy: NDArray[np.float64], gx: NDArray[np.float64],
    w00: float, w01: float, w10: float, w11: float,
) -> tuple[float, float, float]:
    s_t = 0.0
    s_y = 0.0
    s_x = 0.0
    for j in range(off.shape[0]):
        p = base + off[j]
        v = (w00 * flat[p] + w01 * flat[p + 1]) + (w10 * flat[p + w] + w11 * flat[p + w + 1])
        s_t += tc[j] * v
        s_y += gy[j] * v
        s_x += gx[j] * v
    return s_t, s_y, s_x


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def template_align(
    img: NDArray[np.float32],
    y: NDArray[np.float64],
    x: NDArray[np.float64],
    dy: NDArray[np.int64],
    dx: NDArray[np.int64],
    tc: NDArray[np.float64],
    gy: NDArray[np.float64],
    gx: NDArray[np.float64],
    minv: NDArray[np.float64],
    stt: float,
    reach: int,
    steps: int,
    tol_px: float,
    max_step_px: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Align each bead at ``(y, x)`` (px) to a template given by its sample pixels.

    ``dy, dx``: offsets of the samples from the centre (px); ``tc``: the template minus its mean
    there; ``gy, gx``: its gradient, orthogonal to 1 and ``tc``; ``minv``: the inverse of
    ``sum G G^T`` (2 x 2); ``stt = sum tc**2``; ``reach``: the half-width of the box a bead
    needs inside the frame. At most ``steps`` Gauss-Newton steps, each shortened to
    ``max_step_px``, until one is shorter than ``tol_px``. Returns ``(y, x, ok)``: ``ok`` is
    False (and the centre its start) where the box leaves the frame or the gain is not
    positive. Readable reference: :func:`template_align_py`.
    """
    rows, cols = img.shape
    flat = img.ravel()
    off = dy * cols + dx
    y_out = y.copy()
    x_out = x.copy()
    ok = np.ones(y.shape[0], np.bool_)
    for k in range(y.shape[0]):
        cy = y[k]
        cx = x[k]
        good = True
        for _ in range(steps):
            iy = int(np.floor(cy))
            ix = int(np.floor(cx))
            if iy - reach < 0 or ix - reach < 0 or iy + reach >= rows or ix + reach >= cols:
                good = False
                break
            fy = cy - iy
            fx = cx - ix
            s_t, s_y, s_x = _template_sums(flat, iy * cols + ix, off, cols, tc, gy, gx,
                                           (1 - fy) * (1 - fx), (1 - fy) * fx,
                                           fy * (1 - fx), fy * fx)
            a = s_t / stt
            if not a > 0:
                good = False
                break
            d0 = -(minv[0, 0] * s_y + minv[0, 1] * s_x) / a
            d1 = -(minv[1, 0] * s_y + minv[1, 1] * s_x) / a
            n = np.hypot(d0, d1)
            if n > max_step_px:
                d0 *= max_step_px / n
                d1 *= max_step_px / n
            cy += d0
            cx += d1
            if n < tol_px:
                break
        ok[k] = good
        if good:
            y_out[k] = cy
            x_out[k] = cx
    return y_out, x_out, ok


def template_align_py(
    img: NDArray[np.float32],
    y: NDArray[np.float64],
    x: NDArray[np.float64],
    dy: NDArray[np.int64],
    dx: NDArray[np.int64],
    tc: NDArray[np.float64],
    gy: NDArray[np.float64],
    gx: NDArray[np.float64],
    minv: NDArray[np.float64],
    stt: float,
    reach: int,
    steps: int,
    tol_px: float,
    max_step_px: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Readable reference of :func:`template_align` (numpy, one bead at a time)."""
    from scipy import ndimage

    rows, cols = img.shape
    y_out = np.array(y, float)
    x_out = np.array(x, float)
    ok = np.ones(y_out.size, bool)
    for k in range(y_out.size):
        c = np.array([y_out[k], x_out[k]])
        for _ in range(steps):
            lo = np.floor(c).astype(int)
            if (lo - reach < 0).any() or lo[0] + reach >= rows or lo[1] + reach >= cols:
                ok[k] = False
                break
            v = ndimage.map_coordinates(img.astype(float), [c[0] + dy, c[1] + dx], order=1)
            a = tc @ v / stt
            if not a > 0:
                ok[k] = False
                break
            d = -(minv @ np.array([gy @ v, gx @ v])) / a
            n = float(np.hypot(*d))
            if n > max_step_px:
                d *= max_step_px / n
            c = c + d
            if n < tol_px:
                break
        if ok[k]:
            y_out[k], x_out[k] = c
    return y_out, x_out, ok


# --- block mean (the search grid) ---------------------------------------------------------------


@numba.njit(cache=True, nogil=True, inline="always")
def _acc32(s: np.float32, v: float) -> np.float32:
    """``s + v`` rounded to float32 as numpy's ``acc += view`` on a float32 ``acc`` does (the
    sum in float64, then rounded: for a float32 ``v`` exactly the float32 sum)."""
    return np.float32(np.float64(s) + np.float64(v))


@numba.njit(cache=True, nogil=True)
def bin_mean(
    img: NDArray[np.floating], b: int, rows: int, cols: int
) -> NDArray[np.float32]:
    """Mean over blocks of ``b x b`` px of the first ``rows * b`` rows and ``cols * b`` columns,
    float32: bit-for-bit :func:`bin_mean_py` (the same float32 sums in the same order)."""
    out = np.empty((rows, cols), np.float32)
    bin_mean_into(img, b, out)
    return out


@numba.njit(cache=True, nogil=True)
def bin_mean_into(img: NDArray[np.floating], b: int, out: NDArray[np.float32]) -> None:
    """:func:`bin_mean` written into ``out`` (float32, ``rows x cols``, may be a view: the
    left part of the detector's zero-padded transform input, so that the block means need no
    array and no copy of their own)."""
    rows, cols = out.shape
    scale = np.float32(1.0 / (b * b))
    if b == 2:  # the default: one pass over each row pair, which vectorises
        for i in range(rows):
            r0 = img[2 * i]
            r1 = img[2 * i + 1]
            o = out[i]
            for j in range(cols):
                s = _acc32(np.float32(r0[2 * j]), r0[2 * j + 1])
                s = _acc32(s, r1[2 * j])
                s = _acc32(s, r1[2 * j + 1])
                o[j] = s * scale
        return
    for i in range(rows):
        for j in range(cols):
            s = np.float32(img[i * b, j * b])
            for di in range(b):
                for dj in range(b):
                    if di or dj:
                        s = _acc32(s, img[i * b + di, j * b + dj])
            out[i, j] = s * scale


def bin_mean_py(
    img: NDArray[np.float32], b: int, rows: int, cols: int
) -> NDArray[np.float32]:
    """Readable reference of :func:`bin_mean`: a float32 sum of ``b**2`` strided views."""
    acc = np.zeros((rows, cols), np.float32)
    for i in range(b):
        for j in range(b):
            acc += img[i:rows * b:b, j:cols * b:b]
    acc *= np.float32(1.0 / (b * b))
    return acc


# --- sub-pixel peaks of a response --------------------------------------------------------------


@numba.njit(cache=True, nogil=True, inline="always")
def _peak_offset(m: float, c: float, p: float) -> float:
    """Offset of the peak from the middle sample ``c`` between ``m`` (before) and ``p``."""
    if m > 0.0 and c > 0.0 and p > 0.0:
        lm = np.log(m)
        lc = np.log(c)
        lp = np.log(p)
        den = lm - 2.0 * lc + lp
        off = 0.5 * (lm - lp) / (den if den < 0.0 else -1.0)
    else:
        den = m - 2.0 * c + p
        off = 0.5 * (m - p) / (den if den < 0.0 else -1.0)
    if np.isnan(off):
        return 0.0
    return min(max(off, -1.0), 1.0)


@numba.njit(cache=True, nogil=True)
def peak_subpixel(
    resp: NDArray[np.float32], iy: NDArray[np.int64], ix: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sub-pixel positions ``(y, x)`` of the peaks of ``resp`` at ``(iy, ix)`` (px): a
    three-point Gaussian (log-parabola) fit along each axis, a parabola where a sample is not
    positive, the offset clipped to one pixel; peaks on the border are moved one pixel in.
    Readable reference: :func:`peak_subpixel_py`."""
    rows, cols = resp.shape
    n = iy.shape[0]
    y = np.empty(n)
    x = np.empty(n)
    for k in range(n):
        i = min(max(iy[k], 1), rows - 2)
        j = min(max(ix[k], 1), cols - 2)
        c = np.float64(resp[i, j])
        y[k] = i + _peak_offset(np.float64(resp[i - 1, j]), c, np.float64(resp[i + 1, j]))
        x[k] = j + _peak_offset(np.float64(resp[i, j - 1]), c, np.float64(resp[i, j + 1]))
    return y, x


@numba.njit(cache=True, nogil=True)
def grid_peaks(
    resp: NDArray[np.float32], iy: NDArray[np.int64], ix: NDArray[np.int64], b: int,
    rows: int, cols: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
    """:func:`peak_subpixel` on a search grid of ``b x b`` px blocks, in frame px: ``(y, x,
    iy, ix)``, the sub-pixel peaks ``b p + (b - 1) / 2`` and the frame pixels nearest them
    (clipped to a frame of ``rows x cols`` px). One compiled pass instead of the numpy steps
    after the fit (bit-for-bit ``_common._grid_peaks_px_py``)."""
    y, x = peak_subpixel(resp, iy, ix)
    n = y.shape[0]
    py = np.empty(n, np.int64)
    px = np.empty(n, np.int64)
    half = 0.5 * (b - 1)
    for k in range(n):
        y[k] = b * y[k] + half
        x[k] = b * x[k] + half
        py[k] = np.int64(min(max(np.floor(y[k] + 0.5), 0.0), rows - 1))
        px[k] = np.int64(min(max(np.floor(x[k] + 0.5), 0.0), cols - 1))
    return y, x, py, px


def peak_subpixel_py(
    resp: NDArray[np.float32], iy: NDArray[np.int64], ix: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Readable reference of :func:`peak_subpixel` (numpy, all peaks at once)."""
    rows, cols = resp.shape
    iy_c = np.clip(iy, 1, rows - 2)
    ix_c = np.clip(ix, 1, cols - 2)
    c = resp[iy_c, ix_c].astype(float)

    def offset(m: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
        with np.errstate(divide="ignore", invalid="ignore"):
            pos = (m > 0) & (c > 0) & (p > 0)
            lm = np.log(np.where(pos, m, 1.0))
            lc = np.log(np.where(pos, c, 1.0))
            lp = np.log(np.where(pos, p, 1.0))
            den_g = lm - 2 * lc + lp
            den_p = m - 2 * c + p
            off = np.where(pos, 0.5 * (lm - lp) / np.where(den_g < 0, den_g, -1.0),
                           0.5 * (m - p) / np.where(den_p < 0, den_p, -1.0))
        return np.clip(np.nan_to_num(off), -1.0, 1.0)

    oy = offset(resp[iy_c - 1, ix_c].astype(float), resp[iy_c + 1, ix_c].astype(float))
    ox = offset(resp[iy_c, ix_c - 1].astype(float), resp[iy_c, ix_c + 1].astype(float))
    return iy_c + oy, ix_c + ox



# --- robust (Tukey-weighted) alignment to the template ----------------------------------------
#
# The steps of ``_align_kernels.align_centres_robust_py``: per step the bead is sampled
# bilinearly, the residuals ``res = v - a0 t - b0`` give a robust scale (1.4826 x their median
# absolute deviation) and Tukey biweights, and the weighted least squares for
# ``(delta_y, delta_x, a, b)`` in ``v ~ a t + b - a0 delta . grad t`` is solved. Here: flat
# offsets; the 2 x 2 pixels about the samples gathered once per pixel a bead visits (after its
# first step it mostly stays on one); the two medians exact from 128-bin counts over a window
# (the last step's median and spread, or the mean +- one standard deviation) and the ranks
# picked among the few values in the middle bins; the 4 x 4 normal equations as 14 scalar sums
# (branch-free: a weight of 0 adds nothing) solved by Gaussian elimination with partial pivoting
# (what LAPACK's gesv does for 4 x 4), no allocation per step.

#: Tukey's biweight constant, in robust standard deviations of the residuals (the compiled
#: kernels here and the readable references in ``_align_kernels`` share it).
TUKEY_C = 4.685
#: The window of a step's median of the residuals: the last step's median +- this many of its
#: median absolute deviations (the median moves by at most ~0.6 of them from step to step) ...
_MED_WIN = 1.5
#: ... and of their median absolute deviation: up to this many times the last one.
_MAD_WIN = 2.0


@numba.njit(cache=True, nogil=True)
def _select(a: NDArray[np.float64], n: int, k: int) -> float:
    """The ``k``-th smallest of ``a[:n]`` (0-based), reordering ``a[:n]`` (Hoare's selection:
    afterwards ``a[:k] <= a[k] <= a[k + 1:n]``)."""
    lo = 0
    hi = n - 1
    while lo < hi:
        pivot = a[(lo + hi) // 2]
        i = lo
        j = hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                tmp = a[i]
                a[i] = a[j]
                a[j] = tmp
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return a[k]


#: Bins of the medians' counts (:func:`_median_binned`).
_MEDIAN_BINS = 128
#: Most values a selection among the middle bins compares all pairs of (:func:`_rank_pick`).
_RANK_PICK_MAX = 48


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _mean_std(a: NDArray[np.float64], n: int) -> tuple[float, float]:
    """Mean and standard deviation of ``a[:n]`` (one pass, so that it vectorises): a window
    that holds the median (it lies within one standard deviation of the mean)."""
    s = 0.0
    s2 = 0.0
    for j in range(n):
        s += a[j]
        s2 += a[j] * a[j]
    mean = s / n
    return mean, np.sqrt(max(s2 / n - mean * mean, 0.0))


@numba.njit(cache=True, nogil=True)
def _bin_clamped(a: NDArray[np.float64], n: int, lo: float, scale: float, top: float,
                 q: NDArray[np.int32]) -> None:
    """Bin of each value ``a[:n]`` into ``q``: ``int((a - lo) * scale)`` clamped to
    ``[0, top]``, a non-decreasing function of the value (the bins are ordered; those below
    and above the window hold the tails). Branch-free selects, so that it vectorises."""
    for j in range(n):
        u = (a[j] - lo) * scale
        u = u if u > 0.0 else 0.0
        u = u if u < top else top
        q[j] = np.int32(u)


@numba.njit(cache=True, nogil=True)
def _rank_pick(work: NDArray[np.float64], m: int, r: int) -> tuple[float, float]:
    """The ``r - 1``-th and ``r``-th smallest of ``work[:m]`` (0-based; the first is the
    ``r``-th where ``r = 0``), by counting each value's rank among all ``m``: ``m**2``
    comparisons without a branch, faster than a selection for a few dozen values."""
    upper = 0.0
    lower = 0.0
    found = False
    for i in range(m):
        wi = work[i]
        less = 0
        same = 0
        for j in range(m):
            less += work[j] < wi
            same += work[j] == wi
        if less <= r < less + same:
            upper = wi
        if less <= r - 1 < less + same:
            lower = wi
            found = True
    return (lower if found else upper), upper


@numba.njit(cache=True, nogil=True)
def _median_binned(a: NDArray[np.float64], n: int, lo: float, hi: float,
                   work: NDArray[np.float64], counts: NDArray[np.int32],
                   q: NDArray[np.int32], flags: NDArray[np.uint8]) -> float:
    """Median of the finite values ``a[:n]``, exactly as ``np.median`` (the mean of the two
    middle values for an even ``n``); ``a`` is left as it is. Exact for any window
    ``[lo, hi]``; fast where it holds the middle values (a guess: the last step's median and
    spread).

    The values are counted into ``counts.shape[1]`` equal bins over ``[lo, hi]``, the values
    below and above it in the first and last bin (the bin index is a non-decreasing function
    of the value, so the bins are ordered; ``counts`` has 4 rows, one sub-histogram per index
    mod 4, so that no increment waits on the last); only the bins that hold the two middle
    ranks are copied to ``work`` and the ranks picked among those. ``q`` (int32) and ``flags``
    (uint8, ``8 * ceil(n / 8)``) are scratch.
    """
    k = n // 2
    k1 = k if n % 2 else k - 1  # the two middle ranks (equal for an odd n)
    nb = counts.shape[1]
    scale = nb / (hi - lo) if hi > lo else 0.0
    if not scale < np.inf:  # (a window narrower than the spacing of floats)
        scale = 0.0
    _bin_clamped(a, n, lo, scale, nb - 1.0, q)
    counts[:] = 0
    n4 = n - n % 4
    for j in range(0, n4, 4):
        counts[0, q[j]] += 1
        counts[1, q[j + 1]] += 1
        counts[2, q[j + 2]] += 1
        counts[3, q[j + 3]] += 1
    for j in range(n4, n):
        counts[0, q[j]] += 1
    below = 0
    b1 = 0
    c = counts[0, 0] + counts[1, 0] + counts[2, 0] + counts[3, 0]
    while below + c <= k1:  # the bin of rank k1 ...
        below += c
        b1 += 1
        c = counts[0, b1] + counts[1, b1] + counts[2, b1] + counts[3, b1]
    b2 = b1
    upto = below + c
    while upto <= k:  # ... and that of rank k
        b2 += 1
        upto += counts[0, b2] + counts[1, b2] + counts[2, b2] + counts[3, b2]
    # few values are kept: their flags, then only the 8-byte words of flags that hold one
    for j in range(n):
        flags[j] = np.uint8(q[j] >= b1) & np.uint8(q[j] <= b2)
    n8 = (n + 7) // 8
    for j in range(n, 8 * n8):
        flags[j] = 0
    words = flags.view(np.uint64)
    m = 0
    for u in range(n8):
        if words[u] != 0:
            for j in range(8 * u, 8 * u + 8):
                if flags[j]:
                    work[m] = a[j]
                    m += 1
    r = k - below
    if m <= _RANK_PICK_MAX:
        lower, upper = _rank_pick(work, m, r)
    else:
        upper = _select(work, m, r)
        lower = work[0] if r > 0 else upper
        for i in range(1, r):  # the largest below rank k: rank k - 1
            if work[i] > lower:
                lower = work[i]
    if k1 == k:
        return upper
    return 0.5 * (lower + upper)


@numba.njit(cache=True, nogil=True)
def _solve4(A: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """Solve ``A x = b`` (4 x 4) in place by elimination with partial pivoting: ``b`` becomes
    ``x``, ``A`` is destroyed. Returns the determinant of ``A`` (0 where a pivot is 0)."""
    det = 1.0
    for c in range(4):
        p = c
        for r in range(c + 1, 4):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        if A[p, c] == 0.0:
            return 0.0
        if p != c:
            det = -det
            for q in range(4):
                tmp = A[c, q]
                A[c, q] = A[p, q]
                A[p, q] = tmp
            tmp = b[c]
            b[c] = b[p]
            b[p] = tmp
        det *= A[c, c]
        for r in range(c + 1, 4):
            f = A[r, c] / A[c, c]
            for q in range(c, 4):
                A[r, q] -= f * A[c, q]
            b[r] -= f * b[c]
    for c in range(3, -1, -1):
        s = b[c]
        for q in range(c + 1, 4):
            s -= A[c, q] * b[q]
        b[c] = s / A[c, c]
    return det


@numba.njit(cache=True, nogil=True)
def _gather_corners(flat: NDArray[np.float32], base: int, off: NDArray[np.int64], w: int,
                    corners: NDArray[np.float32]) -> None:
    """The 2 x 2 pixels about each sample ``base + off`` of the flat frame (row length ``w``)
    into the rows of ``corners`` (4, n): what :func:`_sample_corners` interpolates while a bead
    stays on the same pixel."""
    for j in range(off.shape[0]):
        p = base + off[j]
        corners[0, j] = flat[p]
        corners[1, j] = flat[p + 1]
        corners[2, j] = flat[p + w]
        corners[3, j] = flat[p + w + 1]


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _sample_corners(corners: NDArray[np.float32], fy: float, fx: float,
                    v: NDArray[np.float64]) -> None:
    """Bilinear samples at the gathered corners shifted by ``(fy, fx)`` px into ``v``
    (contiguous rows, so that it vectorises)."""
    w00 = (1 - fy) * (1 - fx)
    w01 = (1 - fy) * fx
    w10 = fy * (1 - fx)
    w11 = fy * fx
    c0 = corners[0]
    c1 = corners[1]
    c2 = corners[2]
    c3 = corners[3]
    for j in range(v.shape[0]):
        v[j] = (w00 * c0[j] + w01 * c1[j]) + (w10 * c2[j] + w11 * c3[j])


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _tukey_normal_equations(
    v: NDArray[np.float64], res: NDArray[np.float64], t: NDArray[np.float64],
    ty: NDArray[np.float64], tx: NDArray[np.float64], a0: float, scale: float,
    A: NDArray[np.float64], rhs: NDArray[np.float64],
) -> None:
    """The Tukey-weighted normal equations of the step (module comment) into ``A``, ``rhs``."""
    s00 = s01 = s02 = s03 = s11 = s12 = s13 = s22 = s23 = s33 = 0.0
    r0 = r1 = r2 = r3 = 0.0
    inv = 1.0 / (TUKEY_C * scale)
    for j in range(v.shape[0]):
        u = res[j] * inv
        wj = (1.0 - u * u) ** 2 if abs(u) < 1.0 else 0.0
        x0 = -a0 * ty[j]
        x1 = -a0 * tx[j]
        x2 = t[j]
        wx0 = wj * x0
        wx1 = wj * x1
        wx2 = wj * x2
        s00 += wx0 * x0
        s01 += wx0 * x1
        s02 += wx0 * x2
        s03 += wx0
        s11 += wx1 * x1
        s12 += wx1 * x2
        s13 += wx1
        s22 += wx2 * x2
        s23 += wx2
        s33 += wj
        r0 += wx0 * v[j]
        r1 += wx1 * v[j]
        r2 += wx2 * v[j]
        r3 += wj * v[j]
    A[0, 0] = s00
    A[0, 1] = A[1, 0] = s01
    A[0, 2] = A[2, 0] = s02
    A[0, 3] = A[3, 0] = s03
    A[1, 1] = s11
    A[1, 2] = A[2, 1] = s12
    A[1, 3] = A[3, 1] = s13
    A[2, 2] = s22
    A[2, 3] = A[3, 2] = s23
    A[3, 3] = s33
    rhs[0] = r0
    rhs[1] = r1
    rhs[2] = r2
    rhs[3] = r3


# --- the robust step's normal equations in single precision, on the residuals ---------------
#
# Each Tukey-weighted step of the alignment (``_align_kernels.align_centres_robust_py``) sums 14
# products over the bead's ~400 samples (the 4 x 4 normal equations of ``(delta_y, delta_x, a,
# b)`` in ``v ~ a t + b - a0 delta . grad t``); in double precision that loop was a third of a
# step. Here the sums are in ``float32`` (twice the lanes of a vector register: 1.69 -> 0.66 us
# for 400 samples), and, so that single precision loses nothing that matters, they are taken on
# the residuals ``res = v - a0 t - b0`` of the last step's gain and offset: the solution is then
# the change ``(delta_y, delta_x, a - a0, b - b0)``, small, instead of ``(delta, a, b)``, whose
# gain and offset are of the order of the grey levels, and the round-off of the sums, relative
# to what is solved, stays ~1e-6 of a step's length (a step's solution differs from double
# precision's by ~1e-6 px, the converged centres by less: each step corrects the last). The
# same equations: ``X^T W v = X^T W res + X^T W X (0, 0, a0, b0)``.
# Readable reference: tukey_normal_equations32_py (numpy in float32); the alignment with
# float32=True agrees with align_centres_robust_py to 1e-6 px (tests/test_speed_kernels.py).


def tukey_normal_equations32_py(res: NDArray[np.floating], t: NDArray[np.floating],
                                ty: NDArray[np.floating], tx: NDArray[np.floating], a0: float,
                                scale: float) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """``(A, rhs)``: the Tukey-weighted normal equations ``A p = rhs`` of a step (weights of
    ``res`` at the robust ``scale``), on the residuals ``res`` (``p``: the change of
    ``(delta_y, delta_x, a, b)``), in ``float32``."""
    f = np.float32
    r, t, ty, tx = (np.asarray(a, f) for a in (res, t, ty, tx))
    u = r * f(1.0 / (TUKEY_C * scale))
    w = np.where(np.abs(u) < 1, (f(1) - u * u) ** 2, f(0)).astype(f)
    X = np.stack([f(-a0) * ty, f(-a0) * tx, t, np.ones_like(t)], axis=1)
    return (X.T @ (w[:, None] * X)).astype(f), (X.T @ (w * r)).astype(f)


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def tukey_normal_equations32(
    res: NDArray[np.float32], t: NDArray[np.float32], ty: NDArray[np.float32],
    tx: NDArray[np.float32], a0: float, scale: float, A: NDArray[np.float64],
    rhs: NDArray[np.float64],
) -> None:
    """:func:`tukey_normal_equations32_py` compiled, into ``A`` and ``rhs`` (float64)."""
    one = np.float32(1.0)
    zero = np.float32(0.0)
    inv = np.float32(1.0 / (TUKEY_C * scale))
    ma = np.float32(-a0)
    s00 = s01 = s02 = s03 = s11 = s12 = s13 = s22 = s23 = s33 = zero
    r0 = r1 = r2 = r3 = zero
    for j in range(res.shape[0]):
        rj = res[j]
        u = rj * inv
        wj = (one - u * u) ** 2 if abs(u) < one else zero
        x0 = ma * ty[j]
        x1 = ma * tx[j]
        x2 = t[j]
        wx0 = wj * x0
        wx1 = wj * x1
        wx2 = wj * x2
        s00 += wx0 * x0
        s01 += wx0 * x1
        s02 += wx0 * x2
        s03 += wx0
        s11 += wx1 * x1
        s12 += wx1 * x2
        s13 += wx1
        s22 += wx2 * x2
        s23 += wx2
        s33 += wj
        r0 += wx0 * rj
        r1 += wx1 * rj
        r2 += wx2 * rj
        r3 += wj * rj
    A[0, 0] = s00
    A[0, 1] = A[1, 0] = s01
    A[0, 2] = A[2, 0] = s02
    A[0, 3] = A[3, 0] = s03
    A[1, 1] = s11
    A[1, 2] = A[2, 1] = s12
    A[1, 3] = A[3, 1] = s13
    A[2, 2] = s22
    A[2, 3] = A[3, 2] = s23
    A[3, 3] = s33
    rhs[0] = r0
    rhs[1] = r1
    rhs[2] = r2
    rhs[3] = r3

@numba.njit(cache=True, nogil=True)
def _capped_step(sol: NDArray[np.float64], max_step_px: float) -> tuple[float, float, float]:
    """The shift of a solved step ``sol[:2]``, capped at ``max_step_px``, and its length."""
    d0 = sol[0]
    d1 = sol[1]
    n = np.hypot(d0, d1)
    if n > max_step_px:
        d0 *= max_step_px / n
        d1 *= max_step_px / n
    return d0, d1, n


@numba.njit(cache=True, nogil=True, inline="always")
def _step_stops(n: float, n_last: float, tol_px: float, extrapolate: bool) -> bool:
    """Whether an alignment stops after a step of length ``n`` (px) that followed one of
    ``n_last``: the step is under ``tol_px``, or, with ``extrapolate`` (from the second step
    on), the distance still to go, the geometric series ``n r / (1 - r)`` at ``r = n /
    n_last``, is (``n**2 < tol_px (n_last - n)``)."""
    return n < tol_px or (extrapolate and n < n_last < np.inf
                          and n * n < tol_px * (n_last - n))


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"}, inline="always")
def _robust_scale(res, n, scale_stride, sub, first, med, mad, dev, work, counts, q, flags):
    """The median and MAD of the step's residuals ``res[:n]`` (of every ``scale_stride``-th,
    gathered into ``sub``): at the first step searched within one standard deviation of the
    mean, after it near the last step's (``_MED_WIN``, ``_MAD_WIN``: the residuals change little
    from step to step); ``dev``, ``work``, ``counts``, ``q``, ``flags`` are scratch. The one
    robust scale of the robust alignments (:func:`template_align_robust`,
    ``_align_kernels.template_align_robust_kept``)."""
    rs = res
    n_sc = n
    if scale_stride > 1:
        n_sc = (n + scale_stride - 1) // scale_stride
        for j in range(n_sc):
            sub[j] = res[j * scale_stride]
        rs = sub
    if first:  # the median lies within one standard deviation of the mean
        mean, std = _mean_std(rs, n_sc)
        med = _median_binned(rs, n_sc, mean - std, mean + std, work, counts, q, flags)
        mad_hi = 2.0 * std
    else:  # near the last step's: the residuals change little from step to step
        med = _median_binned(rs, n_sc, med - _MED_WIN * mad, med + _MED_WIN * mad, work, counts,
                             q, flags)
        mad_hi = _MAD_WIN * mad
    for j in range(n_sc):
        dev[j] = abs(rs[j] - med)
    mad = _median_binned(dev, n_sc, 0.0, mad_hi, work, counts, q, flags)
    return med, mad


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def template_align_robust(
    img: NDArray[np.float32],
    y: NDArray[np.float64],
    x: NDArray[np.float64],
    dy: NDArray[np.int64],
    dx: NDArray[np.int64],
    tc: NDArray[np.float64],
    stt: float,
    t: NDArray[np.float64],
    ty: NDArray[np.float64],
    tx: NDArray[np.float64],
    reach: int,
    steps: int,
    tol_px: float,
    max_step_px: float,
    scale_tol_px: float = 0.0,
    extrapolate: bool = False,
    scale_stride: int = 1,
    float32: bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Tukey-weighted alignment of each bead at ``(y, x)`` (px) to a template given by its
    sample pixels (``t``, ``ty``, ``tx``: the template and its gradient at the samples;
    ``tc = t - mean``, ``stt = sum tc**2``); the residuals' robust scale is estimated again
    after each step of at least ``scale_tol_px`` (px) and kept after a shorter one; with
    ``extrapolate``, a bead also stops after a step (the second or later) where the distance
    still to go, extrapolated at the ratio of the last two steps' lengths, is shorter than
    ``tol_px`` (``n_k**2 < tol_px (n_(k-1) - n_k)``); the robust scale from every
    ``scale_stride``-th sample's residual (in the samples' order); readable
    reference ``_align_kernels.align_centres_robust_py``, the same arithmetic up to the order
    of the sums (module comment); with ``float32``, each step's normal equations in single
    precision on the residuals (:func:`tukey_normal_equations32`), to ~1e-6 px."""
    rows, cols = img.shape
    flat = img.ravel()
    n_s = dy.shape[0]
    off = dy * cols + dx
    y_out = y.copy()
    x_out = x.copy()
    ok = np.ones(y.shape[0], np.bool_)
    v = np.empty(n_s)
    res = np.empty(n_s)
    res32 = np.empty(n_s, np.float32)
    t32 = t.astype(np.float32)
    ty32 = ty.astype(np.float32)
    tx32 = tx.astype(np.float32)
    dev = np.empty(n_s)
    work = np.empty(n_s)
    counts = np.empty((4, _MEDIAN_BINS), np.int32)
    q = np.empty(n_s, np.int32)
    flags = np.empty(8 * ((n_s + 7) // 8), np.uint8)
    corners = np.empty((4, n_s), np.float32)
    A = np.empty((4, 4))
    rhs = np.empty(4)
    n_sc = (n_s + scale_stride - 1) // scale_stride  # the residuals the scale is taken from
    sub = np.empty(n_sc)
    t_mean = 0.0
    for j in range(n_s):
        t_mean += t[j]
    t_mean /= n_s
    for k in range(y.shape[0]):
        cy = y[k]
        cx = x[k]
        good = True
        first = True
        first_med = True
        med = 0.0
        mad = 0.0
        a0 = 0.0
        b0 = 0.0
        at = -1  # the pixel whose corners are gathered (none yet)
        n = np.inf  # the last step's length
        n_last = np.inf  # the one before
        for _ in range(steps):
            iy = int(np.floor(cy))
            ix = int(np.floor(cx))
            if iy - reach < 0 or ix - reach < 0 or iy + reach >= rows or ix + reach >= cols:
                good = False
                break
            if iy * cols + ix != at:  # after the first step a bead mostly stays on its pixel
                at = iy * cols + ix
                _gather_corners(flat, at, off, cols, corners)
            _sample_corners(corners, cy - iy, cx - ix, v)
            if first:
                st = 0.0
                sv = 0.0
                for j in range(n_s):
                    st += tc[j] * v[j]
                    sv += v[j]
                a0 = st / stt
                b0 = sv / n_s - a0 * t_mean
                first = False
            if not a0 > 0:
                good = False
                break
            for j in range(n_s):
                r = v[j] - a0 * t[j] - b0
                res[j] = r
                if float32:
                    res32[j] = np.float32(r)
            if n >= scale_tol_px:  # (after a shorter step, the last scale is kept)
                med, mad = _robust_scale(res, n_s, scale_stride, sub, first_med, med, mad, dev,
                                         work, counts, q, flags)
                first_med = False
            scale = 1.4826 * mad + 1e-12
            if float32:
                tukey_normal_equations32(res32, t32, ty32, tx32, a0, scale, A, rhs)
            else:
                _tukey_normal_equations(v, res, t, ty, tx, a0, scale, A, rhs)
            if abs(_solve4(A, rhs)) < 1e-300:
                good = False
                break
            n_last = n
            d0, d1, n = _capped_step(rhs, max_step_px)
            if float32:  # (the solution is the change of the gain and offset)
                a0 += rhs[2]
                b0 += rhs[3]
            else:
                a0 = rhs[2]
                b0 = rhs[3]
            cy += d0
            cx += d1
            if _step_stops(n, n_last, tol_px, extrapolate):
                break
        ok[k] = good
        if good:
            y_out[k] = cy
            x_out[k] = cx
    return y_out, x_out, ok
