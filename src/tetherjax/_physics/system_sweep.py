"""Sweep files over physical inputs: altitude, hardware, solar activity.

A sweep file with a top-level ``[system]`` and/or ``[atmosphere]`` table is handed here
by ``tetherjax sweep FILE.toml`` (:func:`run_sweep_file`).  Schema::

    name = "altitude-solar-cycle"       # optional, default: the file's stem
    description = "..."                 # optional

    [system]            # fixed physical inputs (SI); unlisted ones: the Note's hardware
    mass = 500.0        # any input of tetherjax.System: altitude, radius, mass, cd, area,
                        # body_area, tether_diameter, drag_length, l0, ea, youngs_modulus,
                        # omega, omega_earth, mu, earth_radius, min_altitude

    [atmosphere]
    model = "msis"      # "msis" (NRLMSIS 2.1, default) or "exponential"
    preset = "solar-min"          # msis: a preset, or f107 / f107a / ap;
    date = "2000-03-20T12:00:00"  #   also lat, lon (deg), orbit_average, version
    # exponential: rho0, scale_height, h0, or preset = "note"

    [axes.altitude]     # one table per swept input, in the order of the dimensions
    start = 150e3
    stop = 700e3
    num = 111
    spacing = "linear"  # or "log"; or instead: values = [...]

    [axes.preset]       # solar-activity presets are an axis like any other
    values = ["solar-min", "solar-max"]

    [stabilise]         # optional: the critical value of one input (exact boundary)
    input = "ea"
    min = 1e3           # bisection bracket, in the input's unit
    max = 1e8

    [plot]              # optional
    kind = "lines"      # "lines" (x plus at most one more axis) or "map" (two axes)
    x = "altitude"
    panels = ["stable", "lam", "growth_rate", "critical"]   # lines
    variable = "growth_rate"                                # map

Every table and key is checked strictly; a mistake is reported as one line naming the
file, the key and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from .atmosphere import SOLAR_ACTIVITY, ExponentialAtmosphere
from .msis import MSISAtmosphere
from .._model.params import LONG_NAMES as PARAM_LONG_NAMES
from .._model.params import UNITS as PARAM_UNITS
from .._model.params import ParameterError
from .operating_point import STATUS_MEANING
from .system import INPUTS, NOTE_HARDWARE, System

TOP_KEYS = ("name", "description", "system", "atmosphere", "axes", "stabilise", "plot")
MODELS = ("msis", "exponential")
MSIS_KEYS = ("f107", "f107a", "ap", "lat", "lon", "date", "orbit_average", "version")
MSIS_AXES = ("preset", "f107", "f107a", "ap", "lat", "lon")
EXP_KEYS = ("rho0", "scale_height", "h0")
EXP_PRESETS = ("note",)
AXIS_KEYS = ("start", "stop", "num", "spacing", "values")
SPACINGS = ("linear", "log")
PLOT_KINDS = ("lines", "map")
PANELS = ("stable", "lam", "growth_rate", "critical", "sub_altitude", "rho_cds_m")
MAP_VARIABLES = ("growth_rate", "lam", "lambda_crit", "rho_cds_m", "sub_altitude", "margin")

# Display units for plots: (scale to divide by, unit label).
_DISPLAY = {
    "altitude": (1e3, "km"), "radius": (1e3, "km"), "sub_altitude": (1e3, "km"),
    "l0": (1e3, "km"), "drag_length": (1e3, "km"), "min_altitude": (1e3, "km"),
    "tether_diameter": (1e-3, "mm"), "youngs_modulus": (1e9, "GPa"), "ea": (1e3, "kN"),
}

_SYMBOL = {"ea": "EA", "tether_diameter": "d", "youngs_modulus": "E", "mass": "m",
           "l0": "l0", "area": "S", "cd": "C_D"}

_EXTRA_UNITS = {
    "preset": "", "f107": "sfu", "f107a": "sfu", "ap": "", "lat": "deg", "lon": "deg",
    "rho0": "kg/m³", "scale_height": "m", "h0": "m",
}
_EXTRA_MEANING = {
    "preset": "solar-activity preset", "f107": "daily F10.7", "f107a": "81-day mean F10.7",
    "ap": "daily Ap index", "lat": "latitude", "lon": "longitude",
    "rho0": "reference density ρ0", "scale_height": "scale height H",
    "h0": "reference altitude h0",
}


_NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


class SweepFileError(ValueError):
    """A mistake in a sweep file (reported as one line by the CLI)."""


@dataclasses.dataclass(frozen=True)
class Axis:
    name: str
    values: np.ndarray  # float64, or str for "preset"


@dataclasses.dataclass(frozen=True)
class Spec:
    path: Path
    name: str
    description: str
    system: dict[str, float]
    model: str
    atmosphere: dict[str, Any]
    axes: tuple[Axis, ...]
    stabilise: dict[str, Any] | None
    plot: dict[str, Any]


# --- schema --------------------------------------------------------------------------


def _fail(path: Path, where: str, message: str) -> SweepFileError:
    return SweepFileError(f"{path}: {where}: {message}")


def _number(path, where, value, *, positive=False, integer=False) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if integer:
        ok = isinstance(value, int) and not isinstance(value, bool)
    if not ok or not math.isfinite(float(value)) or (positive and not value > 0):
        kind = "an integer" if integer else "a finite number"
        if positive:
            kind += " > 0"
        raise _fail(path, where, f"must be {kind}, got {value!r}")
    return float(value)


def _unknown(path, where, table: dict, allowed) -> None:
    bad = [k for k in table if k not in allowed]
    if bad:
        raise _fail(path, where, f"unknown key(s) {', '.join(map(repr, bad))}; allowed: "
                    f"{', '.join(allowed)}")


def _table(path, data, key) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise _fail(path, key, f"must be a table ([{key}]), got {type(value).__name__}")
    return value


def parse_spec(path: str | Path, data: dict) -> Spec:
    """Validate a parsed sweep file strictly and return its :class:`Spec`."""
    path = Path(path)
    _unknown(path, "top level", data, TOP_KEYS)
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not _NAME_PATTERN.fullmatch(name):
        raise _fail(path, "name", "must be letters, digits, '.', '_' or '-' (starting with a "
                    f"letter or digit), got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _fail(path, "description", "must be a string")

    system = _table(path, data, "system")
    _unknown(path, "[system]", system, tuple(INPUTS))
    system = {k: _number(path, f"[system] {k}", v) for k, v in system.items()}

    atm = dict(_table(path, data, "atmosphere"))
    model = atm.pop("model", "msis")
    if model not in MODELS:
        raise _fail(path, "[atmosphere] model", f"unknown model {model!r}; models: "
                    f"{', '.join(MODELS)}")
    atm_inputs = _parse_atmosphere(path, model, atm)

    axes_table = _table(path, data, "axes")
    if not axes_table:
        raise _fail(path, "[axes]", "no axes: give at least one [axes.NAME] table, NAME one "
                    f"of {', '.join(_axis_names(model))}")
    axes = []
    for axis_name, spec in axes_table.items():
        axes.append(_parse_axis(path, model, axis_name, spec))
    _check_axis_conflicts(path, model, system, atm_inputs, axes)

    stabilise = _parse_stabilise(path, data, axes, system)
    plot = _parse_plot(path, data, axes, stabilise)
    spec = Spec(path, name, description, system, model, atm_inputs, tuple(axes), stabilise, plot)
    _try_build(spec)
    return spec


def _axis_names(model: str) -> tuple[str, ...]:
    return tuple(INPUTS) + (MSIS_AXES if model == "msis" else EXP_KEYS)


def _parse_atmosphere(path: Path, model: str, atm: dict) -> dict[str, Any]:
    where = "[atmosphere]"
    if model == "msis":
        _unknown(path, where, atm, ("model", "preset") + MSIS_KEYS)
        out: dict[str, Any] = {}
        if "preset" in atm:
            preset = atm["preset"]
            if preset not in SOLAR_ACTIVITY:
                raise _fail(path, f"{where} preset", f"unknown preset {preset!r}; presets: "
                            f"{', '.join(SOLAR_ACTIVITY)}")
            clash = [k for k in ("f107", "f107a", "ap") if k in atm]
            if clash:
                raise _fail(path, where, f"give preset or {', '.join(clash)}, not both")
            out["preset"] = preset
        for key in ("f107", "f107a", "ap", "lat", "lon"):
            if key in atm:
                out[key] = _number(path, f"{where} {key}", atm[key])
        if "version" in atm:
            out["version"] = _number(path, f"{where} version", atm["version"])
        if "date" in atm:
            date = atm["date"]
            if getattr(date, "tzinfo", None) is not None:  # an offset date-time: to UTC
                import datetime

                date = date.astimezone(datetime.timezone.utc).replace(tzinfo=None)
            out["date"] = date.isoformat() if hasattr(date, "isoformat") else date
            if not isinstance(out["date"], str):
                raise _fail(path, f"{where} date", f"must be a date-time, got {date!r}")
        if "orbit_average" in atm:
            if not isinstance(atm["orbit_average"], bool):
                raise _fail(path, f"{where} orbit_average", "must be true or false")
            out["orbit_average"] = atm["orbit_average"]
        return out
    _unknown(path, where, atm, ("model", "preset") + EXP_KEYS)
    out = {}
    if "preset" in atm:
        if atm["preset"] not in EXP_PRESETS:
            raise _fail(path, f"{where} preset", f"unknown exponential preset "
                        f"{atm['preset']!r}; presets: {', '.join(EXP_PRESETS)}")
        clash = [k for k in EXP_KEYS if k in atm]
        if clash:
            raise _fail(path, where, f"give preset or {', '.join(clash)}, not both")
        note = ExponentialAtmosphere.note()
        return {k: float(getattr(note, k)) for k in EXP_KEYS}
    for key in EXP_KEYS:
        if key in atm:
            out[key] = _number(path, f"{where} {key}", atm[key])
    return out


def _parse_axis(path: Path, model: str, name: str, spec: Any) -> Axis:
    where = f"[axes.{name}]"
    allowed = _axis_names(model)
    if name not in allowed:
        raise _fail(path, where, f"unknown input {name!r} for the {model} model; axes may "
                    f"be: {', '.join(allowed)}")
    if not isinstance(spec, dict):
        raise _fail(path, where, "must be a table with start/stop/num[/spacing] or values")
    _unknown(path, where, spec, AXIS_KEYS)
    if "values" in spec:
        extra = [k for k in spec if k != "values"]
        if extra:
            raise _fail(path, where, f"give values or start/stop/num, not both ({extra})")
        values = spec["values"]
        if not isinstance(values, list) or not values:
            raise _fail(path, f"{where} values", "must be a non-empty list")
        if name == "preset":
            for v in values:
                if v not in SOLAR_ACTIVITY:
                    raise _fail(path, f"{where} values", f"unknown preset {v!r}; presets: "
                                f"{', '.join(SOLAR_ACTIVITY)}")
            if len(set(values)) != len(values):
                raise _fail(path, f"{where} values", "presets repeat")
            return Axis(name, np.asarray(values, dtype=str))
        arr = np.asarray([_number(path, f"{where} values", v) for v in values])
        return Axis(name, arr)
    if name == "preset":
        raise _fail(path, where, "a preset axis takes values = [...] (names of presets)")
    missing = [k for k in ("start", "stop", "num") if k not in spec]
    if missing:
        raise _fail(path, where, f"missing {', '.join(missing)} (or give values = [...])")
    start = _number(path, f"{where} start", spec["start"])
    stop = _number(path, f"{where} stop", spec["stop"])
    num = int(_number(path, f"{where} num", spec["num"], positive=True, integer=True))
    spacing = spec.get("spacing", "linear")
    if spacing not in SPACINGS:
        raise _fail(path, f"{where} spacing", f"unknown spacing {spacing!r}; allowed: "
                    f"{', '.join(SPACINGS)}")
    if spacing == "log":
        if not (start > 0 and stop > 0):
            raise _fail(path, where, "log spacing needs start > 0 and stop > 0")
        return Axis(name, np.geomspace(start, stop, num))
    return Axis(name, np.linspace(start, stop, num))


def _check_axis_conflicts(path, model, system, atm, axes) -> None:
    names = [a.name for a in axes]
    for a in axes:
        if a.name in system:
            raise _fail(path, f"[axes.{a.name}]", f"{a.name} is also fixed in [system]")
        if a.name in atm:
            raise _fail(path, f"[axes.{a.name}]", f"{a.name} is also fixed in [atmosphere]")
    if "preset" in names:
        clash = [k for k in ("f107", "f107a", "ap") if k in names or k in atm]
        if clash:
            raise _fail(path, "[axes.preset]", f"a preset axis sets F10.7, its mean and Ap; "
                        f"remove {', '.join(clash)}")
    if "preset" in atm:
        clash = [k for k in ("f107", "f107a", "ap") if k in names]
        if clash:
            raise _fail(path, f"[axes.{clash[0]}]", "the [atmosphere] preset already sets "
                        "F10.7, its mean and Ap; remove the preset to sweep them")
    if "altitude" in names and "radius" in names:
        raise _fail(path, "[axes]", "sweep altitude or radius, not both")


def _parse_stabilise(path, data, axes, system) -> dict[str, Any] | None:
    if "stabilise" not in data:
        return None
    table = _table(path, data, "stabilise")
    _unknown(path, "[stabilise]", table, ("input", "min", "max"))
    for key in ("input", "min", "max"):
        if key not in table:
            raise _fail(path, "[stabilise]", f"missing {key!r}")
    name = table["input"]
    if name not in INPUTS:
        raise _fail(path, "[stabilise] input", f"unknown input {name!r}; inputs: "
                    f"{', '.join(INPUTS)}")
    lo = _number(path, "[stabilise] min", table["min"], positive=True)
    hi = _number(path, "[stabilise] max", table["max"], positive=True)
    if not lo < hi:
        raise _fail(path, "[stabilise]", f"needs min < max, got {lo!r} >= {hi!r}")
    return {"input": name, "min": lo, "max": hi}


def _parse_plot(path, data, axes, stabilise) -> dict[str, Any]:
    table = dict(_table(path, data, "plot"))
    _unknown(path, "[plot]", table, ("kind", "x", "y", "panels", "variable"))
    numeric = [a.name for a in axes if a.name != "preset"]
    names = [a.name for a in axes]
    if len(axes) > 2:
        raise _fail(path, "[axes]", f"{len(axes)} axes; the plot shows at most 2")
    kind = table.get("kind", "map" if len(numeric) == 2 else "lines")
    if kind not in PLOT_KINDS:
        raise _fail(path, "[plot] kind", f"unknown kind {kind!r}; kinds: {', '.join(PLOT_KINDS)}")
    x = table.get("x", numeric[0] if numeric else None)
    if x not in numeric:
        raise _fail(path, "[plot] x", f"must be a numeric axis ({', '.join(numeric) or 'none'})")
    out: dict[str, Any] = {"kind": kind, "x": x}
    if kind == "lines":
        for key in ("y", "variable"):
            if key in table:
                raise _fail(path, f"[plot] {key}", "is for kind = \"map\"")
        panels = table.get("panels", ["stable", "lam", "growth_rate"]
                           + (["critical"] if stabilise else []))
        if not isinstance(panels, list) or not panels:
            raise _fail(path, "[plot] panels", f"must be a non-empty list of {', '.join(PANELS)}")
        for p in panels:
            if p not in PANELS:
                raise _fail(path, "[plot] panels", f"unknown panel {p!r}; panels: "
                            f"{', '.join(PANELS)}")
        if "critical" in panels and not stabilise:
            raise _fail(path, "[plot] panels", "the critical panel needs a [stabilise] table")
        out["panels"] = panels
        out["hue"] = next((n for n in names if n != x), None)
        return out
    if "panels" in table:
        raise _fail(path, "[plot] panels", "is for kind = \"lines\"")
    others = [n for n in numeric if n != x]
    if not others:
        raise _fail(path, "[plot] kind", "a map needs two numeric axes")
    y = table.get("y", others[0])
    if y not in others:
        raise _fail(path, "[plot] y", f"must be the other numeric axis ({', '.join(others)})")
    variable = table.get("variable", "growth_rate")
    if variable not in MAP_VARIABLES:
        raise _fail(path, "[plot] variable", f"unknown variable {variable!r}; allowed: "
                    f"{', '.join(MAP_VARIABLES)}")
    out.update(y=y, variable=variable)
    return out


# --- building the grid ---------------------------------------------------------------


def _grid_inputs(spec: Spec, skip: str | None = None):
    """System and atmosphere keyword arguments with each axis as an array broadcasting
    along its own dimension (size 1 along the others)."""
    ndim = len(spec.axes)
    sys_kw: dict[str, Any] = dict(spec.system)
    atm_kw: dict[str, Any] = {k: v for k, v in spec.atmosphere.items() if k != "preset"}
    if "preset" in spec.atmosphere:
        atm_kw.update(SOLAR_ACTIVITY[spec.atmosphere["preset"]])
    for i, axis in enumerate(spec.axes):
        if axis.name == skip:
            continue
        shape = [1] * ndim
        shape[i] = axis.values.size
        if axis.name == "preset":
            for key in ("f107", "f107a", "ap"):
                vals = np.array([SOLAR_ACTIVITY[p][key] for p in axis.values])
                atm_kw[key] = vals.reshape(shape)
        elif axis.name in INPUTS:
            sys_kw[axis.name] = axis.values.reshape(shape)
        else:
            atm_kw[axis.name] = axis.values.reshape(shape)
    return sys_kw, atm_kw


def _make_atmosphere(spec: Spec, atm_kw: dict[str, Any]):
    if spec.model == "msis":
        return MSISAtmosphere(**atm_kw)
    kw = dict(atm_kw)
    for key in EXP_KEYS:
        kw.setdefault(key, float(getattr(ExponentialAtmosphere.note(), key)))
    return ExponentialAtmosphere(**kw)


def _try_build(spec: Spec) -> None:
    """Build the System and atmosphere from the fixed inputs, then with each axis's
    extreme values, then with the [stabilise] input, so that a non-physical value or a
    clash of inputs is reported, naming its table, before any work."""
    try:
        System.note(**spec.system)
    except (ParameterError, TypeError) as exc:
        raise SweepFileError(f"{spec.path}: [system]: {exc}") from None
    fixed_atm = {k: v for k, v in spec.atmosphere.items() if k != "preset"}
    if "preset" in spec.atmosphere:
        fixed_atm.update(SOLAR_ACTIVITY[spec.atmosphere["preset"]])
    try:
        _make_atmosphere(spec, fixed_atm)
    except (ParameterError, TypeError) as exc:
        raise SweepFileError(f"{spec.path}: [atmosphere]: {exc}") from None
    for axis in spec.axes:
        if axis.name == "preset":
            continue
        for value in (float(axis.values.min()), float(axis.values.max())):
            kw = dict(spec.system)
            akw = dict(fixed_atm)
            try:
                if axis.name in INPUTS:
                    kw[axis.name] = value
                else:
                    akw[axis.name] = value
                System.note(**kw)
                _make_atmosphere(spec, akw)
            except (ParameterError, TypeError) as exc:
                raise SweepFileError(f"{spec.path}: [axes.{axis.name}]: {exc}") from None
    if spec.stabilise:
        name = spec.stabilise["input"]
        sys_kw, _ = _grid_inputs(spec, skip=name)
        kw = {k: float(np.ravel(v)[0]) if isinstance(v, np.ndarray) else v
              for k, v in sys_kw.items()}
        try:
            System.note(**{**kw, name: spec.stabilise["min"]})
        except (ParameterError, TypeError) as exc:
            raise SweepFileError(f"{spec.path}: [stabilise] input = {name!r}: {exc}") from None


# --- computing -------------------------------------------------------------------------


def compute(spec: Spec, quiet: bool = True):
    """Evaluate a parsed sweep: the operating point, the Note's groups, stability and
    (with [stabilise]) the critical input at every grid point, as an xarray Dataset."""
    import xarray as xr

    from .. import __version__
    from .critical import critical_input
    from .operating_point import operating_point

    dims = tuple(a.name for a in spec.axes)
    shape = tuple(a.values.size for a in spec.axes)
    sys_kw, atm_kw = _grid_inputs(spec)
    system = System.note(**sys_kw)
    atmosphere = _make_atmosphere(spec, atm_kw)
    if not quiet:
        print(f"{spec.name}: {math.prod(shape)} operating points "
              f"({' x '.join(f'{d} {n}' for d, n in zip(dims, shape))}), "
              f"{'NRLMSIS' if spec.model == 'msis' else 'exponential'} atmosphere")
    op = operating_point(system, atmosphere)
    p = op.params
    derived = _derived(p)
    full = lambda v: np.broadcast_to(np.asarray(v, dtype=float), shape)  # noqa: E731
    s = system.broadcast()
    variables: dict[str, tuple[Any, dict[str, str]]] = {}

    def put(name, value, unit, long_name, dtype=None):
        arr = np.broadcast_to(np.asarray(value), shape)
        if dtype is not None:
            arr = arr.astype(dtype)
        variables[name] = (np.array(arr), {"units": unit, "long_name": long_name})

    for name in ("lam", "ea_m", "rho_cds_m", "radius", "omega", "omega_earth", "l0"):
        put(name, full(getattr(p, name)), PARAM_UNITS[name], PARAM_LONG_NAMES[name])
    put("sub_altitude", full(op.sub_altitude), "m", "subsatellite steady-state altitude h_s")
    put("density", full(op.density), "kg/m³", "density ρ_s at the subsatellite")
    put("residual", full(op.residual), "m", "h_s - h_main - X_s(ρ(h_s)) at the solution")
    put("status", np.broadcast_to(np.asarray(op.status), shape), "",
        "operating-point status: " + "; ".join(f"{k} {v}" for k, v in STATUS_MEANING.items()),
        np.int32)
    put("valid", np.broadcast_to(np.asarray(op.valid), shape), "", "operating point found",
        bool)
    for name in ("altitude", "mass", "cd", "area", "ea"):
        if name in dims:
            continue
        value = s.altitude if name == "altitude" else getattr(s, name)
        unit, meaning, _, _ = INPUTS[name]
        put(name, full(value), unit, meaning)
    put("growth_rate", derived["growth_rate"], "1/s", "growth rate of the least stable mode")
    put("frequency", derived["frequency"], "rad/s", "frequency of the least stable mode")
    put("stable", derived["stable"], "", "asymptotically stable (Routh-Hurwitz)", bool)
    put("lambda_crit", derived["lambda_crit"], "1/m", "exact critical density gradient λ*")
    put("lambda_crit_approx", derived["lambda_crit_approx"], "1/m",
        "the Note's approximate criterion, right-hand side of Eq. (21)")
    put("margin", derived["lambda_crit"] - full(p.lam), "1/m",
        "stability margin λ* - λ (positive: stable)")
    put("x_s", derived["x_s"], "m", "steady-state vertical offset X_s")
    put("z_s", derived["z_s"], "m", "steady-state along-track offset Z_s")
    put("l_s", derived["l_s"], "m", "stretched tether length l_s")
    put("strain", derived["strain"], "1", "tether strain ε")
    if spec.model == "msis":
        for key in ("f107", "f107a", "ap"):
            if key not in dims:
                put(key, full(atmosphere_field(atmosphere, key)), _EXTRA_UNITS[key],
                    _EXTRA_MEANING[key])

    if spec.stabilise:
        name = spec.stabilise["input"]
        if not quiet:
            print(f"{spec.name}: bisecting {name} in [{spec.stabilise['min']:g}, "
                  f"{spec.stabilise['max']:g}] {INPUTS[name][0]} for the stability boundary")
        sk, ak = _grid_inputs(spec, skip=name)
        crit_atm = _make_atmosphere(spec, ak)
        crit = critical_input(lambda v: System.note(**{**sk, name: v}), crit_atm,
                              spec.stabilise["min"], spec.stabilise["max"])
        unit, meaning, _, _ = INPUTS[name]
        put(f"{name}_crit", crit.value, unit,
            f"{meaning} on the exact stability boundary (operating point re-solved)")
        put(f"{name}_crit_found", crit.found, "", "a boundary was found in the bracket", bool)
        put(f"{name}_crit_stable_above", crit.stable_above, "",
            f"larger {name} is the stable side", bool)
        crit_system = System.note(**{**sk, name: np.where(crit.found, crit.value, 1.0)})
        ea_m = np.where(crit.found, np.asarray(crit_system.broadcast().ea_m), np.nan)
        put("ea_m_crit", ea_m, "N/kg", f"EA/m of the system at {name}_crit")

    coords = {}
    for axis in spec.axes:
        if axis.name == "preset":
            coords[axis.name] = (axis.name, axis.values, {"long_name": "solar-activity preset"})
        else:
            unit = INPUTS[axis.name][0] if axis.name in INPUTS else _EXTRA_UNITS[axis.name]
            meaning = INPUTS[axis.name][1] if axis.name in INPUTS else _EXTRA_MEANING[axis.name]
            coords[axis.name] = (axis.name, axis.values, {"units": unit, "long_name": meaning})
    data_vars = {k: (dims, v, attrs) for k, (v, attrs) in variables.items()}
    ds = xr.Dataset(data_vars, coords=coords)
    ds.attrs.update(_attrs(spec, system, atmosphere, __version__))
    return ds


def _core(p):
    import jax

    from .._equilibrium.steady_state import equilibrium
    from .._spectrum.quartic import least_stable_mode
    from .._stability.routh_hurwitz import is_stable, lambda_crit, lambda_crit_approx

    global _CORE_JIT
    if _CORE_JIT is None:
        def core(p):
            mode = least_stable_mode(p)
            eq = equilibrium(p)
            return dict(growth_rate=mode.growth_rate, frequency=mode.frequency,
                        stable=is_stable(p), lambda_crit=lambda_crit(p),
                        lambda_crit_approx=lambda_crit_approx(p), x_s=eq.X, z_s=eq.Z,
                        l_s=eq.l, strain=eq.strain)

        _CORE_JIT = jax.jit(core)
    return _CORE_JIT(p)


_CORE_JIT = None


def _derived(p) -> dict[str, np.ndarray]:
    """Stability results of the core at every point, on a flat batch padded to a power
    of two (few compilations across sweeps of different sizes)."""
    import jax

    from .._model.params import Params
    from .operating_point import pad_size

    p = p.broadcast()
    shape = p.shape
    size = math.prod(shape)
    n = pad_size(size)

    def flat(v):
        v = np.asarray(v, dtype=np.float64).reshape(size)
        return np.concatenate([v, np.full(n - size, np.nan)])

    out = _core(Params(*(flat(v) for v in p.tree_flatten()[0])))
    out = jax.tree.map(np.asarray, out)
    return {k: v[:size].reshape(shape) for k, v in out.items()}


def atmosphere_field(atmosphere, key):
    return np.asarray(getattr(atmosphere, key), dtype=float)


def _attrs(spec: Spec, system: System, atmosphere, version: str) -> dict[str, Any]:
    attrs: dict[str, Any] = {
        "title": spec.name,
        "sweep_name": spec.name,
        "description": spec.description,
        "sweep_file": str(spec.path),
        "tetherjax_version": version,
        "atmosphere_model": spec.model,
        "defaults": "inputs not in [system] or [axes] are the Note's hardware "
                    "(tetherjax.System.note): "
                    + ", ".join(f"{k} = {v:g}" for k, v in NOTE_HARDWARE.items()),
    }
    for key, value in spec.system.items():
        attrs[f"system_{key}"] = value
    for key, value in spec.atmosphere.items():
        attrs[f"atmosphere_{key}"] = value if not isinstance(value, bool) else int(value)
    attrs.update({k: v for k, v in atmosphere.describe().items() if k not in attrs})
    try:
        attrs["sweep_file_contents"] = spec.path.read_text()
    except OSError:  # parsed data given without its file
        pass
    if spec.stabilise:
        attrs["stabilise"] = (f"{spec.stabilise['input']} in [{spec.stabilise['min']:g}, "
                              f"{spec.stabilise['max']:g}]")
    return attrs


# --- plotting --------------------------------------------------------------------------


def _display(name: str) -> tuple[float, str]:
    if name in _DISPLAY:
        return _DISPLAY[name]
    unit = INPUTS[name][0] if name in INPUTS else _EXTRA_UNITS.get(name, "")
    return 1.0, unit


def _label(name: str) -> str:
    scale, unit = _display(name)
    meaning = INPUTS[name][1] if name in INPUTS else _EXTRA_MEANING.get(name, name)
    return f"{meaning} ({unit})" if unit and unit != "1" else meaning


def plot(spec: Spec, ds, path: Path) -> Path:
    """Draw the sweep's figure (PNG) and return its path."""
    from matplotlib.figure import Figure

    if spec.plot["kind"] == "lines":
        fig = _plot_lines(Figure, spec, ds)
    else:
        fig = _plot_map(Figure, spec, ds)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def _hue_series(spec: Spec, ds):
    x = spec.plot["x"]
    hue = spec.plot.get("hue")
    if hue is None:
        return [(None, ds)]
    return [(str(v.values) if hue == "preset" else f"{hue} = {_fmt(hue, float(v))}",
             ds.sel({hue: v})) for v in ds[hue]]


