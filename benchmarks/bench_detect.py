"""Benchmark: shearseg's two-size detector against trackpy.locate, one core, same frames.

shearseg runs twice, as ``detect_frames`` runs it (``Detector.detect_arrays`` per frame, one
DataFrame per batch, not timed), both with the default binned search (``binning=2``: matched
filter on the frame averaged over 2 x 2 px, candidates scored and refined at full resolution):
with the appearance learned from the movie (the default of ``detect_frames``; learned once on 6
frames, timed separately) and with the analytic bright-disc kernels (the previous detector,
``appearance="disc"``).

Frames: a synthetic experiment (``shearseg.imaging.synth.SyntheticExperiment``) of 1280 x 400 px,
30 px and 60 px beads, dense sheared packing, default lighting (30 degrees) and noise (0.02),
200 frames by default (``--frames N``). Frames are rendered before timing; only detection is
timed, frame by frame, after a warm-up (numba compilation, FFT plans).

trackpy gets the best settings found here for two sizes: ``locate`` once per diameter (31 and
61 px, odd as trackpy requires), ``separation`` 0.6 d so that touching beads are not merged,
``minmass`` chosen per size by a grid search that maximises F1 on the first 3 frames (not
timed), and the same size screening as shearseg (a small detection whose centre lies inside a
large one is dropped). F1 counts a detection as correct when it lies within 10 px (d_S / 3) of
a true bead of the same size (one-to-one), over the whole frame and over the interior (true
centres farther than d_L / 2 from the left and right edges); the RMS centre error of the
correct ones is printed too.

Reading: the same frames are written as 8-bit PNG files (``write_frames``, the form a lab's movie
takes on disk) and read back through ``open_frames`` (for grey PNGs libdeflate's inflation and a
compiled unfilter, one division to float32), interleaved with libpng (imagecodecs), Pillow (the
reader before) and the generic path the reader used first (imageio's pillow plugin and a float64
conversion), so all see the same load; all must give the same pixels. The projection for a
10^6-frame movie adds the per-frame CPU times of reading and detection and ``--link-ms``
(linking, from ``benchmarks/bench_scale.py``) and divides by ``--workers``.

Threads: NUMBA_NUM_THREADS, OMP/MKL/OpenBLAS threads are set to 1 before numpy is imported, and
scipy.fft uses ``workers=1``. The machine is small and shared (2 cores, other jobs running):
read timings as orders of magnitude; the ratio compares the two methods in this process.

Run: ``python benchmarks/bench_detect.py [--frames 200] [--link-ms 0.5] [--workers 2]``.
"""

from __future__ import annotations

import os

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from shearseg.imaging.detect import (  # noqa: E402
    Detector,
    _arrays_to_frame,
    evaluate_detection,
    learn_appearance,
)
from shearseg.imaging.synth import SyntheticExperiment  # noqa: E402

#: A detection is correct within a third of the small diameter (10 px) of a true bead of its
#: size: wide enough that trackpy's brightness centroid, pulled towards the lamp by the
#: highlight, still counts as a detection; localisation is reported separately (rms_px).
MATCH_PX = 10.0


def trackpy_two_sizes(frame, number, minmass, d_s, d_l):
    """trackpy.locate per size, then the same screening as shearseg (small inside large)."""
    import trackpy as tp

    out = []
    for size, d in (("L", d_l), ("S", d_s)):
        diam = int(round(d)) | 1
        f = tp.locate(frame, diam, minmass=minmass[size], separation=0.6 * d, engine="numba")
        out.append(pd.DataFrame({"frame": number, "x_px": f["x"].to_numpy(),
                                 "y_px": f["y"].to_numpy(), "size": size}))
    large, small = out
    if len(large) and len(small):
        d2 = ((small["x_px"].to_numpy()[:, None] - large["x_px"].to_numpy()[None]) ** 2
              + (small["y_px"].to_numpy()[:, None] - large["y_px"].to_numpy()[None]) ** 2)
        small = small[d2.min(axis=1) >= (d_l / 2) ** 2]
    return pd.concat([large, small], ignore_index=True)


