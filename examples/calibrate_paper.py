"""The paper's calibration (section "Comparison of Model and Experiment", Figs. 6 and 7).

Measured features of the paper: H_min = 41.02 mm, a compaction of dH = 0.98 mm from the
post-dilatancy peak to the minimum, and t_f = 700 s. The zero contours intersect at
V_p/(A rho_min) = 42.0 mm and Delta rho/rho_min = 0.072, and s = 0.023 1/s gives t_f = 700 s.

Fig. 7 compares the proxy height with an experiment-like record (dilatancy, then a minimum at
80 s and an exponential approach to the final height, as in the paper's Fig. 2a; synthetic, not
the paper's data). Run:  python examples/calibrate_paper.py [OUTDIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from shearseg.calibrate import ProxyModel, calibrate_paper, contour_maps
from shearseg.heights import records_from_arrays
from shearseg.plots import (
    plot_calibration_contours,
    plot_height_comparison,
    plot_height_records,
    save_figure,
)


def experiment_like_record(t_s: np.ndarray) -> np.ndarray:
    """Height, mm: dilatancy 41.2 -> 42.0 mm, minimum ~41.0 mm near 80 s, exponential rise."""
    rec = np.where(t_s > 80, 1 - np.exp(-np.clip(t_s - 80, 0, None) / 200.0), 0.0)
    return 41.2 + 0.8 * (1 - np.exp(-t_s / 4)) - 1.05 * (1 - np.exp(-t_s / 30)) + 1.5 * rec


def main(out: Path) -> dict[str, float]:
    model = ProxyModel()                          # the paper's profile u0, lam, c and z0 = 0.5
    cal = calibrate_paper(41.02, 0.98, 700.0, model=model)
    print(cal.report())
    maps = contour_maps(cal.H_min_mm, cal.dH_mm, model=model, n=200)
    save_figure(plot_calibration_contours(maps, point=(cal.a_mm, cal.eps)).figure,
                out / "fig6_calibration_contours.png")

    t = np.arange(0.0, 1801.0)
    rng = np.random.default_rng(1)
    runs = experiment_like_record(t) + 0.15 * rng.standard_normal((11, 1)) \
        + 0.03 * rng.standard_normal((11, t.size))
    ens = records_from_arrays(t, runs).ensemble()
    save_figure(plot_height_records(ens).figure, out / "fig2a_heights.png")
    H_model = model.proxy(t, cal.a_mm, cal.eps, cal.s_per_s)
    save_figure(plot_height_comparison(t, ens.mean_mm, t, H_model).figure,
                out / "fig7_height_comparison.png")
    print(f"figures written to {out}/")
    return {"a_mm": cal.a_mm, "eps": cal.eps, "s_per_s": cal.s_per_s}


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("calibrate-paper-output")
    main(target)
