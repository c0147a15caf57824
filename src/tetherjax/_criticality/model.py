"""Criticality of a generic :class:`~tetherjax.Model`'s Hopf boundary:
``model.criticality(p, name, lo, hi)``.

The boundary comes from the model's own solve (:meth:`tetherjax.Model.find_boundary`,
which reports whether it found a Hopf or a fold point and carries implicit-function
gradients); the first Lyapunov coefficient and the limit cycle come from
:func:`tetherjax.model_criticality` at that value, point by point.  The result is the
Note's :class:`~tetherjax.Criticality`, with the same flags: the boundary solve's 0-5,
and ``NOT_HOPF`` where the crossing is a fold or not a simple Hopf pair.  Where there is
no answer every float is NaN, its derivatives too.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from .._boundary.model_search import BoundaryKind
from .._model.masking import nan_unless
from .generic import model_criticality
from .hopf import Criticality, CriticalityFlag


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
        point = model_criticality(
            model.vector_field, lambda a: model.equilibrium(a).state, args, name, v)
        return point

    h = jax.vmap(one)(flat, value.reshape(-1))
    h = jax.tree.map(lambda v: v.reshape(shape + v.shape[1:]), h)
    good = ok & h.hopf & jnp.isfinite(h.l1) & (h.l1 != 0)
    flag = jnp.where((b.flag == 0) & ~good, int(CriticalityFlag.NOT_HOPF), b.flag).astype(jnp.int32)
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
    )
