r"""Centres of bright discs on a dark gap from their silhouette, ray by ray.

Where the faces differ from bead to bead (photoelastic fringes), the face says nothing about a
bead's centre, and the mean bead's outline (:meth:`Detector._align_outline
<shearseg.imaging.detect.detector.Detector._align_outline>`) is pulled by the fringes near the
rim and by the neighbours. What every disc does share is its silhouette against the gap, and
that can be read ray by ray where the faces have a *floor*: their darkest fringes stay well
above the gap's grey level.

The method, for the beads of one size (radius ``r``) in one frame:

1. *Levels* (:func:`silhouette_levels`): the gap's grey level ``g`` (the 5th percentile of the
   frame, as the detector's margin fill), the faces' floor ``f`` (the 5th percentile of the
   detected beads' faces, within ``0.85 r``) and their median ``m``. The silhouette is read only
   where ``f - g >= 0.25 (m - g)`` (:attr:`SilhouetteLevels.usable`).
2. *Edges* (:func:`silhouette_edges`): along ``n_rays`` rays from the current centre (one per
   pixel of the outline, :func:`rays_for`), the frame
   (smoothed, ``sigma = 0.5`` px) is sampled every ``step_px`` over ``r +- band_px``. A ray
   reaches the gap where it first falls below ``L = g + 0.4 (f - g)`` going outward: a fringe
   never does, a bead behind that is brighter than ``L`` just outside the rim is no gap and the
   ray is not used (it crosses late, or not at all within the band). The edge is then put
   where the ray crosses *its own* half level, half-way between the gap and the ray's grey level
   ``inset_px`` inside that crossing (at least ``L``; ``HALF_LEVEL_PASSES`` passes, each the
   last crossing inward of where the ray reached the gap). A blurred step is crossed at its
   half level at the step whatever its height, so a rim bright on one side and dim on the other
   moves no centre (at a fixed level the bright side's edge lies up to 1 px further out);
   fringes that reach the rim still move each ray's edge by their slope there (tests: up to
   0.4 px on a disc whose fringes are one-sided at the rim).
3. *Fit* (:func:`fit_shifts`): the shift ``dc`` of the centre solves
   ``min sum_k w_k (rho_k - R - dc . u_k)^2 + lambda |dc|^2`` over the rays found
   (``u_k`` their directions), with Tukey's biweight (4.685 robust deviations, at least
   0.15 px) against rays that met something else; ``R`` is the frame's own silhouette radius
   (the median free fit of the beads with most of their rays found) and ``lambda`` a prior
   worth ``prior_rays`` rays on the current centre, so that a bead whose gap shows on one side
   only moves along that side's normal, by as much as those rays say.
4. *Valleys* (:func:`valley_edges`): a ray that meets a touching neighbour dips between the
   two discs and rises again without reaching the gap (7-13 % of a front disc's rays in
   render3d's photoelastic frames). Its edge is put at the level half-way between its own
   grey level 1 px inside and the valley's floor; that crossing lies a fixed distance from a
   gap edge, set by the blur, which the frame gives (:func:`_valley_offset`: the median
   distance of the valleys from their bead's circle fitted to its gap edges alone, on the
   beads with a quarter of their rays on the gap). The valleys, moved by that offset, join
   the gap edges and the fit is repeated. At the true centres (3 frames) their edges scatter
   less than the gap edges (interquartile range 0.23 vs 0.40 px, small beads).
5. Steps 2-4 are repeated from the new centre (``n_pass`` passes).

Why it holds for a real camera: the rule is used only where the frame itself shows a floor
(step 1). A disc seen through a polariscope with imperfect extinction, white light or light
scattered in the disc (as in render3d, whose faces carry a constant 0.15) has one; a dark-field
polariscope whose dark fringes are as dark as the gap has none, and its beads keep their
previous centres. Nothing assumes point symmetry of the fringes: each ray is read on its own,
and the fit is a circle of the frame's radius.

Speed: the detector's silhouette rules fit thousands of circles a frame, so the edges, the
valleys, the fit and :func:`gap_inside` run compiled kernels (numba), ray by ray and bead by
bead, that stop at a ray as soon as it cannot be found; each keeps its numpy version as the
reference it is tested against (:func:`_silhouette_edges_py`, :func:`_valley_edges_py`,
:func:`_fit_shifts_py`, :func:`_gap_inside_py`).

Units: pixels; the centre of the top-left pixel is ``(0, 0)``, ``y`` along rows.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from ...errors import InputError
from ._frame_kernels import _select

__all__ = ["SilhouetteLevels", "fit_shifts", "gap_inside", "rays_for", "silhouette_centres",
           "silhouette_edges", "silhouette_levels", "valley_edges"]

#: Percentile of the frame taken for the gap's grey level (as :meth:`Detector._responses`).
GAP_PERCENTILE = 5.0
#: Percentile of the faces' pixels taken for their floor, and the faces' radius (of ``r``).
FLOOR_PERCENTILE = 5.0
FACE_FRACTION = 0.85
#: The floor must stand this fraction of the faces' median above the gap.
MIN_FLOOR_CONTRAST = 0.25
#: The gap is reached below ``gap + REACH_FRACTION (floor - gap)``.
REACH_FRACTION = 0.4
#: Smoothing of the frame before it is sampled (noise, JPEG blocks), px: the more, the more a
#: fringe's slope at the rim moves the blurred edge (photoelastic, 3 frames, RMS small / large
#: of the beads within 2 px: 0.36 / 0.15 px with 0.5, 0.37 / 0.18 with 0.7, 0.41 / 0.25 with 1;
#: 0.3 or none: 0.35 / 0.14).
SMOOTH_SIGMA_PX = 0.5
#: Passes of the ray's own half level (each from the last crossing): on a disc whose rim is 4
#: times as bright on one side as on the other (tests), the centre is off by 0.05-0.09 px
#: after 2 passes, 0.01-0.04 px after 4.
HALF_LEVEL_PASSES = 4
#: Spacing of the rays along the outline in :func:`silhouette_centres`, px: one per pixel of
#: the rim, so that every rim pixel is read (72 rays leave 1.3 px between rays on a small bead
#: of 15 px, 2.6 px on a large one of 30). Photoelastic, small / large beads within 2 px of
#: their truth in both (3 frames): 72 rays 0.350 / 0.150 px, with the valleys and one ray per
#: px 0.330 / 0.134 (2 frames 0.366 / 0.146 -> 0.342 / 0.126, 6 frames 0.382 / 0.154 ->
#: 0.354 / 0.138); the re-centring of a frame of 350 beads 17 -> 44 ms.
RAY_SPACING_PX = 1.0
#: Beads whose free fit defines the frame's silhouette radius: at least this fraction of rays.
RADIUS_MIN_RAYS = 0.6
#: Passes of a valley's own half level (:func:`valley_edges`).
VALLEY_PASSES = 1
#: A valley rises again after its floor by at least this fraction of its depth.
VALLEY_RISE = 0.3
#: A valley's floor is the lowest of the samples this far beyond it, px.
VALLEY_WINDOW_PX = 1.0
#: Valleys are used where the frame has at least this many of them on beads whose gap edges
#: alone fix the centre (:func:`_valley_offset`).
VALLEY_MIN_RAYS = 50


@dataclass(frozen=True)
class SilhouetteLevels:
    """Grey levels of one frame's gap and faces (:func:`silhouette_levels`).

    Attributes
    ----------
    gap : float
        Grey level of the gap between beads.
    floor : float
        The faces' floor (their darkest fringes).
    face : float
        The faces' median grey level.
    """

    gap: float
    floor: float
    face: float

    @property
    def usable(self) -> bool:
        """Whether the faces' floor stands clear of the gap (``MIN_FLOOR_CONTRAST``)."""
        return bool(self.face > self.gap
                    and self.floor - self.gap >= MIN_FLOOR_CONTRAST * (self.face - self.gap))

    @property
    def reach(self) -> float:
        """Grey level below which a ray has reached the gap."""
        return self.gap + REACH_FRACTION * (self.floor - self.gap)


