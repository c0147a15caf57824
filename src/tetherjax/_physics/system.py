"""Physical front end: real hardware, a real orbit and an atmosphere model in, the Note's
parameter groups (:class:`~tetherjax.Params`) out.

A :class:`System` holds the physical inputs in SI units: the main satellite's orbit
radius R (or altitude), the subsatellite's mass m, drag coefficient C_D and drag area S
(or the subsatellite's projected area plus a tether diameter times the lumped tether
drag length, as the Note lumps "the lowest portion" of the tether's drag into the
subsatellite: 10 m² = 2 m² + 1.2 mm × 6.67 km), the tether's unstretched length l0 and
axial stiffness EA (or its diameter and Young's modulus), and the Earth's constants.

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

import dataclasses
import enum
import functools
import math
from typing import Any, Callable, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .atmosphere import Atmosphere
from .._equilibrium.steady_state import equilibrium
from .._model.params import FIELDS as PARAM_FIELDS
from .._model.params import ParameterError, Params
from .._stability.routh_hurwitz import is_stable

MU_EARTH = 3.986004418e14
"""Earth's gravitational parameter GM (m³/s²), WGS84 / EGM96."""
EARTH_EQUATORIAL_RADIUS = 6378137.0
"""Earth's equatorial radius (m), WGS84."""
EARTH_ROTATION_RATE = 7.2921159e-5
"""Earth's rotation rate (rad/s), sidereal."""
DEFAULT_MIN_ALTITUDE = 80e3
"""Lowest subsatellite altitude (m) accepted by default: about the mesopause.  Below
~80 km a subsatellite's drag heating and deceleration end any tethered mission within
minutes, and the Note's picture (free-molecular drag ∝ ρ v², a massless tether whose drag
is lumped at the end) no longer describes it."""

_E_NOTE = 1.0e4 / (math.pi * (0.6e-3) ** 2)
NOTE_HARDWARE: dict[str, float] = {
    "radius": 6.6e6,
    "mass": 500.0,
    "cd": 2.2,
    "body_area": 2.0,
    "tether_diameter": 1.2e-3,
    "drag_length": 8.0 / 1.2e-3,
    "l0": 1.0e5,
    "youngs_modulus": _E_NOTE,
}
"""The hardware behind the Note's numeric example: m = 500 kg, C_D = 2.2, S = 2 m² of
subsatellite + 8 m² of 1.2-mm tether (a lumped drag length of 6.667 km), l0 = 100 km,
EA = 20 N/kg × 500 kg = 1e4 N, i.e. E = 8.84 GPa for a 1.2-mm tether, R = 6.6e6 m."""

INPUTS: dict[str, tuple[str, str, float, bool]] = {
    # name: (unit, meaning, lower bound, lower bound allowed)
    "altitude": ("m", "main-satellite altitude above the equatorial radius", 0.0, False),
    "radius": ("m", "main-satellite orbit radius R", 0.0, False),
    "mass": ("kg", "subsatellite mass m", 0.0, False),
    "cd": ("1", "drag coefficient C_D", 0.0, False),
    "area": ("m²", "total equivalent drag area S", 0.0, True),
    "body_area": ("m²", "subsatellite projected area", 0.0, True),
    "tether_diameter": ("m", "tether diameter", 0.0, False),
    "drag_length": ("m", "lumped tether drag length", 0.0, True),
    "l0": ("m", "unstretched tether length l0", 0.0, False),
    "ea": ("N", "tether axial stiffness EA", 0.0, False),
    "youngs_modulus": ("Pa", "tether Young's modulus E", 0.0, False),
    "omega": ("1/s", "orbital rate ω", 0.0, False),
    "omega_earth": ("1/s", "Earth's rotation rate Ω", -math.inf, False),
    "mu": ("m³/s²", "Earth's gravitational parameter μ", 0.0, False),
    "earth_radius": ("m", "Earth's equatorial radius R_E", 0.0, False),
    "min_altitude": ("m", "lowest accepted subsatellite altitude", 0.0, True),
}
"""Every physical input of :class:`System`: unit, meaning, and its lower bound."""

