"""Cache-sized tiles for elementwise kernels.

XLA:CPU compiles a deep elementwise kernel into dozens of fusions, each streaming its
operands through memory; over 10⁶ points every fusion's arrays (8 MB each) fall out of
the caches.  Evaluated TILE points at a time in a ``fori_loop`` (``dynamic_slice`` in,
``dynamic_update_slice`` out, the last tile shifted back to end at N instead of
padding), the same fusions work on arrays of 16 KB that stay in L1/L2: measured 3.4x
faster for ``growth_rate`` at 10⁶ points (benchmarks/README.md).  Batches smaller than a
tile are padded to one tile, so every element is computed by the same compiled program
whatever the batch size or chunking: results are bit-identical across chunk sizes.

Inputs sharded with an explicit sharding (``AxisType.Explicit`` meshes) are mapped
with ``jax.shard_map``: each device tiles its own block, with no collective; GSPMD
(auto) shardings are partitioned by XLA.  Either way the results are those of an
unsharded call, bit for bit (tests/test_spectrum.py runs 2 and 4 forced host devices).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax.sharding import PartitionSpec as P

TILE = 2048
"""Points per tile: 2¹¹ keeps a kernel's working set in the L2 cache (2¹³ spills)."""


def _explicit_sharding(x: jax.Array):
    """The NamedSharding of ``x`` if it is sharded explicitly over some mesh axis."""
    try:
        sharding = jax.typeof(x).sharding
        spec = sharding.spec
    except AttributeError:
        return None
    return sharding if any(s is not None for s in spec) else None


def map_tiles(f: Callable[..., Any], *xs: jax.Array, tile: int = TILE) -> Any:
    """``f(*xs)`` for an elementwise ``f`` of 1-D arrays of equal length, evaluated
    ``tile`` points at a time.  ``f`` returns a pytree of arrays whose leading axis is
    the points'."""
    n = xs[0].shape[0]
    if n == 0:
        return f(*xs)
    if n < tile:
        padded = [jnp.concatenate([x, jnp.broadcast_to(x[-1:], (tile - n,) + x.shape[1:])]) for x in xs]
        return jax.tree.map(lambda y: y[:n], f(*padded))
    shapes = jax.eval_shape(f, *(jax.ShapeDtypeStruct((tile,) + x.shape[1:], x.dtype) for x in xs))
    # Zeros derived from an input, so that they carry its type (inside shard_map: the
    # varying mesh axes) and the loop's carry keeps one type.
    base = jnp.zeros_like(xs[0])

    def zeros(s):
        column = base.reshape((n,) + (1,) * (len(s.shape) - 1)).astype(s.dtype)
        return jnp.broadcast_to(column, (n,) + s.shape[1:])

    outs = jax.tree.map(zeros, shapes)

    def body(i, outs):
        start = jnp.minimum(i * tile, n - tile)
        ys = f(*(jax.lax.dynamic_slice_in_dim(x, start, tile) for x in xs))
        return jax.tree.map(lambda o, y: jax.lax.dynamic_update_slice_in_dim(o, y, start, 0), outs, ys)

    return jax.lax.fori_loop(0, -(-n // tile), body, outs)


def map_points(f: Callable[..., Any], fields: tuple[jax.Array, ...]) -> Any:
    """``f(*fields)`` for an elementwise ``f`` of broadcast fields of any shape, tiled:
    the fields are flattened, mapped by :func:`map_tiles` and the results reshaped
    (trailing axes of the results kept)."""
    sharding = _explicit_sharding(fields[0])
    if sharding is not None:
        # Each device tiles its own block: the same per-tile program as unsharded, so
        # the same bits, and no collective.
        spec = sharding.spec
        probe = [jax.ShapeDtypeStruct((1,), x.dtype) for x in fields]
        trailing = jax.eval_shape(f, *probe)
        out_specs = jax.tree.map(lambda s: P(*spec, *([None] * (s.ndim - 1))), trailing)
        local = jax.shard_map(
            lambda *x: _map_local(f, x), mesh=sharding.mesh, in_specs=(spec,) * len(fields), out_specs=out_specs
        )
        return local(*fields)
    return _map_local(f, fields)


def _map_local(f: Callable[..., Any], fields: tuple[jax.Array, ...]) -> Any:
    shape = fields[0].shape
    flat = [jnp.reshape(x, (-1,)) for x in fields]
    out = map_tiles(f, *flat)
    return jax.tree.map(lambda y: jnp.reshape(y, shape + y.shape[1:]), out)
