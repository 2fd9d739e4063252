"""Integer camera samples to float32 grey values in [0, 1], compiled.

``np.divide(samples, np.float32(255), dtype=np.float32)`` casts the samples through numpy's
buffered casting loop before dividing: 0.19 ms for a 1280 x 400 px uint8 frame on this
project's machine, where one compiled loop (each sample converted and divided in a register)
takes 0.11 ms. Both convert a sample exactly (every uint8 and uint16 value is a float32) and
divide it with IEEE-754's correctly rounded float32 division (no fast-math), so the values are
the same bits (tested on every uint8 and uint16 value, ``tests/test_io.py``). Readable
reference: :func:`unit_float_py`.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["unit_float", "unit_float_py"]


@numba.njit(cache=True, nogil=True)
def _unit_float(samples: NDArray[np.integer], scale: np.float32) -> NDArray[np.float32]:
    rows, cols = samples.shape
    out = np.empty((rows, cols), np.float32)
    for i in range(rows):
        src = samples[i]
        dst = out[i]
        for j in range(cols):
            dst[j] = np.float32(src[j]) / scale
    return out


def unit_float(samples: NDArray[np.uint8] | NDArray[np.uint16]) -> NDArray[np.float32]:
    """The 2-D ``uint8`` or ``uint16`` ``samples`` divided by the largest value of their dtype
    (255 or 65535), as float32 in [0, 1] (rows, cols); any strides."""
    scale = np.float32(np.iinfo(samples.dtype).max)
    return _unit_float(samples, scale)


def unit_float_py(samples: NDArray[np.uint8] | NDArray[np.uint16]) -> NDArray[np.float32]:
    """Readable reference of :func:`unit_float`: numpy's float32 division."""
    return np.divide(samples, np.float32(np.iinfo(samples.dtype).max), dtype=np.float32)
