"""Detection: compiled kernels vs references, exact discs, lighting bias, screening, dense
synthetic packings, batches with bad frames, streaming to files, the ``detect`` command."""

from __future__ import annotations

import pickle

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import cKDTree

from shearseg import InputError
from shearseg.cli import main
from shearseg.imaging.detect import (
    Detector,
    detect_frames,
    detect_to_file,
    evaluate_detection,
    parse_frames,
    ring_kernel,
)
from shearseg.imaging.detect import _kernels as K
from shearseg.imaging.io import FrameReadError
from shearseg.imaging.synth import SyntheticExperiment, render_frame

D_S, D_L = 30.0, 60.0


def disc_image(shape, xs, ys, rs, ss=8, lo=0.05, hi=0.8):
    """Sharp uniform discs, each pixel averaged over ss x ss sub-samples (exact coverage)."""
    img = np.zeros(shape)
    sub = (np.arange(ss) + 0.5) / ss - 0.5
    for x, y, r in zip(xs, ys, rs, strict=True):
        i0, i1 = int(y - r - 2), int(y + r + 3)
        j0, j1 = int(x - r - 2), int(x + r + 3)
        yy = (np.arange(i0, i1)[:, None] + sub[None, :]).ravel()
        xx = (np.arange(j0, j1)[:, None] + sub[None, :]).ravel()
        inside = np.hypot(yy[:, None] - y, xx[None, :] - x) <= r
        cov = inside.reshape(i1 - i0, ss, j1 - j0, ss).mean(axis=(1, 3))
        img[i0:i1, j0:j1] = np.maximum(img[i0:i1, j0:j1], cov)
    return (lo + (hi - lo) * img).astype(np.float32)


def isolated_grid(rng, shape=(240, 600)):
    """Ten isolated beads (alternating sizes) at random sub-pixel positions on a grid."""
    gx, gy = np.meshgrid(np.arange(5) * 110 + 60, np.arange(2) * 110 + 60)
    xs = gx.ravel() + rng.uniform(-0.5, 0.5, gx.size)
    ys = gy.ravel() + rng.uniform(-0.5, 0.5, gx.size)
    rs = np.where(np.arange(xs.size) % 2, D_L / 2, D_S / 2)
    return xs, ys, rs, shape


def nearest_errors(features, xs, ys):
    d, j = cKDTree(features[["x_px", "y_px"]].to_numpy()).query(np.c_[xs, ys])
    ex = features["x_px"].to_numpy()[j] - xs
    ey = features["y_px"].to_numpy()[j] - ys
    return d, ex, ey, features["size"].to_numpy()[j]


# --- compiled kernels against their readable references -----------------------------------------


def test_local_maxima_matches_reference_with_plateaus(rng):
    for _ in range(20):
        resp = rng.integers(0, 5, size=(37, 53)).astype(np.float32)  # many ties
        a = K.local_maxima(resp, 1.5, 2)
        b = K.local_maxima_py(resp, 1.5, 2)
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    flat = np.zeros((9, 9), np.float32)
    flat[3:6, 3:6] = 1.0  # a flat top yields exactly one maximum
    assert len(K.local_maxima(flat, 0.5, 1)[0]) == 1


def test_greedy_nms_matches_reference(rng):
    for _ in range(20):
        n = int(rng.integers(0, 200))
        y, x = rng.uniform(0, 100, n), rng.uniform(0, 300, n)
        v = rng.normal(size=n)
        keep = K.greedy_nms(y, x, v, 7.0)
        np.testing.assert_array_equal(keep, K.greedy_nms_py(y, x, v, 7.0))
        ky, kx = y[keep], x[keep]
        if keep.sum() > 1:  # invariant: kept points are at least min_dist apart
            d = np.hypot(ky[:, None] - ky, kx[:, None] - kx) + 1e9 * np.eye(len(ky))
            assert d.min() >= 7.0


