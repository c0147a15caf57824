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

The steady state is declared (:func:`hanging_tether`): the chain sags under its own
gravity-gradient load and trails under its drag, and at rest each node's balance gives
the tension above it from the tension below, so the whole chain follows from the
subsatellite's position by one sweep up the tether; a 2×2 Newton iteration on that
position closes the chain at the main satellite (shooting, as for a hanging cable).
That is O(n) work per iteration where the generic Newton on the 4n states costs
O(n³) (measured: the steady state was 90 % of every bead kernel's time).
"""

from __future__ import annotations

import functools
import math

import jax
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


SHOOTING_RTOL = 1e-14
"""The shooting iteration stops when its step is below SHOOTING_RTOL of the
subsatellite's distance from the main satellite."""

SHOOTING_MAX_STEPS = 40

HANGING = 1e-6
"""The least X_n/X_s of a valid steady state (:func:`hanging_tether`)."""

LOAD_STAGES = 4
"""Stages of the tether's load in :func:`_subsatellite`."""

BACKTRACKS = 8
"""Step fractions 1, 1/2, .. 1/2^7 tried per shooting iteration."""

VALID_STEP = 1e-8
"""The steady state is valid when one more shooting step is below this fraction of the
subsatellite's distance (as the generic Newton's verified exit)."""


def _hang(n: int, u: jnp.ndarray, p: ModelParams):
    """The chain at rest hanging from the subsatellite at u = (X_n, Z_n) (m): node by
    node up the tether, each node's balance at rest gives the pull of the segment above,

        T_k e_k = T_{k+1} e_{k+1} + m_k (3ω² X_k, 0) - (0, D_k),   T_{n+1} = 0,

    (the vector field's accelerations with every velocity zero), Hooke's law its length
    l_k = (l0/n)(1 + T_k/EA) and r_{k-1} = r_k - l_k e_k.  Returns (r_0, X_1..n, Z_1..n):
    the chain closes where r_0, the main satellite's position, is the origin."""
    q = as_params(p)
    x_s = _steady_state(q).X
    mass = node_masses(n, p["mt_m"])
    area = p["rho_cdd_m"] * drag_lengths(n, q.l0)
    area = area.at[-1].add(q.rho_cds_m)
    zero = jnp.zeros_like(q.l0)
    v2 = airspeed(zero, zero, q) ** 2
    seg = q.l0 / n

    def node(carry, load):
        pull_x, pull_z, x, z = carry  # T_{k+1} e_{k+1} / m and r_k
        m_k, a_k = load
        frame_x, _ = frame_acceleration(x, zero, zero, q.omega)
        pull_x = pull_x + m_k * frame_x
        pull_z = pull_z - 0.5 * a_k * density_ratio(x, x_s, q.lam) * v2
        tension = jnp.sqrt(pull_x * pull_x + pull_z * pull_z)
        length = seg * (1.0 + tension / q.ea_m)
        return (pull_x, pull_z, x - length * pull_x / tension, z - length * pull_z / tension), (x, z)

    (_, _, x0, z0), (xs, zs) = jax.lax.scan(node, (zero, zero, u[0], u[1]), (mass, area), reverse=True)
    return jnp.stack([x0, z0]), xs, zs


def _solve2(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """a⁻¹ b for a 2×2 matrix (Cramer's rule; b (2,) or (2, k))."""
    det = a[0, 0] * a[1, 1] - a[0, 1] * a[1, 0]
    return jnp.stack([a[1, 1] * b[0] - a[0, 1] * b[1], a[0, 0] * b[1] - a[1, 0] * b[0]]) / det


def _loaded(p: ModelParams, s) -> ModelParams:
    """``p`` with the tether's mass and drag scaled by s (s = 1: ``p`` itself)."""
    return p.replace(mt_m=s * p["mt_m"], rho_cdd_m=s * p["rho_cdd_m"])


def _shoot(n: int, p: ModelParams, u: jnp.ndarray, size) -> jnp.ndarray:
    """Newton's method on r_0(u) = 0 from u, with backtracking: the longest of the
    steps 1, 1/2, .. 1/2^7 of Newton's that shortens the gap |r_0| (Armijo's test)."""
    close = lambda v: _hang(n, v, p)[0]  # noqa: E731
    fractions = 0.5 ** jnp.arange(BACKTRACKS, dtype=jnp.float64)

    def cond(carry):
        _, k, done = carry
        return (k < SHOOTING_MAX_STEPS) & ~done

    def body(carry):
        u, k, _ = carry
        r0 = close(u)
        step = _solve2(jax.jacfwd(close)(u), r0)
        finite = jnp.all(jnp.isfinite(step))
        done = ~finite | (jnp.max(jnp.abs(step)) <= SHOOTING_RTOL * size)
        trials = u[None, :] - fractions[:, None] * step[None, :]
        gaps = jax.vmap(lambda v: jnp.sum(close(v) ** 2))(trials)
        fine = jnp.isfinite(gaps) & (gaps <= (1.0 - 1e-4 * fractions) ** 2 * jnp.sum(r0 * r0))
        fraction = jnp.where(jnp.any(fine), fractions[jnp.argmax(fine)], fractions[-1])
        fraction = jnp.where(done, 1.0, fraction)
        return jnp.where(finite, u - fraction * step, u), k + 1, done

    return jax.lax.while_loop(cond, body, (u, jnp.zeros((), jnp.int32), jnp.zeros((), bool)))[0]


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _subsatellite(n: int, p: ModelParams) -> jnp.ndarray:
    """The subsatellite's position u with r_0(u) = 0 (:func:`_hang`), followed from
    the Note's steady state (the massless, drag-free tether, where it is exact) as the
    tether's mass and drag grow in :data:`LOAD_STAGES` equal stages, each solved by
    :func:`_shoot` from the last (a full Newton step from the Note's state can land on
    another equilibrium of the same equations: the tether upward, or trailing
    horizontally).  Its derivative by the implicit function theorem, du =
    -(∂r_0/∂u)⁻¹ ∂r_0/∂p dp (the iterations are never differentiated)."""
    eq = _steady_state(as_params(p))
    size = jnp.sqrt(eq.X * eq.X + eq.Z * eq.Z)

    def stage(j, u):
        return _shoot(n, _loaded(p, (j + 1.0) / LOAD_STAGES), u, size)

    return jax.lax.fori_loop(0, LOAD_STAGES, stage, jnp.stack([eq.X, eq.Z]))


@_subsatellite.defjvp
def _subsatellite_jvp(n, primals, tangents):
    (p,), (dp,) = primals, tangents
    u = _subsatellite(n, p)
    _, dr0 = jax.jvp(lambda q: _hang(n, u, q)[0], (p,), (dp,))
    return u, -_solve2(jax.jacfwd(lambda v: _hang(n, v, p)[0])(u), dr0)


def hanging_tether(n: int, p: ModelParams):
    """The declared steady state (module docstring): ``(x_s, valid)``, the 4n states
    with the nodes where the chain at rest closes (:func:`_hang`, :func:`_subsatellite`)
    and the velocities zero.  Valid where one more shooting step is below
    :data:`VALID_STEP` of the subsatellite's distance and every tension is finite and
    positive, and where the subsatellite hangs on the Note's side (X_n/X_s above
    :data:`HANGING`); NaN input or no steady state (the Note's own, whose altitude is the
    density's reference, or a chain that does not close) give ``valid`` False."""
    u = _subsatellite(n, p)
    r0, xs, zs = _hang(n, u, p)
    us = jax.lax.stop_gradient(u)
    check = _solve2(jax.jacfwd(lambda v: _hang(n, v, p)[0])(us), jax.lax.stop_gradient(r0))
    size = jnp.sqrt(us[0] * us[0] + us[1] * us[1])
    valid = jnp.all(jnp.isfinite(check)) & (jnp.max(jnp.abs(check)) < VALID_STEP * size)
    valid = valid & jnp.all(jnp.isfinite(xs)) & jnp.all(jnp.isfinite(zs))
    # On the Note's branch: hanging on the Note's side of the orbit, not upward nor
    # trailing horizontally (X = 0 at every node is an exact equilibrium of the same
    # equations, with no gravity-gradient load).
    valid = valid & (xs[-1] / _steady_state(as_params(p)).X > HANGING)
    zero = jnp.zeros(n)
    return jnp.concatenate([xs, zs, zero, zero]), valid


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
        equilibrium=functools.partial(hanging_tether, n),
        units={**UNITS, **TETHER_UNITS},
        ranges={**_RANGES, "mt_m": mass_range, "rho_cdd_m": (0.0, math.inf, True)},
        state_names=state_names,
        linear=(),
        check=_check(n),
        description=f"the Note's system with a flexible tether of {n} lumped-mass segment(s)",
    )
