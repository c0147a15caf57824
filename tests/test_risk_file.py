"""Risk files and `tetherjax risk`: outputs, the printed answer, bad files refused in
one line (exit 2); the physical path (System + atmosphere) against the front end."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import xarray as xr

import tetherjax as tj
from tetherjax._cli.main import main
from tetherjax._risk.problem import make_problem
from tetherjax._risk.sampling import block_normals

GOOD = """
name = "t-risk"
samples = 8192
seed = 3
[fixed]
rho_cds_m = 2e-9
[inputs.lam]
distribution = "lognormal"
median = 1.5e-5
gsd = 1.2
[inputs.ea_m]
distribution = "uniform"
low = 18.0
high = 22.0
[design]
name = "rho_cds_m"
target = 0.5
lo = 1e-10
hi = 1.5e-8
"""


@pytest.mark.slow
def test_risk_file_writes_outputs_and_prints(tmp_path, capsys):
    f = tmp_path / "t.toml"
    f.write_text(GOOD.replace('name = "rho_cds_m"', 'name = "l0"').replace(
        "lo = 1e-10\nhi = 1.5e-8", "lo = 2e4\nhi = 1e5").replace("target = 0.5", "target = 0.2"))
    assert main(["risk", str(f), "-o", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "P(unstable) =" in out and "Wilson interval" in out
    ds = xr.open_dataset(tmp_path / "t-risk.nc")
    r = tj.risk({"lam": tj.LogNormal.from_median(1.5e-5, 1.2), "ea_m": tj.Uniform(18.0, 22.0)},
                {"rho_cds_m": 2e-9}, samples=8192, key=jax.random.key(3))
    assert ds.attrs["probability"] == r.probability
    np.testing.assert_array_equal(ds["margin"].values, r.margin)
    assert ds["histogram"].sum() + ds.attrs["histogram_underflow"] + \
        ds.attrs["histogram_overflow"] == pytest.approx(1.0)
    assert ds["curve_probability"].size == 11
    assert (tmp_path / "t-risk-margin.png").stat().st_size > 10_000
    assert (tmp_path / "t-risk-design.png").stat().st_size > 10_000
    assert f"l0 = {ds.attrs['design_value']:.6g}" in out
    ds.close()


@pytest.mark.parametrize("change, fragment", [
    (('distribution = "uniform"', 'distribution = "uniformm"'), "inputs.ea_m.distribution"),
    (("low = 18.0", "low = 23.0"), "positive width"),
    (("gsd = 1.2", "gsd = 0.8"), "gsd"),
    (("[inputs.lam]", "[inputs.lamda]"), "unknown uncertain input 'lamda'"),
    (("samples = 8192", "samples = -5"), "samples"),
    (("seed = 3", "seeds = 3"), "unknown key"),
    (("rho_cds_m = 2e-9", "rho_cds_m = -2e-9"), "rho_cds_m = -2e-09"),
    (("median = 1.5e-5", "median = 1.5e-5\nmu = 1.0"), "give mu and sigma, or median and gsd"),
    (("seed = 3", 'seed = 3\ninterval = "exact"'), "interval: must be one of 'wilson', 'clopper-pearson', got 'exact'"),
    (("seed = 3", 'seed = 3\nmethod = "importance"\ninterval = "clopper-pearson"'),
     "is for method = 'mc'"),
])
def test_bad_risk_file_one_line_exit_2(tmp_path, capsys, change, fragment):
    f = tmp_path / "bad.toml"
    f.write_text(GOOD.replace(*change))
    assert main(["risk", str(f), "-o", str(tmp_path), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("tetherjax risk: error:")
    assert fragment in err


def test_clopper_pearson_risk_file(tmp_path, capsys):
    f = tmp_path / "cp.toml"
    text = GOOD.split("[design]")[0].replace("seed = 3", 'seed = 3\ninterval = "clopper-pearson"')
    f.write_text(text)
    assert main(["risk", str(f), "-o", str(tmp_path), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert "95% Clopper–Pearson interval" in out
    ds = xr.open_dataset(tmp_path / "t-risk.nc")
    assert ds.attrs["interval_method"] == "clopper-pearson"
    r = tj.risk({"lam": tj.LogNormal.from_median(1.5e-5, 1.2), "ea_m": tj.Uniform(18.0, 22.0)},
                {"rho_cds_m": 2e-9}, samples=8192, key=jax.random.key(3), keep=0)
    from tetherjax._risk.intervals import clopper_pearson_interval

    assert (ds.attrs["interval_low"], ds.attrs["interval_high"]) == \
        clopper_pearson_interval(r.unstable_samples, 8192, 0.95)
    ds.close()


def test_missing_and_empty_files(tmp_path, capsys):
    assert main(["risk", str(tmp_path / "none.toml")]) == 2
    assert "no such file" in capsys.readouterr().err
    f = tmp_path / "e.toml"
    f.write_text('name = "e"\n[inputs.lam]\ndistribution = "samples"\nvalues = []\n')
    assert main(["risk", str(f)]) == 2
    assert "at least one sample" in capsys.readouterr().err


@pytest.mark.slow
def test_physical_path_matches_front_end():
    # Uncertain C_D and EA on the Note's hardware in its exponential atmosphere: the
    # risk path gives exactly the front end's classification of the same samples.
    system, atm = tj.System.note(), tj.ExponentialAtmosphere(
        rho0=2e-9 * 500 / 22.0, scale_height=1 / 2e-5, h0=115e3)
    d = {"cd": tj.Uniform(2.0, 2.4), "ea": tj.Normal(1e4, 1.5e3)}
    key = jax.random.key(9)
    n = 4096
    r = tj.risk(d, system=system, atmosphere=atm, samples=n, key=key, keep=n)
    problem = make_problem(d, None, None, system, atm)
    x = problem.inputs.transform(block_normals(key, 0, 2))
    p = tj.params_from_system(system.replace(cd=x["cd"], ea=x["ea"]), atm)
    unstable = ~np.asarray(tj.is_stable(p))
    assert 0.05 < unstable.mean() < 0.95
    assert r.probability == unstable.mean()
    np.testing.assert_allclose(r.margin, np.asarray(tj.lambda_crit(p) / p.lam), rtol=1e-12)
    with pytest.raises(tj.RiskInputError, match="unknown uncertain input 'f107'"):
        tj.risk({"f107": tj.Uniform(70.0, 200.0)}, system=system, atmosphere=atm)
