"""The stack of one size's patches: the mean bead and what its spread shows.

Patches of the confident beads of a size, centred on each bead with its neighbours masked
(:func:`_patches`), give the mean bead image (:func:`_median_template`, a per-pixel median
that skips what is masked). Their spread about it shows where the bead ends: outside a bead's
silhouette the patches differ from one another (the surround changes from bead to bead), inside
they agree (:func:`_spread_map`, :func:`_silhouette`). For lit beads the spread follows the
lamp, so the count of patches that disagree with the mean bead (:func:`_disagreement_map`) and
each bead's own step to its surround (:func:`~shearseg.imaging.detect.outline.step_centre`)
place the outline instead (:func:`_lit_silhouette`). For
:func:`~shearseg.imaging.detect.learn.learn_appearance`; docs/detection.md gives the
measurements.

Units: pixels.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from ._kernels import bead_patches
from .outline import silhouette_centre, step_centre
from .templates import SIZES, support_radius_px

#: The silhouette is sought only where the patches' spread outside the bead is at least this
#: fraction of the mean bead's grey-level range (render3d packings: 3-5 %; the project's own
#: renderer without noise: 0.1 %, where a silhouette "found" was 23 px for 30 px beads).
_SILHOUETTE_MIN_SPREAD = 0.01
#: A lit bead's patch disagrees with the mean bead at a pixel where its residual, in units of
#: its gain, exceeds this many times the median such residual on the face
#: (:func:`_disagreement_map`; Gaussian noise alone: in about 30 % of the pixels).
_DISAGREE = 1.5
#: Added to the fraction that disagrees, so that a face where none does has a level.
_DISAGREE_FLOOR = 1e-3
#: A lit bead's patch counts on a ray of :func:`~.outline.step_centre` where its surround
#: differs from the mean bead by this many robust deviations of the face's residuals.
#: Measured on the last learning pass's patches (RMS of the large template's centre against
#: the truth over 5 sets of 3 frames, glass with clutter / glass / lamp 60 deg): 0 -> 0.14 /
#: 0.06 / 0.07 px, 0.5 -> 0.14 / 0.06 / 0.08, 1 -> 0.14 / 0.06 / 0.09, 2.5 -> 0.26 / 0.09 /
#: 0.17 px (with A over 1.1-1.2 r); the count of disagreeing patches gave 0.33 / 0.15 / 0.10.
#: Patches of high contrast are the fewer, and those with another edge nearest.
_STEP_CONTRAST = 1.0
#: The most the centre from the beads' own steps may lie from the count's, px (further, the
#: steps were not seen: too few patches).
_STEP_AGREE_PX = 1.0
#: Where :func:`~.outline.step_centre` reads each patch's surround, fractions of the radius
#: (1.5-4.5 px beyond a large bead's outline). On the patches measured for
#: ``_STEP_CONTRAST``: 1.03-1.12 r 0.15 / 0.07 / 0.08 px, 1.05-1.15 r 0.14 / 0.06 / 0.09,
#: 1.05-1.2 r 0.12 / 0.07 / 0.09, 1.1-1.2 r 0.19 / 0.08 / 0.13, 1.1-1.3 r 0.24 / 0.12 / 0.15.
_STEP_WINDOW = (1.05, 1.15)
#: The rays' least ratio of the fraction outside to that inside for the silhouette to be seen
#: in it (noise alone: 1; the gaps of a packing: 2-3).
_DISAGREE_CONTRAST = 1.5
#: Most neighbours masked in each patch.
_MAX_NEIGHBOURS = 12

__all__: list[str] = []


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
    return _nanmedian0(np.concatenate(patches))


def _nanmedian0(stack: NDArray[np.float32]) -> NDArray[np.float32]:
    """Median over the first axis, NaN left out (NaN where all are)."""
    stack = np.sort(stack, axis=0)  # NaN sort last
    n = np.isfinite(stack).sum(axis=0)
    lo = np.take_along_axis(stack, np.maximum((n - 1) // 2, 0)[None], axis=0)[0]
    hi = np.take_along_axis(stack, np.maximum(n // 2, 0)[None], axis=0)[0]
    return np.where(n > 0, 0.5 * (lo + hi), np.nan).astype(np.float32)


def _spread_map(stack: NDArray[np.float32], median: NDArray[np.float32],
                r_px: float) -> NDArray[np.float32]:
    """Per-pixel median absolute residual of the patches ``stack`` about ``median``, each
    patch first fitted to it on the face (within ``0.8 r_px``) by a gain, an offset and a
    plane: beads nearer the window or the lamp are brighter, vignetting tilts a patch, and only
    what differs in form counts."""
    return _nanmedian0(_face_residuals(stack, median, r_px)[0])


def _face_residuals(stack: NDArray[np.float32], median: NDArray[np.float32], r_px: float
                    ) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
    """Absolute residuals of the patches ``stack`` about ``median`` (NaN where unknown, and
    for a patch with fewer than 10 face pixels), each patch fitted to it on the face by a gain,
    an offset and a plane (:func:`_spread_map`), and each patch's gain (NaN where not fitted)."""
    res, gain = _face_fit(stack, median, r_px)
    return np.abs(res), gain


