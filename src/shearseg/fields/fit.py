r"""Fit the finite-volume segregation model to a measured concentration field ``phi(z, t)``.

The model (:mod:`shearseg.model`) on the central region ``z_bottom_mm <= z_mm <= z_top_mm``,
rescaled to ``0 <= z <= 1``, is

.. math:: \phi_t + \big(q(z)\, f(\phi)\big)_z = D\, \phi_{zz}, \qquad q = s\,|u'(z)|,

with the paper's symmetric flux ``f = phi (phi - 1)`` or the asymmetric flux of Gajjar & Gray
(2014) ``f = phi (phi - 1) (1 - kappa phi)`` (``kappa = 0`` is the paper's), no flux through
``z = 0, 1``, and ``u = u0 exp(-z / lam) + c`` from the velocity fit, or any other
dimensionless profile (``profile=``, e.g. a measured one from
:func:`shearseg.profile.smooth_profile`).

The fit:

- keeps the depth bins that lie entirely inside the central region (the rest are counted in
  ``n_outside``) and the times after the first;
- takes the initial condition from the field's first time (the bins' piecewise-constant
  profile averaged onto the model cells, exactly; NaN bins filled from their neighbours);
- compares the model's averages over each bin (exact overlaps of the model cells with the
  bins) with the measured values, weighted by ``1 / phi_err^2`` when the field has a
  ``phi_err`` column and equally otherwise; NaN bins (empty bins) are left out;
- minimises the weighted sum of squares over the chosen parameters (``s``, ``D``, ``kappa``)
  with lmfit's Levenberg–Marquardt, after a coarse scan over ``s`` for the start value.
  Standard errors are lmfit's, from the covariance scaled by the reduced chi-square.

``D`` is in units of the central-region thickness squared per second (``D_mm2_s`` converts it).
"""

from __future__ import annotations

import inspect
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..errors import FitError, InputError, check_finite, check_positive

__all__ = ["PhiFit", "FieldGrid", "field_grid", "fit_phi", "model_field", "read_field",
           "FIT_PARAMETERS", "FLUXES"]

FloatArray = NDArray[np.float64]
#: Parameters that can be fitted.
FIT_PARAMETERS = ("s", "D", "kappa")
#: Flux shapes.
FLUXES = ("symmetric", "asymmetric")
#: Largest accepted ``|u0 + c - 1|`` (the profile fit makes it 1; printed digits round it).
U0_TOLERANCE = 5e-3
#: Smallest segregation rate the solver is run with, 1/s (the fit's lower bound is 0).
_S_FLOOR = 1e-12


def read_field(path: str | os.PathLike[str]) -> pd.DataFrame:
    """Read a field table (``t_s, z_mm, phi`` and optionally ``phi_err``), Parquet or CSV."""
    from .._io import read_table

    return read_table(path, required=("t_s", "z_mm", "phi"), what="concentration field")


@dataclass(frozen=True, eq=False)
class FieldGrid:
    """A field table as a regular ``(time, bin)`` array over the central region.

    Attributes
    ----------
    t_s : ndarray, shape (nt,)
        Times, s.
    z_mm : ndarray, shape (nz,)
        Centres of the bins inside the central region, mm.
    edges : ndarray, shape (nz, 2)
        Lower and upper edge of each bin in model units (0..1).
    phi : ndarray, shape (nt, nz)
        Measured values (NaN where a bin is empty).
    sigma : ndarray, shape (nt, nz)
        Standard errors (1 where the field has none).
    n_outside : int
        Rows of the table outside the central region (left out).
    weighted : bool
        Whether ``sigma`` came from a ``phi_err`` column.
    """

    t_s: FloatArray
    z_mm: FloatArray
    edges: FloatArray
    phi: FloatArray
    sigma: FloatArray
    n_outside: int
    weighted: bool


