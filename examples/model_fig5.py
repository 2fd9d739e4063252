"""Fig. 5 of the paper: the exact solution for u0 = 0.866, lam = 0.205, z0 = 1/2, s = 16.2.

Also solves the same problem by finite volumes and prints the L1 difference, and writes the
diffusive variant. Usage: python examples/model_fig5.py [OUTPUT_DIR]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from shearseg.model import (
    ExactSolution,
    ExponentialProfile,
    diffusive_steady_state,
    linear_decay_rate,
    measured_decay_rate,
    solve_fv,
)
from shearseg.plots import save_figure


def main(out: Path) -> None:
    profile = ExponentialProfile(u0=0.866, lam=0.205, c=0.134)
    exact = ExactSolution(profile, s=16.2, z0=0.5, t_unit="1")   # s chosen so that t_f = 1
    print(exact)
    times = np.linspace(0.0, 1.2, 241)
    sol = exact.solve(times, cells=400)
    save_figure(sol.plot().figure, out / "fig5_exact.png")
    sol.save(out / "fig5_exact.nc")

    fv = solve_fv(profile, s=16.2, z0=0.5, times=times, cells=400, t_unit="1")
    l1 = np.abs(fv.phi - exact.cell_averages(times, 400)).mean(axis=1)
    print(f"finite volumes, 400 cells: max L1 difference {l1.max():.2e}, "
          f"tf = {fv.events['tf']:.4f} (exact {exact.tf:.4f}), "
          f"mass error {fv.diagnostics['mass_error']:.1e}")
    save_figure(fv.plot().figure, out / "fig5_fv.png")

    d = 0.02 * 16.2   # diffusivity in the same (dimensionless) time unit
    ss = diffusive_steady_state(profile, s=16.2, diffusion=d, mass=0.5)
    dif = solve_fv(profile, s=16.2, z0=0.5, times=np.linspace(0, 3.0, 121), cells=128,
                   diffusion=d, t_unit="1")
    fit = measured_decay_rate(dif)
    print(ss)
    print(f"decay rate: measured {fit.rate:.4f}, slowest linear mode "
          f"{linear_decay_rate(ss):.4f} (per unit time)")
    save_figure(dif.plot().figure, out / "fig5_diffusion.png")


if __name__ == "__main__":
    target = Path(sys.argv[1] if len(sys.argv) > 1 else "model-example-output")
    target.mkdir(parents=True, exist_ok=True)
    main(target)
