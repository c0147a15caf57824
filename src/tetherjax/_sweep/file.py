"""Sweep files: a parameter sweep and its map described in TOML (schema: ``tetherjax sweep --schema``).

    name = "paper-lambda-ea"
    [fixed]                 # Params fields held constant; the rest take the Note's values
    rho_cds_m = 2e-9
    [axes.lam]              # one table per swept field, in dimension order
    start = 1e-6
    stop = 1e-3
    num = 300
    spacing = "log"         # or "linear" (the default)
    [axes.ea_m]
    values = [5.0, 10.0, 20.0, 50.0]
    [plot]
    x = "ea_m"
    y = "lam"
    quantity = "growth_rate"

Every mistake is reported as a :class:`SweepFileError` naming the file, the key and
what is allowed.  A file with an ``[atmosphere]`` table sweeps physical inputs (System
and atmosphere) instead of the Note's groups: :mod:`tetherjax._sweep.physical` parses
its part of the schema, and it runs through the same engine with the input map
:class:`tetherjax.SystemInputs`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from .._files.reader import Checker, read_toml, suggestion
from .._files.reader import kind as _kind
from .._output.atomic import check_writable_folder as _writable_folder
from .._output.maps import MAX_PANELS, default_axes
from .._output.maps import _edges as _cell_edges
from .._model.params import _RANGES, FIELDS, UNITS, _range_text
from .engine import QUANTITIES
from .grid import infer_spacing

if TYPE_CHECKING:  # pragma: no cover
    import xarray as xr

TOP_KEYS = ("name", "description", "quantities", "fixed", "axes", "plot", "atmosphere")
AXIS_KEYS = ("start", "stop", "num", "spacing", "values")
PLOT_KEYS = ("x", "y", "quantity", "slice", "panels")
SPACINGS = ("linear", "log")
DELEGATE_TABLES = ("atmosphere",)
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


MAX_AXIS_SIZE = 10**8
"""Most values on one axis (800 MB as float64): more is refused before it is built."""

MAX_GRID_POINTS = 10**13
"""Most grid points of a sweep (a store of 10^13 points has some 10^7 blocks); more is
refused while the file is read.  In-memory sweeps must also fit the memory
available, see :func:`check_destinations_and_memory`."""


from .errors import SweepFileError  # noqa: E402  (the one SweepFileError, re-exported)


@dataclasses.dataclass(frozen=True)
class PlotSpec:
    """The map to draw: ``x``, ``y`` axes (``y`` None for a 1-D sweep), ``quantity``,
    ``slice`` ({axis: value}, nearest value) and the most ``panels`` for a third axis."""

    x: str
    y: str | None
    quantity: str
    slice: dict[str, float]
    panels: int


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file."""

    name: str
    path: Path
    text: str
    description: str
    fixed: dict[str, float]
    axes: dict[str, np.ndarray]
    spacing: dict[str, str]
    quantities: tuple[str, ...] | None
    plot: Any  # PlotSpec; for a physical sweep its parsed file (tetherjax._sweep.physical.Spec)
    inputs: Any = None  # the input map of a physical sweep (tetherjax.SystemInputs)
    labels: dict[str, list[str]] = dataclasses.field(default_factory=dict)  # index axes
    attrs: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def n_points(self) -> int:
        return math.prod(a.size for a in self.axes.values())


@dataclasses.dataclass(frozen=True)
class SweepRun:
    """What :func:`run_sweep_file` produced: the Dataset, the files written and the
    time the sweep took (seconds, compilation included).  With a store, ``nc_path``
    is the store's path and ``dataset`` the store opened lazily."""

    dataset: "xr.Dataset"
    nc_path: Path
    png_path: Path | None
    seconds: float
    store: Path | None = None  # the Zarr store, when the results went there (no NetCDF)
    devices: int = 1
    points_computed: int | None = None  # by this run (a resumed store had the rest)
    replaced: tuple[Path, ...] = ()  # output files that existed and were replaced
    write_seconds: float | None = None  # writing NetCDF and drawing the map, after the sweep
    axes: tuple[str, ...] = ()  # the sweep file's axes, in its order (that of every summary)


# --------------------------------------------------------------------------- reading


def read_sweep_toml(path: str | Path) -> tuple[str, dict[str, Any]]:
    """The file's text and its parsed TOML, read by the one strict reader
    (:func:`tetherjax._files.reader.read_toml`: at most 1 MiB, UTF-8, TOML, not nested
    too deeply), every failure a SweepFileError naming the file."""
    return read_toml(path, SweepFileError, "sweep files")


