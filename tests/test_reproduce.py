"""``shearseg reproduce`` end to end (small), its outputs, the report, the command and bad input."""

from __future__ import annotations

import base64
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from shearseg import InputError
from shearseg.cli import main
from shearseg.experiment import Experiment, load_experiment
from shearseg.report import FIGURES, render_html, reproduce, to_jsonable, write_summary
from shearseg.testing.reproduce import experiment_with_short_run, small_default


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("small")
    return reproduce(small_default(), out, n_boot=40, progress=False)


def _check_outputs(res, out: Path) -> dict:
    for name in FIGURES:
        path = out / name
        assert path.is_file() and path.stat().st_size > 5_000, name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    summary = json.loads((out / "summary.json").read_text())  # strict JSON (no NaN)
    assert summary["complete"] is True and summary["errors"] == []
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == len(FIGURES)
    assert "<img" in html and "src=\"fig" not in html  # self-contained: nothing linked
    return summary


def test_small_run_writes_everything(small_run):
    summary = _check_outputs(small_run, small_run.out_dir)
    for key in ("experiment", "derived", "frames", "detection", "tracking", "profile",
                "heights", "calibration", "model", "proxy", "truth", "checks", "paper"):
        assert key in summary, key
    assert summary["frames"]["n_frames"] == 60
    assert summary["detection"]["n_small"] > 0 and summary["detection"]["n_large"] > 0
    assert summary["heights"]["n_runs"] == 11
    assert (small_run.out_dir / "solution.nc").is_file()
    assert (small_run.out_dir / "analysis" / "tracks.parquet").is_file()


def test_summary_is_consistent_with_itself(small_run):
    s = small_run.summary
    cal, feat, model = s["calibration"], s["heights"]["features"], s["model"]
    # the paper's calibration: a = H_peak (H~(0) = a) and the proxy reproduces H_min and dH
    assert cal["a_mm"] == pytest.approx(feat["H_peak_mm"], rel=1e-9)
    assert s["proxy"]["H0_mm"] == pytest.approx(cal["a_mm"], rel=1e-9)
    assert s["proxy"]["H_min_mm"] == pytest.approx(feat["H_min_mm"], abs=2e-3)  # mm, t grid
    # s chosen so that the model's finite t_f is the measured t_f (tf_rule "model")
    assert model["tf_s"] == pytest.approx(feat["tf_s"], rel=1e-6)
    assert model["t0_s"] < model["t1_s"] < model["tf_s"]
    lo, hi = s["derived"]["a_range_mm"]
    assert lo < cal["a_mm"] < hi


def test_calibration_matches_the_best_fit_to_the_generated_heights(small_run):
    s = small_run.summary
    cal, best = s["calibration"], s["truth"]["best_fit"]
    for key in ("a_mm", "eps", "s_per_s"):
        err = cal[f"{key}_err"]
        assert err is not None and err > 0, key
        assert abs(cal[key] - best[key]) <= 2.0 * err, (key, cal[key], best[key], err)
    assert s["checks"]["calibration_within_2sigma"] is True
    # the generator is not the calibrated model: its own parameters are recorded too
    gen = s["truth"]["heights"]
    assert gen["a_mm"] == pytest.approx(Experiment.default().vp_over_a_mm / 0.582, rel=1e-12)


def test_to_dict_and_report_text(small_run):
    d = small_run.to_dict()
    assert set(d["figures"]) == set(FIGURES)
    json.dumps(d, allow_nan=False)
    # the measured t_f calibrates s, and the model's t_f is computed back from s: equal to
    # round-off (one ulp apart for some inputs), not bit for bit
    assert d["tf_s"] == pytest.approx(small_run.summary["model"]["tf_s"], rel=1e-12)
    assert d["complete"] is True
    assert "calibration: a =" in small_run.report()


def test_report_of_a_synthetic_run_shows_the_truth_and_both_calibrations(small_run):
    html = (small_run.out_dir / "report.html").read_text()
    for column in ("ground-truth tracks", "prescribed", "best fit to the generated heights",
                   "least squares"):
        assert f"<th>{column}</th>" in html, column
    assert "time-independence test finds" in html


@pytest.mark.slow
def test_rerun_reuses_the_analysis_and_replaces_the_outputs(small_run, caplog):
    out = small_run.out_dir
    parts = sorted((out / "analysis" / "features").glob("part-*.parquet"))
    assert parts
    before = [p.stat().st_mtime_ns for p in parts]
    with caplog.at_level("INFO", logger="shearseg"):  # workers=2: nothing to do, no cluster
        again = reproduce(small_default(), out, n_boot=40, progress=False, workers=2)
    n = len(parts)
    assert f"detect {n}/{n} chunks reused" in caplog.text, caplog.text
    assert "everything reused from an earlier run, no worker process started" in caplog.text
    assert [p.stat().st_mtime_ns for p in parts] == before  # detections were not redone
    assert again.summary["profile"]["lam"] == small_run.summary["profile"]["lam"]
    assert again.summary["calibration"]["a_mm"] == small_run.summary["calibration"]["a_mm"]


