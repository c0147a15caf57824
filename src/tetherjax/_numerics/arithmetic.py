"""Reciprocal, square root and cube root from multiplies and adds: arithmetic that XLA
fuses.

Why this exists.  XLA compiles a chain of elementwise operations into *loop fusions*,
one pass over memory each.  It will duplicate a cheap operation (add, multiply,
select, compare, bit operations) into every fusion that needs it, but never an
"expensive" one — a divide, sqrt, cbrt, pow, ...: an expensive result that is used
twice ends a fusion and is written to memory and read back.  The spectrum kernel has
a dozen such results that are used several times, so with the hardware ``/`` and
``sqrt`` its growth rate compiled to 125 loop fusions on XLA:CPU, each streaming up
to nine operand arrays through memory; with the functions below it compiles to a
single fusion, which XLA:CPU also splits over every core (measured in
benchmarks/README.md: growth_rate 97 → 25 ms at 10⁶ points on 2 cores).

How.  Each function starts from a first guess read off the binary exponent (the
"magic constant" trick on the IEEE-754 bit pattern: an integer subtraction or shift),
then refines it by Newton steps, all of them multiplies and adds:

- :func:`reciprocal`: 1/x by r ← r (2 - x r), four steps and a final correction
  r + r (1 - x r).  Correctly rounded on 2·10⁵ log-uniform points of [1e-300, 1e300]
  (tests/test_arithmetic.py).
- :func:`sqrt`: 1/sqrt(x) by y ← y (3/2 - x y²/2), three steps, then the Heron
  correction s + y (x - s²)/2 of s = x y: relative error below 3.4e-16 (two units in
  the last place at most, 99.4 % correctly rounded).
- :func:`cube_root`: x^(1/3) from the exponent divided by three and four Newton
  steps (within 2e-16 relative).

Each costs 10-15 flops, about the same as the hardware instruction's throughput in a
vectorised loop, and has the IEEE special values of the hardware operation (0, ±inf,
NaN, subnormals) by a few selects.  Derivatives are those of the exact functions
(custom JVPs), so gradients do not differentiate the iteration.  Every element is
computed by the same sequence of operations whatever the array's shape, so results
are bit-identical across batch sizes and chunkings.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

_RECIPROCAL_MAGIC = 0x7FDE623822FC16E6
_RSQRT_MAGIC = 0x5FE6EB50C7B537A9
_INVERSE_CBRT_MAGIC = 0x553EF0FF289DD796

_RECIPROCAL_STEPS = 4
"""Newton steps of the reciprocal: the bit-pattern guess is within 5.1e-2 and each step
squares the error (4.2e-11 after three, the rounding after four), so that the final
correction rounds correctly."""
_UNCHECKED_RECIPROCAL_STEPS = 3
"""Newton steps of :func:`unchecked_reciprocal`: 4.2e-11 after three, 1.8e-21 after
the final correction: within one unit in the last place (not always correctly
rounded)."""
_RSQRT_STEPS = 3
"""Newton steps of 1/sqrt: the guess is within 3.4e-2, three steps give 3.3e-11, the
Heron correction of sqrt squares that error (its term x - s² must not be subnormal:
arguments below _SQRT_TINY are scaled first)."""

_TINY = 2.0**-1000  # below: scaled up before the bit trick (subnormal range)
_HUGE = 2.0**1000  # above: scaled down (1/x would be subnormal)
_SQRT_TINY = 2.0**-900  # below: sqrt's argument scaled up (Heron's term would be subnormal)


def _bits(x: jax.Array) -> jax.Array:
    return lax.bitcast_convert_type(x, jnp.int64)


def _float(b: jax.Array) -> jax.Array:
    return lax.bitcast_convert_type(b, jnp.float64)


def _reciprocal_normal(a: jax.Array, steps: int = _RECIPROCAL_STEPS) -> jax.Array:
    """1/a for a positive, normal a whose reciprocal is normal."""
    r = _float(jnp.int64(_RECIPROCAL_MAGIC) - _bits(a))
    for _ in range(steps):
        r = r * (2.0 - a * r)
    return r + r * (1.0 - a * r)


def _sqrt_normal(x: jax.Array) -> jax.Array:
    """sqrt(x) for x = 0 or a positive, normal x: 1/sqrt(x) by Newton, then Heron."""
    y = _float(jnp.int64(_RSQRT_MAGIC) - (_bits(x) >> 1))
    half = 0.5 * x
    for _ in range(_RSQRT_STEPS):
        y = y * (1.5 - half * y * y)
    s = x * y
    return s + 0.5 * y * (x - s * s)


def _with_derivative(slope):
    """A ``custom_jvp`` of a one-argument function whose derivative is
    ``slope(x, y)`` at y = f(x) (the exact function's, not the iteration's)."""

    def wrap(f):
        f = jax.custom_jvp(f)

        @f.defjvp
        def _jvp(primals, tangents):
            (x,), (dx,) = primals, tangents
            y = f(x)
            return y, slope(x, y) * dx

        return f

    return wrap


@_with_derivative(lambda x, r: -(r * r))
def reciprocal(x: jax.Array) -> jax.Array:
    """1/x (same special values as ``1.0 / x``: ±inf at ±0, 0 at ±inf, NaN at NaN)."""
    x = jnp.asarray(x, dtype=jnp.float64)
    a = jnp.abs(x)
    scale = jnp.where(a > _HUGE, 2.0**-64, jnp.where(a < _TINY, 2.0**64, 1.0))
    r = _reciprocal_normal(a * scale) * scale
    r = jnp.where(a == 0, jnp.inf, jnp.where(a == jnp.inf, 0.0, r))
    r = jnp.where(jnp.signbit(x), -r, r)
    return jnp.where(jnp.isnan(x), x, r)


@_with_derivative(lambda x, r: -(r * r))
def unchecked_reciprocal(x: jax.Array) -> jax.Array:
    """1/x for finite, nonzero x of normal range (|x| in [2^-1000, 2^1000]): the
    Newton iteration of :func:`reciprocal` without its special-value selects, half
    the operations and one Newton step fewer: within one unit in the last place,
    not always correctly rounded.  Other inputs give unspecified values (NaN stays NaN): for
    results that are verified afterwards, like the split of the quartic, whose
    residual is checked."""
    r = _reciprocal_normal(jnp.abs(x), _UNCHECKED_RECIPROCAL_STEPS)
    return jnp.where(x < 0, -r, r)


@_with_derivative(lambda x, s: 0.5 * reciprocal(s))
def sqrt(x: jax.Array) -> jax.Array:
    """Square root (NaN below 0, like ``jnp.sqrt``; 0 at 0, inf at inf)."""
    x = jnp.asarray(x, dtype=jnp.float64)
    small = x < _SQRT_TINY
    s = _sqrt_normal(jnp.where(small, x * 2.0**128, x))  # subnormals: sqrt(x 2^128) 2^-64
    s = jnp.where(small, s * 2.0**-64, s)
    s = jnp.where(x == 0, x, jnp.where(x == jnp.inf, jnp.inf, s))
    return jnp.where(x < 0, jnp.nan, jnp.where(jnp.isnan(x), x, s))


@_with_derivative(lambda x, s: 0.5 * reciprocal(s))
def unchecked_sqrt(x: jax.Array) -> jax.Array:
    """sqrt(x) for x = 0 or x >= 2^-900 finite: :func:`sqrt` without its
    special-value selects (see :func:`unchecked_reciprocal`); below 2^-900 within
    3.3e-11 relative."""
    return _sqrt_normal(x)


@_with_derivative(lambda x, y: reciprocal(3.0 * y * y))
def cube_root(x: jax.Array) -> jax.Array:
    """Real cube root (sign kept; 0 at 0), division-free: y = |x|^(-1/3) by
    y <- y (4 - |x| y³)/3 from the exponent trick, four steps, then x y².  Finite,
    normal inputs (within 1e-15 relative)."""
    x = jnp.asarray(x, dtype=jnp.float64)
    size = jnp.abs(x)
    safe = jnp.where(size > 0, size, 1.0)
    # The exponent divided by three, in floating point (an int64 divide is not
    # vectorised): bits/3 has an error far below the guess's own ~7 %.
    third = (_bits(safe).astype(jnp.float64) * (1.0 / 3.0)).astype(jnp.int64)
    y = _float(jnp.int64(_INVERSE_CBRT_MAGIC) - third)
    for _ in range(4):
        y = y * (4.0 - safe * y * y * y) * (1.0 / 3.0)
    root = safe * y * y
    return jnp.where(size > 0, jnp.where(x < 0, -root, root), 0.0)


__all__ = ["cube_root", "reciprocal", "sqrt", "unchecked_reciprocal", "unchecked_sqrt"]
