"""fit-phi on a flow whose profile is not exponential: a measured, smoothed u(z).

A chute's Bagnold profile u ~ H^1.5 - (H - z)^1.5 has its largest shear rate at the base and
none at the free surface; the model field of a known s and D on it must be recovered.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_allclose

from shearseg.dem import profile_from_dem_table
from shearseg.errors import InputError
from shearseg.fields import field_grid, fit_phi, model_field
from shearseg.model import MeasuredProfile
from shearseg.profile import smooth_profile

ZB, ZT, NB = 6.0, 36.0, 20
CELLS = 100
H_FREE = 40.0  # free surface, mm


def _bagnold_mm_s(z_mm: np.ndarray) -> np.ndarray:
    return 700.0 * (1.0 - ((H_FREE - z_mm) / H_FREE) ** 1.5)


def _profile_table(noise_mm_s: float = 0.0, seed: int = 0) -> pd.DataFrame:
    """A `shearseg dem`-style profile.csv: bins of 1.5 mm, the rows of 'all' and 'S'."""
    rng = np.random.default_rng(seed)
    z = np.arange(0.75, 39.0, 1.5)
    u = _bagnold_mm_s(z) + rng.normal(0.0, noise_mm_s, z.size)
    err = np.full(z.size, max(noise_mm_s, 1.0))
    rows = [pd.DataFrame({"z_mm": z, "size": s, "u_mean_mm_s": u + (5.0 if s == "S" else 0.0),
                          "u_mean_err_mm_s": err, "u_mode_mm_s": u, "u_mode_err_mm_s": err})
            for s in ("all", "S")]
    return pd.concat(rows, ignore_index=True)


def _table(phi: np.ndarray, t: np.ndarray, z: np.ndarray) -> pd.DataFrame:
    return pd.DataFrame({"t_s": np.repeat(t, z.size), "z_mm": np.tile(z, t.size),
                         "phi": phi.ravel()})


def test_smooth_profile_scales_and_keeps_the_shape():
    z = np.linspace(ZB, ZT, 21)
    p = smooth_profile(z, _bagnold_mm_s(z), z_bottom_mm=ZB, z_top_mm=ZT)
    scale = _bagnold_mm_s(np.array([ZT]))[0]
    assert p.u_scale_mm_s == pytest.approx(scale)
    zz = np.linspace(0.0, 1.0, 11)
    exact = _bagnold_mm_s(ZB + zz * (ZT - ZB)) / scale
    assert_allclose(p.profile.u(zz), exact, atol=2e-3)
    # the shear rate, in model units, of the exact profile: d(u/U)/dz * (ZT - ZB)
    zm = ZB + zz * (ZT - ZB)
    exact_rate = 700.0 * 1.5 * np.sqrt((H_FREE - zm) / H_FREE) / H_FREE * (ZT - ZB) / scale
    assert_allclose(p.profile.shear_rate(zz[1:-1]), exact_rate[1:-1], rtol=0.02)
    assert p.smoothed and p.n_bins == 21
    d = p.to_dict()
    assert d["profile"] == "measured" and d["u_scale_mm_s"] == pytest.approx(scale)
    assert "measured profile: 21 bins" in p.report()


def test_smoothing_removes_wiggles_that_stop_segregation():
    z = np.linspace(ZB, ZT, 21)
    u = _bagnold_mm_s(z) + np.where(np.arange(21) % 2, 10.0, -10.0)  # turns near the top
    with pytest.raises(InputError, match="not monotone"):
        smooth_profile(z, u, z_bottom_mm=ZB, z_top_mm=ZT, smooth=False)
    p = smooth_profile(z, u, np.full(21, 10.0), z_bottom_mm=ZB, z_top_mm=ZT)
    assert np.all(p.profile.shear_rate(np.linspace(0.0, 0.99, 50)) > 0)


def test_profile_from_dem_table_picks_species_and_velocity(tmp_path):
    tab = _profile_table()
    a = profile_from_dem_table(tab, z_bottom_mm=ZB, z_top_mm=ZT)
    s = profile_from_dem_table(tab, z_bottom_mm=ZB, z_top_mm=ZT, size="S")
    assert s.u_scale_mm_s == pytest.approx(a.u_scale_mm_s + 5.0)
    path = tmp_path / "profile.csv"
    tab.to_csv(path, index=False)
    m = profile_from_dem_table(path, z_bottom_mm=ZB, z_top_mm=ZT, velocity="mode")
    assert m.u_scale_mm_s == pytest.approx(a.u_scale_mm_s)
    # a plain z_mm, u_mm_s table works as well
    plain = pd.DataFrame({"z_mm": tab["z_mm"][:26], "u_mm_s": tab["u_mode_mm_s"][:26]})
    assert profile_from_dem_table(plain, z_bottom_mm=ZB, z_top_mm=ZT).n_bins == a.n_bins
    with pytest.raises(InputError, match="no velocity column"):
        profile_from_dem_table(tab[["z_mm", "size"]], z_bottom_mm=ZB, z_top_mm=ZT)
    with pytest.raises(InputError, match="usable bin"):
        profile_from_dem_table(tab, z_bottom_mm=38.0, z_top_mm=39.0)
    with pytest.raises(InputError, match="size"):
        profile_from_dem_table(tab, z_bottom_mm=ZB, z_top_mm=ZT, size="big")


@pytest.fixture(scope="module")
def chute_truth():
    """The model field for s = 0.05 1/s, D = 0.002 height^2/s on the measured Bagnold profile."""
    prof = profile_from_dem_table(_profile_table(), z_bottom_mm=ZB, z_top_mm=ZT)
    z = ZB + (np.arange(NB) + 0.5) * (ZT - ZB) / NB
    t = np.linspace(0.0, 30.0, 13)
    rng = np.random.default_rng(3)
    start = np.clip(0.5 + rng.normal(0.0, 0.05, z.size), 0.0, 1.0)   # a mixed bed
    grid = field_grid(_table(np.tile(start, (t.size, 1)), t, z), ZB, ZT)
    phi = model_field(grid, prof.profile, 0.05, 0.002, 0.0, CELLS)
    return prof, t, z, phi


def test_recovers_s_and_D_on_a_measured_profile(chute_truth):
    prof, t, z, phi = chute_truth
    # the field segregates: small (phi = 1) to the bottom, where the shear is largest
    assert phi[-1, :3].mean() > 0.8 > 0.2 > phi[-1, -3:].mean()
    rng = np.random.default_rng(11)
    noisy = np.clip(phi + rng.normal(0.0, 0.02, phi.shape), 0.0, 1.0)
    noisy[0] = phi[0]
    res = fit_phi(_table(noisy, t, z), profile=prof, z_bottom_mm=ZB, z_top_mm=ZT,
                  fit="s,D", cells=CELLS)
    assert res.success
    assert abs(res.s_per_s - 0.05) < 3 * res.s_per_s_err
    assert abs(res.D - 0.002) < 3 * res.D_err
    assert res.profile["profile"] == "measured"
    assert res.profile["u_scale_mm_s"] == pytest.approx(prof.u_scale_mm_s)
    # the pure-segregation fit cannot give the diffuse steady interface
    pure = fit_phi(_table(noisy, t, z), profile=prof, z_bottom_mm=ZB, z_top_mm=ZT, fit="s",
                   cells=CELLS)
    assert pure.l1_misfit > 1.3 * res.l1_misfit


def test_a_plain_model_profile_is_accepted(chute_truth):
    prof, t, z, phi = chute_truth
    raw = MeasuredProfile(prof.profile.z_samples, prof.profile.u_samples)
    res = fit_phi(_table(phi, t, z), profile=raw, z_bottom_mm=ZB, z_top_mm=ZT, fit="s",
                  D=0.002, cells=CELLS)
    assert res.s_per_s == pytest.approx(0.05, rel=1e-3)
    assert res.profile["profile"] == "measured"


def test_profile_given_twice_or_for_another_region(chute_truth):
    prof, t, z, phi = chute_truth
    table = _table(phi, t, z)
    with pytest.raises(InputError, match="one way only"):
        fit_phi(table, profile=prof, u0=1.0, z_bottom_mm=ZB, z_top_mm=ZT)
    with pytest.raises(InputError, match="central region"):
        fit_phi(table, profile=prof, z_bottom_mm=ZB + 1.0, z_top_mm=ZT)
    with pytest.raises(InputError, match="needs u0, lam and c"):
        fit_phi(table, u0=0.9, z_bottom_mm=ZB, z_top_mm=ZT)
    with pytest.raises(InputError, match="ShearProfile"):
        fit_phi(table, profile="bagnold", z_bottom_mm=ZB, z_top_mm=ZT)


def test_command_line_profile_table(chute_truth, tmp_path, capsys):
    from shearseg.cli import main

    prof, t, z, phi = chute_truth
    field = tmp_path / "phi.csv"
    _table(phi, t, z).to_csv(field, index=False)
    table = tmp_path / "profile.csv"
    _profile_table().to_csv(table, index=False)
    code = main(["fit-phi", str(field), "--profile-table", str(table), "--z-bottom-mm",
                 str(ZB), "--z-top-mm", str(ZT), "--fit", "s", "--D", "0.002", "--cells",
                 str(CELLS), "--json"])
    out, err = capsys.readouterr()
    assert code == 0
    res = json.loads(out)
    assert res["s_per_s"] == pytest.approx(0.05, rel=1e-3)
    assert res["profile"]["profile"] == "measured"
    assert "measured profile" in err
    code = main(["fit-phi", str(field), "--z-bottom-mm", str(ZB), "--z-top-mm", str(ZT)])
    _, err = capsys.readouterr()
    assert code == 2 and "needs u0, lam and c" in err
    code = main(["fit-phi", str(field), "--profile-table", str(table), "--u0", "0.9",
                 "--z-bottom-mm", str(ZB), "--z-top-mm", str(ZT)])
    _, err = capsys.readouterr()
    assert code == 2 and "--profile-table and --u0: give the velocity profile one way" in err


def test_t_start_drops_the_transient(chute_truth):
    prof, t, z, phi = chute_truth
    table = _table(phi, t, z)
    late = fit_phi(table, profile=prof, z_bottom_mm=ZB, z_top_mm=ZT, fit="s", D=0.002,
                   cells=CELLS, t_start_s=10.0)
    assert late.t_s[0] == pytest.approx(10.0)
    assert late.n_points == (t > 10.0).sum() * z.size
    # the field at 10 s is the model's own state: the same s is found from there
    assert late.s_per_s == pytest.approx(0.05, rel=1e-2)
    with pytest.raises(InputError, match="t_start_s = 99: no row"):
        fit_phi(table, profile=prof, z_bottom_mm=ZB, z_top_mm=ZT, t_start_s=99.0)
