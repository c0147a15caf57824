"""Steady state of the subsatellite, Eqs. (10)-(14), (22)-(25) of Onoda & Watanabe."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._model.params import Params
from .._numerics.arithmetic import reciprocal, sqrt


class Equilibrium(NamedTuple):
    """The steady state, every field broadcast to the parameters' shape.

    Attributes:
        X: local-vertical offset X_s (m), negative: the subsatellite hangs below.
        Z: along-track offset Z_s (m), negative: drag makes it trail, Eq. (25).
        l: stretched tether length l_s (m), Eqs. (12)-(13).
        tension_m: steady tension per subsatellite mass T_s/m (N/kg), Eq. (10).
        strain: tether strain ε = (l_s - l0)/l0, Eqs. (22), (24), computed without the
            cancellation of the difference so that stiff tethers keep all their digits.
        valid: True where a steady state exists and every input is finite and physical.

    Examples:
        >>> import tetherjax as tj
        >>> eq = tj.equilibrium(tj.Params.paper())
        >>> print(f"X_s = {float(eq.X):.6g} m, Z_s = {float(eq.Z):.6g} m, valid: {bool(eq.valid)}")
        X_s = -101322 m, Z_s = -12848.4 m, valid: True
    """

    X: jax.Array
    Z: jax.Array
    l: jax.Array
    tension_m: jax.Array
    strain: jax.Array
    valid: jax.Array


LAM_MAX = 1e100
"""Largest density gradient λ (1/m) accepted: far beyond any atmosphere (the Earth's is
~1e-4 1/m), it keeps the terms of order λ Z_s of the characteristic polynomial (and
their squares in Routh-Hurwitz) representable in float64, so that a valid point always
has a finite spectrum."""

STRAIN_MIN = 1e-300
"""Smallest tether strain ε accepted: below it 1/ε, the squared frequency of the fast
(tether-stretch) mode in units of ω², is not representable in float64 (EA/m above
~1e300 x 3 ω² l0)."""


def lam_in_range(lam: jax.Array) -> jax.Array:
    """λ's own condition of :func:`inputs_valid`: finite, 0 <= λ <= LAM_MAX."""
    return jnp.isfinite(lam) & (lam >= 0) & (lam <= LAM_MAX)

MAX_TETHER_TO_RADIUS = 0.05
"""The model's assumption, checked by :func:`assumptions_hold`: the stretched tether
l_s is at most this fraction of the orbit radius R.  The Note linearises gravity in
X/R and Z/R (Eq. (9)); the first neglected term of the expansion of the gravity
gradient is about (3/2) l_s/R of the kept ones, 7.5 % at this bound (the Note's
example has l_s/R = 0.015).  Beyond it the equations are solved exactly as written
but no longer describe the tethered system (``point --l0 6.5e6`` would put the
subsatellite 100 km from the Earth's centre)."""


@jax.jit
def inputs_valid(p: Params) -> jax.Array:
    """Pointwise check that each field is finite and inside its own range and Ω < ω
    (the coupled existence conditions are in :func:`equilibrium`)."""
    p = p.broadcast()
    finite = jnp.ones(p.shape, dtype=bool)
    for value in p.tree_flatten()[0]:
        finite = finite & jnp.isfinite(value)
    return (
        finite
        & lam_in_range(p.lam)
        & (p.ea_m > 0)
        & (p.rho_cds_m >= 0)
        & (p.radius > 0)
        & (p.omega > 0)
        & (p.omega_earth < p.omega)
        & (p.l0 > 0)
    )


