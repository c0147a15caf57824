"""Sweep files over physical inputs: the part of the one sweep-file schema
(``tetherjax sweep --schema``) that a file with an ``[atmosphere]`` table uses.

Such a file sweeps System and atmosphere inputs instead of the Note's groups; it runs
through the same engine, tiles, stores, sharding and dry runs as every sweep, through
the input map :class:`tetherjax.SystemInputs` (System + atmosphere -> Params inside the
jitted tiles).  The differences from a sweep of the Note's groups::

    [fixed]             # fixed physical inputs (SI); unlisted ones: the Note's hardware
    mass = 500.0        # any input of tetherjax.System: altitude, radius, mass, cd, area,
                        # body_area, tether_diameter, drag_length, l0, ea, youngs_modulus,
                        # omega, omega_earth, mu, earth_radius, min_altitude

    [atmosphere]        # its presence makes the sweep physical
    model = "msis"      # "msis" (NRLMSIS 2.1, default) or "exponential"
    preset = "solar-min"          # msis: a preset, or f107 / f107a / ap;
    date = "2000-03-20T12:00:00"  #   also lat, lon (deg), orbit_average, version
    # exponential: rho0, scale_height, h0, or preset = "note"

    [axes.preset]       # axes: System inputs, or preset/f107/f107a/ap/lat/lon (msis),
    values = ["solar-min", "solar-max"]     # rho0/scale_height/h0 (exponential)

    [stabilise]         # optional: the critical value of one input (exact boundary)
    input = "ea"
    min = 1e3           # bisection bracket, in the input's unit
    max = 1e8

    [plot]              # optional (no figure for a sweep over presets only)
    kind = "lines"      # "lines" (x plus at most one more axis) or "map" (two axes)
    x = "altitude"
    rows = ["stable", "lam", "growth_rate", "critical"]     # lines
    quantity = "growth_rate"                                # map

Every table and key is checked strictly; a mistake is a
:class:`~tetherjax.SweepFileError` naming the file, the key and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from .._model.params import ParameterError
from .._physics.atmosphere import SOLAR_ACTIVITY, ExponentialAtmosphere
from .._physics.inputs import SystemInputs, preset_index
from .._physics.msis import MSISAtmosphere
from .._physics.system import INPUTS, System
from .errors import SweepFileError

TOP_KEYS = ("name", "description", "quantities", "fixed", "atmosphere", "axes", "stabilise",
            "plot")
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
_NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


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
    quantities: tuple[str, ...] | None = None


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

    system = _table(path, data, "fixed")
    _unknown(path, "[fixed]", system, tuple(INPUTS))
    system = {k: _number(path, f"[fixed] {k}", v) for k, v in system.items()}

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
    quantities = None
    if "quantities" in data:
        raw = data["quantities"]
        known = _quantity_names(stabilise)
        if not isinstance(raw, list) or not raw or any(q not in known for q in raw):
            raise _fail(path, "quantities", f"must be a non-empty list of {', '.join(known)}")
        quantities = tuple(dict.fromkeys(raw))
    spec = Spec(path, name, description, system, model, atm_inputs, tuple(axes), stabilise, plot,
                quantities)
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
            raise _fail(path, f"[axes.{a.name}]", f"{a.name} is also fixed in [fixed]")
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
    _unknown(path, "[plot]", table, ("kind", "x", "y", "rows", "quantity"))
    numeric = [a.name for a in axes if a.name != "preset"]
    names = [a.name for a in axes]
    if len(axes) > 2:
        raise _fail(path, "[axes]", f"{len(axes)} axes; the plot shows at most 2")
    if not numeric and not table:
        # Only categorical axes (presets): nothing to draw against; NAME.nc only.
        return {"kind": None}
    kind = table.get("kind", "map" if len(numeric) == 2 else "lines")
    if kind not in PLOT_KINDS:
        raise _fail(path, "[plot] kind", f"unknown kind {kind!r}; kinds: {', '.join(PLOT_KINDS)}")
    x = table.get("x", numeric[0] if numeric else None)
    if x not in numeric:
        raise _fail(path, "[plot] x", f"must be a numeric axis ({', '.join(numeric) or 'none'})")
    out: dict[str, Any] = {"kind": kind, "x": x}
    if kind == "lines":
        for key in ("y", "quantity"):
            if key in table:
                raise _fail(path, f"[plot] {key}", "is for kind = \"map\"")
        panels = table.get("rows", ["stable", "lam", "growth_rate"]
                           + (["critical"] if stabilise else []))
        if not isinstance(panels, list) or not panels:
            raise _fail(path, "[plot] rows", f"must be a non-empty list of {', '.join(PANELS)}")
        for p in panels:
            if p not in PANELS:
                raise _fail(path, "[plot] rows", f"unknown row {p!r}; rows: "
                            f"{', '.join(PANELS)}")
        if "critical" in panels and not stabilise:
            raise _fail(path, "[plot] rows", "the critical row needs a [stabilise] table")
        out["panels"] = panels
        out["hue"] = next((n for n in names if n != x), None)
        return out
    if "rows" in table:
        raise _fail(path, "[plot] rows", "is for kind = \"lines\"")
    others = [n for n in numeric if n != x]
    if not others:
        raise _fail(path, "[plot] kind", "a map needs two numeric axes")
    y = table.get("y", others[0])
    if y not in others:
        raise _fail(path, "[plot] y", f"must be the other numeric axis ({', '.join(others)})")
    variable = table.get("quantity", "growth_rate")
    if variable not in MAP_VARIABLES:
        raise _fail(path, "[plot] quantity", f"unknown quantity {variable!r}; allowed: "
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
        raise SweepFileError(f"{spec.path}: [fixed]: {exc}") from None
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




# --- into the engine -----------------------------------------------------------------


def _quantity_names(stabilise) -> tuple[str, ...]:
    from .grid import QUANTITY_META
    from .._physics.inputs import InputMap

    crit = None if not stabilise else (stabilise["input"], stabilise["min"], stabilise["max"])
    return tuple(QUANTITY_META) + tuple(InputMap("msis", (), crit).quantities())


def fixed_atmosphere(spec: Spec):
    """The atmosphere of the file's fixed [atmosphere] inputs."""
    fixed_atm = {k: v for k, v in spec.atmosphere.items() if k != "preset"}
    if "preset" in spec.atmosphere:
        fixed_atm.update(SOLAR_ACTIVITY[spec.atmosphere["preset"]])
    return _make_atmosphere(spec, fixed_atm)


