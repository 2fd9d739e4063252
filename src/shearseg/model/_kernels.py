"""Compiled kernels of the finite-volume solver, each beside its readable NumPy reference.

Convention (the house rule): ``foo`` is the numba kernel, ``foo_py`` the plain reference it is
tested against (``rtol ~ 1e-12``). The mesh may be non-uniform: ``dz`` (cell widths), ``wl`` /
``wr`` (cell width over the distance to the left / right neighbour's centre, 1 on a uniform
mesh) and ``inv_h`` (inverse centre distances at the ``N + 1`` faces, 0 at the walls).

Flux: ``f(phi) = phi (phi - 1) (1 - kappa phi)`` (``kappa = 0``: the symmetric flux of the
paper). For ``0 <= kappa < 1`` it has one minimum on ``[0, 1]``, at :func:`flux_minimum`, and
``|f'| <= 1`` there, so the exact Godunov flux is ``max(f(max(a, m)), f(min(b, m)))``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["flux_minimum", "flux_py", "godunov", "godunov_py", "slope", "slope_py",
           "advection_rhs", "advection_rhs_py", "thomas", "thomas_py", "diffuse", "diffuse_py",
           "run", "run_py"]

FloatArray = NDArray[np.float64]

#: Crank–Nicolson values this far outside [0, 1] are round-off (clipped, a few ulps of mass);
#: beyond it the step is redone by backward Euler.
BOUND_TOL = 4.0 * np.finfo(float).eps


def flux_minimum(kappa: float) -> float:
    """Where ``f(phi) = phi (phi - 1) (1 - kappa phi)`` is smallest on ``[0, 1]``.

    ``f' = 0`` at ``phi = ((1 + kappa) - sqrt(1 - kappa + kappa^2)) / (3 kappa)``, written
    without the cancellation as ``1 / ((1 + kappa) + sqrt(1 - kappa + kappa^2))``.

    Examples
    --------
    >>> flux_minimum(0.0), round(flux_minimum(0.5), 6)
    (0.5, 0.42265)
    """
    return 1.0 / ((1.0 + kappa) + math.sqrt(1.0 - kappa + kappa * kappa))


# --- readable references -----------------------------------------------------------------
def flux_py(phi: ArrayLike, kappa: float = 0.0) -> FloatArray:
    """The model flux per unit ``q``: ``phi (phi - 1) (1 - kappa phi)``."""
    p = np.asarray(phi, dtype=float)
    return p * (p - 1.0) * (1.0 - kappa * p)


def godunov_py(a: ArrayLike, b: ArrayLike, kappa: float = 0.0) -> FloatArray:
    """Exact Godunov flux of :func:`flux_py` (left state ``a``, right state ``b``).

    ``min over [a, b] of f`` when ``a <= b``, ``max over [b, a]`` when ``a > b``; for a flux
    with one minimum ``m`` on ``[0, 1]`` both are ``max(f(max(a, m)), f(min(b, m)))``.
    """
    m = flux_minimum(kappa)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    return np.maximum(flux_py(np.maximum(a, m), kappa), flux_py(np.minimum(b, m), kappa))


def slope_py(dm: ArrayLike, dp: ArrayLike, limiter: str = "mc") -> FloatArray:
    """Limited slope (increment across a cell) from the differences ``dm`` and ``dp``."""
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
        # 2 |dm| (|dp| / (|dm| + |dp|)): no underflow of |dm| |dp| for tiny values
        mag = np.where(same, 2.0 * adm * (adp / np.where(same, adm + adp, 1.0)), 0.0)
    elif limiter == "superbee":
        mag = np.maximum(np.minimum(2.0 * adm, adp), np.minimum(adm, 2.0 * adp))
    else:
        raise ValueError(limiter)
    return np.where(same, sgn * mag, 0.0)


def advection_rhs_py(phi: FloatArray, q_face: FloatArray, dz: FloatArray, wl: FloatArray,
                     wr: FloatArray, inv_h: FloatArray, diffusion: float, limiter: str,
                     kappa: float, graded: bool) -> FloatArray:
    """``d phi / dt`` of the semi-discrete scheme (advection, plus explicit diffusion if
    ``diffusion > 0``) on a possibly non-uniform mesh, written plainly with NumPy."""
    d = np.diff(phi)
    inc = np.zeros_like(phi)
    inc[1:-1] = slope_py(d[:-1] * wl[1:-1], d[1:] * wr[1:-1], limiter)
    if graded:  # keep the face values between the neighbours (0 <= phi <= 1 on any mesh)
        cap = 2.0 * np.minimum(np.abs(d[:-1]), np.abs(d[1:]))
        inc[1:-1] = np.clip(inc[1:-1], -cap, cap)
    left = phi[:-1] + 0.5 * inc[:-1]
    right = phi[1:] - 0.5 * inc[1:]
    flux = np.zeros(phi.size + 1)
    flux[1:-1] = q_face[1:-1] * godunov_py(left, right, kappa) - diffusion * d * inv_h[1:-1]
    return -(flux[1:] - flux[:-1]) / dz


def thomas_py(lower: FloatArray, diag: FloatArray, upper: FloatArray, rhs: FloatArray
              ) -> FloatArray:
    """Solve the tridiagonal system with scipy's banded solver (the reference)."""
    from scipy.linalg import solve_banded

    n = diag.size
    ab = np.zeros((3, n))
    ab[0, 1:] = upper[:-1]
    ab[1] = diag
    ab[2, :-1] = lower[1:]
    return np.asarray(solve_banded((1, 1), ab, rhs), dtype=float)


