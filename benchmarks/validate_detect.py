"""Validation of bead detection on images nobody tuned a detector to (issue 11).

Image families
--------------
* every family of the second renderer ``benchmarks/render3d`` (3-D packings of two sphere sizes
  behind a window, ray-cast; see ``render3d.FAMILIES``), truth = the projected centres of the
  visible front-layer spheres;
* ``hydrogel``: three frames of a real backlit movie with a curated truth
  (``tests/data/hydrogel/``, made by ``scripts/curate_hydrogel.py``), one size, given as the
  small one (``d_S`` = 29 px, ``d_L`` = 58 px): no large detection is allowed;
* optionally ``synth`` (``--with-synth``): the project's own renderer, for reference.

Detectors, side by side in one run on the same frames
-----------------------------------------------------
* ``shearseg``: as a user runs it, ``shearseg.imaging.detect.detect_frames(frames, d_small_px,
  d_large_px)`` with its defaults and only the two diameters (the appearance is learned from
  the family's own frames); its time per frame includes that learning;
* ``trackpy``: ``trackpy.locate`` once per diameter (odd, >= d), ``separation`` 0.6 d, and
  ``minmass`` per size tuned on the family's first frame against the truth (a grid of mass
  quantiles, best F1): trackpy's best setting, given the truth, as a peer.  A small detection
  inside a large one is dropped (the paper's screening).  trackpy needs bright features:
  dark-on-bright families are inverted for it (``invert`` is chosen on the first frame too).

Scoring (``score_frame``)
-------------------------
Detections and true beads are matched one-to-one by position only (Hungarian assignment,
``scipy.optimize.linear_sum_assignment`` on squared distances) within ``tol_px`` (default
0.3 d_small).  Per true size s:

* recall_s = true beads of size s matched to a detection labelled s / true beads of size s;
* precision_s = detections labelled s matched to a true bead of size s / detections labelled s;
* confusion_s = true beads of size s matched to a detection of the other size / matched ones;
* RMS centre error over the matched true beads of size s (any label), px.

*Optional* true beads (``edge``, ``faint`` or ``behind`` True: cut by the frame or cell wall,
pale, or a rendered sphere behind the front layer but more than 25 % visible) count neither
way: a detection matched to one is ignored, a miss of one is not a miss.
Unmatched detections within ``edge_margin_px`` (default d_small / 2) of the frame border are
ignored too (a bead whose centre lies just outside the frame).

Run::

    .venv/bin/python benchmarks/validate_detect.py [--families glass,backlit,...|all]
        [--frames N] [--quick] [--tol 0.3] [--json OUT] [--overlays DIR] [--no-trackpy]
        [--with-synth]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

__all__ = [
    "SizeCounts",
    "FrameScore",
    "match_positions",
    "score_frame",
    "load_hydrogel",
    "HYDROGEL_DIR",
    "HYDROGEL_D_PX",
    "OPTIONAL_COLUMNS",
    "Case",
    "hydrogel_case",
    "render3d_case",
    "synth_case",
    "shearseg_detector",
    "per_frame",
    "trackpy_detector",
    "run_case",
    "write_overlay",
    "table",
    "main",
]

ROOT = Path(__file__).resolve().parents[1]
HYDROGEL_DIR = ROOT / "tests" / "data" / "hydrogel"
#: The hydrogel beads' diameter, px: the outline at the steepest descent of the darkness
#: (28.4-30.2 px over the three frames), equal to the median centre spacing of the touching
#: beads (29.3 px); see tests/data/hydrogel/README.md.
HYDROGEL_D_PX = 29.0
SIZES = ("S", "L")
#: Boolean truth columns that make a bead optional (neither required nor a false positive).
OPTIONAL_COLUMNS = ("edge", "faint", "behind", "overlapped")


@dataclass
class SizeCounts:
    """Counts of one true size (summable over frames)."""

    n_truth: int = 0  # required true beads of this size
    n_det: int = 0  # detections labelled with this size, not ignored
    tp: int = 0  # true beads of this size matched to a detection labelled with it
    confused: int = 0  # true beads of this size matched to a detection of the other label
    matched: int = 0  # true beads of this size matched (any label)
    sq_err_px2: float = 0.0  # sum of squared centre errors over the matched ones, px^2

    def __add__(self, other: SizeCounts) -> SizeCounts:
        keys = self.__dataclass_fields__
        return SizeCounts(*(getattr(self, k) + getattr(other, k) for k in keys))

    @property
    def recall(self) -> float:
        return self.tp / self.n_truth if self.n_truth else float("nan")

    @property
    def precision(self) -> float:
        # matching is one-to-one, so the correct detections of label s are the tp of size s
        return self.tp / self.n_det if self.n_det else float("nan")

    @property
    def confusion(self) -> float:
        return self.confused / self.matched if self.matched else float("nan")

    @property
    def rms_px(self) -> float:
        return float(np.sqrt(self.sq_err_px2 / self.matched)) if self.matched else float("nan")

    def to_dict(self) -> dict[str, float]:
        d: dict[str, float] = asdict(self)
        d.update(recall=self.recall, precision=self.precision, confusion=self.confusion,
                 rms_px=self.rms_px)
        return d


@dataclass
class FrameScore:
    """Scores per true size, summable over frames (``a + b``)."""

    sizes: dict[str, SizeCounts] = field(default_factory=lambda: {s: SizeCounts() for s in SIZES})
    ignored_det: int = 0  # detections matched to optional beads or unmatched at the border

    def __add__(self, other: FrameScore) -> FrameScore:
        return FrameScore({s: self.sizes[s] + other.sizes[s] for s in SIZES},
                          self.ignored_det + other.ignored_det)

    def to_dict(self) -> dict[str, object]:
        return {"sizes": {s: c.to_dict() for s, c in self.sizes.items()},
                "ignored_det": self.ignored_det}

    def report(self) -> str:
        lines = []
        for s, c in self.sizes.items():
            if c.n_truth or c.n_det:
                lines.append(f"{s}: n={c.n_truth} det={c.n_det} precision={c.precision:.4f} "
                             f"recall={c.recall:.4f} rms={c.rms_px:.3f} px "
                             f"confusion={c.confusion:.4f}")
        return "\n".join(lines)


def match_positions(truth_xy: np.ndarray, det_xy: np.ndarray,
                    tol_px: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One-to-one matching of two point sets within ``tol_px`` (Hungarian, least squares).

    Returns (truth_index, det_index, distance_px) of the matched pairs.  Pairs farther apart
    than ``tol_px`` are never matched; among the admissible pairs the assignment maximises the
    number of matches first and minimises the sum of squared distances second.
    """
    truth_xy = np.asarray(truth_xy, float).reshape(-1, 2)
    det_xy = np.asarray(det_xy, float).reshape(-1, 2)
    empty = (np.zeros(0, int), np.zeros(0, int), np.zeros(0))
    if len(truth_xy) == 0 or len(det_xy) == 0:
        return empty
    pairs = cKDTree(truth_xy).sparse_distance_matrix(cKDTree(det_xy), tol_px,
                                                     output_type="ndarray")
    if len(pairs) == 0:
        return empty
    # solve on the connected rows/columns only; a pair costs d^2 - BIG so that the number of
    # matches dominates, and non-admissible pairs cost 0 (= unmatched) and are dropped after
    ti_u, ti = np.unique(pairs["i"], return_inverse=True)
    di_u, di = np.unique(pairs["j"], return_inverse=True)
    big = 4.0 * tol_px**2 + 1.0
    cost = np.zeros((len(ti_u), len(di_u)))
    cost[ti, di] = pairs["v"] ** 2 - big
    r, c = linear_sum_assignment(cost)
    ok = cost[r, c] < 0
    t, d = ti_u[r[ok]], di_u[c[ok]]
    dist = np.hypot(*(truth_xy[t] - det_xy[d]).T)
    return t, d, dist