def _face_fit(stack: NDArray[np.float32], median: NDArray[np.float32], r_px: float
              ) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
    """Signed residuals of the patches ``stack`` about ``median``, each fitted to it on the
    face (:func:`_face_residuals`, whose absolute values they are), and each patch's gain."""
    h = median.shape[0] // 2
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    face = (np.hypot(yy, xx) < 0.8 * r_px) & np.isfinite(median)
    res = np.full(stack.shape, np.nan, np.float32)
    gain = np.full(stack.shape[0], np.nan)
    basis = np.stack([median, np.ones_like(median), yy / h, xx / h]).astype(float)
    for k, p in enumerate(stack):
        m = face & np.isfinite(p)
        if m.sum() < 10:
            continue
        coef, *_ = np.linalg.lstsq(basis[:, m].T, p[m].astype(float), rcond=None)
        res[k] = p - np.tensordot(coef, basis, axes=1)
        gain[k] = coef[0]
    return res, gain


def _disagreement_map(stack: NDArray[np.float32], median: NDArray[np.float32],
                      r_px: float) -> NDArray[np.float64]:
    """Per-pixel fraction of the patches ``stack`` that disagree with ``median``: whose
    residual (:func:`_face_residuals`), in units of that patch's own gain, exceeds
    ``_DISAGREE`` times the median such residual on the face (within ``0.7 r_px``); NaN where
    fewer than 3 patches are known.

    A count, not a size: just outside a lit bead's unlit side the gap shows, more often than
    elsewhere, a neighbour's lit face, whose large residuals raise the patches' spread there
    (and the level half-way up its step) without moving where the bead's own pixels end. Each
    residual is in units of its bead's brightness (vignetting, the distance to the lamp), so
    that the beads in the bright middle of the frame do not decide alone.
    """
    res, gain = _face_residuals(stack, median, r_px)
    keep = np.isfinite(gain) & (gain > 0)
    rel = res[keep] / gain[keep, None, None]
    h = median.shape[0] // 2
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    face = rel[:, np.hypot(yy, xx) < 0.7 * r_px]
    if not np.isfinite(face).any():
        return np.full(median.shape, np.nan)
    limit = _DISAGREE * float(np.nanmedian(face))
    n = np.isfinite(rel).sum(axis=0)
    with np.errstate(invalid="ignore"):
        frac = (rel > limit).sum(axis=0) / np.maximum(n, 1)
    return np.where(n >= 3, frac, np.nan)


def _surrounded(y: NDArray[np.float64], x: NDArray[np.float64], ny: NDArray[np.float64],
                nx: NDArray[np.float64], reach_px: float, edge_px: float,
                shape: tuple[int, int]) -> NDArray[np.bool_]:
    """Whether each bead ``(y, x)`` is inside the packing: it has a neighbour (``ny, nx``)
    within ``reach_px`` in each quarter of the plane (right, down, left, up), or the frame's
    edge within ``edge_px`` there. A bead next to the plate or a wall is not, and its surround
    on that side is not the packing's: uniform, not one that differs from bead to bead."""
    out = np.zeros(y.size, bool)
    if y.size == 0 or ny.size < 2:
        return out
    rows, cols = shape
    tree = cKDTree(np.c_[ny, nx])
    for k, idx in enumerate(tree.query_ball_point(np.c_[y, x], reach_px)):
        dy, dx = ny[idx] - y[k], nx[idx] - x[k]
        far = np.hypot(dy, dx) > 1.0
        q = set(np.floor((np.degrees(np.arctan2(dy[far], dx[far])) + 45.0) % 360.0
                         / 90.0).astype(int).tolist())
        edges = (x[k] + edge_px > cols - 1, y[k] + edge_px > rows - 1, x[k] < edge_px,
                 y[k] < edge_px)
        out[k] = all(i in q or e for i, e in enumerate(edges))
    return out


