"""Nonlinear equations of motion (1)-(8) of Onoda & Watanabe."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._equilibrium.steady_state import equilibrium
from .params import Params


def vector_field(t: jax.Array | float, state: jax.Array, p: Params) -> jax.Array:
    """Time derivative of the state (X, Z, Ẋ, Ż) under Eqs. (1)-(8).

        Ẍ = 2ω Ż + 3ω² X - (T/m) X/l - (D/m) Ẋ/v                          (1), (5)
        Z̈ = -2ω Ẋ - (T/m) Z/l - D/m                                        (2), (5)
        T/m = (EA/m) (l - l0)/l0,  l² = X² + Z²                            (3), (4)
        D/m = ½ (ρ_s C_D S/m) exp(-λ (X - X_s)) v²                          (6), (18)
        v² = ((ω - Ω) R + Ż)² + Ẋ²                                         (7)

    The density follows Eq. (18) about the steady-state altitude X_s.  The tether
    force is Eq. (3) as written, so a slack tether (l < l0) would push: the model
    leaves its assumptions there.

    Args:
        t: time (s); the system is autonomous, ``t`` is accepted for ODE solvers.
        state: array of shape ``(..., 4)``: X, Z (m), Ẋ, Ż (m/s).
        p: parameters, broadcasting with ``state[..., 0]``.

    Returns:
        d state / dt, shape ``(..., 4)`` (m/s and m/s²).

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> eq = tj.equilibrium(p)
        >>> at_rest = jnp.array([eq.X, eq.Z, 0.0, 0.0])
        >>> print(jnp.abs(tj.vector_field(0.0, at_rest, p)).max() < 1e-12)   # the steady state is at rest
        True
    """
    del t
    p = p.broadcast()
    x, z, xd, zd = (state[..., i] for i in range(4))
    x_s = equilibrium(p).X
    length = jnp.sqrt(x**2 + z**2)
    tension_m = p.ea_m * (length - p.l0) / p.l0
    v_orbit = (p.omega - p.omega_earth) * p.radius
    speed = jnp.sqrt((v_orbit + zd) ** 2 + xd**2)
    drag_m = 0.5 * p.rho_cds_m * jnp.exp(-p.lam * (x - x_s)) * speed**2
    xdd = 2.0 * p.omega * zd + 3.0 * p.omega**2 * x - tension_m * x / length - drag_m * xd / speed
    zdd = -2.0 * p.omega * xd - tension_m * z / length - drag_m
    return jnp.stack([xd, zd, xdd, zdd], axis=-1)
