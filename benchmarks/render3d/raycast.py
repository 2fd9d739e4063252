"""Ray casting of a sphere packing behind a window, and the camera's imaging chain.

The camera is orthographic and looks along +z through the window (z = 0), so the projected
centre of a sphere is exactly its (x, y) centre and its outline a circle of its radius.  Every
pixel is sampled on an ``ss x ss`` grid of sub-pixel rays (box filter), the first sphere each
ray meets is found with a z-buffer (real occlusion), and the hit is shaded by the ``look``:

* ``glass``: front-lit glass: ambient + Lambert diffuse + Blinn-Phong specular highlight from a
  lamp at ``lamp_angle_deg`` from the camera axis and ``lamp_azimuth_deg`` in the image
  (0 = towards +x, 90 = towards +y), plus a faint caustic (the light focused by the sphere, on
  the side away from the lamp), and a dark outline (``1 - rim_dark rho^6``: grazing rays are
  refracted away); brightness falls with the depth of the hit as
  ``exp(-z / fog_depth_px)``, so the gaps are dark and the beads behind show through dimmer;
* ``backlit``: a bright background seen through absorbing spheres,
  ``I = bg * exp(-absorb_per_px * sum of chord lengths)`` over every sphere the ray crosses
  (``absorb_per_px = inf``: opaque), so beads are dark discs on bright;
* ``lens``: backlit glass: the first sphere hit passes the backlight near its axis and
  refracts it away at its rim (a bright spot of width ``lens_spot`` r in a dark disc);
* ``ring``: dark field: a bright rim (Gaussian in rho / r about ``ring_radius``) on a dark
  interior and background, dimmed with depth like ``glass``;
* ``photoelastic``: a disc of moderate brightness carrying random fringes
  ``0.5 + 0.5 cos(2 pi N (1 - rho^2) + a cos(2 (theta - phi)) + b rho cos(theta - psi)
  + c cos(3 (theta - chi)))`` with N, a, phi, psi, chi per sphere; ``b`` and ``c`` are drawn up
  to ``fringe_odd`` and ``fringe_threefold`` (default 0). With ``b = c = 0`` the face is point
  symmetric about the centre, as a disc under one diametral pair of forces is; the odd and
  three-fold terms break that symmetry, as unbalanced or three-point contacts do.

Clutter (optional): an opaque plate ``plate_px`` high along the bottom edge, in front of the
window (it occludes beads, so the truth knows it), and ``marks`` specks and scratches.

Imaging chain, in order: illumination field (vignetting ``1 - vignetting * (rho / rho_corner)^2``
and a linear gradient along x), Gaussian blur, Gaussian noise, clipping to [0, 1], 8-bit
quantisation and JPEG compression (Pillow) at ``jpeg_quality``.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
from PIL import Image
from scipy import ndimage

from .packing import Scene

__all__ = ["RenderSettings", "render", "visible_truth", "FRONT_GAP_FRACTION", "MIN_VISIBLE",
           "MIN_VISIBLE_BEHIND", "MAX_OVERLAP"]

#: A sphere is in the front layer when its gap to the window is below this fraction of d.
FRONT_GAP_FRACTION = 0.25
#: ... and it is a bead of the truth when more than this fraction of its disc is visible.
MIN_VISIBLE = 0.5
#: Backlit discs overlapping more than this fraction of the smaller diameter are optional.
MAX_OVERLAP = 0.15
#: A sphere behind the front layer is an optional row of the truth (neither required nor a
#: false positive when found) when more than this fraction of its disc is visible; less
#: visible, it is not in the truth and a detection of it is a false positive.
MIN_VISIBLE_BEHIND = 0.25


@dataclass(frozen=True)
class RenderSettings:
    """How a scene is lit and imaged (see the module docstring); lengths in px."""

    look: str = "glass"
    lamp_angle_deg: float = 30.0
    lamp_azimuth_deg: float = 45.0
    ambient: float = 0.08
    albedo: float = 0.45
    specular: float = 0.9
    shininess: float = 40.0
    caustic: float = 0.25
    rim_dark: float = 0.6
    fog_depth_px: float = 90.0
    background: float = 0.03
    absorb_per_px: float = 0.04
    ring_radius: float = 0.85
    ring_width: float = 0.08
    fringe_orders: tuple[float, float] = (0.5, 3.0)
    fringe_odd: float = 0.0
    fringe_threefold: float = 0.0
    lens_spot: float = 0.4
    plate_px: float = 0.0
    plate_level: float = 0.55
    marks: int = 0
    vignetting: float = 0.25
    gradient: float = 0.1
    blur_sigma_px: float = 1.0
    noise_sigma: float = 0.02
    jpeg_quality: int | None = 70
    supersample: int = 2

    def replace(self, **kw: object) -> RenderSettings:
        return replace(self, **kw)  # type: ignore[arg-type]


def _zbuffer(scene: Scene, ss: int, absorb: float | None, plate_px: float = 0.0):
    """First-hit depth, sphere id, optical depth (backlit) on the sub-pixel grid; disc counts.

    Rays below ``h - 0.5 - plate_px`` hit an opaque plate in front of the window (id -2).
    """
    h, w = scene.shape
    hs, ws = h * ss, w * ss
    xs = (np.arange(ws) + 0.5) / ss - 0.5
    ys = (np.arange(hs) + 0.5) / ss - 0.5
    zbuf = np.full((hs, ws), np.inf)
    ids = np.full((hs, ws), -1, np.int32)
    tau = np.zeros((hs, ws)) if absorb is not None else None
    if plate_px > 0:
        under = ys > h - 0.5 - plate_px
        zbuf[under] = -1.0
        ids[under] = -2
    n = len(scene.radii_px)
    n_disc = np.zeros(n, np.int64)
    for i in range(n):
        xc, yc, zc = scene.centres_px[i]
        r = scene.radii_px[i]
        ix0 = max(int(np.ceil((xc - r + 0.5) * ss - 0.5)), 0)
        ix1 = min(int(np.floor((xc + r + 0.5) * ss - 0.5)) + 1, ws)
        iy0 = max(int(np.ceil((yc - r + 0.5) * ss - 0.5)), 0)
        iy1 = min(int(np.floor((yc + r + 0.5) * ss - 0.5)) + 1, hs)
        if ix0 >= ix1 or iy0 >= iy1:
            continue
        dx = xs[ix0:ix1] - xc
        dy = ys[iy0:iy1] - yc
        q = r * r - dy[:, None] ** 2 - dx[None, :] ** 2
        inside = q > 0
        n_disc[i] = int(inside.sum())
        half_chord = np.sqrt(np.where(inside, q, 0.0))
        zf = np.where(inside, zc - half_chord, np.inf)
        zp = zbuf[iy0:iy1, ix0:ix1]
        upd = zf < zp
        zp[upd] = zf[upd]
        ids[iy0:iy1, ix0:ix1][upd] = i
        if tau is not None:
            tau[iy0:iy1, ix0:ix1] += 2.0 * half_chord  # chord length, px
    return xs, ys, zbuf, ids, tau, n_disc


def visible_truth(scene: Scene, ids: np.ndarray, n_disc: np.ndarray,
                  plate_px: float = 0.0, shadows: bool = False) -> pd.DataFrame:
    """Truth table of a rendered scene (see ``MIN_VISIBLE``, ``MIN_VISIBLE_BEHIND``).

    Columns: x_px, y_px, r_px, size, z_gap_px (gap to the window), visible (fraction of the
    in-frame part of its disc that is seen), edge (disc cut by the frame border or the plate
    along the bottom edge, ``plate_px`` high), behind (not
    in the front layer: gap >= FRONT_GAP_FRACTION d; optional in scoring) and, with
    ``shadows`` (the ``backlit`` look with finite absorption: every sphere's shadow is seen,
    nothing occludes, so
    which of two overlapping discs is in front cannot be told from the image), ``overlapped``:
    the disc overlaps that of another sphere of the scene by more than ``MAX_OVERLAP`` of the
    smaller diameter (issue 11 asks for outlines overlapping by up to about 15 %; optional in
    scoring); there every sphere in the frame is a row (behind when less than half of it is
    first hit).  The required beads of the truth are the front-layer spheres (``behind`` False)
    not cut by the border (nor ``overlapped``).
    """
    h, w = scene.shape
    n_vis = np.bincount(ids[ids >= 0].ravel(), minlength=len(scene.radii_px))
    with np.errstate(invalid="ignore", divide="ignore"):
        vis = np.where(n_disc > 0, n_vis / np.maximum(n_disc, 1), 0.0)
    x, y, z = scene.centres_px.T
    r = scene.radii_px
    in_frame = (x >= -0.5) & (x <= w - 0.5) & (y >= -0.5) & (y <= h - 0.5)
    gap = z - r
    behind = gap >= FRONT_GAP_FRACTION * 2 * r
    keep = in_frame & (vis > np.where(behind, MIN_VISIBLE_BEHIND, MIN_VISIBLE))
    if shadows:
        # every sphere casts its shadow: each one in the frame is a bead of the truth (one
        # the z-buffer calls hidden is behind, optional)
        behind = behind | (vis <= MIN_VISIBLE)
        keep = in_frame
    df = pd.DataFrame({
        "x_px": x[keep], "y_px": y[keep], "r_px": r[keep], "size": scene.size[keep],
        "z_gap_px": gap[keep], "visible": vis[keep],
        "edge": ((x - r < -0.5) | (x + r > w - 0.5) | (y - r < -0.5)
                 | (y + r > h - 0.5 - plate_px))[keep],
        "behind": behind[keep],
    })
    if shadows:
        from scipy.spatial import cKDTree

        centres = np.c_[x, y]
        tree = cKDTree(centres)
        over = np.zeros(int(keep.sum()), bool)
        rk = r[keep]
        for j, (xj, yj) in enumerate(zip(x[keep], y[keep], strict=True)):
            for i in tree.query_ball_point((xj, yj), rk[j] + r.max()):
                dist = float(np.hypot(x[i] - xj, y[i] - yj))
                if dist > 1e-9 and rk[j] + r[i] - dist > MAX_OVERLAP * 2 * min(rk[j], r[i]):
                    over[j] = True
                    break
        df["overlapped"] = over
    return df.sort_values(["y_px", "x_px"]).reset_index(drop=True)


def _shade(scene: Scene, s: RenderSettings, xs: np.ndarray, ys: np.ndarray, zbuf: np.ndarray,
           ids: np.ndarray, tau: np.ndarray | None, rng: np.random.Generator) -> np.ndarray:
    hit = ids >= 0
    out = np.full(ids.shape, s.background, float)
    if s.look == "backlit":
        assert tau is not None  # the z-buffer accumulates chords for this look
        if np.isinf(s.absorb_per_px):
            return np.where(tau > 0, 0.0, s.background)
        return s.background * np.exp(-np.minimum(s.absorb_per_px * tau, 50.0))
    iy, ix = np.nonzero(hit)
    i = ids[iy, ix]
    c = scene.centres_px.astype(np.float32)[i]
    r = scene.radii_px.astype(np.float32)[i]
    zh = zbuf[iy, ix].astype(np.float32)
    nx = (xs.astype(np.float32)[ix] - c[:, 0]) / r
    ny = (ys.astype(np.float32)[iy] - c[:, 1]) / r
    nz = (zh - c[:, 2]) / r  # < 0: towards the camera
    rho = np.sqrt(np.minimum(nx * nx + ny * ny, 1.0))
    fog = np.exp(-np.minimum(zh / np.float32(s.fog_depth_px), 50.0))
    a, phi = np.radians(s.lamp_angle_deg), np.radians(s.lamp_azimuth_deg)
    lx, ly, lz = np.sin(a) * np.cos(phi), np.sin(a) * np.sin(phi), -np.cos(a)
    if s.look == "glass":
        diffuse = np.maximum(nx * lx + ny * ly + nz * lz, 0.0)
        hx, hy, hz = lx, ly, lz - 1.0
        hn = np.sqrt(hx * hx + hy * hy + hz * hz)
        ndoth = np.maximum((nx * hx + ny * hy + nz * hz) / hn, 0.0)
        spec = np.exp(s.shininess * np.log(np.maximum(ndoth, 1e-12)))
        # caustic: light focused by the sphere, about half a radius away from the lamp side
        cx, cy = -0.5 * np.sin(a) * np.cos(phi), -0.5 * np.sin(a) * np.sin(phi)
        caus = np.exp(-((nx - cx) ** 2 + (ny - cy) ** 2) / (2 * 0.12**2))
        val = s.ambient + s.albedo * diffuse + s.specular * spec + s.caustic * caus
        # glass refracts the light of grazing rays away from the camera: a dark outline
        val = val * (1.0 - s.rim_dark * rho**6)
        out[iy, ix] = s.background + (val - s.background) * fog
    elif s.look == "lens":
        # backlit glass: rays near the axis pass, the rim refracts the backlight away
        spot = np.exp(-0.5 * (rho / s.lens_spot) ** 2)
        val = s.background * (s.ambient + (1.0 - s.ambient) * spot)
        out[iy, ix] = val * (0.75 + 0.25 * fog)
    elif s.look == "ring":
        rim = np.exp(-0.5 * ((rho - s.ring_radius) / s.ring_width) ** 2)
        val = s.ambient + (1.0 - s.ambient) * rim
        out[iy, ix] = s.background + (val - s.background) * fog
    elif s.look == "photoelastic":
        n = len(scene.radii_px)
        order = rng.uniform(*s.fringe_orders, n)
        amp = rng.uniform(0.0, 3.0, n)
        ph = rng.uniform(0.0, np.pi, n)
        theta = np.arctan2(ny, nx)
        phase = 2 * np.pi * order[i] * (1 - rho * rho) + amp[i] * np.cos(2 * (theta - ph[i]))
        if s.fringe_odd > 0 or s.fringe_threefold > 0:
            # drawn after the symmetric terms, so that the default families render as before
            odd, psi = rng.uniform(0.0, s.fringe_odd, n), rng.uniform(0.0, 2 * np.pi, n)
            three, chi = rng.uniform(0.0, s.fringe_threefold, n), rng.uniform(0.0, 2 * np.pi, n)
            phase = (phase + odd[i] * rho * np.cos(theta - psi[i])
                     + three[i] * np.cos(3 * (theta - chi[i])))
        fr = 0.5 + 0.5 * np.cos(phase)
        diffuse = np.maximum(-nz, 0.0) ** 0.3
        val = (s.ambient + s.albedo * fr) * diffuse + 0.15
        out[iy, ix] = s.background + (val - s.background) * fog
    else:
        raise ValueError(f"RenderSettings.look = {s.look!r}: expected glass, backlit, lens, "
                         "ring or photoelastic")
    return out


def _marks(n: int, shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """Clutter that is not a bead: ``n`` specks (2-3 px blobs) and scratches (thin lines)."""
    h, w = shape
    acc = np.zeros((h, w))
    for k in range(n):
        amp = rng.choice([-1.0, 1.0]) * rng.uniform(0.15, 0.4)
        x0, y0 = rng.uniform(0, w - 1), rng.uniform(0, h - 1)
        if k % 2 == 0:  # a scratch: a thin straight line 20-80 px long
            length, ang = rng.uniform(20, 80), rng.uniform(0, np.pi)
            t = np.linspace(0, length, int(4 * length))
            px, py = x0 + t * np.cos(ang), y0 + t * np.sin(ang)
            amp *= 0.5
        else:  # a speck
            px, py = np.array([x0]), np.array([y0])
        ok = (px >= 0) & (px <= w - 1) & (py >= 0) & (py <= h - 1)
        spot = np.zeros((h, w))
        np.add.at(spot, (np.rint(py[ok]).astype(int), np.rint(px[ok]).astype(int)), 1.0)
        sigma = 0.7 if k % 2 == 0 else rng.uniform(1.0, 1.5)
        spot = ndimage.gaussian_filter(spot, sigma)
        if spot.max() > 0:
            acc += amp * spot / spot.max()
    return acc


def render(scene: Scene, settings: RenderSettings,
           seed: int = 0) -> tuple[np.ndarray, pd.DataFrame]:
    """Render ``scene`` with ``settings``: (grey image float32 in [0, 1], truth table).

    The truth is ``visible_truth`` (projected sphere centres, px, pixel centres at integers).
    ``seed`` drives the noise and the per-sphere textures.
    """
    s = settings
    ss = int(s.supersample)
    if ss < 1:
        raise ValueError("RenderSettings.supersample must be >= 1")
    rng = np.random.default_rng(seed)
    h, w = scene.shape
    with np.errstate(under="ignore"):
        absorb = s.absorb_per_px if s.look == "backlit" else None
        xs, ys, zbuf, ids, tau, n_disc = _zbuffer(scene, ss, absorb, s.plate_px)
        sub = _shade(scene, s, xs, ys, zbuf, ids, tau, rng)
        if s.plate_px > 0:
            # the plate: a flat grey face with a bright chamfer along its top edge
            top = h - 0.5 - s.plate_px
            face = s.plate_level + 0.35 * np.exp(-0.5 * ((ys - top - 1.5) / 1.0) ** 2)
            sub = np.where(ids == -2, face[:, None], sub)
        img = sub.reshape(h, ss, w, ss).mean(axis=(1, 3))
        if s.marks > 0:
            img = img + _marks(s.marks, (h, w), rng)
        yy, xx = np.mgrid[0:h, 0:w]
        rho2 = ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2
                                                                        + ((h - 1) / 2) ** 2)
        field = (1.0 - s.vignetting * rho2) * (1.0 + s.gradient * (xx / max(w - 1, 1) - 0.5))
        img = img * field
        if s.blur_sigma_px > 0:
            img = ndimage.gaussian_filter(img, s.blur_sigma_px, mode="nearest")
        if s.noise_sigma > 0:
            img = img + rng.normal(0.0, s.noise_sigma, img.shape)
        img = np.clip(img, 0.0, 1.0)
        if s.jpeg_quality is not None:
            u8 = np.rint(img * 255).astype(np.uint8)
            buf = io.BytesIO()
            Image.fromarray(u8).save(buf, format="JPEG", quality=int(s.jpeg_quality))
            buf.seek(0)
            img = np.asarray(Image.open(buf), dtype=np.float64) / 255.0
    # semi-transparent backlit spheres: every shadow is seen (opaque ones: only the union)
    shadows = s.look == "backlit" and bool(np.isfinite(s.absorb_per_px))
    truth = visible_truth(scene, ids, n_disc, s.plate_px, shadows=shadows)
    return img.astype(np.float32), truth
