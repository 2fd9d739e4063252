"""Height records ``H(t)`` of the sheared sample: reading, ensemble average and features.

A height record is the position of the top plate, ``H_mm``, against time, ``t_s`` (table schema
``t_s, H_mm[, run]``: one file per run, or one file with a ``run`` column). The features the paper
uses (Fig. 2a and the calibration of section "Comparison of Model and Experiment") are

* ``H0_mm``: the height at the first sample;
* the **Reynolds-dilatancy peak** ``H_peak_mm`` at ``t_peak_s``: the highest height before the
  mixing minimum (the sample dilates as shear starts; without dilatancy the peak is ``H(0)``);
* the **mixing minimum** ``H_min_mm`` at ``t_min_s``;
* ``dH_mm = H_peak_mm - H_min_mm``: the compaction, **measured from the post-dilatancy peak to
  the minimum** (the model has no dilatancy, so its initial height corresponds to the peak; this
  is why the paper finds ``V_p/(A rho_min) = 42.0 mm`` although ``H(0) = 41.2 mm``);
* the **final plateau** ``H_final_mm``: the mean height over the last ``plateau_fraction`` of the
  record;
* ``t_f_s``, the time to reach the re-segregated state. Criterion (``tf_method="crossing"``, the
  default): the first time after the minimum at which the smoothed record has recovered the
  fraction ``recovery`` (default 0.95) of the rise from ``H_min_mm`` to ``H_final_mm``. The
  criterion is invariant under a rescaling of time, so it can be applied to the model's proxy
  height too (see :mod:`shearseg.calibrate`). With ``tf_method="exponential"`` the same recovery
  is read from a fit of the late-time approach ``H(t) = H_inf - B exp(-(t - t_1)/tau)``; the time
  constant ``tau_s`` of that fit is always reported.

Extrema are read from a Savitzky-Golay smoothed record; the minimum is refined by a parabola
fitted to the raw samples of the bottom (where the smoothed record lies within 10 % of the
compaction above its minimum), which removes most of the bias of the lowest noisy wiggle.
Uncertainties come from a bootstrap: over runs when an ensemble has at least three runs,
otherwise parametric (the noise level, estimated from second differences, added to the
smoothed record).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import curve_fit
from scipy.signal import savgol_filter

from ._io import read_table, write_table
from .errors import FitError, InputError, check_in_open_interval, check_positive

__all__ = [
    "HeightRun",
    "HeightRecords",
    "HeightEnsemble",
    "HeightFeatures",
    "read_heights",
    "records_from_arrays",
    "height_features",
    "estimate_noise",
    "FEATURE_NAMES",
]

#: Heights below this (mm) in a whole record are taken as a file written in metres.
_METRES_SUSPECT_MM = 1.0
#: Features whose covariance the bootstrap estimates (order of :attr:`HeightFeatures.cov`).
FEATURE_NAMES = ("H_min_mm", "H_peak_mm", "t_f_s")

TfMethod = Literal["crossing", "exponential"]


# ---------------------------------------------------------------------------------------------
# Records
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HeightRun:
    """One run of a height record.

    Parameters
    ----------
    name : str
        Name of the run (the ``run`` value, or the file stem).
    t_s : ndarray
        Sample times, s (strictly increasing).
    H_mm : ndarray
        Height of the sample (top plate), mm.
    source : str
        File the run was read from (or ``"<array>"``), used in error messages.
    """

    name: str
    t_s: NDArray[np.float64]
    H_mm: NDArray[np.float64]
    source: str = "<array>"

    def __repr__(self) -> str:
        return (f"HeightRun({self.name!r}, {self.t_s.size} samples, "
                f"{self.span_s[0]:g}-{self.span_s[1]:g} s, from {self.source})")

    @property
    def span_s(self) -> tuple[float, float]:
        """First and last sample times, s."""
        return float(self.t_s[0]), float(self.t_s[-1])

    @property
    def dt_s(self) -> float:
        """Median sampling interval, s."""
        return float(np.median(np.diff(self.t_s)))


def _validate_run(name: str, t: Any, H: Any, source: str) -> HeightRun:
    where = f"{source}: run {name!r}" if name != Path(source).stem else source
    try:
        t = np.asarray(t, dtype=float)
        H = np.asarray(H, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}: t_s and H_mm must be numbers ({exc})") from exc
    if t.ndim != 1 or t.shape != H.shape:
        raise InputError(f"{where}: t_s and H_mm must be 1-D of equal length, "
                         f"got shapes {t.shape} and {H.shape}")
    if t.size < 2:
        raise InputError(f"{where}: a height record needs at least 2 samples, got {t.size}")
    for col, arr in (("t_s", t), ("H_mm", H)):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise InputError(f"{where}: column {col} has {bad.size} NaN/infinite value(s), "
                             f"first at row {bad[0]} (expected finite numbers)")
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0])
        raise InputError(f"{where}: t_s must be strictly increasing; t_s[{i + 1}] = {t[i + 1]:g} "
                         f"follows t_s[{i}] = {t[i]:g}")
    if np.any(H <= 0):
        raise InputError(f"{where}: H_mm must be positive (height in mm), min is {H.min():g}")
    if H.max() < _METRES_SUSPECT_MM:
        raise InputError(f"{where}: H_mm is at most {H.max():g}: these look like heights in "
                         "metres; expected millimetres (multiply by 1000)")
    return HeightRun(name=str(name), t_s=t, H_mm=H, source=source)


def _runs_from_frame(df: pd.DataFrame, source: str, stem: str) -> list[HeightRun]:
    if "run" not in df.columns:
        return [_validate_run(stem, df["t_s"].to_numpy(), df["H_mm"].to_numpy(), source)]
    if df["run"].isna().any():
        raise InputError(f"{source}: column run has missing values")
    runs = []
    for key, g in df.groupby("run", sort=False):
        runs.append(_validate_run(str(key), g["t_s"].to_numpy(), g["H_mm"].to_numpy(), source))
    return runs


@dataclass(frozen=True)
class HeightRecords:
    """A set of height runs recorded under nominally identical conditions.

    Use :func:`read_heights` or :func:`records_from_arrays` to build one; :meth:`ensemble` puts
    the runs on a common time grid.
    """

    runs: tuple[HeightRun, ...]

    def __repr__(self) -> str:
        return f"HeightRecords({len(self.runs)} runs: {', '.join(self.names)})"

    def __len__(self) -> int:
        return len(self.runs)

    @property
    def names(self) -> list[str]:
        """Run names."""
        return [r.name for r in self.runs]

    def check_spans(self, rtol: float = 0.02) -> None:
        """Raise :class:`InputError` naming the file of a run whose time span differs.

        Two spans agree when their first and last times differ by less than
        ``max(2 dt, rtol * span)`` (``dt`` the coarser median sampling interval, s).
        """
        ref = self.runs[0]
        for r in self.runs[1:]:
            tol = max(2 * max(ref.dt_s, r.dt_s),
                      rtol * (ref.span_s[1] - ref.span_s[0]))
            if (abs(r.span_s[0] - ref.span_s[0]) > tol
                    or abs(r.span_s[1] - ref.span_s[1]) > tol):
                raise InputError(
                    f"{r.source}: run {r.name!r} spans {r.span_s[0]:g}-{r.span_s[1]:g} s but run "
                    f"{ref.name!r} ({ref.source}) spans {ref.span_s[0]:g}-{ref.span_s[1]:g} s; "
                    "runs must cover the same time span (use span='intersect' to average over "
                    "the common part only)")

    def ensemble(self, dt_s: float | None = None,
                 span: Literal["require", "intersect"] = "require") -> HeightEnsemble:
        """Interpolate every run (linearly) onto one time grid and average.

        Parameters
        ----------
        dt_s : float, optional
            Grid spacing, s. Default: the largest median sampling interval of the runs.
        span : {"require", "intersect"}
            ``"require"`` (default): runs of a different time span are an error;
            ``"intersect"``: use only the time span common to all runs.

        Returns
        -------
        HeightEnsemble
        """
        if span not in ("require", "intersect"):
            raise InputError(f"span = {span!r}: expected 'require' or 'intersect'")
        if span == "require":
            self.check_spans()
        t0 = max(r.span_s[0] for r in self.runs)
        t1 = min(r.span_s[1] for r in self.runs)
        if not t1 > t0:
            raise InputError("height runs share no common time span: "
                             + ", ".join(f"{r.name} {r.span_s[0]:g}-{r.span_s[1]:g} s"
                                         for r in self.runs))
        dt = max(r.dt_s for r in self.runs) if dt_s is None else check_positive("dt_s", dt_s)
        n = int(np.floor((t1 - t0) / dt * (1 + 1e-9))) + 1
        if n < 2:
            raise InputError(f"dt_s = {dt:g} s: coarser than the common span {t1 - t0:g} s")
        t = (t0 + dt * np.arange(n)).astype(np.float64)
        H = np.vstack([np.interp(t, r.t_s, r.H_mm) for r in self.runs])
        return HeightEnsemble(t_s=t, H_runs_mm=H, names=tuple(self.names),
                              sources=tuple(r.source for r in self.runs))


def read_heights(paths: str | os.PathLike[str] | Sequence[str | os.PathLike[str]]
                 ) -> HeightRecords:
    """Read height records from one or several CSV/Parquet files.

    Parameters
    ----------
    paths : path or sequence of paths
        Tables with columns ``t_s`` (s) and ``H_mm`` (mm), optionally ``run``. A file without a
        ``run`` column is one run named after the file.

    Returns
    -------
    HeightRecords

    Raises
    ------
    InputError
        Naming the file (and run) for a missing column, NaN, non-increasing time, a single
        sample, non-positive heights or heights that look like metres.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "h.csv"
    >>> _ = p.write_text("t_s,H_mm\\n0,41.2\\n1,41.5\\n2,41.1\\n")
    >>> rec = read_heights(p)
    >>> rec.names, rec.runs[0].H_mm.tolist()
    (['h'], [41.2, 41.5, 41.1])
    """
    if isinstance(paths, str | os.PathLike):
        paths = [paths]
    paths = list(paths)
    if not paths:
        raise InputError("no height files given")
    runs: list[HeightRun] = []
    for p in paths:
        p = Path(p)
        df = read_table(p, required=("t_s", "H_mm"), what="height record")
        runs.extend(_runs_from_frame(df, str(p), p.stem))
    seen: dict[str, str] = {}
    named = []
    for r in runs:  # disambiguate equal run names coming from different files
        name = r.name if r.name not in seen else f"{Path(r.source).stem}:{r.name}"
        seen[name] = r.source
        named.append(HeightRun(name, r.t_s, r.H_mm, r.source))
    return HeightRecords(tuple(named))


def records_from_arrays(t_s: ArrayLike, H_mm: ArrayLike, names: Sequence[str] | None = None
                        ) -> HeightRecords:
    """Build :class:`HeightRecords` from arrays (one run per row of ``H_mm``).

    Parameters
    ----------
    t_s : array_like, shape (nt,)
        Sample times shared by all runs, s.
    H_mm : array_like, shape (nt,) or (nrun, nt)
        Heights, mm.
    names : sequence of str, optional
        Run names (default ``"0"``, ``"1"``, ...).
    """
    H = np.atleast_2d(np.asarray(H_mm, dtype=float))
    names = [str(i) for i in range(H.shape[0])] if names is None else list(names)
    if len(names) != H.shape[0]:
        raise InputError(f"names: expected {H.shape[0]} names, got {len(names)}")
    return HeightRecords(tuple(_validate_run(n, t_s, h, "<array>") for n, h in zip(names, H,
                                                                                    strict=True)))


# ---------------------------------------------------------------------------------------------
# Features
# ---------------------------------------------------------------------------------------------


def estimate_noise(H_mm: ArrayLike) -> float:
    """Standard deviation of white noise on a smooth record, from its second differences, mm.

    Uses the median absolute deviation (robust to the few large second differences at kinks):
    for white noise of standard deviation ``sigma``, ``std(diff(H, 2)) = sqrt(6) sigma``.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> t = np.linspace(0, 10, 20001)
    >>> round(estimate_noise(np.sin(t) + 0.05 * rng.standard_normal(t.size)), 2)
    0.05
    """
    d2 = np.diff(np.asarray(H_mm, dtype=float), 2)
    if d2.size == 0:
        return 0.0
    return float(1.482602218505602 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0))


@dataclass(frozen=True)
class HeightFeatures:
    """Features of one height record (see the module docstring for the definitions).

    Attributes
    ----------
    H0_mm, H_peak_mm, H_min_mm, dH_mm, H_final_mm : float
        Initial height, post-dilatancy peak, mixing minimum, compaction
        ``dH_mm = H_peak_mm - H_min_mm`` and final plateau, mm.
    t_peak_s, t_min_s, t_f_s : float
        Times of the peak and the minimum, and time to reach the re-segregated state, s.
    tau_s : float
        Time constant of the late-time exponential approach, s (NaN if that fit failed).
    tf_criterion : str
        The criterion that defines ``t_f_s``.
    noise_mm : float
        Estimated white-noise level of the record, mm.
    std : dict
        Bootstrap standard deviations of the features (same units), empty without bootstrap.
    cov : ndarray, shape (3, 3)
        Bootstrap covariance of ``(H_min_mm, H_peak_mm, t_f_s)`` (:data:`FEATURE_NAMES`), or None.
    bias : dict
        Bootstrap bias removed from ``H_min_mm`` and ``H_peak_mm`` (mm), empty without it.
    """

    H0_mm: float
    H_peak_mm: float
    t_peak_s: float
    H_min_mm: float
    t_min_s: float
    dH_mm: float
    H_final_mm: float
    t_f_s: float
    tau_s: float
    tf_criterion: str
    noise_mm: float
    std: dict[str, float] = field(default_factory=dict)
    cov: NDArray[np.float64] | None = None
    bias: dict[str, float] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The features as a JSON-ready dict (``*_err`` keys hold bootstrap deviations)."""
        out: dict[str, Any] = {k: getattr(self, k) for k in (
            "H0_mm", "H_peak_mm", "t_peak_s", "H_min_mm", "t_min_s", "dH_mm", "H_final_mm",
            "t_f_s", "tau_s", "noise_mm")}
        out.update({f"{k}_err": v for k, v in self.std.items()})
        out["tf_criterion"] = self.tf_criterion
        out["dH_definition"] = "H_peak_mm - H_min_mm (post-dilatancy peak to mixing minimum)"
        return out

    def report(self) -> str:
        """A readable multi-line summary."""
        def line(label: str, key: str, unit: str) -> str:
            val = getattr(self, key)
            err = self.std.get(key)
            e = f" +/- {err:.3g}" if err is not None and np.isfinite(err) else ""
            return f"  {label:<34s}{val:10.4g}{e} {unit}"
        rows = ["[[Height features]]",
                line("initial height H(0)", "H0_mm", "mm"),
                line("dilatancy peak H_peak", "H_peak_mm", "mm"),
                line("  at t_peak", "t_peak_s", "s"),
                line("mixing minimum H_min", "H_min_mm", "mm"),
                line("  at t_min", "t_min_s", "s"),
                line("compaction dH = H_peak - H_min", "dH_mm", "mm"),
                line("final plateau H_final", "H_final_mm", "mm"),
                line("re-segregation time t_f", "t_f_s", "s"),
                line("late-time constant tau", "tau_s", "s"),
                line("noise level", "noise_mm", "mm"),
                f"  t_f criterion: {self.tf_criterion}"]
        return "\n".join(rows)

    def __repr__(self) -> str:
        return (f"HeightFeatures(H_peak_mm={self.H_peak_mm:.4g}, H_min_mm={self.H_min_mm:.4g} at "
                f"{self.t_min_s:.4g} s, dH_mm={self.dH_mm:.4g}, H_final_mm={self.H_final_mm:.4g}, "
                f"t_f_s={self.t_f_s:.4g}, tau_s={self.tau_s:.4g})")


