"""Atmosphere models: the density ρ and its local gradient λ = -d ln ρ / dh at an altitude.

The Note needs two numbers from the atmosphere, both at the subsatellite's steady-state
altitude: the density ρ_s (through ρ_s C_D S/m, Eqs. (11), (25)) and the local
logarithmic gradient λ of Eq. (18), ρ = ρ_s exp(-λ (X - X_s)), i.e. λ = -d ln ρ / dh.
Every model here answers both through one small interface, :meth:`sample`, which
returns an :class:`AtmosphereSample` (density, λ, valid) for an array of altitudes:

* :class:`ExponentialAtmosphere` -- ρ = ρ0 exp(-(h - h0)/H), the Note's Eq. (18) as a
  model; pure JAX (``jit``, ``vmap``, ``grad``), λ = 1/H exactly.
* :class:`~tetherjax._physics.msis.MSISAtmosphere` -- NRLMSIS 2.1 through ``pymsis`` on
  the host (:mod:`tetherjax._physics.msis`), and its traceable table
  (:mod:`tetherjax._physics.table`).

Altitudes are geodetic, in metres above the WGS84 ellipsoid; on the equator (the Note's
orbit has zero inclination) that is the distance from the Earth's centre minus the
equatorial radius 6378137 m.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from .._model.params import ParameterError

MSIS_ALTITUDE_RANGE: tuple[float, float] = (0.0, 1.0e6)
"""Altitudes (m) at which :class:`MSISAtmosphere` answers: 0 to 1000 km.  NRLMSIS 2.1
covers the ground to the exosphere; above ~1000 km hydrogen and helium dominate and drag
is negligible for this problem, and below 0 km pymsis returns a zero density."""

SOLAR_ACTIVITY: dict[str, dict[str, float]] = {
    "solar-min": {"f107": 65.0, "f107a": 65.0, "ap": 0.0},
    "moderate": {"f107": 140.0, "f107a": 140.0, "ap": 15.0},
    "solar-max": {"f107": 250.0, "f107a": 250.0, "ap": 45.0},
}
"""Named solar/geomagnetic activity levels (daily F10.7 and its 81-day mean in sfu,
daily Ap): the low, moderate and high long-term levels of ECSS-E-ST-10-04C (the
European space-environment standard, which ISO 14222 follows), the levels its tables of
thermospheric density are given for."""

DEFAULT_DATE = "2000-03-20T12:00:00"
"""Default epoch for NRLMSIS (UTC): the March 2000 equinox at noon UT, so that at the
default longitude 0 the subsatellite sees local noon."""


class AtmosphereSample(NamedTuple):
    """The atmosphere at a set of altitudes.

    Attributes:
        density: mass density ρ (kg/m³).
        lam: local density gradient λ = -d ln ρ / dh (1/m), the λ of Eq. (18).
        valid: True where the altitude is inside the model's range and every input of
            the model is physical; density and lam are NaN elsewhere.

    Examples:
        >>> import tetherjax as tj
        >>> atm = tj.ExponentialAtmosphere.note()                    # the Note's λ = 1.5e-4 1/m
        >>> s = atm.sample(120e3)
        >>> print(f"{float(s.lam):.4g} 1/m", bool(s.valid))
        0.00015 1/m True
    """

    density: Any
    lam: Any
    valid: Any


class Atmosphere(Protocol):
    """What tetherjax asks of an atmosphere model.

    ``traceable`` is True for models written in JAX (their :meth:`sample` works under
    ``jit``/``vmap``/``grad``), False for host models (numpy in, numpy out).
    ``altitude_range`` is the closed interval (m) where :meth:`sample` answers.

    Examples:
        >>> import tetherjax as tj
        >>> atm = tj.ExponentialAtmosphere.note()                    # one model that has what tj.Atmosphere asks
        >>> atm.traceable, atm.altitude_range, tj.MSISAtmosphere().traceable
        (True, (0.0, inf), False)
    """

    traceable: ClassVar[bool]
    altitude_range: tuple[float, float]

    @property
    def shape(self) -> tuple[int, ...]: ...

    def inputs_valid(self) -> Any: ...

    def sample(self, altitude: Any) -> AtmosphereSample: ...

    def describe(self) -> dict[str, Any]: ...


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check(name: str, value: Any, ok: bool, allowed: str, unit: str) -> None:
    if not ok:
        raise ParameterError(f"{name} = {value!r} {unit} is outside the allowed range {allowed}")


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True)
class ExponentialAtmosphere:
    """Exponential atmosphere ρ(h) = ρ0 exp(-(h - h0)/H), the model behind Eq. (18).

    Its gradient is λ = 1/H at every altitude.  A JAX pytree: fields may be arrays
    (they broadcast against the altitudes), and :meth:`sample` is pure JAX.  Built from
    Python numbers it is checked at once (ParameterError naming the field); array fields
    give NaN and ``valid`` False where non-physical.

    Attributes:
        rho0: density at the reference altitude h0 (kg/m³), > 0.
        scale_height: density scale height H (m), > 0.
        h0: reference altitude (m).

    Examples:
        >>> import tetherjax as tj
        >>> atm = tj.ExponentialAtmosphere.note()                    # the Note's λ = 1.5e-4 1/m
        >>> s = atm.sample(120e3)
        >>> print(f"{float(s.lam):.4g} 1/m", bool(s.valid))
        0.00015 1/m True
    """

    rho0: Any
    scale_height: Any
    h0: Any = 0.0

    traceable: ClassVar[bool] = True
    altitude_range: ClassVar[tuple[float, float]] = (0.0, math.inf)

    def __post_init__(self) -> None:
        values = (self.rho0, self.scale_height, self.h0)
        if all(_is_number(v) for v in values):
            _check("rho0", self.rho0, math.isfinite(self.rho0) and self.rho0 > 0,
                   "(0, inf)", "kg/m³")
            _check("scale_height", self.scale_height,
                   math.isfinite(self.scale_height) and self.scale_height > 0, "(0, inf)", "m")
            _check("h0", self.h0, math.isfinite(self.h0), "(-inf, inf)", "m")

    def tree_flatten(self):
        return (self.rho0, self.scale_height, self.h0), None

    @classmethod
    def tree_unflatten(cls, aux, children):
        obj = object.__new__(cls)
        for name, value in zip(("rho0", "scale_height", "h0"), children):
            object.__setattr__(obj, name, value)
        return obj

    @classmethod
    def note(cls) -> "ExponentialAtmosphere":
        """The atmosphere the Note's numeric example assumes: λ = 1.5e-4 1/m
        (H = 6.667 km) and ρ_s C_D S/m = 2e-9 1/m at 115 km with its hardware
        (m = 500 kg, C_D = 2.2, S = 10 m²), i.e. ρ = 4.545e-8 kg/m³ at 115 km."""
        return cls(rho0=2e-9 * 500.0 / (2.2 * 10.0), scale_height=1.0 / 1.5e-4, h0=115e3)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(np.broadcast_shapes(*(jnp.shape(v) for v in self.tree_flatten()[0])))

    def inputs_valid(self) -> jax.Array:
        """Pointwise: ρ0 > 0, H > 0, every field finite."""
        rho0, big_h, h0 = (jnp.asarray(v, dtype=jnp.float64) for v in self.tree_flatten()[0])
        ok = jnp.isfinite(rho0) & (rho0 > 0) & jnp.isfinite(big_h) & (big_h > 0) & jnp.isfinite(h0)
        return jnp.broadcast_to(ok, self.shape)

    def sample(self, altitude: Any) -> AtmosphereSample:
        """ρ = ρ0 exp(-(h - h0)/H) and λ = 1/H at ``altitude`` (m), any shape
        broadcasting against the fields; NaN and ``valid`` False below 0 m, on
        non-finite input or non-physical fields."""
        h, rho0, big_h, h0 = jnp.broadcast_arrays(
            *(jnp.asarray(v, dtype=jnp.float64)
              for v in (altitude, self.rho0, self.scale_height, self.h0))
        )
        ok = (jnp.isfinite(h) & (h >= self.altitude_range[0]) & jnp.isfinite(rho0)
              & (rho0 > 0) & jnp.isfinite(big_h) & (big_h > 0) & jnp.isfinite(h0))
        # Double-where: masked points compute on harmless values (no 1/0 in gradients).
        big_h = jnp.where(ok, big_h, 1.0)
        density = jnp.where(ok, rho0, 1.0) * jnp.exp(-jnp.where(ok, h - h0, 0.0) / big_h)
        return AtmosphereSample(
            density=jnp.where(ok, density, jnp.nan),
            lam=jnp.where(ok, 1.0 / big_h, jnp.nan),
            valid=ok,
        )

    __call__ = sample

    def describe(self) -> dict[str, Any]:
        """Attributes for a dataset: the model and its fixed parameters."""
        out: dict[str, Any] = {"atmosphere": "exponential"}
        for name in ("rho0", "scale_height", "h0"):
            value = getattr(self, name)
            if np.ndim(value) == 0:
                out[f"atmosphere_{name}"] = float(value)
        return out


# --- shared by the NRLMSIS host path (msis.py) and its table (table.py) ----------------

# Altitudes on a grid of 2^-12 km (0.24 m) are exactly representable in float32 below
# 2048 km, so pymsis (which packs its inputs into float32) sees them unrounded.
_GRID_KM = 2.0**-12
_MSIS_FIELDS = ("f107", "f107a", "ap", "lat", "lon")


def _grid(km: np.ndarray) -> np.ndarray:
    return np.round(km / _GRID_KM) * _GRID_KM
