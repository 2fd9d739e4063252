"""DEM input: exact volume split, the streamed dump reader and the coarse-grained fields."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from shearseg.dem import (
    DumpReport,
    binned_volume,
    cap_volume_below,
    coarse_grain,
    fit_dem_profile,
    iter_snapshots,
    length_to_mm,
    plot_field,
    profile_from_dem_table,
    slab_volumes,
)
from shearseg.errors import InputError

DATA = Path(__file__).parent / "data" / "dem"
TRIMMED = DATA / "shear_cell_trimmed.dump.gz"


# --- exact volume split -------------------------------------------------------------------
def test_cap_volume_exact_values():
    r = 1.7
    full = 4 / 3 * np.pi * r**3
    assert cap_volume_below(-10.0, 0.0, r) == 0.0
    assert cap_volume_below(10.0, 0.0, r) == full
    assert_allclose(cap_volume_below(0.0, 0.0, r), full / 2, rtol=1e-15)
    # a cap of height h = r/2: pi h^2 (3 r - h) / 3
    h = r / 2
    assert_allclose(cap_volume_below(-r + h, 0.0, r), np.pi * h**2 * (3 * r - h) / 3,
                    rtol=1e-14)
    # symmetry: the volume above e equals the volume below -e
    e = np.linspace(-r, r, 41)
    assert_allclose(full - cap_volume_below(e, 0.0, r), cap_volume_below(-e, 0.0, r),
                    rtol=1e-13, atol=1e-15 * full)


def test_slab_volume_against_quadrature():
    """Each piece equals the integral of the disc area pi (r^2 - (z - zc)^2) over the slab."""
    zc, r, dz = 0.37, 1.3, 0.45
    k, vol = slab_volumes([zc], [r], dz)
    for kk, v in zip(k[0], vol[0], strict=True):
        a, b = max(kk * dz, zc - r), min((kk + 1) * dz, zc + r)
        if b <= a:
            assert v == 0.0
            continue
        x, w = np.polynomial.legendre.leggauss(8)   # exact for the quadratic integrand
        zq = 0.5 * (a + b) + 0.5 * (b - a) * x
        ref = 0.5 * (b - a) * np.sum(w * np.pi * (r**2 - (zq - zc) ** 2))
        assert_allclose(v, ref, rtol=1e-13)


@given(st.integers(0, 10_000), st.floats(0.05, 5.0))
def test_binned_volume_conserved(seed, dz):
    """Solid volume is conserved by the split to round-off (1e-12 relative)."""
    rng = np.random.default_rng(seed)
    n = 300
    z = rng.uniform(-20.0, 60.0, n)
    r = rng.uniform(0.5, 3.5, n)
    k0, v = binned_volume(z, r, dz, origin=rng.uniform(-1, 1))
    exact = np.sum(4 / 3 * np.pi * r**3)
    assert abs(v.sum() - exact) / exact < 1e-12
    assert np.all(v >= 0)


def test_sphere_inside_one_bin_gives_it_all():
    k0, v = binned_volume([0.5], [0.2], dz=1.0)
    assert k0 == 0 and v.size == 1
    assert_allclose(v[0], 4 / 3 * np.pi * 0.2**3, rtol=1e-15)


def test_binned_volume_weights():
    k0, v = binned_volume([0.0, 0.0], [1.0, 1.0], 0.5, weights=[2.0, 0.0])
    assert_allclose(v.sum(), 2 * 4 / 3 * np.pi, rtol=1e-14)


def test_slab_volumes_rejects_bad_input():
    with pytest.raises(InputError, match="dz"):
        slab_volumes([0.0], [1.0], 0.0)
    with pytest.raises(InputError, match="positive radii"):
        slab_volumes([0.0], [-1.0], 1.0)


# --- synthetic dumps ----------------------------------------------------------------------
def _snapshot(step, atoms, columns, time=None, box=((0, 30), (0, 30), (-3, 50))):
    out = []
    if time is not None:
        out += ["ITEM: TIME", f"{time!r}"]
    out += ["ITEM: TIMESTEP", str(step), "ITEM: NUMBER OF ATOMS", str(len(atoms)),
            "ITEM: BOX BOUNDS pp ff ff"]
    out += [f"{lo} {hi}" for lo, hi in box]
    out.append("ITEM: ATOMS " + " ".join(columns))
    out += [" ".join(f"{a[c]:.10g}" for c in columns) for a in atoms]
    return "\n".join(out) + "\n"


def _atoms(rng, step):
    """A small bed in mm: bottom plate (type 3), top plate (type 4), small (1), large (2)."""
    atoms = []
    i = 1
    for x in range(5):
        for y in range(5):
            atoms.append({"id": i, "type": 3, "x": 3 + 6 * x, "y": 3 + 6 * y, "z": 0.0,
                          "vx": 10.0, "vy": 0.0, "vz": 0.0, "radius": 1.5})
            i += 1
    for j in range(40):
        small = j % 2 == 0
        atoms.append({"id": i, "type": 1 if small else 2, "x": rng.uniform(0, 30),
                      "y": rng.uniform(0, 30), "z": rng.uniform(4, 30),
                      "vx": rng.normal(5.0, 1.0), "vy": 0.0, "vz": 0.0,
                      "radius": 1.5 if small else 3.0})
        i += 1
    for x in range(5):
        atoms.append({"id": i, "type": 4, "x": 3 + 6 * x, "y": 15.0, "z": 36.0 + 0.01 * step,
                      "vx": 0.0, "vy": 0.0, "vz": 0.0, "radius": 1.5})
        i += 1
    return atoms


COLS = ["id", "type", "x", "y", "z", "vx", "vy", "vz", "radius"]
KW = {"small_types": [1], "large_types": [2], "bottom_types": [3], "top_types": [4],
      "length_unit": "mm", "bin_mm": 1.0, "timestep_s": 1e-3}


@pytest.fixture
def dump_file(tmp_path, rng):
    text = "".join(_snapshot(step, _atoms(rng, step), COLS, time=step * 1e-3)
                   for step in (0, 100, 200))
    path = tmp_path / "run.dump"
    path.write_text(text)
    return path


def test_reader_plain_gzip_and_column_order(tmp_path, dump_file):
    gz = tmp_path / "run.dump.gz"    # gzip recognised by content, whatever the name
    gz.write_bytes(gzip.compress(dump_file.read_bytes()))
    renamed = tmp_path / "plain_but_named.gz"
    renamed.write_bytes(dump_file.read_bytes())
    plain = list(iter_snapshots([dump_file]))
    assert [s.timestep for s in plain] == [0, 100, 200]
    assert [s.timestep for s in iter_snapshots([gz])] == [0, 100, 200]
    assert len(list(iter_snapshots([renamed]))) == 3
    assert plain[1].time == pytest.approx(0.1)
    # columns in another order give the same values
    rng = np.random.default_rng(5)
    atoms = _atoms(rng, 0)
    cols = ["radius", "vz", "z", "type", "vx", "x", "y", "id", "vy"]
    other = tmp_path / "other.dump"
    other.write_text(_snapshot(0, atoms, cols))
    snap = next(iter_snapshots([other]))
    assert_allclose(snap.column("z"), [a["z"] for a in atoms], rtol=1e-9)
    assert_allclose(snap.column("radius"), [a["radius"] for a in atoms])


def test_several_files_and_repeated_timesteps(tmp_path, dump_file):
    second = tmp_path / "second.dump"
    rng = np.random.default_rng(2)
    second.write_text(_snapshot(200, _atoms(rng, 200), COLS)
                      + _snapshot(300, _atoms(rng, 300), COLS))
    report = DumpReport()
    steps = [s.timestep for s in iter_snapshots([dump_file, second], report=report)]
    assert steps == [0, 100, 200, 300]
    assert report.snapshots == 4 and len(report.skipped) == 1
    assert "timestep 200" in report.skipped[0] and "second.dump" in report.skipped[0]


@pytest.mark.parametrize("cut", [0.3, 0.7, 0.97])
def test_truncated_last_snapshot_is_skipped_and_reported(tmp_path, dump_file, cut):
    text = dump_file.read_text()
    last = text.rindex("ITEM: TIMESTEP")
    cut_at = last + int(cut * (len(text) - last))
    bad = tmp_path / "cut.dump.gz"
    bad.write_bytes(gzip.compress(text[:cut_at].encode()))
    res = coarse_grain([bad], **KW)
    assert res.n_snapshots == 2
    assert len(res.skipped) == 1 and "cut.dump.gz" in res.skipped[0]
    assert "truncated" in res.skipped[0]


def test_gzip_stream_cut_short(tmp_path, dump_file):
    data = gzip.compress(dump_file.read_bytes())
    bad = tmp_path / "short.gz"
    bad.write_bytes(data[: int(len(data) * 0.8)])
    report = DumpReport()
    snaps = list(iter_snapshots([bad], report=report))
    assert len(snaps) < 3 and report.skipped


def test_missing_column_names_file_and_snapshot(tmp_path, rng):
    path = tmp_path / "novel.dump"
    cols = [c for c in COLS if c != "vx"]
    path.write_text(_snapshot(7, _atoms(rng, 0), cols))
    with pytest.raises(InputError, match=r"novel\.dump: snapshot at timestep 7.*'vx'"):
        coarse_grain([path], **KW)
    path.write_text(_snapshot(7, _atoms(rng, 0), [c for c in COLS if c != "radius"]))
    with pytest.raises(InputError, match=r"timestep 7.*radius"):
        coarse_grain([path], **KW)


def test_unknown_types(tmp_path, rng):
    atoms = _atoms(rng, 0)
    atoms[30]["type"] = 9
    path = tmp_path / "types.dump"
    path.write_text(_snapshot(0, atoms, COLS))
    with pytest.raises(InputError, match=r"types\.dump: snapshot at timestep 0.*\[9\]"):
        coarse_grain([path], **KW)
    res = coarse_grain([path], **KW, ignore_types=[9])
    assert res.dropped_atoms == 1


def test_malformed_lines(tmp_path, rng):
    good = _snapshot(0, _atoms(rng, 0), COLS)
    lines = good.splitlines()
    lines[12] = lines[12] + " 99"          # an atom line with one value too many
    path = tmp_path / "bad.dump"
    path.write_text("\n".join(lines) + "\n" + good.replace("TIMESTEP\n0", "TIMESTEP\n5"))
    with pytest.raises(InputError, match=r"bad\.dump: snapshot at timestep 0.*atom line 4"):
        list(iter_snapshots([path]))
    # fewer atom lines than announced, followed by another snapshot
    short = good.replace("NUMBER OF ATOMS\n70", "NUMBER OF ATOMS\n71")
    path.write_text(short + good.replace("TIMESTEP\n0", "TIMESTEP\n5"))
    with pytest.raises(InputError, match="only 70 atom lines"):
        list(iter_snapshots([path]))
    path.write_text("hello\n")
    with pytest.raises(InputError, match="expected 'ITEM"):
        list(iter_snapshots([path]))
    with pytest.raises(InputError, match="not found"):
        list(iter_snapshots([tmp_path / "nope.dump"]))


def test_bad_options(dump_file):
    with pytest.raises(InputError, match="vertical_axis"):
        coarse_grain([dump_file], **{**KW, "vertical_axis": "w"})
    with pytest.raises(InputError, match="length_unit"):
        coarse_grain([dump_file], **{**KW, "length_unit": "inch"})
    with pytest.raises(InputError, match="in both"):
        coarse_grain([dump_file], **{**KW, "large_types": [1, 2]})
    kw = {k: v for k, v in KW.items() if k != "timestep_s"}
    path = dump_file.with_name("notime.dump")
    path.write_text("".join(_snapshot(s, _atoms(np.random.default_rng(0), 0), COLS)
                            for s in (0, 1)))
    with pytest.raises(InputError, match="ITEM: TIME"):
        coarse_grain([path], **kw)


def test_coarse_grain_synthetic(dump_file):
    res = coarse_grain([dump_file], **KW)
    assert res.n_snapshots == 3
    assert res.volume_rel_error < 1e-12
    phi = res.phi
    assert list(phi.columns[:4]) == ["t_s", "z_mm", "phi", "nu"]
    # bin solid volumes add up to the bed's sphere volume at every time
    bed = 20 * 4 / 3 * np.pi * (1.5**3 + 3.0**3)
    assert_allclose(phi.groupby("t_s")["solid_mm3"].sum(), bed, rtol=1e-12)
    # nu * A * dz is the solid volume
    assert_allclose(phi["nu"] * res.area_mm2 * 1.0, phi["solid_mm3"], rtol=1e-12)
    # small fraction of the whole bed from the bins equals the volume fraction
    vs = (phi["phi"].fillna(0) * phi["solid_mm3"]).groupby(phi["t_s"]).sum()
    assert_allclose(vs / bed, 1.5**3 / (1.5**3 + 3.0**3), rtol=1e-12)
    # heights: lower face of the top plate above the top of the bottom plate
    assert_allclose(res.heights["H_mm"], [36.0 - 1.5 - 1.5 + 0.01 * s for s in (0, 100, 200)],
                    rtol=1e-12)
    assert_allclose(res.heights["t_s"], [0.0, 0.1, 0.2])
    prof = res.profile
    assert set(prof["size"]) == {"S", "L", "all"}
    counts = prof.groupby("size")["n"].sum()
    assert counts["all"] == 120 and counts["S"] == 60


def test_units_and_axes(tmp_path, rng):
    """The same run written in metres with z and y swapped gives the same fields."""
    atoms = _atoms(rng, 0)
    si = [{**a, "x": a["x"] / 1e3, "y": a["z"] / 1e3, "z": a["y"] / 1e3, "vx": a["vx"] / 1e3,
           "radius": a["radius"] / 1e3} for a in atoms]
    mm_path, si_path = tmp_path / "mm.dump", tmp_path / "si.dump"
    mm_path.write_text(_snapshot(0, atoms, COLS))
    si_path.write_text(_snapshot(0, si, COLS, box=((0, .03), (-.003, .05), (0, .03))))
    a = coarse_grain([mm_path], **KW)
    b = coarse_grain([si_path], **{**KW, "length_unit": "m", "vertical_axis": "y"})
    assert_allclose(a.phi["phi"].to_numpy(), b.phi["phi"].to_numpy(), rtol=1e-9,
                    equal_nan=True)
    assert_allclose(a.heights["H_mm"], b.heights["H_mm"], rtol=1e-9)
    assert length_to_mm("m") == 1000.0


def test_bed_surface_without_top_plate(dump_file):
    res = coarse_grain([dump_file], **{**KW, "top_types": [], "ignore_types": [4]})
    assert res.height_method == "bed surface"
    assert np.all((res.heights["H_mm"] > 20) & (res.heights["H_mm"] < 36))


def test_diameter_split(dump_file):
    by_type = coarse_grain([dump_file], **KW)
    kw = {k: v for k, v in KW.items() if k not in ("small_types", "large_types")}
    by_d = coarse_grain([dump_file], **kw, d_split_mm=4.5)
    assert_allclose(by_type.phi["phi"], by_d.phi["phi"], equal_nan=True)


# --- the committed LAMMPS run -------------------------------------------------------------
LAMMPS_KW = {"small_types": [1], "large_types": [2], "bottom_types": [3], "top_types": [4],
             "length_unit": "m", "timestep_s": 1.5e-5, "bin_mm": 1.5}


@pytest.fixture(scope="module")
def lammps_result():
    return coarse_grain([TRIMMED], **LAMMPS_KW, exclude_before_s=2.0)


def test_lammps_run_conserves_volume_and_segregates(lammps_result, tmp_path):
    res = lammps_result
    assert res.volume_rel_error < 1e-12
    assert res.n_small == 768 and res.n_large == 96
    phi = res.phi
    t0, t1 = phi["t_s"].min(), phi["t_s"].max()

    def small_centre(t):
        f = phi[(phi["t_s"] == t) & (phi["solid_mm3"] > 0)]
        w = f["phi"] * f["solid_mm3"]
        return float((f["z_mm"] * w).sum() / w.sum())

    # small spheres start on top and move down by more than a large diameter
    assert small_centre(t0) - small_centre(t1) > 6.0
    paths = res.save(tmp_path)
    assert set(pd.read_parquet(paths["phi"]).columns) >= {"t_s", "z_mm", "phi", "nu"}
    assert list(pd.read_csv(paths["heights"]).columns) == ["t_s", "H_mm"]
    assert json.loads(paths["summary"].read_text())["n_small"] == 768


def test_lammps_profile_decays_and_fits(lammps_result):
    prof = lammps_result.profile
    allp = prof[prof["size"] == "all"].dropna()
    H = float(lammps_result.heights["H_mm"].median())
    d_l = lammps_result.d_large_mm
    fit = fit_dem_profile(prof, z_bottom_mm=d_l, z_top_mm=H - d_l)
    assert fit.success
    assert 0 < fit.lam < 1 and fit.u0 > 0
    u = allp["u_mode_mm_s"].to_numpy()
    assert u[: 3].mean() > 3 * u[-3:].mean()


def test_plot_field(lammps_result):
    ax = plot_field(lammps_result.phi)
    assert ax.get_xlabel() == "t (s)"


def test_end_to_end_on_the_lammps_run(lammps_result):
    """dump -> phi, u(z) -> profile fit -> fit-phi: diffusion is needed to describe the run."""
    from shearseg.fields import fit_phi

    res = lammps_result
    zb = res.d_large_mm
    zt = float(res.heights["H_mm"].min()) - res.d_large_mm
    prof = fit_dem_profile(res.profile, z_bottom_mm=zb, z_top_mm=zt)
    kw = {"u0": prof.u0, "lam": prof.lam, "c": prof.c, "z_bottom_mm": zb, "z_top_mm": zt,
          "cells": 100}
    s_only = fit_phi(res.phi, **kw, fit="s")
    with_d = fit_phi(res.phi, **kw, fit="s,D")
    assert s_only.success and with_d.success
    assert with_d.D > 10 * with_d.D_err                 # diffusion clearly resolved
    assert with_d.l1_misfit < 0.8 * s_only.l1_misfit
    assert with_d.n_points == s_only.n_points > 1000
    # also over the second half of the record (the run is still mixing there: see the tutorial)
    assert with_d.l1_misfit_after(15.0) < 0.6 * s_only.l1_misfit_after(15.0)


SHALLOW = DATA / "shallow_cell_trimmed.dump.gz"


def _index_rms(late: np.ndarray, data_idx: np.ndarray, *model_idx: np.ndarray) -> list[float]:
    """rms of each model's segregation index against the field's over the ``late`` times."""
    return [float(np.sqrt(np.mean((m[late] - data_idx[late]) ** 2))) for m in model_idx]


def test_shallow_run_approaches_its_final_state_exponentially():
    """The shallow run mixes and stays mixed: its segregation index approaches the final value
    exponentially, and there the diffusive fit is far better than the D = 0 one (which must go
    on segregating)."""
    from shearseg.fields import fit_exponential_approach, fit_phi

    res = coarse_grain([SHALLOW], **{**LAMMPS_KW, "timestep_s": 3e-5}, exclude_before_s=2.0)
    assert res.n_small == 512 and res.n_large == 64 and res.volume_rel_error < 1e-12
    zb = res.d_large_mm
    zt = float(res.heights["H_mm"].min()) - res.d_large_mm
    prof = fit_dem_profile(res.profile, z_bottom_mm=zb, z_top_mm=zt)
    kw = {"u0": prof.u0, "lam": prof.lam, "c": prof.c, "z_bottom_mm": zb, "z_top_mm": zt,
          "cells": 100}
    s_only = fit_phi(res.phi, **kw, fit="s")
    with_d = fit_phi(res.phi, **kw, fit="s,D")
    data_idx, model_idx = s_only.segregation_index()
    approach = fit_exponential_approach(s_only.t_s, data_idx, t_min_s=0.0)
    assert approach.resolved
    assert 2.0 < approach.tau_s < 10.0 and abs(approach.S_inf) < 0.15    # mixed, not segregated
    assert with_d.D > 3 * with_d.D_err
    late = 20.0                                     # four time constants in
    assert with_d.l1_misfit_after(late) < 0.7 * s_only.l1_misfit_after(late)
    _, d_idx = with_d.segregation_index()
    rms = _index_rms(s_only.t_s >= late, data_idx, model_idx, d_idx)
    assert rms[1] < 0.5 * rms[0]


CHUTE = DATA / "chute_mixed_trimmed.dump.gz"
#: The chute's central region and start (scripts/lammps/README.md): above the static layer in
#: the base's pockets, below the free surface (H = 47 mm once the bed has dilated), from 2 s on.
CHUTE_ZB, CHUTE_ZT, CHUTE_T0 = 9.0, 44.0, 2.0


@pytest.fixture(scope="module")
def chute_fits():
    from shearseg.fields import fit_phi

    res = coarse_grain([CHUTE], small_types=[1], large_types=[2], bottom_types=[3],
                       length_unit="m", timestep_s=2.1e-5, bin_mm=1.5, exclude_before_s=5.0)
    prof = profile_from_dem_table(res.profile, z_bottom_mm=CHUTE_ZB, z_top_mm=CHUTE_ZT)
    kw = {"profile": prof, "z_bottom_mm": CHUTE_ZB, "z_top_mm": CHUTE_ZT, "cells": 100,
          "t_start_s": CHUTE_T0}
    return res, prof, fit_phi(res.phi, **kw, fit="s"), fit_phi(res.phi, **kw, fit="s,D")


def test_chute_run_segregates_and_approaches_it_exponentially(chute_fits):
    """The poured, mixed bed flowing down the incline segregates, small spheres down and large
    ones up, and its segregation index approaches a final, segregated value exponentially."""
    from shearseg.fields import fit_exponential_approach

    res, prof, s_only, _ = chute_fits
    assert res.volume_rel_error < 1e-12 and res.heights["H_mm"].iloc[-1] > 44.0
    # not the paper's profile: the shear rate is largest at the base and falls to the surface
    rate = prof.profile.shear_rate(np.array([0.05, 0.5, 0.95]))
    assert rate[0] > rate[1] > rate[2] > 0
    data_idx, _ = s_only.segregation_index()
    assert data_idx[0] < 0.1                                 # poured: mixed at the start
    approach = fit_exponential_approach(s_only.t_s, data_idx, t_min_s=CHUTE_T0)
    assert approach.resolved
    assert approach.S_inf > 0.4 and 0.5 < approach.tau_s < 10.0


def test_chute_diffusive_fit_clearly_better(chute_fits):
    """Where the field approaches segregation exponentially, the D = 0 model sharpens the
    interface to complete segregation and the diffusive model stops where the field does."""
    from shearseg.fields import fit_exponential_approach

    _, _, s_only, with_d = chute_fits
    assert s_only.success and with_d.success
    assert with_d.D > 5 * with_d.D_err
    assert with_d.l1_misfit < 0.8 * s_only.l1_misfit
    data_idx, pure_idx = s_only.segregation_index()
    tau = fit_exponential_approach(s_only.t_s, data_idx, t_min_s=CHUTE_T0).tau_s
    late = CHUTE_T0 + 3.0 * tau
    assert with_d.l1_misfit_after(late) < 0.75 * s_only.l1_misfit_after(late)
    _, d_idx = with_d.segregation_index()
    rms = _index_rms(s_only.t_s >= late, data_idx, pure_idx, d_idx)
    assert rms[1] < 0.5 * rms[0]
    assert pure_idx[-1] > data_idx[-1] + 0.15                # D = 0 over-segregates


@pytest.mark.slow
def test_end_to_end_script(tmp_path):
    import subprocess
    import sys

    script = Path(__file__).parents[1] / "scripts" / "lammps" / "end_to_end.py"
    out = subprocess.run([sys.executable, str(script), "--out", str(tmp_path)], check=True,
                         capture_output=True, text=True).stdout
    assert "misfit  --fit s:" in out
    summary = json.loads((tmp_path / "end_to_end.json").read_text())
    assert summary["fit_s_D"]["l1_misfit"] < summary["fit_s"]["l1_misfit"]
    assert summary["fit_s_D"]["l1_misfit_late"] < summary["fit_s"]["l1_misfit_late"]
    assert len(summary["index"]["data"]) == len(summary["index"]["t_s"])
    assert {"tau_s", "resolved"} <= set(summary["index_approach"])


def test_tracks_table_for_shearseg_profile(tmp_path):
    """The tracks table reads back through shearseg.profile with the same heights/velocities."""
    from shearseg.profile import velocity_samples

    path = tmp_path / "sub" / "tracks.parquet"
    res = coarse_grain([TRIMMED], **LAMMPS_KW, exclude_before_s=2.0, tracks_path=path)
    tracks = pd.read_parquet(path)
    assert tracks.attrs["shearseg"]["px_per_mm"] == 1.0
    assert len(tracks) == res.n_snapshots * (res.n_small + res.n_large)
    samples = velocity_samples(tracks)
    late = samples[samples["t_s"] >= 2.0]
    allp = res.profile[res.profile["size"] == "all"]
    mean_u = float((allp["u_mean_mm_s"] * allp["n"]).sum() / allp["n"].sum())
    assert_allclose(late["u_mm_s"].mean(), mean_u, rtol=1e-9)
    assert len(late) == allp["n"].sum()
    assert late["z_mm"].min() > -3.0 and late["z_mm"].max() < res.heights["H_mm"].max()
    with pytest.raises(InputError, match=r"\.parquet"):
        coarse_grain([TRIMMED], **LAMMPS_KW, tracks_path=tmp_path / "t.csv")


def test_command_line(tmp_path, capsys):
    from shearseg.cli import main

    out = tmp_path / "out"
    rc = main(["dem", str(TRIMMED), "--timestep", "1.5e-5", "--small-types", "1",
               "--large-types", "2", "--bottom-types", "3", "--top-types", "4", "--units", "m",
               "--bin-mm", "1.5", "--exclude-before", "2", "--out", str(out), "--json",
               "--plot", str(tmp_path / "phi.png"), "--no-progress"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["volume_rel_error"] < 1e-12
    assert summary["profile_fit"]["success"]
    for name in ("phi.parquet", "profile.csv", "heights.csv", "summary.json"):
        assert (out / name).is_file()
    # an unknown type: exit 2 and a one-line message naming the flag and the file
    rc = main(["dem", str(TRIMMED), "--timestep", "1.5e-5", "--small-types", "1",
               "--large-types", "2", "--bottom-types", "3", "--out", str(out)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "shear_cell_trimmed.dump.gz" in err and "--top-types" in err
    with pytest.raises(SystemExit) as exc:    # argparse: a type that is not an integer
        main(["dem", str(TRIMMED), "--small-types", "1,x", "--large-types", "2",
              "--out", str(out)])
    assert exc.value.code == 2
