"""Detection on images of the independent renderer (benchmarks/render3d), and the outline.

Small frames (240 x 640 px) of two families, so the tests stay fast: front-lit glass spheres
(the paper's setup; the large beads used to be found as small ones) and dark-field rings (the
polarity used to depend on the number of learning frames). Numbers in the comments are
measured; the full-size runs are in docs/validation.md.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from render3d import render_family  # noqa: E402
from validate_detect import score_frame  # noqa: E402

from shearseg.imaging.detect import detect_frames, estimate_diameters  # noqa: E402
from shearseg.imaging.detect.learn import _outline_refine  # noqa: E402
from shearseg.imaging.detect.outline import outline_centres  # noqa: E402

SHAPE = (240, 640)  # px
D_S, D_L = 30.0, 60.0  # px (render3d's families)


def _run(family: str, n_learn: int):
    data = list(render_family(family, 2, shape=SHAPE))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        res = detect_frames([img for img, _t in data[:n_learn]], D_S, D_L, progress=False)
    det = res.features[res.features.frame == 0]
    return res, score_frame(data[0][1], det, 0.3 * D_S, SHAPE, 0.5 * D_S)


@pytest.fixture(scope="module")
def glass():
    return _run("glass", 2)


def test_glass_large_beads_are_found_as_large(glass):
    # before: every large bead was found as a small one (recall L = 0, confusion 1.0)
    res, sc = glass
    assert res.appearance.polarity == {"S": 1, "L": 1}  # brighter than the gaps
    assert res.appearance.method == {"S": "learned", "L": "learned"}
    s, big = sc.sizes["S"], sc.sizes["L"]
    assert s.tp / s.n_truth >= 0.97  # measured 67 / 67
    assert s.tp / s.n_det >= 0.85  # measured 0.89 (beads behind the window, partly seen)
    assert big.tp / big.n_truth >= 0.9  # measured 14 / 14
    assert big.confused <= 1  # measured 0
    assert big.tp / big.n_det >= 0.99  # no small bead is called large


@pytest.mark.parametrize("n_learn", [1, 2])
def test_rings_learning_does_not_depend_on_the_number_of_frames(n_learn):
    # a bright rim round a dark interior: learned as dark beads (the rim's inner side is the
    # outline) with one or two learning frames alike; before, the polarity followed the sign
    # of each frame's coherence vote and the large rings were never found
    res, sc = _run("rings", n_learn)
    assert res.appearance.polarity["L"] == -1
    big = sc.sizes["L"]
    assert big.tp == big.n_truth and big.n_det == big.n_truth  # measured 12 / 12
    assert np.sqrt(big.sq_err_px2 / big.matched) < 1.0  # px; measured 0.73


def test_a_low_lamp_does_not_pull_the_centres_towards_it():
    # glass lit from 60 deg: the far side of each sphere is as dark as the gaps, and the
    # outline along rays put the centres 2.6 px (small) and 4.9 px (large) towards the lamp
    # on these frames; the silhouette (where the beads' patches stop agreeing) does not move
    # with the lamp: measured 0.15 / 0.40 px
    data = list(render_family("glass_lamp60", 3, shape=SHAPE))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        res = detect_frames([img for img, _t in data], D_S, D_L, progress=False)
    for k, (_img, truth) in enumerate(data):
        sc = score_frame(truth, res.features[res.features.frame == k], 0.3 * D_S, SHAPE,
                         0.5 * D_S)
        for s, rms_max in (("S", 0.3), ("L", 0.6)):
            c = sc.sizes[s]
            assert c.tp == c.n_truth == c.n_det, (k, s, c)
            assert np.sqrt(c.sq_err_px2 / c.matched) <= rms_max, (k, s, c)  # px


def test_a_diameter_given_20_percent_small_is_warned_by_the_silhouette():
    # lit glass: its outline measures 16 % small whatever the diameter given (the lighting),
    # so only the silhouette can tell (measured d = 27.9 and 57.5 px for 24 and 48 given)
    data = list(render_family("glass", 2, shape=SHAPE))
    with pytest.warns(UserWarning, match="silhouette of these beads measures") as rec:
        detect_frames([img for img, _t in data], 0.8 * D_S, 0.8 * D_L, progress=False)
    assert any("d_small_px = 24" in str(w.message) for w in rec)


@pytest.mark.parametrize("family", ["glass", "backlit_glass", "backlit"])
def test_estimated_diameters_are_the_contact_distances(family):
    # the outline as the bootstrap sees it is 16 % small for lit glass and 25 % for a lens's
    # bright centre, so the old scan of outline scales said 24 / 38 px for glass (30 / 60);
    # the contact distance of the packing does not depend on the look. Measured: glass
    # 29.9 / 60.0, backlit glass 29.9 / 60.1, backlit 29.4 / 60.0 px (before the front beads'
    # contact distance re-measured on the trial nearest it: 29.2 / 60.2, 28.9 / 59.9,
    # 29.3 / 59.9)
    img, _truth = next(iter(render_family(family, 1, shape=SHAPE)))
    est = estimate_diameters(img)
    assert len(est.diameters_px) == 2, est.report()
    assert abs(est.diameters_px[0] / D_S - 1) < 0.03, est.report()
    assert abs(est.diameters_px[1] / D_L - 1) < 0.03, est.report()
    assert est.from_contacts == (True, True)
    assert all(0 <= c <= 1 for _ds, _dl, c in est.trials)


# --- the outline and the refinement carry no axis preference ------------------------------


def _lit_sphere(shape, cy, cx, r, lamp=(0.5, 0.4), gap=0.2):
    """A Lambertian sphere (0.1 unlit) lit from one side with a highlight, on a gap, px."""
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    u, v = (xx - cx) / r, (yy - cy) / r
    inside = u * u + v * v < 1
    nz = np.sqrt(np.clip(1 - u * u - v * v, 0, None))
    lz = np.sqrt(1 - lamp[0] ** 2 - lamp[1] ** 2)
    shade = np.clip(u * lamp[0] + v * lamp[1] + nz * lz, 0, None)
    spot = np.exp(-np.minimum(((u - 0.5 * lamp[0]) ** 2 + (v - 0.5 * lamp[1]) ** 2) / 0.01, 50))
    return np.where(inside, 0.1 + 0.6 * shade + 0.3 * spot, gap).astype(np.float32)


def test_outline_centre_of_a_lit_sphere_ignores_the_highlight():
    # lamp 15 deg off the camera axis, highlight 2.5 px off centre, the gap darker than the
    # limb all round
    img = _lit_sphere((120, 120), 60.3, 57.8, 25.0, lamp=(0.2, 0.15), gap=0.03)
    cy, cx, r = outline_centres(img, np.array([62.0]), np.array([56.0]), 25.0, 1)
    assert abs(cy[0] - 60.3) < 0.3 and abs(cx[0] - 57.8) < 0.3, (cy, cx)
    assert r[0] == pytest.approx(25.0, abs=1.5)  # the fall ends just outside: measured 26.3


def test_outline_centre_of_a_sphere_lit_from_the_side_is_pulled_to_the_lamp():
    # known limit (docs/detection.md): lamp 40 deg off axis, the far side of the face is in
    # shadow, darker than the gap (0.1 against 0.2), and its outline is lost; the centre moves
    # towards the lamp (measured 2.2 px in x, 1.8 px in y for the lamp at (0.5, 0.4)). The
    # rendered glass families show the same (1.8-2.4 px)
    img = _lit_sphere((120, 120), 60.3, 57.8, 25.0, lamp=(0.5, 0.4))
    cy, cx, _r = outline_centres(img, np.array([62.0]), np.array([56.0]), 25.0, 1)
    assert 0.5 < cx[0] - 57.8 < 3.0 and 0.5 < cy[0] - 60.3 < 3.0, (cy, cx)


def test_outline_and_ring_refinement_mirror_and_transpose_exactly():
    # the hydrogel x/y scatter (1.09 / 0.51 px) was the image's (hexagonal rows along x, MPEG
    # blocks): the code treats x and y alike, to rounding
    rng = np.random.default_rng(3)
    img = _lit_sphere((100, 130), 47.6, 61.2, 20.0) + rng.normal(0, 0.02, (100, 130))
    img = img.astype(np.float32)
    y0, x0 = np.array([49.0]), np.array([60.0])
    a = outline_centres(img, y0, x0, 20.0, 1)
    t = outline_centres(np.ascontiguousarray(img.T), x0, y0, 20.0, 1)
    f = outline_centres(np.ascontiguousarray(img[:, ::-1]), y0, 129 - x0, 20.0, 1)
    np.testing.assert_allclose([a[0], a[1]], [t[1], t[0]], atol=1e-9)
    np.testing.assert_allclose([a[0], a[1]], [f[0], 129 - f[1]], atol=1e-9)
    # the Newton steps on the ring, from tabulated shifts (grid 0.1 px): alike to the grid
    r = _outline_refine(img, y0, x0, 20.0, 1)
    rt = _outline_refine(np.ascontiguousarray(img.T), x0, y0, 20.0, 1)
    np.testing.assert_allclose([r[0], r[1]], [rt[1], rt[0]], atol=1e-6)


def test_backlit_glass_is_aligned_inside_its_silhouette(glass):
    # a glass sphere in backlight: a bright lens, a dark rim, bright gaps; its silhouette (where
    # the beads' patches stop agreeing) lies 0.8-1.1 px inside the given outline (measured 14.0
    # and 29.0 px on these frames, 14.1-14.2 and 29.1-29.2 px at full size), and the beads are
    # aligned on the pixels inside it. Lit glass: its silhouette is the given outline (15.05,
    # 30.2 px at full size, 29.7 px here for the large beads): the whole disc, as before
    data = list(render_family("backlit_glass", 2, shape=SHAPE))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        res = detect_frames([img for img, _t in data], D_S, D_L, progress=False)
    r_align = res.appearance.align_radius_px
    assert set(r_align) == {"S", "L"}
    for s, d in (("S", D_S), ("L", D_L)):
        assert 0.9 * d / 2 < r_align[s] < d / 2 - 0.5, (s, r_align)
    assert glass[0].appearance.align_radius_px is None


@pytest.mark.slow
def test_backlit_glass_large_beads_learned_from_three_frames():
    # full-size frames: the large template learned from 3 frames (more beads of each size
    # known, so its neighbours masked better) has the bright gaps just outside its rim, and
    # aligned on its whole disc the large beads were placed 0.45 px RMS off (0.08 from 2
    # frames, whose template lost its symmetry and was set aside); inside the silhouette
    # 0.15 px, and 0.09 px with the template centred on its own pixels' symmetry (measured)
    data = list(render_family("backlit_glass", 3))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        res = detect_frames([img for img, _t in data], D_S, D_L, progress=False)
    tot = None
    for k, (img, truth) in enumerate(data):
        sc = score_frame(truth, res.features[res.features.frame == k], 0.3 * D_S, img.shape,
                         0.5 * D_S)
        tot = sc if tot is None else tot + sc
    big = tot.sizes["L"]
    assert big.tp == big.n_truth == big.n_det  # measured 172
    assert np.sqrt(big.sq_err_px2 / big.matched) <= 0.3  # px


def test_a_lens_inside_a_dark_rim_is_sought_inside_its_radius():
    # a glass sphere in backlight is a bright lens inside a dark rim: on its own ring its edge
    # is the rim's far side, a dark bead's. The large ones were found by their lens on the
    # small ring; the small bootstrap "beads" were the bright gaps between rims (none within
    # 2 px of a small bead, on every packing), and the small template learned from them was
    # a gap or a pair 6 px off (a new packing: small recall 0.18, 8.3 px)
    from scipy.spatial import cKDTree

    from shearseg.imaging.detect.bootstrap import _bootstrap, _bootstrap_gradient, _rimmed

    d = {"S": D_S, "L": D_L}
    for family, rimmed in (("backlit_glass", True), ("glass", False), ("backlit", False)):
        img, truth = next(iter(render_family(family, 1, shape=SHAPE)))
        pol = -1 if family == "backlit" else 1  # the polarity the learning chooses
        g = _bootstrap_gradient(img, d, 2)
        beads, _vote = _bootstrap(g, d, 2, 0.5, pol)
        assert _rimmed([g], [beads], 2, pol) is rimmed, family
        if not rimmed:
            continue
        front = truth[~truth.behind & (truth["size"] == "S")][["y_px", "x_px"]].to_numpy()
        for inner, (n_min, frac_min, n_max) in ((False, (0, 0.0, 2)), (True, (10, 0.8, 99))):
            y, x = _bootstrap(g, d, 2, 0.5, pol, rimmed=inner)[0]["S"]
            near = int((cKDTree(front).query(np.c_[y, x])[0] < 2.0).sum()) if y.size else 0
            # measured: 0 of 7 before, 14 of 16 with the rule
            assert n_min <= near <= n_max and near >= frac_min * y.size, (inner, near, y.size)
