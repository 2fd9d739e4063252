"""Throughput and scaling of the chunked pipeline (``shearseg.pipeline.analyze``).

Writes a synthetic movie of 1280 x 400 px frames (the paper's window at 10 px/mm, 3 and 6 mm
beads, i.e. 30 and 60 px) as a folder of 8-bit PNG files, the form a lab's movie takes on disk,
and the same frames (same uint8 values) as one uncompressed multi-page TIFF (what high-speed
cameras record: raw frames, no decoding), then

1. runs detect + track through ``shearseg.pipeline.analyze`` on each source

   - in-process (``workers=1``, no cluster),
   - on a Dask LocalCluster of 1 and of 2 worker processes (one thread each), reached through
     ``scheduler=ADDRESS`` exactly as an existing cluster would be,

   each ``--repeat`` times into a fresh output folder, with the linker of ``--linker`` (default
   ``fast``), and prints medians of frames/s per stage and end to end, the scaling ratio
   (2 workers / 1 worker), peak resident memory per worker process and the projected time for
   10^6 frames on this machine, and
2. times the stages on one core in-process (read, detect, link with ``trackpy`` and with the
   ``fast`` linker, CPU ms per frame, medians).

Timings are medians of repeated runs in one process; the machine may be shared (the load
average is printed before and after) -- read ratios, not absolute numbers, when it is busy.

Usage::

    python benchmarks/bench_scale.py                 # 240 frames, chunks of 60, 3 repeats
    python benchmarks/bench_scale.py --frames 480 --repeat 5
    python benchmarks/bench_scale.py --linker trackpy --sources png
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path


def _machine() -> str:
    load = os.getloadavg()
    cpu = platform.processor() or platform.machine()
    return (f"{platform.node()}: {os.cpu_count()} CPUs, {cpu}"
            f", Python {platform.python_version()}, load average {load[0]:.2f} {load[1]:.2f} "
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


def make_movie(folder: Path, n_frames: int, seed: int, dynamics: str = "push") -> Path:
    """A synthetic movie of ``n_frames`` 1280 x 400 px frames as PNG files in ``folder``
    (``dynamics="push"``: the dense random packing, about 350 beads a frame)."""
    from shearseg.imaging.io import write_frames
    from shearseg.imaging.synth import SyntheticExperiment

    exp = SyntheticExperiment(n_frames=n_frames, shape=(400, 1280), px_per_mm=10.0, fps=450.0,
                              d_small_mm=3.0, d_large_mm=6.0, seed=seed, dynamics=dynamics)
    write_frames(exp, folder, progress=False)
    return folder


def make_tiff(folder: Path, path: Path) -> Path:
    """The PNG frames of ``folder`` (same uint8 values) as one uncompressed multi-page TIFF."""
    import numpy as np
    import tifffile
    from PIL import Image

    files = sorted(folder.glob("*.png"))
    with tifffile.TiffWriter(path) as tw:
        for f in files:
            with Image.open(f) as im:
                tw.write(np.asarray(im), contiguous=True, photometric="minisblack")
    return path


def stage_costs(sources: dict[str, Path], n: int) -> dict[str, float]:
    """CPU ms per frame of each stage on one core, in-process (medians over frames; linking:
    the whole movie, the shear predictor estimated beforehand, velocities included)."""
    import numpy as np

    from shearseg.imaging.detect import Detector
    from shearseg.imaging.io import open_frames
    from shearseg.imaging.track import estimate_shear_profile, link_tracks

    out: dict[str, float] = {}
    frames = None
    for name, path in sources.items():
        src = open_frames(path)
        m = min(n, len(src))
        src[0]
        ts = []
        got = []
        for i in range(m):
            t0 = time.process_time()
            fr = src[i]
            ts.append(time.process_time() - t0)
            got.append(fr)
        out[f"read {name}"] = 1e3 * statistics.median(ts)
        if frames is None:
            frames = got
        else:  # the sources hold the same frames
            assert all(np.array_equal(a, b) for a, b in zip(frames, got, strict=True))
    det = Detector(d_small_px=30.0, d_large_px=60.0, shape=frames[0].shape)
    det.detect(frames[0], frame_number=0)
    ts, feats = [], []
    for i, fr in enumerate(frames):
        t0 = time.process_time()
        feats.append(det.detect(fr, frame_number=i))
        ts.append(time.process_time() - t0)
    out["detect"] = 1e3 * statistics.median(ts)
    import pandas as pd

    features = pd.concat(feats, ignore_index=True)
    features.attrs["shearseg"] = {"d_small_px": 30.0, "d_large_px": 60.0}
    pred = estimate_shear_profile(features, bin_px=30.0, max_disp_px=30.0)
    for linker in ("trackpy", "fast"):
        link_tracks(features[features["frame"] < 20], predictor=pred, linker=linker)
        ts = []
        for _ in range(3):
            t0 = time.process_time()
            link_tracks(features, predictor=pred, linker=linker, min_length=1)
            ts.append(time.process_time() - t0)
        out[f"link {linker}"] = 1e3 * statistics.median(ts) / len(frames)
    out["features/frame"] = len(features) / len(frames)
    return out


def run_once(movie: Path, out: Path, *, workers: int, scheduler: str | None,
             chunk_frames: int, linker: str = "fast") -> dict[str, float]:
    from shearseg.pipeline import analyze

    if out.exists():
        shutil.rmtree(out)
    t0 = time.perf_counter()
    res = analyze(movie, out, d_small_px=30.0, d_large_px=60.0, fps=450.0, px_per_mm=10.0,
                  chunk_frames=chunk_frames, workers=workers, scheduler=scheduler,
                  profile=False, progress=False, link_kwargs={"linker": linker})
    wall = time.perf_counter() - t0
    mem = [*res.detect.peak_rss_mb.values(), *res.link.peak_rss_mb.values()]
    n = res.detect.n_frames
    return {"detect_fps": res.detect.frames_per_s, "link_fps": res.link.frames_per_s,
            "linked_fps": linked_frames(n, chunk_frames, OVERLAP) / res.link.elapsed_s,
            "total_fps": n / wall, "wall_s": wall,
            "peak_mb": max(mem), "features_per_frame": res.n_features / n}


#: Overlap of the linking windows with the defaults of link_tracks (frames).
OVERLAP = 32


def linked_frames(n: int, chunk_frames: int, overlap: int) -> int:
    """Frames the link stage processes: every chunk plus its overlap into both neighbours."""
    return sum(min(n, a + chunk_frames + overlap) - max(0, a - overlap)
               for a in range(0, n, chunk_frames))


class GridDetect:
    """Machinery only: ``per_frame`` fixed features per frame, no pixel is read."""

    def __init__(self, per_frame: int = 350) -> None:
        self.per_frame = per_frame

    def describe(self) -> str:
        return f"GridDetect({self.per_frame})"

    def __call__(self, frames):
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

    def __call__(self, features):
        import numpy as np

        key = np.round(features["y_px"].to_numpy() / 40.0) * 35 + np.round(
            (features["x_px"].to_numpy() - 0.01 * features["frame"].to_numpy()) / 36.0)
        return features.assign(particle=key.astype(np.int64), vx_px_fr=0.01, vy_px_fr=0.0)


def machinery(base: Path, n_frames: int, chunk_frames: int, repeat: int) -> float:
    """frames/s of the pipeline itself (parts, manifest, hashes, stitching, assembly).

    Returns the sequential part (stitching and assembly, after both parallel stages), s/frame.
    """
    from shearseg._pipeline_fakes import BlobMovie
    from shearseg.pipeline import analyze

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
          f"features, chunks of {chunk_frames}, overlap 32): {n_frames / wall:.0f} frames/s "
          f"-> {1e6 / (n_frames / wall) / 3600:.2f} h of overhead per 10^6 frames on one core, "
          f"of which stitching + assembly (sequential) {1e6 * statistics.median(seq) / 3600:.2f} h")
    return statistics.median(seq)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=240, help="frames of the movie")
    ap.add_argument("--chunk-frames", type=int, default=60, help="frames per chunk")
    ap.add_argument("--repeat", type=int, default=3, help="runs per configuration")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--dynamics", choices=("push", "rows"), default="push",
                    help="synthetic dynamics (push: dense packing, ~350 beads a frame)")
    ap.add_argument("--linker", choices=("fast", "trackpy"), default="fast",
                    help="linker of the pipeline runs (fast)")
    ap.add_argument("--sources", default="png,tiff",
                    help="comma-separated frame sources of the pipeline runs (png,tiff)")
    ap.add_argument("--configs", default="inproc,1,2",
                    help="comma-separated: inproc (in-process), 1 and/or 2 (LocalCluster workers)")
    ap.add_argument("--stage-frames", type=int, default=120,
                    help="frames of the one-core stage timing (0: skip)")
    ap.add_argument("--keep", metavar="DIR", help="write the movie and outputs here (kept)")
    ap.add_argument("--machinery-frames", type=int, default=20000,
                    help="frames of the machinery-only run (no images, trivial detect/link)")
    args = ap.parse_args(argv)

    from distributed import Client

    from shearseg.pipeline import local_cluster

    print(_machine(), flush=True)
    base = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_scale_"))
    movie = base / "movie"
    tiff = base / "movie.tif"
    t0 = time.perf_counter()
    if not movie.is_dir() or len(list(movie.glob("*.png"))) != args.frames:
        make_movie(movie, args.frames, args.seed, args.dynamics)
        if tiff.exists():
            tiff.unlink()
    if not tiff.exists():
        make_tiff(movie, tiff)
    sources = {"png": movie, "tiff": tiff}
    print(f"movie: {args.frames} frames of 1280 x 400 px ({args.dynamics}) as 8-bit PNG files "
          f"in {movie} and as one uncompressed TIFF ({tiff.stat().st_size / 2**20:.0f} MiB) "
          f"({time.perf_counter() - t0:.1f} s to generate)", flush=True)

    results: dict[str, list[dict[str, float]]] = {}
    probe = [machine_scaling()]
    print(f"machine: 2 processes / 1 process for a parallel pure-Python loop: x{probe[0]:.2f}",
          flush=True)
    wanted = args.configs.split(",")
    configs = [("in-process, 1 worker", 1, 0)] if "inproc" in wanted else []
    configs += [(f"LocalCluster, {w} worker{'s' if w > 1 else ''}", w, w)
                for w in (1, 2) if str(w) in wanted]
    names = [s for s in args.sources.split(",") if s]
    for label0, workers, cluster_workers in configs:
        for name in names:
            # a fresh cluster per source: the peak memory of a worker is that of this source
            cluster = client = None
            if cluster_workers:
                cluster = local_cluster(cluster_workers)
                client = Client(cluster)
            try:
                scheduler = cluster.scheduler_address if cluster else None
                label = f"{name}, {label0}"
                runs = []
                # one warm-up run (imports, numba caches, kernel spectra) is not counted
                run_once(sources[name], base / "out", workers=workers, scheduler=scheduler,
                         chunk_frames=args.chunk_frames, linker=args.linker)
                for i in range(args.repeat):
                    runs.append(run_once(sources[name], base / "out", workers=workers,
                                         scheduler=scheduler, chunk_frames=args.chunk_frames,
                                         linker=args.linker))
                    r = runs[-1]
                    print(f"  {label}, run {i + 1}: detect {r['detect_fps']:.1f} f/s, link "
                          f"{r['link_fps']:.1f} f/s, total {r['total_fps']:.1f} f/s, peak "
                          f"{r['peak_mb']:.0f} MiB, load {os.getloadavg()[0]:.1f}", flush=True)
                results[label] = runs
            finally:
                if client is not None:
                    client.close()
                if cluster is not None:
                    cluster.close()
        probe.append(machine_scaling())
        print(f"machine probe: x{probe[-1]:.2f}", flush=True)

    def med(label: str, key: str) -> float:
        return statistics.median(r[key] for r in results[label])

    def stages(label: str) -> float:  # frames/s of detect + link, without the fixed costs
        return 1.0 / (1.0 / med(label, "detect_fps") + 1.0 / med(label, "link_fps"))

    print(f"\nlinker {args.linker}, chunks of {args.chunk_frames}, medians of {args.repeat}")
    print(f"{'source, configuration':32s} {'detect f/s':>10s} {'link f/s':>9s} "
          f"{'linked f/s':>10s} {'det+link f/s':>12s} {'total f/s':>10s} {'wall s':>7s} "
          f"{'peak MiB/worker':>16s}")
    for label in results:
        print(f"{label:32s} {med(label, 'detect_fps'):10.1f} {med(label, 'link_fps'):9.1f} "
              f"{med(label, 'linked_fps'):10.1f} {stages(label):12.1f} "
              f"{med(label, 'total_fps'):10.1f} {med(label, 'wall_s'):7.1f} "
              + (f"{med(label, 'peak_mb'):16.0f}" if "LocalCluster" in label else
                 f"{'(bench process)':>16s}"))
    print("(link f/s: frames of the movie; linked f/s: frames linked including the overlaps; "
          "det+link: the two stages without the fixed costs of a run; peak: resident memory "
          "of a worker process over its 1 + repeat runs)")
    mp_ratio = statistics.median(probe)
    print(f"machine meanwhile: x{mp_ratio:.2f} for a perfectly parallel job (median of "
          f"{len(probe)} probes; x2.00 when idle)")
    seq_s_per_frame = machinery(base, args.machinery_frames, 500, args.repeat) \
        if args.machinery_frames else 0.0
    n6 = 1e6
    for name in names:
        one, two = f"{name}, LocalCluster, 1 worker", f"{name}, LocalCluster, 2 workers"
        if one in results and two in results:
            print(f"{name}: scaling 1 -> 2 workers: end to end x"
                  f"{med(two, 'total_fps') / med(one, 'total_fps'):.2f}, detection x"
                  f"{med(two, 'detect_fps') / med(one, 'detect_fps'):.2f}, linking x"
                  f"{med(two, 'link_fps') / med(one, 'link_fps'):.2f}, detect + link x"
                  f"{stages(two) / stages(one):.2f}")
        if two in results:
            # a real run: chunks of 500 frames (link overhead 1 + 2 x 32 / 500), from the
            # per-frame costs measured on 2 workers; the stitching/assembly part is sequential
            t_det = n6 / med(two, "detect_fps")
            t_link = linked_frames(int(n6), 500, OVERLAP) / med(two, "linked_fps")
            t_seq = n6 * seq_s_per_frame
            print(f"{name}: projected 10^6 frames, 2 workers, chunks of 500: detect "
                  f"{t_det / 3600:.2f} h + link {t_link / 3600:.2f} h + stitch/assemble "
                  f"{t_seq / 3600:.2f} h = {(t_det + t_link + t_seq) / 3600:.2f} h (goal < 2 h)")
    if args.stage_frames:
        # after the pipeline runs: the frames it holds would count in the workers' peak memory
        sc = stage_costs(sources, args.stage_frames)
        print(f"\none core, in-process, CPU ms per frame (medians; {sc.pop('features/frame'):.0f} "
              f"features per frame):")
        for k, v in sc.items():
            print(f"  {k:14s} {v:6.2f}")
        for name in sources:
            for linker in ("trackpy", "fast"):
                tot = sc[f"read {name}"] + sc["detect"] + sc[f"link {linker}"]
                print(f"  read {name} + detect + link {linker}: {tot:5.1f} ms -> 10^6 frames on "
                      f"2 cores: {1e6 * tot / 2e3 / 3600:.2f} h (goal 2 h = 14.4 ms)")
        sys.stdout.flush()
    print(f"\nafter: {_machine()}")
    if not args.keep:
        shutil.rmtree(base, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
