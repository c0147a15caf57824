"""The Note's fast path: criticality of the Hopf bifurcation on its exact stability
boundary.

:func:`criticality` finds the boundary value y* of one field with
:func:`~tetherjax.find_boundary` (exact Routh-Hurwitz, Δ3 = 0), sets the field to y*,
and evaluates at the steady state (X_s, Z_s, 0, 0) of Eqs. (10)-(13) the first Lyapunov
coefficient of the nonlinear Eqs. (1)-(8) (:func:`~tetherjax.vector_field`, the one
implementation of them) by :func:`.lyapunov.hopf_coefficients`, the transversality
d Re s/dy by the eigenvalue derivative ⟨p, (dA/dy) q⟩ (A the autodiff Jacobian, which
the tests match to the state matrix of Eqs. (15)-(16)), and the leading-order limit
cycle of :mod:`.limit_cycle`.

Units: the state is (X, Z, Ẋ, Ż) in m and m/s, time in s; with ⟨q, q⟩ = 1 over that
mixed state, l1 = Re c1/ω0 is in 1/m² (reading m/s as m: its value, not its sign,
depends on the choice of units; the cycle amplitudes do not).

Gradients: ``value`` carries find_boundary's implicit-function-theorem derivative, and
everything after it is smooth (autodiff Jacobians and multilinear forms, linear solves;
the eigen-solver only gives a first guess under stop_gradient), so ``jax.grad`` of l1
is the total derivative along the boundary, dl1/dθ = ∂l1/∂θ + ∂l1/∂y · dy*/dθ.
"""

from __future__ import annotations

import enum
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from .._boundary.search import DEFAULT_SAMPLES, BoundaryFlag, find_boundary, results_repr
from .._equilibrium.steady_state import equilibrium
from .._model.dynamics import vector_field
from .._model.masking import nan_unless
from .._model.params import FIELDS, PAPER, Params
from .limit_cycle import limit_cycle
from .lyapunov import hopf_coefficients


class CriticalityFlag(enum.IntEnum):
    """Status of a criticality evaluation: the :class:`~tetherjax.BoundaryFlag` codes
    0-5 of the boundary solve, and one more.

    Examples:
        >>> import tetherjax as tj
        >>> [flag.name for flag in tj.CriticalityFlag]
        ['OK', 'NO_CROSSING', 'SEVERAL_CROSSINGS', 'INVALID_INPUT', 'NO_STEADY_STATE', 'NOT_CONVERGED', 'NOT_HOPF', 'DEGENERATE']
    """

    OK = 0
    NO_CROSSING = 1
    SEVERAL_CROSSINGS = 2
    INVALID_INPUT = 3
    NO_STEADY_STATE = 4
    NOT_CONVERGED = 5
    NOT_HOPF = 6
    """The boundary point is not a simple Hopf pair (a real eigenvalue at zero, two
    pairs on the axis, or transversality = 0 exactly)."""
    DEGENERATE = 7
    """A degenerate Hopf point: l1 = 0 within its error bound (the rounding of the sum
    that forms it, and for a model's boundary also the uncertainty of the boundary
    value), so the onset is not decided at this order (a Bautin point, or a model
    whose cubic terms vanish there)."""


class Criticality(NamedTuple):
    """Criticality of the Hopf point on the boundary, every field of the broadcast
    shape of the inputs (state axis last where noted).  NaN where ``flag`` is not OK.

    Attributes:
        value: boundary value y* of the field (its unit), as ``find_boundary``.
        l1: first Lyapunov coefficient (1/m², state (X, Z, Ẋ, Ż) in SI, ⟨q, q⟩ = 1;
            < 0 supercritical, > 0 subcritical).
        omega: frequency ω0 of the critical mode at y* (rad/s).
        transversality: d Re s/dy at y* (1/s per unit of the field).
        amplitude_coefficient: (..., 4): amplitude (half peak-to-peak) of X, Z (m) and
            Ẋ, Ż (m/s) on the cycle ≈ coefficient · sqrt(|y − y*|).
        period: 2π/ω0 (s), the cycle's period to leading order.
        cycle_side: +1 where the small cycle exists for y > y*, −1 for y < y*.
        supercritical: True where l1 < 0 (the cycle is stable and exists on the
            unstable side: benign onset); False where subcritical or ``flag`` not OK.
        stable_below: as ``find_boundary``.
        flag: int32 :class:`CriticalityFlag`.
        l1_error: a bound on the error of ``l1`` (its unit): the rounding of the sum
            that forms it (Higham's γ_N times the magnitudes summed, so it grows with
            their cancellation) and, for a model's boundary, the boundary value's own
            tolerance times |dl1/dy|.  Two evaluations of l1 at one point (batched or
            not, any CPU) agree within the sum of their bounds; where |l1| is below
            it the flag is DEGENERATE.  NaN where ``flag`` is not OK or DEGENERATE.

    Examples:
        >>> import tetherjax as tj
        >>> tj.Criticality._fields               # what criticality returns (see its example)
        ('value', 'l1', 'omega', 'transversality', 'amplitude_coefficient', 'period', 'cycle_side', 'supercritical', 'stable_below', 'flag', 'l1_error')
    """

    value: jax.Array
    l1: jax.Array
    omega: jax.Array
    transversality: jax.Array
    amplitude_coefficient: jax.Array
    period: jax.Array
    cycle_side: jax.Array
    supercritical: jax.Array
    stable_below: jax.Array
    flag: jax.Array
    l1_error: jax.Array

    @property
    def ok(self) -> jax.Array:
        return self.flag == CriticalityFlag.OK

    def __repr__(self) -> str:
        return results_repr(self, {"flag": CriticalityFlag})


