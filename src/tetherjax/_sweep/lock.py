"""One writer at a time on a store: an exclusive lock file beside it, ``PATH.lock``.

Two processes on one machine that run the same store sweep serialise: the second
waits (saying for whom, once) until the first is done, then resumes the store and
finds its blocks complete.  The lock is ``fcntl.flock`` on ``PATH.lock``, which
holds the owner's pid and host for the message; the kernel releases a flock when
its process dies, however it dies, so a lock left by a killed process never blocks
(a lock file whose pid is dead is simply taken over).  The file is removed on
release; a waiter that locked a file which was removed meanwhile starts again on
the new one, so that two processes never both hold the lock.

The lock belongs to the store, not to how its path is spelled (issue 27): it sits
beside the *resolved* store path (:func:`os.path.realpath`), so ``s.zarr``,
``./s.zarr``, ``link/s.zarr`` and a symbolic link to ``s.zarr`` all take the same
lock and their writers serialise.  It never writes through a link: the file is
created with ``O_CREAT | O_EXCL | O_NOFOLLOW`` or, when it exists, opened with
``O_NOFOLLOW`` and checked to be a plain file with one name, so a symbolic link,
a folder, a FIFO or a hard link planted at ``PATH.lock`` is refused with one line
(:class:`LockError`) and the file it points to is left untouched.

A multi-host run (``jax.distributed``) does not take the lock: its processes split
the blocks between them by index (flock is not reliable on network file systems).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import socket
import stat
import sys
import time
from collections.abc import Iterator
from pathlib import Path

POLL_S = 0.2
"""How often a waiting writer tries the lock again."""


class LockError(ValueError):
    """A lock path that tetherjax refuses to use (a link, a folder, not a plain file)."""


def lock_path(store: str | os.PathLike[str]) -> Path:
    """``PATH.lock`` beside the resolved store path (the same for every spelling)."""
    resolved = Path(os.path.realpath(store))
    return resolved.with_name(resolved.name + ".lock")


def _owner(fd: int) -> str:
    try:
        text = os.pread(fd, 200, 0).decode("utf-8", "replace").strip()
    except OSError:
        text = ""
    return text or "another process"


def _refuse(store: Path, path: Path, what: str) -> LockError:
    return LockError(
        f"store {store}: its lock {path} {what}; tetherjax refuses to write through it "
        "(remove it if it is not yours)"
    )


def _open(store: Path, path: Path) -> int:
    """Create ``path`` (``O_EXCL``) or open the existing plain file, never following
    a link; refuse anything else."""
    flags = os.O_RDWR | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
    while True:
        try:
            return os.open(path, flags | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            pass
        try:
            fd = os.open(path, flags | os.O_NONBLOCK)  # O_NONBLOCK: a FIFO does not hang
        except FileNotFoundError:
            continue  # removed by its holder meanwhile: create it
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise _refuse(store, path, f"is a symbolic link (to {os.readlink(path)})") from None
            if exc.errno == errno.EISDIR:
                raise _refuse(store, path, "is a folder") from None
            raise
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode) or info.st_nlink != 1:
            os.close(fd)
            what = "is not a plain file" if not stat.S_ISREG(info.st_mode) else (
                f"has {info.st_nlink} names (a hard link)")
            raise _refuse(store, path, what)
        return fd


def _check_before_open(store: Path, path: Path) -> None:
    """The one-line refusals, before a file is opened (and before any waiting)."""
    if path.is_symlink():
        raise _refuse(store, path, f"is a symbolic link (to {os.readlink(path)})")
    if path.is_dir():
        raise _refuse(store, path, "is a folder")


@contextlib.contextmanager
def store_lock(store: str | os.PathLike[str], quiet: bool = False) -> Iterator[None]:
    """Hold the exclusive lock of ``store`` (waiting for it) inside the block.

    Raises :class:`LockError` if ``PATH.lock`` is a symbolic link, a folder or not a
    plain file with one name (nothing is written to it)."""
    store = Path(store)
    path = lock_path(store)
    path.parent.mkdir(parents=True, exist_ok=True)
    _check_before_open(store, path)
    told = False
    while True:
        fd = _open(store, path)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = _owner(fd)
            os.close(fd)
            if not told and not quiet:
                print(f"tetherjax: {store} is being written by {owner}; waiting for it",
                      file=sys.stderr, flush=True)
                told = True
            time.sleep(POLL_S)
            continue
        try:
            same = os.fstat(fd).st_ino == os.lstat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the holder removed the file after we opened it: start again
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode(), 0)
        yield
    finally:
        # Remove the file only if it is still ours (never a name planted meanwhile).
        with contextlib.suppress(FileNotFoundError):
            if os.lstat(path).st_ino == os.fstat(fd).st_ino:
                os.unlink(path)
        os.close(fd)
