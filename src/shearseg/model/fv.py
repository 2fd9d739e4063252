"""Finite-volume solver for ``phi_t + (q(z) phi (phi - 1))_z = (D phi_z)_z`` on ``0 <= z <= 1``.

Method
------
- ``N`` equal cells, cell averages ``phi_i``; no flux through the walls (``F = 0`` at ``z = 0, 1``).
- Face flux ``F_{i+1/2} = q(z_{i+1/2}) G(phi^-, phi^+)``, where ``G`` is the exact Godunov flux
  of ``f(phi) = phi (phi - 1) (1 - kappa phi)`` (``kappa = 0``: the paper's symmetric flux,
  minimum at 1/2; ``0 < kappa < 1``: the asymmetric flux of Gajjar & Gray 2014, minimum at
  ``m = 1 / (1 + kappa + sqrt(1 - kappa + kappa^2))``):
  ``G(a, b) = max(f(max(a, m)), f(min(b, m)))``.
- ``phi^-``, ``phi^+``: limited linear reconstruction (MUSCL; MC limiter by default, minmod,
  van Leer, superbee, or none for first order), zero slope in the two wall cells.
- Three-stage strong-stability-preserving Runge–Kutta (SSP-RK3, default) or SSPRK(s, 2) with
  ``dt = C cfl / max(q / dz)``, ``C`` the SSP coefficient; ``cfl <= 1/2`` keeps
  ``0 <= phi <= 1``. Or (``scheme="hancock"`` / ``"hancock-lts"``) the one-step MUSCL–Hancock
  scheme at Courant number 1, with one global step or with local time stepping (each cell its
  own step, a power of two times the finest; :mod:`shearseg.model._kernels_lts`).
- Diffusion ``D phi_zz`` implicit by default: Strang splitting, half a Crank–Nicolson step on
  each side of the advection step (tridiagonal, numba Thomas kernel), backward Euler for a
  half-step where Crank–Nicolson would leave ``[0, 1]``; the update is written in flux form
  so mass is conserved to round-off. ``diffusion_scheme="explicit"`` is the original method
  (diffusion in the Runge–Kutta stages, ``dt = cfl / (max q / dz + 2 D / dz^2)``).

The compiled kernels (:mod:`shearseg.model._kernels`, numba ``cache=True``) are checked
against their readable NumPy twins in the tests; ``engine="numpy"`` runs the whole solver on
the references. For many solves (fits) use :class:`shearseg.model.FVSolver`, which keeps the
mesh and work arrays.

Time is in seconds when ``s`` is given in 1/s, dimensionless otherwise.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from . import _kernels as K
from .profiles import ShearProfile
from .solution import Solution
from .solver import LIMITERS, FVSolver

__all__ = [
    "LIMITERS",
    "godunov_flux",
    "limited_slope",
    "rhs_reference",
    "rhs_numba",
    "step_cells",
    "step_initial",
    "travel_times",
    "check_initial",
    "solve_fv",
]

FloatArray = NDArray[np.float64]


def godunov_flux(a: ArrayLike, b: ArrayLike, kappa: float = 0.0) -> FloatArray:
    """Exact Godunov flux of ``f(phi) = phi (phi - 1) (1 - kappa phi)``, left ``a``, right ``b``.

    ``f`` has one minimum on ``[0, 1]`` (at 1/2 for ``kappa = 0``), so the Riemann solution
    gives ``min over [a, b] of f`` when ``a <= b`` and ``max over [b, a]`` when ``a > b``,
    i.e. ``max(f(max(a, m)), f(min(b, m)))``.

    Examples
    --------
    >>> godunov_flux([0.0, 0.2, 0.75], [1.0, 0.3, 0.25]).tolist()  # fan, right state, shock
    [-0.25, -0.21, -0.1875]
    """
    return K.godunov_py(a, b, kappa)


def limited_slope(dm: ArrayLike, dp: ArrayLike, limiter: str = "mc") -> FloatArray:
    """Limited slope (per cell) from the backward and forward differences ``dm``, ``dp``."""
    if limiter not in LIMITERS:
        raise InputError(f"limiter = {limiter!r}: expected one of {', '.join(LIMITERS)}")
    return K.slope_py(dm, dp, limiter)


def _uniform_geometry(n: int, dz: float) -> tuple[FloatArray, ...]:
    inv_h = np.full(n + 1, 1.0 / dz)
    inv_h[0] = inv_h[-1] = 0.0
    return np.full(n, dz), np.ones(n), np.ones(n), inv_h


def rhs_reference(phi: FloatArray, q_face: FloatArray, dz: float, diffusion: float = 0.0,
                  limiter: str = "mc", kappa: float = 0.0) -> FloatArray:
    """``d phi_i / dt`` of the semi-discrete scheme on equal cells, written plainly with NumPy.

    Parameters
    ----------
    phi : ndarray, shape (N,)
        Cell averages.
    q_face : ndarray, shape (N + 1,)
        Segregation rate at the faces ``z = 0, dz, ..., 1`` (unit of ``s``).
    dz : float
        Cell width (dimensionless).
    diffusion : float
        Diffusivity ``D`` (dimensionless length^2 per unit time), explicit.
    limiter : str
        One of :data:`LIMITERS`.
    kappa : float
        Flux asymmetry in ``[0, 1)``.
    """
    w, wl, wr, inv_h = _uniform_geometry(phi.size, dz)
    return K.advection_rhs_py(phi, q_face, w, wl, wr, inv_h, diffusion, limiter, kappa, False)


def rhs_numba(phi: FloatArray, q_face: FloatArray, dz: float, diffusion: float, lim: int,
              out: FloatArray, kappa: float = 0.0) -> None:
    """Compiled twin of :func:`rhs_reference` writing ``d phi / dt`` into ``out``.

    ``lim`` is the integer code of :data:`LIMITERS`.
    """
    w, wl, wr, inv_h = _uniform_geometry(phi.size, dz)
    K.advection_rhs(phi, q_face, 1.0 / w, wl, wr, inv_h, diffusion, lim, kappa,
                    K.flux_minimum(kappa), False, out, np.empty(phi.size),
                    np.empty(phi.size + 1))

# --- set-up helpers ------------------------------------------------------------------------
def step_initial(cells: int, z0: float) -> FloatArray:
    """Cell averages of the small-over-large initial condition (``phi = 1`` above ``z0``).

    Examples
    --------
    >>> step_initial(4, 0.625).tolist()
    [0.0, 0.0, 0.5, 1.0]
    """
    faces = np.linspace(0.0, 1.0, cells + 1)
    return np.clip((faces[1:] - z0) * cells, 0.0, 1.0)


def step_cells(cells: int, z_interface: float) -> FloatArray:
    """Cell averages of the segregated state: ``phi = 1`` below ``z_interface``, 0 above."""
    return 1.0 - step_initial(cells, z_interface)


def travel_times(profile: ShearProfile, s: float, z0: float) -> tuple[float, float]:
    """``t0 = int_0^z0 dz/q`` and ``t1 = int_z0^1 dz/q``: when the fan edges reach the walls.

    The edges of the fan carry ``phi = 0`` (speed ``-q``) and ``phi = 1`` (speed ``+q``); these
    are the paper's ``t0``, ``t1`` for any profile (``inf`` where ``q`` vanishes).
    """
    x, w = np.polynomial.legendre.leggauss(8)

    def integral(a: float, b: float) -> float:
        edges = np.linspace(a, b, 513)
        half = 0.5 * np.diff(edges)
        zq = (0.5 * (edges[:-1] + edges[1:]))[:, None] + half[:, None] * x
        q = profile.q(zq, s)
        if np.any(q <= 0):
            return float("inf")      # an edge that never arrives
        return float(((w / q).sum(axis=1) * half).sum())

    return integral(0.0, z0), integral(z0, 1.0)


def check_initial(initial: Any, z: FloatArray) -> FloatArray:
    """Validate initial cell values (array or function of the cell centres ``z``)."""
    cells = z.size
    if callable(initial):
        arr = np.asarray(initial(z.copy()), dtype=float)
        where = "initial(z)"
    else:
        arr = np.asarray(initial, dtype=float)
        where = "initial"
    if arr.shape != (cells,):
        raise InputError(f"{where}: has shape {arr.shape}; expected ({cells},) (one value per "
                         "cell)")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{where}: contains NaN or infinite values; expected concentrations")
    if np.any(arr < 0) or np.any(arr > 1):
        raise InputError(f"{where}: values in [{arr.min():g}, {arr.max():g}]; expected "
                         "concentrations between 0 and 1")
    return arr.copy()


def solve_fv(profile: ShearProfile, s: float, z0: float = 0.5,
             times: Sequence[float] | FloatArray = (1.0,), cells: int = 800,
             diffusion: float = 0.0, *, initial: FloatArray | Callable[[FloatArray], FloatArray]
             | None = None, limiter: str = "mc", cfl: float = 0.5, engine: str = "numba",
             t_unit: str = "s", tf_tol: float | None = None, flux: str = "symmetric",
             kappa: float = 0.0, scheme: str = "ssprk3", grading: float = 0.0,
             diffusion_scheme: str = "implicit") -> Solution:
    """Solve the segregation model by finite volumes.

    Parameters
    ----------
    profile : ShearProfile
        Any profile (exponential, linear, measured); ``q`` is evaluated at the cell faces.
    s : float
        Segregation rate constant, 1/s (times in s) or dimensionless (``t_unit="1"``).
    z0 : float, optional
        Initial interface of the small-over-large state, dimensionless, in (0, 1).
    times : sequence of float
        Output times, increasing, >= 0, in ``t_unit``; the solver lands on each exactly.
    cells : int, optional
        Number of equal cells (>= 10).
    diffusion : float, optional
        Diffusivity ``D`` >= 0, dimensionless length^2 per unit of time (``t_unit``).
    initial : array or callable, optional
        Initial cell values, shape ``(cells,)``, or a function of the cell centres ``z``;
        values in [0, 1]. Default: the step at ``z0``.
    limiter : {"mc", "minmod", "vanleer", "superbee", "none"}, optional
        Slope limiter; ``"none"`` is the first-order Godunov scheme.
    cfl : float, optional
        Forward-Euler Courant number in (0, 0.5] (``dt = C cfl / max(q / dz)``, ``C`` the SSP
        coefficient of ``scheme``; explicit diffusion adds ``2 D / dz^2`` to the rate).
    engine : {"numba", "numpy"}, optional
        Compiled kernel or the NumPy reference.
    t_unit : {"s", "1"}, optional
        Unit of time (``"s"`` when ``s`` is in 1/s).
    tf_tol : float, optional
        ``events["tf"]`` is the first time the L1 distance between ``phi`` and the segregated
        state (``phi = 1`` below ``1 - mass``) falls to ``tf_tol`` (default ``dz / 2``); NaN if
        it never does within ``times``.
    flux : {"symmetric", "asymmetric"}, optional
        ``"symmetric"``: ``q phi (phi - 1)``; ``"asymmetric"``: ``q phi (phi - 1) (1 - kappa
        phi)`` (Gajjar & Gray 2014), small particles alone (``phi -> 0``) segregating at rate
        ``q``, large particles alone (``phi -> 1``) at ``(1 - kappa) q``.
    kappa : float, optional
        Asymmetry in ``[0, 1)`` (``flux="asymmetric"`` only; 0 gives the symmetric flux).
    scheme : str, optional
        SSP Runge–Kutta method of the advection (:data:`shearseg.model.solver.SCHEMES`).
    grading : float, optional
        Mesh grading exponent: cell widths proportional to ``|du/dz|^grading`` (0: equal
        cells, see :meth:`shearseg.model.Mesh.graded_for`).
    diffusion_scheme : {"implicit", "explicit"}, optional
        Crank–Nicolson with Strang splitting (default) or the original explicit diffusion.

    Returns
    -------
    Solution
        ``phi`` at ``times`` on the cell centres; ``mass`` at each output; ``events`` ``t0``,
        ``t1`` (edge travel times, step initial condition only) and ``tf``;
        ``diagnostics`` with ``steps``, ``dt``, ``cpu_s`` and ``mass_error``.

    Examples
    --------
    >>> from shearseg.model import ExponentialProfile
    >>> sol = solve_fv(ExponentialProfile(), s=1.0, times=[1.0], cells=100, t_unit="1")
    >>> bool(sol.diagnostics["mass_error"] < 1e-13)
    True
    """
    if flux not in ("symmetric", "asymmetric"):
        raise InputError(f"flux = {flux!r}: expected 'symmetric' or 'asymmetric'")
    if flux == "symmetric" and kappa != 0.0:
        raise InputError(f"kappa = {kappa!r} with flux = 'symmetric': use flux='asymmetric' "
                         "(or kappa = 0)")
    solver = FVSolver(profile, cells, grading=grading, limiter=limiter, cfl=cfl,
                      scheme=scheme, diffusion_scheme=diffusion_scheme, engine=engine,
                      t_unit=t_unit)
    return solver.solve(s, diffusion, kappa, times, z0=z0, initial=initial, tf_tol=tf_tol)