def _window(n_total: int, dt: float, span: float, smooth_s: float | None) -> int:
    w_s = span / 100.0 if smooth_s is None else smooth_s
    w = int(round(w_s / dt)) | 1
    w = max(w, 5)
    if w > n_total:
        w = n_total if n_total % 2 else n_total - 1
    return w


def _crossing(t: NDArray[np.float64], y: NDArray[np.float64], start: int, target: float) -> float:
    """First time at or after index ``start`` where ``y`` reaches ``target`` (interpolated)."""
    above = np.flatnonzero(y[start:] >= target)
    if above.size == 0:
        return float("nan")
    j = start + int(above[0])
    if j == start:
        return float(t[j])
    y0, y1 = y[j - 1], y[j]
    return float(t[j - 1] + (target - y0) / (y1 - y0) * (t[j] - t[j - 1]))


def _exp_approach(t: NDArray[np.float64], H_inf: float, B: float, tau: float, t1: float
                  ) -> NDArray[np.float64]:
    return H_inf - B * np.exp(-(t - t1) / tau)


def _fitted_minimum(t: NDArray[np.float64], H: NDArray[np.float64], Hs: NDArray[np.float64],
                    i_min: int, H_peak: float, w: int, band: float = 0.1) -> tuple[float, float]:
    """Minimum of a parabola fitted to the raw record around the smoothed minimum.

    The fit covers the contiguous samples where the smoothed record lies within ``band`` of
    the compaction above its minimum (at least two smoothing windows). Reading the minimum of a
    smoothed noisy record is biased low by the noise (the lowest wiggle wins); a fit over the
    whole bottom is not.
    """
    level = Hs[i_min] + band * (H_peak - Hs[i_min])
    lo = i_min
    while lo > 0 and Hs[lo - 1] <= level:
        lo -= 1
    hi = i_min
    while hi < H.size - 1 and Hs[hi + 1] <= level:
        hi += 1
    if hi - lo + 1 < 2 * w:
        lo, hi = max(0, i_min - w), min(H.size - 1, i_min + w)
    tt = t[lo:hi + 1] - t[i_min]
    c2, c1, c0 = np.polyfit(tt, H[lo:hi + 1], 2)
    if c2 > 0 and tt[0] <= -c1 / (2 * c2) <= tt[-1]:
        x = -c1 / (2 * c2)
    else:  # no interior vertex: the lower end of the fitted window
        x = tt[0] if np.polyval([c2, c1, c0], tt[0]) < np.polyval([c2, c1, c0], tt[-1]) else tt[-1]
    return float(np.polyval([c2, c1, c0], x)), float(t[i_min] + x)


