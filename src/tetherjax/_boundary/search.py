"""The exact stability boundary in any parameter: bracketed, batched root finding on the
Hurwitz determinant Δ3, with gradients by the implicit function theorem.

At fixed values of all the other fields, the system crosses the exact stability
boundary of Eqs. (15)-(16) in a field y where :func:`~tetherjax.is_stable` changes.
On the domain where a steady state exists and there is drag (ρ_s C_D S/m > 0) the
Routh-Hurwitz coefficients a3 and a0 are positive, so that change is a zero of the
third Hurwitz determinant

    f(y) = Δ3 = a3 a2 a1 - a1² - a3² a0        (:func:`~tetherjax.boundary_function`),

a pair of eigenvalues crossing the imaginary axis.  :func:`find_boundary` finds it in
three stages, each elementwise so that the answer at a point never depends on the rest
of the batch:

1. *Count.*  is_stable is sampled on a fixed grid of ``samples`` points in [lo, hi]
   (geometric when 0 < lo and hi/lo > 10, else uniform).  Exactly one change of the
   indicator is a crossing; none, several, or a sample outside the domain is reported
   by a :class:`BoundaryFlag` and NaN, never by a guess.
2. *Solve.*  Chandrupatla's bracketed method (inverse quadratic interpolation with a
   bisection safeguard) on f over the one grid cell that holds the change, in a
   ``lax.while_loop`` that freezes each point once its own bracket is down to a few
   ulps.
3. *Differentiate.*  The root y*(θ) of f(y, θ) = 0 has, by the implicit function
   theorem, dy*/dθ = -(∂f/∂θ)/(∂f/∂y); a custom JVP returns exactly that (both
   partials by forward-mode autodiff of f at the root), so ``jax.grad`` and
   ``jax.jacfwd`` never differentiate through the iterations.  The rule re-attaches
   itself to the root, so second derivatives (``jax.hessian``) follow as well; they
   are correct but slow to compile (about a minute on a loaded 2-core machine).

In λ stages 1 and 2 are not needed: Δ3 is a quadratic in λ, the stable λ form one
interval whose ends are known in closed form, and :func:`find_boundary` counts the ends
inside [lo, hi] exactly (same flags); the value is a root of Δ3, differentiated by
stage 3 like the others (equal to differentiating the closed form, in half the time).

The grid is the limit of what the count can see: two crossings inside one grid cell
cancel, so a fold of the boundary narrower than a cell reads as NO_CROSSING (or, beside
a third crossing elsewhere, as a single one).  Whatever the count, a value returned
with flag OK is a genuine change of stability, solved to a few ulps.
"""

from __future__ import annotations

import enum
import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._equilibrium.steady_state import inputs_valid, lam_in_range
from .._model.masking import nan_unless
from .._numerics.fusion import materialised
from .._numerics.tiles import map_tiles
from .._model.params import FIELDS, UNITS, Params, ParameterError, check_physical
from .._spectrum.quartic import dimensionless_polynomial
from .._stability.routh_hurwitz import (
    IntervalParts,
    boundary_function,
    interval_parts,
    is_stable,
    lambda_form,
    stable_in_lambda,
)

DEFAULT_SAMPLES = 33
"""Points of the grid on which :func:`find_boundary` counts the crossings of the
stability boundary in [lo, hi] (32 cells)."""

MAX_ITERATIONS = 100
"""Cap on the Chandrupatla iterations in one grid cell.  The solves of this model take
6-10 (superlinear interpolation steps, bisection where interpolation is not trusted);
a point still unconverged at the cap is flagged NOT_CONVERGED, never returned."""

_EPS = float(np.finfo(np.float64).eps)


class BoundaryFlag(enum.IntEnum):
    """Status of one boundary solve (the ``flag`` of :class:`Boundary`).

    Examples:
        >>> import tetherjax as tj
        >>> b = tj.find_boundary(tj.Params.paper(), "ea_m", 1.0, 10.0)    # stable nowhere in [1, 10]
        >>> print(tj.BoundaryFlag(int(b.flag)).name, float(b.value))
        NO_CROSSING nan
    """

    OK = 0
    """Exactly one crossing of the stability boundary in [lo, hi], solved."""
    NO_CROSSING = 1
    """Stable throughout or unstable throughout the sampled bracket."""
    SEVERAL_CROSSINGS = 2
    """More than one crossing in the bracket (the boundary folds back); narrow it."""
    INVALID_INPUT = 3
    """lo or hi not finite, lo >= hi, or a field (the solved one included, anywhere in
    the bracket) NaN, infinite or outside its own allowed range."""
    NO_STEADY_STATE = 4
    """Every field is in its own range, but somewhere in the bracket the coupled
    conditions fail and there is no steady state (Eqs. (10)-(13), (25))."""
    NOT_CONVERGED = 5
    """The solver did not reach a finite zero of Δ3 at a change of stability (for
    :func:`design_search`: Newton did not converge, or converged to a zero of Δ3
    where the stability does not change)."""


def results_repr(result: Any, enums: dict[str, type[enum.IntEnum]]) -> str:
    """``repr`` of a result NamedTuple with its code fields (``enums``: field name ->
    IntEnum) shown by name: ``flag=NO_CROSSING``, or an array of names for a batch
    (summarised as numpy does).  Inside a trace the codes are not known: plain repr."""
    parts = []
    for name, value in zip(result._fields, result):
        text = None
        if name in enums:
            try:
                codes = np.asarray(value)
            except Exception:  # a tracer: no values to name
                codes = None
            if codes is not None and codes.dtype.kind in "iu":
                members = {int(m): m.name for m in enums[name]}
                named = np.vectorize(lambda c: members.get(int(c), str(int(c))), otypes=[object])
                text = str(named(codes)) if codes.ndim else members.get(int(codes), str(int(codes)))
        parts.append(f"{name}={repr(value) if text is None else text}")
    return f"{type(result).__name__}({', '.join(parts)})"


