"""The estimate of the bead diameters where the large beads have textured faces.

A loaded photoelastic disc's fringes fail the bootstrap's plain test of an outline all round
(the grey level falls towards the outline inside the size's radius); the test on the bead's
own outline radius sees only its edge (:func:`_round_at_own_outline`).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from shearseg.imaging.detect import bootstrap as B
from shearseg.imaging.detect import estimate_diameters

R_PX = 30.0  # px
YY, XX = np.mgrid[0:120, 0:120].astype(float)


def _disc(texture: float, phase: float = 0.0, angle: float = 0.0, half: bool = False
          ) -> np.ndarray:
    """A bright disc of radius R_PX about (60, 60) px on black, its face striped (fringes 9 px
    apart at ``angle``, rad, and ``phase``, rad, contrast ``texture``), blurred 1 px; ``half``:
    only its left half."""
    u = XX * np.cos(angle) + YY * np.sin(angle)
    face = 0.6 + texture * np.sin(2 * np.pi * u / 9.0 + phase)
    inside = np.hypot(YY - 60, XX - 60) < R_PX
    if half:
        inside &= XX < 60
    return ndimage.gaussian_filter(np.where(inside, face, 0.0), 1.0)


def _tests(img: np.ndarray) -> tuple[bool, bool]:
    """(plain test at 0.7 / 0.85 of R_PX, test on the own outline radius) about the centre."""
    g = B._Gradient(img, 60)
    iy, ix = np.array([60]), np.array([60])
    sec = np.sum([g.strength_at(iy, ix, f * R_PX, sectors=8) for f in (0.7, 0.85)], axis=0)
    plain = bool(((sec > 0.25 * np.abs(sec).max(axis=1)[:, None]).sum(axis=1) >= 7)[0])
    r_out = B._outline_radii(g, iy, ix, 1.0, 0.5 * R_PX, R_PX)
    return plain, bool(B._round_at_own_outline(g, iy, ix, r_out, 1.0)[0])


def test_a_striped_face_fails_the_plain_test_but_not_the_own_outline_one():
    assert _tests(_disc(0.0)) == (True, True)  # a plain face passes both
    # fringes at 6 phases and 5 orientations: the plain test passes 10 of 30 (measured),
    # the one on the outline all
    res = np.array([_tests(_disc(0.35, phase, angle))
                    for phase in np.linspace(0, 2 * np.pi, 6, endpoint=False)
                    for angle in np.linspace(0, np.pi, 5, endpoint=False)])
    assert res[:, 0].sum() <= 15
    assert res[:, 1].all()


def test_the_own_outline_test_still_needs_an_outline_all_round():
    # half a disc (a bead cut by the frame, a straight edge): 4 of 8 sectors
    assert _tests(_disc(0.0, half=True))[1] is False
    assert _tests(_disc(0.35, 1.0, 0.3, half=True))[1] is False
    # a dark disc has no bright-inside outline
    g = B._Gradient(1.0 - _disc(0.0), 60)
    assert not B._round_at_own_outline(g, np.array([60]), np.array([60]),
                                       np.array([31.0]), 1.0)[0]


def test_one_size_of_plain_beads_gets_no_textured_large_size():
    # a hexagonal packing of one size: the textured test runs (one size found) and must not
    # invent a large size from the gaps or clusters (front beads never overlap)
    img = np.zeros((240, 360))
    yy, xx = np.mgrid[0:240, 0:360].astype(float)
    for row in range(-1, 12):
        for col in range(-1, 14):
            cy, cx = row * 30 * np.sqrt(3) / 2, col * 30 + 15 * (row % 2)
            img[np.hypot(yy - cy, xx - cx) < 14.0] = 1.0
    img = ndimage.gaussian_filter(img, 1.5) + 0.01 * np.random.default_rng(1).normal(size=img.shape)
    est = estimate_diameters(img)
    assert len(est.diameters_px) == 1, est.report()
    assert est.diameters_px[0] == pytest.approx(30.0, rel=0.03)


@pytest.mark.slow
def test_photoelastic_large_size_is_found():
    # render3d's photoelastic family at its own frame size (truth 30 / 60 px): the fringed
    # large discs were not found at all (one size, 30.1 px). Measured: 30.1 / 60.5 px
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from render3d import render_family

    img, _truth = next(iter(render_family("photoelastic", 1)))
    est = estimate_diameters(img)
    assert len(est.diameters_px) == 2, est.report()
    assert est.diameters_px[0] == pytest.approx(30.0, rel=0.03)
    assert est.diameters_px[1] == pytest.approx(60.0, rel=0.03)
    assert est.from_contacts == (True, True)
