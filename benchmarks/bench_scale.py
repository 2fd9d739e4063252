"""Throughput and scaling of the chunked pipeline, projected honestly to 10^6 frames.

Writes a synthetic movie of 1280 x 400 px frames (the paper's window at 10 px/mm, 3 and 6 mm
beads, i.e. 30 and 60 px, the dense ``"push"`` packing, ~350 beads a frame) as one uncompressed
multi-page 8-bit TIFF (what high-speed cameras record: raw frames, no decoding; rendered by two
processes), optionally also as a folder of PNG files (``--sources png,tiff``), then

1. runs the whole of ``shearseg.pipeline.analyze`` -- detect, link, stitch, assemble and the
   velocity profile -- as a real run does: chunks of 500 frames (``analyze``'s default), the
   linker of ``--linker`` (default ``fast``, the default of ``shearseg analyze``), the profile on
   the bounded-memory path it takes for 10^6 frames (``profile_max_rows`` scaled with the
   movie, so the tracks are subsampled at the same ratio), on a Dask LocalCluster of 1 and of 2
   worker processes (one thread each) reached through ``scheduler=ADDRESS``. Each run goes into a
   fresh output folder. Every configuration runs the first ``--frames / 2`` and all ``--frames``
   frames of the movie, ``--repeat`` rounds, after one cold run of each source; the sources and
   the two lengths are interleaved in every round (their order reversed every other round), so
   PNG and TIFF see the same load. The cost *per frame* is the marginal one,
   (T(n) - T(n/2)) / (n/2) from the medians, so nothing that is paid once per run (connecting,
   learning the appearance, the shear-predictor sample, the profile fit, the assembly's set-up)
   is spread over the frames of a short movie; those fixed costs are reported on their own:
   starting the cluster, the extra time of the first (cold) run, and the per-run intercept
   T(n/2) - n/2 x per-frame. The projected time for 10^6 frames is fixed + 10^6 x per-frame,
   for 2 workers on this machine: **the wall time, the headline**. Beside it, so that a reader
   can judge it on a shared machine: the projection of every round on its own (the spread), the
   cores other processes used during the runs (``/proc/stat`` minus the CPU of the driver and
   the workers) and the hypervisor stole, the analytic disc kernels timed in-process after every
   run (a load gauge: code no pipeline change touches), and the CPU time the pipeline's
   processes spent per frame (the floor the wall time would reach on 2 cores kept busy by it
   alone).
2. times the stages on one core in-process (read by offset and page by page, and the PNG files
   with ``--sources png``; detect with the appearance learned from the movie, as ``analyze``
   does, and with the analytic disc kernels, the detector before it, interleaved; link with
   ``trackpy`` and ``fast``; CPU ms per frame, medians), and the pipeline machinery alone
   (trivial detector and linker).

Timings are medians of repeated runs; the machine may be shared (the load average, a probe of
the parallelism it gives, the other processes' cores and the disc-kernel gauge are printed) --
when it is busy, the spread of the rounds and the gauge say how far to trust the wall time.

Usage::

    python benchmarks/bench_scale.py                   # 2000 frames, chunks of 500, 3 rounds
    python benchmarks/bench_scale.py --frames 4000 --repeat 5
    python benchmarks/bench_scale.py --sources png,tiff --linker trackpy
    python benchmarks/bench_scale.py --keep /tmp/bench   # keep (and reuse) the movie
"""

from __future__ import annotations

import argparse
import hashlib
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

#: Frames of the run the projection is for.
N_PROJECT = 10**6
#: Tracks rows above which ``analyze`` takes the bounded-memory profile, per 10^6 frames.
PROFILE_ROWS_PER_FRAME = 20.0  # PROFILE_MAX_ROWS (2 x 10^7) / 10^6 frames


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _machine() -> str:
    load = os.getloadavg()
    return (f"{platform.node()}: {os.cpu_count()} CPUs, {_cpu_model()}, Python "
            f"{platform.python_version()}, load average {load[0]:.2f} {load[1]:.2f} "
            f"{load[2]:.2f}")


def _spin(n: int) -> float:
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i
    return time.perf_counter() - t0


