"""The scores of a bead's face and outline, and the tables they read.

The detector (:mod:`~shearseg.imaging.detect.detector`) scores each candidate by normalised
cross-correlation with its size's template on a set of taps (offsets and values). Here are the
taps and scores that are not the plain correlation (``_kernels.patch_ncc``):

* **the face** (``_face_radius``, ``_face_taps``): the disc within ``_FACE`` of the radius, and
  two outline blurs inside the outline, that no neighbour covers in a front layer;
* **the flattened face** (``_flat_taps``, ``_flat_face_ncc``, with its readable reference
  ``_flat_face_ncc_py``): the correlation with the face of the template and of each patch
  replaced by its own mean grey level, so that the outline, the surround and the face's mean
  brightness are compared and a face's pattern (photoelastic fringes) is not;
* **the rotational mean** (``_rotational_mean``) of a template, round about its middle: what
  the fringes of beads at all orientations average to;
* **the covered-shadow score** (``_covered_score``): the correlation on the taps that no
  accepted large bead covers (backlight: a bead another's shadow covers in part is darker
  there than its template);
* **bright sectors** (``_lit_round_rim``, ``_bright_sectors``): where beads are bright faces
  in dark rims with light round them (backlit glass), the gap between beads looks like one
  on the whole but is brighter than a bead's face in some direction, where the light runs out
  between the neighbours;
* the tabulated Newton step of the ring refinement (``_ring_table``, on a ``_GRID_STEP`` grid).

Units: pixels.
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from ...errors import InputError
from ._kernels import ring_weight_table

__all__: list[str] = []

#: Sub-pixel grid (px) of the tabulated Newton step (see ``_kernels.ring_weight_table``).
_GRID_STEP = 0.1
#: A bead's face: the disc within this fraction of its radius (what no neighbour covers in a
#: front layer where outlines overlap by at most a quarter of the small diameter).
_FACE = 0.8
#: A look is a bright face inside a dark rim with light round it (:func:`_lit_round_rim`) where
#: its surround is brighter than its darkest ring by this fraction of its centre's contrast
#: (backlit glass 0.25-0.27 for either size; plain, lit, ring-like and fringed beads 0.05 at
#: most, or a centre no brighter than the rim).
_LIT_ROUND = 0.15


def _rotational_mean(template: NDArray[np.floating], bin_px: float = 0.5) -> NDArray[np.float64]:
    """The rotational mean of a square ``template`` about its middle pixel.

    Each pixel takes the mean grey level of the template's finite pixels whose distance from
    the middle falls in its own ``bin_px`` wide ring, interpolated linearly in the distance
    between the rings' mean distances.

    Examples
    --------
    >>> yy, xx = np.mgrid[-3:4, -3:4]
    >>> t = np.hypot(yy, xx) + 0.1 * xx
    >>> r = _rotational_mean(t)
    >>> bool(np.allclose(r, r[::-1, ::-1]) and np.allclose(r, r.T)), round(float(r[3, 3]), 3)
    (True, 0.0)
    """
    t = np.asarray(template, np.float64)
    if t.ndim != 2 or t.shape[0] != t.shape[1] or t.shape[0] % 2 == 0:
        raise InputError(f"template of shape {t.shape}: expected a square of odd side")
    if not bin_px > 0:
        raise InputError(f"bin_px = {bin_px!r}: expected > 0")
    h = t.shape[0] // 2
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    rho = np.hypot(yy, xx)
    ok = np.isfinite(t)
    if not ok.any():
        raise InputError("template has no finite pixel")
    ring = np.floor(rho / bin_px).astype(np.int64)
    n = np.bincount(ring[ok], minlength=ring.max() + 1)
    have = n > 0
    mean_level = np.bincount(ring[ok], t[ok], minlength=n.size)[have] / n[have]
    mean_rho = np.bincount(ring[ok], rho[ok], minlength=n.size)[have] / n[have]
    return np.interp(rho, mean_rho, mean_level)


def _face_radius(r_px: float, blur_px: float | None = 0.0) -> float:
    """Radius of a bead's face, px: within ``_FACE r_px`` of the centre and two outline blurs
    ``blur_px`` inside the outline (a blurred outline is steep there: a pixel's rounding of the
    centre and the neighbours' blur would change it), but never less than half the radius."""
    blur = float(blur_px) if blur_px is not None and math.isfinite(blur_px) else 0.0
    return max(min(_FACE * r_px, r_px - 2.0 * blur), 0.5 * r_px)


def _face_taps(template: NDArray[np.floating], r_px: float, blur_px: float = 0.0
               ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """The template's face as patch_ncc taps: its known pixels within :func:`_face_radius`
    of the centre."""
    t = np.asarray(template, float)
    h = t.shape[0] // 2
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    m = (np.hypot(yy, xx) < _face_radius(r_px, blur_px)) & np.isfinite(t)
    return (yy[m].astype(np.int64), xx[m].astype(np.int64), t[m] - t[m].mean())


def _flat_taps(dy: NDArray[np.integer], dx: NDArray[np.integer], val: NDArray[np.floating],
               rho_face_px: float
               ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64],
                          NDArray[np.bool_]]:
    """The score's taps ``(dy, dx, val)`` with the face (the taps within ``rho_face_px`` of the
    centre) set to its mean: the template as the outline, the surround and the face's mean
    grey level, for :func:`_flat_face_ncc`; and the face's mask."""
    oy: NDArray[np.int64] = np.asarray(dy).astype(np.int64)
    ox: NDArray[np.int64] = np.asarray(dx).astype(np.int64)
    v: NDArray[np.float64] = np.asarray(val, np.float64).copy()
    face: NDArray[np.bool_] = np.hypot(oy, ox) < rho_face_px
    if face.any():
        v[face] = v[face].mean()
    return oy, ox, v - v.mean(), face


@numba.njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _flat_face_ncc(img: NDArray[np.float32], iy: NDArray[np.int64], ix: NDArray[np.int64],
                   dy: NDArray[np.int64], dx: NDArray[np.int64], val: NDArray[np.float64],
                   face: NDArray[np.bool_]) -> NDArray[np.float64]:  # pragma: no cover
    """Pearson correlation of ``val`` with the patch at each ``(iy, ix)`` whose face (the taps
    ``face``) is replaced by its mean grey level: what the face holds beyond its mean (fringes,
    texture: bead to bead different) neither adds to the score nor dilutes it. Taps outside
    the frame are left out (0 where fewer than two taps, or a flat patch, remain).

    Compiled, one pass of sums per candidate (the flattened face's sums follow from its mean
    and count; sums of squares minus squared sums are safe for grey levels in [0, 1] and a
    few thousand taps); :func:`_flat_face_ncc_py` is its readable reference.
    """
    rows, cols = img.shape
    m = dy.shape[0]
    out = np.zeros(iy.shape[0])
    if m == 0:
        return out
    flat = img.ravel()
    # the taps as flat offsets, the face's first; the kernel's sums over all of them
    order = np.concatenate((np.flatnonzero(face), np.flatnonzero(~face)))
    n_face = int(face.sum())
    off = dy[order] * cols + dx[order]
    k_ord = val[order]
    kf_all = k_ord[:n_face].sum()
    sk_all = k_ord.sum()
    skk_all = (k_ord * k_ord).sum()
    dy_lo, dy_hi, dx_lo, dx_hi = dy.min(), dy.max(), dx.min(), dx.max()
    # ... as runs of consecutive pixels of one row (contiguous reads, which vectorise): the
    # taps of each part in row-major order make one or two runs a row
    dyo = dy[order]
    dxo = dx[order]
    run_j = np.empty(m + 1, np.int64)
    n_runs = 0
    n_face_runs = 0
    for j in range(m):
        if j == 0 or j == n_face or dyo[j] != dyo[j - 1] or dxo[j] != dxo[j - 1] + 1:
            run_j[n_runs] = j
            n_runs += 1
            if j < n_face:
                n_face_runs = n_runs
    run_j[n_runs] = m
    for c in range(iy.shape[0]):
        r0 = iy[c]
        c0 = ix[c]
        n_f = 0
        n_o = 0
        sf = 0.0  # the face's grey levels and kernel
        kf = 0.0
        so = 0.0  # outside the face: grey levels, their squares, products with the kernel
        soo = 0.0
        sok = 0.0
        sk = 0.0  # the kernel on the taps inside the frame
        skk = 0.0
        if r0 + dy_lo >= 0 and r0 + dy_hi < rows and c0 + dx_lo >= 0 and c0 + dx_hi < cols:
            base = r0 * cols + c0
            for q in range(n_face_runs):
                j0 = run_j[q]
                seg = flat[base + off[j0]:base + off[j0] + run_j[q + 1] - j0]
                for u in range(seg.shape[0]):
                    sf += np.float64(seg[u])
            for q in range(n_face_runs, n_runs):
                j0 = run_j[q]
                seg = flat[base + off[j0]:base + off[j0] + run_j[q + 1] - j0]
                kseg = k_ord[j0:run_j[q + 1]]
                for u in range(seg.shape[0]):
                    v = np.float64(seg[u])
                    so += v
                    soo += v * v
                    sok += v * kseg[u]
            n_f = n_face
            n_o = m - n_face
            kf = kf_all
            sk = sk_all
            skk = skk_all
        else:  # cut by the frame edge: the taps inside it
            for j in range(m):
                t = order[j]
                r = r0 + dy[t]
                q = c0 + dx[t]
                if r < 0 or r >= rows or q < 0 or q >= cols:
                    continue
                v = np.float64(img[r, q])
                k = val[t]
                sk += k
                skk += k * k
                if j < n_face:
                    n_f += 1
                    sf += v
                    kf += k
                else:
                    n_o += 1
                    so += v
                    soo += v * v
                    sok += v * k
        n = n_f + n_o
        if n < 2:
            continue
        m_f = sf / n_f if n_f else 0.0
        sq = so + n_f * m_f
        sqq = soo + n_f * m_f * m_f
        sqk = sok + m_f * kf
        var_q = sqq - sq * sq / n
        var_k = skk - sk * sk / n
        if var_q <= 1e-12 * sqq or var_k <= 1e-12 * skk:  # a flat patch (to rounding)
            continue
        out[c] = (sqk - sq * sk / n) / math.sqrt(var_q * var_k)
    return out


def _flat_face_ncc_py(img: NDArray[np.float32], iy: NDArray[np.int64], ix: NDArray[np.int64],
                      dy: NDArray[np.int64], dx: NDArray[np.int64], val: NDArray[np.float64],
                      face: NDArray[np.bool_], chunk: int = 256) -> NDArray[np.float64]:
    """Readable reference of :func:`_flat_face_ncc` (numpy, ``chunk`` candidates at a time)."""
    rows, cols = img.shape
    out = np.zeros(iy.size)
    for j in range(0, iy.size, chunk):
        r = iy[j:j + chunk, None] + dy[None, :]
        c = ix[j:j + chunk, None] + dx[None, :]
        ok = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        p = np.where(ok, img[np.clip(r, 0, rows - 1), np.clip(c, 0, cols - 1)], 0.0
                     ).astype(np.float64)
        inface = ok & face[None, :]
        n_face = inface.sum(axis=1)
        m_face = (p * inface).sum(axis=1) / np.maximum(n_face, 1)
        p = np.where(face[None, :], m_face[:, None], p)
        n = ok.sum(axis=1)
        pc = np.where(ok, p - (p * ok).sum(axis=1, keepdims=True) / np.maximum(n, 1)[:, None],
                      0.0)
        kc = np.where(ok, val[None, :] - (val[None, :] * ok).sum(axis=1, keepdims=True)
                      / np.maximum(n, 1)[:, None], 0.0)
        den = np.sqrt((pc * pc).sum(axis=1) * (kc * kc).sum(axis=1))
        num = (pc * kc).sum(axis=1)
        out[j:j + chunk] = np.where((den > 0) & (n >= 2), num / np.where(den > 0, den, 1.0),
                                    0.0)
    return out


@functools.lru_cache(maxsize=16)
def _ring_table(r_px: float, sigma_px: float
                ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """:func:`ring_weight_table` on the detector's grid, once per radius and width (it takes
    ~50 ms, and the learning builds several detectors)."""
    return ring_weight_table(r_px, sigma_px, _GRID_STEP)


def _covered_score(img: NDArray[np.float32], iy: NDArray[np.int64], ix: NDArray[np.int64],
                   taps: tuple[NDArray, ...], cy: NDArray[np.float64], cx: NDArray[np.float64],
                   r_cover_px: float) -> NDArray[np.float64]:
    """The score of each candidate ``(iy, ix)`` (px) on its taps outside the discs of radius
    ``r_cover_px`` about ``(cy, cx)`` (the beads that cover it in part): the Pearson
    correlation of the template's values there with the image's, the face (where ``taps``
    has a fourth, the face's mask) replaced by its mean grey level as in
    :func:`_flat_face_ncc`. 0 where fewer than half of the taps inside the frame are left.
    Readable numpy, a few dozen candidates a frame."""
    dy, dx, val = taps[0], taps[1], np.asarray(taps[2], np.float64)
    face = taps[3] if len(taps) > 3 else np.zeros(dy.size, bool)
    out = np.zeros(iy.size)
    if iy.size == 0:
        return out
    py = iy[:, None] + dy[None, :]
    px = ix[:, None] + dx[None, :]
    inside = (py >= 0) & (px >= 0) & (py < img.shape[0]) & (px < img.shape[1])
    covered = np.zeros(py.shape, bool)
    if cy.size:
        reach = r_cover_px + float(np.hypot(dy, dx).max())
        near = cKDTree(np.c_[cy, cx]).query_ball_point(np.c_[iy, ix], reach)
        k = np.repeat(np.arange(iy.size), [len(n) for n in near])
        if k.size:
            j = np.concatenate([np.asarray(n, np.int64) for n in near])
            hit = ((py[k] - cy[j, None]) ** 2 + (px[k] - cx[j, None]) ** 2
                   < r_cover_px * r_cover_px)
            np.logical_or.at(covered, k, hit)
    w = (inside & ~covered).astype(float)
    v = img[np.clip(py, 0, img.shape[0] - 1), np.clip(px, 0, img.shape[1] - 1)].astype(float)
    # the face's samples at their mean (over the samples kept)
    wf = w * face[None, :]
    nf = wf.sum(axis=1, keepdims=True)
    fmean = (v * wf).sum(axis=1, keepdims=True) / np.maximum(nf, 1.0)
    v = np.where(face[None, :], fmean, v)
    n = w.sum(axis=1, keepdims=True)
    t = val[None, :] - (w * val[None, :]).sum(axis=1, keepdims=True) / np.maximum(n, 1.0)
    a = v - (w * v).sum(axis=1, keepdims=True) / np.maximum(n, 1.0)
    num = (w * a * t).sum(axis=1)
    den = np.sqrt((w * a * a).sum(axis=1) * (w * t * t).sum(axis=1))
    enough = n[:, 0] >= 0.5 * inside.sum(axis=1)
    ok = enough & (den > 0)
    out[ok] = num[ok] / den[ok]
    return out


def _lit_round_rim(template: NDArray[np.floating], r_px: float) -> bool:
    """Whether a bead of this look is a bright face inside a dark rim with light round it
    (``_LIT_ROUND``): a transparent bead in backlight, whose centre passes the light and whose
    rim refracts it away, on the bright gaps. Then the gap between beads, bright and ringed by
    their dark rims, looks like such a bead (:func:`_bright_sectors`). Read on the template's
    rotational mean: its centre (within 0.2 ``r_px``), its darkest ring (0.5-1.0 ``r_px``) and
    its surround (1.1-1.4 ``r_px``)."""
    rm = _rotational_mean(template)
    h = rm.shape[0] // 2
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    rho = np.hypot(yy, xx) / r_px
    def mean(where: NDArray[np.bool_]) -> float:
        # (a ring of a small template may hold no pixel, or none the rotational mean reached)
        v = rm[where]
        v = v[np.isfinite(v)]
        return float(v.mean()) if v.size else math.nan

    centre = mean(rho <= 0.2)
    rims = [mean((rho >= a) & (rho < a + 0.1)) for a in np.arange(0.5, 1.0, 0.1)]
    rims = [v for v in rims if math.isfinite(v)]
    surround = mean((rho >= 1.1) & (rho < 1.4))
    if not rims or not math.isfinite(surround):
        return False
    rim = min(rims)
    # (a centre brighter than the rim by a quarter of the template's range at least)
    if not centre - rim > 0.25 * float(np.nanmax(rm) - np.nanmin(rm)):
        return False
    return surround - rim > _LIT_ROUND * (centre - rim)


def _bright_sectors(img: NDArray[np.float32], iy: NDArray[np.int64], ix: NDArray[np.int64],
                    taps: tuple[NDArray, NDArray, NDArray], r_face_px: float, r_px: float,
                    n_sectors: int = 16) -> NDArray[np.float64]:
    """How much brighter than its template each candidate ``(iy, ix)`` (px) is in the
    brightest of ``n_sectors`` sectors of its face (``0.3 r_px`` to ``r_face_px`` from the
    centre), for beads that are a bright centre in a dark rim (:func:`_lit_round_rim`). The
    patch and the template (the score's ``taps`` ``(dy, dx, val)``) are each put on the scale
    of their own centre (within ``0.3 r_px``: 1) and median sector (0), so that a bead
    darkened on up to half its sides (a shadow, a speck) keeps its other sectors where they
    were; then the largest excess of a sector's mean over the template's. A bead's face is its
    own in every direction (no neighbour covers it in a front layer). 0 where the patch's
    centre is no brighter than its median sector. Readable numpy, vectorised over the
    candidates (a frame's small detections: a few ms)."""
    dy, dx, val = (np.asarray(taps[0], np.int64), np.asarray(taps[1], np.int64),
                   np.asarray(taps[2], np.float64))
    out = np.zeros(iy.size)
    rho = np.hypot(dy, dx)
    sector = (((np.arctan2(dy, dx) + np.pi) / (2 * np.pi) * n_sectors).astype(np.int64)
              % n_sectors)
    centre = rho < 0.3 * r_px
    ring = ~centre & (rho < r_face_px)
    if iy.size == 0 or not centre.any() or not ring.any():
        return out
    # the taps in segments: the centre, then the ring's sectors (those with a tap)
    by_sector = np.flatnonzero(ring)[np.argsort(sector[ring], kind="stable")]
    order = np.r_[np.flatnonzero(centre), by_sector]
    counts = np.bincount(sector[by_sector], minlength=n_sectors)
    counts = np.r_[centre.sum(), counts[counts > 0]]
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    dy, dx, val = dy[order], dx[order], val[order]
    rows, cols = img.shape
    inside = ((iy + dy.min() >= 0) & (iy + dy.max() < rows) & (ix + dx.min() >= 0)
              & (ix + dx.max() < cols))
    flat = img.ravel()
    v = np.empty((iy.size, dy.size), np.float32)
    k = np.flatnonzero(inside)
    v[k] = flat[(iy[k] * cols + ix[k])[:, None] + (dy * cols + dx)[None, :]]
    n_img = np.broadcast_to(counts.astype(np.float64), (iy.size, counts.size)).copy()
    k = np.flatnonzero(~inside)
    if k.size:  # candidates whose face leaves the frame: its taps inside only
        py = iy[k, None] + dy[None, :]
        px = ix[k, None] + dx[None, :]
        w = (py >= 0) & (px >= 0) & (py < rows) & (px < cols)
        v[k] = np.where(w, img[np.clip(py, 0, rows - 1), np.clip(px, 0, cols - 1)], 0.0)
        n_img[k] = np.add.reduceat(w.astype(np.float64), starts, axis=1)
    sums = np.add.reduceat(v.astype(np.float64), starts, axis=1) / np.maximum(n_img, 1.0)
    have = n_img > 0
    c_img, s_img, have_c, have = sums[:, 0], sums[:, 1:], have[:, 0], have[:, 1:]
    tpl = np.add.reduceat(val, starts) / counts
    c_tpl, s_tpl = float(tpl[0]), tpl[1:]
    # (the median of the sectors inside the frame; np.nanmedian loops over small arrays' rows)
    dark_img = np.median(s_img, axis=1)
    for i in np.flatnonzero(~have.all(axis=1)):
        dark_img[i] = np.median(s_img[i, have[i]]) if have[i].any() else np.nan
    dark_tpl = float(np.median(s_tpl))
    if not c_tpl > dark_tpl:
        return out
    rel_tpl = (s_tpl - dark_tpl) / (c_tpl - dark_tpl)
    span = c_img - dark_img
    ok = (span > 0) & np.isfinite(span) & have_c
    rel = (s_img[ok] - dark_img[ok, None]) / span[ok, None]
    out[ok] = np.where(have[ok], rel - rel_tpl[None, :], -np.inf).max(axis=1)
    return out
