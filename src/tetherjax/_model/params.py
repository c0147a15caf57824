"""System parameters of Onoda & Watanabe's tethered-subsatellite model, as a JAX pytree.

Only per-unit-mass groups enter the equations (1)-(8) of the Note, so a system is fully
described by seven numbers: the density gradient λ, the tether stiffness per subsatellite
mass EA/m, the drag parameter ρ_s C_D S/m, the orbit radius R, the orbital rate ω, the
Earth's rotation rate Ω and the unstretched tether length l0.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .fields import FIELDS, LONG_NAMES, PAPER, SYMBOLS, UNITS  # noqa: F401  (re-exported)

# Allowed range of each field on its own: (low, high, low_inclusive).  The coupled
# conditions (a tether that can hold the gravity-gradient load, Ω < ω, a trailing
# offset shorter than the tether) are checked by `check_physical`.
_RANGES: dict[str, tuple[float, float, bool]] = {
    "lam": (0.0, math.inf, True),
    "ea_m": (0.0, math.inf, False),
    "rho_cds_m": (0.0, math.inf, True),
    "radius": (0.0, math.inf, False),
    "omega": (0.0, math.inf, False),
    "omega_earth": (-math.inf, math.inf, False),
    "l0": (0.0, math.inf, False),
}


class ParameterError(ValueError):
    """A non-physical parameter value given to a scalar front end.

    Examples:
        >>> import tetherjax as tj
        >>> try:
        ...     tj.Params.paper(ea_m=-1.0)
        ... except tj.ParameterError as exc:
        ...     print(exc)
        ...
        ea_m = -1.0 N/kg (tether stiffness per subsatellite mass EA/m) is outside the allowed range (0, inf) N/kg
    """


class ParameterTypeError(ParameterError, TypeError):
    """A :class:`Params` field that is not a real number or a real array (a string,
    None, a boolean): refused at construction, naming the field.

    Examples:
        >>> import tetherjax as tj
        >>> try:
        ...     tj.Params.paper(lam="abc")
        ... except tj.ParameterTypeError as exc:
        ...     print(type(exc).__name__, isinstance(exc, tj.ParameterError))
        ...
        ParameterTypeError True
    """


def _check_type(name: str, value: Any) -> None:
    """Refuse a field value that is not a real number or a real (float/int) array.

    Strings would fail later inside JAX, None has no meaning, and booleans would
    silently mean 0 or 1 in the field's unit (``ea_m=True`` is not 1 N/kg)."""
    what = None
    if value is None:
        what = "None"
    elif isinstance(value, (bool, np.bool_)):
        what = f"a boolean ({value!r})"
    elif isinstance(value, (str, bytes)):
        what = f"a string ({value!r})"
    elif not isinstance(value, (int, float, np.integer, np.floating)):
        dtype = getattr(value, "dtype", None)
        if dtype is None:
            # Lists and tuples of numbers are fine (JAX converts them); anything
            # else (dicts, objects, strings inside a list) is refused here.
            try:
                dtype = np.asarray(value).dtype
            except (TypeError, ValueError):
                what = f"a {type(value).__name__}"
        if dtype is not None:
            try:
                kind = np.dtype(dtype).kind
            except TypeError:  # e.g. an extended JAX dtype (PRNG keys)
                kind = "V"
            if kind == "b":
                what = "a boolean array"
            elif kind not in "iuf":
                what = f"an array of dtype {dtype}"
    if what is not None:
        raise ParameterTypeError(
            f"Params field {name} ({LONG_NAMES[name]}, {UNITS[name]}) must be a real number "
            f"or an array of real numbers, got {what}"
        )


def _range_text(name: str) -> str:
    lo, hi, inclusive = _RANGES[name]
    left = "[" if inclusive else "("
    return f"{left}{lo:g}, {hi:g})"


