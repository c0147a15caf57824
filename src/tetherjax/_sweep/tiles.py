"""The tile kernel of a sweep and the host side of its results.

:func:`_sweep_chunk` evaluates one chunk of tiles inside one jitted program, building
the grid from the 1-D axes (see :mod:`tetherjax._sweep.engine` for the data flow);
:class:`_Kernel` runs it on D local devices; :func:`_copy_out` puts a chunk's results
into host arrays and :func:`_dataset` labels them as an :class:`xarray.Dataset`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._equilibrium.steady_state import assumptions_hold, equilibrium, lam_in_range
from .._model.params import Params
from .._numerics.compilation import kernel_jit
from .._output.units import with_unit
from .._spectrum.quartic import least_stable_mode, least_stable_mode_unguarded
from .._stability.routh_hurwitz import lambda_crit, lambda_crit_approx, lambda_form, stable_in_lambda
from .grid import _EQUILIBRIUM_FIELDS, _MODE_FIELDS, _Plan, _Tiling, infer_spacing

if TYPE_CHECKING:  # pragma: no cover
    import xarray as xr

@kernel_jit(static_argnames=("other", "other_shape", "tiling", "wanted", "lam_swept", "input_map", "guarded"))
def _sweep_chunk(
    first_tile: jax.Array,
    other_axes: tuple[jax.Array, ...],
    lam_axis: jax.Array,
    fixed: dict[str, jax.Array],
    aux: Any = None,
    *,
    other: tuple[str, ...],
    other_shape: tuple[int, ...],
    tiling: _Tiling,
    wanted: frozenset[str],
    lam_swept: bool,
    input_map: Any = None,
    guarded: bool = True,
):
    """One chunk of a sweep: tiles ``first_tile .. first_tile + m - 1``.

    The grid is built here from the 1-D axes: tile index -> flat index of the other
    axes -> per-axis indices -> gathered values.  Indices past the end (the padding
    of the last tile and chunk) are clipped and the host discards them.  Returns
    ``(full, outer, lam_ok, failed)``: arrays of shape (m, T_k, T_l) for the
    λ-dependent quantities, (m, T_k) for the λ-free ones (and the λ-free part of
    ``valid``), the λ part of ``valid``, (m, T_l), and whether the spectrum's main path
    failed at some point.  Unguarded (``guarded=False``), the least stable mode is the
    main path alone, without the guard's temporaries in the program; where ``failed``
    the caller runs the chunk again guarded (:meth:`_Kernel.fetch`).  Both run the
    same main-path fusion, so a point's result is the same bits either way.

    With an ``input_map`` (hashable, static; ``aux`` its traced data) the gathered
    columns are physical inputs, and ``input_map(columns, aux)`` returns the Params at
    each point, a validity flag and its own quantities
    (:class:`tetherjax._physics.inputs.InputMap`); λ is then per point (T_l = 1).
    """
    m, t_k, t_l, n_tl = tiling.m, tiling.t_k, tiling.t_l, tiling.n_tl
    n_outer = math.prod(other_shape)
    tile = jnp.minimum(first_tile + jnp.arange(m), tiling.n_tiles - 1)
    tile_k, tile_l = tile // n_tl, tile % n_tl
    flat = jnp.minimum(tile_k[:, None] * t_k + jnp.arange(t_k)[None, :], n_outer - 1)
    index = jnp.unravel_index(flat, other_shape) if other_shape else ()
    column = {name: axis[i][:, :, None] for name, axis, i in zip(other, other_axes, index)}
    for name, value in fixed.items():
        column[name] = jnp.broadcast_to(value, (m, t_k, 1))
    lam_index = jnp.minimum(tile_l[:, None] * t_l + jnp.arange(t_l)[None, :], lam_axis.shape[0] - 1)
    lam = lam_axis[lam_index][:, None, :]  # (m, 1, T_l)
    extra: dict[str, jax.Array] = {}
    if input_map is None:
        # Over a λ axis the λ-free kernels run at λ = 0 (they ignore λ, and the steady
        # state's existence does not depend on it); otherwise at the fixed λ (T_l = 1).
        p_outer = Params(**column, lam=jnp.zeros((m, t_k, 1)) if lam_swept else lam)
        mapped_ok = jnp.ones((m, t_k, 1), dtype=bool)
    else:
        p_outer, mapped_ok, extra = input_map(column, aux)
        lam = p_outer.lam  # (m, T_k, 1): the map's λ at each point
    form = lambda_form(p_outer)

    full: dict[str, jax.Array] = {}
    if "stable" in wanted:
        full["stable"] = stable_in_lambda(form, lam)
    failed = jnp.zeros((), dtype=bool)
    if wanted & set(_MODE_FIELDS):
        if guarded:
            mode = least_stable_mode(p_outer.replace(lam=lam))
        else:
            mode, failed = least_stable_mode_unguarded(p_outer.replace(lam=lam))
        for name in _MODE_FIELDS:
            if name in wanted:
                full[name] = getattr(mode, name)

    outer: dict[str, jax.Array] = {}
    eq = equilibrium(p_outer)
    outer["valid"] = (eq.valid & mapped_ok)[..., 0]
    for name, value in extra.items():
        if name in wanted:
            outer[name] = value[..., 0]
    for name in _EQUILIBRIUM_FIELDS:
        if name in wanted:
            outer[name] = getattr(eq, name)[..., 0]
    if "assumptions_ok" in wanted:
        outer["assumptions_ok"] = assumptions_hold(p_outer)[..., 0]
    if "lambda_crit" in wanted:
        outer["lambda_crit"] = lambda_crit(p_outer)[..., 0]
    if "lambda_crit_approx" in wanted:
        outer["lambda_crit_approx"] = lambda_crit_approx(p_outer)[..., 0]
    # λ's own condition of `inputs_valid`; the rest of `valid` is the steady state's.
    if input_map is None:
        lam_ok = lam_in_range(lam)[:, 0, :]
    else:
        lam_ok = jnp.ones((m, t_l), dtype=bool)
    return full, outer, lam_ok, failed



class _Kernel:
    """The chunk kernel of a plan on D local devices: one step evaluates D chunks, one
    per device, through :func:`tetherjax._sweep.sharding.per_device` (``jax.shard_map``).
    Every device runs the single-device program on a chunk of the same shape, so a
    point's result does not depend on the number of devices, bit for bit.  With one
    device the jitted :func:`_sweep_chunk` is called directly.

    Each device may have its own axes (a store sweep hands each device another block
    of the grid) or share the same (an in-memory sweep hands them other tiles)."""

    def __init__(
        self, plan: "_Plan", fixed: dict[str, float], devices: tuple[Any, ...], aux: Any = None
    ) -> None:
        from . import sharding as _sharding

        self.plan = plan
        self.devices = devices
        self.n = len(devices)
        self.static = dict(
            other=plan.other,
            other_shape=plan.other_shape,
            tiling=plan.tiling,
            wanted=frozenset(plan.wanted - {"valid"}),
            lam_swept=plan.lam_swept,
            input_map=plan.input_map,
            guarded=False,
        )
        fixed = {n: v for n, v in fixed.items() if n != "lam" or plan.input_map is not None}
        if self.n == 1:
            self.fixed = {n: jnp.float64(v) for n, v in fixed.items()}
            self.aux = jax.tree.map(jnp.asarray, aux)
        else:
            self.mesh = _sharding.mesh(devices)
            self.fn = _sharded_chunk(devices, **self.static)  # unguarded (see fetch)
            self.fixed = {n: _sharding.stacked(self.mesh, np.full(self.n, v)) for n, v in fixed.items()}
            # The input map's data (the atmosphere table), one copy per device.
            self.aux = jax.tree.map(
                lambda a: _sharding.stacked(self.mesh, np.stack([np.asarray(a)] * self.n)), aux
            )

    def place(self, axes: list[tuple[tuple[np.ndarray, ...], np.ndarray]]):
        """Put the axes ``[(other axes, λ axis)]`` (one entry per device, or one for
        all) on the devices."""
        if self.n == 1:
            (other_axes, lam_axis), = axes
            return tuple(jnp.asarray(a) for a in other_axes), jnp.asarray(lam_axis)
        from .sharding import stacked

        if len(axes) == 1:
            axes = axes * self.n
        other_axes = tuple(
            stacked(self.mesh, np.stack([a[0][i] for a in axes])) for i in range(len(self.plan.other))
        )
        return other_axes, stacked(self.mesh, np.stack([a[1] for a in axes]))

    def run(self, firsts: list[int], placed) -> "_Pending":
        """Dispatch (asynchronously) chunks starting at tiles ``firsts`` (D of them),
        by the unguarded program."""
        return _Pending(list(firsts), placed, self._dispatch(firsts, placed, guarded=False))

    def _dispatch(self, firsts: list[int], placed, guarded: bool):
        other_axes, lam_axis = placed
        static = dict(self.static, guarded=guarded)
        if self.n == 1:
            return _sweep_chunk(firsts[0], other_axes, lam_axis, self.fixed, self.aux, **static)
        fn = self.fn if not guarded else _sharded_chunk(self.devices, **static)
        firsts_d = np.asarray(firsts, dtype=np.int64)
        return fn(firsts_d, other_axes, lam_axis, self.fixed, self.aux)

    def fetch(self, pending: "_Pending") -> list[tuple[dict, dict, np.ndarray]]:
        """The host copy of a step's results, one ``(full, outer, lam_ok)`` per device;
        a step whose main path failed somewhere is computed again with the guard."""
        host = jax.tree.map(np.asarray, pending.result)
        if bool(np.any(host[3])):
            guarded = self._dispatch(pending.firsts, pending.placed, guarded=True)
            host = jax.tree.map(np.asarray, guarded)
        host = host[:3]
        if self.n == 1:
            return [host]
        return [jax.tree.map(lambda a, i=i: a[i], host) for i in range(self.n)]


class _Pending(NamedTuple):
    """A dispatched step: its chunks' first tiles, their placed axes and the result
    (still being computed), kept so that :meth:`_Kernel.fetch` can run it again."""

    firsts: list[int]
    placed: Any
    result: Any


@functools.lru_cache(maxsize=32)
def _sharded_chunk(devices: tuple[Any, ...], **static: Any):
    from .sharding import per_device

    return per_device(functools.partial(_sweep_chunk, **static), devices, 5)


def _host_arrays(plan: "_Plan") -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Empty host arrays for a plan's results: (points of the other axes, λ) for the
    per-point quantities, (points of the other axes,) for the λ-free ones."""
    dtype = {q: (np.bool_ if plan.meta[q][0] is None else np.float64) for q in plan.meta}
    full_out = {q: np.empty((plan.n_outer, plan.n_lam), dtype[q]) for q in plan.full_names}
    outer_out = {q: np.empty(plan.n_outer, dtype[q]) for q in plan.outer_names}
    return full_out, outer_out


