"""shearseg: shear-driven size segregation of granular materials.

Model (kinetic-sieving conservation law, exact and finite-volume solutions), experiment analysis
(frames -> particles -> tracks -> velocity profile; height records) and comparison (concentration
map, proxy height, calibration), after May, Golick, Phillips, Shearer & Daniels.

Units: physical quantities are in mm and s at every interface (names carry the unit: ``z_mm``,
``u_mm_s``, ``t_s``); the model is dimensionless inside, see :mod:`shearseg.units`.
"""

from __future__ import annotations

__version__ = "0.1.0"

from .errors import FitError, InputError, ShearsegError
from .units import Scales

__all__ = [
    "__version__",
    "FitError",
    "InputError",
    "ShearsegError",
    "Scales",
]
