"""Criticality of a generic :class:`~tetherjax.Model`'s Hopf boundary:
``model.criticality(p, name, lo, hi)``.

The boundary comes from the model's own solve (:meth:`tetherjax.Model.find_boundary`,
which reports whether it found a Hopf or a fold point and carries implicit-function
gradients); the first Lyapunov coefficient and the limit cycle come from
:func:`tetherjax.model_criticality` at that value, point by point.  The result is the
Note's :class:`~tetherjax.Criticality`, with the same flags: the boundary solve's 0-5,
``NOT_HOPF`` where the crossing is a fold or not a simple Hopf pair, and ``DEGENERATE``
where l1 = 0 within its error bound (the rounding of its sum, and |dl1/dα| times the
boundary value's tolerance).  Where there is no answer every float is NaN, its
derivatives too.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp

from .._boundary.model_search import BoundaryKind
from .._model.masking import nan_unless
from .generic import model_criticality
from .hopf import Criticality, l1_error_where_hopf, criticality_flag


def criticality(model: Any, p: Any, name: str, lo: Any, hi: Any, **kw: Any) -> Criticality:
    """The Hopf point of ``model`` in parameter ``name`` within [lo, hi] and its
    criticality (l1 < 0: supercritical, a small stable cycle on the unstable side).

    Args:
        model: a :class:`~tetherjax.Model`.
        p: its parameters (``model.params(...)``); leaves broadcast together.
        name: the parameter to cross.
        lo, hi: the bracket, as for :meth:`~tetherjax.Model.find_boundary` (``kw`` too).

    Returns:
        :class:`~tetherjax.Criticality` of the broadcast shape (``amplitude_coefficient``
        has the state axis last, in the model's state units).
    """
    b = model.find_boundary(p, name, lo, hi, **kw)
    return _at_boundary(model, name, p, b, lo, hi)


@functools.partial(jax.jit, static_argnums=(0, 1))
def _at_boundary(model: Any, name: str, p: Any, b: Any, lo: Any, hi: Any) -> Criticality:
    """The criticality at the boundary ``b`` found in [lo, hi]: one compiled program
    (run op by op, its hundreds of small operations compiled one at a time took 3x
    the program's own compile time: 30 s against 10 s for the Note's model)."""
    shape = jnp.shape(b.value)
    ok = (b.flag == 0) & (b.kind == int(BoundaryKind.HOPF))
    names = list(p.keys())
    leaves = {n: jnp.broadcast_to(jnp.asarray(p[n], dtype=jnp.float64), shape) for n in names}
    # Double where: points without a Hopf boundary are evaluated at the model's default
    # parameters (the engine's harmless point, as in its Newton solve), then masked, so
    # that neither NaN nor a singular point (a fold: the steady state's implicit
    # derivative would be a singular linear solve, which lineax refuses by raising)
    # enters a solve.
    value = jnp.where(ok, b.value, model.defaults[name])
    flat = {n: jnp.where(ok, v, model.defaults[n]).reshape(-1) for n, v in leaves.items()}

    def one(values, v):
        args = p.replace(**values)

        def at(y):
            return model_criticality(
                model.vector_field, lambda a: model.equilibrium(a).state, args, name, y)

        # dl1/dα* with the point: l1 is known only as well as α* is.
        point, tangent = jax.jvp(at, (v,), (jnp.ones_like(v),))
        return point, tangent.l1

    h, dl1 = jax.vmap(one)(flat, value.reshape(-1))
    h = jax.tree.map(lambda v: v.reshape(shape + v.shape[1:]), h)
    # The error bound of l1: its rounding, and the boundary value's own uncertainty
    # (the solve stops within 2 eps |α*| + eps 2⁻²⁰ |hi - lo|, tetherjax._boundary.search)
    # times |dl1/dα|.  Van der Pol as x' = y, y' = μ(1 - x²)y - x has l1 ∝ -μ: 0 at
    # μ* = 0, which the solve gives as ~1e-32, whence l1 ~ -1e-33 was reported "OK".
    eps = jnp.finfo(jnp.float64).eps
    width = jnp.abs(jnp.asarray(hi, jnp.float64) - jnp.asarray(lo, jnp.float64))
    d_value = 2.0 * eps * jnp.abs(value) + eps * 2.0**-20 * width
    error = h.l1_error + jnp.abs(jax.lax.stop_gradient(dl1.reshape(shape))) * d_value
    flag, good = criticality_flag(b.flag, h._replace(hopf=ok & h.hopf), h.transversality, error)
    inputs = list(leaves.values())
    m = lambda x: nan_unless(good, x, inputs, b.value)  # noqa: E731
    return Criticality(
        value=m(b.value),
        l1=m(h.l1),
        omega=m(h.omega),
        transversality=m(h.transversality),
        amplitude_coefficient=nan_unless(good[..., None], h.amplitude_coefficient,
                                         [v[..., None] for v in inputs]),
        period=m(h.period),
        cycle_side=m(h.cycle_side.astype(jnp.float64)),
        supercritical=good & (h.l1 < 0),
        stable_below=b.stable_below & good,
        flag=flag,
        l1_error=l1_error_where_hopf(flag, error),
    )
