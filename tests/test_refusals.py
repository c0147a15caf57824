"""Issue 11, items 2, 3 and 5: atomic outputs (a full disk leaves nothing at the final
name), early and clean refusals (exit 2, one line, before any computing), one
spelling of the output option, help for every option, honest verdicts."""

import argparse
import errno
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import tetherjax as tj
import tetherjax._sweep.file as file_module
from tetherjax._cli.main import build_parser, main
from tetherjax._output.atomic import atomic_output

SMALL = """name = "small"
quantities = ["stable"]
[axes.lam]
start = 1e-5
stop = 1e-4
num = 4
"""


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def one_line_error(capsys, *fragments: str) -> str:
    captured = capsys.readouterr()
    err = captured.err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for f in fragments:
        assert f in err, (f, err)
    return err


# --------------------------------------------------------------------------- item 2


def test_atomic_output_leaves_nothing_at_the_final_name_on_failure(tmp_path):
    target = tmp_path / "x.nc"
    with pytest.raises(OSError, match="could not write .*x.nc.*nothing was written there"):
        with atomic_output(target) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("NetCDF: HDF error")
    assert not target.exists() and not list(tmp_path.iterdir())
    target.write_bytes(b"old")
    with pytest.raises(OSError):
        with atomic_output(target) as tmp:
            tmp.write_bytes(b"new, half")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert target.read_bytes() == b"old"  # the previous file is untouched


def test_a_full_disk_while_writing_netcdf_is_one_line_and_no_file(tmp_path, monkeypatch, capsys):
    import xarray as xr

    def full_disk(self, path, *args, **kwargs):
        Path(path).write_bytes(b"CDF half-written")  # what the HDF library leaves behind
        raise RuntimeError("NetCDF: HDF error")

    monkeypatch.setattr(xr.Dataset, "to_netcdf", full_disk)
    toml = write(tmp_path, SMALL)
    out = tmp_path / "out"
    assert main(["sweep", str(toml), "-o", str(out), "--quiet"]) == 2
    one_line_error(capsys, "could not write", "small.nc", "NetCDF: HDF error")
    assert not (out / "small.nc").exists()
    assert not [p for p in out.iterdir() if p.name.endswith(".nc")]


def test_a_failing_png_write_leaves_no_png(tmp_path, monkeypatch, capsys):
    from matplotlib.figure import Figure

    def enospc(self, fname, *args, **kwargs):
        Path(fname).write_bytes(b"\x89PNG half")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", enospc)
    toml = write(tmp_path, SMALL)
    out = tmp_path / "out"
    assert main(["sweep", str(toml), "-o", str(out), "--quiet"]) == 2
    one_line_error(capsys, "could not write", "small.png", "No space left on device")
    assert not list(out.glob("*.png")) and not list(out.glob(".*"))


# --------------------------------------------------------------------------- item 3


def _no_compute(monkeypatch):
    """Make any sweep computation fail loudly: refusals must come before it."""
    import tetherjax._sweep.engine as engine

    def boom(*args, **kwargs):
        raise AssertionError("computed before refusing")

    monkeypatch.setattr(engine, "sweep", boom)


