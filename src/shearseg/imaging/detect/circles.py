"""Circles on the silhouette: the geometry the fringed path's rules share.

Pure functions of the frame smoothed once (:func:`_smoothed`) and its
:class:`~shearseg.imaging.detect.silhouette.SilhouetteLevels`, for the rules of
:class:`~shearseg.imaging.detect.fringed.FringedPath`: a circle of a given radius fitted to the
rays that find the gap (:func:`_silhouette_circle`, :func:`_disc_circles`), how much of a
circle's rim is seen (:func:`_rim_seen`), the frame's silhouette radius, the votes of the rim
for a centre (:func:`_gap_rim_centres`, compiled as :func:`_rim_votes` and :func:`_vote_peaks`,
each with its readable reference), which of two overlapping discs is in front
(:func:`_in_front`, :func:`_arc_edge`), the lens two discs share, and the starts of the fits.
docs/detection.md, "Method", gives each rule's measurements.

Units: pixels; the centre of the top-left pixel is ``(0, 0)``, ``y`` along rows.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from .silhouette import (
    SMOOTH_SIGMA_PX,
    SilhouetteLevels,
    _masked_median,
    fit_shifts,
    silhouette_centres,
    silhouette_edges,
    valley_edges,
)
from .silhouette import gap_inside as _gap_inside

#: A large disc is where a circle of the large silhouette radius, fitted to the rays that find
#: the gap (:func:`_silhouette_circle`), has at least this many of its 72 rays (a fifth of
#: the circle) within ``_SILHOUETTE_TOL_PX`` of it and no gap inside it
#: (:meth:`Detector._large_on_silhouette`): the two lobes of a fringed disc are no pair of
#: beads. Photoelastic, 3 / 6 frames: the large beads, fitted from their true centres, 14-58 /
#: 11-58 rays (median 32), never a gap inside; the circles about one small detection, or two
#: 8-48 px apart, that are no large bead: at most 12 / 16 rays, and those with no gap inside
#: at most 12 / 12. Large recall at 2 / 3 / 6 frames 1.000 / 1.000 / 0.994 with 14, 1.000 /
#: 1.000 / 0.991 with 16, 1.000 / 0.994 / 0.991 with 18 (0.990 / 0.975 / 0.967 without).
_SILHOUETTE_RAYS = 14
#: ... a ray's edge within this of the fitted circle, px (the edges' scatter on a clean disc:
#: 0.15 px), and the face inside ``radius - _SILHOUETTE_INSET_PX`` (the blurred rim) has no
#: sample below the gap's reach but this fraction (noise).
_SILHOUETTE_TOL_PX = 0.5
_SILHOUETTE_INSET_PX = 1.5
_SILHOUETTE_GAP_INSIDE = 0.002
#: A small detection whose circle has gap inside (:meth:`Detector._small_on_silhouette`) is
#: fitted again from starts this far from it, px (a front disc merged with the disc behind
#: it lies 2-8 px from the detection).
_SHIFT_STARTS_PX = (3.0, 6.0)
#: ... in this many edge-and-fit passes (each moves the centre by at most what the rays on
#: one side say; 3 leave a start 4 px off a disc 0.5 px short of its centre).
_SHIFT_PASSES = 6
#: Fraction of a small circle's length whose rim pixels must vote for a centre
#: (:func:`_gap_rim_centres`) for it to be a candidate of :meth:`Detector._add_on_silhouette`.
_RIM_VOTES = 0.15

#: A disc circle that overlaps a bead found (:meth:`FringedPath._add_overlapping`) is a bead
#: behind only where it is in front of the bead it overlaps most: its arc inside that bead's
#: circle is more of an edge (:func:`_arc_edge`) than that bead's arc inside its own, by at
#: least this fraction of the faces' contrast (``face - gap``). Photoelastic, the circles
#: that reach this test: 3 frames, front discs 0.071-0.106 (one -0.074), discs behind a bead
#: found at most 0.046 (13 of 98 above 0); packings 10-12, front discs 0.057-0.205, discs
#: behind 2 above 0.05 (0.079, 0.080). A circle's edge is read at the best of these radial
#: offsets, px.
_ARC_MARGIN = 0.05
_ARC_OFFSETS_PX = (-1.0, -0.5, 0.0, 0.5, 1.0)
#: The band about the current circle, px, in which :func:`_gap_first_centres` (and
#: :func:`~shearseg.imaging.detect.silhouette.silhouette_centres`, its default) looks for
#: each ray's edge on the gap or a valley.
_VALLEY_BAND_PX = 2.0

__all__: list[str] = []


def _starts_px(distances_px: tuple[float, ...]) -> tuple[NDArray[np.float64],
                                                        NDArray[np.float64]]:
    """Offsets ``(dy, dx)`` (px) of the fits' starts: each distance in 8 directions, 45 deg
    apart, distance by distance."""
    th = np.arange(8) * np.pi / 4
    return (np.concatenate([a * np.sin(th) for a in distances_px]),
            np.concatenate([a * np.cos(th) for a in distances_px]))


def _moved_aside(smooth: NDArray[np.float64], levels: SilhouetteLevels, radius_px: float,
                 x_px: NDArray[np.float64], y_px: NDArray[np.float64], k: int,
                 cand_x_px: float, cand_y_px: float, same_px: float,
                 large: tuple[NDArray, NDArray, NDArray], small_in_large_px: float,
                 ) -> tuple[float, float] | None:
    """Where the small bead ``k`` of ``(x_px, y_px)`` (px) goes to make room for a disc found
    on the silhouette at ``(cand_x_px, cand_y_px)`` that only it blocks
    (:meth:`FringedPath._add_on_silhouette`), or ``None`` where it stays.

    A front disc merged with a disc behind it makes one blob, and a bead found on the blob
    may sit a few px off the front disc, towards the one behind (photoelastic, 3 frames: three
    beads 5.6-7.3 px off, each closer than ``same_px`` to a front neighbour not found). Of
    the circles of the silhouette radius fitted from the bead and from starts
    ``_SHIFT_STARTS_PX`` away in 8 directions (``_SHIFT_PASSES``), the bead takes the one
    with the most rays on the gap, at least ``_SILHOUETTE_RAYS`` and as many as the circle
    fitted from its own place, no gap inside, within ``1.5 _SHIFT_STARTS_PX[-1]`` of it and
    clear of the disc and of every other bead (``same_px``; large ones
    ``small_in_large_px``): there it shows as much of its outline against the gap as where
    it was, and the two discs no longer overlap beyond a front layer's limit."""
    oy, ox = _starts_px(_SHIFT_STARTS_PX)
    oy, ox = np.concatenate([[0.0], oy]), np.concatenate([[0.0], ox])
    bx, by = float(x_px[k]), float(y_px[k])
    cy, cx, n_on, g = _silhouette_circle(smooth, levels, by + oy, bx + ox, radius_px,
                                         n_pass=_SHIFT_PASSES)
    ok = ((g <= _SILHOUETTE_GAP_INSIDE) & (n_on >= max(_SILHOUETTE_RAYS, int(n_on[0])))
          & (np.hypot(cx - bx, cy - by) <= 1.5 * _SHIFT_STARTS_PX[-1])
          & (np.hypot(cx - cand_x_px, cy - cand_y_px) >= same_px))
    others = np.arange(x_px.size) != k
    if others.any():
        ok &= np.hypot(cx[:, None] - x_px[others], cy[:, None] - y_px[others]).min(1) >= same_px
    if large[0].size:
        ok &= (np.hypot(cx[:, None] - large[0], cy[:, None] - large[1]).min(1)
               >= small_in_large_px)
    if not ok.any():
        return None
    best = int(np.argmax(np.where(ok, n_on, -1)))
    return float(cx[best]), float(cy[best])


