"""Frames in one container file: a TIFF stack, a video, a Phantom ``.cine`` (pims)."""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from .base import FrameReadError, FrameSource, _check_scale, _file_reason, _image_shape

__all__ = ["TiffStackSource", "VideoSource", "PimsSource"]

log = logging.getLogger("shearseg")


class _Collect(logging.Handler):
    """Collects the warnings a library logs (tifffile reports broken files this way)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


class _LazyHandle:
    """A file handle opened on first use, closed by ``close()`` or ``with``, never pickled.

    A pickled source (a Dask task) carries only its path; each worker opens the file itself.
    Subclasses implement ``_open_handle()``.
    """

    _handle: Any = None

    def _open_handle(self) -> Any:  # pragma: no cover - implemented by every subclass
        raise NotImplementedError

    def _open(self) -> Any:
        if self._handle is None:
            self._handle = self._open_handle()
        return self._handle

    def close(self) -> None:
        """Close the file (it is reopened if a frame is read again)."""
        handle, self._handle = self._handle, None
        if handle is not None and hasattr(handle, "close"):
            handle.close()

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_handle"] = None
        return state


class TiffStackSource(_LazyHandle, FrameSource):
    """A multi-page TIFF stack, one frame per page, read lazily with tifffile.

    Parameters
    ----------
    path : path
        The TIFF file.
    fps : float, optional
        Frame rate, 1/s.
    px_per_mm : float, optional
        Image scale, px/mm.

    Notes
    -----
    A truncated stack is never shortened silently: when the chain of pages breaks, the source
    keeps the number of frames recorded in the file's metadata (tifffile "shaped" or ImageJ
    stacks) or, when the file does not record it, one frame more than the readable pages, and
    reading a missing frame raises :class:`FrameReadError`. A page whose pixel data extends past
    the end of the file raises too. The file stays open while the source is used
    (:meth:`close` or ``with`` closes it); a pickled source reopens it on first use.

    A stack whose pixel data is one uncompressed block in page order (what tifffile writes,
    "shaped", and ImageJ stacks; see :meth:`_contiguous_block`) is read by offset: frame ``k``
    is the ``k``-th page-sized run of bytes after the first page's data, read with one
    ``os.pread``, without parsing its page (0.23 instead of 0.34 ms for a 1280 x 400 px uint8
    frame, conversion to float32 included). The values are those tifffile decodes. Other files
    (compressed, tiled, byte-swapped, or without such metadata) are read page by page.
    """

    def __init__(
        self, path: str | os.PathLike[str], *, fps: float | None = None,
        px_per_mm: float | None = None,
    ) -> None:
        self.path = Path(path)
        self.name = str(self.path)
        self.fps = _check_scale("fps", fps, self.name)
        self.px_per_mm = _check_scale("px_per_mm", px_per_mm, self.name)
        collect = _Collect()
        logger = logging.getLogger("tifffile")
        logger.addHandler(collect)
        try:
            tif = self._open()
            self._readable = len(tif.pages)
            if self._readable == 0:
                raise FrameReadError(self.path, None, "TIFF file has no pages")
            shape = tuple(tif.pages[0].shape)
            expected = self._expected_frames(tif, shape)
        except FrameReadError:
            raise
        except Exception as exc:
            raise FrameReadError(
                self.path, None, f"cannot read TIFF: {_file_reason(self.path, exc)}"
            ) from exc
        finally:
            logger.removeHandler(collect)
        broken = [m for m in collect.messages if "page" in m.lower() or "corrupt" in m.lower()]
        self._problem = "; ".join(collect.messages) if broken else ""
        if expected is not None and expected > self._readable:
            self._n = expected
            self._problem = self._problem or "pages missing"
        elif broken:
            self._n = self._readable + 1  # a frame is lost; how many is unknown
        else:
            self._n = self._readable
        self.shape = _image_shape(shape, self.name, 0)
        self._size = self.path.stat().st_size
        self._block = self._contiguous_block()

    def _contiguous_block(self) -> tuple[int, int, str, tuple[int, ...]] | None:
        """``(offset, bytes per frame, dtype, page shape)`` of a stack stored as one block.

        Only for a file read without any problem, written as a stack (tifffile "shaped" or
        ImageJ metadata), whose first page is uncompressed, untiled and in native byte order
        (``TiffPage.is_memmappable``), and whose pages' data follow each other from the first
        page's on, the last ending inside the file. Like tifffile's own reading of such series
        (and ``tifffile.memmap``), the layout is not checked page by page -- that would parse
        every page of a 10^6-frame file -- but on 9 pages spread over the file, including the
        second and the last: same shape, dtype and compression, data at
        ``offset + k * bytes per frame``. Otherwise None: frames are read page by page.
        """
        if self._problem or self._n != self._readable or not hasattr(os, "pread"):
            return None
        collect = _Collect()
        logger = logging.getLogger("tifffile")
        logger.addHandler(collect)
        try:
            tif = self._open()
            if not (tif.is_shaped or tif.is_imagej):
                return None
            page = tif.pages[0]
            if not page.is_memmappable or page.dtype is None:
                return None
            dtype = np.dtype(tif.byteorder + page.dtype.char)
            offset, stride, n = int(page.dataoffsets[0]), int(page.nbytes), self._readable
            if not dtype.isnative or stride != int(np.prod(page.shape)) * dtype.itemsize \
                    or offset + n * stride > self._size:
                return None
            for k in sorted({1, n - 1, *np.linspace(0, n - 1, 8).astype(int).tolist()}):
                if not 0 < k < n:
                    continue
                other = tif.pages[k]
                if tuple(other.shape) != tuple(page.shape) or other.dtype != page.dtype \
                        or other.compression != page.compression \
                        or tuple(other.dataoffsets)[:1] != (offset + k * stride,):
                    return None
        except Exception:  # anything unexpected: the page-by-page reader reports it per frame
            return None
        finally:
            logger.removeHandler(collect)
        if collect.messages:
            return None
        return offset, stride, dtype.str, tuple(int(s) for s in page.shape)

    @staticmethod
    def _expected_frames(tif: Any, page_shape: tuple[int, ...]) -> int | None:
        """Number of frames the file's metadata records (None when it records none)."""
        meta = getattr(tif, "imagej_metadata", None) or {}
        if "images" in meta:
            return int(meta["images"])
        if getattr(tif, "is_shaped", False):
            series = tuple(tif.series[0].shape)
            k = len(page_shape)
            if len(series) >= k and series[-k:] == page_shape:
                return int(np.prod(series[:-k], dtype=np.int64))
        return None

    def _open_handle(self) -> Any:
        import tifffile

        return tifffile.TiffFile(self.path)

    def __len__(self) -> int:
        return self._n

    def _read(self, k: int) -> Any:
        if k >= self._readable:
            raise FrameReadError(
                self.path, k, f"page missing: the TIFF is truncated or corrupt after "
                f"{self._readable} readable pages ({self._problem})"
            )
        if self._block is not None:
            offset, stride, dtype, shape = self._block
            start = offset + k * stride
            # pread: no seek, so tifffile's own use of the handle is undisturbed; a short read
            # (the file shrank since it was opened) is an error, never a partial frame
            data = os.pread(self._open().filehandle.fileno(), stride, start)
            if len(data) != stride:
                raise FrameReadError(
                    self.path, k, f"page data ends at byte {start + stride} but the file has "
                    f"{start + len(data)} bytes: the TIFF is truncated"
                )
            return np.frombuffer(data, dtype=dtype).reshape(shape)
        collect = _Collect()
        logger = logging.getLogger("tifffile")
        logger.addHandler(collect)
        try:
            page = self._open().pages[k]
            ends = [o + c for o, c in zip(page.dataoffsets, page.databytecounts, strict=True)]
            if ends and max(ends) > self._size:
                raise FrameReadError(
                    self.path, k, f"page data ends at byte {max(ends)} but the file has "
                    f"{self._size} bytes: the TIFF is truncated"
                )
            data = page.asarray()
        finally:
            logger.removeHandler(collect)
        if collect.messages:
            raise FrameReadError(self.path, k, "; ".join(collect.messages))
        return data


