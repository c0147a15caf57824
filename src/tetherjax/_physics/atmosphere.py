"""Atmosphere models: the density ρ and its local gradient λ = -d ln ρ / dh at an altitude.

The Note needs two numbers from the atmosphere, both at the subsatellite's steady-state
altitude: the density ρ_s (through ρ_s C_D S/m, Eqs. (11), (25)) and the local
logarithmic gradient λ of Eq. (18), ρ = ρ_s exp(-λ (X - X_s)), i.e. λ = -d ln ρ / dh.
Every model here answers both through one small interface, :meth:`sample`, which
returns an :class:`AtmosphereSample` (density, λ, valid) for an array of altitudes:

* :class:`ExponentialAtmosphere` -- ρ = ρ0 exp(-(h - h0)/H), the Note's Eq. (18) as a
  model; pure JAX (``jit``, ``vmap``, ``grad``), λ = 1/H exactly.
* :class:`MSISAtmosphere` -- NRLMSIS 2.1 through the ``pymsis`` package, evaluated on the
  host with numpy (batched over altitudes in one call), fully offline: F10.7, its 81-day
  mean and Ap are always passed explicitly, so pymsis never looks for space-weather files.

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
    """

    density: Any
    lam: Any
    valid: Any


class Atmosphere(Protocol):
    """What tetherjax asks of an atmosphere model.

    ``traceable`` is True for models written in JAX (their :meth:`sample` works under
    ``jit``/``vmap``/``grad``), False for host models (numpy in, numpy out).
    ``altitude_range`` is the closed interval (m) where :meth:`sample` answers.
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


# --- NRLMSIS 2.1 ---------------------------------------------------------------------

# pymsis packs its inputs into float32 and NRLMSIS runs in single precision: ln ρ carries
# a round-off "noise" of σ ≈ 1.5e-6 (about 13 float32 ulps; measured as the residual of a
# polynomial fit to 1025 samples 1 m apart, 90-900 km).  The gradient is therefore taken
# by a 5-point central difference,
#
#     λ ≈ -[ln ρ(h-2s) - 8 ln ρ(h-s) + 8 ln ρ(h+s) - ln ρ(h+2s)] / (12 s),
#
# whose truncation error is (s⁴/30) d⁵ln ρ/dh⁵ and whose round-off error is
# ≈ 0.95 σ/s.  With s a fixed fraction of the local scale height H = 1/λ the relative
# round-off error 0.95 σ H/s does not depend on altitude; s = H/8 gives ≈ 1e-5 of it,
# and a measured truncation error below 5e-5 of λ from 20 km to 1000 km (against a
# least-squares slope of 2049 samples over ±H/8; at H/4 the truncation reached 2e-4,
# at H/16 the round-off 4e-5).  H comes from a first, 3-point pass with a 1 km step.
# Stencil points are put on a grid of 2^-12 km (0.24 m): every such altitude below
# 2048 km is exactly representable in float32, so the steps are exact in the model.
_GRID_KM = 2.0**-12
_PILOT_STEP_KM = 1.0
_STEP_FRACTION = 1.0 / 8.0
_STEP_RANGE_KM = (2.0**-6, 64.0)
_CENTRAL = ((-2.0, 1.0 / 12.0), (-1.0, -8.0 / 12.0), (1.0, 8.0 / 12.0), (2.0, -1.0 / 12.0))
# One-sided 5-point stencil, used where the central one would reach below 0 km (pymsis
# returns zero density there): f'(0) ≈ (-25 f0 + 48 f1 - 36 f2 + 16 f3 - 3 f4)/(12 s).
_FORWARD = ((0.0, -25.0 / 12.0), (1.0, 4.0), (2.0, -3.0), (3.0, 4.0 / 3.0), (4.0, -0.25))
_ORBIT_LONGITUDES = 24
_MSIS_VERSIONS = (0.0, 2.0, 2.1)
_MSIS_FIELDS = ("f107", "f107a", "ap", "lat", "lon")


def _grid(km: np.ndarray) -> np.ndarray:
    return np.round(km / _GRID_KM) * _GRID_KM


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True)
class MSISAtmosphere:
    """NRLMSIS 2.1 (Emmert et al. 2021) through pymsis, fully offline.

    Evaluated on the host (numpy, one batched pymsis call per stencil), so it cannot be
    traced by ``jit``/``grad``; it is still a pytree whose numeric fields may be arrays
    broadcasting against the altitudes (e.g. a sweep over F10.7).

    The density gradient is the model's own local gradient, by a 5-point central
    difference of ln ρ with a step of 1/8 of the local scale height (see the module
    comments: ≈ 5e-5 relative accuracy, limited by pymsis's single precision).

    Attributes:
        f107: daily F10.7 solar radio flux of the previous day (sfu), > 0.
        f107a: its 81-day centred mean (sfu), > 0.
        ap: daily geomagnetic Ap index, in [0, 400].
        lat: geodetic latitude (deg), default 0 (the Note's equatorial orbit).
        lon: geodetic longitude (deg), default 0.
        date: UTC epoch (ISO 8601 string): day of year and universal time.
        version: NRLMSIS version, 2.1 (default), 2.0 or 0 (NRLMSISE-00).
        orbit_average: if True, ρ is averaged over 24 longitudes 15° apart -- over
            every local time, which an equatorial orbit sweeps in one revolution -- and
            λ is the gradient of that mean; the Note's ρ(altitude) picture.  If False
            (default), a snapshot at (lat, lon, date).
    """

    f107: Any = SOLAR_ACTIVITY["moderate"]["f107"]
    f107a: Any = SOLAR_ACTIVITY["moderate"]["f107a"]
    ap: Any = SOLAR_ACTIVITY["moderate"]["ap"]
    lat: Any = 0.0
    lon: Any = 0.0
    date: str = DEFAULT_DATE
    version: float = 2.1
    orbit_average: bool = False

    traceable: ClassVar[bool] = False
    altitude_range: ClassVar[tuple[float, float]] = MSIS_ALTITUDE_RANGE

    def __post_init__(self) -> None:
        try:
            np.datetime64(self.date, "s")
        except (ValueError, TypeError) as exc:
            raise ParameterError(
                f"date = {self.date!r} is not an ISO 8601 date-time such as "
                f"'{DEFAULT_DATE}' ({exc})"
            ) from None
        if float(self.version) not in _MSIS_VERSIONS:
            raise ParameterError(f"version = {self.version!r} is not one of {_MSIS_VERSIONS}")
        if not isinstance(self.orbit_average, (bool, np.bool_)):
            raise ParameterError(f"orbit_average = {self.orbit_average!r} must be true or false")
        for name in _MSIS_FIELDS:
            value = getattr(self, name)
            if _is_number(value):
                lo, hi, unit = _msis_range(name)
                _check(name, value, math.isfinite(value) and lo <= value <= hi,
                       f"[{lo:g}, {hi:g}]", unit)

    def tree_flatten(self):
        children = tuple(getattr(self, f) for f in _MSIS_FIELDS)
        return children, (self.date, self.version, self.orbit_average)

    @classmethod
    def tree_unflatten(cls, aux, children):
        obj = object.__new__(cls)
        for name, value in zip(_MSIS_FIELDS, children):
            object.__setattr__(obj, name, value)
        for name, value in zip(("date", "version", "orbit_average"), aux):
            object.__setattr__(obj, name, value)
        return obj

    @classmethod
    def from_preset(cls, preset: str, **kwargs: Any) -> "MSISAtmosphere":
        """NRLMSIS at a named activity level of :data:`SOLAR_ACTIVITY`
        ("solar-min", "moderate", "solar-max"); other fields by keyword."""
        if preset not in SOLAR_ACTIVITY:
            raise ParameterError(
                f"unknown solar-activity preset {preset!r}; presets are "
                f"{', '.join(repr(k) for k in SOLAR_ACTIVITY)}"
            )
        clash = set(kwargs) & set(SOLAR_ACTIVITY[preset])
        if clash:
            raise ParameterError(
                f"preset {preset!r} sets {sorted(clash)}; give either the preset or the values"
            )
        return cls(**SOLAR_ACTIVITY[preset], **kwargs)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(np.broadcast_shapes(*(np.shape(getattr(self, f)) for f in _MSIS_FIELDS)))

    def inputs_valid(self) -> np.ndarray:
        """Pointwise: every numeric field finite and inside its range."""
        ok = np.ones(self.shape, dtype=bool)
        for name in _MSIS_FIELDS:
            value = np.asarray(getattr(self, name), dtype=np.float64)
            lo, hi, _ = _msis_range(name)
            ok = ok & np.isfinite(value) & (value >= lo) & (value <= hi)
        return ok

    def _log_density(self, alt_km: np.ndarray, fields: dict[str, np.ndarray]) -> np.ndarray:
        """ln ρ (ρ in kg/m³) at flat arrays of altitudes (km) and per-point fields,
        in one pymsis call (its "fly-through" mode: every input of the same length)."""
        import pymsis

        lon = fields["lon"]
        if self.orbit_average:
            k = np.arange(_ORBIT_LONGITUDES, dtype=np.float64) * (360.0 / _ORBIT_LONGITUDES)
            lon = (lon[:, None] + k[None, :]).ravel()
            rep = _ORBIT_LONGITUDES
            alt_km = np.repeat(alt_km, rep)
            fields = {name: np.repeat(v, rep) for name, v in fields.items()}
        n = alt_km.size
        if n == 0:
            return np.zeros(0)
        out = pymsis.calculate(
            np.full(n, np.datetime64(self.date, "s")),
            lon,
            fields["lat"],
            alt_km,
            fields["f107"],
            fields["f107a"],
            np.repeat(fields["ap"][:, None], 7, axis=1),
            version=float(self.version),
        )
        rho = np.asarray(out[:, pymsis.Variable.MASS_DENSITY], dtype=np.float64)
        if self.orbit_average:
            rho = rho.reshape(-1, _ORBIT_LONGITUDES).mean(axis=1)
        with np.errstate(divide="ignore"):
            return np.log(rho)

    def sample(self, altitude: Any) -> AtmosphereSample:
        """ρ and λ = -d ln ρ/dh at ``altitude`` (m, any shape broadcasting against the
        numeric fields), as float64 numpy arrays.  NaN and ``valid`` False outside
        0-1000 km or where a field is non-physical."""
        if isinstance(altitude, jax.core.Tracer):
            raise TypeError(
                "MSISAtmosphere runs NRLMSIS on the host through pymsis and cannot be "
                "traced by jit/vmap/grad; use ExponentialAtmosphere inside JAX transforms"
            )
        h = np.asarray(altitude, dtype=np.float64)
        shape = np.broadcast_shapes(h.shape, self.shape)
        h = np.broadcast_to(h, shape).ravel()
        fields = {
            name: np.broadcast_to(np.asarray(getattr(self, name), dtype=np.float64), shape).ravel()
            for name in _MSIS_FIELDS
        }
        lo, hi = self.altitude_range
        ok = np.broadcast_to(self.inputs_valid(), shape).ravel() & np.isfinite(h)
        ok &= (h >= lo) & (h <= hi)
        # pymsis refuses non-finite input: masked points are evaluated at harmless values.
        harmless = {**SOLAR_ACTIVITY["moderate"], "lat": 0.0, "lon": 0.0}
        safe = {n: np.where(ok, v, harmless[n]) for n, v in fields.items()}
        km = np.where(ok, h, 100e3) / 1e3
        idx = np.flatnonzero(ok)
        density = np.full(h.shape, np.nan)
        lam = np.full(h.shape, np.nan)
        if idx.size:
            sel = {n: v[idx] for n, v in safe.items()}
            rho_k, lam_k = self._density_and_gradient(km[idx], sel)
            density[idx] = rho_k
            lam[idx] = lam_k
        ok &= np.isfinite(density) & np.isfinite(lam) & (density > 0)
        return AtmosphereSample(
            density=np.where(ok, density, np.nan).reshape(shape),
            lam=np.where(ok, lam, np.nan).reshape(shape),
            valid=ok.reshape(shape),
        )

    __call__ = sample

    def _density_and_gradient(self, km: np.ndarray, fields: dict[str, np.ndarray]):
        n = km.size
        # Pass 1: the density itself and a 3-point pilot gradient (step 1 km) for H.
        d = _PILOT_STEP_KM
        below = km < d  # near the ground: forward difference
        pts = np.stack([km, np.where(below, km, km - d), km + d], axis=1)
        lnr = self._log_density(pts.ravel(), _repeat(fields, 3)).reshape(n, 3)
        pilot = (lnr[:, 1] - lnr[:, 2]) / np.where(below, d, 2.0 * d)  # 1/km
        big_h = 1.0 / np.clip(pilot, 1.0 / 400.0, 1.0 / 0.5)
        step = np.clip(_grid(_STEP_FRACTION * big_h), *_STEP_RANGE_KM)
        centre = _grid(km)
        forward = centre - 2.0 * step < 0.0
        centre = np.where(forward, np.maximum(centre, 0.0), centre)
        # Pass 2: a 5-point stencil (central, or forward at the ground) on the grid.
        offsets_c = np.array([o for o, _ in _CENTRAL] + [0.0])
        weights_c = np.array([w for _, w in _CENTRAL] + [0.0])
        offsets_f = np.array([o for o, _ in _FORWARD])
        weights_f = np.array([w for _, w in _FORWARD])
        offsets = np.where(forward[:, None], offsets_f[None, :], offsets_c[None, :])
        weights = np.where(forward[:, None], weights_f[None, :], weights_c[None, :])
        pts = centre[:, None] + offsets * step[:, None]
        lns = self._log_density(pts.ravel(), _repeat(fields, 5)).reshape(n, 5)
        dlnr_dkm = np.sum(weights * lns, axis=1) / step
        return np.exp(lnr[:, 0]), -dlnr_dkm / 1e3

    def describe(self) -> dict[str, Any]:
        """Attributes for a dataset: the model and its fixed parameters."""
        out: dict[str, Any] = {
            "atmosphere": f"NRLMSIS {self.version} (pymsis)",
            "atmosphere_date": self.date,
            "atmosphere_orbit_average": int(self.orbit_average),
        }
        for name in _MSIS_FIELDS:
            value = getattr(self, name)
            if np.ndim(value) == 0:
                out[f"atmosphere_{name}"] = float(value)
        return out


def _repeat(fields: dict[str, np.ndarray], k: int) -> dict[str, np.ndarray]:
    return {name: np.repeat(v, k) for name, v in fields.items()}


def _msis_range(name: str) -> tuple[float, float, str]:
    return {
        "f107": (1.0, 1000.0, "sfu"),
        "f107a": (1.0, 1000.0, "sfu"),
        "ap": (0.0, 400.0, ""),
        "lat": (-90.0, 90.0, "deg"),
        "lon": (-1e6, 1e6, "deg"),
    }[name]
