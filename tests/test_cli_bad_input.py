"""Bad invocations of the real ``shearseg`` entry point: exit 2, one message, no traceback.

Issue 13 asks that no Python traceback reach the user from any command on any bad input. Each
case runs ``python -m shearseg ...`` in a process of its own (the console script's code path) on
tiny inputs made in a temporary folder, and asserts exit status 2, a message on stderr naming the
command, and no "Traceback". The processes are forked from one interpreter that has imported the
libraries once (``_cli_forkrun.py``: a fresh interpreter spends 1-2 s of CPU on imports alone,
which made this list the slowest fixture of the suite, about 40 s on 2 cores), two at a time;
``test_forked_run_is_the_real_interpreters`` checks on a few cases that the outcome is the one
of a real ``python -m shearseg`` subprocess.

A case that fails here because of code another engineer owns is kept, with ``known=`` naming
the owner and the behaviour: a strict xfail, listed in every run's summary and failing as an
XPASS once fixed. The test is the honest list of what still reaches the user.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 120


@dataclass(frozen=True)
class Case:
    id: str
    argv: tuple[str, ...]
    stderr_has: str = ""          # a word the message must contain (case-insensitive)
    slow: bool = False
    known: str = ""               # a known failure in another owner's code: who and what


def C(id: str, *argv: str, has: str = "", slow: bool = False,  # noqa: N802
      known: str = "") -> Case:
    return Case(id, tuple(argv), has, slow or id in SLOW_IDS, known)


SIZES = ("--d-small-px", "8", "--d-large-px", "16")
CAMERA = ("--fps", "50", "--px-per-mm", "10")
PROFILE = ("--u0", "0.866", "--lam", "0.205", "--c", "0.134", "--z-bottom-mm", "6",
           "--z-top-mm", "30")
NOWHERE = "/proc/shearseg-nowhere"  # cannot be created, even by root

# Cases that repeat a code path another case already covers run with --runslow only, so the
# default list stays near one minute of CPU (each case starts an interpreter: 0.4-1.8 s CPU)
SLOW_IDS = frozenset({
    "flag-not-a-number",
    "solve-nt-few",
    "solve-s-inf",
    "solve-t-end-negative",
    "solve-times-text",
    "solve-z0-outside",
    "solve-s-negative",
    "solve-out-folder",
    "solve-plot-suffix",
    "solve-profile-2rows",
    "solve-profile-bad-toml-as-table",
    "solve-from-profile-missing",
    "solve-physical-incomplete",
    "proxy-points-few",
    "proxy-out-suffix",
    "proxy-tf-negative",
    "calibrate-header-only",
    "calibrate-bad-toml-as-heights",
    "detect-size-nan",
    "detect-out-folder",
    "detect-frames-step-zero",
    "detect-config-missing",
    "detect-chunk-zero",
    "detect-frames-empty",
    "track-min-length-zero",
    "track-out-suffix",
    "profile-bins-zero",
    "analyze-workers-zero",
    "reproduce-config-missing",
    "synth-noise-nan",
    "synth-scale-negative",
    "dem-bin-negative",
    "dem-units-unknown",
    "concentration-scale-negative",
    "fit-phi-missing",
})

CASES: list[Case] = [
    # --- the dispatcher
    C("no-command"),
    C("unknown-command", "nosuch"),
    C("unknown-flag", "solve", "--no-such-flag"),
    C("flag-missing-value", "solve", "--cells"),
    C("flag-not-a-number", "solve", "--cells", "many"),
    # --- solve (issue 13 item 4: a profile that is not dimensionless)
    C("solve-physical-numbers", "solve", "--u0", "4.94", "--lam", "5.65", "--c", "0.74",
      has="u(0)"),
    C("solve-u0-nan", "solve", "--u0", "nan", has="--u0"),
    C("solve-cells-few", "solve", "--cells", "5", has="--cells"),
    C("solve-nt-few", "solve", "--nt", "1", has="--nt"),
    C("solve-z0-outside", "solve", "--z0", "1.5", has="z0"),
    C("solve-s-negative", "solve", "--s", "-1", has="--s"),
    C("solve-s-inf", "solve", "--s", "inf", has="--s"),
    C("solve-t-end-negative", "solve", "--t-end", "-5", has="--t-end"),
    C("solve-times-text", "solve", "--times", "1,a", has="--times"),
    C("solve-times-nan", "solve", "--times", "1,nan", has="times"),
    C("solve-linear-not-dimensionless", "solve", "--profile", "linear", "--u0", "5", "--c", "1",
      has="u(0)"),
    C("solve-diffusion-exact", "solve", "--diffusion", "1e-3", has="--diffusion"),
    C("solve-physical-incomplete", "solve", "--u0-mm-s", "4.9", has="--lam-mm"),
    C("solve-two-profiles", "solve", "--u0", "0.8", "--u0-mm-s", "4", has="one way"),
    C("solve-out-proc", "solve", "--out", f"{NOWHERE}/sol.nc", has="--out"),
    C("solve-out-under-file", "solve", "--out", "{tmp}/afile/sol.nc", has="afile"),
    C("solve-out-folder", "solve", "--out", "{tmp}/adir", has="--out"),
    C("solve-plot-suffix", "solve", "--plot", "{tmp}/p.xyz", has="--plot"),
    C("solve-profile-missing", "solve", "--profile-file", "{tmp}/missing.csv", has="missing"),
    C("solve-profile-mm", "solve", "--profile-file", "{tmp}/profile_mm.csv", has="z runs"),
    C("solve-profile-2rows", "solve", "--profile-file", "{tmp}/profile_2rows.csv"),
    C("solve-profile-nocols", "solve", "--profile-file", "{tmp}/heights.csv", has="columns"),
    C("solve-profile-bad-toml-as-table", "solve", "--profile-file", "{tmp}/bad.toml"),
    C("solve-from-profile-not-json", "solve", "--from-profile", "{tmp}/bad.toml", has="JSON"),
    C("solve-from-profile-failed-fit", "solve", "--from-profile", "{tmp}/failed_profile.json",
      has="failed"),
    C("solve-from-profile-missing", "solve", "--from-profile", "{tmp}/nothere.json"),
    # --- proxy
    C("proxy-a-negative", "proxy", "--a", "-1", "--eps", "0.1", has="--a"),
    C("proxy-a-metres", "proxy", "--a", "0.042", "--eps", "0.072", has="--a"),  # item 8
    C("proxy-eps-negative", "proxy", "--a", "42", "--eps", "-0.1", has="--eps"),  # item 6
    C("proxy-tf-negative", "proxy", "--a", "42", "--eps", "0.1", "--tf", "-5", has="tf"),
    C("proxy-points-few", "proxy", "--a", "42", "--eps", "0.1", "--points", "3"),
    C("proxy-out-proc", "proxy", "--a", "42", "--eps", "0.1", "--out", f"{NOWHERE}/p.csv"),
    C("proxy-out-suffix", "proxy", "--a", "42", "--eps", "0.1", "--out", "{tmp}/p.txt"),
    C("proxy-plot-under-file", "proxy", "--a", "42", "--eps", "0.1", "--plot",
      "{tmp}/afile/p.png"),
    # --- calibrate (height records)
    C("calibrate-missing", "calibrate", "{tmp}/missing.csv", has="missing"),
    C("calibrate-metres", "calibrate", "{tmp}/heights_m.csv"),
    C("calibrate-milliseconds", "calibrate", "{tmp}/heights_ms.csv", has="ms"),
    # Times in minutes are not bad input on their own (a short DEM record looks the same); they
    # are warned against the experiment's expected t_f with --config (test_calibrate).
    C("calibrate-nan", "calibrate", "{tmp}/heights_nan.csv"),
    C("calibrate-header-only", "calibrate", "{tmp}/heights_empty.csv"),
    C("calibrate-wrong-columns", "calibrate", "{tmp}/profile_mm.csv"),
    C("calibrate-bad-toml-as-heights", "calibrate", "{tmp}/bad.toml"),
    C("calibrate-boot-negative", "calibrate", "{tmp}/heights.csv", "--boot", "-1"),
    C("calibrate-plot-dir-is-file", "calibrate", "{tmp}/heights.csv", "--plot-dir",
      "{tmp}/afile", "--boot", "0"),
    C("calibrate-range-reversed", "calibrate", "{tmp}/heights.csv", "--a-range", "44", "37",
      "--boot", "0"),
    # --- detect
    C("detect-missing-source", "detect", "{tmp}/missing", "--out", "{tmp}/f.csv", *SIZES),
    C("detect-empty-folder", "detect", "{tmp}/emptydir", "--out", "{tmp}/f.csv", *SIZES),
    C("detect-not-an-image", "detect", "{tmp}/heights.csv", "--out", "{tmp}/f.csv", *SIZES),
    C("detect-no-sizes", "detect", "{tmp}/frames", "--out", "{tmp}/f.csv", has="--d-small-px"),
    C("detect-size-negative", "detect", "{tmp}/frames", "--out", "{tmp}/f.csv",
      "--d-small-px", "-8", "--d-large-px", "16"),
    C("detect-size-nan", "detect", "{tmp}/frames", "--out", "{tmp}/f.csv",
      "--d-small-px", "nan", "--d-large-px", "16"),
    C("detect-sizes-swapped", "detect", "{tmp}/frames", "--out", "{tmp}/f.csv",
      "--d-small-px", "16", "--d-large-px", "8"),
    C("detect-out-suffix", "detect", "{tmp}/frames", "--out", "{tmp}/f.txt", *SIZES),
    C("detect-out-proc", "detect", "{tmp}/frames", "--out", f"{NOWHERE}/f.parquet", *SIZES),
    C("detect-out-under-file", "detect", "{tmp}/frames", "--out", "{tmp}/afile/f.parquet",
      *SIZES),
    C("detect-out-folder", "detect", "{tmp}/frames", "--out", "{tmp}/adir", *SIZES),
    C("detect-frames-text", "detect", "{tmp}/frames", "--out", "{tmp}/f.csv", "--frames", "a:b",
      *SIZES, has="--frames"),
    C("detect-frames-empty", "detect", "{tmp}/frames", "--out", "{tmp}/f.csv", "--frames",
      "5:2", *SIZES, has="--frames"),
    C("detect-frames-past-end", "detect", "{tmp}/frames", "--out", "{tmp}/f.csv", "--frames",
      "190:500", *SIZES, has="--frames"),
    C("detect-out-exists", "detect", "{tmp}/frames", "--out", "{tmp}/exists.parquet", *SIZES,
      has="--force"),
    C("detect-frames-stop-past-end", "detect", "{tmp}/frames", "--out", "{tmp}/f.csv",
      "--frames", "1:500", *SIZES, has="past the end"),
    C("detect-frames-step-zero", "detect", "{tmp}/frames", "--out", "{tmp}/f.csv",
      "--frames", "0:2:0", *SIZES),
    C("detect-bad-toml", "detect", "{tmp}/frames", "--out", "{tmp}/f.csv", "--config",
      "{tmp}/bad.toml", has="bad.toml"),
    C("detect-config-missing", "detect", "{tmp}/frames", "--out", "{tmp}/f.csv", "--config",
      "{tmp}/missing.toml"),
    C("detect-chunk-zero", "detect", "{tmp}/frames", "--out", "{tmp}/f.csv", "--chunk-frames",
      "0", *SIZES),
    # --- track
    C("track-missing", "track", "{tmp}/missing.csv", "--out", "{tmp}/t.csv"),
    C("track-wrong-columns", "track", "{tmp}/heights.csv", "--out", "{tmp}/t.csv"),
    C("track-out-suffix", "track", "{tmp}/features.csv", "--out", "{tmp}/t.txt", *SIZES),
    C("track-out-proc", "track", "{tmp}/features.csv", "--out", f"{NOWHERE}/t.csv", *SIZES),
    C("track-memory-negative", "track", "{tmp}/features.csv", "--out", "{tmp}/t.csv",
      "--memory", "-1", *SIZES),
    C("track-min-length-zero", "track", "{tmp}/features.csv", "--out", "{tmp}/t.csv",
      "--min-length", "0", *SIZES),
    C("track-no-sizes", "track", "{tmp}/features_no_r.csv", "--out", "{tmp}/t.csv"),
    # --- profile
    C("profile-missing", "profile", "{tmp}/missing.parquet"),
    C("profile-wrong-columns", "profile", "{tmp}/heights.csv"),
    C("profile-fps-negative", "profile", "{tmp}/tracks.csv", "--fps", "-1", "--px-per-mm",
      "10", "--d-large-mm", "1.6", "--bottom-row", "400"),
    C("profile-bins-zero", "profile", "{tmp}/tracks.csv", "--fps", "50", "--px-per-mm", "10",
      "--d-large-mm", "1.6", "--bottom-row", "400", "--bins", "0"),
    C("profile-bad-toml", "profile", "{tmp}/tracks.csv", "--config", "{tmp}/bad.toml"),
    C("profile-table-proc", "profile", "{tmp}/tracks.csv", "--fps", "50", "--px-per-mm", "10",
      "--d-large-mm", "1.6", "--bottom-row", "400", "--table", f"{NOWHERE}/b.csv"),
    C("profile-plot-dir-is-file", "profile", "{tmp}/tracks.csv", "--fps", "50",
      "--px-per-mm", "10", "--d-large-mm", "1.6", "--bottom-row", "400", "--plot-dir",
      "{tmp}/afile"),
    # --- analyze
    C("analyze-missing-source", "analyze", "{tmp}/missing", "--out", "{tmp}/run", *SIZES),
    C("analyze-no-sizes", "analyze", "{tmp}/frames", "--out", "{tmp}/run"),
    C("analyze-out-is-file", "analyze", "{tmp}/frames", "--out", "{tmp}/afile", *SIZES,
      *CAMERA, "--workers", "1", has="afile"),
    C("analyze-out-proc", "analyze", "{tmp}/frames", "--out", f"{NOWHERE}/run", *SIZES,
      *CAMERA, "--workers", "1", has="nowhere"),
    C("analyze-frames-text", "analyze", "{tmp}/frames", "--out", "{tmp}/run", *SIZES, *CAMERA,
      "--workers", "1", "--frames", "a:b", has="--frames"),
    C("analyze-workers-zero", "analyze", "{tmp}/frames", "--out", "{tmp}/run", *SIZES,
      "--workers", "0"),
    C("analyze-bad-toml", "analyze", "--config", "{tmp}/bad.toml", "--out", "{tmp}/run"),
    C("analyze-config-errors", "analyze", "--config", "{tmp}/errors.toml", "--out",
      "{tmp}/run"),
    # --- reproduce
    C("reproduce-bad-toml", "reproduce", "--config", "{tmp}/bad.toml", "--out", "{tmp}/r"),
    C("reproduce-config-missing", "reproduce", "--config", "{tmp}/missing.toml", "--out",
      "{tmp}/r"),
    C("reproduce-config-errors", "reproduce", "--config", "{tmp}/errors.toml", "--out",
      "{tmp}/r"),
    C("reproduce-workers-zero", "reproduce", "--workers", "0", "--out", "{tmp}/r"),
    C("reproduce-preset-unknown", "reproduce", "--print-config", "nosuch"),
    # checked before the synthetic movie is made (else these would run the whole demo)
    C("reproduce-out-is-file", "reproduce", "--out", "{tmp}/afile", has="afile"),
    C("reproduce-out-proc", "reproduce", "--out", f"{NOWHERE}/r", has="nowhere"),
    # --- synth
    C("synth-frames-zero", "synth", "frames", "{tmp}/s", "--frames", "0"),
    C("synth-out-is-file", "synth", "frames", "{tmp}/afile", "--frames", "2", "--width", "64",
      "--height", "64"),
    C("synth-out-proc", "synth", "frames", f"{NOWHERE}/s", "--frames", "2", "--width", "64",
      "--height", "64"),
    C("synth-sizes-swapped", "synth", "frames", "{tmp}/s", "--frames", "2", "--d-small-mm", "6",
      "--d-large-mm", "3"),
    C("synth-scale-negative", "synth", "frames", "{tmp}/s", "--frames", "2", "--px-per-mm", "-1"),
    C("synth-noise-nan", "synth", "frames", "{tmp}/s", "--frames", "2", "--noise", "nan"),
    # --- dem, concentration, fit-phi (issue 12)
    C("dem-missing", "dem", "{tmp}/missing.dump", "--out", "{tmp}/d", "--d-split-mm", "4"),
    C("dem-not-a-dump", "dem", "{tmp}/heights.csv", "--out", "{tmp}/d", "--d-split-mm", "4"),
    C("dem-empty", "dem", "{tmp}/empty.dump", "--out", "{tmp}/d", "--d-split-mm", "4"),
    C("dem-units-unknown", "dem", "{tmp}/tiny.dump", "--out", "{tmp}/d", "--units", "ft"),
    C("dem-out-is-file", "dem", "{tmp}/tiny.dump", "--out", "{tmp}/afile", "--units", "mm",
      "--d-split-mm", "4"),
    C("dem-out-proc", "dem", "{tmp}/tiny.dump", "--out", f"{NOWHERE}/d", "--units", "mm",
      "--d-split-mm", "4"),
    C("dem-bin-negative", "dem", "{tmp}/tiny.dump", "--out", "{tmp}/d", "--units", "mm",
      "--bin-mm", "-1", "--d-split-mm", "4"),
    C("concentration-missing", "concentration", "{tmp}/missing.csv", "--out", "{tmp}/p.parquet"),
    C("concentration-wrong-columns", "concentration", "{tmp}/heights.csv", "--out",
      "{tmp}/p.parquet"),
    C("concentration-out-suffix", "concentration", "{tmp}/features.csv", "--out", "{tmp}/p.txt",
      *CAMERA, "--bottom-row", "64", "--width-px", "64", *SIZES),
    C("concentration-out-proc", "concentration", "{tmp}/features.csv", "--out",
      f"{NOWHERE}/p.parquet", *CAMERA, "--bottom-row", "64", "--width-px", "64", *SIZES),
    C("concentration-scale-negative", "concentration", "{tmp}/features.csv", "--out",
      "{tmp}/p.parquet", "--px-per-mm", "-10", "--fps", "50", "--bottom-row", "64",
      "--width-px", "64", *SIZES),
    C("fit-phi-missing", "fit-phi", "{tmp}/missing.parquet", *PROFILE),
    C("fit-phi-wrong-columns", "fit-phi", "{tmp}/heights.csv", *PROFILE),
    C("fit-phi-region-reversed", "fit-phi", "{tmp}/phi.csv", "--u0", "0.866", "--lam", "0.205",
      "--c", "0.134", "--z-bottom-mm", "30", "--z-top-mm", "6"),
    C("fit-phi-unknown-parameter", "fit-phi", "{tmp}/phi.csv", *PROFILE, "--fit", "q"),
    C("fit-phi-physical-profile", "fit-phi", "{tmp}/phi.csv", "--u0", "4.94", "--lam", "5.65",
      "--c", "0.74", "--z-bottom-mm", "6", "--z-top-mm", "30"),  # item 4, in fit-phi
    C("fit-phi-plot-proc", "fit-phi", "{tmp}/phi.csv", *PROFILE, "--plot", f"{NOWHERE}/f.png"),
]


def _make_inputs(tmp: Path) -> None:
    """Tiny input files, all made here (nothing committed)."""
    import imageio.v3 as iio

    (tmp / "afile").write_text("not a folder\n")
    (tmp / "exists.parquet").write_text("an earlier result\n")
    (tmp / "adir").mkdir()
    (tmp / "emptydir").mkdir()
    frames = tmp / "frames"
    frames.mkdir()
    rng = np.random.default_rng(0)
    for k in range(2):
        img = (rng.random((64, 64)) * 40 + 100).astype(np.uint8)
        iio.imwrite(frames / f"frame_{k:06d}.png", img)
    t = np.arange(0.0, 1000.0, 10.0)
    h = 42.0 - 2.0 * np.exp(-((t - 150.0) / 80.0) ** 2) + 0.01 * rng.standard_normal(t.size)
    pd.DataFrame({"t_s": t, "H_mm": h}).to_csv(tmp / "heights.csv", index=False)
    pd.DataFrame({"t_s": t, "H_mm": h / 1000}).to_csv(tmp / "heights_m.csv", index=False)
    pd.DataFrame({"t_s": t * 1000, "H_mm": h}).to_csv(tmp / "heights_ms.csv", index=False)
    hn = h.copy()
    hn[5] = np.nan
    pd.DataFrame({"t_s": t, "H_mm": hn}).to_csv(tmp / "heights_nan.csv", index=False)
    (tmp / "heights_empty.csv").write_text("t_s,H_mm\n")
    z_mm = np.linspace(6.0, 30.0, 20)
    pd.DataFrame({"z": z_mm, "u": 4.9 * np.exp(-(z_mm - 6) / 5.6) + 0.7}).to_csv(
        tmp / "profile_mm.csv", index=False)
    pd.DataFrame({"z": [0.0, 1.0], "u": [1.0, 0.1]}).to_csv(tmp / "profile_2rows.csv",
                                                          index=False)
    (tmp / "failed_profile.json").write_text(json.dumps(
        {"fit_ok": False, "message": "too few bins", "u0": None, "lam": None, "c": None}))
    (tmp / "bad.toml").write_text("[camera\nfps = = 50\n")
    (tmp / "errors.toml").write_text(
        'name = "bad"\n[particles.small]\nd_mm = -3.0\n[particles.large]\nd_mm = "six"\n'
        "[camera]\nfps = 0\npx_per_mm = -10\n")
    n = 200
    pd.DataFrame({"frame": np.repeat(np.arange(20), 10), "x_px": rng.uniform(0, 64, n),
                  "y_px": rng.uniform(0, 64, n), "size": np.where(rng.random(n) < 0.5, "S", "L"),
                  "score": 1.0, "r_px": 4.0}).to_csv(tmp / "features.csv", index=False)
    pd.read_csv(tmp / "features.csv").drop(columns="r_px").to_csv(tmp / "features_no_r.csv",
                                                                   index=False)
    (tmp / "empty.dump").write_text("")
    snap = ("ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n2\nITEM: BOX BOUNDS pp pp ff\n"
            "0 40\n0 10\n0 40\nITEM: ATOMS id type x y z radius vx\n"
            "1 1 5 5 5 1.5 0.1\n2 2 20 5 20 3 0.0\n")
    (tmp / "tiny.dump").write_text(snap.format(step=0) + snap.format(step=1000))
    zz, tt = np.meshgrid(np.linspace(7.0, 29.0, 12), np.arange(0.0, 100.0, 10.0))
    pd.DataFrame({"t_s": tt.ravel(), "z_mm": zz.ravel(),
                  "phi": np.clip(0.5 + 0.01 * (zz - 18).ravel(), 0, 1)}).to_csv(
        tmp / "phi.csv", index=False)
    m = 4000
    y = rng.uniform(0, 400, m)
    pd.DataFrame({"frame": rng.integers(0, 500, m), "y_px": y,
                  "vx_px_fr": 1.0 * np.exp(-(400 - y) / 80) + 0.02 * rng.standard_normal(m),
                  "size": np.where(rng.random(m) < 0.5, "S", "L"), "particle": np.arange(m),
                  "x_px": rng.uniform(0, 1000, m)}).to_csv(tmp / "tracks.csv", index=False)


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT / "src"), "MPLBACKEND": "Agg",
            "PYTHONWARNINGS": "ignore"}


def _run(case: Case, tmp: Path) -> subprocess.CompletedProcess[str]:
    """``python -m shearseg ...`` in a fresh interpreter."""
    argv = [a.replace("{tmp}", str(tmp)) for a in case.argv]
    env = _env()
    # each case writes into its own working folder, so default outputs never collide
    cwd = tmp / "cwd" / case.id
    cwd.mkdir(parents=True, exist_ok=True)
    try:
        return subprocess.run([sys.executable, "-m", "shearseg", *argv], cwd=cwd, env=env,
                              capture_output=True, text=True, timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired as exc:
        return subprocess.CompletedProcess(exc.cmd, -9, "", f"timed out after {TIMEOUT_S} s")


@pytest.fixture(scope="module")
def results(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
            ) -> dict[str, subprocess.CompletedProcess[str]]:
    """Run every selected case once, concurrently, and keep the outcomes by case id."""
    tmp = tmp_path_factory.mktemp("bad_input")
    _make_inputs(tmp)
    wanted = {item.callspec.params["case"].id for item in request.session.items
              if getattr(item, "originalname", "") == "test_bad_invocation"
              and "case" in getattr(getattr(item, "callspec", None), "params", {})
              and not item.get_closest_marker("skip")}
    run_slow = request.config.getoption("--runslow", default=False)
    todo = [c for c in CASES if c.id in wanted and (run_slow or not c.slow)]
    return _run_forked(todo, tmp)


def _run_forked(cases: list[Case], tmp: Path) -> dict[str, subprocess.CompletedProcess[str]]:
    """Every case in a process forked from one warm interpreter (``_cli_forkrun.py``)."""
    io = tmp / "_io"
    io.mkdir(exist_ok=True)
    jobs = []
    for case in cases:
        cwd = tmp / "cwd" / case.id
        cwd.mkdir(parents=True, exist_ok=True)
        jobs.append({"id": case.id, "argv": [a.replace("{tmp}", str(tmp)) for a in case.argv],
                     "cwd": str(cwd), "io": str(io)})
    env = {**_env(), "SHEARSEG_FORKRUN_WORKERS": str(max(2, os.cpu_count() or 2)),
           "SHEARSEG_FORKRUN_TIMEOUT_S": str(TIMEOUT_S)}
    proc = subprocess.run([sys.executable, str(Path(__file__).with_name("_cli_forkrun.py"))],
                          input=json.dumps(jobs), env=env, capture_output=True, text=True,
                          timeout=TIMEOUT_S * (1 + len(jobs) // 2))
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout)
    return {case.id: subprocess.CompletedProcess(case.argv, *out[case.id]) for case in cases}


def _params() -> list[object]:
    # a known failure stays visible: strict xfail with the owner in the reason (reported by -ra,
    # and an XPASS fails once it is fixed, so the mark is removed then)
    return [pytest.param(c, id=c.id, marks=([pytest.mark.slow] if c.slow else [])
                         + ([pytest.mark.xfail(strict=True, reason=c.known)] if c.known else []))
            for c in CASES]


@pytest.mark.parametrize("case", _params())
def test_bad_invocation(case: Case, results: dict[str, subprocess.CompletedProcess[str]]
                        ) -> None:
    r = results[case.id]
    shown = f"$ shearseg {' '.join(case.argv)}\nexit {r.returncode}\n{r.stderr[-3000:]}"
    assert "Traceback" not in r.stderr, shown
    assert r.returncode == 2, shown
    assert r.stderr.strip(), shown
    if case.stderr_has:
        assert case.stderr_has.lower() in r.stderr.lower(), shown


#: one case per kind of ending: argparse's usage error, an InputError of a command's own check,
#: an InputError from the library after the heavy imports, an OSError mapped to exit 2
REAL_INTERPRETER_IDS = ("no-command", "unknown-flag", "calibrate-nan", "detect-out-proc")


def test_forked_run_is_the_real_interpreters(tmp_path: Path) -> None:
    """The forked child gives the exit status, stdout and stderr of ``python -m shearseg``."""
    _make_inputs(tmp_path)
    cases = [c for c in CASES if c.id in REAL_INTERPRETER_IDS]
    assert len(cases) == len(REAL_INTERPRETER_IDS)
    forked = _run_forked(cases, tmp_path)
    for case in cases:
        real = _run(case, tmp_path)
        got = forked[case.id]
        assert (got.returncode, got.stdout, got.stderr) == (
            real.returncode, real.stdout, real.stderr), case.id
        assert real.returncode == 2 and real.stderr.strip(), case.id


def test_case_ids_unique() -> None:
    ids = [c.id for c in CASES]
    assert len(ids) == len(set(ids))


def test_every_command_has_bad_invocations() -> None:
    """A new command must come with its bad invocations here."""
    from shearseg.cli import _command_modules

    covered = {c.argv[0] for c in CASES if c.argv}
    missing = sorted(m.NAME for m in _command_modules() if m.NAME not in covered)
    assert not missing, f"no bad invocations for: {', '.join(missing)}"
