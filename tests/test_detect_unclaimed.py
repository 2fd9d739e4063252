"""Front discs that a detection of a disc behind keeps from being added (detect/unclaimed.py)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from shearseg.imaging.detect.silhouette import SilhouetteLevels
from shearseg.imaging.detect.unclaimed import front_of_all, large_starts, overlapped_starts

R_PX = 15.0
FRONT_YX_PX = (40.0, 40.0)
BEHIND_YX_PX = (40.0, 58.0)  # 18 px apart: closer than a front layer allows (25.5 px)
LEVELS = SilhouetteLevels(gap=0.0, floor=0.5, face=1.0)
APART_PX, SAME_PX, LS_PX = 15.0, 25.5, 42.0


def _pair(behind_grey: float = 0.6) -> np.ndarray:
    """A bright disc at FRONT_YX_PX in front of a dimmer one at BEHIND_YX_PX, on a dark gap."""
    yy, xx = np.mgrid[0:80, 0:110].astype(np.float64)
    img = np.where(np.hypot(yy - BEHIND_YX_PX[0], xx - BEHIND_YX_PX[1]) <= R_PX, behind_grey, 0.0)
    img = np.where(np.hypot(yy - FRONT_YX_PX[0], xx - FRONT_YX_PX[1]) <= R_PX, 1.0, img)
    return ndimage.gaussian_filter(img, 1.0)


def _take(img: np.ndarray, circles_yx: list[tuple[float, float]],
          found_yx: list[tuple[float, float]], large_yx: list[tuple[float, float]] = ()):
    cy = np.array([c[0] for c in circles_yx])
    cx = np.array([c[1] for c in circles_yx])
    fy = np.array([f[0] for f in found_yx])
    fx = np.array([f[1] for f in found_yx])
    ly = np.array([c[0] for c in large_yx])
    lx = np.array([c[1] for c in large_yx])
    return front_of_all(img, LEVELS, R_PX, cx, cy, np.arange(cx.size), fx, fy, APART_PX,
                        SAME_PX, lx, ly, LS_PX)


def test_front_disc_over_a_detection_behind_is_taken():
    assert _take(_pair(), [FRONT_YX_PX], [BEHIND_YX_PX]) == [0]


def test_disc_behind_a_detection_in_front_is_not():
    assert _take(_pair(), [BEHIND_YX_PX], [FRONT_YX_PX]) == []


def test_only_where_the_beads_found_overlap_it():
    # clear of every bead found: the discs in holes' rule (overlap.hole_starts), not this one
    assert _take(_pair(), [FRONT_YX_PX], [(40.0, 90.0)]) == []
    # closer than APART_PX to a bead found: that bead's own disc
    assert _take(_pair(), [FRONT_YX_PX], [(40.0, 52.0)]) == []


def test_in_front_of_every_bead_it_overlaps():
    # a second detection it overlaps, where the frame shows a disc in front of the circle
    img = _pair()
    yy, xx = np.mgrid[0:80, 0:110].astype(np.float64)
    other = (58.0, 28.0)  # 21.6 px from FRONT_YX_PX
    img = np.where(np.hypot(yy - other[0], xx - other[1]) <= R_PX - 1, 1.0, img)
    assert _take(img, [FRONT_YX_PX], [BEHIND_YX_PX]) == [0]
    assert _take(img, [FRONT_YX_PX], [BEHIND_YX_PX, other]) == []


def test_clear_of_large_beads_and_of_those_taken():
    img = _pair()
    assert _take(img, [FRONT_YX_PX], [BEHIND_YX_PX], large_yx=[(40.0, 0.0)]) == []
    # a circle 2 px from one taken is the same disc (as near as a front layer allows: no)
    assert _take(img, [FRONT_YX_PX, (40.0, 38.0)], [BEHIND_YX_PX]) == [0]


def test_starts_keep_off_the_gap_the_border_and_the_beads():
    img = np.zeros((100, 140))
    img[20:80, 20:100] = 1.0
    y, x = overlapped_starts(img, 0.5, R_PX, 30.0, np.array([60.0]), np.array([50.0]),
                             APART_PX, np.array([95.0]), np.array([50.0]), LS_PX, 6.0)
    assert x.size > 0
    # no gap within R_PX - 6 px of a start (samples to 1.5 px inside that)
    assert x.min() >= 20 + 7 and x.max() <= 99 - 7 and y.min() >= 30 and y.max() <= 69
    assert np.hypot(x - 60.0, y - 50.0).min() >= APART_PX - 6.0
    assert np.hypot(x - 95.0, y - 50.0).min() >= LS_PX - 6.0
    # the frame's border: a start lies at least border_px inside
    y, x = overlapped_starts(img, 0.5, R_PX, 35.0, np.zeros(0), np.zeros(0), APART_PX,
                             np.zeros(0), np.zeros(0), LS_PX, 6.0)
    assert y.min() >= 35.0 and y.max() <= 99 - 35.0


def test_large_starts_only_deep_inside_a_face_no_large_bead_claims():
    yy, xx = np.mgrid[0:120, 0:260].astype(np.float64)
    img = np.zeros_like(yy)
    for cx in (60.0, 180.0):
        img = np.where(np.hypot(yy - 60.0, xx - cx) <= 30.0, 1.0, img)
    # small discs touching in a row: gaps between them, no face 22.5 px deep
    for cx in np.arange(100.0, 150.0, 30.0):
        img = np.where(np.hypot(yy - 20.0, xx - cx) <= 15.0, 1.0, img)
    y, x = large_starts(img, 0.5, 30.0, np.zeros(0), np.zeros(0), 51.0)
    near = np.minimum(np.hypot(y - 60, x - 60), np.hypot(y - 60, x - 180))
    assert x.size > 0 and near.max() <= 7.5
    # a large bead found at (60, 180) claims that face
    y, x = large_starts(img, 0.5, 30.0, np.array([180.0]), np.array([60.0]), 51.0)
    assert x.size > 0 and np.hypot(y - 60, x - 60).max() <= 7.5


def test_beads_too_small_for_the_face_test_get_no_starts() -> None:
    """Radii given for diameters (a small disc of 7.5 px radius, a large one of 7.5 px) leave a
    gap-free circle under 2 px after the 6 px moves: the rules get no starts and add nothing,
    where before the face test was asked of a 1.5 px circle and raised (the slow test of
    photoelastic discs given radii)."""
    img = np.zeros((100, 140))
    img[20:80, 20:80] = 1.0
    none = np.zeros(0)
    y, x = overlapped_starts(img, 0.5, 7.5, 7.5, none, none, 7.0, none, none, 20.0, 6.0)
    assert y.size == 0 and x.size == 0
    y, x = large_starts(img, 0.5, 7.5, none, none, 13.0)
    assert y.size == 0 and x.size == 0
    # at 8 px (2 px free) the same face gives starts
    assert overlapped_starts(img, 0.5, 8.0, 8.0, none, none, 7.0, none, none, 20.0, 6.0)[0].size


def _front_with_fringe_on_its_rim() -> np.ndarray:
    """A disc at FRONT_YX_PX in front of a dimmer one 22 px away, its face 1.0 but for a ring
    3 px wide at its rim as grey as the disc behind: across the lens no edge marks either rim."""
    yy, xx = np.mgrid[0:80, 0:120].astype(np.float64)
    img = np.where(np.hypot(yy - 40.0, xx - 62.0) <= R_PX, 0.6, 0.0)
    d = np.hypot(yy - FRONT_YX_PX[0], xx - FRONT_YX_PX[1])
    img = np.where(d <= R_PX, np.where(d > R_PX - 3.0, 0.6, 1.0), img)
    return ndimage.gaussian_filter(img, 1.0)


def test_crescent_says_in_front_where_the_arc_edge_does_not():
    img, behind = _front_with_fringe_on_its_rim(), (40.0, 62.0)

    def take(circle, found, large_r_px):
        return front_of_all(img, LEVELS, R_PX, np.array([circle[1]]), np.array([circle[0]]),
                            np.array([0]), np.array([found[1]]), np.array([found[0]]),
                            APART_PX, SAME_PX, np.zeros(0), np.zeros(0), LS_PX, large_r_px)

    # the arc's edge alone takes neither disc
    assert take(FRONT_YX_PX, behind, None) == []
    # the front disc's crescent is the brighter: taken over the detection behind ...
    assert take(FRONT_YX_PX, behind, 30.0) == [0]
    # ... and the disc behind is not taken over a detection of the front one
    assert take(behind, FRONT_YX_PX, 30.0) == []


def test_small_circle_on_a_large_face_cut_by_the_frame_is_told_from_a_small_disc():
    """A large disc cut by the bottom edge (centre 5 px below the frame) and a small disc near
    that edge: a small circle fitted on the large face shows its rim on one side and the large
    circle tangent there holds no gap; the small disc's own large circle takes in the gap."""
    from shearseg.imaging.detect.circles import _silhouette_circle
    from shearseg.imaging.detect.unclaimed import cut_large_faces, on_large_face

    yy, xx = np.mgrid[0:100, 0:200].astype(np.float64)
    img = np.where(np.hypot(yy - 105.0, xx - 60.0) <= 30.0, 1.0, 0.0)
    img = np.where(np.hypot(yy - 84.0, xx - 150.0) <= R_PX, 1.0, img)
    img = ndimage.gaussian_filter(img, 1.0)
    cy, cx, n_on, gap = _silhouette_circle(img, LEVELS, np.array([91.0, 84.0]),
                                           np.array([60.0, 150.0]), R_PX)
    # both pass the ringed discs' test: 8 rays or more on the gap (7 on the large face), none inside
    assert np.all(gap <= 0.002) and n_on[1] >= 8 and n_on[0] >= 5
    assert on_large_face(img, LEVELS, cy, cx, R_PX, 30.0).tolist() == [True, False]
    # only circles within the border strip are asked
    assert cut_large_faces(img, LEVELS, cy, cx, R_PX, 30.0, 30.0).tolist() == [True, False]
    assert cut_large_faces(img, LEVELS, cy, cx, R_PX, 30.0, 5.0).tolist() == [False, False]