def _optional(truth: pd.DataFrame) -> np.ndarray:
    opt = np.zeros(len(truth), bool)
    for col in OPTIONAL_COLUMNS:
        if col in truth:
            opt |= truth[col].to_numpy(bool)
    return opt


def score_frame(truth: pd.DataFrame, det: pd.DataFrame, tol_px: float,
                shape: tuple[int, int] | None = None,
                edge_margin_px: float = 0.0) -> FrameScore:
    """Score the detections of one frame against its truth (see the module docstring).

    Parameters
    ----------
    truth : DataFrame
        ``x_px``, ``y_px``, ``size`` ("S"/"L"), optional bool ``edge`` and ``faint``.
    det : DataFrame
        ``x_px``, ``y_px``, ``size``.
    tol_px : float
        Matching radius, px.
    shape : (height, width) or None
        Frame shape, px, for the border rule.
    edge_margin_px : float
        Unmatched detections closer than this to the frame border are ignored, px.
    """
    score = FrameScore()
    txy = truth[["x_px", "y_px"]].to_numpy(float)
    dxy = det[["x_px", "y_px"]].to_numpy(float) if len(det) else np.zeros((0, 2))
    tsize = truth["size"].to_numpy(str)
    dsize = det["size"].to_numpy(str) if len(det) else np.zeros(0, str)
    opt = _optional(truth)
    t, d, dist = match_positions(txy, dxy, tol_px)
    det_ignored = np.zeros(len(dxy), bool)
    det_ignored[d[opt[t]]] = True
    matched_det = np.zeros(len(dxy), bool)
    matched_det[d] = True
    if shape is not None and edge_margin_px > 0 and len(dxy):
        h, w = shape
        near = ((dxy[:, 0] < edge_margin_px - 0.5) | (dxy[:, 0] > w - 0.5 - edge_margin_px)
                | (dxy[:, 1] < edge_margin_px - 0.5) | (dxy[:, 1] > h - 0.5 - edge_margin_px))
        det_ignored |= near & ~matched_det
    score.ignored_det = int(det_ignored.sum())
    req_pairs = ~opt[t]
    t, d, dist = t[req_pairs], d[req_pairs], dist[req_pairs]
    for s in SIZES:
        c = score.sizes[s]
        c.n_truth = int(((tsize == s) & ~opt).sum())
        c.n_det = int(((dsize == s) & ~det_ignored).sum())
        m = tsize[t] == s
        c.matched = int(m.sum())
        c.tp = int((m & (dsize[d] == s)).sum())
        c.confused = c.matched - c.tp
        c.sq_err_px2 = float(np.sum(dist[m] ** 2))
    return score


