r"""Learning the beads' appearance from the movie.

**Bootstrap, independent of the lighting** (:mod:`~shearseg.imaging.detect.bootstrap`): the
radial coherence of the gradient finds candidates of either size and polarity; the outline
decides each one's size, and the movie's polarity is the one under which more beads are
accepted over all the sample frames.

**Templates.** Confident beads of each size (the large ones first, a small one inside a large
one dropped) are centred on the circle through their outline along rays
(:mod:`~shearseg.imaging.detect.outline`), their patches resampled on a grid centred there,
the pixels that belong to an accepted neighbour masked, and the per-pixel median taken: the
mean bead image of that size. Its centre is every bead's (the detector aligns each bead to it),
so it is chosen with care: the point of symmetry of a template that has one (backlit beads,
lenses, rings, textured discs), else the centre of its outline, corrected at the end by the
offset common to both sizes that their scale match reveals (two spheres under one lamp are one
image at two scales: :func:`~shearseg.imaging.detect.outline.scale_offset`); what is left of a
one-sided lamp's bias is the part that scales with the radius (docs/detection.md). A size's
template far from symmetric while the other's is symmetric was learned from what is not a bead
and is re-seeded from the other. The patches' statistics (the mean bead, its spread, the
silhouette) are :mod:`~shearseg.imaging.detect.stack`.

**Iteration.** The templates become the matched filters of a detector; it re-detects the
sample frames, the templates are re-averaged from its detections, and so on until the
detections settle (two or three passes). The result is fixed for the whole run.

Units: pixels.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import ConvexHull, QhullError, cKDTree

from ...errors import InputError
from ._common import _nearest_pixel
from ._kernels import compact_weight_table, refine_table
from .bootstrap import _bootstrap, _bootstrap_gradient, _rimmed, _vote
from .detector import Detector
from .faces import _ring_table
from .outline import outline_centres, scale_offset, symmetry_centre
from .silhouette import SMOOTH_SIGMA_PX, silhouette_levels
from .stack import (
    _lit_silhouette,
    _median_template,
    _patches,
    _scaled,
    _shifted,
    _silhouette,
    _spread_patches,
)
from .templates import (
    SIZES,
    Appearance,
    choose_ring,
    edge_sigma_px,
    outline_radius_px,
    radial_profile,
    support_radius_px,
)

__all__ = ["learn_appearance"]

log = logging.getLogger("shearseg.detect")

#: Most beads of one size averaged into a template (a random subset beyond).
_MAX_BEADS = 300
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
#: ... or exceeds twice ``_SYMMETRIC`` and this many times the other's: one lamp lights both
#: sizes alike (lit glass: 0.034 against 0.046, a low lamp 0.019 against 0.027), while a small
#: template learned in part on the gaps between rings measured 0.03-0.14 against the large
#: one's 0.001-0.004 from 3 or 6 frames, below 0.2, and its beads were placed 1.2-2.7 px off.
_ONE_LAMP = 10.0
#: The two templates of a one-sided lamp are re-centred by their common offset where they
#: match as one sphere at two scales to within this fraction of the variance (front-lit
#: glass: 0.004-0.025; textured faces: 0.5).
_SCALE_MATCH = 0.05
#: A size is learned only when found at least this often relative to the other size.
_MIN_FRACTION = {"S": 0.1, "L": 0.02}
#: The learning has settled when the templates' centres moved less than this to their
#: silhouettes, px (it takes 3-5 passes from the bootstrap's centres, 2-3 px off on a low lamp).
_SILHOUETTE_SETTLED = 0.05
#: For the silhouette of lit beads a neighbour is masked to this far beyond its outline, px
#: (not to its template's support, 3-4.5 px: that masks the beads' own outlines where they
#: touch, and at their outline, r, 40-60 % of the patches were left, those with a gap on that
#: side. Measured on patches centred on the truth, glass with clutter, large beads: 0.37 ->
#: 0.26 px off on packing 10, 0.17 -> 0.11 px on 20; at 1.5-2.5 px every lit family and size
#: within 0.31 px, at 1 px up to 0.45 px).
_LIT_MASK_PX = 2.0
#: The detector aligns the beads of a size on the pixels inside their silhouette where that lies
#: inside the given outline, by at most this fraction (further, the given diameter is in doubt:
#: :func:`_check` warns). Backlit glass: the large silhouette at 29.1-29.2 px for r = 30 px
#: (2, 3 and 6 frames), its outermost pixels the bright gaps' where no neighbour touches: large
#: beads 0.45 -> 0.15 px RMS (3 frames; 0.09 with the template re-centred, below).
_ALIGN_INSIDE_MIN = 0.85
#: ... and by at least this, px (the pixel grid: a silhouette closer to the outline is the
#: outline, to within its measurement; rendered rings 29.98 px, lit glass 29.7-30.3 px, for
#: r = 30 px).
_ALIGN_INSIDE_PX = 0.5
#: An outline more than 15 % off the given diameter is not warned where a rim round it ends,
#: and the silhouette lies, within this fraction of the given diameter (a lens inside a dark
#: rim: backlit glass, the outline 27-28 % small, the rim's far side 0-3 % and the silhouette
#: 5-6 % small) ...
_RIM_AGREE = 0.1
#: ... a rim whose way back to the surround is at least this fraction of the fall from the
#: template's centre to it (backlit glass: 0.23 small, 0.34 large; noise in a mean of 300
#: beads: ~0.01).
_RIM_STEP = 0.1
#: The faces a size's detections lie in (:func:`_face_diameters_px`) more than this fraction
#: off the given diameter are warned. With the right diameters, on the looks whose faces have
#: a floor clear of the gap (2, 3 and 6 frames alike): photoelastic 1.04 / 1.00 (small /
#: large), backlit 1.00 / 0.99, lit glass 0.95 / 0.90 (its dark limb), hydrogel 0.96; given
#: radii the beads labelled small on photoelastic discs (fringes in discs twice their size) lie
#: in faces of +97 %, while the large ones, the small discs, fit theirs, and no other rule
#: sees it.
_FACE_AGREE = 0.25
#: ... measured on at least this many detections of that size, not nearer than the given large
#: diameter to the frame's border (a face cut by the border is no disc).
_FACE_MIN_BEADS = 10
#: Both sizes' templates lit from one side (antisymmetric parts at least ``_SYMMETRIC``) that
#: match as one sphere at two scales (:func:`~.outline.scale_offset`) no better than this
#: fraction of the variance are warned where nothing else is: one lamp lights both sizes of a
#: bead alike. Lit glass with the right diameters 0.004-0.025 (2, 3, 6 frames); given radii
#: 0.06-0.13 (the "small" template a large sphere's highlight: a low lamp, 60 deg, where no
#: other rule sees it).
_SCALE_WARN = 0.05
#: Both sizes' detections nearer to their nearest neighbour of their size than this fraction
#: of the given diameter (median) are warned where nothing else is: in a packing, touching
#: beads are one diameter apart, and only beads behind, seen through the gaps, come closer
#: (backlit glass, the right diameters: small 0.76-0.77, large 1.00; every other look 0.95-1.03
#: for both; lit glass given 20 % large: 0.83 and 0.83, where its outline, 27 % small, is
#: excused by the rim and silhouette that fit).
_SPACING_CLOSE = 0.9
#: Both sizes' detections further than this fraction of the given diameter from their nearest
#: neighbour of their size (median: beads apart) that lie in faces more than ``_FACE_BEYOND``
#: of it (:func:`_face_diameters_px`) are warned where nothing else is. A bead apart from the
#: others lies in a face of its own size with gap all round (the project's synthetic frames,
#: beads apart, spacing 1.15 / 1.18: faces 0.94-0.96 / 0.94); one in a larger face is part of
#: a larger bead or of the space between beads (photoelastic crops of 240 x 480 px given
#: radii, where the learning takes the gaps between the discs for dark beads and dark fringes
#: for the small ones, 5 of 8 packings: spacing 1.19-1.75 / 1.17-1.30, faces 1.29-1.51 /
#: 1.10-1.18). Touching beads pass: their faces can measure more than their diameter
#: (photoelastic crops, the right diameters: small faces 1.04-1.13 at spacing 0.98-1.01). The
#: spacing alone warned the synthetic frames.
_SPACING_FAR = 1.1
_FACE_BEYOND = 1.05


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


def _centre_on_outline(t: NDArray[np.float32], r_px: float, polarity: int,
                       use_symmetry: bool | None = None) -> tuple[NDArray[np.float32], float]:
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
    if (q < _SYMMETRIC) if use_symmetry is None else use_symmetry:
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


def _sample_positions(n: int, positions: Sequence[int] | None, n_frames: int) -> list[int]:
    pos = list(range(n)) if positions is None else list(positions)
    if len(pos) <= n_frames:
        return pos
    idx = np.unique(np.linspace(0, len(pos) - 1, n_frames).round().astype(int))
    return [pos[i] for i in idx]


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
        Most re-detection passes after the bootstrap (stops earlier once settled); two more
        where a template is centred on its silhouette and that centre still moves.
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
    # the silhouette is seen from outside it: patches for it are cut wider than the templates
    # (outline.silhouette_centre reads the spread out to 1.4 r)
    h_cut = {s: max(h[s], int(math.ceil(1.4 * 0.5 * d[s])) + 1) for s in SIZES}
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
    rimmed = _rimmed(grads, beads, b, pol)
    if rimmed:
        # a lens inside a rim: the small beads are sought inside their radius too, and a
        # bright gap between rims is no small bead (bootstrap._bootstrap)
        beads = [_bootstrap(g, d, b, threshold, pol, rimmed=True)[0] for g in grads]
        log.info("learn_appearance: beads rimmed by the other polarity; small bootstrap "
                 "beads %d", sum(len(bd["S"][0]) for bd in beads))
    every: list[dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]] | None = None

    app: Appearance | None = None
    q_app: dict[str, float] = {}
    found = {"S": 0, "L": 0}
    for it in range(n_iter + 4):
        # centres on the outline, then patches with every known neighbour masked
        patches: dict[str, list[NDArray[np.float32]]] = {"S": [], "L": []}
        # ... and for the silhouette, every bead detected, with every other one masked (the
        # confident ones alone are a biased sample of surrounds): cut only where needed
        spread_args: list[tuple[Any, ...]] = []
        counts = {"S": 0, "L": 0}
        rng = np.random.default_rng(it)
        for k_img, (img, bd) in enumerate(zip(imgs, beads, strict=True)):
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
            spread_args.append((img, cen if every is None else every[k_img]))

        sil_cache: dict[str, tuple[float, float, float] | None] = {}
        lit_cache: dict[str, tuple[float, float, float] | None] = {}

        def silhouette(s: str, args: list[tuple[Any, ...]] = spread_args,
                       cache: dict[str, tuple[float, float, float] | None] = sil_cache
                       ) -> tuple[float, float, float] | None:
            # computed once a pass: by the templates where both look lit, and by the check
            if s not in cache:
                st = _spread_patches(args, s, d, h_cut[s])
                cache[s] = _silhouette(st, 0.5 * d[s]) if st.shape[0] >= 5 else None
            return cache[s]

        def lit_silhouette(s: str, args: list[tuple[Any, ...]] = spread_args,
                           cache: dict[str, tuple[float, float, float] | None] = lit_cache
                           ) -> tuple[float, float, float] | None:
            # the templates' centres where both look lit: from the fraction of the patches that
            # disagree (_lit_silhouette), where their spread shows a surround that varies (a
            # monolayer on a plain background shows none: the project's own renderer)
            if s not in cache:
                cache[s] = spread = silhouette(s)
                if spread is not None:
                    st = _spread_patches(args, s, d, h_cut[s], _LIT_MASK_PX)
                    if st.shape[0] >= 5:
                        cache[s] = _lit_silhouette(st, 0.5 * d[s]) or spread
            return cache[s]

        app, q_app, by_silhouette = _assemble(d, patches, polarity, h, counts, source, app,
                                              q_app, lit_silhouette)
        if app is None:
            break
        app = choose_ring(app, probe.sigma_px)
        det = Detector(d["S"], d["L"], imgs[0].shape, appearance=app, **detector_kw)
        # no screening by the face while the templates are still being learned: against a
        # template not yet right it keeps what looks like that template (backlit glass: the
        # small template learned on the large beads' bright centres, 15 of 113 large beads
        # reported as small); nor by the pairs' spacing (photoelastic: the large template
        # learned on more lobed discs, large recall 0.69 -> 0.65); and shorter alignments
        det.learning = True
        new = []
        every = []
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
            every.append({s: (arr["y_px"][arr["size"] == s], arr["x_px"][arr["size"] == s])
                          for s in SIZES})
        settled = it > 0 and all(
            abs(sum(len(n[s][0]) for n in new) - sum(len(o[s][0]) for o in beads))
            <= 0.002 * max(sum(len(o[s][0]) for o in beads), 1) for s in SIZES) and all(
            math.hypot(*by_silhouette[s]) <= _SILHOUETTE_SETTLED for s in by_silhouette)
        # a size first seen by the detector (its template was rescaled) is learned once more
        relearn = any(app.method[s] == "scaled" and found[s] >= 5
                      and found[s] >= _MIN_FRACTION[s] * found["L" if s == "S" else "S"]
                      for s in SIZES)
        beads = new
        limit = n_iter + (2 if by_silhouette else 0)
        if (settled or it >= limit) and not (relearn and it < n_iter + 1):
            break
    if app is None:
        _warn("no bead of either size was found confidently in the sample frames; the "
              "analytic bright-disc kernels are used (check d_small_px and d_large_px)")
        return _disc_appearance(d, h, str(getattr(source, "name", "")))
    if (all(app.method[s] == "learned" for s in SIZES) and q_app
            and max(q_app.values()) >= _SYMMETRIC and set(by_silhouette) != set(SIZES)):
        # lit from one side: the outline's centre is biased; the part of that bias that is the
        # same number of pixels for both sizes shows where the two templates fail to be one
        # sphere at two scales (outline.scale_offset)
        ay, ax, resid = scale_offset(app.templates["S"], app.templates["L"], 0.5 * d["S"],
                                     0.5 * d["L"])
        log.info("learn_appearance: common centre offset %.2f, %.2f px (scale match %.3f)",
                 ay, ax, resid)
        if resid < _SCALE_MATCH and math.hypot(ay, ax) <= 0.25 * d["S"]:
            app = choose_ring(_recentred(app, ay, ax), probe.sigma_px)
            app = dataclasses.replace(app, centred_on={
                s: v + ", scale match" if v == "outline" else v
                for s, v in (app.centred_on or {}).items()})
    # the silhouette's diameter checks the given one whatever the look (the outline of a lens,
    # a ring or lit glass is not where the bead ends)
    sil_d = {}
    inside: dict[str, float] = {}
    for s in SIZES:
        sil = silhouette(s) if app.method[s] == "learned" else None
        sil_d[s] = math.nan if sil is None else 2.0 * sil[2]
        # the beads' own pixels end at their silhouette: where it lies inside the given
        # outline, the pixels between (the outline's outer blur) hold the neighbours' and the
        # gaps' light, and they do not carry the bead's position
        if sil is not None and (_ALIGN_INSIDE_MIN * 0.5 * d[s] <= sil[2]
                                <= 0.5 * d[s] - _ALIGN_INSIDE_PX):
            inside[s] = float(sil[2])
        elif rimmed and sil is not None and _ALIGN_INSIDE_MIN * 0.5 * d[s] <= sil[2]:
            # a face inside a rim ends where the rim meets the gap, a step whose outer blur
            # holds the gaps' light: inside it even where the silhouette measures at the
            # outline (backlit glass, large beads 29.1-29.5 px for r = 30 px; at 29.52 px,
            # aligned on the whole template: 0.25 px RMS against 0.09)
            inside[s] = 0.5 * d[s] - _ALIGN_INSIDE_PX
    if inside:
        log.info("learn_appearance: beads aligned inside their silhouettes %s px",
                 {s: round(v, 2) for s, v in inside.items()})
        app = dataclasses.replace(app, align_radius_px=inside)
        # ... and a template centred on its point of symmetry is centred on that of its own
        # pixels: the surround beyond (learned where no neighbour lies: from the beads with a
        # gap there, 40 % of them) differs from side to side (backlit glass: the large
        # template's centre 0.11, 0.05 px off; beads 0.15 -> 0.09 px RMS, 3 frames)
        templates = dict(app.templates)
        for s, r_in in inside.items():
            if (app.centred_on or {}).get(s) == "symmetry":
                sy, sx, _q = symmetry_centre(templates[s], 0.5 * d[s], disc_px=r_in)
                log.info("learn_appearance: the %s template re-centred on its point of symmetry "
                         "inside its silhouette (%.3f, %.3f px)", s, sy, sx)
                templates[s] = _shifted(templates[s], sy, sx)
        if any(templates[s] is not app.templates[s] for s in SIZES):
            r_fit, blur = _outline_fields(templates, d, app.polarity)
            app = choose_ring(dataclasses.replace(app, templates=templates, r_fit_px=r_fit,
                                                  edge_sigma_px=blur, ring_sigma_px=None),
                              probe.sigma_px)
    # whether a size is found is judged on what the user gets: the final detector, screening
    # by the face (the learning's keeps what looks like a template not yet right: the hydrogel
    # given radii, 14.5 / 29 px, had 10 "small" beads of 648 in the last pass and none after)
    final = Detector(d["S"], d["L"], imgs[0].shape, appearance=app, **detector_kw)
    found = {s: 0 for s in SIZES}
    final_arrays = []
    for img in imgs:
        final_arrays.append(final.detect_arrays(img))
        sizes = final_arrays[-1]["size"]
        for s in SIZES:
            found[s] += int(np.count_nonzero(sizes == s))
    # one lamp lights both sizes alike: their templates are one bead at two scales (not where
    # the faces differ from bead to bead, fringes or texture: a mean of a few such beads is
    # far from symmetric, and no bead at two scales)
    lit = (all(app.method[s] == "learned" for s in SIZES) and len(q_app) == 2
           and min(q_app.values()) >= _SYMMETRIC
           and not any(final._faces_vary(img, *_nearest_pixel(a["y_px"][a["size"] == s],
                                                              a["x_px"][a["size"] == s],
                                                              img.shape), final._filters[s])
                       for img, a in zip(imgs, final_arrays, strict=True) for s in SIZES))
    scale_match = scale_offset(app.templates["S"], app.templates["L"], 0.5 * d["S"],
                               0.5 * d["L"])[2] if lit else math.nan
    _check(app, found, len(imgs), {s: float(np.median(np.concatenate(v))) if v else math.nan
                                   for s, v in spacing.items()}, sil_d,
           _face_diameters_px(imgs, final_arrays, d, app.polarity), scale_match)
    return app


def _recentred(app: Appearance, ay: float, ax: float) -> Appearance:
    """``app`` with each template resampled so that its middle moves by ``-(ay, ax)`` px."""
    templates = {s: _shifted(app.templates[s], -ay, -ax) for s in SIZES}
    d = {"S": app.d_small_px, "L": app.d_large_px}
    r_fit, blur = _outline_fields(templates, d, app.polarity)
    return dataclasses.replace(app, templates=templates, r_fit_px=r_fit, edge_sigma_px=blur)


def _outline_fields(templates: dict[str, NDArray[np.float32]], d: dict[str, float],
                    polarity: dict[str, int]) -> tuple[dict[str, float], dict[str, float]]:
    """Each template's outline radius and outline blur, px (``Appearance`` fields)."""
    return ({s: outline_radius_px(templates[s], 0.5 * d[s], polarity[s]) for s in SIZES},
            {s: edge_sigma_px(templates[s], 0.5 * d[s], polarity[s]) for s in SIZES})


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
              q_previous: dict[str, float] | None = None,
              silhouette_of: Callable[[str], tuple[float, float, float] | None] | None = None,
              ) -> tuple[Appearance | None, dict[str, float], dict[str, tuple[float, float]]]:
    """The templates from the patches, their antisymmetric parts and the sizes centred on
    their silhouette, with the shift that took (``silhouette_of(size)``: its centre and
    radius, or None)."""
    n = {s: sum(p.shape[0] for p in patches[s]) for s in SIZES}
    if max(n.values()) < 5:
        return None, {}, {}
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
    medians: dict[str, NDArray[np.float32]] = {}
    centred: dict[str, str] = {}
    silhouette: dict[str, tuple[float, float, float] | None] = {}
    by_silhouette: dict[str, tuple[float, float]] = {}
    for s in SIZES:
        if n[s] >= 5:
            medians[s] = _median_template(patches[s])
            templates[s], q[s] = _centre_on_outline(medians[s], 0.5 * d[s], polarity[s])
            method[s] = "learned"
            centred[s] = "symmetry" if q[s] < _SYMMETRIC else "outline"
    # a template that was point-symmetric and lost it on re-learning was learned from worse
    # detections (backlit glass: once the small template is right, a large bead's bright
    # centre passes for a small bead and the large ones left are not beads): the last one stays
    if previous is not None and q_previous:
        for s in list(q):
            if (q_previous.get(s, 1.0) < _SYMMETRIC and q[s] > _SYMMETRIC
                    and previous.method[s] == "learned"):
                templates[s], q[s] = previous.templates[s], q_previous[s]
                n[s] = previous.n_beads[s]
                if previous.centred_on:
                    centred[s] = previous.centred_on[s]
    # one lamp for both sizes: where one looks point-symmetric and the other lit from one side
    # (a low lamp: 0.019 against 0.027), both are lit, and the symmetric-looking one is centred
    # on its outline too (its point of symmetry is 0.66 px off)
    if (len(q) == 2 and (q["S"] < _SYMMETRIC) != (q["L"] < _SYMMETRIC)
            and not any(_broken(q, s, previous is not None) for s in SIZES)):
        s = "S" if q["S"] < _SYMMETRIC else "L"
        templates[s], q[s] = _centre_on_outline(medians[s], 0.5 * d[s], polarity[s],
                                                use_symmetry=False)
        centred[s] = "outline"
    # both sizes lit from one side (one lamp): each is centred on its silhouette, seen in how
    # the beads' patches disagree, where it can be seen. The lamp moves the outline along rays
    # (a sphere's unlit side is as dark as the gap), not the place where a bead's own pixels
    # end. (Where one size only looks lit, that is not a lamp: a template learned on what is
    # not a bead, or backlit glass's large lens, 0.03 against 0.005.)
    # (Both or neither: one size centred one way and the other another would not be one
    # sphere at two scales.)
    if len(q) == 2 and min(q.values()) >= _SYMMETRIC and silhouette_of is not None:
        for s in SIZES:
            silhouette[s] = silhouette_of(s)
        found_both = {s: v for s, v in silhouette.items() if v is not None}
        if len(found_both) == 2:
            for s, (dy, dx, _r) in found_both.items():
                templates[s] = _shifted(medians[s], dy, dx)
                by_silhouette[s] = (dy, dx)
                centred[s] = "silhouette"
        log.info("learn_appearance: silhouette centres %s (used for %s)",
                 {s: None if v is None else tuple(round(x, 2) for x in v)
                  for s, v in silhouette.items()}, sorted(by_silhouette))
    log.info("learn_appearance: templates' antisymmetric parts %s (beads %s)", q, n)
    # one lamp, one material: where one size's mean bead is point-symmetric and the other's is
    # far from it, the other was learned from what is not a bead (the gaps between beads, a
    # piece of a neighbour) and is started again from the first, rescaled
    for s, o in (("S", "L"), ("L", "S")):
        if (s in q and o in q and _broken(q, s, previous is not None)
                and method[o] == "learned"):
            del templates[s]
            by_silhouette.pop(s, None)
            log.info("learn_appearance: the %s template (antisymmetric part %.2f) is "
                     "re-seeded from the %s one", s, q[s], o)
    for s, o in (("S", "L"), ("L", "S")):
        if s not in templates:
            templates[s] = _scaled(templates[o], d[s] / d[o], h[s])
            method[s] = "scaled"
            centred[s] = "rescaled"
    r_fit, blur = _outline_fields(templates, d, polarity)
    pol = dict(polarity)
    return Appearance(d_small_px=d["S"], d_large_px=d["L"], templates=templates, polarity=pol,
                      r_fit_px=r_fit, n_beads=n, method=method, edge_sigma_px=blur,
                      centred_on=centred,
                      source=str(getattr(source, "name", type(source).__name__))), q, \
        by_silhouette