def _fmt(name: str, value: float) -> str:
    scale, unit = _display(name)
    return f"{value / scale:g} {unit}".strip()


def _title(spec: Spec, ds) -> str:
    atm = ("NRLMSIS 2.1" if spec.model == "msis" else "exponential atmosphere")
    if spec.model == "msis" and "preset" in spec.atmosphere:
        atm += f", {spec.atmosphere['preset']}"
    return f"{spec.name}: {atm}" + (f"\n{spec.description}" if spec.description else "")


def _plot_lines(Figure, spec: Spec, ds):
    panels = spec.plot["panels"]
    x = spec.plot["x"]
    xs, _ = _display(x)
    heights = [0.5 if p == "stable" else 1.0 for p in panels]
    fig = Figure(figsize=(8.0, 1.2 + 2.3 * sum(heights)), layout="constrained")
    axs = fig.subplots(len(panels), 1, sharex=True, squeeze=False,
                       gridspec_kw={"height_ratios": heights})[:, 0]
    series = _hue_series(spec, ds)
    colors = [f"C{i}" for i in range(len(series))]
    for ax, panel in zip(axs, panels):
        if panel == "stable":
            _panel_stable(ax, series, x, xs)
            continue
        for (label, sub), color in zip(series, colors):
            xv = sub[x].values / xs
            if panel == "lam":
                ax.plot(xv, sub["lam"].values, color=color, label=label)
                ax.plot(xv, sub["lambda_crit"].values, color=color, ls="--")
            elif panel == "growth_rate":
                ax.plot(xv, sub["growth_rate"].values, color=color, label=label)
            elif panel == "critical":
                name = spec.stabilise["input"]
                scale, _ = _display(name)
                ax.plot(xv, sub[f"{name}_crit"].values / scale, color=color, label=label)
            elif panel == "sub_altitude":
                ax.plot(xv, sub["sub_altitude"].values / 1e3, color=color, label=label)
            elif panel == "rho_cds_m":
                ax.plot(xv, sub["rho_cds_m"].values, color=color, label=label)
        _decorate(ax, panel, spec, ds, series)
    axs[-1].set_xlabel(_label(x))
    fig.suptitle(_title(spec, ds), fontsize=10)
    return fig


