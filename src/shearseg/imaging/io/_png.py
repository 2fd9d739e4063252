"""Grey PNG frames decoded fast: libdeflate's inflation and a compiled PNG unfilter.

A 1280 x 400 px 8-bit camera frame takes libpng (imagecodecs' ``png_decode``) about 5.5 ms:
about 2 ms to inflate the zlib stream (zlib) and most of the rest to undo the PNG row filters
(Pillow writes nearly every row with the Paeth filter, which libpng does byte by byte for one
byte per pixel). Here the stream is inflated by libdeflate (imagecodecs' ``deflate_decode``
with the known output size: about 1.1 ms) and the filters are undone by :func:`png_unfilter`
(numba; 32 or 4 Paeth rows at a time, as a wavefront across them), bit-identical to libpng
and Pillow (``tests/test_io.py``).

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


@numba.njit(cache=True, nogil=True, inline="always")
def _paeth_byte(src: NDArray[np.uint8], above: NDArray[np.uint8], cur: NDArray[np.uint8],
                j: int) -> np.uint8:
    """Byte ``j`` of a Paeth-filtered row of one byte per pixel (the bytes before it done)."""
    if j == 0:  # a = c = 0: the predictor is b
        return np.uint8((np.int32(src[0]) + np.int32(above[0])) & 0xFF)
    return np.uint8((np.int32(src[j]) + _paeth(np.int32(cur[j - 1]), np.int32(above[j]),
                                               np.int32(above[j - 1]))) & 0xFF)


@numba.njit(cache=True, nogil=True, inline="always")
def _wave_step(s0: NDArray[np.uint8], s1: NDArray[np.uint8], s2: NDArray[np.uint8],
               s3: NDArray[np.uint8], above: NDArray[np.uint8], o0: NDArray[np.uint8],
               o1: NDArray[np.uint8], o2: NDArray[np.uint8], o3: NDArray[np.uint8],
               stride: int, t: int, first: int) -> None:
    """Time ``t`` of :func:`_paeth_rows4`'s wavefront, byte by byte: byte ``t - r`` of each row
    ``r >= first`` that has it."""
    for r in range(first, 4):
        j = t - r
        if 0 <= j < stride:
            if r == 0:
                o0[j] = _paeth_byte(s0, above, o0, j)
            elif r == 1:
                o1[j] = _paeth_byte(s1, o0, o1, j)
            elif r == 2:
                o2[j] = _paeth_byte(s2, o1, o2, j)
            else:
                o3[j] = _paeth_byte(s3, o2, o3, j)


@numba.njit(cache=True, nogil=True)
def _paeth_rows4(s0: NDArray[np.uint8], s1: NDArray[np.uint8], s2: NDArray[np.uint8],
                 s3: NDArray[np.uint8], above: NDArray[np.uint8], o0: NDArray[np.uint8],
                 o1: NDArray[np.uint8], o2: NDArray[np.uint8], o3: NDArray[np.uint8],
                 stride: int) -> None:
    """Four consecutive Paeth-filtered rows ``s0..s3`` of one byte per pixel into ``o0..o3``
    (``above``: the row before ``s0``), as a wavefront: row ``r`` is a byte behind row
    ``r - 1``, so its upper and upper-left bytes are done and the four chains of left bytes
    (each byte waits on the one before it) run side by side. The same bytes as
    :func:`_paeth_row1` row by row."""
    for t in range(min(4, stride + 3)):  # the wavefront's start: row r at byte t - r
        _wave_step(s0, s1, s2, s3, above, o0, o1, o2, o3, stride, t, 0)
    if stride > 4:
        a0 = np.int32(o0[3])
        a1 = np.int32(o1[2])
        a2 = np.int32(o2[1])
        a3 = np.int32(o3[0])
        for t in range(4, stride):
            a0 = (np.int32(s0[t]) + _paeth(a0, np.int32(above[t]), np.int32(above[t - 1]))) & 0xFF
            o0[t] = np.uint8(a0)
            j = t - 1
            a1 = (np.int32(s1[j]) + _paeth(a1, np.int32(o0[j]), np.int32(o0[j - 1]))) & 0xFF
            o1[j] = np.uint8(a1)
            j = t - 2
            a2 = (np.int32(s2[j]) + _paeth(a2, np.int32(o1[j]), np.int32(o1[j - 1]))) & 0xFF
            o2[j] = np.uint8(a2)
            j = t - 3
            a3 = (np.int32(s3[j]) + _paeth(a3, np.int32(o2[j]), np.int32(o2[j - 1]))) & 0xFF
            o3[j] = np.uint8(a3)
    for t in range(max(stride, 4), stride + 3):  # the wavefront's end (row 0 is done)
        _wave_step(s0, s1, s2, s3, above, o0, o1, o2, o3, stride, t, 1)


#: Paeth rows unfiltered together by :func:`_paeth_block` (a wavefront across them).
_LANES = 32


@numba.njit(cache=True, nogil=True, inline="always")
def _paeth_lanes(s: NDArray[np.float32], p1: NDArray[np.float32], p2: NDArray[np.float32],
                 x: NDArray[np.float32], lanes: int) -> None:
    """One time step of :func:`_paeth_block`'s wavefront: lane ``l`` (a row) adds the Paeth
    predictor of its left (``p1[l]``), upper (``p1[l - 1]``) and upper-left (``p2[l - 1]``)
    bytes to its filtered byte ``s[l - 1]``, modulo 256. Bytes as float32 (small integers,
    exact), so that the lanes vectorise; the same selections as :func:`_paeth`."""
    for u in range(1, lanes + 1):
        a = p1[u]
        b = p1[u - 1]
        c = p2[u - 1]
        pa = abs(b - c)
        pb = abs(a - c)
        pc = abs(a + b - c - c)
        bc = b if pb <= pc else c
        pr = a if (pa <= pb) & (pa <= pc) else bc
        v = s[u - 1] + pr
        x[u] = v - np.float32(256.0) if v >= np.float32(256.0) else v


@numba.njit(cache=True, nogil=True)
def _paeth_wave(sk: NDArray[np.float32], hist: NDArray[np.float32], steps: int,
                lanes: int) -> None:
    """The wavefront of :func:`_paeth_block`: ``hist[t + 2]`` receives the lanes at time ``t``
    (``hist[0]``, ``hist[1]``: times -2 and -1; column 0, the row above, is given)."""
    p2 = hist[0].copy()
    p1 = hist[1].copy()
    x = np.zeros(lanes + 1, np.float32)
    for t in range(steps):
        x[0] = hist[t + 2, 0]
        _paeth_lanes(sk[t], p1, p2, x, lanes)
        hist[t + 2, 1:] = x[1:]
        p2, p1, x = p1, x, p2  # (three buffers, no copies)


@numba.njit(cache=True, nogil=True)
def _paeth_block(raw: NDArray[np.uint8], i0: int, above: NDArray[np.uint8],
                 out: NDArray[np.uint8], stride: int, sk: NDArray[np.float32],
                 hist: NDArray[np.float32]) -> None:
    """Rows ``i0 .. i0 + _LANES - 1`` of ``raw``, all Paeth-filtered with one byte per pixel,
    into ``out`` (``above``: the row before ``i0``): a wavefront across the rows, row ``l`` at
    byte ``t - l`` at time ``t``, so that its upper and upper-left bytes are done; the rows are
    the lanes of one vector. The filtered bytes are skewed into ``sk`` (time-major), the
    wavefront runs in ``hist``, and the bytes are written back; ``sk`` and ``hist`` are scratch
    of ``(stride + _LANES - 1, _LANES)`` and ``(stride + _LANES + 1, _LANES + 1)`` float32.
    The same bytes as :func:`_paeth_row1` row by row."""
    lanes = _LANES
    s1 = stride + 1
    steps = stride + lanes - 1
    base0 = i0 * s1 + 1
    lo = min(lanes - 1, stride)  # from time lo on every lane is inside its row ...
    hi = max(stride, lo)  # ... up to time hi
    for t in range(steps):  # sk[t, l]: byte t - l of row i0 + l (0 outside the row)
        row = sk[t]
        if lo <= t < hi:
            b = base0 + t
            for u in range(lanes):
                row[u] = raw[b + u * stride]
        else:
            for u in range(lanes):
                j = t - u
                row[u] = raw[base0 + u * s1 + j] if 0 <= j < stride else 0
    hist[0] = 0
    hist[1] = 0
    hist[1, 0] = above[0]
    for t in range(steps):  # lane 0: the row above, byte t + 1 at time t
        hist[t + 2, 0] = above[t + 1] if t + 1 < stride else 0
    _paeth_wave(sk, hist, steps, lanes)
    fo = out.ravel()
    for t in range(steps):  # lane l at time t: byte t - l + 1 of row i0 + l - 1
        xr = hist[t + 2]
        if lo <= t < hi:
            b = i0 * stride + t
            for u in range(1, lanes + 1):
                fo[b + (u - 1) * (stride - 1)] = np.uint8(xr[u])
        else:
            for u in range(1, lanes + 1):
                j = t - u + 1
                if 0 <= j < stride:
                    out[i0 + u - 1, j] = np.uint8(xr[u])


@numba.njit(cache=True, nogil=True)
def png_unfilter(raw: NDArray[np.uint8], rows: int, stride: int, bpp: int) -> NDArray[np.uint8]:
    """Undo the PNG row filters of ``raw`` (``rows`` rows of a filter-type byte and ``stride``
    bytes; ``bpp`` bytes per pixel). Returns ``(rows, stride)`` bytes, or an empty array for a
    filter type above 4. Readable reference: :func:`png_unfilter_py`."""
    out = np.empty((rows, stride), np.uint8)
    if raw.shape[0] != rows * (stride + 1):
        return np.empty((0, 0), np.uint8)
    prev = np.zeros(stride, np.uint8)  # the row above the first: zeros
    s1 = stride + 1
    sk = np.empty((0, _LANES), np.float32)
    hist = np.empty((0, _LANES + 1), np.float32)
    i = 0
    while i < rows:
        if bpp == 1 and i + _LANES <= rows:
            block = True
            for u in range(_LANES):
                block &= raw[(i + u) * s1] == 4
            if block:  # 32 Paeth rows of one byte per pixel (most of a camera frame)
                if sk.shape[0] == 0:
                    sk = np.empty((stride + _LANES - 1, _LANES), np.float32)
                    hist = np.empty((stride + _LANES + 1, _LANES + 1), np.float32)
                _paeth_block(raw, i, prev, out, stride, sk, hist)
                prev = out[i + _LANES - 1]
                i += _LANES
                continue
        if (bpp == 1 and i + 4 <= rows and raw[i * s1] == 4 and raw[(i + 1) * s1] == 4
                and raw[(i + 2) * s1] == 4 and raw[(i + 3) * s1] == 4):
            # four Paeth rows of one byte per pixel (most rows of a camera frame): side by side
            _paeth_rows4(raw[i * s1 + 1:(i + 1) * s1], raw[(i + 1) * s1 + 1:(i + 2) * s1],
                         raw[(i + 2) * s1 + 1:(i + 3) * s1], raw[(i + 3) * s1 + 1:(i + 4) * s1],
                         prev, out[i], out[i + 1], out[i + 2], out[i + 3], stride)
            prev = out[i + 3]
            i += 4
            continue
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
        i += 1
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
