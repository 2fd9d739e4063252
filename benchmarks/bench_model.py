"""Benchmark of the finite-volume solver (issue 15): new solver, previous path, plain NumPy loop.

Two problems, each solved by every method at the same N in this one process:

A. Advection (the paper's problem): ``ExponentialProfile(0.866, 0.205, 0.134)``, ``z0 = 1/2``,
   ``s = 1`` (dimensionless time) to ``t = 16.2`` (about ``t_f``); L1 errors against the exact
   cell averages at ``t = 0.3, 3, 10``.
B. Diffusion: the DEM profile ``(0.939, 0.323, 0.061)``, ``s = 0.05 /s``, ``D = 0.01``, to
   ``t = 100 s``; the diffusion cost ratio ``CPU(D = 0.01) / CPU(D = 0)`` at N = 400 and 800.

Methods:

- ``new``: :class:`shearseg.model.FVSolver` with SSPRK(5,2) (SSP coefficient 4) and the MC
  limiter; diffusion by Strang-split Crank–Nicolson. Also with the superbee limiter, which
  resolves shocks more sharply (measured below, not the default).
- ``LTS``: ``scheme="hancock-lts"``, one-step MUSCL–Hancock (Courant 1) with local time
  stepping: each cell steps with ``2**level`` times the finest step (8 levels for the paper
  profile, whose q falls 131x); ``hancock`` is the same kernel with one global step.
- ``previous``: the solver before issue 15 (SSP-RK3, diffusion explicit in the stages); for
  ``D = 0`` it is the default of ``solve_fv``, bit for bit.
- ``plain``: first-order Godunov with forward Euler at CFL 0.9, one NumPy-vectorised update
  per step in a Python loop (for B with explicit diffusion, N = 400 only: minutes at 800).
- ``PyClaw``: only where ``clawpack`` is importable (it is not a dependency).

CPU seconds are ``time.process_time`` medians of repeats, compiled kernels warmed first; the
machine is stated in the first line (it is shared: timings are noisy).

Usage: python benchmarks/bench_model.py [--quick]
"""

from __future__ import annotations

import importlib.util
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np

from shearseg.model import ExactSolution, ExponentialProfile, FVSolver

PAPER = ExponentialProfile(0.866, 0.205, 0.134)
DEM = ExponentialProfile(0.939, 0.323, 0.061)
TIMES = [0.3, 3.0, 10.0, 16.2]


def plain_godunov(profile: ExponentialProfile, s: float, cells: int, times: list[float],
                  diffusion: float = 0.0, cfl: float = 0.9) -> np.ndarray:
    """First-order Godunov, forward Euler: the straightforward NumPy implementation."""
    dz = 1.0 / cells
    faces = np.linspace(0.0, 1.0, cells + 1)
    q = profile.q(faces, s)
    phi = np.clip((faces[1:] - 0.5) * cells, 0.0, 1.0)
    dt_max = cfl / (q.max() / dz + 2.0 * diffusion / dz**2)
    out, t = [], 0.0
    flux = np.zeros(cells + 1)
    for t_out in times:
        while t < t_out:
            dt = min(dt_max, t_out - t)
            fa = np.maximum(phi[:-1], 0.5)
            fb = np.minimum(phi[1:], 0.5)
            flux[1:-1] = q[1:-1] * np.maximum(fa * (fa - 1.0), fb * (fb - 1.0))
            if diffusion:
                flux[1:-1] -= diffusion * np.diff(phi) / dz
            phi = phi - dt / dz * (flux[1:] - flux[:-1])
            t += dt
        out.append(phi.copy())
    return np.array(out)


