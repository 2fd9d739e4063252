"""Centres from the silhouette against the gap (``shearseg.imaging.detect.silhouette``).

Scenes are made here: discs on a dark gap (0.04) whose faces carry fringes that are *not*
point-symmetric and have a floor (0.2) well above the gap, blurred 0.8 px, with known
sub-pixel centres. Units: px.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from shearseg.errors import InputError
from shearseg.imaging.detect import Detector
from shearseg.imaging.detect import silhouette as sil
from shearseg.imaging.detect.silhouette import (
    SilhouetteLevels,
    fit_shifts,
    gap_inside,
    rays_for,
    silhouette_centres,
    silhouette_edges,
    silhouette_levels,
    valley_edges,
)
from shearseg.imaging.detect.templates import Appearance

GAP = 0.04
R_PX = 15.0


def _fringed(shape: tuple[int, int], centres: list[tuple[float, float]], r_px: float | list,
             seed: int = 0, behind: tuple[float, float, float] | None = None,
             floor: float = 0.2, rim_fringes: bool = True) -> np.ndarray:
    """Discs at ``centres`` ``(y, x)`` px on the gap, supersampled 4 x 4, blurred 0.8 px: a
    face of ``floor`` plus fringes ``0.4 g (1 + cos(2 pi N rho^2 + a cos(theta - phi))) / 2``
    (``rim_fringes`` False: fading out over ``0.7-0.85 r`` to their mean) with a gain
    ``g = 1 + 0.6 cos(theta - phi) rho`` (a load from one side: no point symmetry; at the rim
    one side 4 times as bright as the other above the floor); ``behind`` ``(y, x, grey)``: a
    plain disc of the same radius behind them (drawn first), of that grey."""
    rng = np.random.default_rng(seed)
    ss = 4  # supersampled, then box-filtered to pixels
    rs, cs = np.mgrid[0:shape[0] * ss, 0:shape[1] * ss].astype(float)
    rs, cs = (rs + 0.5) / ss - 0.5, (cs + 0.5) / ss - 0.5
    img = np.full(rs.shape, GAP)
    if behind is not None:
        img[np.hypot(rs - behind[0], cs - behind[1]) <= _first_radius(r_px)] = behind[2]
    radii = np.broadcast_to(np.asarray(r_px, float), (len(centres),))
    for (y, x), rad in zip(centres, radii, strict=True):
        rho = np.hypot(rs - y, cs - x) / rad
        th = np.arctan2(rs - y, cs - x)
        inside = rho <= 1
        n, a, phi = rng.uniform(0.5, 2.5), rng.uniform(1, 3), rng.uniform(0, 2 * np.pi)
        fr = 0.5 * (1 + np.cos(2 * np.pi * n * rho**2 + a * np.cos(th - phi)))
        if not rim_fringes:  # the fringes fade out over 0.7-0.85 r: a plain rim
            fr = 0.5 + (fr - 0.5) * np.clip((0.85 - rho) / 0.15, 0.0, 1.0)
        gain = 1 + 0.6 * np.cos(th - phi) * rho
        img[inside] = (floor + 0.4 * fr * gain)[inside]
    img = img.reshape(shape[0], ss, shape[1], ss).mean(axis=(1, 3))
    return ndimage.gaussian_filter(img, 0.8) + rng.normal(0, 0.005, shape)


def _first_radius(r_px: float | list) -> float:
    """The first disc's radius, px."""
    return float(np.ravel(r_px)[0])


def _levels(img: np.ndarray, ys: list[float], xs: list[float]) -> SilhouetteLevels:
    sm = ndimage.gaussian_filter(img, sil.SMOOTH_SIGMA_PX)
    return silhouette_levels(sm, np.array(ys), np.array(xs), R_PX)


