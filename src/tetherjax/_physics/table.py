"""A traceable NRLMSIS: ln ρ tabulated once on a fine altitude grid, as a smooth
piecewise-cubic (Hermite) interpolant that ``jit``, ``vmap`` and ``grad`` see through.

:meth:`MSISAtmosphere.tabulate <tetherjax.MSISAtmosphere.tabulate>` builds a
:class:`TabulatedAtmosphere`.  The interpolant is interpax's cubic Hermite spline
(``interpax.interp1d(method="cubic", fx=...)``, evaluated by :func:`_hermite`) with the values f_i = ln ρ(h_i) and
slopes d_i = d ln ρ/dh at nodes h_i, and λ = -d ln ρ/dh is the derivative of that same
interpolant, so λ is exactly the gradient of the density the table returns (the
physical chain's derivatives are consistent).

How the table is made, and why.  pymsis computes in single precision: ln ρ carries a
round-off noise σ ≈ 1.5e-6 (see :mod:`tetherjax._physics.atmosphere`).  Interpolating
raw samples would put that noise into λ as σ/Δh, far above 1e-4 of λ at fine spacings.
Instead (f_i, d_i) are the least-squares fit of the Hermite interpolant to
``SAMPLES_PER_CELL`` direct pymsis samples per cell (on altitudes float32 represents
exactly, as the host path does), so the noise averages out and the fit is the model's
smooth mean.  Nodes are spaced by a fixed fraction of the local scale height H = 1/λ
(``NODES_PER_SCALE_HEIGHT`` = 8 per H; H from the host path on a 1-km pilot grid), which
makes the interpolation error about the same fraction of λ everywhere.  Measured in
``tests/test_table.py`` against direct pymsis over 90-900 km: ρ to ≤ 1e-5 relative,
λ to ≤ 1e-4 relative of a local least-squares slope of 2049 direct samples.

Solar activity.  A table is made for each of a set of *cases* (activity levels, or any
other MSIS inputs: a sweep over presets gets one case per preset, exact at each), and
optionally over a grid of F10.7 *levels* (``f107`` nodes, with the 81-day mean equal to
the daily value, as the presets define activity levels; Ap fixed): a query between
levels is a cubic (interpax's ``"cubic"``: C1, central-difference slopes) interpolation
in F10.7 of the altitude interpolants, so ρ and λ are smooth, differentiable functions of F10.7 too.  Ap and the
81-day mean are not interpolated separately: a sweep over them (or over presets) gets
one exact case per value, which costs one fit each and no interpolation error, and a
smooth dependence (for gradients) is offered for the solar-flux level, the input a
mission designer varies; a 3-D table (altitude × F10.7 × Ap) would multiply the build
time by the Ap levels for a derivative nobody has asked for yet.

Tables are cached on disk (:func:`cache_folder`: beside the CLI's compilation cache),
keyed by the SHA-256 of every input that changes them, written atomically
(temporary file + :func:`os.replace`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .atmosphere import MSIS_ALTITUDE_RANGE, AtmosphereSample, _grid, _MSIS_FIELDS

TABLE_FORMAT = "tetherjax-msis-table/1"
NODES_PER_SCALE_HEIGHT = 8.0
"""Nodes per local scale height H (cell width H/8): measured λ errors ≤ 4e-5 over
90-900 km (with H/6 up to 8e-5 at solar minimum, with H/4 up to 3e-4 near 95 km)."""
SAMPLES_PER_CELL = 32
"""Direct pymsis samples per cell for the least-squares fit (noise / sqrt(32))."""
DEFAULT_RANGE = (60e3, MSIS_ALTITUDE_RANGE[1])
"""Default altitude range of a table (m): the accuracy is tested over 90-900 km."""


def cache_folder() -> Path | None:
    """Where tables are kept: ``$TETHERJAX_CACHE_DIR/atmosphere`` if that is set
    (``off``: no cache), else ``$XDG_CACHE_HOME/tetherjax/atmosphere`` or
    ``~/.cache/tetherjax/atmosphere``, beside the compilation cache ``.../jax``."""
    folder = os.environ.get("TETHERJAX_CACHE_DIR")
    if folder == "off":
        return None
    if folder:
        return Path(folder) / "atmosphere"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "tetherjax" / "atmosphere"


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True)
class TabulatedAtmosphere:
    """NRLMSIS tabulated in altitude (and optionally F10.7): pure JAX, traceable.

    Attributes (arrays are pytree leaves, so a table can be passed into jitted code):
        nodes: (n_h,) node altitudes (m).
        log_density: (n_case, n_level, n_h) ln ρ at the nodes (ρ in kg/m³).
        slope: (n_case, n_level, n_h) d ln ρ/dh at the nodes (1/m).
        levels: (n_level,) F10.7 levels (sfu) of the table; one level: no F10.7 axis.
        case: which case each query uses (integer index; any shape, broadcasting).
        f107: F10.7 of each query (sfu; broadcasting); used only with several levels.
        altitude_range: (lo, hi) in m, where :meth:`sample` answers (static).
        inputs: description of the cases (static, for dataset attributes).

    Examples:
        >>> import tetherjax as tj
        >>> table = tj.MSISAtmosphere.from_preset("moderate").tabulate()   # pure JAX: jit, vmap, grad
        >>> exact = tj.MSISAtmosphere.from_preset("moderate").sample(150e3)
        >>> print(abs(float(table.sample(150e3).lam) / float(exact.lam) - 1) < 1e-3)
        True
    """

    nodes: Any
    log_density: Any
    slope: Any
    levels: Any
    case: Any = 0
    f107: Any = None
    altitude_range: tuple[float, float] = DEFAULT_RANGE
    inputs: tuple = ()

    traceable: ClassVar[bool] = True

    def tree_flatten(self):
        f107 = self.levels[0] if self.f107 is None else self.f107
        children = (self.nodes, self.log_density, self.slope, self.levels, self.case, f107)
        return children, (self.altitude_range, self.inputs)

    @classmethod
    def tree_unflatten(cls, aux, children):
        obj = object.__new__(cls)
        names = ("nodes", "log_density", "slope", "levels", "case", "f107")
        for name, value in zip(names, children):
            object.__setattr__(obj, name, value)
        object.__setattr__(obj, "altitude_range", aux[0])
        object.__setattr__(obj, "inputs", aux[1])
        return obj

    def replace(self, **changes: Any) -> "TabulatedAtmosphere":
        """A copy with ``case`` and/or ``f107`` (the query fields) replaced."""
        return dataclasses.replace(self, **changes)

    @property
    def n_cases(self) -> int:
        return int(np.shape(self.log_density)[0])

    @property
    def shape(self) -> tuple[int, ...]:
        f107 = () if self.f107 is None else jnp.shape(self.f107)
        return tuple(np.broadcast_shapes(jnp.shape(self.case), f107))

    def inputs_valid(self) -> jax.Array:
        """Pointwise: ``case`` a valid index, F10.7 finite and inside the levels."""
        case = jnp.asarray(self.case)
        ok = (case >= 0) & (case < self.n_cases)
        if np.shape(self.levels)[0] > 1:
            f = jnp.asarray(self.f107, dtype=jnp.float64)
            levels = jnp.asarray(self.levels, dtype=jnp.float64)
            ok = ok & jnp.isfinite(f) & (f >= levels[0]) & (f <= levels[-1])
        return jnp.broadcast_to(ok, self.shape)

    def sample(self, altitude: Any) -> AtmosphereSample:
        """ρ (kg/m³) and λ = -d ln ρ/dh (1/m) at ``altitude`` (m, any shape broadcasting
        against ``case`` and ``f107``), from the interpolant; NaN and ``valid`` False
        outside :attr:`altitude_range` or on bad query fields."""
        h = jnp.asarray(altitude, dtype=jnp.float64)
        shape = tuple(np.broadcast_shapes(h.shape, self.shape))
        lo, hi = self.altitude_range
        ok = jnp.broadcast_to(self.inputs_valid(), shape)
        h = jnp.broadcast_to(h, shape)
        ok = ok & jnp.isfinite(h) & (h >= lo) & (h <= hi)
        hq = jnp.where(ok, h, 0.5 * (lo + hi)).ravel()  # double-where: no NaN in gradients
        nodes = jnp.asarray(self.nodes, dtype=jnp.float64)
        n_case, n_level, n_h = np.shape(self.log_density)
        log_density = jnp.asarray(self.log_density, dtype=jnp.float64)
        slope = jnp.asarray(self.slope, dtype=jnp.float64)
        case = jnp.clip(jnp.broadcast_to(jnp.asarray(self.case), shape).ravel(), 0, n_case - 1)
        i, u, width = _cell(hq, nodes)

        def at_level(k, f, fx):
            # The altitude interpolant of level k of (f, fx) at each query, gathered
            # per query: only its own case, level and cell are touched.
            return _pieces(u, width, f[case, k, i], f[case, k, i + 1],
                           fx[case, k, i] * width, fx[case, k, i + 1] * width)

        if n_level > 1:
            # interpax's "cubic" (C1 local spline) across the levels: Hermite pieces with
            # central-difference slopes (jnp.gradient), for the value and its altitude
            # slope.  Both interpolations are linear in the table, so the level slopes
            # of the altitude interpolants are the altitude interpolants of the table's
            # level slopes: computed once per table here, and each query evaluates two
            # levels instead of all of them (4x faster with 11 levels).
            levels = jnp.asarray(self.levels, dtype=jnp.float64)
            fq = jnp.broadcast_to(jnp.asarray(self.f107, dtype=jnp.float64), shape).ravel()
            fq = jnp.where(ok.ravel(), fq, levels[0])
            d_log_density = jnp.gradient(log_density, levels, axis=1)
            d_slope = jnp.gradient(slope, levels, axis=1)
            k, t, level_width = _cell(fq, levels)
            v0, s0 = at_level(k, log_density, slope)
            v1, s1 = at_level(k + 1, log_density, slope)
            g0, gs0 = at_level(k, d_log_density, d_slope)
            g1, gs1 = at_level(k + 1, d_log_density, d_slope)
            value, _ = _pieces(t, level_width, v0, v1, g0 * level_width, g1 * level_width)
            deriv, _ = _pieces(t, level_width, s0, s1, gs0 * level_width, gs1 * level_width)
        else:
            value, deriv = at_level(0, log_density, slope)
        value = jnp.reshape(value, shape)
        deriv = jnp.reshape(deriv, shape)
        return AtmosphereSample(
            density=jnp.where(ok, jnp.exp(value), jnp.nan),
            lam=jnp.where(ok, -deriv, jnp.nan),
            valid=ok,
        )

    __call__ = sample

    def describe(self) -> dict[str, Any]:
        """Attributes for a dataset: the model, its cases and the table's grid."""
        out: dict[str, Any] = {
            "atmosphere": "NRLMSIS (pymsis), tabulated: cubic Hermite in altitude",
            "atmosphere_table_nodes": int(np.shape(self.nodes)[0]),
            "atmosphere_table_range_m": f"{self.altitude_range[0]:g} .. {self.altitude_range[1]:g}",
        }
        if self.inputs:
            out["atmosphere_table_cases"] = json.dumps([dict(c) for c in self.inputs])
        return out


