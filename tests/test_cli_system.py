"""``tetherjax system``: the operating point and its report against the library."""

import json

import numpy as np

import tetherjax as tj
from tetherjax._cli.main import main


def test_system_json_matches_the_library(capsys):
    assert main(["system", "--altitude", "250e3", "--mass", "400", "--preset", "solar-min",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    atm = tj.MSISAtmosphere.from_preset("solar-min")
    system = tj.System.note(altitude=250e3, mass=400.0)
    p = tj.params_from_system(system, atm)
    assert np.isclose(out["operating_point"]["lam"], p.lam, rtol=1e-12)
    assert np.isclose(out["groups"]["rho_cds_m"], p.rho_cds_m, rtol=1e-12)
    assert out["stable"] == bool(tj.is_stable(p))
    assert np.isclose(out["margin"], float(tj.lambda_crit(p)) / p.lam, rtol=1e-12)
    ea = out["critical_ea"]["value"]
    for factor, stable in ((1.001, True), (0.999, False)):
        q = tj.params_from_system(tj.System.note(altitude=250e3, mass=400.0, ea=ea * factor), atm)
        assert bool(tj.is_stable(q)) == stable
    assert np.isclose(out["critical_ea"]["ea_m"], ea / 400.0)
    d = out["critical_tether_diameter"]["value"]
    assert 1e-4 < d < 1e-2


def test_system_refuses_non_physical_input(capsys):
    assert main(["system", "--tether-diameter", "-1e-3"]) == 2
    err = capsys.readouterr().err
    line = err.strip().splitlines()[-1]
    assert line.startswith("tetherjax system: error: tether_diameter = -0.001 m")
    assert "Traceback" not in err
    assert main(["system", "--altitude", "250e3", "--min-altitude", "200e3"]) == 2
    assert "below min_altitude = 200 km" in capsys.readouterr().err
