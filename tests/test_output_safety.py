"""Issue 27, items 1, 2 and 11, and issue 25, item 3: nothing outside the output is
ever written.  The store's lock never writes through a planted link and is the same
for every spelling of the store's path; temporaries are new files (never a planted
name); a final name that is a link is replaced itself, its target untouched; a full
disk names the store, the space free and that rerunning resumes; a name too long
for the file system is refused before anything is computed; Ctrl-C or SIGTERM
during the NetCDF write stops at once (exit 130 / 143), leaving neither the
temporary nor a half-written file."""

import errno
import os
import signal
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import numpy as np
import pytest

import tetherjax as tj
import tetherjax._sweep.store as store_module
from tetherjax._cli.main import main
from tetherjax._output.atomic import (
    OutputError,
    WriteError,
    atomic_output,
    check_output_names,
    replace_atomically,
)
from tetherjax._sweep.lock import LockError, lock_path, store_lock

SMALL = """name = "small"
quantities = ["stable"]
[axes.lam]
start = 1e-5
stop = 1e-4
num = 4
"""
RISK = """name = "r"
samples = 1024
[fixed]
rho_cds_m = 2e-9
ea_m = 20.0
[inputs.lam]
distribution = "lognormal"
median = 1.5e-5
gsd = 1.2
"""
LAM = np.geomspace(1e-7, 1e-3, 12)
ENV = dict(os.environ, TETHERJAX_CACHE_DIR="off", JAX_PLATFORMS="cpu")


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def one_line_error(capsys, *fragments: str) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for f in fragments:
        assert f in err, (f, err)
    return err


def _no_compute(monkeypatch):
    """Make any sweep computation fail loudly: refusals must come before it."""
    import tetherjax._sweep.engine as engine

    def boom(*args, **kwargs):
        raise AssertionError("computed before refusing")

    monkeypatch.setattr(engine, "sweep", boom)


# --------------------------------------------------------------------------- 27.1 the lock


def test_a_symlink_at_the_lock_is_refused_and_its_target_untouched(tmp_path, capsys):
    victim = tmp_path / "victim"
    victim.write_text("data\n")
    store = tmp_path / "s.zarr"
    os.symlink(victim, lock_path(store))
    toml = write(tmp_path, SMALL)
    assert main(["sweep", str(toml), "--store", str(store), "-o", str(tmp_path / "out")]) == 2
    one_line_error(capsys, "s.zarr.lock", "symbolic link", "refuses to write through it")
    assert victim.read_text() == "data\n"
    assert os.path.islink(lock_path(store)) and not store.exists()


@pytest.mark.parametrize("kind", ["folder", "hard link", "fifo"])
def test_a_lock_that_is_not_a_plain_file_is_refused(tmp_path, kind):
    store = tmp_path / "s.zarr"
    path = lock_path(store)
    victim = tmp_path / "victim"
    victim.write_text("data\n")
    if kind == "folder":
        path.mkdir()
    elif kind == "hard link":
        os.link(victim, path)
    else:
        os.mkfifo(path)
    with pytest.raises(LockError, match="its lock .*s.zarr.lock (is a folder|has 2 names|is not a plain file)"):
        with store_lock(store, quiet=True):
            pass
    assert victim.read_text() == "data\n"


def test_the_lock_is_the_same_for_every_spelling_of_the_store(tmp_path, monkeypatch):
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "linked").symlink_to(real)
    store = real / "s.zarr"
    store.mkdir()
    (tmp_path / "alias.zarr").symlink_to(store)
    monkeypatch.chdir(tmp_path)
    spellings = [store, Path("real/s.zarr"), Path("./real/../real/s.zarr"),
                 tmp_path / "linked" / "s.zarr", Path("alias.zarr")]
    assert {lock_path(s) for s in spellings} == {real / "s.zarr.lock"}
    # Two writers through different spellings serialise: the second waits.
    held, release, second = threading.Event(), threading.Event(), threading.Event()

    def hold():
        with store_lock(store, quiet=True):
            held.set()
            release.wait(30)

    def take():
        with store_lock(Path("alias.zarr"), quiet=True):
            second.set()

    a = threading.Thread(target=hold)
    a.start()
    assert held.wait(30)
    b = threading.Thread(target=take)
    b.start()
    assert not second.wait(1.0)  # the old lock (alias.zarr.lock) was taken at once
    release.set()
    a.join()
    b.join()
    assert second.is_set() and not lock_path(store).exists()


# --------------------------------------------------------------------------- 27.2 temporaries


