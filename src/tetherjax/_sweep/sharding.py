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


def initialize_distributed() -> tuple[int, int]:
    """Join a multi-host run: ``jax.distributed.initialize()`` with its arguments from
    the environment (SLURM and other cluster schedulers are detected by JAX itself;
    otherwise set ``JAX_COORDINATOR_ADDRESS=host:port``, ``JAX_NUM_PROCESSES`` and
    ``JAX_PROCESS_ID``).  Returns ``(process index, process count)``."""
    kwargs: dict[str, Any] = {}
    if "JAX_COORDINATOR_ADDRESS" in os.environ:
        kwargs["coordinator_address"] = os.environ["JAX_COORDINATOR_ADDRESS"]
    for env, key in (("JAX_NUM_PROCESSES", "num_processes"), ("JAX_PROCESS_ID", "process_id")):
        if env in os.environ:
            try:
                kwargs[key] = int(os.environ[env])
            except ValueError:
                raise ValueError(f"{env} = {os.environ[env]!r} must be an integer") from None
    try:
        jax.distributed.initialize(**kwargs)
    except (RuntimeError, ValueError) as exc:
        raise ValueError(
            f"jax.distributed.initialize() failed ({exc}); outside a cluster scheduler set "
            "JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES and JAX_PROCESS_ID"
        ) from None
    return process_info()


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
