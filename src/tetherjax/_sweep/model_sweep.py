"""Sweeps of any :class:`~tetherjax.Model`: the generic per-point kernel over an N-D
grid built inside jitted code from 1-D axes, in bounded chunks, into the same kind of
:class:`xarray.Dataset` as the Note's sweeps (``tj.sweep(axes, fixed, model=model)``).

Declared structure is used, not special cases: if a parameter the model declares
``linear`` (its characteristic polynomial is affine in it, and the steady state does
not depend on it, as the Note's λ) is a swept axis, the polynomial and its slope in
that parameter (one forward-mode derivative) are computed once per point of the
*other* axes, and the Liénard-Chipart test is a cheap broadcast over that axis, as the
Note's fast path does for λ.  ``tests/test_model_sweep.py`` checks that the hoisted and
the pointwise results agree.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np

from .._model.parameters import ModelParams, pointwise

if TYPE_CHECKING:  # pragma: no cover
    from .._model.model import Model
from .._spectrum.polynomial import POLYNOMIAL_N, polynomial_point
from .._spectrum.matrix import jacobian_eigenvalues_point
from .._spectrum.roots import lapack_eigenvalues, largest_real_part, model_growth_rate, roots_where_valid
from .._stability.hurwitz import is_hurwitz, model_point
from .store import _block_axes, _block_data, _BlockComputer, _Blocks, _open_arrays, block_shape

MODEL_QUANTITIES: dict[str, tuple[str | None, str]] = {
    "growth_rate": ("1/time", "largest real part of the eigenvalues of the Jacobian at the steady state"),
    "stable": (None, "exactly stable: Liénard-Chipart on the characteristic polynomial"),
    "hopf": ("1", "Hopf test function Δ_{n-1} of the scaled characteristic polynomial (> 0 stable side)"),
    "valid": (None, "a steady state was found and every parameter is in its range"),
}

DEFAULT_CHUNK = 1 << 14


def _check(model: Model, axes, fixed, quantities):
    if not isinstance(axes, Mapping) or not axes:
        raise ValueError("axes must be a non-empty mapping {parameter: 1-D array}")
    out = {}
    for name, values in axes.items():
        if name not in model.names:
            raise ValueError(f"axis {name!r} is not a parameter of model {model.name!r}; parameters are {', '.join(model.names)}")
        array = np.asarray(values, dtype=np.float64)
        if array.ndim != 1 or array.size == 0 or not np.all(np.isfinite(array)):
            raise ValueError(f"axis {name!r} must be a non-empty 1-D array of finite numbers")
        out[name] = array
    fixed = dict(fixed or {})
    for name, value in fixed.items():
        if name not in model.names:
            raise ValueError(f"fixed {name!r} is not a parameter of model {model.name!r}; parameters are {', '.join(model.names)}")
        if name in out:
            raise ValueError(f"parameter {name!r} is both swept (an axis) and fixed")
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ValueError(f"fixed {name} must be a real number, got {value!r}")
    values = {n: float(fixed.get(n, model.defaults[n])) for n in model.names if n not in out}
    # Ranges of the fixed values (the coupled check needs every value: not here).
    probe = {**model.defaults, **values}
    for n in values:
        single = dict(model.defaults)
        single[n] = probe[n]
        from .._model.parameters import _inside, out_of_range  # noqa: PLC0415
        from .._model.params import ParameterError  # noqa: PLC0415

        if not bool(_inside(probe[n], model.ranges[n], np)):
            raise ParameterError("fixed " + out_of_range(n, probe[n], model.units[n], model.ranges[n], model.name))
    if quantities is None:
        wanted = frozenset(MODEL_QUANTITIES)
    else:
        if isinstance(quantities, str):
            quantities = [quantities]
        for q in quantities:
            if q not in MODEL_QUANTITIES:
                raise ValueError(f"unknown quantity {q!r}; model sweeps compute {', '.join(MODEL_QUANTITIES)}")
        wanted = frozenset(quantities) | {"valid"}
    return out, values, wanted


@functools.partial(jax.jit, static_argnames=("model", "other", "other_shape", "inner", "m", "wanted"))
def _chunk(first, other_axes, inner_axis, fixed, *, model, other, other_shape, inner, m, wanted):
    """Points first .. first + m - 1 of the other axes, times the whole inner axis."""
    n_outer = math.prod(other_shape)
    flat = jnp.minimum(first + jnp.arange(m), n_outer - 1)
    index = jnp.unravel_index(flat, other_shape) if other_shape else ()
    n_in = inner_axis.shape[0]
    shape = (m, n_in)
    values = {}
    for name, axis, i in zip(other, other_axes, index):
        values[name] = jnp.broadcast_to(axis[i][:, None], shape)
    for name, v in fixed.items():
        values[name] = jnp.broadcast_to(v, shape)
    if inner is not None:
        values[inner] = jnp.broadcast_to(inner_axis[None, :], shape)
    p = ModelParams(model, values)
    out = {}
    hoist = inner is not None and inner in model.linear and model.n_states <= POLYNOMIAL_N
    if hoist:
        base = model.defaults[inner]
        p0 = ModelParams(model, {n: (v[:, 0] if n != inner else jnp.full((m,), base)) for n, v in values.items()})

        def poly(q):
            return polynomial_point(model, q)

        def one(q):
            tangent = ModelParams.tree_unflatten(model, [jnp.ones_like(q[n]) if n == inner else jnp.zeros_like(q[n]) for n in model.names])
            (c0, ok), (c1, _) = jax.jvp(poly, (q,), (tangent,))
            return c0, c1, ok

        c0, c1, ok0 = pointwise(one, p0)
        coeffs = c0[:, None, :] + (inner_axis[None, :, None] - base) * c1[:, None, :]
        in_range = pointwise(model.inputs_valid, p)
        valid = ok0[:, None] & in_range
        out["valid"] = valid
        if "stable" in wanted:
            out["stable"] = valid & is_hurwitz(coeffs)
        if "hopf" in wanted:
            from .._stability.hurwitz import boundary_tests  # noqa: PLC0415

            out["hopf"] = jnp.where(valid, boundary_tests(coeffs)[0], jnp.nan)
        if "growth_rate" in wanted:
            out["growth_rate"] = model_growth_rate(model, p)
    else:
        # The growth rate from the eigenvalues Model.growth_rate uses: model_point's
        # own polynomial's roots, or LAPACK's eigenvalues (past POLYNOMIAL_N those
        # model_point already has; one geev per program, see _spectrum/matrix.py).
        def one(q):
            first, ok, stable, hopf, _ = model_point(model, q)
            if "growth_rate" not in wanted:
                return ok, stable, hopf, None
            if model.n_states > POLYNOMIAL_N:
                w = first
            elif lapack_eigenvalues(model):
                w = jacobian_eigenvalues_point(model, q)[0]
            else:
                w = roots_where_valid(first, ok)
            return ok, stable, hopf, largest_real_part(w)

        ok, stable, hopf, growth = pointwise(one, p)
        out["valid"] = ok
        for name, value in (("stable", stable), ("hopf", hopf), ("growth_rate", growth)):
            if name in wanted:
                out[name] = value
    return out


# --------------------------------------------------------------------------- blocks


@dataclasses.dataclass(frozen=True)
class ModelPlan:
    """What the block machinery of :mod:`tetherjax._sweep.store` needs to know of a
    model sweep: every quantity is per point (no λ-free variables), the blocks' arrays
    are in the grid's dimension order."""

    names: tuple[str, ...]
    wanted: frozenset[str]
    units: Mapping[str, str]

    lam_swept = False
    n_lam = 1
    outer_names: tuple[str, ...] = ()

    @property
    def other(self) -> tuple[str, ...]:
        return self.names

    @property
    def full_names(self) -> tuple[str, ...]:
        return tuple(sorted(self.wanted))

    @property
    def meta(self) -> dict[str, tuple[str | None, str]]:
        """Units and long name of each quantity, in the Dataset's order."""
        return {q: m for q, m in MODEL_QUANTITIES.items() if q in self.wanted}

    @property
    def dtypes(self) -> dict[str, np.dtype]:
        return {q: np.dtype(bool if units is None else np.float64) for q, (units, _) in self.meta.items()}

    def axis_units(self, name: str) -> tuple[str, str]:
        return self.units[name], name