def _hermite(hq: jax.Array, nodes: jax.Array, f: jax.Array, fx: jax.Array):
    """The cubic Hermite interpolant with values ``f`` and slopes ``fx`` at ``nodes``
    (shape (n_h, k)) and its derivative, at the points ``hq`` (n_q,): (n_q, k) each.

    This is interpax's ``interp1d(method="cubic", fx=fx)`` (the tests check it against
    interpax to round-off), written out for two reasons: it is traced many times inside
    the operating point's Newton loop and the critical-input bisection, where interpax's
    general code made the compiled programs about twice as slow to build (1.5 s against
    0.7 s for one call, shared 2-core machine); and interpax relies on implicit rank
    promotion, which tetherjax's strict test configuration (as users may set) refuses."""
    i, u, width = _cell(hq, nodes)
    return _pieces(u[:, None], width[:, None], f[i], f[i + 1], fx[i] * width[:, None],
                   fx[i + 1] * width[:, None])


def _cell(x: jax.Array, nodes: jax.Array):
    """Cell index i (nodes[i] <= x < nodes[i+1], clipped to the end cells), the local
    coordinate u = (x - nodes[i]) / width and the cell width, at every point of x."""
    n = nodes.shape[0]
    # Binary search, unrolled: ~40x faster on the CPU than "compare_all" (which compares
    # each query with all ~200 nodes): 1.4e8 against 3.6e6 queries/s, same indices.
    i = jnp.clip(jnp.searchsorted(nodes, x, side="right", method="scan_unrolled") - 1, 0, n - 2)
    x0 = nodes[i]
    width = nodes[i + 1] - x0
    return i, (x - x0) / width, width