def _read(path: Path) -> tuple[str, dict[str, Any]]:
    """Read a sweep file and refuse a grid too large from its axes' sizes alone."""
    text, data = read_sweep_toml(path)
    check_grid_size(path, data)
    return text, data


def check_grid_size(path: str | Path, data: Mapping[str, Any]) -> None:
    """Refuse an axis of more than :data:`MAX_AXIS_SIZE` values or a grid of more than
    :data:`MAX_GRID_POINTS` points from the axis tables' ``num`` and ``values`` alone,
    before any axis is built (three axes of 10^8 values would take 2.4 GB to build
    only to be refused).  Tables this cannot size are left to the parser's messages."""
    c = Checker(path, SweepFileError)
    axes = data.get("axes")
    if not isinstance(axes, Mapping):
        return
    sizes = {}
    for name, table in axes.items():
        if not isinstance(table, Mapping):
            continue
        num = table.get("num")
        if isinstance(table.get("values"), list):
            sizes[name] = len(table["values"])
        elif isinstance(num, int) and not isinstance(num, bool) and num >= 1:
            if num > MAX_AXIS_SIZE:
                raise c.error(
                    f"axes.{name}.num", f"{num:,} values: an axis holds at most "
                    f"{MAX_AXIS_SIZE:,} values (the grid is their product; at most "
                    f"{MAX_GRID_POINTS:,} points)")
            sizes[name] = num
    n_points = math.prod(sizes.values())
    if n_points > MAX_GRID_POINTS:
        shape = " × ".join(f"{k} {v:,}" for k, v in sizes.items())
        raise c.error(
            "axes", f"the grid has {n_points:,} points ({shape}), more than the "
            f"{MAX_GRID_POINTS:,} a sweep can hold (block indices and markers of a store); "
            "split the sweep")


def is_system_sweep(data: Mapping[str, Any]) -> bool:
    """True for sweeps of physical inputs (a top-level [atmosphere] table)."""
    return any(key in data for key in DELEGATE_TABLES)


class SweepKind(NamedTuple):
    """Another kind of sweep file, marked by a top-level key (``model``: a user's
    :class:`tetherjax.Model`, registered by :mod:`tetherjax._sweep.model_file`)."""

    parse: Any  # (path, data, text, allow_import) -> SweepSpec
    run: Any  # (path, data, text, out_dir, quiet, chunk_size, store, devices, allow_import, client) -> SweepRun


SWEEP_KINDS: dict[str, SweepKind] = {}
"""Sweep-file kinds by their marking key.  Their modules register themselves (and
import this one), so this module never imports them: no import cycle."""


def register_sweep_kind(key: str, kind: SweepKind) -> None:
    SWEEP_KINDS[key] = kind


def _sweep_kind(data: Mapping[str, Any]) -> SweepKind | None:
    return next((kind for key, kind in SWEEP_KINDS.items() if key in data), None)


def load_sweep_file(path: str | Path, *, allow_import: bool = False) -> SweepSpec:
    """Read and validate a sweep file (see the module docstring).

    ``allow_import``: a file's ``model = "package.module:attribute"`` may import that
    module.  By default (False) a file may only name a registered model (the
    ``tetherjax.models`` entry points, the shipped models included), so that reading
    a file from someone else runs no code of theirs; see "Files from others" in the
    schema.

    Args:
        path: the sweep file (TOML; its schema: ``tetherjax sweep --schema``).
        allow_import: let a ``model = "package.module:attribute"`` import that module.

    Returns:
        The validated sweep (``name``, ``axes``, ``fixed``, ``quantities``, ``plot``, ...).

    Raises:
        SweepFileError: one line naming the file, the key and what is allowed, for any
            mistake in the file (including a grid on which no point can have a steady state).

    Examples:
        >>> import pathlib, tempfile
        >>> import tetherjax as tj
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "s.toml"
        >>> _ = path.write_text('name = "s"\\n[axes.lam]\\nstart = 1e-6\\nstop = 1e-3\\nnum = 4\\n'
        ...                     '[fixed]\\nea_m = 50.0\\n')
        >>> spec = tj.load_sweep_file(path)
        >>> print(spec.name, list(spec.axes), spec.fixed)
        s ['lam'] {'ea_m': 50.0}
    """
    path = Path(path)
    text, data = _read(path)
    kind = _sweep_kind(data)
    if kind is not None:  # e.g. a user's tetherjax.Model (tetherjax._sweep.model_file)
        return kind.parse(path, data, text, allow_import)
    return parse_sweep(data, path, text)


# --------------------------------------------------------------------------- checks


