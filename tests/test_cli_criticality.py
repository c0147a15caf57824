"""``tetherjax criticality`` and the criticality fields of ``tetherjax boundary --json``
(issue 13), and the criticality map kernel behind them."""

import json

import numpy as np
import pytest

import tetherjax as tj
from tetherjax._cli.main import main
from tetherjax._criticality.map import criticality_map, on_lambda_boundary


@pytest.mark.slow
def test_boundary_json_reports_l1(capsys):
    """Any field, like find_boundary: the EA/m boundary of the Note's 115 km case."""
    assert main(["boundary", "--solve-for", "ea_m", "--lo", "1", "--hi", "1e4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    p = tj.Params.paper()
    c = tj.criticality(p, "ea_m", 1.0, 1e4)
    np.testing.assert_allclose(out["value"], float(c.value), rtol=1e-12)
    np.testing.assert_allclose(out["l1"], float(c.l1), rtol=1e-12)
    assert out["supercritical"] is bool(c.supercritical)
    assert len(out["criticality"]["amplitude_coefficient"]) == 4
    # Stable above EA/m*: the critical mode's real part falls with EA/m.
    assert out["stable_side"] == "above" and out["criticality"]["transversality"] < 0
    # The cycle lies on the stable side exactly when the onset is subcritical.
    assert (out["criticality"]["cycle_side"] == "above") == (not out["supercritical"])


@pytest.mark.slow
def test_point_text_and_json(capsys):
    assert main(["criticality", "--point", "--ea-m", "2", "--rho-cds-m", "4e-9", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    c = on_lambda_boundary(tj.Params.paper(ea_m=2.0, rho_cds_m=4e-9))
    assert out["supercritical"] is True and out["cycle_side"] == "above lambda*"
    np.testing.assert_allclose(out["l1"], float(c.l1), rtol=1e-12)
    np.testing.assert_allclose(out["x_amplitude_per_sqrt_delta_m"],
                               float(c.amplitude_coefficient[0]) * np.sqrt(float(c.value)), rtol=1e-12)
    assert main(["criticality", "--point"]) == 0
    assert "subcritical" in capsys.readouterr().out


@pytest.mark.parametrize("args, fragment", [
    (["--point", "--ea-m", "0.3"], "ea_m = 0.3"),
    (["--ea-range", "0:1:3"], "LO:HI:N"),
])
def test_refuses_bad_input(args, fragment, capsys):
    with pytest.raises(SystemExit) if "--ea-range" in args else _nothing():
        code = main(["criticality", *args])
        assert code == 2
    assert fragment in capsys.readouterr().err


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


@pytest.mark.slow
def test_map_files_and_bautin_points(tmp_path, capsys):
    assert main(["criticality", "--rho-range", "1e-10:1e-8:5", "--ea-range", "2:50:6", "-o", str(tmp_path)]) == 0
    import xarray as xr

    ds = xr.open_dataset(tmp_path / "criticality.nc")
    assert ds["l1"].shape == (6, 5) and (tmp_path / "criticality.png").stat().st_size > 1000
    bx, by = ds["bautin_rho_cds_m"].values, ds["bautin_ea_m"].values
    assert bx.size >= 5  # the sign change near EA/m ≈ 9 N/kg crosses every column
    # At each Bautin point l1 vanishes (far below the grid's |l1|), and each lies in a
    # grid cell whose two corners have l1 of opposite signs.
    scale = np.nanmax(np.abs(ds["l1"].values))
    assert np.all(np.abs(ds["bautin_l1"].values) < 1e-6 * scale)
    l1 = ds["l1"].values
    ea, rho = ds["ea_m"].values, ds["rho_cds_m"].values
    for x, y in zip(bx, by):
        j = np.argmin(np.abs(rho - x))
        if np.isclose(rho[j], x, rtol=1e-12, atol=0.0):  # solved in EA/m along column j
            i = np.searchsorted(ea, y) - 1
            assert l1[i, j] * l1[i + 1, j] < 0
    # The dataset is the map kernel's.
    m = criticality_map(tj.Params.paper(), "rho_cds_m", ds["rho_cds_m"].values, "ea_m", ds["ea_m"].values)
    np.testing.assert_allclose(ds["l1"].values, np.asarray(m.criticality.l1), rtol=1e-12)
