"""Grey PNG frames decoded fast: libdeflate's inflation and a compiled PNG unfilter.

A 1280 x 400 px 8-bit camera frame takes libpng (imagecodecs' ``png_decode``) about 5.5 ms:
about 2 ms to inflate the zlib stream (zlib) and most of the rest to undo the PNG row filters
(Pillow writes nearly every row with the Paeth filter, which libpng does byte by byte for one
byte per pixel). Here the stream is inflated by libdeflate (imagecodecs' ``deflate_decode``
with the known output size: about 1.1 ms) and the filters are undone by :func:`png_unfilter`
(numba), bit-identical to libpng and Pillow (``tests/test_io.py``).

Only the plain case is taken: grey samples (colour type 0) of 8 or 16 bits, not interlaced,
without a transparency chunk; :func:`decode_grey_png` returns None for anything else, and the
caller decodes those with a general decoder. The filters are those of the PNG specification
(ISO/IEC 15948, section 9): for each byte ``x`` with ``a`` the byte ``bpp`` to its left, ``b``
the one above and ``c`` above-left (0 outside the image), the filter types 0-4 add nothing,
``a``, ``b``, ``floor((a + b) / 2)`` or the Paeth predictor of ``a, b, c``, modulo 256.
"""

from __future__ import annotations

import zlib

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["decode_grey_png", "png_unfilter", "png_unfilter_py", "PngFormatError"]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class PngFormatError(ValueError):
    """A PNG file whose chunks or image data are damaged."""


@numba.njit(cache=True, nogil=True, inline="always")
def _paeth(a: np.int32, b: np.int32, c: np.int32) -> np.int32:
    """The Paeth predictor of the left, upper and upper-left bytes, branch-free (selects)."""
    pa = abs(b - c)
    pb = abs(a - c)
    pc = abs(a + b - 2 * c)
    bc = b if pb <= pc else c
    return a if (pa <= pb) & (pa <= pc) else bc


@numba.njit(cache=True, nogil=True)
def _paeth_row1(src: NDArray[np.uint8], prev: NDArray[np.uint8], cur: NDArray[np.uint8],
                stride: int) -> None:
    """A Paeth-filtered row of one byte per pixel, the left byte carried in a register."""
    a = np.int32(cur[0])
    for j in range(1, stride):
        a = (np.int32(src[j]) + _paeth(a, np.int32(prev[j]), np.int32(prev[j - 1]))) & 0xFF
        cur[j] = np.uint8(a)


@numba.njit(cache=True, nogil=True)
def png_unfilter(raw: NDArray[np.uint8], rows: int, stride: int, bpp: int) -> NDArray[np.uint8]:
    """Undo the PNG row filters of ``raw`` (``rows`` rows of a filter-type byte and ``stride``
    bytes; ``bpp`` bytes per pixel). Returns ``(rows, stride)`` bytes, or an empty array for a
    filter type above 4. Readable reference: :func:`png_unfilter_py`."""
    out = np.empty((rows, stride), np.uint8)
    if raw.shape[0] != rows * (stride + 1):
        return np.empty((0, 0), np.uint8)
    prev = np.zeros(stride, np.uint8)  # the row above the first: zeros
    for i in range(rows):
        ft = raw[i * (stride + 1)]
        src = raw[i * (stride + 1) + 1:(i + 1) * (stride + 1)]
        cur = out[i]
        if ft == 0:
            for j in range(stride):
                cur[j] = src[j]
        elif ft == 1:
            for j in range(bpp):
                cur[j] = src[j]
            for j in range(bpp, stride):
                cur[j] = np.uint8((np.int32(src[j]) + np.int32(cur[j - bpp])) & 0xFF)
        elif ft == 2:
            for j in range(stride):
                cur[j] = np.uint8((np.int32(src[j]) + np.int32(prev[j])) & 0xFF)
        elif ft == 3:
            for j in range(bpp):
                cur[j] = np.uint8((np.int32(src[j]) + (np.int32(prev[j]) >> 1)) & 0xFF)
            for j in range(bpp, stride):
                avg = (np.int32(cur[j - bpp]) + np.int32(prev[j])) >> 1
                cur[j] = np.uint8((np.int32(src[j]) + avg) & 0xFF)
        elif ft == 4:
            for j in range(bpp):  # a = c = 0: the predictor is b
                cur[j] = np.uint8((np.int32(src[j]) + np.int32(prev[j])) & 0xFF)
            if bpp == 1:
                _paeth_row1(src, prev, cur, stride)
            else:
                for j in range(bpp, stride):
                    cur[j] = np.uint8((np.int32(src[j]) + _paeth(np.int32(cur[j - bpp]),
                                                                   np.int32(prev[j]),
                                                                   np.int32(prev[j - bpp])))
                                      & 0xFF)
        else:
            return np.empty((0, 0), np.uint8)
        prev = cur
    return out


