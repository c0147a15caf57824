"""Eigenvalues with right and left eigenvectors of a small real matrix.

On the CPU they are LAPACK's (``geev`` with both vectors, one call).  Unlike the
batched LU (``getrf``), two independent batched ``geev`` calls in one program have not
deadlocked (:mod:`tetherjax._numerics.linear_solve`): 330 runs of two of them on
2·10⁴-10⁵ matrices on 2 cores all finished, where ``benchmarks/lapack_deadlock.py``
hangs 3 runs in 10.  On other backends, in plain ``jax.numpy`` operations: the eigenvalues are the roots of the characteristic polynomial
(:func:`~tetherjax._spectrum.polynomial.characteristic_polynomial`, Aberth's
iteration in :mod:`~tetherjax._spectrum.roots`), the engine's own spectrum, up to
n = :data:`~tetherjax._spectrum.polynomial.POLYNOMIAL_N`; beyond, LAPACK's eigenvalues
(one ``geev`` call, the only one of its program: :mod:`tetherjax._spectrum.matrix`); each
eigenvector is then found by inverse iteration (Wilkinson): with M = A − λ I = Pᵀ L U
from one LU factorisation (a pivot that vanishes is replaced by ε‖A‖, which only
scales the solution), two solves M x = b give the right eigenvector and two solves
Mᵀ y = b the left one (yᵀ A = λ yᵀ), since the component along the eigenvector grows by
1/|λ − λ̂| per solve.  Left vectors are normalised to yᵀ x = 1, as the rows of V⁻¹.

Meant as a first guess that callers refine (the Hopf pair of
:func:`~tetherjax._criticality.lyapunov.critical_pair` is refined by bordered
solves); for a repeated eigenvalue the vectors are as ill-determined as LAPACK's.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._numerics.linear_solve import lu_factor, lu_solve
from .polynomial import POLYNOMIAL_N, characteristic_polynomial
from .roots import aberth_roots

INVERSE_STEPS = 2


def _unit(x: jax.Array) -> jax.Array:
    norm = jnp.sqrt(jnp.sum(jnp.abs(x) ** 2))
    return x / jnp.where(norm > 0, norm, 1.0).astype(x.dtype)


def _pair(a: jax.Array, lam: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Right and left eigenvectors of ``a`` (n, n) for its eigenvalue ``lam``."""
    n = a.shape[-1]
    eps = jnp.finfo(jnp.float64).eps
    tiny = eps * jnp.maximum(jnp.max(jnp.abs(a)), jnp.abs(lam))
    tiny = jnp.where(tiny > 0, tiny, eps)
    lu, perm, _ = lu_factor(a.astype(jnp.complex128) - lam * jnp.eye(n, dtype=jnp.complex128))
    idx = jnp.arange(n)
    d = lu[idx, idx]
    lu = lu.at[idx, idx].set(jnp.where(jnp.abs(d) < tiny, tiny.astype(d.dtype), d))
    # A start with no special structure (components of unequal size and phase).
    k = jnp.arange(n, dtype=jnp.float64)
    start = jax.lax.complex(1.0 + k / n, 0.0 * k) * jnp.exp(jax.lax.complex(0.0 * k, 0.7 + k))
    right, left = start, start
    for _ in range(INVERSE_STEPS):
        right = _unit(lu_solve(lu, perm, right))
        left = _unit(lu_solve(lu, perm, left, transpose=True))
    return right, left


def _eig_one(a: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    if jax.default_backend() == "cpu":
        # LAPACK's geev with both eigenvectors: one call, compiled in no time (the
        # polynomial's roots and the inverse iterations below were 1.9 s of the
        # compile time of a criticality at n = 4).
        w, vl, vr = jax.lax.linalg.eig(a, compute_left_eigenvectors=True, compute_right_eigenvectors=True)
        u = jnp.conj(vl).T  # rows: uᵀ A = λ uᵀ
        dot = jnp.sum(u * vr.T, axis=-1)
        return w, vr, u / jnp.where(dot != 0, dot, 1.0 + 0j)[:, None]
    if a.shape[-1] > POLYNOMIAL_N:  # the polynomial's roots are too far off there
        w = jnp.linalg.eigvals(a)
    else:
        w = aberth_roots(characteristic_polynomial(a))
    v, u = jax.vmap(lambda lam: _pair(a, lam))(w)  # (n, n) each: one vector per row
    dot = jnp.sum(u * v, axis=-1)
    u = u / jnp.where(dot != 0, dot, 1.0 + 0j)[:, None]
    return w, v.T, u


def eig(a: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Eigen-decomposition of real matrices ``a`` (..., n, n) without LAPACK:
    (w, V, U) with w (..., n) the eigenvalues (unordered, complex), A V[:, k] =
    w_k V[:, k] (unit columns) and U[k, :] A = w_k U[k, :], U[k, :] · V[:, k] = 1 (the
    rows of V⁻¹ where the eigenvalues are simple).  No derivative: use it for first
    guesses under ``stop_gradient``."""
    a = jax.lax.stop_gradient(jnp.asarray(a, dtype=jnp.float64))
    return jnp.vectorize(_eig_one, signature="(n,n)->(n),(n,n),(n,n)")(a)
