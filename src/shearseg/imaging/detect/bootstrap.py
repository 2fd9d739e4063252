r"""The lighting-independent bootstrap of the learning.

**Radial coherence.** The frame is smoothed (Gaussian, 1 px of the search grid) and its
gradient :math:`\mathbf g` taken. For a trial radius :math:`r`, the *radial coherence* at a
point :math:`\mathbf c` is

.. math:: C_r(\mathbf c) = \frac{\sum_{\mathbf o} w(|\mathbf o| - r)\,
          \mathbf g(\mathbf c - \mathbf o) \cdot \hat{\mathbf o}}
          {\sum_{\mathbf o} w(|\mathbf o| - r)\, |\mathbf g(\mathbf c - \mathbf o)|},
          \qquad w(u) = e^{-u^2 / 2 s^2},

in [-1, 1]: +1 when every edge on the circle of radius :math:`r` about :math:`\mathbf c` is a
bright-inside edge pointing at the centre, -1 for dark discs, near 0 for a random texture. It
depends only on the direction of the gradient on the outline, not on the lamp, the highlight,
the face's texture or the contrast, and is three FFT correlations per radius (the gradient's two
components and its magnitude). It is the gradient-direction-weighted circular Hough vote.

**Sizes and polarity.** Candidates are the coherent peaks at either radius; each takes the
size nearest its outline radius (where the radial fall of grey level ends, outward of its
outermost strong part: a lit sphere's dark limb, a blurred step's far side), or none if
neither is within 30 %. The movie's polarity is the one under which more beads are accepted
over all the sample frames (:mod:`~shearseg.imaging.detect.learn`), and every frame is
bootstrapped with it.

The same coherence, scanned over trial diameters, estimates the diameters where a user does not
know them (:func:`~shearseg.imaging.detect.diameters.estimate_diameters`).

Units: pixels.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.fft as sfft
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from ._kernels import greedy_nms, local_maxima
from .detector import _bin
from .templates import SIZES

__all__ = ["radial_coherence"]

#: Most bootstrap candidates of one size examined per frame (the most coherent).
_MAX_BOOT = 300
#: An opposite edge near the centre stronger than this fraction of the outline marks a gap.
_SOLID = 1.2
#: A bead's edge ends where its radial gradient drops below this fraction of its maximum.
_OUTLINE_END = 0.1
#: A bootstrap bead's outline radius is within this log-distance of its size's radius.
_OUTLINE_TOL = math.log(1.3)
#: Large beads whose median coherence on their own ring, times the polarity, is below minus
#: this are a face inside a rim of the other polarity (:func:`_rimmed`).
_RIMMED = 0.5


# --- radial coherence -----------------------------------------------------------------------------


class _Gradient:
    """Spectra of the gradient components and magnitude of one (smoothed) image."""

    def __init__(self, img: NDArray[np.floating], pad: int) -> None:
        g = ndimage.gaussian_filter(np.asarray(img, np.float64), 1.0)
        gy, gx = np.gradient(g)
        mag = np.hypot(gy, gx)
        self.gy, self.gx = gy, gx
        self.shape = g.shape
        self.pad = pad
        self.fshape = (sfft.next_fast_len(g.shape[0] + pad, real=True),
                       sfft.next_fast_len(g.shape[1] + pad, real=True))
        self.spec = [sfft.rfft2(a, s=self.fshape, workers=1) for a in (gx, gy, mag)]
        self.floor = 1e-3 * float(np.median(mag) + mag.mean()) + 1e-12

    def coherence(self, r: float, strength: bool = False) -> Any:
        """:math:`C_r` on the image grid; with ``strength``, also the mean radial gradient on
        the ring (the numerator over the ring's weight), grey levels per px."""
        s = max(0.6, 0.06 * r)
        h = int(math.ceil(r + 3 * s))
        if h > self.pad:
            raise ValueError("radius beyond the padding")
        oy, ox = np.mgrid[-h:h + 1, -h:h + 1].astype(float)
        rho = np.hypot(oy, ox)
        w = np.exp(-0.5 * ((rho - r) / s) ** 2)
        w[rho == 0] = 0.0
        with np.errstate(invalid="ignore", divide="ignore"):
            ux = np.where(rho > 0, ox / rho, 0.0)
            uy = np.where(rho > 0, oy / rho, 0.0)
        P, Q = self.fshape
        rows, cols = self.shape

        def spec(k: NDArray[np.float64]) -> NDArray[np.complex128]:
            big = np.zeros((P, Q))
            big[:2 * h + 1, :2 * h + 1] = k
            return sfft.rfft2(np.roll(big, (-h, -h), axis=(0, 1)), workers=1)

        # convolution (not correlation) with w u: the vote of the edges at c - o along +o
        num = sfft.irfft2(self.spec[0] * spec(w * ux) + self.spec[1] * spec(w * uy),
                          s=self.fshape, workers=1)[:rows, :cols]
        den = sfft.irfft2(self.spec[2] * spec(w), s=self.fshape, workers=1)[:rows, :cols]
        c = num / (den + self.floor * w.sum())
        return (c, num / w.sum()) if strength else c


    def strength_at(self, iy: NDArray[np.int64], ix: NDArray[np.int64], r: float,
                    sectors: int = 0) -> NDArray[np.float64]:
        """Mean radial gradient on the ring of radius ``r`` about the grid points ``(iy, ix)``
        (the numerator of :math:`C_r` over the ring's weight; samples outside the image are
        left out); with ``sectors``, per angular sector ``(n, sectors)``."""
        s = max(0.6, 0.06 * r)
        h = int(math.ceil(r + 3 * s))
        oy, ox = np.mgrid[-h:h + 1, -h:h + 1].astype(float)
        rho = np.hypot(oy, ox)
        band = (np.abs(rho - r) <= 3 * s) & (rho > 0)
        oy, ox, rho = oy[band], ox[band], rho[band]
        w = np.exp(-0.5 * ((rho - r) / s) ** 2)
        py = iy[:, None] - oy.astype(int)[None, :]
        px = ix[:, None] - ox.astype(int)[None, :]
        rows, cols = self.shape
        ok = (py >= 0) & (py < rows) & (px >= 0) & (px < cols)
        py, px = np.clip(py, 0, rows - 1), np.clip(px, 0, cols - 1)
        v = (self.gx[py, px] * (ox / rho) + self.gy[py, px] * (oy / rho)) * w * ok
        if sectors:
            sec = (np.floor((np.arctan2(oy, ox) + np.pi) / (2 * np.pi) * sectors)
                   .astype(int) % sectors)
            out = np.zeros((iy.size, sectors))
            for k in range(sectors):
                m = sec == k
                out[:, k] = v[:, m].sum(axis=1) / np.maximum((w[m] * ok[:, m]).sum(axis=1),
                                                               1e-12)
            return out
        return v.sum(axis=1) / np.maximum((w * ok).sum(axis=1), 1e-12)


def radial_coherence(img: NDArray[np.floating], r_px: float) -> NDArray[np.float64]:
    """Radial coherence :math:`C_r` (module docstring) of ``img`` for the radius ``r_px``.

    Returns an array of the image's shape, in [-1, 1]: +1 at the centre of a bright disc of
    radius ``r_px``, -1 at that of a dark one.

    Examples
    --------
    >>> yy, xx = np.mgrid[0:64, 0:64]
    >>> img = (np.hypot(yy - 30.0, xx - 33.0) < 12).astype(float)
    >>> c = radial_coherence(img, 12.0)
    >>> [int(i) for i in np.unravel_index(np.argmax(c), c.shape)], round(float(c.max()), 1)
    ([30, 33], 1.0)
    >>> round(float(radial_coherence(1 - img, 12.0)[30, 33]), 1)
    -1.0
    """
    return _Gradient(img, int(math.ceil(r_px * 1.2 + 4))).coherence(r_px)


def _grid_index(y_px: NDArray[np.float64], x_px: NDArray[np.float64], b: int
                ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The search-grid points (binning ``b``) of frame positions ``(y_px, x_px)``: the inverse
    of the bootstrap's ``b * i + (b - 1) / 2``."""
    return (np.round((y_px - 0.5 * (b - 1)) / b).astype(int),
            np.round((x_px - 0.5 * (b - 1)) / b).astype(int))


def _bootstrap_gradient(img: NDArray[np.float32], d: dict[str, float], b: int
                        ) -> tuple[_Gradient, dict[str, Any], dict[str, Any]]:
    """The search-grid gradient of a frame and its coherence and strength maps per size."""
    work = _bin(img, b, img.shape[0] // b, img.shape[1] // b) if b > 1 else img
    grad = _Gradient(work, int(math.ceil(0.5 * d["L"] / b * 1.2 + 4)))
    maps, strength = {}, {}
    for s in SIZES:
        maps[s], strength[s] = grad.coherence(0.5 * d[s] / b, strength=True)
    return grad, maps, strength


def _vote(g: tuple[_Gradient, dict[str, Any], dict[str, Any]], d: dict[str, float], b: int,
          threshold: float) -> tuple[float, dict[str, tuple[NDArray, NDArray]]]:
    """``(vote, peaks)``: the polarity vote of a frame and the strong coherence peaks per size.

    ``vote`` is the sum of the radial gradients of the strong peaks of both sizes, weighted by
    their coherence to the fourth power: its sign is the beads' polarity (+1: brighter than
    their surround). A peak is strong where its radial gradient is at least a quarter of the
    strong beads' (flat, noisy background has a coherence but no strength)."""
    _grad, maps, strength = g
    peaks = {}
    vote = 0.0
    for s in SIZES:
        peaks[s] = iy, ix = _strong_peaks(maps[s], strength[s], threshold)
        # weighted by |C|^4: clean circles (beads) outvote the concave gaps between beads,
        # which look like beads of the other polarity but are less round
        vote += float(np.sum(strength[s][iy, ix]
                             * np.abs(maps[s][iy, ix]).astype(np.float32).astype(float) ** 4))
    return vote, peaks


def _strong_peaks(coherence: NDArray[np.floating], strength: NDArray[np.floating],
                  threshold: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Grid points ``(iy, ix)`` of the local maxima of ``|coherence|`` of at least
    ``threshold`` whose radial gradient (``strength``) is at least a quarter of the strong
    peaks' (the 90th percentile): flat, noisy background has a coherence but no strength."""
    a = np.abs(coherence).astype(np.float32)
    iy, ix = local_maxima(a, threshold, 1)
    m = strength[iy, ix]
    ref = float(np.quantile(np.abs(m), 0.9)) if m.size else 0.0
    strong = np.abs(m) >= 0.25 * ref
    return iy[strong], ix[strong]


def _rimmed(grads: list[tuple[_Gradient, dict[str, Any], dict[str, Any]]],
            beads: list[dict[str, tuple[NDArray, NDArray]]], b: int, pol: float) -> bool:
    """Whether the large bootstrap ``beads`` (px, one dict per frame of ``grads``) are a face
    inside a rim of the other polarity: the median of ``pol`` times their coherence on their
    own ring below ``-_RIMMED``.

    A glass sphere in backlight is a bright lens inside a dark rim. It is found by its lens's
    edge, inside its radius (a large one on the small ring); on its own ring the edge is the
    rim's far side, a dark bead's (backlit glass: -0.73, rendered rings -0.75; beads of one
    tone +0.45 ... +0.84, front-lit glass -0.15 ... +0.14). One material under one light:
    the small beads look so too."""
    v = []
    for (_grad, maps, _strength), bd in zip(grads, beads, strict=True):
        iy, ix = _grid_index(*bd["L"], b)
        v.append(pol * maps["L"][iy, ix])
    allv = np.concatenate(v) if v else np.empty(0)
    return bool(allv.size >= 5 and np.median(allv) < -_RIMMED)


def _bootstrap(g: tuple[_Gradient, dict[str, Any], dict[str, Any]], d: dict[str, float],
               b: int, threshold: float, pol: float, own_outline: bool = False,
               rimmed: bool = False) -> tuple[dict[str, tuple[NDArray, NDArray]], float]:
    """Confident beads of each size by radial coherence: ``({size: (y, x)}, vote)``, px.

    ``g`` is :func:`_bootstrap_gradient` of the frame, ``pol`` the movie's polarity (peaks of
    the other polarity are left out: the ring of neighbours around a bead of a hexagonal
    packing looks like a bead of the other polarity). Each candidate's size is decided by its
    outline radius (:func:`_outline_radii`); a bead must have no strong opposite edge near its
    centre and an outline all round, and a small one inside a large one is dropped. With
    ``own_outline``, a large bead's outline is looked for all round at its own outline radius
    (:func:`_round_at_own_outline`) instead of inside the size's radius. With ``rimmed`` (the
    beads are a face inside a rim of the other polarity: :func:`_rimmed`), small candidates
    are also the coherent peaks on the ring of half the small radius, and a small bead must be
    of the other polarity on its own ring (its rim), as the large ones are."""
    grad, maps, _strength = g
    vote, peaks = _vote(g, d, b, threshold)
    if own_outline:
        peaks["L"] = _vote(g, d, b, _OWN_THRESHOLD * threshold)[1]["L"]
    # candidates of either size: coherent peaks of that polarity on either size's ring (the
    # shaded face of a large bead is coherent on the small ring too), one per place
    cy, cx, cv = [], [], []
    for s in SIZES:
        iy, ix = peaks[s]
        c = pol * maps[s][iy, ix]
        win = c >= (_OWN_THRESHOLD * threshold if own_outline and s == "L" else threshold)
        cy.append(iy[win])
        cx.append(ix[win])
        cv.append(c[win].astype(float))
    if rimmed:
        # a lens inside a dark rim is of the movie's polarity only inside its radius: the large
        # ones are found by their face's edge on the small ring (half their radius), the small
        # ones need the ring of half theirs
        c_half, m_half = grad.coherence(0.25 * d["S"] / b, strength=True)
        iy, ix = _strong_peaks(c_half, m_half, threshold)
        c = pol * c_half[iy, ix]
        win = c >= threshold
        cy.append(iy[win])
        cx.append(ix[win])
        cv.append(c[win].astype(float))
    iy, ix, v = np.concatenate(cy), np.concatenate(cx), np.concatenate(cv)
    keep = np.flatnonzero(greedy_nms(iy.astype(float), ix.astype(float), v, 0.5 * d["S"] / b))
    if keep.size > 2 * _MAX_BOOT:  # the most coherent: all the learning needs, and cheaper
        keep = keep[np.argsort(-v[keep], kind="mergesort")[:2 * _MAX_BOOT]]
    iy, ix, v = iy[keep], ix[keep], v[keep]
    out: dict[str, tuple[NDArray, NDArray]] = {s: (np.empty(0), np.empty(0)) for s in SIZES}
    if iy.size == 0:
        return out, vote
    # the outline decides the size: where the bead's fall (rise, for dark beads) of grey level
    # with the radius ends, outward of its steepest part. That is the dark limb of a lit
    # sphere, the far side of a blurred step, the outer side of a bright rim; never its
    # shaded face (which falls over most of its radius) or the ring of its neighbours
    r_out = _outline_radii(grad, iy, ix, pol, 0.5 * d["S"] / b, 0.5 * d["L"] / b) * b
    dev = {s: np.abs(np.log(r_out / (0.5 * d[s]))) for s in SIZES}
    label = np.where(dev["S"] < dev["L"], "S", "L")
    fits = np.minimum(dev["S"], dev["L"]) < _OUTLINE_TOL
    taken_y: NDArray[np.float64] = np.empty(0)
    taken_x: NDArray[np.float64] = np.empty(0)
    for s in ("L", "S"):
        m = fits & (label == s)
        jy, jx, jv, jr = iy[m], ix[m], v[m], r_out[m]
        if jy.size:
            # a bead has no strong edge of the other polarity near its centre; the ring of
            # beads around a gap or a vacancy has (the gap's own edge)
            inner = np.exp(np.linspace(math.log(0.15 * d[s]), math.log(0.275 * d[s]), 4)) / b
            worst = np.min([pol * grad.strength_at(jy, jx, r) for r in inner], axis=0)
            # an outline all round (not a straight edge, not a bead cut by the frame): the
            # grey level falls towards the outline in at least 7 of 8 sectors
            sec = np.sum([pol * grad.strength_at(jy, jx, f * 0.5 * d[s] / b, sectors=8)
                          for f in (0.7, 0.85)], axis=0)
            top = np.abs(sec).max(axis=1)
            solid = worst > -_SOLID * np.maximum(sec.mean(axis=1), 0.0)
            round_ = (sec > 0.25 * top[:, None]).sum(axis=1) >= 7
            if own_outline and s == "L":
                round_ = _round_at_own_outline(grad, jy, jx, jr / b, pol)
            ok = solid & round_
            if rimmed and s == "S":
                # one material, one light: a small bead is rimmed as the large ones are; a
                # place of the movie's polarity on the small ring is the bright gap that the
                # rims of the beads around it ring (backlit glass: every small bootstrap bead
                # before, 0 of ~80 within 3 px of a small bead)
                ok &= pol * maps["S"][jy, jx] < 0
            jy, jx, jv, jr = jy[ok], jx[ok], jv[ok], jr[ok]
        y = b * jy + 0.5 * (b - 1)
        x = b * jx + 0.5 * (b - 1)
        # the best outlines first: the closest to the size's radius, then the most coherent
        rank = jv * np.exp(-np.abs(np.log(jr / (0.5 * d[s]))) / _OUTLINE_TOL)
        nms = greedy_nms(y.astype(float), x.astype(float), rank, 0.8 * d[s])
        y, x = y[nms], x[nms]
        if s == "S" and taken_y.size and y.size:
            dd = cKDTree(np.c_[taken_y, taken_x]).query(np.c_[y, x])[0]
            ok = dd >= 0.5 * d["L"]
            y, x = y[ok], x[ok]
        out[s] = (y.astype(float), x.astype(float))
        if s == "L":
            taken_y, taken_x = y, x
    return out, vote


#: Fractions of a bead's own outline radius at which :func:`_round_at_own_outline` looks.
_OWN_OUTLINE_AT = (0.8, 0.9)
#: With that test, large candidates need this fraction of the coherence threshold.
_OWN_THRESHOLD = 0.75
def _round_at_own_outline(grad: _Gradient, iy: NDArray[np.int64], ix: NDArray[np.int64],
                          r_out: NDArray[np.float64], pol: float) -> NDArray[np.bool_]:
    """Whether each bead about the grid points ``(iy, ix)`` has an outline all round on its
    own outline radius ``r_out`` (grid px): the grey level falls towards it (``pol``) in at
    least 7 of 8 sectors of the rings at 0.8 and 0.9 ``r_out`` (the inner half of a blurred
    edge: :func:`_outline_radii` puts the outline at the edge's outer end).

    The test of :func:`_bootstrap` looks at 0.7 and 0.85 of the size's radius, inside the
    outline: on a plain face (a lens, a shaded sphere) the grey level falls there all round,
    but on a textured one (a loaded photoelastic disc's fringes) it rises and falls with the
    texture and the test fails. On the edge itself only the bead's own outline is seen.
    """
    out = np.zeros(iy.size, bool)
    # rings of one radius per 0.25 grid px: a handful of calls instead of one per bead
    key = np.round(4 * r_out).astype(int)
    for k in np.unique(key):
        m = key == k
        sec = np.sum([pol * grad.strength_at(iy[m], ix[m], f * 0.25 * k, sectors=8)
                      for f in _OWN_OUTLINE_AT], axis=0)
        top = np.abs(sec).max(axis=1)
        out[m] = (sec > 0.25 * top[:, None]).sum(axis=1) >= 7
    return out


def _outline_radii(grad: _Gradient, iy: NDArray[np.int64], ix: NDArray[np.int64], pol: float,
                   r_small: float, r_large: float) -> NDArray[np.float64]:
    """Outline radius of the bead about each grid point ``(iy, ix)``, grid px.

    The mean radial gradient (with the polarity ``pol``: positive where the grey level falls
    outward for bright beads) on rings of radii 0.5 ``r_small`` ... 1.3 ``r_large``; the outline
    is where it first drops below ``_OUTLINE_END`` of its maximum outward of that maximum
    (linearly interpolated): the end of the bead's edge, whatever its shape.
    """
    radii = np.exp(np.linspace(math.log(0.5 * r_small), math.log(1.3 * r_large), 24))
    prof = np.stack([pol * grad.strength_at(iy, ix, r) for r in radii])  # (radii, points)
    peak = prof.max(axis=0)
    # the outermost strong fall (at least half the steepest): the bead's edge, not a fringe or
    # a highlight inside it
    strong = prof >= 0.5 * peak[None, :]
    k0 = radii.size - 1 - np.argmax(strong[::-1], axis=0)
    below = (prof <= _OUTLINE_END * peak[None, :]) & (np.arange(radii.size)[:, None] > k0)
    k1 = np.where(below.any(axis=0), np.argmax(below, axis=0), radii.size - 1)
    kp = np.maximum(k1 - 1, 0)
    cols = np.arange(iy.size)
    a, c = prof[kp, cols], prof[k1, cols]
    lim = _OUTLINE_END * peak
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.clip(np.where(a > c, (a - lim) / (a - c), 1.0), 0.0, 1.0)
    return radii[kp] + f * (radii[k1] - radii[kp])
