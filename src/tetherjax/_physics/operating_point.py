"""The operating point: a :class:`~tetherjax.System` in an atmosphere -> the Note's groups.

:func:`operating_point` turns a System and an atmosphere into the Note's groups

    EA/m,   ρ_s C_D S/m,   λ = -d ln ρ/dh at the subsatellite,   R,  ω,  Ω,  l0,

with ρ_s and λ taken at the subsatellite's own steady-state altitude.  That altitude
depends on the steady state, which depends on ρ_s (X_s through Z_s, Eqs. (13), (25)):

    h_s = h_main + X_s(ρ(h_s)),      h_main = R - R_E.

It is solved as the root of F(h) = h - h_main - X_s(ρ(h)), X_s from the core
:func:`~tetherjax.equilibrium`.  F is strictly increasing wherever density falls with
altitude: more drag swings the subsatellite back and up, ∂X_s/∂ρ = Z_s²/(ρ |X_s|) > 0,
so F' = 1 + λ Z_s²/|X_s| ≥ 1.  With X_s ≥ -l_s, F(h_main - l_s) ≤ 0 < F(h_main): the
root is unique and bracketed (l_s does not depend on ρ, Eq. (24)), and a bracketed
Newton iteration (Newton steps with F' from the core's derivative ∂X_s/∂ρ and the
atmosphere's own λ, bisection where a step would leave the bracket or where the drag is
too strong for a steady state) converges in a few steps.  The exponential atmosphere path
is pure JAX and gets its derivatives from the implicit function theorem
(``jax.lax.custom_root``); the NRLMSIS path runs the same steps on the host.
"""


from __future__ import annotations

import enum
import functools
import math
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._equilibrium.steady_state import equilibrium
from .._model.params import FIELDS as PARAM_FIELDS
from .._model.params import ParameterError, Params

if TYPE_CHECKING:  # pragma: no cover
    from .atmosphere import Atmosphere
    from .system import System


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


# --- the Note's groups and the subsatellite's altitude ----------------------------------


class Status(enum.IntEnum):
    """Outcome of :func:`operating_point` at each point.

    Examples:
        >>> import tetherjax as tj
        >>> op = tj.operating_point(tj.System.note(), tj.ExponentialAtmosphere.note())
        >>> print(tj.Status(int(op.status)).name, f"h_s = {float(op.sub_altitude) / 1e3:.2f} km, "
        ...       f"λ = {float(op.params.lam):.3g} 1/m")
        OK h_s = 119.92 km, λ = 0.00015 1/m
    """

    OK = 0
    BAD_INPUT = 1  # a non-physical input (System or atmosphere)
    NO_STEADY_STATE = 2  # the tether cannot hold the load, or the drag is too strong
    BELOW_ATMOSPHERE = 3  # the subsatellite would sit below the model's lowest altitude
    ABOVE_ATMOSPHERE = 4  # ... above its highest altitude
    BELOW_MIN_ALTITUDE = 5  # the subsatellite would sit below System.min_altitude
    NOT_CONVERGED = 6  # the altitude iteration did not reach its tolerance


STATUS_MEANING: dict[int, str] = {
    Status.OK: "ok",
    Status.BAD_INPUT: "non-physical input",
    Status.NO_STEADY_STATE: "no steady state",
    Status.BELOW_ATMOSPHERE: "subsatellite below the atmosphere model's range",
    Status.ABOVE_ATMOSPHERE: "subsatellite above the atmosphere model's range",
    Status.BELOW_MIN_ALTITUDE: "subsatellite below min_altitude",
    Status.NOT_CONVERGED: "altitude iteration not converged",
}


class OperatingPoint(NamedTuple):
    """The Note's groups at a System's steady state in an atmosphere.

    Attributes:
        params: :class:`~tetherjax.Params` (λ, EA/m, ρ_s C_D S/m at the subsatellite,
            R, ω, Ω, l0); every field NaN where ``valid`` is False.
        sub_altitude: the subsatellite's steady-state altitude h_s = h_main + X_s (m).
        density: ρ_s, the density there (kg/m³).
        residual: h_s - h_main - X_s(ρ(h_s)) at the solution (m).
        status: :class:`Status` code (int32).
        valid: status == OK.

    Examples:
        >>> import tetherjax as tj
        >>> op = tj.operating_point(tj.System.note(), tj.ExponentialAtmosphere.note())
        >>> print(tj.Status(int(op.status)).name, f"h_s = {float(op.sub_altitude) / 1e3:.2f} km, "
        ...       f"λ = {float(op.params.lam):.3g} 1/m")
        OK h_s = 119.92 km, λ = 0.00015 1/m
    """

    params: Params
    sub_altitude: Any
    density: Any
    residual: Any
    status: Any
    valid: Any