def _copy_out(
    plan: "_Plan",
    full_out: dict[str, np.ndarray],
    outer_out: dict[str, np.ndarray],
    first: int,
    full: dict[str, np.ndarray],
    outer: dict[str, np.ndarray],
    lam_ok: np.ndarray,
) -> int:
    """Copy one chunk's results (tiles ``first ..``) into the host arrays; returns the
    number of grid points it held (the padding of the last tiles is dropped)."""
    tiling, n_outer, n_lam = plan.tiling, plan.n_outer, plan.n_lam
    t_k, t_l, m = tiling.t_k, tiling.t_l, tiling.m
    per_point = [q for q in plan.full_names if q != "valid"]

    def store_tile(rows: slice, cols: slice, full, outer, lam_ok, write_outer: bool) -> None:
        kk, ll = rows.stop - rows.start, cols.stop - cols.start
        # valid = (the steady state's validity) x (λ's own): λ's row copied to every
        # row, then the rows without a steady state cleared (faster than a broadcast
        # logical_and into fresh memory).
        valid = full_out["valid"][rows, cols]
        np.copyto(valid, lam_ok[None, :ll])
        no_steady_state = ~outer["valid"][:kk]
        if no_steady_state.any():
            valid[no_steady_state] = False
        for q in per_point:
            # With λ fixed (T_l = 1) the λ-free quantities are per point too.
            value = full[q] if q in full else outer[q][:, None]
            full_out[q][rows, cols] = value[:kk, :ll]
        if write_outer:
            for q in plan.outer_names:
                outer_out[q][rows] = outer[q][:kk]

    if tiling.n_tl == 1:
        # Consecutive tiles are consecutive rows: one copy per quantity.
        r0 = first * t_k
        rows = slice(r0, min(r0 + m * t_k, n_outer))
        full = {q: v.reshape(m * t_k, t_l) for q, v in full.items()}
        outer = {q: v.reshape(m * t_k) for q, v in outer.items()}
        store_tile(rows, slice(0, n_lam), full, outer, lam_ok[0], True)
        return (rows.stop - rows.start) * n_lam
    done = 0
    for i in range(min(m, tiling.n_tiles - first)):
        tk, tl = divmod(first + i, tiling.n_tl)
        rows = slice(tk * t_k, min((tk + 1) * t_k, n_outer))
        cols = slice(tl * t_l, min((tl + 1) * t_l, n_lam))
        tile_full = {q: v[i] for q, v in full.items()}
        tile_outer = {q: v[i] for q, v in outer.items()}
        store_tile(rows, cols, tile_full, tile_outer, lam_ok[i], tl == 0)
        done += (rows.stop - rows.start) * (cols.stop - cols.start)
    return done