# --- the full default: the numbers against the known truth (slow) ----------------------------


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    return reproduce(None, out, progress=False)


@pytest.mark.slow
def test_full_default_run(full_run):
    s = _check_outputs(full_run, full_run.out_dir)
    assert s["checks"]["calibration_within_2sigma"] is True
    # the measurement chain against the true bead trajectories, within the fit's uncertainty
    sigma = s["profile"]["fit_error_pct"]["deviation_sigma"]
    assert set(sigma) == {"lam", "u0", "c", "lam_mm", "c_mm_s"}
    assert max(abs(v) for v in sigma.values()) <= 2.0, sigma
    assert s["checks"]["velocity_fit_within_2sigma"] is True


@pytest.mark.slow
def test_full_default_velocity_fit_within_2_percent(full_run):
    err = full_run.summary["profile"]["fit_error_pct"]
    for key in ("lam", "u0", "c", "u_scale_mm_s", "u_max_over_central"):
        assert abs(err[key]) <= 2.0, (key, err[key])


@pytest.mark.slow
def test_full_default_velocity_fit_vs_prescribed_profile(full_run):
    err = full_run.summary["profile"]["fit_error_vs_prescribed_pct"]
    for key in ("lam_mm", "c_mm_s", "u_max_over_central"):
        assert abs(err[key]) <= 2.0, (key, err[key])


# --- partial runs never look complete --------------------------------------------------------


def test_failed_run_leaves_no_summary(tmp_path):
    cfg = experiment_with_short_run(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"complete": true}')  # left by an earlier run
    (out / "report.html").write_text("old")
    # the height records are read first, so the bad run is reported before the long step
    with pytest.raises(InputError, match=r"heights.csv: run 'run03' spans 0-1500 s"):
        reproduce(load_experiment(cfg), out, n_boot=0, progress=False)
    assert not (out / "summary.json").exists() and not (out / "report.html").exists()
    assert not list(out.glob(".*.part"))  # no temporary files left behind


# --- the command ----------------------------------------------------------------------------


