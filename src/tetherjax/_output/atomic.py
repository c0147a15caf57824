"""Atomic output files: written under a temporary name in the same folder and renamed
into place on success (:func:`os.replace` is atomic within a file system), so that a
file at its final name is always complete.  A failed write (a full disk, Ctrl-C, a
crash) leaves the previous file, if any, untouched and removes the temporary one.
Every NetCDF and PNG file tetherjax writes goes through :func:`atomic_output`, and
every small file (a store's block markers, a cached table) through
:func:`replace_atomically`.

Links (issue 27).  Nothing is ever written through a symbolic link planted in the
output folder.  A temporary is created by :func:`tempfile.mkstemp` in the
destination folder (``O_CREAT | O_EXCL | O_NOFOLLOW``, a random part in its name
``.NAME.PID.XXXXXXXX.tmp.SUFFIX``), so no name can be planted for it beforehand, and
it is checked to be the same plain file when its writer is done.  A *final* name
that is a symbolic link is replaced itself: :func:`os.replace` renames over the
link, never following it, so the link's target is left untouched and the output
folder then holds the new file (the summary lists it as replaced).

Names (issue 27).  :func:`check_output_names` refuses, before anything is computed,
a destination whose name or whose temporary's name is longer than the file system
allows (``ENAMETOOLONG``), so a long sweep name fails in a second, not after the
sweep.

Ctrl-C (issue 25).  :func:`write_netcdf_atomically` runs the NetCDF writer in a
worker thread while the main thread waits for it: Python delivers Ctrl-C (and the
CLI's SIGTERM) to the main thread only, so the signal interrupts the wait, the
temporary is removed and the command exits 130, instead of arriving inside
xarray's writer, between the acquisitions of its combined HDF5/NetCDF lock, where
the writer's own clean-up then waits for ever on the lock it still holds.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import stat
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")

RANDOM_CHARACTERS = 8
"""Length of the random part :func:`tempfile.mkstemp` puts in a temporary's name."""


class OutputError(ValueError):
    """A destination that cannot be written (reported before any computing)."""


class WriteError(OSError):
    """A write that failed; its text (``str``) is the one-line message, naming the
    file, without Python's ``[Errno N]`` prefix."""

    def __str__(self) -> str:
        return str(self.strerror)


def check_writable_folder(folder: str | os.PathLike[str], what: str) -> None:
    """Refuse a destination folder that exists as something else, or whose nearest
    existing ancestor is not a writable folder (before anything is computed).
    ``what`` names the option in the message, e.g. ``"-o/--output"``."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"{what} {folder}: exists and is not a folder")
    ancestor = _existing_ancestor(folder)
    if not ancestor.is_dir():
        raise OutputError(f"{what} {folder}: {ancestor} is not a folder")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputError(f"{what} {folder}: {ancestor} is not writable")


def _existing_ancestor(path: Path) -> Path:
    ancestor = path
    while not os.path.lexists(ancestor) and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    return ancestor


# --------------------------------------------------------------------------- names


def _prefix(path: Path) -> str:
    return f".{path.stem}.{os.getpid()}."


def _suffix(path: Path) -> str:
    # The final suffix stays last, so that writers that infer the format from it
    # (matplotlib) still do.
    return f".tmp{path.suffix}"


def temporary_pattern(path: Path) -> Path:
    """The name a temporary of ``path`` gets, with ``X`` for its random part (for
    length checks; :func:`atomic_output` makes the real one)."""
    return path.with_name(_prefix(path) + "X" * RANDOM_CHARACTERS + _suffix(path))


def _limit(folder: Path, name: str, default: int) -> int:
    try:
        return os.pathconf(folder, name)
    except (OSError, ValueError):
        return default


def _shown(name: str) -> str:
    return name if len(name) <= 48 else f"{name[:24]}…{name[-16:]}"


def check_names(paths: Iterable[str | os.PathLike[str]], what: str) -> None:
    """Refuse (:class:`OutputError`, before anything is computed) a path that the file
    system cannot hold: a component longer than its ``NAME_MAX`` bytes or a whole
    path longer than ``PATH_MAX`` (both read from the nearest existing folder).
    ``what`` names the option or key in the message."""
    for raw in paths:
        path = Path(os.path.abspath(raw))
        ancestor = _existing_ancestor(path)
        name_max = _limit(ancestor, "PC_NAME_MAX", 255)
        path_max = _limit(ancestor, "PC_PATH_MAX", 4096)
        for part in path.relative_to(ancestor).parts:
            size = len(os.fsencode(part))
            if size > name_max:
                raise OutputError(
                    f"{what}: the name {_shown(part)!r} ({size} bytes) is longer than the "
                    f"{name_max} bytes a file name may have in {ancestor}: choose a shorter name"
                )
        size = len(os.fsencode(str(path)))
        if size >= path_max:
            raise OutputError(
                f"{what}: the path {_shown(str(path))!r} ({size} bytes) is longer than the "
                f"{path_max - 1} bytes a path may have: choose a shorter name or folder"
            )


def check_output_names(paths: Iterable[str | os.PathLike[str]], what: str) -> None:
    """:func:`check_names` of output files and of the temporaries they are written to
    (a name that fits but leaves no room for its temporary's is refused too)."""
    paths = [Path(p) for p in paths]
    check_names(paths, what)
    for path in paths:
        try:
            check_names([temporary_pattern(path)], what)
        except OutputError:
            tmp = temporary_pattern(path).name
            raise OutputError(
                f"{what}: the name {_shown(path.name)!r} ({len(os.fsencode(path.name))} bytes) "
                f"leaves no room for its temporary {_shown(tmp)!r} ({len(os.fsencode(tmp))} bytes; "
                f"at most {_limit(_existing_ancestor(path), 'PC_NAME_MAX', 255)}): choose a shorter name"
            ) from None


# --------------------------------------------------------------------------- writing


def _umask() -> int:
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    return 0o022


def _temporary(path: Path) -> tuple[int, Path]:
    """A new, empty temporary file for ``path`` in its folder (``O_EXCL``, not
    following links), with the permissions a plain new file would get."""
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=_prefix(path), suffix=_suffix(path))
    try:
        os.fchmod(fd, 0o666 & ~_umask())
    except BaseException:
        os.close(fd)
        os.unlink(name)
        raise
    return fd, Path(name)


