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