def test_cli_bad_config_exits_2_with_a_message(tmp_path, capsys):
    p = tmp_path / "exp.toml"
    p.write_text(Experiment.paper().to_toml().replace("fps = ", "fsp = "))
    assert main(["reproduce", "--config", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "exp.toml: [camera] fsp: unknown field; did you mean fps?" in err
    assert not (tmp_path / "o" / "summary.json").exists()


def test_cli_missing_config_and_bad_options(tmp_path, capsys):
    assert main(["reproduce", "--config", str(tmp_path / "none.toml")]) == 2
    assert "none.toml: experiment description not found" in capsys.readouterr().err
    assert main(["reproduce", "--workers", "0"]) == 2
    assert "--workers 0: must be at least 1" in capsys.readouterr().err
    assert main(["reproduce", "--boot", "-1"]) == 2
    assert "--boot -1: must be at least 0" in capsys.readouterr().err


def test_cli_paper_config_without_frames_is_an_input_error(tmp_path, capsys):
    code = main(["reproduce", "--config", "paper", "--out", str(tmp_path)])
    assert code == 2
    assert "no frames: give [files] frames" in capsys.readouterr().err


def test_cli_print_config_round_trips(capsys, tmp_path):
    assert main(["reproduce", "--print-config", "paper"]) == 0
    text = capsys.readouterr().out
    p = tmp_path / "mine.toml"
    p.write_text(text)
    assert load_experiment(p) == Experiment.paper()


def test_cli_help_has_examples(capsys):
    with pytest.raises(SystemExit) as info:
        main(["reproduce", "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "examples:" in out and "shearseg reproduce --out demo-output" in out


# --- the report on its own -------------------------------------------------------------------


def test_html_marks_missing_figures_and_numbers():
    html = render_html({"experiment": {"name": "x"}, "calibration": {"a_mm": float("nan")}},
                       dict.fromkeys(FIGURES))
    assert html.count("was not produced") == len(FIGURES)
    assert "&mdash;" in html and "nan" not in html.lower().replace("&mdash;", "")


def test_html_embeds_a_figure(tmp_path):
    png = tmp_path / "f.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\nfake")
    html = render_html({}, {"fig3_velocity_profile.png": png})
    b64 = base64.b64encode(png.read_bytes()).decode()
    assert f"data:image/png;base64,{b64}" in html


def test_summary_is_strict_json(tmp_path):
    p = write_summary({"a": np.float64(1.0), "b": [np.nan, np.inf], "c": np.arange(3),
                       "d": Path("x")}, tmp_path / "s.json")
    assert json.loads(p.read_text()) == {"a": 1.0, "b": [None, None], "c": [0, 1, 2], "d": "x"}
    assert to_jsonable(pd.Series([1.0]).to_numpy()) == [1.0]


def test_checks_keep_velocity_and_calibration_apart():
    from shearseg.report.truth import truth_checks as _checks

    summary = {
        "profile": {"fit_error_pct": {"lam": 1.0, "u0": -0.5, "c": 1.5, "u_scale_mm_s": 0.2,
                                      "u_max_over_central": 1.9,
                                      "deviation_sigma": {"lam": 3.0, "u0": 0.1}}},
        "truth": {"best_fit": {"a_mm": 42.0, "eps": 0.07, "s_per_s": 0.02}},
        "calibration": {"success": True, "a_mm": 42.01, "a_mm_err": 0.01,
                        "eps": 0.071, "eps_err": 0.001, "s_per_s": 0.021, "s_per_s_err": 0.002},
    }
    c = _checks(summary)
    assert c["velocity_fit_within_2pct"] is True and c["velocity_fit_within_2sigma"] is False
    assert c["a_mm_deviation_sigma"] == pytest.approx(1.0)
    assert c["calibration_within_2sigma"] is True
    summary["calibration"]["eps"] = 0.0731
    assert _checks(summary)["calibration_within_2sigma"] is False


def test_html_for_real_data_hides_the_truth_columns_and_shows_least_squares():
    summary = {"experiment": {"name": "lab"},
               "calibration": {"a_mm": 41.5, "a_mm_err": 0.02, "eps": 0.074, "eps_err": 0.002,
                               "s_per_s": 0.0197, "s_per_s_err": 0.003},
               "calibration_lsq": {"a_mm": 41.73, "a_mm_err": 0.0034, "eps": 0.0712,
                                   "eps_err": 0.0007, "s_per_s": 0.0373,
                                   "s_per_s_err": 0.0002},
               "profile": {"lam": 0.21, "lam_err": 0.005}}
    html = render_html(summary, dict.fromkeys(FIGURES))
    for column in ("ground-truth tracks", "prescribed", "best fit to the generated heights"):
        assert column not in html, column
    assert "<th>least squares</th>" in html and "41.73 &plusmn; 0.0034" in html
    assert "0.0373 &plusmn; 0.0002" in html


def test_report_context_fails_loudly_on_a_missing_key(small_run):
    from shearseg import ShearsegError
    from shearseg.report import ReportContext

    ctx = ReportContext.from_summary(small_run.summary, strict=True)
    assert ctx.profile.lam == small_run.summary["profile"]["lam"] and ctx.synthetic
    broken = json.loads(json.dumps(small_run.summary))
    del broken["profile"]["lam_mm"]
    with pytest.raises(ShearsegError, match=r"summary\[profile\] has no 'lam_mm'"):
        ReportContext.from_summary(broken, strict=True)
    # a standard error may be missing (no bootstrap): shown without one
    del broken["profile"]["lam_mm_err"], broken["heights"]["features"]["H0_mm_err"]
    broken["profile"]["lam_mm"] = 6.0
    ctx = ReportContext.from_summary(broken, strict=True)
    assert ctx.features.H0_mm_err is None and ctx.profile.lam_mm_err is None


def test_template_names_are_checked():
    import jinja2

    from shearseg.report.build import _num

    with pytest.raises(jinja2.UndefinedError):
        _num(jinja2.StrictUndefined(name="H_mim_mm"))


def _script(tmp_path: Path, body: str) -> subprocess.CompletedProcess[str]:
    p = tmp_path / "myscript.py"
    p.write_text(body)
    return subprocess.run([sys.executable, str(p)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)


def test_unguarded_script_with_workers_fails_in_one_clear_line(tmp_path):
    res = _script(tmp_path, "from shearseg.experiment import Experiment\n"
                            "from shearseg.report import reproduce\n"
                            "print('module code runs')\n"
                            "reproduce(Experiment.default(), 'results/', workers=2)\n")
    assert res.returncode == 1
    assert res.stdout.count("module code runs") == 1  # no worker re-ran the script
    last = res.stderr.strip().splitlines()[-1]
    assert "myscript.py, line 4: reproduce(workers=2) starts worker processes" in last
    assert 'if __name__ == "__main__":' in last
    assert len(res.stderr.splitlines()) < 12 and "bootstrapping" not in res.stderr
    assert not (tmp_path / "results").exists()


def test_guarded_script_passes_the_check(tmp_path):
    res = _script(tmp_path, "from shearseg.report.run import check_main_guard\n"
                            "def main():\n"
                            "    check_main_guard(2)\n"
                            "if __name__ == '__main__':\n"
                            "    check_main_guard(2)\n"
                            "    main()\n"
                            "    print('ok')\n")
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr


def test_plots_leave_the_users_backend_alone(tmp_path):
    code = ("import matplotlib; matplotlib.use('svg')\n"
            "import sys, shearseg.plots as P, shearseg.report\n"
            "ax = P.plot_height_comparison([0, 1], [1, 2], [0, 1], [1.5, 2])\n"
            "P.save_figure(ax.figure, sys.argv[1])\n"
            "print(matplotlib.get_backend(), 'matplotlib.pyplot' in sys.modules)\n")
    res = subprocess.run([sys.executable, "-c", code, str(tmp_path / "f.png")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["svg", "False"]
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.slow
def test_cli_on_exported_real_data_shows_no_truth_columns(tmp_path):
    from shearseg.datasets import export_experiment

    export_experiment(tmp_path / "lab", small_default())
    exe = Path(sys.executable).with_name("shearseg")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "shearseg"]
    res = subprocess.run([*cmd, "reproduce", "--config", "lab/experiment.toml", "--out", "res",
                          "--no-progress", "--boot", "20"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=900)
    assert res.returncode == 0, res.stderr
    html = (tmp_path / "res" / "report.html").read_text()
    for column in ("ground-truth tracks", "prescribed", "best fit to the generated heights"):
        assert column not in html, column
    assert "<th>least squares</th>" in html
    summary = json.loads((tmp_path / "res" / "summary.json").read_text())
    assert summary["truth"] == {} and summary["checks"] == {}
    assert summary["calibration_lsq"]["success"] is True


def test_run_without_bootstrap_reports_without_errors(small_run, tmp_path):
    import shutil

    shutil.copytree(small_run.out_dir / "analysis", tmp_path / "analysis")  # reused
    res = reproduce(small_default(), tmp_path, n_boot=0, progress=False)
    assert res.complete and "H0_mm_err" not in res.summary["heights"]["features"]
    assert "H(0) = 41" in (tmp_path / "report.html").read_text()


def test_html_states_the_consistency_tests():
    prof = {"time_independence": {"consistent": False, "p_value": 4e-8, "dof": 40,
                                  "groups": ["[0, 5) s", "[5, 10) s"]},
            "size_independence": {"consistent": True, "p_value": 0.5, "dof": 0,
                                  "groups": ["S", "L"]}}
    html = render_html({"profile": prof}, dict.fromkeys(FIGURES))
    assert ("time intervals [0, 5) s, [5, 10) s NOT consistent with one profile (p = 4e-08)"
            in html)
    assert "sizes S, L could not be compared" in html


def test_fig2bcd_positions_show_the_three_states():
    """Fig. 2(b-d): small beads detected above the large ones first, below them at the end."""
    from shearseg.datasets import synthetic_frames
    from shearseg.report.positions import plot_position_panels, position_panels

    exp = small_default()
    panels = position_panels(exp, synthetic_frames(exp), None)
    assert [title[:3] for _, _, title in panels] == ["(b)", "(c)", "(d)"]
    y_mean = []
    for frame, feats, _ in panels:
        assert frame.ndim == 2 and set(feats["size"]) == {"S", "L"}
        y_mean.append(feats.groupby("size")["y_px"].mean())
    assert y_mean[0]["S"] < y_mean[0]["L"]  # initial: small above large (y grows downwards)
    assert y_mean[2]["S"] > y_mean[2]["L"]  # re-segregated: large above small
    axes = plot_position_panels(panels)
    assert len(axes) == 3 and axes[0].get_legend() is not None


def test_fig2bcd_positions_of_a_real_movie_are_its_own_detections(tmp_path):
    """For frames that are not synthetic, the panels are the analysis' own detections."""
    from shearseg.report.positions import position_panels

    exp = Experiment.default().replace(**{"files.frames": tmp_path})
    frames = [np.full((40, 60), 0.1 * k, dtype=np.float32) for k in range(5)]
    feats = pd.DataFrame({"frame": [0, 2, 2, 4], "x_px": [1.0, 2.0, 3.0, 4.0],
                          "y_px": [5.0, 6.0, 7.0, 8.0], "size": ["S", "S", "L", "L"]})
    feats.to_parquet(tmp_path / "f.parquet")
    panels = position_panels(exp, frames, tmp_path / "f.parquet")
    assert [len(p[1]) for p in panels] == [1, 2, 1]
    assert panels[1][2].startswith("frame 2 (t = ")
    np.testing.assert_array_equal(panels[2][0], frames[4])
