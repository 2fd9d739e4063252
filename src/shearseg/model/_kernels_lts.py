"""Compiled kernels of local time stepping (``scheme="hancock-lts"``), beside their reference.

The one-step MUSCL–Hancock scheme (limited reconstruction, a half-step prediction of the face
values, the exact Godunov flux at the midpoint of each face's interval) with local time
stepping in powers of two; :func:`run_lts_py` is the readable reference of the compiled
:func:`run_lts`. ``level`` = 0 everywhere (``scheme="hancock"``) is the global-step scheme.
Helpers (:func:`slope`, :func:`godunov`, the Crank–Nicolson step) come from
:mod:`shearseg.model._kernels`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from ._kernels import (
    diffuse,
    diffuse_py,
    godunov,
    godunov_py,
    slope,
    slope_py,
    thomas_factor,
)

__all__ = ["SAFE", "clamps_py", "lts_prepare_py", "run_lts_py", "run_lts"]

FloatArray = NDArray[np.float64]


# --- one-step MUSCL-Hancock with local time stepping --------------------------------------
# Each cell i advances with its own step dt0 * 2**level[i]; a face takes the finer step of its
# two cells. Over a macro step dt0 * 2**L the micro-steps k = 0 .. 2**L - 1 run three phases:
# (1) the cells whose step ends at t = k dt0 add the flux integrals gathered over it,
# (2) the cells starting a step at t reconstruct (limited slope from the neighbours' values
#     at t: a cell in mid-step enters by its Hancock prediction u + (t - t0) r),
# (3) the faces starting an interval at t add q G(a, b) dt_face to both cells, with a, b the
#     face values predicted to the interval's midpoint (second order in time). The same number
#     leaves one cell and enters the other, so mass is conserved to round-off whatever the
#     levels. Bounds: a cell's own face values are clamped (:func:`clamps_py`) so that its
#     outflow over its step cannot exceed its content (|G(a, b)| <= min(b, 1/4) and
#     <= min(1 - a, 1/4) for a, b in [0, 1]): 0 <= phi <= 1 for every step, level and
#     Courant number; below Courant 1 the clamps act only where phi is within Courant / 4 of
#     0 or 1.

#: Floating-point licences of the compiled macro steps: fused multiply-adds, no NaN or
#: infinity, signless zeros; no reassociation (every sum keeps its order, so the fluxes
#: still leave one cell and enter the other unchanged). 10 % faster; results within 1e-14
#: of the strict arithmetic (measured on the paper problem).
FASTMATH = {"contract", "nnan", "ninf", "nsz"}

#: Safety factor of the clamps: a relative margin far above the round-off of an update.
SAFE = 1.0 - 1e-12


def lts_prepare_py(q_face: FloatArray, dz: FloatArray, level: NDArray[np.int64], dt0: float
                   ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per-cell step ``dt0 2**level`` and the clamp factors ``SAFE dz / (dt q)`` of its left
    and right faces (``1e300`` where ``q`` is 0: no limit)."""
    qw = q_face.copy()
    qw[0] = qw[-1] = 0.0
    dtc = dt0 * np.exp2(level.astype(float))
    with np.errstate(divide="ignore"):
        cl = np.where(qw[:-1] > 0, dz / (dtc * qw[:-1]) * SAFE, 1e300)
        cr = np.where(qw[1:] > 0, dz / (dtc * qw[1:]) * SAFE, 1e300)
    return dtc, cl, cr


