"""Small fringed discs re-centred from a little further off, where their rim agrees.

The silhouette re-centring (:mod:`~shearseg.imaging.detect.silhouette`) seeks each ray's gap
edge within 2 px of the current circle, so a small disc whose detection lies 1-3 px off its
outline (a neighbour's valley or a fringe near its rim held it there) finds, on the side it
is off towards, only what lies within that band: the rays that would show the gap lie just
beyond it. A wider band alone moves the well-placed discs as well (render3d photoelastic, 3
frames: with 3 px about 26 beads change by more than 0.3 px, 11 better and 15 worse; with 6
px 74, 62 of them worse, some onto a disc behind), so the wider fit is only a proposal
(:func:`recentred_wide`):

1. each small disc is fitted on the gap alone within ``BAND_PX`` (3 px) of its circle, then
   on the gap and the valleys within the usual 2 px from there (the caller's ``refit``);
2. it moves there only if the move is at most ``max_move_px`` (3 px), the new circle has no
   gap inside (a disc's face never falls to the gap), its rim is seen along ``more_rays``
   (4) more rays than at its old place (rays on the gap or on a valley against a touching
   neighbour, the caller's ``seen``), and it ends no further from *touching* the beads found
   about it than it was: the deepest cut into them beyond touching (:func:`deepest_cut_px`;
   negative where it is clear of them) is no larger in size than before, or at most
   ``touch_px`` (0.3 px). The beads of a packing's front layer touch their neighbours and
   do not overlap them (:func:`~shearseg.imaging.detect.rim.touching_overlap_px`), so a move
   that takes a disc out of a neighbour it cut into, or onto one it was clear of, is towards
   its place, while one that cuts deeper, or leaves a neighbour it touched, has found
   something else's edge: the neighbour's gap beyond a valley, or the crescent of a disc
   hidden behind it (render3d lists no disc seen less than a quarter, yet draws it).
   Render3d photoelastic small RMS at 3 frames / packings 10-12 ... 50-52 without this test
   (more rays and no deeper cut only): 0.420 / 0.654, 0.518, 0.520, 0.522, 0.502 px; with it
   0.402 / 0.630, 0.507, 0.511, 0.505, 0.493 px (before the rule: 0.451 / 0.659, 0.526,
   0.530, 0.519, 0.508).

The rim decides, as in :mod:`~shearseg.imaging.detect.rim`: a disc that is where its
outline is shows more of it there than anywhere 1-3 px away, and a move that shows more
rim but cuts into a neighbour has found the neighbour's edge. Nothing here reads the fringes.

Units: pixels; the centre of the top-left pixel is ``(0, 0)``, ``y`` along rows.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ...errors import InputError
from .rim import touching_overlap_px

__all__ = ["deepest_cut_px", "recentred_wide"]

#: Half-width of the band in which the wider fit seeks the gap, px (the usual fit's 2 px plus
#: one). Render3d photoelastic small RMS at 3 frames, measured with the first form of the
#: tests (2 more rays, no deeper cut): 2 px 0.45 (no change), 3 px 0.42, 4 px 0.42 with more
#: beads moved onto their neighbours' edges (packing 10-12: 3 px 0.666, 1 disc lost).
BAND_PX = 3.0
#: Farthest move, px.
MAX_MOVE_PX = 3.0
#: Moves shorter than this are not looked at, px (they change no centre's error by much, and
#: the rim of every disc would be read twice; the shortest move taken on render3d's
#: photoelastic sets was 0.17 px).
MIN_MOVE_PX = 0.1
#: Rays of the rim (of 72) a move must show more than the old place (3 frames / packings with
#: 2: 0.399 / 0.624, 0.504, 0.513, 0.502, 0.492 px, 22 moves at 3 frames against 9; the count
#: itself varies by 1-2 rays between nearby circles of one disc).
MORE_RAYS = 4
#: A move may leave a disc this far from touching the beads found, px, however close it was.
TOUCH_PX = 0.3


def deepest_cut_px(x_px: NDArray[np.float64], y_px: NDArray[np.float64], r_px: float,
                   nx_px: NDArray[np.float64], ny_px: NDArray[np.float64],
                   nr_px: NDArray[np.float64], skip: NDArray[np.int64] | None = None
                   ) -> NDArray[np.float64]:
    """How far each circle (radius ``r_px`` at ``(x_px, y_px)``) cuts into the beads
    ``(nx_px, ny_px, nr_px)`` beyond touching (:func:`~.rim.excess_overlap_px`), the deepest
    of them, px (``-inf`` with none).

    Parameters
    ----------
    x_px, y_px : ndarray (n,)
        The circles' centres, px.
    r_px : float
        Their radius, px.
    nx_px, ny_px, nr_px : ndarray (m,)
        The beads' centres and radii, px.
    skip : ndarray of int (n,), optional
        For each circle, the index of a bead it is not measured against (itself), or -1.

    Returns
    -------
    ndarray (n,)
        The deepest cut, px (negative: clear of every bead).

    Examples
    --------
    >>> cut = deepest_cut_px(np.array([0.0, 40.0]), np.array([0.0, 0.0]), 15.0,
    ...                      np.array([28.0]), np.array([0.0]), np.array([15.0]))
    >>> print(np.round(cut, 1))
    [ 2. 18.]
    """
    x, y = np.asarray(x_px, np.float64), np.asarray(y_px, np.float64)
    nx, ny = np.asarray(nx_px, np.float64), np.asarray(ny_px, np.float64)
    nr = np.asarray(nr_px, np.float64)
    if x.shape != y.shape or x.ndim != 1 or not (nx.shape == ny.shape == nr.shape):
        raise InputError("deepest_cut_px: centres and radii must be 1-D of one length each")
    if nx.size == 0:
        return np.full(x.size, -np.inf)
    cut = (r_px + nr[None, :] - touching_overlap_px(r_px, nr)[None, :]
           - np.hypot(nx[None, :] - x[:, None], ny[None, :] - y[:, None]))
    if skip is not None:
        rows = np.flatnonzero(np.asarray(skip) >= 0)
        cut[rows, np.asarray(skip)[rows]] = -np.inf
    return cut.max(axis=1)


def recentred_wide(
    x_px: NDArray[np.float64], y_px: NDArray[np.float64], r_px: float,
    nx_px: NDArray[np.float64], ny_px: NDArray[np.float64], nr_px: NDArray[np.float64],
    refit: Callable[[NDArray[np.float64], NDArray[np.float64]],
                    tuple[NDArray[np.float64], NDArray[np.float64]]],
    seen: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.int64]],
    gap_inside: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.bool_]],
    max_move_px: float = MAX_MOVE_PX, more_rays: int = MORE_RAYS, touch_px: float = TOUCH_PX,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Discs of radius ``r_px`` at ``(x_px, y_px)`` moved to where the wider fit puts them,
    where their rim is seen better there and they end no further from touching the beads
    found (module docstring).

    Parameters
    ----------
    x_px, y_px : ndarray (n,)
        The discs' centres, px.
    r_px : float
        Their radius, px.
    nx_px, ny_px, nr_px : ndarray (m,)
        The beads found (centres and radii, px), the discs themselves first: bead ``i < n``
        is disc ``i`` (not measured against itself); all held where they are.
    refit : callable ``(y, x) -> (y, x)``
        The wider fit from arrays of centres, px.
    seen : callable ``(y, x) -> rays``
        How many rays of each circle's rim are seen, for arrays of centres (px).
    gap_inside : callable ``(y, x) -> bool``
        Whether each circle has gap inside.
    max_move_px : float
        Farthest move, px.
    more_rays : int
        Rays of the rim a move must show more than the old place.
    touch_px : float
        How far from touching the beads found (cutting into them or clear of them) a move may
        leave a disc however close it was, px.

    Returns
    -------
    x_px, y_px : ndarray (n,)
        The centres, px.
    moved : ndarray of bool (n,)
        Which discs moved.

    Examples
    --------
    A disc cutting 2 px into its neighbour moves 2 px out of it, where its rim is seen better;
    the neighbour's refit, which would cut into the first, is refused:

    >>> x, y, moved = recentred_wide(
    ...     np.array([22.0, 50.0]), np.array([0.0, 0.0]), 15.0, np.array([22.0, 50.0]),
    ...     np.array([0.0, 0.0]), np.array([15.0, 15.0]),
    ...     refit=lambda y, x: (y, x - 2.0),
    ...     seen=lambda y, x: np.where(x == 20.0, 30, 20),
    ...     gap_inside=lambda y, x: np.zeros(x.size, bool))
    >>> print(x, moved)
    [20. 50.] [ True False]
    """
    x, y = np.array(x_px, np.float64), np.array(y_px, np.float64)
    nx, ny = np.asarray(nx_px, np.float64), np.asarray(ny_px, np.float64)
    nr = np.asarray(nr_px, np.float64)
    if x.shape != y.shape or x.ndim != 1 or not (nx.shape == ny.shape == nr.shape):
        raise InputError("recentred_wide: centres and radii must be 1-D of one length each")
    if nx.size < x.size:
        raise InputError(f"recentred_wide: the {x.size} discs must be the first of the beads "
                         f"found, got {nx.size} beads")
    if not (max_move_px > 0 and touch_px >= 0):
        raise InputError(f"recentred_wide: max_move_px = {max_move_px!r} must be > 0 (px) and "
                         f"touch_px = {touch_px!r} >= 0 (px)")
    moved = np.zeros(x.size, bool)
    if x.size == 0:
        return x, y, moved
    yn, xn = refit(y, x)
    yn, xn = np.asarray(yn, np.float64), np.asarray(xn, np.float64)
    move = np.hypot(xn - x, yn - y)
    near = (move <= max_move_px) & (move >= MIN_MOVE_PX)
    idx = np.flatnonzero(near)
    if idx.size == 0:
        return x, y, moved
    old_seen = np.asarray(seen(y[idx], x[idx]))
    new_seen = np.asarray(seen(yn[idx], xn[idx]))
    old_cut = deepest_cut_px(x[idx], y[idx], r_px, nx, ny, nr, skip=idx)
    new_cut = deepest_cut_px(xn[idx], yn[idx], r_px, nx, ny, nr, skip=idx)
    ok = ((new_seen >= old_seen + more_rays)
          & (np.abs(new_cut) <= np.maximum(np.abs(old_cut), touch_px))
          & ~np.asarray(gap_inside(yn[idx], xn[idx]), bool))
    take = idx[ok]
    x[take], y[take], moved[take] = xn[take], yn[take], True
    return x, y, moved

