r"""Where the packing ends inside a frame: the plate, the cell's walls, the world outside.

A shear cell is filmed through a window, and the frame often holds more than the packing: the
top (or bottom) plate along one side, a wall along another, the lab beyond. What is there is
flat at the scale of a bead, whatever its grey level; the packing is not, since every bead has
an outline. Smoothed over ``0.15 d_S`` (which leaves the outlines of beads and removes pixel
noise and JPEG blocks), the frame's gradient magnitude has, row by row and column by column, a
median well below the packing's: a **band** at a side of the frame, at least ``0.5 d_S``
wide, where it stays below ``0.2`` of the upper quartile of the rows' (columns') medians, from
that side in. Only where the packing fills most of the frame (60 % of the rows or columns above
half that quartile): a few beads on a plain background have no plate. Its inner edge, less
the smoothing's reach, is where the packing ends.

A sphere behind the plate shows only a cap above it; the cap of a large one looks like a small
bead. A detection whose centre lies beyond ``line - 0.25 d_S`` is such a cap (a bead that
touches the plate has its centre ``d / 2`` before it) and is dropped
(:func:`inside_packing`).

Units: pixels; the centre of the top-left pixel is ``(0, 0)``, ``y`` along rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._cell_kernels import gaussian_weights, smoothed_gradient, smoothed_gradient_py

__all__ = ["PackingBounds", "inside_packing", "packing_bounds"]

#: A band's smoothed gradient is below this fraction of the frame's (measured: plate 0.05-0.13
#: of the packing's in glass with clutter, noise 0.04 and JPEG 50).
_FLAT = 0.2
#: The packing fills at least this fraction of the rows (columns) for a band to be sought.
_FILLED = 0.6
#: Narrowest band, in small diameters: a frame edge that merely crosses a gap is not one.
_MIN_WIDTH = 0.5
#: Every ``d_S / this``-th pixel is kept before smoothing (the bands are wider than beads).
_STEP_PER_D = 5.0


@dataclass(frozen=True)
class PackingBounds:
    """Lines where the packing ends, px (None where the packing reaches that side of the
    frame): ``top``/``bottom`` are rows, ``left``/``right`` columns."""

    top: float | None = None
    bottom: float | None = None
    left: float | None = None
    right: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"top_px": self.top, "bottom_px": self.bottom, "left_px": self.left,
                "right_px": self.right}

    def report(self) -> str:
        sides = [f"{k} {v:.0f} px" for k, v in (("top", self.top), ("bottom", self.bottom),
                                                  ("left", self.left), ("right", self.right))
                 if v is not None]
        return ("packing ends at " + ", ".join(sides)) if sides else "packing fills the frame"


def _band(profile: NDArray[np.float64], level: float, min_len: int) -> float:
    """Length of the run at the start of ``profile`` below ``level``, in samples, the crossing
    interpolated between the last sample below and the first above (0 if shorter than
    ``min_len``, or if the whole profile is below)."""
    above = np.flatnonzero(profile >= level)
    if above.size == 0:
        return 0.0
    n = int(above[0])
    if n < min_len:
        return 0.0
    a, b = float(profile[n - 1]), float(profile[n])
    return n - 1 + (level - a) / (b - a) if b > a else float(n)


def packing_bounds(img: NDArray[np.floating], d_small_px: float) -> PackingBounds:
    """The lines where the packing ends in ``img`` (module docstring).

    Parameters
    ----------
    img : 2-D array
        A frame (any grey-level scale).
    d_small_px : float
        The small diameter, px.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> yy, xx = np.mgrid[0:200, 0:400]
    >>> beads = 0.5 + 0.4 * np.sin(xx / 4.0) * np.sin(yy / 4.0)
    >>> img = np.where(yy < 160, beads, 0.9) + rng.normal(0, 0.03, yy.shape)  # a plate below
    >>> b = packing_bounds(img, 20.0)
    >>> b.top, b.left, b.right, round(b.bottom)
    (None, None, None, 159)
    """
    a = np.asarray(img, np.float32)
    k = max(2, int(round(d_small_px / _STEP_PER_D)))
    # every k-th pixel, then smoothed: the bands are wider than beads, and this is the cheap
    # way there (a k x k mean alone takes 2 ms a 1280 x 400 px frame)
    if min(-(-a.shape[0] // k), -(-a.shape[1] // k)) < 8:
        return PackingBounds()
    sigma = max(0.15 * d_small_px / k, 0.5)
    # compiled, bit-for-bit the numpy/scipy steps of smoothed_gradient_py (their overheads
    # on the 67 x 214 px subsample of a 1280 x 400 px frame, d_S = 30 px, were most of the time)
    g, g_t, finite = smoothed_gradient(a, k, gaussian_weights(sigma))
    if not finite:
        g = smoothed_gradient_py(a, k, sigma)
        g_t = g.T
    row = np.partition(g, g.shape[1] // 2, axis=1)[:, g.shape[1] // 2]
    col = np.partition(g_t, g.shape[0] // 2, axis=1)[:, g.shape[0] // 2]
    min_len = max(1, int(np.ceil(_MIN_WIDTH * d_small_px / k)))
    # an outline's gradient reaches this far into the band (the smoothing, the differences)
    reach = (sigma + 1.0) * k

    def line(n: float, size: int, start: bool) -> float | None:
        if n == 0:
            return None
        edge = n * k  # where the smoothed gradient crosses the level
        return edge + reach if start else size - 1 - edge - reach

    last_row = (row.size - 1) * k
    last_col = (col.size - 1) * k
    rl, cl = _level(row), _level(col)
    return PackingBounds(
        top=line(_band(row, rl, min_len), 0, True),
        bottom=line(_band(row[::-1], rl, min_len), last_row + 1, False),
        left=line(_band(col, cl, min_len), 0, True),
        right=line(_band(col[::-1], cl, min_len), last_col + 1, False),
    )


def _level(profile: NDArray[np.float64]) -> float:
    """The flatness level of a row (column) profile: ``_FLAT`` of the packing's (its upper
    quartile); 0 (no band) where the packing does not fill most of the frame (``_FILLED``: a
    few beads on a plain background are not a packing with a plate)."""
    q = (3 * (profile.size - 1)) // 4
    ref = float(np.partition(profile, q)[q])  # the upper quartile (np.quantile: 5x slower)
    if not ref > 0 or np.mean(profile > 0.5 * ref) < _FILLED:
        return 0.0
    return _FLAT * ref


def inside_packing(y: NDArray[np.float64], x: NDArray[np.float64], bounds: PackingBounds,
                   d_small_px: float) -> NDArray[np.bool_]:
    """Whether each centre ``(y, x)`` px lies before ``line - 0.25 d_small_px`` on every side
    where the packing ends (module docstring)."""
    y = np.asarray(y, float)
    x = np.asarray(x, float)
    m = 0.25 * d_small_px
    ok = np.ones(y.shape, bool)
    if bounds.top is not None:
        ok &= y > bounds.top + m
    if bounds.bottom is not None:
        ok &= y < bounds.bottom - m
    if bounds.left is not None:
        ok &= x > bounds.left + m
    if bounds.right is not None:
        ok &= x < bounds.right - m
    return ok
