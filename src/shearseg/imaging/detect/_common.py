"""Limits and helpers shared by the detector's paths (:mod:`.detector`, :mod:`.fringed`).

Units: pixels; the centre of the top-left pixel is ``(0, 0)``, ``y`` along rows.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._frame_kernels import grid_peaks, peak_subpixel

__all__: list[str] = []

#: Largest overlap of the outlines of two beads of a pair, in their diameter (issue 11).
_PAIR_OVERLAP = 0.15
#: The alignment to the template: Tukey-weighted (what lies over part of a bead does not pull
#: its centre), at most 8 Gauss-Newton steps. Measured and not adopted: 6 plain steps, then
#: 2, 4 or 8 weighted ones, 25 % faster on dense frames but not the same elsewhere (glass
#: large 0.24 -> 0.40 px, backlit small 0.42 -> 0.68 px with 2; the rings' small template
#: learned from gaps again with 4 or 8: the learning re-detects with the detector).
_ALIGN_KW: dict[str, Any] = {"robust": True, "steps": 8}
#: The same alignment of the beads inside the frame at the final detection (while learning, the
#: templates are learned with ``_ALIGN_KW``), but the residuals' robust scale (two medians per
#: step, half the step's time) is estimated again only after a step of at least
#: ``scale_tol_px``: after a shorter one the residuals, and their scale, are those of the last
#: step to within the change a 0.015 px shift makes. Measured (bench_detect's frames, 50
#: interleaved, load 1.6): 10.33 -> 9.72 ms/frame, centres within 0.001 px, F1 and RMS the same.
#: Not adopted: 0.03 px (9.52 ms/frame; photoelastic small, 2 frames, 0.686 -> 0.724 px: one
#: bead ends 5 px off downstream of an alignment that moved it 0.003 px), 0.1 px (photoelastic
#: small 0.641 -> 0.645 px at 3 frames), the scale of the first 3 or 4 steps only (a
#: photoelastic small bead lost), a step tolerance of 0.02 px instead of 0.01 (backlit small
#: 0.160 -> 0.166 px, large 0.178 -> 0.183: shadowed beads walk slowly).
#: And a bead stops after a step where the distance still to go, extrapolated as a geometric
#: series at the ratio of its last two steps' lengths, is under the step tolerance
#: (``extrapolate``; also for the beads cut by the frame): most beads converge in two steps and
#: the plain stop spends a third, shorter than the tolerance, confirming it; a slow walker
#: (ratio near 1) goes on. Measured (bench_detect's frames, 30 x 3 interleaved against
#: dad20dc, load 2.2): learned 9.94 -> 8.96 ms/frame (disc 7.95: x0.80 -> x0.89); P and R of the
#: 8 families (3 frames) and of the packings k10-k40 the same, no RMS worse by over 0.006 px but
#: photoelastic small at k40 (0.615 -> 0.626 px: one detection 5.4 px off, on a fringe, moves
#: to 6.2 px; the others within 0.07 px).
#: And the robust scale from the residuals of every other sample (``scale_stride``; the samples
#: in the template's row-major order, so spread over the bead): the scale only sets the width of
#: the Tukey weights, 200 residuals estimate it to ~10 % (400: ~8 %), and its two medians per
#: step were half the step's time. Measured (bench_detect's frames, 10 frames x 7 in one
#: process, the kernel alone, load 8-11): template_align_robust 1.97 -> 1.75 ms/frame; the 8
#: families (3 frames) and the packings k10-k50: P and R the same, no RMS worse by over
#: 0.0018 px (photoelastic small 3 frames 0.4507 -> 0.4518, k10 0.6586 -> 0.6604; better:
#: k20 0.5260 -> 0.4819, k40 0.5187 -> 0.4468, 2 frames 0.53 -> 0.48; backlit large k40
#: 0.1754 -> 0.1648), centres moved by 3e-4 px (median); the
#: templates (learned with ``_ALIGN_KW``) the same. Not adopted: every 4th (1.56 ms/frame; a
#: photoelastic small bead lost at 3 frames, R 0.9918 -> 0.9905).
_ALIGN_FINAL_KW: dict[str, Any] = {**_ALIGN_KW, "scale_tol_px": 0.015, "extrapolate": True,
                                   "scale_stride": 2, "float32": True}
#: The final detection's alignment of the beads cut by the frame (``align_centres_cut``): the
#: stop and the robust scale of ``_ALIGN_FINAL_KW`` (while learning: every step's scale, from
#: every sample, the plain stop).
_ALIGN_CUT_FINAL_KW: dict[str, Any] = {
    k: _ALIGN_FINAL_KW[k] for k in ("extrapolate", "scale_tol_px", "scale_stride", "float32")}
#: Furthest an alignment may move a centre from its matched-filter peak, in diameters (further,
#: the peak stands and the ring refines it); while learning, with templates not yet right, less.
#: Measured at the final detection: 0.15 against 0.1 finds 4 more hydrogel beads squeezed
#: against the wall (frame 49: recall 0.990 -> 0.997, RMS 0.30 -> 0.27 px) and betters every
#: photoelastic figure; 0.2 places photoelastic small beads worse (0.85 -> 0.88 px), 0.3 takes
#: 5 % false backlit small beads; while learning, 0.2 spoils the rings' small template.
_ALIGN_REACH = 0.15
_ALIGN_REACH_LEARNING = 0.1


def _nearest_pixel(y: NDArray[np.float64], x: NDArray[np.float64], shape: tuple[int, ...]
                   ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The frame pixel ``(iy, ix)`` nearest each point ``(y, x)`` (px), clipped to ``shape``."""
    return (np.clip(np.floor(y + 0.5), 0, shape[0] - 1).astype(np.int64),
            np.clip(np.floor(x + 0.5), 0, shape[1] - 1).astype(np.int64))