def score(features, truth, exp):
    full = evaluate_detection(features, truth, MATCH_PX, period_px=exp.period_px)
    interior = evaluate_detection(features, truth, MATCH_PX, period_px=exp.period_px,
                                  margin_px=exp.d_large_px / 2, width_px=exp.shape[1])
    return full, interior


def tune_trackpy(frames, truth, exp):
    """minmass per size maximising F1 on the calibration frames (grid over mass quantiles).

    trackpy applies ``minmass`` after refinement, so the features found with ``minmass=0`` are
    located once and thresholded for each trial value.
    """
    import trackpy as tp

    raw = {}
    for size, d in (("L", exp.d_large_px), ("S", exp.d_small_px)):
        diam = int(round(d)) | 1
        raw[size] = [tp.locate(f, diam, minmass=0, separation=0.6 * d, engine="numba")
                     for f in frames]

    def features(minmass):
        out = []
        for i in range(len(frames)):
            large = raw["L"][i][raw["L"][i]["mass"] >= minmass["L"]]
            small = raw["S"][i][raw["S"][i]["mass"] >= minmass["S"]]
            lx, ly = large["x"].to_numpy(), large["y"].to_numpy()
            sx, sy = small["x"].to_numpy(), small["y"].to_numpy()
            if len(lx) and len(sx):
                d2 = (sx[:, None] - lx[None]) ** 2 + (sy[:, None] - ly[None]) ** 2
                keep = d2.min(axis=1) >= (exp.d_large_px / 2) ** 2
                sx, sy = sx[keep], sy[keep]
            out.append(pd.DataFrame({"frame": i, "x_px": np.r_[lx, sx], "y_px": np.r_[ly, sy],
                                     "size": ["L"] * len(lx) + ["S"] * len(sx)}))
        return pd.concat(out, ignore_index=True)

    grids = {size: np.unique(np.quantile(np.concatenate([r["mass"].to_numpy() for r in raw[size]]),
                                         np.linspace(0.0, 0.95, 20)))
             for size in ("L", "S")}
    best, best_f1 = {"L": 0.0, "S": 0.0}, -1.0
    for ml in grids["L"]:  # joint grid: false large beads also remove small ones
        for ms in grids["S"]:
            f1 = evaluate_detection(features({"L": ml, "S": ms}), truth, MATCH_PX,
                                    period_px=exp.period_px).f1
            if f1 > best_f1:
                best, best_f1 = {"L": float(ml), "S": float(ms)}, f1
    return best


def time_interleaved(fns, frames):
    """Time each method on each frame, alternating methods frame by frame (same load).

    Records wall time and the CPU time of this thread (``time.thread_time``): on a shared
    machine the wall time includes waiting for a core, the CPU time much less so.
    """
    wall = {k: [] for k in fns}
    cpu = {k: [] for k in fns}
    results = {k: [] for k in fns}
    for i, f in enumerate(frames):
        for k, fn in fns.items():
            c0, t0 = time.thread_time(), time.perf_counter()
            results[k].append(fn(f, i))
            wall[k].append(time.perf_counter() - t0)
            cpu[k].append(time.thread_time() - c0)
    return wall, cpu, results


def read_generic(path):
    """The reader's first path for a PNG frame: imageio's pillow plugin, then a float64
    conversion (divide by the dtype's maximum, clip, cast to float32)."""
    import imageio.v3 as iio

    arr = iio.imread(path, plugin="pillow")
    out = arr.astype(np.float64) / float(np.iinfo(arr.dtype).max)
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def read_pillow(path):
    """The reader's previous path for a grey PNG frame: Pillow, one float32 division."""
    from PIL import Image

    from shearseg.imaging.io import to_gray_float

    with Image.open(path) as im:
        im.load()
        return to_gray_float(np.asarray(im))


def read_libpng(path):
    """A grey PNG frame through libpng (imagecodecs' ``png_decode``), one float32 division."""
    import imagecodecs

    from shearseg.imaging.io import to_gray_float

    return to_gray_float(imagecodecs.png_decode(path.read_bytes()))


