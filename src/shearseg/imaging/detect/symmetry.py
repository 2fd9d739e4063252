"""Centres of fringed discs from the point symmetry of their faces.

Every estimate of a photoelastic disc's centre from its silhouette (:mod:`.silhouette`,
:mod:`.recentre`) reads the rim, and the rim is biased by the fringes that reach it: a ray's
edge moves with the rim's brightness there (render3d photoelastic, 3 frames, at the true
centres: edges 0.14 px out of the frame's radius on the brightest rims, 0.77 px on the
dimmest), and the gap shows on a part of the rim only (most front discs have 30-50 % of their
rays on the gap). The fit's fixed point lies off the centre: started from the true centres the
silhouette fit ends 0.18 px RMS from them after one pass, 0.28 after three and 0.32 after six,
and every variant of it tried (other edge estimators, a rim-level correction learned from the
frame, rays with a bright outside dropped, the local background's half level, opposite rays
preferred) errs in the same direction as the others (their errors correlate at 0.84-0.89).

The face carries information that the rim does not. A disc loaded at two opposite contacts
(diametral compression), and every disc of render3d, whose fringes are a function of
``rho^2`` and ``cos 2 (theta - phi)``, has isochromatics that are point symmetric about its
centre: the face at ``c + v`` equals the face at ``c - v``. So the centre is the point that
minimises the symmetry cost (:func:`symmetry_cost`)

``C(c) = sum_v (I(c + v) - I(c - v))^2 / sum_v ((I(c + v) - m_+)^2 + (I(c - v) - m_-)^2)``

over the offsets ``v`` of a half-disc of radius ``FACE_FRACTION r`` (the whole disc;
``m_+-`` the means of the two halves): 0 for a face point symmetric about ``c``, about 1
for two halves that do not match. It is minimised by Gauss-Newton steps on the numerator
(:func:`symmetric_centres`).
A disc whose fringes are not point symmetric (three or more contacts of different forces,
a face cut by a disc in front) keeps its centre: the move is taken only where the cost ends
at most ``MAX_COST``, the move is at most ``max_move_px`` and the half-disc lies inside the
frame. Render3d photoelastic, 3 frames, the small discs found within 2 px of their truth:
0.316 px RMS from the silhouette, 0.037 px from the symmetry (cost 0.004-0.02 on all but
one).

Units: pixels; the centre of the top-left pixel is ``(0, 0)``, ``y`` along rows.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from ...errors import InputError

__all__ = ["MAX_COST", "symmetric_centres", "symmetric_nearby", "symmetry_cost"]

#: Radius of the face read, of the disc's radius: the whole disc, its rim's inner fall
#: included, which is point symmetric about the centre whatever the fringes. With 0.85
#: (the face alone) render3d photoelastic's small RMS was 0.028-0.031 px on all nine sets, but
#: discs loaded from one side, whose fringes look like rings about a point off the centre
#: (tests/test_detect_silhouette.py), were moved there: 0.85 px RMS against 0.05. With 1.0:
#: 0.068-0.090 px, packing 40-42 0.286 (one disc left 2+ px off), that test 0.05.
FACE_FRACTION = 1.0
#: The largest symmetry cost at which a disc is moved: its two halves agree on 90 % of
#: their variance (render3d photoelastic's discs end at 0.004-0.02; halves that do not
#: match score about 1).
MAX_COST = 0.1
#: Gauss-Newton steps.
N_STEPS = 6
#: Farthest move, px.
MAX_MOVE_PX = 3.5
#: Half-width of the grid searched about a disc whose steps end asymmetric, px.
WIDE_PX = 3.0
#: A bead closer than this to where a disc would move (of the radius) is that disc, found.
SAME_DISC_FRACTION = 0.5
#: Half-width of the grid searched by :func:`symmetric_nearby`, of the disc's diameter (a
#: detection on a disc behind, beside the front disc hiding part of it, lies 4-9 px from the
#: front disc's centre at d = 30 px).
NEARBY_FRACTION = 0.3


def _half_disc(r_px: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The offsets ``(vy, vx)`` of the pixels of a half-disc of radius ``FACE_FRACTION r_px``
    (one of each pair ``v``, ``-v``; the centre left out), px."""
    h = int(FACE_FRACTION * r_px)
    dy, dx = np.mgrid[-h:h + 1, -h:h + 1]
    m = (np.hypot(dy, dx) <= FACE_FRACTION * r_px) & ((dy > 0) | ((dy == 0) & (dx > 0)))
    return dy[m].astype(np.float64), dx[m].astype(np.float64)


