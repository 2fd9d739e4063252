r"""The learned appearance of the beads: one mean bead image per size, stored and reloaded.

An :class:`Appearance` holds, for each size (``"S"``, ``"L"``), the robust mean image of the beads
of that size as the camera sees them (grey levels, centred on the outline centre, pixel
``(h, h)`` of a ``(2 h + 1) x (2 h + 1)`` array), the polarity of the outline (``+1``: the bead
is brighter than its surround just inside the outline, ``-1``: darker) and the radius of the
outline measured on the template (where the radial grey-level profile changes fastest).

:meth:`Appearance.kernels` turns a template into the matched filter of the paper's convolutions:
zero mean and unit norm on the disc of radius ``support_px``, sampled on the search grid of a
binned frame. Units: pixels.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..._io import atomic_path, to_jsonable
from ...errors import InputError

__all__ = ["Appearance", "choose_ring", "face_asymmetry", "load_appearance", "radial_profile",
           "support_radius_px"]

log = logging.getLogger("shearseg.detect")

SIZES = ("S", "L")


def support_radius_px(d_px: float) -> float:
    """Radius of a template's support, px: the bead plus a band for the blurred outline and the
    gap just outside it (``d / 2 + max(3, 0.15 d / 2)``)."""
    r = 0.5 * d_px
    return r + max(3.0, 0.15 * r)


def radial_profile(
    template: NDArray[np.floating], step_px: float = 0.5
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean grey level of ``template`` in rings of width ``step_px`` about its centre pixel.

    Returns ``(rho_px, value)``: ring centres (px) and mean values (NaN pixels left out).
    """
    t = np.asarray(template, float)
    h = t.shape[0] // 2
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    rho = np.hypot(yy, xx).ravel()
    v = t.ravel()
    ok = np.isfinite(v)
    idx = np.floor(rho[ok] / step_px).astype(int)
    n = np.bincount(idx)
    s = np.bincount(idx, weights=v[ok])
    with np.errstate(invalid="ignore", divide="ignore"):
        prof = s / n
    centres = (np.arange(n.size, dtype=np.float64) + 0.5) * step_px
    return centres, np.asarray(prof, np.float64)


def outline_radius_px(template: NDArray[np.floating], r_px: float, polarity: int = 1) -> float:
    """Radius (px) of the template's outline: where its radial profile falls fastest (rises,
    for ``polarity = -1``), weighted towards ``r_px`` (a Gaussian of width ``0.25 r_px``) so
    that the neighbours' outlines beyond it do not count."""
    rho, prof = radial_profile(template, 0.5)
    ok = np.isfinite(prof)
    rho, prof = rho[ok], prof[ok]
    if rho.size < 5:
        return r_px
    k = np.array([0.25, 0.5, 0.25])  # smoothed over 1.5 px: pixel noise does not pick the edge
    sp = np.convolve(np.pad(prof, 1, mode="edge"), k, mode="valid")
    fall = -polarity * np.gradient(sp, rho) * np.exp(-0.5 * ((rho - r_px) / (0.25 * r_px)) ** 2)
    i = int(np.argmax(fall))
    r = float(rho[i])
    if 0 < i < rho.size - 1 and fall[i] > 0:
        a, b, c = fall[i - 1:i + 2]
        den = a - 2 * b + c
        if den < 0:
            r += 0.5 * (a - c) / den * (rho[1] - rho[0])
    return r


def edge_sigma_px(template: NDArray[np.floating], r_px: float, polarity: int = 1) -> float:
    """Blur of the template's outline, px: the width of the Gaussian-blurred step that has its
    height (inside at ``0.7 r``, outside at ``1.15 r``) and its steepest slope."""
    rho, prof = radial_profile(template, 0.5)
    ok = np.isfinite(prof)
    rho, prof = rho[ok], prof[ok]
    if rho.size < 5:
        return 0.5
    inside = float(np.interp(0.7 * r_px, rho, prof))
    outside = float(np.interp(1.15 * r_px, rho, prof))
    k = np.array([0.25, 0.5, 0.25])
    sp = np.convolve(np.pad(prof, 1, mode="edge"), k, mode="valid")
    win = (rho > 0.7 * r_px) & (rho < 1.15 * r_px)
    slope = float(np.max(-polarity * np.gradient(sp, rho)[win])) if win.any() else 0.0
    step = polarity * (inside - outside)
    if slope <= 0 or step <= 0:
        return 0.5
    return float(np.clip(step / (slope * math.sqrt(2 * math.pi)), 0.5, 0.2 * r_px))