def _in_frame(x: NDArray[np.float64], y: NDArray[np.float64], margin_px: float,
              shape: tuple[int, ...]) -> NDArray[np.bool_]:
    """Whether each point ``(x, y)`` (px) lies at least ``margin_px`` inside a frame of
    ``shape`` (rows, columns): a circle of that radius about it is whole in the frame."""
    h_px, w_px = shape[0], shape[1]
    return ((x >= margin_px) & (x <= w_px - 1 - margin_px)
            & (y >= margin_px) & (y <= h_px - 1 - margin_px))


def _grid_peaks_px(resp: NDArray[np.float32], iy: NDArray[np.int64], ix: NDArray[np.int64],
                   b: int, shape: tuple[int, ...]
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64],
                              NDArray[np.int64]]:
    """Peaks ``(iy, ix)`` of a response on the search grid of ``b x b`` px blocks: their
    sub-pixel positions in frame px (:func:`_refine`) and the nearest frame pixels,
    ``(y, x, iy, ix)``."""
    # compiled: the numpy steps' overheads were half of their 0.15 ms a call (421 peaks)
    return grid_peaks(resp, iy, ix, b, shape[0], shape[1])


def _grid_peaks_px_py(resp: NDArray[np.float32], iy: NDArray[np.int64], ix: NDArray[np.int64],
                      b: int, shape: tuple[int, ...]
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64],
                                 NDArray[np.int64]]:
    """Readable reference of :func:`_grid_peaks_px` (numpy)."""
    y, x = _refine(resp, iy, ix)
    y, x = b * y + 0.5 * (b - 1), b * x + 0.5 * (b - 1)
    return (y, x, *_nearest_pixel(y, x, shape))


def _refine(
    resp: NDArray[np.float32], iy: NDArray[np.int64], ix: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sub-pixel peak positions by a 3-point Gaussian fit along each axis (parabola fallback):
    :func:`~._frame_kernels.peak_subpixel` (compiled; bit-for-bit ``peak_subpixel_py``)."""
    return peak_subpixel(resp, iy, ix)