def engine_inputs(spec: Spec) -> SystemInputs:
    """The input map of a physical sweep file."""
    crit = None
    if spec.stabilise:
        crit = (spec.stabilise["input"], spec.stabilise["min"], spec.stabilise["max"])
    return SystemInputs(fixed_atmosphere(spec), critical=crit)


def engine_axes(spec: Spec) -> dict[str, np.ndarray]:
    """The axes as float arrays, in dimension order; a preset axis as indices into
    :data:`~tetherjax.SOLAR_ACTIVITY` (its names become the coordinate's labels)."""
    return {a.name: (preset_index(list(a.values)) if a.name == "preset" else a.values)
            for a in spec.axes}


def labels(spec: Spec) -> dict[str, list[str]]:
    """Coordinate labels of index axes: {"preset": [names]}."""
    return {a.name: [str(v) for v in a.values] for a in spec.axes if a.name == "preset"}


def attrs(spec: Spec) -> dict[str, Any]:
    """Global attributes of a physical sweep's Dataset, beside the engine's."""
    out: dict[str, Any] = {"atmosphere_model": spec.model}
    for key, value in spec.atmosphere.items():
        out[f"atmosphere_{key}"] = value if not isinstance(value, bool) else int(value)
    if spec.stabilise:
        out["stabilise"] = (f"{spec.stabilise['input']} in [{spec.stabilise['min']:g}, "
                            f"{spec.stabilise['max']:g}]")
    out["defaults"] = engine_inputs(spec).defaults_text()
    return out


def critical_altitudes(ds: "Any", most: int = 8) -> list[str]:
    """Summary lines: the main-satellite altitudes where the stability changes along
    the ``altitude`` axis, one line per series of the other axes (at most ``most``).

    Between neighbouring grid altitudes whose verdicts differ (both with a steady
    state), the altitude is where the margin λ* − λ, interpolated linearly, is zero;
    its error is below the grid spacing.  No line without an altitude axis."""
    if "altitude" not in ds.dims or "stable" not in ds or "margin" not in ds:
        return []
    others = [d for d in ds.dims if d != "altitude"]
    stable = ds["stable"].transpose("altitude", *others).values
    valid = ds["valid"].transpose("altitude", *others).values
    margin = ds["margin"].transpose("altitude", *others).values
    h = ds["altitude"].values
    series = list(np.ndindex(*stable.shape[1:]))
    lines = []
    for index in series[:most]:
        s, v, m = stable[(slice(None),) + index], valid[(slice(None),) + index], margin[(slice(None),) + index]
        found = []
        for i in range(len(h) - 1):
            if v[i] and v[i + 1] and s[i] != s[i + 1]:
                t = m[i] / (m[i] - m[i + 1]) if np.isfinite(m[i] - m[i + 1]) and m[i] != m[i + 1] else 0.5
                at = h[i] + min(max(t, 0.0), 1.0) * (h[i + 1] - h[i])
                found.append(f"{at / 1e3:.4g} km (stable {'above' if s[i + 1] else 'below'})")
        where = ", ".join(f"{d} = {ds[d].values[k]}" for d, k in zip(others, index))
        text = ", ".join(found) if found else (
            "none: stable at every altitude" if v.all() and s.all() else
            "none: unstable at every altitude" if v.all() and not s.any() else
            "none on the grid")
        lines.append(f"  critical altitude{'s' if len(found) > 1 else ''}"
                     f"{' (' + where + ')' if where else ''}: {text}")
    if len(series) > most:
        lines.append(f"  ... and {len(series) - most:,} more series (the NetCDF has them all)")
    return lines
