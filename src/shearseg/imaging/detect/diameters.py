"""The two diameters that dominate a frame, for users who do not know them.

:func:`estimate_diameters` scans the radial coherence of the bootstrap
(:mod:`~shearseg.imaging.detect.bootstrap`) over trial diameters, takes the trial whose beads
cover most of the frame, and measures each size by the contact distance of its front beads:
beads of a packing touch, so the mode of the nearest-neighbour distance is the diameter, where
the beads are in contact. docs/detection.md, "Estimating the diameters", gives the
measurements.

Units: pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ..._io import to_jsonable
from ...errors import InputError
from .bootstrap import (
    _OUTLINE_TOL,
    _bootstrap,
    _bootstrap_gradient,
    _grid_index,
)
from .outline import outline_centres
from .templates import SIZES

__all__ = ["DiameterEstimate", "estimate_diameters"]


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
#: That "within 7 %", in log distance.
_CONTACT_TOL = 0.07
#: A bead within this fraction of the contact distance of a more coherent one is hidden by it.
_HIDDEN = 0.9
#: Two trials' beads closer than this fraction of the contact distance are one bead.
_SAME_BEAD = 0.1
#: A size's diameter is re-measured on the trials about it that found at least this fraction
#: of the winning trial's beads of that size (:func:`_remeasure`).
_REMEASURE_MIN_BEADS = 0.5
#: Most rounds of that re-measure (it settles in 2-3).
_REMEASURE_ITER = 6
#: A textured trial's large beads must touch at least this many times further apart than its
#: small ones (the ratio read on one trial: its own small beads, not the diameter the trials
#: gave, which is re-measured on others; the real hydrogel, one size, frame 49: a "large"
#: size at 38.45 px, 1.25 times the 30.8 px that its trial measured, 1.26 times the 30.5 px
#: of the trials' median).
_TEXTURED_RATIO = 1.25
#: At most this fraction of a textured trial's large beads may overlap a small one.
_OVERLAP_MAX = 0.15
#: A trial that measures both sizes replaces the best-covering one that leaves a size
#: unmeasured where it covers at least this fraction of its coverage (:func:`_measured_better`).
_MEASURED_COVER = 0.9


def _bootstrap_beads(img: NDArray[np.float32], d: dict[str, float], threshold: float,
                     own_outline: bool = False
                     ) -> dict[str, tuple[NDArray, NDArray, NDArray]]:
    """The bootstrap's beads ``{size: (y, x, coherence)}``, px, with the diameters ``d``, under
    the polarity that accepts more of them; ``coherence`` is each bead's :math:`|C_r|` at its
    size's radius. ``own_outline``: as in :func:`_bootstrap`."""
    return _bootstrap_beads_polarity(img, d, threshold, own_outline)[0]


def _bootstrap_beads_polarity(img: NDArray[np.float32], d: dict[str, float], threshold: float,
                              own_outline: bool = False
                              ) -> tuple[dict[str, tuple[NDArray, NDArray, NDArray]], int]:
    """:func:`_bootstrap_beads` and the polarity chosen (+1: beads brighter than their
    surround)."""
    b = 2 if d["S"] >= 16 else 1
    g = _bootstrap_gradient(img, d, b)
    best: tuple[float, dict[str, tuple[NDArray, NDArray]], int] | None = None
    for pol in (1, -1):
        beads, _vote_sum = _bootstrap(g, d, b, threshold, pol, own_outline)
        cov = sum(len(beads[s][0]) * d[s] ** 2 for s in SIZES)
        if best is None or cov > best[0]:
            best = (cov, beads, pol)
    assert best is not None
    out = {}
    for s in SIZES:
        y, x = best[1][s]
        iy, ix = _grid_index(y, x, b)
        out[s] = (y, x, np.abs(g[1][s][iy, ix]).astype(float))
    return out, best[2]


@dataclass(frozen=True)
class _Size:
    """One size found by one trial: its trial diameter, contact distances (px; ``None``: not
    in contact), beads."""

    trial_px: float
    contact_px: float | None
    front_px: float | None
    beads: int
    #: The beads' centres ``(n, 2)``, px (y, x).
    yx_px: NDArray[np.float64] | None = field(default=None, repr=False)
    #: Whether only the front beads are in contact (``contact_px`` is theirs).
    front_only: bool = False


