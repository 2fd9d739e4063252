r"""The lighting-independent bootstrap of the learning, and the estimate of the diameters.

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

**Diameters** (:func:`estimate_diameters`): the coherence scanned over trial diameters.

Units: pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.fft as sfft
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from ..._io import to_jsonable
from ...errors import InputError
from ._kernels import greedy_nms, local_maxima
from .detector import _bin
from .templates import SIZES

__all__ = ["DiameterEstimate", "estimate_diameters", "radial_coherence"]

#: Most bootstrap candidates of one size examined per frame (the most coherent).
_MAX_BOOT = 300
#: An opposite edge near the centre stronger than this fraction of the outline marks a gap.
_SOLID = 1.2
#: A bead's edge ends where its radial gradient drops below this fraction of its maximum.
_OUTLINE_END = 0.1
#: A bootstrap bead's outline radius is within this log-distance of its size's radius.
_OUTLINE_TOL = math.log(1.3)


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


# --- diameters -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class DiameterEstimate:
    """The bead diameters that dominate a frame (:func:`estimate_diameters`).

    Attributes
    ----------
    diameters_px : tuple of float
        The one or two dominant diameters, px, smallest first.
    counts : tuple of int
        Beads of each dominant diameter.
    scan_d_px, scan_counts : tuple
        Every trial diameter, px, and the beads found at it.
    """

    diameters_px: tuple[float, ...]
    counts: tuple[int, ...]
    scan_d_px: tuple[float, ...]
    scan_counts: tuple[int, ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return to_jsonable({"diameters_px": self.diameters_px, "counts": self.counts,
                            "scan_d_px": self.scan_d_px, "scan_counts": self.scan_counts})

    def report(self) -> str:
        """A readable summary."""
        if not self.diameters_px:
            return "No beads found at any trial diameter."
        parts = [f"d = {d:.1f} px ({n} beads)" for d, n in
                 zip(self.diameters_px, self.counts, strict=True)]
        return "Dominant bead diameters: " + ", ".join(parts)


def _scale_space_peaks(
    img: NDArray[np.floating], d_px: NDArray[np.float64], threshold: float
) -> NDArray[np.float64]:
    """``(y, x, d, |C|)`` (px) of the maxima of ``|C_r|`` over position and trial diameter
    (not at the ends of the scan), strongest first, none inside a stronger one's disc."""
    rows, cols = img.shape
    best = np.zeros((rows, cols), np.float32)
    best_w = np.zeros((rows, cols), np.float32)
    arg = np.zeros((rows, cols), np.int64)
    grads: dict[int, _Gradient] = {}
    for k, d in enumerate(d_px):
        # a grid on which the ring is 6-12 px in radius: cheap and still sampled finely
        b = max(1, int(0.5 * d // 6))
        if b not in grads:
            work = _bin(np.asarray(img, np.float32), b, rows // b, cols // b) if b > 1 \
                else np.asarray(img, np.float32)
            r_top = 0.5 * float(d_px[min(len(d_px) - 1, k + 40)]) / b
            grads[b] = _Gradient(work, int(math.ceil(min(r_top, 13.0) * 1.2 + 4)))
        g = grads[b]
        cc, mm = g.coherence(0.5 * d / b, strength=True)
        # the scale of a bead: where coherence times radial gradient is largest (its edge, not
        # its shaded face, which is coherent at every radius under a lamp in front)
        maps = []
        for a in (np.abs(cc), np.abs(cc * mm)):
            a = a.astype(np.float32)
            if b > 1:
                a = np.kron(a, np.ones((b, b), np.float32))
                full = np.zeros((rows, cols), np.float32)
                full[:a.shape[0], :a.shape[1]] = a
                a = full
            maps.append(a)
        c, w = maps
        np.maximum(best, c, out=best)
        better = w > best_w
        best_w[better] = w[better]
        arg[better] = k
    iy, ix = local_maxima(best, threshold, 1)
    if iy.size == 0:
        return np.empty((0, 4))
    ks = arg[iy, ix]
    inner = (ks > 0) & (ks < len(d_px) - 1)
    iy, ix, ks = iy[inner], ix[inner], ks[inner]
    d = d_px[ks]
    v = best[iy, ix].astype(float)
    order = np.argsort(-v, kind="mergesort")
    iy, ix, d, v = iy[order], ix[order], d[order], v[order]
    kept = np.zeros(iy.size, bool)
    tree = cKDTree(np.c_[iy, ix]) if iy.size else None
    taken = np.zeros(iy.size, bool)
    for j in range(iy.size):
        if taken[j]:
            continue
        kept[j] = True
        assert tree is not None
        for q in tree.query_ball_point([iy[j], ix[j]], 0.4 * d[j]):
            taken[q] = True
    return np.c_[iy[kept], ix[kept], d[kept], v[kept]]


def estimate_diameters(
    frame: NDArray[np.floating],
    d_min_px: float = 10.0,
    d_max_px: float | None = None,
    threshold: float = 0.6,
) -> DiameterEstimate:
    """Estimate the one or two dominant bead diameters of a frame, px.

    A scan of the radial coherence over trial diameters 5 % apart from ``d_min_px`` to
    ``d_max_px`` (default a quarter of the smaller frame side), each on a grid where the ring is
    6-12 px in radius: each bead is a maximum over position and diameter, and the diameters
    found most often are reported. Lighting, polarity and texture do not matter (see the
    module docstring).

    Parameters
    ----------
    frame : 2-D array
        Grey-level frame.
    d_min_px, d_max_px : float
        Range of trial diameters, px.
    threshold : float
        Smallest coherence of a bead (in [0, 1]).

    Returns
    -------
    DiameterEstimate

    Examples
    --------
    Six beads of 24 px and three of 48 px (a suggestion to start from: the large size of a few
    shaded spheres comes out up to a quarter low, see docs/detection.md):

    >>> import numpy as np
    >>> from shearseg.imaging.synth import render_frame
    >>> xs = np.r_[np.arange(6) * 40 + 30, np.arange(3) * 80 + 50]
    >>> ys = np.r_[np.full(6, 30.0), np.full(3, 110.0)]
    >>> rs = np.r_[np.full(6, 12.0), np.full(3, 24.0)]
    >>> img = render_frame(xs, ys, rs, (160, 280), noise=0.01, rng=np.random.default_rng(2))
    >>> est = estimate_diameters(img)
    >>> [round(d / 24) for d in est.diameters_px]
    [1, 2]
    """
    img = np.asarray(frame, float)
    if img.ndim != 2:
        raise InputError(f"frame: expected a 2-D grey-level image, got shape {img.shape}")
    d_max = min(img.shape) / 4 if d_max_px is None else float(d_max_px)
    if not 4 <= d_min_px < d_max:
        raise InputError(f"d_min_px = {d_min_px:g}, d_max_px = {d_max:g}: expected "
                         "4 <= d_min_px < d_max_px (px)")
    step = math.log(1.05)
    d_scan = np.exp(np.arange(math.log(d_min_px) - step, math.log(d_max) + step + 1e-9, step))
    peaks = _scale_space_peaks(img, d_scan, threshold)
    counts = np.array([int((peaks[:, 2] == d).sum()) for d in d_scan], int) if len(peaks) \
        else np.zeros(d_scan.size, int)
    modes: list[tuple[float, int]] = []
    c = counts.astype(float)
    smooth = np.convolve(np.pad(c, 1), [1.0, 1.0, 1.0], mode="valid")
    for k in np.argsort(-smooth, kind="mergesort"):
        if smooth[k] < max(3.0, 0.1 * smooth.max()):
            break
        if any(abs(math.log(d_scan[k] / d)) < math.log(1.25) for d, _ in modes):
            continue
        lo, hi = max(k - 1, 0), min(k + 2, len(c))
        wsum = c[lo:hi].sum()
        d = float((d_scan[lo:hi] * c[lo:hi]).sum() / wsum) if wsum else float(d_scan[k])
        modes.append((d, int(round(smooth[k]))))
        if len(modes) == 2:
            break
    modes.sort()
    return DiameterEstimate(tuple(m[0] for m in modes), tuple(m[1] for m in modes),
                            tuple(float(d) for d in d_scan), tuple(int(n) for n in counts))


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
        a = np.abs(maps[s]).astype(np.float32)
        iy, ix = local_maxima(a, threshold, 1)
        m = strength[s][iy, ix]
        ref = float(np.quantile(np.abs(m), 0.9)) if m.size else 0.0
        strong = np.abs(m) >= 0.25 * ref
        peaks[s] = (iy[strong], ix[strong])
        # weighted by |C|^4: clean circles (beads) outvote the concave gaps between beads,
        # which look like beads of the other polarity but are less round
        vote += float(np.sum(m[strong] * a[iy[strong], ix[strong]].astype(float) ** 4))
    return vote, peaks


def _bootstrap(g: tuple[_Gradient, dict[str, Any], dict[str, Any]], d: dict[str, float],
               b: int, threshold: float, pol: float
               ) -> tuple[dict[str, tuple[NDArray, NDArray]], float]:
    """Confident beads of each size by radial coherence: ``({size: (y, x)}, vote)``, px.

    ``g`` is :func:`_bootstrap_gradient` of the frame, ``pol`` the movie's polarity (peaks of
    the other polarity are left out: the ring of neighbours around a bead of a hexagonal
    packing looks like a bead of the other polarity). Each candidate's size is decided by its
    outline radius (:func:`_outline_radii`); a bead must have no strong opposite edge near its
    centre and an outline all round, and a small one inside a large one is dropped."""
    grad, maps, _strength = g
    vote, peaks = _vote(g, d, b, threshold)
    # candidates of either size: coherent peaks of that polarity on either size's ring (the
    # shaded face of a large bead is coherent on the small ring too), one per place
    cy, cx, cv = [], [], []
    for s in SIZES:
        iy, ix = peaks[s]
        c = pol * maps[s][iy, ix]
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
            ok = solid & round_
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