def test_patch_ncc_matches_reference_including_frame_edges(rng):
    img = rng.random((60, 80)).astype(np.float32)
    k = ring_kernel(20.0, 0.7)
    nz = np.nonzero(k)
    h = k.shape[0] // 2
    dy, dx = (nz[0] - h).astype(np.int64), (nz[1] - h).astype(np.int64)
    kv = k[nz].astype(float)
    rows = rng.integers(0, 60, 50).astype(np.int64)  # many kernels cut by the frame edge
    cols = rng.integers(0, 80, 50).astype(np.int64)
    np.testing.assert_allclose(K.patch_ncc(img, rows, cols, dy, dx, kv),
                               K.patch_ncc_py(img, rows, cols, dy, dx, kv), rtol=1e-9,
                               atol=1e-12)


def test_patch_ncc_interior_fast_path_matches_reference(rng):
    # the one-pass path for kernels wholly inside the frame (nearly every candidate), on a
    # dense bead image, a non-contiguous view, a flat patch and a near-flat one
    xs, ys, rs, shape = isolated_grid(rng)
    img = render_frame(xs, ys, rs, shape, noise=0.02, rng=rng)
    img[150:230, 20:100] = 0.5  # a flat region: correlation 0, as in the reference
    img[150:230, 480:560] = 0.5 + 1e-3 * rng.standard_normal((80, 80)).astype(np.float32)
    for d in (D_S, D_L):
        k = ring_kernel(d, 0.5)
        nz = np.nonzero(k)
        h = k.shape[0] // 2
        dy, dx = (nz[0] - h).astype(np.int64), (nz[1] - h).astype(np.int64)
        kv = k[nz].astype(float)
        rows = np.r_[rng.integers(h, shape[0] - h, 200), 190, 190].astype(np.int64)
        cols = np.r_[rng.integers(h, shape[1] - h, 200), 60, 520].astype(np.int64)
        for im in (img, np.asfortranarray(img), img[:, ::-1].copy()[:, ::-1]):
            a = K.patch_ncc(im, rows, cols, dy, dx, kv)
            b = K.patch_ncc_py(im, rows, cols, dy, dx, kv)
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)
        assert a[-2] == 0.0 and abs(a[-1]) < 1.0


def test_tabulated_newton_step_matches_reference(rng):
    xs, ys, rs, shape = isolated_grid(rng)
    img = render_frame(xs, ys, rs, shape, noise=0.02, rng=rng)
    for r in (D_S / 2, D_L / 2):
        m = rs == r
        y0 = ys[m] + rng.uniform(-0.6, 0.6, m.sum())
        x0 = xs[m] + rng.uniform(-0.6, 0.6, m.sum())
        table = K.compact_weight_table(*K.ring_weight_table(r, 0.58, 0.1), shape[1])
        a = K.refine_table(img, y0, x0, *table, 0.1, 0.5)
        assert np.all(np.abs(K.snap_to_grid(y0, 0.1) - y0) <= 0.05 + 1e-12)
        b = K.refine_ring_py(img, K.snap_to_grid(y0, 0.1), K.snap_to_grid(x0, 0.1), r, 0.58,
                              1, 0.5)
        np.testing.assert_allclose(a[0], b[0], rtol=1e-10)
        np.testing.assert_allclose(a[1], b[1], rtol=1e-10)


def test_tabulated_newton_step_matches_reference_at_the_frame_edges(rng):
    # beads cut by every edge and corner: the clipped row runs of the compiled step
    shape = (120, 200)
    ys = np.array([3.2, 60.4, 117.1, 1.0, 118.6, 60.0, -4.0])
    xs = np.array([100.3, 2.7, 150.5, 1.2, 197.9, 198.8, 60.0])
    rs = np.full(ys.size, D_S / 2)
    img = render_frame(xs, ys, rs, shape, noise=0.02, rng=rng)
    table = K.compact_weight_table(*K.ring_weight_table(D_S / 2, 0.58, 0.1), shape[1])
    y0 = ys + rng.uniform(-0.6, 0.6, ys.size)
    x0 = xs + rng.uniform(-0.6, 0.6, xs.size)
    a = K.refine_table(img, y0, x0, *table, 0.1, 0.5)
    b = K.refine_ring_py(img, K.snap_to_grid(y0, 0.1), K.snap_to_grid(x0, 0.1), D_S / 2, 0.58,
                          1, 0.5)
    np.testing.assert_allclose(a[0], b[0], rtol=1e-10)
    np.testing.assert_allclose(a[1], b[1], rtol=1e-10)


