"""End-to-end validation: synthetic frames -> detection -> tracks -> velocity profile.

For synthetic experiments with a known ``u(z)`` (several ``lam, u0, c``, the paper's
0.205 / 0.866 / 0.134 included) the whole chain is run and the fitted ``lam, u0, c`` are
compared with the imposed profile, converted to the model's dimensionless central region
(``z in [0, 1]`` between the boundary layers, ``u(0) = 1``) by :class:`shearseg.units.Scales`.

To tell where an error comes from, the same analysis is repeated stage by stage:

- ``imposed``: the imposed ``u(z)`` against the mean and the most likely (mode) displacement per
  frame of the synthetic beads (truth table, no image);
- ``truth tracks``: the profile measured from tracks built from the truth table (true
  identities, the same windowed-fit velocities as ``link_tracks``);
- ``detected``: the profile measured from detected and linked tracks, and the velocity of each
  detected row against the truth-derived velocity of the bead it is;
- ``fixed layers``: the exponential fitted to the binned profile with the true boundary layers
  (6 and 34 mm), by mode (the paper's estimator) and by mean: separates the boundary-layer
  location from the velocity estimate.

The synthetic experiment uses the ``"rows"`` dynamics by default (velocity distributions
symmetric about the imposed ``u(z)``: mean = median = mode); ``--dynamics push`` gives the dense
random packing, whose skewed distributions put the most likely velocity below ``u(z)``. The
imposed bottom layer runs from 22 mm/s at the plate (``--u-bottom``; 4 x the central scale) to
the central profile, so the shear rate jumps at the layer edges. Results: ``docs/profile.md``.

Run: ``python benchmarks/validate_chain.py [--frames N] [--seed K] [--dynamics rows|push]
[--no-detect] [--stages]``. Timings are wall-clock on
whatever machine runs it (the development machine is a shared 2-core box): orders of magnitude.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from scipy.spatial import cKDTree

from shearseg.datasets import truth_tracks
from shearseg.errors import FitError
from shearseg.imaging.detect import detect_frames
from shearseg.imaging.synth import BoundaryLayerProfile, SyntheticExperiment
from shearseg.imaging.track import link_tracks
from shearseg.profile import fit_exponential, measure_profile
from shearseg.units import Scales

#: (lam, u0, c) of the imposed central profile; the paper's first.
PARAMS: tuple[tuple[float, float, float], ...] = (
    (0.205, 0.866, 0.134),
    (0.15, 0.9, 0.1),
    (0.3, 0.7, 0.3),
)
BED_MM = 40.0
LAYER_MM = 6.0


def imposed_profile(lam: float, u0: float, c: float, *, u_bottom_mm_s: float = 22.0,
                    u_scale_mm_s: float = 5.5) -> BoundaryLayerProfile:
    """The synthetic experiment's ``u(z)``: ``U (u0 exp(-zeta/lam) + c)`` between 6 mm layers."""
    return BoundaryLayerProfile(bed_height_mm=BED_MM, layer_mm=LAYER_MM,
                                u_scale_mm_s=u_scale_mm_s, u0=u0, lam=lam, c=c,
                                u_bottom_mm_s=u_bottom_mm_s)


def truth_params(prof: BoundaryLayerProfile) -> dict[str, float]:
    """``lam, u0, c`` of ``prof`` in the model's coordinates, as ``measure_profile`` defines them.

    The central region is ``[layer_mm, bed_height_mm - layer_mm]`` and velocities are scaled by
    the velocity at its bottom, so ``u0 + c = 1``.
    """
    height_mm = prof.bed_height_mm - 2 * prof.layer_mm
    sc = Scales(z_bottom_mm=prof.layer_mm, height_mm=height_mm,
                u_scale_mm_s=float(prof(prof.layer_mm)))
    lam_mm = prof.lam * height_mm  # the profile's own zeta is the model's z
    return {
        "lam": float(sc.z_to_model(prof.layer_mm + lam_mm)),
        "u0": float(sc.u_to_model(prof.u_scale_mm_s * prof.u0)),
        "c": float(sc.u_to_model(prof.u_scale_mm_s * prof.c)),
    }



@dataclass
class ChainResult:
    truth: dict[str, float]
    n_frames: int
    fits: dict[str, dict[str, float]] = field(default_factory=dict)
    stages: dict[str, Any] = field(default_factory=dict)
    wall_s: dict[str, float] = field(default_factory=dict)


def _fit_dict(fit: Any) -> dict[str, float]:
    return {k: float(getattr(fit, k)) for k in ("lam", "u0", "c", "lam_err", "u0_err", "c_err")}