def cpu(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """Median CPU seconds of ``repeats`` calls and the last result."""
    times, res = [], None
    for _ in range(repeats):
        c = time.process_time()
        res = fn()
        times.append(time.process_time() - c)
    return statistics.median(times), res


def machine() -> str:
    cpu_name = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu_name = next(ln.split(":", 1)[1].strip() for ln in fh if "model name" in ln)
    except (OSError, StopIteration):
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"machine: {cpu_name}, {os.cpu_count()} cores, load {load:.1f} (shared: CPU "
            f"times are medians), Python {platform.python_version()}, NumPy {np.__version__}, "
            f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")


def problem_a(quick: bool) -> None:
    exact = ExactSolution(PAPER, s=1.0, z0=0.5, t_unit="1")
    n = 800
    ref = exact.cell_averages(TIMES, n)

    def l1(phi: np.ndarray) -> np.ndarray:
        return np.abs(phi - ref).mean(axis=1)[:3]

    solvers = {
        "new (SSPRK(5,2), MC)": FVSolver(PAPER, n, scheme="ssprk52", t_unit="1"),
        "new, superbee limiter": FVSolver(PAPER, n, scheme="ssprk52", limiter="superbee",
                                          t_unit="1"),
        "LTS (hancock-lts, MC)": FVSolver(PAPER, n, scheme="hancock-lts", t_unit="1"),
        "LTS, superbee": FVSolver(PAPER, n, scheme="hancock-lts", limiter="superbee",
                                  t_unit="1"),
        "hancock, global step": FVSolver(PAPER, n, scheme="hancock", t_unit="1"),
        "previous (SSP-RK3, MC)": FVSolver(PAPER, n, scheme="ssprk3", t_unit="1"),
    }
    print(f"\nA. advection, paper profile, s = 1, N = {n}, to t = 16.2")
    print(f"{'method':28} {'CPU s':>8} {'steps':>8} {'cell upd.':>10}   L1 at t = 0.3, 3, 10"
          "     vs plain")
    rows = []
    for name, fv in solvers.items():
        fv.solve(1.0, times=TIMES)                       # warm (compile once)
        c, sol = cpu(partial(fv.solve, 1.0, times=TIMES), 3 if quick else 5)
        cells = sol.diagnostics.get("cell_steps", sol.diagnostics["steps"] * n)
        rows.append((name, c, sol.diagnostics["steps"], cells, l1(sol.phi)))
    c_plain, phi = cpu(lambda: plain_godunov(PAPER, 1.0, n, TIMES), 5)
    rows.append(("plain first-order NumPy loop", c_plain, 0, 0, l1(phi)))
    claw = _pyclaw(n)
    if claw is not None:
        rows.append(("PyClaw (classic, 1st order)", claw[0], 0, 0, l1(claw[1])))
    for name, c, steps, cells, e in rows:
        print(f"{name:28} {c:8.4f} {steps:8d} {cells:10d}   "
              + " ".join(f"{v:.2e}" for v in e) + f"   {c_plain / c:6.1f}x")
    if claw is None:
        _pyclaw_note()
    # the headline ratio, robust to the load changing during the run: each solver and the
    # plain loop timed alternately, the median of the per-round ratios
    graded = FVSolver(PAPER, n, grading=0.3, scheme="hancock-lts", limiter="superbee",
                      t_unit="1")
    heads = (("LTS (MC), uniform", solvers["LTS (hancock-lts, MC)"], ref),
             ("LTS (superbee), graded g = 0.3", graded,
              exact.cell_averages(TIMES, faces=graded.mesh.faces)))
    graded.solve(1.0, times=TIMES)
    print(f"\nheadline, N = {n}: each against the plain loop, timed alternately "
          f"({5 if quick else 9} rounds)")
    for name, fv, ref_h in heads:
        pairs = []
        for _ in range(5 if quick else 9):
            c_l, sol_l = cpu(partial(fv.solve, 1.0, times=TIMES), 1)
            c_p, _ = cpu(lambda: plain_godunov(PAPER, 1.0, n, TIMES), 1)
            pairs.append((c_l, c_p))
        ratios = sorted(p_ / l_ for l_, p_ in pairs)
        e = (np.abs(sol_l.phi - ref_h) * fv.mesh.dz).sum(axis=1)
        print(f"  {name:31} {statistics.median(x for x, _ in pairs):.4f} s, plain "
              f"{statistics.median(y for _, y in pairs):.4f} s: ratio median "
              f"{statistics.median(ratios):.1f}x (range {ratios[0]:.1f}-{ratios[-1]:.1f}x); "
              "L1 " + " ".join(f"{v:.2e}" for v in e[:3]))


    # the cheapest N meeting the accuracy, L1(t = 3) <= 1e-4
    print("\ncheapest even N with L1(t = 3) <= 1e-4 (scan), new solver; ratio vs plain at "
          "N = 800")
    for sch, lim in (("ssprk52", "mc"), ("ssprk52", "superbee"), ("hancock-lts", "superbee")):
        for m in range(100, 801, 20):
            fv = FVSolver(PAPER, m, scheme=sch, limiter=lim, t_unit="1")
            sol = fv.solve(1.0, times=TIMES)
            e = np.abs(sol.phi - exact.cell_averages(TIMES, m)).mean(axis=1)[:3]
            if e[1] <= 1e-4:
                c, _ = cpu(partial(fv.solve, 1.0, times=TIMES), 5)
                print(f"  {sch:11} {lim:9} N = {m:4d}: CPU {c:.4f} s, L1 " + " ".join(
                    f"{v:.2e}" for v in e) + f", {c_plain / c:.1f}x the plain loop at N = 800")
                break

    print("\ngraded meshes (cell width ~ |du/dz|^g), new solver, N = 800 (why the default is "
          "uniform)")
    for g in (0.5, 1.0, -0.5):
        fv = FVSolver(PAPER, n, grading=g, scheme="ssprk52", t_unit="1")
        fv.solve(1.0, times=TIMES)
        c, sol = cpu(partial(fv.solve, 1.0, times=TIMES), 3)
        e = (np.abs(sol.phi - exact.cell_averages(TIMES, faces=fv.mesh.faces))
             * fv.mesh.dz).sum(axis=1)[:3]
        print(f"  g = {g:+.1f}: CPU {c:.3f} s, steps {sol.diagnostics['steps']:6d}, L1 "
              + " ".join(f"{v:.2e}" for v in e))


def problem_b(quick: bool) -> None:
    print("\nB. diffusion, DEM profile, s = 0.05 /s, to t = 100 s: CPU s and the ratio "
          "CPU(D = 0.01) / CPU(D = 0)")
    print(f"{'method':35} {'N':>5} {'D = 0':>8} {'D = 0.01':>9} {'ratio':>7} {'steps':>9} "
          f"{'mass err':>9}")
    for n in (400, 800):
        variants: tuple[tuple[str, dict[str, Any]], ...] = (
                ("new (Strang + Crank-Nicolson)", dict(scheme="ssprk52")),
                ("new, SSP-RK3 advection", dict(scheme="ssprk3")),
                ("LTS (hancock-lts) + Crank-Nicolson", dict(scheme="hancock-lts")),
                ("previous (explicit diffusion)", dict(diffusion_scheme="explicit")))
        for name, kw in variants:
            fv = FVSolver(DEM, n, **kw)
            fv.solve(0.05, 0.01, times=[1.0])
            reps = 1 if "explicit" in name and n == 800 else (3 if quick else 5)
            c0, _ = cpu(partial(fv.solve, 0.05, 0.0, times=[100.0]), 3 if quick else 5)
            c1, sol = cpu(partial(fv.solve, 0.05, 0.01, times=[100.0]), reps)
            print(f"{name:35} {n:5d} {c0:8.3f} {c1:9.3f} {c1 / c0:6.2f}x "
                  f"{sol.diagnostics['steps']:9d} {sol.diagnostics['mass_error']:9.1e}")
        if n == 400:
            c0, _ = cpu(partial(plain_godunov, DEM, 0.05, n, [100.0]), 3)
            c1, _ = cpu(partial(plain_godunov, DEM, 0.05, n, [100.0], diffusion=0.01), 1)
            print(f"{'plain NumPy loop (explicit D)':34} {n:5d} {c0:8.3f} {c1:9.3f} "
                  f"{c1 / c0:6.2f}x")
    print("(plain loop with D = 0.01 at N = 800: not run, ~4x the N = 400 time per step x 4x "
          "the steps)")

    # the same answer: the implicit split against the explicit path at N = 400
    a = FVSolver(DEM, 400, scheme="ssprk52").solve(0.05, 0.01, times=[20.0, 100.0])
    b = FVSolver(DEM, 400, diffusion_scheme="explicit").solve(0.05, 0.01, times=[20.0, 100.0])
    c = FVSolver(DEM, 400, scheme="hancock-lts").solve(0.05, 0.01, times=[20.0, 100.0])
    print("L1(new - previous) at N = 400, t = 20, 100 s: "
          + " ".join(f"{v:.1e}" for v in np.abs(a.phi - b.phi).mean(axis=1))
          + "; L1(LTS - previous): "
          + " ".join(f"{v:.1e}" for v in np.abs(c.phi - b.phi).mean(axis=1)))

    # parallel trial parameters (Jacobian columns of a fit)
    fv = FVSolver(DEM, 800, scheme="ssprk52")
    params = [{"s": 0.05 * (1 + 0.01 * i), "diffusion": 0.01} for i in range(4)]
    fv.solve_many(params, workers=2, times=[100.0])
    for w in (1, 2):
        t0 = time.perf_counter()
        fv.solve_many(params, workers=w, times=[100.0])
        print(f"solve_many: 4 parameter sets, N = 800, {w} thread(s): "
              f"{time.perf_counter() - t0:.3f} s wall")


def _pyclaw(n: int) -> tuple[float, np.ndarray] | None:
    """PyClaw is not timed: it has no Riemann solver for ``q(z) phi (phi - 1)`` (see note)."""
    return None


def _pyclaw_note() -> None:
    if importlib.util.find_spec("clawpack") is None:
        print("PyClaw: clawpack is not importable here: skipped (it is not a dependency; "
              "`pip install clawpack` 5.14 builds from source and needs a Fortran compiler)")
    else:
        print("PyClaw: clawpack found, but this benchmark has no Riemann solver for "
              "q(z) phi (phi - 1) in PyClaw: not run")


def main(quick: bool = False) -> None:
    print(machine())
    problem_a(quick)
    problem_b(quick)


if __name__ == "__main__":
    main(quick="--quick" in sys.argv[1:])
