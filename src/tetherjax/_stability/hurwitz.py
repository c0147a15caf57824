"""Exact stability of a polynomial of any degree n without its roots: the Hurwitz
determinants and the Liénard-Chipart conditions, and the boundary test functions.

For the monic P(s) = sⁿ + a₁ sⁿ⁻¹ + ... + a_n the Hurwitz matrix is H_ij = a_{2j-i}
(1-based, a₀ = 1, a_k = 0 outside 0..n), Δ_k its leading principal minors.  By
Liénard and Chipart, all roots have negative real parts iff

    a_k > 0 for every k,   and   Δ_{n-1} > 0, Δ_{n-3} > 0, Δ_{n-5} > 0, ...

On a path in parameter space along which the a_k stay positive, stability is lost
where Δ_{n-1} changes sign: Δ_{n-1} = Π_{i<j}(s_i + s_j) up to a positive factor
vanishes exactly when two roots sum to zero, a complex pair on the imaginary axis
(Hopf).  a_n = (-1)ⁿ det J = P(0) vanishes when a real root crosses zero (fold).
These are the two test functions; the Note's Δ3 (``tetherjax.boundary_function``) is
Δ_{n-1} for n = 4.

All tests here take the polynomial scaled to roots of order one
(:func:`~tetherjax._spectrum.polynomial.scaled`), which changes no sign.  The
determinants are evaluated by LU with partial pivoting of the (tiny) Hurwitz matrices;
near a zero of a Δ_k the sign is decided to round-off, see tests/test_hurwitz.py for
the band measured against eigenvalues on random polynomials of orders 2-8.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import functools

import jax
import jax.numpy as jnp

from .._model.parameters import ModelParams, pointwise
from .._numerics.linear_solve import det

if TYPE_CHECKING:  # pragma: no cover
    from .._model.model import Model
from .._spectrum.polynomial import polynomial_point, scaled

KINDS = ("hopf", "fold")


def hurwitz_matrix(coeffs: jax.Array) -> jax.Array:
    """The n x n Hurwitz matrix of the monic polynomial ``coeffs`` (n + 1,), highest
    first: H[i, j] = a_{2j - i + 1} (0-based i, j)."""
    n = coeffs.shape[-1] - 1
    padded = jnp.concatenate([coeffs, jnp.zeros(2 * n + 2)])
    i = jnp.arange(n)[:, None]
    j = jnp.arange(n)[None, :]
    k = 2 * j - i + 1
    return jnp.where((k >= 0) & (k <= n), padded[jnp.clip(k, 0, 2 * n)], 0.0)


def hurwitz_determinants(coeffs: jax.Array) -> jax.Array:
    """Δ_1 .. Δ_n of the monic polynomial (..., n + 1): shape (..., n)."""

    def one(c):
        h = hurwitz_matrix(c)
        n = h.shape[0]
        return jnp.stack([det(h[:k, :k]) for k in range(1, n + 1)])

    return jnp.vectorize(one, signature="(k)->(n)")(coeffs)


def delta_n_minus_1(coeffs: jax.Array) -> jax.Array:
    """Δ_{n-1} of the monic polynomial (..., n + 1) (1 for n = 1)."""

    def one(c):
        n = c.shape[0] - 1
        if n == 1:
            return jnp.ones(())
        return det(hurwitz_matrix(c)[: n - 1, : n - 1])

    return jnp.vectorize(one, signature="(k)->()")(coeffs)


def is_hurwitz(coeffs: jax.Array) -> jax.Array:
    """Liénard-Chipart: True where every root of the monic polynomial (..., n + 1)
    has a negative real part.  False on NaN."""
    b, _ = scaled(coeffs)
    n = b.shape[-1] - 1
    positive = jnp.all(b[..., 1:] > 0, axis=-1)
    deltas = hurwitz_determinants(b)
    # Δ_{n-1}, Δ_{n-3}, ... (Δ_k is deltas[..., k - 1]); Δ_n = a_n Δ_{n-1} adds nothing.
    odd = [k for k in range(n - 1, 0, -2)]
    minors = jnp.all(deltas[..., [k - 1 for k in odd]] > 0, axis=-1) if odd else True
    return positive & minors


def boundary_tests(coeffs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(hopf, fold) test functions of the scaled polynomial: Δ_{n-1} and a_n."""
    b, _ = scaled(coeffs)
    return delta_n_minus_1(b), b[..., -1]


def model_point(model: Model, p: ModelParams):
    """(coefficients, valid, stable, hopf test, fold test) at ONE parameter point."""
    coeffs, ok = polynomial_point(model, p)
    hopf, fold = boundary_tests(coeffs)
    stable = ok & is_hurwitz(coeffs)
    return coeffs, ok, stable, jnp.where(ok, hopf, jnp.nan), jnp.where(ok, fold, jnp.nan)


@functools.partial(jax.jit, static_argnums=0)
def model_is_stable(model: Model, p: ModelParams) -> jax.Array:
    """Exact asymptotic stability of ``model``'s linearisation (Liénard-Chipart on its
    characteristic polynomial); False where no valid steady state."""
    return pointwise(lambda q: model_point(model, q)[2], p)


@functools.partial(jax.jit, static_argnums=(0, 2))
def model_test_function(model: Model, p: ModelParams, kind: str = "hopf") -> jax.Array:
    """Δ_{n-1} (``kind="hopf"``) or a_n (``"fold"``) of the scaled characteristic
    polynomial of ``model`` (dimensionless; NaN where invalid)."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    return pointwise(lambda q: model_point(model, q)[3 if kind == "hopf" else 4], p)
