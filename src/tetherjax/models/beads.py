"""A flexible tether: the Note's system with the tether as a chain of point masses.

The Note's tether is massless and its drag is lumped into the subsatellite.  Here the
tether of unstretched length l0 is cut into ``n`` equal elastic segments (EA, each of
unstretched length l0/n) whose mass and drag are lumped at their ends (the classical
lumped-mass, or bead, model of tether dynamics: Kim & Vadali 1995; Beletsky & Levin,
*Dynamics of Space Tether Systems*, 1993, ch. 4).  Node 0 is the main satellite at
the origin of the Note's orbit frame (fixed: it is far heavier), nodes 1 .. n-1 are
the tether's beads and node n is the subsatellite.  Every node moves in the orbit
plane under the same forces as the Note's subsatellite, Eqs. (1)-(8) with the
pieces of :mod:`tetherjax._model.dynamics`:

    m_k (Ẍ_k - 2ωŻ_k - 3ω²X_k) = T_{k+1} (X_{k+1} - X_k)/l_{k+1} - T_k (X_k - X_{k-1})/l_k - D_k Ẋ_k/v_k
    m_k (Z̈_k + 2ωẊ_k)          = T_{k+1} (Z_{k+1} - Z_k)/l_{k+1} - T_k (Z_k - Z_{k-1})/l_k - D_k
    T_k = EA (l_k - l0/n)/(l0/n),  l_k = |r_k - r_{k-1}|                          (3), (4)
    D_k = ½ ρ(X_k) (C_D S δ_kn + C_D,t d s_k) v_k²,  ρ = ρ_s exp(-λ (X - X_s))   (6), (18)

with v_k the node's speed through the co-rotating air, Eq. (7), T_{n+1} = 0, and the
drag taken, as in the Note, along -Ẋ_k/v_k and -1 (the along-track component of the
relative velocity is ≈ v_k).  Masses and drag lengths s_k: a bead carries one segment
(m_k = m_t/n, s_k = l0/n), the subsatellite m + m_t/(2n) and half a segment of drag
(s_n = l0/(2n)); the half segment at the top goes to the main satellite.

Everything is per subsatellite mass m, as in the Note: the parameters are the Note's
seven (:data:`tetherjax.FIELDS`; ρ_s C_D S/m is now the subsatellite's own drag) and

- ``mt_m``: the tether's mass per subsatellite mass m_t/m (1).  Beads need mass, so
  it must be positive for n >= 2; for n = 1 it may be 0.
- ``rho_cdd_m``: the tether's drag per length and subsatellite mass at the reference
  density, ρ_s C_D,t d/m (1/m²), d the tether's diameter.

ρ_s is the density at the Note's steady altitude X_s (Eqs. (10)-(13), (25)) for the
same seven parameters: the reference of Eq. (18), shared by every node.  For
n = 1 with mt_m = rho_cdd_m = 0 the equations are the Note's, term for term.

The state is (X_1 .. X_n, Z_1 .. Z_n, Ẋ_1 .. Ẋ_n, Ż_1 .. Ż_n) (m, m/s): 4n states.
The steady state has no closed form (the chain sags under its own gravity-gradient
load and trails under its drag); Newton starts from the Note's straight tether,
node k at k/n of the Note's (X_s, Z_s).
"""

from __future__ import annotations

import functools
import math

import jax.numpy as jnp

from .._equilibrium.steady_state import equilibrium as _steady_state
from .._model.dynamics import airspeed, density_ratio, frame_acceleration
from .._model.model import Model, ModelParams
from .._model.params import _RANGES, PAPER, UNITS, check_physical
from .note import as_params

TETHER: dict[str, float] = {"mt_m": 0.33, "rho_cdd_m": 2.4e-13}
"""The Note's 1.2-mm, 100-km tether on its 500-kg subsatellite: a Kevlar-like density
of 1440 kg/m³ gives m_t = 163 kg (m_t/m = 0.33); C_D,t = 2.2 at the Note's ρ_s =
2e-9 / (2.2 · 10 m² / 500 kg) = 4.5e-8 kg/m³ gives ρ_s C_D,t d/m = 2.4e-13 1/m²."""

TETHER_UNITS = {"mt_m": "1", "rho_cdd_m": "1/m^2"}


def _split(x: jnp.ndarray, n: int):
    return x[:n], x[n : 2 * n], x[2 * n : 3 * n], x[3 * n :]


