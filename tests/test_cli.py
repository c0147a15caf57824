"""The command line: ``tetherjax paper`` and ``tetherjax point``."""

import json
import subprocess
import sys

import pytest

import tetherjax as tj
from tetherjax._cli.main import main


def test_paper_prints_comparison_and_writes_png(tmp_path, capsys):
    assert main(["paper", "-o", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "34 of 35 printed values reproduced" in out
    assert "T_s" in out and "427" in out
    assert "λ* = 2.199642e-05" in out
    png = tmp_path / "paper-fig2.png"
    assert png.stat().st_size > 20_000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_paper_json(tmp_path, capsys):
    assert main(["paper", "--json", "-o", str(tmp_path)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert len(data["rows"]) == 35
    assert abs(data["summary"]["lambda_crit"] - 2.199642e-05) < 1e-10


def test_point_text_and_json(capsys):
    assert main(["point", "--lam", "2e-5", "--ea-m", "20", "--rho-cds-m", "2e-9"]) == 0
    assert "STABLE" in capsys.readouterr().out
    assert main(["point", "--lam", "1.5e-4", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["stable"] is False and data["growth_rate"] > 0
    assert abs(data["growth_rate"] - 4.14949e-5) < 1e-9


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--ea-m", "-1"], "ea_m = -1.0"),
        (["--lam", "nan"], "lam = nan"),
        (["--rho-cds-m", "-2e-9"], "rho_cds_m"),
        (["--l0", "0"], "l0 = 0.0"),
        (["--ea-m", "0.2"], "gravity-gradient"),
    ],
)
def test_point_rejects_non_physical_input(args, fragment, capsys):
    assert main(["point", *args]) == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err


def test_console_script_exits_nonzero_without_traceback():
    result = subprocess.run(
        [sys.executable, "-m", "tetherjax", "point", "--ea-m", "-1"], capture_output=True, text=True
    )
    assert result.returncode == 2
    assert "ea_m = -1.0" in result.stderr and "Traceback" not in result.stderr
    bad_flag = subprocess.run(
        [sys.executable, "-m", "tetherjax", "point", "--ea-m", "abc"], capture_output=True, text=True
    )
    assert bad_flag.returncode == 2 and "Traceback" not in bad_flag.stderr


def test_point_reports_the_model_assumption(capsys):
    """Issue 11: a 6500-km tether is STABLE for the equations but outside the model."""
    assert main(["point", "--l0", "6.5e6", "--ea-m", "1e6"]) == 0
    out = capsys.readouterr().out
    assert "OUTSIDE THE MODEL" in out and "l_s/R = 0.985 > 0.05, VIOLATED" in out
    assert main(["point", "--json"]) == 0
    a = json.loads(capsys.readouterr().out)["assumptions"]
    assert a["hold"] and a["max_l_over_radius"] == 0.05 and 0.015 < a["l_over_radius"] < 0.016


def test_continue_follows_the_notes_branch_through_its_hopf_point(tmp_path, capsys):
    out = tmp_path / "results"
    argv = ["continue", "--model", "tetherjax.models:note", "--parameter", "lam", "--lo", "1e-6", "--hi", "1e-4",
            "-o", str(out), "--json"]  # fmt: skip
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    (hopf,) = summary["hopf_points"]
    assert hopf["value"] == pytest.approx(float(tj.lambda_crit(tj.Params.paper())), rel=1e-10)
    assert summary["stop"] == "left [lo, hi]" and summary["stability_changes"] == 1
    import xarray as xr

    with xr.open_dataset(out / "continue-note-lam.nc") as ds:
        assert ds.sizes["hopf"] == 1 and float(ds["lam"].max()) == pytest.approx(1e-4)
    assert (out / "continue-note-lam.png").stat().st_size > 10_000


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--parameter", "nope", "--lo", "1e-6", "--hi", "1e-4"], "--parameter 'nope' is not a parameter"),
        (["--parameter", "lam", "--lo", "1e-4", "--hi", "1e-6"], "need finite --lo < --hi"),
        (["--parameter", "lam", "--lo", "1e-6", "--hi", "1e-4", "--set", "ea_m=-1"], "ea_m = -1.0"),
        (["--parameter", "lam", "--lo", "1e-6", "--hi", "1e-4", "--state", "Q"], "--state 'Q' is not a state"),
        (["--parameter", "lam", "--lo", "1e-6", "--hi", "1e-4", "--max-step", "0"], "--max-step 0.0"),
    ],
)
def test_continue_refuses_bad_input_in_one_line(args, fragment, tmp_path, capsys):
    assert main(["continue", "--model", "tetherjax.models:note", *args, "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err
