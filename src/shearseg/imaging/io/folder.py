"""Frames stored one per file: :class:`ImageFolderSource`, its name pattern and ``synth.json``."""

from __future__ import annotations

import io
import logging
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...errors import InputError
from ._png import decode_grey_png
from .base import (
    IMAGE_SUFFIXES,
    FrameReadError,
    FrameSource,
    _check_scale,
    _file_reason,
    _image_shape,
    _natural_key,
    _trailing_number,
)

__all__ = ["ImageFolderSource", "dominant_pattern", "synth_description"]

log = logging.getLogger("shearseg")


def _pattern(path: Path) -> str:
    """The name with its last number replaced by ``#`` (``frame_0012.png`` -> ``frame_#.png``)."""
    return re.sub(r"\d+(?=\D*$)", "#", path.name)


def dominant_pattern(files: Sequence[Path]) -> tuple[list[Path], list[Path]]:
    """Split ``files`` into those of the most common name pattern (with a number) and the rest.

    Examples
    --------
    >>> names = ["frame_1.png", "frame_2.png", "frame_10.png", "background.png",
    ...          "frame_2 (copy).png"]
    >>> keep, out = dominant_pattern([Path(n) for n in names])
    >>> [f.name for f in keep], [f.name for f in out]
    (['frame_1.png', 'frame_2.png', 'frame_10.png'], ['background.png', 'frame_2 (copy).png'])
    """
    from collections import Counter

    patterns = [_pattern(f) for f in files]
    counts = Counter(p for p in patterns if "#" in p)
    if not counts:
        return list(files), []
    best, n = counts.most_common(1)[0]
    if n < 2:
        return list(files), []
    keep = [f for f, p in zip(files, patterns, strict=True) if p == best]
    return keep, [f for f, p in zip(files, patterns, strict=True) if p != best]


def synth_description(folder: str | os.PathLike[str]) -> dict[str, Any]:
    """The content of ``folder/synth.json`` (written by ``shearseg synth``), or ``{}``.

    Raises
    ------
    InputError
        When the file exists but is not a JSON object.
    """
    import json

    path = Path(folder) / "synth.json"
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read the synthetic movie's description: {exc}") from exc
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a JSON object")
    return data



#: Files a sequential reader of a folder asks the kernel to read ahead (``posix_fadvise``
#: ``WILLNEED``): a file's first read waits for the disk, since the kernel's read-ahead never
#: crosses into the next file. On the benchmarks' machine a 340 kB PNG frame not in the page
#: cache took 5.2 ms (median; mean 8.3) to read against 0.3 from the cache: more than its
#: decoding, on every frame of a movie too large to stay cached. 0 switches it off.
READ_AHEAD_FILES = 4


