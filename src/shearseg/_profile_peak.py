"""The most likely value of a velocity distribution: a parabola fitted to the peak of its histogram.

Histograms live on a fixed lattice of fine bins of width ``du`` (so that histograms of chunks of a
long movie can simply be added). For one distribution of ``n`` samples:

1. the histogram width ``h`` is the Freedman–Diaconis width ``h = 2 IQR n^(-1/3)``, with the
   inter-quartile range read from the lattice counts; ``m = max(1, round(h / du))`` fine bins.
   When ``m >= 2 M_TARGET``, groups of ``r = m // M_TARGET`` fine bins (aligned on the lattice)
   are merged first, so about ``M_TARGET`` bins resolve one histogram width. Only the core
   ``[Q1 - 4 IQR, Q3 + 4 IQR]`` is used for the peak: far outliers cannot move it;
2. the density is the averaged shifted histogram (ASH) of width ``h``: the average of the ``m``
   histograms of width ``h`` shifted by ``du``, i.e. the fine counts smoothed by a triangle of
   half-width ``m`` (Scott 1985). It does not depend on where the coarse bins start, and it is
   smooth enough for few samples because ``h`` grows as ``n`` shrinks;
3. a parabola is fitted, weighted by the counts, to the *logarithm* of the density on the
   contiguous window around its maximum where the density exceeds ``PEAK_LEVEL`` of the maximum;
   its vertex is the mode (exact for a Gaussian whatever the window). Where that is impossible
   (fewer than 3 points, a flat top, no maximum inside the window) the mode is the centre of the
   highest bin (``method = "argmax"``);
4. the full width at half maximum is read from the ASH density, interpolated linearly;
5. the standard error of the mode is the spread of the mode over ``n_boot`` Poisson resamples
   of the counts (the Poisson bootstrap of the samples at lattice resolution), floored at the
   lattice quantisation ``du / sqrt(12 n)``.

:func:`peak_kernel` and :func:`peak_reference` work in lattice units (fine-bin index; bin ``k``
covers ``[k, k + 1)``, centre ``k + 0.5``); :func:`estimate_peak` and :func:`peak_velocity`
return values in the samples' unit (mm/s).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError

__all__ = [
    "PEAK_LEVEL",
    "N_BOOT",
    "M_TARGET",
    "PeakEstimate",
    "fd_bins",
    "ash",
    "peak_kernel",
    "peak_reference",
    "estimate_peak",
    "peak_velocity",
]

#: The parabola is fitted where the smoothed density exceeds this fraction of its maximum.
PEAK_LEVEL = 0.6
#: Number of Poisson-bootstrap resamples for the standard error of the mode.
N_BOOT = 100
#: Fine bins per histogram width kept for the peak fit (wider lattices are merged down to it).
M_TARGET = 5

#: Curvature of the log density (per squared half-window) below which a peak counts as flat.
_FLAT = 1e-9
#: method codes of :func:`peak_kernel`
_PARABOLA, _ARGMAX, _EMPTY = 0, 1, 2
_METHOD_NAMES = {_PARABOLA: "parabola", _ARGMAX: "argmax", _EMPTY: "empty"}


@dataclass(frozen=True)
class PeakEstimate:
    """Most likely value of one distribution, with its width.

    Attributes
    ----------
    mode : float
        Most likely value (vertex of the parabola fitted to the log density), in the samples' unit
        (mm/s for velocities). NaN for an empty distribution.
    stderr : float
        Bootstrap standard error of ``mode``, same unit.
    fwhm : float
        Full width at half maximum of the smoothed density, same unit.
    n : int
        Number of samples.
    width : float
        Histogram width ``h`` used (Freedman–Diaconis), same unit.
    mean, median : float
        Sample mean and median (from the lattice), same unit, for comparison.
    method : str
        ``"parabola"``, ``"argmax"`` (fallback: centre of the highest bin) or ``"empty"``.
    """

    mode: float
    stderr: float
    fwhm: float
    n: int
    width: float
    mean: float
    median: float
    method: str

    def __repr__(self) -> str:
        return (
            f"PeakEstimate(mode={self.mode:.6g} ± {self.stderr:.2g}, fwhm={self.fwhm:.4g}, "
            f"n={self.n}, width={self.width:.3g}, method={self.method!r})"
        )


def _quantile_from_counts(counts: NDArray[np.float64], q: float) -> float:
    """Quantile (lattice units) of a lattice histogram, linear inside bins."""
    cdf = np.concatenate([[0.0], np.cumsum(counts)])
    target = q * cdf[-1]
    k = int(np.searchsorted(cdf, target, side="left"))
    k = min(max(k, 1), len(counts))
    below, c = cdf[k - 1], counts[k - 1]
    frac = (target - below) / c if c > 0 else 0.0
    return (k - 1) + float(frac)


def fd_bins(counts: ArrayLike) -> int:
    """Freedman–Diaconis histogram width ``2 IQR n^(-1/3)`` in fine bins (at least 1).

    Examples
    --------
    >>> fd_bins([0, 0, 10, 0, 0])     # all in one fine bin: IQR < 1 bin
    1
    """
    c = np.asarray(counts, dtype=float)
    n = c.sum()
    if n <= 0:
        return 1
    iqr = _quantile_from_counts(c, 0.75) - _quantile_from_counts(c, 0.25)
    return max(1, int(round(2.0 * iqr * n ** (-1.0 / 3.0))))


def ash(counts: ArrayLike, m: int) -> NDArray[np.float64]:
    """Averaged shifted histogram: counts smoothed by a triangle of half-width ``m`` (last axis).

    The triangle ``(m - |j|) / m**2``, ``|j| < m``, is two boxcars of width ``m`` in a row, each a
    difference of cumulative sums, so the cost does not depend on ``m``. The result is in counts
    per fine bin, so ``ash(c, m).sum() == c.sum()`` when the ends are empty.

    Examples
    --------
    >>> ash([0, 0, 4, 0, 0], 2).tolist()
    [0.0, 1.0, 2.0, 1.0, 0.0]
    """
    c = np.asarray(counts, dtype=float)
    if m <= 1:
        return c.copy()
    n = c.shape[-1]
    pad = [(0, 0)] * (c.ndim - 1) + [(m, m)]

    def box(a: NDArray[np.float64], shift: int) -> NDArray[np.float64]:
        # moving sum over m bins ending at index k + shift
        cs = np.cumsum(np.pad(a, pad), axis=-1)
        return (cs[..., m + shift : m + shift + n] - cs[..., shift : shift + n]) / m

    # first boxcar covers [k - m + 1, k], the second [k, k + m - 1]: together |j| < m
    return box(box(c, 0), m - 1)


def peak_kernel(
    counts: ArrayLike, m: int, level: float = PEAK_LEVEL
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Vectorised peak estimate of many lattice histograms at once.

    Parameters
    ----------
    counts : array_like, shape (B, n)
        Fine-bin counts, one histogram per row; the first and last ``m + 1`` bins must be empty
        (pad with zeros) so that the half-maximum crossings exist.
    m : int
        ASH half-width, fine bins.
    level : float
        Fraction of the maximum that bounds the parabola window.

    Returns
    -------
    mode, fwhm : ndarray, shape (B,)
        Mode and full width at half maximum, lattice units (NaN for an empty row).
    method : ndarray of int, shape (B,)
        0 parabola, 1 argmax fallback, 2 empty.
    """
    f = ash(np.atleast_2d(counts), m)
    nb, n = f.shape
    rows = np.arange(nb)
    idx = np.arange(n)
    p = f.argmax(axis=1)
    fmax = f[rows, p]
    empty = fmax <= 0
    # contiguous window around the maximum where f >= level * fmax
    above = f >= (level * fmax)[:, None]
    left = np.where(~above & (idx < p[:, None]), idx, -1).max(axis=1) + 1
    right = np.where(~above & (idx > p[:, None]), idx, n).min(axis=1) - 1
    inwin = (idx >= left[:, None]) & (idx <= right[:, None]) & ~empty[:, None]
    half = np.maximum((right - left) / 2.0, 1.0)
    x = (idx[None, :] - p[:, None]) / half[:, None]  # scaled to about [-1, 1]: well conditioned
    y = np.log(np.where(inwin, f, 1.0))
    w = np.where(inwin, f, 0.0)  # var(log counts) ~ 1 / counts
    cols = slice(int(left.min()), int(right.max()) + 1)  # only the window columns matter
    x, y, w = x[:, cols], y[:, cols], w[:, cols]
    s, t, wx = [], [], w
    for k in range(5):
        s.append(wx.sum(axis=1))
        if k < 3:
            t.append((wx * y).sum(axis=1))
        wx = wx * x
    mat = np.stack(
        [np.stack([s[4], s[3], s[2]], -1), np.stack([s[3], s[2], s[1]], -1),
         np.stack([s[2], s[1], s[0]], -1)], -2
    )
    rhs = np.stack([t[2], t[1], t[0]], -1)
    npts = right - left + 1
    det = np.linalg.det(mat)
    solvable = (npts >= 3) & ~empty & (np.abs(det) > 1e-12 * np.maximum(s[0], 1.0) ** 3)
    mat[~solvable] = np.eye(3)
    rhs[~solvable] = 0.0
    a, b, _ = np.linalg.solve(mat, rhs[..., None])[..., 0].T
    ok = solvable & (a < -_FLAT)  # a flat top (a ~ 0) has no vertex: argmax fallback
    vertex = -b / (2.0 * np.where(ok, a, -1.0)) * half
    ok &= (vertex >= left - p) & (vertex <= right - p)
    mode = p + 0.5 + np.where(ok, vertex, 0.0)
    # full width at half maximum, linear interpolation of f
    hm = 0.5 * fmax
    below = f < hm[:, None]
    lo = np.where(below & (idx < p[:, None]), idx, 0).max(axis=1)
    hi = np.where(below & (idx > p[:, None]), idx, n - 1).min(axis=1)
    flo, flo1 = f[rows, lo], f[rows, np.minimum(lo + 1, n - 1)]
    fhi, fhi1 = f[rows, hi], f[rows, np.maximum(hi - 1, 0)]
    xl = lo + (hm - flo) / np.where(flo1 > flo, flo1 - flo, 1.0)
    xr = (hi - 1) + (fhi1 - hm) / np.where(fhi1 > fhi, fhi1 - fhi, 1.0)
    fwhm = xr - xl
    method = np.where(empty, _EMPTY, np.where(ok, _PARABOLA, _ARGMAX)).astype(np.int64)
    mode = np.where(empty, np.nan, mode)
    fwhm = np.where(empty, np.nan, fwhm)
    return mode, fwhm, method


