"""Experiment imaging: frames -> features -> tracks.

- :mod:`shearseg.imaging.io`: frame sources (PNG/TIFF folders, multi-page TIFF, video, .cine)
- :mod:`shearseg.imaging.synth`: the synthetic experiment (sheared bidisperse packing, ground truth)
- :mod:`shearseg.imaging.detect`: two-size matched-filter detection
- :mod:`shearseg.imaging.track`: linking per size and windowed-fit velocities

Input units are pixels and frames; conversion to mm and s happens in :mod:`shearseg.profile`.
"""

__all__ = ["io", "synth", "detect", "track"]