def _trial(img: NDArray[np.float32], d: dict[str, float], threshold: float, step_px: float,
           own_outline: bool = False) -> tuple[float, dict[str, _Size]]:
    """``(coverage, {size: _Size})`` of one trial pair ``d``, px (``own_outline``: as in
    :func:`_bootstrap`)."""
    return _measure(img.shape, _bootstrap_beads(img, d, threshold, own_outline), d, step_px)


def _measure(shape: tuple[int, ...], beads: dict[str, tuple[NDArray, NDArray, NDArray]],
             d: dict[str, float], step_px: float) -> tuple[float, dict[str, _Size]]:
    """``(coverage, {size: _Size})`` of a trial's ``beads`` (:func:`_bootstrap_beads`) with
    the diameters ``d``, px, in a frame of ``shape``."""
    found, discs = {}, []
    for s in SIZES:
        y, x, coh = beads[s]
        if y.size:
            contact = _contact_distance(y, x, d[s])
            front = _front_contact_distance(y, x, d[s], coh)
            if contact is None and front is not None and (
                    abs(math.log(front / d[s])) < _OUTLINE_TOL):
                # beads at other depths, seen through the gaps, dilute the fraction of all
                # beads in contact; the front ones alone touch. Only within the outline
                # tolerance of the trial: beads whose outlines are that size cannot touch
                # further apart
                contact, front, front_only = front, None, True
            else:
                front = None if contact is None else front
                front_only = False
            found[s] = _Size(d[s], contact, front, y.size, np.c_[y, x], front_only)
            discs.append((y, x, d[s] if contact is None else contact))
    # the union of the beads' discs at the measured diameters: the trial's outline tolerance
    # (30 %) must not decide between trials that find the same beads, and discs overlapping
    # their neighbours must not count twice
    return _covered_fraction(shape, discs, step_px), found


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


def _log_density(nn_px: NDArray, d_px: float) -> tuple[NDArray, NDArray, int]:
    """``(log distance grid, density, n)``: the kernel density (3 % wide, in log distance) of
    the distances ``nn_px`` between 0.7 and 1.6 ``d_px``, and how many lie there."""
    lo_px, hi_px = 0.7 * d_px, 1.6 * d_px
    x = np.log(nn_px[(nn_px > lo_px) & (nn_px < hi_px)])
    grid = np.arange(math.log(lo_px), math.log(hi_px), 0.005)
    density = np.exp(-0.5 * ((grid[:, None] - x[None, :]) / 0.03) ** 2).sum(axis=1)
    return grid, density, x.size


def _nearest_distances(p_px: NDArray) -> NDArray[np.float64]:
    """Distance from each point ``(n, 2)`` to its nearest other point, px."""
    return cKDTree(p_px).query(p_px, 2)[0][:, 1]


def _in_contact(nn_px: NDArray, mode_px: float) -> bool:
    """Whether enough of the distances ``nn_px`` lie within 7 % of ``mode_px``."""
    return bool(np.mean(np.abs(np.log(nn_px / mode_px)) < _CONTACT_TOL)
                >= _CONTACT_MIN_FRACTION)


def _contact_distance(y_px: NDArray, x_px: NDArray, d_px: float) -> float | None:
    """The most common nearest-neighbour distance of the beads ``(y, x)`` between 0.7 and 1.6
    ``d_px`` (a kernel density in log distance, 3 % wide), px; ``None`` where the beads are too
    few or not in contact."""
    if y_px.size < _CONTACT_MIN_BEADS:
        return None
    nn = _nearest_distances(np.c_[y_px, x_px])
    grid, density, n = _log_density(nn, d_px)
    if n < _CONTACT_MIN_BEADS:
        return None
    mode = float(np.exp(grid[int(np.argmax(density))]))
    return mode if _in_contact(nn, mode) else None