def time_reading(exp, n_frames):
    """CPU ms per frame of reading an 8-bit PNG frame: ``open_frames`` (libdeflate and the
    compiled unfilter of ``shearseg.imaging.io._png``) against libpng, Pillow and the generic
    imageio + float64 path, interleaved frame by frame; all must give the same pixels."""
    import tempfile
    from pathlib import Path

    from shearseg.imaging.io import open_frames, write_frames

    with tempfile.TemporaryDirectory() as tmp:
        write_frames(exp[:n_frames], Path(tmp), progress=False)
        src = open_frames(tmp)
        files = src.files
        readers = {"open_frames": lambda i: src[i], "libpng": lambda i: read_libpng(files[i]),
                   "pillow": lambda i: read_pillow(files[i]),
                   "generic": lambda i: read_generic(files[i])}
        for read in readers.values():
            read(0)  # warm-up
        cpu = {k: [] for k in readers}
        for _ in range(3):
            for i in range(len(src)):
                out = {}
                for name, read in readers.items():
                    c0 = time.thread_time()
                    out[name] = read(i)
                    cpu[name].append(time.thread_time() - c0)
                assert all(np.array_equal(out["open_frames"], v) for v in out.values())
        size = sum(f.stat().st_size for f in files) / len(files)
    return {k: 1e3 * statistics.median(v) for k, v in cpu.items()}, size


def size_table(rows):
    """Per-size precision and recall (interior) of every method, one line each."""
    lines = [f"{'method':36s} {'size':>4s} {'n_true':>7s} {'n_det':>7s} {'precision':>9s} "
             f"{'recall':>7s} {'rms_px':>7s}"]
    for name, (_, _, _, inner) in rows.items():
        for s in ("S", "L"):
            lines.append(f"{name:36s} {s:>4s} {inner.n_true[s]:7d} {inner.n_detected[s]:7d} "
                         f"{inner.precision[s]:9.4f} {inner.recall[s]:7.4f} "
                         f"{inner.rms_px[s]:7.2f}")
    return "\n".join(lines)