def field_grid(field_table: pd.DataFrame, z_bottom_mm: float, z_top_mm: float,
               where: str = "field") -> FieldGrid:
    """Check a field table and arrange its central-region bins on a ``(t, z)`` grid.

    Raises
    ------
    InputError
        Missing columns, non-finite ``t_s``/``z_mm``, ``phi`` outside [0, 1], an irregular bin
        spacing, no bin inside the central region or fewer than two times.
    """
    from ..errors import check_columns

    check_columns(field_table.columns, ("t_s", "z_mm", "phi"), where)
    check_finite("z_bottom_mm", z_bottom_mm)
    check_finite("z_top_mm", z_top_mm)
    height = float(z_top_mm) - float(z_bottom_mm)
    if not height > 0:
        raise InputError(f"z_top_mm = {z_top_mm!r}: must exceed z_bottom_mm = "
                         f"{z_bottom_mm!r}")
    t = pd.to_numeric(field_table["t_s"], errors="coerce").to_numpy(float)
    z = pd.to_numeric(field_table["z_mm"], errors="coerce").to_numpy(float)
    phi = pd.to_numeric(field_table["phi"], errors="coerce").to_numpy(float)
    for name, arr in (("t_s", t), ("z_mm", z)):
        if not np.all(np.isfinite(arr)):
            raise InputError(f"{where}: column {name!r} has {int((~np.isfinite(arr)).sum())} "
                             "missing or non-finite values")
    ok = np.isfinite(phi)
    if np.any((phi[ok] < -1e-9) | (phi[ok] > 1 + 1e-9)):
        raise InputError(f"{where}: column 'phi' has values in [{phi[ok].min():g}, "
                         f"{phi[ok].max():g}]; expected concentrations in [0, 1]")
    zs = np.unique(z)
    if zs.size < 2:
        raise InputError(f"{where}: a single depth bin; expected a profile")
    dz = np.diff(zs)
    step = float(np.median(dz))
    if np.any(np.abs(dz / step - np.round(dz / step)) > 1e-6):
        raise InputError(f"{where}: z_mm is not on a regular grid (spacings {dz.min():g} .. "
                         f"{dz.max():g} mm); expected equal depth bins")
    tol = 1e-9 * max(step, 1.0)
    inside = (z - step / 2 >= z_bottom_mm - tol) & (z + step / 2 <= z_top_mm + tol)
    n_outside = int((~inside).sum())
    if not inside.any():
        raise InputError(f"{where}: no depth bin lies inside the central region "
                         f"[{z_bottom_mm:g}, {z_top_mm:g}] mm (bins {zs.min():g} .. "
                         f"{zs.max():g} mm, {step:g} mm thick)")
    weighted = "phi_err" in field_table.columns
    err = (pd.to_numeric(field_table["phi_err"], errors="coerce").to_numpy(float)
           if weighted else np.ones_like(phi))
    sub = pd.DataFrame({"t": t[inside], "z": z[inside], "phi": phi[inside], "err": err[inside]})
    if sub.duplicated(["t", "z"]).any():
        raise InputError(f"{where}: repeated (t_s, z_mm) rows")
    wide = sub.pivot(index="t", columns="z", values="phi")
    wide_err = sub.pivot(index="t", columns="z", values="err")
    # The central region's bins must be contiguous, so that the model cells they cover are.
    zc = wide.columns.to_numpy(float)
    if zc.size > 1 and np.any(np.abs(np.diff(zc) - step) > 1e-6 * step):
        raise InputError(f"{where}: the bins inside the central region are not contiguous")
    ts = wide.index.to_numpy(float)
    if ts.size < 2:
        raise InputError(f"{where}: one time only; expected a field at several times")
    edges = np.stack([(zc - step / 2 - z_bottom_mm) / height,
                      (zc + step / 2 - z_bottom_mm) / height], axis=1)
    sigma = wide_err.to_numpy(float)
    if weighted:
        good = np.isfinite(sigma) & (sigma > 0)
        if not good[np.isfinite(wide.to_numpy(float))].all():
            raise InputError(f"{where}: column 'phi_err' has values <= 0 or missing where "
                             "phi is given")
    return FieldGrid(t_s=ts, z_mm=zc, edges=np.clip(edges, 0.0, 1.0),
                     phi=np.clip(wide.to_numpy(float), 0.0, 1.0), sigma=sigma,
                     n_outside=n_outside, weighted=weighted)


