"""Eigenvalues of a model's Jacobian itself, for models with more states than the
characteristic polynomial serves (n > :data:`~tetherjax._spectrum.polynomial.
POLYNOMIAL_N`): LAPACK's ``geev`` (``jnp.linalg.eigvals``, on the CPU), batched over the
points, backward stable for any n, with JAX's derivative of simple eigenvalues.

Why the polynomial stops at n = 12.  Its coefficients are backward stable, but the
roots of a degree-n polynomial are far more sensitive to them than the eigenvalues are
to the matrix: on the bead tether (random λ, EA/m over two decades) the roots of the
Berkowitz polynomial lie within 5.6e-13 (n = 8), 2.1e-9 (12), 8.9e-6 (16) and 0.13
(32) of LAPACK's eigenvalues, in units of the spectral radius, and at n = 32 the
Hurwitz verdict disagreed with the eigenvalues' at 13 % of the points.  Past n = 12
stability is therefore decided by the sign of the largest real part (accurate to
about n ε ‖J‖, the backward error of geev), and the boundary test functions are the
largest real parts of the complex and of the real eigenvalues
(:func:`eigenvalue_tests`).

Every program calls ``geev`` once: jaxlib's batched LAPACK kernels can deadlock when
two independent calls run at once (:mod:`tetherjax._numerics.linear_solve`), so the
kernels derive every quantity from one call.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from .._linearisation.jacobian import jacobian_point
from .._model.parameters import ModelParams

if TYPE_CHECKING:  # pragma: no cover
    from .._model.model import Model


NETWORK_N = 12
"""Up to this many eigenvalues :func:`ordered` sorts by a compare-exchange network."""


def ordered(z: jax.Array) -> jax.Array:
    """Eigenvalues ``z`` (..., n) by decreasing real part, ties (conjugate pairs) with
    Im > 0 first.  For n <= :data:`NETWORK_N` an odd-even transposition network of
    elementwise compare-exchanges on the columns (no per-point sort: 10⁶ of the Note's
    quartets in 106 ms against 455 ms by a vmapped ``lexsort``, the same order);
    beyond, ``lexsort``."""
    n = z.shape[-1]
    if n > NETWORK_N:
        return jnp.vectorize(lambda w: w[jnp.lexsort((-w.imag, -w.real))], signature="(n)->(n)")(z)
    cols = [z[..., i] for i in range(n)]
    for r in range(n):
        for i in range(r % 2, n - 1, 2):
            a, b = cols[i], cols[i + 1]
            swap = (b.real > a.real) | ((b.real == a.real) & (b.imag > a.imag))
            cols[i], cols[i + 1] = jnp.where(swap, b, a), jnp.where(swap, a, b)
    return jnp.stack(cols, axis=-1)


def jacobian_eigenvalues_point(model: Model, p: ModelParams) -> tuple[jax.Array, jax.Array]:
    """(eigenvalues of J by decreasing real part, valid) at ONE parameter point, by
    LAPACK; NaN where not valid."""
    jac, ok = jacobian_point(model, p)
    n = jac.shape[-1]
    safe = jnp.where(ok, jac, -jnp.eye(n))
    w = ordered(jnp.linalg.eigvals(safe))
    return jnp.where(ok, w, jnp.nan + 0j), ok


def eigenvalue_tests(w: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(stable, hopf test, fold test) from the eigenvalues ``w`` (n,) of one point:
    stable where every real part is negative; the tests are -max Re λ over the
    complex eigenvalues (Im λ ≠ 0) and over the real ones, divided by the spectral
    radius (dimensionless, positive on the stable side, +1 where there is none of
    that kind, NaN where ``w`` is)."""
    radius = jax.lax.stop_gradient(jnp.max(jnp.abs(w)))
    radius = jnp.where(radius > 0, radius, 1.0)
    real = w.imag == 0
    lowest = -jnp.inf
    hopf = -jnp.max(jnp.where(real, lowest, w.real)) / radius
    fold = -jnp.max(jnp.where(real, w.real, lowest)) / radius
    finite = jnp.all(jnp.isfinite(w))
    hopf = jnp.where(finite, jnp.where(jnp.any(~real), hopf, 1.0), jnp.nan)
    fold = jnp.where(finite, jnp.where(jnp.any(real), fold, 1.0), jnp.nan)
    stable = finite & (jnp.max(w.real) < 0)
    return stable, hopf, fold