def _pieces(u, width, f0, f1, d0, d1):
    """The cubic Hermite piece with end values f0, f1 and end slopes times the width
    d0, d1, at local coordinate u: its value and its derivative in x."""
    u2 = u * u
    u3 = u2 * u
    value = (2 * u3 - 3 * u2 + 1) * f0 + (u3 - 2 * u2 + u) * d0 + (3 * u2 - 2 * u3) * f1 + (u3 - u2) * d1
    slope = ((6 * u2 - 6 * u) * (f0 - f1) + (3 * u2 - 4 * u + 1) * d0 + (3 * u2 - 2 * u) * d1) / width
    return value, slope


# --------------------------------------------------------------------------- building


def _case_fields(atmosphere, n: int) -> list[dict[str, float]]:
    """The MSIS fields of each case: the atmosphere's fields, flattened."""
    shape = atmosphere.shape
    size = int(np.prod(shape)) if shape else 1
    if n and size != n:
        raise ValueError(f"expected {n} cases, the atmosphere has shape {shape}")
    out = []
    for k in range(size):
        out.append({
            f: float(np.broadcast_to(np.asarray(getattr(atmosphere, f), dtype=float), shape).ravel()[k])
            if shape else float(getattr(atmosphere, f))
            for f in _MSIS_FIELDS
        })
    return out