@dataclass(frozen=True, eq=False)
class Appearance:
    """The appearance of the beads of each size, learned from the movie (or given).

    Attributes
    ----------
    d_small_px, d_large_px : float
        Bead diameters the templates were learned for, px.
    templates : dict
        ``{"S": T_S, "L": T_L}``: mean bead images (float32 grey levels, centred on the outline
        centre at the middle pixel; NaN where no bead contributed).
    polarity : dict
        ``{"S": +1 or -1, ...}``: +1 where the bead is brighter than its surround just inside
        its outline.
    r_fit_px : dict
        Outline radius of each template, px (where its radial profile changes fastest).
    edge_sigma_px : dict, optional
        Blur of each template's outline, px (:func:`edge_sigma_px`, for information: the
        shading of a sphere's face counts as blur too). None: not measured.
    ring_sigma_px : dict, optional
        Width of the ring on which the detector refines the centres of each size, px, where
        the learning chose one wider than the detector's ``sigma_px`` (see
        :func:`choose_ring`). None: the detector's.
    n_beads : dict
        Beads averaged into each template.
    method : str
        ``"learned"`` (from the movie), ``"disc"`` (the analytic bright disc) or ``"scaled"``
        for a size none of whose beads was found (its template is the other size's, rescaled).
    source : str
        What the templates were learned from.
    centred_on : dict, optional
        How each template's centre was found: ``"symmetry"`` (its point of symmetry),
        ``"outline"`` (its outline along rays), ``"outline, scale match"`` (then moved by the
        offset common to both sizes), ``"silhouette"`` (where the beads' patches stop agreeing)
        or ``"rescaled"``. None: not recorded.
    align_radius_px : dict, optional
        Radius within which the detector aligns the beads of a size to its template, px, where
        the learning found the beads' silhouette inside the given outline (the pixels beyond
        it are the neighbours' and the gaps', which differ from bead to bead). Sizes not
        listed, or None: the given radius.
    """

    d_small_px: float
    d_large_px: float
    templates: dict[str, NDArray[np.float32]]
    polarity: dict[str, int]
    r_fit_px: dict[str, float]
    n_beads: dict[str, int]
    method: dict[str, str]
    source: str = ""
    edge_sigma_px: dict[str, float] | None = None
    ring_sigma_px: dict[str, float] | None = None
    centred_on: dict[str, str] | None = None
    align_radius_px: dict[str, float] | None = None

    @property
    def digest(self) -> str:
        """A short hash of the templates (identifies an appearance in metadata and caches)."""
        h = hashlib.sha1()
        for s in SIZES:
            h.update(np.ascontiguousarray(self.templates[s], np.float32).tobytes())
            h.update(str(self.polarity[s]).encode())
        if self.align_radius_px:  # (appearances without one keep the digest they had)
            h.update(json.dumps(sorted(self.align_radius_px.items())).encode())
        return h.hexdigest()[:12]

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Appearance) and other.digest == self.digest

    def __hash__(self) -> int:
        return hash(self.digest)

    def __repr__(self) -> str:
        return (f"Appearance(d_small_px={self.d_small_px!r}, d_large_px={self.d_large_px!r}, "
                f"digest={self.digest!r})")

    def diameter_ratio(self, label: str) -> float:
        """Outline diameter measured on the template over the given diameter."""
        d = self.d_small_px if label == "S" else self.d_large_px
        return 2.0 * self.r_fit_px[label] / d

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready metadata (no images)."""
        return to_jsonable({
            "d_small_px": self.d_small_px, "d_large_px": self.d_large_px,
            "polarity": dict(self.polarity), "r_fit_px": dict(self.r_fit_px),
            "n_beads": dict(self.n_beads), "method": dict(self.method),
            "edge_sigma_px": None if self.edge_sigma_px is None else dict(self.edge_sigma_px),
            "ring_sigma_px": None if self.ring_sigma_px is None else dict(self.ring_sigma_px),
            "centred_on": None if self.centred_on is None else dict(self.centred_on),
            "align_radius_px": (None if self.align_radius_px is None
                                else dict(self.align_radius_px)),
            "source": self.source, "digest": self.digest,
            "template_shape": {s: list(self.templates[s].shape) for s in SIZES},
        })

    def report(self) -> str:
        """A readable summary."""
        lines = [f"Appearance of the beads ({self.source or 'given'}, digest {self.digest})"]
        for s in SIZES:
            d = self.d_small_px if s == "S" else self.d_large_px
            look = "brighter" if self.polarity[s] > 0 else "darker"
            lines.append(
                f"  {s}: d = {d:g} px, outline at d = {2 * self.r_fit_px[s]:.1f} px, {look} "
                f"than the surround, {self.n_beads[s]} beads averaged ({self.method[s]}"
                + (", " + _CENTRED.get(self.centred_on[s], self.centred_on[s])
                   if self.centred_on else "") + ")")
        return "\n".join(lines)

    # -- kernels ------------------------------------------------------------------------------

    def kernel(self, label: str, binning: int = 1) -> tuple[NDArray[np.float64], float]:
        """Matched filter of size ``label`` on a grid ``binning`` times coarser than the frame.

        The template is averaged over ``binning x binning`` px blocks centred on each grid
        offset (bilinear samples), restricted to the disc of radius
        :func:`support_radius_px` ``/ binning``, made zero-mean and of unit Euclidean norm
        there (zero outside it).

        Returns
        -------
        kernel : ndarray, shape (2 h + 1, 2 h + 1)
        gain : float
            Correlation of the kernel with the (binned) template itself: the response to the
            mean bead, grey levels.
        """
        t = np.asarray(self.templates[label], float)
        d = self.d_small_px if label == "S" else self.d_large_px
        fill = _outside_level(t, 0.5 * d)
        t = np.where(np.isfinite(t), t, fill)
        h = t.shape[0] // 2
        b = int(binning)
        rs = support_radius_px(d) / b
        hb = int(math.ceil(rs))
        off = np.arange(-hb, hb + 1, dtype=float) * b
        sub = np.arange(b) - 0.5 * (b - 1)
        acc = np.zeros((off.size, off.size))
        for sy in sub:
            for sx in sub:
                acc += _bilinear(t, h + off[:, None] + sy, h + off[None, :] + sx, fill)
        acc /= b * b
        yy, xx = np.mgrid[-hb:hb + 1, -hb:hb + 1]
        support = np.hypot(yy, xx) <= rs
        k = np.where(support, acc - acc[support].mean(), 0.0)
        norm = float(np.sqrt((k**2).sum()))
        if norm == 0.0:
            raise InputError(f"appearance: the template of size {label} is flat")
        return k / norm, norm

    # -- files --------------------------------------------------------------------------------

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the templates and their metadata to ``path`` (``.npz``)."""
        path = Path(path)
        meta = {**self.to_dict(), "format": "shearseg-appearance-1"}
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            arrays: dict[str, Any] = {f"template_{s}": self.templates[s] for s in SIZES}
            arrays["meta"] = np.array(json.dumps(meta, sort_keys=True))
            np.savez_compressed(fh, **arrays)
        return path