def _broken(q: dict[str, float], s: str, relearned: bool = True) -> bool:
    """Whether the template of size ``s`` was learned from what is not a bead, judged by its
    antisymmetric part ``q[s]`` against the other size's (constants ``_BROKEN``, ``_ONE_LAMP``;
    the second only on ``relearned`` templates, from the detector's beads: the bootstrap's few
    beads of a size, 19-43, make a noisy template)."""
    o = "L" if s == "S" else "S"
    if s not in q or o not in q or q[o] >= _SYMMETRIC:
        return False
    return q[s] > _BROKEN or (relearned and q[s] > max(2 * _SYMMETRIC, _ONE_LAMP * q[o]))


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
           spacing: dict[str, float] | None = None,
           silhouette_d: dict[str, float] | None = None,
           face_d: dict[str, float] | None = None, scale_match: float = math.nan) -> None:
    """Warnings on diameters that look wrong.

    ``silhouette_d``: each size's diameter where its beads' patches stop agreeing, px
    (:func:`~.outline.silhouette_centre`; NaN where it cannot be seen): more than 15 % off is
    warned (measured 0.93-1.06 of the true diameter on seven looks, real hydrogel 1.04; it
    finds given diameters 20 % small on lit glass and 25 % large on backlit beads, which the
    outline does not). It does not overrule the outline: with neighbours masked to the given
    diameter, a diameter 25 % too large can confirm itself (the hydrogel).
    ``spacing``: the median distance of each size's detections to their nearest neighbour
    of that size, px. In a packing, touching beads are one diameter apart whatever their look,
    so a spacing within -10 ... +20 % of the given diameter confirms it when the outline (which
    the lighting moves: front-lit glass measures 16 % small) does not. So does a rim round the
    outline that ends within ``_RIM_AGREE`` of the given diameter where the silhouette does too
    (:func:`_rim_far_side_px`: a lens inside a dark rim, backlit glass).
    ``face_d``: the diameter of the faces each size's detections lie in against the gap, px
    (:func:`_face_diameters_px`; NaN where not read): more than ``_FACE_AGREE`` off is warned
    where neither the silhouette nor the outline is (fringed discs given radii: the "small"
    beads are fringes inside discs twice as large, where the face's floor keeps the
    silhouette and the outline of the given size).
    Both sizes' spacings below ``_SPACING_CLOSE`` of their diameters are warned where nothing
    else is (touching beads cannot be closer: lit glass given 20 % large), and both above
    ``_SPACING_FAR`` where both sizes' faces are more than ``_FACE_BEYOND`` of their diameters
    (beads apart lie in faces of their own size: photoelastic crops given radii, the gaps
    between the discs taken for dark beads).
    ``scale_match``: the residual of the two templates' match as one bead at two scales
    (:func:`~.outline.scale_offset`; NaN where they are not both lit from one side): above
    ``_SCALE_WARN`` is warned where nothing else is (lit glass given radii, a low lamp).
    """
    warned = 0
    total = sum(counts.values())
    names = {"S": "d_small_px", "L": "d_large_px"}
    for s in SIZES:
        dg = app.d_small_px if s == "S" else app.d_large_px
        if total and counts[s] < max(2, 0.01 * total):
            _warn(f"{names[s]} = {dg:g}: beads of this size were almost never found "
                  f"({counts[s]} of {total} in {n_frames} sample frames); check the diameter "
                  "(px), or the movie holds one size only")
            warned += 1
            continue
        sd = (silhouette_d or {}).get(s, math.nan)
        if math.isfinite(sd) and abs(sd / dg - 1) > 0.15:
            _warn(f"{names[s]} = {dg:g}: the silhouette of these beads measures "
                  f"d = {sd:.1f} px ({100 * (sd / dg - 1):+.0f} %); check the diameter")
            warned += 1
            continue
        if app.method[s] == "learned" and abs(app.diameter_ratio(s) - 1) > 0.15:
            far = _rim_far_side_px(app.templates[s], 0.5 * dg, app.polarity[s],
                                   app.r_fit_px[s])
            if abs(2 * far / dg - 1) <= _RIM_AGREE and abs(sd / dg - 1) <= _RIM_AGREE:
                log.info("learn_appearance: %s = %g: the outline measures d = %.1f px, the "
                         "rim round it ends at d = %.1f px and the silhouette at %.1f px (the "
                         "diameter stands)", names[s], dg, 2 * app.r_fit_px[s], 2 * far, sd)
                continue
            gap = (spacing or {}).get(s, math.nan) / dg
            if 0.9 <= gap <= 1.2:
                log.info("learn_appearance: %s = %g: the outline measures d = %.1f px, the "
                         "spacing of touching beads %.1f px (the diameter stands)", names[s],
                         dg, 2 * app.r_fit_px[s], gap * dg)
                continue
            _warn(f"{names[s]} = {dg:g}: the outline of these beads measures "
                  f"d = {2 * app.r_fit_px[s]:.1f} px "
                  f"({100 * (app.diameter_ratio(s) - 1):+.0f} %); check the diameter")
            warned += 1
            continue
        fd = (face_d or {}).get(s, math.nan)
        if math.isfinite(fd) and abs(fd / dg - 1) > _FACE_AGREE:
            _warn(f"{names[s]} = {dg:g}: the beads of this size lie in faces of d = {fd:.1f} px "
                  f"against the gap ({100 * (fd / dg - 1):+.0f} %); check the diameter")
            warned += 1
    close = {s: (spacing or {}).get(s, math.nan) / (app.d_small_px if s == "S" else
                                                    app.d_large_px) for s in SIZES}
    if not warned and all(v < _SPACING_CLOSE for v in close.values()):  # NaN: False
        _warn(f"touching beads lie {100 * (1 - close['S']):.0f} % (small) and "
              f"{100 * (1 - close['L']):.0f} % (large) closer than their diameters: they "
              f"measure d = {close['S'] * app.d_small_px:.1f} and "
              f"{close['L'] * app.d_large_px:.1f} px; check d_small_px and d_large_px")
        warned += 1
    wide = {s: (face_d or {}).get(s, math.nan) / (app.d_small_px if s == "S" else
                                                  app.d_large_px) for s in SIZES}
    if not warned and all(close[s] > _SPACING_FAR and wide[s] > _FACE_BEYOND
                          for s in SIZES):  # NaN: False
        _warn(f"beads of neither size touch (their nearest neighbours of their size lie "
              f"{100 * (close['S'] - 1):.0f} % (small) and {100 * (close['L'] - 1):.0f} % "
              f"(large) beyond their diameters), yet they lie in faces larger than themselves "
              f"(d = {wide['S'] * app.d_small_px:.1f} and {wide['L'] * app.d_large_px:.1f} px): "
              "parts of larger beads or gaps taken for beads? check d_small_px and d_large_px "
              "(px, not radii)")
        warned += 1
    if not warned and math.isfinite(scale_match) and scale_match > _SCALE_WARN:
        _warn(f"the two sizes' templates do not match as one bead at two scales (residual "
              f"{scale_match:.2f} of the variance; beads of both sizes under one lamp: below "
              f"{_SCALE_WARN:g}): check d_small_px and d_large_px")


