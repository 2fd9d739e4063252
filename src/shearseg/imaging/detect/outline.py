r"""The outline of a bead, found along rays, and the centre of the circle through it.

A lit glass sphere's outline is a dark limb (its grey level falls over the whole face, then
rises again in the gap); a backlit bead's a blurred step; a ring's the outer side of its bright
rim. What they share: going outward, the grey level falls (rises, for beads darker than their
surround) and that fall *ends* at the outline. Along each of ``n_rays`` rays from a trial
centre, the profile is sampled every ``0.5`` px over ``[r_in, r_out]`` (fractions of the bead
radius), smoothed, and the outline put where its fall first drops below ``end_fraction`` of the
ray's steepest fall, outward of it (linearly interpolated). A circle is fitted to these points
by least squares (algebraic, Kasa), points more than 3 MAD off rejected, and the fit repeated
from the new centre. Neither the highlight (inside ``r_in``) nor the lamp's shading of the
face (which changes how steep the fall is, not where it ends) moves the centre.

Units: pixels; the centre of the top-left pixel is ``(0, 0)``, ``y`` along rows.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

__all__ = ["outline_all_round", "outline_centres", "outline_points", "outline_sectors",
           "scale_offset", "silhouette_centre", "step_centre", "symmetry_centre"]


def outline_points(
    img: NDArray[np.floating], y: NDArray[np.float64], x: NDArray[np.float64], r_px: float,
    polarity: int, n_rays: int = 48, r_in: float = 0.6, r_out: float = 1.3,
    end_fraction: float = 0.1,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Outline radius along each ray about each centre: ``(rho (n, n_rays) px, found)``.

    ``found`` is False on a ray that leaves the image, or whose fall never ends inside
    ``r_out * r_px``, or that has no fall at all.
    """
    y = np.asarray(y, float)
    x = np.asarray(x, float)
    rho = np.arange(r_in * r_px, r_out * r_px + 0.25, 0.5)
    th = np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False)
    py = y[:, None, None] + rho[None, None, :] * np.sin(th)[None, :, None]
    px = x[:, None, None] + rho[None, None, :] * np.cos(th)[None, :, None]
    rows, cols = img.shape
    inside = ((py >= 0) & (py <= rows - 1) & (px >= 0) & (px <= cols - 1)).all(axis=2)
    prof = ndimage.map_coordinates(np.asarray(img, np.float64), [py, px], order=1,
                                   mode="nearest")
    prof = ndimage.uniform_filter1d(polarity * prof, 3, axis=2, mode="nearest")
    fall = -np.gradient(prof, axis=2)  # per 0.5 px
    k0 = np.argmax(fall, axis=2)
    peak = np.take_along_axis(fall, k0[..., None], axis=2)[..., 0]
    kk = np.arange(rho.size)
    below = (fall <= end_fraction * peak[..., None]) & (kk > k0[..., None])
    has = below.any(axis=2)
    k1 = np.argmax(below, axis=2)
    kp = np.maximum(k1 - 1, 0)
    a = np.take_along_axis(fall, kp[..., None], axis=2)[..., 0]
    c = np.take_along_axis(fall, k1[..., None], axis=2)[..., 0]
    lim = end_fraction * peak
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.clip(np.where(a > c, (a - lim) / (a - c), 1.0), 0.0, 1.0)
    r = rho[kp] + f * (rho[k1] - rho[kp])
    return r, inside & has & (peak > 0)