def _overlap(edges: FloatArray, faces: FloatArray) -> FloatArray:
    """``W[k, j]``: length of bin ``k`` inside cell ``j`` (model units)."""
    lo = np.maximum(edges[:, :1], faces[None, :-1])
    hi = np.minimum(edges[:, 1:], faces[None, 1:])
    return np.clip(hi - lo, 0.0, None)


def _initial_cells(grid: FieldGrid, faces: FloatArray) -> tuple[FloatArray, int]:
    """Piecewise-constant first profile averaged onto the cells; NaN bins filled."""
    p0 = grid.phi[0].copy()
    bad = ~np.isfinite(p0)
    n_filled = int(bad.sum())
    if bad.all():
        raise InputError("field: the first time has no value inside the central region; it "
                         "is the initial condition")
    if bad.any():
        idx = np.arange(p0.size)
        p0[bad] = np.interp(idx[bad], idx[~bad], p0[~bad])
    w = _overlap(grid.edges, faces)
    width = np.diff(faces)
    covered = w.sum(axis=0)
    cells = (w * p0[:, None]).sum(axis=0)
    out = np.empty(width.size)
    full = covered > 0
    out[full] = cells[full] / covered[full]
    # Cells the bins do not reach (a region edge between bin edges) take the nearest bin.
    centres = 0.5 * (faces[:-1] + faces[1:])
    bin_c = grid.edges.mean(axis=1)
    out[~full] = p0[np.abs(centres[~full, None] - bin_c[None, :]).argmin(axis=1)]
    return np.clip(out, 0.0, 1.0), n_filled


class _Model:
    """One profile and mesh, solved repeatedly; the new reusable solver when the model has it."""

    def __init__(self, profile: Any, cells: int) -> None:
        from .. import model as M

        self.faces = np.linspace(0.0, 1.0, cells + 1)
        self.cells = cells
        self.profile = profile
        self._solver = None
        if hasattr(M, "FVSolver"):
            # Explicit equal faces: the overlaps with the data bins are computed on them.
            self._solver = M.FVSolver(profile, faces=self.faces)
            self.has_kappa = True
        else:
            self.has_kappa = "kappa" in inspect.signature(M.solve_fv).parameters
        self._solve_fv = M.solve_fv
        self._has_flux = "flux" in inspect.signature(M.solve_fv).parameters

    def solve(self, s: float, D: float, kappa: float, times: FloatArray,
              initial: FloatArray) -> FloatArray:
        if kappa != 0.0 and not self.has_kappa:
            raise InputError("kappa: this version of shearseg.model has only the symmetric "
                             "flux (kappa = 0)")
        if self._solver is not None:
            sol = self._solver.solve(s=s, diffusion=D, kappa=kappa, times=times,
                                     initial=initial)
        else:
            kw: dict[str, Any] = {}
            if self.has_kappa:
                kw["kappa"] = kappa
            if self._has_flux:
                kw["flux"] = "asymmetric" if kappa != 0.0 else "symmetric"
            sol = self._solve_fv(self.profile, s=s, times=times, cells=self.cells,
                                 diffusion=D, initial=initial, **kw)
        return np.asarray(sol.phi, dtype=float)


def model_field(grid: FieldGrid, profile: Any, s: float, D: float = 0.0, kappa: float = 0.0,
                cells: int = 200, *, _model: _Model | None = None) -> FloatArray:
    """The model's bin averages at the grid's times, from the grid's first profile.

    Returns
    -------
    ndarray, shape (nt, nz)
        Row 0 is the initial condition's bin averages.
    """
    mdl = _Model(profile, cells) if _model is None else _model
    phi0, _ = _initial_cells(grid, mdl.faces)
    t = grid.t_s - grid.t_s[0]
    cell_phi = mdl.solve(s, D, kappa, t, phi0)
    w = _overlap(grid.edges, mdl.faces)
    return (cell_phi @ w.T) / w.sum(axis=1)[None, :]