@jax.jit
def equilibrium(p: Params) -> Equilibrium:
    """Steady state of Eqs. (10)-(13).

    With X_s != 0, Eq. (10) gives T_s / (m l_s) = 3 ω², so Eq. (12) fixes the length,

        ε = (l_s - l0)/l0 = 3 ω² l0 / (EA/m - 3 ω² l0),   l_s = l0 (1 + ε),

    (equivalent to Eq. (24), ε = 3 m ω² l_s / EA), Eq. (11) the along-track offset,

        Z_s = -(ρ_s C_D S/m) R² (1 - Ω/ω)² / 6                                  (25)

    and Eq. (13) the vertical one, X_s = -sqrt(l_s² - Z_s²) (below the main satellite).

    A steady state exists only where EA/m > 3 ω² l0 (the tether can hold the
    gravity-gradient load), |Z_s| < l_s and l_s < R (the model's |X/R| << 1), and where
    the numbers stay representable (λ <= LAM_MAX, ε >= STRAIN_MIN); elsewhere,
    and on NaN, infinite or non-physical input, every field is NaN and ``valid`` False.

    Args:
        p: parameters; fields broadcast together.

    Returns:
        :class:`Equilibrium` with fields of the broadcast shape of ``p``.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> eq = tj.equilibrium(tj.Params.paper(ea_m=jnp.array([20.0, 0.3])))   # 0.3 N/kg < 3 ω² l0
        >>> print(eq.l.round(1), eq.valid)
        [102133.2      nan] [ True False]
    """
    p = p.broadcast()
    ok = inputs_valid(p)
    load = 3.0 * p.omega**2 * p.l0
    ok = ok & (p.ea_m > load)
    # Double-where: masked points compute on harmless values, so neither the result
    # nor its gradient is poisoned by a division by zero or a sqrt of a negative.
    # Divisions and the square root by tetherjax._numerics.arithmetic: the steady state
    # is the head of every elementwise kernel, which then compiles to one XLA fusion.
    margin = jnp.where(ok, p.ea_m - load, 1.0)
    strain = load * reciprocal(margin)
    l_s = p.l0 * (1.0 + strain)
    slip = 1.0 - p.omega_earth * reciprocal(jnp.where(ok, p.omega, 1.0))
    z_s = -p.rho_cds_m * p.radius**2 * slip * slip * (1.0 / 6.0)
    x_s_sq = (l_s - z_s) * (l_s + z_s)
    ok = ok & (x_s_sq > 0) & (l_s < p.radius) & (strain >= STRAIN_MIN)
    x_s = -sqrt(jnp.where(ok, x_s_sq, 1.0))
    tension_m = 3.0 * p.omega**2 * l_s
    nan = jnp.nan
    return Equilibrium(
        X=jnp.where(ok, x_s, nan),
        Z=jnp.where(ok, z_s, nan),
        l=jnp.where(ok, l_s, nan),
        tension_m=jnp.where(ok, tension_m, nan),
        strain=jnp.where(ok, strain, nan),
        valid=ok,
    )


@jax.jit
def assumptions_hold(p: Params) -> jax.Array:
    """True where a steady state exists (``equilibrium(p).valid``) *and* the Note's
    model applies to it: the stretched tether is short against the orbit radius,
    l_s / R <= :data:`MAX_TETHER_TO_RADIUS` (Eq. (9): gravity linearised in X/R, Z/R).

    ``valid`` says that the equations have a (finite, physical) steady state and every
    kernel's answer is that of the equations; ``assumptions_hold`` says in addition
    that the equations are a fair model of the system.  Sweeps carry it as the
    ``assumptions_ok`` variable and ``tetherjax point`` reports it.

    Args:
        p: parameters (:class:`Params`); fields broadcast together.

    Returns:
        Boolean array of shape ``p.shape``.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> print(tj.assumptions_hold(tj.Params.paper(l0=jnp.array([1e5, 6e5]))))   # l_s/R <= 0.05?
        [ True False]
        >>> print(tj.MAX_TETHER_TO_RADIUS)
        0.05
    """
    p = p.broadcast()
    eq = equilibrium(p)
    return eq.valid & (eq.l <= MAX_TETHER_TO_RADIUS * p.radius)
