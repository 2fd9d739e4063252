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
   the velocity distribution (see :mod:`shearseg._profile_peak`: Freedman–Diaconis width,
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
>>> from shearseg.profile import synthetic_tracks, measure_profile
>>> tracks = synthetic_tracks(n_samples=60_000, seed=3)
>>> res = measure_profile(tracks, fps=450.0, px_per_mm=10.0, d_large_mm=6.0, bins=30,
...                       exclude_before_s=37.0)
>>> f = res.fit       # truth: lam = 0.205, u0 = 0.866, c = 0.134
>>> abs(f.lam - 0.205) < 3 * f.lam_err, abs(f.u0 - 0.866) < 3 * f.u0_err
(True, True)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from ._profile_peak import N_BOOT, PEAK_LEVEL, PeakEstimate, estimate_peak, peak_velocity
from .errors import FitError, InputError, check_positive
from .units import Scales

if TYPE_CHECKING:  # pragma: no cover
    from .model import ExponentialProfile, MeasuredProfile

__all__ = [
    "SIZES",
    "PeakEstimate",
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
    "ProfileResult",
    "analyze_histograms",
    "measure_profile",
    "finite_difference_shear",
    "minmod_gradient",
    "synthetic_tracks",
]

#: Particle sizes, in the order of the size axis of :class:`VelocityHistograms`.
SIZES: tuple[str, str] = ("S", "L")
#: Default minimum number of samples for a depth bin to count.
MIN_COUNT = 30
#: Default shear-rate ratio across a plate boundary that counts as a jump.
JUMP_RATIO = 2.0

_TRACK_COLUMNS = ("frame", "y_px", "vx_px_fr", "size")


# ----------------------------------------------------------------------------------------------
# Samples and the fixed histogram grid


def _meta(tracks: pd.DataFrame) -> dict[str, Any]:
    meta = tracks.attrs.get("shearseg") if hasattr(tracks, "attrs") else None
    return dict(meta) if isinstance(meta, Mapping) else {}


def _resolve(name: str, value: Any, meta: Mapping[str, Any], key: str, hint: str) -> float:
    if value is None:
        value = meta.get(key)
    if value is None:
        raise InputError(f"{name}: not given and the tracks table has no '{key}' metadata; {hint}")
    return check_positive(name, value)


def velocity_samples(
    tracks: pd.DataFrame,
    *,
    fps: float | None = None,
    px_per_mm: float | None = None,
    bottom_row_px: float | None = None,
    where: str = "tracks",
) -> pd.DataFrame:
    """Samples ``z_mm, u_mm_s, t_s, size`` of a tracks table (rows without a velocity dropped).

    Parameters
    ----------
    tracks : DataFrame
        Tracks table (``frame``, ``y_px``, ``vx_px_fr``, ``size`` and optionally ``t_s``; see
        ``docs/architecture.md``). Missing ``fps``/``px_per_mm``/``bottom_row_px`` are read from
        ``tracks.attrs["shearseg"]``.
    fps : float, optional
        Frame rate, 1/s.
    px_per_mm : float, optional
        Image scale, px/mm.
    bottom_row_px : float, optional
        Image row of the moving bottom plate, px (default: the bottom edge of the image,
        ``frame_shape[0] - 0.5`` in the pixel-centre convention).
    where : str
        Name of the table in error messages (a file name).

    Returns
    -------
    DataFrame
        ``z_mm`` (height above the plate, mm), ``u_mm_s`` (horizontal velocity, mm/s, positive
        along the plate's motion), ``t_s`` (s), ``size`` (``"S"``/``"L"``).
    """
    if not isinstance(tracks, pd.DataFrame):
        raise InputError(f"{where}: expected a pandas DataFrame (tracks table), got "
                         f"{type(tracks).__name__}")
    missing = [c for c in _TRACK_COLUMNS if c not in tracks.columns]
    if missing:
        raise InputError(f"{where}: missing column(s) {', '.join(missing)}; a tracks table has "
                         f"frame, x_px, y_px, size, particle, vx_px_fr, vy_px_fr")
    meta = _meta(tracks)
    fps = _resolve("fps", fps, meta, "fps", "pass fps (frames per second) or --fps/--config")
    px_per_mm = _resolve("px_per_mm", px_per_mm, meta, "px_per_mm",
                         "pass px_per_mm or --px-per-mm/--config")
    if bottom_row_px is None:
        shape = meta.get("frame_shape")
        if shape is None:
            raise InputError(f"bottom_row_px: not given and {where} has no 'frame_shape' "
                             "metadata (CSV tables lose it); pass bottom_row_px / --bottom-row")
        bottom_row_px = float(shape[0]) - 0.5
    bottom_row_px = float(bottom_row_px)
    if not math.isfinite(bottom_row_px):
        raise InputError(f"bottom_row_px = {bottom_row_px!r}: expected a finite image row (px)")
    size = tracks["size"].astype(str).to_numpy()
    bad = ~np.isin(size, SIZES)
    if bad.any():
        raise InputError(f"{where}: column 'size' has {int(bad.sum())} value(s) other than 'S'/'L' "
                         f"(first: {size[bad][0]!r})")
    y = pd.to_numeric(tracks["y_px"], errors="coerce").to_numpy(dtype=float)
    vx = pd.to_numeric(tracks["vx_px_fr"], errors="coerce").to_numpy(dtype=float)
    if "t_s" in tracks.columns:
        t = pd.to_numeric(tracks["t_s"], errors="coerce").to_numpy(dtype=float)
    else:
        t = pd.to_numeric(tracks["frame"], errors="coerce").to_numpy(dtype=float) / fps
    keep = np.isfinite(vx) & np.isfinite(y) & np.isfinite(t)
    return pd.DataFrame({
        "z_mm": (bottom_row_px - y[keep]) / px_per_mm,
        "u_mm_s": vx[keep] * fps / px_per_mm,
        "t_s": t[keep],
        "size": size[keep],
    })


@dataclass(frozen=True, eq=False)
class ProfileGrid:
    """The fixed histogram edges: depth bins (with sub-bins), velocity lattices, time intervals.

    Each depth bin ``i`` has its own velocity lattice of ``n_u`` fine bins of width
    ``du_mm_s[i]`` starting at ``u_lo_mm_s[i]`` (narrow distributions near the top need a finer
    lattice than wide ones in the shear band). Each depth bin is split into ``n_sub`` equal
    sub-bins, used to undo the spread of the mean velocity across the bin (see
    :func:`analyze_histograms`). Velocities outside a lattice are counted as under/overflow.

    Parameters
    ----------
    z_edges_mm : array_like, shape (nz + 1,)
        Depth-bin edges, height above the bottom plate, mm, strictly increasing.
    u_lo_mm_s : array_like, shape (nz,)
        Lower edge of each bin's velocity lattice, mm/s (a scalar is broadcast).
    du_mm_s : array_like, shape (nz,)
        Fine lattice width of each bin, mm/s (> 0; a scalar is broadcast).
    n_u : int
        Number of fine velocity bins per lattice.
    t_edges_s : array_like, shape (nt + 1,)
        Edges of the time batches, s, strictly increasing.
    n_sub : int
        Sub-bins per depth bin (>= 1).
    batches : int
        Time batches per time interval (``nt`` must be a multiple): the intervals compared in
        the time-independence test are groups of ``batches`` consecutive batches, and the
        scatter of all batches checks the per-bin standard errors (batch means, see
        :func:`analyze_histograms`).

    Examples
    --------
    >>> g = ProfileGrid.regular(z_max_mm=40.0, bins=20, u_range_mm_s=(-5.0, 15.0),
    ...                         du_mm_s=0.05, t_edges_s=[37.0, 100.0])
    >>> g.nz, g.n_u, g.nt, float(g.z_edges_mm[1])
    (20, 400, 1, 2.0)
    """

    z_edges_mm: NDArray[np.float64]
    u_lo_mm_s: NDArray[np.float64]
    du_mm_s: NDArray[np.float64]
    n_u: int
    t_edges_s: NDArray[np.float64]
    n_sub: int = 4
    batches: int = 1

    def __post_init__(self) -> None:
        for name in ("z_edges_mm", "t_edges_s"):
            arr = np.asarray(getattr(self, name), dtype=float).ravel()
            if arr.size < 2 or not np.all(np.isfinite(arr)) or np.any(np.diff(arr) <= 0):
                raise InputError(f"{name}: expected at least 2 finite, strictly increasing edges")
            object.__setattr__(self, name, arr)
        nz = self.z_edges_mm.size - 1
        for name in ("u_lo_mm_s", "du_mm_s"):
            arr = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (nz,)).copy()
            if not np.all(np.isfinite(arr)):
                raise InputError(f"{name}: expected finite values (mm/s), one per depth bin")
            object.__setattr__(self, name, arr)
        if np.any(self.du_mm_s <= 0):
            raise InputError(f"du_mm_s = {self.du_mm_s.min():g}: lattice widths must be positive")
        if int(self.n_u) < 1 or int(self.n_sub) < 1:
            raise InputError(f"n_u = {self.n_u!r}, n_sub = {self.n_sub!r}: expected >= 1")
        object.__setattr__(self, "n_u", int(self.n_u))
        object.__setattr__(self, "n_sub", int(self.n_sub))
        nt = self.t_edges_s.size - 1
        if int(self.batches) < 1 or nt % int(self.batches):
            raise InputError(f"batches = {self.batches!r}: expected a divisor of the number of "
                             f"time batches ({nt})")
        object.__setattr__(self, "batches", int(self.batches))

    @classmethod
    def regular(cls, *, z_max_mm: float, bins: int, u_range_mm_s: tuple[float, float],
                du_mm_s: float, t_edges_s: ArrayLike, z_min_mm: float = 0.0,
                n_sub: int = 4, batches: int = 1) -> ProfileGrid:
        """Equal depth bins on ``[z_min_mm, z_max_mm]``, one lattice of ``du_mm_s`` (mm/s) for all.

        The lattice is aligned on multiples of ``du_mm_s``.
        """
        bins = int(bins)
        if bins < 3:
            raise InputError(f"bins = {bins}: expected at least 3 depth bins")
        check_positive("du_mm_s", du_mm_s)
        lo, hi = (float(v) for v in u_range_mm_s)
        if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
            raise InputError(f"u_range_mm_s = {u_range_mm_s!r}: expected (low, high), low < high")
        k0 = math.floor(lo / du_mm_s)
        k1 = math.ceil(hi / du_mm_s)
        return cls(np.linspace(z_min_mm, z_max_mm, bins + 1), np.full(bins, k0 * du_mm_s),
                   np.full(bins, float(du_mm_s)), max(k1 - k0, 1),
                   np.asarray(t_edges_s, dtype=float), n_sub, batches)

    @classmethod
    def from_samples(cls, samples: pd.DataFrame, *, bins: int = 30,
                     intervals: int | Sequence[float] = 3, batches: int = 4,
                     z_max_mm: float | None = None, min_count: int = MIN_COUNT,
                     n_sub: int = 4, max_n_u: int = 2000) -> ProfileGrid:
        """A grid fitted to ``samples`` (from :func:`velocity_samples`).

        Depth bins cover ``[0, z_max_mm]`` (default: the highest sample). For each depth bin
        with at least ``min_count`` samples the lattice spans its 0.5–99.5 % quantile range
        widened by half that range on each side (wilder values are counted as outliers), with a
        width of an eighth of its Freedman–Diaconis width (but at least range / ``max_n_u``);
        sparser bins use the whole sample's range and the median width. ``intervals`` equal
        time intervals span the samples (or ``intervals`` are their edges, s), each cut into
        ``batches`` equal batches. For chunked processing build the grid once (from the
        first chunk, or explicitly) and reuse it.
        """
        if len(samples) == 0:
            raise InputError("tracks: no samples with a finite velocity (after the exclusion)")
        z = samples["z_mm"].to_numpy()
        u = samples["u_mm_s"].to_numpy()
        t = samples["t_s"].to_numpy()
        if z_max_mm is None:
            z_max_mm = float(z.max())
            if not z_max_mm > 0:
                raise InputError(f"tracks: every sample lies at or below the bottom plate "
                                 f"(highest z_mm = {z_max_mm:g}); check bottom_row_px")
            z_max_mm = z_max_mm * (1 + 1e-9) + 1e-12
        bins = int(bins)
        edges = np.linspace(0.0, z_max_mm, bins + 1)
        iz = np.searchsorted(edges, z, side="right") - 1
        df = pd.DataFrame({"iz": iz, "u": u})
        df = df[(df["iz"] >= 0) & (df["iz"] < bins)]
        g = df.groupby("iz")["u"]
        n = g.size().reindex(range(bins), fill_value=0)
        q = g.quantile([0.005, 0.25, 0.75, 0.995]).unstack().reindex(range(bins))
        lo_all, hi_all = np.quantile(u, [0.005, 0.995])
        lo = q[0.005].to_numpy(float)
        hi = q[0.995].to_numpy(float)
        fd = 2.0 * (q[0.75] - q[0.25]).to_numpy(float) / np.maximum(n.to_numpy(), 1) ** (1 / 3)
        dense = (n.to_numpy() >= min_count) & np.isfinite(fd) & (fd > 0)
        lo = np.where(dense, lo, lo_all)
        hi = np.where(dense, hi, hi_all)
        spread = np.maximum(hi - lo, 0.0)
        du_default = float(np.median(fd[dense])) / 8.0 if dense.any() else (
            (hi_all - lo_all) / 1000.0 if hi_all > lo_all else max(abs(float(lo_all)), 1.0) * 1e-3)
        du = np.where(dense, fd / 8.0, du_default)
        lo, hi = lo - 0.5 * spread - 10 * du, hi + 0.5 * spread + 10 * du
        du = np.maximum(du, (hi - lo) / max_n_u)
        u_lo = np.floor(lo / du) * du
        n_u = int(np.max(np.ceil((hi - u_lo) / du)))
        if isinstance(intervals, int | np.integer):
            if int(intervals) < 1:
                raise InputError(f"intervals = {intervals!r}: expected at least 1 time interval")
            t_lo, t_hi = float(t.min()), float(t.max())
            t_hi = t_hi + max(abs(t_hi), 1.0) * 1e-9
            t_int = np.linspace(t_lo, t_hi, int(intervals) + 1)
        else:
            t_int = np.asarray(intervals, dtype=float).ravel()
            if t_int.size < 2 or not np.all(np.isfinite(t_int)) or np.any(np.diff(t_int) <= 0):
                raise InputError(f"intervals = {list(t_int)!r}: expected at least 2 finite, "
                                 "increasing time edges (s)")
        b = int(batches)
        if b < 1:
            raise InputError(f"batches = {batches!r}: expected at least 1 batch per interval")
        frac = np.arange(b) / b
        t_edges = np.append((t_int[:-1, None] + np.diff(t_int)[:, None] * frac).ravel(),
                            t_int[-1])
        return cls(edges, u_lo, du, n_u, t_edges, n_sub, b)

    @property
    def nz(self) -> int:
        """Number of depth bins."""
        return self.z_edges_mm.size - 1

    @property
    def nt(self) -> int:
        """Number of time batches (``intervals * batches``)."""
        return self.t_edges_s.size - 1

    @property
    def n_intervals(self) -> int:
        """Number of time intervals compared in the time-independence test."""
        return self.nt // self.batches

    @property
    def interval_edges_s(self) -> NDArray[np.float64]:
        """Edges of the time intervals, s."""
        return self.t_edges_s[:: self.batches]

    @property
    def z_centres_mm(self) -> NDArray[np.float64]:
        """Depth-bin centres, mm."""
        return 0.5 * (self.z_edges_mm[1:] + self.z_edges_mm[:-1])

    @property
    def z_sub_edges_mm(self) -> NDArray[np.float64]:
        """Sub-bin edges, mm, shape ``(nz * n_sub + 1,)``."""
        e = self.z_edges_mm
        frac = np.arange(self.n_sub) / self.n_sub
        inner = (e[:-1, None] + np.diff(e)[:, None] * frac[None, :]).ravel()
        return np.append(inner, e[-1])

    def u_edges_mm_s(self, i: int) -> NDArray[np.float64]:
        """Fine velocity-lattice edges of depth bin ``i``, mm/s."""
        return self.u_lo_mm_s[i] + self.du_mm_s[i] * np.arange(self.n_u + 1)

    def same_as(self, other: ProfileGrid) -> bool:
        """True when both grids have identical edges (histograms can be merged)."""
        return (np.array_equal(self.z_edges_mm, other.z_edges_mm)
                and np.array_equal(self.t_edges_s, other.t_edges_s)
                and np.array_equal(self.u_lo_mm_s, other.u_lo_mm_s)
                and np.array_equal(self.du_mm_s, other.du_mm_s)
                and self.n_u == other.n_u and self.n_sub == other.n_sub
                and self.batches == other.batches)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON description of the grid."""
        return {"z_edges_mm": self.z_edges_mm.tolist(), "u_lo_mm_s": self.u_lo_mm_s.tolist(),
                "du_mm_s": self.du_mm_s.tolist(), "n_u": self.n_u,
                "t_edges_s": self.t_edges_s.tolist(), "n_sub": self.n_sub,
                "batches": self.batches}


@dataclass(eq=False)
class VelocityHistograms:
    """Velocity histograms per time interval, size and depth sub-bin, on a fixed grid.

    Histograms of different chunks of data on the same :class:`ProfileGrid` merge by ``+``.

    Attributes
    ----------
    grid : ProfileGrid
    counts : ndarray of int64, shape (nt, 2, nz, n_sub, n_u)
        Samples per (interval, size S/L, depth bin, sub-bin, fine velocity bin).
    z_sum_mm : ndarray, shape (nt, 2, nz, n_sub)
        Sum of heights of the histogrammed samples, mm (for mean heights).
    u_sum_mm_s : ndarray, shape (nt, 2, nz)
        Sum of their velocities, mm/s (for means).
    n_under, n_over : ndarray of int64, shape (nt, 2, nz)
        Samples below / above the velocity lattice (counted, not histogrammed).
    n_outside : int
        Samples outside the depth bins or time intervals.
    """

    grid: ProfileGrid
    counts: NDArray[np.int64]
    z_sum_mm: NDArray[np.float64]
    u_sum_mm_s: NDArray[np.float64]
    n_under: NDArray[np.int64]
    n_over: NDArray[np.int64]
    n_outside: int = 0

    @classmethod
    def empty(cls, grid: ProfileGrid) -> VelocityHistograms:
        """All-zero histograms on ``grid``."""
        shape = (grid.nt, len(SIZES), grid.nz)
        sub = (*shape, grid.n_sub)
        return cls(grid, np.zeros((*sub, grid.n_u), np.int64), np.zeros(sub), np.zeros(shape),
                   np.zeros(shape, np.int64), np.zeros(shape, np.int64), 0)

    def add(self, samples: pd.DataFrame) -> VelocityHistograms:
        """Accumulate ``samples`` (``z_mm, u_mm_s, t_s, size``) in place; returns ``self``."""
        g = self.grid
        z = samples["z_mm"].to_numpy(dtype=float)
        u = samples["u_mm_s"].to_numpy(dtype=float)
        t = samples["t_s"].to_numpy(dtype=float)
        s = np.where(samples["size"].to_numpy() == SIZES[0], 0, 1)
        isub = np.searchsorted(g.z_sub_edges_mm, z, side="right") - 1
        it = np.searchsorted(g.t_edges_s, t, side="right") - 1
        inside = (isub >= 0) & (isub < g.nz * g.n_sub) & (it >= 0) & (it < g.nt)
        self.n_outside += int((~inside).sum())
        isub, it, s, z, u = isub[inside], it[inside], s[inside], z[inside], u[inside]
        iz = isub // g.n_sub
        iu = np.floor((u - g.u_lo_mm_s[iz]) / g.du_mm_s[iz])
        under, over = iu < 0, iu >= g.n_u
        cell = (it * len(SIZES) + s) * g.nz + iz
        ncell = g.nt * len(SIZES) * g.nz
        self.n_under += np.bincount(cell[under], minlength=ncell).reshape(self.n_under.shape)
        self.n_over += np.bincount(cell[over], minlength=ncell).reshape(self.n_over.shape)
        ok = ~(under | over)
        cell, isub, iu, z, u = cell[ok], isub[ok], iu[ok].astype(np.int64), z[ok], u[ok]
        subcell = cell * g.n_sub + isub % g.n_sub
        nsub = ncell * g.n_sub
        self.counts += np.bincount(subcell * g.n_u + iu, minlength=nsub * g.n_u).reshape(
            self.counts.shape)
        self.z_sum_mm += np.bincount(subcell, weights=z, minlength=nsub).reshape(
            self.z_sum_mm.shape)
        self.u_sum_mm_s += np.bincount(cell, weights=u, minlength=ncell).reshape(
            self.u_sum_mm_s.shape)
        return self

    def __add__(self, other: VelocityHistograms) -> VelocityHistograms:
        if not isinstance(other, VelocityHistograms):
            return NotImplemented
        if not self.grid.same_as(other.grid):
            raise InputError("histograms: cannot merge histograms on different grids (depth, "
                             "velocity and time edges must be identical)")
        return VelocityHistograms(
            self.grid, self.counts + other.counts, self.z_sum_mm + other.z_sum_mm,
            self.u_sum_mm_s + other.u_sum_mm_s, self.n_under + other.n_under,
            self.n_over + other.n_over, self.n_outside + other.n_outside)

    @property
    def n_samples(self) -> int:
        """Samples histogrammed (inside the grid, velocities on the lattices)."""
        return int(self.counts.sum())

    def __repr__(self) -> str:
        g = self.grid
        return (f"VelocityHistograms({self.n_samples} samples; {g.nz} depth bins x {g.n_sub} "
                f"sub-bins, {g.nt} interval(s), lattices of {g.n_u} bins)")


def accumulate(tracks: pd.DataFrame, grid: ProfileGrid, *, fps: float | None = None,
               px_per_mm: float | None = None, bottom_row_px: float | None = None,
               exclude_before_s: float = 0.0, where: str = "tracks") -> VelocityHistograms:
    """Histograms of one tracks table (or one chunk of it) on a fixed ``grid``.

    Examples
    --------
    >>> tr = synthetic_tracks(n_samples=20_000, seed=1)
    >>> grid = ProfileGrid.regular(z_max_mm=40.0, bins=30, u_range_mm_s=(-20.0, 40.0),
    ...                            du_mm_s=0.02, t_edges_s=[37.0, 250.0, 460.0, 1000.0])
    >>> a = accumulate(tr.iloc[:10_000], grid, fps=450.0, px_per_mm=10.0)
    >>> b = accumulate(tr.iloc[10_000:], grid, fps=450.0, px_per_mm=10.0)
    >>> np.array_equal((a + b).counts, accumulate(tr, grid, fps=450.0, px_per_mm=10.0).counts)
    True
    """
    samples = velocity_samples(tracks, fps=fps, px_per_mm=px_per_mm,
                               bottom_row_px=bottom_row_px, where=where)
    samples = samples[samples["t_s"] >= exclude_before_s]
    return VelocityHistograms.empty(grid).add(samples)


# ----------------------------------------------------------------------------------------------
# Per-bin estimates


def _shift(a: NDArray[np.int64], k: int) -> NDArray[np.int64]:
    """``a`` moved by ``k`` bins along its axis, zero-filled (what falls off is dropped)."""
    out = np.zeros_like(a)
    if k == 0:
        out[:] = a
    elif 0 < k < a.size:
        out[k:] = a[:-k]
    elif -a.size < k < 0:
        out[:k] = a[-k:]
    return out


def minmod_gradient(z: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
    """Slope du/dz at each point: the one-sided difference of smaller magnitude (minmod limiter).

    Zero where the two one-sided slopes differ in sign (a noisy or extreme point), the one-sided
    slope at the ends. Unlike a central difference it does not smear a kink (the edge of a
    boundary layer) onto its neighbours.

    Examples
    --------
    >>> minmod_gradient([0, 1, 2, 3], [0, 1, 3, 2]).tolist()
    [1.0, 1.0, 0.0, -1.0]
    """
    z = np.asarray(z, dtype=float)
    u = np.asarray(u, dtype=float)
    if z.size < 2:
        return np.zeros_like(z)
    d = np.diff(u) / np.diff(z)
    left = np.concatenate([[d[0]], d])
    right = np.concatenate([d, [d[-1]]])
    return np.where(left * right > 0, np.where(np.abs(left) < np.abs(right), left, right), 0.0)


def _bin_table(hist: VelocityHistograms, counts: NDArray[np.int64], z_sum: NDArray[np.float64],
               u_sum: NDArray[np.float64], *, min_count: int, n_boot: int, seed: int,
               level: float, gradient: NDArray[np.float64] | None = None) -> pd.DataFrame:
    """Per-depth-bin peak estimates of ``counts`` (shape (nz, n_sub, n_u)).

    With ``gradient`` (du/dz per bin, 1/s) the sub-bin histograms are first moved by
    ``-gradient (z_sub - z_mean)`` (to the nearest lattice bin), so that the spread of the mean
    velocity across the bin does not widen or skew the distribution whose peak is taken.
    """
    g = hist.grid
    rows = []
    for i in range(g.nz):
        n_sub = counts[i].sum(axis=1)
        n = int(n_sub.sum())
        z_mean = float(z_sum[i].sum() / n) if n else math.nan
        if gradient is not None and n and np.isfinite(gradient[i]) and gradient[i] != 0:
            c = np.zeros(g.n_u, dtype=np.int64)
            for j in np.flatnonzero(n_sub):
                dz = z_sum[i, j] / n_sub[j] - z_mean
                c += _shift(counts[i, j], int(round(-gradient[i] * dz / g.du_mm_s[i])))
        else:
            c = counts[i].sum(axis=0)
        est = estimate_peak(c, g.u_lo_mm_s[i], g.du_mm_s[i], n_boot=n_boot, seed=seed + i,
                            level=level, mean=u_sum[i] / n if n else None)
        if n == 0:
            note = "no data"
        elif n < min_count:
            note = f"too few samples: {n} < min_count = {min_count}"
        else:
            note = ""
        rows.append({
            "z_lo_mm": g.z_edges_mm[i], "z_hi_mm": g.z_edges_mm[i + 1],
            "z_mm": g.z_centres_mm[i], "z_mean_mm": z_mean,
            "n": n, "u_mm_s": est.mode, "u_err_mm_s": est.stderr, "fwhm_mm_s": est.fwhm,
            "mean_mm_s": est.mean, "median_mm_s": est.median, "hist_width_mm_s": est.width,
            "peak_method": est.method, "valid": note == "", "note": note,
            "gradient_per_s": (float(gradient[i]) if gradient is not None else math.nan),
        })
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------------------------
# Boundary layers


@dataclass(frozen=True)
class BoundaryLayers:
    """The bottom and top boundary layers and the central region between them.

    Attributes
    ----------
    z_bottom_mm : float
        Upper edge of the bottom layer (bottom of the central region), mm above the plate.
    z_top_mm : float
        Lower edge of the top layer (top of the central region), mm.
    z_plate_top_mm : float
        Position of the top plate, mm: given, or estimated as the upper edge of the highest
        valid bin plus the small particles' radius, at most the top edge of the image.
    method_bottom, method_top : str
        ``"jump"`` (found from the shear-rate jump) or ``"fallback"`` (exactly ``d_L``).
    ratio_bottom, ratio_top : float
        Shear-rate ratio layer / bulk across the chosen boundary (inf: the bulk side has no
        positive shear rate; NaN: not measurable).
    d_large_mm : float
        Large-particle diameter used as the nominal layer thickness, mm.
    z_bottom_err_mm, z_top_err_mm : float
        Standard errors of the two boundaries, mm (0 for a fallback boundary, which is a choice,
        and before refinement); propagated into the fitted parameters.
    """

    z_bottom_mm: float
    z_top_mm: float
    z_plate_top_mm: float
    method_bottom: str
    method_top: str
    ratio_bottom: float
    ratio_top: float
    d_large_mm: float
    z_bottom_err_mm: float = 0.0
    z_top_err_mm: float = 0.0

    @property
    def height_mm(self) -> float:
        """Thickness of the central region, mm."""
        return self.z_top_mm - self.z_bottom_mm

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (used by :meth:`ProfileResult.summary`)."""
        return {
            "bottom_mm": [0.0, self.z_bottom_mm], "top_mm": [self.z_top_mm, self.z_plate_top_mm],
            "method_bottom": self.method_bottom, "method_top": self.method_top,
            "ratio_bottom": self.ratio_bottom, "ratio_top": self.ratio_top,
            "d_large_mm": self.d_large_mm, "z_bottom_err_mm": self.z_bottom_err_mm,
            "z_top_err_mm": self.z_top_err_mm,
        }