#: How :meth:`Appearance.report` says how a template was centred.
_CENTRED = {"symmetry": "centred on its point of symmetry", "outline": "centred on its outline",
            "outline, scale match": "centred on its outline and the scale match",
            "silhouette": "centred on its silhouette", "rescaled": "the other size's rescaled"}


def _outside_level(t: NDArray[np.float64], r_px: float) -> float:
    """Median of the finite template values outside the outline (the surround)."""
    h = t.shape[0] // 2
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    out = (np.hypot(yy, xx) > r_px + 1.0) & np.isfinite(t)
    if not out.any():
        out = np.isfinite(t)
    return float(np.median(t[out])) if out.any() else 0.0


def _bilinear(t: NDArray[np.float64], y: NDArray[np.float64], x: NDArray[np.float64],
              fill: float) -> NDArray[np.float64]:
    """Bilinear samples of ``t`` at ``(y, x)`` (broadcast), ``fill`` outside."""
    y, x = np.broadcast_arrays(y, x)
    y0 = np.floor(y).astype(int)
    x0 = np.floor(x).astype(int)
    fy, fx = y - y0, x - x0
    n = t.shape[0]

    def at(i: NDArray[np.int64], j: NDArray[np.int64]) -> NDArray[np.float64]:
        ok = (i >= 0) & (i < n) & (j >= 0) & (j < n)
        return np.where(ok, t[np.clip(i, 0, n - 1), np.clip(j, 0, n - 1)], fill)

    return ((1 - fy) * (1 - fx) * at(y0, x0) + (1 - fy) * fx * at(y0, x0 + 1)
            + fy * (1 - fx) * at(y0 + 1, x0) + fy * fx * at(y0 + 1, x0 + 1))


