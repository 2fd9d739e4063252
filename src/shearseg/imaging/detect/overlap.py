"""Which of two overlapping discs is in front, read where their circles cross.

A small detection on the fringed path (:class:`~shearseg.imaging.detect.fringed.FringedPath`)
can sit on a disc behind a front disc that overlaps it by more than a front layer allows: the
silhouette of the pair is one blob, and the two circles that explain it show as many rays on
the gap (their union's outline is symmetric). The lens they share belongs to the front disc, and
two cues read it there:

- the rim's shading (:func:`rim_shade`): a disc's face darkens towards its own rim (the
  darkening that makes its silhouette against the gap), so the front disc's arc inside the
  other's circle is dark, while the arc of the one behind lies inside the front face;
- the arc's edge (:func:`~shearseg.imaging.detect.circles._arc_edge`): the front disc's outline
  runs on across the lens as the edge between the two faces, while the fringes of the front
  face cross the other arc at any angle.

At the true centres of render3d's photoelastic front / behind pairs (3 frames and packings 10-12,
20-22) the shading picks the front disc 97 % of the time 6-8 px apart (where the edge is at
chance), 87-91 % 8-20 px apart, the edge 84-99 % 8-20 px apart; on the circles fitted to the
silhouette both are noisier, so a detection moves where the shading says so and the edge does
not clearly say the opposite (:func:`front_moves`). What this cannot move: the front discs
missed because the lens is brighter along their own arc (a bright fringe at their rim) and
flat across the edge, and front discs never fitted as discs (fewer than 14 rays on the gap).

Units: pixels; the centre of the top-left pixel is ``(0, 0)``, ``y`` along rows.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from .circles import _arc_edge

if TYPE_CHECKING:
    from .silhouette import SilhouetteLevels

#: Circles are fitted from starts this far from each small detection, px, in 8 directions,
#: ``_FRONT_PASSES`` passes, and kept where they moved at most ``_FRONT_MAX_MOVE_PX`` (further,
#: they are another disc's). Starts in the gap (below the gap's reach: no lens there) and those
#: from which no circle so near could clear the other beads are not fitted. Photoelastic,
#: 3 frames and packings 10-12 ... 40-42 (15 frames): 8 detections moved from a disc behind to
#: the front disc, none the other way, as from (7, 12, 18) px at 6 passes (3 times the cost).
_FRONT_STARTS_PX = (12.0,)
_FRONT_PASSES = 3
_FRONT_MAX_MOVE_PX = 6.0
#: A disc circle at least this far from the detection, px, is another disc than its own (below
#: it, the fitted circles are the detection's own disc 3-5 px off: 4 of 4 moves measured there
#: left a front disc).
_FRONT_MIN_APART_PX = 8.0
#: The circle's arc inside the detection's circle must be darker than the detection's arc inside
#: the circle's by this fraction of the faces' contrast (``face - gap``); true front / behind
#: pairs 8-20 px apart: median 0.32-0.35, 5th percentile -0.40...-0.08.
_FRONT_SHADE = 0.1
#: ... and the detection's arc inside the circle must not be more of an edge than the
#: circle's arc inside it (:func:`~shearseg.imaging.detect.circles._arc_edge`) by more than
#: this fraction of the contrast (the 15 frames: from 0 to -0.05, 8 moves to the front disc
#: against 6; from -0.08 on, the first move onto a disc behind).
_FRONT_EDGE = -0.05
#: The arcs are read this far inside the rim, px, at least ``_ARC_INSIDE_PX`` inside the other
#: circle, every ``2 pi / _ARC_SAMPLES``.
_SHADE_OFFSET_PX = -1.0
_ARC_INSIDE_PX = 3.0
_ARC_SAMPLES = 180
#: Fewer samples than this on an arc: too short to read.
_ARC_LEAST = 6
#: Starts for the discs no candidate pointed to (:func:`hole_starts`): a grid of this pitch,
#: px, over the faces that no small disc within ``_FRONT_MAX_MOVE_PX`` of a start could clear.
_HOLE_PITCH_PX = 4.0
#: ... and circles whose centre lies at least this many small diameters inside the frame: a
#: large disc cut by the frame (its centre outside, so not detected) shows a face with rim
#: against the gap that a small circle inside it fits (photoelastic, 15 frames: the 3 circles
#: added that were no bead lay 17-27 px from the frame's edge, front discs 39 px and more but
#: one at 17 px).
_HOLE_BORDER = 1.0

__all__ = ["front_moves", "front_starts", "hole_starts", "rim_shade"]


def rim_shade(smooth: NDArray[np.float64], y_px: float, x_px: float, other_y_px: float,
              other_x_px: float, radius_px: float) -> float:
    """Mean brightness of the arc of the circle of radius ``radius_px`` (px) about ``(y_px,
    x_px)`` that lies inside the circle of the same radius about ``(other_y_px, other_x_px)``.

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The smoothed frame (:func:`~shearseg.imaging.detect.circles._smoothed`).
    y_px, x_px : float
        The circle's centre, px.
    other_y_px, other_x_px : float
        The other circle's centre, px.
    radius_px : float
        Both circles' radius, px.

    Returns
    -------
    float
        The mean of ``smooth`` (bilinear) ``_SHADE_OFFSET_PX`` inside the rim, over the arc's
        samples at least ``_ARC_INSIDE_PX`` inside the other circle; NaN where fewer than
        ``_ARC_LEAST`` are.

    Examples
    --------
    A disc at ``(20, 20)`` whose face darkens towards its rim, in front of one at ``(20, 30)``
    (bright face): its arc inside the other is darker than the other's arc inside it.

    >>> yy, xx = np.mgrid[0:40, 0:50].astype(float)
    >>> ra, rb = np.hypot(yy - 20, xx - 20), np.hypot(yy - 20, xx - 30)
    >>> img = np.where(rb <= 10, 1.0 - 0.05 * np.clip(rb - 5, 0, None), 0.0)
    >>> img = np.where(ra <= 10, 1.0 - 0.05 * np.clip(ra - 5, 0, None), img)
    >>> a, b = rim_shade(img, 20, 20, 20, 30, 10.0), rim_shade(img, 20, 30, 20, 20, 10.0)
    >>> round(a, 2), round(b, 2)
    (0.8, 0.99)
    """
    th = 2.0 * np.pi * np.arange(_ARC_SAMPLES) / _ARC_SAMPLES
    uy, ux = np.sin(th), np.cos(th)
    py, px = y_px + radius_px * uy, x_px + radius_px * ux
    ok = np.hypot(py - other_y_px, px - other_x_px) < radius_px - _ARC_INSIDE_PX
    if np.count_nonzero(ok) < _ARC_LEAST:
        return float("nan")
    yy = py[ok] + _SHADE_OFFSET_PX * uy[ok]
    xx = px[ok] + _SHADE_OFFSET_PX * ux[ok]
    return float(ndimage.map_coordinates(smooth, [yy, xx], order=1, mode="nearest").mean())


def front_starts(smooth: NDArray[np.float64], reach: float, x_px: NDArray[np.float64],
                 y_px: NDArray[np.float64], offsets_y_px: NDArray[np.float64],
                 offsets_x_px: NDArray[np.float64], same_px: float,
                 large_x_px: NDArray[np.float64], large_y_px: NDArray[np.float64],
                 small_in_large_px: float
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Starts about each small detection for the circles of :func:`front_moves`.

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The smoothed frame.
    reach : float
        Grey level below which a pixel is the gap (``SilhouetteLevels.reach``).
    x_px, y_px : ndarray (n,)
        The small detections, px.
    offsets_y_px, offsets_x_px : ndarray (m,)
        The starts' offsets from each, px.
    same_px, small_in_large_px : float
        Front-layer limits, small to small and small to large, px.
    large_x_px, large_y_px : ndarray (k,)
        The large detections, px.

    Returns
    -------
    y_px, x_px : ndarray (n, m)
        The starts, px.
    free : ndarray of bool (n, m)
        Those on a face (the nearest pixel at least ``reach``) whose circle, within
        ``_FRONT_MAX_MOVE_PX`` of them, may clear every other small detection by ``same_px``
        and every large one by ``small_in_large_px``.
    """
    from ._kernels import neighbours_within

    sy = np.asarray(y_px, np.float64)[:, None] + np.asarray(offsets_y_px)[None, :]
    sx = np.asarray(x_px, np.float64)[:, None] + np.asarray(offsets_x_px)[None, :]
    own = np.repeat(np.arange(sy.shape[0]), sy.shape[1])
    d, i = neighbours_within(sx.ravel(), sy.ravel(), np.asarray(x_px, np.float64),
                             np.asarray(y_px, np.float64), 2, same_px - _FRONT_MAX_MOVE_PX)
    free = ~np.any(np.isfinite(d) & (i != own[:, None]), axis=1)
    if np.size(large_x_px):
        dl = neighbours_within(sx.ravel(), sy.ravel(), np.asarray(large_x_px, np.float64),
                               np.asarray(large_y_px, np.float64), 1,
                               small_in_large_px - _FRONT_MAX_MOVE_PX)[0][:, 0]
        free &= ~np.isfinite(dl)
    h_px, w_px = smooth.shape
    iy = np.clip(np.round(sy.ravel()).astype(np.int64), 0, h_px - 1)
    ix = np.clip(np.round(sx.ravel()).astype(np.int64), 0, w_px - 1)
    free &= smooth[iy, ix] >= reach
    return sy, sx, free.reshape(sy.shape)


