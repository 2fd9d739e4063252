"""The estimate of the bead diameters where the large beads have textured faces.

A loaded photoelastic disc's fringes fail the bootstrap's plain test of an outline all round
(the grey level falls towards the outline inside the size's radius); the test on the bead's
own outline radius sees only its edge (:func:`_round_at_own_outline`).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from shearseg.imaging.detect import bootstrap as B
from shearseg.imaging.detect import diameters as D
from shearseg.imaging.detect import estimate_diameters

R_PX = 30.0  # px
YY, XX = np.mgrid[0:120, 0:120].astype(float)


def _disc(texture: float, phase: float = 0.0, angle: float = 0.0, half: bool = False
          ) -> np.ndarray:
    """A bright disc of radius R_PX about (60, 60) px on black, its face striped (fringes 9 px
    apart at ``angle``, rad, and ``phase``, rad, contrast ``texture``), blurred 1 px; ``half``:
    only its left half."""
    u = XX * np.cos(angle) + YY * np.sin(angle)
    face = 0.6 + texture * np.sin(2 * np.pi * u / 9.0 + phase)
    inside = np.hypot(YY - 60, XX - 60) < R_PX
    if half:
        inside &= XX < 60
    return ndimage.gaussian_filter(np.where(inside, face, 0.0), 1.0)


def _tests(img: np.ndarray) -> tuple[bool, bool]:
    """(plain test at 0.7 / 0.85 of R_PX, test on the own outline radius) about the centre."""
    g = B._Gradient(img, 60)
    iy, ix = np.array([60]), np.array([60])
    sec = np.sum([g.strength_at(iy, ix, f * R_PX, sectors=8) for f in (0.7, 0.85)], axis=0)
    plain = bool(((sec > 0.25 * np.abs(sec).max(axis=1)[:, None]).sum(axis=1) >= 7)[0])
    r_out = B._outline_radii(g, iy, ix, 1.0, 0.5 * R_PX, R_PX)
    return plain, bool(B._round_at_own_outline(g, iy, ix, r_out, 1.0)[0])


def test_a_striped_face_fails_the_plain_test_but_not_the_own_outline_one():
    assert _tests(_disc(0.0)) == (True, True)  # a plain face passes both
    # fringes at 6 phases and 5 orientations: the plain test passes 10 of 30 (measured),
    # the one on the outline all
    res = np.array([_tests(_disc(0.35, phase, angle))
                    for phase in np.linspace(0, 2 * np.pi, 6, endpoint=False)
                    for angle in np.linspace(0, np.pi, 5, endpoint=False)])
    assert res[:, 0].sum() <= 15
    assert res[:, 1].all()


def test_the_own_outline_test_still_needs_an_outline_all_round():
    # half a disc (a bead cut by the frame, a straight edge): 4 of 8 sectors
    assert _tests(_disc(0.0, half=True))[1] is False
    assert _tests(_disc(0.35, 1.0, 0.3, half=True))[1] is False
    # a dark disc has no bright-inside outline
    g = B._Gradient(1.0 - _disc(0.0), 60)
    assert not B._round_at_own_outline(g, np.array([60]), np.array([60]),
                                       np.array([31.0]), 1.0)[0]


def test_one_size_of_plain_beads_gets_no_textured_large_size():
    # a hexagonal packing of one size: the textured test runs (one size found) and must not
    # invent a large size from the gaps or clusters (front beads never overlap)
    img = np.zeros((240, 360))
    yy, xx = np.mgrid[0:240, 0:360].astype(float)
    for row in range(-1, 12):
        for col in range(-1, 14):
            cy, cx = row * 30 * np.sqrt(3) / 2, col * 30 + 15 * (row % 2)
            img[np.hypot(yy - cy, xx - cx) < 14.0] = 1.0
    img = ndimage.gaussian_filter(img, 1.5) + 0.01 * np.random.default_rng(1).normal(size=img.shape)
    est = estimate_diameters(img)
    assert len(est.diameters_px) == 1, est.report()
    assert est.diameters_px[0] == pytest.approx(30.0, rel=0.03)


@pytest.mark.slow
def test_photoelastic_large_size_is_found():
    # render3d's photoelastic family at its own frame size (truth 30 / 60 px): the fringed
    # large discs were not found at all (one size, 30.1 px). Measured: 30.1 / 60.5 px
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from render3d import render_family

    img, _truth = next(iter(render_family("photoelastic", 1)))
    est = estimate_diameters(img)
    assert len(est.diameters_px) == 2, est.report()
    assert est.diameters_px[0] == pytest.approx(30.0, rel=0.03)
    assert est.diameters_px[1] == pytest.approx(60.0, rel=0.03)
    assert est.from_contacts == (True, True)


def _front_and_behind(behind_fraction: float, d_px: float = 30.0, seed: int = 0
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bead centres ``(y, x)``, px, and coherences: a hexagonal front layer of beads in
    contact (``d_px`` apart, coherence 0.9) and beads behind it seen through the gaps (at the
    centres of ``behind_fraction`` of the triangles between three front beads, coherence
    0.7: partly hidden, a partial outline)."""
    rng = np.random.default_rng(seed)
    front = np.array([(r * d_px * np.sqrt(3) / 2, c * d_px + d_px / 2 * (r % 2))
                      for r in range(12) for c in range(12)])
    gaps = front + [d_px / (2 * np.sqrt(3)), d_px / 2]
    behind = gaps[rng.random(len(gaps)) < behind_fraction]
    coh = np.r_[np.full(len(front), 0.9), np.full(len(behind), 0.7)]
    coh += 0.01 * rng.random(coh.size)
    return np.r_[front[:, 0], behind[:, 0]], np.r_[front[:, 1], behind[:, 1]], coh


