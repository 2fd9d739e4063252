"""The chunked, resumable, parallel pipeline (shearseg.pipeline, ``shearseg analyze``).

The machinery is checked with small, fast stand-ins (shearseg._pipeline_fakes): a movie of
Gaussian blobs, a threshold detector and trackpy linking with a windowed velocity fit; then with
the real SyntheticExperiment, Detector and link_tracks, and through ``shearseg analyze``. What
must hold:

- chunks cover every frame exactly once;
- tracks and velocities do not depend on where chunk boundaries fall (equal to linking the whole
  movie at once);
- a run killed part-way (SIGKILL or SIGINT of the whole command, a crashed Dask worker, parts
  deleted or corrupted, a full disk) resumes and ends with byte-identical features.parquet,
  tracks.parquet (and profile.json);
- unreadable frames are reported with their frame numbers (non-zero exit) unless skipped;
- resuming with other parameters is refused with a message naming them;
- the local cluster listens on 127.0.0.1 only.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from shearseg import InputError
from shearseg.pipeline import (
    MANIFEST_NAME,
    AnalyzeResult,
    ChunkError,
    analyze,
    plan_chunks,
    run_chunks,
    sort_features,
)
from shearseg.testing import BlobDetect, BlobMovie, NearestLink, windowed_velocity

N_FRAMES = 60


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _run(out: Path, src: BlobMovie | None = None, **kw) -> AnalyzeResult:
    kw.setdefault("chunk_frames", 10)
    kw.setdefault("detect", BlobDetect(on_error=kw.get("on_error", "raise")))
    kw.setdefault("link", NearestLink())
    kw.setdefault("min_length", 1)
    return analyze(src or BlobMovie(N_FRAMES), out, d_small_px=5.0, d_large_px=10.0,
                   profile=False, progress=False, **kw)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> AnalyzeResult:
    """An uninterrupted run, chunks of 10 frames."""
    return _run(tmp_path_factory.mktemp("ref") / "out")


def _relabel(tracks: pd.DataFrame) -> pd.DataFrame:
    """Ids renumbered by first appearance, so two linkings can be compared row by row."""
    t = sort_features(tracks)
    first = t.drop_duplicates("particle")["particle"].to_numpy()
    new = pd.Series(np.arange(len(first)), index=first)
    return t.assign(particle=new.loc[t["particle"]].to_numpy())


# --- chunks -----------------------------------------------------------------------------------


@given(n=st.integers(1, 500), size=st.integers(1, 120))
def test_chunks_cover_every_frame_once(n, size):
    chunks = plan_chunks(n, size)
    covered = np.concatenate([np.arange(c.start, c.stop) for c in chunks])
    np.testing.assert_array_equal(covered, np.arange(n))
    assert all(1 <= c.n_frames <= size for c in chunks)
    assert len({c.name for c in chunks}) == len(chunks)


def test_chunks_use_original_frame_numbers():
    chunks = plan_chunks(np.array([10, 11, 12, 20, 21]), 2)
    assert [(c.first_frame, c.last_frame) for c in chunks] == [(10, 11), (12, 20), (21, 21)]


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_bad_chunk_size_is_named(bad):
    with pytest.raises(InputError, match=r"chunk_frames = .*(an integer|at least 1)"):
        plan_chunks(10, bad)


def test_bad_workers_and_on_error_are_named(tmp_path):
    with pytest.raises(InputError, match=r"workers = 0: must be at least 1"):
        _run(tmp_path / "w", workers=0)
    with pytest.raises(InputError, match=r"on_error = 'ignore'"):
        _run(tmp_path / "e", on_error="ignore", detect=BlobDetect())
    with pytest.raises(InputError, match=r"scheduler = 'nonsense': cannot connect.*tcp://"):
        _run(tmp_path / "s", scheduler="nonsense")
    with pytest.raises(InputError, match=r"d_small_px = -5"):
        analyze(BlobMovie(5), tmp_path / "d", d_small_px=-5, d_large_px=10, profile=False)


def test_sort_features_equals_pandas_sort(rng):
    n = 500
    df = pd.DataFrame({"frame": rng.integers(0, 5, n), "x_px": rng.integers(0, 4, n) * 0.5,
                       "y_px": rng.integers(0, 3, n) * 1.0, "size": rng.choice(["S", "L"], n),
                       "row": np.arange(n)})  # many ties: the order must also be stable
    ref = df.sort_values(["frame", "x_px", "y_px", "size"], kind="mergesort")
    pd.testing.assert_frame_equal(sort_features(df), ref.reset_index(drop=True))
    odd = df.assign(size=rng.choice(["S", "L", "M"], n))  # other labels: general path
    ref = odd.sort_values(["frame", "x_px", "y_px", "size"], kind="mergesort")
    pd.testing.assert_frame_equal(sort_features(odd), ref.reset_index(drop=True))


def test_sort_features_without_ties_in_frame_and_x(rng):
    """Detections: (frame, x_px) decides the order (the fast path), except for the odd tie,
    NaN, or frame numbers spanning more than 65 535 (the four-key sort)."""
    from shearseg.pipeline.chunks import _frame_x_order

    n = 3000
    keys = ["frame", "x_px", "y_px", "size"]
    df = pd.DataFrame({"frame": np.sort(rng.integers(7, 40, n)), "x_px": rng.random(n) * 1280,
                       "y_px": rng.random(n) * 400, "size": rng.choice(["S", "L"], n),
                       "row": np.arange(n)})
    assert _frame_x_order(df["frame"].to_numpy(), df["x_px"].to_numpy()) is not None
    cases = {"detections": df, "shuffled": df.sample(frac=1.0, random_state=1),
             "tie": df.assign(x_px=np.where(df["row"] == 5, df["x_px"].iloc[6], df["x_px"]),
                              frame=np.where(df["row"] == 5, df["frame"].iloc[6], df["frame"])),
             "nan": df.assign(x_px=np.where(df["row"] % 50 == 0, np.nan, df["x_px"])),
             "wide": df.assign(frame=df["frame"] * 10_000)}
    for name, d in cases.items():
        ref = d.sort_values(keys, kind="mergesort").reset_index(drop=True)
        pd.testing.assert_frame_equal(sort_features(d), ref, obj=name)
    for name in ("tie", "nan", "wide"):
        d = cases[name]
        assert _frame_x_order(d["frame"].to_numpy(), d["x_px"].to_numpy()) is None, name


def test_profile_settings_checked_before_any_work(tmp_path):
    src = BlobMovie(20)
    src.fps = None  # a movie that does not know its frame rate
    with pytest.raises(InputError, match=r"fps\) and image scale .* needed.*profile=False"):
        analyze(src, tmp_path / "a", d_small_px=5, d_large_px=10, detect=BlobDetect(),
                link=NearestLink(), progress=False)
    with pytest.raises(InputError, match=r"bins = 2: must be at least 3"):
        analyze(BlobMovie(20), tmp_path / "b", d_small_px=5, d_large_px=10, bins=2,
                detect=BlobDetect(), link=NearestLink(), progress=False)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_result_brief_is_json_and_report_readable(reference):
    brief = json.loads(json.dumps(reference.to_dict()))
    assert brief["frames"] == N_FRAMES and brief["chunks"] == 6
    assert brief["n_features"] == reference.n_features and brief["frames_skipped"] == []
    text = reference.report()
    assert "detect: 6 chunks (6 processed, 0 reused)" in text and "trajectories" in text
    assert repr(reference).startswith("<AnalyzeResult")


# --- the stand-ins are right -------------------------------------------------------------------


def test_windowed_velocity_exact_for_uniform_motion():
    f = np.arange(12)
    t = pd.DataFrame({"frame": np.r_[f, f], "x_px": np.r_[3 + 0.7 * f, 50 - 1.25 * f],
                      "y_px": np.r_[np.full(12, 4.0), 9 + 0.5 * f], "size": "S",
                      "particle": np.repeat([0, 1], 12)})
    v = windowed_velocity(t, 3)
    np.testing.assert_allclose(v["vx_px_fr"], np.repeat([0.7, -1.25], 12), rtol=1e-12)
    np.testing.assert_allclose(v["vy_px_fr"], np.repeat([0.0, 0.5], 12), atol=1e-12)


def test_blob_detector_finds_true_centres():
    src = BlobMovie(3)
    df, skipped = BlobDetect()(src)
    assert len(skipped) == 0
    for k in range(3):
        x, y = src.positions(k)
        inner = (x > 10) & (x < src.shape[1] - 10)  # away from the periodic edge
        got = df[df["frame"] == k].sort_values("y_px")
        sel = np.isin(np.round(got["y_px"]), np.round(y[inner]))
        np.testing.assert_allclose(np.sort(got["x_px"][sel]), np.sort(x[inner]), atol=0.2)
        # px: thresholded centre of mass of a sampled Gaussian, sigma 1.5 px


# --- chunk boundaries do not change the result --------------------------------------------------


def test_features_equal_single_pass(reference):
    df, _ = BlobDetect()(BlobMovie(N_FRAMES))
    got = pd.read_parquet(reference.features_path)
    pd.testing.assert_frame_equal(got, sort_features(df))
    assert got.attrs["shearseg"]["frame_shape"] == [64, 160]
    assert reference.n_features == len(df)


@pytest.mark.parametrize("chunk_frames", [7, N_FRAMES])
def test_tracks_do_not_depend_on_chunk_boundaries(tmp_path, reference, chunk_frames):
    res = _run(tmp_path / "o", chunk_frames=chunk_frames)
    pd.testing.assert_frame_equal(pd.read_parquet(res.tracks_path),
                                  pd.read_parquet(reference.tracks_path))


def test_tracks_equal_linking_the_whole_movie(reference):
    df, _ = BlobDetect()(BlobMovie(N_FRAMES))
    whole = _relabel(NearestLink()(df))
    got = pd.read_parquet(reference.tracks_path)
    pd.testing.assert_frame_equal(got.reset_index(drop=True), whole[got.columns],
                                  check_dtype=False)
    # trajectories really cross chunk boundaries (chunks of 10 frames)
    span = got.groupby("particle")["frame"].agg(["min", "max"])
    assert ((span["min"] // 10) != (span["max"] // 10)).sum() >= 3


def test_min_length_applied_after_stitching(tmp_path, reference):
    res = _run(tmp_path / "o", min_length=15)
    lengths = pd.read_parquet(reference.tracks_path).groupby("particle").size()
    got = pd.read_parquet(res.tracks_path)
    assert set(got["particle"]) == set(lengths.index[lengths >= 15])
    assert res.n_particles == int((lengths >= 15).sum())


# --- resume ---------------------------------------------------------------------------------


def _same_outputs(a: Path, b: Path) -> None:
    for name in ("features.parquet", "tracks.parquet"):
        assert _sha(a / name) == _sha(b / name), name


def test_rerun_is_idempotent(tmp_path, reference):
    out = tmp_path / "o"
    _run(out)
    again = _run(out)
    assert (again.detect.processed, again.link.processed) == (0, 0)
    _same_outputs(out, reference.out_dir)


def test_resume_processes_only_missing_or_corrupt_chunks(tmp_path, reference):
    out = tmp_path / "o"
    _run(out)
    parts = sorted((out / "features").glob("part-*.parquet"))
    parts[1].unlink()                                   # lost
    parts[3].write_bytes(parts[3].read_bytes()[:-7])    # truncated (hash no longer matches)
    man = json.loads((out / MANIFEST_NAME).read_text())
    del man["stages"]["detect"][parts[4].name]          # written but not recorded
    (out / MANIFEST_NAME).write_text(json.dumps(man))
    (out / "features" / ".part-x.parquet.123.part").write_text("left by a killed run")
    res = _run(out)
    assert res.detect.processed == 3 and res.detect.reused == 3
    assert not list((out / "features").glob(".*.part"))
    _same_outputs(out, reference.out_dir)


def test_manifest_file_is_the_manifest_one_line_per_chunk(tmp_path):
    """The manifest serializes each entry once; the file always holds exactly the object's
    content (entries replaced by record, entries loaded from an older file, outputs)."""
    from shearseg.pipeline.manifest import MANIFEST_FORMAT, Manifest

    chunks = plan_chunks(50, 10)
    man = Manifest.open(tmp_path, {"source": {"name": "m"}, "chunk_frames": 10})

    def rec(c, rows):
        return {"rows": rows, "files": {c.name: {"bytes": rows, "sha256": "ab" * 32}},
                "skipped": [(c.first_frame, "bad")] if rows == 0 else []}

    def content(m):
        return {"format": MANIFEST_FORMAT, "params": m.params, "stages": m.stages,
                "outputs": m.outputs}

    for c in chunks[:3]:
        man.record("detect", c, rec(c, 7))
    man.record("link", chunks[0], {**rec(chunks[0], 3), "inputs": {"a": "b"}})
    man.record("detect", chunks[1], rec(chunks[1], 0))  # redone: replaced
    assert json.loads(man.path.read_text()) == content(man)
    again = Manifest.open(tmp_path, man.params)
    assert content(again) == content(man)
    again.record("detect", chunks[4], rec(chunks[4], 9))
    again.outputs = {"features.parquet": 25}
    again.save()
    text = again.path.read_text()
    assert json.loads(text) == content(again) and len(again.stages["detect"]) == 4
    assert len(text.splitlines()) == 1 + (2 + 4) + (2 + 1) + 1  # head, 2 stages, end
    empty = Manifest.open(tmp_path / "new", {"x": 1})
    empty.save()
    assert json.loads(empty.path.read_text()) == content(empty)


def test_resume_with_other_parameters_is_refused(tmp_path):
    out = tmp_path / "o"
    _run(out, chunk_frames=20)
    with pytest.raises(InputError,
                       match=r"other parameters \(chunk_frames: 20 -> 10\).*force=True"):
        _run(out, chunk_frames=10)
    res = _run(out, chunk_frames=10, force=True)
    assert res.detect.processed == 6


def test_resume_with_other_workers_or_min_length_is_allowed(tmp_path):
    out = tmp_path / "o"
    _run(out)
    # neither changes a part: a resumed run may use another cluster or keep other trajectories
    params = json.loads((out / MANIFEST_NAME).read_text())["params"]
    assert not {"workers", "scheduler", "min_length", "on_error"} & set(params)
    res = _run(out, min_length=20)
    assert (res.detect.processed, res.link.processed) == (0, 0)
    assert pd.read_parquet(res.tracks_path).groupby("particle").size().min() >= 20


# --- bad frames ---------------------------------------------------------------------------------


def test_unreadable_frames_fail_the_run_naming_them(tmp_path):
    out = tmp_path / "o"
    with pytest.raises(ChunkError) as info:
        _run(out, src=BlobMovie(N_FRAMES, bad_frames=(23, 47)))
    msg = str(info.value)
    assert "2 chunk(s) failed" in msg
    assert "frames 20-29" in msg and "frame 23" in msg
    assert "frames 40-49" in msg and "frame 47" in msg and "on_error='skip'" in msg
    man = json.loads((out / MANIFEST_NAME).read_text())
    assert len(man["stages"]["detect"]) == 4           # the good chunks are kept
    assert not (out / "features.parquet").exists()


def test_unreadable_frames_skipped_on_request(tmp_path, reference):
    res = _run(tmp_path / "o", src=BlobMovie(N_FRAMES, bad_frames=(23,)), on_error="skip")
    assert res.skipped["frame"].tolist() == [23]
    assert "frame 23" in res.skipped["error"].iloc[0]
    got = pd.read_parquet(res.features_path)
    ref = pd.read_parquet(reference.features_path)
    pd.testing.assert_frame_equal(got, ref[ref["frame"] != 23].reset_index(drop=True))
    assert "skipped 1 frame(s): 23" in res.report()


def test_failed_run_resumed_with_skipping_then_without(tmp_path):
    out, src = tmp_path / "o", BlobMovie(N_FRAMES, bad_frames=(23,))
    with pytest.raises(ChunkError, match="frames 20-29"):
        _run(out, src=src)
    res = _run(out, src=src, on_error="skip")    # as the message suggests: only chunk 2 redone
    assert (res.detect.processed, res.detect.reused) == (1, 5)
    assert res.skipped["frame"].tolist() == [23]
    with pytest.raises(ChunkError, match="frames 20-29"):  # skipped frames are not kept
        _run(out, src=src)


def test_run_chunks_with_a_plain_function(tmp_path):
    res = run_chunks(BlobMovie(25), BlobDetect(), tmp_path / "o", chunk_frames=10, progress=False)
    assert (res.n_chunks, res.processed) == (3, 3)
    assert res.frames_per_s > 0 and res.peak_rss_mb
    assert len(list((tmp_path / "o" / "features").glob("part-*.parquet"))) == 3


# --- kill the whole command, and a worker --------------------------------------------------------

DRIVER = textwrap.dedent("""
    import sys
    from shearseg.pipeline import analyze
    from shearseg.testing import BlobDetect, BlobMovie, NearestLink
    analyze(BlobMovie({n}, delay_s={delay}), sys.argv[1], d_small_px=5.0, d_large_px=10.0,
            chunk_frames=10, detect=BlobDetect(), link=NearestLink(), profile=False,
            progress=False, workers={workers}, min_length=1)
