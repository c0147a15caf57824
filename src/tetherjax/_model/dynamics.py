"""Nonlinear equations of motion (1)-(8) of Onoda & Watanabe, and the pieces of them
that every body in the orbit frame shares (the flexible tether of
:mod:`tetherjax.models.beads` applies them to each of its beads)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .._equilibrium.steady_state import equilibrium
from .params import Params


def frame_acceleration(x: jax.Array, xd: jax.Array, zd: jax.Array, omega: jax.Array):
    """Gravity-gradient and Coriolis accelerations in the orbit frame, the left-hand
    sides of Eqs. (1)-(2) moved to the right (Hill's equations in the orbit plane):

        (2ω Ż + 3ω² X,  -2ω Ẋ)    (m/s²; X, Ẋ, Ż in m and m/s, ω in 1/s)."""
    return 2.0 * omega * zd + 3.0 * omega**2 * x, -2.0 * omega * xd


def airspeed(xd: jax.Array, zd: jax.Array, p: Params) -> jax.Array:
    """The speed v relative to the co-rotating atmosphere, Eq. (7) (m/s):
    v² = ((ω - Ω) R + Ż)² + Ẋ²."""
    v_orbit = (p.omega - p.omega_earth) * p.radius
    return jnp.sqrt((v_orbit + zd) ** 2 + xd**2)


def density_ratio(x: jax.Array, x_s: jax.Array, lam: jax.Array) -> jax.Array:
    """ρ/ρ_s at the local-vertical offset X, Eq. (18): exp(-λ (X - X_s))."""
    return jnp.exp(-lam * (x - x_s))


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
    speed = airspeed(xd, zd, p)
    drag_m = 0.5 * p.rho_cds_m * density_ratio(x, x_s, p.lam) * speed**2
    frame_x, frame_z = frame_acceleration(x, xd, zd, p.omega)
    xdd = frame_x - tension_m * x / length - drag_m * xd / speed
    zdd = frame_z - tension_m * z / length - drag_m
    return jnp.stack([xd, zd, xdd, zdd], axis=-1)