def test_fit_shifts_exact_and_robust() -> None:
    """Edges on a circle shifted by ``dc`` give ``dc`` (the model is linear in it); a sixth of
    the rays, side by side, off by 3 px (a neighbour) do not move it; with the gap on one side
    only, the centre moves along that side's normal and not across it."""
    k = 72
    th = 2 * np.pi * np.arange(k) / k
    dy, dx = 0.4, -0.7
    rho = 14.6 + dx * np.cos(th) + dy * np.sin(th)
    found = np.ones((1, k), bool)
    gy, gx, w = fit_shifts(rho[None], found, 14.6, prior_rays=0.0)
    np.testing.assert_allclose([gy[0], gx[0]], [dy, dx], atol=1e-9)  # px
    assert w[0] == pytest.approx(k)
    bad = rho.copy()
    bad[:12] += 3.0
    gy, gx, _ = fit_shifts(bad[None], found, 14.6, prior_rays=0.0)
    np.testing.assert_allclose([gy[0], gx[0]], [dy, dx], atol=0.02)  # px
    # the gap shows only within 30 degrees of +x: the fit learns dx, and dy stays near 0
    side = (np.abs(np.angle(np.exp(1j * th))) < np.radians(30))[None]
    gy, gx, _ = fit_shifts(rho[None], side, 14.6, prior_rays=3.0)
    assert abs(gx[0] - dx) < 0.15 and abs(gy[0]) < abs(dy)
    # the prior weighs like rays: the more rays, the nearer the shift to the data's
    gy0, gx0, _ = fit_shifts(rho[None], found, 14.6, prior_rays=3.0)
    assert gx0[0] == pytest.approx(dx * (k / 2) / (k / 2 + 3), rel=0.01)


def test_ray_profiles_match_reference(rng: np.random.Generator) -> None:
    """The compiled ray sampler equals scipy's bilinear interpolation, beyond the frame too
    (clamped, as ``mode="nearest"``)."""
    img = rng.random((30, 41))
    y, x = np.array([0.0, 14.3, 29.0, 3.7]), np.array([0.0, 20.6, 40.0, 38.2])
    u = sil._directions(24)
    rr = np.arange(-2.0, 9.0, 0.25)
    np.testing.assert_allclose(sil._ray_profiles(img, y, x, u, rr),
                               sil._ray_profiles_py(img, y, x, u, rr), rtol=1e-12, atol=1e-14)


def test_ring_samples_are_scipys_bilinear_bit_for_bit(rng: np.random.Generator) -> None:
    """The outline tests' compiled sampler gives scipy's ``map_coordinates`` (order 1,
    ``mode="nearest"``) to the last bit, at whole pixels, the last row and column and beyond
    the frame (where scipy keeps the coordinate's weights and clamps the pixels), and on
    frames one pixel wide."""
    from shearseg.imaging.detect import outline

    th = (np.arange(48) + 0.5) * 2 * np.pi / 48
    for shape in [(40, 53), (1, 7), (6, 1)]:
        img = rng.random(shape) * 255
        y = rng.uniform(-5.0, shape[0] + 5.0, 200)
        x = rng.uniform(-5.0, shape[1] + 5.0, 200)
        y[:40] = np.round(y[:40])
        y[0], x[1] = shape[0] - 1, shape[1] - 1
        for rho in [np.linspace(0.8, 0.9, 3) * 7.3, np.linspace(1.1, 1.2, 3) * 13.1]:
            got = outline._ring_samples(img, y, x, np.sin(th), np.cos(th), rho)
            ref = outline._ring_samples_py(img, y, x, np.sin(th), np.cos(th), rho)
            assert np.array_equal(got, ref)


def test_rim_votes_equal_the_reference(rng: np.random.Generator) -> None:
    """The compiled rim votes of the fringed path's gap-rim centres equal the numpy reference
    (erosion, Sobel, ``hypot``, ``rint``, ``bincount``) count for count: on a fringed frame,
    on noise with flat patches (zero gradients) and on frames one or two pixels wide
    (reflected borders)."""
    from shearseg.imaging.detect import circles

    img = _fringed((70, 90), [(34.3, 40.6), (20.0, 80.0)], R_PX, seed=3)
    frames = [(ndimage.gaussian_filter(img, sil.SMOOTH_SIGMA_PX), 0.5 * float(img.max()))]
    for shape in [(30, 41), (1, 9), (7, 1), (2, 2)]:
        noise = rng.random(shape)
        noise[noise < 0.3] = 0.0
        frames.append((noise, 0.5))
    for frame, reach in frames:
        for radius_px in [R_PX, 2.3]:
            got = circles._rim_votes(frame, reach, radius_px)
            ref = circles._rim_votes_py(frame, reach, radius_px)
            assert np.array_equal(got, ref)
    assert circles._rim_votes(frames[0][0], frames[0][1], R_PX).sum() > 50


