"""The shear profile of ``shearseg solve``: dimensionless, physical, from a fit or a table.

The model is dimensionless: depth ``z`` in units of the height of the central region (``0 <= z
<= 1``) and velocities in units of the velocity at its bottom, so ``u(0) = u0 + c = 1``. The
numbers that ``shearseg profile`` prints in mm and mm/s are converted here through
:class:`shearseg.units.Scales`, never by hand; a dimensionless profile that is not scaled so is
refused, because the model would answer with a wrong time and exit 0.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import InputError, check_finite, check_positive

__all__ = ["ProfileChoice", "choose_profile", "check_dimensionless", "read_profile_json",
           "profile_from_table", "U0_TOLERANCE"]

log = logging.getLogger("shearseg")

#: largest accepted |u0 + c - 1|: the fit makes it 1 exactly; printed to 3-4 digits it stays
#: within 1e-3
U0_TOLERANCE = 5e-3

PHYSICAL_HINT = ("for the physical numbers that `shearseg profile` prints, give --u0-mm-s, "
                 "--c-mm-s, --lam-mm and --height-mm (or --from-profile PROFILE.json)")


@dataclass
class ProfileChoice:
    """The profile to solve with, and where it came from.

    Attributes
    ----------
    profile : ShearProfile
    source : str
        ``"flags"``, ``"physical"``, ``"profile-json"`` or ``"table"``.
    fit_profile : ExponentialProfile or None
        For a table: the exponential fitted to the same rows (for the t_f comparison).
    notes : list of str
        What was done to the input (rows dropped, smoothing), for the JSON output.
    """

    profile: Any
    source: str
    fit_profile: Any = None
    notes: list[str] = field(default_factory=list)


def check_dimensionless(u0: float, lam: float | None, c: float, *, kind: str = "exponential",
                        names: tuple[str, str, str] = ("--u0", "--lam", "--c")) -> None:
    """Refuse a profile that is not in the model's units; warn about a suspicious ``lam``.

    The exponential profile goes through the library's
    :func:`shearseg.model.check_dimensionless` (``|u0 + c - 1|`` above 0.1 or ``lam`` above 5
    raise, a smaller deviation than 0.1 but above :data:`U0_TOLERANCE` warns); the message
    gains the physical options of ``shearseg solve``. A linear profile has no ``lam``: the
    same rule on ``u0 + c``.

    Raises
    ------
    InputError

    Examples
    --------
    >>> check_dimensionless(0.866, 0.205, 0.134)
    >>> check_dimensionless(4.94, 5.65, 0.74)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    shearseg.errors.InputError: u0 = 4.94, c = 0.74: u(0) = u0 + c = 5.68, expected 1 ...
    """
    from ..model import check_dimensionless as model_check

    n_u0, n_lam, n_c = names
    for name, value in ((n_u0, u0), (n_c, c)):
        check_finite(name, value)
    try:
        if kind == "exponential" and lam is not None:
            check_positive(n_lam, lam)
            model_check(u0, lam, c, tol=U0_TOLERANCE)
        elif abs(u0 + c - 1.0) > U0_TOLERANCE:
            raise InputError(f"u0 = {u0:g}, c = {c:g}: u(0) = u0 + c = {u0 + c:g}, expected 1 "
                             "(dimensionless)")
    except InputError as exc:
        raise InputError(f"{exc}; {PHYSICAL_HINT}") from None
    if kind == "exponential" and lam is not None and lam > 1.0:
        log.warning("%s %g is %.3g times the height of the central region (the paper's is "
                    "0.205): if it is in mm, give --lam-mm and --height-mm instead",
                    n_lam, lam, lam)


def _physical(args: argparse.Namespace) -> tuple[float, float, float | None]:
    """Dimensionless (u0, c, lam) from --u0-mm-s, --c-mm-s, --lam-mm, --height-mm."""
    from ..units import Scales

    if args.u0_mm_s is None:
        raise InputError("--u0-mm-s: needed with --c-mm-s/--lam-mm/--height-mm (the amplitude "
                         "of the profile, mm/s)")
    c_mm_s = 0.0 if args.c_mm_s is None else args.c_mm_s
    check_positive("--u0-mm-s", args.u0_mm_s)
    check_finite("--c-mm-s", c_mm_s)
    if args.profile == "linear":
        height = 1.0 if args.height_mm is None else check_positive("--height-mm", args.height_mm)
        lam = None
    else:
        if args.lam_mm is None or args.height_mm is None:
            raise InputError("--lam-mm and --height-mm (mm) are both needed with --u0-mm-s: "
                             "the model measures lambda in units of the height of the central "
                             "region")
        height = check_positive("--height-mm", args.height_mm)
        check_positive("--lam-mm", args.lam_mm)
    # z_bottom = 0: lambda is a length difference, so only the height matters
    sc = Scales(z_bottom_mm=0.0, height_mm=height, u_scale_mm_s=args.u0_mm_s + c_mm_s)
    u0 = float(sc.u_to_model(args.u0_mm_s))
    c = float(sc.u_to_model(c_mm_s))
    if args.profile != "linear":
        lam = float(sc.z_to_model(args.lam_mm))
    return u0, c, lam


def read_profile_json(path: str | Path) -> dict[str, Any]:
    """The fit in ``profile.json`` (``shearseg profile --json`` or ``analyze`` output).

    ``path`` may be the file or the folder of an ``analyze`` run. Returns the dict with the
    dimensionless ``u0, lam, c`` and, when present, ``z_bottom_mm, height_mm, u_scale_mm_s``.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "profile.json"
    if not p.is_file():
        raise InputError(f"--from-profile {path}: no such file (expected the profile.json of "
                         "`shearseg profile --json` or of an `analyze` output folder)")
    try:
        data = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"--from-profile {p}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"--from-profile {p}: expected a JSON object")
    nested = data.get("fit")
    fit: dict[str, Any] = nested if isinstance(nested, dict) else data
    ok = fit.get("fit_ok", fit.get("success", data.get("fit_ok", True)))
    if ok is False:
        msg = fit.get("message", data.get("message", "no message"))
        raise InputError(f"--from-profile {p}: the velocity-profile fit failed ({msg}); nothing "
                         "to solve with")
    out: dict[str, Any] = {}
    for key in ("u0", "lam", "c"):
        v = fit.get(key)
        if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
            raise InputError(f"--from-profile {p}: field {key!r} = {v!r}: expected the "
                             "dimensionless fit parameter (a finite number)")
        out[key] = float(v)
    for key in ("z_bottom_mm", "height_mm", "u_scale_mm_s"):
        v = fit.get(key, data.get(key))
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
            out[key] = float(v)
    out["path"] = str(p)
    return out