def _features_core(t: NDArray[np.float64], H: NDArray[np.float64], w: int, polyorder: int,
                   plateau_fraction: float, recovery: float, tf_method: TfMethod,
                   min_method: str = "fit") -> dict[str, float]:
    Hs = savgol_filter(H, w, polyorder, mode="interp")
    i_min = int(np.argmin(Hs))
    i_peak = int(np.argmax(Hs[: i_min + 1]))
    span = t[-1] - t[0]
    plateau = t >= t[-1] - plateau_fraction * span
    if i_min == 0 or i_min >= np.flatnonzero(plateau)[0]:
        raise FitError("the minimum of the height record lies in the final plateau: the record "
                       "does not show mixing followed by re-segregation")
    H_final = float(np.mean(H[plateau]))
    if min_method == "fit":
        H_min, t_min = _fitted_minimum(t, H, Hs, i_min, float(Hs[i_peak]), w)
    else:
        H_min, t_min = float(Hs[i_min]), float(t[i_min])
    target = H_min + recovery * (H_final - H_min)
    t_cross = _crossing(t, Hs, i_min, target)
    # late-time exponential approach: fit from 50 % recovery to the end
    tau = t_exp = float("nan")
    i_half = np.flatnonzero((Hs >= H_min + 0.5 * (H_final - H_min)) & (np.arange(t.size) > i_min))
    if i_half.size and t.size - i_half[0] >= 4:
        sl = slice(int(i_half[0]), None)
        t1 = float(t[sl][0])
        B0 = max(H_final - float(Hs[sl][0]), 1e-6)
        try:
            with np.errstate(all="ignore"):
                popt, _ = curve_fit(lambda tt, a, b, c: _exp_approach(tt, a, b, c, t1),
                                    t[sl], H[sl], p0=(H_final, B0, max(span / 10, t[1] - t[0])),
                                    bounds=([-np.inf, 0.0, 1e-9 * span],
                                            [np.inf, np.inf, 1e3 * span]),
                                    maxfev=2000)
            H_inf, B, tau = (float(v) for v in popt)
            rise = H_inf - H_min
            if B > 0 and rise > 0:
                t_exp = t1 + tau * np.log(B / ((1 - recovery) * rise))
        except (RuntimeError, ValueError):
            pass
    t_f = t_cross if tf_method == "crossing" else float(t_exp)
    return {"H0_mm": float(Hs[0]), "H_peak_mm": float(Hs[i_peak]), "t_peak_s": float(t[i_peak]),
            "H_min_mm": H_min, "t_min_s": t_min, "dH_mm": float(Hs[i_peak] - H_min),
            "H_final_mm": H_final, "t_f_s": float(t_f), "tau_s": float(tau)}


