r"""Coarse-grained fields of a DEM run: ``phi(z, t)``, ``nu(z, t)``, ``u(z)`` and ``H(t)``.

For every snapshot of a dump (streamed, :func:`shearseg.dem.reader.iter_snapshots`):

- heights ``z_mm`` are measured along the vertical axis from the top of the bottom plate (the
  mean of ``z + r`` over the bottom-plate spheres), or from the box's lower bound when the run has
  no bottom-plate spheres (``z_origin_mm`` overrides both);
- every bed sphere's volume is split exactly among the depth bins ``[k dz, (k + 1) dz)`` it
  crosses (:mod:`shearseg.dem.binning`); then per bin

  .. math:: \phi = V_S / (V_S + V_L), \qquad \nu = (V_S + V_L) / (A\, dz),

  with ``A`` the box's horizontal cross-section; ``phi`` is NaN in a bin without solid;
- ``H_mm`` is the mean height of the lower faces (``z - r``) of the top-plate spheres, or,
  without a top plate, the height where ``nu`` falls below half its bulk (median) value;
- the velocity along the shear axis of every bed sphere (sign chosen so that the bottom plate
  moves towards +) is sampled by the bin of its centre, per species, for ``t >= exclude_before_s``:
  running mean and standard error, and the most likely velocity of a uniform random subsample
  of at most ``max_samples`` per bin and species (the histogram-peak estimate of
  :func:`shearseg.profile.peak_velocity`), so memory stays bounded.

The profile table feeds :func:`shearseg.profile.fit_exponential` (:func:`fit_dem_profile`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..errors import InputError, check_positive
from .binning import binned_volume
from .reader import DumpReport, Snapshot, iter_snapshots
from .tracks import TracksWriter
from .units import length_to_mm

__all__ = ["DemResult", "coarse_grain", "fit_dem_profile", "profile_from_dem_table",
           "plot_field", "SPECIES"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
#: Species labels of the profile table (as in the tracks tables: small, large, both).
SPECIES = ("S", "L", "all")
_AXES = {"x": 0, "y": 1, "z": 2}


def _types(name: str, values: Iterable[int] | None) -> frozenset[int]:
    out = set()
    for v in values or ():
        if isinstance(v, bool) or not isinstance(v, int | np.integer):
            raise InputError(f"{name}: {v!r} is not an integer atom type")
        out.add(int(v))
    return frozenset(out)


@dataclass(frozen=True)
class _Settings:
    timestep_s: float | None
    small: frozenset[int]
    large: frozenset[int]
    bottom: frozenset[int]
    top: frozenset[int]
    ignore: frozenset[int]
    d_split_mm: float | None
    shear: int
    vertical: int
    bin_mm: float
    to_mm: float
    exclude_before_s: float
    z_origin_mm: float | None
    max_samples: int


class _Reservoir:
    """A uniform random subsample of at most ``cap`` values (smallest random keys win)."""

    def __init__(self, cap: int, rng: np.random.Generator) -> None:
        self.cap, self.rng = cap, rng
        self.keys = np.zeros(0)
        self.values = np.zeros(0)

    def add(self, values: FloatArray) -> None:
        keys = np.concatenate([self.keys, self.rng.random(values.size)])
        vals = np.concatenate([self.values, values])
        if keys.size > self.cap:
            keep = np.argpartition(keys, self.cap - 1)[: self.cap]
            keys, vals = keys[keep], vals[keep]
        self.keys, self.values = keys, vals


class _Accumulator:
    """Per-bin, per-species running sums of the velocity and its reservoir subsample."""

    def __init__(self, cap: int, seed: int = 0) -> None:
        self.cap = cap
        self.rng = np.random.default_rng(seed)
        self.sums: dict[tuple[int, str], list[float]] = {}
        self.res: dict[tuple[int, str], _Reservoir] = {}

    def add(self, k: NDArray[np.int64], u: FloatArray, label: str) -> None:
        order = np.argsort(k, kind="stable")
        k, u = k[order], u[order]
        uniq, start = np.unique(k, return_index=True)
        for kk, part in zip(uniq, np.split(u, start[1:]), strict=True):
            key = (int(kk), label)
            s = self.sums.setdefault(key, [0, 0.0, 0.0])
            s[0] += part.size
            s[1] += float(part.sum())
            s[2] += float((part**2).sum())
            self.res.setdefault(key, _Reservoir(self.cap, self.rng)).add(part)

    def table(self, bin_mm: float, min_count: int) -> pd.DataFrame:
        from ..profile import peak_velocity

        rows = []
        for (k, label), (n, s1, s2) in sorted(self.sums.items()):
            mean = s1 / n
            var = max(s2 / n - mean**2, 0.0) * n / max(n - 1, 1)
            row: dict[str, Any] = {"z_mm": (k + 0.5) * bin_mm, "size": label, "n": int(n),
                                   "u_mean_mm_s": mean,
                                   "u_mean_err_mm_s": math.sqrt(var / n) if n > 1 else math.nan,
                                   "u_mode_mm_s": math.nan, "u_mode_err_mm_s": math.nan,
                                   "fwhm_mm_s": math.nan}
            if n >= min_count:
                est = peak_velocity(self.res[(k, label)].values)
                row.update(u_mode_mm_s=est.mode, u_mode_err_mm_s=est.stderr,
                           fwhm_mm_s=est.fwhm)
            rows.append(row)
        cols = ["z_mm", "size", "n", "u_mean_mm_s", "u_mean_err_mm_s", "u_mode_mm_s",
                "u_mode_err_mm_s", "fwhm_mm_s"]
        return pd.DataFrame(rows, columns=cols)


@dataclass(frozen=True, eq=False)
class DemResult:
    """The coarse-grained fields of a DEM run (all lengths mm, times s).

    Attributes
    ----------
    phi : DataFrame
        ``t_s, z_mm, phi, nu, solid_mm3``: small-particle fraction of the solid volume, packing
        fraction and solid volume of each bin at each snapshot (``z_mm`` = bin centre).
    profile : DataFrame
        ``z_mm, size, n, u_mean_mm_s, u_mean_err_mm_s, u_mode_mm_s, u_mode_err_mm_s,
        fwhm_mm_s`` per depth bin and species (``S``, ``L``, ``all``).
    heights : DataFrame
        ``t_s, H_mm``.
    height_method : str
        ``"top plate"`` or ``"bed surface"``.
    bin_mm, area_mm2 : float
        Bin thickness (mm) and horizontal cross-section (mm^2).
    d_small_mm, d_large_mm : float
        Mean diameters of the small and large spheres, mm.
    n_small, n_large : int
        Number of small and large spheres (first snapshot).
    volume_rel_error : float
        Largest relative difference, over the snapshots, between the binned solid volume and
        the sum of ``4/3 pi r^3`` over the bed spheres.
    n_snapshots : int
        Snapshots used.
    skipped : list of str
        Snapshots skipped, and why.
    dropped_atoms : int
        Atoms of ``ignore_types`` left out (summed over the snapshots).
    files : list of str
        The dump files read.
    """

    phi: pd.DataFrame
    profile: pd.DataFrame
    heights: pd.DataFrame
    height_method: str
    bin_mm: float
    area_mm2: float
    d_small_mm: float
    d_large_mm: float
    n_small: int
    n_large: int
    volume_rel_error: float
    n_snapshots: int
    skipped: list[str] = field(default_factory=list)
    dropped_atoms: int = 0
    files: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the tables themselves are written by :meth:`save`)."""
        from .._io import to_jsonable

        t = self.heights["t_s"].to_numpy()
        return to_jsonable({
            "files": self.files, "n_snapshots": self.n_snapshots,
            "t_first_s": float(t[0]), "t_last_s": float(t[-1]),
            "bin_mm": self.bin_mm, "area_mm2": self.area_mm2,
            "d_small_mm": self.d_small_mm, "d_large_mm": self.d_large_mm,
            "n_small": self.n_small, "n_large": self.n_large,
            "volume_rel_error": self.volume_rel_error, "height_method": self.height_method,
            "H_first_mm": float(self.heights["H_mm"].iloc[0]),
            "H_last_mm": float(self.heights["H_mm"].iloc[-1]),
            "skipped": self.skipped, "dropped_atoms": self.dropped_atoms,
        })

    def report(self) -> str:
        """Human-readable summary."""
        d = self.to_dict()
        lines = [
            f"DEM run: {d['n_snapshots']} snapshots, t = {d['t_first_s']:.4g} .. "
            f"{d['t_last_s']:.4g} s, from {len(self.files)} file(s)",
            f"  spheres: {self.n_small} small (d = {self.d_small_mm:.4g} mm), {self.n_large} "
            f"large (d = {self.d_large_mm:.4g} mm); cross-section {self.area_mm2:.4g} mm^2",
            f"  bins: {self.bin_mm:g} mm; solid volume conserved to "
            f"{self.volume_rel_error:.2e} (relative)",
            f"  H ({self.height_method}): {d['H_first_mm']:.3f} -> {d['H_last_mm']:.3f} mm",
        ]
        if self.dropped_atoms:
            lines.append(f"  ignored-type atoms left out: {self.dropped_atoms}")
        for s in self.skipped:
            lines.append(f"  skipped: {s}")
        return "\n".join(lines)

    def save(self, out_dir: str | os.PathLike[str]) -> dict[str, Path]:
        """Write ``phi.parquet``, ``profile.csv``, ``heights.csv`` and ``summary.json``."""
        import json

        from .._io import write_table, write_text

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = {"phi": out / "phi.parquet", "profile": out / "profile.csv",
                 "heights": out / "heights.csv", "summary": out / "summary.json"}
        write_table(self.phi, paths["phi"])
        write_table(self.profile, paths["profile"])
        write_table(self.heights, paths["heights"])
        write_text(paths["summary"], json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n")
        return paths


def _diameters_mm(snap: Snapshot, cfg: _Settings, where: str) -> FloatArray:
    if snap.has("radius"):
        d = 2.0 * snap.column("radius")
    elif snap.has("diameter"):
        d = snap.column("diameter")
    else:
        raise InputError(f"{where}: no 'radius' or 'diameter' column in 'ITEM: ATOMS "
                         f"{' '.join(snap.columns)}'; dump the radius (LAMMPS: dump custom ... "
                         "radius)")
    d = d * cfg.to_mm
    if not np.all(np.isfinite(d) & (d > 0)):
        raise InputError(f"{where}: radius/diameter column has values <= 0 or not finite")
    return d


def _classify(snap: Snapshot, d_mm: FloatArray, cfg: _Settings
              ) -> tuple[BoolArray, BoolArray, BoolArray, BoolArray, int]:
    """Masks of the small, large, bottom-plate and top-plate spheres; the ignored count."""
    where = snap.where
    n = snap.n_atoms
    if snap.has("type"):
        t = snap.column("type").astype(np.int64)
    else:
        t = np.zeros(n, dtype=np.int64)
        if cfg.small or cfg.large or cfg.bottom or cfg.top:
            raise InputError(f"{where}: no 'type' column, but atom types were given")
    bottom = np.isin(t, list(cfg.bottom))
    top = np.isin(t, list(cfg.top))
    ignored = np.isin(t, list(cfg.ignore))
    wall = bottom | top | ignored
    if cfg.d_split_mm is not None:
        bed = ~wall
        small = bed & (d_mm < cfg.d_split_mm)
        large = bed & ~small
    else:
        small = np.isin(t, list(cfg.small))
        large = np.isin(t, list(cfg.large))
        unknown = ~(small | large | wall)
        if unknown.any():
            bad = sorted(set(t[unknown].tolist()))
            raise InputError(
                f"{where}: atom type(s) {bad} are neither small {sorted(cfg.small)}, large "
                f"{sorted(cfg.large)}, bottom plate {sorted(cfg.bottom)}, top plate "
                f"{sorted(cfg.top)} nor ignored {sorted(cfg.ignore)}; name them "
                "(small_types, large_types, bottom_types, top_types, ignore_types) or split by "
                "diameter (d_split_mm)")
    return small, large, bottom, top, int(ignored.sum())


def _time_s(snap: Snapshot, cfg: _Settings) -> float:
    if cfg.timestep_s is not None:
        return snap.timestep * cfg.timestep_s
    if snap.time is None:
        raise InputError(f"{snap.where}: the dump has no 'ITEM: TIME'; give the timestep in "
                         "seconds (timestep_s)")
    return float(snap.time)


def _bed_surface(z_mm: FloatArray, nu: FloatArray) -> float:
    """Height where ``nu`` first falls, from above, to half its median over the filled bins."""
    filled = nu > 0
    if filled.sum() < 3:
        return math.nan
    half = 0.5 * float(np.median(nu[filled]))
    above = np.nonzero(nu >= half)[0]
    i = int(above[-1])
    if i + 1 >= nu.size:
        return float(z_mm[i])
    # Linear interpolation between the last bin above half and the next one.
    f = (nu[i] - half) / (nu[i] - nu[i + 1])
    return float(z_mm[i] + f * (z_mm[i + 1] - z_mm[i]))


def coarse_grain(paths: Sequence[str | os.PathLike[str]], *, timestep_s: float | None = None,
                 small_types: Iterable[int] | None = None,
                 large_types: Iterable[int] | None = None,
                 bottom_types: Iterable[int] | None = None,
                 top_types: Iterable[int] | None = None,
                 ignore_types: Iterable[int] | None = None, d_split_mm: float | None = None,
                 shear_axis: str = "x", vertical_axis: str = "z", bin_mm: float = 1.0,
                 length_unit: str = "m", exclude_before_s: float = 0.0,
                 z_origin_mm: float | None = None, max_samples: int = 20_000,
                 min_count: int = 30, progress: bool = False,
                 tracks_path: str | os.PathLike[str] | None = None) -> DemResult:
    """Coarse-grain a DEM dump into ``phi(z, t)``, ``nu(z, t)``, the profile ``u(z)`` and ``H(t)``.

    Parameters
    ----------
    paths : sequence of path-like
        LAMMPS/LIGGGHTS text dumps (plain or gzip), in time order; columns needed: ``type``
        (unless ``d_split_mm`` and no plates), the three positions ``x y z``, the velocity
        along the shear axis (``vx``...) and ``radius`` or ``diameter``.
    timestep_s : float, optional
        Seconds per simulation step (``t = timestep * timestep_s``); default: ``ITEM: TIME``.
    small_types, large_types : iterable of int, optional
        Atom types of the small and large bed spheres.
    bottom_types, top_types : iterable of int, optional
        Atom types of the spheres of the (moving) bottom plate and of the top plate.
    ignore_types : iterable of int, optional
        Atom types left out entirely (counted in ``dropped_atoms``).
    d_split_mm : float, optional
        Instead of small/large types: bed spheres of diameter below this are small, mm.
    shear_axis, vertical_axis : {"x", "y", "z"}
        Direction of the plate's motion and the upward vertical.
    bin_mm : float
        Depth-bin thickness, mm.
    length_unit : {"m", "mm"}
        Length unit of the dump (``units si``: ``"m"``); velocities are that unit per second.
    exclude_before_s : float
        Velocity samples before this time (the start-up transient) are not used, s.
    z_origin_mm : float, optional
        Height of ``z_mm = 0`` in the dump's frame, mm (default: top of the bottom plate, else
        the box's lower bound).
    max_samples : int
        Velocity samples kept per bin and species for the most likely velocity.
    min_count : int
        Fewest samples for a bin's most likely velocity.
    progress : bool
        Show a progress bar.
    tracks_path : path-like, optional
        Also write the bed spheres as a tracks table (``.parquet``) for ``shearseg profile``
        (:mod:`shearseg.dem.tracks`: 1 px = 1 mm, 1 frame = 1 s).

    Returns
    -------
    DemResult

    Raises
    ------
    InputError
        Naming the file and snapshot: missing columns, unknown atom types, malformed lines.
    """
    from ..errors import check_int

    for name, ax in (("shear_axis", shear_axis), ("vertical_axis", vertical_axis)):
        if ax not in _AXES:
            raise InputError(f"{name} = {ax!r}: expected 'x', 'y' or 'z'")
    if shear_axis == vertical_axis:
        raise InputError(f"shear_axis = vertical_axis = {shear_axis!r}: they must differ")
    cfg = _Settings(
        timestep_s=None if timestep_s is None else check_positive("timestep_s", timestep_s),
        small=_types("small_types", small_types), large=_types("large_types", large_types),
        bottom=_types("bottom_types", bottom_types), top=_types("top_types", top_types),
        ignore=_types("ignore_types", ignore_types),
        d_split_mm=None if d_split_mm is None else check_positive("d_split_mm", d_split_mm),
        shear=_AXES[shear_axis], vertical=_AXES[vertical_axis],
        bin_mm=check_positive("bin_mm", bin_mm), to_mm=length_to_mm(length_unit),
        exclude_before_s=float(exclude_before_s), z_origin_mm=z_origin_mm,
        max_samples=check_int("max_samples", max_samples, minimum=10))
    if cfg.d_split_mm is None and not (cfg.small and cfg.large):
        raise InputError("small_types and large_types: give both (or d_split_mm to split the "
                         "bed by diameter)")
    groups = [("small_types", cfg.small), ("large_types", cfg.large),
              ("bottom_types", cfg.bottom), ("top_types", cfg.top),
              ("ignore_types", cfg.ignore)]
    for i, (na, a) in enumerate(groups):
        for nb, b in groups[i + 1:]:
            if a & b:
                raise InputError(f"{na} and {nb}: type(s) {sorted(a & b)} are in both")
    if tracks_path is not None and Path(tracks_path).suffix.lower() != ".parquet":
        raise InputError(f"tracks_path = {str(tracks_path)!r}: the tracks table is written as "
                         "Parquet; expected a name ending in .parquet")
    pos_names = ("x", "y", "z")
    vel_name = "v" + pos_names[cfg.shear]
    horiz = [a for a in range(3) if a != cfg.vertical]

    report = DumpReport()
    acc = _Accumulator(cfg.max_samples)
    t_rows: list[FloatArray] = []
    z_rows: list[FloatArray] = []
    phi_rows: list[FloatArray] = []
    nu_rows: list[FloatArray] = []
    solid_rows: list[FloatArray] = []
    times: list[float] = []
    heights: list[float] = []
    method = "top plate" if cfg.top else "bed surface"
    worst = 0.0
    dropped = 0
    first: dict[str, Any] = {}
    sign = 1.0
    writer: Any = None
    try:
        for i_snap, snap in enumerate(iter_snapshots(paths, progress=progress, report=report)):
            where = snap.where
            for c in (*pos_names, vel_name):
                snap.column(c)   # raises, naming file and snapshot, when missing
            t_s = _time_s(snap, cfg)
            d = _diameters_mm(snap, cfg, where)
            small, large, bottom, top, n_drop = _classify(snap, d, cfg)
            dropped += n_drop
            if not (small.any() and large.any()):
                raise InputError(f"{where}: {int(small.sum())} small and {int(large.sum())} large "
                                 "spheres; expected both species")
            z = snap.column(pos_names[cfg.vertical]) * cfg.to_mm
            r = 0.5 * d
            if cfg.z_origin_mm is not None:
                z0 = float(cfg.z_origin_mm)
            elif bottom.any():
                z0 = float(np.mean(z[bottom] + r[bottom]))
            else:
                z0 = float(snap.box_lo[cfg.vertical] * cfg.to_mm)
            zr = z - z0
            ext = (snap.box_hi - snap.box_lo) * cfg.to_mm
            area = float(ext[horiz[0]] * ext[horiz[1]])
            u = snap.column(vel_name) * cfg.to_mm
            if not first:
                if bottom.any():
                    ub = float(np.mean(u[bottom]))
                    sign = -1.0 if ub < 0 else 1.0
                first = {"area": area, "n_small": int(small.sum()), "n_large": int(large.sum()),
                         "d_small": float(d[small].mean()), "d_large": float(d[large].mean())}
            bed = small | large
            k0s, vs = binned_volume(zr[small], r[small], cfg.bin_mm)
            k0l, vl = binned_volume(zr[large], r[large], cfg.bin_mm)
            k0 = min(k0s, k0l)
            n_bins = max(k0s + vs.size, k0l + vl.size) - k0
            vol_s = np.zeros(n_bins)
            vol_l = np.zeros(n_bins)
            vol_s[k0s - k0: k0s - k0 + vs.size] = vs
            vol_l[k0l - k0: k0l - k0 + vl.size] = vl
            solid = vol_s + vol_l
            exact = float(np.sum(4.0 / 3.0 * np.pi * r[bed] ** 3))
            worst = max(worst, abs(float(solid.sum()) - exact) / exact)
            zc: FloatArray = (k0 + np.arange(n_bins, dtype=np.float64) + 0.5) * cfg.bin_mm
            with np.errstate(invalid="ignore", divide="ignore"):
                phi = np.asarray(np.where(solid > 0, vol_s / solid, np.nan), dtype=np.float64)
            nu = np.asarray(solid / (area * cfg.bin_mm), dtype=np.float64)
            t_rows.append(np.full(n_bins, t_s))
            z_rows.append(zc)
            phi_rows.append(phi)
            nu_rows.append(nu)
            solid_rows.append(solid)
            times.append(t_s)
            if cfg.top:
                if not top.any():
                    raise InputError(f"{where}: no atoms of the top-plate types "
                                     f"{sorted(cfg.top)}")
                heights.append(float(np.mean(zr[top] - r[top])))
            else:
                heights.append(_bed_surface(zc, nu))
            if t_s >= cfg.exclude_before_s:
                kc = np.floor(zr / cfg.bin_mm).astype(np.int64)
                us = sign * u
                acc.add(kc[small], us[small], "S")
                acc.add(kc[large], us[large], "L")
                acc.add(kc[bed], us[bed], "all")
            if tracks_path is not None:
                if writer is None:
                    top_mm = float(snap.box_hi[cfg.vertical] * cfg.to_mm) - z0
                    writer = TracksWriter(
                        tracks_path, rows=int(math.ceil(top_mm)) + 1,
                        width_mm=float(ext[cfg.shear]), d_small_mm=first["d_small"],
                        d_large_mm=first["d_large"], source=str(snap.path))
                vz = ("v" + pos_names[cfg.vertical])
                w = snap.column(vz) * cfg.to_mm if snap.has(vz) else np.full(z.size, np.nan)
                ids = (snap.column("id").astype(np.int64) if snap.has("id")
                       else np.arange(z.size, dtype=np.int64))
                x = snap.column(pos_names[cfg.shear]) * cfg.to_mm
                writer.add(i_snap, t_s, sign * x[bed], zr[bed], small[bed], ids[bed],
                           sign * u[bed], w[bed])
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    if writer is not None:
        writer.close()
    if not times:
        raise InputError(f"{', '.join(map(str, paths))}: no complete snapshot"
                         + (f" ({'; '.join(report.skipped)})" if report.skipped else ""))
    phi_table = pd.DataFrame({"t_s": np.concatenate(t_rows), "z_mm": np.concatenate(z_rows),
                              "phi": np.concatenate(phi_rows), "nu": np.concatenate(nu_rows),
                              "solid_mm3": np.concatenate(solid_rows)})
    return DemResult(
        phi=phi_table, profile=acc.table(cfg.bin_mm, min_count),
        heights=pd.DataFrame({"t_s": np.asarray(times), "H_mm": np.asarray(heights)}),
        height_method=method, bin_mm=cfg.bin_mm, area_mm2=first["area"],
        d_small_mm=first["d_small"], d_large_mm=first["d_large"], n_small=first["n_small"],
        n_large=first["n_large"], volume_rel_error=worst, n_snapshots=len(times),
        skipped=list(report.skipped), dropped_atoms=dropped, files=list(report.files))


def fit_dem_profile(profile: pd.DataFrame, *, z_bottom_mm: float, z_top_mm: float,
                    size: str = "all", velocity: str = "mode", min_bins: int = 5) -> Any:
    """Fit the paper's exponential profile to a DEM profile table, central region only.

    Parameters
    ----------
    profile : DataFrame
        :attr:`DemResult.profile` (or ``profile.csv``).
    z_bottom_mm, z_top_mm : float
        The central region, mm above the bottom plate.
    size : {"all", "S", "L"}
        Which species' rows.
    velocity : {"mode", "mean"}
        Most likely or mean velocity per bin.
    min_bins : int
        Fewest bins accepted.

    Returns
    -------
    shearseg.profile.ExponentialFit
    """
    from ..profile import fit_exponential

    if size not in SPECIES:
        raise InputError(f"size = {size!r}: expected one of {', '.join(SPECIES)}")
    if velocity not in ("mode", "mean"):
        raise InputError(f"velocity = {velocity!r}: expected 'mode' or 'mean'")
    rows = profile[(profile["size"] == size) & (profile["z_mm"] >= z_bottom_mm)
                   & (profile["z_mm"] <= z_top_mm)]
    return fit_exponential(rows["z_mm"], rows[f"u_{velocity}_mm_s"],
                           rows[f"u_{velocity}_err_mm_s"], z_bottom_mm=z_bottom_mm,
                           z_top_mm=z_top_mm, min_bins=min_bins)


def profile_from_dem_table(profile: pd.DataFrame | str | os.PathLike[str], *, z_bottom_mm: float,
                           z_top_mm: float, size: str = "all", velocity: str = "mean",
                           smooth: bool = True) -> Any:
    """The measured profile of a DEM (or any binned) profile table, in the model's units.

    For flows whose ``u(z)`` is not the paper's exponential (a chute, a plane Couette cell):
    :func:`shearseg.profile.smooth_profile` of the central bins.

    Parameters
    ----------
    profile : DataFrame or path
        :attr:`DemResult.profile` (``profile.csv``: ``z_mm, size, u_mean_mm_s,
        u_mean_err_mm_s, u_mode_mm_s, ...``), or any table with ``z_mm, u_mm_s`` and
        optionally ``u_err_mm_s``.
    z_bottom_mm, z_top_mm : float
        The central region, mm (model ``z = 0`` and ``1``).
    size : {"all", "S", "L"}
        Which species' rows, when the table has a ``size`` column.
    velocity : {"mean", "mode"}
        Mean or most likely velocity per bin (``u_<velocity>_mm_s``), when the table has them.
    smooth : bool
        Smoothing spline (default) or the bins as they are.

    Returns
    -------
    shearseg.profile.SmoothedProfile
    """
    from .._io import read_table
    from ..profile import smooth_profile

    where = "profile table"
    if not isinstance(profile, pd.DataFrame):
        where = str(profile)
        profile = read_table(profile, required=("z_mm",), what="profile table")
    if size not in SPECIES:
        raise InputError(f"size = {size!r}: expected one of {', '.join(SPECIES)}")
    if velocity not in ("mode", "mean"):
        raise InputError(f"velocity = {velocity!r}: expected 'mode' or 'mean'")
    cols = set(profile.columns)
    rows = profile[profile["size"].astype(str) == size] if "size" in cols else profile
    pairs = ((f"u_{velocity}_mm_s", f"u_{velocity}_err_mm_s"), ("u_mm_s", "u_err_mm_s"))
    found = [pair for pair in pairs if pair[0] in cols]
    if not found:
        raise InputError(f"{where}: no velocity column: expected u_{velocity}_mm_s (the "
                         f"profile.csv of `shearseg dem`) or u_mm_s; found "
                         f"{', '.join(map(str, profile.columns))}")
    u_col, e_col = found[0]
    err = rows[e_col] if e_col in cols else None
    return smooth_profile(rows["z_mm"], rows[u_col], err, z_bottom_mm=z_bottom_mm,
                          z_top_mm=z_top_mm, smooth=smooth, where=where)


def plot_field(field: pd.DataFrame, value: str = "phi", ax: Any = None, **kwargs: Any) -> Any:
    """Space–time map of a field table (``t_s, z_mm, <value>``); returns the Axes.

    Parameters
    ----------
    field : DataFrame
        Long table with columns ``t_s``, ``z_mm`` and ``value``.
    value : str
        Column to show (``phi``, ``nu``...).
    ax : matplotlib Axes, optional
        Where to draw (default: a new figure).
    **kwargs
        Passed to ``pcolormesh`` (e.g. ``vmin``, ``vmax``, ``cmap``).
    """
    if ax is None:
        from ..plots import new_axes

        ax = new_axes()
    wide = field.pivot_table(index="z_mm", columns="t_s", values=value, dropna=False)
    kwargs.setdefault("cmap", "viridis")
    if value == "phi":
        kwargs.setdefault("vmin", 0.0)
        kwargs.setdefault("vmax", 1.0)
    mesh = ax.pcolormesh(wide.columns.to_numpy(), wide.index.to_numpy(), wide.to_numpy(),
                         shading="nearest", **kwargs)
    ax.figure.colorbar(mesh, ax=ax, label=value)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("z (mm)")
    return ax
