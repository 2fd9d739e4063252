"""Named image families of the second renderer: a packing recipe and a look, each seeded.

Frame ``k`` of a family is the packing with seed ``seed + k`` rendered with noise seed
``seed + 1000 + k``; the default frame is 400 x 1280 px with 30 px and 60 px spheres (3 mm and
6 mm at 10 px/mm, the paper's ratio 2).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .packing import pack_spheres
from .raycast import RenderSettings, render

__all__ = ["Family", "FAMILIES", "render_family"]


@dataclass(frozen=True)
class Family:
    """A family: packing parameters (px), render settings and a seed."""

    settings: RenderSettings
    seed: int
    depth_dl: float = 2.5  # depth of the packing behind the window, in large diameters
    d_small_px: float = 30.0
    d_large_px: float = 60.0
    shape: tuple[int, int] = (400, 1280)
    description: str = ""


FAMILIES: dict[str, Family] = {
    "glass": Family(
        RenderSettings(look="glass", lamp_angle_deg=30.0, lamp_azimuth_deg=45.0), seed=101,
        description="front-lit glass spheres, lamp 30 deg, a deep packing seen through the gaps"),
    "glass_lamp60": Family(
        RenderSettings(look="glass", lamp_angle_deg=60.0, lamp_azimuth_deg=180.0,
                       blur_sigma_px=1.5, noise_sigma=0.03), seed=111,
        description="front-lit glass, low lamp at 60 deg from the left: offset highlights"),
    "backlit": Family(
        RenderSettings(look="backlit", background=0.85, absorb_per_px=0.04,
                       blur_sigma_px=1.5, vignetting=0.3), seed=201, depth_dl=1.0,
        description="backlit absorbing spheres in a thin cell: dark discs on bright"),
    "backlit_glass": Family(
        RenderSettings(look="lens", background=0.9, ambient=0.1, lens_spot=0.35,
                       fog_depth_px=150.0, blur_sigma_px=1.2), seed=211, depth_dl=1.5,
        description="backlit glass spheres: dark discs with a bright centre (lens)"),
    "glass_clutter": Family(
        RenderSettings(look="glass", lamp_angle_deg=45.0, lamp_azimuth_deg=300.0,
                       plate_px=30.0, marks=30, vignetting=0.5, gradient=0.3,
                       blur_sigma_px=2.0, noise_sigma=0.04, jpeg_quality=50), seed=121,
        description="front-lit glass with the plate along the bottom, specks and scratches, "
                    "strong vignetting, 2 px blur, noise 0.04, JPEG 50"),
    "rings": Family(
        RenderSettings(look="ring", background=0.04, fog_depth_px=120.0, blur_sigma_px=1.0),
        seed=301,
        description="dark-field rings: bright rim, dark interior, a deep packing"),
    "photoelastic": Family(
        RenderSettings(look="photoelastic", background=0.04, albedo=0.6, blur_sigma_px=0.8,
                       fog_depth_px=60.0), seed=401, depth_dl=1.0,
        description="discs with random internal fringes, dark background"),
    "photoelastic_contacts": Family(
        RenderSettings(look="photoelastic", background=0.04, albedo=0.6, blur_sigma_px=0.8,
                       fog_depth_px=60.0, fringe_odd=3.0, fringe_threefold=1.5), seed=501,
        depth_dl=1.0,
        description="photoelastic discs whose fringes have no point symmetry (unbalanced and "
                    "three-point contacts)"),
}


def render_family(name: str, n_frames: int = 3, shape: tuple[int, int] | None = None,
                  first: int = 0) -> Iterator[tuple[np.ndarray, pd.DataFrame]]:
    """Frames ``first .. first + n_frames - 1`` of the family ``name``: yields (image float32
    in [0, 1], truth) per frame. A ``first`` beyond the frames a validation used gives
    packings nobody has looked at."""
    if name not in FAMILIES:
        raise KeyError(f"render_family: unknown family {name!r}; known: {sorted(FAMILIES)}")
    fam = FAMILIES[name]
    shp = shape or fam.shape
    for k in range(first, first + n_frames):
        scene = pack_spheres(shp, fam.d_small_px, fam.d_large_px,
                             fam.depth_dl * fam.d_large_px, seed=fam.seed + k)
        yield render(scene, fam.settings, seed=fam.seed + 1000 + k)
