r"""Centres of touching front discs fitted jointly with their contacts.

Where the faces differ from bead to bead (photoelastic fringes without point symmetry), each
disc's centre comes from its silhouette (:mod:`~shearseg.imaging.detect.silhouette`), and a
front disc in a packing shows the gap on a third of its rim only: its neighbours hide the
rest. The error of such a centre is largest along the direction its few gap rays do not
constrain (the weakest quarter of render3d's small front discs by that constraint: 0.41 px
RMS, the rest 0.29-0.32). Yet the neighbours that hide the rim say where it is: the front
layer lies against the window, so two front discs that touch are exactly ``r_i + r_j``
apart, whatever their fringes, and the pair's axis is often the direction each of them sees
worst.

The fit, for the beads of one frame (both sizes), minimises

.. math::

    \sum_i (c_i - c_i^0)^T M_i (c_i - c_i^0)
    + \sum_{(i, j)} w_{ij} (|c_i - c_j| - r_i - r_j)^2 / s_c^2

over the centres ``c``, where ``c^0`` are the current centres, ``M_i`` the information of
disc ``i``'s own rim (:func:`rim_information`: the outer products of the directions of the
rays that found its edge, gap or valley, plus a prior of ``prior_rays`` rays, over the ray
scatter squared), and the pairs those whose current distance is below ``r_i + r_j +
tol_px``: touching, or nearly (the detections of touching pairs scatter by 0.33 px about
``r_i + r_j`` in render3d's photoelastic_contacts frames, unbiased, and 86-92 % of the small
pairs found within 0.5 px of touching touch). ``w_ij`` is Tukey's biweight of the pair's
residual with the cut ``cut_px`` at the current step (Gauss-Newton, iteratively reweighted), so
that a pair read further than the cut from touching, or a detection that is far off, drops
out; a pair within the cut is pulled to touching. A disc that would move
further than ``max_move_px`` keeps its centre; discs marked ``fixed`` (centres known better,
e.g. on their faces' point symmetry) are held.

Measured (offline, on the final detections of the start code, 3 frames of packing 10-12):
small discs within 1 px 0.324 -> 0.287 px RMS, large 0.211 -> 0.195; with the truly touching
pairs only (an oracle) 0.273.

Units: pixels; the centre of the top-left pixel is ``(0, 0)``, ``y`` along rows.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.linalg import spsolve
from scipy.spatial import cKDTree

from .silhouette import (
    SilhouetteLevels,
    _directions,
    _frame_radius,
    rays_for,
    silhouette_edges,
    valley_edges,
)

__all__ = ["rim_information", "contact_centres", "RAY_SD_PX", "CONTACT_SD_PX", "TOL_PX",
           "CUT_PX", "MAX_MOVE_PX", "PRIOR_RAYS"]

#: Scatter of one ray's edge, px (render3d small front discs: 0.4-0.6 about their circle).
RAY_SD_PX = 0.6
#: Scatter allowed of a touching pair's distance about ``r_i + r_j``, px.
CONTACT_SD_PX = 0.1
#: Pairs closer than ``r_i + r_j + TOL_PX`` are taken as touching, px.
TOL_PX = 0.8
#: Tukey cut of a pair's residual, px: a pair further from touching drops out.
CUT_PX = 0.8
#: A disc that the fit would move further than this keeps its centre, px.
MAX_MOVE_PX = 1.0
#: Prior on a disc's own centre, in rays.
PRIOR_RAYS = 3.0
_ITERATIONS = 4


def rim_information(
    smooth: NDArray[np.floating], y_px: NDArray[np.float64], x_px: NDArray[np.float64],
    r_px: float, levels: SilhouetteLevels, ray_sd_px: float = RAY_SD_PX,
    prior_rays: float = PRIOR_RAYS, band_px: float = 2.0,
) -> NDArray[np.float64]:
    """Information (inverse covariance, px^-2) of each disc's centre from its own rim.

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The frame, smoothed as the silhouette rules read it.
    y_px, x_px : ndarray (n,)
        Centres, px.
    r_px : float
        The discs' radius, px.
    levels : SilhouetteLevels
        The frame's silhouette levels.
    ray_sd_px : float
        Scatter of one ray's edge, px.
    prior_rays : float
        Rays' worth of information in every direction (the silhouette fit's prior).
    band_px : float
        The edge is sought within ``r_px +- band_px``, px.

    Returns
    -------
    ndarray (n, 2, 2)
        ``(sum_k u_k u_k^T + prior_rays I) / ray_sd_px^2`` over the rays that found the gap
        or a valley, ``u = (x, y)`` their directions.
    """
    y = np.asarray(y_px, np.float64)
    x = np.asarray(x_px, np.float64)
    out = np.zeros((y.size, 2, 2))
    if y.size == 0:
        return out
    n_rays = rays_for(r_px)
    rho, found = silhouette_edges(smooth, y, x, r_px, levels.gap, levels.reach, n_rays, band_px)
    radius = _frame_radius(rho, found, r_px)
    _, fv = valley_edges(smooth, y, x, r_px, levels.reach, n_rays, band_px,
                         rho_start_px=radius, rays=~found)
    u = _directions(n_rays)
    seen = (found | fv).astype(np.float64)
    out = np.einsum("nk,ka,kb->nab", seen, u, u)
    out += prior_rays * np.eye(2)
    return out / ray_sd_px ** 2


def contact_centres(
    x_px: NDArray[np.float64], y_px: NDArray[np.float64], r_px: NDArray[np.float64],
    info: NDArray[np.float64], fixed: NDArray[np.bool_] | None = None,
    tol_px: float = TOL_PX, contact_sd_px: float = CONTACT_SD_PX, cut_px: float = CUT_PX,
    max_move_px: float = MAX_MOVE_PX,
) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """Centres moved to agree with their own rims and with their contacts (module docstring).

    Parameters
    ----------
    x_px, y_px : ndarray (n,)
        Current centres, px.
    r_px : ndarray (n,)
        Radii, px.
    info : ndarray (n, 2, 2)
        Each centre's information, px^-2, in ``(x, y)`` (:func:`rim_information`).
    fixed : ndarray of bool (n,), optional
        Centres held where they are.
    tol_px, contact_sd_px, cut_px, max_move_px : float
        Pairs closer than ``r_i + r_j + tol_px`` are contacts; the contact's scatter; the
        Tukey cut of its residual; the largest move, px.

    Returns
    -------
    x_px, y_px : ndarray (n,)
        New centres, px.
    n_pairs : int
        Contacts used at the last step (weight above 0).

    Examples
    --------
    >>> info = np.tile(np.eye(2) * 10.0, (2, 1, 1))
    >>> x, y, n = contact_centres(np.array([0.0, 29.6]), np.array([0.0, 0.0]),
    ...                           np.array([15.0, 15.0]), info)
    >>> print(f"{x[1] - x[0]:.2f} {n}")
    29.98 1
    """
    x0 = np.asarray(x_px, np.float64)
    y0 = np.asarray(y_px, np.float64)
    r = np.asarray(r_px, np.float64)
    n = x0.size
    c0 = np.stack([x0, y0], axis=1)
    if n < 2:
        return x0.copy(), y0.copy(), 0
    held = np.zeros(n, bool) if fixed is None else np.asarray(fixed, bool)
    pairs = np.array(sorted(cKDTree(c0).query_pairs(2 * r.max() + tol_px)), np.int64)
    if pairs.size == 0:
        return x0.copy(), y0.copy(), 0
    i, j = pairs[:, 0], pairs[:, 1]
    near = np.hypot(*(c0[i] - c0[j]).T) < r[i] + r[j] + tol_px
    i, j = i[near], j[near]
    if i.size == 0:
        return x0.copy(), y0.copy(), 0
    # held centres: an information that no contact can outweigh
    m = np.where(held[:, None, None], 1e9 * np.eye(2), info)
    c = c0.copy()
    used = 0
    for _ in range(_ITERATIONS):
        dv = c[i] - c[j]
        dist = np.hypot(dv[:, 0], dv[:, 1])
        u = dv / np.maximum(dist, 1e-9)[:, None]
        res = dist - r[i] - r[j]
        t = res / cut_px
        w = np.where(np.abs(t) < 1, (1 - t * t) ** 2, 0.0) / contact_sd_px ** 2
        used = int(np.count_nonzero(w))
        # normal equations: the discs' own 2x2 blocks, then each pair's 4x4 block
        bi = np.arange(n)
        rr = np.concatenate([2 * bi, 2 * bi, 2 * bi + 1, 2 * bi + 1])
        cc = np.concatenate([2 * bi, 2 * bi + 1, 2 * bi, 2 * bi + 1])
        vv = np.concatenate([m[:, 0, 0], m[:, 0, 1], m[:, 1, 0], m[:, 1, 1]])
        idx = np.stack([2 * i, 2 * i + 1, 2 * j, 2 * j + 1], axis=1)
        jac = np.concatenate([u, -u], axis=1)
        blk = w[:, None, None] * jac[:, :, None] * jac[:, None, :]
        rr = np.concatenate([rr, np.repeat(idx, 4, axis=1).ravel()])
        cc = np.concatenate([cc, np.tile(idx, (1, 4)).ravel()])
        vv = np.concatenate([vv, blk.ravel()])
        hess = coo_matrix((vv, (rr, cc)), shape=(2 * n, 2 * n)).tocsr()
        grad = np.einsum("nab,nb->na", m, c - c0).ravel()
        np.add.at(grad, idx.ravel(), (w * res)[:, None].repeat(4, axis=1).ravel() * jac.ravel())
        c = c + spsolve(hess, -grad).reshape(n, 2)
    far = (np.hypot(*(c - c0).T) > max_move_px) | held
    c[far] = c0[far]
    return c[:, 0].copy(), c[:, 1].copy(), used