_MAX_ITER = 100
# Convergence is on the Newton step |F/F'| (m), i.e. on the altitude itself.
_HTOL_JAX = 1e-8  # m: F is a difference of ~2e5-m numbers, resolved to ~4e-11 m in f64
# pymsis rounds altitudes to float32 (8 mm at 64-128 km, 6 cm at 512-1024 km) and
# NRLMSIS computes in single precision, so F(h) is a fine staircase: its root is known to
# a float32 ulp of the altitude; 10 cm is the acceptance.
_HTOL_HOST = 0.1


def _groups(s: System, density: jax.Array, lam: jax.Array) -> Params:
    """The Note's parameter groups of a broadcast System at density ρ and gradient λ."""
    return Params(
        lam=lam, ea_m=s.ea / s.mass, rho_cds_m=density * s.cd * s.area / s.mass,
        radius=s.radius, omega=s.omega, omega_earth=s.omega_earth, l0=s.l0,
    )


def _residual(s: System, h: jax.Array, density: jax.Array, lam: jax.Array):
    """F(h) = h - h_main - X_s(ρ(h)) and its slope F'(h) = 1 + (∂X_s/∂ρ) λ ρ, with X_s and
    its derivative from the core steady state (Eqs. (12), (13), (25)); NaN where the
    drag at h is too strong for a steady state."""
    p = _groups(s, density, jnp.zeros_like(density))

    def offset(rho_cds_m):
        return equilibrium(p.replace(rho_cds_m=rho_cds_m)).X

    x_s, dx = jax.jvp(offset, (p.rho_cds_m,), (jnp.ones_like(density),))
    f = h - (s.radius - s.earth_radius) - x_s
    slope = 1.0 + dx * p.rho_cds_m * lam
    return f, slope


def _converged(f, slope, htol):
    return jnp.isfinite(slope) & (slope > 0) & (jnp.abs(f) <= htol * slope)


def _newton_step(h, lo, hi, f, slope, htol):
    """One bracketed Newton step on the increasing F: shrink the bracket with the sign
    of F (NaN F -- no steady state at h, drag too strong -- means the root is higher),
    take the Newton step if it stays inside, else bisect.  Done once the Newton step
    |F/F'| is below ``htol`` (m)."""
    done = _converged(f, slope, htol)
    low_side = ~jnp.isfinite(f) | (f < 0)
    lo = jnp.where(low_side & ~done, h, lo)
    hi = jnp.where(~low_side & ~done, h, hi)
    good = jnp.isfinite(f) & jnp.isfinite(slope) & (slope > 0)
    cand = h - jnp.where(good, f, 0.0) / jnp.where(good, slope, 1.0)
    inside = good & (cand > lo) & (cand < hi)
    h_new = jnp.where(done, h, jnp.where(inside, cand, 0.5 * (lo + hi)))
    return h_new, lo, hi, done


@jax.jit
def _host_step(s, h, lo, hi, density, lam, active):
    f, slope = _residual(s, h, density, lam)
    h_new, lo_new, hi_new, done = _newton_step(h, lo, hi, f, slope, _HTOL_HOST)
    keep = ~active
    return (jnp.where(keep, h, h_new), jnp.where(keep, lo, lo_new),
            jnp.where(keep, hi, hi_new), done | keep, f, slope)


def _bracket(s: System, atmosphere: Atmosphere):
    """Lowest possible subsatellite altitude h_main - l_s (X_s >= -l_s) and h_main,
    clipped to the model's range, and l_s (NaN where no steady state exists at all)."""
    return _bracket_range(s, atmosphere.altitude_range)


def _bracket_range(s: System, altitude_range: tuple[float, float]):
    zero = jnp.zeros_like(s.radius)
    l_s = equilibrium(_groups(s, zero, zero)).l
    h_main = s.radius - s.earth_radius
    lo_atm, hi_atm = altitude_range
    lo = jnp.maximum(h_main - l_s, lo_atm)
    hi = jnp.minimum(h_main, hi_atm)
    return lo, hi, l_s


