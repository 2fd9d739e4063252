r"""Sub-pixel alignment of beads to their learned template (Lucas-Kanade, translation only).

A bead at a trial centre ``c`` is compared with its size's template ``T`` (the mean bead,
centred on its outline) through the model ``I(c + u) = a T(u - delta) + b``: unknown gain ``a``,
offset ``b`` and the shift ``delta`` of the true centre from ``c``. Linearised in ``delta``,
``I(c + u) ~ a T(u) + b - a delta . grad T(u)``. With the template gradients made orthogonal to
``1`` and ``T`` over the sample pixels (``G``, :func:`align_table`), the gain and offset drop out
of the shift's normal equations:

.. math:: \delta = -\frac{1}{a} M^{-1} \sum_u G(u) I(c + u), \quad
          M = \sum_u G G^T, \quad a = \frac{\sum_u (T - \bar T) I}{\sum_u (T - \bar T)^2}

and the centre moves to ``c + delta`` (one Gauss-Newton step); the image is resampled
bilinearly at the new centre and the step repeated until it is shorter than ``tol_px``. Every
pixel of the template takes part where it is finite and inside ``r_mask * r`` (the bead's own
face and outline: what lies beyond is the neighbours, which differ from bead to bead); the
``n_max`` with the steepest template gradient are kept (they carry the position).

Why: the mean bead carries the whole appearance (shading, highlight, limb, rim, texture), so
the alignment uses all of it, with no assumption about how beads look; the centre it gives is
the template's, i.e. the outline's (:mod:`~shearseg.imaging.detect.learn`).

``align_centres`` (numba) and ``align_centres_py`` (readable) agree to round-off
(``tests/test_detect_appearance.py``). Units: px; arrays ``[row, col]`` = ``[y, x]``.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from ._frame_kernels import (
    template_align,
    template_align_robust,
    template_align_robust_edge,
)

__all__ = ["AlignTable", "align_table", "align_centres", "align_centres_cut",
           "align_centres_py", "align_centres_robust_py", "TUKEY_C"]


class AlignTable(NamedTuple):
    """Sample pixels of a template and the precomputed normal equations (see module doc)."""

    dy: NDArray[np.int64]  # row offsets of the sample pixels from the template's middle
    dx: NDArray[np.int64]
    tc: NDArray[np.float64]  # template minus its mean over the samples
    gy: NDArray[np.float64]  # template gradient, orthogonal to 1 and T over the samples
    gx: NDArray[np.float64]
    minv: NDArray[np.float64]  # inverse of M = sum G G^T, (2, 2)
    stt: float  # sum of tc**2
    reach: int  # largest |offset| + 1: the box a bead needs inside the frame
    t: NDArray[np.float64]  # the template's grey levels at the samples
    ty: NDArray[np.float64]  # its gradient there (not orthogonalised)
    tx: NDArray[np.float64]


def align_table(template: NDArray[np.floating], r_px: float, r_mask: float = 1.0,
                n_max: int = 400) -> AlignTable | None:
    """The sample pixels and normal equations of ``template`` (module docstring).

    Returns None when the template has too few usable pixels or no position information
    (a flat template), so the caller falls back to another refinement.
    """
    t = np.asarray(template, float)
    h = t.shape[0] // 2
    gyy, gxx = np.gradient(t)
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    ok = (np.isfinite(t) & np.isfinite(gyy) & np.isfinite(gxx)
          & (np.hypot(yy, xx) <= r_mask * r_px))
    if ok.sum() < 12:
        return None
    g2 = gyy[ok] ** 2 + gxx[ok] ** 2
    idx = np.flatnonzero(ok.ravel())
    if idx.size > n_max:
        idx = idx[np.argsort(-g2, kind="stable")[:n_max]]
    tv = t.ravel()[idx]
    gy = gyy.ravel()[idx]
    gx = gxx.ravel()[idx]
    ty, tx = gy.copy(), gx.copy()
    tc = tv - tv.mean()
    stt = float((tc * tc).sum())
    if stt <= 0:
        return None
    # orthogonal to 1 (subtract the mean) and to T (subtract the projection on tc)
    gy = gy - gy.mean()
    gx = gx - gx.mean()
    gy = gy - tc * (gy @ tc) / stt
    gx = gx - tc * (gx @ tc) / stt
    m = np.array([[gy @ gy, gy @ gx], [gx @ gy, gx @ gx]])
    if np.linalg.cond(m) > 1e6:
        return None
    dy = yy.ravel()[idx].astype(np.int64)
    dx = xx.ravel()[idx].astype(np.int64)
    reach = int(max(np.abs(dy).max(), np.abs(dx).max())) + 2
    return AlignTable(dy, dx, tc, gy, gx, np.linalg.inv(m), stt, reach, tv, ty, tx)


def align_centres_py(img: NDArray[np.floating], y: NDArray[np.float64], x: NDArray[np.float64],
                     tab: AlignTable, steps: int = 6, tol_px: float = 0.01,
                     max_step_px: float = 1.0) -> tuple[NDArray, NDArray, NDArray[np.bool_]]:
    """Readable reference of :func:`align_centres`: ``(y, x, ok)``; ``ok`` False where the bead
    leaves the frame or the gain is not positive (the centre then keeps its start)."""
    rows, cols = img.shape
    y_out = np.asarray(y, float).copy()
    x_out = np.asarray(x, float).copy()
    ok = np.ones(y_out.size, bool)
    for k in range(y_out.size):
        cy, cx = y_out[k], x_out[k]
        for _ in range(steps):
            iy, ix = int(np.floor(cy)), int(np.floor(cx))
            if (iy - tab.reach < 0 or ix - tab.reach < 0 or iy + tab.reach >= rows
                    or ix + tab.reach >= cols):
                ok[k] = False
                break
            fy, fx = cy - iy, cx - ix
            r, c = iy + tab.dy, ix + tab.dx
            v = ((1 - fy) * ((1 - fx) * img[r, c] + fx * img[r, c + 1])
                 + fy * ((1 - fx) * img[r + 1, c] + fx * img[r + 1, c + 1]))
            a = float(tab.tc @ v) / tab.stt
            if not a > 0:
                ok[k] = False
                break
            b = np.array([tab.gy @ v, tab.gx @ v])
            d = -(tab.minv @ b) / a
            n = float(np.hypot(d[0], d[1]))
            if n > max_step_px:
                d = d * (max_step_px / n)
            cy, cx = cy + d[0], cx + d[1]
            if n < tol_px:
                break
        if ok[k]:
            y_out[k], x_out[k] = cy, cx
    return y_out, x_out, ok


@numba.njit(cache=True, nogil=True)
def _align(img, y, x, dy, dx, tc, gy, gx, minv, stt, reach, steps, tol_px, max_step_px):
    rows, cols = img.shape
    n_s = dy.size
    y_out = y.copy()
    x_out = x.copy()
    ok = np.ones(y.size, np.bool_)
    for k in range(y.size):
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
            w00 = (1 - fy) * (1 - fx)
            w01 = (1 - fy) * fx
            w10 = fy * (1 - fx)
            w11 = fy * fx
            s_t = 0.0
            s_y = 0.0
            s_x = 0.0
            for j in range(n_s):
                r = iy + dy[j]
                c = ix + dx[j]
                v = (w00 * img[r, c] + w01 * img[r, c + 1]
                     + w10 * img[r + 1, c] + w11 * img[r + 1, c + 1])
                s_t += tc[j] * v
                s_y += gy[j] * v
                s_x += gx[j] * v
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


def align_centres(img: NDArray[np.floating], y: NDArray[np.float64], x: NDArray[np.float64],
                  tab: AlignTable, steps: int = 6, tol_px: float = 0.01,
                  max_step_px: float = 1.0, robust: bool = False
                  ) -> tuple[NDArray, NDArray, NDArray[np.bool_]]:
    """Align each bead at ``(y, x)`` to the template of ``tab`` (module docstring).

    ``robust``: Tukey-weighted steps (:func:`align_centres_robust_py`), so that what lies
    over part of a bead (a neighbour, a speck, an overlapping shadow) does not pull its centre.

    Returns
    -------
    y, x : ndarray
        Aligned centres, px (the start where ``ok`` is False).
    ok : ndarray of bool
        False where the bead's sample box leaves the frame or its gain is not positive.
    """
    y = np.ascontiguousarray(y, np.float64)
    x = np.ascontiguousarray(x, np.float64)
    if y.size == 0:
        return y.copy(), x.copy(), np.ones(0, bool)
    # the same steps as _align_robust / _align, compiled for speed (2-3x; _frame_kernels)
    if robust:
        return template_align_robust(np.ascontiguousarray(img), y, x, tab.dy, tab.dx, tab.tc,
                                     float(tab.stt), tab.t, tab.ty, tab.tx, int(tab.reach),
                                     int(steps), float(tol_px), float(max_step_px))
    return template_align(np.ascontiguousarray(img), y, x, tab.dy, tab.dx, tab.tc, tab.gy,
                          tab.gx, tab.minv, float(tab.stt), int(tab.reach), int(steps),
                          float(tol_px), float(max_step_px))


#: Tukey's biweight constant, in robust standard deviations of the residuals.
TUKEY_C = 4.685


def _tukey_weights_py(res: NDArray[np.float64]) -> NDArray[np.float64]:
    s = 1.4826 * float(np.median(np.abs(res - np.median(res)))) + 1e-12
    u = res / (TUKEY_C * s)
    return np.where(np.abs(u) < 1, (1 - u * u) ** 2, 0.0)


def align_centres_robust_py(img: NDArray[np.floating], y: NDArray[np.float64],
                            x: NDArray[np.float64], tab: AlignTable, steps: int = 8,
                            tol_px: float = 0.01, max_step_px: float = 1.0,
                            min_inside: float | None = None
                            ) -> tuple[NDArray, NDArray, NDArray[np.bool_]]:
    """Readable reference of :func:`align_centres` with ``robust=True``.

    Each step solves the weighted least squares for ``(delta_y, delta_x, a, b)`` in
    ``I(c + u) ~ a T(u) + b - a0 delta . grad T(u)`` (``a0`` the last gain), with Tukey
    biweights of the last residuals: pixels where something else lies over the bead (a
    neighbour's outline, a speck, an overlapping shadow) stop pulling on its centre.

    ``min_inside``: a bead cut by the frame is aligned on its samples inside the frame (of the
    bilinear 2 x 2 stencil), if at least this fraction of them is; None: it is not aligned.
    """
    rows, cols = img.shape
    y_out = np.asarray(y, float).copy()
    x_out = np.asarray(x, float).copy()
    ok = np.ones(y_out.size, bool)
    for k in range(y_out.size):
        cy, cx = y_out[k], x_out[k]
        a0, b0 = np.nan, 0.0
        for _ in range(steps):
            iy, ix = int(np.floor(cy)), int(np.floor(cx))
            r, c = iy + tab.dy, ix + tab.dx
            use = (r >= 0) & (c >= 0) & (r + 1 < rows) & (c + 1 < cols)
            if not use.all() and (min_inside is None or use.mean() < min_inside):
                ok[k] = False
                break
            fy, fx = cy - iy, cx - ix
            r, c = r[use], c[use]
            t, ty, tx = tab.t[use], tab.ty[use], tab.tx[use]
            v = ((1 - fy) * ((1 - fx) * img[r, c] + fx * img[r, c + 1])
                 + fy * ((1 - fx) * img[r + 1, c] + fx * img[r + 1, c + 1]))
            if np.isnan(a0):  # the first step: gain and offset of a plain regression
                tcu = t - t.mean()
                a0 = float(tcu @ (v - v.mean())) / float(tcu @ tcu)
                b0 = float(v.mean() - a0 * t.mean())
            if not a0 > 0:
                ok[k] = False
                break
            w = _tukey_weights_py(v - a0 * t - b0)
            X = np.c_[-a0 * ty, -a0 * tx, t, np.ones_like(t)]
            A = X.T @ (w[:, None] * X)
            rhs = X.T @ (w * v)
            try:
                p = np.linalg.solve(A, rhs)
            except np.linalg.LinAlgError:
                ok[k] = False
                break
            d = p[:2]
            a0, b0 = float(p[2]), float(p[3])
            n = float(np.hypot(d[0], d[1]))
            if n > max_step_px:
                d = d * (max_step_px / n)
            cy, cx = cy + d[0], cx + d[1]
            if n < tol_px:
                break
        if ok[k]:
            y_out[k], x_out[k] = cy, cx
    return y_out, x_out, ok


@numba.njit(cache=True, nogil=True)
def _align_robust(img, y, x, dy, dx, tc, stt, t, ty, tx, reach, steps, tol_px, max_step_px):
    rows, cols = img.shape
    n_s = dy.size
    y_out = y.copy()
    x_out = x.copy()
    ok = np.ones(y.size, np.bool_)
    v = np.empty(n_s)
    res = np.empty(n_s)
    t_mean = t.mean()
    for k in range(y.size):
        cy = y[k]
        cx = x[k]
        good = True
        first = True
        a0 = 0.0
        b0 = 0.0
        for _ in range(steps):
            iy = int(np.floor(cy))
            ix = int(np.floor(cx))
            if iy - reach < 0 or ix - reach < 0 or iy + reach >= rows or ix + reach >= cols:
                good = False
                break
            fy = cy - iy
            fx = cx - ix
            w00 = (1 - fy) * (1 - fx)
            w01 = (1 - fy) * fx
            w10 = fy * (1 - fx)
            w11 = fy * fx
            for j in range(n_s):
                r = iy + dy[j]
                c = ix + dx[j]
                v[j] = (w00 * img[r, c] + w01 * img[r, c + 1]
                        + w10 * img[r + 1, c] + w11 * img[r + 1, c + 1])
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
                res[j] = v[j] - a0 * t[j] - b0
            med = np.median(res)
            s = 1.4826 * np.median(np.abs(res - med)) + 1e-12
            A = np.zeros((4, 4))
            rhs = np.zeros(4)
            xr = np.empty(4)
            for j in range(n_s):
                u = res[j] / (TUKEY_C * s)
                if abs(u) >= 1.0:
                    continue
                wj = (1.0 - u * u) ** 2
                xr[0] = -a0 * ty[j]
                xr[1] = -a0 * tx[j]
                xr[2] = t[j]
                xr[3] = 1.0
                for p in range(4):
                    rhs[p] += wj * xr[p] * v[j]
                    for q in range(p, 4):
                        A[p, q] += wj * xr[p] * xr[q]
            for p in range(4):
                for q in range(p):
                    A[p, q] = A[q, p]
            if abs(np.linalg.det(A)) < 1e-300:
                good = False
                break
            sol = np.linalg.solve(A, rhs)
            d0 = sol[0]
            d1 = sol[1]
            a0 = sol[2]
            b0 = sol[3]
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


@numba.njit(cache=True, nogil=True)
def _align_robust_edge(img, y, x, dy, dx, t, ty, tx, steps, tol_px, max_step_px, min_inside):
    rows, cols = img.shape
    n_s = dy.size
    y_out = y.copy()
    x_out = x.copy()
    ok = np.ones(y.size, np.bool_)
    v = np.empty(n_s)
    res = np.empty(n_s)
    idx = np.empty(n_s, np.int64)
    for k in range(y.size):
        cy = y[k]
        cx = x[k]
        good = True
        first = True
        a0 = 0.0
        b0 = 0.0
        for _ in range(steps):
            iy = int(np.floor(cy))
            ix = int(np.floor(cx))
            m = 0
            for j in range(n_s):
                r = iy + dy[j]
                c = ix + dx[j]
                if r >= 0 and c >= 0 and r + 1 < rows and c + 1 < cols:
                    idx[m] = j
                    m += 1
            if m < min_inside * n_s or m < 12:
                good = False
                break
            fy = cy - iy
            fx = cx - ix
            w00 = (1 - fy) * (1 - fx)
            w01 = (1 - fy) * fx
            w10 = fy * (1 - fx)
            w11 = fy * fx
            for q in range(m):
                j = idx[q]
                r = iy + dy[j]
                c = ix + dx[j]
                v[q] = (w00 * img[r, c] + w01 * img[r, c + 1]
                        + w10 * img[r + 1, c] + w11 * img[r + 1, c + 1])
            if first:
                tm = 0.0
                vm = 0.0
                for q in range(m):
                    tm += t[idx[q]]
                    vm += v[q]
                tm /= m
                vm /= m
                num = 0.0
                den = 0.0
                for q in range(m):
                    num += (t[idx[q]] - tm) * (v[q] - vm)
                    den += (t[idx[q]] - tm) ** 2
                a0 = num / den if den > 0 else 0.0
                b0 = vm - a0 * tm
                first = False
            if not a0 > 0:
                good = False
                break
            for q in range(m):
                res[q] = v[q] - a0 * t[idx[q]] - b0
            med = np.median(res[:m])
            s = 1.4826 * np.median(np.abs(res[:m] - med)) + 1e-12
            A = np.zeros((4, 4))
            rhs = np.zeros(4)
            xr = np.empty(4)
            for q in range(m):
                u = res[q] / (TUKEY_C * s)
                if abs(u) >= 1.0:
                    continue
                wj = (1.0 - u * u) ** 2
                j = idx[q]
                xr[0] = -a0 * ty[j]
                xr[1] = -a0 * tx[j]
                xr[2] = t[j]
                xr[3] = 1.0
                for p in range(4):
                    rhs[p] += wj * xr[p] * v[q]
                    for p2 in range(p, 4):
                        A[p, p2] += wj * xr[p] * xr[p2]
            for p in range(4):
                for p2 in range(p):
                    A[p, p2] = A[p2, p]
            if abs(np.linalg.det(A)) < 1e-300:
                good = False
                break
            sol = np.linalg.solve(A, rhs)
            d0 = sol[0]
            d1 = sol[1]
            a0 = sol[2]
            b0 = sol[3]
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


def align_centres_cut(img: NDArray[np.floating], y: NDArray[np.float64],
                      x: NDArray[np.float64], tab: AlignTable, steps: int = 8,
                      tol_px: float = 0.01, max_step_px: float = 1.0, min_inside: float = 0.6
                      ) -> tuple[NDArray, NDArray, NDArray[np.bool_]]:
    """:func:`align_centres` (robust) for beads cut by the frame: aligned on the template's
    samples that fall inside it, where at least ``min_inside`` of them do
    (:func:`align_centres_robust_py` with ``min_inside`` is the readable reference).

    Why: a bead at the frame's edge refined another way (the ring) would carry that method's
    bias, and a bead crossing into the edge band would jump by the difference, a velocity
    bias in the tracks.
    """
    y = np.ascontiguousarray(y, np.float64)
    x = np.ascontiguousarray(x, np.float64)
    if y.size == 0:
        return y.copy(), x.copy(), np.ones(0, bool)
    # the steps of _align_robust_edge, compiled for speed (x3; _frame_kernels)
    return template_align_robust_edge(np.ascontiguousarray(img), y, x, tab.dy, tab.dx, tab.t,
                                      tab.ty, tab.tx, int(steps), float(tol_px),
                                      float(max_step_px), float(min_inside))
