"""Steady state of a :class:`~tetherjax.Model`: its closed form where the model gives
one, otherwise Newton's method from the model's initial guess (optimistix), with
gradients by the implicit function theorem and a per-point validity flag.

The solve runs in scaled coordinates x = s ⊙ z, s_i = |x0_i| (or max_j |x0_j| where
x0_i = 0), so that one relative tolerance fits states whose components carry
different units (metres beside metres per second).  Newton's step is affine
invariant, so the scaling changes only the stopping test, never the iterates' path.

A point is valid only if every parameter is finite and in its range and one
further Newton step at the answer, δ = J⁻¹ f(x_s), is finite
and below 1e-8 of the scale: a singular Jacobian (δ infinite or NaN), a stalled or
divergent iteration, or NaN input all give ``valid`` False and a NaN state, never a
finite wrong one.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from .._model.parameters import ModelParams, pointwise
from .._numerics.linear_solve import solve

if TYPE_CHECKING:  # pragma: no cover
    from .._model.model import Model

NEWTON_RTOL = 1e-12
"""Cauchy termination of optimistix.Newton: the scaled step below rtol |z| + atol and
the scaled residual below atol (both in units of the scaled state)."""

NEWTON_MAX_STEPS = 128

VALID_STEP = 1e-8
"""A converged state is accepted only if one more Newton step is below this fraction
of the scale (catches a stall on a singular Jacobian)."""


class ModelEquilibrium(NamedTuple):
    """A model's steady state.

    Attributes:
        state: x_s, shape ``p.shape + (n,)`` in the state's units; NaN where not valid.
        valid: True where the parameters are in range and the steady state was found.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> def field(t, x, p):                     # the Hopf normal form; stable for mu < 0
        ...     r2 = x[0] ** 2 + x[1] ** 2
        ...     return jnp.array([p["mu"] * x[0] - x[1] - x[0] * r2, x[0] + p["mu"] * x[1] - x[1] * r2])
        ...
        >>> model = tj.Model("hopf", field, {"mu": -1.0}, equilibrium=lambda p: jnp.zeros(2))
        >>> eq = model.equilibrium(model.params())
        >>> print(eq.state, bool(eq.valid))
        [0. 0.] True
    """

    state: jax.Array
    valid: jax.Array


def _split(result):
    if isinstance(result, tuple):
        state, valid = result
        return jnp.asarray(state, dtype=jnp.float64), jnp.asarray(valid, dtype=bool)
    state = jnp.asarray(result, dtype=jnp.float64)
    return state, jnp.asarray(True)


def _scale(x0: jax.Array) -> jax.Array:
    size = jnp.abs(x0)
    top = jnp.max(size)
    top = jnp.where(top > 0, top, 1.0)
    return jnp.where(size > 0, size, top)


def _newton(model: Model, p: ModelParams, x0: jax.Array) -> tuple[jax.Array, jax.Array]:
    import optimistix as optx  # here, not at import: it is 0.36 s of `import tetherjax`

    scale = jax.lax.stop_gradient(_scale(x0))
    # Residual rows scaled by the size of their linear terms at the guess, so that
    # the residual test of Cauchy's termination is in the units of the scaled state.
    jac0 = jax.jacfwd(lambda y: model.vector_field(0.0, y, p))(x0)
    rows = jnp.sum(jnp.abs(jac0) * scale[None, :], axis=-1)
    rows = jnp.where(jnp.isfinite(rows) & (rows > 0), rows, 1.0)
    rows = jax.lax.stop_gradient(rows)
    solver = optx.Dogleg(rtol=NEWTON_RTOL, atol=NEWTON_RTOL)
    fn = functools.partial(_residual, model)
    sol = optx.root_find(
        fn, solver, jax.lax.stop_gradient(x0 / scale), args=(scale, rows, p),
        max_steps=NEWTON_MAX_STEPS, throw=False,
    )  # fmt: skip
    x = scale * sol.value
    # One more Newton step, as the acceptance test (no gradient needed through it).
    xs, ps = jax.lax.stop_gradient((x, p))
    f = model.vector_field(0.0, xs, ps)
    jac = jax.jacfwd(lambda y: model.vector_field(0.0, y, ps))(xs)
    step = solve(jac, f) / scale
    small = jnp.all(jnp.isfinite(step)) & (jnp.max(jnp.abs(step)) < VALID_STEP)
    # The verified exit decides, not the solver's own termination: Dogleg can end at
    # its step cap on an answer already exact to round-off (its Cauchy test on the
    # step stalls there; seen on the bead model under jit), and one more Newton step
    # below 1e-8 of the scale is the stronger test of a converged steady state.
    ok = small & jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(f))
    return x, ok


def _residual(model, z, args):
    scale, rows, p = args
    return model.vector_field(0.0, scale * z, p) / rows


def _safe(model: Model, p: ModelParams) -> tuple[ModelParams, jax.Array]:
    """Parameters with the defaults substituted where out of range (double-where:
    the solver never iterates on NaN, and no NaN reaches a shared gradient)."""
    ok = model.inputs_valid(p)
    safe = ModelParams.tree_unflatten(
        model, [jnp.where(ok, p[n], model.defaults[n]) for n in model.names]
    )
    return safe, ok


def equilibrium_point(model: Model, p: ModelParams) -> ModelEquilibrium:
    """The steady state at ONE parameter point (scalar leaves)."""
    safe, ok = _safe(model, p)
    if model.closed_form is not None:
        x, valid = _split(model.closed_form(safe))
        ok = ok & valid & jnp.all(jnp.isfinite(x))
    else:
        x0 = jnp.asarray(model.initial_guess(safe), dtype=jnp.float64)
        x, converged = _newton(model, safe, x0)
        ok = ok & converged
    return ModelEquilibrium(jnp.where(ok, x, jnp.nan), ok)


@functools.partial(jax.jit, static_argnums=0)
def equilibrium(model: Model, p: ModelParams) -> ModelEquilibrium:
    """Steady state f(0, x_s, p) = 0 of ``model`` at every point of ``p``.

    Closed form where the model declares ``equilibrium=``; otherwise Newton's method
    (optimistix.Newton through ``optimistix.root_find``, whose ImplicitAdjoint gives
    dx_s/dp = -J⁻¹ ∂f/∂p: the iterations are never differentiated).

    Returns:
        :class:`ModelEquilibrium` ``(state, valid)``, state of shape ``p.shape + (n,)``.
    """
    return pointwise(functools.partial(equilibrium_point, model), p)
