"""Physical front end: real hardware, a real orbit and an atmosphere model in, the Note's
parameter groups (:class:`~tetherjax.Params`) out.

A :class:`System` holds the physical inputs in SI units: the main satellite's orbit
radius R (or altitude), the subsatellite's mass m, drag coefficient C_D and drag area S
(or the subsatellite's projected area plus a tether diameter times the lumped tether
drag length, as the Note lumps "the lowest portion" of the tether's drag into the
subsatellite: 10 m² = 2 m² + 1.2 mm × 6.67 km), the tether's unstretched length l0 and
axial stiffness EA (or its diameter and Young's modulus), and the Earth's constants.

:mod:`tetherjax._physics.operating_point` turns a System and an atmosphere into the
Note's groups at the subsatellite's own altitude.
"""
from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .._model.params import ParameterError, Params

if TYPE_CHECKING:  # pragma: no cover
    from .atmosphere import Atmosphere
    from .operating_point import OperatingPoint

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

    Raises:
        ParameterError: a Python-number input outside its range, naming it.

    Examples:
        >>> import tetherjax as tj
        >>> system = tj.System.note()                                # the Note's hardware, R = 6.6e6 m
        >>> print(system.mass, system.l0, system.ea)
        500.0 100000.0 10000.0
        >>> print(tj.System(altitude=220e3, mass=500.0, l0=1e5, ea=1e4, area=10.0).radius)
        6598137.0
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

    def inputs_valid(self) -> jax.Array:
        """See :func:`system_inputs_valid`."""
        return system_inputs_valid(self)

    def operating_point(self, atmosphere: Atmosphere) -> "OperatingPoint":
        """See :func:`tetherjax.operating_point`."""
        from .operating_point import operating_point

        return operating_point(self, atmosphere)

    def to_params(self, atmosphere: Atmosphere) -> Params:
        """See :func:`tetherjax.params_from_system`."""
        from .operating_point import params_from_system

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
            area = drag_area(area, g["tether_diameter"], g["drag_length"])
            ok = ok & positive("drag_length", True) & positive("tether_diameter")
        area = where(ok, area)
    if "ea" in g:
        ea = g["ea"]
    else:
        ea = where(positive("youngs_modulus") & positive("tether_diameter"),
                   tether_stiffness(g["youngs_modulus"], g["tether_diameter"]))
    return {
        "radius": radius, "mass": g["mass"], "cd": g["cd"], "area": area, "l0": g["l0"],
        "ea": ea, "omega": g.get("omega"), "omega_earth": g["omega_earth"], "mu": g["mu"],
        "earth_radius": earth_radius, "min_altitude": g["min_altitude"],
    }


def tether_stiffness(youngs_modulus: Any, tether_diameter: Any) -> Any:
    """Axial stiffness EA = E π d²/4 (N) of a solid round tether of Young's modulus E
    (Pa) and diameter d (m)."""
    return youngs_modulus * math.pi * tether_diameter ** 2 / 4.0


def drag_area(body_area: Any, tether_diameter: Any, drag_length: Any) -> Any:
    """Equivalent drag area S = body_area + d × drag_length (m²): the subsatellite's
    projected area plus the tether's drag lumped at the subsatellite, as the Note does
    (10 m² = 2 m² + 1.2 mm × 6.67 km)."""
    return body_area + tether_diameter * drag_length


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