def rays_for(r_px: float) -> int:
    """Rays about a bead of radius ``r_px`` (px): one per ``RAY_SPACING_PX`` of its outline,
    rounded up to a multiple of 4 (so that the rays along the axes are among them).

    Examples
    --------
    >>> rays_for(15.0), rays_for(30.0)
    (96, 192)
    """
    if not (np.isfinite(r_px) and r_px > 0):
        raise InputError(f"r_px = {r_px!r}: a bead radius must be positive (px)")
    return int(4 * np.ceil(2 * np.pi * r_px / RAY_SPACING_PX / 4))


def _check_centres(img: NDArray, y_px: NDArray, x_px: NDArray, r_px: float
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    img = np.asarray(img)
    if img.ndim != 2:
        raise InputError(f"expected a 2-D grey-level image, got shape {img.shape}")
    y = np.atleast_1d(np.asarray(y_px, np.float64))
    x = np.atleast_1d(np.asarray(x_px, np.float64))
    if y.shape != x.shape or y.ndim != 1:
        raise InputError(f"y_px and x_px must be 1-D of one length, got {y.shape} and {x.shape}")
    if not (np.isfinite(r_px) and r_px >= 2.0):
        raise InputError(f"r_px = {r_px!r}: a bead radius must be at least 2 px")
    return img.astype(np.float64, copy=False), y, x


def silhouette_levels(img: NDArray[np.floating], y_px: NDArray[np.float64],
                      x_px: NDArray[np.float64], r_px: NDArray[np.float64]) -> SilhouetteLevels:
    """The gap's and the faces' grey levels of a frame (module docstring, step 1).

    Parameters
    ----------
    img : ndarray (rows, cols)
        The frame.
    y_px, x_px : ndarray
        Centres of the beads detected in it (any size), px.
    r_px : ndarray or float
        Their radii, px.

    Returns
    -------
    SilhouetteLevels
        ``face`` and ``floor`` are NaN (so not usable) where no face pixel lies in the frame.
    """
    img, y, x = _check_centres(img, y_px, x_px, 2.0)
    r = np.broadcast_to(np.asarray(r_px, np.float64), y.shape)
    sub = img[::4, ::4].ravel()
    gap = float(np.percentile(sub, GAP_PERCENTILE))
    vals = []
    for rv in np.unique(r):
        sel = r == rv
        h = int(FACE_FRACTION * rv)
        dy, dx = np.mgrid[-h:h + 1, -h:h + 1]
        inner = np.hypot(dy, dx) <= FACE_FRACTION * rv
        vals.append(_face_pixels(np.ascontiguousarray(img), np.rint(y[sel]).astype(np.int64),
                                 np.rint(x[sel]).astype(np.int64), dy[inner].astype(np.int64),
                                 dx[inner].astype(np.int64)))
    face = np.concatenate(vals) if vals else np.zeros(0)
    if face.size == 0:
        return SilhouetteLevels(gap, float("nan"), float("nan"))
    return SilhouetteLevels(gap, float(np.percentile(face, FLOOR_PERCENTILE)),
                            float(np.median(face)))


@numba.njit(cache=True, nogil=True)
def _face_pixels(img: NDArray[np.float64], cy: NDArray[np.int64], cx: NDArray[np.int64],
                 dy: NDArray[np.int64], dx: NDArray[np.int64]) -> NDArray[np.float64]:
    """``img`` at ``(cy + dy, cx + dx)`` for each centre and offset that lies in the frame, centre
    by centre (:func:`_face_pixels_py`, without its (centres, offsets) index arrays)."""
    rows, cols = img.shape
    n = 0
    for i in range(cy.size):
        for j in range(dy.size):
            yy, xx = cy[i] + dy[j], cx[i] + dx[j]
            if yy >= 0 and yy < rows and xx >= 0 and xx < cols:
                n += 1
    out = np.empty(n)
    n = 0
    for i in range(cy.size):
        for j in range(dy.size):
            yy, xx = cy[i] + dy[j], cx[i] + dx[j]
            if yy >= 0 and yy < rows and xx >= 0 and xx < cols:
                out[n] = img[yy, xx]
                n += 1
    return out


def _face_pixels_py(img: NDArray[np.float64], cy: NDArray[np.int64], cx: NDArray[np.int64],
                    dy: NDArray[np.int64], dx: NDArray[np.int64]) -> NDArray[np.float64]:
    """The readable reference of :func:`_face_pixels`."""
    rows, cols = img.shape
    iy, ix = cy[:, None] + dy, cx[:, None] + dx
    ok = (iy >= 0) & (iy < rows) & (ix >= 0) & (ix < cols)
    return img[iy[ok], ix[ok]]


@numba.njit(cache=True, nogil=True)
def _ray_profiles(img: NDArray[np.float64], y: NDArray[np.float64], x: NDArray[np.float64],
                  u: NDArray[np.float64], rr: NDArray[np.float64]) -> NDArray[np.float64]:
    """``img`` sampled bilinearly at ``(y + u_y rr, x + u_x rr)`` for each centre and ray
    ``u`` (coordinates clamped to the frame): :func:`_ray_profiles_py`, 4-5 times faster."""
    rows, cols = img.shape
    out = np.empty((y.size, u.shape[0], rr.size))
    for i in range(y.size):
        for k in range(u.shape[0]):
            for j in range(rr.size):
                yy = min(max(y[i] + u[k, 1] * rr[j], 0.0), rows - 1.0)
                xx = min(max(x[i] + u[k, 0] * rr[j], 0.0), cols - 1.0)
                y0 = min(int(yy), rows - 2) if rows > 1 else 0
                x0 = min(int(xx), cols - 2) if cols > 1 else 0
                fy, fx = yy - y0, xx - x0
                y1, x1 = min(y0 + 1, rows - 1), min(x0 + 1, cols - 1)
                out[i, k, j] = ((img[y0, x0] * (1 - fx) + img[y0, x1] * fx) * (1 - fy)
                                + (img[y1, x0] * (1 - fx) + img[y1, x1] * fx) * fy)
    return out


def _ray_profiles_py(img: NDArray[np.float64], y: NDArray[np.float64], x: NDArray[np.float64],
                     u: NDArray[np.float64], rr: NDArray[np.float64]) -> NDArray[np.float64]:
    """The readable reference of :func:`_ray_profiles` (scipy's bilinear interpolation)."""
    py = y[:, None, None] + u[None, :, 1, None] * rr
    px = x[:, None, None] + u[None, :, 0, None] * rr
    return ndimage.map_coordinates(img, [py, px], order=1, mode="nearest")


def _directions(n_rays: int) -> NDArray[np.float64]:
    th = 2 * np.pi * np.arange(n_rays) / n_rays
    return np.stack([np.cos(th), np.sin(th)], axis=1)  # (x, y) per ray


def _first_below(p: NDArray[np.float64], lev: NDArray[np.float64], rr: NDArray[np.float64]
                 ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Where each profile ``p[..., :]`` (sampled at radii ``rr``) first falls below ``lev``
    (linear interpolation), and whether it does after its first sample."""
    below = p < lev[..., None]
    j = np.argmax(below, axis=-1)
    has = below.any(axis=-1) & (j > 0)
    j = np.maximum(j, 1)
    p0 = np.take_along_axis(p, (j - 1)[..., None], axis=-1)[..., 0]
    p1 = np.take_along_axis(p, j[..., None], axis=-1)[..., 0]
    step = rr[1] - rr[0]
    frac = np.clip((p0 - lev) / np.maximum(p0 - p1, 1e-12), 0.0, 1.0)
    return rr[j - 1] + frac * step, has


def _level_at(p: NDArray[np.float64], r_px: NDArray[np.float64], rr: NDArray[np.float64],
              step_px: float) -> NDArray[np.float64]:
    """Each profile ``p[..., :]`` (sampled at the radii ``rr``, ``step_px`` apart) read at its
    radius ``r_px[...]`` by linear interpolation (clamped to the samples)."""
    t = (r_px - rr[0]) / step_px
    k = np.clip(np.floor(t).astype(np.int64), 0, rr.size - 2)
    w = np.clip(t - k, 0.0, 1.0)
    return (np.take_along_axis(p, k[..., None], axis=-1)[..., 0] * (1 - w)
            + np.take_along_axis(p, (k + 1)[..., None], axis=-1)[..., 0] * w)


def _last_above(p: NDArray[np.float64], lev: NDArray[np.float64], j_end: NDArray[np.int64],
                rr: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Where each profile ``p[..., :]`` (sampled at radii ``rr``) last falls below ``lev``
    before its sample ``j_end`` (which is below it), and whether it is above ``lev`` anywhere
    before."""
    idx = np.arange(rr.size)
    above = (p >= lev[..., None]) & (idx < j_end[..., None])
    has = above.any(axis=-1)
    k = np.minimum(rr.size - 1 - np.argmax(above[..., ::-1], axis=-1), rr.size - 2)
    p0 = np.take_along_axis(p, k[..., None], axis=-1)[..., 0]
    p1 = np.take_along_axis(p, (k + 1)[..., None], axis=-1)[..., 0]
    frac = np.clip((p0 - lev) / np.maximum(p0 - p1, 1e-12), 0.0, 1.0)
    return rr[k] + frac * (rr[1] - rr[0]), has


def silhouette_edges(
    smooth: NDArray[np.floating], y_px: NDArray[np.float64], x_px: NDArray[np.float64],
    r_px: float, gap: float, reach: float, n_rays: int = 72, band_px: float = 2.0,
    step_px: float = 0.25, inset_px: float = 1.0,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Silhouette radius along each ray about each centre (module docstring, step 2).

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The frame, smoothed (``SMOOTH_SIGMA_PX``).
    y_px, x_px : ndarray (n,)
        Centres, px.
    r_px : float
        Radius about which the edge is sought, px.
    gap, reach : float
        Grey level of the gap, and the level below which a ray has reached it
        (:class:`SilhouetteLevels`).
    n_rays : int
        Rays, evenly spaced from the +x axis towards +y.
    band_px : float
        The edge is sought within ``r_px +- band_px``, px.
    step_px : float
        Sampling step along the rays, px.
    inset_px : float
        The ray's own level is read this far inside its first crossing of ``reach``, px.

    Returns
    -------
    rho_px : ndarray (n, n_rays)
        Edge radius, px (meaningless where ``found`` is False: about ``r_px - band_px``, or
        where a pass found no crossing).
    found : ndarray of bool (n, n_rays)
        The ray reaches the gap within the band and stays inside the frame.
    """
    smooth, y, x = _check_centres(smooth, y_px, x_px, r_px)
    u = _directions(n_rays)
    rr = _ray_radii(r_px, band_px, step_px, inset_px)
    k0 = int(round((inset_px + step_px) / step_px))
    smooth = np.ascontiguousarray(smooth, np.float64)
    return _edges_floored(smooth, _floors_for(smooth, y.size * n_rays), y, x, u, rr, k0,
                          float(gap), float(reach), float(inset_px), float(step_px),
                          HALF_LEVEL_PASSES)


def _ray_radii(r_px: float, band_px: float, step_px: float, inset_px: float
               ) -> NDArray[np.float64]:
    """The radii sampled along each ray, px: ``r_px +- band_px`` and ``inset_px`` further in."""
    return np.arange(r_px - band_px - inset_px - step_px, r_px + band_px + 1e-9, step_px)


@numba.njit(cache=True, nogil=True, inline="always")
def _sample_ray(img: NDArray[np.float64], yc: float, xc: float, uy: float, ux: float,
                rr: NDArray[np.float64], j0: int, j1: int, interior: bool,
                prof: NDArray[np.float64]) -> None:
    """``prof[j0:j1]``: ``img`` sampled along one ray as :func:`_ray_profiles` does, with
    the same operations; ``interior``: the samples lie within ``[0, rows - 1) x [0, cols -
    1)``, where its clamps change nothing and are skipped."""
    rows, cols = img.shape
    for j in range(j0, j1):
        if interior:
            yy, xx = yc + uy * rr[j], xc + ux * rr[j]
            y0, x0 = int(yy), int(xx)
            y1, x1 = y0 + 1, x0 + 1
        else:
            yy = min(max(yc + uy * rr[j], 0.0), rows - 1.0)
            xx = min(max(xc + ux * rr[j], 0.0), cols - 1.0)
            y0 = min(int(yy), rows - 2) if rows > 1 else 0
            x0 = min(int(xx), cols - 2) if cols > 1 else 0
            y1, x1 = min(y0 + 1, rows - 1), min(x0 + 1, cols - 1)
        fy, fx = yy - y0, xx - x0
        prof[j] = ((img[y0, x0] * (1 - fx) + img[y0, x1] * fx) * (1 - fy)
                   + (img[y1, x0] * (1 - fx) + img[y1, x1] * fx) * fy)


#: Side of the blocks of the frame whose least grey level tells a ray that it cannot reach the
#: gap (:func:`_block_floors`), px: a search segment of the edges (4 px long) meets the cells
#: of at most 2 x 2 of them.
_BLOCK_PX = 4


@numba.njit(cache=True, nogil=True)
def _block_floors(img: NDArray[np.float64]) -> NDArray[np.float64]:
    """The least grey level of each block ``[b i, b i + b] x [b j, b j + b]`` of ``img`` (``b =
    _BLOCK_PX``, clipped to the frame): the floor of every bilinear cell whose corner lies in
    ``[b i, b i + b) x [b j, b j + b)``."""
    rows, cols = img.shape
    b = _BLOCK_PX
    nby, nbx = (rows + b - 1) // b, (cols + b - 1) // b
    row_min = np.empty((rows, nbx))
    for yy in range(rows):
        for bx in range(nbx):
            v = np.inf
            for xx in range(b * bx, min(b * bx + b + 1, cols)):
                v = min(v, img[yy, xx])
            row_min[yy, bx] = v
    out = np.empty((nby, nbx))
    for by in range(nby):
        for bx in range(nbx):
            v = np.inf
            for yy in range(b * by, min(b * by + b + 1, rows)):
                v = min(v, row_min[yy, bx])
            out[by, bx] = v
    return out


@numba.njit(cache=True, nogil=True)
def _edges_floored(img: NDArray[np.float64], floors: NDArray[np.float64],
                   y: NDArray[np.float64], x: NDArray[np.float64], u: NDArray[np.float64],
                   rr: NDArray[np.float64], k0: int, gap: float, reach: float,
                   inset_px: float, step_px: float, passes: int
                   ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """:func:`_silhouette_edges_py` ray by ray, compiled, with the same operations in the same
    order, so the same ``found`` and, where found, the same ``rho``: each ray's profile as
    :func:`_ray_profiles`, its first fall below ``reach`` (:func:`_first_below`) and its
    half-level passes (:func:`_last_above`). A ray known not to be found (it leaves the frame,
    cannot or does not fall below ``reach`` in the band, or a pass finds no crossing) is left
    there: its ``rho`` is ``rr[k0]`` (the band's inner end) or the last pass's, where the
    reference goes on with meaningless passes (most rays of candidates that are no disc).

    ``floors``: ``img``'s block floors (:func:`_block_floors`; empty: none). A ray inside the
    frame whose search segment's cells all lie in blocks whose floor stands above ``reach``
    cannot fall below it (a bilinear sample of grey levels ``>= m >= 0`` is ``>= m (1 - 7
    eps)``), and is not found without being sampled: most rays of the candidates that are no
    disc, which run over faces (photoelastic: 55 % of the rays a frame)."""
    rows, cols = img.shape
    n_s = rr.size
    n_r = u.shape[0]
    b = _BLOCK_PX
    use_floors = floors.shape[0] > 0
    step_q = rr[k0 + 1] - rr[k0]  # (the step of the samples searched, as _first_below's)
    step_r = rr[1] - rr[0]
    rho_out = np.full((y.size, n_r), rr[k0])
    found_out = np.zeros((y.size, n_r), np.bool_)
    prof = np.empty(n_s)
    for i in range(y.size):
        for k in range(n_r):
            uy, ux = u[k, 1], u[k, 0]
            ok = True
            interior = True
            # (the samples lie on the segment between its ends: in the frame where they are)
            for end in (rr[0], rr[n_s - 1]):
                py, px = y[i] + uy * end, x[i] + ux * end
                ok = ok and py >= 0 and py <= rows - 1 and px >= 0 and px <= cols - 1
                interior = interior and py >= 0 and py < rows - 1 and px >= 0 and px < cols - 1
            if not ok:
                continue
            if interior and use_floors:
                # the cells of the search's samples: their corners' extremes are the ends'
                # (the coordinates are monotonic along the ray, rounding included)
                ya, yb = int(y[i] + uy * rr[k0]), int(y[i] + uy * rr[n_s - 1])
                xa, xb = int(x[i] + ux * rr[k0]), int(x[i] + ux * rr[n_s - 1])
                m = np.inf
                for by in range(min(ya, yb) // b, max(ya, yb) // b + 1):
                    for bx in range(min(xa, xb) // b, max(xa, xb) // b + 1):
                        m = min(m, floors[by, bx])
                if m >= 0.0 and m * (1.0 - 1e-12) > reach:
                    continue
            _sample_ray(img, y[i], x[i], uy, ux, rr, k0, n_s, interior, prof)
            jb = -1
            for j in range(k0, n_s):
                if prof[j] < reach:
                    jb = j - k0
                    break
            if jb <= 0:  # no fall below reach after the band's first sample
                continue
            _sample_ray(img, y[i], x[i], uy, ux, rr, 0, k0, interior, prof)
            p0, p1 = prof[k0 + jb - 1], prof[k0 + jb]
            frac = min(max((p0 - reach) / max(p0 - p1, 1e-12), 0.0), 1.0)
            rho = rr[k0 + jb - 1] + frac * step_q
            j_reach = min(max(int(np.rint((rho - rr[0]) / step_px)), 1), n_s - 1)
            for _ in range(passes):
                t = (rho - inset_px - rr[0]) / step_px
                kk = min(max(int(np.floor(t)), 0), n_s - 2)
                w = min(max(t - kk, 0.0), 1.0)
                a = prof[kk] * (1 - w) + prof[kk + 1] * w
                lev = max(gap + 0.5 * (a - gap), reach)
                last = -1
                for j in range(j_reach - 1, -1, -1):
                    if prof[j] >= lev:
                        last = j
                        break
                if last < 0:
                    ok = False
                    break
                kl = min(last, n_s - 2)
                p0, p1 = prof[kl], prof[kl + 1]
                frac = min(max((p0 - lev) / max(p0 - p1, 1e-12), 0.0), 1.0)
                rho = rr[kl] + frac * step_r
            rho_out[i, k] = rho
            found_out[i, k] = ok
    return rho_out, found_out


#: The last frame's block floors (:func:`_floors_for`): (a weak reference to it, its floors).
_FLOORS_CACHE: list[tuple[weakref.ref, NDArray[np.float64]]] = []
#: Rays of a call below which its floors are not worth finding (a frame's takes about as long
#: as 10^4 rays).
_FLOORS_MIN_RAYS = 10_000


def _floors_for(img: NDArray[np.float64], n_rays: int) -> NDArray[np.float64]:
    """The block floors (:func:`_block_floors`) of ``img`` for a call of ``n_rays`` rays in
    all: kept between calls for a read-only frame (the detector's smoothed frame,
    :func:`~shearseg.imaging.detect.circles._smoothed`, which every rule of a frame reads; a
    frame that can be written to may change between calls); none (empty) for a call of few
    rays on another frame."""
    if not img.flags.writeable:
        for ref, floors in _FLOORS_CACHE:
            if ref() is img:
                return floors
    if n_rays < _FLOORS_MIN_RAYS:
        return np.empty((0, 0))
    floors = _block_floors(img)
    if not img.flags.writeable:
        _FLOORS_CACHE[:] = [(weakref.ref(img), floors)]
    return floors


def _silhouette_edges_py(
    smooth: NDArray[np.floating], y_px: NDArray[np.float64], x_px: NDArray[np.float64],
    r_px: float, gap: float, reach: float, n_rays: int = 72, band_px: float = 2.0,
    step_px: float = 0.25, inset_px: float = 1.0,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """:func:`silhouette_edges` in numpy over (n, rays, samples) arrays: the readable
    reference of :func:`_edges_floored` (5-10 times slower)."""
    smooth, y, x = _check_centres(smooth, y_px, x_px, r_px)
    u = _directions(n_rays)
    rr = np.arange(r_px - band_px - inset_px - step_px, r_px + band_px + 1e-9, step_px)
    rows, cols = smooth.shape
    # a segment lies in the frame (convex) where both its ends do
    inside = np.ones((y.size, n_rays), bool)
    for end in (rr[0], rr[-1]):
        py, px = y[:, None] + u[:, 1] * end, x[:, None] + u[:, 0] * end
        inside &= (py >= 0) & (py <= rows - 1) & (px >= 0) & (px <= cols - 1)
    p = _ray_profiles(np.ascontiguousarray(smooth, np.float64), y, x, u, rr)
    # the search starts at r - band: the samples further in only give the ray's own level
    k0 = int(round((inset_px + step_px) / step_px))
    q, rq = p[..., k0:], rr[k0:]
    rho, found = _first_below(q, np.full(p.shape[:2], reach), rq)
    found &= inside
    j_reach = np.clip(np.round((rho - rr[0]) / step_px).astype(np.int64), 1, rr.size - 1)
    for _ in range(HALF_LEVEL_PASSES):
        # the ray's own half level: a blurred step is crossed there at the step, whatever its
        # height (a fixed level is crossed further out where the rim is brighter); the
        # crossing sought is the last one inward of where the ray reaches the gap (a fringe
        # just inside the rim may dip below the half level too)
        a = _level_at(p, rho - inset_px, rr, step_px)
        lev = np.maximum(gap + 0.5 * (a - gap), reach)
        rho, has = _last_above(p, lev, j_reach, rr)
        found &= has
    return rho, found


def valley_edges(
    smooth: NDArray[np.floating], y_px: NDArray[np.float64], x_px: NDArray[np.float64],
    r_px: float, reach: float, n_rays: int = 72, band_px: float = 2.0, step_px: float = 0.25,
    inset_px: float = 1.0, rho_start_px: NDArray[np.float64] | float | None = None,
    rays: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Silhouette radius along each ray that meets a *valley*: a touching neighbour, so that
    the ray dips between the two discs and rises again without reaching the gap.

    The edge is put where the ray crosses the level half-way between its own grey level
    ``inset_px`` inside the edge and the valley's floor (``VALLEY_PASSES`` passes, from
    ``rho_start_px``), the last crossing inward of the valley's floor. Two touching blurred
    discs fill the valley each with their own tail, so this crossing lies further in than a gap
    edge's half level, by an amount set by the blur (the same for every valley of a frame;
    :func:`silhouette_centres` reads it from the frame).

    Parameters
    ----------
    smooth, y_px, x_px, r_px, n_rays, band_px, step_px, inset_px
        As :func:`silhouette_edges`.
    reach : float
        Level below which a ray has reached the gap: a valley's floor stays above it, and its
        depth is at least half the ray's fall from its own level to it.
    rho_start_px : float or ndarray (n, n_rays), optional
        Where the edge is first assumed, px (default ``r_px``).
    rays : ndarray of bool (n, n_rays), optional
        The rays to read (default all): the others are not found.

    Returns
    -------
    rho_px : ndarray (n, n_rays)
        Edge radius, px (0 where ``found`` is False and the ray was not read; meaningless
        where it was).
    found : ndarray of bool (n, n_rays)
        The ray meets a valley whose floor lies within ``[r_px, r_px + band_px]``.
    """
    smooth, y, x, rr, sel, start = _valley_inputs(smooth, y_px, x_px, r_px, n_rays, band_px,
                                                  step_px, inset_px, rho_start_px, rays)
    lo = int(np.searchsorted(rr, r_px - 1e-9))
    hi = int(np.searchsorted(rr, r_px + band_px + 1e-9))
    m = max(int(round(VALLEY_WINDOW_PX / step_px)), 1)
    return _valley_kernel(smooth, y, x, _directions(n_rays), rr, sel, start, lo, hi, m,
                          float(reach), float(inset_px), float(step_px), VALLEY_PASSES,
                          VALLEY_RISE)


def _valley_inputs(smooth: NDArray[np.floating], y_px: NDArray[np.float64],
                   x_px: NDArray[np.float64], r_px: float, n_rays: int, band_px: float,
                   step_px: float, inset_px: float,
                   rho_start_px: NDArray[np.float64] | float | None,
                   rays: NDArray[np.bool_] | None) -> tuple:
    """The checked inputs of :func:`valley_edges`: the frame, the centres, the radii sampled
    (a px further out than :func:`silhouette_edges`'s: the valley must rise again), the rays
    to read (in the frame and asked for) and each one's starting edge."""
    smooth, y, x = _check_centres(smooth, y_px, x_px, r_px)
    rr = np.arange(r_px - band_px - inset_px - step_px, r_px + band_px + 1.0 + 1e-9, step_px)
    u = _directions(n_rays)
    rows, cols = smooth.shape
    sel = np.ones((y.size, n_rays), bool)
    for end in (rr[0], rr[-1]):
        py, px = y[:, None] + u[:, 1] * end, x[:, None] + u[:, 0] * end
        sel &= (py >= 0) & (py <= rows - 1) & (px >= 0) & (px <= cols - 1)
    if rays is not None:
        rays = np.asarray(rays, bool)
        if rays.shape != sel.shape:
            raise InputError(f"rays must be of shape {sel.shape} (beads, rays), got "
                             f"{rays.shape}")
        sel &= rays
    start = np.ascontiguousarray(np.broadcast_to(np.asarray(
        r_px if rho_start_px is None else rho_start_px, np.float64), sel.shape))
    return np.ascontiguousarray(smooth, np.float64), y, x, rr, sel, start


@numba.njit(cache=True, nogil=True)
def _valley_kernel(img: NDArray[np.float64], y: NDArray[np.float64], x: NDArray[np.float64],
                   u: NDArray[np.float64], rr: NDArray[np.float64], sel: NDArray[np.bool_],
                   start: NDArray[np.float64], lo: int, hi: int, m: int, reach: float,
                   inset_px: float, step_px: float, passes: int, rise: float
                   ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """:func:`_valley_edges_py` ray by ray, compiled, with the same operations in the same
    order (each ray's profile as :func:`_ray_profiles`, its floor, its half-level passes as
    :func:`_last_above`), so the same ``found`` and, where found, the same ``rho``; only the
    rays of ``sel`` are sampled."""
    rows, cols = img.shape
    n_s = rr.size
    n_r = u.shape[0]
    step_r = rr[1] - rr[0]
    rho_out = np.zeros((y.size, n_r))
    found_out = np.zeros((y.size, n_r), np.bool_)
    prof = np.empty(n_s)
    for i in range(y.size):
        for k in range(n_r):
            if not sel[i, k]:
                continue
            uy, ux = u[k, 1], u[k, 0]
            interior = True
            for end in (rr[0], rr[n_s - 1]):
                py, px = y[i] + uy * end, x[i] + ux * end
                interior = interior and py >= 0 and py < rows - 1 and px >= 0 and px < cols - 1
            _sample_ray(img, y[i], x[i], uy, ux, rr, 0, n_s, interior, prof)
            # the floor: the first sample of [lo, hi) no higher than the next m, else the
            # lowest of them (the first such)
            j = -1
            for jj in range(lo, hi):
                ahead = prof[jj + 1]
                for q in range(jj + 2, jj + 1 + m):
                    ahead = min(ahead, prof[q])
                if prof[jj] <= ahead:
                    j = jj
                    break
            if j < 0:
                j = lo
                for jj in range(lo + 1, hi):
                    if prof[jj] < prof[j]:
                        j = jj
            floor = prof[j]
            after = -np.inf
            for jj in range(j + 1, n_s):
                after = max(after, prof[jj])
            rho = start[i, k]
            ok = floor >= reach
            a = floor
            for _ in range(passes):
                t = (rho - inset_px - rr[0]) / step_px
                kk = min(max(int(np.floor(t)), 0), n_s - 2)
                w = min(max(t - kk, 0.0), 1.0)
                a = prof[kk] * (1 - w) + prof[kk + 1] * w
                lev = 0.5 * (a + floor)
                last = -1
                for jj in range(j - 1, -1, -1):
                    if prof[jj] >= lev:
                        last = jj
                        break
                ok = ok and last >= 0
                kl = min(last if last >= 0 else n_s - 1, n_s - 2)
                p0, p1 = prof[kl], prof[kl + 1]
                frac = min(max((p0 - lev) / max(p0 - p1, 1e-12), 0.0), 1.0)
                rho = rr[kl] + frac * step_r
            ok = ok and floor < a - 0.5 * (a - reach) and after - floor > rise * (a - floor)
            rho_out[i, k] = rho
            found_out[i, k] = ok
    return rho_out, found_out


def _valley_edges_py(
    smooth: NDArray[np.floating], y_px: NDArray[np.float64], x_px: NDArray[np.float64],
    r_px: float, reach: float, n_rays: int = 72, band_px: float = 2.0, step_px: float = 0.25,
    inset_px: float = 1.0, rho_start_px: NDArray[np.float64] | float | None = None,
    rays: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """:func:`valley_edges` in numpy over (rays, samples) arrays: the readable reference of
    :func:`_valley_kernel`."""
    smooth, y, x, rr, sel, start = _valley_inputs(smooth, y_px, x_px, r_px, n_rays, band_px,
                                                  step_px, inset_px, rho_start_px, rays)
    p = _ray_profiles_py(smooth, y, x, _directions(n_rays), rr)[sel]
    # the valley's floor: the first sample within [r, r + band] that is the lowest of the
    # next VALLEY_WINDOW_PX (the neighbour's face beyond it may hold fringes darker still)
    lo = int(np.searchsorted(rr, r_px - 1e-9))
    hi = int(np.searchsorted(rr, r_px + band_px + 1e-9))
    m = max(int(round(VALLEY_WINDOW_PX / step_px)), 1)
    ahead = np.lib.stride_tricks.sliding_window_view(p[..., lo + 1:hi + m], m, axis=-1).min(-1)
    is_min = p[..., lo:hi] <= ahead[..., :hi - lo]
    j = lo + np.where(is_min.any(axis=-1), np.argmax(is_min, axis=-1),
                      np.argmin(p[..., lo:hi], axis=-1))
    floor = np.take_along_axis(p, j[..., None], axis=-1)[..., 0]
    idx = np.arange(rr.size)
    after = np.where(idx > j[..., None], p, -np.inf).max(axis=-1)
    rho = start[sel].copy()
    found = floor >= reach
    a = floor
    for _ in range(VALLEY_PASSES):
        a = _level_at(p, rho - inset_px, rr, step_px)
        rho, has = _last_above(p, 0.5 * (a + floor), j, rr)
        found &= has
    found &= (floor < a - 0.5 * (a - reach)) & (after - floor > VALLEY_RISE * (a - floor))
    rho_out = np.zeros(sel.shape)
    found_out = np.zeros(sel.shape, bool)
    rho_out[sel], found_out[sel] = rho, found
    return rho_out, found_out


def gap_inside(smooth: NDArray[np.floating], y_px: NDArray[np.float64],
               x_px: NDArray[np.float64], r_px: float, reach: float, inset_px: float,
               n_rays: int = 72) -> NDArray[np.float64]:
    """Fraction of each circle's inside that is gap: of the samples in the frame every 1 px
    along ``n_rays`` rays from 1 px out to ``r_px - inset_px``, those below ``reach``.

    A disc's face stands above the gap everywhere (module docstring), so a circle with gap
    inside is no disc (:meth:`Detector._large_on_silhouette
    <shearseg.imaging.detect.detector.Detector._large_on_silhouette>`).

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The frame, smoothed (``SMOOTH_SIGMA_PX``).
    y_px, x_px : ndarray (n,)
        The circles' centres, px.
    r_px : float
        Their radius, px.
    reach : float
        Grey level below which a sample is gap (:attr:`SilhouetteLevels.reach`).
    inset_px : float
        The samples stop this far inside the circle, px.
    n_rays : int
        Rays, evenly spaced from the +x axis towards +y.

    Returns
    -------
    ndarray (n,)
        The fraction (0 where no sample lies in the frame).
    """
    smooth, y, x = _check_centres(smooth, y_px, x_px, r_px)
    if not np.isfinite(inset_px):
        raise InputError(f"inset_px = {inset_px!r} must be finite (px)")
    rr = np.arange(1.0, r_px - inset_px + 1e-9, 1.0)
    return _gap_inside_kernel(np.ascontiguousarray(smooth, np.float64), y, x,
                              _directions(n_rays), rr, float(reach))


@numba.njit(cache=True, nogil=True)
def _gap_inside_kernel(img: NDArray[np.float64], y: NDArray[np.float64],
                       x: NDArray[np.float64], u: NDArray[np.float64], rr: NDArray[np.float64],
                       reach: float) -> NDArray[np.float64]:
    """:func:`_gap_inside_py`, compiled: each sample as :func:`_ray_profiles`'s."""
    rows, cols = img.shape
    out = np.zeros(y.size)
    prof = np.empty(rr.size)
    for i in range(y.size):
        n_in, n_low = 0, 0
        for k in range(u.shape[0]):
            uy, ux = u[k, 1], u[k, 0]
            for j in range(rr.size):
                py, px = y[i] + uy * rr[j], x[i] + ux * rr[j]
                if not (py >= 0 and py <= rows - 1 and px >= 0 and px <= cols - 1):
                    continue
                n_in += 1
                _sample_ray(img, y[i], x[i], uy, ux, rr, j, j + 1, False, prof)
                if prof[j] < reach:
                    n_low += 1
        out[i] = n_low / max(n_in, 1)
    return out


def _gap_inside_py(smooth: NDArray[np.floating], y: NDArray[np.float64],
                   x: NDArray[np.float64], r_px: float, reach: float, inset_px: float,
                   n_rays: int = 72) -> NDArray[np.float64]:
    """:func:`gap_inside` with scipy over (n, rays, samples) arrays: the readable reference
    of :func:`_gap_inside_kernel` (as :func:`Detector._silhouette_circle
    <shearseg.imaging.detect.detector._silhouette_circle>` computes it)."""
    th = 2 * np.pi * np.arange(n_rays) / n_rays
    rr = np.arange(1.0, r_px - inset_px + 1e-9, 1.0)
    py = y[:, None, None] + np.sin(th)[None, :, None] * rr
    px = x[:, None, None] + np.cos(th)[None, :, None] * rr
    rows, cols = smooth.shape
    inside = (py >= 0) & (py <= rows - 1) & (px >= 0) & (px <= cols - 1)
    low = ndimage.map_coordinates(smooth, [py, px], order=1, mode="nearest") < reach
    return (low & inside).sum(axis=(1, 2)) / np.maximum(inside.sum(axis=(1, 2)), 1)


def _edges_reference(smooth: NDArray[np.floating], y: float, x: float, r_px: float, gap: float,
                     reach: float, n_rays: int = 72, band_px: float = 2.0, step_px: float = 0.25,
                     inset_px: float = 1.0) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """:func:`silhouette_edges` for one centre, ray by ray (the readable reference)."""
    rows, cols = smooth.shape
    rr = np.arange(r_px - band_px - inset_px - step_px, r_px + band_px + 1e-9, step_px)
    k0 = int(round((inset_px + step_px) / step_px))
    rho = np.zeros(n_rays)
    found = np.zeros(n_rays, bool)

    def sample(yy: float, xx: float) -> float:
        return float(ndimage.map_coordinates(smooth, [[yy], [xx]], order=1, mode="nearest")[0])

    def first_below(prof: list[float], lev: float) -> float | None:
        for j in range(k0 + 1, rr.size):
            if prof[j] < lev:
                p0, p1 = prof[j - 1], prof[j]
                if p0 < lev:  # below from the band's first sample: no crossing
                    return None
                return float(rr[j - 1] + (p0 - lev) / max(p0 - p1, 1e-12) * step_px)
        return None

    for k in range(n_rays):
        th = 2 * np.pi * k / n_rays
        c, s = np.cos(th), np.sin(th)
        ys, xs = y + s * rr, x + c * rr
        if ys.min() < 0 or ys.max() > rows - 1 or xs.min() < 0 or xs.max() > cols - 1:
            continue
        prof = [sample(a, b) for a, b in zip(ys, xs, strict=True)]
        edge = first_below(prof, reach)
        if edge is None:
            continue
        j_reach = min(max(int(round((edge - rr[0]) / step_px)), 1), rr.size - 1)
        for _ in range(HALF_LEVEL_PASSES):
            a = float(np.interp(edge - inset_px, rr, prof))  # the profile's, between samples
            lev = max(gap + 0.5 * (a - gap), reach)
            last = [j for j in range(j_reach) if prof[j] >= lev]
            if not last:
                edge = None
                break
            j = min(last[-1], rr.size - 2)
            edge = float(rr[j] + min(max((prof[j] - lev) / max(prof[j] - prof[j + 1], 1e-12),
                                         0.0), 1.0) * step_px)
        if edge is not None:
            rho[k], found[k] = edge, True
    return rho, found


def fit_shifts(rho_px: NDArray[np.float64], found: NDArray[np.bool_], r_px: float | NDArray,
               prior_rays: float = 3.0, n_iter: int = 6, min_scale_px: float = 0.15
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Shift of each centre that puts a circle of radius ``r_px`` through its edges (step 3).

    Parameters
    ----------
    rho_px, found : ndarray (n, n_rays)
        Edge radii along evenly spaced rays, px, and which are found (:func:`silhouette_edges`).
    r_px : float or ndarray (n,)
        The circle's radius, px.
    prior_rays : float
        Weight of the current centre, in rays (``lambda``).
    n_iter : int
        Reweighting passes (Tukey's biweight, 4.685 robust deviations).
    min_scale_px : float
        Least robust deviation of the rays, px (the edges' own scatter on clean discs).

    Returns
    -------
    dy_px, dx_px : ndarray (n,)
        Shifts, px (0 where no ray is found).
    weight : ndarray (n,)
        Sum of the rays' final weights (the rays the fit stands on).
    """
    rho = np.asarray(rho_px, np.float64)
    ok = np.asarray(found, bool)
    if rho.ndim != 2 or ok.shape != rho.shape:
        raise InputError(f"rho_px and found must be 2-D of one shape (beads, rays), got "
                         f"{rho.shape} and {ok.shape}")
    if not prior_rays >= 0:
        raise InputError(f"prior_rays = {prior_rays!r}: the prior's weight must be >= 0 (rays)")
    if not np.isfinite(rho[ok]).all():
        raise InputError("rho_px must be finite on the rays found")
    n, k = rho.shape
    r = np.ascontiguousarray(np.broadcast_to(np.asarray(r_px, np.float64), (n,)))
    dy, dx, wsum = _fit_kernel(np.ascontiguousarray(rho), np.ascontiguousarray(ok), r,
                               _directions(k), max(float(prior_rays), 1e-9), int(n_iter),
                               float(min_scale_px))
    return dy, dx, wsum


@numba.njit(cache=True, nogil=True)
def _fit_kernel(rho: NDArray[np.float64], ok: NDArray[np.bool_], r: NDArray[np.float64],
                u: NDArray[np.float64], prior: float, n_iter: int, min_scale_px: float
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """:func:`_fit_shifts_py` bead by bead, compiled, over its rays found only (the others
    weigh 0), the median by selection and the 2 x 2 normal equations by LU with partial
    pivoting (as LAPACK's ``gesv``): equal to it to rounding."""
    n, k = rho.shape
    dy_out, dx_out, w_out = np.zeros(n), np.zeros(n), np.zeros(n)
    res0, res, w, v = np.empty(k), np.empty(k), np.empty(k), np.empty(k)
    ux, uy = np.empty(k), np.empty(k)
    for i in range(n):
        m = 0
        for j in range(k):
            if ok[i, j]:
                res0[m] = rho[i, j] - r[i]
                res[m] = res0[m]
                ux[m], uy[m] = u[j, 0], u[j, 1]
                w[m] = 1.0
                m += 1
        dcx, dcy = 0.0, 0.0
        for _ in range(n_iter):
            for j in range(m):
                v[j] = abs(res[j])
            if m > 0:
                lo = _select(v, m, (m - 1) // 2)
                hi = lo
                if m % 2 == 0:  # the next order statistic: the least of those above
                    hi = v[m // 2]
                    for j in range(m // 2 + 1, m):
                        hi = min(hi, v[j])
                med = 0.5 * (lo + hi)
            else:
                med = 1.0
            scale = max(1.4826 * med, min_scale_px)
            a00, a01, a11, b0, b1 = prior, 0.0, prior, 0.0, 0.0
            for j in range(m):
                t = min(max(res[j] / (4.685 * scale), -1.0), 1.0)
                q = 1 - t * t
                w[j] = q * q
                a00 += w[j] * ux[j] * ux[j]
                a01 += w[j] * ux[j] * uy[j]
                a11 += w[j] * uy[j] * uy[j]
                b0 += w[j] * res0[j] * ux[j]
                b1 += w[j] * res0[j] * uy[j]
            if abs(a01) > abs(a00):  # pivot on the larger of the first column
                lf = a00 / a01
                x1 = (b0 - lf * b1) / (a01 - lf * a11)
                dcx, dcy = (b1 - a11 * x1) / a01, x1
            else:
                lf = a01 / a00
                x1 = (b1 - lf * b0) / (a11 - lf * a01)
                dcx, dcy = (b0 - a01 * x1) / a00, x1
            for j in range(m):
                res[j] = res0[j] - (dcx * ux[j] + dcy * uy[j])
        dx_out[i], dy_out[i] = dcx, dcy
        ws = 0.0
        for j in range(m):
            ws += w[j]
        w_out[i] = ws
    return dy_out, dx_out, w_out


def _fit_shifts_py(rho: NDArray[np.float64], ok: NDArray[np.bool_], r_px: float | NDArray,
                   prior_rays: float = 3.0, n_iter: int = 6, min_scale_px: float = 0.15
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """:func:`fit_shifts` in numpy over all beads at once: the readable reference of
    :func:`_fit_kernel`."""
    n, k = rho.shape
    u = _directions(k)
    r = np.broadcast_to(np.asarray(r_px, np.float64), (n,))
    res0 = np.where(ok, rho - r[:, None], 0.0)
    w0 = ok.astype(np.float64)
    w = w0.copy()
    dc = np.zeros((n, 2))
    uu = np.einsum("ki,kj->kij", u, u)
    res = res0
    for _ in range(n_iter):
        # the weights of the residuals about the current centre first (not about a plain
        # least-squares fit, which a neighbour's rays would already have pulled)
        scale = np.maximum(1.4826 * _masked_median(np.abs(res), ok), min_scale_px)
        t = np.clip(res / (4.685 * scale[:, None]), -1.0, 1.0)
        w = w0 * (1 - t**2) ** 2
        # (a bead with no ray found and no prior stays put rather than being singular)
        a = np.einsum("nk,kij->nij", w, uu) + max(prior_rays, 1e-9) * np.eye(2)
        b = np.einsum("nk,ki->ni", w * res0, u)
        dc = np.linalg.solve(a, b[..., None])[..., 0]
        res = res0 - dc @ u.T
    return dc[:, 1], dc[:, 0], w.sum(axis=1)


def _masked_median(v: NDArray[np.float64], ok: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Median of each row of ``v`` over its entries where ``ok`` (1 where there are none)."""
    m = ok.sum(axis=1)
    srt = np.sort(np.where(ok, v, np.inf), axis=1)
    lo = np.take_along_axis(srt, np.maximum((m - 1) // 2, 0)[:, None], axis=1)[:, 0]
    hi = np.take_along_axis(srt, np.maximum(m // 2, 0)[:, None], axis=1)[:, 0]
    return np.where(m > 0, 0.5 * (np.where(m > 0, lo, 0.0) + np.where(m > 0, hi, 0.0)), 1.0)


def silhouette_centres(
    img: NDArray[np.floating], y_px: NDArray[np.float64], x_px: NDArray[np.float64],
    r_px: float, levels: SilhouetteLevels, n_rays: int | None = None, n_pass: int = 3,
    prior_rays: float = 3.0, band_px: float = 2.0, max_shift_px: float = 1.5,
    smooth: NDArray[np.floating] | None = None, valleys: bool = True,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Centres of beads of one size re-centred on their silhouette (module docstring).

    Parameters
    ----------
    img : ndarray (rows, cols)
        The frame (bright beads on a dark gap).
    y_px, x_px : ndarray (n,)
        Current centres, px.
    r_px : float
        Nominal radius, px.
    levels : SilhouetteLevels
        The frame's levels (:func:`silhouette_levels`); not usable: the centres are returned.
    n_rays, n_pass, prior_rays, band_px
        As :func:`silhouette_edges` and :func:`fit_shifts`; ``n_pass`` edge-and-fit passes;
        ``n_rays`` None: one ray per ``RAY_SPACING_PX`` of the outline (:func:`rays_for`).
    max_shift_px : float
        A bead whose centre would move further than this keeps its centre, px.
    smooth : ndarray, optional
        The frame already smoothed by ``SMOOTH_SIGMA_PX`` (shared between sizes).
    valleys : bool
        Whether the valleys between touching discs join the gap edges (step 4).

    Returns
    -------
    y_px, x_px : ndarray (n,)
        New centres, px.
    n_found : ndarray of int (n,)
        Rays found at the last pass (0: kept).

    Examples
    --------
    >>> yy, xx = np.mgrid[0:60, 0:60]
    >>> img = np.where(np.hypot(yy - 30.3, xx - 29.6) <= 15, 0.4, 0.05)
    >>> img = ndimage.gaussian_filter(img, 0.8)
    >>> lev = SilhouetteLevels(0.05, 0.4, 0.4)
    >>> y, x, n = silhouette_centres(img, np.array([31.0]), np.array([29.0]), 15.0, lev)
    >>> print(f"{y[0]:.1f} {x[0]:.1f} {n[0]}")
    30.3 29.6 96
    """
    img, y0, x0 = _check_centres(img, y_px, x_px, r_px)
    n_found = np.zeros(y0.size, np.int64)
    if y0.size == 0 or not levels.usable:
        return y0.copy(), x0.copy(), n_found
    if smooth is None:
        smooth = ndimage.gaussian_filter(img, SMOOTH_SIGMA_PX)
    if n_rays is None:
        n_rays = rays_for(r_px)
    y, x = y0.copy(), x0.copy()
    radius = None
    for _ in range(n_pass):
        rho, found = silhouette_edges(smooth, y, x, r_px, levels.gap, levels.reach, n_rays,
                                      band_px)
        if radius is None:
            radius = _frame_radius(rho, found, r_px)
        dy, dx, _ = fit_shifts(rho, found, radius, prior_rays)
        if valleys:
            rv, fv = valley_edges(smooth, y, x, r_px, levels.reach, n_rays, band_px,
                                  rho_start_px=radius, rays=~found)
            offset = _valley_offset(rv, fv, found, radius, dy, dx)
            if offset is not None:
                rho = np.where(fv, rv - offset, rho)
                found = found | fv
                dy, dx, _ = fit_shifts(rho, found, radius, prior_rays)
        y, x = y + dy, x + dx
        n_found = found.sum(axis=1)
    far = np.hypot(y - y0, x - x0) > max_shift_px
    n_found[far] = 0
    return np.where(far, y0, y), np.where(far, x0, x), n_found


def _frame_radius(rho: NDArray[np.float64], found: NDArray[np.bool_], r_px: float) -> float:
    """The silhouette radius of a size in this frame, px: the median over the beads with at
    least ``RADIUS_MIN_RAYS`` of their rays found of each one's free circle fit (radius and
    centre, least squares); ``r_px`` where fewer than 3 beads are."""
    u = _directions(rho.shape[1])
    radii = []
    for rk, ok in zip(rho, found, strict=True):
        if ok.mean() < RADIUS_MIN_RAYS:
            continue
        a = np.column_stack([np.ones(int(ok.sum())), u[ok]])
        radii.append(np.linalg.lstsq(a, rk[ok], rcond=None)[0][0])
    return float(np.median(radii)) if len(radii) >= 3 else float(r_px)


def _valley_offset(rho_v: NDArray[np.float64], found_v: NDArray[np.bool_],
                   found: NDArray[np.bool_], radius_px: float, dy_px: NDArray[np.float64],
                   dx_px: NDArray[np.float64]) -> float | None:
    """How far a valley's edge (:func:`valley_edges`) lies outside the frame's gap-edge
    circle, px: the median over the valleys of the beads with at least a quarter of their rays
    on the gap of their distance from that bead's circle fitted to its gap edges alone
    (centre shifted by ``dy_px, dx_px``); None where fewer than ``VALLEY_MIN_RAYS`` are."""
    u = _directions(rho_v.shape[1])
    sure = found.mean(axis=1) >= 0.25
    res = rho_v - radius_px - dx_px[:, None] * u[:, 0] - dy_px[:, None] * u[:, 1]
    vals = res[found_v & sure[:, None]]
    return float(np.median(vals)) if vals.size >= VALLEY_MIN_RAYS else None
