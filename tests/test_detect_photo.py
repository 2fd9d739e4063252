"""Detection of beads whose face differs from bead to bead (photoelastic fringes, texture):
the face's pattern left out of the score (``Detector._faces_vary``, ``_flat_face_ncc``).

The frames are made here: discs carrying straight stripes of random period, orientation and
phase (a texture that differs from bead to bead), and plain discs for the looks whose face is
their signature. Units: px.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage
from scipy.spatial import cKDTree

from shearseg.errors import InputError
from shearseg.imaging.detect import Detector, circles
from shearseg.imaging.detect import detector as detector_module
from shearseg.imaging.detect import fringed as fringed_module
from shearseg.imaging.detect.faces import (
    _flat_face_ncc,
    _flat_face_ncc_py,
    _flat_taps,
    _rotational_mean,
)
from shearseg.imaging.detect.templates import Appearance

D_S, D_L = 30.0, 60.0
SHAPE = (200, 640)


def _set_both(monkeypatch: pytest.MonkeyPatch, name: str, value: object) -> None:
    """Set ``name`` in the fringed path and in its circle geometry (``detect/circles.py``),
    which each read their own import of it."""
    for module in (fringed_module, circles):
        monkeypatch.setattr(module, name, value)


def _grid() -> tuple[np.ndarray, np.ndarray]:
    """Centres of 5 x 18 small beads 35 px apart (not touching), px."""
    yy, xx = np.mgrid[0:5, 0:18]
    return 30.0 + 35.0 * yy.ravel(), 25.0 + 35.0 * xx.ravel()


def _frame(striped: bool, seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Small beads on a dark gap (0.05): a face of mean grey 0.3, striped (+-0.4, so the dark
    stripes are as dark as the gap, as a dark-field polariscope's dark fringes; a period of
    5-10 px, any orientation and phase), or else the same dome on every bead (0.15 at the
    outline to 0.45 at the centre, a shaded sphere); blurred 0.8 px, noise 0.01."""
    rng = np.random.default_rng(seed)
    ys, xs = _grid()
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    for y, x in zip(ys, xs, strict=True):
        inside = np.hypot(rows - y, cols - x) <= 0.5 * D_S
        face = np.full(inside.sum(), 0.3) if striped else _dome(
            np.hypot(rows[inside] - y, cols[inside] - x), 0.5 * D_S)
        if striped:
            ang, period, ph = rng.uniform(0, np.pi), rng.uniform(5, 10), rng.uniform(0, 2 * np.pi)
            u = (cols[inside] - x) * np.cos(ang) + (rows[inside] - y) * np.sin(ang)
            face = face + 0.4 * np.cos(2 * np.pi * u / period + ph)
        img[inside] = face
    img = ndimage.gaussian_filter(img, 0.8) + rng.normal(0, 0.01, SHAPE)
    return np.clip(img, 0, 1).astype(np.float32), ys, xs


def _dome(rho_px: np.ndarray, r_px: float) -> np.ndarray:
    """The plain beads' face: 0.45 at the centre, 0.15 at the outline."""
    return 0.15 + 0.3 * (1 - (rho_px / r_px) ** 2)


def _disc_template(d_px: float, dome: bool = False) -> np.ndarray:
    """A blurred disc on 0.05: of grey 0.3 (the mean of striped faces) or the dome."""
    h = int(np.ceil(0.5 * d_px + max(3.0, 0.075 * d_px))) + 1
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    rho = np.hypot(yy, xx)
    inside = rho <= 0.5 * d_px
    t = np.where(inside, _dome(rho, 0.5 * d_px) if dome else 0.3, 0.05)
    return ndimage.gaussian_filter(t, 0.8).astype(np.float32)


def _appearance(dome: bool = False) -> Appearance:
    return Appearance(D_S, D_L, {"S": _disc_template(D_S, dome), "L": _disc_template(D_L, dome)},
                      {"S": 1, "L": 1}, {"S": 0.5 * D_S, "L": 0.5 * D_L}, {"S": 90, "L": 90},
                      {"S": "learned", "L": "learned"}, "test")


def _recall(det: Detector, img: np.ndarray, ys: np.ndarray, xs: np.ndarray
            ) -> tuple[float, int, float]:
    """Small beads found within 3 px (recall), false detections, RMS error (px)."""
    f = det.detect(img)
    s = f[f["size"] == "S"]
    d, _ = cKDTree(np.c_[s.x_px, s.y_px]).query(np.c_[xs, ys]) if len(s) else (np.full(
        xs.size, np.inf), None)
    hit = d < 3.0
    dd, _ = cKDTree(np.c_[xs, ys]).query(np.c_[f.x_px, f.y_px]) if len(f) else (np.zeros(0),
                                                                                None)
    return float(hit.mean()), int((dd >= 3.0).sum()), float(np.sqrt(np.mean(d[hit] ** 2)))


def test_flat_face_ncc_matches_reference() -> None:
    """The correlation with the face flattened equals np.corrcoef of the flattened patch and
    the flattened template on the pixels inside the frame (frame-edge candidates too)."""
    rng = np.random.default_rng(0)
    img = rng.uniform(0, 1, (40, 50)).astype(np.float32)
    h = 6
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    m = np.hypot(yy, xx) <= h
    dy, dx, val, face = _flat_taps(yy[m], xx[m], rng.normal(size=m.sum()), 3.5)
    assert np.ptp(val[face]) == 0 and abs(val.sum()) < 1e-9
    iy = np.array([20, 0, 39, 3, 25])
    ix = np.array([25, 0, 49, 47, 2])
    got = _flat_face_ncc_py(img, iy, ix, dy, dx, val, face, chunk=2)
    # the compiled kernel agrees with the reference, a flat patch scoring 0 in both
    np.testing.assert_allclose(_flat_face_ncc(img, iy, ix, dy, dx, val, face), got,
                               rtol=0, atol=1e-12)
    flat = np.full((40, 50), 0.3, np.float32)
    assert not _flat_face_ncc(flat, iy, ix, dy, dx, val, face).any()
    assert not _flat_face_ncc_py(flat, iy, ix, dy, dx, val, face).any()
    for k in range(iy.size):
        r, c = iy[k] + dy, ix[k] + dx
        ok = (r >= 0) & (r < img.shape[0]) & (c >= 0) & (c < img.shape[1])
        p = img[r[ok], c[ok]].astype(float)
        p[face[ok]] = p[face[ok]].mean()
        assert got[k] == pytest.approx(np.corrcoef(p, val[ok])[0, 1], abs=1e-12)
    # a textured face does not lower it: a patch equal to the template plus a pattern of zero
    # mean on the face correlates perfectly
    patch = np.zeros((40, 50), np.float32)
    patch[20 + dy, 25 + dx] = val
    tex = rng.normal(0, 1, face.sum())
    patch[20 + dy[face], 25 + dx[face]] += tex - tex.mean()
    assert _flat_face_ncc(patch, np.array([20]), np.array([25]), dy, dx, val,
                          face)[0] == pytest.approx(1.0, abs=1e-9)


