"""Reproducible, chunked sampling: the random stream is cut into fixed blocks of
:data:`BLOCK` samples, block j drawn from ``jax.random.fold_in(key, j)`` (its two
Philox key words; the normals themselves come from Philox4x32-10 and Box–Muller,
normals.py).

The block, not the chunk, is the unit of randomness and of summation: a chunk is a
whole number of blocks evaluated together (``vmap``), and the per-block sums are added
into the running totals one block at a time, in block order (``lax.scan``).  The
samples, their order and every floating-point addition are therefore the same whatever
the chunk size, so the results are bit-identical across chunk sizes for one key (the
tests check this); the chunk size only sets the working memory, which does not grow
with the number of samples (a ``fori_loop`` over chunks).  Samples past the requested
count, in the last block, are masked out of every sum.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp

from .normals import key_words, normals

BLOCK = 4096
"""Samples per random block (the unit of the random stream and of summation)."""

DEFAULT_CHUNK = 2**18
"""Samples evaluated together (a multiple of :data:`BLOCK`): about 50 MiB of working
memory for a few uncertain inputs.  64 blocks per chunk measured fastest for the
Note's three groups (1.4-1.6e7 samples/s against 1.1e7 at 256 blocks and 1.2e7 at 4,
quiet 2-core machine): large enough to amortise the loop, small enough for the cache."""


def block_normals(key: jax.Array, j: jax.Array, dim: int) -> jax.Array:
    """Standard normal variates (BLOCK, dim) of block ``j`` of the stream of ``key``:
    Philox4x32-10 under the key words of ``jax.random.fold_in(key, j)``, Box–Muller
    (:func:`tetherjax._risk.normals.normals`; about 4x cheaper on the CPU than
    ``jax.random.normal``, which spent half the time of a risk run)."""
    words = key_words(jax.random.fold_in(key, j))
    return normals(words, BLOCK * dim).reshape(BLOCK, dim)


def block_mask(j: jax.Array, n: int) -> jax.Array:
    """True for the samples of block ``j`` whose global index is below ``n``."""
    index = jnp.asarray(j, jnp.int64) * BLOCK + jnp.arange(BLOCK, dtype=jnp.int64)
    return index < n


def n_blocks(n: int) -> int:
    return -(-int(n) // BLOCK)


def blocks_per_chunk(chunk_size: int, n: int) -> int:
    return max(1, min(int(chunk_size) // BLOCK, n_blocks(n)))


def accumulate(stats: Callable[[jax.Array, jax.Array], Any], n: Any, k: int, first: Any = 0) -> Any:
    """Sum of ``stats(j, mask)`` over the blocks j of a stream of ``n`` samples, from
    block ``first`` (may be traced) on, in block order from zero, ``k`` blocks per
    chunk (static; see :func:`blocks_per_chunk`).

    ``stats`` gets the block index and its sample mask (it draws the block's normals
    itself, with :func:`block_normals`) and must return a pytree of per-block sums that
    are zero where ``mask`` is all False.  Traceable (call it inside ``jit``; ``n`` may
    be traced, so one compilation serves every sample count with the same ``k``);
    ``jax.jvp`` goes through it in bounded memory (reverse mode would store every
    chunk)."""
    n = jnp.asarray(n, jnp.int64)
    first = jnp.asarray(first, jnp.int64)
    nb = jnp.maximum((n + BLOCK - 1) // BLOCK - first, 0)
    n_chunks = (nb + k - 1) // k

    def one(j):
        return stats(j, block_mask(j, n))

    zero = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype),
                        jax.eval_shape(one, jnp.int64(0)))

    def chunk(c, total):
        js = first + c * k + jnp.arange(k, dtype=jnp.int64)
        per_block = jax.vmap(one)(js)

        def add(acc, s):
            return jax.tree.map(jnp.add, acc, s), None

        return jax.lax.scan(add, total, per_block)[0]

    return jax.lax.fori_loop(jnp.int64(0), n_chunks, chunk, zero)
