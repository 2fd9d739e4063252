"""Small fringed discs moved out of the neighbours they overlap (detect/rim.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from shearseg.errors import InputError
from shearseg.imaging.detect import circles
from shearseg.imaging.detect import silhouette as sil
from shearseg.imaging.detect.rim import (
    clear_of_neighbours,
    excess_overlap_px,
    pushed_clear,
    touching_overlap_px,
)

R_PX = 15.0


def test_touching_overlap_is_the_projection_of_touching_spheres() -> None:
    """Two spheres touching each other and the window (centres ``r`` behind it): the outlines'
    overlap in the window's plane, computed from the 3-D centres, equals
    ``(sqrt(r1) - sqrt(r2))^2`` (to rounding), and is 0 for one size."""
    for r1, r2 in ((15.0, 30.0), (11.0, 33.0), (7.5, 7.5)):
        d3 = r1 + r2
        dz = r2 - r1
        d_plane = np.sqrt(d3**2 - dz**2)
        np.testing.assert_allclose(touching_overlap_px(r1, r2), r1 + r2 - d_plane, rtol=1e-12)
    assert touching_overlap_px(12.0, 12.0) == 0.0
    with pytest.raises(InputError, match="positive"):
        touching_overlap_px(-1.0, 3.0)


def test_excess_overlap_sign() -> None:
    ex = excess_overlap_px(0.0, 0.0, R_PX, np.array([25.0, 30.0, 40.0]), np.zeros(3),
                           np.full(3, R_PX))
    np.testing.assert_allclose(ex, [5.0, 0.0, -10.0], atol=1e-12)  # px


def test_pushed_clear_touches_each_neighbour() -> None:
    """Out of one neighbour along the line of centres; into the pocket of two, touching both
    (to ``PUSH_TOL_PX``); a circle clear of its neighbours stays."""
    x, y = pushed_clear(8.0, 0.5, R_PX, np.array([0.0]), np.array([0.0]), np.array([R_PX]))
    assert np.hypot(x, y) == pytest.approx(2 * R_PX, abs=0.06)  # px
    assert np.arctan2(y, x) == pytest.approx(np.arctan2(0.5, 8.0), abs=1e-9)
    nx, ny = np.array([0.0, 2 * R_PX]), np.array([0.0, 0.0])
    x, y = pushed_clear(R_PX + 0.3, 20.0, R_PX, nx, ny, np.full(2, R_PX))
    d = np.hypot(nx - x, ny - y)
    np.testing.assert_allclose(d, 2 * R_PX, atol=0.06)  # px
    assert x == pytest.approx(R_PX + 0.3, abs=0.5) and y > 0
    x, y = pushed_clear(0.0, 0.0, R_PX, np.array([31.0]), np.array([0.0]), np.array([R_PX]))
    assert (x, y) == (0.0, 0.0)
    with pytest.raises(InputError, match="1-D"):
        pushed_clear(0.0, 0.0, R_PX, np.zeros(2), np.zeros(3), np.zeros(2))


def _seen_const(old: int, new: int):
    """``old`` rays seen at the start (x = 0), ``new`` anywhere else."""
    return lambda yy, xx: np.where(xx == 0.0, old, new)


def test_clear_of_neighbours_rules() -> None:
    """A disc 5 px into a neighbour moves only where the rim says so: more rays by
    ``more_rays``; as many where it cut ``deep_px`` in; never beyond ``max_move_px``, never onto
    gap; one below ``trigger_px``, or whose rim is seen by ``max_seen`` rays where it is, is
    not looked at."""
    nx, ny, nr = np.array([25.0]), np.array([0.0]), np.array([R_PX])
    x0, y0 = np.array([0.0]), np.array([0.0])
    ident = lambda x, y: (x, y)  # noqa: E731
    yes = lambda x, y: True  # noqa: E731
    x, y, m = clear_of_neighbours(x0, y0, R_PX, nx, ny, nr, ident, _seen_const(10, 14), yes)
    assert m[0] and x[0] == pytest.approx(-5.0, abs=0.06) and y[0] == 0.0
    _, _, m = clear_of_neighbours(x0, y0, R_PX, nx, ny, nr, ident, _seen_const(10, 13), yes)
    assert not m[0]
    _, _, m = clear_of_neighbours(x0, y0, R_PX, nx, ny, nr, ident, _seen_const(10, 10), yes,
                                  deep_px=5.0)
    assert m[0]
    _, _, m = clear_of_neighbours(x0, y0, R_PX, nx, ny, nr, ident, _seen_const(10, 40), yes,
                                  max_move_px=4.0)
    assert not m[0]
    _, _, m = clear_of_neighbours(x0, y0, R_PX, nx, ny, nr, ident, _seen_const(10, 40),
                                  lambda x, y: False)
    assert not m[0]
    _, _, m = clear_of_neighbours(x0, y0, R_PX, np.array([28.5]), ny, nr, ident,
                                  _seen_const(10, 40), yes)
    assert not m[0]  # 1.5 px in: below the trigger
    _, _, m = clear_of_neighbours(x0, y0, R_PX, nx, ny, nr, ident, _seen_const(20, 40), yes)
    assert not m[0]  # its rim is seen where it is: it sits on a disc
    with pytest.raises(InputError, match="1-D"):
        clear_of_neighbours(np.zeros(2), np.zeros(3), R_PX, nx, ny, nr, ident,
                            _seen_const(0, 0), yes)


def _discs(shape: tuple[int, int], centres: list[tuple[float, float]]) -> np.ndarray:
    """Plain discs (0.45) of radius ``R_PX`` at ``(y, x)`` on a gap of 0.04, each with one dark
    band across it (a low fringe order), supersampled 4 x 4 and blurred 0.8 px."""
    ss = 4
    rs, cs = np.mgrid[0:shape[0] * ss, 0:shape[1] * ss].astype(float)
    rs, cs = (rs + 0.5) / ss - 0.5, (cs + 0.5) / ss - 0.5
    img = np.full(rs.shape, 0.04)
    for y, x in centres:
        rho = np.hypot(rs - y, cs - x)
        img[rho <= R_PX] = (0.25 + 0.2 * np.cos(np.pi * (cs - x) / R_PX) ** 2)[rho <= R_PX]
    img = img.reshape(shape[0], ss, shape[1], ss).mean(axis=(1, 3))
    return ndimage.gaussian_filter(img, 0.8)


def _mechanism(img: np.ndarray, truths: list[tuple[float, float]]):
    """The refit, rim and gap tests of ``FringedPath._clear_small`` on ``img``."""
    smooth = ndimage.gaussian_filter(img, sil.SMOOTH_SIGMA_PX)
    ty, tx = np.array([t[0] for t in truths]), np.array([t[1] for t in truths])
    lev = sil.silhouette_levels(smooth, ty, tx, R_PX)
    assert lev.usable

    def refit(x: float, y: float) -> tuple[float, float]:
        yn, xn = circles._gap_first_centres(img, np.array([y]), np.array([x]), R_PX, lev,
                                            smooth, 4.5)
        return float(xn[0]), float(yn[0])

    def seen(yy: np.ndarray, xx: np.ndarray) -> np.ndarray:
        return circles._rim_seen(smooth, lev, yy, xx, R_PX)

    def clear_inside(x: float, y: float) -> bool:
        return bool(sil.gap_inside(smooth, np.array([y]), np.array([x]), R_PX, lev.reach,
                                   1.5)[0] <= 0.002)

    return refit, seen, clear_inside


def test_a_disc_detected_in_its_neighbour_goes_back_to_its_rim() -> None:
    """Three touching discs; the first detected 5 px into the second (as a low-order fringed
    disc's template peak can be): it goes back onto its own outline (within 0.3 px); the
    others, where they are, stay."""
    a, b = (40.3, 35.6), (40.3, 35.6 + 2 * R_PX + 0.2)
    c = (40.3 + np.sqrt((2 * R_PX + 0.2) ** 2 - (R_PX + 0.1) ** 2), 35.6 + R_PX + 0.1)
    img = _discs((90, 100), [a, b, c])
    refit, seen, clear_inside = _mechanism(img, [a, b, c])
    x0 = np.array([a[1] + 5.0, b[1], c[1]])
    y0 = np.array([a[0], b[0], c[0]])
    x, y, moved = clear_of_neighbours(x0, y0, R_PX, np.zeros(0), np.zeros(0), np.zeros(0),
                                      refit, seen, clear_inside)
    assert moved.tolist() == [True, False, False]
    assert np.hypot(x[0] - a[1], y[0] - a[0]) < 0.3  # px


def test_a_disc_under_a_false_neighbour_stays() -> None:
    """A disc found on its outline and a detection 8 px into it where there is no disc (as a
    disc behind a front one is found): pushing the disc off would leave its rim, so it
    stays."""
    a = (40.3, 45.6)
    img = _discs((90, 100), [a])
    refit, seen, clear_inside = _mechanism(img, [a])
    x, y, moved = clear_of_neighbours(np.array([a[1]]), np.array([a[0]]), R_PX,
                                      np.array([a[1] + 22.0]), np.array([a[0]]),
                                      np.array([R_PX]), refit, seen, clear_inside)
    assert not moved[0] and x[0] == a[1] and y[0] == a[0]