def steady_state(p: Params) -> jax.Array:
    """(X_s, Z_s, 0, 0) of Eqs. (10)-(13), shape p.shape + (4,)."""
    eq = equilibrium(p)
    zero = jnp.zeros_like(eq.X)
    return jnp.stack([eq.X, eq.Z, zero, zero], axis=-1)


def _point(values: jax.Array, index: int):
    """Hopf data of one point: ``values`` are the 7 fields in FIELDS order (scalars),
    the boundary field at ``index``."""
    p = Params.tree_unflatten(None, list(values))
    x0 = steady_state(p)

    def field_at(p_):
        return lambda x: vector_field(0.0, x, p_)

    def jac_of(y):
        q_ = Params.tree_unflatten(None, [y if i == index else v for i, v in enumerate(values)])
        return jax.jacfwd(field_at(q_))(steady_state(q_))

    y = values[index]
    a, da = jax.jvp(jac_of, (y,), (jnp.ones_like(y),))
    h = hopf_coefficients(field_at(p), x0, a)
    mu1 = jnp.real(jnp.vdot(h.p, da.astype(jnp.complex128) @ h.q))
    return h, mu1


def criticality_flag(base_flag, h, mu1, l1_error):
    """(flag, good) of a criticality evaluation: the boundary's flag where it is not OK,
    DEGENERATE where |l1| <= ``l1_error`` (its error bound), NOT_HOPF where the point is
    not a simple Hopf pair or crosses without transversality (shared by the Note's
    path and the generic one, :mod:`.model`)."""
    ok = base_flag == 0
    hopf = ok & h.hopf & jnp.isfinite(h.l1) & (mu1 != 0)
    degenerate = hopf & ~(jnp.abs(h.l1) > l1_error)
    good = hopf & ~degenerate
    flag = jnp.where(degenerate, int(CriticalityFlag.DEGENERATE),
                     jnp.where(ok & ~good, int(CriticalityFlag.NOT_HOPF), base_flag))
    return flag.astype(jnp.int32), good


@functools.partial(jax.jit, static_argnames=("index",))
def _evaluate(p: Params, value: jax.Array, base_flag: jax.Array, index: int):
    shape = value.shape
    ok = base_flag == 0
    leaves = [jnp.broadcast_to(v, shape) for v in p.tree_flatten()[0]]
    leaves[index] = value
    # Double-where: failed boundary solves evaluate the Note's example instead (not a
    # Hopf point, so the kernel switches to its stand-in matrix; masked afterwards),
    # so NaN never enters a solve or a gradient.
    safe = [jnp.where(ok, v, PAPER[f]) for f, v in zip(FIELDS, leaves)]
    stacked = jnp.stack([v.reshape(-1) for v in safe], axis=-1)
    h, mu1 = jax.vmap(lambda v: _point(v, index))(stacked)
    h = jax.tree.map(lambda v: v.reshape(shape + v.shape[1:]), h)
    mu1 = mu1.reshape(shape)
    cyc = limit_cycle(h.l1, h.omega, mu1, h.q)
    flag, good = criticality_flag(base_flag, h, mu1, h.l1_error)
    # NaN where there is no answer, in the value and in its derivatives (nan_unless):
    # a gradient of a NaN result is NaN, never a finite 0.
    m = lambda v: nan_unless(good, v, leaves)  # noqa: E731
    leaves4 = [v[..., None] for v in leaves]
    return Criticality(
        value=m(value),
        l1=m(h.l1),
        omega=m(h.omega),
        transversality=m(mu1),
        amplitude_coefficient=nan_unless(good[..., None], cyc.amplitude_coefficient, leaves4),
        period=m(cyc.period),
        cycle_side=m(cyc.side),
        supercritical=good & (h.l1 < 0),
        stable_below=jnp.zeros(shape, bool),
        flag=flag,
        l1_error=l1_error_where_hopf(flag, h.l1_error),
    )