def clamps_py(u: FloatArray, cl: FloatArray, cr: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Largest left and smallest right face value of a cell whose outflow over its step may
    not exceed its content ``u`` (left face) or its room ``1 - u`` (right face).

    For ``a, b`` in [0, 1] and any ``kappa``, ``|G(a, b)| <= min(b, 1/4)`` and
    ``<= min(1 - a, 1/4)``; with ``c = u dz / (dt q_L)`` (``cl = dz / (dt q_L)``) the outflow
    through the left face over the step is at most ``u dz`` if ``c >= 1/4`` or ``b <= c``;
    the right face symmetrically with ``1 - u`` and ``cr``. ``cl``, ``cr`` include the
    margin :data:`SAFE` (:func:`lts_prepare_py`).
    """
    c_l = u * cl
    c_r = (1.0 - u) * cr
    return np.where(c_l >= 0.25, 1.0, c_l), np.where(c_r >= 0.25, 0.0, 1.0 - c_r)


def run_lts_py(phi0: FloatArray, q_face: FloatArray, dz: FloatArray, wl: FloatArray,
               wr: FloatArray, inv_h: FloatArray, graded: bool, diffusion: float, limiter: str,
               kappa: float, level: NDArray[np.int64], times: FloatArray, dt0_max: float,
               seg: FloatArray, tol: float,
               source: Callable[[FloatArray, Any], FloatArray] | None = None,
               z: FloatArray | None = None) -> tuple[FloatArray, int, float, int, int]:
    """MUSCL-Hancock with local time stepping, written plainly (the reference of
    :func:`run_lts`); ``level`` = 0 everywhere is the global-step scheme.

    Each output interval is cut into equal macro steps of ``dt0 2**L <= dt0_max 2**L``
    (``L = level.max()``); with ``diffusion > 0`` a Crank–Nicolson half-step is taken on each
    side of every macro step (Strang). ``source(z, t)``, optional, is added to the predictor
    and, at the midpoint of its step, to each cell's update (manufactured solutions; ``t``
    is a number or, for the updates, the array of the cells' midpoint times).
    Returns ``(phi at times, micro-steps, t_seg, fallbacks, cell updates)``.
    """
    n = phi0.size
    big = int(level.max())
    nsub = 1 << big
    qw = q_face.copy()
    qw[0] = qw[-1] = 0.0
    inv_dz = 1.0 / dz
    flev = np.minimum(level[:-1], level[1:])          # interior faces 1 .. n - 1
    u, acc, t0 = phi0.copy(), np.zeros(n), np.zeros(n)
    fl, fr, r, hil, lor = (np.zeros(n) for _ in range(5))
    out = np.empty((times.size, n))
    split = diffusion > 0.0
    t, micro, cell_steps, fallbacks, t_seg, carry = 0.0, 0, 0, 0, math.nan, 0.0
    d_prev = float((np.abs(u - seg) * dz).sum())
    if d_prev <= tol:
        t_seg = 0.0

    def f(p: FloatArray) -> FloatArray:
        return p * (p - 1.0) * (1.0 - kappa * p) if kappa != 0.0 else p * (p - 1.0)

    def finish(ends: NDArray[np.bool_], tt: float, dtc: FloatArray) -> None:
        u[ends] -= acc[ends] * inv_dz[ends]
        if source is not None:   # midpoint rule over each cell's own step
            u[ends] += (dtc * source(np.asarray(z), tt - 0.5 * dtc))[ends]
        acc[ends] = 0.0
        t0[ends] = tt

    for mm, t_out in enumerate(times):
        if t_out > t:
            nmac = max(1, math.ceil((t_out - t) / (dt0_max * nsub) * (1.0 - 1e-12)))
            dt0 = (t_out - t) / (nmac * nsub)
            dtc, cl, cr = lts_prepare_py(q_face, dz, level, dt0)
            for p in range(nmac):
                tm = t + p * nsub * dt0
                if split:
                    u, fell = diffuse_py(u, dz, inv_h, (carry + 0.5 * nsub * dt0) * diffusion)
                    fallbacks += int(fell)
                t0[:] = tm          # every step starts at tm + (a multiple of dt0)
                for k in range(nsub):
                    tk = tm + k * dt0
                    a = big if k == 0 else (k & -k).bit_length() - 1   # trailing zeros of k
                    act = level <= a
                    if k > 0:
                        finish(act, tk, dtc)
                    # (2) reconstruct the active cells from the neighbours' values at tk
                    v = u + (tk - t0) * r       # = u where the cell starts a step (t0 = tk)
                    d = np.diff(v)
                    inc = np.zeros(n)
                    inc[1:-1] = slope_py(d[:-1] * wl[1:-1], d[1:] * wr[1:-1], limiter)
                    if graded:
                        cap = 2.0 * np.minimum(np.abs(d[:-1]), np.abs(d[1:]))
                        inc[1:-1] = np.minimum(np.maximum(inc[1:-1], -cap), cap)
                    new_l, new_r = u - 0.5 * inc, u + 0.5 * inc
                    rate = -(qw[1:] * f(new_r) - qw[:-1] * f(new_l)) * inv_dz
                    if source is not None:
                        rate = rate + source(np.asarray(z), tk)
                    fl[act], fr[act], r[act] = new_l[act], new_r[act], rate[act]
                    hil[act], lor[act] = clamps_py(u[act], cl[act], cr[act])
                    # (3) fluxes over the faces starting an interval at tk
                    j = np.nonzero(flev <= a)[0] + 1
                    dtf = dt0 * np.exp2(flev[j - 1].astype(float))
                    # time from each cell's step start to the interval's midpoint
                    left = np.minimum(np.maximum(
                        fr[j - 1] + (0.5 * dtf + (tk - t0[j - 1])) * r[j - 1], lor[j - 1]), 1.0)
                    right = np.maximum(np.minimum(
                        fl[j] + (0.5 * dtf + (tk - t0[j])) * r[j], hil[j]), 0.0)
                    flux = np.zeros(n + 1)
                    flux[j] = (q_face[j] * dtf) * godunov_py(left, right, kappa)
                    acc += flux[1:] - flux[:-1]
                    micro += 1
                    cell_steps += int(act.sum())
                t_end = t_out if p == nmac - 1 else tm + nsub * dt0
                finish(np.ones(n, dtype=bool), t_end, dtc)
                carry = 0.5 * nsub * dt0
                if split and p == nmac - 1:
                    u, fell = diffuse_py(u, dz, inv_h, carry * diffusion)
                    fallbacks += int(fell)
                    carry = 0.0
                dd = float((np.abs(u - seg) * dz).sum())
                if math.isnan(t_seg) and dd <= tol:
                    t_seg = tm + nsub * dt0 * (d_prev - tol) / (d_prev - dd) if d_prev > dd \
                        else t_end
                d_prev = dd
            t = float(t_out)
        out[mm] = u
    return out, micro, t_seg, fallbacks, cell_steps


# The compiled macro step keeps per cell only half the limited slope (``sl``: the step from
# the average to a face value; halving is exact, so the numbers are the reference's) and the
# Hancock rate ``r``; face values ``u -/+ sl`` and the clamps are recomputed where used (the same
# expressions as the reference, so the same numbers: ``u`` of a cell does not change between
# its reconstruction and the end of its step). Each loop runs over views from index 0 (with a
# run-time start the compiler keeps a wrap-around test per access and does not vectorise),
# and the limiter, grading and kappa enter as constants of a copy of the loop (no branches):
# together 4-5x faster than one general loop.
@numba.njit(cache=True, nogil=True)
def _slope_sel(dm: float, dp: float, lim: int) -> float:
    """:func:`slope` (minmod, MC or superbee, ``lim`` a constant) with selects for branches,
    so that a loop of it vectorises; equal to :func:`slope` (up to the sign of a zero)."""
    adm, adp = abs(dm), abs(dp)
    if lim == 0:
        mag = adm if adm < adp else adp
    elif lim == 1:
        x, y, h = 2.0 * adm, 2.0 * adp, 0.5 * (adm + adp)
        mag = x if x < y else y
        mag = mag if mag < h else h
    else:
        x, y = 2.0 * adm, 2.0 * adp
        p1 = x if x < adp else adp
        p2 = adm if adm < y else y
        mag = p1 if p1 > p2 else p2
    mag = mag if dm * dp > 0.0 else 0.0
    return mag if dm > 0.0 else -mag


@numba.njit(cache=True, nogil=True)
def _edge_slope(u: FloatArray, t0: FloatArray, r: FloatArray, wl: FloatArray, wr: FloatArray,
                graded: bool, lim: int, i: int, tk: float) -> float:
    """Slope of cell ``i`` with the neighbours' values at ``tk``: ``u + (tk - t0) r`` (their
    prediction if in mid-step, exactly ``u`` if they start a step at ``tk``)."""
    dm = u[i] - (u[i - 1] + (tk - t0[i - 1]) * r[i - 1])
    dp = (u[i + 1] + (tk - t0[i + 1]) * r[i + 1]) - u[i]
    s = slope(dm * wl[i], dp * wr[i], lim)
    if graded:
        cap = 2.0 * min(abs(dm), abs(dp))
        s = min(max(s, -cap), cap)
    return s


@numba.njit(cache=True, nogil=True)
def _interior(u: FloatArray, sl: FloatArray, wl: FloatArray, wr: FloatArray, i0: int, i1: int,
              lim: int, fast: bool, graded: bool) -> None:
    if i1 <= i0:
        return
    um, uc, up, out = u[i0 - 1:i1 - 1], u[i0:i1], u[i0 + 1:i1 + 1], sl[i0:i1]
    if fast:            # equal cells (wl = wr = 1), minmod / MC / superbee
        for k in range(i1 - i0):
            out[k] = 0.5 * _slope_sel(uc[k] - um[k], up[k] - uc[k], lim)
        return
    wa, wb = wl[i0:i1], wr[i0:i1]
    for k in range(i1 - i0):
        dm = uc[k] - um[k]
        dp = up[k] - uc[k]
        s = slope(dm * wa[k], dp * wb[k], lim)
        if graded:
            cap = 2.0 * min(abs(dm), abs(dp))
            s = min(max(s, -cap), cap)
        out[k] = 0.5 * s


@numba.njit(cache=True, nogil=True)
def _rates(u: FloatArray, sl: FloatArray, r: FloatArray, qw: FloatArray, inv_dz: FloatArray,
           kappa: float, lo: int, hi: int) -> None:
    uc, s, rr = u[lo:hi], sl[lo:hi], r[lo:hi]
    qa, qb, iz = qw[lo:hi], qw[lo + 1:hi + 1], inv_dz[lo:hi]
    for k in range(hi - lo):
        a = uc[k] - s[k]
        b = uc[k] + s[k]
        f_l = a * (a - 1.0)
        f_r = b * (b - 1.0)
        if kappa != 0.0:
            f_l *= 1.0 - kappa * a
            f_r *= 1.0 - kappa * b
        rr[k] = -(qb[k] * f_r - qa[k] * f_l) * iz[k]


@numba.njit(cache=True, nogil=True)
def _lts_reconstruct(u: FloatArray, t0: FloatArray, sl: FloatArray, r: FloatArray,
                     qw: FloatArray, inv_dz: FloatArray, wl: FloatArray, wr: FloatArray,
                     graded: bool, lim: int, kappa: float, lo: int, hi: int, tk: float) -> None:
    """Phase 2 for the cells ``lo <= i < hi``: limited slopes and Hancock rates. Inside the
    range every neighbour starts a step at ``tk``, so only the two end cells need the
    neighbours' predictions."""
    n = u.size
    a0, a1 = max(lo, 1), min(hi, n - 1)
    e0 = _edge_slope(u, t0, r, wl, wr, graded, lim, a0, tk) if a0 < a1 else 0.0
    e1 = _edge_slope(u, t0, r, wl, wr, graded, lim, a1 - 1, tk) if a1 - 1 > a0 else 0.0
    fast = not graded and lim in (0, 1, 3)
    if fast and lim == 1:
        _interior(u, sl, wl, wr, a0 + 1, a1 - 1, 1, True, False)
    elif fast and lim == 3:
        _interior(u, sl, wl, wr, a0 + 1, a1 - 1, 3, True, False)
    elif fast:
        _interior(u, sl, wl, wr, a0 + 1, a1 - 1, 0, True, False)
    else:
        _interior(u, sl, wl, wr, a0 + 1, a1 - 1, lim, False, graded)
    if a0 < a1:
        sl[a0] = 0.5 * e0
    if a1 - 1 > a0:
        sl[a1 - 1] = 0.5 * e1
    if lo == 0:
        sl[0] = 0.0
    if hi == n:
        sl[n - 1] = 0.0
    if kappa == 0.0:
        _rates(u, sl, r, qw, inv_dz, 0.0, lo, hi)
    else:
        _rates(u, sl, r, qw, inv_dz, kappa, lo, hi)


