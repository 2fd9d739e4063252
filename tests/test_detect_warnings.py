"""Warnings on diameters that look wrong, for the looks where the older checks say nothing.

Fringed discs (photoelastic) given radii for diameters: the "large" size (30 px) fits the true
small discs exactly, and the "small" size (15 px) is found on the fringes inside the discs,
whose floor keeps the outline and the silhouette of that size. What gives them away is the
face they lie in: a disc of 30 or 60 px against the gap (``learn._face_diameters_px``). Lit
glass under a low lamp given radii: the "small" template is a large sphere's highlight, and the
two templates are no bead at two scales (``outline.scale_offset``). Lit glass given 20 % large:
touching beads of both sizes lie closer than the diameters given. Units: px.
"""

from __future__ import annotations

import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from shearseg.imaging.detect import detect_frames
from shearseg.imaging.detect.learn import _check, _face_diameters_px
from shearseg.imaging.detect.templates import Appearance

D_S, D_L = 30.0, 60.0  # px
FRINGED_SHAPE = (300, 480)  # px
#: render3d's photoelastic frames cut to this (on 240 x 480 px the learning given radii can
#: take the gaps for dark beads, and then the faces fit: the spacing and the faces warn)
SHAPE = (400, 480)  # px
#: ... and the crop where they do (``test_photoelastic_crop_given_radii_is_warned``)
CROP_SHAPE = (240, 480)  # px


