r"""Two-size particle detection: matched filtering, screening and sub-pixel refinement.

The paper finds "the center of each particle by convolution with a circular kernel chosen to match
either :math:`d_S` or :math:`d_L`", twice, "and then screen[s] for mis-detections and
double-detections". This module does exactly that, in pixels:

1. **Matched filter.** Each frame is correlated (FFT, precomputed kernel spectra for the frame
   shape) with one circular *edge* kernel per diameter,

   .. math:: K_d(\rho) \propto \frac{r - \rho}{\sigma}\, e^{-(\rho - r)^2 / 2\sigma^2},
             \qquad r = d/2,

   made zero-mean and of unit norm on the band :math:`|\rho - r| \le 4\sigma`. It is positive
   just inside the rim and negative just outside, so it responds to a bright disc of diameter
   ``d`` on a darker surround and not to uniform brightness. Because it looks at the rim and not at
   the face, the off-centre specular highlight and the shading of a sphere do not pull the peak
   (a ring centred on the true rim is a maximum for any distribution of rim contrast). Outside
   the frame the image is padded with its dark gap level, so beads touching an edge keep a rim.
   By default (``binning=2`` for beads of 16 px and more) this search runs on the frame averaged
   over 2 x 2 px blocks, with kernels for ``d / 2``: four times fewer pixels to transform and
   scan. Everything after the search uses the full-resolution frame.
2. **Peaks.** Local maxima of each response above ``min_contrast`` (in units of the response to
   an ideal unit-contrast bead), at the nearest frame pixel; greedy non-maximum suppression at
   ``nms_factor * d`` per size, so touching beads (centres ``d`` apart) are both kept and one
   bead never yields two peaks.
3. **Screening.** Each candidate is scored by the normalised matched-filter peak: the geometric
   mean of the Pearson correlations (each in [-1, 1], negative ones counted as 0) of the image
   patch with the ring kernel and with a face-versus-surround template. Candidates below
   ``min_score`` are dropped. Large beads are accepted first; a small candidate whose centre lies
   inside an accepted large bead (a highlight or a part of its face) is rejected. With a
   learned appearance, a detection whose face (the disc within 0.8 of its radius) matches the
   template's face far worse than the other detections of its size in the frame do is no bead
   (:attr:`Detector.learning`). Where, on the contrary, the faces of a size's candidates in a
   frame differ from bead to bead (their correlation with the template's face at a median
   below 0.8: photoelastic fringes, which follow each bead's contact forces, or a texture), the
   face is no signature of the bead and its outline is: that size is scored again with the
   face of the template and of each patch replaced by its mean grey level (the outline, the
   surround and the face's mean brightness are compared, the pattern inside is not). Where both
   sizes are so scored, a small detection at a large one's centre is its fringes, and one off
   its centre that scores clearly better makes it a cluster of small beads
   (:meth:`Detector._compete`). A size so scored takes the response's weaker peaks (above 0)
   as candidates too (a bead's fringes correlate with the mean bead's by chance), and where
   both sizes are, a candidate below ``min_score`` (but at least 0.3 of it) whose outline
   runs all round it and which overlaps no bead found more than front-layer beads do is a
   bead: a front bead ringed by neighbours has no dark surround to score
   (:meth:`Detector._add_outlined`).
4. **Sub-pixel centre.** A three-point Gaussian (log-parabola) fit to the response along x and
   y around the peak, then Newton steps on the continuous ring kernel in the full-resolution
   frame until a step is shorter than 0.02 px (``_detect_kernels``: exact gradient and Hessian,
   tabulated on a 0.1 px grid of sub-pixel shifts). Like the response, this looks at the rim
   only, so it carries no lighting bias.

Pixel convention (scikit-image/trackpy): the centre of the top-left pixel is ``(0, 0)``; ``x_px``
grows to the right along columns, ``y_px`` downwards along rows. Input units are pixels and
frames.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import pandas as pd
import scipy.fft as sfft
from numpy.typing import ArrayLike, NDArray

from ...errors import InputError, check_positive
from ._align_kernels import (
    AlignTable,
    align_centres,
    align_centres_cut,
    align_covered,
    align_table,
)
from ._common import (
    _ALIGN_CUT_FINAL_KW,
    _ALIGN_FINAL_KW,
    _ALIGN_KW,
    _ALIGN_REACH,
    _ALIGN_REACH_LEARNING,
    _grid_peaks_px,
    _refine,
)
from ._frame_kernels import bin_mean, bin_mean_into
from ._kernels import (
    WeightTable,
    compact_weight_table,
    greedy_nms,
    local_maxima,
    patch_ncc,
    refine_table_steps,
)
from .cell import PackingBounds, inside_packing, packing_bounds
from .circles import _smoothed
from .faces import (
    _GRID_STEP,
    _covered_score,
    _face_radius,
    _face_taps,
    _flat_face_ncc,
    _flat_taps,
    _lit_round_rim,
    _ring_table,
    _rotational_mean,
)
from .fringed import (
    _DIM,
    _OUTLINED_SCORE,
    _ROUND_SAMPLES,
    _TEXTURED_MIN_CONTRAST,
    FringedPath,
)
from .screening import Screening, _not_ringed
from .templates import Appearance

#: Smallest score of a size whose template was rescaled from the other's (never seen).
_SCALED_MIN_SCORE = 0.5
#: Smallest correlation with the learned template of a detection (a bead correlates at 0.9 or
#: more with the mean bead of its size; a small bead's patch with the large template, ~0.3).
_LEARNED_MIN_SCORE = 0.5

#: Dark beads (backlight: the shadows multiply) scoring at least this fraction of the smallest
#: score are scored again on their taps that no large bead accepted covers (backlit, 6 frames:
#: the 2 small beads missed at 0.489 and 0.498 found, precision 1.000. 0.9, ~1 ms a frame,
#: missed a small bead at 0.45 between three large ones and a small one on render3d's
#: packing k20, 0.78 on its uncovered taps; 0.8 finds it, about 5 ms a frame. 0.8 missed one
#: at 0.39, overlapped by two large beads, on the held-out packing k90; 0.75 finds it, and
#: scores the same elsewhere: backlit 2/3/6 frames, k70, k80, k100, backlit_glass k0/k10/k80/
#: k100, hydrogel).
_COVERED_RESCORE = 0.75
#: The Newton refinement of a centre stops after a step shorter than this, px.
_REFINE_TOL_PX = 0.02
#: Template pixels the alignment uses (the steepest): 200 or 120 cost backlit beads 0.73 and
#: 0.94 px RMS against 0.33 px with 400.
_ALIGN_SAMPLES = 400

__all__ = ["FEATURE_COLUMNS", "Detector", "ring_kernel"]

log = logging.getLogger("shearseg.detect")

#: Columns of a features table, in order (see docs/architecture.md, "Table schemas").
FEATURE_COLUMNS = ("frame", "x_px", "y_px", "size", "score", "r_px")


# --- the kernel --------------------------------------------------------------------------------


def ring_kernel(d_px: float, sigma_px: float, supersample: int = 4) -> NDArray[np.float64]:
    r"""The circular edge kernel matched to beads of diameter ``d_px``.

    Parameters
    ----------
    d_px : float
        Bead diameter, px.
    sigma_px : float
        Width of the rim band, px (about the blur of a bead edge).
    supersample : int
        Sub-samples per pixel and axis used to average the kernel over each pixel.

    Returns
    -------
    ndarray, shape (2 h + 1, 2 h + 1)
        Kernel centred on the middle pixel, zero mean and unit Euclidean norm on the disc of radius
        ``d_px / 2 + 4 sigma_px`` (zero outside it); ``h = ceil(d_px / 2 + 4 sigma_px)``.

    Examples
    --------
    >>> k = ring_kernel(30.0, 1.5)
    >>> k.shape, round(float(k.sum()), 12), round(float((k**2).sum()), 12)
    ((43, 43), 0.0, 1.0)
    >>> bool(k[21, 21 + 14] > 0 > k[21, 21 + 16])   # positive inside the rim, negative outside
    True
    """
    r = 0.5 * d_px
    rmax = r + 4.0 * sigma_px
    h = int(math.ceil(rmax))
    s = supersample
    sub = (np.arange(s) + 0.5) / s - 0.5
    ax = (np.arange(-h, h + 1)[:, None] + sub[None, :]).ravel()
    rho = np.hypot(ax[:, None], ax[None, :])
    u = (rho - r) / sigma_px
    k = -u * np.exp(-0.5 * np.minimum(u * u, 200.0))  # (no underflow far from the rim)
    k = k.reshape(2 * h + 1, s, 2 * h + 1, s).mean(axis=(1, 3))
    centre = np.hypot(*np.meshgrid(np.arange(-h, h + 1), np.arange(-h, h + 1), indexing="ij"))
    support = np.abs(centre - r) <= 4.0 * sigma_px
    k = np.where(support, k - k[support].mean(), 0.0)
    return k / np.sqrt((k**2).sum())


def _disc(d_px: float, h: int, supersample: int = 4) -> NDArray[np.float64]:
    """Unit-contrast disc of diameter ``d_px`` (pixel-averaged) on a (2h+1)^2 grid."""
    s = supersample
    sub = (np.arange(s) + 0.5) / s - 0.5
    ax = (np.arange(-h, h + 1)[:, None] + sub[None, :]).ravel()
    inside = np.hypot(ax[:, None], ax[None, :]) <= 0.5 * d_px
    return inside.reshape(2 * h + 1, s, 2 * h + 1, s).mean(axis=(1, 3))


def _disc_template(d_px: float, sigma_px: float) -> NDArray[np.float64]:
    """Face-versus-surround template: +1 on the face (rho < r - 1), -1 on the band just outside
    the rim (r + 0.5 < rho < r + 4 sigma), each part normalised to unit total weight."""
    r = 0.5 * d_px
    outer = r + max(4.0 * sigma_px, 1.5)
    h = int(math.ceil(outer))
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    rho = np.hypot(yy, xx)
    face = rho < r - 1.0
    ring = (rho > r + 0.5) & (rho < outer)
    return face / face.sum() - ring / ring.sum()


# --- the detector ------------------------------------------------------------------------------


@dataclass
class _SizeFilter:
    label: str
    d_px: float
    spectrum: NDArray[Any]  # of the search kernel (real for a symmetric one), search grid
    ideal: float  # response of the search kernel to an ideal unit-contrast bead
    dy: NDArray[np.int64]
    dx: NDArray[np.int64]
    kval: NDArray[np.float64]
    disc_dy: NDArray[np.int64]
    disc_dx: NDArray[np.int64]
    disc_val: NDArray[np.float64]
    table: WeightTable  # the Newton step's weights
    polarity: int  # +1: brighter than the surround inside the outline (refined on img), -1
    scaled: bool = False  # the template is the other size's, rescaled (never seen)
    learned: bool = False  # scored by the learned template alone
    align: AlignTable | None = None  # the learned template's alignment (refine "template")
    face: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]] | None = None
    # the score's taps with the face flattened, and which taps are the face (_flat_face_ncc)
    flat: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64],
                NDArray[np.bool_]] | None = None
    # the alignment to the template's rotational mean, and its score's taps (_align_outline)
    align_round: AlignTable | None = None
    flat_round: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64],
                      NDArray[np.bool_]] | None = None


class Detector(Screening, FringedPath):
    """Matched-filter detector of beads of two diameters in frames of one shape.

    Build it once per frame shape (the kernel spectra are precomputed) and call :meth:`detect` on
    each frame. It is picklable, so it can be shipped to Dask workers.

    Parameters
    ----------
    d_small_px, d_large_px : float
        Diameters of the small and large beads, px (``d_small_px < d_large_px``).
    shape : (int, int)
        Frame shape ``(rows, cols)``, px.
    sigma_px : float, optional
        Width of the rim band of the kernels, px (default 0.5: narrower bands see less of the
        shaded face and of the neighbours' rims, hence less lighting bias).
    min_score : float
        Smallest accepted normalised matched-filter peak (in [0, 1]; default 0.25).
    min_contrast : float, optional
        Candidates are local maxima whose response exceeds this fraction of the response to an
        ideal bead: of unit contrast (frames are in [0, 1]; default 0.05) for the analytic
        kernels, the mean bead of the learned ``appearance`` (default 0.2) otherwise.
    nms_factor : float
        Two detections of one size are never closer than ``nms_factor * d``, px.
    inside_factor : float
        A small candidate whose centre is closer than ``inside_factor * d_large_px / 2`` to an
        accepted large bead is rejected.
    refine : {"auto", "template", "ring", "peak"}
        Sub-pixel refinement. ``"template"``: each bead is aligned to its size's learned
        template (Lucas-Kanade: the whole mean bead, highlight and shading included, is matched
        to sub-pixel accuracy; :mod:`~shearseg.imaging.detect._align_kernels`), so the centre is
        the template's outline centre whatever the lighting; beads too close to the frame edge
        for the template fall back to the ring. ``"ring"``: Newton steps on the ring of the
        given radius. ``"peak"``: only the three-point fit of the response (faster; about 0.05
        px worse at ``binning=1``, and ``binning`` times coarser otherwise). ``"auto"``
        (default): ``"template"`` with a learned ``appearance``, else ``"ring"``.
    refine_steps : int
        Most Newton steps on the full-resolution frame, each from the weights tabulated at the
        nearest 0.1 px shift; a centre stops after a step shorter than 0.02 px (most take two
        or three steps; default at most 4).
    binning : int, optional
        The matched filter and the search for candidates run on the frame averaged over blocks
        of ``binning x binning`` px (the *search grid*), with kernels for ``d / binning``:
        ``binning**2`` times fewer pixels to transform and scan. Candidates are then screened,
        scored and refined on the full-resolution frame, so the centres are as accurate
        (docs/detection.md compares both). Default 2 when the small beads are at least 16 px
        across, else 1 (full resolution); the small beads must be at least 4 px across on the
        search grid.
    appearance : Appearance, optional
        The learned look of the beads (:func:`~shearseg.imaging.detect.learn_appearance`): its
        zero-mean, normalised templates are the matched filters and the face templates of the
        score, and each size is refined on the outline with the template's polarity and
        outline radius. By default (None) the analytic kernels for bright discs on a dark gap
        are used (what :mod:`shearseg.imaging.synth` renders); :func:`detect_frames` learns the
        appearance from the movie first.

    Examples
    --------
    >>> import numpy as np
    >>> yy, xx = np.mgrid[0:120, 0:200]
    >>> frame = np.zeros((120, 200), np.float32)
    >>> frame[np.hypot(xx - 50.3, yy - 60.0) < 15] = 0.8     # a small bead (d = 30 px)
    >>> frame[np.hypot(xx - 130.0, yy - 58.6) < 30] = 0.8    # a large bead (d = 60 px)
    >>> det = Detector(d_small_px=30, d_large_px=60, shape=frame.shape)
    >>> f = det.detect(frame, frame_number=7)
    >>> f[["frame", "size"]].to_dict("list")
    {'frame': [7, 7], 'size': ['L', 'S']}
    >>> bool(np.all(np.hypot(f.x_px - [130.0, 50.3], f.y_px - [58.6, 60.0]) < 0.2))  # px
    True
    """

    #: True while the appearance is being learned (:func:`learn_appearance` sets it on its
    #: detectors): then the rules that need the final templates are off, since against a
    #: template not yet right they keep what looks like that template:
    #:
    #: * screening by the face: where the faces of a size's detections in a frame match its
    #:   template's face (the disc within 0.8 of the radius, which no neighbour covers), one
    #:   whose face matches far worse than the others' (below 0.85, or 6 robust deviations
    #:   below their median) is dropped: the gap between beads and overlapping shadows match
    #:   a template by the rims around them, not by their face. Not applied where the faces
    #:   differ from bead to bead (fringes, texture: median below 0.8);
    #: * pairs: two better-scoring small detections inside a large one make it a pair of small
    #:   beads only if they are at least ``0.85 d_S`` apart (outlines overlapping by at most
    #:   15 % of d); closer, they are the texture of one large bead (the lobes of a fringe);
    #: * the alignment may move a centre up to 0.15 d from its peak (0.1 d while learning).
    learning: bool = False

    def __init__(
        self,
        d_small_px: float,
        d_large_px: float,
        shape: tuple[int, int],
        *,
        sigma_px: float | None = None,
        min_score: float = 0.25,
        min_contrast: float | None = None,
        nms_factor: float = 0.6,
        inside_factor: float = 1.0,
        refine: Literal["auto", "template", "ring", "peak"] = "auto",
        refine_steps: int = 4,
        binning: int | None = None,
        appearance: Appearance | None = None,
    ) -> None:
        d_s = check_positive("d_small_px", d_small_px)
        d_l = check_positive("d_large_px", d_large_px)
        if not d_s < d_l:
            raise InputError(
                f"d_small_px = {d_s:g} and d_large_px = {d_l:g}: the small diameter must be "
                "smaller than the large one (px)"
            )
        if d_s < 4:
            raise InputError(f"d_small_px = {d_s:g}: beads must be at least 4 px across "
                             "(the diameters are in px, not mm)")
        try:
            rows, cols = (int(v) for v in shape)
        except (TypeError, ValueError) as exc:
            raise InputError(f"shape = {shape!r}: expected (rows, cols) in px") from exc
        if rows < 1 or cols < 1:
            raise InputError(f"shape = {shape!r}: expected positive (rows, cols) in px")
        if d_l > min(rows, cols):
            raise InputError(
                f"d_large_px = {d_l:g} does not fit the frame of {rows} x {cols} px "
                "(rows x cols): the large diameter must not exceed the smaller frame side"
            )
        self.d_small_px = d_s
        self.d_large_px = d_l
        self.shape = (rows, cols)
        self.sigma_px = (
            0.5 if sigma_px is None else check_positive("sigma_px", sigma_px)
        )
        self.min_score = float(min_score)
        if appearance is not None:
            if not isinstance(appearance, Appearance):
                raise InputError(f"appearance = {appearance!r}: expected an Appearance "
                                 "(learn_appearance or load_appearance) or None")
            if (abs(appearance.d_small_px - d_s) > 1e-6 * d_s
                    or abs(appearance.d_large_px - d_l) > 1e-6 * d_l):
                raise InputError(
                    f"appearance: learned for d_small_px = {appearance.d_small_px:g}, "
                    f"d_large_px = {appearance.d_large_px:g}, not {d_s:g} and {d_l:g} px")
        self.appearance = appearance
        if min_contrast is None:
            min_contrast = 0.05 if appearance is None else 0.2
        self.min_contrast = check_positive("min_contrast", min_contrast)
        self.nms_factor = check_positive("nms_factor", nms_factor)
        self.inside_factor = check_positive("inside_factor", inside_factor)
        if refine not in ("auto", "template", "ring", "peak"):
            raise InputError(f"refine = {refine!r}: expected 'auto', 'template', 'ring' or "
                             "'peak'")
        self.refine = refine
        if binning is None:
            binning = 2 if d_s >= 16 else 1
        if isinstance(binning, bool) or not isinstance(binning, int | np.integer) \
                or binning < 1:
            raise InputError(f"binning = {binning!r}: expected an integer >= 1")
        if d_s / binning < 4:
            raise InputError(
                f"binning = {binning}: the small beads ({d_s:g} px) would be "
                f"{d_s / binning:g} px across on the search grid; at least 4 px are needed"
            )
        if rows < binning or cols < binning:
            raise InputError(f"binning = {binning}: larger than the frame {rows} x {cols} px")
        self.binning = int(binning)
        if isinstance(refine_steps, bool) or not isinstance(refine_steps, int | np.integer) \
                or refine_steps < 1:
            raise InputError(f"refine_steps = {refine_steps!r}: expected an integer >= 1")
        self.refine_steps = int(refine_steps)
        self._build()

    # Pickling: send parameters only; workers rebuild the spectra (cheap) instead of shipping MBs.
    def __getstate__(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self._params()}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._build()

    @staticmethod
    def _params() -> tuple[str, ...]:
        return ("d_small_px", "d_large_px", "shape", "sigma_px", "min_score", "min_contrast",
                "nms_factor", "inside_factor", "refine", "refine_steps", "binning", "appearance")

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={getattr(self, k)!r}" for k in self._params())
        return f"Detector({args})"

    def _build(self) -> None:
        b = self.binning
        # width of the continuous ring used for refinement: the kernel's band, pixel-averaged
        self._sigma_k = math.sqrt(self.sigma_px**2 + 1.0 / 12.0)
        diam = {"S": self.d_small_px, "L": self.d_large_px}
        app = self.appearance
        self._dark = app is not None and app.polarity["S"] < 0 and app.polarity["L"] < 0
        # bright faces in dark rims with light round them: the gaps between beads look alike
        self._lit_round = (app is not None and app.method["S"] == "learned"
                           and _lit_round_rim(app.templates["S"], 0.5 * self.d_small_px))
        # the centres are refined on the ring of the given radius: on a bead symmetric about
        # its outline its maximum is the centre even where the radius is a little off, and the
        # radius measured on a template depends on how the rim looks (a dark rim line, limb
        # darkening), not only on where the outline is
        r_ref = {s: 0.5 * d for s, d in diam.items()}
        kernels = {s: ring_kernel(2 * r_ref[s], self.sigma_px) for s in diam}
        gain: dict[str, float] = {}
        if app is None:
            search = kernels if b == 1 else {s: ring_kernel(d / b, self.sigma_px)
                                             for s, d in diam.items()}
        else:
            search = {}
            for s in diam:
                search[s], gain[s] = app.kernel(s, b)
        # the search grid: whole blocks of b x b px (a last partial row/column of blocks is left
        # out of the search, not of the scoring and refinement)
        rows, cols = self.shape[0] // b, self.shape[1] // b
        self.search_shape = (rows, cols)
        # circular correlation: a margin of one kernel radius (shared by both sides) suffices
        self._pad = max(k.shape[0] // 2 for k in search.values()) + 1
        P = sfft.next_fast_len(rows + self._pad, real=True)
        Q = sfft.next_fast_len(cols + self._pad, real=True)
        self._fft_shape = (P, Q)
        self._filters: dict[str, _SizeFilter] = {}
        for label, k in kernels.items():
            d_px = diam[label]
            ks = search[label]
            h = ks.shape[0] // 2
            big = np.zeros((P, Q))
            big[:2 * h + 1, :2 * h + 1] = ks
            big = np.roll(big, (-h, -h), axis=(0, 1))  # kernel centre at index (0, 0)
            if app is None:
                # correlation = convolution with the flipped kernel = the kernel (it is
                # symmetric, so its spectrum is real); responses in units of the ideal bead's
                ideal = float((ks * _disc(d_px / b, h)).sum())
                spec = (sfft.rfft2(big, workers=1).real / ideal).astype(np.float32)
                disc = _disc_template(d_px, self.sigma_px)
                polarity = 1
            else:
                # correlation with a template of any symmetry: the conjugate spectrum; 1.0 is
                # the response to the mean bead itself
                ideal = gain[label]
                spec = (np.conj(sfft.rfft2(big, workers=1)) / ideal).astype(np.complex64)
                disc = app.kernel(label, 1)[0]
                polarity = int(app.polarity[label])
            h = k.shape[0] // 2
            nz = np.nonzero(k)
            # the refinement ring stays narrow even for a blurred outline: a wide one sees the
            # shading of the face (a lighting bias, docs/detection.md)
            offy, offx, weights = _ring_table(r_ref[label], self._ring_sigma(label))
            table = compact_weight_table(offy, offx, weights, self.shape[1])
            dz = np.nonzero(disc)
            hd = disc.shape[0] // 2
            self._filters[label] = _SizeFilter(
                label=label, d_px=d_px, spectrum=spec, ideal=ideal,
                dy=(nz[0] - h).astype(np.int64), dx=(nz[1] - h).astype(np.int64),
                kval=k[nz].astype(np.float64),
                disc_dy=(dz[0] - hd).astype(np.int64), disc_dx=(dz[1] - hd).astype(np.int64),
                disc_val=disc[dz].astype(np.float64),
                table=table, polarity=polarity,
                scaled=app is not None and app.method[label] == "scaled",
                learned=app is not None and app.method[label] == "learned",
                align=(align_table(app.templates[label], 0.5 * d_px,
                                   r_mask=_align_mask(app, label, 0.5 * d_px),
                                   n_max=_ALIGN_SAMPLES)
                       if app is not None and self.refine in ("auto", "template") else None),
                face=(_face_taps(app.templates[label], 0.5 * d_px,
                                 (app.edge_sigma_px or {}).get(label, 0.0))
                      if app is not None and app.method[label] != "disc" else None),
                flat=(_flat_taps(dz[0] - hd, dz[1] - hd, disc[dz],
                                 _face_radius(0.5 * d_px,
                                              (app.edge_sigma_px or {}).get(label, 0.0)))
                      if app is not None and app.method[label] != "disc" else None),
                align_round=(align_table(_rotational_mean(app.templates[label]), 0.5 * d_px,
                                         n_max=_ROUND_SAMPLES)
                             if app is not None and self.refine in ("auto", "template")
                             else None),
                flat_round=(_flat_taps(dz[0] - hd, dz[1] - hd, _rotational_mean(disc)[dz],
                                       _face_radius(0.5 * d_px,
                                                    (app.edge_sigma_px or {}).get(label, 0.0)))
                            if app is not None and app.method[label] != "disc" else None),
            )

    def _ring_sigma(self, label: str) -> float:
        """Width of the refinement ring of size ``label``, px: the kernel's band, or the
        appearance's ``ring_sigma_px`` where the learning chose a wider one; pixel-averaged."""
        app = self.appearance
        sigma = self.sigma_px
        if app is not None and app.ring_sigma_px and label in app.ring_sigma_px:
            sigma = max(sigma, float(app.ring_sigma_px[label]))
        return math.sqrt(sigma**2 + 1.0 / 12.0)

    # -- public ---------------------------------------------------------------------------------

    def responses(self, frame: ArrayLike) -> dict[str, NDArray[np.float32]]:
        """Matched-filter responses of ``frame`` for both sizes, in units of an ideal bead.

        Returns
        -------
        dict
            ``{"S": R_S, "L": R_L}``, arrays of the search grid's shape (``search_shape``: the
            frame shape divided by ``binning``); 1.0 is the response at the centre of an ideal
            bead of unit contrast (a sharp disc of value 1 on 0). Pixel ``(i, j)`` of the grid
            is centred on the frame's ``(b i + (b - 1) / 2, b j + (b - 1) / 2)``, ``b = binning``.
        """
        img = self._check_frame(frame, None)
        return self._responses(img)

    def detect(self, frame: ArrayLike, frame_number: int = 0) -> pd.DataFrame:
        """Detect the beads of both sizes in one frame.

        Parameters
        ----------
        frame : array_like, shape ``self.shape``
            Grey-level frame, values in [0, 1] (any real dtype).
        frame_number : int
            Written to the ``frame`` column.

        Returns
        -------
        DataFrame
            Features table: ``frame`` (int64), ``x_px``, ``y_px`` (float64, px), ``size``
            (``"S"``/``"L"``), ``score`` (normalised matched-filter peak, in [-1, 1]) and ``r_px``
            (nominal radius, px); large beads first, each size by decreasing score.

        Raises
        ------
        InputError
            The frame has the wrong shape, non-finite values, or is blank (constant).
        """
        arrays = self.detect_arrays(frame, frame_number)
        return _arrays_to_frame([arrays])

    def detect_arrays(self, frame: ArrayLike, frame_number: int = 0) -> dict[str, NDArray]:
        """Like :meth:`detect` but returns a dict of column arrays (no DataFrame overhead)."""
        img = self._check_frame(frame, frame_number)
        resp = self._responses(img)
        out: dict[str, list[NDArray]] = {"x_px": [], "y_px": [], "score": [], "size": []}
        outline: dict[str, bool] = {}
        faint: dict[str, tuple[NDArray, NDArray, NDArray]] = {}
        large = self._find(resp["L"], img, self._filters["L"], None, outline=outline,
                           faint=faint)
        if self.appearance is None:
            small = self._find(resp["S"], img, self._filters["S"], large)
        else:
            # the small candidates are scored wherever they lie, those inside a large bead (its
            # highlight, its face) too: they may be one of a pair, for the competition
            screened = None
            if not self.learning and not (self._filters["L"].scaled
                                          or self._filters["S"].scaled):
                # (the face screening of a size learned holds its detections to their own
                # faces: the large ones are screened before the small ones are found, so that
                # those on a large face that _compete drops anyway are not aligned)
                screened = self._screen_faces(img, {"L": large})["L"]
            small = self._find(resp["S"], img, self._filters["S"], None, outline=outline,
                               cover=None if self.learning else large, faint=faint,
                               faces_of=screened)
            if not self.learning:
                # the gap between beads and overlapping shadows match a template by the rims
                # around them, not by their face
                if screened is None:
                    kept = self._screen_faces(img, {"L": large, "S": small})
                    large, small = kept["L"], kept["S"]
                else:
                    large, small = screened, self._screen_faces(img, {"S": small})["S"]
            large, small = self._compete(large, small, img,
                                         outline.get("L", False) and outline.get("S", False))
            if not self.learning and outline.get("L", False) and outline.get("S", False):
                # the faces of both sizes differ from bead to bead: the texture is the
                # material's (fringes that change with the load), and the outline is the
                # one thing the beads share
                large = self._align_outline(img, large, self._filters["L"])
                small = self._align_outline(img, small, self._filters["S"])
                large, small = self._add_outlined(img, large, small, faint)
            if not self.learning:
                small = _not_ringed(small, large, 0.5 * self.d_small_px, 0.5 * self.d_large_px)
                # beads of one size that the other's cover in part (beads at other depths,
                # their shadows), aligned again without the samples covered
                large = self._align_covered(img, large, self._filters["L"], small,
                                            self.d_small_px)
                small = self._align_covered(img, small, self._filters["S"], large,
                                            self.d_large_px)
                if outline.get("L", False) and outline.get("S", False):
                    smooth = _smoothed(img)
                    large = self._border_large_on_silhouette(img, large, small, smooth)
                    large, small = self._large_on_silhouette(img, large, small, smooth)
                    large, small = self._large_in_faces(img, large, small, smooth)
                    small = self._small_on_silhouette(img, large, small, smooth)
                    small = self._add_on_silhouette(img, large, small, faint, smooth)
                    large, small = self._centre_on_silhouette(img, large, small, smooth)
                    small = self._small_between_discs(img, large, small, smooth)
                    small = self._add_overlapping(img, large, small, faint, smooth)
                    small = self._add_ringed(img, large, small, faint, smooth)
                    small = self._move_to_front(img, large, small, smooth)
                    small = self._add_in_holes(img, large, small, smooth)
                    small = self._clear_small(img, large, small, smooth)
                    small = self._front_by_crescent(img, large, small, smooth)
                    # the holes again, where the moves left the beads, and out to the border
                    small = self._add_in_holes(img, large, small, smooth, to_border=True)
                    small = self._add_over_behind(img, large, small, smooth, to_border=True)
                    small = self._drop_cut_large_lobes(img, large, small, smooth)
                    large, small = self._large_of_lobes(img, large, small, smooth)
                    small = self._recentre_wide(img, large, small, smooth)
                    small = self._to_contacts(img, large, small, smooth)
                    large, small = self._on_contacts(img, large, small, smooth)
        # the plate, a wall, the world beyond the cell: a sphere behind the plate shows only a
        # cap above it, which looks like a small bead (cell.packing_bounds; glass with a plate:
        # small precision 0.991 -> 1.000)
        bounds = packing_bounds(img, self.d_small_px)
        if bounds != PackingBounds():
            inner = []
            for x, y, s in (large, small):
                ok = inside_packing(y, x, bounds, self.d_small_px)
                inner.append((x[ok], y[ok], s[ok]))
            large, small = inner
        for label, (x, y, s) in (("L", large), ("S", small)):
            out["x_px"].append(x)
            out["y_px"].append(y)
            out["score"].append(s)
            out["size"].append(np.full(x.shape, label, dtype=object))
        n = sum(len(a) for a in out["x_px"])
        res = {k: np.concatenate(v) for k, v in out.items()}
        res["frame"] = np.full(n, int(frame_number), np.int64)
        res["r_px"] = np.where(res["size"] == "L", 0.5 * self.d_large_px, 0.5 * self.d_small_px)
        return res

    # -- internals ------------------------------------------------------------------------------

    def _check_frame(self, frame: ArrayLike, frame_number: int | None) -> NDArray[np.float32]:
        where = "frame" if frame_number is None else f"frame {frame_number}"
        img = np.asarray(frame)
        if img.ndim != 2:
            raise InputError(f"{where}: expected a 2-D grey-level image, got shape {img.shape}")
        if img.shape != self.shape:
            raise InputError(
                f"{where}: shape {img.shape} differs from the detector's {self.shape} (rows, cols)"
            )
        if not np.issubdtype(img.dtype, np.number) or np.issubdtype(img.dtype, np.complexfloating):
            raise InputError(f"{where}: expected real grey levels, got dtype {img.dtype}")
        img = img.astype(np.float32, copy=False)
        lo, hi = float(img.min()), float(img.max())
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise InputError(f"{where}: contains NaN or infinite grey levels")
        if hi - lo <= 1e-6:
            raise InputError(
                f"{where}: blank frame (every pixel = {lo:g}); no particles can be detected"
            )
        return img

    def _responses(self, img: NDArray[np.float32]) -> dict[str, NDArray[np.float32]]:
        b = self.binning
        rows, cols = self.search_shape
        P, Q = self._fft_shape
        # the transforms' input: the grid's values less ``fill``, then a zero margin
        wide = np.empty((rows, Q), np.float32)
        if b > 1:
            # (the block means written into it, then less ``fill`` in place: no array of
            # their own)
            frame, img = img, wide[:, :cols]
            bin_mean_into(frame, b, img)
        # outside the frame: the gap level, so beads touching the frame edge keep a rim
        if self._dark:
            # dark beads: the median of the frame's border, what the frame continues with
            # (the bright surround, or a dark wall outside the cell)
            fill = np.float32(np.median(np.concatenate([img[0], img[-1], img[:, 0],
                                                        img[:, -1]])))
        else:
            step = max(4 // b, 1)
            sub = img[::step, ::step].ravel()
            fill = np.float32(np.partition(sub, sub.size // 20)[sub.size // 20])
        # the kernels have zero sum, so subtracting ``fill`` changes no response and makes the
        # margin zero: the 2-D transforms skip its rows (the margin after the frame wraps
        # around to before it, so one kernel radius of margin serves both sides)
        # (the difference written into the zero-padded rows themselves: rfft's n=Q would pad
        # a copy of it, one frame-sized temporary and copy more)
        np.subtract(img, fill, out=wide[:, :cols])
        wide[:, cols:] = 0.0
        spec = sfft.fft(sfft.rfft(wide, axis=1, workers=1), n=P, axis=0, workers=1,
                        overwrite_x=True)
        out = {}
        for label, f in self._filters.items():
            y = sfft.ifft(spec * f.spectrum, axis=0, workers=1, overwrite_x=True)[:rows]
            # contiguous (numpy's copy, 0.04 ms): the compiled kernels that scan it would copy
            # a strided crop element by element (local_maxima: 0.15 ms a call)
            out[label] = np.ascontiguousarray(sfft.irfft(y, n=Q, axis=1, workers=1)[:, :cols])
        return out

    def _find(
        self,
        resp: NDArray[np.float32],
        img: NDArray[np.float32],
        f: _SizeFilter,
        large: tuple[NDArray, NDArray, NDArray] | None,
        inside: float | None = None,
        outline: dict[str, bool] | None = None,
        cover: tuple[NDArray, NDArray, NDArray] | None = None,
        faint: dict[str, tuple[NDArray, NDArray, NDArray]] | None = None,
        faces_of: tuple[NDArray, NDArray, NDArray] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """The beads of size ``f`` in one frame: ``(x, y, score)``, px, best first. Their
        candidates are scored on the whole template, and again on their outline where their
        faces differ from bead to bead (:meth:`_faces_vary`; not while learning), which is
        then recorded as ``outline[f.label] = True``, and the candidates that score below
        ``min_score`` but at least ``_OUTLINED_SCORE`` of it as ``faint[f.label]``
        ``(x, y, score)`` (px at their peak pixel, best first; :meth:`_add_outlined`), and for
        the small size the dim candidates as ``faint[_DIM]`` (:meth:`_dim_candidates`). Dark
        beads (backlight) that just miss the score are scored again on their taps outside the
        large beads ``cover`` (``(x, y, score)``; :func:`_covered_score`,
        ``_COVERED_RESCORE``). The small detections on the face of a large bead of
        ``faces_of`` (``(x, y, score)``, past the face screening) that :meth:`_compete` drops
        wherever they align (:meth:`_on_large_face`) are left out before the alignment,
        except where both sizes are scored on their outline (the fringed path's rules use
        them)."""
        iy, ix = local_maxima(resp, self.min_contrast, 1)
        empty = np.empty(0)
        if iy.size == 0:
            return empty, empty, empty
        b = self.binning
        seed: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        if b > 1:
            # the peak on the search grid, in frame pixels; scored at the nearest frame pixel
            sy, sx, iy, ix = _grid_peaks_px(resp, iy, ix, b, self.shape)
            seed = (sy, sx)
        if large is not None and large[0].size and (inside is not None
                                                    or self.appearance is None):
            # screening: reject small candidates whose centre lies inside an accepted large bead
            factor = self.inside_factor if inside is None else inside
            lim = (factor * 0.5 * self.d_large_px) ** 2
            lx, ly = large[0], large[1]
            keep = np.ones(iy.size, bool)
            for j in range(0, iy.size, 4096):  # bounded memory for the distance block
                d2 = ((ix[j:j + 4096, None] - lx[None, :]) ** 2
                      + (iy[j:j + 4096, None] - ly[None, :]) ** 2)
                keep[j:j + 4096] = d2.min(axis=1) >= lim
            iy, ix = iy[keep], ix[keep]
            if seed is not None:
                seed = (seed[0][keep], seed[1][keep])
        # a size never seen while learning (its template the other's, rescaled) is accepted only
        # on clear evidence: clutter tends to look like it
        min_score = self.min_score if not f.scaled else max(self.min_score, _SCALED_MIN_SCORE)
        if f.learned:
            min_score = max(min_score, _LEARNED_MIN_SCORE)
        score = self._score(img, iy, ix, f, min_score)
        keep = self._accept(iy, ix, score, f, min_score)
        if not self.learning and self._faces_vary(img, iy[keep], ix[keep], f):
            # the face is no signature of these beads, their outline is: scored again with
            # the face's pattern left out
            if large is None and _TEXTURED_MIN_CONTRAST < self.min_contrast:
                # ... and a bead's fringes correlate with the mean bead's by chance: the peaks
                # of a weaker response are candidates too
                ly, lx = local_maxima(resp, _TEXTURED_MIN_CONTRAST, 1)
                weak = resp[ly, lx] <= self.min_contrast
                ly, lx = ly[weak], lx[weak]
                if b > 1:
                    wy, wx, ly, lx = _grid_peaks_px(resp, ly, lx, b, self.shape)
                    if seed is not None:
                        seed = (np.concatenate([seed[0], wy]), np.concatenate([seed[1], wx]))
                iy, ix = np.concatenate([iy, ly]), np.concatenate([ix, lx])
            score = self._score(img, iy, ix, f, min_score, outline=True)
            keep = self._accept(iy, ix, score, f, min_score)
            if outline is not None:
                outline[f.label] = True
            if faint is not None:
                low = np.flatnonzero((score >= _OUTLINED_SCORE * min_score) & (score < min_score))
                low = low[np.argsort(-score[low], kind="mergesort")]
                faint[f.label] = (ix[low].astype(np.float64), iy[low].astype(np.float64),
                                  score[low])
                if f.label == "S" and large is None and outline is not None and outline.get("L"):
                    # (only where both sizes are scored on their outline: the large size is
                    # found first, and _add_outlined runs only then)
                    faint[_DIM] = self._dim_candidates(img, resp, iy, ix, score, f,
                                                       _OUTLINED_SCORE * min_score)
        if cover is not None and cover[0].size and f.polarity < 0:
            # in backlight the shadows multiply: a bead that another's shadow covers in part is
            # darker there than its template, and may just miss the score; scored again on
            # its taps outside the large beads accepted (backlit, 6 frames: 2 of 254 small
            # beads missed at 0.489 and 0.498, 0.71 and 0.83 on their uncovered taps)
            near = np.flatnonzero((score < min_score) & (score >= _COVERED_RESCORE * min_score))
            if near.size:
                flat = outline is not None and outline.get(f.label, False)
                score = score.copy()
                taps = f.flat if flat else (f.disc_dy, f.disc_dx, f.disc_val)
                score[near] = np.maximum(score[near], _covered_score(
                    img, iy[near], ix[near], taps, cover[1], cover[0], 0.5 * self.d_large_px))
                keep = self._accept(iy, ix, score, f, min_score)
        iy, ix, score = iy[keep], ix[keep], score[keep]
        y, x = _refine(resp, iy, ix) if seed is None else (seed[0][keep], seed[1][keep])
        if (faces_of is not None and faces_of[0].size and y.size
                and not (outline is not None and outline.get("L", False)
                         and outline.get(f.label, False))):
            inner = self._on_large_face(y, x, score, faces_of, f)
            if inner.any():
                y, x, score = y[~inner], x[~inner], score[~inner]
        todo = np.arange(y.size)
        if f.align is not None and y.size:
            ya, xa, ok = align_centres(img, y, x, f.align,
                                       **(_ALIGN_KW if self.learning else _ALIGN_FINAL_KW))
            # beads whose template box leaves the frame: on its part inside the frame
            cut = ~ok & _box_cut(y, x, f.align.reach, img.shape)
            if cut.any():
                ya[cut], xa[cut], ok[cut] = align_centres_cut(
                    img, y[cut], x[cut], f.align, steps=_ALIGN_KW["steps"],
                    **({} if self.learning else _ALIGN_CUT_FINAL_KW))
            # a wild step keeps the peak estimate (and goes to the ring)
            # (with the final templates a bead's peak may be off by up to _ALIGN_REACH d and the
            # alignment is trusted that far: a bead squeezed against a wall, 3-4 px at d = 29 px)
            reach = _ALIGN_REACH_LEARNING if self.learning else _ALIGN_REACH
            ok &= np.hypot(ya - y, xa - x) <= max(1.5, reach * f.d_px)
            y, x = np.where(ok, ya, y), np.where(ok, xa, x)
            todo = np.flatnonzero(~ok)
        if self.refine != "peak" and todo.size:
            y1, x1 = y.copy(), x.copy()
            # the outline of a bead darker than its surround is the maximum on the negative
            rimg = img if f.polarity > 0 else np.negative(img)
            # until a step is shorter than _REFINE_TOL_PX (most beads take 2-3 steps), in one
            # call (the same steps as refine_table once per step on the unconverged beads)
            y1[todo], x1[todo] = refine_table_steps(rimg, y[todo], x[todo], *f.table,
                                                    _GRID_STEP, 0.5, self.refine_steps,
                                                    _REFINE_TOL_PX)
            moved = np.hypot(y1 - y, x1 - x) <= 1.5  # a wild step keeps the peak estimate
            y = np.where(moved, y1, y)
            x = np.where(moved, x1, x)
        order = np.argsort(-score, kind="mergesort")
        return x[order], y[order], score[order]

    def _accept(self, iy: NDArray[np.int64], ix: NDArray[np.int64], score: NDArray[np.float64],
                f: _SizeFilter, min_score: float) -> NDArray[np.int64]:
        """Indices of the candidates accepted: scoring at least ``min_score`` (a rescaled size:
        with its whole outline inside the frame), one per bead (non-maximum suppression)."""
        ok = score >= min_score
        if f.scaled:
            # ... and on a whole outline: cut by the frame, a dark corner or a clamp scores as
            # well as a bead of a size never seen (hydrogel: 0.57-0.79)
            r = 0.5 * f.d_px
            ok &= ((iy >= r) & (ix >= r) & (iy <= self.shape[0] - 1 - r)
                   & (ix <= self.shape[1] - 1 - r))
        keep = np.flatnonzero(ok)
        return keep[greedy_nms(iy[keep].astype(float), ix[keep].astype(float), score[keep],
                               self.nms_factor * f.d_px)]

    def _align_covered(
        self, img: NDArray[np.float32], beads: tuple[NDArray, NDArray, NDArray],
        f: _SizeFilter, others: tuple[NDArray, NDArray, NDArray], d_other_px: float,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``beads`` ``(x, y, score)`` of size ``f`` that the discs of ``others`` (beads of
        diameter ``d_other_px``) cover in part, aligned again on their samples outside those
        discs, where the covered samples disagree with the template
        (:func:`~shearseg.imaging.detect._align_kernels.align_covered`); a step longer than
        the alignment may take from a peak keeps the centre."""
        x, y, s = beads
        if f.align is None or x.size == 0 or others[0].size == 0:
            return beads
        ya, xa, ok = align_covered(img, y, x, f.align, 0.5 * f.d_px, others[1], others[0],
                                   np.full(others[0].size, 0.5 * d_other_px),
                                   steps=_ALIGN_KW["steps"], uncovered=False,
                                   float32=_ALIGN_FINAL_KW["float32"])
        ok &= np.hypot(ya - y, xa - x) <= max(1.5, _ALIGN_REACH * f.d_px)
        return np.where(ok, xa, x), np.where(ok, ya, y), s

    @staticmethod
    def _score(img: NDArray[np.float32], iy: NDArray[np.int64], ix: NDArray[np.int64],
               f: _SizeFilter, min_score: float | None = None, outline: bool = False
               ) -> NDArray[np.float64]:
        """Normalised matched-filter peak: geometric mean of the rim and face correlations.

        With ``min_score``, the face correlation is only computed where the rim correlation
        alone allows the score to reach it (``ring >= min_score**2``, as ``face <= 1``); the
        others score 0. With ``outline`` (a learned look whose face differs from bead to
        bead), the correlation with the template whose face is flattened
        (:func:`_flat_face_ncc`).
        """
        if outline and f.flat is not None:
            return np.clip(_flat_face_ncc(img, iy, ix, *f.flat), 0.0, None)
        if f.learned or f.scaled:
            # the learned look is the whole test: a lit sphere's outline is a dark limb, a
            # ring's a bright rim inside it, not the bright-inside edge of the analytic ring
            return np.clip(patch_ncc(img, iy, ix, f.disc_dy, f.disc_dx, f.disc_val), 0.0, None)
        ring = patch_ncc(img, iy, ix, f.dy, f.dx, f.kval)
        ring = np.clip(ring if f.polarity > 0 else -ring, 0.0, None)
        todo = np.ones(ring.shape, bool) if min_score is None else ring >= min_score**2
        face = np.zeros(ring.shape)
        face[todo] = patch_ncc(img, iy[todo], ix[todo], f.disc_dy, f.disc_dx, f.disc_val)
        return np.sqrt(ring * np.clip(face, 0.0, None))


def _align_mask(app: Appearance, label: str, r_px: float) -> float:
    """The alignment's sample disc of size ``label`` as a fraction of its radius ``r_px``: the
    appearance's ``align_radius_px`` (the silhouette, where it lies inside the outline), else
    the whole disc."""
    r_align = (app.align_radius_px or {}).get(label)
    return 1.0 if r_align is None else min(1.0, float(r_align) / r_px)


def _box_cut(y: NDArray[np.float64], x: NDArray[np.float64], reach: int,
             shape: tuple[int, int]) -> NDArray[np.bool_]:
    """Centres whose alignment box (``reach`` px about the pixel below-left) leaves the frame."""
    iy, ix = np.floor(y), np.floor(x)
    return ((iy - reach < 0) | (ix - reach < 0) | (iy + reach >= shape[0])
            | (ix + reach >= shape[1]))


def _bin(img: NDArray[np.float32], b: int, rows: int, cols: int) -> NDArray[np.float32]:
    """Mean over blocks of ``b x b`` px of the first ``rows * b`` rows and ``cols * b`` columns.

    Compiled (:func:`~._frame_kernels.bin_mean`): bit-for-bit the float32 sum of ``b**2``
    strided views (``bin_mean_py``), four times faster.
    """
    return bin_mean(img, b, rows, cols)


def _arrays_to_frame(chunks: Sequence[dict[str, NDArray]]) -> pd.DataFrame:
    if chunks:
        cols = {k: np.concatenate([c[k] for c in chunks]) for k in FEATURE_COLUMNS}
    else:
        cols = {k: np.empty(0) for k in FEATURE_COLUMNS}
    return pd.DataFrame({
        "frame": cols["frame"].astype(np.int64),
        "x_px": cols["x_px"].astype(np.float64),
        "y_px": cols["y_px"].astype(np.float64),
        "size": pd.Series(cols["size"], dtype=object).astype(str),
        "score": cols["score"].astype(np.float64),
        "r_px": cols["r_px"].astype(np.float64),
    })