def _layer_errors(u: NDArray[np.float64], err: NDArray[np.float64] | None
                  ) -> NDArray[np.float64] | None:
    """Bin errors for the layer fits: the standard errors, at least ``_ERR_FLOOR`` of ``|u|``."""
    if err is None:
        return None
    return np.hypot(err, _ERR_FLOOR * np.abs(u))


def _weights(err: NDArray[np.float64] | None, n: int) -> NDArray[np.float64]:
    """Inverse-variance weights; equal weights without (finite, positive) errors."""
    if err is None:
        return np.ones(n)
    e = np.asarray(err, dtype=float)
    ok = np.isfinite(e) & (e > 0)
    if not ok.any():
        return np.ones(n)
    # a bin without a usable error gets the smallest weight of the others (never infinite)
    floor = float(np.max(e[ok]))
    return 1.0 / np.where(ok, e, floor) ** 2


#: Smallest relative error of a bin's velocity in the layer fits (fraction of ``|u|``): the most
#: likely velocity is not trusted to better than that (de-mixing across a steeply sheared bin,
#: windowed velocities; in the synthetic chain the lowest bin is 0.4 % high, 8 standard errors).
_ERR_FLOOR = 0.01

#: Decay lengths tried for the bulk side of the two-segment fit, in units of d_L (log-spaced;
#: the longest is a straight line for all practical purposes).
_BULK_DECAY_D = np.geomspace(0.2, 200.0, 61)