def _fit_exponential(z: np.ndarray, u: np.ndarray, err: np.ndarray | None) -> Any:
    """The weighted exponential fit of the table rows (for comparison), or None."""
    from scipy.optimize import curve_fit

    from ..model import ExponentialProfile

    def f(zz: np.ndarray, u0: float, lam: float, c: float) -> np.ndarray:
        return u0 * np.exp(-zz / lam) + c

    try:
        with np.errstate(all="ignore"):
            p, _ = curve_fit(f, z, u, p0=(0.9, 0.2, 0.1), sigma=err, absolute_sigma=False,
                             bounds=([1e-9, 1e-4, -10.0], [10.0, 100.0, 10.0]), maxfev=20000)
        return ExponentialProfile(u0=float(p[0]), lam=float(p[1]), c=float(p[2]))
    except (RuntimeError, ValueError, InputError):
        return None


def profile_from_table(path: str, *, smooth: bool, scales: dict[str, Any] | None) -> ProfileChoice:
    """A :class:`MeasuredProfile` from a table: ``z, u`` or ``shearseg profile --table`` output.

    A ``profile --table`` output is taken as it is: the rows of the central region (``in_fit``,
    else ``region == "central"`` and ``valid``), rows with a missing ``z`` or ``u`` dropped,
    sorted by depth, and (unless ``smooth`` is False) smoothed by a weighted cubic smoothing
    spline whose smoothness is chosen by generalised cross-validation (weights ``1/u_err^2``).
    A measured profile is noisy; through raw points the monotone interpolant has a zero shear
    rate at every wiggle, where nothing segregates, and t_f comes out several times too long.
    Without dimensionless ``z, u`` (the fit failed) the ``z_mm, u_mm_s`` columns are converted
    with the scales of ``--from-profile``.
    """
    from .._io import read_table
    from ..model import MeasuredProfile
    from ..profile.smooth import MIN_SPLINE_BINS, check_monotone, smooth_samples
    from ..units import Scales

    tab = read_table(path, what="profile table")
    cols = set(tab.columns)
    notes: list[str] = []
    rows = pd.Series(True, index=tab.index)
    if "in_fit" in cols:
        rows = tab["in_fit"].astype(str).str.lower().isin(["true", "1", "1.0"])
        notes.append(f"{int(rows.sum())} of {len(tab)} rows in the central region (in_fit)")
    elif "region" in cols:
        rows = tab["region"].astype(str) == "central"
        if "valid" in cols:
            rows &= tab["valid"].astype(str).str.lower().isin(["true", "1", "1.0"])
        notes.append(f"{int(rows.sum())} of {len(tab)} rows in the central region")
    sub = tab[rows]
    err_col = None
    if {"z", "u"} <= cols and sub[["z", "u"]].notna().all(axis=1).any():
        z = sub["z"].to_numpy(float)
        u = sub["u"].to_numpy(float)
        err_col = "u_err" if "u_err" in cols else None
        kind = "dimensionless"
    elif {"z_mm", "u_mm_s"} <= cols or {"z_mean_mm", "u_mm_s"} <= cols:
        if scales is None or not {"z_bottom_mm", "height_mm", "u_scale_mm_s"} <= set(scales):
            raise InputError(
                f"--profile-file {path}: has z_mm and u_mm_s but no dimensionless z and u (did "
                "the fit fail?): give --from-profile PROFILE.json for the scales (z_bottom_mm, "
                "height_mm, u_scale_mm_s), or columns z and u in the model's units")
        sc = Scales(scales["z_bottom_mm"], scales["height_mm"], scales["u_scale_mm_s"])
        zc = "z_mean_mm" if "z_mean_mm" in cols else "z_mm"
        z = sc.z_to_model(sub[zc].to_numpy(float))
        u = sc.u_to_model(sub["u_mm_s"].to_numpy(float))
        err_col = "u_err_mm_s" if "u_err_mm_s" in cols else None
        kind = "converted from mm and mm/s"
        notes.append(f"z_mm, u_mm_s converted with the scales of {scales.get('path')}")
    else:
        raise InputError(f"--profile-file {path}: expected columns z and u (dimensionless), or "
                         "the `shearseg profile --table` output (z_mm, u_mm_s, in_fit); found "
                         f"{', '.join(map(str, tab.columns))}")
    err = sub[err_col].to_numpy(float) if err_col else None
    if err is not None and kind != "dimensionless" and scales is not None:
        err = err / scales["u_scale_mm_s"]
    keep = np.isfinite(z) & np.isfinite(u)
    if err is not None:
        good_err = np.isfinite(err) & (err > 0)
        if good_err[keep].all():
            keep &= good_err
        else:
            err = None
    if (~keep).any():
        notes.append(f"{int((~keep).sum())} row(s) without a finite z or u dropped")
    z, u = z[keep], u[keep]
    err = err[keep] if err is not None else None
    order = np.argsort(z, kind="stable")
    z, u = z[order], u[order]
    err = err[order] if err is not None else None
    if z.size and (z.min() < -0.05 or z.max() > 1.05):
        raise InputError(
            f"--profile-file {path}: z runs from {z.min():.4g} to {z.max():.4g}; expected the "
            "model's depth 0 <= z <= 1 (in units of the height of the central region). For a "
            "table in mm give the `shearseg profile --table` output with --from-profile")
    if z.size and np.nanmax(np.abs(u)) > 1.5:
        raise InputError(
            f"--profile-file {path}: u reaches {np.nanmax(np.abs(u)):.4g}; expected the model's "
            "velocity, u(0) = 1 (in units of the velocity at the bottom of the central region)")
    if z.size < 3:
        raise InputError(f"--profile-file {path}: {z.size} usable row(s); expected at least 3")
    if np.any(np.diff(z) <= 0):
        i = int(np.flatnonzero(np.diff(z) <= 0)[0])
        raise InputError(f"--profile-file {path}: depth z = {z[i]:g} is repeated; expected "
                         "one row per depth")
    fit = _fit_exponential(z, u, err)
    n_rows = z.size
    smoothed = False
    if smooth:
        z, u, smoothed = smooth_samples(z, u, err)
        notes.append(f"smoothed: cubic smoothing spline (GCV) through {n_rows} rows, sampled "
                     f"at {z.size} depths" if smoothed
                     else f"not smoothed: {z.size} rows (a smoothing spline needs "
                     f"{MIN_SPLINE_BINS})")
    check_monotone(z, u, where=f"--profile-file {path}", smoothed=smoothed,
                   hint="use --from-profile PROFILE.json (the exponential fit of the same "
                        "data), or a table with smaller errors")
    profile = MeasuredProfile(z, u, name=str(path))
    return ProfileChoice(profile, "table", fit_profile=fit, notes=notes)


