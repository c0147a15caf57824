"""Spectrum of the linearized motion: characteristic polynomial, eigenvalues, modes.

The eigenvalues are not taken from a general eigen-solver.  The state matrix of
Eqs. (15)-(16) is that of a two-degree-of-freedom system, so its spectrum is the root
set of a real quartic, computed elementwise here: the quartic is split into the two
real quadratic factors of its two oscillation modes (the undamped split polished by
Bairstow's Newton step; where that does not converge, Ferrari's resolvent cubic, and as
a last guard the Aberth-Ehrlich iteration), and each factor is solved in closed form.  This is exact to round-off,
vectorises like any elementwise kernel, runs on every JAX backend and is differentiable
(the roots carry a custom JVP, ds = -dP(s)/P'(s)).  The real part of each mode is -p/2
of its factor s² + p s + q, so the small growth rates that decide stability are never
obtained as a difference of large numbers.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._equilibrium.steady_state import equilibrium
from .._linearisation.state_matrix import LinearCoefficients, linear_coefficients, state_matrix
from .._model.params import Params
from .roots import aberth_roots

BAIRSTOW_STEPS = 2
"""Newton (Bairstow) steps polishing Ferrari's split of the quartic.  Ferrari's form is
exact in exact arithmetic, so the steps only remove its round-off (one suffices over
the whole domain sampled by the tests; the second is a margin)."""

UNDAMPED_STEPS = 3
"""Bairstow steps polishing the undamped split (see :func:`_undamped_start`), the cheap
first try: its error is of the order of the squared damping and coupling terms, and
each step squares it.  Elements it leaves with a residual above SPLIT_TOLERANCE (a few
per cent of a wide sweep: strong damping or λ-coupling) are restarted from Ferrari's
split (see :func:`robust_split`)."""


class Polynomial(NamedTuple):
    """Monic quartic σ⁴ + a3 σ³ + a2 σ² + a1 σ + a0 in dimensionless σ = s/ω."""

    a3: jax.Array
    a2: jax.Array
    a1: jax.Array
    a0: jax.Array


def polynomial_from_coefficients(c: LinearCoefficients) -> Polynomial:
    """Characteristic polynomial det(σ² I + σ C + K) of Eqs. (15)-(16), with
    C = [[c_x, -2], [2, c_z]] and K = [[k_xx, k_xz], [k_zx, k_zz]] (time in 1/ω)."""
    return Polynomial(
        a3=c.c_x + c.c_z,
        a2=c.k_xx + c.k_zz + c.c_x * c.c_z + 4.0,
        a1=c.c_x * c.k_zz + c.c_z * c.k_xx + 2.0 * (c.k_zx - c.k_xz),
        a0=c.k_xx * c.k_zz - c.k_xz * c.k_zx,
    )


@jax.jit
def dimensionless_polynomial(p: Params) -> Polynomial:
    """The characteristic polynomial of the state matrix in σ = s/ω (NaN where invalid)."""
    return polynomial_from_coefficients(linear_coefficients(p))


@jax.jit
def characteristic_polynomial(p: Params) -> jax.Array:
    """Coefficients of det(s I - A) in SI units, highest power first.

    Returns:
        Array of shape ``p.shape + (5,)``: ``[1, a3 ω, a2 ω², a1 ω³, a0 ω⁴]``
        (1, 1/s, ..., 1/s⁴), comparable with ``numpy.poly(state_matrix(p))``.
    """
    p = p.broadcast()
    a = dimensionless_polynomial(p)
    w = p.omega
    return jnp.stack([jnp.ones_like(w), a.a3 * w, a.a2 * w**2, a.a1 * w**3, a.a0 * w**4], axis=-1)


class QuadraticSplit(NamedTuple):
    """The quartic as (σ² + p_fast σ + q_fast)(σ² + p_slow σ + q_slow)."""

    p_fast: jax.Array
    q_fast: jax.Array
    p_slow: jax.Array
    q_slow: jax.Array


def _divide(a: Polynomial, p: jax.Array, q: jax.Array):
    """Synthetic division of the quartic by σ² + p σ + q: quotient σ² + b1 σ + b2,
    remainder b3 σ + (b4 + p b3)."""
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


def _undamped_start(a: Polynomial) -> tuple[jax.Array, jax.Array]:
    """The fast factor (p, q) of the undamped split, exact when a3 = a1 = 0.

    σ⁴ + a2 σ² + a0 splits as q_fast q_slow = a0, q_fast + q_slow = a2; the damping
    terms then follow from the linear conditions p_f + p_s = a3, p_f q_s + p_s q_f = a1.
    Coalesced modes (a2² < 4 a0) split instead as (σ² + u σ + v)(σ² - u σ + v) with
    v = sqrt(a0), u² = 2v - a2.  Cheap (no transcendental functions) and good wherever
    the odd terms are small, as in the Note's regime.
    """
    disc = a.a2 * a.a2 - 4.0 * a.a0
    separated = disc > 0
    q_f = 0.5 * (a.a2 + jnp.sqrt(jnp.where(separated, disc, 0.0)))
    q_s = a.a0 / jnp.where(q_f == 0, 1.0, q_f)
    gap = q_s - q_f
    p_f = jnp.where(gap == 0, 0.5 * a.a3, (a.a1 - a.a3 * q_f) / jnp.where(gap == 0, 1.0, gap))
    v = jnp.sqrt(jnp.where(separated, 1.0, jnp.maximum(a.a0, 0.0)))
    u = jnp.sqrt(jnp.where(separated, 0.0, jnp.maximum(2.0 * v - a.a2, 0.0)))
    return jnp.where(separated, p_f, u + 0.5 * a.a3), jnp.where(separated, q_f, v)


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
    arithmetic for any real quartic, and good wherever the resolvent root m is not
    near zero (strong coupling, real roots: where the undamped start is poor)."""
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
    """Split the quartic into two real quadratic factors: Ferrari's closed form
    (:func:`_ferrari_start`) polished by Bairstow steps (Newton on the remainder of
    the division by the factor)."""
    return _polish(a, *_ferrari_start(a), steps)


