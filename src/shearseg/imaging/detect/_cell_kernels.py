"""Compiled smoothed gradient of :func:`~.cell.packing_bounds`, beside a readable reference.

:func:`smoothed_gradient` is bit-for-bit :func:`smoothed_gradient_py` (the numpy/scipy steps
that ``packing_bounds`` ran itself before): the same float32 roundings in the same order, so
the bounds, and every detection that they keep or drop, are the same. One compiled function
on the 67 x 214 px subsample of a 1280 x 400 px frame instead of eight numpy/scipy calls,
whose overheads were most of their 0.55 ms. Units: pixels; arrays are indexed ``[row, col]``.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

__all__ = ["gaussian_weights", "smoothed_gradient", "smoothed_gradient_py"]


def gaussian_weights(sigma: float) -> NDArray[np.float64]:
    """The 1-D weights of ``scipy.ndimage.gaussian_filter(..., sigma)`` (``truncate=4``):
    ``exp(-x^2 / (2 sigma^2))`` for ``|x| <= int(4 sigma + 0.5)``, normalised to sum 1, in
    scipy's own arithmetic (``_gaussian_kernel1d``)."""
    radius = int(4.0 * float(sigma) + 0.5)
    x = np.arange(-radius, radius + 1)
    phi = np.exp(-0.5 / (sigma * sigma) * x**2)
    return phi / phi.sum()


@numba.njit(cache=True, nogil=True)
def smoothed_gradient(img: NDArray[np.float32], k: int, w: NDArray[np.float64]
                      ) -> tuple[NDArray[np.float32], NDArray[np.float32], bool]:
    """The gradient magnitude of the smoothed subsample of ``img`` (bit-for-bit
    :func:`smoothed_gradient_py` where the subsampled pixels are finite).

    Parameters
    ----------
    img : 2-D float32 array
        The frame.
    k : int
        Subsampling step, px: every ``k``-th pixel of every ``k``-th row is kept.
    w : 1-D float64 array, odd length
        Gaussian weights (:func:`gaussian_weights`), in subsampled pixels.

    Returns
    -------
    g, g_t : 2-D float32 arrays
        ``g``: the sum of the absolute central differences along both axes of the subsample
        smoothed by ``w`` (scipy's ``gaussian_filter``, mode ``nearest``; the border rows and
        columns copied from the nearest inner ones); ``g_t`` its transpose, contiguous.
    finite : bool
        Whether every subsampled pixel is finite (where not, ``g`` is empty and the reference
        is to be used: scipy lets NaN spread within the filter's reach).
    """
    nr = (img.shape[0] + k - 1) // k
    nc = (img.shape[1] + k - 1) // k
    r = (w.shape[0] - 1) // 2
    sub = np.empty((nr, nc))
    for i in range(nr):
        for j in range(nc):
            v = img[i * k, j * k]
            if not np.isfinite(v):
                return np.empty((0, 0), np.float32), np.empty((0, 0), np.float32), False
            sub[i, j] = v
    # scipy's NI_Correlate1D for symmetric weights, each output as it evaluates it:
    # x[i] w[0], then += (x[i-k] + x[i+k]) w[k] for k = r .. 1 (the outer pair first;
    # unfused multiply-adds), rounded to float32, the output dtype; along the columns (axis 0)
    # first, then along the rows. The loops run over the outputs innermost, so they vectorise
    # and every output still sees its own operations in that order.
    sm0 = np.empty((nr, nc))
    for i in range(nr):
        acc = sub[i] * w[r]
        for t in range(r, 0, -1):
            acc += (sub[max(i - t, 0)] + sub[min(i + t, nr - 1)]) * w[r - t]
        for j in range(nc):
            sm0[i, j] = np.float64(np.float32(acc[j]))
    ext = np.empty(nc + 2 * r)  # one row with "nearest" margins
    sm = np.empty((nr, nc), np.float32)
    acc = np.empty(nc)
    for i in range(nr):
        ext[r:r + nc] = sm0[i]
        ext[:r] = sm0[i, 0]
        ext[r + nc:] = sm0[i, nc - 1]
        for j in range(nc):
            acc[j] = ext[r + j] * w[r]
        for t in range(r, 0, -1):
            for j in range(nc):
                acc[j] += (ext[r + j - t] + ext[r + j + t]) * w[r - t]
        for j in range(nc):
            sm[i, j] = np.float32(acc[j])
    g = np.empty((nr, nc), np.float32)
    for i in range(1, nr - 1):
        up = sm[i - 1]
        mid = sm[i]
        down = sm[i + 1]
        for j in range(1, nc - 1):
            g[i, j] = np.float32(abs(down[j] - up[j])) + np.float32(abs(mid[j + 1] - mid[j - 1]))
    # the border copies the nearest inner value (np.pad's "edge")
    for i in range(1, nr - 1):
        g[i, 0] = g[i, 1]
        g[i, nc - 1] = g[i, nc - 2]
    g[0] = g[1]
    g[nr - 1] = g[nr - 2]
    return g, np.ascontiguousarray(g.T), True


def smoothed_gradient_py(img: NDArray[np.float32], k: int, sigma: float) -> NDArray[np.float32]:
    """Readable reference of :func:`smoothed_gradient`'s ``g`` (``sigma`` in subsampled
    pixels)."""
    sub = np.ascontiguousarray(img[::k, ::k])
    sm = ndimage.gaussian_filter(sub, sigma, mode="nearest")
    g = np.abs(sm[2:, 1:-1] - sm[:-2, 1:-1])
    g += np.abs(sm[1:-1, 2:] - sm[1:-1, :-2])
    return np.pad(g, 1, mode="edge")