def _front_contact_distance(y_px: NDArray, x_px: NDArray, d_px: float, coherence: NDArray
                            ) -> float | None:
    """The contact distance of the front beads ``(y, x)``, px (``None``: too few, or not in
    contact).

    Beads at other depths are seen in projection closer to the front ones than their
    diameter, and where many show through the gaps the most common nearest-neighbour
    distance is theirs (dark-field rings: 0.79 d). Front beads of one size do not overlap. So
    each mode ``D`` of the nearest-neighbour density (above a fifth of the highest) is tried as
    the diameter: the beads are taken most coherent first (a bead partly hidden has a partial
    outline) and one within 0.9 ``D`` of a bead already taken is left out as hidden; the
    mode ``D'`` of the kept beads' nearest-neighbour density within 7 % of ``D`` is their
    contact distance. The ``D'`` that most kept beads are in contact at wins.
    """
    if y_px.size < _CONTACT_MIN_BEADS:
        return None
    p = np.c_[y_px, x_px]
    grid, density, n = _log_density(_nearest_distances(p), d_px)
    if n < _CONTACT_MIN_BEADS:
        return None
    inner = (density[1:-1] >= density[:-2]) & (density[1:-1] >= density[2:])
    modes = np.flatnonzero(inner & (density[1:-1] >= 0.2 * density.max())) + 1
    order = np.argsort(-coherence, kind="mergesort")
    tree = cKDTree(p)
    best: tuple[int, float, NDArray] | None = None
    for k in modes:
        hidden_px = _HIDDEN * math.exp(grid[k])
        near = tree.query_ball_point(p, hidden_px)
        keep = np.zeros(y_px.size, bool)
        for i in order:
            keep[i] = not any(keep[j] for j in near[i] if j != i)
        if keep.sum() < _CONTACT_MIN_BEADS:
            continue
        nn = _nearest_distances(p[keep])
        g2, d2, _n2 = _log_density(nn, d_px)
        window = np.abs(g2 - grid[k]) < _CONTACT_TOL
        if not window.any():
            continue
        mode = float(np.exp(g2[window][int(np.argmax(d2[window]))]))
        support = int(np.sum(np.abs(np.log(nn / mode)) < _CONTACT_TOL))
        if best is None or support > best[0]:
            best = (support, mode, nn)
    if best is None or not _in_contact(best[2], best[1]):
        return None
    return best[1]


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
       small ones are not. Where that pair leaves a size unmeasured (not in contact, or two
       sizes taken as one), a pair covering nearly as much that measures both wins
       (:func:`_measured_better`).
    2. **The contact distance of each size.** A bead's outline as the bootstrap sees it can
       be 25 % off its diameter (a lens's bright centre, a ring's inner rim, a blurred edge),
       but in a packing beads touch: the most common distance from a bead to its nearest
       neighbour of its size is its diameter. It is used where at least
       ``_CONTACT_MIN_BEADS`` beads are found and 30 % of them have a neighbour within 7 % of
       it, or where the front beads alone (step 3) are in contact at a distance within 30 %
       of the trial diameter (beads at other depths, seen through the gaps, dilute the
       fraction); otherwise the trial diameter stands (``from_contacts`` says which): beads
       apart are reported only to the trials' 15 %, and may be taken for one size.
    3. **The front beads' contact distance, on the trial nearest it.** Beads at other depths
       are seen in projection closer than their diameter (dark-field rings: the mode at 0.79 d),
       but front beads of one size never overlap: the beads are taken most coherent first and
       one closer than 0.9 ``D`` to a bead already taken is left out as hidden, for each mode
       ``D`` of the distances, and the ``D`` at which most kept beads touch wins
       (:func:`_front_contact_distance`). It is then re-measured on the trials whose
       diameters lie within 15 % of it, among those that measured it within 7 % and found at
       least half as many beads (half of them the same beads where only the front ones
       touch): the median of their measures, until it settles (:func:`_remeasure`); a
       coherence ring far inside the outline pulls the centres towards the neighbours, and
       one trial's measure is 1-3 % off.

    4. **Textured large beads.** Where one size is found in contact, the trials about it
       are run again with a test of the large beads' outline that a textured face passes
       (:func:`_textured_large`): a loaded photoelastic disc's fringes fail the plain one.
       Their contact distance is measured again on the beads centred on their outlines.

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
    sizes: list[_Size] = []
    best: tuple[float, dict[str, _Size]] | None = None
    measured: list[tuple[float, dict[str, _Size]]] = []
    d_s = float(d_min_px)
    while d_s * min(_TRIAL_RATIOS) <= d_max:
        for ratio in _TRIAL_RATIOS:
            d = {"S": d_s, "L": d_s * ratio}
            if d["L"] > d_max:
                continue
            cov, found = _trial(img, d, threshold, 0.25 * d_min_px)
            trials.append((d["S"], d["L"], cov))
            sizes.extend(found.values())
            measured.append((cov, found))
            if best is None or cov > best[0]:
                best = (cov, found)
        d_s *= _TRIAL_STEP
    assert best is not None
    best = _measured_better(best, measured)
    won = sorted(((f.trial_px if f.contact_px is None else f.contact_px, f.beads, f)
                  for f in best[1].values()), key=lambda w: (w[0], w[1]))
    # one size where both measure the same diameter, or where one holds under 5 % of the beads
    if len(won) == 2 and won[1][0] < 1.25 * won[0][0]:
        big = max(won, key=lambda w: w[1])
        won = [(big[0], won[0][1] + won[1][1], big[2])]
    total = sum(w[1] for w in won)
    won = [w for w in won if w[1] >= 0.05 * total]
    diameters = tuple(w[0] if w[2].contact_px is None else _remeasure(w[2], w[1], sizes)
                      for w in won)
    if len(won) == 1 and won[0][2].contact_px is not None:
        large = _textured_large(img, threshold, 0.25 * d_min_px, diameters[0], trials)
        if large is not None:
            won.append((large[0], large[1], large[2]))
            diameters = (*diameters, large[0])
    return DiameterEstimate(diameters, tuple(w[1] for w in won),
                            tuple(w[2].contact_px is not None for w in won), tuple(trials))


