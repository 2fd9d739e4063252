r"""The robust alignment's normal equations in single precision, on the residuals.

Each Tukey-weighted step of the alignment (``_align_kernels.align_centres_robust_py``) sums 14
products over the bead's ~400 samples (the 4 x 4 normal equations of ``(delta_y, delta_x, a,
b)`` in ``v ~ a t + b - a0 delta . grad t``); in double precision that loop was a third of a
step. Here the sums are in ``float32`` (twice the lanes of a vector register: 1.69 -> 0.66 us
for 400 samples), and, so that single precision loses nothing that matters, they are taken on
the residuals ``res = v - a0 t - b0`` of the last step's gain and offset: the solution is then
the change ``(delta_y, delta_x, a - a0, b - b0)``, small, instead of ``(delta, a, b)``, whose
gain and offset are of the order of the grey levels, and the round-off of the sums, relative
to what is solved, stays ~1e-6 of a step's length (a step's solution differs from double
precision's by ~1e-6 px, the converged centres by less: each step corrects the last). The
same equations: ``X^T W v = X^T W res + X^T W X (0, 0, a0, b0)``.

Readable references: :func:`tukey_normal_equations32_py` (the sums, numpy in ``float32``) and
``_align_kernels.align_centres_robust_py`` (the alignment, in double precision; the compiled
:func:`template_align_robust32` agrees with it to 1e-6 px, ``tests/test_final_speed.py``).
Units: px; arrays ``[row, col]`` = ``[y, x]``.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from ._frame_kernels import (
    _MAD_WIN,
    _MED_WIN,
    _MEDIAN_BINS,
    _TUKEY_C,
    _capped_step,
    _gather_corners,
    _mean_std,
    _median_binned,
    _sample_corners,
    _solve4,
    _step_stops,
)

__all__ = ["template_align_robust32", "tukey_normal_equations32",
           "tukey_normal_equations32_py"]


def tukey_normal_equations32_py(res: NDArray[np.floating], t: NDArray[np.floating],
                                ty: NDArray[np.floating], tx: NDArray[np.floating], a0: float,
                                scale: float) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """``(A, rhs)``: the Tukey-weighted normal equations ``A p = rhs`` of a step (weights of
    ``res`` at the robust ``scale``), on the residuals ``res`` (``p``: the change of
    ``(delta_y, delta_x, a, b)``), in ``float32``."""
    f = np.float32
    r, t, ty, tx = (np.asarray(a, f) for a in (res, t, ty, tx))
    u = r * f(1.0 / (_TUKEY_C * scale))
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
    inv = np.float32(1.0 / (_TUKEY_C * scale))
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


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def template_align_robust32(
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
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """``_frame_kernels.template_align_robust`` (the same arguments, the same steps, the
    same robust scale and stop) with each step's normal equations in single precision on the
    residuals (module docstring); readable reference
    ``_align_kernels.align_centres_robust_py``, to ~1e-5 px."""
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
                res32[j] = np.float32(r)
            if n >= scale_tol_px:  # (after a shorter step, the last scale is kept)
                rs = res
                if scale_stride > 1:
                    for j in range(n_sc):
                        sub[j] = res[j * scale_stride]
                    rs = sub
                if first_med:  # the median lies within one standard deviation of the mean
                    mean, std = _mean_std(rs, n_sc)
                    med = _median_binned(rs, n_sc, mean - std, mean + std, work, counts, q,
                                         flags)
                    mad_hi = 2.0 * std
                else:  # near the last step's: the residuals change little from step to step
                    med = _median_binned(rs, n_sc, med - _MED_WIN * mad, med + _MED_WIN * mad,
                                         work, counts, q, flags)
                    mad_hi = _MAD_WIN * mad
                for j in range(n_sc):
                    dev[j] = abs(rs[j] - med)
                mad = _median_binned(dev, n_sc, 0.0, mad_hi, work, counts, q, flags)
                first_med = False
            scale = 1.4826 * mad + 1e-12
            tukey_normal_equations32(res32, t32, ty32, tx32, a0, scale, A, rhs)
            if abs(_solve4(A, rhs)) < 1e-300:
                good = False
                break
            n_last = n
            d0, d1, n = _capped_step(rhs, max_step_px)
            a0 += rhs[2]  # (the solution is the change: module docstring)
            b0 += rhs[3]
            cy += d0
            cx += d1
            if _step_stops(n, n_last, tol_px, extrapolate):
                break
        ok[k] = good
        if good:
            y_out[k] = cy
            x_out[k] = cx
    return y_out, x_out, ok
