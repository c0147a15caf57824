"""Parameter sweeps: the stability kernels over N-D grids, evaluated in bounded chunks.

Data flow.  A sweep is given 1-D axes (one per swept :class:`Params` field, in
dimension order) and scalar values for the other fields.  No N-D copy of the inputs is
ever built on the host: the grid is cut into tiles of fixed shape, a chunk of tiles at
a time goes through one jitted kernel that turns tile indices into per-axis indices,
gathers the parameter values from the 1-D axes and runs the core kernels on them, and
each chunk's results are copied into preallocated host arrays, which become the
:class:`xarray.Dataset`.  The working memory is that of one chunk, whatever the grid
size, and the results do not depend on the chunk size, bit for bit (see
:class:`_Tiling` for what that takes on XLA's CPU backend).

λ is special.  It enters the characteristic polynomial linearly (see
:mod:`tetherjax._stability.routh_hurwitz`), so the λ-free parts of the Routh-Hurwitz test
(:func:`lambda_form`) are computed once per point of the *other* axes and the test
itself (:func:`stable_in_lambda`) is a cheap broadcast over the λ axis.  The grid is
therefore laid out internally as (points of the other axes, λ); the λ-free results
(the steady state, λ* and its Eq. (21) approximation) are computed once per point of
the other axes and stored without a λ dimension.
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._equilibrium.steady_state import MAX_TETHER_TO_RADIUS, assumptions_hold, equilibrium
from .._model.params import _RANGES, FIELDS, LONG_NAMES, PAPER, UNITS, ParameterError, Params, _range_text
from .._spectrum.quartic import least_stable_mode
from .._stability.routh_hurwitz import lambda_crit, lambda_crit_approx, lambda_form, stable_in_lambda

if TYPE_CHECKING:  # pragma: no cover
    import xarray as xr

# name: (units, long name); units None for booleans.
QUANTITY_META: dict[str, tuple[str | None, str]] = {
    "growth_rate": (
        "1/s",
        "growth rate max Re s of the least stable mode (> 0: the swinging grows)",
    ),
    "frequency": ("rad/s", "angular frequency |Im s| of the least stable mode"),
    "stable": (
        None,
        "exactly stable: Routh-Hurwitz on the characteristic polynomial of Eqs. (15)-(16)",
    ),
    "valid": (None, "a steady state exists (Eqs. (10)-(13)) and every input is physical"),
    "assumptions_ok": (
        None,
        f"valid and the model applies: l_s / R <= {MAX_TETHER_TO_RADIUS:g} "
        "(gravity linearised, Eq. (9))",
    ),
    "lambda_crit": (
        "1/m",
        "exact critical density gradient λ* (largest root of the Hurwitz determinant Δ3)",
    ),
    "lambda_crit_approx": (
        "1/m",
        "approximate critical density gradient, right-hand side of Eq. (21)",
    ),
    "X": ("m", "steady-state local-vertical offset X_s, Eqs. (10)-(13)"),
    "Z": ("m", "steady-state along-track offset Z_s, Eq. (25)"),
    "l": ("m", "steady-state tether length l_s, Eqs. (12)-(13)"),
    "tension_m": ("N/kg", "steady tether tension per subsatellite mass T_s/m, Eq. (10)"),
    "strain": ("1", "steady tether strain ε = (l_s - l0)/l0, Eqs. (22), (24)"),
}

QUANTITIES: tuple[str, ...] = tuple(QUANTITY_META)
"""Data variables a sweep can compute (``valid`` is always included)."""

LAMBDA_FREE: frozenset[str] = frozenset(
    {"lambda_crit", "lambda_crit_approx", "X", "Z", "l", "tension_m", "strain", "assumptions_ok"}
)
"""Quantities that do not depend on λ: in a sweep over λ they have no λ dimension."""

_EQUILIBRIUM_FIELDS = ("X", "Z", "l", "tension_m", "strain")
_MODE_FIELDS = ("growth_rate", "frequency")

DEFAULT_CHUNK_SIZE = 1 << 18
"""Points per block when the spectrum (``growth_rate``, ``frequency``) is computed:
its XLA temporaries take about 0.35 kB per point, so a block needs about 90 MiB."""

DEFAULT_CHUNK_SIZE_NO_SPECTRUM = 1 << 22
"""Points per block otherwise: the Routh-Hurwitz broadcast over λ needs a few bytes
per point (a 2^22-point block uses about 10 MiB), and bigger blocks amortise the
per-dispatch cost."""


# --------------------------------------------------------------------------- kernel


class _Tiling(NamedTuple):
    """How the grid, laid out as (points of the other axes, λ), is cut.

    The unit of work is a *tile* of T_k points of the other axes × T_l values of λ.
    The tile shape depends on the grid only, never on the chunk size; a chunk is m
    consecutive tiles, evaluated as arrays of shape (m, T_k, T_l).  That is what makes
    results independent of the chunk size, bit for bit: XLA's CPU backend fuses
    multiply-adds into FMAs and vectorises the innermost dimension, rounding the
    vector body and the scalar remainder of a loop differently, so a point's last bit
    can depend on where it sits in the arrays.  Here every point sits at the same
    place of a same-shaped tile whatever the chunking: T_k and T_l (unless 1) are
    multiples of :data:`ALIGN`, so no vector loop has a remainder, and m >= 2, so
    XLA neither drops the tile dimension nor splits the work for threads anywhere
    but between tiles.
    """

    t_k: int  # points of the other axes per tile
    t_l: int  # λ values per tile
    n_tk: int  # tiles along the other axes
    n_tl: int  # tiles along λ
    m: int  # tiles per chunk

    @property
    def n_tiles(self) -> int:
        return self.n_tk * self.n_tl


ALIGN = 64
"""Tile sides are multiples of this (8 AVX-512 doubles × LLVM's interleaving)."""

TILE_POINTS = 1 << 15
"""Target points per tile."""

MAX_LAM_TILE = 4096
"""Longest λ segment in one tile (longer λ axes are cut into segments)."""


def _round_up(n: int, step: int) -> int:
    return -(-n // step) * step


def _tiling(n_outer: int, n_lam: int, chunk: int) -> _Tiling:
    t_l = 1 if n_lam == 1 else min(_round_up(n_lam, ALIGN), MAX_LAM_TILE)
    t_k = max(ALIGN, (TILE_POINTS // t_l) // ALIGN * ALIGN)
    t_k = min(t_k, _round_up(n_outer, ALIGN))
    n_tk, n_tl = -(-n_outer // t_k), -(-n_lam // t_l)
    m = max(2, min(chunk // (t_k * t_l), n_tk * n_tl))
    return _Tiling(t_k, t_l, n_tk, n_tl, m)


@functools.partial(
    jax.jit, static_argnames=("other", "other_shape", "tiling", "wanted", "lam_swept")
)
def _sweep_chunk(
    first_tile: jax.Array,
    other_axes: tuple[jax.Array, ...],
    lam_axis: jax.Array,
    fixed: dict[str, jax.Array],
    *,
    other: tuple[str, ...],
    other_shape: tuple[int, ...],
    tiling: _Tiling,
    wanted: frozenset[str],
    lam_swept: bool,
):
    """One chunk of a sweep: tiles ``first_tile .. first_tile + m - 1``.

    The grid is built here from the 1-D axes: tile index -> flat index of the other
    axes -> per-axis indices -> gathered values.  Indices past the end (the padding
    of the last tile and chunk) are clipped and the host discards them.  Returns
    ``(full, outer, lam_ok)``: arrays of shape (m, T_k, T_l) for the λ-dependent
    quantities, (m, T_k) for the λ-free ones (and the λ-free part of ``valid``), and
    the λ part of ``valid``, (m, T_l).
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
    # Over a λ axis the λ-free kernels run at λ = 0 (they ignore λ, and the steady
    # state's existence does not depend on it); otherwise at the fixed λ (T_l = 1).
    p_outer = Params(**column, lam=jnp.zeros((m, t_k, 1)) if lam_swept else lam)
    form = lambda_form(p_outer)

    full: dict[str, jax.Array] = {}
    if "stable" in wanted:
        full["stable"] = stable_in_lambda(form, lam)
    if wanted & set(_MODE_FIELDS):
        mode = least_stable_mode(p_outer.replace(lam=lam))
        for name in _MODE_FIELDS:
            if name in wanted:
                full[name] = getattr(mode, name)

    outer: dict[str, jax.Array] = {}
    eq = equilibrium(p_outer)
    outer["valid"] = eq.valid[..., 0]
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
    lam_ok = (jnp.isfinite(lam) & (lam >= 0))[:, 0, :]
    return full, outer, lam_ok


# --------------------------------------------------------------------------- inputs


def _check_axes(axes: Mapping[str, Any]) -> dict[str, np.ndarray]:
    if not isinstance(axes, Mapping) or not axes:
        raise ValueError("axes must be a non-empty mapping {field name: 1-D array}")
    out: dict[str, np.ndarray] = {}
    for name, values in axes.items():
        if name not in FIELDS:
            raise ValueError(f"axis {name!r} is not a Params field; fields are {', '.join(FIELDS)}")
        try:
            array = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"axis {name!r} must be a 1-D array of real numbers") from None
        if array.ndim != 1 or array.size == 0:
            raise ValueError(
                f"axis {name!r} must be a non-empty 1-D array, got shape {array.shape}"
            )
        if not np.all(np.isfinite(array)):
            raise ValueError(f"axis {name!r} has non-finite values")
        out[name] = array
    return out


def _check_fixed(fixed: Mapping[str, Any] | None, swept: Iterable[str]) -> dict[str, float]:
    fixed = dict(fixed or {})
    swept = set(swept)
    values: dict[str, float] = {}
    for name, value in fixed.items():
        if name not in FIELDS:
            raise ValueError(
                f"fixed field {name!r} is not a Params field; fields are {', '.join(FIELDS)}"
            )
        if name in swept:
            raise ValueError(f"field {name!r} is both swept (an axis) and fixed")
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ValueError(f"fixed {name} must be a real number, got {value!r}")
        lo, hi, inclusive = _RANGES[name]
        v = float(value)
        if not (math.isfinite(v) and (v >= lo if inclusive else v > lo) and v < hi):
            raise ParameterError(
                f"fixed {name} = {value!r} {UNITS[name]} ({LONG_NAMES[name]}) is outside "
                f"the allowed range {_range_text(name)} {UNITS[name]}"
            )
        values[name] = v
    for name in FIELDS:
        if name not in swept and name not in values:
            values[name] = PAPER[name]
    return values


def _check_quantities(quantities: Iterable[str] | str | None) -> frozenset[str]:
    if quantities is None:
        return frozenset(QUANTITIES)
    if isinstance(quantities, str):
        quantities = [quantities]
    chosen = set()
    for q in quantities:
        if q not in QUANTITY_META:
            raise ValueError(f"unknown quantity {q!r}; quantities are {', '.join(QUANTITIES)}")
        chosen.add(q)
    return frozenset(chosen | {"valid"})


def _check_chunk_size(chunk_size: int | None, wanted: frozenset[str]) -> int:
    if chunk_size is None:
        spectrum = bool(wanted & set(_MODE_FIELDS))
        return DEFAULT_CHUNK_SIZE if spectrum else DEFAULT_CHUNK_SIZE_NO_SPECTRUM
    integer = isinstance(chunk_size, (int, np.integer)) and not isinstance(chunk_size, bool)
    if not integer or chunk_size < 1:
        raise ValueError(
            f"chunk_size must be a positive integer (points per chunk), got {chunk_size!r}"
        )
    return int(chunk_size)


def infer_spacing(values: np.ndarray) -> str:
    """``"log"`` for a positive geometric progression (or positive values spanning more
    than a factor 20), else ``"linear"``: how an axis is best drawn."""
    values = np.asarray(values, dtype=np.float64)
    if values.size < 2 or not np.all(values > 0):
        return "linear"
    steps = np.diff(values)
    if values.size >= 3 and np.allclose(steps, steps[0], rtol=1e-6, atol=0):
        return "linear"
    ratios = np.diff(np.log(values))
    if values.size >= 3 and np.allclose(ratios, ratios[0], rtol=1e-6, atol=0):
        return "log"
    return "log" if values.max() / values.min() > 20 else "linear"


# --------------------------------------------------------------------------- driver


def sweep(
    axes: Mapping[str, Any],
    fixed: Mapping[str, float] | None = None,
    quantities: Iterable[str] | str | None = None,
    *,
    quiet: bool = False,
    chunk_size: int | None = None,
    spacing: Mapping[str, str] | None = None,
    attrs: Mapping[str, Any] | None = None,
    devices: int | Sequence[Any] | None = None,
    store: str | os.PathLike[str] | None = None,
) -> "xr.Dataset":
    """Evaluate the stability kernels over the grid spanned by 1-D parameter axes.

    Args:
        axes: ``{field: 1-D array}`` for the swept :class:`Params` fields, in dimension
            order (e.g. ``{"lam": np.geomspace(1e-6, 1e-3, 300), "ea_m": [5, 10, 20]}``);
            values in the field's unit (:data:`tetherjax.UNITS`), finite.
        fixed: values of other fields; fields in neither take the Note's values
            (:data:`tetherjax._model.params.PAPER`).  Each must be inside its own range.
        quantities: data variables to compute, a subset of :data:`QUANTITIES`
            (default: all); ``valid`` is always included.
        quiet: no progress bar (otherwise one appears on sweeps longer than a second).
        chunk_size: points per block (default 2^18 with the spectrum, 2^22 without);
            bounds the working memory; the results do not depend on it, bit for bit.
        spacing: ``{field: "log" | "linear"}``, how each axis is best drawn (stored as
            the coordinate's ``spacing`` attribute; inferred where not given).
        attrs: extra global attributes (strings or numbers) for the Dataset.
        devices: the local JAX devices to spread the chunks over: None for all of
            ``jax.local_devices()`` (several GPUs, or CPU devices forced with
            ``XLA_FLAGS=--xla_force_host_platform_device_count=N``), an integer n
            for the first n, or a sequence of devices.  The results do not depend
            on it, bit for bit.
        store: a folder ``PATH.zarr``: write the results there block by block
            (a chunked Zarr store, :mod:`tetherjax._sweep.store`) instead of holding them
            in memory, resume from the blocks a killed run already finished, and
            return the store opened lazily with :func:`xarray.open_zarr`.  In a
            multi-host run (``jax.distributed``) every process computes its share
            of the blocks into the same store.

    Returns:
        :class:`xarray.Dataset` with one dimension per axis (coordinates carry
        ``units``, ``long_name`` and ``spacing``) and the data variables

        - ``growth_rate`` (1/s), ``frequency`` (rad/s): the least stable mode
          (:func:`least_stable_mode`), NaN where ``valid`` is False;
        - ``stable`` (bool): exact Routh-Hurwitz stability (:func:`is_stable`; over a λ
          axis computed as ``stable_in_lambda(lambda_form(p), λ)``, bit-identical);
        - ``valid`` (bool): a steady state exists and the inputs are physical;
        - ``lambda_crit`` (exact λ*), ``lambda_crit_approx`` (Eq. (21)) (1/m), and the
          steady state ``X``, ``Z``, ``l`` (m), ``tension_m`` (N/kg), ``strain``:
          these do not depend on λ, so over a λ axis they lack the λ dimension (xarray
          broadcasts them where needed) and are evaluated at the steady state, which
          exists independently of λ.

        Global attributes record the fixed parameters (``fixed_<field>``, and
        ``fixed_parameters`` as text), the swept fields and the tetherjax version.
    """
    axes = _check_axes(axes)
    fixed_values = _check_fixed(fixed, axes)
    wanted = _check_quantities(quantities)
    chunk = _check_chunk_size(chunk_size, wanted)
    spacing = dict(spacing or {})
    for n, value in spacing.items():
        if n not in axes or value not in ("log", "linear"):
            raise ValueError(
                f"spacing must map swept axes to 'log' or 'linear', got {n!r}: {value!r}"
            )

    if store is not None:
        from .store import sweep_to_store

        return sweep_to_store(
            store, axes, fixed_values, wanted, chunk, spacing, attrs, quiet, devices
        )
    from .sharding import process_info

    if process_info()[1] > 1:
        raise ValueError(
            "a multi-host sweep (jax.process_count() > 1) needs store=PATH.zarr on a "
            "file system all hosts share: each process writes its own blocks there"
        )
    plan = _plan(axes, wanted, chunk)
    full_out, outer_out = _evaluate(plan, axes, fixed_values, quiet, devices)
    return _dataset(plan, axes, fixed_values, spacing, attrs, full_out, outer_out)


class _Plan(NamedTuple):
    """The static description of a sweep: layout (points of the other axes, λ)."""

    names: tuple[str, ...]  # swept fields, dimension order
    other: tuple[str, ...]  # swept fields but λ, in order
    other_shape: tuple[int, ...]
    lam_swept: bool
    n_outer: int
    n_lam: int
    wanted: frozenset[str]
    full_names: tuple[str, ...]  # stored per grid point
    outer_names: tuple[str, ...]  # stored per point of the other axes (λ-free)
    tiling: _Tiling


def _plan(axes: dict[str, np.ndarray], wanted: frozenset[str], chunk: int) -> _Plan:
    names = tuple(axes)
    lam_swept = "lam" in axes
    other = tuple(n for n in names if n != "lam")
    other_shape = tuple(axes[n].size for n in other)
    n_outer = math.prod(other_shape)
    n_lam = axes["lam"].size if lam_swept else 1
    chosen = [q for q in QUANTITIES if q in wanted]
    full_names = tuple(q for q in chosen if q not in LAMBDA_FREE or not lam_swept)
    outer_names = tuple(q for q in chosen if q in LAMBDA_FREE and lam_swept)
    tiling = _tiling(n_outer, n_lam, chunk)
    return _Plan(
        names, other, other_shape, lam_swept, n_outer, n_lam, wanted, full_names, outer_names, tiling
    )


class _Kernel:
    """The chunk kernel of a plan on D local devices: one step evaluates D chunks, one
    per device, through :func:`tetherjax._sweep.sharding.per_device` (``jax.shard_map``).
    Every device runs the single-device program on a chunk of the same shape, so a
    point's result does not depend on the number of devices, bit for bit.  With one
    device the jitted :func:`_sweep_chunk` is called directly.

    Each device may have its own axes (a store sweep hands each device another block
    of the grid) or share the same (an in-memory sweep hands them other tiles)."""

    def __init__(self, plan: "_Plan", fixed: dict[str, float], devices: tuple[Any, ...]) -> None:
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
        )
        fixed = {n: v for n, v in fixed.items() if n != "lam"}
        if self.n == 1:
            self.fixed = {n: jnp.float64(v) for n, v in fixed.items()}
        else:
            self.mesh = _sharding.mesh(devices)
            self.fn = _sharded_chunk(devices, **self.static)
            self.fixed = {n: _sharding.stacked(self.mesh, np.full(self.n, v)) for n, v in fixed.items()}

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

    def run(self, firsts: list[int], placed):
        """Dispatch (asynchronously) chunks starting at tiles ``firsts`` (D of them)."""
        other_axes, lam_axis = placed
        if self.n == 1:
            return _sweep_chunk(firsts[0], other_axes, lam_axis, self.fixed, **self.static)
        firsts_d = np.asarray(firsts, dtype=np.int64)
        return self.fn(firsts_d, other_axes, lam_axis, self.fixed)

    def fetch(self, result) -> list[tuple[dict, dict, np.ndarray]]:
        """The host copy of a step's results, one ``(full, outer, lam_ok)`` per device."""
        host = jax.tree.map(np.asarray, result)
        if self.n == 1:
            return [host]
        return [jax.tree.map(lambda a, i=i: a[i], host) for i in range(self.n)]


@functools.lru_cache(maxsize=32)
def _sharded_chunk(devices: tuple[Any, ...], **static: Any):
    from .sharding import per_device

    return per_device(functools.partial(_sweep_chunk, **static), devices, 4)


def _host_arrays(plan: "_Plan") -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Empty host arrays for a plan's results: (points of the other axes, λ) for the
    per-point quantities, (points of the other axes,) for the λ-free ones."""
    dtype = {q: (np.bool_ if QUANTITY_META[q][0] is None else np.float64) for q in QUANTITIES}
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
        valid = full_out["valid"][rows, cols]
        np.logical_and(outer["valid"][:kk, None], lam_ok[None, :ll], out=valid)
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


def _progress(total: int, quiet: bool, n_devices: int, initial: int = 0):
    """The progress bar: points done (computed and, for a store, written), points/s
    and the time left, over all devices; on a terminal only (never into a log), and
    left on screen at the end, so that a finished sweep shows what it did."""
    import sys

    from tqdm.auto import tqdm

    where = f" on {n_devices} devices" if n_devices > 1 else ""
    return tqdm(
        total=total,
        initial=initial,
        disable=quiet or not sys.stderr.isatty(),
        delay=0.0,  # at once: the first chunk waits for the compilation
        unit="pt",
        unit_scale=True,
        desc="sweep" + where,
        leave=True,
    )


def _evaluate(
    plan: _Plan,
    axes: dict[str, np.ndarray],
    fixed: dict[str, float],
    quiet: bool,
    devices: tuple[Any, ...] | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Run the chunks and fill the host arrays: (points of the other axes, λ) for
    the per-point quantities, (points of the other axes,) for the λ-free ones.
    With D devices, D consecutive chunks go out per step, one per device."""
    from .sharding import resolve_devices

    devices = resolve_devices(devices)
    kernel = _Kernel(plan, fixed, devices)
    full_out, outer_out = _host_arrays(plan)
    lam_axis = axes["lam"] if plan.lam_swept else np.array([fixed["lam"]])
    placed = kernel.place([(tuple(axes[n] for n in plan.other), lam_axis)])

    tiling = plan.tiling
    chunk_starts = list(range(0, tiling.n_tiles, tiling.m))
    steps = [chunk_starts[i : i + kernel.n] for i in range(0, len(chunk_starts), kernel.n)]

    def dispatch(firsts: list[int]):
        # A short last step repeats its last chunk on the idle devices (dropped).
        return firsts, kernel.run(firsts + firsts[-1:] * (kernel.n - len(firsts)), placed)

    def store(firsts: list[int], result) -> int:
        host = kernel.fetch(result)
        return sum(_copy_out(plan, full_out, outer_out, f, *h) for f, h in zip(firsts, host))

    pending = dispatch(steps[0])  # compiles (or loads) the kernel before the bar starts
    with _progress(plan.n_outer * plan.n_lam, quiet, kernel.n) as bar:
        # One step in flight while the previous one is copied out (JAX dispatches
        # asynchronously), so the host copy overlaps the next step's computation.
        for firsts in steps[1:]:
            following = dispatch(firsts)
            bar.update(store(*pending))
            pending = following
        bar.update(store(*pending))
    return full_out, outer_out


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
            "units": UNITS[n],
            "long_name": LONG_NAMES[n],
            "spacing": spacing.get(n) or infer_spacing(axes[n]),
        }
        coords[n] = (n, axes[n], attrs_n)

    def var_attrs(q: str) -> dict[str, str]:
        units, long_name = QUANTITY_META[q]
        return {"long_name": long_name} | ({} if units is None else {"units": units})

    data_vars = {}
    for q in QUANTITIES:
        if q in full_out:
            data_vars[q] = (names, full_array(q), var_attrs(q))
        elif q in outer_out:
            data_vars[q] = (other, outer_out[q].reshape(other_shape), var_attrs(q))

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
        "fixed_parameters": "; ".join(f"{n} = {v:.10g} {UNITS[n]}" for n, v in fixed_only.items()),
    }
    for n, v in fixed_only.items():
        ds_attrs[f"fixed_{n}"] = v
    ds_attrs.update(attrs or {})
    return xr.Dataset(data_vars, coords, ds_attrs)