def _commit() -> str:
    """The git commit of the checkout the benchmark runs from (and whether it has edits)."""
    import subprocess

    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here, text=True,
                             capture_output=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "../src"], cwd=here,
                               text=True, capture_output=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "not a git checkout"
    return f"commit {sha}" + (", with uncommitted edits under src/" if dirty else "")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--link-ms", type=float, default=0.5,
                    help="CPU ms per frame of linking, for the projection (the fast linker; "
                         "bench_scale.py)")
    ap.add_argument("--workers", type=int, default=2, help="workers for the projection")
    ap.add_argument("--read-frames", type=int, default=60, help="PNG frames for the read timing")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    import trackpy as tp

    tp.quiet()
    import shearseg

    print(f"shearseg from {Path(shearseg.__file__).parent} ({_commit()})")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores (shared, noisy), "
          f"python {platform.python_version()}, trackpy {tp.__version__}; one thread; "
          f"load average {os.getloadavg()[0]:.1f}")
    exp = SyntheticExperiment(n_frames=args.frames, seed=args.seed, dynamics="push")
    t0 = time.perf_counter()
    frames = [exp[i] for i in range(args.frames)]
    truth = exp.truth(range(args.frames))
    print(f"rendered {args.frames} frames of {exp.shape[1]} x {exp.shape[0]} px "
          f"(d = {exp.d_small_px:g} / {exp.d_large_px:g} px, "
          f"{len(truth) / args.frames:.0f} beads per frame) in {time.perf_counter() - t0:.0f} s")

    learn_appearance(frames[:2], exp.d_small_px, exp.d_large_px)  # warm-up (numba)
    c0 = time.thread_time()
    app = learn_appearance(frames, exp.d_small_px, exp.d_large_px, n_frames=6)
    print(f"appearance learned on 6 frames in {time.thread_time() - c0:.2f} s CPU "
          f"(once per movie)")
    dets = {"learned": Detector(exp.d_small_px, exp.d_large_px, exp.shape, appearance=app),
            "disc": Detector(exp.d_small_px, exp.d_large_px, exp.shape)}
    for det in dets.values():
        det.detect(frames[0])  # warm-up: numba compilation (cached), FFT plans
    t0 = time.perf_counter()
    minmass = tune_trackpy(frames[:3], truth[truth["frame"] < 3], exp)
    print(f"trackpy minmass per size (tuned on 3 frames in {time.perf_counter() - t0:.0f} s): "
          + ", ".join(f"{k} {v:.1f}" for k, v in minmass.items()))
    trackpy_two_sizes(frames[0], 0, minmass, exp.d_small_px, exp.d_large_px)  # warm-up
    # shearseg as detect_frames runs it: column arrays per frame, one DataFrame per batch
    wall, cpu, results = time_interleaved({
        "shearseg": lambda f, i: dets["learned"].detect_arrays(f, i),
        "shearseg, disc kernels (previous)": lambda f, i: dets["disc"].detect_arrays(f, i),
        "trackpy": lambda f, i: trackpy_two_sizes(f, i, minmass, exp.d_small_px,
                                                  exp.d_large_px),
    }, frames)
    feats = {k: (_arrays_to_frame(v) if k.startswith("shearseg")
                 else pd.concat(v, ignore_index=True)) for k, v in results.items()}

    rows = {}
    for name in feats:
        full, inner = score(feats[name], truth, exp)
        w, c = statistics.median(wall[name]), statistics.median(cpu[name])
        rows[name] = (1.0 / w, 1.0 / c, full, inner)
        print(f"\n== {name}: median {1e3 * w:.1f} ms/frame wall ({1.0 / w:.1f} frames/s), "
              f"{1e3 * c:.1f} ms/frame CPU ({1.0 / c:.1f} frames/s); "
              f"total wall {sum(wall[name]):.1f} s for {len(frames)} frames")
        loose = evaluate_detection(feats[name], truth, exp.d_small_px / 2,
                                   period_px=exp.period_px)
        print(f"F1 whole frame {full.f1:.4f}, interior {inner.f1:.4f} "
              f"(whole frame with a looser match radius d_S / 2: {loose.f1:.4f})")
        print(inner.report())
    ss, tp_ = rows["shearseg"], rows["trackpy"]
    print(f"\nspeed ratio shearseg / trackpy (goal >= 10x): {ss[1] / tp_[1]:.1f}x in CPU time, "
          f"{ss[0] / tp_[0]:.1f}x in wall time; F1 {ss[2].f1:.4f} vs {tp_[2].f1:.4f} "
          f"(whole frame), {ss[3].f1:.4f} vs {tp_[3].f1:.4f} (interior)")
    old = rows["shearseg, disc kernels (previous)"]
    print(f"learned appearance (default) / disc kernels (previous detector): "
          f"x{ss[1] / old[1]:.2f} in CPU time; F1 {ss[2].f1:.4f} vs {old[2].f1:.4f} (whole "
          f"frame), {ss[3].f1:.4f} vs {old[3].f1:.4f} (interior)")
    print("\nper size, interior (true centres farther than d_L / 2 from the left and right "
          f"edges), match within {MATCH_PX:g} px:")
    print(size_table(rows))
    read_ms, png_bytes = time_reading(exp, min(args.read_frames, args.frames))
    ref = read_ms["open_frames"]
    print(f"\nreading an 8-bit PNG frame ({png_bytes / 1e3:.0f} kB), median CPU ms/frame "
          f"(the same pixels from all): open_frames (libdeflate + compiled unfilter) {ref:.2f}, "
          + ", ".join(f"{k} {v:.2f} (x{v / ref:.2f})" for k, v in read_ms.items()
                      if k != "open_frames"))
    det_ms = 1e3 / ss[1]
    per_frame = read_ms["open_frames"] + det_ms + args.link_ms
    hours = 1e6 * per_frame / 1e3 / args.workers / 3600
    print(f"projection, 10^6 frames on {args.workers} workers: read {read_ms['open_frames']:.1f} + "
          f"detect {det_ms:.1f} + link {args.link_ms:.1f} ms = {per_frame:.1f} ms per frame and "
          f"core -> {hours:.1f} h (goal < 2 h: {1e3 * 2 * 3600 * args.workers / 1e6:.1f} ms)")
    print(f"load average during the run: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
