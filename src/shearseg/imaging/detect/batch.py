"""Detection over a movie: frame selection, the appearance learned once, batches and files.

:func:`detect_frames` and :func:`detect_to_file` learn the beads' appearance from a sample of the
selected frames (:func:`~shearseg.imaging.detect.learn_appearance`) unless one is given, then
detect every frame with that one fixed :class:`~shearseg.imaging.detect.Detector`. Units: pixels
and frames.
"""

from __future__ import annotations

import functools
import json
import logging
import os
import time
import warnings
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from ..._io import atomic_path
from ...errors import InputError
from .detector import Detector, _arrays_to_frame
from .templates import Appearance, load_appearance

__all__ = ["DetectionResult", "OnError", "detect_frames", "detect_to_file", "parse_frames",
           "resolve_appearance", "templates_path"]

log = logging.getLogger("shearseg.detect")

OnError = Literal["raise", "skip"]



def parse_frames(spec: str | slice | Iterable[int] | None, n: int) -> list[int]:
    """Positions (0-based, in the source) selected by ``spec``, with Python's slice semantics.

    Parameters
    ----------
    spec : str, slice, iterable of int or None
        ``None`` for all frames; ``"A:B"`` / ``"A:B:STEP"`` / ``"A:"`` / ``":B"`` (a Python
        slice of the positions, end excluded; negative values count from the end, so ``"-10:"``
        is the last ten frames); ``"N"`` is frame ``N`` alone, as ``frames[N]`` in Python
        (``"-1"`` the last one); a slice object; or explicit positions.
    n : int
        Number of frames in the source.

    Raises
    ------
    InputError
        Naming ``frames``: not integers, a zero step, a selection that is empty, or an explicit
        bound outside the source. Unlike a Python slice, a range that runs past the end is NOT
        cut silently (``190:500`` on 200 frames would give 10 frames without a word): the
        message says how many frames there are and suggests ``A:`` for "to the end".

    Examples
    --------
    >>> parse_frames("2:5", 10), parse_frames("-2:", 10), parse_frames(None, 3)
    ([2, 3, 4], [8, 9], [0, 1, 2])
    >>> parse_frames("3", 10), parse_frames("-1", 10), parse_frames("::4", 10)
    ([3], [9], [0, 4, 8])
    >>> parse_frames("190:500", 200)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    shearseg.errors.InputError: frames = '190:500': the source has 200 frames ...past the end...
    """
    if spec is None:
        return list(range(n))
    if isinstance(spec, slice):
        return list(range(n))[spec]
    if isinstance(spec, str):
        text = spec.strip()
        parts = text.split(":")
        usage = "expected A:B, A:B:STEP, A:, :B or a single frame N (integers, end excluded)"
        try:
            vals = [int(p) if p.strip() else None for p in parts]
        except ValueError as exc:
            raise InputError(f"frames = {spec!r}: {usage}") from exc
        if len(vals) > 3 or (len(vals) == 1 and vals[0] is None):
            raise InputError(f"frames = {spec!r}: {usage}")
        where = (f"the source has {n} frames (positions 0 to {n - 1}, or {-n} to -1)")
        if len(vals) == 1:  # frames[N]: one frame, and an index outside is an error
            i = vals[0]
            assert i is not None
            if not -n <= i < n:
                raise InputError(f"frames = {spec!r}: {where}")
            return [i % n]
        if len(vals) == 3 and vals[2] == 0:
            raise InputError(f"frames = {spec!r}: step must not be zero")
        start, stop = vals[0], vals[1]
        if start is not None and not -n <= start < n:
            raise InputError(f"frames = {spec!r}: {where}; start {start} is outside")
        if stop is not None and not -n <= stop <= n:
            hint = f" (use '{start}:' for the frames from {start} to the end)" if start \
                is not None else f" (use ':' or nothing for all {n})"
            raise InputError(f"frames = {spec!r}: {where}; stop {stop} is past the end{hint}")
        sel = list(range(n))[slice(*vals)]
        if not sel:
            raise InputError(f"frames = {spec!r}: selects no frame of a source of {n} frames")
        return sel
    sel = [int(i) for i in spec]
    bad = [i for i in sel if not -n <= i < n]
    if bad:
        raise InputError(f"frames: position(s) {bad[:5]} outside a source of {n} frames")
    return [i % n for i in sel]


