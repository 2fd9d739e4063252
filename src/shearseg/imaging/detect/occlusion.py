"""Which of two overlapping discs is in front, read on the part of each that the other leaves.

A small detection on the fringed path (:class:`~shearseg.imaging.detect.fringed.FringedPath`)
can sit on a disc behind a front disc: the two make one blob on the silhouette, and the cues
read on the lens they share (:mod:`~shearseg.imaging.detect.overlap`: the rim's shading and
the arc's edge) turn towards the disc behind where the front disc carries a bright fringe on its
own rim. This module reads what lies *outside* the lens instead.

Of two overlapping disc circles, each claims a crescent the other does not cover. The front
disc's crescent is its own face, whole. The crescent of a disc behind is what shows of it past
the front disc: a face that lies deeper in the packing, behind the front layer, which less
light reaches, so it is seen dimmer than a front face (render3d dims every hit by its depth,
``exp(-z / 60 px)`` for the photoelastic family; a disc behind lies 25-30 px deeper than the
front layer's faces). And a circle fitted off its disc, half on the disc and half beside it,
claims a crescent of the dark surround. Either way the circle whose crescent is brighter is the
front disc (:func:`crescent_level`, :func:`brighter_fronts`).

Measured on render3d's photoelastic frames (6 frames and packings 10-12 ... 50-52: 21
frames, in the state the fringed path's last rule leaves), taking for each small detection the
disc circle 5 px or more from it whose crescent is brighter than the detection's by at least
0.1 of the faces' contrast and which shows 3 or more of its own rays on the gap beyond the
detection's circle (:func:`crescent_front_moves`): 39 moves, 27 from a disc behind (or one cut
by the frame) onto the front disc over it, 12 from a circle 4.5-7 px off its disc onto that
disc (to 0.1-1.1 px); none onto a disc behind, none onto no disc. The cue does not read the
fringes, so a bright fringe on the front disc's rim does not turn it.

Where the front disc lies ``CRESCENT_ADD_APART`` (0.3) of a small diameter or more from the
bead found, that bead shows at least 37 % of its disc: it is a bead seen behind, and stays; the
front disc is added beside it (``add``: circles from 10, 15 and 20 px, the same tests). A disc
added may lie closer than a front layer's limit to other beads found where its crescent is the
brighter against each of them too: they are discs behind it as well (the limit holds between
front discs). With half a diameter and the limit to every bead found, on the frames above after
the moves: 5 discs added, 4 front discs missed until then and 1 disc behind (listed in the
truth, 3.2 px off); none false.

Limit: the cue assumes a disc behind is seen dimmer than one in front (light reaches it past
the front layer). A lamp behind the packing shining through the gaps would turn it round. And
fringes bias it: where a face's fringes are not point symmetric (render3d's
photoelastic_contacts) a front disc's crescent may be the dimmer. So the outline is read as well
(:func:`_front_key`): the front disc's arc runs across the lens as the edge between the two
faces; a brighter crescent is not taken against it, and a crescent no brighter nor dimmer is
taken where the outline says so (``CRESCENT_OFF_DISC``, ``CRESCENT_ARC_FRONT``).

Units: pixels; the centre of the top-left pixel is ``(0, 0)``, ``y`` along rows.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from ...errors import InputError
from .circles import (
    _ARC_MARGIN,
    _SILHOUETTE_GAP_INSIDE,
    _SILHOUETTE_TOL_PX,
    _arc_edge,
    _silhouette_circle,
    _starts_px,
)
from .overlap import _FRONT_MAX_MOVE_PX, _FRONT_PASSES, front_starts
from .silhouette import fit_shifts, silhouette_edges

if TYPE_CHECKING:
    from .silhouette import SilhouetteLevels

#: Circles are fitted from starts this far from each small detection, px, in 8 directions
#: (``_FRONT_PASSES`` passes of :func:`~shearseg.imaging.detect.circles._silhouette_circle`),
#: and kept within ``_FRONT_MAX_MOVE_PX`` of their start.
CRESCENT_STARTS_PX = (6.0, 9.0, 12.0)
#: A disc circle this far or more from the detection, px, is another disc than the detection's
#: own (closer, both crescents are a few px wide and the circles mostly one disc's: render3d,
#: 3.5-5 px from a detection, 4 moves of a well-placed front disc by 4-5 px of 12).
CRESCENT_MIN_APART_PX = 5.0
#: Starts for the front discs added beside a bead found (:func:`crescent_front_moves` with
#: ``add``), px, and the least distance of such a disc from that bead, in small diameters: from
#: 0.3 d_S on, the front disc covers at most 63 % of the bead (:func:`~shearseg.imaging.detect.
#: circles._lens_fraction`), which stays a bead seen behind it (a third of its disc; render3d's
#: truth lists a bead behind from 25 % seen on), so both are detections. With 0.5 d_S (39 %
#: covered) and starts (15, 20) px, photoelastic small R on the packings k10-k50: 0.992 / 0.996
#: / 0.992 / 0.993 / 0.990, 6 fr 0.996; with 0.3 d_S and starts (10, 15, 20): 0.992 / 0.999 /
#: 0.992 / 0.993 / 0.996, 6 fr 0.998, no precision lost (the front discs missed lay 9-15 px
#: from the detection of the disc behind). ``CRESCENT_ADD_TURNED_PX``: more starts, turned
#: 22.5 deg (:func:`_add_starts_px`): 0.995 / 0.999 / 0.993 / 0.993 / 0.996, 6 fr 0.999 (with
#: the middle distance turned instead of added: k20 0.997).
CRESCENT_ADD_STARTS_PX = (10.0, 15.0, 20.0)
CRESCENT_ADD_TURNED_PX = (12.5, 17.5)
CRESCENT_ADD_APART = 0.3
#: Rays (of 72) on the gap that the disc circle needs (a ringed front disc shows 8,
#: :meth:`~shearseg.imaging.detect.fringed.FringedPath._add_ringed`) ...
CRESCENT_RAYS = 8
#: ... and of them, this many beyond the detection's circle (by ``CRESCENT_BEYOND_PX``): a
#: front disc shows part of its own rim against the gap where the other disc does not reach.
CRESCENT_OWN_RAYS = 3
CRESCENT_BEYOND_PX = 1.0
#: The disc circle's crescent must be brighter than the detection's by this fraction of the
#: faces' contrast (``face - gap``); front discs against the disc behind them, render3d: 0.10-1.06
#: (median 0.3); a front disc's crescent against that of a disc behind it beside: below 0.1.
CRESCENT_BRIGHTER = 0.1
#: A crescent is read within ``radius - CRESCENT_INSET_PX`` of its centre (clear of the
#: outline's blur), beyond ``radius + CRESCENT_BEYOND_PX`` of the other circle and of every
#: other bead found, on a 1 px grid; fewer than ``CRESCENT_LEAST`` samples: unread.
CRESCENT_INSET_PX = 1.5
CRESCENT_LEAST = 5
#: The adds' circles are fitted twice from each start: as the moves' are, and after
#: ``CRESCENT_WIDE_PASSES`` passes that seek the edge within ``CRESCENT_WIDE_BAND_PX`` of the
#: circle (rather than 2 px), and :func:`brighter_fronts` takes the better. A front disc beside
#: a bead behind shows its rim on few rays (4-12 of 72), so a circle started 3-6 px off finds
#: its edge on a few rays at its sides only, and the fit, which weighs its own centre as 3 rays,
#: creeps: from 3.4-3.8 px off a front disc that shows 12 rays at its true centre, the 3
#: passes ended 3.4-3.8 px off on 4-5 rays (6 passes hardly better). The wide passes reach the
#: rim on both sides; alone (not as a second fit) they lost a front disc at 6 frames whose
#: usual fit was the only one to find it.
CRESCENT_WIDE_PASSES = 2
CRESCENT_WIDE_BAND_PX = 4.0
#: ... only where the usual fit is no disc and has at most this fraction of gap inside (it lies
#: on a face: the front discs so missed showed 0-0.016); the others' second fit (about 1 s CPU
#: a frame on a loaded machine, doubling the adds' cost) found nothing the first did not.
CRESCENT_RETRY_GAP = 0.05
#: The crescents' brightness is a cue the fringes bias: a face's fringes need not be point
#: symmetric (photoelastic_contacts' odd and three-fold terms crowd them on one side), so a
#: front disc's crescent may be the dimmer, or a well placed detection's the darker. The
#: outline is read as well (:func:`~shearseg.imaging.detect.circles._arc_edge`, in units of the
#: faces' contrast): of two overlapping discs the front one's arc runs on across the lens as the
#: edge between the two faces. A disc circle brighter by ``CRESCENT_BRIGHTER`` is not taken
#: where the detection's arc is the edge by ``_ARC_MARGIN`` more than the circle's, unless the
#: crescent's gain is ``CRESCENT_OFF_DISC`` or more (the detection's crescent is then mostly
#: gap: it lies off its disc, and its arc there is the disc's outline against the gap). On
#: render3d's photoelastic_contacts (2 frames and packings 20-60, 17 frames) the veto took back
#: 4 of the 22 moves and adds (a front detection moved 6 px off onto no disc, another 5.5 px
#: off, two circles on no disc) and none onto a front disc; the one move with the arcs against
#: it that was right (a detection 6.6 px off its disc) had a gain of 0.92.
CRESCENT_OFF_DISC = 0.5
#: ... and a disc circle whose crescent is neither brighter nor dimmer by ``CRESCENT_BRIGHTER``
#: is taken where its arc is the edge by ``CRESCENT_ARC_FRONT`` more than the detection's (less
#: the gain where it is negative: a crescent a little dimmer counts against the arc), while the
#: detection's own arc across the lens is at most ``CRESCENT_ARC_NONE`` of the contrast (no
#: outline of its own there: it is not the front disc). Of the 1407 circles the rule weighed on
#: those 17 frames, 13 have an arc 0.08 or more over the detection's, the detection's own arc at
#: most 0.08 and a gain within 0.1: all lie on front discs where the detection was on a disc
#: behind or on none (without the limit on the detection's arc 3 more, front detections that
#: would move onto no disc). Replayed, 6 front discs missed until then found (and the default
#: photoelastic family's packing 30-32: one, the disc beside a false detection at the top edge).
CRESCENT_ARC_FRONT = 0.08
CRESCENT_ARC_NONE = 0.08

__all__ = ["CRESCENT_ADD_APART", "CRESCENT_ADD_STARTS_PX", "CRESCENT_ADD_TURNED_PX",
           "CRESCENT_ARC_FRONT", "CRESCENT_ARC_NONE", "CRESCENT_BRIGHTER", "CRESCENT_MIN_APART_PX",
           "CRESCENT_OFF_DISC", "CRESCENT_OWN_RAYS", "CRESCENT_RAYS", "CRESCENT_RETRY_GAP",
           "CRESCENT_STARTS_PX", "CRESCENT_WIDE_BAND_PX", "CRESCENT_WIDE_PASSES",
           "brighter_fronts", "crescent_front_moves", "crescent_level", "rays_beyond"]


def crescent_level(smooth: NDArray[np.float64], levels: SilhouetteLevels, y_px: float,
                   x_px: float, other_y_px: float, other_x_px: float, radius_px: float,
                   beads_x_px: NDArray[np.float64], beads_y_px: NDArray[np.float64],
                   beads_r_px: NDArray[np.float64]) -> float:
    """Mean brightness of the crescent of the disc of radius ``radius_px`` about ``(y_px,
    x_px)`` that the circle of the same radius about ``(other_y_px, other_x_px)`` and the beads
    ``(beads_x_px, beads_y_px)`` (radii ``beads_r_px``) leave, in units of the faces' contrast:
    ``(mean - gap) / (face - gap)`` (all px).

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The smoothed frame (:func:`~shearseg.imaging.detect.circles._smoothed`).
    levels : SilhouetteLevels
        The frame's gap and faces.
    y_px, x_px : float
        The disc's centre, px.
    other_y_px, other_x_px : float
        The other circle's centre, px.
    radius_px : float
        Both circles' radius, px.
    beads_x_px, beads_y_px, beads_r_px : ndarray (k,)
        Other beads found and their radii, px; their discs are left out too.

    Returns
    -------
    float
        The level of the samples (1 px grid, bilinear) within ``radius_px -
        CRESCENT_INSET_PX`` of the centre, beyond ``CRESCENT_BEYOND_PX`` outside the other
        circle and every bead, in the frame; NaN where fewer than ``CRESCENT_LEAST`` are.

    Raises
    ------
    InputError
        Where the faces are no brighter than the gap (no contrast to scale by).

    Examples
    --------
    A bright disc at ``(20, 20)`` in front of a dimmer one at ``(20, 30)``: its crescent
    stands at the faces' level, the other's at 0.4 of it.

    >>> from shearseg.imaging.detect.silhouette import SilhouetteLevels
    >>> yy, xx = np.mgrid[0:40, 0:50].astype(float)
    >>> img = np.where(np.hypot(yy - 20, xx - 30) <= 10, 0.4, 0.0)
    >>> img = np.where(np.hypot(yy - 20, xx - 20) <= 10, 1.0, img)
    >>> lev, none = SilhouetteLevels(gap=0.0, floor=0.3, face=1.0), np.zeros(0)
    >>> a = crescent_level(img, lev, 20, 20, 20, 30, 10.0, none, none, none)
    >>> b = crescent_level(img, lev, 20, 30, 20, 20, 10.0, none, none, none)
    >>> round(a, 2), round(b, 2)
    (1.0, 0.4)
    """
    contrast = float(levels.face - levels.gap)
    if not contrast > 0:
        raise InputError(f"faces at {levels.face:g} are no brighter than the gap at "
                         f"{levels.gap:g}: a crescent's level cannot be scaled")
    reach = float(radius_px) - CRESCENT_INSET_PX
    n = int(np.ceil(reach))
    dy, dx = np.mgrid[-n:n + 1, -n:n + 1].astype(np.float64)
    inside = np.hypot(dy, dx) <= reach
    py, px = y_px + dy[inside], x_px + dx[inside]
    keep = np.hypot(py - other_y_px, px - other_x_px) > radius_px + CRESCENT_BEYOND_PX
    bx, by, br = (np.asarray(a, np.float64) for a in (beads_x_px, beads_y_px, beads_r_px))
    near = np.hypot(bx - x_px, by - y_px) < radius_px + br + CRESCENT_BEYOND_PX
    for cx, cy, cr in zip(bx[near], by[near], br[near], strict=True):
        keep &= np.hypot(px - cx, py - cy) > cr + CRESCENT_BEYOND_PX
    h_px, w_px = smooth.shape
    keep &= (py >= 0) & (py <= h_px - 1) & (px >= 0) & (px <= w_px - 1)
    if np.count_nonzero(keep) < CRESCENT_LEAST:
        return float("nan")
    v = ndimage.map_coordinates(smooth, [py[keep], px[keep]], order=1, mode="nearest")
    return float((np.mean(v) - levels.gap) / contrast)


def rays_beyond(rho_px: NDArray[np.float64], on: NDArray[np.bool_], y_px: float, x_px: float,
                other_y_px: float, other_x_px: float, other_r_px: float) -> int:
    """How many of a circle's rays on the gap put their edge beyond another circle.

    Parameters
    ----------
    rho_px : ndarray (n_rays,)
        The edge's distance from ``(y_px, x_px)`` along each ray (evenly spaced from the
        ``+x`` axis towards ``+y``), px.
    on : ndarray of bool (n_rays,)
        The rays whose edge is on the circle.
    y_px, x_px : float
        The circle's centre, px.
    other_y_px, other_x_px, other_r_px : float
        The other circle's centre and radius, px.

    Returns
    -------
    int
        The rays in ``on`` whose edge lies more than ``CRESCENT_BEYOND_PX`` outside the other
        circle.

    Examples
    --------
    A circle of radius 10 about the origin, another about ``(0, 8)``: the rays more than
    about 75 degrees from ``+x`` reach beyond it.

    >>> rays_beyond(np.full(72, 10.0), np.ones(72, bool), 0.0, 0.0, 0.0, 8.0, 10.0)
    43
    """
    th = 2.0 * np.pi * np.arange(np.size(rho_px)) / np.size(rho_px)
    ey, ex = y_px + rho_px * np.sin(th), x_px + rho_px * np.cos(th)
    beyond = np.hypot(ey - other_y_px, ex - other_x_px) > other_r_px + CRESCENT_BEYOND_PX
    return int(np.count_nonzero(on & beyond))


def brighter_fronts(smooth: NDArray[np.float64], levels: SilhouetteLevels, radius_px: float,
                    x_px: NDArray[np.float64], y_px: NDArray[np.float64],
                    circles_x_px: NDArray[np.float64], circles_y_px: NDArray[np.float64],
                    is_disc: NDArray[np.bool_], own_rays: NDArray[np.int64], same_px: float,
                    large_x_px: NDArray[np.float64], large_y_px: NDArray[np.float64],
                    large_r_px: float, small_in_large_px: float,
                    min_apart_px: float = CRESCENT_MIN_APART_PX, add: bool = False,
                    ) -> list[tuple[int, float, float]]:
    """The small detections that sit on a disc behind another, or off their disc: ``(index,
    x, y)`` (px) of each to move to the disc circle whose crescent is brighter; with ``add``,
    the detections that a front disc overlaps, and that disc, to add.

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The smoothed frame.
    levels : SilhouetteLevels
        The frame's gap and faces.
    radius_px : float
        The small discs' silhouette radius, px.
    x_px, y_px : ndarray (n,)
        The small detections, px.
    circles_x_px, circles_y_px : ndarray (n, m)
        Circles fitted on the silhouette from ``m`` starts about each detection, px.
    is_disc : ndarray of bool (n, m)
        Which of them are discs (``CRESCENT_RAYS`` rays on the gap, no gap inside).
    own_rays : ndarray of int (n, m)
        Of each circle's rays on the gap, those beyond the detection's circle
        (:func:`rays_beyond`).
    same_px : float
        Two front discs lie at least this far apart, px.
    large_x_px, large_y_px : ndarray (k,)
        The large detections, px.
    large_r_px : float
        Their radius, px.
    small_in_large_px : float
        A small disc lies at least this far from a large one in a front layer, px.
    min_apart_px : float
        The least distance of a disc circle from its detection, px.
    add : bool
        Whether the disc circle is added in front of the detection, which stays (and the
        circles added are beads found for those judged after them), rather than the
        detection moved there.

    Returns
    -------
    list of (int, float, float)
        For each detection that moves (at most once), or that a disc is added in front of (at
        most one): its index, the disc's ``x`` and ``y``, px.

    Notes
    -----
    A disc circle ``min_apart_px`` to ``same_px`` from its detection, with
    ``CRESCENT_OWN_RAYS`` rays on the gap beyond the detection's circle, inside the frame and
    clear of every other detection by a front layer's limits (the detections as moved so
    far), takes the detection where its crescent (:func:`crescent_level`, the other beads
    left out) is brighter than the detection's by ``CRESCENT_BRIGHTER``; of several, the
    brightest by most.
    """
    xs, ys = np.array(x_px, np.float64), np.array(y_px, np.float64)
    lx, ly = np.asarray(large_x_px, np.float64), np.asarray(large_y_px, np.float64)
    moves: list[tuple[int, float, float]] = []
    if xs.size == 0 or not levels.face > levels.gap:
        return moves
    h_px, w_px = smooth.shape
    n_found = xs.size
    for j in range(np.size(x_px)):
        d = np.hypot(circles_x_px[j] - xs[j], circles_y_px[j] - ys[j])
        cand = np.flatnonzero(is_disc[j] & (own_rays[j] >= CRESCENT_OWN_RAYS)
                              & (d >= min_apart_px) & (d < same_px))
        if cand.size == 0:
            continue
        others = np.arange(xs.size) != j
        bx = np.concatenate([xs[others], lx])
        by = np.concatenate([ys[others], ly])
        br = np.concatenate([np.full(xs.size - 1, radius_px), np.full(lx.size, large_r_px)])
        n_others = xs.size - 1
        best, best_key = -1, (-1, -np.inf)
        for k in cand:
            cx, cy = float(circles_x_px[j, k]), float(circles_y_px[j, k])
            if not (radius_px <= cx <= w_px - 1 - radius_px
                    and radius_px <= cy <= h_px - 1 - radius_px):
                continue
            if (lx.size and np.hypot(lx - cx, ly - cy).min() < small_in_large_px) or (
                    n_others and not _clear_of_others(smooth, levels, radius_px, cx, cy, xs, ys,
                                                      others, n_found if add else 0,
                                                      min_apart_px, same_px, lx, ly,
                                                      large_r_px)):
                continue
            gain = (crescent_level(smooth, levels, cy, cx, ys[j], xs[j], radius_px, bx, by, br)
                    - crescent_level(smooth, levels, ys[j], xs[j], cy, cx, radius_px, bx, by,
                                     br))
            if not gain >= -CRESCENT_BRIGHTER:
                continue
            key = _front_key(smooth, levels, radius_px, cx, cy, xs[j], ys[j], gain)
            if key is not None and key > best_key:
                best, best_key = int(k), key
        if best >= 0:
            bx_, by_ = float(circles_x_px[j, best]), float(circles_y_px[j, best])
            if add:
                xs, ys = np.append(xs, bx_), np.append(ys, by_)
            else:
                xs[j], ys[j] = bx_, by_
            moves.append((j, bx_, by_))
    return moves


def _front_key(smooth: NDArray[np.float64], levels: SilhouetteLevels, radius_px: float,
               cx_px: float, cy_px: float, x_px: float, y_px: float, gain: float
               ) -> tuple[int, float] | None:
    """How a disc circle about ``(cx_px, cy_px)`` ranks as the front disc over the detection at
    ``(x_px, y_px)`` (all px) whose crescent it outshines by ``gain``: ``(1, gain)`` where the
    crescent is brighter by ``CRESCENT_BRIGHTER`` and the arcs do not say the detection is in
    front (``CRESCENT_OFF_DISC``), ``(0, arc)`` where the brightness says neither and the
    circle's arc across the lens is the edge (``CRESCENT_ARC_FRONT``, ``CRESCENT_ARC_NONE``);
    ``None``: not the front disc. Larger is better."""
    contrast = float(levels.face - levels.gap)
    e_to = _arc_edge(smooth, cy_px, cx_px, y_px, x_px, radius_px) / contrast
    e_from = _arc_edge(smooth, y_px, x_px, cy_px, cx_px, radius_px) / contrast
    arc = e_to - e_from  # NaN (an arc too short to read) says nothing either way
    if gain >= CRESCENT_BRIGHTER:
        if gain < CRESCENT_OFF_DISC and arc <= -_ARC_MARGIN:
            return None
        return (1, gain)
    # (a crescent a little dimmer counts against the arc)
    if arc + min(gain, 0.0) >= CRESCENT_ARC_FRONT and e_from <= CRESCENT_ARC_NONE:
        return (0, arc)
    return None


def _clear_of_others(smooth: NDArray[np.float64], levels: SilhouetteLevels, radius_px: float,
                     cx_px: float, cy_px: float, xs_px: NDArray[np.float64],
                     ys_px: NDArray[np.float64], others: NDArray[np.bool_], n_behind: int,
                     apart_px: float, same_px: float, large_x_px: NDArray[np.float64],
                     large_y_px: NDArray[np.float64], large_r_px: float) -> bool:
    """Whether a disc circle about ``(cx_px, cy_px)`` clears the other small detections
    (``others`` of ``xs_px, ys_px``) as a front disc may (all px).

    Two front discs lie at least ``same_px`` apart. A disc behind may lie closer to a front
    disc, down to ``apart_px``, where the circle's crescent against it is the brighter by
    ``CRESCENT_BRIGHTER`` (:func:`crescent_level`): that one is behind the circle too, as the
    detection the circle is added in front of. Only the first ``n_behind`` detections (those
    found before the adds) may be such a disc behind; a disc added is a front disc.
    """
    dist = np.hypot(xs_px - cx_px, ys_px - cy_px)
    close = np.flatnonzero(others & (dist < same_px))
    for i in close:
        if i >= n_behind or dist[i] < apart_px:
            return False
        rest = np.arange(xs_px.size) != i
        bx = np.concatenate([xs_px[rest], large_x_px])
        by = np.concatenate([ys_px[rest], large_y_px])
        br = np.concatenate([np.full(xs_px.size - 1, radius_px),
                             np.full(np.size(large_x_px), large_r_px)])
        gain = (crescent_level(smooth, levels, cy_px, cx_px, ys_px[i], xs_px[i], radius_px,
                               bx, by, br)
                - crescent_level(smooth, levels, ys_px[i], xs_px[i], cy_px, cx_px, radius_px,
                                 bx, by, br))
        if not gain >= CRESCENT_BRIGHTER:
            return False
    return True


def _add_starts_px() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Offsets ``(dy, dx)`` (px) of the adds' starts: ``CRESCENT_ADD_STARTS_PX`` in 8
    directions each, and ``CRESCENT_ADD_TURNED_PX`` in 8 directions turned by 22.5 deg, so
    that a disc 8-22 px off in any direction lies within ``_FRONT_MAX_MOVE_PX`` of a start
    (5.4 px at most; the 8 directions alone leave it up to 8.3 px from the nearest, 22.5 deg
    between two)."""
    oy, ox = _starts_px(CRESCENT_ADD_STARTS_PX)
    th = (np.arange(8) + 0.5) * np.pi / 4
    return (np.concatenate([oy] + [a * np.sin(th) for a in CRESCENT_ADD_TURNED_PX]),
            np.concatenate([ox] + [a * np.cos(th) for a in CRESCENT_ADD_TURNED_PX]))


