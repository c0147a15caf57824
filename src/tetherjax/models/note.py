"""Onoda & Watanabe's tethered subsatellite, Eqs. (1)-(8), as a :class:`~tetherjax.Model`.

Nothing is re-derived here: the vector field is ``tetherjax._model.dynamics.
vector_field`` and the steady state ``tetherjax._equilibrium.steady_state.equilibrium``
(Eqs. (10)-(13), (25)); the parameters, units, ranges and scalar check are those of
:class:`tetherjax.Params`.  The model declares that λ enters the characteristic
polynomial linearly (only k_zx of Eq. (16) holds λ, and linearly), which the model
sweep uses to hoist everything else out of a λ axis, and it declares the fast path's
stability, growth-rate and eigenvalue kernels as its structure
(:mod:`tetherjax._stability.routh_hurwitz`, :mod:`tetherjax._spectrum.quartic`), so
``tj.models.note.is_stable(q)`` runs the fast path's fused kernel.  ``note_newton`` declares nothing: the same equations through the
generic engine alone.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._equilibrium.steady_state import equilibrium as _steady_state
from .._spectrum import quartic as _quartic
from .._spectrum.matrix import ordered
from .._stability import routh_hurwitz as _routh_hurwitz
from .._model.dynamics import vector_field as _vector_field
from .._model.model import Model, ModelParams
from .._model.params import _RANGES, FIELDS, PAPER, UNITS, Params, check_physical

STATE_NAMES = ("X", "Z", "Xdot", "Zdot")


def as_params(p: ModelParams) -> Params:
    """The Note's :class:`~tetherjax.Params` holding the values of ``p`` (not re-checked)."""
    return Params.tree_unflatten(None, [p[f] for f in FIELDS])


def vector_field(t, x, p: ModelParams):
    """Eqs. (1)-(8) (``tetherjax.vector_field``) with the Model's parameters."""
    return _vector_field(t, x, as_params(p))


def steady_state(p: ModelParams):
    """(X_s, Z_s, 0, 0) of Eqs. (10)-(13), (25) and its existence flag."""
    eq = _steady_state(as_params(p))
    zero = jnp.zeros_like(eq.X)
    return jnp.stack([eq.X, eq.Z, zero, zero], axis=-1), eq.valid


def hanging_guess(p: ModelParams):
    """A guess a user would write from first-order physics, deliberately perturbed
    (1 % in Z, 0.1 % in X) so that Newton has real work: the tether stretched by the
    gravity-gradient load, EA/m (l - l0)/l0 = 3 ω² l, and trailing by the drag
    balance 3 ω² Z ≈ -½ ρ_s C_D S/m ((ω - Ω) R)² / ... (Eq. (11) at small angles).
    A cruder guess (Z = 0) converges on most of the domain but not where the drag
    pulls the tether far back; unstretched (l = l0) the Jacobian is singular."""
    l0 = jnp.asarray(p["l0"], dtype=jnp.float64)
    w = p["omega"]
    load = 3.0 * w**2 * l0
    length = l0 * p["ea_m"] / (p["ea_m"] - load)
    trail = -0.5 * p["rho_cds_m"] * ((w - p["omega_earth"]) * p["radius"]) ** 2 / (3.0 * w**2)
    trail = jnp.maximum(trail, -0.9 * length)
    down = -jnp.sqrt(length**2 - trail**2)
    zero = jnp.zeros_like(l0)
    return jnp.stack([1.001 * down, 0.99 * trail, zero, zero])


def is_stable(p: ModelParams):
    """The fast path's exact Routh-Hurwitz verdict (``tetherjax.is_stable``)."""
    return _routh_hurwitz.is_stable(as_params(p))


def growth_rate(p: ModelParams):
    """The fast path's growth rate (``tetherjax.growth_rate``), 1/s."""
    return _quartic.growth_rate(as_params(p))


def eigenvalues(p: ModelParams):
    """The fast path's eigenvalues (``tetherjax.eigenvalues``) in the generic order:
    by decreasing real part, a conjugate pair with Im > 0 first."""
    return ordered(_quartic.eigenvalues(as_params(p)))


_COMMON = dict(
    units=UNITS, ranges=_RANGES, state_names=STATE_NAMES,
)  # fmt: skip

note = Model(
    "note",
    vector_field,
    PAPER,
    equilibrium=steady_state,
    linear=("lam",),
    check=check_physical,
    description="Onoda & Watanabe's tethered subsatellite, Eqs. (1)-(8)",
    kernels={"is_stable": is_stable, "growth_rate": growth_rate, "eigenvalues": eigenvalues},
    **_COMMON,
)
"""The Note's model: closed-form steady state, spectrum kernels (the fast path's,
declared), λ declared linear."""

note_newton = Model(
    "note-newton",
    vector_field,
    PAPER,
    initial_guess=hanging_guess,
    description="Eqs. (1)-(8) with no declared structure (Newton steady state)",
    **_COMMON,
)
"""The Note's equations alone: Newton from :func:`hanging_guess`, nothing declared."""
