r"""Two-size particle detection: matched filtering, screening and sub-pixel refinement.

The paper finds "the center of each particle by convolution with a circular kernel chosen to match
either :math:`d_S` or :math:`d_L`", twice, "and then screen[s] for mis-detections and
double-detections". This module does exactly that, in pixels:

1. **Matched filter.** Each frame is correlated (FFT, precomputed kernel spectra for the frame
   shape) with one circular *edge* kernel per diameter,

   .. math:: K_d(\rho) \propto \frac{r - \rho}{\sigma}\, e^{-(\rho - r)^2 / 2\sigma^2},
             \qquad r = d/2,

   made zero-mean and of unit norm on the band :math:`|\rho - r| \le 4\sigma`. It is positive
   just inside the rim and negative just outside, so it responds to a bright disc of diameter
   ``d`` on a darker surround and not to uniform brightness. Because it looks at the rim and not at
   the face, the off-centre specular highlight and the shading of a sphere do not pull the peak
   (a ring centred on the true rim is a maximum for any distribution of rim contrast). Outside
   the frame the image is padded with its dark gap level, so beads touching an edge keep a rim.
   By default (``binning=2`` for beads of 16 px and more) this search runs on the frame averaged
   over 2 x 2 px blocks, with kernels for ``d / 2``: four times fewer pixels to transform and
   scan. Everything after the search uses the full-resolution frame.
2. **Peaks.** Local maxima of each response above ``min_contrast`` (in units of the response to
   an ideal unit-contrast bead), at the nearest frame pixel; greedy non-maximum suppression at
   ``nms_factor * d`` per size, so touching beads (centres ``d`` apart) are both kept and one
   bead never yields two peaks.
3. **Screening.** Each candidate is scored by the normalised matched-filter peak: the geometric
   mean of the Pearson correlations (each in [-1, 1], negative ones counted as 0) of the image
   patch with the ring kernel and with a face-versus-surround template. Candidates below
   ``min_score`` are dropped. Large beads are accepted first; a small candidate whose centre lies
   inside an accepted large bead (a highlight or a part of its face) is rejected.
4. **Sub-pixel centre.** A three-point Gaussian (log-parabola) fit to the response along x and
   y around the peak, then Newton steps on the continuous ring kernel in the full-resolution
   frame until a step is shorter than 0.02 px (``_detect_kernels``: exact gradient and Hessian,
   tabulated on a 0.1 px grid of sub-pixel shifts). Like the response, this looks at the rim
   only, so it carries no lighting bias.

Pixel convention (scikit-image/trackpy): the centre of the top-left pixel is ``(0, 0)``; ``x_px``
grows to the right along columns, ``y_px`` downwards along rows. Input units are pixels and
frames.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import os
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
import scipy.fft as sfft
from numpy.typing import ArrayLike, NDArray

from .._io import atomic_path
from ..errors import InputError, check_positive
from ._detect_kernels import (
    WeightTable,
    compact_weight_table,
    greedy_nms_numba,
    local_maxima_numba,
    patch_ncc_numba,
    refine_table_numba,
    ring_weight_table,
)

#: Sub-pixel grid (px) of the tabulated Newton step (see ``_detect_kernels.ring_weight_table``).
_GRID_STEP = 0.1
#: The Newton refinement of a centre stops after a step shorter than this, px.
_REFINE_TOL_PX = 0.02

__all__ = [
    "FEATURE_COLUMNS",
    "Detector",
    "DetectionResult",
    "DetectionScore",
    "detect_frames",
    "detect_to_file",
    "evaluate_detection",
    "parse_frames",
    "ring_kernel",
]

log = logging.getLogger("shearseg.detect")

#: Columns of a features table, in order (see docs/architecture.md, "Table schemas").
FEATURE_COLUMNS = ("frame", "x_px", "y_px", "size", "score", "r_px")

OnError = Literal["raise", "skip"]


# --- the kernel --------------------------------------------------------------------------------


def ring_kernel(d_px: float, sigma_px: float, supersample: int = 4) -> NDArray[np.float64]:
    r"""The circular edge kernel matched to beads of diameter ``d_px``.

    Parameters
    ----------
    d_px : float
        Bead diameter, px.
    sigma_px : float
        Width of the rim band, px (about the blur of a bead edge).
    supersample : int
        Sub-samples per pixel and axis used to average the kernel over each pixel.

    Returns
    -------
    ndarray, shape (2 h + 1, 2 h + 1)
        Kernel centred on the middle pixel, zero mean and unit Euclidean norm on the disc of radius
        ``d_px / 2 + 4 sigma_px`` (zero outside it); ``h = ceil(d_px / 2 + 4 sigma_px)``.

    Examples
    --------
    >>> k = ring_kernel(30.0, 1.5)
    >>> k.shape, round(float(k.sum()), 12), round(float((k**2).sum()), 12)
    ((43, 43), 0.0, 1.0)
    >>> bool(k[21, 21 + 14] > 0 > k[21, 21 + 16])   # positive inside the rim, negative outside
    True
    """
    r = 0.5 * d_px
    rmax = r + 4.0 * sigma_px
    h = int(math.ceil(rmax))
    s = supersample
    sub = (np.arange(s) + 0.5) / s - 0.5
    ax = (np.arange(-h, h + 1)[:, None] + sub[None, :]).ravel()
    rho = np.hypot(ax[:, None], ax[None, :])
    u = (rho - r) / sigma_px
    k = -u * np.exp(-0.5 * np.minimum(u * u, 200.0))  # (no underflow far from the rim)
    k = k.reshape(2 * h + 1, s, 2 * h + 1, s).mean(axis=(1, 3))
    centre = np.hypot(*np.meshgrid(np.arange(-h, h + 1), np.arange(-h, h + 1), indexing="ij"))
    support = np.abs(centre - r) <= 4.0 * sigma_px
    k = np.where(support, k - k[support].mean(), 0.0)
    return k / np.sqrt((k**2).sum())


def _disc(d_px: float, h: int, supersample: int = 4) -> NDArray[np.float64]:
    """Unit-contrast disc of diameter ``d_px`` (pixel-averaged) on a (2h+1)^2 grid."""
    s = supersample
    sub = (np.arange(s) + 0.5) / s - 0.5
    ax = (np.arange(-h, h + 1)[:, None] + sub[None, :]).ravel()
    inside = np.hypot(ax[:, None], ax[None, :]) <= 0.5 * d_px
    return inside.reshape(2 * h + 1, s, 2 * h + 1, s).mean(axis=(1, 3))


def _disc_template(d_px: float, sigma_px: float) -> NDArray[np.float64]:
    """Face-versus-surround template: +1 on the face (rho < r - 1), -1 on the band just outside
    the rim (r + 0.5 < rho < r + 4 sigma), each part normalised to unit total weight."""
    r = 0.5 * d_px
    outer = r + max(4.0 * sigma_px, 1.5)
    h = int(math.ceil(outer))
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    rho = np.hypot(yy, xx)
    face = rho < r - 1.0
    ring = (rho > r + 0.5) & (rho < outer)
    return face / face.sum() - ring / ring.sum()


# --- the detector ------------------------------------------------------------------------------


@dataclass
class _SizeFilter:
    label: str
    d_px: float
    spectrum: NDArray[np.float32]  # of the search kernel, on the search grid's FFT shape
    ideal: float  # response of the search kernel to an ideal unit-contrast bead
    dy: NDArray[np.int64]
    dx: NDArray[np.int64]
    kval: NDArray[np.float64]
    disc_dy: NDArray[np.int64]
    disc_dx: NDArray[np.int64]
    disc_val: NDArray[np.float64]
    table: WeightTable  # the Newton step's weights


class Detector:
    """Matched-filter detector of beads of two diameters in frames of one shape.

    Build it once per frame shape (the kernel spectra are precomputed) and call :meth:`detect` on
    each frame. It is picklable, so it can be shipped to Dask workers.

    Parameters
    ----------
    d_small_px, d_large_px : float
        Diameters of the small and large beads, px (``d_small_px < d_large_px``).
    shape : (int, int)
        Frame shape ``(rows, cols)``, px.
    sigma_px : float, optional
        Width of the rim band of the kernels, px (default 0.5: narrower bands see less of the
        shaded face and of the neighbours' rims, hence less lighting bias).
    min_score : float
        Smallest accepted normalised matched-filter peak (in [0, 1]; default 0.25).
    min_contrast : float
        Candidates are local maxima whose response exceeds this fraction of the response to an
        ideal bead of unit contrast (frames are in [0, 1]).
    nms_factor : float
        Two detections of one size are never closer than ``nms_factor * d``, px.
    inside_factor : float
        A small candidate whose centre is closer than ``inside_factor * d_large_px / 2`` to an
        accepted large bead is rejected.
    refine : {"ring", "peak"}
        Sub-pixel refinement: Newton steps on the ring (default) or only the three-point fit
        of the response (faster; about 0.05 px worse at ``binning=1``, and ``binning`` times
        coarser otherwise).
    refine_steps : int
        Most Newton steps on the full-resolution frame, each from the weights tabulated at the
        nearest 0.1 px shift; a centre stops after a step shorter than 0.02 px (most take two
        or three steps; default at most 4).
    binning : int, optional
        The matched filter and the search for candidates run on the frame averaged over blocks
        of ``binning x binning`` px (the *search grid*), with kernels for ``d / binning``:
        ``binning**2`` times fewer pixels to transform and scan. Candidates are then screened,
        scored and refined on the full-resolution frame, so the centres are as accurate
        (docs/detection.md compares both). Default 2 when the small beads are at least 16 px
        across, else 1 (full resolution); the small beads must be at least 4 px across on the
        search grid.

    Examples
    --------
    >>> import numpy as np
    >>> yy, xx = np.mgrid[0:120, 0:200]
    >>> frame = np.zeros((120, 200), np.float32)
    >>> frame[np.hypot(xx - 50.3, yy - 60.0) < 15] = 0.8     # a small bead (d = 30 px)
    >>> frame[np.hypot(xx - 130.0, yy - 58.6) < 30] = 0.8    # a large bead (d = 60 px)
    >>> det = Detector(d_small_px=30, d_large_px=60, shape=frame.shape)
    >>> f = det.detect(frame, frame_number=7)
    >>> f[["frame", "size"]].to_dict("list")
    {'frame': [7, 7], 'size': ['L', 'S']}
    >>> bool(np.all(np.hypot(f.x_px - [130.0, 50.3], f.y_px - [58.6, 60.0]) < 0.2))  # px
    True
    """

    def __init__(
        self,
        d_small_px: float,
        d_large_px: float,
        shape: tuple[int, int],
        *,
        sigma_px: float | None = None,
        min_score: float = 0.25,
        min_contrast: float = 0.05,
        nms_factor: float = 0.6,
        inside_factor: float = 1.0,
        refine: Literal["ring", "peak"] = "ring",
        refine_steps: int = 4,
        binning: int | None = None,
    ) -> None:
        d_s = check_positive("d_small_px", d_small_px)
        d_l = check_positive("d_large_px", d_large_px)
        if not d_s < d_l:
            raise InputError(
                f"d_small_px = {d_s:g} and d_large_px = {d_l:g}: the small diameter must be "
                "smaller than the large one (px)"
            )
        if d_s < 4:
            raise InputError(f"d_small_px = {d_s:g}: beads must be at least 4 px across")
        try:
            rows, cols = (int(v) for v in shape)
        except (TypeError, ValueError) as exc:
            raise InputError(f"shape = {shape!r}: expected (rows, cols) in px") from exc
        if rows < 1 or cols < 1:
            raise InputError(f"shape = {shape!r}: expected positive (rows, cols) in px")
        if d_l > min(rows, cols):
            raise InputError(
                f"d_large_px = {d_l:g} does not fit the frame of {rows} x {cols} px "
                "(rows x cols): the large diameter must not exceed the smaller frame side"
            )
        self.d_small_px = d_s
        self.d_large_px = d_l
        self.shape = (rows, cols)
        self.sigma_px = (
            0.5 if sigma_px is None else check_positive("sigma_px", sigma_px)
        )
        self.min_score = float(min_score)
        self.min_contrast = check_positive("min_contrast", min_contrast)
        self.nms_factor = check_positive("nms_factor", nms_factor)
        self.inside_factor = check_positive("inside_factor", inside_factor)
        if refine not in ("ring", "peak"):
            raise InputError(f"refine = {refine!r}: expected 'ring' or 'peak'")
        self.refine = refine
        if binning is None:
            binning = 2 if d_s >= 16 else 1
        if isinstance(binning, bool) or not isinstance(binning, int | np.integer) \
                or binning < 1:
            raise InputError(f"binning = {binning!r}: expected an integer >= 1")
        if d_s / binning < 4:
            raise InputError(
                f"binning = {binning}: the small beads ({d_s:g} px) would be "
                f"{d_s / binning:g} px across on the search grid; at least 4 px are needed"
            )
        if rows < binning or cols < binning:
            raise InputError(f"binning = {binning}: larger than the frame {rows} x {cols} px")
        self.binning = int(binning)
        if isinstance(refine_steps, bool) or not isinstance(refine_steps, int | np.integer) \
                or refine_steps < 1:
            raise InputError(f"refine_steps = {refine_steps!r}: expected an integer >= 1")
        self.refine_steps = int(refine_steps)
        self._build()

    # Pickling: send parameters only; workers rebuild the spectra (cheap) instead of shipping MBs.
    def __getstate__(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self._params()}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._build()

    @staticmethod
    def _params() -> tuple[str, ...]:
        return ("d_small_px", "d_large_px", "shape", "sigma_px", "min_score", "min_contrast",
                "nms_factor", "inside_factor", "refine", "refine_steps", "binning")

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={getattr(self, k)!r}" for k in self._params())
        return f"Detector({args})"

    def _build(self) -> None:
        b = self.binning
        # width of the continuous ring used for refinement: the kernel's band, pixel-averaged
        self._sigma_k = math.sqrt(self.sigma_px**2 + 1.0 / 12.0)
        diam = {"S": self.d_small_px, "L": self.d_large_px}
        kernels = {s: ring_kernel(d, self.sigma_px) for s, d in diam.items()}
        search = kernels if b == 1 else {s: ring_kernel(d / b, self.sigma_px)
                                         for s, d in diam.items()}
        # the search grid: whole blocks of b x b px (a last partial row/column of blocks is left
        # out of the search, not of the scoring and refinement)
        rows, cols = self.shape[0] // b, self.shape[1] // b
        self.search_shape = (rows, cols)
        # circular correlation: a margin of one kernel radius (shared by both sides) suffices
        self._pad = max(k.shape[0] // 2 for k in search.values()) + 1
        P = sfft.next_fast_len(rows + self._pad, real=True)
        Q = sfft.next_fast_len(cols + self._pad, real=True)
        self._fft_shape = (P, Q)
        self._filters: dict[str, _SizeFilter] = {}
        for label, k in kernels.items():
            d_px = diam[label]
            ks = search[label]
            h = ks.shape[0] // 2
            big = np.zeros((P, Q))
            big[:2 * h + 1, :2 * h + 1] = ks
            big = np.roll(big, (-h, -h), axis=(0, 1))  # kernel centre at index (0, 0)
            # correlation = convolution with the flipped kernel = the kernel (it is symmetric,
            # so its spectrum is real)
            ideal = float((ks * _disc(d_px / b, h)).sum())
            # responses come out in units of the ideal bead's response
            spec = (sfft.rfft2(big, workers=1).real / ideal).astype(np.float32)
            h = k.shape[0] // 2
            nz = np.nonzero(k)
            table = compact_weight_table(
                *ring_weight_table(0.5 * d_px, self._sigma_k, _GRID_STEP), self.shape[1])
            disc = _disc_template(d_px, self.sigma_px)
            dz = np.nonzero(disc)
            hd = disc.shape[0] // 2
            self._filters[label] = _SizeFilter(
                label=label, d_px=d_px, spectrum=spec, ideal=ideal,
                dy=(nz[0] - h).astype(np.int64), dx=(nz[1] - h).astype(np.int64),
                kval=k[nz].astype(np.float64),
                disc_dy=(dz[0] - hd).astype(np.int64), disc_dx=(dz[1] - hd).astype(np.int64),
                disc_val=disc[dz].astype(np.float64),
                table=table,
            )

    # -- public ---------------------------------------------------------------------------------

    def responses(self, frame: ArrayLike) -> dict[str, NDArray[np.float32]]:
        """Matched-filter responses of ``frame`` for both sizes, in units of an ideal bead.

        Returns
        -------
        dict
            ``{"S": R_S, "L": R_L}``, arrays of the search grid's shape (``search_shape``: the
            frame shape divided by ``binning``); 1.0 is the response at the centre of an ideal
            bead of unit contrast (a sharp disc of value 1 on 0). Pixel ``(i, j)`` of the grid
            is centred on the frame's ``(b i + (b - 1) / 2, b j + (b - 1) / 2)``, ``b = binning``.
        """
        img = self._check_frame(frame, None)
        return self._responses(img)

    def detect(self, frame: ArrayLike, frame_number: int = 0) -> pd.DataFrame:
        """Detect the beads of both sizes in one frame.

        Parameters
        ----------
        frame : array_like, shape ``self.shape``
            Grey-level frame, values in [0, 1] (any real dtype).
        frame_number : int
            Written to the ``frame`` column.

        Returns
        -------
        DataFrame
            Features table: ``frame`` (int64), ``x_px``, ``y_px`` (float64, px), ``size``
            (``"S"``/``"L"``), ``score`` (normalised matched-filter peak, in [-1, 1]) and ``r_px``
            (nominal radius, px); large beads first, each size by decreasing score.

        Raises
        ------
        InputError
            The frame has the wrong shape, non-finite values, or is blank (constant).
        """
        arrays = self.detect_arrays(frame, frame_number)
        return _arrays_to_frame([arrays])

    def detect_arrays(self, frame: ArrayLike, frame_number: int = 0) -> dict[str, NDArray]:
        """Like :meth:`detect` but returns a dict of column arrays (no DataFrame overhead)."""
        img = self._check_frame(frame, frame_number)
        resp = self._responses(img)
        out: dict[str, list[NDArray]] = {"x_px": [], "y_px": [], "score": [], "size": []}
        large = self._find(resp["L"], img, self._filters["L"], None)
        small = self._find(resp["S"], img, self._filters["S"], large)
        for label, (x, y, s) in (("L", large), ("S", small)):
            out["x_px"].append(x)
            out["y_px"].append(y)
            out["score"].append(s)
            out["size"].append(np.full(x.shape, label, dtype=object))
        n = sum(len(a) for a in out["x_px"])
        res = {k: np.concatenate(v) for k, v in out.items()}
        res["frame"] = np.full(n, int(frame_number), np.int64)
        res["r_px"] = np.where(res["size"] == "L", 0.5 * self.d_large_px, 0.5 * self.d_small_px)
        return res

    # -- internals ------------------------------------------------------------------------------

    def _check_frame(self, frame: ArrayLike, frame_number: int | None) -> NDArray[np.float32]:
        where = "frame" if frame_number is None else f"frame {frame_number}"
        img = np.asarray(frame)
        if img.ndim != 2:
            raise InputError(f"{where}: expected a 2-D grey-level image, got shape {img.shape}")
        if img.shape != self.shape:
            raise InputError(
                f"{where}: shape {img.shape} differs from the detector's {self.shape} (rows, cols)"
            )
        if not np.issubdtype(img.dtype, np.number) or np.issubdtype(img.dtype, np.complexfloating):
            raise InputError(f"{where}: expected real grey levels, got dtype {img.dtype}")
        img = img.astype(np.float32, copy=False)
        lo, hi = float(img.min()), float(img.max())
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise InputError(f"{where}: contains NaN or infinite grey levels")
        if hi - lo <= 1e-6:
            raise InputError(
                f"{where}: blank frame (every pixel = {lo:g}); no particles can be detected"
            )
        return img

    def _responses(self, img: NDArray[np.float32]) -> dict[str, NDArray[np.float32]]:
        b = self.binning
        rows, cols = self.search_shape
        if b > 1:
            img = _bin(img, b, rows, cols)
        # outside the frame: the dark gap level, so beads touching the frame edge keep a rim
        step = max(4 // b, 1)
        sub = img[::step, ::step].ravel()
        fill = np.float32(np.partition(sub, sub.size // 20)[sub.size // 20])
        # the kernels have zero sum, so subtracting ``fill`` changes no response and makes the
        # margin zero: the 2-D transforms skip its rows (the margin after the frame wraps
        # around to before it, so one kernel radius of margin serves both sides)
        P, Q = self._fft_shape
        spec = sfft.fft(sfft.rfft(img - fill, n=Q, axis=1, workers=1), n=P, axis=0,
                        workers=1, overwrite_x=True)
        out = {}
        for label, f in self._filters.items():
            y = sfft.ifft(spec * f.spectrum, axis=0, workers=1, overwrite_x=True)[:rows]
            out[label] = sfft.irfft(y, n=Q, axis=1, workers=1)[:, :cols]
        return out

    def _find(
        self,
        resp: NDArray[np.float32],
        img: NDArray[np.float32],
        f: _SizeFilter,
        large: tuple[NDArray, NDArray, NDArray] | None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        iy, ix = local_maxima_numba(resp, self.min_contrast, 1)
        empty = np.empty(0)
        if iy.size == 0:
            return empty, empty, empty
        b = self.binning
        seed: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        if b > 1:
            # the peak on the search grid, in frame pixels; scored at the nearest frame pixel
            sy, sx = _refine(resp, iy, ix)
            sy = b * sy + 0.5 * (b - 1)
            sx = b * sx + 0.5 * (b - 1)
            iy = np.clip(np.floor(sy + 0.5), 0, self.shape[0] - 1).astype(np.int64)
            ix = np.clip(np.floor(sx + 0.5), 0, self.shape[1] - 1).astype(np.int64)
            seed = (sy, sx)
        if large is not None and large[0].size:
            # screening: reject small candidates whose centre lies inside an accepted large bead
            lim = (self.inside_factor * 0.5 * self.d_large_px) ** 2
            lx, ly = large[0], large[1]
            keep = np.ones(iy.size, bool)
            for j in range(0, iy.size, 4096):  # bounded memory for the distance block
                d2 = ((ix[j:j + 4096, None] - lx[None, :]) ** 2
                      + (iy[j:j + 4096, None] - ly[None, :]) ** 2)
                keep[j:j + 4096] = d2.min(axis=1) >= lim
            iy, ix = iy[keep], ix[keep]
            if seed is not None:
                seed = (seed[0][keep], seed[1][keep])
        score = self._score(img, iy, ix, f, self.min_score)
        ok = score >= self.min_score
        keep = np.flatnonzero(ok)
        keep = keep[greedy_nms_numba(iy[keep].astype(float), ix[keep].astype(float),
                                     score[keep], self.nms_factor * f.d_px)]
        iy, ix, score = iy[keep], ix[keep], score[keep]
        y, x = _refine(resp, iy, ix) if seed is None else (seed[0][keep], seed[1][keep])
        if self.refine == "ring" and y.size:
            y1, x1 = y.copy(), x.copy()
            todo = np.arange(y.size)
            for _ in range(self.refine_steps):  # until converged: most beads take 2-3 steps
                ny, nx = refine_table_numba(img, y1[todo], x1[todo], *f.table, _GRID_STEP, 0.5)
                step = np.hypot(ny - y1[todo], nx - x1[todo])
                y1[todo], x1[todo] = ny, nx
                todo = todo[step > _REFINE_TOL_PX]
                if not todo.size:
                    break
            moved = np.hypot(y1 - y, x1 - x) <= 1.5  # a wild step keeps the peak estimate
            y = np.where(moved, y1, y)
            x = np.where(moved, x1, x)
        order = np.argsort(-score, kind="mergesort")
        return x[order], y[order], score[order]


    @staticmethod
    def _score(img: NDArray[np.float32], iy: NDArray[np.int64], ix: NDArray[np.int64],
               f: _SizeFilter, min_score: float | None = None) -> NDArray[np.float64]:
        """Normalised matched-filter peak: geometric mean of the rim and face correlations.

        With ``min_score``, the face correlation is only computed where the rim correlation
        alone allows the score to reach it (``ring >= min_score**2``, as ``face <= 1``); the
        others score 0.
        """
        ring = np.clip(patch_ncc_numba(img, iy, ix, f.dy, f.dx, f.kval), 0.0, None)
        todo = np.ones(ring.shape, bool) if min_score is None else ring >= min_score**2
        face = np.zeros(ring.shape)
        face[todo] = patch_ncc_numba(img, iy[todo], ix[todo], f.disc_dy, f.disc_dx,
                                     f.disc_val)
        return np.sqrt(ring * np.clip(face, 0.0, None))


def _bin(img: NDArray[np.float32], b: int, rows: int, cols: int) -> NDArray[np.float32]:
    """Mean over blocks of ``b x b`` px of the first ``rows * b`` rows and ``cols * b`` columns.

    A sum of ``b**2`` strided views: several times faster than ``reshape(...).mean(axis)``.
    """
    acc = np.zeros((rows, cols), np.float32)
    for i in range(b):
        for j in range(b):
            acc += img[i:rows * b:b, j:cols * b:b]
    acc *= np.float32(1.0 / (b * b))
    return acc


def _refine(
    resp: NDArray[np.float32], iy: NDArray[np.int64], ix: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sub-pixel peak positions by a 3-point Gaussian fit along each axis (parabola fallback)."""
    rows, cols = resp.shape
    iy_c = np.clip(iy, 1, rows - 2)
    ix_c = np.clip(ix, 1, cols - 2)
    c = resp[iy_c, ix_c].astype(float)

    def offset(m: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
        with np.errstate(divide="ignore", invalid="ignore"):
            pos = (m > 0) & (c > 0) & (p > 0)
            lm = np.log(np.where(pos, m, 1.0))
            lc = np.log(np.where(pos, c, 1.0))
            lp = np.log(np.where(pos, p, 1.0))
            den_g = lm - 2 * lc + lp
            den_p = m - 2 * c + p
            off = np.where(pos, 0.5 * (lm - lp) / np.where(den_g < 0, den_g, -1.0),
                           0.5 * (m - p) / np.where(den_p < 0, den_p, -1.0))
        return np.clip(np.nan_to_num(off), -1.0, 1.0)

    oy = offset(resp[iy_c - 1, ix_c].astype(float), resp[iy_c + 1, ix_c].astype(float))
    ox = offset(resp[iy_c, ix_c - 1].astype(float), resp[iy_c, ix_c + 1].astype(float))
    return iy_c + oy, ix_c + ox


def _arrays_to_frame(chunks: Sequence[dict[str, NDArray]]) -> pd.DataFrame:
    if chunks:
        cols = {k: np.concatenate([c[k] for c in chunks]) for k in FEATURE_COLUMNS}
    else:
        cols = {k: np.empty(0) for k in FEATURE_COLUMNS}
    return pd.DataFrame({
        "frame": cols["frame"].astype(np.int64),
        "x_px": cols["x_px"].astype(np.float64),
        "y_px": cols["y_px"].astype(np.float64),
        "size": pd.Series(cols["size"], dtype=object).astype(str),
        "score": cols["score"].astype(np.float64),
        "r_px": cols["r_px"].astype(np.float64),
    })


# --- batches of frames -------------------------------------------------------------------------


def parse_frames(spec: str | slice | Iterable[int] | None, n: int) -> list[int]:
    """Positions (0-based, in the source) selected by ``spec``.

    Parameters
    ----------
    spec : str, slice, iterable of int or None
        ``None`` for all frames, a slice, ``"A:B"`` / ``"A:B:STEP"`` / ``"A"`` (Python slice
        syntax, end excluded), or explicit positions.
    n : int
        Number of frames in the source.

    Examples
    --------
    >>> parse_frames("2:5", 10), parse_frames("-2:", 10), parse_frames(None, 3)
    ([2, 3, 4], [8, 9], [0, 1, 2])
    """
    if spec is None:
        return list(range(n))
    if isinstance(spec, slice):
        return list(range(n))[spec]
    if isinstance(spec, str):
        parts = spec.split(":")
        try:
            vals = [int(p) if p.strip() else None for p in parts]
        except ValueError as exc:
            raise InputError(f"--frames {spec!r}: expected A:B (integers, end excluded)") from exc
        if len(vals) == 1:
            if vals[0] is None:
                raise InputError(f"--frames {spec!r}: expected A:B (integers, end excluded)")
            vals = [vals[0], vals[0] + 1 if vals[0] != -1 else None]
        if len(vals) > 3:
            raise InputError(f"--frames {spec!r}: expected A:B or A:B:STEP")
        if len(vals) == 3 and vals[2] == 0:
            raise InputError(f"--frames {spec!r}: step must not be zero")
        sel = list(range(n))[slice(*vals)]
        if not sel:
            raise InputError(f"--frames {spec!r}: selects no frame of a source of {n} frames")
        return sel
    sel = [int(i) for i in spec]
    bad = [i for i in sel if not -n <= i < n]
    if bad:
        raise InputError(f"frames: position(s) {bad[:5]} outside a source of {n} frames")
    return [i % n for i in sel]


@dataclass
class DetectionResult:
    """Features found in a batch of frames, and the frames that were skipped.

    Attributes
    ----------
    features : DataFrame
        Features table (see :class:`Detector`), with ``attrs["shearseg"]`` metadata.
    skipped : DataFrame
        One row per skipped frame: ``frame`` (int64, original frame number), ``error`` (str).
    n_frames : int
        Number of frames requested.
    elapsed_s : float
        Wall time, s.
    attrs : dict
        Table metadata (``frame_shape``, ``fps``, ``px_per_mm``, diameters, ``source``).
    counts : dict, optional
        Detections per size when the features were streamed to a file (:func:`detect_to_file`).
    """

    features: pd.DataFrame
    skipped: pd.DataFrame
    n_frames: int
    elapsed_s: float = 0.0
    attrs: dict[str, Any] = field(default_factory=dict)
    counts: dict[str, int] | None = None

    @property
    def n_detected(self) -> dict[str, int]:
        """Number of detections per size (``counts`` when the features were streamed)."""
        if self.counts is not None:
            return dict(self.counts)
        vc = self.features["size"].value_counts()
        return {s: int(vc.get(s, 0)) for s in ("S", "L")}

    def summary(self) -> dict[str, Any]:
        """A JSON-ready summary (what ``shearseg detect`` prints)."""
        n_ok = self.n_frames - len(self.skipped)
        return {
            "frames": self.n_frames,
            "frames_detected": n_ok,
            "frames_skipped": len(self.skipped),
            "skipped": [{"frame": int(f), "error": e} for f, e in
                        zip(self.skipped["frame"], self.skipped["error"], strict=True)][:20],
            "features_S": self.n_detected["S"],
            "features_L": self.n_detected["L"],
            "per_frame_S": self.n_detected["S"] / max(n_ok, 1),
            "per_frame_L": self.n_detected["L"] / max(n_ok, 1),
            "frames_per_s": self.n_frames / self.elapsed_s if self.elapsed_s > 0 else None,
        }

    def report(self) -> str:
        """A readable multi-line report."""
        s = self.summary()
        lines = [
            f"Detection on {s['frames']} frame(s) of {self.attrs.get('source', '?')}: "
            f"{s['frames_detected']} detected, {s['frames_skipped']} skipped",
            f"  small (S): {s['features_S']} features ({s['per_frame_S']:.1f} per frame)",
            f"  large (L): {s['features_L']} features ({s['per_frame_L']:.1f} per frame)",
        ]
        if s["frames_per_s"]:
            lines.append(f"  speed: {s['frames_per_s']:.1f} frames/s")
        for row in s["skipped"]:
            lines.append(f"  skipped frame {row['frame']}: {row['error']}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"DetectionResult(frames={self.n_frames}, skipped={len(self.skipped)}, "
                f"S={self.n_detected['S']}, L={self.n_detected['L']})")


def _source_info(source: Any) -> tuple[int, tuple[int, int] | None, Any]:
    try:
        n = len(source)
    except TypeError as exc:
        raise InputError(
            f"source {type(source).__name__}: expected a frame source (len and indexing)"
        ) from exc
    shape = getattr(source, "shape", None)
    if shape is not None:
        shape = tuple(int(v) for v in shape)
        if len(shape) == 3:  # a numpy stack (frames, rows, cols)
            shape = shape[1:]
    index = getattr(source, "frame_index", None)
    return n, shape, index


def _iter_frames(
    source: Any,
    positions: Sequence[int],
    detector: Detector,
    on_error: OnError,
    progress: bool,
) -> Iterator[tuple[int, dict[str, NDArray] | None, str | None]]:
    """Yield ``(frame_number, arrays or None, error or None)`` for each selected position."""
    from tqdm.auto import tqdm

    index = getattr(source, "frame_index", None)
    bar = tqdm(positions, desc="detect", unit="frame", disable=not progress, leave=False)
    for pos in bar:
        number = int(index[pos]) if index is not None else int(pos)
        try:
            frame = source[pos]
            arrays = detector.detect_arrays(frame, number)
        except InputError as exc:  # FrameReadError is an InputError
            if on_error == "raise":
                raise
            log.warning("skipping frame %d: %s", number, exc)
            yield number, None, str(exc)
            continue
        yield number, arrays, None


def _prepare(
    source: Any, d_small_px: float, d_large_px: float, frames: Any, on_error: str,
    detector_kw: dict[str, Any],
) -> tuple[Detector, list[int], dict[str, Any]]:
    if on_error not in ("raise", "skip"):
        raise InputError(f"on_error = {on_error!r}: expected 'raise' or 'skip'")
    n, shape, _ = _source_info(source)
    if n == 0:
        raise InputError(f"{getattr(source, 'name', 'source')}: contains no frames")
    positions = parse_frames(frames, n)
    if shape is None:
        shape = np.asarray(source[positions[0]]).shape
    try:
        det = _detector(d_small_px, d_large_px, tuple(shape),
                        tuple(sorted(detector_kw.items())))
    except TypeError:  # an unhashable setting: built without the cache (or the error again)
        det = Detector(d_small_px, d_large_px, shape, **detector_kw)
    attrs = {
        "frame_shape": [int(shape[0]), int(shape[1])],
        "fps": getattr(source, "fps", None),
        "px_per_mm": getattr(source, "px_per_mm", None),
        "d_small_px": float(d_small_px),
        "d_large_px": float(d_large_px),
        "source": str(getattr(source, "name", type(source).__name__)),
        "detector": {k: (list(v) if isinstance(v, tuple) else v)
                     for k, v in det.__getstate__().items()},
    }
    return det, positions, attrs


@functools.lru_cache(maxsize=8)
def _detector(d_small_px: float, d_large_px: float, shape: Any,
              kw: tuple[tuple[str, Any], ...]) -> Detector:
    """One :class:`Detector` per setting and process: a chunked run calls :func:`detect_frames`
    once per chunk, and building the kernel spectra and tables (~50 ms) each time would cost
    as much as detecting a few frames. A detector is not modified once built."""
    return Detector(d_small_px, d_large_px, shape, **dict(kw))


def detect_frames(
    source: Any,
    d_small_px: float,
    d_large_px: float,
    frames: str | slice | Iterable[int] | None = None,
    on_error: OnError = "raise",
    progress: bool = True,
    **detector_kw: Any,
) -> DetectionResult:
    """Detect beads in every selected frame of ``source``, one frame in memory at a time.

    Parameters
    ----------
    source : FrameSource or sequence of 2-D arrays
        Anything with ``len`` and integer indexing returning a frame (values in [0, 1]);
        ``shape``, ``fps``, ``px_per_mm``, ``name`` and ``frame_index`` are used when present.
    d_small_px, d_large_px : float
        Bead diameters, px.
    frames : str, slice, iterable of int, optional
        Positions to process (see :func:`parse_frames`); all by default.
    on_error : {"raise", "skip"}
        On an unreadable, blank or malformed frame, raise (default) or record it in
        ``skipped`` and go on. Skips are logged and reported; frames are never lost silently.
    progress : bool
        Show a progress bar (tqdm, on stderr).
    **detector_kw
        Passed to :class:`Detector` (``sigma_px``, ``min_score``, ...).

    Returns
    -------
    DetectionResult
        Features (``frame`` is the original frame number, from ``source.frame_index`` when
        present) and skipped frames. Memory holds one frame plus the features.

    Examples
    --------
    >>> import numpy as np
    >>> yy, xx = np.mgrid[0:100, 0:160]
    >>> stack = np.zeros((3, 100, 160), np.float32)
    >>> for i in range(3):
    ...     stack[i][np.hypot(xx - 40 - 2 * i, yy - 50) < 15] = 0.9
    >>> stack[1] = 0.0                                       # a blank frame in the middle
    >>> res = detect_frames(stack, 30, 60, on_error="skip", progress=False)
    >>> res.features[["frame", "x_px", "size"]].round(1)
       frame  x_px size
    0      0  40.0    S
    1      2  44.0    S
    >>> res.skipped.frame.tolist()
    [1]
    """
    det, positions, attrs = _prepare(source, d_small_px, d_large_px, frames, on_error,
                                     detector_kw)
    t0 = time.perf_counter()
    chunks: list[dict[str, NDArray]] = []
    skipped: list[tuple[int, str]] = []
    for number, arrays, err in _iter_frames(source, positions, det, on_error, progress):
        if arrays is None:
            skipped.append((number, err or ""))
        elif len(arrays["frame"]):
            chunks.append(arrays)
    features = _arrays_to_frame(chunks)
    features.attrs["shearseg"] = attrs
    return DetectionResult(
        features=features, skipped=_skipped_frame(skipped), n_frames=len(positions),
        elapsed_s=time.perf_counter() - t0, attrs=attrs,
    )


def _skipped_frame(rows: list[tuple[int, str]]) -> pd.DataFrame:
    return pd.DataFrame({"frame": np.array([r[0] for r in rows], np.int64),
                         "error": pd.Series([r[1] for r in rows], dtype=object).astype(str)})


def detect_to_file(
    source: Any,
    out: str | os.PathLike[str],
    d_small_px: float,
    d_large_px: float,
    frames: str | slice | Iterable[int] | None = None,
    on_error: OnError = "raise",
    progress: bool = True,
    chunk_frames: int = 500,
    **detector_kw: Any,
) -> DetectionResult:
    """Like :func:`detect_frames` but streams the features to ``out`` in chunks.

    Memory stays constant whatever the number of frames: features are written every
    ``chunk_frames`` frames (Parquet row groups, or appended CSV lines) to a temporary file that
    is renamed onto ``out`` only when every frame has been processed. The returned result holds
    the skipped frames and counts; its ``features`` table is empty (read ``out``).

    Parameters
    ----------
    out : path
        ``.parquet`` or ``.csv``; ``attrs["shearseg"]`` metadata is stored in Parquet files.
    chunk_frames : int
        Frames per written chunk.

    Other parameters are those of :func:`detect_frames`.
    """
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        raise InputError(f"{out}: features file must end in .parquet or .csv")
    det, positions, attrs = _prepare(source, d_small_px, d_large_px, frames, on_error,
                                     detector_kw)
    t0 = time.perf_counter()
    skipped: list[tuple[int, str]] = []
    counts = {"S": 0, "L": 0}
    pending: list[dict[str, NDArray]] = []
    n_pending = 0

    with atomic_path(out) as tmp:
        writer: Any = None
        header = True

        def flush() -> None:
            nonlocal writer, header, pending, n_pending
            df = _arrays_to_frame(pending)
            pending, n_pending = [], 0
            if suffix == ".parquet":
                import pyarrow as pa
                import pyarrow.parquet as pq

                table = pa.Table.from_pandas(df, preserve_index=False)
                if writer is None:
                    meta = dict(table.schema.metadata or {})
                    meta[b"PANDAS_ATTRS"] = json.dumps({"shearseg": attrs}).encode()
                    schema = table.schema.with_metadata(meta)
                    writer = pq.ParquetWriter(tmp, schema)
                writer.write_table(table.cast(writer.schema))
            else:
                df.to_csv(tmp, mode="w" if header else "a", header=header, index=False)
                header = False

        try:
            for number, arrays, err in _iter_frames(source, positions, det, on_error, progress):
                if arrays is None:
                    skipped.append((number, err or ""))
                    continue
                for s in ("S", "L"):
                    counts[s] += int((arrays["size"] == s).sum())
                pending.append(arrays)
                n_pending += 1
                if n_pending >= chunk_frames:
                    flush()
            if pending or writer is None and header:
                flush()
        finally:
            if writer is not None:
                writer.close()

    features = _arrays_to_frame([])
    features.attrs["shearseg"] = attrs
    return DetectionResult(features=features, skipped=_skipped_frame(skipped),
                           n_frames=len(positions), elapsed_s=time.perf_counter() - t0,
                           attrs=attrs, counts=counts)


# --- evaluation against ground truth -----------------------------------------------------------


@dataclass
class DetectionScore:
    """Accuracy of detected features against ground truth (per size).

    Attributes
    ----------
    precision, recall : dict
        Per size (``"S"``, ``"L"``): correct / detected and correct / true, where a detection is
        correct when it is matched (one-to-one, within ``max_dist_px``) to a true bead of the same
        size.
    confusion : float
        Fraction of matched pairs whose detected size differs from the true size.
    rms_px : dict
        Per size: RMS distance between matched centres of the right size, px.
    bias_px : dict
        Per size: mean (dx, dy) detected - true over those pairs, px.
    n_true, n_detected : dict
        Counts per size.
    """

    precision: dict[str, float]
    recall: dict[str, float]
    confusion: float
    rms_px: dict[str, float]
    bias_px: dict[str, tuple[float, float]]
    n_true: dict[str, int]
    n_detected: dict[str, int]

    @property
    def f1(self) -> float:
        """F1 over both sizes (a detection counts as correct only with the right size)."""
        tp = sum(self.recall[s] * self.n_true[s] for s in "SL")
        nd = sum(self.n_detected.values())
        nt = sum(self.n_true.values())
        return float(2 * tp / (nd + nt)) if nd + nt else 1.0

    def report(self) -> str:
        """A readable table."""
        lines = ["size  n_true  n_det  precision  recall  rms_px  bias_x_px  bias_y_px"]
        for s in "SL":
            bx, by = self.bias_px[s]
            lines.append(f"{s:>4}  {self.n_true[s]:6d}  {self.n_detected[s]:5d}  "
                         f"{self.precision[s]:9.4f}  {self.recall[s]:6.4f}  "
                         f"{self.rms_px[s]:6.3f}  {bx:9.3f}  {by:9.3f}")
        lines.append(f"size confusion {100 * self.confusion:.3f} %, F1 {self.f1:.4f}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return self.report()


def evaluate_detection(
    features: pd.DataFrame,
    truth: pd.DataFrame,
    max_dist_px: float | None = None,
    period_px: float | None = None,
    margin_px: float = 0.0,
    width_px: float | None = None,
) -> DetectionScore:
    """Match detections to ground truth frame by frame and score them.

    Parameters
    ----------
    features : DataFrame
        Detected ``frame, x_px, y_px, size``.
    truth : DataFrame
        True ``frame, x_px, y_px, size`` (e.g. from :mod:`shearseg.imaging.synth`).
    max_dist_px : float, optional
        Largest centre distance of a match, px; default a sixth of the small diameter, or 5 px
        when unknown (``features.attrs`` holds ``d_small_px``).
    period_px : float, optional
        Period along x, px, for a packing periodic in x (the synthetic experiment's frame
        width): distances along x are then taken modulo the period, so a bead cut by the left or
        right edge is matched whichever side it was found on.
    margin_px : float
        True beads whose centre lies closer than this to the left or right frame edge, and
        unmatched detections there, are left out of the score (beads cut by the edge of the
        window), px. 0 scores everything.
    width_px : float, optional
        Frame width, px, needed when ``margin_px > 0``; default from ``features.attrs`` or
        ``period_px``.

    Returns
    -------
    DetectionScore

    Examples
    --------
    >>> import pandas as pd
    >>> truth = pd.DataFrame({"frame": [0, 0], "x_px": [10.0, 50.0], "y_px": [10.0, 10.0],
    ...                       "size": ["S", "L"]})
    >>> found = pd.DataFrame({"frame": [0, 0], "x_px": [10.3, 80.0], "y_px": [10.4, 10.0],
    ...                       "size": ["S", "L"]})
    >>> sc = evaluate_detection(found, truth, max_dist_px=2.0)
    >>> sc.recall, sc.precision, round(sc.rms_px["S"], 3)
    ({'S': 1.0, 'L': 0.0}, {'S': 1.0, 'L': 0.0}, 0.5)
    """
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial import cKDTree

    meta = features.attrs.get("shearseg", {}) or {}
    if max_dist_px is None:
        d = meta.get("d_small_px")
        max_dist_px = d / 6.0 if d else 5.0
    if margin_px > 0 and width_px is None:
        shape = meta.get("frame_shape")
        width_px = float(shape[1]) if shape else period_px
        if width_px is None:
            raise InputError("evaluate_detection: margin_px > 0 needs width_px (frame width, px)")

    def in_margin(x: NDArray[np.float64]) -> NDArray[np.bool_]:
        if margin_px <= 0:
            return np.zeros(x.shape, bool)
        assert width_px is not None
        return (x < margin_px) | (x > width_px - 1 - margin_px)

    groups = dict(tuple(features.groupby("frame", sort=False)))
    rows_out = []
    n_true = {"S": 0, "L": 0}
    n_det = {"S": 0, "L": 0}
    for frame, t in truth.groupby("frame", sort=False):
        f = groups.get(frame, features.iloc[:0])
        tp = t[["x_px", "y_px"]].to_numpy(float)
        fp = f[["x_px", "y_px"]].to_numpy(float)
        t_size = t["size"].to_numpy().astype(str)
        f_size = f["size"].to_numpy().astype(str)
        t_keep = ~in_margin(tp[:, 0])
        f_match = np.full(len(fp), -1)
        if len(fp) and len(tp):
            if period_px is not None:
                tq, fq = tp.copy(), fp.copy()
                tq[:, 0] %= period_px
                fq[:, 0] %= period_px
                lo = min(tq[:, 1].min(), fq[:, 1].min())
                tq[:, 1] -= lo
                fq[:, 1] -= lo
                span = max(tq[:, 1].max(), fq[:, 1].max()) + 2 * max_dist_px + 1
                tree = cKDTree(fq, boxsize=[period_px, span])
                pairs = tree.query_ball_point(tq, max_dist_px)
            else:
                pairs = cKDTree(fp).query_ball_point(tp, max_dist_px)
            ri = [i for i, js in enumerate(pairs) for _ in js]
            cj = [j for js in pairs for j in js]
            if ri:
                ui, ri_inv = np.unique(ri, return_inverse=True)
                uj, cj_inv = np.unique(cj, return_inverse=True)
                delta = fp[cj] - tp[ri]
                if period_px is not None:
                    delta[:, 0] = (delta[:, 0] + 0.5 * period_px) % period_px - 0.5 * period_px
                cost = np.full((len(ui), len(uj)), 1e6)
                cost[ri_inv, cj_inv] = np.hypot(delta[:, 0], delta[:, 1])
                a, b = linear_sum_assignment(cost)
                good = cost[a, b] < 1e6
                ti, fj = ui[a[good]], uj[b[good]]
                f_match[fj] = ti
                dxy = fp[fj] - tp[ti]
                if period_px is not None:
                    dxy[:, 0] = (dxy[:, 0] + 0.5 * period_px) % period_px - 0.5 * period_px
                keep = t_keep[ti]
                rows_out.append(pd.DataFrame({
                    "t_size": t_size[ti][keep], "f_size": f_size[fj][keep],
                    "dx": dxy[keep, 0], "dy": dxy[keep, 1],
                }))
        # detections counted: matched to a scored bead, or unmatched outside the margin
        f_keep = np.where(f_match >= 0, t_keep[np.maximum(f_match, 0)] if len(tp) else False,
                          ~in_margin(fp[:, 0]) if len(fp) else np.zeros(0, bool))
        for sz in ("S", "L"):
            n_true[sz] += int(((t_size == sz) & t_keep).sum())
            n_det[sz] += int(((f_size == sz) & f_keep).sum())
    # detections in frames without truth count as false
    extra = features[~features["frame"].isin(truth["frame"].unique())]
    for sz in ("S", "L"):
        n_det[sz] += int(((extra["size"] == sz) & ~in_margin(extra["x_px"].to_numpy())).sum())
    m = (pd.concat(rows_out, ignore_index=True) if rows_out
         else pd.DataFrame({"t_size": [], "f_size": [], "dx": [], "dy": []}))
    prec, rec, rms, bias = {}, {}, {}, {}
    for sz in ("S", "L"):
        ok = m[(m["t_size"] == sz) & (m["f_size"] == sz)]
        rec[sz] = len(ok) / n_true[sz] if n_true[sz] else 1.0
        prec[sz] = len(ok) / n_det[sz] if n_det[sz] else 1.0
        if len(ok):
            rms[sz] = float(np.sqrt((ok["dx"] ** 2 + ok["dy"] ** 2).mean()))
            bias[sz] = (float(ok["dx"].mean()), float(ok["dy"].mean()))
        else:
            rms[sz], bias[sz] = math.nan, (math.nan, math.nan)
    confusion = float((m["t_size"] != m["f_size"]).mean()) if len(m) else 0.0
    return DetectionScore(prec, rec, confusion, rms, bias, n_true, n_det)