def _wide_start(smooth: NDArray[np.float64], levels: SilhouetteLevels, y_px: NDArray[np.float64],
                x_px: NDArray[np.float64], radius_px: float
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Starts ``(y, x)`` (px) moved by ``CRESCENT_WIDE_PASSES`` fits to the edges sought within
    ``CRESCENT_WIDE_BAND_PX`` of a circle of ``radius_px`` about them (px)."""
    y, x = np.array(y_px, np.float64), np.array(x_px, np.float64)
    for _ in range(CRESCENT_WIDE_PASSES):
        rho, found = silhouette_edges(smooth, y, x, radius_px, levels.gap, levels.reach,
                                      band_px=CRESCENT_WIDE_BAND_PX)
        dy, dx, _ = fit_shifts(rho, found, radius_px)
        y, x = y + dy, x + dx
    return y, x


def _disc_fits(smooth: NDArray[np.float64], levels: SilhouetteLevels, sy: NDArray[np.float64],
               sx: NDArray[np.float64], fy: NDArray[np.float64], fx: NDArray[np.float64],
               fit: NDArray[np.bool_], radius_px: float
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_],
                          NDArray[np.float64]]:
    """Circles ``(cy, cx)`` fitted from ``(fy, fx)`` where ``fit`` (elsewhere the start
    ``(sy, sx)``), which are discs (``CRESCENT_RAYS`` rays on the gap, no gap inside, within
    ``_FRONT_MAX_MOVE_PX`` of the start ``(sy, sx)``), and their gap inside (1 where not
    fitted); all px, arrays of the starts' shape."""
    cy, cx = sy.copy(), sx.copy()
    disc = np.zeros(fit.shape, bool)
    gap = np.ones(fit.shape)
    if fit.any():
        cy[fit], cx[fit], n_on, gap[fit] = _silhouette_circle(smooth, levels, fy[fit], fx[fit],
                                                              radius_px, n_pass=_FRONT_PASSES)
        disc[fit] = ((n_on >= CRESCENT_RAYS) & (gap[fit] <= _SILHOUETTE_GAP_INSIDE)
                     & (np.hypot(cy[fit] - sy[fit], cx[fit] - sx[fit]) <= _FRONT_MAX_MOVE_PX))
    return cy, cx, disc, gap


def crescent_front_moves(smooth: NDArray[np.float64], levels: SilhouetteLevels,
                         radius_px: float, small_x_px: NDArray[np.float64],
                         small_y_px: NDArray[np.float64], large_x_px: NDArray[np.float64],
                         large_y_px: NDArray[np.float64], large_r_px: float, same_px: float,
                         small_in_large_px: float, add: bool = False
                         ) -> list[tuple[int, float, float]]:
    """:func:`brighter_fronts` on the disc circles fitted about each small detection.

    Circles of radius ``radius_px`` (px) are fitted on the silhouette from
    ``CRESCENT_STARTS_PX`` (with ``add``: ``CRESCENT_ADD_STARTS_PX``, and those
    ``CRESCENT_ADD_APART`` of ``2 radius_px`` or more from their detection kept) about each
    small detection ``(small_x_px, small_y_px)`` (px;
    starts in the gap, or from which no circle could clear the other detections, skipped:
    :func:`~shearseg.imaging.detect.overlap.front_starts`), ``_FRONT_PASSES`` passes, and are
    discs with ``CRESCENT_RAYS`` rays on the gap, no gap inside and within
    ``_FRONT_MAX_MOVE_PX`` of their start. The other parameters are :func:`brighter_fronts`'s.

    Returns
    -------
    list of (int, float, float)
        :func:`brighter_fronts`'s moves.
    """
    x, y = np.asarray(small_x_px, np.float64), np.asarray(small_y_px, np.float64)
    if x.size == 0:
        return []
    oy, ox = _add_starts_px() if add else _starts_px(CRESCENT_STARTS_PX)
    apart = CRESCENT_ADD_APART * 2.0 * radius_px if add else CRESCENT_MIN_APART_PX
    # with add, a start may lie near a disc behind (brighter_fronts tells it from a front disc)
    sy, sx, free = front_starts(smooth, levels.reach, x, y, oy, ox,
                                apart if add else same_px,
                                large_x_px, large_y_px, small_in_large_px)
    if not free.any():
        return []
    cy, cx, disc, gap = _disc_fits(smooth, levels, sy, sx, sy, sx, free, radius_px)
    if add:
        # a start whose usual fit is no disc but lies on a face (little gap inside) is fitted
        # again after passes that seek the edge in a wider band
        again = free & ~disc & (gap <= CRESCENT_RETRY_GAP)
        wy, wx = sy.copy(), sx.copy()
        if again.any():
            wy[again], wx[again] = _wide_start(smooth, levels, sy[again], sx[again], radius_px)
        cy2, cx2, disc2, _ = _disc_fits(smooth, levels, sy, sx, wy, wx, again, radius_px)
        cy, cx = np.concatenate([cy, cy2], axis=1), np.concatenate([cx, cx2], axis=1)
        disc = np.concatenate([disc, disc2], axis=1)
    own = np.zeros(disc.shape, np.int64)
    jj, kk = np.nonzero(disc)
    if jj.size == 0:
        return []
    rho, found = silhouette_edges(smooth, cy[jj, kk], cx[jj, kk], radius_px, levels.gap,
                                  levels.reach)
    on = found & (np.abs(rho - radius_px) < _SILHOUETTE_TOL_PX)
    for i, (j, k) in enumerate(zip(jj, kk, strict=True)):
        own[j, k] = rays_beyond(rho[i], on[i], cy[j, k], cx[j, k], y[j], x[j], radius_px)
    return brighter_fronts(smooth, levels, radius_px, x, y, cx, cy, disc, own, same_px,
                           large_x_px, large_y_px, large_r_px, small_in_large_px, apart, add)