""")


def _sigint_as_at_a_terminal() -> None:
    # a suite started in the background by a shell without job control (`make test &`, some CI
    # runners) ignores SIGINT, and the child would inherit that and never see the Ctrl-C
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start_and_kill(out: Path, sig: int, stage: str, k: int, workers: int = 1,
                    timeout_s: float = 60.0) -> int:
    """Start the driver in its own process group; send ``sig`` to the whole group once the
    manifest records ``k`` chunks of ``stage``. Returns the exit status."""
    code = DRIVER.format(n=N_FRAMES, delay=0.03, workers=workers)
    proc = subprocess.Popen([sys.executable, "-c", code, str(out)], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=_sigint_as_at_a_terminal)
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < timeout_s:
            if proc.poll() is not None:
                pytest.fail(f"driver ended before it was killed: {proc.stderr.read().decode()}")
            try:
                man = json.loads((out / MANIFEST_NAME).read_text())
                if len(man["stages"].get(stage, {})) >= k:
                    break
            except (FileNotFoundError, json.JSONDecodeError, KeyError):
                pass
            time.sleep(0.02)
        else:
            pytest.fail("the manifest never showed the chunks")
        os.killpg(proc.pid, sig)
        return proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.mark.parametrize(("sig", "stage", "k"), [
    (signal.SIGKILL, "detect", 2),
    pytest.param(signal.SIGINT, "detect", 3, marks=pytest.mark.slow),  # the CLI test does it
    (signal.SIGKILL, "link", 2),
])
def test_killed_command_resumes_to_identical_result(tmp_path, reference, sig, stage, k):
    out = tmp_path / "o"
    rc = _start_and_kill(out, sig, stage, k)
    assert rc != 0
    man = json.loads((out / MANIFEST_NAME).read_text())
    done = len(man["stages"].get("detect", {}))
    assert done < 6 or stage == "link"
    res = _run(out)
    assert res.detect.reused >= min(k, done)
    _same_outputs(out, reference.out_dir)


def test_full_disk_stops_the_run_and_resume_completes(tmp_path, reference):
    from shearseg import ShearsegError

    out, marker = tmp_path / "o", tmp_path / "full"
    with pytest.raises(ShearsegError, match=r"detect: frames 20-29: cannot write .*No space left"
                                            r".*run the same command again"):
        _run(out, detect=BlobDetect(full_disk_marker=str(marker)))
    res = _run(out, detect=BlobDetect(full_disk_marker=str(marker)))  # space freed
    assert res.detect.reused == 2
    _same_outputs(out, reference.out_dir)


# slow: in one of six full runs of 17 Dec (a fresh clone, 2 cores) Dask ended the crashed
# worker's task as cancelled instead of retrying it ("task cancelled") and the run failed. Such a
# lost task is now submitted again (test_task_lost_by_the_cluster_is_resubmitted); this test
# stays under --runslow (a cluster with a dying worker takes ~10 s)
@pytest.mark.slow
def test_dask_worker_crash_is_retried_and_result_identical(tmp_path, reference):
    """On an existing cluster (``scheduler=ADDRESS``): a worker process dies mid-task."""
    from shearseg.pipeline import local_cluster

    out = tmp_path / "o"
    marker = tmp_path / "crashed"
    with local_cluster(2) as cluster:
        res = _run(out, workers=2, scheduler=cluster.scheduler_address,
                   detect=BlobDetect(crash_marker=str(marker)))
        assert len(cluster.scheduler.workers) == 2  # the dead worker was replaced
    assert marker.exists()          # one worker process really died mid-task
    assert int(marker.read_text()) != os.getpid()
    assert res.detect.processed == 6
    _same_outputs(out, reference.out_dir)
    pids = {int(w.rsplit(":", 1)[1]) for w in res.detect.peak_rss_mb}
    assert os.getpid() not in pids  # the tasks ran in worker processes


def test_task_lost_by_the_cluster_is_resubmitted(tmp_path, reference, caplog):
    """A task the scheduler cancels (seen once after a worker crash) is run again."""
    out, marker = tmp_path / "o", tmp_path / "cancelled"
    with caplog.at_level("WARNING", logger="shearseg.pipeline"):
        res = _run(out, workers=2, detect=BlobDetect(cancel_marker=str(marker)))
    assert marker.read_text() == "1"            # one task really was cancelled
    assert "cancelled by the cluster (attempt 1 of 3)" in caplog.text
    assert res.detect.processed == 6
    _same_outputs(out, reference.out_dir)


@pytest.mark.slow
def test_task_lost_again_and_again_fails_its_chunk(tmp_path):
    from shearseg.pipeline.executors import LOST_TASK_ATTEMPTS

    marker = tmp_path / "cancelled"
    with pytest.raises(ChunkError, match="died repeatedly"):
        _run(tmp_path / "o", workers=2, chunk_frames=60,
             detect=BlobDetect(cancel_marker=str(marker), cancel_times=LOST_TASK_ATTEMPTS))
    assert marker.read_text() == str(LOST_TASK_ATTEMPTS)


def test_the_pipeline_leaves_the_processs_dask_scheduler_alone(tmp_path):
    """Neither a run nor a failed connection makes its client dask's default (xarray's NetCDF
    writes then took a distributed lock on the dead scheduler 'nonsense')."""
    import dask

    with pytest.raises(InputError, match="scheduler = 'nonsense'") as failed:
        _run(tmp_path / "s", scheduler="nonsense")
    assert failed.value is not None and dask.base.get_scheduler() is None
    _run(tmp_path / "o", workers=2)
    assert dask.base.get_scheduler() is None


def test_local_cluster_listens_on_localhost_only():
    import psutil

    from shearseg.pipeline.executors import _make_executor

    ex = _make_executor(2, None, dashboard=True, max_in_flight=None)
    try:
        info = ex.client.scheduler_info()
        assert info["address"].startswith("tcp://127.0.0.1:")
        assert all(w.startswith("tcp://127.0.0.1:") for w in info["workers"])
        assert ex.client.dashboard_link.startswith("http://127.0.0.1:")
        assert ex.n_workers == 2 and ex.max_in_flight == 4
        env = ex.client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_"))
        assert set(env.values()) == {None}  # see WORKER_ENVIRON: it made NumPy 2-3x slower
        pids = [os.getpid(), *ex.client.run(os.getpid).values()]
        for pid in pids:  # the scheduler runs in this process; workers in their own
            listening = [c.laddr for c in psutil.Process(pid).net_connections("inet")
                         if c.status == psutil.CONN_LISTEN]
            assert listening and all(a.ip == "127.0.0.1" for a in listening), (pid, listening)
    finally:
        ex.close()


def test_local_cluster_runs_without_dasks_background_sampling():
    """Without a dashboard no server profiles tasks or polls the system every 0.5 s (on 2 busy
    cores that took 0.85-3.9 CPU ms a frame from each worker); with one, Dask's defaults."""
    import dask
    from distributed import Client

    from shearseg.pipeline import CLUSTER_CONFIG, local_cluster

    def settings(dask_worker):
        return ("profile" in dask_worker.periodic_callbacks,
                dask.config.get("distributed.worker.profile.enabled"),
                dask_worker.periodic_callbacks["monitor"].callback_time)

    driver_default = dask.config.get("distributed.worker.profile.enabled")
    for dashboard in (False, True):
        with local_cluster(1, dashboard=dashboard) as cluster, Client(cluster) as client:
            (profiled, enabled, monitor_ms), = client.run(settings).values()
            nanny_ms = [n.periodic_callbacks["monitor"].callback_time
                        for n in cluster.workers.values()]
            sched_ms = cluster.scheduler.periodic_callbacks["monitor"].callback_time
        if dashboard:
            assert profiled and enabled and monitor_ms == sched_ms == 500
        else:
            assert not profiled and enabled is False
            assert monitor_ms == sched_ms == 5000 and nanny_ms == [5000]
            assert CLUSTER_CONFIG["distributed.worker.profile.enabled"] is False
    # the settings are the cluster's: this process's own config is left as it was
    assert dask.config.get("distributed.worker.profile.enabled") == driver_default


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_killed_dask_run_resumes_to_identical_result(tmp_path, reference, sig):
    out = tmp_path / "o"
    rc = _start_and_kill(out, sig, "detect", 2, workers=2)
    assert rc != 0
    res = _run(out, workers=2)
    _same_outputs(out, reference.out_dir)
    assert res.detect.reused >= 2