# --------------------------------------------------------------------------- data sources


def load_hydrogel(directory: Path = HYDROGEL_DIR) -> list[tuple[int, np.ndarray, pd.DataFrame]]:
    """The curated hydrogel frames: (frame, grey float image in [0, 1], truth) per frame."""
    from PIL import Image

    truth = pd.read_csv(directory / "truth.csv")
    out = []
    for f, tab in truth.groupby("frame"):
        img = np.asarray(Image.open(directory / f"frame{int(f):02d}.png"), dtype=np.float32) / 255
        out.append((int(f), img, tab.reset_index(drop=True)))
    return out


@dataclass(frozen=True)
class Case:
    """One image family's frames: images, truths and the two diameters, px."""

    name: str
    frames: list[np.ndarray]
    truths: list[pd.DataFrame]
    d_small_px: float
    d_large_px: float
    description: str = ""


def _edge_flags(truth: pd.DataFrame, shape: tuple[int, int], r_px: np.ndarray) -> np.ndarray:
    h, w = shape
    x, y = truth.x_px.to_numpy(), truth.y_px.to_numpy()
    return (x - r_px < -0.5) | (x + r_px > w - 0.5) | (y - r_px < -0.5) | (y + r_px > h - 0.5)


def hydrogel_case() -> Case:
    """The curated real frames, run as the issue asks: the beads (29 px) given as the small
    size, twice that as the large one; a large detection is a false one."""
    data = load_hydrogel()
    return Case("hydrogel", [img for _f, img, _t in data],
                [t.assign(size="S") for _f, _i, t in data], HYDROGEL_D_PX, 2 * HYDROGEL_D_PX,
                "real backlit hydrogel spheres, one size (given as S, d_L = 2 d_S), "
                "curated truth")


def render3d_case(name: str, n_frames: int, first: int = 0) -> Case:
    """Frames ``first ..`` of a family of the second renderer."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from render3d import FAMILIES, render_family

    fam = FAMILIES[name]
    frames, truths = [], []
    for img, truth in render_family(name, n_frames, first=first):
        frames.append(img)
        truths.append(truth)
    return Case(name, frames, truths, fam.d_small_px, fam.d_large_px, fam.description)


def synth_case(n_frames: int) -> Case:
    """The project's own renderer (``shearseg.imaging.synth``), for reference."""
    from shearseg.imaging.synth import SyntheticExperiment

    exp = SyntheticExperiment(n_frames=n_frames, seed=7, dynamics="push")
    frames = [np.asarray(exp[i], dtype=np.float32) for i in range(n_frames)]
    truth = exp.truth(range(n_frames))
    truths = []
    for i in range(n_frames):
        t = truth[truth["frame"] == i].reset_index(drop=True)
        r = np.where(t["size"] == "L", exp.d_large_px / 2, exp.d_small_px / 2)
        t["edge"] = _edge_flags(t, exp.shape, r)
        truths.append(t)
    return Case("synth", frames, truths, exp.d_small_px, exp.d_large_px,
                "shearseg.imaging.synth (the detector's own renderer)")


