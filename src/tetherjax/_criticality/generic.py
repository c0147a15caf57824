"""Criticality of a Hopf point for any model: a vector field f(t, x, args), its steady
state as a function of the parameters, and the boundary value of one parameter.

This is the model-agnostic entry (``tj.model_criticality``); :mod:`.hopf` is the Note's
fast path on top of the same kernels (:mod:`.lyapunov`, :mod:`.limit_cycle`).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from .limit_cycle import limit_cycle
from .lyapunov import hopf_coefficients


class HopfPoint(NamedTuple):
    """Criticality at one Hopf point of a generic model (NaN where ``hopf`` False).

    Attributes:
        l1: first Lyapunov coefficient (1/state², ⟨q, q⟩ = 1).
        omega: ω0 (1/time).
        transversality: d Re λ/dα at the point (1/time per unit of α).
        amplitude_coefficient: (n,), amplitude of each state ≈ coefficient ·
            sqrt(|α − α*|) on the cycle.
        period: 2π/ω0.
        cycle_side: +1 where the cycle exists for α > α*, −1 below.
        supercritical: True where l1 < 0.
        hopf: True where the point is a simple Hopf point (l1 and the
            transversality finite; either may be 0, where the cycle's fields are NaN).
        l1_error: the rounding bound of l1 (:class:`~tetherjax.HopfCoefficients`).

    Examples:
        >>> import tetherjax as tj
        >>> tj.HopfPoint._fields                 # what model_criticality returns (see its example)
        ('l1', 'omega', 'transversality', 'amplitude_coefficient', 'period', 'cycle_side', 'supercritical', 'hopf', 'l1_error')
    """

    l1: jax.Array
    omega: jax.Array
    transversality: jax.Array
    amplitude_coefficient: jax.Array
    period: jax.Array
    cycle_side: jax.Array
    supercritical: jax.Array
    hopf: jax.Array
    l1_error: jax.Array


def with_field(args: Any, name: str, value: Any) -> Any:
    """``args`` with parameter ``name`` set to ``value``: a dict key, a NamedTuple or
    dataclass field, or any object with a ``replace(**changes)`` method."""
    if isinstance(args, dict):
        return {**args, name: value}
    if hasattr(args, "_replace"):
        return args._replace(**{name: value})
    if hasattr(args, "replace"):
        return args.replace(**{name: value})
    if dataclasses.is_dataclass(args):
        return dataclasses.replace(args, **{name: value})
    raise TypeError(f"cannot set parameter {name!r} on {type(args).__name__}")


def model_criticality(
    vector_field: Callable, equilibrium: Callable, args: Any, name: str, value: Any
) -> HopfPoint:
    """Criticality of the Hopf point of ẋ = vector_field(t, x, args) at parameter
    ``name`` = ``value`` (a boundary value found elsewhere, e.g. by a boundary solve
    whose implicit derivative ``value`` carries).

    One point (``jax.vmap`` for a batch); jit-able and differentiable in ``args`` and
    ``value``.  The formula, normalisation and sign convention are those of
    ``tetherjax._criticality.lyapunov`` (l1 < 0 supercritical); the limit cycle that of
    ``tetherjax._criticality.limit_cycle``.

    Args:
        vector_field: f(t, x, args) -> ẋ, shape (n,) (autonomous; t is passed as 0).
        equilibrium: args -> x0 (n,), the steady state (differentiable in args).
        args: the parameters (dict, NamedTuple, dataclass or object with ``replace``).
        name: the parameter crossed at the boundary.
        value: its boundary value α* (scalar).

    Returns:
        :class:`HopfPoint`.

    Examples:
        >>> import jax
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> def field(t, x, args):                  # the Hopf normal form with parameter mu
        ...     r2 = x[0] ** 2 + x[1] ** 2
        ...     mu = args["mu"]
        ...     return jnp.array([mu * x[0] - x[1] - x[0] * r2, x[0] + mu * x[1] - x[1] * r2])
        ...
        >>> h = jax.jit(lambda mu: tj.model_criticality(field, lambda a: jnp.zeros(2), {"mu": mu}, "mu", mu))(0.0)
        >>> print(f"l1 = {float(h.l1):.6f}, supercritical: {bool(h.supercritical)}, side {int(h.cycle_side)}")
        l1 = -2.000000, supercritical: True, side 1
    """
    value = jnp.asarray(value, dtype=jnp.float64)

    def jac_at(v):
        a = with_field(args, name, v)
        return jax.jacfwd(lambda x: vector_field(0.0, x, a))(equilibrium(a))

    a_star = with_field(args, name, value)
    x0 = jnp.asarray(equilibrium(a_star), dtype=jnp.float64)
    jac, djac = jax.jvp(jac_at, (value,), (jnp.ones_like(value),))
    h = hopf_coefficients(lambda x: vector_field(0.0, x, a_star), x0, jac)
    mu1 = jnp.real(jnp.vdot(h.p, djac.astype(jnp.complex128) @ h.q))
    cyc = limit_cycle(h.l1, h.omega, mu1, h.q)
    # A Hopf pair with finite data; l1 = 0 or μ' = 0 (degenerate, no cycle formula:
    # the cycle's fields are NaN) is still reported, for the caller's flag.
    good = h.hopf & jnp.isfinite(h.l1) & jnp.isfinite(mu1)
    nan = jnp.nan
    return HopfPoint(
        l1=jnp.where(good, h.l1, nan),
        omega=jnp.where(good, h.omega, nan),
        transversality=jnp.where(good, mu1, nan),
        amplitude_coefficient=jnp.where(good, cyc.amplitude_coefficient, nan),
        period=cyc.period,
        cycle_side=cyc.side,
        supercritical=good & cyc.stable,
        hopf=good,
        l1_error=jnp.where(good, h.l1_error, nan),
    )