def _demux_errors(path: Path) -> str:
    """Errors ffmpeg reports while reading every video packet of ``path`` (no decoding)."""
    import subprocess

    import imageio_ffmpeg

    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-nostdin", "-v", "error", "-i", str(path),
           "-map", "0:v:0", "-c", "copy", "-f", "null", "-"]
    proc = subprocess.run(cmd, capture_output=True, text=True, errors="replace", check=False)
    lines = [ln.strip() for ln in proc.stderr.splitlines() if ln.strip()]
    if proc.returncode != 0 and not lines:
        lines = [f"ffmpeg exited with status {proc.returncode}"]
    return "; ".join(lines[:3])


def _avi_total_frames(path: Path) -> int:
    """``dwTotalFrames`` of an AVI main header (0 when absent or not an AVI file)."""
    with open(path, "rb") as fh:
        head = fh.read(8192)
    if head[:4] != b"RIFF" or head[8:12] != b"AVI ":
        return 0
    at = head.find(b"avih")
    if at < 0 or at + 8 + 20 > len(head):
        return 0
    return int(np.frombuffer(head, dtype="<u4", count=1, offset=at + 8 + 16)[0])


class VideoSource(_LazyHandle, FrameSource):
    """A video file (MP4, AVI, MOV, ...) read through imageio's ffmpeg plugin.

    Parameters
    ----------
    path : path
        The video file.
    fps : float, optional
        Frame rate, 1/s (default: the rate stored in the file). For high-speed recordings
        exported at a playback rate, give the true recording rate.
    px_per_mm : float, optional
        Image scale, px/mm.

    Notes
    -----
    The frames are counted exactly when the file is opened (every packet is read, none is
    decoded). A truncated or damaged file is never shortened silently: when ffmpeg reports an
    error while reading it, or when fewer frames can be read than the header records (the
    container's duration times its frame rate, or an AVI header's frame count, less 3 %), the
    source keeps the longer length and reading a frame past the readable ones raises
    :class:`FrameReadError`. Reading in order is fast; random access
    seeks. Lossy codecs alter the images: keep the originals for quantitative work.
    """

    def __init__(
        self, path: str | os.PathLike[str], *, fps: float | None = None,
        px_per_mm: float | None = None,
    ) -> None:
        self.path = Path(path)
        self.name = str(self.path)
        self.px_per_mm = _check_scale("px_per_mm", px_per_mm, self.name)
        try:
            import imageio_ffmpeg

            meta = self._open().get_meta_data()
            self._readable = int(imageio_ffmpeg.count_frames_and_secs(str(self.path))[0])
            errors = _demux_errors(self.path)
        except Exception as exc:
            raise FrameReadError(
                self.path, None, f"cannot read video: {_file_reason(self.path, exc)}"
            ) from exc
        if self._readable == 0:
            raise FrameReadError(self.path, None, f"video has no readable frames {errors}".strip())
        width, height = meta["size"]
        self.shape = (int(height), int(width))
        file_fps = meta.get("fps")
        duration = meta.get("duration")
        expected = 0
        if file_fps and duration and np.isfinite(file_fps * duration):
            expected = int(round(float(file_fps) * float(duration)))
        if self.path.suffix.lower() == ".avi":  # AVI headers record the number of frames
            expected = max(expected, _avi_total_frames(self.path))
        self._problem = ""
        self._n = self._readable
        if expected and self._readable < 0.97 * expected - 1:
            self._problem = (
                f"only {self._readable} frames are readable but the file's header records "
                f"about {expected}"
            )
            self._n = expected
        if errors:
            self._problem = f"{self._problem}; ffmpeg: {errors}" if self._problem else errors
            self._n = max(self._n, self._readable + 1)
        self.fps = _check_scale("fps", fps if fps is not None else file_fps, self.name)

    def _open_handle(self) -> Any:
        import imageio.v2 as iio2

        return iio2.get_reader(self.path, format="FFMPEG")

    def __len__(self) -> int:
        return self._n

    def _read(self, k: int) -> Any:
        if k >= self._readable:
            raise FrameReadError(
                self.path, k, f"frame missing: the video is truncated or damaged after "
                f"{self._readable} readable frames ({self._problem})"
            )
        return self._open().get_data(k)


