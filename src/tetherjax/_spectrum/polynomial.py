"""Characteristic polynomial det(s I - A) of a general real n x n matrix, computed
stably.  By default, for every n: the Samuelson-Berkowitz algorithm, division-free,
whose terms are products along closed walks of A (small coefficients from small
entries keep their relative accuracy), written out for n <= 6 (:func:`berkowitz`) and
with rolled loops beyond (:func:`berkowitz_rolled`, a program of fixed size).  On
request (``method="la_budde"``): a diagonal balancing by powers of two (Parlett & Reinsch), a Householder
reduction to upper Hessenberg form H (orthogonal, so backward stable), and La Budde's
recurrence on H (Rehman & Ipsen, "La Budde's method for computing characteristic
polynomials", 2011):

    c₀ = 1,  c₁(s) = s - h₁₁,
    c_i(s) = (s - h_ii) c_{i-1}(s) - Σ_{m=1}^{i-1} h_{i-m,i} β_i β_{i-1} ⋯ β_{i-m+1} c_{i-m-1}(s),

β_i = h_{i,i-1}, c_n the characteristic polynomial.  Unlike Faddeev-LeVerrier (whose
error grows with the norm of matrix powers) its error is bounded by the Hessenberg
entries.

The coefficients are backward stable (those of a matrix within a few ulps of A, entrywise
in the balanced form); what that means for repeated roots is in
:mod:`tetherjax._spectrum.roots` (an m-fold root moves by ~ρ eps^{1/m}).

For the stability tests the polynomial is also scaled to roots of order one,
σ = s/ρ with ρ = max_k |a_k|^{1/k} (a positive factor per coefficient, so signs, the
Hurwitz conditions and the zeros of the test functions are unchanged).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import functools

import jax
import jax.numpy as jnp

from .._linearisation.jacobian import jacobian_point
from .._model.parameters import ModelParams, pointwise

if TYPE_CHECKING:  # pragma: no cover
    from .._model.model import Model

BALANCE_SWEEPS = 4


def balance(a: jax.Array) -> jax.Array:
    """D⁻¹ A D with D diagonal, powers of two, equalising row and column norms
    (a similarity: same polynomial, exactly; D carries no derivative)."""
    n = a.shape[-1]
    off = 1.0 - jnp.eye(n)
    for _ in range(BALANCE_SWEEPS):
        for i in range(n):
            col = jnp.sum(jnp.abs(a[:, i]) * off[:, i])
            row = jnp.sum(jnp.abs(a[i, :]) * off[i, :])
            good = (col > 0) & (row > 0) & jnp.isfinite(col) & jnp.isfinite(row)
            ratio = jnp.where(good, row / jnp.where(good, col, 1.0), 1.0)
            f = jax.lax.stop_gradient(jnp.exp2(jnp.round(0.5 * jnp.log2(ratio))))
            d = jnp.ones(n).at[i].set(f)
            a = a * d[None, :] / d[:, None]
    return a


def hessenberg(a: jax.Array) -> jax.Array:
    """Upper Hessenberg H = Qᵀ A Q by n - 2 Householder reflections."""
    n = a.shape[-1]
    h = a
    idx = jnp.arange(n)
    for k in range(n - 2):
        x = jnp.where(idx > k, h[:, k], 0.0)
        tail2 = jnp.sum(jnp.where(idx > k + 1, x * x, 0.0))
        head = h[k + 1, k]
        norm2 = tail2 + head * head
        has = norm2 > 0
        norm = jnp.where(has, jnp.sqrt(jnp.where(has, norm2, 1.0)), 0.0)
        sign = jnp.where(head >= 0, 1.0, -1.0)
        v = x.at[k + 1].add(sign * norm)
        vv = jnp.sum(v * v)
        beta = jnp.where(vv > 0, 2.0 / jnp.where(vv > 0, vv, 1.0), 0.0)
        # H <- P H P, P = I - beta v vᵀ
        h = h - beta * jnp.outer(v, v @ h)
        h = h - beta * jnp.outer(h @ v, v)
        # Entries below the subdiagonal of column k are zero in exact arithmetic.
        h = h.at[:, k].set(jnp.where(idx > k + 1, 0.0, h[:, k]))
    return h


def la_budde(h: jax.Array) -> jax.Array:
    """Coefficients of det(s I - H) for upper Hessenberg H, highest power first
    (leading 1), by La Budde's recurrence."""
    n = h.shape[-1]
    polys = [jnp.zeros(n + 1).at[0].set(1.0)]  # lowest power first

    def times_s(c):
        return jnp.concatenate([jnp.zeros(1), c[:-1]])

    for i in range(n):  # polys[i + 1] = det(s I - H[:i+1, :i+1])
        c = times_s(polys[i]) - h[i, i] * polys[i]
        beta = 1.0
        for m in range(1, i + 1):
            beta = beta * h[i - m + 1, i - m]
            c = c - h[i - m, i] * beta * polys[i - m]
        polys.append(c)
    return polys[n][::-1]