def front_moves(smooth: NDArray[np.float64], levels: SilhouetteLevels, radius_px: float,
                x_px: NDArray[np.float64], y_px: NDArray[np.float64],
                circles_x_px: NDArray[np.float64], circles_y_px: NDArray[np.float64],
                is_disc: NDArray[np.bool_], same_px: float,
                large_x_px: NDArray[np.float64], large_y_px: NDArray[np.float64],
                small_in_large_px: float) -> list[tuple[int, float, float]]:
    """The small detections that sit on a disc behind another: ``(index, x, y)`` (px) of each
    to move to the disc in front of it.

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The smoothed frame.
    levels : SilhouetteLevels
        The frame's gap and faces (their contrast scales the cues).
    radius_px : float
        The small discs' silhouette radius, px.
    x_px, y_px : ndarray (n,)
        The small detections, px.
    circles_x_px, circles_y_px : ndarray (n, m)
        Circles fitted on the silhouette from ``m`` starts about each detection, px.
    is_disc : ndarray of bool (n, m)
        Which of them are discs (rays on the gap, no gap inside).
    same_px : float
        Two front discs lie at least this far apart, px.
    large_x_px, large_y_px : ndarray (k,)
        The large detections, px.
    small_in_large_px : float
        A small disc lies at least this far from a large one in a front layer, px.

    Returns
    -------
    list of (int, float, float)
        For each detection that moves (at most one move each): its index, the new ``x`` and
        ``y``, px.

    Notes
    -----
    A disc circle between ``_FRONT_MIN_APART_PX`` and ``same_px`` from a detection, clear of
    every other detection by the same limits (and of those moved before it), is in front of the
    detection's disc where its arc inside the detection's circle is darker
    (:func:`rim_shade`, by ``_FRONT_SHADE`` of ``face - gap``) and where the detection's arc
    inside it is not more of an edge than its own arc (``_FRONT_EDGE``); of several, the
    darkest.
    """
    contrast = float(levels.face - levels.gap)
    if contrast <= 0 or x_px.size == 0:
        return []
    xs, ys = np.array(x_px, np.float64), np.array(y_px, np.float64)
    moves: list[tuple[int, float, float]] = []
    for j in range(xs.size):
        best, best_shade = -1, _FRONT_SHADE
        d = np.hypot(circles_x_px[j] - xs[j], circles_y_px[j] - ys[j])
        for k in np.flatnonzero(is_disc[j] & (d >= _FRONT_MIN_APART_PX) & (d < same_px)):
            cx, cy = circles_x_px[j, k], circles_y_px[j, k]
            others = np.hypot(xs - cx, ys - cy)
            others[j] = np.inf
            if others.min() < same_px or (
                    large_x_px.size
                    and np.hypot(large_x_px - cx, large_y_px - cy).min() < small_in_large_px):
                continue
            shade = (rim_shade(smooth, ys[j], xs[j], cy, cx, radius_px)
                     - rim_shade(smooth, cy, cx, ys[j], xs[j], radius_px)) / contrast
            if not shade > best_shade:
                continue
            edge = (_arc_edge(smooth, cy, cx, ys[j], xs[j], radius_px)
                    - _arc_edge(smooth, ys[j], xs[j], cy, cx, radius_px)) / contrast
            if edge >= _FRONT_EDGE:
                best, best_shade = int(k), shade
        if best >= 0:
            xs[j], ys[j] = circles_x_px[j, best], circles_y_px[j, best]
            moves.append((j, float(xs[j]), float(ys[j])))
    return moves


