"""DEM input: coarse-grained concentration, packing, velocity and height from LAMMPS dumps.

- :mod:`.reader` streams LAMMPS/LIGGGHTS text dumps (plain or gzip, columns in any order);
- :mod:`.binning` splits every sphere's volume exactly among the depth bins it crosses;
- :mod:`.coarse` turns the snapshots into ``phi(z, t)``, ``nu(z, t)``, the velocity profile per
  species and ``H(t)`` (:func:`coarse_grain`), and the profile's exponential fit or, for a
  flow that is not a shear cell, its smoothed measured form (:func:`profile_from_dem_table`);
- :mod:`.units` is the one place where the dump's length unit becomes mm.

Examples
--------
>>> from shearseg.dem import coarse_grain
>>> res = coarse_grain(["run.dump.gz"], timestep_s=1.5e-5, small_types=[1],
...                    large_types=[2], bottom_types=[3], top_types=[4])  # doctest: +SKIP
>>> res.save("dem_out")                                                    # doctest: +SKIP
"""

from __future__ import annotations

from .binning import binned_volume, cap_volume_below, slab_volumes
from .coarse import (
    SPECIES,
    DemResult,
    coarse_grain,
    fit_dem_profile,
    plot_field,
    profile_from_dem_table,
)
from .reader import DumpReport, Snapshot, iter_snapshots
from .units import LENGTH_UNITS, length_to_mm

__all__ = [
    "Snapshot",
    "DumpReport",
    "iter_snapshots",
    "cap_volume_below",
    "slab_volumes",
    "binned_volume",
    "SPECIES",
    "DemResult",
    "coarse_grain",
    "fit_dem_profile",
    "profile_from_dem_table",
    "plot_field",
    "LENGTH_UNITS",
    "length_to_mm",
]
