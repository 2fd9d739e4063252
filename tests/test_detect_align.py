"""The alignment of beads that neighbours cover in part (``_align_kernels.align_covered``): its
compiled kernels against their readable references, and what it is for: in a backlit cell an
overlapping neighbour's shadow darkens one side of a bead and pulls its aligned centre; left
out, it does not. Units: px."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import special

from shearseg.imaging.detect import _align_kernels as AK

R_S = 15.0  # small bead radius, px
R_L = 30.0  # large bead radius, px
BLUR_PX = 1.5


def _shadows(shape, beads, blur_px=BLUR_PX, background=0.9):
    """A backlit frame: ``background`` times the transmissions of absorbing discs
    ``(y, x, r, transmission)`` multiplied where they overlap (each edge blurred by
    ``blur_px``)."""
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    img = np.full(shape, background)
    for y, x, r, tr in beads:
        cover = 0.5 * special.erfc(np.clip((np.hypot(yy - y, xx - x) - r)
                                           / (np.sqrt(2.0) * blur_px), -8.0, 8.0))
        img *= 1.0 - (1.0 - tr) * cover
    return img


def _small_table(h=20):
    """The alignment table of an isolated small shadow (the template a movie teaches)."""
    return AK.align_table(_shadows((2 * h + 1, 2 * h + 1), [(h, h, R_S, 0.45)]), R_S)


def _covered_scene(rng, n=6, overlap_px=3.0, n_large=3, t_large=0.5, shape=(150, 640)):
    """Small shadows at sub-pixel positions, each between ``n_large`` large ones that
    overlap it by ``overlap_px`` (100 degrees apart, from a random side): ``(img, ys, xs, ly,
    lx)`` (small centres, large centres)."""
    ys = 75.0 + rng.uniform(-0.5, 0.5, n)
    xs = 60.0 + 100.0 * np.arange(n) + rng.uniform(-0.5, 0.5, n)
    ang = (rng.uniform(0, 2 * np.pi, n)[:, None]
           + np.deg2rad(100.0) * np.arange(n_large)[None, :]).ravel()
    dist = R_S + R_L - overlap_px
    ly = np.repeat(ys, n_large) + dist * np.sin(ang)
    lx = np.repeat(xs, n_large) + dist * np.cos(ang)
    beads = [(y, x, R_S, 0.45) for y, x in zip(ys, xs, strict=True)]
    beads += [(y, x, R_L, t_large) for y, x in zip(ly, lx, strict=True)]
    img = _shadows(shape, beads) + 0.005 * rng.standard_normal(shape)
    return img.astype(np.float32), ys, xs, ly, lx


def test_the_covered_samples_match_the_reference(rng):
    tab = _small_table()
    y = rng.uniform(20, 80, 9)
    x = rng.uniform(20, 80, 9)
    # the first bead itself (0.5 px away), overlapping ones, far ones, sorted by x
    ny = np.r_[y[0] + 0.5, y[1:4] + 40.0, 200.0, rng.uniform(0, 400, 20)]
    nx = np.r_[x[0], x[1:4] + 5.0, 200.0, rng.uniform(0, 400, 20)]
    nr = np.r_[R_S, R_L, R_L, R_S, R_L, rng.choice([R_S, R_L], 20)]
    o = np.argsort(nx)
    for margin in (0.0, 1.5):
        a = AK.neighbour_keep(y, x, tab.dy, tab.dx, R_S, ny[o], nx[o], nr[o], margin)
        b = AK.neighbour_keep_py(y, x, tab, R_S, ny, nx, nr, margin)
        np.testing.assert_array_equal(a, b)
        assert a.shape == (9, tab.dy.size) and not a.all() and a.any()
    # the bead itself covers nothing, a far one nothing either, no neighbours nothing
    assert AK.neighbour_keep(y[:1], x[:1], tab.dy, tab.dx, R_S, ny[[0, 4]], nx[[0, 4]],
                             nr[[0, 4]], 0.0).all()
    assert AK.neighbour_keep(y, x, tab.dy, tab.dx, R_S, np.empty(0), np.empty(0),
                             np.empty(0), 0.0).all()


def test_the_covered_offset_matches_the_reference(rng):
    img, ys, xs, ly, lx = _covered_scene(rng)
    tab = _small_table()
    keep = AK.neighbour_keep_py(ys, xs, tab, R_S, ly, lx, np.full(ly.size, R_L), 0.0)
    args = (tab.dy, tab.dx, tab.t, tab.ty, tab.tx)
    z = AK.template_align_robust_kept(img, ys, xs, *args, keep, 8, 0.01, 1.0, 0.5, 0.0)[3]
    np.testing.assert_allclose(z, AK.covered_offset_py(img, ys, xs, tab, keep), rtol=1e-6,
                               atol=1e-6)
    # the large shadows darken what they cover far beyond the bead's misfit
    assert (z < -AK.COVERED_MIN_OFFSET).all()
    # the reference: all kept, too few kept, a box leaving the frame: no test (NaN)
    k = np.r_[np.ones((1, tab.dy.size), bool), np.zeros((1, tab.dy.size), bool), keep[:1]]
    assert np.isnan(AK.covered_offset_py(img, np.r_[ys[:2], 5.0], np.r_[xs[:2], 300.0], tab,
                                         k)).all()
    # below min_offset: the start is kept (ok); NaN (nothing covered) too
    far = AK.template_align_robust_kept(img, ys, xs, *args, keep, 8, 0.01, 1.0, 0.5, 1e9)
    np.testing.assert_array_equal(far[0], ys)
    np.testing.assert_array_equal(far[1], xs)
    assert far[2].all()
    none = AK.template_align_robust_kept(img, ys, xs, *args, np.ones_like(keep), 8, 0.01, 1.0,
                                         0.5, 1.0)
    assert np.isnan(none[3]).all() and np.array_equal(none[0], ys) and none[2].all()


@pytest.mark.parametrize("steps,min_kept", [(8, 0.5), (3, 0.5), (8, 0.95)])
def test_the_kept_alignment_matches_the_reference(rng, steps, min_kept):
    img, ys, xs, ly, lx = _covered_scene(rng)
    tab = _small_table()
    y0 = np.r_[ys + rng.uniform(-1, 1, ys.size), 10.0]  # the last one cut by the frame
    x0 = np.r_[xs + rng.uniform(-1, 1, xs.size), 200.0]
    keep = AK.neighbour_keep_py(y0, x0, tab, R_S, ly, lx, np.full(ly.size, R_L), 0.0)
    a = AK.template_align_robust_kept(img, y0, x0, tab.dy, tab.dx, tab.t, tab.ty, tab.tx, keep,
                                      steps, 0.01, 1.0, min_kept, 0.0)
    b = AK.align_centres_robust_py(img, y0, x0, tab, steps, 0.01, 1.0, min_inside=min_kept,
                                   keep=keep)
    np.testing.assert_array_equal(a[2], b[2])
    np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-9)
    if min_kept < 0.9:
        assert a[2][:-1].all()
    else:  # a neighbour covers more than 5 % of each: none aligned
        assert not a[2][:-1].any()
    # the frame cut 11 px above the beads' centres: aligned on their samples inside it
    top = 64
    y0 = ys - top + rng.uniform(-1, 1, ys.size)
    keep = AK.neighbour_keep_py(y0, x0[:-1], tab, R_S, ly - top, lx, np.full(ly.size, R_L), 0.0)
    a = AK.template_align_robust_kept(img[top:], y0, x0[:-1], tab.dy, tab.dx, tab.t, tab.ty,
                                      tab.tx, keep, steps, 0.01, 1.0, min_kept, 0.0)
    b = AK.align_centres_robust_py(img[top:], y0, x0[:-1], tab, steps, 0.01, 1.0,
                                   min_inside=min_kept, keep=keep)
    np.testing.assert_array_equal(a[2], b[2])
    np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-9)
    if min_kept < 0.9:
        assert a[2].all()


def test_overlapping_shadows_no_longer_pull_the_centre(rng):
    # a small bead between three large semi-transparent ones that overlap it by 3 px (the
    # render's worst beads): the Tukey weights keep the shadows' darkening (a moderate
    # residual), and it pulls the centre by px
    img, ys, xs, ly, lx = _covered_scene(rng)
    tab = _small_table()
    y0, x0 = ys + rng.uniform(-1, 1, ys.size), xs + rng.uniform(-1, 1, xs.size)
    plain = AK.align_centres(img, y0, x0, tab, steps=8, robust=True)
    assert plain[2].all()
    assert np.hypot(plain[0] - ys, plain[1] - xs).min() > 1.0
    # from the start, and again from the biased centres (as the detector calls it)
    for start in ((y0, x0), plain[:2]):
        cov = AK.align_covered(img, *start, tab, R_S, ly, lx, np.full(ly.size, R_L), steps=8)
        assert cov[2].all()
        assert np.hypot(cov[0] - ys, cov[1] - xs).max() < 0.15


def test_a_neighbour_that_changes_nothing_is_not_left_out(rng):
    # a neighbour whose disc overlaps the bead but changes nothing in what the bead looks
    # like there (here: not drawn at all, as one the bead hides) is not left out, and the
    # beads no neighbour covers are aligned as align_centres aligns them
    n = 6
    ys = 75.0 + rng.uniform(-0.5, 0.5, n)
    xs = 60.0 + 100.0 * np.arange(n) + rng.uniform(-0.5, 0.5, n)
    img = (_shadows((150, 640), [(y, x, R_S, 0.45) for y, x in zip(ys, xs, strict=True)])
           + 0.005 * rng.standard_normal((150, 640))).astype(np.float32)
    tab = _small_table()
    ly, lx = ys[:3] - (R_S + R_L - 3.0), xs[:3]  # behind the first three
    # from aligned centres, as the detector calls it (the test is made there: a start 1 px
    # off makes the covered samples disagree by itself)
    y0, x0, _ = AK.align_centres(img, ys + rng.uniform(-1, 1, n), xs + rng.uniform(-1, 1, n),
                                 tab, steps=8, robust=True)
    plain = AK.align_centres(img, y0, x0, tab, steps=8, robust=True)
    cov = AK.align_covered(img, y0, x0, tab, R_S, ly, lx, np.full(3, R_L), steps=8)
    for p, c in zip(plain, cov, strict=True):
        np.testing.assert_array_equal(p, c)
    # left out regardless of the test (min_offset 0), they still align, on fewer samples
    cov0 = AK.align_covered(img, y0, x0, tab, R_S, ly, lx, np.full(3, R_L), steps=8,
                            min_offset=0.0)
    assert not np.array_equal(cov0[0][:3], plain[0][:3])
    np.testing.assert_array_equal(cov0[0][3:], plain[0][3:])
    assert np.hypot(cov0[0] - ys, cov0[1] - xs).max() < 0.1
    # uncovered=False: the others keep their start
    keep_start = AK.align_covered(img, y0, x0, tab, R_S, ly, lx, np.full(3, R_L), steps=8,
                                  min_offset=0.0, uncovered=False)
    np.testing.assert_array_equal(keep_start[0][3:], y0[3:])
    assert keep_start[2].all()


def test_mostly_covered_or_cut_beads_are_aligned_as_before(rng):
    img, ys, xs, ly, lx = _covered_scene(rng, overlap_px=14.0, n_large=1)  # a third covered
    tab = _small_table()
    y0 = np.r_[ys, 6.0]  # and one whose box leaves the frame
    x0 = np.r_[xs, 330.0]
    plain = AK.align_centres(img, y0, x0, tab, steps=8, robust=True)
    cov = AK.align_covered(img, y0, x0, tab, R_S, ly, lx, np.full(ly.size, R_L), steps=8,
                           min_kept=0.9)
    for p, c in zip(plain, cov, strict=True):
        np.testing.assert_array_equal(p, c)
    assert not cov[2][-1]  # (align_centres_cut aligns it)
    # no neighbours, no beads
    for p, c in zip(plain, AK.align_covered(img, y0, x0, tab, R_S, np.empty(0), np.empty(0),
                                            np.empty(0), steps=8), strict=True):
        np.testing.assert_array_equal(p, c)
    assert AK.align_covered(img, np.empty(0), np.empty(0), tab, R_S, ly, lx,
                            np.full(ly.size, R_L))[0].size == 0


# --- the alignment's samples end at the beads' silhouette -----------------------------------


def _backlit_lens(shape, cy, cx, r=R_L, gap=0.35, gap_amp=0.0, gap_phase=0.3, blur_px=1.2):
    """A glass sphere in backlight (a bright lens falling to a dark rim at its silhouette,
    radius ``r``) on a gap whose brightness varies round it as ``gap + gap_amp cos(theta -
    gap_phase)`` (beads behind seen through the gaps, gaps of other widths), 4 x 4
    supersampled and blurred, px."""
    sub = 4
    yy, xx = (np.mgrid[0:shape[0] * sub, 0:shape[1] * sub] + 0.5) / sub - 0.5
    rho = np.hypot(yy - cy, xx - cx)
    img = gap + gap_amp * np.cos(np.arctan2(yy - cy, xx - cx) - gap_phase)
    lens = 0.1 + 0.75 * np.clip(1 - rho / (0.8 * r), 0, 1) ** 1.5
    img = np.where(rho <= r, lens, img).reshape(shape[0], sub, shape[1], sub).mean((1, 3))
    from scipy import ndimage

    return ndimage.gaussian_filter(img, blur_px).astype(np.float32)


def test_a_bead_aligned_inside_its_silhouette_is_not_pulled_by_what_lies_beyond():
    # backlit glass: the mean bead (its neighbours masked) has the bright gap just outside its
    # dark rim, and the outline's outer blur, inside the given radius, holds that gap's light.
    # Round a real bead the gaps differ (beads behind, gaps of other widths): aligned on
    # the whole disc a bead moved 0.40-0.79 px away from the brighter gaps here (large beads
    # 0.45 px RMS on the rendered backlit glass, 3 frames), on the pixels inside its
    # silhouette (1 px in) 0.001 px
    h = 36
    tmpl = _backlit_lens((2 * h + 1, 2 * h + 1), h, h)
    cy, cx = 100.3, 100.6
    start = (np.array([cy + 0.7]), np.array([cx - 0.6]))
    for amp, pulled in ((0.1, 0.3), (0.2, 0.6)):
        img = _backlit_lens((200, 260), cy, cx, gap_amp=amp)
        whole = AK.align_centres(img, *start, AK.align_table(tmpl, R_L), steps=8, robust=True)
        inside = AK.align_centres(img, *start, AK.align_table(tmpl, R_L, r_mask=29.0 / R_L),
                                  steps=8, robust=True)
        assert whole[2][0] and inside[2][0]
        assert np.hypot(whole[0][0] - cy, whole[1][0] - cx) > pulled  # measured 0.41, 0.82
        assert np.hypot(inside[0][0] - cy, inside[1][0] - cx) < 0.02  # measured 0.001


def test_the_detector_aligns_inside_the_silhouette_the_appearance_gives(tmp_path):
    from shearseg.imaging.detect import Detector, load_appearance
    from shearseg.imaging.detect.templates import Appearance

    h = {"S": 19, "L": 36}
    t = {s: _backlit_lens((2 * h[s] + 1, 2 * h[s] + 1), h[s], h[s], r=r)
         for s, r in (("S", R_S), ("L", R_L))}
    kw = dict(d_small_px=2 * R_S, d_large_px=2 * R_L, templates=t,
              polarity={"S": 1, "L": 1}, r_fit_px={"S": R_S, "L": R_L},
              n_beads={"S": 100, "L": 50}, method={"S": "learned", "L": "learned"})
    plain = Appearance(**kw)
    app = Appearance(**kw, align_radius_px={"L": 29.0})
    assert app.digest != plain.digest  # (the detectors' cache tells them apart)
    back = load_appearance(app.save(tmp_path / "t.npz"))
    assert back.align_radius_px == {"L": 29.0} and back.digest == app.digest
    assert app.to_dict()["align_radius_px"] == {"L": 29.0}
    for a, r_max in ((plain, {"S": R_S, "L": R_L}), (back, {"S": R_S, "L": 29.0})):
        det = Detector(2 * R_S, 2 * R_L, (200, 300), appearance=a)
        for s in "SL":
            tab = det._filters[s].align
            rho = np.hypot(tab.dy, tab.dx)
            assert rho.max() <= r_max[s] and rho.max() > r_max[s] - 1.0, (s, rho.max())


def test_the_point_of_symmetry_of_a_bead_is_sought_inside_its_silhouette():
    # the mean backlit lens (point-symmetric) whose learned surround is brighter on one side
    # (the gaps round the beads that had one there): over the disc of 1.1 r the point of
    # symmetry moves with the surround, over the bead's own pixels it does not
    from shearseg.imaging.detect.outline import symmetry_centre

    h = 36
    t = _backlit_lens((2 * h + 1, 2 * h + 1), h, h, gap_amp=0.1)
    wide = symmetry_centre(t, R_L)
    own = symmetry_centre(t, R_L, disc_px=29.0)
    assert np.hypot(wide[0], wide[1]) > 0.4, wide  # px; measured 0.68
    assert np.hypot(own[0], own[1]) < 0.1, own  # measured 0.054 (the blur reaches 1 px in)


def test_a_shadow_covered_in_part_is_scored_on_what_is_not_covered():
    # backlight: a large bead's shadow over part of a small one darkens it there (the
    # shadows multiply), and its correlation with the template falls; on the taps outside the
    # large bead it is the template's again. With nothing covering, the score is the plain
    # correlation (patch_ncc) and, with a face, the flat-face one (_flat_face_ncc)
    from shearseg.imaging.detect._kernels import patch_ncc
    from shearseg.imaging.detect.faces import _covered_score, _flat_face_ncc, _flat_taps

    h = 19
    tmpl = _shadows((2 * h + 1, 2 * h + 1), [(h, h, R_S, 0.45)])
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    disc = np.hypot(yy, xx) <= R_S + 3
    taps = (yy[disc].astype(np.int64), xx[disc].astype(np.int64), tmpl[disc].astype(float))
    cy, cx = 60.0, 70.0
    ly, lx = cy, cx + R_S + R_L - 5.0  # overlapping it by 5 px
    img = _shadows((120, 160), [(cy, cx, R_S, 0.45), (ly, lx, R_L, 0.5)]).astype(np.float32)
    iy, ix = np.array([60]), np.array([70])
    whole = patch_ncc(img, iy, ix, *taps)[0]
    cov = _covered_score(img, iy, ix, taps, np.array([ly]), np.array([lx]), R_L)[0]
    assert whole < 0.85 and cov > 0.99, (whole, cov)  # measured 0.81, 0.993
    none = np.empty(0)
    np.testing.assert_allclose(_covered_score(img, iy, ix, taps, none, none, R_L),
                               patch_ncc(img, iy, ix, *taps), atol=1e-9)
    flat = _flat_taps(*taps, 0.8 * R_S)
    np.testing.assert_allclose(_covered_score(img, iy, ix, flat, none, none, R_L),
                               _flat_face_ncc(img, iy, ix, *flat), atol=1e-9)
    # mostly covered: no score
    deep = _covered_score(img, iy, ix, taps, np.array([cy]), np.array([cx + 12.0]), R_L)
    assert deep[0] == 0.0


def test_a_small_shadow_that_three_large_ones_darken_is_found():
    # backlight: the shadows multiply, so a small bead that large ones overlap is darker than
    # its template and scores 0.41 (0.83 of the smallest score 0.5); on its taps outside the
    # large beads it scores 0.96. Candidates from 0.8 of the smallest score are scored so
    # (render3d backlit, packing k20: a small bead at 0.45 between three large ones and a
    # small one was missed with 0.9)
    from shearseg.imaging.detect.detector import Detector
    from shearseg.imaging.detect.templates import Appearance

    t = {"S": _shadows((41, 41), [(20, 20, R_S, 0.45)]).astype(np.float32),
         "L": _shadows((73, 73), [(36, 36, R_L, 0.3)]).astype(np.float32)}
    app = Appearance(2 * R_S, 2 * R_L, t, {"S": -1, "L": -1}, {"S": R_S, "L": R_L},
                     {"S": 50, "L": 50}, {"S": "learned", "L": "learned"}, "shadows")
    shape = (200, 200)
    ang = np.deg2rad([90.0, 210.0, 330.0])
    dist = R_S + R_L - 4.0  # each large shadow overlaps the small one by 4 px
    beads = [(100.0, 100.0, R_S, 0.45)]
    beads += [(100.0 + dist * np.sin(a), 100.0 + dist * np.cos(a), R_L, 0.42) for a in ang]
    img = _shadows(shape, beads).astype(np.float32)
    det = Detector(2 * R_S, 2 * R_L, shape, appearance=app)
    f = det.detect(img)
    assert (f["size"] == "L").sum() == 3
    small = f[f["size"] == "S"]
    assert len(small) == 1
    assert np.hypot(small.x_px.iloc[0] - 100.0, small.y_px.iloc[0] - 100.0) < 0.5
    f_s = det._filters["S"]
    score = Detector._score(img, np.array([100]), np.array([100]), f_s)
    assert 0.8 * 0.5 < score[0] < 0.9 * 0.5  # the case the rule is for



def test_the_final_alignment_keeps_the_scale_and_the_centres(rng):
    # the final detection keeps the residuals' robust scale after a short step, and takes it
    # from every other sample (_ALIGN_FINAL_KW): clean beads started up to 1 px off land within
    # 0.01 px of the alignment that estimates it on every step from all, covered ones (the
    # scale kept, from all samples) within 0.02 px, and the covered ones, aligned again
    # without their covered samples as the detector does, within 0.15 px of the truth
    from shearseg.imaging.detect._common import _ALIGN_FINAL_KW, _ALIGN_KW

    assert _ALIGN_FINAL_KW["scale_tol_px"] > 0
    tab = _small_table()
    yt, xt = 30.0 + rng.uniform(-0.5, 0.5, 6), 60.0 + 100.0 * np.arange(6)
    clean = _shadows((60, 640), [(y, x, R_S, 0.45) for y, x in zip(yt, xt, strict=True)])
    clean = (clean + 0.005 * rng.standard_normal(clean.shape)).astype(np.float32)
    y0, x0 = yt + rng.uniform(-1, 1, 6), xt + rng.uniform(-1, 1, 6)
    every = AK.align_centres(clean, y0, x0, tab, **_ALIGN_KW)
    kept = AK.align_centres(clean, y0, x0, tab, **_ALIGN_FINAL_KW)
    assert every[2].all() and kept[2].all()
    assert np.hypot(kept[0] - every[0], kept[1] - every[1]).max() < 0.01
    assert np.hypot(kept[0] - yt, kept[1] - xt).max() < 0.05
    img, ys, xs, ly, lx = _covered_scene(rng)
    y0, x0 = ys + rng.uniform(-1, 1, ys.size), xs + rng.uniform(-1, 1, xs.size)
    first = AK.align_centres(img, y0, x0, tab, **_ALIGN_FINAL_KW)
    kept = AK.align_centres(img, y0, x0, tab, **{**_ALIGN_FINAL_KW, "extrapolate": False,
                                                 "scale_stride": 1})
    every = AK.align_centres(img, y0, x0, tab, **_ALIGN_KW)
    # (a scale kept after steps of 0.3 px, or from the first step on, differs by 0.2-0.7 px;
    # the extrapolated stop ends a covered bead that does not converge in 8 steps, 1.7 px off
    # wherever it stops, 0.19 px from where 8 steps leave it, and the scale from every other
    # sample 0.28 px: the next alignment places it)
    assert np.hypot(kept[0] - every[0], kept[1] - every[1]).max() < 0.02
    cov = AK.align_covered(img, *first[:2], tab, R_S, ly, lx, np.full(ly.size, R_L),
                           steps=_ALIGN_KW["steps"])
    assert cov[2].all()
    assert np.hypot(cov[0] - ys, cov[1] - xs).max() < 0.15