SYSTEM_FIELDS: tuple[str, ...] = (
    "radius", "mass", "cd", "area", "l0", "ea", "omega", "omega_earth", "mu",
    "earth_radius", "min_altitude",
)
"""The stored (resolved) fields of :class:`System`, in order; ``omega`` None means
Kepler's law, ω = sqrt(μ/R³)."""


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_input(name: str, value: float, low: float | None = None) -> None:
    unit, meaning, lo, inclusive = INPUTS[name]
    lo = lo if low is None else low
    ok = math.isfinite(value) and (value >= lo if inclusive else value > lo)
    if not ok:
        left = "[" if inclusive else "("
        raise ParameterError(
            f"{name} = {value!r} {unit} ({meaning}) is outside the allowed range "
            f"{left}{lo:g}, inf) {unit}"
        )


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True, init=False)
class System:
    """Physical inputs of a tethered subsatellite, in SI units (a JAX pytree).

    Give the orbit as ``altitude`` (m above the equatorial radius) or ``radius``; the
    drag area as ``area`` (total S) or as ``body_area`` + ``tether_diameter`` ×
    ``drag_length`` (the tether drag lumped at the subsatellite, as in the Note); the
    tether stiffness as ``ea`` or as ``youngs_modulus`` × π ``tether_diameter``²/4.
    ``omega`` defaults to Kepler's law, ω = sqrt(μ/R³).  Any input may be an array; they
    broadcast together.  Python-number inputs are checked at once (ParameterError naming
    the input, its value and the allowed range); array inputs give NaN and a False
    ``valid`` flag downstream instead.  :meth:`note` gives the Note's hardware.

    Stored fields (resolved): radius, mass, cd, area, l0, ea, omega (None: Kepler),
    omega_earth, mu, earth_radius, min_altitude.
    """

    radius: Any
    mass: Any
    cd: Any
    area: Any
    l0: Any
    ea: Any
    omega: Any
    omega_earth: Any
    mu: Any
    earth_radius: Any
    min_altitude: Any

    fields: ClassVar[tuple[str, ...]] = SYSTEM_FIELDS

    def __init__(
        self,
        altitude: Any = None,
        *,
        radius: Any = None,
        mass: Any,
        cd: Any = 2.2,
        area: Any = None,
        body_area: Any = None,
        tether_diameter: Any = None,
        drag_length: Any = None,
        l0: Any,
        ea: Any = None,
        youngs_modulus: Any = None,
        omega: Any = None,
        omega_earth: Any = EARTH_ROTATION_RATE,
        mu: Any = MU_EARTH,
        earth_radius: Any = EARTH_EQUATORIAL_RADIUS,
        min_altitude: Any = DEFAULT_MIN_ALTITUDE,
    ) -> None:
        given = {k: v for k, v in dict(
            altitude=altitude, radius=radius, mass=mass, cd=cd, area=area,
            body_area=body_area, tether_diameter=tether_diameter, drag_length=drag_length,
            l0=l0, ea=ea, youngs_modulus=youngs_modulus, omega=omega,
            omega_earth=omega_earth, mu=mu, earth_radius=earth_radius,
            min_altitude=min_altitude).items() if v is not None}
        _check_choices(given)
        scalar = all(_is_number(v) for v in given.values())
        if scalar:
            for name, value in given.items():
                low = None
                if name == "radius":
                    low = float(given["earth_radius"])
                _check_input(name, float(value), low)
        resolved = _resolve(given, scalar)
        for name in SYSTEM_FIELDS:
            object.__setattr__(self, name, resolved[name])

    # -- pytree protocol: unflattening never re-validates (tracers, gradients, ...). --
    def tree_flatten(self):
        return tuple(getattr(self, f) for f in SYSTEM_FIELDS), None

    @classmethod
    def tree_unflatten(cls, aux, children):
        obj = object.__new__(cls)
        for name, value in zip(SYSTEM_FIELDS, children):
            object.__setattr__(obj, name, value)
        return obj

    @classmethod
    def note(cls, **overrides: Any) -> "System":
        """The Note's hardware (:data:`NOTE_HARDWARE`, standard Earth constants, ω from
        Kepler's law) with any input replaced by keyword.  Giving ``altitude`` drops the
        Note's radius, ``area`` drops its body area and drag length, ``ea`` its Young's
        modulus (and both together its tether diameter)."""
        unknown = set(overrides) - set(INPUTS)
        if unknown:
            raise TypeError(f"unknown System input(s) {sorted(unknown)}; inputs are "
                            f"{', '.join(INPUTS)}")
        kw: dict[str, Any] = dict(NOTE_HARDWARE)
        if "altitude" in overrides:
            kw.pop("radius")
        if "area" in overrides:
            kw.pop("body_area")
            kw.pop("drag_length")
        if "ea" in overrides:
            kw.pop("youngs_modulus")
            if "area" in overrides:
                kw.pop("tether_diameter")
        kw.update(overrides)
        return cls(**kw)

    def replace(self, **changes: Any) -> "System":
        """A copy with some stored fields replaced (no re-validation)."""
        unknown = set(changes) - set(SYSTEM_FIELDS)
        if unknown:
            raise TypeError(f"unknown System field(s) {sorted(unknown)}; fields are "
                            f"{SYSTEM_FIELDS}")
        values = {f: getattr(self, f) for f in SYSTEM_FIELDS}
        values.update(changes)
        return self.tree_unflatten(None, tuple(values[f] for f in SYSTEM_FIELDS))

    @property
    def altitude(self) -> Any:
        """Main-satellite altitude R - R_E (m)."""
        return self.radius - self.earth_radius

    @property
    def orbital_rate(self) -> Any:
        """ω (1/s): as given, else Kepler's law sqrt(μ/R³)."""
        if self.omega is None:
            if all(_is_number(v) for v in (self.mu, self.radius)):
                return math.sqrt(self.mu / self.radius**3)
            mu = jnp.asarray(self.mu, jnp.float64)
            return jnp.sqrt(mu / jnp.asarray(self.radius, jnp.float64) ** 3)
        return self.omega

    @property
    def ea_m(self) -> Any:
        """EA/m (N/kg)."""
        return self.ea / self.mass

    @property
    def cds_m(self) -> Any:
        """C_D S/m (m²/kg): multiply by a density to get the Note's ρ C_D S/m."""
        return self.cd * self.area / self.mass

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(np.broadcast_shapes(
            *(jnp.shape(v) for v in self.tree_flatten()[0] if v is not None)))

    def broadcast(self) -> "System":
        """All fields as float64 arrays of the common shape, ω resolved."""
        values = [self.orbital_rate if f == "omega" else getattr(self, f) for f in SYSTEM_FIELDS]
        arrays = jnp.broadcast_arrays(*(jnp.asarray(v, dtype=jnp.float64) for v in values))
        return self.tree_unflatten(None, tuple(arrays))

    def describe(self) -> dict[str, float]:
        """The scalar fields as attributes for a dataset."""
        out = {}
        for name in SYSTEM_FIELDS:
            value = self.orbital_rate if name == "omega" else getattr(self, name)
            if np.ndim(value) == 0 and not isinstance(value, jax.core.Tracer):
                out[name] = float(value)
        return out

    def operating_point(self, atmosphere: Atmosphere) -> "OperatingPoint":
        """See :func:`operating_point`."""
        return operating_point(self, atmosphere)

    def to_params(self, atmosphere: Atmosphere) -> Params:
        """See :func:`params_from_system`."""
        return params_from_system(self, atmosphere)