class _Checker(Checker):
    """Error messages of one sweep file, ``FILE: key: problem`` (the shared strict
    checks), and the Note's parameter names."""

    def __init__(self, path: Path) -> None:
        super().__init__(path, SweepFileError)

    def field(self, name: str, key: str) -> None:
        if name not in FIELDS:
            fields = ", ".join(FIELDS)
            raise self.error(key, f"{name!r} is not a parameter{suggestion(name, FIELDS)}; "
                                  f"parameters are {fields}")


def _parse_axis(c: _Checker, name: str, table: Any) -> tuple[np.ndarray, str]:
    key = f"axes.{name}"
    c.field(name, key)
    table = c.table(table, key)
    c.keys(table, key, AXIS_KEYS)
    spacing = table.get("spacing")
    if spacing is not None:
        spacing = c.string(spacing, f"{key}.spacing", SPACINGS)
    grid_keys = [k for k in ("start", "stop", "num") if k in table]
    if "values" in table:
        if grid_keys:
            found = ", ".join(grid_keys)
            raise c.error(
                key, f"give either values or start/stop/num, not both (found values and {found})"
            )
        raw = table["values"]
        if not isinstance(raw, list) or not raw:
            got = "an empty array" if raw == [] else _kind(raw)
            raise c.error(f"{key}.values", f"must be a non-empty array of numbers, got {got}")
        values = np.array([c.number(v, f"{key}.values[{i}]") for i, v in enumerate(raw)])
        if values.size > 1:
            steps = np.diff(values)
            if not (np.all(steps > 0) or np.all(steps < 0)):
                raise c.error(
                    f"{key}.values", "must be strictly increasing or strictly decreasing (no repeats)"
                )
        if spacing == "log" and np.any(values <= 0):
            raise c.error(f"{key}.values", 'spacing = "log" needs positive values')
        _check_range(c, name, values, f"{key}.values")
        return values, spacing or ""
    missing = [k for k in ("start", "stop", "num") if k not in table]
    if missing:
        raise c.error(
            key, f"missing {', '.join(missing)}: give start, stop and num (or values = [...])"
        )
    start = c.number(table["start"], f"{key}.start")
    stop = c.number(table["stop"], f"{key}.stop")
    num = table["num"]
    if isinstance(num, bool) or not isinstance(num, int):
        raise c.error(f"{key}.num", f"must be an integer >= 1, got {_kind(num)}")
    if num < 1:
        raise c.error(f"{key}.num", f"must be an integer >= 1, got {num}")
    if num > MAX_AXIS_SIZE:
        raise c.error(
            f"{key}.num", f"{num:,} values: an axis holds at most {MAX_AXIS_SIZE:,} values "
            f"(the grid is their product; at most {MAX_GRID_POINTS:,} points)"
        )
    if num > 1 and start == stop:
        raise c.error(
            key,
            f"start and stop are both {start!r}: the axis would not be monotonic; "
            "use num = 1 or different bounds",
        )
    spacing = spacing or "linear"
    if spacing == "log":
        if start <= 0 or stop <= 0:
            raise c.error(
                key,
                f'spacing = "log" needs start > 0 and stop > 0, got start = {start!r}, '
                f"stop = {stop!r}",
            )
        values = np.geomspace(start, stop, num)
    else:
        values = np.linspace(start, stop, num)
    _check_range(c, name, np.array([start, stop]), key)
    return values, spacing


def _in_range(name: str, v: float) -> bool:
    lo, hi, inclusive = _RANGES[name]
    return (v >= lo if inclusive else v > lo) and v < hi


def _check_range(c: _Checker, name: str, values: np.ndarray, key: str) -> None:
    """One rule for every value of a sweep file, fixed or on an axis: it must lie in
    its field's own range (``tetherjax.Params``); the coupled conditions (a steady
    state exists) are left to the sweep, which marks such points invalid."""
    if hasattr(c, "check_range"):  # a model's sweep file: the model's own ranges
        return c.check_range(name, values, key)
    for v in values:
        if not _in_range(name, float(v)):
            unit = UNITS[name]
            raise c.error(
                key, f"{float(v)!r} {unit} is outside the allowed range {_range_text(name)} {unit} "
                "(the same rule as for [fixed] values)"
            )


