"""Synthetic experiment: side views of a sheared bidisperse packing of shaded spheres.

The camera looks at the beads touching the outer wall of the cell, as in the paper's experiment
(section "Experiment"). Two layers of function:

- :func:`render_frame` draws shaded spheres (Blinn-Phong: diffuse shading plus a specular highlight
  offset towards the lamp) on a dark background, with partial occlusion decided by a depth
  buffer, anti-aliased edges, Gaussian blur and Gaussian noise.
- :class:`SyntheticExperiment` arranges small and large discs between the two plates (periodic
  in x) and shears them with a velocity profile ``u(z)`` so that beads never pass through one
  another: by default as rigid rows that slide past each other with symmetric, bounded
  fluctuations (the velocity statistics at every height are known exactly), or as a dense random
  packing advected frame by frame with overlap removal (``dynamics="push"``); it renders frame
  ``i`` on demand. It is a
  :class:`~shearseg.imaging.io.FrameSource` and gives the ground truth as a table
  ``frame, x_px, y_px, size, particle``.

Pixel convention (scikit-image/trackpy): the centre of the top-left pixel is (0, 0), x grows to
the right, y grows downwards. The moving bottom plate is the bottom edge of the image
(``y = rows - 0.5``) and moves towards +x; the top plate is the top edge (``y = -0.5``). Height
above the bottom plate is ``z_mm = (rows - 0.5 - y_px) / px_per_mm``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from ..errors import InputError, check_finite, check_positive
from ._synth_kernels import push_apart_kernel, render_kernel
from .io import FrameSource

__all__ = [
    "Shading",
    "render_frame",
    "BoundaryLayerProfile",
    "BeadPositions",
    "SyntheticExperiment",
    "SynthExport",
    "export_experiment",
    "TRUTH_COLUMNS",
]

#: Columns of the ground-truth table, in order.
TRUTH_COLUMNS = ("frame", "x_px", "y_px", "size", "particle")


# ============================================================================================
# Rendering
# ============================================================================================


@dataclass(frozen=True)
class Shading:
    """Brightness constants of the bead material and the background (all dimensionless).

    The brightness of a bead surface with unit normal ``n`` is
    ``ambient + diffuse * max(n.L, 0) + specular * max(n.H, 0) ** shininess`` with ``L`` the unit
    vector to the lamp and ``H`` the half-vector between lamp and camera; the gaps between beads
    have brightness ``background``. The defaults keep the brightest point just below 1.

    Parameters
    ----------
    ambient, diffuse, specular : float
        Weights of the three terms (>= 0).
    shininess : float
        Exponent of the specular lobe (> 0); larger is a smaller highlight.
    background : float
        Brightness between the beads, in [0, 1].
    """

    ambient: float = 0.08
    diffuse: float = 0.45
    specular: float = 0.45
    shininess: float = 30.0
    background: float = 0.04

    def __post_init__(self) -> None:
        for name in ("ambient", "diffuse", "specular", "background"):
            value = getattr(self, name)
            check_finite(name, value, "Shading")
            if value < 0:
                raise InputError(f"Shading: {name} = {value!r}: must be >= 0")
        check_positive("shininess", self.shininess, "Shading")
        if self.background > 1:
            raise InputError(f"Shading: background = {self.background!r}: must lie in [0, 1]")


def _light_vectors(angle_deg: float, azimuth_deg: float) -> tuple[NDArray[np.float64], ...]:
    """Unit vector to the lamp and half-vector, in (x right, y down, z towards the camera)."""
    a, b = math.radians(angle_deg), math.radians(azimuth_deg)
    light = np.array([math.sin(a) * math.cos(b), -math.sin(a) * math.sin(b), math.cos(a)])
    half = light + np.array([0.0, 0.0, 1.0])
    half /= np.linalg.norm(half)
    return light, half


def _as_generator(rng: np.random.Generator | int | None) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(0 if rng is None else rng)


def _check_shape(shape: Any, name: str = "shape") -> tuple[int, int]:
    try:
        rows, cols = (int(v) for v in shape)
        ok = rows > 0 and cols > 0 and (rows, cols) == tuple(shape)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise InputError(f"{name} = {shape!r}: expected (rows, cols), two positive integers, px")
    return rows, cols


def render_frame(
    x_px: ArrayLike,
    y_px: ArrayLike,
    r_px: ArrayLike,
    shape: tuple[int, int],
    *,
    light_angle_deg: float = 30.0,
    light_azimuth_deg: float = 135.0,
    noise: float = 0.02,
    blur_px: float = 0.8,
    rng: np.random.Generator | int | None = None,
    depth_px: ArrayLike | None = None,
    period_px: float | None = None,
    shading: Shading | None = None,
) -> NDArray[np.float32]:
    """Render shaded spheres seen from the side into a grayscale frame.

    Parameters
    ----------
    x_px, y_px : array_like of float, shape (n,)
        Sphere centres, px (centre of the top-left pixel at (0, 0), y downwards).
    r_px : float or array_like of float, shape (n,)
        Sphere radii, px.
    shape : (int, int)
        Frame shape (rows, cols), px.
    light_angle_deg : float
        Angle between the lamp direction and the camera axis, degrees, in [0, 90). The specular
        highlight sits ``r sin(angle / 2)`` from the centre of each bead, towards the lamp, and
        the diffuse maximum ``r sin(angle)`` from it.
    light_azimuth_deg : float
        Direction of the lamp in the image plane, degrees counter-clockwise from +x as seen on
        screen (90 = lamp above the image, 135 = upper left).
    noise : float
        Standard deviation of additive Gaussian noise, in units of the brightness range [0, 1].
    blur_px : float
        Standard deviation of the Gaussian blur (optics), px; 0 for none.
    rng : numpy.random.Generator or int or None
        Source of the noise; an int seeds a new generator; None is the same as 0, so that a
        call is reproducible.
    depth_px : array_like of float, shape (n,), optional
        Position of each centre along the camera axis, px, positive towards the camera (default
        0: all beads touch the window). Where spheres overlap in the image the surface nearest
        to the camera is shown (depth buffer; beads are drawn back to front so that the
        anti-aliased edges blend over what lies behind), and the order of the beads does not
        matter.
    period_px : float, optional
        When given, x is periodic with this period and beads crossing the left or right edge are
        drawn on both sides (the synthetic experiment uses the frame width).
    shading : Shading, optional
        Brightness constants (default :class:`Shading()`).

    Returns
    -------
    ndarray of float32, shape (rows, cols)
        Brightness in [0, 1]: dark background between beads, bright shaded beads.

    Examples
    --------
    >>> img = render_frame([20.0, 50.0], [20.0, 22.0], [15.0, 15.0], (40, 70), noise=0.0)
    >>> img.shape, img.dtype
    ((40, 70), dtype('float32'))
    >>> bool(img[20, 20] > 0.5 > img[2, 2])      # bright bead, dark background
    True
    """
    x = np.atleast_1d(np.asarray(x_px, dtype=np.float64)).ravel()
    y = np.atleast_1d(np.asarray(y_px, dtype=np.float64)).ravel()
    r = np.broadcast_to(np.asarray(r_px, dtype=np.float64), x.shape).copy()
    if y.shape != x.shape:
        raise InputError(f"y_px has {y.size} values but x_px has {x.size}: expected one per bead")
    depth = (
        np.zeros_like(x)
        if depth_px is None
        else np.broadcast_to(np.asarray(depth_px, dtype=np.float64), x.shape).copy()
    )
    for name, arr in (("x_px", x), ("y_px", y), ("r_px", r), ("depth_px", depth)):
        check_finite(name, arr, "render_frame")
    if r.size and not np.all(r > 0):
        raise InputError(f"render_frame: r_px: every radius must be positive (min {r.min():g} px)")
    rows, cols = _check_shape(shape)
    check_finite("light_angle_deg", light_angle_deg, "render_frame")
    if not 0.0 <= light_angle_deg < 90.0:
        raise InputError(
            f"render_frame: light_angle_deg = {light_angle_deg!r}: must lie in [0, 90) degrees"
        )
    check_finite("light_azimuth_deg", light_azimuth_deg, "render_frame")
    for name, value in (("noise", noise), ("blur_px", blur_px)):
        check_finite(name, value, "render_frame")
        if value < 0:
            raise InputError(f"render_frame: {name} = {value!r}: must be >= 0")
    shading = Shading() if shading is None else shading
    if period_px is not None:
        period = check_positive("period_px", period_px, "render_frame")
        copies = [(x, y, r, depth)]
        for shift in (-period, period):
            xs = x + shift
            near = (xs + r + 1.0 >= -0.5) & (xs - r - 1.0 <= cols - 0.5)
            copies.append((xs[near], y[near], r[near], depth[near]))
        x, y, r, depth = (np.concatenate(c) for c in zip(*copies, strict=True))
    # back to front (ties by position), so anti-aliased edges blend over what lies behind
    # them and the image does not depend on the order of the beads
    order = np.lexsort((y, x, depth))
    x, y, r, depth = x[order], y[order], r[order], depth[order]
    light, half = _light_vectors(light_angle_deg, light_azimuth_deg)
    img = render_kernel(
        x, y, r, depth, rows, cols, light, half, shading.ambient, shading.diffuse,
        shading.specular, shading.shininess, shading.background,
    )
    if blur_px > 0:
        img = ndimage.gaussian_filter(img, blur_px, mode="nearest")
    if noise > 0:
        img = img + noise * _as_generator(rng).standard_normal(img.shape, dtype=np.float32)
    img = np.clip(img, 0.0, 1.0)
    img[img < 1e-30] = 0.0  # below float32's range: avoid an underflow in the cast
    return img.astype(np.float32)


# ============================================================================================
# Velocity profile
# ============================================================================================


@dataclass(frozen=True)
class BoundaryLayerProfile:
    """The paper's velocity profile with faster-sheared boundary layers at both plates.

    Between the boundary layers (``layer_mm <= z_mm <= bed_height_mm - layer_mm``) the profile is
    the paper's exponential fit (Eq. 1),

    .. math:: u(z) = U \\left(u_0 e^{-\\zeta/\\lambda} + c\\right), \\qquad
              \\zeta = \\frac{z - d}{H - 2 d} \\in [0, 1],

    with ``U = u_scale_mm_s``, ``d = layer_mm`` and ``H = bed_height_mm``. In each boundary layer
    the velocity is linear, from ``u_bottom_mm_s`` at the bottom plate (``z = 0``) and
    ``u_top_mm_s`` at the top plate (``z = H``) to the central profile, so ``u`` is continuous
    and the shear rate in the layers is much higher than in the bulk (paper, Figs. 3a and 4a).

    Parameters
    ----------
    bed_height_mm : float
        Distance between the plates, mm.
    layer_mm : float
        Thickness of each boundary layer, mm (the paper: about ``d_L`` = 6 mm).
    u_scale_mm_s : float
        Velocity scale ``U``, mm/s (the paper: 5.5 mm/s, so that ``u(zeta = 0) = U (u0 + c)``).
    u0, lam, c : float
        Dimensionless fit parameters (the paper: 0.866, 0.205, 0.134).
    u_bottom_mm_s : float
        Velocity of the beads touching the bottom plate, mm/s.
    u_top_mm_s : float
        Velocity at the top plate, mm/s.

    Examples
    --------
    >>> prof = BoundaryLayerProfile(bed_height_mm=40.0, layer_mm=6.0)
    >>> [round(float(v), 3) for v in prof([0.0, 6.0, 34.0, 40.0])]
    [22.0, 5.5, 0.773, 0.0]
    """

    bed_height_mm: float = 40.0
    layer_mm: float = 6.0
    u_scale_mm_s: float = 5.5
    u0: float = 0.866
    lam: float = 0.205
    c: float = 0.134
    u_bottom_mm_s: float = 22.0
    u_top_mm_s: float = 0.0

    def __post_init__(self) -> None:
        where = "BoundaryLayerProfile"
        check_positive("bed_height_mm", self.bed_height_mm, where)
        check_positive("lam", self.lam, where)
        for name in ("layer_mm", "u_scale_mm_s", "u0", "c", "u_bottom_mm_s", "u_top_mm_s"):
            check_finite(name, getattr(self, name), where)
        if not 0 <= self.layer_mm < self.bed_height_mm / 2:
            raise InputError(
                f"{where}: layer_mm = {self.layer_mm!r}: must lie in [0, bed_height_mm / 2) "
                f"= [0, {self.bed_height_mm / 2:g}) mm"
            )

    def central(self, zeta: ArrayLike) -> NDArray[np.float64]:
        """Dimensionless central profile ``u0 exp(-zeta / lam) + c`` (Eq. 1 of the paper)."""
        return self.u0 * np.exp(-np.asarray(zeta, dtype=float) / self.lam) + self.c

    def __call__(self, z_mm: ArrayLike) -> NDArray[np.float64]:
        """Velocity ``u(z)``, mm/s, at height ``z_mm`` above the bottom plate, mm."""
        z = np.asarray(z_mm, dtype=float)
        d, h = self.layer_mm, self.bed_height_mm
        zeta = np.clip((z - d) / (h - 2 * d), 0.0, 1.0)
        u = self.u_scale_mm_s * self.central(zeta)
        if d > 0:
            u_lo = self.u_scale_mm_s * float(self.central(0.0))
            u_hi = self.u_scale_mm_s * float(self.central(1.0))
            below = np.clip(z / d, 0.0, 1.0)
            above = np.clip((h - z) / d, 0.0, 1.0)
            u = np.where(z < d, self.u_bottom_mm_s + (u_lo - self.u_bottom_mm_s) * below, u)
            u = np.where(z > h - d, self.u_top_mm_s + (u_hi - self.u_top_mm_s) * above, u)
        return u


# ============================================================================================
# Synthetic experiment
# ============================================================================================


@dataclass(frozen=True, repr=False)
class BeadPositions:
    """Bead centres over a set of frames (ground truth, no rendering).

    Attributes
    ----------
    frames : ndarray of int64, shape (nf,)
        Frame numbers.
    x_px, y_px : ndarray of float64, shape (nf, n)
        Centres, px (x wrapped into ``[0, period)``; y downwards).
    r_px : ndarray of float64, shape (n,)
        Radii, px.
    size : ndarray of str, shape (n,)
        ``"S"`` or ``"L"``.
    particle : ndarray of int64, shape (n,)
        Identity of each bead (its column in ``x_px``).
    """

    frames: NDArray[np.int64]
    x_px: NDArray[np.float64]
    y_px: NDArray[np.float64]
    r_px: NDArray[np.float64]
    size: NDArray[np.str_]
    particle: NDArray[np.int64]

    def to_frame(self) -> pd.DataFrame:
        """Long table ``frame, x_px, y_px, size, particle`` (one row per bead and frame)."""
        nf, n = self.x_px.shape
        return pd.DataFrame(
            {
                "frame": np.repeat(self.frames, n).astype(np.int64),
                "x_px": self.x_px.ravel(),
                "y_px": self.y_px.ravel(),
                "size": np.tile(self.size, nf).astype(object),
                "particle": np.tile(self.particle, nf).astype(np.int64),
            }
        )

    def __repr__(self) -> str:
        nf, n = self.x_px.shape
        n_small = int(np.sum(self.size == "S"))
        return f"BeadPositions(frames={nf}, beads={n} ({n_small} S, {n - n_small} L))"


def _check_frames(frames: Any, what: str) -> NDArray[np.int64]:
    if isinstance(frames, int | np.integer):
        arr = np.array([int(frames)], dtype=np.int64)
    elif isinstance(frames, slice):
        if frames.stop is None:
            raise InputError(f"{what}: a slice of frames needs an end, e.g. frames=slice(0, 100)")
        arr = np.arange(frames.start or 0, frames.stop, frames.step or 1, dtype=np.int64)
    else:
        raw = np.asarray(list(frames) if isinstance(frames, Iterable) else frames)
        if raw.size and not np.issubdtype(raw.dtype, np.integer):
            raise InputError(f"{what}: frames = {frames!r}: expected frame numbers (ints)")
        arr = raw.astype(np.int64).ravel()
    if arr.size and arr.min() < 0:
        raise InputError(f"{what}: frame {int(arr.min())}: frame numbers must be >= 0")
    return arr


Composition = Literal["mixed", "layered"]
#: Dynamics of the synthetic packing (see :class:`SyntheticExperiment`).
Dynamics = Literal["rows", "push"]
#: Default area fraction of each dynamics (dimensionless).
DEFAULT_AREA_FRACTION = {"push": 0.78, "rows": 0.55}
#: State of the dynamics: x_px, y_px (one per bead) and the drift compensation (one per bin).
_State = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]


#: Sinusoids in each bead's x fluctuation and in each vertical gap of the "rows" dynamics.
_ROW_MODES = 6
_GAP_MODES = 3
_ROW_OMEGA = (0.04, 0.25)
_ROW_TEMPERATURE_FLOOR = 0.1
_GAP_PERIODS = (100.0, 600.0)  # frames


@dataclass(eq=False)
class _Rows:
    """State of the "rows" dynamics (all lengths px, frequencies rad/frame)."""

    d_row: NDArray[np.float64]  # diameter of the beads of each row, bottom row first
    gap_total: float  # vertical room shared by the gaps
    row_of: NDArray[np.int64]  # row of each bead
    x0: NDArray[np.float64]  # x of each bead at frame 0, before the fluctuation
    a: NDArray[np.float64]  # (n, modes) amplitudes of the x fluctuation
    omega: NDArray[np.float64]
    phase: NDArray[np.float64]
    b: NDArray[np.float64]  # (rows + 1, gap modes) weights of the gap modulation
    big_omega: NDArray[np.float64]
    big_phase: NDArray[np.float64]
    disp: dict[int, NDArray[np.float64]]  # cached row displacements per block


@dataclass(eq=False, repr=False)
class SyntheticExperiment(FrameSource):
    """A sheared bidisperse packing at the wall, filmed from the side.

    The beads are discs in the image plane (they all touch the window), between the bottom plate
    (image bottom edge, moving towards +x) and the top plate (image top edge), periodic in x with
    the frame width. Beads never pass through one another and keep their identity
    (``particle``). Two dynamics:

    ``dynamics="rows"`` (default): a sheared packing that cannot jam, whose velocity statistics
    are known exactly. The beads form horizontal rows, each of one size (as many small rows as
    give the small beads ``small_area_share`` of the area; random order for ``"mixed"`` with a
    small row at the top plate, large rows at the bottom for ``"layered"``), ``row_gap`` of a
    diameter apart within a row, stacked so that neighbouring rows never overlap whatever their
    relative x. Each row moves rigidly along x with ``u`` at its current height, each bead adds a
    bounded sum of six sinusoids (amplitude below ``fluctuation`` times half the gap, so
    neighbours never touch; largest where the shear rate is largest, a granular temperature)
    and the vertical room left between the rows breathes (:meth:`row_heights_px`,
    ``breathing``), so the rows wander over the whole bed. At every height the displacement per
    frame is therefore symmetric about ``u(z)``: its mean, median and mode are ``u(z)``. Frames
    are computed in closed form (the row displacement is a trapezoidal sum over frames).

    ``dynamics="push"``: a dense random packing made by inflating randomly placed discs while
    removing overlaps (Jacobi push-apart) until ``area_fraction`` is reached with no overlap
    above ``overlap_tol_px``. Each following frame

    1. advects every bead along x by ``u(z) * px_per_mm / fps`` px, with ``z`` the height of its
       centre above the bottom plate, less a compensation of the momentum the contacts carry
       between heights (see :meth:`step`), so the mean displacement at height ``z`` is ``u(z)``;
    2. removes overlaps by pairwise push-apart (each pair shares the correction in inverse
       proportion to the disc areas, so x momentum is conserved), up to ``relax_iterations``
       passes or until no overlap exceeds ``overlap_tol_px``, with hard walls at both plates.

    The beads rearrange as they shear, with skewed velocity distributions (a tail of fast
    jumps: the mean follows ``u(z)``, the most likely velocity lies below it in the shear band).
    ``warmup_frames`` steps are run before frame 0, so frame 0 is already sheared.

    Either way the trajectory depends only on the parameters (``seed`` places the beads); the
    state is checkpointed every ``checkpoint_every`` frames so any frame is reproduced exactly
    whether it is asked for in order, alone, or in another process, with memory that grows only
    by one checkpoint per ``checkpoint_every`` frames. Frames are rendered on demand by
    :func:`render_frame` with noise seeded by ``(seed, frame)``.

    Parameters
    ----------
    n_frames : int
        Number of frames of the frame source (``len``); ``positions`` and ``truth`` accept any
        frame number >= 0.
    shape : (int, int)
        Frame shape (rows, cols), px; the plates are ``rows`` px apart.
    px_per_mm : float
        Image scale, px/mm.
    fps : float
        Frame rate, 1/s.
    d_small_mm, d_large_mm : float
        Bead diameters, mm (the paper: 3 and 6 mm).
    composition : {"mixed", "layered"}
        Random mixture, or small beads above large beads (the paper's initial state).
    small_area_share : float
        Share of the bead area taken by small beads, in [0, 1] (0.5: equal volumes, as in the
        paper's 2 kg + 2 kg).
    area_fraction : float, optional
        Fraction of the image covered by beads: in (0, 0.82] for ``"push"`` (default 0.78), in
        (0, :attr:`max_row_area_fraction`] for ``"rows"`` (default 0.55).
    dynamics : {"rows", "push"}
        The dynamics, see above.
    row_gap : float
        ``"rows"``: gap between neighbouring beads of a row, in diameters, in (0, 1].
    fluctuation : float
        ``"rows"``: largest x fluctuation of a bead, in half gaps, in [0, 1).
    breathing : float
        ``"rows"``: log-amplitude of the modulation of the vertical gaps between rows, in
        [0, 20]; 0 keeps the rows at fixed heights.
    velocity : callable, optional
        ``u(z_mm) -> u_mm_s``, vectorised over a NumPy array of heights above the bottom plate
        (mm), returning velocities along +x (mm/s). Default: :class:`BoundaryLayerProfile` with
        the paper's fit, ``bed_height_mm = rows / px_per_mm``, ``layer_mm = d_large_mm`` and the
        beads at the bottom plate at 22 mm/s (``"rows"``) or 11 mm/s (``"push"``). Use a
        picklable callable (a module-level function or a dataclass, not a lambda) to send the
        experiment to other processes.
    light_angle_deg, light_azimuth_deg, noise, blur_px, shading
        Rendering, see :func:`render_frame`.
    seed : int
        Seed of the initial packing and of the image noise.
    relax_iterations : int
        ``"push"``: largest number of push-apart passes per frame (likewise
        ``overlap_tol_px``, ``warmup_frames``, ``drift_frames``, ``compensation_limit_px``).
    overlap_tol_px : float, optional
        Overlap allowed at the end of a frame, px (default 1 % of the small radius).
    warmup_frames : int
        Shearing steps run before frame 0.
    drift_frames : int
        Time constant of the momentum-exchange compensation, frames.
    compensation_limit_px : float
        The compensation never exceeds ``max(|u|, compensation_limit_px)``, px/frame.
    checkpoint_every : int
        Frames between two stored states.
    name : str, optional
        Name of the frame source (default ``"synthetic(seed=K)"``).

    Examples
    --------
    >>> exp = SyntheticExperiment(n_frames=3, shape=(120, 240), px_per_mm=3.0, seed=1)
    >>> len(exp), exp.shape, exp[2].dtype
    (3, (120, 240), dtype('float32'))
    >>> list(exp.truth(0).columns)
    ['frame', 'x_px', 'y_px', 'size', 'particle']
    """

    n_frames: int = 200
    shape: tuple[int, int] = (400, 1280)
    px_per_mm: float = 10.0
    fps: float = 45.0
    d_small_mm: float = 3.0
    d_large_mm: float = 6.0
    composition: Composition = "mixed"
    small_area_share: float = 0.5
    area_fraction: float | None = None
    dynamics: Dynamics = "rows"
    row_gap: float = 0.15
    fluctuation: float = 0.8
    breathing: float = 8.0
    velocity: Callable[[NDArray[np.float64]], ArrayLike] | None = None
    light_angle_deg: float = 30.0
    light_azimuth_deg: float = 135.0
    noise: float = 0.02
    blur_px: float = 0.8
    shading: Shading | None = None
    seed: int = 0
    relax_iterations: int = 100
    overlap_tol_px: float | None = None
    warmup_frames: int = 100
    drift_frames: int = 20
    compensation_limit_px: float = 0.2
    checkpoint_every: int = 250
    name: str = ""
    _r: NDArray[np.float64] = field(init=False, repr=False)
    _size: NDArray[np.str_] = field(init=False, repr=False)
    _checkpoints: dict[int, _State] = field(init=False, repr=False)
    _chunks: dict[int, tuple[NDArray[np.float64], NDArray[np.float64], list[Any]]] = field(
        init=False, repr=False
    )
    _rows: _Rows | None = field(init=False, repr=False)

    # ---------------------------------------------------------------- validation and set-up
    def __post_init__(self) -> None:
        where = "SyntheticExperiment"
        if not isinstance(self.n_frames, int | np.integer) or self.n_frames < 1:
            raise InputError(f"{where}: n_frames = {self.n_frames!r}: expected an int >= 1")
        self.n_frames = int(self.n_frames)
        self.shape = _check_shape(self.shape, f"{where}: shape")
        self.px_per_mm = check_positive("px_per_mm", self.px_per_mm, where)
        self.fps = check_positive("fps", self.fps, where)
        self.d_small_mm = check_positive("d_small_mm", self.d_small_mm, where)
        self.d_large_mm = check_positive("d_large_mm", self.d_large_mm, where)
        if self.d_large_mm < self.d_small_mm:
            raise InputError(
                f"{where}: d_large_mm = {self.d_large_mm:g} mm is smaller than d_small_mm = "
                f"{self.d_small_mm:g} mm"
            )
        rows, cols = self.shape
        if self.d_large_px > min(rows, cols) / 2:
            raise InputError(
                f"{where}: d_large_mm = {self.d_large_mm:g} mm is {self.d_large_px:g} px at "
                f"px_per_mm = {self.px_per_mm:g}; it must fit at least twice in the frame "
                f"{rows} x {cols} px"
            )
        if self.composition not in ("mixed", "layered"):
            raise InputError(
                f"{where}: composition = {self.composition!r}: expected 'mixed' or 'layered'"
            )
        check_finite("small_area_share", self.small_area_share, where)
        if not 0.0 <= self.small_area_share <= 1.0:
            raise InputError(
                f"{where}: small_area_share = {self.small_area_share!r}: must lie in [0, 1]"
            )
        if self.dynamics not in ("rows", "push"):
            raise InputError(
                f"{where}: dynamics = {self.dynamics!r}: expected 'rows' or 'push'"
            )
        check_finite("row_gap", self.row_gap, where)
        if not 0.0 < self.row_gap <= 1.0:
            raise InputError(f"{where}: row_gap = {self.row_gap!r}: must lie in (0, 1]")
        check_finite("fluctuation", self.fluctuation, where)
        if not 0.0 <= self.fluctuation < 1.0:
            raise InputError(f"{where}: fluctuation = {self.fluctuation!r}: must lie in [0, 1)")
        check_finite("breathing", self.breathing, where)
        if not 0.0 <= self.breathing <= 20.0:
            raise InputError(f"{where}: breathing = {self.breathing!r}: must lie in [0, 20]")
        if self.area_fraction is None:
            self.area_fraction = DEFAULT_AREA_FRACTION[self.dynamics]
        check_finite("area_fraction", self.area_fraction, where)
        if self.dynamics == "push" and not 0.0 < self.area_fraction <= 0.82:
            raise InputError(
                f"{where}: area_fraction = {self.area_fraction!r}: must lie in (0, 0.82] "
                "(denser bidisperse disc packings jam)"
            )
        rows_max = self.max_row_area_fraction
        if self.dynamics == "rows" and not 0.0 < self.area_fraction <= rows_max:
            raise InputError(
                f"{where}: area_fraction = {self.area_fraction!r}: must lie in "
                f"(0, {rows_max:.3f}] for dynamics = 'rows' with row_gap = {self.row_gap:g} "
                "(rows that slide past each other cannot interlock; 5 % of the height is "
                "kept for the gaps between rows)"
            )
        if self.velocity is None:
            # "push" cannot shear a thin strong layer at the plate (it flows like a plug there),
            # so it keeps the gentler layer it was validated with
            self.velocity = BoundaryLayerProfile(
                bed_height_mm=rows / self.px_per_mm, layer_mm=self.d_large_mm,
                u_bottom_mm_s=22.0 if self.dynamics == "rows" else 11.0,
            )
        elif not callable(self.velocity):
            raise InputError(f"{where}: velocity = {self.velocity!r}: expected u(z_mm) -> mm/s")
        for name in ("light_angle_deg", "light_azimuth_deg", "noise", "blur_px"):
            check_finite(name, getattr(self, name), where)
        if not 0.0 <= self.light_angle_deg < 90.0:
            raise InputError(
                f"{where}: light_angle_deg = {self.light_angle_deg!r}: must lie in [0, 90)"
            )
        if self.noise < 0 or self.blur_px < 0:
            raise InputError(f"{where}: noise and blur_px must be >= 0")
        if not isinstance(self.seed, int | np.integer) or self.seed < 0:
            raise InputError(f"{where}: seed = {self.seed!r}: expected an int >= 0")
        for name in ("relax_iterations", "checkpoint_every", "drift_frames"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or value < 1:
                raise InputError(f"{where}: {name} = {value!r}: expected an int >= 1")
        if not isinstance(self.warmup_frames, int | np.integer) or self.warmup_frames < 0:
            raise InputError(
                f"{where}: warmup_frames = {self.warmup_frames!r}: expected an int >= 0"
            )
        check_finite("compensation_limit_px", self.compensation_limit_px, where)
        if self.compensation_limit_px < 0:
            raise InputError(
                f"{where}: compensation_limit_px = {self.compensation_limit_px!r}: must be >= 0"
            )
        if self.overlap_tol_px is None:
            self.overlap_tol_px = 0.01 * self.d_small_px / 2
        check_positive("overlap_tol_px", self.overlap_tol_px, where)
        if not self.name:
            self.name = f"synthetic(seed={self.seed})"
        self._checkpoints = {}
        self._chunks = {}
        self._rows = None
        self._r = np.empty(0)
        self._size = np.empty(0, dtype="<U1")

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_chunks"] = {}  # recomputed from the checkpoints
        return state

    # ---------------------------------------------------------------- FrameSource interface
    def __len__(self) -> int:
        return self.n_frames

    def _read(self, k: int) -> NDArray[np.float32]:
        return self.render(k)

    # ---------------------------------------------------------------- derived quantities
    @property
    def d_small_px(self) -> float:
        """Small diameter, px."""
        return self.d_small_mm * self.px_per_mm

    @property
    def d_large_px(self) -> float:
        """Large diameter, px."""
        return self.d_large_mm * self.px_per_mm

    @property
    def bottom_row_px(self) -> float:
        """Position of the bottom plate, px (the bottom edge of the image)."""
        return self.shape[0] - 0.5

    @property
    def max_row_area_fraction(self) -> float:
        """Largest ``area_fraction`` of the ``"rows"`` dynamics (dimensionless).

        Discs in a row of pitch ``d (1 + row_gap)`` cover ``pi / (4 (1 + row_gap))`` of the row's
        band; at most 95 % of the height between the plates is given to the bands.
        """
        return 0.95 * math.pi / (4 * (1 + self.row_gap))

    @property
    def period_px(self) -> float:
        """Period of the packing along x, px (the frame width)."""
        return float(self.shape[1])

    @property
    def r_px(self) -> NDArray[np.float64]:
        """Radius of each bead, px (index = particle)."""
        self._ensure_packed()
        return self._r

    @property
    def sizes(self) -> NDArray[np.str_]:
        """Size label ``"S"``/``"L"`` of each bead (index = particle)."""
        self._ensure_packed()
        return self._size

    def u_px_per_frame(self, y_px: ArrayLike) -> NDArray[np.float64]:
        """Advection of a bead centred at ``y_px`` (px) during one frame, px/frame."""
        z_mm = (self.bottom_row_px - np.asarray(y_px, dtype=float)) / self.px_per_mm
        assert self.velocity is not None
        u = np.asarray(self.velocity(z_mm), dtype=float)
        if u.shape != z_mm.shape or not np.all(np.isfinite(u)):
            raise InputError(
                f"{self.name}: velocity(z_mm) must return finite velocities (mm/s), one per "
                f"height; got shape {u.shape} for {z_mm.shape} heights"
            )
        return u * self.px_per_mm / self.fps

    def metadata(self) -> dict[str, Any]:
        """The ``attrs["shearseg"]`` block of the truth and features tables."""
        return {
            "frame_shape": list(self.shape),
            "fps": self.fps,
            "px_per_mm": self.px_per_mm,
            "d_small_px": self.d_small_px,
            "d_large_px": self.d_large_px,
            "source": self.name,
            "bottom_row_px": self.bottom_row_px,
        }

    # ---------------------------------------------------------------- dynamics
    def _walls(self) -> tuple[float, float]:
        return -0.5, self.shape[0] - 0.5

    def _drift_bins(self) -> NDArray[np.float64]:
        """Centres of the height bins of the drift compensation, px (half a small diameter)."""
        y_min, y_max = self._walls()
        n = max(4, int(round((y_max - y_min) / (self.d_small_px / 2))))
        edges = np.linspace(y_min, y_max, n + 1)
        return 0.5 * (edges[1:] + edges[:-1])

    def _ensure_packed(self) -> None:
        if self.dynamics == "rows":
            self._ensure_rows()
            return
        if 0 in self._checkpoints:
            return
        rows, cols = self.shape
        rng = np.random.default_rng([int(self.seed), 0])
        r_s, r_l = self.d_small_px / 2, self.d_large_px / 2
        assert self.area_fraction is not None
        area = self.area_fraction * rows * cols
        n_s = int(round(area * self.small_area_share / (math.pi * r_s**2)))
        n_l = int(round(area * (1 - self.small_area_share) / (math.pi * r_l**2)))
        if n_s + n_l == 0:
            raise InputError(f"{self.name}: area_fraction {self.area_fraction:g} gives no bead")
        r = np.concatenate([np.full(n_s, r_s), np.full(n_l, r_l)])
        size = np.array(["S"] * n_s + ["L"] * n_l, dtype="<U1")
        y_min, y_max = self._walls()
        x = rng.uniform(0.0, cols, r.size)
        if self.composition == "mixed":
            y = rng.uniform(y_min, y_max, r.size)
        else:  # small above large: split the height in proportion to the areas
            split = y_max - (1 - self.small_area_share) * (y_max - y_min)
            y = np.concatenate(
                [rng.uniform(y_min, split, n_s), rng.uniform(split, y_max, n_l)]
            )
        tol = float(self.overlap_tol_px)  # type: ignore[arg-type]
        period = float(cols)
        for scale in np.linspace(0.5, 1.0, 101):  # inflate while removing overlaps
            x, y, _ = push_apart_kernel(x, y, r * scale, period, y_min, y_max, 10, 0.0)
        worst = math.inf
        for _ in range(400):
            x, y, worst = push_apart_kernel(x, y, r, period, y_min, y_max, 50, tol)
            if worst <= tol:
                break
        if worst > tol:  # pragma: no cover - only for extreme parameters
            raise InputError(
                f"{self.name}: could not pack {r.size} beads at area_fraction "
                f"{self.area_fraction:g} without overlaps (largest {worst:.3g} px); "
                "lower area_fraction"
            )
        self._r, self._size = r, size
        state = (x, y, np.zeros(self._drift_bins().size))
        for _ in range(int(self.warmup_frames)):  # shear in: frame 0 is a steady state
            state = self.step(state)
        self._checkpoints[0] = state

    def step(self, state: _State) -> _State:
        """Advance the state ``(x_px, y_px, drift)`` by one frame.

        Each bead is advected by ``u(z) - drift(z)`` (px/frame), then overlaps are removed. The
        push-apart exchanges x momentum between neighbours, which on its own would smooth the
        profile (like a viscosity: beads below the exponential's curvature are dragged
        forwards); ``drift`` is the running mean of that exchange in height bins of half a small
        diameter (exponential average over ``drift_frames``), subtracted so that the mean
        displacement per frame at height ``z`` is the prescribed ``u(z)``. The compensation is at
        most ``max(|u(z)|, 0.1 px/frame)``, so a bed too confined to shear (very thin between
        the plates, or too dense) flows more like a plug instead of being driven backwards.
        """
        x_px, y_px, drift = state
        y_min, y_max = self._walls()
        bins = self._drift_bins()
        u = self.u_px_per_frame(y_px)
        # the compensation is bounded by max(|u|, 0.1 px/frame): in a jammed bed it cannot make
        # the packing shear, and must not drive it backwards trying
        bound = np.maximum(np.abs(u), float(self.compensation_limit_px))
        push = np.clip(u - np.interp(y_px, bins, drift), u - bound, u + bound)
        x = np.mod(x_px + push, self.period_px)
        x[x >= self.period_px] = 0.0
        x, y, _ = push_apart_kernel(
            x, y_px, self._r, self.period_px, y_min, y_max,
            int(self.relax_iterations), float(self.overlap_tol_px),  # type: ignore[arg-type]
        )
        dx = x - x_px
        dx -= self.period_px * np.round(dx / self.period_px)
        exchange = dx - push  # displacement given by the contacts, px
        # bin the exchange with the linear-interpolation weights np.interp applies above
        lo = np.clip(np.searchsorted(bins, y_px, side="right") - 1, 0, bins.size - 1)
        hi = np.minimum(lo + 1, bins.size - 1)
        span = np.where(hi > lo, bins[hi] - bins[lo], 1.0)
        w_hi = np.clip(np.where(hi > lo, (y_px - bins[lo]) / span, 0.0), 0.0, 1.0)
        num = np.bincount(lo, (1 - w_hi) * exchange, bins.size)
        num += np.bincount(hi, w_hi * exchange, bins.size)
        den = np.bincount(lo, 1 - w_hi, bins.size) + np.bincount(hi, w_hi, bins.size)
        beta = 1.0 / float(self.drift_frames)
        seen = den > 0.5  # bins with about one bead or more
        new_drift = drift.copy()
        new_drift[seen] = (1 - beta) * drift[seen] + beta * num[seen] / den[seen]
        return x, y, new_drift

    # ---------------------------------------------------------------- dynamics "rows"
    def _ensure_rows(self) -> None:
        """Build the rows of the ``"rows"`` dynamics (sizes, heights, fluctuation modes)."""
        if self._rows is not None:
            return
        rows_px, _ = self.shape
        rng = np.random.default_rng([int(self.seed), 2])
        d_s, d_l = self.d_small_px, self.d_large_px
        height = float(rows_px)  # between the plates, px
        assert self.area_fraction is not None
        target = self.area_fraction * (1 + self.row_gap) / (math.pi / 4) * height
        limit = 0.95 * height
        share = self.small_area_share
        # as many rows of each size as give the small beads `share` of the area (a row's area is
        # about proportional to its height); large rows at the bottom plate for "layered" (the
        # paper's initial state), in random order for "mixed"
        n_l = int(round((1 - share) * target / d_l))
        n_s = int(round((target - n_l * d_l) / d_s))
        while n_l * d_l + n_s * d_s > limit and n_s > 0:
            n_s -= 1
        while n_l * d_l + n_s * d_s > limit and n_l > 0:
            n_l -= 1
        d_rows = [d_l] * n_l + [d_s] * n_s
        if self.composition == "mixed":
            d_rows = [d_rows[i] for i in rng.permutation(len(d_rows))]
            if n_s and d_rows[-1] != d_s:
                # a small row at the top plate (as in the segregated state): a single large
                # row there would keep every bead centre d_L/2 below the plate, and the top of
                # the data is where measure_profile places the top plate
                top = max(i for i, d in enumerate(d_rows) if d == d_s)
                d_rows[top], d_rows[-1] = d_rows[-1], d_rows[top]
        if not d_rows:
            raise InputError(f"{self.name}: area_fraction {self.area_fraction:g} gives no row")
        d_row = np.array(d_rows)
        n_rows = d_row.size
        gap_total = height - float(d_row.sum())  # vertical room shared by the n_rows + 1 gaps
        per_row = np.maximum(1, np.floor(self.period_px / (d_row * (1 + self.row_gap))))
        per_row = per_row.astype(np.int64)
        pitch = self.period_px / per_row
        x_gap = pitch - d_row
        if np.any(x_gap <= 0):  # pragma: no cover - a row of one bead wider than the frame
            raise InputError(f"{self.name}: a bead is wider than the frame")
        # granular temperature: fluctuations largest where the shear rate is (rows at their mean
        # heights, equal gaps)
        z_mean = np.cumsum(d_row) - d_row / 2 + gap_total / (n_rows + 1) * np.arange(1, n_rows + 1)
        dz = np.minimum(d_row / 2, 0.5 * self.px_per_mm)
        rate = np.abs(self.u_px_per_frame(self.bottom_row_px - (z_mean + dz))
                      - self.u_px_per_frame(self.bottom_row_px - (z_mean - dz))) / (2 * dz)
        floor = _ROW_TEMPERATURE_FLOOR
        weight = floor + (1 - floor) * (rate / rate.max() if rate.max() > 0 else np.ones(n_rows))
        amplitude = self.fluctuation * x_gap / 2 * weight  # px; |xi_i - xi_j| < x_gap
        row_of = np.repeat(np.arange(n_rows), per_row)
        n = row_of.size
        offset = rng.uniform(0.0, 1.0, n_rows) * pitch
        index = np.concatenate([np.arange(k) for k in per_row])
        x0 = offset[row_of] + index * pitch[row_of]
        modes = _ROW_MODES
        a = rng.uniform(0.5, 1.0, (n, modes))
        a /= a.sum(axis=1, keepdims=True)
        a *= amplitude[row_of, None]
        omega = rng.uniform(*_ROW_OMEGA, (n, modes))  # rad/frame
        phase = rng.uniform(0.0, 2 * math.pi, (n, modes))
        b = rng.uniform(0.5, 1.0, (n_rows + 1, _GAP_MODES))
        b /= b.sum(axis=1, keepdims=True)
        big_omega = 2 * math.pi / rng.uniform(*_GAP_PERIODS, (n_rows + 1, _GAP_MODES))
        big_phase = rng.uniform(0.0, 2 * math.pi, (n_rows + 1, _GAP_MODES))
        self._rows = _Rows(
            d_row=d_row, gap_total=gap_total, row_of=row_of, x0=x0, a=a, omega=omega,
            phase=phase, b=b, big_omega=big_omega, big_phase=big_phase, disp={},
        )
        self._r = d_row[row_of] / 2
        self._size = np.where(d_row[row_of] == d_s, "S", "L").astype("<U1")
        if d_s == d_l:
            self._size[:] = "S"

    def row_heights_px(self, frames: ArrayLike) -> NDArray[np.float64]:
        """Height of each row's centres above the bottom plate, px, shape (frames, rows).

        ``"rows"`` dynamics only. The vertical room left between the rows (and the plates) is
        shared by the ``rows + 1`` gaps in proportions ``exp(breathing s_j(t))`` (``s_j`` a sum of
        slow sinusoids in [-1, 1]), so every gap stays positive: rows never touch, yet each row
        wanders over a range of heights.
        """
        self._ensure_rows()
        rw = self._rows
        assert rw is not None
        f = np.asarray(frames, dtype=float)[:, None, None]
        s = np.sum(rw.b * np.sin(rw.big_omega * f + rw.big_phase), axis=2)  # (nf, rows + 1)
        w = np.exp(self.breathing * s)
        gaps = rw.gap_total * w / w.sum(axis=1, keepdims=True)
        return np.cumsum(gaps[:, :-1], axis=1) + np.cumsum(rw.d_row) - rw.d_row / 2

    def _row_displacement(self, c: int) -> NDArray[np.float64]:
        """Rigid x displacement of each row at frames ``c K .. (c + 1) K`` (K+1, rows), px.

        The row moves with ``u`` at its current height; the displacement is the trapezoidal sum
        of ``u`` over the frames, computed block by block (K = ``checkpoint_every``) from frame
        0, so it is the same however the frames are asked for.
        """
        rw = self._rows
        assert rw is not None
        k = int(self.checkpoint_every)
        if c in rw.disp:
            return rw.disp[c]
        start = 0.0 if c == 0 else self._row_displacement(c - 1)[-1]
        frames = np.arange(c * k, (c + 1) * k + 1)
        u = self.u_px_per_frame(self.bottom_row_px - self.row_heights_px(frames))
        steps = 0.5 * (u[:-1] + u[1:])
        disp = np.concatenate([np.zeros((1, u.shape[1])), np.cumsum(steps, axis=0)]) + start
        rw.disp[c] = disp
        return disp

    def _row_positions(
        self, frames: NDArray[np.int64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        rw = self._rows
        assert rw is not None
        k = int(self.checkpoint_every)
        disp = np.empty((frames.size, rw.d_row.size))
        for c in np.unique(frames // k):
            sel = np.flatnonzero(frames // k == c)
            disp[sel] = self._row_displacement(int(c))[frames[sel] - c * k]
        f = frames.astype(float)[:, None, None]
        xi = np.sum(rw.a * np.sin(rw.omega * f + rw.phase), axis=2)  # (nf, n)
        x = np.mod(rw.x0 + disp[:, rw.row_of] + xi, self.period_px)
        x[x >= self.period_px] = 0.0
        z = self.row_heights_px(frames)[:, rw.row_of]
        return x, self.bottom_row_px - z

    def _chunk(self, c: int, upto: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Positions of frames ``c*K .. c*K + upto`` (K = checkpoint_every, upto < K).

        Returns arrays of shape (K, n) of which the first ``upto + 1`` rows are filled. Chunks
        are filled only as far as asked; a complete chunk stores the next checkpoint.
        """
        self._ensure_packed()
        k = int(self.checkpoint_every)
        if c not in self._chunks:
            start = max(i for i in self._checkpoints if i <= c)
            for cc in range(start, c):  # missing checkpoints before chunk c
                self._fill(cc, k - 1)
                self._chunks.pop(cc, None)
        return self._fill(c, upto)

    def _fill(self, c: int, upto: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        k = int(self.checkpoint_every)
        if c not in self._chunks:
            x, y, drift = self._checkpoints[c]
            xs, ys = np.empty((k, x.size)), np.empty((k, x.size))
            xs[0], ys[0] = x, y
            if len(self._chunks) >= 4:  # a small cache of recent chunks
                self._chunks.pop(next(iter(self._chunks)))
            self._chunks[c] = (xs, ys, [0, drift])
        xs, ys, last = self._chunks[c]
        while last[0] < upto or (upto == k - 1 and c + 1 not in self._checkpoints):
            state = self.step((xs[last[0]], ys[last[0]], last[1]))
            if last[0] == k - 1:
                self._checkpoints[c + 1] = state
                break
            last[0] += 1
            xs[last[0]], ys[last[0]], last[1] = state
        return xs, ys

    def positions(self, frames: Any = None) -> BeadPositions:
        """Bead centres at the given frames (no rendering).

        Parameters
        ----------
        frames : int, slice, or sequence of int, optional
            Frame numbers >= 0 (default: ``range(n_frames)``).

        Returns
        -------
        BeadPositions
        """
        frames = _check_frames(range(self.n_frames) if frames is None else frames, self.name)
        self._ensure_packed()
        if self.dynamics == "rows":
            x, y = self._row_positions(frames)
            return BeadPositions(
                frames=frames, x_px=x, y_px=y, r_px=self._r.copy(), size=self._size.copy(),
                particle=np.arange(self._r.size, dtype=np.int64),
            )
        n = self._r.size
        x = np.empty((frames.size, n))
        y = np.empty((frames.size, n))
        k = int(self.checkpoint_every)
        for c in np.unique(frames // k):
            sel = np.flatnonzero(frames // k == c)
            xs, ys = self._chunk(int(c), int(frames[sel].max() - c * k))
            x[sel] = xs[frames[sel] - c * k]
            y[sel] = ys[frames[sel] - c * k]
        return BeadPositions(
            frames=frames, x_px=x, y_px=y, r_px=self._r.copy(), size=self._size.copy(),
            particle=np.arange(n, dtype=np.int64),
        )

    def truth(self, frames: Any = None) -> pd.DataFrame:
        """Ground truth ``frame, x_px, y_px, size, particle`` at the given frames.

        ``x_px`` lies in ``[0, period_px)``: a bead crossing the left/right edge of the image is
        drawn on both sides and listed once. ``df.attrs["shearseg"]`` holds :meth:`metadata`.
        """
        df = self.positions(frames).to_frame()
        df.attrs["shearseg"] = self.metadata()
        return df

    # ---------------------------------------------------------------- rendering
    def render(self, frame: int) -> NDArray[np.float32]:
        """Render frame number ``frame`` (>= 0), float32 grayscale in [0, 1]."""
        pos = self.positions(int(frame))
        return render_frame(
            pos.x_px[0], pos.y_px[0], pos.r_px, self.shape,
            light_angle_deg=self.light_angle_deg, light_azimuth_deg=self.light_azimuth_deg,
            noise=self.noise, blur_px=self.blur_px,
            rng=np.random.default_rng([int(self.seed), 1, int(frame)]),
            period_px=self.period_px, shading=self.shading,
        )

    # ---------------------------------------------------------------- reporting
    def achieved_area_fraction(self) -> float:
        """Fraction of the image area covered by the beads (dimensionless)."""
        rows, cols = self.shape
        return float(np.sum(math.pi * self.r_px**2) / (rows * cols))

    def report(self) -> str:
        """A few readable lines describing the experiment."""
        rows, cols = self.shape
        n_s = int(np.sum(self.sizes == "S"))
        n_l = self.sizes.size - n_s
        y = np.array([self.bottom_row_px - self.d_small_px / 2, rows / 2, self.d_small_px / 2])
        u = self.u_px_per_frame(y)
        return "\n".join(
            [
                f"SyntheticExperiment {self.name!r}: {self.n_frames} frames of {rows} x {cols} px "
                f"at {self.px_per_mm:g} px/mm, {self.fps:g} frames/s",
                f"  beads: {n_s} small (d = {self.d_small_mm:g} mm = {self.d_small_px:g} px), "
                f"{n_l} large (d = {self.d_large_mm:g} mm = {self.d_large_px:g} px), "
                f"{self.composition}, area fraction {self.achieved_area_fraction():.3f}",
                f"  dynamics {self.dynamics!r}; advection: {u[0]:.2f} px/frame at the bottom "
                f"plate, {u[1]:.2f} mid-height, {u[2]:.2f} at the top",
                f"  lighting: {self.light_angle_deg:g} deg from the camera axis, azimuth "
                f"{self.light_azimuth_deg:g} deg; noise {self.noise:g}; blur {self.blur_px:g} px",
            ]
        )

    def __repr__(self) -> str:
        rows, cols = self.shape
        return (
            f"SyntheticExperiment(n_frames={self.n_frames}, shape=({rows}, {cols}), "
            f"px_per_mm={self.px_per_mm:g}, fps={self.fps:g}, d_small_mm={self.d_small_mm:g}, "
            f"d_large_mm={self.d_large_mm:g}, composition={self.composition!r}, "
            f"dynamics={self.dynamics!r}, seed={self.seed})"
        )


# ============================================================================================
# Export
# ============================================================================================


@dataclass(frozen=True, repr=False)
class SynthExport:
    """What :func:`export_experiment` wrote.

    Attributes
    ----------
    outdir : Path
        The output folder.
    frames : list of Path
        One PNG per frame, in order.
    truth : Path
        ``truth.csv`` with ``frame, x_px, y_px, size, particle``.
    description : Path
        ``synth.json``: the parameters of the experiment and the table metadata.
    n_beads : int
        Number of beads.
    """

    outdir: Path
    frames: list[Path]
    truth: Path
    description: Path
    n_beads: int

    def report(self) -> str:
        """One readable line."""
        return (
            f"{len(self.frames)} frames and {self.truth.name} ({self.n_beads} beads per frame) "
            f"written to {self.outdir}"
        )

    def summary(self) -> dict[str, Any]:
        """A JSON-ready summary (what ``shearseg synth frames`` prints)."""
        return {
            "outdir": str(self.outdir),
            "frames": len(self.frames),
            "beads": self.n_beads,
            "truth": str(self.truth),
            "description": str(self.description),
        }

    __repr__ = report


def export_experiment(
    exp: SyntheticExperiment, outdir: Any, *, bit_depth: int = 8, overwrite: bool = False,
    progress: bool = True,
) -> SynthExport:
    """Write the frames of ``exp`` as PNG, ``truth.csv`` and ``synth.json`` into ``outdir``.

    Every file is written atomically; frames are named ``frame_NNNNNN.png`` after their frame
    number, so ``open_frames(outdir)`` reads them back with the same ``frame_index`` as the truth.

    Parameters
    ----------
    exp : SyntheticExperiment
        The experiment (all its ``n_frames`` frames are written).
    outdir : path
        Output folder.
    bit_depth : {8, 16}
        PNG sample depth.
    overwrite : bool
        Replace the image files of an earlier run in ``outdir`` (otherwise refused).
    progress : bool
        Progress bar on stderr.

    Returns
    -------
    SynthExport
    """
    import json

    from .._io import write_table, write_text
    from .io import write_frames

    out = Path(outdir)
    files = write_frames(exp, out, bit_depth=bit_depth, overwrite=overwrite, progress=progress)
    truth_path = write_table(exp.truth(), out / "truth.csv")
    velocity = exp.velocity
    description = {
        "generator": "shearseg.imaging.synth.SyntheticExperiment",
        "n_frames": exp.n_frames,
        "shape": list(exp.shape),
        "px_per_mm": exp.px_per_mm,
        "fps": exp.fps,
        "d_small_mm": exp.d_small_mm,
        "d_large_mm": exp.d_large_mm,
        "composition": exp.composition,
        "dynamics": exp.dynamics,
        "small_area_share": exp.small_area_share,
        "area_fraction": exp.achieved_area_fraction(),
        "velocity": repr(velocity),
        "light_angle_deg": exp.light_angle_deg,
        "light_azimuth_deg": exp.light_azimuth_deg,
        "noise": exp.noise,
        "blur_px": exp.blur_px,
        "seed": exp.seed,
        "bit_depth": bit_depth,
        "n_small": int(np.sum(exp.sizes == "S")),
        "n_large": int(np.sum(exp.sizes == "L")),
        "shearseg": exp.metadata(),
    }
    desc_path = write_text(out / "synth.json", json.dumps(description, indent=2) + "\n")
    return SynthExport(out, files, truth_path, desc_path, int(exp.sizes.size))
