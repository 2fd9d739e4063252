"""The experiment description: cell, particles, camera, files and analysis settings, from TOML.

An experiment is described by one TOML file (schema in ``docs/architecture.md`` and
``docs/tutorial.md``). :func:`load_experiment` reads and validates it; every missing, unknown
(with the closest valid name suggested), wrong-typed, non-positive or inconsistent value raises
:class:`~shearseg.errors.InputError` naming the file, the section and the field, and saying what
was expected. Two presets are shipped: :meth:`Experiment.paper` (the apparatus of May et al.
with the numbers they report) and :meth:`Experiment.default` (the embedded synthetic
experiment run by ``shearseg reproduce``).

Derived quantities follow Sec. IV of the paper: the solid volume per unit annulus area
``V_p / A`` (mm) and the expected ranges of the two calibration parameters
``a = V_p / (A rho_min)`` (mm) and ``eps = Delta rho / rho_min`` from
``rho_RLP <= rho_min <= rho_RCP`` and ``Delta rho_lo <= Delta rho <= Delta rho_hi``.

Examples
--------
>>> exp = Experiment.paper()
>>> round(exp.vp_over_a_mm, 1)
24.5
>>> [round(v, 1) for v in exp.a_range_mm]
[38.2, 44.5]
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import json
import math
import os
import re
import tomllib
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

from .errors import InputError

__all__ = [
    "Experiment",
    "Cell",
    "Species",
    "Initial",
    "Camera",
    "Files",
    "Analysis",
    "ModelSettings",
    "Packing",
    "Synthetic",
    "SyntheticHeights",
    "Reported",
    "load_experiment",
    "preset_path",
    "PRESETS",
]

#: Names of the shipped presets and their TOML files in ``shearseg/data``.
PRESETS: dict[str, str] = {"default": "default.toml", "paper": "paper.toml"}

# ----------------------------------------------------------------------------------------------
# Field checks: each returns None when the value is fine, else what was expected.

Check = Callable[[Any], "str | None"]


def _positive(v: Any) -> str | None:
    return None if v > 0 else "must be positive"


def _nonneg(v: Any) -> str | None:
    return None if v >= 0 else "must be >= 0"


def _unit_open(v: Any) -> str | None:
    return None if 0 < v < 1 else "must lie in (0, 1)"


def _at_least(k: int) -> Check:
    def check(v: Any) -> str | None:
        return None if v >= k else f"must be >= {k}"

    return check


def _one_of(*choices: str) -> Check:
    def check(v: Any) -> str | None:
        return None if v in choices else f"expected one of {', '.join(map(repr, choices))}"

    return check


def _f(default: Any = dataclasses.MISSING, *, unit: str = "", check: Check | None = None,
       doc: str = "") -> Any:
    """A dataclass field carrying its unit, its check and a one-line description."""
    md = {"unit": unit, "check": check, "doc": doc}
    if default is dataclasses.MISSING:
        return field(metadata=md)
    return field(default=default, metadata=md)


_TYPE_WORDS = {float: "a number", int: "an integer", str: "a string", Path: "a path (string)"}


def _coerce(value: Any, typ: Any) -> tuple[bool, Any]:
    """Convert a TOML value to ``typ`` (float, int, str, Path, or ``X | None``)."""
    args = typing.get_args(typ)
    if args:  # Optional[X]
        if value is None:
            return True, None
        typ = next(a for a in args if a is not type(None))
    if isinstance(value, bool):  # bool is an int in Python, never a number here
        return False, value
    if typ is float and isinstance(value, int | float):
        return True, float(value)
    if typ is int and isinstance(value, int):
        return True, int(value)
    if typ is str and isinstance(value, str):
        return True, value
    if typ is Path and isinstance(value, str | os.PathLike):
        return True, Path(value)
    return False, value


def _base_type(typ: Any) -> Any:
    args = typing.get_args(typ)
    return next(a for a in args if a is not type(None)) if args else typ


class _Section:
    """Mixin: validate types and per-field checks in ``__post_init__``; name the section."""

    SECTION: ClassVar[str] = ""

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            typ = hints[f.name]
            if isinstance(typ, type) and issubclass(typ, _Section):  # a sub-table
                if not isinstance(value, typ):
                    raise InputError(f"[{self.SECTION}] {f.name}: expected a "
                                     f"[{typ.SECTION}] table")
                continue
            unit = f.metadata.get("unit", "")
            where = f"[{self.SECTION}] {f.name} = {value!r}"
            ok, conv = _coerce(value, hints[f.name])
            if not ok:
                expected = _TYPE_WORDS.get(_base_type(hints[f.name]), "a value")
                hint = ""
                if isinstance(value, str) and re.match(r"^\s*[-+0-9.eE]+\s*[a-zA-Z/%]+", value):
                    hint = f"; write the bare number in {unit or 'the unit in the field name'}"
                raise InputError(f"{where}: expected {expected}"
                                 f"{f' in {unit}' if unit and not hint else ''}{hint}")
            if conv is not None and isinstance(conv, float) and not math.isfinite(conv):
                raise InputError(f"{where}: expected a finite number")
            check = f.metadata.get("check")
            if conv is not None and check is not None:
                problem = check(conv)
                if problem:
                    raise InputError(f"{where}: {problem}{f' ({unit})' if unit else ''}")
            object.__setattr__(self, f.name, conv)


# ----------------------------------------------------------------------------------------------
# Sections


@dataclass(frozen=True)
class Cell(_Section):
    """The annular Couette cell.

    Parameters
    ----------
    r_inner_mm, r_outer_mm : float
        Radii of the inner and outer cylindrical walls, mm.
    plate_frequency_hz : float
        Rotation frequency of the bottom plate, Hz.
    load_fraction : float
        Compressive force of the top plate as a fraction of the particles' weight, ``P/(m g)``.
    """

    SECTION: ClassVar[str] = "cell"
    r_inner_mm: float = _f(unit="mm", check=_positive, doc="inner wall radius")
    r_outer_mm: float = _f(unit="mm", check=_positive, doc="outer wall radius")
    plate_frequency_hz: float = _f(unit="Hz", check=_positive, doc="bottom plate frequency")
    load_fraction: float = _f(unit="P/(m g)", check=_nonneg, doc="top plate load / weight")

    @property
    def area_mm2(self) -> float:
        """Cross-sectional area of the annulus ``A = pi (r_o^2 - r_i^2)``, mm^2."""
        return math.pi * (self.r_outer_mm**2 - self.r_inner_mm**2)

    @property
    def gap_mm(self) -> float:
        """Width of the annular gap ``r_o - r_i``, mm."""
        return self.r_outer_mm - self.r_inner_mm

    @property
    def wall_speed_mm_s(self) -> float:
        """Speed of the bottom plate at the outer wall (where the camera looks), mm/s."""
        return 2 * math.pi * self.plate_frequency_hz * self.r_outer_mm


@dataclass(frozen=True)
class Species(_Section):
    """One particle species.

    Parameters
    ----------
    d_mm : float
        Particle diameter, mm.
    mass_kg : float
        Total mass of this species in the cell, kg.
    density_kg_m3 : float
        Material density of the particles (not the bulk density), kg/m^3.
    """

    SECTION: ClassVar[str] = "particles"
    d_mm: float = _f(unit="mm", check=_positive, doc="particle diameter")
    mass_kg: float = _f(unit="kg", check=_positive, doc="total mass of the species")
    density_kg_m3: float = _f(unit="kg/m^3", check=_positive, doc="material density")

    @property
    def solid_volume_mm3(self) -> float:
        """Solid volume of all particles of this species, mm^3."""
        return self.mass_kg / self.density_kg_m3 * 1e9


@dataclass(frozen=True)
class Initial(_Section):
    """The initial state: small particles above large ones, consolidated.

    Parameters
    ----------
    height_mm : float
        Initial height ``H(0)`` of the top plate above the bottom plate, mm.
    """

    SECTION: ClassVar[str] = "initial"
    height_mm: float = _f(unit="mm", check=_positive, doc="initial height H(0)")


@dataclass(frozen=True)
class Camera(_Section):
    """The camera looking through the window in the outer wall.

    Parameters
    ----------
    fps : float
        Frame rate, frames per second (1/s).
    px_per_mm : float
        Image scale, pixels per mm.
    bottom_row_px : float or None
        Image row (px, may be fractional) of the moving bottom plate; None: the bottom edge.
    """

    SECTION: ClassVar[str] = "camera"
    fps: float = _f(unit="frames per second", check=_positive, doc="frame rate")
    px_per_mm: float = _f(unit="px/mm", check=_positive, doc="image scale")
    bottom_row_px: float | None = _f(None, unit="px", check=_nonneg,
                                     doc="image row of the bottom plate (default: bottom edge)")


@dataclass(frozen=True)
class Files(_Section):
    """Data files, resolved relative to the TOML file.

    Parameters
    ----------
    frames : Path or None
        A movie, an image folder, a TIFF stack, ... (anything
        :func:`shearseg.imaging.io.open_frames` reads). None: no frames (the default
        experiment generates them).
    heights : Path or None
        Height records, CSV/Parquet ``t_s,H_mm[,run]`` (one file, or a folder of one file per
        run). None: no heights (the default experiment generates them).
    """

    SECTION: ClassVar[str] = "files"
    frames: Path | None = _f(None, doc="frames: movie, image folder or stack")
    heights: Path | None = _f(None, doc="height records t_s,H_mm[,run]")


@dataclass(frozen=True)
class Analysis(_Section):
    """Settings of the velocity-profile analysis.

    Parameters
    ----------
    exclude_before_s : float
        Initial transient excluded from the velocity profile, s (the paper excludes 37 s).
    bins : int
        Number of depth bins of the velocity profile.
    """

    SECTION: ClassVar[str] = "analysis"
    exclude_before_s: float = _f(0.0, unit="s", check=_nonneg,
                                 doc="transient excluded from the profile")
    bins: int = _f(30, check=_at_least(3), doc="number of depth bins")


@dataclass(frozen=True)
class ModelSettings(_Section):
    """Settings of the segregation model.

    Parameters
    ----------
    z0 : float
        Initial interface between the layers in the model domain (dimensionless, 0 < z0 < 1).
    s_per_s : float or None
        Segregation rate ``s``, 1/s. None: chosen so that the model's ``t_f`` matches the
        measured re-segregation time, as in the paper.
    cells : int
        Number of cells of the finite-volume grid.
    """

    SECTION: ClassVar[str] = "model"
    z0: float = _f(0.5, check=_unit_open, doc="initial interface (model domain)")
    s_per_s: float | None = _f(None, unit="1/s", check=_positive,
                               doc="segregation rate (default: from t_f)")
    cells: int = _f(400, check=_at_least(10), doc="finite-volume cells")


@dataclass(frozen=True)
class Packing(_Section):
    """The concentration map ``rho(phi)`` and the ranges of its parameters (paper Sec. IV).

    Parameters
    ----------
    phi_c : float
        Concentration of small particles at the peak of the triangular map (0.275).
    rho_rlp, rho_rcp : float
        Random loose and random close packing fractions bounding ``rho_min`` (0.55, 0.64).
    delta_rho_lo, delta_rho_hi : float
        Range of the packing-fraction increase ``Delta rho`` (0.02, 0.14).
    """

    SECTION: ClassVar[str] = "packing"
    phi_c: float = _f(0.275, check=_unit_open, doc="peak of the concentration map")
    rho_rlp: float = _f(0.55, check=_unit_open, doc="random loose packing fraction")
    rho_rcp: float = _f(0.64, check=_unit_open, doc="random close packing fraction")
    delta_rho_lo: float = _f(0.02, check=_unit_open, doc="smallest Delta rho considered")
    delta_rho_hi: float = _f(0.14, check=_unit_open, doc="largest Delta rho considered")


@dataclass(frozen=True)
class SyntheticHeights(_Section):
    """How the embedded default experiment generates its height records (``[synthetic.heights]``).

    The generator is deliberately *not* the calibrated model (constant ``s``, no diffusion):
    finite volume with diffusion, a segregation rate that is high while the freshly dilated
    sample mixes and lower later, a shear onset, a Reynolds-dilatancy transient, run-to-run
    variation, slow drift and measurement noise (see :func:`shearseg.datasets.generate_heights`).

    Parameters
    ----------
    runs : int
        Number of runs.
    seed : int
        Seed of the random generator (the records are deterministic by seed).
    dt_s, t_end_s : float
        Sampling interval and duration of each record, s.
    s_early_per_s, s_late_per_s : float
        Segregation rate at the start and long after, 1/s; it relaxes from one to the other
        as ``exp(-t / s_decay_s)``.
    s_decay_s : float
        Time over which the segregation rate relaxes, s.
    shear_onset_s : float
        Time over which shear (and hence segregation) sets in, s: the rate is multiplied by
        ``1 - exp(-(t / shear_onset_s)^2)``.
    diffusion : float
        Diffusivity relative to the segregation rate, ``D / s`` (dimensionless, model domain).
    rho_min, delta_rho : float
        Mean concentration map of the runs (packing fractions).
    run_spread : float
        Relative run-to-run standard deviation of the rates, ``delta_rho`` and the dilatancy.
    dilatancy_mm, dilatancy_tau_s : float
        Amplitude (mm) and time constant (s) of the Reynolds-dilatancy transient.
    drift_mm : float
        Standard deviation of the slow linear drift over a record, mm.
    noise_mm : float
        Standard deviation of the white measurement noise, mm.
    """

    SECTION: ClassVar[str] = "synthetic.heights"
    runs: int = _f(11, check=_at_least(1), doc="number of runs")
    seed: int = _f(2009, check=_nonneg, doc="random seed")
    dt_s: float = _f(2.0, unit="s", check=_positive, doc="sampling interval")
    t_end_s: float = _f(2000.0, unit="s", check=_positive, doc="record duration")
    s_early_per_s: float = _f(0.11, unit="1/s", check=_positive, doc="early segregation rate")
    s_late_per_s: float = _f(0.012, unit="1/s", check=_positive, doc="late segregation rate")
    s_decay_s: float = _f(60.0, unit="s", check=_positive, doc="relaxation time of the rate")
    shear_onset_s: float = _f(15.0, unit="s", check=_positive, doc="onset time of shear")
    diffusion: float = _f(0.01, check=_nonneg, doc="D / s (dimensionless)")
    rho_min: float = _f(0.582, check=_unit_open, doc="packing fraction of pure phases")
    delta_rho: float = _f(0.045, check=_unit_open, doc="packing increase of the mixture")
    run_spread: float = _f(0.08, check=_nonneg, doc="relative run-to-run spread")
    dilatancy_mm: float = _f(0.9, unit="mm", check=_nonneg, doc="dilatancy amplitude")
    dilatancy_tau_s: float = _f(5.0, unit="s", check=_positive, doc="dilatancy time constant")
    drift_mm: float = _f(0.1, unit="mm", check=_nonneg, doc="slow drift over a record")
    noise_mm: float = _f(0.05, unit="mm", check=_nonneg, doc="measurement noise")

    def rate_per_s(self, t_s: Any, scale: float = 1.0) -> Any:
        """Segregation rate ``s(t)`` of the generator, 1/s (``scale`` multiplies it)."""
        import numpy as np

        t = np.asarray(t_s, dtype=float)
        s = self.s_late_per_s + (self.s_early_per_s - self.s_late_per_s) * np.exp(
            -np.minimum(t / self.s_decay_s, 600.0))
        onset = np.minimum((t / self.shear_onset_s) ** 2, 600.0)  # no underflow in exp
        return scale * s * (1.0 - np.exp(-onset))


@dataclass(frozen=True)
class Synthetic(_Section):
    """The synthetic movie of the embedded default experiment (``[synthetic]``).

    The true velocity profile is ``u(z) = u_scale (u0 exp(-z/lam) + c)`` in the central region
    (model coordinates), as in Eq. (1) of the paper.

    Parameters
    ----------
    frames : int
        Number of frames.
    seed : int
        Seed of the random generator (frames are deterministic by seed).
    width_px : int
        Width of the frames, px (the height follows from the initial height and scale).
    noise : float
        Standard deviation of the image noise (intensities in [0, 1]).
    u0, lam, c : float
        True velocity profile in model units (dimensionless).
    u_scale_mm_s : float
        Velocity at model ``z = 0``, mm/s.
    plate_speed_ratio : float
        Speed of the beads touching the bottom plate over ``u_scale_mm_s``: the bottom boundary
        layer (one large diameter thick) is sheared this much faster than the central region, so
        the shear rate jumps at its edge as in the paper's Fig. 4.
    composition : {"mixed", "layered"}
        Random mixture of both sizes, or small above large (the paper's initial state).
    heights : SyntheticHeights
        How the height records are generated.
    """

    SECTION: ClassVar[str] = "synthetic"
    frames: int = _f(200, check=_at_least(2), doc="number of frames")
    seed: int = _f(1, check=_nonneg, doc="random seed")
    width_px: int = _f(480, check=_at_least(16), doc="frame width, px")
    noise: float = _f(0.02, check=_nonneg, doc="image noise (intensity units)")
    u0: float = _f(0.866, check=_positive, doc="true u0 (dimensionless)")
    lam: float = _f(0.205, check=_positive, doc="true decay length (dimensionless)")
    c: float = _f(0.134, check=_nonneg, doc="true solid-body part (dimensionless)")
    u_scale_mm_s: float = _f(5.5, unit="mm/s", check=_positive, doc="velocity at z = 0")
    plate_speed_ratio: float = _f(4.0, check=_positive,
                                  doc="bottom-plate bead speed over u_scale_mm_s")
    composition: str = _f("mixed", check=_one_of("mixed", "layered"),
                          doc="bead arrangement: random mixture or small above large")
    heights: SyntheticHeights = field(default_factory=SyntheticHeights)



@dataclass(frozen=True)
class Reported(_Section):
    """Results reported in the paper, kept for comparison (``[reported]``; all optional).

    Parameters
    ----------
    lam, u0, c : float or None
        Exponential fit of the velocity profile (dimensionless), Eq. (1).
    u_scale_mm_s : float or None
        Velocity scale (u at z = 0), mm/s.
    s_per_s : float or None
        Segregation rate, 1/s.
    t_f_s : float or None
        Re-segregation time, s.
    a_mm : float or None
        Calibrated ``V_p / (A rho_min)``, mm.
    eps : float or None
        Calibrated ``Delta rho / rho_min``.
    h0_mm : float or None
        Mean initial height ``H(0)``, mm.
    t_min_s : float or None
        Time of the height minimum, s.
    delta_h_mm : float or None
        Depth of the height minimum ``Delta H``, mm.
    exclude_before_s : float or None
        Transient excluded from the velocity profile, s.
    """

    SECTION: ClassVar[str] = "reported"
    lam: float | None = _f(None, check=_positive, doc="decay length (dimensionless)")
    u0: float | None = _f(None, check=_positive, doc="u0 (dimensionless)")
    c: float | None = _f(None, check=_nonneg, doc="solid-body part (dimensionless)")
    u_scale_mm_s: float | None = _f(None, unit="mm/s", check=_positive, doc="velocity scale")
    s_per_s: float | None = _f(None, unit="1/s", check=_positive, doc="segregation rate")
    t_f_s: float | None = _f(None, unit="s", check=_positive, doc="re-segregation time")
    a_mm: float | None = _f(None, unit="mm", check=_positive, doc="V_p/(A rho_min)")
    eps: float | None = _f(None, check=_positive, doc="Delta rho / rho_min")
    h0_mm: float | None = _f(None, unit="mm", check=_positive, doc="initial height")
    t_min_s: float | None = _f(None, unit="s", check=_positive, doc="time of the minimum")
    delta_h_mm: float | None = _f(None, unit="mm", check=_positive, doc="depth of the minimum")
    exclude_before_s: float | None = _f(None, unit="s", check=_nonneg, doc="excluded transient")

    def as_dict(self) -> dict[str, float]:
        """The reported values that are set, as a dict."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


# ----------------------------------------------------------------------------------------------
# The experiment


@dataclass(frozen=True)
class Experiment:
    """A complete, validated experiment description.

    Parameters
    ----------
    name : str
        Short name (used in reports).
    cell : Cell
        The annular cell.
    small, large : Species
        The small and the large particles (``[particles.small]``, ``[particles.large]``).
    initial : Initial
        Initial state.
    camera : Camera
        Frame rate and image scale.
    files : Files
        Data files (absolute paths once loaded).
    analysis, model, packing : Analysis, ModelSettings, Packing
        Settings (all have defaults).
    synthetic : Synthetic or None
        How the embedded default experiment generates its data; None for real data.
    reported : Reported or None
        Reported results kept for comparison (the paper preset).
    description : str
        Free text.
    source : Path or None
        The TOML file this was loaded from.

    Examples
    --------
    >>> exp = Experiment.paper()
    >>> exp.small.d_mm, exp.large.d_mm, exp.camera.fps
    (3.0, 6.0, 450.0)
    >>> round(exp.eps_range[1], 3)
    0.255
    """

    name: str
    cell: Cell
    small: Species
    large: Species
    initial: Initial
    camera: Camera
    files: Files = field(default_factory=Files)
    analysis: Analysis = field(default_factory=Analysis)
    model: ModelSettings = field(default_factory=ModelSettings)
    packing: Packing = field(default_factory=Packing)
    synthetic: Synthetic | None = None
    reported: Reported | None = None
    description: str = ""
    source: Path | None = field(default=None, compare=False)

    #: Bounds on the mean initial packing fraction ``V_p / (A H(0))`` (random spheres).
    PACKING_BOUNDS: ClassVar[tuple[float, float]] = (0.30, 0.74)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise InputError(f"name = {self.name!r}: expected a non-empty string")
        c, s, lg = self.cell, self.small, self.large
        if not c.r_outer_mm > c.r_inner_mm:
            raise InputError(
                f"[cell] r_outer_mm = {c.r_outer_mm:g} must be larger than "
                f"r_inner_mm = {c.r_inner_mm:g} (mm)")
        if not lg.d_mm > s.d_mm:
            raise InputError(
                f"[particles.large] d_mm = {lg.d_mm:g} must be larger than "
                f"[particles.small] d_mm = {s.d_mm:g} (mm)")
        if not c.gap_mm > lg.d_mm:
            raise InputError(
                f"[cell] r_outer_mm - r_inner_mm = {c.gap_mm:g} mm is narrower than a large "
                f"particle (d_mm = {lg.d_mm:g}); radii and diameters must all be in mm")
        if not self.initial.height_mm > 2 * lg.d_mm:
            raise InputError(
                f"[initial] height_mm = {self.initial.height_mm:g}: must exceed two large "
                f"diameters (2 x {lg.d_mm:g} mm), the boundary layers")
        lo, hi = self.PACKING_BOUNDS
        rho = self.initial_packing_fraction
        if not lo < rho < hi:
            raise InputError(
                f"[initial] height_mm = {self.initial.height_mm:g}: with V_p/A = "
                f"{self.vp_over_a_mm:.4g} mm (from the masses, densities and radii) it implies "
                f"a mean packing fraction {rho:.3g}, expected between {lo} and {hi}; check the "
                "units (masses in kg, densities in kg/m^3, lengths in mm)")
        p = self.packing
        if not p.rho_rcp > p.rho_rlp:
            raise InputError(f"[packing] rho_rcp = {p.rho_rcp:g} must be larger than "
                             f"rho_rlp = {p.rho_rlp:g}")
        if not p.delta_rho_hi > p.delta_rho_lo:
            raise InputError(f"[packing] delta_rho_hi = {p.delta_rho_hi:g} must be larger than "
                             f"delta_rho_lo = {p.delta_rho_lo:g}")
        if p.rho_rcp + p.delta_rho_hi >= 1:
            raise InputError(f"[packing] rho_rcp + delta_rho_hi = {p.rho_rcp + p.delta_rho_hi:g}"
                             ": a packing fraction must stay below 1")
        if self.synthetic is not None:
            h = self.synthetic.heights
            if h.t_end_s <= 2 * h.dt_s:
                raise InputError(f"[synthetic.heights] t_end_s = {h.t_end_s:g} must exceed "
                                 f"two samples (dt_s = {h.dt_s:g} s)")
            if h.rho_min + h.delta_rho >= 1:
                raise InputError("[synthetic.heights] rho_min + delta_rho must stay below 1")

    # --- derived quantities -----------------------------------------------------------------

    @property
    def solid_volume_mm3(self) -> float:
        """Solid volume ``V_p`` of both species, mm^3."""
        return self.small.solid_volume_mm3 + self.large.solid_volume_mm3

    @property
    def vp_over_a_mm(self) -> float:
        """Solid volume of both species per unit annulus area, ``V_p / A``, mm (paper: 24.2)."""
        return self.solid_volume_mm3 / self.cell.area_mm2

    @property
    def initial_packing_fraction(self) -> float:
        """Mean packing fraction at the start, ``V_p / (A H(0))``."""
        return self.vp_over_a_mm / self.initial.height_mm

    @property
    def a_range_mm(self) -> tuple[float, float]:
        """Expected range of ``a = V_p/(A rho_min)`` for ``rho_RLP <= rho_min <= rho_RCP``, mm."""
        return (self.vp_over_a_mm / self.packing.rho_rcp, self.vp_over_a_mm / self.packing.rho_rlp)

    @property
    def eps_range(self) -> tuple[float, float]:
        """Expected range of ``eps = Delta rho / rho_min`` (dimensionless).

        The smallest ``Delta rho`` over the largest ``rho_min``, and the largest over the
        smallest.
        """
        p = self.packing
        return (p.delta_rho_lo / p.rho_rcp, p.delta_rho_hi / p.rho_rlp)

    @property
    def d_small_px(self) -> float:
        """Small-particle diameter in the images, px."""
        return self.small.d_mm * self.camera.px_per_mm

    @property
    def d_large_px(self) -> float:
        """Large-particle diameter in the images, px."""
        return self.large.d_mm * self.camera.px_per_mm

    def derived(self) -> dict[str, Any]:
        """The derived quantities as a JSON-ready dict (units in the keys)."""
        return {
            "area_mm2": self.cell.area_mm2,
            "solid_volume_mm3": self.solid_volume_mm3,
            "vp_over_a_mm": self.vp_over_a_mm,
            "initial_packing_fraction": self.initial_packing_fraction,
            "a_range_mm": list(self.a_range_mm),
            "eps_range": list(self.eps_range),
            "wall_speed_mm_s": self.cell.wall_speed_mm_s,
            "d_small_px": self.d_small_px,
            "d_large_px": self.d_large_px,
        }

    # --- presentation -----------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The description as a JSON-ready dict (paths as strings)."""

        def clean(obj: Any) -> Any:
            if isinstance(obj, dict):
                return {k: clean(v) for k, v in obj.items()}
            if isinstance(obj, Path):
                return str(obj)
            return obj

        d = clean(dataclasses.asdict(self))
        d["source"] = str(self.source) if self.source else None
        return d

    def to_toml(self, *, relative_to: str | os.PathLike[str] | None = None,
                synthetic: bool = True, reported: bool = True) -> str:
        """The description as TOML text that :func:`load_experiment` reads back unchanged.

        Parameters
        ----------
        relative_to : path, optional
            Folder the file will be written to; paths in ``[files]`` are written relative to
            it when they lie inside it (default: absolute paths).
        synthetic, reported : bool
            Include the ``[synthetic]`` and ``[reported]`` sections when present.

        Examples
        --------
        >>> exp = Experiment.paper()
        >>> Experiment.from_dict(tomllib.loads(exp.to_toml())) == exp
        True
        """

        def value(v: Any) -> str:
            if isinstance(v, Path):
                if relative_to is not None:
                    with contextlib.suppress(ValueError):
                        v = v.resolve().relative_to(Path(relative_to).resolve())
                return json.dumps(v.as_posix())
            if isinstance(v, str):
                return json.dumps(v)
            return repr(v)

        def table(header: str, obj: Any, skip: tuple[str, ...] = ()) -> list[str]:
            rows = [f"[{header}]"]
            for f in dataclasses.fields(obj):
                v = getattr(obj, f.name)
                if f.name in skip or v is None:
                    continue
                unit = f.metadata.get("unit", "")
                doc = f.metadata.get("doc", "")
                note = f"  # {doc}{', ' + unit if unit else ''}" if doc else ""
                rows.append(f"{f.name} = {value(v)}{note}")
            return rows + [""]

        lines = ["# Experiment description for shearseg (see docs/tutorial.md)",
                 f"name = {value(self.name)}"]
        if self.description:
            lines.append(f"description = {value(self.description)}")
        lines.append("")
        lines += table("cell", self.cell)
        lines += table("particles.small", self.small)
        lines += table("particles.large", self.large)
        lines += table("initial", self.initial)
        lines += table("camera", self.camera)
        if self.files.frames is not None or self.files.heights is not None:
            lines += table("files", self.files)
        lines += table("analysis", self.analysis)
        lines += table("model", self.model)
        lines += table("packing", self.packing)
        if synthetic and self.synthetic is not None:
            lines += table("synthetic", self.synthetic, skip=("heights",))
            lines += table("synthetic.heights", self.synthetic.heights)
        if reported and self.reported is not None:
            lines += table("reported", self.reported)
        return "\n".join(lines).rstrip() + "\n"

    def report(self) -> str:
        """A readable multi-line summary with the derived quantities."""
        c, s, lg, cam = self.cell, self.small, self.large, self.camera
        a_lo, a_hi = self.a_range_mm
        e_lo, e_hi = self.eps_range
        lines = [
            f"Experiment {self.name!r}" + (f" ({self.source})" if self.source else ""),
            f"  cell      r_i = {c.r_inner_mm:g} mm, r_o = {c.r_outer_mm:g} mm, "
            f"f = {c.plate_frequency_hz * 1e3:g} mHz, P = {c.load_fraction:g} m g",
            f"  small     d = {s.d_mm:g} mm, {s.mass_kg:g} kg, {s.density_kg_m3:g} kg/m^3",
            f"  large     d = {lg.d_mm:g} mm, {lg.mass_kg:g} kg, {lg.density_kg_m3:g} kg/m^3",
            f"  initial   H(0) = {self.initial.height_mm:g} mm",
            f"  camera    {cam.fps:g} frames/s, {cam.px_per_mm:g} px/mm "
            f"(d_S = {self.d_small_px:.3g} px, d_L = {self.d_large_px:.3g} px)",
            f"  derived   V_p/A = {self.vp_over_a_mm:.3g} mm, mean packing fraction "
            f"{self.initial_packing_fraction:.3f}",
            f"  expected  {a_lo:.3g} <= a = V_p/(A rho_min) <= {a_hi:.3g} mm, "
            f"{e_lo:.3g} <= eps = Delta rho/rho_min <= {e_hi:.3g}",
        ]
        if self.files.frames or self.files.heights:
            lines.append(f"  files     frames = {self.files.frames}, "
                         f"heights = {self.files.heights}")
        if self.synthetic is not None:
            sy = self.synthetic
            lines.append(f"  synthetic {sy.frames} frames (seed {sy.seed}), "
                         f"{sy.heights.runs} height runs (seed {sy.heights.seed})")
        if self.reported is not None:
            rep = ", ".join(f"{k} = {v:g}" for k, v in self.reported.as_dict().items())
            lines.append(f"  reported  {rep}")
        return "\n".join(lines)

    def replace(self, **changes: Any) -> Experiment:
        """A copy with fields replaced, validated; dotted names reach into sections.

        Examples
        --------
        >>> exp = Experiment.default().replace(**{"camera.fps": 100.0,
        ...                                       "synthetic.heights.runs": 3})
        >>> exp.camera.fps, exp.synthetic.heights.runs
        (100.0, 3)
        """

        def apply(obj: Any, path: list[str], value: Any) -> Any:
            head, *rest = path
            if (not dataclasses.is_dataclass(obj) or isinstance(obj, type)) or head not in {
                    f.name for f in dataclasses.fields(obj)}:
                raise InputError(f"replace: {'.'.join(path)!r}: no such field in "
                                 f"{type(obj).__name__}")
            new = value if not rest else apply(getattr(obj, head), rest, value)
            return dataclasses.replace(obj, **{head: new})

        out: Any = self
        for key, value in changes.items():
            out = apply(out, key.split("."), value)
        return out

    # --- presets ------------------------------------------------------------------------------

    @classmethod
    def default(cls) -> Experiment:
        """The embedded synthetic experiment run by ``shearseg reproduce`` with no arguments."""
        return load_experiment(preset_path("default"))

    @classmethod
    def paper(cls) -> Experiment:
        """The apparatus of May et al. (2009), with their reported results in ``reported``."""
        return load_experiment(preset_path("paper"))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str | os.PathLike[str] | None = None,
                  check_files: bool = False) -> Experiment:
        """Build from a parsed TOML dict; relative file paths are resolved against ``source``.

        Raises
        ------
        InputError
            Naming ``source``, the section and the field for every problem.
        """
        where = f"{source}: " if source else ""
        base = Path(source).parent if source else Path.cwd()
        try:
            exp = _build(data, base, check_files)
        except InputError as exc:
            raise InputError(f"{where}{exc}") from None
        try:
            return dataclasses.replace(exp, source=Path(source) if source else None)
        except InputError as exc:
            raise InputError(f"{where}{exc}") from None


