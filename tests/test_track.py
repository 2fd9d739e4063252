"""Tracking: windowed slopes vs reference and exact derivatives, the shear predictor, linking
per size (unique ids, stubs, no swaps), detect -> track on a synthetic experiment, the command."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from shearseg import InputError
from shearseg.cli import main
from shearseg.imaging.detect import detect_frames
from shearseg.imaging.synth import SyntheticExperiment
from shearseg.imaging.track import (
    ShearPredictor,
    estimate_shear_profile,
    evaluate_tracks,
    link_tracks,
    summarize_tracks,
    track_velocities,
    windowed_mean,
    windowed_mean_py,
    windowed_slopes,
    windowed_slopes_py,
)


def test_windowed_slopes_match_reference_with_gaps(rng):
    for _ in range(50):
        lens = rng.integers(1, 30, size=5)
        starts = np.r_[0, np.cumsum(lens)].astype(np.int64)
        t = np.concatenate([np.sort(rng.choice(100, n, replace=False)) for n in lens]) * 1.0
        v = rng.normal(size=len(t))
        half = rng.integers(1, 8, size=len(t)).astype(np.int64)
        np.testing.assert_allclose(windowed_slopes(starts, t, v, half),
                                   windowed_slopes_py(starts, t, v, half), rtol=1e-12,
                                   atol=1e-12)


def test_windowed_slopes_of_x_and_y_in_one_pass_are_the_same_bits(rng):
    from shearseg.imaging.velocity import _windowed_slopes_xy

    for _ in range(50):
        lens = rng.integers(1, 60, size=6)
        starts = np.r_[0, np.cumsum(lens)].astype(np.int64)
        t = np.concatenate([np.sort(rng.choice(200, n, replace=False)) for n in lens]) * 1.0
        x, y = rng.normal(size=len(t)) * 300, rng.normal(size=len(t))
        half = rng.integers(1, 21, size=len(t)).astype(np.int64)
        sx, sy = _windowed_slopes_xy(starts, t, x, y, half)
        for got, v in ((sx, x), (sy, y)):
            want = windowed_slopes(starts, t, v, half)
            assert np.isnan(want).any() and np.isfinite(want).any()
            np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))


def test_windowed_mean_matches_reference(rng):
    for _ in range(30):
        lens = rng.integers(1, 25, size=4)
        starts = np.r_[0, np.cumsum(lens)].astype(np.int64)
        t = np.concatenate([np.sort(rng.choice(60, n, replace=False)) for n in lens]) * 1.0
        v = rng.normal(size=len(t))
        wt = (rng.random(len(t)) > 0.3).astype(float)
        half = rng.integers(0, 5, size=len(t)).astype(np.int64)
        np.testing.assert_allclose(windowed_mean(starts, t, v, wt, half),
                                   windowed_mean_py(starts, t, v, wt, half), rtol=1e-12,
                                   atol=1e-12)


def test_slopes_are_exact_for_linear_and_centred_quadratic_motion():
    t = np.arange(40.0)
    starts = np.array([0, 40], np.int64)
    half = np.full(40, 3, np.int64)
    lin = windowed_slopes(starts, t, 5.0 - 0.37 * t, half)
    np.testing.assert_allclose(lin, -0.37, rtol=1e-12)
    quad = windowed_slopes(starts, t, 0.01 * t**2 + 0.2 * t, half)
    interior = slice(3, 37)  # full centred windows: the slope is the exact derivative
    np.testing.assert_allclose(quad[interior], (0.02 * t + 0.2)[interior], rtol=1e-12)


def tracks_at_speed(v_px_fr, n=60):
    return pd.DataFrame({"particle": 0, "frame": np.arange(n),
                         "x_px": 100 + v_px_fr * np.arange(n), "y_px": 50.0})


@pytest.mark.parametrize("v", [0.05, 0.3, 1.0, 2.5])
def test_window_gives_the_target_displacement(v):
    out = track_velocities(tracks_at_speed(v), target_disp_px=3.0, max_window=41)
    w = out["window_fr"].to_numpy()
    expected = np.clip(2 * np.round(3.0 / v / 2) + 1, 3, 41)
    assert np.all(w[10:-10] == expected)  # odd, from the local speed
    assert np.all(w % 2 == 1)
    np.testing.assert_allclose(out["vx_px_fr"].dropna(), v, rtol=1e-10)
    np.testing.assert_allclose(out["vy_px_fr"].dropna(), 0.0, atol=1e-12)


def sheared_lattice(n_frames=30, u_top=0.0, u_bottom=9.0, d=30.0, jitter=0.3, seed=0):
    """Beads on rows y = d, 2d, ...; row speed linear in y (px/frame); small random jitter."""
    rng = np.random.default_rng(seed)
    ys = np.arange(1, 8) * d
    xs = np.arange(0, 20) * d
    x0, y0 = np.meshgrid(xs, ys)
    x0, y0 = x0.ravel(), y0.ravel()
    u = u_top + (u_bottom - u_top) * (y0 - ys[0]) / (ys[-1] - ys[0])
    rows = []
    for f in range(n_frames):
        rows.append(pd.DataFrame({
            "frame": f, "x_px": x0 + u * f + rng.normal(0, jitter, x0.size),
            "y_px": y0 + rng.normal(0, jitter, x0.size),
            "size": np.where(np.arange(x0.size) % 5 == 0, "L", "S"), "r_px": d / 2,
            "particle_true": np.arange(x0.size)}))
    f = pd.concat(rows, ignore_index=True)
    f.attrs["shearseg"] = {"d_small_px": d, "d_large_px": d}
    return f, ys, (u_bottom - u_top) / (ys[-1] - ys[0])


def test_shear_profile_is_estimated_from_unlinked_features():
    f, ys, slope = sheared_lattice()
    pred = estimate_shear_profile(f, bin_px=30.0, max_disp_px=12.0)
    for y in ys:
        assert pred.u(y) == pytest.approx(slope * (y - ys[0]), abs=0.1)  # px/frame


def purity(tracks):
    """Number of distinct true beads per detected trajectory."""
    return tracks.groupby("particle")["particle_true"].nunique()


def test_predictor_links_a_fast_shear_that_plain_linking_cannot():
    f, _, _ = sheared_lattice(u_bottom=12.0)  # 12 px/frame > the d/4 = 7.5 px search range
    with_pred = link_tracks(f, min_length=5)
    assert with_pred["particle"].nunique() == f["particle_true"].nunique()
    assert purity(with_pred).max() == 1  # no identity swaps
    assert len(with_pred) == len(f)
    plain = link_tracks(f, min_length=5, predictor="none")
    assert plain["particle"].nunique() < f["particle_true"].nunique() or len(plain) < len(f)
    # velocities follow the imposed profile
    v_true = with_pred.groupby("particle_true")["x_px"].apply(
        lambda x: np.polyfit(np.arange(len(x)), x, 1)[0])
    v_fit = with_pred.groupby("particle_true")["vx_px_fr"].median()
    np.testing.assert_allclose(v_fit, v_true, atol=0.15)  # px/frame


def test_ids_unique_across_sizes_and_stubs_dropped():
    f, _, _ = sheared_lattice(u_bottom=2.0)
    short = f[~((f["particle_true"] == 3) & (f["frame"] > 4))]  # bead 3 only in frames 0-4
    tr = link_tracks(short, min_length=8)
    assert 3 not in set(tr["particle_true"])
    ids_s = set(tr.loc[tr["size"] == "S", "particle"])
    ids_l = set(tr.loc[tr["size"] == "L", "particle"])
    assert ids_s and ids_l and not ids_s & ids_l
    assert tr["particle"].dtype == np.int64
    assert {"vx_px_fr", "vy_px_fr", "particle"} <= set(tr.columns)
    assert tr.groupby("particle")["size"].nunique().max() == 1
    s = summarize_tracks(tr)
    assert s.n_tracks["S"] + s.n_tracks["L"] == tr["particle"].nunique()
    assert "tracks" in s.report()


def test_bad_features_are_named():
    f, _, _ = sheared_lattice(n_frames=3)
    with pytest.raises(InputError, match="missing column.*size"):
        link_tracks(f.drop(columns="size"))
    with pytest.raises(InputError, match="size must be 'S' or 'L'.*'M'"):
        link_tracks(f.assign(size="M"))
    g = f.copy()
    g.loc[0, "x_px"] = np.nan
    with pytest.raises(InputError, match="x_px has NaN"):
        link_tracks(g)
    with pytest.raises(InputError, match="memory = -1"):
        link_tracks(f, memory=-1)
    with pytest.raises(InputError, match="search_range_px = 0"):
        link_tracks(f, search_range_px=0)
    bare = f.drop(columns="r_px")
    bare.attrs = {}
    with pytest.raises(InputError, match="diameters unknown.*d_small_px"):
        link_tracks(bare)
    with pytest.raises(InputError, match="max_window = 40"):
        track_velocities(tracks_at_speed(1.0), max_window=40)
    with pytest.raises(InputError, match="increasing"):
        ShearPredictor([1.0, 0.0], [0.0, 0.0])


@pytest.fixture(scope="module")
def synthetic_run():
    exp = SyntheticExperiment(n_frames=30, shape=(200, 640), seed=7, dynamics="push")
    res = detect_frames(exp, exp.d_small_px, exp.d_large_px, progress=False)
    return exp, res.features


def test_detect_then_track_recovers_trajectories(synthetic_run):
    exp, features = synthetic_run
    tracks = link_tracks(features, min_length=10)
    score = evaluate_tracks(tracks, exp.truth(range(30)), max_dist_px=5.0,
                            period_px=exp.period_px, margin_px=exp.d_large_px / 2)
    assert score.n_true > 50
    assert score.fraction >= 0.99, score.report()
    assert score.swaps == 0, score.report()
    assert score.velocity_rms_px_fr < 0.15, score.report()  # px/frame
    # the estimated profile follows the true displacements per frame (median per height band)
    link = tracks.attrs["shearseg"]["link"]
    y = np.asarray(link["predictor_y_px"])
    t = exp.truth(range(30)).sort_values(["particle", "frame"])
    dx = np.diff(t["x_px"].to_numpy())
    dx = (dx + exp.period_px / 2) % exp.period_px - exp.period_px / 2
    yt = t["y_px"].to_numpy()[:-1]
    same = np.diff(t["particle"].to_numpy()) == 0
    bands = [dx[same & (np.abs(yt - yy) < 15)] for yy in y]
    true_u = np.array([np.median(b) for b in bands])
    # within the bulk of the true displacements of each band (which is wide where the band
    # straddles the edge of the boundary layer)
    iqr = np.array([np.subtract(*np.percentile(b, [75, 25])) for b in bands])
    err = np.abs(np.asarray(link["predictor_u_px_fr"]) - true_u)
    assert np.all(err <= np.maximum(0.3, iqr)), (err, iqr)  # px/frame
    assert link["predictor_u_px_fr"][-1] > 1.5 > link["predictor_u_px_fr"][0]  # plate fastest


def test_track_command(tmp_path, synthetic_run, capsys):
    _, features = synthetic_run
    fpath = tmp_path / "f.parquet"
    features.to_parquet(fpath)
    out = tmp_path / "t.csv"
    assert main(["track", str(fpath), "--out", str(out), "--min-length", "10"]) == 0
    summary = json.loads(capsys.readouterr().out)
    t = pd.read_csv(out)
    assert summary["tracks"]["S"] + summary["tracks"]["L"] == t["particle"].nunique()
    assert {"particle", "vx_px_fr", "vy_px_fr"} <= set(t.columns)
    csv = tmp_path / "f.csv"
    features.drop(columns="r_px").to_csv(csv, index=False)  # CSV: no metadata
    assert main(["track", str(csv), "--out", str(out)]) == 2
    assert "--d-small-px" in capsys.readouterr().err
    assert main(["track", str(csv), "--out", str(out), "--d-small-px", "30",
                 "--d-large-px", "60"]) == 0
    assert main(["track", str(tmp_path / "missing.parquet"), "--out", str(out)]) == 2
    assert "not found" in capsys.readouterr().err


# --- the fast linker against trackpy and the truth ---------------------------------------------


def same_partition(a, b):
    """True when ``a`` and ``b`` hold the same rows grouped into the same trajectories."""
    key = ["frame", "x_px", "y_px", "size"]
    m = a[key + ["particle"]].merge(b[key + ["particle"]], on=key, how="outer",
                                    suffixes=("_a", "_b"), indicator=True)
    if (m["_merge"] != "both").any():
        return False
    return bool((m.groupby("particle_a")["particle_b"].nunique() == 1).all()
                and (m.groupby("particle_b")["particle_a"].nunique() == 1).all())


def truth_features(exp, frames, rng=None, drop=0.0, jitter_px=0.0):
    """Features from the ground truth, optionally with missed detections and position noise."""
    t = exp.truth(frames)
    f = t.drop(columns="particle").copy()
    if rng is not None:
        keep = rng.random(len(f)) >= drop
        f = f[keep].reset_index(drop=True)
        f["x_px"] += rng.normal(0.0, jitter_px, len(f))
        f["y_px"] += rng.normal(0.0, jitter_px, len(f))
    f.attrs["shearseg"] = {"d_small_px": exp.d_small_px, "d_large_px": exp.d_large_px,
                           "frame_shape": list(exp.shape)}
    return f, t


@pytest.mark.parametrize("dynamics", ["rows", "push"])
def test_fast_linker_gives_trackpy_trajectories_on_clean_data(dynamics):
    exp = SyntheticExperiment(n_frames=40, shape=(400, 1280), seed=3, dynamics=dynamics)
    f, truth = truth_features(exp, range(40))
    pred = estimate_shear_profile(f, bin_px=exp.d_small_px, max_disp_px=exp.d_small_px)
    ref = link_tracks(f, predictor=pred, min_length=10)
    fast = link_tracks(f, predictor=pred, min_length=10, linker="fast")
    assert same_partition(ref, fast)
    assert fast.attrs["shearseg"]["link"]["linker"] == "fast"
    np.testing.assert_array_equal(  # the same velocities, row by row
        ref.sort_values(["frame", "x_px"])["vx_px_fr"].to_numpy(),
        fast.sort_values(["frame", "x_px"])["vx_px_fr"].to_numpy())
    score = evaluate_tracks(fast, truth, max_dist_px=5.0, period_px=exp.period_px,
                            margin_px=exp.d_large_px / 2)
    assert score.n_true > 200
    assert score.fraction >= 0.99 and score.swaps == 0, score.report()


@pytest.mark.parametrize("drop, jitter_px, sr_over_d", [(0.05, 0.5, None), (0.1, 1.0, 0.45),
                                                         (0.02, 2.0, 0.6)])
def test_fast_linker_solves_trackpys_problem_with_gaps_and_ambiguity(drop, jitter_px, sr_over_d):
    """Missed detections (memory), noisy positions and search ranges wide enough for several
    candidates per bead (the global assignment): still trackpy's trajectories."""
    exp = SyntheticExperiment(n_frames=30, shape=(200, 640), seed=5, dynamics="push")
    f, _ = truth_features(exp, range(30), np.random.default_rng(1), drop, jitter_px)
    pred = estimate_shear_profile(f, bin_px=exp.d_small_px, max_disp_px=exp.d_small_px)
    sr = None if sr_over_d is None else sr_over_d * exp.d_small_px
    kw = dict(predictor=pred, min_length=1, search_range_px=sr, memory=2)
    assert same_partition(link_tracks(f, **kw), link_tracks(f, linker="fast", **kw))