def _check_some_point_has_a_steady_state(c: _Checker, fixed: Mapping[str, float],
                                         axes: Mapping[str, np.ndarray]) -> None:
    """Refuse, before anything runs, a grid on which no point can have a steady state:
    EA/m > 3 ω² l0 (Eqs. (10), (12)) and Ω < ω fail at every point.  (Per point, the
    sweep marks such points invalid; a grid of nothing but those is a mistake in the
    file, most often a fixed value in the wrong unit.)"""
    from .._model.params import PAPER

    if hasattr(c, "check_range") or not set(axes) <= set(FIELDS):  # a model's sweep file
        return

    def span(name: str) -> tuple[float, float, str]:
        if name in axes:
            return float(np.min(axes[name])), float(np.max(axes[name])), f"axes.{name}"
        v = fixed.get(name, PAPER[name])
        return v, v, f"fixed.{name}" if name in fixed else "fixed"

    ea_lo, ea_hi, ea_key = span("ea_m")
    w_lo, _, w_key = span("omega")
    l0_lo, _, l0_key = span("l0")
    load = 3.0 * w_lo**2 * l0_lo
    if not ea_hi > load:
        what = "ea_m" if ea_key != "fixed" else "ea_m (the Note's value, not given)"
        raise c.error(
            ea_key if ea_key != "fixed" else (w_key if w_key != "fixed" else l0_key),
            f"{what} = {ea_hi!r} N/kg{' at most' if ea_lo != ea_hi else ''} is not above "
            f"3 ω² l0 = {load:.6g} N/kg (its smallest value on the grid): no point of the "
            "sweep has a steady state, the tether cannot hold the gravity-gradient load "
            "(Eqs. (10), (12)); check the unit of EA/m (N/kg)")
    oe_lo, _, oe_key = span("omega_earth")
    _, w_hi, _ = span("omega")
    if not oe_lo < w_hi:
        raise c.error(oe_key if oe_key != "fixed" else w_key,
                      f"omega_earth = {oe_lo!r} 1/s is not below omega = {w_hi!r} 1/s at any "
                      "point: no point of the sweep has a steady state")


def _parse_fixed(c: _Checker, fixed: Any, axes: Mapping[str, Any]) -> dict[str, float]:
    table = c.table(fixed, "fixed")
    out = {}
    for name, value in table.items():
        key = f"fixed.{name}"
        c.field(name, key)
        if name in axes:
            raise c.error(
                key, f"{name!r} is also swept ([axes.{name}]); a field is either fixed or swept"
            )
        v = c.number(value, key)
        if not _in_range(name, v):
            unit = UNITS[name]
            raise c.error(
                key, f"{v!r} {unit} is outside the allowed range {_range_text(name)} {unit}"
            )
        out[name] = v
    return out


def _parse_quantities(c: _Checker, raw: Any) -> tuple[str, ...]:
    if not isinstance(raw, list) or not raw:
        names = ", ".join(QUANTITIES)
        raise c.error("quantities", f"must be a non-empty array of names from {names}")
    out = []
    for i, q in enumerate(raw):
        out.append(c.string(q, f"quantities[{i}]", QUANTITIES))
    return tuple(dict.fromkeys(out))


def _parse_plot(
    c: _Checker, raw: Any, dims: tuple[str, ...], computed: tuple[str, ...]
) -> PlotSpec:
    table = c.table(raw, "plot") if raw is not None else {}
    c.keys(table, "plot", PLOT_KEYS)
    swept = ", ".join(dims)
    for k in ("x", "y"):
        if k in table:
            value = c.string(table[k], f"plot.{k}")
            if value not in dims:
                raise c.error(f"plot.{k}", f"{value!r} is not a swept axis; swept axes are {swept}")
    if "y" in table and len(dims) < 2:
        raise c.error("plot.y", f"a 1-D sweep has no second axis (swept: {swept}); give only x")
    x, y = default_axes(dims)
    if "x" in table or "y" in table:
        x, y = table.get("x"), table.get("y")
        if x == y:
            raise c.error(
                "plot", f"x and y are both {x!r}; choose two different swept axes ({swept})"
            )
        x = x or next(d for d in dims if d != y)
        if y is None and len(dims) > 1:
            y = "lam" if x != "lam" and "lam" in dims else next(d for d in dims if d != x)
    default_q = next(q for q in ("growth_rate", "stable", *computed) if q in computed)
    quantity = c.string(table.get("quantity", default_q), "plot.quantity", computed)
    slice_raw = table.get("slice", {})
    slice_table = c.table(slice_raw, "plot.slice")
    slices = {}
    for name, value in slice_table.items():
        key = f"plot.slice.{name}"
        if name not in dims:
            raise c.error(key, f"{name!r} is not a swept axis; swept axes are {swept}")
        if name in (x, y):
            raise c.error(key, f"{name!r} is an axis of the plot; slice only the other swept axes")
        slices[name] = c.number(value, key)
    rest = [d for d in dims if d not in (x, y) and d not in slices]
    if len(rest) > 1:
        raise c.error(
            "plot.slice",
            f"the map shows {x} × {y} and one panel axis; "
            f"give a slice for all but one of {', '.join(rest)}",
        )
    panels = table.get("panels", MAX_PANELS)
    if isinstance(panels, bool) or not isinstance(panels, int) or not 1 <= panels <= MAX_PANELS:
        raise c.error(
            "plot.panels", f"must be an integer from 1 to {MAX_PANELS}, got {_kind(panels)}"
        )
    return PlotSpec(x=x, y=y, quantity=quantity, slice=slices, panels=panels)


