"""Joint fit of touching discs' centres with their contacts (detect/contact_fit.py)."""

import numpy as np
from scipy import ndimage

from shearseg.imaging.detect.contact_fit import contact_centres, rim_information
from shearseg.imaging.detect.silhouette import SilhouetteLevels, rays_for


def _hex_row(n_rows: int = 4, n_cols: int = 6, r: float = 15.0) -> np.ndarray:
    """Centres (x, y) of touching discs on a triangular lattice, px."""
    pts = [(2 * r * (c + 0.5 * (k % 2)), np.sqrt(3) * r * k)
           for k in range(n_rows) for c in range(n_cols)]
    return np.array(pts) + 40.0


def test_contacts_pull_noisy_touching_discs_to_their_lattice():
    truth = _hex_row()
    rng = np.random.default_rng(7)
    start = truth + rng.normal(0, 0.3, truth.shape)
    info = np.tile(np.eye(2) * 30.0, (len(truth), 1, 1))
    x, y, n = contact_centres(start[:, 0], start[:, 1], np.full(len(truth), 15.0), info)
    before = np.sqrt(np.mean(np.sum((start - truth) ** 2, axis=1)))
    after = np.sqrt(np.mean((x - truth[:, 0]) ** 2 + (y - truth[:, 1]) ** 2))
    assert n > 40  # every touching pair of the lattice
    assert after < 0.75 * before


def test_contacts_leave_discs_a_gap_apart():
    info = np.tile(np.eye(2) * 30.0, (2, 1, 1))
    x0, y0 = np.array([50.0, 81.5]), np.array([50.0, 50.0])
    x, y, n = contact_centres(x0, y0, np.array([15.0, 15.0]), info)
    assert n == 0
    np.testing.assert_array_equal(x, x0)
    np.testing.assert_array_equal(y, y0)


def test_contacts_drop_a_pair_beyond_the_cut():
    # read 0.75 px from touching, within the tolerance but beyond the cut: untouched, while
    # one read 0.2 px from touching is pulled to it
    info = np.tile(np.eye(2) * 30.0, (2, 1, 1))
    x, _, n = contact_centres(np.array([0.0, 30.75]), np.zeros(2), np.full(2, 15.0), info,
                              cut_px=0.7)
    x2, _, n2 = contact_centres(np.array([0.0, 30.2]), np.zeros(2), np.full(2, 15.0), info,
                                cut_px=0.7)
    np.testing.assert_array_equal(x, [0.0, 30.75])
    assert n == 0 and n2 == 1
    assert abs((x2[1] - x2[0]) - 30.0) < 0.05


def test_held_centre_stays_and_its_neighbour_moves():
    info = np.tile(np.eye(2) * 30.0, (2, 1, 1))
    x, y, _ = contact_centres(np.array([10.0, 39.6]), np.array([10.0, 10.0]),
                              np.full(2, 15.0), info, fixed=np.array([True, False]))
    assert x[0] == 10.0 and y[0] == 10.0
    # pulled by the contact's weight against its own: 0.4 * 100 / (100 + 30)
    assert abs(x[1] - (39.6 + 0.4 * 100 / 130)) < 0.01


def test_contacts_weigh_each_disc_by_its_own_rim():
    # disc 0 knows its x well, disc 1 badly: the contact corrects disc 1
    info = np.array([np.diag([1000.0, 30.0]), np.diag([1.0, 30.0])])
    x, _, _ = contact_centres(np.array([0.0, 29.5]), np.zeros(2), np.full(2, 15.0), info)
    assert abs(x[0]) < 0.01
    assert abs(x[1] - 30.0) < 0.02


def test_far_moves_keep_their_centres():
    info = np.tile(np.eye(2) * 30.0, (2, 1, 1))
    x, _, _ = contact_centres(np.array([0.0, 30.7]), np.zeros(2), np.full(2, 15.0), info,
                              cut_px=2.0, max_move_px=0.1)
    np.testing.assert_array_equal(x, [0.0, 30.7])


def test_rim_information_of_an_isolated_and_a_touching_disc():
    yy, xx = np.mgrid[0:80, 0:110]
    img = np.where(np.hypot(yy - 40.2, xx - 30.3) <= 15, 0.4, 0.05)
    img = np.where(np.hypot(yy - 40.2, xx - 60.3) <= 15, 0.4, img)
    far = np.where(np.hypot(yy - 40.2, xx - 30.3) <= 15, 0.4, 0.05)
    lev = SilhouetteLevels(0.05, 0.4, 0.4)
    sm_far = ndimage.gaussian_filter(far, 0.8)
    info = rim_information(sm_far, np.array([40.2]), np.array([30.3]), 15.0, lev)[0]
    n = rays_for(15.0)
    np.testing.assert_allclose(info, np.eye(2) * (n / 2 + 3.0) / 0.36, rtol=0.05, atol=1e-6)
    sm = ndimage.gaussian_filter(img, 0.8)
    pair = rim_information(sm, np.array([40.2]), np.array([30.3]), 15.0, lev)[0]
    # the neighbour hides part of the rim along x (no valley between two flat faces that
    # merge): less information along the pair's axis than across it
    assert pair[0, 0] <= info[0, 0] + 1e-9
    assert pair[0, 0] < pair[1, 1] * 1.01
