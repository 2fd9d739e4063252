"""Centres of fringed discs on the fringed path (``shearseg.imaging.detect.fringed``).

Scenes are made here: bright discs on a dark gap (0.05), each face carrying a dark ring
fringe near its rim (above the gap), blurred 0.8 px, with known sub-pixel centres. Units: px.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from shearseg.imaging.detect.circles import _gap_first_centres, _smoothed
from shearseg.imaging.detect.silhouette import silhouette_centres, silhouette_levels

GAP = 0.05
R_LARGE_PX = 30.0
R_SMALL_PX = 15.0


def _ringed_large_discs(n_ring: int = 7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A frame of 6 large discs, each ringed by ``n_ring`` touching small discs (the gap
    shows between them), each face ``0.5`` less a dark ring fringe (``0.25`` deep, 1.5 px
    wide) at 0.85 of a large disc's radius and 0.7 of a small one's; returns the frame and
    the large and small centres ``(n, 2)`` ``(y, x)``, px."""
    yy, xx = np.mgrid[0:300, 0:440].astype(float)
    img = np.full(yy.shape, GAP)
    large = np.array([(75.0 + 150 * i + 0.3 * j, 75.0 + 145 * j + 0.2 * i)
                      for i in range(2) for j in range(3)])
    a = np.arange(n_ring) * 2 * np.pi / n_ring + 0.3
    small = np.concatenate([c + (R_LARGE_PX + R_SMALL_PX) * np.c_[np.sin(a), np.cos(a)]
                            for c in large])

    def disc(img: np.ndarray, c: np.ndarray, r_px: float, fringe: float) -> np.ndarray:
        d = np.hypot(yy - c[0], xx - c[1])
        face = 0.5 - 0.25 * np.exp(-np.minimum(0.5 * ((d - fringe * r_px) / 1.5) ** 2, 50.0))
        return np.where(d <= r_px, face, img)

    for c in small:
        img = disc(img, c, R_SMALL_PX, 0.7)
    for c in large:
        img = disc(img, c, R_LARGE_PX, 0.85)
    return ndimage.gaussian_filter(img, 0.8), large, small


def _levels_and_smooth(img: np.ndarray, large: np.ndarray, small: np.ndarray):
    smooth = _smoothed(img.astype(np.float32))
    levels = silhouette_levels(
        smooth, np.r_[large[:, 0], small[:, 0]], np.r_[large[:, 1], small[:, 1]],
        np.r_[np.full(len(large), R_LARGE_PX), np.full(len(small), R_SMALL_PX)])
    return smooth, levels


def test_gap_first_brings_discs_far_off_back() -> None:
    """Large discs started 5 px off their centre, ringed by touching neighbours: fitted with
    the valleys from there, the dark fringe near the rim and the neighbours' slopes hold some
    1-3 px off; fitted on the gap first (the valleys are searched within 2 px of the circle
    only), all come back within 0.2 px."""
    img, large, small = _ringed_large_discs()
    smooth, levels = _levels_and_smooth(img, large, small)
    th = np.arange(len(large)) * 1.1
    y0, x0 = large[:, 0] + 5 * np.sin(th), large[:, 1] + 5 * np.cos(th)
    y1, x1, _ = silhouette_centres(img, y0, x0, R_LARGE_PX, levels, smooth=smooth,
                                   max_shift_px=9.0)
    # (the scene is one where fitting with the valleys at once fails)
    assert np.hypot(y1 - large[:, 0], x1 - large[:, 1]).max() > 1.0
    y2, x2 = _gap_first_centres(img, y0, x0, R_LARGE_PX, levels, smooth, 9.0)
    assert np.hypot(y2 - large[:, 0], x2 - large[:, 1]).max() < 0.2


def test_gap_first_leaves_discs_near_their_centre_as_the_valleys_fit() -> None:
    """Started within the valleys' band (1 px off), the gap-first fit is the plain fit with
    the valleys, bit for bit."""
    img, large, small = _ringed_large_discs()
    smooth, levels = _levels_and_smooth(img, large, small)
    th = np.arange(len(large)) * 0.7
    y0, x0 = large[:, 0] + np.sin(th), large[:, 1] + np.cos(th)
    y1, x1, _ = silhouette_centres(img, y0, x0, R_LARGE_PX, levels, smooth=smooth,
                                   max_shift_px=9.0)
    y2, x2 = _gap_first_centres(img, y0, x0, R_LARGE_PX, levels, smooth, 9.0)
    near = np.hypot(y2 - y0, x2 - x0) < 2.0
    assert near.all()
    np.testing.assert_array_equal(y2, y1)
    np.testing.assert_array_equal(x2, x1)


def test_gap_first_fit_runs_until_the_gap_alone_has_brought_the_disc_in() -> None:
    """Large discs ringed by 10 touching neighbours (little gap shows), started 6 px off:
    in the default 3 passes the gap alone moves some of them less than the valleys' 2 px
    band, where the valleys would then hold them 4-5 px off; the gap-first fit takes the
    gap alone to convergence (``_SHIFT_PASSES``) and all come back within 0.2 px."""
    img, large, small = _ringed_large_discs(n_ring=10)
    smooth, levels = _levels_and_smooth(img, large, small)
    th = np.arange(len(large)) * 1.1
    y0, x0 = large[:, 0] + 6 * np.sin(th), large[:, 1] + 6 * np.cos(th)
    y1, x1, _ = silhouette_centres(img, y0, x0, R_LARGE_PX, levels, smooth=smooth,
                                   valleys=False, band_px=2.0, max_shift_px=9.0, n_pass=3)
    # (the scene is one where 3 passes of the gap alone stop short of the band)
    assert np.hypot(y1 - y0, x1 - x0).min() < 2.0
    y2, x2 = _gap_first_centres(img, y0, x0, R_LARGE_PX, levels, smooth, 9.0)
    assert np.hypot(y2 - large[:, 0], x2 - large[:, 1]).max() < 0.2