def _find_jump(z: NDArray[np.float64], u: NDArray[np.float64], err: NDArray[np.float64] | None,
               lo_mm: float, hi_mm: float, window: tuple[float, float], spacing: float,
               ratio_mm: float, layer_below: bool) -> tuple[float, float]:
    """Layer edge as the breakpoint of a weighted two-segment fit of ``u(z)`` near a plate.

    Over the bins in ``window`` (mm) the profile is modelled as a straight line on the layer
    side of a breakpoint ``e`` and an exponential ``A + B L (1 - exp(-(z - e) / L))`` (the
    bulk's own form; long ``L`` is a line) on the bulk side, continuous at ``e``. For every
    ``e`` on a grid of a twentieth of a bin in ``[lo_mm, hi_mm]`` and every ``L`` of
    :data:`_BULK_DECAY_D` the model is linear in its three amplitudes and is fitted by weighted
    least squares (weights ``1 / err**2``, so a sparse, noisy bin counts for what it is worth);
    the breakpoint is the ``e`` of the smallest chi-square. At least 2 bins must lie on the
    layer side and 3 on the bulk side.

    Returns the breakpoint (mm; NaN when no ``e`` has enough bins) and the ratio of the layer's
    shear rate (the slope of its line) to the bulk's mean shear rate over ``ratio_mm`` from the
    breakpoint, both from the fit (inf: the bulk side has no positive shear rate; NaN: the
    layer side has none).
    """
    sel = (z >= window[0]) & (z <= window[1])
    zs, us = z[sel], u[sel]
    w = _weights(_layer_errors(us, None if err is None else err[sel]), zs.size)
    n_steps = max(int(math.ceil((hi_mm - lo_mm) / (spacing / 20))), 1)
    lengths = _BULK_DECAY_D * (window[1] - window[0]) / 2.5
    best: tuple[float, float, float, float] | None = None  # chi2, e, layer rate, bulk rate
    for e in np.linspace(lo_mm, hi_mm, n_steps + 1):
        layer = zs < e if layer_below else zs >= e
        if layer.sum() < 2 or (~layer).sum() < 3:
            continue
        x = zs - e
        # u = A + B g(x) on the bulk side, g = L (1 - exp(-x / L)) (slope 1 at the edge; a line
        # for long L), and A + a x on the layer side: continuous at e; one fit per L
        g = np.where(layer, 0.0, -lengths[:, None] * np.expm1(-x / lengths[:, None]))
        basis = np.stack([np.broadcast_to(np.ones_like(x), g.shape), g,
                          np.broadcast_to(np.where(layer, x, 0.0), g.shape)], axis=-1)
        normal = np.einsum("lni,n,lnj->lij", basis, w, basis)
        rhs = np.einsum("lni,n->li", basis, w * us)
        try:
            coef = np.linalg.solve(normal, rhs[..., None])[..., 0]
        except np.linalg.LinAlgError:
            continue
        chi2 = np.einsum("n,ln->l", w, (np.einsum("lni,li->ln", basis, coef) - us) ** 2)
        k = int(np.argmin(chi2))
        if best is None or chi2[k] < best[0]:
            # bulk: the mean shear rate over ratio_mm from the edge, -B g(s) / s
            s = ratio_mm if layer_below else -ratio_mm
            g_s = -lengths[k] * math.expm1(-s / lengths[k])
            best = (float(chi2[k]), float(e), -float(coef[k, 2]), -float(coef[k, 1]) * g_s / s)
    if best is None:
        return float("nan"), float("nan")
    _, e, g_layer, g_bulk = best
    if not g_layer > 0:
        return e, float("nan")
    return e, g_layer / g_bulk if g_bulk > 0 else float("inf")


