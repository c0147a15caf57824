"""The characteristic polynomial of Eqs. (15)-(16), in a form that stays exact for
stiff tethers.

With u = (X_s, Z_s)/l_s (a unit vector) and k = 3/ε (ε the strain), the stiffness
matrix of Eqs. (15)-(16) is K = k u uᵀ + E with E = [[0, 0], [3 Z_s λ, 3]] (time in
units of 1/ω).  With M(σ) = σ² I + σ C + E, the matrix determinant lemma (exact for a
rank-one update) gives

    det(σ² I + σ C + K) = det M(σ) + k uᵀ adj(M(σ)) u = B(σ) + k A(σ),

    A(σ) = σ² + (c_z x² + c_x z²) σ + 3 x (x - z Z_s λ),        (x, z) = u,
    B(σ) = σ⁴ + (c_x + c_z) σ³ + (7 + c_x c_z) σ² + (3 c_x + 6 Z_s λ) σ.

Multiplied by μ = 1/k = ε/3, the polynomial is

    μ σ⁴ + μ a3 σ³ + c2 σ² + c1 σ + c0,
    a3 = c_x + c_z,  c2 = 1 + μ (7 + c_x c_z),  c1 = c_z x² + c_x z² + μ (3 c_x + 6 Z_s λ),
    c0 = 3 x (x - z Z_s λ),

whose coefficients are sums of terms of one sign or of physically distinct terms: no
digit is lost however small ε is.  The monic form (a2 = c2/μ, ...) that the Note writes
loses them: a2 ≈ 3/ε swamps the slow mode's O(1) stiffness, and a0 = k_xx k_zz -
k_xz k_zx is a difference of terms of order k² for a quantity of order k.  Everything
downstream (the split of :mod:`.split`, Routh-Hurwitz) works on the scaled form.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._equilibrium.steady_state import equilibrium
from .._linearisation.state_matrix import LinearCoefficients
from .._model.params import Params
from .._numerics.arithmetic import reciprocal


class Polynomial(NamedTuple):
    """Monic quartic σ⁴ + a3 σ³ + a2 σ² + a1 σ + a0 in dimensionless σ = s/ω."""

    a3: jax.Array
    a2: jax.Array
    a1: jax.Array
    a0: jax.Array


class ScaledPolynomial(NamedTuple):
    """μ σ⁴ + μ a3 σ³ + c2 σ² + c1 σ + c0: the characteristic polynomial times μ = ε/3
    (see the module docstring).  μ > 0 wherever a steady state exists."""

    mu: jax.Array
    a3: jax.Array
    c2: jax.Array
    c1: jax.Array
    c0: jax.Array

    def monic(self) -> Polynomial:
        """The same polynomial divided by μ (loses digits for stiff tethers)."""
        inv = reciprocal(self.mu)
        return Polynomial(self.a3, self.c2 * inv, self.c1 * inv, self.c0 * inv)


def polynomial_from_coefficients(c: LinearCoefficients) -> Polynomial:
    """Characteristic polynomial det(σ² I + σ C + K) of Eqs. (15)-(16), with
    C = [[c_x, -2], [2, c_z]] and K = [[k_xx, k_xz], [k_zx, k_zz]] (time in 1/ω), in
    the textbook form (for reference and tests; the kernels use
    :func:`scaled_polynomial`)."""
    return Polynomial(
        a3=c.c_x + c.c_z,
        a2=c.k_xx + c.k_zz + c.c_x * c.c_z + 4.0,
        a1=c.c_x * c.k_zz + c.c_z * c.k_xx + 2.0 * (c.k_zx - c.k_xz),
        a0=c.k_xx * c.k_zz - c.k_xz * c.k_zx,
    )


@jax.jit
def scaled_polynomial(p: Params) -> tuple[ScaledPolynomial, jax.Array]:
    """The characteristic polynomial of Eqs. (15)-(16) times μ = ε/3, and the
    steady state's validity mask.

    The coefficients are formed from the steady state of Eqs. (10)-(13), (22)-(25)
    with the drag damping c_x = -3 Z_s / (R (1 - Ω/ω)), c_z = 2 c_x of Eqs. (15)-(16)
    (as in :func:`~tetherjax.linear_coefficients`).  NaN where ``valid`` is False.
    """
    p = p.broadcast()
    eq = equilibrium(p)
    inv_l = reciprocal(eq.l)
    x = eq.X * inv_l
    z = eq.Z * inv_l
    c_x = drag_damping(p)
    c_z = 2.0 * c_x
    mu = eq.strain * (1.0 / 3.0)
    zlam = eq.Z * p.lam
    poly = ScaledPolynomial(
        mu=mu,
        a3=c_x + c_z,
        c2=1.0 + mu * (7.0 + c_x * c_z),
        c1=c_z * x * x + c_x * z * z + mu * (3.0 * c_x + 6.0 * zlam),
        c0=3.0 * x * (x - z * zlam),
    )
    return poly, eq.valid


def drag_damping(p: Params) -> jax.Array:
    """The drag damping c_x = -3 Z_s / (R (1 - Ω/ω)) of Eqs. (15)-(16) (c_z = 2 c_x),
    with Z_s of Eq. (25) substituted: c_x = ρ_s C_D S/m · R (1 - Ω/ω) / 2
    (dimensionless, time in 1/ω).  Not masked: finite wherever the fields are."""
    return 0.5 * p.rho_cds_m * p.radius * (1.0 - p.omega_earth * reciprocal(p.omega))


def fast_factor_terms(p: Params) -> tuple[jax.Array, jax.Array]:
    """a3 and c2/μ of the scaled polynomial straight from the fields (not masked):

        a3 = c_x + c_z = 3 c_x,    c2/μ = 3/ε + 7 + c_x c_z,    3/ε = EA/m / (ω² l0) - 3

    (Eqs. (15)-(16), (22)): with the slow factor (p_s, q_s), the fast one is
    p_f = a3 - p_s, q_f = c2/μ - q_s - p_s p_f.  These are the same terms as in
    :func:`scaled_polynomial`, written from the fields so that a kernel can form the
    fast factor from a stored slow one without recomputing the steady state.
    """
    c_x = drag_damping(p)
    inverse_mu = p.ea_m * reciprocal(p.omega * p.omega * p.l0) - 3.0
    return 3.0 * c_x, inverse_mu + 7.0 + 2.0 * c_x * c_x


@jax.jit
def dimensionless_polynomial(p: Params) -> Polynomial:
    """The monic characteristic polynomial of the state matrix in σ = s/ω (NaN where
    invalid), from :func:`scaled_polynomial`."""
    return scaled_polynomial(p)[0].monic()


@jax.jit
def characteristic_polynomial(p: Params) -> jax.Array:
    """Coefficients of det(s I - A) in SI units, highest power first.


    Args:
        p: parameters (:class:`Params`); fields broadcast together.

    Returns:
        Array of shape ``p.shape + (5,)``: ``[1, a3 ω, a2 ω², a1 ω³, a0 ω⁴]``
        (1, 1/s, ..., 1/s⁴), comparable with ``numpy.poly(state_matrix(p))``.

    Examples:
        >>> import numpy as np
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> coeffs = tj.characteristic_polynomial(p)
        >>> coeffs.shape
        (5,)
        >>> print(np.allclose(coeffs, np.poly(tj.state_matrix(p)), rtol=1e-9))
        True
    """
    p = p.broadcast()
    a = dimensionless_polynomial(p)
    w = p.omega
    return jnp.stack([jnp.ones_like(w), a.a3 * w, a.a2 * w**2, a.a1 * w**3, a.a0 * w**4], axis=-1)


__all__ = [
    "Polynomial",
    "ScaledPolynomial",
    "characteristic_polynomial",
    "dimensionless_polynomial",
    "drag_damping",
    "fast_factor_terms",
    "polynomial_from_coefficients",
    "scaled_polynomial",
]
