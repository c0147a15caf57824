"""Small frictions a newcomer met in the first hour (issue 25, item 10), one test each:
argument errors before JAX loads, units on every printed number, one dimension order
in every summary, an honest resume line, critical altitudes in a physical sweep's
summary, a sweep over presets only, and a grid without any steady state refused
before it runs.  (Misspelled flags, ``verify`` on a missing path and
``Model.params(k_v="abc")``: tests/test_file_reader.py.)"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import tetherjax as tj
import tetherjax_cli
from tetherjax._cli.main import main
from tetherjax._output.units import unit_of, unit_ratio, with_unit
from tetherjax._sweep import file as sweep_file
from tetherjax._sweep.physical import critical_altitudes

SRC = Path(tj.__file__).parents[1]

# The launcher in a fresh interpreter; prints the exit status and which heavy
# packages had been imported when the parser gave up.
PROBE = (
    "import sys, tetherjax_cli\n"
    "sys.argv = ['tetherjax', *sys.argv[1:]]\n"
    "try:\n"
    "    tetherjax_cli.main()\n"
    "except SystemExit as exc:\n"
    "    loaded = [m for m in ('jax', 'numpy', 'tetherjax') if m in sys.modules]\n"
    "    print('EXIT', exc.code, 'LOADED', ','.join(loaded) or '-')\n"
)


@pytest.mark.parametrize(("argv", "message"), [
    (["sweep", "--nonsense"], "unrecognized arguments: --nonsense"),
    (["point", "--lamda", "1e-4"], "--lamda: did you mean '--lam'?"),
    (["point", "--ea_m", "3"], "--ea_m: did you mean '--ea-m'?"),
    (["boundary", "--solve-for", "lamb", "--lo", "1", "--hi", "2"], "did you mean 'lam'?"),
    (["swep", "x.toml"], "did you mean 'sweep'?"),
])
def test_argument_errors_are_refused_before_jax_loads(argv, message):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]))
    run = subprocess.run([sys.executable, "-c", PROBE, *argv], env=env, capture_output=True,
                         text=True, timeout=120)
    assert run.stdout.split() == ["EXIT", "2", "LOADED", "-"], (run.stdout, run.stderr)
    assert message in run.stderr and run.stderr.count("\n") == 1


def test_help_and_version_need_no_jax_either():
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")]))
    for argv in (["--help"], ["sweep", "--help"], ["--version"]):
        run = subprocess.run([sys.executable, "-c", PROBE, *argv], env=env, capture_output=True,
                             text=True, timeout=120)
        assert run.stdout.split()[-4:] == ["EXIT", "0", "LOADED", "-"], (argv, run.stdout)


def test_the_parser_reads_the_packages_own_tables():
    from tetherjax._boundary.search import DEFAULT_SAMPLES
    from tetherjax._model import params
    from tetherjax_cli import parser

    assert parser.DEFAULT_SAMPLES == DEFAULT_SAMPLES
    table = parser._fields()
    assert (table.FIELDS, table.UNITS, table.PAPER) == (params.FIELDS, params.UNITS, params.PAPER)
    args = parser.build_parser().parse_args(["point"])
    assert args.func == "tetherjax._cli.paper:run_point" and args.lam == params.PAPER["lam"]
    assert tetherjax_cli.parser is parser


# --------------------------------------------------------------------------- units


def test_units_are_printed_and_a_dimensionless_value_has_none():
    assert with_unit("ea = 15056", unit_of("ea")) == "ea = 15056 N"
    assert with_unit("cd = 2.2", unit_of("cd")) == "cd = 2.2"  # not "2.2 1"
    assert with_unit("f107 = 150", unit_of("f107")) == "f107 = 150 sfu"
    assert unit_ratio("N/kg", "1/m") == "(N/kg)/(1/m)"
    assert unit_ratio("1", "m") == "1/(m)" and unit_ratio("s", "1") == "s"


def test_point_prints_every_parameter_with_its_unit(capsys):
    assert main(["point"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("Parameters: lam = 0.00015 1/m, ea_m = 20 N/kg,")
    assert first.endswith("l0 = 100000 m")


# ------------------------------------------------------------------ sweep summaries


def _toml(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_a_grid_without_any_steady_state_is_refused_before_it_runs(tmp_path):
    axes = "[axes.lam]\nstart = 1e-5\nstop = 2e-4\nnum = 3\n"
    path = _toml(tmp_path, f'name = "s"\n{axes}[fixed]\nea_m = 0.1\n')
    with pytest.raises(tj.SweepFileError, match=r"fixed\.ea_m: ea_m = 0\.1 N/kg is not above "
                       r"3 ω² l0 = 0\.41772 N/kg .*no point of the sweep has a steady state"):
        tj.load_sweep_file(path)
    path = _toml(tmp_path, 'name = "s"\n' + axes + "[axes.ea_m]\nstart = 0.1\nstop = 0.4\nnum = 3\n")
    with pytest.raises(tj.SweepFileError, match=r"axes\.ea_m: ea_m = 0\.4 N/kg at most"):
        tj.load_sweep_file(path)
    # one valid corner is enough: the sweep marks the rest invalid, point by point
    path = _toml(tmp_path, 'name = "s"\n' + axes + "[axes.ea_m]\nstart = 0.1\nstop = 1.0\nnum = 3\n")
    assert tj.load_sweep_file(path).fixed == {}


def test_a_physical_sweep_over_presets_only_needs_no_plot_table(tmp_path):
    text = 'name = "p"\n[atmosphere]\nmodel = "msis"\n[axes.preset]\nvalues = ["solar-min", "solar-max"]\n'
    spec = tj.load_sweep_file(_toml(tmp_path, text))
    assert not sweep_file._has_figure(spec)
    out = tmp_path / "out"
    out.mkdir()
    for old in ("p.nc", "p.png"):
        (out / old).write_bytes(b"")
    # NAME.nc only: an old NAME.png is neither replaced nor claimed
    assert tuple(sweep_file.check_destinations(spec, out, None)) == (out / "p.nc",)
    # a [plot] table asked for has nothing to draw against: still refused, with the reason
    with pytest.raises(tj.SweepFileError, match=r"\[plot\] x: must be a numeric axis \(none\)"):
        tj.load_sweep_file(_toml(tmp_path, text + '[plot]\nkind = "lines"\n'))


def _physical(stable: np.ndarray, margin: np.ndarray) -> xr.Dataset:
    dims = ("altitude", "preset")
    return xr.Dataset(
        {"stable": (dims, stable), "valid": (dims, np.ones_like(stable)),
         "margin": (dims, margin)},
        coords={"altitude": [200e3, 300e3, 400e3], "preset": ["solar-min", "solar-max"]})


def test_a_physical_sweep_summary_names_its_critical_altitudes():
    margin = np.array([[-3e-6, -2e-6], [-1e-6, 2e-6], [1e-6, 3e-6]])
    lines = critical_altitudes(_physical(margin > 0, margin))
    # margin λ* − λ crosses zero halfway between 300 and 400 km, and at 250 km
    assert lines == ["  critical altitude (preset = solar-min): 350 km (stable above)",
                     "  critical altitude (preset = solar-max): 250 km (stable above)"]
    lines = critical_altitudes(_physical(np.ones((3, 2), bool), np.ones((3, 2))))
    assert lines[0].endswith("none: stable at every altitude")
    assert critical_altitudes(_physical(margin > 0, margin).rename(altitude="radius")) == []


def test_every_summary_lists_the_axes_in_the_files_order_and_a_resume_says_it_had_nothing_to_do(tmp_path):
    axes = {"lam": np.array([1e-5, 1e-4, 2e-4]), "ea_m": np.array([20.0, 40.0])}
    store = tmp_path / "s.zarr"
    tj.sweep(axes, quantities=("stable",), quiet=True, store=store)
    with tj.open_store(store) as ds:
        text = sweep_file.summary(sweep_file.SweepRun(
            ds, store, None, 0.5, store, points_computed=0, axes=("lam", "ea_m")), name="s")
        memory = sweep_file.summary(sweep_file.SweepRun(
            ds.load().transpose("ea_m", "lam"), tmp_path / "s.nc", None, 0.5,
            axes=("lam", "ea_m")), name="s")
    assert text.splitlines()[0] == memory.splitlines()[0] == "s: 6 points (lam 3 × ea_m 2)"
    assert "nothing to compute: every block (1 of 1) was already done" in text
    assert "points/s" not in text and "points/s" in memory
