"""Out-of-core sweeps: results written block by block to a Zarr store that survives a
crash, and the dry run that sizes a sweep before it starts.

Layout.  The grid (dimensions in the order of the axes) is cut into rectangular
*blocks* of about ``chunk_size`` points; a block is one Zarr chunk of every data
variable (λ-free variables, which lack the λ dimension, are chunked by the block's
other sides and written by the blocks at the first λ block).  A block is evaluated
by the sweep kernel on its own slice of the axes, padded to the full block shape at
the grid's edges (so there is one compiled program), and D blocks go out at a time,
one per local device (:class:`tetherjax._sweep.tiles._Kernel`).

Verification (issue 11).  A marker also records the CRC-32 of every chunk file its
block wrote and a digest of itself (:mod:`tetherjax._sweep.integrity`); a run that
resumes a store checks every marked block against its files and computes the bad
ones again, and :func:`verify_store` (``tetherjax verify PATH``) reports them.  One
writer at a time: a run on one machine holds the lock ``PATH.lock`` beside the
resolved store path (:mod:`tetherjax._sweep.lock`), so a second one, however it
spells the path, waits, then finds the work done.  A failed write (a full disk)
is one :class:`~tetherjax._output.atomic.WriteError` naming the store and the space
free; the blocks done are kept and the same command resumes.

Crash safety (the marker protocol).  ``PATH/.tetherjax/done/<block index>`` says
that every chunk of that block is written: it is created *after* the block's data,
by writing a temporary file and renaming it with :func:`os.replace`, which is atomic.
A run started again with the same sweep counts only marked blocks as done and
computes the others again, overwriting whatever a killed run left half-written
(each Zarr chunk belongs to exactly one block, so no other block is touched).  The
store itself is created in ``PATH.creating`` and renamed to ``PATH`` once its
metadata are complete.  (Since issue 11 the temporary folder has a unique name,
``.NAME.creating-PID-XXXXXXXX`` beside PATH, so that no folder that tetherjax did not make is
ever removed.)  This protects against the process dying (SIGKILL, a
scheduler's time limit, a crash); it does not fsync, so a power cut of the machine
can lose pages the operating system had not yet written.

Manifest (issue 27).  Markers cover the data chunks; what turns their bytes into
numbers (the coordinate chunks, every array's metadata and attributes, the
consolidated metadata xarray reads) is covered by ``PATH/.tetherjax/manifest.json``,
written once when the store is created (:mod:`tetherjax._sweep.integrity`).  A run
that resumes a store whose metadata or coordinates differ from their manifest
refuses it (:class:`StoreMismatchError`, naming the first difference): unlike a bad
block, a changed ``dtype`` or ``scale_factor`` says nothing about which results are
right.  :func:`verify_store` names every difference, and :func:`open_store` warns
(:class:`StoreIntegrityWarning`) before it returns such a store.  A store made
before manifests existed is accepted with a warning: only its blocks, its
coordinates' values (against the axis hashes of its specification) and the presence
of its consolidated metadata can be verified.

Fingerprint.  The store's attributes hold ``tetherjax_fingerprint``, the SHA-256 of
the sweep's specification (dimension order, every axis value, fixed parameters,
quantities, tetherjax version; ``tetherjax_spec`` is that specification as JSON),
and ``tetherjax_block_shape``.  Starting into an existing store made from another
specification raises :class:`StoreMismatchError` naming what differs.  The block
shape is the store's: resuming with another ``chunk_size`` keeps it.

Multi-host runs (``jax.distributed``): process p computes the blocks whose index is
p modulo ``jax.process_count()``, into the same store on a shared file system;
process 0 creates the store, the others wait for it to appear.  On a Dask cluster
(``client=``) this process plans, creates and resumes the store and every block is
a task on a worker, with the same protocol (:mod:`tetherjax._sweep.cluster`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import shutil
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._model.params import LONG_NAMES, UNITS
from . import integrity
from .grid import (
    LAMBDA_FREE,
    _MODE_FIELDS,
    QUANTITIES,
    QUANTITY_META,
    _check_chunk_size,
    _check_inputs,
    _plan,
    infer_spacing,
)
from .tiles import _copy_out, _host_arrays, _Kernel, _progress

if TYPE_CHECKING:  # pragma: no cover
    import xarray as xr

STORE_FORMAT = "tetherjax-sweep-store/1"
META = ".tetherjax"
DONE = f"{META}/done"
WAIT_FOR_STORE_S = 600.0
"""How long a process other than 0 of a multi-host run waits for the store to appear."""

RUNTIME_MIB = 350.0
"""Resident memory of Python + JAX + tetherjax before a sweep (measured on CPU,
benchmarks/results/sweep.csv): the base of the dry run's memory estimate."""

XLA_BYTES_PER_POINT = {True: 350.0, False: 3.0}
"""XLA temporaries per grid point of a chunk, with / without the spectrum (see
:data:`tetherjax._sweep.engine.DEFAULT_CHUNK_SIZE`)."""


class StoreMismatchError(ValueError):
    """The store at PATH was made from another sweep (or changed after it was made);
    its results cannot be mixed.

    Examples:
        >>> import pathlib, tempfile
        >>> import numpy as np
        >>> import tetherjax as tj
        >>> store = pathlib.Path(tempfile.mkdtemp()) / "s.zarr"
        >>> _ = tj.sweep({"lam": np.geomspace(1e-6, 1e-3, 4)}, quantities=["stable"], quiet=True, store=store)
        >>> try:
        ...     tj.sweep({"lam": np.geomspace(1e-6, 1e-3, 5)}, quantities=["stable"], quiet=True, store=store)
        ... except tj.StoreMismatchError as exc:
        ...     print(type(exc).__name__)
        ...
        StoreMismatchError
    """


class StoreIntegrityWarning(UserWarning):
    """A store opened by :func:`open_store` differs from what tetherjax wrote (or
    cannot be verified): its numbers may be wrong.  The message names each difference.

    Examples:
        >>> import warnings
        >>> import tetherjax as tj
        >>> issubclass(tj.StoreIntegrityWarning, UserWarning)
        True
    """


# --------------------------------------------------------------------------- spec


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _spec(
    axes: dict[str, np.ndarray], fixed: dict[str, float], wanted: frozenset[str], inputs=None,
    engine=None,
) -> dict:
    """The sweep's specification as JSON-able data (axis values by their hash; with an
    input map, its description: the atmosphere model, its inputs, the critical input;
    with a model's ``engine``, the model's description)."""
    from .. import __version__

    spec = {
        "format": STORE_FORMAT,
        "tetherjax_version": __version__,
        "dims": list(axes),
        "axes": {
            n: {"size": int(a.size), "first": float(a[0]), "last": float(a[-1]),
                "sha256": _digest(np.ascontiguousarray(a, dtype="<f8").tobytes())}
            for n, a in axes.items()
        },
        "fixed": {n: v for n, v in sorted(fixed.items()) if n not in axes},
        "quantities": sorted(wanted),
    }
    if inputs is not None:
        spec["inputs"] = json.loads(json.dumps(inputs.describe, sort_keys=True))
    if engine is not None:
        spec["model"] = json.loads(json.dumps(engine.describe(), sort_keys=True))
    return spec


