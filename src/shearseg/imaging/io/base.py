"""The frame-source interface: :class:`FrameSource`, :class:`FrameSubset`, grey conversion."""

from __future__ import annotations

import abc
import logging
import os
import re
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...errors import InputError, check_positive
from ._convert import unit_float

__all__ = ["Frame", "FrameReadError", "FrameSource", "FrameSubset", "to_gray_float",
           "IMAGE_SUFFIXES", "VIDEO_SUFFIXES"]

Frame = NDArray[np.float32]
log = logging.getLogger("shearseg")

#: File suffixes read as still images (a folder of frames).
IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp")
#: File suffixes read as video through imageio/ffmpeg.
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".wmv")

_LUMA = np.array([0.299, 0.587, 0.114])


class FrameReadError(InputError):
    """A frame that cannot be read; names the file and the frame number.

    Attributes
    ----------
    path : str
        The file (or the source name) that failed.
    frame : int or None
        Original frame number of the frame that failed.
    """

    def __init__(self, path: str | os.PathLike[str], frame: int | None, reason: str) -> None:
        self.path = str(path)
        self.frame = None if frame is None else int(frame)
        self.reason = reason
        where = f"{self.path}: frame {self.frame}" if frame is not None else self.path
        super().__init__(f"{where}: {reason}")

    def __reduce__(self) -> tuple[Any, ...]:  # picklable across Dask workers
        return (type(self), (self.path, self.frame, self.reason))


def to_gray_float(image: Any, *, where: str = "frame", frame: int | None = None) -> Frame:
    """Convert an image array to a 2-D float32 grayscale frame in [0, 1].

    Parameters
    ----------
    image : array_like
        2-D grayscale, or 3-D with 1 (grey), 3 (RGB) or 4 (RGBA, alpha ignored) channels last.
        Integer dtypes are divided by the maximum of their dtype (uint8 by 255, uint16 by
        65535), booleans map to 0/1, floats must already lie in [0, 1].
    where, frame : str, int
        File and frame number named in the error message.

    Returns
    -------
    ndarray of float32, shape (rows, cols)

    Raises
    ------
    FrameReadError
        For any other shape, a non-numeric dtype, or float values outside [0, 1] or not finite.

    Examples
    --------
    >>> to_gray_float(np.array([[0, 255]], dtype=np.uint8))
    array([[0., 1.]], dtype=float32)
    >>> to_gray_float(np.full((1, 1, 3), 65535, dtype=np.uint16))
    array([[1.]], dtype=float32)
    """
    arr = np.asarray(image)
    if arr.ndim == 3 and arr.shape[-1] in (1, 3, 4):
        channels = arr.shape[-1]
    elif arr.ndim == 2:
        channels = 0
    else:
        raise FrameReadError(
            where, frame, f"image of shape {arr.shape}: expected (rows, cols) grayscale or "
            "(rows, cols, 1|3|4) colour"
        )
    if channels in (0, 1) and arr.dtype in (np.uint8, np.uint16) and arr.size:
        # fast path (the usual camera frame): one compiled float32 division a sample (._convert:
        # 0.11 ms for 1280 x 400 px, numpy's cast-then-divide 0.19, the float64 path 2.5);
        # bit-identical to the float64 path below for every uint8 and uint16 value (checked
        # exhaustively in the tests: float32 division is correctly rounded)
        grey = arr if channels == 0 else arr[..., 0]
        return unit_float(grey)
    if arr.dtype == np.bool_:
        out = arr.astype(np.float64)
    elif np.issubdtype(arr.dtype, np.integer):
        info = np.iinfo(arr.dtype)
        out = arr.astype(np.float64) / float(info.max)
        if info.min < 0:
            out = np.clip(out, 0.0, 1.0)
    elif np.issubdtype(arr.dtype, np.floating):
        out = arr.astype(np.float64)
        if not np.all(np.isfinite(out)):
            raise FrameReadError(where, frame, "image has NaN or infinite values")
        lo, hi = (float(out.min()), float(out.max())) if out.size else (0.0, 0.0)
        if lo < 0.0 or hi > 1.0:
            raise FrameReadError(
                where, frame, f"float image values in [{lo:g}, {hi:g}]: expected [0, 1] "
                "(rescale the images, or save them as integers)"
            )
    else:
        raise FrameReadError(where, frame, f"image dtype {arr.dtype}: expected numbers")
    if channels == 1:
        out = out[..., 0]
    elif channels in (3, 4):
        out = out[..., :3] @ _LUMA
    if out.size == 0:
        raise FrameReadError(where, frame, f"empty image of shape {arr.shape}")
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def _reason(exc: BaseException, limit: int = 300) -> str:
    """One line describing an exception from a reader (their messages can be pages long)."""
    text = str(exc).strip().splitlines()
    first = text[0] if text else ""
    if len(first) > limit:
        first = first[: limit - 3] + "..."
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__


