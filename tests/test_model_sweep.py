"""Model sweeps, sweep files and the model-boundary command (tetherjax._sweep.model_sweep,
_sweep.model_file, _cli.model_boundary)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import tetherjax as tj
from tetherjax._cli.main import main
from tetherjax.models import note

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_note_model_sweep_hoisted_lambda_matches_fast_path_and_pointwise():
    axes = {"lam": np.geomspace(1e-6, 1e-3, 40), "ea_m": np.geomspace(1.0, 1e3, 12)}
    hoisted = tj.sweep(axes, {}, ["stable", "growth_rate", "hopf"], model=note, quiet=True)
    fast = tj.sweep(axes, {}, ["stable", "growth_rate"], quiet=True)
    assert np.array_equal(hoisted.stable.values, fast.stable.values)
    np.testing.assert_allclose(hoisted.growth_rate.values, fast.growth_rate.values, rtol=1e-9, atol=1e-15)
    # The same grid with λ not hoisted (λ fixed per sweep, one sweep per value).
    lam = float(axes["lam"][7])
    single = tj.sweep({"ea_m": axes["ea_m"]}, {"lam": lam}, ["stable", "hopf"], model=note, quiet=True)
    assert np.array_equal(single.stable.values, hoisted.stable.values[7])
    np.testing.assert_allclose(single.hopf.values, hoisted.hopf.values[7], rtol=1e-9)


@pytest.mark.slow
def test_model_sweep_file_and_cli(tmp_path, monkeypatch, capsys):
    monkeypatch.syspath_prepend(str(ROOT / "examples"))
    assert main(["sweep", str(ROOT / "examples" / "lorenz.toml"), "-o", str(tmp_path),
                 "--allow-import"]) == 0  # a module that is not a registered model
    import xarray as xr

    ds = xr.open_dataset(tmp_path / "lorenz.nc")
    sigma, r = np.meshgrid(ds.sigma.values, ds.r.values, indexing="ij")
    r_h = sigma * (sigma + 8 / 3 + 3) / (sigma - 8 / 3 - 1)
    clear = np.abs(r - r_h) > 1e-9 * r_h
    assert np.array_equal(ds.stable.values[clear], (r < r_h)[clear])
    assert (tmp_path / "lorenz.png").stat().st_size > 0
    capsys.readouterr()
    code = main(["model-boundary", "--model", "user_models:lorenz", "--solve-for", "r",
                 "--lo", "2", "--hi", "100", "--json"])  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["kind"] == "hopf"
    np.testing.assert_allclose(out["value"], 10 * (10 + 8 / 3 + 3) / (10 - 8 / 3 - 1), rtol=1e-12)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--model", "no_such_module:x", "--solve-for", "r", "--lo", "1", "--hi", "2"], "cannot import"),
        (["--model", "tetherjax.models:reel", "--solve-for", "q", "--lo", "1", "--hi", "2"], "not a parameter"),
        (["--model", "tetherjax.models:reel", "--solve-for", "k_v", "--lo", "1", "--hi", "2",
          "--set", "tau=-1"], "tau = -1.0 s is outside"),  # fmt: skip
    ],
)
def test_model_boundary_cli_refuses_bad_input(argv, message, capsys):
    assert main(["model-boundary", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_model_sweep_file_errors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nmodel = "tetherjax.models:reel"\n[axes.k_q]\nstart = 0\nstop = 1\nnum = 3\n')
    with pytest.raises(tj.SweepFileError, match="axes.k_q: 'k_q' is not a parameter of model 'reel'"):
        tj.run_sweep_file(bad, tmp_path)


def test_out_of_range_messages_print_units_but_never_1():
    # One message builder for a model's ranges: a dimensionless parameter has no unit
    # after its numbers, a dimensional one has its unit after each.
    import jax.numpy as jnp

    model = tj.Model(name="osc", vector_field=lambda t, x, p: -p["zeta"] * x, parameters={"zeta": 0.05},
                     equilibrium=lambda p: jnp.zeros(1) * p["zeta"], ranges={"zeta": (0.0, float("inf"))})
    with pytest.raises(tj.ParameterError) as err:
        model.params(zeta=-0.1)
    assert str(err.value) == "zeta = -0.1 is outside the allowed range [0, inf) (model 'osc')"
    with pytest.raises(tj.ParameterError) as err:
        tj.models.reel.params(tau=-1.0)
    assert str(err.value) == "tau = -1.0 s is outside the allowed range (0, inf) s (model 'reel')"


MODEL_AXES = {"lam": np.geomspace(1e-6, 1e-3, 40), "ea_m": np.geomspace(1.0, 1e3, 30)}
MODEL_CHILD = """
import sys, numpy as np, tetherjax as tj
from tetherjax.models import note
axes = {"lam": np.geomspace(1e-6, 1e-3, 40), "ea_m": np.geomspace(1.0, 1e3, 30)}
tj.sweep(axes, quantities=["stable", "hopf"], model=note, store=sys.argv[1], chunk_size=16, quiet=True)
"""


def _store_files(store: Path) -> dict[str, bytes]:
    return {str(p.relative_to(store)): p.read_bytes() for p in sorted(store.rglob("*")) if p.is_file()}


def test_a_model_sweep_into_a_store_equals_memory_and_resumes_after_sigkill(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    kw = dict(quantities=["stable", "hopf"], model=note, chunk_size=16, quiet=True)
    memory = tj.sweep(MODEL_AXES, **kw)
    reference = tj.sweep(MODEL_AXES, store=tmp_path / "ref.zarr", **kw)
    for q in memory.data_vars:
        assert np.array_equal(memory[q].values, reference[q].values, equal_nan=True), q
    assert tj.store_status(tmp_path / "ref.zarr").n_blocks > 40
    # Killed with SIGKILL once a few blocks are written, then the same call again.
    script = tmp_path / "child.py"
    script.write_text(MODEL_CHILD)
    path = tmp_path / "killed.zarr"
    child = subprocess.Popen([sys.executable, str(script), str(path)],
                             env=dict(os.environ, JAX_PLATFORMS="cpu"))
    done = path / ".tetherjax" / "done"
    deadline = time.monotonic() + 240
    while child.poll() is None and time.monotonic() < deadline:
        if done.is_dir() and sum(p.name.isdigit() for p in done.iterdir()) >= 3:
            break
        time.sleep(0.002)
    child.send_signal(signal.SIGKILL)
    child.wait(30)
    marked = sum(p.name.isdigit() for p in done.iterdir())
    assert 3 <= marked < tj.store_status(tmp_path / "ref.zarr").n_blocks
    resumed = tj.sweep(MODEL_AXES, store=path, **kw)
    assert _store_files(path) == _store_files(tmp_path / "ref.zarr")
    assert tj.verify_store(path).ok and tj.verify_store(path).complete
    assert resumed.attrs["model"] == "note"
    # Another model sweep into the same store is refused, naming what differs.
    with pytest.raises(ValueError, match="quantities"):
        tj.sweep(MODEL_AXES, store=path, **(kw | {"quantities": ["stable"]}))


def test_dry_run_of_a_model_sweep_file_says_it_is_one(capsys):
    assert main(["sweep", str(ROOT / "sweeps" / "reel-gains.toml"), "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "this is a model sweep" in err[0]


DEVICES_CHILD = """
import pathlib, sys, numpy as np, tetherjax as tj
from tetherjax.models import note
axes = {"lam": np.geomspace(1e-6, 1e-3, 23), "ea_m": np.geomspace(1.0, 1e3, 17)}
kw = dict(quantities=["stable", "hopf"], model=note, chunk_size=64, quiet=True)
a, b = tj.sweep(axes, devices=1, **kw), tj.sweep(axes, devices=2, **kw)
same = all(np.array_equal(a[q].values, b[q].values, equal_nan=True) for q in a.data_vars)
root = pathlib.Path(sys.argv[1])
for d in (1, 2):
    tj.sweep(axes, devices=d, store=root / f"d{d}.zarr", **kw)
files = lambda p: {str(x.relative_to(p)): x.read_bytes() for x in sorted(p.rglob("*")) if x.is_file()}
print(same, files(root / "d1.zarr") == files(root / "d2.zarr"))
"""


def test_a_model_sweep_on_two_devices_is_the_one_device_sweep_bit_for_bit(tmp_path):
    import os
    import subprocess
    import sys

    env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS="--xla_force_host_platform_device_count=2")
    out = subprocess.run([sys.executable, "-c", DEVICES_CHILD, str(tmp_path)], env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split()[-2:] == ["True", "True"]
