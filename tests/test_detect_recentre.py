"""Small fringed discs re-centred from a little further off (detect/recentre.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from shearseg.errors import InputError
from shearseg.imaging.detect.recentre import BAND_PX, deepest_cut_px, recentred_wide
from shearseg.imaging.detect.rim import excess_overlap_px
from shearseg.imaging.detect.silhouette import SilhouetteLevels, silhouette_centres

R_PX = 15.0
GAP, FACE = 0.05, 0.4


def _disc_frame(cy_px: float, cx_px: float) -> np.ndarray:
    """A bright disc of radius R_PX on a dark gap, blurred (read as the smoothed frame)."""
    yy, xx = np.mgrid[0:64, 0:64].astype(np.float64)
    img = np.where(np.hypot(yy - cy_px, xx - cx_px) <= R_PX, FACE, GAP)
    return ndimage.gaussian_filter(img, 0.8)


def test_deepest_cut_is_the_deepest_excess_overlap() -> None:
    rng = np.random.default_rng(3)
    x, y = rng.uniform(0, 80, 6), rng.uniform(0, 80, 6)
    nx, ny, nr = rng.uniform(0, 80, 9), rng.uniform(0, 80, 9), rng.choice([15.0, 30.0], 9)
    cut = deepest_cut_px(x, y, R_PX, nx, ny, nr)
    for i in range(x.size):
        assert cut[i] == pytest.approx(excess_overlap_px(x[i], y[i], R_PX, nx, ny, nr).max(),
                                       abs=1e-12)
    # each circle is not measured against the bead it is (skip), -1 measures all
    skip = np.array([0, -1, 2, -1, -1, -1])
    cut_s = deepest_cut_px(nx[:6], ny[:6], R_PX, nx, ny, nr, skip=skip)
    keep0 = np.arange(9) != 0
    assert cut_s[0] == pytest.approx(
        excess_overlap_px(nx[0], ny[0], R_PX, nx[keep0], ny[keep0], nr[keep0]).max(), abs=1e-12)
    assert cut_s[1] >= R_PX + nr[1] - 2.6  # measured against itself: cuts all the way
    assert np.isneginf(deepest_cut_px(x, y, R_PX, np.zeros(0), np.zeros(0), np.zeros(0))).all()
    with pytest.raises(InputError, match="1-D"):
        deepest_cut_px(x, y[:3], R_PX, nx, ny, nr)


def _case(x0: float = 22.0, **kw: object) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Disc 0 at (x0, 0) refitted 2 px to the left, disc 1 at (50, 0) likewise (towards disc
    0); the rim is seen along 30 rays at x = x0 - 2, 20 elsewhere; no gap inside (all
    overridable). From x0 = 22 disc 0 cuts 2 px into disc 1 and the move takes it to
    touching."""
    args: dict = dict(refit=lambda y, x: (y, x - 2.0),
                      seen=lambda y, x: np.where(x == x0 - 2.0, 30, 20),
                      gap_inside=lambda y, x: np.zeros(x.size, bool))
    args.update(kw)
    return recentred_wide(np.array([x0, 50.0]), np.zeros(2), R_PX, np.array([x0, 50.0]),
                          np.zeros(2), np.full(2, R_PX), **args)


def test_recentred_wide_moves_where_the_rim_agrees() -> None:
    x, y, moved = _case()
    np.testing.assert_array_equal(x, [20.0, 50.0])
    np.testing.assert_array_equal(moved, [True, False])
    np.testing.assert_array_equal(y, [0.0, 0.0])
    # too few more rays of the rim seen: 30 - 20 = 10 < 11
    assert not _case(more_rays=11)[2].any()
    # a move further than max_move_px
    assert not _case(max_move_px=1.9)[2].any()
    # gap inside the new circle: a disc's face never falls to the gap
    assert not _case(gap_inside=lambda y, x: np.ones(x.size, bool))[2].any()


def test_recentred_wide_keeps_discs_touching() -> None:
    """A move that cuts deeper into a neighbour (disc 0 from 22 to 24, cut 2 -> 4 px) or
    leaves one it touched (from 20 to 18, cut 0 -> -2 px) is refused, unless ``touch_px``
    allows that far from touching."""
    deeper = dict(refit=lambda y, x: (y, np.where(x == 22.0, 24.0, x)),
                  seen=lambda y, x: np.where(x == 24.0, 30, 20))
    assert not _case(**deeper)[2].any()
    assert _case(touch_px=4.0, **deeper)[2][0]
    assert not _case(x0=20.0)[2].any()
    x, _, moved = _case(x0=20.0, touch_px=2.0)
    np.testing.assert_array_equal(moved, [True, False])
    assert x[0] == 18.0
    # with no other bead, nothing to touch
    x, _, moved = recentred_wide(np.array([22.0]), np.zeros(1), R_PX, np.array([22.0]),
                                 np.zeros(1), np.full(1, R_PX), lambda y, x: (y, x - 2.0),
                                 lambda y, x: np.where(x == 20.0, 30, 20),
                                 lambda y, x: np.zeros(x.size, bool))
    assert moved[0] and x[0] == 20.0


def test_recentred_wide_checks_its_input() -> None:
    with pytest.raises(InputError, match="first of the beads"):
        recentred_wide(np.zeros(3), np.zeros(3), R_PX, np.zeros(2), np.zeros(2), np.zeros(2),
                       lambda y, x: (y, x), lambda y, x: np.zeros(x.size, int),
                       lambda y, x: np.zeros(x.size, bool))
    with pytest.raises(InputError, match="max_move_px"):
        _case(max_move_px=0.0)
    with pytest.raises(InputError, match="touch_px"):
        _case(touch_px=-1.0)


def test_a_wider_band_reaches_a_rim_the_usual_band_misses() -> None:
    """From 2.5 px off, the far side's rim lies beyond the usual 2 px band: the fit on the gap
    within BAND_PX finds the disc's centre, the usual band stops short (what the rule's
    refit is for)."""
    cy, cx = 31.3, 32.6
    smooth = _disc_frame(cy, cx)
    lev = SilhouetteLevels(GAP, FACE, FACE)
    start = (np.array([cy + 0.8]), np.array([cx - 2.4]))
    y, x, _ = silhouette_centres(smooth, *start, R_PX, lev, smooth=smooth, valleys=False,
                                 band_px=BAND_PX, max_shift_px=4.5, n_pass=3)
    assert np.hypot(y[0] - cy, x[0] - cx) < 0.05  # px
    y2, x2, _ = silhouette_centres(smooth, *start, R_PX, lev, smooth=smooth, valleys=False,
                                   band_px=2.0, max_shift_px=4.5, n_pass=1)
    y3, x3, _ = silhouette_centres(smooth, *start, R_PX, lev, smooth=smooth, valleys=False,
                                   band_px=BAND_PX, max_shift_px=4.5, n_pass=1)
    assert np.hypot(y3[0] - cy, x3[0] - cx) < np.hypot(y2[0] - cy, x2[0] - cx)
