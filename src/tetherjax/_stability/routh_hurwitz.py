"""Exact stability by Routh-Hurwitz, the exact critical density gradient λ*, and the
Note's approximate criterion (21).

The characteristic polynomial σ⁴ + a3 σ³ + a2 σ² + a1 σ + a0 (σ = s/ω) is stable iff

    a3 > 0,  a1 > 0,  a0 > 0  and  Δ3 = a3 a2 a1 - a1² - a3² a0 > 0,

Δ3 being the third Hurwitz determinant, the boundary test function: it changes sign
where a pair of roots crosses the imaginary axis (the Hopf crossing of this model).

The tests are evaluated on the stiffness-scaled polynomial μ σ⁴ + μ a3 σ³ + c2 σ² +
c1 σ + c0 = μ × (the monic one), μ = ε/3 > 0 (:mod:`tetherjax._spectrum.coefficients`):
the signs are the same, and the scaled form keeps its digits for stiff tethers where
the monic a0 and Δ3 lose them all (at EA/m ~ 1e18 for the Note's system).  In it
Δ3 = Δ̃3/μ² with Δ̃3 = a3 c2 c1 - c1² - μ a3² c0.

λ enters only k_zx, so a3 and c2 do not depend on λ while c1 = α1 + β1 λ and
c0 = α0 + β0 λ are linear in it.  Δ̃3 is then a quadratic in λ with leading
coefficient -β1² < 0: at fixed values of the other fields the stable set in λ is an
interval, whose upper end is the exact critical gradient λ*.

The quadratic is scaled twice, by powers of two as the spectrum's guard path is
(:mod:`tetherjax._spectrum.split`).  a3 and c1 are proportional to the drag
(c_x ∝ ρ_s C_D S/m, and Z_s of Eq. (25) too), so a3, α1 and β1 are divided by d = 2^k,
a3 = m 2^k with 1 <= m < 2, and every term of Δ̃3 by d²: otherwise Δ̃3 ~ c_x²
underflows for weak drag (ρ_s C_D S/m below ~1e-160 1/m) and a stable point reads
unstable.  And the quadratic is written in t = s λ, s = 2^e with μ = m' 2^e: with the
divided α's and β's, Δ̃3/d² = (A t + B) t + C, A = -(β1/s)², B = (a3 c2 - 2 α1)(β1/s)
- (μ/s) a3² β0, C = a3 c2 α1 - α1² - μ a3² α0.  β1 = 6 μ Z_s/d is of order μ and the
roots of order 1/μ, so in λ itself A ~ μ² underflows to zero for stiff tethers (EA/m
above ~1e158 N/kg for the Note's other values) and λ* is lost, while in t every
coefficient is of order one however small μ (down to STRAIN_MIN/3).  Scaling by a
power of two is exact: wherever the unscaled form neither underflows nor overflows
both give the same bits, signs and roots.  Classification evaluates that quadratic
(the same arithmetic whether its coefficients are computed per point or once per point
of the other axes of a sweep), so elementwise and interval-based sweeps agree exactly,
up to one caveat of XLA's CPU backend: it contracts multiply-adds into FMAs differently
for different array shapes, so at a point whose Δ3 is within one rounding of zero
(λ within ~1e-12 relative of λ*) two shapes of the same computation can disagree.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._equilibrium.steady_state import equilibrium, lam_in_range
from .._model.masking import nan_unless
from .._model.params import Params
from .._numerics.compilation import kernel_jit
from .._numerics.fusion import materialised
from .._spectrum.coefficients import drag_damping, scaled_polynomial


class LambdaForm(NamedTuple):
    """The λ-dependence of the Routh-Hurwitz quantities at fixed other fields, on the
    scaled polynomial, with a3 and c1 divided by ``damping`` = d (module docstring):
    c1 = d (alpha1 + beta1 λ), c0 = alpha0 + beta0 λ, a3 = d × field ``a3``,
    Δ̃3 = μ² Δ3 = d² ((A t + B) t + C) in t = ``scale`` · λ (1/m; ``scale`` = 2^e ≈ μ),
    c2 (field ``a2``), μ.  ``valid`` is True where a steady state exists (λ itself is not
    checked)."""

    a3: jax.Array
    a2: jax.Array
    alpha1: jax.Array
    beta1: jax.Array
    alpha0: jax.Array
    beta0: jax.Array
    A: jax.Array
    B: jax.Array
    C: jax.Array
    valid: jax.Array
    mu: jax.Array
    scale: jax.Array
    damping: jax.Array


def _binary_scale(mu: jax.Array) -> jax.Array:
    """2^e with μ = m 2^e, 1 <= m < 2, e clipped to [-1000, 1000] (so 2^e is a normal
    number): built from μ's exponent bits, exact, without a derivative (a piecewise
    constant).  Arbitrary but harmless where μ is not a positive normal number."""
    bits = jax.lax.bitcast_convert_type(jax.lax.stop_gradient(mu), jnp.int64)
    e = jnp.clip(((bits >> 52) & 0x7FF) - 1023, -1000, 1000)
    return jax.lax.bitcast_convert_type((e + 1023) << 52, jnp.float64)


@jax.jit
def lambda_form(p: Params) -> LambdaForm:
    """Split the Routh-Hurwitz quantities into their λ-free parts and λ-slopes.

    The split is derived from :func:`~tetherjax._spectrum.coefficients.scaled_polynomial`
    itself (its value at λ = 0 and its exact derivative in λ by forward-mode autodiff),
    not from a second copy of the formulas.  ``p.lam`` is ignored, and the result has
    the broadcast shape of the *other* fields only: on a grid whose λ is an axis of its
    own, all the λ-independent work is done once per point of the other axes.
    """
    p0 = p.replace(lam=0.0).broadcast()
    # Exact powers of two (module docstring): d ≈ a3 = 3 c_x divides a3 and c1, which
    # vanish like the drag, and s ≈ μ turns λ into t = s λ.  The λ-slopes come from the
    # tangent dλ = 1/d, so that β1/d and β0/d are formed without underflow.
    d = _binary_scale(3.0 * drag_damping(p0))
    inv_d = 1.0 / d
    d_lam = jax.tree.map(jnp.zeros_like, p0).replace(lam=jnp.broadcast_to(inv_d, p0.shape))
    (poly0, valid), (dpoly, _) = jax.jvp(scaled_polynomial, (p0,), (d_lam,))
    c2, mu = poly0.c2, poly0.mu
    scale = _binary_scale(mu)
    inv_scale = 1.0 / scale
    a3 = poly0.a3 * inv_d
    alpha1, beta1 = poly0.c1 * inv_d, dpoly.c1
    alpha0, beta0 = poly0.c0, dpoly.c0 * d
    beta1_t = beta1 * inv_scale
    a3c2 = a3 * c2
    mu_a3_sq = mu * a3 * a3
    quad_a = -beta1_t * beta1_t
    quad_b = a3c2 * beta1_t - 2.0 * alpha1 * beta1_t - (mu * inv_scale) * a3 * a3 * beta0
    quad_c = a3c2 * alpha1 - alpha1 * alpha1 - mu_a3_sq * alpha0
    return LambdaForm(a3, c2, alpha1, beta1, alpha0, beta0, quad_a, quad_b, quad_c, valid, mu,
                      scale, d)


def stable_in_lambda(form: LambdaForm, lam: jax.Array) -> jax.Array:
    """Routh-Hurwitz test at density gradient(s) ``lam`` from a precomputed
    :class:`LambdaForm` (``lam`` broadcasts against the form's fields)."""
    form, lam, a1, a0, delta3 = _at_lambda(form, lam)
    finite_lam = lam_in_range(lam)
    return form.valid & finite_lam & (form.a3 > 0) & (a1 > 0) & (a0 > 0) & (delta3 > 0)


def _at_lambda(form: LambdaForm, lam):
    """The form and λ broadcast together, with a1, a0 and Δ3 evaluated at λ."""
    lam = jnp.asarray(lam, dtype=jnp.float64)
    shape = jnp.broadcast_shapes(lam.shape, form.a3.shape)
    if shape != form.a3.shape:
        # On a grid the λ-free form is broadcast over λ: computed once per point of
        # the other axes, not once per λ (tetherjax._numerics.fusion).
        form = LambdaForm(*(materialised(x) for x in form))
    lam = jnp.broadcast_to(lam, shape)
    form = LambdaForm(*(jnp.broadcast_to(x, shape) for x in form))
    a1 = form.alpha1 + form.beta1 * lam
    a0 = form.alpha0 + form.beta0 * lam
    t = form.scale * lam
    delta3 = (form.A * t + form.B) * t + form.C
    return form, lam, a1, a0, delta3


@jax.jit
def boundary_function(p: Params) -> jax.Array:
    """Smooth boundary test function: the third Hurwitz determinant

        Δ3 = a3 a2 a1 - a1² - a3² a0     (dimensionless, time in units of 1/ω),

    positive on the stable side and zero where a pair of eigenvalues crosses the
    imaginary axis.  Polynomial in the coefficients, so it is smooth in every field
    and can go straight into a user's optimisation (constraint Δ3 > 0).  NaN where no
    steady state exists.  Evaluated through :func:`lambda_form`, the same arithmetic as
    :func:`is_stable`.  Its size is that of the monic form, ~ c_x²/μ², which leaves
    float64's range at extremes (stiff tethers, EA/m above ~1e150 N/kg at the Note's
    other values: ±inf, the sign kept; drag weaker than ~1e-160 1/m: 0), where
    :func:`is_stable` and :func:`stability_interval`, on the scaled form, stay exact.

    Args:
        p: parameters (:class:`Params`); fields broadcast together.

    Returns:
        Δ3, dimensionless, of shape ``p.shape``.

    Examples:
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> print(float(tj.boundary_function(p)) < 0, bool(tj.is_stable(p)))   # Δ3 < 0: unstable
        True False
    """
    form, lam, _, _, delta3 = _at_lambda(lambda_form(p), p.lam)
    ok = form.valid & lam_in_range(lam)
    inv_mu = 1.0 / jnp.where(ok, form.mu, 1.0)
    d = jnp.where(ok, form.damping, 1.0)
    return jnp.where(ok, delta3 * d * d * inv_mu * inv_mu, jnp.nan)


@kernel_jit
def is_stable(p: Params) -> jax.Array:
    """Exact asymptotic stability of the linearized motion, Eqs. (15)-(16), by the
    Routh-Hurwitz conditions of the characteristic polynomial (no eigen-decomposition).


    Args:
        p: parameters (:class:`Params`); fields broadcast together.

    Returns:
        Boolean array of shape ``p.shape``; False wherever no steady state exists or an
        input is NaN, infinite or non-physical.

    Examples:
        >>> import jax.numpy as jnp
        >>> import tetherjax as tj
        >>> print(tj.is_stable(tj.Params.paper(lam=jnp.array([1e-5, 1.5e-4]))))
        [ True False]
    """
    shapes = {jnp.shape(x) for x in p.tree_flatten()[0]} - {()}
    if len(shapes) > 1:
        # A grid from broadcast axes: lambda_form works on the λ-free axes only.
        return stable_in_lambda(lambda_form(p), p.lam)
    # Elementwise points: one XLA fusion (tetherjax._numerics.arithmetic).
    p = p.broadcast()
    return stable_in_lambda(lambda_form(p), p.lam)


class StabilityInterval(NamedTuple):
    """Open interval (lo, hi) of λ (1/m) in which the system is stable, all other
    fields fixed; NaN bounds and ``nonempty`` False where no λ >= 0 is stable."""

    lo: jax.Array
    hi: jax.Array
    nonempty: jax.Array


def _quadratic_roots_real(a, b, c):
    """Real roots (small, large) of a x² + b x + c with a < 0, without cancellation."""
    disc = b * b - 4.0 * a * c
    real = disc >= 0
    root = jnp.sqrt(jnp.where(real, disc, 0.0))
    q = -0.5 * (b + jnp.where(b >= 0, root, -root))
    q_safe = jnp.where(q == 0, 1.0, q)
    r1 = jnp.where(q == 0, 0.0, c / q_safe)
    r2 = q / a
    return jnp.minimum(r1, r2), jnp.maximum(r1, r2), real


class IntervalParts(NamedTuple):
    """The pieces of the stable λ-interval before it is clipped to λ >= 0 (1/m):
    ``lo`` = max(lower root of Δ3, -α0/β0), ``hi`` = min(upper root of Δ3, -α1/β1),
    the two roots of Δ3 themselves, and ``ok``: a steady state, real roots, A < 0 and
    a3 > 0 (λ-values finite but meaningless where ``ok`` is False)."""

    lo: jax.Array
    hi: jax.Array
    delta3_lo: jax.Array
    delta3_hi: jax.Array
    ok: jax.Array


def interval_parts(form: LambdaForm) -> IntervalParts:
    """:class:`IntervalParts` of a :class:`LambdaForm`: Δ3(λ) > 0 between the two
    real roots of the quadratic, a0 > 0 above -α0/β0, a1 > 0 below -α1/β1."""
    lo, hi, real = _quadratic_roots_real(form.A, form.B, form.C)
    # The roots are in t = scale λ (exact power of two, see LambdaForm).
    inv_scale = 1.0 / form.scale
    d3_lo, d3_hi = lo * inv_scale, hi * inv_scale
    # a0 > 0 and a1 > 0 as bounds on λ (β0 > 0 and β1 < 0 for a trailing subsatellite).
    beta0 = jnp.where(form.beta0 == 0, 1.0, form.beta0)
    beta1 = jnp.where(form.beta1 == 0, -1.0, form.beta1)
    lo = jnp.maximum(d3_lo, jnp.where(form.beta0 > 0, -form.alpha0 / beta0, -jnp.inf))
    hi = jnp.minimum(d3_hi, jnp.where(form.beta1 < 0, -form.alpha1 / beta1, jnp.inf))
    ok = form.valid & real & (form.A < 0) & (form.a3 > 0)
    return IntervalParts(lo, hi, d3_lo, d3_hi, ok)


def interval_from_form(form: LambdaForm) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(lo, hi, ok) of the stable λ-interval from a :class:`LambdaForm` (the form's
    shape; lo, hi finite but meaningless where ``ok`` is False): the
    :func:`interval_parts` clipped to λ >= 0.  :func:`stability_interval` masks it;
    the risk estimators use it directly on the form they already have."""
    parts = interval_parts(form)
    lo = jnp.maximum(parts.lo, 0.0)
    return lo, parts.hi, parts.ok & (parts.hi > lo)


@jax.jit
def stability_interval(p: Params) -> StabilityInterval:
    """The λ-interval of stability at the other fields of ``p`` (``p.lam`` ignored).

    Δ3(λ) > 0 between the two real roots of the quadratic; a0 > 0 above -α0/β0; and
    a1 > 0 below -α1/β1.  The interval is clipped to λ >= 0.

    Args:
        p: parameters (:class:`Params`); fields broadcast together. ``p.lam`` is ignored.

    Returns:
        ``StabilityInterval(lo, hi, nonempty)``: λ (1/m) is stable for lo < λ < hi;
            NaN bounds and ``nonempty`` False where no λ >= 0 is.

    Examples:
        >>> import tetherjax as tj
        >>> lo, hi, nonempty = tj.stability_interval(tj.Params.paper())
        >>> print(f"stable for {float(lo):g} < λ < {float(hi):.6e} 1/m: {bool(nonempty)}")
        stable for 0 < λ < 2.199642e-05 1/m: True
    """
    lo, hi, ok = interval_from_form(lambda_form(p))
    shape = p.shape
    return StabilityInterval(
        # nan_unless, not where(ok, ., nan): the derivatives of a NaN bound are NaN.
        lo=jnp.broadcast_to(nan_unless(ok, jnp.where(ok, lo, 0.0), p), shape),
        hi=jnp.broadcast_to(nan_unless(ok, jnp.where(ok, hi, 0.0), p), shape),
        nonempty=jnp.broadcast_to(ok, shape),
    )


@jax.jit
def lambda_crit(p: Params) -> jax.Array:
    """Exact critical density gradient λ* (1/m): the λ at which the system loses
    stability, all other fields from ``p`` (``p.lam`` is ignored).

    It is the larger root of the Hurwitz determinant Δ3(λ) = A λ² + B λ + C (see the
    module docstring), in closed form, hence differentiable with respect to every other
    field (``jax.grad``, ``jax.jacfwd``).  NaN where no steady state exists or no
    λ >= 0 is stable (for instance without drag, ρ_s C_D S/m = 0, nothing damps).

    Args:
        p: parameters (:class:`Params`); fields broadcast together. ``p.lam`` is ignored.

    Returns:
        λ* (1/m), shape ``p.shape``.

    Examples:
        >>> import jax
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> print(f"λ* = {float(tj.lambda_crit(p)):.6e} 1/m")
        λ* = 2.199642e-05 1/m
        >>> print(f"dλ*/d(EA/m) = {float(jax.grad(tj.lambda_crit)(p).ea_m):.4e} (1/m)/(N/kg)")
        dλ*/d(EA/m) = 1.1449e-06 (1/m)/(N/kg)
    """
    return stability_interval(p).hi


@jax.jit
def lambda_crit_approx(p: Params) -> jax.Array:
    """The Note's approximate criterion, the right-hand side of Eq. (21) (1/m):

        λ < 3 {1 - Z_s²/(2 l0²)} / {R ε (1 - Ω/ω)},   ε = (l_s - l0)/l0      (21)

    derived with ε << 1 and l0/R << 1.  ``p.lam`` is ignored.  NaN where no steady
    state exists.

    Args:
        p: parameters (:class:`Params`); fields broadcast together. ``p.lam`` is ignored.

    Returns:
        The right-hand side of Eq. (21) (1/m), shape ``p.shape``.

    Examples:
        >>> import tetherjax as tj
        >>> p = tj.Params.paper()
        >>> print(f"Eq. (21): {float(tj.lambda_crit_approx(p)):.6e} 1/m, exact {float(tj.lambda_crit(p)):.6e} 1/m")
        Eq. (21): 2.246543e-05 1/m, exact 2.199642e-05 1/m
    """
    shape = p.shape
    p = p.replace(lam=0.0).broadcast()
    eq = equilibrium(p)
    value = 3.0 * (1.0 - eq.Z**2 / (2.0 * p.l0**2)) / (
        p.radius * eq.strain * (1.0 - p.omega_earth / p.omega)
    )
    return jnp.broadcast_to(value, shape)
