"""Devices and processes of a sweep: JAX sharding over local devices, processes of a
multi-host run (``jax.distributed``) splitting the work among themselves.

A sweep is embarrassingly parallel: every grid point is independent, so no device
ever needs another's data.  The engine therefore uses JAX in the plainest way that
scales:

- on one machine, one ``jax.shard_map`` over a 1-D mesh of the local devices
  (``jax.local_devices()``: GPUs, or CPU devices forced with
  ``XLA_FLAGS=--xla_force_host_platform_device_count=N``): each device evaluates the
  same per-chunk program on its own chunk, so its results are those of a
  single-device run, bit for bit;
- across hosts (after ``jax.distributed.initialize``), every process runs that on
  its own local devices and takes the work units whose index modulo
  ``jax.process_count()`` is its ``jax.process_index()``.  A mesh over the *global*
  devices would make every process step in lock-step and gather results it does not
  need; with ownership by index, a process that dies loses only its own units, which
  a restart (of that process or of the whole job) computes again.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "devices"
"""Name of the mesh axis along which chunks are spread."""


def resolve_devices(devices: int | Sequence[Any] | None = None) -> tuple[Any, ...]:
    """The local devices a sweep runs on.

    Args:
        devices: None for all of ``jax.local_devices()``; an integer n for the first n
            of them; or a sequence of JAX devices (local to this process).
    """
    local = jax.local_devices()
    if devices is None:
        return tuple(local)
    if isinstance(devices, (int, np.integer)) and not isinstance(devices, bool):
        if not 1 <= devices <= len(local):
            raise ValueError(
                f"devices = {devices} must be from 1 to the {len(local)} local device(s) "
                f"({local[0].platform}); force more CPU devices with "
                "XLA_FLAGS=--xla_force_host_platform_device_count=N"
            )
        return tuple(local[: int(devices)])
    chosen = tuple(devices)
    if not chosen or any(d not in local for d in chosen):
        raise ValueError("devices must be a non-empty sequence of this process's jax devices")
    return chosen


def process_info() -> tuple[int, int]:
    """``(jax.process_index(), jax.process_count())``: (0, 1) unless
    ``jax.distributed.initialize`` was called."""
    return jax.process_index(), jax.process_count()


DEFAULT_DISTRIBUTED_TIMEOUT_S = 120.0
"""How long (s) a process of a multi-host run waits for the others to join, and how
long a peer may be silent before it counts as lost (``--distributed-timeout``)."""

SHUTDOWN_TIMEOUT_S = 7 * 24 * 3600
"""How long a process that has finished its share waits at JAX's final barrier."""

TIMEOUT_ENV = "TETHERJAX_DISTRIBUTED_TIMEOUT"
CHILD_ENV = "TETHERJAX_DISTRIBUTED_CHILD"


def initialize_distributed(timeout: float | None = None) -> tuple[int, int]:
    """Join a multi-host run: ``jax.distributed.initialize()`` with its arguments from
    the environment (SLURM and other cluster schedulers are detected by JAX itself;
    otherwise set ``JAX_COORDINATOR_ADDRESS=host:port``, ``JAX_NUM_PROCESSES`` and
    ``JAX_PROCESS_ID``).  ``timeout`` (s; default ``$TETHERJAX_DISTRIBUTED_TIMEOUT`` or
    120) bounds the wait for the other processes and the silence of a peer before it
    counts as lost.  Returns ``(process index, process count)``.

    JAX ends the process with SIGABRT (and a C++ stack dump) when a peer is missing or
    lost; :func:`supervise` runs the command in a child and turns that into one line."""
    kwargs: dict[str, Any] = {}
    if "JAX_COORDINATOR_ADDRESS" in os.environ:
        kwargs["coordinator_address"] = os.environ["JAX_COORDINATOR_ADDRESS"]
    for env, key in (("JAX_NUM_PROCESSES", "num_processes"), ("JAX_PROCESS_ID", "process_id")):
        if env in os.environ:
            try:
                kwargs[key] = int(os.environ[env])
            except ValueError:
                raise ValueError(f"{env} = {os.environ[env]!r} must be an integer") from None
    seconds = max(1, int(round(distributed_timeout(timeout))))
    kwargs["initialization_timeout"] = seconds
    kwargs["heartbeat_timeout_seconds"] = seconds
    # The processes end at different times (their shares differ); a peer lost while
    # one waits at the final barrier is caught by the heartbeats, not by this.
    kwargs["shutdown_timeout_seconds"] = SHUTDOWN_TIMEOUT_S
    try:
        jax.distributed.initialize(**kwargs)
    except (RuntimeError, ValueError) as exc:
        raise ValueError(
            f"jax.distributed.initialize() failed ({exc}); outside a cluster scheduler set "
            "JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES and JAX_PROCESS_ID"
        ) from None
    return process_info()


