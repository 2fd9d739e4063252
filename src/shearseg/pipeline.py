"""Chunked, resumable, parallel analysis of long movies: detect -> track -> profile.

A movie of ~10^6 frames is split into chunks of consecutive frames. Each chunk is a task: its
detections are written as ``OUT/features/part-<first>-<last>.parquet`` (atomically, temp + rename)
and then recorded in ``OUT/manifest.json`` (also atomic) with its frame range, row count and the
SHA-256 of the part. A run that is interrupted at any point (Ctrl-C, SIGKILL, a crashed worker, a
full disk) and started again with the same parameters processes only the chunks that are missing
or whose part does not match the manifest, and assembles the same bytes as an uninterrupted run.

Linking across chunk boundaries
-------------------------------
Each chunk is linked in parallel over a window that extends ``overlap_frames`` into both
neighbours. Only the chunk's own frames are kept; the backward overlap is a warm-up (the linker's
memory) and the forward overlap gives every own row a full velocity window. Trajectories are then
stitched through the overlap: the first own row of a trajectory of chunk ``k`` is the very same
detection (same frame, ``x_px``, ``y_px``, ``size``) as a row of chunk ``k-1``'s forward overlap,
whose trajectory id it takes. Ids are finally numbered by first appearance (frame, then x, y), so
the tracks and their velocities do not depend on where chunk boundaries fall as long as
``overlap_frames`` covers the linker memory plus half the velocity window.

Execution
---------
``workers=1`` without ``scheduler`` runs in-process (no cluster start-up). Otherwise a
``dask.distributed`` ``LocalCluster(n_workers=workers, threads_per_worker=1, processes=True)`` is
started, bound to 127.0.0.1 with the dashboard off unless asked for (then on 127.0.0.1 only), or an
existing cluster is used through ``Client(scheduler)``. Tasks are submitted with a bounded number
in flight, so the driver's memory does not grow with the number of frames; a worker that dies is
restarted by its nanny and its task retried by the scheduler. Output folders must be visible to
every worker (a shared file system for a remote cluster).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import resource
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd

from ._io import atomic_path, write_text
from .errors import InputError, ShearsegError, check_finite, check_positive

__all__ = [
    "Chunk",
    "ChunkFailure",
    "StageResult",
    "AnalyzeResult",
    "ChunkError",
    "Manifest",
    "DetectTask",
    "LinkTask",
    "plan_chunks",
    "run_chunks",
    "detect_chunked",
    "link_chunks",
    "local_cluster",
    "WORKER_ENVIRON",
    "analyze",
    "MANIFEST_NAME",
    "PROFILE_MAX_ROWS",
    "FEATURE_SORT",
    "ANALYZE_LINKER",
    "sort_features",
]

log = logging.getLogger("shearseg.pipeline")

#: File name of the manifest inside the output folder.
MANIFEST_NAME = "manifest.json"
#: Manifest format tag; a manifest with another tag is not resumed.
MANIFEST_FORMAT = "shearseg-manifest/1"
#: Deterministic row order of every features/tracks table written by the pipeline.
FEATURE_SORT = ("frame", "x_px", "y_px", "size")
_KEY = ["frame", "x_px", "y_px", "size"]

OnError = Literal["raise", "skip"]


class ChunkError(InputError):
    """One or more chunks could not be read; the message lists their frame numbers.

    Completed chunks stay recorded in the manifest, so fixing the frames (or passing
    ``on_error="skip"``) and running again resumes the work.
    """

    def __init__(self, message: str, failures: Sequence[ChunkFailure]) -> None:
        super().__init__(message)
        self.failures = list(failures)


# --------------------------------------------------------------------------------------------
# chunks and manifest
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Chunk:
    """A range of consecutive frames processed as one task.

    Parameters
    ----------
    index : int
        Position of the chunk in the run (0, 1, ...).
    start, stop : int
        Positions in the frame source, ``start`` inclusive, ``stop`` exclusive.
    first_frame, last_frame : int
        Original frame numbers of positions ``start`` and ``stop - 1`` (inclusive).
    """

    index: int
    start: int
    stop: int
    first_frame: int
    last_frame: int

    @property
    def n_frames(self) -> int:
        """Number of frames in the chunk."""
        return self.stop - self.start

    @property
    def name(self) -> str:
        """File name of the chunk's part, ``part-<first>-<last>.parquet`` (9-digit frames)."""
        return f"part-{self.first_frame:09d}-{self.last_frame:09d}.parquet"

    def frames_text(self) -> str:
        """The frame range as text, ``"frames 100-199"``."""
        return f"frames {self.first_frame}-{self.last_frame}"


