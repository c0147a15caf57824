"""Issue 27, item 3: a store verifies all of itself.  Markers cover the data chunks;
the manifest covers the rest: every coordinate chunk, every array's metadata and
attributes, and the consolidated metadata xarray reads.  Each corruption below was
trusted before (``tetherjax verify``: "complete"; ``xr.open_zarr``: wrong numbers);
now verify names it, a resumed sweep refuses the store in one line, and
``tj.open_store`` warns."""

import json
import os
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import zarr

import tetherjax as tj
from tetherjax._cli.main import main
from tetherjax._sweep import integrity

from .test_store_integrity import files, small_tiles  # noqa: F401 - small tiles: an autouse fixture

QUICK = ["stable", "lambda_crit", "X"]  # X is λ-free: an array without the lam dimension
LOG_AXES = {"ea_m": (0.3, 200.0, 5), "lam": (1e-7, 1e-3, 7), "rho_cds_m": (1e-11, 2e-8, 3)}
AXES = {n: np.geomspace(*a) for n, a in LOG_AXES.items()}
AXES["lam"] = np.concatenate([[-1e-5], AXES["lam"]])
TOML = f"name = \"s\"\nquantities = {json.dumps(QUICK)}\n" + "".join(
    f"[axes.{n}]\nstart = {a}\nstop = {b}\nnum = {k}\nspacing = \"log\"\n" for n, (a, b, k) in LOG_AXES.items()
)


@pytest.fixture(scope="module")
def reference(tmp_path_factory, small_tiles):
    path = tmp_path_factory.mktemp("ref") / "ref.zarr"
    tj.sweep(AXES, quantities=QUICK, quiet=True, chunk_size=40, store=path)
    return path


def resume(path: Path) -> None:
    tj.sweep(AXES, quantities=QUICK, quiet=True, chunk_size=40, store=path)


def flip(store: Path, key: str, offset: int = -1) -> None:
    data = bytearray((store / key).read_bytes())
    data[offset] ^= 0x01
    (store / key).write_bytes(bytes(data))


def edit(store: Path, key: str, change, consolidated: bool) -> None:
    """Apply ``change`` to the document ``key`` (and, if ``consolidated``, to its copy
    in .zmetadata, which is what xarray reads)."""
    doc = json.loads((store / key).read_text())
    change(doc)
    (store / key).write_text(json.dumps(doc))
    if consolidated:
        meta = json.loads((store / ".zmetadata").read_text())
        change(meta["metadata"][key])
        (store / ".zmetadata").write_text(json.dumps(meta))


def in_zmetadata(key: str, change):
    def apply(store: Path) -> None:
        meta = json.loads((store / ".zmetadata").read_text())
        change(meta["metadata"][key])
        (store / ".zmetadata").write_text(json.dumps(meta))
    return apply


def rewrite_coordinate(store: Path) -> None:
    group = zarr.open_group(str(store), mode="r+", use_consolidated=False)
    group["ea_m"][:] = AXES["ea_m"] * 2.0


def set_(**kv):
    return lambda d: d.update(kv)


def reverse_dims(d):
    d["_ARRAY_DIMENSIONS"] = d["_ARRAY_DIMENSIONS"][::-1]


def add_array(store: Path) -> None:
    shutil.copytree(store / "X", store / "Y")


def edit_manifest(store: Path) -> None:
    file = store / ".tetherjax" / "manifest.json"
    file.write_text(file.read_text().replace('"<f8"', '">f8"'))