def _face_inside(y: NDArray[np.float64], x: NDArray[np.float64], reach: float,
                 shape: tuple[int, ...]) -> NDArray[np.bool_]:
    """Whether the face read about each centre (radius ``reach``, px) lies in the frame."""
    rows, cols = shape
    return (y - reach >= 0) & (y + reach <= rows - 1) & (x - reach >= 0) & (x + reach <= cols - 1)


def _sample(img: NDArray[np.float64], y: NDArray[np.float64], x: NDArray[np.float64]
            ) -> NDArray[np.float64]:
    return ndimage.map_coordinates(img, [y, x], order=1, mode="nearest")


def symmetry_cost(smooth: NDArray[np.floating], y_px: NDArray[np.float64],
                  x_px: NDArray[np.float64], r_px: float) -> NDArray[np.float64]:
    """The symmetry cost of the face about each centre (module docstring), 0 to about 2.

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The frame (smoothed as the silhouette rules read it).
    y_px, x_px : ndarray (n,)
        Centres, px.
    r_px : float
        The discs' radius, px.

    Returns
    -------
    ndarray (n,)
        The cost (1 where the face is flat).

    Examples
    --------
    >>> yy, xx = np.mgrid[0:60, 0:60]
    >>> face = np.cos(0.5 * (xx - 30.0)) ** 2 + 0.1 * (yy - 30.0) ** 2 / 30
    >>> print(np.round(symmetry_cost(face, np.array([30.0, 30.0]), np.array([30.0, 31.5]),
    ...                              15.0), 2))
    [0.   1.47]
    """
    img, y, x = _checked(smooth, y_px, x_px, r_px)
    vy, vx = _half_disc(r_px)
    return _cost_kernel(np.ascontiguousarray(img), y, x, vy, vx)


def _symmetry_cost_py(img: NDArray[np.float64], y: NDArray[np.float64], x: NDArray[np.float64],
                      vy: NDArray[np.float64], vx: NDArray[np.float64]) -> NDArray[np.float64]:
    """The readable reference of :func:`_cost_kernel` (scipy's bilinear sampling)."""
    a = _sample(img, y[:, None] + vy, x[:, None] + vx)
    b = _sample(img, y[:, None] - vy, x[:, None] - vx)
    return _cost(a, b)


@numba.njit(cache=True, nogil=True, inline="always")
def _bilinear(img: NDArray[np.float64], yy: float, xx: float) -> float:
    """``img`` at ``(yy, xx)``, bilinear, the coordinate clamped to the frame (as scipy's
    ``map_coordinates``, order 1, ``mode="nearest"``, to rounding)."""
    rows, cols = img.shape
    yy = min(max(yy, 0.0), rows - 1.0)
    xx = min(max(xx, 0.0), cols - 1.0)
    y0 = min(int(yy), rows - 2) if rows > 1 else 0
    x0 = min(int(xx), cols - 2) if cols > 1 else 0
    y1, x1 = min(y0 + 1, rows - 1), min(x0 + 1, cols - 1)
    fy, fx = yy - y0, xx - x0
    return ((img[y0, x0] * (1 - fx) + img[y0, x1] * fx) * (1 - fy)
            + (img[y1, x0] * (1 - fx) + img[y1, x1] * fx) * fy)


