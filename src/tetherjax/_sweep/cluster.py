"""Sweeps on a Dask cluster (``tj.sweep(..., store=PATH, client=...)``,
``tetherjax sweep FILE --store PATH --scheduler ADDRESS|local:N``): every block of the
store is one task.

Who does what.  The *client* process (the one that calls :func:`tetherjax.sweep`)
plans the sweep, creates or resumes the store exactly as a sweep on one machine does
(its lock, fingerprint, manifest and the verification of the blocks already marked:
:mod:`tetherjax._sweep.store`), submits one task per block that is not done, shows
the progress as tasks finish, and checks at the end that every block has its marker.
A *task* runs on a worker: it computes its block with the same jitted chunk kernel
as a sweep in one process (:class:`tetherjax._sweep.store._BlockComputer`, compiled
once per worker process and kept for the next block), writes the block's chunks and
then its completion marker.  Hence:

- the same bits: every block is computed by the same program, whichever process runs
  it, so the store equals one written by one process, byte for byte;
- lost workers: the scheduler runs a lost worker's tasks again on another worker (a
  task lost with 3 workers, Dask's ``distributed.scheduler.allowed-failures``, fails
  the run with one line; the blocks done are kept).  A block is done only once its
  marker is in place, and a task first removes whatever a killed task left of its
  block, so a task that died mid-write is redone from nothing;
- a lost client: the blocks whose markers are in place are kept; the same call (or
  command) resumes the rest.  Tasks of the lost client that were still running write
  the same bytes; ``tetherjax verify PATH`` checks every block afterwards;
- load balancing is the scheduler's (a slow worker takes fewer tasks), and workers
  may join or leave while the sweep runs.

Workers need tetherjax installed, the same version as the client (checked when the
client connects, and by every task), and the store's folder at the same path (a
shared file system).  A worker process computes one block at a time with all the
cores it has (a lock; XLA spreads the block over them) and writes the previous one
meanwhile, so it wants two task threads: ``dask worker ADDRESS --nthreads 2
--nworkers K`` on a machine of C cores (K = 1, or one per socket or GPU); ``local:N``
starts N such worker processes on this machine, each pinned to its own share of the
cores so that they do not oversubscribe them (connecting and these checks:
:mod:`tetherjax._cluster.client`).  A worker's
JAX compilation cache follows its environment (``JAX_COMPILATION_CACHE_DIR``; local
workers inherit the client's).
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from pathlib import Path
from typing import Any

from .._cluster.client import ClusterError, import_distributed, session
from .store import BLOCK_LOCK, block_computer

# --------------------------------------------------------------------------- the tasks


@dataclasses.dataclass(frozen=True)
class _Job:
    """A store sweep's blocks, as the workers see it: what computes any block, and the
    client's tetherjax version."""

    blocks: Any  # tetherjax._sweep.store.BlockJob, with the store's path
    version: str


def _check_version(job: _Job) -> None:
    from .. import __version__

    if __version__ != job.version:
        raise ClusterError(f"this worker has tetherjax {__version__}, the client {job.version}: "
                           "install the same version on every worker")


def _block_problem(path: Path, blocks, full, outer, index: int) -> str | None:
    """Why block ``index``'s marker and chunks do not verify (None: they do)."""
    from . import integrity
    from .store import DONE

    marker = path / DONE / str(index)
    if not marker.is_file():
        return "no marker"
    try:
        data = integrity.parse_marker(marker)
    except integrity.MarkerError as exc:
        return str(exc)
    return integrity.check_block(path, blocks, index, full, outer, data)


def block_task(index: int, job: _Job) -> int:
    """A worker's task: compute block ``index`` of ``job``'s store and write it, then
    its marker (unless a verified marker is already there: a task run again after
    its worker was lost once it had finished).  Returns the block's points."""
    from .store import _discard

    _check_version(job)
    with BLOCK_LOCK:
        computer = block_computer(job.blocks)
        path, blocks, plan = computer.path, computer.blocks, computer.plan
        if _block_problem(path, blocks, plan.full_names, plan.outer_names, index) is None:
            return blocks.points(index)
        _discard(path, blocks, index, plan.full_names, plan.outer_names)
        hosted = computer.host(*computer.dispatch([index]))
    # Written outside the lock: with two task threads, a worker computes the next
    # block while this one is written (as a sweep in one process overlaps them).
    return computer.write_host(hosted)


def verify_task(indices: list[int], job: _Job) -> dict[int, str]:
    """A worker's task: the blocks of ``indices`` that do not verify, with why (from
    the store's own layout: no kernel is compiled for it)."""
    from .store import _layout

    _check_version(job)
    path = Path(job.blocks.path)
    blocks, full, outer = _layout(path)
    out = {}
    for i in indices:
        why = _block_problem(path, blocks, full, outer, i)
        if why is not None:
            out[i] = why
    return out