def hole_starts(smooth: NDArray[np.float64], reach: float, radius_px: float, d_small_px: float,
                x_px: NDArray[np.float64], y_px: NDArray[np.float64], same_px: float,
                large_x_px: NDArray[np.float64], large_y_px: NDArray[np.float64],
                small_in_large_px: float, border_px: float | None = None
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Starts ``(y, x)`` (px) for small discs that no candidate points to: the points of a grid
    of pitch ``_HOLE_PITCH_PX`` on a face (the nearest pixel at least ``reach``), at least
    ``_HOLE_BORDER`` of ``d_small_px`` (and ``radius_px``; given, ``border_px``) inside the
    frame, from which a circle
    within ``_FRONT_MAX_MOVE_PX`` may clear every small detection ``(x_px, y_px)`` by ``same_px``
    and every large one by ``small_in_large_px`` (px).

    Examples
    --------
    A face of 60 x 60 px, a small detection at ``(50, 95)`` beside it:

    >>> img = np.zeros((100, 140)); img[20:80, 30:90] = 1.0
    >>> y, x = hole_starts(img, 0.5, 15.0, 30.0, np.array([95.0]), np.array([50.0]), 25.5,
    ...                    np.zeros(0), np.zeros(0), 30.0)
    >>> float(x.min()), float(x.max()), float(y.min()), float(y.max())
    (30.0, 86.0, 30.0, 66.0)
    >>> bool(np.all(np.hypot(x - 95.0, y - 50.0) >= 25.5 - 6.0))
    True
    """
    from ._kernels import neighbours_within

    h_px, w_px = smooth.shape
    m = max(float(radius_px), _HOLE_BORDER * float(d_small_px)) if border_px is None else float(
        border_px)
    gy, gx = np.mgrid[m:h_px - 1 - m + 1e-9:_HOLE_PITCH_PX, m:w_px - 1 - m + 1e-9:_HOLE_PITCH_PX]
    gy, gx = gy.ravel(), gx.ravel()
    free = smooth[np.round(gy).astype(np.int64), np.round(gx).astype(np.int64)] >= reach
    gy, gx = gy[free], gx[free]
    if np.size(x_px):
        d = neighbours_within(gx, gy, np.asarray(x_px, np.float64), np.asarray(y_px, np.float64),
                              1, same_px - _FRONT_MAX_MOVE_PX)[0][:, 0]
        gy, gx = gy[~np.isfinite(d)], gx[~np.isfinite(d)]
    if np.size(large_x_px):
        d = neighbours_within(gx, gy, np.asarray(large_x_px, np.float64),
                              np.asarray(large_y_px, np.float64), 1,
                              small_in_large_px - _FRONT_MAX_MOVE_PX)[0][:, 0]
        gy, gx = gy[~np.isfinite(d)], gx[~np.isfinite(d)]
    return gy, gx