#: The format and first bytes of each image suffix: a file so named without them is not of
#: that format (a reader's own message would name its internals instead).
_TIFF_SIGNATURES = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")
_SIGNATURES = {
    ".png": ("PNG", (b"\x89PNG\r\n\x1a\n",)),
    ".tif": ("TIFF", _TIFF_SIGNATURES),
    ".tiff": ("TIFF", _TIFF_SIGNATURES),
}


def _file_reason(path: str | os.PathLike[str], exc: BaseException) -> str:
    """Why the file ``path`` could not be read: empty, or not the format its suffix names.

    Falls back on the reader's exception (:func:`_reason`) when the file looks like its format.
    """
    p = Path(path)
    try:
        size = p.stat().st_size
        with p.open("rb") as fh:
            head = fh.read(8)
    except OSError:
        return _reason(exc)
    if size == 0:
        return "the file is empty (0 bytes)"
    fmt, signatures = _SIGNATURES.get(p.suffix.lower(), ("", ()))
    if signatures and not head.startswith(signatures):
        return f"not a {fmt} file (it starts with {head!r}, not the {fmt} signature)"
    return _reason(exc)


def _positions(index: Any, n: int, what: str) -> NDArray[np.int64]:
    """Positions selected by a slice or a sequence of ints (negative counted from the end)."""
    if isinstance(index, slice):
        # the range of the slice only: np.arange(n)[index] would build all n positions, 8 MB per
        # chunk of a 10^6-frame movie
        return np.arange(*index.indices(n), dtype=np.int64)
    pos = np.asarray(index)
    if pos.dtype == np.bool_:
        if pos.shape != (n,):
            raise IndexError(f"{what}: boolean mask of length {pos.size} for {n} frames")
        return np.flatnonzero(pos).astype(np.int64)
    if pos.ndim != 1 or not (pos.size == 0 or np.issubdtype(pos.dtype, np.integer)):
        raise TypeError(f"{what}: frames are selected by an int, a slice or a list of ints")
    pos = pos.astype(np.int64)
    bad = (pos < -n) | (pos >= n)
    if np.any(bad):
        raise IndexError(f"{what}: position {int(pos[bad][0])} out of range for {n} frames")
    return np.where(pos < 0, pos + n, pos)