def _diffusion_matrix(dz: FloatArray, inv_h: FloatArray, coef: float
                      ) -> tuple[FloatArray, FloatArray, FloatArray]:
    off = -coef * inv_h                     # at the faces; 0 at the walls
    return off[:-1].copy(), dz + coef * (inv_h[:-1] + inv_h[1:]), off[1:].copy()


def diffuse_py(u: FloatArray, dz: FloatArray, inv_h: FloatArray, dtd: float
               ) -> tuple[FloatArray, bool]:
    """One Crank–Nicolson step of ``phi_t = (phi_z)_z`` over ``dtd = D dt``, no-flux walls.

    Solves ``(M - dtd/2 K) x = (M + dtd/2 K) u`` (``M = diag(dz)``) and re-writes the update
    in flux form, ``u + dtd/2 (K u + K x) / dz``, so mass is conserved to round-off whatever
    the residual of the solve. Backward Euler instead (first order, but it keeps
    ``0 <= phi <= 1``) if the result leaves ``[0, 1]`` by more than round-off: Crank–Nicolson
    is not positivity-preserving for ``dtd / dz^2 > 1`` next to sharp features.
    Returns ``(new u, fell back)``.
    """
    def div_flux(v: FloatArray) -> FloatArray:    # (K v)_i: difference of the face fluxes
        f = np.zeros(v.size + 1)
        f[1:-1] = np.diff(v) * inv_h[1:-1]
        return np.diff(f)

    c = 0.5 * dtd
    ku = div_flux(u)
    lo, di, up = _diffusion_matrix(dz, inv_h, c)
    x = thomas_py(lo, di, up, dz * u + c * ku)
    new = u + c * (ku + div_flux(x)) / dz
    if new.min() >= -BOUND_TOL and new.max() <= 1.0 + BOUND_TOL:
        return np.clip(new, 0.0, 1.0), False
    lo, di, up = _diffusion_matrix(dz, inv_h, dtd)
    x = thomas_py(lo, di, up, dz * u)
    new = u + dtd * div_flux(x) / dz
    return np.clip(new, 0.0, 1.0), True      # backward Euler keeps the bounds; clip: round-off