def _advise_willneed(path: Path) -> None:
    """Ask the kernel to read ``path`` into the page cache in the background (returns at once;
    errors are left to the read of the file)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_WILLNEED)
    except OSError:
        pass
    finally:
        os.close(fd)


class ImageFolderSource(FrameSource):
    """Frames stored one per file (PNG, TIFF, JPEG, BMP), in natural order of the file names.

    Parameters
    ----------
    files : sequence of path
        The image files, in frame order (see :meth:`from_folder`).
    fps : float, optional
        Frame rate, 1/s.
    px_per_mm : float, optional
        Image scale, px/mm.
    name : str, optional
        Name of the source (default: the folder).

    Notes
    -----
    ``frame_index`` is the trailing number of each file name (``frame_000123.png`` -> 123) when
    every name has one and they are distinct; otherwise the position. Numbers missing from the
    sequence (a file lost between ``frame_2`` and ``frame_4``) are listed by
    :attr:`missing_frames` and logged as a warning when the folder is opened. The shape is read
    from the first file's header; each frame is checked against it when read. Frames read one
    after another (positions ``k``, ``k + 1``, ...) have the next :data:`READ_AHEAD_FILES`
    files read ahead in the background by the kernel, while the current frame is processed.
    """

    def __init__(
        self, files: Sequence[str | os.PathLike[str]], *, fps: float | None = None,
        px_per_mm: float | None = None, name: str | None = None,
    ) -> None:
        self.files = [Path(f) for f in files]
        #: image files of the folder left out as not frames (see :meth:`from_folder`)
        self.left_out: list[Path] = []
        if not self.files:
            raise InputError(
                f"{name or 'image folder'}: no image files ({', '.join(IMAGE_SUFFIXES)})"
            )
        self.name = name or str(self.files[0].parent)
        self.fps = _check_scale("fps", fps, self.name)
        self.px_per_mm = _check_scale("px_per_mm", px_per_mm, self.name)
        numbers = [_trailing_number(f) for f in self.files]
        if all(n is not None for n in numbers) and len(set(numbers)) == len(numbers):
            self._index = np.array(numbers, dtype=np.int64)
        else:
            self._index = np.arange(len(self.files), dtype=np.int64)
        self.shape = self._header_shape(0)
        gaps = self.missing_frames
        if gaps.size:
            log.warning(
                "%s: %d frame number(s) missing from the file names between %d and %d "
                "(first: %s); frame_index keeps the true numbers", self.name, gaps.size,
                int(self._index.min()), int(self._index.max()),
                ", ".join(str(int(g)) for g in gaps[:5]),
            )

    @property
    def missing_frames(self) -> NDArray[np.int64]:
        """Frame numbers absent from the file names between the first and the last."""
        idx = np.sort(self._index)
        if idx.size < 2:
            return np.zeros(0, dtype=np.int64)
        return np.setdiff1d(np.arange(idx[0], idx[-1] + 1, dtype=np.int64), idx)

    @classmethod
    def from_folder(
        cls, folder: str | os.PathLike[str], *, fps: float | None = None,
        px_per_mm: float | None = None,
    ) -> ImageFolderSource:
        """The image files of ``folder`` that follow its dominant name pattern, sorted naturally.

        Hidden files are skipped. The pattern of a name is the name with its last number
        replaced by ``#`` (``frame_000123.png`` -> ``frame_#.png``); the files of the most
        common pattern are the frames, and the others (``background.png``,
        ``frame_000005 (copy).png``) are left out, listed in :attr:`left_out` and in a warning.
        Without ``fps``/``px_per_mm`` they are read from a ``synth.json`` in the folder (written
        by ``shearseg synth``), when there is one.
        """
        folder = Path(folder)
        files = sorted(
            (
                f for f in folder.iterdir()
                if f.suffix.lower() in IMAGE_SUFFIXES and not f.name.startswith(".")
                and f.is_file()
            ),
            key=_natural_key,
        )
        if not files:
            raise InputError(
                f"{folder}: no image files found (expected {', '.join(IMAGE_SUFFIXES)})"
            )
        files, left_out = dominant_pattern(files)
        if fps is None or px_per_mm is None:
            described = synth_description(folder)
            fps = fps if fps is not None else described.get("fps")
            px_per_mm = px_per_mm if px_per_mm is not None else described.get("px_per_mm")
        src = cls(files, fps=fps, px_per_mm=px_per_mm, name=str(folder))
        src.left_out = left_out
        if left_out:
            log.warning("%s: %d file(s) left out that do not follow the frames' name pattern %r:"
                        " %s", folder, len(left_out), _pattern(files[0]),
                        ", ".join(f.name for f in left_out[:5])
                        + (" ..." if len(left_out) > 5 else ""))
        return src

    def _header_shape(self, k: int) -> tuple[int, int]:
        f = self.files[k]
        try:
            if f.suffix.lower() in (".tif", ".tiff"):
                import tifffile

                with tifffile.TiffFile(f) as tif:
                    shape = tif.pages[0].shape
            else:
                import imageio.v3 as iio

                shape = iio.improps(f, plugin="pillow").shape
        except Exception as exc:
            raise FrameReadError(
                f, int(self._index[k]), f"cannot read image header: {_file_reason(f, exc)}"
            ) from exc
        return _image_shape(shape, str(f), int(self._index[k]))

    def __len__(self) -> int:
        return len(self.files)

    @property
    def frame_index(self) -> NDArray[np.int64]:
        return self._index

    def _where(self, k: int) -> str:
        return str(self.files[k])

    def __getstate__(self) -> dict[str, Any]:
        # the read-ahead's position is this process's: a worker starts its own
        state = self.__dict__.copy()
        state.pop("_last_read", None)
        state.pop("_ahead", None)
        return state

    def _read_ahead(self, k: int) -> None:
        """After position ``k`` directly follows the last one read: files up to ``k +``
        :data:`READ_AHEAD_FILES` are asked for (each once)."""
        last, self._last_read = getattr(self, "_last_read", -2), k
        if k != last + 1 or READ_AHEAD_FILES <= 0 or not hasattr(os, "posix_fadvise"):
            self._ahead = k + 1
            return
        stop = min(k + 1 + READ_AHEAD_FILES, len(self.files))
        for j in range(max(k + 1, getattr(self, "_ahead", 0)), stop):
            _advise_willneed(self.files[j])
        self._ahead = max(stop, getattr(self, "_ahead", 0))

    def _read(self, k: int) -> Any:
        f = self.files[k]
        self._read_ahead(k)
        if f.suffix.lower() in (".tif", ".tiff"):
            import tifffile

            return tifffile.imread(f, key=0)
        if f.suffix.lower() == ".png":
            # unbuffered: 0.02 ms for a 340 kB file against Path.read_bytes' 0.075 (its
            # buffered reader copies the data once more)
            with open(f, "rb", buffering=0) as fh:
                data = fh.read()
            if _plain_grey_png(data):
                # grey PNGs (8/16-bit, the usual camera frames): libdeflate and a compiled
                # unfilter (._png), bit-identical to Pillow and libpng (tested): 3.7 ms for
                # 1280 x 400 px against libpng's 5.6 and Pillow's 6.4; libpng (imagecodecs)
                # for the interlaced ones
                out = decode_grey_png(data)
                if out is not None:
                    return out
                import imagecodecs

                return imagecodecs.png_decode(data)
            # colour, palette, 1/2/4-bit or transparent PNGs: Pillow, as imageio returns them
            from PIL import Image

            with Image.open(io.BytesIO(data)) as im:
                im.load()
                if im.mode in ("L", "I;16") and "transparency" not in im.info:
                    return np.asarray(im)
        import imageio.v3 as iio

        return iio.imread(f, plugin="pillow")


#: The PNG signature (the first 8 bytes of every PNG file).
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _plain_grey_png(data: bytes) -> bool:
    """True for a PNG of grey samples of 8 or 16 bits without a transparency chunk (``tRNS``).

    Reads the header (``IHDR``, colour type 0, bit depth 8 or 16) and the chunks before the
    image data; anything else, a damaged file included, is False (the general reader then
    reports it).
    """
    if len(data) < 33 or data[:8] != _PNG_SIGNATURE or data[12:16] != b"IHDR":
        return False
    if data[25] != 0 or data[24] not in (8, 16):  # colour type 0: grey; bit depth
        return False
    pos = 8
    while pos + 8 <= len(data):
        n = int.from_bytes(data[pos:pos + 4], "big")
        kind = data[pos + 4:pos + 8]
        if kind == b"IDAT":
            return True
        if kind == b"tRNS":
            return False
        pos += 12 + n  # length, type, data, CRC
    return False
