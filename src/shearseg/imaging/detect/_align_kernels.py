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

The readable references are ``align_centres_py`` (plain) and ``align_centres_robust_py``
(Tukey-weighted, and for beads cut by the frame); the compiled kernels ``align_centres`` and
``align_centres_cut`` call live in :mod:`~shearseg.imaging.detect._frame_kernels`, and the tests
check they agree to round-off (``tests/test_detect_appearance.py``,
``tests/test_speed_kernels.py``). Units: px; arrays ``[row, col]`` = ``[y, x]``.
"""

from __future__ import annotations

from typing import NamedTuple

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


def _bilinear_py(img: NDArray[np.floating], r: NDArray[np.int64], c: NDArray[np.int64],
                 fy: float, fx: float) -> NDArray[np.float64]:
    """The image at ``(r + fy, c + fx)``, bilinearly (``0 <= fy, fx < 1``)."""
    return ((1 - fy) * ((1 - fx) * img[r, c] + fx * img[r, c + 1])
            + fy * ((1 - fx) * img[r + 1, c] + fx * img[r + 1, c + 1]))


def _capped_py(d: NDArray[np.float64], max_step_px: float) -> tuple[NDArray[np.float64], float]:
    """The step ``d`` (px), shortened to ``max_step_px`` if longer, and its length before."""
    n = float(np.hypot(d[0], d[1]))
    return (d * (max_step_px / n) if n > max_step_px else d), n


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
            v = _bilinear_py(img, iy + tab.dy, ix + tab.dx, cy - iy, cx - ix)
            a = float(tab.tc @ v) / tab.stt
            if not a > 0:
                ok[k] = False
                break
            b = np.array([tab.gy @ v, tab.gx @ v])
            d, n = _capped_py(-(tab.minv @ b) / a, max_step_px)
            cy, cx = cy + d[0], cx + d[1]
            if n < tol_px:
                break
        if ok[k]:
            y_out[k], x_out[k] = cy, cx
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
    # the steps of align_centres_robust_py / align_centres_py, compiled (_frame_kernels)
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
            t, ty, tx = tab.t[use], tab.ty[use], tab.tx[use]
            v = _bilinear_py(img, r[use], c[use], cy - iy, cx - ix)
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
            d, n = _capped_py(p[:2], max_step_px)
            a0, b0 = float(p[2]), float(p[3])
            cy, cx = cy + d[0], cx + d[1]
            if n < tol_px:
                break
        if ok[k]:
            y_out[k], x_out[k] = cy, cx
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
    # the steps of align_centres_robust_py(min_inside=...), compiled (_frame_kernels)
    return template_align_robust_edge(np.ascontiguousarray(img), y, x, tab.dy, tab.dx, tab.t,
                                      tab.ty, tab.tx, int(steps), float(tol_px),
                                      float(max_step_px), float(min_inside))