def test_striped_faces_found_by_outline(monkeypatch: pytest.MonkeyPatch) -> None:
    """Beads whose faces differ from bead to bead are found by their outline and their face's
    mean grey level: against the mean bead (a plain disc), the stripes alone would reject most
    of them (whole-template correlation 0.47-0.54 against 0.67-0.73 with the face flattened,
    the 10 % and 90 % quantiles at the true centres; the floor is 0.5)."""
    img, ys, xs = _frame(striped=True)
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    recall, false, rms = _recall(det, img, ys, xs)
    assert recall >= 0.98
    assert false == 0
    assert rms < 1.0  # the stripes still pull the alignment on the whole template (~0.6 px)
    # the rule is what finds them: with the whole template only, most are missed
    monkeypatch.setattr(det, "_faces_vary", lambda *args: False)
    recall_whole, _, _ = _recall(det, img, ys, xs)
    assert recall_whole < 0.8


def test_plain_faces_keep_the_whole_template() -> None:
    """Where the faces are the beads' signature (the same dome on every bead), the rule stays
    off: no size is re-scored, and the beads are all found. (A face with no pattern at all,
    a uniform disc, correlates with nothing but noise and counts as varying: scored with its
    face flattened, it scores as with its face, its pattern being none.)"""
    img, ys, xs = _frame(striped=False)
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance(dome=True))
    f = det.detect(img)
    s = f[f["size"] == "S"]
    iy, ix = (np.floor(s[c].to_numpy() + 0.5).astype(np.int64) for c in ("y_px", "x_px"))
    assert len(s) == ys.size and not det._faces_vary(img, iy, ix, det._filters["S"])
    recall, false, _ = _recall(det, img, ys, xs)
    assert recall == 1.0 and false == 0


def test_compete_on_outlines() -> None:
    """With both sizes scored on their outline: a small detection at a large one's centre
    (concentric fringes) no longer takes its place, and one off its centre that scores
    clearly better (a front bead) makes the large detection a cluster of small beads."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    img = np.full(SHAPE, 0.05, np.float32)  # no outline anywhere: no rescue by the outline
    large = (np.array([300.0]), np.array([100.0]), np.array([0.6]))
    centre = (np.array([301.0]), np.array([100.5]), np.array([0.9]))
    off = (np.array([318.0]), np.array([100.0]), np.array([0.9]))
    # the whole-template rules: the small one at the centre wins, the one off it loses
    (lx, _, _), (sx, _, _) = det._compete(large, centre, img)
    assert lx.size == 0 and sx.size == 1
    (lx, _, _), (sx, _, _) = det._compete(large, off, img)
    assert lx.size == 1 and sx.size == 0
    # on the outlines: the converse
    (lx, _, _), (sx, _, _) = det._compete(large, centre, img, outline=True)
    assert lx.size == 1 and sx.size == 0
    (lx, _, _), (sx, _, _) = det._compete(large, off, img, outline=True)
    assert lx.size == 0 and sx.size == 1
    # a lobe off the centre scoring a little better (by less than _CLUSTER_MARGIN) stays the
    # large bead's texture
    lobe = (off[0], off[1], np.array([0.75]))
    (lx, _, _), (sx, _, _) = det._compete(large, lobe, img, outline=True)
    assert lx.size == 1 and sx.size == 0
    # a cluster stays a cluster (10 px off the centre: beyond d_S / 4) even where its outer
    # boundary runs all round like a large bead's outline
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]]
    ringed = np.where(np.hypot(rows - 100.0, cols - 300.0) < 0.5 * D_L, 0.4, 0.05)
    ringed = ringed.astype(np.float32)
    near_off = (np.array([310.0]), np.array([100.0]), np.array([0.9]))
    (lx, _, _), (sx, _, _) = det._compete(large, near_off, ringed, outline=True)
    assert lx.size == 0 and sx.size == 1


SHAPE_2 = (360, 700)  # px: two rows of large beads above rows of small ones


def _two_size_frame(seed: int = 5) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Striped beads of both sizes (as :func:`_frame`; the stripes' period 5-10 px for the
    small beads, 8-16 px and half the contrast for the large ones; symmetric about the centre,
    as the fringes of a disc pressed across a diameter) at sub-pixel centres: 2 rows of 10
    large ones 66 px apart, 5 rows of 17 small ones 40 px apart; the truth ``{size: (y, x)}``."""
    rng = np.random.default_rng(seed)
    yl, xl = (a.ravel().astype(float) for a in np.mgrid[45:112:66, 45:640:66])
    ys, xs = (a.ravel().astype(float) for a in np.mgrid[175:336:40, 25:666:40])
    truth = {"L": (yl + rng.uniform(-0.5, 0.5, yl.size), xl + rng.uniform(-0.5, 0.5, xl.size)),
             "S": (ys + rng.uniform(-0.5, 0.5, ys.size), xs + rng.uniform(-0.5, 0.5, xs.size))}
    rows, cols = np.mgrid[0:SHAPE_2[0], 0:SHAPE_2[1]].astype(float)
    img = np.full(SHAPE_2, 0.05)
    for size, d_px, period, amp in (("L", D_L, (8.0, 16.0), 0.2), ("S", D_S, (5.0, 10.0), 0.4)):
        for y, x in zip(*truth[size], strict=True):
            inside = np.hypot(rows - y, cols - x) <= 0.5 * d_px
            ang, per, ph = rng.uniform(0, np.pi), rng.uniform(*period), np.pi * rng.integers(2)
            u = (cols[inside] - x) * np.cos(ang) + (rows[inside] - y) * np.sin(ang)
            img[inside] = 0.3 + amp * np.cos(2 * np.pi * u / per + ph)
    img = ndimage.gaussian_filter(img, 0.8) + rng.normal(0, 0.01, SHAPE_2)
    return np.clip(img, 0, 1).astype(np.float32), truth


def _patterned_template(d_px: float) -> np.ndarray:
    """The mean of a few fringed beads: the plain disc of :func:`_disc_template` with what
    their fringes did not average out, one side of the face brighter than the other (a
    pattern whose rotational mean is zero)."""
    t = _disc_template(d_px).astype(float)
    h = t.shape[0] // 2
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    r = 0.5 * d_px
    return (t + np.where(np.hypot(yy, xx) < 0.8 * r, 0.1 * xx / r, 0.0)).astype(np.float32)


def test_rotational_mean() -> None:
    """A function of the distance alone comes back (to the rings' linear interpolation), the
    result is round (mirror- and transpose-symmetric), missing pixels are left out, and an
    off-centre lobe is spread over its ring."""
    h = 20
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    rho = np.hypot(yy, xx)
    radial = np.exp(-0.5 * (rho / 6.0) ** 2)
    np.testing.assert_allclose(_rotational_mean(radial), radial, atol=5e-3)  # 3.3e-3 at 1 px
    lobed = radial + np.exp(-0.5 * np.hypot(yy, xx - 8.0) ** 2)
    r = _rotational_mean(lobed)
    np.testing.assert_allclose(r, r[::-1, ::-1], atol=1e-12)
    np.testing.assert_allclose(r, r.T, atol=1e-12)
    # the lobe (peak 1 at 8 px on the right) is spread round its ring: ~1/(2 pi 8) of it
    assert r[h, h + 8] < lobed[h, h + 8] - 0.8 and r[h, h - 8] > lobed[h, h - 8] + 0.01
    holed = lobed.copy()
    holed[h, h + 8] = np.nan  # the lobe's peak unknown: its ring's mean without it
    assert np.isfinite(_rotational_mean(holed)).all()
    assert _rotational_mean(holed)[h, h - 8] < r[h, h - 8]
    for bad in (np.zeros((4, 4)), np.zeros((5, 7)), np.full((5, 5), np.nan)):
        with pytest.raises(InputError):
            _rotational_mean(bad)
    with pytest.raises(InputError, match="bin_px"):
        _rotational_mean(radial, bin_px=0.0)


