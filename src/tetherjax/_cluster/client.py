"""A Dask cluster for tetherjax's long runs (``client=`` of :func:`tetherjax.sweep`,
:func:`tetherjax.risk` and the criticality map; ``--scheduler`` on the command line):
what a ``client`` argument may be, connecting to it (or starting ``local:N`` worker
processes here, each pinned to its own share of the cores), and the checks that its
workers can run this tetherjax.  What runs on the workers is the stages' own: a
sweep's store blocks (:mod:`tetherjax._sweep.cluster`), a risk run's segments
(:mod:`tetherjax._risk.estimators`), a map's rows (:mod:`tetherjax._criticality.map`).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

INSTALL_HINT = "pip install 'tetherjax[cluster]' (dask and distributed)"
TASK_THREADS = 2
"""Task threads per worker process of ``local:N`` (and the ``--nthreads`` to give
``dask worker``): one block is computed (JAX, the process's cores) while the
previous one is written."""
WAIT_FOR_WORKERS_S = 120.0
"""How long a run waits for the scheduler's first worker (``$TETHERJAX_CLUSTER_WAIT``)."""


class ClusterError(RuntimeError):
    """A Dask cluster that cannot run the sweep (no workers, another tetherjax on a
    worker, a task lost too often); the message is one line saying what to do."""


class DaskMissing(ImportError):
    """``client=`` or ``lazy=True`` without Dask installed; says what to install."""


def import_distributed():
    """``distributed``, or one line saying what to install."""
    try:
        import distributed
    except ImportError:
        raise DaskMissing(f"client= / --scheduler needs Dask: {INSTALL_HINT}") from None
    return distributed


# --------------------------------------------------------------------------- the client


def check_client(client: Any) -> None:
    """Refuse what cannot be a client before any work: not a ``distributed.Client``,
    an address string or ``"local:N"``."""
    if isinstance(client, str):
        _local_workers(client)
        if not client.strip():
            raise ValueError("client = '' must be a scheduler address (tcp://HOST:PORT) or 'local:N'")
        return
    distributed = import_distributed()
    if not isinstance(client, distributed.Client):
        raise ValueError(
            f"client = {client!r} must be a dask.distributed.Client, a scheduler address "
            "(tcp://HOST:PORT) or 'local:N' (N worker processes on this machine)"
        )


def _local_workers(text: str) -> int | None:
    """N of ``"local:N"`` (``None`` for any other text)."""
    if not text.startswith("local"):
        return None
    head, _, count = text.partition(":")
    if head != "local" or not count.isdigit() or int(count) < 1:
        raise ValueError(f"client = {text!r}: write local:N with N ≥ 1 worker processes, e.g. local:2")
    return int(count)


class _PinCores:
    """Worker plugin of ``local:N``: worker k of N runs on the k-th share of this
    machine's cores (every thread of the process, and so XLA's, which it starts
    later), so that N workers do not oversubscribe the cores."""

    def __init__(self, n_workers: int) -> None:
        self.n_workers = n_workers

    def setup(self, worker) -> None:
        if not hasattr(os, "sched_setaffinity"):
            return
        cores = sorted(os.sched_getaffinity(0))
        k = int(worker.name) % self.n_workers if str(worker.name).isdigit() else 0
        share = np.array_split(np.array(cores), min(self.n_workers, len(cores)))[k % len(cores)]
        mine = {int(c) for c in share}
        for tid in os.listdir("/proc/self/task"):
            with contextlib.suppress(OSError):
                os.sched_setaffinity(int(tid), mine)


@contextlib.contextmanager
def session(client: Any, quiet: bool = True) -> Iterator[Any]:
    """A ``distributed.Client`` for ``client`` (a Client, used as it is; an address,
    connected to and closed at the end; ``"local:N"``, a cluster of N worker processes
    started here and shut down at the end), with its workers checked (:func:`check_workers`)."""
    distributed = import_distributed()
    if not isinstance(client, str):
        check_workers(client, quiet)
        yield client
        return
    n = _local_workers(client)
    with contextlib.ExitStack() as stack:
        if n is not None:
            import logging

            dashboard = ":0" if _has_bokeh() else None
            try:
                cluster = stack.enter_context(distributed.LocalCluster(
                    n_workers=n, threads_per_worker=TASK_THREADS, processes=True, env=_worker_env(),
                    dashboard_address=dashboard, silence_logs=logging.ERROR))
            except RuntimeError as exc:
                raise ClusterError(
                    f"the {n} local Dask worker processes did not start ({exc}); they "
                    "import the calling script again: in a script, put the sweep under "
                    "`if __name__ == \"__main__\":`") from None
            connected = stack.enter_context(distributed.Client(cluster))
            connected.register_plugin(_worker_plugin(n), name="tetherjax-pin-cores")
        else:
            try:
                connected = stack.enter_context(distributed.Client(client, timeout="30s"))
            except (OSError, TimeoutError) as exc:
                raise ClusterError(f"cannot reach the Dask scheduler at {client} ({exc}); "
                                   "start it with `dask scheduler` and its workers with "
                                   "`dask worker ADDRESS --nthreads 2`") from None
        check_workers(connected, quiet)
        yield connected


def _worker_env() -> dict[str, str]:
    """The environment of ``local:N`` workers: this process's JAX compilation cache
    (the command line's is set by configuration, which child processes do not see)."""
    import jax

    env = {}
    folder = jax.config.jax_compilation_cache_dir
    if folder:
        env["JAX_COMPILATION_CACHE_DIR"] = str(folder)
        env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = str(
            jax.config.jax_persistent_cache_min_compile_time_secs)
    return env


def _worker_plugin(n: int):
    from distributed.diagnostics.plugin import WorkerPlugin

    class PinCores(_PinCores, WorkerPlugin):
        pass

    return PinCores(n)


def _has_bokeh() -> bool:
    import importlib.util

    return importlib.util.find_spec("bokeh") is not None


def _worker_versions() -> dict[str, str]:
    """Run on each worker: what it would compute with."""
    import jax

    import tetherjax

    return {"tetherjax": tetherjax.__version__, "jax": jax.__version__,
            "python": sys.version.split()[0]}


def version_problems(infos: Mapping[str, Any], mine: Mapping[str, str]) -> list[str]:
    """The workers whose tetherjax (or its failure to import) differs from the
    client's, one phrase each."""
    problems = []
    for address, info in sorted(infos.items()):
        if isinstance(info, BaseException) or not isinstance(info, Mapping):
            problems.append(f"{address} cannot import tetherjax ({info!r})")
        elif info.get("tetherjax") != mine["tetherjax"]:
            problems.append(f"{address} has tetherjax {info.get('tetherjax')}")
    return problems


def check_workers(client: Any, quiet: bool = True) -> int:
    """Wait (up to :data:`WAIT_FOR_WORKERS_S`, saying so) for a worker, check that
    every worker has the client's tetherjax; returns the number of workers."""
    from .. import __version__

    wait = float(os.environ.get("TETHERJAX_CLUSTER_WAIT", WAIT_FOR_WORKERS_S))
    if not client.scheduler_info().get("workers"):
        if not quiet:
            print(f"tetherjax: waiting up to {wait:.0f} s for a worker of the Dask scheduler "
                  f"{client.scheduler.address}", file=sys.stderr, flush=True)
        try:
            client.wait_for_workers(1, timeout=wait)
        except (TimeoutError, OSError):
            raise ClusterError(
                f"no worker joined the Dask scheduler {client.scheduler.address} in {wait:.0f} s: "
                "start workers with `dask worker ADDRESS --nthreads 2` (or raise "
                "$TETHERJAX_CLUSTER_WAIT)") from None
    try:
        infos = client.run(_worker_versions, on_error="return")
    except Exception as exc:  # a worker that cannot even unpickle the function
        raise ClusterError(f"the Dask workers cannot run tetherjax ({type(exc).__name__}: {exc}): "
                           f"install tetherjax {__version__} on every worker") from None
    problems = version_problems(infos, {"tetherjax": __version__})
    if problems:
        raise ClusterError(f"every Dask worker needs tetherjax {__version__} (the client's): "
                           + "; ".join(problems))
    if not quiet:
        link = getattr(client, "dashboard_link", None) if _has_bokeh() else None
        print(f"tetherjax: {len(infos)} Dask worker(s) at {client.scheduler.address}"
              + (f", dashboard {link}" if link else ""), file=sys.stderr, flush=True)
    return len(infos)


def map_in_order(client: Any, fn, calls, shared: Any) -> list[Any]:
    """``[fn(shared, *call) for call in calls]`` as tasks on the cluster of ``client``
    (``shared`` sent once to every worker), the results in the order of ``calls``;
    the first failure cancels the rest and is raised."""
    with session(client) as connected:
        [data] = connected.scatter([shared], broadcast=True, hash=False)
        futures = [connected.submit(fn, data, *call, pure=False) for call in calls]
        try:
            return [f.result() for f in futures]
        except BaseException:
            connected.cancel(futures)
            raise