@dataclass(frozen=True, eq=False)
class PhiFit:
    """Result of :func:`fit_phi`.

    Attributes
    ----------
    success : bool
        Whether the least-squares fit converged.
    message : str
        lmfit's message.
    flux : str
        ``"symmetric"`` or ``"asymmetric"``.
    fitted : tuple of str
        The parameters that were fitted (the rest fixed).
    at_bound : tuple of str
        Fitted parameters that ended on a bound (``kappa`` at 0.95, ``s`` or ``D`` at 0): their
        standard errors mean little and the data want a value beyond the range.
    s_per_s, s_per_s_err : float
        Segregation rate constant and its standard error, 1/s.
    D, D_err : float
        Diffusivity, central-region thickness squared per second, and its standard error.
    D_mm2_s, D_mm2_s_err : float
        The same in mm^2/s.
    kappa, kappa_err : float
        Flux asymmetry (0 for the symmetric flux) and its standard error.
    l1_misfit : float
        Mean ``|phi_model - phi|`` over the fitted points.
    chisqr, redchi : float
        Weighted sum of squared residuals and its value per degree of freedom.
    n_points : int
        Points fitted (bins x times after the first, NaN bins left out).
    n_empty : int
        NaN (empty) bins after the first time, left out of the fit.
    n_outside : int
        Field rows outside the central region (left out).
    n_filled : int
        NaN bins of the initial profile filled from their neighbours.
    z_bottom_mm, z_top_mm : float
        The central region, mm.
    profile : dict
        ``u0, lam, c`` of the exponential velocity profile, or the description of another
        (``{"profile": "measured", "u_scale_mm_s": ...}``).
    t_s, z_mm : ndarray
        Times (s) and bin centres (mm) of the maps.
    phi_data, phi_model : ndarray, shape (nt, nz)
        Measured and fitted fields.
    """

    success: bool
    message: str
    flux: str
    fitted: tuple[str, ...]
    at_bound: tuple[str, ...]
    s_per_s: float
    s_per_s_err: float
    D: float
    D_err: float
    D_mm2_s: float
    D_mm2_s_err: float
    kappa: float
    kappa_err: float
    l1_misfit: float
    chisqr: float
    redchi: float
    n_points: int
    n_empty: int
    n_outside: int
    n_filled: int
    z_bottom_mm: float
    z_top_mm: float
    profile: dict[str, Any] = field(default_factory=dict)
    t_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    z_mm: FloatArray = field(default_factory=lambda: np.zeros(0))
    phi_data: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    phi_model: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready scalars (the maps are left out)."""
        from .._io import to_jsonable

        keys = ("success", "message", "flux", "fitted", "at_bound", "s_per_s", "s_per_s_err",
                "D", "D_err", "D_mm2_s", "D_mm2_s_err", "kappa", "kappa_err", "l1_misfit",
                "chisqr", "redchi", "n_points", "n_empty", "n_outside", "n_filled",
                "z_bottom_mm", "z_top_mm", "profile")
        return to_jsonable({k: getattr(self, k) for k in keys})

    def report(self) -> str:
        """Human-readable summary."""
        def pm(v: float, e: float, name: str) -> str:
            if name not in self.fitted:
                return f"{v:.5g} (fixed)"
            return f"{v:.5g} ± {e:.2g}" if math.isfinite(e) else f"{v:.5g} (no standard error)"

        return "\n".join([
            f"fit-phi ({self.flux} flux; fitted {', '.join(self.fitted)}): "
            f"{'ok' if self.success else 'FAILED: ' + self.message}",
            f"  s     = {pm(self.s_per_s, self.s_per_s_err, 's')} 1/s",
            f"  D     = {pm(self.D, self.D_err, 'D')} (height^2/s) = "
            f"{pm(self.D_mm2_s, self.D_mm2_s_err, 'D')} mm^2/s",
            f"  kappa = {pm(self.kappa, self.kappa_err, 'kappa')}",
            f"  mean |phi_model - phi| = {self.l1_misfit:.4f} over {self.n_points} points "
            f"(reduced chi-square {self.redchi:.3g})",
            *([f"  at a bound (the data want a value beyond it): {', '.join(self.at_bound)}"]
              if self.at_bound else []),
            f"  central region {self.z_bottom_mm:g} .. {self.z_top_mm:g} mm"
            + (f"; {self.n_outside} rows outside left out" if self.n_outside else "")
            + (f"; {self.n_empty} empty bins left out" if self.n_empty else "")
            + (f"; {self.n_filled} empty initial bins filled" if self.n_filled else ""),
        ])

    def l1_misfit_after(self, t_min_s: float) -> float:
        """Mean ``|phi_model - phi|`` over the fitted points at ``t >= t_min_s`` (late window).

        Raises
        ------
        InputError
            No fitted point at or after ``t_min_s``.
        """
        check_finite("t_min_s", t_min_s)
        late = self.t_s[1:] >= t_min_s
        diff = np.abs(self.phi_model[1:][late] - self.phi_data[1:][late])
        diff = diff[np.isfinite(diff)]
        if diff.size == 0:
            raise InputError(f"t_min_s = {t_min_s:g}: no fitted point at or after it (the "
                             f"field ends at {self.t_s[-1]:g} s)")
        return float(diff.mean())

    def segregation_index(self) -> tuple[FloatArray, FloatArray]:
        """The segregation index of the measured and of the model field at ``t_s``.

        See :func:`shearseg.fields.segregation_index` (lower-half minus upper-half mean phi).
        """
        from .segregation import segregation_index

        args = (self.z_mm, self.z_bottom_mm, self.z_top_mm)
        return (segregation_index(self.phi_data, *args),
                segregation_index(self.phi_model, *args))

    def plot(self, fig: Any = None, n_profiles: int = 4) -> Any:
        """Measured and model maps side by side, the residual and profiles; returns the Figure."""
        from .plots import plot_phi_fit

        return plot_phi_fit(self, fig=fig, n_profiles=n_profiles)


def _choose_profile(u0: float | None, lam: float | None, c: float | None, profile: Any,
                    z_bottom_mm: float, z_top_mm: float) -> tuple[Any, dict[str, Any]]:
    """The model's profile from ``u0, lam, c`` or ``profile``, and its description."""
    from ..model import ExponentialProfile, ShearProfile, check_dimensionless
    from ..profile.smooth import SmoothedProfile

    given = [n for n, v in (("u0", u0), ("lam", lam), ("c", c)) if v is not None]
    if profile is not None:
        if given:
            raise InputError(f"profile and {', '.join(given)}: give the velocity profile one "
                             "way only")
        if isinstance(profile, SmoothedProfile):
            if (abs(profile.z_bottom_mm - float(z_bottom_mm)) > 1e-9
                    or abs(profile.z_top_mm - float(z_top_mm)) > 1e-9):
                raise InputError(
                    f"profile: made for the central region {profile.z_bottom_mm:g} .. "
                    f"{profile.z_top_mm:g} mm, but the fit's is {z_bottom_mm:g} .. "
                    f"{z_top_mm:g} mm; expected the same (its z = 0 and 1)")
            return profile.profile, profile.to_dict()
        if not isinstance(profile, ShearProfile):
            raise InputError(f"profile = {profile!r}: expected a shearseg.model.ShearProfile "
                             "or a shearseg.profile.SmoothedProfile")
        return profile, profile.params()
    if len(given) != 3:
        missing = [n for n in ("u0", "lam", "c") if n not in given]
        raise InputError(f"{', '.join(missing)}: the exponential profile needs u0, lam and c "
                         "(or give profile=...)")
    assert u0 is not None and lam is not None and c is not None
    for name, value in (("u0", u0), ("lam", lam), ("c", c)):
        check_finite(name, value)
    # The model's own check: u(0) = u0 + c = 1 and lam in units of the central height.
    check_dimensionless(u0, lam, c, tol=U0_TOLERANCE)
    return (ExponentialProfile(u0=u0, lam=lam, c=c),
            {"u0": float(u0), "lam": float(lam), "c": float(c)})