@numba.njit(cache=True, nogil=True)
def _face_fluxes(u: FloatArray, t0: FloatArray, sl: FloatArray, r: FloatArray,
                 cl: FloatArray, cr: FloatArray, qdt: FloatArray, dtf: FloatArray,
                 flux: FloatArray, kappa: float, m: float, lo: int, hi: int, tk: float
                 ) -> None:
    ua, ub, sa, sb = u[lo - 1:hi - 1], u[lo:hi], sl[lo - 1:hi - 1], sl[lo:hi]
    ta, tb, ra, rb = t0[lo - 1:hi - 1], t0[lo:hi], r[lo - 1:hi - 1], r[lo:hi]
    ca, cb, qd, df, out = cr[lo - 1:hi - 1], cl[lo:hi], qdt[lo:hi], dtf[lo:hi], flux[lo:hi]
    for k in range(hi - lo):
        h = 0.5 * df[k]
        # the clamps of clamps_py, min / max written as selects (they vectorise)
        c_r = (1.0 - ua[k]) * ca[k]
        lo_r = 0.0 if c_r >= 0.25 else 1.0 - c_r
        c_l = ub[k] * cb[k]
        hi_l = 1.0 if c_l >= 0.25 else c_l
        x = (ua[k] + sa[k]) + (h + (tk - ta[k])) * ra[k]
        x = x if x > lo_r else lo_r
        x = x if x < 1.0 else 1.0
        y = (ub[k] - sb[k]) + (h + (tk - tb[k])) * rb[k]
        y = y if y < hi_l else hi_l
        y = y if y > 0.0 else 0.0
        out[k] = qd[k] * godunov(x, y, kappa, m)