def height_features(t_s: ArrayLike, H_mm: ArrayLike, *, smooth_s: float | None = None,
                    polyorder: int = 2, plateau_fraction: float = 0.2, recovery: float = 0.95,
                    tf_method: TfMethod = "crossing", n_boot: int = 0,
                    runs_mm: ArrayLike | None = None, seed: int = 0,
                    bias_correct: bool = True, min_method: str = "fit") -> HeightFeatures:
    """Extract the paper's features from one height record (module docstring for definitions).

    Parameters
    ----------
    t_s : array_like, shape (nt,)
        Times, s, strictly increasing and (nearly) uniformly spaced.
    H_mm : array_like, shape (nt,)
        Heights, mm.
    smooth_s : float, optional
        Width of the Savitzky-Golay window, s (default: 1 % of the record's span).
    polyorder : int
        Polynomial order of the smoothing (default 2).
    plateau_fraction : float
        Fraction of the record at its end averaged for the final plateau (default 0.2).
    recovery : float
        Fraction of the rise ``H_final - H_min`` that defines re-segregation (default 0.95).
    tf_method : {"crossing", "exponential"}
        Read ``t_f`` from the smoothed record, or from the exponential fit of the late approach.
    n_boot : int
        Bootstrap replicas for the uncertainties (0: none).
    runs_mm : array_like, shape (nrun, nt), optional
        The individual runs whose mean is ``H_mm``; with three or more, the bootstrap resamples
        runs instead of noise.
    seed : int
        Seed of the bootstrap.
    min_method : {"fit", "smoothed"}
        ``"fit"`` (default): the minimum of a parabola fitted to the raw bottom of the record
        (within 10 % of the compaction above the smoothed minimum); ``"smoothed"``: the minimum
        of the smoothed record (exact for a noise-free record, biased low by noise; a parabola
        misreads a kinked minimum by about 1 % of the compaction).
    bias_correct : bool
        With a bootstrap, remove the bootstrap estimate of the bias of the extrema
        ``H_min_mm`` and ``H_peak_mm`` (the minimum of a noisy record lies below the true one);
        the bias removed is in :attr:`HeightFeatures.bias`.

    Returns
    -------
    HeightFeatures

    Examples
    --------
    >>> t = np.linspace(0, 1000, 1001)
    >>> rec = 0.5 * (t > 100) * (1 - np.exp(-(t - 100) / 150))
    >>> H = 42 - 1.0 * np.exp(-((t - 100) / 60) ** 2) + rec
    >>> f = height_features(t, H)
    >>> round(f.H_min_mm, 2), round(f.t_min_s), round(f.H_final_mm, 2)
    (41.0, 98, 42.5)
    """
    t = np.asarray(t_s, dtype=float)
    H = np.asarray(H_mm, dtype=float)
    _validate_run("record", t, H, "<array>")
    check_in_open_interval("plateau_fraction", plateau_fraction, 0.0, 1.0)
    check_in_open_interval("recovery", recovery, 0.0, 1.0)
    if tf_method not in ("crossing", "exponential"):
        raise InputError(f"tf_method = {tf_method!r}: expected 'crossing' or 'exponential'")
    if t.size < 7:
        raise InputError(f"height record: {t.size} samples are too few for features (need >= 7)")
    dt = float(np.median(np.diff(t)))
    w = _window(t.size, dt, float(t[-1] - t[0]), smooth_s)
    polyorder = min(polyorder, w - 1)
    if min_method not in ("fit", "smoothed"):
        raise InputError(f"min_method = {min_method!r}: expected 'fit' or 'smoothed'")
    core = _features_core(t, H, w, polyorder, plateau_fraction, recovery, tf_method, min_method)
    noise = estimate_noise(H)
    std: dict[str, float] = {}
    bias: dict[str, float] = {}
    cov = None
    if n_boot > 0:
        rng = np.random.default_rng(seed)
        runs = None if runs_mm is None else np.atleast_2d(np.asarray(runs_mm, dtype=float))
        base = savgol_filter(H, w, polyorder, mode="interp")
        samples = []
        for _ in range(n_boot):
            if runs is not None and runs.shape[0] >= 3:
                Hb = runs[rng.integers(0, runs.shape[0], runs.shape[0])].mean(axis=0)
            else:
                Hb = base + noise * rng.standard_normal(H.size)
            try:
                samples.append(_features_core(t, Hb, w, polyorder, plateau_fraction, recovery,
                                              tf_method, min_method))
            except FitError:
                continue
        if len(samples) >= 2:
            keys = list(core)
            arr = np.array([[s[k] for k in keys] for s in samples])
            with np.errstate(invalid="ignore"):
                sd = np.nanstd(arr, axis=0, ddof=1)
            std = {k: float(v) for k, v in zip(keys, sd, strict=True)}
            sel = arr[:, [keys.index(k) for k in FEATURE_NAMES]]
            sel = sel[np.all(np.isfinite(sel), axis=1)]
            cov = np.cov(sel, rowvar=False) if sel.shape[0] >= 2 else None
            if bias_correct:
                # the extremum of a noisy record is biased (the minimum low, the peak high),
                # and so is a first crossing (early); the bootstrap replicas repeat that
                # bias, so subtract it once
                for k in ("H_min_mm", "H_peak_mm", "t_f_s"):
                    boot_mean = float(np.nanmean(arr[:, keys.index(k)]))
                    bias[k] = boot_mean - core[k]
                    core[k] -= bias[k]
                core["dH_mm"] = core["H_peak_mm"] - core["H_min_mm"]
    what = ("smoothed record" if tf_method == "crossing"
            else "exponential fit of the late approach")
    criterion = (f"first time after t_min the {what} recovers {recovery:.0%} of the rise "
                 "H_final - H_min")
    return HeightFeatures(**core, tf_criterion=criterion, noise_mm=noise, std=std, cov=cov,
                          bias=bias,
                          settings={"smooth_window_samples": w, "polyorder": polyorder,
                                    "plateau_fraction": plateau_fraction, "recovery": recovery,
                                    "tf_method": tf_method, "n_boot": n_boot,
                                    "bias_correct": bias_correct, "min_method": min_method})