def test_fast_linker_memory_bridges_gaps_of_at_most_memory_frames():
    f, _, _ = sheared_lattice(n_frames=20, u_bottom=2.0, jitter=0.1)
    bead = f["particle_true"] == 7
    for gap, memory in ((2, 2), (3, 2), (1, 0)):
        g = f[~(bead & f["frame"].between(5, 4 + gap))]
        for linker in ("trackpy", "fast"):
            tr = link_tracks(g, memory=memory, min_length=1, linker=linker)
            n = tr.loc[tr["particle_true"] == 7, "particle"].nunique()
            assert n == (1 if gap <= memory else 2), (gap, memory, linker)


def test_fast_linker_on_detections_and_fast_shear(synthetic_run):
    exp, features = synthetic_run
    ref = link_tracks(features, min_length=10)
    fast = link_tracks(features, min_length=10, linker="fast")
    assert same_partition(ref, fast)
    score = evaluate_tracks(fast, exp.truth(range(30)), max_dist_px=5.0,
                            period_px=exp.period_px, margin_px=exp.d_large_px / 2)
    assert score.fraction >= 0.99 and score.swaps == 0, score.report()
    f, _, _ = sheared_lattice(u_bottom=12.0)  # faster than the search range: the predictor
    tr = link_tracks(f, min_length=5, linker="fast")
    assert tr["particle"].nunique() == f["particle_true"].nunique()
    assert purity(tr).max() == 1 and len(tr) == len(f)
    with pytest.raises(InputError, match="linker = 'greedy'"):
        link_tracks(f, linker="greedy")


