"""The whole analysis of the paper on the embedded default experiment (what `make demo` runs).

Frames are generated on the fly (a synthetic movie with a known velocity profile) and 11 height
records by a process that is not the calibrated model; the analysis then measures the velocity
profile, calibrates the concentration map and the segregation rate, and writes the six figures,
summary.json and report.html to ./reproduce-output. About a minute on 2 cores.
"""
# shearseg-example: slow

from __future__ import annotations

import logging

from shearseg.experiment import Experiment
from shearseg.report import reproduce

logging.basicConfig(level=logging.INFO, format="shearseg: %(message)s")

result = reproduce(Experiment.default(), "reproduce-output", progress=False)
print(result.report())
s = result.summary
print("velocity fit vs the ground-truth bead trajectories (%):", {
    k: round(v, 2) for k, v in s["profile"]["fit_error_pct"].items() if isinstance(v, float)})
best, cal = s["truth"]["best_fit"], s["calibration"]
for key in ("a_mm", "eps", "s_per_s"):
    print(f"{key}: calibrated {cal[key]:.4g} +/- {cal[key + '_err']:.2g}, "
          f"best fit to the generated heights {best[key]:.4g}")
print("open", result.report_path)
