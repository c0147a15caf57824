"""The small limit cycle born at a Hopf point, to leading order in sqrt(|α − α*|).

With μ(α) = Re λ(α) ≈ μ' (α − α*) (μ' the transversality d Re λ/dα at α*) the normal
form of :mod:`.lyapunov`, ẇ = (μ + iω) w + c1 w|w|², has the periodic orbit
|w|² = −μ / Re c1 = −μ' (α − α*) / (ω0 l1), which exists on the side of α* where
μ' (α − α*) / l1 < 0, i.e. sign(α − α*) = −sign(μ' l1).  On it, to leading order,

    x_j(t) − x0_j = 2 |w| |q_j| cos(ω0 t + φ_j),       T = 2π/ω0,

so the amplitude (half peak-to-peak) of state j is

    a_j = k_j sqrt(|α − α*|),     k_j = 2 |q_j| sqrt(|μ'| / (ω0 |l1|))   (⟨q, q⟩ = 1).

Supercritical (l1 < 0): the cycle lies on the unstable side of the steady state and is
stable — the saturated swing just past the boundary.  Subcritical (l1 > 0): it lies on
the stable side and is unstable — the boundary of the basin of the steady state: a
swing larger than a_j there grows although the linear theory calls the point stable.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class LimitCycle(NamedTuple):
    """Leading-order limit cycle (NaN where l1, ω0 or μ' is NaN or zero).

    Attributes:
        amplitude_coefficient: k_j, shape (..., n): amplitude of state j ≈
            k_j sqrt(|α − α*|) (state unit / sqrt(unit of α)).
        period: 2π/ω0 (time unit of the vector field).
        side: +1 where the cycle exists for α > α*, −1 for α < α*.
        stable: True where the cycle is orbitally stable (l1 < 0).

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> q = jnp.array([1.0, -1.0j]) / jnp.sqrt(2.0)      # the normal form's eigenvector, <q, q> = 1
        >>> cycle = tj.limit_cycle(-2.0, 1.0, 1.0, q)        # l1 = -2, ω0 = 1, d Re λ/dμ = 1
        >>> print(cycle.amplitude_coefficient.round(6), round(float(cycle.period), 6), bool(cycle.stable))
        [1. 1.] 6.283185 True
    """

    amplitude_coefficient: jax.Array
    period: jax.Array
    side: jax.Array
    stable: jax.Array


def limit_cycle(l1: jax.Array, omega: jax.Array, transversality: jax.Array,
                q: jax.Array) -> LimitCycle:
    """The leading-order cycle from l1, ω0, μ' = d Re λ/dα and the eigenvector q
    (⟨q, q⟩ = 1, shape (..., n)); formula in the module docstring.  Broadcasting.

    Args:
        l1: first Lyapunov coefficient (1/state²).
        omega: ω0 (1/time).
        transversality: μ' = d Re λ/dα at the Hopf point (1/time per unit of α).
        q: the critical eigenvector, ⟨q, q⟩ = 1, shape (..., n).

    Returns:
        :class:`LimitCycle`.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> q = jnp.array([1.0, -1.0j]) / jnp.sqrt(2.0)      # the normal form's eigenvector, <q, q> = 1
        >>> cycle = tj.limit_cycle(-2.0, 1.0, 1.0, q)        # l1 = -2, ω0 = 1, d Re λ/dμ = 1
        >>> print(cycle.amplitude_coefficient.round(6), round(float(cycle.period), 6), bool(cycle.stable))
        [1. 1.] 6.283185 True
    """
    l1, omega, mu1 = (jnp.asarray(v, dtype=jnp.float64) for v in (l1, omega, transversality))
    ok = jnp.isfinite(l1) & jnp.isfinite(omega) & jnp.isfinite(mu1)
    ok = ok & (l1 != 0) & (omega > 0) & (mu1 != 0)
    ratio = jnp.abs(mu1) / (jnp.where(ok, omega, 1.0) * jnp.where(ok, jnp.abs(l1), 1.0))
    coef = 2.0 * jnp.abs(q) * jnp.sqrt(jnp.where(ok, ratio, 1.0))[..., None]
    nan = jnp.nan
    return LimitCycle(
        amplitude_coefficient=jnp.where(ok[..., None], coef, nan),
        period=jnp.where(ok, 2.0 * jnp.pi / jnp.where(ok, omega, 1.0), nan),
        side=jnp.where(ok, -jnp.sign(mu1 * l1), nan),
        stable=ok & (l1 < 0),
    )
