"""MUSCL-Hancock with local time stepping: kernel against reference, exact and manufactured
solutions with measured orders, mass and bounds."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from shearseg import InputError
from shearseg.model import ExactSolution, ExponentialProfile, FVSolver, ShearProfile
from shearseg.model import _kernels_lts as KL
from shearseg.model.solver import lts_levels

PAPER = ExponentialProfile(0.866, 0.205, 0.134)
DEM = ExponentialProfile(0.939, 0.323, 0.061)
EPS = np.finfo(float).eps
SCHEMES = ("hancock", "hancock-lts")


def _order(n, err):
    return np.log(err[:-1] / err[1:]) / np.log(np.asarray(n[1:]) / np.asarray(n[:-1]))


@dataclass(frozen=True)
class _SineShear(ShearProfile):
    """u = (1 - cos(pi z)) / pi: shear sin(pi z), zero at both walls (many levels)."""

    kind: str = "sine"

    def u(self, z):
        return (1 - np.cos(np.pi * np.asarray(z, dtype=float))) / np.pi

    def shear_rate(self, z):
        return np.sin(np.pi * np.asarray(z, dtype=float))


def _mms(z, t, d, amp=0.2):
    """phi = 1/2 + amp cos(pi z) cos t and its source for q = sin(pi z), diffusion d."""
    c = np.cos(np.pi * z)
    phi = 0.5 + amp * c * np.cos(t)
    phi_t = -amp * c * np.sin(t)
    phi_z = -amp * np.pi * np.sin(np.pi * z) * np.cos(t)
    phi_zz = -amp * np.pi**2 * c * np.cos(t)
    flux_z = np.pi * c * phi * (phi - 1) + np.sin(np.pi * z) * (2 * phi - 1) * phi_z
    return phi, phi_t + flux_z - d * phi_zz


# --- levels ---------------------------------------------------------------------------------
def test_levels_are_stable_and_change_by_one_at_most():
    for profile, n in ((PAPER, 800), (DEM, 300), (_SineShear(), 200)):
        fv = FVSolver(profile, n, scheme="hancock-lts", t_unit="1")
        lev = fv.level
        assert np.all(np.abs(np.diff(lev)) <= 1) and lev.min() == 0
        qw = fv.shear_face.copy()
        qw[0] = qw[-1] = 0.0
        rate = np.maximum(qw[:-1], qw[1:]) / fv.mesh.dz
        dt0 = fv._dt_max(fv.shear_face, 0.0)
        assert np.all(dt0 * 2.0**lev * rate <= 1.0 + 1e-12)       # every cell stable
    # the paper profile: q falls 131x, so 8 levels of equal height (lam ln 2 each)
    assert FVSolver(PAPER, 800, scheme="hancock-lts", t_unit="1").level.max() == 7
    assert lts_levels(np.array([0.0, 8.0, 4.0, 2.0, 1.0, 0.0]), np.full(5, 0.2),
                      max_level=1).tolist() == [0, 0, 1, 1, 1]


# --- kernel against reference --------------------------------------------------------------
@pytest.mark.parametrize(("scheme", "grading", "kappa", "diffusion", "limiter"), [
    ("hancock-lts", 0.0, 0.0, 0.0, "mc"), ("hancock-lts", 0.5, 0.4, 0.003, "superbee"),
    ("hancock-lts", -0.5, 0.9, 0.05, "vanleer"), ("hancock", 0.0, 0.0, 0.003, "minmod"),
    ("hancock-lts", 0.0, 0.2, 0.0, "none")])
def test_compiled_lts_matches_reference(scheme, grading, kappa, diffusion, limiter):
    # the paper profile: levels rise with z (the compiled loop's fast path); the sine shear:
    # levels high at both walls (the general path over runs of cells). With diffusion the
    # sine shear is left out: where q -> 0 at the walls Crank-Nicolson lands within round-off
    # of the bounds, so whether a step falls back to backward Euler depends on the solver's
    # rounding (Thomas or scipy), which is no test of the advection
    _compare(PAPER, scheme, grading, kappa, diffusion, limiter)
    if diffusion == 0:
        _compare(_SineShear(), scheme, grading, kappa, diffusion, limiter)


def _compare(profile, scheme, grading, kappa, diffusion, limiter):
    kw = dict(times=[0.1, 0.7, 2.0], z0=0.4)
    fast = FVSolver(profile, 40, grading=grading, scheme=scheme, limiter=limiter, t_unit="1")
    slow = FVSolver(profile, 40, grading=grading, scheme=scheme, limiter=limiter, t_unit="1",
                    engine="numpy")
    if profile is not PAPER and scheme == "hancock-lts" and limiter != "none":
        assert np.any(np.diff(fast.level) < 0)            # not monotone: the general path
    a = fast.solve(1.0, diffusion, kappa, **kw)
    b = slow.solve(1.0, diffusion, kappa, **kw)
    for key in ("steps", "fallbacks", "cell_steps", "levels"):
        assert a.diagnostics[key] == b.diagnostics[key]
    assert_allclose(a.phi, b.phi, rtol=1e-12, atol=1e-13)
    assert a.events["tf"] == pytest.approx(b.events["tf"], rel=1e-12, nan_ok=True)


# --- accuracy --------------------------------------------------------------------------------
@pytest.mark.parametrize(("scheme", "max_level", "diffusion"), [
    ("hancock", 0, 0.0), ("hancock", 0, 0.05), ("hancock-lts", 2, 0.0),
    ("hancock-lts", 2, 0.05), ("hancock-lts", 3, 0.0)])
def test_manufactured_solution_is_second_order(scheme, max_level, diffusion):
    x, w = np.polynomial.legendre.leggauss(5)
    cells = [25, 50, 100, 200]
    errs = []
    for n in cells:
        fv = FVSolver(_SineShear(), n, t_unit="1", scheme=scheme, max_level=max_level)
        assert int(fv.level.max()) >= min(max_level, 2)      # levels meet inside the layer
        m = fv.mesh
        zq = m.z[:, None] + 0.5 * m.dz[:, None] * x

        def avg(t, zq=zq):
            return 0.5 * (_mms(zq, t, diffusion)[0] * w).sum(axis=1)

        out, *_ = KL.run_lts_py(avg(0.0), fv.shear_face.copy(), m.dz, m.wl, m.wr, m.inv_h,
                                False, diffusion, "mc", 0.0, fv.level, np.array([1.0]),
                                fv._dt_max(fv.shear_face, diffusion), np.zeros(n), 0.0,
                                source=lambda z, t: _mms(z, t, diffusion)[1], z=m.z)
        errs.append(np.abs(out[0] - avg(1.0)).mean())
    order = _order(cells, np.array(errs))
    assert np.all(order > 1.85), (errs, order)


def test_lts_converges_to_the_exact_solution_of_the_paper_problem():
    exact = ExactSolution(PAPER, s=1.0, z0=0.5, t_unit="1")
    times = [0.3, 3.0, 10.0]
    cells = [100, 200, 400, 800]
    err = []
    for n in cells:
        sol = FVSolver(PAPER, n, scheme="hancock-lts", t_unit="1").solve(1.0, times=times)
        err.append(np.abs(sol.phi - exact.cell_averages(times, n)).mean(axis=1))
        assert sol.diagnostics["mass_error"] < 1e-13
    err = np.array(err)
    order = _order(cells, err)
    assert np.all(order > 0.8), order         # shocks and fan-edge kinks: first order in L1
    assert err[-1, 1] <= 1e-4                 # the accuracy at N = 800, t = 3


def test_local_and_global_steps_agree():
    times = [1.0, 5.0, 20.0]
    a = FVSolver(PAPER, 400, scheme="hancock", t_unit="1").solve(1.0, times=times)
    b = FVSolver(PAPER, 400, scheme="hancock-lts", t_unit="1").solve(1.0, times=times)
    c = FVSolver(PAPER, 400, scheme="ssprk52", t_unit="1").solve(1.0, times=times)
    assert np.abs(a.phi - b.phi).mean() < 2e-4
    assert np.abs(c.phi - b.phi).mean() < 2e-4
    assert np.isfinite(b.events["tf"])
    assert b.diagnostics["cell_steps"] < 0.35 * a.diagnostics["cell_steps"]   # the gain
    assert abs(b.events["tf"] - c.events["tf"]) < 0.05


# --- invariants -------------------------------------------------------------------------------
@settings(max_examples=30, deadline=None)
@given(kappa=st.floats(0.0, 0.95), diffusion=st.sampled_from([0.0, 1e-3, 0.02, 1.0]),
       grading=st.sampled_from([0.0, 0.5, -0.5]), z0=st.floats(0.1, 0.9),
       scheme=st.sampled_from(SCHEMES), limiter=st.sampled_from(["mc", "superbee", "none"]))
def test_bounds_and_mass(kappa, diffusion, grading, z0, scheme, limiter):
    fv = FVSolver(PAPER, 60, grading=grading, scheme=scheme, limiter=limiter, t_unit="1")
    sol = fv.solve(1.0, diffusion, kappa, [0.5, 4.0], z0=z0)
    assert sol.phi.min() >= 0.0 and sol.phi.max() <= 1.0
    assert sol.diagnostics["mass_error"] < 1e-13


@pytest.mark.parametrize("seed", range(4))
def test_bounds_for_random_initial_data_at_the_largest_courant_number(seed):
    # random data put the bound clamps to work (a smooth solution never reaches them)
    init = np.random.default_rng(seed).uniform(0, 1, 80)
    fv = FVSolver(_SineShear(), 80, scheme="hancock-lts", limiter="superbee", t_unit="1")
    sol = fv.solve(3.0, times=[0.05, 0.5, 2.0], initial=init)
    assert sol.phi.min() >= 0.0 and sol.phi.max() <= 1.0
    assert sol.diagnostics["mass_error"] < 1e-13


@pytest.mark.parametrize("value", [0.0, 1.0])
@pytest.mark.parametrize("scheme", SCHEMES)
def test_pure_states_are_exact_steady_states(value, scheme):
    sol = FVSolver(PAPER, 50, scheme=scheme, t_unit="1").solve(
        1.0, times=[2.0], initial=np.full(50, value))
    assert np.all(sol.phi == value)


def test_bad_lts_options():
    with pytest.raises(InputError, match="diffusion_scheme = 'explicit'"):
        FVSolver(PAPER, 50, scheme="hancock-lts", diffusion_scheme="explicit")
    with pytest.raises(InputError, match="max_level"):
        FVSolver(PAPER, 50, scheme="hancock-lts", max_level=-1)
    with pytest.raises(InputError, match="max_level = 30"):
        FVSolver(PAPER, 50, scheme="hancock-lts", max_level=30)


def test_stiff_diffusion_lowers_the_levels_and_stays_accurate():
    # the DEM case of the issue: D dt0 / dz^2 ~ 28 at N = 400, so the Strang step may not grow
    ref = FVSolver(DEM, 400, diffusion_scheme="explicit").solve(0.05, 0.01, times=[20.0, 100.0])
    fv = FVSolver(DEM, 400, scheme="hancock-lts")
    sol = fv.solve(0.05, 0.01, times=[20.0, 100.0])
    assert sol.diagnostics["levels"] == 1 < int(fv.level.max()) + 1
    assert np.abs(sol.phi - ref.phi).mean() < 3e-4       # 1.1e-2 with 16x Strang steps
    weak = fv.solve(0.05, 1e-6, times=[20.0])
    assert weak.diagnostics["levels"] == int(fv.level.max()) + 1
    assert weak.diagnostics["mass_error"] < 1e-13
