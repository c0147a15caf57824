"""LU factorisation, linear solves, determinants and inverses of small dense matrices
in plain ``jax.numpy`` operations: no LAPACK call, so no program can deadlock in
jaxlib's batched LAPACK kernels (issue 27.15).

Why this exists.  On the CPU, jaxlib 0.10's batched LAPACK kernels (``getrf``,
``trsm``, ``geev``, ...) split the batch over XLA's intra-op thread pool and then
block the calling pool thread until the pieces are done (``ParallelBatchMap`` →
``BlockingCounter::Wait``).  XLA runs independent operations of one program at the
same time on that pool, so two independent batched LAPACK calls can each occupy a
pool thread and wait for pieces queued behind the other: with 2 threads (2 cores)
every thread waits and the program never ends, at 0 % CPU.  ``jnp.linalg.det`` of
the principal minors (one batched ``getrf`` per minor size), the two solves of the
first Lyapunov coefficient and the Hurwitz determinants are such independent calls.
A reproduction without tetherjax is ``benchmarks/lapack_deadlock.py``.

The functions below compute the same quantities as ``jnp.linalg.solve``, ``det`` and
``inv`` — Gaussian elimination with partial (row) pivoting, Golub & Van Loan,
*Matrix Computations*, Alg. 3.4.1 — as ordinary XLA operations, which never block a
thread; their derivatives are those of ``jnp.linalg`` (a custom linear solve, and the
cofactor form of d det that stays finite on matrices of rank n − 1).  They are meant
for the small matrices of the engine (n up to a few tens, any batch): the
elimination is a ``fori_loop`` of n rank-one updates, O(n³) flops per matrix.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _lu_one(a: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """P A = L U of one (n, n) matrix: (lu, perm, sign), L unit lower (strictly below
    the diagonal of ``lu``), U upper, ``a[perm] = L U``, sign = det P.  A column with
    no nonzero pivot is skipped (U gets a zero on its diagonal), as LAPACK's getrf."""
    n = a.shape[-1]
    idx = jnp.arange(n)

    def step(k, carry):
        m, perm, sign = carry
        j = jnp.argmax(jnp.where(idx >= k, jnp.abs(m[:, k]), -1.0))
        rows = jnp.where(idx == k, j, jnp.where(idx == j, k, idx))
        m, perm = m[rows], perm[rows]
        sign = jnp.where(j == k, sign, -sign)
        pivot = m[k, k]
        nonzero = pivot != 0
        below = idx > k
        low = jnp.where(below & nonzero, m[:, k] / jnp.where(nonzero, pivot, 1.0), 0.0)
        m = m - low[:, None] * jnp.where(below, m[k], 0.0)[None, :]
        m = m.at[:, k].set(jnp.where(below, low, m[:, k]))
        return m, perm, sign

    init = (a, idx, jnp.ones((), a.dtype))
    return jax.lax.fori_loop(0, n, step, init)


