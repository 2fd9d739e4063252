"""Grey PNG frames decoded fast: libdeflate's inflation and a compiled PNG unfilter.

A 1280 x 400 px 8-bit camera frame takes libpng (imagecodecs' ``png_decode``) about 5.5 ms:
about 2 ms to inflate the zlib stream (zlib) and most of the rest to undo the PNG row filters
(Pillow writes nearly every row with the Paeth filter, which libpng does byte by byte for one
byte per pixel). Here the stream is inflated by libdeflate (imagecodecs' ``deflate_decode``
with the known output size: about 1.1 ms) and the filters are undone by :func:`png_unfilter`
(numba; 32 or 4 Paeth rows at a time, as a wavefront across them, the bytes moved into and out
of its skewed layout as 8 x 8 transposes of words: 0.75 ms), bit-identical to libpng and Pillow
(``tests/test_io.py``).

Only the plain case is taken: grey samples (colour type 0) of 8 or 16 bits, not interlaced,
without a transparency chunk; :func:`decode_grey_png` returns None for anything else, and the
caller decodes those with a general decoder. The filters are those of the PNG specification
(ISO/IEC 15948, section 9): for each byte ``x`` with ``a`` the byte ``bpp`` to its left, ``b``
the one above and ``c`` above-left (0 outside the image), the filter types 0-4 add nothing,
``a``, ``b``, ``floor((a + b) / 2)`` or the Paeth predictor of ``a, b, c``, modulo 256.
"""

from __future__ import annotations

import sys
from typing import Any

import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic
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
#: Fewer Paeth rows than this in a run go four (or one) at a time instead of as a wavefront
#: block with idle lanes (a block costs about as much as 12 rows four at a time).
_MIN_BLOCK = 12
#: The 8 x 8 transposes of words (:func:`_transpose8`) take byte ``j`` of a word as its bits
#: ``8 j .. 8 j + 7``: little-endian machines only (elsewhere the bytes move one by one).
_WORD_TILES = sys.byteorder == "little"


