"""Issue 11, item 1: stores verify, never trust.  Deleted, damaged or edited blocks
are found (tj.verify_store, `tetherjax verify`) and computed again on resume, to the
store an uninterrupted run writes; stray and unparseable markers are named; two
writers never corrupt a store; a lock of a dead process does not block; folders
tetherjax did not make are never removed; SIGTERM is handled like Ctrl-C."""

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import tetherjax as tj
import tetherjax._sweep.grid as sweep_module
from tetherjax._cli.main import main
from tetherjax._sweep.lock import lock_path, store_lock

LAM = np.concatenate([[-1e-5], np.geomspace(1e-7, 1e-3, 69)])
EA = np.geomspace(0.3, 200.0, 13)
RHO = np.geomspace(1e-11, 2e-8, 6)
AXES = {"ea_m": EA, "lam": LAM, "rho_cds_m": RHO}
QUICK = ["stable", "lambda_crit", "X"]
ENV = dict(os.environ, TETHERJAX_CACHE_DIR="off", JAX_PLATFORMS="cpu")
TOML = """name = "s"
quantities = ["stable", "lambda_crit", "X"]
[axes.ea_m]
start = 0.3
stop = 200.0
num = 13
spacing = "log"
[axes.lam]
start = 1e-7
stop = 1e-3
num = 70
spacing = "log"
[axes.rho_cds_m]
start = 1e-11
stop = 2e-8
num = 6
spacing = "log"
"""


@pytest.fixture(scope="module", autouse=True)
def small_tiles():
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sweep_module, "TILE_POINTS", 64 * 64)
        mp.setattr(sweep_module, "MAX_LAM_TILE", 64)
        yield


@pytest.fixture(scope="module")
def reference(tmp_path_factory, small_tiles):
    path = tmp_path_factory.mktemp("ref") / "ref.zarr"
    tj.sweep(AXES, quantities=QUICK, quiet=True, chunk_size=1000, store=path)
    return path


def files(store: Path) -> dict[str, bytes]:
    """Every file of a store, by its relative path (the whole store, byte for byte)."""
    return {
        str(p.relative_to(store)): p.read_bytes() for p in sorted(store.rglob("*")) if p.is_file()
    }


def copy(reference: Path, tmp_path: Path) -> Path:
    path = tmp_path / "s.zarr"
    shutil.copytree(reference, path)
    return path


def resume(path: Path) -> None:
    tj.sweep(AXES, quantities=QUICK, quiet=True, chunk_size=1000, store=path)


def some_chunk(store: Path, variable: str) -> Path:
    return next(p for p in sorted((store / variable).iterdir()) if not p.name.startswith("."))


@pytest.mark.parametrize("variable", ["stable", "valid", "X", "lambda_crit"])
@pytest.mark.parametrize("damage", ["delete", "garbage", "truncate"])
def test_damaged_chunks_are_found_and_computed_again(reference, tmp_path, variable, damage, capsys):
    path = copy(reference, tmp_path)
    chunk = some_chunk(path, variable)
    if damage == "delete":
        chunk.unlink()
    elif damage == "garbage":
        chunk.write_bytes(os.urandom(chunk.stat().st_size))
    else:
        chunk.write_bytes(chunk.read_bytes()[:-3])
    result = tj.verify_store(path)
    assert not result.ok and len(result.bad) == 1
    (why,) = result.bad.values()
    key = f"{variable}/{chunk.name}"
    assert key in why and ("missing" if damage == "delete" else "damaged") in why
    assert main(["verify", str(path)]) == 1
    assert f"bad block" in capsys.readouterr().out
    resume(path)
    assert files(path) == files(reference)
    assert tj.verify_store(path).ok and tj.verify_store(path).complete
    assert main(["verify", str(path)]) == 0


def test_edited_and_unparseable_markers_are_named(reference, tmp_path, capsys):
    path = copy(reference, tmp_path)
    done = path / ".tetherjax" / "done"
    edited = json.loads((done / "0").read_text())
    edited["valid"] = edited["points"] * 2 + 1  # "steady state at 268.4 %"
    (done / "0").write_text(json.dumps(edited))
    (done / "1").write_text("{not json")
    result = tj.verify_store(path)
    assert set(result.bad) == {0, 1}
    assert "edited" in result.bad[0]
    assert str(done / "1") in result.bad[1] and "cannot be parsed" in result.bad[1]
    status = tj.store_status(path)  # edited or unparseable markers do not count, no crash
    assert status.n_done == status.n_blocks - 2
    resume(path)
    assert files(path) == files(reference)