@numba.njit(cache=True, nogil=True)
def _lts_fluxes(u: FloatArray, acc: FloatArray, t0: FloatArray, sl: FloatArray,
                r: FloatArray, cl: FloatArray, cr: FloatArray, qdt: FloatArray,
                dtf: FloatArray, flux: FloatArray, kappa: float, m: float, lo: int, hi: int,
                tk: float) -> None:
    """Phase 3 for the faces ``lo <= j < hi`` (``1 <= lo``, ``hi <= N``): the flux integral
    ``q G dt_face`` (``qdt = q dt_face``) over each face's interval into ``flux``, then into
    the cells on both sides."""
    if kappa == 0.0:
        _face_fluxes(u, t0, sl, r, cl, cr, qdt, dtf, flux, 0.0, 0.5, lo, hi, tk)
    else:
        _face_fluxes(u, t0, sl, r, cl, cr, qdt, dtf, flux, kappa, m, lo, hi, tk)
    acc[lo - 1] += flux[lo]
    ac, fa, fb = acc[lo:hi - 1], flux[lo:hi - 1], flux[lo + 1:hi]
    for k in range(hi - 1 - lo):
        ac[k] += fb[k] - fa[k]
    acc[hi - 1] -= flux[hi - 1]


@numba.njit(cache=True, nogil=True, fastmath=FASTMATH)
def _lts_macro(u: FloatArray, acc: FloatArray, t0: FloatArray, sl: FloatArray, r: FloatArray,
               cl: FloatArray, cr: FloatArray, qdt: FloatArray, qw: FloatArray,
               inv_dz: FloatArray, wl: FloatArray, wr: FloatArray, dtf: FloatArray,
               flux: FloatArray, graded: bool, lim: int, kappa: float, m: float,
               runs: NDArray[np.int64], start: NDArray[np.int64], fruns: NDArray[np.int64],
               fstart: NDArray[np.int64], big: int, tm: float, dt0: float, t_end: float) -> int:
    """One macro step ``tm -> t_end = tm + dt0 2**big`` of :func:`run_lts_py` (phases 1-3 of
    the comment above). ``runs[start[a]:start[a + 1]]`` (rows ``lo, hi``) are the maximal
    ranges of cells of level ``<= a``; ``fruns`` / ``fstart`` the same for the interior
    faces. Returns the number of cell updates."""
    n = u.size
    nsub = 1 << big
    updates = 0
    for i in range(n):
        t0[i] = tm
    for k in range(nsub):
        tk = tm + k * dt0
        a = big
        if k > 0:
            a = 0
            kk = k
            while kk & 1 == 0:
                kk >>= 1
                a += 1
            for g in range(start[a], start[a + 1]):
                lo, hi = runs[g, 0], runs[g, 1]
                uc, ac, iz, tc = u[lo:hi], acc[lo:hi], inv_dz[lo:hi], t0[lo:hi]
                for i in range(hi - lo):
                    uc[i] -= ac[i] * iz[i]
                    ac[i] = 0.0
                    tc[i] = tk
        for g in range(start[a], start[a + 1]):
            _lts_reconstruct(u, t0, sl, r, qw, inv_dz, wl, wr, graded, lim, kappa,
                             runs[g, 0], runs[g, 1], tk)
            updates += runs[g, 1] - runs[g, 0]
        for g in range(fstart[a], fstart[a + 1]):
            _lts_fluxes(u, acc, t0, sl, r, cl, cr, qdt, dtf, flux, kappa, m, fruns[g, 0],
                        fruns[g, 1], tk)
    for i in range(n):
        u[i] -= acc[i] * inv_dz[i]
        acc[i] = 0.0
        t0[i] = t_end
    return updates


