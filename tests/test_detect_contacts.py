"""Small discs moved to where they touch their neighbours (detect/contacts.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from shearseg.errors import InputError
from shearseg.imaging.detect import contacts
from shearseg.imaging.detect.contacts import rim_seen_centres, touching_centres, touching_places
from shearseg.imaging.detect.silhouette import SilhouetteLevels

R_PX = 15.0
GAP = 0.05
LEVELS = SilhouetteLevels(gap=GAP, floor=0.2, face=0.4)
CENTRE = (50.0, 50.0)  # (x, y) of the disc the three neighbours touch
ANGLES = np.deg2rad([90.0, 210.0, 330.0])
NX = CENTRE[0] + 2 * R_PX * np.cos(ANGLES)
NY = CENTRE[1] + 2 * R_PX * np.sin(ANGLES)


def _face(yy: np.ndarray, xx: np.ndarray, cx: float, cy: float) -> np.ndarray:
    """Fringes about ``(cx, cy)``: rings and a weak odd term (not point symmetric)."""
    rho, th = np.hypot(yy - cy, xx - cx), np.arctan2(yy - cy, xx - cx)
    return 0.33 + 0.08 * np.cos(0.9 * rho) + 0.02 * (rho / R_PX) * np.cos(th)


def _frame(disc_xy: tuple[float, float], fringe_xy: tuple[float, float],
           holes: bool = False) -> np.ndarray:
    """The three neighbours and one disc outlined about ``disc_xy`` with fringes about
    ``fringe_xy`` (with ``holes``, two spots of the gap's level 6 px either side of it), on
    the gap, blurred as the smoothed frame."""
    yy, xx = np.mgrid[0:110, 0:100].astype(np.float64)
    img = np.full(yy.shape, GAP)
    for x, y in zip(NX, NY, strict=True):
        inside = np.hypot(yy - y, xx - x) <= R_PX
        img[inside] = _face(yy, xx, x, y)[inside]
    inside = np.hypot(yy - disc_xy[1], xx - disc_xy[0]) <= R_PX
    img[inside] = _face(yy, xx, *fringe_xy)[inside]
    if holes:
        for dx in (-6.0, 6.0):
            img[np.hypot(yy - fringe_xy[1], xx - fringe_xy[0] - dx) <= 2.5] = GAP
    return ndimage.gaussian_filter(img, 0.8)


def _run(img: np.ndarray, det_xy: tuple[float, float]):
    x = np.concatenate([[det_xy[0]], NX])
    y = np.concatenate([[det_xy[1]], NY])
    return touching_centres(img, LEVELS, R_PX, R_PX, x, y, np.zeros(0), np.zeros(0), 30.0)


def test_touching_places_lie_at_the_touching_distance_of_two_beads() -> None:
    rng = np.random.default_rng(5)
    nx, ny = rng.uniform(0, 60, 7), rng.uniform(0, 60, 7)
    nd = rng.choice([30.0, 42.4], 7)
    p = touching_places(30.0, 30.0, nx, ny, nd, 0.0, 40.0)
    assert p.shape[0] > 0
    # each place touches at least two of the beads (to rounding)
    d = np.hypot(p[:, :1] - nx[None, :], p[:, 1:] - ny[None, :])
    assert (np.sum(np.abs(d - nd[None, :]) < 1e-9, axis=1) >= 2).all()
    # a brute-force reference: every pair's intersections within the distances asked
    ref = []
    for a in range(7):
        for b in range(a + 1, 7):
            for t in np.linspace(0, 2 * np.pi, 20000, endpoint=False):
                q = (nx[a] + nd[a] * np.cos(t), ny[a] + nd[a] * np.sin(t))
                if abs(np.hypot(q[0] - nx[b], q[1] - ny[b]) - nd[b]) < 0.01:
                    ref.append(q)
    ref = np.array(ref)
    ref = ref[np.hypot(ref[:, 0] - 30.0, ref[:, 1] - 30.0) <= 40.0]
    near = np.hypot(ref[:, :1] - p[None, :, 0], ref[:, 1:] - p[None, :, 1]).min(axis=1)
    assert near.max() < 0.1
    # the distance window
    q = touching_places(30.0, 30.0, nx, ny, nd, 5.0, 9.0)
    m = np.hypot(q[:, 0] - 30.0, q[:, 1] - 30.0)
    assert ((m >= 5.0) & (m <= 9.0)).all()
    with pytest.raises(InputError, match="1-D"):
        touching_places(0.0, 0.0, nx, ny[:3], nd)


def test_a_disc_merged_off_its_place_moves_to_where_it_touches_three() -> None:
    # the detection sits 4 px towards the neighbour below, cutting 4 px into it
    img = _frame(CENTRE, CENTRE)
    x, y, moved = _run(img, (CENTRE[0], CENTRE[1] + 4.0))
    assert moved[0] and not moved[1:].any()
    assert np.hypot(x[0] - CENTRE[0], y[0] - CENTRE[1]) < 1e-6
    np.testing.assert_array_equal(x[1:], NX)


def test_a_detection_that_does_not_cut_stays() -> None:
    img = _frame(CENTRE, CENTRE)
    x, y, moved = _run(img, (CENTRE[0], CENTRE[1] + 0.9))
    assert not moved.any()
    assert y[0] == CENTRE[1] + 0.9


def test_a_face_symmetric_about_the_detection_keeps_it(monkeypatch: pytest.MonkeyPatch) -> None:
    # the disc is where the detection is (its fringes about it), not at the touching place
    det = (CENTRE[0], CENTRE[1] + 4.0)
    img = _frame(det, det)
    assert not _run(img, det)[2].any()
    # the symmetry alone keeps it: without the gap and rim tests it still stays ...
    monkeypatch.setattr(contacts, "_SILHOUETTE_GAP_INSIDE", 1.0)
    monkeypatch.setattr(contacts, "MIN_RIM_RAYS", 0)
    assert not _run(img, det)[2].any()
    # ... and moves where the symmetry is not asked
    monkeypatch.setattr(contacts, "SYMMETRY_GAIN", -10.0)
    assert _run(img, det)[2][0]


def test_the_place_must_be_a_face_without_gap_inside(monkeypatch: pytest.MonkeyPatch) -> None:
    # a face symmetric about the touching place, with the gap showing through it: no disc
    det = (CENTRE[0], CENTRE[1] + 4.0)
    assert _run(_frame(CENTRE, CENTRE), det)[2][0]
    img = _frame(CENTRE, CENTRE, holes=True)
    assert not _run(img, det)[2].any()
    # (what keeps it is the gap inside)
    monkeypatch.setattr(contacts, "_SILHOUETTE_GAP_INSIDE", 1.0)
    assert _run(img, det)[2][0]


def test_touching_centres_checks_its_input() -> None:
    img = _frame(CENTRE, CENTRE)
    with pytest.raises(InputError, match="1-D"):
        touching_centres(img, LEVELS, R_PX, R_PX, np.zeros(3), np.zeros(2), np.zeros(0),
                         np.zeros(0), 30.0)
    x, y, moved = touching_centres(img, LEVELS, R_PX, R_PX, np.zeros(0), np.zeros(0),
                                   np.zeros(0), np.zeros(0), 30.0)
    assert x.size == y.size == moved.size == 0


def _alone() -> np.ndarray:
    """One disc about CENTRE, fringes about it, on the gap, blurred as the smoothed frame."""
    yy, xx = np.mgrid[0:110, 0:100].astype(np.float64)
    img = np.full(yy.shape, GAP)
    inside = np.hypot(yy - CENTRE[1], xx - CENTRE[0]) <= R_PX
    img[inside] = _face(yy, xx, *CENTRE)[inside]
    return ndimage.gaussian_filter(img, 0.8)


def _far(img: np.ndarray, x: np.ndarray, y: np.ndarray):
    return rim_seen_centres(img, LEVELS, R_PX, R_PX, x, y, np.zeros(0), np.zeros(0), 30.0)


def test_a_detection_that_sees_no_rim_moves_to_the_circle_that_does(
        monkeypatch: pytest.MonkeyPatch) -> None:
    det = (CENTRE[0] + 6.0, CENTRE[1] - 2.0)
    img = _alone()
    x, y, moved = _far(img, np.array([det[0]]), np.array([det[1]]))
    assert moved[0]
    assert np.hypot(x[0] - CENTRE[0], y[0] - CENTRE[1]) < 0.3
    # one that sees its rim is not looked at
    x, y, moved = _far(img, np.array([CENTRE[0] + 0.5]), np.array([CENTRE[1]]))
    assert not moved.any() and x[0] == CENTRE[0] + 0.5
    # a circle that would cut into a bead found is not taken
    nb = (CENTRE[0] - 26.0, CENTRE[1])
    assert not _far(img, np.array([det[0], nb[0]]), np.array([det[1], nb[1]]))[2][0]
    # nor one whose face is not the more symmetric by FAR_SYMMETRY_GAIN
    monkeypatch.setattr(contacts, "FAR_SYMMETRY_GAIN", 5.0)
    assert not _far(img, np.array([det[0]]), np.array([det[1]]))[2].any()


def test_rim_seen_centres_checks_its_input() -> None:
    with pytest.raises(InputError, match="1-D"):
        _far(_alone(), np.zeros(3), np.zeros(2))
    assert _far(_alone(), np.zeros(0), np.zeros(0))[0].size == 0
