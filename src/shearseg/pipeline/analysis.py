"""``analyze``: detect, link, stitch, assemble and measure the profile of a movie, resumably."""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .._io import to_jsonable, write_text
from ..errors import InputError, check_positive
from ..profile import ProfileOptions
from .chunks import _EMPTY_FEATURES, _EMPTY_TRACKS, _assemble, _stitch, plan_chunks
from .executors import LazyExecutor, _make_executor
from .manifest import Manifest, _describe, _remove_outputs, _source_info
from .options import PROFILE_MAX_ROWS, ExecutionOptions, LinkOptions, split_options
from .stages import (
    StageResult,
    _detect_chunk,
    _open_source,
    _raise_failures,
    _run_stage,
    _table_attrs,
    link_chunks,
)
from .tasks import LinkTask, _detect_task

__all__ = ["AnalyzeResult", "analyze", "PROFILE_MAX_ROWS", "ANALYZE_LINKER"]

log = logging.getLogger("shearseg.pipeline")

#: Default linker of :func:`analyze` (:class:`LinkOptions`). The fast linker solves trackpy's
#: problem (the same predictor, search range, memory and objective; tested identical to
#: ``trackpy.link``, tests/test_track.py) 4-6 times faster (0.43-0.46 against 1.9-2.75 ms a frame
#: of 350 beads on one core, benchmarks/bench_scale.py), so a 10^6-frame run on 2 cores links in
#: minutes, not in most of an hour.
ANALYZE_LINKER = LinkOptions().linker


