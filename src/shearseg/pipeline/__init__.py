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

Where things live: :mod:`~shearseg.pipeline.chunks` (chunks, parts, row order, assembly),
:mod:`~shearseg.pipeline.manifest` (the run record), :mod:`~shearseg.pipeline.executors`
(in-process or Dask), :mod:`~shearseg.pipeline.tasks` (detect and link tasks),
:mod:`~shearseg.pipeline.stages` (running a stage over the chunks),
:mod:`~shearseg.pipeline.options` (link and execution settings) and
:mod:`~shearseg.pipeline.analysis` (:func:`analyze`).
"""

from __future__ import annotations

from ..profile import ProfileOptions
from .analysis import ANALYZE_LINKER, AnalyzeResult, analyze
from .chunks import FEATURE_SORT, Chunk, plan_chunks, sort_features
from .executors import CLUSTER_CONFIG, WORKER_ENVIRON, local_cluster
from .manifest import MANIFEST_NAME, Manifest
from .options import PROFILE_MAX_ROWS, ExecutionOptions, LinkOptions
from .stages import ChunkError, ChunkFailure, StageResult, detect_chunked, link_chunks, run_chunks
from .tasks import DetectTask, LinkTask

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
    "CLUSTER_CONFIG",
    "analyze",
    "ProfileOptions",
    "LinkOptions",
    "ExecutionOptions",
    "MANIFEST_NAME",
    "PROFILE_MAX_ROWS",
    "FEATURE_SORT",
    "ANALYZE_LINKER",
    "sort_features",
]
