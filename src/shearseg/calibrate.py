r"""Calibration of the proxy height against a measured height record.

Three parameters link the model to the experiment: ``a = V_p / (A rho_min)`` (mm), the relative
amplitude ``eps = Delta rho / rho_min`` of the triangular concentration map, and the segregation
rate ``s`` (1/s). With ``I(eps, tau)`` the integral of :mod:`shearseg.packing` for the ``s = 1``
solution, the proxy height is ``H~(t) = a I(eps, s t)``.

**The paper's method** (:func:`calibrate_paper`) matches two features of the measured record,
the mixing minimum ``H_min`` and the compaction ``dH`` (measured from the post-dilatancy peak to
the minimum, see :mod:`shearseg.heights`), with their model values ``H~_min = a m(eps)`` and
``dH~ = H~(0) - H~_min = a (1 - m(eps))``, where ``m(eps) = min_tau I(eps, tau)`` does not depend
on ``s``. The zero contours of ``H_min - H~_min`` and ``dH - dH~`` over ``(a, eps)`` therefore
intersect where

.. math:: a = H_{min} + \Delta H, \qquad m(\epsilon) = \frac{H_{min}}{H_{min} + \Delta H},

a one-dimensional root (``m`` decreases with ``eps``) solved with Brent's method to solver
precision, not read off a grid. Then ``s`` is chosen so that the model's re-segregation time
equals the measured ``t_f``: with ``tf_rule="model"`` (the paper) the model's finite time
``t_f = tau_f / s``; with ``tf_rule="recovery"`` the time at which ``H~`` recovers the same
fraction of its rise as the criterion used on the record (:mod:`shearseg.heights`). Uncertainties
are propagated linearly from the covariance of the measured features.

**Least squares** (:func:`fit_heights`): all three parameters fitted to the whole record
(from the dilatancy peak on) by :func:`scipy.optimize.least_squares` with the analytic Jacobian
``(I, a dI/deps, a t dI/dtau)``; standard errors from ``s^2 (J^T J)^{-1}``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq, least_squares, minimize_scalar

from .errors import FitError, InputError, check_finite, check_in_open_interval, check_positive
from .heights import HeightFeatures, height_features
from .packing import PHI_C, ProxyTable, _check_finite_array

__all__ = [
    "PAPER_PROFILE",
    "PAPER_A_RANGE_MM",
    "PAPER_EPS_RANGE",
    "ProxyModel",
    "ContourMaps",
    "PaperCalibration",
    "LsqCalibration",
    "contour_maps",
    "calibrate_paper",
    "fit_heights",
    "fit_heights_diffusive",
    "LateTimeComparison",
    "compare_late_time",
]

#: The paper's velocity fit (dimensionless): ``u = u0 exp(-z/lam) + c``.
PAPER_PROFILE = {"u0": 0.866, "lam": 0.205, "c": 0.134}
#: The paper's scanned ranges of ``V_p/(A rho_min)`` (mm) and ``Delta rho / rho_min``.
PAPER_A_RANGE_MM = (37.0, 44.0)
PAPER_EPS_RANGE = (0.07, 0.26)

TfRule = Literal["model", "recovery"]
FloatArray: TypeAlias = NDArray[np.float64]


# ---------------------------------------------------------------------------------------------
# The model side: I(eps, tau) of the s = 1 solution
# ---------------------------------------------------------------------------------------------


class ProxyModel:
    """The ``s = 1`` model solution and its tabulated proxy integral ``I(eps, tau)``.

    Parameters
    ----------
    profile : shearseg.model.ShearProfile, optional
        Shear profile (dimensionless); default the paper's exponential fit.
    z0 : float
        Initial interface (dimensionless), default 0.5.
    phi_c : float
        Peak of the triangular map, default 0.275.
    n : int
        Number of table times (see :class:`shearseg.packing.ProxyTable`).
    diffusion : float
        Diffusion coefficient of the ``s = 1`` problem, ``delta = D / s`` (dimensionless; the
        rate-``s`` problem with diffusion ``D`` is the ``s = 1`` problem with ``D / s`` at time
        ``s t``). With ``delta > 0`` the table comes from the finite-volume solver
        (:func:`shearseg.model.solve_fv`, ``cells`` cells) up to ``tau_end`` (default
        ``4 tau_f``), after which it holds its last value (the steady state); ``tau_f`` remains
        the finite time of the model without diffusion.
    cells : int
        Finite-volume cells for ``diffusion > 0``.
    tau_end : float, optional
        Last tabulated ``s t`` for ``diffusion > 0``.

    Examples
    --------
    >>> m = ProxyModel()
    >>> round(m.tau_f / 700.0, 4)          # s giving t_f = 700 s for the paper's profile
    0.0231
    >>> round(m.tf_s(0.023))               # and the reverse
    704
    """

    def __init__(self, profile: Any = None, z0: float = 0.5, phi_c: float = PHI_C,
                 n: int = 400, diffusion: float = 0.0, cells: int = 400,
                 tau_end: float | None = None) -> None:
        from .model import ExactSolution, ExponentialProfile

        self.profile = ExponentialProfile(**PAPER_PROFILE) if profile is None else profile
        self.z0 = check_in_open_interval("z0", z0, 0.0, 1.0)
        self.phi_c = check_in_open_interval("phi_c", phi_c, 0.0, 1.0)
        check_finite("diffusion", diffusion)
        if diffusion < 0:
            raise InputError(f"diffusion = {diffusion!r}: must be >= 0")
        self.diffusion = float(diffusion)
        self.exact = ExactSolution(self.profile, s=1.0, z0=self.z0, t_unit="1")
        if self.diffusion == 0.0:
            self.table = ProxyTable.from_exact(self.exact, n=n, phi_c=self.phi_c)
        else:
            from .model.fv import solve_fv

            end = 4.0 * self.tau_f if tau_end is None else check_positive("tau_end", tau_end)
            early = min(1.5 * self.tau_f, end)   # mixing and re-segregation: finer spacing
            n_early = max(2 * n // 3, 4)
            times = np.unique(np.concatenate([np.linspace(0.0, early, n_early),
                                              np.linspace(early, end, max(n - n_early, 2))]))
            sol = solve_fv(self.profile, s=1.0, z0=self.z0, times=times, cells=cells,
                           diffusion=self.diffusion, t_unit="1")
            from .packing import cell_quadrature

            self.table = ProxyTable(cell_quadrature(sol.z, sol.phi, sol.t), phi_c=self.phi_c,
                                    stationary_after_end=True)

    @property
    def tau_f(self) -> float:
        """Re-segregation time of the ``s = 1`` solution (dimensionless: ``s t_f``)."""
        return float(self.exact.tf)

    def tf_s(self, s_per_s: float) -> float:
        """Model re-segregation time for rate ``s`` (1/s), s."""
        return self.tau_f / check_positive("s_per_s", s_per_s)

    def s_for_tf(self, tf_s: float) -> float:
        """Rate ``s`` (1/s) for which the model re-segregates at ``tf_s`` (s)."""
        return self.tau_f / check_positive("tf_s", tf_s)

    def minimum(self, eps: float) -> tuple[float, float]:
        """``(tau_min, m(eps))``: time (``s t``) and value of ``min_tau I(eps, tau)``."""
        return self.table.minimum(eps)

    def recovery_tau(self, eps: float, recovery: float = 0.95) -> float:
        """``s t`` at which ``H~`` has recovered ``recovery`` of its rise from the minimum."""
        tau_min, m = self.minimum(eps)
        level = m + recovery * (1.0 - m)
        return self.table.first_time_at(eps, level, tau_min)

    def proxy(self, t_s: ArrayLike, a_mm: float, eps: float, s_per_s: float) -> FloatArray:
        """Proxy height ``H~(t) = a I(eps, s t)``, mm, at times ``t_s`` (s)."""
        t = np.asarray(t_s, dtype=float)
        return a_mm * self.table.integral(eps, s_per_s * t)

    def __repr__(self) -> str:
        d = f", diffusion={self.diffusion:g}" if self.diffusion else ""
        return (f"ProxyModel({self.profile!r}, z0={self.z0:g}, phi_c={self.phi_c:g}{d}, "
                f"tau_f={self.tau_f:.6g})")


_DEFAULT_MODEL: dict[tuple[Any, ...], ProxyModel] = {}


def _model(model: ProxyModel | None) -> ProxyModel:
    if model is not None:
        return model
    key = ("paper",)
    if key not in _DEFAULT_MODEL:
        _DEFAULT_MODEL[key] = ProxyModel()
    return _DEFAULT_MODEL[key]


def _check_range(name: str, r: tuple[float, float]) -> tuple[float, float]:
    lo, hi = (float(v) for v in r)
    check_finite(name, [lo, hi])
    if not hi > lo:
        raise InputError(f"{name} = {r!r}: expected (low, high) with low < high")
    return lo, hi


# ---------------------------------------------------------------------------------------------
# Fig. 6: the two contour families
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ContourMaps:
    """``H_min - H~_min`` and ``dH - dH~`` on an ``(a, eps)`` grid (Fig. 6).

    Attributes
    ----------
    a_mm : ndarray, shape (na,)
        ``V_p/(A rho_min)``, mm.
    eps : ndarray, shape (ne,)
        ``Delta rho / rho_min``.
    d_min_mm, d_dH_mm : ndarray, shape (ne, na)
        ``H_min - H~_min`` and ``dH - dH~``, mm.
    H_min_mm, dH_mm : float
        The measured features, mm.
    """

    a_mm: FloatArray
    eps: FloatArray
    d_min_mm: FloatArray
    d_dH_mm: FloatArray
    H_min_mm: float
    dH_mm: float

    def __repr__(self) -> str:
        return (f"ContourMaps({self.eps.size} x {self.a_mm.size}: a {self.a_mm[0]:g}-"
                f"{self.a_mm[-1]:g} mm, eps {self.eps[0]:g}-{self.eps[-1]:g}; H_min = "
                f"{self.H_min_mm:g} mm, dH = {self.dH_mm:g} mm)")

    def plot(self, ax: Any = None, point: tuple[float, float] | None = None) -> Any:
        """Fig. 6, see :func:`shearseg.plots.plot_calibration_contours`."""
        from .plots import plot_calibration_contours

        return plot_calibration_contours(self, ax=ax, point=point)


def contour_maps(H_min_mm: float, dH_mm: float, *, model: ProxyModel | None = None,
                 a_range_mm: tuple[float, float] = PAPER_A_RANGE_MM,
                 eps_range: tuple[float, float] = PAPER_EPS_RANGE, n: int = 200) -> ContourMaps:
    """The two difference fields of the paper's Fig. 6 on an ``n x n`` grid.

    ``a`` only scales ``H~``, so the grid needs ``m(eps)`` for the ``n`` values of ``eps`` only.

    Parameters
    ----------
    H_min_mm, dH_mm : float
        Measured mixing minimum and compaction (peak to minimum), mm.
    model : ProxyModel, optional
        The model (default: the paper's profile, ``z0 = 0.5``).
    a_range_mm, eps_range : (float, float)
        Scanned ranges.
    n : int
        Grid points per axis.
    """
    m_ = _model(model)
    a_lo, a_hi = _check_range("a_range_mm", a_range_mm)
    e_lo, e_hi = _check_range("eps_range", eps_range)
    a = np.linspace(a_lo, a_hi, n)
    eps = np.linspace(e_lo, e_hi, n)
    _, mins = m_.table.minima(eps)
    d_min = H_min_mm - a[None, :] * mins[:, None]
    d_dH = dH_mm - a[None, :] * (1.0 - mins[:, None])
    return ContourMaps(a_mm=a, eps=eps, d_min_mm=d_min, d_dH_mm=d_dH, H_min_mm=float(H_min_mm),
                       dH_mm=float(dH_mm))


# ---------------------------------------------------------------------------------------------
# The paper's calibration
# ---------------------------------------------------------------------------------------------

_NAMES = ("a_mm", "eps", "s_per_s")


@dataclass(frozen=True)
class PaperCalibration:
    """Result of :func:`calibrate_paper`.

    Attributes
    ----------
    found : bool
        Whether the zero contours intersect inside the scanned ranges. When False, ``a_mm``,
        ``eps``, ``s_per_s`` are NaN and ``closest`` holds the nearest point of the ranges.
    a_mm : float
        ``V_p / (A rho_min)``, mm.
    eps : float
        ``Delta rho / rho_min``.
    s_per_s : float
        Segregation rate, 1/s.
    stderr : dict
        Standard errors propagated from the features' covariance (same units).
    H_min_mm, dH_mm, t_f_s : float
        The matched features (mm, mm, s).
    tf_rule : str
        How ``s`` was chosen (``"model"`` or ``"recovery"``).
    t_min_model_s : float
        Time of the model's minimum for the calibrated ``s``, s.
    tf_model_s : float
        Model's finite re-segregation time for the calibrated ``s``, s.
    closest : dict
        For ``found = False``: ``a_mm``, ``eps`` and the residuals ``d_min_mm``, ``d_dH_mm`` of
        the closest point.
    message : str
        One line saying what happened.
    """

    found: bool
    a_mm: float
    eps: float
    s_per_s: float
    stderr: dict[str, float]
    H_min_mm: float
    dH_mm: float
    t_f_s: float
    tf_rule: str
    t_min_model_s: float
    tf_model_s: float
    a_range_mm: tuple[float, float]
    eps_range: tuple[float, float]
    closest: dict[str, float] = field(default_factory=dict)
    message: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the object ``shearseg calibrate --json`` prints)."""
        out: dict[str, Any] = {"method": "paper", "intersection": self.found,
                               "a_mm": self.a_mm, "eps": self.eps, "s_per_s": self.s_per_s}
        out.update({f"{k}_err": self.stderr.get(k, float("nan")) for k in _NAMES})
        out.update({"H_min_mm": self.H_min_mm, "dH_mm": self.dH_mm, "t_f_s": self.t_f_s,
                    "tf_rule": self.tf_rule, "t_min_model_s": self.t_min_model_s,
                    "tf_model_s": self.tf_model_s, "a_range_mm": list(self.a_range_mm),
                    "eps_range": list(self.eps_range), "message": self.message})
        if self.closest:
            out["closest"] = dict(self.closest)
        return out

    def report(self) -> str:
        """A readable summary."""
        lines = ["[[Paper calibration: intersection of the zero contours]]",
                 f"    matched H_min = {self.H_min_mm:.4f} mm, dH = {self.dH_mm:.4f} mm "
                 f"(peak to minimum), t_f = {self.t_f_s:.4g} s (rule: {self.tf_rule})",
                 f"    ranges: a in [{self.a_range_mm[0]:g}, {self.a_range_mm[1]:g}] mm, "
                 f"eps in [{self.eps_range[0]:g}, {self.eps_range[1]:g}]"]
        if not self.found:
            lines.append(f"    NO INTERSECTION: {self.message}")
            return "\n".join(lines)
        for k, unit in zip(_NAMES, ("mm", "", "1/s"), strict=True):
            lines.append(f"    {k:<8s} = {_pm(getattr(self, k), self.stderr.get(k))} {unit}")
        lines.append(f"    model: minimum at t = {self.t_min_model_s:.4g} s, finite "
                     f"re-segregation at t_f = {self.tf_model_s:.4g} s")
        return "\n".join(lines)

    def __repr__(self) -> str:
        if not self.found:
            return f"PaperCalibration(no intersection; closest {self.closest})"
        return (f"PaperCalibration(a_mm={self.a_mm:.5g}, eps={self.eps:.5g}, "
                f"s_per_s={self.s_per_s:.5g})")


def _pm(v: float, e: float | None) -> str:
    if e is None or not np.isfinite(e):
        return f"{v:.6g}"
    rel = f" ({abs(e / v):.2%})" if v else ""
    return f"{v:.6g} +/- {e:.2g}{rel}"


def _closest(m_: ProxyModel, H_min: float, dH: float, a_rng: tuple[float, float],
             e_rng: tuple[float, float]) -> dict[str, float]:
    """Point of the ranges minimising the norm of the two differences (mm)."""
    def best_a(eps: float) -> tuple[float, float, float]:
        m = m_.minimum(eps)[1]
        a = (H_min * m + dH * (1 - m)) / (m * m + (1 - m) ** 2)
        a = min(max(a, a_rng[0]), a_rng[1])
        return a, H_min - a * m, dH - a * (1 - m)

    def cost(eps: float) -> float:
        _, r1, r2 = best_a(eps)
        return r1 * r1 + r2 * r2

    cands = list(np.linspace(*e_rng, 41))
    e0 = min(cands, key=cost)
    step = (e_rng[1] - e_rng[0]) / 40
    res = minimize_scalar(cost, bounds=(max(e_rng[0], e0 - step), min(e_rng[1], e0 + step)),
                          method="bounded", options={"xatol": 1e-10})
    e = float(res.x) if cost(float(res.x)) <= cost(e0) else float(e0)
    a, r1, r2 = best_a(e)
    return {"a_mm": a, "eps": e, "d_min_mm": r1, "d_dH_mm": r2}


def _solve_paper(m_: ProxyModel, H_min: float, H_peak: float, t_f: float, tf_rule: TfRule,
                 recovery: float, a_rng: tuple[float, float], e_rng: tuple[float, float]
                 ) -> tuple[float, float, float] | None:
    a = H_peak
    target = H_min / H_peak
    f_lo = m_.minimum(e_rng[0])[1] - target
    f_hi = m_.minimum(e_rng[1])[1] - target
    if not (a_rng[0] <= a <= a_rng[1]) or f_lo * f_hi > 0:
        return None
    eps = float(brentq(lambda e: m_.minimum(e)[1] - target, *e_rng, xtol=1e-14, rtol=1e-13))
    tau_match = m_.tau_f if tf_rule == "model" else m_.recovery_tau(eps, recovery)
    return a, eps, tau_match / t_f


def calibrate_paper(H_min_mm: float, dH_mm: float, t_f_s: float, *,
                    cov: ArrayLike | None = None, tf_rule: TfRule = "model",
                    recovery: float = 0.95, model: ProxyModel | None = None,
                    a_range_mm: tuple[float, float] = PAPER_A_RANGE_MM,
                    eps_range: tuple[float, float] = PAPER_EPS_RANGE) -> PaperCalibration:
    """The paper's calibration: intersect the zero contours, then match ``t_f``.

    Parameters
    ----------
    H_min_mm : float
        Measured mixing minimum, mm.
    dH_mm : float
        Measured compaction from the post-dilatancy peak to the minimum, mm.
    t_f_s : float
        Measured time to reach the re-segregated state, s.
    cov : array_like, shape (3, 3), optional
        Covariance of ``(H_min_mm, H_peak_mm, t_f_s)`` (mm², mm², s²), e.g.
        :attr:`shearseg.heights.HeightFeatures.cov`; gives the standard errors.
    tf_rule : {"model", "recovery"}
        ``"model"``: the model's finite re-segregation time equals ``t_f_s`` (the paper);
        ``"recovery"``: the model's proxy recovers the fraction ``recovery`` of its rise at
        ``t_f_s`` (the criterion of :func:`shearseg.heights.height_features`).
    recovery : float
        Fraction for ``tf_rule="recovery"``.
    model : ProxyModel, optional
        Default: the paper's profile and ``z0 = 0.5``.
    a_range_mm, eps_range : (float, float)
        Scanned ranges of ``V_p/(A rho_min)`` (mm) and ``Delta rho/rho_min``.

    Returns
    -------
    PaperCalibration
        With ``found = False`` and the closest point when the zero contours do not intersect
        inside the ranges (nothing is invented).

    Examples
    --------
    >>> cal = calibrate_paper(41.02, 0.98, 700.0)
    >>> round(cal.a_mm, 2), round(cal.eps, 3), round(cal.s_per_s, 4)
    (42.0, 0.072, 0.0231)
    """
    m_ = _model(model)
    check_positive("H_min_mm", H_min_mm)
    check_positive("dH_mm", dH_mm)
    check_positive("t_f_s", t_f_s)
    check_in_open_interval("recovery", recovery, 0.0, 1.0)
    if tf_rule not in ("model", "recovery"):
        raise InputError(f"tf_rule = {tf_rule!r}: expected 'model' or 'recovery'")
    a_rng = _check_range("a_range_mm", a_range_mm)
    e_rng = _check_range("eps_range", eps_range)
    H_peak = H_min_mm + dH_mm
    common: dict[str, Any] = dict(H_min_mm=float(H_min_mm), dH_mm=float(dH_mm), t_f_s=float(t_f_s),
                                  tf_rule=tf_rule, a_range_mm=a_rng, eps_range=e_rng)
    sol = _solve_paper(m_, H_min_mm, H_peak, t_f_s, tf_rule, recovery, a_rng, e_rng)
    nan = float("nan")
    if sol is None:
        c = _closest(m_, H_min_mm, dH_mm, a_rng, e_rng)
        msg = (f"the zero contours of H_min - H~_min and dH - dH~ do not intersect for a in "
               f"[{a_rng[0]:g}, {a_rng[1]:g}] mm, eps in [{e_rng[0]:g}, {e_rng[1]:g}]; closest "
               f"point a = {c['a_mm']:.4g} mm, eps = {c['eps']:.4g} leaves H_min - H~_min = "
               f"{c['d_min_mm']:.3g} mm, dH - dH~ = {c['d_dH_mm']:.3g} mm")
        return PaperCalibration(found=False, a_mm=nan, eps=nan, s_per_s=nan, stderr={},
                                t_min_model_s=nan, tf_model_s=nan, closest=c, message=msg,
                                **common)
    a, eps, s = sol
    stderr: dict[str, float] = {}
    if cov is not None:
        C = np.asarray(cov, dtype=float)
        if C.shape != (3, 3) or not np.all(np.isfinite(C)):
            raise InputError(f"cov: expected a finite 3 x 3 covariance, got shape {C.shape}")
        x0 = np.array([H_min_mm, H_peak, t_f_s])
        J = np.empty((3, 3))
        for k in range(3):
            h = 1e-4 * max(math.sqrt(max(C[k, k], 0.0)), 1e-3 * abs(x0[k]))
            xp, xm = x0.copy(), x0.copy()
            xp[k] += h
            xm[k] -= h
            wide = ((-np.inf, np.inf), (0.0, 10.0))
            sp = _solve_paper(m_, xp[0], xp[1], xp[2], tf_rule, recovery, *wide)
            sm = _solve_paper(m_, xm[0], xm[1], xm[2], tf_rule, recovery, *wide)
            if sp is None or sm is None:
                raise FitError("cannot propagate the uncertainties: the calibration is at the "
                               "edge of the model's range")
            J[:, k] = (np.array(sp) - np.array(sm)) / (2 * h)
        Cy = J @ C @ J.T
        stderr = {k: float(math.sqrt(max(Cy[i, i], 0.0))) for i, k in enumerate(_NAMES)}
    tau_min, _ = m_.minimum(eps)
    msg = (f"zero contours intersect at a = {a:.5g} mm, eps = {eps:.5g}; s = {s:.5g} 1/s "
           f"matches t_f = {t_f_s:g} s ({tf_rule} rule)")
    return PaperCalibration(found=True, a_mm=a, eps=eps, s_per_s=s, stderr=stderr,
                            t_min_model_s=tau_min / s, tf_model_s=m_.tau_f / s, message=msg,
                            **common)


# ---------------------------------------------------------------------------------------------
# Least squares on the whole record
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LsqCalibration:
    """Result of :func:`fit_heights` (lmfit-style report).

    Attributes
    ----------
    a_mm, eps, s_per_s : float
        Best-fit parameters (mm, dimensionless, 1/s).
    stderr : dict
        Standard errors from ``s^2 (J^T J)^-1`` (same units).
    correl : ndarray, shape (3, 3)
        Correlation matrix of ``(a_mm, eps, s_per_s)``.
    init : dict
        Starting values.
    n_data : int
        Points fitted.
    rms_mm : float
        Root-mean-square residual, mm.
    t_start_s : float
        Start of the fitted window, s.
    success : bool, message : str
        Optimiser status.
    """

    a_mm: float
    eps: float
    s_per_s: float
    stderr: dict[str, float]
    correl: FloatArray
    init: dict[str, float]
    n_data: int
    rms_mm: float
    chisqr: float
    t_start_s: float
    success: bool
    message: str
    nfev: int
    diffusion_per_s: float = 0.0
    diffusion_err: float = float("nan")
    diffusion_fitted: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the object ``shearseg calibrate --method lsq --json`` prints)."""
        out: dict[str, Any] = {"method": "lsq", "a_mm": self.a_mm, "eps": self.eps,
                               "s_per_s": self.s_per_s}
        out.update({f"{k}_err": self.stderr[k] for k in _NAMES})
        out.update({"rms_mm": self.rms_mm, "n_data": self.n_data, "t_start_s": self.t_start_s,
                    "success": self.success, "message": self.message,
                    "correlation": self.correl.tolist()})
        if self.diffusion_fitted or self.diffusion_per_s:
            out.update({"diffusion_per_s": self.diffusion_per_s,
                        "diffusion_per_s_err": self.diffusion_err})
        return out

    def report(self) -> str:
        """lmfit-style fit report."""
        lines = ["[[Fit Statistics]]",
                 "    # fitting method   = least_squares (trust region, analytic Jacobian)",
                 f"    # function evals   = {self.nfev}",
                 f"    # data points      = {self.n_data}",
                 f"    # variables        = {4 if self.diffusion_fitted else 3}",
                 f"    chi-square         = {self.chisqr:.6g} mm^2",
                 f"    reduced chi-square = "
                 f"{self.chisqr / max(self.n_data - (4 if self.diffusion_fitted else 3), 1):.6g}"
                 " mm^2",
                 f"    residual rms       = {self.rms_mm:.4g} mm",
                 f"    fitted from t      = {self.t_start_s:.4g} s",
                 "[[Variables]]"]
        for k, unit in zip(_NAMES, ("mm", "", "1/s"), strict=True):
            lines.append(f"    {k + ':':<9s} {_pm(getattr(self, k), self.stderr[k])} {unit}  "
                         f"(init = {self.init[k]:.6g})")
        if self.diffusion_fitted or self.diffusion_per_s:
            how = "profiled" if self.diffusion_fitted else "fixed"
            lines.append(f"    {'D:':<9s} {_pm(self.diffusion_per_s, self.diffusion_err)} 1/s"
                         f"  ({how}; D/s = {self.diffusion_per_s / self.s_per_s:.4g})")
        lines.append("[[Correlations]]")
        for i in range(3):
            for j in range(i + 1, 3):
                lines.append(f"    C({_NAMES[i]}, {_NAMES[j]}) = {self.correl[i, j]:+.4f}")
        if not self.success:
            lines.append(f"    WARNING: {self.message}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"LsqCalibration(a_mm={self.a_mm:.5g}+/-{self.stderr['a_mm']:.2g}, "
                f"eps={self.eps:.5g}+/-{self.stderr['eps']:.2g}, "
                f"s_per_s={self.s_per_s:.5g}+/-{self.stderr['s_per_s']:.2g})")


def fit_heights(t_s: ArrayLike, H_mm: ArrayLike, *, p0: tuple[float, float, float] | None = None,
                t_start_s: float | None = None, model: ProxyModel | None = None,
                features: HeightFeatures | None = None) -> LsqCalibration:
    """Fit ``H~(t) = a I(eps, s t)`` to a whole height record by least squares.

    Parameters
    ----------
    t_s, H_mm : array_like
        The record (s, mm), e.g. the mean of an ensemble.
    p0 : (a_mm, eps, s_per_s), optional
        Starting values; default: the paper's calibration of the record's features (or its
        closest point).
    t_start_s : float, optional
        Fit only ``t >= t_start_s``; default the post-dilatancy peak (the model has no
        dilatancy).
    model : ProxyModel, optional
        Default: the paper's profile and ``z0 = 0.5``.
    features : HeightFeatures, optional
        Features of the record (computed when needed and not given).

    Returns
    -------
    LsqCalibration

    Raises
    ------
    FitError
        When the optimiser fails or the Jacobian is singular (parameters not identifiable).
    """
    m_ = _model(model)
    t = np.asarray(t_s, dtype=float)
    H = np.asarray(H_mm, dtype=float)
    _check_finite_array("t_s", t)
    _check_finite_array("H_mm", H)
    if t.shape != H.shape or t.ndim != 1:
        raise InputError(f"t_s and H_mm must be 1-D of equal length, got {t.shape}, {H.shape}")
    if features is None and (p0 is None or t_start_s is None):
        features = height_features(t, H)
    if t_start_s is None:
        assert features is not None
        t_start_s = features.t_peak_s
    sel = t >= t_start_s
    if sel.sum() < 10:
        raise InputError(f"t_start_s = {t_start_s:g} s leaves {int(sel.sum())} points (need >= 10)")
    tt, HH = t[sel], H[sel]
    if p0 is None:
        assert features is not None
        tf_guess = (features.t_f_s if np.isfinite(features.t_f_s) and features.t_f_s > 0
                    else 0.5 * float(t[-1] - t[0]))
        cal = calibrate_paper(features.H_min_mm, max(features.dH_mm, 1e-6), tf_guess,
                              model=m_, tf_rule="recovery", a_range_mm=(1e-3, 1e6),
                              eps_range=(1e-4, 2.0))
        if cal.found:
            p0 = (cal.a_mm, cal.eps, cal.s_per_s)
        else:
            p0 = (cal.closest["a_mm"], cal.closest["eps"], m_.s_for_tf(tf_guess))
    p0 = tuple(float(v) for v in p0)  # type: ignore[assignment]
    check_positive("p0 a_mm", p0[0])
    check_positive("p0 s_per_s", p0[2])

    def resid(p: FloatArray) -> FloatArray:
        return p[0] * m_.table.integral(p[1], p[2] * tt) - HH

    def jac(p: FloatArray) -> FloatArray:
        val, d_eps, d_tau = m_.table.derivatives(p[1], p[2] * tt)
        return np.column_stack([val, p[0] * d_eps, p[0] * tt * d_tau])

    try:
        res = least_squares(resid, np.array(p0), jac=jac, method="trf", x_scale="jac",
                            bounds=([1e-9, 1e-6, 1e-12], [np.inf, 5.0, np.inf]),
                            xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=500)
    except ValueError as exc:
        raise FitError(f"least-squares fit of the height record failed: {exc}") from exc
    n, p = tt.size, 3
    chisqr = float(np.sum(res.fun ** 2))
    J = res.jac
    try:
        cov = np.linalg.inv(J.T @ J) * chisqr / max(n - p, 1)
    except np.linalg.LinAlgError as exc:
        raise FitError("singular Jacobian: a, eps and s cannot all be determined from this "
                       "record (does it show the minimum and the recovery?)") from exc
    err = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        correl = cov / np.outer(err, err)
    return LsqCalibration(a_mm=float(res.x[0]), eps=float(res.x[1]), s_per_s=float(res.x[2]),
                          stderr=dict(zip(_NAMES, map(float, err), strict=True)), correl=correl,
                          init=dict(zip(_NAMES, p0, strict=True)), n_data=n,
                          rms_mm=math.sqrt(chisqr / n), chisqr=chisqr, t_start_s=float(t_start_s),
                          success=bool(res.success), message=str(res.message), nfev=int(res.nfev))


# ---------------------------------------------------------------------------------------------
# Finite-time model against the diffusive one on the late-time approach
# ---------------------------------------------------------------------------------------------


def _late_exponential(t: FloatArray, H: FloatArray) -> dict[str, float]:
    """Fit ``H_inf - B exp(-(t - t1)/tau)`` from 50 % recovery on; tau (s) and the rms misfit
    relative to the rise (dimensionless)."""
    from scipy.optimize import curve_fit

    i_min = int(np.argmin(H))
    H_min, H_end = float(H[i_min]), float(H[-1])
    rise = H_end - H_min
    idx = np.flatnonzero((np.arange(t.size) > i_min) & (H >= H_min + 0.5 * rise))
    out = {"H_min_mm": H_min, "t_min_s": float(t[i_min]), "H_end_mm": H_end,
           "tau_s": float("nan"), "exp_misfit": float("nan"), "t_95_s": float("nan")}
    k95 = np.flatnonzero((np.arange(t.size) > i_min) & (H >= H_min + 0.95 * rise))
    if k95.size:
        out["t_95_s"] = float(t[k95[0]])
    if rise <= 0 or idx.size < 5:
        return out
    tt, hh = t[idx[0]:], H[idx[0]:]
    t1 = float(tt[0])

    def f(x: FloatArray, h_inf: float, b: float, tau: float) -> FloatArray:
        return h_inf - b * np.exp(-(x - t1) / tau)

    try:
        with np.errstate(all="ignore"):
            p, _ = curve_fit(f, tt, hh, p0=(H_end, H_end - hh[0], (tt[-1] - t1) / 5),
                             bounds=([-np.inf, 0, 1e-9], [np.inf, np.inf, np.inf]), maxfev=5000)
        out["tau_s"] = float(p[2])
        out["exp_misfit"] = float(np.sqrt(np.mean((f(tt, *p) - hh) ** 2)) / rise)
    except (RuntimeError, ValueError):
        pass
    return out


@dataclass(frozen=True)
class LateTimeComparison:
    """Proxy heights of the finite-time model and of the diffusive one, same ``(a, eps, s)``.

    Attributes
    ----------
    t_s : ndarray
        Times, s.
    H_finite_mm, H_diffusive_mm : ndarray
        Proxy heights without and with diffusion, mm.
    diffusion_per_s : float
        Diffusion coefficient ``D`` of the rate-``s`` model (dimensionless depth, time in s), 1/s.
    finite, diffusive : dict
        Late-time summaries: ``tau_s`` (exponential fit from 50 % recovery), ``exp_misfit``
        (rms misfit of that fit over the rise: 0 for a true exponential), ``t_95_s`` (95 %
        recovery), ``H_min_mm``, ``H_end_mm``.
    tf_model_s : float
        Finite re-segregation time of the model without diffusion, s.
    """

    t_s: FloatArray
    H_finite_mm: FloatArray
    H_diffusive_mm: FloatArray
    diffusion_per_s: float
    finite: dict[str, float]
    diffusive: dict[str, float]
    tf_model_s: float

    def report(self) -> str:
        """Side-by-side summary."""
        rows = [f"[[Late-time approach: finite-time model vs diffusion D = "
                f"{self.diffusion_per_s:.3g} 1/s]]",
                f"    {'':28s}{'finite':>12s}{'diffusive':>12s}"]
        for key, label in (("H_min_mm", "H~_min (mm)"), ("t_95_s", "95 % recovery (s)"),
                           ("tau_s", "exponential tau (s)"),
                           ("exp_misfit", "misfit of exponential")):
            rows.append(f"    {label:28s}{self.finite[key]:12.4g}{self.diffusive[key]:12.4g}")
        rows.append(f"    finite re-segregation time of the model without diffusion: "
                    f"{self.tf_model_s:.4g} s")
        return "\n".join(rows)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no arrays)."""
        return {"diffusion_per_s": self.diffusion_per_s, "finite": dict(self.finite),
                "diffusive": dict(self.diffusive), "tf_model_s": self.tf_model_s}

    def plot(self, ax: Any = None, t_s: ArrayLike | None = None,
             H_mm: ArrayLike | None = None) -> Any:
        """Both proxy heights (and a measured record when given), Fig. 7 style."""
        from .plots import new_axes

        ax = new_axes(ax)
        if t_s is not None and H_mm is not None:
            ax.plot(t_s, H_mm, color="C3", lw=1.2, label="experiment")
        ax.plot(self.t_s, self.H_finite_mm, "k--", lw=1.2, label="finite-time model")
        ax.plot(self.t_s, self.H_diffusive_mm, color="C0", lw=1.2,
                label=f"diffusive, D = {self.diffusion_per_s:.2g} 1/s")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("H (mm)")
        ax.legend(frameon=False, loc="lower right", fontsize=6)
        return ax

    def __repr__(self) -> str:
        return (f"LateTimeComparison(D={self.diffusion_per_s:.3g} 1/s: tau finite "
                f"{self.finite['tau_s']:.4g} s, diffusive {self.diffusive['tau_s']:.4g} s)")