@pytest.mark.parametrize("b, shape", [(2, (40, 61)), (3, (31, 30)), (1, (5, 7))])
def test_binning_is_the_block_mean(rng, b, shape):
    from shearseg.imaging.detect import _bin

    img = rng.random(shape).astype(np.float32)
    rows, cols = shape[0] // b, shape[1] // b
    ref = img[:rows * b, :cols * b].astype(float).reshape(rows, b, cols, b).mean(axis=(1, 3))
    np.testing.assert_allclose(_bin(img, b, rows, cols), ref, rtol=1e-6)


def test_binned_search_finds_the_full_resolution_beads():
    # dense packing: the binned search only changes where the Newton refinement on the
    # full-resolution ring starts. Run to convergence (the default), both land on the same
    # centres for nearly every bead (a few beads squeezed by neighbours have two nearby optima).
    exp = SyntheticExperiment(n_frames=1, dynamics="push", seed=17)
    frame = exp[0]
    f1 = Detector(exp.d_small_px, exp.d_large_px, exp.shape, binning=1).detect(frame)
    f2 = Detector(exp.d_small_px, exp.d_large_px, exp.shape, binning=2).detect(frame)
    assert len(f1) > 300 and abs(len(f1) - len(f2)) <= 3
    d, j = cKDTree(f2[["x_px", "y_px"]].to_numpy()).query(f1[["x_px", "y_px"]].to_numpy())
    same = d < 0.01  # px
    assert same.mean() >= 0.95
    np.testing.assert_array_equal(f1["size"].to_numpy()[same], f2["size"].to_numpy()[j[same]])


def test_refinement_stops_at_convergence():
    # stopping after a step < 0.02 px (at most 4 steps) gives the centres of many more steps
    exp = SyntheticExperiment(n_frames=1, dynamics="push", seed=18)
    frame = exp[0]
    a = Detector(exp.d_small_px, exp.d_large_px, exp.shape).detect(frame)
    b = Detector(exp.d_small_px, exp.d_large_px, exp.shape, refine_steps=12).detect(frame)
    assert len(a) == len(b)
    d = np.hypot(a.x_px - b.x_px, a.y_px - b.y_px)
    assert np.quantile(d, 0.99) < 0.03 and np.median(d) < 0.005  # px


def test_ring_kernel_is_zero_mean_unit_norm_and_signed():
    for d in (12.0, 30.0, 61.5):
        k = ring_kernel(d, 0.5)
        assert abs(k.sum()) < 1e-12
        assert abs((k**2).sum() - 1) < 1e-12
        np.testing.assert_allclose(k, k[::-1, ::-1], atol=1e-15)  # symmetric
        h, r = k.shape[0] // 2, d / 2
        assert k[h, h + int(r) - 1] > 0 > k[h, h + int(np.ceil(r)) + 1]


# --- accuracy against exact solutions ----------------------------------------------------------


@pytest.mark.parametrize("binning", [1, 2])
def test_sharp_discs_are_located_to_a_few_hundredths_of_a_pixel(rng, binning):
    xs, ys, rs, shape = isolated_grid(rng)
    img = disc_image(shape, xs, ys, rs)
    f = Detector(D_S, D_L, shape, binning=binning).detect(img)
    assert len(f) == len(xs)
    d, ex, ey, size = nearest_errors(f, xs, ys)
    np.testing.assert_array_equal(size, np.where(rs > 20, "L", "S"))
    assert d.max() < 0.06  # px: exact coverage discs, no noise