def find_boundary_layers(z_mm: ArrayLike, u_mm_s: ArrayLike, z_edges_mm: ArrayLike,
                         d_large_mm: float, *, z_plate_top_mm: float | None = None,
                         jump_ratio: float = JUMP_RATIO, u_err_mm_s: ArrayLike | None = None,
                         plate_gap_mm: float = 0.0,
                         z_plate_max_mm: float | None = None) -> BoundaryLayers:
    """Locate the boundary layers at the plates from the jump in the shear rate.

    Near each plate the binned profile is fitted, weighted by the bins' standard errors, by two
    segments: a straight line in the layer and an exponential in the bulk, continuous at a
    breakpoint, the layer edge (:func:`_find_jump`). The breakpoint is searched in
    ``[d_L / 2, 3 d_L / 2]`` above the bottom plate (``z = 0``) and below the top plate, over
    the bins within ``5 d_L / 2`` of the plate, and is the one of least chi-square. It is
    accepted when the layer's shear rate ``-du/dz`` is at least ``jump_ratio`` times the bulk's
    mean shear rate over ``d_L / 2`` beyond the edge; otherwise the layer is exactly ``d_L``
    thick (``method = "fallback"``). The bins' errors count at least ``_ERR_FLOOR`` (1 %) of
    ``|u|``.

    Parameters
    ----------
    z_mm, u_mm_s : array_like
        Heights (mm) and most likely velocities (mm/s) of the valid depth bins.
    z_edges_mm : array_like
        Depth-bin edges, mm (their spacing sets the breakpoint grid, a twentieth of a bin).
    d_large_mm : float
        Large-particle diameter, mm.
    z_plate_top_mm : float, optional
        Top plate position, mm; default the highest bin edge above a valid bin (the top of the
        data) plus ``plate_gap_mm``, at most ``z_plate_max_mm``.
    jump_ratio : float
        Minimum layer/bulk shear-rate ratio for a jump.
    u_err_mm_s : array_like, optional
        Standard errors of ``u_mm_s`` (mm/s): the weights of the two-segment fits (default:
        equal weights).
    plate_gap_mm : float
        Distance from the top of the data to the top plate, mm: particle centres stay a radius
        below the plate, so the radius of the small particles (``measure_profile`` takes it from
        the ``d_small_px`` metadata). 0: the plate is the top of the data.
    z_plate_max_mm : float, optional
        Upper bound of the default top plate, mm (the top edge of the image).
    """
    d = check_positive("d_large_mm", d_large_mm)
    z = np.asarray(z_mm, dtype=float)
    u = np.asarray(u_mm_s, dtype=float)
    err = None if u_err_mm_s is None else np.asarray(u_err_mm_s, dtype=float)
    if err is not None and err.shape != z.shape:
        raise InputError(f"u_err_mm_s: expected {z.size} standard errors, one per bin, got "
                         f"{err.size}")
    edges = np.asarray(z_edges_mm, dtype=float)
    if z.size == 0:
        raise FitError("boundary layers: no depth bin has enough data")
    if z_plate_top_mm is None:
        above = edges[edges > z.max()]
        z_plate_top_mm = (float(above[0]) if above.size else float(edges[-1])) \
            + max(float(plate_gap_mm), 0.0)
        if z_plate_max_mm is not None and math.isfinite(z_plate_max_mm):
            z_plate_top_mm = min(z_plate_top_mm, max(float(z_plate_max_mm), float(z.max())))
    if z_plate_top_mm - 2 * d <= 0:
        raise FitError(f"boundary layers: the data span only {z_plate_top_mm:.3g} mm, less than "
                       f"two layers of d_L = {d:g} mm; nothing is left for the central region")
    spacing = float(np.min(np.diff(edges))) if edges.size > 1 else d / 4
    top = z_plate_top_mm
    zb, rb = _find_jump(z, u, err, 0.5 * d, 1.5 * d, (0.0, 2.5 * d), spacing, d / 2,
                        layer_below=True)
    zt, rt = _find_jump(z, u, err, top - 1.5 * d, top - 0.5 * d, (top - 2.5 * d, top), spacing,
                        d / 2, layer_below=False)
    mb = "jump" if math.isfinite(zb) and rb >= jump_ratio else "fallback"
    mt = "jump" if math.isfinite(zt) and rt >= jump_ratio else "fallback"
    if mb == "fallback":
        zb = d
    if mt == "fallback":
        zt = z_plate_top_mm - d
    if zt - zb <= 0:
        raise FitError(f"boundary layers: bottom layer ends at {zb:.3g} mm, above the top layer "
                       f"({zt:.3g} mm); no central region")
    return BoundaryLayers(float(zb), float(zt), float(z_plate_top_mm), mb, mt, float(rb),
                          float(rt), d)


# ----------------------------------------------------------------------------------------------
# Exponential fit


@dataclass(frozen=True)
class ExponentialFit:
    r"""Fit of ``u = u0_mm_s exp(-(z_mm - z_bottom_mm) / lam_mm) + c_mm_s`` to the central region.

    Dimensionless parameters follow the paper: ``z`` in ``[0, 1]`` over the central region and
    velocities scaled by ``u_scale_mm_s = u0_mm_s + c_mm_s``, so ``u0 + c = 1``. Standard errors
    are from the weighted covariance, multiplied by ``sqrt(chi2 / dof)`` when that exceeds 1.

    Attributes
    ----------
    success : bool
        False when the fit could not be made; then every parameter is NaN.
    message : str
        Why it failed, or ``"ok"``.
    u0, lam, c : float
        Dimensionless amplitude, decay length (units of the central height) and offset.
    u0_err, lam_err, c_err : float
        Their standard errors.
    cov : ndarray, shape (3, 3)
        Covariance of ``(u0, lam, c)``.
    u0_mm_s, lam_mm, c_mm_s : float
        Physical amplitude (mm/s), decay length (mm) and offset (mm/s).
    u0_mm_s_err, lam_mm_err, c_mm_s_err : float
        Their standard errors.
    cov_mm : ndarray, shape (3, 3)
        Covariance of ``(u0_mm_s, lam_mm, c_mm_s)``.
    chi2 : float
        Weighted sum of squared residuals.
    dof : int
        Bins fitted minus 3.
    scales : Scales or None
        The conversion to the model (None when the fit failed).
    """

    success: bool
    message: str
    u0: float = math.nan
    lam: float = math.nan
    c: float = math.nan
    u0_err: float = math.nan
    lam_err: float = math.nan
    c_err: float = math.nan
    cov: NDArray[np.float64] = field(default_factory=lambda: np.full((3, 3), np.nan))
    u0_mm_s: float = math.nan
    lam_mm: float = math.nan
    c_mm_s: float = math.nan
    u0_mm_s_err: float = math.nan
    lam_mm_err: float = math.nan
    c_mm_s_err: float = math.nan
    cov_mm: NDArray[np.float64] = field(default_factory=lambda: np.full((3, 3), np.nan))
    chi2: float = math.nan
    dof: int = 0
    scales: Scales | None = None

    def _require(self) -> Scales:
        if not self.success or self.scales is None:
            raise FitError(f"velocity-profile fit failed: {self.message}")
        return self.scales

    def to_model_profile(self) -> ExponentialProfile:
        """The fitted profile as :class:`shearseg.model.ExponentialProfile` (dimensionless)."""
        self._require()
        from .model import ExponentialProfile

        return ExponentialProfile(u0=self.u0, lam=self.lam, c=self.c)

    def u(self, z: ArrayLike) -> NDArray[np.float64]:
        """Fitted dimensionless velocity at dimensionless ``z``."""
        self._require()
        return self.u0 * np.exp(-np.asarray(z, dtype=float) / self.lam) + self.c

    def shear_rate(self, z: ArrayLike) -> NDArray[np.float64]:
        """Fitted dimensionless shear rate ``u0 / lam exp(-z / lam)`` at dimensionless ``z``."""
        self._require()
        return self.u0 / self.lam * np.exp(-np.asarray(z, dtype=float) / self.lam)

    def u_mm_s(self, z_mm: ArrayLike) -> NDArray[np.float64]:
        """Fitted velocity (mm/s) at height ``z_mm`` (mm above the plate)."""
        sc = self._require()
        return sc.u_to_mm_s(self.u(sc.z_to_model(z_mm)))

    def shear_rate_per_s(self, z_mm: ArrayLike) -> NDArray[np.float64]:
        """Fitted shear rate ``|du/dz|`` (1/s) at height ``z_mm`` (mm)."""
        sc = self._require()
        return sc.shear_rate_to_per_s(self.shear_rate(sc.z_to_model(z_mm)))

    def report(self) -> str:
        """Readable fit report."""
        if not self.success:
            return f"exponential fit FAILED: {self.message}"
        sc = self._require()
        red = self.chi2 / self.dof if self.dof > 0 else math.nan
        return "\n".join([
            "exponential fit u(z) = u0 exp(-z/lam) + c  (central region, u(0) = 1)",
            f"  u0  = {self.u0:.4f} ± {self.u0_err:.4f}",
            f"  lam = {self.lam:.4f} ± {self.lam_err:.4f}",
            f"  c   = {self.c:.4f} ± {self.c_err:.4f}",
            f"  physical: u0 = {self.u0_mm_s:.4g} ± {self.u0_mm_s_err:.2g} mm/s, lam = "
            f"{self.lam_mm:.4g} ± {self.lam_mm_err:.2g} mm, c = {self.c_mm_s:.4g} ± "
            f"{self.c_mm_s_err:.2g} mm/s",
            f"  scales: z = (z_mm - {sc.z_bottom_mm:.4g}) / {sc.height_mm:.4g} mm, "
            f"u = u_mm_s / {sc.u_scale_mm_s:.4g} mm/s",
            f"  chi2/dof = {self.chi2:.3g}/{self.dof} = {red:.3g}",
        ])

    def __repr__(self) -> str:
        if not self.success:
            return f"ExponentialFit(failed: {self.message})"
        return (f"ExponentialFit(u0={self.u0:.4f}±{self.u0_err:.2g}, lam={self.lam:.4f}±"
                f"{self.lam_err:.2g}, c={self.c:.4f}±{self.c_err:.2g}; u_scale="
                f"{self.scales.u_scale_mm_s if self.scales else math.nan:.4g} mm/s)")


def _failed(message: str, on_fit_error: str) -> ExponentialFit:
    if on_fit_error == "raise":
        raise FitError(f"velocity-profile fit failed: {message}")
    return ExponentialFit(success=False, message=message)