def _fixed_layer_fits(res: Any) -> dict[str, dict[str, float]]:
    b = res.bins
    half_bin = 0.5 * float((b["z_hi_mm"] - b["z_lo_mm"]).median())
    sel = (b["valid"] & (b["z_mean_mm"] > LAYER_MM + half_bin)
           & (b["z_mean_mm"] < BED_MM - LAYER_MM - half_bin))
    out = {}
    for name, col in (("fixed layers, mode", "u_mm_s"), ("fixed layers, mean", "mean_mm_s")):
        try:
            f = fit_exponential(b.loc[sel, "z_mean_mm"], b.loc[sel, col], b.loc[sel, "u_err_mm_s"],
                                z_bottom_mm=LAYER_MM, z_top_mm=BED_MM - LAYER_MM)
            out[name] = _fit_dict(f)
        except FitError as err:  # pragma: no cover - reported, not hidden
            out[name] = {"error": str(err)}  # type: ignore[dict-item]
    return out


def imposed_vs_realised(exp: SyntheticExperiment, tracks: pd.DataFrame,
                        bin_mm: float = 2.0) -> pd.DataFrame:
    """Per height bin: imposed u, mean and median of the truth-track velocities (mm/s)."""
    t = tracks.dropna(subset=["vx_px_fr"])
    z = (exp.bottom_row_px - t["y_px"].to_numpy()) / exp.px_per_mm
    u = t["vx_px_fr"].to_numpy() * exp.fps / exp.px_per_mm
    imposed = np.asarray(exp.velocity(z), dtype=float)  # type: ignore[misc]
    edges = np.arange(0.0, BED_MM + bin_mm, bin_mm)
    iz = np.digitize(z, edges) - 1
    df = pd.DataFrame({"iz": iz, "u": u, "imposed": imposed})
    g = df.groupby("iz")
    out = pd.DataFrame({"z_mm": 0.5 * (edges[:-1] + edges[1:])[g.size().index],
                        "imposed_mm_s": g["imposed"].mean().to_numpy(),
                        "mean_mm_s": g["u"].mean().to_numpy(),
                        "median_mm_s": g["u"].median().to_numpy(), "n": g.size().to_numpy()})
    return out


def match_velocities(detected: pd.DataFrame, truth: pd.DataFrame, period_px: float,
                     max_dist_px: float = 5.0) -> dict[str, float]:
    """Velocity of each detected row against the truth-derived velocity of the nearest bead."""
    d = detected.dropna(subset=["vx_px_fr"])
    t = truth.dropna(subset=["vx_px_fr"])
    diffs, matched, total = [], 0, 0
    for f, df in d.groupby("frame"):
        tf = t[t["frame"] == f]
        if tf.empty:
            continue
        tx = np.mod(tf["x_px"].to_numpy(), period_px)
        tree = cKDTree(np.c_[tx, tf["y_px"].to_numpy()], boxsize=[period_px, 1e9])
        dist, j = tree.query(np.c_[np.mod(df["x_px"].to_numpy(), period_px),
                                   df["y_px"].to_numpy()])
        ok = dist <= max_dist_px
        total += len(df)
        matched += int(ok.sum())
        diffs.append(df["vx_px_fr"].to_numpy()[ok] - tf["vx_px_fr"].to_numpy()[j[ok]])
    dv = np.concatenate(diffs) if diffs else np.empty(0)
    return {"rows": total, "matched": matched,
            "bias_px_fr": float(np.mean(dv)) if dv.size else math.nan,
            "median_px_fr": float(np.median(dv)) if dv.size else math.nan,
            "rms_px_fr": float(np.sqrt(np.mean(dv**2))) if dv.size else math.nan}


