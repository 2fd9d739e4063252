"""The one place where physical units (mm, s) meet the dimensionless model.

The model works on ``0 <= z <= 1`` (the central region between the boundary layers) with velocities
scaled so that ``u(0) = 1``, exactly as the paper does. Time is not rescaled: when the segregation
rate ``s`` is given in 1/s, model time is in seconds; otherwise it is dimensionless.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import check_finite, check_positive

__all__ = ["Scales"]


@dataclass(frozen=True)
class Scales:
    """Conversion between physical and model coordinates.

    Parameters
    ----------
    z_bottom_mm : float
        Height of the bottom of the central region above the moving plate, mm.
    height_mm : float
        Thickness of the central region, mm (model ``z = 1`` is ``z_bottom_mm + height_mm``).
    u_scale_mm_s : float
        Velocity that maps to model ``u = 1`` (the velocity at model ``z = 0``), mm/s.

    Examples
    --------
    >>> sc = Scales(z_bottom_mm=6.0, height_mm=30.0, u_scale_mm_s=5.5)
    >>> float(sc.z_to_model(21.0)), float(sc.u_to_mm_s(1.0))
    (0.5, 5.5)
    """

    z_bottom_mm: float
    height_mm: float
    u_scale_mm_s: float

    def __post_init__(self) -> None:
        check_finite("z_bottom_mm", self.z_bottom_mm)
        check_positive("height_mm", self.height_mm)
        check_positive("u_scale_mm_s", self.u_scale_mm_s)

    def z_to_model(self, z_mm: ArrayLike) -> NDArray[np.float64]:
        """Height above the plate (mm) to model depth coordinate (dimensionless)."""
        return (np.asarray(z_mm, dtype=float) - self.z_bottom_mm) / self.height_mm

    def z_to_mm(self, z: ArrayLike) -> NDArray[np.float64]:
        """Model depth coordinate (dimensionless) to height above the plate (mm)."""
        return np.asarray(z, dtype=float) * self.height_mm + self.z_bottom_mm

    def u_to_model(self, u_mm_s: ArrayLike) -> NDArray[np.float64]:
        """Velocity (mm/s) to model velocity (dimensionless)."""
        return np.asarray(u_mm_s, dtype=float) / self.u_scale_mm_s

    def u_to_mm_s(self, u: ArrayLike) -> NDArray[np.float64]:
        """Model velocity (dimensionless) to mm/s."""
        return np.asarray(u, dtype=float) * self.u_scale_mm_s

    def shear_rate_to_per_s(self, gamma: ArrayLike) -> NDArray[np.float64]:
        """Model shear rate ``|du/dz|`` (dimensionless) to physical shear rate, 1/s."""
        return np.asarray(gamma, dtype=float) * self.u_scale_mm_s / self.height_mm

    def shear_rate_to_model(self, gamma_per_s: ArrayLike) -> NDArray[np.float64]:
        """Physical shear rate (1/s) to model shear rate ``|du/dz|`` (dimensionless)."""
        return np.asarray(gamma_per_s, dtype=float) * self.height_mm / self.u_scale_mm_s
