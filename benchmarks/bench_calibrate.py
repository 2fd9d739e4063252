"""Benchmark: the calibration contours (Fig. 6) on a 200 x 200 grid, and the two calibrations.

Prints medians of repeated runs. The machine is small and shared (2 cores, other jobs running),
so read the numbers as orders of magnitude; the ratio lines compare methods run in this process.

Target (issue 3): the 200 x 200 contour computation in under 2 s.
"""

from __future__ import annotations

import os
import platform

import numpy as np
from _timing import median_time  # benchmarks/_timing.py

from shearseg.calibrate import ProxyModel, calibrate_paper, contour_maps, fit_heights
from shearseg.heights import height_features
from shearseg.packing import triangular_integral


def main() -> None:
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores (shared, noisy), "
          f"python {platform.python_version()}")
    t_model = median_time(lambda: ProxyModel(), repeat=3)
    model = ProxyModel()
    print(f"ProxyModel() (exact solution + 400-time quadrature table): {t_model:.3f} s")

    t_grid = median_time(lambda: contour_maps(41.02, 0.98, model=model, n=200))
    print(f"contour_maps 200 x 200 (model table reused):                {t_grid:.3f} s")
    t_cold = median_time(lambda: contour_maps(41.02, 0.98, model=ProxyModel(), n=200), repeat=3)
    print(f"contour_maps 200 x 200 including the model table:          {t_cold:.3f} s  "
          f"(target < 2 s: {'met' if t_cold < 2 else 'NOT met'})")

    # baseline: the same 200 x 200 grid by direct quadrature (no table, min over 400 times)
    eps = np.linspace(0.07, 0.26, 200)
    tau = np.linspace(0, model.tau_f, 400)

    def direct() -> None:
        I = triangular_integral(model.exact, eps, t=tau)  # noqa: E741
        m = I.min(axis=1)
        a = np.linspace(37, 44, 200)
        _ = 41.02 - a[None, :] * m[:, None], 0.98 - a[None, :] * (1 - m[:, None])

    t_direct = median_time(direct, repeat=3)
    print(f"baseline: direct quadrature on 400 times, grid-min only:   {t_direct:.3f} s  "
          f"(ratio table/direct = {t_grid / t_direct:.2f})")

    t_paper = median_time(lambda: calibrate_paper(41.02, 0.98, 700.0, model=model))
    print(f"calibrate_paper (root solve, no uncertainties):             {t_paper:.3f} s")
    rng = np.random.default_rng(0)
    t = np.arange(0.0, 1800.0)
    H = model.proxy(t, 42.0, 0.072, 0.023) + 0.05 * rng.standard_normal(t.size)
    f = height_features(t, H)
    t_lsq = median_time(lambda: fit_heights(t, H, model=model, features=f))
    print(f"fit_heights (1800 points, 3 parameters):                    {t_lsq:.3f} s")


if __name__ == "__main__":
    main()