def run_blocks(client: Any, path: Path, blocks, axes, fixed, wanted, inputs, todo: list[int],
               quiet: bool, engine=None) -> None:
    """Compute blocks ``todo`` of the store at ``path`` on the Dask cluster of
    ``client`` (see the module's docstring), with a progress bar over the whole store."""
    from .. import __version__
    from .store import DONE, BlockJob, _layout, _remove_partial_writes, _spec, fingerprint
    from .tiles import _progress

    distributed = import_distributed()
    with session(client, quiet) as connected:
        work = BlockJob(blocks.names, blocks.sizes, blocks.block, dict(axes), dict(fixed),
                        frozenset(wanted), inputs,
                        fingerprint(_spec(axes, fixed, wanted, inputs, engine)),
                        os.path.abspath(path), engine)
        job = _Job(work, __version__)
        [shared] = connected.scatter([job], broadcast=True, hash=False)
        # Keys name the sweep, this run and the block (the dashboard shows them); a run
        # of its own, so that an earlier run's failed task is not its answer.
        run = os.urandom(4).hex()
        keys = [f"tetherjax-block-{work.fingerprint[:12]}-{run}-{i}" for i in todo]
        total = sum(blocks.points(i) for i in range(blocks.n))
        initial = total - sum(blocks.points(i) for i in todo)
        n_workers = len(connected.scheduler_info().get("workers", {}))
        start = time.monotonic()
        futures = connected.map(block_task, todo, job=shared, key=keys)
        with _progress(total, quiet, 1, initial, where=f" on {n_workers} Dask worker(s)") as bar:
            _wait(distributed, connected, futures, todo, path, bar.update)
            # The workers check every block of this run against its marker (a task of
            # a killed earlier client may have interfered); a bad block is done again.
            for _ in range(VERIFY_ROUNDS):
                groups = [todo[i : i + VERIFY_GROUP] for i in range(0, len(todo), VERIFY_GROUP)]
                checks = connected.map(verify_task, groups, job=shared, pure=False)
                bad = {}
                _wait(distributed, connected, checks, groups, path, lambda r: bad.update(r))
                if not bad:
                    break
                redo = sorted(bad)
                if not quiet:
                    print(f"tetherjax: {len(redo):,} blocks of {path} did not verify after the "
                          f"run (block {redo[0]}: {bad[redo[0]]}); computing them again",
                          file=sys.stderr, flush=True)
                futures = connected.map(block_task, redo, job=shared, pure=False)
                _wait(distributed, connected, futures, redo, path, lambda _: None)
            else:
                raise ClusterError(f"{len(bad):,} blocks of {path} still do not verify after "
                                   f"{VERIFY_ROUNDS} rounds (block {min(bad)}): is another "
                                   "process writing this store?")
        # A worker killed mid-write leaves Zarr's temporary beside the chunk it was
        # writing, or a marker's temporary (its task was redone elsewhere): now that
        # every task is finished, no writer of this run is active.
        _, full, outer = _layout(path)
        _remove_partial_writes(path, full + outer)
        for tmp in (path / DONE).glob(".*.tmp"):
            tmp.unlink(missing_ok=True)
        if not quiet:
            seconds = time.monotonic() - start
            points = total - initial
            print(f"tetherjax: {len(todo):,} block(s) ({points:,} points) on {n_workers} Dask "
                  f"worker(s) in {seconds:.1f} s", file=sys.stderr, flush=True)


VERIFY_ROUNDS = 3
VERIFY_GROUP = 64
"""Blocks per verification task."""


def _wait(distributed, client, futures, labels, path: Path, each) -> None:
    """Wait for ``futures`` as they finish, ``each(result)``; the first failure
    cancels the rest and is raised (:func:`_task_failure`)."""
    label_of = {f.key: label for f, label in zip(futures, labels)}
    try:
        for future in distributed.as_completed(futures):
            if future.status != "finished":
                raise _task_failure(future, label_of[future.key], path)
            each(future.result())
    except BaseException:
        client.cancel(futures)
        raise


def _task_failure(future: Any, index: Any, path: Path) -> BaseException:
    """A failed block task as the error to raise: an OSError from the store as it is
    (the caller names the store), a task lost with its workers as one line."""
    exc = future.exception()
    from distributed import KilledWorker

    if isinstance(exc, KilledWorker):
        return ClusterError(
            f"block {index} of {path}: its task was lost with its worker too often (Dask's "
            "distributed.scheduler.allowed-failures); the blocks done are kept: run the same "
            "command again to resume")
    return exc