@dataclass(frozen=True)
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
    profile : ProfileResult or None
        The velocity profile (``profile.to_dict()`` is the content of ``profile.json``).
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
    profile: Any
    elapsed_s: float

    @property
    def skipped(self) -> pd.DataFrame:
        """Frames left out (``frame``, ``error``)."""
        return self.detect.skipped

    @property
    def reused(self) -> bool:
        """True when every chunk of both stages was found complete (nothing was computed)."""
        return self.detect.processed == 0 and self.link.processed == 0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary of the run (what ``shearseg analyze`` prints on stdout)."""
        return dict(to_jsonable({
            "out": str(self.out_dir),
            "features": str(self.features_path),
            "tracks": str(self.tracks_path),
            "profile": None if self.profile_path is None else str(self.profile_path),
            "frames": self.detect.n_frames,
            "chunks": self.detect.n_chunks,
            "chunks_processed": {"detect": self.detect.processed, "link": self.link.processed},
            "chunks_reused": {"detect": self.detect.reused, "link": self.link.reused},
            "reused": self.reused,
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
        }))

    def report(self) -> str:
        """Readable summary of the run."""
        lines = [
            f"analyze -> {self.out_dir} ({self.elapsed_s:.1f} s)"
            + (": every chunk reused from an earlier run" if self.reused else ""),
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


_PROFILE_COLUMNS = ("frame", "y_px", "vx_px_fr", "size", "t_s")


def _measure_profile(tracks_path: Path, *, n_rows: int, max_rows: int, fps: float,
                     px_per_mm: float, d_large_mm: float, options: ProfileOptions,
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

    from ..profile import (
        ProfileGrid,
        VelocityHistograms,
        analyze_histograms,
        measure_profile,
        velocity_samples,
    )

    opts = options
    names = pq.read_schema(tracks_path).names
    wanted = [c for c in _PROFILE_COLUMNS if c in names]
    if n_rows <= max_rows:
        tracks = pd.read_parquet(tracks_path, columns=wanted)  # what the profile uses
        return measure_profile(tracks, opts, fps=fps, px_per_mm=px_per_mm,
                               d_large_mm=d_large_mm, where=str(tracks_path))
    # the bottom edge by default, as measure_profile assumes
    row = opts.bottom_row_px if opts.bottom_row_px is not None else frame_rows - 0.5
    kw: dict[str, Any] = dict(fps=fps, px_per_mm=px_per_mm, bottom_row_px=row,
                              flip_x=opts.flip_x)
    exclude_before_s = opts.exclude_before_s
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
    intervals = opts.intervals if isinstance(opts.intervals, int) else list(opts.intervals)
    grid = ProfileGrid.from_samples(sub, bins=opts.bins, intervals=intervals,
                                    batches=opts.batches, min_count=opts.min_count)
    hist = VelocityHistograms.empty(grid)
    for sm in samples():
        hist.add(sm)
    params = {"fps": fps, "px_per_mm": px_per_mm, "bottom_row_px": row,
              "exclude_before_s": exclude_before_s, "n_rows": n_rows, "n_below_plate": below,
              "source": source, "flip_x": opts.flip_x,
              "grid_from": f"{len(sub)} of {seen} samples (bounded memory, max_rows={max_rows})"}
    # The same top-plate rule as measure_profile: a small radius above the data, not above the
    # upper edge of the image.
    z_image_top_mm = (float(row) + 0.5) / px_per_mm
    return analyze_histograms(hist, opts, d_large_mm=d_large_mm, plate_gap_mm=plate_gap_mm,
                              z_plate_max_mm=z_image_top_mm, params=params)


def _options(profile: ProfileOptions | bool | None, linking: LinkOptions | None,
             execution: ExecutionOptions | None, overrides: dict[str, Any]
             ) -> tuple[ProfileOptions | None, LinkOptions, ExecutionOptions]:
    """The three option objects of :func:`analyze`, keyword overrides applied (validated)."""
    over = dict(overrides)
    legacy = over.pop("link_kwargs", None)  # the former pass-through dict of link_tracks
    p_kw, l_kw, e_kw = split_options(over, ProfileOptions, LinkOptions, ExecutionOptions)
    if legacy:
        l_kw = {**dict(legacy), **l_kw}
    lo = (linking or LinkOptions()).replace(**l_kw) if l_kw else (linking or LinkOptions())
    ex = (execution or ExecutionOptions()).replace(**e_kw) if e_kw \
        else (execution or ExecutionOptions())
    if profile is False or profile is None:
        return None, lo, ex
    base = ProfileOptions() if profile is True else profile
    if not isinstance(base, ProfileOptions):
        raise InputError(f"profile = {profile!r}: expected ProfileOptions, True or False")
    return ProfileOptions.build(base, p_kw), lo, ex


def analyze(source: Any, out_dir: str | os.PathLike[str], *, d_small_px: float,
            d_large_px: float, fps: float | None = None, px_per_mm: float | None = None,
            profile: ProfileOptions | bool = True, linking: LinkOptions | None = None,
            execution: ExecutionOptions | None = None,
            detector_kwargs: Mapping[str, Any] | None = None,
            detect: Callable[[Any], Any] | None = None,
            link: Callable[[pd.DataFrame], pd.DataFrame] | None = None,
            frames: str | slice | Sequence[int] | None = None,
            force: bool = False, **options: Any) -> AnalyzeResult:
    """Detect, track and measure the velocity profile of a movie, chunked and resumable.

    Writes ``out_dir/features.parquet``, ``out_dir/tracks.parquet`` and ``out_dir/profile.json``
    (the object of ``shearseg profile --json``), plus the parts and ``manifest.json`` that make
    the run resumable: calling again with the same arguments after an interruption processes
    only the missing chunks and ends with identical files. A call that finds every chunk done
    starts no cluster.

    Parameters
    ----------
    source : FrameSource or path
        Frames (a path is opened with :func:`shearseg.imaging.io.open_frames`).
    out_dir : path
        Output folder.
    d_small_px, d_large_px : float
        Diameters of the small and large particles in the image, px.
    fps : float, optional
        Frame rate, frames/s (default: the source's).
    px_per_mm : float, optional
        Image scale, px/mm (default: the source's).
    profile : ProfileOptions or bool
        How the profile is measured (:class:`shearseg.profile.ProfileOptions`; True: the
        defaults); False stops after the tracks. Measuring it needs ``fps`` and ``px_per_mm``.
    linking : LinkOptions, optional
        How features are linked (:class:`LinkOptions`; default: the fast linker).
    execution : ExecutionOptions, optional
        Chunks, workers, scheduler, bad frames, progress bars (:class:`ExecutionOptions`).
    detector_kwargs : mapping, optional
        Further settings of the detector (``detect_frames`` keywords), checked against the
        frame shape before any chunk runs.
    detect, link : callable, optional
        Replace the detection/linking functions (picklable; for tests and other detectors).
        With ``link`` only ``min_length`` and ``overlap_frames`` of ``linking`` apply.
    frames : str, slice or sequence of int, optional
        Positions in the source to analyse (Python slice syntax, ``"100:5000"``, ``"-500:"``;
        see :func:`shearseg.imaging.detect.parse_frames`); default all.
    force : bool
        Start over in ``out_dir``.
    **options
        Fields of :class:`~shearseg.profile.ProfileOptions`, :class:`LinkOptions` or
        :class:`ExecutionOptions` replacing those given (``bins=20``, ``workers=2``,
        ``min_length=5``, ...).

    Returns
    -------
    AnalyzeResult

    Examples
    --------
    A movie on disk, two local workers (not run here)::

        res = analyze("frames/", "run1", d_small_px=30, d_large_px=60, fps=450, px_per_mm=10,
                      profile=ProfileOptions(exclude_before_s=37),
                      execution=ExecutionOptions(workers=2))

    With the small stand-ins used by the tests; the second call finds every chunk done:

    >>> import tempfile
    >>> from shearseg.testing import BlobDetect, BlobMovie, NearestLink
    >>> out = tempfile.mkdtemp()
    >>> kw = dict(d_small_px=5, d_large_px=10, chunk_frames=10, detect=BlobDetect(),
    ...           link=NearestLink(), min_length=1, profile=False, progress=False)
    >>> res = analyze(BlobMovie(30), out, **kw)
    >>> res.detect.n_chunks, res.n_features, res.n_particles
    (3, 201, 10)
    >>> again = analyze(BlobMovie(30), out, **kw)
    >>> again.detect.processed, again.detect.reused, again.reused
    (0, 3, True)
    """
    t0 = time.perf_counter()
    popts, lopts, eopts = _options(profile, linking, execution, options)
    check_positive("d_small_px", d_small_px)
    check_positive("d_large_px", d_large_px)
    src = _open_source(source, fps, px_per_mm)
    if frames is not None:
        from ..imaging.detect import parse_frames
        from ..imaging.io import FrameSubset

        src = FrameSubset(src, parse_frames(frames, len(src)))
    fps = fps if fps is not None else getattr(src, "fps", None)
    px_per_mm = px_per_mm if px_per_mm is not None else getattr(src, "px_per_mm", None)
    if fps is not None:
        check_positive("fps", fps)
    if px_per_mm is not None:
        check_positive("px_per_mm", px_per_mm)
    if popts is not None and (fps is None or px_per_mm is None):  # before hours of work
        raise InputError("profile: the frame rate (fps) and image scale (px_per_mm) are "
                         "needed; give fps and px_per_mm (or a source that knows them), or "
                         "profile=False")
    on_error = eopts.on_error
    det = detect or _detect_task(src, d_small_px, d_large_px, on_error, detector_kwargs)
    lnk = link or LinkTask(tuple(sorted(lopts.link_kwargs().items())), float(d_small_px))
    overlap_frames = lopts.overlap_frames
    if overlap_frames is None:
        overlap_frames = int(lnk.overlap_frames()) if hasattr(lnk, "overlap_frames") else 16
    out = Path(out_dir)
    chunks = plan_chunks(getattr(src, "frame_index", len(src)), eopts.chunk_frames)
    params = {"source": _source_info(src), "chunk_frames": eopts.chunk_frames,
              "d_small_px": float(d_small_px),
              "d_large_px": float(d_large_px), "detect": _describe(det), "link": _describe(lnk),
              "overlap_frames": int(overlap_frames)}
    manifest = Manifest.open(out, params, force=force)
    if force:
        _remove_outputs(out)
    manifest.save()
    # the cluster starts when the first chunk has to be computed: a rerun that reuses every
    # chunk starts none
    ex = LazyExecutor(lambda: _make_executor(eopts.workers, eopts.scheduler, eopts.dashboard,
                                             eopts.max_in_flight))
    shared = cache(lambda: ex.scatter(src))
    try:
        dres = _run_stage("detect", chunks, manifest, out / "features", ex, _detect_chunk,
                          lambda c: (shared(), c, det, str(out / "features"), on_error),
                          progress=eopts.progress, verify=eopts.verify,
                          redo_skipped=on_error == "raise")
        _raise_failures(dres)  # skip mode: only chunks whose worker died repeatedly
        lres = link_chunks(out, chunks, getattr(src, "frame_index", np.arange(len(src))),
                           manifest, lnk, overlap_frames=overlap_frames, executor=ex,
                           progress=eopts.progress, verify=eopts.verify)
        _raise_failures(lres)
    finally:
        ex.close()

    attrs = _table_attrs(src, fps, px_per_mm, d_small_px, d_large_px)
    features_path = out / "features.parquet"
    tracks_path = out / "tracks.parquet"
    # features.parquet is written by a thread while the tracks and the profile are made: nothing
    # below reads it, Parquet reading and writing release the GIL, and the workers are idle by
    # now, so the driver's tail runs on two cores instead of one
    with ThreadPoolExecutor(1, thread_name_prefix="shearseg-assemble") as pool:
        feat_job = pool.submit(_assemble, [(out / "features" / c.name, None) for c in chunks],
                               features_path, attrs, _EMPTY_FEATURES)
        tracks_out = _tracks_and_profile(out, chunks, attrs, tracks_path, lopts, eopts, popts,
                                         fps, px_per_mm, d_small_px, d_large_px)
        n_feat = feat_job.result()
    n_tracks, n_particles, prof, profile_path = tracks_out
    manifest.outputs = {"features.parquet": n_feat, "tracks.parquet": n_tracks}
    manifest.save()
    res = AnalyzeResult(out, features_path, tracks_path, profile_path, dres, lres, n_feat,
                        n_tracks, n_particles, prof, time.perf_counter() - t0)
    if res.reused:
        log.info("analyze: every chunk of %s reused (no detection or linking was needed)", out)
    return res


def _tracks_and_profile(out: Path, chunks: Sequence[Any], attrs: Mapping[str, Any],
                        tracks_path: Path, lopts: LinkOptions, eopts: ExecutionOptions,
                        popts: ProfileOptions | None, fps: float | None,
                        px_per_mm: float | None, d_small_px: float, d_large_px: float
                        ) -> tuple[int, int, Any, Path | None]:
    """:func:`analyze`'s tail after the features: stitch the links, write ``tracks.parquet``
    and measure and write the profile. Returns the tracks' rows, the particles kept, the
    profile (None without one) and its path."""
    maps, lengths = _stitch(chunks, out / "links")
    keep = lengths >= lopts.min_length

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

    prof = None
    profile_path = None
    if popts is not None:
        assert fps is not None and px_per_mm is not None  # checked before the work started
        prof = _measure_profile(tracks_path, n_rows=n_tracks, max_rows=eopts.profile_max_rows,
                                fps=float(fps), px_per_mm=float(px_per_mm),
                                d_large_mm=float(d_large_px) / float(px_per_mm), options=popts,
                                frame_rows=int(attrs["frame_shape"][0]),
                                plate_gap_mm=float(d_small_px) / float(px_per_mm) / 2,
                                source=str(attrs["source"]))
        profile_path = write_text(out / "profile.json",
                                  json.dumps(prof.to_dict(), indent=2) + "\n")
    return n_tracks, n_particles, prof, profile_path
