"""Running one's own experiment: files on disk and a TOML description (see docs/tutorial.md).

This writes the embedded synthetic experiment to ./my_experiment the way a lab would bring its
data (a folder of PNG frames, heights.csv with a run column, experiment.toml), then analyses it
from the description alone, exactly as `shearseg reproduce --config my_experiment/experiment.toml`
does, and compares with the generating parameters kept in truth.json.
"""
# shearseg-example: slow

from __future__ import annotations

import json
from pathlib import Path

from shearseg.datasets import export_experiment
from shearseg.experiment import Experiment, load_experiment
from shearseg.report import reproduce

# a shorter movie than the default keeps this example quick
small = Experiment.default().replace(**{"synthetic.frames": 120})
toml_path = export_experiment("my_experiment", small)
print(toml_path.read_text())

exp = load_experiment(toml_path)  # validated: a typo or a missing file is reported here
print(exp.report())
result = reproduce(exp, "my_experiment/results", progress=False)
print(result.report())

truth = json.loads(Path("my_experiment/truth.json").read_text())
print("generating parameters of the heights:",
      {k: round(truth["heights"][k], 4) for k in ("a_mm", "eps", "s_early_per_s",
                                                   "s_late_per_s")})
print("calibrated:", {k: round(result.summary["calibration"][k], 4)
                      for k in ("a_mm", "eps", "s_per_s")})