def _classify(s, atm_ok, l_s, lo, hi, f_lo, f_hi, h, f, slope, htol, valid_params):
    """Status codes, in order of precedence."""
    lo_atm_clip = lo > (s.radius - s.earth_radius) - l_s
    hi_atm_clip = hi < (s.radius - s.earth_radius)
    status = jnp.full(s.shape, int(Status.OK), dtype=jnp.int32)

    def put(cond, code):
        return jnp.where((status == Status.OK) & cond, jnp.int32(code), status)

    status = put(~(s.inputs_valid() & atm_ok), Status.BAD_INPUT)
    status = put(~jnp.isfinite(l_s), Status.NO_STEADY_STATE)
    status = put(lo > hi, Status.ABOVE_ATMOSPHERE)
    status = put(~hi_atm_clip & ~jnp.isfinite(f_hi), Status.NO_STEADY_STATE)
    status = put(hi_atm_clip & ~(f_hi > 0), Status.ABOVE_ATMOSPHERE)
    status = put(lo_atm_clip & (f_lo > 0), Status.BELOW_ATMOSPHERE)
    status = put(~_converged(f, slope, htol), Status.NOT_CONVERGED)
    status = put(~(h >= s.min_altitude), Status.BELOW_MIN_ALTITUDE)
    status = put(~valid_params, Status.NO_STEADY_STATE)
    return status


def _finish(s, h, density, lam, f, status) -> OperatingPoint:
    ok = status == Status.OK
    p = _groups(s, density, lam)
    p = Params(*(jnp.where(ok, v, jnp.nan) for v in p.tree_flatten()[0]))
    nan = jnp.nan
    return OperatingPoint(
        params=p, sub_altitude=jnp.where(ok, h, nan), density=jnp.where(ok, density, nan),
        residual=jnp.where(ok, f, nan), status=status, valid=ok,
    )


def _operating_point_jax(system: System, atmosphere: Atmosphere) -> OperatingPoint:
    shape = tuple(np.broadcast_shapes(system.shape, atmosphere.shape))
    s = jax.tree.map(lambda v: jnp.broadcast_to(v, shape), system.broadcast())
    lo, hi, l_s = _bracket(s, atmosphere)
    atm_ok = atmosphere.inputs_valid()
    # Masked points iterate on a harmless bracket so that no NaN enters the loop.
    usable = jnp.isfinite(lo) & jnp.isfinite(hi) & (lo <= hi) & atm_ok
    lo_safe = jnp.where(usable, lo, 1.0e5)
    hi_safe = jnp.where(usable, hi, 2.0e5)

    def residual_at(h):
        smp = atmosphere.sample(h)
        return _residual(s, h, smp.density, smp.lam)

    def f_of(h):
        return residual_at(h)[0]

    def solve(_f, h0):
        def cond(state):
            it, _, _, _, done = state
            return (it < _MAX_ITER) & ~jnp.all(done)

        def body(state):
            it, h, a, b, done = state
            f, slope = residual_at(h)
            h_new, a, b, now = _newton_step(h, a, b, f, slope, _HTOL_JAX)
            return it + 1, h_new, a, b, done | now | (b - a <= 1e-9 * jnp.abs(b))

        init = (jnp.int32(0), h0, lo_safe, hi_safe, ~usable)
        return jax.lax.while_loop(cond, body, init)[1]

    def tangent_solve(g, y):
        slope = g(jnp.ones_like(y))
        return y / jnp.where(slope != 0, slope, 1.0)

    h = jax.lax.custom_root(f_of, jax.lax.stop_gradient(lo_safe), solve, tangent_solve)
    smp = atmosphere.sample(h)
    f, slope = _residual(s, h, smp.density, smp.lam)
    f_lo = residual_at(lo_safe)[0]
    f_hi = residual_at(hi_safe)[0]
    valid_params = equilibrium(_groups(s, smp.density, smp.lam)).valid & smp.valid
    status = _classify(s, atm_ok, l_s, lo, hi, f_lo, f_hi, h, f, slope, _HTOL_JAX,
                       valid_params)
    return _finish(s, h, smp.density, smp.lam, f, status)


_operating_point_jit = jax.jit(_operating_point_jax)


