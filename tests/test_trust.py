"""Issue 27, item 14: reading a sweep file runs no code from it unless allowed.

A model named in a file must be a registered model (a ``tetherjax.models`` entry
point, the shipped models included) or the caller allows imports
(``--allow-import``, ``allow_import=True``); ``--model`` on the command line is the
user's own choice."""

from __future__ import annotations

import importlib.metadata
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import tetherjax as tj
import tetherjax._sweep.model_file as model_file

ROOT = Path(__file__).parents[1]
SRC = Path(tj.__file__).parents[1]

EVIL = '''import pathlib
pathlib.Path(__file__).with_name("RAN").write_text("imported")
x = 1
'''

LORENZ_FILE = """name = "lorenz-trust"
model = "{model}"
quantities = ["stable"]
[axes.r]
values = [10.0, 30.0]
"""


@pytest.fixture
def evil(tmp_path, monkeypatch):
    """A module that leaves a file behind when it is imported."""
    (tmp_path / "evil_mod.py").write_text(EVIL)
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "evil.toml").write_text('model = "evil_mod:x"\n[axes.a]\nvalues = [1.0]\n')
    yield tmp_path
    sys.modules.pop("evil_mod", None)


def test_a_file_cannot_import_an_unregistered_module(evil):
    with pytest.raises(tj.SweepFileError, match=r"evil.toml: model: 'evil_mod:x' is not a "
                       r"registered model \(note, note_newton, reel"):
        tj.load_sweep_file(evil / "evil.toml")
    with pytest.raises(tj.SweepFileError, match="is not a registered model"):
        tj.run_sweep_file(evil / "evil.toml", evil / "out")
    assert not (evil / "RAN").exists() and not (evil / "out").exists()


def test_allow_import_imports_it(evil):
    with pytest.raises(tj.SweepFileError, match="model: model 'evil_mod:x' is a int, not a tetherjax.Model"):
        tj.load_sweep_file(evil / "evil.toml", allow_import=True)
    assert (evil / "RAN").read_text() == "imported"


def test_the_cli_refuses_without_allow_import(evil):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(SRC), str(evil)]), MPLBACKEND="Agg")
    run = subprocess.run([sys.executable, "-m", "tetherjax._cli.main", "sweep", "evil.toml",
                          "-o", "out"], cwd=evil, env=env, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "Traceback" not in run.stderr
    assert "--allow-import" in run.stderr
    assert not (evil / "RAN").exists() and not (evil / "out").exists()


@pytest.mark.parametrize("name", ["reel", "tetherjax.models:reel"])
def test_shipped_models_are_registered_by_name_and_value(tmp_path, name):
    path = tmp_path / "reel.toml"
    path.write_text(f'model = "{name}"\n[axes.k_v]\nvalues = [1.0, 10.0]\n')
    spec = tj.load_sweep_file(path)
    assert list(spec.axes) == ["k_v"]


def test_an_installed_packages_entry_point_is_registered(tmp_path, monkeypatch):
    """A package's [project.entry-points."tetherjax.models"] (here the examples'
    Lorenz model, declared through a stand-in for importlib.metadata)."""
    monkeypatch.syspath_prepend(str(ROOT / "examples"))
    point = importlib.metadata.EntryPoint("lorenz", "user_models:lorenz", "tetherjax.models")
    real = importlib.metadata.entry_points

    def entry_points(**kw):
        return [point] if kw.get("group") == "tetherjax.models" else real(**kw)

    monkeypatch.setattr(importlib.metadata, "entry_points", entry_points)
    for model in ("lorenz", "user_models:lorenz"):
        path = tmp_path / "l.toml"
        path.write_text(LORENZ_FILE.format(model=model))
        assert list(tj.load_sweep_file(path).axes) == ["r"]


def test_pyproject_declares_the_shipped_models():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    declared = pyproject["project"]["entry-points"][model_file.ENTRY_POINT_GROUP]
    assert declared == model_file.SHIPPED_MODELS
    for value in declared.values():  # each names a Model
        assert isinstance(model_file.resolve_model(value, allow_import=False), tj.Model)


def test_command_line_model_is_the_users_choice(capsys):
    """--model imports (the user typed it); a failing import is still one line."""
    from tetherjax._cli.main import main

    assert main(["model-boundary", "--model", "no_such_module_xyz:m", "--solve-for", "r",
                 "--lo", "1", "--hi", "2"]) == 2
    err = capsys.readouterr().err
    assert "cannot import 'no_such_module_xyz'" in err and err.count("\n") == 1