class ModelBlockComputer(_BlockComputer):
    """One block of a model sweep at a time: the model's chunk kernel (:func:`_chunk`)
    on the block's slices of the axes (padded to the block shape at the grid's edges,
    so there is one compiled program), the declared-linear parameter hoisted within
    the block.  Every model sweep goes through it (in memory, into a store, on a Dask
    cluster), so all of them give the same bits."""

    def __init__(self, path, blocks: _Blocks, model: Model, axes, fixed, wanted, write: bool = True,
                 devices=None):
        from .sharding import resolve_devices

        self.path, self.blocks, self.axes, self.fixed = path, blocks, axes, fixed
        self.devices = resolve_devices(devices)
        self.model = model
        self.plan = ModelPlan(blocks.names, frozenset(wanted), dict(model.units))
        names = blocks.names
        linear = [n for n in names if n in model.linear]
        self.inner = linear[0] if linear else None
        self.other = tuple(n for n in names if n != self.inner)
        side = dict(zip(names, blocks.block))
        self.other_shape = tuple(side[n] for n in self.other)
        self.n_inner = side[self.inner] if self.inner else 1
        self.static = dict(model=model, other=self.other, other_shape=self.other_shape,
                           inner=self.inner, m=max(1, math.prod(self.other_shape)),
                           wanted=frozenset(wanted))  # fmt: skip
        fixed_host = {n: np.float64(v) for n, v in fixed.items()}
        self.fixed_j = [jax.device_put(fixed_host, d) for d in self.devices]
        self.arrays = _open_arrays(path, self.plan) if write else None

    @property
    def n(self) -> int:
        """Blocks per step: one per device (each runs the same one-device program)."""
        return len(self.devices)

    def dispatch(self, step: list[int]):
        results = []
        for index, device, fixed in zip(step, self.devices, self.fixed_j):
            padded, _ = _block_axes(self.blocks, self.plan, self.axes, 0.0, index)
            by_name = dict(zip(self.blocks.names, padded))
            other = jax.device_put(tuple(by_name[n] for n in self.other), device)
            inner = jax.device_put(by_name[self.inner] if self.inner else np.zeros(1), device)
            results.append(_chunk(0, other, inner, fixed, **self.static))
        return step, results

    def host(self, step: list[int], result):
        names = self.blocks.names
        out = []
        for index, host in zip(step, jax.device_get(result)):
            full = {}
            for q in self.plan.full_names:
                a = np.asarray(host[q]).reshape(self.other_shape + (self.n_inner,))
                a = np.moveaxis(a, -1, names.index(self.inner)) if self.inner else a.reshape(self.other_shape)
                full[q] = np.ascontiguousarray(a).reshape(-1)
            out.append((index, full, {}))
        return out


