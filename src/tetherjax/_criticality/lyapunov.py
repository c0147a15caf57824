"""First Lyapunov coefficient of a Hopf point, for any vector field, by Kuznetsov's
invariant formula with the multilinear forms from nested forward-mode autodiff.

At a steady state x0 of ẋ = f(x) whose Jacobian A = Df(x0) has a simple pair of
eigenvalues ±iω0 (ω0 > 0) and no other eigenvalue on the imaginary axis, the motion on
the centre manifold has the normal form (Kuznetsov, *Elements of Applied Bifurcation
Theory*, 3rd ed., Sec. 3.5, Eqs. (3.18)-(3.20); the formula MatCont uses)

    ẇ = iω0 w + c1 w |w|² + O(|w|⁴),        x = x0 + w q + w̄ q̄ + O(|w|²),

    c1 = ½ ⟨p, C(q,q,q̄) − 2 B(q, A⁻¹B(q,q̄)) + B(q̄, (2iω0 I − A)⁻¹ B(q,q))⟩,

    l1 = Re c1 / ω0,

with the normalisation

    A q = iω0 q,   Aᵀ p = −iω0 p,   ⟨q, q⟩ = 1,   ⟨p, q⟩ = 1,   ⟨u, v⟩ = ū · v,

and B, C the second and third derivatives of f at x0 as symmetric multilinear forms,
B(u, v) = D²f(x0)[u, v], C(u, v, w) = D³f(x0)[u, v, w], extended complex-(multi)linearly.
They are computed exactly by nested ``jax.jvp`` (no finite differences) on real
directions; the complex arguments are expanded into real and imaginary parts.

**Sign convention.** l1 < 0: supercritical (a stable small limit cycle is born on the
unstable side of the steady state; the onset is benign); l1 > 0: subcritical (an
unstable cycle on the stable side; past the boundary the swing runs away).  The sign is
invariant under any linear change of coordinates and any positive rescaling of time
(only the value changes: with ⟨q, q⟩ = 1, c1 is in 1/(time · state²) and l1 = Re c1/ω0
in 1/state²).  For the
normal form ẋ = μx − ωy + s x(x² + y²), ẏ = ωx + μy + s y(x² + y²) at μ = 0 it gives
l1 = 2s/ω.

**Eigenvectors, differentiably.**  ``jnp.linalg.eig`` gives a first guess (λ̃, q̃, p̃)
under ``stop_gradient``; q and p are then the solutions of the bordered systems

    [A − λI   p̃] [q]   [0]          [(A − λI)ᴴ  q̃] [p]   [0]
    [q̃ᴴ       0] [s] = [1],         [p̃ᴴ         0] [r] = [1],

non-singular at a simple eigenvalue λ, with λ = ⟨p, A q⟩/⟨p, q⟩ from a first pass, so
every quantity is a smooth function of A (and of x0) that ``jax.grad`` differentiates
through linear solves only, never through the eigen-solver.
"""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._numerics.linear_solve import solve
from .._spectrum.eigenvectors import eig

HOPF_RTOL = 1e-6
"""A pair ±iω0 counts as on the imaginary axis where |Re λ| <= HOPF_RTOL |λ|; another
eigenvalue within HOPF_RTOL · max|λ| of the axis makes the point degenerate."""


class HopfCoefficients(NamedTuple):
    """Normal-form data at one Hopf point (arrays; NaN where ``hopf`` is False).

    Attributes:
        l1: first Lyapunov coefficient Re c1/ω0, units 1/state².
        c1: the complex cubic coefficient of the normal form ẇ = iω0 w + c1 w|w|²
            (module docstring), units 1/(time · state²).
        omega: ω0 > 0, frequency at the Hopf point (1/time).
        eigenvalue: the critical eigenvalue λ ≈ iω0 (its real part is the residual
            distance from the boundary).
        q: right eigenvector, A q = λ q, ⟨q, q⟩ = 1 (complex, (n,)).
        p: left eigenvector, Aᵀ p = λ̄ p, ⟨p, q⟩ = 1 (complex, (n,)).
        hopf: True where A has one simple pair on the imaginary axis (relative
            tolerance :data:`HOPF_RTOL`) and no other eigenvalue there; False for a
            fold (a real eigenvalue nearest the axis), a point off the axis, a
            degenerate point, or non-finite input.
        l1_error: bound on the rounding error of ``l1`` from the sum that forms it
            (:func:`l1_rounding_bound`), units 1/state²: where |l1| is below it the
            sign of l1 is not significant (l1 = 0 within rounding: degenerate).

    Examples:
        >>> import tetherjax as tj
        >>> tj.HopfCoefficients._fields          # what hopf_coefficients returns (see its example)
        ('l1', 'c1', 'omega', 'eigenvalue', 'q', 'p', 'hopf', 'l1_error')
    """

    l1: jax.Array
    c1: jax.Array
    omega: jax.Array
    eigenvalue: jax.Array
    q: jax.Array
    p: jax.Array
    hopf: jax.Array
    l1_error: jax.Array


