"""Sweep files of a user's model: ``model = "NAME"`` or ``"package.module:attribute"`` at
the top of a sweep file names a :class:`~tetherjax.Model`; its parameters are then the
axes and fixed values (same schema and errors as the Note's files,
:mod:`tetherjax._sweep.file`).

Trust: naming a model in a file must not run code nobody chose to run.  A file may
name a *registered* model, an entry point of the ``tetherjax.models`` group that an
installed package declares (tetherjax declares its shipped models ``note``,
``note_newton`` and ``reel``): by its name (``model = "reel"``) or by the entry point's
value (``model = "tetherjax.models:reel"``).  Any other ``package.module:attribute`` is
refused before anything is imported unless the caller allows imports
(``--allow-import``, ``allow_import=True``).  ``--model`` on the command line is the
user's own choice and always imports.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import re
import time
from pathlib import Path
from typing import Any

from .file import (
    NAME_PATTERN,
    SweepFileError,
    SweepKind,
    SweepRun,
    _Checker,
    _parse_axis,
    _parse_plot,
    check_destinations,
    check_plottable,
    register_sweep_kind,
    write_netcdf,
)

MODEL_TOP_KEYS = ("name", "description", "model", "quantities", "fixed", "axes", "plot")

ENTRY_POINT_GROUP = "tetherjax.models"
"""The entry-point group of registered models (``[project.entry-points."tetherjax.models"]``)."""

SHIPPED_MODELS = {
    "note": "tetherjax.models:note",
    "note_newton": "tetherjax.models:note_newton",
    "reel": "tetherjax.models:reel",
}
"""tetherjax's own entry points (as pyproject.toml declares them), known here too so
that a source checkout that was not reinstalled has them."""

_SPEC = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*")


def registered_models() -> dict[str, str]:
    """``{name: "package.module:attribute"}`` of every registered model: the
    ``tetherjax.models`` entry points of the installed packages and the shipped models."""
    found = {ep.name: ep.value for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}
    return SHIPPED_MODELS | found


def resolve_model(spec: str, *, allow_import: bool = True):
    """The :class:`~tetherjax.Model` named ``spec``: a registered model's name or
    ``"package.module:attribute"``.  With ``allow_import`` False, a
    ``package.module:attribute`` that is not a registered model's value is refused
    before anything is imported.  Every failure is a ValueError of one line."""
    from .._model.model import Model

    registry = registered_models()
    target = registry.get(spec, spec)
    if not _SPEC.fullmatch(target):
        names = ", ".join(sorted(registry))
        raise ValueError(
            f"{spec!r} is neither a registered model ({names}) nor 'package.module:attribute' "
            "(an absolute module path: no leading '.', identifiers separated by '.')")
    if not allow_import and target not in registry.values():
        raise ValueError(
            f"{spec!r} is not a registered model ({', '.join(sorted(registry))}; packages "
            f"register theirs as {ENTRY_POINT_GROUP!r} entry points): a file may name only "
            "those, so that reading it runs no one else's code; if you trust this file and "
            f"its module, allow the import (--allow-import, allow_import=True)")
    module_name, _, attr = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise ValueError(f"model {spec!r}: cannot import {module_name!r} ({exc})") from None
    except Exception as exc:  # the module itself failed: one line, not its traceback
        raise ValueError(f"model {spec!r}: importing {module_name!r} failed: "
                         f"{type(exc).__name__}: {exc}") from None
    try:
        model = getattr(module, attr)
    except AttributeError:
        raise ValueError(f"model {spec!r}: module {module_name!r} has no attribute {attr!r}") from None
    if not isinstance(model, Model):
        raise ValueError(f"model {spec!r} is a {type(model).__name__}, not a tetherjax.Model")
    return model


class _ModelChecker(_Checker):
    def __init__(self, path: Path, model) -> None:
        super().__init__(path)
        self.model = model

    def field(self, name: str, key: str) -> None:
        if name not in self.model.names:
            raise self.error(key, f"{name!r} is not a parameter of model {self.model.name!r}; "
                                  f"parameters are {', '.join(self.model.names)}")  # fmt: skip

    def check_range(self, name: str, values, key: str) -> None:
        from .._model.fields import with_unit
        from .._model.model import _inside, _range_text

        rng = self.model.ranges[name]
        for v in values:
            if not bool(_inside(float(v), rng)):
                unit = self.model.units[name]
                raise self.error(key, f"{with_unit(repr(float(v)), unit)} is outside the allowed range "
                                      f"{with_unit(_range_text(rng), unit)}")


def parse_model_sweep(path: Path, data: dict[str, Any], text: str = "", allow_import: bool = False):
    """Validate a model sweep file: ``(model, SweepSpec)``; ``allow_import`` as for
    :func:`resolve_model` (the file's other keys are checked before the model is
    imported where they can be checked without it)."""
    from .file import SweepSpec
    from .model_sweep import MODEL_QUANTITIES

    c = _Checker(path)
    c.keys(data, "", MODEL_TOP_KEYS)
    name = c.string(data.get("name", path.stem), "name")
    if not NAME_PATTERN.fullmatch(name):
        raise c.error("name", f"{name!r} must be a file name (letters, digits, '.', '_', '-')")
    description = c.string(data.get("description", ""), "description")
    try:
        model = resolve_model(c.string(data["model"], "model"), allow_import=allow_import)
    except ValueError as exc:
        raise c.error("model", str(exc)) from None
    c = _ModelChecker(path, model)
    axes_table = c.table(data.get("axes", {}), "axes")
    if not axes_table:
        raise c.error("axes", f"give at least one [axes.NAME] table (NAME one of {', '.join(model.names)})")
    axes, spacing = {}, {}
    for n, table in axes_table.items():
        axes[n], s = _parse_axis(c, n, table)
        if s:
            spacing[n] = s
    fixed = {}
    for n, value in c.table(data.get("fixed", {}), "fixed").items():
        c.field(n, f"fixed.{n}")
        fixed[n] = c.number(value, f"fixed.{n}")
    quantities = None
    if "quantities" in data:
        raw = data["quantities"]
        if not isinstance(raw, list) or not raw:
            raise c.error("quantities", f"must be a non-empty array of names from {', '.join(MODEL_QUANTITIES)}")
        quantities = tuple(c.string(q, f"quantities[{i}]", tuple(MODEL_QUANTITIES)) for i, q in enumerate(raw))
    computed = tuple(q for q in MODEL_QUANTITIES if quantities is None or q in quantities or q == "valid")
    plot = _parse_plot(c, data.get("plot"), tuple(axes), computed)
    check_plottable(c, plot, axes, spacing)
    spec = SweepSpec(name=name, path=Path(path), text=text, description=description, fixed=fixed,
                     axes=axes, spacing=spacing, quantities=quantities, plot=plot)  # fmt: skip
    return model, spec


def run_model_sweep_file(path: Path, data: dict[str, Any], text: str, out_dir: Path,
                         quiet: bool, chunk_size: int | None,
                         allow_import: bool = False, store: Any = None,
                         client: Any = None, devices: Any = None) -> SweepRun:  # fmt: skip
    """Run a model sweep file: ``OUT_DIR/NAME.nc`` and ``OUT_DIR/NAME.png``; with
    ``store``, the results block by block into that Zarr store (resumable; on a Dask
    ``client``'s cluster if given) and the map from the store once it is complete."""
    from .._output.maps import plot_map
    from .engine import sweep

    model, spec = parse_model_sweep(path, data, text, allow_import)
    replaced = check_destinations(spec, out_dir, store)  # before computing: folders, names, links
    name, axes, fixed, spacing, quantities, plot = (
        spec.name, spec.axes, spec.fixed, spec.spacing, spec.quantities, spec.plot)
    attrs = {"sweep_name": name, "sweep_file": str(path), "sweep_file_contents": text,
             "model_spec": data["model"]}  # fmt: skip
    if spec.description:
        attrs["description"] = spec.description
    before = 0
    if store is not None and (Path(store) / ".tetherjax" / "done").is_dir():
        from .store import points_done_by

        before = points_done_by(store, 0, 1)
    start = time.perf_counter()
    try:
        ds = sweep(axes, fixed, quantities, quiet=quiet, chunk_size=chunk_size, spacing=spacing,
                   attrs=attrs, model=model, store=store, client=client, devices=devices)  # fmt: skip
    except ValueError as exc:
        raise SweepFileError(f"{path}: {exc}") from None
    seconds = time.perf_counter() - start
    out_dir.mkdir(parents=True, exist_ok=True)
    png_path = out_dir / f"{name}.png"
    if store is not None:
        from .store import points_done_by, store_status

        written = time.perf_counter()
        if store_status(store).complete:
            plot_map(ds, plot.x, plot.y, plot.quantity, slice=plot.slice, panels=plot.panels,
                     path=png_path)
        else:
            png_path = None
        return SweepRun(ds, Path(store), png_path, seconds, Path(store), 1,
                        points_done_by(store, 0, 1) - before, replaced=replaced,
                        write_seconds=time.perf_counter() - written, axes=tuple(axes))
    nc_path = write_netcdf(ds, out_dir / f"{name}.nc")
    plot_map(ds, plot.x, plot.y, plot.quantity, slice=plot.slice, panels=plot.panels, path=png_path)
    return SweepRun(ds, nc_path, png_path, seconds, replaced=replaced)


def _run(path: Path, data: dict[str, Any], text: str, out_dir: Path, quiet: bool,
         chunk_size: Any, store: Any, devices: Any, allow_import: bool,
         client: Any = None) -> SweepRun:
    return run_model_sweep_file(path, data, text, out_dir, quiet, chunk_size, allow_import,
                                store, client, devices)


register_sweep_kind("model", SweepKind(
    parse=lambda path, data, text, allow_import: parse_model_sweep(
        Path(path), data, text, allow_import)[1],
    run=_run))
