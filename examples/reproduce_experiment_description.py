"""An experiment description: load, derived quantities (Sec. IV of the paper), and bad input.

Prints the paper's apparatus with V_p/A and the expected ranges of the calibration parameters,
then shows the messages for a typo, a value in the wrong unit and an inconsistent pair of radii.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from shearseg import InputError
from shearseg.experiment import Experiment, load_experiment

exp = Experiment.paper()
print(exp.report())
lo, hi = exp.a_range_mm
print(f"V_p/A = {exp.vp_over_a_mm:.2f} mm (paper: 24.2 +- 1.2 mm); "
      f"{lo:.1f} <= a <= {hi:.1f} mm (paper: 37 .. 44 mm)")

folder = Path(tempfile.mkdtemp())
text = exp.to_toml()
for old, new in (("fps = 450.0", "fsp = 450.0"),              # a typo
                 ("r_inner_mm = 255.0", "r_inner_cm = 25.5"),  # a wrong unit
                 ("r_outer_mm = 293.0", "r_outer_mm = 250.0"),  # inconsistent radii
                 ("mass_kg = 2.0", "mass_kg = 2000.0")):       # grams written as kg
    path = folder / "experiment.toml"
    path.write_text(text.replace(old, new, 1))
    try:
        load_experiment(path)
    except InputError as exc:
        print(f"{new!r:28s} -> {exc}")
    else:
        raise SystemExit(f"{new!r} was accepted")