def check_plottable(c: _Checker, plot: PlotSpec, axes: Mapping[str, np.ndarray],
                    spacing: Mapping[str, str]) -> None:
    """Refuse, before anything is computed, a plot axis whose map cells (as
    :func:`tetherjax.plot_map` draws them: midpoints between values, geometric on a
    log axis) overflow float64, which matplotlib cannot draw (EA/m up to 1e308)."""
    for name in (plot.x, plot.y):
        if name is None:
            continue
        values = np.asarray(axes[name], dtype=np.float64)
        log = (spacing.get(name) or infer_spacing(values)) == "log"
        with np.errstate(over="ignore", invalid="ignore"):
            edges = _cell_edges(values, log)
        if not np.all(np.isfinite(edges)):
            raise c.error(
                f"axes.{name}", f"the map cannot be drawn: the cells around its values "
                f"({values.min():.6g} to {values.max():.6g}) reach beyond the largest "
                "float64 number (1.8e308); narrow the axis, or plot another ([plot] x, y)")


def parse_sweep(data: Mapping[str, Any], path: str | Path, text: str = "") -> SweepSpec:
    """Validate parsed TOML ``data`` of a sweep file (``path`` for messages)."""
    path = Path(path)
    c = _Checker(path)
    if "system" in data:
        raise c.error("system", "the table of fixed physical inputs is [fixed] (one schema for "
                      "every sweep); an [atmosphere] table makes a sweep physical")
    if is_system_sweep(data):
        return _parse_physical(data, path, text)
    c.keys(data, "", TOP_KEYS)
    if "name" not in data:
        raise c.error(
            "name", 'missing: give name = "..." (the output files are NAME.nc and NAME.png)'
        )
    name = c.string(data["name"], "name")
    if not NAME_PATTERN.fullmatch(name):
        raise c.error(
            "name",
            f"{name!r} must be a file name: letters, digits, '.', '_' and '-', "
            "starting with a letter or digit",
        )
    description = c.string(data.get("description", ""), "description")
    if "axes" not in data:
        raise c.error("axes", "missing: give one [axes.FIELD] table per swept parameter")
    axes_table = c.table(data["axes"], "axes")
    if not axes_table:
        raise c.error(
            "axes",
            f"no axes: give at least one [axes.FIELD] table (FIELD one of {', '.join(FIELDS)})",
        )
    axes, spacing = {}, {}
    for field_name, table in axes_table.items():
        axes[field_name], s = _parse_axis(c, field_name, table)
        if s:
            spacing[field_name] = s
    n_points = math.prod(a.size for a in axes.values())
    if n_points > MAX_GRID_POINTS:
        raise c.error(
            "axes", f"the grid has {n_points:,} points, more than the {MAX_GRID_POINTS:,} "
            "a sweep can hold (block indices and markers of a store); split the sweep"
        )
    fixed = _parse_fixed(c, data.get("fixed", {}), axes)
    _check_some_point_has_a_steady_state(c, fixed, axes)
    quantities = _parse_quantities(c, data["quantities"]) if "quantities" in data else None
    computed = tuple(q for q in QUANTITIES if quantities is None or q in quantities or q == "valid")
    plot = _parse_plot(c, data.get("plot"), tuple(axes), computed)
    check_plottable(c, plot, axes, spacing)
    return SweepSpec(
        name=name,
        path=path,
        text=text,
        description=description,
        fixed=fixed,
        axes=axes,
        spacing=spacing,
        quantities=quantities,
        plot=plot,
    )


def _parse_physical(data: Mapping[str, Any], path: Path, text: str) -> SweepSpec:
    """A physical sweep file (:mod:`tetherjax._sweep.physical`) as a SweepSpec."""
    from . import physical

    spec = physical.parse_spec(path, dict(data))
    axes = physical.engine_axes(spec)
    spacing = {a.name: "log" for a in spec.axes
               if a.name != "preset" and data["axes"][a.name].get("spacing") == "log"}
    return SweepSpec(
        name=spec.name, path=path, text=text, description=spec.description,
        fixed=dict(spec.system), axes=axes, spacing=spacing, quantities=spec.quantities,
        plot=spec, inputs=physical.engine_inputs(spec), labels=physical.labels(spec),
        attrs=physical.attrs(spec),
    )