def machine_scaling(n: int = 4_000_000) -> float:
    """Throughput of 2 processes over 1 process for a perfectly parallel pure-Python loop.

    2.0 on an idle 2-core machine; less when other work holds the cores. The pipeline's ratio is
    to be read against this one, measured at the same time.
    """
    import multiprocessing as mp

    one = _spin(n)
    with mp.get_context("spawn").Pool(2) as pool:
        pool.map(_spin, [1000, 1000])  # start-up
        t0 = time.perf_counter()
        pool.map(_spin, [n, n])
        two = time.perf_counter() - t0
    return 2 * one / two


# --------------------------------------------------------------------------------------------
# the movie
# --------------------------------------------------------------------------------------------


def _experiment(n_frames: int, seed: int, dynamics: str) -> Any:
    from shearseg.imaging.synth import SyntheticExperiment

    return SyntheticExperiment(n_frames=n_frames, shape=(400, 1280), px_per_mm=10.0, fps=450.0,
                               d_small_mm=3.0, d_large_mm=6.0, seed=seed, dynamics=dynamics)


def _render_range(args: tuple[str, int, int, int, int, str]) -> None:
    """Render frames ``a .. b - 1`` into the TIFF created by :func:`make_tiff` (8-bit, rounded
    as ``write_frames`` rounds)."""
    import numpy as np
    import tifffile

    path, n_frames, a, b, seed, dynamics = args
    exp = _experiment(n_frames, seed, dynamics)
    mm = tifffile.memmap(path, mode="r+")
    for k in range(a, b):
        mm[k] = np.rint(exp.read_frame(k) * 255.0).astype(np.uint8)
    mm.flush()
    del mm


def make_tiff(path: Path, n_frames: int, seed: int, dynamics: str = "push",
              processes: int = 2) -> Path:
    """A synthetic movie of ``n_frames`` 1280 x 400 px frames as one uncompressed 8-bit TIFF.

    One page per frame, the pixel data in one block (tifffile "shaped"), rendered by
    ``processes`` processes (frames are independent: the noise of frame ``k`` is seeded by
    ``k`` and the packing is simulated from the start in each process). Written to a temporary
    name and renamed.
    """
    import multiprocessing as mp

    import numpy as np
    import tifffile

    from shearseg._io import atomic_path

    with atomic_path(path) as tmp:
        mm = tifffile.memmap(tmp, shape=(n_frames, 400, 1280), dtype=np.uint8,
                             photometric="minisblack")
        del mm
        edges = np.linspace(0, n_frames, processes + 1).astype(int)
        jobs = [(str(tmp), n_frames, int(a), int(b), seed, dynamics)
                for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]
        with mp.get_context("spawn").Pool(len(jobs)) as pool:
            pool.map(_render_range, jobs)
    return path


def make_png_folder(tiff: Path, folder: Path) -> Path:
    """The frames of ``tiff`` (same uint8 values) as 8-bit PNG files in ``folder``."""
    import imageio.v3 as iio
    import tifffile

    from shearseg._io import atomic_path

    folder.mkdir(parents=True, exist_ok=True)
    with tifffile.TiffFile(tiff) as tif:
        for k, page in enumerate(tif.pages):
            path = folder / f"frame_{k:06d}.png"
            with atomic_path(path) as tmp:
                iio.imwrite(tmp, page.asarray(), extension=".png")
    return folder


def movie_is_there(tiff: Path, n_frames: int) -> bool:
    if not tiff.is_file():
        return False
    import tifffile

    with tifffile.TiffFile(tiff) as tif:
        return len(tif.pages) == n_frames


# --------------------------------------------------------------------------------------------
# pipeline runs
# --------------------------------------------------------------------------------------------


def _machine_cpu_s() -> tuple[float, float]:
    """CPU seconds the whole machine has been busy (user, nice, system, irq, softirq) and has
    had stolen by the hypervisor since boot, from ``/proc/stat`` (NaN where it is missing)."""
    try:
        with open("/proc/stat") as fh:
            fields = fh.readline().split()
    except OSError:
        return float("nan"), float("nan")
    if not fields or fields[0] != "cpu":
        return float("nan"), float("nan")
    ticks = [float(v) for v in fields[1:]]
    hz = float(os.sysconf("SC_CLK_TCK"))
    busy = ticks[0] + ticks[1] + ticks[2] + ticks[5] + ticks[6]
    steal = ticks[7] if len(ticks) > 7 else 0.0
    return busy / hz, steal / hz


