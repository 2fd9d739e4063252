"""Which of two overlapping discs is in front (detect/overlap.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from shearseg.imaging.detect.overlap import front_moves, front_starts, hole_starts, rim_shade
from shearseg.imaging.detect.silhouette import SilhouetteLevels

R_PX = 15.0
FRONT_YX_PX = (40.0, 40.0)
BEHIND_YX_PX = (40.0, 52.0)  # 12 px apart: the lens is most of each disc


def _pair(face_rim_drop: float = 0.4) -> np.ndarray:
    """A disc at FRONT_YX_PX in front of one at BEHIND_YX_PX on a dark gap, each face darkening
    linearly over its outer 6 px by ``face_rim_drop`` (grey 1 at the centre, gap 0)."""
    yy, xx = np.mgrid[0:80, 0:100].astype(np.float64)

    def face(c: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        rho = np.hypot(yy - c[0], xx - c[1])
        return rho <= R_PX, 1.0 - face_rim_drop * np.clip((rho - (R_PX - 6.0)) / 6.0, 0, 1)

    img = np.zeros_like(yy)
    for c in (BEHIND_YX_PX, FRONT_YX_PX):  # the front one drawn last hides the other
        inside, v = face(c)
        img = np.where(inside, v, img)
    return ndimage.gaussian_filter(img, 1.0)


LEVELS = SilhouetteLevels(gap=0.0, floor=0.6, face=1.0)


def _moves(img: np.ndarray, det_yx: tuple[float, float], circle_yx: tuple[float, float]):
    return front_moves(img, LEVELS, R_PX, np.array([det_yx[1]]), np.array([det_yx[0]]),
                       np.array([[circle_yx[1]]]), np.array([[circle_yx[0]]]),
                       np.array([[True]]), 25.5, np.zeros(0), np.zeros(0), 30.0)


def test_front_arc_is_darker():
    img = _pair()
    front = rim_shade(img, *FRONT_YX_PX, *BEHIND_YX_PX, R_PX)
    behind = rim_shade(img, *BEHIND_YX_PX, *FRONT_YX_PX, R_PX)
    # the front arc lies 1 px inside its own rim (grey ~0.65 after the blur); the arc behind
    # lies within the front face, 3-11 px from its centre (grey 1 less at most 0.33)
    assert front < 0.75
    assert behind > 0.9


def test_detection_behind_moves_to_the_front_disc():
    img = _pair()
    assert _moves(img, BEHIND_YX_PX, FRONT_YX_PX) == [(0, FRONT_YX_PX[1], FRONT_YX_PX[0])]


def test_detection_in_front_stays():
    assert _moves(_pair(), FRONT_YX_PX, BEHIND_YX_PX) == []


def test_flat_faces_give_no_cue():
    # no rim shading and no edge between equal faces: nothing tells which is in front
    assert _moves(_pair(face_rim_drop=0.0), BEHIND_YX_PX, FRONT_YX_PX) == []


def test_blocked_by_another_detection():
    img = _pair()
    x = np.array([BEHIND_YX_PX[1], FRONT_YX_PX[1] - 10.0])
    y = np.array([BEHIND_YX_PX[0], FRONT_YX_PX[0]])
    cx = np.array([[FRONT_YX_PX[1]], [0.0]])
    cy = np.array([[FRONT_YX_PX[0]], [0.0]])
    disc = np.array([[True], [False]])
    assert front_moves(img, LEVELS, R_PX, x, y, cx, cy, disc, 25.5, np.zeros(0),
                       np.zeros(0), 30.0) == []


@pytest.mark.parametrize("apart_px", [4.0, 26.0])
def test_only_between_the_limits(apart_px):
    img = _pair()
    det = (FRONT_YX_PX[0], FRONT_YX_PX[1] + apart_px)
    assert _moves(img, det, FRONT_YX_PX) == []


def test_short_arc_reads_nan():
    img = _pair()
    assert np.isnan(rim_shade(img, 40.0, 40.0, 40.0, 69.0, R_PX))


def test_starts_off_the_gap_and_clear_of_other_beads():
    img = _pair()
    x, y = np.array([BEHIND_YX_PX[1]]), np.array([BEHIND_YX_PX[0]])
    oy, ox = np.array([0.0, 0.0]), np.array([-12.0, 18.0])
    sy, sx, free = front_starts(img, 0.1, x, y, oy, ox, 25.5, np.zeros(0), np.zeros(0), 30.0)
    np.testing.assert_array_equal(sx[0], [40.0, 70.0])
    np.testing.assert_array_equal(sy[0], [40.0, 40.0])
    # towards the front disc: on its face; 18 px right: in the gap
    np.testing.assert_array_equal(free[0], [True, False])
    # another small bead 5 px from the start, or a large one 10 px from it, blocks it
    _, _, free = front_starts(img, 0.1, np.array([x[0], 35.0]), np.array([y[0], 40.0]),
                              oy, ox, 25.5, np.zeros(0), np.zeros(0), 30.0)
    assert not free[0, 0]
    _, _, free = front_starts(img, 0.1, x, y, oy, ox, 25.5, np.array([30.0]),
                              np.array([40.0]), 30.0)
    assert not free[0, 0]


def test_hole_starts_keep_a_small_diameter_from_the_frame_edge():
    # a face over the whole frame, no bead found: starts from d_S inside the edge only
    img = np.ones((100, 120))
    y, x = hole_starts(img, 0.5, 14.5, 30.0, np.zeros(0), np.zeros(0), 25.5, np.zeros(0),
                       np.zeros(0), 30.0)
    assert y.min() == 30.0 and x.min() == 30.0
    assert y.max() <= 99 - 30.0 and x.max() <= 119 - 30.0
    # a large bead in the middle leaves no start within its limit less the fit's reach
    y, x = hole_starts(img, 0.5, 14.5, 30.0, np.zeros(0), np.zeros(0), 25.5, np.array([60.0]),
                       np.array([50.0]), 30.0)
    assert np.hypot(x - 60.0, y - 50.0).min() >= 30.0 - 6.0
    # given border_px (the second pass, out to the frame), from that far in instead
    y, x = hole_starts(img, 0.5, 14.5, 30.0, np.zeros(0), np.zeros(0), 25.5, np.zeros(0),
                       np.zeros(0), 30.0, border_px=14.5)
    assert y.min() == 14.5 and x.min() == 14.5
    assert y.max() <= 99 - 14.5 and x.max() <= 119 - 14.5
