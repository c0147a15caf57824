"""Scale-out sweeps: several devices give the single-device result bit for bit, the
Zarr store equals the in-memory sweep, a really killed run resumes to the store an
uninterrupted run writes, half-written blocks are recomputed, a store of another
sweep is refused, the process-ownership split, and the dry run."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import tetherjax as tj
import tetherjax._sweep.store as store_module
import tetherjax._sweep.sharding as sharding_module
import tetherjax._sweep.grid as sweep_module
from tetherjax._cli.main import main
from tetherjax._sweep.store import StoreMismatchError, block_shape, dry_run, store_status

# The small grid of test_sweep.py: every corner of the domain (no steady state, λ < 0,
# both sides of λ*), λ in the middle of the dimensions.
LAM = np.concatenate([[-1e-5], np.geomspace(1e-7, 1e-3, 69)])
EA = np.geomspace(0.3, 200.0, 13)
RHO = np.geomspace(1e-11, 2e-8, 6)
AXES = {"ea_m": EA, "lam": LAM, "rho_cds_m": RHO}
QUICK = ["stable", "lambda_crit", "X"]  # no spectrum: fast to compile
SMALL_TILES = "import tetherjax._sweep.grid as m; m.TILE_POINTS = 64 * 64; m.MAX_LAM_TILE = 64\n"
ENV = dict(os.environ, TETHERJAX_CACHE_DIR="off", JAX_PLATFORMS="cpu")


@pytest.fixture(autouse=True)
def small_tiles(monkeypatch):
    """Tiles of 64 × 64 points, as in test_sweep.py, so that small grids span
    several tiles and several blocks; no compilation cache for the CLI."""
    monkeypatch.setattr(sweep_module, "TILE_POINTS", 64 * 64)
    monkeypatch.setattr(sweep_module, "MAX_LAM_TILE", 64)
    monkeypatch.setenv("TETHERJAX_CACHE_DIR", "off")


def bits(a) -> bytes:
    return np.ascontiguousarray(np.asarray(a)).tobytes()


def assert_same_data(a: xr.Dataset, b: xr.Dataset) -> None:
    """Same variables, dimensions, coordinates and values, bit for bit."""
    assert set(a.data_vars) == set(b.data_vars)
    for name in list(a.data_vars) + list(a.coords):
        assert a[name].dims == b[name].dims, name
        assert a[name].dtype == b[name].dtype, name
        assert bits(a[name].values) == bits(b[name].values), name


def assert_same_store(a: Path, b: Path) -> None:
    """Identical stores: data bit for bit, attributes, markers and their counts."""
    with xr.open_zarr(a) as da, xr.open_zarr(b) as db:
        assert_same_data(da.load(), db.load())
        assert da.attrs == db.attrs
    done = lambda p: {f: (p / ".tetherjax/done" / f).read_text() for f in os.listdir(p / ".tetherjax/done")}  # noqa: E731
    assert done(a) == done(b)


def run_python(code: str, devices: int = 1, **kwargs) -> subprocess.CompletedProcess:
    env = dict(ENV, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}")
    return subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300, **kwargs
    )


# --------------------------------------------------------------------------- sharding


@pytest.mark.slow
def test_four_devices_give_the_single_device_result_bit_for_bit(tmp_path):
    # A child process with 4 forced CPU devices sweeps in memory on 4 and on 3
    # devices (a short last step) and into a store on 4; this process (1 device)
    # computes the same sweeps.  Every result must be identical, bit for bit.
    code = SMALL_TILES + textwrap.dedent(
        f"""
        import jax, numpy as np, tetherjax as tj
        from tetherjax._sweep.sharding import resolve_devices
        assert len(resolve_devices()) == 4, jax.devices()
        axes = {{"ea_m": np.geomspace(0.3, 200.0, 13),
                 "lam": np.concatenate([[-1e-5], np.geomspace(1e-7, 1e-3, 69)]),
                 "rho_cds_m": np.geomspace(1e-11, 2e-8, 6)}}
        quick = {QUICK!r}
        tj.sweep(axes, quiet=True, chunk_size=1).to_netcdf("{tmp_path}/d4.nc")
        tj.sweep(axes, quantities=quick, quiet=True, chunk_size=1, devices=3).to_netcdf("{tmp_path}/d3.nc")
        tj.sweep(axes, quantities=quick, quiet=True, chunk_size=1000, store="{tmp_path}/d4.zarr")
        """
    )
    out = run_python(code, devices=4)
    assert out.returncode == 0, out.stderr
    single = tj.sweep(AXES, quiet=True, chunk_size=1)
    with xr.open_dataset(tmp_path / "d4.nc") as d4:
        assert_same_data(single, d4.load())
    single_quick = single[QUICK + ["valid"]]
    with xr.open_dataset(tmp_path / "d3.nc") as d3:
        assert_same_data(single_quick, d3.load())
    tj.sweep(AXES, quantities=QUICK, quiet=True, chunk_size=1000, store=tmp_path / "d1.zarr")
    assert_same_store(tmp_path / "d1.zarr", tmp_path / "d4.zarr")
    assert store_status(tmp_path / "d4.zarr").n_blocks == 8


def test_devices_argument_is_checked():
    with pytest.raises(ValueError, match="devices = 9 must be from 1 to the 1 local"):
        tj.sweep({"ea_m": EA}, quiet=True, devices=9)
    with pytest.raises(ValueError, match="devices must be"):
        tj.sweep({"ea_m": EA}, quiet=True, devices=[])


# --------------------------------------------------------------------------- store


@pytest.mark.parametrize(
    "order, quantities, chunk",
    [
        (("ea_m", "lam", "rho_cds_m"), None, 1000),  # every quantity, 8 blocks
        (("lam", "rho_cds_m"), QUICK, 100),  # λ first, edge blocks on both sides
        (("rho_cds_m", "ea_m"), QUICK, 20),  # no λ axis: λ fixed
        (("lam",), QUICK, 16),
    ],
)
@pytest.mark.slow
def test_store_equals_the_in_memory_sweep(tmp_path, order, quantities, chunk):
    axes = {n: AXES[n] for n in order}
    memory = tj.sweep(axes, quantities=quantities, quiet=True)
    lazy = tj.sweep(axes, quantities=quantities, quiet=True, chunk_size=chunk, store=tmp_path / "s.zarr")
    status = store_status(tmp_path / "s.zarr")
    assert status.complete and status.n_blocks > 1 and status.points_done == memory.valid.size
    assert status.valid == int(memory.valid.sum())
    # Lazily opened: nothing read until asked.
    assert not isinstance(lazy.valid.variable._data, np.ndarray)
    assert_same_data(memory, lazy.load())
    for name in memory.coords:
        assert lazy[name].attrs == memory[name].attrs
    for name in memory.data_vars:
        assert lazy[name].attrs == memory[name].attrs
    for key, value in memory.attrs.items():
        assert lazy.attrs[key] == value
    assert json.loads(lazy.attrs["tetherjax_spec"])["dims"] == list(order)
    # A second run finds every block done and computes nothing.
    again = tj.sweep(axes, quantities=quantities, quiet=True, store=tmp_path / "s.zarr")
    assert_same_data(memory, again.load())


def test_block_shape():
    assert block_shape((100, 40, 10), 10**9) == (100, 40, 10)
    assert block_shape((100, 40, 10), 4000) == (13, 20, 10)  # 40000 -> 20000 -> ... -> 2600
    for sizes, target in [((1000, 1000, 1000), 1 << 22), ((7, 3), 1), ((5,), 2), ((300, 1, 64), 999)]:
        b = block_shape(sizes, target)
        assert all(1 <= x <= n for x, n in zip(b, sizes))
        assert np.prod(b) <= max(target, 1) or max(b) == 1


def test_half_written_block_is_computed_again(tmp_path, monkeypatch):
    # Die (an exception here; SIGKILL below) after block 3's data are written but
    # before its marker; scribble over one of its chunk files as a torn write
    # would.  The resumed store must equal an uninterrupted one.
    reference = tmp_path / "ref.zarr"
    tj.sweep(AXES, quantities=QUICK, quiet=True, chunk_size=1000, store=reference)
    original = store_module._mark_done
    calls = []

    def crash_on_fourth(path, index, counts):
        calls.append(index)
        if len(calls) == 4:
            raise KeyboardInterrupt("killed")
        original(path, index, counts)

    monkeypatch.setattr(store_module, "_mark_done", crash_on_fourth)
    crashed = tmp_path / "crashed.zarr"
    with pytest.raises(KeyboardInterrupt):
        tj.sweep(AXES, quantities=QUICK, quiet=True, chunk_size=1000, store=crashed)
    monkeypatch.setattr(store_module, "_mark_done", original)
    status = store_status(crashed)
    assert status.n_done == 3 and not status.complete
    torn = calls[3]
    assert torn not in {int(f) for f in os.listdir(crashed / ".tetherjax/done")}
    counts = [-(-n // b) for n, b in zip((EA.size, LAM.size, RHO.size), json.loads(
        json.dumps(xr.open_zarr(crashed).attrs["tetherjax_block_shape"])))]
    key = ".".join(str(int(i)) for i in np.unravel_index(torn, counts))
    chunk_file = crashed / "stable" / key
    assert chunk_file.is_file()  # its data were written...
    chunk_file.write_bytes(b"torn")  # ...and torn
    tj.sweep(AXES, quantities=QUICK, quiet=True, chunk_size=1000, store=crashed)
    assert_same_store(reference, crashed)


def test_another_sweep_is_refused(tmp_path, capsys):
    path = tmp_path / "s.zarr"
    tj.sweep({"lam": LAM[1:], "ea_m": EA}, quantities=["stable"], quiet=True, store=path)
    before = sorted(p.name for p in path.rglob("*"))
    with pytest.raises(StoreMismatchError, match=r"axis ea_m: store has 13 values .* this sweep 12 values"):
        tj.sweep({"lam": LAM[1:], "ea_m": EA[:12]}, quantities=["stable"], quiet=True, store=path)
    with pytest.raises(StoreMismatchError, match="fixed: store has"):
        tj.sweep({"lam": LAM[1:], "ea_m": EA}, {"l0": 5e4}, quantities=["stable"], quiet=True, store=path)
    with pytest.raises(StoreMismatchError, match="quantities"):
        tj.sweep({"lam": LAM[1:], "ea_m": EA}, quantities=["stable", "X"], quiet=True, store=path)
    with pytest.raises(StoreMismatchError, match="dims"):
        tj.sweep({"ea_m": EA, "lam": LAM[1:]}, quantities=["stable"], quiet=True, store=path)
    assert sorted(p.name for p in path.rglob("*")) == before  # nothing written
    (tmp_path / "other").mkdir()
    with pytest.raises(StoreMismatchError, match="is not a tetherjax sweep store"):
        tj.sweep({"lam": LAM[1:]}, quiet=True, store=tmp_path / "other")
    # Through the CLI: one line, exit status 2.
    toml = tmp_path / "a.toml"
    toml.write_text('name = "a"\nquantities = ["stable"]\n[axes.lam]\nvalues = [1e-5, 2e-5]\n')
    assert main(["sweep", str(toml), "--store", str(path), "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "holds another sweep" in err and "refusing to mix" in err and err.count("\n") == 1


def test_resume_with_another_chunk_size_keeps_the_store_blocks(tmp_path, monkeypatch):
    reference = tmp_path / "ref.zarr"
    tj.sweep(AXES, quantities=QUICK, quiet=True, chunk_size=1000, store=reference)
    original = store_module._mark_done
    count = []

    def stop_after_two(path, index, counts):
        if len(count) == 2:
            raise KeyboardInterrupt
        count.append(index)
        original(path, index, counts)

    monkeypatch.setattr(store_module, "_mark_done", stop_after_two)
    with pytest.raises(KeyboardInterrupt):
        tj.sweep(AXES, quantities=QUICK, quiet=True, chunk_size=1000, store=tmp_path / "s.zarr")
    monkeypatch.setattr(store_module, "_mark_done", original)
    tj.sweep(AXES, quantities=QUICK, quiet=True, chunk_size=50, store=tmp_path / "s.zarr")
    assert_same_store(reference, tmp_path / "s.zarr")


def test_processes_split_the_blocks_by_index(tmp_path, monkeypatch):
    # Two "processes" of a multi-host run, one after the other on one shared store:
    # each computes the blocks whose index modulo 2 is its own; together they
    # make the single-process store.  (Real multi-host runs cannot be tested here.)
    reference = tmp_path / "ref.zarr"
    tj.sweep(AXES, quantities=QUICK, quiet=True, chunk_size=1000, store=reference)
    shared = tmp_path / "shared.zarr"
    for rank in (1, 0):  # process 1 first: it must wait for process 0 to create it
        monkeypatch.setattr(sharding_module, "process_info", lambda rank=rank: (rank, 2))
        if rank == 1:
            monkeypatch.setattr(store_module, "WAIT_FOR_STORE_S", 0.0)
            with pytest.raises(ValueError, match="process 0 creates the store"):
                tj.sweep(AXES, quantities=QUICK, quiet=True, chunk_size=1000, store=shared)
            continue
        tj.sweep(AXES, quantities=QUICK, quiet=True, chunk_size=1000, store=shared)
        done = {int(f) for f in os.listdir(shared / ".tetherjax/done")}
        assert done == {0, 2, 4, 6}
        with pytest.raises(ValueError, match="needs store=PATH.zarr"):
            tj.sweep(AXES, quantities=QUICK, quiet=True)
    monkeypatch.setattr(sharding_module, "process_info", lambda: (1, 2))
    tj.sweep(AXES, quantities=QUICK, quiet=True, chunk_size=1000, store=shared)
    monkeypatch.setattr(sharding_module, "process_info", lambda: (0, 1))
    assert_same_store(reference, shared)


# --------------------------------------------------------------------------- killed


KILL_TOML = """
name = "killme"
quantities = ["stable", "lambda_crit", "X"]
[axes.lam]
start = 1e-7
stop = 1e-3
num = 70
spacing = "log"
[axes.ea_m]
start = 0.3
stop = 200.0
num = 40
spacing = "log"
[axes.rho_cds_m]
values = [1e-11, 1e-9, 4e-9, 2e-8]
"""


@pytest.mark.slow
def test_a_killed_sweep_resumes_to_the_uninterrupted_store(tmp_path):
    # The real command in a child process, slowed to 0.3 s per block (the marker
    # function sleeps first) so that SIGKILL lands part-way; then the same command
    # again, which must finish to exactly the store of an uninterrupted run.
    toml = tmp_path / "killme.toml"
    toml.write_text(KILL_TOML)
    args = ["sweep", str(toml), "--store", str(tmp_path / "k.zarr"), "-o", str(tmp_path), "--chunk-size", "400"]
    slow = textwrap.dedent(
        f"""
        import sys, time
        import tetherjax._sweep.store as s
        mark = s._mark_done
        def slow(*a):
            time.sleep(0.3)
            mark(*a)
        s._mark_done = slow
        from tetherjax._cli.main import main
        sys.exit(main({args!r}))
        """
    )
    env = dict(ENV, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    child = subprocess.Popen([sys.executable, "-c", slow], env=env, stderr=subprocess.PIPE)
    done_dir = tmp_path / "k.zarr" / ".tetherjax" / "done"
    deadline = time.monotonic() + 200
    try:
        while time.monotonic() < deadline:
            if done_dir.is_dir() and sum(f.isdigit() for f in os.listdir(done_dir)) >= 3:
                break
            assert child.poll() is None, child.stderr.read().decode()
            time.sleep(0.05)
        child.send_signal(signal.SIGKILL)
    finally:
        child.wait()
    assert child.returncode == -signal.SIGKILL
    status = store_status(tmp_path / "k.zarr")
    assert 3 <= status.n_done < status.n_blocks, status
    # The same command again (2 devices), and an uninterrupted run (1 device, here).
    resumed = subprocess.run(
        [sys.executable, "-m", "tetherjax", *args], env=env, capture_output=True, text=True, timeout=300
    )
    assert resumed.returncode == 0, resumed.stderr
    assert f"{status.n_blocks} of {status.n_blocks} blocks done, complete" in resumed.stdout
    assert "on 2 devices" in resumed.stdout
    assert "points computed by this run" in resumed.stdout
    assert (tmp_path / "killme.png").exists() and not (tmp_path / "killme.nc").exists()
    with pytest.MonkeyPatch.context() as mp:  # the child ran with the default tile sizes
        mp.setattr(sweep_module, "TILE_POINTS", 1 << 15)
        mp.setattr(sweep_module, "MAX_LAM_TILE", 4096)
        assert main(["sweep", str(toml), "--store", str(tmp_path / "ref.zarr"), "-o", str(tmp_path / "r"), "--chunk-size", "400", "--quiet"]) == 0
    assert_same_store(tmp_path / "ref.zarr", tmp_path / "k.zarr")


# --------------------------------------------------------------------------- dry run


def test_dry_run_sizes_the_sweep_without_computing_it(tmp_path, capsys):
    plan = dry_run(AXES, quantities=QUICK, chunk_size=1000, store=tmp_path / "s.zarr")
    assert plan.n_points == EA.size * LAM.size * RHO.size and plan.n_chunks == 8
    assert plan.n_devices == 1 and plan.n_processes == 1 and plan.blocks_done == 0
    assert plan.result_bytes == 2 * plan.n_points + 16 * EA.size * RHO.size
    assert plan.seconds is not None and plan.seconds > 0 and plan.probe_points_per_s > 0
    assert not (tmp_path / "s.zarr").exists()
    memory = dry_run(AXES, chunk_size=1000, probe=False)
    assert memory.seconds is None and memory.store is None
    assert memory.working_bytes > memory.result_bytes
    toml = tmp_path / "d.toml"
    toml.write_text(KILL_TOML)
    assert main(["sweep", str(toml), "--dry-run", "--store", str(tmp_path / "d.zarr")]) == 0
    out = capsys.readouterr().out
    assert "grid: 11,200 points (lam 70 × ea_m 40 × rho_cds_m 4)" in out
    assert "devices: 1 per process" in out and "memory: about" in out and "time: about" in out
    assert not (tmp_path / "d.zarr").exists() and not (tmp_path / "killme.png").exists()


@pytest.mark.slow
def test_two_real_processes_of_a_distributed_run_fill_one_store(tmp_path):
    # Two processes joined by jax.distributed (a coordinator on localhost, one CPU
    # device each) run the same command into one store: each computes the blocks
    # it owns, and together they make the single-process store.  This is a
    # multi-process run on one machine; several hosts cannot be tested here.
    import socket

    toml = tmp_path / "mh.toml"
    toml.write_text(KILL_TOML.replace('"killme"', '"mh"'))
    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    children = []
    for rank in (0, 1):
        env = dict(ENV, JAX_COORDINATOR_ADDRESS=f"localhost:{port}", JAX_NUM_PROCESSES="2",
                   JAX_PROCESS_ID=str(rank), XLA_FLAGS="--xla_force_host_platform_device_count=1")
        args = ["sweep", str(toml), "--distributed", "--store", str(tmp_path / "mh.zarr"),
                "--chunk-size", "2000", "-o", str(tmp_path / f"out{rank}")]
        children.append(subprocess.Popen([sys.executable, "-m", "tetherjax", *args], env=env,
                                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    outputs = [c.communicate(timeout=300) for c in children]
    for c, (out, err) in zip(children, outputs):
        assert c.returncode == 0, err
    status = store_status(tmp_path / "mh.zarr")
    assert status.complete and status.n_blocks >= 4
    per_process = [int(out.split("; ")[-1].split(" points")[0].replace(",", "")) for out, _ in outputs]
    assert sum(per_process) == status.n_points and min(per_process) > 0  # each did its share
    with pytest.MonkeyPatch.context() as mp:  # the children used the default tile sizes
        mp.setattr(sweep_module, "TILE_POINTS", 1 << 15)
        mp.setattr(sweep_module, "MAX_LAM_TILE", 4096)
        assert main(["sweep", str(toml), "--store", str(tmp_path / "ref.zarr"), "-o", str(tmp_path), "--chunk-size", "2000", "--quiet"]) == 0
    assert_same_store(tmp_path / "ref.zarr", tmp_path / "mh.zarr")