def l1_rounding_bound(p: jax.Array, terms: list[jax.Array], omega: jax.Array) -> jax.Array:
    """An error bound on l1 = Re ½⟨p, Σ_k t_k⟩/ω0 from the magnitudes of what it sums.

    Each term t_k (n,) (C(q,q,q̄), 2 B(q, A⁻¹B(q,q̄)), B(q̄, (2iω0 − A)⁻¹B(q,q))) is
    added, multiplied by p̄_i and summed over i: in each real part of the result at most
    N = 2n + 2 len(terms) roundings, so by the standard bound for sums and inner
    products (Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd ed.,
    Sec. 3.1, γ_N = N u/(1 − N u), u = eps/2; ×√2 for a complex product, here taken
    as 2) the computed c1 is within 2 γ_N · ½ Σ_i |p_i| Σ_k |t_k,i| of the exact sum
    of the computed terms.  Cancellation is what this measures: at a degenerate Hopf
    point the terms are O(1) and their sum is rounding noise.  (The terms' own errors,
    of the same relative size for well-conditioned solves, are not included.)"""
    n = p.shape[-1]
    big_n = 2 * n + 2 * len(terms)
    u = 0.5 * jnp.finfo(jnp.float64).eps
    gamma = big_n * u / (1.0 - big_n * u)
    mags = sum(jnp.abs(t) for t in terms)
    return 2.0 * gamma * 0.5 * jnp.sum(jnp.abs(p) * mags) / jnp.abs(omega)


def _d1(f, x, u):
    return jax.jvp(f, (x,), (u,))[1]


def bilinear(f: Callable, x0: jax.Array, u: jax.Array, v: jax.Array) -> jax.Array:
    """B(u, v) = D²f(x0)[u, v] for real directions u, v (nested forward mode)."""
    return jax.jvp(lambda y: _d1(f, y, u), (x0,), (v,))[1]


def trilinear(f: Callable, x0, u, v, w) -> jax.Array:
    """C(u, v, w) = D³f(x0)[u, v, w] for real directions (nested forward mode)."""
    return jax.jvp(lambda y: bilinear(f, y, u, v), (x0,), (w,))[1]


def _stacked_bilinear(f, x0, us, vs):
    return jax.vmap(lambda u, v: bilinear(f, x0, u, v))(us, vs)


def _stacked_trilinear(f, x0, us, vs, ws):
    return jax.vmap(lambda u, v, w: trilinear(f, x0, u, v, w))(us, vs, ws)


def _cplx(re, im):
    return jax.lax.complex(re, im)


def _bordered(m: jax.Array, b: jax.Array, c: jax.Array) -> jax.Array:
    """The x of [m b; cᴴ 0][x; s] = [0; 1]."""
    n = m.shape[-1]
    top = jnp.concatenate([m, b[:, None]], axis=1)
    bottom = jnp.concatenate([jnp.conj(c), jnp.zeros((1,), m.dtype)])[None, :]
    rhs = jnp.zeros((n + 1,), m.dtype).at[n].set(1.0)
    return solve(jnp.concatenate([top, bottom], axis=0), rhs)[:n]


def _safe_matrix_np(n: int) -> np.ndarray:
    """A harmless matrix with a simple Hopf pair ±i and eigenvalues −2, −3, ... (the
    double-where stand-in for non-finite input; for n = 1, [[0]])."""
    a = -np.diag(np.arange(n, dtype=np.float64))
    a[0, 0] = 0.0
    if n >= 2:
        a[0, 1], a[1, 0], a[1, 1] = -1.0, 1.0, 0.0
    return a


def _safe_matrix(n: int) -> jax.Array:
    """:func:`_safe_matrix_np` as a JAX constant."""
    return jnp.asarray(_safe_matrix_np(n))