class Boundary(NamedTuple):
    """The result of a boundary solve, each field of the broadcast shape of the inputs.

    Attributes:
        value: the field's value y* on the stability boundary, in the field's unit
            (see ``tetherjax.UNITS``); NaN where ``flag`` is not OK.  Differentiable
            with respect to every other field (implicit function theorem).
        flag: int32 :class:`BoundaryFlag` code (0 OK, 1 no crossing, 2 several
            crossings, 3 invalid input, 4 no steady state in the bracket, 5 not
            converged).
        crossings: int32 number of changes of ``is_stable`` seen on the sampling grid.
        stable_below: True where the system is stable just below y* and unstable just
            above it; False where it is the other way round, or where ``flag`` is not
            OK.

    Examples:
        >>> import tetherjax as tj
        >>> b = tj.find_boundary(tj.Params.paper(), "ea_m", 1.0, 1e4)
        >>> print(f"EA/m* = {float(b.value):.6f} N/kg, {tj.BoundaryFlag(int(b.flag)).name}, "
        ...       f"{int(b.crossings)} crossing, stable below: {bool(b.stable_below)}")
        EA/m* = 131.722981 N/kg, OK, 1 crossing, stable below: False
    """

    value: jax.Array
    flag: jax.Array
    crossings: jax.Array
    stable_below: jax.Array

    @property
    def ok(self) -> jax.Array:
        """True where a single crossing was found and solved."""
        return self.flag == BoundaryFlag.OK

    def __repr__(self) -> str:
        return results_repr(self, {"flag": BoundaryFlag})


class BoundaryError(ValueError):
    """No usable stability boundary in the bracket given to a scalar front end.

    Examples:
        >>> import tetherjax as tj
        >>> try:
        ...     tj.boundary_value(tj.Params.paper(), "ea_m", 1.0, 10.0)
        ... except tj.BoundaryError as exc:
        ...     print(isinstance(exc, ValueError))
        ...
        True
    """


def _field_index(name: str) -> jax.Array:
    """The position of field ``name`` in ``FIELDS``, as a traced int32.

    The kernels take the field to solve for as this array rather than as a static
    string, so that one compiled solve (per batch shape) serves all seven fields."""
    if name not in FIELDS:
        raise ValueError(f"unknown Params field {name!r}; fields are {FIELDS}")
    return jnp.int32(FIELDS.index(name))


_OMEGA_EARTH = FIELDS.index("omega_earth")


def _with(p: Params, index: jax.Array, value: jax.Array) -> Params:
    """``p`` with the field at ``index`` replaced by ``value`` (broadcast to
    ``value``'s shape), without validation."""
    shape = jnp.shape(value)
    leaves = [
        jnp.where(index == i, value, jnp.broadcast_to(v, shape))
        for i, v in enumerate(p.tree_flatten()[0])
    ]
    return Params.tree_unflatten(None, leaves)


class _Sample(NamedTuple):
    stable: jax.Array  # is_stable
    steady: jax.Array  # a steady state exists (NaN-free Δ3)
    inputs_ok: jax.Array  # every field finite and in its own range


def _sample(p: Params, index: jax.Array, y: jax.Array) -> _Sample:
    """The stability indicator with the field at ``index`` set to y, composed from
    the core's pieces exactly as :func:`~tetherjax.is_stable` is, so that the one
    :func:`lambda_form` also yields the existence of the steady state (two separate
    kernel calls would cost twice as much: XLA duplicates the shared arithmetic into
    each fusion)."""
    q = _with(p, index, y)
    form = lambda_form(q)
    inputs_ok = inputs_valid(q)
    return _Sample(stable_in_lambda(form, q.lam) & inputs_ok, form.valid, inputs_ok)


class _Grid(NamedTuple):
    """The sampling grid of [lo, hi] (:func:`grid`), its logarithms computed once."""

    lo: jax.Array
    hi: jax.Array
    geometric: jax.Array  # geometric spacing (then 0 < lo < hi)
    log_lo: jax.Array
    log_span: jax.Array  # ln hi - ln lo


def grid(lo: jax.Array, hi: jax.Array, geometric: jax.Array) -> _Grid:
    """The :class:`_Grid` of [lo, hi], geometric where ``geometric``."""
    safe_lo = jnp.where(geometric, lo, 1.0)
    safe_hi = jnp.where(geometric, hi, 1.0)
    log_lo = jnp.log(safe_lo)
    return _Grid(lo, hi, geometric, log_lo, jnp.log(safe_hi) - log_lo)


def _grid_point(g: _Grid, k, n: int) -> jax.Array:
    """The k-th of n sample points of [lo, hi], k = 0 and n - 1 giving lo and hi
    exactly; geometric spacing where ``g.geometric``."""
    t = jnp.asarray(k, dtype=jnp.float64) / float(n - 1)
    uniform = g.lo + (g.hi - g.lo) * t
    spaced = jnp.exp(g.log_lo + g.log_span * t)
    y = jnp.where(g.geometric, spaced, uniform)
    return jnp.where(k == 0, g.lo, jnp.where(k == n - 1, g.hi, y))


