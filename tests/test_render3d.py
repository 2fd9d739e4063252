"""The second renderer (benchmarks/render3d): geometry, occlusion, packing, determinism.

The renderer shares no code with shearseg.imaging.synth; these tests check that its truth is
the geometry it draws, so that scores against it mean what they say.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from render3d import (  # noqa: E402
    FAMILIES,
    RenderSettings,
    Scene,
    pack_spheres,
    render,
    render_family,
)

PLAIN = RenderSettings(look="backlit", background=1.0, absorb_per_px=np.inf, vignetting=0.0,
                       gradient=0.0, blur_sigma_px=0.0, noise_sigma=0.0, jpeg_quality=None,
                       supersample=4)


def _scene(c: list, r: list, size: list, shape: tuple[int, int]) -> Scene:
    return Scene(np.array(c, float), np.array(r, float), np.array(size), shape)


def _moments(dark: np.ndarray) -> tuple[float, float, float]:
    yy, xx = np.mgrid[0 : dark.shape[0], 0 : dark.shape[1]]
    m0 = dark.sum()
    return float((dark * xx).sum() / m0), float((dark * yy).sum() / m0), float(m0)


@pytest.mark.parametrize("blur", [0.0, 1.5])
@pytest.mark.parametrize(("x", "y", "r"), [(40.3, 37.65, 12.5), (33.0, 41.27, 21.0)])
def test_lone_sphere_is_a_disc_at_its_centre(x: float, y: float, r: float, blur: float) -> None:
    scene = _scene([[x, y, r]], [r], ["L"], (80, 80))
    img, truth = render(scene, PLAIN.replace(blur_sigma_px=blur))
    xc, yc, area = _moments(1.0 - img.astype(np.float64))
    assert xc == pytest.approx(x, abs=0.05) and yc == pytest.approx(y, abs=0.05)  # px
    # diameter from the area: 4 x 4 sub-samples per pixel, error well below 0.1 px
    assert 2 * np.sqrt(area / np.pi) == pytest.approx(2 * r, abs=0.1)
    assert len(truth) == 1 and truth.x_px[0] == x and truth.y_px[0] == y
    assert truth.visible[0] == pytest.approx(1.0) and not truth.behind[0] and not truth.edge[0]


def test_sphere_hidden_behind_another_is_not_in_the_truth() -> None:
    # a small sphere right behind a large one touching the window, and one behind but visible
    scene = _scene([[40.0, 40.0, 15.0], [40.0, 40.0, 38.0], [100.0, 40.0, 40.0]],
                  [15.0, 8.0, 8.0], ["L", "S", "S"], (80, 140))
    img, truth = render(scene, PLAIN)
    assert len(truth) == 2
    front = truth[truth.x_px == 40.0]
    assert len(front) == 1 and front["size"].iloc[0] == "L" and not front.behind.iloc[0]
    back = truth[truth.x_px == 100.0]
    assert back.behind.iloc[0] and back.visible.iloc[0] == pytest.approx(1.0)
    # the hidden sphere leaves no trace in the image: the disc is the large one's alone
    xc, yc, area = _moments(1.0 - img[:, :70].astype(np.float64))
    assert area == pytest.approx(np.pi * 15.0**2, rel=0.01)


def _lens_area(r1: float, r2: float, d: float) -> float:
    """Area of the intersection of two circles, px^2 (the exact formula)."""
    a1 = r1**2 * np.arccos((d * d + r1 * r1 - r2 * r2) / (2 * d * r1))
    a2 = r2**2 * np.arccos((d * d + r2 * r2 - r1 * r1) / (2 * d * r2))
    return float(a1 + a2 - 0.5 * np.sqrt((-d + r1 + r2) * (d + r1 - r2) * (d - r1 + r2)
                                         * (d + r1 + r2)))


# B behind the front layer is in the truth (optional) when more than 25 % of it is seen:
# d = 12 px: 59 % seen, d = 9 px: 41 %, d = 6 px: 22 % (exact lens areas)
@pytest.mark.parametrize(("d", "in_truth"), [(12.0, True), (9.0, True), (6.0, False)])
def test_visible_fraction_of_a_partly_hidden_sphere(d: float, in_truth: bool) -> None:
    # B (r = 10 px) behind A (r = 12 px), centres d apart in the image; C cut by the frame edge
    scene = _scene([[30.0, 30.0, 12.0], [30.0 + d, 30.0, 40.0], [2.0, 60.0, 10.0]],
                  [12.0, 10.0, 10.0], ["L", "S", "S"], (80, 80))
    _img, truth = render(scene, PLAIN)
    hidden = _lens_area(12.0, 10.0, d) / (np.pi * 10.0**2)
    b = truth[truth.x_px == 30.0 + d]
    assert len(b) == int(in_truth)  # the rule: more than MIN_VISIBLE_BEHIND of the disc seen
    if in_truth:
        assert b.visible.iloc[0] == pytest.approx(1 - hidden, abs=0.01)
        assert b.behind.iloc[0]
    c = truth[truth.x_px == 2.0]
    assert c.edge.iloc[0] and not c.behind.iloc[0]


def test_packing_has_no_overlap_and_a_front_layer_of_both_sizes() -> None:
    scene = pack_spheres((120, 240), 20.0, 40.0, 80.0, seed=3)
    assert scene.max_overlap_px() < 0.1  # px, relaxation tolerance 0.05 px
    z, r = scene.centres_px[:, 2], scene.radii_px
    assert np.all(z - r >= -1e-9) and np.all(z + r <= 80.0 + 1e-9)
    touching = np.isclose(z, r)
    assert set(scene.size[touching]) == {"S", "L"}
    again = pack_spheres((120, 240), 20.0, 40.0, 80.0, seed=3)
    np.testing.assert_array_equal(scene.centres_px, again.centres_px)


def test_two_touching_window_spheres_of_unequal_size_overlap_in_the_image() -> None:
    # the projected distance of two window-touching spheres is 2 sqrt(r1 r2) < r1 + r2
    scene = pack_spheres((100, 200), 20.0, 40.0, 40.0, seed=5, area_fraction=0.8)
    front = np.isclose(scene.centres_px[:, 2], scene.radii_px)
    c, r = scene.centres_px[front, :2], scene.radii_px[front]
    d = np.linalg.norm(c[:, None] - c[None], axis=2) + np.eye(len(r)) * 1e9
    assert np.all(d >= 2 * np.sqrt(r[:, None] * r[None]) - 0.1)


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_families_render_deterministically(name: str) -> None:
    (img, truth), = render_family(name, 1, shape=(120, 200))
    (img2, truth2), = render_family(name, 1, shape=(120, 200))
    assert img.dtype == np.float32 and img.shape == (120, 200)
    assert 0.0 <= img.min() and img.max() <= 1.0
    np.testing.assert_array_equal(img, img2)
    assert truth.equals(truth2)
    required = truth[~truth.behind & ~truth.edge]
    assert len(required) >= 5 and set(truth["size"]) <= {"S", "L"}
    if "overlapped" in truth:  # backlit shadows: every sphere in the frame is a row
        assert (truth.behind | (truth.visible > 0.5)).all()
    else:
        assert (truth.visible > np.where(truth.behind, 0.25, 0.5)).all()


def test_first_frame_offset_gives_the_later_packings_of_the_same_family() -> None:
    # validate_detect --first-packing: packings 10, 11 must be frames 10, 11 of the sequence,
    # not a new sequence that only looks unseen
    later = list(render_family("rings", 2, shape=(100, 160), first=1))
    whole = list(render_family("rings", 3, shape=(100, 160)))
    for (img, truth), (img2, truth2) in zip(later, whole[1:], strict=True):
        np.testing.assert_array_equal(img, img2)
        assert truth.equals(truth2)
    assert not np.array_equal(later[0][0], whole[0][0])


def test_overlapping_shadows_are_flagged_and_touching_ones_are_not() -> None:
    from render3d.raycast import MAX_OVERLAP

    # semi-transparent backlit spheres: A and B overlap by 40 % of d in projection (B behind
    # A), C touches A's shadow, D stands alone
    scene = _scene([[40.0, 40.0, 10.0], [52.0, 40.0, 35.0], [40.0, 60.0, 10.0],
                    [110.0, 40.0, 10.0]], [10.0] * 4, ["S"] * 4, (80, 140))
    img, truth = render(scene, RenderSettings(look="backlit", absorb_per_px=0.05, blur_sigma_px=0,
                                              noise_sigma=0, jpeg_quality=None))
    assert len(truth) == 4 and MAX_OVERLAP == 0.15
    over = dict(zip(zip(truth.x_px, truth.y_px, strict=True), truth.overlapped, strict=True))
    assert over[(40.0, 40.0)] and over[(52.0, 40.0)]
    assert not over[(40.0, 60.0)] and not over[(110.0, 40.0)]
    # B's shadow darkens A's where they overlap: both are seen
    assert img[40, 46] < img[40, 34] < img[40, 75]


def test_bad_look_is_refused() -> None:
    scene = _scene([[10.0, 10.0, 5.0]], [5.0], ["S"], (20, 20))
    with pytest.raises(ValueError, match="look"):
        render(scene, RenderSettings(look="shiny"))


def test_benchmark_scores_a_perfect_and_a_shifted_detector() -> None:
    import validate_detect as vd

    frames, truths = [], []
    for img, truth in render_family("backlit", 2, shape=(150, 300)):
        frames.append(img)
        truths.append(truth)
    case = vd.Case("backlit-small", frames, truths, 30.0, 60.0)
    by_id = {id(f): t for f, t in zip(frames, truths, strict=True)}

    def perfect(img: np.ndarray):
        t = by_id[id(img)]
        return t[["x_px", "y_px", "size"]]

    def shifted(img: np.ndarray):
        t = perfect(img).copy()
        t["x_px"] += 2.0  # px, within the 9 px tolerance
        return t

    res = vd.run_case(case, {"perfect": vd.per_frame(perfect), "shifted": vd.per_frame(shifted)})
    for s in ("S", "L"):
        p = res["perfect"]["_score"].sizes[s]  # type: ignore[attr-defined]
        assert p.n_truth > 0 and p.recall == 1.0 and p.precision == 1.0 and p.rms_px == 0.0
        q = res["shifted"]["_score"].sizes[s]  # type: ignore[attr-defined]
        assert q.recall == 1.0 and q.rms_px == pytest.approx(2.0)
    text = vd.table({"backlit-small": res})
    assert "perfect" in text and "1.0000" in text


def test_the_plate_hides_beads_and_flags_the_cut_ones() -> None:
    # frame 100 px high, plate over the bottom 20 px (y > 79.5): A under it, B cut, C clear
    scene = _scene([[20.0, 92.0, 8.0], [50.0, 76.0, 8.0], [80.0, 40.0, 8.0]], [8.0] * 3,
                   ["S"] * 3, (100, 100))
    _img, truth = render(scene, PLAIN.replace(plate_px=20.0, plate_level=0.5))
    assert sorted(truth.x_px) == [50.0, 80.0]
    b = truth[truth.x_px == 50.0]
    assert b.edge.iloc[0] and b.visible.iloc[0] < 1.0
    assert not truth[truth.x_px == 80.0].edge.iloc[0]


@pytest.mark.parametrize(("odd", "threefold", "symmetric"),
                         [(0.0, 0.0, True), (3.0, 0.0, False), (0.0, 1.5, False)])
def test_photoelastic_fringes_are_point_symmetric_only_without_odd_terms(
        odd: float, threefold: float, symmetric: bool) -> None:
    # the default photoelastic face is point symmetric about the disc's centre (a diametral
    # load); the odd and three-fold terms (photoelastic_contacts) must break that, or that
    # family would not test a detector that leans on the symmetry
    r, c = 20.0, 40.0
    s = RenderSettings(look="photoelastic", background=0.0, vignetting=0.0, gradient=0.0,
                       blur_sigma_px=0.0, noise_sigma=0.0, jpeg_quality=None, supersample=1,
                       fog_depth_px=1e9, fringe_odd=odd, fringe_threefold=threefold)
    resid = []
    for seed in range(8):
        img, _t = render(_scene([[c, c, r]], [r], ["L"], (81, 81)), s, seed=seed)
        face = img[int(c - 0.7 * r):int(c + 0.7 * r) + 1, int(c - 0.7 * r):int(c + 0.7 * r) + 1]
        resid.append(np.abs(face - face[::-1, ::-1]).mean() / max(face.std(), 1e-9))
    if symmetric:
        assert max(resid) < 1e-6
    else:  # b and c are drawn per disc from [0, max): most discs, not all, are far from it
        assert np.median(resid) > 0.1