def test_link_redone_when_its_input_part_changed(tmp_path):
    out = tmp_path / "o"
    _run(out, overlap_frames=5)
    part = out / "features" / plan_chunks(N_FRAMES, 10)[2].name
    df = pd.read_parquet(part)
    df.iloc[1:].to_parquet(part, index=False)  # one detection fewer (e.g. another detector)
    man = json.loads((out / MANIFEST_NAME).read_text())
    rec = man["stages"]["detect"][part.name]
    rec["files"][part.name] = {"bytes": part.stat().st_size, "sha256": _sha(part)}
    rec["rows"] -= 1
    (out / MANIFEST_NAME).write_text(json.dumps(man))
    res = _run(out, overlap_frames=5)
    assert res.detect.processed == 0
    assert res.link.processed == 3  # chunks 1, 2 and 3 read that part (5 < 10 frames)
    assert res.n_track_rows == len(df) - 1 + sum(
        len(pd.read_parquet(p)) for p in (out / "features").glob("part-*.parquet")
        if p != part)


def test_detect_chunked_writes_one_table(tmp_path, reference):
    from shearseg.pipeline import detect_chunked

    out = tmp_path / "features.parquet"
    res = detect_chunked(BlobMovie(N_FRAMES), out, d_small_px=5, d_large_px=10, chunk_frames=25,
                         detect=BlobDetect(), progress=False)
    assert res.n_chunks == 3 and (tmp_path / "features.parquet.parts" / MANIFEST_NAME).exists()
    pd.testing.assert_frame_equal(pd.read_parquet(out), pd.read_parquet(reference.features_path))
    with pytest.raises(InputError, match=r"features.csv: .* must end in .parquet"):
        detect_chunked(BlobMovie(5), tmp_path / "features.csv", d_small_px=5, d_large_px=10)


