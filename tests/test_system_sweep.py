"""Physical sweep files: strict schema, the dataset against direct evaluation, the
critical input, the plots (their data and labels), and the shipped files."""

import importlib.util
import tomllib
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import tetherjax as tj
from tetherjax._output.system_plots import _plot_lines, _plot_map
from tetherjax._sweep.errors import SweepFileError
from tetherjax._sweep.file import run_sweep_file as _run_file
from tetherjax._sweep.physical import parse_spec


def run_sweep_file(path, data, out_dir, quiet=True, **kw):
    """The one runner: (dataset, png path)."""
    run = _run_file(path, out_dir, quiet=quiet, **kw)
    return run.dataset, run.png_path

SWEEPS = Path(__file__).resolve().parent.parent / "sweeps"
SHIPPED = sorted(SWEEPS.glob("altitude-*.toml"))

SMALL_LINES = """
name = "small-lines"
[fixed]
mass = 400.0
[atmosphere]
model = "msis"
date = 2000-03-20T12:00:00
[axes.altitude]
values = [180e3, 260e3, 480e3]
[axes.preset]
values = ["solar-min", "solar-max"]
[stabilise]
input = "ea"
min = 1e3
max = 1e8
"""

SMALL_MAP = """
name = "small-map"
[atmosphere]
model = "exponential"
preset = "note"
[axes.altitude]
start = 200e3
stop = 300e3
num = 3
[axes.tether_diameter]
start = 1e-3
stop = 8e-3
num = 4
spacing = "log"
[stabilise]
input = "tether_diameter"
min = 1e-4
max = 1e-1
"""


def write(tmp_path, text, name="sweep.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path, tomllib.loads(text)


@pytest.fixture(scope="module")
def lines_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lines")
    path, data = write(tmp, SMALL_LINES)
    ds, png = run_sweep_file(path, data, tmp / "out", quiet=True)
    return path, data, ds, png, tmp


@pytest.fixture(scope="module")
def map_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("map")
    path, data = write(tmp, SMALL_MAP)
    ds, png = run_sweep_file(path, data, tmp, quiet=True)
    return path, data, ds, png


@pytest.mark.slow
def test_lines_sweep_matches_direct_evaluation(lines_run):
    path, data, ds, png, tmp = lines_run
    assert png == tmp / "out" / "small-lines.png" and png.stat().st_size > 10_000
    assert ds.sizes == {"altitude": 3, "preset": 2}
    for name in ("lam", "rho_cds_m", "ea_m", "growth_rate", "stable", "lambda_crit",
                 "lambda_crit_approx", "valid", "sub_altitude", "status", "ea_crit", "margin"):
        assert name in ds, name
    alts = ds.altitude.values
    presets = [str(v) for v in ds.preset.values]
    # The engine's table: one case per preset, in the axis order.
    bank = tj.MSISAtmosphere(**{k: np.array([tj.SOLAR_ACTIVITY[n][k] for n in presets])
                                for k in ("f107", "f107a", "ap")}).tabulate()
    for j, preset in enumerate(presets):
        table = bank.replace(case=j)
        op = tj.operating_point(tj.System.note(altitude=alts, mass=400.0), table)
        point = ds.isel(preset=j)
        for f in tj.FIELDS:
            np.testing.assert_allclose(point[f].values, getattr(op.params, f), rtol=1e-9)
        np.testing.assert_allclose(point.growth_rate, tj.growth_rate(op.params), rtol=1e-8)
        np.testing.assert_array_equal(point.stable, tj.is_stable(op.params))
        np.testing.assert_allclose(point.lambda_crit, tj.lambda_crit(op.params), rtol=1e-9)
        np.testing.assert_allclose(point.ea_m, 1e4 / 400.0)
        # against the host (pymsis) reference path: the table's accuracy
        host = tj.operating_point(tj.System.note(altitude=alts, mass=400.0),
                                  tj.MSISAtmosphere.from_preset(preset))
        np.testing.assert_allclose(point.lam, host.params.lam, rtol=5e-4)
        np.testing.assert_allclose(point.rho_cds_m, host.params.rho_cds_m, rtol=1e-4)
        # the critical EA separates stable from unstable at each altitude (host path)
        ea = point.ea_crit.values
        for factor, stable in ((1.01, True), (0.99, False)):
            q = tj.operating_point(tj.System.note(altitude=alts, mass=400.0, ea=ea * factor),
                                   tj.MSISAtmosphere.from_preset(preset)).params
            assert (np.asarray(tj.is_stable(q)) == stable).all()
        np.testing.assert_array_equal(point.stable, ea < 1e4)
    assert np.allclose(ds.ea_m_crit, ds.ea_crit / 400.0)
    ds.to_netcdf(tmp / "out" / "small-lines.nc")
    back = xr.open_dataset(tmp / "out" / "small-lines.nc")
    assert list(back.preset.values) == ["solar-min", "solar-max"]


@pytest.mark.slow
def test_lines_plot_shows_the_dataset(lines_run):
    path, data, ds, _, _ = lines_run
    spec = parse_spec(path, data)
    from matplotlib.figure import Figure

    fig = _plot_lines(Figure, spec, ds)
    axes = fig.axes
    titles = [ax.get_title() for ax in axes]
    assert any("stability" in t for t in titles)
    lam_ax = next(ax for ax in axes if ax.get_ylabel().startswith("λ"))
    lines = lam_ax.get_lines()
    np.testing.assert_allclose(lines[0].get_xdata(), ds.altitude.values / 1e3)
    np.testing.assert_allclose(lines[0].get_ydata(), ds.lam.sel(preset="solar-min").values)
    np.testing.assert_allclose(lines[1].get_ydata(),
                               ds.lambda_crit.sel(preset="solar-min").values)
    crit_ax = next(ax for ax in axes if ax.get_ylabel().startswith("critical EA"))
    np.testing.assert_allclose(crit_ax.get_lines()[0].get_ydata(),
                               ds.ea_crit.sel(preset="solar-min").values / 1e3)
    assert any("altitude" in ax.get_xlabel() and "km" in ax.get_xlabel() for ax in axes)


@pytest.mark.slow
def test_map_sweep_and_plot(map_run):
    path, data, ds, png = map_run
    assert png.exists() and ds.sizes == {"altitude": 3, "tether_diameter": 4}
    # the critical diameter does not depend on the swept diameter, and marks stability
    crit = ds.tether_diameter_crit.values
    assert np.allclose(crit, crit[:, :1])
    stable = ds.stable.values
    assert np.array_equal(stable, ds.tether_diameter.values[None, :] > crit)
    # a thicker tether is stiffer (EA ∝ d²) and drags more (S = 2 m² + d × 6.667 km)
    area = ds.rho_cds_m.values / ds.density.values * 500.0 / 2.2
    np.testing.assert_allclose(area, 2.0 + ds.tether_diameter.values[None, :]
                               * 8 / 1.2e-3 * np.ones((3, 1)), rtol=1e-12)
    spec = parse_spec(path, data)
    from matplotlib.figure import Figure

    fig = _plot_map(Figure, spec, ds)
    ax = fig.axes[0]
    assert ax.get_ylabel() == "tether diameter (mm)"
    assert "altitude" in ax.get_xlabel()
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), crit[:, 0] / 1e-3)


