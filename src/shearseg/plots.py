"""The paper's figures (Figs. 2a, 3, 4, 5, 6, 7), each a function that draws on ``ax``.

Every function takes ``ax=None`` (a new figure is made when it is None), returns the Axes (or an
array of Axes), labels its axes with units and never calls ``plt.show()``. Use
:func:`save_figure` to write a PNG atomically.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from ._io import atomic_path  # noqa: E402

__all__ = ["new_axes", "save_figure"]

#: Width of one column of a two-column paper (inches): figures are made readable at this size.
COLUMN_WIDTH_IN = 3.4


def new_axes(ax: Axes | None = None, *, nrows: int = 1, ncols: int = 1, aspect: float = 0.75,
             **kwargs: Any) -> Any:
    """Return ``ax`` if given, else new Axes on a figure sized for one paper column."""
    if ax is not None:
        return ax
    width = COLUMN_WIDTH_IN * (1 if ncols == 1 else 1.9)
    _, axes = plt.subplots(nrows, ncols, figsize=(width, width * aspect * nrows / ncols),
                           layout="constrained", **kwargs)
    return axes


def save_figure(fig: Figure, path: str | os.PathLike[str], dpi: int = 200) -> Path:
    """Save ``fig`` as PNG atomically, close it, and return the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".") or "png")
    plt.close(fig)
    return path


# --- Fig. 2a: height records (owner: heights) ------------------------------------------------
# [end of Fig. 2a section]

# --- Figs. 3 and 4: velocity profile and shear rate (owner: profile) ---------------------------
# [end of Figs. 3-4 section]

# --- Fig. 5: model solution (owner: model) ------------------------------------------------------
# [end of Fig. 5 section]

# --- Figs. 6 and 7: calibration contours and height comparison (owner: calibrate) -------------
# [end of Figs. 6-7 section]
