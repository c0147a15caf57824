"""Self-verifying store blocks: the checksums in a block's completion marker.

A block's marker (``PATH/.tetherjax/done/<index>``) holds, beside the block's counts
(points, valid, stable), the CRC-32 of every chunk file the block wrote, and a
SHA-256 of the marker's own content.  A block counts as done only if its marker
parses, its digest matches, its counts are possible for its size, and every chunk
file it names is present with the recorded CRC (or, for a chunk that Zarr did not
write because it held only the fill value, still absent).  Anything else is a *bad*
block, which a resumed run computes again (its chunk files removed first), so that
the store ends byte-identical to an uninterrupted run.

Why not Zarr's own checksum.  Zarr 3 offers a ``crc32c`` bytes-to-bytes codec
(``zarr.codecs.Crc32cCodec``, Zarr format 3; ``numcodecs.CRC32C`` for format 2)
that appends a checksum to every chunk and raises on a mismatch *when the chunk is
read*.  It cannot tell that a chunk is missing: Zarr reads a missing chunk as the
fill value (NaN, or False for the booleans), which is exactly the silent failure to
catch (zarr-python issue 587).  Checksums of the chunk files, recorded with the
block that wrote them, catch deletion and corruption alike, cost one read of the
files, need no codec at read time (any Zarr reader still opens the store), and keep
the store's format unchanged.

The manifest (issue 27).  Markers cover the data chunks only; what turns those bytes
into numbers lies elsewhere: the coordinate arrays' chunks, every array's metadata
(``.zarray``: dtype, shape, chunks, fill value, order, compressor, filters) and
attributes (``.zattrs``: ``_ARRAY_DIMENSIONS``, units, and any ``scale_factor``,
``add_offset``, ``_FillValue``, ``missing_value`` or ``calendar`` xarray would
apply), and the consolidated copy of all of them (``.zmetadata``) that
``xarray.open_zarr`` actually reads.  A flipped byte in ``lam/0``, ``"<f8"`` turned
into ``">f8"``, or a ``scale_factor`` added to ``.zmetadata`` leaves every marker
intact and every number wrong.  So a new store gets ``PATH/.tetherjax/manifest.json``,
written once, in the store's temporary folder before it is renamed into place (so
it exists whenever the store does): every Zarr metadata document of the store as
parsed JSON, the SHA-256 of every coordinate chunk, and a digest of both.
:func:`check_manifest` compares the store with it, property by property, and names
each difference (the document, hence the array, and the property or the chunk).
Every property is compared, not only those that change decoded values: nothing
tetherjax does after creation writes metadata, so any difference is a change made
by someone else.  The store format is Zarr 2 (written by zarr-python 3 with
``zarr_format=2``): chunk keys ``NAME/i.j`` and metadata ``NAME/.zarray``,
``NAME/.zattrs``, ``.zgroup``, ``.zattrs``, ``.zmetadata``; the manifest records any
``zarr.json`` (Zarr 3) documents the same way.
"""

from __future__ import annotations

import hashlib
import json
import os
import zlib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

MARKER_FORMAT = 2
"""Version of the marker content: 2 = counts + chunk CRCs + digest (issue 11)."""

MANIFEST_FORMAT = 1
"""Version of the manifest content: 1 = metadata documents + coordinate SHA-256s (issue 27)."""

MANIFEST_ATTR = "tetherjax_manifest"
"""Root attribute of a store that has a manifest (its value: :data:`MANIFEST_FORMAT`),
so that a deleted manifest is told from a store made before manifests existed."""

METADATA_NAMES = frozenset({".zarray", ".zattrs", ".zgroup", ".zmetadata", "zarr.json"})
"""File names of Zarr metadata documents (format 2, and format 3's ``zarr.json``)."""

CONSOLIDATED = ".zmetadata"
"""The consolidated metadata of a Zarr 2 store: what ``xarray.open_zarr`` reads."""


class MarkerError(ValueError):
    """A completion marker that cannot be trusted; the message says why."""


def chunk_keys(blocks, index: int, full: Iterable[str], outer: Iterable[str]) -> list[str]:
    """The chunk files (``VARIABLE/i.j.k``, relative to the store) that block
    ``index`` writes: one chunk of every λ-dependent variable, and one of every λ-free
    variable if the block is at the first λ position (or there is no λ axis)."""
    position = [int(j) for j in _unravel(index, blocks.counts)]
    keys = [f"{q}/" + ".".join(map(str, position)) for q in full]
    names = blocks.names
    lam = names.index("lam") if "lam" in names else None
    if lam is None or position[lam] == 0:
        rest = [p for d, p in enumerate(position) if d != lam]
        keys += [f"{q}/" + (".".join(map(str, rest)) if rest else "0") for q in outer]
    return keys


def _unravel(index: int, counts: tuple[int, ...]) -> list[int]:
    out = []
    for n in reversed(counts):
        out.append(index % n)
        index //= n
    return out[::-1]