@functools.cache
def _stand_in_pair(n: int) -> tuple[complex, np.ndarray, np.ndarray]:
    """(λ, q̃, p̃) of :func:`critical_pair` for :func:`_safe_matrix`, computed once by
    NumPy (a constant: in the program it was a second eigen-decomposition to compile)."""
    a = _safe_matrix_np(n)
    w, v = np.linalg.eig(a)
    k = int(np.argmax(w.imag))
    wl, ul = np.linalg.eig(a.T)  # aᵀ u = λ u: uᵀ a = λ uᵀ
    u = ul[:, int(np.argmin(np.abs(wl - w[k])))]
    u = u / (u @ v[:, k])
    return complex(w[k]), v[:, k].astype(np.complex128), np.conj(u).astype(np.complex128)


def critical_pair(a: jax.Array):
    """First guess of the critical eigenvalue of the real matrix ``a`` (n, n), under
    ``stop_gradient``: the eigenvalue with Im > 0 nearest the imaginary axis, its right
    and left eigenvectors, and whether it is a Hopf pair (see :class:`HopfCoefficients`).
    Returns (λ, q̃, p̃, hopf)."""
    a = jax.lax.stop_gradient(a)
    n = a.shape[-1]
    finite = jnp.all(jnp.isfinite(a))
    a = jnp.where(finite, a, _safe_matrix(n))
    w, v, u = eig(a)  # rows of u: left eigenvectors, uᵀ A = λ uᵀ
    scale = jnp.max(jnp.abs(w))
    upper = jnp.imag(w) > HOPF_RTOL * scale
    dist = jnp.where(upper, jnp.abs(jnp.real(w)), jnp.inf)
    k = jnp.argmin(dist)
    lam = w[k]
    # Every other eigenvalue (the conjugate partner excluded) must be off the axis.
    partner = jnp.argmin(jnp.abs(w - jnp.conj(lam)))
    idx = jnp.arange(n)
    others = jnp.where((idx == k) | (idx == partner), jnp.inf, jnp.abs(jnp.real(w)))
    hopf = (
        finite
        & jnp.isfinite(dist[k])
        & (jnp.abs(jnp.real(lam)) <= HOPF_RTOL * jnp.abs(lam))
        & (jnp.min(others, initial=jnp.inf) > HOPF_RTOL * scale)
        & (partner != k)
    )
    return lam, v[:, k], jnp.conj(u[k, :]), hopf