def preset_path(name: str) -> Path:
    """Path of a shipped preset TOML (``"default"`` or ``"paper"``)."""
    if name not in PRESETS:
        raise InputError(f"preset = {name!r}: expected one of {', '.join(PRESETS)}")
    return Path(str(resources.files("shearseg") / "data" / PRESETS[name]))


def load_experiment(path: str | os.PathLike[str], *, check_files: bool = True) -> Experiment:
    """Read and validate an experiment description (TOML).

    Parameters
    ----------
    path : str or PathLike
        The TOML file, or the name of a preset (``"default"``, ``"paper"``).
    check_files : bool
        Check that the files named in ``[files]`` exist.

    Returns
    -------
    Experiment

    Raises
    ------
    InputError
        When the file is missing or not valid TOML, and for every missing, unknown,
        wrong-typed, non-positive or inconsistent field (naming file, section and field).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "exp.toml"
    >>> text = preset_path("paper").read_text().replace("fps = 450.0", "fsp = 450.0")
    >>> _ = p.write_text(text)
    >>> try:
    ...     load_experiment(p)
    ... except InputError as exc:
    ...     print(str(exc).split(": ", 1)[1])
    [camera] fsp: unknown field; did you mean fps?
    """
    if isinstance(path, str) and path in PRESETS and not Path(path).exists():
        path = preset_path(path)
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: experiment description not found"
                         + (" (it is a folder)" if path.is_dir() else ""))
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a text file: {exc}") from None
    return Experiment.from_dict(data, source=path.resolve(), check_files=check_files)


