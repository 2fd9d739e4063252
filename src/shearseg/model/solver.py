"""A reusable finite-volume solver: mesh, rates and work arrays set up once, solved many times.

Fits call the solver tens to hundreds of times with new ``s``, ``D`` or ``kappa``: an
:class:`FVSolver` keeps the mesh, the shear rate at the faces and the work arrays, so a call
allocates only its output, and the compiled kernels (numba, ``cache=True``, ``nogil=True``)
are compiled once per process. :meth:`FVSolver.solve_many` runs several parameter sets on
threads (Jacobian columns of a fit).

Method (see :mod:`shearseg.model.fv` for the scheme on one step): limited MUSCL advection with
the exact Godunov flux of ``q phi (phi - 1) (1 - kappa phi)``, advanced by a strong-stability-
preserving Runge–Kutta method; diffusion implicit (Strang splitting: half a Crank–Nicolson step,
the advection step, half a Crank–Nicolson step; backward Euler for a half-step where
Crank–Nicolson would leave ``[0, 1]``), so the time step is set by the advection alone.
``scheme="hancock-lts"``: one-step MUSCL–Hancock advection with local time stepping (cells
step with ``2**level`` times the finest step, :func:`lts_levels`; fluxes shared
conservatively), 17-21x the plain NumPy loop on the paper problem at N = 800 (docs/model.md).
"""

from __future__ import annotations

import math
import time as _time
import warnings
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError, check_finite, check_in_open_interval, check_positive
from . import _kernels as K
from . import _kernels_lts as KL
from .profiles import ShearProfile
from .solution import Solution

__all__ = ["LIMITERS", "SCHEMES", "LTS_MAX_LEVEL", "LTS_DIFFUSION_NUMBER", "Mesh", "FVSolver",
           "ModelWarning", "lts_levels"]

FloatArray = NDArray[np.float64]

#: Slope limiters by name; ``"none"`` gives the first-order Godunov scheme.
LIMITERS: dict[str, int] = {"none": -1, "minmod": 0, "mc": 1, "vanleer": 2, "superbee": 3}

#: Time integrators by name: code for the kernel and SSP coefficient (dt = coeff * cfl * ...).
SCHEMES: dict[str, tuple[int, float]] = {"ssprk3": (0, 1.0), "ssprk22": (2, 1.0),
                                         "ssprk32": (3, 2.0), "ssprk42": (4, 3.0),
                                         "ssprk52": (5, 4.0), "hancock": (-1, 2.0),
                                         "hancock-lts": (-2, 2.0)}

#: Most levels of local time stepping (``"hancock-lts"``): the slowest cells take steps up to
#: ``2**LTS_MAX_LEVEL`` times the fastest ones'.
LTS_MAX_LEVEL = 8

#: With diffusion, local time stepping keeps its macro step (the Strang step) to
#: ``D dt / dz^2 <= LTS_DIFFUSION_NUMBER`` by lowering the top level (measured: the error of
#: the split grows fast beyond, 1.4e-4 -> 1.1e-2 L1 on the DEM case at N = 400 for 16x steps).
LTS_DIFFUSION_NUMBER = 32.0

#: Most time steps a solve may take before it is refused (the time step is never silently
#: driven to nothing).
MAX_STEPS = 50_000_000