def peak_reference(
    counts: ArrayLike, m: int, level: float = PEAK_LEVEL
) -> tuple[float, float, int]:
    """Readable one-histogram version of :func:`peak_kernel` (loops and ``np.polyfit``)."""
    c = np.asarray(counts, dtype=float)
    n = len(c)
    # ASH: each fine bin receives the triangle-weighted counts of its neighbours
    f = np.zeros(n)
    norm = sum(1.0 - abs(j) / m for j in range(-(m - 1), m))
    for k in range(n):
        for j in range(-(m - 1), m):
            if 0 <= k + j < n:
                f[k] += (1.0 - abs(j) / m) * c[k + j] / norm
    p = int(np.argmax(f))
    if f[p] <= 0:
        return float("nan"), float("nan"), _EMPTY
    left = p
    while left - 1 >= 0 and f[left - 1] >= level * f[p]:
        left -= 1
    right = p
    while right + 1 < n and f[right + 1] >= level * f[p]:
        right += 1
    mode, method = p + 0.5, _ARGMAX
    if right - left + 1 >= 3:
        xs = np.arange(left, right + 1) - p
        a, b, _ = np.polyfit(xs, np.log(f[left : right + 1]), 2, w=np.sqrt(f[left : right + 1]))
        half = max((right - left) / 2.0, 1.0)
        if a * half**2 < -_FLAT and left - p <= -b / (2 * a) <= right - p:
            mode, method = p + 0.5 - b / (2 * a), _PARABOLA
    half = f[p] / 2
    lo = p
    while f[lo] >= half:
        lo -= 1
    hi = p
    while f[hi] >= half:
        hi += 1
    xl = lo + (half - f[lo]) / (f[lo + 1] - f[lo])
    xr = hi - 1 + (f[hi - 1] - half) / (f[hi - 1] - f[hi])
    return float(mode), float(xr - xl), method