# (id, corruption, what verify must name)
CORRUPTIONS = [
    ("byte of lam/0", lambda s: flip(s, "lam/0"), "coordinate lam: chunk lam/0 is damaged"),
    ("byte of rho_cds_m/0", lambda s: flip(s, "rho_cds_m/0", 20), "coordinate rho_cds_m: chunk rho_cds_m/0 is damaged"),
    ("coordinate rewritten", rewrite_coordinate, "coordinate ea_m: chunk ea_m/0 is damaged"),
    ("coordinate chunk deleted", lambda s: (s / "lam/0").unlink(), "coordinate lam: chunk lam/0 is missing"),
    ("coordinate chunk added", lambda s: shutil.copy(s / "lam/0", s / "lam/1"), "coordinate lam: file lam/1 was added"),
    ("dtype <f8 -> >f8", lambda s: edit(s, "lam/.zarray", set_(dtype=">f8"), True),
     'array lam: dtype is ">f8", created "<f8" (lam/.zarray in .zmetadata)'),
    ("dtype in .zarray only", lambda s: edit(s, "X/.zarray", set_(dtype="<f4"), False),
     'array X: dtype is "<f4", created "<f8" (X/.zarray)'),
    ("shape", lambda s: edit(s, "X/.zarray", set_(shape=[4, 3]), True), "array X: shape is [4, 3]"),
    ("chunks", lambda s: edit(s, "stable/.zarray", set_(chunks=[1, 1, 1]), True), "array stable: chunks is [1, 1, 1]"),
    ("fill value", lambda s: edit(s, "lambda_crit/.zarray", set_(fill_value=0.0), True),
     'array lambda_crit: fill_value is 0.0, created "NaN"'),
    ("order", lambda s: edit(s, "stable/.zarray", set_(order="F"), True), 'array stable: order is "F"'),
    ("compressor", lambda s: edit(s, "X/.zarray", set_(compressor=None), True), "array X: compressor is null"),
    ("filters", lambda s: edit(s, "X/.zarray", set_(filters=[{"id": "delta", "dtype": "<f8"}]), True),
     "array X: filters is [{"),
    ("scale_factor in .zattrs", lambda s: edit(s, "X/.zattrs", set_(scale_factor=2.0), True),
     "array X: attribute scale_factor is 2.0, created absent (X/.zattrs"),
    ("scale_factor in .zmetadata only", in_zmetadata("X/.zattrs", set_(scale_factor=2.0)),
     "array X: attribute scale_factor is 2.0, created absent (X/.zattrs in .zmetadata)"),
    ("add_offset", in_zmetadata("lambda_crit/.zattrs", set_(add_offset=1e-3)), "array lambda_crit: attribute add_offset"),
    ("_FillValue", lambda s: edit(s, "lam/.zattrs", set_(_FillValue=1e-7), True), "array lam: attribute _FillValue"),
    ("missing_value", in_zmetadata("X/.zattrs", set_(missing_value=0.0)), "array X: attribute missing_value"),
    ("units", lambda s: edit(s, "lam/.zattrs", set_(units="1/km"), True),
     'array lam: attribute units is "1/km", created "1/m"'),
    ("calendar", in_zmetadata("ea_m/.zattrs", set_(calendar="noleap")), "array ea_m: attribute calendar"),
    ("dimension names reversed", lambda s: edit(s, "stable/.zattrs", reverse_dims, True),
     "array stable: attribute _ARRAY_DIMENSIONS is "),
    ("store attribute", lambda s: edit(s, ".zattrs", set_(tetherjax_block_shape=[5, 8, 1]), True),
     "store: attribute tetherjax_block_shape is [5, 8, 1]"),
    (".zmetadata deleted", lambda s: (s / ".zmetadata").unlink(),
     ".zmetadata is missing (the consolidated metadata that xarray.open_zarr reads)"),
    (".zattrs deleted", lambda s: (s / "X" / ".zattrs").unlink(), "X/.zattrs is missing"),
    (".zarray unparseable", lambda s: (s / "X" / ".zarray").write_text("{"), "X/.zarray cannot be parsed"),
    ("array added", add_array, "Y/.zarray was added"),
    ("manifest deleted", lambda s: (s / ".tetherjax" / "manifest.json").unlink(), "manifest.json is missing"),
    ("manifest edited", edit_manifest, "was edited: its digest does not match"),
]


@pytest.mark.parametrize("corrupt, named", [c[1:] for c in CORRUPTIONS], ids=[c[0] for c in CORRUPTIONS])
def test_each_corruption_is_named_refused_and_warned(reference, tmp_path, corrupt, named, capsys):
    path = tmp_path / "s.zarr"
    shutil.copytree(reference, path)
    corrupt(path)
    before = files(path)
    result = tj.verify_store(path)
    assert not result.ok and not result.complete
    assert any(named in line for line in result.changed), result.changed
    assert not result.bad  # the data blocks themselves are intact
    assert main(["verify", str(path)]) == 1
    out = capsys.readouterr().out
    assert named in out and "CHANGED after it was made" in out
    with pytest.raises(tj.StoreMismatchError, match="was changed after it was made") as refusal:
        resume(path)
    assert "\n" not in str(refusal.value) and "remove the store" in str(refusal.value)
    assert files(path) == before  # a refused store is left as it was
    with pytest.warns(tj.StoreIntegrityWarning, match="changed|missing|edited|added|parsed|damaged|is "):
        try:
            tj.open_store(path).close()
        except ValueError as exc:  # xarray cannot open it at all: one line, naming the change
            assert "\n" not in str(exc) and "cannot be opened" in str(exc)


