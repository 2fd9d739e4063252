"""Finite-volume solver for ``phi_t + (q(z) phi (phi - 1))_z = (D phi_z)_z`` on ``0 <= z <= 1``.

Method
------
- ``N`` equal cells, cell averages ``phi_i``; no flux through the walls (``F = 0`` at ``z = 0, 1``).
- Face flux ``F_{i+1/2} = q(z_{i+1/2}) G(phi^-, phi^+) - D (phi_{i+1} - phi_i) / dz``, where ``G``
  is the exact Godunov flux of the convex ``f(phi) = phi (phi - 1)`` (minimum at 1/2):
  ``G(a, b) = max(f(max(a, 1/2)), f(min(b, 1/2)))``.
- ``phi^-``, ``phi^+``: limited linear reconstruction (MUSCL; MC limiter by default, minmod,
  van Leer, superbee, or none for first order), zero slope in the two wall cells.
- Three-stage strong-stability-preserving Runge–Kutta (SSP-RK3) with
  ``dt = cfl / (max q / dz + 2 D / dz^2)``; ``cfl <= 1/2`` keeps ``0 <= phi <= 1``.

The compiled kernel (:func:`rhs_numba`, numba ``cache=True``) is checked against the readable
NumPy :func:`rhs_reference` in the tests; ``engine="numpy"`` runs the whole solver on the
reference.

Time is in seconds when ``s`` is given in 1/s, dimensionless otherwise.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable, Sequence
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, check_finite, check_in_open_interval, check_positive
from .exact import _check_cells, check_t_unit, check_times
from .profiles import ShearProfile
from .solution import Solution

__all__ = [
    "LIMITERS",
    "godunov_flux",
    "limited_slope",
    "rhs_reference",
    "rhs_numba",
    "step_cells",
    "step_initial",
    "travel_times",
    "solve_fv",
]

FloatArray = NDArray[np.float64]

#: Slope limiters by name; ``"none"`` gives the first-order Godunov scheme.
LIMITERS: dict[str, int] = {"none": -1, "minmod": 0, "mc": 1, "vanleer": 2, "superbee": 3}


# --- readable reference (NumPy) ------------------------------------------------------------
def _f(phi: FloatArray) -> FloatArray:
    return phi * (phi - 1.0)


def godunov_flux(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Exact Godunov flux of ``f(phi) = phi (phi - 1)`` for left state ``a``, right state ``b``.

    ``f`` is convex with its minimum at ``phi = 1/2``, so the Riemann solution gives
    ``min over [a, b] of f`` when ``a <= b`` and ``max over [b, a]`` when ``a > b``, i.e.
    ``max(f(max(a, 1/2)), f(min(b, 1/2)))``.

    Examples
    --------
    >>> godunov_flux([0.0, 0.2, 0.75], [1.0, 0.3, 0.25]).tolist()  # fan, right state, shock
    [-0.25, -0.21, -0.1875]
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return np.maximum(_f(np.maximum(a, 0.5)), _f(np.minimum(b, 0.5)))


def limited_slope(dm: ArrayLike, dp: ArrayLike, limiter: str = "mc") -> FloatArray:
    """Limited slope (per cell) from the backward and forward differences ``dm``, ``dp``."""
    dm = np.asarray(dm, dtype=float)
    dp = np.asarray(dp, dtype=float)
    same = dm * dp > 0
    sgn = np.sign(dm)
    adm, adp = np.abs(dm), np.abs(dp)
    if limiter == "none":
        return np.zeros_like(dm)
    if limiter == "minmod":
        mag = np.minimum(adm, adp)
    elif limiter == "mc":
        mag = np.minimum(np.minimum(2.0 * adm, 2.0 * adp), 0.5 * (adm + adp))
    elif limiter == "vanleer":
        # written as 2 |dm| (|dp| / (|dm| + |dp|)): no underflow of |dm| |dp| for tiny values
        mag = np.where(same, 2.0 * adm * (adp / np.where(same, adm + adp, 1.0)), 0.0)
    elif limiter == "superbee":
        mag = np.maximum(np.minimum(2.0 * adm, adp), np.minimum(adm, 2.0 * adp))
    else:
        raise InputError(f"limiter = {limiter!r}: expected one of {', '.join(LIMITERS)}")
    return np.where(same, sgn * mag, 0.0)


def rhs_reference(phi: FloatArray, q_face: FloatArray, dz: float, diffusion: float = 0.0,
                  limiter: str = "mc") -> FloatArray:
    """``d phi_i / dt`` of the semi-discrete scheme, written plainly with NumPy.

    Parameters
    ----------
    phi : ndarray, shape (N,)
        Cell averages.
    q_face : ndarray, shape (N + 1,)
        Segregation rate at the faces ``z = 0, dz, ..., 1`` (unit of ``s``).
    dz : float
        Cell width (dimensionless).
    diffusion : float
        Diffusivity ``D`` (dimensionless length^2 per unit time).
    limiter : str
        One of :data:`LIMITERS`.
    """
    slope = np.zeros_like(phi)
    slope[1:-1] = limited_slope(phi[1:-1] - phi[:-2], phi[2:] - phi[1:-1], limiter)
    left = phi[:-1] + 0.5 * slope[:-1]        # state just left of interior face j
    right = phi[1:] - 0.5 * slope[1:]         # state just right of it
    flux = np.zeros(phi.size + 1)             # walls: no flux
    flux[1:-1] = q_face[1:-1] * godunov_flux(left, right) - diffusion * (phi[1:] - phi[:-1]) / dz
    return -(flux[1:] - flux[:-1]) / dz


def _ssprk3_reference(phi: FloatArray, dt: float, rhs: Callable[[FloatArray], FloatArray]
                      ) -> FloatArray:
    u1 = phi + dt * rhs(phi)
    u2 = 0.75 * phi + 0.25 * (u1 + dt * rhs(u1))
    return phi / 3.0 + (2.0 / 3.0) * (u2 + dt * rhs(u2))


# --- compiled kernel -----------------------------------------------------------------------
@numba.njit(cache=True, inline="always")
def _slope(dm: float, dp: float, lim: int) -> float:
    if lim < 0 or dm * dp <= 0.0:
        return 0.0
    adm, adp = abs(dm), abs(dp)
    if lim == 0:
        mag = min(adm, adp)
    elif lim == 1:
        mag = min(min(2.0 * adm, 2.0 * adp), 0.5 * (adm + adp))
    elif lim == 2:
        mag = 2.0 * adm * (adp / (adm + adp))
    else:
        mag = max(min(2.0 * adm, adp), min(adm, 2.0 * adp))
    return mag if dm > 0.0 else -mag


@numba.njit(cache=True, inline="always")
def _godunov(a: float, b: float) -> float:
    x = a if a > 0.5 else 0.5
    y = b if b < 0.5 else 0.5
    fa = x * (x - 1.0)
    fb = y * (y - 1.0)
    return fa if fa > fb else fb


@numba.njit(cache=True)
def rhs_numba(phi: FloatArray, q_face: FloatArray, dz: float, diffusion: float, lim: int,
              out: FloatArray) -> None:
    """Compiled twin of :func:`rhs_reference` writing ``d phi / dt`` into ``out``.

    ``lim`` is the integer code of :data:`LIMITERS`.
    """
    n = phi.size
    inv = 1.0 / dz
    flux_left = 0.0                      # wall at z = 0
    s_prev = 0.0                          # slope of cell j - 1 (wall cell: 0)
    for j in range(1, n):                 # interior face between cells j - 1 and j
        if j < n - 1:
            s_here = _slope(phi[j] - phi[j - 1], phi[j + 1] - phi[j], lim)
        else:
            s_here = 0.0
        a = phi[j - 1] + 0.5 * s_prev
        b = phi[j] - 0.5 * s_here
        flux = q_face[j] * _godunov(a, b) - diffusion * (phi[j] - phi[j - 1]) * inv
        out[j - 1] = -(flux - flux_left) * inv
        flux_left = flux
        s_prev = s_here
    out[n - 1] = -(0.0 - flux_left) * inv


@numba.njit(cache=True)
def _run_numba(phi0: FloatArray, q_face: FloatArray, dz: float, diffusion: float, lim: int,
               times: FloatArray, dt_max: float, seg: FloatArray, tol: float
               ) -> tuple[FloatArray, int, float]:
    n = phi0.size
    out = np.empty((times.size, n))
    u = phi0.copy()
    u1 = np.empty(n)
    u2 = np.empty(n)
    k = np.empty(n)
    t = 0.0
    steps = 0
    t_seg = np.nan
    d_prev = 0.0
    for i in range(n):
        d_prev += abs(u[i] - seg[i]) * dz
    if d_prev <= tol:
        t_seg = 0.0
    for m in range(times.size):
        t_out = times[m]
        while t < t_out:
            dt = t_out - t
            last = True
            if dt > dt_max * (1.0 + 1e-12):
                dt = dt_max
                last = False
            rhs_numba(u, q_face, dz, diffusion, lim, k)
            for i in range(n):
                u1[i] = u[i] + dt * k[i]
            rhs_numba(u1, q_face, dz, diffusion, lim, k)
            for i in range(n):
                u2[i] = 0.75 * u[i] + 0.25 * (u1[i] + dt * k[i])
            rhs_numba(u2, q_face, dz, diffusion, lim, k)
            d = 0.0
            for i in range(n):
                u[i] = u[i] / 3.0 + (2.0 / 3.0) * (u2[i] + dt * k[i])
                d += abs(u[i] - seg[i]) * dz
            t_new = t_out if last else t + dt
            if np.isnan(t_seg) and d <= tol:
                t_seg = t + dt * (d_prev - tol) / (d_prev - d) if d_prev > d else t_new
            d_prev = d
            t = t_new
            steps += 1
        out[m] = u
    return out, steps, t_seg


def _run_numpy(phi0: FloatArray, q_face: FloatArray, dz: float, diffusion: float,
               limiter: str, times: FloatArray, dt_max: float, seg: FloatArray, tol: float
               ) -> tuple[FloatArray, int, float]:
    """The same time loop on the NumPy reference (slow; for tests and small grids)."""
    out = np.empty((times.size, phi0.size))
    u = phi0.copy()
    t, steps, t_seg = 0.0, 0, np.nan
    d_prev = float(np.abs(u - seg).sum() * dz)
    if d_prev <= tol:
        t_seg = 0.0

    def rhs(v: FloatArray) -> FloatArray:
        return rhs_reference(v, q_face, dz, diffusion, limiter)

    for m, t_out in enumerate(times):
        while t < t_out:
            dt, last = t_out - t, True
            if dt > dt_max * (1.0 + 1e-12):
                dt, last = dt_max, False
            u = _ssprk3_reference(u, dt, rhs)
            d = float(np.abs(u - seg).sum() * dz)
            t_new = t_out if last else t + dt
            if math.isnan(t_seg) and d <= tol:
                t_seg = t + dt * (d_prev - tol) / (d_prev - d) if d_prev > d else t_new
            d_prev, t, steps = d, t_new, steps + 1
        out[m] = u
    return out, steps, t_seg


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


def _initial_cells(initial: Any, cells: int, z0: float) -> FloatArray:
    if initial is None:
        return step_initial(cells, z0)
    if callable(initial):
        z = (np.arange(cells) + 0.5) / cells
        arr = np.asarray(initial(z), dtype=float)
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
             t_unit: str = "s", tf_tol: float | None = None) -> Solution:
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
        Courant number in (0, 0.5] (``dt = cfl / (max q / dz + 2 D / dz^2)``).
    engine : {"numba", "numpy"}, optional
        Compiled kernel or the NumPy reference.
    t_unit : {"s", "1"}, optional
        Unit of time (``"s"`` when ``s`` is in 1/s).
    tf_tol : float, optional
        ``events["tf"]`` is the first time the L1 distance between ``phi`` and the segregated
        state (``phi = 1`` below ``1 - mass``) falls to ``tf_tol`` (default ``dz / 2``); NaN if
        it never does within ``times``.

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
    s = check_positive("s", s)
    z0 = check_in_open_interval("z0", z0, 0.0, 1.0)
    cells = _check_cells(cells)
    t = check_times(times)
    check_finite("diffusion", diffusion)
    if diffusion < 0:
        raise InputError(f"diffusion = {diffusion!r}: must be >= 0")
    if limiter not in LIMITERS:
        raise InputError(f"limiter = {limiter!r}: expected one of {', '.join(LIMITERS)}")
    check_finite("cfl", cfl)
    if not 0 < cfl <= 0.5:
        raise InputError(f"cfl = {cfl!r}: must lie in (0, 0.5] (bounds 0 <= phi <= 1)")
    if engine not in ("numba", "numpy"):
        raise InputError(f"engine = {engine!r}: expected 'numba' or 'numpy'")
    t_unit = check_t_unit(t_unit)

    dz = 1.0 / cells
    faces = np.linspace(0.0, 1.0, cells + 1)
    q_face = np.ascontiguousarray(profile.q(faces, s), dtype=float)
    if not np.all(np.isfinite(q_face)):
        raise InputError(f"profile {profile!r}: q(z) is not finite at every face")
    qmax = float(q_face.max())
    if qmax <= 0:
        raise InputError(f"profile {profile!r}: shear rate is zero everywhere")
    phi0 = _initial_cells(initial, cells, z0)
    mass0 = float(phi0.sum() * dz)
    seg = step_cells(cells, 1.0 - mass0)
    tol = 0.5 * dz if tf_tol is None else check_positive("tf_tol", tf_tol)
    dt_max = cfl / (qmax / dz + 2.0 * diffusion / dz**2)

    cpu = _time.process_time()
    if engine == "numba":
        phi, steps, t_seg = _run_numba(phi0, q_face, dz, float(diffusion), LIMITERS[limiter],
                                       t, dt_max, seg, tol)
    else:
        phi, steps, t_seg = _run_numpy(phi0, q_face, dz, float(diffusion), limiter, t, dt_max,
                                       seg, tol)
    cpu = _time.process_time() - cpu

    mass = phi.sum(axis=1) * dz
    if initial is None:
        t0, t1 = travel_times(profile, s, z0)
    else:
        t0 = t1 = float("nan")
    params: dict[str, Any] = {**profile.params(), "s": s, "z0": z0, "cells": cells,
                              "diffusion": float(diffusion), "limiter": limiter,
                              "cfl": float(cfl), "initial": "step" if initial is None
                              else "custom"}
    diagnostics = {"steps": int(steps), "dt": float(dt_max), "cpu_s": float(cpu),
                   "mass_error": float(np.max(np.abs(mass - mass0))), "tf_tol": float(tol)}
    return Solution(t=t, z=(np.arange(cells, dtype=float) + 0.5) * dz, phi=phi, params=params,
                    events={"t0": t0, "t1": t1, "tf": float(t_seg)}, method="fv",
                    t_unit=t_unit, mass=mass, diagnostics=diagnostics)