@dataclass(frozen=True)
class DetectionResult:
    """Features found in a batch of frames, and the frames that were skipped.

    Attributes
    ----------
    features : DataFrame
        Features table (see :class:`Detector`), with ``attrs["shearseg"]`` metadata.
    skipped : DataFrame
        One row per skipped frame: ``frame`` (int64, original frame number), ``error`` (str).
    n_frames : int
        Number of frames requested.
    elapsed_s : float
        Wall time, s.
    attrs : dict
        Table metadata (``frame_shape``, ``fps``, ``px_per_mm``, diameters, ``source``).
    counts : dict, optional
        Detections per size when the features were streamed to a file (:func:`detect_to_file`).
    appearance : Appearance, optional
        The learned templates the frames were detected with (None: the analytic kernels).
    warnings : tuple of str
        What looked wrong (diameters, sizes almost never found, a low coverage).
    """

    features: pd.DataFrame
    skipped: pd.DataFrame
    n_frames: int
    elapsed_s: float = 0.0
    attrs: dict[str, Any] = field(default_factory=dict)
    counts: dict[str, int] | None = None
    appearance: Appearance | None = None
    warnings: tuple[str, ...] = ()

    @property
    def n_detected(self) -> dict[str, int]:
        """Number of detections per size (``counts`` when the features were streamed)."""
        if self.counts is not None:
            return dict(self.counts)
        vc = self.features["size"].value_counts()
        return {s: int(vc.get(s, 0)) for s in ("S", "L")}

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (what ``shearseg detect`` prints)."""
        n_ok = self.n_frames - len(self.skipped)
        return {
            "frames": self.n_frames,
            "frames_detected": n_ok,
            "frames_skipped": len(self.skipped),
            "skipped": [{"frame": int(f), "error": e} for f, e in
                        zip(self.skipped["frame"], self.skipped["error"], strict=True)][:20],
            "features_S": self.n_detected["S"],
            "features_L": self.n_detected["L"],
            "per_frame_S": self.n_detected["S"] / max(n_ok, 1),
            "per_frame_L": self.n_detected["L"] / max(n_ok, 1),
            "frames_per_s": self.n_frames / self.elapsed_s if self.elapsed_s > 0 else None,
            "appearance": None if self.appearance is None else self.appearance.to_dict(),
            "warnings": list(self.warnings),
        }

    def summary(self) -> dict[str, Any]:
        """Deprecated: use :meth:`to_dict`."""
        warnings.warn("DetectionResult.summary() is deprecated; use to_dict()",
                      DeprecationWarning, stacklevel=2)
        return self.to_dict()

    def report(self) -> str:
        """A readable multi-line report."""
        s = self.to_dict()
        lines = [
            f"Detection on {s['frames']} frame(s) of {self.attrs.get('source', '?')}: "
            f"{s['frames_detected']} detected, {s['frames_skipped']} skipped",
            f"  small (S): {s['features_S']} features ({s['per_frame_S']:.1f} per frame)",
            f"  large (L): {s['features_L']} features ({s['per_frame_L']:.1f} per frame)",
        ]
        if s["frames_per_s"]:
            lines.append(f"  speed: {s['frames_per_s']:.1f} frames/s")
        for row in s["skipped"]:
            lines.append(f"  skipped frame {row['frame']}: {row['error']}")
        if self.appearance is not None:
            lines.extend("  " + ln for ln in self.appearance.report().splitlines())
        lines.extend(f"  warning: {w}" for w in self.warnings)
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"DetectionResult(frames={self.n_frames}, skipped={len(self.skipped)}, "
                f"S={self.n_detected['S']}, L={self.n_detected['L']})")


def _source_info(source: Any) -> tuple[int, tuple[int, int] | None, Any]:
    try:
        n = len(source)
    except TypeError as exc:
        raise InputError(
            f"source {type(source).__name__}: expected a frame source (len and indexing)"
        ) from exc
    shape = getattr(source, "shape", None)
    if shape is not None:
        shape = tuple(int(v) for v in shape)
        if len(shape) == 3:  # a numpy stack (frames, rows, cols)
            shape = shape[1:]
    index = getattr(source, "frame_index", None)
    return n, shape, index


def _iter_frames(
    source: Any,
    positions: Sequence[int],
    detector: Detector,
    on_error: OnError,
    progress: bool,
) -> Iterator[tuple[int, dict[str, NDArray] | None, str | None]]:
    """Yield ``(frame_number, arrays or None, error or None)`` for each selected position."""
    from tqdm.auto import tqdm

    index = getattr(source, "frame_index", None)
    bar = tqdm(positions, desc="detect", unit="frame", disable=not progress, leave=False)
    for pos in bar:
        number = int(index[pos]) if index is not None else int(pos)
        try:
            frame = source[pos]
            arrays = detector.detect_arrays(frame, number)
        except InputError as exc:  # FrameReadError is an InputError
            if on_error == "raise":
                raise
            log.warning("skipping frame %d: %s", number, exc)
            yield number, None, str(exc)
            continue
        yield number, arrays, None


def resolve_appearance(
    appearance: Any, source: Any, d_small_px: float, d_large_px: float,
    positions: Sequence[int] | None = None, learn_frames: int = 6, **detector_kw: Any,
) -> tuple[Appearance | None, tuple[str, ...]]:
    """The appearance a run uses, and the warnings its learning raised.

    Parameters
    ----------
    appearance : "auto", "disc", Appearance or path
        ``"auto"``: learned from ``learn_frames`` frames of ``source`` spread over
        ``positions`` (:func:`~shearseg.imaging.detect.learn_appearance`); ``"disc"``: the
        analytic bright-disc kernels (returns None); an :class:`Appearance`; or the path of a
        templates file (``.npz``) written by :meth:`Appearance.save`.
    """
    from .learn import learn_appearance

    if appearance is None or (isinstance(appearance, str) and appearance == "disc"):
        return None, ()
    if isinstance(appearance, Appearance):
        return appearance, ()
    if isinstance(appearance, str) and appearance == "auto":
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            app = learn_appearance(source, d_small_px, d_large_px, frames=positions,
                                   n_frames=learn_frames, **detector_kw)
        msgs = tuple(str(w.message) for w in caught if issubclass(w.category, UserWarning))
        for w in caught:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        if all(m == "disc" for m in app.method.values()):
            return None, msgs
        return app, msgs
    if isinstance(appearance, str | os.PathLike):
        return load_appearance(appearance), ()
    raise InputError(f"appearance = {appearance!r}: expected 'auto', 'disc', an Appearance "
                     "or the path of a templates file (.npz)")


def templates_path(out: str | os.PathLike[str]) -> Path:
    """Where :func:`detect_to_file` stores the templates beside the features ``out``:
    ``features.parquet`` -> ``features.templates.npz``."""
    out = Path(out)
    return out.with_name(out.stem + ".templates.npz")


def _prepare(
    source: Any, d_small_px: float, d_large_px: float, frames: Any, on_error: str,
    detector_kw: dict[str, Any], appearance: Any = "disc", learn_frames: int = 6,
) -> tuple[Detector, list[int], dict[str, Any], Appearance | None, tuple[str, ...]]:
    if on_error not in ("raise", "skip"):
        raise InputError(f"on_error = {on_error!r}: expected 'raise' or 'skip'")
    n, shape, _ = _source_info(source)
    if n == 0:
        raise InputError(f"{getattr(source, 'name', 'source')}: contains no frames")
    positions = parse_frames(frames, n)
    if shape is None:
        shape = np.asarray(source[positions[0]]).shape
    shape = (int(shape[0]), int(shape[1]))
    # the settings are checked once, before any learning (by the disc detector of the same
    # settings, cached too: a chunked run would build it again for every chunk, 30 ms each)
    _cached_detector(d_small_px, d_large_px, shape, {**detector_kw, "appearance": None})
    app, warns = resolve_appearance(appearance, source, d_small_px, d_large_px, positions,
                                    learn_frames, **detector_kw)
    detector_kw = {**detector_kw, "appearance": app}
    det = _cached_detector(d_small_px, d_large_px, shape, detector_kw)
    attrs = {
        "frame_shape": [int(shape[0]), int(shape[1])],
        "fps": getattr(source, "fps", None),
        "px_per_mm": getattr(source, "px_per_mm", None),
        "d_small_px": float(d_small_px),
        "d_large_px": float(d_large_px),
        "source": str(getattr(source, "name", type(source).__name__)),
        "detector": {k: (list(v) if isinstance(v, tuple) else
                         v.digest if isinstance(v, Appearance) else v)
                     for k, v in det.__getstate__().items()},
        "appearance": {"method": "disc"} if app is None else app.to_dict(),
    }
    return det, positions, attrs, app, warns


def _cached_detector(d_small_px: float, d_large_px: float, shape: tuple[int, int],
                     detector_kw: dict[str, Any]) -> Detector:
    """The :class:`Detector` of these settings, from :func:`_detector`'s cache where every
    setting is hashable."""
    try:
        return _detector(d_small_px, d_large_px, shape, tuple(sorted(detector_kw.items())))
    except TypeError:  # an unhashable setting: built without the cache (or the error again)
        return Detector(d_small_px, d_large_px, shape, **detector_kw)


@functools.lru_cache(maxsize=8)
def _detector(d_small_px: float, d_large_px: float, shape: Any,
              kw: tuple[tuple[str, Any], ...]) -> Detector:
    """One :class:`Detector` per setting and process: a chunked run calls :func:`detect_frames`
    once per chunk, and building the kernel spectra and tables (~50 ms) each time would cost
    as much as detecting a few frames. A detector is not modified once built."""
    return Detector(d_small_px, d_large_px, shape, **dict(kw))


def detect_frames(
    source: Any,
    d_small_px: float,
    d_large_px: float,
    frames: str | slice | Iterable[int] | None = None,
    on_error: OnError = "raise",
    progress: bool = True,
    appearance: Any = "auto",
    learn_frames: int = 6,
    **detector_kw: Any,
) -> DetectionResult:
    """Detect beads in every selected frame of ``source``, one frame in memory at a time.

    Parameters
    ----------
    source : FrameSource or sequence of 2-D arrays
        Anything with ``len`` and integer indexing returning a frame (values in [0, 1]);
        ``shape``, ``fps``, ``px_per_mm``, ``name`` and ``frame_index`` are used when present.
    d_small_px, d_large_px : float
        Bead diameters, px.
    frames : str, slice, iterable of int, optional
        Positions to process (see :func:`parse_frames`); all by default.
    on_error : {"raise", "skip"}
        On an unreadable, blank or malformed frame, raise (default) or record it in
        ``skipped`` and go on. Skips are logged and reported; frames are never lost silently.
    progress : bool
        Show a progress bar (tqdm, on stderr).
    appearance : "auto", "disc", Appearance or path
        How the beads look (see :func:`resolve_appearance`): learned from ``learn_frames``
        frames of the selection by default, then fixed for the run.
    learn_frames : int
        Frames the appearance is learned on.
    **detector_kw
        Passed to :class:`Detector` (``sigma_px``, ``min_score``, ...).

    Returns
    -------
    DetectionResult
        Features (``frame`` is the original frame number, from ``source.frame_index`` when
        present) and skipped frames. Memory holds one frame plus the features.
        ``features.attrs["shearseg"]["appearance"]`` describes the templates used.

    Examples
    --------
    >>> import numpy as np
    >>> yy, xx = np.mgrid[0:100, 0:160]
    >>> stack = np.zeros((3, 100, 160), np.float32)
    >>> for i in range(3):
    ...     stack[i][np.hypot(xx - 40 - 2 * i, yy - 50) < 15] = 0.9
    >>> stack[1] = 0.0                                       # a blank frame in the middle
    >>> # one bead a frame is too few to learn the look from: the analytic bright disc
    >>> res = detect_frames(stack, 30, 60, on_error="skip", progress=False, appearance="disc")
    >>> res.features[["frame", "x_px", "size"]].round(1)
       frame  x_px size
    0      0  40.0    S
    1      2  44.0    S
    >>> res.skipped.frame.tolist()
    [1]
    """
    t0 = time.perf_counter()
    det, positions, attrs, app, warns = _prepare(source, d_small_px, d_large_px, frames,
                                                 on_error, detector_kw, appearance,
                                                 learn_frames)
    chunks: list[dict[str, NDArray]] = []
    skipped: list[tuple[int, str]] = []
    for number, arrays, err in _iter_frames(source, positions, det, on_error, progress):
        if arrays is None:
            skipped.append((number, err or ""))
        elif len(arrays["frame"]):
            chunks.append(arrays)
    features = _arrays_to_frame(chunks)
    warns = warns + _coverage_warnings(chunks[:5])
    attrs["warnings"] = list(warns)
    features.attrs["shearseg"] = attrs
    return DetectionResult(
        features=features, skipped=_skipped_frame(skipped), n_frames=len(positions),
        elapsed_s=time.perf_counter() - t0, attrs=attrs, appearance=app, warnings=warns,
    )


def _coverage_warnings(chunks: Sequence[dict[str, NDArray]]) -> tuple[str, ...]:
    """A warning when the detected discs cover much less of their convex hull than a packing
    of beads would (a 2-D packing covers 0.8-0.9 of its area; half of it means missed beads or
    wrong diameters)."""
    from .learn import coverage

    frames = [c for c in chunks if len(c["x_px"]) >= 20]
    if not frames:
        return ()
    cov = float(np.median([coverage(c["y_px"], c["x_px"], c["r_px"]) for c in frames]))
    if cov >= 0.45:
        return ()
    msg = (f"the detected beads cover {100 * cov:.0f} % of the area they span (a packing "
           "covers 80-90 %): beads are being missed, or the diameters are wrong")
    warnings.warn(msg, UserWarning, stacklevel=3)  # the command line logs it once
    return (msg,)


def _skipped_frame(rows: list[tuple[int, str]]) -> pd.DataFrame:
    return pd.DataFrame({"frame": np.array([r[0] for r in rows], np.int64),
                         "error": pd.Series([r[1] for r in rows], dtype=object).astype(str)})


def detect_to_file(
    source: Any,
    out: str | os.PathLike[str],
    d_small_px: float,
    d_large_px: float,
    frames: str | slice | Iterable[int] | None = None,
    on_error: OnError = "raise",
    progress: bool = True,
    chunk_frames: int = 500,
    appearance: Any = "auto",
    learn_frames: int = 6,
    overwrite: bool = True,
    **detector_kw: Any,
) -> DetectionResult:
    """Like :func:`detect_frames` but streams the features to ``out`` in chunks.

    Memory stays constant whatever the number of frames: features are written every
    ``chunk_frames`` frames (Parquet row groups, or appended CSV lines) to a temporary file that
    is renamed onto ``out`` only when every frame has been processed. The returned result holds
    the skipped frames and counts; its ``features`` table is empty (read ``out``).

    Parameters
    ----------
    out : path
        ``.parquet`` or ``.csv``; ``attrs["shearseg"]`` metadata is stored in Parquet files.
        The templates of a learned appearance are written beside it
        (:func:`templates_path`: ``features.templates.npz``).
    chunk_frames : int
        Frames per written chunk.
    overwrite : bool
        Replace an existing ``out`` (default); False refuses with an InputError.

    Other parameters are those of :func:`detect_frames`.
    """
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        raise InputError(f"{out}: features file must end in .parquet or .csv")
    if not overwrite and out.exists():
        raise InputError(f"{out}: exists; not overwritten (overwrite=False)")
    t0 = time.perf_counter()
    det, positions, attrs, app, warns = _prepare(source, d_small_px, d_large_px, frames,
                                                 on_error, detector_kw, appearance,
                                                 learn_frames)
    if app is not None:
        attrs["templates_file"] = templates_path(out).name
    first: list[dict[str, NDArray]] = []
    skipped: list[tuple[int, str]] = []
    counts = {"S": 0, "L": 0}
    pending: list[dict[str, NDArray]] = []
    n_pending = 0

    with atomic_path(out) as tmp:
        writer: Any = None
        header = True

        def flush() -> None:
            nonlocal writer, header, pending, n_pending
            df = _arrays_to_frame(pending)
            pending, n_pending = [], 0
            if suffix == ".parquet":
                import pyarrow as pa
                import pyarrow.parquet as pq

                table = pa.Table.from_pandas(df, preserve_index=False)
                if writer is None:
                    meta = dict(table.schema.metadata or {})
                    meta[b"PANDAS_ATTRS"] = json.dumps({"shearseg": attrs}).encode()
                    schema = table.schema.with_metadata(meta)
                    writer = pq.ParquetWriter(tmp, schema)
                writer.write_table(table.cast(writer.schema))
            else:
                df.to_csv(tmp, mode="w" if header else "a", header=header, index=False)
                header = False

        try:
            for number, arrays, err in _iter_frames(source, positions, det, on_error, progress):
                if arrays is None:
                    skipped.append((number, err or ""))
                    continue
                for s in ("S", "L"):
                    counts[s] += int((arrays["size"] == s).sum())
                pending.append(arrays)
                if len(first) < 5:
                    first.append(arrays)
                n_pending += 1
                if n_pending >= chunk_frames:
                    flush()
            if pending or writer is None and header:
                flush()
        finally:
            if writer is not None:
                writer.close()
    if app is not None:
        app.save(templates_path(out))
    warns = warns + _coverage_warnings(first)
    attrs["warnings"] = list(warns)
    features = _arrays_to_frame([])
    features.attrs["shearseg"] = attrs
    return DetectionResult(features=features, skipped=_skipped_frame(skipped),
                           n_frames=len(positions), elapsed_s=time.perf_counter() - t0,
                           attrs=attrs, counts=counts, appearance=app, warnings=warns)