def test_atomic_output_creates_a_new_temporary_never_a_planted_name(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("precious")
    target = tmp_path / "out" / "x.nc"
    target.parent.mkdir()
    # Links at the names temporaries used to have, and at likely new ones.
    for name in (f".x.{os.getpid()}.tmp.nc", f".x.{os.getpid()}.XXXXXXXX.tmp.nc"):
        os.symlink(victim, target.parent / name)
    with atomic_output(target) as tmp:
        assert not tmp.is_symlink() and tmp.stat().st_size == 0 and tmp.suffix == ".nc"
        tmp.write_bytes(b"new")
    assert target.read_bytes() == b"new" and victim.read_text() == "precious"


def test_a_temporary_replaced_by_a_link_while_written_is_not_renamed(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("precious")
    target = tmp_path / "x.png"
    with pytest.raises(WriteError, match="its temporary .* was replaced while it was written"):
        with atomic_output(target) as tmp:
            tmp.unlink()
            os.symlink(victim, tmp)
    assert not os.path.lexists(target) and victim.read_text() == "precious"


def test_a_final_name_that_is_a_link_is_replaced_itself(tmp_path, capsys):
    victim = tmp_path / "victim"
    victim.write_text("precious")
    out = tmp_path / "out"
    out.mkdir()
    os.symlink(victim, out / "small.nc")
    os.symlink(tmp_path / "missing" / "x.png", out / "small.png")  # a dangling link
    toml = write(tmp_path, SMALL)
    assert main(["sweep", str(toml), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "replaced the previous" in text and "small.nc" in text
    assert victim.read_text() == "precious" and not (tmp_path / "missing").exists()
    for name in ("small.nc", "small.png"):
        assert (out / name).is_file() and not (out / name).is_symlink()
    assert sorted(p.name for p in out.iterdir()) == ["small.nc", "small.png"]


def test_a_store_path_that_is_a_dangling_link_is_refused_with_one_line(tmp_path, capsys):
    os.symlink(tmp_path / "missing" / "x.zarr", tmp_path / "s.zarr")
    toml = write(tmp_path, SMALL)
    assert main(["sweep", str(toml), "--store", str(tmp_path / "s.zarr"), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "symbolic link to a missing" in err[0]
    assert not (tmp_path / "missing").exists()


def test_markers_never_write_through_a_planted_link(tmp_path, monkeypatch):
    victim = tmp_path / "victim"
    victim.write_text("precious")
    store = tmp_path / "s.zarr"
    real = store_module._mark_done

    def plant_then_mark(path, index, counts):
        # The name the marker's temporary used to have, planted just before.
        link = path / store_module.DONE / f".{index}.{os.getpid()}.tmp"
        if not os.path.lexists(link):
            os.symlink(victim, link)
        return real(path, index, counts)

    monkeypatch.setattr(store_module, "_mark_done", plant_then_mark)
    tj.sweep({"lam": LAM}, quantities=["stable"], quiet=True, store=store, chunk_size=4)
    assert victim.read_text() == "precious"
    assert tj.verify_store(store).complete


def test_replace_atomically_writes_by_descriptor_and_leaves_no_temporary(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("precious")
    target = tmp_path / "table.npz"
    os.symlink(victim, target)  # a final name that is a link: replaced itself
    replace_atomically(target, b"data")
    assert target.read_bytes() == b"data" and not target.is_symlink()
    assert victim.read_text() == "precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table.npz", "victim"]


# --------------------------------------------------------------------------- 27.11 full disk, long names


def test_a_full_disk_in_a_store_names_it_and_says_rerunning_resumes(tmp_path, monkeypatch, capsys):
    toml = write(tmp_path, SMALL.replace("num = 4", "num = 12"))
    store = tmp_path / "s.zarr"
    real, calls = store_module._mark_done, []

    def full_after_one(path, index, counts):
        calls.append(index)
        if len(calls) > 1:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, index, counts)

    monkeypatch.setattr(store_module, "_mark_done", full_after_one)
    assert main(["sweep", str(toml), "--store", str(store), "--chunk-size", "4",
                 "-o", str(tmp_path / "out"), "--quiet"]) == 2
    err = one_line_error(capsys, "could not write the store", "s.zarr", "No space left on device",
                         "bytes free", "run the same command again to resume")
    assert "[Errno" not in err
    monkeypatch.setattr(store_module, "_mark_done", real)
    assert main(["sweep", str(toml), "--store", str(store), "--chunk-size", "4",
                 "-o", str(tmp_path / "out"), "--quiet"]) == 0
    check = tj.verify_store(store)
    assert check.complete and check.n_blocks > 2  # more blocks than the one marked first
    assert not list((store / store_module.DONE).glob(".*"))  # no marker temporary left


def test_a_full_disk_while_creating_a_store_leaves_no_store(tmp_path, monkeypatch):
    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(store_module, "_fill_new_store", full)
    with pytest.raises(WriteError, match=r"the store .*s.zarr: No space left on device .*bytes free.*"
                                         "no store was made: free some space and run"):
        tj.sweep({"lam": LAM}, quantities=["stable"], quiet=True, store=tmp_path / "s.zarr")
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize("length, fragment", [(300, "is longer than the"),
                                              (244, "leaves no room for its temporary")])
def test_a_name_too_long_is_refused_before_computing(tmp_path, monkeypatch, capsys, length, fragment):
    _no_compute(monkeypatch)
    toml = write(tmp_path, SMALL.replace('"small"', '"' + "n" * length + '"'))
    for out in (tmp_path / "new", tmp_path / "out"):  # a folder to make, one that exists
        (tmp_path / "out").mkdir(exist_ok=True)
        assert main(["sweep", str(toml), "-o", str(out)]) == 2
        one_line_error(capsys, "s.toml: name:", fragment, "choose a shorter name")
        assert main(["sweep", str(toml), "--store", str(tmp_path / "s.zarr"), "-o", str(out)]) == 2
        one_line_error(capsys, fragment)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "s.toml"]
    assert not list((tmp_path / "out").iterdir())


def test_a_store_name_too_long_is_refused_before_computing(tmp_path, monkeypatch, capsys):
    _no_compute(monkeypatch)
    toml = write(tmp_path, SMALL)
    # Fits itself (250 bytes) but not its lock (PATH.lock) or its creation folder; then
    # too long itself, in a folder that exists (where looking at it raises ENAMETOOLONG).
    for length in (245, 300):
        store = tmp_path / ("s" * length + ".zarr")
        assert main(["sweep", str(toml), "--store", str(store), "-o", str(tmp_path / "out")]) == 2
        one_line_error(capsys, "--store", "is longer than the", "bytes a file name may have")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_a_model_sweep_name_too_long_is_refused_before_computing(tmp_path, monkeypatch, capsys):
    import tetherjax._sweep.model_sweep as model_sweep

    def boom(*args, **kwargs):
        raise AssertionError("computed before refusing")

    monkeypatch.setattr(model_sweep, "model_sweep", boom)
    examples = Path(__file__).resolve().parents[1] / "examples"
    monkeypatch.syspath_prepend(str(examples))
    text = (examples / "lorenz.toml").read_text().replace('name = "lorenz"', 'name = "' + "l" * 300 + '"')
    assert "l" * 300 in text
    toml = write(tmp_path, text, "lorenz.toml")
    assert main(["sweep", str(toml), "--allow-import", "-o", str(tmp_path / "out")]) == 2
    one_line_error(capsys, "lorenz.toml: name:", "is longer than the", "choose a shorter name")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lorenz.toml"]


def test_a_risk_file_name_too_long_is_refused_before_computing(tmp_path, monkeypatch, capsys):
    import tetherjax._risk.estimators as estimators

    def boom(*args, **kwargs):
        raise AssertionError("computed before refusing")

    monkeypatch.setattr(estimators, "run", boom)
    risk = write(tmp_path, RISK.replace('"r"', '"' + "r" * 250 + '"'), "r.toml")
    assert main(["risk", str(risk), "-o", str(tmp_path / "out")]) == 2
    one_line_error(capsys, "r.toml: name:", "choose a shorter name")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.toml"]


def test_check_output_names_reads_the_limit_of_the_file_system(tmp_path):
    limit = os.pathconf(tmp_path, "PC_NAME_MAX")
    check_output_names([tmp_path / ("a" * (limit - 40) + ".nc")], "x")
    with pytest.raises(OutputError, match="leaves no room"):
        check_output_names([tmp_path / ("a" * (limit - 3) + ".nc")], "x")
    with pytest.raises(OutputError, match="is longer than"):
        check_output_names([tmp_path / ("d" * (limit + 1)) / "x.nc"], "x")


# --------------------------------------------------------------------------- 25.3 Ctrl-C during the write

CHILD = textwrap.dedent("""
    import sys
    import numpy as np
    import xarray as xr
    import tetherjax._sweep.engine as engine

    def big_result(axes, *args, **kwargs):
        # A result whose NetCDF write takes seconds (incompressible values), computed
        # in no time, so that the signal lands inside the writer.
        rng = np.random.default_rng(0)
        n = 2_000_000
        data = {f"v{i}": ("point", rng.random(n)) for i in range(12)}
        return xr.Dataset(data, coords={"point": np.arange(n)}, attrs={"sweep_name": "small"})

    engine.sweep = big_result
    from tetherjax._cli.main import main
    sys.argv = ["tetherjax", "sweep", sys.argv[1], "-o", sys.argv[2]]
    sys.exit(main())
""")


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_the_netcdf_write_stops_cleanly(tmp_path, sig, code):
    toml = write(tmp_path, SMALL)
    out = tmp_path / "out"
    out.mkdir()
    p = subprocess.Popen([sys.executable, "-c", CHILD, str(toml), str(out)], env=ENV,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = 120.0
        import time

        start = time.monotonic()
        while not list(out.glob(".small.*tmp.nc")):  # the writer has started
            assert p.poll() is None, p.communicate()
            assert time.monotonic() - start < deadline, "the write never started"
            time.sleep(0.02)
        time.sleep(0.3)  # inside the NetCDF library's write
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)  # the watchdog: the old code hung here for ever
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == code, err
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and ("interrupted" in lines[0] or "terminated" in lines[0]), err
    assert list(out.iterdir()) == []  # neither the temporary nor a half-written small.nc