def _cpu_snapshot(client: Any) -> dict[str, float]:
    """CPU seconds so far of the driver (every thread: scheduler, nannies, assembly, profile),
    of the worker processes, and of the whole machine."""
    busy, steal = _machine_cpu_s()
    workers = client.run(time.process_time)
    return {"driver": time.process_time(), "workers": float(sum(workers.values())),
            "machine": busy, "steal": steal}


def run_once(source: Any, out: Path, *, scheduler: str, chunk_frames: int,
             linker: str, client: Any = None) -> dict[str, float]:
    """One ``analyze`` run into a fresh ``out``: wall times of the whole call and its stages,
    and (with ``client``) the CPU seconds of the pipeline's processes and of everything else
    on the machine meanwhile."""
    from shearseg.pipeline import analyze

    if out.exists():
        shutil.rmtree(out)
    n = len(source)
    before = _cpu_snapshot(client) if client is not None else None
    t0 = time.perf_counter()
    res = analyze(source, out, d_small_px=30.0, d_large_px=60.0, fps=450.0, px_per_mm=10.0,
                  chunk_frames=chunk_frames, workers=2, scheduler=scheduler, progress=False,
                  linker=linker, on_fit_error="report",
                  profile_max_rows=max(1000, int(PROFILE_ROWS_PER_FRAME * n)))
    wall = time.perf_counter() - t0
    mem = [*res.detect.peak_rss_mb.values(), *res.link.peak_rss_mb.values()]
    r = {"wall_s": wall, "detect_s": res.detect.elapsed_s, "link_s": res.link.elapsed_s,
         "rest_s": wall - res.detect.elapsed_s - res.link.elapsed_s,
         "peak_mb": max(mem), "features_per_frame": res.n_features / n, "frames": n}
    if before is not None:
        after = _cpu_snapshot(client)
        d = {k: after[k] - before[k] for k in after}
        r["cpu_s"] = d["driver"] + d["workers"]
        # what the rest of the machine ran meanwhile (other users' jobs), in cores
        r["others_cores"] = max(d["machine"] - r["cpu_s"], 0.0) / wall
        r["steal_cores"] = d["steal"] / wall
    return r


KEYS = ("wall_s", "detect_s", "link_s", "rest_s")


class DiscGauge:
    """The analytic disc kernels (code the pipeline's changes do not touch) timed in-process on
    a few frames: CPU ms per frame, median. Measured after every pipeline run, it says how fast
    this shared machine was at that moment."""

    def __init__(self, source: Any, n_frames: int = 12) -> None:
        import numpy as np

        from shearseg.imaging.detect import Detector

        m = min(n_frames, len(source))
        self.frames = [source[int(k)] for k in np.linspace(0, len(source) - 1, m)]
        self.det = Detector(d_small_px=30.0, d_large_px=60.0, shape=self.frames[0].shape)
        self.det.detect_arrays(self.frames[0], 0)

    def __call__(self) -> float:
        ts = []
        for i, fr in enumerate(self.frames):
            t0 = time.process_time()
            self.det.detect_arrays(fr, i)
            ts.append(time.process_time() - t0)
        return 1e3 * statistics.median(ts)


