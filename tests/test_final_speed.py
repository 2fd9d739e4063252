"""The final detection's faster paths against their readable references: the robust
alignment's single-precision normal equations (``_align_robust32``) and the options of the
alignment of beads cut by the frame."""

from __future__ import annotations

import numpy as np
from scipy import special

from shearseg.imaging.detect import _align_kernels as AK
from shearseg.imaging.detect import _align_robust32 as R32
from shearseg.imaging.detect import _frame_kernels as F

D_S = 30.0  # bead diameter, px


def beads(rng, shape=(200, 320), n=12, r=D_S / 2, blur_px=0.8):
    """Isolated uniform bright discs of radius ``r`` (edges blurred by ``blur_px``, px) at
    random sub-pixel positions on a grid, with noise: ``(img, ys, xs)`` (as in
    ``test_speed_kernels``)."""
    gy, gx = np.mgrid[0:2, 0:n // 2]
    ys = 55.0 + 90.0 * gy.ravel() + rng.uniform(-0.5, 0.5, n)
    xs = 40.0 + 48.0 * gx.ravel() + rng.uniform(-0.5, 0.5, n)
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    rho = np.min([np.hypot(yy - y, xx - x) for y, x in zip(ys, xs, strict=True)], axis=0)
    u = np.clip((rho - r) / (np.sqrt(2.0) * blur_px), -8.0, 8.0)  # (no underflow)
    img = 0.1 + 0.35 * special.erfc(u)
    img += 0.01 * rng.standard_normal(shape)
    return img.astype(np.float32), ys, xs


def rim_table():
    """The alignment table of a template like ``beads``' discs, 45 x 45 px."""
    yy, xx = np.mgrid[-22:23, -22:23].astype(float)
    template = 0.1 + 0.35 * special.erfc(np.clip((np.hypot(yy, xx) - D_S / 2) / 1.13, -8, 8))
    return AK.align_table(template, D_S / 2)


def robust_args(tab):
    """The table's arrays in the order the compiled robust alignments take them."""
    return (tab.dy, tab.dx, tab.tc, float(tab.stt), tab.t, tab.ty, tab.tx, int(tab.reach))


def _speckled(rng):
    img, ys, xs = beads(rng)
    img[50:58, 30:36] = 0.9  # a speck on the rim of the first bead
    return img, ys, xs


def test_single_precision_normal_equations_match_the_reference_and_double(rng):
    # the sums in float32 on the residuals: numpy's float32 reference to float32 round-off,
    # and the step they give (the change of delta, gain and offset added to the last gain and
    # offset) that of the double-precision sums on the samples to ~1e-6 of its length
    n = 400
    t = rng.uniform(0.1, 0.9, n)
    ty, tx = rng.normal(0, 0.05, n), rng.normal(0, 0.05, n)
    a0, b0 = 0.8, 0.05
    v = 0.83 * t + 0.04 + 0.3 * ty - 0.2 * tx + 0.01 * rng.standard_normal(n)
    v[:30] += 0.3  # outliers the weights drop
    res = v - a0 * t - b0
    scale = 1.4826 * float(np.median(np.abs(res - np.median(res))))
    A, rhs = np.empty((4, 4)), np.empty(4)
    R32.tukey_normal_equations32(res.astype(np.float32), t.astype(np.float32),
                                 ty.astype(np.float32), tx.astype(np.float32), a0, scale, A,
                                 rhs)
    A_py, rhs_py = R32.tukey_normal_equations32_py(res, t, ty, tx, a0, scale)
    np.testing.assert_allclose(A, A_py, rtol=2e-5, atol=1e-6 * np.abs(A_py).max())
    np.testing.assert_allclose(rhs, rhs_py, rtol=2e-5, atol=1e-5 * np.abs(rhs_py).max())
    A64, rhs64 = np.empty((4, 4)), np.empty(4)
    F._tukey_normal_equations(v, res, t, ty, tx, a0, scale, A64, rhs64)
    p64 = np.linalg.solve(A64, rhs64)
    p32 = np.linalg.solve(A, rhs) + np.array([0.0, 0.0, a0, b0])
    assert np.abs(p64[:2]).max() > 0.1  # (a step of tenths of a px: the test has a scale)
    np.testing.assert_allclose(p32, p64, rtol=0, atol=1e-5 * np.abs(p64[:2]).max())


def test_single_precision_alignment_matches_the_reference(rng):
    # the compiled alignment with float32 normal equations against the double-precision
    # readable reference: the same beads aligned (one leaves the frame), centres within
    # 1e-6 px, for the learning's options and the final detection's (the scale kept after a
    # short step, from every other sample, the extrapolated stop); the speck does not pull
    img, ys, xs = _speckled(rng)
    tab = rim_table()
    y0 = np.r_[ys + rng.uniform(-1.0, 1.0, ys.size), 4.0]
    x0 = np.r_[xs + rng.uniform(-1.0, 1.0, xs.size), 150.0]
    for tol, extra, stride in ((0.0, False, 1), (0.015, True, 2), (0.015, True, 1)):
        a = R32.template_align_robust32(img, y0, x0, *robust_args(tab), 8, 0.01, 1.0, tol,
                                        extra, stride)
        c = AK.align_centres_robust_py(img, y0, x0, tab, 8, 0.01, 1.0, scale_tol_px=tol,
                                       extrapolate=extra, scale_stride=stride)
        w = AK.align_centres(img, y0, x0, tab, 8, 0.01, 1.0, robust=True, scale_tol_px=tol,
                             extrapolate=extra, scale_stride=stride, float32=True)
        np.testing.assert_array_equal(a[0], w[0])
        np.testing.assert_array_equal(a[2], c[2])
        np.testing.assert_allclose(a[0], c[0], rtol=0, atol=1e-6)
        np.testing.assert_allclose(a[1], c[1], rtol=0, atol=1e-6)
        assert a[2][:-1].all() and not a[2][-1]
        assert np.hypot(a[0][:-1] - ys, a[1][:-1] - xs).max() < 0.05


def test_cut_and_covered_alignment_in_single_precision_match_double(rng):
    # beads cut by the frame (the final detection's options) and beads a neighbour covers in
    # part, with float32 normal equations: within 1e-6 px of the double-precision kernels
    img, ys, xs = _speckled(rng)
    tab = rim_table()
    y0 = np.r_[8.3, 60.2, 6.0, -12.0, ys] + rng.uniform(-0.5, 0.5, 4 + ys.size)
    x0 = np.r_[100.4, 7.7, 9.1, 60.0, xs] + rng.uniform(-0.5, 0.5, 4 + xs.size)
    a = AK.align_centres_cut(img, y0, x0, tab, 8, 0.01, 1.0, 0.6, True, 0.015, 2, True)
    c = AK.align_centres_robust_py(img, y0, x0, tab, 8, 0.01, 1.0, min_inside=0.6,
                                   extrapolate=True, scale_tol_px=0.015, scale_stride=2)
    np.testing.assert_array_equal(a[2], c[2])
    np.testing.assert_allclose(a[0], c[0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(a[1], c[1], rtol=0, atol=1e-6)
    # a neighbour (radius 10 px) over each bead's rim: aligned on the samples it leaves
    ny, nx = ys + 18.0, xs + 3.0
    d64 = AK.align_covered(img, ys + 0.4, xs - 0.3, tab, 8.0, ny, nx, np.full(ny.size, 10.0),
                           min_offset=0.0)
    d32 = AK.align_covered(img, ys + 0.4, xs - 0.3, tab, 8.0, ny, nx, np.full(ny.size, 10.0),
                           min_offset=0.0, float32=True)
    np.testing.assert_array_equal(d64[2], d32[2])
    assert d64[2].all()
    np.testing.assert_allclose(d32[0], d64[0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(d32[1], d64[1], rtol=0, atol=1e-6)
    assert 0 < np.abs(d32[0] - d64[0]).max()  # (the single-precision sums ran)


def test_robust_alignment_of_cut_beads_with_the_scale_kept_matches_the_reference(rng):
    # the final detection's beads cut by the frame: the robust scale estimated again only
    # after a step of at least scale_tol_px (np.inf: once, at the start) and from every
    # scale_stride-th sample used, against the readable reference; it takes effect (other
    # centres than a scale from every sample on every step) and the centres stay within a
    # few hundredths of a pixel of those and of the truth, a speck over one bead's rim included
    img, ys, xs = _speckled(rng)
    tab = rim_table()
    y0 = np.r_[8.3, 60.2, 6.0, -12.0, ys] + rng.uniform(-0.5, 0.5, 4 + ys.size)
    x0 = np.r_[100.4, 7.7, 9.1, 60.0, xs] + rng.uniform(-0.5, 0.5, 4 + xs.size)
    args = (tab.dy, tab.dx, tab.t, tab.ty, tab.tx)
    every = AK.template_align_robust_edge(img, y0, x0, *args, 8, 0.01, 1.0, 0.6, True)
    for scale_tol_px, stride in ((0.015, 1), (0.015, 2), (np.inf, 2), (np.inf, 3)):
        a = AK.template_align_robust_edge(img, y0, x0, *args, 8, 0.01, 1.0, 0.6, True,
                                          scale_tol_px, stride)
        c = AK.align_centres_robust_py(img, y0, x0, tab, 8, 0.01, 1.0, min_inside=0.6,
                                       extrapolate=True, scale_tol_px=scale_tol_px,
                                       scale_stride=stride)
        w = AK.align_centres_cut(img, y0, x0, tab, 8, 0.01, 1.0, 0.6, True, scale_tol_px,
                                 stride)
        for ref in (c, w):
            np.testing.assert_array_equal(a[2], ref[2])
            np.testing.assert_allclose(a[0], ref[0], rtol=0, atol=1e-9)
            np.testing.assert_allclose(a[1], ref[1], rtol=0, atol=1e-9)
        assert not a[2][3] and a[2][4:].all()
        shift = np.hypot(a[0] - every[0], a[1] - every[1])[a[2]]
        assert 1e-9 < shift.max() < 0.03
    # the beads inside the frame (started up to 0.5 px off) land on the truth
    assert np.hypot(a[0][4:] - ys, a[1][4:] - xs).max() < 0.05
