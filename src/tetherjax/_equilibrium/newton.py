"""Steady state of a :class:`~tetherjax.Model`: its closed form where the model gives
one, otherwise a trust-region (dogleg) Newton iteration from the model's initial guess, with
gradients by the implicit function theorem and a per-point validity flag.

The solve runs in scaled coordinates x = s ⊙ z, s_i = |x0_i| (or max_j |x0_j| where
x0_i = 0), and on residual rows scaled by the size of their linear terms at the
guess, so that one relative tolerance fits states whose components carry different
units (metres beside metres per second).  Newton's step is affine invariant; the
scaling sets the stopping test and the norm of the trust region.

Why not optimistix here: the iteration is a ``lax.while_loop`` of one Jacobian, one LU
and one residual per step, which compiles faster than ``optimistix.root_find`` with
Dogleg and runs faster on the bead tether (beads(2), 8 states: compile 4.3 s against
6.3 s; 2 000 points, 3.2e4 against 2.1e4 steady states per second), and on the
Note's equations at 5 000 random points of the domain it gives up at 27 points where
Dogleg gave up at 34, and returns no other root of the equations.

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
from .._numerics.linear_solve import _lu_one, lu_solve, solve

if TYPE_CHECKING:  # pragma: no cover
    from .._model.model import Model

NEWTON_RTOL = 1e-13
"""The iteration stops when the scaled step is below NEWTON_RTOL (1 + ‖z‖∞)."""

NEWTON_MAX_STEPS = 48

INITIAL_RADIUS = 1.0
"""The first trust radius, in the scaled state (units of the guess's own size): a
full Newton step from a poor guess can land on another root of the equations."""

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


def _norm(v: jax.Array) -> jax.Array:
    return jnp.max(jnp.abs(v))


def _dogleg(newton: jax.Array, grad: jax.Array, jg: jax.Array, radius: jax.Array) -> jax.Array:
    """Powell's dogleg step inside the trust radius: the Newton step if it fits, else
    along the steepest descent of ‖F‖₂² to the Cauchy point and on towards the Newton
    step, cut at the radius (Nocedal & Wright, Numerical Optimization, Sec. 4.1)."""
    g2 = jnp.sum(grad * grad)
    jg2 = jnp.sum(jg * jg)
    cauchy = -(g2 / jnp.where(jg2 > 0, jg2, 1.0)) * grad
    n_len = jnp.sqrt(jnp.sum(newton * newton))
    c_len = jnp.sqrt(jnp.sum(cauchy * cauchy))
    g_len = jnp.sqrt(g2)
    steepest = -(radius / jnp.where(g_len > 0, g_len, 1.0)) * grad
    # ‖c + τ (n - c)‖ = radius for τ in [0, 1]
    d = newton - cauchy
    qa = jnp.sum(d * d)
    qb = 2.0 * jnp.sum(cauchy * d)
    qc = c_len * c_len - radius * radius
    disc = jnp.sqrt(jnp.maximum(qb * qb - 4.0 * qa * qc, 0.0))
    tau = (-qb + disc) / jnp.where(qa > 0, 2.0 * qa, 1.0)
    mixed = cauchy + jnp.clip(tau, 0.0, 1.0) * d
    newton_ok = jnp.all(jnp.isfinite(newton)) & (n_len <= radius)
    return jnp.where(newton_ok, newton, jnp.where((c_len >= radius) | ~jnp.all(jnp.isfinite(newton)), steepest, mixed))


def _iterate(model: Model, z0: jax.Array, args) -> jax.Array:
    """A trust-region dogleg iteration on the scaled residual F(z) = 0 from z0 (the
    Newton step δ = -J⁻¹ F by LU with partial pivoting,
    :mod:`tetherjax._numerics.linear_solve`, where it fits the trust radius), the
    radius adapted by the ratio of actual to predicted decrease of ‖F‖₂², stopped
    when the Newton step is below :data:`NEWTON_RTOL` (1 + ‖z‖∞) or after
    :data:`NEWTON_MAX_STEPS`.  A non-finite trial point is rejected (the radius
    shrinks); the verified exit of :func:`_newton` decides validity.  The last step,
    below the tolerance, is always the Newton step."""
    F = lambda z: _residual(model, z, args)  # noqa: E731

    def cond(carry):
        _, _, _, k, done = carry
        return (k < NEWTON_MAX_STEPS) & ~done

    def body(carry):
        z, fz, radius, k, _ = carry
        jac = jax.jacfwd(F)(z)
        lu, perm, _ = _lu_one(jac)
        newton = -lu_solve(lu, perm, fz)
        grad = jac.T @ fz
        # Converged: the Newton step is below the tolerance; it is taken as it is
        # (round-off decides the trust ratio there, and a dogleg step would mix the
        # components that the Newton step leaves exactly zero).
        converged = jnp.all(jnp.isfinite(newton)) & (_norm(newton) <= NEWTON_RTOL * (1.0 + _norm(z)))
        step = jnp.where(converged, newton, _dogleg(newton, grad, jac @ grad, radius))
        zt = z + step
        ft = F(zt)
        f2 = jnp.sum(fz * fz)
        lin = fz + jac @ step
        predicted = f2 - jnp.sum(lin * lin)
        actual = f2 - jnp.sum(ft * ft)
        finite = jnp.all(jnp.isfinite(zt)) & jnp.all(jnp.isfinite(ft))
        ratio = jnp.where(finite & (predicted > 0), actual / jnp.where(predicted > 0, predicted, 1.0), -1.0)
        accept = (ratio > 1e-4) | (converged & finite)
        length = jnp.sqrt(jnp.sum(step * step))
        radius = jnp.where(ratio < 0.25, 0.25 * length,
                           jnp.where((ratio > 0.75) & (length > 0.99 * radius), 2.0 * radius, radius))  # fmt: skip
        done = converged | (f2 == 0) | (radius < NEWTON_RTOL * NEWTON_RTOL)
        return jnp.where(accept, zt, z), jnp.where(accept, ft, fz), radius, k + 1, done

    init = (z0, F(z0), jnp.asarray(INITIAL_RADIUS, z0.dtype), jnp.zeros((), jnp.int32), jnp.zeros((), bool))
    return jax.lax.while_loop(cond, body, init)[0]


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _root(model: Model, z0: jax.Array, args) -> jax.Array:
    """The scaled steady state z with F(z; args) = 0, found from z0; its derivative by
    the implicit function theorem, dz = -J⁻¹ ∂F/∂args · dargs (the iterations are
    never differentiated, and z0 carries no derivative)."""
    return _iterate(model, z0, args)


@_root.defjvp
def _root_jvp(model, primals, tangents):
    z0, args = primals
    _, dargs = tangents
    z = _root(model, z0, args)
    _, dF = jax.jvp(lambda a: _residual(model, z, a), (args,), (dargs,))
    jac = jax.jacfwd(lambda y: _residual(model, y, args))(z)
    return z, -solve(jac, dF)


def _newton(model: Model, p: ModelParams, x0: jax.Array) -> tuple[jax.Array, jax.Array]:
    scale = jax.lax.stop_gradient(_scale(x0))
    # Residual rows scaled by the size of their linear terms at the guess, so that
    # the residual is in the units of the scaled state.
    jac0 = jax.jacfwd(lambda y: model.vector_field(0.0, y, p))(x0)
    rows = jnp.sum(jnp.abs(jac0) * scale[None, :], axis=-1)
    rows = jnp.where(jnp.isfinite(rows) & (rows > 0), rows, 1.0)
    rows = jax.lax.stop_gradient(rows)
    x = scale * _root(model, jax.lax.stop_gradient(x0 / scale), (scale, rows, p))
    # One more Newton step, as the acceptance test (no gradient needed through it):
    # the verified exit decides, not the iteration's own termination.
    xs, ps = jax.lax.stop_gradient((x, p))
    f = model.vector_field(0.0, xs, ps)
    jac = jax.jacfwd(lambda y: model.vector_field(0.0, y, ps))(xs)
    step = solve(jac, f)
    small = jnp.all(jnp.isfinite(step)) & (jnp.max(jnp.abs(step / scale)) < VALID_STEP)
    ok = small & jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(f))
    # ... and taken: it removes the last rounding of the iteration (e.g. velocities
    # of ~1e-12 m/s left by pivoting in the solve, where the exact state has zeros).
    x = x - jnp.where(small, step, 0.0)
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

    Closed form where the model declares ``equilibrium=``; otherwise a trust-region
    Newton iteration (:func:`_iterate`) whose derivative is the implicit function theorem's,
    dx_s/dp = -J⁻¹ ∂f/∂p (:func:`_root`: the iterations are never differentiated).

    Returns:
        :class:`ModelEquilibrium` ``(state, valid)``, state of shape ``p.shape + (n,)``.
    """
    # A closed form has no loop to tile (pointwise).
    return pointwise(functools.partial(equilibrium_point, model), p, loops=model.closed_form is None)
