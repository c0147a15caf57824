"""The physical chain of the risk analysis: System hardware inputs (Young's modulus and
tether diameter into EA and the drag area), the traceable NRLMSIS table against the host
NRLMSIS path sample by sample, bit-identity across chunk sizes through the table, risk
files with ``tabulate = true``, reliability design over the tether diameter, and the
refusals."""


import jax
import numpy as np
import pytest

import tetherjax as tj
from tetherjax._cli.main import main
from tetherjax._physics.system import NOTE_HARDWARE
from tetherjax._risk.estimators import estimate
from tetherjax._risk.problem import make_problem
from tetherjax._risk.sampling import BLOCK, block_normals

E_NOTE = NOTE_HARDWARE["youngs_modulus"]
HARDWARE = {"tether_diameter": 1.2e-3, "body_area": 2.0,
            "drag_length": NOTE_HARDWARE["drag_length"]}
LEVELS = np.linspace(60.0, 260.0, 11)
ALTITUDE = 321.9e3  # the subsatellite near 220 km: P(unstable) between 0.1 and 0.9


@pytest.fixture(scope="module")
def exponential():
    return tj.ExponentialAtmosphere(rho0=2e-9 * 500 / 22.0, scale_height=1 / 2e-5, h0=115e3)


@pytest.fixture(scope="module")
def table():
    return tj.MSISAtmosphere(ap=15.0).tabulate(f107=LEVELS)


@pytest.mark.slow
def test_modulus_and_diameter_give_the_systems_ea_and_area(exponential):
    # E ±10 % with the diameter fixed is EA ±10 %: the same samples, the same verdicts.
    system = tj.System.note()
    key = jax.random.key(4)
    d_e = {"youngs_modulus": tj.Uniform(0.9 * E_NOTE, 1.1 * E_NOTE), "cd": tj.Uniform(2.0, 2.4)}
    d_ea = {"ea": tj.Uniform(0.9e4, 1.1e4), "cd": tj.Uniform(2.0, 2.4)}
    r_e = tj.risk(d_e, HARDWARE, system=system, atmosphere=exponential, samples=8192,
                  key=key, keep=8192)
    r_ea = tj.risk(d_ea, system=system, atmosphere=exponential, samples=8192, key=key,
                   keep=8192)
    assert 0.005 < r_e.probability < 0.5
    np.testing.assert_allclose(r_e.margin, r_ea.margin, rtol=1e-12)
    # Independent reference: System.note built per sample by its own constructor.
    problem = make_problem(d_e, HARDWARE, None, system, exponential)
    x = {k: np.asarray(v) for k, v in problem.inputs.transform(block_normals(key, 0, 2)).items()}
    for i in (0, 17, 4095):
        s = tj.System.note(youngs_modulus=float(x["youngs_modulus"][i]), cd=float(x["cd"][i]))
        p = tj.operating_point(s, exponential).params
        assert r_e.margin[i] == pytest.approx(float(tj.lambda_crit(p) / p.lam), rel=1e-12)
    # A diameter spread moves EA (∝ d²) and the drag area (body + d × drag length).
    d_d = {"tether_diameter": tj.Uniform(1.1e-3, 1.3e-3)}
    fixed = {"youngs_modulus": E_NOTE, "body_area": 2.0,
             "drag_length": NOTE_HARDWARE["drag_length"]}
    r_d = tj.risk(d_d, fixed, system=system, atmosphere=exponential, samples=4096, key=key,
                  keep=8)
    problem = make_problem(d_d, fixed, None, system, exponential)
    dd = np.asarray(problem.inputs.transform(block_normals(key, 0, 1))["tether_diameter"])
    for i in range(8):
        p = tj.operating_point(tj.System.note(tether_diameter=float(dd[i])), exponential).params
        assert r_d.margin[i] == pytest.approx(float(tj.lambda_crit(p) / p.lam), rel=1e-12)


