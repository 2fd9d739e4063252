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

A bead that neighbours cover in part (beads at other depths, their shadows) is aligned again
on the samples they do not cover, where those they cover disagree with the template
(:func:`align_covered`, the section comment before it).

The readable references are ``align_centres_py`` (plain) and ``align_centres_robust_py``
(Tukey-weighted, for beads cut by the frame, and on the samples no neighbour covers); the
compiled kernels ``align_centres`` and ``align_centres_cut`` call live in
:mod:`~shearseg.imaging.detect._frame_kernels`, those of :func:`align_covered` here, and the
tests check they agree to round-off (``tests/test_detect_appearance.py``,
``tests/test_speed_kernels.py``, ``tests/test_detect_align.py``). Units: px; arrays
``[row, col]`` = ``[y, x]``.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from ...errors import InputError
from ._frame_kernels import (
    _MEDIAN_BINS,
    TUKEY_C,
    _capped_step,
    _mean_std,
    _median_binned,
    _robust_scale,
    _sample_corners,
    _solve4,
    _step_stops,
    _tukey_normal_equations,
    template_align,
    template_align_robust,
    tukey_normal_equations32,
)
from ._rules_kernels import row_counts

__all__ = ["AlignTable", "align_table", "align_centres", "align_centres_cut",
           "align_centres_py", "align_centres_robust_py", "TUKEY_C", "align_covered",
           "neighbour_keep", "neighbour_keep_py", "covered_offset_py",
           "template_align_robust_kept", "template_align_robust_edge", "COVERED_MIN_OFFSET"]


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
        # in the template's row-major order again: a bead's samples then lie along rows of the
        # frame and are read in order (the alignment 0-3.5 % faster than in the order of the
        # gradient); the sums change by round-off only (1e-10 px)
        idx = np.sort(idx[np.argsort(-g2, kind="stable")[:n_max]])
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
                  max_step_px: float = 1.0, robust: bool = False,
                  scale_tol_px: float = 0.0, extrapolate: bool = False, scale_stride: int = 1,
                  float32: bool = False) -> tuple[NDArray, NDArray, NDArray[np.bool_]]:
    """Align each bead at ``(y, x)`` to the template of ``tab`` (module docstring).

    ``robust``: Tukey-weighted steps (:func:`align_centres_robust_py`), so that what lies
    over part of a bead (a neighbour, a speck, an overlapping shadow) does not pull its centre;
    ``scale_tol_px``: the robust scale of the residuals is estimated again after each step of
    at least this length (px), kept after a shorter one (0: on every step); ``extrapolate``
    (with ``robust``): a bead also stops after a step where the distance still to go,
    extrapolated at the ratio of the last two steps' lengths, is shorter than ``tol_px``
    (:func:`align_centres_robust_py`); ``scale_stride`` (with ``robust``): the robust scale
    from every ``scale_stride``-th sample's residual (:func:`align_centres_robust_py`);
    ``float32`` (with ``robust``): each step's normal equations in single precision, on the
    residuals (:func:`._frame_kernels.tukey_normal_equations32`; centres within ~1e-5 px).

    Returns
    -------
    y, x : ndarray
        Aligned centres, px (the start where ``ok`` is False).
    ok : ndarray of bool
        False where the bead's sample box leaves the frame or its gain is not positive.

    Raises
    ------
    InputError
        ``scale_stride`` is not a whole number of at least 1.
    """
    if int(scale_stride) != scale_stride or scale_stride < 1:
        raise InputError(f"scale_stride = {scale_stride!r}: must be a whole number >= 1")
    y = np.ascontiguousarray(y, np.float64)
    x = np.ascontiguousarray(x, np.float64)
    if y.size == 0:
        return y.copy(), x.copy(), np.ones(0, bool)
    # the steps of align_centres_robust_py / align_centres_py, compiled (_frame_kernels)
    if robust:
        return template_align_robust(
            np.ascontiguousarray(img), y, x, tab.dy, tab.dx, tab.tc, float(tab.stt), tab.t,
            tab.ty, tab.tx, int(tab.reach), int(steps), float(tol_px), float(max_step_px),
            float(scale_tol_px), bool(extrapolate), int(scale_stride), bool(float32))
    return template_align(np.ascontiguousarray(img), y, x, tab.dy, tab.dx, tab.tc, tab.gy,
                          tab.gx, tab.minv, float(tab.stt), int(tab.reach), int(steps),
                          float(tol_px), float(max_step_px))