def node_masses(n: int, mt_m) -> jnp.ndarray:
    """m_k/m of nodes 1 .. n: m_t/(n m) for the beads, 1 + m_t/(2 n m) for the
    subsatellite (dimensionless)."""
    bead = jnp.asarray(mt_m, dtype=jnp.float64) / n
    return jnp.concatenate([jnp.broadcast_to(bead, (n - 1,)), (1.0 + 0.5 * bead)[None]])


def drag_lengths(n: int, l0) -> jnp.ndarray:
    """s_k, the tether length whose drag node k carries (m): l0/n for the beads,
    l0/(2n) for the subsatellite."""
    seg = jnp.asarray(l0, dtype=jnp.float64) / n
    return jnp.concatenate([jnp.broadcast_to(seg, (n - 1,)), (0.5 * seg)[None]])


def vector_field(n: int, t, x: jnp.ndarray, p: ModelParams) -> jnp.ndarray:
    """d/dt of the 4n states (module docstring): m/s and m/s²."""
    del t
    q = as_params(p)
    px, pz, vx, vz = _split(x, n)
    x_s = _steady_state(q).X
    # Segment k joins node k-1 to node k (node 0: the main satellite at the origin).
    dx = px - jnp.concatenate([jnp.zeros(1), px[:-1]])
    dz = pz - jnp.concatenate([jnp.zeros(1), pz[:-1]])
    length = jnp.sqrt(dx * dx + dz * dz)
    seg = q.l0 / n
    tension_m = q.ea_m * (length - seg) / seg  # T_k/m, N/kg, Eq. (3)
    pull_x, pull_z = tension_m * dx / length, tension_m * dz / length
    # Node k: -T_k e_k from the segment above, +T_{k+1} e_{k+1} from the one below.
    force_x = jnp.concatenate([pull_x[1:], jnp.zeros(1)]) - pull_x
    force_z = jnp.concatenate([pull_z[1:], jnp.zeros(1)]) - pull_z
    speed = airspeed(vx, vz, q)
    area = p["rho_cdd_m"] * drag_lengths(n, q.l0)
    area = area.at[-1].add(q.rho_cds_m)  # the subsatellite's own C_D S
    drag_m = 0.5 * area * density_ratio(px, x_s, q.lam) * speed**2  # D_k/m, Eq. (6)
    mass = node_masses(n, p["mt_m"])
    frame_x, frame_z = frame_acceleration(px, vx, vz, q.omega)
    ax = frame_x + (force_x - drag_m * vx / speed) / mass
    az = frame_z + (force_z - drag_m) / mass
    return jnp.concatenate([vx, vz, ax, az])


def straight_tether(n: int, p: ModelParams) -> jnp.ndarray:
    """Newton's start: the Note's steady tether (Eqs. (10)-(13), (25)), straight, node
    k at k/n of (X_s, Z_s), at rest."""
    eq = _steady_state(as_params(p))
    k = jnp.arange(1, n + 1, dtype=jnp.float64) / n
    zero = jnp.zeros(n)
    return jnp.concatenate([k * eq.X, k * eq.Z, zero, zero])


def _check(n: int):
    def check(values: dict[str, float]) -> None:
        check_physical({k: values[k] for k in PAPER})

    return check


@functools.cache
def beads(n: int) -> Model:
    """The flexible tether as ``n`` segments (n - 1 beads and the subsatellite, 4n
    states), a :class:`~tetherjax.Model` (module docstring).

    Args:
        n: number of tether segments, 1 or more (4n states).

    Returns:
        The model, the same object for the same ``n`` (so compiled kernels are reused).

    Raises:
        ValueError: ``n`` is not a positive integer.

    Examples:
        >>> from tetherjax.models import beads
        >>> m = beads(4)
        >>> m.n_states, m.names[-2:]
        (16, ('mt_m', 'rho_cdd_m'))
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n = {n!r} must be a positive integer (the number of tether segments)")
    mass_range = (0.0, math.inf, True) if n == 1 else (0.0, math.inf, False)
    names = ("X", "Z", "Xdot", "Zdot")
    state_names = names if n == 1 else tuple(f"{s}_{k}" for s in names for k in range(1, n + 1))
    return Model(
        f"beads-{n}",
        functools.partial(vector_field, n),
        {**PAPER, **TETHER},
        initial_guess=functools.partial(straight_tether, n),
        units={**UNITS, **TETHER_UNITS},
        ranges={**_RANGES, "mt_m": mass_range, "rho_cdd_m": (0.0, math.inf, True)},
        state_names=state_names,
        linear=(),
        check=_check(n),
        description=f"the Note's system with a flexible tether of {n} lumped-mass segment(s)",
    )