# Levels that never fall with the index (q falling with height: the exponential profiles)
# make every set of active cells a range from the bottom wall, [0, hi); the loops then run
# from a constant start with plain indexing (no views to build: the work per micro-step drops
# from ~240 ns to ~100 ns).
@numba.njit(cache=True, nogil=True)
def _mono_cells(u: FloatArray, sl: FloatArray, r: FloatArray, qw: FloatArray,
                inv_dz: FloatArray, wl: FloatArray, wr: FloatArray, i1: int, lim: int,
                fast: bool, graded: bool, kappa: float) -> None:
    """Slopes and Hancock rates of the cells ``1 <= i < i1`` (one loop)."""
    for i in range(1, i1):
        dm = u[i] - u[i - 1]
        dp = u[i + 1] - u[i]
        if fast:
            s = _slope_sel(dm, dp, lim)
        else:
            s = slope(dm * wl[i], dp * wr[i], lim)
            if graded:
                cap = 2.0 * min(abs(dm), abs(dp))
                s = min(max(s, -cap), cap)
        sl[i] = 0.5 * s
        _one_rate(u, sl, r, qw, inv_dz, kappa, i)


@numba.njit(cache=True, nogil=True)
def _one_rate(u: FloatArray, sl: FloatArray, r: FloatArray, qw: FloatArray,
              inv_dz: FloatArray, kappa: float, i: int) -> None:
    a = u[i] - sl[i]
    b = u[i] + sl[i]
    f_l = a * (a - 1.0)
    f_r = b * (b - 1.0)
    if kappa != 0.0:
        f_l *= 1.0 - kappa * a
        f_r *= 1.0 - kappa * b
    r[i] = -(qw[i + 1] * f_r - qw[i] * f_l) * inv_dz[i]