def test_destinations_are_checked_before_computing(tmp_path, monkeypatch, capsys):
    _no_compute(monkeypatch)
    toml = write(tmp_path, SMALL)
    a_file = tmp_path / "file"
    a_file.write_text("x")
    assert main(["sweep", str(toml), "-o", str(a_file)]) == 2
    one_line_error(capsys, "-o/--output", "exists and is not a folder")
    assert main(["sweep", str(toml), "-o", str(a_file / "sub")]) == 2
    one_line_error(capsys, "is not a folder")
    (tmp_path / "out" / "small.nc").mkdir(parents=True)
    assert main(["sweep", str(toml), "-o", str(tmp_path / "out")]) == 2
    one_line_error(capsys, "small.nc exists and is not a file")
    assert main(["sweep", str(toml), "--store", str(a_file), "-o", str(tmp_path / "o2")]) == 2
    one_line_error(capsys, "--store", "exists and is not a folder")
    assert main(["paper", "-o", str(a_file)]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "exists and is not a folder" in captured.err  # no table first


@pytest.mark.parametrize("num", [10**15, 9223372036854775807])
def test_grids_that_cannot_be_built_are_refused_at_once(tmp_path, capsys, num):
    toml = write(tmp_path, SMALL.replace("num = 4", f"num = {num}"))
    start = time.perf_counter()
    assert main(["sweep", str(toml), "-o", str(tmp_path), "--dry-run"]) == 2
    one_line_error(capsys, "axes.lam.num", "at most 100,000,000 values")
    assert time.perf_counter() - start < 5


def test_an_in_memory_grid_too_large_for_memory_gets_the_store_hint(tmp_path, monkeypatch, capsys):
    _no_compute(monkeypatch)
    monkeypatch.setattr(file_module, "available_memory", lambda: 100 << 20)  # 100 MiB
    text = SMALL.replace("num = 4", "num = 3000") + "[axes.ea_m]\nstart = 1.0\nstop = 100.0\nnum = 3000\n"
    toml = write(tmp_path, text)
    assert main(["sweep", str(toml), "-o", str(tmp_path / "o")]) == 2
    one_line_error(capsys, "needs about", "GiB of memory", "--store PATH.zarr")
    big = SMALL.replace("num = 4", "num = 100000000") + "".join(
        f"[axes.{f}]\nstart = 1.0\nstop = 2.0\nnum = 100000\n" for f in ("ea_m", "l0")
    )
    assert main(["sweep", str(write(tmp_path, big, "b.toml")), "--dry-run"]) == 2
    one_line_error(capsys, "more than the 10,000,000,000,000")


def test_deep_toml_and_non_utf8_files_are_named(tmp_path, capsys):
    deep = write(tmp_path, 'name = "d"\nx = ' + "[" * 100000 + "]" * 100000 + "\n", "deep.toml")
    assert main(["sweep", str(deep), "-o", str(tmp_path)]) == 2
    one_line_error(capsys, "deep.toml", "nested too deeply")
    latin = tmp_path / "latin.toml"
    latin.write_bytes('name = "caf\xe9"\n'.encode("latin-1"))
    assert main(["sweep", str(latin), "-o", str(tmp_path)]) == 2
    one_line_error(capsys, "latin.toml", "not a UTF-8 text file")


def test_one_rule_for_negative_axes_and_fixed_values(tmp_path, capsys):
    for table in ("[axes.ea_m]\nvalues = [-20.0, 10.0]\n", "[axes.ea_m]\nstart = -20.0\nstop = 10.0\nnum = 3\n"):
        toml = write(tmp_path, SMALL + table)
        assert main(["sweep", str(toml), "-o", str(tmp_path), "--dry-run"]) == 2
        one_line_error(capsys, "axes.ea_m", "-20.0 N/kg is outside the allowed range (0, inf) N/kg")
    toml = write(tmp_path, SMALL + "[fixed]\nea_m = -20.0\n")
    assert main(["sweep", str(toml), "-o", str(tmp_path), "--dry-run"]) == 2
    one_line_error(capsys, "fixed.ea_m", "-20.0 N/kg is outside the allowed range (0, inf) N/kg")


def test_a_sweep_file_without_any_steady_state_is_refused_and_such_a_map_says_so(tmp_path, capsys):
    """A grid on which no point can have a steady state is a mistake in the file: it
    is refused before anything runs (issue 25); a map of one, from Python, says why
    it is all grey."""
    toml = write(tmp_path, SMALL + "[fixed]\nea_m = 0.1\n")  # below 3 ω² l0: nowhere valid
    assert main(["sweep", str(toml), "-o", str(tmp_path / "o")]) == 2
    one_line_error(capsys, "fixed.ea_m: ea_m = 0.1 N/kg is not above 3 ω² l0",
                   "no point of the sweep has a steady state")
    assert not (tmp_path / "o").exists()
    ds = tj.sweep({"lam": np.geomspace(1e-5, 1e-4, 4)}, {"ea_m": 0.1}, ["stable"], quiet=True)
    fig = tj.plot_map(ds, "lam", None, "stable")
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert any("no steady state anywhere" in t for t in texts)


def test_replacing_an_existing_output_is_said(tmp_path, capsys):
    toml = write(tmp_path, SMALL)
    out = tmp_path / "o"
    assert main(["sweep", str(toml), "-o", str(out)]) == 0
    assert "replaced" not in capsys.readouterr().out
    assert main(["sweep", str(toml), "--output", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"replaced the previous {out / 'small.png'}, {out / 'small.nc'}" in text
    assert "computed in" in text and "written in" in text


# --------------------------------------------------------------------------- item 5


def _options(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from ((name, a) for a in sub._actions)


def test_every_option_has_help_and_output_is_spelled_one_way():
    parser = build_parser()
    outputs = {}
    for command, action in _options(parser):
        if action.help == argparse.SUPPRESS or isinstance(action, argparse._HelpAction):
            continue
        assert action.help, (command, action.option_strings or action.dest)
        if "-o" in action.option_strings:
            outputs[command] = tuple(action.option_strings)
    assert set(outputs) == {"paper", "sweep", "simulate", "criticality", "risk", "continue"}
    assert set(outputs.values()) == {("-o", "--output")}
    # the old spellings still work, hidden
    args = parser.parse_args(["sweep", "f.toml", "--out-dir", "d"])
    assert args.out_dir == "d"
    assert parser.parse_args(["paper", "--out", "d"]).out == "d"


def test_boundary_samples_above_the_limit_are_refused_at_once(capsys):
    start = time.perf_counter()
    assert main(["boundary", "--solve-for", "ea_m", "--lo", "1", "--hi", "1e4",
                 "--samples", "100000000"]) == 2
    one_line_error(capsys, "--samples = 100,000,000", "limit of 1,000,000")
    assert time.perf_counter() - start < 2


@pytest.mark.slow
def test_progress_bars_only_on_a_terminal(tmp_path):
    """A sweep with stderr redirected writes no bar frames; under a pseudo-terminal it
    shows one (and it stays on screen)."""
    import pty

    toml = write(tmp_path, SMALL.replace("num = 4", "num = 2000") + "[axes.ea_m]\nstart = 1.0\nstop = 100.0\nnum = 40\n")
    env = dict(os.environ, TETHERJAX_CACHE_DIR="off", JAX_PLATFORMS="cpu")
    code = "import sys; from tetherjax._cli.main import main; sys.exit(main(sys.argv[1:]))\n"
    args = [sys.executable, "-c", code, "sweep", str(toml), "-o", str(tmp_path / "o"), "--chunk-size", "4096"]
    piped = subprocess.run(args, env=env, capture_output=True, text=True, timeout=300)
    assert piped.returncode == 0 and "pt/s" not in piped.stderr and "\r" not in piped.stderr
    import fcntl
    import struct
    import termios

    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # 100 columns
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=follower)
    os.close(follower)
    chunks = []
    while True:
        try:
            data = os.read(leader, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=300)
    os.close(leader)
    shown = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0 and "pt" in shown and "sweep" in shown, shown


@pytest.mark.slow
def test_simulate_verdicts_on_empty_and_partial_runs_say_so(tmp_path, capsys):
    """Issue 11: `--offset 0 0 0 0` (nothing moves) and `--amplitude 1e9` (max steps
    at 0.06 orbit) no longer claim "stays within 10 % of the linear one" over the
    run; with stderr not a terminal no progress frames are written."""
    base = ["simulate", "--orbits", "0.2", "--no-check", "-o", str(tmp_path)]
    assert main(base + ["--offset", "0", "0", "0", "0"]) == 0
    captured = capsys.readouterr()
    assert "starts at the steady state" in captured.out
    assert "stays within 10 % of the linear one over the run" not in captured.out
    assert "it/s" not in captured.err and "\r" not in captured.err
    assert main(base + ["--amplitude", "1e9"]) == 0
    out = capsys.readouterr().out
    assert "max_steps_reached" in out and "stopped early: no verdict" in out
    assert "over the run" not in out
