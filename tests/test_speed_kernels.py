"""The detector's faster kernels against their readable references: local maxima of strided
responses, correlations over row runs of a disc, the Newton steps to convergence in one call, the
alignment to a template, the block mean (``shearseg.imaging.detect._kernels``,
``_frame_kernels``)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special

from shearseg.imaging.detect import _align_kernels as AK
from shearseg.imaging.detect import _frame_kernels as F
from shearseg.imaging.detect import _kernels as K

D_S = 30.0


def beads(rng, shape=(200, 320), n=12, r=D_S / 2, blur_px=0.8):
    """Isolated uniform bright discs of radius ``r`` (edges blurred by ``blur_px``, px) at
    random sub-pixel positions on a grid, with noise: ``(img, ys, xs)``."""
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
    """The alignment table of a bead template like ``beads``' discs (radius ``D_S / 2``, an
    erfc rim), 45 x 45 px."""
    yy, xx = np.mgrid[-22:23, -22:23].astype(float)
    template = 0.1 + 0.35 * special.erfc(np.clip((np.hypot(yy, xx) - D_S / 2) / 1.13, -8, 8))
    return AK.align_table(template, D_S / 2)


def robust_args(tab):
    """The table's arrays in the order the compiled robust alignment
    (``_frame_kernels.template_align_robust``) takes them after the starts."""
    return (tab.dy, tab.dx, tab.tc, float(tab.stt), tab.t, tab.ty, tab.tx, int(tab.reach))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_local_maxima_of_a_strided_response_match_the_reference(rng, dtype):
    # the detector's responses are cropped from padded transforms: not contiguous; plateaus
    # (small integers) test the strict / non-strict comparisons
    big = rng.integers(0, 5, (70, 111)).astype(dtype)
    for resp in (big[:60, :100], big, np.asfortranarray(big)):
        for threshold, border in ((1.5, 1), (-1.0, 3), (4.0, 2)):
            a = K.local_maxima(resp, threshold, border)
            b = K.local_maxima_py(resp, threshold, border)
            np.testing.assert_array_equal(a[0], b[0])
            np.testing.assert_array_equal(a[1], b[1])
    assert K.local_maxima(big[:2, :2], 0.0, 1)[0].size == 0  # no interior pixel
    noise = rng.random((150, 203)).astype(dtype)  # ~2600 maxima: the output grows past 1024
    a = K.local_maxima(noise, 0.1, 1)
    b = K.local_maxima_py(noise, 0.1, 1)
    assert a[0].size > 2048
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_local_maxima_at_a_threshold_that_the_dtype_cannot_hold(dtype):
    # a peak just above or at a threshold of no exact float32: the compiled kernel compares
    # against the threshold rounded down to the dtype, the reference in float64
    for threshold in (0.2, -0.1, 0.30000001, 1.0 / 3.0):
        for peak in (np.nextafter(dtype(threshold), dtype(-1.0)), dtype(threshold),
                     np.nextafter(dtype(threshold), dtype(2.0))):
            resp = np.full((7, 9), -5.0, dtype)
            resp[3, 4] = peak
            resp[2, 6] = peak  # a plateau of two: the strict / non-strict rule keeps one
            resp[2, 7] = peak
            a = K.local_maxima(resp, threshold, 1)
            b = K.local_maxima_py(resp, threshold, 1)
            np.testing.assert_array_equal(a[0], b[0])
            np.testing.assert_array_equal(a[1], b[1])
            assert a[0].size == (2 if float(peak) > threshold else 0)


def test_patch_ncc_over_row_runs_of_a_disc_matches_the_reference(rng):
    # a full disc (one run per row) and the same taps shuffled (one run per tap)
    img, ys, xs = beads(rng)
    yy, xx = np.mgrid[-18:19, -18:19]
    inside = np.hypot(yy, xx) <= 17.5
    dy, dx = yy[inside].astype(np.int64), xx[inside].astype(np.int64)
    kv = np.cos(0.2 * np.hypot(dy, dx))
    rows = np.r_[np.round(ys), rng.integers(0, 200, 20)].astype(np.int64)  # edges too
    cols = np.r_[np.round(xs), rng.integers(0, 320, 20)].astype(np.int64)
    perm = rng.permutation(dy.size)
    for o in (np.arange(dy.size), perm):
        a = K.patch_ncc(img, rows, cols, dy[o], dx[o], kv[o])
        b = K.patch_ncc_py(img, rows, cols, dy[o], dx[o], kv[o])
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
    assert np.all(a[:ys.size] > 0.5)  # the beads correlate with a bright disc
    # cut by the frame: at the corners, beyond them (no pixel visible), on a flat part
    flat = img.copy()
    flat[:40, :40] = 0.3
    rows = np.array([0, 0, 199, 199, -17, 5, 230, 10], np.int64)
    cols = np.array([0, 319, 0, 319, -17, 5, 10, 340], np.int64)
    for o in (np.arange(dy.size), perm):
        a = K.patch_ncc(flat, rows, cols, dy[o], dx[o], kv[o])
        b = K.patch_ncc_py(flat, rows, cols, dy[o], dx[o], kv[o])
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
        assert a[4] == a[5] == a[6] == a[7] == 0.0  # none visible, flat, none, none


def test_newton_steps_to_convergence_in_one_call_match_the_stepwise_reference(rng):
    img, ys, xs = beads(rng)
    table = K.compact_weight_table(*K.ring_weight_table(D_S / 2, 0.58, 0.1), img.shape[1])
    y0 = np.r_[ys + rng.uniform(-1.0, 1.0, ys.size), 2.0]  # and one cut by the frame edge
    x0 = np.r_[xs + rng.uniform(-1.0, 1.0, xs.size), 100.0]
    for steps, tol in ((1, 0.02), (4, 0.02), (8, 0.0)):
        a = K.refine_table_steps(img, y0, x0, *table, 0.1, 0.5, steps, tol)
        b = K.refine_table_steps_py(img, y0, x0, *table, 0.1, 0.5, steps, tol)
        np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-9)
    # converged on the true centres from up to 1.4 px off: within 0.1 px (the steps start from
    # the tabulated shifts, 0.1 px apart)
    assert np.hypot(a[0][:-1] - ys, a[1][:-1] - xs).max() < 0.1


def _template_samples(r_px=D_S / 2, h=22, n_max=300):
    """Sample pixels of a smooth bright disc template: the arguments of template_align."""
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1].astype(float)
    t = 1.0 / (1.0 + np.exp((np.hypot(yy, xx) - r_px) / 0.8))
    gyy, gxx = np.gradient(t)
    sel = np.flatnonzero((np.hypot(yy, xx) <= r_px + 2).ravel())
    sel = sel[np.argsort(-(gyy.ravel()[sel] ** 2 + gxx.ravel()[sel] ** 2))[:n_max]]
    tc = t.ravel()[sel] - t.ravel()[sel].mean()
    stt = float(tc @ tc)
    gy = gyy.ravel()[sel] - gyy.ravel()[sel].mean()
    gx = gxx.ravel()[sel] - gxx.ravel()[sel].mean()
    gy, gx = gy - tc * (gy @ tc) / stt, gx - tc * (gx @ tc) / stt
    minv = np.linalg.inv(np.array([[gy @ gy, gy @ gx], [gx @ gy, gx @ gx]]))
    dy = yy.ravel()[sel].astype(np.int64)
    dx = xx.ravel()[sel].astype(np.int64)
    reach = int(max(np.abs(dy).max(), np.abs(dx).max())) + 2
    return dy, dx, tc, gy, gx, minv, stt, reach


def test_template_alignment_matches_the_reference_and_finds_the_centres(rng):
    img, ys, xs = beads(rng)
    sam = _template_samples()
    y0 = np.r_[ys + rng.uniform(-1.5, 1.5, ys.size), 5.0]  # the last leaves the frame
    x0 = np.r_[xs + rng.uniform(-1.5, 1.5, xs.size), 160.0]
    neg = np.negative(img)
    for im, steps, tol in ((img, 6, 0.01), (img, 2, 0.01), (img, 10, 0.0), (neg, 6, 0.01)):
        a = F.template_align(im, y0, x0, *sam, steps, tol, 1.0)
        b = F.template_align_py(im, y0, x0, *sam, steps, tol, 1.0)
        np.testing.assert_array_equal(a[2], b[2])
        np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-9)
        if im is img and steps == 6:
            ok = a[2]
            assert ok[:-1].all() and not ok[-1] and a[0][-1] == 5.0
            # a symmetric template on symmetric beads: the centre within 0.05 px
            assert np.hypot(a[0][:-1] - ys, a[1][:-1] - xs).max() < 0.05
    assert not F.template_align(neg, y0, x0, *sam, 6, 0.01, 1.0)[2].any()  # gain < 0


@pytest.mark.parametrize("b, shape", [(2, (40, 61)), (3, (31, 30)), (1, (5, 7))])
def test_bin_mean_is_the_block_mean(rng, b, shape):
    rows, cols = shape[0] // b, shape[1] // b
    for dtype in (np.float32, np.float64):
        img = rng.random(shape).astype(dtype)
        ref = img[:rows * b, :cols * b].reshape(rows, b, cols, b).astype(float).mean(axis=(1, 3))
        out = F.bin_mean(img, b, rows, cols)
        assert out.dtype == np.float32 and out.shape == (rows, cols)
        np.testing.assert_allclose(out, ref, rtol=1e-6, atol=1e-7)
        # bit for bit the float32 sums of the reference, for either input type
        np.testing.assert_array_equal(out, F.bin_mean_py(img, b, rows, cols))
        np.testing.assert_array_equal(F.bin_mean(img[:, ::-1], b, rows, cols),
                                      F.bin_mean_py(img[:, ::-1], b, rows, cols))
        # written into the left part of a wider buffer (the detector's padded transform
        # input), the rest untouched
        wide = np.full((rows, cols + 9), -7.0, np.float32)
        F.bin_mean_into(img, b, wide[:, :cols])
        np.testing.assert_array_equal(wide[:, :cols], F.bin_mean_py(img, b, rows, cols))
        assert (wide[:, cols:] == -7.0).all()


def test_peak_subpixel_matches_the_reference_and_is_exact_on_a_gaussian(rng):
    resp = rng.normal(0.2, 0.5, (50, 70)).astype(np.float32)  # many samples <= 0: parabolas
    iy = np.r_[rng.integers(0, 50, 200), 0, 49, 10].astype(np.int64)  # border peaks move in
    ix = np.r_[rng.integers(0, 70, 200), 0, 69, 0].astype(np.int64)
    a = F.peak_subpixel(resp, iy, ix)
    b = F.peak_subpixel_py(resp, iy, ix)
    np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-12)
    assert np.all(np.abs(a[0] - np.clip(iy, 1, 48)) <= 1.0)
    # a sampled Gaussian peak: the log-parabola through three samples is exact
    yy, xx = np.mgrid[0:30, 0:40]
    g = np.exp(-((yy - 12.3) ** 2 + (xx - 20.8) ** 2) / (2 * 2.5**2))
    y, x = F.peak_subpixel(g.astype(np.float64), np.array([12]), np.array([21]))
    assert abs(y[0] - 12.3) < 1e-9 and abs(x[0] - 20.8) < 1e-9


@pytest.mark.parametrize(("b", "shape"), [(2, (100, 140)), (2, (99, 139)), (3, (150, 212))])
def test_grid_peaks_are_the_numpy_steps_bit_for_bit(rng, b, shape):
    from shearseg.imaging.detect._common import _grid_peaks_px, _grid_peaks_px_py

    resp = rng.normal(0.2, 0.5, (50, 70)).astype(np.float32)
    iy = np.r_[rng.integers(0, 50, 300), 0, 49, 49].astype(np.int64)  # the last row and
    ix = np.r_[rng.integers(0, 70, 300), 0, 69, 0].astype(np.int64)  # column clip (99 x 139)
    yy, xx = np.mgrid[0:50, 0:70]
    ramp = (1.0 + 3.0 * yy + 2.0 * xx).astype(np.float32)  # the offsets clip to +1 px: the
    # peaks on the last row and column land on the frame's last pixel, or past it
    for r in (resp, np.pad(resp, ((0, 3), (0, 9)))[:50, :70], ramp):  # (strided, as cropped)
        got = _grid_peaks_px(r, iy, ix, b, shape)
        ref = _grid_peaks_px_py(r, iy, ix, b, shape)
        for g, e in zip(got, ref, strict=True):
            assert g.dtype == e.dtype
            np.testing.assert_array_equal(g, e)
    assert got[2].max() <= shape[0] - 1 and got[3].max() <= shape[1] - 1


def test_median_binned_is_numpys_median_for_any_window(rng):
    work = np.empty(600)
    counts = np.empty((4, F._MEDIAN_BINS), np.int32)
    q = np.empty(600, np.int32)
    flags = np.full(608, 7, np.uint8)  # scratch: stale flags past n must not count
    for trial in range(400):
        n = int(rng.integers(1, 600))
        a = [rng.normal(size=n), rng.integers(0, 4, n).astype(float),  # ties
             np.r_[rng.normal(size=n), 1e9, -1e9][:n],  # outliers: the core in a few bins
             np.full(n, 0.25), rng.standard_cauchy(n)][trial % 5]
        before = a.copy()
        med = np.median(a)
        mean, std = F._mean_std(a, n)
        assert mean - std - 1e-9 <= med <= mean + std + 1e-9  # the first step's window
        # windows: the first step's, right, too narrow, off to one side, empty, inverted, wide
        for lo, hi in ((mean - std, mean + std), (med - 0.1, med + 0.1), (med, med),
                       (med + 1.0, med + 2.0), (med - 3.0, med - 0.5), (1.0, -1.0),
                       (-1e300, 1e300), (med, np.nextafter(med, np.inf))):
            assert F._median_binned(a, n, lo, hi, work, counts, q, flags) == med
        np.testing.assert_array_equal(a, before)


def test_rank_pick_is_the_sorted_order(rng):
    for m in range(1, 50):
        w = rng.integers(0, 5, m).astype(float) if m % 2 else rng.normal(size=m)
        s = np.sort(w)
        for r in range(m):
            lower, upper = F._rank_pick(w.copy(), m, r)
            assert upper == s[r] and lower == s[max(r - 1, 0)]


def test_robust_template_alignment_matches_the_references(rng):
    # the Tukey-weighted steps of _align_kernels' readable reference on beads, one of them
    # with a blob over its rim, one leaving the frame
    img, ys, xs = beads(rng)
    img[50:58, 30:36] = 0.9  # a speck on the rim of the first bead
    tab = rim_table()
    y0 = np.r_[ys + rng.uniform(-1.0, 1.0, ys.size), 4.0]
    x0 = np.r_[xs + rng.uniform(-1.0, 1.0, xs.size), 150.0]
    args = robust_args(tab)
    for steps, tol in ((8, 0.01), (3, 0.01), (12, 0.0)):
        a = F.template_align_robust(img, y0, x0, *args, steps, tol, 1.0)
        c = AK.align_centres_robust_py(img, y0, x0, tab, steps, tol, 1.0)
        for ref in (c,):
            np.testing.assert_array_equal(a[2], ref[2])
            np.testing.assert_allclose(a[0], ref[0], rtol=0, atol=1e-9)
            np.testing.assert_allclose(a[1], ref[1], rtol=0, atol=1e-9)
    assert a[2][:-1].all() and not a[2][-1]
    assert np.hypot(a[0][:-1] - ys, a[1][:-1] - xs).max() < 0.05  # the speck does not pull


def test_robust_alignment_with_the_scale_kept_matches_the_reference(rng):
    # the scale kept after a short step (the final detection's alignment), against the
    # readable reference; and it takes effect: kept from the first step on (an infinite
    # tolerance), the start's scale gives other centres than one estimated on every step
    img, ys, xs = beads(rng)
    img[50:58, 30:36] = 0.9
    tab = rim_table()
    y0 = ys + rng.uniform(-1.0, 1.0, ys.size)
    x0 = xs + rng.uniform(-1.0, 1.0, xs.size)
    args = robust_args(tab)
    every = F.template_align_robust(img, y0, x0, *args, 8, 0.01, 1.0)
    for scale_tol_px in (0.03, 0.3, np.inf):
        a = F.template_align_robust(img, y0, x0, *args, 8, 0.01, 1.0, scale_tol_px)
        c = AK.align_centres_robust_py(img, y0, x0, tab, 8, 0.01, 1.0,
                                       scale_tol_px=scale_tol_px)
        w = AK.align_centres(img, y0, x0, tab, 8, 0.01, 1.0, robust=True,
                             scale_tol_px=scale_tol_px)
        for ref in (c, w):
            np.testing.assert_array_equal(a[2], ref[2])
            np.testing.assert_allclose(a[0], ref[0], rtol=0, atol=1e-9)
            np.testing.assert_allclose(a[1], ref[1], rtol=0, atol=1e-9)
        if scale_tol_px == np.inf:
            assert np.abs(a[0] - every[0]).max() + np.abs(a[1] - every[1]).max() > 1e-6
        else:
            assert np.hypot(a[0] - ys, a[1] - xs).max() < 0.05  # the speck does not pull


def test_robust_alignment_extrapolated_stop_matches_the_reference(rng):
    # the final detection's stop after a step whose successor, extrapolated at the ratio of
    # the last two steps, would be shorter than the tolerance: kernel and readable reference
    # agree, the stop takes effect (other centres than the plain stop), and the centres stay
    # within a few hundredths of a pixel of the plain stop's and of the truth
    img, ys, xs = beads(rng)
    tab = rim_table()
    y0 = ys + rng.uniform(-1.0, 1.0, ys.size)
    x0 = xs + rng.uniform(-1.0, 1.0, xs.size)
    args = robust_args(tab)
    plain = F.template_align_robust(img, y0, x0, *args, 8, 0.01, 1.0, 0.015)
    a = F.template_align_robust(img, y0, x0, *args, 8, 0.01, 1.0, 0.015, True)
    c = AK.align_centres_robust_py(img, y0, x0, tab, 8, 0.01, 1.0, scale_tol_px=0.015,
                                   extrapolate=True)
    w = AK.align_centres(img, y0, x0, tab, 8, 0.01, 1.0, robust=True, scale_tol_px=0.015,
                         extrapolate=True)
    for ref in (c, w):
        np.testing.assert_array_equal(a[2], ref[2])
        np.testing.assert_allclose(a[0], ref[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(a[1], ref[1], rtol=0, atol=1e-9)
    assert a[2].all()
    shift = np.hypot(a[0] - plain[0], a[1] - plain[1])
    assert shift.max() > 1e-6  # it stops earlier somewhere
    assert shift.max() < 0.03
    assert np.hypot(a[0] - ys, a[1] - xs).max() < 0.05


def test_plain_template_alignment_matches_the_align_kernels_reference(rng):
    img, ys, xs = beads(rng)
    tab = rim_table()
    y0 = ys + rng.uniform(-1.0, 1.0, ys.size)
    x0 = xs + rng.uniform(-1.0, 1.0, xs.size)
    a = F.template_align(img, y0, x0, tab.dy, tab.dx, tab.tc, tab.gy, tab.gx, tab.minv,
                         float(tab.stt), int(tab.reach), 6, 0.01, 1.0)
    b = AK.align_centres_py(img, y0, x0, tab, 6, 0.01, 1.0)
    np.testing.assert_array_equal(a[2], b[2])
    np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-9)


def test_robust_alignment_of_beads_cut_by_the_frame_matches_the_references(rng):
    img, ys, xs = beads(rng)
    tab = rim_table()
    # beads moved to the frame's edges: cut by the top, the left, a corner; one mostly outside
    y0 = np.r_[8.3, 60.2, 6.0, -12.0, ys[:3]] + rng.uniform(-0.5, 0.5, 7)
    x0 = np.r_[100.4, 7.7, 9.1, 60.0, xs[:3]] + rng.uniform(-0.5, 0.5, 7)
    args = (tab.dy, tab.dx, tab.t, tab.ty, tab.tx)
    for steps, min_inside, extra in ((8, 0.6, False), (3, 0.6, False), (8, 0.9, False),
                                     (8, 0.6, True)):
        a = AK.template_align_robust_edge(img, y0, x0, *args, steps, 0.01, 1.0, min_inside,
                                          extra)
        c = AK.align_centres_robust_py(img, y0, x0, tab, steps, 0.01, 1.0,
                                       min_inside=min_inside, extrapolate=extra)
        w = AK.align_centres_cut(img, y0, x0, tab, steps, 0.01, 1.0, min_inside, extra)
        for ref in (c, w):
            np.testing.assert_array_equal(a[2], ref[2])
            np.testing.assert_allclose(a[0], ref[0], rtol=0, atol=1e-9)
            np.testing.assert_allclose(a[1], ref[1], rtol=0, atol=1e-9)
    a = AK.template_align_robust_edge(img, y0, x0, *args, 8, 0.01, 1.0, 0.6)
    assert not a[2][3] and a[2][4:].all()  # mostly outside: not aligned; inside ones are
    # the extrapolated stop takes effect, within a few hundredths of a pixel (on these beads
    # and on the others started up to 1 px off)
    y1 = np.r_[y0, ys + rng.uniform(-1.0, 1.0, ys.size)]
    x1 = np.r_[x0, xs + rng.uniform(-1.0, 1.0, xs.size)]
    a = AK.template_align_robust_edge(img, y1, x1, *args, 8, 0.01, 1.0, 0.6)
    e = AK.template_align_robust_edge(img, y1, x1, *args, 8, 0.01, 1.0, 0.6, True)
    c = AK.align_centres_robust_py(img, y1, x1, tab, 8, 0.01, 1.0, min_inside=0.6,
                                   extrapolate=True)
    np.testing.assert_array_equal(a[2], e[2])
    np.testing.assert_array_equal(e[2], c[2])
    np.testing.assert_allclose(e[0], c[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(e[1], c[1], rtol=0, atol=1e-9)
    shift = np.hypot(a[0] - e[0], a[1] - e[1])[a[2]]
    assert 1e-6 < shift.max() < 0.03


def test_neighbours_within_match_the_reference_and_ckdtree(rng):
    # the size competition's neighbour search: cKDTree's answer (distances in increasing
    # order, inf and n where fewer are close enough), on scattered points and on integer
    # grids (exact ties, points exactly at the bound: not within it)
    from scipy.spatial import cKDTree

    for trial in range(60):
        n, nq = int(rng.integers(2, 200)), int(rng.integers(1, 80))
        if trial % 2:
            px, py = rng.uniform(0, 1280, n), rng.uniform(0, 400, n)
            qx, qy = rng.uniform(-50, 1330, nq), rng.uniform(-50, 450, nq)
            r = float(rng.uniform(1.0, 100.0))
        else:
            px, py = rng.integers(0, 30, n).astype(float), rng.integers(0, 20, n).astype(float)
            qx, qy = rng.integers(0, 30, nq).astype(float), rng.integers(0, 20, nq).astype(float)
            r = float(rng.integers(1, 6))
        k = min(8, n)
        d, i = K.neighbours_within(qx, qy, px, py, k, r)
        d_ref, i_ref = K.neighbours_within_py(qx, qy, px, py, k, r)
        np.testing.assert_array_equal(d, d_ref)
        np.testing.assert_array_equal(i, i_ref)
        d_kd, i_kd = cKDTree(np.c_[px, py]).query(np.c_[qx, qy], k=k, distance_upper_bound=r)
        np.testing.assert_array_equal(d, d_kd)
        if trial % 2:  # (no ties: the same points)
            np.testing.assert_array_equal(i, i_kd)
    # one neighbour, no bound; no points close enough; a bound of 0
    px, py = np.array([0.0, 3.0, 50.0]), np.array([0.0, 4.0, 0.0])
    d, i = K.neighbours_within(np.array([0.0]), np.array([0.1]), px, py, 1, np.inf)
    assert d[0, 0] == 0.1 and i[0, 0] == 0
    d, i = K.neighbours_within(np.array([0.0]), np.array([0.0]), px, py, 2, 5.0)
    assert d[0].tolist() == [0.0, np.inf] and i[0].tolist() == [0, 3]  # 5.0 is not within 5
    d, i = K.neighbours_within(px, py, px, py, 2, 0.0)
    assert np.isinf(d).all() and (i == 3).all()


def test_robust_alignment_scale_from_every_other_sample_matches_the_reference(rng):
    # the final detection's robust scale from the residuals of every scale_stride-th sample:
    # kernel and readable reference agree, the stride takes effect (other centres than with
    # every sample), and the centres stay within a few hundredths of a pixel of those and of
    # the truth, a speck over one bead's rim included
    img, ys, xs = beads(rng)
    img[50:58, 30:36] = 0.9
    tab = rim_table()
    y0 = ys + rng.uniform(-1.0, 1.0, ys.size)
    x0 = xs + rng.uniform(-1.0, 1.0, xs.size)
    args = robust_args(tab)
    every = F.template_align_robust(img, y0, x0, *args, 8, 0.01, 1.0, 0.015, True)
    assert np.array_equal(every[0], F.template_align_robust(img, y0, x0, *args, 8, 0.01, 1.0,
                                                            0.015, True, 1)[0])
    for stride in (2, 4):
        a = F.template_align_robust(img, y0, x0, *args, 8, 0.01, 1.0, 0.015, True, stride)
        c = AK.align_centres_robust_py(img, y0, x0, tab, 8, 0.01, 1.0, scale_tol_px=0.015,
                                       extrapolate=True, scale_stride=stride)
        w = AK.align_centres(img, y0, x0, tab, 8, 0.01, 1.0, robust=True, scale_tol_px=0.015,
                             extrapolate=True, scale_stride=stride)
        for ref in (c, w):
            np.testing.assert_array_equal(a[2], ref[2])
            np.testing.assert_allclose(a[0], ref[0], rtol=0, atol=1e-9)
            np.testing.assert_allclose(a[1], ref[1], rtol=0, atol=1e-9)
        assert a[2].all()
        shift = np.hypot(a[0] - every[0], a[1] - every[1])
        assert 1e-9 < shift.max() < 0.03
        assert np.hypot(a[0] - ys, a[1] - xs).max() < 0.05


# --- the final detection's single-precision alignment and its options for cut beads --------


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
    F.tukey_normal_equations32(res.astype(np.float32), t.astype(np.float32),
                                 ty.astype(np.float32), tx.astype(np.float32), a0, scale, A,
                                 rhs)
    A_py, rhs_py = F.tukey_normal_equations32_py(res, t, ty, tx, a0, scale)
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
        a = F.template_align_robust(img, y0, x0, *robust_args(tab), 8, 0.01, 1.0, tol, extra,
                                    stride, True)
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