@numba.njit(cache=True, nogil=True)
def _mono_face(ua: float, sa: float, ra: float, ha: float, ca: float, ub: float, sb: float,
               rb: float, hb: float, cb: float, qd: float, kappa: float, m: float) -> float:
    """``q G dt`` of one face from the cells' values, slopes, rates, times to the interval's
    midpoint and clamp factors (left cell ``a``, right cell ``b``)."""
    c_r = (1.0 - ua) * ca               # the clamps of clamps_py, min / max as selects
    lo_r = 0.0 if c_r >= 0.25 else 1.0 - c_r
    c_l = ub * cb
    hi_l = 1.0 if c_l >= 0.25 else c_l
    x = (ua + sa) + ha * ra
    x = x if x > lo_r else lo_r
    x = x if x < 1.0 else 1.0
    y = (ub - sb) + hb * rb
    y = y if y < hi_l else hi_l
    y = y if y > 0.0 else 0.0
    return qd * godunov(x, y, kappa, m)


@numba.njit(cache=True, nogil=True)
def _mono_fluxes(u: FloatArray, sl: FloatArray, r: FloatArray, cl: FloatArray,
                 cr: FloatArray, qdt: FloatArray, hdf: FloatArray, acc: FloatArray,
                 kappa: float, m: float, jhi: int) -> float:
    """Fluxes of the faces ``1 <= j < jhi`` between cells starting a step together (time to
    the midpoint: half the face's step, ``hdf``), gathered into the cells as they come;
    returns the last one (still owed by cell ``jhi - 1``)."""
    prev = 0.0
    for j in range(1, jhi):
        f = _mono_face(u[j - 1], sl[j - 1], r[j - 1], hdf[j], cr[j - 1], u[j], sl[j], r[j],
                       hdf[j], cl[j], qdt[j], kappa, m)
        acc[j - 1] += f - prev           # into both cells (the same sums as _lts_fluxes)
        prev = f
    return prev