def _rim_far_side_px(template: NDArray[np.floating], r_px: float, polarity: int,
                     r_outline_px: float) -> float:
    """Radius of the far side of a rim round the outline ``r_outline_px`` of ``template``, px
    (NaN where there is none): beyond the outline, where the radial profile comes back most
    steeply from the rim (its extreme against the polarity, within ``1.15 r_px``) to the
    surround (up to ``1.3 r_px``), where the way back is at least ``_RIM_STEP`` of the fall
    from the template's centre to the rim.

    A glass sphere in backlight is a bright lens inside a dark rim: its outline (where the
    lens's fall ends) is 27-28 % inside its diameter, and the bead ends where the rim meets the
    bright gap (backlit glass: 14.5-15 and 29.5 px for 15 and 30 px beads)."""
    rho, prof = radial_profile(template, 0.5)
    ok = np.isfinite(prof)
    rho, prof = rho[ok], polarity * prof[ok]  # the bead's side up
    if rho.size < 8:
        return math.nan
    sp = np.convolve(np.pad(prof, 1, mode="edge"), [0.25, 0.5, 0.25], mode="valid")
    rim_win = np.flatnonzero((rho > r_outline_px) & (rho <= 1.15 * r_px))
    if rim_win.size == 0:
        return math.nan
    i_rim = int(rim_win[np.argmin(sp[rim_win])])
    back = np.flatnonzero((rho > rho[i_rim]) & (rho <= 1.3 * r_px))
    if back.size < 2:
        return math.nan
    fall = float(sp[0] - sp[i_rim])
    rise = float(sp[back].max() - sp[i_rim])
    if fall <= 0 or rise < _RIM_STEP * fall:
        return math.nan
    slope = np.gradient(sp, rho)[back]  # the way back, outward
    return float(rho[back][int(np.argmax(slope))])


