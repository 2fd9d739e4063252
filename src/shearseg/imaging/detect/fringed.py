"""The detector's fringed path: where both sizes' faces differ from bead to bead.

Photoelastic discs carry fringes that change with the load, so a bead's face says nothing of its
place and the mean bead's face is no signature (:meth:`Detector._faces_vary
<shearseg.imaging.detect.detector.Detector._faces_vary>`). Where both sizes are scored on their
outline, the final detection (never the learning) goes on through the rules of
:class:`FringedPath`, a part of :class:`~shearseg.imaging.detect.detector.Detector` kept here so
that each file has one job: the outline alignment (:meth:`FringedPath._align_outline`), faint
and dim discs found on their outline (:meth:`FringedPath._add_outlined`), and the rules on the
silhouette against the gap (:meth:`FringedPath._large_on_silhouette`,
:meth:`FringedPath._small_on_silhouette`, :meth:`FringedPath._add_on_silhouette`,
:meth:`FringedPath._centre_on_silhouette`; :mod:`~shearseg.imaging.detect.silhouette`).
The circle geometry those rules share is :mod:`~shearseg.imaging.detect.circles`; the cues
of which disc is in front, :mod:`~shearseg.imaging.detect.overlap`; the push out of the
neighbours, :mod:`~shearseg.imaging.detect.rim`. docs/detection.md, "Method", describes each
with its measurements.

Units: pixels; the centre of the top-left pixel is ``(0, 0)``, ``y`` along rows.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ._align_kernels import (
    align_centres,
)
from ._common import (
    _ALIGN_KW,
    _ALIGN_REACH,
    _PAIR_OVERLAP,
    _grid_peaks_px,
    _in_frame,
    _nearest_pixel,
)
from ._kernels import (
    greedy_nms,
    local_maxima,
    neighbours_within,
)
from .circles import (
    _SHIFT_PASSES,
    _SHIFT_STARTS_PX,
    _SILHOUETTE_GAP_INSIDE,
    _SILHOUETTE_INSET_PX,
    _SILHOUETTE_RAYS,
    _between_two,
    _disc_circles,
    _gap_first_centres,
    _gap_rim_centres,
    _in_front,
    _lens_fraction,
    _lobe_starts,
    _moved_aside,
    _rim_seen,
    _silhouette_circle,
    _silhouette_radius,
    _smoothed,
    _starts_px,
)
from .contact_fit import contact_centres, rim_information
from .contacts import rim_seen_centres, touching_centres
from .faces import (
    _flat_face_ncc,
)
from .occlusion import crescent_front_moves
from .outline import outline_all_round, outline_sectors
from .overlap import (
    _FRONT_MAX_MOVE_PX,
    _FRONT_PASSES,
    _FRONT_STARTS_PX,
    _HOLE_BORDER,
    front_moves,
    front_starts,
    hole_starts,
)
from .recentre import BAND_PX as _WIDE_BAND_PX
from .recentre import recentred_wide
from .rim import clear_of_neighbours
from .silhouette import (
    SilhouetteLevels,
    silhouette_centres,
    silhouette_levels,
)
from .silhouette import gap_inside as _gap_inside
from .symmetry import MAX_COST as _SYMMETRIC_COST
from .symmetry import symmetric_centres, symmetric_nearby, symmetry_cost
from .unclaimed import (
    LARGE_MAX_MOVE_PX,
    LOBED_LARGE_LOBES,
    LOBED_LARGE_RAYS,
    border_px,
    cut_large_faces,
    cut_large_lobes,
    front_of_all,
    large_starts,
    lobes_within,
    overlapped_starts,
)

if TYPE_CHECKING:
    from .detector import _SizeFilter

#: Where both sizes' faces differ from bead to bead (fringed discs, :meth:`Detector._faces_vary`),
#: each bead is re-centred on its outline (:meth:`Detector._align_outline`): first by at most
#: this many one-pixel moves up the outline score, then aligned to the template's rotational
#: mean on its steepest pixels (2000: about all of a large bead's disc; 400, measured without
#: the climb, left photoelastic large beads at 0.85 px RMS against 0.70 px; a climb of 2, 4 or
#: 8 moves gave the same figures).
_OUTLINE_CLIMB_STEPS = 4
_ROUND_SAMPLES = 2000
#: ... and a candidate that scores below ``min_score`` but at least this fraction of it is a
#: bead where its outline runs all round it and it overlaps no bead found more than beads of
#: a front layer overlap (:meth:`Detector._add_outlined`): a bead whose neighbours touch it all
#: round, beads behind filling the gaps, has no dark surround for the score to find.
#: The outline decides, the floor only spares work: photoelastic small recall at 2 / 3 / 6
#: frames 0.953 / 0.948 / 0.949 with 0.5, 0.959 / 0.954 / 0.954 with 0.3 (the precision the
#: same), and 0 adds nothing to 0.3 (but 8 % more time).
_OUTLINED_SCORE = 0.3
#: ... where its outline shows in this many of 8 sectors (:func:`outline_all_round`): more
#: than the 4 that two touching beads of half the radius show along their axis, fewer than the
#: 6 asked of a large detection that lost to small ones (a front bead ringed by touching
#: neighbours loses its outline where one's rim is as bright as its own). Photoelastic
#: small / large recall at 3 frames 0.954 / 0.956 with 6, 0.954 / 0.969 with 5 (large beads
#: confused 4 -> 2, small precision 0.979 -> 0.982); 6 frames 0.954 / 0.957 -> 0.964 / 0.964.
_OUTLINED_SECTORS = 5
#: ... and the candidates are the peaks of the response above this (not ``min_contrast``): a
#: bead's fringes correlate with those the mean bead kept by chance (photoelastic, 3 frames:
#: 20 of the 59 small beads missed and 3 of the 10 large ones had a peak within 1.6 px of
#: their centre of -0.1 to 0.197, below the 0.2 of ``min_contrast``).
_TEXTURED_MIN_CONTRAST = 0.0
#: A faint candidate whose outline runs all round it (:meth:`Detector._add_outlined`) within
#: this many small diameters of a small bead found is the same blob (two beads of a front
#: layer lie at least (1 - ``_PAIR_OVERLAP``) d_S apart, and circles this close overlap by more
#: than half their diameter): a front disc, or the front disc merged with the one behind it,
#: which the outline score prefers. Of the two places the bead's centre is the one
#: whose circle of the bead's radius has the outline in at least ``_FRONT_SECTORS`` more of 16
#: sectors (:func:`~shearseg.imaging.detect.outline.outline_sectors`): a front disc occludes
#: what lies behind it, so its outline runs all round it, while the merged place's circle cuts
#: across the front disc's face on one side and the disc behind's on the other. Photoelastic
#: small P / R / RMS at 3 frames: 0.983 / 0.954 / 1.05 -> 0.983 / 0.956 / 1.01 px with 0.45
#: and 3; with 0.3, R 0.955; with 0.85 (any overlap beyond a front layer's) R 0.948 (a front
#: bead moved onto the visible crescent of a disc 14-25 px behind it); 2 sectors, 6 frames:
#: P 0.983 -> 0.982. It can fail: at 3 frames one front bead, touching a neighbour as bright
#: as itself, went to the brighter disc 9 px behind it (3 beads recovered, 1 lost).
_SAME_BLOB = 0.45
_FRONT_SECTORS = 3
#: Sectors of 8 in which a dim small candidate (:meth:`Detector._dim_candidates`) shows its
#: outline, at its peak and re-centred, and the key of those candidates in ``faint``.
_DIM_SECTORS = 7
_DIM = "S dim"
#: A small detection between two discs (:meth:`Detector._small_between_discs`): circles of
#: the small silhouette radius are fitted from starts this far from it, px, in 8 directions
#: (a front disc merged with the disc behind it puts the detection 2-8 px off the front disc
#: and 10-12 px off the disc behind; from 7 px a fit settles on discs 0-14 px away).
#: Photoelastic small RMS at 2 / 3 / 6 frames: 0.821 / 0.700 / 0.669 px with 7 px; 0.850 /
#: 0.719 / 0.689 with (3, 6, 9, 12) (2.4 times the cost), the same with (4, 10) or (3, 7, 11);
#: 0.884 / 0.676 / 0.683 with (6, 12) ...
_BETWEEN_STARTS_PX = (7.0,)
#: ... it moves to a disc circle at most this far from it, px ...
_BETWEEN_REACH_PX = 8.0
#: ... where another disc circle, at most this far from it, px, lies on its other side, at
#: least ``_BETWEEN_SIDE_PX`` behind it along the move, and further from it than the circle
#: moved to ...
_BETWEEN_FAR_PX = 14.0
_BETWEEN_SIDE_PX = 2.0
#: ... and where the circle moved to has at least this many more rays of its rim seen (on
#: the gap, or on a valley against a touching neighbour, of 72) than the detection's own.
#: Photoelastic small RMS at 2 / 3 / 6 frames 0.884 / 0.741 / 0.738 -> 0.821 / 0.700 / 0.669
#: px, precision and recall unchanged (measured with starts (3, 6, 9, 12): with 0 rays 0.847 /
#: 0.726 / 0.696 against 0.851 / 0.719 / 0.689, more beads on their disc moved; without
#: asking the circle moved to to be the nearer, 0.821 / 0.588 / 0.600 px but 2 front discs of
#: 1459 lost at 6 frames, moved onto the disc behind, whose crescent shows more rim than the
#: front disc ringed by its neighbours).
_BETWEEN_MORE_RAYS = 4
#: Only detections with fewer rays of their own rim seen than this are looked at (those at
#: their disc show more; photoelastic: the same figures as asking all, at two thirds of the
#: cost).
_BETWEEN_MAX_SEEN = 30
#: Two disc circles on the silhouette closer than a front layer allows (``_PAIR_OVERLAP``) but
#: at least this many small diameters apart are two beads, one in front and one behind
#: (:meth:`Detector._add_overlapping`): two discs a radius apart overlap by 39 % of a disc's
#: area, so the one behind still shows most of its face.
_OVERLAP_APART = 0.5
#: ... and where the beads found overlapping it cover at most this fraction of its disc
#: (:func:`_lens_fraction`, summed): it shows the greater part of its face, as a bead does
#: (beside two discs 14 and 16 px away, 78 % of it would be covered).
_OVERLAP_COVERED = 0.5
#: A circle of the small silhouette radius with no gap inside, whole in the frame and clear of
#: every bead found by front-layer limits is a disc with this many of its 72 rays on the gap,
#: fewer than ``_SILHOUETTE_RAYS`` (:meth:`Detector._add_ringed`): a front disc ringed by
#: touching neighbours, discs behind filling the gaps, shows little of its rim against the gap
#: (photoelastic, 3 frames: 3 such front discs missed, 9-12 rays). Small recall at 3 frames
#: 0.985 -> 0.988 with 6 or 8, 0.986 with 10; packings 10-12 the same, 20-22 +1 disc.
_RINGED_RAYS = 8

__all__ = ["FringedPath"]


class FringedPath:
    """The fringed path's methods of :class:`~shearseg.imaging.detect.detector.Detector`
    (a mixin: it uses the detector's filters, diameters and limits, and holds no state)."""

    # what the methods use of the detector (declared for the type checker; set by Detector)
    shape: tuple[int, int]
    d_small_px: float
    d_large_px: float
    binning: int
    nms_factor: float
    _filters: dict[str, _SizeFilter]

    def _small_in_large_px(self) -> float:  # pragma: no cover - Detector's
        raise NotImplementedError

    def _centre_on_silhouette(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
    ) -> tuple[tuple[NDArray, NDArray, NDArray], tuple[NDArray, NDArray, NDArray]]:
        """``large`` and ``small`` ``(x, y, score)`` (px) re-centred on their silhouette
        against the gap (:mod:`~shearseg.imaging.detect.silhouette`), where both sizes' faces
        vary and the faces have a floor well above the gap (bright discs only); otherwise as
        given. The fringes near a disc's rim and its neighbours pull the alignment to the
        round mean bead (:meth:`_align_outline`); the silhouette, read ray by ray where the
        gap shows, does not depend on the face."""
        if self._filters["L"].polarity < 0 or self._filters["S"].polarity < 0:
            return large, small
        img64 = img.astype(np.float64)
        smooth = _smoothed(img) if smooth is None else smooth
        r = {"L": 0.5 * self.d_large_px, "S": 0.5 * self.d_small_px}
        levels = self._levels_of_both(smooth, large, small)
        if not levels.usable:
            return large, small
        out = []
        for label, (x, y, s) in (("L", large), ("S", small)):
            yn, xn = _gap_first_centres(img64, y, x, r[label], levels, smooth,
                                        max(1.5, _ALIGN_REACH * 2 * r[label]))
            out.append((xn, yn, s))
        return out[0], out[1]

    def _levels_of_both(
        self, smooth: NDArray[np.float64], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray],
    ) -> SilhouetteLevels:
        """The silhouette levels of ``smooth`` with the faces' floor measured on both sizes'
        detections ``(x, y, score)`` (px), each at its own radius."""
        return silhouette_levels(
            smooth, np.concatenate([large[1], small[1]]), np.concatenate([large[0], small[0]]),
            np.concatenate([np.full(large[0].size, 0.5 * self.d_large_px),
                            np.full(small[0].size, 0.5 * self.d_small_px)]))

    def _add_outlined(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray],
        faint: dict[str, tuple[NDArray, NDArray, NDArray]],
    ) -> tuple[tuple[NDArray, NDArray, NDArray], tuple[NDArray, NDArray, NDArray]]:
        """``large`` and ``small`` ``(x, y, score)`` (px, best first) with the ``faint``
        candidates of each size (:meth:`_find`: scoring below ``min_score`` on the outline)
        that are beads by their outline: it runs all round them (:func:`outline_all_round`)
        at their peak pixel and again once re-centred on it (:meth:`_align_outline`), and
        there they overlap no bead found (nor one added before them, best first; the large ones
        first) more than beads of a front layer overlap: two beads of one size by
        ``_PAIR_OVERLAP`` of their diameter, a small one a large one by ``_MAX_OVERLAP`` of the
        small diameter (the limit of :meth:`_compete`); but a small bead found within half
        the small radius of a large one's centre is its fringes, as in :meth:`_compete`, and
        gives way to it (a large disc of low fringe order, a bright face darkening towards its
        outline, looks like a small bead at its centre to the small outline score). The small
        beads found are large candidates too, after the faint large ones
        (:meth:`_large_at_small`): a dim large disc may score nothing on the large outline.
        A faint small candidate within ``_SAME_BLOB`` d_S of one small bead found, and
        overlapping nothing else, is the same blob: the bead moves there where the outline
        runs round ``_FRONT_SECTORS`` more of 16 sectors about it (a front disc merged with
        the disc behind it). Last, the dim small candidates (:meth:`_dim_candidates`, under
        ``faint[_DIM]``), held to ``_DIM_SECTORS``.

        Where the faces differ from bead to bead, the score is the outline's and the surround's
        (:func:`_flat_face_ncc`), and a front bead whose neighbours touch it all round, with
        beads behind filling the gaps between them, has no dark surround to show; its outline
        is still there, and a gap between beads, or a bead's fringes, has no outline of a
        bead's radius all round that clears the beads found.
        """
        r = {"L": 0.5 * self.d_large_px, "S": 0.5 * self.d_small_px}
        lim_ls = self._small_in_large_px()
        found = {"L": large, "S": small}
        px = np.concatenate([large[0], small[0]])
        py = np.concatenate([large[1], small[1]])
        p_large = np.concatenate([np.ones(large[0].size, bool), np.zeros(small[0].size, bool)])
        # the small beads found, by their index in ``small`` (the others -1)
        p_small = np.concatenate([np.full(large[0].size, -1), np.arange(small[0].size)])
        drop_s = np.zeros(small[0].size, bool)
        # small beads found moved to a faint candidate of their blob: index -> (x, y)
        moved: dict[int, tuple[float, float]] = {}
        sec_s: NDArray[np.int64] | None = None
        img64 = img.astype(np.float64)  # (outline_all_round samples it in float64, twice a call)
        passes = (("L", faint.get("L"), _OUTLINED_SECTORS),
                  ("L", self._large_at_small(img, small), _OUTLINED_SECTORS),
                  ("S", faint.get("S"), _OUTLINED_SECTORS), ("S", faint.get(_DIM), _DIM_SECTORS))
        for label, cand, n_sec in passes:
            if cand is None or cand[0].size == 0:
                continue
            f = self._filters[label]
            ok = outline_all_round(img64, cand[1], cand[0], r[label], f.polarity,
                                   min_sectors=n_sec)
            cx, cy, cs = self._align_outline(img, tuple(c[ok] for c in cand), f)  # type: ignore[arg-type]
            ok = outline_all_round(img64, cy, cx, r[label], f.polarity, min_sectors=n_sec)
            same = (1 - _PAIR_OVERLAP) * 2 * r[label]
            if label == "S":
                sec_c = outline_sectors(img64, cy, cx, r["S"], f.polarity, 16)
                if sec_s is None:
                    sec_s = outline_sectors(img64, small[1], small[0], r["S"], f.polarity, 16)
            added = []
            for j in np.flatnonzero(ok):
                lim = np.where(p_large == (label == "L"), same, lim_ls)
                d = np.hypot(px - cx[j], py - cy[j])
                # a small bead found at a large one's centre is its fringes (_compete)
                centre = (d < 0.5 * r["S"]) & (p_small >= 0) if label == "L" else d < 0
                blk = np.flatnonzero((d < lim) & ~centre)
                if (label == "S" and blk.size == 1 and p_small[blk[0]] >= 0
                        and d[blk[0]] < _SAME_BLOB * self.d_small_px):
                    # one blob: its centre is where the outline runs round more of it
                    k = int(p_small[blk[0]])
                    if sec_c[j] >= sec_s[k] + _FRONT_SECTORS:
                        moved[k] = (cx[j], cy[j])
                        sec_s[k] = sec_c[j]
                        px[blk[0]], py[blk[0]] = cx[j], cy[j]
                    continue
                if np.all((d >= lim) | centre):
                    added.append(j)
                    drop_s[p_small[centre]] = True
                    px, py = np.append(px, cx[j]), np.append(py, cy[j])
                    p_large = np.append(p_large, label == "L")
                    p_small = np.append(p_small, -1)
            if added:
                found[label] = tuple(np.concatenate([a, c[added]])  # type: ignore[assignment]
                                     for a, c in zip(found[label], (cx, cy, cs), strict=True))
        if moved:
            sx, sy = found["S"][0].copy(), found["S"][1].copy()
            for k, (x_m, y_m) in moved.items():
                sx[k], sy[k] = x_m, y_m
            found["S"] = (sx, sy, found["S"][2])
        if drop_s.any():
            keep = np.ones(found["S"][0].size, bool)
            keep[:drop_s.size] = ~drop_s
            found["S"] = tuple(a[keep] for a in found["S"])  # type: ignore[assignment]
        return found["L"], found["S"]

    def _dim_candidates(self, img: NDArray[np.float32], resp: NDArray[np.float32],
                        iy: NDArray[np.int64], ix: NDArray[np.int64], score: NDArray[np.float64],
                        f: _SizeFilter, floor: float) -> tuple[NDArray, NDArray, NDArray]:
        """Small candidates ``(x, y, score)`` (px, best first) of a dim fringed disc, for
        :meth:`_add_outlined`: the candidates ``(iy, ix)`` (px) scoring below ``floor`` on the
        outline, and the peaks of the response below ``_TEXTURED_MIN_CONTRAST``, that show
        their outline in ``_DIM_SECTORS`` of 8 sectors at their peak.

        A disc whose fringes leave its face dark (a low fringe order near a dark fringe) is
        darker than its bright neighbours: the outline score, which compares the face's mean
        and the surround's with the mean bead's, gives it nothing (-0.1 to 0.16 on
        photoelastic discs), and its response peaks below 0. Its outline is still there, a
        step down from its face to the gaps about it; asked of more sectors than of a faint
        candidate, since the score says nothing. Small beads only: a gap ringed by beads has
        the opposite step at the small radius, while the large radius about a cluster of
        small beads often shows a step in 6 or 7 sectors.
        """
        b = self.binning
        ly, lx = local_maxima(resp, -np.inf, 1)
        neg = resp[ly, lx] < _TEXTURED_MIN_CONTRAST
        ly, lx = ly[neg], lx[neg]
        if b > 1:
            _, _, ly, lx = _grid_peaks_px(resp, ly, lx, b, self.shape)
        dy = np.concatenate([iy[score < floor], ly])
        dx = np.concatenate([ix[score < floor], lx])
        ok = outline_sectors(img.astype(np.float64), dy.astype(np.float64), dx.astype(np.float64),
                             0.5 * f.d_px, f.polarity) >= _DIM_SECTORS
        dy, dx = dy[ok], dx[ok]
        ds = np.clip(_flat_face_ncc(img, dy, dx, *f.flat), 0.0, None)
        order = np.argsort(-ds, kind="mergesort")
        return dx[order].astype(np.float64), dy[order].astype(np.float64), ds[order]

    def _large_at_small(self, img: NDArray[np.float32], small: tuple[NDArray, NDArray, NDArray]
                        ) -> tuple[NDArray, NDArray, NDArray]:
        """The ``small`` detections ``(x, y, score)`` (px) as large candidates ``(x, y, score on
        the large outline)`` for :meth:`_add_outlined`, where a large disc about them lies whole
        in the frame.

        A large fringed disc of low fringe contrast, a grey face darker than its bright
        neighbours, scores nothing on the large outline (its face is darker than their faces
        around it, the mean bead's brighter than its gaps), and its concentric fringes make a
        small disc at its centre that the small score takes. What tells the two apart is the
        large bead's outline, a circle of its radius: :meth:`_add_outlined` takes the large
        one where that outline runs all round, as for a faint large candidate, and where it
        overlaps no other bead beyond front-layer limits (a small bead in a hole has the gap
        about it, no large outline); the small one at its centre then gives way. Only where
        the frame shows the whole large circle: beyond the border the outline test samples
        the border's pixels repeated, not the outline (a precaution: on render3d the same
        figures without it). Photoelastic, large beads labelled small: 2 frames 3 -> 0, 3
        frames 2 -> 1, 6 frames 7 -> 6.
        """
        x, y = small[0], small[1]
        f = self._filters["L"]
        r = 0.5 * self.d_large_px
        # (the outline test samples up to 1.2 r)
        whole = _in_frame(x, y, 1.2 * r, img.shape)
        if f.flat is None or not whole.any():
            return np.empty(0), np.empty(0), np.empty(0)
        iy, ix = _nearest_pixel(y[whole], x[whole], img.shape)
        score = np.clip(_flat_face_ncc(img, iy, ix, *f.flat), 0.0, None)
        order = np.argsort(-score, kind="mergesort")
        return x[whole][order], y[whole][order], score[order]

    def _small_silhouette(
        self, img: NDArray[np.float32], small: tuple[NDArray, NDArray, NDArray],
        smooth: NDArray[np.float64] | None,
    ) -> tuple[NDArray[np.float64], SilhouetteLevels] | None:
        """The smoothed frame and its silhouette levels with the faces' floor measured on the
        ``small`` detections, as the rules judged on the silhouette read them
        (:meth:`_large_on_silhouette`, :meth:`_small_on_silhouette`,
        :meth:`_add_on_silhouette`); ``None`` where they do not apply: dark beads, no small
        detection, or faces without a floor above the gap. The floor is the small
        detections': a false large detection (small beads about the gaps between them) holds
        those gaps, which is what the rules find out."""
        if (self._filters["L"].polarity < 0 or self._filters["S"].polarity < 0
                or small[0].size == 0):
            return None
        smooth = _smoothed(img) if smooth is None else smooth
        levels = silhouette_levels(smooth, small[1], small[0], 0.5 * self.d_small_px)
        return (smooth, levels) if levels.usable else None

    def _small_rim_read(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None,
    ) -> tuple[NDArray[np.float64], SilhouetteLevels, float] | None:
        """The smoothed frame, its silhouette levels on both sizes' detections
        (:meth:`_levels_of_both`) and the small detections' silhouette radius, px, for the
        rules that move a small disc where more of its rim is seen (:meth:`_clear_small`,
        :meth:`_recentre_wide`); ``None`` where they do not apply: dark beads, no small
        detection, or faces without a floor above the gap."""
        if (self._filters["L"].polarity < 0 or self._filters["S"].polarity < 0
                or small[0].size == 0):
            return None
        smooth = _smoothed(img) if smooth is None else smooth
        lev = self._levels_of_both(smooth, large, small)
        if not lev.usable:
            return None
        return smooth, lev, _silhouette_radius(smooth, lev, small[1], small[0],
                                               0.5 * self.d_small_px)

    def _small_silhouette_radius(
        self, img: NDArray[np.float32], small: tuple[NDArray, NDArray, NDArray],
        smooth: NDArray[np.float64] | None,
    ) -> tuple[NDArray[np.float64], SilhouetteLevels, float] | None:
        """:meth:`_small_silhouette` and the small detections' own silhouette radius, px
        (:func:`_silhouette_radius`), for the rules that fit circles of the small size."""
        read = self._small_silhouette(img, small, smooth)
        if read is None:
            return None
        smooth, levels = read
        return smooth, levels, _silhouette_radius(smooth, levels, small[1], small[0],
                                                  0.5 * self.d_small_px)

    def _silhouette_candidates(
        self, img: NDArray[np.float32], small: tuple[NDArray, NDArray, NDArray],
        faint: dict[str, tuple[NDArray, NDArray, NDArray]], smooth: NDArray[np.float64] | None,
    ) -> tuple[NDArray[np.float64], SilhouetteLevels, float, NDArray, NDArray, NDArray] | None:
        """:meth:`_small_silhouette_radius` and the candidates ``(x, y, score)`` (px) of the
        rules that add small discs found on the silhouette: the faint and dim small candidates
        (``faint["S"]``, ``faint[_DIM]``, :meth:`_find`) and the centres the rim against the
        gap points to (:func:`_gap_rim_centres`: a disc whose fringes match no template still
        shows its rim against the gap)."""
        cands = [c for c in (faint.get("S"), faint.get(_DIM)) if c is not None and c[0].size]
        read = self._small_silhouette_radius(img, small, smooth)
        if read is None:
            return None
        smooth, levels, radius = read
        cands.append(_gap_rim_centres(smooth, levels, radius))
        return (smooth, levels, radius, np.concatenate([c[0] for c in cands]),
                np.concatenate([c[1] for c in cands]), np.concatenate([c[2] for c in cands]))

    def _addable_circles(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray],
        faint: dict[str, tuple[NDArray, NDArray, NDArray]], smooth: NDArray[np.float64] | None,
        min_rays: int, whole_only: bool = False,
    ) -> tuple[NDArray[np.float64], SilhouetteLevels, float, NDArray, NDArray, NDArray,
               NDArray[np.int64]] | None:
        """The circles of the small silhouette radius fitted from the candidates of
        :meth:`_silhouette_candidates` that may be added: ``(smooth, levels, radius, x, y,
        score, order)``, ``order`` the discs among them (:func:`_disc_circles`: ``min_rays``
        rays on the gap, no gap inside, most rays first) and (``whole_only``) whole in the
        frame; None where the silhouette cannot be read.
        Candidates that close to a bead found by a front layer's limits (``_PAIR_OVERLAP``,
        :meth:`_small_in_large_px`; a small margin for the rounding at the large beads) are
        not fitted: their circles cannot be added."""
        read = self._silhouette_candidates(img, small, faint, smooth)
        if read is None:
            return None
        smooth, levels, radius, fx, fy, fs = read
        same, lim_ls = (1 - _PAIR_OVERLAP) * self.d_small_px, self._small_in_large_px()
        reach = _SHIFT_STARTS_PX[-1]
        d = neighbours_within(fx, fy, small[0], small[1], 1, same - reach)[0][:, 0]
        free = ~np.isfinite(d)
        if large[0].size:
            d = neighbours_within(fx, fy, large[0], large[1], 1, lim_ls - reach - 1e-6)[0][:, 0]
            free &= ~np.isfinite(d)
        fx, fy, fs = fx[free], fy[free], fs[free]
        if fx.size == 0:
            return None
        cy, cx, order = _disc_circles(smooth, levels, fy, fx, radius, min_rays)
        if whole_only:
            # (a stable sort: those left keep their order)
            order = order[_in_frame(cx[order], cy[order], radius, img.shape)]
        return smooth, levels, radius, cx, cy, fs, order

    def _large_on_silhouette(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
    ) -> tuple[tuple[NDArray, NDArray, NDArray], tuple[NDArray, NDArray, NDArray]]:
        """``large`` and ``small`` ``(x, y, score)`` (px) with the large discs that the small
        detections took as their lobes or centre, found on their silhouette against the gap
        (bright discs whose faces have a floor, :class:`SilhouetteLevels`; otherwise as given).

        A fringed large disc can read as two small beads (two bright lobes) or one (a bright
        centre ringed by a dark fringe), and its outline score as no large bead. Its silhouette
        is still a circle of the large radius wherever the gap lies beside it, with its face,
        no gap, inside: from each small detection and from the mid-point of each two within
        ``0.8 d_L`` of each other (as :meth:`_compete`'s pair), and from the centres its rim
        against the gap points to (:func:`_gap_rim_centres` at the large radius: a lobe may
        lie too far off the centre for the fit to reach it), and from 3 and 6 px about each
        small detection none of whose rim lies on the gap (:func:`_lobe_starts`: a lobe
        inside a face; those circles must lie whole in the frame), a circle of the frame's large
        silhouette radius is fitted to the rays that find the gap (:func:`_silhouette_circle`),
        and it is a large disc where ``_SILHOUETTE_RAYS`` of them lie on it and no gap inside
        it, and it overlaps no large bead found by more than ``_PAIR_OVERLAP`` of ``d_L``
        (best first). Two small beads, or one, have no such circle: about them the large
        circle crosses the gap between or beside them. The small detections within
        :meth:`_small_in_large_px` of a disc added are its lobes and go. Scored as
        :meth:`_large_at_small` (the large outline score at the nearest pixel). First, a
        large detection whose circle, fitted from it and whole in the frame, has gap inside
        (``_SILHOUETTE_GAP_INSIDE``) goes: it is small beads about the gaps between them. The
        faces' floor is the small detections' (a false large one holds those gaps).
        """
        read = self._small_silhouette(img, small, smooth)
        if read is None or self._filters["L"].flat is None:
            return large, small
        smooth, levels = read
        r_l = 0.5 * self.d_large_px
        radius = _silhouette_radius(smooth, levels, large[1], large[0], r_l)
        if large[0].size:
            # a large detection whose circle, fitted from it and whole in the frame, has gap
            # inside is no disc: small beads about the gaps between them
            _, _, _, gap_in = _silhouette_circle(smooth, levels, large[1], large[0], radius)
            whole = _in_frame(large[0], large[1], radius, img.shape)
            keep = ~whole | (gap_in <= _SILHOUETTE_GAP_INSIDE)
            large = tuple(a[keep] for a in large)  # type: ignore[assignment]
        sx, sy = small[0], small[1]
        i, j = np.nonzero(np.triu(np.hypot(sx[:, None] - sx, sy[:, None] - sy)
                                  < 2 * 0.8 * r_l, 1))
        cx = np.concatenate([sx, 0.5 * (sx[i] + sx[j])])
        cy = np.concatenate([sy, 0.5 * (sy[i] + sy[j])])
        # a large disc's rim against the gap points to its centre, wherever its fringes put
        # the small detections (lobes 7-22 px off it, from which the fit does not reach it)
        rx, ry, _ = _gap_rim_centres(smooth, levels, radius)
        # a lobe inside a face lies further off its disc's centre than the fit reaches
        oy, ox = _lobe_starts(smooth, levels, small, 0.5 * self.d_small_px)
        lobe_start = np.r_[np.zeros(cx.size + rx.size, bool), np.ones(ox.size, bool)]
        cx, cy = np.concatenate([cx, rx, ox]), np.concatenate([cy, ry, oy])
        apart = (1 - _PAIR_OVERLAP) * self.d_large_px
        if large[0].size:
            d = neighbours_within(cx, cy, large[0], large[1], 1, apart)[0][:, 0]
            cx, cy = cx[~np.isfinite(d)], cy[~np.isfinite(d)]
            lobe_start = lobe_start[~np.isfinite(d)]
        if cx.size == 0:
            return large, small
        cy, cx, n_on, gap_in = _silhouette_circle(smooth, levels, cy, cx, radius)
        ok = (n_on >= _SILHOUETTE_RAYS) & (gap_in <= _SILHOUETTE_GAP_INSIDE)
        # (a circle from a lobe's starts says a face throughout only where all of it is seen)
        ok &= ~lobe_start | _in_frame(cx, cy, radius, img.shape)
        if large[0].size:
            d = neighbours_within(cx, cy, large[0], large[1], 1, apart)[0][:, 0]
            ok &= ~np.isfinite(d)
        cand = np.flatnonzero(ok)
        if cand.size == 0:
            return large, small
        return self._add_large_circles(img, large, small, cx, cy, n_on, cand, apart)

    def _large_in_faces(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
        rays: int = _SILHOUETTE_RAYS, lobes: int = 0,
    ) -> tuple[tuple[NDArray, NDArray, NDArray], tuple[NDArray, NDArray, NDArray]]:
        """``large`` and ``small`` ``(x, y, score)`` (px) with the large discs that no candidate
        of :meth:`_large_on_silhouette` pointed to: circles fitted from
        :func:`.unclaimed.large_starts` (``_SHIFT_PASSES``, kept within ``LARGE_MAX_MOVE_PX``
        of their start), held to that rule's test (``_SILHOUETTE_RAYS`` rays on the gap, no gap
        inside, whole in the frame, ``_PAIR_OVERLAP`` of ``d_L`` from every large bead found,
        most rays first); the small detections within :meth:`_small_in_large_px` of one added
        are its lobes and go. Scored as :meth:`_large_at_small`. ``rays`` and ``lobes``: the
        rays on the gap a circle needs, and the small detections it must hold as lobes
        (:data:`.unclaimed.LOBED_LARGE_RAYS`)."""
        read = self._small_silhouette(img, small, smooth)
        if read is None or self._filters["L"].flat is None:
            return large, small
        smooth, levels = read
        radius = _silhouette_radius(smooth, levels, large[1], large[0], 0.5 * self.d_large_px)
        apart = (1 - _PAIR_OVERLAP) * self.d_large_px
        sy, sx = large_starts(smooth, levels.reach, radius, large[0], large[1], apart)
        if sy.size == 0:
            return large, small
        cy, cx, n_on, g = _silhouette_circle(smooth, levels, sy, sx, radius, n_pass=_SHIFT_PASSES)
        ok = ((n_on >= rays) & (g <= _SILHOUETTE_GAP_INSIDE)
              & (np.hypot(cy - sy, cx - sx) <= LARGE_MAX_MOVE_PX)
              & _in_frame(cx, cy, radius, img.shape))
        if large[0].size:
            ok &= ~np.isfinite(neighbours_within(cx, cy, large[0], large[1], 1, apart)[0][:, 0])
        if lobes and ok.any():
            ok &= lobes_within(cx, cy, small[0], small[1], self._small_in_large_px()) >= lobes
        cand = np.flatnonzero(ok)
        if cand.size == 0:
            return large, small
        return self._add_large_circles(img, large, small, cx, cy, n_on, cand, apart)

    def _add_large_circles(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], cx: NDArray[np.float64],
        cy: NDArray[np.float64], n_on: NDArray, cand: NDArray[np.int64], apart: float,
    ) -> tuple[tuple[NDArray, NDArray, NDArray], tuple[NDArray, NDArray, NDArray]]:
        """``large`` and ``small`` ``(x, y, score)`` (px) with the circles ``(cx, cy)`` (px) of
        indices ``cand`` added as large discs (most rays on the gap, ``n_on``, first, none within
        ``apart`` px of one taken), each scored as :meth:`_large_at_small`, and the small
        detections within :meth:`_small_in_large_px` of one added gone: its lobes. The one end
        of :meth:`_large_on_silhouette` and :meth:`_large_in_faces`."""
        keep = cand[greedy_nms(cy[cand], cx[cand], n_on[cand].astype(np.float64), apart)]
        iy, ix = _nearest_pixel(cy[keep], cx[keep], img.shape)
        score = np.clip(_flat_face_ncc(img, iy, ix, *self._filters["L"].flat), 0.0, None)
        new_large = (np.concatenate([large[0], cx[keep]]), np.concatenate([large[1], cy[keep]]),
                     np.concatenate([large[2], score]))
        lobe = np.isfinite(neighbours_within(small[0], small[1], cx[keep], cy[keep], 1,
                                             self._small_in_large_px())[0][:, 0])
        return new_large, tuple(a[~lobe] for a in small)  # type: ignore[return-value]

    def _border_large_on_silhouette(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``large`` ``(x, y, score)`` (px) less those cut by the frame's border whose circle,
        fitted from them as in :meth:`_large_on_silhouette`, has gap inside in the part that
        lies in the frame (``_SILHOUETTE_GAP_INSIDE``; bright discs whose faces have a floor,
        otherwise as given).

        A disc's face never falls to the gap, in the frame or cut by its border; a large
        detection centred a few px from the border is mostly outside the frame, and what it
        holds inside may be small beads about the gaps between them (photoelastic, 3 frames:
        two such at the top border, each hiding a front small disc). The whole ones are
        :meth:`_large_on_silhouette`'s."""
        read = self._small_silhouette(img, small, smooth)
        if read is None or large[0].size == 0:
            return large
        smooth, levels = read
        radius = _silhouette_radius(smooth, levels, large[1], large[0], 0.5 * self.d_large_px)
        cut = np.flatnonzero(~_in_frame(large[0], large[1], radius, img.shape))
        if cut.size == 0:
            return large
        _, _, _, gap_in = _silhouette_circle(smooth, levels, large[1][cut], large[0][cut], radius)
        keep = np.ones(large[0].size, bool)
        keep[cut[gap_in > _SILHOUETTE_GAP_INSIDE]] = False
        return tuple(a[keep] for a in large)  # type: ignore[return-value]

    def _small_on_silhouette(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``small`` ``(x, y, score)`` (px), each whose circle has gap inside it moved to the
        circle of a disc nearby, found on the silhouette (bright discs whose faces have a
        floor, :class:`SilhouetteLevels`; otherwise as given).

        A disc's face stands above the gap everywhere, so a circle of the small silhouette
        radius fitted from a detection (:func:`_silhouette_circle`) that still has gap inside
        it (``_SILHOUETTE_GAP_INSIDE``) is no disc: the detection sits between discs (a
        front disc merged with the disc behind it, the blob they make). Its disc is the circle
        fitted from starts ``_SHIFT_STARTS_PX`` away in 8 directions with the most rays on it
        (at least ``_SILHOUETTE_RAYS``) and no gap inside; where none is, it stays.
        """
        read = self._small_silhouette_radius(img, small, smooth)
        if read is None:
            return small
        smooth, levels, r_s = read
        x, y, sc = small
        _, _, _, gap_in = _silhouette_circle(smooth, levels, y, x, r_s)
        bad = np.flatnonzero(gap_in > _SILHOUETTE_GAP_INSIDE)
        if bad.size == 0:
            return small
        oy, ox = _starts_px(_SHIFT_STARTS_PX)
        cy, cx, n_on, g = _silhouette_circle(smooth, levels, (y[bad, None] + oy).ravel(),
                                             (x[bad, None] + ox).ravel(), r_s,
                                             n_pass=_SHIFT_PASSES)
        n_on = np.where((g <= _SILHOUETTE_GAP_INSIDE) & (n_on >= _SILHOUETTE_RAYS), n_on, -1)
        n_on, cy, cx = (a.reshape(bad.size, oy.size) for a in (n_on, cy, cx))
        best = np.argmax(n_on, axis=1)
        k = np.arange(bad.size)
        ok = n_on[k, best] >= 0
        x, y = x.copy(), y.copy()
        x[bad[ok]], y[bad[ok]] = cx[k, best][ok], cy[k, best][ok]
        return x, y, sc

    def _small_between_discs(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``small`` ``(x, y, score)`` (px), each that lies between two discs moved to the one
        nearby whose rim is most seen, then re-centred on its silhouette (bright discs whose
        faces have a floor, :class:`SilhouetteLevels`; otherwise as given).

        Only detections with fewer than ``_BETWEEN_MAX_SEEN`` rays of their own rim seen are
        looked at. A front disc merged with the disc behind it makes one blob, and its
        detection (the outline score, the template) lies between the two. Circles of the small
        silhouette radius fitted from starts ``_BETWEEN_STARTS_PX`` about the detection
        (:func:`_silhouette_circle`, ``_SHIFT_PASSES``) settle on the discs of the blob, those
        with ``_SILHOUETTE_RAYS`` rays on the gap and no gap inside. One bead's centre is never
        between two discs: where such circles lie on both sides of the detection (one within
        ``_BETWEEN_REACH_PX``, another within ``_BETWEEN_FAR_PX`` at least ``_BETWEEN_SIDE_PX``
        behind the detection along the move), it moves to the near circle whose rim is most
        seen (:func:`_rim_seen`), where that is ``_BETWEEN_MORE_RAYS`` more than its own: the
        front disc shows the whole of its rim but where it touches its neighbours, the circle
        between cuts across both faces; and only where that circle is the nearer of the two,
        since the blob's detection is pulled towards the disc that shows its whole face, the
        front one. The silhouette alone cannot tell which of two overlapping discs is in front
        (a disc behind whose crescent faces the gap can show more rim than a front disc ringed
        by touching neighbours), so where the two indications disagree, or no disc lies on the
        detection's other side, it stays. A move that comes closer to another bead than beads
        of a front layer do is refused.
        """
        read = self._small_silhouette_radius(img, small, smooth)
        if read is None:
            return small
        smooth, levels, r_s = read
        x, y, sc = small
        cy0, cx0, _, g0 = _silhouette_circle(smooth, levels, y, x, r_s)
        seen0 = np.where(g0 <= _SILHOUETTE_GAP_INSIDE, _rim_seen(smooth, levels, cy0, cx0, r_s), 0)
        # a detection whose own rim is seen on most sides sits on its disc
        ask = np.flatnonzero(seen0 < _BETWEEN_MAX_SEEN)
        if ask.size == 0:
            return small
        x, y, seen0 = x[ask], y[ask], seen0[ask]
        oy, ox = _starts_px(_BETWEEN_STARTS_PX)
        cy, cx, n_on, g = _silhouette_circle(smooth, levels, (y[:, None] + oy).ravel(),
                                             (x[:, None] + ox).ravel(), r_s, n_pass=_SHIFT_PASSES)
        disc = (n_on >= _SILHOUETTE_RAYS) & (g <= _SILHOUETTE_GAP_INSIDE)
        seen = np.full(cy.size, -1)
        seen[disc] = _rim_seen(smooth, levels, cy[disc], cx[disc], r_s)
        cy, cx, seen, disc = (a.reshape(x.size, oy.size) for a in (cy, cx, seen, disc))
        d = np.hypot(cy - y[:, None], cx - x[:, None])
        near = np.where(disc & (d <= _BETWEEN_REACH_PX)
                        & (seen >= (seen0 + _BETWEEN_MORE_RAYS)[:, None]), seen, -1)
        best = np.argmax(near, axis=1)
        k = np.arange(x.size)
        ux = (cx[k, best] - x) / np.maximum(d[k, best], 1e-9)
        uy = (cy[k, best] - y) / np.maximum(d[k, best], 1e-9)
        along = (cx - x[:, None]) * ux[:, None] + (cy - y[:, None]) * uy[:, None]
        other = disc & (d <= _BETWEEN_FAR_PX) & (along < -_BETWEEN_SIDE_PX)
        # ... and nearer the detection than any disc on its other side
        move = np.flatnonzero((near[k, best] >= 0) & other.any(axis=1)
                              & (d[k, best] < np.where(other, d, np.inf).min(axis=1)))
        if move.size == 0:
            return small
        same, lim_ls = (1 - _PAIR_OVERLAP) * self.d_small_px, self._small_in_large_px()
        x, y = small[0].copy(), small[1].copy()
        moved = []
        for i in move:
            j = ask[i]
            nx, ny = cx[i, best[i]], cy[i, best[i]]
            dd = np.hypot(x - nx, y - ny)
            dd[j] = np.inf
            if dd.min() < same or (large[0].size
                                   and np.hypot(large[0] - nx, large[1] - ny).min() < lim_ls):
                continue
            x[j], y[j] = nx, ny
            moved.append(j)
        if moved:
            lev = self._levels_of_both(smooth, large, (x, y, sc))
            if lev.usable:
                yn, xn, _ = silhouette_centres(img.astype(np.float64), y[moved], x[moved],
                                               0.5 * self.d_small_px, lev, smooth=smooth,
                                               max_shift_px=max(1.5, _ALIGN_REACH
                                                                * self.d_small_px))
                y[moved], x[moved] = yn, xn
        return x, y, sc

    def _add_on_silhouette(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray],
        faint: dict[str, tuple[NDArray, NDArray, NDArray]],
        smooth: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``small`` ``(x, y, score)`` (px) with the faint and dim small candidates
        (``faint["S"]``, ``faint[_DIM]``, :meth:`_find`), and the centres the rim against the
        gap points to (:func:`_gap_rim_centres`), that are discs by their silhouette:
        the circle fitted from them (:func:`_silhouette_circle`, ``_SHIFT_PASSES``) has
        ``_SILHOUETTE_RAYS`` rays on the gap and no gap inside, and overlaps no bead found
        (nor one added before it, most rays first) more than beads of a front layer do
        (``_PAIR_OVERLAP``, :meth:`_small_in_large_px`). Bright discs whose faces have a
        floor only (:class:`SilhouetteLevels`); otherwise as given."""
        found = self._addable_circles(img, large, small, faint, smooth, _SILHOUETTE_RAYS)
        if found is None:
            return small
        smooth, levels, radius, cx, cy, fs, ok = found
        same, lim_ls = (1 - _PAIR_OVERLAP) * self.d_small_px, self._small_in_large_px()
        # a circle between two others that can both be added goes after them
        ok = ok[np.argsort(_between_two(cx[ok], cy[ok], same, *small[:2], *large[:2],
                                        lim_ls), kind="mergesort")]
        px, py = list(small[0]), list(small[1])
        added = []
        for j in ok:
            if large[0].size and np.hypot(large[0] - cx[j], large[1] - cy[j]).min() < lim_ls:
                continue
            d = np.hypot(np.asarray(px) - cx[j], np.asarray(py) - cy[j])
            if d.min() < same:
                # one bead found in the way may sit on its blob, off its front disc
                blk = np.flatnonzero(d < same)
                aside = (None if blk.size != 1 or blk[0] >= small[0].size else
                         _moved_aside(smooth, levels, radius, np.asarray(px), np.asarray(py),
                                      int(blk[0]), cx[j], cy[j], same, large, lim_ls))
                if aside is None:
                    continue
                px[blk[0]], py[blk[0]] = aside
            added.append(j)
            px.append(cx[j])
            py.append(cy[j])
        if not added:
            return small
        n = small[0].size
        return (np.concatenate([px[:n], cx[added]]), np.concatenate([py[:n], cy[added]]),
                np.concatenate([small[2], fs[added]]))

    def _add_overlapping(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray],
        faint: dict[str, tuple[NDArray, NDArray, NDArray]],
        smooth: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``small`` ``(x, y, score)`` (px) with the discs found on the silhouette that
        :meth:`_add_on_silhouette` left because a small bead found overlaps them beyond a front
        layer's limit (``_PAIR_OVERLAP``), where every such bead lies at least
        ``_OVERLAP_APART`` d_S from them (bright discs whose faces have a floor,
        :class:`SilhouetteLevels`; otherwise as given).

        The candidates are those of :meth:`_add_on_silhouette` (faint and dim small candidates,
        the centres the rim against the gap points to), held to the same circle: fitted from
        them (:func:`_silhouette_circle`, ``_SHIFT_PASSES``, within ``_SHIFT_STARTS_PX[-1]``),
        ``_SILHOUETTE_RAYS`` rays on the gap, no gap inside, clear of the large beads (most
        rays first). Such a circle at least a radius from the bead found is another disc
        than that bead's, and the two are one in front of the other, since a front layer's
        discs barely overlap; which one was found first is chance (:meth:`_add_on_silhouette`
        keeps the first). The circle is a bead in front where the beads found cover at most
        ``_OVERLAP_COVERED`` of its disc (:func:`_lens_fraction`; beside two it may be a disc
        behind both, seen between them) and where its outline runs on across the overlap with
        the bead it overlaps most while that bead's does not (:func:`_arc_edge`, by
        ``_ARC_MARGIN`` of the faces' contrast): a disc in front hides the one behind, so
        its rim is the edge between the two faces, and the arc of the one behind lies inside
        the front face, which its fringes cross at any angle. The bead found stays (a bead
        behind, well seen beside the front one, is a bead). Added beads are re-centred on the
        silhouette with the levels of the beads found, which keep their places."""
        read = self._silhouette_candidates(img, small, faint, smooth)
        if read is None:
            return small
        smooth, levels, radius, fx, fy, fs = read
        same, lim_ls = (1 - _PAIR_OVERLAP) * self.d_small_px, self._small_in_large_px()
        apart, reach = _OVERLAP_APART * self.d_small_px, _SHIFT_STARTS_PX[-1]
        # only candidates whose circle (within ``reach`` of them) can lie between ``apart``
        # and ``same`` of the nearest bead found are fitted
        d = neighbours_within(fx, fy, small[0], small[1], 1, same + reach)[0][:, 0]
        ask = np.isfinite(d) & (d >= apart - reach)
        if large[0].size:
            d = neighbours_within(fx, fy, large[0], large[1], 1, lim_ls - reach - 1e-6)[0][:, 0]
            ask &= ~np.isfinite(d)
        fx, fy, fs = fx[ask], fy[ask], fs[ask]
        if fx.size == 0:
            return small
        cy, cx, ok = _disc_circles(smooth, levels, fy, fx, radius, _SILHOUETTE_RAYS)
        px, py = small[0], small[1]
        added = []
        judged: list[int] = []
        for j in ok:
            if large[0].size and np.hypot(large[0] - cx[j], large[1] - cy[j]).min() < lim_ls:
                continue
            # circles fitted from nearby candidates settle on one disc: judged once
            if judged and np.hypot(cx[judged] - cx[j], cy[judged] - cy[j]).min() < 0.5:
                continue
            judged.append(j)
            d = np.hypot(px - cx[j], py - cy[j])
            k = int(np.argmin(d))
            # the beads found leave it the greater part of its disc, and it is in front of
            # the one it overlaps most: its outline is the edge across their overlap
            if (apart <= d[k] < same
                    and _lens_fraction(d, 0.5 * self.d_small_px).sum() <= _OVERLAP_COVERED
                    and _in_front(smooth, levels, (cy[j], cx[j]), (py[k], px[k]), radius)):
                added.append(j)
                px, py = np.append(px, cx[j]), np.append(py, cy[j])
        if not added:
            return small
        px, py = self._centre_added(img, smooth, large, small, px, py)
        return px, py, np.concatenate([small[2], fs[added]])

    def _centre_added(
        self, img: NDArray[np.float32], smooth: NDArray[np.float64],
        large: tuple[NDArray, NDArray, NDArray], small: tuple[NDArray, NDArray, NDArray],
        x_px: NDArray[np.float64], y_px: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(x_px, y_px)`` (px), the ``small`` beads found followed by beads added after the
        centring on the silhouette (:meth:`_centre_on_silhouette`), with the added ones
        re-centred as the others were, on the levels of the beads found (which keep their
        places: the levels' floor does not move with what is added)."""
        lev = self._levels_of_both(smooth, large, small)
        n = small[0].size
        if not lev.usable or x_px.size == n:
            return x_px, y_px
        yn, xn, _ = silhouette_centres(img.astype(np.float64), y_px[n:], x_px[n:],
                                       0.5 * self.d_small_px, lev, smooth=smooth,
                                       max_shift_px=max(1.5, _ALIGN_REACH * self.d_small_px))
        return np.concatenate([x_px[:n], xn]), np.concatenate([y_px[:n], yn])

    def _add_ringed(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray],
        faint: dict[str, tuple[NDArray, NDArray, NDArray]],
        smooth: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``small`` ``(x, y, score)`` (px) with the discs ringed by their neighbours: circles
        fitted from the candidates of :meth:`_add_on_silhouette` (:func:`_silhouette_circle`,
        ``_SHIFT_PASSES``, within ``_SHIFT_STARTS_PX[-1]``) with at least ``_RINGED_RAYS``
        rays on the gap (fewer than ``_SILHOUETTE_RAYS``), no gap inside, whole in the frame
        and clear of every bead found, and of those added before them (most rays first), by a
        front layer's limits (``_PAIR_OVERLAP``, :meth:`_small_in_large_px`). Bright discs whose
        faces have a floor only (:class:`SilhouetteLevels`); otherwise as given.

        A disc's face never falls to the gap, so a whole circle with no gap inside is faces
        throughout; clear of every bead found it holds no bead found, and with part of its rim
        on the gap it is a disc. A front disc whose neighbours touch it all round, with discs
        behind filling the gaps between them, shows its rim against the gap along a few rays
        only, and fewer than the large discs' test asks (a large circle about one or two small
        beads shows up to 12 rays; here no bead lies inside)."""
        found = self._addable_circles(img, large, small, faint, smooth, _RINGED_RAYS,
                                      whole_only=True)
        if found is None:
            return small
        smooth, levels, radius, cx, cy, fs, ok = found
        return self._add_clear(img, smooth, large, small, cx, cy, ok, fs)

    def _add_clear(
        self, img: NDArray[np.float32], smooth: NDArray[np.float64],
        large: tuple[NDArray, NDArray, NDArray], small: tuple[NDArray, NDArray, NDArray],
        cx: NDArray[np.float64], cy: NDArray[np.float64], order: NDArray[np.intp],
        score: NDArray[np.float64],
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``small`` with the circles ``cx, cy`` (px) taken in ``order`` that are clear of every
        bead found and of those added before them by a front layer's limits
        (``_PAIR_OVERLAP``, :meth:`_small_in_large_px`), re-centred by :meth:`_centre_added`,
        with their ``score``."""
        same, lim_ls = (1 - _PAIR_OVERLAP) * self.d_small_px, self._small_in_large_px()
        px, py = small[0], small[1]
        added = []
        for j in order:
            if large[0].size and np.hypot(large[0] - cx[j], large[1] - cy[j]).min() < lim_ls:
                continue
            if px.size and np.hypot(px - cx[j], py - cy[j]).min() < same:
                continue
            added.append(j)
            px, py = np.append(px, cx[j]), np.append(py, cy[j])
        if not added:
            return small
        px, py = self._centre_added(img, smooth, large, small, px, py)
        return px, py, np.concatenate([small[2], score[added]])

    def _move_to_front(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``small`` ``(x, y, score)`` (px), each that sits on a disc behind a front disc
        moved to the front disc and re-centred on its silhouette (:func:`.overlap.front_moves`:
        circles fitted from :func:`.overlap.front_starts`, the lens read for the front disc's
        rim); bright discs whose faces have a floor only, otherwise as given."""
        read = self._small_silhouette_radius(img, small, smooth)
        if read is None:
            return small
        smooth, levels, r_s = read
        x, y, sc = small
        same, lim_ls = (1 - _PAIR_OVERLAP) * self.d_small_px, self._small_in_large_px()
        sy, sx, free = front_starts(smooth, levels.reach, x, y, *_starts_px(_FRONT_STARTS_PX),
                                    same, large[0], large[1], lim_ls)
        cy, cx, disc = sy.copy(), sx.copy(), np.zeros(free.shape, bool)
        if free.any():
            cy[free], cx[free], n_on, g = _silhouette_circle(smooth, levels, sy[free], sx[free],
                                                             r_s, n_pass=_FRONT_PASSES)
            disc[free] = ((n_on >= _SILHOUETTE_RAYS) & (g <= _SILHOUETTE_GAP_INSIDE)
                          & (np.hypot(cy[free] - sy[free], cx[free] - sx[free])
                             <= _FRONT_MAX_MOVE_PX))
        moves = front_moves(smooth, levels, r_s, x, y, cx, cy, disc, same, large[0], large[1],
                            lim_ls)
        if not moves:
            return small
        x, y = x.copy(), y.copy()
        moved = [j for j, _, _ in moves]
        x[moved], y[moved] = [m[1] for m in moves], [m[2] for m in moves]
        lev = self._levels_of_both(smooth, large, (x, y, sc))
        if lev.usable:
            yn, xn, _ = silhouette_centres(img.astype(np.float64), y[moved], x[moved],
                                           0.5 * self.d_small_px, lev, smooth=smooth,
                                           max_shift_px=max(1.5, _ALIGN_REACH * self.d_small_px))
            y[moved], x[moved] = yn, xn
        return x, y, sc

    def _add_in_holes(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
        to_border: bool = False,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``small`` ``(x, y, score)`` (px) with the discs that no candidate pointed to:
        circles fitted from :func:`.overlap.hole_starts` (``_FRONT_PASSES``, kept within
        ``_FRONT_MAX_MOVE_PX`` of their start) held to :meth:`_add_ringed`'s test
        (``_RINGED_RAYS`` rays on the gap, no gap inside, clear of every bead found and added
        before, most rays first); bright discs whose faces have a floor only, otherwise as
        given. Score 0: no face score. ``to_border`` (the second pass, after
        :meth:`_front_by_crescent`): starts from ``r_s`` and circles down to
        :func:`.unclaimed.border_px` from the frame's edges, not ``_HOLE_BORDER`` d_S."""
        read = self._small_silhouette_radius(img, small, smooth)
        if read is None:
            return small
        smooth, levels, r_s = read
        same, lim_ls = (1 - _PAIR_OVERLAP) * self.d_small_px, self._small_in_large_px()
        m = border_px(r_s) if to_border else max(r_s, _HOLE_BORDER * self.d_small_px)
        sy, sx = hole_starts(smooth, levels.reach, r_s, self.d_small_px, small[0], small[1],
                             same, large[0], large[1], lim_ls, r_s if to_border else None)
        if sy.size == 0:
            return small
        cy, cx, n_on, g = _silhouette_circle(smooth, levels, sy, sx, r_s, n_pass=_FRONT_PASSES)
        ok = np.flatnonzero((n_on >= _RINGED_RAYS) & (g <= _SILHOUETTE_GAP_INSIDE)
                            & (np.hypot(cy - sy, cx - sx) <= _FRONT_MAX_MOVE_PX)
                            & _in_frame(cx, cy, m, img.shape))
        ok = ok[np.argsort(-n_on[ok], kind="mergesort")]
        if to_border:
            ok = ok[~self._on_cut_large(smooth, levels, cy[ok], cx[ok], r_s)]
        return self._add_clear(img, smooth, large, small, cx, cy, ok, np.zeros(cx.size))

    def _on_cut_large(self, smooth: NDArray[np.float64], levels: SilhouetteLevels,
                      cy: NDArray[np.float64], cx: NDArray[np.float64], r_s: float
                      ) -> NDArray[np.bool_]:
        """Which circles ``(cy, cx)`` (px) within ``_HOLE_BORDER`` d_S of the frame's edges lie
        on the face of a large disc cut by the frame (:func:`.unclaimed.cut_large_faces`)."""
        return cut_large_faces(smooth, levels, cy, cx, r_s, 0.5 * self.d_large_px,
                               _HOLE_BORDER * self.d_small_px)

    def _add_over_behind(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
        to_border: bool = False,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``small`` ``(x, y, score)`` (px) with the front discs over a disc behind found first
        (:mod:`~shearseg.imaging.detect.unclaimed`): circles fitted from
        :func:`.unclaimed.overlapped_starts` as :meth:`_add_in_holes` fits its own, held to its
        test but for the beads found: between ``_OVERLAP_APART`` d_S and a front layer's limit of
        one or more small ones, and in front of each (:func:`.unclaimed.front_of_all`); bright
        discs whose faces have a floor only, otherwise as given. Score 0: no face score.
        The last rule (after :meth:`_clear_small`): a disc added here overlaps the bead found
        behind it, and :meth:`_clear_small` pushes a small bead out of the beads it overlaps (on
        6 frames, with this rule before it, a front disc 22 px from a disc added moved 4.8 px
        off its centre). ``to_border``: as :meth:`_add_in_holes`'s."""
        read = self._small_silhouette_radius(img, small, smooth)
        if read is None:
            return small
        smooth, levels, r_s = read
        same, lim_ls = (1 - _PAIR_OVERLAP) * self.d_small_px, self._small_in_large_px()
        apart = _OVERLAP_APART * self.d_small_px
        m = border_px(r_s) if to_border else max(r_s, _HOLE_BORDER * self.d_small_px)
        sy, sx = overlapped_starts(smooth, levels.reach, r_s, m, small[0], small[1], apart,
                                   large[0], large[1], lim_ls, _FRONT_MAX_MOVE_PX)
        if sy.size == 0:
            return small
        cy, cx, n_on, g = _silhouette_circle(smooth, levels, sy, sx, r_s, n_pass=_FRONT_PASSES)
        ok = np.flatnonzero((n_on >= _RINGED_RAYS) & (g <= _SILHOUETTE_GAP_INSIDE)
                            & (np.hypot(cy - sy, cx - sx) <= _FRONT_MAX_MOVE_PX)
                            & _in_frame(cx, cy, m, img.shape))
        ok = ok[np.argsort(-n_on[ok], kind="mergesort")]
        if to_border:
            ok = ok[~self._on_cut_large(smooth, levels, cy[ok], cx[ok], r_s)]
        taken = front_of_all(smooth, levels, r_s, cx, cy, ok, small[0], small[1], apart, same,
                             large[0], large[1], lim_ls, 0.5 * self.d_large_px)
        if not taken:
            return small
        px, py = self._centre_added(img, smooth, large, small,
                                    np.concatenate([small[0], cx[taken]]),
                                    np.concatenate([small[1], cy[taken]]))
        return px, py, np.concatenate([small[2], np.zeros(len(taken))])

    def _clear_small(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``small`` ``(x, y, score)`` (px), each that cuts into the beads found about it moved
        out of them where its rim is seen better there (:mod:`~shearseg.imaging.detect.rim`),
        re-centred as :meth:`_centre_on_silhouette` does; bright discs whose faces have a
        floor only, otherwise as given."""
        read = self._small_rim_read(img, large, small, smooth)
        if read is None:
            return small
        smooth, lev, r_sil = read
        img64, r_s = img.astype(np.float64), 0.5 * self.d_small_px

        def refit(x: float, y: float) -> tuple[float, float]:
            yn, xn = _gap_first_centres(img64, np.array([y]), np.array([x]), r_s, lev, smooth,
                                        max(1.5, _ALIGN_REACH * self.d_small_px))
            return float(xn[0]), float(yn[0])

        def clear_inside(x: float, y: float) -> bool:
            return bool(_gap_inside(smooth, np.array([y]), np.array([x]), r_sil, lev.reach,
                                    _SILHOUETTE_INSET_PX)[0] <= _SILHOUETTE_GAP_INSIDE)

        x, y, _ = clear_of_neighbours(
            small[0], small[1], r_s, large[0], large[1], np.full(large[0].size,
                                                                0.5 * self.d_large_px),
            refit, lambda yy, xx: _rim_seen(smooth, lev, yy, xx, r_sil), clear_inside)
        return x, y, small[2]

    def _front_by_crescent(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``small`` ``(x, y, score)`` (px), each that sits on a disc behind a front disc, or
        off its disc, moved to the disc circle beside it whose crescent (the part the other
        circle leaves) is brighter (:func:`.occlusion.crescent_front_moves`), and then the
        front discs half a small diameter or more from a bead found, in front of it, added
        (score 0: no face score); bright discs whose faces have a floor only, otherwise as
        given."""
        read = self._small_silhouette_radius(img, small, smooth)
        if read is None:
            return small
        smooth, levels, r_s = read
        same, lim_ls = (1 - _PAIR_OVERLAP) * self.d_small_px, self._small_in_large_px()
        x, y, sc = small[0].copy(), small[1].copy(), small[2]
        def found(add: bool) -> list[tuple[int, float, float]]:
            return crescent_front_moves(smooth, levels, r_s, x, y, large[0], large[1],
                                        0.5 * self.d_large_px, same, lim_ls, add=add)

        for j, xn, yn in found(add=False):
            x[j], y[j] = xn, yn
        # the adds are judged against the beads where the moves left them
        adds = found(add=True)
        if adds:
            x = np.concatenate([x, [m[1] for m in adds]])
            y = np.concatenate([y, [m[2] for m in adds]])
            sc = np.concatenate([sc, np.zeros(len(adds))])
        return x, y, sc

    def _drop_cut_large_lobes(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``small`` ``(x, y, score)`` (px) less the lobes of large discs that the frame cuts
        (:func:`.unclaimed.cut_large_lobes`); bright discs whose faces have a floor only,
        otherwise as given."""
        read = self._small_silhouette_radius(img, small, smooth)
        if read is None:
            return small
        smooth, levels, r_s = read
        radius = _silhouette_radius(smooth, levels, large[1], large[0], 0.5 * self.d_large_px)
        drop = cut_large_lobes(smooth, levels, small[0], small[1], r_s, radius, large[0], large[1],
                               (1 - _PAIR_OVERLAP) * self.d_large_px, self._small_in_large_px())
        return tuple(a[~drop] for a in small)  # type: ignore[return-value]

    def _large_of_lobes(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
    ) -> tuple[tuple[NDArray, NDArray, NDArray], tuple[NDArray, NDArray, NDArray]]:
        """:meth:`_large_in_faces` again, after the small rules, for large discs that show
        ``LOBED_LARGE_RAYS`` rays on the gap (not ``_SILHOUETTE_RAYS``) and hold
        ``LOBED_LARGE_LOBES`` small detections or more as their lobes
        (:data:`.unclaimed.LOBED_LARGE_RAYS`)."""
        return self._large_in_faces(img, large, small, smooth, rays=LOBED_LARGE_RAYS,
                                    lobes=LOBED_LARGE_LOBES)

    def _recentre_wide(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``small`` ``(x, y, score)`` (px), each moved where its silhouette fitted within a
        wider band puts it, where its rim is seen better there and it ends no further from
        touching the beads found (:mod:`~shearseg.imaging.detect.recentre`), then to the point
        about which its face is point symmetric, where it is, or, where it is not, to one
        within 0.3 d_S clear of the beads found about which a whole face is
        (:mod:`~shearseg.imaging.detect.symmetry`); bright discs whose faces have a floor
        only, otherwise as given."""
        read = self._small_rim_read(img, large, small, smooth)
        if read is None:
            return small
        smooth, lev, r_sil = read
        img64, r_s = img.astype(np.float64), 0.5 * self.d_small_px
        reach = max(1.5, _ALIGN_REACH * self.d_small_px)

        def refit(y: NDArray, x: NDArray) -> tuple[NDArray, NDArray]:
            yg, xg, _ = silhouette_centres(img64, y, x, r_s, lev, smooth=smooth, valleys=False,
                                           band_px=_WIDE_BAND_PX, max_shift_px=reach)
            yn, xn, _ = silhouette_centres(img64, yg, xg, r_s, lev, smooth=smooth)
            return yn, xn

        x, y, _ = recentred_wide(
            small[0], small[1], r_s, np.concatenate([small[0], large[0]]),
            np.concatenate([small[1], large[1]]),
            np.concatenate([np.full(small[0].size, r_s),
                            np.full(large[0].size, 0.5 * self.d_large_px)]),
            refit, lambda yy, xx: _rim_seen(smooth, lev, yy, xx, r_sil),
            lambda yy, xx: _gap_inside(smooth, yy, xx, r_sil, lev.reach,
                                       _SILHOUETTE_INSET_PX) > _SILHOUETTE_GAP_INSIDE)
        # then on their faces' point symmetry, which the rim's fringes do not bias; those
        # whose face is cut by a front disc's outline to the front disc beside them
        y, x, _ = symmetric_centres(smooth, y, x, r_s)
        y, x, _ = symmetric_nearby(smooth, y, x, r_s, (1 - _PAIR_OVERLAP) * self.d_small_px,
                                   large[1], large[0], self._small_in_large_px())
        return x, y, small[2]

    def _to_contacts(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``small`` ``(x, y, score)`` (px), each that cuts into a bead found moved to the place
        beside it that touches three or more beads found, where its face is more nearly point
        symmetric (:func:`.contacts.touching_centres`), then each that sees almost none of its
        rim to the circle beside it that sees much of it (:func:`.contacts.rim_seen_centres`);
        bright discs whose faces have a floor only, otherwise as given."""
        read = self._small_rim_read(img, large, small, smooth)
        if read is None:
            return small
        smooth, lev, r_sil = read
        x, y, _ = touching_centres(smooth, lev, r_sil, 0.5 * self.d_small_px, small[0], small[1],
                                   large[0], large[1], 0.5 * self.d_large_px)
        x, y, _ = rim_seen_centres(smooth, lev, r_sil, 0.5 * self.d_small_px, x, y,
                                   large[0], large[1], 0.5 * self.d_large_px)
        return x, y, small[2]

    def _on_contacts(
        self, img: NDArray[np.float32], large: tuple[NDArray, NDArray, NDArray],
        small: tuple[NDArray, NDArray, NDArray], smooth: NDArray[np.float64] | None = None,
    ) -> tuple[tuple[NDArray, NDArray, NDArray], tuple[NDArray, NDArray, NDArray]]:
        """``large``, ``small`` ``(x, y, score)`` (px) fitted jointly to their own rims and to
        their contacts (:mod:`~shearseg.imaging.detect.contact_fit`): touching front discs are
        ``r_i + r_j`` apart whatever their fringes. Small discs whose face is point symmetric
        (:func:`.symmetry.symmetry_cost` at most its ``MAX_COST``) are held; bright discs whose
        faces have a floor only, otherwise as given."""
        read = self._small_rim_read(img, large, small, smooth)
        if read is None:
            return large, small
        smooth, lev, _ = read
        r_s, r_l, n = 0.5 * self.d_small_px, 0.5 * self.d_large_px, small[0].size
        info = np.concatenate([rim_information(smooth, small[1], small[0], r_s, lev),
                               rim_information(smooth, large[1], large[0], r_l, lev)])
        held = np.concatenate([symmetry_cost(smooth, small[1], small[0], r_s) <= _SYMMETRIC_COST,
                               np.zeros(large[0].size, bool)])
        x, y, _ = contact_centres(np.concatenate([small[0], large[0]]),
                                  np.concatenate([small[1], large[1]]),
                                  np.concatenate([np.full(n, r_s), np.full(large[0].size, r_l)]),
                                  info, held)
        return (x[n:], y[n:], large[2]), (x[:n], y[:n], small[2])

    def _align_outline(self, img: NDArray[np.float32], beads: tuple[NDArray, NDArray, NDArray],
                       f: _SizeFilter) -> tuple[NDArray, NDArray, NDArray]:
        """``beads`` ``(x, y, score)`` of size ``f`` (px, best first) re-centred on their
        outline, for beads whose faces differ from bead to bead.

        The matched filter's peak and the alignment to the mean bead are pulled by the face:
        the mean of fringes that change from bead to bead is a blob with a pattern of its own
        (a fringed disc correlates with it at 0.2-0.3), while every disc shares its outline.
        The template's rotational mean (:func:`_rotational_mean`) is what is left: the fringes
        of beads at all orientations average out to a round disc, whose gradient is the
        outline's and the round envelope's only, and which is round about the template's
        middle even where the learned mean bead's own centre is a little off (few large beads
        learned). So each bead first climbs, one pixel at a time (at most
        ``_OUTLINE_CLIMB_STEPS``), to the best outline score (:func:`_flat_face_ncc` of that
        round disc with its face flattened), then is aligned to the round disc on its
        steepest pixels. The new centre is kept where the alignment stays within the usual
        reach of the climbed pixel and its outline score (at the nearest pixel) is no worse
        than at the start; two beads that end within the suppression distance are one (the
        better scoring is kept).
        """
        x0, y0, s = beads
        if f.align_round is None or f.flat_round is None or x0.size == 0:
            return beads
        rows, cols = img.shape
        taps = f.flat_round
        # (each pixel's score once: the climb's 3 x 3 neighbourhoods overlap from step to
        # step and bead to bead; a pixel's score does not depend on the others asked with it)
        known_px = np.zeros(0, np.int64)
        known_score = np.zeros(0)

        def score(py: NDArray[np.int64], px: NDArray[np.int64]) -> NDArray[np.float64]:
            nonlocal known_px, known_score
            key = py * cols + px
            want = np.unique(key)
            new = want
            if known_px.size:
                at = np.minimum(np.searchsorted(known_px, want), known_px.size - 1)
                new = want[known_px[at] != want]
            if new.size:
                got = _flat_face_ncc(img, new // cols, new % cols, *taps)
                known_px = np.concatenate((known_px, new))
                known_score = np.concatenate((known_score, got))
                order = np.argsort(known_px, kind="stable")
                known_px, known_score = known_px[order], known_score[order]
            return known_score[np.searchsorted(known_px, key)]

        iy0, ix0 = _nearest_pixel(y0, x0, img.shape)
        iy, ix = iy0.copy(), ix0.copy()
        start = score(iy, ix)
        best = start.copy()
        oy, ox = (o.ravel() for o in np.mgrid[-1:2, -1:2])
        climbing = np.arange(iy.size)
        for _ in range(_OUTLINE_CLIMB_STEPS):
            if climbing.size == 0:
                break
            cy = np.clip(iy[climbing, None] + oy, 0, rows - 1)
            cx = np.clip(ix[climbing, None] + ox, 0, cols - 1)
            sc = score(cy.ravel(), cx.ravel()).reshape(cy.shape)
            k = np.argmax(sc, axis=1)
            j = np.arange(k.size)
            up = sc[j, k] > best[climbing]
            climbing = climbing[up]
            iy[climbing], ix[climbing] = cy[j[up], k[up]], cx[j[up], k[up]]
            best[climbing] = sc[j[up], k[up]]
        moved = (iy != iy0) | (ix != ix0)
        y = np.where(moved, iy, y0)
        x = np.where(moved, ix, x0)
        ya, xa, ok = align_centres(img, y, x, f.align_round, **_ALIGN_KW)
        ok &= np.hypot(ya - y, xa - x) <= max(1.5, _ALIGN_REACH * f.d_px)
        y, x = np.where(ok, ya, y), np.where(ok, xa, x)
        worse = score(*_nearest_pixel(y, x, img.shape)) < start
        y, x = np.where(worse, y0, y), np.where(worse, x0, x)
        keep = greedy_nms(y, x, s, self.nms_factor * f.d_px)
        return x[keep], y[keep], s[keep]
