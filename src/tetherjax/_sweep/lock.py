"""One writer at a time on a store: an exclusive lock file beside it, ``PATH.lock``.

Two processes on one machine that run the same store sweep serialise: the second
waits (saying for whom, once) until the first is done, then resumes the store and
finds its blocks complete.  The lock is ``fcntl.flock`` on ``PATH.lock``, which
holds the owner's pid and host for the message; the kernel releases a flock when
its process dies, however it dies, so a lock left by a killed process never blocks
(a lock file whose pid is dead is simply taken over).  The file is removed on
release; a waiter that locked a file which was removed meanwhile starts again on
the new one, so that two processes never both hold the lock.

A multi-host run (``jax.distributed``) does not take the lock: its processes split
the blocks between them by index (flock is not reliable on network file systems).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import sys
import time
from collections.abc import Iterator
from pathlib import Path

POLL_S = 0.2
"""How often a waiting writer tries the lock again."""


def lock_path(store: Path) -> Path:
    return store.with_name(store.name + ".lock")


def _owner(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8").strip() or "another process"
    except OSError:
        return "another process"


@contextlib.contextmanager
def store_lock(store: Path, quiet: bool = False) -> Iterator[None]:
    """Hold the exclusive lock of ``store`` (waiting for it) inside the block."""
    path = lock_path(store)
    path.parent.mkdir(parents=True, exist_ok=True)
    told = False
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            if not told and not quiet:
                print(f"tetherjax: {store} is being written by {_owner(path)}; waiting for it",
                      file=sys.stderr, flush=True)
                told = True
            time.sleep(POLL_S)
            continue
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the holder removed the file after we opened it: start again
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode())
        yield
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
        os.close(fd)
