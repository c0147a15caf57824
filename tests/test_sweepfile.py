"""Sweep files: the schema, every malformed case, the CLI, the NetCDF round trip and
physical files sharing the schema and its one error."""

import textwrap
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import tetherjax as tj
from tetherjax._cli.main import main
from tetherjax._sweep.file import (
    SweepFileError,
    is_system_sweep,
    load_sweep_file,
    parse_sweep,
    read_sweep_toml,
    run_sweep_file,
)

SWEEPS = Path(__file__).resolve().parents[1] / "sweeps"


@pytest.fixture(autouse=True)
def no_compilation_cache(monkeypatch):
    """The CLI keeps compiled kernels in ~/.cache unless told otherwise; not here."""
    monkeypatch.setenv("TETHERJAX_CACHE_DIR", "off")

GOOD = """
name = "tiny"
description = "a test"
[fixed]
rho_cds_m = 4e-9
[axes.lam]
start = 1e-6
stop = 1e-3
num = 7
spacing = "log"
[axes.ea_m]
values = [5.0, 10.0, 20.0, 50.0]
[plot]
x = "ea_m"
y = "lam"
quantity = "growth_rate"
"""


def write(tmp_path, text, name="s.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_good_file_is_read(tmp_path):
    spec = load_sweep_file(write(tmp_path, GOOD))
    assert spec.name == "tiny" and spec.description == "a test"
    assert list(spec.axes) == ["lam", "ea_m"]  # dimension order = file order
    np.testing.assert_allclose(spec.axes["lam"], np.geomspace(1e-6, 1e-3, 7))
    np.testing.assert_array_equal(spec.axes["ea_m"], [5.0, 10.0, 20.0, 50.0])
    assert spec.fixed == {"rho_cds_m": 4e-9}
    assert spec.spacing == {"lam": "log"}
    assert (spec.plot.x, spec.plot.y, spec.plot.quantity) == ("ea_m", "lam", "growth_rate")
    assert spec.quantities is None and spec.n_points == 28


def test_defaults(tmp_path):
    spec = load_sweep_file(
        write(tmp_path, 'name = "d"\n[axes.ea_m]\nstart = 1.0\nstop = 9.0\nnum = 5\n[axes.lam]\nvalues = [1e-5]\n')
    )
    np.testing.assert_array_equal(spec.axes["ea_m"], [1.0, 3.0, 5.0, 7.0, 9.0])  # linear by default
    assert (spec.plot.x, spec.plot.y, spec.plot.quantity) == ("ea_m", "lam", "growth_rate")
    assert spec.fixed == {} and spec.plot.panels == 6


AXIS = "[axes.lam]\nstart = 1e-6\nstop = 1e-3\nnum = 5\n"
EA = "[axes.ea_m]\nvalues = [5.0, 20.0]\n"

# (file body after `name = "bad"`, key named in the message, what is allowed)
MALFORMED = [
    # unknown keys
    ("nmae = 1\n" + AXIS, "nmae", "allowed keys are name, description"),
    (AXIS + "step = 2\n", "axes.lam.step", "allowed keys are start, stop, num, spacing, values"),
    (AXIS + "[plot]\nx = 'lam'\ncolour = 'red'\n", "plot.colour", "allowed keys are x, y, quantity"),
    # unknown field names
    ("[axes.lambda]\nvalues = [1e-5]\n", "axes.lambda", "parameters are lam, ea_m, rho_cds_m"),
    (AXIS + "[fixed]\nmass = 500.0\n", "fixed.mass", "parameters are lam, ea_m"),
    # empty or non-monotonic axes, num < 1
    ("[axes.lam]\nvalues = []\n", "axes.lam.values", "non-empty array"),
    ("[axes.lam]\nvalues = [1e-5, 3e-5, 2e-5]\n", "axes.lam.values", "strictly increasing or strictly decreasing"),
    ("[axes.lam]\nvalues = [1e-5, 1e-5]\n", "axes.lam.values", "strictly increasing"),
    ("[axes.lam]\nstart = 1e-5\nstop = 1e-5\nnum = 3\n", "axes.lam", "would not be monotonic"),
    ("[axes.lam]\nstart = 1e-6\nstop = 1e-3\nnum = 0\n", "axes.lam.num", "integer >= 1"),
    ("[axes.lam]\nstart = 1e-6\nstop = 1e-3\nnum = -4\n", "axes.lam.num", "integer >= 1"),
    ("[axes]\n", "axes", "at least one [axes.FIELD]"),
    ("[fixed]\nlam = 1e-5\n", "axes", "missing"),
    # a plot naming an axis that is not swept
    (AXIS + "[plot]\nx = 'radius'\n", "plot.x", "swept axes are lam"),
    (AXIS + EA + "[plot]\nx = 'ea_m'\ny = 'rho_cds_m'\n", "plot.y", "swept axes are lam, ea_m"),
    (AXIS + EA + "[plot]\nslice = {rho_cds_m = 1e-9}\n", "plot.slice.rho_cds_m", "swept axes are lam, ea_m"),
    (AXIS + EA + "[plot]\nslice = {lam = 1e-5}\n", "plot.slice.lam", "slice only the other swept axes"),
    (AXIS + EA + "[plot]\nx = 'lam'\ny = 'lam'\n", "plot", "two different swept axes"),
    (AXIS + "[plot]\ny = 'lam'\n", "plot.y", "1-D sweep has no second axis"),
    (AXIS + EA + "[axes.rho_cds_m]\nvalues = [1e-9, 2e-9]\n[axes.l0]\nvalues = [1e5, 2e5]\n", "plot.slice", "give a slice for all but one of rho_cds_m, l0"),
    # a field both fixed and swept
    (AXIS + "[fixed]\nlam = 2e-5\n", "fixed.lam", "either fixed or swept"),
    # log spacing with non-positive bounds
    ("[axes.lam]\nstart = 0.0\nstop = 1e-3\nnum = 5\nspacing = 'log'\n", "axes.lam", 'spacing = "log" needs start > 0 and stop > 0'),
    ("[axes.lam]\nvalues = [0.0, 1e-5]\nspacing = 'log'\n", "axes.lam.values", "positive values"),
    # wrong types
    ("[axes.lam]\nstart = '1e-6'\nstop = 1e-3\nnum = 5\n", "axes.lam.start", "must be a number"),
    ("[axes.lam]\nstart = 1e-6\nstop = 1e-3\nnum = 2.5\n", "axes.lam.num", "integer >= 1"),
    ("[axes.lam]\nstart = 1e-6\nstop = 1e-3\nnum = true\n", "axes.lam.num", "integer >= 1"),
    ("[axes.lam]\nvalues = ['a']\n", "axes.lam.values[0]", "must be a number"),
    ("[axes.lam]\nvalues = 1e-5\n", "axes.lam.values", "non-empty array"),
    (AXIS + "spacing = 'logarithmic'\n", "axes.lam.spacing", "one of 'linear', 'log'"),
    ("axes = 5\n", "axes", "must be a table"),
    ("[axes]\nlam = 1e-5\n", "axes.lam", "must be a table"),
    (AXIS + "[fixed]\nrho_cds_m = '2e-9'\n", "fixed.rho_cds_m", "must be a number"),
    (AXIS + "[fixed]\nea_m = -3.0\n", "fixed.ea_m", "allowed range (0, inf) N/kg"),
    ("[axes.lam]\nstart = nan\nstop = 1e-3\nnum = 5\n", "axes.lam.start", "must be finite"),
    ("[axes.lam]\nstart = 1e-6\nstop = 1e-3\n", "axes.lam", "missing num"),
    ("[axes.lam]\nstart = 1e-6\nstop = 1e-3\nnum = 5\nvalues = [1e-5]\n", "axes.lam", "either values or start/stop/num"),
    (AXIS + "[plot]\nquantity = 'growth'\n", "plot.quantity", "one of 'growth_rate', 'frequency'"),
    ("quantities = ['stable']\n" + AXIS + "[plot]\nquantity = 'growth_rate'\n", "plot.quantity", "one of 'stable', 'valid'"),
    ("quantities = ['wobble']\n" + AXIS, "quantities[0]", "one of 'growth_rate'"),
    ("quantities = 'stable'\n" + AXIS, "quantities", "non-empty array"),
    (AXIS + "[plot]\npanels = 9\n", "plot.panels", "integer from 1 to 6"),
    (AXIS + "plot = 3\n", "axes.lam.plot", "allowed keys"),
    ("description = 3\n" + AXIS, "description", "must be a string"),
]


@pytest.mark.parametrize("body, key, allowed", MALFORMED)
def test_malformed_file_is_rejected(tmp_path, body, key, allowed):
    path = write(tmp_path, 'name = "bad"\n' + body)
    with pytest.raises(SweepFileError) as info:
        load_sweep_file(path)
    message = str(info.value)
    assert message.startswith(f"{path}: {key}: "), message
    assert allowed in message, message
    assert "\n" not in message


@pytest.mark.parametrize(
    "text, key, allowed",
    [
        ("[axes.lam]\nvalues = [1e-5]\n", "name", "missing"),
        ('name = 5\n[axes.lam]\nvalues = [1e-5]\n', "name", "must be a string"),
        ('name = "a/b"\n[axes.lam]\nvalues = [1e-5]\n', "name", "must be a file name"),
    ],
)
def test_bad_name_is_rejected(tmp_path, text, key, allowed):
    path = write(tmp_path, text)
    with pytest.raises(SweepFileError, match=allowed) as info:
        load_sweep_file(path)
    assert str(info.value).startswith(f"{path}: {key}: ")


def test_toml_syntax_error(tmp_path):
    path = write(tmp_path, 'name = "x"\n[axes.lam\n')
    with pytest.raises(SweepFileError, match=f"{path}: not valid TOML"):
        load_sweep_file(path)


def test_cli_malformed_file_exits_2_with_one_line(tmp_path, capsys):
    path = write(tmp_path, 'name = "bad"\n[axes.lam]\nstart = 1e-6\nstop = 1e-3\nnum = 0\n')
    assert main(["sweep", str(path), "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "axes.lam.num" in err and str(path) in err
    assert main(["sweep", str(tmp_path / "missing.toml")]) == 2
    assert "missing.toml" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_writes_netcdf_and_png_that_round_trip(tmp_path, capsys):
    path = write(tmp_path, GOOD)
    out = tmp_path / "out"
    assert main(["sweep", str(path), "-o", str(out), "--chunk-size", "3"]) == 0
    printed = capsys.readouterr().out
    assert "tiny: 28 points (lam 7 × ea_m 4)" in printed
    assert "stable at" in printed and "points/s" in printed
    assert (out / "tiny.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    run = run_sweep_file(path, tmp_path / "again", quiet=True)
    with xr.open_dataset(out / "tiny.nc", engine="netcdf4") as back:
        back.load()
    xr.testing.assert_identical(back, run.dataset)
    assert back.stable.dtype == bool and back.valid.dtype == bool
    # The file says how it was made.
    assert back.attrs["sweep_file_contents"] == textwrap.dedent(GOOD)
    assert back.attrs["sweep_name"] == "tiny" and back.attrs["fixed_rho_cds_m"] == 4e-9
    assert back.attrs["tetherjax_version"] == tj.__version__
    # The sweep equals the library call on the same axes.
    direct = tj.sweep({"lam": np.geomspace(1e-6, 1e-3, 7), "ea_m": [5.0, 10.0, 20.0, 50.0]}, {"rho_cds_m": 4e-9}, quiet=True)
    xr.testing.assert_allclose(back.drop_attrs(), direct.drop_attrs(), rtol=1e-15)


def test_physical_files_share_the_schema_and_the_error(tmp_path, capsys):
    """An [atmosphere] table makes a sweep physical: the same loader, the same
    SweepFileError (one class), the input map attached; the old [system] is refused."""
    from tetherjax._sweep import errors, physical

    assert SweepFileError is errors.SweepFileError is tj.SweepFileError
    assert not hasattr(physical, "SweepFileError") or physical.SweepFileError is SweepFileError
    path = write(tmp_path, 'name = "phys"\n[atmosphere]\nmodel = "exponential"\n'
                 'preset = "note"\n[fixed]\nmass = 400.0\n[axes.altitude]\nvalues = [2e5, 3e5]\n')
    spec = load_sweep_file(path)
    assert is_system_sweep(read_sweep_toml(path)[1]) and spec.inputs is not None
    assert spec.fixed == {"mass": 400.0} and list(spec.axes) == ["altitude"]
    old = write(tmp_path, 'name = "old"\n[system]\nmass = 500.0\n[axes.altitude]\nvalues = [2e5]\n',
                "old.toml")
    with pytest.raises(SweepFileError, match="system: the table of fixed physical inputs is"):
        load_sweep_file(old)
    assert main(["sweep", str(old), "-o", str(tmp_path)]) == 2
    assert "[fixed]" in capsys.readouterr().err


def test_shipped_sweep_files_are_valid():
    # (Files with an [atmosphere] table sweep physical inputs: test_system_sweep.py.)
    files = [f for f in sorted(SWEEPS.glob("*.toml")) if not is_system_sweep(read_sweep_toml(f)[1])]
    names = {f.stem for f in files}
    assert {"paper-lambda-ea", "paper-lambda-ea-rho4e-9", "paper-lambda-rho", "paper-3d"} <= names
    specs = {f.stem: load_sweep_file(f) for f in files}
    for stem, spec in specs.items():
        assert spec.name == stem  # NAME.nc next to NAME.toml
    quick = specs["paper-lambda-ea"]
    assert list(quick.axes) == ["lam", "ea_m"] and quick.fixed == {"rho_cds_m": 2e-9}
    assert quick.n_points <= 40_000  # the Quick-start file stays fast
    assert specs["paper-lambda-ea-rho4e-9"].fixed == {"rho_cds_m": 4e-9}
    assert list(specs["paper-lambda-rho"].axes) == ["lam", "rho_cds_m"]
    assert specs["paper-lambda-rho"].fixed == {"ea_m": 20.0}
    assert set(specs["paper-3d"].axes) == {"lam", "ea_m", "rho_cds_m"}
    # The billion-point tutorial's file: 1000³ points of the exact verdict only.
    assert specs["billion"].n_points == 10**9 and specs["billion"].quantities == ("stable",)
    # The Note's values lie inside the planes.
    for spec in (quick, specs["paper-3d"]):
        assert spec.axes["lam"].min() < 2e-5 < 1.5e-4 < spec.axes["lam"].max()
        assert spec.axes["ea_m"].min() < 20 < spec.axes["ea_m"].max()


def test_parse_sweep_accepts_parsed_data():
    data = {"name": "p", "axes": {"lam": {"values": [1e-5, 2e-5]}}}
    spec = parse_sweep(data, "memory.toml")
    assert spec.axes["lam"].tolist() == [1e-5, 2e-5] and spec.plot.y is None
