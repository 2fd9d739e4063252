"""End to end on the LAMMPS shear-cell run: dump -> phi, nu, u(z), H(t) -> profile fit -> fit-phi.

Usage::

    python scripts/lammps/end_to_end.py [DUMP] [--out DIR]

DUMP defaults to the committed trimmed dump ``tests/data/dem/shear_cell_trimmed.dump.gz``.
Prints the exponential profile fit and the two model fits (``--fit s`` with D = 0 and
``--fit s,D``) with their misfits, over the whole record and over its late part
(``t >= --late-s``, default the second half), and the segregation index S(t) (lower-half minus
upper-half mean phi) of the field and of both fits, with an exponential fitted to the field's
late S(t). Writes the fields, the figures (``index.png`` among them) and ``end_to_end.json`` to
DIR (default ``dem_end_to_end``). ``--timestep`` is the run's (1.5e-5 s for the committed
trimmed dump, 3e-5 s for the long run of README.md).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from shearseg._io import to_jsonable
from shearseg.dem import coarse_grain, fit_dem_profile, plot_field, profile_from_dem_table
from shearseg.errors import FitError, InputError
from shearseg.fields import fit_exponential_approach, fit_phi
from shearseg.plots import save_figure

ROOT = Path(__file__).resolve().parents[2]
DEFAULT = ROOT / "tests" / "data" / "dem" / "shear_cell_trimmed.dump.gz"
#: The run's settings (scripts/lammps/in.shear_cell): types, SI units, its timestep.
RUN: dict[str, Any] = {"small_types": [1], "large_types": [2], "bottom_types": [3],
                      "top_types": [4], "length_unit": "m", "timestep_s": 1.5e-5,
                      "bin_mm": 1.5}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dump", nargs="?", default=str(DEFAULT))
    p.add_argument("--out", default="dem_end_to_end")
    p.add_argument("--exclude-before", type=float, default=2.0,
                   help="velocity samples before this time left out, s")
    p.add_argument("--timestep", type=float, default=RUN["timestep_s"],
                   help="the run's time step, s")
    p.add_argument("--velocity", choices=("mode", "mean"), default="mode",
                   help="most likely or mean velocity per bin for the profile fit")
    p.add_argument("--late-s", type=float, default=None,
                   help="start of the late window, s (default: half the record)")
    p.add_argument("--z-bottom-mm", type=float, default=None,
                   help="bottom of the central region, mm (default d_L)")
    p.add_argument("--z-top-mm", type=float, default=None,
                   help="top of the central region, mm (default: lowest H(t) - d_L)")
    p.add_argument("--t-start-s", type=float, default=None,
                   help="the field from this time on (its first time is the initial "
                        "condition), s")
    p.add_argument("--approach-from-s", type=float, default=None,
                   help="fit the field's exponential approach S(t) from this time, s "
                        "(default: --late-s)")
    p.add_argument("--no-top-plate", action="store_true",
                   help="a free surface (in.chute_mixed): H(t) is the top of the bed")
    p.add_argument("--profile", choices=("exponential", "measured"), default="exponential",
                   help="the model's u(z): the paper's exponential fit, or the measured "
                        "profile smoothed (a chute's is not exponential)")
    a = p.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)

    t0 = time.perf_counter()
    run = {**RUN, "timestep_s": a.timestep}
    if a.no_top_plate:
        run["top_types"] = None
    res = coarse_grain([a.dump], **run, exclude_before_s=a.exclude_before, progress=True)
    res.save(out)
    print(res.report())
    save_figure(plot_field(res.phi).figure, out / "phi_map.png")

    d_l = res.d_large_mm
    h_min = float(res.heights["H_mm"].min())
    zb = d_l if a.z_bottom_mm is None else a.z_bottom_mm
    zt = h_min - d_l if a.z_top_mm is None else a.z_top_mm
    if a.profile == "exponential":
        prof = fit_dem_profile(res.profile, z_bottom_mm=zb, z_top_mm=zt, velocity=a.velocity)
        print(f"profile fit over {zb:.2f} .. {zt:.2f} mm: u0 = {prof.u0:.4f} ± "
              f"{prof.u0_err:.2g}, lam = {prof.lam:.4f} ± {prof.lam_err:.2g}, c = "
              f"{prof.c:.4f} ± {prof.c_err:.2g} (u scale {prof.u0_mm_s + prof.c_mm_s:.1f} mm/s)")
        model_profile: dict[str, Any] = {"u0": prof.u0, "lam": prof.lam, "c": prof.c}
        profile_info = {**model_profile, "z_bottom_mm": zb, "z_top_mm": zt}
    else:
        measured = profile_from_dem_table(res.profile, z_bottom_mm=zb, z_top_mm=zt,
                                          velocity=a.velocity)
        print(measured.report())
        model_profile = {"profile": measured}
        profile_info = measured.to_dict()
    fits: dict[str, Any] = {}
    indices: dict[str, Any] = {}
    late_s = a.late_s
    for which in ("s", "s,D"):
        f = fit_phi(res.phi, **model_profile, z_bottom_mm=zb, z_top_mm=zt, fit=which,
                    t_start_s=a.t_start_s)
        print(f.report())
        save_figure(f.plot(), out / f"fit_{which.replace(',', '_')}.png")
        if late_s is None:
            late_s = float(0.5 * (f.t_s[0] + f.t_s[-1]))
        data_idx, model_idx = f.segregation_index()
        indices["data"], indices[which] = data_idx, model_idx
        late = f.t_s >= late_s
        fits[which] = {**f.to_dict(), "l1_misfit_late": f.l1_misfit_after(late_s),
                       "index_rms_late": float(np.sqrt(np.nanmean(
                           (model_idx[late] - data_idx[late]) ** 2))),
                       "index_final": float(model_idx[-1])}
    t_s = f.t_s
    # The approach is fitted from --approach-from-s (default: the late window's start).
    t_app = late_s if a.approach_from_s is None else a.approach_from_s
    approach = fit_exponential_approach(t_s, indices["data"], t_min_s=t_app)
    # Without diffusion the model's index stops changing at a finite time.
    s0 = indices["s"]
    changing = np.flatnonzero(np.abs(s0 - s0[-1]) > 1e-6)
    first_still = int(changing[-1]) + 1 if changing.size else 0
    t_done = float(t_s[first_still]) if first_still <= t_s.size - 3 else math.nan
    try:
        approach_d = fit_exponential_approach(t_s, indices["s,D"], t_min_s=t_app).to_dict()
    except (InputError, FitError) as exc:
        approach_d = {"error": str(exc)}
    done = f"constant from t = {t_done:.1f} s" if math.isfinite(t_done) else "still changing"
    print(f"segregation index S (lower-half minus upper-half mean phi): data "
          f"{indices['data'][0]:.3f} -> {indices['data'][-1]:.3f}; fit s -> {s0[-1]:.3f} "
          f"({done}); fit s,D -> {indices['s,D'][-1]:.3f}")
    print(f"data, exponential approach fitted to t >= {t_app:.1f} s: {approach.report()}")
    save_figure(_plot_index(t_s, indices, t_app, approach), out / "index.png")
    summary = {"dem": res.to_dict(), "profile": profile_info,
               "fit_s": fits["s"], "fit_s_D": fits["s,D"], "late_s": late_s,
               "approach_from_s": t_app,
               "index": {"t_s": t_s, "data": indices["data"], "fit_s": indices["s"],
                         "fit_s_D": indices["s,D"]},
               "index_approach": approach.to_dict(), "index_approach_fit_s_D": approach_d,
               "fit_s_index_constant_from_s": t_done,
               "cpu_wall_s": time.perf_counter() - t0}
    (out / "end_to_end.json").write_text(json.dumps(to_jsonable(summary), indent=2,
                                                    sort_keys=True, default=str) + "\n")
    print(f"misfit  --fit s: {fits['s']['l1_misfit']:.4f}   --fit s,D: "
          f"{fits['s,D']['l1_misfit']:.4f}")
    print(f"late misfit (t >= {late_s:.1f} s)  --fit s: {fits['s']['l1_misfit_late']:.4f}   "
          f"--fit s,D: {fits['s,D']['l1_misfit_late']:.4f}")


def _plot_index(t_s: Any, indices: dict[str, Any], late_s: float, approach: Any) -> Any:
    """S(t) of the field and of both fits, with the exponential fitted to the late field."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 3.8), layout="constrained")
    ax.plot(t_s, indices["data"], "k.", ms=3, label="DEM field")
    ax.plot(t_s, indices["s"], "C0-", label="model, fit s (D = 0)")
    ax.plot(t_s, indices["s,D"], "C1-", label="model, fit s,D")
    tt = t_s[t_s >= late_s]
    ax.plot(tt, approach.S_inf - approach.A * np.exp(-(tt - late_s) / approach.tau_s), "C2--",
            label=f"exponential, tau = {approach.tau_s:.3g} s")
    ax.axvline(late_s, color="0.6", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("S = mean phi lower - upper half")
    ax.legend(fontsize=8)
    return fig


if __name__ == "__main__":
    main()
