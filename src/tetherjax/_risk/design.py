"""Reliability-based design: the smallest value of a design input θ (EA/m, the
main-satellite altitude, a distribution's location, ...) such that the *upper bound*
of P(unstable) at the chosen confidence is at most a target.

Every evaluation at a trial θ uses the same random stream (common random numbers), so
the estimated upper bound U(θ) is a deterministic, monotone-in-practice function of θ.
The root of ln U(θ) = ln target is found by a safeguarded Newton iteration in ln θ:
the slope comes from the smoothed-indicator sensitivity dP/dθ of sensitivity.py,
chained through the interval's dU/dP (autodiff of the Wilson bound at fixed n; 1 for
the normal interval), and a bracket [a, b] with U(a) > target ≥ U(b) is kept, with
bisection (in ln θ) wherever a Newton step would leave it.  Near the answer the
estimated U is a staircase (one step per sample crossing the boundary), so the
iteration stops once the bracket is narrower than ``rtol``; the answer is its upper
end b, where U ≤ target was verified with the exact indicator.  With a host atmosphere
(NRLMSIS, not traceable) there is no gradient and the search bisects in ln θ.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

import jax
import numpy as np

from .distributions import RiskInputError
from .estimators import check_interval, check_run_options, run
from .intervals import interval as binomial_interval
from .intervals import wilson_interval
from .problem import Problem, check_design_name, make_problem
from .sensitivity import DEFAULT_BANDWIDTH, evaluate


@dataclasses.dataclass(frozen=True)
class Design:
    """Result of :func:`risk_design`.

    Attributes:
        name: the design input θ.
        value: the smallest θ found with upper bound ≤ target (within ``rtol``).
        probability, interval: P(unstable) and its interval at ``value``.
        target, confidence: as asked.
        below: (θ, upper bound) at the bracket's lower end, where the target is missed.
        iterations: evaluations after the two bracket ends.
        history: list of (θ, P, upper bound, dU/dθ) of every evaluation, in order.

    Examples:
        >>> import tetherjax as tj
        >>> d = tj.risk_design({"lam": tj.Uniform(1e-5, 3e-5)}, name="ea_m", target=0.05, lo=20.0, hi=200.0,
        ...                    samples=20_000)
        >>> print(f"EA/m >= {d.value:.0f} N/kg for P <= {d.target} at {d.confidence:.0%}")
        EA/m >= 26 N/kg for P <= 0.05 at 95%
    """

    name: str
    value: float
    probability: float
    interval: tuple[float, float]
    target: float
    confidence: float
    below: tuple[float, float]
    iterations: int
    history: list[tuple[float, float, float, float]]


def _upper_slope(p: float, n: int, confidence: float, method: str) -> float:
    if method != "mc":
        return 1.0
    return float(jax.grad(lambda q: wilson_interval(q * n, n, confidence)[1])(float(p)))


def search(problem: Problem, name: str, target: float, lo: float, hi: float, *,
           samples: int, key, confidence: float = 0.95,
           bandwidth: float = DEFAULT_BANDWIDTH, rtol: float = 1e-3, max_iter: int = 40,
           method: str = "mc", shift: Any = None, interval: str = "wilson") -> Design:
    """:func:`risk_design` on an assembled :class:`Problem`."""
    n = check_run_options(samples, confidence, 2**19, method)
    interval = check_interval(interval, method)
    check_design_name(problem, name)
    if not (isinstance(target, (int, float)) and 0.0 < target < 1.0):
        raise RiskInputError(f"target = {target!r} must be a probability in (0, 1)")
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo < hi):
        raise RiskInputError(f"design bracket for {name}: need finite 0 < lo < hi, got "
                             f"{lo!r}, {hi!r}")
    key = jax.random.key(0) if key is None else key
    history: list[tuple[float, float, float, float]] = []

    def at(theta: float):
        """The exact-indicator upper bound U (for the bracket) and the smoothed one
        U_h with its slope (for Newton: U is a staircase, U_h is smooth)."""
        if not problem.traceable:  # host atmosphere: no gradient, the search bisects
            r = run(problem.with_values({name: theta}), samples=n, key=key, method=method,
                    confidence=confidence, keep=0, shift=shift, interval=interval)
            history.append((theta, r.probability, r.upper, math.nan))
            return r, r.upper, (math.nan, math.nan)
        s = evaluate(problem, (name,), {name: theta}, samples=n, key=key,
                     bandwidth=bandwidth, confidence=confidence, shift=shift, method=method,
                     interval=interval)
        upper = s.interval[1]
        p_h = s.smoothed_probability
        if method == "mc":
            u_h = float(wilson_interval(max(p_h, 0.0) * n, n, confidence)[1])
            if interval != "wilson":  # the smooth Wilson bound, moved onto the one asked
                u_h += upper - float(wilson_interval(s.probability * n, n, confidence)[1])
        else:
            u_h = p_h + (upper - s.probability)
        slope = _upper_slope(max(p_h, 0.0), n, confidence, method) * s.gradient[name]
        history.append((theta, s.probability, upper, slope))
        return s, upper, (u_h, slope)

    s_lo, u_lo, _ = at(lo)
    s_hi, u_hi, smooth_hi = at(hi)
    if u_lo <= target:
        return Design(name, lo, s_lo.probability, s_lo.interval, target, confidence,
                      (lo, u_lo), 0, history)
    if u_hi > target:
        raise RiskInputError(
            f"no {name} in [{lo:g}, {hi:g}] brings the {confidence:.0%} upper bound of "
            f"P(unstable) to {target:g}: it is {u_hi:.3g} at {name} = {hi:g} (widen the "
            f"bracket, or use more samples: with n = {n} the smallest upper bound "
            f"possible is {binomial_interval(0, n, confidence, interval)[1]:.2g})")
    a, b, u_a = math.log(lo), math.log(hi), u_lo
    best = (hi, s_hi, u_hi)
    x, (u_h, slope) = b, smooth_hi
    iterations = 0
    while b - a > rtol and iterations < max_iter:
        iterations += 1
        # Newton on ln U_h(θ) - ln target in ln θ; the slope in ln θ is θ U_h'/U_h.
        cand = math.nan
        if u_h > 0 and math.isfinite(slope) and slope < 0:
            cand = x - (math.log(u_h) - math.log(target)) / (math.exp(x) * slope / u_h)
        if not (a < cand < b):
            cand = 0.5 * (a + b)
        # Once Newton has converged, step just past it to close the bracket.
        if abs(cand - x) < 0.25 * rtol:
            cand = x + (0.5 * rtol if x - a < b - x else -0.5 * rtol)
            if not (a < cand < b):
                cand = 0.5 * (a + b)
        theta = math.exp(cand)
        s, u_c, smooth_c = at(theta)
        if u_c <= target:
            b = cand
            best = (theta, s, u_c)
        else:
            a, u_a = cand, u_c
        x, (u_h, slope) = cand, smooth_c
    theta, s, _ = best
    return Design(name, theta, s.probability, s.interval, target, confidence,
                  (math.exp(a), u_a), iterations, history)


def risk_design(distributions: Mapping[str, Any], fixed: Mapping[str, Any] | None = None,
                *, name: str, target: float, lo: float, hi: float,
                samples: int = 10**6, key: Any = None, confidence: float = 0.95,
                bandwidth: float = DEFAULT_BANDWIDTH, rtol: float = 1e-3,
                correlation: Any = None, system: Any = None, atmosphere: Any = None,
                method: str = "mc", interval: str = "wilson") -> Design:
    """The smallest ``name`` in [lo, hi] whose ``confidence`` upper bound of
    P(unstable) is at most ``target``, by a gradient-based (Newton, safeguarded)
    search with common random numbers (see the module docstring).  ``name`` is a
    fixed field (``"ea_m"``; Params fields not given take the Note's values, or with a
    system: ``"ea"``, ``"altitude"``, ...) or a distribution parameter
    (``"ea_m.mu"``).  Assumes U decreases with ``name`` in the bracket.  ``interval``:
    the Monte Carlo interval whose upper bound U is held to the target, "wilson" or
    "clopper-pearson" (the Newton slope uses the smooth Wilson bound either way; the
    accepted answer is checked with the one asked for).

    Args:
        distributions, fixed, correlation, system, atmosphere, method: as for :func:`risk`.
        name: the design input θ (a fixed field, a System input with ``system``, or a
            distribution parameter such as ``"ea_m.mu"``).
        target: the largest acceptable P(unstable).
        lo, hi: the bracket of θ searched (its unit); the upper bound at ``hi`` must meet
            the target.
        samples: samples per evaluation (common random numbers across evaluations).
        key: ``jax.random.key`` (default ``jax.random.key(0)``).
        confidence: of the upper bound held to the target.
        bandwidth: of the smoothed indicator behind the Newton slope (in ln(λ*/λ)).
        rtol: relative precision of θ.
        interval: "wilson" or "clopper-pearson".

    Returns:
        :class:`Design`.

    Raises:
        RiskInputError: bad input, or a bracket whose upper end misses the target.

    Examples:
        >>> import tetherjax as tj
        >>> d = tj.risk_design({"lam": tj.Uniform(1e-5, 3e-5)}, name="ea_m", target=0.05, lo=20.0, hi=200.0,
        ...                    samples=20_000)
        >>> print(f"EA/m >= {d.value:.0f} N/kg for P <= {d.target} at {d.confidence:.0%}")
        EA/m >= 26 N/kg for P <= 0.05 at 95%
    """
    problem = make_problem(distributions, fixed, correlation, system, atmosphere)
    shift = None
    if method == "importance":
        from .estimators import design_point

        shift, _ = design_point(problem)
    return search(problem, name, target, lo, hi, samples=samples, key=key,
                  confidence=confidence, bandwidth=bandwidth, rtol=rtol, method=method,
                  shift=shift, interval=interval)