def choose_profile(args: argparse.Namespace) -> ProfileChoice:
    """The profile selected by the options of ``shearseg solve`` (see its ``--help``)."""
    from ..model import ExponentialProfile, LinearProfile

    dimless_given = [f for f, v in (("--u0", args.u0), ("--lam", args.lam), ("--c", args.c))
                     if v is not None]
    physical_given = [f for f, v in (("--u0-mm-s", args.u0_mm_s), ("--c-mm-s", args.c_mm_s),
                                     ("--lam-mm", args.lam_mm), ("--height-mm", args.height_mm))
                      if v is not None]
    sources = [n for n, on in (("--profile-file", args.profile_file is not None),
                               ("--from-profile", args.from_profile is not None
                                and args.profile_file is None),
                               (" ".join(dimless_given), bool(dimless_given)),
                               (" ".join(physical_given), bool(physical_given))) if on]
    if len(sources) > 1:
        raise InputError(f"{' and '.join(sources)}: give the profile one way only")
    if args.profile_file is not None:
        scales = read_profile_json(args.from_profile) if args.from_profile else None
        return profile_from_table(args.profile_file, smooth=not args.no_smooth, scales=scales)
    if args.from_profile is not None:
        fit = read_profile_json(args.from_profile)
        check_dimensionless(fit["u0"], fit["lam"], fit["c"],
                            names=("u0", "lam", "c"))
        return ProfileChoice(ExponentialProfile(u0=fit["u0"], lam=fit["lam"], c=fit["c"]),
                             "profile-json", notes=[f"exponential fit of {fit['path']}"])
    if physical_given:
        u0, c, lam = _physical(args)
        src = "physical"
    else:
        u0 = 0.866 if args.u0 is None else args.u0
        c = 0.134 if args.c is None else args.c
        lam = 0.205 if args.lam is None else args.lam
        src = "flags"
    if args.profile == "linear":
        check_dimensionless(u0, None, c, kind="linear")
        return ProfileChoice(LinearProfile(u0=u0, c=c), src)
    assert lam is not None
    check_dimensionless(u0, lam, c)
    return ProfileChoice(ExponentialProfile(u0=u0, lam=lam, c=c), src)