class FrameSource(abc.ABC):
    """A sequence of 2-D float32 grayscale frames in [0, 1], read lazily.

    Subclasses implement ``__len__`` and ``_read(k)`` (frame at position ``k`` as any array that
    :func:`to_gray_float` accepts) and set the attributes ``shape`` (rows, cols, px), ``fps``
    (frames per second or None), ``px_per_mm`` (px/mm or None) and ``name``; they may override
    :attr:`frame_index` and ``_where(k)`` (the file named in error messages).
    """

    shape: tuple[int, int]
    fps: float | None
    px_per_mm: float | None
    name: str

    @abc.abstractmethod
    def __len__(self) -> int:
        """Number of frames."""

    @abc.abstractmethod
    def _read(self, k: int) -> Any:
        """Frame at position ``k`` (0 <= k < len) as an image array; may raise anything."""

    @property
    def frame_index(self) -> NDArray[np.int64]:
        """Original frame number of each position (default ``0 .. len - 1``)."""
        return np.arange(len(self), dtype=np.int64)

    def _where(self, k: int) -> str:
        return self.name

    def _numbered_by_position(self) -> bool:
        """True when ``frame_index`` is the default, ``0 .. len - 1``."""
        return type(self).frame_index is FrameSource.frame_index

    def _frame_number(self, k: int) -> int:
        """Original frame number of position ``k``."""
        if self._numbered_by_position():
            # without building frame_index: np.arange(len) per frame cost 0.33 ms a frame for a
            # 10^6-frame movie (more than reading a TIFF page)
            return int(k)
        return int(self.frame_index[k])

    def read_frame(self, k: int) -> Frame:
        """Frame at position ``k`` as float32 grayscale in [0, 1] (see :meth:`__getitem__`)."""
        number = self._frame_number(k)
        try:
            raw = self._read(k)
        except FrameReadError:
            raise
        except Exception as exc:  # readers raise many types for corrupt data
            raise FrameReadError(
                self._where(k), number, f"cannot read frame: {_file_reason(self._where(k), exc)}"
            ) from exc
        frame = to_gray_float(raw, where=self._where(k), frame=number)
        shape = getattr(self, "shape", None)
        if shape is not None and frame.shape != tuple(shape):
            raise FrameReadError(
                self._where(k), number, f"frame shape {frame.shape} differs from the source "
                f"shape {tuple(shape)} (rows, cols)"
            )
        return frame

    def __getitem__(self, index: Any) -> Any:
        """``src[i]`` -> frame (float32, 2-D); ``src[a:b]`` or ``src[[i, j]]`` -> sub-source."""
        if isinstance(index, int | np.integer):
            n = len(self)
            k = int(index)
            if not -n <= k < n:
                raise IndexError(f"{self.name}: frame position {k} out of range for {n} frames")
            return self.read_frame(k % n)
        return FrameSubset(self, _positions(index, len(self), self.name))

    def __iter__(self) -> Iterator[Frame]:
        for k in range(len(self)):
            yield self.read_frame(k)

    def __repr__(self) -> str:
        rows, cols = self.shape
        fps = "None" if self.fps is None else f"{self.fps:g}"
        ppm = "None" if self.px_per_mm is None else f"{self.px_per_mm:g}"
        return (
            f"{type(self).__name__}({self.name!r}, frames={len(self)}, shape=({rows}, {cols}) px,"
            f" fps={fps} 1/s, px_per_mm={ppm})"
        )


class FrameSubset(FrameSource):
    """Lazy selection of the frames of a parent source (what ``src[a:b]`` returns).

    Parameters
    ----------
    parent : FrameSource
        The source the frames come from.
    positions : sequence of int
        Positions in ``parent`` (already in range).
    """

    def __init__(self, parent: FrameSource, positions: Sequence[int] | NDArray[np.int64]):
        if isinstance(parent, FrameSubset):  # flatten nested selections
            inner: FrameSubset = parent
            positions = inner._pos[np.asarray(positions, dtype=np.int64)]
            parent = inner.parent
        self.parent: FrameSource = parent
        self._pos: NDArray[np.int64] = np.asarray(positions, dtype=np.int64)
        self.shape = parent.shape
        self.fps = parent.fps
        self.px_per_mm = parent.px_per_mm
        self.name = parent.name

    def __len__(self) -> int:
        return int(self._pos.size)

    @property
    def frame_index(self) -> NDArray[np.int64]:
        if self.parent._numbered_by_position():  # not all numbers of the movie for a chunk
            return self._pos.copy()
        return self.parent.frame_index[self._pos]

    def read_frame(self, k: int) -> Frame:
        return self.parent.read_frame(int(self._pos[k]))

    def _read(self, k: int) -> Any:  # pragma: no cover - read_frame delegates
        return self.parent._read(int(self._pos[k]))

    def _where(self, k: int) -> str:
        return self.parent._where(int(self._pos[k]))


# ============================================================================================
# Readers
# ============================================================================================


def _natural_key(path: Path) -> list[Any]:
    """Sort key that orders ``frame2`` before ``frame10``."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def _trailing_number(path: Path) -> int | None:
    m = re.search(r"(\d+)\D*$", path.stem)
    return int(m.group(1)) if m else None


def _check_scale(name: str, value: float | None, where: str) -> float | None:
    return None if value is None else check_positive(name, value, where)


def _image_shape(shape: Sequence[int], where: str, frame: int | None) -> tuple[int, int]:
    """(rows, cols) of an image array shape, grey or colour."""
    if len(shape) == 2 or (len(shape) == 3 and shape[-1] in (1, 3, 4)):
        return int(shape[0]), int(shape[1])
    raise FrameReadError(
        where, frame, f"image of shape {tuple(shape)}: expected (rows, cols) or (rows, cols, 1|3|4)"
    )