def measure_sources(sources: dict[str, Any], base: Path, workers: int, *, chunk_frames: int,
                    linker: str, repeat: int, gauge: DiscGauge) -> dict[str, dict[str, Any]]:
    """Runs of the first half and of all of each source on one fresh ``local_cluster(workers)``.

    The sources and the two lengths are interleaved, in rounds (round ``i``: every source,
    the order of the sources and of the lengths reversed every other round), so that each
    source sees the same load; after every run the disc kernels are timed in-process
    (:class:`DiscGauge`). Per source: the cluster start-up time, the cold first run, the medians
    per length, the marginal cost per frame of each part from the medians (s/frame of the movie,
    all workers together) and from each round on its own (its spread), the gauge, the CPU the
    pipeline's processes used and the cores the rest of the machine used meanwhile.
    """
    from distributed import Client

    from shearseg.pipeline import local_cluster

    names = list(sources)
    n2 = min(len(s) for s in sources.values())
    n1 = n2 // 2
    t0 = time.perf_counter()
    cluster = local_cluster(workers)
    client = Client(cluster)
    client.run(lambda: None)  # every worker process is up and answering
    start_s = time.perf_counter() - t0
    runs: dict[str, dict[int, list[dict[str, float]]]] = {s: {n1: [], n2: []} for s in names}
    cold: dict[str, float] = {}
    try:
        kw = dict(scheduler=cluster.scheduler_address, chunk_frames=chunk_frames, linker=linker,
                  client=client)
        for name in names:  # imports, numba, first allocations, page cache
            cold[name] = run_once(sources[name][:n1], base / "out", **kw)["wall_s"]
            print(f"  {name}, {workers} workers: cold run of {n1} frames {cold[name]:.1f} s "
                  f"(cluster start {start_s:.1f} s)", flush=True)
        for i in range(repeat):
            order = names if i % 2 == 0 else names[::-1]
            lengths = (n1, n2) if i % 2 == 0 else (n2, n1)
            for name in order:
                for n in lengths:
                    r = run_once(sources[name][:n], base / "out", **kw)
                    r["gauge_ms"] = gauge()
                    runs[name][n].append(r)
                    print(f"  round {i + 1}, {name}, {n} frames: {r['wall_s']:.1f} s (detect "
                          f"{r['detect_s']:.1f}, link {r['link_s']:.1f}, rest {r['rest_s']:.1f})"
                          f", {n / r['wall_s']:.1f} f/s, peak {r['peak_mb']:.0f} MiB; others "
                          f"{r['others_cores']:.2f} cores, steal {r['steal_cores']:.2f}; disc "
                          f"kernels {r['gauge_ms']:.2f} ms, load {os.getloadavg()[0]:.1f}",
                          flush=True)
    finally:
        client.close()
        cluster.close()
    out: dict[str, dict[str, Any]] = {}
    for name in names:
        rs = runs[name]
        med = {n: {k: statistics.median(r[k] for r in rs[n]) for k in KEYS} for n in rs}
        per_frame = {k: (med[n2][k] - med[n1][k]) / (n2 - n1) for k in KEYS}
        rounds = [(b["wall_s"] - a["wall_s"]) / (n2 - n1) for a, b in zip(rs[n1], rs[n2],
                                                                           strict=True)]
        every = rs[n1] + rs[n2]
        cpu = (statistics.median(r["cpu_s"] for r in rs[n2])
               - statistics.median(r["cpu_s"] for r in rs[n1])) / (n2 - n1)
        out[name] = {
            "workers": workers, "start_s": start_s, "cold_extra_s": cold[name] - med[n1]["wall_s"],
            "intercept_s": med[n1]["wall_s"] - n1 * per_frame["wall_s"], "per_frame": per_frame,
            "per_frame_rounds": rounds, "med": med, "n1": n1, "n2": n2,
            "cpu_per_frame_s": cpu,
            "gauge_ms": [r["gauge_ms"] for r in every],
            "others_cores": statistics.median(r["others_cores"] for r in every),
            "steal_cores": statistics.median(r["steal_cores"] for r in every),
            "peak_mb": max(r["peak_mb"] for r in every),
            "features_per_frame": rs[n2][0]["features_per_frame"]}
    return out


def fixed_s(res: dict[str, Any]) -> float:
    """What a run pays once: starting the cluster, the cold start, the per-run intercept."""
    return float(res["start_s"] + max(res["cold_extra_s"], 0.0) + res["intercept_s"])


# --------------------------------------------------------------------------------------------
# one core, in-process
# --------------------------------------------------------------------------------------------


