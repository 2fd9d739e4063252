"""Small fringed discs moved out of the neighbours they overlap, where their rim agrees.

A small photoelastic disc of low fringe order (one or two bright lobes on a dim face) matches
the mean bead best with its lobes, not its outline, so its template peak can lie 4-7 px off
(render3d photoelastic, 3 frames: 5 of the 6 small detections more than 3.9 px off carried
two thirds of the squared centre error). The silhouette re-centring
(:mod:`~shearseg.imaging.detect.silhouette`) seeks the gap within 2 px of the current circle,
so from there it finds the neighbours' rims or the fringes and keeps the bead where it is.

What such a detection does show is its place among its neighbours: its circle cuts several
pixels into discs found about it, which beads of one layer behind a window do not do. Two
spheres of radii ``r1`` and ``r2`` touching the window and each other have projected centres
``2 sqrt(r1 r2)`` apart, so their outlines overlap by ``(sqrt(r1) - sqrt(r2))^2``
(:func:`touching_overlap_px`: 2.6 px for radii 15 and 30, none for one size), and touching
discs in a plane do not overlap at all. So (:func:`clear_of_neighbours`):

1. a small detection whose circle overlaps a bead found by more than ``trigger_px`` beyond
   that, and whose own rim is seen along fewer than ``max_seen`` rays (one whose rim is seen
   sits on a disc), is looked at, the deepest first;
2. it is pushed out of the beads it overlaps until it only touches them
   (:func:`pushed_clear`), and re-centred on its silhouette from there (the caller's
   ``refit``);
3. it moves there only if the new circle has no gap inside and more of its rim is seen
   (rays on the gap or on a valley against a touching neighbour, the caller's ``seen``):
   ``more_rays`` more than at its old place, or at least as many where the old place cut
   ``deep_px`` or more into a bead; and never further than ``max_move_px``.

The rim is the arbiter, not the overlap alone: an overlap also arises where a detection of a
disc *behind* lies under a front disc, and there the push would take the front disc off its
rim (its rim seen falls; render3d: 40 -> 0 rays and more). Nothing here reads the fringes.

Units: pixels; the centre of the top-left pixel is ``(0, 0)``, ``y`` along rows.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ...errors import InputError

__all__ = ["clear_of_neighbours", "excess_overlap_px", "pushed_clear", "touching_overlap_px"]

#: Push steps of :func:`pushed_clear`; each moves the disc by half the summed excess overlaps.
PUSH_STEPS = 50
#: Excess overlap below which :func:`pushed_clear` counts a neighbour as touched, px.
PUSH_TOL_PX = 0.05


def touching_overlap_px(r1_px: NDArray[np.float64] | float, r2_px: NDArray[np.float64] | float
                        ) -> NDArray[np.float64]:
    """How far the outlines of two spheres that touch each other and one flat window overlap
    in the window's plane, px: ``(sqrt(r1) - sqrt(r2))^2``.

    Their centres lie ``r1`` and ``r2`` behind the window and ``r1 + r2`` apart, so their
    projections lie ``sqrt((r1 + r2)^2 - (r1 - r2)^2) = 2 sqrt(r1 r2)`` apart.

    Parameters
    ----------
    r1_px, r2_px : float or ndarray
        The spheres' radii, px.

    Returns
    -------
    ndarray
        The overlap, px (0 for equal radii).

    Examples
    --------
    >>> float(touching_overlap_px(15.0, 30.0)).__round__(2), float(touching_overlap_px(15.0, 15.0))
    (2.57, 0.0)
    """
    r1, r2 = np.asarray(r1_px, np.float64), np.asarray(r2_px, np.float64)
    if not (np.all(np.isfinite(r1)) and np.all(np.isfinite(r2))
            and np.all(r1 > 0) and np.all(r2 > 0)):
        raise InputError("touching_overlap_px: radii must be finite and positive (px)")
    return (np.sqrt(r1) - np.sqrt(r2)) ** 2


def excess_overlap_px(x_px: float, y_px: float, r_px: float, nx_px: NDArray[np.float64],
                      ny_px: NDArray[np.float64], nr_px: NDArray[np.float64]
                      ) -> NDArray[np.float64]:
    """How far a circle of radius ``r_px`` at ``(x_px, y_px)`` cuts into each neighbour (centres
    ``nx_px, ny_px``, radii ``nr_px``) beyond touching (:func:`touching_overlap_px`), px;
    negative where it is clear of it."""
    dist = np.hypot(np.asarray(nx_px, np.float64) - x_px, np.asarray(ny_px, np.float64) - y_px)
    nr = np.asarray(nr_px, np.float64)
    return r_px + nr - touching_overlap_px(r_px, nr) - dist


def pushed_clear(x_px: float, y_px: float, r_px: float, nx_px: NDArray[np.float64],
                 ny_px: NDArray[np.float64], nr_px: NDArray[np.float64]
                 ) -> tuple[float, float]:
    """The centre ``(x, y)`` (px) to which a circle of radius ``r_px`` at ``(x_px, y_px)`` is
    pushed out of the neighbours it cuts into, until it only touches them.

    Each step moves it along the sum of the excess overlaps (:func:`excess_overlap_px`) times
    the unit vectors from those neighbours, halved (so that two neighbours pushing the same
    way do not throw it twice as far); ``PUSH_STEPS`` steps at most, done where every excess
    is below ``PUSH_TOL_PX``.

    Parameters
    ----------
    x_px, y_px : float
        The circle's centre, px.
    r_px : float
        Its radius, px.
    nx_px, ny_px, nr_px : ndarray (m,)
        The neighbours' centres and radii, px (held fixed).

    Returns
    -------
    x_px, y_px : float
        The pushed centre, px.

    Examples
    --------
    >>> x, y = pushed_clear(10.0, 0.0, 15.0, np.array([0.0]), np.array([0.0]), np.array([15.0]))
    >>> print(f"{x:.1f} {y:.1f}")  # touching: 30 px apart, to PUSH_TOL_PX
    30.0 0.0
    """
    nx, ny = np.asarray(nx_px, np.float64), np.asarray(ny_px, np.float64)
    nr = np.asarray(nr_px, np.float64)
    if not (nx.shape == ny.shape == nr.shape and nx.ndim == 1):
        raise InputError("pushed_clear: neighbours' x, y and r must be 1-D of one length")
    p = np.array([x_px, y_px], np.float64)
    for _ in range(PUSH_STEPS):
        ex = excess_overlap_px(p[0], p[1], r_px, nx, ny, nr)
        on = ex > PUSH_TOL_PX
        if not on.any():
            break
        d = np.stack([p[0] - nx[on], p[1] - ny[on]], axis=1)
        dist = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
        p = p + 0.5 * ((ex[on] / dist)[:, None] * d).sum(axis=0)
    return float(p[0]), float(p[1])


def clear_of_neighbours(
    x_px: NDArray[np.float64], y_px: NDArray[np.float64], r_px: float,
    nx_px: NDArray[np.float64], ny_px: NDArray[np.float64], nr_px: NDArray[np.float64],
    refit: Callable[[float, float], tuple[float, float]],
    seen: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.int64]],
    clear_inside: Callable[[float, float], bool],
    trigger_px: float = 2.0, max_seen: int = 20, more_rays: int = 4, deep_px: float = 6.0,
    max_move_px: float = 8.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Discs of radius ``r_px`` at ``(x_px, y_px)`` moved out of the neighbours they cut into,
    where their rim is seen better there (module docstring).

    Parameters
    ----------
    x_px, y_px : ndarray (n,)
        The discs' centres, px.
    r_px : float
        Their radius, px.
    nx_px, ny_px, nr_px : ndarray (m,)
        Other beads found (centres and radii, px), held fixed; each disc also meets the others
        of ``x_px, y_px`` where they are when its turn comes.
    refit : callable ``(x, y) -> (x, y)``
        Re-centres a disc on its silhouette from a start, px.
    seen : callable ``(y, x) -> rays``
        How many rays of each circle's rim are seen, for arrays of centres (px).
    clear_inside : callable ``(x, y) -> bool``
        Whether a circle there has no gap inside (a disc's face never falls to the gap).
    trigger_px : float
        Excess overlap beyond which a disc is looked at, px.
    max_seen : int
        A disc whose rim is seen by this many rays at its place is not looked at: it sits on
        a disc, and what it overlaps is another's error or a disc behind or in front of it.
    more_rays : int
        Rays of the rim a move must show more than the old place.
    deep_px : float
        Excess overlap from which a move that shows as many rays suffices, px.
    max_move_px : float
        Farthest move, px.

    Returns
    -------
    x_px, y_px : ndarray (n,)
        The centres, px.
    moved : ndarray of bool (n,)
        Which discs moved.
    """
    x, y = np.array(x_px, np.float64), np.array(y_px, np.float64)
    nx, ny = np.asarray(nx_px, np.float64), np.asarray(ny_px, np.float64)
    nr = np.asarray(nr_px, np.float64)
    if x.shape != y.shape or x.ndim != 1 or not (nx.shape == ny.shape == nr.shape):
        raise InputError("clear_of_neighbours: centres and radii must be 1-D of one length each")
    moved = np.zeros(x.size, bool)
    if x.size == 0:
        return x, y, moved
    n = x.size

    def neighbours(i: int) -> tuple[NDArray, NDArray, NDArray]:
        keep = np.arange(n) != i
        return (np.concatenate([x[keep], nx]), np.concatenate([y[keep], ny]),
                np.concatenate([np.full(n - 1, r_px), nr]))

    # (each disc's deepest cut at the start, all pairs at once: the same sums as
    # excess_overlap_px's)
    ax, ay = np.concatenate([x, nx]), np.concatenate([y, ny])
    ar = np.concatenate([np.full(n, r_px), nr])
    cut = (r_px + ar - touching_overlap_px(r_px, ar)
           - np.hypot(ax[None, :] - x[:, None], ay[None, :] - y[:, None]))
    cut[np.arange(n), np.arange(n)] = -np.inf
    worst = cut.max(axis=1)
    look = np.argsort(-worst, kind="stable")
    look = look[worst[look] > trigger_px]
    # (a disc's rim where it is, read at once for all: none moves before its turn)
    seen_at = np.zeros(n, np.int64)
    seen_at[look] = seen(y[look], x[look])
    for i in look:
        if seen_at[i] >= max_seen:
            continue
        ax, ay, ar = neighbours(i)
        near = np.hypot(ax - x[i], ay - y[i]) < r_px + ar + 2.0
        ax, ay, ar = ax[near], ay[near], ar[near]
        ex = excess_overlap_px(x[i], y[i], r_px, ax, ay, ar).max(initial=-np.inf)
        if ex <= trigger_px:
            continue
        old = int(seen_at[i])
        px, py = refit(*pushed_clear(x[i], y[i], r_px, ax, ay, ar))
        if np.hypot(px - x[i], py - y[i]) > max_move_px or not clear_inside(px, py):
            continue
        new = int(seen(np.array([py]), np.array([px]))[0])
        if new >= old + more_rays or (new >= old and ex >= deep_px):
            x[i], y[i], moved[i] = px, py, True
    return x, y, moved
