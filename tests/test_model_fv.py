"""Finite-volume solver: kernel against reference, convergence, invariants, diffusion."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from shearseg import InputError
from shearseg.model import (
    ExactSolution,
    ExponentialProfile,
    LinearProfile,
    MeasuredProfile,
    diffusive_steady_state,
    linear_decay_rate,
    measured_decay_rate,
    solve_fv,
)
from shearseg.model.fv import (
    LIMITERS,
    godunov_flux,
    rhs_numba,
    rhs_reference,
    step_initial,
    travel_times,
)

PAPER = ExponentialProfile(0.866, 0.205, 0.134)
EPS = np.finfo(float).eps


def _order(n, err):
    return np.log(err[:-1] / err[1:]) / np.log(n[1:] / n[:-1])


# --- the flux and the kernel ---------------------------------------------------------------
def test_godunov_flux_is_the_exact_riemann_flux(rng):
    # Godunov's flux is min of f over [a, b] if a <= b, max over [b, a] otherwise
    a, b = rng.uniform(0, 1, 500), rng.uniform(0, 1, 500)
    grid = np.linspace(0, 1, 20001)
    f = grid * (grid - 1)
    brute = np.array([f[(grid >= min(x, y)) & (grid <= max(x, y))].min() if x <= y else
                      f[(grid >= y) & (grid <= x)].max() for x, y in zip(a, b, strict=True)])
    endpoints = np.where(a <= b, np.minimum(a * (a - 1), b * (b - 1)), brute)
    brute = np.minimum(brute, endpoints)  # the grid misses the exact end points by <= 5e-5
    assert_allclose(godunov_flux(a, b), brute, atol=1e-4)
    assert godunov_flux(0.0, 1.0) == -0.25 and godunov_flux(1.0, 0.0) == 0.0


@pytest.mark.parametrize("limiter", list(LIMITERS))
def test_compiled_rhs_matches_reference(limiter, rng):
    for n in (10, 37, 200):
        phi = rng.uniform(0, 1, n)
        phi[rng.uniform(size=n) < 0.2] = 1.0          # flat pieces exercise the limiter
        q = rng.uniform(0.1, 5.0, n + 1)
        out = np.empty(n)
        for d in (0.0, 0.013):
            rhs_numba(phi, q, 1.0 / n, d, LIMITERS[limiter], out)
            ref = rhs_reference(phi, q, 1.0 / n, d, limiter)
            assert_allclose(out, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


@pytest.mark.parametrize("limiter", ["mc", "superbee", "none"])
def test_compiled_solver_matches_numpy_engine(limiter):
    kw = dict(s=1.0, z0=0.4, times=[0.1, 0.7, 2.0], cells=40, diffusion=0.002,
              limiter=limiter, t_unit="1")
    fast = solve_fv(PAPER, engine="numba", **kw)
    slow = solve_fv(PAPER, engine="numpy", **kw)
    assert fast.diagnostics["steps"] == slow.diagnostics["steps"]
    assert_allclose(fast.phi, slow.phi, rtol=1e-12, atol=1e-13)


# --- convergence -----------------------------------------------------------------------------
def test_converges_to_exact_solution_of_the_paper_problem():
    ex = ExactSolution(PAPER, s=1.0, z0=0.5, t_unit="1")
    times = [0.3, 3.0, 10.0]
    cells = np.array([100, 200, 400, 800])
    err = np.array([np.abs(solve_fv(PAPER, 1.0, 0.5, times, int(n), t_unit="1").phi
                           - ex.cell_averages(times, int(n))).mean(axis=1) for n in cells])
    order = _order(cells, err)
    # shocks and fan-edge kinks limit L1 convergence to first order; require it everywhere
    assert np.all(order > 0.8), order
    assert np.all(err[-1] <= 1.5e-4), err[-1]        # the goal at N = 800


def _burgers_exact(phi0, q, t, z):
    """Constant q: phi is constant on characteristics z = y + q t (2 phi0(y) - 1)."""
    lo, hi = np.full(z.shape, -1.0), np.full(z.shape, 2.0)
    for _ in range(80):  # bisection on the monotone foot-point map (no wave breaking)
        mid = 0.5 * (lo + hi)
        right = mid + q * t * (2 * phi0(mid) - 1) > z
        hi, lo = np.where(right, mid, hi), np.where(right, lo, mid)
    return phi0(0.5 * (lo + hi))


def test_second_order_on_a_smooth_solution():
    phi0 = lambda z: 0.5 * (1 + np.tanh((z - 0.5) / 0.1))  # noqa: E731  monotone: no shocks
    q, t = 1.0, 0.2
    x, w = np.polynomial.legendre.leggauss(5)
    cells = np.array([50, 100, 200, 400])
    err = []
    for n in cells:
        n = int(n)
        faces = np.linspace(0, 1, n + 1)
        zq = 0.5 * (faces[:-1] + faces[1:])[:, None] + 0.5 / n * x
        init = 0.5 * (phi0(zq) * w).sum(axis=1)
        exact = 0.5 * (_burgers_exact(phi0, q, t, zq) * w).sum(axis=1)
        sol = solve_fv(LinearProfile(q), 1.0, times=[t], cells=n, initial=init, t_unit="1")
        # the exact solution is for the open line: leave out the walls, where the tiny tails
        # of tanh pile up (that disturbance stays at the walls: it moves with speed ~ q phi)
        inner = (sol.z > 0.15) & (sol.z < 0.85)
        err.append(np.abs(sol.phi[0] - exact)[inner].mean())
    order = _order(cells, np.array(err))
    assert np.all(order > 1.9), order


def test_final_time_detected_from_the_profile_converges():
    ex = ExactSolution(PAPER, s=1.0, t_unit="1")
    errs = [abs(solve_fv(PAPER, 1.0, times=[18.0], cells=n, t_unit="1").events["tf"] - ex.tf)
            for n in (100, 400)]
    assert errs[1] < errs[0] / 2 and errs[1] < 0.05 * ex.tf


def test_events_t0_t1_from_edge_travel_times():
    ex = ExactSolution(PAPER, s=0.023, z0=0.3)
    assert_allclose(travel_times(PAPER, 0.023, 0.3), (ex.t0, ex.t1), rtol=1e-10)


# --- invariants ------------------------------------------------------------------------------
@given(lam=st.floats(0.1, 3.0), z0=st.floats(0.05, 0.95), s=st.floats(0.01, 50.0),
       frac=st.floats(0.05, 1.5), limiter=st.sampled_from(sorted(LIMITERS)),
       diffusion=st.sampled_from([0.0, 0.0, 1e-3]))
def test_bounds_and_mass_over_random_parameters(lam, z0, s, frac, limiter, diffusion):
    prof = ExponentialProfile(1.0, lam, 0.0)
    t_end = frac * ExactSolution(prof, s, z0).tf
    sol = solve_fv(prof, s, z0, times=[0.3 * t_end, t_end], cells=60, limiter=limiter,
                   diffusion=diffusion * s)
    assert sol.phi.min() >= 0.0 and sol.phi.max() <= 1.0
    # round-off only: every step changes the sum by a few ulps at most
    assert sol.diagnostics["mass_error"] <= 20 * EPS * max(sol.diagnostics["steps"], 1)


@given(seed=st.integers(0, 2**31 - 1), limiter=st.sampled_from(sorted(LIMITERS)))
def test_bounds_and_mass_for_random_initial_profiles(seed, limiter):
    r = np.random.default_rng(seed)
    init = r.uniform(0, 1, 50) * (r.uniform(size=50) < 0.8)
    sol = solve_fv(PAPER, 1.0, times=[0.05, 0.5, 3.0], cells=50, initial=init,
                   limiter=limiter, t_unit="1")
    assert sol.phi.min() >= 0.0 and sol.phi.max() <= 1.0
    assert_allclose(sol.mass, init.mean(), atol=20 * EPS * sol.diagnostics["steps"])


@pytest.mark.parametrize("value", [0.0, 1.0])
def test_pure_states_are_exact_steady_states(value):
    sol = solve_fv(PAPER, 1.0, times=[2.0], cells=30, initial=np.full(30, value))
    assert np.all(sol.phi == value)


def test_rate_scaling_symmetry():
    a = solve_fv(PAPER, 2.0, times=[1.0, 4.0, 10.0], cells=80, t_unit="1")
    b = solve_fv(PAPER, 1.0, times=[2.0, 8.0, 20.0], cells=80, t_unit="1")
    assert_allclose(a.phi, b.phi, atol=1e-12)
    assert a.events["tf"] == pytest.approx(b.events["tf"] / 2, rel=1e-9)


def test_measured_profile_matches_its_analytic_twin():
    z = np.linspace(0, 1, 41)
    meas = MeasuredProfile(z, PAPER.u(z), name="sampled exponential")
    a = solve_fv(meas, 1.0, times=[3.0], cells=200, t_unit="1")
    b = solve_fv(PAPER, 1.0, times=[3.0], cells=200, t_unit="1")
    # PCHIP of 41 samples: q differs by ~1e-3 relative; the solutions by a few 1e-4 in L1
    assert np.abs(a.phi - b.phi).mean() < 2e-3
    assert a.params["profile"] == "measured"


# --- diffusion -------------------------------------------------------------------------------
def test_diffusive_steady_state_solves_the_flux_balance():
    d = 0.02
    ss = diffusive_steady_state(PAPER, 1.0, d, mass=0.5)
    z = np.linspace(0.0, 1.0, 2001)
    phi = ss.phi(z)
    dphi = np.gradient(phi, z)
    # zero total flux: D phi_z = q phi (phi - 1) (second-order differences, h = 5e-4)
    assert_allclose(d * dphi[1:-1], (PAPER.q(z, 1.0) * phi * (phi - 1))[1:-1], atol=1e-5)
    assert ss.cell_averages(400).mean() == pytest.approx(0.5, abs=1e-13)


def test_linear_steady_state_closed_form():
    # constant q: phi = 1 / (1 + exp(q (z - 1/2) / D)) for mass 1/2, by symmetry
    ss = diffusive_steady_state(LinearProfile(2.0), 1.0, 0.1, 0.5)
    z = np.linspace(0, 1, 11)
    assert_allclose(ss.phi(z), 1 / (1 + np.exp(2.0 * (z - 0.5) / 0.1)), atol=1e-13)


def test_fv_approaches_the_analytic_steady_state_exponentially():
    d = 0.02
    ss = diffusive_steady_state(PAPER, 1.0, d, mass=0.5)
    rate = linear_decay_rate(ss, cells=2000)
    times = np.linspace(0.0, 50.0, 201)
    errs = []
    for n in (64, 128):
        sol = solve_fv(PAPER, 1.0, times=times, cells=n, diffusion=d, t_unit="1")
        errs.append(np.abs(sol.phi[-1] - ss.cell_averages(n)).mean())
        fit = measured_decay_rate(sol)
        assert fit.rate == pytest.approx(rate, rel=0.01)   # slowest linear mode
        assert np.isnan(sol.events["tf"])                  # never sharply segregated
    assert 1.8 < np.log2(errs[0] / errs[1]) < 2.3          # second order steady state
    assert errs[1] < 1e-4


# --- bad input -------------------------------------------------------------------------------
@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(cells=5), "cells = 5: expected an integer >= 10"),
    (dict(cells=100.0), "cells = 100.0: expected an integer"),
    (dict(diffusion=-1.0), "diffusion = -1.0: must be >= 0"),
    (dict(diffusion=float("nan")), "diffusion = nan"),
    (dict(cfl=0.9), r"cfl = 0.9: must lie in \(0, 0.5\]"),
    (dict(limiter="koren"), "limiter = 'koren': expected one of"),
    (dict(engine="gpu"), "engine = 'gpu'"),
    (dict(s=-0.1), "s = -0.1: must be positive"),
    (dict(z0=1.0), r"z0 = 1.0: must lie in \(0, 1\)"),
    (dict(times=[1.0, float("nan")]), "times.*finite"),
    (dict(initial=np.zeros(7)), r"initial: has shape \(7,\); expected \(20,\)"),
    (dict(initial=np.full(20, 1.5)), "expected concentrations between 0 and 1"),
    (dict(initial=np.full(20, np.nan)), "initial: contains NaN"),
])
def test_bad_input(kwargs, match):
    base = dict(s=1.0, z0=0.5, times=[1.0], cells=20)
    base.update(kwargs)
    with pytest.raises(InputError, match=match):
        solve_fv(PAPER, **base)


def test_step_initial_has_exact_mass():
    for z0 in (0.5, 0.333, 0.9):
        assert step_initial(37, z0).mean() == pytest.approx(1 - z0, abs=1e-15)