# --- the command line ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def movie(tmp_path_factory) -> Path:
    """A small synthetic movie on disk (PNG folder): 40 frames of 120 x 240 px, beads 9/18 px."""
    from shearseg.imaging.io import write_frames
    from shearseg.imaging.synth import SyntheticExperiment

    folder = tmp_path_factory.mktemp("movie") / "frames"
    exp = SyntheticExperiment(n_frames=40, shape=(120, 240), px_per_mm=3.0, fps=45.0, seed=2)
    write_frames(exp, folder, progress=False)
    return folder


def _cli_args(movie: Path, out: Path) -> list[str]:
    return [str(movie), "--d-small-px", "9", "--d-large-px", "18", "--fps", "45",
            "--px-per-mm", "3", "--bins", "16", "--chunk-frames", "8", "--workers", "1",
            "--no-progress", "--out", str(out)]


@pytest.fixture(scope="module")
def cli_reference(movie, tmp_path_factory) -> Path:
    """An uninterrupted ``shearseg analyze`` of the movie."""
    from shearseg.cli import main

    out = tmp_path_factory.mktemp("cli") / "ref"
    assert main(["analyze", *_cli_args(movie, out)]) == 0
    return out


def _cli(*argv: str) -> int:
    from shearseg.cli import main

    return main(["analyze", *argv])


