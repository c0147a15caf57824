"""The critical value of one physical input: where a System changes stability along it,
with the operating point (subsatellite altitude, ρ_s, λ) re-solved at every trial.

:func:`critical_input` bisects on the host with any atmosphere (the reference);
:func:`critical_value` is pure JAX for traceable atmospheres (the tabulated NRLMSIS or
the exponential model): bisection on the sign of the Hurwitz determinant, with its
derivative from the implicit function theorem (``jax.lax.custom_root``), never from
the iterations.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._model.params import ParameterError
from .._stability.routh_hurwitz import is_stable
from .operating_point import operating_point

if TYPE_CHECKING:  # pragma: no cover
    from .atmosphere import Atmosphere
    from .system import System


_stable_jit = jax.jit(is_stable)


class CriticalInput(NamedTuple):
    """Where a system changes stability along one physical input.

    Attributes:
        value: the input's value on the exact stability boundary (its unit), NaN where
            the bracket holds no boundary.
        stable_above: True if values above ``value`` are stable (e.g. a stiffer tether),
            False if values below are.
        found: True where the bracket held one change of stability with a valid steady
            state on both sides.

    Examples:
        >>> import tetherjax as tj
        >>> crit = tj.critical_input(lambda ea: tj.System.note(ea=ea), tj.ExponentialAtmosphere.note(), 1e3, 1e7)
        >>> print(f"critical EA = {float(crit.value):.4g} N, stable above: {bool(crit.stable_above)}")
        critical EA = 6.487e+04 N, stable above: True
    """

    value: Any
    stable_above: Any
    found: Any


def critical_input(
    make_system: Callable[[Any], System],
    atmosphere: Atmosphere,
    lo: float,
    hi: float,
    *,
    rtol: float = 1e-6,
) -> CriticalInput:
    """The value of one physical input at which the linearized motion is marginally
    stable (exact Routh-Hurwitz boundary, :func:`~tetherjax.is_stable`), with the
    operating point -- the subsatellite altitude, ρ_s and λ -- re-solved at every trial.

    Bisection in log space on [lo, hi] (both > 0), vectorised over every point of the
    system's shape, to a relative precision ``rtol``.  The input is assumed to cross the
    boundary once inside the bracket (checked at its ends: no change of stability gives
    NaN and ``found`` False).

    Args:
        make_system: maps an array of trial values (broadcast to the result's shape) to a
            System, e.g. ``lambda ea: System.note(altitude=h, ea=ea)``.
        atmosphere: the atmosphere model.
        lo, hi: the bracket (unit of the input).
        rtol: relative precision of the result.

    Returns:
        :class:`CriticalInput`.

    Examples:
        >>> import tetherjax as tj
        >>> crit = tj.critical_input(lambda ea: tj.System.note(ea=ea), tj.ExponentialAtmosphere.note(), 1e3, 1e7)
        >>> print(f"critical EA = {float(crit.value):.4g} N, stable above: {bool(crit.stable_above)}")
        critical EA = 6.487e+04 N, stable above: True
    """
    if not (0 < lo < hi and math.isfinite(hi)):
        raise ParameterError(f"the bracket [{lo!r}, {hi!r}] must satisfy 0 < lo < hi < inf")

    shape = tuple(np.broadcast_shapes(make_system(jnp.float64(lo)).shape, atmosphere.shape))

    def probe(value):
        op = operating_point(make_system(value), atmosphere)
        stable = _stable_jit(op.params)
        return np.asarray(stable & op.valid), np.asarray(op.valid)

    a = np.full(shape, math.log(lo))
    b = np.full(shape, math.log(hi))
    stable_a, _ = probe(jnp.asarray(np.exp(a)))
    stable_b, _ = probe(jnp.asarray(np.exp(b)))
    steps = max(1, math.ceil(math.log2(math.log(hi / lo) / rtol)))
    for _ in range(steps):
        mid = 0.5 * (a + b)
        stable_m, _ = probe(jnp.asarray(np.exp(mid)))
        same_as_a = stable_m == stable_a
        a = np.where(same_as_a, mid, a)
        b = np.where(same_as_a, b, mid)
    # The unstable side must have a steady state, or the "boundary" is the edge of
    # existence (e.g. a tether too soft to hold the gravity-gradient load).
    _, valid_at_a = probe(jnp.asarray(np.exp(a)))
    _, valid_at_b = probe(jnp.asarray(np.exp(b)))
    found = (stable_a != stable_b) & valid_at_a & valid_at_b
    value = np.where(found, np.exp(0.5 * (a + b)), np.nan)
    return CriticalInput(value=value, stable_above=np.asarray(stable_b), found=found)


def critical_value(
    make_system: Callable[[Any], "System"],
    atmosphere: "Atmosphere",
    lo: float,
    hi: float,
    *,
    steps: int = 60,
) -> CriticalInput:
    """:func:`critical_input` in pure JAX, for a traceable atmosphere (the tabulated
    NRLMSIS, :meth:`~tetherjax.MSISAtmosphere.tabulate`, or the exponential model):
    jit-able, vmappable and differentiable.

    Bisection in log space on [lo, hi] for the change of the exact stability
    (:func:`~tetherjax.is_stable`) with the operating point re-solved at every trial;
    ``steps`` halvings (60: to round-off).  The derivative of the value with respect to
    anything ``make_system`` or the atmosphere closes over comes from the implicit
    function theorem on the Hurwitz determinant Δ3(y) = 0
    (:func:`~tetherjax.boundary_function`, Eq. (19)'s exact form):
    dy*/dθ = -(∂Δ3/∂θ)/(∂Δ3/∂y).  NaN and ``found`` False where the bracket holds no
    change of stability with a steady state on both sides.

    Args:
        make_system: maps an array of trial values of the input to a :class:`System`.
        atmosphere: a traceable atmosphere model.
        lo, hi: the bracket (unit of the input), both > 0.
        steps: bisection halvings (static).

    Returns:
        :class:`CriticalInput`.

    Examples:
        >>> import tetherjax as tj
        >>> crit = tj.critical_value(lambda ea: tj.System.note(ea=ea), tj.ExponentialAtmosphere.note(), 1e3, 1e7)
        >>> print(f"critical EA = {float(crit.value):.4g} N, found: {bool(crit.found)}")
        critical EA = 6.487e+04 N, found: True
    """
    from .._stability.routh_hurwitz import boundary_function

    if not (0 < lo < hi and math.isfinite(hi)):
        raise ParameterError(f"the bracket [{lo!r}, {hi!r}] must satisfy 0 < lo < hi < inf")
    shape = tuple(np.broadcast_shapes(make_system(jnp.float64(lo)).shape, atmosphere.shape))
    a0 = jnp.full(shape, math.log(lo))
    b0 = jnp.full(shape, math.log(hi))

    def params(u):
        op = operating_point(make_system(jnp.exp(u)), atmosphere)
        return op.params, op.valid

    def stable(u):
        p, valid = params(u)
        return is_stable(p) & valid

    def delta3(u):
        return boundary_function(params(u)[0])

    # The bracket's ends in one batched evaluation (one copy of the operating-point
    # solve in the compiled program instead of two).
    ends = jax.vmap(stable)(jax.lax.stop_gradient(jnp.stack([a0, b0])))
    stable_a, stable_b = ends[0], ends[1]

    def solve(_f, _guess):
        def body(_, ab):
            a, b = ab
            mid = 0.5 * (a + b)
            same = stable(mid) == stable_a
            return jnp.where(same, mid, a), jnp.where(same, b, mid)

        a, b = jax.lax.fori_loop(0, steps, body, (a0, b0))
        return 0.5 * (a + b)

    def tangent_solve(g, y):
        slope = g(jnp.ones_like(y))
        return y / jnp.where(slope != 0, slope, 1.0)

    u = jax.lax.custom_root(delta3, a0, solve, tangent_solve)
    edge = jax.lax.stop_gradient(u)
    # A steady state on both sides of the change, or it is the edge of existence.
    both = jax.vmap(lambda v: params(v)[1])(jnp.stack([edge - 1e-9, edge + 1e-9]))
    found = (stable_a != stable_b) & both[0] & both[1]
    return CriticalInput(value=jnp.where(found, jnp.exp(u), jnp.nan), stable_above=stable_b,
                         found=found)