def test_track_command_fast_linker(tmp_path, synthetic_run, capsys):
    _, features = synthetic_run
    fpath = tmp_path / "f.parquet"
    features.to_parquet(fpath)
    out = {}
    for linker in ("trackpy", "fast"):
        out[linker] = tmp_path / f"{linker}.parquet"
        assert main(["track", str(fpath), "--out", str(out[linker]), "--linker", linker]) == 0
    capsys.readouterr()
    assert same_partition(pd.read_parquet(out["trackpy"]), pd.read_parquet(out["fast"]))


def test_fast_linker_many_candidates_equals_trackpy(rng):
    """Every bead within range of every prediction (more candidates than the first KD-tree
    query takes): the global assignment still finds trackpy's links."""
    rows = []
    for frame in range(12):
        n = 7
        keep = rng.random(n) > 0.15
        x = np.arange(n) * 4.0 + 0.3 * frame + rng.normal(0, 1.2, n)
        y = 50.0 + rng.normal(0, 1.2, n)
        rows.append(pd.DataFrame({"frame": frame, "x_px": x[keep], "y_px": y[keep], "size": "S"}))
    f = pd.concat(rows, ignore_index=True)
    f.attrs["shearseg"] = {"d_small_px": 30.0, "d_large_px": 60.0}
    for memory in (0, 2):
        kw = dict(search_range_px=30.0, memory=memory, min_length=1, predictor="none")
        assert same_partition(link_tracks(f, **kw), link_tracks(f, linker="fast", **kw))