def outline_centres(
    img: NDArray[np.floating], y: NDArray[np.float64], x: NDArray[np.float64], r_px: float,
    polarity: int, n_iter: int = 3, max_shift: float = 0.35, end_fraction: float = 0.1,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Centres ``(y, x)`` and radii of the circles through the outlines (module docstring), px.

    A centre keeps its start where fewer than half the rays find the outline, or where the fit
    runs further than ``max_shift * r_px`` from the start (its radius is then NaN).

    Examples
    --------
    >>> yy, xx = np.mgrid[0:80, 0:80]
    >>> rr = np.hypot(yy - 40.3, xx - 38.6)
    >>> img = np.clip(1 - rr / 15, 0, None) + 0.3 * (rr > 15) * np.clip(rr - 15, 0, 3) / 3
    >>> cy, cx, r = outline_centres(img, np.array([42.0]), np.array([37.0]), 15.0, 1)
    >>> round(float(cy[0]), 1), round(float(cx[0]), 1), round(float(r[0]))
    (40.3, 38.6, 15)
    """
    y0 = np.asarray(y, float)
    x0 = np.asarray(x, float)
    cy, cx = y0.copy(), x0.copy()
    rad = np.full(y0.size, np.nan)
    if y0.size == 0:
        return cy, cx, rad
    th = np.linspace(0.0, 2 * np.pi, 48, endpoint=False)
    good = np.ones(y0.size, bool)
    for _ in range(n_iter):
        r, ok = outline_points(img, cy, cx, r_px, polarity, end_fraction=end_fraction)
        ey = cy[:, None] + r * np.sin(th)[None, :]
        ex = cx[:, None] + r * np.cos(th)[None, :]
        for k in np.flatnonzero(good):
            m = ok[k]
            if m.sum() < 24:
                good[k] = False
                continue
            for _rej in range(2):
                fy, fx, fr = _kasa(ey[k, m], ex[k, m])
                res = np.hypot(ey[k] - fy, ex[k] - fx) - fr
                mad = np.median(np.abs(res[m] - np.median(res[m]))) + 1e-6
                m2 = ok[k] & (np.abs(res) <= 3 * 1.4826 * mad + 0.25)
                if m2.sum() < 24 or (m2 == m).all():
                    break
                m = m2
            cy[k], cx[k], rad[k] = fy, fx, fr
    far = ~good | (np.hypot(cy - y0, cx - x0) > max_shift * r_px) | ~np.isfinite(rad)
    cy[far], cx[far], rad[far] = y0[far], x0[far], np.nan
    return cy, cx, rad


def _kasa(y: NDArray[np.float64], x: NDArray[np.float64]) -> tuple[float, float, float]:
    """Algebraic least-squares circle through points: ``(yc, xc, r)``."""
    my, mx = y.mean(), x.mean()
    u, v = x - mx, y - my
    A = np.c_[u, v, np.ones_like(u)]
    b = u * u + v * v
    (a0, a1, a2), *_ = np.linalg.lstsq(A, b, rcond=None)
    xc, yc = 0.5 * a0, 0.5 * a1
    return float(yc + my), float(xc + mx), float(np.sqrt(max(a2 + xc * xc + yc * yc, 0.0)))


def symmetry_centre(t: NDArray[np.floating], r_px: float, reach: float = 0.3,
                    disc_px: float | None = None) -> tuple[float, float, float]:
    """Centre of point symmetry of a mean bead image, and how symmetric it is.

    The centre ``c`` minimises the mean of ``(t(c + u) - t(c - u))**2`` over the disc
    ``|u| <= 1.1 r_px`` (or ``disc_px``; a coarse search over ``reach * r_px``, then
    Nelder-Mead). A bead that
    looks the same from every side (backlit, a lens, a ring, a textured disc, on average over
    many beads) is point-symmetric about its centre whatever its look; one lit from one side is
    not, and its outline must decide (:func:`outline_centres`).

    Returns
    -------
    dy, dx : float
        The centre relative to the middle pixel, px.
    q : float
        The antisymmetric fraction of the image's variance at that centre, in [0, 1]: ~0.001 to
        0.02 for such looks, 0.03 to 0.12 for front-lit glass.
    """
    from scipy import optimize

    t = np.asarray(t, float)
    h = t.shape[0] // 2
    fill = float(np.nanmedian(t))
    tf = np.where(np.isfinite(t), t, fill)
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    m = np.hypot(yy, xx) <= (1.1 * r_px if disc_px is None else disc_px)
    uy, ux = yy[m].astype(float), xx[m].astype(float)

    def parts(p: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        a = ndimage.map_coordinates(tf, [h + p[0] + uy, h + p[1] + ux], order=1, mode="nearest")
        b = ndimage.map_coordinates(tf, [h + p[0] - uy, h + p[1] - ux], order=1, mode="nearest")
        return a, b

    def err(p: NDArray[np.float64]) -> float:
        a, b = parts(p)
        return float(np.mean((a - b) ** 2))

    span = max(reach * r_px, 1.0)
    grid = np.arange(-span, span + 1e-9, max(0.5, span / 8))
    best = min((err(np.array([gy, gx])), gy, gx) for gy in grid for gx in grid)
    res = optimize.minimize(err, np.array(best[1:]), method="Nelder-Mead",
                            options={"xatol": 0.005, "fatol": 1e-12})
    a, _b = parts(res.x)
    var = float(np.var(a))
    q = float(res.fun) / (2 * var) if var > 0 else 1.0
    return float(res.x[0]), float(res.x[1]), q


def outline_all_round(img: NDArray[np.floating], y: NDArray[np.float64], x: NDArray[np.float64],
                      r_px: float, polarity: int, n_sectors: int = 8, min_sectors: int = 6,
                      ) -> NDArray[np.bool_]:
    """Whether a bead of radius ``r_px`` at each ``(y, x)`` has its outline all round.

    On 6 rays per sector, the grey level just outside the outline (1.1-1.2 ``r_px``) is
    compared with that just inside (0.8-0.9 ``r_px``); a sector has the outline when its mean
    step has the bead's polarity (a fall outward for bright beads) and at least a quarter of the
    strongest sector's. A bead has it in at least ``min_sectors`` of ``n_sectors`` (the rest:
    touching neighbours); two touching beads of half the radius have it only along their axis.
    """
    return outline_sectors(img, y, x, r_px, polarity, n_sectors) >= min_sectors


def outline_sectors(img: NDArray[np.floating], y: NDArray[np.float64], x: NDArray[np.float64],
                    r_px: float, polarity: int, n_sectors: int = 8) -> NDArray[np.int64]:
    """In how many of ``n_sectors`` sectors a bead of radius ``r_px`` at each ``(y, x)`` has
    its outline (:func:`outline_all_round`)."""
    y = np.asarray(y, float)
    x = np.asarray(x, float)
    if y.size == 0:
        return np.zeros(0, np.int64)
    n_rays = 6 * n_sectors
    th = (np.arange(n_rays) + 0.5) * 2 * np.pi / n_rays
    inner = np.linspace(0.8, 0.9, 3) * r_px
    outer = np.linspace(1.1, 1.2, 3) * r_px

    img = np.ascontiguousarray(img, np.float64)
    sin, cos = np.sin(th), np.cos(th)

    def ring(rho: NDArray[np.float64]) -> NDArray[np.float64]:
        return _ring_samples(img, y, x, sin, cos, rho).mean(axis=2)

    step = polarity * (ring(inner) - ring(outer))  # > 0: the bead's side is inside
    sec = step.reshape(y.size, n_sectors, 6).mean(axis=2)
    top = np.abs(sec).max(axis=1, keepdims=True)
    return ((sec > 0.25 * top) & (top > 0)).sum(axis=1)


@numba.njit(cache=True, nogil=True)
def _ring_samples(img: NDArray[np.float64], y: NDArray[np.float64], x: NDArray[np.float64],
                  sin: NDArray[np.float64], cos: NDArray[np.float64], rho: NDArray[np.float64]
                  ) -> NDArray[np.float64]:
    """``img`` sampled bilinearly at ``(y + rho sin, x + rho cos)`` (px) for each centre, ray
    and radius, ``(n, rays, radii)``: :func:`_ring_samples_py` bit for bit. The arithmetic is
    scipy's order-1 spline with ``mode="nearest"``: weights ``1 - t`` and ``1 - (1 - t)`` of
    the coordinate itself (never clamped), the 2 x 2 pixels' indices clamped to the frame,
    ``((pixel * weight_y) * weight_x)`` summed row by row."""
    rows, cols = img.shape
    out = np.empty((y.size, sin.size, rho.size))
    for i in range(y.size):
        for k in range(sin.size):
            for j in range(rho.size):
                py = y[i] + rho[j] * sin[k]
                px = x[i] + rho[j] * cos[k]
                fy, fx = np.floor(py), np.floor(px)
                wy0 = 1.0 - (py - fy)
                wy1 = 1.0 - wy0
                wx0 = 1.0 - (px - fx)
                wx1 = 1.0 - wx0
                i0, j0 = int(fy), int(fx)
                i1 = min(max(i0 + 1, 0), rows - 1)
                j1 = min(max(j0 + 1, 0), cols - 1)
                i0 = min(max(i0, 0), rows - 1)
                j0 = min(max(j0, 0), cols - 1)
                t = img[i0, j0] * wy0 * wx0
                t += img[i0, j1] * wy0 * wx1
                t += img[i1, j0] * wy1 * wx0
                t += img[i1, j1] * wy1 * wx1
                out[i, k, j] = t
    return out


def _ring_samples_py(img: NDArray[np.float64], y: NDArray[np.float64], x: NDArray[np.float64],
                     sin: NDArray[np.float64], cos: NDArray[np.float64], rho: NDArray[np.float64]
                     ) -> NDArray[np.float64]:
    """The readable reference of :func:`_ring_samples`: scipy's bilinear interpolation."""
    py = y[:, None, None] + rho[None, None, :] * sin[None, :, None]
    px = x[:, None, None] + rho[None, None, :] * cos[None, :, None]
    return ndimage.map_coordinates(img, [py, px], order=1, mode="nearest")