def estimate_peak(
    counts: ArrayLike,
    u_lo: float,
    du: float,
    *,
    n_boot: int = N_BOOT,
    seed: int = 0,
    level: float = PEAK_LEVEL,
    mean: float | None = None,
) -> PeakEstimate:
    """Peak estimate of one lattice histogram, in physical units.

    Parameters
    ----------
    counts : array_like of int, shape (n,)
        Counts of the fine bins ``[u_lo + k du, u_lo + (k + 1) du)``.
    u_lo : float
        Lower edge of the first fine bin, mm/s (or the samples' unit).
    du : float
        Fine-bin width, mm/s.
    n_boot : int
        Poisson-bootstrap resamples for the standard error (0: no error, NaN).
    seed : int
        Seed of the bootstrap (results are reproducible).
    mean : float, optional
        Exact sample mean, mm/s, when known (else the lattice mean is used).
    """
    c = np.asarray(counts, dtype=np.int64)
    n = int(c.sum())
    if n == 0:
        nan = float("nan")
        return PeakEstimate(nan, nan, nan, 0, nan, nan, nan, "empty")
    m = fd_bins(c)
    centres = u_lo + (np.arange(len(c)) + 0.5) * du
    lattice_mean = float(np.dot(c, centres) / n)
    median = float(u_lo + _quantile_from_counts(c.astype(float), 0.5) * du)
    width = m * du
    # a histogram width of many fine bins is resolved as well by M_TARGET coarser ones: merge
    # groups of r fine bins (aligned on the lattice, so the result does not depend on chunking)
    r = max(1, m // M_TARGET)
    if r > 1:
        c = np.pad(c, (0, (-len(c)) % r)).reshape(-1, r).sum(axis=1)
        du = du * r
        m = max(1, int(round(m / r)))
    cf = c.astype(float)
    # the peak lies inside the core [Q1 - 4 IQR, Q3 + 4 IQR]: far tails (outliers) are left out of
    # the peak fit and the bootstrap, which keeps the cost independent of the velocity range
    q1, q3 = _quantile_from_counts(cf, 0.25), _quantile_from_counts(cf, 0.75)
    reach = 4.0 * max(q3 - q1, 1.0)
    core = np.zeros(len(c), dtype=bool)
    core[max(int(q1 - reach), 0) : int(q3 + reach) + 1] = True
    nz = np.flatnonzero(c * core)
    lo, hi = int(nz[0]), int(nz[-1]) + 1
    pad = m + 2
    seg = np.pad(c[lo:hi], (pad, pad))
    origin = lo - pad  # lattice index of seg[0]
    mode, fwhm, method = peak_kernel(seg[None, :].astype(float), m, level)
    stderr = float("nan")
    if n_boot > 0:
        rng = np.random.default_rng(seed)
        boot = rng.poisson(seg.astype(float), size=(n_boot, seg.size)).astype(float)
        bmode, _, _ = peak_kernel(boot, m, level)
        stderr = float(np.std(bmode, ddof=1))
        stderr = max(stderr, 1.0 / np.sqrt(12.0 * n))
    return PeakEstimate(
        mode=float(u_lo + (origin + mode[0]) * du),
        stderr=stderr * du,
        fwhm=float(fwhm[0] * du),
        n=n,
        width=width,
        mean=lattice_mean if mean is None else float(mean),
        median=median,
        method=_METHOD_NAMES[int(method[0])],
    )


def peak_velocity(
    samples: ArrayLike,
    *,
    du: float | None = None,
    n_boot: int = N_BOOT,
    seed: int = 0,
    level: float = PEAK_LEVEL,
) -> PeakEstimate:
    """Most likely value of raw samples (e.g. velocities in mm/s) by the histogram-peak parabola.

    Parameters
    ----------
    samples : array_like
        Finite samples (mm/s for velocities); NaNs are dropped.
    du : float, optional
        Fine lattice width, same unit; default an eighth of the Freedman–Diaconis width.
    n_boot, seed, level
        As in :func:`estimate_peak`.

    Returns
    -------
    PeakEstimate

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> est = peak_velocity(rng.normal(5.0, 1.0, 20_000))
    >>> abs(est.mode - 5.0) < 4 * est.stderr, abs(est.fwhm - 2.355) < 0.1   # FWHM = 2.355 sigma
    (True, True)
    """
    x = np.asarray(samples, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        raise InputError("samples: expected at least one finite value, got none")
    if du is None:
        q25, q75 = np.percentile(x, [25, 75])
        h = 2.0 * (q75 - q25) * x.size ** (-1.0 / 3.0)
        spread = float(np.ptp(x))
        du = h / 8.0 if h > 0 else (spread / 1000.0 if spread > 0 else max(abs(x[0]), 1.0) * 1e-6)
    elif not (np.isfinite(du) and du > 0):
        raise InputError(f"du = {du!r}: must be a positive lattice width (same unit as samples)")
    u_lo = np.floor(x.min() / du) * du
    k = np.floor((x - u_lo) / du).astype(np.int64)
    counts = np.bincount(k, minlength=int(k.max()) + 1)
    return estimate_peak(counts, float(u_lo), float(du), n_boot=n_boot, seed=seed, level=level,
                         mean=float(x.mean()))