# --- compiled kernels --------------------------------------------------------------------
@numba.njit(cache=True, inline="always", nogil=True)
def slope(dm: float, dp: float, lim: int) -> float:
    """Compiled twin of :func:`slope_py` for one cell (``lim``: integer limiter code)."""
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


@numba.njit(cache=True, inline="always", nogil=True)
def godunov(a: float, b: float, kappa: float, m: float) -> float:
    """Compiled twin of :func:`godunov_py`; ``m`` is :func:`flux_minimum` of ``kappa``."""
    x = a if a > m else m
    y = b if b < m else m
    fa = x * (x - 1.0)
    fb = y * (y - 1.0)
    if kappa != 0.0:
        fa *= 1.0 - kappa * x
        fb *= 1.0 - kappa * y
    return fa if fa > fb else fb


@numba.njit(cache=True, nogil=True)
def advection_rhs(phi: FloatArray, q_face: FloatArray, inv_dz: FloatArray, wl: FloatArray,
                  wr: FloatArray, inv_h: FloatArray, diffusion: float, lim: int, kappa: float,
                  m: float, graded: bool, out: FloatArray, sl: FloatArray, fx: FloatArray
                  ) -> None:
    """Compiled twin of :func:`advection_rhs_py`, writing into ``out``.

    Takes ``inv_dz = 1 / dz``; ``sl`` (N) and ``fx`` (N + 1) are scratch. Three plain loops
    (slopes, face fluxes, differences) so that the compiler can vectorise each.
    """
    n = phi.size
    sl[0] = 0.0
    sl[n - 1] = 0.0
    for j in range(1, n - 1):
        dm = phi[j] - phi[j - 1]
        dp = phi[j + 1] - phi[j]
        s_here = slope(dm * wl[j], dp * wr[j], lim)
        if graded:
            cap = 2.0 * min(abs(dm), abs(dp))
            s_here = min(max(s_here, -cap), cap)
        sl[j] = s_here
    fx[0] = 0.0
    fx[n] = 0.0
    for j in range(1, n):
        a = phi[j - 1] + 0.5 * sl[j - 1]
        b = phi[j] - 0.5 * sl[j]
        fx[j] = q_face[j] * godunov(a, b, kappa, m) - diffusion * (phi[j] - phi[j - 1]) * inv_h[j]
    for i in range(n):
        out[i] = -(fx[i + 1] - fx[i]) * inv_dz[i]


@numba.njit(cache=True, nogil=True)
def thomas(lower: FloatArray, diag: FloatArray, upper: FloatArray, rhs: FloatArray,
           out: FloatArray, work: FloatArray) -> None:
    """Thomas algorithm for a diagonally dominant tridiagonal system (twin of
    :func:`thomas_py`); ``lower[0]`` and ``upper[-1]`` are ignored, ``work`` is scratch."""
    n = diag.size
    beta = diag[0]
    out[0] = rhs[0] / beta
    for i in range(1, n):
        work[i] = upper[i - 1] / beta
        beta = diag[i] - lower[i] * work[i]
        out[i] = (rhs[i] - lower[i] * out[i - 1]) / beta
    for i in range(n - 2, -1, -1):
        out[i] -= work[i + 1] * out[i + 1]


@numba.njit(cache=True, nogil=True)
def thomas_factor(dz: FloatArray, inv_h: FloatArray, coef: float, lo: FloatArray,
                  cp: FloatArray, rb: FloatArray) -> None:
    """Factor ``M - coef K`` (``M = diag(dz)``, ``K`` the no-flux diffusion operator) once:
    sub-diagonal ``lo``, eliminated super-diagonal ``cp`` and inverse pivots ``rb``."""
    n = dz.size
    beta = dz[0] + coef * (inv_h[0] + inv_h[1])
    rb[0] = 1.0 / beta
    lo[0] = 0.0
    cp[0] = 0.0
    for i in range(1, n):
        lo[i] = -coef * inv_h[i]
        cp[i] = -coef * inv_h[i] * rb[i - 1]
        beta = dz[i] + coef * (inv_h[i] + inv_h[i + 1]) - lo[i] * cp[i]
        rb[i] = 1.0 / beta