def lts_levels(q_face: FloatArray, dz: FloatArray, max_level: int = LTS_MAX_LEVEL
               ) -> NDArray[np.int64]:
    """Local-time-stepping level of each cell: its step is ``2**level`` times the finest.

    A cell's stable step is ``dz / max(q)`` over its two faces (0 at the walls, which carry no
    flux); the level is the largest ``l <= max_level`` with ``2**l`` times the finest step
    within it, then lowered so that neighbours differ by at most one level. It depends on the
    shape of ``q`` only, not on ``s``.

    Examples
    --------
    >>> lts_levels(np.array([0.0, 8.0, 4.0, 2.0, 1.0, 0.0]), np.full(5, 0.2)).tolist()
    [0, 0, 1, 2, 3]
    """
    qw = np.asarray(q_face, dtype=float).copy()
    qw[0] = qw[-1] = 0.0
    rate = np.maximum(qw[:-1], qw[1:]) / dz
    top = float(rate.max())
    ratio = top / np.maximum(rate, top * 2.0 ** -max_level)
    level = np.clip(np.floor(np.log2(ratio)), 0, max_level).astype(np.int64)
    level -= (np.exp2(level) > ratio).astype(np.int64)      # log2 rounded up: one lower
    for i in range(1, level.size):
        level[i] = min(level[i], level[i - 1] + 1)
    for i in range(level.size - 2, -1, -1):
        level[i] = min(level[i], level[i + 1] + 1)
    return level


