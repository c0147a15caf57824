"""Atomic output files: written under a temporary name in the same folder and renamed
into place on success (:func:`os.replace` is atomic within a file system), so that a
file at its final name is always complete.  A failed write (a full disk, Ctrl-C, a
crash) leaves the previous file, if any, untouched and removes the temporary one.
Every NetCDF and PNG file tetherjax writes goes through :func:`atomic_output`."""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
from collections.abc import Iterator
from pathlib import Path


class OutputError(ValueError):
    """A destination that cannot be written (reported before any computing)."""


def check_writable_folder(folder: str | os.PathLike[str], what: str) -> None:
    """Refuse a destination folder that exists as something else, or whose nearest
    existing ancestor is not a writable folder (before anything is computed).
    ``what`` names the option in the message, e.g. ``"-o/--output"``."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"{what} {folder}: exists and is not a folder")
    ancestor = folder
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputError(f"{what} {folder}: {ancestor} is not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputError(f"{what} {folder}: {ancestor} is not writable")


def temporary_name(path: Path) -> Path:
    """``DIR/.NAME.PID.tmp.SUFFIX``: hidden, unique per process, same suffix (so that
    writers that infer the format from the suffix, e.g. matplotlib, still do)."""
    return path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write; rename it to ``path`` if the block succeeds.

    A failure of the writer becomes an :class:`OSError` whose message names
    ``path`` and, where the file system is (nearly) full, says so: the NetCDF
    library reports a full disk as ``RuntimeError: NetCDF: HDF error``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, (OSError, RuntimeError)):
            raise OSError(getattr(exc, "errno", None) or errno.EIO, _reason(path, exc)) from None
        raise


def _reason(path: Path, exc: BaseException) -> str:
    try:
        free = shutil.disk_usage(path.parent).free
    except OSError:
        free = None
    text = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
    full = getattr(exc, "errno", None) == errno.ENOSPC or (free is not None and free < 1 << 20)
    if full:
        where = f"{free:,} bytes free" if free is not None else "no space left"
        return f"could not write {path}: {text} (the disk is full: {where}); nothing was written there"
    return f"could not write {path}: {text}; nothing was written there"