def test_vote_peaks_equal_the_reference(rng: np.random.Generator) -> None:
    """The compiled peaks of the rim votes equal scipy's ``uniform_filter`` and
    ``maximum_filter`` (``mode="reflect"``) pixel for pixel: on the votes of a fringed frame,
    on random counts with ties, at thresholds that keep all, some and none, and on frames
    one to three pixels wide."""
    from shearseg.imaging.detect import circles

    img = _fringed((70, 90), [(34.3, 40.6), (20.0, 80.0)], R_PX, seed=3)
    sm = ndimage.gaussian_filter(img, sil.SMOOTH_SIGMA_PX)
    cases = [circles._rim_votes(sm, 0.5 * float(img.max()), R_PX)]
    cases += [rng.integers(0, 6, shape) for shape in [(30, 41), (1, 9), (7, 1), (2, 2), (3, 5)]]
    for votes in cases:
        for least in [0.0, 20.0, 40.0, 1e9]:
            assert np.array_equal(circles._vote_peaks(votes, least),
                                  circles._vote_peaks_py(votes, least))
    assert circles._vote_peaks(cases[0], 0.15 * 2 * np.pi * R_PX).any()


def test_edges_match_reference() -> None:
    """The vectorised edges equal the ray-by-ray reference, rays leaving the frame too."""
    img = _fringed((70, 90), [(34.3, 40.6), (20.0, 80.0)], R_PX, seed=3)
    sm = ndimage.gaussian_filter(img, sil.SMOOTH_SIGMA_PX)
    ys, xs = np.array([34.9, 20.0]), np.array([40.1, 79.0])
    rho, found = silhouette_edges(sm, ys, xs, R_PX, GAP, 0.1)
    assert found[0].sum() > 48 and 0 < found[1].sum() < 60
    assert not found[1][:8].any()  # rays along +x leave the frame
    for i in range(ys.size):
        r_ref, f_ref = sil._edges_reference(sm, ys[i], xs[i], R_PX, GAP, 0.1)
        np.testing.assert_array_equal(found[i], f_ref)
        np.testing.assert_allclose(rho[i][f_ref], r_ref[f_ref], rtol=1e-12)


def test_compiled_edges_match_numpy_reference(rng: np.random.Generator) -> None:
    """The compiled edges (:func:`silhouette_edges`) equal the numpy reference: the same rays
    found, the same edges on them (elsewhere ``rho`` is not read): centres on discs, on the
    gap, off the frame, and with rays that end on its last row and column (the sampler's
    clamped path), several radii and ray counts."""
    img = _fringed((70, 120), [(34.3, 40.6), (20.0, 100.0), (52.0, 85.0)], R_PX, seed=4)
    sm = ndimage.gaussian_filter(img, sil.SMOOTH_SIGMA_PX)
    for r_px, n_rays in ((R_PX, 72), (7.3, 24), (22.0, 72)):
        end = sil._ray_radii(r_px, 2.0, 0.25, 1.0)[-1]
        ys = np.concatenate([rng.uniform(-5.0, 75.0, 60), [34.9, 0.0, 69.0 - end, 30.0]])
        xs = np.concatenate([rng.uniform(-5.0, 125.0, 60), [40.1, 0.0, 60.0, 119.0 - end]])
        rho, found = silhouette_edges(sm, ys, xs, r_px, GAP, 0.1, n_rays)
        r_ref, f_ref = sil._silhouette_edges_py(sm, ys, xs, r_px, GAP, 0.1, n_rays)
        assert 0 < found.sum() < found.size
        np.testing.assert_array_equal(found, f_ref)
        np.testing.assert_allclose(rho[found], r_ref[found], rtol=1e-12, atol=1e-12)  # px
    # the sampler, inside the frame and clamped at its edges, as the reference's
    u, rr = sil._directions(8), np.arange(-3.0, 20.0, 0.25)
    for yc, xc, interior in ((35.2, 60.7, True), (66.0, 117.5, False), (2.0, 1.0, False)):
        ref = sil._ray_profiles_py(sm, np.array([yc]), np.array([xc]), u, rr)[0]
        for k in range(8):
            prof = np.full(rr.size, np.nan)
            sil._sample_ray(sm, yc, xc, u[k, 1], u[k, 0], rr, 0, rr.size, interior, prof)
            np.testing.assert_allclose(prof, ref[k], rtol=1e-12, atol=1e-14)


