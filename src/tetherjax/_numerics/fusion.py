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
    """``out`` unchanged, computed once: bit for bit for real arrays (NaN and inf
    included); for complex ones exact for finite parts (up to the sign of a zero) and
    NaN + NaN j stays NaN + NaN j, but an infinite part may make the other NaN (XLA's
    complex division) — so a complex failure mark must be finite (cf.
    ``tetherjax._spectrum.split.FAILED`` + 0j).

    A division is "expensive" for XLA and is never duplicated into several
    consumers: dividing by one — a one the compiler cannot see, computed from ``out``
    itself (``x == x or x != x``), complex for complex arrays — is exact and makes
    ``out`` a fusion's single output, written once and read by every consumer.
    (``lax.optimization_barrier`` does not do this: XLA:CPU removes it before fusion.)
    """
    out = jnp.asarray(out)
    if not jnp.issubdtype(out.dtype, jnp.inexact):
        return out
    re = jnp.real(out)
    one = (re == re) | (re != re)  # True everywhere, NaN included: nothing to fold
    # A complex array is divided as a whole (by 1 + 0j): dividing its two parts apart
    # makes two fusions, each recomputing everything (measured: the eigenvalues' slow
    # factor 9.4 -> 18.7 ms at 10^6 points).
    return out / one.astype(out.dtype)


__all__ = ["materialised"]