@pytest.mark.slow
def test_other_physical_axes(tmp_path):
    # A System input (Young's modulus) and an NRLMSIS input (F10.7) as axes: one table
    # case per F10.7 value, exact there.
    text = """
name = "modulus-f107"
[fixed]
altitude = 400e3
mass = 300.0
[atmosphere]
ap = 10.0
f107a = 150.0
[axes.f107]
values = [80.0, 200.0]
[axes.youngs_modulus]
values = [5e9, 2e10]
"""
    path, data = write(tmp_path, text)
    ds, _ = run_sweep_file(path, data, tmp_path, quiet=True)
    ea = ds.youngs_modulus.values[None, :] * np.pi * (1.2e-3) ** 2 / 4
    np.testing.assert_allclose(ds.ea_m.values, ea / 300.0 * np.ones((2, 1)), rtol=1e-12)
    one = tj.operating_point(tj.System.note(altitude=400e3, mass=300.0, youngs_modulus=2e10),
                             tj.MSISAtmosphere(f107=200.0, f107a=150.0, ap=10.0))
    got = float(ds.lam.sel(f107=200.0, youngs_modulus=2e10))
    assert np.isclose(got, float(one.params.lam), rtol=5e-4)
    assert float(ds.lam.sel(f107=80.0, youngs_modulus=2e10)) != got


@pytest.mark.slow
def test_bad_points_are_nan_with_status(tmp_path):
    text = """
[fixed]
min_altitude = 150e3
[atmosphere]
[axes.altitude]
values = [200e3, 300e3]
"""
    path, data = write(tmp_path, text, "low.toml")
    ds, _ = run_sweep_file(path, data, tmp_path, quiet=True)
    assert ds.status.values.tolist() == [int(tj.Status.BELOW_MIN_ALTITUDE), 0]
    assert np.isnan(ds.lam.values[0]) and not ds.valid.values[0]
    assert ds.attrs["sweep_name"] == "low"