# --------------------------------------------------------------------------- detectors

#: A detector maps the frames of a case to one features table per frame (x_px, y_px, size).
Detect = Callable[[list[np.ndarray]], list[pd.DataFrame]]


def shearseg_detector(case: Case) -> Detect:
    """shearseg as a user runs it: ``detect_frames`` with its defaults and the two diameters.

    The default appearance is ``"auto"``: learned from the case's own frames.
    """
    from shearseg.imaging.detect import detect_frames

    def run(frames: list[np.ndarray]) -> list[pd.DataFrame]:
        res = detect_frames(frames, case.d_small_px, case.d_large_px, progress=False)
        feats = res.features
        return [feats[feats["frame"] == i].reset_index(drop=True) for i in range(len(frames))]

    return run


def per_frame(detect_one: Callable[[np.ndarray], pd.DataFrame]) -> Detect:
    """A frame-by-frame detector as a :data:`Detect`."""

    def run(frames: list[np.ndarray]) -> list[pd.DataFrame]:
        return [detect_one(img) for img in frames]

    return run


def _screen(large: pd.DataFrame, small: pd.DataFrame, r_large_px: float) -> pd.DataFrame:
    """The paper's screening: a small detection whose centre lies inside a large one is dropped."""
    if len(large) and len(small):
        d, _ = cKDTree(large[["x_px", "y_px"]].to_numpy()).query(small[["x_px", "y_px"]].to_numpy())
        small = small[d > r_large_px]
    return pd.concat([large, small], ignore_index=True)


def _f1(c: SizeCounts, n_det: int) -> float:
    if not c.n_truth:
        return -float(n_det)  # no bead of this size: as few detections as possible
    p, r = c.precision, c.recall
    return 2 * p * r / (p + r) if n_det and (p + r) > 0 else 0.0


def trackpy_detector(case: Case, tol_px: float, margin_px: float) -> tuple[Detect, dict]:
    """trackpy.locate per diameter, its best setting found on the case's first frame.

    Searched: ``invert`` (dark or bright features), the feature diameter (0.8, 1.0 or 1.2 d,
    odd, as trackpy requires) and ``minmass`` per size (mass quantiles).  The large size is
    tuned first (best F1 of the large beads); the small detections are screened by the large
    ones (a small centre inside a large bead is dropped) and then tuned.  ``separation`` is
    0.6 d so that touching beads are not merged.
    """
    import trackpy as tp

    tp.quiet()
    warnings.filterwarnings("ignore", message="No maxima survived", category=UserWarning)
    img0, truth0 = case.frames[0], case.truths[0]
    sizes = {"S": case.d_small_px, "L": case.d_large_px}

    def locate(img: np.ndarray, s: str, invert: bool, factor: float,
               minmass: float) -> pd.DataFrame:
        f = tp.locate(img, int(np.ceil(factor * sizes[s])) | 1, minmass=minmass,
                      separation=0.6 * sizes[s], invert=invert)
        return pd.DataFrame({"x_px": f["x"].to_numpy(float), "y_px": f["y"].to_numpy(float),
                             "size": s, "mass": f["mass"].to_numpy(float)})

    def grid(masses: np.ndarray) -> list[float]:
        # mass quantiles, and one threshold above every mass (no detection at all)
        if not len(masses):
            return [0.0]
        return [*np.quantile(masses, np.linspace(0, 0.98, 40)), float(masses.max()) + 1.0]

    def best_cut(raw: pd.DataFrame, s: str) -> tuple[float, float]:
        top = (-np.inf, 0.0)
        for mm in grid(raw["mass"].to_numpy()):
            det = raw[raw["mass"] >= mm]
            f1 = _f1(score_frame(truth0, det, tol_px, img0.shape, margin_px).sizes[s], len(det))
            if f1 > top[0]:
                top = (f1, float(mm))
        return top

    best: dict[str, object] = {"f": -np.inf}
    for invert in (False, True):
        for factor in (0.8, 1.0, 1.2):
            raw_l = locate(img0, "L", invert, factor, 0.0)
            f_l, mm_l = best_cut(raw_l, "L")
            large = raw_l[raw_l["mass"] >= mm_l]
            raw_s = locate(img0, "S", invert, factor, 0.0)
            raw_s = _screen(large, raw_s, case.d_large_px / 2)
            raw_s = raw_s[raw_s["size"] == "S"]
            f_s, mm_s = best_cut(raw_s, "S")
            total = max(f_l, 0.0) + max(f_s, 0.0)
            if total > best["f"]:  # type: ignore[operator]
                best = {"f": total, "invert": invert, "factor": factor,
                        "minmass": {"S": mm_s, "L": mm_l}}
    factor = float(best["factor"])  # type: ignore[arg-type]
    setting = {"invert": bool(best["invert"]), "minmass": best["minmass"],
               "diameter_px": {s: int(np.ceil(factor * d)) | 1 for s, d in sizes.items()},
               "separation_px": {s: 0.6 * d for s, d in sizes.items()}}

    invert = bool(best["invert"])
    mm: dict[str, float] = best["minmass"]  # type: ignore[assignment]

    def run(img: np.ndarray) -> pd.DataFrame:
        large = locate(img, "L", invert, factor, mm["L"])
        small = locate(img, "S", invert, factor, mm["S"])
        return _screen(large, small, case.d_large_px / 2)[["x_px", "y_px", "size"]]

    return per_frame(run), setting