def _level_runs(level: NDArray[np.int64], offset: int, top: int
                ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Maximal index ranges ``[lo, hi)`` (plus ``offset``) with ``level <= a``, for
    ``a = 0 .. top``: rows ``runs[start[a]:start[a + 1]]``."""
    runs: list[tuple[int, int]] = []
    start = [0]
    for a in range(top + 1):
        on = np.concatenate([[False], level <= a, [False]])
        edges = np.flatnonzero(np.diff(on.astype(np.int8)))
        runs.extend(zip((edges[0::2] + offset).tolist(), (edges[1::2] + offset).tolist(),
                        strict=True))
        start.append(len(runs))
    return np.array(runs, dtype=np.int64).reshape(-1, 2), np.array(start, dtype=np.int64)


class ModelWarning(UserWarning):
    """A solve whose answer is of little use (grid too coarse, diffusion swamping)."""


@dataclass(frozen=True)
class Mesh:
    """Cells on ``0 <= z <= 1`` (dimensionless) with the geometric factors of the kernels.

    Attributes
    ----------
    faces : ndarray, shape (N + 1,)
        Cell faces, ``faces[0] = 0``, ``faces[-1] = 1``.
    dz : ndarray, shape (N,)
        Cell widths.
    z : ndarray, shape (N,)
        Cell centres.
    wl, wr : ndarray, shape (N,)
        Width of a cell over the distance to its left / right neighbour's centre (1 on a
        uniform mesh; used to limit slopes as gradients).
    inv_h : ndarray, shape (N + 1,)
        Inverse centre distance at each face, 0 at the walls (no diffusive flux there).
    graded : bool
        False for equal cells.
    """

    faces: FloatArray
    dz: FloatArray
    z: FloatArray
    wl: FloatArray
    wr: FloatArray
    inv_h: FloatArray
    graded: bool

    @property
    def cells(self) -> int:
        """Number of cells."""
        return int(self.dz.size)

    @classmethod
    def uniform(cls, cells: int) -> Mesh:
        """``cells`` equal cells (the arithmetic of the original solver, bit for bit)."""
        dz = 1.0 / cells
        inv_h = np.full(cells + 1, 1.0 / dz)
        inv_h[0] = inv_h[-1] = 0.0
        ones = np.ones(cells)
        return cls(np.linspace(0.0, 1.0, cells + 1), np.full(cells, dz),
                   (np.arange(cells, dtype=float) + 0.5) * dz, ones, ones.copy(), inv_h, False)

    @classmethod
    def from_faces(cls, faces: Sequence[float] | FloatArray) -> Mesh:
        """A mesh with the given faces (strictly increasing from 0 to 1)."""
        f = np.asarray(faces, dtype=float)
        if f.ndim != 1 or f.size < 11 or f[0] != 0.0 or f[-1] != 1.0 or np.any(np.diff(f) <= 0):
            raise InputError("faces: expected at least 11 strictly increasing values from 0 "
                             "to 1")
        dz = np.diff(f)
        z = 0.5 * (f[:-1] + f[1:])
        h = np.diff(z)
        inv_h = np.zeros(f.size)
        inv_h[1:-1] = 1.0 / h
        wl, wr = np.ones(dz.size), np.ones(dz.size)
        wl[1:] = dz[1:] / h
        wr[:-1] = dz[:-1] / h
        return cls(f, dz, z, wl, wr, inv_h, True)

    @classmethod
    def graded_for(cls, profile: ShearProfile, cells: int, grading: float) -> Mesh:
        """Cells of width proportional to ``(|du/dz|)^grading``.

        ``grading = 0`` is the uniform mesh; ``grading = 1`` gives every cell the same
        Courant number (``dz ~ q``), which is the uniform mesh of the fan coordinate of the
        exponential profile; negative values concentrate cells where ``q`` is large.
        """
        if grading == 0.0:
            return cls.uniform(cells)
        grid = np.linspace(0.0, 1.0, 8193)
        g = np.asarray(profile.shear_rate(grid), dtype=float)
        g = np.maximum(g, 1e-6 * g.max())          # no infinitely wide cell where q vanishes
        density = g ** (-grading)
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (density[1:] + density[:-1])
                                               * np.diff(grid))])
        faces = np.interp(np.linspace(0.0, cum[-1], cells + 1), cum, grid)
        faces[0], faces[-1] = 0.0, 1.0
        return cls.from_faces(faces)


class FVSolver:
    """Finite-volume solver for one profile and mesh, reusable across parameter sets.

    Parameters
    ----------
    profile : ShearProfile
        Any shear profile (dimensionless); ``q = s |du/dz|`` is evaluated at the faces.
    cells : int, optional
        Number of cells (>= 10).
    grading : float, optional
        Mesh grading exponent (:meth:`Mesh.graded_for`); 0 (default) for equal cells.
    faces : array, optional
        Explicit cell faces (overrides ``cells`` and ``grading``).
    limiter : {"mc", "minmod", "vanleer", "superbee", "none"}, optional
        Slope limiter; ``"none"`` is the first-order Godunov scheme.
    cfl : float, optional
        Forward-Euler Courant number in (0, 0.5]; the step is ``coeff * cfl`` times the
        largest stable forward-Euler step, ``coeff`` the SSP coefficient of ``scheme``.
    scheme : str, optional
        One of :data:`SCHEMES`: SSP Runge–Kutta advection (SSP-RK3, or the optimal s-stage
        second-order SSPRK(s, 2) with SSP coefficient ``s - 1``), or the one-step
        MUSCL–Hancock scheme (Courant number ``1.8 cfl``, 0.9 by default) with one global
        step (``"hancock"``) or local time stepping (``"hancock-lts"``: each cell advances
        with its own step, a power of two times the finest, fluxes shared conservatively;
        :mod:`shearseg.model._kernels_lts`).
    diffusion_scheme : {"implicit", "explicit"}, optional
        ``"implicit"``: Strang splitting with Crank–Nicolson (step set by the advection);
        ``"explicit"``: diffusion inside the Runge–Kutta stages (the original solver; the
        step then also obeys ``2 D dt / dz^2 <= cfl``).
    engine : {"numba", "numpy"}, optional
        Compiled kernels or their NumPy references.
    t_unit : {"s", "1"}, optional
        Unit of time (``"s"`` when ``s`` is in 1/s).
    max_level : int, optional
        ``"hancock-lts"`` only: the slowest cells step at most ``2**max_level`` times the
        finest step (:func:`lts_levels`).

    Examples
    --------
    >>> from shearseg.model import ExponentialProfile
    >>> fv = FVSolver(ExponentialProfile(0.939, 0.323, 0.061), cells=200)
    >>> sols = [fv.solve(s=0.05, diffusion=d, times=[100.0]) for d in (0.0, 0.01)]
    >>> [bool(x.diagnostics["mass_error"] < 1e-12) for x in sols]
    [True, True]
    """

    def __init__(self, profile: ShearProfile, cells: int = 800, *, grading: float = 0.0,
                 faces: Sequence[float] | FloatArray | None = None, limiter: str = "mc",
                 cfl: float = 0.5, scheme: str = "ssprk3",
                 diffusion_scheme: str = "implicit", engine: str = "numba",
                 t_unit: str = "s", max_level: int = LTS_MAX_LEVEL) -> None:
        from .exact import _check_cells, check_t_unit

        if limiter not in LIMITERS:
            raise InputError(f"limiter = {limiter!r}: expected one of {', '.join(LIMITERS)}")
        check_finite("cfl", cfl)
        if not 0 < cfl <= 0.5:
            raise InputError(f"cfl = {cfl!r}: must lie in (0, 0.5] (bounds 0 <= phi <= 1)")
        if engine not in ("numba", "numpy"):
            raise InputError(f"engine = {engine!r}: expected 'numba' or 'numpy'")
        if scheme not in SCHEMES:
            raise InputError(f"scheme = {scheme!r}: expected one of {', '.join(SCHEMES)}")
        if diffusion_scheme not in ("implicit", "explicit"):
            raise InputError(f"diffusion_scheme = {diffusion_scheme!r}: expected 'implicit' "
                             "or 'explicit'")
        if faces is not None:
            self.mesh = Mesh.from_faces(faces)
        else:
            cells = _check_cells(cells)
            check_finite("grading", grading)
            if not -2.0 <= grading <= 1.0:
                raise InputError(f"grading = {grading!r}: must lie in [-2, 1]")
            self.mesh = Mesh.graded_for(profile, cells, float(grading))
        self.profile = profile
        self.limiter, self.cfl, self.scheme = limiter, float(cfl), scheme
        self.diffusion_scheme, self.engine = diffusion_scheme, engine
        self.t_unit = check_t_unit(t_unit)
        self.grading = 0.0 if faces is None and grading == 0.0 else float(grading)
        self.shear_face = np.ascontiguousarray(profile.shear_rate(self.mesh.faces), dtype=float)
        if not np.all(np.isfinite(self.shear_face)):
            raise InputError(f"profile {profile!r}: q(z) is not finite at every face")
        if self.shear_face.max() <= 0:
            raise InputError(f"profile {profile!r}: shear rate is zero everywhere")
        if scheme.startswith("hancock"):
            if diffusion_scheme == "explicit":
                raise InputError(f"scheme = {scheme!r} with diffusion_scheme = 'explicit': the "
                                 "one-step schemes take diffusion implicitly only")
            from ..errors import check_int

            top = check_int("max_level", max_level, minimum=0) if scheme == "hancock-lts" else 0
            if top > 20:
                raise InputError(f"max_level = {max_level!r}: at most 20 (steps 2**20 times "
                                 "the finest)")
            self.level = lts_levels(self.shear_face, self.mesh.dz, top)
            self._layouts: dict[int, tuple[NDArray[np.int64], ...]] = {}
        self._buffers = [self._new_buffers()]
        self._coarse_warning()

    # -- set-up ---------------------------------------------------------------------------
    def _layout(self, cap: int) -> tuple[NDArray[np.int64], ...]:
        """Levels capped at ``cap`` and their runs of cells and faces (cached)."""
        if cap not in self._layouts:
            level = np.minimum(self.level, cap)
            big = int(level.max())
            runs, start = _level_runs(level, 0, big)
            fruns, fstart = _level_runs(np.minimum(level[:-1], level[1:]), 1, big)
            self._layouts[cap] = (level, runs, start, fruns, fstart)
        return self._layouts[cap]

    def _level_cap(self, dt0: float, diffusion: float) -> int:
        """Highest level for this solve: with diffusion the Strang step is the macro step
        ``2**L dt0``, kept to ``D dt / dz^2 <= LTS_DIFFUSION_NUMBER`` (splitting a stiff
        diffusion over longer steps costs accuracy fast: docs/model.md)."""
        top = int(self.level.max())
        if diffusion <= 0.0:
            return top
        ratio = LTS_DIFFUSION_NUMBER * float(self.mesh.dz.min()) ** 2 / (diffusion * dt0)
        return max(0, min(top, int(math.floor(math.log2(ratio))) if ratio >= 1 else 0))


    def _new_buffers(self) -> FloatArray:
        return np.empty((24, self.mesh.cells + 1))

    def _coarse_warning(self) -> None:
        g = self.shear_face
        worst = float(np.abs(np.diff(g)).max() / g.max())
        if worst > 0.5:
            warnings.warn(f"cells = {self.mesh.cells}: the shear rate changes by "
                          f"{100 * worst:.0f} % of its maximum across one cell; the grid is "
                          "too coarse for this profile (results meaningless): use more cells",
                          ModelWarning, stacklevel=3)

    def _dt_max(self, q_face: FloatArray, diffusion: float) -> float:
        m = self.mesh
        coeff = SCHEMES[self.scheme][1]
        if self.scheme.startswith("hancock"):   # the finest step of local time stepping
            qw = q_face.copy()
            qw[0] = qw[-1] = 0.0
            return coeff * self.cfl / float((np.maximum(qw[:-1], qw[1:]) / m.dz).max())
        if not m.graded:   # the original formula, bit for bit
            dz = float(m.dz[0])
            rate = float(q_face.max()) / dz
            if self.diffusion_scheme == "explicit":
                rate += 2.0 * diffusion / dz**2
        else:
            rate = float((np.maximum(q_face[:-1], q_face[1:]) / m.dz).max())
            if self.diffusion_scheme == "explicit":
                rate += float((diffusion * (m.inv_h[:-1] + m.inv_h[1:]) / m.dz).max())
        return coeff * self.cfl / rate

    def initial_step(self, z0: float) -> FloatArray:
        """Cell averages of the small-over-large state (``phi = 1`` above ``z0``)."""
        m = self.mesh
        if not m.graded:
            return np.clip((m.faces[1:] - z0) * m.cells, 0.0, 1.0)
        return np.clip((m.faces[1:] - z0) / m.dz, 0.0, 1.0)

    def _initial(self, initial: Any, z0: float) -> FloatArray:
        from .fv import check_initial

        if initial is None:
            return self.initial_step(z0)
        return check_initial(initial, self.mesh.z)

    # -- solving --------------------------------------------------------------------------
    def solve(self, s: float, diffusion: float = 0.0, kappa: float = 0.0,
              times: Sequence[float] | FloatArray = (1.0,), *, z0: float = 0.5,
              initial: FloatArray | Callable[[FloatArray], FloatArray] | None = None,
              tf_tol: float | None = None, _slot: int = 0) -> Solution:
        """Solve for one parameter set.

        Parameters
        ----------
        s : float
            Segregation rate constant, 1/s (times in s) or dimensionless (``t_unit="1"``).
        diffusion : float, optional
            Diffusivity ``D >= 0``, dimensionless length^2 per unit of time.
        kappa : float, optional
            Asymmetry of the flux ``q phi (phi - 1) (1 - kappa phi)``, in ``[0, 1)``; 0 is the
            symmetric flux.
        times : sequence of float
            Output times, increasing, >= 0, in ``t_unit``; the solver lands on each exactly.
        z0 : float, optional
            Initial interface of the small-over-large state, dimensionless, in (0, 1).
        initial : array or callable, optional
            Initial cell values (shape ``(cells,)``) or a function of the cell centres.
        tf_tol : float, optional
            L1 distance to the segregated state that defines ``events["tf"]`` (default: half
            the mean cell width).

        Returns
        -------
        Solution
            As :func:`shearseg.model.solve_fv`; ``diagnostics`` adds ``fallbacks`` (half-steps
            of diffusion done by backward Euler).
        """
        from .exact import check_times
        from .fv import travel_times

        s = check_positive("s", s)
        z0 = check_in_open_interval("z0", z0, 0.0, 1.0)
        t = check_times(times)
        check_finite("diffusion", diffusion)
        if diffusion < 0:
            raise InputError(f"diffusion = {diffusion!r}: must be >= 0")
        check_finite("kappa", kappa)
        if not 0.0 <= kappa < 1.0:
            raise InputError(f"kappa = {kappa!r}: must lie in [0, 1) (0: symmetric flux)")
        m = self.mesh
        q_face = s * self.shear_face
        phi0 = self._initial(initial, z0)
        mass0 = float((phi0 * m.dz).sum()) if m.graded else float(phi0.sum() * m.dz[0])
        seg = 1.0 - self.initial_step(1.0 - mass0)
        tol = 0.5 / m.cells if tf_tol is None else check_positive("tf_tol", tf_tol)
        dt_max = self._dt_max(q_face, float(diffusion))
        self._check_work(t, dt_max, q_face, float(diffusion))
        lim = LIMITERS[self.limiter]
        stages = SCHEMES[self.scheme][0]
        implicit = self.diffusion_scheme == "implicit"

        cpu = _time.process_time()
        cell_steps, levels_used = -1, 0
        if stages < 0:
            level, runs, start, fruns, fstart = self._layout(
                self._level_cap(dt_max, float(diffusion)))
            levels_used = int(level.max()) + 1
            if self.engine == "numba":
                phi = np.empty((t.size, m.cells))
                steps, t_seg, fallbacks, cell_steps = KL.run_lts(
                    phi0, q_face, m.dz, m.wl, m.wr, m.inv_h, m.graded, float(diffusion), lim,
                    float(kappa), K.flux_minimum(kappa), level, runs, start, fruns, fstart,
                    t, dt_max, seg, tol, phi,
                    self._buffers[_slot])
            else:
                phi, steps, t_seg, fallbacks, cell_steps = KL.run_lts_py(
                    phi0, q_face, m.dz, m.wl, m.wr, m.inv_h, m.graded, float(diffusion),
                    self.limiter, float(kappa), level, t, dt_max, seg, tol)
        elif self.engine == "numba":
            phi = np.empty((t.size, m.cells))
            steps, t_seg, fallbacks = K.run(
                phi0, q_face, m.dz, m.wl, m.wr, m.inv_h, m.graded, float(diffusion), implicit,
                lim, float(kappa), K.flux_minimum(kappa), stages, t, dt_max, seg, tol, phi,
                self._buffers[_slot])
        else:
            phi, steps, t_seg, fallbacks = K.run_py(
                phi0, q_face, m.dz, m.wl, m.wr, m.inv_h, m.graded, float(diffusion), implicit,
                self.limiter, float(kappa), stages, t, dt_max, seg, tol)
        cpu = _time.process_time() - cpu

        # A cell emptied by segregation may hold 1e-300 or a denormal, on which later products
        # (cell widths, bin overlaps) underflow; below 1e-100 it is 0 to within round-off.
        phi[np.abs(phi) < 1e-100] = 0.0
        mass = (phi * m.dz).sum(axis=1) if m.graded else phi.sum(axis=1) * m.dz[0]
        t0, t1 = travel_times(self.profile, s, z0) if initial is None else (math.nan,) * 2
        params: dict[str, Any] = {
            **self.profile.params(), "s": s, "z0": z0, "cells": m.cells,
            "diffusion": float(diffusion), "limiter": self.limiter, "cfl": self.cfl,
            "initial": "step" if initial is None else "custom"}
        if kappa != 0.0:
            params["flux"], params["kappa"] = "asymmetric", float(kappa)
        if m.graded:
            params["grading"] = self.grading
        if self.scheme != "ssprk3":
            params["scheme"] = self.scheme
        diagnostics = {"steps": int(steps), "dt": float(dt_max), "cpu_s": float(cpu),
                       "mass_error": float(np.max(np.abs(mass - mass0))),
                       "tf_tol": float(tol), "fallbacks": int(fallbacks)}
        if cell_steps >= 0:
            diagnostics["cell_steps"] = int(cell_steps)
            diagnostics["levels"] = levels_used
        return Solution(t=t, z=m.z.copy(), phi=phi, params=params,
                        events={"t0": t0, "t1": t1, "tf": float(t_seg)}, method="fv",
                        t_unit=self.t_unit, mass=mass, diagnostics=diagnostics,
                        faces=None if not m.graded else m.faces.copy())

    def _check_work(self, t: FloatArray, dt_max: float, q_face: FloatArray,
                    diffusion: float) -> None:
        if not (math.isfinite(dt_max) and dt_max > 0.0):
            raise InputError(f"time step dt = {dt_max!r}: not a positive number (check s, "
                             "diffusion and the profile)")
        steps = float(t[-1]) / dt_max
        if steps > MAX_STEPS:
            hint = (" (explicit diffusion: use diffusion_scheme='implicit')"
                    if self.diffusion_scheme == "explicit" and diffusion > 0 else "")
            raise InputError(f"times up to {t[-1]:g} with dt = {dt_max:.3g} would take "
                             f"{steps:.3g} steps (> {MAX_STEPS:g}): fewer cells or shorter "
                             f"times{hint}")
        if diffusion > 0.0:
            peclet = float((0.5 * (q_face[:-1] + q_face[1:]) * self.mesh.dz).sum()) / diffusion
            if peclet < 1e-2:
                warnings.warn(f"diffusion = {diffusion:g}: the Peclet number Q(1)/D = "
                              f"{peclet:.2g} < 0.01, so phi stays within ~{peclet / 4:.1g} of "
                              "uniform and the segregation is invisible (results meaningless "
                              "for a fit)", ModelWarning, stacklevel=3)

    def solve_many(self, params: Sequence[Mapping[str, Any]], workers: int | None = None,
                   **common: Any) -> list[Solution]:
        """Solve several parameter sets, on threads (the compiled kernels release the GIL).

        Parameters
        ----------
        params : sequence of mapping
            Keyword arguments of :meth:`solve` per run (e.g. ``{"s": 0.05, "diffusion":
            0.01}``), merged over ``common``.
        workers : int, optional
            Threads (default: ``min(len(params), os.cpu_count())``); 1 runs in this thread.

        Examples
        --------
        >>> from shearseg.model import LinearProfile
        >>> fv = FVSolver(LinearProfile(1.0), cells=50, t_unit="1")
        >>> sols = fv.solve_many([{"s": 1.0}, {"s": 2.0}], times=[0.5])
        >>> [round(float(x.mass[0]), 12) for x in sols]
        [0.5, 0.5]
        """
        import os

        from ..errors import check_int

        jobs = [{**common, **p} for p in params]
        n = len(jobs)
        if workers is None:
            workers = max(1, min(n, os.cpu_count() or 1))
        workers = check_int("workers", workers, minimum=1)
        if workers == 1 or n <= 1 or self.engine != "numba":
            return [self.solve(**job) for job in jobs]
        while len(self._buffers) < workers:
            self._buffers.append(self._new_buffers())
        slots = [i % workers for i in range(n)]
        # job i runs on slot i mod workers; one thread per slot runs its jobs in order
        with ThreadPoolExecutor(max_workers=workers) as pool:
            futures = [pool.submit(self._run_slot, w, [(i, jobs[i]) for i in range(n)
                                                       if slots[i] == w])
                       for w in range(workers)]
            done: dict[int, Solution] = {}
            for f in futures:
                done.update(f.result())
        return [done[i] for i in range(n)]

    def _run_slot(self, slot: int, jobs: list[tuple[int, dict[str, Any]]]
                  ) -> dict[int, Solution]:
        return {i: self.solve(**job, _slot=slot) for i, job in jobs}
