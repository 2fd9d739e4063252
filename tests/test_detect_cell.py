"""Where the packing ends in a frame (``shearseg.imaging.detect.cell``): the plate, walls."""

from __future__ import annotations

import numpy as np
import pytest

from shearseg.imaging.detect.cell import PackingBounds, inside_packing, packing_bounds
from shearseg.imaging.synth import SyntheticExperiment


@pytest.fixture(scope="module")
def frame():
    exp = SyntheticExperiment(n_frames=1, seed=3)
    return exp, np.asarray(exp[0], np.float32)


def test_a_frame_full_of_beads_has_no_bounds(frame):
    exp, img = frame
    assert packing_bounds(img, exp.d_small_px) == PackingBounds()


@pytest.mark.parametrize("side", ["top", "bottom", "left", "right"])
@pytest.mark.parametrize("level", [0.05, 0.5, 0.95])
def test_a_plate_or_wall_is_found_where_it_begins(frame, side, level):
    exp, img = frame
    rng = np.random.default_rng(4)
    rows, cols = img.shape
    width = int(1.5 * exp.d_small_px)
    out = img.copy()
    if side == "top":
        out[:width], line = level, width - 0.5
    elif side == "bottom":
        out[rows - width:], line = level, rows - width - 0.5
    elif side == "left":
        out[:, :width], line = level, width - 0.5
    else:
        out[:, cols - width:], line = level, cols - width - 0.5
    out = out + rng.normal(0, 0.03, out.shape).astype(np.float32)
    b = packing_bounds(out, exp.d_small_px)
    found = b.to_dict()
    assert abs(found[f"{side}_px"] - line) <= 0.25 * exp.d_small_px, b
    assert [k for k, v in found.items() if v is not None] == [f"{side}_px"], b
    assert side in b.report()


def test_a_cap_behind_the_plate_is_dropped_and_a_bead_on_it_kept():
    b = PackingBounds(bottom=370.0)
    d_s = 30.0
    y = np.array([355.0, 364.0, 368.0, 375.0, 200.0])  # touching the plate, caps, far above
    ok = inside_packing(y, np.full(5, 100.0), b, d_s)
    np.testing.assert_array_equal(ok, [True, False, False, False, True])
    assert inside_packing(y, np.zeros(5), PackingBounds(), d_s).all()


def test_a_band_narrower_than_half_a_bead_is_not_a_plate(frame):
    exp, img = frame
    out = img.copy()
    out[:int(0.3 * exp.d_small_px)] = 0.5
    assert packing_bounds(out, exp.d_small_px).top is None


def test_a_few_beads_on_a_plain_background_have_no_plate():
    # most rows and columns are the plain background: that is not a packing with a plate
    from shearseg.imaging.synth import render_frame

    img = render_frame([40.0, 110.0], [40.0, 50.0], [15.0, 30.0], (100, 160), noise=0.0)
    assert packing_bounds(img, 30.0) == PackingBounds()


@pytest.mark.parametrize(("k", "sigma"), [(6, 0.75), (2, 0.5), (3, 1.3), (5, 2.7)])
def test_the_compiled_smoothed_gradient_is_the_scipy_one_bit_for_bit(frame, k, sigma):
    from shearseg.imaging.detect._cell_kernels import (
        gaussian_weights,
        smoothed_gradient,
        smoothed_gradient_py,
    )

    exp, img = frame
    rng = np.random.default_rng(5)
    for a in (img, rng.random((53, 61)).astype(np.float32), img[7:300, 3:401]):
        g, g_t, finite = smoothed_gradient(a, k, gaussian_weights(sigma))
        ref = smoothed_gradient_py(a, k, sigma)
        assert finite and g.dtype == ref.dtype == np.float32
        np.testing.assert_array_equal(g, ref)
        np.testing.assert_array_equal(g_t, ref.T)
    bad = img.copy()
    bad[0, 0] = np.nan  # a subsampled pixel: the reference takes over
    assert not smoothed_gradient(bad, k, gaussian_weights(sigma))[2]
    assert packing_bounds(bad, exp.d_small_px) == PackingBounds()