class _Scan(NamedTuple):
    y: jax.Array  # previous sample point
    stable: jax.Array  # is_stable there
    count: jax.Array  # changes of is_stable so far
    a: jax.Array  # the grid cell [a, b] of the first change
    b: jax.Array
    stable_a: jax.Array  # is_stable at a
    bad_input: jax.Array  # some sample has a field outside its own range
    no_steady_state: jax.Array  # some sample (with good inputs) has no steady state


def _count_crossings(sample, lo, hi, samples: int) -> _Scan:
    """Stage 1: sample the stability indicator ``sample(y) -> _Sample`` on [lo, hi]
    and find the grid cell of the first change.  A ``fori_loop`` over the grid keeps
    the memory at a few arrays of the batch shape, whatever ``samples`` is.  Shared
    by the Note's fast path and the generic engine (``_boundary/model_search.py``)."""
    g = grid(lo, hi, (lo > 0) & (hi > 10.0 * lo))
    false = jnp.zeros(lo.shape, dtype=bool)
    state = _Scan(
        y=lo, stable=false, count=jnp.zeros(lo.shape, jnp.int32), a=lo, b=hi,
        stable_a=false, bad_input=false, no_steady_state=false,
    )  # fmt: skip

    def body(k, st: _Scan) -> _Scan:
        y = _grid_point(g, k, samples)
        s = sample(y)
        change = (k > 0) & (s.stable != st.stable)
        first = change & (st.count == 0)
        return _Scan(
            y=y, stable=s.stable, count=st.count + change.astype(jnp.int32),
            a=jnp.where(first, st.y, st.a), b=jnp.where(first, y, st.b),
            stable_a=jnp.where(first, st.stable, st.stable_a),
            bad_input=st.bad_input | ~s.inputs_ok,
            no_steady_state=st.no_steady_state | (s.inputs_ok & ~s.steady),
        )  # fmt: skip

    return jax.lax.fori_loop(0, samples, body, state)


class _Chandrupatla(NamedTuple):
    a: jax.Array  # newest point; [a, b] brackets the root, c is the discarded point
    b: jax.Array
    c: jax.Array
    fa: jax.Array
    fb: jax.Array
    fc: jax.Array
    t: jax.Array  # next point is a + t (b - a)
    x: jax.Array  # best estimate so far
    done: jax.Array
    iteration: jax.Array


def _chandrupatla(fun, a, b, fa, fb, active) -> tuple[jax.Array, jax.Array]:
    """Stage 2: zero of ``fun`` in [a, b] (f(a), f(b) of opposite signs or zero) by
    Chandrupatla's method (Adv. Eng. Software 28, 145 (1997)), elementwise.

    Points where ``active`` is False start frozen.  A point freezes once its bracket
    is below 2 tol, tol = 2 eps |x| + eps 2⁻²⁰ |b - a|₀ (a few ulps of the root; the
    absolute floor only matters for a root at zero), or f hits zero or NaN.  Frozen
    points are carried through unchanged, so the loop count of a batch never changes a
    point's answer.  Returns (x, converged)."""
    floor = _EPS * 2.0**-20 * jnp.abs(b - a)
    x0 = jnp.where(jnp.abs(fa) < jnp.abs(fb), a, b)
    hit = (fa == 0) | (fb == 0)
    x0 = jnp.where(fa == 0, a, jnp.where(fb == 0, b, x0))
    # Chandrupatla's start: the newest point is b, the older one a; first step bisects.
    state = _Chandrupatla(
        a=b, b=a, c=a, fa=fb, fb=fa, fc=fa, t=jnp.full(a.shape, 0.5), x=x0,
        done=~active | hit, iteration=jnp.zeros((), jnp.int32),
    )  # fmt: skip

    def cond(s: _Chandrupatla):
        return jnp.any(~s.done) & (s.iteration < MAX_ITERATIONS)

    def body(s: _Chandrupatla) -> _Chandrupatla:
        xt = s.a + s.t * (s.b - s.a)
        ft = fun(xt)
        same = jnp.sign(ft) == jnp.sign(s.fa)
        # New bracket: xt and whichever old end has the opposite sign.
        c, fc = jnp.where(same, s.a, s.b), jnp.where(same, s.fa, s.fb)
        b, fb = jnp.where(same, s.b, s.a), jnp.where(same, s.fb, s.fa)
        a, fa = xt, ft
        better = jnp.abs(fa) < jnp.abs(fb)
        x = jnp.where(jnp.isnan(ft), jnp.nan, jnp.where(better, a, b))  # NaN: give up
        fx = jnp.where(better, fa, fb)
        tol = 2.0 * _EPS * jnp.abs(x) + floor
        width = jnp.abs(b - a)
        tlim = tol / jnp.where(width > 0, width, 1.0)
        finished = (fx == 0) | (tlim > 0.5) | (width == 0) | jnp.isnan(ft)
        # Inverse quadratic interpolation where the three points allow a monotone
        # inverse (Chandrupatla's test), bisection otherwise.
        den_xi = jnp.where(c != b, c - b, 1.0)
        den_phi = jnp.where(fc != fb, fc - fb, 1.0)
        xi = (a - b) / den_xi
        phi = (fa - fb) / den_phi
        iqi = (phi * phi < xi) & ((1.0 - phi) ** 2 < 1.0 - xi)
        iqi = iqi & (fb != fa) & (fb != fc) & (fc != fa) & (b != a)
        d_ba = jnp.where(iqi, fb - fa, 1.0)
        d_bc = jnp.where(iqi, fb - fc, 1.0)
        d_ca = jnp.where(iqi, fc - fa, 1.0)
        d_x = jnp.where(iqi, b - a, 1.0)
        t_iqi = fa / d_ba * fc / d_bc + (c - a) / d_x * fa / d_ca * fb / -d_bc
        t = jnp.clip(jnp.where(iqi, t_iqi, 0.5), tlim, 1.0 - tlim)
        new = _Chandrupatla(a, b, c, fa, fb, fc, t, x, s.done | finished, s.iteration + 1)
        keep = s.done
        return _Chandrupatla(
            *(jnp.where(keep, old, nw) for old, nw in zip(s[:-2], new[:-2])),
            new.done, new.iteration,
        )

    final = jax.lax.while_loop(cond, body, state)
    return final.x, final.done & active