def _spread_patches(frames: list[tuple[Any, ...]], s: str, d: dict[str, float],
                    h_cut: int, mask_px: float | None = None) -> NDArray[np.float32]:
    """Patches (half-size ``h_cut``) of every bead of size ``s`` inside the packing in each
    ``(img, beads)`` of ``frames``, every other bead masked (a stack, maybe empty) to its
    template's support, or to ``mask_px`` beyond its outline."""
    out = []
    for img, ev in frames:
        evy = np.concatenate([ev[k][0] for k in SIZES])
        evx = np.concatenate([ev[k][1] for k in SIZES])
        # a neighbour's light reaches past its outline by the blur: masked to the edge of its
        # template's support (lit glass at 60 deg: small beads 0.3 -> 0.1 px off)
        evr = np.concatenate([np.full(ev[k][0].size, support_radius_px(d[k]) if mask_px is None
                                      else 0.5 * d[k] + mask_px) for k in SIZES])
        # beads next to the plate or a wall are left out (glass with a plate along the bottom:
        # large beads 0.57 -> 0.23 px off)
        inner = _surrounded(ev[s][0], ev[s][1], evy, evx, 0.5 * d[s] + d["L"],
                            0.5 * (d[s] + d["S"]), img.shape)
        if inner.any():
            out.append(_patches(img, ev[s][0][inner], ev[s][1][inner], 0.5 * d[s], h_cut,
                                evy, evx, evr))
    m = 2 * h_cut + 1
    return np.concatenate(out) if out else np.zeros((0, m, m), np.float32)


def _silhouette(stack: NDArray[np.float32], r_px: float
                ) -> tuple[float, float, float] | None:
    """The silhouette's centre in the spread of the patches ``stack``
    (:func:`~.outline.silhouette_centre`), where the spread outside is at least
    ``_SILHOUETTE_MIN_SPREAD`` of the mean bead's grey-level range."""
    med = _nanmedian0(stack)
    lo, hi = np.nanpercentile(med, [1.0, 99.0]) if np.isfinite(med).any() else (0.0, 0.0)
    return silhouette_centre(_spread_map(stack, med, r_px), r_px,
                             min_spread=_SILHOUETTE_MIN_SPREAD * float(hi - lo))


def _lit_silhouette(stack: NDArray[np.float32], r_px: float
                    ) -> tuple[float, float, float] | None:
    """The silhouette's centre of lit beads: in the fraction of the patches ``stack`` that
    disagree with their median (:func:`_disagreement_map`), by
    :func:`~.outline.silhouette_centre` (each ray's half-step, a circle); None where it is not
    seen (then :func:`_silhouette`'s stands)."""
    med = _nanmedian0(stack)
    # inside, the patches disagree by noise alone (about 30 % of them), outside by the gaps
    frac = _disagreement_map(stack, med, r_px) + _DISAGREE_FLOOR
    seen = silhouette_centre(frac, r_px, min_contrast=_DISAGREE_CONTRAST)
    if seen is None:
        return None
    # ... and where it is seen, the centre is where each bead's own step to its surround is
    # half-way (outline.step_centre): a count crosses its level nearer the bead on one side
    # than the other, by how much the surround differs there (lit glass with clutter, large
    # beads 0.2-0.4 px along the lamp's direction, on patches centred on the truth)
    res, gain = _face_fit(stack, med, r_px)
    keep = np.isfinite(gain) & (gain > 0)
    # each patch's surround is read beyond the outline: not where the silhouette seen lies
    # beyond the start of that window (a diameter given 20 % small: the window inside the
    # beads, and a circle 1.9 px inside the count's)
    if (keep.sum() < 5 or med.shape[0] // 2 < 1.3 * r_px + 1
            or seen[2] >= _STEP_WINDOW[0] * r_px):
        return seen
    step = step_centre(res[keep] / gain[keep, None, None], r_px, _STEP_CONTRAST,
                       window=_STEP_WINDOW, start=seen[:2])
    # the count's bias measured 0.2-0.4 px; a step further off was not seen (few patches: 17
    # large beads of a 240 x 640 px frame moved 4-5 px from the count's centre, started at
    # the middle pixel, 6 px off)
    if step is None or math.hypot(step[0] - seen[0], step[1] - seen[1]) > _STEP_AGREE_PX:
        return seen
    return step


def _shifted(t: NDArray[np.floating], dy: float, dx: float) -> NDArray[np.float32]:
    """``t`` resampled so that its point ``(h + dy, h + dx)`` is the middle pixel."""
    t = np.asarray(t, float)
    h = t.shape[0] // 2
    fill = float(np.nanmedian(t))
    src = np.where(np.isfinite(t), t, fill)
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1].astype(float)
    out = ndimage.map_coordinates(src, [h + yy + dy, h + xx + dx], order=1, mode="nearest")
    nan = ndimage.map_coordinates((~np.isfinite(t)).astype(float),
                                  [h + yy + dy, h + xx + dx], order=1, cval=1.0) > 0.5
    return np.where(nan, np.nan, out).astype(np.float32)


def _scaled(t: NDArray[np.float32], factor: float, h: int) -> NDArray[np.float32]:
    """Template ``t`` magnified by ``factor`` about its centre onto a (2h+1)^2 grid."""
    c = t.shape[0] // 2
    off = np.arange(-h, h + 1, dtype=float) / factor + c
    fill = float(np.nanmedian(t))
    src = np.where(np.isfinite(t), t, fill)
    yy, xx = np.meshgrid(off, off, indexing="ij")
    return ndimage.map_coordinates(src, [yy, xx], order=1, mode="nearest").astype(np.float32)
