r"""Learning the beads' appearance from the movie, and estimating their diameters.

**Bootstrap, independent of the lighting.** The frame is smoothed (Gaussian, 1 px of the search
grid) and its gradient :math:`\mathbf g` taken. For a trial radius :math:`r`, the *radial
coherence* at a point :math:`\mathbf c` is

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
over all the sample frames, and every frame is bootstrapped with it.

**Templates.** Confident beads of each size (the large ones first, a small one inside a large
one dropped) are centred on the circle through their outline along rays
(:mod:`~shearseg.imaging.detect.outline`), their patches resampled on a grid centred there,
the pixels that belong to an accepted neighbour masked, and the per-pixel median taken: the
mean bead image of that size, re-centred on its own outline (so a highlight does not shift
positions; a lamp from one side still does, by the shadowed side's outline).

**Iteration.** The templates become the matched filters of a detector; it re-detects the
sample frames, the templates are re-averaged from its detections, and so on until the
detections settle (two or three passes). The result is fixed for the whole run.

Units: pixels.
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.fft as sfft
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError, cKDTree

from ..._io import to_jsonable
from ...errors import InputError
from ._kernels import bead_patches, compact_weight_table, greedy_nms, local_maxima, refine_table
from .detector import Detector, _bin, _ring_table
from .outline import outline_centres, symmetry_centre
from .templates import (
    SIZES,
    Appearance,
    choose_ring,
    edge_sigma_px,
    outline_radius_px,
    support_radius_px,
)

__all__ = ["DiameterEstimate", "estimate_diameters", "learn_appearance", "radial_coherence"]

log = logging.getLogger("shearseg.detect")

#: Most beads of one size averaged into a template (a random subset beyond).
_MAX_BEADS = 300
#: Most bootstrap candidates of one size examined per frame (the most coherent).
_MAX_BOOT = 300
#: An opposite edge near the centre stronger than this fraction of the outline marks a gap.
_SOLID = 1.2
#: A bead's edge ends where its radial gradient drops below this fraction of its maximum.
_OUTLINE_END = 0.1
#: A bootstrap bead's outline radius is within this log-distance of its size's radius.
_OUTLINE_TOL = math.log(1.3)
#: A template's centre on the ring is kept where it is this close to the rays' centre, px.
#: (Since the detector aligns every bead to its template, the template's centre is every
#: bead's: on a disc lit from 30 deg the ring's centre, 0.5 px from the rays', is the truer
#: one; on front-lit glass the two are 2.5-3.5 px apart and the rays' stands.)
_RING_AGREE = 0.75
#: A template whose antisymmetric part is below this fraction of its variance is centred on
#: its point of symmetry (measured: 0.001-0.017 for backlit, lens, ring and textured looks,
#: 0.03-0.12 for front-lit glass).
_SYMMETRIC = 0.02
#: ... and one whose antisymmetric part exceeds this while the other size's is below
#: ``_SYMMETRIC`` was learned from what is not a bead (rings: 0.31 against 0.003; a bead lit
#: from one side reaches 0.12, front-lit glass at 60 deg).
_BROKEN = 0.2
#: A size is learned only when found at least this often relative to the other size.
_MIN_FRACTION = {"S": 0.1, "L": 0.02}
#: Most neighbours masked in each patch.
_MAX_NEIGHBOURS = 12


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


# --- the templates -------------------------------------------------------------------------------


def _outline_refine(img: NDArray[np.float32], y: NDArray[np.float64], x: NDArray[np.float64],
                    r_px: float, polarity: int, steps: int = 12,
                    sigma_px: float = math.sqrt(0.25 + 1 / 12)) -> tuple[NDArray, NDArray]:
    """Newton steps on the ring of radius ``r_px`` (the detector's refinement), from up to
    ``0.25 r_px`` away; a centre that runs further keeps its start."""
    if y.size == 0:
        return y, x
    offy, offx, weights = _ring_table(r_px, sigma_px)
    table = compact_weight_table(offy, offx, weights, img.shape[1])
    rimg = np.ascontiguousarray(img if polarity > 0 else np.negative(img), np.float32)
    y1, x1 = y.astype(float).copy(), x.astype(float).copy()
    for _ in range(steps):
        y1, x1 = refine_table(rimg, y1, x1, *table, 0.1, 1.0)
    ok = np.hypot(y1 - y, x1 - x) <= max(2.0, 0.25 * r_px)
    return np.where(ok, y1, y), np.where(ok, x1, x)


def _centre_on_outline(t: NDArray[np.float32], r_px: float, polarity: int
                       ) -> tuple[NDArray[np.float32], float]:
    """The template resampled so that its centre is the middle pixel: its point of symmetry
    where it has one (``_SYMMETRIC``), else the centre of its outline; and the antisymmetric
    fraction ``q`` of its variance (:func:`~.outline.symmetry_centre`)."""
    from .templates import _outside_level

    h = t.shape[0] // 2
    fill = _outside_level(t.astype(float), r_px)
    src = np.where(np.isfinite(t), t, fill).astype(np.float32)
    pad = np.pad(src, h, mode="constant", constant_values=fill)
    c0 = np.array([2.0 * h])
    ry, rx, _r = outline_centres(pad, c0, c0, r_px, polarity)
    # the ring (the detector's refinement) sharpens the centre where it agrees with the rays;
    # where it runs off, the outline is no edge for it (a lit sphere's limb is a dark valley)
    # and the rays' centre stands
    cy, cx = _outline_refine(pad, ry, rx, r_px, polarity)
    if math.hypot(float(cy[0] - ry[0]), float(cx[0] - rx[0])) > _RING_AGREE:
        cy, cx = ry, rx
    dy, dx = float(cy[0]) - 2 * h, float(cx[0]) - 2 * h
    # a bead that looks alike from every side is point-symmetric about its centre: that centre
    # holds whatever the look (a lens's bright spot, fringes, a rim), where the outline along
    # rays can be led astray by them
    sy, sx, q = symmetry_centre(pad, r_px)
    if q < _SYMMETRIC:
        dy, dx = sy, sx
    if dy == 0.0 and dx == 0.0:
        return t, q
    off = np.arange(-h, h + 1, dtype=float)
    yy, xx = np.meshgrid(off + 2 * h + dy, off + 2 * h + dx, indexing="ij")
    out = ndimage.map_coordinates(pad, [yy, xx], order=1, mode="nearest").astype(np.float32)
    nan = ndimage.map_coordinates(np.pad((~np.isfinite(t)).astype(float), h, constant_values=1),
                                  [yy, xx], order=1, mode="nearest") > 0.5
    out[nan] = np.nan
    return out, q


def _patches(img: NDArray[np.float32], y: NDArray[np.float64], x: NDArray[np.float64],
             r_self: float, h: int, ny: NDArray[np.float64], nx: NDArray[np.float64],
             nr: NDArray[np.float64]) -> NDArray[np.float32]:
    """Patches centred on ``(y, x)``, neighbours masked (:func:`_kernels.bead_patches`)."""
    k = min(_MAX_NEIGHBOURS + 1, ny.size)
    if k:
        reach = h + float(nr.max())
        dist, idx = cKDTree(np.c_[ny, nx]).query(np.c_[y, x], k=k, distance_upper_bound=reach)
        idx = np.where(np.isfinite(dist), idx, -1).reshape(y.size, k).astype(np.int64)
    else:
        idx = -np.ones((y.size, 1), np.int64)
    return bead_patches(img, y.astype(float), x.astype(float), float(r_self), int(h), idx,
                        ny.astype(float), nx.astype(float), nr.astype(float))


def _median_template(patches: list[NDArray[np.float32]]) -> NDArray[np.float32]:
    """Per-pixel median over the patches, NaN samples left out (NaN where all are)."""
    stack = np.sort(np.concatenate(patches), axis=0)  # NaN sort last
    n = np.isfinite(stack).sum(axis=0)
    lo = np.take_along_axis(stack, np.maximum((n - 1) // 2, 0)[None], axis=0)[0]
    hi = np.take_along_axis(stack, np.maximum(n // 2, 0)[None], axis=0)[0]
    return np.where(n > 0, 0.5 * (lo + hi), np.nan).astype(np.float32)


def _scaled(t: NDArray[np.float32], factor: float, h: int) -> NDArray[np.float32]:
    """Template ``t`` magnified by ``factor`` about its centre onto a (2h+1)^2 grid."""
    c = t.shape[0] // 2
    off = np.arange(-h, h + 1, dtype=float) / factor + c
    fill = float(np.nanmedian(t))
    src = np.where(np.isfinite(t), t, fill)
    yy, xx = np.meshgrid(off, off, indexing="ij")
    return ndimage.map_coordinates(src, [yy, xx], order=1, mode="nearest").astype(np.float32)


def _sample_positions(n: int, positions: Sequence[int] | None, n_frames: int) -> list[int]:
    pos = list(range(n)) if positions is None else list(positions)
    if len(pos) <= n_frames:
        return pos
    idx = np.unique(np.linspace(0, len(pos) - 1, n_frames).round().astype(int))
    return [pos[i] for i in idx]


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


def learn_appearance(
    source: Any,
    d_small_px: float,
    d_large_px: float,
    frames: Sequence[int] | None = None,
    n_frames: int = 6,
    n_iter: int = 2,
    threshold: float = 0.5,
    **detector_kw: Any,
) -> Appearance:
    """Learn the mean image of each bead size from a sample of frames (module docstring).

    Parameters
    ----------
    source : sequence of 2-D arrays or FrameSource
        The movie (``len`` and integer indexing).
    d_small_px, d_large_px : float
        Bead diameters, px.
    frames : sequence of int, optional
        Positions to sample from (default all); ``n_frames`` of them, evenly spread, are used.
    n_frames : int
        Frames learned on.
    n_iter : int
        Most re-detection passes after the bootstrap (stops earlier once settled).
    threshold : float
        Smallest radial coherence of a bootstrap bead, in [0, 1].
    **detector_kw
        Settings of the :class:`Detector` used to re-detect (``binning``, ``min_score``...).

    Returns
    -------
    Appearance
        With ``method`` ``"learned"`` for each size found, ``"scaled"`` for a size that was
        not (the other size's template magnified), or ``"disc"`` for both when no bead was
        found at all (the analytic bright-disc kernels are used then).

    Warns
    -----
    UserWarning
        When a size is almost never found, or its outline is far from the given diameter.
    """
    d = {"S": float(d_small_px), "L": float(d_large_px)}
    probe = Detector(d["S"], d["L"], _first_shape(source), **detector_kw)
    b = probe.binning
    sample = _sample_positions(len(source), frames, n_frames)
    imgs = []
    for pos in sample:
        try:
            imgs.append(probe._check_frame(source[pos], pos))
        except InputError as exc:  # a bad frame is left out of the learning, not fatal here
            log.info("learn_appearance: frame %s left out (%s)", pos, exc)
    h = {s: int(math.ceil(support_radius_px(d[s]))) + 1 for s in SIZES}
    grads = [_bootstrap_gradient(img, d, b) for img in imgs]
    # one polarity for the movie (one lamp, one kind of bead): the one under which the
    # bootstrap accepts more beads (an outline of a bead's size all round) over all the sample
    # frames, ties by the sign of the summed coherence votes; every frame's bootstrap with it
    # (a frame on its own polarity would bring beads of another look into the templates: more
    # frames, worse templates)
    boots = {p: [_bootstrap(g, d, b, threshold, p)[0] for g in grads] for p in (1, -1)}
    n_boot = {p: sum(len(bd[s][0]) for bd in boots[p] for s in SIZES) for p in (1, -1)}
    if n_boot[1] == n_boot[-1]:
        pol = -1 if sum(_vote(g, d, b, threshold)[0] for g in grads) < 0 else 1
    else:
        pol = 1 if n_boot[1] > n_boot[-1] else -1
    log.info("learn_appearance: bootstrap beads %d (bright) / %d (dark)", n_boot[1], n_boot[-1])
    polarity = {"S": pol, "L": pol}
    beads = boots[pol]

    app: Appearance | None = None
    q_app: dict[str, float] = {}
    found = {"S": 0, "L": 0}
    for it in range(n_iter + 2):
        # centres on the outline, then patches with every known neighbour masked
        patches: dict[str, list[NDArray[np.float32]]] = {"S": [], "L": []}
        counts = {"S": 0, "L": 0}
        rng = np.random.default_rng(it)
        for img, bd in zip(imgs, beads, strict=True):
            cen = {}
            for s in SIZES:
                y, x = bd[s]
                r = app.r_fit_px[s] if app is not None and app.method[s] == "learned" \
                    and abs(app.diameter_ratio(s) - 1) <= 0.15 else 0.5 * d[s]
                cen[s] = (y, x) if it else outline_centres(img, y, x, r, polarity[s])[:2]
            ally = np.concatenate([cen[s][0] for s in SIZES])
            allx = np.concatenate([cen[s][1] for s in SIZES])
            allr = np.concatenate([np.full(cen[s][0].size, 0.5 * d[s]) for s in SIZES])
            for s in SIZES:
                y, x = cen[s]
                counts[s] += y.size
                cap = max(_MAX_BEADS // max(len(imgs), 1), 20)
                if y.size > cap:
                    pick = rng.choice(y.size, cap, replace=False)
                    y, x = y[pick], x[pick]
                if y.size:
                    patches[s].append(_patches(img, y, x, 0.5 * d[s], h[s], ally, allx, allr))
        app, q_app = _assemble(d, patches, polarity, h, counts, source, app, q_app)
        if app is None:
            break
        app = choose_ring(app, probe.sigma_px)
        det = Detector(d["S"], d["L"], imgs[0].shape, appearance=app, **detector_kw)
        new = []
        found = {"S": 0, "L": 0}
        spacing: dict[str, list[NDArray[np.float64]]] = {"S": [], "L": []}
        for img in imgs:
            arr = det.detect_arrays(img)
            sel = {}
            for s in SIZES:
                m = arr["size"] == s
                found[s] += int(m.sum())
                if m.sum() >= 2:
                    xy = np.c_[arr["x_px"][m], arr["y_px"][m]]
                    spacing[s].append(cKDTree(xy).query(xy, k=2)[0][:, 1])
                sc = arr["score"][m]
                # confident: the upper three quarters of the scores of that size
                ok = sc >= np.quantile(sc, 0.25) if sc.size >= 8 else np.ones(sc.size, bool)
                sel[s] = (arr["y_px"][m][ok], arr["x_px"][m][ok])
            new.append(sel)
        settled = it > 0 and all(
            abs(sum(len(n[s][0]) for n in new) - sum(len(o[s][0]) for o in beads))
            <= 0.002 * max(sum(len(o[s][0]) for o in beads), 1) for s in SIZES)
        # a size first seen by the detector (its template was rescaled) is learned once more
        relearn = any(app.method[s] == "scaled" and found[s] >= 5
                      and found[s] >= _MIN_FRACTION[s] * found["L" if s == "S" else "S"]
                      for s in SIZES)
        beads = new
        if (settled or it >= n_iter) and not (relearn and it < n_iter + 1):
            break
    if app is None:
        _warn("no bead of either size was found confidently in the sample frames; the "
              "analytic bright-disc kernels are used (check d_small_px and d_large_px)")
        return _disc_appearance(d, h, str(getattr(source, "name", "")))
    _check(app, found, len(imgs), {s: float(np.median(np.concatenate(v))) if v else math.nan
                                   for s, v in spacing.items()})
    return app


def _first_shape(source: Any) -> tuple[int, int]:
    shape = getattr(source, "shape", None)
    if shape is not None and len(shape) in (2, 3):
        return (int(shape[-2]), int(shape[-1]))
    if len(source) == 0:
        raise InputError("source: contains no frames")
    s = np.asarray(source[0]).shape
    return (int(s[0]), int(s[1]))


def _assemble(d: dict[str, float], patches: dict[str, list[NDArray[np.float32]]],
              polarity: dict[str, int], h: dict[str, int], counts: dict[str, int],
              source: Any, previous: Appearance | None = None,
              q_previous: dict[str, float] | None = None
              ) -> tuple[Appearance | None, dict[str, float]]:
    n = {s: sum(p.shape[0] for p in patches[s]) for s in SIZES}
    if max(n.values()) < 5:
        return None, {}
    # a size found far less often than the other is clutter (walls, marks, specks look small;
    # a packing of equal volumes of beads twice as large still has one large bead in nine),
    # and its template is the other's, rescaled
    if counts["S"] < _MIN_FRACTION["S"] * counts["L"]:
        n["S"] = 0
    if counts["L"] < _MIN_FRACTION["L"] * counts["S"]:
        n["L"] = 0
    templates: dict[str, NDArray[np.float32]] = {}
    method: dict[str, str] = {}
    q: dict[str, float] = {}
    for s in SIZES:
        if n[s] >= 5:
            templates[s], q[s] = _centre_on_outline(_median_template(patches[s]), 0.5 * d[s],
                                                    polarity[s])
            method[s] = "learned"
    log.info("learn_appearance: templates' antisymmetric parts %s (beads %s)", q, n)
    # a template that was point-symmetric and lost it on re-learning was learned from worse
    # detections (backlit glass: once the small template is right, a large bead's bright
    # centre passes for a small bead and the large ones left are not beads): the last one stays
    if previous is not None and q_previous:
        for s in list(q):
            if (q_previous.get(s, 1.0) < _SYMMETRIC and q[s] > _SYMMETRIC
                    and previous.method[s] == "learned"):
                templates[s], q[s] = previous.templates[s], q_previous[s]
                n[s] = previous.n_beads[s]
    # one lamp, one material: where one size's mean bead is point-symmetric and the other's is
    # far from it, the other was learned from what is not a bead (the gaps between beads, a
    # piece of a neighbour) and is started again from the first, rescaled
    for s, o in (("S", "L"), ("L", "S")):
        if (s in q and o in q and q[o] < _SYMMETRIC and q[s] > _BROKEN
                and method[o] == "learned"):
            del templates[s]
            log.info("learn_appearance: the %s template (antisymmetric part %.2f) is "
                     "re-seeded from the %s one", s, q[s], o)
    for s, o in (("S", "L"), ("L", "S")):
        if s not in templates:
            templates[s] = _scaled(templates[o], d[s] / d[o], h[s])
            method[s] = "scaled"
    r_fit = {s: outline_radius_px(templates[s], 0.5 * d[s], polarity[s]) for s in SIZES}
    blur = {s: edge_sigma_px(templates[s], 0.5 * d[s], polarity[s]) for s in SIZES}
    pol = dict(polarity)
    return Appearance(d_small_px=d["S"], d_large_px=d["L"], templates=templates, polarity=pol,
                      r_fit_px=r_fit, n_beads=n, method=method, edge_sigma_px=blur,
                      source=str(getattr(source, "name", type(source).__name__))), q


def _disc_appearance(d: dict[str, float], h: dict[str, int], source: str) -> Appearance:
    """The analytic look (a bright disc on a dark gap), in the form of learned templates."""
    from .detector import _disc

    t = {s: (0.1 + 0.7 * _disc(d[s], h[s])).astype(np.float32) for s in SIZES}
    return Appearance(d["S"], d["L"], t, {"S": 1, "L": 1}, {s: 0.5 * d[s] for s in SIZES},
                      {"S": 0, "L": 0}, {"S": "disc", "L": "disc"}, source)


def _warn(msg: str) -> None:
    # a warning only, not also a log line: the command line turns warnings into one log line
    warnings.warn(msg, UserWarning, stacklevel=3)


def _check(app: Appearance, counts: dict[str, int], n_frames: int,
           spacing: dict[str, float] | None = None) -> None:
    """Warnings on diameters that look wrong.

    ``spacing``: the median distance of each size's detections to their nearest neighbour of
    that size, px. In a packing, touching beads are one diameter apart whatever their look, so
    a spacing within -10 ... +20 % of the given diameter confirms it when the outline (which
    the lighting moves: front-lit glass measures 16 % small) does not.
    """
    total = sum(counts.values())
    names = {"S": "d_small_px", "L": "d_large_px"}
    for s in SIZES:
        dg = app.d_small_px if s == "S" else app.d_large_px
        if total and counts[s] < max(2, 0.01 * total):
            _warn(f"{names[s]} = {dg:g}: beads of this size were almost never found "
                  f"({counts[s]} of {total} in {n_frames} sample frames); check the diameter "
                  "(px), or the movie holds one size only")
        elif app.method[s] == "learned" and abs(app.diameter_ratio(s) - 1) > 0.15:
            gap = (spacing or {}).get(s, math.nan) / dg
            if 0.9 <= gap <= 1.2:
                log.info("learn_appearance: %s = %g: the outline measures d = %.1f px, the "
                         "spacing of touching beads %.1f px (the diameter stands)", names[s],
                         dg, 2 * app.r_fit_px[s], gap * dg)
                continue
            _warn(f"{names[s]} = {dg:g}: the outline of these beads measures "
                  f"d = {2 * app.r_fit_px[s]:.1f} px "
                  f"({100 * (app.diameter_ratio(s) - 1):+.0f} %); check the diameter")


def coverage(y: NDArray[np.float64], x: NDArray[np.float64], r: NDArray[np.float64]) -> float:
    """Area of the detected discs over the area of their convex hull (0 when fewer than 3)."""
    if y.size < 3:
        return 0.0
    try:
        hull = ConvexHull(np.c_[x, y])
    except QhullError:
        return 0.0
    return float(np.pi * np.sum(r**2) / max(hull.volume, 1e-9))
