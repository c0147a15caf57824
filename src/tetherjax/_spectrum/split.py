"""Split of the characteristic quartic into the quadratic factors of its two modes.

Main path (every element, branch-free, no transcendental function): the undamped
split of the scaled polynomial μ σ⁴ + μ a3 σ³ + c2 σ² + c1 σ + c0
(:mod:`.coefficients`) as a start, then UNDAMPED_STEPS Bairstow steps on the *slow*
factor σ² + p_s σ + q_s.  Deflating the small roots first is the stable order of
synthetic division, and in the scaled form the division never subtracts the fast
mode's stiffness 1/μ from anything: the slow mode keeps all its digits however stiff
the tether (the textbook monic form loses them all below a strain of ~1e-16).  The
fast factor is the quotient: p_f = a3 - p_s, q_f = β/μ with β = c2 - μ (q_s + p_s p_f).

Guard (only where the main path leaves a residual above SPLIT_TOLERANCE, or a
non-finite value): the whole batch is re-solved by a path that always works —
σ rescaled by a power of two (exact) so that extreme inputs cannot overflow,
Ferrari's resolvent cubic, Bairstow polish, and as the last resort the Aberth-Ehrlich
simultaneous iteration — and the failing elements take its result.  The guard is a
``lax.cond`` on "any element failed": a reduction, which works on inputs sharded over
any number of devices in any layout (no gather, scatter or prefix sum over the batch),
and every element's result depends on that element alone (bit-identical however a
grid is chunked).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .coefficients import Polynomial, ScaledPolynomial

UNDAMPED_STEPS = 3
"""Bairstow steps polishing the undamped start on the main path.  The start's error
is of the order of the squared damping and coupling terms and each step squares it;
three reach round-off over the domains the tests sample except where damping or
λ-coupling is strong, where the guard takes over."""

BAIRSTOW_STEPS = 2
"""Bairstow steps polishing Ferrari's split on the guard path (one suffices over the
domains sampled by the tests; the second is a margin)."""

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
    disc = c2 * c2 - 4.0 * mu * c0
    separated = disc > 0
    beta = 0.5 * (c2 + jnp.sqrt(jnp.where(separated, disc, 0.0)))
    q_s = c0 / jnp.where(beta == 0, 1.0, beta)
    gap = beta - mu * q_s
    p_s = (c1 - mu * a3 * q_s) / jnp.where(gap == 0, 1.0, gap)
    v = jnp.sqrt(jnp.where(separated, 1.0, jnp.maximum(c0 / mu, 0.0)))
    u = jnp.sqrt(jnp.where(separated, 0.0, jnp.maximum(2.0 * v - c2 / mu, 0.0)))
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
    inv = 1.0 / jnp.where(det == 0, 1.0, det)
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


def _residual(c: ScaledPolynomial, s: _ScaledSplit) -> jax.Array:
    """Largest relative mismatch between the scaled quartic and the product of its
    split, each coefficient measured against the sum of the magnitudes of its terms
    (the σ³ coefficient matches by construction, the σ² one by the choice of β)."""
    terms = (
        (c.c1, (s.beta * s.p_slow, c.mu * s.p_fast * s.q_slow)),
        (c.c0, (s.beta * s.q_slow,)),
    )
    worst = jnp.zeros_like(c.c2)
    for coef, parts in terms:
        scale = jnp.abs(coef) + sum(jnp.abs(t) for t in parts)
        scale = jnp.where(scale > 0, scale, 1.0)
        worst = jnp.maximum(worst, jnp.abs(sum(parts) - coef) / scale)
    return jnp.where(jnp.isfinite(worst) & jnp.isfinite(s.beta), worst, jnp.inf)


def _main_split(c: ScaledPolynomial) -> _ScaledSplit:
    p, q = _undamped_slow_start(c)
    for _ in range(UNDAMPED_STEPS):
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


def _largest_cubic_root(c2: jax.Array, c1: jax.Array, c0: jax.Array) -> jax.Array:
    """Largest real root of m³ + c2 m² + c1 m + c0 (trigonometric or Cardano form,
    then two Newton steps)."""
    shift = c2 / 3.0
    p = c1 - c2 * shift
    q = (2.0 * shift * shift - c1) * shift + c0
    three_real = 4.0 * p**3 + 27.0 * q * q < 0  # implies p < 0
    p_neg = jnp.where(three_real, p, -1.0)
    r = 2.0 * jnp.sqrt(-p_neg / 3.0)
    cos_arg = jnp.clip(3.0 * q / (p_neg * r), -1.0, 1.0)
    t_trig = r * jnp.cos(jnp.arccos(cos_arg) / 3.0)
    root_disc = jnp.sqrt(jnp.where(three_real, 0.0, q * q / 4.0 + p**3 / 27.0))
    u = jnp.cbrt(-0.5 * q + jnp.where(q <= 0, root_disc, -root_disc))
    t_card = u - p / (3.0 * jnp.where(u == 0, 1.0, u))
    m = jnp.where(three_real, t_trig, t_card) - shift
    for _ in range(2):
        value = ((m + c2) * m + c1) * m + c0
        slope = (3.0 * m + 2.0 * c2) * m + c1
        m = m - value / jnp.where(slope == 0, 1.0, slope)
    return m


def _ferrari_start(a: Polynomial) -> tuple[jax.Array, jax.Array]:
    """A quadratic factor (p, q) from Ferrari's resolvent cubic: exact in exact
    arithmetic for any real quartic."""
    b = a.a3
    big_p = a.a2 - 0.375 * b * b
    big_q = a.a1 - 0.5 * b * a.a2 + 0.125 * b**3
    big_r = a.a0 - 0.25 * b * a.a1 + b * b * a.a2 / 16.0 - 3.0 * b**4 / 256.0
    m = _largest_cubic_root(big_p, 0.25 * big_p * big_p - big_r, -0.125 * big_q * big_q)
    m = jnp.maximum(m, 0.0)
    s = jnp.sqrt(2.0 * m)
    # Q/(2s) = ±sqrt(m² + mP + P²/4 - R) by the resolvent; the second form stays
    # accurate as m -> 0 (Q -> 0), the first where m is large.
    ratio_direct = big_q / (2.0 * jnp.where(s == 0, 1.0, s))
    rest = jnp.sqrt(jnp.maximum((m + big_p) * m + 0.25 * big_p * big_p - big_r, 0.0))
    ratio_limit = jnp.where(big_q >= 0, rest, -rest)
    small_m = m < 1e-4 * jnp.abs(big_p)
    w = 0.5 * big_p + m + jnp.where(small_m, ratio_limit, ratio_direct)
    u = -s
    return 0.5 * b + u, b * b / 16.0 + 0.25 * u * b + w


def _polish(a: Polynomial, p: jax.Array, q: jax.Array, steps: int) -> QuadraticSplit:
    for _ in range(steps):
        p, q = _bairstow_step(a, p, q)
    p_s, q_s, _, _ = _divide(a, p, q)
    return QuadraticSplit(p, q, p_s, q_s)


def split_quartic(a: Polynomial, steps: int = BAIRSTOW_STEPS) -> QuadraticSplit:
    """Split a monic quartic into two real quadratic factors: Ferrari's closed form
    polished by Bairstow steps (Newton on the remainder of the division)."""
    return _polish(a, *_ferrari_start(a), steps)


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


def _aberth_roots(a: Polynomial) -> jax.Array:
    """All four roots by the Aberth-Ehrlich simultaneous iteration: slow but globally
    convergent, the last resort of the guard."""
    coeffs = [jax.lax.complex(c, jnp.zeros_like(c)) for c in (a.a3, a.a2, a.a1, a.a0)]
    c3, c2, c1, c0 = (c[..., None] for c in coeffs)
    radius = jnp.maximum(
        jnp.maximum(jnp.abs(a.a3), jnp.sqrt(jnp.abs(a.a2))),
        jnp.maximum(jnp.cbrt(jnp.abs(a.a1)), jnp.sqrt(jnp.sqrt(jnp.abs(a.a0)))),
    )
    radius = jnp.where(radius > 0, radius, 1.0)
    angles = jnp.array([0.4, 0.4 + jnp.pi / 2, 0.4 + jnp.pi, 0.4 + 1.5 * jnp.pi])
    start = jax.lax.complex(jnp.cos(angles), jnp.sin(angles))
    start = jnp.broadcast_to(start, radius.shape + (4,))
    z = radius[..., None].astype(start.dtype) * start
    eye = jnp.broadcast_to(jnp.eye(4, dtype=bool), radius.shape + (4, 4))

    def step(_, z):
        value = (((z + c3) * z + c2) * z + c1) * z + c0
        slope = ((4.0 * z + 3.0 * c3) * z + 2.0 * c2) * z + c1
        slope = jnp.where(slope == 0, jnp.ones_like(slope), slope)
        w = value / slope
        diff = z[..., :, None] - z[..., None, :]
        inv = jnp.where(eye, jnp.zeros_like(diff), 1.0 / jnp.where(eye, jnp.ones_like(diff), diff))
        denom = 1.0 - w * jnp.sum(inv, axis=-1)
        denom = jnp.where(denom == 0, jnp.ones_like(denom), denom)
        return z - w / denom

    return jax.lax.fori_loop(0, ABERTH_STEPS, step, z)


def _split_from_roots(a: Polynomial, roots: jax.Array, steps: int) -> QuadraticSplit:
    """A quadratic factor from approximate roots (the most oscillatory root and its
    conjugate, or the two largest real roots), polished by Bairstow steps."""
    im = jnp.abs(roots.imag)
    k = jnp.argmax(im, axis=-1)
    top = jnp.take_along_axis(roots, k[..., None], axis=-1)[..., 0]
    order = jnp.argsort(-jnp.abs(roots.real), axis=-1)
    r_a = jnp.take_along_axis(roots.real, order[..., :1], axis=-1)[..., 0]
    r_b = jnp.take_along_axis(roots.real, order[..., 1:2], axis=-1)[..., 0]
    complex_pair = jnp.abs(top.imag) > 1e-8 * jnp.maximum(jnp.abs(top), 1e-300)
    p = jnp.where(complex_pair, -2.0 * top.real, -(r_a + r_b))
    q = jnp.where(complex_pair, top.real**2 + top.imag**2, r_a * r_b)
    return _polish(a, p, q, steps)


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
    """The always-working path: σ = 2^j τ (exact), Ferrari + Bairstow on the monic
    quartic in τ, Aberth-Ehrlich where even that leaves a residual; back in σ."""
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
    ferrari = split_quartic(a)
    fallback = jax.lax.cond(
        jnp.any(split_residual(a, ferrari) > SPLIT_TOLERANCE),
        lambda: _fallback_split(a),
        lambda: ferrari,
    )
    bad = split_residual(a, ferrari) > SPLIT_TOLERANCE
    s = QuadraticSplit(*(jnp.where(bad, y, x) for x, y in zip(ferrari, fallback)))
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


def scaled_split(c: ScaledPolynomial) -> QuadraticSplit:
    """The two quadratic factors of the scaled quartic (see the module docstring),
    monic in σ, the fast mode (larger q, the squared undamped frequency) first."""
    s = _main_split(c)
    bad = _residual(c, s) > SPLIT_TOLERANCE
    s = jax.lax.cond(
        jnp.any(bad),
        lambda: _ScaledSplit(*(jnp.where(bad, y, x) for x, y in zip(s, _guard_split(c)))),
        lambda: s,
    )
    q_fast = s.beta / c.mu
    swap = s.q_slow > q_fast
    return QuadraticSplit(
        jnp.where(swap, s.p_slow, s.p_fast),
        jnp.where(swap, s.q_slow, q_fast),
        jnp.where(swap, s.p_fast, s.p_slow),
        jnp.where(swap, q_fast, s.q_slow),
    )
