"""Criticality over a plane of two fields along the exact boundary λ*: the first
Lyapunov coefficient on a grid, and the Bautin points (l1 = 0, where the onset changes
from benign to dangerous) located by a bracketed root solve (optimistix)."""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._model.params import FIELDS, Params
from .._stability.routh_hurwitz import lambda_crit
from .hopf import Criticality, criticality_at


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
            grid column x_j, every y where l1 changes sign between two grid rows,
            solved to a relative 1e-10 in y.
    """

    x: np.ndarray
    y: np.ndarray
    criticality: Criticality
    bautin_x: np.ndarray
    bautin_y: np.ndarray


@functools.partial(jax.jit, static_argnames=("y_name",))
def _l1_of(p: Params, y, y_name: str):
    return on_lambda_boundary(p.replace(**{y_name: y})).l1


def bautin_solve(p: Params, y_name: str, lo, hi):
    """The y in [lo, hi] (arrays, one bracket per point of ``p``) where l1 along λ*
    vanishes, by optimistix's bisection in ln y; NaN where the bracket holds no
    sign change."""
    import optimistix as optx

    p = p.broadcast()
    lo = jnp.asarray(lo, dtype=jnp.float64)
    hi = jnp.asarray(hi, dtype=jnp.float64)

    def one(q, a, b):
        def fn(t, _):
            return _l1_of(q, jnp.exp(t), y_name) / 1e-13  # l1 is ~1e-13 1/(s m²)

        solver = optx.Bisection(rtol=1e-12, atol=1e-12)
        sol = optx.root_find(fn, solver, 0.5 * (jnp.log(a) + jnp.log(b)), None,
                             options={"lower": jnp.log(a), "upper": jnp.log(b)},
                             throw=False, max_steps=200)
        ok = sol.result == optx.RESULTS.successful
        return jnp.where(ok, jnp.exp(sol.value), jnp.nan)

    flat = jax.tree.map(lambda v: v.reshape(-1), jax.tree.map(lambda v: jnp.broadcast_to(v, lo.shape), p))
    return jax.vmap(one)(flat, lo.reshape(-1), hi.reshape(-1)).reshape(lo.shape)


def criticality_map(p: Params, x: str, x_values, y: str, y_values) -> CriticalityMap:
    """l1 along λ* over the grid of fields ``x`` (columns) and ``y`` (rows), other
    fields from ``p``, and the Bautin points between grid rows of each column."""
    for name in (x, y):
        if name not in FIELDS or name == "lam":
            raise ValueError(f"criticality_map axes are fields other than lam, got {name!r}")
    xv = np.asarray(x_values, dtype=np.float64)
    yv = np.asarray(y_values, dtype=np.float64)
    q = p.broadcast().replace(**{x: jnp.asarray(xv)[None, :], y: jnp.asarray(yv)[:, None]})
    c = jax.device_get(on_lambda_boundary(q))
    l1 = np.asarray(c.l1)
    s = np.sign(l1)
    change = (s[1:] * s[:-1] < 0) & np.isfinite(l1[1:]) & np.isfinite(l1[:-1])
    rows, cols = np.nonzero(change)
    if rows.size:
        base = p.broadcast().replace(**{x: jnp.asarray(xv[cols])})
        base = jax.tree.map(lambda v: jnp.broadcast_to(v, (rows.size,)), base)
        by = np.asarray(bautin_solve(base, y, yv[rows], yv[rows + 1]))
        bx = xv[cols]
        keep = np.isfinite(by)
        bx, by = bx[keep], by[keep]
    else:
        bx = by = np.zeros(0)
    return CriticalityMap(xv, yv, c, bx, by)
