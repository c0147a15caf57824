"""A user's model for the generic engine: a vector field f(t, x, p), its named
parameters, and optionally declared structure (a closed-form equilibrium, parameters
that enter the characteristic polynomial linearly).

The engine's data flow is the Note's, made general:

    Model -> equilibrium (_equilibrium/newton.py) -> Jacobian (_linearisation/jacobian.py)
          -> characteristic polynomial (_spectrum/polynomial.py)
          -> Hurwitz test (_stability/hurwitz.py) and roots (_spectrum/roots.py)
          -> boundary (_boundary/model_search.py) -> sweep (_sweep/model_sweep.py)

Every kernel is written for one parameter point and vmapped over the flattened batch
(:func:`pointwise`), so a user's vector field only has to handle a single state
vector, as diffrax's vector fields do.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .params import ParameterError

from .parameters import (  # noqa: F401  (re-exported)
    ModelParams,
    Range,
    _inside,
    _is_python_number,
    _range_text,
    out_of_range,
    pointwise,
)


def _is_real_array(value: Any) -> bool:
    """An array (NumPy, JAX, a tracer, a list of numbers) of integers or floats."""
    dtype = getattr(value, "dtype", None)
    if dtype is None:
        try:
            dtype = np.asarray(value).dtype
        except (TypeError, ValueError):
            return False
    return np.dtype(dtype).kind in "fiu"


class Model:
    """A dynamical system dx/dt = f(t, x, p) for the generic stability engine.

    Args:
        name: a short name (labels, messages, sweep files).
        vector_field: ``f(t, x, p) -> dx/dt`` for ONE state vector ``x`` of shape (n,)
            and scalar parameters ``p`` (a :class:`ModelParams`, indexable ``p["r"]``);
            diffrax's convention, autonomous (``t`` is passed as 0).
        parameters: ``{name: default}``, the parameters in order.
        initial_guess: ``p -> x0``, where the damped Newton solve for the steady state
            starts (see :mod:`tetherjax._equilibrium.newton`).
        equilibrium: ``p -> x_s`` or ``p -> (x_s, valid)``, the steady state in closed
            form; used instead of Newton where given.
        units: ``{parameter: unit}`` (text; default "1").
        ranges: ``{parameter: (lo, hi)}`` or ``(lo, hi, low_inclusive)``, the allowed
            values (default: any finite value).  Scalar :meth:`params` outside raise
            :class:`~tetherjax.ParameterError`; batches give NaN and ``valid`` False.
        state_names: names of the n state components (default x0, x1, ...).
        linear: parameters that enter the characteristic polynomial linearly (declared
            structure, e.g. the Note's λ): a sweep over such an axis computes the
            polynomial once per point of the other axes and its linear part by one
            forward-mode derivative.  Declared, not checked per point.
        check: optional ``check(values: dict[str, float])`` raising ParameterError for
            coupled conditions on scalar parameters (e.g. the Note's existence domain).
        description: one line for documentation and Dataset attributes.
        kernels: ``{"is_stable" | "growth_rate" | "eigenvalues": p -> array}``, batch
            kernels in closed form that replace the generic ones (declared
            structure: the Note's model declares the fast path's).  They serve the
            model's own methods; boundaries, criticality and sweeps run the generic
            kernels (whose bits do not depend on the batch's shape).  Each must take a
            :class:`ModelParams` of any shape and keep the generic conventions:
            False or NaN where the point is not valid, eigenvalues by decreasing real
            part (a conjugate pair: Im > 0 first).

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> def field(t, x, p):                     # the Hopf normal form; stable for mu < 0
        ...     r2 = x[0] ** 2 + x[1] ** 2
        ...     return jnp.array([p["mu"] * x[0] - x[1] - x[0] * r2, x[0] + p["mu"] * x[1] - x[1] * r2])
        ...
        >>> model = tj.Model("hopf", field, {"mu": -1.0}, equilibrium=lambda p: jnp.zeros(2))
        >>> p = model.params(mu=-0.5)
        >>> print(model.eigenvalues(p), bool(model.is_stable(p)))
        [-0.5+1.j -0.5-1.j] True
        >>> b = model.find_boundary(p, "mu", -1.0, 1.0)
        >>> print(f"{abs(float(b.value)):.6f}", tj.BoundaryKind(int(b.kind)).name)   # mu* = 0
        0.000000 HOPF
    """

    def __init__(
        self,
        name: str,
        vector_field: Callable[..., jax.Array],
        parameters: Mapping[str, float],
        *,
        initial_guess: Callable[[ModelParams], jax.Array] | None = None,
        equilibrium: Callable[[ModelParams], Any] | None = None,
        units: Mapping[str, str] | None = None,
        ranges: Mapping[str, Range] | None = None,
        state_names: Sequence[str] | None = None,
        linear: Sequence[str] = (),
        check: Callable[[dict[str, float]], None] | None = None,
        description: str = "",
        kernels: Mapping[str, Callable[[ModelParams], jax.Array]] | None = None,
    ) -> None:
        if not callable(vector_field):
            raise TypeError("vector_field must be a callable f(t, x, p)")
        if initial_guess is None and equilibrium is None:
            raise TypeError("give initial_guess= (Newton starts there) or equilibrium= (closed form)")
        if not parameters:
            raise ValueError("a model needs at least one parameter")
        self.name = str(name)
        self.vector_field = vector_field
        self.defaults = {str(k): float(v) for k, v in parameters.items()}
        self.names: tuple[str, ...] = tuple(self.defaults)
        self.initial_guess = initial_guess
        self.closed_form = equilibrium
        self.units = {n: "1" for n in self.names} | dict(units or {})
        self.ranges: dict[str, Range] = {n: (-math.inf, math.inf) for n in self.names} | {
            k: tuple(v) for k, v in (ranges or {}).items()  # type: ignore[misc]
        }
        self.linear = tuple(linear)
        self.check = check
        self.description = description
        self.kernels = dict(kernels or {})
        unknown_kernels = set(self.kernels) - set(KERNELS)
        if unknown_kernels:
            raise ValueError(f"kernels names unknown kernel(s) {sorted(unknown_kernels)}; declare any of {KERNELS}")
        for group, label in ((self.units, "units"), (self.ranges, "ranges")):
            extra = set(group) - set(self.names)
            if extra:
                raise ValueError(f"{label} name unknown parameter(s) {sorted(extra)} of {self.name!r}")
        unknown_linear = set(self.linear) - set(self.names)
        if unknown_linear:
            raise ValueError(f"linear names unknown parameter(s) {sorted(unknown_linear)}")
        defaults = ModelParams(self, self.defaults)
        start = self.closed_form if self.closed_form is not None else self.initial_guess
        shape = jax.eval_shape(lambda q: _state_only(start(q)), defaults)
        if len(shape.shape) != 1:
            raise ValueError(f"the steady state of {self.name!r} must be a 1-D state vector, got shape {shape.shape}")
        self.n_states = int(shape.shape[0])
        self.state_names = tuple(state_names) if state_names else tuple(f"x{i}" for i in range(self.n_states))
        if len(self.state_names) != self.n_states:
            raise ValueError(f"state_names has {len(self.state_names)} names for {self.n_states} states")

    # Hash and compare by identity: a Model is static data of jitted kernels.
    __hash__ = object.__hash__

    def __repr__(self) -> str:
        return f"Model({self.name!r}, n={self.n_states}, parameters={self.names})"

    # ---------------------------------------------------------------- parameters
    def params(self, **values: Any) -> ModelParams:
        """The parameters with defaults for those not given.  Built from Python
        numbers only, they are checked at once (ranges, then ``check``) and a value
        outside raises :class:`~tetherjax.ParameterError` naming it; arrays are not
        checked (the kernels return NaN and ``valid`` False there)."""
        unknown = set(values) - set(self.names)
        if unknown:
            raise TypeError(
                f"unknown parameter(s) {sorted(unknown)} of model {self.name!r}; "
                f"parameters are {', '.join(self.names)}"
            )
        for name, value in values.items():
            if not (_is_python_number(value) or _is_real_array(value)):
                raise ParameterError(
                    f"{name} = {value!r} is not a real number or an array of real numbers "
                    f"(model {self.name!r})"
                )
        merged = {**self.defaults, **values}
        if all(_is_python_number(v) for v in merged.values()):
            self.check_scalar(merged)
        return ModelParams(self, merged)

    def check_scalar(self, values: Mapping[str, float]) -> None:
        """Raise :class:`~tetherjax.ParameterError` for a scalar value outside its range."""
        for name in self.names:
            value = float(values[name])
            if not bool(_inside(value, self.ranges[name], np)):
                raise ParameterError(out_of_range(name, value, self.units[name], self.ranges[name], self.name))
        if self.check is not None:
            self.check({n: float(values[n]) for n in self.names})

    def inputs_valid(self, p: ModelParams) -> jax.Array:
        """Pointwise: every parameter finite and inside its range."""
        p = p.broadcast()
        ok = jnp.ones(p.shape, dtype=bool)
        for name in self.names:
            ok = ok & _inside(p[name], self.ranges[name], jnp)
        return ok

    # ---------------------------------------------------------------- pipeline
    def equilibrium(self, p: ModelParams):
        """The steady state: :class:`~tetherjax._equilibrium.newton.ModelEquilibrium`
        ``(state (..., n), valid (...))``."""
        from .._equilibrium.newton import equilibrium

        return equilibrium(self, p)

    def jacobian(self, p: ModelParams) -> jax.Array:
        """∂f/∂x at the steady state, (..., n, n), by forward-mode autodiff."""
        from .._linearisation.jacobian import jacobian

        return jacobian(self, p)

    def characteristic_polynomial(self, p: ModelParams) -> jax.Array:
        """det(s I - J), (..., n + 1), highest power first (leading 1)."""
        from .._spectrum.polynomial import model_polynomial

        return model_polynomial(self, p)

    def eigenvalues(self, p: ModelParams) -> jax.Array:
        """Eigenvalues of the Jacobian (..., n) by decreasing real part: the roots of
        the characteristic polynomial up to 12 states, LAPACK's beyond (or the
        declared kernel)."""
        if "eigenvalues" in self.kernels:
            return self.kernels["eigenvalues"](p)
        from .._spectrum.roots import model_eigenvalues

        return model_eigenvalues(self, p)

    def growth_rate(self, p: ModelParams) -> jax.Array:
        """Largest real part of the eigenvalues (1/time); NaN where invalid."""
        if "growth_rate" in self.kernels:
            return self.kernels["growth_rate"](p)
        from .._spectrum.roots import model_growth_rate

        return model_growth_rate(self, p)

    def is_stable(self, p: ModelParams) -> jax.Array:
        """Asymptotic stability: the Routh-Hurwitz test of the characteristic
        polynomial up to 12 states (exact, no eigenvalues), the sign of the largest
        real part of LAPACK's eigenvalues beyond (or the declared kernel)."""
        if "is_stable" in self.kernels:
            return self.kernels["is_stable"](p)
        from .._stability.hurwitz import model_is_stable

        return model_is_stable(self, p)

    def boundary_function(self, p: ModelParams, kind: str = "hopf") -> jax.Array:
        """The boundary test function: Δ_{n-1} (``"hopf"``) or a_n (``"fold"``) of the
        scaled characteristic polynomial; positive on the stable side."""
        from .._stability.hurwitz import model_test_function

        return model_test_function(self, p, kind)

    def find_boundary(self, p: ModelParams, name: str, lo: Any, hi: Any, **kw: Any):
        """The value of parameter ``name`` in [lo, hi] where stability changes, with
        its kind (hopf or fold) and IFT gradients; see
        :func:`tetherjax._boundary.model_search.find_boundary`."""
        from .._boundary.model_search import find_boundary

        return find_boundary(self, p, name, lo, hi, **kw)

    def boundary_curve(self, p: ModelParams, x: str, y: str, x_values: Any, **kw: Any):
        """The boundary y*(x) for many x at once; see
        :func:`tetherjax._boundary.model_search.boundary_curve`."""
        from .._boundary.model_search import boundary_curve

        return boundary_curve(self, p, x, y, x_values, **kw)

    def criticality(self, p: ModelParams, name: str, lo: Any, hi: Any, **kw: Any):
        """The Hopf point in ``name`` within [lo, hi] and its first Lyapunov coefficient,
        frequency, transversality and predicted limit cycle; see
        :func:`tetherjax._criticality.model.criticality`."""
        from .._criticality.model import criticality

        return criticality(self, p, name, lo, hi, **kw)


    def continue_equilibria(self, p: ModelParams, name: str, lo: float, hi: float, **kw: Any):
        """The branch of steady states in parameter ``name`` from ``lo`` while in
        [lo, hi], through folds, with folds and Hopf points located (pseudo-arclength
        continuation); see :func:`tetherjax._continuation.equilibria.continue_equilibria`."""
        from .._continuation.equilibria import continue_equilibria

        return continue_equilibria(self, p, name, lo, hi, **kw)


    def continue_hopf(self, p: ModelParams, mu: str, nu: str, nu_lo: float, nu_hi: float, **kw: Any):
        """The curve of Hopf points in (``mu``, ``nu``) from the Hopf point in ``mu`` at
        ``nu = nu_lo``, with l1 along it and its Bautin points; see
        :func:`tetherjax._continuation.hopf_curve.continue_hopf` (``mu_lo=``,
        ``mu_hi=`` are required)."""
        from .._continuation.hopf_curve import continue_hopf

        return continue_hopf(self, p, mu, nu, nu_lo, nu_hi, **kw)


KERNELS = ("is_stable", "growth_rate", "eigenvalues")
"""The batch kernels a model may declare in closed form (``Model(kernels=...)``)."""


def _state_only(result: Any) -> jax.Array:
    """The state of an equilibrium function's result, ``x_s`` or ``(x_s, valid)``."""
    return result[0] if isinstance(result, tuple) else result