def compare_late_time(a_mm: float, eps: float, s_per_s: float, diffusion_per_s: float, *,
                      model: ProxyModel | None = None, t_end_s: float | None = None,
                      n: int = 600, cells: int = 400) -> LateTimeComparison:
    """Proxy heights of the finite-time model and of the model with diffusion ``D``.

    Parameters
    ----------
    a_mm, eps, s_per_s : float
        Calibrated map and rate (mm, dimensionless, 1/s).
    diffusion_per_s : float
        Diffusion coefficient ``D`` of the rate-``s`` model, 1/s (depth dimensionless).
    model : ProxyModel, optional
        The finite-time model (default: paper profile); its profile and ``z0`` are reused.
    t_end_s : float, optional
        Last time, s (default: three finite re-segregation times).
    n : int
        Number of times.
    cells : int
        Finite-volume cells.
    """
    m_ = _model(model)
    check_positive("a_mm", a_mm)
    check_positive("s_per_s", s_per_s)
    check_positive("diffusion_per_s", diffusion_per_s)
    t_end = 3.0 * m_.tf_s(s_per_s) if t_end_s is None else check_positive("t_end_s", t_end_s)
    t = np.linspace(0.0, t_end, n)
    diff = ProxyModel(m_.profile, z0=m_.z0, phi_c=m_.phi_c, n=n, cells=cells,
                      diffusion=diffusion_per_s / s_per_s, tau_end=s_per_s * t_end)
    H_fin = m_.proxy(t, a_mm, eps, s_per_s)
    H_dif = diff.proxy(t, a_mm, eps, s_per_s)
    return LateTimeComparison(t_s=t, H_finite_mm=H_fin, H_diffusive_mm=H_dif,
                              diffusion_per_s=float(diffusion_per_s),
                              finite=_late_exponential(t, H_fin),
                              diffusive=_late_exponential(t, H_dif),
                              tf_model_s=m_.tf_s(s_per_s))