def _face_diameters_px(imgs: Sequence[NDArray[np.float32]], arrays: Sequence[dict[str, NDArray]],
                       d: dict[str, float], polarity: dict[str, int]) -> dict[str, float]:
    """Per size, the median diameter of the face against the gap that its detections lie in,
    px (NaN where it is not read).

    Where the beads' faces have a floor clear of the gap
    (:class:`~.silhouette.SilhouetteLevels`: photoelastic discs whatever their fringes, backlit
    beads), a bead's face is a disc of its own diameter with gap beside it: the largest disc of
    face within the given radius of a detection (twice the largest distance to the gap,
    :func:`scipy.ndimage.distance_transform_edt` of the frame smoothed by ``SMOOTH_SIGMA_PX``
    above the gap's reach) is the bead's. A detection of another size's bead, or of a fringe
    inside one, lies in a face of that size. Dark beads are read on the frame negated; frames
    whose faces show no floor are not read, nor detections nearer than the given large
    diameter to the frame's border.

    Parameters
    ----------
    imgs : sequence of ndarray (rows, cols)
        The sample frames.
    arrays : sequence of dict
        Their detections (:meth:`Detector.detect_arrays`: ``y_px``, ``x_px``, ``size``).
    d : dict
        The given diameters per size, px.
    polarity : dict
        The beads' polarity per size (+1 bright).

    Returns
    -------
    dict
        ``{"S": d_px, "L": d_px}``.
    """
    out = {s: math.nan for s in SIZES}
    if polarity["S"] != polarity["L"]:
        return out
    found: dict[str, list[NDArray[np.float64]]] = {s: [] for s in SIZES}
    margin = d["L"]
    for img, arr in zip(imgs, arrays, strict=True):
        y, x, size = arr["y_px"], arr["x_px"], arr["size"]
        if y.size == 0:
            continue
        # dark beads: their faces stand below the surround as bright ones stand above it
        smooth = ndimage.gaussian_filter(polarity["S"] * np.asarray(img, np.float64),
                                         SMOOTH_SIGMA_PX)
        levels = silhouette_levels(smooth, y, x, np.where(size == "S", 0.5 * d["S"],
                                                          0.5 * d["L"]))
        if not levels.usable:
            continue
        dist = ndimage.distance_transform_edt(smooth >= levels.reach)
        rows, cols = smooth.shape
        inner = ((y >= margin) & (y <= rows - 1 - margin)
                 & (x >= margin) & (x <= cols - 1 - margin))
        for s in SIZES:
            m = inner & (size == s)
            if not m.any():
                continue
            h = int(math.floor(0.5 * d[s]))
            oy, ox = np.mgrid[-h:h + 1, -h:h + 1]
            disc = np.hypot(oy, ox) <= 0.5 * d[s]
            iy = np.rint(y[m]).astype(np.int64)[:, None] + oy[disc]
            ix = np.rint(x[m]).astype(np.int64)[:, None] + ox[disc]
            found[s].append(2.0 * dist[iy, ix].max(axis=1))
    for s in SIZES:
        v = np.concatenate(found[s]) if found[s] else np.zeros(0)
        if v.size >= _FACE_MIN_BEADS:
            out[s] = float(np.median(v))
    return out


def coverage(y: NDArray[np.float64], x: NDArray[np.float64], r: NDArray[np.float64]) -> float:
    """Area of the detected discs over the area of their convex hull (0 when fewer than 3)."""
    if y.size < 3:
        return 0.0
    try:
        hull = ConvexHull(np.c_[x, y])
    except QhullError:
        return 0.0
    return float(np.pi * np.sum(r**2) / max(hull.volume, 1e-9))
