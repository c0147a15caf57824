"""NaN where an answer does not exist, in the value *and* in its derivatives.

``jnp.where(ok, x, nan)`` gives NaN values but zero derivatives at the masked points
(the tangent of the constant branch is zero), so ``jax.grad`` of a NaN result would
read 0.0: a finite wrong number.  :func:`nan_unless` multiplies by 1 where ``ok`` and
by NaN elsewhere instead, so that every derivative (``grad``, ``jacfwd``, ``jacrev``)
of a NaN result is NaN too, while the derivatives at the good points are untouched.

A caller that wants finite gradients of a batch with failed points masks the
*inputs* of the failed points (the double-where pattern, e.g. JAX-MD's
``safe_mask``): replace them by a good point before the call, then mask the output.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


@jax.custom_jvp
def _zero_carrying_tangent(x: jax.Array) -> jax.Array:
    """Zeros of ``x``'s shape whose derivative is the identity: d(result) = dx, also
    where ``x`` is NaN or infinite (``0 * where(isfinite(x), x, 0)`` would have a
    zero derivative there, losing the NaN of an invalid input's gradient)."""
    return jnp.zeros_like(x)


@_zero_carrying_tangent.defjvp
def _zero_carrying_tangent_jvp(primals, tangents):
    return _zero_carrying_tangent(primals[0]), tangents[0]


def nan_unless(ok: jax.Array, x: jax.Array, *inputs) -> jax.Array:
    """``x`` where ``ok``, NaN elsewhere, with NaN derivatives where not ``ok``.

    ``inputs`` (pytrees of arrays broadcasting against ``x``): the arguments ``x`` was
    computed from.  Reverse mode carries the NaN back only along the paths that
    ``x`` depends on, and a kernel that masks its own inputs (double where) cuts
    those paths at exactly the failed points; naming the inputs here attaches a NaN
    derivative to each of them directly (a zero carrying the input's tangent, times
    NaN; NaN and infinite inputs included), so that
    ``jax.grad`` is NaN in every field, ``jacfwd`` and ``jacrev`` alike.
    """
    nan = jnp.where(ok, 0.0, jnp.nan)
    out = x * jnp.where(ok, 1.0, jnp.nan)
    for leaf in jax.tree.leaves(inputs):
        leaf = jnp.asarray(leaf)
        if jnp.issubdtype(leaf.dtype, jnp.inexact):
            out = out + nan * _zero_carrying_tangent(leaf)
    return out