def _is_python_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True)
class Params:
    """Parameters of the tethered-subsatellite model (a JAX pytree).

    Every field may be a Python float or an array; fields broadcast together and every
    kernel of tetherjax broadcasts over them and works under ``jit``, ``vmap`` and
    ``grad``.  Built from Python numbers only, the parameters are checked at once and a
    non-physical value raises :class:`ParameterError` naming the field, its value and the
    allowed range.  Array fields are not checked: the kernels return NaN and a ``valid``
    flag of False at the offending points instead.

    Attributes:
        lam: density gradient λ (1/m), Eq. (18): ρ = ρ_s exp(-λ (X - X_s)).
        ea_m: tether axial stiffness per subsatellite mass EA/m (N/kg).
        rho_cds_m: ρ_s C_D S / m at the steady state (1/m).
        radius: orbit radius R of the main satellite (m).
        omega: orbital rate ω (1/s).
        omega_earth: rotation rate Ω of the Earth and its atmosphere (1/s).
        l0: unstretched tether length l0 (m).

    Raises:
        ParameterError: a Python-number field outside its range or a system without a
            steady state, naming the field, its value and the allowed range.
        ParameterTypeError: a field that is not a real number or array.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()                       # the Note's numeric example
        >>> print(p.lam, p.ea_m, p.rho_cds_m)
        0.00015 20.0 2e-09
        >>> grid = tj.Params.paper(lam=jnp.array([1e-5, 1.5e-4])[:, None], ea_m=jnp.array([20.0, 200.0]))
        >>> grid.shape                                  # fields broadcast together
        (2, 2)
        >>> print(tj.is_stable(grid))
        [[ True  True]
         [False  True]]
    """

    lam: Any
    ea_m: Any
    rho_cds_m: Any
    radius: Any = PAPER["radius"]
    omega: Any = PAPER["omega"]
    omega_earth: Any = PAPER["omega_earth"]
    l0: Any = PAPER["l0"]

    fields: ClassVar[tuple[str, ...]] = FIELDS

    def __post_init__(self) -> None:
        values = [getattr(self, f) for f in FIELDS]
        for name, value in zip(FIELDS, values):
            if not isinstance(value, jax.core.Tracer):
                _check_type(name, value)
            if isinstance(value, (list, tuple)):
                # A nested list is data, not a pytree of scalars: one float64 array.
                object.__setattr__(self, name, np.asarray(value, dtype=np.float64))
        values = [getattr(self, f) for f in FIELDS]
        if all(_is_python_number(v) for v in values):
            check_physical(dict(zip(FIELDS, values)))

    # -- pytree protocol: unflattening never re-validates (tracers, gradients, ...). --
    def tree_flatten(self):
        return tuple(getattr(self, f) for f in FIELDS), None

    @classmethod
    def tree_unflatten(cls, aux, children):
        obj = object.__new__(cls)
        for name, value in zip(FIELDS, children):
            object.__setattr__(obj, name, value)
        return obj

    @classmethod
    def paper(cls, **overrides: Any) -> "Params":
        """The Note's numeric example, λ = 1.5e-4 1/m, EA/m = 20 N/kg,
        ρ_s C_D S/m = 2e-9 1/m, R = 6.6e6 m, ω = 1.18e-3 1/s, Ω = 7e-5 1/s, l0 = 1e5 m,
        with any field replaced by a keyword argument."""
        unknown = set(overrides) - set(FIELDS)
        if unknown:
            raise TypeError(f"unknown Params field(s) {sorted(unknown)}; fields are {FIELDS}")
        return cls(**{**PAPER, **overrides})

    def replace(self, **changes: Any) -> "Params":
        """A copy with some fields replaced (like ``NamedTuple._replace``)."""
        unknown = set(changes) - set(FIELDS)
        if unknown:
            raise TypeError(f"unknown Params field(s) {sorted(unknown)}; fields are {FIELDS}")
        return type(self)(**{**self.as_dict(), **changes})

    _replace = replace

    def as_dict(self) -> dict[str, Any]:
        """The fields as a ``{name: value}`` dict."""
        return {f: getattr(self, f) for f in FIELDS}

    @property
    def shape(self) -> tuple[int, ...]:
        """Broadcast shape of all the fields."""
        return tuple(np.broadcast_shapes(*(jnp.shape(getattr(self, f)) for f in FIELDS)))

    def broadcast(self) -> "Params":
        """All fields as float64 arrays of the common broadcast shape.

        float32 input is promoted to float64 here, so that no kernel decides stability
        in single precision: the real parts that matter are 1e-3..1e-5 of the imaginary
        parts.
        """
        arrays = [jnp.asarray(getattr(self, f), dtype=jnp.float64) for f in FIELDS]
        return self.tree_unflatten(None, jnp.broadcast_arrays(*arrays))


def check_physical(values: dict[str, float]) -> None:
    """Raise :class:`ParameterError` unless the scalar parameters describe a system
    with a steady state (see MODEL.md): each field in its range, Ω < ω,
    EA/m > 3 ω² l0 (the tether can hold the gravity-gradient load, Eqs. (10), (12)),
    |Z_s| < l_s (Eq. (13)) and l_s < R."""
    for name in FIELDS:
        value = values[name]
        lo, hi, inclusive = _RANGES[name]
        inside = math.isfinite(value) and (value >= lo if inclusive else value > lo) and value < hi
        if not inside:
            raise ParameterError(
                f"{name} = {value!r} {UNITS[name]} ({LONG_NAMES[name]}) is outside the "
                f"allowed range {_range_text(name)} {UNITS[name]}"
            )
    lam, ea_m, rho, radius, omega, omega_earth, l0 = (values[f] for f in FIELDS)
    if not omega_earth < omega:
        raise ParameterError(
            f"omega_earth = {omega_earth!r} 1/s must be below omega = {omega!r} 1/s: "
            "the subsatellite must move faster than the co-rotating atmosphere"
        )
    load = 3.0 * omega**2 * l0
    if not ea_m > load:
        raise ParameterError(
            f"ea_m = {ea_m!r} N/kg is outside the allowed range ({load:.6g}, inf) N/kg: "
            f"below 3 ω² l0 = {load:.6g} N/kg the tether cannot hold the gravity-gradient "
            "load and there is no steady state (Eqs. (10), (12))"
        )
    l_s = l0 * ea_m / (ea_m - load)
    z_s = rho * radius**2 * (1.0 - omega_earth / omega) ** 2 / 6.0
    if not z_s < l_s:
        rho_max = 6.0 * l_s / (radius**2 * (1.0 - omega_earth / omega) ** 2)
        raise ParameterError(
            f"rho_cds_m = {rho!r} 1/m is outside the allowed range [0, {rho_max:.6g}) 1/m: "
            f"the drag would trail the subsatellite by |Z_s| = {z_s:.6g} m, more than the "
            f"tether length l_s = {l_s:.6g} m (Eqs. (13), (25))"
        )
    if not l_s < radius:
        raise ParameterError(
            f"the stretched tether l_s = {l_s:.6g} m is not shorter than radius = "
            f"{radius!r} m; the model assumes |X/R|, |Z/R| << 1 (Eq. (9))"
        )