def berkowitz(a: jax.Array) -> jax.Array:
    """det(s I - A) of one matrix ``a`` (n, n), highest power first, leading 1, by the
    Samuelson-Berkowitz algorithm: division-free and unrolled (≈ n⁴/4 multiply-adds:
    156 for n = 5, 1 024 for n = 8; one straight-line fusion, no loop, no LU).

    With A_k the leading k x k block, R_k = A[k, :k], C_k = A[:k, k], the polynomial
    of A_{k+1} is the product of the Toeplitz matrix with first column
    (1, -a_kk, -R_k C_k, -R_k A_k C_k, ..., -R_k A_k^{k-1} C_k) and the polynomial of
    A_k (Berkowitz 1984; Abdeljaoued & Lombardi 2004, Sec. 8).  Every term it sums is
    a product of entries along a closed walk of A, so, like the principal minors, it
    keeps the relative accuracy of coefficients that come from small entries (a_1 =
    -trace A summed from the diagonal; the damping of a lightly damped system), and a
    diagonal similarity by powers of two changes no term (each walk's factors cancel
    exactly).  Its derivative is that of a polynomial in the entries, exact
    everywhere."""
    n = a.shape[-1]
    one = jnp.ones_like(a[0, 0])
    c = [one, -a[0, 0]]
    for k in range(1, n):
        toeplitz = [one, -a[k, k]]
        v = [a[i, k] for i in range(k)]  # C_k, then A_k C_k, A_k² C_k, ...
        for j in range(k):
            toeplitz.append(-_dot([a[k, i] for i in range(k)], v))
            if j < k - 1:
                v = [_dot([a[i, m] for m in range(k)], v) for i in range(k)]
        c = [_dot([toeplitz[i - j] for j in range(max(0, i - k - 1), min(i, k) + 1)],
                  [c[j] for j in range(max(0, i - k - 1), min(i, k) + 1)]) for i in range(k + 2)]  # fmt: skip
    return jnp.stack(c)


def berkowitz_rolled(a: jax.Array) -> jax.Array:
    """:func:`berkowitz` with its loops rolled: ``fori_loop`` over the leading blocks
    k and over the powers j, every vector padded to n and masked to the block (≈ n⁴
    multiply-adds instead of n⁴/4, but a program whose size does not grow with n:
    it compiles in ~0.4 s for any n, against 3.4 s unrolled at n = 8 and 10 s for the
    Hessenberg-La Budde path at n = 12).  The same sums, in the same order of terms
    within each product, so it keeps Berkowitz's accuracy."""
    n = a.shape[-1]
    idx = jnp.arange(n)
    degree = jnp.arange(n + 1)
    first = jnp.zeros(n + 1, a.dtype).at[0].set(1.0).at[1].set(-a[0, 0])

    def block(k, c):
        inside = idx < k
        row = jnp.where(inside, a[k], 0.0)
        ak = jnp.where(inside[:, None] & inside[None, :], a, 0.0)
        toeplitz = jnp.zeros(n + 1, a.dtype).at[0].set(1.0).at[1].set(-a[k, k])

        def power(j, carry):  # toeplitz[j + 2] = -R_k A_k^j C_k
            t, v = carry
            return t.at[j + 2].set(jnp.where(j < k, -(row @ v), 0.0)), ak @ v

        toeplitz, _ = jax.lax.fori_loop(0, n - 1, power, (toeplitz, jnp.where(inside, a[:, k], 0.0)))

        def shift(m, carry):  # new_i = Σ_m toeplitz_m c_{i-m}
            acc, shifted = carry
            return acc + toeplitz[m] * shifted, jnp.concatenate([jnp.zeros(1, a.dtype), shifted[:-1]])

        new = jax.lax.fori_loop(0, n + 1, shift, (jnp.zeros_like(c), c))[0]
        return jnp.where(degree <= k + 1, new, 0.0)

    return jax.lax.fori_loop(1, n, block, first)


