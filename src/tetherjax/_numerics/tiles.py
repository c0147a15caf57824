"""Running an elementwise kernel that holds loops tile by tile.

XLA:CPU runs a ``lax.while_loop`` over whole arrays: every iteration reads and writes
its carried arrays in memory, and the loop runs until the batch's slowest point is
done.  An elementwise kernel with loops inside (a bracketed root solve, a grid count)
is faster run over tiles of a few thousand points, one after the other: each tile's
carried arrays stay in cache, and each tile stops when its own points are done.

For the Note's elementwise kernels (the boundary solve) the answer at a point is the
same bits tiled or not (tested).  Through XLA's batched small matrix products (a
model's Newton step) a point's last bits depend on its position in the batch, tiled or
not (tested to round-off, verdicts exact).

Why not ``lax.map(f, xs, batch_size=)``: it runs the points that do not fill a last
batch through a second program of another shape; here the last tile is padded, so
every point of a batch larger than one tile runs the one program.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp

TILE = 8192
"""Points per tile of :func:`map_tiles`.  Measured on a 2-core AMD EPYC: the Note's
boundary solve at 10⁶ points is ~1.5x faster tiled, with tiles of 1024–16384 within
10 % of each other; the generic engine's kernels (``Model.is_stable``, ...) at 10⁵–10⁶
points are 2–3.6x faster for Newton steady states and root iterations at 512–8192,
and a loop-free kernel (the reel's ``is_stable``) loses nothing at 8192 (10–35 % at
512–2048)."""


def map_tiles(fn: Callable[..., Any], *args: Any, tile: int | None = None) -> Any:
    """``fn(*args)`` for an elementwise ``fn`` over arrays (pytrees of arrays) of one
    common shape, evaluated over tiles of ``tile`` points by ``lax.map``.

    The arrays are flattened, padded to a whole number of tiles with copies of their
    first point (so that the padding computes a valid point, never NaN or a division
    by zero), mapped, and cut back: an output leaf of shape ``(tile,) + rest`` for a
    tile comes back as ``shape + rest`` (``shape`` the inputs').  Batches of at most one
    tile call ``fn`` directly.  ``tile`` defaults to :data:`TILE`, read at the call.
    """
    tile = TILE if tile is None else tile
    leaves, tree = jax.tree.flatten(args)
    shape = jnp.shape(leaves[0])
    size = 1
    for extent in shape:
        size *= extent
    if size <= tile:
        return fn(*args)
    flat = [jnp.reshape(leaf, (size,)) for leaf in leaves]
    count = -(-size // tile)
    pad = count * tile - size
    if pad:
        flat = [jnp.concatenate([leaf, jnp.broadcast_to(leaf[:1], (pad,))]) for leaf in flat]
    tiles = [jnp.reshape(leaf, (count, tile)) for leaf in flat]

    def one(tile_leaves):
        return fn(*jax.tree.unflatten(tree, list(tile_leaves)))

    def cut(v):
        rest = v.shape[2:]
        return jnp.reshape(jnp.reshape(v, (count * tile,) + rest)[:size], shape + rest)

    return jax.tree.map(cut, jax.lax.map(one, tiles))


__all__ = ["TILE", "map_tiles"]