def lu_factor(a: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """LU with partial pivoting of ``a`` (..., n, n): ``(lu, perm, sign)`` with
    ``a[..., perm, :] = L U`` per matrix and sign = det P = ±1."""
    return jnp.vectorize(_lu_one, signature="(n,n)->(n,n),(n),()")(a)


def _forward(lu: jax.Array, y: jax.Array, unit: bool) -> jax.Array:
    """Solve L x = y for the lower triangle of ``lu`` (unit diagonal if ``unit``),
    y (n, m)."""
    n = lu.shape[-1]
    idx = jnp.arange(n)

    def step(k, y):
        yk = y[k] if unit else y[k] / lu[k, k]
        y = y.at[k].set(yk)
        return y - jnp.where(idx > k, lu[:, k], 0.0)[:, None] * yk[None, :]

    return jax.lax.fori_loop(0, n, step, y)


def _backward(lu: jax.Array, y: jax.Array, unit: bool) -> jax.Array:
    """Solve U x = y for the upper triangle of ``lu`` (unit diagonal if ``unit``),
    y (n, m)."""
    n = lu.shape[-1]
    idx = jnp.arange(n)

    def step(i, y):
        k = n - 1 - i
        yk = y[k] if unit else y[k] / lu[k, k]
        y = y.at[k].set(yk)
        return y - jnp.where(idx < k, lu[:, k], 0.0)[:, None] * yk[None, :]

    return jax.lax.fori_loop(0, n, step, y)


def lu_solve(lu: jax.Array, perm: jax.Array, b: jax.Array, transpose: bool = False) -> jax.Array:
    """x with A x = b (or Aᵀ x = b, not conjugated), A = Pᵀ L U from :func:`lu_factor`
    of ONE matrix; b (n,) or (n, m)."""
    vector = b.ndim == 1
    y = (b[:, None] if vector else b).astype(jnp.result_type(lu, b))
    if transpose:  # Aᵀ = Uᵀ Lᵀ P
        y = _forward(lu.T, y, unit=False)
        y = _backward(lu.T, y, unit=True)
        y = jnp.zeros_like(y).at[perm].set(y)
    else:
        y = _forward(lu, y[perm], unit=True)
        y = _backward(lu, y, unit=False)
    return y[:, 0] if vector else y


def _solve_one(a: jax.Array, b: jax.Array) -> jax.Array:
    lu, perm, _ = _lu_one(jax.lax.stop_gradient(a))
    # As jnp.linalg.solve: the derivative comes from the linear system itself
    # (dx = A⁻¹ (db − dA x)), never from the elimination.
    return jax.lax.custom_linear_solve(
        lambda x: a @ x, b,
        solve=lambda _, x: lu_solve(lu, perm, x),
        transpose_solve=lambda _, x: lu_solve(lu, perm, x, transpose=True),
    )  # fmt: skip


def solve(a: jax.Array, b: jax.Array) -> jax.Array:
    """x with A x = b, as ``jnp.linalg.solve``: a (..., n, n), b (..., n) or
    (..., n, m) with a's batch shape.  NaN or infinite where A is singular."""
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    dtype = jnp.result_type(a, b)
    a, b = a.astype(dtype), b.astype(dtype)
    if b.ndim == a.ndim - 1:
        return jnp.vectorize(_solve_one, signature="(n,n),(n)->(n)")(a, b)
    return jnp.vectorize(_solve_one, signature="(n,n),(n,m)->(n,m)")(a, b)


def inv(a: jax.Array) -> jax.Array:
    """A⁻¹ of ``a`` (..., n, n), as ``jnp.linalg.inv``."""
    a = jnp.asarray(a)
    eye = jnp.broadcast_to(jnp.eye(a.shape[-1], dtype=a.dtype), a.shape)
    return solve(a, eye)


def _det_one(a: jax.Array) -> jax.Array:
    lu, _, sign = _lu_one(a)
    return sign * jnp.prod(jnp.diagonal(lu))


def _cofactor_solve(a: jax.Array, b: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(det A, adj(A) b) of one matrix, finite for rank n − 1 (and zero below), as
    jax.numpy.linalg's derivative of det: with P A = L U, adj(A) b = det(U) U⁻¹ L⁻¹ P b;
    replacing u_nn by 1/∏_{i<n} u_ii keeps the last component finite when u_nn = 0
    and the others are multiplied by det A (zero then)."""
    lu, perm, sign = _lu_one(a)
    partial = jnp.cumprod(jnp.diagonal(lu)) * sign
    full = partial[-1]
    lu = lu.at[-1, -1].set(1.0 / partial[-2])
    ones = _backward(lu, jnp.ones((a.shape[-1], 1), a.dtype), unit=False)
    low_rank = jnp.any(~jnp.isfinite(ones))
    x = jnp.where(low_rank, 0.0, b)[perm]
    x = _forward(lu, x, unit=True)
    x = jnp.concatenate([x[:-1] * full, x[-1:]], axis=0)
    x = _backward(lu, x, unit=False)
    return full, jnp.where(low_rank, 0.0, x)


@jax.custom_jvp
def _det(a: jax.Array) -> jax.Array:
    return _det_one(a)


@_det.defjvp
def _det_jvp(primals, tangents):
    (a,), (da,) = primals, tangents
    value, z = _cofactor_solve(a, da)
    return value, jnp.trace(z)


def _det_small(a: jax.Array) -> jax.Array:
    """The determinant's polynomial for n <= 3 (as ``jnp.linalg.det``: exact
    derivatives everywhere, singular or not)."""
    n = a.shape[-1]
    e = lambda i, j: a[..., i, j]  # noqa: E731
    if n == 1:
        return e(0, 0)
    if n == 2:
        return e(0, 0) * e(1, 1) - e(0, 1) * e(1, 0)
    return (e(0, 0) * e(1, 1) * e(2, 2) + e(0, 1) * e(1, 2) * e(2, 0)
            + e(0, 2) * e(1, 0) * e(2, 1) - e(0, 2) * e(1, 1) * e(2, 0)
            - e(0, 0) * e(1, 2) * e(2, 1) - e(0, 1) * e(1, 0) * e(2, 2))  # fmt: skip


def det(a: jax.Array) -> jax.Array:
    """det A of ``a`` (..., n, n), as ``jnp.linalg.det``: the polynomial for n <= 3,
    otherwise the product of the pivots, whose derivative adj(A)ᵀ (the cofactor form)
    stays finite on matrices of rank n − 1 (exact where the zero pivot is the last)."""
    a = jnp.asarray(a)
    if a.shape[-1] <= 3:
        return _det_small(a)
    return jnp.vectorize(_det, signature="(n,n)->()")(a)