@pytest.mark.slow
def test_tabulated_msis_agrees_with_host_msis_sample_by_sample(table):
    # The same 4096 samples (F10.7, C_D, E) through the jitted table chain and through
    # pymsis on the host (F10.7 = its 81-day mean, Ap 15, as the table's levels are).
    # Between its F10.7 levels the table is accurate to 2e-3 in ρ and λ (test_table.py):
    # the margins agree to that, and the verdicts wherever the margin is further from 1.
    system = tj.System.note(altitude=ALTITUDE)
    d = {"f107": tj.Uniform(70.0, 250.0), "cd": tj.Uniform(2.0, 2.4),
         "youngs_modulus": tj.Uniform(0.9 * E_NOTE, 1.1 * E_NOTE)}
    key = jax.random.key(12)
    n = BLOCK
    r = tj.risk(d, HARDWARE, system=system, atmosphere=table, samples=n, key=key, keep=n)
    problem = make_problem(d, HARDWARE, None, system, table)
    x = {k: np.asarray(v) for k, v in problem.inputs.transform(block_normals(key, 0, 3)).items()}
    host_system, _ = problem.physical_inputs(x)
    host_atm = tj.MSISAtmosphere(f107=x["f107"], f107a=x["f107"], ap=15.0)
    p = tj.operating_point(host_system, host_atm).params
    host_margin = np.asarray(tj.lambda_crit(p) / p.lam)
    assert np.all(np.isfinite(host_margin)) and np.all(np.isfinite(r.margin))
    gap = np.abs(np.log(r.margin) - np.log(host_margin))
    assert gap.max() < 3e-3, gap.max()
    clear = np.abs(np.log(host_margin)) > 3e-3
    np.testing.assert_array_equal((r.margin < 1)[clear], (host_margin < 1)[clear])
    host_p = float(np.mean(host_margin < 1))
    assert 0.1 < host_p < 0.9
    assert abs(r.probability - host_p) <= np.mean(~clear)
    assert r.no_steady_state == 0.0  # every sample has an operating point in the table


@pytest.mark.slow
def test_tabulated_chain_is_bit_identical_across_chunk_sizes(table):
    system = tj.System.note(altitude=ALTITUDE)
    d = {"f107": tj.TruncatedNormal(140.0, 40.0, 65.0, 250.0), "cd": tj.Uniform(2.0, 2.4)}
    problem = make_problem(d, {}, [[1.0, 0.4], [0.4, 1.0]], system, table)
    key = jax.random.key(21)
    n = 2 * BLOCK + 77
    ref = estimate(problem, key, np.zeros(2), n, chunk_size=BLOCK)
    out = estimate(problem, key, np.zeros(2), n, chunk_size=3 * BLOCK)
    for k in ref:
        assert np.array_equal(np.asarray(ref[k]), np.asarray(out[k])), k
    assert 0 < int(ref["count"]) < n


@pytest.mark.slow
def test_design_over_tether_diameter(exponential):
    # The smallest diameter whose 95 % upper bound of P(unstable) is at most 1e-3, with
    # E ±10 % and C_D 2.0-2.4: verified by plain runs just above and below it.
    system = tj.System.note()
    d = {"youngs_modulus": tj.Uniform(0.9 * E_NOTE, 1.1 * E_NOTE), "cd": tj.Uniform(2.0, 2.4)}
    key = jax.random.key(0)
    n = 2**15
    des = tj.risk_design(d, HARDWARE, name="tether_diameter", target=1e-3, lo=1e-3, hi=3e-3,
                         system=system, atmosphere=exponential, samples=n, key=key, rtol=1e-3)
    assert 1.2e-3 < des.value < 1.4e-3
    above = tj.risk(d, {**HARDWARE, "tether_diameter": des.value}, system=system,
                    atmosphere=exponential, samples=n, key=key, keep=0)
    below = tj.risk(d, {**HARDWARE, "tether_diameter": des.value * (1 - 2e-3)},
                    system=system, atmosphere=exponential, samples=n, key=key, keep=0)
    assert above.upper <= 1e-3 < below.upper


RISK_FILE = """
name = "tab"
samples = 4096
seed = 5
chunk_size = 4096
[system]
altitude = 321.9e3
[fixed]
tether_diameter = 1.2e-3
body_area = 2.0
drag_length = {drag_length!r}
[atmosphere]
model = "msis"
ap = 15.0
tabulate = true
f107_levels = {levels}
[inputs.f107]
distribution = "uniform"
low = 70.0
high = 250.0
[inputs.youngs_modulus]
distribution = "uniform"
low = {e_lo!r}
high = {e_hi!r}
"""