BAD = [
    ("[systems]\n", "top level: unknown key(s) 'systems'"),
    ("[fixed]\ndiameter = 1e-3\n", "[fixed]: unknown key(s) 'diameter'"),
    ("[fixed]\nmass = -1.0\n", "[fixed]: mass = -1.0 kg"),
    ("[fixed]\nmass = 'heavy'\n", "[fixed] mass: must be a finite number"),
    ("[atmosphere]\npreset = 'solar-medium'\n", "[atmosphere] preset: unknown preset"),
    ("[atmosphere]\nmodel = 'jacchia'\n", "[atmosphere] model: unknown model 'jacchia'"),
    ("[atmosphere]\npreset = 'moderate'\nf107 = 100.0\n", "give preset or f107"),
    ("[atmosphere]\nmodel = 'exponential'\nf107 = 100.0\n", "[atmosphere]: unknown key(s) 'f107'"),
    ("[atmosphere]\nap = -3.0\n", "[atmosphere]: ap = -3.0"),
    ("[atmosphere]\ndate = 'soon'\n", "[atmosphere]: date = 'soon'"),
]


@pytest.mark.parametrize("table, match", BAD)
def test_schema_errors_name_file_and_key(tmp_path, table, match):
    text = table + "[axes.altitude]\nvalues = [2e5]\n"
    if "[atmosphere]" not in text:
        text = "[atmosphere]\n" + text
    path, data = write(tmp_path, text)
    with pytest.raises(SweepFileError) as err:
        parse_spec(path, data)
    assert str(path) in str(err.value) and match in str(err.value), str(err.value)


BAD_AXES = [
    ("[axes.altitud]\nvalues = [2e5]\n", "[axes.altitud]: unknown input 'altitud'"),
    ("[axes.altitude]\nvalues = []\n", "[axes.altitude] values: must be a non-empty list"),
    ("[axes.altitude]\nstart = 1.0\nstop = 2.0\nnum = 0\n", "[axes.altitude] num: must be an integer > 0"),
    ("[axes.altitude]\nstart = 1.0\nstop = 2.0\n", "missing num"),
    ("[axes.altitude]\nstart = -1.0\nstop = 2e5\nnum = 3\nspacing = 'log'\n", "log spacing"),
    ("[axes.altitude]\nstart = 1e5\nstop = 2e5\nnum = 3\nspacing = 'cubic'\n", "unknown spacing 'cubic'"),
    ("[axes.altitude]\nvalues = [2e5]\nstart = 1.0\n", "give values or start/stop/num"),
    ("[axes.preset]\nvalues = ['solar-min', 'quiet']\n", "unknown preset 'quiet'"),
    ("[axes.altitude]\nvalues = [-2e5]\n", "[axes.altitude]: altitude = -200000.0 m"),
    ("[fixed]\nmass = 1.0\n[axes.mass]\nvalues = [2.0]\n", "[axes.mass]: mass is also fixed in [fixed]"),
    ("[axes.preset]\nvalues = ['moderate']\n[axes.f107]\nvalues = [100.0]\n", "a preset axis sets"),
    ("[axes.altitude]\nvalues = [2e5]\n[axes.mass]\nvalues = [2.0]\n[axes.cd]\nvalues = [2.0]\n",
     "3 axes; the plot shows at most 2"),
    ("[atmosphere]\n", "[axes]: no axes"),
    ("[axes.altitude]\nvalues = [2e5]\n[stabilise]\ninput = 'stiffness'\nmin = 1.0\nmax = 2.0\n",
     "[stabilise] input: unknown input 'stiffness'"),
    ("[axes.altitude]\nvalues = [2e5]\n[stabilise]\ninput = 'ea'\nmin = 5.0\nmax = 2.0\n",
     "needs min < max"),
    ("[fixed]\nyoungs_modulus = 1e10\n[axes.altitude]\nvalues = [2e5]\n[stabilise]\ninput = 'ea'\n"
     "min = 1.0\nmax = 2.0\n", "[stabilise] input = 'ea'"),
    ("[axes.altitude]\nvalues = [2e5]\n[plot]\nrows = ['stable', 'colour']\n", "unknown row 'colour'"),
    ("[axes.altitude]\nvalues = [2e5]\n[plot]\nrows = ['critical']\n", "needs a [stabilise] table"),
    ("[axes.altitude]\nvalues = [2e5]\n[plot]\nkind = 'map'\n", "a map needs two numeric axes"),
    ("[axes.altitude]\nvalues = [2e5]\n[plot]\nx = 'mass'\n", "[plot] x: must be a numeric axis"),
    ("name = 'a/b'\n[fixed]\n[axes.altitude]\nvalues = [2e5]\n", "name: must be letters"),
]