def fit_heights_diffusive(t_s: ArrayLike, H_mm: ArrayLike, *,
                          delta_bounds: tuple[float, float] = (1e-5, 1e-1),
                          model: ProxyModel | None = None, t_start_s: float | None = None,
                          features: HeightFeatures | None = None, cells: int = 200,
                          n: int = 300, xatol: float = 0.05) -> LsqCalibration:
    """Least squares with the diffusion coefficient of the finite-volume model as well.

    The rate-``s`` problem with diffusion ``D`` is the ``s = 1`` problem with ``delta = D/s``
    at time ``s t``, so ``delta`` is profiled: for each ``delta`` (bounded Brent search on
    ``log delta`` within ``delta_bounds``) a finite-volume table is built and ``a, eps, s`` are
    fitted by :func:`fit_heights`; the ``delta`` of least squares wins. Standard errors come
    from the full four-parameter Jacobian at the optimum (the ``ln delta`` column by central
    differences), so they include the correlation with ``D``; ``D = delta s``.

    Parameters
    ----------
    t_s, H_mm : array_like
        The record (s, mm).
    delta_bounds : (float, float)
        Search range of ``D/s`` (dimensionless).
    model : ProxyModel, optional
        The model without diffusion (profile, ``z0``, ``phi_c`` are reused).
    t_start_s, features
        As for :func:`fit_heights`.
    cells, n : int
        Finite-volume cells and table times for each ``delta``.
    xatol : float
        Tolerance of the search in ``ln delta``.

    Returns
    -------
    LsqCalibration
        With ``diffusion_per_s``, ``diffusion_err`` and ``diffusion_fitted = True``.
    """
    m0 = _model(model)
    lo, hi = _check_range("delta_bounds", delta_bounds)
    if lo <= 0:
        raise InputError(f"delta_bounds = {delta_bounds!r}: must be positive")
    t = np.asarray(t_s, dtype=float)
    H = np.asarray(H_mm, dtype=float)
    base = fit_heights(t, H, model=m0, t_start_s=t_start_s, features=features)
    t_start = base.t_start_s
    tau_end = 3.0 * float(np.max(t)) * base.s_per_s   # room for s to grow in the fit
    models: dict[float, ProxyModel] = {}
    fits: dict[float, LsqCalibration] = {}

    def model_at(log_delta: float) -> ProxyModel:
        key = round(log_delta, 12)
        if key not in models:
            models[key] = ProxyModel(m0.profile, z0=m0.z0, phi_c=m0.phi_c, n=n, cells=cells,
                                     diffusion=math.exp(log_delta), tau_end=tau_end)
        return models[key]

    def fit_at(log_delta: float) -> LsqCalibration:
        key = round(log_delta, 12)
        if key not in fits:
            start = min(fits.values(), key=lambda r: r.chisqr) if fits else base
            fits[key] = fit_heights(t, H, model=model_at(log_delta), t_start_s=t_start,
                                    p0=(start.a_mm, start.eps, start.s_per_s))
        return fits[key]

    res = minimize_scalar(lambda x: fit_at(x).chisqr, bounds=(math.log(lo), math.log(hi)),
                          method="bounded", options={"xatol": xatol})
    x = float(res.x)
    best = fit_at(x)
    # full 4-parameter Jacobian at the optimum: analytic in (a, eps, s), central differences
    # in ln(delta) (two more finite-volume tables)
    sel = t >= t_start
    tt = t[sel]
    p = (best.a_mm, best.eps, best.s_per_s)
    val, d_eps, d_tau = model_at(x).table.derivatives(p[1], p[2] * tt)
    h = 0.1
    col_d = (model_at(x + h).proxy(tt, *p) - model_at(x - h).proxy(tt, *p)) / (2 * h)
    J = np.column_stack([val, p[0] * d_eps, p[0] * tt * d_tau, col_d])
    dof = max(best.n_data - 4, 1)
    try:
        cov = np.linalg.inv(J.T @ J) * best.chisqr / dof
    except np.linalg.LinAlgError as exc:
        raise FitError("singular Jacobian: the diffusion coefficient cannot be determined from "
                       "this record") from exc
    # D = delta * s: ln D = ln delta + ln s
    g = np.array([0.0, 0.0, 1.0 / p[2], 1.0])
    D = math.exp(x) * p[2]
    err_D = D * math.sqrt(max(float(g @ cov @ g), 0.0))
    err = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        correl = (cov / np.outer(err, err))[:3, :3]
    at_edge = min(x - math.log(lo), math.log(hi) - x) < 2 * xatol
    msg = best.message + ("; D/s at the edge of delta_bounds" if at_edge else "")
    return LsqCalibration(a_mm=p[0], eps=p[1], s_per_s=p[2],
                          stderr=dict(zip(_NAMES, map(float, err[:3]), strict=True)),
                          correl=correl, init=base.init, n_data=best.n_data, rms_mm=best.rms_mm,
                          chisqr=best.chisqr, t_start_s=best.t_start_s,
                          success=best.success and not at_edge, message=msg,
                          nfev=sum(r.nfev for r in fits.values()), diffusion_per_s=D,
                          diffusion_err=err_D, diffusion_fitted=True)
