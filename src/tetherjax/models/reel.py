"""The Note's tethered subsatellite with a tension-controlling reel: a fifth state u,
the reel's extra tension per subsatellite mass (N/kg), driven through a first-order
actuator by the tether's stretch and stretch rate,

    T/m = (EA/m)(l - l0)/l0 + u,                                   (3) with the reel
    u̇ = (k_l ω² (l - l_s) + k_v ω l̇ - u) / τ,   l̇ = (X Ẋ + Z Ż)/l,

so the reel pulls harder as the tether stretches past its steady length l_s (a
spring, gain k_l) and as it lengthens (a damper, gain k_v); k_l, k_v >= 0 are
dimensionless (scaled by ω² and ω), τ > 0 is the actuator's time constant (s).  This
is the classical length/length-rate tension law of tether deployment and retrieval
control (Rupp 1975, NASA TM X-64963; Modi, Chang-Fu & Misra 1982 for in-plane
libration damping by tension control) seen through a first-order actuator lag.

The extra tension acts along the tether, so the accelerations of Eqs. (1)-(2) gain
-u X/l and -u Z/l; everything else is ``tetherjax._model.dynamics.vector_field``.  At
the steady state l = l_s and l̇ = 0, so u_s = 0 and (X_s, Z_s) are the Note's
(Eqs. (10)-(13), (25)).  With k_l = k_v = 0 the u equation decouples (u̇ = -u/τ):
the spectrum is the Note's plus -1/τ.
"""

from __future__ import annotations

import jax.numpy as jnp

from .._equilibrium.steady_state import equilibrium as _steady_state
from .._model.model import Model, ModelParams
from .._model.params import _RANGES, PAPER, UNITS, check_physical
from .note import STATE_NAMES, as_params
from .note import vector_field as _note_field

GAINS = {"k_l": 0.0, "k_v": 0.0, "tau": 10.0}
"""Defaults of the reel's parameters: no feedback, a 10 s actuator."""


def vector_field(t, x, p: ModelParams):
    """d/dt (X, Z, Ẋ, Ż, u): the Note's Eqs. (1)-(8) plus the reel's tension u."""
    q = as_params(p)
    base = _note_field(t, x[:4], p)
    px, pz, vx, vz, u = x[0], x[1], x[2], x[3], x[4]
    length = jnp.sqrt(px * px + pz * pz)
    l_s = _steady_state(q).l
    l_dot = (px * vx + pz * vz) / length
    w = p["omega"]
    u_dot = (p["k_l"] * w * w * (length - l_s) + p["k_v"] * w * l_dot - u) / p["tau"]
    zero = jnp.zeros_like(u)
    reel = jnp.stack([zero, zero, -u * px / length, -u * pz / length])
    return jnp.concatenate([base + reel, u_dot[None]])


def steady_state(p: ModelParams):
    """(X_s, Z_s, 0, 0, 0): the Note's steady state, no reel tension."""
    eq = _steady_state(as_params(p))
    zero = jnp.zeros_like(eq.X)
    return jnp.stack([eq.X, eq.Z, zero, zero, zero], axis=-1), eq.valid


reel = Model(
    "reel",
    vector_field,
    {**PAPER, **GAINS},
    equilibrium=steady_state,
    units={**UNITS, "k_l": "1", "k_v": "1", "tau": "s"},
    ranges={**_RANGES, "k_l": (0.0, jnp.inf), "k_v": (0.0, jnp.inf), "tau": (0.0, jnp.inf, False)},
    state_names=STATE_NAMES + ("u",),
    linear=("lam",),
    check=lambda v: check_physical({k: v[k] for k in PAPER}),
    description="the Note's system with a length/length-rate tension reel (first-order actuator)",
)
"""The reel-controlled tether (five states)."""