def run_chain(lam: float, u0: float, c: float, *, n_frames: int = 600, seed: int = 1,
              u_bottom_mm_s: float = 22.0, bins: int = 30, detect: bool = True,
              area_fraction: float | None = None, dynamics: str = "rows") -> ChainResult:
    """Synthetic frames with the imposed profile -> detect -> link -> measure_profile."""
    prof = imposed_profile(lam, u0, c, u_bottom_mm_s=u_bottom_mm_s)
    exp = SyntheticExperiment(n_frames=n_frames, seed=seed, velocity=prof,
                              area_fraction=area_fraction, dynamics=dynamics)  # type: ignore[arg-type]
    out = ChainResult(truth=truth_params(prof), n_frames=n_frames)
    frames = range(n_frames)
    t0 = time.perf_counter()
    ttracks = truth_tracks(exp, frames)
    out.wall_s["synth dynamics"] = time.perf_counter() - t0
    res_t = measure_profile(ttracks, d_large_mm=exp.d_large_mm, bins=bins)
    out.fits["truth tracks"] = _fit_dict(res_t.fit)
    out.fits.update({f"truth tracks, {k}": v for k, v in _fixed_layer_fits(res_t).items()})
    out.stages["truth layers"] = res_t.layers
    out.stages["imposed vs realised"] = imposed_vs_realised(exp, ttracks)
    out.stages["truth bins"] = res_t.bins
    if not detect:
        return out
    t0 = time.perf_counter()
    det = detect_frames(exp, exp.d_small_px, exp.d_large_px, progress=False)
    out.wall_s["render + detect"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    tracks = link_tracks(det.features)
    out.wall_s["link"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = measure_profile(tracks, d_large_mm=exp.d_large_mm, bins=bins)
    out.wall_s["profile"] = time.perf_counter() - t0
    out.fits["detected"] = _fit_dict(res.fit)
    out.fits.update({f"detected, {k}": v for k, v in _fixed_layer_fits(res).items()})
    out.stages["detected layers"] = res.layers
    out.stages["velocity match"] = match_velocities(tracks, ttracks, exp.period_px)
    out.stages["detected rows"] = len(tracks)
    out.stages["features"] = len(det.features)
    return out


def _row(name: str, fit: dict[str, float], truth: dict[str, float]) -> str:
    if "error" in fit:
        return f"  {name:32s} {fit['error']}"
    cells = []
    for k in ("lam", "u0", "c"):
        v, e = fit[k], fit[f"{k}_err"]
        err = 100 * (v / truth[k] - 1)
        pull = (v - truth[k]) / e if e > 0 else math.nan
        cells.append(f"{v:.4f} ± {e:.4f} ({err:+6.2f} %, {pull:+5.1f} sd)")
    return f"  {name:32s} " + "   ".join(cells)


def report(res: ChainResult) -> str:
    t = res.truth
    lines = [f"truth lam {t['lam']:.4f}  u0 {t['u0']:.4f}  c {t['c']:.4f}   "
             f"({res.n_frames} frames)",
             f"  {'stage':32s} {'lam':34s}   {'u0':34s}   {'c':34s}"]
    lines += [_row(name, fit, t) for name, fit in res.fits.items()]
    for key in ("truth layers", "detected layers"):
        if key in res.stages:
            lay = res.stages[key]
            lines.append(f"  {key}: bottom {lay.z_bottom_mm:.2f} mm ({lay.method_bottom}), "
                         f"top {lay.z_top_mm:.2f} mm ({lay.method_top}); true "
                         f"{LAYER_MM:g} and {BED_MM - LAYER_MM:g} mm")
    if "velocity match" in res.stages:
        m = res.stages["velocity match"]
        lines.append(f"  detected vs truth velocity: {m['matched']}/{m['rows']} rows matched, "
                     f"bias {m['bias_px_fr']:+.4f} px/frame, median {m['median_px_fr']:+.4f}, "
                     f"RMS {m['rms_px_fr']:.4f}")
    lines.append("  wall: " + ", ".join(f"{k} {v:.1f} s" for k, v in res.wall_s.items()))
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--u-bottom", type=float, default=22.0,
                    help="bead speed at the bottom plate, mm/s (22 = 4 x the central scale)")
    ap.add_argument("--area-fraction", type=float, default=None,
                    help="default: 0.55 for rows, 0.78 for push")
    ap.add_argument("--dynamics", choices=("rows", "push"), default="rows")
    ap.add_argument("--no-detect", action="store_true", help="truth-derived stages only")
    ap.add_argument("--stages", action="store_true", help="print imposed vs realised per bin")
    ap.add_argument("--params", type=str, default="",
                    help="lam,u0,c;lam,u0,c... (default: the three built-in sets)")
    a = ap.parse_args()
    params = PARAMS if not a.params else tuple(
        tuple(float(v) for v in s.split(",")) for s in a.params.split(";"))
    for lam, u0, c in params:
        t0 = time.perf_counter()
        res = run_chain(lam, u0, c, n_frames=a.frames, seed=a.seed, u_bottom_mm_s=a.u_bottom,
                        detect=not a.no_detect, area_fraction=a.area_fraction,
                        dynamics=a.dynamics)
        print(report(res))
        print(f"  total wall {time.perf_counter() - t0:.1f} s")
        if a.stages:
            iv = res.stages["imposed vs realised"]
            iv["mean/imposed-1 %"] = 100 * (iv["mean_mm_s"] / iv["imposed_mm_s"] - 1)
            iv["median/imposed-1 %"] = 100 * (iv["median_mm_s"] / iv["imposed_mm_s"] - 1)
            print(iv.round(3).to_string(index=False))
            b = res.stages["truth bins"]
            b = b[b["valid"]].copy()
            b["imposed"] = imposed_profile(lam, u0, c, u_bottom_mm_s=a.u_bottom)(b["z_mean_mm"])
            b["mode/imposed-1 %"] = 100 * (b["u_mm_s"] / b["imposed"] - 1)
            b["mean/imposed-1 %"] = 100 * (b["mean_mm_s"] / b["imposed"] - 1)
            print(b[["z_mean_mm", "n", "imposed", "u_mm_s", "u_err_mm_s", "mean_mm_s",
                     "mode/imposed-1 %", "mean/imposed-1 %", "region"]].round(3)
                  .to_string(index=False))
        print(flush=True)


if __name__ == "__main__":
    main()
