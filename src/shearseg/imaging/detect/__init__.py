"""Two-size bead detection: the beads' appearance learned from the movie, matched filtering,
screening and sub-pixel refinement on the outline.

Modules:

- :mod:`.detector`: :class:`Detector`, one frame at a time (the paper's two convolutions).
- :mod:`.learn`: :func:`learn_appearance` (bootstrap by radial coherence, templates, iteration)
  and :func:`estimate_diameters`.
- :mod:`.templates`: :class:`Appearance`, the learned templates, saved and reloaded.
- :mod:`.batch`: :func:`detect_frames`, :func:`detect_to_file`, :func:`parse_frames`.
- :mod:`.overlay`: :func:`plot_detections` and :func:`write_overlays`, to check by looking.
- :mod:`.scoring`: :func:`evaluate_detection` against a known truth (tests, benchmarks).
- :mod:`._kernels`: compiled inner loops, each beside its readable reference.
"""

from .batch import (
    DetectionResult,
    detect_frames,
    detect_to_file,
    parse_frames,
    resolve_appearance,
    templates_path,
)
from .bootstrap import radial_coherence
from .detector import FEATURE_COLUMNS, Detector, _arrays_to_frame, _bin, ring_kernel
from .diameters import DiameterEstimate, estimate_diameters
from .learn import learn_appearance
from .overlay import plot_detections, write_overlays
from .scoring import DetectionScore, evaluate_detection
from .templates import Appearance, load_appearance

__all__ = [
    "FEATURE_COLUMNS",
    "Appearance",
    "DetectionResult",
    "DetectionScore",
    "Detector",
    "DiameterEstimate",
    "detect_frames",
    "detect_to_file",
    "estimate_diameters",
    "evaluate_detection",
    "learn_appearance",
    "load_appearance",
    "parse_frames",
    "plot_detections",
    "radial_coherence",
    "resolve_appearance",
    "ring_kernel",
    "templates_path",
    "write_overlays",
]

# private names other modules of the package's tests and benchmarks use
_ = (_arrays_to_frame, _bin)