def fit_exponential(z_mm: ArrayLike, u_mm_s: ArrayLike, u_err_mm_s: ArrayLike, *,
                    z_bottom_mm: float, z_top_mm: float, min_bins: int = 5,
                    on_fit_error: Literal["raise", "report"] = "raise") -> ExponentialFit:
    """Weighted fit of ``u0_mm_s exp(-(z_mm - z_bottom_mm) / lam_mm) + c_mm_s``.

    Parameters
    ----------
    z_mm : array_like
        Heights of the central bins, mm above the plate.
    u_mm_s, u_err_mm_s : array_like
        Their most likely velocities and standard errors, mm/s.
    z_bottom_mm, z_top_mm : float
        Limits of the central region, mm (model ``z = 0`` and ``z = 1``).
    min_bins : int
        Fewest bins accepted (3 parameters + 2 degrees of freedom by default).
    on_fit_error : {"raise", "report"}
        Raise :class:`FitError`, or return an unsuccessful fit with NaN parameters.

    Examples
    --------
    >>> z = np.linspace(6.0, 34.0, 15)
    >>> u = 4.763 * np.exp(-(z - 6.0) / 5.74) + 0.737
    >>> f = fit_exponential(z, u, np.full(15, 0.01), z_bottom_mm=6.0, z_top_mm=34.0)
    >>> round(f.u0, 3), round(f.lam, 3), round(f.c, 3), round(f.scales.u_scale_mm_s, 3)
    (0.866, 0.205, 0.134, 5.5)
    """
    from scipy.optimize import curve_fit

    if on_fit_error not in ("raise", "report"):
        raise InputError(f"on_fit_error = {on_fit_error!r}: expected 'raise' or 'report'")
    z = np.asarray(z_mm, dtype=float)
    u = np.asarray(u_mm_s, dtype=float)
    s = np.asarray(u_err_mm_s, dtype=float)
    height = float(z_top_mm) - float(z_bottom_mm)
    if not height > 0:
        raise InputError(f"z_top_mm = {z_top_mm!r} must exceed z_bottom_mm = {z_bottom_mm!r}")
    ok = np.isfinite(z) & np.isfinite(u) & np.isfinite(s) & (s > 0)
    z, u, s = z[ok], u[ok], s[ok]
    if z.size < min_bins:
        return _failed(f"too few depth bins with data in the central region: {z.size} < "
                       f"{min_bins} (more samples, fewer --bins, or a lower min_count)",
                       on_fit_error)
    x = z - float(z_bottom_mm)
    if np.ptp(u) <= 2 * np.max(s):
        return _failed(f"all velocities equal within their uncertainty (spread {np.ptp(u):.3g} "
                       f"mm/s, errors up to {np.max(s):.3g} mm/s): no decay to fit", on_fit_error)
    w = 1 / s**2
    xm = np.sum(w * x) / np.sum(w)
    slope = np.sum(w * (x - xm) * u) / np.sum(w * (x - xm) ** 2)
    slope_err = 1 / math.sqrt(np.sum(w * (x - xm) ** 2))
    if not slope < -2 * slope_err:
        return _failed(f"the profile does not decay with height (weighted slope {slope:.3g} ± "
                       f"{slope_err:.2g} mm/s per mm; is the plate moving towards -x?)",
                       on_fit_error)

    def model(xx: NDArray[np.float64], a: float, lam: float, c: float) -> NDArray[np.float64]:
        return a * np.exp(-xx / lam) + c

    c0 = float(np.min(u))
    a0 = max(float(u[np.argmin(x)]) - c0, float(np.ptp(u)) * 0.5)
    drop = u - c0 < a0 / math.e
    lam0 = float(x[drop].min()) if drop.any() and x[drop].min() > 0 else height / 4
    try:
        with np.errstate(all="ignore"):
            popt, pcov = curve_fit(model, x, u, p0=[a0, lam0, c0], sigma=s, absolute_sigma=True,
                                   bounds=([-np.inf, 1e-6 * height, -np.inf],
                                           [np.inf, 1e3 * height, np.inf]), max_nfev=10_000)
    except (RuntimeError, ValueError) as exc:
        return _failed(f"least squares did not converge: {exc}", on_fit_error)
    a, lam, c = (float(v) for v in popt)
    if not np.all(np.isfinite(pcov)):
        return _failed("the covariance of the fit is not finite (parameters not determined)",
                       on_fit_error)
    if lam > 10 * height or a <= 0:
        return _failed(f"no exponential decay within the central region: best fit lam_mm = "
                       f"{lam:.3g} mm, u0_mm_s = {a:.3g} mm/s (the profile is effectively "
                       f"linear or increasing over {height:.3g} mm)", on_fit_error)
    if a + c <= 0:
        return _failed(f"fitted velocity at the bottom of the central region u0 + c = {a + c:.3g}"
                       " mm/s is not positive: no velocity scale", on_fit_error)
    resid = (u - model(x, a, lam, c)) / s
    chi2 = float(resid @ resid)
    dof = int(z.size - 3)
    factor = max(1.0, chi2 / dof) if dof > 0 else 1.0
    cov_mm = pcov * factor
    sc = Scales(z_bottom_mm=float(z_bottom_mm), height_mm=height, u_scale_mm_s=a + c)
    # dimensionless parameters through Scales; Jacobian of (a, lam, c) -> (u0, lam, c)
    u0_dl = float(sc.u_to_model(a))
    c_dl = float(sc.u_to_model(c))
    lam_dl = float(sc.z_to_model(sc.z_bottom_mm + lam))
    tot = a + c
    jac = np.array([
        [c / tot**2, 0.0, -a / tot**2],
        [0.0, float(sc.z_to_model(sc.z_bottom_mm + 1.0)), 0.0],
        [-c / tot**2, 0.0, a / tot**2],
    ])
    cov = jac @ cov_mm @ jac.T
    err = np.sqrt(np.clip(np.diag(cov), 0, None))
    err_mm = np.sqrt(np.clip(np.diag(cov_mm), 0, None))
    return ExponentialFit(
        success=True, message="ok", u0=u0_dl, lam=lam_dl, c=c_dl, u0_err=float(err[0]),
        lam_err=float(err[1]), c_err=float(err[2]), cov=cov, u0_mm_s=a, lam_mm=lam, c_mm_s=c,
        u0_mm_s_err=float(err_mm[0]), lam_mm_err=float(err_mm[1]), c_mm_s_err=float(err_mm[2]),
        cov_mm=cov_mm, chi2=chi2, dof=dof, scales=sc)


# ----------------------------------------------------------------------------------------------
# Shear rate and consistency tests


def finite_difference_shear(z_mm: ArrayLike, u_mm_s: ArrayLike,
                            u_err_mm_s: ArrayLike | None = None) -> pd.DataFrame:
    """Shear rate ``|du/dz|`` by finite differences between consecutive bins.

    Parameters
    ----------
    z_mm : array_like
        Heights of the bins, mm, increasing.
    u_mm_s : array_like
        Velocities, mm/s.
    u_err_mm_s : array_like, optional
        Their standard errors, mm/s.

    Returns
    -------
    DataFrame
        ``z_mm`` (midpoints, mm), ``dudz_per_s`` (signed du/dz, 1/s), ``shear_rate_per_s``
        (``|du/dz|``, 1/s), ``shear_rate_err_per_s`` (1/s).

    Examples
    --------
    >>> finite_difference_shear([0.0, 1.0, 3.0], [5.0, 3.0, 2.0])["shear_rate_per_s"].tolist()
    [2.0, 0.5]
    """
    z = np.asarray(z_mm, dtype=float)
    u = np.asarray(u_mm_s, dtype=float)
    e = np.zeros_like(u) if u_err_mm_s is None else np.asarray(u_err_mm_s, dtype=float)
    dz = np.diff(z)
    if np.any(dz <= 0):
        raise InputError("z_mm: expected strictly increasing heights for finite differences")
    dudz = np.diff(u) / dz
    return pd.DataFrame({
        "z_mm": 0.5 * (z[1:] + z[:-1]), "dudz_per_s": dudz, "shear_rate_per_s": np.abs(dudz),
        "shear_rate_err_per_s": np.sqrt(e[1:] ** 2 + e[:-1] ** 2) / dz,
    })


@dataclass(frozen=True)
class ConsistencyTest:
    """Chi-square test that several profiles agree (time intervals, or particle sizes).

    For each depth bin valid in at least two groups, the group velocities are compared with their
    inverse-variance weighted mean: ``chi2 = sum (u_k - u_mean)^2 / err_k^2`` with
    ``dof = sum (K_bin - 1)``.

    Attributes
    ----------
    what : str
        ``"time"`` or ``"size"``.
    groups : list of str
        Labels of the groups compared.
    chi2 : float
    dof : int
    p_value : float
        Probability of a chi-square at least this large if the profiles agree (NaN: no dof).
    alpha : float
        Significance level used for ``consistent``.
    consistent : bool
        ``p_value >= alpha`` (False also when nothing could be compared).
    max_abs_dev_mm_s : float
        Largest deviation of a group from the weighted mean, mm/s.
    """

    what: str
    groups: list[str]
    chi2: float
    dof: int
    p_value: float
    alpha: float
    consistent: bool
    max_abs_dev_mm_s: float

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {"groups": list(self.groups), "chi2": self.chi2, "dof": self.dof,
                "p_value": self.p_value, "consistent": self.consistent, "alpha": self.alpha,
                "max_abs_dev_mm_s": self.max_abs_dev_mm_s}

    def __repr__(self) -> str:
        verdict = "consistent" if self.consistent else "NOT consistent"
        return (f"ConsistencyTest({self.what}: {verdict}, chi2 = {self.chi2:.3g} / {self.dof} "
                f"dof, p = {self.p_value:.3g}, max |dev| = {self.max_abs_dev_mm_s:.3g} mm/s)")


def consistency_test(tables: Sequence[pd.DataFrame], labels: Sequence[str], *, what: str,
                     rows: NDArray[np.bool_] | None = None, alpha: float = 0.01) -> ConsistencyTest:
    """Chi-square agreement of per-bin tables (``u_mm_s``, ``u_err_mm_s``, ``valid``)."""
    from scipy.stats import chi2 as chi2_dist

    u = np.stack([t["u_mm_s"].to_numpy(float) for t in tables])
    e = np.stack([t["u_err_mm_s"].to_numpy(float) for t in tables])
    v = np.stack([t["valid"].to_numpy(bool) for t in tables])
    if rows is not None:
        v &= rows[None, :]
    v &= np.isfinite(u) & np.isfinite(e) & (e > 0)
    use = v.sum(axis=0) >= 2
    chi2, dof, dev = 0.0, 0, 0.0
    for i in np.flatnonzero(use):
        k = v[:, i]
        w = 1 / e[k, i] ** 2
        mean = np.sum(w * u[k, i]) / np.sum(w)
        chi2 += float(np.sum(w * (u[k, i] - mean) ** 2))
        dof += int(k.sum() - 1)
        dev = max(dev, float(np.max(np.abs(u[k, i] - mean))))
    p = float(chi2_dist.sf(chi2, dof)) if dof > 0 else math.nan
    return ConsistencyTest(what, list(labels), chi2, dof, p, alpha,
                           bool(dof > 0 and p >= alpha), dev)


# ----------------------------------------------------------------------------------------------
# The result