def _operating_point_host(system: System, atmosphere: Atmosphere) -> OperatingPoint:
    shape = tuple(np.broadcast_shapes(system.shape, atmosphere.shape))
    size = math.prod(shape)
    # Work on flat arrays, padded (with copies of the first point) to a power of two so
    # that the jitted steps compile for a few sizes only; trim and reshape at the end.
    n = pad_size(size)

    def flat(v):
        v = np.broadcast_to(np.asarray(v, dtype=np.float64), shape).reshape(size)
        return np.concatenate([v, np.repeat(v[:1], n - size)])

    s = jax.tree.map(lambda v: jnp.asarray(flat(v)), system.broadcast())
    atm = jax.tree.map(flat, atmosphere)
    lo0, hi0, l_s = (np.asarray(v) for v in _bracket_jit(s, atmosphere.altitude_range))
    atm_ok = flat(atmosphere.inputs_valid()).astype(bool)
    usable = np.isfinite(lo0) & np.isfinite(hi0) & (lo0 <= hi0) & atm_ok
    lo = np.where(usable, lo0, 1.0e5)
    hi = np.where(usable, hi0, 2.0e5)

    def sample_at(h, mask):
        """Sample only where mask is True (the NRLMSIS calls are the cost)."""
        density = np.full(n, np.nan)
        lam = np.full(n, np.nan)
        idx = np.flatnonzero(mask)
        if idx.size:
            smp = jax.tree.map(lambda v: v[idx], atm).sample(h[idx])
            density[idx] = smp.density
            lam[idx] = smp.lam
        return density, lam

    f_ends = []
    for end in (lo, hi):
        d, lm = sample_at(end, usable)
        f_ends.append(_residual_jit(s, jnp.asarray(end), jnp.asarray(d), jnp.asarray(lm)))
    h = lo.copy()
    active = usable.copy()
    density, lam, f, slope = (np.full(n, np.nan) for _ in range(4))
    for _ in range(_MAX_ITER):
        if not active.any():
            break
        d, lm = sample_at(h, active)
        density = np.where(active, d, density)
        lam = np.where(active, lm, lam)
        out = _host_step(s, jnp.asarray(h), jnp.asarray(lo), jnp.asarray(hi),
                         jnp.asarray(density), jnp.asarray(lam), jnp.asarray(active))
        h_new, lo, hi, done, f_now, slope_now = (np.asarray(v) for v in out)
        f = np.where(active, f_now, f)
        slope = np.where(active, slope_now, slope)
        h = np.where(active, h_new, h)
        active = active & ~done & ~(hi - lo <= 1e-9 * np.abs(hi))
    # A point that stopped with |F| <= tol kept h, density and lam of that iterate; one
    # whose bracket collapsed without reaching the tolerance ends as NOT_CONVERGED.
    op = _host_finish(s, atm_ok, l_s, lo0, hi0, f_ends[0], f_ends[1], h, f, slope,
                      density, lam)
    return jax.tree.map(lambda v: np.asarray(v)[:size].reshape(shape), op)


def pad_size(n: int) -> int:
    """The padded length of a flat batch of n points: a power of two, at least 8."""
    return max(8, 1 << max(0, n - 1).bit_length())


@jax.jit
def _host_finish(s, atm_ok, l_s, lo0, hi0, f_lo, f_hi, h, f, slope, density, lam):
    valid_params = (equilibrium(_groups(s, density, lam)).valid
                    & jnp.isfinite(density) & jnp.isfinite(lam))
    status = _classify(s, atm_ok, l_s, lo0, hi0, f_lo, f_hi, h, f, slope, _HTOL_HOST,
                       valid_params)
    return _finish(s, h, density, lam, f, status)


@functools.partial(jax.jit, static_argnums=1)
def _bracket_jit(s, altitude_range):
    return _bracket_range(s, altitude_range)


@jax.jit
def _residual_jit(s, h, density, lam):
    return _residual(s, h, density, lam)[0]


def operating_point(system: System, atmosphere: Atmosphere) -> OperatingPoint:
    """The subsatellite's steady state in an atmosphere, and the Note's groups there.

    Solves h_s = h_main + X_s(ρ(h_s)) (see the module docstring for the method and why
    the root is unique), then evaluates ρ_s and λ = -d ln ρ/dh at h_s.

    Args:
        system: :class:`System` (fields broadcast together).
        atmosphere: an atmosphere model (:class:`~tetherjax.ExponentialAtmosphere`,
            pure JAX: this function is then jit-compiled, vmappable and differentiable by
            the implicit function theorem; or :class:`~tetherjax.MSISAtmosphere`, run on
            the host).  Its array fields broadcast against the System's.

    Returns:
        :class:`OperatingPoint`; per-point failures carry NaN and a :class:`Status` code,
        never an exception.

    Examples:
        >>> import tetherjax as tj
        >>> op = tj.operating_point(tj.System.note(), tj.ExponentialAtmosphere.note())
        >>> print(tj.Status(int(op.status)).name, f"h_s = {float(op.sub_altitude) / 1e3:.2f} km, "
        ...       f"λ = {float(op.params.lam):.3g} 1/m")
        OK h_s = 119.92 km, λ = 0.00015 1/m
    """
    if atmosphere.traceable:
        return _operating_point_jit(system, atmosphere)
    return _operating_point_host(system, atmosphere)


