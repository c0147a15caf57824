"""Exact stability of a polynomial of any degree n without its roots: the Hurwitz
determinants and the Liénard-Chipart conditions, and the boundary test functions.

For the monic P(s) = sⁿ + a₁ sⁿ⁻¹ + ... + a_n the Hurwitz matrix is H_ij = a_{2j-i}
(1-based, a₀ = 1, a_k = 0 outside 0..n), Δ_k its leading principal minors.  All roots
have negative real parts iff Δ_1, ..., Δ_n > 0 (Hurwitz), iff every entry of the first
column of Routh's array, r_k = Δ_k/Δ_{k-1}, is positive (:func:`is_hurwitz`, O(n²)
elementwise); by Liénard and Chipart it suffices that

    a_k > 0 for every k,   and   Δ_{n-1} > 0, Δ_{n-3} > 0, Δ_{n-5} > 0, ...

On a path in parameter space along which the a_k stay positive, stability is lost
where Δ_{n-1} changes sign: Δ_{n-1} = Π_{i<j}(s_i + s_j) up to a positive factor
vanishes exactly when two roots sum to zero, a complex pair on the imaginary axis
(Hopf).  a_n = (-1)ⁿ det J = P(0) vanishes when a real root crosses zero (fold).
These are the two test functions; the Note's Δ3 (``tetherjax.boundary_function``) is
Δ_{n-1} for n = 4.

All tests here take the polynomial scaled to roots of order one
(:func:`~tetherjax._spectrum.polynomial.scaled`), which changes no sign.  The test
functions' determinants are evaluated by LU with partial pivoting of the Hurwitz
matrix; near a zero of a Δ_k the sign is decided to round-off, see
tests/test_hurwitz.py for the band measured against eigenvalues on random
polynomials of orders 2-16.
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
from .._spectrum.matrix import eigenvalue_tests, jacobian_eigenvalues_point
from .._spectrum.polynomial import POLYNOMIAL_N, polynomial_point, scaled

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


ROUTH_UNROLLED_N = 12
"""Up to this degree the Routh array is written out (straight-line code); beyond, its
rows are a ``fori_loop`` (the program's size no longer grows with n)."""


def _routh_row(prev: jax.Array, cur: jax.Array) -> jax.Array:
    lead = cur[..., :1]
    nxt = (lead * prev[..., 1:] - prev[..., :1] * cur[..., 1:]) / lead
    return jnp.concatenate([nxt, jnp.zeros_like(lead)], axis=-1)


def routh_column(coeffs: jax.Array) -> jax.Array:
    """The first column r_0 .. r_n of the Routh array of the monic polynomial
    (..., n + 1), highest first, elementwise over the batch: r_0 = 1, r_1 = a_1 and
    r_k = Δ_k / Δ_{k-1} (the Hurwitz determinants' ratios, so Δ_k = r_1 ⋯ r_k).
    Rows: R_0 = (a_0, a_2, ...), R_1 = (a_1, a_3, ...),
    R_{k+1, j} = (R_{k,0} R_{k-1,j+1} - R_{k-1,0} R_{k,j+1}) / R_{k,0}  (Routh 1877:
    Gaussian elimination of the Hurwitz matrix without row exchanges, O(n²)).  A zero
    r_k gives inf or NaN in the later entries: such a polynomial is not stable."""
    n = coeffs.shape[-1] - 1
    w = n // 2 + 2
    pad = jnp.zeros(coeffs.shape[:-1] + (2 * w - (n + 1),), coeffs.dtype)
    full = jnp.concatenate([coeffs, pad], axis=-1)
    prev, cur = full[..., 0::2], full[..., 1::2]
    if n <= ROUTH_UNROLLED_N:
        column = [prev[..., 0], cur[..., 0]]
        for _ in range(2, n + 1):
            prev, cur = cur, _routh_row(prev, cur)
            column.append(cur[..., 0])
        return jnp.stack(column, axis=-1)

    def row(k, carry):
        prev, cur, column = carry
        nxt = _routh_row(prev, cur)
        return cur, nxt, column.at[..., k].set(nxt[..., 0])

    column = jnp.zeros_like(coeffs).at[..., 0].set(prev[..., 0]).at[..., 1].set(cur[..., 0])
    return jax.lax.fori_loop(2, n + 1, row, (prev, cur, column))[2]


def is_hurwitz(coeffs: jax.Array) -> jax.Array:
    """Routh-Hurwitz: True where every root of the monic polynomial (..., n + 1) has
    a negative real part, i.e. every entry of the first column of the Routh array of
    the scaled polynomial is positive (equivalently Δ_1, ..., Δ_n > 0; Liénard and
    Chipart's subset is implied).  False on NaN.  Elementwise over the batch, O(n²)
    per polynomial; measured against the signs of the real parts of known roots on
    random polynomials of orders 2-16 it misclassifies none outside the coefficients'
    own round-off band (tests/test_hurwitz.py), fewer than the LU determinants it
    replaced."""
    b, _ = scaled(coeffs)
    return jnp.all(routh_column(b)[..., 1:] > 0, axis=-1)


def boundary_tests(coeffs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(hopf, fold) test functions of the scaled polynomial: Δ_{n-1} and a_n."""
    b, _ = scaled(coeffs)
    return delta_n_minus_1(b), b[..., -1]


def model_point(model: Model, p: ModelParams):
    """(coefficients, valid, stable, hopf test, fold test) at ONE parameter point.
    Past POLYNOMIAL_N states: (eigenvalues, valid, and the tests of
    :func:`~tetherjax._spectrum.matrix.eigenvalue_tests`)."""
    if model.n_states > POLYNOMIAL_N:
        w, ok = jacobian_eigenvalues_point(model, p)
        stable, hopf, fold = eigenvalue_tests(w)
        return w, ok, ok & stable, jnp.where(ok, hopf, jnp.nan), jnp.where(ok, fold, jnp.nan)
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