def _quadratic_roots(p: jax.Array, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Roots of σ² + p σ + q, the one of positive imaginary part first; a real pair
    is computed without cancellation."""
    half = -0.5 * p
    disc = 0.25 * p * p - q
    oscillating = disc < 0
    im = jnp.sqrt(jnp.where(oscillating, -disc, 0.0))
    root_disc = jnp.sqrt(jnp.where(oscillating, 0.0, disc))
    big = half - jnp.where(p >= 0, root_disc, -root_disc)
    small = q / jnp.where(big == 0, 1.0, big)
    small = jnp.where(big == 0, 0.0, small)
    zero = jnp.zeros_like(half)
    r1 = jnp.where(oscillating, jax.lax.complex(half, im), jax.lax.complex(big, zero))
    r2 = jnp.where(oscillating, jax.lax.complex(half, -im), jax.lax.complex(small, zero))
    return r1, r2


def split_residual(a: Polynomial, s: QuadraticSplit) -> jax.Array:
    """Largest relative mismatch between the quartic and the product of its split,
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


SPLIT_TOLERANCE = 1e-11
"""Relative residual of the split above which the robust path is taken."""

def _aberth_roots(a: Polynomial) -> jax.Array:
    """All four roots by the Aberth-Ehrlich simultaneous iteration of the generic
    engine (:func:`tetherjax._spectrum.roots.aberth_roots`, one implementation for
    every degree): slow but globally convergent, used only where the closed-form
    split leaves a residual."""
    coeffs = jnp.stack([jnp.ones_like(a.a3), a.a3, a.a2, a.a1, a.a0], axis=-1)
    return aberth_roots(coeffs)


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
    for _ in range(steps):
        p, q = _bairstow_step(a, p, q)
    p_s, q_s, _, _ = _divide(a, p, q)
    return QuadraticSplit(p, q, p_s, q_s)


def _fallback_split(a: Polynomial) -> QuadraticSplit:
    return _split_from_roots(a, _aberth_roots(a), steps=8)


def _restart(a: Polynomial, split: QuadraticSplit, solve) -> QuadraticSplit:
    """Re-solve, with ``solve``, the elements of ``split`` whose residual exceeds
    SPLIT_TOLERANCE: up to an eighth of the batch at a time is gathered, solved and
    scattered back, in a loop that does not run at all when no element needs it.
    Each element's result depends on that element alone, and the gathered batch is a
    multiple of 256 long (no scalar loop tails), so results do not depend on how a grid
    is chunked."""
    shape = a.a3.shape
    flat = Polynomial(*(x.reshape(-1) for x in a))
    todo = (split_residual(a, split) > SPLIT_TOLERANCE).reshape(-1)
    n = todo.shape[0]
    capacity = min(n, -(-(64 + n // 8) // 256) * 256)

    def restart_some(state):
        out, todo = state
        # Padding indices point past the end: gathered clipped, their scatters dropped.
        (idx,) = jnp.nonzero(todo, size=capacity, fill_value=n)
        fixed = solve(Polynomial(*(x.at[idx].get(mode="clip") for x in flat)))
        out = QuadraticSplit(*(x.at[idx].set(y, mode="drop") for x, y in zip(out, fixed)))
        return out, todo.at[idx].set(False, mode="drop")

    start = QuadraticSplit(*(x.reshape(-1) for x in split))
    out, _ = jax.lax.while_loop(lambda state: jnp.any(state[1]), restart_some, (start, todo))
    return QuadraticSplit(*(x.reshape(shape) for x in out))


def robust_split(a: Polynomial) -> QuadraticSplit:
    """Split the quartic into two real quadratic factors, robustly and cheaply.

    1. The undamped split polished by UNDAMPED_STEPS Bairstow steps: cheap, and enough
       for the weakly damped, weakly coupled systems that make up most of any map.
    2. Where its residual stays above SPLIT_TOLERANCE: Ferrari's split
       (:func:`split_quartic`), exact in exact arithmetic.
    3. Where even that fails (no point the tests sample; a guard, e.g. for nearly
       repeated roots): the Aberth-Ehrlich iteration.
    Steps 2 and 3 run only on the elements that need them (:func:`_restart`).
    """
    first = _polish(a, *_undamped_start(a), UNDAMPED_STEPS)
    return _restart(a, _restart(a, first, split_quartic), _fallback_split)


def _ordered(s: QuadraticSplit) -> QuadraticSplit:
    """Fast mode (larger q, the squared undamped frequency) first."""
    swap = s.q_slow > s.q_fast
    return QuadraticSplit(
        jnp.where(swap, s.p_slow, s.p_fast),
        jnp.where(swap, s.q_slow, s.q_fast),
        jnp.where(swap, s.p_fast, s.p_slow),
        jnp.where(swap, s.q_fast, s.q_slow),
    )


@jax.custom_jvp
def quartic_roots(a3: jax.Array, a2: jax.Array, a1: jax.Array, a0: jax.Array) -> jax.Array:
    """Roots of σ⁴ + a3 σ³ + a2 σ² + a1 σ + a0 for the two-mode quartics of this model.

    Returns:
        Complex array of shape ``(..., 4)``: the fast mode's pair, then the slow mode's
        (ordered by the factors' q, the squared undamped frequencies), each with the
        root of positive imaginary part first.
    """
    s = _ordered(robust_split(Polynomial(a3, a2, a1, a0)))
    f1, f2 = _quadratic_roots(s.p_fast, s.q_fast)
    s1, s2 = _quadratic_roots(s.p_slow, s.q_slow)
    return jnp.stack([f1, f2, s1, s2], axis=-1)


@quartic_roots.defjvp
def _quartic_roots_jvp(primals, tangents):
    a3, a2, a1, a0 = primals
    roots = quartic_roots(*primals)
    da3, da2, da1, da0 = (jnp.asarray(t)[..., None].astype(roots.dtype) for t in tangents)
    b3, b2, b1 = (x[..., None].astype(roots.dtype) for x in (a3, a2, a1))
    # Implicit function theorem on P(s; a) = 0:  ds = -(∂P/∂a · da) / P'(s).
    dp = ((da3 * roots + da2) * roots + da1) * roots + da0
    dp_ds = ((4.0 * roots + 3.0 * b3) * roots + 2.0 * b2) * roots + b1
    return roots, -dp / dp_ds


def _safe_polynomial(p: Params) -> tuple[Polynomial, jax.Array]:
    """The dimensionless polynomial with a harmless stand-in, (σ² + 1)(σ² + 4) plus a
    little damping, where no steady state exists (double-where: no NaN reaches the
    solver or its gradient), and the validity mask."""
    a = dimensionless_polynomial(p)
    valid = equilibrium(p).valid
    stand_in = (1.0, 5.0, 1.0, 4.0)
    return Polynomial(*(jnp.where(valid, x, y) for x, y in zip(a, stand_in))), valid


@jax.jit
def eigenvalues(p: Params) -> jax.Array:
    """Eigenvalues of the state matrix of Eqs. (15)-(16), without eigenvectors.

    Args:
        p: parameters; fields broadcast together.

    Returns:
        Complex array of shape ``p.shape + (4,)`` (1/s): the fast (mostly radial) mode's
        pair, then the slow (mostly along-track) mode's, each with its root of positive
        imaginary part first.  NaN where no steady state exists.
    """
    p = p.broadcast()
    safe, valid = _safe_polynomial(p)
    roots = quartic_roots(*safe) * p.omega[..., None].astype(jnp.complex128)
    return jnp.where(valid[..., None], roots, jnp.complex128(jnp.nan))


def _largest_real_root(p: jax.Array, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Real part and |imaginary part| of the root of σ² + p σ + q with the larger
    real part, without forming complex numbers and without cancellation."""
    half = -0.5 * p
    disc = 0.25 * p * p - q
    oscillating = disc < 0
    root_disc = jnp.sqrt(jnp.abs(disc))
    big = half - root_disc  # the real root of larger magnitude when p > 0
    small = q / jnp.where(big == 0, -1.0, big)
    real_top = jnp.where(p > 0, jnp.where(big == 0, 0.0, small), half + root_disc)
    return jnp.where(oscillating, half, real_top), jnp.where(oscillating, root_disc, 0.0)


@jax.custom_jvp
def least_stable_root(a3: jax.Array, a2: jax.Array, a1: jax.Array, a0: jax.Array):
    """Real part and |imaginary part| of the root of largest real part of the quartic
    σ⁴ + a3 σ³ + a2 σ² + a1 σ + a0, straight from its split (no complex arithmetic):
    the cheap path for growth rates.  Differentiable like :func:`quartic_roots`."""
    s = robust_split(Polynomial(a3, a2, a1, a0))
    re_f, im_f = _largest_real_root(s.p_fast, s.q_fast)
    re_s, im_s = _largest_real_root(s.p_slow, s.q_slow)
    fast_wins = re_f >= re_s
    return jnp.where(fast_wins, re_f, re_s), jnp.where(fast_wins, im_f, im_s)


@least_stable_root.defjvp
def _least_stable_root_jvp(primals, tangents):
    out = least_stable_root(*primals)
    roots, droots = jax.jvp(quartic_roots, primals, tangents)
    index = jnp.argmax(roots.real, axis=-1)[..., None]
    top = jnp.take_along_axis(roots, index, axis=-1)[..., 0]
    dtop = jnp.take_along_axis(droots, index, axis=-1)[..., 0]
    sign = jnp.where(top.imag >= 0, 1.0, -1.0)
    return out, (dtop.real, sign * dtop.imag)


def _least_stable(p: Params) -> tuple[jax.Array, jax.Array]:
    p = p.broadcast()
    safe, valid = _safe_polynomial(p)
    re, im = least_stable_root(*safe)
    return jnp.where(valid, re * p.omega, jnp.nan), jnp.where(valid, im * p.omega, jnp.nan)


@jax.jit
def growth_rate(p: Params) -> jax.Array:
    """Largest real part of the eigenvalues (1/s): positive means the swinging grows.
    NaN where no steady state exists."""
    return _least_stable(p)[0]


class LeastStableMode(NamedTuple):
    """The mode with the largest real part: ``growth_rate`` (1/s) and its angular
    ``frequency`` |Im s| (rad/s)."""

    growth_rate: jax.Array
    frequency: jax.Array


@jax.jit
def least_stable_mode(p: Params) -> LeastStableMode:
    """Growth rate and frequency of the least stable mode (NaN where invalid)."""
    return LeastStableMode(*_least_stable(p))


def _unit_phase(u: jax.Array) -> jax.Array:
    """conj(u)/|u|, the factor that turns u real and non-negative (1 where u = 0)."""
    size = jnp.abs(u)
    safe = jnp.where(size > 0, u, jnp.ones_like(u))
    return jnp.where(size > 0, jnp.conj(safe) / jnp.abs(safe).astype(u.dtype), jnp.ones_like(u))


def eigenvectors_for(a: jax.Array, vals: jax.Array) -> jax.Array:
    """Eigenvectors of state matrices ``a`` (..., 4, 4) of the (x, z, ẋ, ż) form for
    their eigenvalues ``vals`` (..., 4), from the null space of A - sI.

    For A = [[0, I], [-K, -C]], (A - sI) (u, s u) = 0 iff (s² I + s C + K) u = 0, and
    the null vector of that 2x2 matrix M is (m12, -m11) or (m22, -m21), whichever is
    the longer (the better conditioned).  Each column is scaled to unit 2-norm with its
    x component real and non-negative.
    """
    k = -a[..., 2:, :2].astype(vals.dtype)
    c = -a[..., 2:, 2:].astype(vals.dtype)
    s = vals[..., None, None, :]  # (..., 1, 1, 4): one eigenvalue per column
    eye = jnp.broadcast_to(jnp.eye(2, dtype=vals.dtype)[..., None], k.shape + (4,))
    m = s * s * eye + s * c[..., None] + k[..., None]
    m11, m12, m21, m22 = m[..., 0, 0, :], m[..., 0, 1, :], m[..., 1, 0, :], m[..., 1, 1, :]
    first = jnp.abs(m12) ** 2 + jnp.abs(m11) ** 2 >= jnp.abs(m22) ** 2 + jnp.abs(m21) ** 2
    ux = jnp.where(first, m12, m22)
    uz = jnp.where(first, -m11, -m21)
    vec = jnp.stack([ux, uz, vals * ux, vals * uz], axis=-2)
    norm = jnp.sqrt(jnp.sum(jnp.abs(vec) ** 2, axis=-2, keepdims=True)).astype(vals.dtype)
    return vec * _unit_phase(ux)[..., None, :] / norm


@jax.jit
def eigenmodes(p: Params) -> tuple[jax.Array, jax.Array]:
    """Eigenvalues and eigenvectors of the state matrix of Eqs. (15)-(16).

    Returns:
        ``(values, vectors)``: values of shape ``p.shape + (4,)`` (1/s) ordered as by
        :func:`eigenvalues`; vectors of shape ``p.shape + (4, 4)``, column j belonging to
        values[..., j], components (x, z, ẋ, ż), unit 2-norm, x real and non-negative.
    """
    vals = eigenvalues(p)
    return vals, eigenvectors_for(state_matrix(p), vals)


@jax.jit
def note_mode_shape(vectors: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The (x, z) components of eigenvectors normalised as in Table 1 of the Note:
    |x|² + |z|² = 1 with x real and non-negative.

    Args:
        vectors: eigenvectors (..., 4, 4) with one eigenvector per column.

    Returns:
        ``(x, z)``, each of shape (..., 4): x real, z complex.
    """
    x = vectors[..., 0, :]
    z = vectors[..., 1, :]
    norm = jnp.sqrt(jnp.abs(x) ** 2 + jnp.abs(z) ** 2)
    return jnp.abs(x) / norm, z * _unit_phase(x) / norm.astype(z.dtype)