def _measure_px(size: _Size) -> float | None:
    """A size's measured diameter, px: its front beads' contact distance, else all its
    beads'; ``None`` where they are not in contact."""
    return size.contact_px if size.front_px is None else size.front_px


def _measured_sizes(found: dict[str, _Size]) -> list[_Size]:
    """The sizes of one trial that hold at least 5 % of its beads (the others are not
    reported)."""
    total = sum(f.beads for f in found.values())
    return [f for f in found.values() if f.beads >= 0.05 * total]


def _measured_better(best: tuple[float, dict[str, _Size]],
                     trials: list[tuple[float, dict[str, _Size]]]
                     ) -> tuple[float, dict[str, _Size]]:
    """The trial that gives the diameters: the best-covering one ``best``, or, where that one
    leaves a size unmeasured, one that covers nearly as much and measures both.

    The coverage decides between trials by a few per cent, and the winner can cover the frame
    with a size it cannot measure: two sizes, one of them not in contact (its trial diameter
    stands, 15 % steps: rings, packing 10-12 frame 2, its large beads taken by their inner rim
    at a 46.3 px trial, not touching, for 60 px), or one size whose beads are not one layer of
    one size: the most common nearest-neighbour distance of all its beads is more than 7 % off
    that of its front beads (a 40.2 px trial that accepts beads of both sizes, backlit packing
    20-22 frame 2: 49.3 against 59.9 px). A trial that covers at least ``_MEASURED_COVER`` of
    the winner's coverage, finds both sizes in contact at distances at least
    ``_TEXTURED_RATIO`` apart (two sizes, not one), and measures every size the winner
    measured (within 7 %) explains the same beads and more: the best-covering such trial wins.
    Not for one size in one layer (its nearest-neighbour distances agree): there a second size
    is sought by :func:`_textured_large` (photoelastic frame 3: a 45.9 px trial covering 0.90
    of the winner's frame would give 28 false large beads at 48.6 px).
    """
    def sizes_of(found: dict[str, _Size]) -> list[float | None]:
        return [_measure_px(f) for f in _measured_sizes(found)]

    own = sizes_of(best[1])
    if len(own) == 2 and None not in own:
        return best
    if len(own) == 1:
        one = _measured_sizes(best[1])[0]
        if one.contact_px is None or one.front_px is None or (
                abs(math.log(one.contact_px / one.front_px)) < _CONTACT_TOL):
            return best  # one size, one layer: a movie of one size, or textured large beads
    kept = [d for d in own if d is not None]
    if not kept:
        return best  # beads apart: nothing measured to agree with
    choice = best
    for trial in trials:
        cov, found = trial
        two = sizes_of(found)
        if (cov < _MEASURED_COVER * best[0] or len(two) != 2 or None in two
                or (choice is not best and cov <= choice[0])):
            continue
        d_s, d_l = sorted(d for d in two if d is not None)
        if d_l < _TEXTURED_RATIO * d_s:
            continue
        if all(min(abs(math.log(d / t)) for t in (d_s, d_l)) < _CONTACT_TOL for d in kept):
            choice = trial
    return choice