def test_edges_with_block_floors_match_reference(rng: np.random.Generator) -> None:
    """The edges with the frame's block floors (rays over faces not sampled) equal the numpy
    reference, and the floors are each block's least grey level; the detector's read-only
    frame keeps its floors between calls."""
    img = _fringed((70, 120), [(34.3, 40.6), (20.0, 100.0), (52.0, 85.0)], R_PX, seed=4)
    sm = ndimage.gaussian_filter(img, sil.SMOOTH_SIGMA_PX)
    floors = sil._block_floors(sm)
    b = sil._BLOCK_PX
    for by, bx in ((0, 0), (5, 7), (floors.shape[0] - 1, floors.shape[1] - 1)):
        assert floors[by, bx] == sm[b * by:b * by + b + 1, b * bx:b * bx + b + 1].min()
    u = sil._directions(72)
    rr = sil._ray_radii(R_PX, 2.0, 0.25, 1.0)
    ys = np.concatenate([rng.uniform(-5.0, 75.0, 80), [34.9, 20.3, 52.2]])
    xs = np.concatenate([rng.uniform(-5.0, 125.0, 80), [40.1, 99.6, 85.3]])
    rho, found = sil._edges_floored(sm, floors, ys, xs, u, rr, 5, GAP, 0.1, 1.0, 0.25,
                                    sil.HALF_LEVEL_PASSES)
    r_ref, f_ref = sil._silhouette_edges_py(sm, ys, xs, R_PX, GAP, 0.1)
    np.testing.assert_array_equal(found, f_ref)
    np.testing.assert_array_equal(rho[found], r_ref[found])  # px
    # (the floors rule out rays here: blocks of face stand above the gap's reach)
    assert (floors > 0.1).mean() > 0.1
    sm.flags.writeable = False
    first = sil._floors_for(sm, 10**6)
    assert sil._floors_for(sm, 1) is first
    np.testing.assert_array_equal(first, floors)
    assert sil._floors_for(sm.copy(), 1).size == 0  # (few rays on a writeable frame: none)


def test_gap_inside_matches_reference(rng: np.random.Generator) -> None:
    """The compiled gap fraction equals scipy's: circles on discs (none), between them
    (some), across the frame's edges and wholly outside it (0)."""
    img = _fringed((70, 120), [(34.3, 40.6), (20.0, 100.0), (52.0, 85.0)], R_PX, seed=4)
    sm = ndimage.gaussian_filter(img, sil.SMOOTH_SIGMA_PX)
    ys = np.concatenate([rng.uniform(-5.0, 75.0, 40), [34.3, -40.0]])
    xs = np.concatenate([rng.uniform(-5.0, 125.0, 40), [40.6, -40.0]])
    for r_px in (R_PX, 24.0):
        got = gap_inside(sm, ys, xs, r_px, 0.1, 1.5)
        np.testing.assert_allclose(got, sil._gap_inside_py(sm, ys, xs, r_px, 0.1, 1.5),
                                   rtol=1e-12, atol=1e-15)
        assert got[-1] == 0.0 and got.max() > 0.3
        assert (got[-2] == 0.0) == (r_px == R_PX)  # (a larger circle takes in the gap)
    with pytest.raises(InputError, match="inset_px"):
        gap_inside(sm, ys, xs, R_PX, 0.1, np.nan)