def test_lobes_of_a_large_disc_cut_by_the_frame_are_dropped():
    """A large disc (radius 30 px) whose centre lies 7 px inside the bottom edge, with two small
    detections on its face (its fringes' lobes), and a small disc of its own near that edge: the
    large circle tangent inside each lobe's rim fits the large disc (its rim on the gap, no gap
    inside, cut by the frame), so both lobes go; the small disc stays. A large detection there
    already claims the disc (the large rules' own), and a large circle that the frame does not
    cut is theirs too: nothing goes."""
    from shearseg.imaging.detect.unclaimed import cut_large_lobes

    def frame(cy: float) -> np.ndarray:
        yy, xx = np.mgrid[0:100, 0:200].astype(np.float64)
        img = np.where(np.hypot(yy - cy, xx - 60.0) <= 30.0, 1.0, 0.0)
        img = np.where(np.hypot(yy - 84.0, xx - 150.0) <= R_PX, 1.0, img)
        return ndimage.gaussian_filter(img, 1.0)

    x, y = np.array([50.7, 69.3, 150.0]), np.array([79.0, 79.0, 84.0])
    none = np.zeros(0)
    img = frame(92.0)
    drop = cut_large_lobes(img, LEVELS, x, y, R_PX, 30.0, none, none, 51.0, LS_PX)
    assert drop.tolist() == [True, True, False]
    claimed = cut_large_lobes(img, LEVELS, x, y, R_PX, 30.0, np.array([60.0]), np.array([92.0]),
                              51.0, LS_PX)
    assert not claimed.any()
    # the same disc whole in the frame (centre 32 px inside the edge): the lobes stay here
    whole = frame(67.0)
    assert not cut_large_lobes(whole, LEVELS, x, y - 25.0, R_PX, 30.0, none, none, 51.0,
                               LS_PX).any()
