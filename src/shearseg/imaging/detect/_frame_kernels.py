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
    "bin_mean",
    "bin_mean_py",
    "peak_subpixel",
    "peak_subpixel_py",
    "template_align",
    "template_align_py",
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
        return out
    for i in range(rows):
        for j in range(cols):
            s = np.float32(img[i * b, j * b])
            for di in range(b):
                for dj in range(b):
                    if di or dj:
                        s = _acc32(s, img[i * b + di, j * b + dj])
            out[i, j] = s * scale
    return out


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

