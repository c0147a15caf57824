"""Linearisation of a :class:`~tetherjax.Model` about its steady state: the Jacobian
∂f/∂x (x_s, p) by forward-mode automatic differentiation of the model's vector field
(for the Note's equations it agrees with Eqs. (15)-(16); see tests/test_model_engine.py)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import functools

import jax
import jax.numpy as jnp

from .._equilibrium.newton import equilibrium_point
from .._model.parameters import ModelParams, pointwise

if TYPE_CHECKING:  # pragma: no cover
    from .._model.model import Model


def jacobian_point(model: Model, p: ModelParams) -> tuple[jax.Array, jax.Array]:
    """(J, valid) at ONE parameter point: J = ∂f/∂x at the steady state, (n, n)."""
    eq = equilibrium_point(model, p)
    safe_x = jnp.where(eq.valid, eq.state, 0.0)
    jac = jax.jacfwd(lambda x: model.vector_field(0.0, x, p))(safe_x)
    ok = eq.valid & jnp.all(jnp.isfinite(jac))
    return jnp.where(ok, jac, jnp.nan), ok


@functools.partial(jax.jit, static_argnums=0)
def jacobian(model: Model, p: ModelParams) -> jax.Array:
    """The state matrix A = ∂f/∂x at the steady state of ``model``, shape
    ``p.shape + (n, n)`` (1/time); NaN where no valid steady state."""
    return pointwise(lambda q: jacobian_point(model, q)[0], p)