@numba.njit(cache=True, nogil=True, inline="always")
def _paeth_lanes(s: NDArray[np.uint8], p1: NDArray[np.float32], p2: NDArray[np.float32],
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
        v = np.float32(s[u - 1]) + pr
        x[u] = v - np.float32(256.0) if v >= np.float32(256.0) else v


@numba.njit(cache=True, nogil=True)
def _paeth_wave(sk: NDArray[np.uint8], above: NDArray[np.uint8], out8: NDArray[np.uint8],
                stride: int, steps: int, lanes: int) -> None:
    """The wavefront of :func:`_paeth_block`: ``out8[t, l]`` receives lane ``l + 1`` (row
    ``l`` of the block) at time ``t``; lane 0 is the row above, ``above``, byte ``t + 1`` at
    time ``t``."""
    p2 = np.zeros(lanes + 1, np.float32)  # time t - 2 (-2 at the start: nothing)
    p1 = np.zeros(lanes + 1, np.float32)  # time t - 1
    p1[0] = above[0]
    x = np.zeros(lanes + 1, np.float32)
    for t in range(steps):
        x[0] = above[t + 1] if t + 1 < stride else 0
        _paeth_lanes(sk[t], p1, p2, x, lanes)
        row = out8[t]
        for u in range(lanes):
            row[u] = np.uint8(x[u + 1])
        p2, p1, x = p1, x, p2  # (three buffers, no copies)


@intrinsic
def _load8(typingctx: Any, buf: Any, p: Any) -> Any:
    """Bytes ``p .. p + 7`` of the 1-D byte array ``buf`` as one word (little-endian: byte
    ``p`` lowest), in one unaligned load. The caller keeps ``p + 8 <= buf.size``."""
    sig = types.uint64(buf, p)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        word_ptr = ir.IntType(64).as_pointer()
        ptr = builder.bitcast(builder.gep(data, [args[1]]), word_ptr)
        return builder.load(ptr, align=1)

    return sig, codegen


@intrinsic
def _store8(typingctx: Any, buf: Any, p: Any, w: Any) -> Any:
    """The word ``w`` (uint64) into bytes ``p .. p + 7`` of the 1-D byte array ``buf``
    (little-endian), in one unaligned store. The caller keeps ``p + 8 <= buf.size``."""
    sig = types.void(buf, p, types.uint64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        word_ptr = ir.IntType(64).as_pointer()
        ptr = builder.bitcast(builder.gep(data, [args[1]]), word_ptr)
        builder.store(args[2], ptr, align=1)
        return context.get_dummy_value()

    return sig, codegen


@numba.njit(cache=True, nogil=True, inline="always")
def _swap(a: np.uint64, b: np.uint64, shift: np.uint64, mask: np.uint64
          ) -> tuple[np.uint64, np.uint64]:
    """One round of :func:`_transpose8`: the ``mask`` bytes of ``b`` swapped with those of
    ``a`` shifted down by ``shift`` bits."""
    t = ((a >> shift) ^ b) & mask
    return a ^ (t << shift), b ^ t


@numba.njit(cache=True, nogil=True, inline="always")
def _transpose8(w0: np.uint64, w1: np.uint64, w2: np.uint64, w3: np.uint64, w4: np.uint64,
                w5: np.uint64, w6: np.uint64, w7: np.uint64) -> tuple[np.uint64, ...]:
    """The 8 x 8 bytes of the words ``w0 .. w7`` (word ``k`` a row, its byte ``j`` column
    ``j``) transposed: word ``j`` holds byte ``j`` of each, in three rounds of swaps of 1-,
    2- and 4-byte blocks (24 swaps instead of 64 byte loads and stores)."""
    m1 = np.uint64(0x00FF00FF00FF00FF)
    m2 = np.uint64(0x0000FFFF0000FFFF)
    m4 = np.uint64(0x00000000FFFFFFFF)
    s1 = np.uint64(8)
    s2 = np.uint64(16)
    s4 = np.uint64(32)
    w0, w1 = _swap(w0, w1, s1, m1)
    w2, w3 = _swap(w2, w3, s1, m1)
    w4, w5 = _swap(w4, w5, s1, m1)
    w6, w7 = _swap(w6, w7, s1, m1)
    w0, w2 = _swap(w0, w2, s2, m2)
    w1, w3 = _swap(w1, w3, s2, m2)
    w4, w6 = _swap(w4, w6, s2, m2)
    w5, w7 = _swap(w5, w7, s2, m2)
    w0, w4 = _swap(w0, w4, s4, m4)
    w1, w5 = _swap(w1, w5, s4, m4)
    w2, w6 = _swap(w2, w6, s4, m4)
    w3, w7 = _swap(w3, w7, s4, m4)
    return w0, w1, w2, w3, w4, w5, w6, w7


@numba.njit(cache=True, nogil=True, inline="always")
def _transpose_tile(src: NDArray[np.uint8], p: int, pitch: int, dst: NDArray[np.uint8],
                    q: int, dpitch: int) -> None:
    """The 8 x 8 bytes at ``src[p + k pitch + j]`` into ``dst[q + j dpitch + k]`` (1-D byte
    arrays)."""
    w0, w1, w2, w3, w4, w5, w6, w7 = _transpose8(
        _load8(src, p), _load8(src, p + pitch), _load8(src, p + 2 * pitch),
        _load8(src, p + 3 * pitch), _load8(src, p + 4 * pitch), _load8(src, p + 5 * pitch),
        _load8(src, p + 6 * pitch), _load8(src, p + 7 * pitch))
    _store8(dst, q, w0)
    _store8(dst, q + dpitch, w1)
    _store8(dst, q + 2 * dpitch, w2)
    _store8(dst, q + 3 * dpitch, w3)
    _store8(dst, q + 4 * dpitch, w4)
    _store8(dst, q + 5 * dpitch, w5)
    _store8(dst, q + 6 * dpitch, w6)
    _store8(dst, q + 7 * dpitch, w7)


@numba.njit(cache=True, nogil=True)
def _paeth_block(raw: NDArray[np.uint8], i0: int, above: NDArray[np.uint8],
                 out: NDArray[np.uint8], stride: int, sk: NDArray[np.uint8],
                 out8: NDArray[np.uint8], nrows: int = _LANES) -> None:
    """Rows ``i0 .. i0 + nrows - 1`` of ``raw`` (``nrows <= _LANES``; lanes past them carry
    zeros and are not written), all Paeth-filtered with one byte per pixel,
    into ``out`` (``above``: the row before ``i0``): a wavefront across the rows, row ``l`` at
    byte ``t - l`` at time ``t``, so that its upper and upper-left bytes are done; the rows are
    the lanes of one vector. The filtered bytes are skewed into ``sk`` (time-major), the
    wavefront writes ``out8`` (time-major), and the bytes are written back; ``sk`` and ``out8``
    are scratch of ``(stride + _LANES - 1, _LANES)`` bytes. The same bytes as
    :func:`_paeth_row1` row by row.

    Skewed, row ``l``'s bytes are a row of ``raw`` read with a pitch one byte short of its
    rows' (and written back with a pitch one byte short of ``out``'s): where every row has its
    byte (times ``_LANES - 1 .. stride - 1``), 8 times of 8 rows move as one 8 x 8 transpose
    of words (:func:`_transpose8`), not as 64 bytes one by one."""
    lanes = _LANES
    s1 = stride + 1
    steps = stride + lanes - 1
    base0 = i0 * s1 + 1
    lo = min(lanes - 1, stride)  # from time lo on every lane is inside its row ...
    hi = max(stride, lo)  # ... up to time hi
    tiled = nrows - nrows % 8  # the rows that move as 8 x 8 tiles
    fs = sk.ravel()
    t = 0
    while t < steps:  # sk[t, l]: byte t - l of row i0 + l (0 outside the row)
        if _WORD_TILES and lo <= t and t + 8 <= hi:
            for g in range(0, tiled, 8):  # rows g .. g + 7, times t .. t + 7
                _transpose_tile(raw, base0 + t + g * stride, stride, fs, t * lanes + g, lanes)
            for u in range(tiled, lanes):
                for q in range(t, t + 8):
                    j = q - u
                    sk[q, u] = raw[base0 + u * s1 + j] if u < nrows and 0 <= j < stride else 0
            t += 8
            continue
        row = sk[t]
        for u in range(lanes):
            j = t - u
            row[u] = raw[base0 + u * s1 + j] if u < nrows and 0 <= j < stride else 0
        t += 1
    _paeth_wave(sk, above, out8, stride, steps, lanes)
    fo = out.ravel()
    f8 = out8.ravel()
    t = 0
    while t < steps:  # lane l at time t: byte t - l of row i0 + l
        if _WORD_TILES and lo <= t and t + 8 <= hi:
            for g in range(0, tiled, 8):
                _transpose_tile(f8, t * lanes + g, lanes, fo,
                                i0 * stride + t + g * (stride - 1), stride - 1)
            for u in range(tiled, nrows):
                for q in range(t, t + 8):
                    out[i0 + u, q - u] = out8[q, u]
            t += 8
            continue
        xr = out8[t]
        for u in range(nrows):
            j = t - u
            if 0 <= j < stride:
                out[i0 + u, j] = xr[u]
        t += 1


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
    sk = np.empty((0, _LANES), np.uint8)
    out8 = np.empty((0, _LANES), np.uint8)
    i = 0
    while i < rows:
        if bpp == 1:
            run = 0  # Paeth rows of one byte per pixel from row i on, up to _LANES
            while run < _LANES and i + run < rows and raw[(i + run) * s1] == 4:
                run += 1
            if run >= _MIN_BLOCK:  # most of a camera frame: 32 rows (fewer: idle lanes)
                if sk.shape[0] == 0:
                    sk = np.empty((stride + _LANES - 1, _LANES), np.uint8)
                    out8 = np.empty((stride + _LANES - 1, _LANES), np.uint8)
                _paeth_block(raw, i, prev, out, stride, sk, out8, run)
                prev = out[i + run - 1]
                i += run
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
    # the chunks through a memoryview (no copies for the CRCs; none of a single IDAT chunk)
    # and libdeflate's CRC-32 (0.006 ms for 340 kB against zlib's 0.08)
    view = memoryview(data)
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
        if critical and (imagecodecs.deflate_crc32(view[pos + 4:end])
                         != int.from_bytes(data[end:end + 4], "big")):
            raise PngFormatError(f"chunk {kind!r}: wrong CRC")
        if kind == b"tRNS":
            return None
        if kind == b"IDAT":
            parts.append(view[pos + 8:end])
        elif kind == b"IEND":
            break
        pos = end + 4
    if not parts or width == 0 or height == 0:
        raise PngFormatError("no image data")
    bpp = depth // 8
    stride = width * bpp
    size = height * (stride + 1)
    try:
        stream = parts[0] if len(parts) == 1 else b"".join(parts)
        inflated = imagecodecs.deflate_decode(stream, out=size)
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