def _lobe_starts(smooth: NDArray[np.float64], levels: SilhouetteLevels,
                 small: tuple[NDArray, NDArray, NDArray], r_small_px: float
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Starts ``(y, x)`` (px) for the large circles of
    :meth:`FringedPath._large_on_silhouette` about the small detections (``(x, y, score)``,
    px; nominal radius ``r_small_px``) none of whose rim lies on the gap: ``_SHIFT_STARTS_PX``
    from each in 8 directions.

    A small bead in front shows part of its rim against the gap; a circle of the small
    silhouette radius (:func:`_silhouette_radius`) with none of its 72 rays on the gap lies
    inside a face: a fringed large disc's lobe, 6-8 px off the disc's centre (photoelastic,
    packing 30), or a disc ringed by its neighbours. From the lobe the large circle's rays
    seek the gap within 2 px of it (:func:`_silhouette_circle`) and do not reach it; from 6 px
    they do. The large circle's own tests (rays on it, no gap inside) judge what is found."""
    if small[0].size == 0:
        return np.zeros(0), np.zeros(0)
    r_s = _silhouette_radius(smooth, levels, small[1], small[0], r_small_px)
    _, _, n_on, _ = _silhouette_circle(smooth, levels, small[1], small[0], r_s, n_pass=0)
    inner = np.flatnonzero(n_on == 0)
    oy, ox = _starts_px(_SHIFT_STARTS_PX)
    return ((small[1][inner, None] + oy).ravel(), (small[0][inner, None] + ox).ravel())


def _lens_fraction(d_px: NDArray[np.float64], r_px: float) -> NDArray[np.float64]:
    """Fraction of a disc of radius ``r_px`` (px) that a disc of the same radius whose centre
    lies ``d_px`` (px) from its own covers: the lens of the two, ``2 r^2 acos(d / 2r) -
    (d / 2) sqrt(4 r^2 - d^2)``, over ``pi r^2``; 1 at ``d = 0``, 0 from ``d = 2 r`` on."""
    q = np.clip(np.asarray(d_px, np.float64) / (2.0 * r_px), 0.0, 1.0)
    return (2.0 * np.arccos(q) - 2.0 * q * np.sqrt(1.0 - q * q)) / np.pi


def _in_front(smooth: NDArray[np.float64], levels: SilhouetteLevels, a_px: tuple[float, float],
              b_px: tuple[float, float], radius_px: float) -> bool:
    """Whether of two overlapping discs of radius ``radius_px`` about ``a_px`` and ``b_px``
    (``(y, x)``, px) the first is in front: its arc inside the other's circle is more of an
    edge than the other's arc inside its own (:func:`_arc_edge`) by ``_ARC_MARGIN`` of the
    faces' contrast (``levels``); never where either arc is too short to read."""
    e_a = _arc_edge(smooth, a_px[0], a_px[1], b_px[0], b_px[1], radius_px)
    e_b = _arc_edge(smooth, b_px[0], b_px[1], a_px[0], a_px[1], radius_px)
    return bool(e_a - e_b >= _ARC_MARGIN * (levels.face - levels.gap))


def _arc_edge(smooth: NDArray[np.float64], y_px: float, x_px: float, other_y_px: float,
              other_x_px: float, radius_px: float, n_samples: int = 180) -> float:
    """How much the arc of the circle of radius ``radius_px`` about ``(y_px, x_px)`` (px) that
    lies inside the circle of the same radius about ``(other_y_px, other_x_px)`` is an edge:
    the mean over the arc (every ``2 pi / n_samples``, at least 2 px inside the other circle,
    in the frame) of ``|dI/dn| - |dI/dt|``, the brightness gradient across the arc less that
    along it (central differences of ``smooth`` 1 px apart, bilinear), each sample's largest
    over the radial offsets ``_ARC_OFFSETS_PX``; NaN where fewer than 6 samples are.

    Of two overlapping discs the front one hides the other: its outline runs on across the
    overlap as the edge between its face and the face behind, the brightness changing across
    the arc, while the arc of the one behind lies inside the front face, whose fringes cross
    it at any angle. So the front disc's arc scores more. Each sample is read at the best of
    ``_ARC_OFFSETS_PX`` along the radius, as a circle found lies within about 1 px of its
    outline (at the circle's radius alone, photoelastic's front discs and discs behind a
    bead found overlapped more); measurements at ``_ARC_MARGIN``."""
    th = 2.0 * np.pi * np.arange(n_samples) / n_samples
    uy, ux = np.sin(th), np.cos(th)
    py, px = y_px + radius_px * uy, x_px + radius_px * ux
    h, w = smooth.shape
    ok = ((np.hypot(py - other_y_px, px - other_x_px) < radius_px - 2.0)
          & (py >= 1.0) & (py <= h - 2.0) & (px >= 1.0) & (px <= w - 2.0))
    if np.count_nonzero(ok) < 6:
        return float("nan")
    uy, ux, py, px = uy[ok], ux[ok], py[ok], px[ok]
    # (offsets, 4 taps, samples): across the arc +-1 px, along it +-1 px
    dr = np.asarray(_ARC_OFFSETS_PX)[:, None, None]
    ty = np.array([1.0, -1.0, 0.0, 0.0])[None, :, None]
    tn = np.array([0.0, 0.0, 1.0, -1.0])[None, :, None]
    yy = py + (dr + ty) * uy + tn * ux
    xx = px + (dr + ty) * ux - tn * uy
    v = ndimage.map_coordinates(smooth, [yy.ravel(), xx.ravel()], order=1,
                                mode="nearest").reshape(yy.shape)
    best = (np.abs(v[:, 0] - v[:, 1]) - np.abs(v[:, 2] - v[:, 3])).max(axis=0)
    return float(np.mean(best) / 2.0)


def _between_two(x_px: NDArray[np.float64], y_px: NDArray[np.float64], same_px: float,
                 small_x_px: NDArray[np.float64], small_y_px: NDArray[np.float64],
                 large_x_px: NDArray[np.float64], large_y_px: NDArray[np.float64],
                 small_in_large_px: float) -> NDArray[np.bool_]:
    """Which of the small circles ``(x_px, y_px)`` (px, candidates of
    :meth:`FringedPath._add_on_silhouette`) lie between two others: closer than ``same_px`` to
    each of two circles that are at least ``same_px`` apart and clear of the beads found (small
    ones by ``same_px``, large ones by ``small_in_large_px``).

    In a front layer a disc overlaps a neighbour by at most ``_PAIR_OVERLAP`` of its diameter,
    so a circle overlapping two compatible circles beyond that is not a front disc beside both:
    it is a disc behind, seen in the gap between the two front discs whose outlines run round
    it. Two circles explain what one between them does not (one bead, one detection): the one
    between goes after them (and is added only where they were not)."""
    n = x_px.size
    between = np.zeros(n, bool)
    if n < 3:
        return between
    free = np.ones(n, bool)
    if small_x_px.size:
        free &= np.hypot(x_px[:, None] - small_x_px, y_px[:, None] - small_y_px).min(1) >= same_px
    if large_x_px.size:
        free &= (np.hypot(x_px[:, None] - large_x_px, y_px[:, None] - large_y_px).min(1)
                 >= small_in_large_px)
    near = np.hypot(x_px[:, None] - x_px, y_px[:, None] - y_px) < same_px
    for j in range(n):
        k = np.flatnonzero(near[j] & free)
        k = k[k != j]
        if k.size >= 2 and not near[np.ix_(k, k)].all():
            between[j] = True
    return between


def _gap_first_centres(img: NDArray[np.float64], y_px: NDArray[np.float64],
                       x_px: NDArray[np.float64], r_px: float, levels: SilhouetteLevels,
                       smooth: NDArray[np.float64], max_shift_px: float,
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Centres ``(y, x)`` (px) of beads of radius ``r_px`` re-centred on their silhouette
    (:func:`~shearseg.imaging.detect.silhouette.silhouette_centres`), first on the gap alone
    where the gap says the bead lies further off than a valley is searched for, for
    :meth:`FringedPath._centre_on_silhouette`.

    A valley (a touching neighbour, :func:`~shearseg.imaging.detect.silhouette.valley_edges`)
    is searched for within ``_VALLEY_BAND_PX`` of the current circle, so where the centre is
    further off than that (a fringed disc's template peak 4-7 px off), what the rays find
    there is not the contacts: a dark fringe near the rim or the valley's slope, and those
    hold the centre where it is (photoelastic, new packing, 3 frames: 5 large discs kept 2.4-6.8
    px off). The gap edges alone have no such band (its reach is ``r +- _VALLEY_BAND_PX`` about
    each pass's circle and the circle moves with them). So each bead is fitted on the gap
    alone first; where that moves it more than ``_VALLEY_BAND_PX``, it is fitted with the
    valleys from there, and otherwise as before, from where it was. Each fit keeps a bead
    whose centre it would move further than ``max_shift_px`` where it started.

    The gap-alone fit of a bead whose reach is over 3 bands (a large disc) takes
    ``_SHIFT_PASSES`` passes: each moves the centre by at most what the rays within the band
    on one side say, and after the default 3 a large disc's template peak 4.9 px off had
    moved only 1.8 px, under the band, so the valleys held it where it was
    (photoelastic_contacts, 3 frames: large RMS 0.438 -> 0.228 px)."""
    kw = {"smooth": smooth, "max_shift_px": max_shift_px, "band_px": _VALLEY_BAND_PX}
    # (passes enough for the gap alone to cover the reach, each moving at most about the
    # band: the default 3 for a small disc's 4.5 px; a large disc's 9 px takes _SHIFT_PASSES.
    # Run to convergence on small discs too, it let some whose gap shows on one side only
    # drift 1-4 px: photoelastic packings 20-22 small R 0.9986 -> 0.9972, RMS 0.393 -> 0.423)
    n_pass = 3 if max_shift_px <= 3 * _VALLEY_BAND_PX else _SHIFT_PASSES
    yg, xg, _ = silhouette_centres(img, y_px, x_px, r_px, levels, valleys=False,
                                   n_pass=n_pass, **kw)
    far = np.hypot(yg - y_px, xg - x_px) > _VALLEY_BAND_PX
    y0, x0 = np.where(far, yg, y_px), np.where(far, xg, x_px)
    yn, xn, _ = silhouette_centres(img, y0, x0, r_px, levels, **kw)
    return yn, xn


def _silhouette_radius(smooth: NDArray[np.float64], levels: SilhouetteLevels,
                       y_px: NDArray[np.float64], x_px: NDArray[np.float64], r_px: float
                       ) -> float:
    """The frame's silhouette radius of the beads at ``(y_px, x_px)`` (nominal radius
    ``r_px``), px: the median over those with 60 % of their rays on the gap of their median
    edge (:func:`~shearseg.imaging.detect.silhouette.silhouette_edges`); ``r_px`` where fewer
    than 3 are."""
    if y_px.size < 3:
        return float(r_px)
    rho, found = silhouette_edges(smooth, y_px, x_px, r_px, levels.gap, levels.reach)
    most = found.mean(axis=1) >= 0.6
    if most.sum() < 3:
        return float(r_px)
    # (each bead's median of its rays found, as np.median of them: one sort for all beads)
    return float(np.median(_masked_median(rho[most], found[most])))


def _rim_seen(smooth: NDArray[np.float64], levels: SilhouetteLevels, y_px: NDArray[np.float64],
              x_px: NDArray[np.float64], radius_px: float) -> NDArray[np.int64]:
    """How much of each circle's rim (radius ``radius_px`` about ``(y_px, x_px)``, px) is seen,
    in rays of 72: those whose edge on the gap lies within ``_SILHOUETTE_TOL_PX`` of the circle
    refitted once (:func:`_silhouette_circle`), and of the others those that meet a valley, a
    touching neighbour (:func:`~shearseg.imaging.detect.silhouette.valley_edges`), for
    :meth:`Detector._small_between_discs`."""
    if y_px.size == 0:
        return np.zeros(0, np.int64)
    cy, cx, n_on, _ = _silhouette_circle(smooth, levels, y_px, x_px, radius_px, n_pass=0)
    _, found = silhouette_edges(smooth, cy, cx, radius_px, levels.gap, levels.reach)
    _, valley = valley_edges(smooth, cy, cx, radius_px, levels.reach, rays=~found)
    return n_on + valley.sum(axis=1)


def _gap_rim_centres(smooth: NDArray[np.float64], levels: SilhouetteLevels, radius_px: float
                     ) -> tuple[NDArray, NDArray, NDArray]:
    """Candidate disc centres ``(x, y, score)`` (px; score 0: no face score) where the faces'
    rim against the gap points to a centre ``radius_px`` inside it: each face pixel beside the
    gap (below ``levels.reach``) votes one ``radius_px`` up the brightness gradient, and the
    centres are the local maxima of the votes within 2 px that count at least
    ``_RIM_VOTES`` of the circle's length. A disc's face is brighter than the gap all round its
    rim whatever its fringes, so this finds the discs whose fringes no template matches."""
    votes = _rim_votes(np.ascontiguousarray(smooth, np.float64), float(levels.reach),
                       float(radius_px))
    py, px = np.nonzero(_vote_peaks(votes, _RIM_VOTES * 2 * np.pi * radius_px))
    return px.astype(np.float64), py.astype(np.float64), np.zeros(px.size)


@numba.njit(cache=True, nogil=True)
def _rim_votes(smooth: NDArray[np.float64], reach: float, radius_px: float
               ) -> NDArray[np.int64]:
    """The votes of :func:`_gap_rim_centres`, ``(rows, cols)`` counts: :func:`_rim_votes_py`
    exactly, in one pass that computes the Sobel gradient (scipy's two 1-d correlations,
    ``mode="reflect"``, the same operations) at the rim pixels only (5 % of a photoelastic
    frame) instead of over the whole frame."""
    h, w = smooth.shape
    votes = np.zeros((h, w), np.int64)
    for i in range(h):
        for j in range(w):
            if not smooth[i, j] >= reach:
                continue
            # binary_erosion's cross, the frame's border face (border_value=1)
            if not ((i > 0 and not smooth[i - 1, j] >= reach)
                    or (i < h - 1 and not smooth[i + 1, j] >= reach)
                    or (j > 0 and not smooth[i, j - 1] >= reach)
                    or (j < w - 1 and not smooth[i, j + 1] >= reach)):
                continue
            im, ip = max(i - 1, 0), min(i + 1, h - 1)
            jm, jp = max(j - 1, 0), min(j + 1, w - 1)
            # sobel(axis=0): [-1, 0, 1] down the rows, then [1, 2, 1] along them
            dm = smooth[i, jm] * 0.0 + (smooth[im, jm] - smooth[ip, jm]) * -1.0
            d0 = smooth[i, j] * 0.0 + (smooth[im, j] - smooth[ip, j]) * -1.0
            dp = smooth[i, jp] * 0.0 + (smooth[im, jp] - smooth[ip, jp]) * -1.0
            gy = d0 * 2.0 + (dm + dp) * 1.0
            # sobel(axis=1): [-1, 0, 1] along the rows, then [1, 2, 1] down them
            em = smooth[im, j] * 0.0 + (smooth[im, jm] - smooth[im, jp]) * -1.0
            e0 = smooth[i, j] * 0.0 + (smooth[i, jm] - smooth[i, jp]) * -1.0
            ep = smooth[ip, j] * 0.0 + (smooth[ip, jm] - smooth[ip, jp]) * -1.0
            gx = e0 * 2.0 + (em + ep) * 1.0
            g = np.hypot(gy, gx)
            if not g > 0:
                continue
            vy = int(np.rint(i + radius_px * gy / g))
            vx = int(np.rint(j + radius_px * gx / g))
            if vy >= 0 and vy < h and vx >= 0 and vx < w:
                votes[vy, vx] += 1
    return votes


def _rim_votes_py(smooth: NDArray[np.float64], reach: float, radius_px: float
                  ) -> NDArray[np.int64]:
    """The readable reference of :func:`_rim_votes`: each face pixel beside the gap (below
    ``reach``) votes one ``radius_px`` (px) up the Sobel gradient; votes per pixel."""
    face = smooth >= reach
    rim = face & ~ndimage.binary_erosion(face, border_value=1)
    gy = ndimage.sobel(smooth, axis=0)
    gx = ndimage.sobel(smooth, axis=1)
    ry, rx = np.nonzero(rim)
    g = np.hypot(gy[ry, rx], gx[ry, rx])
    keep = g > 0
    ry, rx, g = ry[keep], rx[keep], g[keep]
    vy = np.rint(ry + radius_px * gy[ry, rx][keep] / g).astype(np.int64)
    vx = np.rint(rx + radius_px * gx[ry, rx][keep] / g).astype(np.int64)
    h, w = smooth.shape
    inside = (vy >= 0) & (vy < h) & (vx >= 0) & (vx < w)
    return np.bincount(vy[inside] * w + vx[inside], minlength=h * w).reshape(h, w)


@numba.njit(cache=True, nogil=True, inline="always")
def _reflect(k: int, n: int) -> int:
    """Index ``k`` of a line of ``n`` extended as scipy's ``mode="reflect"`` (d c b a | a b c
    d | d c b a)."""
    if n == 1:
        return 0
    k %= 2 * n
    return 2 * n - 1 - k if k >= n else k


@numba.njit(cache=True, nogil=True)
def _vote_peaks(votes: NDArray[np.int64], least: float) -> NDArray[np.bool_]:
    """The centres of :func:`_gap_rim_centres` among the votes: :func:`_vote_peaks_py`
    exactly. The 5 x 5 sums are scipy's ``uniform_filter`` (down the columns, then along the
    rows, each a running sum of ``in - out`` divided by 5 at each pixel, ``mode="reflect"``)
    times 25, with the same operations; the 5 x 5 maximum is taken only where the sum reaches
    ``least`` (a reflected window's values are among the frame's part of it)."""
    h, w = votes.shape
    a = np.empty((h, w))
    tmp = np.zeros(w)
    for k in range(-2, 3):
        r = _reflect(k, h)
        for j in range(w):
            tmp[j] += votes[r, j]
    for j in range(w):
        a[0, j] = tmp[j] / 5.0
    for i in range(1, h):
        r_in = i + 2 if i + 2 < h else _reflect(i + 2, h)
        r_out = i - 3 if i >= 3 else _reflect(i - 3, h)
        for j in range(w):
            tmp[j] += float(votes[r_in, j]) - float(votes[r_out, j])
            a[i, j] = tmp[j] / 5.0
    s = np.empty((h, w))
    for i in range(h):
        t = 0.0
        for k in range(-2, 3):
            t += a[i, _reflect(k, w)]
        s[i, 0] = t / 5.0 * 25.0
        for j in range(1, w):
            j_in = j + 2 if j + 2 < w else _reflect(j + 2, w)
            j_out = j - 3 if j >= 3 else _reflect(j - 3, w)
            t += a[i, j_in] - a[i, j_out]
            s[i, j] = t / 5.0 * 25.0
    peak = np.zeros((h, w), np.bool_)
    for i in range(h):
        for j in range(w):
            v = s[i, j]
            if not v >= least:
                continue
            top = True
            for ii in range(max(i - 2, 0), min(i + 3, h)):
                for jj in range(max(j - 2, 0), min(j + 3, w)):
                    if s[ii, jj] > v:
                        top = False
            peak[i, j] = top
    return peak


def _vote_peaks_py(votes: NDArray[np.int64], least: float) -> NDArray[np.bool_]:
    """The readable reference of :func:`_vote_peaks`: the pixels whose votes summed over 5 x 5
    px reach ``least`` and are the most within 5 x 5 px of them."""
    votes = ndimage.uniform_filter(votes.astype(np.float64), 5) * 25.0
    return (votes == ndimage.maximum_filter(votes, 5)) & (votes >= least)


def _disc_circles(smooth: NDArray[np.float64], levels: SilhouetteLevels, y_px: NDArray,
                  x_px: NDArray, radius_px: float, min_rays: int
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Circles of radius ``radius_px`` fitted from the candidates ``(y_px, x_px)`` (px) on the
    silhouette (:func:`_silhouette_circle`, ``_SHIFT_PASSES``): their centres ``(y, x)`` (px)
    and the indices of those that are discs, most rays first: ``min_rays`` rays on the gap,
    no gap inside, within ``_SHIFT_STARTS_PX[-1]`` of their candidate (further, another
    disc's), for the rules that add small discs."""
    cy, cx, n_on, gap_in = _silhouette_circle(smooth, levels, y_px, x_px, radius_px,
                                              n_pass=_SHIFT_PASSES)
    ok = np.flatnonzero((n_on >= min_rays) & (gap_in <= _SILHOUETTE_GAP_INSIDE)
                        & (np.hypot(cy - y_px, cx - x_px) <= _SHIFT_STARTS_PX[-1]))
    return cy, cx, ok[np.argsort(-n_on[ok], kind="mergesort")]


def _silhouette_circle(
    smooth: NDArray[np.float64], levels: SilhouetteLevels, y_px: NDArray[np.float64],
    x_px: NDArray[np.float64], radius_px: float, n_pass: int = 3, n_rays: int = 72,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]:
    """A circle of radius ``radius_px`` fitted from each start ``(y_px, x_px)`` to the rays that
    find the gap (:func:`~shearseg.imaging.detect.silhouette.silhouette_edges` and
    :func:`~shearseg.imaging.detect.silhouette.fit_shifts`, ``n_pass`` passes), for
    :meth:`Detector._large_on_silhouette`.

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The frame smoothed by ``SMOOTH_SIGMA_PX``.
    levels : SilhouetteLevels
        The frame's gap and faces.
    y_px, x_px : ndarray (n,)
        Starts, px.
    radius_px : float
        The circle's radius, px.
    n_pass, n_rays : int
        Edge-and-fit passes; rays, evenly spaced.

    Returns
    -------
    y_px, x_px : ndarray (n,)
        The circles' centres, px.
    n_on : ndarray of int (n,)
        Rays whose edge lies within ``_SILHOUETTE_TOL_PX`` of the circle.
    gap_inside : ndarray (n,)
        Fraction of the samples in the frame within ``radius_px - _SILHOUETTE_INSET_PX`` of the
        centre (every 1 px along the rays) below the gap's reach.
    """
    y, x = np.array(y_px, np.float64), np.array(x_px, np.float64)
    live = np.arange(y.size)
    for _ in range(n_pass):
        rho, found = silhouette_edges(smooth, y[live], x[live], radius_px, levels.gap,
                                      levels.reach, n_rays)
        dy, dx, _ = fit_shifts(rho, found, radius_px)
        y[live], x[live] = y[live] + dy, x[live] + dx
        # a circle that did not move (no ray found) is where its next passes leave it: the
        # same edges give the same fit
        live = live[(dy != 0) | (dx != 0)]
    rho, found = silhouette_edges(smooth, y, x, radius_px, levels.gap, levels.reach, n_rays)
    dy, dx, _ = fit_shifts(rho, found, radius_px)
    th = 2 * np.pi * np.arange(n_rays) / n_rays
    # (the edges' residuals about the circle's last shift, the rays' directions as the fit's)
    res = rho - radius_px - dx[:, None] * np.cos(th) - dy[:, None] * np.sin(th)
    y, x = y + dy, x + dx
    n_on = (found & (np.abs(res) < _SILHOUETTE_TOL_PX)).sum(axis=1)
    gap_inside = _gap_inside(smooth, y, x, radius_px, levels.reach, _SILHOUETTE_INSET_PX, n_rays)
    return y, x, n_on, gap_inside


def _smoothed(img: NDArray[np.floating]) -> NDArray[np.float64]:
    """The frame as the silhouette rules read it: float64, smoothed by ``SMOOTH_SIGMA_PX``
    (noise, JPEG blocks); computed once a frame by the caller of those rules and passed as
    their ``smooth``."""
    smooth = ndimage.gaussian_filter(np.asarray(img, np.float64), SMOOTH_SIGMA_PX)
    # (read-only: the silhouette kernels keep what they learn of it between the rules)
    smooth.flags.writeable = False
    return smooth