def scale_offset(t_small: NDArray[np.floating], t_large: NDArray[np.floating], r_small: float,
                 r_large: float, reach: float = 3.0) -> tuple[float, float, float]:
    """The offset common to both templates' centres that makes them one sphere at two scales.

    Two spheres of one material under one lamp, imaged along one axis, look the same at two
    scales: ``T_L(c_L + u) = a T_S(c_S + k u) + b`` with ``k = r_small / r_large``, about their
    true centres. If each template's middle is off its true centre by ``beta_S``, ``beta_L``,
    the best match of ``T_L(u)`` with ``T_S(delta + k u)`` is at ``delta = k beta_L - beta_S``.
    A part of the offsets that scales with the radius (what the shading does) cancels there;
    a part that is the same number of pixels for both sizes (what the blur and the width of a
    dark limb do to an outline), ``alpha``, gives ``delta = (k - 1) alpha``: this returns
    ``alpha``, px, and the residual of the match (a fraction of the large template's variance
    over ``|u| <= 0.85 r_large``; textured faces, which differ from bead to bead, leave a large
    one and the match says nothing there).

    Returns
    -------
    alpha_y, alpha_x : float
        The common offset of the templates' middles from their true centres, px.
    residual : float
    """
    from scipy import optimize

    ts = np.asarray(t_small, float)
    tl = np.asarray(t_large, float)
    ts = np.where(np.isfinite(ts), ts, np.nanmedian(ts))
    tl = np.where(np.isfinite(tl), tl, np.nanmedian(tl))
    hs, hl = ts.shape[0] // 2, tl.shape[0] // 2
    k = r_small / r_large
    yy, xx = np.mgrid[-hl:hl + 1, -hl:hl + 1]
    m = np.hypot(yy, xx) <= 0.85 * r_large
    lv = tl[m]
    uy, ux = yy[m] * k, xx[m] * k

    def err(p: NDArray[np.float64]) -> float:
        sv = ndimage.map_coordinates(ts, [hs + p[0] + uy, hs + p[1] + ux], order=1,
                                     mode="nearest")
        a = np.c_[sv, np.ones_like(sv)]
        coef, *_ = np.linalg.lstsq(a, lv, rcond=None)
        return float(np.mean((a @ coef - lv) ** 2))

    grid = np.arange(-reach, reach + 1e-9, 0.5)
    best = min((err(np.array([gy, gx])), gy, gx) for gy in grid for gx in grid)
    res = optimize.minimize(err, np.array(best[1:]), method="Nelder-Mead",
                            options={"xatol": 0.005, "fatol": 1e-14})
    var = float(np.var(lv))
    resid = float(res.fun) / var if var > 0 else 1.0
    return float(res.x[0] / (k - 1)), float(res.x[1] / (k - 1)), resid


