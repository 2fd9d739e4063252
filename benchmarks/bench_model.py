"""Benchmark of the finite-volume solver against a plain first-order NumPy Godunov loop.

Problem: the paper's profile (u0 = 0.866, lam = 0.205), z0 = 1/2, s = 1 (dimensionless time),
run to t = 16.2 (about t_f). L1 errors against the exact cell averages at t = 0.3, 3 and 10.

Prints, for the second-order solver (MUSCL-MC + SSP-RK3, numba) and the plain loop (first-order
Godunov, forward Euler at CFL 0.9, one NumPy-vectorised update per step in a Python loop):
CPU seconds (median of repeats, one process, one thread), L1 errors, the observed orders, and
the speed-up at equal error (the plain loop's cost at the solver's error is interpolated on its
own measured error/cost power laws, since reaching 1e-4 directly would take many minutes).

Usage: python benchmarks/bench_model.py [--full]   (--full adds N = 6400 and plain N = 3200)
"""

from __future__ import annotations

import os
import platform
import statistics
import sys
import time

import numpy as np

from shearseg.model import ExactSolution, ExponentialProfile, solve_fv

PROFILE = ExponentialProfile(0.866, 0.205, 0.134)
TIMES = [0.3, 3.0, 10.0, 16.2]
CHECK = slice(0, 3)  # the errors reported are at 0.3, 3 and 10


def plain_godunov(cells: int, times: list[float], cfl: float = 0.9) -> np.ndarray:
    """First-order Godunov with forward Euler: the straightforward NumPy implementation."""
    dz = 1.0 / cells
    faces = np.linspace(0.0, 1.0, cells + 1)
    q = PROFILE.q(faces, 1.0)
    phi = np.clip((faces[1:] - 0.5) * cells, 0.0, 1.0)
    dt_max = cfl * dz / q.max()
    out, t = [], 0.0
    flux = np.zeros(cells + 1)
    for t_out in times:
        while t < t_out:
            dt = min(dt_max, t_out - t)
            a, b = phi[:-1], phi[1:]
            fa = np.maximum(a, 0.5)
            fb = np.minimum(b, 0.5)
            flux[1:-1] = q[1:-1] * np.maximum(fa * (fa - 1.0), fb * (fb - 1.0))
            phi = phi - dt / dz * (flux[1:] - flux[:-1])
            t += dt
        out.append(phi.copy())
    return np.array(out)


def cpu(fn, repeats: int) -> tuple[float, object]:
    times, res = [], None
    for _ in range(repeats):
        c = time.process_time()
        res = fn()
        times.append(time.process_time() - c)
    return statistics.median(times), res


def main(full: bool = False) -> None:
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores (shared with other jobs: "
          f"noisy), Python {platform.python_version()}, NumPy {np.__version__}")
    exact = ExactSolution(PROFILE, s=1.0, z0=0.5, t_unit="1")
    print(f"exact: t0 = {exact.t0:.6f}, t1 = {exact.t1:.6f}, tf = {exact.tf:.6f} (s = 1)")
    solve_fv(PROFILE, 1.0, times=[0.01], cells=20, t_unit="1")  # compile (cached) outside timing

    def l1(phi: np.ndarray, n: int) -> np.ndarray:
        return np.abs(phi - exact.cell_averages(TIMES, n)).mean(axis=1)[CHECK]

    print("\nsecond-order solver (MUSCL-MC, SSP-RK3, numba), CPU median of repeats")
    print(f"{'N':>6} {'CPU s':>8} {'steps':>8}  L1 at t = 0.3, 3, 10        tf(fv)    mass err")
    fv_rows = []
    for n in [200, 400, 800, 1600, 3200] + ([6400] if full else []):
        reps = 3 if n <= 800 else 1
        c, sol = cpu(lambda n=n: solve_fv(PROFILE, 1.0, times=TIMES, cells=n, t_unit="1"), reps)
        e = l1(sol.phi, n)
        fv_rows.append((n, c, e))
        print(f"{n:6d} {c:8.3f} {sol.diagnostics['steps']:8d}  "
              + " ".join(f"{v:.2e}" for v in e)
              + f"   {sol.events['tf']:.4f}  {sol.diagnostics['mass_error']:.1e}")
    _orders(fv_rows)

    print("\nplain first-order NumPy Godunov loop (forward Euler, CFL 0.9), CPU median")
    print(f"{'N':>6} {'CPU s':>8}  L1 at t = 0.3, 3, 10")
    plain_rows = []
    for n in [200, 400, 800, 1600] + ([3200] if full else []):
        reps = 3 if n <= 400 else 1
        c, phi = cpu(lambda n=n: plain_godunov(n, TIMES), reps)
        e = l1(phi, n)
        plain_rows.append((n, c, e))
        print(f"{n:6d} {c:8.3f}  " + " ".join(f"{v:.2e}" for v in e))
    _orders(plain_rows)

    # equal-error comparison at the solver's N = 800 error (worst of the three times)
    n8, c8, e8 = next(r for r in fv_rows if r[0] == 800)
    target = float(np.max(e8))
    ns = np.array([r[0] for r in plain_rows], float)
    cs = np.array([r[1] for r in plain_rows], float)
    es = np.array([np.max(r[2]) for r in plain_rows], float)
    p_err = np.polyfit(np.log(ns[-3:]), np.log(es[-3:]), 1)   # log e = a log N + b
    p_cpu = np.polyfit(np.log(ns[-3:]), np.log(cs[-3:]), 1)
    n_eq = float(np.exp((np.log(target) - p_err[1]) / p_err[0]))
    c_eq = float(np.exp(np.polyval(p_cpu, np.log(n_eq))))
    print(f"\ngoal at N = 800: CPU {c8:.2f} s (goal < 2 s), worst L1 {target:.2e} (goal <= 1.5e-4)")
    print(f"plain loop: L1 ~ N^{p_err[0]:.2f}, CPU ~ N^{p_cpu[0]:.2f}; it would need N ~ "
          f"{n_eq:.0f} and ~{c_eq:.0f} s CPU for L1 = {target:.2e}")
    print(f"speed-up at equal error: ~{c_eq / c8:.0f}x (goal >= 20x); at equal N = 800: "
          f"{next(r[1] for r in plain_rows if r[0] == 800) / c8:.2f}x with "
          f"{np.max(next(r[2] for r in plain_rows if r[0] == 800)) / target:.0f}x larger error")


def _orders(rows: list[tuple[int, float, np.ndarray]]) -> None:
    for (n1, _, e1), (n2, _, e2) in zip(rows[:-1], rows[1:], strict=True):
        o = np.log(e1 / e2) / np.log(n2 / n1)
        print(f"  observed order {n1}->{n2}: " + " ".join(f"{v:5.2f}" for v in o))


if __name__ == "__main__":
    main(full="--full" in sys.argv[1:])
