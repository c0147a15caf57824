"""The stability boundary of any :class:`~tetherjax.Model` in one of its parameters:
the bracketed, batched search of :mod:`tetherjax._boundary.search` (the same crossing
count and Chandrupatla solver, shared code), on the model's own test functions, with
the kind of the crossing reported and gradients by the implicit function theorem.

In the grid cell where the Liénard-Chipart test (:func:`~tetherjax._stability.hurwitz.
is_hurwitz`) changes, the crossing is a *fold* if a_n = P(0) changes sign there (a real
root through zero) and otherwise a *Hopf* crossing if Δ_{n-1} does (a complex pair
through the imaginary axis); the solver then finds the zero of that test function,
and dy*/dθ = -(∂g/∂θ)/(∂g/∂y) of the same g.  A cell in which neither changes sign
(stability lost through a lower Hurwitz condition) is flagged NOT_CONVERGED.
"""

from __future__ import annotations

import enum
import functools
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp

from .._numerics.tiles import map_tiles
from .._model.masking import nan_unless
from .._model.parameters import ModelParams, pointwise

if TYPE_CHECKING:  # pragma: no cover
    from .._model.model import Model
from .._stability.hurwitz import model_point
from .search import (
    DEFAULT_SAMPLES, BoundaryFlag, _chandrupatla, _count_crossings, _Sample, boundary_flag, results_repr,
)


class BoundaryKind(enum.IntEnum):
    """What crosses at a model's boundary (the ``kind`` of :class:`ModelBoundary`).

    Examples:
        >>> import tetherjax as tj
        >>> [kind.name for kind in tj.BoundaryKind]
        ['NONE', 'HOPF', 'FOLD']
    """

    NONE = 0
    """No boundary solved (see the flag)."""
    HOPF = 1
    """A complex pair crosses the imaginary axis: Δ_{n-1} = 0."""
    FOLD = 2
    """A real root crosses zero: a_n = (-1)ⁿ det J = 0."""


class ModelBoundary(NamedTuple):
    """A model's boundary solve, each field of the broadcast shape of the inputs.

    Attributes:
        value: the parameter's value on the boundary (its unit); NaN unless flag OK.
            Differentiable in every other parameter (implicit function theorem).
        flag: int32 :class:`~tetherjax.BoundaryFlag`.
        crossings: int32 changes of stability seen on the sampling grid.
        stable_below: True where stable just below ``value`` and unstable above.
        kind: int32 :class:`BoundaryKind` (1 hopf, 2 fold, 0 where not OK).

    Examples:
        >>> import tetherjax as tj
        >>> tj.ModelBoundary._fields             # what Model.find_boundary returns (see tj.Model)
        ('value', 'flag', 'crossings', 'stable_below', 'kind')
    """

    value: jax.Array
    flag: jax.Array
    crossings: jax.Array
    stable_below: jax.Array
    kind: jax.Array

    @property
    def ok(self) -> jax.Array:
        return self.flag == BoundaryFlag.OK

    @property
    def kind_name(self):
        """"hopf", "fold" or "none" (scalar results only)."""
        return BoundaryKind(int(self.kind)).name.lower()

    def __repr__(self) -> str:
        return results_repr(self, {"flag": BoundaryFlag, "kind": BoundaryKind})


def _check_name(model: Model, name: str) -> None:
    if name not in model.names:
        raise ValueError(
            f"unknown parameter {name!r} of model {model.name!r}; parameters are "
            f"{', '.join(model.names)}"
        )


def _at(model: Model, p: ModelParams, name: str, y: jax.Array):
    """(valid, inputs ok, stable, hopf, fold) with parameter ``name`` set to y."""
    shape = jnp.broadcast_shapes(p.shape, jnp.shape(y))
    q = ModelParams.tree_unflatten(
        model, [jnp.broadcast_to(y if n == name else p[n], shape) for n in model.names]
    )

    def one(r):
        _, ok, stable, hopf, fold = model_point(model, r)
        return ok, model.inputs_valid(r), stable, hopf, fold

    return pointwise(one, q)


def _changes_sign(fa: jax.Array, fb: jax.Array) -> jax.Array:
    """The test function has a zero in the cell [a, b]: opposite signs at the ends, or
    zero at exactly one end (a boundary at a grid point is solved, not NOT_CONVERGED:
    the sample at the zero reads unstable, so the change is in a cell ending there)."""
    finite = jnp.isfinite(fa) & jnp.isfinite(fb)
    return finite & ((jnp.sign(fa) * jnp.sign(fb) < 0) | ((fa == 0) != (fb == 0)))


def _solve(model: Model, name: str, p: ModelParams, lo, hi, samples: int) -> ModelBoundary:
    """Stages 1 and 2 on broadcast inputs, tile by tile
    (:func:`~tetherjax._numerics.tiles.map_tiles`: each tile's Newton steady states and
    root solves stop when its own points are done; the same bits)."""
    return map_tiles(lambda q, a, b: _solve_points(model, name, q, a, b, samples), p, lo, hi)


