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
        Beads of each dominant diameter (accepted by the bootstrap).
    from_contacts : tuple of bool
        For each diameter, whether it is the beads' contact distance (a packing) or only the
        trial diameter that covered the frame best (beads apart, or too few).
    trials : tuple of (float, float, float)
        Every trial pair ``(d_S, d_L, coverage)``: diameters, px, and the fraction of the frame
        covered by the beads the bootstrap accepted with them.
    """

    diameters_px: tuple[float, ...]
    counts: tuple[int, ...]
    from_contacts: tuple[bool, ...]
    trials: tuple[tuple[float, float, float], ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return to_jsonable({"diameters_px": self.diameters_px, "counts": self.counts,
                            "from_contacts": self.from_contacts,
                            "trials": [list(t) for t in self.trials]})

    def report(self) -> str:
        """A readable summary."""
        if not self.diameters_px:
            return "No beads found at any trial diameter."
        parts = [f"d = {d:.1f} px ({n} beads, {'contact distance' if c else 'trial diameter'})"
                 for d, n, c in zip(self.diameters_px, self.counts, self.from_contacts,
                                    strict=True)]
        return "Dominant bead diameters: " + ", ".join(parts)


#: Trial small diameters are this factor apart; trial size ratios d_L / d_S.
_TRIAL_STEP = 1.15
_TRIAL_RATIOS = (1.5, 2.0, 2.5)
#: A size's contact distance needs this many beads, and this fraction of their nearest
#: neighbours within 7 % of it (beads in contact, not spread apart).
_CONTACT_MIN_BEADS = 10
_CONTACT_MIN_FRACTION = 0.3


def _bootstrap_beads(img: NDArray[np.float32], d: dict[str, float], threshold: float
                     ) -> dict[str, tuple[NDArray, NDArray]]:
    """The bootstrap's beads ``{size: (y, x)}``, px, with the diameters ``d``, under the
    polarity that accepts more of them."""
    b = 2 if d["S"] >= 16 else 1
    g = _bootstrap_gradient(img, d, b)
    best: tuple[float, dict[str, tuple[NDArray, NDArray]]] | None = None
    for pol in (1.0, -1.0):
        beads, _vote_sum = _bootstrap(g, d, b, threshold, pol)
        cov = sum(len(beads[s][0]) * d[s] ** 2 for s in SIZES)
        if best is None or cov > best[0]:
            best = (cov, beads)
    assert best is not None
    return best[1]


def _trial(img: NDArray[np.float32], d: dict[str, float], threshold: float, step_px: float
           ) -> tuple[float, dict[str, tuple[float, int, bool]]]:
    """``(coverage, {size: (diameter, beads, from contacts)})`` of one trial pair ``d``, px."""
    beads = _bootstrap_beads(img, d, threshold)
    found, discs = {}, []
    for s in SIZES:
        y, x = beads[s]
        if y.size:
            contact = _contact_distance(y, x, d[s])
            d_meas = d[s] if contact is None else contact
            found[s] = (d_meas, y.size, contact is not None)
            discs.append((y, x, d_meas))
    # the union of the beads' discs at the measured diameters: the trial's outline tolerance
    # (30 %) must not decide between trials that find the same beads, and discs overlapping
    # their neighbours must not count twice
    return _covered_fraction(img.shape, discs, step_px), found


def _covered_fraction(shape: tuple[int, ...], discs: list[tuple[NDArray, NDArray, float]],
                      step_px: float) -> float:
    """Fraction of a frame of ``shape`` inside at least one disc ``(y, x, d)`` (px), on a grid of
    ``step_px``."""
    step = max(1.0, step_px)
    gy = np.arange(0.5 * step, shape[0], step)
    gx = np.arange(0.5 * step, shape[1], step)
    covered = np.zeros((gy.size, gx.size), bool)
    for y, x, d in discs:
        r = 0.5 * d
        for yc, xc in zip(y, x, strict=True):
            iy = slice(max(0, int((yc - r) / step)), int((yc + r) / step) + 2)
            ix = slice(max(0, int((xc - r) / step)), int((xc + r) / step) + 2)
            covered[iy, ix] |= ((gy[iy, None] - yc) ** 2 + (gx[None, ix] - xc) ** 2) <= r * r
    return float(covered.mean())


def _contact_distance(y_px: NDArray, x_px: NDArray, d_px: float) -> float | None:
    """The most common nearest-neighbour distance of the beads ``(y, x)`` between 0.7 and 1.6
    ``d_px`` (a kernel density in log distance, 3 % wide), px; ``None`` where the beads are too
    few or not in contact."""
    if y_px.size < _CONTACT_MIN_BEADS:
        return None
    nn = cKDTree(np.c_[y_px, x_px]).query(np.c_[y_px, x_px], 2)[0][:, 1]
    lo_px, hi_px = 0.7 * d_px, 1.6 * d_px
    x = np.log(nn[(nn > lo_px) & (nn < hi_px)])
    if x.size < _CONTACT_MIN_BEADS:
        return None
    grid = np.arange(math.log(lo_px), math.log(hi_px), 0.005)
    density = np.exp(-0.5 * ((grid[:, None] - x[None, :]) / 0.03) ** 2).sum(axis=1)
    mode = float(np.exp(grid[int(np.argmax(density))]))
    if np.mean(np.abs(np.log(nn / mode)) < 0.07) < _CONTACT_MIN_FRACTION:
        return None
    return mode


def estimate_diameters(
    frame: NDArray[np.floating],
    d_min_px: float = 10.0,
    d_max_px: float | None = None,
    threshold: float = 0.6,
) -> DiameterEstimate:
    """Estimate the one or two dominant bead diameters of a frame, px.

    Two steps, neither of which depends on the lamp, the polarity or the beads' faces:

    1. **The trial pair that covers the frame best.** Small diameters 15 % apart from
       ``d_min_px`` and size ratios 1.5, 2 and 2.5, with the large diameter at most
       ``d_max_px`` (default a third of the smaller frame side). For each pair the
       bootstrap of the learning (radial coherence, outline radius, module docstring) accepts
       beads of each size; the pair whose beads cover most of the frame wins. A packing is
       covered best by its own diameters: halved, the large beads are not found, doubled, the
       small ones are not.
    2. **The contact distance of each size.** A bead's outline as the bootstrap sees it can
       be 25 % off its diameter (a lens's bright centre, a ring's inner rim, a blurred edge),
       but in a packing beads touch: the most common distance from a bead to its nearest
       neighbour of its size is its diameter. It is used where at least
       ``_CONTACT_MIN_BEADS`` beads are found and 30 % of them have a neighbour within 7 % of
       it; otherwise the trial diameter stands (``from_contacts`` says which): beads apart
       are reported only to the trials' 15 %, and may be taken for one size.

    A size holding under 5 % of the beads is not reported (a movie of one size).

    Parameters
    ----------
    frame : 2-D array
        Grey-level frame.
    d_min_px, d_max_px : float
        Range of trial diameters, px.
    threshold : float
        Smallest radial coherence of a bead (in [0, 1]).

    Returns
    -------
    DiameterEstimate

    Examples
    --------
    A hexagonal packing of blurred 18 px discs, 20 px apart (touching, once blurred):

    >>> import numpy as np
    >>> from scipy import ndimage
    >>> yy, xx = np.mgrid[0:200, 0:300].astype(float)
    >>> img = np.zeros((200, 300))
    >>> for row in range(-1, 12):
    ...     for col in range(-1, 17):
    ...         cy, cx = row * 20 * np.sqrt(3) / 2, col * 20 + 10 * (row % 2)
    ...         img[np.hypot(yy - cy, xx - cx) < 9.0] = 1.0
    >>> est = estimate_diameters(ndimage.gaussian_filter(img, 1.5))
    >>> [round(d) for d in est.diameters_px], est.from_contacts
    ([20], (True,))
    """
    img = np.asarray(frame, np.float32)
    if img.ndim != 2:
        raise InputError(f"frame: expected a 2-D grey-level image, got shape {img.shape}")
    d_max = min(img.shape) / 3 if d_max_px is None else float(d_max_px)
    if not 4 <= d_min_px < d_max / min(_TRIAL_RATIOS):
        raise InputError(f"d_min_px = {d_min_px:g}, d_max_px = {d_max:g}: expected "
                         f"4 <= d_min_px < d_max_px / {min(_TRIAL_RATIOS):g} (px)")
    if not np.isfinite(img).all():
        raise InputError("frame: image has NaN or infinite values")
    trials: list[tuple[float, float, float]] = []
    best: tuple[float, dict[str, tuple[float, int, bool]]] | None = None
    d_s = float(d_min_px)
    while d_s * min(_TRIAL_RATIOS) <= d_max:
        for ratio in _TRIAL_RATIOS:
            d = {"S": d_s, "L": d_s * ratio}
            if d["L"] > d_max:
                continue
            cov, found = _trial(img, d, threshold, 0.25 * d_min_px)
            trials.append((d["S"], d["L"], cov))
            if best is None or cov > best[0]:
                best = (cov, found)
        d_s *= _TRIAL_STEP
    assert best is not None
    found = sorted(best[1].values())
    # one size where both measure the same diameter, or where one holds under 5 % of the beads
    if len(found) == 2 and found[1][0] < 1.25 * found[0][0]:
        big = max(found, key=lambda f: f[1])
        found = [(big[0], found[0][1] + found[1][1], big[2])]
    total = sum(f[1] for f in found)
    found = [f for f in found if f[1] >= 0.05 * total]
    return DiameterEstimate(tuple(f[0] for f in found), tuple(f[1] for f in found),
                            tuple(f[2] for f in found), tuple(trials))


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