def _dot(x: list[jax.Array], y: list[jax.Array]) -> jax.Array:
    out = x[0] * y[0]
    for u, w in zip(x[1:], y[1:]):
        out = out + u * w
    return out


METHODS = ("berkowitz", "la_budde")
BERKOWITZ_N = 6
"""Largest n whose default polynomial is Berkowitz's written out (its program grows
like n⁴); beyond it the same algorithm rolled (:func:`berkowitz_rolled`)."""
DEFAULT_METHOD = "berkowitz"
"""The engine's polynomial: Samuelson-Berkowitz for n <= :data:`BERKOWITZ_N` (as
accurate as the sums of principal minors by LU it replaced — both sum closed walks of
A — at a fraction of their compile time: 0.9 s against 15 s for n = 4, 12 s against
31 s for n = 8, 50 matrices, loaded 2 cores); La Budde's recurrence on request."""


POLYNOMIAL_N = 12
"""Largest number of states whose spectrum and stability the engine takes from the
characteristic polynomial; beyond, from the Jacobian's eigenvalues by LAPACK
(:mod:`tetherjax._spectrum.matrix`, which says why)."""


def _polynomial(m: jax.Array, method: str = DEFAULT_METHOD) -> jax.Array:
    n = m.shape[-1]
    if method == "berkowitz":
        return berkowitz(m) if n <= BERKOWITZ_N else berkowitz_rolled(m)
    return la_budde(hessenberg(balance(m)))


def characteristic_polynomial(a: jax.Array, method: str = DEFAULT_METHOD) -> jax.Array:
    """det(s I - A) for real square matrices ``a`` (..., n, n): coefficients
    (..., n + 1), highest power first, leading 1."""
    fn = lambda m: _polynomial(m, method)  # noqa: E731
    return jnp.vectorize(fn, signature="(n,n)->(k)")(a)


def root_scale(coeffs: jax.Array) -> jax.Array:
    """ρ = max_k |a_k|^{1/k} of a monic polynomial (highest first): every root has
    |s| < 2ρ (Fujiwara), and the largest is of order ρ.  1 where all a_k = 0; no
    derivative (a positive factor that changes no sign and no zero)."""
    n = coeffs.shape[-1] - 1
    k = jnp.arange(1, n + 1, dtype=jnp.float64).reshape((1,) * (coeffs.ndim - 1) + (n,))
    mags = jnp.abs(coeffs[..., 1:])
    safe = jnp.where(mags > 0, mags, 1.0)
    powers = jnp.where(mags > 0, jnp.exp(jnp.log(safe) / k), 0.0)
    rho = jnp.max(powers, axis=-1)
    rho = jnp.where(jnp.isfinite(rho) & (rho > 0), rho, 1.0)
    return jax.lax.stop_gradient(rho)


def scaled(coeffs: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(b, ρ): the monic polynomial in σ = s/ρ, b_k = a_k / ρ^k, and ρ."""
    n = coeffs.shape[-1] - 1
    rho = root_scale(coeffs)
    k = jnp.arange(n + 1, dtype=jnp.float64).reshape((1,) * (coeffs.ndim - 1) + (n + 1,))
    powers = rho[..., None] ** k
    return coeffs / powers, rho


def polynomial_point(model: Model, p: ModelParams) -> tuple[jax.Array, jax.Array]:
    """(coefficients of det(s I - J), valid) at ONE parameter point."""
    jac, ok = jacobian_point(model, p)
    safe = jnp.where(ok, jac, jnp.eye(jac.shape[-1]))
    coeffs = _polynomial(safe)
    return jnp.where(ok, coeffs, jnp.nan), ok


@functools.partial(jax.jit, static_argnums=0)
def model_polynomial(model: Model, p: ModelParams) -> jax.Array:
    """det(s I - J) of ``model`` at its steady state: ``p.shape + (n + 1,)``,
    highest power first (1, 1/time, ..., 1/timeⁿ); NaN where invalid."""
    return pointwise(lambda q: polynomial_point(model, q)[0], p)