class PimsSource(_LazyHandle, FrameSource):
    """Any file pims can open, in particular Phantom high-speed ``.cine`` files.

    Parameters
    ----------
    path : path
        The file.
    fps : float, optional
        Frame rate, 1/s (default: ``frame_rate`` reported by the pims reader, if any).
    px_per_mm : float, optional
        Image scale, px/mm.

    Notes
    -----
    Integer frames are divided by the maximum of their dtype, so a 12-bit camera stored as
    uint16 gives frames in [0, 1/16]; detection is insensitive to this overall scale.
    """

    def __init__(
        self, path: str | os.PathLike[str], *, fps: float | None = None,
        px_per_mm: float | None = None,
    ) -> None:
        self.path = Path(path)
        self.name = str(self.path)
        self.px_per_mm = _check_scale("px_per_mm", px_per_mm, self.name)
        try:
            reader = self._open()
            self._n = len(reader)
            shape = tuple(reader.frame_shape)
            file_fps = getattr(reader, "frame_rate", None)
        except Exception as exc:
            raise FrameReadError(
                self.path, None, f"cannot read with pims: {_file_reason(self.path, exc)}"
            ) from exc
        if self._n == 0:
            raise FrameReadError(self.path, None, "file has no frames")
        self.shape = _image_shape(shape, self.name, 0)
        if fps is None and file_fps is not None:
            try:
                fps = float(file_fps) if float(file_fps) > 0 else None
            except (TypeError, ValueError):
                fps = None
        self.fps = _check_scale("fps", fps, self.name)

    def _open_handle(self) -> Any:
        import pims

        return pims.open(str(self.path))

    def __len__(self) -> int:
        return self._n

    def _read(self, k: int) -> Any:
        return np.asarray(self._open()[k])