@pytest.mark.parametrize("scale_px, sr_px", [(5.0, 2.0), (40.0, 7.5), (200.0, 15.0)])
def test_candidates_match_the_kdtree_reference_bit_for_bit(rng, scale_px, sr_px):
    """The compiled scan of the fast linker's candidate links against cKDTree (its reference):
    the same pairs and distances (bits), on sparse and crowded levels (the crowded ones go to
    the KD-tree), with features exactly on a source and at exactly the search range."""
    from shearseg.imaging.track import _candidates, _candidates_kdtree

    def canon(res):
        i, j, d, count = res
        o = np.lexsort((j, i))
        return i[o], j[o], d[o].view(np.int64), count

    compiled = 0
    for trial in range(300):
        ns, nd = int(rng.integers(0, 40)), int(rng.integers(1, 40))
        p, dest = rng.random((ns, 2)) * scale_px, rng.random((nd, 2)) * scale_px
        m = min(ns, nd)
        if trial % 3 == 0:
            p[:m] = dest[:m]  # a feature exactly on its prediction
        elif trial % 3 == 1:
            p[:m] = dest[:m] + [sr_px, 0.0]  # exactly at the search range: not a candidate
        got, want = _candidates(p, dest, sr_px, 4), _candidates_kdtree(p, dest, sr_px, 4)
        for a, b in zip(canon(got), canon(want), strict=True):
            np.testing.assert_array_equal(a, b)
        compiled += not (len(got[3]) and got[3].max() >= 4 and nd > 4)
    assert compiled > 30  # the compiled scan answered many of the levels


