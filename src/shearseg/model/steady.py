"""Segregation–diffusion balance: the analytic steady state and the rate of approach to it.

With diffusion (Gray & Chugunov's segregation–diffusion model) the model reads
``phi_t + (q phi (phi - 1))_z = D phi_zz`` with no flux through the walls. In a steady state the
total flux is constant in ``z`` and zero at the walls, hence zero everywhere:

.. math:: D \\phi_z = q(z)\\,\\phi(\\phi - 1).

Separating variables, ``d/dz ln((1 - phi)/phi) = q / D``, so with ``Q(z) = int_0^z q``

.. math:: \\phi(z) = \\frac{1}{1 + \\exp\\big((Q(z) - Q_*)/D\\big)},

a Fermi-like profile centred where ``Q = Q_*``. For the exponential profile
``Q(z) = s u0 (1 - exp(-z/lam))``; for constant shear ``Q = s u0 z``. The constant ``Q_*`` is
fixed by the mass ``int_0^1 phi dz = m`` (``m = 1 - z0`` for the step initial condition), a
monotone equation solved by Brent's method.

Small perturbations ``psi`` of the steady state obey the linear Fokker–Planck-type equation
``psi_t = (D psi_z - q (2 phi - 1) psi)_z``; with zero flux and zero mass its slowest mode sets
the exponential rate at which the nonlinear solution approaches the steady state.
:func:`linear_decay_rate` computes that rate (a symmetrised tridiagonal eigenproblem), and
:func:`measured_decay_rate` fits it from a computed solution.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, check_in_open_interval, check_positive
from .profiles import ShearProfile

__all__ = ["SteadyState", "diffusive_steady_state", "linear_decay_rate", "DecayFit",
           "measured_decay_rate"]

FloatArray = NDArray[np.float64]


def _expit(x: FloatArray) -> FloatArray:
    from scipy.special import expit

    return np.asarray(expit(x), dtype=float)


@dataclass(frozen=True)
class SteadyState:
    """The steady state ``phi(z) = 1 / (1 + exp((Q(z) - Q_star) / D))``.

    Attributes
    ----------
    profile : ShearProfile
        The shear profile (dimensionless).
    s : float
        Segregation rate constant (1/s or dimensionless).
    diffusion : float
        Diffusivity ``D`` (dimensionless length^2 per unit of time).
    mass : float
        ``int_0^1 phi dz`` (dimensionless).
    q_star : float
        ``Q_*`` (unit of ``s``).
    z_half : float
        Where ``phi = 1/2`` (dimensionless; NaN if outside [0, 1]).
    """

    profile: ShearProfile
    s: float
    diffusion: float
    mass: float
    q_star: float
    z_half: float

    def phi(self, z: ArrayLike) -> FloatArray:
        """The steady concentration at ``z`` (dimensionless)."""
        return _expit(-(self.profile.Q(np.asarray(z, dtype=float), self.s) - self.q_star)
                      / self.diffusion)

    def cell_averages(self, cells: int, order: int = 8) -> FloatArray:
        """Cell averages on ``cells`` equal cells (Gauss–Legendre with ``order`` points)."""
        faces = np.linspace(0.0, 1.0, cells + 1)
        return _cell_means(self.phi, faces, order)

    def report(self) -> str:
        """One line: parameters, ``Q_*`` and the half-concentration height."""
        return (f"SteadyState(D={self.diffusion:g}, s={self.s:g}, mass={self.mass:g}: "
                f"Q*={self.q_star:.6g}, phi = 1/2 at z = {self.z_half:.6g})")

    def __repr__(self) -> str:
        return self.report()


def _cell_means(fun: Any, faces: FloatArray, order: int) -> FloatArray:
    x, w = np.polynomial.legendre.leggauss(order)
    a, b = faces[:-1], faces[1:]
    zq = 0.5 * (a + b)[:, None] + 0.5 * (b - a)[:, None] * x[None, :]
    return 0.5 * (fun(zq) * w[None, :]).sum(axis=1)


def diffusive_steady_state(profile: ShearProfile, s: float, diffusion: float,
                           mass: float = 0.5) -> SteadyState:
    """The analytic steady state of the segregation–diffusion model with mass ``mass``.

    Parameters
    ----------
    profile : ShearProfile
        Any profile; ``Q(z) = s int_0^z |u'|`` (closed form for exponential and linear).
    s : float
        Segregation rate constant, 1/s or dimensionless.
    diffusion : float
        Diffusivity ``D`` > 0, dimensionless length^2 per unit of time.
    mass : float, optional
        ``int_0^1 phi dz`` in (0, 1); ``1 - z0`` for the step initial condition.

    Examples
    --------
    >>> from shearseg.model import LinearProfile
    >>> ss = diffusive_steady_state(LinearProfile(1.0), s=1.0, diffusion=0.05, mass=0.5)
    >>> round(ss.z_half, 12), round(float(ss.phi(0.0) + ss.phi(1.0)), 12)   # symmetric
    (0.5, 1.0)
    """
    from scipy.optimize import brentq

    s = check_positive("s", s)
    d = check_positive("diffusion", diffusion)
    m = check_in_open_interval("mass", mass, 0.0, 1.0)
    faces = np.linspace(0.0, 1.0, 4097)
    x, w = np.polynomial.legendre.leggauss(8)
    zq = (0.5 * (faces[:-1] + faces[1:])[:, None] + 0.5 * np.diff(faces)[:, None] * x).ravel()
    wq = (0.5 * np.diff(faces)[:, None] * w).ravel()
    qz = profile.Q(zq, s)

    def excess(qs: float) -> float:
        return float(_expit(-(qz - qs) / d) @ wq) - m

    qtot = float(profile.Q(1.0, s))
    lo, hi = -40.0 * d, qtot + 40.0 * d
    q_star = float(brentq(excess, lo, hi, xtol=1e-15 * max(1.0, qtot), rtol=1e-15, maxiter=200))
    zz = np.linspace(0.0, 1.0, 100001)
    qq = profile.Q(zz, s)
    z_half = float(np.interp(q_star, qq, zz)) if qq[0] <= q_star <= qq[-1] else float("nan")
    return SteadyState(profile, s, d, m, q_star, z_half)


def linear_decay_rate(steady: SteadyState, cells: int = 2000) -> float:
    """Slowest decay rate of zero-mass perturbations of ``steady`` (unit: 1 / time unit).

    Discretises ``psi_t = (D psi_z - v psi)_z``, ``v = q (2 phi - 1)``, with zero flux at the
    walls on ``cells`` cells (central differences, second order), symmetrises the tridiagonal
    matrix (its off-diagonal products are positive) and returns minus its second eigenvalue
    (the first, 0, is the mass mode).
    """
    from scipy.linalg import eigh_tridiagonal

    if cells < 50:
        raise InputError(f"cells = {cells!r}: expected >= 50")
    dz = 1.0 / cells
    faces = np.linspace(0.0, 1.0, cells + 1)[1:-1]
    phi_f = steady.phi(faces)
    v = steady.profile.q(faces, steady.s) * (2.0 * phi_f - 1.0)
    d = steady.diffusion
    # face j (1..n-1) between cells j-1 and j carries J = a_lo psi_{j-1} + a_hi psi_j
    # (central advection, centred diffusion); it removes J/dz from cell j-1, adds it to j
    n = cells
    diag = np.zeros(n)
    sub = np.zeros(n - 1)   # A[j, j-1]
    sup = np.zeros(n - 1)   # A[j-1, j]
    a_lo = 0.5 * v + d / dz      # J = a_lo psi_{j-1} + a_hi psi_j
    a_hi = 0.5 * v - d / dz
    diag[:-1] += -a_lo / dz
    sup += -a_hi / dz
    sub += a_lo / dz
    diag[1:] += a_hi / dz
    prod = sub * sup
    if np.any(prod <= 0):
        raise InputError(f"cells = {cells}: grid too coarse for D = {d:g} (cell Peclet number "
                         "> 2); use more cells")
    off = np.sqrt(prod)
    ev = eigh_tridiagonal(diag, off, eigvals_only=True, select="i",
                          select_range=(n - 2, n - 1))
    return float(-np.sort(ev)[0])


@dataclass(frozen=True)
class DecayFit:
    """Exponential fit ``||phi(t) - phi_ss||_1 ~ A exp(-rate t)``.

    Attributes
    ----------
    rate : float
        Decay rate, 1 / (time unit of the solution).
    amplitude : float
        ``A`` (dimensionless).
    t_window : tuple of float
        Times used for the fit (time unit of the solution).
    distance : ndarray
        L1 distance at every output time (dimensionless).
    """

    rate: float
    amplitude: float
    t_window: tuple[float, float]
    distance: FloatArray

    def report(self) -> str:
        return (f"DecayFit(rate={self.rate:.6g} per time unit, A={self.amplitude:.3g}, "
                f"fitted on t in [{self.t_window[0]:g}, {self.t_window[1]:g}])")

    def __repr__(self) -> str:
        return self.report()


def measured_decay_rate(sol: Any, reference: FloatArray | None = None, lo: float = 1e-10,
                        hi: float = 1e-3) -> DecayFit:
    """Fit the exponential approach of a computed solution to its steady state.

    Parameters
    ----------
    sol : Solution
        A solution with many output times reaching (numerically) the steady state.
    reference : ndarray, optional
        The steady cell values; default: the last output of ``sol`` (the discrete steady
        state, so that the fit sees the decay and not the discretisation error).
    lo, hi : float
        The fit uses the output times where the L1 distance lies in ``[lo, hi]``.
    """
    target = sol.phi[-1] if reference is None else np.asarray(reference, dtype=float)
    dist = np.abs(sol.phi - target[None, :]).mean(axis=1)
    m = (dist >= lo) & (dist <= hi)
    if reference is None:
        m[-1] = False
    if m.sum() < 3:
        raise InputError(f"solution: only {int(m.sum())} output times with the distance to the "
                         f"steady state in [{lo:g}, {hi:g}]; expected >= 3 (run longer, or "
                         "save more times)")
    slope, icpt = np.polyfit(sol.t[m], np.log(dist[m]), 1)
    return DecayFit(float(-slope), float(np.exp(icpt)), (float(sol.t[m][0]),
                                                         float(sol.t[m][-1])), dist)