def _partials(p: Params) -> jax.Array:
    """∂Δ3/∂θ for every field θ (in ``FIELDS`` order) at every point of the
    broadcast ``p``: the gradient of the scalar Δ3 of one point, vmapped over the
    points (half the time of seven batched forward-mode tangents: the reverse pass of
    one point is one fusion over the batch).  Shape ``(7,) + p.shape``."""
    flat = [jnp.reshape(v, (-1,)) for v in p.tree_flatten()[0]]

    def delta3_of(*leaves):
        return boundary_function(Params.tree_unflatten(None, list(leaves)))

    grads = jax.vmap(jax.grad(delta3_of, argnums=tuple(range(len(FIELDS)))))(*flat)
    return jnp.stack([jnp.reshape(g, p.shape) for g in grads])


@jax.custom_jvp
def _implicit_root(index: jax.Array, y: jax.Array, p: Params) -> jax.Array:
    """Identity on the root ``y`` of Δ3(p with field ``index`` = y) = 0, carrying the
    derivative of the implicit function theorem,

        dy* = -(Σ_θ ∂Δ3/∂θ dθ) / (∂Δ3/∂y),

    in place of any derivative through the solver (``y`` must carry none).  The
    partials are primal values, so the tangent is a weighted sum of the dθ, which
    reverse mode transposes for free.  Where ``y`` is NaN (a failed solve) the tangent
    is NaN under every mode of differentiation (:func:`nan_unless`); for finite
    gradients of a batch with failed points, mask their *inputs* (double where)."""
    del index, p
    return y


@_implicit_root.defjvp
def _implicit_root_jvp(primals, tangents):
    index, y, p = primals
    _, _, dp = tangents
    # Re-attach the rule to y, so that differentiating this rule again (Hessians)
    # sees y* move with θ.
    y_theta = _implicit_root(index, y, p)
    partials = _partials(_with(p, index, y_theta))
    d_y = sum(jnp.where(index == i, partials[i], 0.0) for i in range(len(FIELDS)))
    ok = jnp.isfinite(y) & jnp.isfinite(d_y) & (d_y != 0)
    d_y = jnp.where(ok, d_y, 1.0)
    tangent = jnp.zeros_like(y)
    for i, dv in enumerate(dp.tree_flatten()[0]):
        weight = jnp.where(ok & (index != i), -partials[i] / d_y, 0.0)
        tangent = tangent + weight * dv
    # NaN weights (not a NaN constant) where the solve failed, so that reverse mode
    # (the transpose of this linear map) gives NaN gradients of a NaN result too.
    return y, nan_unless(ok, tangent)


def _broadcast_inputs(p: Params, lo, hi) -> tuple[Params, jax.Array, jax.Array]:
    p = p.broadcast()
    lo = jnp.asarray(lo, dtype=jnp.float64)
    hi = jnp.asarray(hi, dtype=jnp.float64)
    shape = jnp.broadcast_shapes(p.shape, lo.shape, hi.shape)
    p = jax.tree.map(lambda v: jnp.broadcast_to(v, shape), p)
    return p, jnp.broadcast_to(lo, shape), jnp.broadcast_to(hi, shape)


def _solve(p: Params, index: jax.Array, lo, hi, samples: int) -> Boundary:
    """Stages 1 and 2 on broadcast inputs, without derivatives, tile by tile
    (:func:`~tetherjax._numerics.tiles.map_tiles`: the loops' arrays stay in cache and
    each tile's solve stops when its own points are done; the same bits)."""
    return map_tiles(lambda q, a, b: _solve_points(q, index, a, b, samples), p, lo, hi)


def _solve_points(p: Params, index: jax.Array, lo, hi, samples: int) -> Boundary:
    """Stages 1 and 2 on one tile of broadcast inputs."""
    bracket_ok = jnp.isfinite(lo) & jnp.isfinite(hi) & (lo < hi)
    # A broken bracket is sampled on [1, 2] instead, so that nothing below sees
    # inf or a reversed interval; its flag is INVALID_INPUT whatever it finds.
    lo = jnp.where(bracket_ok, lo, 1.0)
    hi = jnp.where(bracket_ok, hi, 2.0)
    scan = _count_crossings(functools.partial(_sample, p, index), lo, hi, samples)
    one = bracket_ok & ~scan.bad_input & ~scan.no_steady_state & (scan.count == 1)

    def delta3(y):
        return boundary_function(_with(p, index, y))

    ends = delta3(jnp.stack([scan.a, scan.b]))  # one kernel for both ends
    fa, fb = ends[0], ends[1]
    root, converged = _chandrupatla(delta3, scan.a, scan.b, fa, fb, one)
    # With drag, a3 > 0 and a0 > 0 on the whole domain, so a change of is_stable is a
    # sign change of Δ3; anything else (no drag at an end) is not solved.
    converged = converged & jnp.isfinite(root) & (jnp.sign(fa) != jnp.sign(fb))
    flag = boundary_flag(bracket_ok, scan, converged)
    ok = flag == BoundaryFlag.OK
    return Boundary(
        value=jnp.where(ok, root, jnp.nan),
        flag=flag,
        crossings=jnp.where(bracket_ok, scan.count, 0),
        stable_below=ok & scan.stable_a,
    )