@pytest.mark.parametrize("text, match", BAD_AXES)
def test_axis_stabilise_plot_errors(tmp_path, text, match):
    if "[atmosphere]" not in text:
        text = text + "\n[atmosphere]\n"
    path, data = write(tmp_path, text)
    with pytest.raises(SweepFileError) as err:
        parse_spec(path, data)
    assert str(path) in str(err.value) and match in str(err.value), str(err.value)


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_sweep_files_parse(path):
    spec = parse_spec(path, tomllib.loads(path.read_text()))
    assert spec.name == path.stem and spec.name.startswith("altitude-")
    assert any(a.name == "altitude" for a in spec.axes) and spec.stabilise


def test_shipped_sweeps_exist():
    names = {p.stem for p in SHIPPED}
    assert {"altitude-solar-cycle", "altitude-diameter-solar-min",
            "altitude-diameter-solar-max", "altitude-exponential-note"} <= names


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("tetherjax._cli.sweep") is None,
                    reason="the sweep CLI is not installed")
def test_cli_runs_a_physical_sweep_and_reports_errors(tmp_path, capsys):
    from tetherjax._cli.main import main

    text = SMALL_MAP.split("[stabilise]")[0]  # the same tiles as the resume test: no recompile
    path, _ = write(tmp_path, text, "small-map.toml")
    assert main(["sweep", str(path), "-o", str(tmp_path / "cli"), "--quiet"]) == 0
    assert (tmp_path / "cli" / "small-map.png").exists()
    ds = xr.open_dataset(tmp_path / "cli" / "small-map.nc")
    assert "sub_altitude" in ds and ds.attrs["atmosphere_model"] == "exponential"
    assert ds.attrs["sweep_name"] == "small-map" and "[axes.tether_diameter]" in ds.attrs["sweep_file_contents"]
    bad, _ = write(tmp_path, "[atmosphere]\n[fixed]\nmass = -3.0\n[axes.altitude]\nvalues = [2e5]\n", "bad.toml")
    assert main(["sweep", str(bad), "-o", str(tmp_path / "cli")]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "mass = -3.0 kg" in err and "Traceback" not in err


@pytest.mark.slow
def test_physical_sweep_store_dry_run_and_resume_after_a_kill(tmp_path, monkeypatch):
    """A physical sweep through the one engine: --dry-run sizes it, --store writes it
    block by block, and a run killed after two blocks resumes to the same store as an
    uninterrupted run (bit for bit), which equals the in-memory sweep."""
    import tetherjax._sweep.store as store_module
    from tetherjax._sweep.file import load_sweep_file

    text = SMALL_MAP.split("[stabilise]")[0]  # the engine path; the critical input is above
    path, _ = write(tmp_path, text, "small-map.toml")
    spec = load_sweep_file(path)
    plan = tj.dry_run(spec.axes, spec.fixed, spec.quantities, chunk_size=4, store=tmp_path / "d.zarr",
                      inputs=spec.inputs)
    assert plan.n_points == 12 and plan.n_chunks == 4 and plan.seconds > 0
    memory = _run_file(path, tmp_path / "mem", quiet=True).dataset
    whole = _run_file(path, tmp_path / "a", quiet=True, store=tmp_path / "a.zarr",
                      chunk_size=4).dataset
    original = store_module._mark_done
    calls = []

    def killed_after_two(folder, index, counts):
        if len(calls) == 2:
            raise KeyboardInterrupt("killed")
        calls.append(index)
        original(folder, index, counts)

    monkeypatch.setattr(store_module, "_mark_done", killed_after_two)
    with pytest.raises(KeyboardInterrupt):
        _run_file(path, tmp_path / "b", quiet=True, store=tmp_path / "b.zarr", chunk_size=4)
    monkeypatch.setattr(store_module, "_mark_done", original)
    assert tj.store_status(tmp_path / "b.zarr").n_done == 2
    run = _run_file(path, tmp_path / "b", quiet=True, store=tmp_path / "b.zarr", chunk_size=4)
    assert run.points_computed == 4 and tj.store_status(tmp_path / "b.zarr").complete
    resumed = run.dataset
    for name in whole.data_vars:
        np.testing.assert_array_equal(resumed[name].values, whole[name].values, err_msg=name)
        np.testing.assert_array_equal(whole[name].values, memory[name].values, err_msg=name)
    assert (tmp_path / "b" / "small-map.png").exists()
