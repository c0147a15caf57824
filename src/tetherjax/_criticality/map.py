"""Criticality over a plane of two fields along the exact boundary λ*: the first
Lyapunov coefficient on a grid, and the Bautin points (l1 = 0, where the onset changes
from benign to dangerous) located by a bracketed root solve (optimistix)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._model.params import FIELDS, Params
from .._stability.routh_hurwitz import lambda_crit
from .hopf import Criticality, CriticalityFlag, criticality_at


def on_lambda_boundary(p: Params) -> Criticality:
    """:func:`~.hopf.criticality_at` with λ set to the exact closed-form λ*
    (:func:`~tetherjax.lambda_crit`, Eq. (21)'s exact counterpart): no bracket, no
    search, differentiable in every other field.  NaN and flag 4 where there is no
    steady state (no λ*)."""
    p = p.broadcast()
    lam = lambda_crit(p)
    flag = jnp.where(jnp.isfinite(lam), 0, 4)
    return criticality_at(p.replace(lam=lam), "lam", flag)


class CriticalityMap(NamedTuple):
    """l1 along λ* on the grid x_values × y_values (arrays of shape (ny, nx), y first).

    Attributes:
        x, y: the axes (units of the x and y fields).
        criticality: :class:`~.hopf.Criticality` of shape (ny, nx) (λ field = λ*).
        bautin_x, bautin_y: the Bautin points l1 = 0 found, 1-D NumPy arrays: for each
            grid column, every y where l1 changes sign between two grid rows (solved in
            y), and for each grid row every x where it changes between two columns
            (solved in x), by bisection in the log of the field to 1e-12.
        bautin_l1: l1 evaluated at each Bautin point (the residual, 1/m²).
    """

    x: np.ndarray
    y: np.ndarray
    criticality: Criticality
    bautin_x: np.ndarray
    bautin_y: np.ndarray
    bautin_l1: np.ndarray


BUCKET = 32
"""Bautin brackets are solved in batches padded to a multiple of this, so that one
compiled solve serves every map (whatever the number of sign changes)."""


def _with_field(p: Params, index: jax.Array, value: jax.Array) -> Params:
    """``p`` with the field at (traced) ``index`` set to ``value``: one compiled solve
    serves every field."""
    leaves = [jnp.where(index == i, value, v) for i, v in enumerate(p.tree_flatten()[0])]
    return Params.tree_unflatten(None, leaves)


@jax.jit
def _bautin_kernel(p: Params, index: jax.Array, lo: jax.Array, hi: jax.Array):
    import optimistix as optx

    def one(q, a, b):
        def fn(t, _):
            # l1 is ~1e-13 1/m² here: scaled to order one for the tolerances.  Where it
            # is zero within its error bound (flag DEGENERATE, l1 NaN) it is a root.
            c = on_lambda_boundary(_with_field(q, index, jnp.exp(t)))
            l1 = jnp.where(c.flag == CriticalityFlag.DEGENERATE, 0.0, c.l1)
            return l1 / 1e-13

        solver = optx.Bisection(rtol=1e-12, atol=1e-12)
        sol = optx.root_find(fn, solver, 0.5 * (jnp.log(a) + jnp.log(b)), None,
                             options={"lower": jnp.log(a), "upper": jnp.log(b)},
                             throw=False, max_steps=200)
        ok = sol.result == optx.RESULTS.successful
        return jnp.where(ok, jnp.exp(sol.value), jnp.nan), jnp.where(ok, fn(sol.value, None) * 1e-13, jnp.nan)

    return jax.vmap(one)(p, lo, hi)


def bautin_solve(p: Params, name: str, lo, hi):
    """The value of field ``name`` in [lo, hi] (1-D arrays, one bracket per point of
    ``p``, positive) where l1 along λ* vanishes — a Bautin point — by optimistix's
    bisection in the log of the field to 1e-12.  Returns (roots, l1 at the roots),
    NumPy arrays; NaN where the bracket holds no sign change."""
    lo = np.asarray(lo, dtype=np.float64).reshape(-1)
    hi = np.asarray(hi, dtype=np.float64).reshape(-1)
    n = lo.size
    size = max(BUCKET, -(-n // BUCKET) * BUCKET)
    pad = size - n
    q = p.broadcast()
    leaves = [np.broadcast_to(np.asarray(v), (n,)) for v in q.tree_flatten()[0]]
    leaves = [jnp.asarray(np.concatenate([v, np.repeat(v[:1], pad)])) for v in leaves]
    lo_p = jnp.asarray(np.concatenate([lo, np.repeat(lo[:1], pad)]))
    hi_p = jnp.asarray(np.concatenate([hi, np.repeat(hi[:1], pad)]))
    roots, resid = _bautin_kernel(Params.tree_unflatten(None, leaves), jnp.int32(FIELDS.index(name)), lo_p, hi_p)
    return np.asarray(roots)[:n], np.asarray(resid)[:n]


MAP_BLOCK_POINTS = 1 << 14
"""Grid points per row block of a map (rows × the whole x axis, at least one row)."""


def _rows(p: Params, x: str, xv: np.ndarray, y: str, rows: np.ndarray) -> Criticality:
    """:func:`on_lambda_boundary` on the rows ``rows`` of y (× all of x), on the host."""
    q = p.broadcast().replace(**{x: jnp.asarray(xv)[None, :], y: jnp.asarray(rows)[:, None]})
    return jax.device_get(on_lambda_boundary(q))


def _rows_task(shared, rows: np.ndarray) -> Criticality:
    """A worker's task: :func:`_rows` with the map's shared ``(p, x, xv, y)``."""
    return _rows(*shared, rows)


def _row_blocks(yv: np.ndarray, nx: int) -> list[np.ndarray]:
    """The y axis cut into blocks of the same number of rows (the last padded with its
    last value): every block is one program of one shape, so a point's result does not
    depend on where the block is computed."""
    r = max(1, min(yv.size, MAP_BLOCK_POINTS // max(nx, 1)))
    out = []
    for start in range(0, yv.size, r):
        rows = yv[start : start + r]
        out.append(np.concatenate([rows, np.repeat(rows[-1:], r - rows.size)]))
    return out


def _map_values(p: Params, x: str, xv: np.ndarray, y: str, yv: np.ndarray, client) -> Criticality:
    """:func:`on_lambda_boundary` over the grid, a row block at a time (bounded
    memory), in this process or as one task per block on a Dask ``client``."""
    blocks = _row_blocks(yv, xv.size)
    if client is None:
        parts = [_rows(p, x, xv, y, rows) for rows in blocks]
    else:
        from .._cluster.client import map_in_order

        parts = map_in_order(client, _rows_task, [(rows,) for rows in blocks], (p, x, xv, y))
    joined = jax.tree.map(lambda *a: np.concatenate([np.asarray(b) for b in a], axis=0), *parts)
    return jax.tree.map(lambda a: a[: yv.size], joined)


def criticality_map(p: Params, x: str, x_values, y: str, y_values, *, client=None) -> CriticalityMap:
    """l1 along λ* over the grid of fields ``x`` (columns) and ``y`` (rows), other
    fields from ``p``, and the Bautin points between grid rows of each column.

    ``client``: a Dask cluster (a ``dask.distributed.Client``, a scheduler address or
    ``"local:N"``) to compute the grid on, one task per block of rows; the same bits as
    in one process.  The Bautin points are solved here."""
    for name in (x, y):
        if name not in FIELDS or name == "lam":
            raise ValueError(f"criticality_map axes are fields other than lam, got {name!r}")
    if client is not None:
        from .._cluster.client import check_client

        check_client(client)
    xv = np.asarray(x_values, dtype=np.float64)
    yv = np.asarray(y_values, dtype=np.float64)
    c = _map_values(p, x, xv, y, yv, client)
    l1 = np.asarray(c.l1)
    bx, by, res = [], [], []
    # Sign changes between grid rows are solved in y at the column's x, those between
    # grid columns in x at the row's y, so that the zero curve is found whichever way
    # it runs.
    for axis, solve_name, other_name, vals, other in ((0, y, x, yv, xv), (1, x, y, xv, yv)):
        a = np.moveaxis(l1, axis, 0)
        change = (np.sign(a[1:]) * np.sign(a[:-1]) < 0) & np.isfinite(a[1:]) & np.isfinite(a[:-1])
        cells, fixed_idx = np.nonzero(change)
        if not cells.size:
            continue
        base = p.broadcast().replace(**{other_name: jnp.asarray(other[fixed_idx])})
        base = jax.tree.map(lambda v: jnp.broadcast_to(v, (cells.size,)), base)
        roots, resid = bautin_solve(base, solve_name, vals[cells], vals[cells + 1])
        keep = np.isfinite(roots)
        res.append(resid[keep])
        if solve_name == y:
            bx.append(other[fixed_idx][keep]); by.append(roots[keep])
        else:
            bx.append(roots[keep]); by.append(other[fixed_idx][keep])
    bx = np.concatenate(bx) if bx else np.zeros(0)
    by = np.concatenate(by) if by else np.zeros(0)
    res = np.concatenate(res) if res else np.zeros(0)
    return CriticalityMap(xv, yv, c, bx, by, res)
