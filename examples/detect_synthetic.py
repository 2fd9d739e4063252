"""Detect and track the beads of a synthetic experiment, and score both against ground truth.

A dense sheared packing of 3 mm and 6 mm beads at 10 px/mm (30 px and 60 px) in the default
1280 x 400 px camera view, 30 frames: detection with :func:`shearseg.imaging.detect.detect_frames`,
precision, recall, size confusion and centre errors per size with
:func:`~shearseg.imaging.detect.evaluate_detection`; then linking per size with the shear predictor
(:func:`shearseg.imaging.track.link_tracks`) and the fraction of trajectories recovered without
identity swaps (:func:`~shearseg.imaging.track.evaluate_tracks`). Beads whose centre lies within
d_L / 2 of the left or right edge of the window (cut by it) are not scored.

Run: ``python examples/detect_synthetic.py``.
"""

from __future__ import annotations

from shearseg.imaging.detect import detect_frames, evaluate_detection
from shearseg.imaging.synth import SyntheticExperiment
from shearseg.imaging.track import evaluate_tracks, link_tracks, summarize_tracks


def main() -> None:
    n = 30
    exp = SyntheticExperiment(n_frames=n, seed=1, noise=0.02, light_angle_deg=30.0,
                              dynamics="push")  # the dense random packing
    truth = exp.truth(range(n))
    res = detect_frames(exp, exp.d_small_px, exp.d_large_px, progress=False)
    print(res.report())
    score = evaluate_detection(res.features, truth, max_dist_px=5.0, period_px=exp.period_px,
                               margin_px=exp.d_large_px / 2)
    print(score.report())

    tracks = link_tracks(res.features, min_length=10)
    print(summarize_tracks(tracks).report())
    print(evaluate_tracks(tracks, truth, max_dist_px=5.0, period_px=exp.period_px,
                          margin_px=exp.d_large_px / 2).report())


if __name__ == "__main__":
    main()