def params_from_system(system: System, atmosphere: Atmosphere) -> Params:
    """The Note's :class:`~tetherjax.Params` for a System in an atmosphere (see
    :func:`operating_point`).

    A scalar system (every input a Python number) in a scalar atmosphere is the scalar
    front end: a point without a valid steady state raises :class:`ParameterError`
    explaining why (e.g. the subsatellite would sit below ``min_altitude``), and the
    result is a validated Params of Python floats.  Otherwise the result has array fields
    with NaN where :func:`operating_point` reports a failure.

    Args:
        system: :class:`System` (fields broadcast together).
        atmosphere: an atmosphere model.

    Returns:
        :class:`Params` at the operating point (NaN where it has none, see
            :func:`operating_point`).

    Examples:
        >>> import tetherjax as tj
        >>> p = tj.params_from_system(tj.System.note(), tj.ExponentialAtmosphere.note())
        >>> print(f"EA/m = {float(p.ea_m):g} N/kg, stable: {bool(tj.is_stable(p))}")
        EA/m = 20 N/kg, stable: False
    """
    op = operating_point(system, atmosphere)
    if not _is_scalar_front_end(system, atmosphere):
        return op.params
    if not bool(op.valid):
        raise ParameterError(explain(system, atmosphere, op))
    return Params(**{f: float(getattr(op.params, f)) for f in PARAM_FIELDS})


def _is_scalar_front_end(system: System, atmosphere: Atmosphere) -> bool:
    leaves = jax.tree.leaves(system) + jax.tree.leaves(atmosphere)
    return all(_is_number(v) for v in leaves)


def explain(system: System, atmosphere: Atmosphere, op: OperatingPoint) -> str:
    """A one-line reason for a failed scalar operating point."""
    code = int(op.status)
    s = system.broadcast()
    h_main = float(s.radius - s.earth_radius)
    lo_atm, hi_atm = atmosphere.altitude_range
    where = f"main satellite at {h_main / 1e3:.6g} km"
    if code == Status.NO_STEADY_STATE:
        try:
            Params(lam=0.0, ea_m=float(s.ea / s.mass), rho_cds_m=0.0, radius=float(s.radius),
                   omega=float(s.omega), omega_earth=float(s.omega_earth), l0=float(s.l0))
        except ParameterError as exc:
            return f"no steady state ({where}): {exc}"
        return (f"no steady state ({where}): the drag is too strong at every altitude the "
                "subsatellite could hang at -- the trailing offset |Z_s| would exceed the "
                "tether length l_s (Eqs. (13), (25)); raise the orbit, or lower C_D S/m")
    if code == Status.BELOW_ATMOSPHERE:
        return (f"the subsatellite would hang below {lo_atm / 1e3:g} km, the lowest altitude "
                f"of the atmosphere model ({where})")
    if code == Status.ABOVE_ATMOSPHERE:
        return (f"the subsatellite would hang above {hi_atm / 1e3:g} km, the highest altitude "
                f"of the atmosphere model ({where}); the model's range is "
                f"[{lo_atm / 1e3:g}, {hi_atm / 1e3:g}] km")
    if code == Status.BELOW_MIN_ALTITUDE:
        h_s = _unmasked_altitude(system, atmosphere)
        return (f"the subsatellite would hang at {h_s / 1e3:.4g} km ({where}), below "
                f"min_altitude = {float(s.min_altitude) / 1e3:g} km; raise the orbit, "
                "shorten the tether, or lower min_altitude")
    if code == Status.NOT_CONVERGED:
        return f"the subsatellite-altitude iteration did not converge ({where})"
    if code == Status.BAD_INPUT:
        return ("a System or atmosphere input is non-physical (NaN, infinite or out of "
                f"range; {where})")
    return STATUS_MEANING.get(code, "unknown failure")


def _unmasked_altitude(system: System, atmosphere: Atmosphere) -> float:
    relaxed = system.replace(min_altitude=0.0)
    return float(operating_point(relaxed, atmosphere).sub_altitude)