@dataclass(eq=False)
class ProfileResult:
    """Everything measured about the velocity profile.

    Attributes
    ----------
    bins : DataFrame
        One row per depth bin, both sizes and all intervals together: ``z_lo_mm, z_hi_mm, z_mm``
        (centre), ``z_mean_mm`` (mean height of the samples, used in the fit), ``n``,
        ``u_mm_s`` (most likely velocity), ``u_err_mm_s``, ``fwhm_mm_s``, ``mean_mm_s``,
        ``median_mm_s``, ``hist_width_mm_s`` (Freedman–Diaconis width), ``peak_method``,
        ``valid``, ``note`` (why not valid), ``gradient_per_s`` (slope used to undo the spread
        across the bin), ``region`` (``bottom``/``central``/``top``, by bin centre), ``in_fit``
        (valid and entirely inside the central region) and, when the fit succeeded, ``z``,
        ``u``, ``u_err``, ``fwhm`` (dimensionless).
    by_size : dict
        ``{"S": DataFrame, "L": DataFrame}``, same columns.
    by_interval : list of DataFrame
        One table per time interval (``histograms.grid.interval_edges_s``).
    layers : BoundaryLayers
    fit : ExponentialFit
    shear : DataFrame
        Finite-difference shear rate between consecutive valid bins (see
        :func:`finite_difference_shear`), with ``region``, ``in_fit`` (both bins fitted) and,
        after a successful fit, dimensionless ``z``, ``shear_rate``, ``shear_rate_err`` and the
        fitted ``fit_shear_rate_per_s``.
    time_test, size_test : ConsistencyTest
    histograms : VelocityHistograms
        The histograms (merge with others on the same grid and re-analyse).
    params : dict
        Inputs and sample counts, ``stderr_inflation`` (batch-means factor applied to every
        ``u_err_mm_s``), ``n_velocity_outliers`` (outside the lattices), ``n_outside_grid``.
    """

    bins: pd.DataFrame
    by_size: dict[str, pd.DataFrame]
    by_interval: list[pd.DataFrame]
    layers: BoundaryLayers
    fit: ExponentialFit
    shear: pd.DataFrame
    time_test: ConsistencyTest
    size_test: ConsistencyTest
    histograms: VelocityHistograms
    params: dict[str, Any]

    @property
    def scales(self) -> Scales:
        """The conversion between mm, mm/s and the model (raises FitError if the fit failed)."""
        return self.fit._require()

    @property
    def central(self) -> pd.DataFrame:
        """The bins fitted: valid and entirely inside the central region."""
        return self.bins[self.bins["in_fit"]]

    def to_measured_profile(self) -> MeasuredProfile:
        """The fitted central bins as :class:`shearseg.model.MeasuredProfile` (dimensionless)."""
        sc = self.scales
        from .model import MeasuredProfile

        c = self.central.sort_values("z_mean_mm")
        return MeasuredProfile(sc.z_to_model(c["z_mean_mm"]), sc.u_to_model(c["u_mm_s"]),
                               name=str(self.params.get("source", "tracks")))

    def summary(self) -> dict[str, Any]:
        """The object printed by ``shearseg profile --json`` (and written as ``profile.json``).

        Keys: ``fit_ok``, ``message``; ``u0, lam, c`` (dimensionless) and ``u0_err, lam_err,
        c_err``, ``cov``; ``u_scale_mm_s``, ``z_bottom_mm``, ``z_top_mm``, ``height_mm``;
        ``u0_mm_s, lam_mm, c_mm_s`` with ``*_err``; ``chi2, dof``; ``layers``;
        ``time_independence``, ``size_independence``; ``n_samples``, ``n_bins_valid``,
        ``n_bins_central``; and the inputs. NaN means not available (null in JSON).
        """
        f, lay = self.fit, self.layers
        sc = f.scales
        out: dict[str, Any] = {
            "fit_ok": f.success, "message": f.message,
            "u0": f.u0, "lam": f.lam, "c": f.c,
            "u0_err": f.u0_err, "lam_err": f.lam_err, "c_err": f.c_err,
            "cov": np.asarray(f.cov).tolist(),
            "u_scale_mm_s": sc.u_scale_mm_s if sc else math.nan,
            "z_bottom_mm": lay.z_bottom_mm, "z_top_mm": lay.z_top_mm,
            "height_mm": lay.height_mm,
            "u0_mm_s": f.u0_mm_s, "lam_mm": f.lam_mm, "c_mm_s": f.c_mm_s,
            "u0_mm_s_err": f.u0_mm_s_err, "lam_mm_err": f.lam_mm_err,
            "c_mm_s_err": f.c_mm_s_err,
            "formula": "u_mm_s = u0_mm_s * exp(-(z_mm - z_bottom_mm) / lam_mm) + c_mm_s",
            "chi2": f.chi2, "dof": f.dof,
            "layers": lay.to_dict(),
            "time_independence": self.time_test.to_dict(),
            "size_independence": self.size_test.to_dict(),
            "n_samples": self.histograms.n_samples,
            "n_bins_valid": int(self.bins["valid"].sum()),
            "n_bins_central": int(len(self.central)),
        }
        out.update({k: v for k, v in self.params.items() if k not in out})
        return out

    def report(self) -> str:
        """Readable summary of the profile, layers, fit and tests."""
        b = self.bins
        lay = self.layers
        lines = [
            f"velocity profile: {self.histograms.n_samples} samples in {len(b)} depth bins "
            f"({int(b['valid'].sum())} valid, {int((b['n'] == 0).sum())} empty)",
            f"boundary layers: bottom [0, {lay.z_bottom_mm:.4g} ± {lay.z_bottom_err_mm:.2g}] mm "
            f"({lay.method_bottom}, shear-rate ratio {lay.ratio_bottom:.3g}), top "
            f"[{lay.z_top_mm:.4g} ± {lay.z_top_err_mm:.2g}, {lay.z_plate_top_mm:.4g}] mm "
            f"({lay.method_top}, ratio {lay.ratio_top:.3g}); d_L = {lay.d_large_mm:g} mm",
            f"errors: bootstrap x {self.params.get('stderr_inflation', 1.0):.3g} (batch means); "
            f"{self.params.get('n_velocity_outliers', 0)} velocities outside the lattices",
            self.fit.report(),
            f"time independence: {self.time_test!r}",
            f"size independence: {self.size_test!r}",
        ]
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"ProfileResult({self.histograms.n_samples} samples, {len(self.bins)} bins, "
                f"{self.fit!r})")

    def plot_profile(self, ax: Any = None) -> Any:
        """Fig. 3 (see :func:`shearseg.plots.plot_velocity_profile`)."""
        from .plots import plot_velocity_profile

        return plot_velocity_profile(self, ax=ax)

    def plot_shear_rate(self, ax: Any = None) -> Any:
        """Fig. 4 (see :func:`shearseg.plots.plot_shear_rate`)."""
        from .plots import plot_shear_rate

        return plot_shear_rate(self, ax=ax)