def _key(atmosphere, cases, levels, altitude_range) -> str:
    import pymsis

    spec = {
        "format": TABLE_FORMAT,
        "pymsis": getattr(pymsis, "__version__", "?"),
        "date": atmosphere.date,
        "version": float(atmosphere.version),
        "orbit_average": bool(atmosphere.orbit_average),
        "cases": cases,
        "levels": None if levels is None else [float(v) for v in levels],
        "range": list(altitude_range),
        "nodes_per_h": NODES_PER_SCALE_HEIGHT,
        "samples": SAMPLES_PER_CELL,
    }
    return hashlib.sha256(json.dumps(spec, sort_keys=True).encode()).hexdigest()


def _place_nodes(atmosphere, fields: dict[str, float], lo: float, hi: float) -> np.ndarray:
    """Nodes H(h)/NODES_PER_SCALE_HEIGHT apart, H from the host path on a 1-km grid."""
    pilot = np.arange(lo, hi + 1e3, 1e3)
    one = dataclasses.replace(atmosphere, **fields)
    lam = np.asarray(one.sample(np.minimum(pilot, hi)).lam)
    big_h = 1.0 / np.clip(lam, 1.0 / 400e3, 1.0 / 0.5e3)
    nodes = [lo]
    while nodes[-1] < hi:
        nodes.append(nodes[-1] + float(np.interp(nodes[-1], pilot, big_h)) / NODES_PER_SCALE_HEIGHT)
    nodes[-1] = hi
    if nodes[-1] - nodes[-2] < 1.0:
        del nodes[-2]
    return np.asarray(nodes)


def _fit(atmosphere, fields: dict[str, float], nodes: np.ndarray, big_h: np.ndarray):
    """(ln ρ, d ln ρ/dh) at the nodes: least squares of the cubic Hermite interpolant
    to SAMPLES_PER_CELL direct pymsis samples per cell plus the nodes themselves."""
    n = nodes.size
    t = (np.arange(SAMPLES_PER_CELL) + 0.5) / SAMPLES_PER_CELL
    xs = np.concatenate([nodes, (nodes[:-1, None] + np.diff(nodes)[:, None] * t[None, :]).ravel()])
    km = _grid(xs / 1e3)  # altitudes float32 represents exactly, as the host path uses
    xs = km * 1e3
    flat = {f: np.full(km.size, fields[f]) for f in _MSIS_FIELDS}
    y = atmosphere._log_density(km, flat)
    i = np.clip(np.searchsorted(nodes, xs, side="right") - 1, 0, n - 2)
    width = nodes[i + 1] - nodes[i]
    u = (xs - nodes[i]) / width
    basis = (2 * u**3 - 3 * u**2 + 1, (u**3 - 2 * u**2 + u) * width,
             -2 * u**3 + 3 * u**2, (u**3 - u**2) * width)
    cols = (2 * i, 2 * i + 1, 2 * i + 2, 2 * i + 3)
    scale = np.ones(2 * n)
    scale[1::2] = 1.0 / big_h  # slopes in units of 1/H: a well-scaled system
    # Normal equations of the banded least-squares problem (4 basis functions per
    # sample), accumulated sample by sample; the system is 2n x 2n and small.
    ata = np.zeros((2 * n, 2 * n))
    aty = np.zeros(2 * n)
    for j in range(4):
        bj = basis[j] * scale[cols[j]]
        np.add.at(aty, cols[j], bj * y)
        for k in range(4):
            np.add.at(ata, (cols[j], cols[k]), bj * basis[k] * scale[cols[k]])
    sol = np.linalg.solve(ata, aty) * scale
    return sol[0::2], sol[1::2]


