"""The shared core: validation messages, atomic writes, tables by extension, unit scales, CLI."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from shearseg import InputError, Scales
from shearseg._io import atomic_path, read_table, write_table
from shearseg.cli import main
from shearseg.errors import check_in_open_interval, check_positive


def test_check_positive_names_parameter():
    with pytest.raises(InputError, match="lam = -1.*positive"):
        check_positive("lam", -1)
    with pytest.raises(InputError, match="s = nan.*finite"):
        check_positive("s", float("nan"))


def test_check_interval():
    assert check_in_open_interval("z0", 0.5, 0, 1) == 0.5
    with pytest.raises(InputError, match="z0 = 1.5"):
        check_in_open_interval("z0", 1.5, 0, 1)


def test_atomic_path_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.txt"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("partial")
        raise RuntimeError("interrupted")
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_table_round_trip(tmp_path, suffix):
    df = pd.DataFrame({"t_s": [0.0, 1.0], "H_mm": [41.2, 41.0]})
    path = write_table(df, tmp_path / f"h{suffix}")
    back = read_table(path, required=["t_s", "H_mm"])
    pd.testing.assert_frame_equal(back, df)


def test_read_table_errors_name_file(tmp_path):
    with pytest.raises(InputError, match="missing.csv: table not found"):
        read_table(tmp_path / "missing.csv")
    p = tmp_path / "h.csv"
    p.write_text("t_s\n0\n")
    with pytest.raises(InputError, match=r"h.csv: missing column\(s\) H_mm"):
        read_table(p, required=["t_s", "H_mm"])
    with pytest.raises(InputError, match="must end in .parquet or .csv"):
        write_table(pd.DataFrame(), tmp_path / "x.xlsx")


def test_scales_round_trip():
    sc = Scales(z_bottom_mm=6.0, height_mm=29.2, u_scale_mm_s=5.5)
    z = np.linspace(0, 1, 7)
    np.testing.assert_allclose(sc.z_to_model(sc.z_to_mm(z)), z, rtol=1e-14)
    np.testing.assert_allclose(sc.u_to_model(sc.u_to_mm_s(z)), z, rtol=1e-14)
    assert sc.shear_rate_to_per_s(1.0) == pytest.approx(5.5 / 29.2)
    np.testing.assert_allclose(sc.shear_rate_to_model(sc.shear_rate_to_per_s(z)), z, rtol=1e-14)
    with pytest.raises(InputError, match="height_mm"):
        Scales(0.0, 0.0, 1.0)


def test_cli_version_and_help(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert "shearseg" in capsys.readouterr().out
    assert main([]) == 2


def test_check_finite_array_message_is_short():
    from shearseg.errors import check_finite

    values = np.arange(10_000, dtype=float)
    values[[7, 42]] = np.nan
    pattern = r"u: 2 of 10000 values are not finite \(first at index 7"
    with pytest.raises(InputError, match=pattern) as exc:
        check_finite("u", values)
    assert len(str(exc.value)) < 200


def test_top_level_exports_resolve():
    import shearseg

    for name in shearseg.__all__:
        assert getattr(shearseg, name) is not None, name
    with pytest.raises(AttributeError, match="no_such_name"):
        shearseg.no_such_name  # noqa: B018


def test_atomic_output_has_ordinary_permissions(tmp_path):
    import os
    import stat

    mask = os.umask(0o022)
    try:
        with atomic_path(tmp_path / "f.txt") as tmp:
            tmp.write_text("x")
    finally:
        os.umask(mask)
    assert stat.S_IMODE((tmp_path / "f.txt").stat().st_mode) == 0o644