def _batch_inflation(hist: VelocityHistograms, bins: pd.DataFrame, groups: list[slice],
                     kw: Mapping[str, Any]) -> float:
    """Factor (>= 1) by which the scatter of time batches says the bootstrap errors are small.

    In every fitted depth bin the most likely velocity of each time batch, with its own
    bootstrap error, is compared with the weighted mean of the batches of its interval;
    ``chi2 / dof`` pooled over the bins is 1 when the bootstrap errors are right (independent
    rows) and larger when rows are correlated. Returns ``sqrt(max(1, chi2 / dof))``.
    """
    g = hist.grid
    if g.batches < 2:
        return 1.0
    bkw = {**kw, "n_boot": max(20, int(kw.get("n_boot", N_BOOT)) // 3)}
    batch = [_bin_table(hist, hist.counts[k].sum(axis=0), hist.z_sum_mm[k].sum(axis=0),
                        hist.u_sum_mm_s[k].sum(axis=0), **bkw) for k in range(g.nt)]
    ub = np.stack([t["u_mm_s"].to_numpy(float) for t in batch])
    eb = np.stack([t["u_err_mm_s"].to_numpy(float) for t in batch])
    vb = np.stack([t["valid"].to_numpy(bool) for t in batch]) & np.isfinite(eb) & (eb > 0)
    chi2, dof = 0.0, 0
    for i in np.flatnonzero(bins["in_fit"].to_numpy()):
        for sl in groups:  # scatter within each interval (a change between intervals is real)
            k = vb[sl, i]
            if k.sum() >= 2:
                u, w = ub[sl, i][k], 1 / eb[sl, i][k] ** 2
                chi2 += float(np.sum(w * (u - np.sum(w * u) / np.sum(w)) ** 2))
                dof += int(k.sum() - 1)
    return math.sqrt(max(1.0, chi2 / dof)) if dof >= 10 else 1.0


def _mark_regions(tables: Sequence[pd.DataFrame], layers: BoundaryLayers) -> None:
    """Add ``region`` (by bin centre) and ``in_fit`` (valid, inside the central region)."""
    tol = 1e-9 * max(layers.z_plate_top_mm, 1.0)
    for t in tables:
        t["region"] = _regions(t["z_mm"].to_numpy(), layers)
        t["in_fit"] = (t["valid"] & (t["z_lo_mm"] >= layers.z_bottom_mm - tol)
                       & (t["z_hi_mm"] <= layers.z_top_mm + tol))


def _refine_layers(z: NDArray[np.float64], u: NDArray[np.float64], err: NDArray[np.float64],
                   layers: BoundaryLayers, fit: ExponentialFit, spacing: float) -> BoundaryLayers:
    """Move each jump boundary to where the layer's line meets the fitted exponential.

    The layer line is fitted, weighted by the bins' errors (at least ``_ERR_FLOOR`` of ``|u|``),
    to the bins of the layer (within ``d_L`` of the boundary) whose centres are at least half a
    bin inside it (the bin holding the kink mixes both regimes). Its crossing with the fit is
    searched within 1.5 bins of the old boundary; its standard error is that of the crossing of
    two uncertain curves, ``sqrt(var(line) + var(fit)) / |slope difference|``. Where that error
    exceeds a bin (a layer of few, sparse bins: the line is too poorly known to move the edge)
    the boundary of the two-segment fit (:func:`find_boundary_layers`) is kept, with that error.
    Fallback boundaries are not moved.
    """
    from scipy.optimize import brentq

    depth = layers.d_large_mm  # the whole layer (about d_L thick)
    e_all = np.hypot(err, _ERR_FLOOR * np.abs(u))  # as _layer_errors
    w_all = _weights(e_all, z.size)

    def kink(e: float, below: bool) -> tuple[float, float]:
        if below:
            sel = (z >= e - 0.5 * spacing - depth) & (z < e - 0.5 * spacing)
        else:
            sel = (z > e + 0.5 * spacing) & (z <= e + 0.5 * spacing + depth)
        if sel.sum() < 2 or np.ptp(z[sel]) == 0:
            return e, 0.0
        zs, us, ws, es = z[sel], u[sel], w_all[sel], e_all[sel]
        zm = float(np.sum(ws * zs) / ws.sum())
        zc = zs - zm
        a = float(np.sum(ws * zc * (us - np.sum(ws * us) / ws.sum())) / np.sum(ws * zc * zc))
        b = float(np.sum(ws * us) / ws.sum()) - a * zm

        def gap(x: float) -> float:
            return float(a * x + b - fit.u_mm_s(x))

        lo, hi = e - 1.5 * spacing, e + 1.5 * spacing
        if gap(lo) * gap(hi) > 0:
            return e, 0.0
        zk = float(brentq(gap, lo, hi, xtol=1e-6 * spacing))
        # variance of the weighted line at zk (a linear combination of the bins' velocities)
        coef = ws / ws.sum() + (zk - zm) * ws * zc / np.sum(ws * zc * zc)
        var_line = float(np.sum((coef * es) ** 2))
        # variance of the fitted exponential at zk, from the physical covariance
        x = zk - fit.scales.z_bottom_mm if fit.scales else 0.0
        ex = math.exp(-x / fit.lam_mm)
        grad = np.array([ex, fit.u0_mm_s * x / fit.lam_mm**2 * ex, 1.0])
        var_fit = float(grad @ fit.cov_mm @ grad)
        slope_fit = -fit.u0_mm_s / fit.lam_mm * ex
        sigma = math.sqrt(var_line + var_fit) / max(abs(a - slope_fit), 1e-300)
        return (zk, sigma) if sigma <= spacing else (e, sigma)

    zb, sb = (kink(layers.z_bottom_mm, True) if layers.method_bottom == "jump"
              else (layers.z_bottom_mm, 0.0))
    zt, st = (kink(layers.z_top_mm, False) if layers.method_top == "jump"
              else (layers.z_top_mm, 0.0))
    if not zt > zb:
        return layers
    return dataclasses.replace(layers, z_bottom_mm=zb, z_top_mm=zt, z_bottom_err_mm=sb,
                               z_top_err_mm=st)


def _with_boundary_errors(fit: ExponentialFit, layers: BoundaryLayers) -> ExponentialFit:
    """Add the uncertainty of the boundary positions to the parameters' covariance.

    Moving the bottom boundary up by ``d`` (mm) keeps the physical curve but changes its
    parameters: ``u0_mm_s -> u0_mm_s exp(-d / lam_mm)`` and the central height by ``-d``; moving
    the top boundary changes only the height. The derivatives of ``(u0, lam, c)`` and
    ``(u0_mm_s, lam_mm, c_mm_s)`` with respect to both boundaries, times their variances, are
    added to the covariances.
    """
    if not fit.success or fit.scales is None:
        return fit
    sb, st = layers.z_bottom_err_mm, layers.z_top_err_mm
    if sb == 0 and st == 0:
        return fit
    a, lam_mm, c, h = fit.u0_mm_s, fit.lam_mm, fit.c_mm_s, fit.scales.height_mm
    tot = a + c
    da_db = -a / lam_mm  # d u0_mm_s / d z_bottom
    # dimensionless: u0 = a / (a + c), lam = lam_mm / h, c = c / (a + c); h = z_top - z_bottom
    d_b = np.array([c / tot**2 * da_db, lam_mm / h**2, -c / tot**2 * da_db])
    d_t = np.array([0.0, -lam_mm / h**2, 0.0])
    cov = fit.cov + sb**2 * np.outer(d_b, d_b) + st**2 * np.outer(d_t, d_t)
    d_mm = np.array([da_db, 0.0, 0.0])
    cov_mm = fit.cov_mm + sb**2 * np.outer(d_mm, d_mm)
    err = np.sqrt(np.clip(np.diag(cov), 0, None))
    err_mm = np.sqrt(np.clip(np.diag(cov_mm), 0, None))
    return dataclasses.replace(
        fit, cov=cov, u0_err=float(err[0]), lam_err=float(err[1]), c_err=float(err[2]),
        cov_mm=cov_mm, u0_mm_s_err=float(err_mm[0]), lam_mm_err=float(err_mm[1]),
        c_mm_s_err=float(err_mm[2]))


def _regions(z_centre: NDArray[np.float64], layers: BoundaryLayers) -> NDArray[np.str_]:
    tol = 1e-9 * max(layers.z_plate_top_mm, 1.0)
    return np.where(z_centre < layers.z_bottom_mm - tol, "bottom",
                    np.where(z_centre > layers.z_top_mm + tol, "top", "central"))


def analyze_histograms(
    hist: VelocityHistograms,
    *,
    d_large_mm: float,
    min_count: int = MIN_COUNT,
    z_plate_top_mm: float | None = None,
    jump_ratio: float = JUMP_RATIO,
    plate_gap_mm: float = 0.0,
    z_plate_max_mm: float | None = None,
    n_boot: int = N_BOOT,
    seed: int = 0,
    level: float = PEAK_LEVEL,
    on_fit_error: Literal["raise", "report"] = "raise",
    demix: bool = True,
    check_stderr: bool = True,
    refine: int = 3,
    params: Mapping[str, Any] | None = None,
) -> ProfileResult:
    """Profile, boundary layers, fit, shear rate and tests from (merged) histograms.

    Parameters
    ----------
    hist : VelocityHistograms
    d_large_mm : float
        Large-particle diameter, mm (nominal boundary-layer thickness).
    min_count : int
        Fewest samples for a depth bin to count.
    z_plate_top_mm : float, optional
        Top plate position, mm (default: top of the highest valid bin).
    jump_ratio : float
        Shear-rate ratio that counts as a boundary-layer jump.
    plate_gap_mm, z_plate_max_mm : float
        Default top plate: the top of the highest valid bin plus ``plate_gap_mm``, at most
        ``z_plate_max_mm`` (mm; see :func:`find_boundary_layers`).
    n_boot, seed, level
        Peak estimator settings (see :mod:`shearseg._profile_peak`).
    on_fit_error : {"raise", "report"}
    demix : bool
        Undo the spread of the mean velocity across each depth bin before taking its peak: a
        first pass gives the profile and its minmod slope ``du/dz`` per bin
        (:func:`minmod_gradient`); the sub-bin histograms are then moved by
        ``-du/dz (z_sub - z_mean)`` and summed. Without it the mode of a bin where the velocity
        changes by about its fluctuation width is pulled towards the slow side (for the paper's
        profile with 30 bins: ``lam`` about 1.5 % too large).
    refine : int
        Rounds of boundary refinement: each boundary found from a jump is moved to where the
        line through the layer's bins meets the fitted exponential, and the fit is repeated
        (until the boundaries move by less than 0.1 % of a bin). 0: keep the jump detection's
        boundaries (:func:`find_boundary_layers`).
    check_stderr : bool
        Check the bootstrap standard errors against batch means: the bootstrap treats every row
        as independent, but consecutive rows of one trajectory are correlated (the velocity is
        a windowed fit), so it can underestimate the error. The most likely velocity and its
        bootstrap error are also taken in each time batch; the chi-square of the batches about
        the mean of their interval, pooled over the fitted bins, is ``dof`` for right errors,
        and all standard errors are multiplied by ``sqrt(max(1, chi2 / dof))``
        (``params["stderr_inflation"]``). Needs ``grid.batches >= 2``.
    params : dict, optional
        Inputs recorded in the result.
    """
    d = check_positive("d_large_mm", d_large_mm)
    if int(min_count) < 1:
        raise InputError(f"min_count = {min_count!r}: expected at least 1 sample per bin")
    if on_fit_error not in ("raise", "report"):
        raise InputError(f"on_fit_error = {on_fit_error!r}: expected 'raise' or 'report'")
    g = hist.grid
    kw: dict[str, Any] = dict(min_count=int(min_count), n_boot=n_boot, seed=seed, level=level)
    counts_all = hist.counts.sum(axis=(0, 1))
    z_all, u_all = hist.z_sum_mm.sum(axis=(0, 1)), hist.u_sum_mm_s.sum(axis=(0, 1))
    if demix:
        first = _bin_table(hist, counts_all, z_all, u_all, **{**kw, "n_boot": 0})
        ok = first["valid"].to_numpy()
        grad = np.full(g.nz, np.nan)
        if ok.sum() >= 2:
            grad[ok] = minmod_gradient(first["z_mean_mm"][ok], first["u_mm_s"][ok])
        kw["gradient"] = grad
    bins = _bin_table(hist, counts_all, z_all, u_all, **kw)
    by_size = {s: _bin_table(hist, hist.counts.sum(axis=0)[j], hist.z_sum_mm.sum(axis=0)[j],
                             hist.u_sum_mm_s.sum(axis=0)[j], **kw) for j, s in enumerate(SIZES)}
    groups = [slice(k * g.batches, (k + 1) * g.batches) for k in range(g.n_intervals)]
    by_interval = [_bin_table(hist, hist.counts[sl].sum(axis=(0, 1)),
                              hist.z_sum_mm[sl].sum(axis=(0, 1)),
                              hist.u_sum_mm_s[sl].sum(axis=(0, 1)), **kw) for sl in groups]
    valid = bins[bins["valid"]]
    if valid.empty:
        raise FitError(f"velocity profile: no depth bin has at least min_count = {min_count} "
                       f"samples ({hist.n_samples} samples in {g.nz} bins); use fewer bins or "
                       "more data")
    layers = find_boundary_layers(valid["z_mean_mm"], valid["u_mm_s"], g.z_edges_mm, d,
                                  z_plate_top_mm=z_plate_top_mm, jump_ratio=jump_ratio,
                                  u_err_mm_s=valid["u_err_mm_s"], plate_gap_mm=plate_gap_mm,
                                  z_plate_max_mm=z_plate_max_mm)
    tables = (bins, *by_size.values(), *by_interval)
    _mark_regions(tables, layers)
    inflation = _batch_inflation(hist, bins, groups, kw) if check_stderr else 1.0
    for t in tables:
        t["u_err_mm_s"] = t["u_err_mm_s"] * inflation

    def fit_central(lay: BoundaryLayers) -> ExponentialFit:
        c = bins[bins["in_fit"]]
        return fit_exponential(c["z_mean_mm"], c["u_mm_s"], c["u_err_mm_s"],
                               z_bottom_mm=lay.z_bottom_mm, z_top_mm=lay.z_top_mm,
                               on_fit_error="report")

    fit = fit_central(layers)
    spacing = float(np.min(np.diff(g.z_edges_mm)))
    for _ in range(refine):  # move jump boundaries to where the layer lines meet the fit
        if not fit.success:
            break
        v = bins[bins["valid"]]
        new = _refine_layers(v["z_mean_mm"].to_numpy(), v["u_mm_s"].to_numpy(),
                             v["u_err_mm_s"].to_numpy(), layers, fit, spacing)
        moved = max(abs(new.z_bottom_mm - layers.z_bottom_mm),
                    abs(new.z_top_mm - layers.z_top_mm))
        layers = new
        _mark_regions(tables, layers)
        fit = fit_central(layers)
        if moved < 1e-3 * spacing:
            break
    if not fit.success and on_fit_error == "raise":
        raise FitError(f"velocity-profile fit failed: {fit.message}")
    fit = _with_boundary_errors(fit, layers)
    shear = finite_difference_shear(valid["z_mean_mm"], valid["u_mm_s"], valid["u_err_mm_s"])
    shear["region"] = _regions(shear["z_mm"].to_numpy(), layers)
    fitted = bins.loc[bins["valid"], "in_fit"].to_numpy()
    shear["in_fit"] = fitted[:-1] & fitted[1:]  # both bins of the difference were fitted
    if fit.success and fit.scales is not None:
        sc = fit.scales
        for t in (bins, *by_size.values(), *by_interval):
            t["z"] = sc.z_to_model(t["z_mean_mm"])
            t["u"] = sc.u_to_model(t["u_mm_s"])
            t["u_err"] = sc.u_to_model(t["u_err_mm_s"])
            t["fwhm"] = sc.u_to_model(t["fwhm_mm_s"])
        shear["z"] = sc.z_to_model(shear["z_mm"])
        shear["shear_rate"] = sc.shear_rate_to_model(shear["shear_rate_per_s"])
        shear["shear_rate_err"] = sc.shear_rate_to_model(shear["shear_rate_err_per_s"])
        shear["fit_shear_rate_per_s"] = fit.shear_rate_per_s(shear["z_mm"])
    in_central = bins["in_fit"].to_numpy()
    ie = g.interval_edges_s
    t_labels = [f"[{a:.4g}, {b:.4g}) s" for a, b in zip(ie[:-1], ie[1:], strict=True)]
    time_test = consistency_test(by_interval, t_labels, what="time", rows=in_central)
    size_test = consistency_test([by_size[s] for s in SIZES], list(SIZES), what="size",
                                 rows=in_central)
    p = dict(params or {})
    p.update({"d_large_mm": d, "min_count": int(min_count), "bins": g.nz,
              "interval_edges_s": ie.tolist(), "batches": g.batches, "demix": bool(demix),
              "stderr_inflation": inflation,
              "n_outside_grid": hist.n_outside, "n_velocity_outliers":
              int(hist.n_under.sum() + hist.n_over.sum())})
    return ProfileResult(bins, by_size, by_interval, layers, fit, shear, time_test, size_test,
                         hist, p)


def measure_profile(
    tracks: pd.DataFrame,
    *,
    fps: float | None = None,
    px_per_mm: float | None = None,
    d_large_mm: float | None = None,
    bottom_row_px: float | None = None,
    bins: int = 30,
    exclude_before_s: float = 0.0,
    intervals: int | Sequence[float] = 3,
    batches: int = 4,
    min_count: int = MIN_COUNT,
    z_plate_top_mm: float | None = None,
    plate_gap_mm: float | None = None,
    n_boot: int = N_BOOT,
    seed: int = 0,
    jump_ratio: float = JUMP_RATIO,
    demix: bool = True,
    on_fit_error: Literal["raise", "report"] = "raise",
    where: str = "tracks",
) -> ProfileResult:
    """Measure the velocity profile of a tracks table (the whole analysis in one call).

    Parameters
    ----------
    tracks : DataFrame
        Tracks table (schema in ``docs/architecture.md``).
    fps : float, optional
        Frame rate, 1/s (default: tracks metadata).
    px_per_mm : float, optional
        Image scale, px/mm (default: tracks metadata).
    d_large_mm : float, optional
        Large-particle diameter, mm (default: ``d_large_px / px_per_mm`` from the metadata).
    bottom_row_px : float, optional
        Image row of the bottom plate, px (default: the bottom edge of the image).
    bins : int
        Number of equal depth bins on ``[0, highest sample]``.
    exclude_before_s : float
        Samples with ``t_s`` earlier than this are dropped (initial transient), s.
    intervals : int or sequence of float
        Number of equal time intervals for the time-independence test, or their edges (s).
    batches : int
        Time batches per interval, for the batch-means check of the standard errors.
    min_count : int
        Fewest samples for a depth bin to count.
    z_plate_top_mm : float, optional
        Top plate position, mm. Default: the top of the highest valid bin plus
        ``plate_gap_mm``, but not above the top edge of the image (``frame_shape`` metadata).
    plate_gap_mm : float, optional
        How far the top plate lies above the highest particle centres, mm (default: the small
        particles' radius, ``d_small_px / 2 / px_per_mm`` from the metadata, else 0).
    n_boot, seed : int
        Bootstrap resamples and seed of the per-bin standard errors.
    jump_ratio : float
        Layer/bulk shear-rate ratio that counts as a boundary-layer jump.
    demix : bool
        Undo the spread of the mean velocity across each bin (see :func:`analyze_histograms`).
    on_fit_error : {"raise", "report"}
        Raise :class:`FitError` when the exponential fit fails, or return the result with
        ``fit.success`` False.
    where : str
        Name of the table in messages.

    Returns
    -------
    ProfileResult
    """
    if exclude_before_s is None or not math.isfinite(float(exclude_before_s)) \
            or float(exclude_before_s) < 0:
        raise InputError(f"exclude_before_s = {exclude_before_s!r}: expected a time >= 0 (s)")
    if int(bins) < 3:
        raise InputError(f"bins = {bins!r}: expected at least 3 depth bins")
    meta = _meta(tracks) if isinstance(tracks, pd.DataFrame) else {}
    samples = velocity_samples(tracks, fps=fps, px_per_mm=px_per_mm,
                               bottom_row_px=bottom_row_px, where=where)
    ppm = px_per_mm if px_per_mm is not None else float(meta["px_per_mm"])
    if d_large_mm is None:
        if meta.get("d_large_px") is None:
            raise InputError("d_large_mm: not given and the tracks table has no 'd_large_px' "
                             "metadata; pass d_large_mm / --d-large-mm / --config")
        d_large_mm = float(meta["d_large_px"]) / ppm
    check_positive("d_large_mm", d_large_mm)
    n_rows = len(tracks)
    samples = samples[samples["t_s"] >= float(exclude_before_s)]
    if len(samples) == 0:
        raise InputError(f"{where}: no sample with a finite velocity at t_s >= exclude_before_s "
                         f"= {exclude_before_s:g} s ({n_rows} rows)")
    below = int((samples["z_mm"] < 0).sum())
    if below == len(samples):
        raise InputError(f"{where}: every sample lies below the bottom plate (highest z_mm = "
                         f"{samples['z_mm'].max():.4g}); check bottom_row_px / --bottom-row")
    if plate_gap_mm is None:
        plate_gap_mm = (float(meta["d_small_px"]) / ppm / 2
                        if meta.get("d_small_px") is not None else 0.0)
    if not (math.isfinite(float(plate_gap_mm)) and float(plate_gap_mm) >= 0):
        raise InputError(f"plate_gap_mm = {plate_gap_mm!r}: expected a distance >= 0 (mm)")
    row = bottom_row_px if bottom_row_px is not None else float(meta["frame_shape"][0]) - 0.5
    z_image_top_mm = (float(row) + 0.5) / ppm  # the upper edge of the image's top row
    grid = ProfileGrid.from_samples(samples, bins=int(bins), intervals=intervals,
                                    batches=batches, min_count=int(min_count))
    hist = VelocityHistograms.empty(grid).add(samples)
    params = {
        "fps": fps if fps is not None else meta.get("fps"), "px_per_mm": ppm,
        "bottom_row_px": bottom_row_px if bottom_row_px is not None
        else float(meta["frame_shape"][0]) - 0.5,
        "exclude_before_s": float(exclude_before_s), "n_rows": n_rows,
        "n_below_plate": below, "source": meta.get("source", where),
    }
    return analyze_histograms(hist, d_large_mm=float(d_large_mm), min_count=min_count,
                              z_plate_top_mm=z_plate_top_mm, jump_ratio=jump_ratio,
                              plate_gap_mm=float(plate_gap_mm), z_plate_max_mm=z_image_top_mm,
                              n_boot=n_boot, seed=seed, demix=demix,
                              on_fit_error=on_fit_error, params=params)


# ----------------------------------------------------------------------------------------------
# Synthetic tracks with a known profile (tests, docs, examples)


def synthetic_tracks(
    *,
    n_samples: int = 100_000,
    u0: float = 0.866,
    lam: float = 0.205,
    c: float = 0.134,
    u_scale_mm_s: float = 5.5,
    d_large_mm: float = 6.0,
    height_mm: float = 40.0,
    plate_speed_mm_s: float = 20.0,
    fps: float = 450.0,
    px_per_mm: float = 10.0,
    duration_s: float = 460.0,
    transient_s: float = 37.0,
    outlier_fraction: float = 0.01,
    seed: int = 0,
) -> pd.DataFrame:
    """A tracks table of particles moving with a known ``u(z)`` plus fluctuations.

    The central region ``[d_L, height - d_L]`` (mm) moves with the paper's profile
    ``u_scale (u0 exp(-z/lam) + c)``; in the bottom layer the velocity rises linearly to
    ``plate_speed_mm_s`` at the plate, in the top layer it falls linearly to 0 at the top plate.
    Velocity fluctuations are Gaussian with a standard deviation (granular temperature) highest in
    the shear band: ``0.04 + 0.16 exp(-z/lam)`` times ``u_scale``, and larger in the bottom
    layer. Before ``transient_s`` the flow is twice as fast (a transient to be excluded). A
    fraction ``outlier_fraction`` of rows has a wild velocity (tracking errors). Heights are
    uniform in ``[d_S / 2, height - d_S / 2]`` with ``d_S = d_L / 2``. Rows are independent
    samples (``particle`` is the row number); ``frame_shape`` leaves a 2 mm margin above.

    Returns
    -------
    DataFrame
        Tracks schema with ``t_s``, and ``attrs["shearseg"]`` metadata.
    """
    rng = np.random.default_rng(seed)
    n = int(n_samples)
    d_s = d_large_mm / 2
    z = rng.uniform(d_s / 2, height_mm - d_s / 2, n)
    h = height_mm - 2 * d_large_mm
    zeta = (z - d_large_mm) / h
    u_top = u_scale_mm_s * (u0 * math.exp(-1 / lam) + c)
    u = np.where(
        zeta < 0, u_scale_mm_s * (u0 + c) + (plate_speed_mm_s - u_scale_mm_s * (u0 + c))
        * (-zeta * h / d_large_mm),
        np.where(zeta > 1, u_top * (1 - (zeta - 1) * h / d_large_mm),
                 u_scale_mm_s * (u0 * np.exp(-np.clip(zeta, 0, 1) / lam) + c)))
    sigma = u_scale_mm_s * (0.04 + 0.16 * np.exp(-np.clip(zeta, 0, None) / lam))
    sigma = np.where(zeta < 0, sigma * (1 - 2 * zeta), sigma)
    frame = rng.integers(0, int(duration_s * fps), n)
    t = frame / fps
    u = np.where(t < transient_s, 2 * u, u) + sigma * rng.standard_normal(n)
    wild = rng.random(n) < outlier_fraction
    u[wild] = rng.uniform(-5 * u_scale_mm_s, 10 * u_scale_mm_s, int(wild.sum()))
    rows = int(math.ceil((height_mm + 2) * px_per_mm))
    bottom_row = rows - 0.5
    order = np.argsort(frame, kind="stable")
    df = pd.DataFrame({
        "frame": frame[order].astype(np.int64),
        "x_px": rng.uniform(0, 1000, n)[order],
        "y_px": (bottom_row - z * px_per_mm)[order],
        "size": np.where(rng.random(n) < 0.5, "S", "L")[order],
        "score": np.ones(n),
        "particle": np.arange(n, dtype=np.int64),
        "vx_px_fr": (u * px_per_mm / fps)[order],
        "vy_px_fr": np.zeros(n),
        "t_s": t[order],
    })
    df.attrs["shearseg"] = {
        "frame_shape": [rows, 1000], "fps": fps, "px_per_mm": px_per_mm,
        "d_small_px": d_s * px_per_mm, "d_large_px": d_large_mm * px_per_mm,
        "source": f"synthetic_tracks(seed={seed})",
    }
    return df