def _solve_points(model: Model, name: str, p: ModelParams, lo, hi, samples: int) -> ModelBoundary:
    """Stages 1 and 2 on one tile."""
    bracket_ok = jnp.isfinite(lo) & jnp.isfinite(hi) & (lo < hi)
    lo = jnp.where(bracket_ok, lo, 1.0)
    hi = jnp.where(bracket_ok, hi, 2.0)

    def sample(y):
        ok, inputs_ok, stable, _, _ = _at(model, p, name, y)
        return _Sample(stable & inputs_ok, ok, inputs_ok)

    scan = _count_crossings(sample, lo, hi, samples)
    one = bracket_ok & ~scan.bad_input & ~scan.no_steady_state & (scan.count == 1)
    # Both ends of the cell in one evaluation (one copy of the pipeline to compile).
    _, _, _, hopf_ab, fold_ab = _at(model, p, name, jnp.stack([scan.a, scan.b]))
    hopf_a, hopf_b, fold_a, fold_b = hopf_ab[0], hopf_ab[1], fold_ab[0], fold_ab[1]
    fold = _changes_sign(fold_a, fold_b)
    hopf = _changes_sign(hopf_a, hopf_b)
    kind = jnp.where(fold, BoundaryKind.FOLD, jnp.where(hopf, BoundaryKind.HOPF, BoundaryKind.NONE))
    kind = kind.astype(jnp.int32)

    def g(y):
        _, _, _, h, f = _at(model, p, name, y)
        return jnp.where(kind == BoundaryKind.FOLD, f, h)

    fa = jnp.where(fold, fold_a, hopf_a)
    fb = jnp.where(fold, fold_b, hopf_b)
    solvable = one & (kind != BoundaryKind.NONE)
    root, converged = _chandrupatla(g, scan.a, scan.b, fa, fb, solvable)
    converged = converged & jnp.isfinite(root) & solvable
    flag = boundary_flag(bracket_ok, scan, converged)
    ok = flag == BoundaryFlag.OK
    return ModelBoundary(
        value=jnp.where(ok, root, jnp.nan),
        flag=flag,
        crossings=jnp.where(bracket_ok, scan.count, 0),
        stable_below=ok & scan.stable_a,
        kind=jnp.where(ok, kind, BoundaryKind.NONE).astype(jnp.int32),
    )


_solve_jit = jax.jit(_solve, static_argnums=(0, 1), static_argnames=("samples",))


def _test(model: Model, name: str, kind: jax.Array, p: ModelParams) -> jax.Array:
    """The test function of ``kind`` at every point of ``p``."""

    def one(r):
        _, _, _, h, f = model_point(model, r)
        return h, f

    h, f = pointwise(one, p)
    return jnp.where(kind == BoundaryKind.FOLD, f, h)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def _implicit_root(model: Model, name: str, kind: jax.Array, y: jax.Array, p: ModelParams):
    """Identity on the root ``y`` of g(p with ``name`` = y) = 0, carrying
    dy* = -(Σ_θ ∂g/∂θ dθ)/(∂g/∂y) (``y`` itself must carry no derivative)."""
    del kind, p
    return y


@_implicit_root.defjvp
def _implicit_root_jvp(model, name, primals, tangents):
    kind, y, p = primals
    _, _, dp = tangents
    y_theta = _implicit_root(model, name, kind, y, p)
    q = p.replace(**{name: y_theta})
    names = model.names
    k = len(names)

    def partial(i):
        basis = ModelParams.tree_unflatten(
            model, [jnp.where(i == j, 1.0, 0.0) * jnp.ones_like(y) for j in range(k)]
        )
        return jax.jvp(lambda r: _test(model, name, kind, r), (q,), (basis,))[1]

    partials = jax.vmap(partial)(jnp.arange(k))
    iy = names.index(name)
    d_y = partials[iy]
    ok = jnp.isfinite(y) & jnp.isfinite(d_y) & (d_y != 0)
    d_y = jnp.where(ok, d_y, 1.0)
    tangent = jnp.zeros_like(y)
    for i, n in enumerate(names):
        # Weight 0 for ``name`` itself, which does not move the root (but takes the
        # NaN below where the solve failed).
        weight = jnp.where(ok & (i != iy), -partials[i] / d_y, 0.0)
        tangent = tangent + weight * dp[n]
    # NaN weights, not a NaN constant: reverse mode transposes the linear map and
    # would drop a constant, reading 0.0 as the gradient of a NaN answer.
    return y, nan_unless(ok, tangent)


def _broadcast(p: ModelParams, lo, hi):
    p = p.broadcast()
    lo = jnp.asarray(lo, dtype=jnp.float64)
    hi = jnp.asarray(hi, dtype=jnp.float64)
    shape = jnp.broadcast_shapes(p.shape, lo.shape, hi.shape)
    p = jax.tree.map(lambda v: jnp.broadcast_to(v, shape), p)
    return p, jnp.broadcast_to(lo, shape), jnp.broadcast_to(hi, shape)


