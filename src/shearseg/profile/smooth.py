"""A measured velocity profile as the model's dimensionless, smoothed :class:`MeasuredProfile`.

The paper's exponential profile fits a shear cell; a chute, a plane Couette cell or any other
flow has its own ``u(z)``. :func:`smooth_profile` takes the binned velocities of the central
region (``shearseg profile --table``, the ``profile.csv`` of ``shearseg dem``) and makes the
profile the finite-volume model runs on:

- ``z`` is rescaled to ``[0, 1]`` over the central region and ``u`` is divided by its largest
  magnitude there (for the paper's profile, the plate-side velocity, so ``u(0) = 1`` as in the
  exponential fit); both through :class:`shearseg.units.Scales`;
- the bins are smoothed by a weighted cubic smoothing spline whose smoothness is chosen by
  generalised cross-validation (weights ``1/u_err^2``). Through raw, noisy points the monotone
  interpolant has a zero shear rate at every wiggle, where nothing would segregate;
- a profile whose slope still vanishes or reverses inside the region is refused: the model's
  segregation rate ``q = s |du/dz|`` would be zero there.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InputError, check_finite

__all__ = ["SmoothedProfile", "smooth_profile", "smooth_samples", "check_monotone",
           "MIN_SPLINE_BINS"]

#: Fewest bins a smoothing spline is fitted through (fewer are interpolated as they are).
MIN_SPLINE_BINS = 5
#: Depths at which the smoothed profile is sampled for the model.
_SAMPLES = 101


def check_monotone(z: np.ndarray, u: np.ndarray, *, where: str, smoothed: bool,
                   hint: str = "use the exponential fit of the same data, or a table with "
                               "smaller errors") -> None:
    """Refuse a profile whose slope vanishes or reverses inside the range.

    A segregating particle has to cross every depth at the speed ``q = s |du/dz|``; where a
    noisy measured ``u`` turns (a local extremum) the interpolated shear rate is zero and the
    model never reaches the segregated state. Near the top of a shear cell, where the true shear
    rate is small, velocity errors of 1 % already cause this.

    Raises
    ------
    InputError
        Prefixed by ``where``, naming the first interval where the slope turns.
    """
    du = np.diff(u) / np.diff(z)
    trend = np.sign(u[-1] - u[0]) or -1.0
    bad = np.flatnonzero(du * trend <= 0)
    if bad.size:
        i = int(bad[0])
        what = "the smoothed u(z)" if smoothed else "u(z)"
        raise InputError(
            f"{where}: {what} is not monotone: its slope vanishes or reverses between z = "
            f"{z[i]:.3g} and {z[i + 1]:.3g} ({bad.size} interval(s)), so the shear rate, and "
            "with it the segregation rate, would be zero there. The measured velocities are "
            f"too noisy where the shear is small; {hint}")


def smooth_samples(z: np.ndarray, u: np.ndarray, err: np.ndarray | None
                   ) -> tuple[np.ndarray, np.ndarray, bool]:
    """Smoothing-spline samples of sorted ``(z, u)`` (GCV smoothness), or the points as given.

    Returns ``(z, u, smoothed)``; fewer than :data:`MIN_SPLINE_BINS` points are returned as
    they are with ``smoothed = False``.
    """
    if z.size < MIN_SPLINE_BINS:
        return z, u, False
    from scipy.interpolate import make_smoothing_spline

    w = None if err is None else (1.0 / err**2) / np.mean(1.0 / err**2)
    spl = make_smoothing_spline(z, u, w=w)
    zs = np.linspace(z[0], z[-1], _SAMPLES)
    return zs, np.asarray(spl(zs), dtype=float), True


@dataclass(frozen=True)
class SmoothedProfile:
    """A measured profile in the model's units, with the scales that made it so.

    Attributes
    ----------
    profile : shearseg.model.MeasuredProfile
        Dimensionless ``u(z)`` on ``[0, 1]``.
    z_bottom_mm, z_top_mm : float
        The central region, mm.
    u_scale_mm_s : float
        The velocity that is 1 in the model, mm/s (the largest ``|u|`` of the central bins).
    n_bins : int
        Bins of the central region used.
    smoothed : bool
        Whether a smoothing spline was fitted (at least :data:`MIN_SPLINE_BINS` bins).
    """

    profile: Any
    z_bottom_mm: float
    z_top_mm: float
    u_scale_mm_s: float
    n_bins: int
    smoothed: bool
    notes: tuple[str, ...] = field(default=())

    @property
    def height_mm(self) -> float:
        """Thickness of the central region, mm."""
        return self.z_top_mm - self.z_bottom_mm

    def to_dict(self) -> dict[str, Any]:
        """Plain numbers and strings (JSON)."""
        return {"profile": "measured", "z_bottom_mm": self.z_bottom_mm,
                "z_top_mm": self.z_top_mm, "u_scale_mm_s": self.u_scale_mm_s,
                "n_bins": self.n_bins, "smoothed": self.smoothed, "notes": list(self.notes)}

    def report(self) -> str:
        """One paragraph for a terminal."""
        how = "smoothing spline (GCV)" if self.smoothed else "interpolated as given"
        shear = self.profile.shear_rate(np.array([0.0, 0.5, 1.0]))
        return (f"measured profile: {self.n_bins} bins over {self.z_bottom_mm:.2f} .. "
                f"{self.z_top_mm:.2f} mm, {how}; u scale {self.u_scale_mm_s:.4g} mm/s; "
                f"|du/dz| at z = 0, 0.5, 1: {shear[0]:.3g}, {shear[1]:.3g}, {shear[2]:.3g}")


def smooth_profile(z_mm: ArrayLike, u_mm_s: ArrayLike, u_err_mm_s: ArrayLike | None = None, *,
                   z_bottom_mm: float, z_top_mm: float, smooth: bool = True,
                   where: str = "measured profile") -> SmoothedProfile:
    """The model's profile from binned velocities of the central region.

    Parameters
    ----------
    z_mm, u_mm_s : array_like
        Bin heights (mm above the bottom) and velocities (mm/s); bins outside
        ``z_bottom_mm .. z_top_mm`` and rows with a missing value are left out.
    u_err_mm_s : array_like, optional
        Standard errors of ``u_mm_s``, mm/s: the spline's weights (equal weights without).
    z_bottom_mm, z_top_mm : float
        The central region, mm (model ``z = 0`` and ``1``).
    smooth : bool
        Fit the smoothing spline (default) or interpolate the bins as they are.
    where : str
        Prefix of error messages (a file or option).

    Returns
    -------
    SmoothedProfile

    Raises
    ------
    InputError
        Fewer than 3 usable bins, a profile that is not sheared, or one whose slope vanishes or
        reverses inside the region.

    Examples
    --------
    >>> z = np.linspace(3.0, 33.0, 16)
    >>> u = 40.0 * ((33.0 - 3.0) ** 1.5 - (33.0 - z) ** 1.5) / 30.0 ** 1.5 + 5.0  # Bagnold-like
    >>> p = smooth_profile(z, u, z_bottom_mm=3.0, z_top_mm=33.0)
    >>> round(p.u_scale_mm_s, 3), round(float(p.profile.u(1.0)), 3)
    (45.0, 1.0)
    """
    from ..model import MeasuredProfile
    from ..units import Scales

    check_finite("z_bottom_mm", z_bottom_mm)
    check_finite("z_top_mm", z_top_mm)
    if not z_top_mm > z_bottom_mm:
        raise InputError(f"{where}: z_top_mm = {z_top_mm!r} must exceed z_bottom_mm = "
                         f"{z_bottom_mm!r}")
    z = np.asarray(z_mm, dtype=float).ravel()
    u = np.asarray(u_mm_s, dtype=float).ravel()
    err = None if u_err_mm_s is None else np.asarray(u_err_mm_s, dtype=float).ravel()
    if z.size != u.size or (err is not None and err.size != z.size):
        raise InputError(f"{where}: z_mm, u_mm_s (and u_err_mm_s) must have the same length")
    keep = np.isfinite(z) & np.isfinite(u) & (z >= z_bottom_mm) & (z <= z_top_mm)
    if err is not None:
        good = np.isfinite(err) & (err > 0)
        err = err if good[keep].all() else None
    z, u = z[keep], u[keep]
    err = err[keep] if err is not None else None
    notes = [] if keep.all() else [f"{int((~keep).sum())} bin(s) outside the central region or "
                                   "without a velocity left out"]
    if z.size < 3:
        raise InputError(f"{where}: {z.size} usable bin(s) between {z_bottom_mm:g} and "
                         f"{z_top_mm:g} mm; expected at least 3")
    order = np.argsort(z, kind="stable")
    z, u = z[order], u[order]
    err = err[order] if err is not None else None
    if np.any(np.diff(z) <= 0):
        raise InputError(f"{where}: a depth is repeated; expected one bin per depth")
    if np.ptp(u) == 0:
        raise InputError(f"{where}: u is constant: nothing is sheared")
    scale = float(np.max(np.abs(u)))
    sc = Scales(float(z_bottom_mm), float(z_top_mm) - float(z_bottom_mm), scale)
    zd, ud = sc.z_to_model(z), sc.u_to_model(u)
    ed = None if err is None else err / scale
    n_bins = int(z.size)
    if smooth:
        zd, ud, smoothed = smooth_samples(zd, ud, ed)
    else:
        smoothed = False
    check_monotone(zd, ud, where=where, smoothed=smoothed)
    return SmoothedProfile(MeasuredProfile(zd, ud, name=where), float(z_bottom_mm),
                           float(z_top_mm), scale, n_bins, smoothed, tuple(notes))
