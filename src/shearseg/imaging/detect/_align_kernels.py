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

__all__ = ["AlignTable", "align_table", "align_centres", "align_centres_py"]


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
    return AlignTable(dy, dx, tc, gy, gx, np.linalg.inv(m), stt, reach)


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
                  max_step_px: float = 1.0) -> tuple[NDArray, NDArray, NDArray[np.bool_]]:
    """Align each bead at ``(y, x)`` to the template of ``tab`` (module docstring).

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
    return _align(np.ascontiguousarray(img), y, x, tab.dy, tab.dx, tab.tc, tab.gy, tab.gx,
                  tab.minv, float(tab.stt), int(tab.reach), int(steps), float(tol_px),
                  float(max_step_px))