@pytest.mark.parametrize("angle", [0.0, 20.0, 30.0, 45.0])
@pytest.mark.parametrize("azimuth", [0.0, 135.0])
@pytest.mark.parametrize("binning", [1, 2])
def test_no_lighting_bias_on_shaded_spheres(rng, angle, azimuth, binning):
    xs, ys, rs, shape = isolated_grid(rng)
    img = render_frame(xs, ys, rs, shape, light_angle_deg=angle, light_azimuth_deg=azimuth,
                       noise=0.0, blur_px=0.8)
    f = Detector(D_S, D_L, shape, binning=binning).detect(img)
    d, ex, ey, size = nearest_errors(f, xs, ys)
    assert len(f) == len(xs)
    np.testing.assert_array_equal(size, np.where(rs > 20, "L", "S"))
    assert d.max() < 0.25  # px
    for m in (rs < 20, rs > 20):
        # over 40 random layouts at lamp angles 20-45 degrees the largest mean shift per size
        # is 0.18 px with either binning (docs/detection.md); the centroid's is > 1 px
        assert np.hypot(ex[m].mean(), ey[m].mean()) < 0.2  # px, mean shift per size
    if angle >= 20:
        # the brightness centroid, by contrast, is pulled towards the lamp by pixels
        yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
        k = int(np.flatnonzero(rs > 20)[0])
        w = img * (np.hypot(xx - xs[k], yy - ys[k]) < rs[k])
        cx = (w * xx).sum() / w.sum()
        cy = (w * yy).sum() / w.sum()
        assert np.hypot(cx - xs[k], cy - ys[k]) > 1.0


@pytest.mark.parametrize("binning", [1, 2])
def test_screening_touching_beads_and_large_never_small(binning):
    shape = (200, 400)
    # a chain of touching small beads, a large bead touching a small one, a lone large bead
    xs = np.array([40.0, 70.0, 100.0, 190.0, 235.0, 330.0])
    ys = np.array([60.0, 60.0, 60.0, 120.0, 120.0, 100.0])
    rs = np.array([15.0, 15.0, 15.0, 30.0, 15.0, 30.0])
    img = render_frame(xs, ys, rs, shape, noise=0.01, rng=1)
    f = Detector(D_S, D_L, shape, binning=binning).detect(img)
    assert len(f) == len(xs)  # touching beads kept, nothing counted twice
    d, _, _, size = nearest_errors(f, xs, ys)
    assert d.max() < 0.5
    np.testing.assert_array_equal(size, np.where(rs > 20, "L", "S"))


@pytest.mark.parametrize("kw", [
    dict(seed=11),
    dict(seed=12, noise=0.01, light_angle_deg=15.0),
    dict(seed=13, light_angle_deg=0.0, noise=0.02),
    dict(seed=14, light_azimuth_deg=45.0, light_angle_deg=20.0),
])
@pytest.mark.parametrize("binning", [1, 2])
def test_dense_synthetic_packing_meets_issue_targets(kw, binning):
    exp = SyntheticExperiment(n_frames=2, dynamics="push", **kw)  # the dense random packing
    res = detect_frames(exp, exp.d_small_px, exp.d_large_px, progress=False, binning=binning)
    truth = exp.truth(range(2))
    # beads cut by the left/right edge of the window (centre within d_L / 2) are not scored
    sc = evaluate_detection(res.features, truth, max_dist_px=5.0, period_px=exp.period_px,
                            margin_px=exp.d_large_px / 2)
    for s in "SL":
        assert sc.precision[s] >= 0.995, sc.report()
        assert sc.recall[s] >= 0.995, sc.report()
        assert sc.rms_px[s] <= 0.3, sc.report()  # px
    assert sc.confusion <= 0.002, sc.report()
    # and over the whole frame, edges included, nothing is far off
    full = evaluate_detection(res.features, truth, max_dist_px=5.0, period_px=exp.period_px)
    assert full.f1 >= 0.98, full.report()


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(20, 26))
@pytest.mark.parametrize("noise", [0.0, 0.02])
def test_dense_packing_many_seeds(seed, noise):
    exp = SyntheticExperiment(n_frames=3, seed=seed, noise=noise, dynamics="push",
                              light_angle_deg=float(seed % 4) * 10.0)
    res = detect_frames(exp, exp.d_small_px, exp.d_large_px, progress=False)
    sc = evaluate_detection(res.features, exp.truth(range(3)), 5.0, exp.period_px,
                            margin_px=exp.d_large_px / 2)
    for s in "SL":
        assert min(sc.precision[s], sc.recall[s]) >= 0.995, sc.report()
        assert sc.rms_px[s] <= 0.3, sc.report()