def fingerprint(spec: dict) -> str:
    """SHA-256 of the canonical JSON of a specification."""
    return _digest(json.dumps(spec, sort_keys=True).encode())


def _differences(old: dict, new: dict) -> str:
    parts = []
    for key in ("dims", "axes", "fixed", "quantities", "tetherjax_version", "format"):
        a, b = old.get(key), new.get(key)
        if a == b:
            continue
        if key == "axes" and isinstance(a, dict):
            for n in sorted(set(a) | set(b)):
                if a.get(n) != b.get(n):
                    def text(x):
                        if x is None:
                            return "not swept"
                        return f"{x['size']} values {x['first']!r} .. {x['last']!r}"
                    parts.append(f"axis {n}: store has {text(a.get(n))}, this sweep {text(b.get(n))}")
        else:
            parts.append(f"{key}: store has {a}, this sweep {b}")
    return "; ".join(parts) or "the fingerprints differ"


# --------------------------------------------------------------------------- blocks


def block_shape(sizes: Sequence[int], target: int) -> tuple[int, ...]:
    """Block sides of at most ``target`` points (halving the longest side, the last
    one on ties, until it fits); a side is never below 1."""
    b = list(sizes)
    while math.prod(b) > target and max(b) > 1:
        i = max(range(len(b)), key=lambda d: (b[d], d))
        b[i] = -(-b[i] // 2)
    return tuple(b)


@dataclasses.dataclass(frozen=True)
class _Blocks:
    """The grid's blocks, numbered in C order over the block grid."""

    names: tuple[str, ...]
    sizes: tuple[int, ...]
    block: tuple[int, ...]

    @property
    def counts(self) -> tuple[int, ...]:
        return tuple(-(-n // b) for n, b in zip(self.sizes, self.block))

    @property
    def n(self) -> int:
        return math.prod(self.counts)

    def region(self, index: int) -> tuple[slice, ...]:
        position = np.unravel_index(index, self.counts)
        return tuple(
            slice(int(j) * b, min((int(j) + 1) * b, n))
            for j, b, n in zip(position, self.block, self.sizes)
        )

    def points(self, index: int) -> int:
        return math.prod(s.stop - s.start for s in self.region(index))


# --------------------------------------------------------------------------- store


def _import_zarr():
    try:
        import zarr
    except ModuleNotFoundError:  # pragma: no cover - zarr is a dependency
        raise ValueError("store= needs the zarr package: pip install 'zarr>=3'") from None
    return zarr


def _create(
    path: Path,
    axes: dict[str, np.ndarray],
    spacing: dict[str, str],
    names_full: tuple[str, ...],
    names_outer: tuple[str, ...],
    blocks: _Blocks,
    attrs: dict[str, Any],
    plan=None,
) -> None:
    """Create the empty store (Zarr format 2, consolidated metadata) in
    ``PATH.creating``, then rename it to PATH: a killed creation leaves no store."""
    import tempfile

    zarr = _import_zarr()
    _remove_stale_creations(path)
    # mkdtemp: O_EXCL-like (mkdir fails on any existing name, a link included).
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=_creation_prefix(path)))
    try:
        _fill_new_store(zarr, tmp, axes, spacing, names_full, names_outer, blocks, attrs, plan)
        os.rename(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)  # our own, uniquely named folder
        raise


def _creation_prefix(path: Path) -> str:
    return f".{path.name}.creating-{os.getpid()}-"


def creation_pattern(path: Path) -> Path:
    """The name of the folder a new store is created in, ``X`` for its random part
    (for the length checks made before a sweep starts)."""
    from .._output.atomic import RANDOM_CHARACTERS

    return path.with_name(_creation_prefix(path) + "X" * RANDOM_CHARACTERS)


def _remove_stale_creations(path: Path) -> None:
    """Remove the temporary folders of creations of ``path`` killed before their
    rename: only folders named ``.NAME.creating-PID-XXXXXXXX`` (the name
    :func:`tempfile.mkdtemp` gave them here) whose process no longer exists."""
    for tmp in path.parent.glob(f".{path.name}.creating-*-*"):
        try:
            pid = int(tmp.name[len(f".{path.name}.creating-"):].split("-")[0])
        except ValueError:
            continue
        if not _alive(pid):
            shutil.rmtree(tmp, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _fill_new_store(zarr, tmp, axes, spacing, names_full, names_outer, blocks, attrs, plan=None) -> None:
    meta = QUANTITY_META if plan is None else plan.meta

    def units_of(n: str) -> tuple[str, str]:
        return (UNITS[n], LONG_NAMES[n]) if plan is None else plan.axis_units(n)

    attrs = attrs | {integrity.MANIFEST_ATTR: integrity.MANIFEST_FORMAT}
    group = zarr.open_group(str(tmp), mode="w", zarr_format=2, attributes=attrs)
    for n, values in axes.items():
        coord = group.create_array(
            n, shape=values.shape, chunks=values.shape, dtype="f8", fill_value=None,
            attributes={"_ARRAY_DIMENSIONS": [n], "units": units_of(n)[0], "long_name": units_of(n)[1],
                        "spacing": spacing.get(n) or infer_spacing(values)},
        )
        coord[:] = values
    names = blocks.names
    other = tuple(n for n in names if n != "lam")
    for q in names_full + names_outer:
        dims = names if q in names_full else other
        units, long_name = meta[q]
        shape = tuple(blocks.sizes[names.index(d)] for d in dims)
        chunks = tuple(blocks.block[names.index(d)] for d in dims)
        boolean = units is None
        group.create_array(
            q, shape=shape, chunks=chunks, dtype="bool" if boolean else "f8",
            fill_value=None if boolean else float("nan"),
            attributes={"_ARRAY_DIMENSIONS": list(dims), "long_name": long_name}
            | ({} if units is None else {"units": units}),
        )
    zarr.consolidate_metadata(str(tmp))
    (tmp / DONE).mkdir(parents=True)
    integrity.write_manifest(tmp, META, axes)


def _read_attrs(path: Path) -> dict[str, Any]:
    zarr = _import_zarr()
    try:
        return dict(zarr.open_group(str(path), mode="r").attrs)
    except Exception:  # noqa: BLE001 - any failure means: not a readable Zarr group
        return {}


def _integrity(path: Path, check: bool = True) -> tuple[dict[str, Any], tuple[str, ...], bool]:
    """The store's root attributes as it was created (from its manifest, if it has
    one that can be trusted; else as read now), every difference between the store
    and its manifest (one line each; none looked for unless ``check``), and whether
    the store has a manifest."""
    try:
        manifest = integrity.read_manifest(path, META)
    except integrity.MarkerError as exc:
        return _read_attrs(path), (str(exc),), True
    if manifest is None:
        attrs = _read_attrs(path)
        if integrity.MANIFEST_ATTR in attrs:
            return attrs, (f"manifest {path / META / 'manifest.json'} is missing",), True
        return attrs, _unmanifested_differences(path, attrs) if check else (), False
    attrs = manifest.get("metadata", {}).get(".zattrs", {})
    try:
        dims = json.loads(attrs["tetherjax_spec"])["dims"]
    except (KeyError, TypeError, ValueError):
        return attrs, (f"manifest {path / META / 'manifest.json'} holds no sweep specification",), True
    return attrs, tuple(integrity.check_manifest(path, META, manifest, dims) if check else ()), True


def _unmanifested_differences(path: Path, attrs: Mapping[str, Any]) -> tuple[str, ...]:
    """What can be checked in a store made before manifests, from what every tetherjax
    store has: its consolidated metadata exist, and its coordinates, decoded as
    xarray would decode them, hash to the axis values of its specification."""
    if not (path / integrity.CONSOLIDATED).is_file():
        return (integrity.missing_document(integrity.CONSOLIDATED),)
    try:
        axes = json.loads(attrs["tetherjax_spec"])["axes"]
        group = _import_zarr().open_group(str(path), mode="r")
    except Exception:  # noqa: BLE001 - not readable as a sweep store: _layout says so
        return ()
    lines = []
    for n, axis in axes.items():
        try:
            values = np.ascontiguousarray(group[n][:], dtype="<f8")
        except Exception as exc:  # noqa: BLE001 - any failure to read is a difference
            lines.append(f"coordinate {n} cannot be read ({type(exc).__name__}: {exc})")
            continue
        if _digest(values.tobytes()) != axis.get("sha256"):
            lines.append(f"coordinate {n}: its values decode to other numbers than the sweep's "
                         "axis (SHA-256 in tetherjax_spec)")
    return tuple(lines)


def _changed(path: Path, differences: Sequence[str]) -> StoreMismatchError:
    more = f" and {len(differences) - 1} more difference(s)" if len(differences) > 1 else ""
    return StoreMismatchError(
        f"{path} was changed after it was made ({differences[0]}{more}): its results cannot be "
        f"trusted, so it is not resumed; `tetherjax verify {path}` lists every difference: "
        "remove the store and run the sweep again"
    )


OLD_STORE = (
    "was made by a tetherjax without store manifests: its blocks and coordinate values "
    "are verified, but its metadata cannot be"
)


def _open_existing(path: Path, spec: dict, fp: str) -> tuple[int, ...]:
    if not (path / DONE).is_dir():
        raise StoreMismatchError(
            f"{path} exists and is not a tetherjax sweep store; remove it or choose another store"
        )
    attrs, differences, has_manifest = _integrity(path)
    if "tetherjax_fingerprint" not in attrs:
        raise StoreMismatchError(
            f"{path} exists and is not a tetherjax sweep store; remove it or choose another store"
        )
    if differences:
        raise _changed(path, differences)
    if not has_manifest:
        import sys

        print(f"tetherjax: warning: {path} {OLD_STORE}", file=sys.stderr, flush=True)
    if attrs["tetherjax_fingerprint"] != fp:
        old = json.loads(attrs.get("tetherjax_spec", "{}"))
        raise StoreMismatchError(
            f"{path} holds another sweep ({_differences(old, spec)}); refusing to mix results: "
            "remove it or choose another store"
        )
    return tuple(int(b) for b in attrs["tetherjax_block_shape"])


def _done(path: Path, layout=None) -> dict[int, dict[str, int]]:
    """The blocks whose markers parse (counts as written; not verified against the
    chunks: see :func:`_verified`).  Stray and unparseable markers are left out."""
    blocks, _, _ = layout or _layout(path)
    markers, _ = integrity.scan_markers(path / DONE, blocks.n)
    out = {}
    for i, file in markers.items():
        try:
            out[i] = integrity.parse_marker(file)
        except integrity.MarkerError:
            continue
    return out


def _layout(path: Path, attrs: Mapping[str, Any] | None = None) -> tuple[_Blocks, tuple[str, ...], tuple[str, ...]]:
    """The store's blocks and its λ-dependent and λ-free variables, from its root
    attributes ``attrs`` (default: as created, see :func:`_integrity`)."""
    if attrs is None:
        attrs = _integrity(path, check=False)[0]
    if "tetherjax_fingerprint" not in attrs:
        raise StoreMismatchError(f"{path} is not a tetherjax sweep store")
    try:
        spec = json.loads(attrs["tetherjax_spec"])
        dims = tuple(spec["dims"])
        sizes = tuple(int(spec["axes"][n]["size"]) for n in dims)
        blocks = _Blocks(dims, sizes, tuple(int(b) for b in attrs["tetherjax_block_shape"]))
        wanted = set(spec["quantities"])
        model = spec.get("model")
    except (KeyError, TypeError, ValueError) as exc:
        raise StoreMismatchError(
            f"{path}: its attributes tetherjax_spec / tetherjax_block_shape cannot be read "
            f"({type(exc).__name__}: {exc}); it is not a usable tetherjax sweep store"
        ) from None
    if model is not None:  # a model's quantities are all per point, in name order
        return blocks, tuple(sorted(wanted)), ()
    lam_swept = "lam" in dims
    # The core's quantities, then an input map's own (a physical sweep's), by name.
    chosen = [q for q in QUANTITIES if q in wanted] + sorted(wanted - set(QUANTITIES))
    full = tuple(q for q in chosen if q not in LAMBDA_FREE or not lam_swept)
    outer = tuple(q for q in chosen if q in LAMBDA_FREE and lam_swept)
    return blocks, full, outer


def _verified(path: Path, layout=None) -> tuple[dict[int, dict], dict[int, str], dict[str, str]]:
    """Check every marked block against its chunk files: returns the good blocks
    (index: marker), the bad ones (index: why) and the stray entries (name: why)."""
    blocks, full, outer = layout or _layout(path)
    markers, stray = integrity.scan_markers(path / DONE, blocks.n)
    good, bad = {}, {}
    for i, file in sorted(markers.items()):
        try:
            data = integrity.parse_marker(file)
        except integrity.MarkerError as exc:
            bad[i] = str(exc)
            continue
        why = integrity.check_block(path, blocks, i, full, outer, data)
        if why is None:
            good[i] = data
        else:
            bad[i] = why
    return good, bad, stray


def _discard(path: Path, blocks: _Blocks, index: int, full, outer) -> None:
    """Remove a bad block's marker and chunk files (all inside the store), so that it
    is computed again from nothing."""
    import contextlib

    with contextlib.suppress(FileNotFoundError):
        os.unlink(path / DONE / str(index))
    for key in integrity.chunk_keys(blocks, index, full, outer):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path / key)


def _remove_partial_writes(path: Path, variables) -> int:
    """Remove the temporaries Zarr writes a chunk into before renaming it
    (``VARIABLE/KEY-STEM.UUID.partial``) that a killed writer left; only when no writer
    is active (they cannot be told apart by block).  Returns how many."""
    import contextlib

    n = 0
    for q in variables:
        folder = path / q
        if not folder.is_dir() or folder.is_symlink():
            continue
        for tmp in folder.glob("*.partial"):
            if tmp.is_file() and not tmp.is_symlink():
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()
                    n += 1
    return n


def _mark_done(path: Path, index: int, counts: dict) -> None:
    """Create block ``index``'s completion marker atomically (write a new temporary
    ``.INDEX.PID.XXXXXXXX.tmp``, then rename; never through a link).
    ``counts`` holds the block's counts and ``chunks``, its chunk files' CRCs."""
    from .._output.atomic import replace_atomically

    counts = dict(counts)
    chunks = counts.pop("chunks")
    replace_atomically(path / DONE / str(index), integrity.marker_text(counts, chunks).encode("utf-8"))


@dataclasses.dataclass(frozen=True)
class StoreVerification:
    """What :func:`verify_store` found.

    Attributes:
        path: the store.
        n_blocks: blocks of the grid.
        good: indices of the blocks whose marker and chunk files are intact.
        bad: ``{index: why}`` for the marked blocks that fail (a missing or damaged
            chunk, an edited or unparseable marker, which it names).
        missing: indices of the blocks without a marker (not computed yet).
        stray: ``{name: why}`` for entries of the marker folder that are not markers
            of this store's blocks (ignored by every run).
        changed: one line for each difference between the store's metadata or
            coordinate chunks and its manifest (the document or chunk, so the array,
            and the property), issue 27.
        manifest: False for a store made before manifests (its metadata cannot be
            verified; ``changed`` then covers only its coordinates' values and its
            consolidated metadata's presence).

    Examples:
        >>> import pathlib, tempfile
        >>> import numpy as np
        >>> import tetherjax as tj
        >>> store = pathlib.Path(tempfile.mkdtemp()) / "s.zarr"
        >>> _ = tj.sweep({"lam": np.geomspace(1e-6, 1e-3, 4)}, quantities=["stable"], quiet=True, store=store)
        >>> result = tj.verify_store(store)
        >>> print(result.ok, result.complete, result.bad, result.changed)
        True True {} ()
    """

    path: Path
    n_blocks: int
    good: tuple[int, ...]
    bad: dict[int, str]
    missing: tuple[int, ...]
    stray: dict[str, str]
    changed: tuple[str, ...] = ()
    manifest: bool = True

    @property
    def ok(self) -> bool:
        """True if no marked block is bad and nothing differs from the manifest (the
        store may still be incomplete)."""
        return not self.bad and not self.changed

    @property
    def complete(self) -> bool:
        """True if every block is marked and intact and nothing differs from the manifest."""
        return len(self.good) == self.n_blocks and not self.changed

    def text(self) -> str:
        if self.changed:
            state = f"CHANGED after it was made ({len(self.changed):,} difference(s))"
        else:
            state = "complete" if self.complete else f"{len(self.missing):,} not computed yet"
        lines = [
            f"{self.path}: {len(self.good):,} of {self.n_blocks:,} blocks verified, "
            f"{len(self.bad):,} bad, {state}"
        ]
        lines += [f"  changed: {why}" for why in self.changed]
        lines += [f"  bad block {i}: {why}" for i, why in sorted(self.bad.items())]
        lines += [f"  ignored {self.path / DONE / name}: {why}" for name, why in sorted(self.stray.items())]
        if not self.manifest:
            lines.append(f"  warning: the store {OLD_STORE}")
        if self.changed:
            lines.append("  its numbers cannot be trusted and a resumed sweep refuses it: "
                         "remove the store and run the sweep again")
        elif self.bad:
            lines.append("  run the same sweep again to compute the bad blocks again")
        return "\n".join(lines)


def verify_store(path: str | os.PathLike[str]) -> StoreVerification:
    """Check a sweep store against the checksums its blocks recorded and against its
    manifest: every marked block's chunk files must be present (or absent, where Zarr
    wrote none) with the recorded CRC-32, and its marker parse, match its digest and
    hold possible counts; every metadata document (``.zarray``, ``.zattrs``,
    ``.zgroup``, the consolidated ``.zmetadata``) must hold what it held when the
    store was created, property by property, and every coordinate chunk its SHA-256.

    Returns a :class:`StoreVerification` naming the bad blocks and each difference;
    the store is not changed (a resumed sweep computes the bad blocks again, and
    refuses a store whose metadata or coordinates changed).  Raises
    :class:`StoreMismatchError` if PATH is not a tetherjax sweep store.

    Args:
        path: the store, as given to ``sweep(..., store=)``.

    Returns:
        :class:`StoreVerification`: ``ok`` when no block is bad and nothing differs;
            ``bad``, ``missing``, ``stray`` and ``changed`` name what does.

    Raises:
        StoreMismatchError: ``path`` is not a tetherjax sweep store.

    Examples:
        >>> import pathlib, tempfile
        >>> import numpy as np
        >>> import tetherjax as tj
        >>> store = pathlib.Path(tempfile.mkdtemp()) / "s.zarr"
        >>> _ = tj.sweep({"lam": np.geomspace(1e-6, 1e-3, 4)}, quantities=["stable"], quiet=True, store=store)
        >>> result = tj.verify_store(store)
        >>> print(result.ok, result.complete, result.bad, result.changed)
        True True {} ()
    """
    path = Path(path)
    if not (path / DONE).is_dir():
        raise StoreMismatchError(f"{path} is not a tetherjax sweep store")
    attrs, changed, has_manifest = _integrity(path)
    layout = _layout(path, attrs)
    good, bad, stray = _verified(path, layout)
    n = layout[0].n
    missing = tuple(i for i in range(n) if i not in good and i not in bad)
    return StoreVerification(path, n, tuple(sorted(good)), bad, missing, stray, changed, has_manifest)


def open_store(path: str | os.PathLike[str], *, check_chunks: bool = False) -> "xr.Dataset":
    """Open a sweep store lazily (:func:`xarray.open_zarr`) after checking it.

    The store's metadata and coordinate chunks are compared with its manifest and
    its markers are read; with ``check_chunks`` every chunk file is also checked
    against its marker's CRC-32 (:func:`verify_store`: one read of the whole store).
    Each difference, bad block or block not computed yet (it reads as NaN, or False)
    and a store made before manifests give a :class:`StoreIntegrityWarning` naming
    them; the Dataset is returned all the same, for inspection.  A store without its
    consolidated metadata is opened from its arrays' own metadata.

    Raises :class:`StoreMismatchError` if PATH is not a tetherjax sweep store, and
    ValueError (one line, naming the store and the first difference) if xarray
    cannot open it.

    Args:
        path: the store.
        check_chunks: also check every chunk file against its block's CRC-32 (reads it all).

    Returns:
        The store as a lazy :class:`xarray.Dataset` (close it, or use ``with``).

    Raises:
        StoreMismatchError: ``path`` is not a tetherjax sweep store.
        ValueError: xarray cannot open it (one line naming the first difference).

    Examples:
        >>> import pathlib, tempfile
        >>> import numpy as np
        >>> import tetherjax as tj
        >>> store = pathlib.Path(tempfile.mkdtemp()) / "s.zarr"
        >>> _ = tj.sweep({"lam": np.geomspace(1e-6, 1e-3, 4)}, quantities=["stable"], quiet=True, store=store)
        >>> with tj.open_store(store, check_chunks=True) as ds:
        ...     print(ds.stable.values)
        ...
        [ True  True False False]
    """
    import warnings

    path = Path(path)
    if check_chunks:
        result = verify_store(path)
    else:
        if not (path / DONE).is_dir():
            raise StoreMismatchError(f"{path} is not a tetherjax sweep store")
        attrs, changed, has_manifest = _integrity(path)
        layout = _layout(path, attrs)
        good = tuple(sorted(_done(path, layout)))
        n = layout[0].n
        missing = tuple(i for i in range(n) if i not in good)
        result = StoreVerification(path, n, good, {}, missing, {}, changed, has_manifest)
    problems = [*result.changed] + [f"bad block {i}: {why}" for i, why in sorted(result.bad.items())]
    if result.missing:
        problems.append(f"{len(result.missing):,} of {result.n_blocks:,} blocks not computed yet "
                        "(they read as NaN, or False)")
    if not result.manifest:
        problems.append(f"the store {OLD_STORE}")
    if problems:
        warnings.warn(f"{path}: " + "; ".join(problems), StoreIntegrityWarning, stacklevel=2)
    return _open_dataset(path, result.changed)


def _open_dataset(path: Path, changed: Sequence[str] = ()) -> "xr.Dataset":
    """``xarray.open_zarr`` of the store (from its arrays' own metadata if the
    consolidated metadata are gone), or ValueError in one line naming the store, what
    xarray said, and the first of the differences ``changed``."""
    import warnings

    import xarray as xr

    consolidated = (path / integrity.CONSOLIDATED).is_file()
    try:
        with warnings.catch_warnings():
            # Without consolidated metadata Zarr lists the folder: .tetherjax is ours.
            warnings.filterwarnings("ignore", message=f"Object at {META} is not recognized")
            return xr.open_zarr(str(path), consolidated=consolidated)
    except Exception as exc:  # noqa: BLE001 - whatever xarray or zarr says, in one line
        why = f"; it was changed after it was made: {changed[0]}" if changed else ""
        raise ValueError(f"{path} cannot be opened ({type(exc).__name__}: {exc}){why}") from None


@dataclasses.dataclass(frozen=True)
class StoreStatus:
    """What a store holds: blocks in all and done, and the counts of the done ones.

    Examples:
        >>> import pathlib, tempfile
        >>> import numpy as np
        >>> import tetherjax as tj
        >>> store = pathlib.Path(tempfile.mkdtemp()) / "s.zarr"
        >>> _ = tj.sweep({"lam": np.geomspace(1e-6, 1e-3, 4)}, quantities=["stable"], quiet=True, store=store)
        >>> status = tj.store_status(store)
        >>> print(status.n_done, status.n_blocks, status.complete, status.points_done)
        1 1 True 4
    """

    path: Path
    n_blocks: int
    n_done: int
    n_points: int
    points_done: int
    valid: int
    stable: int | None

    @property
    def complete(self) -> bool:
        return self.n_done == self.n_blocks


def points_done_by(path: str | os.PathLike[str], index: int, count: int) -> int:
    """Points in the marked blocks that process ``index`` of ``count`` owns."""
    done = _done(Path(path))
    return sum(c["points"] for i, c in done.items() if i % count == index)


def store_status(path: str | os.PathLike[str]) -> StoreStatus:
    """Read a store's progress from its markers (without reading its data; stray
    and unparseable markers do not count, :func:`verify_store` checks the data).

    Args:
        path: the store, as given to ``sweep(..., store=)``.

    Returns:
        :class:`StoreStatus`: blocks in all and done, points done and the counts of
            valid and stable points among them; ``complete`` when every block is done.

    Raises:
        StoreMismatchError: ``path`` is not a tetherjax sweep store.

    Examples:
        >>> import pathlib, tempfile
        >>> import numpy as np
        >>> import tetherjax as tj
        >>> store = pathlib.Path(tempfile.mkdtemp()) / "s.zarr"
        >>> _ = tj.sweep({"lam": np.geomspace(1e-6, 1e-3, 4)}, quantities=["stable"], quiet=True, store=store)
        >>> status = tj.store_status(store)
        >>> print(status.n_done, status.n_blocks, status.complete, status.points_done)
        1 1 True 4
    """
    path = Path(path)
    blocks, full, outer = _layout(path)
    done = _done(path).values()
    stable = None if "stable" not in full + outer else sum(c["stable"] for c in done)
    return StoreStatus(
        path, blocks.n, len(done), math.prod(blocks.sizes), sum(c["points"] for c in done),
        sum(c["valid"] for c in done), stable,
    )


# --------------------------------------------------------------------------- running


def _block_axes(blocks: _Blocks, plan, axes: dict[str, np.ndarray], lam: float, index: int):
    """A block's slices of the axes, padded with their last value to the block shape."""
    region = dict(zip(blocks.names, blocks.region(index)))

    def padded(n: str) -> np.ndarray:
        values = axes[n][region[n]]
        b = blocks.block[blocks.names.index(n)]
        return np.concatenate([values, np.repeat(values[-1:], b - values.size)])

    lam_axis = padded("lam") if plan.lam_swept else np.array([lam])
    return tuple(padded(n) for n in plan.other), lam_axis


def _block_data(blocks: _Blocks, plan, index: int, full_out, outer_out):
    """One block's host arrays in the grid's dimension order, cut to the block's
    extent at the grid's edges: ``(full, outer)``, the λ-free variables (``outer``)
    without the λ dimension, present only at the blocks of the first λ block."""
    names, region = blocks.names, blocks.region(index)
    extent = tuple(slice(0, s.stop - s.start) for s in region)
    other_b = tuple(blocks.block[names.index(n)] for n in plan.other)
    full = {}
    for q, values in full_out.items():
        array = values.reshape(other_b + (plan.n_lam,))
        if plan.lam_swept:
            array = np.moveaxis(array, -1, names.index("lam"))
        full[q] = array.reshape(blocks.block)[extent]
    outer = {}
    if not plan.lam_swept or region[names.index("lam")].start == 0:
        keep = [i for i, n in enumerate(names) if n != "lam"]
        for q, values in outer_out.items():
            outer[q] = values.reshape(other_b)[tuple(extent[i] for i in keep)]
    return full, outer


def _write_block(arrays, blocks: _Blocks, plan, index: int, full_out, outer_out) -> dict[str, int]:
    """Write one block's host arrays to the store; returns its counts."""
    names, region = blocks.names, blocks.region(index)
    full, outer = _block_data(blocks, plan, index, full_out, outer_out)
    for q, values in full.items():
        arrays[q][region] = values
    keep = [i for i, n in enumerate(names) if n != "lam"]
    for q, values in outer.items():
        arrays[q][tuple(region[i] for i in keep)] = values
    counts = {"points": int(full["valid"].size), "valid": int(np.count_nonzero(full["valid"]))}
    if "stable" in full:
        counts["stable"] = int(np.count_nonzero(full["stable"]))
    keys = integrity.chunk_keys(blocks, index, full_out, outer_out if outer else ())
    counts["chunks"] = integrity.record(Path(arrays["valid"].store.root), keys)
    return counts


def _open_arrays(path: Path, plan) -> dict[str, Any]:
    """The store's data variables, open for writing blocks."""
    group = _import_zarr().open_group(str(path), mode="r+")
    return {q: group[q] for q in plan.full_names + plan.outer_names}


class _BlockComputer:
    """Computes blocks of one store sweep and writes each, then its marker.

    One kernel call computes a whole block (every tile of it) on each of D local
    devices; the grid's edge blocks are padded to the block shape, so there is one
    compiled program.  Used in the process that runs a sweep, and in each worker of
    a Dask cluster (:mod:`tetherjax._sweep.cluster`), which keeps one per store."""

    def __init__(self, path: Path, blocks: _Blocks, axes, fixed, wanted, inputs=None, devices=None,
                 write: bool = True) -> None:
        from .sharding import resolve_devices

        self.path, self.blocks, self.axes, self.fixed = path, blocks, axes, fixed
        block_axes = {n: np.empty(b) for n, b in zip(blocks.names, blocks.block)}
        self.plan = _plan(block_axes, wanted, 1 << 62, inputs)
        self.kernel = _Kernel(self.plan, fixed, resolve_devices(devices),
                              None if inputs is None else inputs.aux)
        self.arrays = _open_arrays(path, self.plan) if write else None

    @property
    def n(self) -> int:
        """Blocks per step: one per device."""
        return self.kernel.n

    def dispatch(self, step: list[int]):
        """Start computing blocks ``step`` (at most one per device; asynchronous)."""
        # A short last step repeats its last block on the idle devices (dropped).
        padded = step + step[-1:] * (self.n - len(step))
        lam = self.fixed.get("lam", 0.0)
        placed = self.kernel.place([_block_axes(self.blocks, self.plan, self.axes, lam, i) for i in padded])
        return step, self.kernel.run([0] * self.n, placed)

    def host(self, step: list[int], result):
        """A dispatched step's results on the host: ``[(index, full, outer)]`` with
        each block's arrays in the grid's dimension order (:func:`_block_data`)."""
        out = []
        for i, host in zip(step, self.kernel.fetch(result)):
            full_out, outer_out = _host_arrays(self.plan)
            _copy_out(self.plan, full_out, outer_out, 0, *host)
            out.append((i, full_out, outer_out))
        return out

    def write(self, step: list[int], result) -> int:
        """Write a dispatched step's blocks and their markers; returns its points."""
        return self.write_host(self.host(step, result))

    def write_host(self, hosted) -> int:
        """Write blocks already on the host (:meth:`host`) and their markers; returns
        their points."""
        n = 0
        for i, full_out, outer_out in hosted:
            _mark_done(self.path, i, _write_block(self.arrays, self.blocks, self.plan, i, full_out, outer_out))
            n += self.blocks.points(i)
        return n

    def run(self, todo: list[int], bar=None, consume=None) -> None:
        """Compute blocks ``todo`` and hand each step to ``consume(step, result)``
        (returns its points; default: :meth:`write`), one step in flight while the
        previous one is consumed (JAX dispatches asynchronously)."""
        consume = consume or self.write
        steps = [todo[i : i + self.n] for i in range(0, len(todo), self.n)]
        if not steps:
            return
        pending = self.dispatch(steps[0])  # compiles (or loads) the kernel: the bar says so
        for step in steps[1:]:
            following = self.dispatch(step)
            points = consume(*pending)
            if bar is not None:
                bar.update(points)
            pending = following
        points = consume(*pending)
        if bar is not None:
            bar.update(points)


def _prepare(path: Path, axes, fixed, wanted, chunk, spacing, attrs, inputs=None, engine=None) -> tuple[_Blocks, dict]:
    """Open (checking its fingerprint) or create the store; returns its blocks."""
    from .sharding import process_info

    index, _ = process_info()
    spec = _spec(axes, fixed, wanted, inputs, engine)
    fp = fingerprint(spec)
    names = tuple(axes)
    sizes = tuple(a.size for a in axes.values())
    if not path.exists() and index != 0:
        deadline = time.monotonic() + WAIT_FOR_STORE_S
        while not path.exists():
            if time.monotonic() > deadline:
                raise ValueError(f"{path} did not appear: process 0 creates the store")
            time.sleep(0.5)
    if path.exists():
        return _Blocks(names, sizes, _open_existing(path, spec, fp)), spec
    blocks = _Blocks(names, sizes, block_shape(sizes, chunk))
    from .tiles import _dataset

    # The global attributes of an in-memory sweep, plus the store's own.
    if engine is None:
        plan = _plan(axes, wanted, chunk, inputs)
        template = _dataset(plan, {n: a[:1] for n, a in axes.items()}, fixed, spacing, attrs, {}, {})
    else:
        plan = engine.plan(names, wanted)
        template = engine.dataset(plan, {n: a[:1] for n, a in axes.items()}, fixed, spacing, attrs, {})
    store_attrs = dict(template.attrs) | {
        "tetherjax_fingerprint": fp,
        "tetherjax_spec": json.dumps(spec, sort_keys=True),
        "tetherjax_block_shape": list(blocks.block),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    _create(path, axes, spacing, plan.full_names, plan.outer_names, blocks, store_attrs, plan)
    return blocks, spec


def sweep_to_store(
    store: str | os.PathLike[str],
    axes: dict[str, np.ndarray],
    fixed: dict[str, float],
    wanted: frozenset[str],
    chunk: int,
    spacing: dict[str, str],
    attrs: Mapping[str, Any] | None,
    quiet: bool,
    devices: int | Sequence[Any] | None,
    inputs=None,
    runner=None,
    engine=None,
) -> "xr.Dataset":
    """The body of ``tetherjax.sweep(..., store=PATH)`` (checked arguments): compute
    this process's unmarked blocks into the store, return it opened lazily.
    ``runner(path, blocks, axes, fixed, wanted, inputs, todo, quiet)`` computes the
    blocks ``todo`` elsewhere instead (a Dask cluster:
    :func:`tetherjax._sweep.cluster.run_blocks`).  ``engine``: a model's block engine
    (:class:`tetherjax._sweep.model_sweep.ModelEngine`) instead of the Note's."""
    import contextlib

    from .lock import store_lock
    from .sharding import process_info

    path = Path(store)
    _import_zarr()
    index, count = process_info()
    if runner is not None and count > 1:
        raise ValueError("client= (a Dask cluster) and a multi-host jax.distributed run exclude "
                         "each other: the cluster's scheduler already spreads the blocks")
    # One writer at a time on one machine (a multi-host run splits the blocks instead).
    lock = store_lock(path, quiet) if count == 1 else contextlib.nullcontext()
    with lock:
        try:
            _sweep_into(path, axes, fixed, wanted, chunk, spacing, attrs, quiet, devices, inputs, runner, engine)
        except OSError as exc:
            raise _store_write_error(path, exc) from None
    return _open_dataset(path)


def _store_write_error(path: Path, exc: OSError) -> OSError:
    """A failed write into the store (a full disk, say) as one line naming the store,
    the space left and that the blocks done are kept; errors that are not writes
    (a missing file, a refusal that already says what it is) pass unchanged."""
    import errno

    from .._output.atomic import WriteError, failure_message

    if isinstance(exc, WriteError) or exc.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.EROFS, errno.EFBIG):
        return exc
    kept = ("the blocks written so far are kept: free some space and run the same command "
            "again to resume" if path.exists() else
            "no store was made: free some space and run the same command again")
    return WriteError(exc.errno, failure_message(path, exc, "the store", kept))


def _sweep_into(
    path: Path, axes, fixed, wanted, chunk, spacing, attrs, quiet, devices, inputs=None, runner=None,
    engine=None,
) -> None:
    import sys

    from .sharding import process_info

    _import_zarr()
    blocks, _ = _prepare(path, axes, fixed, wanted, chunk, spacing, dict(attrs or {}), inputs, engine)
    index, count = process_info()
    layout = _layout(path)
    _, full, outer = layout
    if count == 1:  # the only writer (it holds the lock): no write is under way
        for tmp in (path / DONE).glob(".*.tmp"):
            tmp.unlink(missing_ok=True)
        _remove_partial_writes(path, full + outer)
    done, bad, _ = _verified(path, layout)
    if bad:
        for i in bad:
            if i % count == index:
                _discard(path, blocks, i, full, outer)
        if not quiet:
            first = min(bad)
            print(
                f"tetherjax: {len(bad):,} of {len(bad) + len(done):,} marked blocks of {path} "
                f"failed verification and are computed again (block {first}: {bad[first]})",
                file=sys.stderr, flush=True,
            )
    mine = [i for i in range(blocks.n) if i % count == index]
    todo = [i for i in mine if i not in done]
    if todo and runner is not None:
        # Each block a task elsewhere (a Dask cluster); a task first removes whatever a
        # killed one left of its block (not this process: a task of a killed earlier
        # client may still be writing it).
        runner(path, blocks, axes, fixed, wanted, inputs, todo, quiet, engine)
    elif todo:
        # Whatever a killed run left of these blocks goes first: Zarr then writes
        # every chunk from nothing, never merging into a torn one.
        for i in todo:
            _discard(path, blocks, i, full, outer)
        if engine is None:
            computer = _BlockComputer(path, blocks, axes, fixed, wanted, inputs, devices)
        else:
            computer = engine.computer(path, blocks, axes, fixed, wanted, devices=devices)
        total = sum(blocks.points(i) for i in mine)
        done_points = total - sum(blocks.points(i) for i in todo)
        with _progress(total, quiet, computer.n, initial=done_points) as bar:
            computer.run(todo, bar)


@dataclasses.dataclass(frozen=True)
class BlockJob:
    """Everything a process needs to compute any block of one sweep (small: the 1-D
    axes, not the grid); ``path`` (absolute) is the store to write to, or None."""

    names: tuple[str, ...]
    sizes: tuple[int, ...]
    block: tuple[int, ...]
    axes: dict[str, np.ndarray]
    fixed: dict[str, float]
    wanted: frozenset[str]
    inputs: Any
    fingerprint: str
    path: str | None = None
    engine: Any = None  # a model's block engine (None: the Note's)


_COMPUTERS: "dict[tuple, _BlockComputer]" = {}
BLOCK_LOCK = threading.Lock()
"""One block is computed at a time per process (JAX already uses its cores): hold
this lock around :func:`block_computer` and the computation."""


def block_computer(job: BlockJob) -> "_BlockComputer":
    """The computer of ``job``'s blocks in this process (on its first device: a
    machine with several GPUs runs one worker per GPU; writing to ``job.path`` if
    given), compiled once and kept for its sweep's next blocks (the last four
    sweeps')."""
    key = (job.path, job.fingerprint, job.block)
    computer = _COMPUTERS.pop(key, None)
    if computer is None:
        blocks = _Blocks(job.names, job.sizes, job.block)
        path = None if job.path is None else Path(job.path)
        if job.engine is not None:
            computer = job.engine.computer(path, blocks, job.axes, job.fixed, job.wanted,
                                           write=path is not None, devices=1)
        else:
            computer = _BlockComputer(path, blocks, job.axes, job.fixed, job.wanted, job.inputs,
                                      devices=1, write=path is not None)
    _COMPUTERS[key] = computer  # most recently used last
    while len(_COMPUTERS) > 4:
        del _COMPUTERS[next(iter(_COMPUTERS))]
    return computer


# --------------------------------------------------------------------------- dry run


def _probe_write(axes: dict[str, np.ndarray], plan, block: tuple[int, ...], host) -> float:
    """Seconds to copy out and write one block (to a throwaway store in a temporary
    folder): the host side of a store sweep, which the kernel probe does not see."""
    import tempfile

    zarr = _import_zarr()
    blocks = _Blocks(tuple(axes), tuple(a.size for a in axes.values()), block)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "probe.zarr"
        _create(path, axes, {}, plan.full_names, plan.outer_names, blocks, {}, plan)
        group = zarr.open_group(str(path), mode="r+")
        arrays = {q: group[q] for q in plan.full_names + plan.outer_names}
        start = time.perf_counter()
        full_out, outer_out = _host_arrays(plan)
        _copy_out(plan, full_out, outer_out, 0, *host)
        _write_block(arrays, blocks, plan, 0, full_out, outer_out)
        return time.perf_counter() - start


@dataclasses.dataclass(frozen=True)
class DryRun:
    """What a sweep would do, without doing it (``tetherjax sweep --dry-run``).

    Examples:
        >>> import numpy as np
        >>> import tetherjax as tj
        >>> plan = tj.dry_run({"lam": np.geomspace(1e-6, 1e-3, 1000), "ea_m": np.geomspace(1, 1e3, 1000)},
        ...                   probe=False)
        >>> print(plan.n_points, plan.n_chunks, plan.shape)
        1000000 4 {'lam': 1000, 'ea_m': 1000}
    """

    shape: dict[str, int]
    n_points: int
    chunk_points: int
    n_chunks: int
    n_devices: int
    n_processes: int
    quantities: tuple[str, ...]
    result_bytes: int
    working_bytes: float
    probe_points_per_s: float | None
    seconds: float | None
    store: Path | None
    blocks_done: int

    def text(self) -> str:
        mib = 1 << 20
        shape = " × ".join(f"{n} {s:,}" for n, s in self.shape.items())
        lines = [
            f"grid: {self.n_points:,} points ({shape})",
            f"quantities: {', '.join(self.quantities)}",
            f"chunking: {self.n_chunks:,} {'blocks' if self.store else 'chunks'} "
            f"of at most {self.chunk_points:,} points",
            f"devices: {self.n_devices} per process × {self.n_processes} process(es)",
            f"results: {self.result_bytes / mib:,.1f} MiB uncompressed"
            + (f", written to {self.store} block by block" if self.store else ", held in memory"),
            f"memory: about {self.working_bytes / mib:,.0f} MiB per process "
            f"({RUNTIME_MIB:.0f} MiB runtime + working set"
            + ("" if self.store else " + the results") + ")",
        ]
        if self.store is not None and self.blocks_done:
            lines.append(f"store: {self.blocks_done:,} of {self.n_chunks:,} blocks already done")
        if self.seconds is not None:
            lines.append(
                f"time: about {self.seconds:.3g} s (probe: "
                f"{self.probe_points_per_s:.3g} points/s on {self.n_devices} device(s)"
                + (", writing one block included" if self.store else "")
                + ", compilation not included)"
            )
        return "\n".join(lines)


def dry_run(
    axes: Mapping[str, Any],
    fixed: Mapping[str, float] | None = None,
    quantities: Sequence[str] | str | None = None,
    *,
    chunk_size: int | None = None,
    store: str | os.PathLike[str] | None = None,
    devices: int | Sequence[Any] | None = None,
    probe: bool = True,
    inputs=None,
) -> DryRun:
    """Size a sweep without computing it: grid, chunking, devices, memory, and the
    time from a timed probe unless ``probe`` is False: one step of the compiled
    kernel (D chunks, after a first call that compiles it), plus, with a store, the
    time to copy out and write one block (into a throwaway store), times D.  Memory
    is estimated from :data:`RUNTIME_MIB` and :data:`XLA_BYTES_PER_POINT`.

    Args:
        axes, fixed, quantities, chunk_size, store, devices: as for :func:`sweep`.
        probe: time one compiled step (False: sizes only, nothing compiled).
        inputs: as for :func:`sweep` (physical axes).

    Returns:
        :class:`DryRun`: grid shape, points, chunks, devices, estimated memory and
            (with ``probe``) time; ``text()`` formats it as ``tetherjax sweep --dry-run`` does.

    Examples:
        >>> import numpy as np
        >>> import tetherjax as tj
        >>> plan = tj.dry_run({"lam": np.geomspace(1e-6, 1e-3, 1000), "ea_m": np.geomspace(1, 1e3, 1000)},
        ...                   probe=False)
        >>> print(plan.n_points, plan.n_chunks, plan.shape)
        1000000 4 {'lam': 1000, 'ea_m': 1000}
    """
    from .sharding import process_info, resolve_devices

    axes, fixed_values, wanted, bound = _check_inputs(axes, fixed, quantities, inputs)
    chunk = _check_chunk_size(chunk_size, wanted)
    devices = resolve_devices(devices)
    _, n_proc = process_info()
    sizes = tuple(a.size for a in axes.values())
    n_points = math.prod(sizes)
    path = None if store is None else Path(store)
    done = 0
    block = block_shape(sizes, chunk)
    if path is not None and path.exists():
        spec = _spec(axes, fixed_values, wanted, bound)
        block = _open_existing(path, spec, fingerprint(spec))
        done = len(_done(path))
    if path is not None:
        blocks = _Blocks(tuple(axes), sizes, block)
        n_chunks, chunk_points = blocks.n, math.prod(block)
        plan = _plan({n: np.empty(b) for n, b in zip(axes, block)}, wanted, 1 << 62, bound)
    else:
        plan = _plan(axes, wanted, chunk, bound)
        t = plan.tiling
        n_chunks = -(-t.n_tiles // t.m)
        chunk_points = t.m * t.t_k * t.t_l
    full = _plan(axes, wanted, chunk, bound)
    item = {q: (1 if full.meta[q][0] is None else 8) for q in full.meta}
    lam_size = axes["lam"].size if "lam" in axes else 1
    result_bytes = sum(item[q] for q in full.full_names) * n_points + sum(
        item[q] for q in full.outer_names
    ) * (n_points // lam_size)
    spectrum = bool(wanted & set(_MODE_FIELDS))
    per_point = XLA_BYTES_PER_POINT[spectrum] + 2 * sum(item[q] for q in full.full_names) + 8
    # Two steps in flight (one computing, one being copied out), D chunks each.
    working = RUNTIME_MIB * (1 << 20) + 2 * len(devices) * chunk_points * per_point
    if path is None:
        working += result_bytes
    rate = seconds = None
    if probe:
        kernel = _Kernel(plan, fixed_values, devices, None if bound is None else bound.aux)
        if path is not None:
            placed = kernel.place(
                [_block_axes(_Blocks(tuple(axes), sizes, block), plan, axes, fixed_values.get("lam", 0.0), 0)]
                * kernel.n
            )
        else:
            lam_axis = axes["lam"] if plan.lam_swept else np.array([fixed_values.get("lam", 0.0)])
            placed = kernel.place([(tuple(axes[n] for n in plan.other), lam_axis)])
        firsts = [0] * kernel.n
        import jax

        jax.block_until_ready(kernel.run(firsts, placed))  # compile
        start = time.perf_counter()
        result = jax.block_until_ready(kernel.run(firsts, placed))
        elapsed = time.perf_counter() - start
        if path is not None:
            elapsed += kernel.n * _probe_write(axes, plan, block, kernel.fetch(result)[0])
        rate = kernel.n * chunk_points / elapsed
        remaining = n_points if path is None else n_points * (1 - done / n_chunks)
        seconds = remaining / rate / n_proc
    return DryRun(
        dict(zip(axes, sizes)), n_points, chunk_points, n_chunks, len(devices), n_proc,
        tuple(q for q in full.meta if q in wanted), int(result_bytes), working, rate,
        seconds, path, done,
    )


