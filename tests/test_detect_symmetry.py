"""Centres of fringed discs from the point symmetry of their faces (detect/symmetry.py)."""

import numpy as np
import pytest
from scipy import ndimage

from shearseg.errors import InputError
from shearseg.imaging.detect import symmetry as sym


def _fringed(cy: float, cx: float, r: float = 15.0, shape=(80, 90), seed: int = 0,
             symmetric: bool = True) -> np.ndarray:
    """A disc whose fringes are point symmetric about ``(cy, cx)`` (or not), blurred."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    rho2 = ((yy - cy) ** 2 + (xx - cx) ** 2) / r**2
    th = np.arctan2(yy - cy, xx - cx)
    ang = 2 * np.cos(2 * th) if symmetric else 2 * np.cos(th)
    img = np.where(rho2 <= 1, 0.3 + 0.25 * np.cos(2 * np.pi * 1.5 * rho2 + ang), 0.04)
    return ndimage.gaussian_filter(img, 0.8) + rng.normal(0, 0.005, shape)


@pytest.mark.parametrize(("dy", "dx"), [(0.7, -0.6), (-1.2, 0.3), (2.4, 1.8)])
def test_symmetric_disc_found_from_off_centre(dy: float, dx: float) -> None:
    cy, cx = 40.3, 44.6
    img = _fringed(cy, cx)
    y, x, moved = sym.symmetric_centres(img, np.array([cy + dy]), np.array([cx + dx]), 15.0)
    assert moved[0]
    assert np.hypot(y[0] - cy, x[0] - cx) < 0.05


def test_asymmetric_face_keeps_its_centre() -> None:
    img = _fringed(40.3, 44.6, symmetric=False)
    y0, x0 = np.array([41.0]), np.array([44.0])
    assert sym.symmetry_cost(img, y0, x0, 15.0)[0] > sym.MAX_COST
    y, x, moved = sym.symmetric_centres(img, y0, x0, 15.0)
    assert not moved[0] and y[0] == y0[0] and x[0] == x0[0]


def test_face_cut_by_the_frame_is_not_moved() -> None:
    img = _fringed(12.0, 44.6)
    y, x, moved = sym.symmetric_centres(img, np.array([12.5]), np.array([44.0]), 15.0)
    assert not moved[0] and y[0] == 12.5


def test_kernel_matches_reference() -> None:
    img = _fringed(40.3, 44.6, seed=3)
    gy, gx = np.gradient(img)
    vy, vx = sym._half_disc(15.0)
    y0 = np.array([41.0, 39.2, 5.0, 40.3])
    x0 = np.array([44.0, 46.1, 3.0, 44.6])
    yk, xk = sym._gauss_newton(img, gy, gx, y0, x0, vy, vx, 6)
    yr, xr = sym._gauss_newton_py(img, gy, gx, y0, x0, vy, vx, 6)
    np.testing.assert_allclose(yk, yr, atol=1e-9)
    np.testing.assert_allclose(xk, xr, atol=1e-9)


def test_bad_input() -> None:
    img = np.zeros((40, 40))
    with pytest.raises(InputError):
        sym.symmetric_centres(img, np.zeros(2), np.zeros(3), 15.0)
    with pytest.raises(InputError):
        sym.symmetric_centres(img, np.zeros(1), np.zeros(1), 1.0)
    with pytest.raises(InputError):
        sym.symmetric_centres(img, np.zeros(1), np.zeros(1), 15.0, max_move_px=0.0)


def test_cost_kernel_matches_reference() -> None:
    img = _fringed(40.3, 44.6, seed=5)
    vy, vx = sym._half_disc(15.0)
    rng = np.random.default_rng(1)
    y = np.r_[rng.uniform(0, 80, 20), 40.3]
    x = np.r_[rng.uniform(0, 90, 20), 44.6]
    np.testing.assert_allclose(sym._cost_kernel(img, y, x, vy, vx),
                               sym._symmetry_cost_py(img, y, x, vy, vx), rtol=1e-9, atol=1e-12)
    assert sym.symmetry_cost(img, np.array([40.3]), np.array([44.6]), 15.0)[0] < 0.01


def test_nearby_moves_an_asymmetric_detection_to_the_face_beside_it() -> None:
    img = _fringed(40.3, 44.6)
    y0, x0 = np.array([46.5]), np.array([39.0])  # 8 px off: outside the steps' basin
    y, x, moved = sym.symmetric_nearby(img, y0, x0, 15.0, 25.5, np.zeros(0), np.zeros(0), 40.0)
    assert moved[0] and np.hypot(y[0] - 40.3, x[0] - 44.6) < 0.05
    # not where a bead found lies already
    y, x, moved = sym.symmetric_nearby(img, y0, x0, 15.0, 25.5, np.array([40.0]),
                                       np.array([45.0]), 40.0)
    assert not moved[0] and y[0] == y0[0]


def test_nearby_not_blocked_by_a_bead_whose_face_is_cut() -> None:
    img = _fringed(40.3, 44.6)
    # a bead 15 px off the disc: its face is not symmetric (the disc's outline cuts it)
    y, x, moved = sym.symmetric_nearby(img, np.array([46.5, 40.3]), np.array([39.0, 59.6]),
                                       15.0, 25.5, np.zeros(0), np.zeros(0), 40.0)
    assert moved[0] and np.hypot(y[0] - 40.3, x[0] - 44.6) < 0.05
    assert x[1] == 59.6 or np.hypot(y[1] - 40.3, x[1] - 44.6) > 25


def test_nearby_does_not_find_a_disc_found_twice() -> None:
    img = _fringed(40.3, 44.6)
    # the disc found at its centre, and a second detection 8 px off it
    y, x, moved = sym.symmetric_nearby(img, np.array([40.3, 46.5]), np.array([44.6, 39.0]),
                                       15.0, 25.5, np.zeros(0), np.zeros(0), 40.0)
    assert not moved.any()