def label_axes(ds: "xr.Dataset", labels: Mapping[str, list[str]]) -> "xr.Dataset":
    """Index axes (a preset axis) get their names as coordinate values."""
    for name, names in labels.items():
        if name in ds.dims:
            ds = ds.assign_coords({name: (name, np.array(names), {"long_name": "solar-activity preset"})})
    return ds


def _has_figure(spec: SweepSpec) -> bool:
    """False for a physical sweep over categorical axes only (nothing to draw against)."""
    return spec.inputs is None or spec.plot.plot.get("kind") is not None


def _draw(spec: SweepSpec, ds: "xr.Dataset", path: Path) -> None:
    """The sweep's figure: the map of the Note's groups, or a physical sweep's figure."""
    if spec.inputs is not None:
        from .._output.system_plots import plot as plot_system

        plot_system(spec.plot, label_axes(ds, spec.labels), path)
        return
    from .._output.maps import plot_map

    plot = spec.plot
    plot_map(ds, plot.x, plot.y, plot.quantity, slice=plot.slice, panels=plot.panels, path=path)


# --------------------------------------------------------------------------- running


def write_netcdf(ds: "xr.Dataset", path: str | Path) -> Path:
    """Write ``ds`` as NetCDF-4 (netCDF4 engine, zlib level 1), readable back unchanged
    by :func:`xarray.open_dataset` (booleans and attributes included)."""
    from .._output.atomic import write_netcdf_atomically

    encoding = {v: {"zlib": True, "complevel": 1} for v in ds.data_vars}
    return write_netcdf_atomically(ds, path, engine="netcdf4", encoding=encoding)


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (MemAvailable of /proc/meminfo),
    or None where that is not known."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def check_destinations_and_memory(
    spec: SweepSpec, out_dir: Path, store: str | Path | None, chunk_size, devices
) -> tuple[Path, ...]:
    """The checks made before any computing: every destination can be written, and an
    in-memory sweep fits the memory available (else the ``--store`` hint).  Returns
    the output files that exist and will be replaced (atomically, on success)."""
    replaced = check_destinations(spec, out_dir, store)
    if store is None:
        from .store import dry_run

        plan = dry_run(spec.axes, spec.fixed, spec.quantities, chunk_size=chunk_size,
                       devices=devices, probe=False, inputs=spec.inputs)
        free = available_memory()
        if free is not None and plan.working_bytes > free:
            gib = 1 << 30
            raise SweepFileError(
                f"{spec.path}: the sweep needs about {plan.working_bytes / gib:,.1f} GiB of memory "
                f"({spec.n_points:,} points held in memory), {free / gib:,.1f} GiB is available: "
                "write it block by block with --store PATH.zarr (see --dry-run)"
            )
    return replaced


def check_destinations(spec: SweepSpec, out_dir: Path, store: str | Path | None = None) -> tuple[Path, ...]:
    """Refuse, before any computing, destinations that cannot be written: a folder
    that is not one or not writable, an output that is a folder, names too long for
    the file system (the outputs', their temporaries', the store's and its lock's).
    Returns the outputs that exist and will be replaced; an output that is a
    symbolic link is replaced itself, its target left untouched
    (:mod:`tetherjax._output.atomic`)."""
    from .._output.atomic import check_names, check_output_names

    # The lengths first: looking at a name too long (exists, is_dir) raises ENAMETOOLONG.
    check_names([out_dir], "-o/--output")
    _writable_folder(out_dir, "-o/--output")
    outputs = ([out_dir / f"{spec.name}.png"] if _has_figure(spec) else []) + (
        [] if store is not None else [out_dir / f"{spec.name}.nc"])
    check_output_names(outputs, f"{spec.path}: name")
    for file in outputs:
        if not file.is_symlink() and file.exists() and not file.is_file():
            raise SweepFileError(f"-o/--output {out_dir}: {file} exists and is not a file")
    if store is not None:
        from .lock import lock_path
        from .store import creation_pattern

        store = Path(store)
        check_names([store, lock_path(store), creation_pattern(store)], "--store")
        if store.exists() and not store.is_dir():
            raise SweepFileError(f"--store {store}: exists and is not a folder (a Zarr store is one)")
        if store.is_symlink() and not store.exists():
            raise SweepFileError(f"--store {store}: is a symbolic link to a missing "
                                 f"{os.readlink(store)}; tetherjax refuses to write through it")
        _writable_folder(store.parent, "--store")
    return tuple(f for f in outputs if f.is_file() or f.is_symlink())