class _Count(NamedTuple):
    """What :func:`boundary_flag` reads of a crossing count."""

    count: jax.Array
    bad_input: jax.Array
    no_steady_state: jax.Array


def _lambda_solve(p: Params, lo: jax.Array, hi: jax.Array) -> Boundary:
    """:func:`find_boundary` in λ, in closed form, without derivatives.

    Δ3 is a quadratic in λ (the :class:`~tetherjax._stability.routh_hurwitz.LambdaForm`),
    so the system is stable on one open interval of λ
    (:func:`~tetherjax._stability.routh_hurwitz.interval_parts`) and the crossings in
    [lo, hi] are the ends of that interval that lie there — counted exactly, with no
    grid, so two crossings are never missed.  The flags are those of the bracketed
    solve; a crossing that is not a zero of Δ3 (an end set by a0 = 0 or a1 = 0) is
    NOT_CONVERGED, as the solve on Δ3 reports it."""
    bracket_ok = jnp.isfinite(lo) & jnp.isfinite(hi) & (lo < hi)
    inputs_ok = inputs_valid(p.replace(lam=jnp.zeros_like(p.lam))) & lam_in_range(lo) & lam_in_range(hi)
    form = lambda_form(p)
    # Computed once for its several consumers (tetherjax._numerics.fusion).
    parts = IntervalParts(*(materialised(x) for x in interval_parts(form)))
    valid = form.valid
    open_ = parts.ok & (parts.hi > jnp.maximum(parts.lo, 0.0))
    # Stable for lo_s < λ < hi_s (and λ >= 0): an end is crossed where it lies in
    # [lo, hi] on the side from which the stable side can be reached.
    lower = open_ & (lo <= parts.lo) & (parts.lo < hi)
    upper = open_ & (lo < parts.hi) & (parts.hi <= hi)
    count = lower.astype(jnp.int32) + upper.astype(jnp.int32)
    value = jnp.where(upper, parts.hi, parts.lo)
    on_delta3 = jnp.where(upper, parts.hi == parts.delta3_hi, parts.lo == parts.delta3_lo)
    scan = _Count(count, ~inputs_ok, inputs_ok & ~valid)
    flag = boundary_flag(bracket_ok, scan, on_delta3 & jnp.isfinite(value))
    ok = flag == BoundaryFlag.OK
    return Boundary(
        value=jnp.where(ok, value, jnp.nan),
        flag=flag,
        crossings=jnp.where(bracket_ok, count, 0),
        stable_below=ok & upper,
    )


def boundary_flag(bracket_ok: jax.Array, scan: Any, converged: jax.Array) -> jax.Array:
    """The int32 :class:`BoundaryFlag` of a boundary solve, the first failure that
    applies: a bad bracket or input, no steady state on the sampling grid, no change of
    stability, several, or a solve that did not converge (shared by the Note's fast
    path and :mod:`tetherjax._boundary.model_search`)."""
    return jnp.select(
        [~bracket_ok | scan.bad_input, scan.no_steady_state, scan.count == 0, scan.count > 1, ~converged],
        [int(f) for f in (BoundaryFlag.INVALID_INPUT, BoundaryFlag.NO_STEADY_STATE,
                          BoundaryFlag.NO_CROSSING, BoundaryFlag.SEVERAL_CROSSINGS,
                          BoundaryFlag.NOT_CONVERGED)],
        default=int(BoundaryFlag.OK),
    ).astype(jnp.int32)  # fmt: skip

# The solve is compiled on its own and called on stop_gradient'ed inputs, so that
# value and gradient evaluations share one compiled solve; the implicit derivative is
# attached by a small separately compiled function.
_solve_jit = jax.jit(_solve, static_argnames=("samples",))
_implicit_root_jit = jax.jit(_implicit_root)
_lambda_solve_jit = jax.jit(_lambda_solve)