def plan_chunks(frame_index: Sequence[int] | np.ndarray | int, chunk_frames: int) -> list[Chunk]:
    """Split a frame source into chunks of ``chunk_frames`` consecutive frames.

    Parameters
    ----------
    frame_index : sequence of int or int
        Original frame numbers of the source (``FrameSource.frame_index``), or the number of
        frames when they are numbered 0, 1, ...
    chunk_frames : int
        Frames per chunk (the last chunk may be shorter), >= 1.

    Examples
    --------
    >>> [c.frames_text() for c in plan_chunks(10, 4)]
    ['frames 0-3', 'frames 4-7', 'frames 8-9']
    >>> plan_chunks([5, 6, 7], 2)[1].name
    'part-000000007-000000007.parquet'
    """
    if isinstance(frame_index, int | np.integer):
        frame_index = np.arange(int(frame_index))
    idx = np.asarray(frame_index, dtype=np.int64)
    if idx.ndim != 1 or len(idx) == 0:
        raise InputError(f"frame source: expected at least one frame, got {len(idx)}")
    if np.any(np.diff(idx) <= 0):
        raise InputError("frame source: frame numbers (frame_index) must increase strictly")
    if (isinstance(chunk_frames, bool) or not isinstance(chunk_frames, int | np.integer)
            or chunk_frames < 1):
        raise InputError(f"chunk_frames = {chunk_frames!r}: expected an integer >= 1")
    chunks = []
    for i, start in enumerate(range(0, len(idx), int(chunk_frames))):
        stop = min(start + int(chunk_frames), len(idx))
        chunks.append(Chunk(i, start, stop, int(idx[start]), int(idx[stop - 1])))
    return chunks


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _jsonable(obj: Any) -> Any:
    """Parameters as plain JSON values (tuples -> lists, numpy scalars -> Python)."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in sorted(obj.items())}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


@dataclass
class Manifest:
    """The record of a run in ``OUT/manifest.json``: parameters and completed chunks per stage.

    ``stages[stage][part_name]`` holds ``first_frame``, ``last_frame``, ``rows``, ``bytes``,
    ``sha256`` and ``skipped`` (a list of ``[frame, message]``) for every completed chunk.
    The file is rewritten atomically after every chunk, so it never lists a part that is not
    complete on disk.
    """

    path: Path
    params: dict[str, Any]
    stages: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)
    outputs: dict[str, Any] = field(default_factory=dict)
    #: stage -> part name -> (entry, its line in the file): each entry is serialized once
    _lines: dict[str, dict[str, tuple[Any, str]]] = field(default_factory=dict, init=False,
                                                          repr=False, compare=False)

    @classmethod
    def open(cls, out_dir: str | os.PathLike[str], params: Mapping[str, Any], *,
             force: bool = False) -> Manifest:
        """Load the manifest of ``out_dir`` for a run with ``params``, or start a new one.

        Raises
        ------
        InputError
            When ``out_dir`` holds a run with other parameters (unless ``force``), naming the
            parameters that differ; or when the manifest is unreadable.
        """
        path = Path(out_dir) / MANIFEST_NAME
        params = _jsonable(dict(params))
        if force or not path.exists():
            return cls(path, dict(params))
        try:
            data = json.loads(path.read_text())
            if data.get("format") != MANIFEST_FORMAT:
                raise ValueError(f"format {data.get('format')!r}, expected {MANIFEST_FORMAT!r}")
            old = data["params"]
        except (ValueError, KeyError, TypeError) as exc:
            raise InputError(f"{path}: not a shearseg manifest ({exc}); use --force (force=True)"
                             " to start over in this folder") from exc
        if old != params:
            keys = sorted(set(old) | set(params))
            def show(d: Mapping[str, Any], k: str) -> str:
                return repr(d[k]) if k in d else "(not set)"

            diff = [f"{k}: {show(old, k)} -> {show(params, k)}" for k in keys
                    if k not in old or k not in params or old[k] != params[k]]
            raise InputError(
                f"{path.parent}: holds a run with other parameters ({'; '.join(diff)}); "
                "resume with the same parameters, choose another output folder, or use --force "
                "(force=True) to start over"
            )
        return cls(path, dict(params), data.get("stages", {}), data.get("outputs", {}))

    def save(self) -> None:
        """Write the manifest atomically: JSON, keys sorted, one line per chunk.

        The manifest is rewritten after every chunk, so the cost of a save must not grow with
        the run: an indented ``json.dumps`` of the whole manifest (json's pure-Python encoder)
        took 73 ms a save at the end of a 10^6-frame run in chunks of 500 (2000 chunks in each
        stage), 2 min of the driver's core in all (now 4 ms and 6 s). Each entry is serialized
        once, when first saved (json's C encoder), and an entry replaced by :meth:`record` is
        serialized again; entries are replaced, never changed in place.
        """
        head = json.dumps({"format": MANIFEST_FORMAT, "outputs": self.outputs,
                           "params": self.params}, sort_keys=True)
        blocks = []
        for stage in sorted(self.stages):  # "stages" sorts after the keys of head
            entries, cache = self.stages[stage], self._lines.setdefault(stage, {})
            lines = []
            for name in sorted(entries):
                hit = cache.get(name)
                if hit is None or hit[0] is not entries[name]:
                    hit = cache[name] = (entries[name], f"  {json.dumps(name)}: "
                                         f"{json.dumps(entries[name], sort_keys=True)}")
                lines.append(hit[1])
            blocks.append(f"\n {json.dumps(stage)}: {{\n" + ",\n".join(lines) + "\n }")
        write_text(self.path, head[:-1] + ', "stages": {' + ",".join(blocks) + "\n}}\n")

    def complete(self, stage: str, chunk: Chunk, folder: Path, verify: bool = True,
                 inputs: Mapping[str, str] | None = None) -> bool:
        """True when ``chunk``'s part of ``stage`` is recorded and matches the file on disk.

        ``inputs`` (part name -> SHA-256 of the parts the chunk was computed from) must also
        equal what was recorded, so a chunk made from an input that changed is redone.
        """
        rec = self.stages.get(stage, {}).get(chunk.name)
        if rec is None or rec.get("first_frame") != chunk.first_frame \
                or rec.get("last_frame") != chunk.last_frame:
            return False
        if inputs is not None and rec.get("inputs") != dict(inputs):
            return False
        for name, digest in rec.get("files", {}).items():
            p = folder / name
            if not p.is_file() or p.stat().st_size != digest["bytes"]:
                return False
            if verify and _sha256(p) != digest["sha256"]:
                return False
        return True

    def record(self, stage: str, chunk: Chunk, rec: Mapping[str, Any]) -> None:
        """Record a completed chunk of ``stage`` and save."""
        self.stages.setdefault(stage, {})[chunk.name] = {
            "first_frame": chunk.first_frame,
            "last_frame": chunk.last_frame,
            "rows": int(rec["rows"]),
            "files": rec["files"],
            "skipped": [[int(f), str(m)] for f, m in rec.get("skipped", [])],
        }
        if rec.get("inputs") is not None:
            self.stages[stage][chunk.name]["inputs"] = dict(rec["inputs"])
        self.save()

    def digest(self, stage: str, name: str) -> str:
        """SHA-256 of the recorded part ``name`` of ``stage``."""
        return str(self.stages[stage][name]["files"][name]["sha256"])


# --------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ChunkFailure:
    """A chunk that failed: its frames and the error message."""

    chunk: Chunk
    error: str

    def __str__(self) -> str:
        return f"{self.chunk.frames_text()}: {self.error.rstrip('.')}"


@dataclass
class StageResult:
    """Outcome of one stage (``"detect"`` or ``"link"``) over all chunks.

    Attributes
    ----------
    stage : str
        Stage name.
    n_chunks, processed, reused : int
        Chunks in the run, processed now, and found complete in the manifest.
    n_frames : int
        Frames in the run.
    frames_processed : int
        Frames in the chunks processed now.
    elapsed_s : float
        Wall time of the stage, s.
    failures : list of ChunkFailure
        Chunks that failed (the run raises :class:`ChunkError` unless they were skipped).
    skipped : pandas.DataFrame
        Frames left out with ``on_error="skip"``: columns ``frame``, ``error``.
    peak_rss_mb : dict
        Peak resident memory per worker process (key ``"<host>:<pid>"``), MiB.
    """

    stage: str
    n_chunks: int
    processed: int
    reused: int
    n_frames: int
    frames_processed: int
    elapsed_s: float
    failures: list[ChunkFailure]
    skipped: pd.DataFrame
    peak_rss_mb: dict[str, float]

    @property
    def frames_per_s(self) -> float:
        """Throughput over the chunks processed now, frames/s (NaN when none)."""
        if self.frames_processed == 0 or self.elapsed_s <= 0:
            return float("nan")
        return self.frames_processed / self.elapsed_s

    def report(self) -> str:
        """A few lines: chunks, throughput, memory, skipped frames, failures."""
        mem = max(self.peak_rss_mb.values()) if self.peak_rss_mb else float("nan")
        lines = [
            f"{self.stage}: {self.n_chunks} chunks ({self.processed} processed, {self.reused} "
            f"reused), {self.n_frames} frames, {self.elapsed_s:.2f} s, "
            f"{self.frames_per_s:.1f} frames/s, peak memory per worker {mem:.0f} MiB",
        ]
        if len(self.skipped):
            lines.append(f"  skipped {len(self.skipped)} frame(s): "
                         + ", ".join(map(str, self.skipped["frame"].tolist()[:10]))
                         + (" ..." if len(self.skipped) > 10 else ""))
        lines += [f"  FAILED {f}" for f in self.failures]
        return "\n".join(lines)

    def __repr__(self) -> str:
        return f"<StageResult {self.report().splitlines()[0]}>"


@dataclass
class AnalyzeResult:
    """Outcome of :func:`analyze`.

    Attributes
    ----------
    out_dir : pathlib.Path
        The output folder.
    features_path, tracks_path, profile_path : pathlib.Path or None
        ``features.parquet``, ``tracks.parquet`` and ``profile.json`` (None when not made).
    detect, link : StageResult
        The two parallel stages.
    n_features, n_track_rows, n_particles : int
        Detections, rows of the tracks table and distinct trajectories.
    summary : dict or None
        ``ProfileResult.summary()`` (the content of ``profile.json``).
    profile : object or None
        The :class:`shearseg.profile.ProfileResult`, when computed in this call.
    elapsed_s : float
        Wall time of the whole call, s.
    """

    out_dir: Path
    features_path: Path
    tracks_path: Path
    profile_path: Path | None
    detect: StageResult
    link: StageResult
    n_features: int
    n_track_rows: int
    n_particles: int
    summary: dict[str, Any] | None
    profile: Any
    elapsed_s: float

    @property
    def skipped(self) -> pd.DataFrame:
        """Frames left out (``frame``, ``error``)."""
        return self.detect.skipped

    def brief(self) -> dict[str, Any]:
        """A JSON-ready summary (what ``shearseg analyze`` prints on stdout)."""
        return {
            "out": str(self.out_dir),
            "features": str(self.features_path),
            "tracks": str(self.tracks_path),
            "profile": None if self.profile_path is None else str(self.profile_path),
            "frames": self.detect.n_frames,
            "chunks": self.detect.n_chunks,
            "chunks_processed": {"detect": self.detect.processed, "link": self.link.processed},
            "chunks_reused": {"detect": self.detect.reused, "link": self.link.reused},
            "frames_skipped": [{"frame": int(f), "error": str(e)} for f, e in
                               zip(self.skipped["frame"], self.skipped["error"], strict=True)],
            "n_features": self.n_features,
            "n_track_rows": self.n_track_rows,
            "n_particles": self.n_particles,
            "detect_frames_per_s": self.detect.frames_per_s,
            "link_frames_per_s": self.link.frames_per_s,
            "peak_rss_mb_per_worker": max([*self.detect.peak_rss_mb.values(),
                                           *self.link.peak_rss_mb.values()], default=None),
            "elapsed_s": self.elapsed_s,
        }

    def report(self) -> str:
        """Readable summary of the run."""
        lines = [
            f"analyze -> {self.out_dir} ({self.elapsed_s:.1f} s)",
            self.detect.report(),
            self.link.report(),
            f"features: {self.n_features} rows -> {self.features_path.name}",
            f"tracks: {self.n_track_rows} rows, {self.n_particles} trajectories -> "
            f"{self.tracks_path.name}",
        ]
        if self.profile_path is not None:
            lines.append(f"profile -> {self.profile_path.name}")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return (f"<AnalyzeResult {self.out_dir}: {self.detect.n_frames} frames, "
                f"{self.n_features} features, {self.n_particles} trajectories>")


# --------------------------------------------------------------------------------------------
# tasks (picklable, run on workers)
# --------------------------------------------------------------------------------------------


def _peak_rss_mb() -> float:
    """Peak resident memory of this process, MiB (Linux reports ru_maxrss in KiB)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / 1024.0 if sys.platform != "darwin" else rss / 2**20


def _worker_id() -> str:
    return f"{os.uname().nodename}:{os.getpid()}"


def sort_features(df: pd.DataFrame) -> pd.DataFrame:
    """Rows in the pipeline's deterministic order (frame, x_px, y_px, size), index reset.

    Examples
    --------
    >>> df = pd.DataFrame({"frame": [1, 0, 0], "x_px": [5.0, 7.0, 2.0], "y_px": 0.0,
    ...                    "size": ["S", "L", "S"]})
    >>> sort_features(df)["x_px"].tolist()
    [2.0, 7.0, 5.0]
    """
    keys = [k for k in FEATURE_SORT if k in df.columns]
    if keys != list(FEATURE_SORT) or not len(df):
        return df.sort_values(keys, kind="mergesort").reset_index(drop=True)
    order = _frame_x_order(df["frame"].to_numpy(), df["x_px"].to_numpy())
    if order is not None:
        return df.take(order).reset_index(drop=True)
    size = df["size"].to_numpy()
    is_s = size == "S"
    if not np.all(is_s | (size == "L")):  # other labels: the general (slower) sort
        return df.sort_values(keys, kind="mergesort").reset_index(drop=True)
    # np.lexsort sorts by the last key first; "L" < "S" as strings, so codes L=0, S=1 agree
    order = np.lexsort((is_s, df["y_px"].to_numpy(), df["x_px"].to_numpy(),
                        df["frame"].to_numpy()))
    return df.iloc[order].reset_index(drop=True)


def _frame_x_order(frame: np.ndarray, x: np.ndarray) -> np.ndarray | None:
    """The stable (frame, x_px, ...) order when (frame, x_px) alone decides it, else None.

    Detections of one frame practically never share an ``x_px``, and then the order by
    (frame, x_px) is strict, so any sort gives it: an introsort of ``x_px`` and a stable radix
    sort of the frame offsets (uint16) take 6 ms for 175 000 rows where the four-key
    ``np.lexsort`` takes 34 ms. With a tie (or NaN, or frames spanning 65 536 numbers and more)
    None: the caller sorts by every key.
    """
    if not (np.issubdtype(frame.dtype, np.integer) and np.issubdtype(x.dtype, np.floating)):
        return None
    lo, hi = int(frame.min()), int(frame.max())
    if hi - lo > np.iinfo(np.uint16).max or np.isnan(x).any():
        return None
    order = np.argsort(x)
    order = order[np.argsort((frame[order] - lo).astype(np.uint16), kind="stable")]
    fs, xs = frame[order], x[order]
    if np.any((fs[1:] == fs[:-1]) & (xs[1:] == xs[:-1])):
        return None
    return order


def _file_digest(path: Path) -> dict[str, Any]:
    return {"bytes": path.stat().st_size, "sha256": _sha256(path)}


#: Columns of the pipeline's tables that Parquet stores dictionary-encoded. Only these: the
#: float columns (positions, scores, velocities) are nearly all distinct, so pyarrow's default
#: (try a dictionary for every column, give up when it grows past a page) spent two thirds of
#: the write of a detect part on them (58 -> 20 ms for 175 000 rows) and made it larger
#: (5.0 -> 4.4 MB). The values read back are the same.
_DICTIONARY_COLUMNS = ("frame", "size", "particle")


def _parquet_options(columns: Iterable[str]) -> dict[str, Any]:
    """Keyword arguments of pyarrow's Parquet writers for a table with ``columns``."""
    return {"use_dictionary": [c for c in _DICTIONARY_COLUMNS if c in set(columns)]}


def _write_part(df: pd.DataFrame, path: Path) -> dict[str, Any]:
    with atomic_path(path) as tmp:
        df.to_parquet(tmp, index=False, **_parquet_options(df.columns))
    return _file_digest(path)


@dataclass(frozen=True)
class DetectTask:
    """Detect the particles of a chunk with :func:`shearseg.imaging.detect.detect_frames`.

    Parameters
    ----------
    d_small_px, d_large_px : float
        Particle diameters in the image, px.
    on_error : {"raise", "skip"}
        What to do with a frame that cannot be read.
    detector_kwargs : tuple of (str, value) pairs
        Further keyword arguments of ``detect_frames`` (hashable, so the task is picklable).
    """

    d_small_px: float
    d_large_px: float
    on_error: OnError = "raise"
    detector_kwargs: tuple[tuple[str, Any], ...] = ()

    def describe(self) -> str:
        """What determines the output (``on_error`` does not: a chunk without bad frames is
        the same either way, so a run may be resumed with skipping switched on)."""
        return (f"DetectTask(d_small_px={self.d_small_px!r}, d_large_px={self.d_large_px!r}, "
                f"detector_kwargs={self.detector_kwargs!r})")

    def __call__(self, frames: Any) -> tuple[pd.DataFrame, pd.DataFrame]:
        from .imaging.detect import detect_frames

        res = detect_frames(frames, self.d_small_px, self.d_large_px, on_error=self.on_error,
                            progress=False, **dict(self.detector_kwargs))
        return res.features, res.skipped


def _detect_task(src: Any, d_small_px: float, d_large_px: float, on_error: OnError,
                 detector_kwargs: Mapping[str, Any] | None) -> DetectTask:
    """The default detect task, its settings checked against the frame shape here, once.

    A setting the detector refuses (a diameter given in mm, a bad keyword) is then an
    InputError before any chunk runs, not a failure of every chunk (which ``on_error="skip"``
    would record as unreadable frames).
    """
    from .imaging.detect import Detector

    kw = dict(detector_kwargs or {})
    shape = getattr(src, "shape", None)
    if shape is not None and len(shape) == 2:
        Detector(float(d_small_px), float(d_large_px), (int(shape[0]), int(shape[1])), **kw)
    return DetectTask(float(d_small_px), float(d_large_px), on_error, tuple(sorted(kw.items())))


@dataclass(frozen=True)
class LinkTask:
    """Link the features of one chunk window with :func:`shearseg.imaging.track.link_tracks`.

    ``min_length`` is applied by the pipeline after stitching (a trajectory cut by a chunk
    boundary would otherwise be dropped), so the linker is called with ``min_length=1``. The
    shear predictor of ``link_tracks`` (``predictor="shear"``, its default) is estimated *once*
    for the whole movie by :meth:`prepare`, from frames chosen independently of the chunking, and
    the same predictor is used for every chunk.

    Parameters
    ----------
    link_kwargs : tuple of (str, value) pairs
        Keyword arguments of ``link_tracks`` (hashable, so the task is picklable).
    d_small_px : float
        Small particle diameter, px (bins and largest displacement of the shear estimate).
    predictor : ShearPredictor, optional
        Set by :meth:`prepare`.
    """

    link_kwargs: tuple[tuple[str, Any], ...] = ()
    d_small_px: float = 0.0
    predictor: Any = None

    def describe(self) -> str:
        """The parameters that determine the output (the predictor is derived from the data)."""
        return f"LinkTask(link_kwargs={self.link_kwargs!r})"

    def overlap_frames(self) -> int:
        """Frames of overlap that make the tracks independent of the chunking.

        The velocity of a row depends on positions up to ``max_window // 2`` frames away plus the
        speed probe (2 frames) and its smoothing (2 frames); linking needs a warm-up of a few times
        the ``memory``.
        """
        kw = dict(self.link_kwargs)
        return int(kw.get("max_window", 41)) // 2 + 4 + 2 * int(kw.get("memory", 2)) + 4

    def prepare(self, sample: pd.DataFrame) -> LinkTask:
        """This task with the shear predictor estimated from ``sample`` (consecutive frames)."""
        from dataclasses import replace

        from .imaging.track import estimate_shear_profile

        kw = dict(self.link_kwargs)
        if kw.get("predictor", "shear") != "shear" or not len(sample):
            return self
        md = kw.get("max_disp_px") or self.d_small_px
        pred = estimate_shear_profile(sample, bin_px=self.d_small_px, max_disp_px=md)
        return replace(self, predictor=pred)

    def fingerprint(self) -> str:
        """SHA-256 of the predictor (recorded as an input of every linked chunk)."""
        p = self.predictor
        if p is None:
            return "none"
        arrays = [np.asarray(getattr(p, a), dtype=float) for a in ("y_px", "u_px_fr")]
        return hashlib.sha256(b"".join(a.tobytes() for a in arrays)).hexdigest()

    def __call__(self, features: pd.DataFrame) -> pd.DataFrame:
        from .imaging.track import link_tracks

        kwargs = dict(self.link_kwargs)
        kwargs["min_length"] = 1
        if self.predictor is not None:
            kwargs["predictor"] = self.predictor
        with warnings.catch_warnings():  # trackpy 0.7 calls pandas' deprecated inplace= per chunk
            warnings.filterwarnings("ignore", category=DeprecationWarning, module="trackpy")
            warnings.filterwarnings("ignore", category=FutureWarning, module="trackpy")
            return link_tracks(features, **kwargs)


def _predictor_sample(folder: Path, parts: Sequence[tuple[str, int, int]],
                      frame_index: np.ndarray, windows: int = 8, length: int = 26) -> pd.DataFrame:
    """Features of ``windows`` runs of ``length`` consecutive frames spread over the movie.

    The frames depend only on the movie, not on the chunking, so every chunking links with the
    same predictor.
    """
    n = len(frame_index)
    length = min(length, n)
    starts = np.unique(np.linspace(0, n - length, min(windows, n)).astype(np.int64))
    frames = []
    for a in starts:
        lo, hi = int(frame_index[a]), int(frame_index[a + length - 1])
        frames.append(_read_window(folder, parts, lo, hi))
    frames = [f for f in frames if len(f)]
    return sort_features(pd.concat(frames, ignore_index=True)) if frames else pd.DataFrame()


def _normalize_output(out: Any) -> tuple[pd.DataFrame, list[tuple[int, str]]]:
    """A chunk function returns a DataFrame, (features, skipped) or an object with both."""
    skipped: Any = None
    if isinstance(out, pd.DataFrame):
        df = out
    elif isinstance(out, tuple) and len(out) == 2:
        df, skipped = out
    elif hasattr(out, "features"):
        df, skipped = out.features, getattr(out, "skipped", None)
    else:
        raise TypeError(f"chunk function returned {type(out).__name__}; expected a DataFrame")
    rows: list[tuple[int, str]] = []
    if skipped is not None and len(skipped):
        sk = pd.DataFrame(skipped)
        err = sk["error"] if "error" in sk.columns else [""] * len(sk)
        rows = [(int(f), str(e)) for f, e in zip(sk["frame"], err, strict=True)]
    return df, rows


def _detect_chunk(source: Any, chunk: Chunk, func: Callable[[Any], Any], folder: str,
                  on_error: str) -> dict[str, Any]:
    """Worker side of the detect stage: run ``func`` on the chunk and write its part."""
    sub = source[chunk.start:chunk.stop]
    try:
        df, skipped = _normalize_output(func(sub))
    except InputError as exc:
        if on_error != "skip":
            raise
        # the whole chunk is unreadable: record every frame as skipped, write an empty part
        frames = np.asarray(getattr(sub, "frame_index", range(chunk.first_frame,
                                                              chunk.last_frame + 1)))
        df, skipped = pd.DataFrame(), [(int(f), str(exc)) for f in frames]
    df = sort_features(df) if len(df.columns) else df
    files = {chunk.name: _write_part(df, Path(folder) / chunk.name)}
    return {"rows": len(df), "files": files, "skipped": skipped, "peak_rss_mb": _peak_rss_mb(),
            "worker": _worker_id()}


# --------------------------------------------------------------------------------------------
# execution: in-process or Dask, bounded in-flight
# --------------------------------------------------------------------------------------------


class _InProcess:
    """Runs tasks one after another in this process (``workers=1``, no scheduler)."""

    n_workers = 1

    def scatter(self, obj: Any) -> Any:
        return obj

    def map_unordered(self, fn: Callable[..., Any], jobs: Iterable[tuple[Any, tuple[Any, ...]]]
                      ) -> Iterator[tuple[Any, Any, BaseException | None]]:
        for tag, args in jobs:
            try:
                res = fn(*args)
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as exc:  # reported per chunk by the caller
                yield tag, None, exc
            else:
                yield tag, res, None

    def close(self) -> None:
        pass


#: Environment of the worker processes of :func:`local_cluster`: one thread per BLAS/OpenMP
#: library. Dask's default also sets ``MALLOC_TRIM_THRESHOLD_=65536``, which disables glibc's
#: dynamic mmap threshold: every large NumPy temporary (an FFT of a 1280 x 400 frame) is then
#: mmap-ed and unmapped again, and a worker ran NumPy code 2-3 times slower than the driver
#: process on this machine. It is left out.
WORKER_ENVIRON = {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1}


def local_cluster(n_workers: int, *, dashboard: bool = False) -> Any:
    """A ``dask.distributed.LocalCluster`` as the pipeline starts it.

    ``n_workers`` processes with one thread each, every server (scheduler, its HTTP server,
    nannies, workers) bound to 127.0.0.1 on a free port, the dashboard only when asked for
    (127.0.0.1 as well; needs bokeh), workers started with :data:`WORKER_ENVIRON`. Use it to
    keep one cluster for several runs (``analyze(..., scheduler=cluster.scheduler_address)``).

    Parameters
    ----------
    n_workers : int
        Worker processes, >= 1.
    dashboard : bool
        Serve the Dask dashboard (on 127.0.0.1 only).

    Returns
    -------
    distributed.LocalCluster
    """
    import dask
    from distributed import LocalCluster

    if isinstance(n_workers, bool) or not isinstance(n_workers, int | np.integer) or n_workers < 1:
        raise InputError(f"n_workers = {n_workers!r}: expected an integer >= 1")
    # the nannies read this when they are created (and reuse it when a worker is restarted)
    with dask.config.set({"distributed.nanny.pre-spawn-environ": dict(WORKER_ENVIRON)}):
        return LocalCluster(n_workers=int(n_workers), threads_per_worker=1, processes=True,
                            host="127.0.0.1", dashboard_address="127.0.0.1:0",
                            scheduler_kwargs={"dashboard": bool(dashboard)},
                            silence_logs=logging.ERROR)


class _Dask:
    """A dask.distributed client, on a new local cluster or an existing scheduler."""

    def __init__(self, workers: int, scheduler: str | None, dashboard: bool,
                 max_in_flight: int | None) -> None:
        from distributed import Client

        # Dask logs every connection at INFO; keep them out of shearseg's log unless -v (DEBUG)
        if log.getEffectiveLevel() > logging.DEBUG:
            for name in ("distributed", "bokeh", "tornado"):
                if logging.getLogger(name).getEffectiveLevel() < logging.WARNING:
                    logging.getLogger(name).setLevel(logging.WARNING)
        self.cluster = None
        if scheduler:
            try:
                self.client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError(f"scheduler = {scheduler!r}: cannot connect ({exc}); expected "
                                 "the address of a running Dask scheduler, e.g. "
                                 "tcp://host:8786") from exc
        else:
            # every server (scheduler, its HTTP/dashboard server, nannies, workers) binds to
            # 127.0.0.1 on a free port; the dashboard itself only when asked for
            try:
                self.cluster = local_cluster(workers, dashboard=dashboard)
            except RuntimeError as exc:
                raise ShearsegError(
                    f"could not start a local Dask cluster of {workers} workers ({exc}). A "
                    "script that runs with workers > 1 must call shearseg under "
                    "`if __name__ == \"__main__\":` (worker processes import the main module); "
                    "or use workers=1") from exc
            self.client = Client(self.cluster)
            if dashboard:
                log.info("dask dashboard (localhost only): %s", self.client.dashboard_link)
        nthreads = sum(self.client.nthreads().values()) or workers
        self.n_workers = nthreads
        self.max_in_flight = max_in_flight or 2 * nthreads

    def scatter(self, obj: Any) -> Any:
        return self.client.scatter(obj, broadcast=True, hash=False)

    def map_unordered(self, fn: Callable[..., Any], jobs: Iterable[tuple[Any, tuple[Any, ...]]]
                      ) -> Iterator[tuple[Any, Any, BaseException | None]]:
        from distributed import as_completed

        it = iter(jobs)
        pending: dict[Any, Any] = {}
        ac = as_completed()

        def submit_next() -> bool:
            try:
                tag, args = next(it)
            except StopIteration:
                return False
            fut = self.client.submit(fn, *args, pure=False)
            pending[fut] = tag
            ac.add(fut)
            return True

        for _ in range(self.max_in_flight):
            if not submit_next():
                break
        try:
            for fut in ac:
                tag = pending.pop(fut)
                if fut.status == "finished":
                    yield tag, fut.result(), None
                elif fut.status == "error":
                    yield tag, None, fut.exception()
                else:
                    yield tag, None, RuntimeError(f"task {fut.status}")
                fut.release()
                submit_next()
        finally:
            for fut in pending:
                fut.cancel()

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.client.close()
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close()


def _make_executor(workers: int, scheduler: str | None, dashboard: bool,
                   max_in_flight: int | None) -> _InProcess | _Dask:
    if isinstance(workers, bool) or not isinstance(workers, int | np.integer) or workers < 1:
        raise InputError(f"workers = {workers!r}: expected an integer >= 1")
    if workers == 1 and not scheduler:
        return _InProcess()
    return _Dask(int(workers), scheduler, dashboard, max_in_flight)


def _progress(total: int, initial: int, desc: str, enabled: bool) -> Any:
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, unit="frame", desc=desc,
                file=sys.stderr, disable=not enabled, dynamic_ncols=True, smoothing=0.1)


def _clean_temporaries(folder: Path) -> None:
    """Remove temporary files left by a killed run (``.<name>.*.part``)."""
    if folder.is_dir():
        for p in folder.glob(".*.part"):
            with contextlib.suppress(OSError):
                p.unlink()


def _run_stage(stage: str, chunks: Sequence[Chunk], manifest: Manifest, folder: Path,
               executor: _InProcess | _Dask, fn: Callable[..., Any],
               args_for: Callable[[Chunk], tuple[Any, ...]], *, progress: bool,
               verify: bool = True,
               inputs_for: Callable[[Chunk], dict[str, str]] | None = None,
               redo_skipped: bool = False) -> StageResult:
    """Run ``fn(*args_for(chunk))`` for every incomplete chunk; record each in the manifest.

    ``redo_skipped``: chunks recorded with skipped frames count as incomplete (a run resumed
    with ``on_error="raise"`` must not keep frames skipped by an earlier ``"skip"`` run).
    """
    t0 = time.perf_counter()
    folder.mkdir(parents=True, exist_ok=True)
    _clean_temporaries(folder)
    recorded = manifest.stages.get(stage, {})
    todo = [c for c in chunks if not manifest.complete(
        stage, c, folder, verify, None if inputs_for is None else inputs_for(c))
        or (redo_skipped and recorded.get(c.name, {}).get("skipped"))]
    done_frames = sum(c.n_frames for c in chunks) - sum(c.n_frames for c in todo)
    failures: list[ChunkFailure] = []
    peak: dict[str, float] = {}
    bar = _progress(sum(c.n_frames for c in chunks), done_frames, stage, progress)
    try:
        jobs = ((c, args_for(c)) for c in todo)
        for chunk, rec, exc in executor.map_unordered(fn, jobs):
            if exc is not None:
                if isinstance(exc, OSError) and not isinstance(exc, InputError):
                    raise ShearsegError(
                        f"{stage}: {chunk.frames_text()}: cannot write under {folder}: {exc}. "
                        "Completed chunks are kept; fix the cause (free space?) and run the "
                        "same command again to resume") from exc
                if not isinstance(exc, InputError) and not _is_worker_death(exc):
                    raise exc
                if _is_worker_death(exc):
                    msg = (f"the worker process running it died repeatedly ({type(exc).__name__}"
                           "; out of memory? try a smaller --chunk-frames)")
                else:
                    msg = f"{type(exc).__name__}: {exc}"
                failures.append(ChunkFailure(chunk, msg))
                log.error("%s: %s failed: %s", stage, chunk.frames_text(), exc)
            else:
                if inputs_for is not None:
                    rec = {**rec, "inputs": inputs_for(chunk)}
                manifest.record(stage, chunk, rec)
                w = rec.get("worker", "driver")
                peak[w] = max(peak.get(w, 0.0), float(rec.get("peak_rss_mb", 0.0)))
            bar.update(chunk.n_frames)
    finally:
        bar.close()
    sk = [(f, m) for c in chunks for f, m in manifest.stages.get(stage, {}).get(c.name, {})
          .get("skipped", [])]
    skipped = pd.DataFrame({"frame": pd.array([f for f, _ in sk], dtype="int64"),
                            "error": [m for _, m in sk]})
    return StageResult(stage, len(chunks), len(todo) - len(failures), len(chunks) - len(todo),
                       sum(c.n_frames for c in chunks),
                       sum(c.n_frames for c in todo if c not in {f.chunk for f in failures}),
                       time.perf_counter() - t0, sorted(failures, key=lambda f: f.chunk.index),
                       skipped, peak)


def _is_worker_death(exc: BaseException) -> bool:
    return type(exc).__name__ in {"KilledWorker", "FutureCancelledError", "CancelledError"}


def _raise_failures(res: StageResult) -> None:
    if res.failures:
        listed = "; ".join(str(f) for f in res.failures[:5])
        more = f" (and {len(res.failures) - 5} more)" if len(res.failures) > 5 else ""
        raise ChunkError(
            f"{res.stage}: {len(res.failures)} chunk(s) failed: {listed}{more}. Completed chunks "
            "are kept; fix the frames and run again to resume, or skip unreadable frames "
            "(--skip-bad-frames, on_error='skip')", res.failures)


# --------------------------------------------------------------------------------------------
# public: the detect stage
# --------------------------------------------------------------------------------------------


def _source_info(source: Any) -> dict[str, Any]:
    idx = np.asarray(getattr(source, "frame_index", np.arange(len(source))), dtype=np.int64)
    return {
        "name": str(getattr(source, "name", type(source).__name__)),
        "n_frames": int(len(source)),
        "shape": [int(s) for s in getattr(source, "shape", (0, 0))],
        "frame_index_sha256": hashlib.sha256(idx.tobytes()).hexdigest()[:16],
    }


def _describe(func: Any) -> str:
    """A description of a task that is stable between runs (no memory addresses)."""
    if hasattr(func, "describe"):
        return str(func.describe())
    if hasattr(func, "__qualname__") and hasattr(func, "__module__"):
        return f"{func.__module__}.{func.__qualname__}"
    return repr(func)


def _check_on_error(on_error: str) -> None:
    if on_error not in ("raise", "skip"):
        raise InputError(f"on_error = {on_error!r}: expected 'raise' or 'skip'")


def run_chunks(source: Any, func: Callable[[Any], Any], out_dir: str | os.PathLike[str], *,
               chunk_frames: int = 500, workers: int = 1, scheduler: str | None = None,
               on_error: OnError = "raise", params: Mapping[str, Any] | None = None,
               force: bool = False, progress: bool = True, dashboard: bool = False,
               max_in_flight: int | None = None, verify: bool = True,
               _executor: Any = None) -> StageResult:
    """Apply ``func`` to every chunk of ``source``, in parallel, resumably.

    Parts go to ``out_dir/features/part-<first>-<last>.parquet``, each sorted by
    (frame, x_px, y_px, size), and are recorded in ``out_dir/manifest.json``.

    Parameters
    ----------
    source : FrameSource
        Picklable frame source: ``len``, slicing ``source[a:b]``, ``frame_index``.
    func : callable
        ``func(frames) -> DataFrame | (DataFrame, skipped) | DetectionResult``, picklable; an
        :class:`InputError` (e.g. ``FrameReadError``) marks the chunk as failed.
    out_dir : path
        Output folder (created).
    chunk_frames : int
        Frames per chunk.
    workers : int
        Worker processes of the local cluster; 1 runs in-process unless ``scheduler`` is given.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``).
    on_error : {"raise", "skip"}
        ``"raise"``: a failed chunk is reported with its frames and :class:`ChunkError` is raised
        after the other chunks are done. ``"skip"``: its frames are recorded as skipped.
    params : mapping, optional
        Parameters that determine the parts (recorded; resuming with others is refused).
    force : bool
        Start over, ignoring the existing manifest.
    progress : bool
        Show a progress bar (frames/s, ETA) on stderr.
    dashboard : bool
        Start the Dask dashboard, bound to 127.0.0.1 only (needs bokeh).
    max_in_flight : int, optional
        Tasks submitted at once (default twice the number of workers); bounds memory.
    verify : bool
        Check the SHA-256 of every recorded part before reusing it.

    Returns
    -------
    StageResult

    Raises
    ------
    ChunkError
        When chunks failed and ``on_error="raise"``.
    """
    _check_on_error(on_error)
    out = Path(out_dir)
    chunks = plan_chunks(getattr(source, "frame_index", len(source)), chunk_frames)
    all_params = {"source": _source_info(source), "chunk_frames": int(chunk_frames),
                  "task": _describe(func), **dict(params or {})}
    manifest = Manifest.open(out, all_params, force=force)
    if force:
        _remove_outputs(out)
    manifest.save()
    ex = _executor or _make_executor(workers, scheduler, dashboard, max_in_flight)
    try:
        src = ex.scatter(source)
        res = _run_stage("detect", chunks, manifest, out / "features", ex, _detect_chunk,
                         lambda c: (src, c, func, str(out / "features"), on_error),
                         progress=progress, verify=verify, redo_skipped=on_error == "raise")
    finally:
        if _executor is None:
            ex.close()
    if on_error == "raise":
        _raise_failures(res)
    return res


def detect_chunked(source: Any, out: str | os.PathLike[str], *, d_small_px: float,
                   d_large_px: float, work_dir: str | os.PathLike[str] | None = None,
                   chunk_frames: int = 500, workers: int = 1, scheduler: str | None = None,
                   on_error: OnError = "raise", force: bool = False, progress: bool = True,
                   detect: Callable[[Any], Any] | None = None,
                   detector_kwargs: Mapping[str, Any] | None = None) -> StageResult:
    """Chunked, resumable, parallel detection into one features table ``out`` (.parquet).

    The parts and the manifest live in ``work_dir`` (default: ``<out>.parts/``); the features
    table is assembled from them in frame order, the same bytes whether or not the run was
    interrupted. This is the engine behind a parallel ``shearseg detect``.

    Parameters
    ----------
    source : FrameSource or path
        Frames.
    out : path
        Features table to write (``.parquet``).
    d_small_px, d_large_px : float
        Particle diameters in the image, px.
    work_dir : path, optional
        Folder of the parts and the manifest.
    chunk_frames, workers, scheduler, on_error, force, progress
        See :func:`run_chunks`.
    detect : callable, optional
        Replaces :class:`DetectTask` (picklable ``detect(frames) -> DataFrame``).
    detector_kwargs : mapping, optional
        Passed to ``detect_frames``.

    Returns
    -------
    StageResult
    """
    out = Path(out)
    if out.suffix.lower() != ".parquet":
        raise InputError(f"{out}: the features table of a chunked run must end in .parquet")
    check_positive("d_small_px", d_small_px)
    check_positive("d_large_px", d_large_px)
    src = _open_source(source, None, None)
    work = Path(work_dir) if work_dir is not None else out.with_name(out.name + ".parts")
    det = detect or _detect_task(src, d_small_px, d_large_px, on_error, detector_kwargs)
    res = run_chunks(src, det, work, chunk_frames=chunk_frames, workers=workers,
                     scheduler=scheduler, on_error=on_error, force=force, progress=progress,
                     params={"d_small_px": float(d_small_px), "d_large_px": float(d_large_px)})
    chunks = plan_chunks(getattr(src, "frame_index", len(src)), chunk_frames)
    _assemble(((work / "features" / c.name, None) for c in chunks), out,
              _table_attrs(src, None, None, d_small_px, d_large_px), _EMPTY_FEATURES)
    return res


def _table_attrs(src: Any, fps: float | None, px_per_mm: float | None, d_small_px: float,
                 d_large_px: float) -> dict[str, Any]:
    """``df.attrs["shearseg"]`` of the tables written by the pipeline."""
    fps = fps if fps is not None else getattr(src, "fps", None)
    px_per_mm = px_per_mm if px_per_mm is not None else getattr(src, "px_per_mm", None)
    return {"frame_shape": [int(s) for s in getattr(src, "shape", (0, 0))],
            "fps": None if fps is None else float(fps),
            "px_per_mm": None if px_per_mm is None else float(px_per_mm),
            "d_small_px": float(d_small_px), "d_large_px": float(d_large_px),
            "source": str(getattr(src, "name", type(src).__name__))}


def _remove_outputs(out: Path) -> None:
    import shutil

    for name in ("features", "links"):
        if (out / name).is_dir():
            shutil.rmtree(out / name)
    for name in ("features.parquet", "tracks.parquet", "profile.json"):
        with contextlib.suppress(FileNotFoundError):
            (out / name).unlink()


# --------------------------------------------------------------------------------------------
# link stage: per-chunk windows with overlap, stitched through the overlap
# --------------------------------------------------------------------------------------------


def _read_window(folder: Path, parts: Sequence[tuple[str, int, int]], lo: int, hi: int
                 ) -> pd.DataFrame:
    """Rows with ``lo <= frame <= hi`` from the parts (name, first, last) that overlap."""
    frames = []
    for name, first, last in parts:
        if last < lo or first > hi:
            continue
        df = pd.read_parquet(folder / name)
        if len(df):
            frames.append(df[(df["frame"] >= lo) & (df["frame"] <= hi)])
    frames = [f for f in frames if len(f)]
    if not frames:
        return pd.DataFrame()
    # parts are sorted and cover increasing, disjoint frame ranges: the concatenation is sorted
    return pd.concat(frames, ignore_index=True)


def _link_chunk(chunk: Chunk, lo: int, hi: int, parts: Sequence[tuple[str, int, int]],
                features_dir: str, links_dir: str, link: Callable[[pd.DataFrame], pd.DataFrame]
                ) -> dict[str, Any]:
    """Worker side of the link stage.

    Links frames ``lo..hi`` (the chunk plus its overlaps) and writes

    - ``links/part-*.parquet``: the chunk's own rows, ``particle`` = local trajectory id;
    - ``links/ids-*.parquet``: per local id, its first own row (frame, x, y, size) and row count;
    - ``links/halo-*.parquet``: the rows of the forward overlap (frame > last_frame) with ids.
    """
    feats = _read_window(Path(features_dir), parts, lo, hi)
    base = chunk.name[len("part-"):]
    out = Path(links_dir)
    if len(feats):
        tracks = link(feats)
        tracks = sort_features(tracks)
        tracks["particle"] = tracks["particle"].astype(np.int64)
        own = tracks[(tracks["frame"] >= chunk.first_frame) & (tracks["frame"] <= chunk.last_frame)]
        own = own.reset_index(drop=True)
        halo = tracks.loc[tracks["frame"] > chunk.last_frame, _KEY + ["particle"]]
        first = own.groupby("particle", sort=True).head(1)[_KEY + ["particle"]]
        counts = own.groupby("particle", sort=True).size()
        ids = first.set_index("particle").join(counts.rename("n")).reset_index()
    else:
        own = feats
        halo = ids = pd.DataFrame()
    files = {
        chunk.name: _write_part(own, out / chunk.name),
        f"ids-{base}": _write_part(ids.reset_index(drop=True), out / f"ids-{base}"),
        f"halo-{base}": _write_part(halo.reset_index(drop=True), out / f"halo-{base}"),
    }
    return {"rows": len(own), "files": files, "peak_rss_mb": _peak_rss_mb(),
            "worker": _worker_id()}


def _stitch(chunks: Sequence[Chunk], links_dir: Path) -> tuple[list[pd.Series], np.ndarray]:
    """Global trajectory ids for every chunk's local ids, and the length of each trajectory.

    Sequential over chunks but cheap: reads only the per-id summaries and the overlap rows.
    Global ids are given in order of first appearance (frame, x_px, y_px, size), so they do not
    depend on the chunking.
    """
    maps: list[pd.Series] = []
    n_global = 0
    owners: list[np.ndarray] = []
    counts: list[np.ndarray] = []
    prev_halo: pd.DataFrame | None = None
    prev_map: pd.Series | None = None
    for chunk in chunks:
        base = chunk.name[len("part-"):]
        ids = pd.read_parquet(links_dir / f"ids-{base}")
        gmap = pd.Series(-1, index=pd.Index(ids.get("particle", pd.Series([], dtype="int64")),
                                            dtype="int64"), dtype="int64")
        if len(ids) and prev_halo is not None and len(prev_halo) and prev_map is not None:
            m = ids.merge(prev_halo, on=_KEY, how="inner", suffixes=("", "_prev"))
            m["g"] = m["particle_prev"].map(prev_map)
            m = m[m["g"].notna()]  # the previous id has own rows, i.e. a global id
            m = m.sort_values(_KEY, kind="mergesort").drop_duplicates("g", keep="first")
            m = m.drop_duplicates("particle", keep="first")
            gmap.loc[m["particle"].to_numpy()] = m["g"].astype(np.int64).to_numpy()
        if len(ids):
            new = ids[gmap.loc[ids["particle"]].to_numpy() < 0].sort_values(_KEY, kind="mergesort")
            gmap.loc[new["particle"].to_numpy()] = np.arange(n_global, n_global + len(new))
            n_global += len(new)
            owners.append(gmap.loc[ids["particle"]].to_numpy())
            counts.append(ids["n"].to_numpy(dtype=np.int64))
        maps.append(gmap)
        prev_halo = pd.read_parquet(links_dir / f"halo-{base}")
        prev_map = gmap
    if not owners:
        return maps, np.zeros(0, dtype=np.int64)
    lengths = np.bincount(np.concatenate(owners), weights=np.concatenate(counts),
                          minlength=n_global)
    return maps, np.rint(lengths).astype(np.int64)


def link_chunks(out_dir: str | os.PathLike[str], chunks: Sequence[Chunk],
                frame_index: Sequence[int] | np.ndarray, manifest: Manifest,
                link: Callable[[pd.DataFrame], pd.DataFrame], *, overlap_frames: int,
                executor: Any, progress: bool = True, verify: bool = True) -> StageResult:
    """Link every chunk over a window of ``overlap_frames`` frames into each neighbour.

    Needs the detect stage complete (its parts recorded in ``manifest``). A ``link`` with a
    ``prepare(sample)`` method (:class:`LinkTask`) is first given features of frames spread over
    the movie (its shear predictor is estimated once). Writes ``out_dir/links/`` and records the
    stage ``"link"`` in the manifest.
    """
    out = Path(out_dir)
    idx = np.asarray(frame_index, dtype=np.int64)
    feats = manifest.stages.get("detect", {})
    parts = [(c.name, c.first_frame, c.last_frame) for c in chunks]
    missing = [c for c in chunks if c.name not in feats]
    if missing:
        raise ShearsegError(f"link: detection missing for {missing[0].frames_text()}")

    def window(c: Chunk) -> tuple[int, int, list[tuple[str, int, int]]]:
        lo = int(idx[max(0, c.start - overlap_frames)])
        hi = int(idx[min(len(idx), c.stop + overlap_frames) - 1])
        return lo, hi, [p for p in parts if not (p[2] < lo or p[1] > hi)]

    def args_for(c: Chunk) -> tuple[Any, ...]:
        lo, hi, near = window(c)
        return (c, lo, hi, near, str(out / "features"), str(out / "links"), link)

    if hasattr(link, "prepare"):
        link = link.prepare(_predictor_sample(out / "features", parts, idx))
    fingerprint = link.fingerprint() if hasattr(link, "fingerprint") else "none"

    def inputs_for(c: Chunk) -> dict[str, str]:
        ins = {p[0]: manifest.digest("detect", p[0]) for p in window(c)[2]}
        ins["link"] = fingerprint
        return ins

    return _run_stage("link", chunks, manifest, out / "links", executor, _link_chunk, args_for,
                      progress=progress, verify=verify, inputs_for=inputs_for)


# --------------------------------------------------------------------------------------------
# assembly: deterministic single files
# --------------------------------------------------------------------------------------------


def _assemble(paths: Iterable[tuple[Path, Callable[[pd.DataFrame], pd.DataFrame] | None]],
              dest: Path, attrs: Mapping[str, Any], empty: pd.DataFrame) -> int:
    """Concatenate parts (in order, each optionally transformed) into ``dest`` atomically.

    Streams one part at a time through a ``pyarrow.parquet.ParquetWriter``, so memory is one
    part. The Arrow schema (and ``df.attrs["shearseg"]``) comes from the first non-empty part.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = 0
    with atomic_path(dest) as tmp:
        writer = None
        schema = None
        try:
            for path, transform in paths:
                df = pd.read_parquet(path)
                if transform is not None:
                    df = transform(df)
                if not len(df):
                    continue
                df.attrs = {"shearseg": dict(attrs)}
                table = pa.Table.from_pandas(df, preserve_index=False)
                if writer is None:
                    schema = table.schema
                    writer = pq.ParquetWriter(tmp, schema, **_parquet_options(schema.names))
                else:
                    table = table.cast(schema)
                writer.write_table(table)
                rows += len(df)
            if writer is None:
                e = empty.copy()
                e.attrs = {"shearseg": dict(attrs)}
                e.to_parquet(tmp, index=False, **_parquet_options(e.columns))
        finally:
            if writer is not None:
                writer.close()
    return rows


_EMPTY_FEATURES = pd.DataFrame({"frame": pd.array([], dtype="int64"),
                                "x_px": pd.array([], dtype="float64"),
                                "y_px": pd.array([], dtype="float64"),
                                "size": pd.array([], dtype="str"),
                                "score": pd.array([], dtype="float64")})
_EMPTY_TRACKS = _EMPTY_FEATURES.assign(particle=pd.array([], dtype="int64"),
                                       vx_px_fr=pd.array([], dtype="float64"),
                                       vy_px_fr=pd.array([], dtype="float64"))


# --------------------------------------------------------------------------------------------
# public: analyze
# --------------------------------------------------------------------------------------------


#: Tracks rows up to which the profile is measured on the whole table at once (about 25 bytes
#: per row in memory); larger tables take the bounded-memory path of :func:`_measure_profile`.
PROFILE_MAX_ROWS = 20_000_000

_PROFILE_COLUMNS = ("frame", "y_px", "vx_px_fr", "size", "t_s")


def _measure_profile(tracks_path: Path, *, n_rows: int, max_rows: int, fps: float,
                     px_per_mm: float, d_large_mm: float, bottom_row_px: float | None, bins: int,
                     exclude_before_s: float, on_fit_error: Literal["raise", "report"],
                     frame_rows: int, plate_gap_mm: float = 0.0,
                     source: str = "tracks") -> Any:
    """The velocity profile of ``tracks.parquet``, in memory bounded by ``max_rows`` rows.

    ``n_rows <= max_rows``: :func:`shearseg.profile.measure_profile` on the columns it uses.
    Otherwise two passes over the file in batches: the histogram grid is fitted
    (``ProfileGrid.from_samples``) to every k-th sample plus the extreme ones (highest z,
    first and last t), so that it spans all the data, then every batch is histogrammed on that
    grid and the histograms are added (``VelocityHistograms``, made to be merged) and analysed
    (``analyze_histograms``). The per-bin estimates use all samples; only the lattice widths
    come from the subsample, so the result is close to, not bit-equal to, ``measure_profile``.
    """
    import pyarrow.parquet as pq

    from .profile import (
        ProfileGrid,
        VelocityHistograms,
        analyze_histograms,
        measure_profile,
        velocity_samples,
    )

    names = pq.read_schema(tracks_path).names
    wanted = [c for c in _PROFILE_COLUMNS if c in names]
    kw: dict[str, Any] = dict(fps=fps, px_per_mm=px_per_mm, bottom_row_px=bottom_row_px)
    if n_rows <= max_rows:
        tracks = pd.read_parquet(tracks_path, columns=wanted)  # what the profile uses
        return measure_profile(tracks, d_large_mm=d_large_mm, bins=bins,
                               exclude_before_s=exclude_before_s, on_fit_error=on_fit_error,
                               where=str(tracks_path), **kw)
    if bottom_row_px is None:
        kw["bottom_row_px"] = frame_rows - 0.5  # the bottom edge, as measure_profile assumes
    pf = pq.ParquetFile(tracks_path)
    batch = max(min(max_rows, 1 << 20), 1)

    def samples() -> Iterator[pd.DataFrame]:
        for b in pf.iter_batches(batch_size=batch, columns=wanted):
            sm = velocity_samples(b.to_pandas(), where=str(tracks_path), **kw)
            yield sm[sm["t_s"] >= exclude_before_s]

    step = -(-n_rows // max_rows)
    picks, extremes, seen, below = [], [], 0, 0
    for sm in samples():
        if len(sm):
            picks.append(sm.iloc[(-seen) % step::step])
            extremes.append(sm.iloc[[int(sm["z_mm"].argmax()), int(sm["t_s"].argmin()),
                                     int(sm["t_s"].argmax())]])
        seen += len(sm)
        below += int((sm["z_mm"] < 0).sum())
    if not seen:
        raise InputError(f"{tracks_path}: no sample with a finite velocity at t_s >= "
                         f"exclude_before_s = {exclude_before_s:g} s ({n_rows} rows)")
    sub = pd.concat([*picks, *extremes], ignore_index=True)
    grid = ProfileGrid.from_samples(sub, bins=bins)
    hist = VelocityHistograms.empty(grid)
    for sm in samples():
        hist.add(sm)
    params = {"fps": fps, "px_per_mm": px_per_mm, "bottom_row_px": kw["bottom_row_px"],
              "exclude_before_s": exclude_before_s, "n_rows": n_rows, "n_below_plate": below,
              "source": source,
              "grid_from": f"{len(sub)} of {seen} samples (bounded memory, max_rows={max_rows})"}
    # The same top-plate rule as measure_profile: a small radius above the data, not above the
    # upper edge of the image.
    z_image_top_mm = (float(kw["bottom_row_px"]) + 0.5) / px_per_mm
    return analyze_histograms(hist, d_large_mm=d_large_mm, on_fit_error=on_fit_error,
                              plate_gap_mm=plate_gap_mm, z_plate_max_mm=z_image_top_mm,
                              params=params)


#: Linker of :func:`analyze` when ``link_kwargs`` names none. The fast linker solves trackpy's
#: problem (the same predictor, search range, memory and objective; tested identical to
#: ``trackpy.link``, tests/test_track.py) 4-6 times faster (0.43-0.46 against 1.9-2.75 ms a frame
#: of 350 beads on one core, benchmarks/bench_scale.py), so a 10^6-frame run on 2 cores links in
#: minutes, not in most of an hour.
ANALYZE_LINKER = "fast"


def _analyze_link_kwargs(link_kwargs: Mapping[str, Any] | None) -> dict[str, Any]:
    """``link_kwargs`` of :func:`analyze` with its default linker.

    ``linker="trackpy"`` is ``link_tracks``' own default and is left out, so the recorded
    parameters of a trackpy run are those of runs made before the default changed: such a run
    resumes with ``linker="trackpy"`` (``--linker trackpy``).
    """
    kw = dict(link_kwargs or {})
    kw.setdefault("linker", ANALYZE_LINKER)
    if kw["linker"] == "trackpy":
        del kw["linker"]
    return kw


def _open_source(source: Any, fps: float | None, px_per_mm: float | None) -> Any:
    if isinstance(source, str | os.PathLike):
        from .imaging.io import open_frames

        return open_frames(source, fps=fps, px_per_mm=px_per_mm)
    return source


def analyze(source: Any, out_dir: str | os.PathLike[str], *, d_small_px: float,
            d_large_px: float, chunk_frames: int = 500, workers: int = 1,
            scheduler: str | None = None, on_error: OnError = "raise",
            fps: float | None = None, px_per_mm: float | None = None,
            bottom_row_px: float | None = None, bins: int = 30, exclude_before_s: float = 0.0,
            profile: bool = True, overlap_frames: int | None = None,
            link_kwargs: Mapping[str, Any] | None = None,
            detector_kwargs: Mapping[str, Any] | None = None,
            detect: Callable[[Any], Any] | None = None,
            link: Callable[[pd.DataFrame], pd.DataFrame] | None = None,
            min_length: int = 10, force: bool = False, progress: bool = True,
            dashboard: bool = False, max_in_flight: int | None = None,
            verify: bool = True, on_fit_error: Literal["raise", "report"] = "raise",
            profile_max_rows: int = PROFILE_MAX_ROWS) -> AnalyzeResult:
    """Detect, track and measure the velocity profile of a movie, chunked and resumable.

    Writes ``out_dir/features.parquet``, ``out_dir/tracks.parquet`` and ``out_dir/profile.json``
    (the object of ``shearseg profile --json``), plus the parts and ``manifest.json`` that make
    the run resumable: calling again with the same arguments after an interruption processes
    only the missing chunks and ends with identical files.

    Parameters
    ----------
    source : FrameSource or path
        Frames (a path is opened with :func:`shearseg.imaging.io.open_frames`).
    out_dir : path
        Output folder.
    d_small_px, d_large_px : float
        Diameters of the small and large particles in the image, px.
    chunk_frames : int
        Frames per chunk (a task). Memory per worker grows with it, not with the movie.
    workers : int
        Worker processes; 1 runs in-process unless ``scheduler`` is given.
    scheduler : str, optional
        Address of an existing Dask scheduler.
    on_error : {"raise", "skip"}
        Unreadable frames: fail the run (after finishing the other chunks) or skip them.
    fps : float, optional
        Frame rate, frames/s (default: the source's).
    px_per_mm : float, optional
        Image scale, px/mm (default: the source's).
    bottom_row_px : float, optional
        Image row of the moving plate, px (default: the bottom edge of the image).
    bins : int
        Depth bins of the velocity profile.
    exclude_before_s : float
        Transient left out of the profile, s.
    profile : bool
        Measure the profile (needs ``fps`` and ``px_per_mm``).
    overlap_frames : int, optional
        Frames each chunk is linked into its neighbours; must cover the linker's memory plus
        half the velocity-fit window so that tracks do not depend on the chunking (default:
        ``link.overlap_frames()``, 32 frames for the defaults of ``link_tracks``, else 16).
    link_kwargs, detector_kwargs : mapping, optional
        Passed to ``link_tracks`` and ``detect_frames``. Without ``"linker"`` in
        ``link_kwargs`` the run links with ``linker="fast"`` (:data:`ANALYZE_LINKER`), not with
        ``link_tracks``' default ``"trackpy"``; ``{"linker": "trackpy"}`` links with trackpy.
    detect, link : callable, optional
        Replace the detection/linking functions (picklable; for tests and other detectors).
    min_length : int
        Shortest trajectory kept, frames (applied after stitching; the default is that of
        ``link_tracks``).
    force : bool
        Start over in ``out_dir``.
    progress, dashboard, max_in_flight, verify
        See :func:`run_chunks`.
    on_fit_error : {"raise", "report"}
        When the exponential fit of the profile fails: raise :class:`~shearseg.errors.FitError`
        (features and tracks are written already) or write ``profile.json`` with the failure.
    profile_max_rows : int
        Up to this many tracks rows the profile is :func:`shearseg.profile.measure_profile` on
        the whole table (``profile.json`` is then exactly what ``shearseg profile --json``
        prints); above it, memory is bounded: see :func:`_measure_profile`.

    Returns
    -------
    AnalyzeResult

    Examples
    --------
    A movie on disk, two local workers (not run here)::

        res = analyze("frames/", "run1", d_small_px=30, d_large_px=60, fps=450, px_per_mm=10,
                      workers=2, exclude_before_s=37)

    With the small stand-ins used by the tests; the second call finds every chunk done:

    >>> import tempfile
    >>> from shearseg._pipeline_fakes import BlobDetect, BlobMovie, NearestLink
    >>> out = tempfile.mkdtemp()
    >>> kw = dict(d_small_px=5, d_large_px=10, chunk_frames=10, detect=BlobDetect(),
    ...           link=NearestLink(), min_length=1, profile=False, progress=False)
    >>> res = analyze(BlobMovie(30), out, **kw)
    >>> res.detect.n_chunks, res.n_features, res.n_particles
    (3, 201, 10)
    >>> again = analyze(BlobMovie(30), out, **kw)
    >>> again.detect.processed, again.detect.reused
    (0, 3)
    """
    t0 = time.perf_counter()
    _check_on_error(on_error)
    check_positive("d_small_px", d_small_px)
    check_positive("d_large_px", d_large_px)

    if isinstance(min_length, bool) or not isinstance(min_length, int) or min_length < 1:
        raise InputError(f"min_length = {min_length!r}: expected an integer >= 1")
    src = _open_source(source, fps, px_per_mm)
    fps = fps if fps is not None else getattr(src, "fps", None)
    px_per_mm = px_per_mm if px_per_mm is not None else getattr(src, "px_per_mm", None)
    if fps is not None:
        check_positive("fps", fps)
    if px_per_mm is not None:
        check_positive("px_per_mm", px_per_mm)
    if profile:  # checked before hours of work, not after
        if fps is None or px_per_mm is None:
            raise InputError("profile: the frame rate (fps) and image scale (px_per_mm) are "
                             "needed; give them (--fps/--px-per-mm or --config) or profile=False "
                             "(--no-profile)")
        if isinstance(bins, bool) or not isinstance(bins, int | np.integer) or bins < 3:
            raise InputError(f"bins = {bins!r}: expected an integer >= 3 (depth bins)")
        check_finite("exclude_before_s", exclude_before_s)
        if float(exclude_before_s) < 0:
            raise InputError(f"exclude_before_s = {exclude_before_s!r}: expected a time >= 0 (s)")
        if bottom_row_px is not None:
            check_finite("bottom_row_px", bottom_row_px)
        if isinstance(profile_max_rows, bool) or not isinstance(profile_max_rows, int) \
                or profile_max_rows < 1:
            raise InputError(f"profile_max_rows = {profile_max_rows!r}: expected an integer >= 1")
    det = detect or _detect_task(src, d_small_px, d_large_px, on_error, detector_kwargs)
    lnk = link or LinkTask(tuple(sorted(_analyze_link_kwargs(link_kwargs).items())),
                           float(d_small_px))
    if overlap_frames is None:
        overlap_frames = int(lnk.overlap_frames()) if hasattr(lnk, "overlap_frames") else 16
    if (isinstance(overlap_frames, bool) or not isinstance(overlap_frames, int)
            or overlap_frames < 1):
        raise InputError(f"overlap_frames = {overlap_frames!r}: expected an integer >= 1")
    out = Path(out_dir)
    chunks = plan_chunks(getattr(src, "frame_index", len(src)), chunk_frames)
    params = {"source": _source_info(src), "chunk_frames": int(chunk_frames),
              "d_small_px": float(d_small_px),
              "d_large_px": float(d_large_px), "detect": _describe(det), "link": _describe(lnk),
              "overlap_frames": int(overlap_frames)}
    manifest = Manifest.open(out, params, force=force)
    if force:
        _remove_outputs(out)
    manifest.save()
    ex = _make_executor(workers, scheduler, dashboard, max_in_flight)
    try:
        shared = ex.scatter(src)
        dres = _run_stage("detect", chunks, manifest, out / "features", ex, _detect_chunk,
                          lambda c: (shared, c, det, str(out / "features"), on_error),
                          progress=progress, verify=verify, redo_skipped=on_error == "raise")
        _raise_failures(dres)  # skip mode: only chunks whose worker died repeatedly
        lres = link_chunks(out, chunks, getattr(src, "frame_index", np.arange(len(src))),
                           manifest, lnk, overlap_frames=overlap_frames, executor=ex,
                           progress=progress, verify=verify)
        _raise_failures(lres)
    finally:
        ex.close()

    attrs = _table_attrs(src, fps, px_per_mm, d_small_px, d_large_px)
    features_path = out / "features.parquet"
    tracks_path = out / "tracks.parquet"
    n_feat = _assemble(((out / "features" / c.name, None) for c in chunks), features_path, attrs,
                       _EMPTY_FEATURES)
    maps, lengths = _stitch(chunks, out / "links")
    keep = lengths >= min_length

    def relabel(gmap: pd.Series) -> Callable[[pd.DataFrame], pd.DataFrame]:
        def f(df: pd.DataFrame) -> pd.DataFrame:
            if not len(df):
                return df
            g = gmap.loc[df["particle"].to_numpy()].to_numpy()
            df = df.assign(particle=g)
            return df[keep[g]].reset_index(drop=True)
        return f

    n_tracks = _assemble(((out / "links" / c.name, relabel(m)) for c, m in
                          zip(chunks, maps, strict=True)), tracks_path, attrs, _EMPTY_TRACKS)
    n_particles = int(keep.sum())

    summary = prof = None
    profile_path = None
    if profile:
        assert fps is not None and px_per_mm is not None  # checked before the work started
        prof = _measure_profile(tracks_path, n_rows=n_tracks, max_rows=profile_max_rows,
                                fps=float(fps), px_per_mm=float(px_per_mm),
                                d_large_mm=float(d_large_px) / float(px_per_mm),
                                bottom_row_px=bottom_row_px, bins=int(bins),
                                exclude_before_s=float(exclude_before_s),
                                on_fit_error=on_fit_error, frame_rows=int(attrs["frame_shape"][0]),
                                plate_gap_mm=float(d_small_px) / float(px_per_mm) / 2,
                                source=str(attrs["source"]))
        summary = prof.summary()
        from .cli import _clean

        profile_path = write_text(out / "profile.json",
                                  json.dumps(_clean(summary), indent=2) + "\n")
    manifest.outputs = {"features.parquet": n_feat, "tracks.parquet": n_tracks}
    manifest.save()
    return AnalyzeResult(out, features_path, tracks_path, profile_path, dres, lres, n_feat,
                         n_tracks, n_particles, summary, prof, time.perf_counter() - t0)