@numba.njit(cache=True, nogil=True)
def _cost_kernel(img: NDArray[np.float64], y: NDArray[np.float64], x: NDArray[np.float64],
                 vy: NDArray[np.float64], vx: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`_symmetry_cost_py` centre by centre, compiled (two passes: the halves' means,
    then the sums about them)."""
    out = np.empty(y.size)
    a = np.empty(vy.size)
    b = np.empty(vy.size)
    for i in range(y.size):
        ma, mb = 0.0, 0.0
        for k in range(vy.size):
            a[k] = _bilinear(img, y[i] + vy[k], x[i] + vx[k])
            b[k] = _bilinear(img, y[i] - vy[k], x[i] - vx[k])
            ma += a[k]
            mb += b[k]
        ma /= vy.size
        mb /= vy.size
        num, var = 0.0, 0.0
        for k in range(vy.size):
            num += (a[k] - b[k]) ** 2
            var += (a[k] - ma) ** 2 + (b[k] - mb) ** 2
        out[i] = num / var if var > 0 else 1.0
    return out


def _cost(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    var = (((a - a.mean(axis=1, keepdims=True)) ** 2).sum(axis=1)
           + ((b - b.mean(axis=1, keepdims=True)) ** 2).sum(axis=1))
    num = ((a - b) ** 2).sum(axis=1)
    return np.where(var > 0, num / np.where(var > 0, var, 1.0), 1.0)


def _checked(smooth: NDArray[np.floating], y_px: NDArray[np.float64], x_px: NDArray[np.float64],
             r_px: float) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    img = np.asarray(smooth, np.float64)
    y = np.atleast_1d(np.asarray(y_px, np.float64))
    x = np.atleast_1d(np.asarray(x_px, np.float64))
    if img.ndim != 2:
        raise InputError(f"expected a 2-D grey-level image, got shape {img.shape}")
    if y.shape != x.shape or y.ndim != 1:
        raise InputError(f"y_px and x_px must be 1-D of one length, got {y.shape} and {x.shape}")
    if not (np.isfinite(r_px) and r_px * FACE_FRACTION >= 2.0):
        raise InputError(f"r_px = {r_px!r}: the face read must be at least 2 px in radius")
    return img, y, x


def symmetric_centres(
    smooth: NDArray[np.floating], y_px: NDArray[np.float64], x_px: NDArray[np.float64],
    r_px: float, max_move_px: float = MAX_MOVE_PX, max_cost: float = MAX_COST,
    wide_px: float = WIDE_PX,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Centres of discs of radius ``r_px`` moved to the point about which their face is most
    symmetric, where it is symmetric there (module docstring).

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The frame (smoothed as the silhouette rules read it).
    y_px, x_px : ndarray (n,)
        Current centres, px.
    r_px : float
        The discs' radius, px.
    max_move_px : float
        Farthest move, px.
    max_cost : float
        Largest symmetry cost (:func:`symmetry_cost`) at the new centre.
    wide_px : float
        Half-width of the 1 px grid searched about a disc whose steps end above ``max_cost``,
        px (0: none).

    Returns
    -------
    y_px, x_px : ndarray (n,)
        The centres, px.
    moved : ndarray of bool (n,)
        Which discs moved.

    Examples
    --------
    >>> yy, xx = np.mgrid[0:60, 0:60]
    >>> rho2 = ((yy - 30.3) ** 2 + (xx - 29.6) ** 2) / 15.0 ** 2
    >>> th = np.arctan2(yy - 30.3, xx - 29.6)
    >>> img = np.where(rho2 <= 1, 0.3 + 0.3 * np.cos(6 * rho2 + 2 * np.cos(2 * th)), 0.05)
    >>> img = ndimage.gaussian_filter(img, 0.8)
    >>> y, x, moved = symmetric_centres(img, np.array([31.0]), np.array([29.0]), 15.0)
    >>> print(f"{y[0]:.1f} {x[0]:.1f} {moved[0]}")
    30.3 29.6 True
    """
    img, y0, x0 = _checked(smooth, y_px, x_px, r_px)
    if not (max_move_px > 0 and max_cost >= 0):
        raise InputError(f"max_move_px = {max_move_px!r} must be > 0 (px) and max_cost = "
                         f"{max_cost!r} >= 0")
    moved = np.zeros(y0.size, bool)
    if y0.size == 0:
        return y0.copy(), x0.copy(), moved
    vy, vx = _half_disc(r_px)
    gy, gx = np.gradient(img)
    y, x = _gauss_newton(img, gy, gx, y0, x0, vy, vx, N_STEPS)
    cost = symmetry_cost(img, y, x, r_px)
    # a disc found 2-3 px off lies outside the basin of the steps (its cost stays high):
    # the best point of a 1 px grid about it, and the steps from there
    reach = FACE_FRACTION * r_px
    inside = _face_inside(y0, x0, reach, img.shape)
    far = np.flatnonzero((cost > max_cost) & inside)
    if far.size and wide_px > 0:
        offs = np.arange(-np.floor(wide_px), np.floor(wide_px) + 0.5)
        oy, ox = (o.ravel() for o in np.meshgrid(offs, offs, indexing="ij"))
        gyy, gxx = (y0[far, None] + oy).ravel(), (x0[far, None] + ox).ravel()
        k = np.argmin(symmetry_cost(img, gyy, gxx, r_px).reshape(far.size, -1), axis=1)
        j = np.arange(far.size) * oy.size + k
        yw, xw = _gauss_newton(img, gy, gx, gyy[j], gxx[j], vy, vx, N_STEPS)
        cw = symmetry_cost(img, yw, xw, r_px)
        better = cw < cost[far]
        y[far[better]], x[far[better]], cost[far[better]] = yw[better], xw[better], cw[better]
    inside = _face_inside(y, x, reach, img.shape)
    take = inside & (np.hypot(y - y0, x - x0) <= max_move_px) & (cost <= max_cost)
    moved[take] = True
    return np.where(take, y, y0), np.where(take, x, x0), moved



def symmetric_nearby(
    smooth: NDArray[np.floating], y_px: NDArray[np.float64], x_px: NDArray[np.float64],
    r_px: float, apart_px: float, ny_px: NDArray[np.float64], nx_px: NDArray[np.float64],
    n_apart_px: float, max_cost: float = MAX_COST, search_px: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Discs of radius ``r_px`` whose face is not point symmetric about their centre moved
    to a point nearby about which a whole face is, where no bead found lies there.

    A detection on a disc behind, beside the front disc that hides part of it, or between the
    two, sees a face cut by the front disc's outline: no point near it is a centre of
    symmetry (render3d photoelastic: costs 0.4-1.5), while the front disc's centre, a few px
    away, is (0.003-0.011). Such a detection moves to the best point of a 1 px grid within
    ``search_px`` refined by :func:`symmetric_centres`'s steps, where the cost there is at
    most ``max_cost``, the face lies in the frame, and it ends at least ``apart_px`` from the
    other discs whose face is as symmetric where they stand as the new one's or more (or cut
    by the frame; the moves before it included) and ``n_apart_px`` from the beads
    ``(ny_px, nx_px)`` (another size), and more than ``SAME_DISC_FRACTION r_px`` from every
    other disc: a disc found already is not found twice, while of two
    discs closer than a front layer allows the less symmetric is behind (render3d
    photoelastic: a front disc 15 px from the bead found on the disc behind it, packing
    10-12; one 24 px from a disc behind seen 87 %, cost 0.099 against 0.007, packing 60-62).

    Parameters
    ----------
    smooth : ndarray (rows, cols)
        The frame (smoothed as the silhouette rules read it).
    y_px, x_px : ndarray (n,)
        The discs' centres, px.
    r_px : float
        Their radius, px.
    apart_px : float
        Least distance of a moved disc from the other discs, px.
    ny_px, nx_px : ndarray (m,)
        Centres of beads of another size, px.
    n_apart_px : float
        Least distance of a moved disc from them, px.
    max_cost : float
        Largest symmetry cost at the old place (else it is not moved) and at the new one.
    search_px : float, optional
        Half-width of the grid, px (default ``NEARBY_FRACTION`` of the diameter).

    Returns
    -------
    y_px, x_px : ndarray (n,)
        The centres, px.
    moved : ndarray of bool (n,)
        Which discs moved.

    Examples
    --------
    >>> yy, xx = np.mgrid[0:60, 0:60]
    >>> rho2 = ((yy - 30.3) ** 2 + (xx - 29.6) ** 2) / 15.0 ** 2
    >>> th = np.arctan2(yy - 30.3, xx - 29.6)
    >>> img = np.where(rho2 <= 1, 0.3 + 0.3 * np.cos(6 * rho2 + 2 * np.cos(2 * th)), 0.05)
    >>> img = ndimage.gaussian_filter(img, 0.8)
    >>> y, x, moved = symmetric_nearby(img, np.array([36.0]), np.array([25.0]), 15.0, 25.5,
    ...                                np.zeros(0), np.zeros(0), 40.0)
    >>> print(f"{y[0]:.1f} {x[0]:.1f} {moved[0]}")
    30.3 29.6 True
    """
    img, y0, x0 = _checked(smooth, y_px, x_px, r_px)
    ny, nx = np.asarray(ny_px, np.float64), np.asarray(nx_px, np.float64)
    if ny.shape != nx.shape or ny.ndim != 1:
        raise InputError("symmetric_nearby: ny_px and nx_px must be 1-D of one length")
    if not (apart_px >= 0 and n_apart_px >= 0 and max_cost >= 0):
        raise InputError("symmetric_nearby: apart_px, n_apart_px and max_cost must be >= 0")
    half = NEARBY_FRACTION * 2 * r_px if search_px is None else float(search_px)
    y, x = y0.copy(), x0.copy()
    moved = np.zeros(y.size, bool)
    reach = FACE_FRACTION * r_px
    # (a face cut by the frame is not read: no disc whose face it is can be moved)
    inside = _face_inside(y0, x0, reach, img.shape)
    cost0 = symmetry_cost(img, y0, x0, r_px) if y.size else np.zeros(0)
    bad = np.flatnonzero(inside & (cost0 > max_cost))
    # what each disc's face says of it where it stands (those cut by the frame: that it is
    # whole); of two discs closer than a front layer allows, the more symmetric is in front
    own = np.where(inside, cost0, -np.inf)
    if len(bad) == 0 or half < 1:
        return y, x, moved
    offs = np.arange(-np.floor(half), np.floor(half) + 0.5)
    oy, ox = (o.ravel() for o in np.meshgrid(offs, offs, indexing="ij"))
    keep = np.hypot(oy, ox) <= half
    oy, ox = oy[keep], ox[keep]
    gyy, gxx = (y0[bad, None] + oy).ravel(), (x0[bad, None] + ox).ravel()
    k = np.argmin(symmetry_cost(img, gyy, gxx, r_px).reshape(len(bad), -1), axis=1)
    j = np.arange(len(bad)) * oy.size + k
    gy, gx = np.gradient(img)
    vy, vx = _half_disc(r_px)
    yn, xn = _gauss_newton(img, gy, gx, gyy[j], gxx[j], vy, vx, N_STEPS)
    cost = symmetry_cost(img, yn, xn, r_px)
    for q in np.argsort(cost, kind="stable"):
        i = bad[q]
        if not (cost[q] <= max_cost and np.hypot(yn[q] - y0[i], xn[q] - x0[i]) <= half + 1
                and _face_inside(yn[q:q + 1], xn[q:q + 1], reach, img.shape)[0]):
            continue
        d = np.hypot(y - yn[q], x - xn[q])
        d[i] = np.inf
        near_other = ny.size > 0 and np.hypot(ny - yn[q], nx - xn[q]).min() < n_apart_px
        # (a bead within half a radius is the same disc, however its cost rounds)
        blocked = (d < apart_px) & ((own <= max(cost[q], 0.0)) | (d < SAME_DISC_FRACTION * r_px))
        if blocked.any() or near_other:
            continue
        y[i], x[i], moved[i], own[i] = yn[q], xn[q], True, cost[q]
    return y, x, moved


def _gauss_newton(img: NDArray[np.float64], gy: NDArray[np.float64], gx: NDArray[np.float64],
                  y: NDArray[np.float64], x: NDArray[np.float64], vy: NDArray[np.float64],
                  vx: NDArray[np.float64], n_steps: int
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``n_steps`` Gauss-Newton steps on ``sum_v (I(c + v) - I(c - v))^2`` from each centre
    (steps longer than 1 px cut to 1 px), compiled: :func:`_gauss_newton_py`'s arithmetic."""
    return _gn_kernel(np.ascontiguousarray(img), np.ascontiguousarray(gy),
                      np.ascontiguousarray(gx), np.array(y, np.float64), np.array(x, np.float64),
                      np.ascontiguousarray(vy), np.ascontiguousarray(vx), int(n_steps))


@numba.njit(cache=True, nogil=True)
def _gn_kernel(img: NDArray[np.float64], gy: NDArray[np.float64], gx: NDArray[np.float64],
               y: NDArray[np.float64], x: NDArray[np.float64], vy: NDArray[np.float64],
               vx: NDArray[np.float64], n_steps: int
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    rows, cols = img.shape
    out = np.empty((2, 3))
    for i in range(y.size):
        for _ in range(n_steps):
            a00, a01, a11, b0, b1 = 0.0, 0.0, 0.0, 0.0, 0.0
            for k in range(vy.size):
                for s in range(2):
                    sg = 1.0 if s == 0 else -1.0
                    yy = min(max(y[i] + sg * vy[k], 0.0), rows - 1.0)
                    xx = min(max(x[i] + sg * vx[k], 0.0), cols - 1.0)
                    y0 = min(int(yy), rows - 2) if rows > 1 else 0
                    x0 = min(int(xx), cols - 2) if cols > 1 else 0
                    y1, x1 = min(y0 + 1, rows - 1), min(x0 + 1, cols - 1)
                    fy, fx = yy - y0, xx - x0
                    w00, w01 = (1 - fy) * (1 - fx), (1 - fy) * fx
                    w10, w11 = fy * (1 - fx), fy * fx
                    out[s, 0] = (img[y0, x0] * w00 + img[y0, x1] * w01 + img[y1, x0] * w10
                                 + img[y1, x1] * w11)
                    out[s, 1] = (gy[y0, x0] * w00 + gy[y0, x1] * w01 + gy[y1, x0] * w10
                                 + gy[y1, x1] * w11)
                    out[s, 2] = (gx[y0, x0] * w00 + gx[y0, x1] * w01 + gx[y1, x0] * w10
                                 + gx[y1, x1] * w11)
                res = out[0, 0] - out[1, 0]
                jy = out[0, 1] - out[1, 1]
                jx = out[0, 2] - out[1, 2]
                a00 += jy * jy
                a01 += jy * jx
                a11 += jx * jx
                b0 += jy * res
                b1 += jx * res
            det = a00 * a11 - a01 * a01
            if not det > 1e-12 * max(a00 * a11, 1e-300):
                break
            dy = -(a11 * b0 - a01 * b1) / det
            dx = -(a00 * b1 - a01 * b0) / det
            step = np.hypot(dy, dx)
            if step > 1.0:
                dy, dx = dy / step, dx / step
            y[i] += dy
            x[i] += dx
    return y, x


def _gauss_newton_py(img: NDArray[np.float64], gy: NDArray[np.float64], gx: NDArray[np.float64],
                     y: NDArray[np.float64], x: NDArray[np.float64], vy: NDArray[np.float64],
                     vx: NDArray[np.float64], n_steps: int
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The readable reference of :func:`_gn_kernel`, all discs at once (scipy's bilinear
    sampling)."""
    y, x = np.array(y, np.float64), np.array(x, np.float64)
    live = np.ones(y.size, bool)
    for _ in range(n_steps):
        py, px, my, mx = y[:, None] + vy, x[:, None] + vx, y[:, None] - vy, x[:, None] - vx
        res = _sample(img, py, px) - _sample(img, my, mx)
        # d res / d c: the gradient at c + v less the gradient at c - v
        jy = _sample(gy, py, px) - _sample(gy, my, mx)
        jx = _sample(gx, py, px) - _sample(gx, my, mx)
        a00, a01, a11 = (jy * jy).sum(1), (jy * jx).sum(1), (jx * jx).sum(1)
        b0, b1 = (jy * res).sum(1), (jx * res).sum(1)
        det = a00 * a11 - a01 * a01
        live &= det > 1e-12 * np.maximum(a00 * a11, 1e-300)
        sdet = np.where(live, det, 1.0)
        dy = np.where(live, -(a11 * b0 - a01 * b1) / sdet, 0.0)
        dx = np.where(live, -(a00 * b1 - a01 * b0) / sdet, 0.0)
        # (a step of more than a pixel leaves the region where the linearisation holds)
        scale = np.minimum(1.0, 1.0 / np.maximum(np.hypot(dy, dx), 1e-12))
        y, x = y + dy * scale, x + dx * scale
    return y, x