def silhouette_centre(
    spread: NDArray[np.floating], r_px: float, level: float = 0.5, n_rays: int = 90,
    r_in: float = 0.7, r_out: float = 1.4, min_contrast: float = 2.0, min_spread: float = 0.0,
) -> tuple[float, float, float] | None:
    """Centre of the silhouette in a map of how much the patches of many beads disagree.

    Patches of many beads of one size, aligned on one centre and each scaled to the mean bead
    (gain and offset fitted on its face), agree wherever the bead is, whatever its lamp, its
    highlight or its unlit crescent; outside it they disagree, since each bead has other
    neighbours and other beads behind it. So the patch-to-patch spread steps up at the
    silhouette, on a side whose grey level is that of the gap too. Along ``n_rays`` rays from
    the middle, walking out from ``r_in * r_px``, the silhouette is put where the spread
    (smoothed over 3 px) first exceeds ``inside + level * (outside - inside)``: ``inside`` is
    the median spread within ``0.7 r_px``, ``outside`` that ray's median over
    ``1.1-1.4 r_px``. The level is each ray's own because the step's height is not the same
    all round: just outside a bead's unlit side the gap shows, more often than elsewhere, the
    lit side of a bead behind. A circle is fitted to those points (Kasa, points more than 3 MAD
    off rejected), three times from the new centre.

    Parameters
    ----------
    spread : 2-D array
        Per-pixel spread of the patches about their median, ``(2 h + 1)`` square, the patches'
        centre at the middle pixel; NaN where unknown. It must reach ``1.25 r_px`` (and is
        used out to ``r_out * r_px``).
    r_px : float
        The bead's radius, px.
    min_spread : float
        Least median spread outside (grey levels): in a noiseless image the patches differ
        outside by no more than their resampling does, and a ratio of such spreads says
        nothing.

    Returns
    -------
    (dy, dx, r) or None
        The silhouette's centre relative to the middle pixel and its radius, px; None where
        fewer than three quarters of the rays see the spread outside rise to ``min_contrast``
        times that inside: a surround as uniform as the beads (a monolayer on a plain
        background), where the silhouette cannot be seen this way. (Measured: 2.9-11 on
        packings seen through a window, 1.5-1.6 on the project's own monolayer with noise.)

    Examples
    --------
    >>> yy, xx = np.mgrid[-30:31, -30:31]
    >>> spread = np.where(np.hypot(yy - 0.6, xx + 1.2) < 15.0, 0.01, 0.05)
    >>> dy, dx, r = silhouette_centre(spread, 15.0)
    >>> round(dy, 1), round(dx, 1), round(r)
    (0.6, -1.2, 15)
    """
    m = np.asarray(spread, float)
    h = m.shape[0] // 2
    if h < 1.25 * r_px + 1:
        raise ValueError(f"silhouette_centre: spread is {m.shape[0]} px wide, expected at "
                         f"least {2 * math.ceil(1.25 * r_px + 1) + 1} px (1.25 r_px each side)")
    r_out = min(r_out, (h - 1) / r_px)
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    ok = np.isfinite(m)
    in_m = ok & (np.hypot(yy, xx) < 0.7 * r_px)
    if in_m.sum() < 10:
        return None
    inside = float(np.median(m[in_m]))
    src = ndimage.uniform_filter(np.where(ok, m, float(np.nanmedian(m))), 3, mode="nearest")
    th = np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False)
    step = 0.25
    rho = np.arange(r_in * r_px, r_out * r_px, step)
    far = rho >= 1.1 * r_px
    cy = cx = 0.0
    fr = r_px
    for _ in range(3):
        py = h + cy + rho[None, :] * np.sin(th)[:, None]
        px = h + cx + rho[None, :] * np.cos(th)[:, None]
        prof = ndimage.map_coordinates(src, [py, px], order=1, mode="nearest")
        outside = np.median(prof[:, far], axis=1)
        if not float(np.median(outside)) >= min_spread:
            return None
        lev = inside + level * (outside - inside)
        above = prof > lev[:, None]
        good = above.any(axis=1) & ~above[:, 0] & (outside > min_contrast * inside)
        if good.sum() < 3 * n_rays // 4:
            return None
        k = np.clip(np.argmax(above, axis=1), 1, rho.size - 1)
        a = prof[np.arange(n_rays), k - 1]
        b = prof[np.arange(n_rays), k]
        f = np.clip((lev - a) / np.where(b > a, b - a, 1.0), 0.0, 1.0)
        rr_k = rho[k - 1] + f * step
        ey, ex = cy + rr_k * np.sin(th), cx + rr_k * np.cos(th)
        cy, cx, fr = _circle_rejecting(ey, ex, good)
    return float(cy), float(cx), float(fr)