def _fringed_frame(fringe: float = 0.15, seed: int = 2
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Touching fringed discs on a dark gap (0.05): faces of 0.4 +- ``fringe`` (random stripes
    of a period of 6-12 px; with 0.15 their floor, 0.25, stands above the gap), two rows of
    large discs between two rows of small ones; blurred 0.8 px, noise 0.01. Returns the frame
    and the discs' centres and diameters, px."""
    rng = np.random.default_rng(seed)
    ys, xs, ds = [], [], []
    for row_y, d in ((75.0, D_S), (121.0, D_L), (182.0, D_L), (228.0, D_S)):
        for x in np.arange(d / 2 + 2, FRINGED_SHAPE[1] - d / 2, d + 1.0):
            ys.append(row_y + rng.uniform(-0.5, 0.5))
            xs.append(x + rng.uniform(-0.5, 0.5))
            ds.append(d)
    ys, xs, ds = np.array(ys), np.array(xs), np.array(ds)
    rows, cols = np.mgrid[0:FRINGED_SHAPE[0], 0:FRINGED_SHAPE[1]].astype(float)
    img = np.full(FRINGED_SHAPE, 0.05)
    for y, x, d in zip(ys, xs, ds, strict=True):
        inside = np.hypot(rows - y, cols - x) <= 0.5 * d
        ang, period, ph = rng.uniform(0, np.pi), rng.uniform(6, 12), rng.uniform(0, 2 * np.pi)
        u = (cols[inside] - x) * np.cos(ang) + (rows[inside] - y) * np.sin(ang)
        img[inside] = 0.4 + fringe * np.cos(2 * np.pi * u / period + ph)
    img = ndimage.gaussian_filter(img, 0.8) + rng.normal(0, 0.01, FRINGED_SHAPE)
    return np.clip(img, 0, 1).astype(np.float32), ys, xs, ds


def _arrays(y, x, size):
    return {"y_px": np.asarray(y, float), "x_px": np.asarray(x, float),
            "size": np.asarray(size)}


def test_the_faces_of_fringed_discs_measure_their_diameter():
    img, ys, xs, ds = _fringed_frame()
    size = np.where(ds == D_S, "S", "L")
    fd = _face_diameters_px([img], [_arrays(ys, xs, size)], {"S": D_S, "L": D_L},
                            {"S": 1, "L": 1})
    # measured 30.0 / 59.8 px
    assert fd["S"] == pytest.approx(D_S, rel=0.05) and fd["L"] == pytest.approx(D_L, rel=0.05)
    # given radii: the "large" beads (15 px radius) are the small discs, the "small" ones
    # fringes 5 px off the centre of every disc; their faces are the discs, 30 and 60 px
    rng = np.random.default_rng(0)
    th = rng.uniform(0, 2 * np.pi, ys.size)
    fy, fx = ys + 5 * np.sin(th), xs + 5 * np.cos(th)
    small = ds == D_S
    arr = _arrays(np.r_[fy, ys[small]], np.r_[fx, xs[small]],
                  ["S"] * ys.size + ["L"] * int(small.sum()))
    fd = _face_diameters_px([img], [arr], {"S": D_S / 2, "L": D_L / 2}, {"S": 1, "L": 1})
    assert fd["S"] >= 1.8 * D_S / 2, fd  # measured 30.0 (most of them lie in small discs)
    assert fd["L"] == pytest.approx(D_S, rel=0.05), fd
    # dark beads on a bright surround: read on the frame negated
    fd = _face_diameters_px([1 - img], [_arrays(ys, xs, size)], {"S": D_S, "L": D_L},
                            {"S": -1, "L": -1})
    assert fd["S"] == pytest.approx(D_S, rel=0.05) and fd["L"] == pytest.approx(D_L, rel=0.05)
    # not read: the sizes of two polarities, bright discs taken for dark ones (no floor),
    # faces without a floor above the gap (stripes down to the gap)
    for pol in ({"S": 1, "L": -1}, {"S": -1, "L": -1}):
        assert all(math.isnan(v) for v in _face_diameters_px(
            [img], [_arrays(ys, xs, size)], {"S": D_S, "L": D_L}, pol).values())
    bare = _fringed_frame(fringe=0.35)[0]  # dark fringes as dark as the gap: no floor
    assert all(math.isnan(v) for v in _face_diameters_px(
        [bare], [_arrays(ys, xs, size)], {"S": D_S, "L": D_L}, {"S": 1, "L": 1}).values())


def test_check_warns_a_face_far_from_the_diameter_and_nothing_else():
    t = {"S": np.zeros((17, 17), np.float32), "L": np.zeros((31, 31), np.float32)}
    # photoelastic given radii (15 / 30): outline and silhouette fit the given sizes
    app = Appearance(15.0, 30.0, t, {"S": 1, "L": 1}, {"S": 7.2, "L": 14.8},
                     {"S": 300, "L": 300}, {"S": "learned", "L": "learned"})
    counts = {"S": 950, "L": 1017}
    with pytest.warns(UserWarning) as rec:
        _check(app, counts, 3, {"S": 17.6, "L": 29.9}, {"S": 13.4, "L": math.nan},
               {"S": 29.5, "L": 31.6})
    msgs = [str(w.message) for w in rec]
    assert msgs == ["d_small_px = 15: the beads of this size lie in faces of d = 29.5 px "
                    "against the gap (+97 %); check the diameter"], msgs
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _check(app, counts, 3, {"S": 17.6, "L": 29.9}, {"S": 13.4, "L": math.nan},
               {"S": 16.0, "L": 31.6})  # within 25 %
        _check(app, counts, 3, {"S": 17.6, "L": 29.9}, {"S": 13.4, "L": math.nan})


def test_check_warns_templates_that_are_no_bead_at_two_scales_where_nothing_else_does():
    t = {"S": np.zeros((17, 17), np.float32), "L": np.zeros((31, 31), np.float32)}
    # lit glass under a low lamp given radii (15 / 30): outline, silhouette and spacing of
    # the "large" beads (the small spheres) fit; the "small" template is a large sphere's
    # highlight, and the two templates match as one bead at two scales to 0.13 (right
    # diameters: 0.004-0.025)
    app = Appearance(15.0, 30.0, t, {"S": 1, "L": 1}, {"S": 7.3, "L": 12.8},
                     {"S": 300, "L": 300}, {"S": "learned", "L": "learned"})
    args = (app, {"S": 412, "L": 1063}, 3, {"S": 33.8, "L": 30.0}, {"S": 14.7, "L": 30.8},
            {"S": math.nan, "L": math.nan})
    with pytest.warns(UserWarning, match=r"do not match as one bead at two scales \(residual "
                      r"0.13"):
        _check(*args, 0.13)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _check(*args, 0.02)
        _check(*args)
    # another warning said it already: that one only
    with pytest.warns(UserWarning) as rec:
        _check(app, {"S": 412, "L": 1063}, 3, None, {"S": 10.0, "L": 30.8}, None, 0.13)
    assert [str(w.message)[:22] for w in rec] == ["d_small_px = 15: the s"]


def test_check_warns_both_sizes_closer_than_their_diameters_where_nothing_else_does():
    t = {"S": np.zeros((37, 37), np.float32), "L": np.zeros((73, 73), np.float32)}
    # lit glass given 20 % large (36 / 72): the silhouettes confirm themselves, the outline
    # (27 % small, as with the right diameters: the dark limb) by the rim round it (here: fits)
    app = Appearance(36.0, 72.0, t, {"S": 1, "L": 1}, {"S": 18.0, "L": 36.0},
                     {"S": 300, "L": 143}, {"S": "learned", "L": "learned"})
    sil = {"S": 35.6, "L": 66.8}
    with pytest.warns(UserWarning, match=r"17 % \(small\) and 17 % \(large\) closer than "
                      r"their diameters: they measure d = 30.0 and 60.0 px"):
        _check(app, {"S": 539, "L": 143}, 3, {"S": 30.0, "L": 60.0}, sil)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # one size closer (small beads behind seen through the gaps: backlit glass, 0.77)
        _check(app, {"S": 539, "L": 143}, 3, {"S": 27.7, "L": 72.0}, sil)
        _check(app, {"S": 539, "L": 143}, 3, {"S": 30.0, "L": math.nan}, sil)



def test_check_warns_beads_apart_in_faces_larger_than_themselves():
    t = {"S": np.zeros((17, 17), np.float32), "L": np.zeros((31, 31), np.float32)}
    # a photoelastic crop (240 x 480 px, 1 frame) given radii (15 / 30): the learning took the
    # gaps between the discs for dark "large" beads and dark fringes inside the discs for the
    # small ones; outline, silhouette and faces lie within their tolerances (measured)
    app = Appearance(15.0, 30.0, t, {"S": -1, "L": -1}, {"S": 7.44, "L": 13.1},
                     {"S": 92, "L": 52}, {"S": "learned", "L": "learned"})
    sil, face = {"S": 12.9, "L": math.nan}, {"S": 16.5, "L": 33.8}
    with pytest.warns(UserWarning) as rec:
        _check(app, {"S": 92, "L": 52}, 1, {"S": 21.06, "L": 35.66}, sil, face)
    msgs = [str(w.message) for w in rec]
    assert len(msgs) == 1 and msgs[0].startswith(
        "beads of neither size touch (their nearest neighbours of their size lie 40 % (small) "
        "and 19 % (large) beyond their diameters), yet they lie in faces larger than "
        "themselves (d = 16.5 and 33.8 px)"), msgs
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # beads apart in faces of their own size (the project's synthetic frames: spacing
        # 1.15 / 1.18, faces 0.95 / 0.94), one size touching (the right diameters on a crop:
        # the small discs 1.00, a few large ones far apart), or a size not read
        _check(app, {"S": 92, "L": 52}, 1, {"S": 17.3, "L": 35.4}, sil, {"S": 14.3, "L": 28.2})
        _check(app, {"S": 92, "L": 52}, 1, {"S": 15.2, "L": 70.0}, sil, face)
        _check(app, {"S": 92, "L": 52}, 1, {"S": 21.06, "L": 35.66}, sil,
               {"S": 16.5, "L": math.nan})
        _check(app, {"S": 92, "L": 52}, 1, {"S": 21.06, "L": math.nan}, sil, face)
        _check(app, {"S": 92, "L": 52}, 1, {"S": 16.0, "L": 35.66}, sil, face)  # 1.07
    # another warning said it already: that one only
    with pytest.warns(UserWarning) as rec:
        _check(app, {"S": 92, "L": 52}, 1, {"S": 21.06, "L": 35.66}, {"S": 10.0, "L": math.nan},
               face)
    assert [str(w.message)[:22] for w in rec] == ["d_small_px = 15: the s"]


# --- the detector as a user runs it: render3d's photoelastic discs -------------------------

def _photoelastic(n: int = 1) -> list[np.ndarray]:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from render3d import render_family

    return [img for img, _t in render_family("photoelastic", n, shape=SHAPE)]


@pytest.mark.slow
def test_photoelastic_given_radii_is_warned_once():
    # before: no warning, 950 beads labelled small and 1017 large on 3 full frames; here
    # measured d = 29.5 px (+97 %)
    frames = _photoelastic()
    with pytest.warns(UserWarning) as rec:
        res = detect_frames(frames, D_S / 2, D_L / 2, progress=False)
    msgs = [str(w.message) for w in rec if "check the diameter" in str(w.message)]
    assert len(msgs) == 1 and msgs[0].startswith("d_small_px = 15: the beads of this size lie "
                                                 "in faces of d = "), msgs
    assert res.warnings == tuple(msgs)


@pytest.mark.slow
def test_photoelastic_with_the_right_diameters_warns_nothing():
    frames = _photoelastic()
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        res = detect_frames(frames, D_S, D_L, progress=False)
    assert res.warnings == ()
    assert set(res.features["size"]) == {"S", "L"}


@pytest.mark.slow
def test_photoelastic_crop_given_radii_is_warned(monkeypatch):
    # render3d's photoelastic packing 0 on 240 x 480 px, one frame, given radii: the learning
    # takes the gaps between the discs for dark beads (polarity -1). The silhouette warns it
    # (-18 %, 15 % allowed); the beads apart in larger faces are seen too (measured: spacing
    # 1.21 / 1.26, faces 1.29 / 1.18). The right diameters warn nothing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from render3d import render_family

    from shearseg.imaging.detect import learn

    seen = []

    def spy(app, counts, n_frames, spacing=None, silhouette_d=None, face_d=None,
            scale_match=math.nan):
        seen.append((app.d_small_px, app.d_large_px, spacing, face_d))
        return check(app, counts, n_frames, spacing, silhouette_d, face_d, scale_match)

    check = learn._check
    monkeypatch.setattr(learn, "_check", spy)
    frames = [img for img, _t in render_family("photoelastic", 1, shape=CROP_SHAPE)]
    with pytest.warns(UserWarning) as rec:
        detect_frames(frames, D_S / 2, D_L / 2, progress=False)
    assert [w for w in rec if "check" in str(w.message)]
    d_s, d_l, spacing, face = seen[-1]
    assert spacing["S"] > learn._SPACING_FAR * d_s and spacing["L"] > learn._SPACING_FAR * d_l
    assert face["S"] > learn._FACE_BEYOND * d_s and face["L"] > learn._FACE_BEYOND * d_l
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        res = detect_frames(frames, D_S, D_L, progress=False)
    assert res.warnings == ()