def test_kth_smallest(rng: np.random.Generator) -> None:
    """The selection behind the fit's median gives the sorted array's entry, ties and all,
    and leaves no smaller entry after it."""
    for m in (1, 2, 3, 7, 50, 72):
        for v in (rng.random(m), rng.integers(0, 3, m).astype(float)):
            for kth in {0, (m - 1) // 2, m // 2, m - 1}:
                w = np.concatenate([v, [-1.0]])  # (beyond m: left alone)
                assert sil._select(w, m, kth) == np.sort(v)[kth]
                assert (w[kth + 1:m] >= w[kth]).all() and w[m] == -1.0


def test_compiled_fit_matches_numpy_reference(rng: np.random.Generator) -> None:
    """The compiled fit (:func:`fit_shifts`) equals the numpy reference: beads with all, some,
    one or no rays found, outliers, per-bead radii, no prior."""
    n, k = 40, 72
    th = 2 * np.pi * np.arange(k) / k
    r = rng.uniform(10.0, 20.0, n)
    rho = (r[:, None] + rng.uniform(-1, 1, (n, 1)) * np.cos(th)
           + rng.uniform(-1, 1, (n, 1)) * np.sin(th) + rng.normal(0, 0.1, (n, k)))
    rho[:, :10] += rng.uniform(0, 4, (n, 1))  # a neighbour's rays
    found = rng.random((n, k)) < rng.uniform(0.0, 1.0, (n, 1))
    found[0], found[1], found[2, 1:] = True, False, False
    rho[~found] = np.nan  # (rays not found are not read)
    for prior in (3.0, 0.0):
        for got, ref in zip(fit_shifts(rho, found, r, prior),
                            sil._fit_shifts_py(rho, found, r, prior), strict=True):
            np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_disc_bright_on_one_side_centred_on_its_silhouette(seed: int) -> None:
    """A fringed disc whose rim is 4 times as bright (above the floor) on one side as on the
    other, started 1.2 px off: re-centred within 0.08 px (each ray's own half level), where
    the edges at one fixed level, even about the true centre, put it 0.2 px or more off
    (the bright side's edge lies further out)."""
    y0, x0 = 40.37, 41.71
    img = _fringed((80, 84), [(y0, x0)], R_PX, seed=seed, rim_fringes=False)
    lev = _levels(img, [y0], [x0])
    assert lev.usable
    y, x, n = silhouette_centres(img, np.array([y0 + 0.8]), np.array([x0 - 0.9]), R_PX, lev)
    assert n[0] == rays_for(R_PX)
    assert np.hypot(y[0] - y0, x[0] - x0) < 0.08  # px (measured 0.01-0.04)
    sm = ndimage.gaussian_filter(img, sil.SMOOTH_SIGMA_PX)
    th = 2 * np.pi * np.arange(72) / 72
    rr = np.arange(R_PX - 3, R_PX + 3, 0.25)
    prof = ndimage.map_coordinates(sm, [y0 + np.sin(th)[:, None] * rr,
                                        x0 + np.cos(th)[:, None] * rr], order=1)
    rho, found = sil._first_below(prof, np.full(72, lev.reach), rr)
    assert found.all()
    a = np.column_stack([np.ones(72), np.cos(th), np.sin(th)])
    assert np.hypot(*np.linalg.lstsq(a, rho, rcond=None)[0][1:]) > 0.2  # px (measured 0.25-0.27)


def test_fringes_up_to_the_rim() -> None:
    """Fringes that reach the rim, one-sided (no point symmetry): within half a fringe period
    of the rim, the blurred edge is moved by the fringe's slope, ray by ray; the
    centre still comes from 1.2 px off to within 0.45 px (render3d's discs, whose fringes at
    the rim are point-symmetric: 0.15 / 0.36 px RMS, large / small, within 2 px, 3 frames)."""
    errs = []
    for seed in range(4):
        y0, x0 = 40.37, 41.71
        img = _fringed((80, 84), [(y0, x0)], R_PX, seed=seed)
        lev = _levels(img, [y0], [x0])
        y, x, _ = silhouette_centres(img, np.array([y0 + 0.8]), np.array([x0 - 0.9]), R_PX,
                                     lev)
        errs.append(np.hypot(y[0] - y0, x[0] - x0))
    assert max(errs) < 0.45  # px


def test_occluded_sector() -> None:
    """A disc that covers a brighter bead behind it over a quarter of its outline (no gap
    there): the rays into that bead find no gap and the rest centre it within 0.15 px."""
    y0, x0 = 45.2, 44.6
    img = _fringed((90, 110), [(y0, x0)], R_PX, seed=5, behind=(y0 + 4.0, x0 + 24.0, 0.3))
    lev = _levels(img, [y0], [x0])
    y, x, n = silhouette_centres(img, np.array([y0 - 0.7]), np.array([x0 + 0.9]), R_PX, lev)
    assert 0.4 < n[0] / rays_for(R_PX) < 0.86
    assert np.hypot(y[0] - y0, x[0] - x0) < 0.15  # px


@pytest.mark.parametrize("seed", range(4))
def test_valley_edges_between_touching_discs(seed: int) -> None:
    """Two discs 0.4 px apart (one-sided fringes): the rays of the first that dip between them
    and rise into the second are valleys, only in the sector towards it (within 30 degrees),
    and their edges lie on the disc's outline (within 15 +- 0.5 px; measured 15.07-15.22,
    gap edges 15.24-15.46); a lone disc's rays all reach the gap and none is a valley."""
    ya, xa = 40.3, 30.6
    yb, xb = ya + 3.1, xa + np.sqrt((2 * R_PX + 0.4) ** 2 - 3.1**2)
    img = _fringed((80, 90), [(ya, xa), (yb, xb)], R_PX, seed=seed)
    lev = _levels(img, [ya, yb], [xa, xb])
    sm = ndimage.gaussian_filter(img, sil.SMOOTH_SIGMA_PX)
    rho, found = silhouette_edges(sm, np.array([ya]), np.array([xa]), R_PX, lev.gap, lev.reach)
    rv, fv = valley_edges(sm, np.array([ya]), np.array([xa]), R_PX, lev.reach,
                          rho_start_px=float(np.median(rho[found])), rays=~found)
    th = 2 * np.pi * np.arange(72) / 72
    towards = np.arctan2(yb - ya, xb - xa)
    off = np.abs(np.angle(np.exp(1j * (th - towards))))
    assert fv[0].sum() >= 2 and not (fv & found).any()
    assert np.all(off[fv[0]] < np.radians(30))
    assert np.all(np.abs(rv[0, fv[0]] - R_PX) < 0.5)  # px
    lone = _fringed((80, 80), [(40.3, 39.6)], R_PX, seed=seed)
    sm1 = ndimage.gaussian_filter(lone, sil.SMOOTH_SIGMA_PX)
    lev1 = _levels(lone, [40.3], [39.6])
    _, f1 = silhouette_edges(sm1, np.array([40.3]), np.array([39.6]), R_PX, lev1.gap, lev1.reach)
    _, fv1 = valley_edges(sm1, np.array([40.3]), np.array([39.6]), R_PX, lev1.reach)
    assert f1.all() and not (fv1 & ~f1).any()


def test_compiled_valleys_match_numpy_reference(rng: np.random.Generator) -> None:
    """The compiled valleys (:func:`valley_edges`) equal the numpy reference: the same rays
    found, the same edges on them, with centres on touching discs, on the gap, across the
    frame's edges (rays that leave it are not read), per-ray starting edges and a selection
    of rays; rays not read are 0 in both."""
    r_px = R_PX
    yb, xb = 40.3 + 3.1, 30.6 + np.sqrt((2 * r_px + 0.4) ** 2 - 3.1**2)
    img = _fringed((80, 120), [(40.3, 30.6), (yb, xb), (20.0, 95.0)], r_px, seed=2)
    sm = ndimage.gaussian_filter(img, sil.SMOOTH_SIGMA_PX)
    lev = _levels(img, [40.3, yb, 20.0], [30.6, xb, 95.0])
    ys = np.concatenate([rng.uniform(-5.0, 85.0, 50), [40.3, yb, 20.0]])
    xs = np.concatenate([rng.uniform(-5.0, 125.0, 50), [30.6, xb, 95.0]])
    for n_rays, start, rays in ((72, None, None),
                                (96, rng.uniform(14.0, 16.0, (ys.size, 96)),
                                 rng.random((ys.size, 96)) < 0.7)):
        rv, fv = valley_edges(sm, ys, xs, r_px, lev.reach, n_rays, rho_start_px=start,
                              rays=rays)
        r_ref, f_ref = sil._valley_edges_py(sm, ys, xs, r_px, lev.reach, n_rays,
                                            rho_start_px=start, rays=rays)
        assert 0 < fv.sum() < fv.size
        np.testing.assert_array_equal(fv, f_ref)
        np.testing.assert_allclose(rv[fv], r_ref[fv], rtol=1e-12, atol=1e-12)  # px
        if rays is not None:
            assert not fv[~rays].any() and (rv[~rays] == 0).all()
    with pytest.raises(InputError, match="rays must be of shape"):
        valley_edges(sm, ys, xs, r_px, lev.reach, 72, rays=np.ones((2, 72), bool))


def test_rays_for() -> None:
    """One ray per px of the outline, a multiple of 4; a radius that is no radius is refused."""
    assert rays_for(15.0) == 96 and rays_for(30.0) == 192 and rays_for(0.3) == 4
    for r in (0.0, -1.0, float("nan")):
        with pytest.raises(InputError, match="positive"):
            rays_for(r)


def test_no_floor_keeps_the_centres() -> None:
    """Where the dark fringes are as dark as the gap (a dark-field polariscope), the faces
    have no floor: the levels say so and every centre is returned as given."""
    y0, x0 = 40.0, 40.0
    img = _fringed((80, 80), [(y0, x0)], R_PX, seed=1, floor=GAP - 0.1)
    lev = _levels(img, [y0], [x0])
    assert not lev.usable
    ys, xs = np.array([40.6]), np.array([39.5])
    y, x, n = silhouette_centres(img, ys, xs, R_PX, lev)
    np.testing.assert_array_equal(y, ys)
    np.testing.assert_array_equal(x, xs)
    assert n[0] == 0


def test_levels() -> None:
    """The gap is the frame's low percentile, the floor the faces' darkest fringes."""
    img = _fringed((80, 200), [(40.0, 40.0), (40.0, 100.0), (40.0, 160.0)], R_PX, seed=2)
    lev = _levels(img, [40.0, 40.0, 40.0], [40.0, 100.0, 160.0])
    assert lev.gap == pytest.approx(GAP, abs=0.01)
    assert 0.18 < lev.floor < 0.3 and lev.floor < lev.face
    assert lev.gap < lev.reach < lev.floor


def test_face_pixels_match_reference(rng: np.random.Generator) -> None:
    """The compiled gather of the faces' pixels (:func:`silhouette_levels`) equals numpy's
    fancy indexing, in its order, centres across the frame's edges and beyond it too."""
    img = rng.random((30, 41))
    cy = np.array([0, 14, 29, 3, -20, 50])
    cx = np.array([0, 20, 40, 38, 5, 60])
    dy, dx = (o.ravel() for o in np.mgrid[-6:7, -6:7])
    got = sil._face_pixels(img, cy, cx, dy, dx)
    np.testing.assert_array_equal(got, sil._face_pixels_py(img, cy, cx, dy, dx))
    assert 0 < got.size < cy.size * dy.size


def test_bad_input() -> None:
    img = np.zeros((20, 20))
    with pytest.raises(InputError, match="2-D"):
        silhouette_edges(np.zeros(5), np.zeros(1), np.zeros(1), 5.0, 0.0, 0.1)
    with pytest.raises(InputError, match="one length"):
        silhouette_edges(img, np.zeros(2), np.zeros(3), 5.0, 0.0, 0.1)
    with pytest.raises(InputError, match="r_px"):
        silhouette_edges(img, np.zeros(1), np.zeros(1), 1.0, 0.0, 0.1)
    with pytest.raises(InputError, match="prior_rays"):
        fit_shifts(np.zeros((1, 8)), np.ones((1, 8), bool), 5.0, prior_rays=-1.0)
    with pytest.raises(InputError, match="one shape"):
        fit_shifts(np.zeros((1, 8)), np.ones((1, 7), bool), 5.0)
    with pytest.raises(InputError, match="finite"):
        fit_shifts(np.full((1, 8), np.nan), np.ones((1, 8), bool), 5.0)


def _plain_disc(d_px: float) -> np.ndarray:
    """The mean of fringed discs on the gap: a blurred disc of their mean grey (0.4)."""
    h = int(np.ceil(0.5 * d_px + max(3.0, 0.075 * d_px))) + 1
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    t = np.where(np.hypot(yy, xx) <= 0.5 * d_px, 0.4, GAP)
    return ndimage.gaussian_filter(t, 0.8).astype(np.float32)


def test_detector_centres_fringed_discs_on_their_silhouette(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The detector's fringed path: discs of both sizes (not touching) whose faces have a
    floor and one-sided fringes (a load from one side), centred on their silhouette;
    without it (the round mean bead's alignment alone) they are placed worse."""
    rng = np.random.default_rng(7)
    d_s, d_l, shape = 30.0, 60.0, (250, 580)
    centres, radii, size = [], [], []
    for y in (40.0, 110.0):
        for x in np.arange(40.0 + (y > 50) * 35.0, 545.0, 70.0):
            centres.append((y + rng.uniform(-0.5, 0.5), x + rng.uniform(-0.5, 0.5)))
            radii.append(0.5 * d_l)
            size.append("L")
    for y in (175.0, 220.0):
        for x in np.arange(25.0, 540.0, 40.0):
            centres.append((y + rng.uniform(-0.5, 0.5), x + rng.uniform(-0.5, 0.5)))
            radii.append(0.5 * d_s)
            size.append("S")
    img = _fringed(shape, centres, radii, seed=11, rim_fringes=False).astype(np.float32)
    app = Appearance(d_s, d_l, {"S": _plain_disc(d_s), "L": _plain_disc(d_l)},
                     {"S": 1, "L": 1}, {"S": 0.5 * d_s, "L": 0.5 * d_l}, {"S": 90, "L": 90},
                     {"S": "learned", "L": "learned"}, "test")
    det = Detector(d_s, d_l, shape, appearance=app)
    truth = np.array(centres)
    size = np.array(size)

    def rms() -> dict[str, float]:
        f = det.detect(img)
        out = {}
        for k in "SL":
            t = truth[size == k]
            s = f[f["size"] == k]
            d = np.hypot(s.y_px.to_numpy()[None] - t[:, :1], s.x_px.to_numpy()[None] - t[:, 1:])
            dmin = d.min(axis=1)
            assert (dmin < 3.0).mean() >= 0.9  # (finding them is not what is tested here)
            out[k] = float(np.sqrt(np.mean(dmin[dmin < 3.0] ** 2)))
        return out

    with_sil = rms()
    monkeypatch.setattr(det, "_centre_on_silhouette",
                        lambda img, large, small, smooth=None: (large, small))
    without = rms()
    assert with_sil["S"] < 0.1 and with_sil["L"] < 0.1  # px (measured 0.05 / 0.04)
    # the round mean bead's alignment is pulled by the brighter side (measured 0.71 / 0.81 px)
    assert without["S"] > 0.4 and without["L"] > 0.4