def distributed_timeout(timeout: float | None = None) -> float:
    """The multi-host timeout in seconds: ``timeout``, else ``$TETHERJAX_DISTRIBUTED_TIMEOUT``,
    else :data:`DEFAULT_DISTRIBUTED_TIMEOUT_S`; a positive finite number."""
    if timeout is None:
        text = os.environ.get(TIMEOUT_ENV)
        if text is None:
            return DEFAULT_DISTRIBUTED_TIMEOUT_S
        try:
            timeout = float(text)
        except ValueError:
            raise ValueError(f"{TIMEOUT_ENV} = {text!r} must be a number of seconds") from None
    if not (0 < timeout < float("inf")):
        raise ValueError(f"the distributed timeout = {timeout!r} s must be a positive number of seconds")
    return float(timeout)


_JAX_FATAL = "JAX distributed service detected fatal errors"
_NOT_JOINED = ("RegisterTask", "Wait_for_all_tasks_to_register", "cluster registration failed")


def _is_cxx_dump(line: str) -> bool:
    """Lines of an absl fatal log and its stack dump (not the command's own output)."""
    stripped = line.lstrip()
    return (
        stripped.startswith(("*** Check failure", "@ 0x", "@     0x", "RPC: /xla."))
        or (len(line) > 5 and line[0] in "FEWI" and line[1:5].isdigit() and " " in line[:30])
    )


def supervise(command: str, argv: Sequence[str], store: str, timeout: float | None = None) -> int:
    """Run ``tetherjax ARGV`` (a ``--distributed`` command) in a child process and end
    it with ONE line when JAX aborts it: a peer that never joined (within the timeout)
    or a peer lost during the run (its heartbeats stopped).  The child's own output
    passes through; the C++ log and stack dump of JAX's abort do not.  SIGTERM and
    SIGINT are passed on to the child.  Returns the exit status: the child's, or 1
    for a lost or missing peer (the store keeps every finished block and resumes)."""
    import signal
    import subprocess
    import sys

    seconds = distributed_timeout(timeout)
    env = dict(os.environ, **{CHILD_ENV: "1", TIMEOUT_ENV: repr(seconds)})
    child = subprocess.Popen(
        [sys.executable, "-m", "tetherjax", *argv], env=env, stderr=subprocess.PIPE, text=True,
        errors="replace",
    )  # fmt: skip
    previous = {}
    for sig in (signal.SIGTERM, signal.SIGINT):
        previous[sig] = signal.signal(sig, lambda s, _f: child.send_signal(s))
    fatal, not_joined, in_log = False, False, False
    try:
        assert child.stderr is not None
        for line in child.stderr:
            fatal = fatal or _JAX_FATAL in line
            not_joined = not_joined or any(mark in line for mark in _NOT_JOINED)
            # JAX's C++ log messages run over several lines: hold everything from
            # one up to the command's own next line ("tetherjax ...").
            in_log = (in_log or _is_cxx_dump(line)) and not line.startswith("tetherjax")
            if not in_log and not fatal:
                sys.stderr.write(line)
                sys.stderr.flush()
        code = child.wait()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if code >= 0 or not (fatal or code == -signal.SIGABRT):
        return code if code >= 0 else 128 - code
    address = os.environ.get("JAX_COORDINATOR_ADDRESS", "the coordinator")
    if not_joined:
        what = (f"the other processes of the multi-host run did not join within {seconds:g} s "
                f"(coordinator {address}, JAX_NUM_PROCESSES={os.environ.get('JAX_NUM_PROCESSES', '?')}); "
                "start every process, or raise --distributed-timeout")
    else:
        what = (f"a peer process of the multi-host run was lost (silent for {seconds:g} s, or its "
                f"coordinator {address} ended), so this process stopped too; the blocks already "
                f"in {store} are kept: run the same command on every process to resume")
    print(f"tetherjax {command}: error: {what}", file=sys.stderr)
    return 1


def mesh(devices: tuple[Any, ...]) -> Mesh:
    return Mesh(np.array(devices, dtype=object), (AXIS,))


def stacked(mesh_: Mesh, array: np.ndarray) -> jax.Array:
    """Place ``array`` (leading dimension = number of devices) one slice per device."""
    return jax.device_put(array, NamedSharding(mesh_, PartitionSpec(AXIS)))


def per_device(fn: Callable[..., Any], devices: tuple[Any, ...], n_args: int) -> Callable[..., Any]:
    """``fn`` mapped over a leading device axis, jitted: every leaf of the ``n_args``
    arguments has shape (D, ...) and is split one slice per device, ``fn`` runs on
    each slice *without* that axis (the same program as a single-device call), and
    every output leaf gets the axis back, (D, ...).  The caller caches the result."""
    spec = PartitionSpec(AXIS)

    def body(*args):
        out = fn(*jax.tree.map(lambda a: a[0], args))
        return jax.tree.map(lambda a: a[None], out)

    sharded = jax.shard_map(
        body, mesh=mesh(devices), in_specs=(spec,) * n_args, out_specs=spec, check_vma=False
    )
    return jax.jit(sharded)
