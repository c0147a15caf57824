"""All roots of a real monic polynomial of any degree n by the Aberth-Ehrlich
simultaneous iteration, with a custom JVP by the implicit function theorem,
ds = -(∂P/∂a · da)/P'(s): eigenvalues for any model on every JAX backend
(``jnp.linalg.eigvals`` runs only on CPU).

The iteration runs on the polynomial scaled to roots of order one
(:func:`~tetherjax._spectrum.polynomial.scaled`), from n points on the circles of
the Newton polygon's radii (:func:`newton_polygon_radii`) at angles offset from the
real axis (so that conjugate pairs are approached symmetrically), a fixed number of steps (static, so
every point of a batch does the same work and the result does not depend on the
batch), in real arithmetic.  Aberth's iteration converges cubically to simple
roots; a multiple root is found to about eps^{1/m}, as by any method on the
coefficients.

**Accuracy near repeated roots.**  An m-fold root (or a cluster of m roots closer than
about ρ eps^{1/m}, ρ the root scale of :func:`~tetherjax._spectrum.polynomial.
root_scale`) is perturbed by ~ ρ (κ eps)^{1/m} by the rounding of the coefficients
(κ of order one for well-scaled coefficients; eps = 2.2e-16): measured ~1e-8 ρ for a
double root, ~1e-5 ρ for a triple and ~1e-4 ρ for a quadruple one ((s + 1)^m), the
m copies split in the complex plane, so a real part within that distance of the axis
has no significant sign.  (A root that is exactly 0 with exactly zero coefficients is
returned as ~1e-30: a growth rate of that size is zero.)  ``growth_rate`` next to a
repeated root therefore carries that error, and stability must be decided by the
Hurwitz test on the coefficients (``Model.is_stable``), which needs no roots.  The
derivative ds = -(∂P/∂a · da)/P'(s) grows like 1/P'(s) there, as the true derivative
does (it is infinite at a multiple root).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .._model.parameters import ModelParams, pointwise

if TYPE_CHECKING:  # pragma: no cover
    from .._model.model import Model
from .matrix import jacobian_eigenvalues_point, ordered
from .polynomial import POLYNOMIAL_N, polynomial_point, scaled

ABERTH_STEPS = 32
"""Aberth iterations, a fixed number (every point of a batch does the same work, and
a point's roots do not depend on its batch).  32 steps in real arithmetic reach the
accuracy that 60 complex steps and 2 Newton polishing steps reached before (LAPACK's
eigenvalues on random matrices of orders 4-16: the same largest distance, 1.6e-14 of
the spectral radius at n = 5) at 3.5-10x the speed."""

ABERTH_UNROLLED_N = 5
"""Up to this degree the iteration's pair sums are written out per root (fastest);
beyond, they are arrays over the roots (a program of fixed size)."""


def _horner(coeffs: jax.Array, z: jax.Array) -> tuple[jax.Array, jax.Array]:
    """P(z) and P'(z) for coefficients highest first (..., n + 1) and points (..., m)."""
    value = jnp.ones_like(z) * coeffs[..., :1]
    slope = jnp.zeros_like(z)
    for k in range(1, coeffs.shape[-1]):
        slope = slope * z + value
        value = value * z + coeffs[..., k : k + 1]
    return value, slope


def _horner_ri(b, zr, zi):
    """P and P' at z = zr + i zi (real arithmetic) for real coefficients ``b``
    (a sequence, highest first)."""
    vr, vi = jnp.ones_like(zr), jnp.zeros_like(zr)
    sr, si = jnp.zeros_like(zr), jnp.zeros_like(zr)
    for k in range(1, len(b)):
        sr, si = sr * zr - si * zi + vr, sr * zi + si * zr + vi
        vr, vi = vr * zr - vi * zi + b[k], vr * zi + vi * zr
    return vr, vi, sr, si


def _aberth_update(b, zr, zi, sr_pairs, si_pairs):
    """z - w / (1 - w S), w = P/P', S = Σ_j 1/(z - z_j): one Aberth-Ehrlich step of
    every root (arrays or scalars alike); a non-finite result keeps the root."""
    vr, vi, sr, si = _horner_ri(b, zr, zi)
    inv = 1.0 / (sr * sr + si * si)
    wr, wi = (vr * sr + vi * si) * inv, (vi * sr - vr * si) * inv
    dr = 1.0 - (wr * sr_pairs - wi * si_pairs)
    di = -(wr * si_pairs + wi * sr_pairs)
    inv = 1.0 / (dr * dr + di * di)
    nr = zr - (wr * dr + wi * di) * inv
    ni = zi - (wi * dr - wr * di) * inv
    ok = jnp.isfinite(nr) & jnp.isfinite(ni)
    return jnp.where(ok, nr, zr), jnp.where(ok, ni, zi)


def newton_polygon_radii(b: jax.Array) -> jax.Array:
    """Starting moduli of the n roots of b (n + 1,), highest first, from the upper
    convex hull of the points (k, log|b_k|) (Bini 1996, "Numerical computation of
    polynomial zeros by means of Aberth's method", Sec. 4): the hull's edge over
    [r, r + 1] has slope log ρ_r, and a polynomial whose roots come in groups of very
    different size (the fast and slow modes of a tether) gets one circle per group
    instead of one circle for all (which took more than 32 steps to sort them).  The
    edge over [r, r + 1] is the pair i <= r < j whose chord is highest at r + 1/2."""
    n = b.shape[-1] - 1
    mags = jnp.abs(b)
    logs = jnp.where(mags > 0, jnp.log(jnp.where(mags > 0, mags, 1.0)), -1e300)
    i = np.arange(n + 1)[:, None]
    j = np.arange(n + 1)[None, :]
    width = np.where(j > i, j - i, 1).astype(np.float64)
    slope = (logs[None, :] - logs[:, None]) / width
    radii = []
    for r in range(n):
        pairs = (i <= r) & (j > r)
        height = jnp.where(pairs, logs[:, None] + slope * (r + 0.5 - i), -jnp.inf)
        best = jnp.argmax(height.reshape(-1))
        radii.append(slope.reshape(-1)[best])
    radius = jnp.exp(jnp.clip(jnp.stack(radii), -300.0, 300.0))
    return jnp.where(jnp.isfinite(radius) & (radius > 0), radius, 1.0)


def _aberth(b: jax.Array) -> jax.Array:
    """Roots of the monic polynomial b (n + 1,), highest first (complex (n,)), by
    :data:`ABERTH_STEPS` Aberth-Ehrlich steps in real arithmetic (complex division as
    one real reciprocal of |d|², the pair sums antisymmetric)."""
    n = b.shape[-1] - 1
    radius = newton_polygon_radii(b)
    angles = 2.0 * np.pi * np.arange(n) / n + 0.4
    z0 = (radius * jnp.asarray(np.cos(angles)), radius * jnp.asarray(np.sin(angles)))
    coeffs = [b[k] for k in range(n + 1)]

    if n <= ABERTH_UNROLLED_N:
        def step(_, z):
            zr, zi = [z[0][i] for i in range(n)], [z[1][i] for i in range(n)]
            pr, pi = [0.0] * n, [0.0] * n
            for i in range(n):
                for j in range(i + 1, n):
                    dr, di = zr[i] - zr[j], zi[i] - zi[j]
                    inv = 1.0 / (dr * dr + di * di)
                    rr, ri = dr * inv, -di * inv
                    pr[i], pi[i] = pr[i] + rr, pi[i] + ri
                    pr[j], pi[j] = pr[j] - rr, pi[j] - ri
            new = [_aberth_update(coeffs, zr[i], zi[i], pr[i], pi[i]) for i in range(n)]
            return jnp.stack([u for u, _ in new]), jnp.stack([v for _, v in new])
    else:
        eye = jnp.eye(n, dtype=bool)

        def step(_, z):
            zr, zi = z
            dr, di = zr[:, None] - zr[None, :], zi[:, None] - zi[None, :]
            inv = jnp.where(eye, 0.0, 1.0 / jnp.where(eye, 1.0, dr * dr + di * di))
            return _aberth_update(coeffs, zr, zi, jnp.sum(dr * inv, -1), jnp.sum(-di * inv, -1))

    zr, zi = jax.lax.fori_loop(0, ABERTH_STEPS, step, z0)
    return jax.lax.complex(zr, zi)


def aberth_roots(coeffs: jax.Array) -> jax.Array:
    """All n roots of the monic polynomials ``coeffs`` (..., n + 1), highest first,
    unordered and without a custom derivative (for callers that define their own)."""
    b, rho = scaled(coeffs)
    return jnp.vectorize(_aberth, signature="(k)->(n)")(b) * rho[..., None].astype(jnp.complex128)


@jax.custom_jvp
def polynomial_roots(coeffs: jax.Array) -> jax.Array:
    """All n roots of the real monic polynomial ``coeffs`` (..., n + 1), highest
    power first: complex (..., n), ordered by decreasing real part (a conjugate
    pair: Im > 0 first)."""
    roots = aberth_roots(coeffs)
    return ordered(roots)


@polynomial_roots.defjvp
def _polynomial_roots_jvp(primals, tangents):
    (coeffs,), (dcoeffs,) = primals, tangents
    roots = polynomial_roots(coeffs)
    # Implicit function theorem on P(s; a) = 0: ds = -(Σ_k da_k s^{n-k}) / P'(s).
    dp, _ = _horner(dcoeffs.astype(roots.dtype), roots)
    _, slope = _horner(coeffs.astype(roots.dtype), roots)
    return roots, -dp / slope


ROOTS_N = 4
"""Largest number of states whose eigenvalues come from the characteristic
polynomial's roots on the CPU; beyond, from LAPACK's ``geev`` of the Jacobian, which
on the CPU is both faster and closer there (measured, 2-core AMD EPYC, µs per point
for the roots against geev of the same Jacobians: 2.7 against 1.7 at n = 5, 17.7
against 5.4 at n = 8, 76 against 11 at n = 12; the roots lie within 5.6e-13 (n = 8)
and 2.1e-9 (n = 12) of geev's eigenvalues in units of the spectral radius,
:mod:`tetherjax._spectrum.matrix`).  On other backends, where JAX has no ``geev``,
the roots serve up to :data:`~tetherjax._spectrum.polynomial.POLYNOMIAL_N`."""


def lapack_eigenvalues(model: Model) -> bool:
    """Whether the model's eigenvalues are LAPACK's (:data:`ROOTS_N`): past
    POLYNOMIAL_N states always, past ROOTS_N on the CPU."""
    n = model.n_states
    return n > POLYNOMIAL_N or (n > ROOTS_N and jax.default_backend() == "cpu")


def eigenvalues_point(model: Model, p: ModelParams) -> tuple[jax.Array, jax.Array]:
    """(eigenvalues by decreasing real part, valid) at ONE point: the roots of the
    characteristic polynomial, or LAPACK's eigenvalues where
    :func:`lapack_eigenvalues`."""
    if lapack_eigenvalues(model):
        return jacobian_eigenvalues_point(model, p)
    coeffs, ok = polynomial_point(model, p)
    return roots_where_valid(coeffs, ok), ok


def roots_where_valid(coeffs: jax.Array, ok: jax.Array) -> jax.Array:
    """:func:`polynomial_roots` of ONE point's coefficients where ``ok``, NaN elsewhere
    (the iteration runs on a harmless stand-in there, for NaN-free derivatives)."""
    n = coeffs.shape[-1] - 1
    stand_in = jnp.zeros(n + 1).at[0].set(1.0).at[-1].set(1.0)  # sⁿ + 1, simple roots
    roots = polynomial_roots(jnp.where(ok, coeffs, stand_in))
    return jnp.where(ok, roots, jnp.nan + 0j)


def largest_real_part(w: jax.Array) -> jax.Array:
    """max Re λ over the eigenvalues ``w`` (..., n) (1/time); NaN where any of them is
    NaN.  The guard is not redundant: XLA:CPU's vectorised max reduction may drop a NaN
    (measured: -inf for invalid points inside the tiles' loop of ``pointwise``)."""
    return jnp.where(jnp.any(jnp.isnan(w.real), axis=-1), jnp.nan, jnp.max(w.real, axis=-1))


@functools.partial(jax.jit, static_argnums=0)
def model_eigenvalues(model: Model, p: ModelParams) -> jax.Array:
    """Eigenvalues of the Jacobian of ``model`` at its steady state, ``p.shape + (n,)``
    (1/time), by decreasing real part; NaN where invalid."""
    return pointwise(lambda q: eigenvalues_point(model, q)[0], p)


@functools.partial(jax.jit, static_argnums=0)
def model_growth_rate(model: Model, p: ModelParams) -> jax.Array:
    """max Re s over the eigenvalues (1/time): positive means a growing mode."""
    return pointwise(lambda q: largest_real_part(eigenvalues_point(model, q)[0]), p)
