"""The sweep engine's input map for physical inputs: System + atmosphere -> Params.

A sweep of the Note's groups feeds each grid point's :class:`~tetherjax.Params` fields
straight into the kernels (the identity map).  A physical sweep's axes are hardware,
orbit and atmosphere inputs (altitude, tether diameter, mass, F10.7, a solar-activity
preset, ...); :class:`SystemInputs` is the map that turns them into the Note's groups
inside the jitted tile: it builds the :class:`~tetherjax.System`, solves the operating
point in a traceable atmosphere (the NRLMSIS table of :mod:`tetherjax._physics.table`,
or the exponential model) and returns the Params there, plus the operating point's own
quantities (subsatellite altitude, density, status, the margin λ* - λ and, with a
critical input, its value on the stability boundary).

Two pieces, because jit needs them so: :class:`InputMap` is the static, hashable part
(which input is which, the atmosphere axes' values, the critical-input bracket) and
:meth:`SystemInputs.aux` the traced part (the table's arrays).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax.numpy as jnp
import numpy as np

from .atmosphere import SOLAR_ACTIVITY, ExponentialAtmosphere
from .operating_point import STATUS_MEANING
from .system import INPUTS, NOTE_HARDWARE, System

MSIS_AXES = ("preset", "f107", "f107a", "ap", "lat", "lon")
"""Atmosphere inputs a physical sweep over NRLMSIS may sweep: one table case each."""
EXPONENTIAL_AXES = ("rho0", "scale_height", "h0")
"""Inputs of the exponential atmosphere (fixed or swept; traced directly)."""

ATMOSPHERE_META = {
    "preset": ("", "solar-activity preset (index into the coordinate's labels)"),
    "f107": ("sfu", "daily F10.7"), "f107a": ("sfu", "81-day mean F10.7"),
    "ap": ("", "daily Ap index"), "lat": ("deg", "latitude"), "lon": ("deg", "longitude"),
    "rho0": ("kg/m³", "reference density ρ0"), "scale_height": ("m", "scale height H"),
    "h0": ("m", "reference altitude h0"),
}

PHYSICAL_META: dict[str, tuple[str | None, str]] = {
    "lam": ("1/m", "density gradient λ = -d ln ρ/dh at the subsatellite"),
    "ea_m": ("N/kg", "tether stiffness per subsatellite mass EA/m"),
    "rho_cds_m": ("1/m", "drag parameter ρ_s C_D S/m"),
    "radius": ("m", "orbit radius R"),
    "omega": ("1/s", "orbital rate ω"),
    "omega_earth": ("1/s", "rotation rate Ω of the Earth and its atmosphere"),
    "l0": ("m", "unstretched tether length l0"),
    "sub_altitude": ("m", "subsatellite steady-state altitude h_s"),
    "density": ("kg/m³", "density ρ_s at the subsatellite"),
    "status": ("1", "operating-point status: "
               + "; ".join(f"{int(k)} {v}" for k, v in STATUS_MEANING.items())),
    "margin": ("1/m", "stability margin λ* - λ (positive: stable)"),
}
"""The operating point's quantities, beside the core's (:data:`tetherjax._sweep.grid.QUANTITY_META`)."""


def axis_meta(name: str) -> tuple[str, str]:
    """(units, long name) of a physical input."""
    if name in INPUTS:
        return INPUTS[name][0], INPUTS[name][1]
    return ATMOSPHERE_META[name]


@dataclasses.dataclass(frozen=True)
class InputMap:
    """The static part of the map (hashable: a static argument of the tile kernel).

    Attributes:
        model: "msis" (traced through its table) or "exponential".
        atmosphere_axes: ((name, values), ...) of the swept MSIS inputs, in the order
            of the table's cases (C order over these axes).
        critical: (input, lo, hi) or None: the critical value of one System input.
    """

    model: str
    atmosphere_axes: tuple[tuple[str, tuple[float, ...]], ...] = ()
    critical: tuple[str, float, float] | None = None

    def quantities(self) -> dict[str, tuple[str | None, str]]:
        out = dict(PHYSICAL_META)
        if self.critical:
            name = self.critical[0]
            unit, meaning = axis_meta(name)
            out[f"{name}_crit"] = (unit, f"{meaning} on the exact stability boundary "
                                         "(operating point re-solved)")
            out[f"{name}_crit_found"] = (None, "a boundary was found in the bracket")
            out[f"{name}_crit_stable_above"] = (None, f"larger {name} is the stable side")
            out["ea_m_crit"] = ("N/kg", f"EA/m of the system at {name}_crit")
        return out

    def _atmosphere(self, column: dict[str, Any], aux: Any):
        if self.model == "exponential":
            return ExponentialAtmosphere(
                **{k: column[k] for k in EXPONENTIAL_AXES if k in column})
        case = jnp.zeros(jnp.shape(next(iter(column.values()))), dtype=jnp.int32)
        for name, values in self.atmosphere_axes:
            value = column[name][..., None]
            known = jnp.asarray(values, dtype=jnp.float64).reshape((1,) * (value.ndim - 1) + (-1,))
            index = jnp.argmin(jnp.abs(value - known), axis=-1)
            case = case * len(values) + index.astype(jnp.int32)
        return aux.replace(case=case)

    def __call__(self, column: dict[str, Any], aux: Any):
        """Params, valid and the operating point's quantities at every point of the
        gathered columns (each of shape (m, T_k, 1))."""
        from .critical import critical_value
        from .operating_point import operating_point
        from .._stability.routh_hurwitz import lambda_crit

        system_kw = {k: v for k, v in column.items() if k in INPUTS}
        atmosphere = self._atmosphere(column, aux)
        op = operating_point(System.note(**system_kw), atmosphere)
        p = op.params
        extra = {
            "lam": p.lam, "ea_m": p.ea_m, "rho_cds_m": p.rho_cds_m, "radius": p.radius,
            "omega": p.omega, "omega_earth": p.omega_earth, "l0": p.l0,
            "sub_altitude": op.sub_altitude, "density": op.density,
            "status": op.status.astype(jnp.float64),
            "margin": lambda_crit(p) - p.lam,
        }
        if self.critical:
            name, lo, hi = self.critical
            crit = critical_value(lambda v: System.note(**{**system_kw, name: v}), atmosphere,
                                  lo, hi)
            extra[f"{name}_crit"] = crit.value
            extra[f"{name}_crit_found"] = crit.found
            extra[f"{name}_crit_stable_above"] = crit.stable_above
            at = System.note(**{**system_kw, name: jnp.where(crit.found, crit.value, lo)})
            extra["ea_m_crit"] = jnp.where(crit.found, at.broadcast().ea_m, jnp.nan)
        return p, op.valid, extra


@dataclasses.dataclass(frozen=True)
class SystemInputs:
    """Physical inputs for :func:`tetherjax.sweep` (``inputs=``): the sweep's axes and
    fixed values are :class:`~tetherjax.System` inputs (SI; the rest take the Note's
    hardware, :meth:`System.note <tetherjax.System.note>`) and, for NRLMSIS, the
    activity inputs ``preset`` (axis values: indices into ``presets``), ``f107``,
    ``f107a``, ``ap``, ``lat``, ``lon``; for the exponential model ``rho0``,
    ``scale_height``, ``h0``.

    Attributes:
        atmosphere: an :class:`~tetherjax.MSISAtmosphere` (tabulated once per case of
            the swept activity inputs, cached on disk) or an
            :class:`~tetherjax.ExponentialAtmosphere` (its fields are the defaults of
            rho0, scale_height, h0).
        critical: optional (input, lo, hi): the critical value of one System input in
            the bracket [lo, hi] (:func:`~tetherjax.critical_value`) at every point.
        presets: names of the presets a ``preset`` axis indexes.

    Examples:
        >>> import tetherjax as tj
        >>> inputs = tj.SystemInputs(tj.ExponentialAtmosphere.note(), critical=("ea", 1e3, 1e8))
        >>> inputs.critical, inputs.presets
        (('ea', 1000.0, 100000000.0), ('solar-min', 'moderate', 'solar-max'))
        >>> # tj.sweep({"altitude": np.linspace(150e3, 400e3, 51)}, inputs=inputs): the Note's
        >>> # groups, stability and the critical EA along altitude (see the physics page)
    """

    atmosphere: Any
    critical: tuple[str, float, float] | None = None
    presets: tuple[str, ...] = tuple(SOLAR_ACTIVITY)

    @property
    def model(self) -> str:
        return "exponential" if isinstance(self.atmosphere, ExponentialAtmosphere) else "msis"

    @staticmethod
    def axis_meta(name: str) -> tuple[str, str]:
        return axis_meta(name)

    def names(self) -> tuple[str, ...]:
        return tuple(INPUTS) + (MSIS_AXES if self.model == "msis" else EXPONENTIAL_AXES)

    def check(self, axes: dict[str, np.ndarray], fixed: dict[str, float]) -> dict[str, float]:
        """Check axis and fixed names; returns the fixed values the kernel gathers."""
        allowed = self.names()
        for kind, names in (("axis", axes), ("fixed input", fixed)):
            for n in names:
                if n not in allowed:
                    raise ValueError(f"{kind} {n!r} is not a physical input of the {self.model} "
                                     f"model; inputs are {', '.join(allowed)}")
        both = set(axes) & set(fixed)
        if both:
            raise ValueError(f"{sorted(both)} both swept and fixed")
        if self.critical and self.critical[0] not in INPUTS:
            raise ValueError(f"critical input {self.critical[0]!r} is not a System input")
        out = {n: float(v) for n, v in fixed.items()}
        if self.model == "exponential":
            for k in EXPONENTIAL_AXES:
                if k not in axes and k not in out:
                    out[k] = float(getattr(self.atmosphere, k))
        return out

    def bind(self, axes: dict[str, np.ndarray]) -> InputMap:
        atm_axes = tuple((n, tuple(float(v) for v in axes[n])) for n in axes if n in MSIS_AXES
                         and self.model == "msis")
        crit = None if self.critical is None else (
            str(self.critical[0]), float(self.critical[1]), float(self.critical[2]))
        return InputMap(self.model, atm_axes, crit)

    def aux(self, bound: InputMap) -> Any:
        """The traced data of the map: the NRLMSIS table with one case per point of
        the swept activity inputs (C order), or None for the exponential model."""
        if self.model == "exponential":
            return None
        grids = [np.asarray(v) for _, v in bound.atmosphere_axes]
        mesh = np.meshgrid(*grids, indexing="ij") if grids else []
        fields: dict[str, Any] = {}
        for (name, _), values in zip(bound.atmosphere_axes, mesh):
            if name == "preset":
                names = [self.presets[int(i)] for i in values.ravel()]
                for key in ("f107", "f107a", "ap"):
                    fields[key] = np.array([SOLAR_ACTIVITY[n][key] for n in names])
            else:
                fields[name] = values.ravel()
        atmosphere = dataclasses.replace(self.atmosphere, **fields) if fields else self.atmosphere
        return atmosphere.tabulate()

    def describe(self) -> dict[str, Any]:
        """JSON-able description (for the store's fingerprint and the attributes)."""
        out = {"model": self.model, **{k: v for k, v in self.atmosphere.describe().items()}}
        if self.critical:
            out["critical"] = list(self.critical)
        if self.model == "msis":
            out["presets"] = list(self.presets)
        return out

    def defaults_text(self) -> str:
        return ("inputs not fixed or swept are the Note's hardware (tetherjax.System.note): "
                + ", ".join(f"{k} = {v:g}" for k, v in NOTE_HARDWARE.items()))


def preset_index(names: list[str], presets: tuple[str, ...] = tuple(SOLAR_ACTIVITY)) -> np.ndarray:
    """Axis values for a ``preset`` axis: indices into ``presets``."""
    return np.array([float(presets.index(n)) for n in names])
