"""Estimators of P(unstable): plain Monte Carlo with a Wilson score (default) or
Clopper–Pearson interval, and importance sampling shifted to the design point for tails down to 1e-6 and below.

Both are one estimator: samples ε ~ N(s, I) in the independent-normal space of the
inputs (see distributions.py), each weighted by the likelihood ratio

    w(ε) = φ(ε)/φ(ε - s) = exp(-s·(ε - s) - |s|²/2),

and P = E[w 1{unstable}].  Plain Monte Carlo is the shift s = 0 (w = 1 exactly, so the
weighted sums are exact integer counts).  Importance sampling puts s at the design
point u* -- the most probable unstable point, the point of the failure surface
g(u) = ln(λ*/λ) = 0 nearest the origin -- found by the HL-RF iteration (Hasofer-Lind,
Rackwitz-Fiessler) with the gradients of the closed-form λ* (``jax.grad``; implicit in
Δ3 = 0).  About half the shifted samples are then unstable, so the relative error at
P = 1e-6 is a few per cent with 1e5 samples instead of needing 1e9.

Intervals (confidence 95 % by default):

* Monte Carlo: the **Wilson score interval** of the binomial count (Wilson 1927), or
  with ``interval="clopper-pearson"`` the exact **Clopper–Pearson** interval, whose
  coverage is at least the confidence for every P (intervals.py); both coverages are
  measured in the tests over repeated seeds;
* importance sampling: the normal-approximation interval P ± z σ̂/√n from the
  sample variance of w 1{unstable} (clipped at 0), with the effective sample size
  (Σw)²/Σw² reported beside it.  It is valid only if the failure domain is found from
  the design point: with several separate unstable regions, check against Monte Carlo.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtri

from .distributions import RiskInputError
from .intervals import INTERVALS, interval as binomial_interval, wilson_interval
from .problem import Problem, make_problem, verdict
from .sampling import (BLOCK, DEFAULT_CHUNK, accumulate, block_mask, block_normals,
                       blocks_per_chunk, n_blocks)

HIST_LOG10_RANGE = (-3.0, 3.0)
"""Range of log10(λ*/λ) covered by the margin histogram (under/overflow bins beside)."""
HIST_BINS = 600
METHODS = ("mc", "importance")
MAX_SAMPLES = 10**12


@dataclasses.dataclass(frozen=True)
class Risk:
    """P(unstable) and what it rests on.

    Attributes:
        probability: estimate of P(unstable) (samples without a steady state count as
            unstable).
        interval: (low, high), the ``confidence`` interval of P: for Monte Carlo the
            Wilson score interval (default) or the Clopper–Pearson interval, as asked;
            for importance sampling the normal approximation.
        interval_method: "wilson", "clopper-pearson" or "normal": which one
            ``interval`` is.
        confidence: e.g. 0.95.
        samples: number of samples n.
        unstable_samples: unstable samples drawn (under the shifted density for
            importance sampling).
        no_steady_state: fraction of samples (weighted) without a steady state.
        std_error: standard error of ``probability``.
        effective_samples: (Σw)²/Σw² (n for Monte Carlo).
        margin: λ*/λ of the first ``keep`` plain Monte Carlo samples (NaN: no steady
            state), numpy array.
        histogram_edges: edges of the log10(λ*/λ) bins (HIST_BINS + 1).
        histogram: weighted fraction of samples per bin, with an underflow bin first,
            an overflow bin and a no-steady-state bin last (HIST_BINS + 3; sums to 1
            for Monte Carlo, ≈ 1 for importance sampling).
        method: "mc" or "importance".
        shift: the importance-sampling shift in the normal space (zeros for MC).
        design_point: the inputs at the shift (``{name: value}``), importance sampling.
        beta: reliability index |u*| (importance sampling; P ≈ Φ(-β) for a flat
            failure surface).
        names: the uncertain inputs, in order.

    Examples:
        >>> import tetherjax as tj
        >>> r = tj.risk({"lam": tj.Uniform(1e-5, 3e-5)}, samples=20_000)
        >>> print(f"P = {r.probability:.3f} [{r.interval[0]:.3f}, {r.interval[1]:.3f}]")   # exact: 0.4002
        P = 0.398 [0.391, 0.404]
        >>> print(r.samples, r.method, r.names, f"{r.no_steady_state:g}")
        20000 mc ('lam',) 0
    """

    probability: float
    interval: tuple[float, float]
    interval_method: str
    confidence: float
    samples: int
    unstable_samples: int
    no_steady_state: float
    std_error: float
    effective_samples: float
    margin: np.ndarray
    histogram_edges: np.ndarray
    histogram: np.ndarray
    method: str
    shift: np.ndarray
    design_point: dict[str, float]
    beta: float
    names: tuple[str, ...]

    @property
    def upper(self) -> float:
        return self.interval[1]


def _hist_index(log_margin: jax.Array) -> jax.Array:
    lo, hi = HIST_LOG10_RANGE
    width = (hi - lo) / HIST_BINS
    t = log_margin / math.log(10.0)
    idx = jnp.floor((jnp.where(jnp.isfinite(t), t, 0.0) - lo) / width).astype(jnp.int32) + 1
    idx = jnp.clip(idx, 0, HIST_BINS + 1)
    return jnp.where(jnp.isnan(log_margin), HIST_BINS + 2, idx)


def _weights(eps: jax.Array, shift: jax.Array, mask: jax.Array):
    """Shifted samples and their likelihood ratios (exactly 1 for a zero shift)."""
    e = eps + shift.reshape((1,) * (eps.ndim - 1) + shift.shape)
    log_w = -(eps @ shift) - 0.5 * jnp.dot(shift, shift)
    return e, jnp.where(mask, jnp.exp(log_w), 0.0)


def _stats_from_verdict(v, w, mask):
    fail = v.unstable & mask
    wf = jnp.where(fail, w, 0.0)
    hist = jnp.zeros(HIST_BINS + 3, jnp.float64).at[_hist_index(v.log_margin)].add(w)
    return {
        "count": jnp.sum(fail, dtype=jnp.int64),
        "sw": jnp.sum(wf), "sw2": jnp.sum(wf * wf),
        "w": jnp.sum(w), "w2": jnp.sum(w * w),
        "no_steady": jnp.sum(jnp.where(~v.steady & mask, w, 0.0)),
        "hist": hist,
    }


def _block_stats(problem: Problem, key, shift, j, mask):
    eps = block_normals(key, j, problem.inputs.dim)
    e, w = _weights(eps, shift, mask)
    v = verdict(problem.params(problem.samples(e)))
    return _stats_from_verdict(v, w, mask)


def _estimate_traced(problem, key, shift, n, first, k):
    """The sums over one segment: the blocks from ``first`` (traced) to the segment's
    end, of the stream of ``n`` samples (see :func:`segments`)."""
    first = jnp.asarray(first, jnp.int64)
    end = jnp.minimum(jnp.asarray(n, jnp.int64), (first + SEGMENT_BLOCKS) * BLOCK)
    return accumulate(lambda j, m: _block_stats(problem, key, shift, j, m), end, k, first)


_estimate_jit = jax.jit(_estimate_traced, static_argnames=("k",))


@jax.jit
def _host_draw(problem, key, shift, js, n):
    eps = jax.vmap(lambda j: block_normals(key, j, problem.inputs.dim))(js)
    masks = jax.vmap(lambda j: block_mask(j, n))(js)
    e, w = _weights(eps, shift, masks)
    return problem.samples(e), w, masks


@jax.jit
def _host_stats(p, w, masks):
    v = jax.tree.map(lambda a: a.reshape(masks.shape), verdict(p))
    return jax.vmap(_stats_from_verdict)(v, w, masks), v.log_margin.reshape(-1)


def _estimate_host(problem, key, shift, n, first, chunk_size, keep=0):
    """Host atmospheres (NRLMSIS): the same blocks and per-block sums over the segment
    from block ``first``, the operating point solved on the host for a chunk of blocks
    at a time, summed in block order.  Also returns ln(λ*/λ) of the segment's first
    ``keep`` samples."""
    from .._physics.operating_point import operating_point

    end = min(n, (first + SEGMENT_BLOCKS) * BLOCK)
    nb = n_blocks(end) - first
    k = max(1, min(chunk_size // BLOCK, nb))
    total = None
    kept = []
    for c in range(-(-nb // k)):
        js = jnp.arange(first + c * k, first + c * k + k, dtype=jnp.int64)
        x, w, masks = _host_draw(problem, key, shift, js, end)
        system, atmosphere = problem.physical_inputs({a: np.asarray(b) for a, b in x.items()})
        p = operating_point(system, atmosphere).params
        stats, log_margin = jax.device_get(_host_stats(p, w, masks))
        if sum(len(m) for m in kept) < keep:
            kept.append(np.asarray(log_margin))
        for b in range(k):
            one = {a: v[b] for a, v in stats.items()}
            total = one if total is None else {a: total[a] + one[a] for a in total}
    total["log_margin"] = np.concatenate(kept)[:keep] if kept else np.zeros(0)
    return total


SEGMENT_BLOCKS = 256
"""Blocks per segment (2^20 samples): the unit of the estimators' reduction.  A
segment's sums run in block order from zero, and the segments' sums are added in
order; so one process and a Dask cluster (one task per segment,
:func:`segment_sums`) give the same bits, whatever the chunk size."""


def segments(n: int) -> list[int]:
    """The first block of every segment of a stream of ``n`` samples."""
    return list(range(0, n_blocks(n), SEGMENT_BLOCKS))


def segment_sums(problem: Problem, key, shift, n: int, first: int, chunk_size: int,
                 keep: int = 0):
    """The weighted sums of one segment (as numpy; on the host path also
    ``log_margin`` of its first ``keep`` samples)."""
    shift = jnp.asarray(shift, jnp.float64)
    if problem.traceable:
        k = blocks_per_chunk(chunk_size, min(n, SEGMENT_BLOCKS * BLOCK))
        return jax.device_get(_estimate_jit(problem, key, shift, jnp.int64(n), jnp.int64(first), k=k))
    return _estimate_host(problem, key, shift, n, first, chunk_size, keep)


def _add(total, sums):
    if total is None:
        return dict(sums)
    return {a: total[a] + sums[a] for a in total}


def estimate(problem: Problem, key, shift, n: int, chunk_size: int = DEFAULT_CHUNK,
             keep: int = 0, client: Any = None):
    """The weighted sums of every block (see the module docstring), as numpy; on the
    host path also ``log_margin`` of the first ``keep`` samples.  With a Dask
    ``client``, one task per segment (:func:`segment_sums`) on its workers."""
    firsts = segments(n)
    if client is not None:
        parts = _segments_on_cluster(client, problem, key, shift, n, firsts, chunk_size, keep)
    else:
        parts = (segment_sums(problem, key, shift, n, f, chunk_size, keep if f == 0 else 0)
                 for f in firsts)
    total, kept = None, None
    for part in parts:
        part = dict(part)
        margins = part.pop("log_margin", None)
        kept = margins if kept is None else kept
        total = _add(total, part)
    if kept is not None:
        total["log_margin"] = kept
    return total


def _segments_on_cluster(client, problem, key, shift, n, firsts, chunk_size, keep):
    """The segments' sums computed by a Dask cluster's workers, in segment order."""
    from .._cluster.client import map_in_order

    calls = [(n, f, chunk_size, keep if f == 0 else 0) for f in firsts]
    return map_in_order(client, _segment_task, calls, (problem, key, np.asarray(shift)))


def _segment_task(shared, n, first, chunk_size, keep):
    """A worker's task: one segment's sums."""
    problem, key, shift = shared
    return segment_sums(problem, key, shift, n, first, chunk_size, keep)


def _margins_traced(problem, key, nb):
    def one(j):
        eps = block_normals(key, j, problem.inputs.dim)
        return verdict(problem.params(problem.samples(eps))).log_margin

    return jax.lax.map(one, jnp.arange(nb, dtype=jnp.int64)).reshape(-1)


_margins_jit = jax.jit(_margins_traced, static_argnames=("nb",))


def margin_samples(problem: Problem, key, keep: int) -> np.ndarray:
    """λ*/λ of the first ``keep`` samples of the plain Monte Carlo stream."""
    if keep <= 0:
        return np.zeros(0)
    if not problem.traceable:
        return np.exp(_estimate_host(problem, key, np.zeros(problem.inputs.dim), keep, 0,
                                     DEFAULT_CHUNK, keep)["log_margin"])
    log_m = np.asarray(_margins_jit(problem, key, nb=n_blocks(keep)))
    return np.exp(log_m[:keep])


def _log_margin_at(problem: Problem, u: jax.Array) -> jax.Array:
    """g(u) = ln(λ*/λ) at one point u of the independent-normal space."""
    return verdict(problem.params(problem.samples(u[None, :]))).log_margin[0]


_g = jax.jit(_log_margin_at)
_g_and_grad = jax.jit(jax.value_and_grad(_log_margin_at, argnums=1))


def design_point(problem: Problem, iterations: int = 60, tol: float = 1e-10):
    """HL-RF search for the point u* of g(u) = ln(λ*/λ) = 0 nearest the origin of the
    independent-normal space: u ← [(∇g·u - g)/|∇g|²] ∇g, ∇g by autodiff of the closed
    form λ* (the implicit-function derivative of Δ3 = 0).  Returns (u*, converged)."""
    if not problem.traceable:
        raise RiskInputError("importance sampling needs a traceable (JAX) atmosphere; "
                             "use method='mc' with NRLMSIS")
    if not problem.inputs.continuous:
        raise RiskInputError("importance sampling needs continuous distributions; "
                             "user samples (Samples) have no design point")

    u = jnp.zeros(problem.inputs.dim)
    converged = False
    for _ in range(iterations):
        value, grad = _g_and_grad(problem, u)
        gg = float(jnp.dot(grad, grad))
        if not (math.isfinite(float(value)) and math.isfinite(gg)) or gg == 0.0:
            break
        new = (float(jnp.dot(grad, u)) - float(value)) / gg * grad
        # Damped where a full step would leave the domain with a steady state.
        for _ in range(30):
            if math.isfinite(float(_g(problem, new))):
                break
            new = 0.5 * (u + new)
        moved = float(jnp.linalg.norm(new - u))
        u = new
        if moved <= tol * (1.0 + float(jnp.linalg.norm(u))):
            converged = abs(float(_g(problem, u))) < 1e-8
            break
    return np.asarray(u), converged


def summarise(sums: Mapping[str, Any], n: int, confidence: float, method: str,
              interval: str = "wilson"):
    """P, interval, standard error and effective sample size from the weighted sums
    (``interval``: "wilson" or "clopper-pearson" for Monte Carlo)."""
    sw, sw2 = float(sums["sw"]), float(sums["sw2"])
    p = sw / n
    var = max(sw2 / n - p * p, 0.0)
    se = math.sqrt(var / n)
    if method == "mc":
        lo, hi = binomial_interval(int(sums["count"]), n, confidence, interval)
        interval_method = interval
    else:
        z = float(ndtri(1.0 - (1.0 - confidence) / 2.0))
        lo, hi = max(p - z * se, 0.0), min(p + z * se, 1.0)
        interval_method = "normal"
    w, w2 = float(sums["w"]), float(sums["w2"])
    ess = w * w / w2 if w2 > 0 else 0.0
    return p, (lo, hi), interval_method, se, ess


def check_interval(interval: Any, method: str) -> str:
    if interval not in INTERVALS:
        raise RiskInputError(f"interval = {interval!r} must be one of {', '.join(INTERVALS)}")
    if method != "mc" and interval != "wilson":
        raise RiskInputError(f"interval = {interval!r} is an interval for the binomial count "
                             "of plain Monte Carlo (method='mc'); importance sampling's "
                             "weighted estimate gets the normal-approximation interval")
    return interval


def check_run_options(samples: Any, confidence: float, chunk_size: int, method: str) -> int:
    if isinstance(samples, float) and samples.is_integer():
        samples = int(samples)
    if not isinstance(samples, (int, np.integer)) or isinstance(samples, bool) \
            or not 1 <= samples <= MAX_SAMPLES:
        raise RiskInputError(f"samples = {samples!r} must be an integer in [1, {MAX_SAMPLES:g}]")
    if not (isinstance(confidence, (int, float)) and 0.0 < confidence < 1.0):
        raise RiskInputError(f"confidence = {confidence!r} must be in (0, 1)")
    if not (isinstance(chunk_size, (int, np.integer)) and chunk_size >= BLOCK
            and chunk_size % BLOCK == 0):
        raise RiskInputError(f"chunk_size = {chunk_size!r} must be a positive multiple "
                             f"of {BLOCK}")
    if method not in METHODS:
        raise RiskInputError(f"method = {method!r} must be one of {', '.join(METHODS)}")
    return int(samples)


def run(problem: Problem, *, samples: int, key, method: str = "mc",
        confidence: float = 0.95, chunk_size: int = DEFAULT_CHUNK, keep: int = 100_000,
        shift: Any = None, interval: str = "wilson", client: Any = None) -> Risk:
    """:func:`risk` on an assembled :class:`Problem`."""
    n = check_run_options(samples, confidence, chunk_size, method)
    interval = check_interval(interval, method)
    key = jax.random.key(0) if key is None else key
    dim = problem.inputs.dim
    beta, design = math.nan, {}
    if method == "importance":
        if shift is None:
            shift, _ = design_point(problem)
        shift = np.asarray(shift, dtype=np.float64).reshape(dim)
        beta = float(np.linalg.norm(shift))
        if problem.traceable:
            x = problem.samples(jnp.asarray(shift)[None, :])
            design = {k: float(v[0]) for k, v in x.items()}
    else:
        shift = np.zeros(dim)
    keep = min(int(keep), n)
    sums = estimate(problem, key, shift, n, chunk_size, keep, client)
    p, bounds, interval_method, se, ess = summarise(sums, n, confidence, method, interval)
    if "log_margin" in sums:  # host path: kept from the same pass (shift 0: MC only)
        margin = np.exp(sums.pop("log_margin"))
    else:
        margin = margin_samples(problem, key, keep)
    lo, hi = HIST_LOG10_RANGE
    return Risk(
        probability=p, interval=bounds, interval_method=interval_method,
        confidence=float(confidence), samples=n, unstable_samples=int(sums["count"]),
        no_steady_state=float(sums["no_steady"]) / n, std_error=se,
        effective_samples=ess, margin=margin,
        histogram_edges=np.linspace(lo, hi, HIST_BINS + 1),
        histogram=np.asarray(sums["hist"]) / n, method=method, shift=shift,
        design_point=design, beta=beta, names=problem.inputs.names,
    )


def risk(distributions: Mapping[str, Any], fixed: Mapping[str, Any] | None = None, *,
         samples: int = 10**6, key: Any = None, method: str = "mc",
         correlation: Any = None, confidence: float = 0.95,
         chunk_size: int = DEFAULT_CHUNK, keep: int = 100_000, system: Any = None,
         atmosphere: Any = None, shift: Any = None, interval: str = "wilson",
         client: Any = None) -> Risk:
    """Probability that the in-plane swinging is unstable when inputs are uncertain.

    Every sample is classified by the exact Routh–Hurwitz test of the linearised
    Eqs. (15)-(16) (:func:`~tetherjax.is_stable`), and its stability margin is
    λ*/λ (:func:`~tetherjax.lambda_crit`, the exact critical gradient).  Samples
    without a steady state (Eqs. (10)-(13)) count as unstable.

    Args:
        distributions: ``{name: distribution}``; a name is a Params field (lam, ea_m,
            rho_cds_m, radius, omega, omega_earth, l0) or, with ``system``, a System
            field (cd, mass, area, ea, l0, radius, ...), ``altitude`` (m), a hardware
            input (``youngs_modulus`` with ``tether_diameter``: EA = E π d²/4;
            ``body_area`` and ``drag_length``: S = body_area + d × drag_length) or an
            atmosphere field (f107, f107a, ap for host NRLMSIS; f107 for an NRLMSIS
            table over F10.7 levels; rho0, scale_height, h0); a value is a
            :class:`~tetherjax.Uniform`, :class:`~tetherjax.Normal`,
            :class:`~tetherjax.LogNormal`, :class:`~tetherjax.TruncatedNormal` or an
            array of samples (resampled).
        fixed: ``{name: value}`` held fixed (Params path: the rest take the Note's
            values).
        samples: number of samples (any size: evaluated in chunks of ``chunk_size``,
            memory does not grow with it).
        key: ``jax.random.key``; default ``jax.random.key(0)``.  Results are
            bit-identical across chunk sizes for one key.
        method: "mc" (plain Monte Carlo) or "importance" (shifted to the design point
            found by HL-RF; normal interval).
        correlation: correlation matrix of the inputs' normal variates (Gaussian
            copula), in the order of ``distributions``; default independent.
        confidence: of the interval (default 0.95).
        keep: how many plain-MC margin samples to return in ``Risk.margin``.
        system, atmosphere: a scalar :class:`~tetherjax.System` and atmosphere model
            for physical inputs (the subsatellite's operating point is solved per
            sample by :func:`~tetherjax.operating_point`).  A traceable atmosphere
            (``ExponentialAtmosphere``, or ``MSISAtmosphere(...).tabulate(...)``)
            makes the whole chain one jitted program; host NRLMSIS runs per chunk.
        shift: importance-sampling shift in the normal space (default: the design point).
        interval: Monte Carlo interval, "wilson" (default: the Wilson score interval)
            or "clopper-pearson" (exact, coverage at least ``confidence`` for every
            P); ``Risk.interval_method`` says which was used.
        client: a Dask cluster to draw and classify the samples on (a
            ``dask.distributed.Client``, a scheduler address or ``"local:N"``): one
            task per segment of 2^20 samples, whose sums are added in order, so the
            probability, interval and histogram are the same bits as in one process
            for one key.  Needs ``pip install 'tetherjax[cluster]'``.

    Returns:
        :class:`Risk`.  Bad input raises :class:`RiskInputError` (a ValueError) naming
        it.

    Raises:
        RiskInputError: (a ValueError) a bad distribution, name, correlation or count, named.

    Examples:
        >>> import tetherjax as tj
        >>> r = tj.risk({"lam": tj.Uniform(1e-5, 3e-5)}, samples=20_000)
        >>> print(f"P = {r.probability:.3f} [{r.interval[0]:.3f}, {r.interval[1]:.3f}]")   # exact: 0.4002
        P = 0.398 [0.391, 0.404]
    """
    if client is not None:
        from .._cluster.client import check_client

        check_client(client)
    problem = make_problem(distributions, fixed, correlation, system, atmosphere)
    return run(problem, samples=samples, key=key, method=method, confidence=confidence,
               chunk_size=chunk_size, keep=keep, shift=shift, interval=interval, client=client)