@dataclasses.dataclass(frozen=True, eq=False)
class ModelEngine:
    """A model's sweeps for the block machinery of :mod:`tetherjax._sweep.store`
    (stores, their resume and verification, Dask clusters): its plan, its
    computer, the Dataset and its description in the store's specification."""

    model: Model

    def describe(self) -> dict[str, Any]:
        m = self.model
        return {"name": m.name, "parameters": list(m.names), "linear": sorted(m.linear),
                "description": m.description or ""}

    def plan(self, names, wanted) -> ModelPlan:
        return ModelPlan(tuple(names), frozenset(wanted), dict(self.model.units))

    def computer(self, path, blocks, axes, fixed, wanted, write: bool = True,
                 devices=None) -> ModelBlockComputer:
        return ModelBlockComputer(path, blocks, self.model, axes, fixed, wanted, write, devices)

    def dataset(self, plan: ModelPlan, axes, fixed, spacing, attrs, full):
        """The sweep's Dataset: coordinates with units, the quantities of ``full``
        (arrays of the grid's shape), the fixed parameters and provenance."""
        import xarray as xr

        from .. import __version__
        from .._output.units import with_unit
        from .grid import infer_spacing

        model, names = self.model, plan.names
        spacing = dict(spacing or {})
        coords = {n: (n, axes[n], {"units": model.units[n], "long_name": n,
                                   "spacing": spacing.get(n) or infer_spacing(axes[n])}) for n in names}  # fmt: skip
        data = {}
        for q in MODEL_QUANTITIES:
            if q in full:
                units, long_name = MODEL_QUANTITIES[q]
                data[q] = (names, full[q], {"long_name": long_name} | ({} if units is None else {"units": units}))
        ds_attrs = {
            "title": f"{model.name} stability sweep over " + ", ".join(names),
            "source": f"tetherjax generic engine, model {model.name!r}" + (f": {model.description}" if model.description else ""),
            "model": model.name,
            "tetherjax_version": __version__,
            "swept": " ".join(names),
            "fixed_parameters": "; ".join(with_unit(f"{n} = {v:.10g}", model.units[n]) for n, v in fixed.items()),
        }
        for n, v in fixed.items():
            ds_attrs[f"fixed_{n}"] = v
        ds_attrs.update(attrs or {})
        return xr.Dataset(data, coords, ds_attrs)