def _panel_stable(ax, series, x, xs):
    """One row per hue value: green where stable, red where unstable, grey where no
    operating point exists."""
    from matplotlib.patches import Patch

    for row, (label, sub) in enumerate(series):
        xv = sub[x].values / xs
        edges = _cell_edges(xv)
        stable = sub["stable"].values
        valid = sub["valid"].values
        color = np.where(~valid, "0.75", np.where(stable, "tab:green", "tab:red"))
        for i in range(xv.size):
            ax.fill_between([edges[i], edges[i + 1]], row - 0.4, row + 0.4, color=color[i],
                            lw=0)
    ax.set_yticks(range(len(series)))
    ax.set_yticklabels([label or "" for label, _ in series])
    ax.set_ylim(-0.6, len(series) - 0.4)
    ax.legend(handles=[Patch(color="tab:green", label="stable"),
                       Patch(color="tab:red", label="unstable"),
                       Patch(color="0.75", label="no operating point")],
              loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False)
    ax.set_title("stability of the in-plane swinging (exact Routh-Hurwitz)", fontsize=9)


def _cell_edges(x: np.ndarray) -> np.ndarray:
    if x.size == 1:
        return np.array([x[0] - 0.5, x[0] + 0.5])
    mid = 0.5 * (x[1:] + x[:-1])
    return np.concatenate([[x[0] - (mid[0] - x[0])], mid, [x[-1] + (x[-1] - mid[-1])]])


