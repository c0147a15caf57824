"""How the elementwise kernels are compiled: 512-bit vectors and interleaved loops.

XLA:CPU emits 256-bit vector code by default even where the processor has AVX-512;
``xla_cpu_prefer_vector_width=512`` doubles the lanes of the kernels' single fusion
(measured in benchmarks/README.md: growth_rate 40 → 26 ms at 10⁶ points on 2 cores,
the same bits).  XLA accepts compiler options only on the outermost ``jit``, so a
kernel called inside someone else's ``jit``, ``vmap`` or ``grad`` is traced as a plain
``jax.jit`` (the caller's compilation decides), and at the top level it is compiled
with the options.  On other backends no option is passed.

Interleaving.  A kernel's fusion is one long chain of dependent Newton iterations
(~1200 operations per point for ``growth_rate``), and LLVM's loop vectoriser runs one
vector of points at a time through it: the processor waits on the chain's latency,
not on its arithmetic units.  LLVM's ``-force-vector-interleave=4`` makes each loop
iteration carry four independent vectors, which the out-of-order core overlaps
(measured: growth_rate 22 → 11 ms at 10⁶ points on 2 cores, is_stable 5.3 → 3.9 ms;
every kernel's bits unchanged — interleaving reorders independent points, never the
operations of one).  XLA takes LLVM options only from the process's ``XLA_FLAGS``
(``--xla_backend_extra_options``), read when JAX starts its backend, so
:func:`request_interleaving` — run by ``import tetherjax`` — adds the option there if
JAX has not started yet, the user has not set ``xla_backend_extra_options`` already,
and ``TETHERJAX_XLA_TUNING`` is not ``0``.  It applies to every XLA:CPU loop compiled
in the process (results unchanged, loops up to 4x unrolled); :func:`interleaving`
says whether it took effect.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

LLVM_INTERLEAVE = "-force-vector-interleave=4"
"""The LLVM option :func:`request_interleaving` adds (4 independent vectors per loop
iteration: 11.0 ms for growth_rate against 14.1 ms with 2 and 11.8 ms with 8)."""

_interleaving = "not requested"


def request_interleaving() -> str:
    """Ask XLA for interleaved vector loops (see the module docstring) if it can still
    be done; returns :func:`interleaving`'s answer."""
    global _interleaving
    from jax._src import xla_bridge

    flags = os.environ.get("XLA_FLAGS", "")
    if os.environ.get("TETHERJAX_XLA_TUNING", "1").strip().lower() in ("0", "off", "false", "no"):
        _interleaving = "off (TETHERJAX_XLA_TUNING=0)"
    elif "xla_backend_extra_options" in flags:
        _interleaving = "left to the user's XLA_FLAGS (xla_backend_extra_options is set)"
    elif xla_bridge.backends_are_initialized():
        _interleaving = "not applied: JAX had started its backend before tetherjax was imported"
    else:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_backend_extra_options={LLVM_INTERLEAVE}".strip()
        _interleaving = f"on ({LLVM_INTERLEAVE})"
    return _interleaving


def interleaving() -> str:
    """Whether the kernels' loops are interleaved in this process, and if not, why.

    Returns:
        One of: "on (-force-vector-interleave=4)" where ``import tetherjax`` asked
            XLA:CPU for interleaved vector loops before JAX started its backend;
            "off (TETHERJAX_XLA_TUNING=0)"; "left to the user's XLA_FLAGS ..." where
            ``xla_backend_extra_options`` was set already; "not applied: JAX had
            started its backend ..." where JAX ran before ``import tetherjax``;
            "not requested" where :func:`request_interleaving` never ran.

    Examples:
        >>> import tetherjax as tj
        >>> tj.loop_interleaving().split()[0] in ("on", "off", "left", "not")
        True
    """
    return _interleaving


CPU_COMPILER_OPTIONS: dict[str, Any] = {"xla_cpu_prefer_vector_width": 512}
"""XLA options for the kernels on the CPU backend."""


def compiler_options() -> dict[str, Any]:
    """The options for a top-level compilation on the default backend."""
    return dict(CPU_COMPILER_OPTIONS) if jax.default_backend() == "cpu" else {}


