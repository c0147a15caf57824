"""Linearized motion about the steady state, Eqs. (15)-(17) of Onoda & Watanabe.

The coefficients are kept dimensionless (time in units of 1/ω) because that is the
scale on which every term is of order one; the state matrix is returned in SI units.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._equilibrium.steady_state import Equilibrium, equilibrium
from .._model.params import Params


class LinearCoefficients(NamedTuple):
    """Coefficients of Eqs. (15)-(16) in dimensionless time τ = ω t:

        x'' + c_x x' - 2 z' + k_xx x + k_xz z = 0                                (15)
        z'' + 2 x' + c_z z' + k_zx x + k_zz z = 0                                (16)

    with ' = d/dτ.  ``k_zx = k_xz + lam_zx * λ`` carries all the dependence on λ.

    Examples:
        >>> import tetherjax as tj
        >>> c = tj.linear_coefficients(tj.Params.paper())
        >>> print(f"c_x = {float(c.c_x):.4e}, k_xx = {float(c.k_xx):.6f}")
        c_x = 6.2085e-03, k_xx = 138.411205
    """

    c_x: jax.Array  # -3 Z_s / (R (1 - Ω/ω)), drag damping of x
    c_z: jax.Array  # -6 Z_s / (R (1 - Ω/ω)), drag damping of z
    k_xx: jax.Array  # 3 l0 X_s² / (l_s² (l_s - l0))
    k_xz: jax.Array  # 3 l0 X_s Z_s / (l_s² (l_s - l0))
    k_zx: jax.Array  # 3 Z_s [X_s l0 / (l_s² (l_s - l0)) + λ]
    k_zz: jax.Array  # 3 (l_s³ - l0 X_s²) / (l_s² (l_s - l0))


@jax.jit
def linear_coefficients(p: Params, eq: Equilibrium | None = None) -> LinearCoefficients:
    """The dimensionless coefficients of Eqs. (15)-(16) (NaN where ``eq`` is invalid).

    They are written with the strain ε = (l_s - l0)/l0 instead of the difference
    l_s - l0, and with l_s³ - l0 X_s² = l_s² (l_s - l0) + l0 Z_s², so that no
    coefficient suffers cancellation for stiff tethers.

    Args:
        p: parameters (:class:`Params`); fields broadcast together.
        eq: the steady state of ``p`` if already computed (default: ``equilibrium(p)``).

    Returns:
        :class:`LinearCoefficients`, each field of the broadcast shape of ``p``
            (dimensionless: time in units of 1/ω, lengths of l0).

    Examples:
        >>> import tetherjax as tj
        >>> c = tj.linear_coefficients(tj.Params.paper())
        >>> print(f"c_x = {float(c.c_x):.4e}, k_xx = {float(c.k_xx):.6f}")
        c_x = 6.2085e-03, k_xx = 138.411205
    """
    p = p.broadcast()
    eq = equilibrium(p) if eq is None else eq
    drag = -3.0 * eq.Z / (p.radius * (1.0 - p.omega_earth / p.omega))
    xl = eq.X / eq.l
    zl = eq.Z / eq.l
    k_xz = 3.0 * xl * zl / eq.strain
    return LinearCoefficients(
        c_x=drag,
        c_z=2.0 * drag,
        k_xx=3.0 * xl**2 / eq.strain,
        k_xz=k_xz,
        k_zx=k_xz + 3.0 * eq.Z * p.lam,
        k_zz=3.0 + 3.0 * zl**2 / eq.strain,
    )


@jax.jit
def state_matrix(p: Params) -> jax.Array:
    """The 4x4 state matrix A of Eqs. (15)-(16), d/dt (x, z, ẋ, ż) = A (x, z, ẋ, ż).

    Args:
        p: parameters; fields broadcast together.

    Returns:
        Array of shape ``p.shape + (4, 4)`` in SI units (1/s and 1/s²); NaN where no
        steady state exists.

    Examples:
        >>> import numpy as np
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> a = tj.state_matrix(p)
        >>> a.shape
        (4, 4)
        >>> print(np.allclose(np.sort_complex(np.linalg.eigvals(a)), np.sort_complex(tj.eigenvalues(p)), rtol=1e-9))
        True
    """
    p = p.broadcast()
    eq = equilibrium(p)
    c = linear_coefficients(p, eq)
    w = p.omega
    w2 = w**2
    zero = jnp.zeros_like(w)
    one = jnp.ones_like(w)
    rows = [
        [zero, zero, one, zero],
        [zero, zero, zero, one],
        [-w2 * c.k_xx, -w2 * c.k_xz, -w * c.c_x, 2.0 * w],
        [-w2 * c.k_zx, -w2 * c.k_zz, -2.0 * w, -w * c.c_z],
    ]
    a = jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)
    return jnp.where(eq.valid[..., None, None], a, jnp.nan)
