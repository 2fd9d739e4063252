"""Discs no bead found claims: front discs over a disc behind found first, large discs no
candidate points to.

On the fringed path (:class:`~shearseg.imaging.detect.fringed.FringedPath`) every rule that adds
a small disc asks it to clear each bead found by a front layer's limits (``_PAIR_OVERLAP`` of
d_S). That guards against a second detection of a bead found, but it also keeps out a front disc
whose face overlaps a disc *behind* that was found first: the disc behind, seen in the gap beside
the front one, shows much of its rim on the gap, and its detection (optional in the scoring,
but a bead) then claims the front disc's place. On render3d's photoelastic packings (3 frames
and packings 10-12 ... 50-52, 18 frames), of the small front discs missed with no detection
within 15 px, all but two had one or two detections of discs behind 15.7-24 px from them,
and fitted from their true centre they show 4-29 rays on the gap and no gap inside.

Two overlapping discs are one in front of the other, and the front one's outline runs on
across the lens as the edge between the two faces, while the arc of the one behind lies inside
the front face (:func:`~shearseg.imaging.detect.circles._in_front`). So a disc circle that
overlaps beads found beyond a front layer's limits, but lies at least ``_OVERLAP_APART`` d_S
from each (another disc than theirs), is a disc in front of them where its arc is the edge
across *every* such lens (:func:`front_of_all`). Offline on the 18 frames, circles fitted from
a grid over the faces no bead found claims (:func:`overlapped_starts`), held to the ringed
discs' test (8 rays on the gap, no gap inside) and overlapping a bead found: 16 lay on a missed
front disc, 742 on a disc behind, 23 on no bead; in front of every bead they overlap by the
arc's edge: 9 of the 16, 1 of the 742, none of the 23.

A large disc whose fringes put its small detections far off its centre, and whose rim casts
too few votes, is pointed to by no candidate of the large rules; its face holds no gap within
most of its radius, which few other places in a packing do, so a sparse grid of starts there
(:func:`large_starts`) finds it (on the 18 frames: one circle, that disc, 0.1 px off). Where
touching neighbours ring it, its rim shows on the gap on fewer rays than the large rules ask; it
is still found where two small detections, its lobes, lie inside (:func:`lobes_within`,
``LOBED_LARGE_RAYS``). A large disc that the frame cuts by a few px is no whole circle for the
large rules; the small detections its fringes made go (:func:`cut_large_lobes`).

Units: pixels; the centre of the top-left pixel is ``(0, 0)``, ``y`` along rows.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ._kernels import neighbours_within
from .circles import _SILHOUETTE_INSET_PX, _in_front
from .occlusion import CRESCENT_BRIGHTER, crescent_level
from .silhouette import gap_inside, silhouette_edges

if TYPE_CHECKING:
    from .silhouette import SilhouetteLevels

__all__ = ["LARGE_CUT_RAYS", "LARGE_FACE_SLACK_PX", "LOBED_LARGE_LOBES", "LOBED_LARGE_RAYS",
           "border_px", "cut_large_faces", "cut_large_lobes", "front_of_all", "large_starts",
           "lobes_within", "on_large_face", "overlapped_starts"]

#: The grid's pitch, px, as :func:`~shearseg.imaging.detect.overlap.hole_starts`'.
_PITCH_PX = 4.0
#: Rays of the test that no gap lies near a start (:func:`overlapped_starts`).
_START_RAYS = 36
#: The grid's pitch for large discs, px (:func:`large_starts`), and how far their circles may
#: settle from a start, px.
_LARGE_PITCH_PX = 6.0
LARGE_MAX_MOVE_PX = 6.0
#: The least radius, px, of the gap-free circle about a start (the disc's radius less how far
#: its circle may move): below it the test reads a pixel or two and says nothing of a face, so
#: beads that small (radius under 8 px with the 6 px moves; measured only on 15 and 30 px) get
#: no starts and the rules add nothing.
_MIN_FREE_PX = 2.0
#: How far short of the large circle's rim :func:`on_large_face` reads its face, px.
LARGE_FACE_SLACK_PX = 2.0
#: Rays (of 72) on the gap that a large circle cut by the frame needs (:func:`cut_large_lobes`);
#: a whole one needs ``_SILHOUETTE_RAYS`` (14), and the frame hides part of its rim.
LARGE_CUT_RAYS = 10
#: Rays (of 72) on the gap that a large circle whole in the frame needs where it holds two or
#: more small detections as its lobes (:func:`lobes_within`; the last pass of
#: :meth:`~shearseg.imaging.detect.fringed.FringedPath._large_in_faces`). A large disc ringed
#: by touching neighbours shows little of its rim on the gap: render3d's
#: photoelastic_contacts packings 20-22 and 30-32 each hold one with 13 rays there (fitted
#: from its true centre; the large rules' 14 missed it), read as two small beads (two bright
#: lobes). On the 7 sets of 3 frames (contacts 20-60 and 2 frames, photoelastic 30-32), the
#: pairs of small detections found hold no other large circle of 6 rays or more with no gap
#: inside, whole in the frame and clear of the large beads found.
LOBED_LARGE_RAYS = 10
LOBED_LARGE_LOBES = 2


def lobes_within(cx_px: NDArray[np.float64], cy_px: NDArray[np.float64],
                 x_px: NDArray[np.float64], y_px: NDArray[np.float64], within_px: float
                 ) -> NDArray[np.int64]:
    """How many of the small detections ``(x_px, y_px)`` lie within ``within_px`` of each
    large circle's centre ``(cx_px, cy_px)`` (all px): its lobes, were it a large disc.

    Examples
    --------
    >>> lobes_within(np.array([0.0, 50.0]), np.array([0.0, 0.0]), np.array([5.0, -5.0, 30.0]),
    ...              np.zeros(3), 20.0).tolist()
    [2, 0]
    """
    cx, cy = np.asarray(cx_px, np.float64), np.asarray(cy_px, np.float64)
    x, y = np.asarray(x_px, np.float64), np.asarray(y_px, np.float64)
    if cx.size == 0 or x.size == 0:
        return np.zeros(cx.size, np.int64)
    return (np.hypot(cx[:, None] - x, cy[:, None] - y) < within_px).sum(axis=1).astype(np.int64)


def border_px(radius_px: float) -> float:
    """Least distance (px) of a small disc circle's centre from the frame's edges in the second
    pass of the hole and over-behind rules (after the crescent's moves and adds): its radius
    less the inset that the no-gap-inside test leaves (``_SILHOUETTE_INSET_PX``), so that the
    disc may touch the frame, its blurred rim cut, while the test still reads its whole face.

    The first passes keep ``_HOLE_BORDER`` (one small diameter) because a large disc cut by the
    frame, its centre outside and so never detected, shows a face that small circles fit
    (:mod:`~shearseg.imaging.detect.overlap`). In the second pass the large rules have run and
    the beads found claim most faces; on render3d's photoelastic packings 10-12 ... 60-62 and 2,
    3 and 6 frames it added 4 front discs missed until then (3 of them 16-18 px from the
    frame's edge, one 130 px in, re-judged after the crescent's moves), a few discs listed
    behind or at the edge, and, with :func:`cut_large_faces`' guard, nothing false (3 false
    circles without it; see docs/detection.md).

    Examples
    --------
    >>> border_px(15.3)
    13.8
    """
    return float(radius_px) - _SILHOUETTE_INSET_PX


def on_large_face(smooth: NDArray[np.float64], levels: SilhouetteLevels, y_px: NDArray[np.float64],
                  x_px: NDArray[np.float64], radius_px: float, large_r_px: float
                  ) -> NDArray[np.bool_]:
    """Which small disc circles ``(y_px, x_px)`` (radius ``radius_px``) lie on the face of a
    large disc of radius ``large_r_px`` (all px) rather than being discs of their own.

    A large disc cut by the frame, its centre outside and never detected, shows a face that a
    small circle fits with no gap inside and its rim on the gap where it meets the large disc's
    rim, on one side only. The large circle inside which it would lie, tangent there (its centre
    ``large_r_px - radius_px`` back from the small circle's, against the mean direction of the
    small circle's rays on the gap), then has no gap inside either (read on its samples in the
    frame). About a small disc of its own that large circle takes in the gap beside it.

    Returns
    -------
    ndarray of bool (n,)
        True where that large circle has no gap inside; False where the rays on the gap
        (within ``_SILHOUETTE_TOL_PX``) point every way (their mean under 0.3: rim seen all
        round) or none is found.
    """
    from .circles import _SILHOUETTE_GAP_INSIDE

    y, x = np.asarray(y_px, np.float64), np.asarray(x_px, np.float64)
    out = np.zeros(y.size, bool)
    one_side, ly, lx = _tangent_large(smooth, levels, y, x, radius_px, large_r_px)
    if not one_side.any():
        return out
    # (the large circle's centre may lie outside the frame: its samples are read in the frame;
    # read LARGE_FACE_SLACK_PX short of its rim, as the centre so placed is a little off the
    # large disc's: 2.4 px on a packing where the full radius took in its rim's blur)
    g = gap_inside(smooth, ly, lx, large_r_px - LARGE_FACE_SLACK_PX, levels.reach,
                   _SILHOUETTE_INSET_PX)
    out[one_side] = g <= _SILHOUETTE_GAP_INSIDE
    return out


def _tangent_large(smooth: NDArray[np.float64], levels: SilhouetteLevels,
                   y: NDArray[np.float64], x: NDArray[np.float64], radius_px: float,
                   large_r_px: float
                   ) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]:
    """For small circles ``(y, x)`` of ``radius_px``: which see their rim on the gap on one
    side (the mean direction of their rays on the gap, within ``_SILHOUETTE_TOL_PX``, 0.3 or
    more), and for those the centre ``(y, x)`` of the circle of ``large_r_px`` tangent inside
    there (``large_r_px - radius_px`` back against that direction); all px."""
    from .circles import _SILHOUETTE_TOL_PX

    if y.size == 0:
        return np.zeros(0, bool), np.zeros(0), np.zeros(0)
    rho, found = silhouette_edges(smooth, y, x, radius_px, levels.gap, levels.reach)
    on = found & (np.abs(rho - radius_px) < _SILHOUETTE_TOL_PX)
    th = 2.0 * np.pi * np.arange(on.shape[1]) / on.shape[1]
    n = on.sum(axis=1)
    uy = np.where(n > 0, (on * np.sin(th)).sum(axis=1) / np.maximum(n, 1), 0.0)
    ux = np.where(n > 0, (on * np.cos(th)).sum(axis=1) / np.maximum(n, 1), 0.0)
    u = np.hypot(uy, ux)
    one_side = u >= 0.3
    back = (large_r_px - radius_px) / u[one_side]
    return one_side, y[one_side] - back * uy[one_side], x[one_side] - back * ux[one_side]


def cut_large_lobes(smooth: NDArray[np.float64], levels: SilhouetteLevels,
                    x_px: NDArray[np.float64], y_px: NDArray[np.float64], radius_px: float,
                    large_r_px: float, large_x_px: NDArray[np.float64],
                    large_y_px: NDArray[np.float64], apart_px: float,
                    small_in_large_px: float) -> NDArray[np.bool_]:
    """Which small detections ``(x_px, y_px)`` (radius ``radius_px``) are the lobes of a large
    disc (radius ``large_r_px``) that the frame cuts (all px): to drop.

    The large rules (:meth:`~shearseg.imaging.detect.fringed.FringedPath._large_on_silhouette`,
    :meth:`~shearseg.imaging.detect.fringed.FringedPath._large_in_faces`) take a large circle
    whole in the frame only, so a large disc the frame's edge cuts by a few px keeps the small
    detections its fringes made (render3d's photoelastic_contacts, packings 20-60 and 2
    frames: 11 such beyond the scorer's edge margin, its large truth listed as at the edge).
    From each small detection within ``2 large_r_px`` of the frame's edges that sees its rim on
    the gap on one side, the large circle tangent inside there (:func:`on_large_face`'s) is
    fitted on the silhouette (``_SHIFT_PASSES``); it is a large disc cut by the frame where its
    centre lies within ``large_r_px`` of an edge, ``LARGE_CUT_RAYS`` of its rays are on the
    gap, it has no gap inside (``_SILHOUETTE_GAP_INSIDE``, read in the frame) and it lies
    ``apart_px`` or more from every large detection ``(large_x_px, large_y_px)``. The small
    detections within ``small_in_large_px`` of its centre are its lobes. On those frames the
    circles of the 11 lobes had 10-19 rays on the gap, those of the 4 front discs and 5 discs
    at the edge that :func:`on_large_face` also flags 1-7.
    """
    from .circles import _SHIFT_PASSES, _SILHOUETTE_GAP_INSIDE, _silhouette_circle

    x, y = np.asarray(x_px, np.float64), np.asarray(y_px, np.float64)
    drop = np.zeros(x.size, bool)
    h_px, w_px = smooth.shape
    edge = np.minimum(np.minimum(x, w_px - 1 - x), np.minimum(y, h_px - 1 - y))
    near = np.flatnonzero(edge < 2.0 * large_r_px)
    if near.size == 0:
        return drop
    one_side, ly, lx = _tangent_large(smooth, levels, y[near], x[near], radius_px, large_r_px)
    if ly.size == 0:
        return drop
    cy, cx, n_on, g = _silhouette_circle(smooth, levels, ly, lx, large_r_px,
                                         n_pass=_SHIFT_PASSES)
    cut = np.minimum(np.minimum(cx, w_px - 1 - cx), np.minimum(cy, h_px - 1 - cy)) < large_r_px
    ok = cut & (n_on >= LARGE_CUT_RAYS) & (g <= _SILHOUETTE_GAP_INSIDE)
    lxa, lya = np.asarray(large_x_px, np.float64), np.asarray(large_y_px, np.float64)
    if lxa.size and ok.any():
        ok &= ~np.isfinite(neighbours_within(cx, cy, lxa, lya, 1, apart_px)[0][:, 0])
    for i in np.flatnonzero(ok):
        drop |= np.hypot(x - cx[i], y - cy[i]) < small_in_large_px
    return drop


def cut_large_faces(smooth: NDArray[np.float64], levels: SilhouetteLevels,
                    y_px: NDArray[np.float64], x_px: NDArray[np.float64], radius_px: float,
                    large_r_px: float, border_px: float) -> NDArray[np.bool_]:
    """Which small disc circles ``(y_px, x_px)`` lie within ``border_px`` of the frame's edges
    and on a large face there (:func:`on_large_face`; all px): the circles that the second
    pass of the hole and over-behind rules (:func:`border_px`) does not add."""
    y, x = np.asarray(y_px, np.float64), np.asarray(x_px, np.float64)
    h_px, w_px = smooth.shape
    near = np.minimum(np.minimum(y, h_px - 1 - y), np.minimum(x, w_px - 1 - x)) < border_px
    out = np.zeros(y.size, bool)
    if near.any():
        out[near] = on_large_face(smooth, levels, y[near], x[near], radius_px, large_r_px)
    return out


def overlapped_starts(smooth: NDArray[np.float64], reach: float, radius_px: float,
                      border_px: float, x_px: NDArray[np.float64], y_px: NDArray[np.float64],
                      apart_px: float,
                      large_x_px: NDArray[np.float64], large_y_px: NDArray[np.float64],
                      small_in_large_px: float, max_move_px: float
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Starts ``(y, x)`` (px) for the circles of :func:`front_of_all`: the points of a grid of
    pitch ``_PITCH_PX`` on a face (the nearest pixel at least ``reach``), at least ``border_px``
    inside the frame, from which a circle within ``max_move_px`` may lie ``apart_px`` from every
    small detection ``(x_px, y_px)`` and ``small_in_large_px`` from every large one (px), and
    with no gap within ``radius_px - max_move_px`` of them (:func:`~shearseg.imaging.detect.\
silhouette.gap_inside`, ``_START_RAYS`` rays, inset as the circles' own test): a disc circle
    of ``radius_px`` within ``max_move_px`` of its start holds that disc, and has no gap
    inside. Offline on 18 photoelastic frames this leaves 30 % of the starts and the same
    circles taken by :func:`front_of_all` (within ``radius_px - 3`` px, one of 10 is lost).

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The smoothed frame.
    reach : float
        Grey level below which a pixel is the gap (``SilhouetteLevels.reach``).
    radius_px : float
        The small discs' silhouette radius, px.
    border_px : float
        Least distance of a start from the frame's edges, px.
    x_px, y_px : ndarray (n,)
        The small detections, px.
    apart_px : float
        Least distance of a circle from a small detection, px.
    large_x_px, large_y_px : ndarray (k,)
        The large detections, px.
    small_in_large_px : float
        Least distance of a circle from a large detection, px.
    max_move_px : float
        How far a circle may settle from its start, px.

    Returns
    -------
    y_px, x_px : ndarray (m,)
        The starts, px; none where the gap-free circle would be under ``_MIN_FREE_PX``.

    Examples
    --------
    A face of 60 x 60 px, a small detection at ``(50, 50)`` on it:

    >>> img = np.zeros((100, 140)); img[20:80, 20:80] = 1.0
    >>> y, x = overlapped_starts(img, 0.5, 15.0, 15.0, np.array([50.0]), np.array([50.0]),
    ...                          15.0, np.zeros(0), np.zeros(0), 42.0, 6.0)
    >>> bool(np.all(np.hypot(x - 50.0, y - 50.0) >= 9.0)), int(x.size)
    (True, 129)
    >>> float(x.min()), float(x.max())
    (27.0, 71.0)
    """
    if radius_px - max_move_px < _MIN_FREE_PX:
        return np.zeros(0), np.zeros(0)
    h_px, w_px = smooth.shape
    m = float(border_px)
    gy, gx = np.mgrid[m:h_px - 1 - m + 1e-9:_PITCH_PX, m:w_px - 1 - m + 1e-9:_PITCH_PX]
    gy, gx = gy.ravel(), gx.ravel()
    on_face = smooth[np.round(gy).astype(np.int64), np.round(gx).astype(np.int64)] >= reach
    gy, gx = gy[on_face], gx[on_face]
    for px, py, lim in ((x_px, y_px, apart_px), (large_x_px, large_y_px, small_in_large_px)):
        if np.size(px) and gx.size:
            d = neighbours_within(gx, gy, np.asarray(px, np.float64), np.asarray(py, np.float64),
                                  1, lim - max_move_px)[0][:, 0]
            gy, gx = gy[~np.isfinite(d)], gx[~np.isfinite(d)]
    if gx.size:
        g = gap_inside(smooth, gy, gx, radius_px - max_move_px, reach, _SILHOUETTE_INSET_PX,
                       _START_RAYS)
        gy, gx = gy[g <= 0.0], gx[g <= 0.0]
    return gy, gx


def large_starts(smooth: NDArray[np.float64], reach: float, radius_px: float,
                 large_x_px: NDArray[np.float64], large_y_px: NDArray[np.float64],
                 apart_px: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Starts ``(y, x)`` (px) for large discs that no candidate points to: the points of a grid
    of pitch ``_LARGE_PITCH_PX`` at least ``radius_px`` inside the frame (whole circles only),
    from which a circle within ``LARGE_MAX_MOVE_PX`` may lie ``apart_px`` from every large
    detection ``(large_x_px, large_y_px)``, with no gap within ``radius_px -
    LARGE_MAX_MOVE_PX`` of them (as :func:`overlapped_starts`; 8 rays first, then
    ``_START_RAYS``).

    A large fringed disc whose lobes lie far off its centre, and whose rim casts too few
    votes, is pointed to by no candidate of :meth:`FringedPath._large_on_silhouette
    <shearseg.imaging.detect.fringed.FringedPath._large_on_silhouette>`. Its face holds no gap
    within most of its radius, which few other places in a packing do (small discs touching
    leave gaps between them): on render3d's 18 photoelastic frames 6-20 starts a frame.

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The smoothed frame.
    reach : float
        Grey level below which a pixel is the gap (``SilhouetteLevels.reach``).
    radius_px : float
        The large discs' silhouette radius, px.
    large_x_px, large_y_px : ndarray (k,)
        The large detections, px.
    apart_px : float
        Least distance of a circle from a large detection, px.

    Returns
    -------
    y_px, x_px : ndarray (m,)
        The starts, px; none where the gap-free circle would be under ``_MIN_FREE_PX``.

    Examples
    --------
    One face of radius 30 px on the gap: the starts lie within 7.5 px of its centre (their
    gap-free circle, 30 - 6 px less the 1.5 px inset, lies in the face).

    >>> yy, xx = np.mgrid[0:100, 0:120]
    >>> img = (np.hypot(yy - 50, xx - 60) <= 30).astype(float)
    >>> y, x = large_starts(img, 0.5, 30.0, np.zeros(0), np.zeros(0), 51.0)
    >>> bool(x.size > 0 and np.hypot(y - 50, x - 60).max() <= 7.5)
    True
    """
    m, move = float(radius_px), LARGE_MAX_MOVE_PX
    if radius_px - move < _MIN_FREE_PX:
        return np.zeros(0), np.zeros(0)
    h_px, w_px = smooth.shape
    gy, gx = np.mgrid[m:h_px - 1 - m + 1e-9:_LARGE_PITCH_PX, m:w_px - 1 - m + 1e-9:_LARGE_PITCH_PX]
    gy, gx = gy.ravel(), gx.ravel()
    on_face = smooth[np.round(gy).astype(np.int64), np.round(gx).astype(np.int64)] >= reach
    gy, gx = gy[on_face], gx[on_face]
    if np.size(large_x_px) and gx.size:
        d = neighbours_within(gx, gy, np.asarray(large_x_px, np.float64),
                              np.asarray(large_y_px, np.float64), 1, apart_px - move)[0][:, 0]
        gy, gx = gy[~np.isfinite(d)], gx[~np.isfinite(d)]
    for n_rays in (8, _START_RAYS):
        if gx.size:
            g = gap_inside(smooth, gy, gx, radius_px - move, reach, _SILHOUETTE_INSET_PX, n_rays)
            gy, gx = gy[g <= 0.0], gx[g <= 0.0]
    return gy, gx


def front_of_all(smooth: NDArray[np.float64], levels: SilhouetteLevels, radius_px: float,
                 circles_x_px: NDArray[np.float64], circles_y_px: NDArray[np.float64],
                 order: NDArray[np.intp], x_px: NDArray[np.float64], y_px: NDArray[np.float64],
                 apart_px: float, same_px: float, large_x_px: NDArray[np.float64],
                 large_y_px: NDArray[np.float64], small_in_large_px: float,
                 large_r_px: float | None = None) -> list[int]:
    """The circles, taken in ``order``, that are front discs over beads found: each lies within
    ``same_px`` of at least one small detection, at least ``apart_px`` from every one and
    ``small_in_large_px`` from every large one, and is in front of every small detection within
    ``same_px`` (:func:`~shearseg.imaging.detect.circles._in_front`, the arc's edge, or, given
    ``large_r_px``, :func:`_brighter_crescent`); each clears those taken before it by
    ``same_px``. A circle within 0.5 px of one judged before is that one's disc (nearby starts
    settle on one disc) and is not judged again.

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The smoothed frame.
    levels : SilhouetteLevels
        The frame's gap and faces.
    radius_px : float
        The small discs' silhouette radius, px.
    circles_x_px, circles_y_px : ndarray (c,)
        Disc circles, px.
    order : ndarray of int
        Which of them to judge, in turn.
    x_px, y_px : ndarray (n,)
        The small detections, px.
    apart_px, same_px : float
        A circle closer than ``apart_px`` to a detection is its disc; between ``apart_px`` and
        ``same_px``, one of the two is in front of the other, px.
    large_x_px, large_y_px : ndarray (k,)
        The large detections, px.
    small_in_large_px : float
        A small disc lies at least this far from a large one in a front layer, px.
    large_r_px : float, optional
        The large discs' radius, px; given, a detection that the arc's edge does not put behind
        the circle is behind it where the circle's crescent is the brighter
        (:func:`_brighter_crescent`).

    Returns
    -------
    list of int
        The circles taken, by their index.

    Examples
    --------
    A bright disc at ``(40, 40)`` in front of one at ``(40, 57)``, detected there:

    >>> from scipy import ndimage
    >>> from shearseg.imaging.detect.silhouette import SilhouetteLevels
    >>> yy, xx = np.mgrid[0:80, 0:100].astype(float)
    >>> img = np.where(np.hypot(yy - 40, xx - 57) <= 15, 0.6, 0.0)
    >>> img = ndimage.gaussian_filter(np.where(np.hypot(yy - 40, xx - 40) <= 15, 1.0, img), 1)
    >>> lev = SilhouetteLevels(gap=0.0, floor=0.5, face=1.0)
    >>> front_of_all(img, lev, 15.0, np.array([40.0]), np.array([40.0]), np.array([0]),
    ...              np.array([57.0]), np.array([40.0]), 15.0, 25.5, np.zeros(0), np.zeros(0),
    ...              42.0)
    [0]
    >>> front_of_all(img, lev, 15.0, np.array([57.0]), np.array([40.0]), np.array([0]),
    ...              np.array([40.0]), np.array([40.0]), 15.0, 25.5, np.zeros(0), np.zeros(0),
    ...              42.0)
    []
    """
    sx, sy = np.asarray(x_px, np.float64), np.asarray(y_px, np.float64)
    taken: list[int] = []
    judged: list[int] = []
    for j in order:
        cx, cy = float(circles_x_px[j]), float(circles_y_px[j])
        # circles fitted from nearby starts settle on one disc: judged once
        if judged and np.hypot(circles_x_px[judged] - cx, circles_y_px[judged] - cy).min() < 0.5:
            continue
        judged.append(int(j))
        if np.size(large_x_px) and np.hypot(large_x_px - cx, large_y_px - cy).min() < \
                small_in_large_px:
            continue
        if taken and np.hypot(circles_x_px[taken] - cx, circles_y_px[taken] - cy).min() < same_px:
            continue
        d = np.hypot(sx - cx, sy - cy) if sx.size else np.zeros(0)
        over = np.flatnonzero(d < same_px)
        if over.size == 0 or d.min() < apart_px:
            continue
        if all(_in_front(smooth, levels, (cy, cx), (sy[k], sx[k]), radius_px)
               or (large_r_px is not None
                   and _brighter_crescent(smooth, levels, radius_px, cx, cy, sx, sy, int(k),
                                          large_x_px, large_y_px, large_r_px))
               for k in over):
            taken.append(int(j))
    return taken


def _brighter_crescent(smooth: NDArray[np.float64], levels: SilhouetteLevels, radius_px: float,
                       cx_px: float, cy_px: float, x_px: NDArray[np.float64],
                       y_px: NDArray[np.float64], k: int, large_x_px: NDArray[np.float64],
                       large_y_px: NDArray[np.float64], large_r_px: float) -> bool:
    """Whether the circle about ``(cx_px, cy_px)`` is in front of small detection ``k`` of
    ``(x_px, y_px)`` by the crescents the two leave each other (px): its own brighter by
    ``CRESCENT_BRIGHTER`` of the faces' contrast (:func:`~shearseg.imaging.detect.occlusion.\
crescent_level`, the other beads found left out), as a front disc's face is against what
    shows of a disc behind it.

    The arc's edge (:func:`~shearseg.imaging.detect.circles._in_front`) reads the lens, and
    across a thin one (circles 19-25 px apart) or a bright fringe on the front rim it does not
    say "in front"; the crescents lie outside the lens. On render3d's photoelastic packings
    10-12 ... 60-62 and 6 frames (24 frames) this took 2 front discs that the arc's edge left
    (19.6 and 24.3 px from the detection of the disc behind), and no other circle.
    """
    rest = np.arange(np.size(x_px)) != k
    bx = np.concatenate([np.asarray(x_px, np.float64)[rest], np.asarray(large_x_px, np.float64)])
    by = np.concatenate([np.asarray(y_px, np.float64)[rest], np.asarray(large_y_px, np.float64)])
    br = np.concatenate([np.full(int(rest.sum()), radius_px),
                         np.full(np.size(large_x_px), large_r_px)])
    gain = (crescent_level(smooth, levels, cy_px, cx_px, y_px[k], x_px[k], radius_px, bx, by, br)
            - crescent_level(smooth, levels, y_px[k], x_px[k], cy_px, cx_px, radius_px, bx, by,
                             br))
    return bool(gain >= CRESCENT_BRIGHTER)
