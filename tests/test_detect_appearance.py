"""Detection with the appearance learned from the movie: the bootstrap, the templates, other looks
(dark beads, rings), the real hydrogel frames, diameters that look wrong, overlays, the command."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import cKDTree

from shearseg import InputError
from shearseg.cli import main
from shearseg.imaging.detect import (
    Appearance,
    Detector,
    detect_frames,
    detect_to_file,
    estimate_diameters,
    evaluate_detection,
    learn_appearance,
    load_appearance,
    plot_detections,
    radial_coherence,
)
from shearseg.imaging.detect import _kernels as K
from shearseg.imaging.synth import SyntheticExperiment, render_frame

HYDROGEL = Path(__file__).parent / "data" / "hydrogel"


def ring_image(shape, xs, ys, r, width, ss=4, lo=0.1, hi=0.8):
    """Bright rings (outer radius r, rim ``width`` px) on a dark gap, pixel-averaged."""
    sub = (np.arange(ss) + 0.5) / ss - 0.5
    yy = (np.arange(shape[0])[:, None] + sub[None, :]).ravel()
    xx = (np.arange(shape[1])[:, None] + sub[None, :]).ravel()
    img = np.zeros((yy.size, xx.size))
    for x, y in zip(xs, ys, strict=True):
        rho = np.hypot(yy[:, None] - y, xx[None, :] - x)
        img = np.maximum(img, (rho <= r) & (rho >= r - width))
    img = img.reshape(shape[0], ss, shape[1], ss).mean(axis=(1, 3))
    return (lo + (hi - lo) * img).astype(np.float32)


# --- kernels and building blocks -----------------------------------------------------------------


def test_bead_patches_matches_reference(rng):
    img = rng.random((60, 90)).astype(np.float32)
    y = rng.uniform(-3, 63, 25)
    x = rng.uniform(-3, 93, 25)  # some patches cut by the frame edges
    ny, nx = np.r_[y, rng.uniform(0, 60, 10)], np.r_[x, rng.uniform(0, 90, 10)]
    nr = rng.uniform(4, 9, ny.size)
    idx = np.array([np.argsort(np.hypot(ny - y[k], nx - x[k]))[:6] for k in range(y.size)])
    idx[::3, -1] = -1
    a = K.bead_patches(img, y, x, 7.0, 9, idx, ny, nx, nr)
    b = K.bead_patches_py(img, y, x, 7.0, 9, idx, ny, nx, nr)
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_allclose(a[~np.isnan(a)], b[~np.isnan(b)], rtol=1e-6, atol=1e-6)
    assert np.isnan(a).any() and not np.isnan(a).all()


def test_radial_coherence_is_plus_one_at_a_bright_disc_and_minus_one_at_a_dark_one():
    yy, xx = np.mgrid[0:80, 0:90]
    disc = (np.hypot(yy - 40.3, xx - 44.6) < 14).astype(float)
    c = radial_coherence(disc, 14.0)
    iy, ix = np.unravel_index(np.argmax(c), c.shape)
    assert (iy, ix) == (40, 45) and c.max() > 0.95
    assert radial_coherence(1.0 - disc, 14.0)[iy, ix] < -0.95  # polarity, same magnitude
    assert abs(radial_coherence(0.3 + 0.5 * disc, 14.0)[iy, ix] - c[iy, ix]) < 1e-6  # contrast


def test_estimate_diameters_of_beads_apart_says_they_are_only_trials():
    # nine beads apart (24 and 48 px): no contact distance to measure, so only the trial
    # diameters (15 % apart) that covered the frame best, and the report says so
    rng = np.random.default_rng(2)
    xs = np.r_[np.arange(6) * 40 + 30, np.arange(3) * 80 + 50]
    ys = np.r_[np.full(6, 30.0), np.full(3, 110.0)]
    rs = np.r_[np.full(6, 12.0), np.full(3, 24.0)]
    img = render_frame(xs, ys, rs, (160, 280), noise=0.01, rng=rng)
    est = estimate_diameters(img)
    assert est.diameters_px and not any(est.from_contacts)
    assert "trial diameter" in est.report() and "contact distance" not in est.report()
    trial_d = {round(d, 6) for t in est.trials for d in t[:2]}
    assert all(round(d, 6) in trial_d for d in est.diameters_px)
    assert sum(est.counts) >= 9


def test_estimate_diameters_of_a_packing_is_its_contact_distance():
    # a hexagonal packing of 20 px discs with blurred edges: the outline scale is not the
    # diameter, the distance between touching beads is
    from scipy import ndimage

    yy, xx = np.mgrid[0:200, 0:300].astype(float)
    img = np.zeros((200, 300))
    for row in range(-1, 12):
        for col in range(-1, 17):
            cy, cx = row * 20 * np.sqrt(3) / 2, col * 20 + 10 * (row % 2)
            img[np.hypot(yy - cy, xx - cx) < 9.0] = 1.0  # 18 px discs, 20 px apart
    img = ndimage.gaussian_filter(img, 1.5) + 0.01 * np.random.default_rng(0).normal(size=img.shape)
    est = estimate_diameters(img)
    assert len(est.diameters_px) == 1, est.report()
    assert est.from_contacts == (True,)
    assert est.diameters_px[0] == pytest.approx(20.0, rel=0.03)


def _front_and_behind(seed):
    """A front layer of beads 20 px apart (a hexagonal packing with a third of its sites empty,
    coherence 0.98) and beads behind seen through 60 % of the empty sites, 4 px off their
    centre and so 16-20 px from the front beads around (coherence 0.75), px."""
    rng = np.random.default_rng(seed)
    a1, a2 = np.array([0.0, 20.0]), np.array([20 * np.sqrt(3) / 2, 10.0])
    q, r = (g.ravel() for g in np.meshgrid(np.arange(-8, 24), np.arange(0, 12)))
    p = q[:, None] * a1 + r[:, None] * a2
    inside = (p[:, 1] >= 0) & (p[:, 1] <= 300)
    empty = ((q - r) % 3 == 0) & inside
    front = p[inside & ~empty]
    seen = p[empty][rng.random(empty.sum()) < 0.6]
    ang = rng.uniform(0, 2 * np.pi, len(seen))
    behind = seen + 4.0 * np.c_[np.cos(ang), np.sin(ang)]
    return front, behind


@pytest.mark.parametrize("seed", [0, 1])
def test_front_contact_distance_leaves_out_the_beads_seen_behind(seed):
    from shearseg.imaging.detect.diameters import _contact_distance, _front_contact_distance

    front, behind = _front_and_behind(seed)
    p = np.r_[front, behind]
    coh = np.r_[np.full(len(front), 0.98), np.full(len(behind), 0.75)]
    # the nearest-neighbour mode of all beads is that of the beads behind (measured 16.3 px)
    assert _contact_distance(p[:, 0], p[:, 1], 18.0) < 17.0
    assert _front_contact_distance(p[:, 0], p[:, 1], 18.0, coh) == pytest.approx(20.0, rel=0.01)
    # the more coherent beads are taken as the front: swapped, the beads behind hide the front
    swapped = np.r_[np.full(len(front), 0.75), np.full(len(behind), 0.98)]
    assert _front_contact_distance(p[:, 0], p[:, 1], 18.0, swapped) < 17.0
    assert _front_contact_distance(front[:, 0], front[:, 1], 18.0,
                                   np.ones(len(front))) == pytest.approx(20.0, rel=0.01)


def test_remeasure_takes_the_trial_nearest_the_diameter():
    from shearseg.imaging.detect.diameters import _remeasure, _Size

    won = _Size(20.0, 28.0, 28.6, 300)
    sizes = [won,
             _Size(30.6, 30.0, 29.9, 200),   # nearest, 4.5 % off, 2/3 of the beads: taken
             _Size(29.0, 34.0, 33.0, 300),   # nearer, but 14 % off: another size
             _Size(30.0, 29.0, 29.0, 100),   # nearest, but a third of the beads
             _Size(26.0, None, None, 400)]   # not in contact
    assert _remeasure(won, 300, sizes) == 29.9
    assert _remeasure(won, 300, [won]) == 28.6
    assert _remeasure(_Size(20.0, 28.0, None, 300), 300, [won]) == 28.6


def test_estimate_diameters_rejects_bad_input():
    with pytest.raises(InputError, match="2-D"):
        estimate_diameters(np.zeros((4, 4, 3)))
    with pytest.raises(InputError, match="d_min_px"):
        estimate_diameters(np.zeros((100, 100)), d_min_px=30.0)
    bad = np.zeros((100, 100))
    bad[3, 3] = np.nan
    with pytest.raises(InputError, match="NaN"):
        estimate_diameters(bad)


@pytest.mark.slow
def test_estimate_diameters_on_the_hydrogel_frame():
    # one size, blurred dark beads whose core the bootstrap sees 15 % wide of the contact
    # distance; the curated beads' median distance to their nearest neighbour is 29 px
    _frames, imgs, truth = _hydrogel()
    est = estimate_diameters(imgs[0])
    assert len(est.diameters_px) == 1, est.report()  # measured 29.3 px (589 beads)
    assert est.diameters_px[0] == pytest.approx(29.0, rel=0.05)


# --- the learned appearance ---------------------------------------------------------------


@pytest.fixture(scope="module")
def dense():
    exp = SyntheticExperiment(n_frames=2, dynamics="push", seed=11)
    return exp, [exp[i] for i in range(2)]


def _score(features, exp):
    return evaluate_detection(features, exp.truth(range(2)), max_dist_px=5.0,
                              period_px=exp.period_px, margin_px=exp.d_large_px / 2)


def test_learned_templates_are_centred_on_the_outline_and_stored(dense, tmp_path):
    exp, frames = dense
    app = learn_appearance(frames, exp.d_small_px, exp.d_large_px)
    assert app.method == {"S": "learned", "L": "learned"}
    assert app.polarity == {"S": 1, "L": 1}
    for s, d in (("S", exp.d_small_px), ("L", exp.d_large_px)):
        assert abs(app.diameter_ratio(s) - 1) < 0.1  # the outline where the renderer put it
        t = app.templates[s]
        assert t.shape[0] % 2 == 1 and t.shape[0] > d
    path = app.save(tmp_path / "t.npz")
    back = load_appearance(path)
    assert back == app and back.digest == app.digest
    for s in "SL":
        np.testing.assert_array_equal(back.templates[s], app.templates[s])
    d1 = Detector(exp.d_small_px, exp.d_large_px, exp.shape, appearance=app).detect(frames[0])
    d2 = Detector(exp.d_small_px, exp.d_large_px, exp.shape, appearance=back).detect(frames[0])
    pd.testing.assert_frame_equal(d1, d2)


@pytest.mark.parametrize("look", ["dark", "noisy"])
def test_other_looks_need_no_setting(dense, look):
    # dark beads on a bright background (the inverted movie), and a noisy, vignetted, blurred one
    from scipy import ndimage

    exp, frames = dense
    rng = np.random.default_rng(5)
    if look == "dark":
        movie = [1.0 - f for f in frames]
    else:
        yy, xx = np.mgrid[0:exp.shape[0], 0:exp.shape[1]]
        vignette = 1.0 - 0.35 * ((xx - exp.shape[1] / 2) / exp.shape[1]) ** 2 * 4
        movie = [np.clip(ndimage.gaussian_filter(f, 0.8) * vignette + 0.1 * yy / exp.shape[0]
                         + rng.normal(0, 0.03, f.shape), 0, 1).astype(np.float32)
                 for f in frames]
    res = detect_frames(movie, exp.d_small_px, exp.d_large_px, progress=False)
    assert res.appearance is not None
    assert res.appearance.polarity["S"] == (-1 if look == "dark" else 1)
    sc = _score(res.features, exp)
    # px: the issue's 0.3 px on the dark movie (measured 0.22 / 0.16 for S / L, as bright);
    # noise 0.03 with blur: measured 0.60 / 0.43 (docs/detection.md, "Open")
    rms_max = {"dark": 0.3, "noisy": 0.7}[look]
    for s in "SL":
        assert min(sc.precision[s], sc.recall[s]) >= 0.995, sc.report()
        assert sc.rms_px[s] <= rms_max, sc.report()  # px
    assert sc.confusion <= 0.002


def test_rings_are_found():
    # birefringent rings: bright rim, dark interior; two sizes on a grid (the bootstrap finds
    # no confident bead here and falls back to the analytic kernels, which see the outer rim)
    rng = np.random.default_rng(8)
    gx, gy = np.meshgrid(np.arange(8) * 70 + 45, np.arange(3) * 70 + 45)
    xs = gx.ravel() + rng.uniform(-0.5, 0.5, gx.size)
    ys = gy.ravel() + rng.uniform(-0.5, 0.5, gx.size)
    big = np.arange(xs.size) % 3 == 0
    shape = (230, 600)
    img = np.maximum(ring_image(shape, xs[~big], ys[~big], 15.0, 3.0),
                     ring_image(shape, xs[big], ys[big], 30.0, 4.0))
    img = np.clip(img + rng.normal(0, 0.01, shape), 0, 1).astype(np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        res = detect_frames([img, img], 30.0, 60.0, progress=False)
    f = res.features[res.features.frame == 0]
    d, j = cKDTree(f[["x_px", "y_px"]].to_numpy()).query(np.c_[xs, ys])
    assert len(f) == xs.size and d.max() < 0.3  # px
    np.testing.assert_array_equal(f["size"].to_numpy()[j], np.where(big, "L", "S"))


def test_a_frame_without_beads_gives_no_detections():
    rng = np.random.default_rng(3)
    noise = [np.clip(0.5 + rng.normal(0, 0.05, (200, 300)), 0, 1).astype(np.float32)
             for _ in range(3)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        res = detect_frames(noise, 20.0, 40.0, progress=False)
    assert len(res.features) <= 1  # a noise blob may pass; no crash, no hundreds
    flat = Detector(20.0, 40.0, (200, 300)).detect(noise[0])
    assert len(flat) <= 1


def test_radii_instead_of_diameters_is_warned_and_mm_is_refused(dense):
    exp, frames = dense
    with pytest.warns(UserWarning, match="d_small_px|d_large_px|cover"):
        detect_frames(frames, exp.d_small_px / 2, exp.d_large_px / 2, progress=False)
    with pytest.raises(InputError, match="d_small_px = 3.*px, not mm"):
        detect_frames(frames, 3.0, 6.0, progress=False)
    with pytest.raises(InputError, match="small diameter must be smaller"):
        detect_frames(frames, exp.d_large_px, exp.d_small_px, progress=False)


def test_appearance_must_fit_the_diameters(dense):
    exp, frames = dense
    app = learn_appearance(frames[:1], exp.d_small_px, exp.d_large_px, n_iter=0)
    with pytest.raises(InputError, match="learned for d_small_px = 30"):
        Detector(20.0, 60.0, exp.shape, appearance=app)
    with pytest.raises(InputError, match="fancy: templates file not found"):
        detect_frames(frames, exp.d_small_px, exp.d_large_px, appearance="fancy",
                      progress=False)
    assert isinstance(app, Appearance) and "beads averaged" in app.report()


# --- the real camera: hydrogel beads (tests/data/hydrogel, curated truth) ----------------


def _hydrogel():
    import imageio.v3 as iio

    truth = pd.read_csv(HYDROGEL / "truth.csv")
    frames = sorted(truth["frame"].unique())
    imgs = [iio.imread(HYDROGEL / f"frame{f:02d}.png").astype(np.float32) / 255 for f in frames]
    return frames, imgs, truth


def _hydrogel_detect():
    # the issue's setting: the beads given as the small size, 2x that as the large one; the
    # movie holds one size, so "the large size is almost never found" is warned
    frames, imgs, truth = _hydrogel()
    with pytest.warns(UserWarning, match="d_large_px = 58: beads of this size were almost"):
        res = detect_frames(imgs, 29.0, 58.0, progress=False)
    return frames, truth, res


def _match(t: pd.DataFrame, det: pd.DataFrame, tol_px: float):
    from scipy.optimize import linear_sum_assignment

    tp, fp = t[["x_px", "y_px"]].to_numpy(), det[["x_px", "y_px"]].to_numpy()
    dist = np.hypot(tp[:, None, 0] - fp[None, :, 0], tp[:, None, 1] - fp[None, :, 1])
    a, b = linear_sum_assignment(np.where(dist < tol_px, dist, 1e6))
    ok = dist[a, b] < tol_px
    return a[ok], b[ok], tp, fp


def test_hydrogel_frames_meet_the_issue_targets():
    import sys

    sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
    import validate_detect as vd  # the benchmark's scoring: optional beads, frame border

    frames, truth, res = _hydrogel_detect()
    assert res.appearance.polarity["S"] == -1  # dark beads, learned
    assert res.appearance.method == {"S": "learned", "L": "scaled"}
    assert (res.features["size"] == "L").sum() == 0  # the issue: no large-size detections
    for k, f in enumerate(frames):
        t = truth[truth.frame == f].assign(size="S")
        det = res.features[res.features.frame == k]
        c = vd.score_frame(t, det, tol_px=0.3 * 29.0, shape=(720, 1280),
                           edge_margin_px=14.5).sizes["S"]
        # the issue asks 0.99 for both; measured recall 0.998-1.000, precision 0.991-0.995
        # (frame 49: beads along the right wall and a pin that the curated truth leaves out)
        assert c.recall >= 0.99 and c.precision >= 0.99, (f, c)


def test_hydrogel_given_radii_warns_that_the_small_size_is_never_found():
    # one size, 29 px, given as radii (14.5 / 29): every bead is "large", which is only right
    # if the movie holds one size, so it is warned; before, the learning's last pass counted 10
    # "small" detections of 648 (1.5 %, over the 1 % limit) that the final screening drops
    _frames, imgs, _truth = _hydrogel()
    with pytest.warns(UserWarning, match="d_small_px = 14.5: beads of this size were almost "
                      "never found"):
        res = detect_frames(imgs[:1], 14.5, 29.0, progress=False)
    assert set(res.features["size"]) == {"L"}


def test_hydrogel_centres_are_within_half_a_pixel():
    # each bead aligned to the learned template (Tukey-weighted Lucas-Kanade): measured bias
    # -0.14 / +0.02 px, scatter 0.31 / 0.12 px in x / y, RMS 0.36 px. Before, on the ring of
    # the given radius: scatter 0.63 / 0.40 px and RMS 0.77 px (the ring sees only the skirt of the
    # edge, flat along the rows of touching beads, which run along x); trackpy on the same
    # frames: 0.51 / 0.32 px. The truth's own centres carry ~0.1-0.2 px (sigma_xy_px).
    frames, truth, res = _hydrogel_detect()
    ex, ey = [], []
    for k, f in enumerate(frames):
        t = truth[(truth.frame == f) & ~truth.edge & ~truth.faint]
        det = res.features[(res.features.frame == k) & (res.features["size"] == "S")]
        a, b, tp, fp = _match(t, det, 0.3 * 29.0)
        ex.append(fp[b, 0] - tp[a, 0])
        ey.append(fp[b, 1] - tp[a, 1])
    ex, ey = np.concatenate(ex), np.concatenate(ey)
    assert abs(ex.mean()) < 0.3 and abs(ey.mean()) < 0.15  # px
    assert ex.std() < 0.45 and ey.std() < 0.25  # px
    assert np.sqrt(np.mean(ex**2 + ey**2)) < 0.5  # px


# --- overlays and the command --------------------------------------------------------------


def test_plot_detections_draws_one_circle_per_detection():
    import matplotlib

    matplotlib.use("Agg")
    img = render_frame([40.0, 110.0], [40.0, 50.0], [15.0, 30.0], (100, 160), noise=0.0)
    f = Detector(30.0, 60.0, img.shape).detect(img)
    ax = plot_detections(img, f)
    assert sum(len(c.get_offsets()) for c in ax.collections) == len(f) == 2
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["small (S): 1",
                                                                   "large (L): 1"]


def test_detect_command_templates_overlay_estimate_and_force(tmp_path, capsys):
    import imageio.v3 as iio

    exp = SyntheticExperiment(n_frames=3, shape=(200, 400), px_per_mm=5.0, seed=3,
                              dynamics="push")
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(3):
        iio.imwrite(folder / f"frame_{i:03d}.png", (exp[i] * 255).round().astype(np.uint8))
    assert main(["detect", str(folder), "--estimate-diameters"]) == 0
    est = json.loads(capsys.readouterr().out)
    assert len(est["diameters_px"]) >= 1
    out = tmp_path / "f.csv"
    base = ["detect", str(folder), "--d-small-px", "15", "--d-large-px", "30", "--no-progress"]
    assert main([*base, "--out", str(out), "--overlay", str(tmp_path / "ov"),
                 "--overlay-frames", "0,2"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["appearance"]["method"]["S"] == "learned"
    assert sorted(p.name for p in (tmp_path / "ov").iterdir()) == [
        "overlay_000000.png", "overlay_000002.png"]
    templates = tmp_path / "f.templates.npz"
    assert templates.is_file()
    assert main([*base, "--out", str(out)]) == 2  # refuses to overwrite
    assert "--force" in capsys.readouterr().err
    out2 = tmp_path / "g.csv"
    assert main([*base, "--out", str(out2), "--templates", str(templates)]) == 0
    capsys.readouterr()
    pd.testing.assert_frame_equal(pd.read_csv(out), pd.read_csv(out2))
    assert main([*base, "--out", str(out), "--force", "--appearance", "disc"]) == 0


def test_detect_to_file_refuses_to_overwrite(tmp_path, dense):
    exp, frames = dense
    out = tmp_path / "f.csv"
    out.write_text("x")
    with pytest.raises(InputError, match="exists; not overwritten"):
        detect_to_file(frames, out, exp.d_small_px, exp.d_large_px, overwrite=False,
                       progress=False)


# --- alignment to the learned template (imaging/detect/_align_kernels) -------------------


def _lit_bead(yy, xx, y0, x0, r=15.0):
    """A bead lit from one side: a disc with a shaded face and an off-centre highlight,
    averaged over 4 x 4 sub-pixels (no symmetry the alignment could lean on)."""
    out = np.zeros(yy.shape)
    for sy in (np.arange(4) + 0.5) / 4 - 0.5:
        for sx in (np.arange(4) + 0.5) / 4 - 0.5:
            dy, dx = yy + sy - y0, xx + sx - x0
            rho = np.hypot(dy, dx) / r
            face = (rho < 1) * (0.3 + 0.3 * dx / r + 0.2 * dy / r)
            q = ((dx - 0.4 * r) ** 2 + (dy - 0.3 * r) ** 2) / (2 * (0.2 * r) ** 2)
            hi = 0.6 * np.exp(-np.minimum(q, 50.0))
            out += face + (rho < 1) * hi
    return out / 16 + 0.05


def _lit_table():
    """The alignment table of :func:`_lit_bead` (r = 15 px) under the camera's blur (1 px):
    bilinear resampling of an unblurred pixel-sharp outline would itself move the centre by
    ~0.1 px with the sub-pixel phase."""
    from scipy.ndimage import gaussian_filter

    from shearseg.imaging.detect._align_kernels import align_table

    h = 19
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1].astype(float)
    return align_table(gaussian_filter(_lit_bead(yy, xx, 0.0, 0.0), 1.0), 15.0)


def test_alignment_recovers_known_shifts_of_a_one_sided_bead():
    from scipy.ndimage import gaussian_filter

    from shearseg.imaging.detect._align_kernels import align_centres

    tab = _lit_table()
    rng = np.random.default_rng(3)
    ys = 40.0 + 80.0 * np.arange(4) + rng.uniform(-0.5, 0.5, 4)
    xs = 40.0 + 80.0 * np.arange(5) + rng.uniform(-0.5, 0.5, 5)
    Y, X = np.meshgrid(ys, xs, indexing="ij")
    Y, X = Y.ravel(), X.ravel()
    fy, fx = np.mgrid[0:320, 0:400].astype(float)
    img = 0.05 + sum(_lit_bead(fy, fx, y, x) - 0.05 for y, x in zip(Y, X, strict=True))
    img = gaussian_filter(img, 1.0) * (1.3 + 0.0002 * fx)  # and a gain varying over the frame
    start_y = Y + rng.uniform(-1, 1, Y.size)
    start_x = X + rng.uniform(-1, 1, X.size)
    y, x, ok = align_centres(img.astype(np.float32), start_y, start_x, tab)
    assert ok.all()
    err = np.hypot(y - Y, x - X)
    assert err.max() < 0.05, err  # px; measured 0.037 from starts up to 1.4 px off
    # a bead whose template box leaves the frame keeps its start and is flagged
    y2, x2, ok2 = align_centres(img, np.array([5.0]), np.array([200.0]), tab)
    assert not ok2[0] and y2[0] == 5.0 and x2[0] == 200.0


def test_alignment_kernel_matches_its_reference_and_a_flat_template_is_refused():
    from shearseg.imaging.detect._align_kernels import (
        align_centres,
        align_centres_py,
        align_table,
    )

    rng = np.random.default_rng(8)
    h = 12
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1].astype(float)
    t = _lit_bead(yy, xx, 0.0, 0.0, r=9.0)
    t[:3, :5] = np.nan  # a masked neighbour
    tab = align_table(t, 9.0, n_max=150)
    assert tab is not None and tab.dy.size == 150
    # the 150 steepest samples within the radius, in the template's row-major order
    gy, gx = np.gradient(t)
    g2 = np.where(np.isfinite(gy + gx) & (np.hypot(yy, xx) <= 9.0), gy**2 + gx**2, -1.0)
    steepest = np.sort(np.argsort(-g2.ravel(), kind="stable")[:150])
    np.testing.assert_array_equal((tab.dy + h) * t.shape[1] + tab.dx + h, steepest)
    img = rng.uniform(0, 1, (90, 120)).astype(np.float32)
    img[20:60, 30:80] += 0.5 * _lit_bead(*np.mgrid[0:40, 0:50].astype(float), 19.6, 25.3, 9.0)
    y0 = rng.uniform(5, 85, 30)
    x0 = rng.uniform(5, 115, 30)
    y0[0], x0[0] = 39.6, 55.3
    a = align_centres(img, y0, x0, tab)
    b = align_centres_py(img, y0, x0, tab)
    for u, v in zip(a, b, strict=True):
        np.testing.assert_allclose(u, v, rtol=0, atol=1e-9)
    assert a[2].any() and not a[2].all()  # some beads near the border are flagged
    assert align_table(np.full((25, 25), 0.4), 9.0) is None  # no position information


def test_robust_alignment_matches_its_reference_and_ignores_an_overlapping_blob():
    from scipy.ndimage import gaussian_filter

    from shearseg.imaging.detect._align_kernels import (
        align_centres,
        align_centres_robust_py,
    )

    tab = _lit_table()
    fy, fx = np.mgrid[0:100, 0:240].astype(float)
    truth = [(50.3, 60.6), (49.8, 170.2)]
    img = 0.05 + sum(_lit_bead(fy, fx, y, x) - 0.05 for y, x in truth)
    # a dark blob (another bead's shadow, a speck) over a quarter of the second bead
    img = img - 0.4 * np.exp(-np.minimum(((fy - 42.0) ** 2 + (fx - 180.0) ** 2) / 32.0, 50.0))
    img = gaussian_filter(img, 1.0).astype(np.float32)
    ys = np.array([t[0] for t in truth]) + np.array([0.8, -0.7])
    xs = np.array([t[1] for t in truth]) + np.array([-0.6, 0.9])
    a = align_centres(img, ys, xs, tab, steps=8, robust=True)
    b = align_centres_robust_py(img, ys, xs, tab)
    for u, v in zip(a, b, strict=True):
        np.testing.assert_allclose(u, v, rtol=0, atol=1e-9)
    plain = align_centres(img, ys, xs, tab, steps=8)
    err_robust = np.hypot(a[0] - [t[0] for t in truth], a[1] - [t[1] for t in truth])
    err_plain = np.hypot(plain[0] - [t[0] for t in truth], plain[1] - [t[1] for t in truth])
    assert err_robust[0] < 0.05 and err_plain[0] < 0.05  # px: the clean bead, either way
    # measured: the blob moves the plain fit 0.77 px, the robust one 0.08 px
    assert err_robust[1] < 0.2 and err_plain[1] > 0.4


def test_outline_all_round_tells_a_fringed_disc_from_a_pair_of_beads():
    from shearseg.imaging.detect.outline import outline_all_round

    yy, xx = np.mgrid[0:120, 0:300].astype(float)
    img = np.full(yy.shape, 0.05)
    # a large disc (r = 30) whose face carries two bright lobes, like a photoelastic fringe
    big = np.hypot(yy - 60, xx - 60) < 30
    lobes = np.exp(-np.minimum(((np.abs(xx - 60) - 13) ** 2 + (yy - 60) ** 2) / 40.0, 50.0))
    img = np.where(big, 0.35 + 0.5 * lobes, img)
    # two touching small discs (r = 15) side by side, centred on (60, 200)
    for cx in (185.0, 215.0):
        img = np.where(np.hypot(yy - 60, xx - cx) < 15, 0.8, img)
    ok = outline_all_round(img, np.array([60.0, 60.0]), np.array([60.0, 200.0]), 30.0, 1)
    np.testing.assert_array_equal(ok, [True, False])
    # a dark bead on a bright background has its outline all round with polarity -1 only
    dark = np.where(np.hypot(yy - 60, xx - 60) < 30, 0.2, 0.9)
    assert outline_all_round(dark, np.array([60.0]), np.array([60.0]), 30.0, -1)[0]
    assert not outline_all_round(dark, np.array([60.0]), np.array([60.0]), 30.0, 1)[0]


def test_an_outline_off_the_diameter_is_not_warned_when_the_spacing_confirms_it():
    from shearseg.imaging.detect.learn import _check
    from shearseg.imaging.detect.templates import Appearance

    t = {"S": np.zeros((31, 31), np.float32), "L": np.zeros((61, 61), np.float32)}
    # front-lit glass: the outline measures 16 % small, touching beads are d apart
    app = Appearance(30.0, 60.0, t, {"S": 1, "L": 1}, {"S": 12.6, "L": 25.2},
                     {"S": 300, "L": 100}, {"S": "learned", "L": "learned"})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _check(app, {"S": 500, "L": 100}, 6, {"S": 31.0, "L": 62.5})
    # no spacing to go by, or one that disagrees (radii given for diameters: beads 2 d apart)
    with pytest.warns(UserWarning) as rec:
        _check(app, {"S": 500, "L": 100}, 6, None)
    msgs = sorted(str(w.message) for w in rec)
    assert len(msgs) == 2 and "measures d = 50.4" in msgs[0] and "measures d = 25.2" in msgs[1]
    with pytest.warns(UserWarning, match="d_large_px = 60: the outline"):
        _check(app, {"S": 500, "L": 100}, 6, {"S": 31.0, "L": 121.0})


def test_overlays_leave_the_users_backend_alone(tmp_path):
    import matplotlib

    from shearseg.imaging.detect.overlay import plot_detections, write_overlays

    before = matplotlib.get_backend()
    matplotlib.use("svg")
    try:
        img = np.zeros((60, 80), np.float32)
        f = pd.DataFrame({"frame": [0], "x_px": [40.0], "y_px": [30.0], "size": ["S"],
                          "r_px": [10.0]})
        written = write_overlays([img], f, tmp_path)
        assert [p.name for p in written] == ["overlay_000000.png"]
        assert written[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        ax = plot_detections(img, f)
        assert ax.figure.canvas.get_default_filetype() == "png"  # an Agg canvas of its own
        assert matplotlib.get_backend() == "svg"
        assert not list(tmp_path.glob("*.tmp*"))  # written atomically, nothing left over
    finally:
        matplotlib.use(before)


def test_a_bead_cut_by_the_frame_is_aligned_on_its_part_inside():
    from scipy.ndimage import gaussian_filter

    from shearseg.imaging.detect._align_kernels import (
        align_centres,
        align_centres_cut,
        align_centres_robust_py,
    )

    tab = _lit_table()
    fy, fx = np.mgrid[0:80, 0:200].astype(float)
    truth = [(40.2, 6.3), (9.6, 100.4), (40.0, 150.0)]  # cut on the left, at the top; inside
    img = 0.05 + sum(_lit_bead(fy, fx, y, x) - 0.05 for y, x in truth)
    img = gaussian_filter(img, 1.0).astype(np.float32)
    ys = np.array([t[0] for t in truth]) + np.array([0.6, -0.5, 0.4])
    xs = np.array([t[1] for t in truth]) + np.array([-0.4, 0.7, -0.6])
    _, _, ok_full = align_centres(img, ys, xs, tab, steps=8, robust=True)
    assert ok_full.tolist() == [False, False, True]  # the whole box: only the inner bead
    a = align_centres_cut(img, ys, xs, tab, min_inside=0.6)
    b = align_centres_robust_py(img, ys, xs, tab, min_inside=0.6)
    for u, v in zip(a, b, strict=True):
        np.testing.assert_allclose(u, v, rtol=0, atol=1e-9)
    assert a[2].all()
    err = np.hypot(a[0] - [t[0] for t in truth], a[1] - [t[1] for t in truth])
    assert err.max() < 0.1, err  # px
    # too little of it inside: refused
    assert not align_centres_cut(img, ys[:1], xs[:1], tab, min_inside=0.999)[2][0]


def test_scale_offset_finds_the_offset_common_to_both_sizes():
    from scipy.ndimage import gaussian_filter

    from shearseg.imaging.detect.outline import scale_offset

    def pair(beta_s, beta_l):
        # templates of one lit sphere at two sizes, each middle off its centre by beta, px
        hs, hl = 19, 37
        ys, xs = np.mgrid[-hs:hs + 1, -hs:hs + 1].astype(float)
        yl, xl = np.mgrid[-hl:hl + 1, -hl:hl + 1].astype(float)
        ts = _lit_bead(ys, xs, -beta_s[0], -beta_s[1], r=15.0)
        tl = _lit_bead(yl, xl, -beta_l[0], -beta_l[1], r=30.0)
        return gaussian_filter(ts, 0.7), gaussian_filter(tl, 0.7)

    # the same number of pixels for both (what blur does to an outline): found
    ay, ax, resid = scale_offset(*pair((0.8, -0.5), (0.8, -0.5)), 15.0, 30.0)
    assert abs(ay - 0.8) < 0.08 and abs(ax + 0.5) < 0.08 and resid < 0.01, (ay, ax, resid)
    # an offset that scales with the radius (what the shading does) is invisible to it
    ay, ax, _ = scale_offset(*pair((0.5, 0.5), (1.0, 1.0)), 15.0, 30.0)
    assert abs(ay) < 0.08 and abs(ax) < 0.08, (ay, ax)


def _lenses(shape, centres, r, ss=2, bg=0.9, rim=0.15, peak=0.85):
    """Backlit glass lenses (a bright Gaussian centre, 0.35 r, in a dark disc) on a bright
    background, pixel-averaged; ``centres`` (y, x) px."""
    sub = (np.arange(ss) + 0.5) / ss - 0.5
    yy = (np.arange(shape[0])[:, None] + sub[None, :]).ravel()[:, None]
    xx = (np.arange(shape[1])[:, None] + sub[None, :]).ravel()[None, :]
    img = np.full((yy.size, xx.size), bg)
    for y, x in centres:
        rho = np.hypot(yy - y, xx - x)
        lens = rim + (peak - rim) * np.exp(-0.5 * np.minimum((rho / (0.35 * r)) ** 2, 200.0))
        img = np.where(rho <= r, lens, img)
    return img.reshape(shape[0], ss, shape[1], ss).mean(axis=(1, 3)).astype(np.float32)


def _lens_appearance(d_s, d_l):
    t = {}
    for s, d in (("S", d_s), ("L", d_l)):
        h = int(d) + 2
        t[s] = _lenses((2 * h + 1, 2 * h + 1), [(h, h)], d / 2)
    return Appearance(d_s, d_l, t, {"S": 1, "L": 1}, {"S": d_s / 2, "L": d_l / 2},
                      {"S": 50, "L": 50}, {"S": "learned", "L": "learned"}, "lenses")


def test_the_gap_between_three_beads_is_screened_out_by_its_face():
    # touching lenses on a triangular lattice: the bright gaps between them, ringed by their
    # dark rims, look like a lens by their surround; by their face they do not
    d_s, d_l = 24.0, 48.0
    beads = [(40.0 + 0.5 * np.sqrt(3) * d_s * i, 40.0 + d_s * j + 0.5 * d_s * (i % 2))
             for i in range(4) for j in range(6)]
    shape = (160, 220)
    img = _lenses(shape, beads, d_s / 2)
    det = Detector(d_s, d_l, shape, appearance=_lens_appearance(d_s, d_l))
    b = np.array(beads)
    # rows of 6 (odd rows shifted by d / 2): (row, j), (row, j + 1) and the bead below them
    gaps = np.array([b[[6 * r + j, 6 * r + j + 1, 6 * (r + 1) + j + r % 2]].mean(axis=0)
                     for r in range(3) for j in range(5)])
    # every gap is the centroid of three touching beads, d / sqrt(3) from each
    dist = cKDTree(b).query(gaps, k=3)[0]
    np.testing.assert_allclose(dist, d_s / np.sqrt(3), atol=1e-9)
    y = np.r_[b[:, 0], gaps[:, 0]]
    x = np.r_[b[:, 1], gaps[:, 1]]
    kept = det._screen_faces(img, {"S": (x, y, np.ones(x.size)),
                                   "L": (np.empty(0), np.empty(0), np.empty(0))})
    xs, ys, _ = kept["S"]
    assert xs.size == len(beads)  # every bead, no gap
    assert cKDTree(b).query(np.c_[ys, xs])[0].max() < 1e-9
    # the whole detector: every detection is a small bead, none is at a gap
    f = det.detect(img)
    assert len(f) >= len(beads) // 2 and (f["size"] == "S").all()
    assert cKDTree(b).query(np.c_[f.y_px, f.x_px])[0].max() < 0.5
    # where the faces differ from bead to bead (fringes, texture), the face is no signature
    # and nothing is screened out by it
    rng = np.random.default_rng(3)
    textured = img + (0.3 * rng.standard_normal(img.shape)).astype(np.float32)
    kept = det._screen_faces(textured, {"S": (x, y, np.ones(x.size)),
                                        "L": (np.empty(0), np.empty(0), np.empty(0))})
    assert kept["S"][0].size == x.size


def test_two_small_detections_too_close_for_two_beads_do_not_make_a_large_one_a_pair():
    # inside a large detection, two better-scoring small ones 16 px apart (d_S = 24 px: their
    # outlines would overlap by a third) are the texture of one bead; 24 px apart, two beads
    d_s, d_l = 24.0, 48.0
    shape = (200, 200)
    img = np.random.default_rng(5).normal(0.5, 0.01, shape).astype(np.float32)
    det = Detector(d_s, d_l, shape, appearance=_lens_appearance(d_s, d_l))
    large = (np.array([100.0]), np.array([100.0]), np.array([0.55]))
    for sep, kept in ((16.0, 1), (24.0, 0)):
        small = (np.array([100.0 - sep / 2, 100.0 + sep / 2]), np.array([100.0, 100.0]),
                 np.array([0.6, 0.6]))  # better, not clearly (each alone is no rival)
        lg, sm = det._compete(large, small, img)
        assert lg[0].size == kept
        assert sm[0].size == 2 - 2 * kept  # the lobes inside the accepted large bead go
        det.learning = True  # the learning's rules: any two make a pair
        assert det._compete(large, small, img)[0][0].size == 0
        det.learning = False


def test_the_silhouette_is_found_where_the_outline_along_rays_is_led_astray_by_the_lamp():
    # beads lit from one side whose unlit side is as dark as the gap, each before its own
    # surround (other beads behind, other gaps): the patches agree on the bead only
    from scipy.ndimage import gaussian_filter

    from shearseg.imaging.detect.outline import outline_centres
    from shearseg.imaging.detect.stack import _silhouette

    rng = np.random.default_rng(21)
    h, r, c0 = 22, 15.0, (0.7, -1.3)
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1].astype(float)
    bead = _lit_bead(yy, xx, *c0, r=r) - 0.05
    inside = np.hypot(yy - c0[0], xx - c0[1]) < r
    stack = []
    for _ in range(150):
        surround = 0.05 + 0.25 * gaussian_filter(rng.random(yy.shape), 2.0) ** 2 * 8
        img = np.where(inside, rng.uniform(0.7, 1.3) * bead + 0.05, surround)
        stack.append(gaussian_filter(img, 1.0) + rng.normal(0, 0.005, yy.shape))
    stack = np.array(stack, np.float32)
    dy, dx, _r = _silhouette(stack, r)
    assert abs(dy - c0[0]) < 0.15 and abs(dx - c0[1]) < 0.15, (dy, dx)
    # the outline of the mean bead along rays is off by more than a pixel, towards the lamp
    mean = np.median(stack, axis=0)
    oy, ox, _ = outline_centres(mean, np.array([float(h)]), np.array([float(h)]), r, 1)
    assert np.hypot(oy[0] - h - c0[0], ox[0] - h - c0[1]) > 1.0, (oy, ox)
    # a surround as uniform as the bead (a monolayer on a plain background) shows nothing
    plain = np.array([gaussian_filter(np.where(inside, bead + 0.05, 0.05), 1.0)
                      + rng.normal(0, 0.005, yy.shape) for _ in range(50)], np.float32)
    assert _silhouette(plain, r) is None


def test_lit_beads_are_centred_on_where_their_patches_start_to_disagree():
    # lit glass in a packing: beyond a bead's unlit side the gap shows its neighbours' and the
    # beads behind's lit faces, more of them further out, so the patches' spread there keeps
    # rising past the silhouette and each ray's half-step lies further out: the spread's
    # centre moves away from the lamp. The fraction of patches that disagree saturates there.
    from scipy.ndimage import gaussian_filter

    from shearseg.imaging.detect.stack import _lit_silhouette, _silhouette

    rng = np.random.default_rng(5)
    h, r, c0 = 22, 15.0, (0.4, -0.6)
    big = h + 6  # drawn wider, blurred, then cut: no border in the blur
    yy, xx = np.mgrid[-big:big + 1, -big:big + 1].astype(float)
    rho = np.hypot(yy, xx)
    # the lamp lights the beads from +x, +y (_lit_bead)
    unlit = np.clip(-(0.83 * xx + 0.55 * yy) / np.maximum(rho, 1.0), 0.0, 1.0)
    behind = 0.15 + 0.3 * unlit * np.clip((rho - r) / 6.0, 0.0, 1.0)
    own = np.hypot(yy - c0[0], xx - c0[1]) - r
    stack = []
    for _ in range(120):
        img = 0.05 + behind * (1 + np.tanh(30 * (gaussian_filter(rng.random(yy.shape), 2.5)
                                                  - 0.5)))
        masked = np.zeros(yy.shape, bool)
        for t in rng.uniform(0, 2 * np.pi, 3):  # touching neighbours, lit by the same lamp
            dist = 2 * r + rng.uniform(-1.0, 3.0)
            ny, nx = c0[0] + dist * np.sin(t), c0[1] + dist * np.cos(t)
            img = np.where(np.hypot(yy - ny, xx - nx) < r, _lit_bead(yy, xx, ny, nx, r), img)
            nb = np.hypot(yy - ny, xx - nx) - (r + 2.0)  # masked as _LIT_MASK_PX does
            masked |= (nb < own) & (nb < 1.5)
        img = np.where(own < 0, _lit_bead(yy, xx, *c0, r=r), img)
        # vignetting and the lamp's distance: each bead's own gain
        img = rng.uniform(0.6, 1.4) * gaussian_filter(img, 1.5) + rng.normal(0, 0.01, yy.shape)
        img[masked] = np.nan
        stack.append(img[6:-6, 6:-6])
    stack = np.array(stack, np.float32)
    dy, dx, _r = _lit_silhouette(stack, r)
    assert abs(dy - c0[0]) < 0.2 and abs(dx - c0[1]) < 0.2, (dy, dx)
    # each ray's half-step of the spread: 0.5-0.7 px away from the lamp
    sy, sx, _r = _silhouette(stack, r)
    assert sy - c0[0] < -0.25 and sx - c0[1] < -0.25, (sy, sx)


def test_lit_beads_are_centred_where_their_own_step_to_the_surround_is_half_way():
    # lit from +x: beyond the lit edge most patches differ from the mean bead a little (the
    # gap darker than the edge); beyond the unlit edge, as dark as the gap, most agree and a
    # few differ by much (a lit bead behind). A count of the patches that disagree crosses
    # its level further out on the unlit side; each patch's own step is half-way at the
    # silhouette on both (outline.step_centre)
    from scipy.ndimage import gaussian_filter

    from shearseg.imaging.detect.outline import silhouette_centre
    from shearseg.imaging.detect.stack import (
        _DISAGREE_CONTRAST,
        _DISAGREE_FLOOR,
        _disagreement_map,
        _lit_silhouette,
        _nanmedian0,
    )

    rng = np.random.default_rng(1)
    h, r, c0 = 22, 15.0, (0.4, -0.6)
    big = h + 6  # drawn wider, blurred, then cut: no border in the blur
    yy, xx = np.mgrid[-big:big + 1, -big:big + 1].astype(float)
    own = np.hypot(yy - c0[0], xx - c0[1]) - r
    bead = 0.35 + 0.3 * (xx - c0[1]) / r
    stack = []
    for _ in range(150):
        a_lit = rng.choice([-1, 1]) * rng.uniform(0.05, 0.15)
        a_unlit = 0.0 if rng.random() < 0.6 else rng.uniform(0.3, 0.6)
        img = np.where(own < 0, bead, 0.05 + np.where(xx > c0[1], a_lit, a_unlit))
        stack.append((gaussian_filter(img, 1.5) + rng.normal(0, 0.01, yy.shape))[6:-6, 6:-6])
    stack = np.array(stack, np.float32)
    dy, dx, _r = _lit_silhouette(stack, r)
    assert abs(dy - c0[0]) < 0.2 and abs(dx - c0[1]) < 0.2, (dy, dx)
    # the count alone: 0.6-0.8 px towards the lamp
    frac = _disagreement_map(stack, _nanmedian0(stack), r) + _DISAGREE_FLOOR
    fy, fx, _r = silhouette_centre(frac, r, min_contrast=_DISAGREE_CONTRAST)
    assert fx - c0[1] > 0.4, (fy, fx)


def test_step_centre_needs_residuals_wide_enough_and_a_step():
    from shearseg.imaging.detect.outline import step_centre

    with pytest.raises(ValueError, match="1.3 r_px"):
        step_centre(np.zeros((5, 31, 31)), 15.0, 1.0)
    rng = np.random.default_rng(0)
    assert step_centre(rng.normal(0, 0.01, (20, 45, 45)), 15.0, 1.0) is None  # noise only
    assert step_centre(np.full((20, 45, 45), np.nan), 15.0, 1.0) is None


def test_beads_next_to_the_plate_are_not_inside_the_packing():
    from shearseg.imaging.detect.stack import _surrounded

    # a square lattice of beads 30 px apart above a plate at y = 200 (no beads below it)
    gy, gx = np.mgrid[15:200:30, 15:600:30].astype(float)
    y, x = gy.ravel(), gx.ravel()
    ok = _surrounded(y, x, y, x, 45.0, 22.5, (260, 600))
    bottom = y == y.max()
    assert not ok[bottom].any()  # the plate, not the frame, is below them
    assert ok[~bottom].all()  # the top row and the side columns: the frame's edge is there
    # with the frame's edge just below, the bottom row is inside again
    assert _surrounded(y, x, y, x, 45.0, 22.5, (200, 600)).all()


def test_how_each_template_was_centred_is_stored_and_reported(dense, tmp_path):
    exp, frames = dense
    app = learn_appearance(frames, exp.d_small_px, exp.d_large_px)
    # the project's own renderer: lit from one side, on a plain gap (no silhouette to see)
    assert app.centred_on == {"S": "outline, scale match", "L": "outline, scale match"}
    assert "centred on its outline and the scale match" in app.report()
    back = load_appearance(app.save(tmp_path / "t.npz"))
    assert back.centred_on == app.centred_on
    assert app.to_dict()["centred_on"] == app.centred_on


def test_the_gap_that_beads_ring_is_no_bead():
    # issue 11: the gap between three beads is never a bead. Backlit glass: a bright gap
    # between dark rims looks like a small lens and scored 0.62-0.80, as the beads round it
    # (0.65-0.83); its outline overlaps theirs by 30-38 % of d_S, while beads of a front layer
    # overlap by at most 9 % (the render3d truths)
    from shearseg.imaging.detect.screening import _not_ringed

    r_s, r_l = 15.0, 30.0
    # three small beads touching (centres 2 r_s apart) round a gap at the origin, 17.3 px
    # from each; a chain of touching beads elsewhere, each with two neighbours
    ang = np.deg2rad([90.0, 210.0, 330.0])
    ring_x, ring_y = 17.32 * np.cos(ang), 17.32 * np.sin(ang)
    chain_x = 200.0 + 2 * r_s * np.arange(4)
    x = np.r_[0.0, ring_x, chain_x]
    y = np.r_[0.0, ring_y, np.zeros(4)]
    score = np.r_[0.9, 0.7, 0.7, 0.7, np.full(4, 0.8)]  # the gap scores best
    empty = (np.empty(0), np.empty(0), np.empty(0))
    kx, ky, ks = _not_ringed((x, y, score), empty, r_s, r_l)
    np.testing.assert_array_equal(kx, x[1:])  # the gap alone goes
    np.testing.assert_array_equal(ks, score[1:])
    # a bead touching three others is a bead
    x3 = np.r_[0.0, 2 * r_s * np.cos(ang)]
    y3 = np.r_[0.0, 2 * r_s * np.sin(ang)]
    assert _not_ringed((x3, y3, np.full(4, 0.8)), empty, r_s, r_l)[0].size == 4
    # two small beads and a large one ring a gap: it goes; of a bead between two gap
    # detections (two overlaps, not three) nothing goes
    gx, gy = np.array([0.0, -12.0, 12.0]), np.array([0.0, 15.0, 15.0])  # 19.2 px apart
    lx, ly = np.array([0.0]), np.array([-33.0])  # overlaps the gap by 12 px
    kept = _not_ringed((gx, gy, np.full(3, 0.8)), (lx, ly, np.array([0.9])), r_s, r_l)
    np.testing.assert_array_equal(kept[0], gx[1:])
    kept = _not_ringed((gx, gy, np.full(3, 0.8)), empty, r_s, r_l)
    assert kept[0].size == 3
    assert _not_ringed(empty, (lx, ly, np.array([0.9])), r_s, r_l)[0].size == 0


def test_not_ringed_is_its_readable_reference(rng):
    # the compiled neighbours' pairs give the cKDTree's: random packings, dense enough that
    # gaps are ringed, and one so dense that a detection has more neighbours than it looks at
    from shearseg.imaging.detect.screening import _RING_NEIGHBOURS, _not_ringed, _not_ringed_py

    r_s, r_l = 15.0, 30.0
    for trial in range(60):
        n_s, n_l = int(rng.integers(0, 120)), int(rng.integers(0, 30))
        side = 400.0 if trial % 6 else 60.0  # (60 px: >= _RING_NEIGHBOURS within reach)
        small = (rng.uniform(0, side, n_s), rng.uniform(0, side / 2, n_s),
                 rng.uniform(0.5, 1.0, n_s))
        large = (rng.uniform(0, side, n_l), rng.uniform(0, side / 2, n_l),
                 rng.uniform(0.5, 1.0, n_l))
        got = _not_ringed(small, large, r_s, r_l)
        want = _not_ringed_py(small, large, r_s, r_l)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(a, b)
    assert _RING_NEIGHBOURS >= 10


def test_a_lens_inside_a_dark_rim_is_not_warned_when_the_rim_ends_at_the_diameter():
    # a glass sphere in backlight: a bright lens inside a dark rim on a bright gap; its outline
    # (where the lens's fall ends) measures 27-28 % small, and before this was warned on every
    # backlit glass movie ("the outline of these beads measures d = 21.8 px (-27 %)")
    from scipy import ndimage

    from shearseg.imaging.detect.learn import _check, _rim_far_side_px
    from shearseg.imaging.detect.templates import Appearance

    def lens(r, rim=True):
        h = int(r * 1.2) + 4
        rho = np.hypot(*np.mgrid[-h:h + 1, -h:h + 1])
        face = 0.1 + 0.75 * np.clip(1 - rho / (0.75 * r), 0, 1) ** 1.5
        gap = 0.35 if rim else 0.1  # no rim: the face falls to the surround and stays there
        return ndimage.gaussian_filter(np.where(rho <= r, face, gap), 1.0).astype(np.float32)

    t = {"S": lens(15.0), "L": lens(30.0)}
    assert _rim_far_side_px(t["S"], 15.0, 1, 10.9) == pytest.approx(15.0, abs=1.0)
    assert _rim_far_side_px(t["L"], 30.0, 1, 21.4) == pytest.approx(30.0, abs=1.0)
    app = Appearance(30.0, 60.0, t, {"S": 1, "L": 1}, {"S": 10.9, "L": 21.4},
                     {"S": 300, "L": 100}, {"S": "learned", "L": "learned"})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _check(app, {"S": 500, "L": 100}, 6, None, {"S": 28.3, "L": 58.4})
    # the silhouette not seen, or far off: warned as before
    with pytest.warns(UserWarning, match="d_small_px = 30: the outline"):
        _check(app, {"S": 500, "L": 100}, 6, None, {"S": math.nan, "L": 58.4})
    # no rim round the outline (a face falling to a dark surround): warned
    plain = Appearance(30.0, 60.0, {"S": lens(15.0, False), "L": lens(30.0, False)},
                       {"S": 1, "L": 1}, {"S": 10.9, "L": 21.4}, {"S": 300, "L": 100},
                       {"S": "learned", "L": "learned"})
    assert math.isnan(_rim_far_side_px(plain.templates["S"], 15.0, 1, 10.9))
    with pytest.warns(UserWarning) as rec:
        _check(plain, {"S": 500, "L": 100}, 6, None, {"S": 28.3, "L": 58.4})
    assert len(rec) == 2


def test_a_large_detection_cut_by_the_border_loses_to_a_whole_front_bead():
    # d_S = 30, d_L = 66 px: a small detection 36 px from a large one overlaps it by 12 px
    # (0.4 d_S), more than a front bead can, and normally goes; but where the large one's
    # centre lies 4 px from the border (a cut disc), the whole small one that scores better
    # is the bead, and the large detection goes
    d_s, d_l = 30.0, 66.0
    shape = (200, 300)
    img = np.random.default_rng(7).normal(0.5, 0.01, shape).astype(np.float32)
    det = Detector(d_s, d_l, shape, appearance=_lens_appearance(d_s, d_l))
    for y_large, y_small, cut in ((4.0, 40.0, True), (60.0, 96.0, False)):
        large = (np.array([150.0]), np.array([y_large]), np.array([0.6]))
        small = (np.array([150.0]), np.array([y_small]), np.array([0.8]))
        (lx, _, _), (sx, sy, _) = det._compete(large, small, img)
        assert (lx.size, sx.size) == ((0, 1) if cut else (1, 0))
        # a worse-scoring small one does not win over the cut disc
        (lx, _, _), (sx, _, _) = det._compete(large, (small[0], small[1], np.array([0.5])), img)
        assert (lx.size, sx.size) == (1, 0)
    # a small detection overlapping another small one by more than a quarter of d_S (20 px
    # apart) is a gap they ring, no front bead: the cut large detection stays
    large = (np.array([150.0]), np.array([4.0]), np.array([0.6]))
    small = (np.array([150.0, 170.0]), np.array([40.0, 40.0]), np.array([0.8, 0.7]))
    (lx, _, _), (sx, _, _) = det._compete(large, small, img)
    assert lx.size == 1 and sx.tolist() == [170.0]


def test_a_small_bead_on_a_large_detection_makes_it_a_bead_behind():
    # d_S = 30, d_L = 60 px. A front small bead's centre lies at least 2 sqrt(r_S r_L) = 42 px
    # from a front large bead's; a small detection 26 px from a large one, scoring better,
    # has its centre inside the large outline and its disc across it: it is neither the
    # large bead's highlight (inside its disc) nor a bead behind it (whose centre would be
    # hidden), so the small bead is in front and the large detection is a bead behind it
    d_s, d_l = 30.0, 60.0
    shape = (200, 300)
    img = np.random.default_rng(8).normal(0.5, 0.01, shape).astype(np.float32)
    det = Detector(d_s, d_l, shape, appearance=_lens_appearance(d_s, d_l))
    large = (np.array([150.0]), np.array([100.0]), np.array([0.65]))
    # (10 px: inside its disc, scoring better but by less than the same-place margin; 20 px:
    # its disc mostly inside the large one, where a low lamp puts a sphere's highlight)
    for dist, score, kept in ((26.0, 0.8, False), (23.0, 0.8, False), (26.0, 0.6, True),
                              (10.0, 0.7, True), (20.0, 0.8, True), (33.0, 0.8, True)):
        small = (np.array([150.0 + dist]), np.array([100.0]), np.array([score]))
        (lx, _, _), (sx, _, _) = det._compete(large, small, img)
        # kept: the large one stays and the small one inside it goes (its highlight, its
        # texture, or a bead behind it); else the small bead stays and the large one goes
        assert (lx.size, sx.size) == ((1, 0) if kept else (0, 1)), (dist, score)
    # not while learning (the templates are not yet right), nor where both sizes are scored
    # on their outline (fringed discs: the lobes of a fringe)
    small = (np.array([176.0]), np.array([100.0]), np.array([0.8]))
    det.learning = True
    assert det._compete(large, small, img)[0][0].size == 1
    det.learning = False
    assert det._compete(large, small, img, outline=True)[0][0].size == 1


def test_light_in_one_direction_of_a_lens_face_is_the_gap_between_beads():
    # backlit glass: the gap between beads, bright and ringed by their dark rims, matches a
    # lens on the whole (face correlation 0.85 and more on render3d) but the light through it
    # runs out between two neighbours, where a bead's face is dark all round
    from shearseg.imaging.detect.faces import _bright_sectors, _lit_round_rim

    d_s, d_l = 24.0, 48.0
    r = d_s / 2
    shape = (160, 260)
    beads = [(40.0 + 40.0 * i, 40.0 + 40.0 * j) for i in range(3) for j in range(6)]
    img = _lenses(shape, beads, r)
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    # a channel of light 3 px wide from 0.5 r out beyond the outline, to the right of bead 7
    y7, x7 = beads[7]
    channel = (np.abs(yy - y7) < 1.5) & (xx - x7 > 0.5 * r) & (xx - x7 < 1.5 * r)
    img = np.where(channel, np.float32(0.7), img)
    # ... and a bead darkened on one side (a neighbour's shadow over it): no light there
    y9, x9 = beads[9]
    img = np.where((np.hypot(yy - y9, xx - x9) < r) & (xx - x9 > 0.4 * r),
                   np.float32(0.1), img)
    det = Detector(d_s, d_l, shape, appearance=_lens_appearance(d_s, d_l))
    assert det._lit_round
    f = det._filters["S"]
    b = np.array(beads)
    iy, ix = b[:, 0].astype(np.int64), b[:, 1].astype(np.int64)
    bright = _bright_sectors(img, iy, ix, (f.disc_dy, f.disc_dx, f.disc_val), 0.8 * r, r)
    assert bright[7] > 0.3 and np.delete(bright, 7).max() < 0.1, bright
    found = {"S": (b[:, 1], b[:, 0], np.ones(len(beads))),
             "L": (np.empty(0), np.empty(0), np.empty(0))}
    kept = det._screen_faces(img, found)["S"]
    assert kept[0].size == len(beads) - 1 and x7 not in kept[0][kept[1] == y7]
    # its face alone passes: without the sectors, every detection is kept
    det._lit_round = False
    assert det._screen_faces(img, found)["S"][0].size == len(beads)
    # the rule is for bright faces in dark rims with light round them only
    h = 30
    rho = np.hypot(*np.mgrid[-h:h + 1, -h:h + 1])
    lit = np.where(rho <= 12, 0.8 - 0.5 * (rho / 12) ** 2, 0.1)  # front-lit, on dark gaps
    dark = np.where(rho <= 12, 0.1, 0.9)  # an opaque bead in backlight
    ring = np.where(np.abs(rho - 10) < 2, 0.8, 0.1)  # dark field: a bright rim
    assert _lit_round_rim(_lens_appearance(d_s, d_l).templates["S"], r)
    assert not any(_lit_round_rim(t, r) for t in (lit, dark, ring))


def test_small_detections_on_a_large_face_are_those_compete_drops_wherever_they_align():
    det = Detector(30.0, 60.0, (300, 300))
    f = det._filters["S"]
    lim = det._small_in_large_px()  # 37.5 px
    shift = max(1.5, 0.15 * f.d_px)  # 4.5 px: the most an alignment moves a centre
    large = (np.array([100.0, 220.0]), np.array([100.0, 100.0]), np.array([0.8, 0.8]))

    def on_face(x, y, s):
        return det._on_large_face(np.asarray(y, float), np.asarray(x, float),
                                  np.asarray(s, float), large, f)

    # on the face, scoring no better: dropped wherever it aligns; at the limit less the shift,
    # it may align out of the large bead and stay
    np.testing.assert_array_equal(on_face([102.0, 100.0 + lim - shift - 0.1,
                                           100.0 + lim - shift + 0.1], [100.0] * 3, [0.6] * 3),
                                  [True, True, False])
    # one that scores better may take the large one's place (_compete): it stays, and so does
    # any other small detection on that large bead, which may then be no large bead at all
    np.testing.assert_array_equal(on_face([102.0, 90.0], [100.0, 100.0], [0.9, 0.6]),
                                  [False, False])
    # ... while the other large bead, which nothing outscores, still holds its face
    np.testing.assert_array_equal(on_face([102.0, 222.0], [100.0, 100.0], [0.9, 0.6]),
                                  [False, True])
    # a large bead with more small detections about it than _compete's rules look at: those
    # lists would change without the one on its face
    ring = 100.0 + 38.0 * np.exp(2j * np.pi * np.arange(8) / 8)
    np.testing.assert_array_equal(on_face(np.r_[102.0, ring.real], np.r_[100.0, 100.0 + ring.imag],
                                          [0.6] * 9)[0], False)
    # near a large bead cut by the frame's border, whose rival small ones must overlap no
    # other small detection
    cut = (np.array([10.0, 75.0]), np.array([150.0, 150.0]), np.array([0.8, 0.8]))
    np.testing.assert_array_equal(det._on_large_face(np.array([150.0, 150.0]),
                                                     np.array([77.0, 10.0]),
                                                     np.array([0.6, 0.6]), cut, f),
                                  [False, False])
    np.testing.assert_array_equal(det._on_large_face(np.array([150.0]), np.array([102.0]),
                                                     np.array([0.6]), (cut[0] + 90.0, *cut[1:]),
                                                     f), [True])


def test_small_detections_on_a_large_face_go_unaligned_with_the_same_result(dense, monkeypatch):
    exp, frames = dense
    app = learn_appearance(frames, exp.d_small_px, exp.d_large_px)
    det = Detector(exp.d_small_px, exp.d_large_px, exp.shape, appearance=app)
    found = []
    rule = Detector._on_large_face

    def spy(self, *args):
        out = rule(self, *args)
        found.append(int(out.sum()))
        return out

    monkeypatch.setattr(Detector, "_on_large_face", spy)
    fast = det.detect(frames[0])
    # a small candidate on most large beads' faces (their highlight)
    assert found and found[0] > 0.5 * int((fast["size"] == "L").sum())
    monkeypatch.setattr(Detector, "_on_large_face",
                        lambda self, y, *args: np.zeros(y.size, bool))
    pd.testing.assert_frame_equal(fast, det.detect(frames[0]))
