"""Issue 27, items 8, 9, 10 and 13, and issue 25 item 10: one strict reader of input
files (sweep and risk files), capped reads, grids refused from their axis tables,
unplottable axes refused before computing, CLI usage errors in one line with a
suggestion, SIGTERM handled from the CLI's first statement.

Every refusal is one line naming the file, the key and the problem, exit status 2,
no traceback, nothing written."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import tetherjax as tj
import tetherjax._sweep.file as sweep_file
from tetherjax._cli.main import main
from tetherjax._files.reader import MAX_FILE_BYTES
from tetherjax._risk.file import RiskFileError, load_risk_file

SRC = Path(tj.__file__).parents[1]

RISK = """name = "r"
samples = 8192
[inputs.lam]
distribution = "uniform"
low = 1e-5
high = 2e-5
"""

SWEEP = """name = "s"
quantities = ["stable"]
[axes.lam]
start = 1e-5
stop = 1e-4
num = 4
"""

NESTED = "x = " + "[" * 5000 + "]" * 5000 + "\n"


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(SRC), MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "tetherjax._cli.main", *args], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=600)


def refused(run: subprocess.CompletedProcess, *fragments: str) -> None:
    """Exit 2, one line on stderr (no traceback) holding every fragment."""
    err = run.stderr
    assert run.returncode == 2, (run.returncode, err)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for f in fragments:
        assert f in err, (f, err)


# --------------------------------------------------------------------------- 27.8


@pytest.mark.parametrize(("line", "fragment"), [
    (NESTED, "nested too deeply"),  # was RecursionError
    ("seed = 9223372036854775808", "seed: must be an integer <= 9,223,372,036,854,775,807"),
    ('chunk_size = "abc"', "chunk_size: must be an integer, got a string ('abc')"),
    ('correlation = "abc"', "correlation: must be an array of arrays of numbers"),
    ("chunk_size = 2.5", "chunk_size: must be an integer, got float 2.5"),  # was read as 2
    ("chunk_size = 0", "chunk_size: must be an integer >= 1, got 0"),
    ("keep = true", "keep: must be an integer, got a boolean (true)"),
    ("description = {a = 1}", "description: must be a string, got a table"),
    ("kep = 3", "kep: unknown key (did you mean 'keep'?)"),
    ("correlation = [[1.0, 0.5], [0.5, 1.0]]", "correlation: is 2 × 2; need 1 × 1"),
])
def test_risk_file_values_are_checked_strictly(tmp_path, line, fragment):
    path = tmp_path / "bad.toml"
    path.write_text(line + "\n" + RISK)
    with pytest.raises(RiskFileError) as info:
        load_risk_file(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and fragment in message and "\n" not in message


def test_risk_file_not_utf8_names_the_file(tmp_path):
    path = tmp_path / "latin.toml"
    path.write_bytes("description = 'Ω'\n".encode("utf-16") + RISK.encode())
    with pytest.raises(RiskFileError, match=f"^{path}: not a UTF-8 text file"):
        load_risk_file(path)


def test_sweep_and_risk_files_share_one_reader(tmp_path, monkeypatch):
    """The same cap and the same messages for both kinds (one implementation)."""
    import tetherjax._files.reader as reader

    monkeypatch.setattr(reader, "MAX_FILE_BYTES", 64)
    for text, error, load in ((RISK, RiskFileError, load_risk_file),
                              (SWEEP, tj.SweepFileError, tj.load_sweep_file)):
        path = tmp_path / "f.toml"
        path.write_text(text + "#" * 64 + "\n")
        with pytest.raises(error, match="larger than 64 bytes"):
            load(path)


# --------------------------------------------------------------------------- 27.9


def test_a_file_over_the_cap_is_refused_unread(tmp_path):
    path = tmp_path / "big.toml"
    path.write_text(SWEEP + ("# padding\n" * (MAX_FILE_BYTES // 10 + 1)))
    with pytest.raises(tj.SweepFileError, match="larger than 1,048,576 bytes"):
        tj.load_sweep_file(path)
    with pytest.raises(RiskFileError, match="larger than 1,048,576 bytes"):
        load_risk_file(path)


@pytest.mark.parametrize("command", ["sweep", "risk"])
def test_endless_file_is_refused_in_one_line(tmp_path, command):
    """/dev/zero was read until MemoryError."""
    refused(cli(command, "/dev/zero", "-o", "out", cwd=tmp_path), "/dev/zero: larger than")
    assert not (tmp_path / "out").exists()


def test_relative_model_module_is_refused_in_one_line(tmp_path):
    (tmp_path / "rel.toml").write_text('model = ".x:y"\n[axes.a]\nvalues = [1.0]\n')
    refused(cli("sweep", "rel.toml", "-o", "out", "--allow-import", cwd=tmp_path),
            "rel.toml: model: '.x:y'", "no leading '.'")  # was TypeError
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- 27.10


def test_huge_grid_is_refused_before_any_axis_is_built(tmp_path, monkeypatch):
    """Three axes of 10^8 values took 2.4 GB to build before the size check."""
    text = "".join(f"[axes.{n}]\nstart = {a}\nstop = {b}\nnum = 100000000\n"
                   for n, a, b in (("lam", 1e-6, 1e-3), ("ea_m", 1.0, 100.0),
                                   ("rho_cds_m", 1e-9, 2e-9)))
    path = tmp_path / "huge.toml"
    path.write_text('name = "huge"\n' + text)

    def no_axis(*args, **kwargs):
        raise AssertionError("an axis was built before the grid's size was checked")

    monkeypatch.setattr(sweep_file, "_parse_axis", no_axis)
    with pytest.raises(tj.SweepFileError, match=r"huge.toml: axes: the grid has 1,000,000,000,"
                       r"000,000,000,000,000 points \(lam 100,000,000 × ea_m"):
        tj.load_sweep_file(path)
    with pytest.raises(tj.SweepFileError, match="axes: the grid has"):
        tj.run_sweep_file(path, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_an_axis_the_map_cannot_draw_is_refused_before_computing(tmp_path):
    """EA/m near 1e308 wrote the NetCDF and then failed in pcolormesh."""
    (tmp_path / "inf.toml").write_text(SWEEP + "[axes.ea_m]\nvalues = [1e307, 1e308]\n")
    refused(cli("sweep", "inf.toml", "-o", "out", cwd=tmp_path),
            "inf.toml: axes.ea_m: the map cannot be drawn")
    assert not (tmp_path / "out").exists()
    # Values this large that the map can draw still run (checked on the cells only).
    (tmp_path / "ok.toml").write_text(SWEEP + "[axes.ea_m]\nvalues = [1e299, 1e300]\n")
    assert tj.load_sweep_file(tmp_path / "ok.toml").axes["ea_m"][-1] == 1e300


# --------------------------------------------------------------------------- 25.10


@pytest.mark.parametrize(("argv", "hint"), [
    (["point", "--lamda", "1e-5"], "--lamda: did you mean '--lam'?"),
    (["point", "--ea_m", "3"], "--ea_m: did you mean '--ea-m'?"),
])
def test_misspelled_flags_get_a_suggestion_in_one_line(argv, hint, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.count("\n") == 1, err
    assert err.startswith("tetherjax point: error: unrecognized arguments") and hint in err


def test_verify_says_a_missing_store_is_missing(tmp_path, capsys):
    assert main(["verify", str(tmp_path / "none.zarr")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "none.zarr: no such store" in err


def test_model_params_refuses_a_string():
    with pytest.raises(tj.ParameterError, match="k_v = 'abc' is not a real number"):
        tj.models.reel.params(k_v="abc")
    assert tj.models.reel.params(k_v=[1.0, 2.0])["k_v"] == [1.0, 2.0]  # arrays still pass


# --------------------------------------------------------------------------- 27.13


def test_sigterm_while_the_cli_starts_ends_in_one_line(tmp_path):
    """A SIGTERM before the command runs (here: while the parser is built, which
    imports the commands) exited -15 without a word; now 143 and one line."""
    code = (
        "import os, signal, sys\n"
        "import tetherjax._cli.main as m\n"
        "build = m.build_parser\n"
        "def killed():\n"
        "    os.kill(os.getpid(), signal.SIGTERM)\n"
        "    return build()\n"
        "m.build_parser = killed\n"
        "sys.exit(m.main())\n"
    )
    env = dict(os.environ, PYTHONPATH=str(SRC))
    run = subprocess.run([sys.executable, "-c", code, "verify", "x.zarr"], cwd=tmp_path,
                         env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 143, (run.returncode, run.stderr)
    assert run.stderr == "tetherjax verify: terminated (SIGTERM)\n"


def test_a_misspelled_command_gets_a_suggestion(capsys):
    with pytest.raises(SystemExit) as info:
        main(["swep", "f.toml"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.count("\n") == 1 and "(did you mean 'sweep'?)" in err