def run_sweep_file(
    path: str | Path,
    out_dir: str | Path = "results",
    *,
    quiet: bool = False,
    chunk_size: int | None = None,
    store: str | Path | None = None,
    devices: int | None = None,
    allow_import: bool = False,
    client: Any = None,
) -> SweepRun:
    """Run a sweep file: compute the sweep, write ``OUT_DIR/NAME.nc`` and
    ``OUT_DIR/NAME.png``.  ``allow_import``: as for :func:`load_sweep_file` (a model
    named in the file that is not registered is refused unless True).

    With ``store=PATH.zarr`` the results go block by block to that Zarr store
    instead of NetCDF (see :func:`tetherjax.sweep`; a killed run started again
    resumes there) and the map is drawn from the store once it is complete.
    ``devices``: the number of local JAX devices to use (default: all).

    The Dataset's attributes carry the sweep's name, the file's path and its whole
    text, beside the fixed parameters and the tetherjax version (see
    :func:`tetherjax.sweep`), so that a result file says how it was made.

    Args:
        path: the sweep file.
        out_dir: folder for ``NAME.nc`` and ``NAME.png`` (made if missing; files of the same
            name are replaced atomically once the new ones are complete).
        quiet: no progress on the terminal.
        chunk_size: grid points per block (bounds memory; results do not depend on it).
        store: a Zarr store ``PATH.zarr`` to write the results to, block by block (resumable).
        devices: number of local JAX devices to use (default: all).
        allow_import: as for :func:`load_sweep_file`.
        client: with ``store``, a Dask cluster to compute the blocks on (as for
            :func:`tetherjax.sweep`: a ``distributed.Client``, an address or ``"local:N"``).

    Returns:
        ``SweepRun``: the ``dataset``, the paths written (``nc_path``, ``png_path``; no
            PNG for a physical sweep over presets only), the seconds it took and, with a
            store, the points this run computed.

    Raises:
        SweepFileError: a bad file or output folder.
        StoreMismatchError: ``store`` holds another sweep's results.

    Examples:
        >>> import pathlib, tempfile
        >>> import tetherjax as tj
        >>> folder = pathlib.Path(tempfile.mkdtemp())
        >>> _ = (folder / "s.toml").write_text('name = "s"\\nquantities = ["stable"]\\n'
        ...                                    '[axes.lam]\\nstart = 1e-6\\nstop = 1e-3\\nnum = 4\\n'
        ...                                    '[axes.ea_m]\\nvalues = [5.0, 20.0, 200.0]\\n')
        >>> run = tj.run_sweep_file(folder / "s.toml", folder / "out", quiet=True)
        >>> print(run.nc_path.name, run.png_path.name, dict(run.dataset.sizes))
        s.nc s.png {'lam': 4, 'ea_m': 3}
    """
    from .engine import sweep

    path = Path(path)
    out_dir = Path(out_dir)
    text, data = _read(path)
    kind = _sweep_kind(data)
    if kind is not None:  # e.g. a user's tetherjax.Model: tetherjax._sweep.model_file
        return kind.run(path, data, text, out_dir, quiet, chunk_size, store, devices,
                        allow_import, client)
    spec = parse_sweep(data, path, text)
    replaced = check_destinations_and_memory(spec, out_dir, store, chunk_size, devices)
    attrs = {"sweep_name": spec.name, "sweep_file": str(path), "sweep_file_contents": spec.text}
    attrs.update(spec.attrs)
    if spec.description:
        attrs["description"] = spec.description
    from .sharding import process_info, resolve_devices

    before = 0
    if store is not None and (Path(store) / ".tetherjax" / "done").is_dir():
        from .store import points_done_by

        before = points_done_by(store, *process_info())
    start = time.perf_counter()
    ds = sweep(
        spec.axes,
        spec.fixed,
        spec.quantities,
        quiet=quiet,
        chunk_size=chunk_size,
        spacing=spec.spacing,
        attrs=attrs,
        devices=devices,
        store=store,
        inputs=spec.inputs,
        client=client,
    )
    seconds = time.perf_counter() - start
    out_dir.mkdir(parents=True, exist_ok=True)
    n_devices = len(resolve_devices(devices))
    written = time.perf_counter()
    if store is not None:
        from .store import points_done_by, store_status

        png_path: Path | None = out_dir / f"{spec.name}.png"
        if not _has_figure(spec):
            png_path = None
        elif store_status(store).complete:
            # Several processes of a multi-host run may see the store complete:
            # each draws into its own file and renames it into place (atomic outputs).
            _draw(spec, ds, png_path)
        else:
            png_path = None  # other processes' blocks are still missing
        computed = points_done_by(store, *process_info()) - before
        return SweepRun(ds, Path(store), png_path, seconds, Path(store), n_devices, computed,
                        replaced=replaced, write_seconds=time.perf_counter() - written,
                        axes=tuple(spec.axes))
    ds = label_axes(ds, spec.labels)
    nc_path = out_dir / f"{spec.name}.nc"
    if not quiet and sys.stderr.isatty():
        print(f"writing {nc_path}{' and the map' if _has_figure(spec) else ''} ...",
              file=sys.stderr, flush=True)
    write_netcdf(ds, nc_path)
    png_path = out_dir / f"{spec.name}.png" if _has_figure(spec) else None
    if png_path is not None:
        _draw(spec, ds, png_path)
    return SweepRun(ds, nc_path, png_path, seconds, None, n_devices, replaced=replaced,
                    write_seconds=time.perf_counter() - written, axes=tuple(spec.axes))