def _decorate(ax, panel, spec: Spec, ds, series):
    if panel == "lam":
        from matplotlib.lines import Line2D

        ax.set_yscale("log")
        handles, labels = ax.get_legend_handles_labels()
        handles += [Line2D([], [], color="k", label="λ at the subsatellite"),
                    Line2D([], [], color="k", ls="--", label="λ* (exact)")]
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8,
                  frameon=False)
        ax.set_ylabel("λ = -d ln ρ/dh (1/m)")
        ax.set_title("λ at the subsatellite (solid) vs exact critical λ* (dashed): "
                     "unstable where solid > dashed", fontsize=9)
    elif panel == "growth_rate":
        ax.axhline(0.0, color="k", lw=0.8)
        # Symmetric log: growth rates span many decades (drag, hence damping and growth,
        # falls exponentially with altitude) and their sign is the point.
        g = np.abs(ds["growth_rate"].values)
        g = g[np.isfinite(g) & (g > 0)]
        linthresh = 10.0 ** np.clip(np.floor(np.log10(g.min())), -14, -6) if g.size else 1e-9
        from matplotlib.ticker import FixedLocator

        ax.set_yscale("symlog", linthresh=linthresh, linscale=0.6)
        if g.size:  # every other decade from 100 × linthresh up, and 0
            k0 = round(math.log10(linthresh)) + 2
            pos = [10.0**k for k in range(k0, math.floor(math.log10(g.max())) + 1, 2)]
            ax.yaxis.set_major_locator(FixedLocator([-v for v in pos[::-1]] + [0.0] + pos))
        for rate, text in ((1.0 / 86400.0, "e-folding in 1 day"),
                           (1.0 / 3.15576e7, "e-folding in 1 year")):
            if g.size and g.min() < rate < g.max():
                ax.axhline(rate, color="0.4", ls=":", lw=0.9)
                ax.annotate(text, (0.99, rate), xycoords=("axes fraction", "data"),
                            ha="right", va="bottom", fontsize=7, color="0.3")
        if g.size:
            vals = ds["growth_rate"].values[np.isfinite(ds["growth_rate"].values)]
            ax.set_ylim(min(float(vals.min()) * 3.0, -linthresh), max(float(vals.max()) * 3.0,
                                                                       linthresh))
        ax.set_ylabel("growth rate (1/s)")
        ax.set_title("growth rate of the least stable mode (> 0: swinging grows; "
                     f"symmetric log, linear within ±{linthresh:.0e})", fontsize=9)
    elif panel == "critical":
        name = spec.stabilise["input"]
        scale, unit = _display(name)
        ax.set_yscale("log")
        ax.set_ylabel(f"critical {_SYMBOL.get(name, name)} ({unit})")
        current = _current_value(spec, ds, name)
        mass = np.unique(ds["mass"].values) if "mass" in ds.data_vars else np.array([])
        if name == "ea" and mass.size == 1:
            m = float(mass[0])
            sec = ax.secondary_yaxis("right", functions=(lambda v: v * scale / m,
                                                         lambda v: v * m / scale))
            sec.set_ylabel("EA/m (N/kg)")
            from matplotlib.ticker import FuncFormatter

            sec.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            sec.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
        if current is not None:
            ax.axhline(current / scale, color="k", ls=":", lw=1.2,
                       label=f"this system: {current / scale:.3g} {unit}")
        above = bool(np.nanmean(ds[f"{name}_crit_stable_above"].values) > 0.5)
        ax.set_title(f"{INPUTS[name][1]} on the stability boundary: stable "
                     f"{'above' if above else 'below'} the curve", fontsize=9)
    elif panel == "sub_altitude":
        ax.set_ylabel("subsatellite altitude (km)")
    elif panel == "rho_cds_m":
        ax.set_yscale("log")
        ax.set_ylabel("ρ_s C_D S/m (1/m)")
        ax.axhline(2e-9, color="k", ls=":", lw=1.0, label="the Note: 2e-9")
    handles, labels = ax.get_legend_handles_labels()
    if handles and panel != "lam":
        shift = 1.13 if panel == "critical" and spec.stabilise["input"] == "ea" else 1.0
        ax.legend(loc="upper left", bbox_to_anchor=(shift, 1.0), fontsize=8, frameon=False)
    ax.grid(True, alpha=0.3)


