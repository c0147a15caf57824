"""Controlling what XLA fuses: an array computed once, however many consumers it has.

XLA fuses cheap operations (add, multiply, select, compare, bit operations) into each
of their consumers.  With the kernels' arithmetic made of cheap operations only
(:mod:`.arithmetic`), every consumer of an intermediate array gets its own copy of
everything the array depends on: a failure test beside a result recomputes the
whole main path, and a λ-free quantity broadcast over a λ axis is recomputed for
every λ.  :func:`materialised` marks the arrays that must be computed once.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def materialised(out: jax.Array) -> jax.Array:
    """``out`` unchanged (bit for bit, NaN and inf included), computed once.

    A division is "expensive" for XLA and is never duplicated into several
    consumers: dividing by one — a one the compiler cannot see, computed from ``out``
    itself (``x == x or x != x``), each part of a complex array separately — is exact and makes
    ``out`` a fusion's single output, written once and read by every consumer.
    (``lax.optimization_barrier`` does not do this: XLA:CPU removes it before fusion.)
    """
    out = jnp.asarray(out)
    if not jnp.issubdtype(out.dtype, jnp.inexact):
        return out
    re = jnp.real(out)
    one = ((re == re) | (re != re)).astype(re.dtype)  # True everywhere, NaN included: nothing to fold
    if jnp.issubdtype(out.dtype, jnp.complexfloating):
        # Each part by a real one: a complex division would turn (x + inf j) into NaN.
        return jax.lax.complex(re / one, jnp.imag(out) / one)
    return out / one


__all__ = ["materialised"]