@pytest.mark.parametrize("skip", [False, True])
def test_cli_detector_settings_refused_before_any_chunk(movie, tmp_path, capsys, skip):
    # diameters given in mm instead of px: an input error naming the parameter (exit 2) before
    # any chunk runs; with --skip-bad-frames too (not every frame recorded as unreadable)
    out = tmp_path / "mm"
    args = _cli_args(movie, out)
    args[args.index("--d-small-px") + 1], args[args.index("--d-large-px") + 1] = "3", "6"
    assert _cli(*args, *(["--skip-bad-frames"] if skip else [])) == 2
    err = capsys.readouterr().err
    assert "d-small-px 3: beads must be at least 4 px across" in err  # the flag, not d_small_px
    assert "chunk" not in err
    assert not (out / "features").exists() and not (out / MANIFEST_NAME).exists()


def test_cli_links_with_the_fast_linker_by_default(movie, cli_reference, tmp_path, capsys):
    """``analyze`` links with ``fast`` unless told otherwise; ``--linker trackpy`` gives the
    same tracks (the fast linker solves trackpy's problem) and is recorded, so a trackpy run
    resumes only with ``--linker trackpy``."""
    params = json.loads((cli_reference / MANIFEST_NAME).read_text())["params"]
    assert "('linker', 'fast')" in params["link"]
    out = tmp_path / "tp"
    assert _cli(*_cli_args(movie, out), "--linker", "trackpy", "--no-profile") == 0
    man = json.loads((out / MANIFEST_NAME).read_text())
    assert "('linker', 'trackpy')" in man["params"]["link"]
    pd.testing.assert_frame_equal(pd.read_parquet(out / "tracks.parquet"),
                                  pd.read_parquet(cli_reference / "tracks.parquet"))
    assert _sha(out / "features.parquet") == _sha(cli_reference / "features.parquet")
    capsys.readouterr()
    assert _cli(*_cli_args(movie, out), "--no-profile") == 2  # the default is fast
    err = capsys.readouterr().err
    assert "other parameters (link:" in err and "'trackpy'" in err and "'fast'" in err
    assert _cli(*_cli_args(movie, out), "--linker", "trackpy", "--no-profile") == 0
    assert json.loads(capsys.readouterr().out)["chunks_processed"] == {"detect": 0, "link": 0}