def hopf_coefficients(f: Callable, x0: jax.Array,
                      jacobian: jax.Array | None = None) -> HopfCoefficients:
    """First Lyapunov coefficient and normal-form data of ẋ = f(x) at a steady state.

    One point, no batch axes (``jax.vmap`` it for a batch; it jits and differentiates).

    Args:
        f: the vector field as a function of the state alone, x (n,) -> ẋ (n,) (close
            over time and parameters: ``lambda x: vector_field(0.0, x, args)``).
        x0: the steady state (n,), f(x0) = 0.
        jacobian: A = Df(x0) (n, n) if already known; default ``jax.jacfwd(f)(x0)``.
            It must be the Jacobian of the same ``f`` for the formula to hold.

    Returns:
        :class:`HopfCoefficients`; the formula, normalisation and sign convention are
        in the module docstring.  NaN (and ``hopf`` False) where x0 or A is not finite
        or A has no simple Hopf pair.

    Examples:
        >>> import jax
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> def f(x, mu=0.0):                       # the Hopf normal form at mu = 0 (supercritical)
        ...     r2 = x[0] ** 2 + x[1] ** 2
        ...     return jnp.array([mu * x[0] - x[1] - x[0] * r2, x[0] + mu * x[1] - x[1] * r2])
        ...
        >>> h = jax.jit(lambda x0: tj.hopf_coefficients(f, x0))(jnp.zeros(2))
        >>> print(f"l1 = {float(h.l1):.6f}, ω0 = {float(h.omega):.6f}, Hopf point: {bool(h.hopf)}")
        l1 = -2.000000, ω0 = 1.000000, Hopf point: True
    """
    x0 = jnp.asarray(x0, dtype=jnp.float64)
    a = jax.jacfwd(f)(x0) if jacobian is None else jnp.asarray(jacobian, dtype=jnp.float64)
    n = a.shape[-1]
    ok_in = jnp.all(jnp.isfinite(a)) & jnp.all(jnp.isfinite(x0))
    lam0, q0, p0, hopf = critical_pair(a)
    hopf = hopf & ok_in
    # Double-where: a point that is not a Hopf point computes on the stand-in matrix
    # (pair ±i), so that neither values nor gradients see a singular solve.
    a = jnp.where(hopf, a, _safe_matrix(n))
    x0 = jnp.where(hopf, x0, 0.0)
    stand_in = _stand_in_pair(n)
    lam0 = jnp.where(hopf, lam0, stand_in[0])
    q0 = jnp.where(hopf, q0, stand_in[1])
    p0 = jnp.where(hopf, p0, stand_in[2])

    ac = a.astype(jnp.complex128)
    eye = jnp.eye(n, dtype=jnp.complex128)

    def eigvecs(lam):
        q = _bordered(ac - lam * eye, p0, q0)
        p = _bordered(jnp.conj(ac - lam * eye).T, q0, p0)
        return q, p

    q1, p1 = eigvecs(lam0)
    lam = jnp.vdot(p1, ac @ q1) / jnp.vdot(p1, q1)  # Rayleigh quotient: differentiable λ
    q, p = eigvecs(lam)
    q = q / jnp.sqrt(jnp.vdot(q, q).real).astype(jnp.complex128)
    p = p / jnp.conj(jnp.vdot(p, q))
    omega = jnp.imag(lam)

    fx = lambda x: jnp.asarray(f(x), dtype=jnp.float64)  # noqa: E731
    # The forms are evaluated on stacks of real directions, one vmapped trace per
    # stage (instead of one per term), which keeps the compiled program small.
    qa, qb = jnp.real(q), jnp.imag(q)
    b1 = _stacked_bilinear(fx, x0, jnp.stack([qa, qb, qa]), jnp.stack([qa, qb, qb]))
    b_aa, b_bb, b_ab = b1[0], b1[1], b1[2]
    h11 = b_aa + b_bb  # B(q, q̄), real
    h20 = _cplx(b_aa - b_bb, 2.0 * b_ab)  # B(q, q)
    r = solve(a, h11)  # A⁻¹ B(q, q̄), real
    g = solve(2j * omega.astype(jnp.complex128) * eye - ac, h20)
    gr, gi = jnp.real(g), jnp.imag(g)
    b2 = _stacked_bilinear(fx, x0, jnp.stack([qa, qb, qa, qb, qa, qb]),
                           jnp.stack([r, r, gr, gi, gi, gr]))
    b_qr = _cplx(b2[0], b2[1])  # B(q, r)
    # B(q̄, g) = B(a, gr) + B(b, gi) + i (B(a, gi) − B(b, gr))
    b_qbar_g = _cplx(b2[2] + b2[3], b2[4] - b2[5])
    # C(q, q, q̄) = C(a,a,a) + C(a,b,b) + i (C(a,a,b) + C(b,b,b)) (symmetry of C)
    c3 = _stacked_trilinear(fx, x0, jnp.stack([qa, qa, qa, qb]), jnp.stack([qa, qb, qa, qb]),
                            jnp.stack([qa, qb, qb, qb]))
    c_qqqbar = _cplx(c3[0] + c3[1], c3[2] + c3[3])
    inner = c_qqqbar - 2.0 * b_qr + b_qbar_g
    c1 = 0.5 * jnp.vdot(p, inner)
    l1 = jnp.real(c1) / omega
    l1_error = l1_rounding_bound(p, [c_qqqbar, 2.0 * b_qr, b_qbar_g], omega)
    nan = jnp.nan
    cnan = jnp.complex128(nan)
    return HopfCoefficients(
        l1=jnp.where(hopf, l1, nan),
        c1=jnp.where(hopf, c1, cnan),
        omega=jnp.where(hopf, omega, nan),
        eigenvalue=jnp.where(hopf, lam, cnan),
        q=jnp.where(hopf, q, cnan),
        p=jnp.where(hopf, p, cnan),
        hopf=hopf,
        l1_error=jnp.where(hopf, jax.lax.stop_gradient(l1_error), nan),
    )


def first_lyapunov_coefficient(f: Callable, x0, jacobian=None) -> jax.Array:
    """l1 of :func:`hopf_coefficients` alone (NaN where there is no Hopf pair)."""
    return hopf_coefficients(f, x0, jacobian).l1
