"""Screening of the detections, between the sizes and against the faces (the paper's "screen
for mis-detections and double-detections").

A part of :class:`~shearseg.imaging.detect.detector.Detector` kept here so that each file has
one job: the rules between the sizes (:meth:`Screening._compete`, :meth:`Screening._on_large_face`,
:meth:`Screening._under_small`), the face screening (:meth:`Screening._faces_vary`,
:meth:`Screening._screen_faces`, :meth:`Screening._gaps_lit_through`) and the small detections
ringed by others (:func:`_not_ringed`). docs/detection.md, "Method", gives each rule with its
measurements.

Units: pixels; the centre of the top-left pixel is ``(0, 0)``, ``y`` along rows.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from ._common import _ALIGN_REACH, _PAIR_OVERLAP, _nearest_pixel
from ._kernels import neighbours_within, patch_ncc
from ._rules_kernels import compete_tests, deep_pairs, face_inner, median, median_mad
from .faces import _bright_sectors, _face_radius
from .outline import outline_all_round

if TYPE_CHECKING:
    from .detector import _SizeFilter
    from .templates import Appearance

__all__: list[str] = []  # a part of Detector; nothing public of its own

#: A small detection this close (in small radii) to a large one is a rival for the same bead.
_SAME_PLACE = 1.0
#: ... and beats it when its score is higher by more than this.
_SAME_PLACE_MARGIN = 0.1
#: ... and, where both sizes are scored on their outline (faces differing from bead to bead),
#: a small detection off a large one's centre beats it when its score is higher by this.
_CLUSTER_MARGIN = 2 * _SAME_PLACE_MARGIN
#: Better-scoring small detections inside a large one that make it a pair of small beads.
_PAIR_MIN = 2
#: Largest overlap of a small bead's outline with a large bead's, in small diameters.
_MAX_OVERLAP = 0.25
#: A small detection whose centre lies inside a large one's outline and whose disc crosses it
#: is a bead in front of it where it scores better by more than this
#: (:meth:`Detector._under_small`).
_OVER_LARGE = 0.0
#: Where beads are bright faces in dark rims with light round them, a small detection brighter
#: than its template by this fraction of its centre's contrast in one sector of its face is the
#: gap between beads (:meth:`Detector._gaps_lit_through`).
_GAP_SECTOR = 0.3
#: A small detection whose outline overlaps this many other detections' by more than
#: ``_MAX_OVERLAP`` of its diameter lies in the space they ring: the gap between them, or a
#: bead behind seen through it (issue 11: the gap between three beads is never a bead).
_RINGED = 3
#: Most detections within reach of a small one that :func:`_not_ringed` looks at before it
#: falls back to all pairs (a front layer's beads round a small one: 10 at most).
_RING_NEIGHBOURS = 16
#: Where the faces of a size's detections in a frame correlate with its template's face at a
#: median of at least this (every look but textured faces: 0.94-1.00), the face is the bead's
#: signature: a detection whose face correlates less than ``_FACE_MADS`` robust deviations
#: below that median, or below ``_FACE_MIN``, is no bead (the gap between beads, ringed by
#: their rims, and overlapping shadows match a template by their surround, not by its face).
_FACE_SIGNATURE = 0.8
_FACE_MADS = 6.0
_FACE_MIN = 0.85
#: Fewest detections of a size in a frame for its faces' statistics.
_FACE_MIN_BEADS = 10
#: Most candidates whose faces decide whether a size's faces differ from bead to bead.
_FACE_SAMPLE = 64
#: Large detections within reach of a small one that :meth:`Detector._on_large_face` looks at
#: (more than fit there: large beads overlap by at most a front layer's limit).
_ON_FACE_NEIGHBOURS = 16
#: Nearest small detections of a large one that :meth:`Detector._compete`'s rules look at.
_COMPETE_NEIGHBOURS = 8

class Screening:
    """The screening rules of :class:`~shearseg.imaging.detect.detector.Detector` (a mixin:
    it reads the detector's diameters, filters, shape, appearance and settings)."""

    d_small_px: float
    d_large_px: float
    inside_factor: float
    learning: bool
    shape: tuple[int, int]
    appearance: Appearance | None
    _filters: dict[str, _SizeFilter]
    _lit_round: bool

    def _on_large_face(self, y: NDArray[np.float64], x: NDArray[np.float64],
                       score: NDArray[np.float64], large: tuple[NDArray, NDArray, NDArray],
                       f: _SizeFilter) -> NDArray[np.bool_]:
        """Which small detections, at ``(y, x)`` px (their peaks, before the alignment) with
        ``score``, :meth:`_compete` drops as inside a large bead of ``large`` ``(x, y, score)``
        (past the face screening), wherever their alignment takes them; they are the large
        bead's face (its highlight or texture) and need no alignment (a small template on a
        large face walks the longest: all 8 steps on bench_detect's frames, where they are a
        fifth of the small detections).

        The alignment moves a centre at most ``shift = max(1.5, _ALIGN_REACH d_S)`` px from
        its peak (or keeps the peak), so a small one closer than ``_small_in_large_px -
        shift`` to a large one lies inside it after the alignment too. That large one stays
        (every rule of :meth:`_compete` that drops a large detection needs a small one within
        ``_small_in_large_px`` that scores better) where no small detection within
        ``_small_in_large_px + shift`` of it scores better, and the small one changes no
        other large one's fate where it scores no better than any large one within that
        reach, none of those has more than ``_COMPETE_NEIGHBOURS`` small detections within it
        (the rules' lists of nearest small ones are whole), and no large one cut by the
        frame's border lies where the small one could be the other small detection beside a
        rival of it (``_small_in_large_px + d_S + 3 shift``). What the small ones left out
        still change: the median and spread of the small faces' correlations
        (:meth:`_screen_faces`), without them."""
        lim = self._small_in_large_px()
        shift = max(1.5, _ALIGN_REACH * f.d_px)
        r_s = 0.5 * self.d_small_px
        lx, ly, ls = large
        k = min(_ON_FACE_NEIGHBOURS, lx.size)
        dist, idx = neighbours_within(x, y, lx, ly, k, lim + shift)
        crowd = neighbours_within(lx, ly, x, y, min(_COMPETE_NEIGHBOURS + 1, x.size),
                                  lim + shift)[0]
        whole = (~np.isfinite(crowd[:, -1]) if x.size > _COMPETE_NEIGHBOURS
                 else np.ones(lx.size, bool))
        # (compiled: face_inner_py is the numpy form)
        out = face_inner(dist, idx, score, ls, whole, lim - shift)
        h_px, w_px = self.shape
        cut = ((lx < r_s - 0.5) | (lx > w_px - 0.5 - r_s)
               | (ly < r_s - 0.5) | (ly > h_px - 0.5 - r_s))
        if cut.any() and out.any():
            ci = np.flatnonzero(cut)
            d_cut = neighbours_within(x, y, lx[ci], ly[ci], 1, lim + 2 * r_s + 3 * shift)[0]
            out &= ~np.isfinite(d_cut[:, 0])
        return out

    def _small_in_large_px(self) -> float:
        """Closest a small bead's centre comes to a large one's (px) without being part of it
        (its highlight, its texture): ``inside_factor`` of the large radius, and never closer
        than beads of a front layer that overlap by ``_MAX_OVERLAP`` of the small diameter."""
        r_l, r_s = 0.5 * self.d_large_px, 0.5 * self.d_small_px
        return max(self.inside_factor * r_l, r_l + r_s - 2 * _MAX_OVERLAP * r_s)

    def _compete(
        self, large: tuple[NDArray, NDArray, NDArray], small: tuple[NDArray, NDArray, NDArray],
        img: NDArray[np.float32] | None = None, outline: bool = False,
    ) -> tuple[tuple[NDArray, NDArray, NDArray], tuple[NDArray, NDArray, NDArray]]:
        """Screening between the sizes: a large detection is two small beads when at least two
        small detections that score better lie within ``0.8 d_L / 2`` of it (with
        ``learning`` off, two of them at least ``0.85 d_S`` apart), and (when no large
        bead was seen while learning) one small bead when one that scores better lies within
        ``0.3 d_S / 2`` of its centre; but never when its outline runs all round it (the two
        lobes of a fringed disc are no pair of beads: a pair's outline is no circle of the
        large radius); then a small detection inside an accepted large bead (its highlight,
        its texture) is dropped, unless the large one's centre lies within ``d_S / 2`` of the
        frame's border and the small one, outside it (beyond ``inside_factor`` of its
        radius), scores better, lies whole in the frame and overlaps
        no other small detection by more than ``_MAX_OVERLAP`` of ``d_S``: then the large
        detection goes. With ``outline`` (both sizes scored on their outline in this
        frame, :meth:`_faces_vary`), the rule of one small bead at the same place gives way to
        its converse: a large detection with a small one off its centre (beyond ``d_S / 4``)
        that scores better by ``_CLUSTER_MARGIN`` is a cluster of small beads, even with an
        outline all round."""
        lx, ly, ls = large
        sx, sy, ss = small
        if lx.size == 0 or sx.size == 0:
            return large, small
        r_l = 0.5 * self.d_large_px
        r_s = 0.5 * self.d_small_px
        k = min(_COMPETE_NEIGHBOURS, sx.size)
        # (compiled: cKDTree's query with this bound, without building a tree)
        dist, idx = neighbours_within(lx, ly, sx, sy, k, 0.8 * r_l)
        # (compiled: compete_tests_py is the numpy form of the three tests below)
        n_better, same_place, cluster = compete_tests(
            dist, idx, ss, ls, _SAME_PLACE_MARGIN, _SAME_PLACE * r_s, _CLUSTER_MARGIN, 0.5 * r_s)
        keep_l = n_better < _PAIR_MIN
        if not self.learning:
            # ... of two beads: two small detections closer than (1 - _PAIR_OVERLAP) d_S are no
            # two beads of a front layer (their outlines would overlap by more than the issue's
            # 15 % of d) but the texture of one (the two lobes of a fringed disc: 14-24 px
            # apart for d_S = 30 px)
            for i in np.flatnonzero(~keep_l):
                near_i = np.isfinite(dist[i])
                j = idx[i][near_i & (ss[np.where(near_i, idx[i], 0)] > ls[i])]
                keep_l[i] = not (pdist(np.c_[sx[j], sy[j]]) >= (1 - _PAIR_OVERLAP) * 2 * r_s).any()
        # a large detection must not lose clearly (by _SAME_PLACE_MARGIN) to a small one at
        # about the same place (within the small bead's radius): one small bead with its
        # surround, seen as a large one (rendered glass: the small one scores 0.25-0.45 more).
        # A large sphere's centre can look like a small bead too (a backlit glass lens: the
        # two scores within -0.14...+0.06), so a close call keeps the large one
        if not outline:
            keep_l &= ~same_place
            cluster = np.zeros(lx.size, bool)
        else:
            # where both sizes' faces differ from bead to bead, both are scored on their
            # outline, which a small bead's surround does not imitate: a small detection at a
            # large one's centre is its fringes (concentric ones: a bright disc ringed by a
            # dark fringe, within 4 px of the centre for d_S = 30 px), and no same-place rule
            # applies. But one off its centre (beyond half the small radius) that scores better
            # by _CLUSTER_MARGIN is a front bead, which a large bead cannot overlap this far:
            # the large detection is a cluster of small beads (photoelastic: 0.26-0.37 better;
            # a fringed disc's own lobes at most 0.16), whatever its outer boundary looks like
            # (a cluster ringed by dark gaps has an outline all round too)
            keep_l &= ~cluster  # (s > ls + _CLUSTER_MARGIN at dist >= 0.5 r_s)
        if img is not None and not keep_l.all():
            # ... unless its outline runs all round it: then it is one large bead, and what
            # scores as small beads inside it is its texture (the lobes of a fringed disc)
            lost = np.flatnonzero(~keep_l & ~cluster)
            pol = self._filters["L"].polarity
            keep_l[lost] = outline_all_round(img, ly[lost], lx[lost], r_l, pol)
        lx, ly, ls = lx[keep_l], ly[keep_l], ls[keep_l]
        if lx.size:
            # the nearest large bead where it is about as close as the limit below, else inf
            # (the same test as on the exact nearest distance)
            lim = self._small_in_large_px()
            if img is not None and not self.learning:
                # ... but a large detection whose centre lies within r_s of the frame's border
                # (a fifth or more of its disc outside: d_L = 2.2 d_S) is measured on a cut
                # disc, and it loses to a better-scoring small one that the frame shows whole
                # and that overlaps no other small detection by more than _MAX_OVERLAP of d_S,
                # as a front bead (a gap ringed by small beads does: backlit glass with 6
                # frames: 4 front beads lost to false large detections 3-6 px from the border)
                h_px, w_px = img.shape
                cut = ((lx < r_s - 0.5) | (lx > w_px - 0.5 - r_s)
                       | (ly < r_s - 0.5) | (ly > h_px - 0.5 - r_s))
                if cut.any():
                    whole = ((sx >= r_s - 0.5) & (sx <= w_px - 0.5 - r_s)
                             & (sy >= r_s - 0.5) & (sy <= h_px - 0.5 - r_s))
                    # the nearest other small detection (the first neighbour is itself)
                    d_own = neighbours_within(sx, sy, sx, sy, 2, 2 * r_s)[0][:, 1]
                    whole &= d_own >= 2 * r_s - 2 * _MAX_OVERLAP * r_s
                    ci = np.flatnonzero(cut)
                    dc, jc = neighbours_within(lx[ci], ly[ci], sx, sy, k, lim)
                    rival = np.isfinite(dc)
                    jc = np.where(rival, jc, 0)
                    # (one inside the cut disc is still its highlight or texture: the lobes of
                    # a fringed disc)
                    rival &= (whole[jc] & (ss[jc] > ls[ci, None])
                              & (dc >= self.inside_factor * r_l))
                    keep_cut = np.ones(lx.size, bool)
                    keep_cut[ci[rival.any(axis=1)]] = False
                    lx, ly, ls = lx[keep_cut], ly[keep_cut], ls[keep_cut]
        if img is not None and not self.learning and not outline:
            lx, ly, ls = self._under_small((lx, ly, ls), small)
        if lx.size:
            d = neighbours_within(sx, sy, lx, ly, 1, lim * (1.0 + 1e-9))[0][:, 0]
            # a small bead does not overlap a large one by more than _MAX_OVERLAP of its
            # diameter (in the front layer they at most touch): closer, it is the large bead's
            # surround (a bright gap ringed by dark rims looks like a backlit lens) or a bead
            # behind it
            keep_s = d >= lim
            sx, sy, ss = sx[keep_s], sy[keep_s], ss[keep_s]
        return (lx, ly, ls), (sx, sy, ss)

    def _under_small(self, large: tuple[NDArray, NDArray, NDArray],
                     small: tuple[NDArray, NDArray, NDArray]) -> tuple[NDArray, NDArray, NDArray]:
        """The large detections ``(x, y, score)`` less those that a small detection lies on
        (``_OVER_LARGE``): a small one whose centre lies inside the large one's outline while
        a fifth or more of its disc lies outside it (``r_L - r_S / 2`` to ``r_L`` from the
        large centre), and which scores better. In a front layer a small bead's centre lies at
        least ``2 sqrt(r_S r_L)`` (0.94 (r_S + r_L)) from a large one's, and a bead behind a
        large one cannot show its centre through it; nor is such a small one the large one's
        highlight or texture, which stays inside its disc (a lamp at 60 degrees puts a
        sphere's highlight at ``r_L / 2``). So the small bead is in front and
        the large detection is a bead behind it, seen through the gaps (backlit glass, a
        render3d packing never tuned on: 8 front beads lost to 4 such large detections,
        which score 0.63-0.71 against the small beads' 0.70-0.88)."""
        lx, ly, ls = large
        sx, sy, ss = small
        if lx.size == 0 or sx.size == 0:
            return large
        r_l, r_s = 0.5 * self.d_large_px, 0.5 * self.d_small_px
        dist, idx = neighbours_within(lx, ly, sx, sy, min(_COMPETE_NEIGHBOURS, sx.size), r_l)
        over = np.isfinite(dist) & (dist >= r_l - 0.5 * r_s)
        over &= ss[np.where(over, idx, 0)] > ls[:, None] + _OVER_LARGE
        keep = ~over.any(axis=1)
        return lx[keep], ly[keep], ls[keep]

    @staticmethod
    def _faces_vary(img: NDArray[np.float32], iy: NDArray[np.int64], ix: NDArray[np.int64],
                    f: _SizeFilter) -> bool:
        """Whether the faces of a learned size's accepted candidates ``(iy, ix)`` (px) differ
        from bead to bead in this frame: at least ``_FACE_MIN_BEADS`` of them, whose faces
        correlate with the template's at a median below ``_FACE_SIGNATURE`` (fringed discs:
        0.2-0.3; a face with no pattern at all, whose correlation is the noise's, too; every
        other look: 0.94-1.00)."""
        if not f.learned or f.face is None or f.flat is None or iy.size < _FACE_MIN_BEADS:
            return False
        # a median of _FACE_SAMPLE of them, evenly spread, decides as well (every look's
        # median is 0.15 or more from the threshold) at a fraction of the cost
        step = -(-iy.size // _FACE_SAMPLE)
        c = patch_ncc(img, iy[::step], ix[::step], *f.face)
        return median(c) < _FACE_SIGNATURE

    def _screen_faces(self, img: NDArray[np.float32],
                      found: dict[str, tuple[NDArray, NDArray, NDArray]]
                      ) -> dict[str, tuple[NDArray, NDArray, NDArray]]:
        """Screening by the face (``_FACE_SIGNATURE``): the detections of each size whose face
        matches its template's face as the others' do. A size never seen while learning (its
        template the other's, rescaled) is held to the other size's threshold."""
        corr: dict[str, NDArray[np.float64]] = {}
        limit: dict[str, float] = {}
        for s, (x, y, _sc) in found.items():
            f = self._filters[s]
            if f.face is None or x.size == 0:
                continue
            iy, ix = _nearest_pixel(y, x, img.shape)
            corr[s] = c = patch_ncc(img, iy, ix, *f.face)
            if f.learned and c.size >= _FACE_MIN_BEADS:
                med, mad = median_mad(c)
                if med >= _FACE_SIGNATURE:
                    limit[s] = min(_FACE_MIN, med - _FACE_MADS * (1.4826 * mad))
        out = dict(found)
        for s, c in corr.items():
            other = "S" if s == "L" else "L"
            lim = limit.get(s, limit.get(other) if self._filters[s].scaled else None)
            if lim is not None:
                keep = c >= lim
                if s == "S" and self._lit_round:
                    keep &= ~self._gaps_lit_through(img, found[s])
                out[s] = tuple(a[keep] for a in found[s])  # type: ignore[assignment]
        return out

    def _gaps_lit_through(self, img: NDArray[np.float32],
                          small: tuple[NDArray, NDArray, NDArray]) -> NDArray[np.bool_]:
        """Which small detections ``(x, y, score)`` are the gap between beads, where beads are
        bright faces in dark rims with light round them (:func:`~.faces._lit_round_rim`:
        backlit glass): brighter than the template by ``_GAP_SECTOR`` of its centre's
        contrast in one sector of the face (:func:`~.faces._bright_sectors`), where the light
        through the gap runs out between two neighbours. A front bead's face is its own all
        round (render3d backlit glass, 3 packings: median 0.06, 99th percentile 0.12, at most
        0.23); gaps 0.19-0.70, and beads behind seen through a gap up to 1.35."""
        f = self._filters["S"]
        iy, ix = _nearest_pixel(small[1], small[0], img.shape)
        r = 0.5 * self.d_small_px
        blur = ((self.appearance.edge_sigma_px or {}).get("S", 0.0)
                if self.appearance is not None else 0.0)
        bright = _bright_sectors(img, iy, ix, (f.disc_dy, f.disc_dx, f.disc_val),
                                 _face_radius(r, blur), r)
        return bright >= _GAP_SECTOR


def _not_ringed(small: tuple[NDArray, NDArray, NDArray], large: tuple[NDArray, NDArray, NDArray],
                r_small_px: float, r_large_px: float) -> tuple[NDArray, NDArray, NDArray]:
    """The small detections ``(x, y, score)`` less those that ring-shaped company gives away
    (``_RINGED``): in a front layer beads at most touch (their outlines overlap by up to 15 %
    of d), so a small detection whose outline overlaps ``_RINGED`` others' by more than
    ``_MAX_OVERLAP`` of its diameter is the gap they ring (backlit glass: a bright gap
    between dark rims looks like a lens), or a bead behind seen through it. The one with most
    such overlaps goes first (the lower score of equals), and the rest are counted again.
    A frame holds a few such detections at most.

    The overlapping pairs that involve a small detection (those between large ones count for
    no small one) come from the compiled :func:`~._kernels.neighbours_within` (0.02 ms a
    frame against 0.3 ms for a cKDTree and its pairs); readable reference
    :func:`_not_ringed_py`, the same result.
    """
    x, y, sc = small
    if x.size == 0:
        return small
    px = np.concatenate([x, large[0]])
    py = np.concatenate([y, large[1]])
    pr = np.full(px.size, r_large_px)
    pr[:x.size] = r_small_px
    lim = 2.0 * _MAX_OVERLAP * r_small_px  # overlap of the outlines, px
    reach = r_small_px + r_large_px - lim
    k = min(_RING_NEIGHBOURS, px.size)
    dist, idx = neighbours_within(x, y, px, py, k, reach)
    if np.isfinite(dist[:, -1]).any():  # (more neighbours than k: all pairs, as the reference)
        return _not_ringed_py(small, large, r_small_px, r_large_px)
    # each pair once, as (i, j) with i < j (a small detection finds itself, at distance 0);
    # compiled (deep_pairs_py is the numpy form)
    i, j = deep_pairs(dist, idx, px, py, pr, lim)
    if i.size == 0:
        return small
    keep = _ringed_kept(i, j, px.size, sc)
    return x[keep], y[keep], sc[keep]


def _not_ringed_py(small: tuple[NDArray, NDArray, NDArray], large: tuple[NDArray, NDArray, NDArray],
                r_small_px: float, r_large_px: float) -> tuple[NDArray, NDArray, NDArray]:
    """Readable reference of :func:`_not_ringed`: the same rule, with the overlapping pairs
    from a cKDTree."""
    x, y, sc = small
    if x.size == 0:
        return small
    px = np.r_[x, large[0]]
    py = np.r_[y, large[1]]
    pr = np.r_[np.full(x.size, r_small_px), np.full(large[0].size, r_large_px)]
    lim = 2.0 * _MAX_OVERLAP * r_small_px  # overlap of the outlines, px
    tree = cKDTree(np.c_[py, px])
    pairs = tree.query_pairs(r_small_px + r_large_px - lim, output_type="ndarray")
    if pairs.size == 0:
        return small
    i, j = pairs[:, 0], pairs[:, 1]
    deep = pr[i] + pr[j] - np.hypot(py[i] - py[j], px[i] - px[j]) > lim
    i, j = i[deep], j[deep]
    keep = _ringed_kept(i, j, px.size, sc)
    return x[keep], y[keep], sc[keep]


def _ringed_kept(i: NDArray[np.int64], j: NDArray[np.int64], n_all: int,
                 score: NDArray[np.floating]) -> NDArray[np.bool_]:
    """Which of the ``score.size`` small detections :func:`_not_ringed` keeps, given the pairs
    ``(i, j)`` of the ``n_all`` detections (the small ones first) whose outlines overlap too
    deep: the one with most such overlaps goes while that is ``_RINGED`` or more (the lower
    score of equals), and the rest are counted again."""
    n_small = score.size
    alive = np.ones(n_all, bool)
    while i.size:
        count = np.bincount(np.r_[i, j], minlength=n_all)[:n_small]
        worst = int(count.max())
        if worst < _RINGED:
            break
        cand = np.flatnonzero(count == worst)
        k = int(cand[np.argmin(score[cand])])
        alive[k] = False
        gone = (i == k) | (j == k)
        i, j = i[~gone], j[~gone]
    return alive[:n_small]
