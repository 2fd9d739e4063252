"""Benchmark of the finite-volume solver against a plain first-order NumPy Godunov loop.

Problem: the paper's profile (u0 = 0.866, lam = 0.205), z0 = 1/2, s = 1 (dimensionless time),
run to t = 16.2 (about t_f). L1 errors against the exact cell averages at t = 0.3, 3 and 10.

Prints, for the second-order solver (MUSCL-MC + SSP-RK3, numba, JIT warmed before timing) and
the plain loop (first-order Godunov, forward Euler at CFL 0.9, one NumPy-vectorised update per
step in a Python loop), both run in this process on one thread: CPU seconds
(``time.process_time``, median of repeats), L1 errors and the observed orders; then the
speed-up at equal error, MEASURED: for each plain-loop baseline (N = 800 and 3200) the smallest
N at which the solver's worst L1 over t = 0.3, 3, 10 is <= the plain loop's worst L1, its CPU
time and the ratio.

The solver's worst L1 is not monotone in N (the t = 10 error swings with the position of the
shock inside its cell, and on odd N, where z0 = 1/2 is a cell centre rather than a face, the
t = 0.3 error is ~5x larger), so the search is a scan over every even N (the baselines' grid
family: z0 on a face), not a bisection, which would land on an arbitrary crossing. Two N are
reported: "first", the smallest even N that meets the error, and "safe", the smallest even N
from which every even N' up to 2 N meets it too (the speed-up quoted is the safe one).

Usage: python benchmarks/bench_model.py [--full]   (--full adds the solver at N = 6400)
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
          f"noisy; CPU times are medians), Python {platform.python_version()}, "
          f"NumPy {np.__version__}, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    exact = ExactSolution(PROFILE, s=1.0, z0=0.5, t_unit="1")
    print(f"exact: t0 = {exact.t0:.6f}, t1 = {exact.t1:.6f}, tf = {exact.tf:.6f} (s = 1)")
    for n in (20, 21):  # warm the numba JIT (cached) outside timing
        solve_fv(PROFILE, 1.0, times=TIMES, cells=n, t_unit="1")

    def l1(phi: np.ndarray, n: int) -> np.ndarray:
        return np.abs(phi - exact.cell_averages(TIMES, n)).mean(axis=1)[CHECK]

    def fv(n: int):
        return solve_fv(PROFILE, 1.0, times=TIMES, cells=n, t_unit="1")

    print("\nsecond-order solver (MUSCL-MC, SSP-RK3, numba), CPU median of repeats")
    print(f"{'N':>6} {'reps':>4} {'CPU s':>8} {'steps':>8}  L1 at t = 0.3, 3, 10"
          "        tf(fv)    mass err")
    fv_rows = []
    for n in [200, 400, 800, 1600, 3200] + ([6400] if full else []):
        reps = 5 if n <= 800 else 1
        c, sol = cpu(lambda n=n: fv(n), reps)
        e = l1(sol.phi, n)
        fv_rows.append((n, c, e))
        print(f"{n:6d} {reps:4d} {c:8.3f} {sol.diagnostics['steps']:8d}  "
              + " ".join(f"{v:.2e}" for v in e)
              + f"   {sol.events['tf']:.4f}  {sol.diagnostics['mass_error']:.1e}")
    _orders(fv_rows)

    print("\nplain first-order NumPy Godunov loop (forward Euler, CFL 0.9), CPU median")
    print(f"{'N':>6} {'reps':>4} {'CPU s':>8}  L1 at t = 0.3, 3, 10")
    plain_rows = []
    for n in [200, 400, 800, 1600, 3200]:
        reps = 5 if n <= 800 else 3
        c, phi = cpu(lambda n=n: plain_godunov(n, TIMES), reps)
        e = l1(phi, n)
        plain_rows.append((n, c, e))
        print(f"{n:6d} {reps:4d} {c:8.3f}  " + " ".join(f"{v:.2e}" for v in e))
    _orders(plain_rows)

    n8, c8, e8 = next(r for r in fv_rows if r[0] == 800)
    print(f"\ngoal at N = 800: CPU {c8:.2f} s to t = 16.2 (goal < 2 s), worst L1 "
          f"{np.max(e8):.2e} (goal <= 1.5e-4)")

    # measured equal-error comparison: scan even N for the solver (see the module docstring)
    print("\nspeed-up at equal error, measured (solver N: smallest even N with worst L1 <= "
          "the plain loop's;\n'safe': every even N' in [N, 2N] meets it too; solver CPU "
          "median of 25)")
    print(f"{'plain N':>7} {'plain CPU':>9} {'plain L1':>9} | {'':5} {'N':>5} {'CPU s':>7} "
          f"{'L1':>9} {'ratio':>7}")
    worst: dict[int, float] = {}
    for nb, cb, eb in (r for r in plain_rows if r[0] in (800, 3200)):
        target = float(np.max(eb))
        first, last_fail, n = None, 8, 10
        while n <= 2 * (last_fail + 2) and n <= 2 * nb:  # cap: never loops forever
            if n not in worst:
                worst[n] = float(np.max(l1(fv(n).phi, n)))
            if worst[n] <= target:
                first = n if first is None else first
            else:
                last_fail = n
            n += 2
        safe = last_fail + 2
        for label, ns in (("first", first), ("safe", safe)):
            cs, _ = cpu(lambda ns=ns: fv(ns), 25)  # ms-long runs: many repeats
            print(f"{nb:7d} {cb:9.3f} {target:9.2e} | {label:5} {ns:5d} {cs:7.4f} "
                  f"{worst[ns]:9.2e} {cb / cs:6.0f}x")
    print("(goal: >= 20x at equal error; the solver's N = 800 error, "
          f"{np.max(e8):.1e}, is out of the plain loop's reach in minutes)")


def _orders(rows: list[tuple[int, float, np.ndarray]]) -> None:
    for (n1, _, e1), (n2, _, e2) in zip(rows[:-1], rows[1:], strict=True):
        o = np.log(e1 / e2) / np.log(n2 / n1)
        print(f"  observed order {n1}->{n2}: " + " ".join(f"{v:5.2f}" for v in o))


if __name__ == "__main__":
    main(full="--full" in sys.argv[1:])