def tabulate(
    atmosphere,
    *,
    altitude_range: tuple[float, float] = DEFAULT_RANGE,
    f107: Any = None,
    cache: bool = True,
) -> TabulatedAtmosphere:
    """Tabulate an :class:`~tetherjax.MSISAtmosphere` (see the module docstring).

    Args:
        atmosphere: the NRLMSIS model; array fields (e.g. f107 over presets) make one
            case per element (``case`` of the result indexes them in C order).
        altitude_range: (lo, hi) altitudes (m) of the table, inside 0-1000 km.
        f107: optional F10.7 levels (sfu, increasing, at least 4): a table over the
            solar-flux level too (daily F10.7 = its 81-day mean = the level, Ap and the
            rest from ``atmosphere``, which must then be scalar).
        cache: read/write the on-disk cache (:func:`cache_folder`).
    """
    lo, hi = (float(v) for v in altitude_range)
    if not (MSIS_ALTITUDE_RANGE[0] <= lo < hi <= MSIS_ALTITUDE_RANGE[1]):
        raise ValueError(f"altitude_range = {altitude_range!r} m must lie inside "
                         f"[{MSIS_ALTITUDE_RANGE[0]:g}, {MSIS_ALTITUDE_RANGE[1]:g}] m")
    cases = _case_fields(atmosphere, 0)
    levels = None
    if f107 is not None:
        levels = np.asarray(f107, dtype=np.float64).ravel()
        if len(cases) != 1 or levels.size < 4 or np.any(np.diff(levels) <= 0):
            raise ValueError("f107 levels need a scalar atmosphere and at least 4 "
                             "increasing values")
    key = _key(atmosphere, cases, levels, (lo, hi))
    folder = cache_folder() if cache else None
    path = None if folder is None else folder / f"{key}.npz"
    if path is not None and path.exists():
        try:
            with np.load(path) as data:
                arrays = {k: data[k] for k in ("nodes", "log_density", "slope", "levels")}
            return _table(arrays, (lo, hi), cases)
        except (OSError, ValueError, KeyError):  # a damaged entry: rebuild it
            pass
    level_fields = [None] if levels is None else [{"f107": v, "f107a": v} for v in levels]
    first = {**cases[0], **(level_fields[0] or {})}
    nodes = _place_nodes(atmosphere, first, lo, hi)
    big_h = np.gradient(nodes) * NODES_PER_SCALE_HEIGHT  # ≈ H at each node
    log_density = np.empty((len(cases), len(level_fields), nodes.size))
    slope = np.empty_like(log_density)
    for c, fields in enumerate(cases):
        for k, extra in enumerate(level_fields):
            f, d = _fit(atmosphere, {**fields, **(extra or {})}, nodes, big_h)
            log_density[c, k], slope[c, k] = f, d
    arrays = {"nodes": nodes, "log_density": log_density, "slope": slope,
              "levels": np.array([cases[0]["f107"]]) if levels is None else levels}
    if path is not None:
        try:
            import io

            from .._output.atomic import replace_atomically

            path.parent.mkdir(parents=True, exist_ok=True)
            data = io.BytesIO()
            np.savez(data, **arrays)
            replace_atomically(path, data.getvalue())
        except OSError:  # a read-only cache is no reason to fail
            pass
    return _table(arrays, (lo, hi), cases)


def _table(arrays, altitude_range, cases) -> TabulatedAtmosphere:
    inputs = tuple(tuple(sorted(c.items())) for c in cases)
    return TabulatedAtmosphere(
        nodes=np.asarray(arrays["nodes"]), log_density=np.asarray(arrays["log_density"]),
        slope=np.asarray(arrays["slope"]), levels=np.asarray(arrays["levels"]),
        altitude_range=altitude_range, inputs=inputs,
    )