@numba.njit(cache=True, nogil=True, fastmath=FASTMATH)
def _lts_macro_mono(u: FloatArray, acc: FloatArray, sl: FloatArray, r: FloatArray,
                    cl: FloatArray, cr: FloatArray, qdt: FloatArray, hdf: FloatArray,
                    qw: FloatArray, inv_dz: FloatArray, wl: FloatArray, wr: FloatArray,
                    level: NDArray[np.int64], graded: bool, lim: int, kappa: float,
                    m: float, top: NDArray[np.int64], big: int, tm: float, dt0: float) -> int:
    """:func:`_lts_macro` for levels that never fall with the index: the cells of level
    ``<= a`` are ``[0, top[a])``, and only cell ``top[a]`` (above them, in mid-step) enters
    by its prediction; its step began at micro-step ``k`` rounded down to a multiple of
    ``2**level``, so no start times are stored."""
    n = u.size
    nsub = 1 << big
    updates = 0
    fast = not graded and lim in (0, 1, 3)
    for k in range(nsub):
        tk = tm + k * dt0
        a = big
        if k > 0:
            a = 0
            kk = k
            while kk & 1 == 0:
                kk >>= 1
                a += 1
        hi = top[a]
        if k > 0:
            for i in range(hi):
                u[i] -= acc[i] * inv_dz[i]
                acc[i] = 0.0
        # (2) slopes and rates; cell hi - 1 sees the prediction of cell hi above it
        last = hi - 1 if hi < n else n - 1
        dt_up = 0.0
        if hi < n:
            dt_up = tk - (tm + (k & ~((1 << level[hi]) - 1)) * dt0)
        e = 0.0
        if 0 < last < n - 1:
            dm = u[last] - u[last - 1]
            dp = (u[last + 1] + dt_up * r[last + 1]) - u[last]
            if fast:
                e = _slope_sel(dm, dp, lim)
            else:
                e = slope(dm * wl[last], dp * wr[last], lim)
                if graded:
                    cap = 2.0 * min(abs(dm), abs(dp))
                    e = min(max(e, -cap), cap)
        if kappa == 0.0 and fast and lim == 1:
            _mono_cells(u, sl, r, qw, inv_dz, wl, wr, last, 1, True, False, 0.0)
        elif kappa == 0.0 and fast and lim == 3:
            _mono_cells(u, sl, r, qw, inv_dz, wl, wr, last, 3, True, False, 0.0)
        elif kappa == 0.0 and fast:
            _mono_cells(u, sl, r, qw, inv_dz, wl, wr, last, 0, True, False, 0.0)
        else:
            _mono_cells(u, sl, r, qw, inv_dz, wl, wr, last, lim, False, graded, kappa)
        sl[0] = 0.0
        sl[last] = 0.5 * e
        _one_rate(u, sl, r, qw, inv_dz, kappa, 0)
        if last > 0:
            _one_rate(u, sl, r, qw, inv_dz, kappa, last)
        updates += hi
        # (3) the faces between active cells, then the one above them
        if kappa == 0.0:
            prev = _mono_fluxes(u, sl, r, cl, cr, qdt, hdf, acc, 0.0, 0.5, hi)
        else:
            prev = _mono_fluxes(u, sl, r, cl, cr, qdt, hdf, acc, kappa, m, hi)
        if hi < n:
            f = _mono_face(u[hi - 1], sl[hi - 1], r[hi - 1], hdf[hi], cr[hi - 1], u[hi],
                           sl[hi], r[hi], hdf[hi] + dt_up, cl[hi], qdt[hi], kappa, m)
            acc[hi - 1] += f - prev
            acc[hi] -= f
        else:
            acc[hi - 1] -= prev
    for i in range(n):
        u[i] -= acc[i] * inv_dz[i]
        acc[i] = 0.0
    return updates