def _check_choices(given: dict[str, Any]) -> None:
    pairs = (
        (("altitude",), ("radius",), "the orbit as altitude or radius"),
        (("area",), ("body_area", "drag_length"),
         "the drag area as area, or as body_area + tether_diameter × drag_length"),
        (("ea",), ("youngs_modulus",), "the stiffness as ea, or as youngs_modulus and "
         "tether_diameter"),
    )
    for one, other, what in pairs:
        a = [k for k in one if k in given]
        b = [k for k in other if k in given]
        if a and b:
            raise ParameterError(f"give {what}, not both ({', '.join(a + b)} were given)")
    if "altitude" not in given and "radius" not in given:
        raise ParameterError("give the orbit: altitude (m above the equatorial radius) or "
                             "radius (m)")
    if "area" not in given:
        if "body_area" not in given and "drag_length" not in given:
            raise ParameterError("give the drag area: area (m²), or body_area (m²) and/or "
                                 "tether_diameter (m) with drag_length (m)")
        if "drag_length" in given and "tether_diameter" not in given:
            raise ParameterError("drag_length needs tether_diameter (tether drag area = "
                                 "tether_diameter × drag_length)")
    if "ea" not in given:
        if "youngs_modulus" not in given or "tether_diameter" not in given:
            raise ParameterError("give the tether stiffness: ea (N), or youngs_modulus (Pa) "
                                 "with tether_diameter (m)")