@pytest.mark.parametrize("drop, jitter_px, sr_over_d, memory", [
    (0.0, 0.0, None, 3), (0.05, 0.5, None, 2), (0.1, 1.5, 0.45, 2), (0.02, 2.0, 0.6, 0),
    (0.3, 3.0, 0.9, 4)])
def test_fast_linker_compiled_loop_equals_its_python_reference(drop, jitter_px, sr_over_d,
                                                               memory):
    """The compiled level loop of ``_link_fast`` (handing ambiguous and crowded levels to the
    Python level code) gives the track ids of ``_link_fast_py``, element for element, on clean
    levels, missed detections, noise, wide search ranges (the assignment, the KD-tree) and
    memory 0-4; also with no motion predicted and on a single feature."""
    from shearseg.imaging.track import ShearPredictor, _link_fast, _link_fast_py

    exp = SyntheticExperiment(n_frames=30, shape=(200, 640), seed=5, dynamics="push")
    f, _ = truth_features(exp, range(30), np.random.default_rng(7), drop, jitter_px)
    pred = estimate_shear_profile(f, bin_px=exp.d_small_px, max_disp_px=exp.d_small_px)
    n_amb = 0
    for size, d in (("S", exp.d_small_px), ("L", exp.d_large_px)):
        g = f[f["size"] == size].sort_values("frame", kind="mergesort")
        frame = g["frame"].to_numpy(np.int64)
        pos = g[["x_px", "y_px"]].to_numpy(np.float64)
        sr = (0.25 if sr_over_d is None else sr_over_d) * d
        for p in (pred, ShearPredictor.still()):
            ref = _link_fast_py(frame, pos, sr, memory, p)
            np.testing.assert_array_equal(_link_fast(frame, pos, sr, memory, p), ref)
            n_amb += len(np.unique(ref)) != len(ref)
    assert n_amb  # links were made
    one = (np.array([4], np.int64), np.array([[1.0, 2.0]]))
    assert _link_fast(*one, 3.0, 1, pred).tolist() == [0]
    assert _link_fast(np.empty(0, np.int64), np.empty((0, 2)), 3.0, 1, pred).size == 0