def _parse_fit(fit: Sequence[str] | str) -> tuple[str, ...]:
    names = [f.strip() for f in (fit.split(",") if isinstance(fit, str) else fit)]
    names = [n for n in names if n]
    bad = [n for n in names if n not in FIT_PARAMETERS]
    if bad or not names:
        raise InputError(f"fit = {','.join(names)!r}: expected a comma-separated subset of "
                         f"{', '.join(FIT_PARAMETERS)}")
    return tuple(n for n in FIT_PARAMETERS if n in names)


def fit_phi(field_table: pd.DataFrame | str | os.PathLike[str], *, u0: float | None = None,
            lam: float | None = None, c: float | None = None, z_bottom_mm: float,
            z_top_mm: float, fit: Sequence[str] | str = ("s",), flux: str = "symmetric",
            s_per_s: float | None = None, D: float = 0.0, kappa: float = 0.0,
            cells: int = 200, max_nfev: int = 400, profile: Any = None,
            t_start_s: float | None = None) -> PhiFit:
    """Weighted least-squares fit of the finite-volume model to a field ``phi(z, t)``.

    Parameters
    ----------
    field_table : DataFrame or path
        ``t_s, z_mm, phi`` (optionally ``phi_err``); e.g. ``phi.parquet`` of ``shearseg dem``.
    u0, lam, c : float
        The dimensionless exponential velocity profile (``shearseg profile``'s fit); or give
        ``profile`` instead.
    z_bottom_mm, z_top_mm : float
        The central region (model ``z = 0`` and ``1``), mm.
    profile : shearseg.model.ShearProfile or shearseg.profile.SmoothedProfile, optional
        Any dimensionless profile on the central region instead of the exponential one, e.g.
        the measured profile of a chute (:func:`shearseg.profile.smooth_profile`); ``s`` is
        then per unit of its dimensionless shear rate.
    t_start_s : float, optional
        Leave out the rows before this time, s: the field at the first time at or after it is
        the initial condition (e.g. after a start-up transient in which the bed dilates).
    fit : sequence of str or str
        Parameters to fit, from ``s``, ``D``, ``kappa`` (``"s,D"``); the others stay fixed.
    flux : {"symmetric", "asymmetric"}
        The paper's flux (``kappa`` must stay 0) or Gajjar & Gray's.
    s_per_s : float, optional
        Start (or fixed) value of ``s``, 1/s; default from a coarse scan.
    D : float
        Start (or fixed) value of ``D``, height^2/s.
    kappa : float
        Start (or fixed) value of ``kappa`` in [0, 1).
    cells : int
        Model cells over the central region.
    max_nfev : int
        Most model evaluations of the least-squares step.

    Returns
    -------
    PhiFit

    Raises
    ------
    InputError
        Bad field or parameters. A fit that does not converge is returned with
        ``success = False``, not raised.
    """
    import lmfit

    from ..errors import check_int

    where = "field"
    if not isinstance(field_table, pd.DataFrame):
        where = str(field_table)
        field_table = read_field(field_table)
    if t_start_s is not None:
        check_finite("t_start_s", t_start_s)
        if "t_s" in field_table.columns:
            times = pd.to_numeric(field_table["t_s"], errors="coerce")
            field_table = field_table[times >= t_start_s]
            if field_table.empty:
                raise InputError(f"{where}: t_start_s = {t_start_s:g}: no row at or after it "
                                 f"(the field ends at {float(times.max()):g} s)")
    names = _parse_fit(fit)
    if flux not in FLUXES:
        raise InputError(f"flux = {flux!r}: expected 'symmetric' or 'asymmetric'")
    if flux == "symmetric" and ("kappa" in names or kappa != 0.0):
        raise InputError("kappa: the symmetric flux has kappa = 0; use flux='asymmetric' to "
                         "fit or set kappa")
    check_finite("D", D)
    if D < 0:
        raise InputError(f"D = {D!r}: must be >= 0")
    check_finite("kappa", kappa)
    if not 0.0 <= kappa < 1.0:
        raise InputError(f"kappa = {kappa!r}: must lie in [0, 1)")
    cells = check_int("cells", cells, minimum=10)
    profile, profile_info = _choose_profile(u0, lam, c, profile, z_bottom_mm, z_top_mm)
    grid = field_grid(field_table, z_bottom_mm, z_top_mm, where=where)
    mdl = _Model(profile, cells)
    if (flux == "asymmetric") and not mdl.has_kappa:
        raise InputError("flux = 'asymmetric': this version of shearseg.model has only the "
                         "symmetric flux")
    data = grid.phi[1:]
    sigma = grid.sigma[1:]
    mask = np.isfinite(data)
    n_points = int(mask.sum())
    if n_points <= len(names):
        raise InputError(f"{where}: {n_points} finite values after the first time; too few "
                         f"to fit {', '.join(names)}")
    span = float(grid.t_s[-1] - grid.t_s[0])
    height = float(z_top_mm) - float(z_bottom_mm)

    def residual_of(s: float, d: float, k: float) -> FloatArray:
        m = model_field(grid, profile, s, d, k, cells, _model=mdl)[1:]
        return ((m - data) / sigma)[mask]

    if s_per_s is None:
        # Coarse scan: q t spans "nothing happens" to "long segregated" over the record.
        # (For the exponential profile the largest shear rate is u0 / lam, at z = 0.)
        base = 1.0 / (float(np.max(profile.shear_rate(np.linspace(0.0, 1.0, 201)))) * span)
        grid_s = base * np.logspace(-1.5, 1.5, 13)
        costs = [float(np.sum(residual_of(float(s), D, kappa) ** 2)) for s in grid_s]
        s_start = float(grid_s[int(np.argmin(costs))])
    else:
        s_start = check_positive("s_per_s", s_per_s)

    params = lmfit.Parameters()
    params.add("s", value=s_start, min=0.0, vary="s" in names)
    params.add("D", value=max(D, 1e-4 / span) if "D" in names else D, min=0.0,
               vary="D" in names)
    params.add("kappa", value=max(kappa, 0.05) if "kappa" in names else kappa, min=0.0,
               max=0.95, vary="kappa" in names)

    def residual(p: lmfit.Parameters) -> FloatArray:
        v = p.valuesdict()
        return residual_of(max(float(v["s"]), _S_FLOOR), float(v["D"]), float(v["kappa"]))

    try:
        # Finite-difference steps of 1e-4 relative: the solver's step count is an integer that
        # changes with the parameters, so steps near machine precision see its jumps.
        res = lmfit.minimize(residual, params, method="leastsq", epsfcn=1e-8,
                             max_nfev=max_nfev)
    except InputError:
        raise
    except Exception as exc:  # lmfit/MINPACK raise assorted errors on a broken model
        raise FitError(f"fit-phi: the least-squares fit failed: {exc}") from exc
    p = res.params
    best = model_field(grid, profile, max(p["s"].value, _S_FLOOR), p["D"].value,
                       p["kappa"].value, cells, _model=mdl)

    def err(name: str) -> float:
        if name not in names:
            return math.nan
        e = p[name].stderr
        return float(e) if e is not None else math.nan

    resid = np.abs(best[1:] - data)[mask]

    def on_bound(name: str) -> bool:
        par = p[name]
        # lmfit's bound transform approaches a bound without reaching it exactly.
        low = math.isfinite(par.min) and par.value - par.min <= 1e-6 * abs(par.init_value
                                                                           or 1.0)
        high = math.isfinite(par.max) and par.max - par.value <= 1e-6 * abs(par.max)
        return bool(low or high)

    at_bound = tuple(n for n in names if on_bound(n))
    return PhiFit(
        success=bool(res.success and all(math.isfinite(err(n)) for n in names)),
        message=str(res.message), flux=flux, fitted=names, at_bound=at_bound,
        s_per_s=float(p["s"].value), s_per_s_err=err("s"),
        D=float(p["D"].value), D_err=err("D"), D_mm2_s=float(p["D"].value) * height**2,
        D_mm2_s_err=err("D") * height**2, kappa=float(p["kappa"].value),
        kappa_err=err("kappa"), l1_misfit=float(resid.mean()), chisqr=float(res.chisqr),
        redchi=float(res.redchi), n_points=n_points, n_empty=int((~mask).sum()),
        n_outside=grid.n_outside,
        n_filled=_initial_cells(grid, mdl.faces)[1], z_bottom_mm=float(z_bottom_mm),
        z_top_mm=float(z_top_mm), profile=profile_info,
        t_s=grid.t_s, z_mm=grid.z_mm, phi_data=grid.phi, phi_model=best)