def _same_file(tmp: Path, created: os.stat_result) -> bool:
    try:
        now = os.lstat(tmp)
    except FileNotFoundError:
        return False
    return stat.S_ISREG(now.st_mode) and (now.st_dev, now.st_ino) == (created.st_dev, created.st_ino)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write; rename it to ``path`` if the block succeeds.

    The temporary is a new file made for this write (see the module's text on
    links); if it is no longer that file when the block ends (replaced by a link,
    say), nothing is renamed.  A failure of the writer becomes a
    :class:`WriteError` whose message names ``path`` and, where the file system is
    (nearly) full, says so and how much is free: the NetCDF library reports a full
    disk as ``RuntimeError: NetCDF: HDF error``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = _temporary(path)
    except OSError as exc:
        raise WriteError(exc.errno or errno.EIO, failure_message(path, exc)) from None
    try:
        created = os.fstat(fd)
    finally:
        os.close(fd)
    try:
        yield tmp
        if not _same_file(tmp, created):
            raise WriteError(errno.EEXIST, f"could not write {path}: its temporary {tmp} was "
                             "replaced while it was written; nothing was written there")
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            if _same_file(tmp, created):
                tmp.unlink()
        if isinstance(exc, (OSError, RuntimeError)) and not isinstance(exc, WriteError):
            raise WriteError(getattr(exc, "errno", None) or errno.EIO, failure_message(path, exc)) from None
        raise


def replace_atomically(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` through a new temporary in its folder, written by
    its descriptor (never reopened by name) and renamed into place.  A failure
    raises the :class:`OSError` itself (the caller names the context) and leaves
    no temporary."""
    path = Path(path)
    fd, tmp = _temporary(path)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def run_in_worker(write: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``write(*args, **kwargs)`` in a daemon thread, waited for by this one.

    From the main thread, a signal that Python turns into an exception
    (KeyboardInterrupt, the CLI's Terminated) then interrupts the wait and
    propagates from here at once, and never lands inside the writer (whose library
    may hold locks it cannot release when interrupted halfway).  The abandoned
    writer finishes into its temporary, which the caller has removed; the CLI
    leaves the process at once.  From any other thread, ``write`` runs in place."""
    if threading.current_thread() is not threading.main_thread():
        return write(*args, **kwargs)
    outcome: dict[str, Any] = {}

    def target() -> None:
        try:
            outcome["value"] = write(*args, **kwargs)
        except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
            outcome["error"] = exc

    worker = threading.Thread(target=target, name="tetherjax-writer", daemon=True)
    worker.start()
    while worker.is_alive():
        worker.join(0.1)
    if "error" in outcome:
        raise outcome.pop("error")
    return outcome["value"]


def write_netcdf_atomically(ds: Any, path: str | os.PathLike[str], **kwargs: Any) -> Path:
    """``ds.to_netcdf`` (``kwargs`` passed on) into a temporary renamed to ``path``,
    the writer in a worker thread so that Ctrl-C stops it cleanly (see the module's
    text).  Returns ``path``."""
    path = Path(path)
    with atomic_output(path) as tmp:  # a full disk leaves nothing at the final name
        run_in_worker(ds.to_netcdf, tmp, **kwargs)
    return path


def failure_message(path: Path, exc: BaseException, what: str = "",
                    kept: str = "nothing was written there") -> str:
    """One line on a failed write to ``path`` (``what`` before it, e.g. "the store"):
    the error, and on a (nearly) full disk how much is free, then ``kept``."""
    try:
        free = shutil.disk_usage(_existing_ancestor(path.parent)).free
    except OSError:
        free = None
    text = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
    label = f"{what} {path}" if what else str(path)
    code = getattr(exc, "errno", None)
    full = code in (errno.ENOSPC, errno.EDQUOT) or (free is not None and free < 1 << 20)
    if full:
        where = f"{free:,} bytes free" if free is not None else "no space left"
        return f"could not write {label}: {text} (the disk is full: {where}); {kept}"
    return f"could not write {label}: {text}; {kept}"
