r"""The velocity profile :math:`u(z)` and the shear rate, measured from particle trajectories.

The method of the paper (Sec. II, Figs. 3 and 4):

1. Every row of a tracks table (a particle in a frame, with its velocity ``vx_px_fr`` from a
   windowed linear fit) gives a sample of height above the moving bottom plate
   ``z_mm = (bottom_row_px - y_px) / px_per_mm``, velocity ``u_mm_s = vx_px_fr fps / px_per_mm``
   and time ``t_s`` (the ``t_s`` column, else ``frame / fps``). Samples before
   ``exclude_before_s`` (the initial transient, 37 s in the paper) are dropped.
2. The samples are histogrammed on a *fixed* grid (:class:`ProfileGrid`): equal-width depth bins
   (each cut into sub-bins), a fine velocity lattice per depth bin, time batches and the two
   particle sizes. Histograms of chunks of a long movie are merged by adding them
   (:class:`VelocityHistograms`, ``h1 + h2``).
3. In each depth bin the most likely velocity is the vertex of a parabola fitted to the peak of
   the velocity distribution (see :mod:`shearseg.profile.peak`: Freedman–Diaconis width,
   averaged shifted histogram, parabola on the log density, bootstrap standard error), together
   with the full width at half maximum (FWHM) and the counts; for both sizes together, each size
   and each time interval. The spread of the mean velocity across a bin is undone first (the
   sub-bin histograms are shifted by the local slope, ``demix``).
4. Boundary layers of thickness about ``d_L`` at the bottom and top plates are located from the
   jump in the shear rate (:func:`find_boundary_layers`; fallback: exactly ``d_L``, stated in
   the result), refined to where the layer's velocity line meets the fitted exponential, and
   excluded. The central region is rescaled to ``z in [0, 1]``.
5. ``u = u0_mm_s exp(-(z_mm - z_bottom_mm) / lam_mm) + c_mm_s`` is fitted to the central bins,
   weighted by their standard errors (:func:`fit_exponential`); the velocity scale is
   ``u0_mm_s + c_mm_s`` so that the dimensionless fit has ``u(0) = u0 + c = 1``, as in the paper.
   Physical and dimensionless parameters are related only through :class:`shearseg.units.Scales`.
6. The shear rate ``|du/dz|`` by finite differences of the binned profile, and from the fit.
7. Time independence: a chi-square test of the interval profiles against their weighted mean
   (and likewise small against large particles). The bootstrap errors are checked against the
   scatter of time batches (rows of one trajectory are correlated) and enlarged if needed.

A fit that cannot be made (too few bins with data, all velocities equal, a profile that does not
decay) raises :class:`~shearseg.errors.FitError`, or with ``on_fit_error="report"`` returns a
result whose ``fit.success`` is False and whose parameters are NaN: parameters are never invented.

Examples
--------
>>> from shearseg.profile import measure_profile
>>> from shearseg.testing import synthetic_tracks
>>> tracks = synthetic_tracks(n_samples=60_000, seed=3)
>>> res = measure_profile(tracks, fps=450.0, px_per_mm=10.0, d_large_mm=6.0, bins=30,
...                       exclude_before_s=37.0)
>>> f = res.fit       # truth: lam = 0.205, u0 = 0.866, c = 0.134
>>> abs(f.lam - 0.205) < 3 * f.lam_err, abs(f.u0 - 0.866) < 3 * f.u0_err
(True, True)

Where things live: :mod:`~shearseg.profile.grid` (samples, histogram grid),
:mod:`~shearseg.profile.peak` (most likely velocity per bin), :mod:`~shearseg.profile.layers`
(boundary layers), :mod:`~shearseg.profile.fit` (exponential fit, shear rate),
:mod:`~shearseg.profile.consistency` (time and size independence), :mod:`~shearseg.profile.result`
and :mod:`~shearseg.profile.measure` (the whole analysis).
"""

from __future__ import annotations

from typing import Any

from .consistency import ConsistencyTest, consistency_test, interval_error_factor
from .fit import ExponentialFit, finite_difference_shear, fit_exponential
from .grid import MIN_COUNT, SIZES, ProfileGrid, VelocityHistograms, accumulate, velocity_samples
from .layers import JUMP_RATIO, BoundaryLayers, find_boundary_layers
from .measure import analyze_histograms, measure_profile
from .options import ProfileOptions
from .peak import N_BOOT, PEAK_LEVEL, PeakEstimate, estimate_peak, minmod_gradient, peak_velocity
from .result import ProfileResult
from .smooth import SmoothedProfile, smooth_profile

__all__ = [
    "SIZES",
    "MIN_COUNT",
    "JUMP_RATIO",
    "N_BOOT",
    "PEAK_LEVEL",
    "PeakEstimate",
    "estimate_peak",
    "peak_velocity",
    "ProfileGrid",
    "VelocityHistograms",
    "velocity_samples",
    "accumulate",
    "BoundaryLayers",
    "find_boundary_layers",
    "ExponentialFit",
    "fit_exponential",
    "ConsistencyTest",
    "consistency_test",
    "interval_error_factor",
    "ProfileResult",
    "ProfileOptions",
    "analyze_histograms",
    "measure_profile",
    "finite_difference_shear",
    "SmoothedProfile",
    "smooth_profile",
    "minmod_gradient",
]


def __getattr__(name: str) -> Any:
    # docs and examples imported the test-data generator from here; it lives in shearseg.testing
    if name == "synthetic_tracks":
        import warnings

        from ..testing.profile import synthetic_tracks

        warnings.warn("shearseg.profile.synthetic_tracks moved: use "
                      "shearseg.testing.synthetic_tracks", DeprecationWarning, stacklevel=2)
        return synthetic_tracks
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
