"""All roots of a real monic polynomial of any degree n by the Aberth-Ehrlich
simultaneous iteration, with a custom JVP by the implicit function theorem,
ds = -(∂P/∂a · da)/P'(s): eigenvalues for any model on every JAX backend
(``jnp.linalg.eigvals`` runs only on CPU).

The iteration runs on the polynomial scaled to roots of order one
(:func:`~tetherjax._spectrum.polynomial.scaled`), from n points on a circle of the
geometric-mean radius |b_n|^{1/n} at angles offset from the real axis (so that
conjugate pairs are approached symmetrically), a fixed number of steps (static, so
every point of a batch does the same work and the result does not depend on the
batch), then Newton polishing steps.  Aberth's iteration converges cubically to simple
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

from .._model.parameters import ModelParams, pointwise

if TYPE_CHECKING:  # pragma: no cover
    from .._model.model import Model
from .polynomial import polynomial_point, scaled

ABERTH_STEPS = 60
NEWTON_POLISH = 2


def _horner(coeffs: jax.Array, z: jax.Array) -> tuple[jax.Array, jax.Array]:
    """P(z) and P'(z) for coefficients highest first (..., n + 1) and points (..., m)."""
    value = jnp.ones_like(z) * coeffs[..., :1]
    slope = jnp.zeros_like(z)
    for k in range(1, coeffs.shape[-1]):
        slope = slope * z + value
        value = value * z + coeffs[..., k : k + 1]
    return value, slope


def _aberth(b: jax.Array) -> jax.Array:
    """Roots of the monic polynomial b (n + 1,), highest first (complex (n,))."""
    n = b.shape[-1] - 1
    c = b.astype(jnp.complex128)
    radius = jnp.abs(b[-1]) ** (1.0 / n)
    radius = jnp.where((radius > 0) & jnp.isfinite(radius), radius, 1.0)
    angles = 2.0 * jnp.pi * jnp.arange(n, dtype=jnp.float64) / n + 0.4
    z0 = radius.astype(jnp.complex128) * jax.lax.complex(jnp.cos(angles), jnp.sin(angles))
    eye = jnp.eye(n, dtype=bool)

    def step(_, z):
        value, slope = _horner(c, z)
        slope = jnp.where(slope == 0, 1.0 + 0j, slope)
        w = value / slope
        diff = z[:, None] - z[None, :]
        inv = jnp.where(eye, 0j, 1.0 / jnp.where(eye, 1.0 + 0j, diff))
        denom = 1.0 - w * jnp.sum(inv, axis=-1)
        denom = jnp.where(denom == 0, 1.0 + 0j, denom)
        new = z - w / denom
        return jnp.where(jnp.isfinite(new), new, z)

    z = jax.lax.fori_loop(0, ABERTH_STEPS, step, z0)
    for _ in range(NEWTON_POLISH):
        value, slope = _horner(c, z)
        ok = slope != 0
        z = jnp.where(ok, z - value / jnp.where(ok, slope, 1.0 + 0j), z)
    return z


def aberth_roots(coeffs: jax.Array) -> jax.Array:
    """All n roots of the monic polynomials ``coeffs`` (..., n + 1), highest first,
    unordered and without a custom derivative (for callers that define their own)."""
    b, rho = scaled(coeffs)
    return jnp.vectorize(_aberth, signature="(k)->(n)")(b) * rho[..., None].astype(jnp.complex128)


def _ordered(z: jax.Array) -> jax.Array:
    """Roots by decreasing real part, ties (conjugate pairs) with Im > 0 first."""
    order = jnp.lexsort((-z.imag, -z.real))
    return z[order]


@jax.custom_jvp
def polynomial_roots(coeffs: jax.Array) -> jax.Array:
    """All n roots of the real monic polynomial ``coeffs`` (..., n + 1), highest
    power first: complex (..., n), ordered by decreasing real part (a conjugate
    pair: Im > 0 first)."""
    roots = aberth_roots(coeffs)
    return jnp.vectorize(_ordered, signature="(n)->(n)")(roots)


@polynomial_roots.defjvp
def _polynomial_roots_jvp(primals, tangents):
    (coeffs,), (dcoeffs,) = primals, tangents
    roots = polynomial_roots(coeffs)
    # Implicit function theorem on P(s; a) = 0: ds = -(Σ_k da_k s^{n-k}) / P'(s).
    dp, _ = _horner(dcoeffs.astype(roots.dtype), roots)
    _, slope = _horner(coeffs.astype(roots.dtype), roots)
    return roots, -dp / slope


def eigenvalues_point(model: Model, p: ModelParams) -> tuple[jax.Array, jax.Array]:
    coeffs, ok = polynomial_point(model, p)
    n = coeffs.shape[-1] - 1
    stand_in = jnp.zeros(n + 1).at[0].set(1.0).at[-1].set(1.0)  # sⁿ + 1, simple roots
    roots = polynomial_roots(jnp.where(ok, coeffs, stand_in))
    return jnp.where(ok, roots, jnp.nan + 0j), ok


@functools.partial(jax.jit, static_argnums=0)
def model_eigenvalues(model: Model, p: ModelParams) -> jax.Array:
    """Eigenvalues of the Jacobian of ``model`` at its steady state, ``p.shape + (n,)``
    (1/time), by decreasing real part; NaN where invalid."""
    return pointwise(lambda q: eigenvalues_point(model, q)[0], p)


@functools.partial(jax.jit, static_argnums=0)
def model_growth_rate(model: Model, p: ModelParams) -> jax.Array:
    """max Re s over the eigenvalues (1/time): positive means a growing mode."""
    return pointwise(lambda q: jnp.max(eigenvalues_point(model, q)[0].real), p)