def _current_value(spec: Spec, ds, name: str) -> float | None:
    if name in spec.system:
        return spec.system[name]
    if name in ds.data_vars and np.ndim(ds[name].values):
        vals = np.unique(ds[name].values[np.isfinite(ds[name].values)])
        return float(vals[0]) if vals.size == 1 else None
    if name in NOTE_HARDWARE and not _overridden(spec, name):
        return NOTE_HARDWARE[name]
    if name == "ea" and not _overridden(spec, "youngs_modulus"):
        return NOTE_HARDWARE["youngs_modulus"] * math.pi * NOTE_HARDWARE["tether_diameter"] ** 2 / 4
    return None


def _overridden(spec: Spec, name: str) -> bool:
    return name in spec.system or any(a.name == name for a in spec.axes)


def _plot_map(Figure, spec: Spec, ds):
    from matplotlib.colors import LogNorm, SymLogNorm
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    x, y, var = spec.plot["x"], spec.plot["y"], spec.plot["variable"]
    xs, _ = _display(x)
    ys, yunit = _display(y)
    sub = ds.transpose(y, x)
    xv, yv = sub[x].values / xs, sub[y].values / ys
    z = sub[var].values
    fig = Figure(figsize=(8.5, 5.8), layout="constrained")
    ax = fig.subplots()
    finite = z[np.isfinite(z)]
    if var in ("growth_rate", "margin"):
        # Growth rates span many decades (drag falls exponentially with altitude): a
        # symmetric-log colour scale shows their sign and their order of magnitude.
        mags = np.abs(finite[finite != 0])
        big = float(mags.max()) if mags.size else 1.0
        small = max(float(np.percentile(mags, 5)) if mags.size else big * 1e-6, big * 1e-9)
        norm = SymLogNorm(linthresh=small, vmin=-big, vmax=big, base=10)
        mesh = ax.pcolormesh(xv, yv, z, cmap="RdBu_r", norm=norm, shading="nearest")
    else:
        positive = finite[finite > 0]
        norm = LogNorm(positive.min(), positive.max()) if positive.size else None
        mesh = ax.pcolormesh(xv, yv, z, cmap="viridis", norm=norm, shading="nearest")
    units = {"growth_rate": "1/s", "lam": "1/m", "lambda_crit": "1/m", "rho_cds_m": "1/m",
             "sub_altitude": "m", "margin": "1/m"}
    bar = fig.colorbar(mesh, ax=ax, label=f"{ds[var].attrs.get('long_name', var)} "
                       f"({units[var]})" + (", red: grows" if var == "growth_rate" else ""))
    if isinstance(norm, SymLogNorm):
        top = math.floor(math.log10(norm.vmax))
        low = math.ceil(math.log10(norm.linthresh))
        pos = [10.0**k for k in range(top, low - 1, -2)]
        bar.set_ticks(sorted([-v for v in pos] + [0.0] + pos))
    handles: list[Any] = []
    labels: list[str] = []
    invalid = ~sub["valid"].values
    if invalid.any():
        ax.contourf(xv, yv, invalid.astype(float), levels=[0.5, 1.5], colors="0.8",
                    hatches=["//"])
        handles.append(Patch(facecolor="0.8", hatch="//"))
        labels.append("no operating point")
    # The boundary as the zero of the continuous margin λ* - λ (linear interpolation
    # between grid points), not the staircase of the boolean flag.
    margin = np.where(np.isfinite(sub["margin"].values), sub["margin"].values, np.nan)
    if np.nanmin(margin) < 0 < np.nanmax(margin):
        ax.contour(xv, yv, margin, levels=[0.0], colors="k", linewidths=2.4)
        handles.append(Line2D([], [], color="k", lw=2.4))
        labels.append("stability boundary λ = λ* (contour)")
    if spec.stabilise and spec.stabilise["input"] == y:
        crit = sub[f"{y}_crit"].values[0] / ys
        ax.plot(xv, crit, color="w", ls="--", lw=1.2)
        handles.append((Line2D([], [], color="k", lw=2.4),
                        Line2D([], [], color="w", ls="--", lw=1.2)))
        labels.append(f"critical {_SYMBOL.get(y, y)} by bisection (white dashes)")
    note = NOTE_HARDWARE.get(y)
    if y == "ea":
        note = 1e4
    if note is not None and yv.min() <= note / ys <= yv.max():
        ax.axhline(note / ys, color="k", ls=":", lw=1.2)
        handles.append(Line2D([], [], color="k", ls=":", lw=1.2))
        labels.append(f"the Note: {note / ys:g} {yunit}")
    if np.all(np.diff(yv) > 0) and yv[0] > 0 and yv[-1] / yv[0] > 8:
        ax.set_yscale("log")
        from matplotlib.ticker import FuncFormatter

        plain = FuncFormatter(lambda v, _: f"{v:g}")
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_formatter(plain)
    from matplotlib.legend_handler import HandlerTuple

    ax.legend(handles, labels, loc="upper right", fontsize=8, framealpha=0.9,
              facecolor="0.8", handler_map={tuple: HandlerTuple(ndivide=None, pad=0)})
    ax.set_xlabel(_label(x))
    ax.set_ylabel(_label(y))
    ax.set_title(_title(spec, ds), fontsize=10)
    return fig


# --- entry point -----------------------------------------------------------------------


def run_sweep_file(path: str | Path, data: dict, out_dir: str | Path, quiet: bool = False):
    """Run a physical sweep file (the ``tetherjax sweep`` loader delegates files with a
    ``[system]`` or ``[atmosphere]`` table here).

    Args:
        path: the file (for messages and the default name).
        data: its parsed TOML.
        out_dir: where the PNG goes (the caller writes ``NAME.nc`` from the dataset).
        quiet: no progress lines.

    Returns:
        ``(dataset, png_path)``.

    Raises:
        SweepFileError (a ValueError): a mistake in the file, as one line naming the
        file, the key and what is allowed.
    """
    spec = parse_spec(path, data)
    ds = compute(spec, quiet=quiet)
    png = plot(spec, ds, Path(out_dir) / f"{spec.name}.png")
    return ds, png