def _circle_rejecting(ey: NDArray[np.float64], ex: NDArray[np.float64],
                      good: NDArray[np.bool_]) -> tuple[float, float, float]:
    """Kasa circle through the ``good`` points ``(ey, ex)`` (px), points more than 3 MAD
    (at least 0.3 px) off rejected, up to three times, keeping at least half of all points."""
    g = good
    for _rej in range(3):
        fy, fx, fr = _kasa(ey[g], ex[g])
        res = np.hypot(ey - fy, ex - fx) - fr
        mad = float(np.median(np.abs(res[g] - np.median(res[g]))))
        g2 = good & (np.abs(res) <= max(3 * 1.4826 * mad, 0.3))
        if g2.sum() < ey.size // 2 or (g2 == g).all():
            break
        g = g2
    return fy, fx, fr


def _ray_samples(stack: NDArray[np.floating], cy: float, cx: float, th: NDArray[np.float64],
                 rho: NDArray[np.float64]) -> NDArray[np.float64]:
    """Bilinear samples of every image of ``stack`` (``(n, m, m)``) along rays ``th`` at radii
    ``rho`` (px) from ``(cy, cx)`` relative to the middle pixel: ``(n, rays, radii)``, NaN
    where a corner is NaN or the point leaves the images."""
    n, rows, cols = stack.shape
    py = rows // 2 + cy + rho[None, :] * np.sin(th)[:, None]
    px = cols // 2 + cx + rho[None, :] * np.cos(th)[:, None]
    y0 = np.floor(py).astype(np.int64)
    x0 = np.floor(px).astype(np.int64)
    fy, fx = py - y0, px - x0
    out_of = (y0 < 0) | (x0 < 0) | (y0 > rows - 2) | (x0 > cols - 2)
    y0, x0 = np.clip(y0, 0, rows - 2), np.clip(x0, 0, cols - 2)
    s = np.asarray(stack, np.float64)
    val = (s[:, y0, x0] * ((1 - fy) * (1 - fx)) + s[:, y0, x0 + 1] * ((1 - fy) * fx)
           + s[:, y0 + 1, x0] * (fy * (1 - fx)) + s[:, y0 + 1, x0 + 1] * (fy * fx))
    val[:, out_of] = np.nan
    return val


