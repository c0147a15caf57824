"""A generic model's parameters: the broadcasting pytree :class:`ModelParams`, its range
checks, and :func:`pointwise`, which runs a one-point kernel over a batch.  Every stage of
the generic engine imports these; :class:`~tetherjax.Model` itself (``model.py``) imports the
stages lazily, so this module never imports a stage: no import cycle."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np

from .._numerics.tiles import map_tiles
from .params import ParameterError

if TYPE_CHECKING:  # pragma: no cover
    from .model import Model

Range = tuple[float, float] | tuple[float, float, bool]


def _is_python_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _range_text(rng: Range) -> str:
    lo, hi = rng[0], rng[1]
    low_inclusive = rng[2] if len(rng) > 2 else True
    return f"{'[' if low_inclusive else '('}{lo:g}, {hi:g}{']' if math.isfinite(hi) else ')'}"


def out_of_range(name: str, value: float, unit: str, rng: Range, model: str) -> str:
    """The message for a model parameter's value outside its declared range, each
    number with its unit (none where dimensionless)."""
    from .fields import with_unit

    return (f"{with_unit(f'{name} = {value!r}', unit)} is outside the allowed range "
            f"{with_unit(_range_text(rng), unit)} (model {model!r})")


def _inside(value, rng: Range, xp=np):
    """Elementwise: finite and inside the range (low end open where declared)."""
    lo, hi = rng[0], rng[1]
    low_inclusive = rng[2] if len(rng) > 2 else True
    above = value >= lo if low_inclusive else value > lo
    return xp.isfinite(value) & above & (value <= hi)


@jax.tree_util.register_pytree_node_class
class ModelParams:
    """The parameters of a :class:`Model`, a JAX pytree: one leaf per parameter, in the
    model's order, each a float or an array; the leaves broadcast together.  Index it
    like a dict (``p["r"]``).  The model rides along as static data, so ``jit``,
    ``vmap`` and ``grad`` see only the values.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> def field(t, x, p):                     # the Hopf normal form; stable for mu < 0
        ...     r2 = x[0] ** 2 + x[1] ** 2
        ...     return jnp.array([p["mu"] * x[0] - x[1] - x[0] * r2, x[0] + p["mu"] * x[1] - x[1] * r2])
        ...
        >>> model = tj.Model("hopf", field, {"mu": -1.0}, equilibrium=lambda p: jnp.zeros(2))
        >>> p = model.params(mu=jnp.array([-0.5, 0.5]))               # a batch of two points
        >>> print(p["mu"], model.is_stable(p))
        [-0.5  0.5] [ True False]
    """

    __slots__ = ("model", "_values")

    def __init__(self, model: "Model", values: Mapping[str, Any]) -> None:
        self.model = model
        self._values = {name: values[name] for name in model.names}

    # -- pytree protocol: unflattening never re-validates --
    def tree_flatten(self):
        return tuple(self._values[n] for n in self.model.names), self.model

    @classmethod
    def tree_unflatten(cls, model, children):
        obj = object.__new__(cls)
        obj.model = model
        obj._values = dict(zip(model.names, children))
        return obj

    def __getitem__(self, name: str):
        try:
            return self._values[name]
        except KeyError:
            raise KeyError(
                f"unknown parameter {name!r} of model {self.model.name!r}; "
                f"parameters are {', '.join(self.model.names)}"
            ) from None

    def keys(self):
        return self._values.keys()

    def as_dict(self) -> dict[str, Any]:
        return dict(self._values)

    def replace(self, **changes: Any) -> "ModelParams":
        """A copy with some values replaced (not re-validated)."""
        unknown = set(changes) - set(self.model.names)
        if unknown:
            raise TypeError(
                f"unknown parameter(s) {sorted(unknown)} of model {self.model.name!r}; "
                f"parameters are {self.model.names}"
            )
        return ModelParams.tree_unflatten(self.model, [changes.get(n, self._values[n]) for n in self.model.names])

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(np.broadcast_shapes(*(jnp.shape(v) for v in self._values.values())))

    def broadcast(self) -> "ModelParams":
        """Every value as a float64 array of the common shape."""
        arrays = [jnp.asarray(v, dtype=jnp.float64) for v in self.tree_flatten()[0]]
        return ModelParams.tree_unflatten(self.model, jnp.broadcast_arrays(*arrays))

    def __repr__(self) -> str:
        body = ", ".join(f"{n}={v!r}" for n, v in self._values.items())
        return f"{self.model.name}.params({body})"

def pointwise(fn: Callable[[ModelParams], Any], p: ModelParams, *, loops: bool = True) -> Any:
    """Apply a one-point kernel ``fn(scalar params) -> pytree`` to every point of
    ``p`` (vmapped over the flattened broadcast batch), keeping the batch shape as the
    leading axes of every output leaf.

    Where ``fn`` iterates (``loops``: a Newton steady state, root iterations) the batch
    runs tile by tile (:func:`~tetherjax._numerics.tiles.map_tiles`), so that each
    tile's loops stop when its own points are done, not at the whole batch's slowest
    point (2-3.6x faster, measured); a loop-free ``fn`` (``loops=False``) is one
    vmapped call, which the tiles would only slow down (~10 %)."""
    p = p.broadcast()
    shape = p.shape
    flat = jax.tree.map(lambda v: v.reshape(-1), p)
    out = map_tiles(jax.vmap(fn), flat) if loops else jax.vmap(fn)(flat)
    return jax.tree.map(lambda v: v.reshape(shape + v.shape[1:]), out)