def _robust_scale_py(res: NDArray[np.float64]) -> float:
    """1.4826 times the median absolute deviation of ``res`` (the standard deviation of normal
    residuals)."""
    return 1.4826 * float(np.median(np.abs(res - np.median(res)))) + 1e-12


def _tukey_weights_py(res: NDArray[np.float64], s: float | None = None) -> NDArray[np.float64]:
    """Tukey's biweights of ``res`` at the robust scale ``s`` (None: ``res``'s own)."""
    s = _robust_scale_py(res) if s is None else s
    u = res / (TUKEY_C * s)
    return np.where(np.abs(u) < 1, (1 - u * u) ** 2, 0.0)


def align_centres_robust_py(img: NDArray[np.floating], y: NDArray[np.float64],
                            x: NDArray[np.float64], tab: AlignTable, steps: int = 8,
                            tol_px: float = 0.01, max_step_px: float = 1.0,
                            min_inside: float | None = None,
                            keep: NDArray[np.bool_] | None = None,
                            scale_tol_px: float = 0.0, extrapolate: bool = False,
                            scale_stride: int = 1
                            ) -> tuple[NDArray, NDArray, NDArray[np.bool_]]:
    """Readable reference of :func:`align_centres` with ``robust=True``.

    Each step solves the weighted least squares for ``(delta_y, delta_x, a, b)`` in
    ``I(c + u) ~ a T(u) + b - a0 delta . grad T(u)`` (``a0`` the last gain), with Tukey
    biweights of the last residuals: pixels where something else lies over the bead (a
    neighbour's outline, a speck, an overlapping shadow) stop pulling on its centre.

    ``min_inside``: a bead cut by the frame is aligned on its samples inside the frame (of the
    bilinear 2 x 2 stencil), if at least this fraction of them is; None: it is not aligned.

    ``keep``: ``(n, n_samples)`` bool, the samples each bead is aligned on (False: left out, a
    neighbour lies there, :func:`neighbour_keep`); at least ``min_inside`` of the samples (and
    12) must be both kept and inside the frame.

    ``scale_tol_px``: the robust scale of the residuals (1.4826 MAD) is estimated again after
    each step of at least this length (px) and kept after a shorter one (0: on every step).

    ``extrapolate``: also stop after a step (the second or later) where the distance still to
    go, extrapolated as a geometric series at the ratio ``r = n_k / n_(k-1) < 1`` of the last
    two steps' lengths (Gauss-Newton converges geometrically near the solution),
    ``n_k r / (1 - r)``, is shorter than ``tol_px``: ``n_k**2 < tol_px (n_(k-1) - n_k)``. The
    plain stop takes one more step, of about ``n_k r``, there.

    ``scale_stride``: the robust scale from the residuals of every ``scale_stride``-th sample
    used (in the samples' order, which spreads them over the bead); 1: all.
    """
    rows, cols = img.shape
    y_out = np.asarray(y, float).copy()
    x_out = np.asarray(x, float).copy()
    ok = np.ones(y_out.size, bool)
    for k in range(y_out.size):
        cy, cx = y_out[k], x_out[k]
        a0, b0 = np.nan, 0.0
        scale, n, n_last = np.nan, np.inf, np.inf
        for _ in range(steps):
            iy, ix = int(np.floor(cy)), int(np.floor(cx))
            r, c = iy + tab.dy, ix + tab.dx
            inside = (r >= 0) & (c >= 0) & (r + 1 < rows) & (c + 1 < cols)
            use = inside if keep is None else inside & keep[k]
            if ((not inside.all() and min_inside is None)
                    or (not use.all() and use.mean() < (min_inside or 0.0)) or use.sum() < 12):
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
            if n >= scale_tol_px:
                scale = _robust_scale_py((v - a0 * t - b0)[::scale_stride])
            w = _tukey_weights_py(v - a0 * t - b0, scale)
            X = np.c_[-a0 * ty, -a0 * tx, t, np.ones_like(t)]
            A = X.T @ (w[:, None] * X)
            rhs = X.T @ (w * v)
            try:
                p = np.linalg.solve(A, rhs)
            except np.linalg.LinAlgError:
                ok[k] = False
                break
            n_last = n
            d, n = _capped_py(p[:2], max_step_px)
            a0, b0 = float(p[2]), float(p[3])
            cy, cx = cy + d[0], cx + d[1]
            if n < tol_px or (extrapolate and n < n_last < np.inf
                              and n * n < tol_px * (n_last - n)):
                break
        if ok[k]:
            y_out[k], x_out[k] = cy, cx
    return y_out, x_out, ok