def crc(path: Path) -> str | None:
    """CRC-32 of a file as 8 hex digits, or None if there is no such file."""
    try:
        with open(path, "rb") as f:
            value = 0
            while chunk := f.read(1 << 20):
                value = zlib.crc32(chunk, value)
    except FileNotFoundError:
        return None
    return f"{value & 0xFFFFFFFF:08x}"


def _digest(body: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def marker_text(counts: dict[str, int], chunks: dict[str, str | None]) -> str:
    """The marker's content: counts, chunk CRCs and the digest of both."""
    body = {"format": MARKER_FORMAT, **counts, "chunks": chunks}
    return json.dumps(body | {"sha256": _digest(body)}, sort_keys=True)


def record(store: Path, keys: Iterable[str]) -> dict[str, str | None]:
    """The CRCs of the chunk files ``keys`` as they are now (None: absent)."""
    return {k: crc(store / k) for k in keys}


def parse_marker(file: Path) -> dict[str, Any]:
    """A marker's content, or :class:`MarkerError` naming the file and the reason."""
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise MarkerError(f"marker {file} cannot be parsed ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict):
        raise MarkerError(f"marker {file} cannot be parsed (not a JSON object)")
    if data.get("format") != MARKER_FORMAT or "chunks" not in data:
        raise MarkerError(
            f"marker {file} has no chunk checksums (written by an older tetherjax): "
            "its block cannot be verified"
        )
    body = {k: v for k, v in data.items() if k != "sha256"}
    if data.get("sha256") != _digest(body):
        raise MarkerError(f"marker {file} was edited: its digest does not match its content")
    return data


def check_block(store: Path, blocks, index: int, full, outer, data: dict[str, Any]) -> str | None:
    """Why block ``index`` (with parsed marker ``data``) is not intact, or None."""
    points = blocks.points(index)
    if data.get("points") != points:
        return f"its marker counts {data.get('points')!r} points, the block has {points}"
    for name in ("valid", "stable"):
        value = data.get(name, 0)
        if not (isinstance(value, int) and 0 <= value <= points):
            return f"its marker counts {name} = {value!r} of {points} points"
    expected = chunk_keys(blocks, index, full, outer)
    chunks = data["chunks"]
    if not isinstance(chunks, dict) or sorted(chunks) != sorted(expected):
        return "its marker lists other chunks than the block writes"
    for key in expected:
        now = crc(store / key)
        if now != chunks[key]:
            if now is None:
                return f"chunk {key} is missing"
            if chunks[key] is None:
                return f"chunk {key} should be absent (fill value only) but exists"
            return f"chunk {key} is damaged (CRC-32 {now}, recorded {chunks[key]})"
    return None


def scan_markers(folder: Path, n_blocks: int) -> tuple[dict[int, Path], dict[str, str]]:
    """The marker files of blocks 0..n_blocks-1, and the other entries of the folder
    (name: why it is not a marker): stray indices, foreign files.  Temporary files
    of an interrupted marker write (``.N.PID.tmp``) are neither."""
    markers, stray = {}, {}
    for entry in os.scandir(folder):
        name = entry.name
        if name.startswith(".") and name.endswith(".tmp"):
            continue
        if name.isdigit() and entry.is_file():
            if int(name) < n_blocks:
                markers[int(name)] = Path(entry.path)
            else:
                stray[name] = f"block {int(name)} does not exist (the store has {n_blocks} blocks)"
        else:
            stray[name] = "not a block marker"
    return markers, stray


# --------------------------------------------------------------------------- manifest


def _relative_files(root: Path, folder: Path) -> dict[str, Path]:
    """Every file below ``folder`` by its key relative to ``root`` (``/``-separated);
    links to folders are not followed."""
    out = {}
    for here, _, names in os.walk(folder):
        for name in names:
            path = Path(here) / name
            out[path.relative_to(root).as_posix()] = path
    return out


def metadata_documents(store: Path, skip: str) -> dict[str, Path]:
    """The store's Zarr metadata documents (key: path): the root group's and those of
    every folder in it (its arrays; a sweep store has no nested groups), leaving out
    the folder ``skip``.  Found by name, so chunk folders are never listed."""
    out = {}
    for entry in sorted(os.scandir(store), key=lambda e: e.name):
        if entry.name in METADATA_NAMES and not entry.is_dir(follow_symlinks=False):
            out[entry.name] = Path(entry.path)
        elif entry.is_dir(follow_symlinks=False) and entry.name != skip:
            for name in sorted(METADATA_NAMES):
                if os.path.lexists(path := Path(entry.path) / name):
                    out[f"{entry.name}/{name}"] = path
    return out


def sha256(path: Path) -> str | None:
    """SHA-256 of a file as hex digits, or None if there is no such file."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            while chunk := f.read(1 << 20):
                h.update(chunk)
    except FileNotFoundError:
        return None
    return h.hexdigest()


def _coordinate_chunks(store: Path, coordinates: Iterable[str]) -> dict[str, Path]:
    out = {}
    for name in coordinates:
        out |= {k: p for k, p in _relative_files(store, store / name).items() if p.name not in METADATA_NAMES}
    return out


def _read_json(path: Path) -> Any:
    return json.loads(path.read_text(encoding="utf-8"))


def write_manifest(store: Path, meta: str, coordinates: Iterable[str]) -> None:
    """Write ``STORE/META/manifest.json`` for a store whose metadata are complete:
    its metadata documents, the SHA-256 of every chunk of the arrays ``coordinates``,
    and the digest of both.  The file is created new (``O_EXCL | O_NOFOLLOW``, so
    never through a link), then renamed to its name (atomic)."""
    body = {
        "format": MANIFEST_FORMAT,
        "metadata": {k: _read_json(p) for k, p in sorted(metadata_documents(store, meta).items())},
        "coordinates": {k: sha256(p) for k, p in sorted(_coordinate_chunks(store, coordinates).items())},
    }
    text = json.dumps(body | {"sha256": _digest(body)}, sort_keys=True)
    final = store / meta / "manifest.json"
    tmp = final.with_name(f".manifest.json.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0), 0o644)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, final)


def read_manifest(store: Path, meta: str) -> dict[str, Any] | None:
    """The store's manifest, None if it has none, or :class:`MarkerError` naming the
    manifest and why it cannot be trusted (unparseable, another format, edited)."""
    file = store / meta / "manifest.json"
    if not os.path.lexists(file):
        return None
    try:
        data = _read_json(file)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise MarkerError(f"manifest {file} cannot be parsed ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise MarkerError(f"manifest {file} is not a tetherjax manifest of format {MANIFEST_FORMAT}")
    body = {k: v for k, v in data.items() if k != "sha256"}
    if data.get("sha256") != _digest(body):
        raise MarkerError(f"manifest {file} was edited: its digest does not match its content")
    return data


_ABSENT = object()


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True)


def _diff(now: Any, then: Any, path: tuple[str, ...] = ()) -> list[tuple[tuple[str, ...], Any, Any]]:
    """The leaves where two JSON documents differ: (key path, now, recorded); a list
    is one leaf (a reversed ``_ARRAY_DIMENSIONS`` is one difference)."""
    if isinstance(now, dict) and isinstance(then, dict):
        out = []
        for k in sorted(set(now) | set(then), key=str):
            out += _diff(now.get(k, _ABSENT), then.get(k, _ABSENT), (*path, str(k)))
        return out
    if now is _ABSENT or then is _ABSENT or _canonical(now) != _canonical(then):
        return [(path, now, then)]
    return []


def _shown(value: Any) -> str:
    if value is _ABSENT:
        return "absent"
    text = _canonical(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _subject(document: str) -> str:
    """``X/.zattrs`` -> ``array X: attribute ``; ``lam/.zarray`` -> ``array lam: ``;
    ``.zattrs`` -> ``store: attribute ``."""
    folder, _, name = document.rpartition("/")
    what = {".zattrs": "attribute ", ".zgroup": "group "}.get(name, "")
    return f"array {folder}: {what}" if folder else f"store: {what}"


def _document_differences(document: str, now: Any, then: Any) -> list[str]:
    lines = []
    for path, a, b in _diff(now, then):
        where = f"{document}"
        if document == CONSOLIDATED and len(path) >= 2 and path[0] == "metadata":
            # The consolidated copy of another document: name that document.
            where, path = f"{path[1]} in {CONSOLIDATED}", path[2:]
            subject = _subject(where.split(" ")[0])
        else:
            subject = _subject(document)
        prop = ".".join(path) if path else "content"
        lines.append(f"{subject}{prop} is {_shown(a)}, created {_shown(b)} ({where})")
    return lines


def missing_document(key: str) -> str:
    hint = " (the consolidated metadata that xarray.open_zarr reads)" if key == CONSOLIDATED else ""
    return f"{key} is missing{hint}"


def check_manifest(store: Path, meta: str, manifest: dict[str, Any], coordinates: Iterable[str]) -> list[str]:
    """Every difference between the store and its ``manifest``, one line each naming
    the document (so the array) and the property, or the coordinate chunk."""
    lines = []
    recorded = manifest.get("metadata", {})
    documents = metadata_documents(store, meta)
    for key in sorted(set(recorded) | set(documents)):
        if key not in documents:
            lines.append(missing_document(key))
            continue
        if key not in recorded:
            lines.append(f"{key} was added (the store was created without it)")
            continue
        try:
            now = _read_json(documents[key])
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            lines.append(f"{key} cannot be parsed ({type(exc).__name__}: {exc})")
            continue
        lines += _document_differences(key, now, recorded[key])
    chunks = manifest.get("coordinates", {})
    present = _coordinate_chunks(store, coordinates)
    for key in sorted(set(chunks) | set(present)):
        array = key.split("/")[0]
        if key not in present:
            lines.append(f"coordinate {array}: chunk {key} is missing")
        elif key not in chunks:
            lines.append(f"coordinate {array}: file {key} was added (the store was created without it)")
        elif (now := sha256(present[key])) != chunks[key]:
            lines.append(f"coordinate {array}: chunk {key} is damaged (SHA-256 {now[:12]}..., "
                         f"created {chunks[key][:12]}...)")
    return lines
