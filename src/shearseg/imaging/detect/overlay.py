"""Checking detections by looking: the detected beads drawn over their frame.

:func:`plot_detections` draws one frame with a circle of the bead's radius at each detection,
coloured by size, and a legend; :func:`write_overlays` writes one PNG per selected frame. Units:
pixels (the centre of the top-left pixel at (0, 0), y downwards).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike

from ...errors import InputError

__all__ = ["SIZE_COLOURS", "plot_detections", "write_overlays"]

#: Circle colour per size (colour-blind safe: orange and blue).
SIZE_COLOURS = {"S": "#e69f00", "L": "#0072b2"}


def plot_detections(frame: ArrayLike, features: pd.DataFrame, ax: Any = None,
                    title: str | None = None, linewidth: float = 0.8) -> Any:
    """Draw ``frame`` (grey) and a circle at each detection of ``features``.

    Parameters
    ----------
    frame : 2-D array
        The frame, grey levels.
    features : DataFrame
        ``x_px``, ``y_px``, ``size`` and ``r_px`` of the detections in that frame.
    ax : matplotlib Axes, optional
        Where to draw (a new figure by default).
    title : str, optional
        Axes title.
    linewidth : float
        Circle line width, points.

    Returns
    -------
    matplotlib Axes
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import EllipseCollection
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    img = np.asarray(frame)
    if img.ndim != 2:
        raise InputError(f"frame: expected a 2-D grey-level image, got shape {img.shape}")
    if ax is None:
        # a figure of its own with an Agg canvas: no pyplot, the user's backend untouched
        h, w = img.shape
        fig = Figure(figsize=(min(16.0, w / 80), min(16.0, w / 80) * h / w + 0.4))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
    ax.imshow(img, cmap="gray", interpolation="nearest")
    handles = []
    for s, name in (("S", "small"), ("L", "large")):
        f = features[features["size"] == s]
        if len(f):
            d = 2 * f["r_px"].to_numpy(float)
            ax.add_collection(EllipseCollection(
                d, d, np.zeros(len(f)), units="xy", offsets=f[["x_px", "y_px"]].to_numpy(float),
                offset_transform=ax.transData, facecolors="none",
                edgecolors=SIZE_COLOURS[s], linewidths=linewidth))
        handles.append(Line2D([], [], marker="o", linestyle="none", markerfacecolor="none",
                              markeredgecolor=SIZE_COLOURS[s], label=f"{name} ({s}): {len(f)}"))
    ax.legend(handles=handles, loc="upper right", fontsize="small", framealpha=0.8)
    ax.set_xlim(-0.5, img.shape[1] - 0.5)
    ax.set_ylim(img.shape[0] - 0.5, -0.5)
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize="small")
    return ax


def write_overlays(source: Any, features: pd.DataFrame, out_dir: str | os.PathLike[str],
                   frames: Iterable[int] | None = None, dpi: int = 100) -> list[Path]:
    """Write ``overlay_<frame>.png`` into ``out_dir`` for each selected frame.

    Parameters
    ----------
    source : sequence of 2-D arrays or FrameSource
        The frames (``frame_index`` maps frame numbers to positions when present).
    features : DataFrame
        Features of those frames (``frame`` = frame number).
    out_dir : path
        Folder, created if missing.
    frames : iterable of int, optional
        Frame numbers to draw; default the first, middle and last frame with features.
    dpi : int
        Resolution of the PNGs.

    Returns
    -------
    list of Path
        The files written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..._io import atomic_path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    index = getattr(source, "frame_index", None)
    pos_of = ({int(n): i for i, n in enumerate(index)} if index is not None
              else {i: i for i in range(len(source))})
    if frames is None:
        have = np.unique(features["frame"].to_numpy()) if len(features) else np.array(
            sorted(pos_of)[:1])
        frames = sorted({int(have[0]), int(have[len(have) // 2]), int(have[-1])})
    written = []
    for number in frames:
        if int(number) not in pos_of:
            raise InputError(f"frames: frame {number} is not in the source")
        img = np.asarray(source[pos_of[int(number)]])
        f = features[features["frame"] == int(number)]
        h, w = img.shape
        fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi)
        FigureCanvasAgg(fig)
        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        plot_detections(img, f, ax=ax)
        ax.text(5, 5, f"frame {number}", color="yellow", va="top", fontsize="small")
        path = out / f"overlay_{int(number):06d}.png"
        with atomic_path(path) as tmp:  # no half-written PNG if the run is stopped
            fig.savefig(tmp, dpi=dpi, format="png")
        written.append(path)
    return written