def test_cli_needs_sizes_and_names_the_flag(movie, tmp_path, capsys):
    assert _cli(str(movie), "--out", str(tmp_path / "o"), "--no-progress") == 2
    assert "--d-small-px: particle diameter in px is needed" in capsys.readouterr().err
    assert _cli(str(movie), "--d-small-px", "9", "--d-large-px", "18", "--workers", "0",
                "--out", str(tmp_path / "o")) == 2
    assert "--workers" in (err := capsys.readouterr().err) and "expected an integer >= 1" in err
    assert _cli("--out", str(tmp_path / "o"), "--d-small-px", "9", "--d-large-px", "18") == 2
    assert "SOURCE: give the frames" in capsys.readouterr().err
    assert _cli(str(tmp_path / "nothing"), "--d-small-px", "9", "--d-large-px", "18",
                "--out", str(tmp_path / "o")) == 2
    assert "nothing" in capsys.readouterr().err


def test_cli_reports_unreadable_frames_with_their_numbers(movie, tmp_path, capsys):
    import shutil

    bad = tmp_path / "frames"
    bad.mkdir()
    for k in range(12):
        shutil.copy(movie / f"frame_{k:06d}.png", bad)
    (bad / "frame_000005.png").write_bytes(b"not a png")
    args = [str(bad), "--d-small-px", "9", "--d-large-px", "18", "--chunk-frames", "4",
            "--workers", "1", "--no-progress", "--no-profile", "--out", str(tmp_path / "o")]
    assert _cli(*args) == 2
    err = capsys.readouterr().err
    assert "1 chunk(s) failed: frames 4-7" in err and "frame 5" in err and "frame_000005.png" in err
    man = json.loads((tmp_path / "o" / MANIFEST_NAME).read_text())
    assert sorted(man["stages"]["detect"]) == ["part-000000000-000000003.parquet",
                                               "part-000000008-000000011.parquet"]


# --- the real detector and linker --------------------------------------------------------------