def find_boundary(
    p: Params, name: str, lo: Any, hi: Any, *, samples: int = DEFAULT_SAMPLES
) -> Boundary:
    """The value of field ``name`` at which the system crosses the exact stability
    boundary inside [lo, hi], every other field from ``p``.

    The boundary is where the Routh-Hurwitz test of the characteristic polynomial of
    Eqs. (15)-(16) (:func:`~tetherjax.is_stable`) changes, found as the zero of the
    third Hurwitz determinant Δ3 (:func:`~tetherjax.boundary_function`).  The method
    (grid count of the crossings, Chandrupatla's bracketed solver in the cell of the
    change, implicit-function-theorem derivatives) is described in the module
    docstring of ``tetherjax._boundary.search``.

    For ``name = "lam"`` nothing is sampled or iterated: Δ3 is quadratic in λ, so
    the stable λ form one interval whose ends are known in closed form (those of
    :func:`~tetherjax.stability_interval`; the upper one is
    :func:`~tetherjax.lambda_crit`); ``crossings`` counts the ends inside [lo, hi]
    exactly and ``samples`` is not used.

    Args:
        p: parameters; the field ``name`` of ``p`` is ignored (it only takes part in
            the broadcast).  Array fields give an array of answers.
        name: the field to solve for, one of ``tetherjax.FIELDS``: lam, ea_m,
            rho_cds_m, radius, omega, omega_earth, l0 (a Python string).
        lo, hi: bracket in the field's unit, lo < hi; broadcast against ``p``.  The
            whole bracket must lie where a steady state exists.  ρ_s C_D S/m = 0 is
            undamped, marginally (not asymptotically) stable, so it counts as
            unstable: give a drag bracket lo > 0.
        samples: number of grid points (static) on which the crossings are counted;
            two crossings inside one grid cell cancel in the count (see the module
            docstring), so give more samples where the boundary may fold tightly.

    Returns:
        :class:`Boundary` ``(value, flag, crossings, stable_below)`` of the broadcast
        shape of ``p``, ``lo`` and ``hi``; NaN ``value`` and a non-zero ``flag``
        (:class:`BoundaryFlag`) wherever [lo, hi] holds no crossing, more than one, or
        leaves the domain.

    ``value`` is differentiable (``jax.grad``, ``jax.jacfwd``) with
    respect to every field of ``p`` other than ``name`` (zero for ``name`` itself and
    for lo, hi) by the implicit function theorem, dy*/dθ = -(∂Δ3/∂θ)/(∂Δ3/∂y).  The
    points of a batch are independent, so for a batch ``jax.grad`` of
    ``value.sum()`` gives the partial derivatives of every point in one pass.
    Where ``value`` is NaN its derivatives are NaN too (in every field, lo and hi
    included, under grad, jacfwd and jacrev): to differentiate a batch holding
    failed points, replace their inputs by a good point first (double where).

    Examples:
        >>> import jax
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> print(f"{float(tj.find_boundary(p, 'ea_m', 1.0, 1e4).value):.6f} N/kg")   # stable above
        131.722981 N/kg
        >>> print(f"{float(jax.grad(lambda q: tj.find_boundary(q, 'ea_m', 1.0, 1e4).value)(p).lam):.5e}")
        8.72715e+05
    """
    index = _field_index(name)
    if samples < 2:
        raise ValueError(f"samples = {samples} must be at least 2")
    p, lo, hi = _broadcast_inputs(p, lo, hi)
    lo_in, hi_in = jnp.where(jnp.isfinite(lo), lo, 0.0), jnp.where(jnp.isfinite(hi), hi, 0.0)
    fixed, lo, hi = jax.lax.stop_gradient((p, lo, hi))
    if name == "lam":
        raw = _lambda_solve_jit(fixed, lo, hi)
    else:
        raw = _solve_jit(fixed, index, lo, hi, samples=samples)
    # In λ too the derivative is the implicit function theorem's on Δ3: a value with
    # flag OK is a root of Δ3 (_lambda_solve), and the rule's partials cost half of
    # differentiating the closed form in reverse mode.
    value = _implicit_root_jit(index, raw.value, p)
    # lo and hi do not move a root inside the bracket (zero derivative), but a NaN
    # answer (no crossing, a reversed bracket) has NaN derivatives in them too.
    value = value + nan_unless(raw.flag == BoundaryFlag.OK, 0.0 * (lo_in + hi_in))
    return raw._replace(value=value)


def _first_bad_sample(p: Params, name: str, lo: float, hi: float, samples: int) -> str:
    """For an error message: the ParameterError of the first sample of the bracket at
    which the scalar parameters have no steady state."""
    g = grid(jnp.float64(lo), jnp.float64(hi), jnp.bool_(lo > 0 and hi > 10 * lo))
    values = p.as_dict()
    for k in range(samples):
        y = float(_grid_point(g, k, samples))
        try:
            check_physical({**{f: float(v) for f, v in values.items()}, name: y})
        except ParameterError as exc:
            return f"at {name} = {y:.6g} {UNITS[name]}: {exc}"
    return "between two samples of the bracket"


def boundary_value(
    p: Params, name: str, lo: float, hi: float, *, samples: int = DEFAULT_SAMPLES
) -> float:
    """Scalar front end of :func:`find_boundary`: the boundary value of ``name`` in
    [lo, hi] (in the field's unit) as a Python float.


    Args:
        p: scalar parameters (field ``name`` ignored).
        name: the field to solve for, one of ``tetherjax.FIELDS``.
        lo, hi: the bracket, in the field's unit.
        samples: grid points on which the crossings are counted.


    Returns:
        y* in the field's unit (a Python float).

    Raises:
        BoundaryError: (a ``ValueError``) with a one-line message naming the field,
            the bracket and the reason, where :func:`find_boundary` would return NaN
            (no crossing, several, a bad bracket, a bracket leaving the domain).

    Examples:
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> print(f"{tj.boundary_value(p, 'ea_m', 1.0, 1e4):.6f}")
        131.722981
        >>> try:
        ...     tj.boundary_value(p, "ea_m", 1.0, 10.0)
        ... except tj.BoundaryError as exc:
        ...     print(exc)
        ...
        no stability boundary for ea_m in [1, 10] N/kg: the system is unstable throughout (33 samples); widen the bracket
    """
    index = _field_index(name)
    if p.shape != ():
        raise ValueError(f"boundary_value takes scalar parameters; p has shape {p.shape}")
    lo, hi = float(lo), float(hi)
    unit = UNITS[name]
    where = f"{name} in [{lo:g}, {hi:g}] {unit}"
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise BoundaryError(f"bad bracket for {name}: need finite lo < hi, got lo = {lo!r}, "
                            f"hi = {hi!r} {unit}")  # fmt: skip
    result = jax.device_get(find_boundary(p, name, lo, hi, samples=samples))
    flag = BoundaryFlag(int(result.flag))
    seen = "exact in λ, closed form" if name == "lam" else f"{samples} samples"
    if flag == BoundaryFlag.OK:
        return float(result.value)
    if flag == BoundaryFlag.NO_CROSSING:
        stable = bool(is_stable(_with(p.broadcast(), index, jnp.float64(lo))))
        state = "stable" if stable else "unstable"
        raise BoundaryError(
            f"no stability boundary for {where}: the system is {state} throughout "
            f"({seen}); widen the bracket"
        )
    if flag == BoundaryFlag.SEVERAL_CROSSINGS:
        raise BoundaryError(
            f"{int(result.crossings)} crossings of the stability boundary for {where} "
            f"({seen}): the boundary folds back; narrow the bracket to "
            "hold exactly one"
        )
    if flag == BoundaryFlag.INVALID_INPUT:
        raise BoundaryError(
            f"invalid parameters for {where}, " + _first_bad_sample(p, name, lo, hi, samples)
        )
    if flag == BoundaryFlag.NO_STEADY_STATE:
        raise BoundaryError(
            f"the bracket {where} leaves the domain of a steady state, "
            + _first_bad_sample(p, name, lo, hi, samples)
        )
    raise BoundaryError(f"the boundary solve did not converge for {where}")


