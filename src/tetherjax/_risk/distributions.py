"""Input distributions for risk analysis, all written as maps from standard normal
variates (the Gaussian-copula form).

Every distribution is a JAX pytree with a method ``from_normal(z)`` that turns standard
normal variates z into samples: x = F⁻¹(Φ(z)), F the distribution's CDF and Φ the
standard normal CDF (for Normal and LogNormal that is simply μ + σz and exp(μ + σz),
without the round trip through Φ).  Working in the normal space z has three uses:

* correlation: z = L ε with ε ~ N(0, I) and L the Cholesky factor of a given
  correlation matrix of the z's is a Gaussian copula with the given marginals;
* importance sampling: a shift of ε towards the design point is a change of measure
  whose likelihood ratio is known in closed form (estimators.py);
* derivatives: x depends smoothly on the distribution's parameters at fixed z (the
  reparameterisation that sensitivity.py differentiates).

Distributions built from Python numbers are checked at once: a non-positive width, an
empty interval or an empty sample array raises :class:`RiskInputError` naming the
distribution, the parameter, its value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtr, ndtri


class RiskInputError(ValueError):
    """Bad input to the risk analysis (a distribution, a field name, a correlation, a
    sample count); the message names the input, its value and what is allowed.

    Examples:
        >>> import tetherjax as tj
        >>> try:
        ...     tj.risk({"lamda": tj.Uniform(1e-5, 2e-5)}, samples=1000)
        ... except tj.RiskInputError as exc:
        ...     print(str(exc).split(";")[0])
        ...
        unknown uncertain input 'lamda'
    """


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _f64(x: Any) -> jax.Array:
    return jnp.asarray(x, dtype=jnp.float64)


def _require(ok: bool, cls: str, name: str, value: Any, allowed: str) -> None:
    if not ok:
        raise RiskInputError(f"{cls}: {name} = {value!r} is not allowed; need {allowed}")


class Distribution:
    """Base of the input distributions (see the module docstring)."""

    parameters: ClassVar[tuple[str, ...]] = ()
    continuous: ClassVar[bool] = True

    def tree_flatten(self):
        return tuple(getattr(self, f) for f in self.parameters), None

    @classmethod
    def tree_unflatten(cls, aux, children):
        obj = object.__new__(cls)
        for name, value in zip(cls.parameters, children):
            object.__setattr__(obj, name, value)
        return obj

    def replace(self, **changes: Any) -> "Distribution":
        """A copy with some parameters replaced (no re-validation: for tracers)."""
        unknown = set(changes) - set(self.parameters)
        if unknown:
            raise RiskInputError(
                f"{type(self).__name__} has no parameter(s) {sorted(unknown)}; "
                f"parameters are {', '.join(self.parameters)}")
        values = {f: getattr(self, f) for f in self.parameters}
        values.update(changes)
        return self.tree_unflatten(None, tuple(values[f] for f in self.parameters))

    def from_normal(self, z: jax.Array) -> jax.Array:  # pragma: no cover - abstract
        raise NotImplementedError

    def cdf(self, x: jax.Array) -> jax.Array:  # pragma: no cover - abstract
        raise NotImplementedError

    def describe(self) -> str:
        args = ", ".join(f"{f}={float(getattr(self, f)):.6g}" for f in self.parameters
                         if np.ndim(getattr(self, f)) == 0)
        return f"{type(self).__name__}({args})"


def _checked_scalars(obj: Distribution) -> bool:
    return all(_is_number(getattr(obj, f)) for f in obj.parameters)


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True)
class Uniform(Distribution):
    """Uniform on [low, high] (unit of the field): x = low + (high - low) Φ(z).

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> d = tj.Uniform(1e-5, 3e-5)                 # x = low + (high - low) Φ(z), z standard normal
        >>> print(d.from_normal(jnp.array([-1.0, 0.0, 1.0])), d.cdf(2e-5))
        [1.31731051e-05 2.00000000e-05 2.68268949e-05] 0.5000000000000001
    """

    low: Any
    high: Any
    parameters: ClassVar[tuple[str, ...]] = ("low", "high")

    def __post_init__(self) -> None:
        if _checked_scalars(self):
            _require(math.isfinite(self.low) and math.isfinite(self.high), "Uniform",
                     "low, high", (self.low, self.high), "finite bounds")
            _require(self.high > self.low, "Uniform", "high - low", self.high - self.low,
                     "a positive width (high > low)")

    def from_normal(self, z):
        return _f64(self.low) + (_f64(self.high) - _f64(self.low)) * ndtr(z)

    def cdf(self, x):
        return jnp.clip((x - self.low) / (self.high - self.low), 0.0, 1.0)


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True)
class Normal(Distribution):
    """Normal with mean ``mean`` and standard deviation ``std`` > 0: x = mean + std z.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> d = tj.Normal(2e-5, 2e-6)                  # x = mean + std z
        >>> print(d.from_normal(jnp.array([-1.0, 0.0, 1.0])), d.cdf(2e-5))
        [1.8e-05 2.0e-05 2.2e-05] 0.5
    """

    mean: Any
    std: Any
    parameters: ClassVar[tuple[str, ...]] = ("mean", "std")

    def __post_init__(self) -> None:
        if _checked_scalars(self):
            _require(math.isfinite(self.mean), "Normal", "mean", self.mean, "a finite mean")
            _require(math.isfinite(self.std) and self.std > 0, "Normal", "std", self.std,
                     "a positive, finite standard deviation")

    def from_normal(self, z):
        return _f64(self.mean) + _f64(self.std) * z

    def cdf(self, x):
        return ndtr((x - self.mean) / self.std)


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True)
class LogNormal(Distribution):
    """ln x normal with mean ``mu`` and standard deviation ``sigma`` > 0:
    x = exp(mu + sigma z); the median is exp(mu).  :meth:`from_median` takes the median
    and the geometric standard deviation instead.

    Examples:
        >>> import tetherjax as tj
        >>> d = tj.LogNormal.from_median(2e-5, 1.1)   # median 2e-5, geometric standard deviation 1.1
        >>> print(f"{float(d.from_normal(0.0)):.3g} {float(d.cdf(2e-5)):.3f}")
        2e-05 0.500
    """

    mu: Any
    sigma: Any
    parameters: ClassVar[tuple[str, ...]] = ("mu", "sigma")

    def __post_init__(self) -> None:
        if _checked_scalars(self):
            _require(math.isfinite(self.mu), "LogNormal", "mu", self.mu, "a finite mu")
            _require(math.isfinite(self.sigma) and self.sigma > 0, "LogNormal", "sigma",
                     self.sigma, "a positive, finite sigma")

    @classmethod
    def from_median(cls, median: float, gsd: float) -> "LogNormal":
        """Median and geometric standard deviation (> 1): mu = ln median, sigma = ln gsd."""
        _require(_is_number(median) and median > 0, "LogNormal", "median", median,
                 "a positive median")
        _require(_is_number(gsd) and gsd > 1, "LogNormal", "gsd", gsd,
                 "a geometric standard deviation above 1")
        return cls(math.log(median), math.log(gsd))

    def from_normal(self, z):
        return jnp.exp(_f64(self.mu) + _f64(self.sigma) * z)

    def cdf(self, x):
        return ndtr((jnp.log(x) - self.mu) / self.sigma)


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True)
class TruncatedNormal(Distribution):
    """Normal(mean, std) restricted to [low, high] (either may be ±inf):
    x = mean + std Φ⁻¹(Φ(a) + (Φ(b) - Φ(a)) Φ(z)), a, b the standardised bounds.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> d = tj.TruncatedNormal(2e-5, 2e-6, low=1.5e-5, high=2.5e-5)
        >>> print(d.from_normal(jnp.array([-9.0, 0.0, 9.0])).round(10))    # stays within [low, high]
        [1.5e-05 2.0e-05 2.5e-05]
    """

    mean: Any
    std: Any
    low: Any = -math.inf
    high: Any = math.inf
    parameters: ClassVar[tuple[str, ...]] = ("mean", "std", "low", "high")

    def __post_init__(self) -> None:
        if _checked_scalars(self):
            _require(math.isfinite(self.mean), "TruncatedNormal", "mean", self.mean,
                     "a finite mean")
            _require(math.isfinite(self.std) and self.std > 0, "TruncatedNormal", "std",
                     self.std, "a positive, finite standard deviation")
            _require(self.high > self.low, "TruncatedNormal", "high - low",
                     self.high - self.low, "a positive width (high > low)")
            mass = float(ndtr((self.high - self.mean) / self.std)
                         - ndtr((self.low - self.mean) / self.std))
            _require(mass > 1e-12, "TruncatedNormal", "[low, high]", (self.low, self.high),
                     "an interval holding more than 1e-12 of the normal's mass")

    def from_normal(self, z):
        mean, std = _f64(self.mean), _f64(self.std)
        a = ndtr((_f64(self.low) - mean) / std)
        b = ndtr((_f64(self.high) - mean) / std)
        u = a + (b - a) * ndtr(z)
        x = mean + std * ndtri(u)
        return jnp.clip(x, _f64(self.low), _f64(self.high))

    def cdf(self, x):
        a = ndtr((self.low - self.mean) / self.std)
        b = ndtr((self.high - self.mean) / self.std)
        return jnp.clip((ndtr((x - self.mean) / self.std) - a) / (b - a), 0.0, 1.0)


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True)
class Samples(Distribution):
    """The empirical distribution of user-given samples (1-D array, at least one
    finite value): x = the ⌈n Φ(z)⌉-th smallest sample, i.e. resampling with
    replacement.  Not continuous: importance sampling and sensitivities with respect
    to its values are refused.

    Examples:
        >>> import jax.numpy as jnp
        >>> import numpy as np
        >>> import tetherjax as tj
        >>> d = tj.Samples(np.array([1.8e-5, 2.1e-5, 2.3e-5, 1.9e-5]))    # resampled with replacement
        >>> print(d.from_normal(jnp.array([-2.0, 2.0])))
        [1.8e-05 2.3e-05]
    """

    values: Any
    parameters: ClassVar[tuple[str, ...]] = ("values",)
    continuous: ClassVar[bool] = False

    def __post_init__(self) -> None:
        if isinstance(self.values, jax.core.Tracer):
            return
        v = np.asarray(self.values, dtype=np.float64)
        _require(v.ndim == 1, "Samples", "values.shape", v.shape, "a 1-D array")
        _require(v.size > 0, "Samples", "values", "[]", "at least one sample")
        _require(bool(np.all(np.isfinite(v))), "Samples", "values",
                 f"array with {int(np.sum(~np.isfinite(v)))} non-finite entries",
                 "finite samples")
        object.__setattr__(self, "values", jnp.asarray(np.sort(v)))

    def from_normal(self, z):
        v = _f64(self.values)
        n = v.shape[0]
        idx = jnp.clip(jnp.floor(ndtr(z) * n).astype(jnp.int32), 0, n - 1)
        return v[idx]

    def cdf(self, x):
        v = _f64(self.values)
        return jnp.searchsorted(v, x, side="right") / v.shape[0]

    def describe(self) -> str:
        v = np.asarray(self.values)
        return f"Samples(n={v.size}, min={v.min():.6g}, max={v.max():.6g})"


DISTRIBUTIONS: dict[str, type[Distribution]] = {
    "uniform": Uniform, "normal": Normal, "lognormal": LogNormal,
    "truncated_normal": TruncatedNormal, "samples": Samples,
}
"""Distribution kinds by the name a risk file uses."""


def as_distribution(name: str, value: Any) -> Distribution:
    """A distribution for input ``name``: a :class:`Distribution` as it is, an array
    of samples as :class:`Samples`."""
    if isinstance(value, Distribution):
        return value
    if isinstance(value, (list, tuple, np.ndarray, jax.Array)):
        return Samples(value)
    raise RiskInputError(
        f"{name}: {value!r} is not a distribution; give tj.Uniform, tj.Normal, "
        "tj.LogNormal, tj.TruncatedNormal or an array of samples")


def cholesky_of_correlation(corr: Any, names: tuple[str, ...]) -> np.ndarray:
    """Cholesky factor L (L Lᵀ = C) of the correlation matrix C of the normal variates
    (Gaussian copula), checked: square of the inputs' size, symmetric, unit diagonal,
    entries in [-1, 1], positive definite."""
    d = len(names)
    if corr is None:
        return np.eye(d)
    c = np.asarray(corr, dtype=np.float64)
    order = ", ".join(names)
    if c.shape != (d, d):
        raise RiskInputError(f"correlation has shape {c.shape}; need ({d}, {d}) for the "
                             f"uncertain inputs in order ({order})")
    if not np.all(np.isfinite(c)) or np.max(np.abs(c - c.T)) > 1e-12:
        raise RiskInputError("correlation must be a finite symmetric matrix")
    if np.max(np.abs(np.diag(c) - 1.0)) > 1e-12 or np.max(np.abs(c)) > 1.0:
        raise RiskInputError("correlation must have a unit diagonal and entries in [-1, 1]")
    try:
        return np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        raise RiskInputError("correlation matrix is not positive definite") from None


@jax.tree_util.register_pytree_node_class
class Inputs:
    """The uncertain inputs: names (in order), their distributions and the Cholesky
    factor of their normal variates' correlation (identity: independent)."""

    def __init__(self, names, dists, chol):
        self.names = tuple(names)
        self.dists = tuple(dists)
        self.chol = chol

    def tree_flatten(self):
        return (self.dists, self.chol), self.names

    @classmethod
    def tree_unflatten(cls, names, children):
        return cls(names, *children)

    @property
    def dim(self) -> int:
        return len(self.names)

    @property
    def continuous(self) -> bool:
        return all(d.continuous for d in self.dists)

    def transform(self, eps: jax.Array) -> dict[str, jax.Array]:
        """Samples {name: x} from independent standard normals ``eps`` (..., dim)."""
        z = eps @ _f64(self.chol).T if self.dim > 1 else eps
        return {n: d.from_normal(z[..., i]) for i, (n, d) in enumerate(zip(self.names, self.dists))}
