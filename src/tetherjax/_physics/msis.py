"""NRLMSIS 2.1 through pymsis, on the host: the reference atmosphere.

Evaluated with numpy (batched over altitudes in one call), fully offline: F10.7, its
81-day mean and Ap are always passed explicitly, so pymsis never looks for space-weather
files.  :meth:`MSISAtmosphere.tabulate` turns it into a pure-JAX table
(:mod:`tetherjax._physics.table`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import jax
import numpy as np

from .._model.params import ParameterError
from .atmosphere import (
    DEFAULT_DATE,
    MSIS_ALTITUDE_RANGE,
    SOLAR_ACTIVITY,
    AtmosphereSample,
    _check,
    _grid,
    _is_number,
    _MSIS_FIELDS,
)
from .table import TabulatedAtmosphere
from .table import tabulate as _tabulate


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
_PILOT_STEP_KM = 1.0
_STEP_FRACTION = 1.0 / 8.0
_STEP_RANGE_KM = (2.0**-6, 64.0)
_CENTRAL = ((-2.0, 1.0 / 12.0), (-1.0, -8.0 / 12.0), (1.0, 8.0 / 12.0), (2.0, -1.0 / 12.0))
# One-sided 5-point stencil, used where the central one would reach below 0 km (pymsis
# returns zero density there): f'(0) ≈ (-25 f0 + 48 f1 - 36 f2 + 16 f3 - 3 f4)/(12 s).
_FORWARD = ((0.0, -25.0 / 12.0), (1.0, 4.0), (2.0, -3.0), (3.0, 4.0 / 3.0), (4.0, -0.25))
_ORBIT_LONGITUDES = 24
_MSIS_VERSIONS = (0.0, 2.0, 2.1)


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

    Examples:
        >>> import tetherjax as tj
        >>> atm = tj.MSISAtmosphere.from_preset("solar-max")
        >>> s = atm.sample(120e3)
        >>> print(f"ρ = {float(s.density):.3e} kg/m³, λ = {float(s.lam):.3e} 1/m")
        ρ = 2.219e-08 kg/m³, λ = 1.289e-04 1/m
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

    def tabulate(self, *, altitude_range: tuple[float, float] | None = None,
                 f107: Any = None, cache: bool = True) -> TabulatedAtmosphere:
        """This model as a pure-JAX table (``jit``/``vmap``/``grad``): ln ρ on a fine
        altitude grid as a cubic Hermite interpolant, λ its derivative; one case per
        element of array fields; optionally over F10.7 levels ``f107`` too.  Cached on
        disk.  See :mod:`tetherjax._physics.table` (accuracy: ρ ≤ 1e-5, λ ≤ 1e-4
        relative over 90-900 km)."""
        from .table import DEFAULT_RANGE

        return _tabulate(self, altitude_range=altitude_range or DEFAULT_RANGE, f107=f107,
                         cache=cache)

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