def test_evaluate_detection_counts_and_periodic_matching():
    truth = pd.DataFrame({"frame": [0, 0, 0], "x_px": [0.5, 50.0, 90.0],
                          "y_px": [10.0, 10.0, 40.0], "size": ["S", "S", "L"]})
    found = pd.DataFrame({"frame": [0, 0, 0, 0], "x_px": [99.7, 50.2, 90.0, 20.0],
                          "y_px": [10.0, 10.0, 40.0, 30.0], "size": ["S", "S", "S", "L"]})
    sc = evaluate_detection(found, truth, max_dist_px=2.0, period_px=100.0)
    assert sc.recall == {"S": 1.0, "L": 0.0}
    assert sc.precision == {"S": pytest.approx(2 / 3), "L": 0.0}
    assert sc.confusion == pytest.approx(1 / 3)
    assert sc.rms_px["S"] == pytest.approx(np.sqrt((0.8**2 + 0.2**2) / 2))
    plain = evaluate_detection(found, truth, max_dist_px=2.0)  # not periodic: 0.5 vs 99.7
    assert plain.recall["S"] == 0.5


# --- batches, bad input, files -----------------------------------------------------------------


class FlakySource:
    """A frame source whose frame 2 is corrupt (raises FrameReadError like the real readers)."""

    def __init__(self, frames):
        self.frames = frames
        self.shape = frames.shape[1:]
        self.fps, self.px_per_mm, self.name = 450.0, 10.0, "flaky"
        self.frame_index = np.arange(100, 100 + len(frames))

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, k):
        if k == 2:
            raise FrameReadError("flaky/frame_102.png", 102, "truncated file")
        return self.frames[k]


@pytest.fixture(scope="module")
def small_stack():
    exp = SyntheticExperiment(n_frames=5, shape=(200, 400), px_per_mm=5.0, seed=3,
                              dynamics="push")
    return exp, np.stack([exp[i] for i in range(5)])


def test_corrupt_frame_raises_or_is_skipped_and_reported(small_stack):
    _, stack = small_stack
    src = FlakySource(stack)
    with pytest.raises(FrameReadError, match="frame_102.png.*truncated"):
        detect_frames(src, 15, 30, progress=False)
    res = detect_frames(src, 15, 30, on_error="skip", progress=False)
    assert res.skipped["frame"].tolist() == [102]
    assert "truncated" in res.skipped["error"].iloc[0]
    assert sorted(res.features["frame"].unique()) == [100, 101, 103, 104]  # original numbers
    assert "skipped frame 102" in res.report()
    assert res.features.attrs["shearseg"]["frame_shape"] == [200, 400]


def test_blank_nan_and_misshaped_frames_are_named(small_stack):
    _, stack = small_stack
    det = Detector(15, 30, stack.shape[1:])
    with pytest.raises(InputError, match="frame 7: blank frame"):
        det.detect(np.zeros(stack.shape[1:]), 7)
    bad = stack[0].copy()
    bad[3, 3] = np.nan
    with pytest.raises(InputError, match="frame 1: contains NaN"):
        det.detect(bad, 1)
    with pytest.raises(InputError, match=r"shape \(10, 10\) differs"):
        det.detect(np.ones((10, 10)), 2)
    res = detect_frames([stack[0], np.zeros_like(stack[0]), stack[1]], 15, 30,
                        on_error="skip", progress=False)
    assert res.skipped["frame"].tolist() == [1]


@pytest.mark.parametrize("kw, message", [
    (dict(d_small_px=-3, d_large_px=30), "d_small_px = -3.*positive"),
    (dict(d_small_px=30, d_large_px=30), "small diameter must be smaller"),
    (dict(d_small_px=30, d_large_px=500), "does not fit the frame of 200 x 400"),
    (dict(d_small_px=float("nan"), d_large_px=30), "d_small_px = nan"),
    (dict(d_small_px=30, d_large_px=60, binning=0), "binning = 0: expected an integer >= 1"),
    (dict(d_small_px=30, d_large_px=60, binning=1.5), "binning = 1.5: expected an integer"),
    (dict(d_small_px=30, d_large_px=60, binning=10), "would be 3 px across on the search"),
    (dict(d_small_px=30, d_large_px=60, refine_steps=0), "refine_steps = 0: expected"),
])
def test_bad_parameters_are_named(kw, message):
    with pytest.raises(InputError, match=message):
        Detector(shape=(200, 400), **kw)