def test_the_corruptions_change_what_xarray_reads(reference, tmp_path):
    """The attack is real: without the manifest these stores read back wrong numbers."""
    path = tmp_path / "s.zarr"
    shutil.copytree(reference, path)
    in_zmetadata("X/.zattrs", set_(scale_factor=2.0))(path)
    edit(path, "lam/.zarray", set_(dtype=">f8"), True)
    with xr.open_zarr(reference) as good, xr.open_zarr(path) as bad:
        np.testing.assert_array_equal(bad.X.values, 2.0 * good.X.values)
        assert not np.array_equal(bad.lam.values, good.lam.values)


def test_an_intact_store_verifies_resumes_identically_and_opens_quietly(reference, tmp_path, capsys):
    path = tmp_path / "s.zarr"
    shutil.copytree(reference, path)
    result = tj.verify_store(path)
    assert result.ok and result.complete and result.manifest and result.changed == ()
    assert main(["verify", "--json", str(path)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["changed"] == [] and report["manifest"] is True and report["complete"]
    resume(path)
    assert files(path) == files(reference)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with tj.open_store(path, check_chunks=True) as ds, xr.open_zarr(reference) as ref:
            xr.testing.assert_identical(ds.load(), ref.load())


def test_resume_refusal_is_one_line_from_the_cli(reference, tmp_path, capsys):
    (tmp_path / "s.toml").write_text(TOML)
    # The sweep file's λ axis lacks the reference's negative value: a store of its own.
    spec = tj.load_sweep_file(tmp_path / "s.toml")
    tj.sweep(spec.axes, quantities=QUICK, quiet=True, chunk_size=40, store=tmp_path / "c.zarr")
    in_zmetadata("X/.zattrs", set_(scale_factor=2.0))(tmp_path / "c.zarr")
    code = main(["sweep", str(tmp_path / "s.toml"), "--store", str(tmp_path / "c.zarr"), "--quiet",
                 "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "was changed after it was made (array X: attribute scale_factor is 2.0" in err[0]
    assert not (tmp_path / "out").exists()


def test_deleted_consolidated_metadata_opens_from_the_arrays(reference, tmp_path):
    path = tmp_path / "s.zarr"
    shutil.copytree(reference, path)
    (path / ".zmetadata").unlink()
    with pytest.warns(tj.StoreIntegrityWarning, match=r"\.zmetadata is missing"):
        ds = tj.open_store(path)
    with ds, xr.open_zarr(reference) as ref:
        xr.testing.assert_identical(ds.load(), ref.load())


def old_format(store: Path) -> None:
    """What a store made before issue 27 looks like: no manifest, no attribute saying so."""
    (store / ".tetherjax" / "manifest.json").unlink()
    edit(store, ".zattrs", lambda d: d.pop(integrity.MANIFEST_ATTR), True)


def test_a_store_made_before_manifests_is_accepted_with_a_warning(reference, tmp_path, capsys):
    path = tmp_path / "s.zarr"
    shutil.copytree(reference, path)
    old_format(path)
    result = tj.verify_store(path)
    assert result.ok and result.complete and not result.manifest
    assert main(["verify", str(path)]) == 0
    assert "without store manifests" in capsys.readouterr().out
    before = files(path)
    resume(path)  # its blocks verify: resumed (nothing to compute), with one warning line
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("tetherjax: warning:") and "without store manifests" in err[0]
    assert files(path) == before
    with pytest.warns(tj.StoreIntegrityWarning, match="without store manifests"):
        tj.open_store(path).close()
    # What every store has is still checked: its coordinates' values and its
    # consolidated metadata.
    flip(path, "lam/0")
    assert tj.verify_store(path).changed == (
        "coordinate lam: its values decode to other numbers than the sweep's axis (SHA-256 in tetherjax_spec)",)
    (path / ".zmetadata").unlink()
    assert ".zmetadata is missing" in tj.verify_store(path).changed[0]
    with pytest.raises(tj.StoreMismatchError, match=r"\.zmetadata is missing"):
        resume(path)


def test_the_manifest_is_never_written_through_a_link(tmp_path):
    store = tmp_path / "s"
    (store / ".tetherjax").mkdir(parents=True)
    (store / ".zgroup").write_text('{"zarr_format": 2}')
    victim = tmp_path / "victim"
    victim.write_text("precious")
    planted = store / ".tetherjax" / f".manifest.json.{os.getpid()}.tmp"
    planted.symlink_to(victim)
    with pytest.raises(FileExistsError):
        integrity.write_manifest(store, ".tetherjax", [])
    assert victim.read_text() == "precious"
    planted.unlink()
    integrity.write_manifest(store, ".tetherjax", [])
    manifest = integrity.read_manifest(store, ".tetherjax")
    assert manifest["metadata"] == {".zgroup": {"zarr_format": 2}}