def _small_size(y: np.ndarray, x: np.ndarray, coh: np.ndarray, trial_px: float) -> D._Size:
    empty = np.empty(0)
    _cov, found = D._measure((400, 400), {"S": (y, x, coh), "L": (empty, empty, empty)},
                             {"S": trial_px, "L": 2 * trial_px}, 2.5)
    return found["S"]


def test_front_beads_in_contact_among_many_behind_give_the_contact_distance():
    # half the gaps show a bead behind: 14 % of all beads have a neighbour within 7 % of
    # 30 px, under the 30 % of the plain test (the trial's 26.6 px stood: backlit frame 5
    # gave 26.6 px for 30); the front beads alone are in contact at 30 px
    y, x, coh = _front_and_behind(0.5)
    assert D._contact_distance(y, x, 26.6) is None
    size = _small_size(y, x, coh, 26.6)
    assert size.contact_px == pytest.approx(30.0, rel=0.01)
    assert size.front_px is None and size.front_only


def test_front_contact_distance_beyond_the_outline_tolerance_is_no_contact():
    # the same packing seen with a 40 px trial: beads whose outlines are within 30 % of 40 px
    # do not touch 30 px apart (in backlit frame 0 a 40 px trial's "large" beads, small
    # beads, had a front contact distance of 59 px); at 38 px, within 30 %, they do
    y, x, coh = _front_and_behind(0.5)
    assert D._front_contact_distance(y, x, 40.0, coh) == pytest.approx(30.0, rel=0.01)
    assert _small_size(y, x, coh, 40.0).contact_px is None
    assert _small_size(y, x, coh, 38.0).contact_px == pytest.approx(30.0, rel=0.01)


def test_remeasure_of_front_beads_needs_the_same_beads():
    # backlit frame 5: the winning trial's (26.6 px) small beads touch at 30.4 px; the 30.6 px
    # trial found as many beads measuring 32.6 px (within 7 %), but others (18 % shared):
    # beads apart, that its ring on their outline let through. It is no re-measure of them
    rng = np.random.default_rng(2)
    mine = rng.uniform(0, 400, (60, 2))
    others = rng.uniform(0, 400, (60, 2))
    won = D._Size(26.6, 30.4, None, 60, yx_px=mine, front_only=True)
    near = D._Size(30.6, 32.6, 32.6, 60, yx_px=others)
    assert D._remeasure(won, 60, [won, near]) == 30.4
    same = D._Size(30.6, 32.6, 32.6, 60, yx_px=mine + 1.0)
    assert D._remeasure(won, 60, [won, same]) == 32.6
    # all of a size's beads in contact (the plain test): re-measured as before
    plain = D._Size(26.6, 30.4, 30.4, 60, yx_px=mine)
    assert D._remeasure(plain, 60, [plain, near]) == 32.6