# --------------------------------------------------------------------------- the run


def write_overlay(path: Path, img: np.ndarray, truth: pd.DataFrame, det: pd.DataFrame,
                  d_small_px: float, d_large_px: float) -> None:
    """PNG of a frame with the truth (circles: green required, yellow optional) and the
    detections (crosses: cyan small, magenta large)."""
    from PIL import Image, ImageDraw

    im = Image.fromarray(np.clip(np.rint(img * 255), 0, 255).astype(np.uint8)).convert("RGB")
    dr = ImageDraw.Draw(im)
    opt = _optional(truth)
    r_of = {"S": d_small_px / 2, "L": d_large_px / 2}
    for (x, y, s), o in zip(truth[["x_px", "y_px", "size"]].itertuples(index=False), opt,
                            strict=True):
        r = r_of.get(s, d_large_px / 2)
        dr.ellipse([x + 0.5 - r, y + 0.5 - r, x + 0.5 + r, y + 0.5 + r],
                   outline=(255, 255, 0) if o else (0, 255, 0))
    for x, y, s in det[["x_px", "y_px", "size"]].itertuples(index=False):
        c, a = ((0, 255, 255), 4) if s == "S" else ((255, 0, 255), 7)
        dr.line([x + 0.5 - a, y + 0.5, x + 0.5 + a, y + 0.5], fill=c, width=2)
        dr.line([x + 0.5, y + 0.5 - a, x + 0.5, y + 0.5 + a], fill=c, width=2)
    im.save(path)


def run_case(case: Case, detectors: dict[str, Detect],
             tol_factor: float = 0.3, overlay_dir: Path | None = None
             ) -> dict[str, dict[str, object]]:
    """Score every detector on the frames of ``case``; detection time per frame, s.

    The matching tolerance is ``tol_factor * d_small_px``.  A detector that raises is reported
    as failed (its error in the table), not hidden.
    """
    tol = tol_factor * case.d_small_px
    margin = 0.5 * case.d_small_px
    out: dict[str, dict[str, object]] = {}
    for name, det in detectors.items():
        total = FrameScore()
        error = None
        t0 = time.perf_counter()
        try:
            found = det(case.frames)
        except Exception as exc:  # noqa: BLE001 - reported in the table
            error = f"{type(exc).__name__}: {exc}"
            found = []
        seconds = time.perf_counter() - t0
        if overlay_dir is not None and found:
            overlay_dir.mkdir(parents=True, exist_ok=True)
            write_overlay(overlay_dir / f"{case.name}_{name}.png", case.frames[0],
                          case.truths[0], found[0], case.d_small_px, case.d_large_px)
        for img, truth, f in zip(case.frames, case.truths, found, strict=False):
            total = total + score_frame(truth, f, tol, img.shape, margin)
        out[name] = {"score": total.to_dict(), "seconds_per_frame": seconds / len(case.frames),
                     "error": error, "_score": total}
    return out


def _fmt(v: float, nd: int = 4) -> str:
    return "  -   " if v is None or (isinstance(v, float) and np.isnan(v)) else f"{v:.{nd}f}"