def png_unfilter_py(raw: NDArray[np.uint8], rows: int, stride: int, bpp: int
                    ) -> NDArray[np.uint8]:
    """Readable reference of :func:`png_unfilter`: the specification's formulas, byte by byte."""
    data = np.asarray(raw, np.uint8).reshape(rows, stride + 1).astype(int)
    out = np.zeros((rows, stride), int)
    for i in range(rows):
        ft, src = data[i, 0], data[i, 1:]
        for j in range(stride):
            a = out[i, j - bpp] if j >= bpp else 0
            b = out[i - 1, j] if i > 0 else 0
            c = out[i - 1, j - bpp] if i > 0 and j >= bpp else 0
            if ft == 0:
                pred = 0
            elif ft == 1:
                pred = a
            elif ft == 2:
                pred = b
            elif ft == 3:
                pred = (a + b) // 2
            elif ft == 4:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
            else:
                return np.empty((0, 0), np.uint8)
            out[i, j] = (src[j] + pred) % 256
    return out.astype(np.uint8)


def decode_grey_png(data: bytes) -> NDArray[np.uint8] | NDArray[np.uint16] | None:
    """The samples of a plain grey PNG (module docstring) as ``uint8`` or ``uint16`` (rows,
    cols), or None for a PNG of another kind (colour, palette, 1/2/4 bits, interlaced,
    transparency).

    Raises
    ------
    PngFormatError
        For a damaged file: a chunk cut short or with a wrong CRC, no image data, image data
        that do not inflate to the size the header gives, an unknown filter type.
    """
    import imagecodecs

    if len(data) < 33 or data[:8] != _SIGNATURE or data[12:16] != b"IHDR":
        return None
    width = int.from_bytes(data[16:20], "big")
    height = int.from_bytes(data[20:24], "big")
    depth, colour, method, filtering, interlace = data[24:29]
    if colour != 0 or depth not in (8, 16) or method or filtering or interlace:
        return None
    parts = []
    pos = 8
    while True:
        if pos + 12 > len(data):
            raise PngFormatError("the file ends inside a chunk (no IEND)")
        n = int.from_bytes(data[pos:pos + 4], "big")
        kind = data[pos + 4:pos + 8]
        end = pos + 8 + n
        if end + 4 > len(data):
            raise PngFormatError(f"chunk {kind!r} cut short")
        critical = kind[:1].isupper()  # as libpng: a damaged ancillary chunk is skipped
        if critical and zlib.crc32(data[pos + 4:end]) != int.from_bytes(data[end:end + 4],
                                                                         "big"):
            raise PngFormatError(f"chunk {kind!r}: wrong CRC")
        if kind == b"tRNS":
            return None
        if kind == b"IDAT":
            parts.append(data[pos + 8:end])
        elif kind == b"IEND":
            break
        pos = end + 4
    if not parts or width == 0 or height == 0:
        raise PngFormatError("no image data")
    bpp = depth // 8
    stride = width * bpp
    size = height * (stride + 1)
    try:
        inflated = imagecodecs.deflate_decode(b"".join(parts), out=size)
    except Exception as exc:  # imagecodecs.DeflateError: damaged or longer data
        raise PngFormatError(f"image data do not inflate to {size} bytes: {exc}") from exc
    raw = np.frombuffer(inflated, np.uint8)
    if raw.size != size:
        raise PngFormatError(f"image data inflate to {raw.size} bytes, not {size}")
    out = png_unfilter(raw, height, stride, bpp)
    if out.size != size - height:
        raise PngFormatError("unknown row filter type")
    if depth == 8:
        return out
    return out.view(">u2").astype(np.uint16)