def summary(run: SweepRun, name: str | None = None) -> str:
    """A few lines on a finished sweep: points, share valid and stable, time."""
    ds = run.dataset
    # The sweep file's order, whatever order the engine stores the axes in.
    dims = [d for d in run.axes if d in ds.dims] + [d for d in ds.dims if d not in run.axes]
    n = math.prod(ds.sizes[d] for d in dims)
    shape = " × ".join(f"{d} {ds.sizes[d]}" for d in dims)
    name = name or ds.attrs.get("sweep_name", run.nc_path.stem)
    lines = [f"{name}: {n:,} points ({shape})"]
    if run.store is not None:
        # Counts from the blocks' markers: the store is never read whole.
        from .store import store_status

        status = store_status(run.store)
        text = f"  steady state at {100 * status.valid / max(status.points_done, 1):.1f}%"
        if status.stable is not None:
            text += f", stable at {100 * status.stable / max(status.points_done, 1):.1f}%"
        lines.append(text + f" of the {status.points_done:,} points done")
        state = "complete" if status.complete else "INCOMPLETE (run the command again)"
        lines.append(f"  store: {status.n_done:,} of {status.n_blocks:,} blocks done, {state}")
    elif "valid" in ds:
        valid = float(ds.valid.mean())
        text = f"  steady state at {100 * valid:.1f}% of the points"
        if "stable" in ds:
            text += f", stable at {100 * float(ds.stable.mean()):.1f}%"
        lines.append(text)
    if run.store is None or n <= 1_000_000:  # a large store is not read whole for this
        from .physical import critical_altitudes

        lines.extend(critical_altitudes(ds))
    no_state = (status.points_done > 0 and status.valid == 0) if run.store is not None else (
        "valid" in ds and not bool(ds.valid.any()))
    if no_state:
        lines.append("  no point of this sweep has a steady state (the map says so): "
                     "check the fixed values (e.g. EA/m > 3 ω² l0)")
    computed = n if run.points_computed is None else run.points_computed
    rate = computed / run.seconds if run.seconds > 0 else float("inf")
    where = f" on {run.devices} devices" if run.devices > 1 else ""
    # Honest timing: computing (JIT compilation included: on small sweeps it is most
    # of the time, so the rate is a lower bound) and writing, each on its own.
    if run.points_computed == 0 and run.store is not None:
        # A resumed store with nothing left: no rate to report (it would read 0 points/s).
        text = (f"  nothing to compute: every block ({status.n_done:,} of {status.n_blocks:,}) "
                "was already done"
                if status.complete else "  this run computed no point (the missing blocks "
                "are other processes')") + f" (checked in {run.seconds:.2f} s)"
    else:
        text = (
            f"  computed in {run.seconds:.2f} s{where} ({rate:.3g} points/s including JIT "
            "compilation or its cache"
            + (f"; {computed:,} points computed by this run" if run.points_computed is not None
               else "")
            + ")"
        )
    if run.write_seconds is not None:
        text += f", written in {run.write_seconds:.2f} s"
    lines.append(text)
    written = [str(run.nc_path)] + ([str(run.png_path)] if run.png_path else [])
    lines.append("  wrote " + ", ".join(written))
    if run.replaced:
        lines.append("  replaced the previous " + ", ".join(str(p) for p in run.replaced))
    return "\n".join(lines)