@numba.njit(cache=True, nogil=True)
def thomas_solve(lo: FloatArray, cp: FloatArray, rb: FloatArray, rhs: FloatArray,
                 out: FloatArray) -> None:
    """Solve with the factors of :func:`thomas_factor` (two sweeps, no division)."""
    n = rhs.size
    out[0] = rhs[0] * rb[0]
    for i in range(1, n):
        out[i] = (rhs[i] - lo[i] * out[i - 1]) * rb[i]
    for i in range(n - 2, -1, -1):
        out[i] -= cp[i + 1] * out[i + 1]


@numba.njit(cache=True, nogil=True, inline="always")
def _div_flux(v: FloatArray, inv_h: FloatArray, i: int, n: int) -> float:
    fl = (v[i] - v[i - 1]) * inv_h[i] if i > 0 else 0.0
    fr = (v[i + 1] - v[i]) * inv_h[i + 1] if i < n - 1 else 0.0
    return fr - fl


@numba.njit(cache=True, nogil=True)
def diffuse(u: FloatArray, dz: FloatArray, inv_dz: FloatArray, inv_h: FloatArray, dtd: float,
            lo: FloatArray, cp: FloatArray, rb: FloatArray, x: FloatArray, b: FloatArray,
            s1: FloatArray, s2: FloatArray, s3: FloatArray) -> bool:
    """Compiled twin of :func:`diffuse_py`, in place on ``u``; True if it fell back to
    backward Euler. ``lo, cp, rb``: :func:`thomas_factor` of ``coef = dtd / 2``;
    ``x, b, s1, s2, s3``: scratch of the size of ``u``."""
    n = u.size
    c = 0.5 * dtd
    for i in range(n):
        b[i] = dz[i] * u[i] + c * _div_flux(u, inv_h, i, n)
    thomas_solve(lo, cp, rb, b, x)
    ok = True
    for i in range(n):   # flux form of the update; b: the new values
        b[i] = u[i] + c * (_div_flux(u, inv_h, i, n) + _div_flux(x, inv_h, i, n)) * inv_dz[i]
        ok = ok and -BOUND_TOL <= b[i] <= 1.0 + BOUND_TOL
    if ok:
        for i in range(n):
            u[i] = min(max(b[i], 0.0), 1.0)
        return False
    thomas_factor(dz, inv_h, dtd, s1, s2, s3)
    for i in range(n):
        b[i] = dz[i] * u[i]
    thomas_solve(s1, s2, s3, b, x)
    for i in range(n):
        u[i] = min(max(u[i] + dtd * _div_flux(x, inv_h, i, n) * inv_dz[i], 0.0), 1.0)
    return True


@numba.njit(cache=True, nogil=True)
def _advect(u: FloatArray, dt: float, q_face: FloatArray, inv_dz: FloatArray, wl: FloatArray,
            wr: FloatArray, inv_h: FloatArray, d_exp: float, lim: int, kappa: float, m: float,
            graded: bool, stages: int, u1: FloatArray, u2: FloatArray, k: FloatArray,
            sl: FloatArray, fx: FloatArray) -> None:
    n = u.size
    if stages == 0:   # SSP-RK3 (Shu-Osher), SSP coefficient 1
        advection_rhs(u, q_face, inv_dz, wl, wr, inv_h, d_exp, lim, kappa, m, graded, k, sl, fx)
        for i in range(n):
            u1[i] = u[i] + dt * k[i]
        advection_rhs(u1, q_face, inv_dz, wl, wr, inv_h, d_exp, lim, kappa, m, graded, k, sl,
                      fx)
        for i in range(n):
            u2[i] = 0.75 * u[i] + 0.25 * (u1[i] + dt * k[i])
        advection_rhs(u2, q_face, inv_dz, wl, wr, inv_h, d_exp, lim, kappa, m, graded, k, sl,
                      fx)
        for i in range(n):
            u[i] = u[i] / 3.0 + (2.0 / 3.0) * (u2[i] + dt * k[i])
        return
    # SSPRK(s, 2) (Ketcheson 2008): s - 1 forward-Euler stages of dt / (s - 1), then the
    # average with the start; SSP coefficient s - 1
    h = dt / (stages - 1)
    for i in range(n):
        u1[i] = u[i]
    for _ in range(stages):
        advection_rhs(u1, q_face, inv_dz, wl, wr, inv_h, d_exp, lim, kappa, m, graded, k, sl,
                      fx)
        for i in range(n):
            u1[i] += h * k[i]
    a = 1.0 / stages
    for i in range(n):
        u[i] = a * u[i] + (1.0 - a) * u1[i]