def stage_costs(sources: dict[str, Path], n: int) -> dict[str, Any]:
    """CPU ms per frame of each stage on one core, in-process (medians over frames, and under
    ``"means"`` the means; linking: the whole ``n`` frames, the shear predictor estimated
    beforehand, velocities included).

    The ``n`` consecutive frames are taken from the second half of the movie, the frames whose
    cost the pipeline runs' marginal cost measures. Detection is timed as ``detect_frames``
    runs it in the pipeline: ``Detector.detect_arrays`` per frame, plus the share of a frame in
    building the features table of all the frames at once. The pipeline pays the mean (a frame
    that takes longer is not made up by one that is quick), and on this machine the mean of
    the detection was 0.2-1.9 ms above its median (interruptions and hard frames): a median
    compared with the pipeline's marginal cost counts that as pipeline overhead.

    Each frame is read, detected and dropped, as in the pipeline (holding every frame would
    add the page faults of fresh memory to the reading time).
    """
    from shearseg.imaging.detect import Detector, learn_appearance
    from shearseg.imaging.detect.detector import _arrays_to_frame
    from shearseg.imaging.io import open_frames
    from shearseg.imaging.track import estimate_shear_profile, link_tracks

    out: dict[str, Any] = {}
    means: dict[str, float] = {}
    readers = {name: open_frames(path) for name, path in sources.items()}
    if "tiff" in readers:
        paged = open_frames(sources["tiff"])
        paged._block = None  # the reader of TIFF files without a contiguous block
        readers["tiff page by page"] = paged
    first = next(iter(readers.values()))
    m = min(n, len(first))
    base = min(len(first) // 2, len(first) - m)  # the marginal half of the pipeline runs
    # the detector analyze runs (the appearance learned from the movie, once), and the one
    # with the analytic disc kernels (the detector before the learned appearance)
    t0 = time.process_time()
    app = learn_appearance(first, 30.0, 60.0)
    out["learn appearance s"] = time.process_time() - t0
    dets = {"detect": Detector(d_small_px=30.0, d_large_px=60.0, shape=first.shape,
                               appearance=app),
            "detect, disc kernels": Detector(d_small_px=30.0, d_large_px=60.0,
                                             shape=first.shape)}
    for det in dets.values():
        det.detect(first[base], frame_number=base)
    digests: dict[str, list[str]] = {}
    t_read: dict[str, list[float]] = {name: [] for name in readers}
    t_det: dict[str, list[float]] = {name: [] for name in dets}
    found: dict[str, list[Any]] = {name: [] for name in dets}
    for i in range(m):
        for name, src in readers.items():
            t0 = time.process_time()
            fr = src[base + i]
            t_read[name].append(time.process_time() - t0)
            digests.setdefault(name, []).append(hashlib.sha1(fr.tobytes()).hexdigest())
        for name, det in dets.items():  # interleaved: the same load
            # what detect_frames does per frame: the detector's arrays (its one table a chunk
            # is built below); Detector.detect's table per frame would add 0.4-1.2 ms of
            # pandas that the pipeline never pays
            t0 = time.process_time()
            f = det.detect_arrays(fr, base + i)
            t_det[name].append(time.process_time() - t0)
            found[name].append(f)
        del fr
    ref = next(iter(digests.values()))
    assert all(d == ref for d in digests.values()), "the sources hold different frames"
    for name in readers:
        out[f"read {name}"] = 1e3 * statistics.median(t_read[name])
        means[f"read {name}"] = 1e3 * statistics.fmean(t_read[name])
    tables = {}
    for name in dets:
        t0 = time.process_time()
        tables[name] = _arrays_to_frame(found[name])  # the chunk's table, as detect_frames
        per_frame = (time.process_time() - t0) / m
        out[name] = 1e3 * (statistics.median(t_det[name]) + per_frame)
        means[name] = 1e3 * (statistics.fmean(t_det[name]) + per_frame)
    features = tables["detect"]
    features.attrs["shearseg"] = {"d_small_px": 30.0, "d_large_px": 60.0}
    pred = estimate_shear_profile(features, bin_px=30.0, max_disp_px=30.0)
    for linker in ("trackpy", "fast"):
        link_tracks(features[features["frame"] < base + 20], predictor=pred, linker=linker)
        ts = []
        for _ in range(3):
            t0 = time.process_time()
            link_tracks(features, predictor=pred, linker=linker, min_length=1)
            ts.append(time.process_time() - t0)
        out[f"link {linker}"] = means[f"link {linker}"] = 1e3 * statistics.median(ts) / m
    out["features/frame"] = len(features) / m
    out["means"] = means
    for src in readers.values():
        close = getattr(src, "close", None)
        if close is not None:
            close()
    return out


class GridDetect:
    """Machinery only: ``per_frame`` fixed features per frame, no pixel is read."""

    def __init__(self, per_frame: int = 350) -> None:
        self.per_frame = per_frame

    def describe(self) -> str:
        return f"GridDetect({self.per_frame})"

    def __call__(self, frames: Any) -> Any:
        import numpy as np
        import pandas as pd

        f = np.repeat(np.asarray(frames.frame_index, dtype=np.int64), self.per_frame)
        k = np.tile(np.arange(self.per_frame), len(frames.frame_index))
        return pd.DataFrame({"frame": f, "x_px": (k % 35) * 36.0 + 0.01 * f,
                             "y_px": (k // 35) * 40.0, "size": np.where(k % 3, "S", "L"),
                             "score": 1.0})


class GridLink:
    """Machinery only: the i-th feature of every frame is particle i."""

    def describe(self) -> str:
        return "GridLink"

    def __call__(self, features: Any) -> Any:
        import numpy as np

        key = np.round(features["y_px"].to_numpy() / 40.0) * 35 + np.round(
            (features["x_px"].to_numpy() - 0.01 * features["frame"].to_numpy()) / 36.0)
        return features.assign(particle=key.astype(np.int64), vx_px_fr=0.01, vy_px_fr=0.0)


def machinery(base: Path, n_frames: int, chunk_frames: int, repeat: int) -> None:
    """frames/s of the pipeline itself (parts, manifest, hashes, stitching, assembly)."""
    from shearseg.pipeline import analyze
    from shearseg.testing import BlobMovie

    walls, seq = [], []
    for _ in range(repeat):
        out = base / "machinery"
        if out.exists():
            shutil.rmtree(out)
        t0 = time.perf_counter()
        res = analyze(BlobMovie(n_frames), out, d_small_px=30.0, d_large_px=60.0,
                      chunk_frames=chunk_frames, detect=GridDetect(), link=GridLink(),
                      overlap_frames=32, min_length=1, profile=False, progress=False)
        walls.append(time.perf_counter() - t0)
        seq.append((res.elapsed_s - res.detect.elapsed_s - res.link.elapsed_s) / n_frames)
    wall = statistics.median(walls)
    print(f"machinery only (in-process, {n_frames} frames x {res.n_features // n_frames} "
          f"features, chunks of {chunk_frames}): {n_frames / wall:.0f} frames/s -> "
          f"{1e6 / (n_frames / wall) / 3600:.2f} h of overhead per 10^6 frames on one core, of "
          f"which stitching + assembly (sequential) {1e6 * statistics.median(seq) / 3600:.2f} h")


# --------------------------------------------------------------------------------------------
# main
# --------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=2000,
                    help="frames of the movie; the runs use the first half and all of it")
    ap.add_argument("--chunk-frames", type=int, default=500,
                    help="frames per chunk (default: analyze's, 500)")
    ap.add_argument("--repeat", type=int, default=3,
                    help="rounds (every source at both lengths) per number of workers")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--dynamics", choices=("push", "rows"), default="push",
                    help="synthetic dynamics (push: dense packing, ~350 beads a frame)")
    ap.add_argument("--linker", choices=("fast", "trackpy"), default="fast",
                    help="linker of the pipeline runs (default fast, as shearseg analyze)")
    ap.add_argument("--sources", default="tiff",
                    help="comma-separated frame sources of the pipeline runs: tiff, png")
    ap.add_argument("--workers", default="1,2",
                    help="comma-separated sizes of the LocalClusters (default 1,2)")
    ap.add_argument("--stage-frames", type=int, default=120,
                    help="frames of the one-core stage timing (0: skip)")
    ap.add_argument("--machinery-frames", type=int, default=10000,
                    help="frames of the machinery-only run (0: skip)")
    ap.add_argument("--keep", metavar="DIR", help="write the movie and outputs here (kept, and "
                    "the movie reused by the next run with the same --frames)")
    args = ap.parse_args(argv)
    if args.frames < 4 * args.chunk_frames:
        print(f"note: {args.frames} frames in chunks of {args.chunk_frames}: a worker of 2 gets "
              "fewer than one chunk per half-length run; the marginal cost per frame is then "
              "dominated by chunk granularity", file=sys.stderr)

    from shearseg.imaging.io import open_frames

    print(_machine(), flush=True)
    base = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_scale_"))
    base.mkdir(parents=True, exist_ok=True)
    tiff = base / f"movie-{args.frames}-{args.dynamics}-{args.seed}.tif"
    t0 = time.perf_counter()
    if not movie_is_there(tiff, args.frames):
        make_tiff(tiff, args.frames, args.seed, args.dynamics)
    made_s = time.perf_counter() - t0
    paths = {"tiff": tiff}
    names = [s for s in args.sources.split(",") if s]
    if "png" in names:
        png = base / f"movie-{args.frames}-{args.dynamics}-{args.seed}"
        if not png.is_dir() or len(list(png.glob("*.png"))) != args.frames:
            make_png_folder(tiff, png)
        paths["png"] = png
    print(f"movie: {args.frames} frames of 1280 x 400 px ({args.dynamics}), one uncompressed "
          f"8-bit TIFF of {tiff.stat().st_size / 2**20:.0f} MiB{' + PNG files' * ('png' in names)}"
          f" ({time.perf_counter() - t0:.1f} s to generate, {made_s:.1f} s of it the TIFF, by 2 "
          "processes)", flush=True)

    probe = [machine_scaling()]
    print(f"machine: 2 processes / 1 process for a parallel pure-Python loop: x{probe[0]:.2f}",
          flush=True)
    srcs = {name: open_frames(paths[name]) for name in names}
    gauge = DiscGauge(srcs[names[0]])
    results: dict[str, dict[str, Any]] = {}
    for w in (int(x) for x in args.workers.split(",") if x):
        res = measure_sources(srcs, base, w, chunk_frames=args.chunk_frames,
                              linker=args.linker, repeat=args.repeat, gauge=gauge)
        for name, r in res.items():
            results[f"{name}, {w} worker{'s' * (w > 1)}"] = r
        probe.append(machine_scaling())
        print(f"machine probe: x{probe[-1]:.2f}", flush=True)

    print(f"\nlinker {args.linker}, chunks of {args.chunk_frames}, {args.frames // 2} and "
          f"{args.frames} frames, {args.repeat} rounds (sources and lengths interleaved); per "
          "frame: marginal cost (T(n) - T(n/2)) / (n/2) of the medians, wall ms per frame of the "
          "movie with all workers")
    print(f"{'source, workers':18s} {'f/s':>6s} {'ms/frame':>8s} {'detect':>7s} {'link':>6s} "
          f"{'rest':>6s} {'start s':>8s} {'cold +s':>8s} {'run s':>6s} {'peak MiB/worker':>16s}")
    for label, r in results.items():
        pf = r["per_frame"]
        print(f"{label:18s} {1 / pf['wall_s']:6.1f} {1e3 * pf['wall_s']:8.2f} "
              f"{1e3 * pf['detect_s']:7.2f} {1e3 * pf['link_s']:6.2f} {1e3 * pf['rest_s']:6.2f} "
              f"{r['start_s']:8.1f} {r['cold_extra_s']:8.1f} {r['intercept_s']:6.1f} "
              f"{r['peak_mb']:16.0f}")
    print("(f/s: 1 / ms per frame; rest: appearance learning, predictor sample, stitching, "
          "assembly, profile; start: cluster start-up; cold +: the first run's extra time; run: "
          "the per-run fixed cost, T(n/2) - n/2 x per frame; peak: resident memory of a worker "
          "process over all its runs)")
    mp_ratio = statistics.median(probe)
    print(f"machine meanwhile: x{mp_ratio:.2f} for a perfectly parallel job (median of "
          f"{len(probe)} probes: {', '.join(f'x{p:.2f}' for p in probe)}; x2.00 when idle)")
    for name in names:
        one, two = results.get(f"{name}, 1 worker"), results.get(f"{name}, 2 workers")
        if one and two:
            s = {k: one["per_frame"][k] / two["per_frame"][k] for k in KEYS}
            n2 = two["n2"]
            whole = one["med"][n2]["wall_s"] / two["med"][n2]["wall_s"]
            print(f"{name}: scaling 1 -> 2 workers (per frame): x{s['wall_s']:.2f} (detect "
                  f"x{s['detect_s']:.2f}, link x{s['link_s']:.2f}); end to end at {n2} frames "
                  f"x{whole:.2f}")
        if two:
            pf, fixed = two["per_frame"], fixed_s(two)
            total = fixed + N_PROJECT * pf["wall_s"]
            rounds = sorted((fixed + N_PROJECT * x) / 3600 for x in two["per_frame_rounds"])
            g = two["gauge_ms"]
            print(f"{name}: projected {N_PROJECT:.0e} frames, 2 workers, chunks of "
                  f"{args.chunk_frames}: fixed {fixed:.0f} s (cluster {two['start_s']:.1f} + cold "
                  f"{max(two['cold_extra_s'], 0.0):.1f} + run {two['intercept_s']:.1f}) + 10^6 x "
                  f"{1e3 * pf['wall_s']:.2f} ms (detect {N_PROJECT * pf['detect_s'] / 3600:.2f} h"
                  f" + link {N_PROJECT * pf['link_s'] / 3600:.2f} h + rest "
                  f"{N_PROJECT * pf['rest_s'] / 3600:.2f} h) = {total / 3600:.2f} h (goal < 2 h)")
            print(f"{name}:   the {len(rounds)} rounds on their own: "
                  f"{', '.join(f'{h:.2f}' for h in rounds)} h (spread {rounds[-1] - rounds[0]:.2f}"
                  f" h); meanwhile other processes used {two['others_cores']:.2f} of the "
                  f"{os.cpu_count()} cores (median over the runs, /proc/stat), the hypervisor "
                  f"stole {two['steal_cores']:.2f}, and the disc kernels (load gauge, in-process "
                  f"after every run) took {statistics.median(g):.2f} ms a frame "
                  f"({min(g):.2f}-{max(g):.2f})")
            print(f"{name}:   detect stage {2e3 * pf['detect_s']:.2f} ms per frame and worker; "
                  f"the pipeline's processes used {1e3 * two['cpu_per_frame_s']:.2f} CPU ms per "
                  f"frame (marginal; 10^6 frames on 2 cores kept busy: at least "
                  f"{N_PROJECT * two['cpu_per_frame_s'] / 2 / 3600:.2f} h)")
    if args.stage_frames:
        # after the pipeline runs: the frames it holds would count in the workers' peak memory
        sc = stage_costs({"tiff": tiff, **({"png": paths["png"]} if "png" in paths else {})},
                         args.stage_frames)
        learn_s = sc.pop("learn appearance s")
        means = sc.pop("means")
        print(f"\none core, in-process, CPU ms per frame ({args.stage_frames} frames of the second "
              f"half; {sc.pop('features/frame'):.0f} features per frame; detect: the learned "
              f"appearance, learned once in {learn_s:.1f} s CPU):")
        print(f"  {'':22s} {'median':>6s} {'mean':>6s}")
        for k, v in sc.items():
            print(f"  {k:22s} {v:6.2f} {means[k]:6.2f}")
        for name in ("tiff", "png"):
            if f"read {name}" in sc:
                tot = means[f"read {name}"] + means["detect"] + means[f"link {args.linker}"]
                print(f"  read {name} + detect + link {args.linker} (means): {tot:5.2f} ms -> 10^6 "
                      f"frames on 2 cores: {N_PROJECT * tot / 2e3 / 3600:.2f} h (goal 2 h = 14.4 "
                      "ms; the stages alone, not the link stage's windows and parts, the assembly "
                      "and the profile: the 2-worker runs above count everything)")
        for name in ("tiff", "png"):
            two = results.get(f"{name}, 2 workers")
            if two and f"read {name}" in means:
                per_worker = 2e3 * two["per_frame"]["detect_s"]
                alone = means[f"read {name}"] + means["detect"]
                drift = statistics.median(two["gauge_ms"]) / sc["detect, disc kernels"]
                print(f"  {name}: pipeline detect stage on 2 workers: {per_worker:.2f} ms per "
                      f"frame and worker, against {alone:.2f} ms for read + detect alone (means): "
                      f"{per_worker - alone:+.2f} ms (parts, sorting, Parquet, scheduling, and "
                      f"whatever else holds the cores); the disc kernels ran x{drift:.2f} as long "
                      "after the runs (the gauge's median) as here")
        sys.stdout.flush()
    if args.machinery_frames:
        machinery(base, args.machinery_frames, args.chunk_frames, args.repeat)
    print(f"\nafter: {_machine()}")
    if not args.keep:
        shutil.rmtree(base, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
