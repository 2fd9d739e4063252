"""The peak-parabola estimator of the most likely velocity against the mean and the median.

Distributions with a known mode, small and large samples, skewed, and with wild values (the
tracking errors of a real movie). For each case: bias and root-mean-square error over repeated
samples, in units of the distribution's standard deviation. The table is quoted in
docs/profile.md. Run:  python examples/profile_estimators.py
"""

from __future__ import annotations

import math

import numpy as np

from shearseg.profile import peak_velocity

# name, sampler(rng, n) -> samples, true mode, standard deviation
CASES = [
    ("Gaussian", lambda r, n: r.normal(0.0, 1.0, n), 0.0, 1.0),
    ("gamma k=3", lambda r, n: r.gamma(3.0, 1.0, n), 2.0, math.sqrt(3.0)),
    ("lognormal s=0.5", lambda r, n: r.lognormal(0.0, 0.5, n), math.exp(-0.25),
     math.sqrt((math.exp(0.25) - 1) * math.exp(0.25))),
    ("Gaussian + 5% wild", None, 0.0, 1.0),
]


def wild(r: np.random.Generator, n: int) -> np.ndarray:
    """Gaussian samples of which 5 % are replaced by uniform values in [3, 20] (tracking errors)."""
    x = r.normal(0.0, 1.0, n)
    k = max(1, n // 20)
    x[:k] = r.uniform(3.0, 20.0, k)
    return x


def main(repeats: int = 100) -> None:
    rng = np.random.default_rng(2009)
    print("bias / rms error of the estimate of the mode, in units of the standard deviation")
    print(f"{'distribution':20s} {'n':>6s}  {'peak parabola':>15s}  {'median':>15s}  {'mean':>15s}")
    for name, draw, mode, sd in CASES:
        sampler = draw if draw is not None else wild
        for n in (50, 300, 3000):
            err: dict[str, list[float]] = {"mode": [], "median": [], "mean": []}
            for _ in range(repeats):
                est = peak_velocity(sampler(rng, n), n_boot=0)
                err["mode"].append((est.mode - mode) / sd)
                err["median"].append((est.median - mode) / sd)
                err["mean"].append((est.mean - mode) / sd)
            cells = [f"{np.mean(v):+.3f} / {np.sqrt(np.mean(np.square(v))):.3f}"
                     for v in err.values()]
            print(f"{name:20s} {n:6d}  {cells[0]:>15s}  {cells[1]:>15s}  {cells[2]:>15s}")


if __name__ == "__main__":
    main()
