r"""Trajectories from features: linking per size with a shear-flow predictor, and velocities.

The paper assembles "particle trajectories from the list of particle positions associated with
each image, considering each of the two sizes separately", and takes "the instantaneous velocity
of the particle from the slope of a linear fit over a duration appropriate to the average speed of
the layer". This module does that, in pixels and frames:

1. **Shear profile.** :func:`estimate_shear_profile` measures the mean displacement per frame
   along x as a function of height (``y_px`` bins) from the features alone, without linking: for
   consecutive frames it histograms the x displacements to every same-size feature at nearly the
   same height and takes the mode per bin (the displacement shared by all beads at that height).
2. **Linking.** :func:`link_tracks` links each size separately with ``trackpy.link`` on
   ``x_px, y_px`` (``t_column="frame"``), with a :class:`ShearPredictor` that moves every particle
   by the local ``u(y) dt`` before the search, so the search range only has to cover the
   fluctuations (by default a quarter of the bead diameter). Particle ids are unique across both
   sizes (large ids follow the small ones). Trajectories shorter than ``min_length`` frames
   (stubs) are dropped. ``linker="fast"`` solves the same linking problem (the same predictor,
   search range, memory and objective) with a compiled search of each frame's candidate links
   (a KD-tree where a prediction has many) and a global assignment for the few ambiguous beads
   (:func:`_link_fast`): the same trajectories, several times faster.
3. **Velocity** (:mod:`shearseg.imaging.velocity`). :func:`track_velocities` fits ``x(t)`` and
   ``y(t)`` by a straight line over a centred window of an odd number of frames chosen per point
   from the local speed, so that the displacement over the window is about ``target_disp_px``;
   the slopes are ``vx_px_fr`` and ``vy_px_fr`` (px/frame). For a trajectory linear in time the
   slope is exact; for a quadratic one the centred fit returns the exact derivative at the
   centre.

Input units are pixels and frames.
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, check_columns, check_positive
from .velocity import (
    track_velocities,
    windowed_mean,
    windowed_mean_py,
    windowed_slopes,
    windowed_slopes_py,
)

__all__ = [
    "ShearPredictor",
    "TrackScore",
    "TrackSummary",
    "estimate_shear_profile",
    "evaluate_tracks",
    "link_tracks",
    "summarize_tracks",
    "track_velocities",
    "windowed_mean",
    "windowed_mean_py",
    "windowed_slopes",
    "windowed_slopes_py",
]

log = logging.getLogger("shearseg.track")

FEATURE_REQUIRED = ("frame", "x_px", "y_px", "size")


# --- the shear profile and the predictor -------------------------------------------------------


@dataclass
class ShearPredictor:
    """Predicts positions in a flow along x that depends on height: ``x += u(y) dt``.

    Parameters
    ----------
    y_px : array_like
        Bin centres (heights in the image), px, increasing.
    u_px_fr : array_like
        Displacement along x per frame at each bin centre, px/frame (linearly interpolated,
        constant beyond the ends).

    Examples
    --------
    >>> p = ShearPredictor([0.0, 100.0], [0.0, 2.0])
    >>> p.u(np.array([50.0, 200.0])).tolist()
    [1.0, 2.0]
    """

    y_px: NDArray[np.float64]
    u_px_fr: NDArray[np.float64]
    n_samples: NDArray[np.int64] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.y_px = np.asarray(self.y_px, dtype=float)
        self.u_px_fr = np.asarray(self.u_px_fr, dtype=float)
        if self.y_px.ndim != 1 or self.y_px.shape != self.u_px_fr.shape or self.y_px.size < 1:
            raise InputError("ShearPredictor: y_px and u_px_fr must be 1-D of equal length >= 1")
        if not (np.all(np.isfinite(self.y_px)) and np.all(np.isfinite(self.u_px_fr))):
            raise InputError("ShearPredictor: y_px and u_px_fr must be finite")
        if np.any(np.diff(self.y_px) <= 0):
            raise InputError("ShearPredictor: y_px must be increasing")

    @classmethod
    def still(cls) -> ShearPredictor:
        """No motion (plain nearest-neighbour linking)."""
        return cls(np.array([0.0]), np.array([0.0]))

    def u(self, y_px: ArrayLike) -> NDArray[np.float64]:
        """Displacement along x per frame at height ``y_px``, px/frame."""
        return np.interp(np.asarray(y_px, dtype=float), self.y_px, self.u_px_fr)

    def predict(self, t1: float, particles: Any) -> NDArray[np.float64]:
        """trackpy predictor interface: positions of ``particles`` at frame ``t1``.

        ``particles`` are trackpy points with ``pos`` = ``(x_px, y_px)`` and ``t`` (frame).
        """
        pts = list(particles)
        if not pts:
            return np.empty((0, 2))
        pos = np.array([p.pos for p in pts], dtype=float)
        dt = t1 - np.array([p.t for p in pts], dtype=float)
        out = pos.copy()
        out[:, 0] += self.u(pos[:, 1]) * dt
        return out

    def report(self) -> str:
        """A readable table of the profile."""
        lines = ["  y_px   u_px_fr"]
        for y, u in zip(self.y_px, self.u_px_fr, strict=True):
            lines.append(f"{y:6.1f}  {u:8.3f}")
        return "\n".join(lines)


def estimate_shear_profile(
    features: pd.DataFrame,
    bin_px: float,
    max_disp_px: float,
    dy_tol_px: float | None = None,
    max_pairs: int = 200,
    hist_step_px: float = 0.25,
) -> ShearPredictor:
    """Displacement along x per frame versus height, from unlinked features.

    Parameters
    ----------
    features : DataFrame
        ``frame, x_px, y_px, size``.
    bin_px : float
        Height of the bins, px.
    max_disp_px : float
        Largest displacement along x between two frames that is looked for, px/frame.
    dy_tol_px : float, optional
        Largest change of height between two frames, px (default ``bin_px / 4``).
    max_pairs : int
        Largest number of consecutive frame pairs used (evenly spread).
    hist_step_px : float
        Resolution of the displacement histograms, px.

    Returns
    -------
    ShearPredictor
        One point per bin, at the mean height of the beads in the bin; bins without a clear
        peak take the value of the nearest bin with one; all zero when no consecutive frames
        exist.
    """
    from scipy.spatial import cKDTree

    check_positive("bin_px", bin_px)
    check_positive("max_disp_px", max_disp_px)
    dy_tol = bin_px / 4 if dy_tol_px is None else check_positive("dy_tol_px", dy_tol_px)
    frames = np.unique(features["frame"].to_numpy())
    consecutive = frames[:-1][np.diff(frames) == 1]
    if consecutive.size == 0:
        return ShearPredictor.still()
    if consecutive.size > max_pairs:
        consecutive = consecutive[np.linspace(0, consecutive.size - 1, max_pairs).astype(int)]
    y_all = features["y_px"].to_numpy(float)
    y0, y1 = float(y_all.min()), float(y_all.max())
    nb = max(int(math.ceil((y1 - y0) / bin_px)), 1)
    edges = y0 + bin_px * np.arange(nb + 1)
    nh = int(math.ceil(2 * max_disp_px / hist_step_px)) + 1
    hist = np.zeros((nb, nh))
    ysum = np.zeros(nb)
    ycount = np.zeros(nb)
    by_frame = dict(tuple(features.groupby("frame", sort=False)))
    for f in consecutive:
        a, b = by_frame[f], by_frame[f + 1]
        for size in ("S", "L"):
            pa = a.loc[a["size"] == size, ["x_px", "y_px"]].to_numpy(float)
            pb = b.loc[b["size"] == size, ["x_px", "y_px"]].to_numpy(float)
            if len(pa) == 0 or len(pb) == 0:
                continue
            tree = cKDTree(pb)
            for i, js in enumerate(tree.query_ball_point(pa, max_disp_px + dy_tol)):
                if not js:
                    continue
                d = pb[js] - pa[i]
                ok = (np.abs(d[:, 1]) <= dy_tol) & (np.abs(d[:, 0]) <= max_disp_px)
                if not ok.any():
                    continue
                k = min(int((pa[i, 1] - y0) / bin_px), nb - 1)
                h = np.round((d[ok, 0] + max_disp_px) / hist_step_px).astype(int)
                np.add.at(hist[k], np.clip(h, 0, nh - 1), 1.0)
                ysum[k] += pa[i, 1]
                ycount[k] += 1
    # mode of each histogram, refined by the mean within +-2 steps of the peak
    centres = -max_disp_px + hist_step_px * np.arange(nh)
    counts = hist.sum(axis=1)
    u = np.full(nb, np.nan)
    smooth = hist.copy()
    smooth[:, 1:-1] = hist[:, :-2] + hist[:, 1:-1] + hist[:, 2:]
    for k in range(nb):
        if counts[k] < 5:
            continue
        j = int(np.argmax(smooth[k]))
        lo, hi = max(j - 2, 0), min(j + 3, nh)
        w = hist[k, lo:hi]
        if w.sum() > 0:
            u[k] = float((w * centres[lo:hi]).sum() / w.sum())
    # each bin stands at the mean height of its beads (not at its geometric centre)
    yc = np.where(ycount > 0, ysum / np.maximum(ycount, 1), 0.5 * (edges[:-1] + edges[1:]))
    good = np.isfinite(u)
    if not good.any():
        return ShearPredictor.still()
    # fill empty bins from the nearest measured bin
    idx = np.flatnonzero(good)
    nearest = idx[np.abs(np.arange(nb)[:, None] - idx[None, :]).argmin(axis=1)]
    u = u[nearest]
    yc = np.maximum.accumulate(yc)  # strictly increasing, as bins are disjoint
    yc = yc + 1e-9 * np.arange(nb)
    return ShearPredictor(yc, u, counts.astype(np.int64))


# --- linking -----------------------------------------------------------------------------------


def link_tracks(
    features: pd.DataFrame,
    search_range_px: float | None = None,
    memory: int = 2,
    min_length: int = 10,
    predictor: ShearPredictor | str | None = "shear",
    target_disp_px: float = 3.0,
    max_window: int = 41,
    max_disp_px: float | None = None,
    linker: str = "trackpy",
) -> pd.DataFrame:
    """Link features into trajectories, each size separately, and add velocities.

    Parameters
    ----------
    features : DataFrame
        Features table ``frame, x_px, y_px, size`` (+ any columns, kept).
    search_range_px : float, optional
        Largest distance a bead may move between frames *after* the prediction, px. Default a
        quarter of each size's diameter (from ``features.attrs["shearseg"]``, or from
        ``r_px``), so neighbours (one diameter apart) are never confused.
    memory : int
        Frames a bead may vanish and still keep its identity.
    min_length : int
        Trajectories with fewer points are dropped (stubs).
    predictor : ShearPredictor, "shear", "none" or None
        ``"shear"`` estimates a :class:`ShearPredictor` from the features
        (:func:`estimate_shear_profile`); ``"none"``/None links without prediction.
    target_disp_px, max_window : float, int
        Passed to :func:`track_velocities`.
    max_disp_px : float, optional
        Largest displacement per frame looked for by the shear estimate, px/frame (default
        the small diameter).
    linker : "trackpy" or "fast"
        ``"trackpy"`` (default, the reference): ``trackpy.link`` with the predictor and
        ``filter_stubs``. ``"fast"``: the same linking problem solved by :func:`_link_fast`
        (candidates by a compiled search, unambiguous pairs linked directly, the rest by a
        global assignment), the same trajectories on clean data at a fraction of the time.

    Returns
    -------
    DataFrame
        Tracks table: the features columns plus ``particle`` (int64, unique across sizes),
        ``vx_px_fr`` and ``vy_px_fr`` (px/frame, NaN where not computed), sorted by particle and
        frame; ``attrs["shearseg"]`` gains ``link`` (the settings and the shear profile used).

    Examples
    --------
    >>> import pandas as pd
    >>> f = pd.DataFrame({"frame": np.repeat(np.arange(12), 2),
    ...                   "x_px": np.ravel([[10 + 1.5 * t, 10.0] for t in range(12)]),
    ...                   "y_px": np.tile([50.0, 150.0], 12), "size": "S", "r_px": 15.0})
    >>> t = link_tracks(f, min_length=5)
    >>> t.groupby("particle").size().tolist()
    [12, 12]
    >>> t.groupby("particle").vx_px_fr.median().round(3).tolist()   # NaN at the two ends
    [1.5, 0.0]
    """
    check_columns(features.columns, FEATURE_REQUIRED, "features")
    if linker not in ("trackpy", "fast"):
        raise InputError(f"linker = {linker!r}: expected 'trackpy' or 'fast'")
    if memory < 0 or int(memory) != memory:
        raise InputError(f"memory = {memory!r}: expected an int >= 0 (frames)")
    if min_length < 1 or int(min_length) != min_length:
        raise InputError(f"min_length = {min_length!r}: expected an int >= 1 (frames)")
    if search_range_px is not None:
        check_positive("search_range_px", search_range_px)
    bad_sizes = set(features["size"].astype(str).unique()) - {"S", "L"}
    if bad_sizes:
        raise InputError(f"features: size must be 'S' or 'L', found {sorted(bad_sizes)}")
    for col in ("x_px", "y_px"):
        if not np.all(np.isfinite(features[col].to_numpy(float))):
            raise InputError(f"features: column {col} has NaN or infinite values")
    attrs = dict(features.attrs.get("shearseg", {}) or {})
    diam = _diameters(features, attrs, search_range_px)
    if predictor == "shear":
        md = max_disp_px if max_disp_px is not None else diam["S"]
        pred = estimate_shear_profile(features, bin_px=diam["S"], max_disp_px=md)
    elif predictor in (None, "none"):
        pred = ShearPredictor.still()
    elif isinstance(predictor, ShearPredictor):
        pred = predictor
    else:
        raise InputError(f"predictor = {predictor!r}: expected 'shear', 'none' or ShearPredictor")

    parts = []
    next_id = 0
    for size in ("S", "L"):
        f = features[features["size"] == size]
        if f.empty:
            continue
        sr = search_range_px if search_range_px is not None else 0.25 * diam[size]
        if linker == "fast":
            f = f.sort_values("frame", kind="mergesort").reset_index(drop=True)
            pid = _link_fast(f["frame"].to_numpy(np.int64),
                             f[["x_px", "y_px"]].to_numpy(np.float64), sr, int(memory), pred)
            counts = np.bincount(pid)
            keep = counts[pid] >= int(min_length)
            if not keep.any():
                continue
            linked = f[keep].reset_index(drop=True)
            linked["particle"] = pid[keep]
            ids, inv = np.unique(linked["particle"].to_numpy(), return_inverse=True)
            linked["particle"] = (inv + next_id).astype(np.int64)
            next_id += len(ids)
            parts.append(linked)
            continue
        import trackpy as tp

        tp.quiet()
        with warnings.catch_warnings():
            # trackpy 0.7 calls DataFrame.sort_values(inplace=True), deprecated in pandas 3
            warnings.filterwarnings("ignore", message=".*inplace keyword.*")
            linked = tp.link(
                f.reset_index(drop=True), sr, pos_columns=["x_px", "y_px"], t_column="frame",
                memory=int(memory), predictor=pred.predict, adaptive_stop=0.1 * sr,
                adaptive_step=0.9,
            )
            linked = tp.filter_stubs(linked, int(min_length)).reset_index(drop=True)
        if linked.empty:
            continue
        ids, inv = np.unique(linked["particle"].to_numpy(), return_inverse=True)
        linked["particle"] = (inv + next_id).astype(np.int64)
        next_id += len(ids)
        parts.append(linked)
    if parts:
        tracks = pd.concat(parts, ignore_index=True)
    else:
        tracks = features.iloc[:0].copy()
        tracks["particle"] = np.empty(0, np.int64)
    tracks = tracks.sort_values(["particle", "frame"], kind="mergesort").reset_index(drop=True)
    tracks = track_velocities(tracks, target_disp_px=target_disp_px, max_window=max_window)
    attrs["link"] = {
        "search_range_px": search_range_px, "memory": int(memory), "min_length": int(min_length),
        "predictor_y_px": pred.y_px.tolist(), "predictor_u_px_fr": pred.u_px_fr.tolist(),
        "target_disp_px": float(target_disp_px), "max_window": int(max_window),
        "linker": linker,
    }
    tracks.attrs["shearseg"] = attrs
    return tracks


def _link_fast(
    frame: NDArray[np.int64],
    pos: NDArray[np.float64],
    search_range: float,
    memory: int,
    pred: ShearPredictor,
) -> NDArray[np.int64]:
    """Track ids of the features of one size, frame by frame (``frame`` sorted, stable).

    The same problem as ``trackpy.link``: at each frame (level), the candidates are the
    trajectories seen in the last ``memory + 1`` levels, moved to this frame by ``pred``; a
    candidate may take a feature within ``search_range`` of its prediction, each feature at
    most one candidate, and the links minimise the sum of squared displacements with a
    candidate left unlinked costing ``search_range**2`` (trackpy's null link). Unambiguous
    pairs (a candidate with a single feature in range that no other candidate reaches) are
    linked directly; what remains is solved by ``scipy.optimize.linear_sum_assignment``.
    Features that are not taken start new trajectories, numbered in order of appearance.
    The candidate links of a level come from :func:`_candidates`.

    The levels whose links are all unambiguous and found by the compiled scan (nearly all)
    run in one compiled loop (:func:`_levels_simple`); it hands a level that needs the
    assignment or the KD-tree back to :func:`_link_level`, the per-level code of the readable
    reference :func:`_link_fast_py`, and goes on after it. The same ids as the reference (its
    Python loop cost about 0.2 ms a frame).
    """
    ids, bounds, sr, null_cost, k_query, state = _link_start(frame, search_range)
    py = np.ascontiguousarray(pred.y_px, dtype=np.float64)
    pu = np.ascontiguousarray(pred.u_px_fr, dtype=np.float64)
    frame = np.ascontiguousarray(frame, dtype=np.int64)
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    lvl, n_levels = 0, len(bounds) - 1
    while lvl < n_levels:
        lvl, *st = _levels_simple(frame, pos, bounds, lvl, *state, ids, py, pu, sr, k_query,
                                  int(memory))
        state = (st[0], st[1], st[2], st[3], int(st[4]))
        if lvl < n_levels:  # a level that needs the assignment or the KD-tree
            state = _link_level(frame, pos, bounds, lvl, state, ids, sr, null_cost, k_query,
                                int(memory), pred)
            lvl += 1
    return ids


def _link_start(frame: NDArray[np.int64], search_range: float
                ) -> tuple[NDArray[np.int64], NDArray[np.int64], float, float, int,
                           tuple[Any, ...]]:
    """What :func:`_link_fast` and its reference :func:`_link_fast_py` start from: the ids
    to fill, the levels' bounds in ``frame``, the search bound, the null link's cost, the
    candidates per query and the empty sources ``(s_pos, s_t, s_lvl, s_id, next_id)``."""
    ids = np.empty(len(frame), np.int64)
    # (no features: no level)
    bounds = (np.flatnonzero(np.r_[True, frame[1:] != frame[:-1], True]) if len(frame)
              else np.zeros(1, np.int64))
    sr = float(search_range) + 1e-7  # trackpy's bound (its KD-tree query is strict)
    null_cost = float(search_range) ** 2
    # live trajectories (the sources): last position, last frame, last level, id
    state: tuple[Any, ...] = (np.empty((0, 2)), np.empty(0), np.empty(0, np.int64),
                              np.empty(0, np.int64), 0)
    return ids, bounds, sr, null_cost, 4, state


def _link_level(frame: NDArray[np.int64], pos: NDArray[np.float64], bounds: NDArray[np.int64],
                lvl: int, state: tuple[Any, ...], ids: NDArray[np.int64], sr: float,
                null_cost: float, k_query: int, memory: int, pred: ShearPredictor
                ) -> tuple[Any, ...]:
    """One level of :func:`_link_fast_py`'s loop: writes the level's ids into ``ids`` and
    returns the sources ``(s_pos, s_t, s_lvl, s_id, next_id)`` for the next level."""
    from scipy.optimize import linear_sum_assignment

    s_pos, s_t, s_lvl, s_id, next_id = state
    a, b = int(bounds[lvl]), int(bounds[lvl + 1])
    t = float(frame[a])
    dest = pos[a:b]
    nd = b - a
    take = np.full(nd, -1, np.int64)  # source index linked to each feature
    ns = len(s_id)
    if ns:
        p = s_pos.copy()
        p[:, 0] += pred.u(p[:, 1]) * (t - s_t)
        rows_i, rows_j, rows_d, ncand = _candidates(p, dest, sr, k_query)
        dcount = np.bincount(rows_j, minlength=nd)
        simple = (ncand[rows_i] == 1) & (dcount[rows_j] == 1)
        take[rows_j[simple]] = rows_i[simple]
        amb = ~simple
        if amb.any():
            ai, ainv = np.unique(rows_i[amb], return_inverse=True)
            aj, jinv = np.unique(rows_j[amb], return_inverse=True)
            cost = np.full((len(ai), len(aj) + len(ai)), 1e18)
            cost[ainv, jinv] = rows_d[amb] ** 2
            cost[np.arange(len(ai)), len(aj) + np.arange(len(ai))] = null_cost
            r, c = linear_sum_assignment(cost)
            linked = c < len(aj)
            take[aj[c[linked]]] = ai[r[linked]]
    fresh = take < 0
    ids_here = np.empty(nd, np.int64)
    ids_here[~fresh] = s_id[take[~fresh]]
    ids_here[fresh] = next_id + np.arange(int(fresh.sum()))
    next_id += int(fresh.sum())
    ids[a:b] = ids_here
    # sources for the next level: this level's features plus the unlinked ones still in
    # memory (trackpy: a trajectory last seen at level L is a candidate up to L + 1 + memory)
    if ns:
        used = np.zeros(ns, bool)
        used[take[~fresh]] = True
        alive = ~used & (lvl - s_lvl <= memory)
    else:
        alive = np.zeros(0, bool)
    return (np.concatenate([s_pos[alive], dest]), np.concatenate([s_t[alive], np.full(nd, t)]),
            np.concatenate([s_lvl[alive], np.full(nd, lvl, np.int64)]),
            np.concatenate([s_id[alive], ids_here]), next_id)


@numba.njit(cache=True, nogil=True)
def _levels_simple(frame: NDArray[np.int64], pos: NDArray[np.float64], bounds: NDArray[np.int64],
                   lvl0: int, s_pos: NDArray[np.float64], s_t: NDArray[np.float64],
                   s_lvl: NDArray[np.int64], s_id: NDArray[np.int64], next_id: int,
                   ids: NDArray[np.int64], pred_y: NDArray[np.float64],
                   pred_u: NDArray[np.float64], sr: float, k_query: int, memory: int
                   ) -> tuple[int, NDArray[np.float64], NDArray[np.float64], NDArray[np.int64],
                              NDArray[np.int64], int]:
    """:func:`_link_fast_py`'s loop from level ``lvl0`` while every link of a level is
    unambiguous and found by :func:`_pairs_within`: writes those levels' ids into ``ids`` and
    returns the first level it did not do (the number of levels when none is left) with the
    sources at that level. A level it returns at is left untouched (its ids and the sources)."""
    n_levels = bounds.shape[0] - 1
    for lvl in range(lvl0, n_levels):
        a, b = bounds[lvl], bounds[lvl + 1]
        t = float(frame[a])
        dest = pos[a:b]
        nd = b - a
        ns = s_id.shape[0]
        take = np.full(nd, -1, np.int64)
        if ns:
            p = s_pos.copy()
            # the same operations as pred.u (np.interp) and the reference's update
            p[:, 0] += np.interp(p[:, 1], pred_y, pred_u) * (t - s_t)
            ri, rj, rd, many = _pairs_within(p, dest, sr, k_query)
            if many:
                return lvl, s_pos, s_t, s_lvl, s_id, next_id
            ncand = np.zeros(ns, np.int64)
            dcount = np.zeros(nd, np.int64)
            for k in range(ri.shape[0]):
                ncand[ri[k]] += 1
                dcount[rj[k]] += 1
            for k in range(ri.shape[0]):
                if ncand[ri[k]] != 1 or dcount[rj[k]] != 1:
                    return lvl, s_pos, s_t, s_lvl, s_id, next_id
            for k in range(ri.shape[0]):
                take[rj[k]] = ri[k]
        ids_here = np.empty(nd, np.int64)
        used = np.zeros(ns, np.bool_)
        for j in range(nd):
            if take[j] >= 0:
                ids_here[j] = s_id[take[j]]
                used[take[j]] = True
            else:
                ids_here[j] = next_id
                next_id += 1
            ids[a + j] = ids_here[j]
        n_alive = 0
        for i in range(ns):
            if not used[i] and lvl - s_lvl[i] <= memory:
                n_alive += 1
        m = n_alive + nd
        q_pos = np.empty((m, 2))
        q_t = np.empty(m)
        q_lvl = np.empty(m, np.int64)
        q_id = np.empty(m, np.int64)
        k = 0
        for i in range(ns):
            if not used[i] and lvl - s_lvl[i] <= memory:
                q_pos[k, 0] = s_pos[i, 0]
                q_pos[k, 1] = s_pos[i, 1]
                q_t[k] = s_t[i]
                q_lvl[k] = s_lvl[i]
                q_id[k] = s_id[i]
                k += 1
        for j in range(nd):
            q_pos[k, 0] = dest[j, 0]
            q_pos[k, 1] = dest[j, 1]
            q_t[k] = t
            q_lvl[k] = lvl
            q_id[k] = ids_here[j]
            k += 1
        s_pos, s_t, s_lvl, s_id = q_pos, q_t, q_lvl, q_id
    return n_levels, s_pos, s_t, s_lvl, s_id, next_id


def _link_fast_py(
    frame: NDArray[np.int64],
    pos: NDArray[np.float64],
    search_range: float,
    memory: int,
    pred: ShearPredictor,
) -> NDArray[np.int64]:
    """Readable reference of :func:`_link_fast`: every level in Python (numpy and scipy),
    by :func:`_link_level`. Track ids of the features of one size, frame by frame (``frame``
    sorted, stable); the problem is stated in :func:`_link_fast`."""
    ids, bounds, sr, null_cost, k_query, state = _link_start(frame, search_range)
    for lvl in range(len(bounds) - 1):
        state = _link_level(frame, pos, bounds, lvl, state, ids, sr, null_cost, k_query,
                            int(memory), pred)
    return ids


@numba.njit(cache=True, nogil=True)
def _pairs_within(p: NDArray[np.float64], dest: NDArray[np.float64], sr: float, k_query: int
                  ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], bool]:
    """The pairs (source ``i``, feature ``j``) with ``dx**2 + dy**2 < sr**2``, by source, and
    their distances ``sqrt(dx**2 + dy**2)``: the squared distance summed, compared and rooted as
    cKDTree's query does for ``p=2``, so the same bits. The features are sorted by ``y`` once
    and each source looks at those within ``sr + 1`` px of its height. Last: True when a source
    has ``k_query`` or more features in range while there are more than ``k_query`` features
    (then cKDTree's path, :func:`_candidates_kdtree`, is taken for the level)."""
    ns = p.shape[0]
    nd = dest.shape[0]
    order = np.argsort(dest[:, 1], kind="mergesort")
    ys = np.empty(nd)
    for m in range(nd):
        ys[m] = dest[order[m], 1]
    sr2 = sr * sr
    lo = np.searchsorted(ys, p[:, 1] - (sr + 1.0))
    hi = np.searchsorted(ys, p[:, 1] + (sr + 1.0), side="right")
    cap = 0
    for i in range(ns):
        cap += hi[i] - lo[i]
    ri = np.empty(cap, np.int64)
    rj = np.empty(cap, np.int64)
    rd = np.empty(cap)
    n = 0
    many = False
    for i in range(ns):
        c = 0
        for m in range(lo[i], hi[i]):
            j = order[m]
            dx = p[i, 0] - dest[j, 0]
            dy = p[i, 1] - dest[j, 1]
            d2 = dx * dx + dy * dy
            if d2 < sr2:
                ri[n] = i
                rj[n] = j
                rd[n] = np.sqrt(d2)
                n += 1
                c += 1
        if c >= k_query and k_query < nd:
            many = True
    return ri[:n], rj[:n], rd[:n], many


def _candidates(p: NDArray[np.float64], dest: NDArray[np.float64], sr: float, k_query: int
                ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64],
                           NDArray[np.int64]]:
    """The candidate links of one level: source rows, feature rows, distances (px) and the
    number of candidates of each source, as :func:`_candidates_kdtree` finds them (the same
    pairs and distances, in another order, which :func:`_link_fast` does not depend on).

    A compiled scan (:func:`_pairs_within`; 0.02 against 0.2 ms a level of ~280 beads for the
    KD-tree's build and query); a level where a source has ``k_query`` or more candidates goes
    to the KD-tree (its distances there come from ``np.hypot``)."""
    ri, rj, rd, many = _pairs_within(p, dest, sr, k_query)
    if many:
        return _candidates_kdtree(p, dest, sr, k_query)
    return ri, rj, rd, np.bincount(ri, minlength=len(p))


def _candidates_kdtree(p: NDArray[np.float64], dest: NDArray[np.float64], sr: float,
                       k_query: int) -> tuple[NDArray[np.int64], NDArray[np.int64],
                                              NDArray[np.float64], NDArray[np.int64]]:
    """Readable reference of :func:`_candidates`: cKDTree's ``k_query`` nearest features within
    ``sr`` of each source, and all of them (``query_ball_point``) for a source whose
    ``k_query`` nearest are all in range."""
    from scipy.spatial import cKDTree

    ns, nd = len(p), len(dest)
    tree = cKDTree(dest)
    k = min(k_query, nd)
    dist, j = tree.query(p, k=k, distance_upper_bound=sr)
    dist = dist.reshape(ns, k)
    j = j.reshape(ns, k)
    ok = np.isfinite(dist)
    ncand = ok.sum(axis=1)
    full = np.flatnonzero(ncand == k) if k < nd else np.empty(0, np.int64)
    rows_i = np.repeat(np.arange(ns), ncand)
    rows_j = j[ok]
    rows_d = dist[ok]
    if full.size:  # more candidates than queried: take them all
        extra = tree.query_ball_point(p[full], sr)
        keep = ~np.isin(rows_i, full)
        ei = np.concatenate([np.full(len(e), i) for i, e in zip(full, extra, strict=True)])
        ej = np.concatenate([np.asarray(e, np.int64) for e in extra])
        ed = np.hypot(*(dest[ej] - p[ei]).T)
        rows_i = np.r_[rows_i[keep], ei]
        rows_j = np.r_[rows_j[keep], ej]
        rows_d = np.r_[rows_d[keep], ed]
        ncand = np.bincount(rows_i, minlength=ns)
    return rows_i, rows_j, rows_d, ncand


def _diameters(
    features: pd.DataFrame, attrs: dict[str, Any], search_range_px: float | None = None
) -> dict[str, float]:
    out: dict[str, float] = {}
    for size, key in (("S", "d_small_px"), ("L", "d_large_px")):
        d = attrs.get(key)
        if d is None and "r_px" in features.columns:
            r = features.loc[features["size"] == size, "r_px"]
            d = 2 * float(r.median()) if len(r) else None
        out[size] = float(d) if d else math.nan
    if math.isnan(out["S"]) and math.isnan(out["L"]):
        if search_range_px is not None:
            return {"S": 4.0 * search_range_px, "L": 4.0 * search_range_px}
        raise InputError(
            "features: bead diameters unknown (no d_small_px/d_large_px in the table metadata "
            "and no r_px column); give d_small_px and d_large_px (in the metadata) "
            "or search_range_px"
        )
    out["S"] = out["S"] if not math.isnan(out["S"]) else out["L"] / 2
    out["L"] = out["L"] if not math.isnan(out["L"]) else out["S"] * 2
    return out


# --- summaries and scores ----------------------------------------------------------------------


@dataclass(frozen=True)
class TrackSummary:
    """Counts and lengths of trajectories per size.

    Attributes
    ----------
    n_tracks : dict
        Trajectories per size.
    median_length_fr : dict
        Median number of points per trajectory, frames.
    n_points : dict
        Linked features per size.
    velocity_fraction : float
        Fraction of points with a velocity.
    """

    n_tracks: dict[str, int]
    median_length_fr: dict[str, float]
    n_points: dict[str, int]
    velocity_fraction: float

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (what ``shearseg track`` prints)."""
        from .._io import to_jsonable

        return dict(to_jsonable({"tracks": self.n_tracks,
                                 "median_length_fr": self.median_length_fr,
                                 "points": self.n_points,
                                 "velocity_fraction": self.velocity_fraction}))

    def summary(self) -> dict[str, Any]:
        """Deprecated: use :meth:`to_dict`."""
        import warnings

        warnings.warn("TrackSummary.summary() is deprecated; use to_dict()", DeprecationWarning,
                      stacklevel=2)
        return self.to_dict()

    def report(self) -> str:
        """A readable report."""
        lines = ["size  tracks  points  median_length_fr"]
        for s in ("S", "L"):
            lines.append(f"{s:>4}  {self.n_tracks[s]:6d}  {self.n_points[s]:6d}  "
                         f"{self.median_length_fr[s]:16.1f}")
        lines.append(f"velocity computed for {100 * self.velocity_fraction:.1f} % of points")
        return "\n".join(lines)

    def __repr__(self) -> str:
        return self.report()


def summarize_tracks(tracks: pd.DataFrame) -> TrackSummary:
    """Counts of trajectories, points and lengths per size."""
    check_columns(tracks.columns, ("particle", "frame", "size"), "tracks")
    n_tracks, med, pts = {}, {}, {}
    for s in ("S", "L"):
        t = tracks[tracks["size"] == s]
        lengths = t.groupby("particle").size()
        n_tracks[s] = int(len(lengths))
        med[s] = float(lengths.median()) if len(lengths) else math.nan
        pts[s] = int(len(t))
    vf = float(np.isfinite(tracks["vx_px_fr"]).mean()) if "vx_px_fr" in tracks and len(tracks) \
        else 0.0
    return TrackSummary(n_tracks, med, pts, vf)


@dataclass
class TrackScore:
    """Trajectories recovered from ground truth.

    Attributes
    ----------
    n_true : int
        True trajectories scored (see :func:`evaluate_tracks`).
    recovered : int
        Those followed by one detected trajectory over at least ``coverage`` of their frames,
        with no other true bead ever assigned to that detected trajectory.
    swaps : int
        Detected trajectories that were matched to more than one true bead (identity swaps).
    velocity_rms_px_fr : float
        RMS error of ``vx_px_fr`` against the true displacement per frame, px/frame.
    """

    n_true: int
    recovered: int
    swaps: int
    velocity_rms_px_fr: float

    @property
    def fraction(self) -> float:
        """Fraction of true trajectories recovered."""
        return self.recovered / self.n_true if self.n_true else 1.0

    def report(self) -> str:
        """A readable report."""
        return (f"{self.recovered} of {self.n_true} trajectories recovered "
                f"({100 * self.fraction:.2f} %), {self.swaps} identity swap(s), velocity RMS "
                f"error {self.velocity_rms_px_fr:.4f} px/frame")

    def __repr__(self) -> str:
        return self.report()


def evaluate_tracks(
    tracks: pd.DataFrame,
    truth: pd.DataFrame,
    max_dist_px: float = 5.0,
    coverage: float = 0.9,
    period_px: float | None = None,
    margin_px: float = 0.0,
) -> TrackScore:
    """Score trajectories against ground truth (``frame, x_px, y_px, size, particle``).

    Each detection is matched to the nearest true bead of the same frame within ``max_dist_px``
    (x modulo ``period_px`` when given). A true trajectory is scored when it stays farther than
    ``margin_px`` from the left and right frame edges in all its frames (beads that leave the
    window are not expected to keep their identity); it is *recovered* when a single detected
    trajectory covers at least ``coverage`` of its frames and that detected trajectory is never
    matched to another true bead.
    """
    from scipy.spatial import cKDTree

    check_columns(tracks.columns, ("frame", "x_px", "y_px", "particle"), "tracks")
    check_columns(truth.columns, ("frame", "x_px", "y_px", "particle"), "truth")
    width = period_px
    if margin_px > 0 and width is None:
        shape = (tracks.attrs.get("shearseg", {}) or {}).get("frame_shape")
        width = float(shape[1]) if shape else None
    rows = []
    tgroups = dict(tuple(truth.groupby("frame", sort=False)))
    for frame, d in tracks.groupby("frame", sort=False):
        t = tgroups.get(frame)
        if t is None or t.empty:
            continue
        tp = np.array(t[["x_px", "y_px"]], dtype=float)
        dp = np.array(d[["x_px", "y_px"]], dtype=float)
        if period_px is not None:
            tp[:, 0] %= period_px
            dp[:, 0] %= period_px
            lo = min(tp[:, 1].min(), dp[:, 1].min())
            tp[:, 1] -= lo
            dp[:, 1] -= lo
            span = max(tp[:, 1].max(), dp[:, 1].max()) + 2 * max_dist_px + 1
            tree = cKDTree(tp, boxsize=[period_px, span])
        else:
            tree = cKDTree(tp)
        dist, j = tree.query(dp, distance_upper_bound=max_dist_px)
        ok = np.isfinite(dist)
        rows.append(pd.DataFrame({
            "frame": frame, "det": d["particle"].to_numpy()[ok],
            "true": t["particle"].to_numpy()[j[ok]],
            "vx": d["vx_px_fr"].to_numpy()[ok] if "vx_px_fr" in d else np.nan,
        }))
    m = pd.concat(rows, ignore_index=True) if rows else pd.DataFrame(
        {"frame": [], "det": [], "true": [], "vx": []})
    # true displacement per frame (centred difference of the truth, x unwrapped)
    tr = truth.sort_values(["particle", "frame"]).copy()
    x = tr["x_px"].to_numpy(float)
    same = tr["particle"].to_numpy()[1:] == tr["particle"].to_numpy()[:-1]
    dx = np.diff(x)
    if period_px is not None:
        dx = (dx + 0.5 * period_px) % period_px - 0.5 * period_px
    fwd = np.where(same, dx, np.nan)
    v_true = np.nanmean(np.vstack([np.r_[fwd, np.nan], np.r_[np.nan, fwd]]), axis=0) \
        if len(x) > 1 else np.full(len(x), np.nan)
    tr["v_true"] = v_true
    # which true trajectories are scored
    if margin_px > 0 and width is not None:
        xe = truth["x_px"].to_numpy(float)
        inside = (xe >= margin_px) & (xe <= width - 1 - margin_px)
        scored = truth.assign(inside=inside).groupby("particle")["inside"].all()
        scored = set(scored[scored].index)
    else:
        scored = set(truth["particle"].unique())
    n_frames_true = truth.groupby("particle").size()
    det_owners = m.groupby("det")["true"].nunique()
    swaps = int((det_owners > 1).sum())
    recovered = 0
    for p, g in m[m["true"].isin(scored)].groupby("true"):
        counts = g["det"].value_counts()
        best = counts.index[0]
        if counts.iloc[0] >= coverage * n_frames_true[p] and det_owners[best] == 1:
            recovered += 1
    mv = m.merge(tr[["frame", "particle", "v_true"]], left_on=["frame", "true"],
                 right_on=["frame", "particle"], how="left")
    err = (mv["vx"] - mv["v_true"]).to_numpy(float)
    err = err[np.isfinite(err)]
    vrms = float(np.sqrt(np.mean(err**2))) if err.size else math.nan
    return TrackScore(n_true=len(scored), recovered=recovered, swaps=swaps,
                      velocity_rms_px_fr=vrms)
