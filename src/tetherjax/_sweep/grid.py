"""The grid of a sweep: what it can compute (quantities and their units), how its
axes, fixed values and quantities are checked, and how the grid is laid out and cut
into tiles (:class:`_Plan`, :class:`_Tiling`).  Shared by the in-memory driver
(:mod:`tetherjax._sweep.engine`), the Zarr store (:mod:`tetherjax._sweep.store`) and the
tile kernel (:mod:`tetherjax._sweep.tiles`); it imports none of them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any, NamedTuple

import numpy as np

from .._equilibrium.steady_state import MAX_TETHER_TO_RADIUS
from .._model.params import _RANGES, FIELDS, LONG_NAMES, PAPER, UNITS, ParameterError, _range_text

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

DEFAULT_CHUNK_SIZE_NO_SPECTRUM = 1 << 23
"""Points per block otherwise: the Routh-Hurwitz broadcast over λ needs a few bytes
per point (a 2^23-point block uses about 20 MiB), and bigger blocks amortise the
per-dispatch cost and shorten the last block's copy, which nothing overlaps
(measured on the 256³ stable-only sweep, results kept: median 10.6 ms with 2^22-point
blocks, 9.4 ms with 2^23, 9.3 ms with 2^24)."""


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


# --------------------------------------------------------------------------- inputs


def _check_axes(axes: Mapping[str, Any], physical: bool = False) -> dict[str, np.ndarray]:
    """1-D float axes; their names are Params fields unless ``physical`` (an input map
    checks them)."""
    if not isinstance(axes, Mapping) or not axes:
        raise ValueError("axes must be a non-empty mapping {field name: 1-D array}")
    out: dict[str, np.ndarray] = {}
    for name, values in axes.items():
        if not physical and name not in FIELDS:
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


def _check_quantities(
    quantities: Iterable[str] | str | None,
    catalogue: Mapping[str, Any] = QUANTITY_META,
) -> frozenset[str]:
    if quantities is None:
        return frozenset(catalogue)
    if isinstance(quantities, str):
        quantities = [quantities]
    chosen = set()
    for q in quantities:
        if q not in catalogue:
            raise ValueError(f"unknown quantity {q!r}; quantities are {', '.join(catalogue)}")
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
    # The input map (None: the axes are Params fields, the identity) and what it adds:
    # the quantities' and the axes' (units, long name).
    input_map: Any = None
    meta: Mapping[str, tuple[str | None, str]] = QUANTITY_META
    axis_meta: Mapping[str, tuple[str, str]] | None = None

    def axis_units(self, name: str) -> tuple[str, str]:
        """(units, long name) of an axis."""
        if self.axis_meta is not None:
            return self.axis_meta[name]
        return UNITS[name], LONG_NAMES[name]


def _plan(
    axes: dict[str, np.ndarray],
    wanted: frozenset[str],
    chunk: int,
    inputs: Any = None,
) -> _Plan:
    """The plan of a sweep; ``inputs`` (:class:`_Inputs`) for a sweep through an input
    map (:mod:`tetherjax._physics.inputs`), None for the identity."""
    names = tuple(axes)
    lam_swept = "lam" in axes
    other = tuple(n for n in names if n != "lam")
    other_shape = tuple(axes[n].size for n in other)
    n_outer = math.prod(other_shape)
    n_lam = axes["lam"].size if lam_swept else 1
    if inputs is None:
        input_map, meta, axis_meta = None, QUANTITY_META, None
    else:
        input_map, meta, axis_meta = inputs.map, inputs.meta, inputs.axis_meta
    chosen = [q for q in meta if q in wanted]
    full_names = tuple(q for q in chosen if q not in LAMBDA_FREE or not lam_swept)
    outer_names = tuple(q for q in chosen if q in LAMBDA_FREE and lam_swept)
    tiling = _tiling(n_outer, n_lam, chunk)
    return _Plan(
        names, other, other_shape, lam_swept, n_outer, n_lam, wanted, full_names, outer_names,
        tiling, input_map, meta, axis_meta,
    )



class _Inputs(NamedTuple):
    """A sweep's input map, bound to its axes: the static map, the quantities it adds to
    the core's, (units, long name) of every input, its traced data and a description."""

    map: Any
    meta: Mapping[str, tuple[str | None, str]]
    axis_meta: Mapping[str, tuple[str, str]]
    aux: Any
    describe: dict[str, Any]


def _check_inputs(
    axes: Mapping[str, Any],
    fixed: Mapping[str, Any] | None,
    quantities: Iterable[str] | str | None,
    inputs: Any = None,
) -> tuple[dict[str, np.ndarray], dict[str, float], frozenset[str], _Inputs | None]:
    """Check a sweep's arguments.  Without ``inputs`` the axes and fixed values are
    Params fields (the identity map); with it, the inputs object checks them and binds
    its map to the axes (e.g. :class:`tetherjax._physics.inputs.SystemInputs`)."""
    if inputs is None:
        checked = _check_axes(axes)
        return checked, _check_fixed(fixed, checked), _check_quantities(quantities), None
    checked = _check_axes(axes, physical=True)
    fixed_values = inputs.check(checked, dict(fixed or {}))
    bound = inputs.bind(checked)
    meta = dict(QUANTITY_META) | bound.quantities()
    axis_meta = {n: inputs.axis_meta(n) for n in inputs.names()}
    wanted = _check_quantities(quantities, meta)
    return checked, fixed_values, wanted, _Inputs(bound, meta, axis_meta, inputs.aux(bound),
                                                  inputs.describe())