def test_stray_markers_are_ignored_and_reported(reference, tmp_path, capsys):
    path = copy(reference, tmp_path)
    n = tj.store_status(path).n_blocks
    (path / ".tetherjax" / "done" / "999").write_text("{}")
    (path / ".tetherjax" / "done" / "notes.txt").write_text("hello")
    status = tj.store_status(path)
    assert (status.n_done, status.complete) == (n, True)  # not "9 of 8 blocks done"
    result = tj.verify_store(path)
    assert result.ok and result.complete and set(result.stray) == {"999", "notes.txt"}
    assert "does not exist" in result.stray["999"]
    assert main(["verify", str(path)]) == 0
    assert "ignored" in capsys.readouterr().out


def test_mismatch_messages_show_full_precision(reference, tmp_path):
    path = copy(reference, tmp_path)
    ea = EA.copy()
    ea[-1] = 200.00000001
    with pytest.raises(tj.StoreMismatchError, match=r"200\.0, this sweep 13 values 0\.3 \.\. 200\.00000001"):
        tj.sweep({"ea_m": ea, "lam": LAM, "rho_cds_m": RHO}, quantities=QUICK, quiet=True, store=path)


def test_an_unrelated_creating_folder_is_never_removed(tmp_path):
    mine = tmp_path / "s.zarr.creating"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    tj.sweep({"lam": LAM[1:4]}, quantities=["stable"], quiet=True, store=tmp_path / "s.zarr")
    assert (mine / "thesis.tex").read_text() == "precious"
    assert not list(tmp_path.glob(".s.zarr.creating-*"))  # no temporary folder left


def test_a_lock_waits_for_its_holder_and_a_dead_holder_does_not_block(tmp_path, capsys):
    path = tmp_path / "s.zarr"
    # A lock file left by a killed process (no flock held): taken over at once.
    lock_path(path).write_text("pid 999999999 on nowhere\n")
    tj.sweep({"lam": LAM[1:4]}, quantities=["stable"], quiet=True, store=path)
    assert not lock_path(path).exists()
    # A live holder: the sweep waits, says so, then resumes the finished store.
    path2 = tmp_path / "t.zarr"
    release = threading.Event()

    def hold():
        with store_lock(path2, quiet=True):
            release.wait(5)

    holder = threading.Thread(target=hold)
    holder.start()
    time.sleep(0.3)
    timer = threading.Timer(1.0, release.set)
    timer.start()
    start = time.monotonic()
    tj.sweep({"lam": LAM[1:4]}, quantities=["stable"], store=path2, quiet=False)
    assert time.monotonic() - start >= 0.6
    holder.join()
    assert "is being written by pid" in capsys.readouterr().err


def _cli(args, **kwargs):
    code = (
        "import sys, tetherjax._sweep.grid as m; m.TILE_POINTS = 64 * 64; m.MAX_LAM_TILE = 64\n"
        "from tetherjax._cli.main import main; sys.exit(main())\n"
    )
    return subprocess.Popen(
        [sys.executable, "-c", code, *args], env=ENV, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, **kwargs,
    )


@pytest.mark.slow
def test_two_writers_starting_one_store_never_corrupt_it(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text(TOML)
    store = tmp_path / "s.zarr"
    args = ["sweep", str(toml), "--store", str(store), "--chunk-size", "1000", "--quiet",
            "-o", str(tmp_path / "out")]
    procs = [_cli(args) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    result = tj.verify_store(store)
    assert result.ok and result.complete
    expected = tj.sweep(tj.load_sweep_file(toml).axes, quantities=QUICK, quiet=True)
    with xr.open_zarr(store) as a:
        for q in QUICK + ["valid"]:
            np.testing.assert_array_equal(a[q].values, expected[q].values)


@pytest.mark.slow
def test_sigterm_is_handled_like_ctrl_c_and_resumes(tmp_path):
    toml = tmp_path / "s.toml"
    toml.write_text(TOML.replace("num = 70", "num = 700"))
    store = tmp_path / "s.zarr"
    args = ["sweep", str(toml), "--store", str(store), "--chunk-size", "300",
            "-o", str(tmp_path / "out")]
    proc = _cli(args)
    deadline = time.monotonic() + 120
    done = store / ".tetherjax" / "done"
    while time.monotonic() < deadline and not (done.is_dir() and any(done.iterdir())):
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:  # pragma: no cover - finished before the signal
        pytest.skip("the sweep finished before SIGTERM arrived")
    assert proc.returncode == 143, err
    lines = [line for line in err.splitlines() if line.strip() and "\r" not in line]
    assert lines[-1] == "tetherjax sweep: terminated (SIGTERM); run the same command again to resume the store"
    assert "Task was destroyed" not in err and "Traceback" not in err
    assert not tj.store_status(store).complete and tj.verify_store(store).ok
    proc = _cli(args + ["--quiet"])
    proc.communicate(timeout=300)
    assert proc.returncode == 0
    assert tj.verify_store(store).complete