@pytest.mark.slow
def test_risk_file_with_tabulated_msis(tmp_path, capsys, table):
    f = tmp_path / "tab.toml"
    f.write_text(RISK_FILE.format(drag_length=NOTE_HARDWARE["drag_length"],
                                  levels=[float(v) for v in LEVELS],
                                  e_lo=0.9 * E_NOTE, e_hi=1.1 * E_NOTE))
    assert main(["risk", str(f), "-o", str(tmp_path)]) == 0
    import xarray as xr

    ds = xr.open_dataset(tmp_path / "tab.nc")
    r = tj.risk({"f107": tj.Uniform(70.0, 250.0),
                 "youngs_modulus": tj.Uniform(0.9 * E_NOTE, 1.1 * E_NOTE)}, HARDWARE,
                system=tj.System.note(altitude=321.9e3), atmosphere=table, samples=4096,
                key=jax.random.key(5), chunk_size=4096)
    assert ds.attrs["probability"] == r.probability
    assert 0.05 < r.probability < 0.95
    ds.close()
    assert "P(unstable) =" in capsys.readouterr().out


@pytest.mark.parametrize("dists, fixed, match", [
    ({"youngs_modulus": tj.Uniform(8e9, 9e9)}, {}, "youngs_modulus needs tether_diameter"),
    ({"tether_diameter": tj.Uniform(1e-3, 2e-3)}, {}, "give at least one pair"),
    ({"tether_diameter": tj.Uniform(1e-3, 2e-3)}, {"youngs_modulus": 8e9},
     "or a fixed area"),
    ({"drag_length": tj.Uniform(6e3, 7e3)}, {"tether_diameter": 1e-3},
     "drag_length needs body_area"),
    ({"youngs_modulus": tj.Uniform(8e9, 9e9)}, {"tether_diameter": 1e-3, "ea": 1e4,
                                                 "area": 10.0}, "give ea or youngs_modulus"),
])
def test_hardware_combinations_refused(exponential, dists, fixed, match):
    with pytest.raises(tj.RiskInputError, match=match):
        tj.risk(dists, fixed, system=tj.System.note(), atmosphere=exponential, samples=16)


def test_table_inputs_refused(table, exponential):
    system = tj.System.note(altitude=ALTITUDE)
    with pytest.raises(tj.RiskInputError, match=r"outside the table's F10.7 levels \[60, 260\]"):
        tj.risk({"f107": tj.Uniform(50.0, 200.0)}, system=system, atmosphere=table)
    with pytest.raises(tj.RiskInputError, match="±6 standard deviations"):
        tj.risk({"f107": tj.Normal(150.0, 30.0)}, system=system, atmosphere=table)
    with pytest.raises(tj.RiskInputError, match="fixed f107 = 300.0"):
        tj.risk({"cd": tj.Uniform(2.0, 2.4)}, {"f107": 300.0}, system=system, atmosphere=table)
    with pytest.raises(tj.RiskInputError, match="'ap' is not an input of an NRLMSIS table"):
        tj.risk({"ap": tj.Uniform(5.0, 50.0)}, system=system, atmosphere=table)
    one = tj.MSISAtmosphere(ap=15.0).tabulate()
    with pytest.raises(tj.RiskInputError, match="single F10.7 level"):
        tj.risk({"f107": tj.Uniform(70.0, 200.0)}, system=system, atmosphere=one)
    with pytest.raises(tj.RiskInputError, match="design input 'tether_diameter' must be"):
        tj.risk_design({"cd": tj.Uniform(2.0, 2.4)}, name="tether_diameter", target=1e-3,
                       lo=1e-3, hi=2e-3, system=tj.System.note(), atmosphere=exponential)


def test_shipped_risk_files_load():
    from pathlib import Path

    from tetherjax._risk.file import load_risk_file

    files = sorted((Path(__file__).parents[1] / "risks").glob("*.toml"))
    assert len(files) >= 6
    for f in files:
        spec = load_risk_file(f)
        make_problem(spec.distributions, spec.fixed, spec.correlation, spec.system,
                     spec.atmosphere)
    spec = load_risk_file(files[0].with_name("tether-220km.toml"))
    assert spec.interval == "clopper-pearson" and spec.atmosphere.traceable
    assert spec.design["name"] == "tether_diameter"