def test_bad_batch_arguments(small_stack):
    _, stack = small_stack
    with pytest.raises(InputError, match="on_error = 'ignore'"):
        detect_frames(stack, 15, 30, on_error="ignore")
    with pytest.raises(InputError, match="the source has 5 frames .*start 7 is outside"):
        detect_frames(stack, 15, 30, frames="7:9")
    with pytest.raises(InputError, match="selects no frame"):
        detect_frames(stack, 15, 30, frames="3:1")
    with pytest.raises(InputError, match="contains no frames"):
        detect_frames(stack[:0], 15, 30)
    assert parse_frames("1:5:2", 10) == [1, 3]
    assert parse_frames([0, -1], 4) == [0, 3]
    with pytest.raises(InputError, match="expected A:B"):
        parse_frames("a:b", 10)


def test_detector_pickles_and_gives_identical_results(small_stack):
    _, stack = small_stack
    det = Detector(15, 30, stack.shape[1:], min_score=0.3)
    det2 = pickle.loads(pickle.dumps(det))
    assert repr(det2) == repr(det)
    pd.testing.assert_frame_equal(det.detect(stack[0]), det2.detect(stack[0]))


def test_chunks_reuse_the_detectors_they_check_and_run_with(small_stack, monkeypatch):
    # a chunked run calls detect_frames once per chunk: neither the settings check nor the
    # detection may build its detector (spectra and tables, ~30-50 ms) again
    from shearseg.imaging.detect import batch

    _, stack = small_stack
    kw = {"min_score": 0.31, "appearance": "disc", "progress": False}
    first = detect_frames(stack[:2], 15, 30, **kw)
    built = []
    init = Detector.__init__

    def counting(self, *a, **k):
        built.append(k)
        init(self, *a, **k)

    monkeypatch.setattr(Detector, "__init__", counting)
    again = detect_frames(stack[:2], 15, 30, **kw)
    assert built == []
    pd.testing.assert_frame_equal(again.features, first.features)
    batch._detector.cache_clear()
    detect_frames(stack[:2], 15, 30, **kw)
    assert len(built) == 1  # the check's detector is the run's (the disc appearance)


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_streamed_file_equals_in_memory_result(tmp_path, small_stack, suffix):
    _, stack = small_stack
    mem = detect_frames(stack, 15, 30, progress=False).features
    out = tmp_path / f"features{suffix}"
    res = detect_to_file(stack, out, 15, 30, progress=False, chunk_frames=2)
    back = pd.read_parquet(out) if suffix == ".parquet" else pd.read_csv(out)
    assert res.n_detected == {s: int((mem["size"] == s).sum()) for s in "SL"}
    back["size"] = back["size"].astype(str)
    pd.testing.assert_frame_equal(back.reset_index(drop=True), mem.astype({"size": str}),
                                  check_dtype=False, atol=1e-12)
    if suffix == ".parquet":
        assert back.attrs["shearseg"]["d_small_px"] == 15.0
    # no temporary left; the learned templates beside the features
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [out.name, "features.templates.npz"])


def test_streamed_file_is_not_written_when_a_frame_fails(tmp_path, small_stack):
    _, stack = small_stack
    out = tmp_path / "f.parquet"
    with pytest.raises(FrameReadError):
        detect_to_file(FlakySource(stack), out, 15, 30, progress=False, chunk_frames=1)
    assert list(tmp_path.iterdir()) == []


# --- the command --------------------------------------------------------------------------------