class BoundaryCurve(NamedTuple):
    """A boundary curve y*(x) in the plane of two fields.

    Attributes:
        x: the x values (unit of the x field), shape of the broadcast inputs.
        y: y*(x), the boundary value of the y field (its unit); NaN where ``flag`` is
            not OK.
        flag: int32 :class:`BoundaryFlag` per x.
        stable_below: True where the system is stable for y just below y*(x).

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> curve = tj.boundary_curve(tj.Params.paper(), "rho_cds_m", "ea_m", jnp.array([1e-9, 2e-9, 4e-9]),
        ...                           y_lo=1.0, y_hi=1e4)
        >>> print(curve.y.round(3), curve.flag)
        [130.806 131.723 135.493] [0 0 0]
    """

    x: jax.Array
    y: jax.Array
    flag: jax.Array
    stable_below: jax.Array

    def __repr__(self) -> str:
        return results_repr(self, {"flag": BoundaryFlag})


def boundary_curve(
    p: Params,
    x: str,
    y: str,
    x_values: Any,
    *,
    y_lo: Any = None,
    y_hi: Any = None,
    samples: int = DEFAULT_SAMPLES,
) -> BoundaryCurve:
    """The stability boundary y*(x) in the plane of fields ``x`` and ``y``, for many
    x at once (one batched :func:`find_boundary` solve), all other fields from ``p``.

    Args:
        p: parameters; its fields ``x`` and ``y`` are ignored.  Other array fields
            must broadcast against ``x_values``.
        x, y: two different field names of ``tetherjax.FIELDS``.
        x_values: values of the x field (its unit), any shape.
        y_lo, y_hi: the y range to search (y's unit), scalars or arrays broadcasting
            against ``x_values``.  Default: a decade either side of the y value of
            ``p``, [y/10, 10 y] (ordered; sampled geometrically when positive).  The
            range must lie where a steady state exists.
        samples: grid points in the y range on which the crossings are counted.

    Returns:
        :class:`BoundaryCurve` ``(x, y, flag, stable_below)``.  Where the boundary
        folds back (two or more crossings seen at one x) the point is NaN with flag
        SEVERAL_CROSSINGS, where it leaves the y range NaN with NO_CROSSING, where the
        y range leaves the domain NaN with NO_STEADY_STATE: the curve never picks one
        of two branches.  (A fold narrower than one grid cell of the y range is not
        seen; see :func:`find_boundary`.)  Differentiable in the other fields like
        :func:`find_boundary`.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> curve = tj.boundary_curve(tj.Params.paper(), "rho_cds_m", "ea_m", jnp.array([1e-9, 2e-9, 4e-9]),
        ...                           y_lo=1.0, y_hi=1e4)
        >>> print(curve.y.round(3), curve.flag)
        [130.806 131.723 135.493] [0 0 0]
    """
    _field_index(x)
    _field_index(y)
    if x == y:
        raise ValueError(f"boundary_curve needs two different fields, got x = y = {x!r}")
    if y_lo is None or y_hi is None:
        ref = jnp.asarray(getattr(p, y), dtype=jnp.float64)
        ends = (0.1 * ref, 10.0 * ref)
        y_lo = jnp.minimum(*ends) if y_lo is None else y_lo
        y_hi = jnp.maximum(*ends) if y_hi is None else y_hi
    x_values = jnp.asarray(x_values, dtype=jnp.float64)
    q = p.broadcast()
    shape = jnp.broadcast_shapes(q.shape, x_values.shape)
    q = jax.tree.map(lambda v: jnp.broadcast_to(v, shape), q)
    q = q.replace(**{x: jnp.broadcast_to(x_values, shape)})
    result = find_boundary(q, y, y_lo, y_hi, samples=samples)
    xs = jnp.broadcast_to(x_values, result.value.shape)
    return BoundaryCurve(xs, result.value, result.flag, result.stable_below)


def scaled_boundary_function(p: Params) -> jax.Array:
    """Δ3 / a3², the boundary function scaled for Newton's method (dimensionless).

    a3 = c_x + c_z > 0 is the drag damping of Eqs. (15)-(16) (σ³ coefficient of the
    characteristic polynomial), so wherever there is drag this has the zeros and the
    sign of :func:`~tetherjax.boundary_function`.  a3 and a1 both vanish like
    ρ_s C_D S/m, so Δ3 itself goes to zero like (ρ_s C_D S/m)² in the undamped limit
    and would draw a Newton search in the drag towards ρ_s C_D S/m = 0; Δ3/a3² stays of
    order one there.  NaN where no steady state exists or there is no drag.

    Args:
        p: parameters (:class:`Params`); fields broadcast together.

    Returns:
        Δ3/a3², dimensionless, shape ``p.shape``.

    Examples:
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> print(float(tj.scaled_boundary_function(p)) < 0, float(tj.boundary_function(p)) < 0)   # same sign
        True True
    """
    p = p.broadcast()
    a3 = dimensionless_polynomial(p).a3
    safe = jnp.where(a3 > 0, a3, 1.0)
    return jnp.where(a3 > 0, boundary_function(p) / (safe * safe), jnp.nan)