def traced(tree: Any) -> bool:
    """Whether any leaf of ``tree`` is a tracer (the call is under jit, vmap or grad)."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(tree))


def _multi_device(x: Any) -> bool:
    return isinstance(x, jax.Array) and len(x.sharding.device_set) > 1


def _sharded_layout(leaves: list[Any]) -> tuple[Any, tuple[Any, ...], tuple[int, ...]] | None:
    """``(mesh, spec, shape)``: the mesh of the leaves sharded over several devices, the
    partition of their broadcast shape, and that shape; None where the call cannot be
    run shard by shard (no such leaf, another kind of sharding, two meshes, shapes that
    do not broadcast, two partitions of one dimension, a dimension not divisible)."""
    from jax.sharding import NamedSharding

    sharded = [x for x in leaves if _multi_device(x)]
    if not sharded or not all(isinstance(x.sharding, NamedSharding) for x in sharded):
        return None
    mesh = sharded[0].sharding.mesh
    if any(x.sharding.mesh != mesh for x in sharded):
        return None
    try:
        shape = tuple(int(n) for n in np.broadcast_shapes(*(np.shape(x) for x in leaves)))
    except ValueError:
        return None
    spec: list[Any] = [None] * len(shape)
    for x in sharded:
        entries = tuple(x.sharding.spec) + (None,) * (x.ndim - len(x.sharding.spec))
        for d, entry in zip(range(len(shape) - x.ndim, len(shape)), entries):
            if entry is None:
                continue
            if spec[d] not in (None, entry):
                return None
            spec[d] = entry
    for d, entry in enumerate(spec):
        names = entry if isinstance(entry, tuple) else (entry,)
        if entry is not None and shape[d] % math.prod(mesh.shape[n] for n in names):
            return None
    return mesh, tuple(spec), shape


def _leaf_spec(x: Any, spec: tuple[Any, ...], shape: tuple[int, ...]) -> Any:
    """The partition of one input leaf: the broadcast shape's, on its own dimensions
    (none on a dimension of size 1, which broadcasts)."""
    from jax.sharding import PartitionSpec

    dims = np.shape(x)
    aligned = spec[len(shape) - len(dims):]
    return PartitionSpec(*(None if n == 1 else e for n, e in zip(dims, aligned)))


def _shard_by_shard(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` run on each device's block of its inputs (``jax.shard_map``).

    An elementwise kernel then compiles to the program that a one-device call runs on
    a batch, whichever fields are sharded and whichever are scalars, so that its
    results are the same bits as unsharded ones (XLA's partitioned program for a
    mixture of sharded and replicated operands fuses differently: up to 1e-12
    relative in a growth rate).  Outputs must have the inputs' broadcast shape as a
    prefix, or be a scalar boolean (an "any element" flag, or-ed over the blocks);
    for anything else it returns None and the caller compiles the ordinary program.
    """
    from jax.sharding import NamedSharding, PartitionSpec

    @functools.cache
    def compiled(treedef: Any, avals: tuple[Any, ...], mesh: Any, spec: tuple[Any, ...],
                 shape: tuple[int, ...]) -> Any:
        leaf_specs = tuple(_leaf_spec(a, spec, shape) for a in avals)

        def whole(*leaves: Any) -> Any:
            args, kwargs = jax.tree.unflatten(treedef, leaves)
            return fn(*args, **kwargs)

        out = jax.eval_shape(whole, *avals)
        flags: list[bool] = []
        specs = []
        for o in jax.tree.leaves(out):
            if o.shape == () and o.dtype == np.bool_:
                flags.append(True)
                specs.append(PartitionSpec(*spec))
            elif o.shape[: len(shape)] == shape:
                flags.append(False)
                specs.append(PartitionSpec(*spec, *(None,) * (len(o.shape) - len(shape))))
            else:
                return None
        out_tree = jax.tree.structure(out)

        def block(*leaves: Any) -> Any:
            result = jax.tree.leaves(whole(*leaves))
            return [jnp.reshape(r, (1,) * len(shape)) if f else r for r, f in zip(result, flags)]

        mapped = jax.jit(jax.shard_map(block, mesh=mesh, in_specs=leaf_specs, out_specs=specs,
                                       check_vma=False), compiler_options=compiler_options() or None)
        shardings = [NamedSharding(mesh, s) for s in leaf_specs]

        def run(leaves: list[Any]) -> Any:
            placed = [jax.device_put(x, sh) for x, sh in zip(leaves, shardings)]
            result = mapped(*placed)
            return jax.tree.unflatten(out_tree, [jnp.any(r) if f else r for r, f in zip(result, flags)])

        return run

    def call(args: tuple[Any, ...], kwargs: dict[str, Any]) -> Any:
        leaves, treedef = jax.tree.flatten((args, kwargs))
        layout = _sharded_layout(leaves)
        if layout is None:
            return None
        avals = tuple(jax.ShapeDtypeStruct(np.shape(x), jnp.result_type(x)) for x in leaves)
        run = compiled(treedef, avals, *layout)
        return None if run is None else run(leaves)

    return call


def kernel_jit(fn: Callable[..., Any] | None = None, **jit_kwargs: Any) -> Any:
    """``jax.jit(fn, **jit_kwargs)``, compiled with :func:`compiler_options` when
    called at the top level (not under another transformation).  ``.lower`` is that
    of the top-level version.  Usable as ``@kernel_jit`` or
    ``@kernel_jit(static_argnames=...)``.

    At the top level, inputs sharded over several devices (``NamedSharding``) run
    shard by shard (:func:`_shard_by_shard`), so that the results are the same bits
    as a one-device call whichever fields are sharded; kernels with static or donated
    arguments compile the partitioned program instead."""
    if fn is None:
        return functools.partial(kernel_jit, **jit_kwargs)
    plain = jax.jit(fn, **jit_kwargs)
    by_shard = None if jit_kwargs else _shard_by_shard(fn)

    @functools.cache
    def tuned():
        return jax.jit(fn, compiler_options=compiler_options() or None, **jit_kwargs)

    @functools.wraps(fn)
    def call(*args: Any, **kwargs: Any) -> Any:
        if traced((args, kwargs)):
            return plain(*args, **kwargs)
        if by_shard is not None and any(_multi_device(x) for x in jax.tree.leaves((args, kwargs))):
            result = by_shard(args, kwargs)
            if result is not None:
                return result
        return tuned()(*args, **kwargs)

    call.lower = lambda *a, **k: tuned().lower(*a, **k)  # type: ignore[attr-defined]
    return call


__all__ = [
    "CPU_COMPILER_OPTIONS",
    "LLVM_INTERLEAVE",
    "compiler_options",
    "interleaving",
    "kernel_jit",
    "request_interleaving",
    "traced",
]