def step_centre(
    residuals: NDArray[np.floating], r_px: float, min_contrast: float, n_rays: int = 90,
    window: tuple[float, float] = (1.05, 1.15), min_rays: float = 0.75,
    start: tuple[float, float] = (0.0, 0.0),
) -> tuple[float, float, float] | None:
    """Centre of the silhouette where each bead's own step from its face to its surround is
    half-way.

    ``residuals`` are patches of many beads of one size, aligned on one centre, less the mean
    bead (each fitted to it on its face), in units of each patch's gain. Outside a bead each
    patch differs from the mean bead by its own surround: across a blurred outline at radius
    ``R`` its residual is ``w(rho - R) A``, where ``A`` is the surround's difference a few
    pixels out and ``w`` the blur's step response, one half at ``R`` whatever ``A``. So along
    each of ``n_rays`` rays the per-patch ratio of the residual to ``A`` (its mean over
    ``window``, fractions of ``r_px``; patches with ``|A|`` under ``min_contrast`` robust
    deviations of the residuals on the face, within ``0.7 r_px``, left out) has a
    median across patches that rises from 0 on the face to 1 outside, and the silhouette is
    put where it first exceeds one half, walking out from ``0.8 r_px``. A circle is fitted
    (Kasa, points more than 3 MAD off rejected), three times, from ``start`` then from the
    new centre (``A`` is read from where the outline is: the window must lie beyond it).

    A count of the patches that disagree, or their spread, is not used here: where a lit
    bead's edge and its gap are both dark (its unlit side) only a brighter surround differs,
    by much, and where its edge is bright most do, by less, so such a count crosses a given
    level nearer to or further from the bead on each side, and the centre moves along the
    lamp's direction (lit glass with clutter, large beads: 0.2-0.4 px).

    Parameters
    ----------
    residuals : 3-D array
        ``(n, 2 h + 1, 2 h + 1)``, the patches' centre at the middle pixel; NaN where unknown
        (a masked neighbour). ``h`` must reach ``1.3 r_px + 1``.
    r_px : float
        The bead's radius, px.
    min_contrast : float
        Least ``|A|`` for a patch to count on a ray, in robust deviations (1.4826 MAD) of the
        residuals on the face. (Smoothing the residuals over 3 px first made glass at 60
        degrees worse: 0.08 / 0.10 -> 0.11 / 0.15 px, small / large, 3 frames.)
    n_rays : int
        Rays.
    window : (float, float)
        Where ``A`` is measured, fractions of the radius from the current centre.
    min_rays : float
        Least fraction of the rays that must see the step.
    start : (float, float)
        The first centre (dy, dx), px from the middle pixel: a silhouette found otherwise.

    Returns
    -------
    (dy, dx, r) or None
        The centre relative to the middle pixel and the radius, px; None where fewer than
        ``min_rays`` of the rays see the step, or the face has no residuals.

    Examples
    --------
    >>> yy, xx = np.mgrid[-30:31, -30:31]
    >>> rng = np.random.default_rng(0)
    >>> out = np.hypot(yy - 0.6, xx + 1.2) > 15.0
    >>> res = np.stack([np.where(out, a, 0.0) for a in rng.uniform(-1, 1, 200)])
    >>> res += rng.normal(0.0, 0.01, res.shape)
    >>> dy, dx, r = step_centre(res, 15.0, 1.0)
    >>> round(dy, 1), round(dx, 1), round(r)
    (0.6, -1.2, 15)
    """
    res = np.asarray(residuals, np.float64)
    h = res.shape[1] // 2
    if h < 1.3 * r_px + 1:
        raise ValueError(f"step_centre: residuals are {res.shape[1]} px wide, expected at "
                         f"least {2 * math.ceil(1.3 * r_px + 1) + 1} px (1.3 r_px each side)")
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    face = res[:, np.hypot(yy, xx) < 0.7 * r_px]
    if not np.isfinite(face).any():
        return None
    noise = 1.4826 * float(np.nanmedian(np.abs(face)))
    if not noise > 0:
        return None
    th = np.linspace(0.0, 2 * np.pi, n_rays, endpoint=False)
    step = 0.25
    rho = np.arange(0.7 * r_px, 1.3 * r_px, step)
    win = (rho >= window[0] * r_px) & (rho <= window[1] * r_px)
    k0 = int(np.searchsorted(rho, 0.8 * r_px))
    cy, cx = float(start[0]), float(start[1])
    fr = r_px
    for _ in range(3):
        prof = _ray_samples(res, cy, cx, th, rho)
        pw = prof[:, :, win]
        cnt = np.isfinite(pw).sum(axis=2)
        a = np.where(cnt > 0, np.nansum(pw, axis=2) / np.maximum(cnt, 1), np.nan)
        use = np.isfinite(a) & (np.abs(a) >= min_contrast * noise)
        ratio = np.where(use[:, :, None], prof / np.where(use, a, 1.0)[:, :, None], np.nan)
        known = np.isfinite(ratio).sum(axis=0)
        w = np.where(known >= 3, _nanmedian_cols(ratio), np.nan)
        with np.errstate(invalid="ignore"):
            above = w > 0.5
        above[:, :k0] = False
        good = above.any(axis=1)
        if good.sum() < min_rays * n_rays:
            return None
        k = np.clip(np.argmax(above, axis=1), 1, rho.size - 1)
        lo = w[np.arange(n_rays), k - 1]
        hi = w[np.arange(n_rays), k]
        f = np.clip((0.5 - lo) / np.where(hi > lo, hi - lo, 1.0), 0.0, 1.0)
        f = np.where(np.isfinite(f), f, 0.0)
        rr = rho[k - 1] + f * step
        ey, ex = cy + rr * np.sin(th), cx + rr * np.cos(th)
        cy, cx, fr = _circle_rejecting(ey, ex, good)
    return float(cy), float(cx), float(fr)


def _nanmedian_cols(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Median over the first axis, NaN left out (NaN where all are)."""
    srt = np.sort(a, axis=0)  # NaN sort last
    n = np.isfinite(srt).sum(axis=0)
    lo = np.take_along_axis(srt, np.maximum((n - 1) // 2, 0)[None], axis=0)[0]
    hi = np.take_along_axis(srt, np.maximum(n // 2, 0)[None], axis=0)[0]
    return np.where(n > 0, 0.5 * (lo + hi), np.nan)