@numba.njit(cache=True, nogil=True)
def run_lts(phi0: FloatArray, q_face: FloatArray, dz: FloatArray, wl: FloatArray,
            wr: FloatArray, inv_h: FloatArray, graded: bool, diffusion: float, lim: int,
            kappa: float, m: float, level: NDArray[np.int64], runs: NDArray[np.int64],
            start: NDArray[np.int64], fruns: NDArray[np.int64], fstart: NDArray[np.int64],
            times: FloatArray, dt0_max: float, seg: FloatArray, tol: float, out: FloatArray,
            work: FloatArray) -> tuple[int, float, int, int]:
    """Compiled twin of :func:`run_lts_py` (``lim``: integer limiter code, ``m``:
    :func:`flux_minimum`); ``work``: scratch of shape ``(24, N + 1)``. Returns
    ``(micro-steps, t_seg, fallbacks, cell updates)``."""
    n = phi0.size
    u, acc, t0, sl, r = work[0, :n], work[1, :n], work[2, :n], work[3, :n], work[4, :n]
    cl, cr, qdt = work[5, :n], work[6, :n], work[7]
    inv_dz, qw, dtc = work[10, :n], work[11], work[12, :n]
    x, b, lo, cp, rb = work[13, :n], work[14, :n], work[15, :n], work[16, :n], work[17, :n]
    s1, s2, s3 = work[18, :n], work[19, :n], work[20, :n]
    dtf, flux, hdf = work[21], work[22], work[23]
    big = 0
    for i in range(n):
        u[i] = phi0[i]
        acc[i] = 0.0
        t0[i] = 0.0
        r[i] = 0.0
        inv_dz[i] = 1.0 / dz[i]
        big = max(big, level[i])
    for j in range(n + 1):
        qw[j] = q_face[j] if 0 < j < n else 0.0
    nsub = 1 << big
    # levels that never fall with the index: the active cells are [0, top[a])
    mono = start[big + 1] == big + 1 and runs[0, 0] == 0
    for g in range(big + 1):
        mono = mono and runs[g, 0] == 0
    top = np.empty(big + 1, dtype=np.int64)
    for g in range(big + 1):
        top[g] = runs[g, 1] if mono else 0
    split = diffusion > 0.0
    factored = -1.0
    carry = 0.0
    t = 0.0
    micro = 0
    cells = 0
    fallbacks = 0
    t_seg = np.nan
    d_prev = 0.0
    for i in range(n):
        d_prev += abs(u[i] - seg[i]) * dz[i]
    if d_prev <= tol:
        t_seg = 0.0
    for mm in range(times.size):
        t_out = times[mm]
        if t_out > t:
            nmac = max(1, math.ceil((t_out - t) / (dt0_max * nsub) * (1.0 - 1e-12)))
            dt0 = (t_out - t) / (nmac * nsub)
            for i in range(n):
                dtc[i] = dt0 * 2.0 ** level[i]
                cl[i] = dz[i] / (dtc[i] * qw[i]) * SAFE if qw[i] > 0.0 else 1e300
                cr[i] = dz[i] / (dtc[i] * qw[i + 1]) * SAFE if qw[i + 1] > 0.0 else 1e300
            for j in range(1, n):
                dtf[j] = dt0 * 2.0 ** min(level[j - 1], level[j])
                qdt[j] = q_face[j] * dtf[j]
                hdf[j] = 0.5 * dtf[j]
            for p in range(nmac):
                tm = t + p * nsub * dt0
                t_end = t_out if p == nmac - 1 else tm + nsub * dt0
                if split:
                    tau = (carry + 0.5 * nsub * dt0) * diffusion
                    if tau != factored:
                        thomas_factor(dz, inv_h, 0.5 * tau, lo, cp, rb)
                        factored = tau
                    fallbacks += diffuse(u, dz, inv_dz, inv_h, tau, lo, cp, rb, x, b, s1, s2,
                                         s3)
                if mono:
                    cells += _lts_macro_mono(u, acc, sl, r, cl, cr, qdt, hdf, qw, inv_dz, wl,
                                             wr, level, graded, lim, kappa, m, top, big, tm,
                                             dt0)
                else:
                    cells += _lts_macro(u, acc, t0, sl, r, cl, cr, qdt, qw, inv_dz, wl, wr,
                                        dtf, flux, graded, lim, kappa, m, runs, start, fruns,
                                        fstart, big, tm, dt0, t_end)
                micro += nsub
                carry = 0.5 * nsub * dt0
                if split and p == nmac - 1:
                    tau = carry * diffusion
                    if tau != factored:
                        thomas_factor(dz, inv_h, 0.5 * tau, lo, cp, rb)
                        factored = tau
                    fallbacks += diffuse(u, dz, inv_dz, inv_h, tau, lo, cp, rb, x, b, s1, s2,
                                         s3)
                    carry = 0.0
                d = 0.0
                for i in range(n):
                    d += abs(u[i] - seg[i]) * dz[i]
                if np.isnan(t_seg) and d <= tol:
                    t_seg = tm + nsub * dt0 * (d_prev - tol) / (d_prev - d) if d_prev > d \
                        else t_end
                d_prev = d
            t = t_out
        for i in range(n):
            out[mm, i] = u[i]
    return micro, t_seg, fallbacks, cells
