"""Which of two overlapping discs is in front, read on their crescents (detect/occlusion.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from shearseg.errors import InputError
from shearseg.imaging.detect import occlusion
from shearseg.imaging.detect.occlusion import (
    brighter_fronts,
    crescent_front_moves,
    crescent_level,
    rays_beyond,
)
from shearseg.imaging.detect.silhouette import SilhouetteLevels

R_PX = 15.0
FRONT_YX_PX = (50.0, 50.0)
BEHIND_YX_PX = (50.0, 58.0)  # 8 px apart: a front disc merged with the disc behind it
LEVELS = SilhouetteLevels(gap=0.0, floor=0.3, face=1.0)
NONE = np.zeros(0)


def _pair(front_grey: float = 1.0, behind_grey: float = 0.55, rim_fringe: bool = True,
          shape: tuple[int, int] = (100, 120)) -> np.ndarray:
    """A disc at FRONT_YX_PX in front of a dimmer one at BEHIND_YX_PX on a dark gap (0); the
    front face carries a bright fringe along its own rim (the case where the lens cues of
    detect/overlap.py turn towards the disc behind), both blurred by 1 px."""
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(np.float64)
    rho_f = np.hypot(yy - FRONT_YX_PX[0], xx - FRONT_YX_PX[1])
    rho_b = np.hypot(yy - BEHIND_YX_PX[0], xx - BEHIND_YX_PX[1])
    front = front_grey * (0.6 + 0.4 * np.cos(2 * np.pi * rho_f / 8.0) ** 2)
    if rim_fringe:
        front = np.where(rho_f > R_PX - 3.0, front_grey, front)
    img = np.where(rho_b <= R_PX, behind_grey, 0.0)
    img = np.where(rho_f <= R_PX, front, img)
    return ndimage.gaussian_filter(img, 1.0)


def _moves(img: np.ndarray, det_yx: tuple[float, float], circle_yx: tuple[float, float],
           own: int = 20, x_more: np.ndarray = NONE, y_more: np.ndarray = NONE):
    x = np.concatenate([[det_yx[1]], x_more])
    y = np.concatenate([[det_yx[0]], y_more])
    n = x.size
    cx = np.full((n, 1), circle_yx[1])
    cy = np.full((n, 1), circle_yx[0])
    disc = np.zeros((n, 1), bool)
    disc[0, 0] = True
    return brighter_fronts(img, LEVELS, R_PX, x, y, cx, cy, disc, np.full((n, 1), own), 25.5,
                           NONE, NONE, 30.0, 30.0)


def test_front_crescent_is_brighter():
    img = _pair()
    front = crescent_level(img, LEVELS, *FRONT_YX_PX, *BEHIND_YX_PX, R_PX, NONE, NONE, NONE)
    behind = crescent_level(img, LEVELS, *BEHIND_YX_PX, *FRONT_YX_PX, R_PX, NONE, NONE, NONE)
    # the front crescent: its face (0.6-1.0, a bright fringe at its rim); behind: 0.55 less
    # the blur at the front disc's outline
    assert front > 0.8
    assert behind < 0.6
    assert front - behind > occlusion.CRESCENT_BRIGHTER


def test_crescent_leaves_out_the_other_beads_and_reads_nan_when_covered():
    img = _pair()
    # a bead found over part of the front crescent: only the part clear of it is read; one
    # over the whole disc leaves nothing to read
    whole = crescent_level(img, LEVELS, *FRONT_YX_PX, *BEHIND_YX_PX, R_PX, NONE, NONE, NONE)
    part = crescent_level(img, LEVELS, *FRONT_YX_PX, *BEHIND_YX_PX, R_PX, np.array([50.0]),
                          np.array([26.0]), np.array([R_PX]))
    assert np.isfinite(part) and part != whole
    assert np.isnan(crescent_level(img, LEVELS, *FRONT_YX_PX, *BEHIND_YX_PX, R_PX,
                                   np.array([FRONT_YX_PX[1]]), np.array([FRONT_YX_PX[0]]),
                                   np.array([R_PX])))
    assert np.isnan(crescent_level(img, LEVELS, *FRONT_YX_PX, *FRONT_YX_PX, R_PX, NONE, NONE,
                                   NONE))


def test_crescent_needs_faces_brighter_than_the_gap():
    flat = SilhouetteLevels(gap=0.5, floor=0.5, face=0.5)
    with pytest.raises(InputError, match="no brighter than the gap"):
        crescent_level(_pair(), flat, *FRONT_YX_PX, *BEHIND_YX_PX, R_PX, NONE, NONE, NONE)


def test_detection_behind_moves_to_the_front_disc():
    img = _pair()
    assert _moves(img, BEHIND_YX_PX, FRONT_YX_PX) == [(0, FRONT_YX_PX[1], FRONT_YX_PX[0])]


def test_detection_in_front_stays():
    assert _moves(_pair(), FRONT_YX_PX, BEHIND_YX_PX) == []


def test_equal_faces_give_no_cue():
    # the same grey behind as in front, no fringes: nothing tells which is in front
    yy, xx = np.mgrid[0:100, 0:120].astype(np.float64)
    both = ((np.hypot(yy - FRONT_YX_PX[0], xx - FRONT_YX_PX[1]) <= R_PX)
            | (np.hypot(yy - BEHIND_YX_PX[0], xx - BEHIND_YX_PX[1]) <= R_PX))
    flat = ndimage.gaussian_filter(np.where(both, 0.8, 0.0), 1.0)
    assert _moves(flat, BEHIND_YX_PX, FRONT_YX_PX) == []


def test_too_close_too_few_own_rays_or_blocked_stays():
    img = _pair()
    near = (FRONT_YX_PX[0], FRONT_YX_PX[1] + occlusion.CRESCENT_MIN_APART_PX - 0.5)
    assert _moves(img, near, FRONT_YX_PX) == []
    assert _moves(img, BEHIND_YX_PX, FRONT_YX_PX, own=occlusion.CRESCENT_OWN_RAYS - 1) == []
    # another detection 20 px from the front circle (closer than a front layer allows)
    assert _moves(img, BEHIND_YX_PX, FRONT_YX_PX, x_more=np.array([FRONT_YX_PX[1] - 20.0]),
                  y_more=np.array([FRONT_YX_PX[0]])) == []


def test_circle_cut_by_the_frame_stays():
    # the same pair with the front disc's centre 12 px from the top edge: its circle is not
    # whole in the frame, so its crescent is not read
    img = _pair()[38:, :]
    det, front = (BEHIND_YX_PX[0] - 38.0, BEHIND_YX_PX[1]), (FRONT_YX_PX[0] - 38.0,
                                                              FRONT_YX_PX[1])
    assert _moves(img, det, front) == []


def test_rays_beyond_counts_the_rim_outside_the_other_circle():
    th = 2 * np.pi * np.arange(72) / 72
    on = np.ones(72, bool)
    # a circle about the origin, another of the same radius 8 px along +x: the rays beyond it
    # point to -x, and fewer where the other circle covers more of it (2 px off)
    n8 = rays_beyond(np.full(72, R_PX), on, 0.0, 0.0, 0.0, 8.0, R_PX)
    n2 = rays_beyond(np.full(72, R_PX), on, 0.0, 0.0, 0.0, 2.0, R_PX)
    assert 0 < n2 < n8 < 72
    assert rays_beyond(np.full(72, R_PX), ~on, 0.0, 0.0, 0.0, 8.0, R_PX) == 0
    # the rays counted lie on the far side from the other circle
    ey = R_PX * np.sin(th)
    ex = R_PX * np.cos(th)
    beyond = np.hypot(ey, ex - 8.0) > R_PX + occlusion.CRESCENT_BEYOND_PX
    assert beyond.sum() == n8 and np.all(ex[beyond] < 4.0)


def test_fitted_from_a_detection_on_the_disc_behind():
    # end to end: circles fitted on the silhouette about a detection on the disc behind find
    # the front disc, and the detection moves onto it (within a pixel: the blur of the
    # front disc's outline against the dimmer face behind)
    img = _pair()
    moves = crescent_front_moves(img, LEVELS, R_PX, np.array([BEHIND_YX_PX[1]]),
                                 np.array([BEHIND_YX_PX[0]]), NONE, NONE, 30.0, 25.5, 30.0)
    assert len(moves) == 1
    j, x, y = moves[0]
    assert j == 0
    assert np.hypot(x - FRONT_YX_PX[1], y - FRONT_YX_PX[0]) < 1.0
    # and a detection on the front disc stays
    assert crescent_front_moves(img, LEVELS, R_PX, np.array([FRONT_YX_PX[1]]),
                                np.array([FRONT_YX_PX[0]]), NONE, NONE, 30.0, 25.5, 30.0) == []


def _pair_apart(apart_px: float) -> tuple[np.ndarray, tuple[float, float]]:
    """A bright front disc at FRONT_YX_PX and a dimmer one ``apart_px`` to its right, behind
    it; returns the frame and the centre of the disc behind."""
    yy, xx = np.mgrid[0:100, 0:130].astype(np.float64)
    behind = (FRONT_YX_PX[0], FRONT_YX_PX[1] + apart_px)
    img = np.where(np.hypot(yy - behind[0], xx - behind[1]) <= R_PX, 0.55, 0.0)
    img = np.where(np.hypot(yy - FRONT_YX_PX[0], xx - FRONT_YX_PX[1]) <= R_PX, 1.0, img)
    return ndimage.gaussian_filter(img, 1.0), behind


def test_front_disc_added_beside_a_bead_seen_behind_it():
    # 17 px apart the bead behind shows two thirds of its disc: it stays a detection, and
    # the front disc over it is added (one bead, one detection; two beads, two)
    img, behind = _pair_apart(17.0)
    x, y = np.array([behind[1]]), np.array([behind[0]])
    adds = crescent_front_moves(img, LEVELS, R_PX, x, y, NONE, NONE, 30.0, 25.5, 30.0,
                                add=True)
    assert len(adds) == 1 and adds[0][0] == 0
    assert np.hypot(adds[0][1] - FRONT_YX_PX[1], adds[0][2] - FRONT_YX_PX[0]) < 1.0
    # 10 px apart the bead behind still shows 37 % of its disc: the front disc is added too
    mid_img, mid = _pair_apart(10.0)
    adds = crescent_front_moves(mid_img, LEVELS, R_PX, np.array([mid[1]]), np.array([mid[0]]),
                                NONE, NONE, 30.0, 25.5, 30.0, add=True)
    assert len(adds) == 1
    assert np.hypot(adds[0][1] - FRONT_YX_PX[1], adds[0][2] - FRONT_YX_PX[0]) < 1.0
    # well closer than CRESCENT_ADD_APART of a diameter (9 px) it is no add
    near_img, near = _pair_apart(5.0)
    assert crescent_front_moves(near_img, LEVELS, R_PX, np.array([near[1]]),
                                np.array([near[0]]), NONE, NONE, 30.0, 25.5, 30.0,
                                add=True) == []
    # and a detection on the front disc gets nothing added beside it
    assert crescent_front_moves(img, LEVELS, R_PX, np.array([FRONT_YX_PX[1]]),
                                np.array([FRONT_YX_PX[0]]), NONE, NONE, 30.0, 25.5, 30.0,
                                add=True) == []


def _three(second_grey: float) -> np.ndarray:
    """A bright front disc at FRONT_YX_PX, a dimmer one 17 px to its right behind it, and a
    third disc of grey ``second_grey`` 17 px to its left."""
    yy, xx = np.mgrid[0:100, 0:130].astype(np.float64)
    img = np.where(np.hypot(yy - FRONT_YX_PX[0], xx - FRONT_YX_PX[1] - 17.0) <= R_PX, 0.55, 0.0)
    img = np.where(np.hypot(yy - FRONT_YX_PX[0], xx - FRONT_YX_PX[1] + 17.0) <= R_PX,
                   second_grey, img)
    img = np.where(np.hypot(yy - FRONT_YX_PX[0], xx - FRONT_YX_PX[1]) <= R_PX, 1.0, img)
    return ndimage.gaussian_filter(img, 1.0)


def test_no_disc_added_over_a_second_front_bead_found():
    # a front disc 17 px from each of two detections: where the second is a front disc as
    # bright (its crescent no dimmer), the two would overlap beyond a front layer's limit, so
    # nothing is added beside either; where the second is dimmer, it is a disc behind the
    # front one too, which may lie that close: the front disc is added (once)
    x = np.array([FRONT_YX_PX[1] + 17.0, FRONT_YX_PX[1] - 17.0])
    y = np.array([FRONT_YX_PX[0], FRONT_YX_PX[0]])
    cx, cy = np.full((2, 1), FRONT_YX_PX[1]), np.full((2, 1), FRONT_YX_PX[0])
    disc, own = np.ones((2, 1), bool), np.full((2, 1), 20)
    assert brighter_fronts(_three(1.0), LEVELS, R_PX, x, y, cx, cy, disc, own, 25.5, NONE,
                           NONE, 30.0, 30.0, 15.0, add=True) == []
    assert brighter_fronts(_three(0.55), LEVELS, R_PX, x, y, cx, cy, disc, own, 25.5, NONE,
                           NONE, 30.0, 30.0, 15.0,
                           add=True) == [(0, FRONT_YX_PX[1], FRONT_YX_PX[0])]
    # closer than half a diameter, even a disc behind blocks the add
    x_near = np.array([x[0], FRONT_YX_PX[1] - 14.0])
    assert brighter_fronts(_three(0.55), LEVELS, R_PX, x_near, y, cx, cy, disc, own, 25.5,
                           NONE, NONE, 30.0, 30.0, 15.0, add=True) == []
    # the moves keep a front layer's limit to every other detection
    assert brighter_fronts(_three(0.55), LEVELS, R_PX, x, y, cx, cy, disc, own, 25.5, NONE,
                           NONE, 30.0, 30.0) == []


def test_add_starts_reach_every_direction():
    # every disc centre 10-22 px from the detection, at any angle, lies within the circles'
    # reach of a start; the 8 directions of CRESCENT_ADD_STARTS_PX alone leave gaps
    from shearseg.imaging.detect.circles import _starts_px
    from shearseg.imaging.detect.overlap import _FRONT_MAX_MOVE_PX

    th = np.linspace(0.0, 2 * np.pi, 361)
    rr = np.linspace(10.0, 22.0, 25)
    py = (rr[:, None] * np.sin(th)[None, :]).ravel()
    px = (rr[:, None] * np.cos(th)[None, :]).ravel()
    for (oy, ox), covered in ((occlusion._add_starts_px(), True),
                              (_starts_px(occlusion.CRESCENT_ADD_STARTS_PX), False)):
        far = np.hypot(py[:, None] - oy[None, :], px[:, None] - ox[None, :]).min(axis=1)
        assert bool(far.max() <= _FRONT_MAX_MOVE_PX) is covered


def test_wide_start_reaches_a_rim_seen_on_few_rays():
    """A disc whose rim meets the gap in two wedges of 24 deg only (touching neighbours all
    round otherwise): from 3.5 px off, the usual fit finds no edge within its 2 px band and
    stays; the wide passes reach the rim on both sides and the fit from there settles on it."""
    from shearseg.imaging.detect.circles import _silhouette_circle
    from shearseg.imaging.detect.occlusion import _wide_start

    yy, xx = np.mgrid[0:80, 0:80].astype(np.float64)
    r = np.hypot(yy - 40.0, xx - 40.0)
    th = np.degrees(np.arctan2(yy - 40.0, xx - 40.0))
    wedge = (np.abs(th) < 12.0) | (np.abs(np.abs(th) - 180.0) < 12.0)
    img = ndimage.gaussian_filter(np.where((r > 15.0) & (r < 26.0) & wedge, 0.0, 1.0), 1.0)
    lev = SilhouetteLevels(gap=0.0, floor=0.5, face=1.0)
    y0, x0 = np.array([40.0]), np.array([43.5])
    _, cx, _, _ = _silhouette_circle(img, lev, y0, x0, 15.0, n_pass=3)
    assert abs(cx[0] - 40.0) > 3.0
    wy, wx = _wide_start(img, lev, y0, x0, 15.0)
    cy, cx, n_on, _ = _silhouette_circle(img, lev, wy, wx, 15.0, n_pass=3)
    assert np.hypot(cy[0] - 40.0, cx[0] - 40.0) < 0.5 and n_on[0] >= 4


def _ringed_front(inner: float = 0.3, band: float = 1.0, behind_grey: float = 0.6) -> np.ndarray:
    """A front disc at FRONT_YX_PX whose face is dark inside a bright fringe along its rim (3 px
    wide), over a disc behind at BEHIND_YX_PX: the two crescents' mean levels about equal (the
    fringes' doing), while the front disc's outline runs across the lens as an edge."""
    yy, xx = np.mgrid[0:100, 0:120].astype(np.float64)
    rho_f = np.hypot(yy - FRONT_YX_PX[0], xx - FRONT_YX_PX[1])
    img = np.where(np.hypot(yy - BEHIND_YX_PX[0], xx - BEHIND_YX_PX[1]) <= R_PX, behind_grey, 0.0)
    img = np.where(rho_f <= R_PX, np.where(rho_f > R_PX - 3.0, band, inner), img)
    return ndimage.gaussian_filter(img, 1.0)


def test_front_disc_told_by_its_outline_where_the_crescents_are_alike():
    img = _ringed_front()
    gain = (crescent_level(img, LEVELS, *FRONT_YX_PX, *BEHIND_YX_PX, R_PX, NONE, NONE, NONE)
            - crescent_level(img, LEVELS, *BEHIND_YX_PX, *FRONT_YX_PX, R_PX, NONE, NONE, NONE))
    # the brightness says neither (the rule's own threshold), the outline says front
    assert abs(gain) < occlusion.CRESCENT_BRIGHTER
    assert _moves(img, BEHIND_YX_PX, FRONT_YX_PX) == [(0, FRONT_YX_PX[1], FRONT_YX_PX[0])]
    assert _moves(img, FRONT_YX_PX, BEHIND_YX_PX) == []


def test_brighter_crescent_not_taken_over_a_detection_whose_outline_is_the_edge():
    """A dim front disc (no rim fringe) over a brighter disc behind: the crescent of the disc
    behind is the brighter by more than CRESCENT_BRIGHTER, but less than CRESCENT_OFF_DISC, and
    the front disc's arc is the edge across the lens: the detection of the front disc stays."""
    img = _pair(front_grey=0.6, behind_grey=0.75, rim_fringe=False)
    gain = (crescent_level(img, LEVELS, *BEHIND_YX_PX, *FRONT_YX_PX, R_PX, NONE, NONE, NONE)
            - crescent_level(img, LEVELS, *FRONT_YX_PX, *BEHIND_YX_PX, R_PX, NONE, NONE, NONE))
    assert occlusion.CRESCENT_BRIGHTER <= gain < occlusion.CRESCENT_OFF_DISC
    assert _moves(img, FRONT_YX_PX, BEHIND_YX_PX) == []
    # the cue on its own (the veto off) would have moved it
    off = {"CRESCENT_OFF_DISC": -1.0}
    with pytest.MonkeyPatch.context() as mp:
        for k, v in off.items():
            mp.setattr(occlusion, k, v)
        assert _moves(img, FRONT_YX_PX, BEHIND_YX_PX) == [(0, BEHIND_YX_PX[1], BEHIND_YX_PX[0])]