def align_centres_cut(img: NDArray[np.floating], y: NDArray[np.float64],
                      x: NDArray[np.float64], tab: AlignTable, steps: int = 8,
                      tol_px: float = 0.01, max_step_px: float = 1.0, min_inside: float = 0.6,
                      extrapolate: bool = False, scale_tol_px: float = 0.0,
                      scale_stride: int = 1, float32: bool = False
                      ) -> tuple[NDArray, NDArray, NDArray[np.bool_]]:
    """:func:`align_centres` (robust) for beads cut by the frame: aligned on the template's
    samples that fall inside it, where at least ``min_inside`` of them do
    (:func:`align_centres_robust_py` with ``min_inside`` is the readable reference);
    ``extrapolate``, ``scale_tol_px``, ``scale_stride`` and ``float32`` as
    :func:`align_centres`.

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
                                      float(max_step_px), float(min_inside), bool(extrapolate),
                                      float(scale_tol_px), int(scale_stride), bool(float32))


# --- beads that a neighbour covers in part -----------------------------------------------------
#
# Beads at different depths behind the window overlap in projection (up to ~15 % of d): where a
# neighbour covers part of a bead, the bead's samples there see the neighbour (in front of it, or
# its shadow: in a backlit cell the transmissions multiply, so the overlap is darker than either
# bead). The template, the mean bead learned with the neighbours masked (``stack._patches``),
# does not model that, and the covered samples, all on one side, pull the centre: the Tukey
# weights drop the samples that differ much, not a darkening of a fraction of the contrast over
# a lens-shaped region, which moved centres by up to 2.2 px (backlit render, d = 30 px). Those
# beads are aligned again on the samples no neighbour covers (``neighbour_keep``,
# ``template_align_robust_kept``), but only where the covered samples, as a group, disagree with
# the template (``covered_offset_py``): a neighbour that lies behind a bead, or that looks like the
# surround the template learned, changes nothing there, and those samples still carry the
# bead's outline (leaving them out only loses symmetry: textured photoelastic discs then align
# worse: 0.84 -> 0.91 px, small ones, before commit 78eea9e).


@numba.njit(cache=True, nogil=True)
def neighbour_keep(y: NDArray[np.float64], x: NDArray[np.float64], dy: NDArray[np.int64],
                   dx: NDArray[np.int64], r_self_px: float, ny: NDArray[np.float64],
                   nx: NDArray[np.float64], nr: NDArray[np.float64],
                   margin_px: float) -> NDArray[np.bool_]:
    """``(n, n_samples)``: False where sample ``j`` of bead ``k``, at ``(y[k] + dy[j],
    x[k] + dx[j])`` px, lies closer than ``nr[i] + margin_px`` to a neighbour ``i`` at
    ``(ny[i], nx[i])``; a neighbour closer than ``0.3 r_self_px`` to the bead is the bead
    itself and is left out. The neighbours must be sorted by ``nx`` (those within reach of a
    bead are found by bisection). Readable reference :func:`neighbour_keep_py`."""
    n = y.shape[0]
    n_s = dy.shape[0]
    out = np.ones((n, n_s), np.bool_)
    if nx.shape[0] == 0:
        return out
    s_max = 0.0
    for j in range(n_s):
        s_max = max(s_max, np.sqrt(float(dy[j] * dy[j] + dx[j] * dx[j])))
    # (the offsets as floats once, and the test below as a select: the sample loop vectorises)
    fy = dy.astype(np.float64)
    fx = dx.astype(np.float64)
    reach = s_max + nr.max() + margin_px
    for k in range(n):
        lo = np.searchsorted(nx, x[k] - reach)
        hi = np.searchsorted(nx, x[k] + reach)
        for i in range(lo, hi):
            oy = ny[i] - y[k]
            ox = nx[i] - x[k]
            d2 = oy * oy + ox * ox
            if d2 < (0.3 * r_self_px) ** 2:
                continue
            lim = nr[i] + margin_px
            if d2 >= (s_max + lim) ** 2:  # (no sample within reach)
                continue
            lim2 = lim * lim
            row = out[k]
            for j in range(n_s):
                ey = fy[j] - oy
                ex = fx[j] - ox
                row[j] &= not (ey * ey + ex * ex < lim2)
    return out


def neighbour_keep_py(y: NDArray[np.float64], x: NDArray[np.float64], tab: AlignTable,
                      r_self_px: float, ny: NDArray[np.float64], nx: NDArray[np.float64],
                      nr: NDArray[np.float64], margin_px: float) -> NDArray[np.bool_]:
    """Readable reference of :func:`neighbour_keep` (for the samples of ``tab``; the
    neighbours in any order)."""
    out = np.ones((len(y), tab.dy.size), bool)
    for k in range(len(y)):
        for i in range(len(ny)):
            if np.hypot(ny[i] - y[k], nx[i] - x[k]) < 0.3 * r_self_px:
                continue  # the bead itself
            d = np.hypot(y[k] + tab.dy - ny[i], x[k] + tab.dx - nx[i])
            out[k] &= d >= nr[i] + margin_px
    return out


def covered_offset_py(img: NDArray[np.floating], y: NDArray[np.float64],
                      x: NDArray[np.float64], tab: AlignTable,
                      keep: NDArray[np.bool_]) -> NDArray[np.float64]:
    """How much the samples a neighbour covers disagree with the template, as a group: with
    the gain and offset regressed on the kept samples of bead ``k`` at ``(y[k], x[k])`` px,
    the median residual of its covered samples less that of its kept ones, in robust
    standard deviations (1.4826 median absolute deviations) of the kept ones. NaN where no
    sample is covered, fewer than 12 are kept, or a sample box leaves the frame. Readable
    reference of the ``z`` that :func:`template_align_robust_kept` returns."""
    rows, cols = img.shape
    out = np.full(len(y), np.nan)
    for k in range(len(y)):
        iy, ix = int(np.floor(y[k])), int(np.floor(x[k]))
        r, c = iy + tab.dy, ix + tab.dx
        kp = keep[k]
        if (r.min() < 0 or c.min() < 0 or r.max() + 1 >= rows or c.max() + 1 >= cols
                or kp.sum() < 12 or kp.all()):
            continue
        v = _bilinear_py(img, r, c, y[k] - iy, x[k] - ix)
        a, b = np.polyfit(tab.t[kp], v[kp], 1)
        res = v - a * tab.t - b
        med_k = np.median(res[kp])
        mad_k = np.median(np.abs(res[kp] - med_k))
        out[k] = (np.median(res[~kp]) - med_k) / (1.4826 * mad_k + 1e-12)
    return out


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def template_align_robust_kept(
    img: NDArray[np.float32],
    y: NDArray[np.float64],
    x: NDArray[np.float64],
    dy: NDArray[np.int64],
    dx: NDArray[np.int64],
    t: NDArray[np.float64],
    ty: NDArray[np.float64],
    tx: NDArray[np.float64],
    keep: NDArray[np.bool_],
    steps: int,
    tol_px: float,
    max_step_px: float,
    min_inside: float,
    min_offset: float,
    extrapolate: bool = False,
    scale_tol_px: float = 0.0,
    scale_stride: int = 1,
    float32: bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray[np.float64]]:
    """Tukey-weighted alignment of each bead ``k`` on its samples ``keep[k]`` that lie inside
    the frame, where at least ``min_inside`` of them (and 12) do: the steps of
    :func:`template_align_robust_edge` on a subset of the samples; readable reference
    :func:`align_centres_robust_py` with ``keep``, the same arithmetic up to the order of the
    sums.

    The first step also gives the covered samples' disagreement ``z`` (returned; that of
    :func:`covered_offset_py`, from the same regression and medians; NaN where the first step
    fails, or where no sample is covered or one leaves the frame): where ``min_offset > 0``,
    a bead whose ``|z|`` is not at least ``min_offset`` keeps its start (``ok`` True).
    ``extrapolate``: the stop of :func:`align_centres_robust_py` with ``extrapolate``;
    ``scale_tol_px``, ``scale_stride``: the robust scale as there (estimated again only after a
    step of at least ``scale_tol_px``, from every ``scale_stride``-th sample used; the first
    step's ``z`` from the same residuals); ``float32``: each step's normal equations in single
    precision, on the residuals (:func:`._frame_kernels.tukey_normal_equations32`).
    """
    rows, cols = img.shape
    flat = img.ravel()
    n_s = dy.shape[0]
    y_out = y.copy()
    x_out = x.copy()
    ok = np.ones(y.shape[0], np.bool_)
    z_out = np.full(y.shape[0], np.nan)
    v = np.empty(n_s)
    res = np.empty(n_s)
    dev = np.empty(n_s)
    work = np.empty(n_s)
    tq = np.empty(n_s)
    tq32 = np.empty(n_s, np.float32)
    tyq32 = np.empty(n_s, np.float32)
    txq32 = np.empty(n_s, np.float32)
    res32 = np.empty(n_s, np.float32)
    tyq = np.empty(n_s)
    txq = np.empty(n_s)
    counts = np.empty((4, _MEDIAN_BINS), np.int32)
    q32 = np.empty(n_s, np.int32)
    flags = np.empty(8 * ((n_s + 7) // 8), np.uint8)
    corners = np.empty((4, n_s), np.float32)
    A = np.empty((4, 4))
    rhs = np.empty(4)
    sub = np.empty(n_s)
    for k in range(y.shape[0]):
        cy = y[k]
        cx = x[k]
        good = True
        moved = True
        first = True
        first_med = True
        med = 0.0
        mad = 0.0
        a0 = 0.0
        b0 = 0.0
        at_y = -(1 << 40)  # the pixel whose samples are gathered (none yet)
        at_x = 0
        m = 0
        n = np.inf  # the last step's length
        n_last = np.inf  # the one before
        for _ in range(steps):
            iy = int(np.floor(cy))
            ix = int(np.floor(cx))
            if iy != at_y or ix != at_x:  # a new pixel: the kept samples inside the frame
                at_y = iy
                at_x = ix
                m = 0
                for j in range(n_s):
                    r = iy + dy[j]
                    c = ix + dx[j]
                    if keep[k, j] and r >= 0 and c >= 0 and r + 1 < rows and c + 1 < cols:
                        p = r * cols + c
                        corners[0, m] = flat[p]
                        corners[1, m] = flat[p + 1]
                        corners[2, m] = flat[p + cols]
                        corners[3, m] = flat[p + cols + 1]
                        tq[m] = t[j]
                        tyq[m] = ty[j]
                        txq[m] = tx[j]
                        tq32[m] = t[j]
                        tyq32[m] = ty[j]
                        txq32[m] = tx[j]
                        m += 1
            if (m < n_s and m < min_inside * n_s) or m < 12:
                good = False
                break
            _sample_corners(corners, cy - iy, cx - ix, v[:m])
            if first:  # the gain and offset of a plain regression on the samples
                tm = 0.0
                vm = 0.0
                for q in range(m):
                    tm += tq[q]
                    vm += v[q]
                tm /= m
                vm /= m
                num = 0.0
                den = 0.0
                for q in range(m):
                    num += (tq[q] - tm) * (v[q] - vm)
                    den += (tq[q] - tm) ** 2
                a0 = num / den if den > 0 else 0.0
                b0 = vm - a0 * tm
                first = False
            if not a0 > 0:
                good = False
                break
            for q in range(m):
                res[q] = v[q] - a0 * tq[q] - b0
                res32[q] = np.float32(res[q])
            if n >= scale_tol_px:  # (after a shorter step, the last scale is kept)
                med, mad = _robust_scale(res, m, scale_stride, sub, first_med, med, mad, dev,
                                         work, counts, q32, flags)
            if first_med:
                # the covered samples at the start: their median residual (dev as scratch)
                fy = cy - iy
                fx = cx - ix
                n_c = 0
                for j in range(n_s):
                    r = iy + dy[j]
                    c = ix + dx[j]
                    if r < 0 or c < 0 or r + 1 >= rows or c + 1 >= cols:
                        n_c = 0  # (a box leaving the frame: no test)
                        break
                    if not keep[k, j]:
                        vj = ((1 - fy) * ((1 - fx) * img[r, c] + fx * img[r, c + 1])
                              + fy * ((1 - fx) * img[r + 1, c] + fx * img[r + 1, c + 1]))
                        dev[n_c] = vj - a0 * t[j] - b0
                        n_c += 1
                if n_c > 0:
                    mean, std = _mean_std(dev, n_c)
                    med_c = _median_binned(dev, n_c, mean - std, mean + std, work, counts, q32,
                                           flags)
                    z_out[k] = (med_c - med) / (1.4826 * mad + 1e-12)
                if min_offset > 0.0 and not abs(z_out[k]) >= min_offset:  # (NaN too)
                    moved = False
                    break
            first_med = False
            if float32:  # (the solution is then the change of the gain and offset)
                tukey_normal_equations32(res32[:m], tq32[:m], tyq32[:m], txq32[:m], a0,
                                         1.4826 * mad + 1e-12, A, rhs)
            else:
                _tukey_normal_equations(v[:m], res[:m], tq[:m], tyq[:m], txq[:m], a0,
                                        1.4826 * mad + 1e-12, A, rhs)
            if abs(_solve4(A, rhs)) < 1e-300:
                good = False
                break
            n_last = n
            d0, d1, n = _capped_step(rhs, max_step_px)
            a0 = a0 + rhs[2] if float32 else rhs[2]
            b0 = b0 + rhs[3] if float32 else rhs[3]
            cy += d0
            cx += d1
            if _step_stops(n, n_last, tol_px, extrapolate):
                break
        ok[k] = good
        if good and moved:
            y_out[k] = cy
            x_out[k] = cx
    return y_out, x_out, ok, z_out


@numba.njit(cache=True, nogil=True)
def template_align_robust_edge(
    img: NDArray[np.float32],
    y: NDArray[np.float64],
    x: NDArray[np.float64],
    dy: NDArray[np.int64],
    dx: NDArray[np.int64],
    t: NDArray[np.float64],
    ty: NDArray[np.float64],
    tx: NDArray[np.float64],
    steps: int,
    tol_px: float,
    max_step_px: float,
    min_inside: float,
    extrapolate: bool = False,
    scale_tol_px: float = 0.0,
    scale_stride: int = 1,
    float32: bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """:func:`_frame_kernels.template_align_robust` for beads cut by the frame: each step uses
    the samples whose bilinear stencil lies inside the frame, where at least ``min_inside`` of
    them (and 12) do (:func:`template_align_robust_kept` with every sample kept); readable
    reference :func:`align_centres_robust_py` with ``min_inside`` (and ``extrapolate``,
    ``scale_tol_px``, ``scale_stride``; with ``float32`` to ~1e-5 px)."""
    keep = np.ones((y.shape[0], dy.shape[0]), np.bool_)
    ya, xa, ok, _z = template_align_robust_kept(img, y, x, dy, dx, t, ty, tx, keep, steps,
                                                tol_px, max_step_px, min_inside, 0.0,
                                                extrapolate, scale_tol_px, scale_stride,
                                                float32)
    return ya, xa, ok


#: Least disagreement of a bead's covered samples with its template, as a group, in robust
#: standard deviations of its other residuals (:func:`covered_offset_py`), for them to be left
#: out.
#: Measured (two-frame renders): the beads that overlapping shadows moved have 1.9-12 (backlit),
#: textured discs whose samples a neighbour covers mostly under 1.5 (photoelastic: 138 of 142
#: small ones); 2 leaves the backlit small beads at 0.36 px RMS instead of 0.20 px.
COVERED_MIN_OFFSET = 1.5


def align_covered(img: NDArray[np.floating], y: NDArray[np.float64], x: NDArray[np.float64],
                  tab: AlignTable, r_self_px: float, ny: NDArray[np.float64],
                  nx: NDArray[np.float64], nr: NDArray[np.float64], margin_px: float = 0.0,
                  steps: int = 8, tol_px: float = 0.01, max_step_px: float = 1.0,
                  min_kept: float = 0.5, min_covered: int = 12,
                  min_offset: float = COVERED_MIN_OFFSET, uncovered: bool = True,
                  float32: bool = False) -> tuple[NDArray, NDArray, NDArray[np.bool_]]:
    """:func:`align_centres` (robust), a bead that neighbours cover in part on the samples
    they do not cover (section comment above).

    Parameters
    ----------
    img : ndarray
        The frame.
    y, x : ndarray
        Start centres of the beads, px.
    tab : AlignTable
        Their size's template samples (:func:`align_table`).
    r_self_px : float
        Their radius, px.
    ny, nx, nr : ndarray
        Centres and radii of the beads around them, px (they may include the beads
        themselves: a neighbour closer than ``0.3 r_self_px`` to a bead is that bead).
    margin_px : float
        Samples closer than ``nr + margin_px`` to a neighbour's centre are covered, px.
    steps, tol_px, max_step_px
        As :func:`align_centres`.
    min_kept : float
        A bead with fewer of its samples uncovered than this fraction is aligned on all.
    min_covered : int
        Nor is one with fewer samples covered than this: a sliver (a neighbour that touches
        it, placed a fraction of a pixel too close) pulls little, and the median of fewer
        samples is no test of them (``min_offset``).
    min_offset : float
        The covered samples are left out only where, as a group, they disagree with the
        template by at least this many robust standard deviations (:func:`covered_offset_py`,
        at the start; 0: always).
    uncovered : bool
        Whether the other beads are aligned (on all their samples: :func:`align_centres`,
        the same numbers); False: they keep their start, ``ok`` True.
    float32 : bool
        Each step's normal equations in single precision, on the residuals
        (:func:`._frame_kernels.tukey_normal_equations32`; centres within ~1e-5 px).

    Returns
    -------
    y, x : ndarray
        Aligned centres, px (the start where ``ok`` is False).
    ok : ndarray of bool
        False where the bead's sample box leaves the frame at the start
        (:func:`align_centres_cut` aligns those) or the fit fails.
    """
    y = np.ascontiguousarray(y, np.float64)
    x = np.ascontiguousarray(x, np.float64)
    ny = np.ascontiguousarray(ny, np.float64)
    nx = np.ascontiguousarray(nx, np.float64)
    nr = np.ascontiguousarray(nr, np.float64)
    covered = np.zeros(y.size, bool)
    keep = np.ones((0, tab.dy.size), bool)
    if y.size and ny.size:
        o = np.argsort(nx, kind="stable")
        keep = neighbour_keep(y, x, tab.dy, tab.dx, float(r_self_px), ny[o], nx[o], nr[o],
                              float(margin_px))
        n_kept = row_counts(keep)  # (compiled: numpy's bool sum, 0.1 ms, casts to int64)
        rows, cols = img.shape
        iy, ix = np.floor(y), np.floor(x)
        inside = ((iy - tab.reach >= 0) & (ix - tab.reach >= 0) & (iy + tab.reach < rows)
                  & (ix + tab.reach < cols))
        covered = ((n_kept <= tab.dy.size - min_covered) & (n_kept >= min_kept * tab.dy.size)
                   & inside)
    ya, xa, ok = y.copy(), x.copy(), np.ones(y.size, bool)
    if covered.any():
        c = np.flatnonzero(covered)
        ya[c], xa[c], ok[c], z = template_align_robust_kept(
            np.ascontiguousarray(img, np.float32), y[c], x[c], tab.dy, tab.dx, tab.t, tab.ty,
            tab.tx, np.ascontiguousarray(keep[c]), int(steps), float(tol_px),
            float(max_step_px), float(min_kept), float(min_offset), False, 0.0, 1,
            bool(float32))
        covered[c] = (min_offset <= 0) | (np.abs(z) >= min_offset)  # (others: their start)
    if uncovered:
        rest = ~covered
        ya[rest], xa[rest], ok[rest] = align_centres(img, y[rest], x[rest], tab, steps, tol_px,
                                                     max_step_px, robust=True, float32=float32)
    return ya, xa, ok