@numba.njit(cache=True, nogil=True)
def run(phi0: FloatArray, q_face: FloatArray, dz: FloatArray, wl: FloatArray, wr: FloatArray,
        inv_h: FloatArray, graded: bool, diffusion: float, implicit: bool, lim: int,
        kappa: float, m: float, stages: int, times: FloatArray, dt_max: float, seg: FloatArray,
        tol: float, out: FloatArray, work: FloatArray) -> tuple[int, float, int]:
    """The time loop (twin of :func:`run_py`): ``phi`` at ``times`` into ``out``.

    Each step of ``dt <= dt_max`` (the last one of an interval lands on the output time) is
    the limited advection by SSP Runge–Kutta (``stages = 0``: SSP-RK3; ``s >= 2``:
    SSPRK(s, 2)). With ``implicit`` diffusion it is Strang-split, ``C(dt/2) A(dt) C(dt/2)``
    with ``C`` a Crank–Nicolson step (:func:`diffuse`); the two half-steps between consecutive
    advection steps are taken as one step ``C(dt)`` (still second order, half the work), and
    the full symmetric form is restored at every output time. Returns ``(steps, t_seg, fallbacks)``:
    ``t_seg`` is the first time the L1 distance to ``seg`` reaches ``tol`` (linear
    interpolation inside the step; NaN if never), ``fallbacks`` the number of diffusion steps
    done by backward Euler because Crank–Nicolson left ``[0, 1]``. ``work``: scratch of
    shape ``(15, N + 1)``.
    """
    n = phi0.size
    u, u1, u2, k, sl = work[0, :n], work[1, :n], work[2, :n], work[3, :n], work[4, :n]
    fx, inv_dz, x, b = work[5], work[6, :n], work[7, :n], work[8, :n]
    lo, cp, rb = work[9, :n], work[10, :n], work[11, :n]
    s1, s2, s3 = work[12, :n], work[13, :n], work[14, :n]
    for i in range(n):
        u[i] = phi0[i]
        inv_dz[i] = 1.0 / dz[i]
    split = implicit and diffusion > 0.0
    d_exp = 0.0 if implicit else diffusion
    factored = -1.0
    carry = 0.0              # diffusion time owed from the previous step (Strang)
    t = 0.0
    steps = 0
    fallbacks = 0
    t_seg = np.nan
    d_prev = 0.0
    for i in range(n):
        d_prev += abs(u[i] - seg[i]) * dz[i]
    if d_prev <= tol:
        t_seg = 0.0
    for mm in range(times.size):
        t_out = times[mm]
        while t < t_out:
            dt = t_out - t
            last = True
            if dt > dt_max * (1.0 + 1e-12):
                dt = dt_max
                last = False
            if split:
                tau = (carry + 0.5 * dt) * diffusion
                if tau != factored:
                    thomas_factor(dz, inv_h, 0.5 * tau, lo, cp, rb)
                    factored = tau
                fallbacks += diffuse(u, dz, inv_dz, inv_h, tau, lo, cp, rb, x, b, s1, s2, s3)
            _advect(u, dt, q_face, inv_dz, wl, wr, inv_h, d_exp, lim, kappa, m, graded, stages,
                    u1, u2, k, sl, fx)
            carry = 0.5 * dt
            if split and last:
                tau = carry * diffusion
                if tau != factored:
                    thomas_factor(dz, inv_h, 0.5 * tau, lo, cp, rb)
                    factored = tau
                fallbacks += diffuse(u, dz, inv_dz, inv_h, tau, lo, cp, rb, x, b, s1, s2, s3)
                carry = 0.0
            d = 0.0
            for i in range(n):
                d += abs(u[i] - seg[i]) * dz[i]
            t_new = t_out if last else t + dt
            if np.isnan(t_seg) and d <= tol:
                t_seg = t + dt * (d_prev - tol) / (d_prev - d) if d_prev > d else t_new
            d_prev = d
            t = t_new
            steps += 1
        for i in range(n):
            out[mm, i] = u[i]
    return steps, t_seg, fallbacks