def test_real_pipeline_tracks_do_not_depend_on_chunking(tmp_path):
    """SyntheticExperiment -> Detector -> link_tracks: chunks of 13 frames with stitching give
    exactly the tracks of linking all 40 frames at once with the same shear predictor."""
    from shearseg.imaging.synth import SyntheticExperiment
    from shearseg.imaging.track import link_tracks
    from shearseg.pipeline.tasks import LinkTask, _predictor_sample

    exp = SyntheticExperiment(n_frames=40, shape=(120, 240), px_per_mm=3.0, fps=45.0, seed=2)
    kw = dict(d_small_px=9.0, d_large_px=18.0, progress=False, profile=False)
    chunked = analyze(exp, tmp_path / "c13", chunk_frames=13, **kw)
    got = pd.read_parquet(chunked.tracks_path)
    # reference: one linking of the whole movie with the predictor the pipeline estimated
    feats = pd.read_parquet(chunked.features_path)
    parts = [(p.name, int(p.name[5:14]), int(p.name[15:24]))
             for p in sorted((tmp_path / "c13" / "features").glob("part-*.parquet"))]
    task = LinkTask((), 9.0).prepare(_predictor_sample(tmp_path / "c13" / "features", parts,
                                                       exp.frame_index))
    whole = link_tracks(feats, predictor=task.predictor, min_length=10)
    pd.testing.assert_frame_equal(_relabel(got), _relabel(whole)[got.columns], check_dtype=False)
    assert chunked.n_particles == whole["particle"].nunique() > 50
    span = got.groupby("particle")["frame"].agg(["min", "max"])
    assert ((span["min"] // 13) != (span["max"] // 13)).sum() > 20  # stitched trajectories


def test_cli_profile_json_is_what_shearseg_profile_prints(cli_reference, capsys):
    from shearseg.cli import main

    profile = json.loads((cli_reference / "profile.json").read_text())
    capsys.readouterr()
    assert main(["profile", str(cli_reference / "tracks.parquet"), "--json", "--bins", "16"]) == 0
    assert json.loads(capsys.readouterr().out) == profile
    tracks = pd.read_parquet(cli_reference / "tracks.parquet")
    assert profile["n_rows"] == len(tracks) > 0 and profile["success"]


def _analyze_interrupted(movie: Path, out: Path) -> tuple[int | None, str]:
    """``shearseg analyze`` sent Ctrl-C once a detect chunk is in the manifest: (exit status,
    stderr), or (None, stderr) where the run ended before the signal could land."""
    cmd = [sys.executable, "-m", "shearseg.cli", "analyze", *_cli_args(movie, out)]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=_sigint_as_at_a_terminal)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60:
            assert proc.poll() is None, f"ended before it was interrupted: {proc.stderr.read()}"
            try:
                if json.loads((out / MANIFEST_NAME).read_text())["stages"].get("detect"):
                    break
            except (FileNotFoundError, json.JSONDecodeError):
                pass
            time.sleep(0.01)
        if proc.poll() is not None:  # finished between the manifest read and the signal
            return None, proc.stderr.read()
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the whole process group
        rc = proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    err = proc.stderr.read()
    return (None if rc == 0 and (out / "tracks.parquet").exists() else rc), err


def test_cli_killed_by_ctrl_c_resumes_to_identical_outputs(movie, cli_reference, tmp_path):
    # the 40-frame movie is analysed in about a second after its learning: on a loaded machine
    # the run can end before the signal lands, which says nothing about Ctrl-C; such a run is
    # tried again in a fresh folder (3 tries), an interrupted one must give 130
    for k in range(3):
        out = tmp_path / f"o{k}"
        rc, err = _analyze_interrupted(movie, out)
        if rc is not None:
            break
    assert rc == 130, err
    assert "interrupted" in err
    assert not (out / "tracks.parquet").exists()
    from shearseg.cli import main

    assert main(["analyze", *_cli_args(movie, out)]) == 0
    for name in ("features.parquet", "tracks.parquet", "profile.json"):
        assert _sha(out / name) == _sha(cli_reference / name), name


def test_cli_ctrl_c_inside_compiled_code_is_an_interruption(monkeypatch, capsys):
    """Ctrl-C while a numba function runs reaches Python as a SystemError caused by the
    KeyboardInterrupt (seen in the test above, now and then): exit 130, not a crash; any other
    SystemError is raised."""
    from shearseg import cli
    from shearseg.commands import analyze as command

    def interrupted(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise SystemError("CPUDispatcher(...) returned a result with an exception set") \
                from exc

    monkeypatch.setattr(command, "run", interrupted)
    assert cli.main(["analyze", "x", "--out", "o"]) == 130
    assert "interrupted" in capsys.readouterr().err

    def broken(args):
        raise SystemError("something else")

    monkeypatch.setattr(command, "run", broken)
    assert cli.main(["analyze", "x", "--out", "o"]) == 1  # an internal error, not an interruption
    assert "internal error: SystemError: something else" in capsys.readouterr().err


def test_cli_config_gives_the_same_run_as_the_flags(movie, cli_reference, tmp_path, capsys):
    """--config (sizes in mm x px_per_mm, camera, analysis, [files] frames) resumes the run made
    with the equivalent flags: every chunk is reused, the outputs are the same bytes."""
    import shutil

    from shearseg.experiment import preset_path

    text = preset_path("paper").read_text()
    for old, new in [("fps = 450.0", "fps = 45.0"), ("px_per_mm = 10.0", "px_per_mm = 3.0"),
                     ("exclude_before_s = 37.0       # initial", "exclude_before_s = 0.0 #"),
                     ("bins = 30", "bins = 16")]:
        assert old in text
        text = text.replace(old, new, 1)
    toml = tmp_path / "exp.toml"
    toml.write_text(text + f'\n[files]\nframes = "{movie}"\n')
    out = tmp_path / "o"
    shutil.copytree(cli_reference, out)
    capsys.readouterr()
    assert _cli("--config", str(toml), "--out", str(out), "--workers", "1", "--chunk-frames",
                "8", "--no-progress") == 0
    brief = json.loads(capsys.readouterr().out)
    assert brief["chunks_processed"] == {"detect": 0, "link": 0}
    for name in ("features.parquet", "tracks.parquet", "profile.json"):
        assert _sha(out / name) == _sha(cli_reference / name), name


@pytest.mark.slow
@pytest.mark.parametrize("delay_s", [0.5, 1.5, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0])
def test_killed_at_any_moment_resumes_to_identical_result(tmp_path, reference, delay_s):
    """SIGKILL after a fixed delay: start-up, detection, linking, stitching or assembly."""
    out = tmp_path / "o"
    code = DRIVER.format(n=N_FRAMES, delay=0.03, workers=1)
    proc = subprocess.Popen([sys.executable, "-c", code, str(out)], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(delay_s)
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    _run(out)
    _same_outputs(out, reference.out_dir)


def test_profile_in_bounded_memory_recovers_the_same_fit(tmp_path):
    """Above ``profile_max_rows`` the profile is histogrammed batch by batch on a grid fitted to
    a subsample; on tracks with a known profile it finds what measure_profile finds."""
    from shearseg.pipeline.analysis import _measure_profile
    from shearseg.profile import measure_profile
    from shearseg.testing import synthetic_tracks

    tracks = synthetic_tracks(n_samples=120_000, seed=3)  # u0 = 0.866, lam = 0.205, c = 0.134
    path = tmp_path / "tracks.parquet"
    tracks.to_parquet(path, index=False)
    from shearseg.profile import ProfileOptions

    kw = dict(n_rows=len(tracks), fps=450.0, px_per_mm=10.0, d_large_mm=6.0,
              options=ProfileOptions(bins=30, exclude_before_s=37.0),
              frame_rows=int(tracks.attrs["shearseg"]["frame_shape"][0]))
    exact = _measure_profile(path, max_rows=len(tracks), **kw)
    assert exact.to_dict() == measure_profile(tracks, fps=450.0, px_per_mm=10.0, d_large_mm=6.0,
                                              bins=30, exclude_before_s=37.0,
                                              where=str(path)).to_dict()
    bounded = _measure_profile(path, max_rows=10_000, **kw)
    used, _, total = bounded.params["grid_from"].split()[:3]
    assert int(used) <= 10_000 + 36 < int(total)  # every 12th sample + 3 extremes per batch
    a, b = exact.fit, bounded.fit
    for name, truth in (("u0", 0.866), ("lam", 0.205), ("c", 0.134)):
        err = getattr(a, f"{name}_err")
        assert abs(getattr(b, name) - getattr(a, name)) < err, name      # same fit, within 1 sigma
        assert abs(getattr(b, name) - truth) < 4 * err, name             # and right


# --- issue 13: reuse without a cluster, quiet logs, progress, Ctrl-C, --frames, defaults -------


def test_rerun_with_every_chunk_done_starts_no_cluster_and_says_reused(tmp_path, monkeypatch,
                                                                       caplog):
    import logging

    from shearseg.pipeline import analysis

    out = tmp_path / "o"
    _run(out)

    def no_cluster(*args, **kwargs):
        raise AssertionError("an executor was started for a run with nothing to do")

    monkeypatch.setattr(analysis, "_make_executor", no_cluster)
    with caplog.at_level(logging.INFO, logger="shearseg"):
        res = _run(out, workers=2)  # workers are not recorded: a resumed run may change them
    assert res.reused and res.to_dict()["reused"] is True
    assert (res.detect.reused, res.link.reused) == (6, 6)
    assert "all 6 chunks reused" in caplog.text and "every chunk" in caplog.text
    assert "every chunk reused" in res.report()


def test_progress_bars_are_off_when_stderr_is_not_a_terminal(capsys):
    from shearseg.pipeline.executors import _progress

    bar = _progress(10, 0, "detect", enabled=True)  # pytest captures stderr: not a TTY
    bar.update(10)
    bar.close()
    assert bar.disable and capsys.readouterr().err == ""
    assert _progress(10, 0, "detect", enabled=False).disable


def test_options_objects_are_the_same_run_as_keywords(tmp_path, reference):
    from shearseg.pipeline import ExecutionOptions, LinkOptions

    out = tmp_path / "o"
    res = analyze(BlobMovie(N_FRAMES), out, d_small_px=5.0, d_large_px=10.0, profile=False,
                  linking=LinkOptions(min_length=1),
                  execution=ExecutionOptions(chunk_frames=10, progress=False),
                  detect=BlobDetect(), link=NearestLink())
    _same_outputs(out, reference.out_dir)
    assert res.n_particles == reference.n_particles
    with pytest.raises(TypeError, match="unexpected keyword argument 'chunk_size'"):
        _run(tmp_path / "x", chunk_size=10)
    with pytest.raises(InputError, match="max_window = 40: expected an odd"):
        LinkOptions(max_window=40)
    with pytest.raises(InputError, match="on_error = 'ignore'"):
        ExecutionOptions(on_error="ignore")


def test_frames_selects_part_of_the_source(tmp_path):
    res = _run(tmp_path / "o", frames="10:30")
    assert res.detect.n_frames == 20
    assert pd.read_parquet(res.features_path)["frame"].between(10, 29).all()
    res = _run(tmp_path / "t", frames="-15:")
    assert res.detect.n_frames == 15


def test_cli_analyze_defaults_match_reproduce_and_track(movie, tmp_path, capsys):
    """Issue 13.13: --workers 1 by default (as reproduce: no cluster), the fast linker (as
    track), --frames."""
    from shearseg.commands import analyze as cmd
    from shearseg.commands import track as track_cmd

    p = argparse.ArgumentParser()
    cmd.add_arguments(p)
    args = p.parse_args(["x", "--out", "o"])
    assert args.workers == 1 and args.linker == "fast" and args.frames is None
    p = argparse.ArgumentParser()
    track_cmd.add_arguments(p)
    assert p.parse_args(["f.parquet", "--out", "t.parquet"]).linker == "fast"
    out = tmp_path / "f"
    argv = [a for a in _cli_args(movie, out) if a not in ("--workers", "1")]
    assert _cli(*argv, "--frames", "8:24", "--no-profile") == 0
    assert json.loads(capsys.readouterr().out)["frames"] == 16


@pytest.mark.slow
def test_ctrl_c_of_a_dask_run_prints_no_worker_tracebacks(tmp_path):
    """Issue 13.14: the workers ignore SIGINT (the driver stops the cluster); before, every
    nanny and worker printed a KeyboardInterrupt traceback (about 68 lines for 2 workers)."""
    out = tmp_path / "o"
    code = textwrap.dedent("""
        import sys
        from shearseg.pipeline import analyze
        from shearseg.testing import BlobDetect, BlobMovie, NearestLink
        try:
            analyze(BlobMovie(400, delay_s=0.05), sys.argv[1], d_small_px=5.0, d_large_px=10.0,
                    chunk_frames=10, detect=BlobDetect(), link=NearestLink(), profile=False,
                    progress=False, workers=2, min_length=1)
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            sys.exit(130)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code, str(out)], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            preexec_fn=_sigint_as_at_a_terminal)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 120:
            try:
                if json.loads((out / MANIFEST_NAME).read_text())["stages"].get("detect"):
                    break
            except (FileNotFoundError, json.JSONDecodeError, KeyError):
                pass
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    text = err.decode()
    assert proc.returncode == 130, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text


def test_dask_loggers_are_quiet_at_v_and_open_at_vv():
    import logging

    from shearseg.cli import configure_logging
    from shearseg.pipeline.executors import quiet_dask_loggers

    dist = logging.getLogger("distributed")
    saved = (dist.level, logging.getLogger().level, logging.getLogger("shearseg").level)
    try:
        dist.setLevel(logging.INFO)  # what distributed's own config sets
        configure_logging(verbose=1)
        quiet_dask_loggers()
        assert dist.getEffectiveLevel() == logging.WARNING
        assert logging.getLogger("shearseg").getEffectiveLevel() == logging.DEBUG
        dist.setLevel(logging.INFO)
        configure_logging(verbose=2)
        quiet_dask_loggers()
        assert dist.getEffectiveLevel() == logging.INFO  # -vv: left open
    finally:
        dist.setLevel(saved[0])
        root = logging.getLogger()
        root.setLevel(saved[1])
        logging.getLogger("shearseg").setLevel(saved[2])
        for h in [h for h in root.handlers if getattr(h, "_shearseg", False)]:
            root.removeHandler(h)


def test_cli_analyze_reads_the_camera_and_sizes_from_synth_json(movie, tmp_path, capsys):
    """Frames written by ``shearseg synth`` carry fps, px/mm and the diameters in synth.json:
    ``analyze FRAMES --out OUT`` needs no flags (before: --d-small-px was required)."""
    import shutil

    frames = tmp_path / "frames"
    shutil.copytree(movie, frames)
    assert _cli(str(frames), "--out", str(tmp_path / "a"), "--no-progress", "--chunk-frames",
                "8", "--bins", "16", "--no-profile") == 2  # no sizes
    capsys.readouterr()
    (frames / "synth.json").write_text(json.dumps({"fps": 45.0, "px_per_mm": 3.0,
                                                   "d_small_mm": 3.0, "d_large_mm": 6.0}))
    assert _cli(str(frames), "--out", str(tmp_path / "b"), "--no-progress", "--chunk-frames",
                "8", "--bins", "16") == 0
    out = json.loads(capsys.readouterr().out)
    prof = json.loads((tmp_path / "b" / "profile.json").read_text())
    assert out["frames"] == 40 and prof["fps"] == 45.0 and prof["px_per_mm"] == 3.0
    man = json.loads((tmp_path / "b" / MANIFEST_NAME).read_text())
    assert man["params"]["d_small_px"] == 9.0 and man["params"]["d_large_px"] == 18.0