def find_boundary(
    model: Model, p: ModelParams, name: str, lo: Any, hi: Any, *, samples: int = DEFAULT_SAMPLES
) -> ModelBoundary:
    """The value of parameter ``name`` in [lo, hi] at which ``model`` changes
    stability, every other parameter from ``p`` (its ``name`` value is ignored).

    Stage 1 counts the changes of the Liénard-Chipart test on ``samples`` grid points
    (geometric where 0 < lo and hi > 10 lo), stage 2 solves the test function of the
    crossing's kind (Δ_{n-1} for hopf, a_n for fold) by Chandrupatla's method in the
    cell of the change, stage 3 attaches dy*/dθ = -(∂g/∂θ)/(∂g/∂y): the code of
    :func:`tetherjax.find_boundary`, on the model's pipeline (Newton or closed-form
    equilibrium, autodiff Jacobian, La Budde polynomial, Hurwitz determinants).

    Returns:
        :class:`ModelBoundary` ``(value, flag, crossings, stable_below, kind)``;
        ``value`` NaN with a non-zero :class:`~tetherjax.BoundaryFlag` wherever the
        bracket holds no crossing, several, or leaves the domain.  Where ``value`` is
        NaN its derivatives are NaN too (every parameter, lo and hi, under grad,
        jacfwd and jacrev), as for :func:`tetherjax.find_boundary`.
    """
    _check_name(model, name)
    if samples < 2:
        raise ValueError(f"samples = {samples} must be at least 2")
    p, lo, hi = _broadcast(p, lo, hi)
    lo_in, hi_in = jnp.where(jnp.isfinite(lo), lo, 0.0), jnp.where(jnp.isfinite(hi), hi, 0.0)
    fixed, lo, hi = jax.lax.stop_gradient((p, lo, hi))
    raw = _solve_jit(model, name, fixed, lo, hi, samples=samples)
    value = _implicit_root(model, name, raw.kind, raw.value, p)
    # As the Note's path: lo and hi do not move a root inside the bracket, but a NaN
    # answer has NaN derivatives in them too (and in every parameter).
    value = value + nan_unless(raw.flag == BoundaryFlag.OK, 0.0 * (lo_in + hi_in))
    return raw._replace(value=value)


class ModelBoundaryCurve(NamedTuple):
    """y*(x) in the plane of two parameters: x, y (NaN unless flag OK), flag,
    stable_below, kind.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> def field(t, x, p):                     # stable while mu < nu
        ...     return jnp.array([(p["mu"] - p["nu"]) * x[0] - x[1], x[0] + (p["mu"] - p["nu"]) * x[1]])
        ...
        >>> model = tj.Model("shifted", field, {"mu": -1.0, "nu": 0.0}, equilibrium=lambda p: jnp.zeros(2))
        >>> curve = model.boundary_curve(model.params(), "nu", "mu", jnp.array([0.0, 0.5]), y_lo=-2.0, y_hi=2.0)
        >>> print(bool(jnp.allclose(curve.y, jnp.array([0.0, 0.5]), atol=1e-9)),
        ...       tj.BoundaryKind(int(curve.kind[0])).name)          # mu* = nu
        True HOPF
    """

    x: jax.Array
    y: jax.Array
    flag: jax.Array
    stable_below: jax.Array
    kind: jax.Array

    def __repr__(self) -> str:
        return results_repr(self, {"flag": BoundaryFlag, "kind": BoundaryKind})


def boundary_curve(
    model: Model,
    p: ModelParams,
    x: str,
    y: str,
    x_values: Any,
    *,
    y_lo: Any = None,
    y_hi: Any = None,
    samples: int = DEFAULT_SAMPLES,
) -> ModelBoundaryCurve:
    """The boundary y*(x) for many x at once (one batched :func:`find_boundary`);
    y range default [y/10, 10 y] around the y value of ``p``."""
    _check_name(model, x)
    _check_name(model, y)
    if x == y:
        raise ValueError(f"boundary_curve needs two different parameters, got x = y = {x!r}")
    if y_lo is None or y_hi is None:
        ref = jnp.asarray(p[y], dtype=jnp.float64)
        ends = (0.1 * ref, 10.0 * ref)
        y_lo = jnp.minimum(*ends) if y_lo is None else y_lo
        y_hi = jnp.maximum(*ends) if y_hi is None else y_hi
    x_values = jnp.asarray(x_values, dtype=jnp.float64)
    q = p.broadcast()
    shape = jnp.broadcast_shapes(q.shape, x_values.shape)
    q = jax.tree.map(lambda v: jnp.broadcast_to(v, shape), q)
    q = q.replace(**{x: jnp.broadcast_to(x_values, shape)})
    r = find_boundary(model, q, y, y_lo, y_hi, samples=samples)
    return ModelBoundaryCurve(jnp.broadcast_to(x_values, r.value.shape), r.value, r.flag, r.stable_below, r.kind)