def _resolve(given: dict[str, Any], scalar: bool) -> dict[str, Any]:
    """Resolve the alternative inputs into the stored fields.  Array inputs are checked
    pointwise here: a component out of range makes the field it feeds NaN."""
    if scalar:
        g = {k: float(v) for k, v in given.items()}
        where = lambda ok, value: value  # noqa: E731  (validated already)
    else:
        g = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in given.items()}

        def where(ok, value):
            return jnp.where(ok, value, jnp.nan)

    def positive(name, inclusive=False):
        v = g[name]
        return (v >= 0) if inclusive else (v > 0)

    earth_radius = g["earth_radius"]
    if "radius" in g:
        radius = g["radius"]
    else:
        radius = where(positive("altitude"), earth_radius + g["altitude"])
    if "area" in g:
        area = g["area"]
    else:
        area = g.get("body_area", 0.0)
        ok = True if "body_area" not in g else positive("body_area", True)
        if "drag_length" in g:
            area = area + g["tether_diameter"] * g["drag_length"]
            ok = ok & positive("drag_length", True) & positive("tether_diameter")
        area = where(ok, area)
    if "ea" in g:
        ea = g["ea"]
    else:
        ea = where(positive("youngs_modulus") & positive("tether_diameter"),
                   g["youngs_modulus"] * math.pi * g["tether_diameter"] ** 2 / 4.0)
    return {
        "radius": radius, "mass": g["mass"], "cd": g["cd"], "area": area, "l0": g["l0"],
        "ea": ea, "omega": g.get("omega"), "omega_earth": g["omega_earth"], "mu": g["mu"],
        "earth_radius": earth_radius, "min_altitude": g["min_altitude"],
    }


def system_inputs_valid(system: System) -> jax.Array:
    """Pointwise: every stored field finite and in range (R > R_E, m, C_D, l0, EA, ω,
    μ, R_E > 0; S, min_altitude >= 0)."""
    s = system.broadcast()
    ok = jnp.ones(s.shape, dtype=bool)
    for value in s.tree_flatten()[0]:
        ok = ok & jnp.isfinite(value)
    return (ok & (s.radius > s.earth_radius) & (s.mass > 0) & (s.cd > 0) & (s.area >= 0)
            & (s.l0 > 0) & (s.ea > 0) & (s.omega > 0) & (s.mu > 0) & (s.earth_radius > 0)
            & (s.min_altitude >= 0))


# --- the Note's groups and the subsatellite's altitude ----------------------------------


class Status(enum.IntEnum):
    """Outcome of :func:`operating_point` at each point."""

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

    status = put(~(system_inputs_valid(s) & atm_ok), Status.BAD_INPUT)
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


# --- the critical value of one physical input ------------------------------------------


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
