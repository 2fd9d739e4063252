"""Exact solution: the paper's numbers, closed forms, invariants, the constant-shear limit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from shearseg import InputError
from shearseg.model import (
    ExactSolution,
    ExponentialProfile,
    LinearProfile,
    MeasuredProfile,
    solve_exact,
)
from shearseg.model.exact import _ClosedFormShocks, _Geometry, _OdeShocks, fan_label, fan_phi

U0, LAM, C = 0.866, 0.205, 0.134
PAPER = ExponentialProfile(U0, LAM, C)


@pytest.fixture(scope="module")
def paper() -> ExactSolution:
    return ExactSolution(PAPER, s=1.0, z0=0.5, t_unit="1")


# --- the paper's statements --------------------------------------------------------------
def test_paper_final_time(paper):
    # "we set s = 16.2 s^-1 so that t_f = 1": the paper quotes 3 significant figures
    assert paper.tf == pytest.approx(16.2, abs=0.05)
    assert ExactSolution(PAPER, s=16.2).tf == pytest.approx(1.0, abs=0.05 / 16.2)
    # "s = 0.023 gives t_f ~ 700 s": 16.2 / 0.023 = 704
    assert ExactSolution(PAPER, s=0.023).tf == pytest.approx(700.0, rel=0.02)


@pytest.mark.parametrize("z0", [0.1, 0.5, 0.8])
@pytest.mark.parametrize("s", [1.0, 0.023])
def test_t0_t1_match_paper_closed_forms(z0, s):
    ex = ExactSolution(PAPER, s=s, z0=z0)
    q0 = s * U0 / LAM
    t0 = LAM / q0 * (np.exp(z0 / LAM) - 1.0)
    t1 = LAM / q0 * (np.exp(1.0 / LAM) - np.exp(z0 / LAM))
    assert ex.t0 == pytest.approx(t0, rel=1e-10)
    assert ex.t1 == pytest.approx(t1, rel=1e-10)


def test_t0_t1_by_integrating_the_edge_characteristics(paper):
    # the phi = 0 edge moves with dz/dt = -q(z), the phi = 1 edge with +q(z)
    def hit(target, sign):
        ev = lambda t, z: z[0] - target  # noqa: E731
        ev.terminal = True
        with np.errstate(under="ignore"):  # inside scipy's step control
            r = solve_ivp(lambda t, z: sign * PAPER.q(z, 1.0), (0, 100), [0.5], events=ev,
                          rtol=1e-12, atol=1e-14)
        return r.t_events[0][0]

    assert hit(0.0, -1.0) == pytest.approx(paper.t0, rel=1e-9)
    assert hit(1.0, +1.0) == pytest.approx(paper.t1, rel=1e-9)


# --- invariants of the weak solution -----------------------------------------------------
@pytest.mark.parametrize(("lam", "z0"),
                         [(0.205, 0.5), (0.1, 0.3), (0.12, 0.9), (0.6, 0.7), (3.0, 0.2)])
def test_mass_is_conserved_and_shocks_meet_at_one_minus_z0(lam, z0):
    ex = ExactSolution(ExponentialProfile(1.0, lam, 0.0), s=1.0, z0=z0, t_unit="1")
    times = np.concatenate([np.linspace(0, ex.tf, 23), [1.5 * ex.tf]])
    mass = ex.cell_averages(times, 50).mean(axis=1)
    assert_allclose(mass, 1.0 - z0, atol=1e-10)  # the shocks are where mass puts them
    assert float(ex.gamma0(ex.tf)) == pytest.approx(1.0 - z0, abs=1e-9)
    assert float(ex.gamma1(ex.tf * (1 - 1e-12))) == pytest.approx(1.0 - z0, abs=1e-6)


def test_integral_balance_across_a_shock(paper):
    # d/dt int_a^b phi dz = F(a) - F(b) with F = q phi (phi - 1), for an interval that a
    # shock crosses: checks the Rankine-Hugoniot speed, not only total mass
    a, b = 0.05, 0.45
    t, h = 4.0, 1e-4
    zz = np.linspace(a, b, 1)

    def content(tt):
        x, w = np.polynomial.legendre.leggauss(8)
        faces = np.linspace(a, b, 401)
        br = [float(paper.gamma0(tt))]
        nodes = np.union1d(faces, [v for v in br if a < v < b])
        lo, hi = nodes[:-1], nodes[1:]
        zq = 0.5 * (lo + hi)[:, None] + 0.5 * (hi - lo)[:, None] * x
        return float((paper.phi(zq, tt) * w).sum(axis=1) @ (0.5 * (hi - lo)))

    assert a < float(paper.gamma0(t)) < b
    rate = (content(t + h) - content(t - h)) / (2 * h)
    flux = lambda z: PAPER.q(z, 1.0) * paper.phi(z, t) * (paper.phi(z, t) - 1)  # noqa: E731
    assert rate == pytest.approx(float(flux(a) - flux(b)), rel=1e-6)
    assert zz.size == 1


def test_fan_matches_paper_equations(paper, rng):
    # Eqs. (phi_rare), (quad1): solve the quadratic for phi_o with np.roots, independently
    sigma0 = 1.0 * U0 / LAM / LAM
    e0 = np.exp(-0.5 / LAM)
    for _ in range(40):
        t = rng.uniform(0.01, 0.5)  # before t0: the fan spans the edges z(phi=0)..z(phi=1)
        phi_o = rng.uniform(0.01, 0.99)
        # the point reached by characteristic phi_o at time t, from quad1
        w = np.exp(0.5 / LAM) - phi_o * (1 - phi_o) * e0 * (sigma0 * t) ** 2 \
            + (2 * phi_o - 1) * sigma0 * t
        z = LAM * np.log(w)
        roots = np.roots([e0 * (sigma0 * t) ** 2, 2 * sigma0 * t - e0 * (sigma0 * t) ** 2,
                          -(sigma0 * t + w - np.exp(0.5 / LAM))]).real
        assert np.min(np.abs(roots - phi_o)) < 1e-8
        phi_paper = -sigma0 * t * phi_o * (1 - phi_o) * e0 + phi_o
        assert float(paper.phi(z, t)) == pytest.approx(phi_paper, abs=1e-9)


def test_fan_follows_characteristics(paper):
    # integrate dz/dt = q (2 phi - 1), dphi/dt = -q'(z) phi (phi - 1) from (z0, 0)
    def rhs(t, y):
        z, ph = y
        q = float(PAPER.q(z, 1.0))
        return [q * (2 * ph - 1), (q / LAM) * ph * (ph - 1)]

    for p in (0.3, 0.5, 0.7, 0.9):
        t_end = 0.4
        with np.errstate(under="ignore"):  # inside scipy's step control
            r = solve_ivp(rhs, (0, t_end), [0.5, p], rtol=1e-12, atol=1e-14)
        z_end, phi_end = r.y[:, -1]
        assert float(paper.phi(z_end, t_end)) == pytest.approx(phi_end, abs=1e-9)


def test_rate_scaling_symmetry(paper):
    # the solution for rate s is the solution for s = 1 at time s t
    ex = ExactSolution(PAPER, s=0.023, z0=0.5)
    z = np.linspace(0, 1, 101)
    for t in (5.0, 100.0, 400.0, 650.0):
        assert_allclose(ex.phi(z, t), paper.phi(z, 0.023 * t), atol=1e-9)
    assert ex.tf * 0.023 == pytest.approx(paper.tf, rel=1e-9)


def test_phi_broadcasts():
    ex = ExactSolution(PAPER, s=1.0)
    z = np.linspace(0, 1, 7)
    t = np.array([0.0, 1.0, 6.0, 20.0])
    grid = ex.phi(z[None, :], t[:, None])
    assert grid.shape == (4, 7)
    assert_allclose(grid[2], ex.phi(z, 6.0))
    assert np.isnan(ex.gamma1(1.0)) and np.isnan(ex.gamma0(0.1))


# --- constant shear: closed form and the limit lam -> infinity ---------------------------
@pytest.mark.parametrize("z0", [0.2, 0.5, 0.65])
def test_linear_closed_form(z0):
    q = 0.8
    ex = ExactSolution(LinearProfile(u0=0.8, c=0.1), s=1.0, z0=z0)
    assert ex.t0 == pytest.approx(z0 / q, rel=1e-14)
    assert ex.tf == pytest.approx((1 + 2 * np.sqrt(z0 * (1 - z0))) / q, rel=1e-14)
    t = np.linspace(max(ex.t0, ex.t1), ex.tf, 5)
    assert_allclose(ex.gamma0(t), (np.sqrt(q * t) - np.sqrt(z0)) ** 2, atol=1e-14)
    assert_allclose(ex.gamma1(t), 1 - (np.sqrt(q * t) - np.sqrt(1 - z0)) ** 2, atol=1e-14)
    # fan of Burgers type: phi = (1 + (z - z0) / (q t)) / 2 inside |z - z0| < q t
    tt = 0.5 * min(ex.t0, ex.t1)
    z = np.linspace(z0 - 0.9 * q * tt, z0 + 0.9 * q * tt, 9)
    assert_allclose(ex.phi(z, tt), 0.5 * (1 + (z - z0) / (q * tt)), atol=1e-14)
    mass = ex.cell_averages(np.linspace(0, 1.2 * ex.tf, 9), 40).mean(axis=1)
    assert_allclose(mass, 1 - z0, atol=1e-12)


@pytest.mark.parametrize("z0", [0.3, 0.5])
def test_shock_ode_reproduces_closed_form_at_kappa_zero(z0):
    ode, closed = _OdeShocks(_Geometry(0.0, 1.0, z0, np.inf)), _ClosedFormShocks(z0)
    assert ode.tau_f == pytest.approx(closed.tau_f, rel=1e-10)
    tau = np.linspace(max(z0, 1 - z0), min(ode.tau_f, closed.tau_f), 11)
    for which in (0, 1):
        assert_allclose(ode.position(tau, which), closed.position(tau, which), atol=1e-10)


def test_large_lam_limit_is_constant_shear():
    # u = g lam exp(-z/lam) + (1 - g lam) has shear rate g exp(-z/lam) -> g as lam -> inf;
    # the error of t0, t1, tf and phi decays like 1/lam
    g, z0 = 1.3, 0.4
    lin = ExactSolution(LinearProfile(g), s=1.0, z0=z0)
    errs = []
    times = [0.2, 0.5 * lin.tf, 0.9 * lin.tf]
    for lam in (10.0, 100.0, 1000.0):
        ex = ExactSolution(ExponentialProfile(g * lam, lam, 1 - g * lam), s=1.0, z0=z0)
        e_t = max(abs(ex.t0 - lin.t0), abs(ex.t1 - lin.t1), abs(ex.tf - lin.tf))
        l1 = np.abs(ex.cell_averages(times, 100) - lin.cell_averages(times, 100)).mean(axis=1)
        e_phi = l1.max()
        errs.append((e_t, e_phi))
    errs = np.array(errs)
    assert np.all(errs[-1] < 5e-3)
    ratio = errs[:-1] / errs[1:]
    assert np.all(ratio > 7) and np.all(ratio < 13), ratio  # first order in 1/lam


# --- properties over random parameters ---------------------------------------------------
@given(lam=st.floats(0.1, 5.0), z0=st.floats(0.05, 0.95),
       frac=st.floats(0.0, 1.3, allow_subnormal=False))
def test_bounds_monotone_fan_and_mass(lam, z0, frac):
    ex = ExactSolution(ExponentialProfile(1.0, lam, 0.0), s=1.0, z0=z0, t_unit="1")
    t = frac * ex.tf
    z = np.linspace(0, 1, 401)
    phi = ex.phi(z, t)
    assert np.all((phi >= 0) & (phi <= 1))
    lo = ex.gamma0(t) if t >= ex.t0 else 0.0
    hi = ex.gamma1(t) if t >= ex.t1 else 1.0
    inside = (z > lo) & (z < hi)
    if t < ex.tf:
        assert np.all(np.diff(phi[inside]) >= -1e-12)  # the fan increases upwards
    mass = ex.cell_averages([t], 20).mean()
    assert mass == pytest.approx(1 - z0, abs=1e-9)


def test_fan_phi_agrees_with_label_route(rng):
    # phi from the label p (root of the quadratic) and phi from the direct formula
    for _ in range(30):
        tau = rng.uniform(0.01, 300.0)
        p = rng.uniform(0.0, 1.0)
        xi = tau * (2 * p - 1) - tau * tau * p * (1 - p)
        if xi <= -1:                 # outside the physical domain (exp > 0)
            continue
        assert float(fan_phi(xi, tau, 1.0)) == pytest.approx(p - tau * p * (1 - p), abs=1e-9)


def test_fan_label_branches_agree():
    xi = np.linspace(-0.9, 0.9, 7)
    for tau in (0.5, 1.9, 2.1, 50.0):   # kappa tau on both sides of 2
        p = fan_label(xi * tau, tau, 1.0)
        back = tau * (2 * p - 1) - tau * tau * p * (1 - p)
        ok = (p > 0) & (p < 1)
        assert_allclose(back[ok], (xi * tau)[ok], rtol=1e-12, atol=1e-12)


# --- results and bad input ---------------------------------------------------------------
def test_solve_returns_solution_with_events():
    sol = solve_exact(PAPER, s=0.023, z0=0.5, times=[0, 100, 700], cells=50)
    assert sol.phi.shape == (3, 50) and sol.t_unit == "s"
    assert sol.events["tf"] == pytest.approx(704, rel=0.01)
    assert sol.params["lam"] == LAM and sol.params["s"] == 0.023
    assert "t0=22.07" in sol.report()
    avg = ExactSolution(PAPER, s=0.023).solve([0, 300], cells=64, averages=True)
    assert_allclose(avg.total_mass(), 0.5, atol=1e-12)


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(s=0.0), "s = 0.0: must be positive"),
    (dict(s=-1.0), "s = -1.0: must be positive"),
    (dict(s=float("nan")), "s = nan"),
    (dict(s=1.0, z0=0.0), r"z0 = 0.0: must lie in \(0, 1\)"),
    (dict(s=1.0, z0=1.2), r"z0 = 1.2: must lie in \(0, 1\)"),
    (dict(s=1.0, z0=float("inf")), "z0 = inf"),
    (dict(s=1.0, t_unit="min"), "t_unit = 'min'"),
])
def test_bad_parameters(kwargs, match):
    with pytest.raises(InputError, match=match):
        ExactSolution(PAPER, **kwargs)


def test_bad_profile_and_grid():
    meas = MeasuredProfile([0, 0.5, 1], [1, 0.4, 0])
    with pytest.raises(InputError, match="use solve_fv"):
        ExactSolution(meas, s=1.0)
    with pytest.raises(InputError, match="lam = 0.05: must be >= 0.1.*fv method"):
        ExactSolution(ExponentialProfile(1.0, 0.05), s=1.0)
    ex = ExactSolution(PAPER, s=1.0)
    with pytest.raises(InputError, match="cells = 5: expected an integer >= 10"):
        ex.solve([0.0], cells=5)
    with pytest.raises(InputError, match="strictly increasing"):
        ex.solve([1.0, 0.5])
    with pytest.raises(InputError, match=">= 0"):
        ex.solve([-1.0])


def test_mixed_region_brackets_the_fan(paper):
    t = np.array([0.2, 3.0, 10.0, 20.0])
    lo, hi = paper.mixed_region(t)
    for k, tk in enumerate(t[:-1]):
        z = np.linspace(0, 1, 2001)
        phi = paper.phi(z, tk)
        fan = (phi > 1e-12) & (phi < 1 - 1e-12)
        assert lo[k] - 1e-3 <= z[fan].min() and z[fan].max() <= hi[k] + 1e-3
    assert lo[-1] == hi[-1] == 0.5
    assert lo[1] == pytest.approx(float(paper.gamma0(3.0)))