def run_py(phi0: FloatArray, q_face: FloatArray, dz: FloatArray, wl: FloatArray,
           wr: FloatArray, inv_h: FloatArray, graded: bool, diffusion: float, implicit: bool,
           limiter: str, kappa: float, stages: int, times: FloatArray, dt_max: float,
           seg: FloatArray, tol: float,
           source: Callable[[FloatArray, float], FloatArray] | None = None,
           z: FloatArray | None = None) -> tuple[FloatArray, int, float, int]:
    """The same time loop on the NumPy references (slow; for tests and small grids).

    ``source(z, t)``, optional, adds a source term evaluated at the cell centres ``z`` in each
    Runge–Kutta stage (for manufactured solutions; the compiled loop has none).
    """
    out = np.empty((times.size, phi0.size))
    u = phi0.copy()
    split = implicit and diffusion > 0.0
    d_exp = 0.0 if implicit else diffusion
    t, steps, fallbacks, t_seg, carry = 0.0, 0, 0, math.nan, 0.0
    d_prev = float((np.abs(u - seg) * dz).sum())
    if d_prev <= tol:
        t_seg = 0.0

    def rhs(v: FloatArray, ts: float) -> FloatArray:
        r = advection_rhs_py(v, q_face, dz, wl, wr, inv_h, d_exp, limiter, kappa, graded)
        if source is None:
            return r
        return np.asarray(r + source(np.asarray(z), ts), dtype=float)

    def diffusion_step(v: FloatArray, tau: float) -> FloatArray:
        nonlocal fallbacks
        v, fell = diffuse_py(v, dz, inv_h, tau * diffusion)
        fallbacks += int(fell)
        return v

    for mm, t_out in enumerate(times):
        while t < t_out:
            dt, last = t_out - t, True
            if dt > dt_max * (1.0 + 1e-12):
                dt, last = dt_max, False
            if split:
                u = diffusion_step(u, carry + 0.5 * dt)
            if stages == 0:
                u1 = u + dt * rhs(u, t)
                u2 = 0.75 * u + 0.25 * (u1 + dt * rhs(u1, t + dt))
                u = u / 3.0 + (2.0 / 3.0) * (u2 + dt * rhs(u2, t + 0.5 * dt))
            else:
                h, v = dt / (stages - 1), u.copy()
                for i in range(stages):
                    v = v + h * rhs(v, t + i * h)
                u = u / stages + (1.0 - 1.0 / stages) * v
            carry = 0.5 * dt
            if split and last:
                u, carry = diffusion_step(u, carry), 0.0
            d = float((np.abs(u - seg) * dz).sum())
            t_new = t_out if last else t + dt
            if math.isnan(t_seg) and d <= tol:
                t_seg = t + dt * (d_prev - tol) / (d_prev - d) if d_prev > d else t_new
            d_prev, t, steps = d, t_new, steps + 1
        out[mm] = u
    return out, steps, t_seg, fallbacks