# ---------------------------------------------------------------------------------------------
# Ensemble
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HeightEnsemble:
    """Runs on a common time grid, with their mean and spread.

    Attributes
    ----------
    t_s : ndarray, shape (nt,)
        Common time grid, s.
    H_runs_mm : ndarray, shape (nrun, nt)
        Heights of every run on the grid, mm.
    names, sources : tuple of str
        Run names and the files they came from.
    """

    t_s: NDArray[np.float64]
    H_runs_mm: NDArray[np.float64]
    names: tuple[str, ...]
    sources: tuple[str, ...] = ()

    @property
    def n_runs(self) -> int:
        """Number of runs."""
        return int(self.H_runs_mm.shape[0])

    @property
    def mean_mm(self) -> NDArray[np.float64]:
        """Mean height over runs, mm."""
        return self.H_runs_mm.mean(axis=0)

    @property
    def std_mm(self) -> NDArray[np.float64]:
        """Run-to-run standard deviation, mm (zeros for a single run)."""
        if self.n_runs < 2:
            return np.zeros_like(self.t_s)
        return self.H_runs_mm.std(axis=0, ddof=1)

    @property
    def sem_mm(self) -> NDArray[np.float64]:
        """Standard error of the mean, mm (zeros for a single run)."""
        return self.std_mm / np.sqrt(self.n_runs)

    def features(self, **kwargs: Any) -> HeightFeatures:
        """:func:`height_features` of the mean record (bootstrap over runs when >= 3 runs)."""
        return height_features(self.t_s, self.mean_mm, runs_mm=self.H_runs_mm, **kwargs)

    def run_features(self, **kwargs: Any) -> list[HeightFeatures]:
        """:func:`height_features` of every run separately."""
        return [height_features(self.t_s, h, **kwargs) for h in self.H_runs_mm]

    def to_frame(self) -> pd.DataFrame:
        """Table ``t_s, H_mm, H_std_mm, H_sem_mm`` of the mean record."""
        return pd.DataFrame({"t_s": self.t_s, "H_mm": self.mean_mm, "H_std_mm": self.std_mm,
                             "H_sem_mm": self.sem_mm})

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`to_frame` atomically (CSV or Parquet by extension)."""
        return write_table(self.to_frame(), path)

    def plot(self, ax: Any = None, highlight: str | None = None) -> Any:
        """Fig. 2a: see :func:`shearseg.plots.plot_height_records`."""
        from .plots import plot_height_records

        return plot_height_records(self, ax=ax, highlight=highlight)

    def __repr__(self) -> str:
        return (f"HeightEnsemble({self.n_runs} runs, {self.t_s.size} samples, "
                f"{self.t_s[0]:g}-{self.t_s[-1]:g} s)")
