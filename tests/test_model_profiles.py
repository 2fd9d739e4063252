"""Shear profiles: values, shear rates against finite differences, cumulative rates, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from shearseg import InputError
from shearseg.model import ExponentialProfile, LinearProfile, MeasuredProfile

PAPER = dict(u0=0.866, lam=0.205, c=0.134)


def _central_difference(f, z, h=1e-6):
    return (f(z + h) - f(z - h)) / (2 * h)


@pytest.mark.parametrize("prof", [ExponentialProfile(**PAPER), LinearProfile(0.7, 0.3),
                                  ExponentialProfile(2.0, 3.0, -1.0)])
def test_shear_rate_is_abs_derivative_of_u(prof):
    z = np.linspace(0.01, 0.99, 37)
    assert_allclose(prof.shear_rate(z), np.abs(_central_difference(prof.u, z)), rtol=1e-7)


def test_paper_profile_is_scaled_to_unit_plate_velocity():
    assert float(ExponentialProfile(**PAPER).u(0.0)) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("prof", [ExponentialProfile(**PAPER), LinearProfile(0.7, 0.3)])
def test_q_and_cumulative_q(prof):
    s = 0.023
    z = np.linspace(0, 1, 2001)
    q = prof.q(z, s)
    assert_allclose(q, s * prof.shear_rate(z), rtol=1e-15)
    # Q is the integral of q: compare with a fine trapezoid rule (error ~ h^2 q'' ~ 1e-6 relative)
    trap = np.concatenate([[0.0], np.cumsum(0.5 * (q[1:] + q[:-1]) * np.diff(z))])
    assert_allclose(prof.Q(z, s), trap, rtol=1e-5, atol=1e-12)


def test_measured_profile_reproduces_exponential_shear_rate():
    exp = ExponentialProfile(**PAPER)
    z = np.linspace(0, 1, 201)
    meas = MeasuredProfile(z, exp.u(z))
    zz = np.linspace(0.05, 0.95, 50)
    # PCHIP on h = 0.005: derivative error ~ h^2 u''' / 6 relative to u' ~ 1e-4
    assert_allclose(meas.shear_rate(zz), exp.shear_rate(zz), rtol=2e-3)
    assert_allclose(meas.Q(zz, 1.0), exp.Q(zz, 1.0), rtol=2e-3)
    assert "201 samples" in repr(meas)


def test_measured_profile_extends_end_shear_rate():
    z = np.linspace(0.2, 0.8, 7)
    meas = MeasuredProfile(z, 3.0 - 2.0 * z)
    assert_allclose(meas.shear_rate([0.0, 0.5, 1.0]), 2.0, rtol=1e-12)


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(u0=0.866, lam=0.0), "lam = 0.0: must be positive"),
    (dict(u0=0.866, lam=-0.2), "lam = -0.2: must be positive"),
    (dict(u0=float("nan"), lam=0.2), "u0 = nan: expected a finite number"),
    (dict(u0=0.8, lam=0.2, c=float("inf")), "c = inf: expected a finite number"),
])
def test_exponential_bad_parameters(kwargs, match):
    with pytest.raises(InputError, match=match):
        ExponentialProfile(**kwargs)


def test_linear_bad_parameters():
    with pytest.raises(InputError, match="u0 = -1.0: must be positive"):
        LinearProfile(-1.0)


def test_q_rejects_bad_s():
    with pytest.raises(InputError, match="s = 0: must be positive"):
        ExponentialProfile().q(0.5, 0)
    with pytest.raises(InputError, match="s = nan"):
        LinearProfile().q(0.5, float("nan"))


@pytest.mark.parametrize(("z", "u", "match"), [
    ([0, 0.5, 1], [1, np.nan, 0], r"u\[1\] = nan: expected finite"),
    ([0, np.nan, 1], [1, 0.5, 0], r"z\[1\] = nan"),
    ([0, 0.7, 0.5, 1], [1, 0.6, 0.5, 0], r"z\[1\] = 0.7, z\[2\] = 0.5 \(unsorted\)"),
    ([0, 0.5, 0.5, 1], [1, 0.6, 0.5, 0], r"\(repeated\)"),
    ([0, 1], [1, 0], "expected at least 3"),
    ([0, 0.5, 1], [1, 0], "the same number"),
    ([0, 0.5, 1], [1, 1, 1], "u is constant"),
])
def test_measured_profile_bad_samples(z, u, match):
    with pytest.raises(InputError, match=match):
        MeasuredProfile(z, u)