def test_remeasure_is_the_median_of_the_trials_about_the_diameter():
    # glass frame 5 (30 / 60 px): the winning 53.2 px trial measured its 52 large beads at
    # 55.3 px (its ring well inside the outline); the trial nearest 55.3 px, 53.5 px, at
    # 58.2 px; the trials about 60 px at 59.7-60.1. The median of the trials about the
    # diameter, chosen again about it, settles there (the nearest trial alone gave 58.2)
    won = D._Size(53.2, 55.3, 55.3, 52)
    sizes = [won, D._Size(53.5, 58.2, 58.2, 51), D._Size(57.8, 59.8, 59.8, 52),
             D._Size(50.3, 60.1, 60.1, 60), D._Size(61.2, 59.9, 59.9, 55),
             D._Size(52.8, 59.7, 59.7, 58), D._Size(60.7, 60.0, 60.0, 54),
             D._Size(61.2, 63.3, 63.3, 20)]  # too few beads: not used
    d = D._remeasure(won, 52, sizes)
    assert d == pytest.approx(59.85, abs=0.2)
    # no trial about the diameter: the nearest one, as before
    far = D._Size(20.0, 28.6, 28.6, 300)
    assert D._remeasure(D._Size(20.0, 28.0, None, 300), 300, [far]) == 28.6


@pytest.mark.slow
def test_hydrogel_frame_49_is_one_size():
    # the real hydrogel (one size) frame 49: a textured trial's "large" beads touched at
    # 38.45 px, 1.25 times its own small ones (30.8 px) but 1.26 times the trials' median
    # (30.5 px): a second size, had the ratio been read against the median. Measured 30.5 px
    # (the curated beads' nearest-neighbour median 30.3 px)
    import imageio.v3 as iio

    png = Path(__file__).resolve().parent / "data" / "hydrogel" / "frame49.png"
    est = estimate_diameters(iio.imread(png).astype(np.float32) / 255)
    assert len(est.diameters_px) == 1, est.report()
    assert est.diameters_px[0] == pytest.approx(30.3, rel=0.02)


def _size(trial_px: float, contact_px: float | None, front_px: float | None,
          beads: int) -> D._Size:
    return D._Size(trial_px, contact_px, front_px, beads)


def test_a_trial_that_measures_both_sizes_replaces_one_leaving_a_size_unmeasured():
    # rings, packing 10-12 frame 2: the best-covering trial's large beads do not touch (its
    # 46.3 px trial diameter stood for 60 px); a trial covering 95 % as much measures the same
    # small size and the large one
    best = (0.488, {"S": _size(23.1, 29.5, 29.5, 286), "L": _size(46.3, None, None, 35)})
    both = (0.465, {"S": _size(20.1, 23.1, 30.1, 181), "L": _size(40.2, 59.9, 59.9, 59)})
    low = (0.40, {"S": _size(26.6, 29.8, 29.8, 200), "L": _size(53.2, 60.0, 60.0, 60)})
    assert D._measured_better(best, [best, both, low]) is both
    # under 90 % of the winner's coverage: no
    assert D._measured_better(best, [best, low]) is best
    # a trial that measures the small size elsewhere (35 px, beyond 7 %) does not agree
    other = (0.47, {"S": _size(30.6, 35.0, 35.0, 100), "L": _size(61.2, 60.0, 60.0, 40)})
    assert D._measured_better(best, [best, other]) is best


def test_one_size_in_one_layer_or_beads_apart_keep_the_best_covering_trial():
    both = (0.46, {"S": _size(26.6, 29.8, 29.8, 80), "L": _size(53.2, 59.9, 59.9, 60)})
    # one size whose beads all touch at their front beads' distance: a movie of one size (or
    # textured large beads, sought by _textured_large)
    one = (0.47, {"L": _size(40.2, 59.7, 59.9, 130)})
    assert D._measured_better(one, [one, both]) is one
    # one size of beads of two sizes (backlit packing 20-22 frame 2: all beads' nearest
    # neighbours at 49.3 px, the front beads' at 59.9 px)
    mixed = (0.464, {"L": _size(40.2, 49.3, 59.9, 130)})
    assert D._measured_better(mixed, [mixed, both]) is both
    # two sizes apart: nothing measured to agree with
    apart = (0.47, {"S": _size(30.0, None, None, 100), "L": _size(60.0, None, None, 30)})
    assert D._measured_better(apart, [apart, both]) is apart
    # both sizes measured: the winner stands
    winner = (0.47, {"S": _size(30.6, 34.8, 34.8, 100), "L": _size(61.2, 61.4, 61.4, 36)})
    assert D._measured_better(winner, [winner, both]) is winner


def test_a_second_size_must_be_a_second_size():
    # a trial whose two sizes touch at distances under 1.25 apart measures one size twice
    best = (0.488, {"S": _size(23.1, 29.5, 29.5, 286), "L": _size(46.3, None, None, 35)})
    twice = (0.47, {"S": _size(26.6, 29.8, 29.8, 200), "L": _size(35.2, 33.0, 33.0, 60)})
    assert D._measured_better(best, [best, twice]) is best