def l1_error_where_hopf(flag: jax.Array, error: jax.Array) -> jax.Array:
    """The l1 error bound where a Hopf point was evaluated (OK or DEGENERATE), else NaN."""
    hopf = (flag == CriticalityFlag.OK) | (flag == CriticalityFlag.DEGENERATE)
    return jnp.where(hopf, jax.lax.stop_gradient(error), jnp.nan)


def criticality_at(p: Params, name: str, flag: Any = None) -> Criticality:
    """Criticality at points already on the boundary: field ``name`` of ``p`` holds
    y* (e.g. ``lam = lambda_crit(p)``).  ``flag`` (int, broadcasting) marks points
    known to be bad (non-zero); default all OK where the field is finite.  The result's
    ``stable_below`` is False (unknown here); use :func:`criticality` for a bracket.

    Args:
        p: parameters on the boundary in field ``name``.
        name: the field whose value in ``p`` is y*.
        flag: non-zero marks points known to be bad (broadcasting; default: none).

    Returns:
        :class:`Criticality`.

    Examples:
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> c = tj.criticality_at(p.replace(lam=tj.lambda_crit(p)), "lam")
        >>> print(f"l1 = {float(c.l1):.3e} 1/m², period {float(c.period):.1f} s")
        l1 = 8.573e-14 1/m², period 3088.1 s
    """
    if name not in FIELDS:
        raise ValueError(f"unknown Params field {name!r}; fields are {FIELDS}")
    index = FIELDS.index(name)
    q = p.broadcast()
    value = getattr(q, name)
    if flag is None:
        flag = jnp.where(jnp.isfinite(value), 0, int(CriticalityFlag.INVALID_INPUT))
    flag = jnp.broadcast_to(jnp.asarray(flag, jnp.int32), value.shape)
    return _evaluate(q, value, flag, index=index)


def criticality(
    p: Params, name: str, lo: Any, hi: Any, *, samples: int = DEFAULT_SAMPLES
) -> Criticality:
    """Is the onset of instability on the boundary in field ``name`` benign?

    Finds the boundary value y* in [lo, hi] with :func:`~tetherjax.find_boundary`
    (same arguments, same flags 0-5) and evaluates there the first Lyapunov
    coefficient l1 of the nonlinear Eqs. (1)-(8), the frequency, the transversality and
    the leading-order limit cycle (module docstring; formula in
    ``tetherjax._criticality.lyapunov``).  Batched and jit-compiled like find_boundary;
    ``jax.grad`` of any field (l1 included) is the total derivative along the boundary,
    through find_boundary's implicit-function-theorem derivative of y*.


    Args:
        p, name, lo, hi, samples: as for :func:`find_boundary` (``name`` is the field
            crossed, [lo, hi] its bracket).

    Returns:
        :class:`Criticality`.  ``supercritical`` True (l1 < 0): just past y* the swing
        saturates on a stable cycle of amplitude ≈ ``amplitude_coefficient`` ·
        sqrt(|y − y*|).  False with flag OK (l1 > 0): subcritical — no small cycle past
        y*; the cycle of that amplitude lies on the stable side, is unstable, and bounds
        the largest swing the steady state survives there.

    Examples:
        >>> import tetherjax as tj
        >>> c = tj.criticality(tj.Params.paper(), "lam", 1e-6, 1e-4)      # the onset past λ*
        >>> print(f"λ* = {float(c.value):.6e} 1/m, l1 = {float(c.l1):.3e} 1/m², "
        ...       f"supercritical: {bool(c.supercritical)}, {tj.CriticalityFlag(int(c.flag)).name}")
        λ* = 2.199642e-05 1/m, l1 = 8.573e-14 1/m², supercritical: False, OK
    """
    if name not in FIELDS:
        raise ValueError(f"unknown Params field {name!r}; fields are {FIELDS}")
    b = find_boundary(p, name, lo, hi, samples=samples)
    q = p.broadcast()
    q = jax.tree.map(lambda v: jnp.broadcast_to(v, b.value.shape), q)
    c = _evaluate(q, b.value, b.flag, index=FIELDS.index(name))
    return c._replace(stable_below=b.stable_below & c.ok)
