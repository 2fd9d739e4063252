"""Small discs moved to where they touch their neighbours, as the beads of a front layer do.

Beads of one layer against a window touch: two spheres of radii ``r1`` and ``r2`` that touch
each other and the window project ``r1 + r2 - (sqrt(r1) - sqrt(r2))^2`` apart
(:func:`~shearseg.imaging.detect.rim.touching_overlap_px`). On render3d photoelastic_contacts
(fringes with an odd and a three-fold term, so not point symmetric) the small detections left
more than 1 px off their disc at the end of the fringed path (10-19 a set of about 740) are
mostly of two kinds: a front disc merged with a disc behind it (or with the patch of a hidden
disc seen in the gap beside it), whose silhouette is the union of both and puts the detection
between them, 2-8 px off; and a front disc 1-2 px off towards a neighbour. Either way the
detection cuts into a bead found (beyond touching) while a place 1-9 px away touches three or
more beads found and cuts into none: that is where a front disc sits in a packing. The
silhouette cannot be the judge here (at the true centre of the merged disc 3 rays of 72 meet
the gap, at the detection 14), so the face is: the place moved to must not be gap inside, and
its face must be more nearly point symmetric than the detection's (the fringes of these discs
are not point symmetric, but about their own centre less asymmetric than about a point beside
it; :func:`~shearseg.imaging.detect.symmetry.symmetry_cost`).

Where the merged front disc touches fewer than three beads found, or sits at the frame's edge,
its detection often sees little of its rim (0-8 rays of 72 on the gap) while a circle
fitted from a start beside it sees much of it (13-20): :func:`rim_seen_centres` moves it
there where that circle clears every bead found and its face is much more nearly point
symmetric.

Measured on the final detections of c28ae2a (render3d photoelastic_contacts, 2, 3 and 6
frames and packings 10-60 of 3 frames each): docs/detection.md, "Front discs by their
contacts".

Units: pixels; the centre of the top-left pixel is ``(0, 0)``, ``y`` along rows.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ...errors import InputError
from .circles import _SILHOUETTE_GAP_INSIDE, _silhouette_circle, _starts_px
from .rim import touching_overlap_px
from .silhouette import SilhouetteLevels
from .symmetry import symmetry_cost

__all__ = ["CUT_PX", "MIN_RIM_RAYS", "MIN_TOUCHING", "SYMMETRY_GAIN", "rim_seen_centres",
           "touching_centres", "touching_places"]

#: A small detection is looked at where it cuts into a bead found by more than this beyond
#: touching, px (well-placed discs, 0.3 px off, cut less than 0.6 px into a front neighbour).
CUT_PX = 1.0
#: Two beads touch where their centres lie within this of the touching distance, px.
TOUCH_TOL_PX = 0.8
#: The place moved to touches at least this many beads found, and more than the detection.
MIN_TOUCHING = 3
#: ... cuts no bead found by more than this beyond touching, px ...
CLEAR_PX = 0.5
#: ... lies this far from the detection, px (a front disc merged with the one behind: 2-8 px) ...
MOVE_MIN_PX = 1.0
MOVE_MAX_PX = 9.0
#: ... its face's symmetry cost is lower than the detection's by more than this (offline on the
#: final detections of c28ae2a, 8 sets: without the test 16 of 49 moves of front discs made
#: them worse and one left its disc for a disc behind; with 0 4 of 36, with 0.05 3 of 27 but
#: the 7.9 px error of 6 frames kept, cost 0.73 -> 0.70) ...
SYMMETRY_GAIN = 0.0
#: ... and shows its rim on the gap (within ``_SILHOUETTE_TOL_PX`` of the circle) on at least this
#: many of 72 rays: a place whose outline meets the gap nowhere is no disc's (offline, the two
#: moves of well-placed discs 2.3 and 2.9 px off showed 0 and 1; the moves onto front discs 2-23).
MIN_RIM_RAYS = 2
#: :func:`rim_seen_centres`: a detection whose rim meets the gap on at most this many rays of 72
#: ... (replayed on the 9 sets: 4 and 8 the same but for packing 60-62, 0.441 px with 4, 0.405
#: with 8 and 10; with 12 a front disc of packing 10-12 was lost, recall 1.000 -> 0.9987) ...
FEW_RIM_RAYS = 8
#: ... moves to the circle fitted from these starts about it (px, 8 directions each) ...
FAR_STARTS_PX = (3.0, 6.0, 9.0)
#: ... that shows its rim on the gap on at least this many rays ...
MANY_RIM_RAYS = 13
#: ... where that circle's face is more nearly point symmetric by at least this (offline on the
#: 9 sets after :func:`touching_centres`, with 4 rays as ``FEW_RIM_RAYS``, every circle that
#: passed the other tests with a gain of 0.3 or more lay on its detection's disc: 0.45-0.93; the
#: others, 0.15 and less or a rise, on false detections at the frame's edge or beside discs
#: behind; with 8, one detection of a disc listed behind moved 4.4 px off it, gain 0.81).
FAR_SYMMETRY_GAIN = 0.3
#: Beads whose touching distance lies within this of the detection's are its neighbours, px.
NEAR_PX = 12.0



def _centres(name: str, x_px: NDArray, y_px: NDArray, large_x_px: NDArray, large_y_px: NDArray
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                        NDArray[np.float64]]:
    """The small centres (copies, to move) and the large ones, checked for ``name``."""
    x, y = np.array(x_px, np.float64), np.array(y_px, np.float64)
    lx, ly = np.asarray(large_x_px, np.float64), np.asarray(large_y_px, np.float64)
    if x.shape != y.shape or x.ndim != 1 or lx.shape != ly.shape:
        raise InputError(f"{name}: centres must be 1-D of one length each")
    return x, y, lx, ly

def touching_places(x_px: float, y_px: float, nx_px: NDArray[np.float64],
                    ny_px: NDArray[np.float64], nd_px: NDArray[np.float64],
                    min_px: float = MOVE_MIN_PX, max_px: float = MOVE_MAX_PX
                    ) -> NDArray[np.float64]:
    """The places ``min_px`` to ``max_px`` from ``(x_px, y_px)`` that lie ``nd_px`` from two of
    the beads ``(nx_px, ny_px)`` at once (each pair's two circle intersections), px.

    Parameters
    ----------
    x_px, y_px : float
        The detection, px.
    nx_px, ny_px : ndarray (m,)
        The beads, px.
    nd_px : ndarray (m,)
        The distance at which a disc touches each bead, px.
    min_px, max_px : float
        The nearest and farthest place kept, px.

    Returns
    -------
    ndarray (k, 2)
        ``(x, y)`` of each place, px.

    Examples
    --------
    Beads at ``(0, 0)`` and ``(30, 0)``, touching at 30 px: the places touching both lie at
    ``(15, +-25.98)``.

    >>> p = touching_places(15.0, 20.0, np.array([0.0, 30.0]), np.array([0.0, 0.0]),
    ...                     np.array([30.0, 30.0]))
    >>> print(np.round(p, 2))
    [[15.   25.98]]
    """
    nx, ny, nd = (np.asarray(a, np.float64) for a in (nx_px, ny_px, nd_px))
    if not (nx.shape == ny.shape == nd.shape) or nx.ndim != 1:
        raise InputError("touching_places: bead centres and distances must be 1-D of one length")
    a, b = np.triu_indices(nx.size, 1)
    dx, dy = nx[b] - nx[a], ny[b] - ny[a]
    d = np.hypot(dx, dy)
    ra, rb = nd[a], nd[b]
    ok = (d > 1e-9) & (d <= ra + rb) & (d >= np.abs(ra - rb))
    a, b, dx, dy, d, ra, rb = a[ok], b[ok], dx[ok], dy[ok], d[ok], ra[ok], rb[ok]
    along = (ra ** 2 - rb ** 2 + d ** 2) / (2 * d)
    h = np.sqrt(np.maximum(ra ** 2 - along ** 2, 0.0))
    mx, my = nx[a] + along * dx / d, ny[a] + along * dy / d
    px = np.concatenate([mx - h * dy / d, mx + h * dy / d])
    py = np.concatenate([my + h * dx / d, my - h * dx / d])
    move = np.hypot(px - x_px, py - y_px)
    keep = (move >= min_px) & (move <= max_px)
    return np.column_stack([px[keep], py[keep]])


def touching_centres(smooth: NDArray[np.float64], levels: SilhouetteLevels, radius_px: float,
                     r_px: float, x_px: NDArray[np.float64], y_px: NDArray[np.float64],
                     large_x_px: NDArray[np.float64], large_y_px: NDArray[np.float64],
                     large_r_px: float
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Small discs that cut into a bead found moved to the place beside them that touches the
    most beads found (module docstring).

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The smoothed frame.
    levels : SilhouetteLevels
        The frame's gap and faces.
    radius_px : float
        The small discs' silhouette radius (for the gap inside), px.
    r_px : float
        The small discs' radius, px.
    x_px, y_px : ndarray (n,)
        The small detections, px.
    large_x_px, large_y_px : ndarray (k,)
        The large detections, px.
    large_r_px : float
        Their radius, px.

    Returns
    -------
    x_px, y_px : ndarray (n,)
        The centres, px.
    moved : ndarray of bool (n,)
        Which moved.

    Notes
    -----
    Each detection in turn, against the others where they are by then: where it cuts into a
    bead by more than ``CUT_PX``, of the places ``MOVE_MIN_PX`` to ``MOVE_MAX_PX`` away that
    touch two of its neighbours and cut into no bead by more than ``CLEAR_PX``, the one that
    touches most (then the nearest) is taken where it touches ``MIN_TOUCHING`` or more and
    more than the detection does, has no gap inside, and its face (inside the frame, as the
    detection's) has a symmetry cost lower by more than ``SYMMETRY_GAIN``, and its rim meets
    the gap on ``MIN_RIM_RAYS`` rays or more.
    """
    x, y, lx, ly = _centres("touching_centres", x_px, y_px, large_x_px, large_y_px)
    moved = np.zeros(x.size, bool)
    if x.size == 0 or not levels.face > levels.gap:
        return x, y, moved
    rows, cols = smooth.shape
    n = x.size
    nr = np.concatenate([np.full(n - 1, float(r_px)), np.full(lx.size, float(large_r_px))])
    nd = r_px + nr - touching_overlap_px(r_px, nr)

    def inside(px: float, py: float) -> bool:
        return r_px <= px <= cols - 1 - r_px and r_px <= py <= rows - 1 - r_px

    for j in range(n):
        keep = np.arange(n) != j
        nx, ny = np.concatenate([x[keep], lx]), np.concatenate([y[keep], ly])
        dist = np.hypot(nx - x[j], ny - y[j])
        if nx.size < 2 or not np.max(nd - dist) > CUT_PX or not inside(x[j], y[j]):
            continue
        near = np.flatnonzero(dist < nd + NEAR_PX)
        places = touching_places(x[j], y[j], nx[near], ny[near], nd[near])
        if places.size == 0:
            continue
        dp = np.hypot(nx[None, :] - places[:, :1], ny[None, :] - places[:, 1:])
        clear = np.max(nd[None, :] - dp, axis=1) <= CLEAR_PX
        if not clear.any():
            continue
        places, dp = places[clear], dp[clear]
        n_touch = np.sum(np.abs(dp - nd[None, :]) < TOUCH_TOL_PX, axis=1)
        move = np.hypot(places[:, 0] - x[j], places[:, 1] - y[j])
        best = np.lexsort((move, -n_touch))[0]
        px, py = float(places[best, 0]), float(places[best, 1])
        if (n_touch[best] < MIN_TOUCHING
                or n_touch[best] <= np.sum(np.abs(dist - nd) < TOUCH_TOL_PX)
                or not inside(px, py)):
            continue
        _, _, n_on, gap = _silhouette_circle(smooth, levels, np.array([py]), np.array([px]),
                                             radius_px, n_pass=0)
        if gap[0] > _SILHOUETTE_GAP_INSIDE or n_on[0] < MIN_RIM_RAYS:
            continue
        cost = symmetry_cost(smooth, np.array([y[j], py]), np.array([x[j], px]), r_px)
        if cost[1] < cost[0] - SYMMETRY_GAIN:
            x[j], y[j], moved[j] = px, py, True
    return x, y, moved


def rim_seen_centres(smooth: NDArray[np.float64], levels: SilhouetteLevels, radius_px: float,
                     r_px: float, x_px: NDArray[np.float64], y_px: NDArray[np.float64],
                     large_x_px: NDArray[np.float64], large_y_px: NDArray[np.float64],
                     large_r_px: float
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Small discs that see almost none of their rim moved to the circle beside them that sees
    much of it, clears every bead found and whose face is much more nearly point symmetric.

    A detection of a front disc merged with the patch of a disc behind can sit 4-7 px off with
    its circle's rim on the gap on 0-8 rays, while the circle fitted from a start beside it
    meets the gap on 13-20 (a disc whose neighbours do not all touch it, or one at the frame's
    edge). Parameters and returns as :func:`touching_centres`.

    Notes
    -----
    Each detection in turn, against the others where they are by then: where its circle (of
    ``radius_px``, refitted once) shows ``FEW_RIM_RAYS`` or fewer rays on the gap, circles are
    fitted from ``FAR_STARTS_PX`` about it (3 passes); of those ``MOVE_MIN_PX`` to
    ``MOVE_MAX_PX`` from it with no gap inside, cutting no bead found by more than
    ``CLEAR_PX`` beyond touching and showing ``MANY_RIM_RAYS`` rays or more, the one that shows
    most is taken where its symmetry cost is lower by ``FAR_SYMMETRY_GAIN`` or more.
    """
    x, y, lx, ly = _centres("rim_seen_centres", x_px, y_px, large_x_px, large_y_px)
    moved = np.zeros(x.size, bool)
    if x.size == 0 or not levels.face > levels.gap:
        return x, y, moved
    n = x.size
    nr = np.concatenate([np.full(n - 1, float(r_px)), np.full(lx.size, float(large_r_px))])
    nd = r_px + nr - touching_overlap_px(r_px, nr)
    _, _, n_own, _ = _silhouette_circle(smooth, levels, y, x, radius_px, n_pass=0)
    oy, ox = _starts_px(FAR_STARTS_PX)
    for j in np.flatnonzero(n_own <= FEW_RIM_RAYS):
        cy, cx, n_on, gap = _silhouette_circle(smooth, levels, y[j] + oy, x[j] + ox, radius_px,
                                               n_pass=3)
        keep = np.arange(n) != j
        nx, ny = np.concatenate([x[keep], lx]), np.concatenate([y[keep], ly])
        cut = np.max(nd[None, :] - np.hypot(nx[None, :] - cx[:, None], ny[None, :] - cy[:, None]),
                     axis=1) if nx.size else np.full(cx.size, -np.inf)
        move = np.hypot(cx - x[j], cy - y[j])
        ok = ((gap <= _SILHOUETTE_GAP_INSIDE) & (move >= MOVE_MIN_PX) & (move <= MOVE_MAX_PX)
              & (cut <= CLEAR_PX) & (n_on >= MANY_RIM_RAYS))
        if not ok.any():
            continue
        best = np.flatnonzero(ok)[np.argmax(n_on[ok])]
        cost = symmetry_cost(smooth, np.array([y[j], cy[best]]), np.array([x[j], cx[best]]), r_px)
        if cost[1] <= cost[0] - FAR_SYMMETRY_GAIN:
            x[j], y[j], moved[j] = cx[best], cy[best], True
    return x, y, moved