# ----------------------------------------------------------------------------------------------
# Building from a dict, with helpful messages

_UNIT_SUFFIXES = ("_mm", "_m", "_cm", "_um", "_s", "_ms", "_min", "_hz", "_khz", "_mhz", "_kg",
                  "_g", "_kg_m3", "_g_cm3", "_mm_s", "_m_s", "_px", "_per_s")


def _stem(name: str) -> str:
    for suf in sorted(_UNIT_SUFFIXES, key=len, reverse=True):
        if name.endswith(suf):
            return name[: -len(suf)]
    return name


def _suggest(name: str, valid: list[str], units: Mapping[str, str] | None = None) -> str:
    same_stem = [v for v in valid if _stem(v) == _stem(name) and _stem(name) != name]
    if same_stem:
        unit = (units or {}).get(same_stem[0]) or "the unit named by the field"
        return f"; did you mean {same_stem[0]}? (the value must be given in {unit})"
    close = difflib.get_close_matches(name, valid, n=1, cutoff=0.6)
    if close:
        return f"; did you mean {close[0]}?"
    return f"; expected one of {', '.join(valid)}"


def _section(cls: type, data: Any, label: str, required: bool,
             skip: tuple[str, ...] = ()) -> Any:
    """Validate the keys of one TOML table and build the section dataclass."""
    if data is None:
        if required:
            raise InputError(f"[{label}]: missing section")
        data = {}
    if not isinstance(data, Mapping):
        raise InputError(f"[{label}]: expected a table (section), got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    valid = [n for n in fields if n not in skip]
    for key in data:
        if key in skip:
            continue
        if key not in fields:
            units = {n: fields[n].metadata.get("unit", "") for n in valid}
            raise InputError(f"[{label}] {key}: unknown field{_suggest(key, valid, units)}")
    missing = [n for n in valid if n not in data
               and fields[n].default is dataclasses.MISSING
               and fields[n].default_factory is dataclasses.MISSING]
    if missing:
        f = fields[missing[0]]
        unit = f.metadata.get("unit")
        what = f.metadata.get("doc", "")
        raise InputError(f"[{label}] {missing[0]}: missing field ({what}"
                         f"{', in ' + unit if unit else ''})")
    kwargs = {k: v for k, v in data.items() if k not in skip}
    return cls(**kwargs)


_TOP = ("name", "description", "cell", "particles", "initial", "camera", "files", "analysis",
        "model", "packing", "synthetic", "reported")


def _build(data: Mapping[str, Any], base: Path, check_files: bool) -> Experiment:
    for key in data:
        if key not in _TOP:
            what = f"[{key}]: unknown section" if isinstance(data[key], Mapping) else (
                f"{key}: unknown field")
            raise InputError(f"{what}{_suggest(key, list(_TOP))}")
    if "name" not in data:
        raise InputError("name: missing field (a short name of the experiment)")
    parts = data.get("particles")
    if parts is None:
        raise InputError("[particles.small], [particles.large]: missing sections")
    if not isinstance(parts, Mapping):
        raise InputError(f"[particles]: expected the tables [particles.small] and "
                         f"[particles.large], got {parts!r}")
    for key in parts:
        if key not in ("small", "large"):
            raise InputError(f"[particles.{key}]: unknown species"
                             f"{_suggest(key, ['small', 'large'])}")
    species = {}
    for which in ("small", "large"):
        try:
            species[which] = _section(Species, parts.get(which), f"particles.{which}", True)
        except InputError as exc:
            raise InputError(str(exc).replace("[particles]", f"[particles.{which}]")) from None

    files = _section(Files, data.get("files"), "files", False)
    resolved = {}
    for name in ("frames", "heights"):
        p = getattr(files, name)
        if p is not None:
            p = (base / p).resolve() if not p.is_absolute() else p
            if check_files and not p.exists():
                raise InputError(f"[files] {name} = {str(getattr(files, name))!r}: file not "
                                 f"found (looked for {p})")
        resolved[name] = p
    files = Files(**resolved)

    synthetic = None
    if data.get("synthetic") is not None:
        syn = data["synthetic"]
        if not isinstance(syn, Mapping):
            raise InputError(f"[synthetic]: expected a table, got {syn!r}")
        heights = _section(SyntheticHeights, syn.get("heights"), "synthetic.heights", False)
        fields = _section(Synthetic, syn, "synthetic", False, skip=("heights",))
        synthetic = dataclasses.replace(fields, heights=heights)
    reported = None
    if data.get("reported") is not None:
        reported = _section(Reported, data["reported"], "reported", False)
    name = data["name"]
    if not isinstance(name, str):
        raise InputError(f"name = {name!r}: expected a string")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise InputError(f"description = {description!r}: expected a string")
    return Experiment(
        name=name,
        cell=_section(Cell, data.get("cell"), "cell", True),
        small=species["small"],
        large=species["large"],
        initial=_section(Initial, data.get("initial"), "initial", True),
        camera=_section(Camera, data.get("camera"), "camera", True),
        files=files,
        analysis=_section(Analysis, data.get("analysis"), "analysis", False),
        model=_section(ModelSettings, data.get("model"), "model", False),
        packing=_section(Packing, data.get("packing"), "packing", False),
        synthetic=synthetic,
        reported=reported,
        description=description,
    )