def test_detect_command_with_a_corrupt_frame(tmp_path, small_stack, capsys):
    import imageio.v3 as iio

    _, stack = small_stack
    folder = tmp_path / "frames"
    folder.mkdir()
    for i, fr in enumerate(stack):
        iio.imwrite(folder / f"frame_{i:03d}.png", (fr * 255).round().astype(np.uint8))
    (folder / "frame_002.png").write_bytes(b"not a png")
    out = tmp_path / "f.parquet"
    args = ["detect", str(folder), "--d-small-px", "15", "--d-large-px", "30", "--out",
            str(out), "--no-progress"]
    assert main(args) == 2
    assert "frame_002.png" in capsys.readouterr().err
    assert not out.exists()
    assert main([*args, "--on-error", "skip"]) == 0
    import json

    summary = json.loads(capsys.readouterr().out)
    assert summary["frames_skipped"] == 1 and summary["skipped"][0]["frame"] == 2
    assert pd.read_csv(f"{out}.skipped.csv")["frame"].tolist() == [2]
    assert sorted(pd.read_parquet(out)["frame"].unique()) == [0, 1, 3, 4]
    assert main(["detect", str(folder), "--d-small-px", "15", "--out", str(out)]) == 2
    assert "--d-large-px" in capsys.readouterr().err
    # frames written by `shearseg synth` carry the sizes: no diameter flags needed
    (folder / "synth.json").write_text(json.dumps({"fps": 50.0, "px_per_mm": 5.0,
                                                   "d_small_mm": 3.0, "d_large_mm": 6.0}))
    out2 = tmp_path / "g.parquet"
    assert main(["detect", str(folder), "--out", str(out2), "--no-progress", "--on-error",
                 "skip"]) == 0
    meta = pd.read_parquet(out2).attrs["shearseg"]
    assert meta["d_small_px"] == 15.0 and meta["d_large_px"] == 30.0 and meta["fps"] == 50.0


# --- frame reading fast paths (shearseg.imaging.io; on the critical path of long movies) -------


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_fast_gray_conversion_equals_the_general_one(dtype, rng):
    from shearseg.imaging.io import to_gray_float

    top = np.iinfo(dtype).max
    img = rng.integers(0, top, size=(37, 53), endpoint=True).astype(dtype)
    img[0, :2] = (0, top)
    ref = np.clip(img.astype(np.float64) / top, 0.0, 1.0).astype(np.float32)  # the general path
    for arr, want in ((img, ref), (img[..., None], ref), (img[::2, ::3], ref[::2, ::3])):
        out = to_gray_float(arr)
        assert out.dtype == np.float32 and out.shape == want.shape
        np.testing.assert_array_equal(out, want)
    every = np.arange(top + 1, dtype=np.int64).astype(dtype)[None, :]  # every level, exactly
    np.testing.assert_array_equal(to_gray_float(every),
                                  (every.astype(np.float64) / top).astype(np.float32))


@pytest.mark.parametrize("bits", [8, 16])
def test_png_folder_reads_what_imageio_reads(tmp_path, bits, rng):
    import imageio.v3 as iio

    from shearseg.imaging.io import open_frames, to_gray_float

    dtype = np.uint8 if bits == 8 else np.uint16
    imgs = [rng.integers(0, np.iinfo(dtype).max, size=(40, 70), endpoint=True).astype(dtype)
            for _ in range(3)]
    imgs.append(np.round(render_frame([30.0], [20.0], [15.0], (40, 70), noise=0.02, rng=rng)
                         * np.iinfo(dtype).max).astype(dtype))  # smooth: every row filter
    for i, im in enumerate(imgs):
        iio.imwrite(tmp_path / f"f_{i:03d}.png", im)
    rgb = np.stack([imgs[0]] * 3, axis=-1).astype(np.uint8)
    iio.imwrite(tmp_path / "c.png", rgb)  # colour: still read through imageio
    src = open_frames(tmp_path / "f_*.png")
    for i in range(len(imgs)):
        want = to_gray_float(iio.imread(tmp_path / f"f_{i:03d}.png", plugin="pillow"))
        np.testing.assert_array_equal(src[i], want)
    colour = open_frames(tmp_path / "c.png")[0]
    np.testing.assert_allclose(colour, to_gray_float(rgb), rtol=1e-6)


@pytest.mark.parametrize(("spec", "n", "want"), [
    ("2:5", 10, [2, 3, 4]), ("-3:", 10, [7, 8, 9]), ("3", 10, [3]), ("-1", 10, [9]),
    ("::4", 10, [0, 4, 8]), (":", 3, [0, 1, 2]), ("0:200", 200, list(range(200)))])
def test_parse_frames_python_slices(spec, n, want):
    assert parse_frames(spec, n) == want


@pytest.mark.parametrize("spec", ["190:500", "500:", "-201:", "200", "5:2", "a:b", "0:2:0"])
def test_parse_frames_refuses_out_of_range(spec):
    """A range past the end is an error naming the length, not cut silently as a slice is."""
    with pytest.raises(InputError, match="frames"):
        parse_frames(spec, 200)