def check_model_sweep(model: Model, axes, fixed, quantities, chunk_size):
    """The checked arguments of a model sweep: ``(axes, fixed values of every other
    parameter, quantities, points per block)``."""
    from .grid import _check_chunk_size

    axes, values, wanted = _check(model, axes, fixed, quantities)
    chunk = DEFAULT_CHUNK if chunk_size is None else _check_chunk_size(chunk_size, frozenset())
    return axes, values, wanted, chunk


def model_sweep(
    model: Model,
    axes: Mapping[str, Any],
    fixed: Mapping[str, float] | None = None,
    quantities: Iterable[str] | str | None = None,
    *,
    quiet: bool = False,
    chunk_size: int | None = None,
    spacing: Mapping[str, str] | None = None,
    attrs: Mapping[str, Any] | None = None,
    devices=None,
):
    """Evaluate ``model``'s stability over the grid of 1-D ``axes`` (see
    :func:`tetherjax.sweep` with ``model=``) in memory, a block per device at a time
    (one step in flight while the previous one is copied out); returns an
    :class:`xarray.Dataset` with ``valid``, ``stable``, ``growth_rate`` (1/time) and
    ``hopf`` (Δ_{n-1})."""
    from .tiles import _progress

    axes, fixed_values, wanted, chunk = check_model_sweep(model, axes, fixed, quantities, chunk_size)
    engine = ModelEngine(model)
    names = tuple(axes)
    sizes = tuple(a.size for a in axes.values())
    blocks = _Blocks(names, sizes, block_shape(sizes, chunk))
    computer = engine.computer(None, blocks, axes, fixed_values, wanted, write=False, devices=devices)
    plan = computer.plan
    full = {q: np.empty(sizes, dtype) for q, dtype in plan.dtypes.items()}

    def copy(step, result) -> int:
        points = 0
        for i, block, _ in computer.host(step, result):
            data, _ = _block_data(blocks, plan, i, block, {})
            region = blocks.region(i)
            for q, values in data.items():
                full[q][region] = values
            points += blocks.points(i)
        return points

    with _progress(math.prod(sizes), quiet, computer.n) as bar:
        computer.run(list(range(blocks.n)), bar, consume=copy)
    return engine.dataset(plan, axes, fixed_values, spacing, attrs, full)
