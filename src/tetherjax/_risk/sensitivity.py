"""Sensitivities dP/dθ of the probability of instability to design inputs θ.

Estimator: a **smoothed indicator** (kernel smoothing of the failure surface).  With
g = ln(λ*/λ) the log stability margin of a sample (unstable ⇔ g < 0),

    P_h(θ) = E[w Φ(-g(x(ε; θ))/h)],        dP_h/dθ = E[w φ(g/h)/h · (-∂g/∂θ)],

Φ the standard normal CDF, h the bandwidth (in units of ln-margin), w the importance
weight (1 for plain Monte Carlo).  Samples without a steady state, or with no stable
λ ≥ 0, count as unstable with derivative zero (they are unstable on an open set).
∂g/∂θ is forward-mode autodiff at fixed normal variates ε (common random numbers): for
a fixed field θ it is -∂ln λ/∂θ + ∂ln λ*/∂θ, the closed-form root of Δ3 = 0
differentiated -- the implicit-function derivative of the boundary; for a
distribution parameter θ it passes through the sample map x(ε; θ) as well.

The smoothing bias is P_h - P = O(h²) for a smooth margin density (the kernel is
symmetric), about (h²/2) f''/f of the density f of g at 0: as h → 0 the estimator
becomes the boundary integral of the density over g = 0 weighted by the boundary's
normal speed.  The variance grows like 1/h, so h is a trade.  With the default
h = 0.02 a narrow margin distribution (ln-margin s.d. 0.18, P ≈ 0.03) still shows 2 %
bias, so the estimate is **Richardson-extrapolated**, (4 D_h - D_2h)/3 from the same
samples, which cancels the h² term (bias O(h⁴); the standard error grows by about a
third).  The tests show the raw bias shrinking as h² against the exact derivative of a
1-D quadrature, the extrapolated one agreeing with it within the noise, and agreement
with central finite differences of the exact-indicator P taken with common random
numbers.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtr

from .distributions import RiskInputError
from .estimators import _weights, check_interval, check_run_options, summarise
from .problem import Problem, check_design_name, make_problem, nominal_fixed_value, verdict
from .sampling import DEFAULT_CHUNK, accumulate, block_normals, blocks_per_chunk

DEFAULT_BANDWIDTH = 0.02


@dataclasses.dataclass(frozen=True)
class Sensitivity:
    """dP/dθ by the smoothed indicator (see the module docstring).

    Attributes:
        names: the design inputs θ.
        values: their values.
        gradient: {name: dP_h/dθ} (per unit of θ).
        std_error: {name: standard error of the gradient estimate}.
        probability: the exact-indicator P at θ (same samples).
        interval: its interval (Wilson or Clopper–Pearson for Monte Carlo, as asked).
        smoothed_probability: P_h (Richardson-extrapolated like the gradient).
        bandwidth: h.
        samples: n.

    Examples:
        >>> import tetherjax as tj
        >>> s = tj.risk_sensitivity({"lam": tj.Uniform(1e-5, 3e-5)}, wrt=["ea_m"], samples=20_000)
        >>> print(f"dP/d(EA/m) = {s.gradient['ea_m']:.2f} per N/kg")   # a stiffer tether lowers the risk
        dP/d(EA/m) = -0.06 per N/kg
    """

    names: tuple[str, ...]
    values: dict[str, float]
    gradient: dict[str, float]
    std_error: dict[str, float]
    probability: float
    interval: tuple[float, float]
    smoothed_probability: float
    bandwidth: float
    samples: int


def _smooth(log_margin, h):
    ok = jnp.isfinite(log_margin)
    return jnp.where(ok, ndtr(-jnp.where(ok, log_margin, 0.0) / h), 1.0)


def _block(problem: Problem, theta: dict, key, shift, h, richardson, j, mask):
    eps = block_normals(key, j, problem.inputs.dim)
    e, w = _weights(eps, shift, mask)

    def per_sample(th):
        q = problem.with_values(th)
        v = verdict(q.params(q.samples(e)))
        return _smooth(v.log_margin, h), _smooth(v.log_margin, 2.0 * h), v.unstable

    out = {}
    s, s2, unstable = per_sample(theta)
    for name in theta:
        tangent = {k: jnp.zeros_like(v) for k, v in theta.items()}
        tangent[name] = jnp.ones_like(theta[name])
        d_h, d_2h = jax.jvp(lambda th: per_sample(th)[:2], (theta,), (tangent,))[1]
        # Richardson: the O(h²) bias terms of bandwidths h and 2h cancel.
        ds = jnp.where(richardson, (4.0 * d_h - d_2h) / 3.0, d_h)
        wd = jnp.where(mask, w * ds, 0.0)
        out["d_" + name] = jnp.sum(wd)
        out["d2_" + name] = jnp.sum(wd * wd)
    fail = unstable & mask
    wf = jnp.where(fail, w, 0.0)
    out.update(count=jnp.sum(fail, dtype=jnp.int64), sw=jnp.sum(wf), sw2=jnp.sum(wf * wf),
               w=jnp.sum(w), w2=jnp.sum(w * w),
               smooth=jnp.sum(jnp.where(mask, w * s, 0.0)),
               smooth2=jnp.sum(jnp.where(mask, w * s2, 0.0)))
    return out


def _traced(problem, theta, key, shift, h, richardson, n, k):
    return accumulate(lambda j, m: _block(problem, theta, key, shift, h, richardson, j, m),
                      n, k)


_traced_jit = jax.jit(_traced, static_argnames=("k",))


def sensitivity_sums(problem: Problem, theta: Mapping[str, float], key, shift, h: float,
                     n: int, chunk_size: int = DEFAULT_CHUNK, richardson: bool = True):
    theta = {k: jnp.float64(v) for k, v in theta.items()}
    return jax.device_get(_traced_jit(problem, theta, key, jnp.asarray(shift, jnp.float64),
                                      jnp.float64(h), jnp.bool_(richardson), jnp.int64(n),
                                      k=blocks_per_chunk(chunk_size, n)))


def evaluate(problem: Problem, names: Sequence[str], values: Mapping[str, float] | None,
             *, samples: int, key, bandwidth: float = DEFAULT_BANDWIDTH,
             confidence: float = 0.95, chunk_size: int = DEFAULT_CHUNK,
             shift: Any = None, method: str = "mc", richardson: bool = True,
             interval: str = "wilson") -> Sensitivity:
    """:func:`risk_sensitivity` on an assembled :class:`Problem`."""
    n = check_run_options(samples, confidence, chunk_size, method)
    interval = check_interval(interval, method)
    if not problem.traceable:
        raise RiskInputError("sensitivities need a traceable (JAX) atmosphere such as "
                             "ExponentialAtmosphere; NRLMSIS runs on the host")
    if not (isinstance(bandwidth, (int, float)) and bandwidth > 0 and math.isfinite(bandwidth)):
        raise RiskInputError(f"bandwidth = {bandwidth!r} must be a positive number")
    for name in names:
        check_design_name(problem, name)
    values = dict(values or {})
    theta = {name: float(values.get(name, nominal_fixed_value(problem, name)))
             for name in names}
    key = jax.random.key(0) if key is None else key
    shift = np.zeros(problem.inputs.dim) if shift is None else np.asarray(shift, np.float64)
    sums = sensitivity_sums(problem, theta, key, shift, bandwidth, n, chunk_size, richardson)
    p, bounds, _, _, _ = summarise(sums, n, confidence, method, interval)
    grad = {k: float(sums["d_" + k]) / n for k in theta}
    se = {k: math.sqrt(max(float(sums["d2_" + k]) / n - grad[k] ** 2, 0.0) / n) for k in theta}
    return Sensitivity(names=tuple(names), values=theta, gradient=grad, std_error=se,
                       probability=p, interval=bounds,
                       smoothed_probability=(
                           (4.0 * float(sums["smooth"]) - float(sums["smooth2"])) / (3.0 * n)
                           if richardson else float(sums["smooth"]) / n),
                       bandwidth=float(bandwidth), samples=n)


def risk_sensitivity(distributions: Mapping[str, Any], fixed: Mapping[str, Any] | None = None,
                     *, wrt: Sequence[str], samples: int = 10**6, key: Any = None,
                     bandwidth: float = DEFAULT_BANDWIDTH, correlation: Any = None,
                     confidence: float = 0.95, chunk_size: int = DEFAULT_CHUNK,
                     richardson: bool = True, system: Any = None,
                     atmosphere: Any = None) -> Sensitivity:
    """dP(unstable)/dθ for design inputs θ (``wrt``): fixed fields (``"ea_m"``; a
    Params field not given takes the Note's value) or distribution parameters
    (``"lam.mu"``, ``"ea_m.high"``).  Smoothed-indicator estimator with bandwidth h
    in ln(λ*/λ), Richardson-extrapolated from h and 2h unless ``richardson=False``
    (module docstring: bias O(h²), O(h⁴) extrapolated; checked against quadrature and
    common-random-number finite differences in the tests).

    Args:
        distributions, fixed, correlation, confidence, chunk_size, system, atmosphere:
            as for :func:`risk`.
        wrt: the design inputs θ: fixed fields or distribution parameters.
        samples: number of samples.
        key: ``jax.random.key`` (default ``jax.random.key(0)``).
        bandwidth: h, in ln(λ*/λ).
        richardson: extrapolate from h and 2h.

    Returns:
        :class:`Sensitivity` (dP/dθ per unit of θ, with standard errors).

    Raises:
        RiskInputError: bad input, named.

    Examples:
        >>> import tetherjax as tj
        >>> s = tj.risk_sensitivity({"lam": tj.Uniform(1e-5, 3e-5)}, wrt=["ea_m"], samples=20_000)
        >>> print(f"dP/d(EA/m) = {s.gradient['ea_m']:.2f} per N/kg")   # a stiffer tether lowers the risk
        dP/d(EA/m) = -0.06 per N/kg
    """
    problem = make_problem(distributions, fixed, correlation, system, atmosphere)
    return evaluate(problem, tuple(wrt), None, samples=samples, key=key,
                    bandwidth=bandwidth, confidence=confidence, chunk_size=chunk_size,
                    richardson=richardson)