def _textured_large(img: NDArray[np.float32], threshold: float, step_px: float, d_px: float,
                    trials: list[tuple[float, float, float]]
                    ) -> tuple[float, int, _Size] | None:
    """The large size of a packing whose large beads have textured faces, or ``None``:
    ``(diameter px, beads, _Size)``.

    Called where the trials found one size in contact, of diameter ``d_px``. A textured face
    (a loaded photoelastic disc's fringes) fails the bootstrap's test of an outline all round
    inside the size's radius, and its coherence is low (fringes reach the outline: where a
    dark fringe meets the dark gap there is no edge), so its beads are not found at any
    trial. The trials whose small diameter is within one trial step of ``d_px`` are run
    again with the large candidates taken from a coherence of 0.75 ``threshold`` and tested
    all round on their own outline radius (:func:`_round_at_own_outline`). A trial counts
    where it covers more of the frame than with the plain test, finds its small beads at the
    same front contact distance (within 7 %), and its large ones in contact at a distance at
    least 1.25 times its small ones' and within the outline tolerance (30 %) of its large
    trial diameter
    (beads whose outlines are that size cannot touch further apart); the best-covering one
    gives the large size, re-measured (:func:`_remeasure`) on those trials. Only where one
    size was found: on plain faces the looser test also passes gaps ringed by beads (glass,
    at every trial: a large size of 72 px for 60).
    """
    best: tuple[float, _Size, int] | None = None
    larges: list[_Size] = []
    for d_s, d_l, cov_plain in trials:
        if abs(math.log(d_s / d_px)) >= math.log(_TRIAL_STEP):
            continue
        beads, pol = _bootstrap_beads_polarity(img, {"S": d_s, "L": d_l}, threshold,
                                               own_outline=True)
        cov, found = _measure(img.shape, beads, {"S": d_s, "L": d_l}, step_px)
        small, large = found.get("S"), found.get("L")
        if (cov <= cov_plain or small is None or large is None or large.contact_px is None
                or small.front_px is None
                or abs(math.log(small.front_px / d_px)) >= _CONTACT_TOL
                or large.contact_px < _TEXTURED_RATIO * small.front_px
                or abs(math.log(large.contact_px / d_l)) >= _OUTLINE_TOL
                or large.beads < 0.05 * (small.beads + large.beads)):
            continue
        # front beads never overlap: large "beads" that small ones overlap are not beads (a
        # cluster of small beads, the gap they ring)
        gap_px = cKDTree(np.c_[beads["S"][0], beads["S"][1]]).query(
            np.c_[beads["L"][0], beads["L"][1]])[0]
        if np.mean(gap_px < _HIDDEN * 0.5 * (small.front_px + large.contact_px)) > _OVERLAP_MAX:
            continue
        larges.append(large)
        if best is None or cov > best[0]:
            best = (cov, large, pol)
    if best is None:
        return None
    large = best[1]
    d_l = _remeasure(large, large.beads, larges)
    # the large trials are 15-25 % apart, and the coherence peak of a ring well inside a
    # fringed disc's outline lies off its centre, towards its neighbours (photoelastic frame
    # 2: the 53.2 px trial, the only one to find the large discs in contact, measured them at
    # 57.8 px for 60, and a trial at 57.8 px finds too few): the beads are centred on their
    # outlines (the circle through them, as the learning's first pass) and measured again
    assert large.yx_px is not None
    cy, cx, _r = outline_centres(img, large.yx_px[:, 0], large.yx_px[:, 1], 0.5 * d_l,
                                 best[2])
    again = _contact_distance(cy, cx, d_l)
    if again is not None and abs(math.log(again / d_l)) < _CONTACT_TOL:
        d_l = again
    return d_l, large.beads, large


