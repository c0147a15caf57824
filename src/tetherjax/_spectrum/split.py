"""Split of the characteristic quartic into the quadratic factors of its two modes.

Main path (every element, branch-free, no libm call, one XLA fusion): two starts for
the slow factor σ² + p_s σ + q_s of the scaled polynomial μ σ⁴ + μ a3 σ³ + c2 σ² +
c1 σ + c0 (:mod:`.coefficients`) — the undamped split (exact without damping and
λ-coupling, and for any stiffness) and Ferrari's (exact for any real quartic, but in
the monic form, which loses the slow mode of stiff tethers) — one chosen by the
stiffness (μ >= STIFF_MU: Ferrari's), then MAIN_STEPS Bairstow steps on the slow
factor.  Ferrari's resolvent cubic is solved without transcendental functions
(cos(arccos(c)/3) by a polynomial in sqrt((1 + c)/2), a division-free cube root, then
CUBIC_STEPS Newton steps on the cubic itself).  Divisions and square roots are
Newton iterations of multiplies and adds (:mod:`tetherjax._numerics.arithmetic`), so
that XLA fuses the whole path into one loop; their unchecked forms are used because
the result is verified.  Deflating the small roots first is the stable order of
synthetic division, and in the scaled form the division never subtracts the fast
mode's stiffness 1/μ from anything: the slow mode keeps all its digits however stiff
the tether (the textbook monic form loses them all below a strain of ~1e-16).  The
fast factor is the quotient: p_f = a3 - p_s, q_f = β/μ with β = c2 - μ (q_s + p_s p_f).

Verification and guard: the split must reproduce the quartic to SPLIT_TOLERANCE of
each coefficient's terms (:func:`_verified`, no division); where it does not (no point
of the tests' domains), the main path marks its result (FAILED in the real part of
the packed factor) and :func:`with_guard` re-solves the batch by a path that always
works — σ rescaled by a power of two (exact) so that extreme inputs cannot overflow,
the Aberth-Ehrlich simultaneous iteration, Bairstow polish — and the marked elements
take its result.  The guard is a ``lax.cond`` on "any element marked": a reduction,
which works on inputs sharded over any number of devices in any layout, and every
element's result depends on that element alone (bit-identical however a grid is
chunked).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from .._numerics.arithmetic import cube_root, reciprocal
from .._numerics.arithmetic import unchecked_reciprocal as _rcp
from .._numerics.arithmetic import unchecked_sqrt as _sqrt
from .._numerics.compilation import traced
from .._numerics.fusion import materialised
from .coefficients import Polynomial, ScaledPolynomial

MAIN_STEPS = 2
"""Bairstow steps polishing the better of the two starts on the main path (each
squares the error; the undamped start's error is of the order of the squared damping
and coupling terms, Ferrari's is round-off)."""

BAIRSTOW_STEPS = 2
"""Bairstow steps polishing :func:`split_quartic` (a monic-form helper for tests and
other callers)."""

STIFF_MU = 1e-8
"""μ = ε/3 below which the main path starts from the undamped split: the monic form
that Ferrari's formula needs has lost about eps/μ of the slow mode's digits there,
more than two Bairstow steps recover."""

CUBIC_STEPS = 1
"""Newton steps on Ferrari's resolvent cubic after its closed-form root."""

SPLIT_TOLERANCE = 1e-11
"""Relative residual of the split above which the guard path is taken."""

ABERTH_STEPS = 40


class QuadraticSplit(NamedTuple):
    """The monic quartic as (σ² + p_fast σ + q_fast)(σ² + p_slow σ + q_slow)."""

    p_fast: jax.Array
    q_fast: jax.Array
    p_slow: jax.Array
    q_slow: jax.Array


# ----------------------------------------------------------------- main path


def _undamped_slow_start(c: ScaledPolynomial) -> tuple[jax.Array, jax.Array]:
    """The slow factor (p, q) of the undamped split, exact when a3 = c1 = 0.

    Undamped, β + μ q_s = c2 and β q_s = c0 (β = μ q_f), so q_s is the small root of
    μ q² - c2 q + c0; the damping terms follow from the linear conditions
    p_f + p_s = a3 and β p_s + μ p_f q_s = c1.  Coalesced modes (c2² < 4 μ c0) split
    as (σ² ± u σ + v) with v = sqrt(c0/μ), u² = 2 v - c2/μ.
    """
    mu, a3, c2, c1, c0 = c
    four_mu_c0 = 4.0 * mu * c0
    disc = c2 * c2 - four_mu_c0
    separated = disc > 0
    # The two cases share a square root, sqrt(disc) or sqrt(4 μ c0) = 2 μ v, and a
    # reciprocal, 1/β or 1/μ (each case uses one of the pair: half the work).
    root = _sqrt(jnp.where(separated, disc, jnp.maximum(four_mu_c0, 0.0)))
    beta = 0.5 * (c2 + root)
    inverse = _rcp(jnp.where(separated, jnp.where(beta == 0, 1.0, beta), mu))
    q_s = c0 * inverse
    gap = beta - mu * q_s
    p_s = (c1 - mu * a3 * q_s) * _rcp(jnp.where(gap == 0, 1.0, gap))
    v = 0.5 * root * inverse
    u = _sqrt(jnp.where(separated, 0.0, jnp.maximum(2.0 * v - c2 * inverse, 0.0)))
    return jnp.where(separated, p_s, 0.5 * a3 - u), jnp.where(separated, q_s, v)


def _divide_scaled(c: ScaledPolynomial, p: jax.Array, q: jax.Array):
    """Synthetic division of the scaled quartic by σ² + p σ + q: quotient
    μ σ² + b1 σ + b2, remainder b3 σ + (b4 + p b3)."""
    b1 = c.mu * (c.a3 - p)
    b2 = c.c2 - p * b1 - q * c.mu
    b3 = c.c1 - p * b2 - q * b1
    b4 = c.c0 - p * b3 - q * b2
    return b1, b2, b3, b4


def _bairstow_step_scaled(c: ScaledPolynomial, p: jax.Array, q: jax.Array):
    b1, b2, b3, b4 = _divide_scaled(c, p, q)
    e1 = b1 - p * c.mu
    e2 = b2 - p * e1 - q * c.mu
    e3 = b3 - p * e2 - q * e1
    det = e2 * e2 - e1 * e3
    inv = _rcp(jnp.where(det == 0, 1.0, det))
    return p + (b3 * e2 - b4 * e1) * inv, q + (b4 * e2 - b3 * e3) * inv


class _ScaledSplit(NamedTuple):
    p_slow: jax.Array
    q_slow: jax.Array
    p_fast: jax.Array
    beta: jax.Array  # μ q_fast


def _with_quotient(c: ScaledPolynomial, p_s: jax.Array, q_s: jax.Array) -> _ScaledSplit:
    p_f = c.a3 - p_s
    beta = c.c2 - c.mu * (q_s + p_s * p_f)
    return _ScaledSplit(p_s, q_s, p_f, beta)


def _verified(c: ScaledPolynomial, s: _ScaledSplit) -> jax.Array:
    """True where the split reproduces the quartic to SPLIT_TOLERANCE of each
    coefficient's terms (compared without a division: valid over the whole range;
    the σ³ coefficient matches by construction, the σ² one by the choice of β)."""
    ok = jnp.isfinite(s.beta) & jnp.isfinite(s.p_slow) & jnp.isfinite(s.q_slow)
    for coef, parts in ((c.c1, (s.beta * s.p_slow, c.mu * s.p_fast * s.q_slow)), (c.c0, (s.beta * s.q_slow,))):
        scale = jnp.abs(coef) + sum(jnp.abs(t) for t in parts)
        ok = ok & (jnp.abs(sum(parts) - coef) <= SPLIT_TOLERANCE * scale)
    return ok


_COS_THIRD = (0.50000327, 0.57721146, -0.10966757, 0.04714438, -0.01863749, 0.0039466)
"""cos(arccos(c)/3) as a polynomial in w = sqrt((1 + c)/2), |error| < 3.3e-6 on
[-1, 1] (a Chebyshev fit; analytic in w, unlike in c).  The Newton steps on the
resolvent cubic that follow remove the error."""

def _cos_third_arccos(c: jax.Array) -> jax.Array:
    w = _sqrt(0.5 * (1.0 + c))
    t = _COS_THIRD[-1]
    for k in _COS_THIRD[-2::-1]:
        t = t * w + k
    return t


def _largest_cubic_root_fast(c2: jax.Array, c1: jax.Array, c0: jax.Array) -> jax.Array:
    """Largest real root of m³ + c2 m² + c1 m + c0: trigonometric form (three real
    roots) or Cardano's, with cos(arccos(.)/3) by :func:`_cos_third_arccos` and the cube
    root by :func:`_cube_root`, then two Newton steps on the cubic."""
    shift = c2 * (1.0 / 3.0)
    p = c1 - c2 * shift
    q = (2.0 * shift * shift - c1) * shift + c0
    three_real = 4.0 * p * p * p + 27.0 * q * q < 0  # implies p < 0
    p_neg = jnp.where(three_real, p, -1.0)
    # The trigonometric and Cardano's forms share one square root and one reciprocal
    # (each element uses one form): r/2 or the discriminant's root; 1/(p r) or 1/(3 u).
    root = _sqrt(jnp.where(three_real, -p_neg * (1.0 / 3.0), 0.25 * q * q + p * p * p * (1.0 / 27.0)))
    r = 2.0 * root
    u = cube_root(-0.5 * q + jnp.where(q <= 0, root, -root))
    inverse = _rcp(jnp.where(three_real, p_neg * r, 3.0 * jnp.where(u == 0, 1.0, u)))
    cos_arg = jnp.clip(3.0 * q * inverse, -1.0, 1.0)
    t_trig = r * _cos_third_arccos(cos_arg)
    t_card = u - p * inverse
    m = jnp.where(three_real, t_trig, t_card) - shift
    for _ in range(CUBIC_STEPS):
        value = ((m + c2) * m + c1) * m + c0
        slope = (3.0 * m + 2.0 * c2) * m + c1
        m = m - value * _rcp(jnp.where(slope == 0, 1.0, slope))
    return m


def _ferrari_factor(a: Polynomial, cubic_root) -> tuple[jax.Array, jax.Array]:
    """A quadratic factor (p, q) of a monic quartic from Ferrari's resolvent cubic
    (largest root by ``cubic_root``): exact in exact arithmetic for any real quartic."""
    b = a.a3
    big_p = a.a2 - 0.375 * b * b
    big_q = a.a1 - 0.5 * b * a.a2 + 0.125 * b * b * b
    big_r = a.a0 - 0.25 * b * a.a1 + b * b * a.a2 * (1.0 / 16.0) - 3.0 * (b * b) * (b * b) * (1.0 / 256.0)
    m = cubic_root(big_p, 0.25 * big_p * big_p - big_r, -0.125 * big_q * big_q)
    m = jnp.maximum(m, 0.0)
    s = _sqrt(2.0 * m)
    # Q/(2s) = ±sqrt(m² + mP + P²/4 - R) by the resolvent; the second form stays
    # accurate as m -> 0 (Q -> 0), the first where m is large.
    ratio_direct = big_q * _rcp(2.0 * jnp.where(s == 0, 1.0, s))
    rest = _sqrt(jnp.maximum((m + big_p) * m + 0.25 * big_p * big_p - big_r, 0.0))
    ratio_limit = jnp.where(big_q >= 0, rest, -rest)
    small_m = m < 1e-4 * jnp.abs(big_p)
    w = 0.5 * big_p + m + jnp.where(small_m, ratio_limit, ratio_direct)
    u = -s
    return 0.5 * b + u, b * b * (1.0 / 16.0) + 0.25 * u * b + w


def _ferrari_slow_start(c: ScaledPolynomial) -> tuple[jax.Array, jax.Array]:
    """The slow factor (smaller q) of Ferrari's split of the monic form (good wherever
    the undamped start is poor: strong damping or λ-coupling, real roots; for stiff
    tethers the monic form has lost the slow mode, and the undamped start is chosen)."""
    a = c.monic()
    p1, q1 = _ferrari_factor(a, _largest_cubic_root_fast)
    p2, q2, _, _ = _divide(a, p1, q1)
    first = jnp.abs(q1) <= jnp.abs(q2)
    return jnp.where(first, p1, p2), jnp.where(first, q1, q2)

def _main_split(c: ScaledPolynomial) -> _ScaledSplit:
    """Ferrari's start where the tether is not stiff (μ >= STIFF_MU), the undamped one
    where it is, polished by MAIN_STEPS Bairstow steps on the slow factor of the
    scaled form.  (Both starts are computed for every element and one is chosen by
    ``where``: a rule on μ, not a comparison of the two residuals, which cost 6 % of
    the kernel and chose the same start wherever it mattered.)"""
    undamped = _undamped_slow_start(c)
    ferrari = _ferrari_slow_start(c)
    pick = c.mu >= STIFF_MU
    p = jnp.where(pick, ferrari[0], undamped[0])
    q = jnp.where(pick, ferrari[1], undamped[1])
    for _ in range(MAIN_STEPS):
        p, q = _bairstow_step_scaled(c, p, q)
    return _with_quotient(c, p, q)


# ----------------------------------------------------------------- guard path


def _divide(a: Polynomial, p: jax.Array, q: jax.Array):
    """Synthetic division of the monic quartic by σ² + p σ + q: quotient
    σ² + b1 σ + b2, remainder b3 σ + (b4 + p b3)."""
    b1 = a.a3 - p
    b2 = a.a2 - p * b1 - q
    b3 = a.a1 - p * b2 - q * b1
    b4 = a.a0 - p * b3 - q * b2
    return b1, b2, b3, b4


def _bairstow_step(a: Polynomial, p: jax.Array, q: jax.Array):
    b1, b2, b3, b4 = _divide(a, p, q)
    c1 = b1 - p
    c2 = b2 - p * c1 - q
    c3 = b3 - p * c2 - q * c1
    det = c2 * c2 - c1 * c3
    det = jnp.where(det == 0, 1.0, det)
    dp = (b3 * c2 - b4 * c1) / det
    dq = (b4 * c2 - b3 * c3) / det
    return p + dp, q + dq


def _polish(a: Polynomial, p: jax.Array, q: jax.Array, steps: int) -> QuadraticSplit:
    for _ in range(steps):
        p, q = _bairstow_step(a, p, q)
    p_s, q_s, _, _ = _divide(a, p, q)
    return QuadraticSplit(p, q, p_s, q_s)


def split_quartic(a: Polynomial, steps: int = BAIRSTOW_STEPS) -> QuadraticSplit:
    """Split a monic quartic into two real quadratic factors: Ferrari's closed form
    (:func:`_ferrari_factor`) polished by Bairstow steps (Newton on the remainder of
    the division)."""
    return _polish(a, *_ferrari_factor(a, _largest_cubic_root_fast), steps)


def split_residual(a: Polynomial, s: QuadraticSplit) -> jax.Array:
    """Largest relative mismatch between a monic quartic and the product of its split,
    each coefficient measured against the sum of the magnitudes of its terms."""
    terms = (
        (a.a3, (s.p_fast, s.p_slow)),
        (a.a2, (s.q_fast, s.q_slow, s.p_fast * s.p_slow)),
        (a.a1, (s.p_fast * s.q_slow, s.p_slow * s.q_fast)),
        (a.a0, (s.q_fast * s.q_slow,)),
    )
    worst = jnp.zeros_like(a.a3)
    for coef, parts in terms:
        scale = jnp.abs(coef) + sum(jnp.abs(t) for t in parts)
        scale = jnp.where(scale > 0, scale, 1.0)
        worst = jnp.maximum(worst, jnp.abs(sum(parts) - coef) / scale)
    return jnp.where(jnp.isfinite(worst), worst, jnp.inf)


def _aberth_roots(a: Polynomial) -> list[jax.Array]:
    """All four roots by the Aberth-Ehrlich simultaneous iteration: slow but globally
    convergent, the last resort of the guard.  Written root by root (no axis of
    roots, no gather), so that it is elementwise over the batch under any sharding."""
    cplx = [jax.lax.complex(c, jnp.zeros_like(c)) for c in (a.a3, a.a2, a.a1, a.a0)]
    c3, c2, c1, c0 = cplx
    radius = jnp.maximum(
        jnp.maximum(jnp.abs(a.a3), jnp.sqrt(jnp.abs(a.a2))),
        jnp.maximum(cube_root(jnp.abs(a.a1)), jnp.sqrt(jnp.sqrt(jnp.abs(a.a0)))),
    )
    radius = jnp.where(radius > 0, radius, 1.0)
    angles = [0.4 + k * 0.5 * math.pi for k in range(4)]
    start = [complex(math.cos(t), math.sin(t)) for t in angles]
    zs = tuple(jax.lax.complex(radius * w.real, radius * w.imag) for w in start)
    one = jnp.ones_like(zs[0])

    def step(_, zs):
        out = []
        for i, z in enumerate(zs):
            value = (((z + c3) * z + c2) * z + c1) * z + c0
            slope = ((4.0 * z + 3.0 * c3) * z + 2.0 * c2) * z + c1
            w = value / jnp.where(slope == 0, one, slope)
            total = sum(1.0 / jnp.where(z == zj, one, z - zj) for j, zj in enumerate(zs) if j != i)
            denom = 1.0 - w * total
            out.append(z - w / jnp.where(denom == 0, one, denom))
        return tuple(out)

    return list(jax.lax.fori_loop(0, ABERTH_STEPS, step, zs))


def _split_from_roots(a: Polynomial, roots: list[jax.Array], steps: int) -> QuadraticSplit:
    """A real quadratic factor from approximate roots: of the three pairings of the
    four roots into two pairs, the one whose factor (z - z_i)(z - z_j) is nearest to
    real, polished by Bairstow steps."""
    z0, z1, z2, z3 = roots
    best_p = best_q = best_bad = None
    for zi, zj in ((z0, z1), (z0, z2), (z0, z3)):
        p = -(zi + zj)
        q = zi * zj
        scale = jnp.abs(p) + jnp.abs(q) + 1e-300
        bad = (jnp.abs(p.imag) + jnp.abs(q.imag)) / scale
        if best_bad is None:
            best_p, best_q, best_bad = p.real, q.real, bad
        else:
            better = bad < best_bad
            best_p = jnp.where(better, p.real, best_p)
            best_q = jnp.where(better, q.real, best_q)
            best_bad = jnp.where(better, bad, best_bad)
    return _polish(a, best_p, best_q, steps)


def _fallback_split(a: Polynomial) -> QuadraticSplit:
    return _split_from_roots(a, _aberth_roots(a), steps=8)


def _power_of_two_scale(c: ScaledPolynomial) -> jax.Array:
    """An exponent j such that σ = 2^j τ makes the monic quartic's coefficients in τ of
    order one (a Fujiwara-type bound on the roots from the coefficients' binary
    exponents: |a_i|^(1/(4-i)), a_i = c_i/μ)."""
    e_mu = jnp.frexp(c.mu)[1]
    exps = [jnp.frexp(c.a3)[1]] + [(jnp.frexp(x)[1] - e_mu) // k for x, k in ((c.c2, 2), (c.c1, 3), (c.c0, 4))]
    j = exps[0]
    for e in exps[1:]:
        j = jnp.maximum(j, e)
    return j


def _guard_split(c: ScaledPolynomial) -> _ScaledSplit:
    """The always-working path: σ = 2^j τ (exact), the Aberth-Ehrlich iteration on the
    monic quartic in τ, its split polished by Bairstow steps; back in σ."""
    j = _power_of_two_scale(c)
    e_mu = jnp.frexp(c.mu)[1]
    m_mu = jnp.ldexp(c.mu, -e_mu)  # μ = m_mu 2^e_mu, m_mu in [0.5, 1)
    inv_m = 1.0 / m_mu
    a = Polynomial(
        jnp.ldexp(c.a3, -j),
        jnp.ldexp(c.c2 * inv_m, -e_mu - 2 * j),
        jnp.ldexp(c.c1 * inv_m, -e_mu - 3 * j),
        jnp.ldexp(c.c0 * inv_m, -e_mu - 4 * j),
    )
    s = _fallback_split(a)
    swap = s.q_slow > s.q_fast
    p_f = jnp.where(swap, s.p_slow, s.p_fast)
    q_f = jnp.where(swap, s.q_slow, s.q_fast)
    p_s = jnp.where(swap, s.p_fast, s.p_slow)
    q_s = jnp.where(swap, s.q_fast, s.q_slow)
    return _ScaledSplit(
        jnp.ldexp(p_s, j),
        jnp.ldexp(q_s, 2 * j),
        jnp.ldexp(p_f, j),
        jnp.ldexp(q_f * m_mu, e_mu + 2 * j),
    )


def pack(p: jax.Array, q: jax.Array) -> jax.Array:
    """A quadratic factor σ² + p σ + q as one complex array p + i q: one array per
    point is what one XLA fusion can produce (each further output array would be a
    fusion of its own, recomputing everything it depends on)."""
    return jax.lax.complex(p, q)


FAILED = float(jnp.finfo(jnp.float64).max)
"""The failure mark of the main path, in the real part of its (packed) result: the
largest finite float64, which no valid point's result can reach (their spectra are
bounded far below by LAM_MAX and STRAIN_MIN)."""


def main_slow_factor(c: ScaledPolynomial) -> jax.Array:
    """The slow factor of the main path, packed (:func:`pack`), with real part FAILED
    where the main path failed (residual above SPLIT_TOLERANCE or non-finite)."""
    s = _main_split(c)
    ok = _verified(c, s)
    return pack(jnp.where(ok, s.p_slow, FAILED), jnp.where(ok, s.q_slow, 0.0))


def guard_slow_factor(c: ScaledPolynomial) -> jax.Array:
    """The slow factor of the guard path, packed (:func:`pack`)."""
    s = _guard_split(c)
    return pack(s.p_slow, s.q_slow)


def failed(out: jax.Array) -> jax.Array:
    """Where a main-path result carries the failure mark (FAILED in its real part)."""
    return jnp.real(out) == FAILED


def with_guard(main: Callable[..., jax.Array], guard: Callable[..., jax.Array], *args: jax.Array) -> jax.Array:
    """``main(*args)``, and where it carries the failure mark, ``guard(*args)``.

    ``main`` and ``guard`` are elementwise and return one array (the failure mark in
    its real part, see :func:`failed`).  The guard runs in a ``lax.cond`` on "any
    element failed" — a reduction, which works on inputs sharded over any number of
    devices in any layout — and replaces only the failed elements, so every
    element's result depends on that element alone (bit-identical however a batch is
    chunked).  ``args`` should be the kernel's inputs (already in memory), not
    intermediate arrays, so that the main path stays one fusion.
    """
    out, any_failed = unguarded(main, *args)
    return jax.lax.cond(any_failed, lambda: jnp.where(failed(out), guard(*args), out), lambda: out)


def unguarded(main: Callable[..., jax.Array], *args: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``main(*args)`` written once (failure marks and all), and whether any element
    carries the mark: the main path of :func:`with_guard`, and the first stage of
    :func:`two_stage`."""
    out = materialised(main(*args))
    return out, jnp.any(failed(out))


def two_stage(first: Callable[..., Any], full: Callable[..., Any]) -> Callable[[Callable[..., Any]], Any]:
    """Decorator of a kernel's entry point (which gives the name, signature and
    docstring; its body is not run): at the top level, the compiled ``first`` (the
    main path alone: ``(result, any_failed)``) and only if some element failed the
    compiled ``full`` (with :func:`with_guard`); under jit, vmap or grad, ``full``.

    Why: XLA:CPU allocates a program's temporaries as one block at every call, and
    the guard's (the Aberth iteration: ~280 MB for 10⁶ points) make that block too
    big for the allocator to reuse, so the operating system maps and zeroes the pages
    the main path touches, afresh each time (measured: 8,000 page faults and ~7 ms
    per call of ``eigenvalues`` at 10⁶ points).  A program without the guard keeps its
    temporaries small.  The price is that a top-level call waits for its result (to
    read ``any_failed``).  Both programs run the main path's same fusion, so an
    element's result does not depend on which was used.
    """

    def decorate(entry: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(entry)
        def call(*args: Any, **kwargs: Any) -> Any:
            if traced((args, kwargs)):
                return full(*args, **kwargs)
            result, bad = first(*args, **kwargs)
            return full(*args, **kwargs) if bool(bad) else result

        call.lower = full.lower  # type: ignore[attr-defined]  # the guarded program, for inspection
        return call

    return decorate


def fast_factor(c: ScaledPolynomial, p_s: jax.Array, q_s: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The fast factor (p_f, q_f) as the quotient of the scaled quartic by the slow
    one: p_f = a3 - p_s, q_f = β/μ with β = c2 - μ (q_s + p_s p_f)."""
    s = _with_quotient(c, p_s, q_s)
    return s.p_fast, s.beta * reciprocal(c.mu)


def ordered(p_s: jax.Array, q_s: jax.Array, p_f: jax.Array, q_f: jax.Array) -> QuadraticSplit:
    """The two factors, the fast mode (larger q, the squared undamped frequency)
    first."""
    swap = q_s > q_f
    return QuadraticSplit(
        jnp.where(swap, p_s, p_f),
        jnp.where(swap, q_s, q_f),
        jnp.where(swap, p_f, p_s),
        jnp.where(swap, q_f, q_s),
    )


def ordered_split(c: ScaledPolynomial, slow: jax.Array) -> QuadraticSplit:
    """Both factors from a packed slow factor, the fast mode first."""
    p_s, q_s = jnp.real(slow), jnp.imag(slow)
    return ordered(p_s, q_s, *fast_factor(c, p_s, q_s))


def scaled_split(c: ScaledPolynomial) -> QuadraticSplit:
    """The two quadratic factors of the scaled quartic (see the module docstring),
    monic in σ, the fast mode first; the guard where the main path fails."""
    slow = with_guard(lambda *x: main_slow_factor(ScaledPolynomial(*x)),
                      lambda *x: guard_slow_factor(ScaledPolynomial(*x)), *c)
    return ordered_split(c, slow)