def table(results: dict[str, dict[str, dict[str, object]]]) -> str:
    """Plain-text table: family, detector, size, n, precision, recall, RMS px, confusion."""
    head = (f"{'family':<14} {'detector':<9} {'size':<4} {'n_true':>6} {'n_det':>6} "
            f"{'precision':>9} {'recall':>7} {'rms_px':>7} {'confusion':>9} {'s/frame':>8}")
    lines = [head, "-" * len(head)]
    for fam, per in results.items():
        for name, res in per.items():
            if res["error"]:
                lines.append(f"{fam:<14} {name:<9} FAILED: {res['error']}")
                continue
            sc: FrameScore = res["_score"]  # type: ignore[assignment]
            for s, c in sc.sizes.items():
                if not (c.n_truth or c.n_det):
                    continue
                lines.append(f"{fam:<14} {name:<9} {s:<4} {c.n_truth:>6} {c.n_det:>6} "
                             f"{_fmt(c.precision):>9} {_fmt(c.recall):>7} {_fmt(c.rms_px, 3):>7} "
                             f"{_fmt(c.confusion):>9} {res['seconds_per_frame']:>8.3f}")
    return "\n".join(lines)


def _detector_version() -> str:
    """The commit of the repository and whether the detector's files differ from it."""
    import subprocess

    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--",
                                "src/shearseg/imaging/detect"],
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown (no git)"
    return f"{head}{' + uncommitted changes in imaging/detect' if dirty else ''}"


def main(argv: Iterable[str] | None = None) -> int:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from render3d import FAMILIES

    ap = argparse.ArgumentParser(description="Validate bead detection (issue 11).")
    ap.add_argument("--families", default="all",
                    help=f"comma list of {', '.join([*FAMILIES, 'hydrogel', 'synth'])} or 'all'")
    ap.add_argument("--frames", type=int, default=3, help="rendered frames per family")
    ap.add_argument("--quick", action="store_true", help="one rendered frame per family")
    ap.add_argument("--first-packing", type=int, default=0,
                    help="render3d packings from this one on (default 0; e.g. 10 or 20 for "
                         "packings that no rule was made on)")
    ap.add_argument("--json", type=Path, default=None, help="write the scores to this file")
    ap.add_argument("--tol", type=float, default=0.3,
                    help="matching tolerance as a fraction of d_small (default 0.3)")
    ap.add_argument("--overlays", type=Path, default=None,
                    help="write the first frame of each family with truth and detections here")
    ap.add_argument("--no-trackpy", action="store_true")
    ap.add_argument("--with-synth", action="store_true", help="add the project's own renderer")
    args = ap.parse_args(None if argv is None else list(argv))
    n = 1 if args.quick else args.frames
    names = [*FAMILIES, "hydrogel"] + (["synth"] if args.with_synth else [])
    if args.families != "all":
        names = [s.strip() for s in args.families.split(",") if s.strip()]
        unknown = set(names) - {*FAMILIES, "hydrogel", "synth"}
        if unknown:
            ap.error(f"--families: unknown {sorted(unknown)}")
    results: dict[str, dict[str, dict[str, object]]] = {}
    settings: dict[str, object] = {}
    made_s: dict[str, float] = {}
    version = _detector_version()
    print(f"# shearseg detector: {version}")
    for fam in names:
        t0 = time.perf_counter()
        case = (hydrogel_case() if fam == "hydrogel" else synth_case(n) if fam == "synth"
                else render3d_case(fam, n, args.first_packing))
        made = time.perf_counter() - t0
        made_s[fam] = made / len(case.frames)
        dets: dict[str, Detect] = {"shearseg": shearseg_detector(case)}
        if not args.no_trackpy:
            tpd, setting = trackpy_detector(case, args.tol * case.d_small_px,
                                            0.5 * case.d_small_px)
            dets["trackpy"] = tpd
            settings[fam] = setting
        results[fam] = run_case(case, dets, args.tol, args.overlays)
        first = (f" from packing {args.first_packing}"
                 if args.first_packing and fam in FAMILIES else "")
        print(f"# {fam}: {len(case.frames)} frames{first} of {case.frames[0].shape[1]} x "
              f"{case.frames[0].shape[0]} px, d = {case.d_small_px:g} / {case.d_large_px:g} px "
              f"(made in {made:.1f} s); {case.description}", flush=True)
    print(table(results))
    if args.json:
        clean = {f: {d: {k: v for k, v in r.items() if not k.startswith("_")}
                     for d, r in per.items()} for f, per in results.items()}
        from shearseg._io import to_jsonable

        args.json.write_text(json.dumps(to_jsonable({"results": clean,
                                                     "trackpy_settings": settings,
                                                     "render_s_per_frame": made_s,
                                                     "detector_version": version}),
                                        indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