def _progress(total: int, quiet: bool, n_devices: int, initial: int = 0, where: str | None = None):
    """The progress bar: points done (computed and, for a store, written), points/s
    and the time left, over all devices; on a terminal only (never into a log), and
    left on screen at the end, so that a finished sweep shows what it did.  Until the
    first chunk is done (it waits for XLA's compilation) the bar says "compiling"."""
    from .._output.progress import Progress

    if where is None:
        where = f" on {n_devices} devices" if n_devices > 1 else ""
    return Progress("sweep" + where, quiet=quiet).bar(total=total, initial=initial, unit="pt",
                                                      first="compiling")



def _var_attrs(plan: "_Plan", q: str) -> dict[str, str]:
    """A data variable's ``long_name`` and ``units`` (none where dimensionless)."""
    units, long_name = plan.meta[q]
    return {"long_name": long_name} | ({} if units is None else {"units": units})


def _dataset(
    plan: _Plan,
    axes: dict[str, np.ndarray],
    fixed: dict[str, float],
    spacing: dict[str, str],
    attrs: Mapping[str, Any] | None,
    full_out: dict[str, np.ndarray],
    outer_out: dict[str, np.ndarray],
) -> "xr.Dataset":
    """Label the host arrays: dimensions in the order of the axes (λ moved back from
    last place by a view, no copy), units and provenance in the attributes."""
    import xarray as xr

    from .. import __version__

    names, other, other_shape = plan.names, plan.other, plan.other_shape

    def full_array(q: str) -> np.ndarray:
        array = full_out[q].reshape(other_shape + (plan.n_lam,))
        if plan.lam_swept:
            return np.moveaxis(array, -1, names.index("lam"))
        return array.reshape(other_shape)

    coords = {}
    for n in names:
        attrs_n = {
            "units": plan.axis_units(n)[0],
            "long_name": plan.axis_units(n)[1],
            "spacing": spacing.get(n) or infer_spacing(axes[n]),
        }
        coords[n] = (n, axes[n], attrs_n)

    data_vars = {}
    for q in plan.meta:
        if q in full_out:
            data_vars[q] = (names, full_array(q), _var_attrs(plan, q))
        elif q in outer_out:
            data_vars[q] = (other, outer_out[q].reshape(other_shape), _var_attrs(plan, q))

    fixed_only = {n: v for n, v in fixed.items() if n not in axes}
    ds_attrs: dict[str, Any] = {
        "title": "tethered-subsatellite stability sweep over " + ", ".join(names),
        "source": (
            "tetherjax: linearized in-plane motion of a tethered subsatellite, "
            "Eqs. (15)-(16) of Onoda & Watanabe, 'Tethered Subsatellite Swinging from "
            "Atmospheric Gradients' (J. Guidance, Control, and Dynamics, Engineering Note)"
        ),
        "tetherjax_version": __version__,
        "swept": " ".join(names),
        "fixed_parameters": "; ".join(
            with_unit(f"{n} = {v:.10g}", plan.axis_units(n)[0]) for n, v in fixed_only.items()
        ),
    }
    for n, v in fixed_only.items():
        ds_attrs[f"fixed_{n}"] = v
    ds_attrs.update(attrs or {})
    return xr.Dataset(data_vars, coords, ds_attrs)