def _design_step(p: Params, index: jax.Array, y, log_scale, scale):
    """One Newton step on Δ3/a3² in y (in ln y where ``log_scale``), its slope by
    forward-mode autodiff.  The step is limited to a factor e in y (or to
    max(|y|, scale) on a linear scale), so that a poor start cannot leave the domain
    in one jump."""

    def f_of(v):
        return scaled_boundary_function(_with(p, index, v))

    f, dfdy = jax.jvp(f_of, (y,), (jnp.ones_like(y),))
    slope = jnp.where(log_scale, dfdy * y, dfdy)
    slope = jnp.where(slope == 0, jnp.nan, slope)
    step = -f / slope
    limit = jnp.where(log_scale, 1.0, jnp.maximum(jnp.abs(y), scale))
    step = jnp.clip(step, -limit, limit)
    return jnp.where(log_scale, y * jnp.exp(step), y + step)


def design_search(
    p: Params, name: str, start: Any, *, steps: int = 60, rtol: float = 1e-13
) -> Boundary:
    """Gradient-based search for the stability boundary in field ``name`` from a
    design point, without a bracket: Newton's method on the boundary function, its
    slope by automatic differentiation.

    The iteration is on Δ3/a3² (:func:`scaled_boundary_function`, the same zeros as
    :func:`~tetherjax.boundary_function` wherever there is drag), in ln y where
    ``start`` > 0 (for Ω, which may be negative, in y), each step limited to a factor e.
    Newton is local: it converges to the zero nearest ``start`` in its basin, and the
    result is accepted only if :func:`~tetherjax.is_stable` changes there; for a
    guarantee over a whole interval use :func:`find_boundary`.

    Args:
        p: parameters (field ``name`` ignored); arrays give a batch of searches.
        name: the field to solve for, one of ``tetherjax.FIELDS``.
        start: starting value(s) of the field (its unit), broadcast against ``p``.
        steps: maximum Newton steps (static).
        rtol: a point stops once its relative step is below ``rtol`` (static).

    Returns:
        :class:`Boundary`; ``crossings`` is 1 where the search ended on a change of
        stability and 0 elsewhere; ``flag`` OK, NOT_CONVERGED, or INVALID_INPUT /
        NO_STEADY_STATE for a start outside the domain.  ``value`` carries the same
        implicit-function-theorem derivative as :func:`find_boundary`'s.

    Examples:
        >>> import tetherjax as tj
        >>> b = tj.design_search(tj.Params.paper(), "ea_m", 100.0)      # Newton from EA/m = 100 N/kg
        >>> print(f"{float(b.value):.6f} N/kg, {tj.BoundaryFlag(int(b.flag)).name}")
        131.722981 N/kg, OK
    """
    index = _field_index(name)
    p, start, _ = _broadcast_inputs(p, start, 0.0)
    fixed, start = jax.lax.stop_gradient((p, start))
    raw = _design_search_jit(fixed, index, start, steps=steps, rtol=rtol)
    return raw._replace(value=_implicit_root_jit(index, raw.value, p))


def _design_search(fixed: Params, index, start, steps: int, rtol: float) -> Boundary:
    """Newton iterations of :func:`design_search` on broadcast inputs, no derivatives,
    tile by tile (:func:`~tetherjax._numerics.tiles.map_tiles`)."""
    return map_tiles(lambda q, y: _design_points(q, index, y, steps, rtol), fixed, start)


def _design_points(fixed: Params, index, start, steps: int, rtol: float) -> Boundary:
    """:func:`_design_search` on one tile."""
    s0 = _sample(fixed, index, start)
    log_scale = (start > 0) & (index != _OMEGA_EARTH)
    scale = jnp.maximum(jnp.abs(start), 1e-300)

    def cond(c):
        _, done, i = c
        return jnp.any(~done) & (i < steps)

    def body(c):
        y, done, i = c
        y_new = _design_step(fixed, index, y, log_scale, scale)
        small = jnp.abs(y_new - y) <= rtol * jnp.maximum(jnp.abs(y), scale)
        stop = small | ~jnp.isfinite(y_new)
        return jnp.where(done, y, y_new), done | stop, i + 1

    done0 = ~(s0.inputs_ok & s0.steady)
    y, done, _ = jax.lax.while_loop(cond, body, (start, done0, jnp.zeros((), jnp.int32)))
    # Accept only a finite zero at which is_stable really changes.
    delta = 1e-7 * jnp.maximum(jnp.abs(y), scale)
    below = _sample(fixed, index, y - delta)
    above = _sample(fixed, index, y + delta)
    crossing = done & jnp.isfinite(y) & (below.stable != above.stable)
    flag = jnp.select(
        [~s0.inputs_ok, ~s0.steady, ~crossing],
        [int(BoundaryFlag.INVALID_INPUT), int(BoundaryFlag.NO_STEADY_STATE),
         int(BoundaryFlag.NOT_CONVERGED)],
        default=int(BoundaryFlag.OK),
    ).astype(jnp.int32)  # fmt: skip
    ok = flag == BoundaryFlag.OK
    return Boundary(jnp.where(ok, y, jnp.nan), flag, ok.astype(jnp.int32), ok & below.stable)


_design_search_jit = jax.jit(_design_search, static_argnames=("steps", "rtol"))