def test_fringed_beads_are_centred_on_their_outline(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the faces of both sizes differ from bead to bead, each bead is centred on its
    outline (``Detector._align_outline``): the pattern that the fringes of a few beads leave
    in the mean bead (one side brighter) no longer pulls the centres. Measured: RMS 0.25 /
    0.06 px (small / large) against 0.49 / 0.34 px when aligned to the whole template (the
    code before), every large bead and 84 of the 85 small ones found either way."""
    img, truth = _two_size_frame()
    app = Appearance(D_S, D_L, {"S": _patterned_template(D_S), "L": _patterned_template(D_L)},
                     {"S": 1, "L": 1}, {"S": 0.5 * D_S, "L": 0.5 * D_L}, {"S": 90, "L": 90},
                     {"S": "learned", "L": "learned"}, "test")
    det = Detector(D_S, D_L, SHAPE_2, appearance=app)

    def errors() -> dict[str, np.ndarray]:
        """Distance from each true centre to the nearest detection of its size, px."""
        f = det.detect(img)
        out = {}
        for size, (y, x) in truth.items():
            s = f[f["size"] == size]
            out[size] = cKDTree(np.c_[s.x_px, s.y_px]).query(np.c_[x, y])[0]
        return out

    def rms(d: np.ndarray) -> float:
        return float(np.sqrt(np.mean(d[d < 3.0] ** 2)))

    err = errors()
    assert (err["L"] < 3.0).all() and (err["S"] < 3.0).mean() >= 0.97
    assert rms(err["S"]) < 0.35 and rms(err["L"]) < 0.15
    # the rule is what centres them: aligned to the whole template, the pattern pulls
    monkeypatch.setattr(det, "_align_outline", lambda img, beads, f: beads)
    whole = errors()
    assert rms(whole["S"]) > 0.4 and rms(whole["L"]) > 0.25


def _crowded_frame(seed: int = 5) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]]]:
    """Fringed beads of both sizes on a dark gap (0.05): 2 rows of 10 large ones above a
    hexagonal packing of small ones 30.5 px apart (touching all round), whose gaps are filled
    by beads behind (a grey of 0.2); faces 0.2-0.5 (stripes of period 8-16 px, large, 5-10 px,
    small, random orientation), blurred 0.8 px, noise 0.01; the truth ``{size: (y, x)}``."""
    rng = np.random.default_rng(seed)
    yl, xl = (a.ravel().astype(float) for a in np.mgrid[45:112:66, 45:640:66])
    pitch = 30.5
    rows_s = [(y, np.arange(25 + (0.5 * pitch if i % 2 else 0.0), 680, pitch))
              for i, y in enumerate(np.arange(175, 340, 0.87 * pitch))]
    ys = np.concatenate([np.full(x.size, y) for y, x in rows_s])
    xs = np.concatenate([x for _, x in rows_s])
    truth = {"L": (yl + rng.uniform(-0.5, 0.5, yl.size), xl + rng.uniform(-0.5, 0.5, xl.size)),
             "S": (ys + rng.uniform(-0.5, 0.5, ys.size), xs + rng.uniform(-0.5, 0.5, xs.size))}
    rows, cols = np.mgrid[0:SHAPE_2[0], 0:SHAPE_2[1]].astype(float)
    img = np.full(SHAPE_2, 0.05)
    img[150:] = 0.2
    for size, d_px, period in (("L", D_L, (8.0, 16.0)), ("S", D_S, (5.0, 10.0))):
        for y, x in zip(*truth[size], strict=True):
            inside = np.hypot(rows - y, cols - x) <= 0.5 * d_px
            ang, per, ph = rng.uniform(0, np.pi), rng.uniform(*period), np.pi * rng.integers(2)
            u = (cols[inside] - x) * np.cos(ang) + (rows[inside] - y) * np.sin(ang)
            img[inside] = 0.35 + 0.15 * np.cos(2 * np.pi * u / per + ph)
    img = ndimage.gaussian_filter(img, 0.8) + rng.normal(0, 0.01, SHAPE_2)
    return np.clip(img, 0, 1).astype(np.float32), truth


def test_crowded_fringed_beads_found_by_their_outline(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the faces differ from bead to bead, a front bead ringed by touching neighbours
    and beads behind has no dark surround, and scores below the floor; its outline running
    all round it, clear of the beads found, makes it a bead (``Detector._add_outlined``).
    Measured: 144 of the 151 small beads found (105 without the rule), no false detection
    either way, every large bead found."""
    img, truth = _crowded_frame()
    det = Detector(D_S, D_L, SHAPE_2, appearance=_appearance())

    def found() -> tuple[int, int, int]:
        """Small and large beads found within 3 px, and detections 3 px or more from any."""
        f = det.detect(img)
        n = []
        for size, (y, x) in truth.items():
            s = f[f["size"] == size]
            n.append(int((cKDTree(np.c_[s.x_px, s.y_px]).query(np.c_[x, y])[0] < 3.0).sum()))
        every = np.concatenate([np.c_[x, y] for y, x in truth.values()])
        false = int((cKDTree(every).query(np.c_[f.x_px, f.y_px])[0] >= 3.0).sum())
        return n[1], n[0], false

    small, large, false = found()
    assert small >= 135 and large == truth["L"][0].size and false == 0
    monkeypatch.setattr(det, "_add_outlined", lambda img, large, small, faint: (large, small))
    small_before, _, false_before = found()
    assert small_before <= 112 and false_before == 0


def test_add_outlined_rules() -> None:
    """A faint candidate is added where its outline runs all round it and it overlaps no bead
    found, nor one added before it, more than front-layer beads do; a large one is added
    before the small ones inside it."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    discs = [(100.0, 60.0, D_S), (100.0, 160.0, D_S), (100.0, 200.0, D_S), (100.0, 400.0, D_L)]
    for y, x, d in discs:
        img[np.hypot(rows - y, cols - x) <= 0.5 * d] = 0.4
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    none = (np.zeros(0), np.zeros(0), np.zeros(0))
    accepted = (np.array([183.0]), np.array([100.0]), np.array([0.8]))  # (x, y, score)
    faint = {"S": (np.array([60.0, 160.0, 300.0, 400.0]), np.array([100.0] * 4),
                   np.array([0.45, 0.4, 0.35, 0.3])),
             "L": (np.array([400.0]), np.array([100.0]), np.array([0.4]))}
    large, small = det._add_outlined(img, none, accepted, faint)
    # the disc at 60 px: added; at 160 px: 23 px from the bead found at 183 px, within
    # (1 - 0.15) d_S of it; at 300 px: no outline (the gap); at 400 px: the large bead's
    # face, inside the large bead added first
    np.testing.assert_allclose(np.sort(small[0]), [60.0, 183.0], atol=0.5)
    np.testing.assert_allclose(large[0], [400.0], atol=0.5)
    # ... which is added where the bead found is 40 px away (at the disc at 200 px)
    far = (np.array([200.0]), np.array([100.0]), np.array([0.8]))
    _, small = det._add_outlined(img, none, far, faint)
    np.testing.assert_allclose(np.sort(small[0]), [60.0, 160.0, 200.0], atol=0.5)
    # a small bead found at the large one's centre is its fringes: the large one is added in
    # its place; one found 10 px off the centre stays, and keeps the large one out
    for x_s, n_large in ((401.0, 1), (410.0, 0)):
        at = (np.array([183.0, x_s]), np.array([100.0, 100.0]), np.array([0.8, 0.8]))
        large, small = det._add_outlined(img, none, at, faint)
        assert large[0].size == n_large and (x_s in small[0]) == (n_large == 0)
    # nothing faint: nothing added
    large, small = det._add_outlined(img, none, accepted, {})
    assert large[0].size == 0 and small[0].size == 1


def test_small_at_a_dim_large_disc_centre_gives_way(monkeypatch: pytest.MonkeyPatch) -> None:
    """A large disc of low fringe contrast, darker than the bright small discs touching it,
    whose one dark fringe rings its centre at the small radius, was reported as a small bead
    at its centre; its outline, a circle of the large radius shown all round but where the
    neighbours touch it, makes it the large bead (``Detector._large_at_small``). A small disc
    alone on the gap, with no large outline about it, and the neighbours stay small."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    rho = np.hypot(rows - 100.0, cols - 200.0)
    img[rho <= 0.5 * D_L] = 0.25
    img[(rho >= 13.0) & (rho <= 17.0)] = 0.12  # the dark fringe at the small radius
    # two bright neighbours touching it (each over one of the outline test's 8 sectors), and
    # a disc alone on the gap
    a = np.radians(22.5)
    xs = np.array([200.0, 200.0 - 45.0 * np.cos(a), 200.0 + 45.0 * np.cos(a), 450.0])
    ys = np.array([100.0, 100.0 - 45.0 * np.sin(a), 100.0 + 45.0 * np.sin(a), 100.0])
    for y, x in zip(ys[1:], xs[1:], strict=True):
        img[np.hypot(rows - y, cols - x) <= 0.5 * D_S] = 0.6
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    none = (np.zeros(0), np.zeros(0), np.zeros(0))
    small = (xs, ys, np.full(4, 0.8))
    large, small_out = det._add_outlined(img, none, small, {})
    np.testing.assert_allclose(large[0], [200.0], atol=1.0)
    np.testing.assert_allclose(large[1], [100.0], atol=1.0)
    np.testing.assert_allclose(np.sort(small_out[0]), np.sort(xs[1:]), atol=1.0)
    # without the rule the large disc stays a small bead
    monkeypatch.setattr(det, "_large_at_small", lambda img, small: none)
    large, small_out = det._add_outlined(img, none, small, {})
    assert large[0].size == 0 and small_out[0].size == 4


def test_front_disc_merged_with_one_behind(monkeypatch: pytest.MonkeyPatch) -> None:
    """A small bead found between a front disc and the dimmer disc 9 px behind it (the blob
    they make) is moved to a faint candidate at the front disc's centre, whose outline runs
    round more of it (``_SAME_BLOB``, ``_FRONT_SECTORS``); found at the front disc, it stays
    there, whatever faint candidate lies on the disc behind."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    img[np.hypot(rows - 100.0, cols - 209.0) <= 0.5 * D_S] = 0.25  # behind
    img[np.hypot(rows - 100.0, cols - 200.0) <= 0.5 * D_S] = 0.4  # in front
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    none = (np.zeros(0), np.zeros(0), np.zeros(0))

    def placed(x_found: float, x_faint: float) -> np.ndarray:
        found = (np.array([x_found]), np.array([100.0]), np.array([0.7]))
        faint = {"S": (np.array([x_faint]), np.array([100.0]), np.array([0.4]))}
        large, small = det._add_outlined(img, none, found, faint)
        assert large[0].size == 0 and small[0].size == 1
        return np.array([small[0][0], small[1][0]])

    np.testing.assert_allclose(placed(205.0, 200.0), [200.0, 100.0], atol=1.0)
    np.testing.assert_allclose(placed(200.0, 209.0), [200.0, 100.0], atol=0.01)
    # without the rule the bead stays on the blob
    monkeypatch.setattr(fringed_module, "_FRONT_SECTORS", 17)
    np.testing.assert_allclose(placed(205.0, 200.0), [205.0, 100.0], atol=0.01)


def test_dim_disc_found_by_its_outline(monkeypatch: pytest.MonkeyPatch) -> None:
    """A dim disc (a dark fringe over its face) whose response peaks below 0 is a candidate
    where its outline shows in 7 of 8 sectors (``Detector._dim_candidates``), and is added
    clear of the beads found; a negative peak in the gap ringed by three touching beads is
    none (the step at the small radius runs the other way there)."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    f = det._filters["S"]
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    img[np.hypot(rows - 100.0, cols - 150.0) <= 0.5 * D_S] = 0.1  # the dim disc
    ring = [(100.0 + 17.3 * np.sin(a), 400.0 + 17.3 * np.cos(a))
            for a in np.radians([90.0, 210.0, 330.0])]  # three touching beads about (100, 400)
    for y, x in ring:
        img[np.hypot(rows - y, cols - x) <= 0.5 * D_S] = 0.4
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    rs, cs = det.search_shape
    resp = np.full((rs, cs), -0.5, np.float32)  # the binned response: two negative peaks
    b = det.binning
    resp[100 // b, 150 // b] = -0.05
    resp[100 // b, 400 // b] = -0.05
    none = np.zeros(0, np.int64)
    x, y, _ = det._dim_candidates(img, resp, none, none, np.zeros(0), f, 0.15)
    assert x.size == 1 and abs(x[0] - 150.0) <= b and abs(y[0] - 100.0) <= b
    found = (np.array([x_ for _, x_ in ring]), np.array([y_ for y_, _ in ring]), np.full(3, 0.8))
    empty = (np.zeros(0), np.zeros(0), np.zeros(0))
    _, small = det._add_outlined(img, empty, found, {detector_module._DIM: (x, y, np.zeros(1))})
    assert small[0].size == 4 and np.hypot(small[0] - 150.0, small[1] - 100.0).min() < 1.0
    # asked of more sectors than there are, nothing
    monkeypatch.setattr(fringed_module, "_DIM_SECTORS", 9)
    assert det._dim_candidates(img, resp, none, none, np.zeros(0), f, 0.15)[0].size == 0


def test_weak_peaks_are_candidates_on_fringed_faces(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the faces differ from bead to bead, the candidates are the response's peaks
    above ``_TEXTURED_MIN_CONTRAST``, not ``min_contrast``: a bead's fringes correlate with
    the mean bead's by chance. With ``min_contrast`` 1.03 (above 70 % of the small beads'
    peaks, which are 0.85-1.18 here, and every large one's), the small beads are still
    found (the third found are enough to tell that their faces vary); without the rule, most
    are not."""
    img, truth = _two_size_frame()
    det = Detector(D_S, D_L, SHAPE_2, appearance=_appearance(), min_contrast=1.03)

    def recall() -> dict[str, float]:
        f = det.detect(img)
        out = {}
        for size, (y, x) in truth.items():
            s = f[f["size"] == size]
            d = cKDTree(np.c_[s.x_px, s.y_px]).query(np.c_[x, y])[0] if len(s) else np.inf
            out[size] = float(np.mean(d < 3.0))
        return out

    got = recall()
    monkeypatch.setattr(detector_module, "_TEXTURED_MIN_CONTRAST", 2.0)
    before = recall()
    assert got["S"] >= 0.97 and before["S"] < 0.5


def test_large_disc_read_as_lobes_found_on_its_silhouette(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    """A fringed large disc whose two bright lobes were found as small beads (12 px either
    side of its centre) is a large bead: its silhouette is a circle of the large radius with
    no gap inside (``Detector._large_on_silhouette``), and the lobes go. Two touching small
    discs and a small disc alone have no such circle (the large circle about them crosses the
    gap) and stay small; a large detection about the two touching ones, gap inside its circle,
    goes."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    rho = np.hypot(rows - 100.0, cols - 200.0)
    inside = rho <= 0.5 * D_L
    # fringes that leave a floor (0.25) well above the gap, brightest 12 px either side
    img[inside] = 0.35 + 0.1 * np.cos(2 * np.pi * np.abs(cols[inside] - 200.0) / 24.0 + np.pi)
    for x in (400.0, 430.0, 550.0):
        img[np.hypot(rows - 100.0, cols - x) <= 0.5 * D_S] = 0.4
    # more small discs, whose faces set the floor as a frame's many beads do
    row = np.arange(40.0, 640.0, 70.0)
    for x in row:
        img[np.hypot(rows - 170.0, cols - x) <= 0.5 * D_S] = 0.4
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    none = (np.zeros(0), np.zeros(0), np.zeros(0))
    xs = np.concatenate([[188.0, 212.0, 400.0, 430.0, 550.0], row])
    small = (xs, np.r_[np.full(5, 100.0), np.full(row.size, 170.0)], np.full(xs.size, 0.8))
    large, small_out = det._large_on_silhouette(img, none, small)
    assert large[0].size == 1
    np.testing.assert_allclose([large[0][0], large[1][0]], [200.0, 100.0], atol=0.3)
    np.testing.assert_allclose(np.sort(small_out[0]), np.sort(xs[2:]))
    # a large bead found already keeps the place
    found = (np.array([200.5]), np.array([100.0]), np.array([0.6]))
    large, small_out = det._large_on_silhouette(img, found, small)
    assert large[0].size == 1 and large[0][0] == 200.5 and small_out[0].size == xs.size
    # a large detection about the two touching small discs has gap inside its circle: no disc
    pair = (np.array([415.0]), np.array([100.0]), np.array([0.6]))
    large, small_out = det._large_on_silhouette(img, pair, small)
    np.testing.assert_allclose(large[0], [200.0], atol=0.3)
    _set_both(monkeypatch, "_SILHOUETTE_GAP_INSIDE", 1.0)
    large, _ = det._large_on_silhouette(img, pair, small)
    assert 415.0 in large[0]
    # asked of more rays than there are, nothing
    _set_both(monkeypatch, "_SILHOUETTE_GAP_INSIDE", 0.002)
    _set_both(monkeypatch, "_SILHOUETTE_RAYS", 73)
    large, small_out = det._large_on_silhouette(img, none, small)
    assert large[0].size == 0 and small_out[0].size == xs.size


def test_merged_detection_moves_to_the_front_disc(monkeypatch: pytest.MonkeyPatch) -> None:
    """A small bead found 10 px off a front disc, half-way to the disc behind it (20 px away),
    has gap inside the circle fitted from it (the waist between the two): it moves to the
    circle found from starts about it with the most rays on the gap and no gap inside, the
    front disc's (``Detector._small_on_silhouette``; to within 0.6 px: the re-centring on the
    silhouette follows); a bead found at a disc's centre stays put."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    img[np.hypot(rows - 100.0, cols - 220.0) <= 0.5 * D_S] = 0.3  # behind
    img[np.hypot(rows - 100.0, cols - 200.0) <= 0.5 * D_S] = 0.4  # in front
    # a front neighbour that hides the far side of the disc behind: the silhouette cannot
    # tell which of two overlapping discs is in front, the one showing more of its circle wins
    img[np.hypot(rows - 100.0, cols - 246.0) <= 0.5 * D_S] = 0.4
    img[np.hypot(rows - 100.0, cols - 400.0) <= 0.5 * D_S] = 0.4  # alone
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    none = (np.zeros(0), np.zeros(0), np.zeros(0))
    small = (np.array([210.0, 400.2]), np.array([100.0, 100.0]), np.array([0.7, 0.7]))
    x, y, _ = det._small_on_silhouette(img, none, small)
    np.testing.assert_allclose([x[0], y[0]], [200.0, 100.0], atol=0.6)
    assert (x[1], y[1]) == (400.2, 100.0)
    # without the rule the bead stays on the blob
    _set_both(monkeypatch, "_SILHOUETTE_GAP_INSIDE", 1.0)
    x, _, _ = det._small_on_silhouette(img, none, small)
    assert x[0] == 210.0


def test_detection_between_two_discs_moves_to_the_front_disc(monkeypatch: pytest.MonkeyPatch
                                                              ) -> None:
    """A small bead found 5 px off a front disc, towards the disc behind it (15 px away), with
    no gap inside its circle (so ``_small_on_silhouette`` leaves it), lies between two disc
    circles found on the silhouette: it moves to the near one whose rim is more seen, the front
    disc's (``Detector._small_between_discs``, then re-centred on the silhouette); a bead at a
    disc's centre, or at a lone disc, stays put."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    img[np.hypot(rows - 100.0, cols - 215.0) <= 0.5 * D_S] = 0.3  # behind
    img[np.hypot(rows - 100.0, cols - 200.0) <= 0.5 * D_S] = 0.4  # in front
    img[np.hypot(rows - 100.0, cols - 400.0) <= 0.5 * D_S] = 0.4  # alone
    # more small discs, whose faces set the floor as a frame's many beads do
    row = np.arange(40.0, 640.0, 70.0)
    for x in row:
        img[np.hypot(rows - 170.0, cols - x) <= 0.5 * D_S] = 0.4
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    none = (np.zeros(0), np.zeros(0), np.zeros(0))
    ys = np.r_[100.0, 100.0, np.full(row.size, 170.0)]
    small = (np.r_[205.0, 400.2, row], ys, np.full(ys.size, 0.7))
    assert det._small_on_silhouette(img, none, small)[0][0] == 205.0
    fitted: list[int] = []
    fit = circles._silhouette_circle

    def counted(smooth, levels, y_px, x_px, *args, **kwargs):  # type: ignore[no-untyped-def]
        fitted.append(np.size(y_px))
        return fit(smooth, levels, y_px, x_px, *args, **kwargs)

    _set_both(monkeypatch, "_silhouette_circle", counted)
    x, y, _ = det._small_between_discs(img, none, small)
    np.testing.assert_allclose([x[0], y[0]], [200.0, 100.0], atol=0.3)
    # the one detection whose rim is not seen all round is asked, from one ring of 8 starts
    # (the cost: thousands of circles a frame)
    assert fitted[:3] == [ys.size, ys.size, 8]
    np.testing.assert_allclose([x[1], y[1]], [400.2, 100.0])
    # a bead on the front disc stays there
    on = (np.r_[200.0, 400.2, row], ys, small[2])
    np.testing.assert_allclose(det._small_between_discs(img, none, on)[0][0], 200.0, atol=0.3)
    # without the rule the bead stays between the discs
    monkeypatch.setattr(fringed_module, "_BETWEEN_REACH_PX", 0.0)
    assert det._small_between_discs(img, none, small)[0][0] == 205.0


def test_faint_candidate_added_on_its_silhouette(monkeypatch: pytest.MonkeyPatch) -> None:
    """A faint small candidate 2 px off a disc that was not found is added at the disc's
    centre, its circle found on the silhouette (``Detector._add_on_silhouette``); one on the
    bare gap, and one 20 px from a bead found (overlapping it beyond a front layer's limit),
    are not."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    row = np.arange(40.0, 640.0, 70.0)
    for y, x in [(170.0, x) for x in row] + [(100.0, 300.0), (100.0, 420.0)]:
        img[np.hypot(rows - y, cols - x) <= 0.5 * D_S] = 0.4
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    none = (np.zeros(0), np.zeros(0), np.zeros(0))
    found = (np.r_[row, 420.0], np.r_[np.full(row.size, 170.0), 100.0], np.full(row.size + 1, 0.8))
    faint = {"S": (np.array([302.0, 550.0, 440.0]), np.array([101.0, 100.0, 100.0]),
                   np.array([0.3, 0.3, 0.3]))}
    x, y, _ = det._add_on_silhouette(img, none, found, faint)
    assert x.size == found[0].size + 1
    np.testing.assert_allclose([x[-1], y[-1]], [300.0, 100.0], atol=0.3)
    _set_both(monkeypatch, "_SILHOUETTE_RAYS", 73)
    assert det._add_on_silhouette(img, none, found, faint)[0].size == found[0].size


def test_disc_with_no_candidate_added_from_its_rim(monkeypatch: pytest.MonkeyPatch) -> None:
    """A disc with no faint candidate at all (its fringes match no template) is added at its
    centre from the votes of its rim against the gap (``circles._gap_rim_centres``); asking
    more votes than a rim has adds nothing, and the rim's centre is found where the disc is."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    row = np.arange(40.0, 640.0, 70.0)
    for y, x in [(170.0, x) for x in row] + [(100.0, 300.0)]:
        img[np.hypot(rows - y, cols - x) <= 0.5 * D_S] = 0.4
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    none = (np.zeros(0), np.zeros(0), np.zeros(0))
    found = (row, np.full(row.size, 170.0), np.full(row.size, 0.8))
    x, y, _ = det._add_on_silhouette(img, none, found, {})
    assert x.size == found[0].size + 1
    np.testing.assert_allclose([x[-1], y[-1]], [300.0, 100.0], atol=0.3)
    monkeypatch.setattr(circles, "_RIM_VOTES", 2.0)
    assert det._add_on_silhouette(img, none, found, {})[0].size == found[0].size


def test_circle_between_two_front_discs_goes_after_them(monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    """Two front discs 32 px apart, ringed by touching neighbours (few rays on the gap), and a
    disc behind them seen in the gap below, 24 px from each (more rays on the gap): all three
    are candidates of ``Detector._add_on_silhouette``. The one between overlaps both beyond a
    front layer's limit while they are compatible, so the two are added and it is not
    (``circles._between_two``); taken by its rays alone, it would be added and block both."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    img[np.hypot(rows - 118.0, cols - 216.0) <= 0.5 * D_S] = 0.3  # behind, drawn first
    front = ([(100.0, x) for x in (144.0, 172.0, 200.0, 232.0, 260.0, 288.0)]
             + [(73.0, x) for x in (158.0, 186.0, 214.0, 242.0, 270.0)]
             + [(126.0, 184.0), (126.0, 248.0)])
    row = [(170.0, x) for x in np.arange(40.0, 640.0, 70.0)]
    for y, x in front + row:
        img[np.hypot(rows - y, cols - x) <= 0.5 * D_S] = 0.4
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    none = (np.zeros(0), np.zeros(0), np.zeros(0))
    known = [p for p in front + row if p not in ((100.0, 200.0), (100.0, 232.0))]
    found = (np.array([p[1] for p in known]), np.array([p[0] for p in known]),
             np.full(len(known), 0.8))
    faint = {"S": (np.array([201.0, 233.0, 217.0]), np.array([101.0, 101.0, 119.0]),
                   np.full(3, 0.35))}

    def added() -> np.ndarray:
        x, y, _ = det._add_on_silhouette(img, none, found, faint)
        return np.c_[x[found[0].size:], y[found[0].size:]]

    new = added()
    assert new.shape[0] == 2
    np.testing.assert_allclose(new[np.argsort(new[:, 0])], [[200.0, 100.0], [232.0, 100.0]],
                               atol=0.5)
    monkeypatch.setattr(fringed_module, "_between_two",
                        lambda x_px, *args: np.zeros(x_px.size, bool))
    new = added()
    assert new.shape[0] == 1
    np.testing.assert_allclose(new[0], [216.0, 118.0], atol=1.0)


def test_large_detection_cut_by_the_border_with_gap_inside_goes() -> None:
    """A large detection centred 5 px below the top border, about two touching small discs and
    the gaps about them, has gap inside the part of its circle in the frame: it goes
    (``Detector._border_large_on_silhouette``); a large disc cut by the border (centre 10 px
    below it, its face all in) stays, and so do the large detections whole in the frame,
    which are ``Detector._large_on_silhouette``'s."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    img[np.hypot(rows - 10.0, cols - 200.0) <= 0.5 * D_L] = 0.35
    small_at = [(16.0, 380.0), (16.0, 410.0)] + [(170.0, x) for x in np.arange(40.0, 640.0, 70.0)]
    for y, x in small_at:
        img[np.hypot(rows - y, cols - x) <= 0.5 * D_S] = 0.4
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    small = (np.array([p[1] for p in small_at]), np.array([p[0] for p in small_at]),
             np.full(len(small_at), 0.8))
    large = (np.array([200.0, 395.0, 300.0]), np.array([10.0, 5.0, 100.0]), np.full(3, 0.6))
    x, y, _ = det._border_large_on_silhouette(img, large, small)
    np.testing.assert_array_equal(x, [200.0, 300.0])
    np.testing.assert_array_equal(y, [10.0, 100.0])


@pytest.mark.parametrize("step_deg", [45.0, 90.0])
def test_large_disc_found_from_its_rim_when_its_lobe_is_off_centre(
        monkeypatch: pytest.MonkeyPatch, step_deg: float) -> None:
    """A fringed large disc ringed by touching small discs, whose one lobe was found as a small
    bead 9 px off its centre: the circle fitted from the lobe does not reach the disc, but its
    rim against the gap points to its centre (``circles._gap_rim_centres`` at the large
    radius, starts of ``Detector._large_on_silhouette``): it is found there and the lobe goes;
    without those starts it is not found."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    inside = np.hypot(rows - 100.0, cols - 200.0) <= 0.5 * D_L
    img[inside] = 0.35 + 0.1 * np.cos(2 * np.pi * np.abs(cols[inside] - 209.0) / 24.0 + np.pi)
    ang = np.deg2rad(np.arange(0.0, 360.0, step_deg))
    ring = [(100.0 + 44.5 * np.sin(a), 200.0 + 44.5 * np.cos(a)) for a in ang]
    row = [(170.0, x) for x in np.arange(40.0, 640.0, 70.0)]
    for y, x in ring + row:
        img[np.hypot(rows - y, cols - x) <= 0.5 * D_S] = 0.4
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    pts = [(100.0, 209.0)] + ring + row
    small = (np.array([p[1] for p in pts]), np.array([p[0] for p in pts]),
             np.full(len(pts), 0.8))
    none = (np.zeros(0), np.zeros(0), np.zeros(0))
    large, small_out = det._large_on_silhouette(img, none, small)
    assert large[0].size == 1
    np.testing.assert_allclose([large[0][0], large[1][0]], [200.0, 100.0], atol=0.3)
    assert small_out[0].size == small[0].size - 1 and 209.0 not in small_out[0]
    monkeypatch.setattr(fringed_module, "_gap_rim_centres",
                        lambda *args: (np.zeros(0), np.zeros(0), np.zeros(0)))
    # (the lobe lies inside the face, so the starts about it reach the disc too)
    monkeypatch.setattr(fringed_module, "_lobe_starts", lambda *args: (np.zeros(0), np.zeros(0)))
    large, small_out = det._large_on_silhouette(img, none, small)
    assert large[0].size == 0 and small_out[0].size == small[0].size


def test_large_disc_found_from_starts_about_a_lobe_inside_its_face(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A fringed large disc whose one lobe was found as a small bead 7 px off its centre, its
    rim too little on the gap for the rim's votes (removed here): the lobe's small circle has
    none of its rim on the gap (it lies inside the face), so the large circles are also fitted
    from 3 and 6 px about it (``circles._lobe_starts``), and the disc is found there and the lobe
    goes; the small discs, their rims on the gap, give no starts; without the lobe's starts
    the fit from the lobe does not reach the disc. The same disc cut by the frame's border is
    not added from them (part of its circle is not seen)."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)

    def frame(cy: float, cx: float) -> np.ndarray:
        img = np.full(SHAPE, 0.05)
        inside = np.hypot(rows - cy, cols - cx) <= 0.5 * D_L
        img[inside] = 0.35 + 0.1 * np.cos(2 * np.pi * np.abs(cols[inside] - cx - 7.0) / 24.0
                                          + np.pi)
        for y, x in [(170.0, x) for x in np.arange(40.0, 640.0, 70.0)]:
            img[np.hypot(rows - y, cols - x) <= 0.5 * D_S] = 0.4
        return ndimage.gaussian_filter(img, 0.8).astype(np.float32)

    row = np.arange(40.0, 640.0, 70.0)
    monkeypatch.setattr(fringed_module, "_gap_rim_centres",
                        lambda *args: (np.zeros(0), np.zeros(0), np.zeros(0)))
    none = (np.zeros(0), np.zeros(0), np.zeros(0))
    for cy, cx, whole in ((100.0, 300.0, True), (100.0, 20.0, False)):
        img = frame(cy, cx)
        small = (np.r_[cx + 7.0, row], np.r_[cy, np.full(row.size, 170.0)],
                 np.full(row.size + 1, 0.8))
        smooth = circles._smoothed(img)
        levels = det._small_silhouette(img, small, smooth)[1]
        oy, ox = circles._lobe_starts(smooth, levels, small, 0.5 * D_S)
        # the lobe's only, 3 and 6 px from it in 8 directions
        np.testing.assert_allclose(np.hypot(oy - cy, ox - cx - 7.0), np.repeat([3.0, 6.0], 8))
        large, small_out = det._large_on_silhouette(img, none, small)
        if whole:
            assert large[0].size == 1
            np.testing.assert_allclose([large[0][0], large[1][0]], [cx, cy], atol=0.3)
            np.testing.assert_allclose(small_out[0], row)
        else:
            assert large[0].size == 0 and small_out[0].size == small[0].size
    img = frame(100.0, 300.0)
    small = (np.r_[307.0, row], np.r_[100.0, np.full(row.size, 170.0)],
             np.full(row.size + 1, 0.8))
    monkeypatch.setattr(fringed_module, "_lobe_starts", lambda *args: (np.zeros(0), np.zeros(0)))
    large, small_out = det._large_on_silhouette(img, none, small)
    assert large[0].size == 0 and small_out[0].size == small[0].size


def test_bead_on_a_merged_blob_makes_room_for_a_front_disc(monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    """A bead found on the blob of a front disc and the disc behind it, 6 px off the front
    disc, lies 24 px from a front neighbour not found (closer than front discs lie): the
    neighbour's circle on the silhouette is added, and the bead moves to its front disc's
    circle, clear of it (``circles._moved_aside``, in ``Detector._add_on_silhouette``);
    without the move the neighbour is not added and the bead stays."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    img[np.hypot(rows - 100.0, cols - 188.0) <= 0.5 * D_S] = 0.3  # behind, drawn first
    row = [(170.0, x) for x in np.arange(40.0, 640.0, 70.0)]
    for y, x in [(100.0, 200.0), (100.0, 170.0)] + row:
        img[np.hypot(rows - y, cols - x) <= 0.5 * D_S] = 0.4
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    none = (np.zeros(0), np.zeros(0), np.zeros(0))
    found = (np.r_[194.0, [p[1] for p in row]], np.r_[100.0, [p[0] for p in row]],
             np.full(len(row) + 1, 0.8))
    faint = {"S": (np.array([171.0]), np.array([101.0]), np.array([0.35]))}
    x, y, _ = det._add_on_silhouette(img, none, found, faint)
    assert x.size == found[0].size + 1
    np.testing.assert_allclose([x[-1], y[-1]], [170.0, 100.0], atol=0.5)
    np.testing.assert_allclose([x[0], y[0]], [200.0, 100.0], atol=0.5)
    np.testing.assert_array_equal(x[1:-1], found[0][1:])
    monkeypatch.setattr(fringed_module, "_moved_aside", lambda *args: None)
    x, y, _ = det._add_on_silhouette(img, none, found, faint)
    assert x.size == found[0].size and x[0] == 194.0


def test_front_disc_overlapping_a_bead_behind_it_is_added(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    """A front disc drawn over a disc behind it whose centre lies 18 px away (closer than a
    front layer allows), the one behind found and the front one not: the front disc's circle
    on the silhouette, fitted from a faint candidate 2 px off it, is added at its centre, and
    the bead behind stays (``Detector._add_overlapping``). The disc behind, where the front
    one was found, is not added: its arc inside the front disc is no edge, the front disc's
    is (``circles._in_front``). A candidate 10 px from a bead found (less than a radius) is
    not added, nor one beside two beads found that cover more than half of its disc; without
    each of the rule's limits it would be."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    # behind, drawn first and dimmer; then the discs in front
    behind = [(100.0, 218.0), (60.0, 408.0), (60.0, 432.0), (100.0, 530.0)]
    for y, x in behind:
        img[np.hypot(rows - y, cols - x) <= 0.5 * D_S] = 0.3
    row = [(170.0, x) for x in np.arange(40.0, 640.0, 70.0)]
    for y, x in [(100.0, 200.0), (73.0, 420.0), (100.0, 540.0)] + row:
        img[np.hypot(rows - y, cols - x) <= 0.5 * D_S] = 0.4
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    none = (np.zeros(0), np.zeros(0), np.zeros(0))

    def added(known: list[tuple[float, float]], faint_yx: list[tuple[float, float]]
              ) -> np.ndarray:
        found = (np.array([p[1] for p in known]), np.array([p[0] for p in known]),
                 np.full(len(known), 0.8))
        faint = {"S": (np.array([p[1] for p in faint_yx]), np.array([p[0] for p in faint_yx]),
                       np.full(len(faint_yx), 0.3))}
        x, y, _ = det._add_overlapping(img, none, found, faint)
        np.testing.assert_array_equal(x[:found[0].size], found[0])
        return np.c_[x[found[0].size:], y[found[0].size:]]

    # found: the discs behind and the row; faint: the three front discs, 1-2 px off
    front = [(101.0, 202.0), (74.0, 421.0), (101.0, 541.0)]
    new = added(behind + row, front)
    assert new.shape[0] == 1
    np.testing.assert_allclose(new[0], [200.0, 100.0], atol=0.5)
    # the front disc found, the one behind it a candidate: not added, but for the arc test
    assert added([(100.0, 200.0)] + row, [(101.0, 219.0)]).shape[0] == 0
    monkeypatch.setattr(circles, "_ARC_MARGIN", -np.inf)
    assert added([(100.0, 200.0)] + row, [(101.0, 219.0)]).shape[0] == 1
    monkeypatch.setattr(circles, "_ARC_MARGIN", 0.05)
    # a disc covered more than half by the beads found, or less than a radius from one: not
    monkeypatch.setattr(fringed_module, "_OVERLAP_COVERED", 1.0)
    new = added(behind + row, front)
    assert new.shape[0] == 2 and np.abs(new[:, 0] - 420.0).min() < 1.0
    monkeypatch.setattr(fringed_module, "_OVERLAP_APART", 0.2)
    assert np.abs(added(behind + row, front)[:, 0] - 540.0).min() < 1.0
    # and without the rule (no distance allowed) nothing is added
    monkeypatch.setattr(fringed_module, "_OVERLAP_APART", 0.85)
    assert added(behind + row, front).shape[0] == 0


def test_lens_fraction() -> None:
    """The lens of two equal discs, as a fraction of one: 1 at the same centre, 0.391 a radius
    apart (2 pi / 3 - sqrt(3) / 2 over pi), 0 touching and beyond; against a pixel count."""
    lens = circles._lens_fraction(np.array([0.0, 15.0, 30.0, 45.0]), 15.0)
    np.testing.assert_allclose(lens, [1.0, (2 * np.pi / 3 - np.sqrt(3) / 2) / np.pi, 0.0, 0.0],
                               atol=1e-12)
    g = (np.arange(-200, 200) + 0.5) / 10.0
    yy, xx = np.meshgrid(g, g, indexing="ij")
    a = np.hypot(yy, xx) <= 15.0
    b = np.hypot(yy, xx - 9.0) <= 15.0
    np.testing.assert_allclose(circles._lens_fraction(np.array([9.0]), 15.0),
                               (a & b).sum() / a.sum(), atol=2e-3)


def test_front_disc_ringed_by_its_neighbours_is_added(monkeypatch: pytest.MonkeyPatch) -> None:
    """A front disc ringed by six touching neighbours, discs behind filling four of the six
    gaps between them, shows its rim against the gap along 10 of 72 rays: too few for
    ``Detector._add_on_silhouette``, enough for ``Detector._add_ringed``, which adds it at its
    centre (its circle has no gap inside and clears every bead found). A disc cut by the top
    border (``_add_on_silhouette``'s, which adds it from its rim votes), and a candidate on the
    bare gap, are not added; asked of more rays than there are, nothing is."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    ang = np.deg2rad(np.arange(0.0, 360.0, 60.0))
    for a in ang[[0, 1, 4, 5]] + np.deg2rad(30.0):
        img[np.hypot(rows - 100.0 - 26.0 * np.sin(a), cols - 300.0 - 26.0 * np.cos(a))
            <= 0.5 * D_S] = 0.3  # behind, drawn first
    ring = [(100.0 + 30.0 * np.sin(a), 300.0 + 30.0 * np.cos(a)) for a in ang]
    row = [(175.0, x) for x in np.arange(40.0, 640.0, 70.0) if abs(x - 300.0) > 40.0]
    for y, x in [(100.0, 300.0), (8.0, 500.0)] + ring + row:
        img[np.hypot(rows - y, cols - x) <= 0.5 * D_S] = 0.4
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    none = (np.zeros(0), np.zeros(0), np.zeros(0))
    known = ring + row
    found = (np.array([p[1] for p in known]), np.array([p[0] for p in known]),
             np.full(len(known), 0.8))
    faint = {"S": (np.array([301.0, 501.0, 450.0]), np.array([101.0, 9.0, 60.0]),
                   np.full(3, 0.3))}
    x, y, _ = det._add_on_silhouette(img, none, found, faint)
    assert np.hypot(x - 300.0, y - 100.0).min() > 10.0
    x, y, _ = det._add_ringed(img, none, found, faint)
    np.testing.assert_array_equal(x[:found[0].size], found[0])
    assert x.size == found[0].size + 1
    np.testing.assert_allclose([x[-1], y[-1]], [300.0, 100.0], atol=0.6)
    monkeypatch.setattr(fringed_module, "_RINGED_RAYS", 73)
    assert det._add_ringed(img, none, found, faint)[0].size == found[0].size


def test_large_disc_ringed_by_touching_discs_found_by_its_two_lobes() -> None:
    """A fringed large disc ringed by 12 touching small discs shows 12 rays on the gap, fewer
    than the large rules ask (``_SILHOUETTE_RAYS``): neither ``_large_on_silhouette`` nor
    ``_large_in_faces`` finds it. Its two bright lobes were found as small beads, 12 px either
    side of its centre: ``_large_of_lobes`` (``unclaimed.LOBED_LARGE_RAYS`` rays where two
    small detections or more lie inside) finds it and drops them; with one lobe found, not."""
    det = Detector(D_S, D_L, SHAPE, appearance=_appearance())
    rows, cols = np.mgrid[0:SHAPE[0], 0:SHAPE[1]].astype(float)
    img = np.full(SHAPE, 0.05)
    inside = np.hypot(rows - 100.0, cols - 200.0) <= 0.5 * D_L
    img[inside] = 0.35 + 0.1 * np.cos(2 * np.pi * np.abs(cols[inside] - 200.0) / 24.0 + np.pi)
    ang = np.deg2rad(np.arange(0.0, 360.0, 30.0))
    ring = [(100.0 + 44.5 * np.sin(a), 200.0 + 44.5 * np.cos(a)) for a in ang]
    row = [(170.0, x) for x in np.arange(40.0, 640.0, 70.0)]
    for y, x in ring + row:
        img[np.hypot(rows - y, cols - x) <= 0.5 * D_S] = 0.4
    img = ndimage.gaussian_filter(img, 0.8).astype(np.float32)
    none = (np.zeros(0), np.zeros(0), np.zeros(0))

    def found(lobes: list[tuple[float, float]]):
        pts = lobes + ring + row
        small = (np.array([p[1] for p in pts]), np.array([p[0] for p in pts]),
                 np.full(len(pts), 0.8))
        large, small = det._large_on_silhouette(img, none, small)
        large, small = det._large_in_faces(img, large, small)
        assert large[0].size == 0 and small[0].size == len(pts)
        return det._large_of_lobes(img, large, small)

    large, small = found([(100.0, 188.0), (100.0, 212.0)])
    assert large[0].size == 1
    np.testing.assert_allclose([large[0][0], large[1][0]], [200.0, 100.0], atol=0.3)
    assert small[0].size == len(ring) + len(row)
    assert 188.0 not in small[0] and 212.0 not in small[0]
    large, small = found([(100.0, 188.0)])
    assert large[0].size == 0 and small[0].size == 1 + len(ring) + len(row)