def load_appearance(path: str | os.PathLike[str]) -> Appearance:
    """Read templates written by :meth:`Appearance.save`.

    Raises
    ------
    InputError
        The file is missing, not an ``.npz`` of templates, or lacks a size.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: templates file not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            templates = {s: np.asarray(z[f"template_{s}"], np.float32) for s in SIZES}
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"{path}: not a templates file written by shearseg ({exc})") from exc
    if meta.get("format") != "shearseg-appearance-1":
        raise InputError(f"{path}: unknown templates format {meta.get('format')!r}")
    for s in SIZES:
        t = templates[s]
        if t.ndim != 2 or t.shape[0] != t.shape[1] or t.shape[0] % 2 == 0:
            raise InputError(f"{path}: template_{s} must be a square image of odd side")
    return Appearance(
        d_small_px=float(meta["d_small_px"]), d_large_px=float(meta["d_large_px"]),
        templates=templates, polarity={s: int(meta["polarity"][s]) for s in SIZES},
        r_fit_px={s: float(meta["r_fit_px"][s]) for s in SIZES},
        n_beads={s: int(meta["n_beads"][s]) for s in SIZES},
        method={s: str(meta["method"][s]) for s in SIZES}, source=str(meta.get("source", "")),
        edge_sigma_px=(None if meta.get("edge_sigma_px") is None
                       else {s: float(meta["edge_sigma_px"][s]) for s in SIZES}),
        ring_sigma_px=(None if meta.get("ring_sigma_px") is None
                       else {str(k): float(v) for k, v in meta["ring_sigma_px"].items()}),
        centred_on=(None if meta.get("centred_on") is None
                    else {s: str(meta["centred_on"][s]) for s in SIZES}),
        align_radius_px=(None if meta.get("align_radius_px") is None
                         else {str(k): float(v) for k, v in meta["align_radius_px"].items()}),
    )


#: The refinement ring is widened to this many times the learned blur of the outline ...
_RING_BLUR = 1.5
#: ... where the learned outline is more than this fraction off the given radius ...
_RING_OFF = 0.04
#: ... and the template's face is this symmetric (:func:`face_asymmetry`).
_RING_ASYM = 0.05


def choose_ring(app: Appearance, sigma_px: float) -> Appearance:
    """A wider refinement ring for the sizes that need it and are not biased by it.

    Where the learned outline is more than ``_RING_OFF`` off the given radius, the detector's
    narrow ring at that radius samples only the outer skirt of the edge, where touching
    neighbours and compression blocks dominate (the real hydrogel frames: x/y scatter
    1.09/0.51 px at 0.6 px width, 0.63/0.40 px at 3 px). A ring ``_RING_BLUR`` times as wide
    as the learned blur of the outline is then chosen, unless the template's face is lit from
    one side (:func:`face_asymmetry` above ``_RING_ASYM``): a wide ring sees that shading and
    follows it (the inverted synthetic movie: 0.86 px towards the lamp), a narrow one does
    not.
    """
    if not app.edge_sigma_px:
        return app
    ring: dict[str, float] = {}
    for s in SIZES:
        wide = _RING_BLUR * float(app.edge_sigma_px[s])
        r = 0.5 * (app.d_small_px if s == "S" else app.d_large_px)
        if app.method[s] != "learned" or abs(app.diameter_ratio(s) - 1) <= _RING_OFF \
                or wide <= sigma_px:
            continue
        asym = face_asymmetry(app.templates[s], r)
        log.info("learn_appearance: size %s, face asymmetry %.3f", s, asym)
        if asym <= _RING_ASYM:
            ring[s] = wide
    return dataclasses.replace(app, ring_sigma_px=ring) if ring else app


def face_asymmetry(template: NDArray[np.floating], r_px: float) -> float:
    """First angular harmonic of a template's face (``0.2 r < rho < 0.8 r``) over its contrast
    (face centre against the surround): about 0 for a bead lit from behind or head-on, 0.1-0.2
    for a sphere lit from one side."""
    t = np.asarray(template, float)
    h = t.shape[0] // 2
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    rho = np.hypot(yy, xx)
    face = (rho > 0.2 * r_px) & (rho < 0.8 * r_px) & np.isfinite(t)
    out = (rho > r_px + 1) & np.isfinite(t)
    core = (rho < 0.5 * r_px) & np.isfinite(t)
    if not (face.any() and out.any() and core.any()):
        return math.inf
    contrast = abs(float(np.median(t[core]) - np.median(t[out])))
    v = t[face] - t[face].mean()
    return float(abs((v * np.exp(1j * np.arctan2(yy[face], xx[face]))).mean())
                 / max(contrast, 1e-12))