def _remeasure(size: _Size, beads: int, sizes: list[_Size]) -> float:
    """The diameter of a size in contact, px: its front contact distance, re-measured on the
    trials about it.

    The winning trial's diameter can be a third off (its beads' outlines are what it matched:
    a lens's bright centre, a ring's inner rim), and the coherence peak of a ring far inside
    the outline lies off the centre, towards the neighbours (backlit glass at 20 px for 30 px
    beads: 0.4 px each, the contact distance 4.6 % short). A ring near the outline has its
    peak at the centre, so the trials that measured the same size (front contact distance
    within 7 %), found at least half as many beads of it and whose trial diameter is within
    one trial step (15 %) of the diameter give it: the median of their contact distances (one
    per trial diameter, the median of its pairs'), the trials chosen again about that median
    until it settles. One trial alone is a measurement on some 30-100 beads, 1-3 % off
    (render3d large beads: 57.8-62.3 px for 60 on the trials of one frame); a median of
    several is not (glass frame 5: the winning trial, 53.2 px, measured its large beads at
    55.3 px, the trial nearest that at 58.2, the median of the trials about the diameter
    59.8). Where only the front beads of the size are in
    contact (``front_only``: too few of all its beads for the plain test), a trial must have
    found at least half of these very beads (each within a tenth of the contact distance), or
    it measured others: a ring on or beyond the outline crosses the edges of the beads a bead
    touches and loses it, and keeps beads apart (backlit frame 5, 30 px beads: the 30.6 px
    trial's small beads, 18 % of them shared with the 26.6 px trial's, touch at 32.6 px,
    the 26.6 px trial's front beads at 30.4 px). Not for the others: the large beads of lit
    glass found at neighbouring trials share fewer than half and re-measure well.
    """
    own = size.contact_px if size.front_px is None else size.front_px
    assert own is not None
    usable = [f for f in sizes if f.front_px is not None
              and f.beads >= _REMEASURE_MIN_BEADS * beads
              and (not size.front_only or _shared(size, f, own) >= _REMEASURE_MIN_BEADS)]
    d_px = own
    for k in range(_REMEASURE_ITER):
        # (trial diameter, its measure), px
        near = [(f.trial_px, f.front_px) for f in usable if f.front_px is not None
                and abs(math.log(f.front_px / d_px)) < _CONTACT_TOL]
        # one measure per trial diameter: a small diameter is tried in a pair with each size
        # ratio, and counted once per pair it would outweigh the others (a lattice of 20 px
        # pitch: a 17.5 px diameter in three pairs, 19.0-19.1 px, pulled the median from
        # 19.7 to 19.4 px)
        by_trial: dict[float, list[float]] = {}
        for trial_px, front_px in near:
            if abs(math.log(trial_px / d_px)) < math.log(_TRIAL_STEP):
                by_trial.setdefault(round(trial_px, 6), []).append(front_px)
        if not by_trial:
            if k == 0 and near:  # no trial about the diameter: the nearest one
                return min(near, key=lambda t: abs(math.log(t[0] / own)))[1]
            break
        new = float(np.median([np.median(v) for v in by_trial.values()]))
        if abs(new - d_px) <= 1e-9 * d_px:
            break
        d_px = new
    return d_px


def _shared(size: _Size, other: _Size, contact_px: float) -> float:
    """The fraction of the beads of ``size`` that ``other`` (another trial's) found too: a
    bead of ``other`` within ``_SAME_BEAD`` of the contact distance ``contact_px``; 1 where
    the positions are not known."""
    if size.yx_px is None or other.yx_px is None:
        return 1.0
    if not len(other.yx_px) or not len(size.yx_px):
        return 0.0
    d_px = cKDTree(other.yx_px).query(size.yx_px)[0]
    return float(np.mean(d_px < _SAME_BEAD * contact_px))
