"""Spectrum of the linearized motion: eigenvalues, growth rate, modes.

The eigenvalues are not taken from a general eigen-solver.  The state matrix of
Eqs. (15)-(16) is that of a two-degree-of-freedom system, so its spectrum is the root
set of a real quartic, computed elementwise: the quartic, in the stiffness-scaled form
of :mod:`.coefficients`, is split into the real quadratic factors of its two oscillation
modes (:mod:`.split`), and each factor is solved in closed form.  This is exact to
round-off for any stiffness, vectorises like any elementwise kernel, runs on every JAX
backend, works on inputs sharded over any number of devices, and is differentiable (the
roots carry a custom JVP, ds = -dP(s)/P'(s)).  The real part of each mode is -p/2 of its
factor s² + p s + q, so the small growth rates that decide stability are never obtained
as a difference of large numbers.

Design (issue 12; measured costs in benchmarks/README.md).  XLA:CPU compiles a chain
of elementwise operations into loop fusions, one pass over memory each, and it never
duplicates a divide or a square root into two consumers: with the hardware ``/`` and
``sqrt`` the growth rate compiled to 125 fusions, each streaming up to nine operand
arrays, and ran at ~100 ns per point.  Here every division and root of the path is a
Newton iteration of multiplies and adds (:mod:`tetherjax._numerics.arithmetic`), so
that the whole kernel — steady state, stiffness-scaled coefficients, split, roots —
is ONE fusion that XLA:CPU also splits over all cores; its result is written once
(:func:`tetherjax._numerics.fusion.materialised`) and the guard's test reads it.
The kernels are compiled with 512-bit vectors and (where ``import tetherjax``
could ask for it) LLVM loops that carry four independent vectors, which hides the
latency of the long Newton chains (:mod:`tetherjax._numerics.compilation`: 22 → 11 ms
for ``growth_rate`` at 10⁶ points).  ``growth_rate`` is one fusion of ~1220
operations (~800 flops) per point reading 56 B and writing 8 B; ``eigenvalues`` adds
one pass on the trailing axis of four — each column forms the fast factor from the
slow one and two terms of the fields
(:func:`~tetherjax._spectrum.coefficients.fast_factor_terms`), orders the factors and
takes its root, the one place where the hardware sqrt and divide serve — and writes
64 B per point, into the memory of a donated earlier result if ``out=`` is given (a
fresh 64-MB array costs the operating system's page faults at every call).  A call at
the top level runs the main path alone and the guarded program only if an element
failed (:func:`~tetherjax._spectrum.split.two_stage`), so that the guard's working
memory is not allocated at every call.  No tiles, no gather, no prefix sum: the
kernels work on inputs of any shape and sharding, bit-identical across batch sizes
and shardings: a top-level call on fields sharded over several devices runs each
device's block through the one-device program (``jax.shard_map``, in
:func:`~tetherjax._numerics.compilation.kernel_jit`), whichever fields are sharded and
whichever are scalars.

"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._linearisation.state_matrix import state_matrix
from .._model.params import FIELDS, Params
from .._numerics.arithmetic import reciprocal, sqrt
from .._numerics.compilation import kernel_jit, traced
from .coefficients import (
    Polynomial,
    ScaledPolynomial,
    characteristic_polynomial,
    dimensionless_polynomial,
    fast_factor_terms,
    polynomial_from_coefficients,
    scaled_polynomial,
)
from .split import (
    FAILED,
    SPLIT_TOLERANCE,
    QuadraticSplit,
    failed,
    fast_factor,
    guard_slow_factor,
    main_slow_factor,
    ordered,
    scaled_split,
    split_quartic,
    two_stage,
    unguarded,
    with_guard,
)

__all__ = [
    "Polynomial",
    "QuadraticSplit",
    "SPLIT_TOLERANCE",
    "ScaledPolynomial",
    "characteristic_polynomial",
    "dimensionless_polynomial",
    "eigenmodes",
    "eigenvalues",
    "growth_rate",
    "least_stable_mode",
    "least_stable_mode_unguarded",
    "note_mode_shape",
    "polynomial_from_coefficients",
    "quartic_roots",
    "scaled_polynomial",
    "split_quartic",
]


def _quadratic_root(p: jax.Array, q: jax.Array, first: jax.Array) -> jax.Array:
    """A root of σ² + p σ + q: where ``first``, the one of positive imaginary part
    (of a real pair: the one of larger magnitude), elsewhere the other; a real pair
    is computed without cancellation.

    The hardware square root and division serve here: this is the last pass of the
    kernels that call it (nothing downstream for XLA to split), and on the trailing
    axis of four, where XLA:CPU vectorises four lanes, they cost less than the Newton
    iterations of :mod:`tetherjax._numerics.arithmetic` (measured: the roots pass of
    ``eigenvalues`` 16 → 12 ms at 10⁶ points)."""
    half = -0.5 * p
    disc = 0.25 * p * p - q
    oscillating = disc < 0
    root_disc = jnp.sqrt(jnp.abs(disc))
    big = half - jnp.where(p >= 0, root_disc, -root_disc)
    small = jnp.where(big == 0, 0.0, q / jnp.where(big == 0, 1.0, big))
    re = jnp.where(oscillating, half, jnp.where(first, big, small))
    # NaN factors (no steady state) give NaN in both parts, not NaN + 0j.
    im = jnp.where(oscillating, jnp.where(first, root_disc, -root_disc), jnp.where(disc == disc, 0.0, jnp.nan))
    return jax.lax.complex(re, im)


def _quadratic_roots(p: jax.Array, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Both roots of σ² + p σ + q (see :func:`_quadratic_root`), the one of positive
    imaginary part first."""
    return _quadratic_root(p, q, True), _quadratic_root(p, q, False)


def _value_and_slope(c, dc, s):
    """dP(s) (the tangent of the scaled polynomial at s) and P'(s)."""
    mu, a3, c2, c1, c0 = c
    dmu, da3, dc2, dc1, dc0 = dc
    c3, dc3 = mu * a3, dmu * a3 + mu * da3
    dp = (((dmu * s + dc3) * s + dc2) * s + dc1) * s + dc0
    slope = ((4.0 * mu * s + 3.0 * c3) * s + 2.0 * c2) * s + c1
    return dp, slope


@jax.custom_jvp
def scaled_roots(mu, a3, c2, c1, c0) -> jax.Array:
    """Roots of μ σ⁴ + μ a3 σ³ + c2 σ² + c1 σ + c0 (μ > 0), shape ``(..., 4)``: the fast
    mode's pair, then the slow mode's (ordered by the factors' q, the squared undamped
    frequencies), each with the root of positive imaginary part first."""
    s = scaled_split(ScaledPolynomial(mu, a3, c2, c1, c0))
    f1, f2 = _quadratic_roots(s.p_fast, s.q_fast)
    s1, s2 = _quadratic_roots(s.p_slow, s.q_slow)
    return jnp.stack([f1, f2, s1, s2], axis=-1)


@scaled_roots.defjvp
def _scaled_roots_jvp(primals, tangents):
    roots = scaled_roots(*primals)
    cast = [jnp.asarray(x)[..., None].astype(roots.dtype) for x in primals]
    dcast = [jnp.asarray(t)[..., None].astype(roots.dtype) for t in tangents]
    # Implicit function theorem on P(s; c) = 0:  ds = -(∂P/∂c · dc) / P'(s).
    dp, slope = _value_and_slope(cast, dcast, roots)
    return roots, -dp / slope


def quartic_roots(a3: jax.Array, a2: jax.Array, a1: jax.Array, a0: jax.Array) -> jax.Array:
    """Roots of the monic σ⁴ + a3 σ³ + a2 σ² + a1 σ + a0 for the two-mode quartics of this
    model (see :func:`scaled_roots`; differentiable)."""
    a3 = jnp.asarray(a3, dtype=jnp.float64)
    return scaled_roots(jnp.ones_like(a3), a3, a2, a1, a0)


_STAND_IN = ScaledPolynomial(1.0, 1.0, 5.0, 1.0, 4.0)

_OMEGA = FIELDS.index("omega")

_NAN = complex(float("nan"), float("nan"))
"""NaN in the real and the imaginary part (``jnp.complex128(nan)`` is nan + 0j)."""


def _safe_coefficients(fields: tuple[jax.Array, ...]) -> tuple[ScaledPolynomial, jax.Array]:
    """The scaled polynomial of the Params ``fields`` with a harmless stand-in,
    (σ² + 1)(σ² + 4) plus a little damping, where no steady state exists (double
    where: no NaN reaches the solver or its gradient), and the validity mask."""
    c, valid = scaled_polynomial(Params.tree_unflatten(None, fields))
    return ScaledPolynomial(*(jnp.where(valid, x, y) for x, y in zip(c, _STAND_IN))), valid


def _fields(p: Params) -> tuple[jax.Array, ...]:
    return tuple(p.broadcast().tree_flatten()[0])


def _root_tangent(fields, tangents, roots):
    """Tangent of roots s = σ ω (1/s) of the characteristic polynomial: the implicit
    function theorem on P(σ; c) = 0, dσ = -(∂P/∂c · dc) / P'(σ), and ds = dσ ω + σ dω.
    ``roots`` broadcasts against the fields with trailing axes of its own."""
    (c, _), (dc, _) = jax.jvp(_safe_coefficients, (fields,), (tangents,))
    extra = roots.ndim - jnp.ndim(fields[_OMEGA])
    expand = lambda x: jnp.asarray(x).reshape(jnp.shape(x) + (1,) * extra).astype(roots.dtype)  # noqa: E731
    omega, d_omega = expand(fields[_OMEGA]), expand(tangents[_OMEGA])
    sigma = roots / omega
    dp, slope = _value_and_slope([expand(x) for x in c], [expand(x) for x in dc], sigma)
    tangent = -dp / slope * omega + sigma * d_omega
    # Where there is no root (NaN: no steady state) the derivative is NaN in every
    # mode of differentiation: a term linear in every field's tangent with a NaN
    # coefficient there and 0 elsewhere (the double where of the coefficients would
    # otherwise hand reverse mode a zero; cf. tetherjax._model.masking.nan_unless).
    poison = jnp.where(jnp.isnan(roots), jnp.nan, 0.0).astype(roots.dtype)
    return tangent + poison * sum(expand(t) for t in tangents)


# ------------------------------------------------------------- eigenvalues


def _slow_factor_of(slow_factor, *fields: jax.Array) -> jax.Array:
    """Packed slow factor (split.pack) of the Params ``fields``; NaN where invalid."""
    c, valid = _safe_coefficients(fields)
    return jnp.where(valid, slow_factor(c), _NAN)


_PAIR = (0.0, 0.0, 1.0, 1.0)  # per column of the result: fast (0) or slow (1) pair
_SIGN = (1.0, -1.0, 1.0, -1.0)  # per column: the root of positive (+) or negative imaginary part


def _eigenvalues_from_slow(slow: jax.Array, fields: tuple[jax.Array, ...]) -> jax.Array:
    # One pass after the slow factor, computed on the trailing axis of four with
    # per-column constants (a stack of four arrays is a per-element switch, which
    # XLA:CPU does not vectorise): each column forms the fast factor from the slow one
    # and two terms of the fields (coefficients.fast_factor_terms: no second steady
    # state), orders the two factors and takes its root.  Forming the fast factor in
    # each column, rather than once in a pass of its own, keeps the program's
    # temporaries to the slow factor (16 B per point; see split.two_stage).
    last = lambda x: x[..., None]  # noqa: E731
    p_s, q_s = last(jnp.real(slow)), last(jnp.imag(slow))
    a3, c2_over_mu = fast_factor_terms(Params.tree_unflatten(None, tuple(last(f) for f in fields)))
    p_f = a3 - p_s
    p1, q1, p2, q2 = ordered(p_s, q_s, p_f, c2_over_mu - q_s - p_s * p_f)
    col = lambda x: jnp.asarray(x, dtype=jnp.float64).reshape((1,) * (p1.ndim - 1) + (4,))  # noqa: E731
    slow_column = col(_PAIR) > 0
    p = jnp.where(slow_column, p2, p1)
    q = jnp.where(slow_column, q2, q1)
    roots = _quadratic_root(p, q, col(_SIGN) > 0)
    omega = last(fields[_OMEGA])
    # NaN factors (invalid points) give NaN roots.
    return jax.lax.complex(jnp.real(roots) * omega, jnp.imag(roots) * omega)


@jax.custom_jvp
def _eigenvalues_of_fields(*fields: jax.Array) -> jax.Array:
    # The slow factor (the main path, guarded), then the roots.
    slow = with_guard(partial(_slow_factor_of, main_slow_factor), partial(_slow_factor_of, guard_slow_factor),
                      *fields)
    return _eigenvalues_from_slow(slow, fields)


@_eigenvalues_of_fields.defjvp
def _eigenvalues_of_fields_jvp(primals, tangents):
    roots = _eigenvalues_of_fields(*primals)
    return roots, _root_tangent(primals, tangents, roots)


@kernel_jit
def _eigenvalues(p: Params) -> jax.Array:
    return _eigenvalues_of_fields(*_fields(p))


@kernel_jit(donate_argnames="out", keep_unused=True)
def _eigenvalues_into(p: Params, out: jax.Array) -> jax.Array:
    # ``out`` is not read: its buffer is donated and XLA writes the result into it.
    del out
    return _eigenvalues_of_fields(*_fields(p))


def _eigenvalues_first(p: Params) -> tuple[jax.Array, jax.Array]:
    """The main path alone (split.two_stage): eigenvalues, and whether any failed."""
    fields = _fields(p)
    slow, bad = unguarded(partial(_slow_factor_of, main_slow_factor), *fields)
    return _eigenvalues_from_slow(slow, fields), bad


_eigenvalues_first_only = kernel_jit(_eigenvalues_first)
_eigenvalues_first_into = kernel_jit(lambda p, out: _eigenvalues_first(p), donate_argnames="out", keep_unused=True)


def eigenvalues(p: Params, out: jax.Array | None = None) -> jax.Array:
    """Eigenvalues of the state matrix of Eqs. (15)-(16), without eigenvectors.

    Args:
        p: parameters; fields broadcast together.
        out: optional complex128 array of shape ``p.shape + (4,)`` whose memory
            receives the result (typically the previous call's result, no longer
            needed).  It is *donated*: deleted by the call, its buffer reused.  A
            fresh 10⁶-point result is 64 MB, which the operating system maps and
            zeroes at every call; reusing one saves that (measured in
            benchmarks/README.md: 37–48 → 18–28 ms at 10⁶ points).  Ignored under
            ``jit``, ``vmap`` or ``grad`` (the caller's compilation decides).

    Returns:
        Complex array of shape ``p.shape + (4,)`` (1/s): the fast (mostly radial) mode's
        pair, then the slow (mostly along-track) mode's, each with its root of positive
        imaginary part first.  NaN where no steady state exists.

    Examples:
        >>> import tetherjax as tj
        >>> for s in tj.eigenvalues(tj.Params.paper()):
        ...     print(f"{complex(s):.6e}")
        ...
        -5.248391e-05+1.416267e-02j
        -5.248391e-05-1.416267e-02j
        4.149491e-05+2.234424e-03j
        4.149491e-05-2.234424e-03j
    """
    if traced((p, out)):
        return _eigenvalues(p)
    if out is None:
        vals, bad = _eigenvalues_first_only(p)
    else:
        shape = tuple(p.shape) + (4,)
        if not isinstance(out, jax.Array) or out.shape != shape or out.dtype != jnp.complex128:
            got = f"{type(out).__name__} {getattr(out, 'dtype', '')}{list(getattr(out, 'shape', ()))}"
            raise ValueError(f"out: expected a jax.Array complex128{list(shape)} (the parameters' shape + (4,)), "
                             f"got {got}")
        if out.is_deleted():
            raise ValueError("out: the array has been deleted (already donated to an earlier call)")
        vals, bad = _eigenvalues_first_into(p, out)
    # Two stages (split.two_stage): the guard's program only where the main path failed.
    return _eigenvalues_into(p, vals) if bool(bad) else vals


eigenvalues.lower = _eigenvalues.lower  # type: ignore[attr-defined]  # the compiled kernel, for inspection


# ------------------------------------------------------ least stable mode


def _largest_real_root(p: jax.Array, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Real part and |imaginary part| of the root of σ² + p σ + q with the larger
    real part, without forming complex numbers and without cancellation."""
    half = -0.5 * p
    disc = 0.25 * p * p - q
    oscillating = disc < 0
    root_disc = sqrt(jnp.abs(disc))
    big = half - root_disc  # the real root of larger magnitude when p > 0
    small = q * reciprocal(jnp.where(big == 0, -1.0, big))
    real_top = jnp.where(p > 0, jnp.where(big == 0, 0.0, small), half + root_disc)
    return jnp.where(oscillating, half, real_top), jnp.where(oscillating, root_disc, 0.0)


def _least_stable_of(slow_factor, *fields: jax.Array) -> jax.Array:
    """Packed least stable root (growth rate + i frequency, 1/s) of the Params
    ``fields``: NaN where invalid, the failure mark where ``slow_factor`` failed."""
    c, valid = _safe_coefficients(fields)
    slow = slow_factor(c)
    p_s, q_s = jnp.real(slow), jnp.imag(slow)
    p_f, q_f = fast_factor(c, p_s, q_s)
    re_f, im_f = _largest_real_root(p_f, q_f)
    re_s, im_s = _largest_real_root(p_s, q_s)
    fast_wins = re_f >= re_s
    omega = fields[_OMEGA]
    re = jnp.where(failed(slow), FAILED, jnp.where(fast_wins, re_f, re_s) * omega)
    im = jnp.where(failed(slow), 0.0, jnp.where(fast_wins, im_f, im_s) * omega)  # the mark is FAILED + 0j
    return jnp.where(valid, jax.lax.complex(re, im), _NAN)


def _growth_of(slow_factor, *fields: jax.Array) -> jax.Array:
    """The real part of :func:`_least_stable_of` alone (one real output array)."""
    return jnp.real(_least_stable_of(slow_factor, *fields))


@jax.custom_jvp
def _least_stable_of_fields(*fields: jax.Array) -> jax.Array:
    return with_guard(partial(_least_stable_of, main_slow_factor), partial(_least_stable_of, guard_slow_factor),
                      *fields)


@_least_stable_of_fields.defjvp
def _least_stable_of_fields_jvp(primals, tangents):
    root = _least_stable_of_fields(*primals)
    return root, _root_tangent(primals, tangents, root)


@jax.custom_jvp
def _growth_of_fields(*fields: jax.Array) -> jax.Array:
    return with_guard(partial(_growth_of, main_slow_factor), partial(_growth_of, guard_slow_factor), *fields)


@_growth_of_fields.defjvp
def _growth_of_fields_jvp(primals, tangents):
    growth = _growth_of_fields(*primals)
    root = _least_stable_of_fields(*primals)
    return growth, jnp.real(_root_tangent(primals, tangents, root))


@kernel_jit
def _growth_rate(p: Params) -> jax.Array:
    return _growth_of_fields(*_fields(p))


@kernel_jit
def _growth_rate_first(p: Params) -> tuple[jax.Array, jax.Array]:
    return unguarded(partial(_growth_of, main_slow_factor), *_fields(p))


@two_stage(_growth_rate_first, _growth_rate)
def growth_rate(p: Params) -> jax.Array:
    """Largest real part of the eigenvalues (1/s): positive means the swinging grows.
    NaN where no steady state exists.

    Args:
        p: parameters (:class:`Params`); fields broadcast together.

    Returns:
        Array of shape ``p.shape`` (1/s).

    Examples:
        >>> import tetherjax as tj
        >>> print(f"{float(tj.growth_rate(tj.Params.paper())):.6e} 1/s")   # > 0: the swing grows
        4.149491e-05 1/s
    """


class LeastStableMode(NamedTuple):
    """The mode with the largest real part: ``growth_rate`` (1/s) and its angular
    ``frequency`` |Im s| (rad/s)."""

    growth_rate: jax.Array
    frequency: jax.Array


@kernel_jit
def _least_stable_mode(p: Params) -> LeastStableMode:
    root = _least_stable_of_fields(*_fields(p))
    return LeastStableMode(jnp.real(root), jnp.imag(root))


@kernel_jit
def _least_stable_mode_first(p: Params) -> tuple[LeastStableMode, jax.Array]:
    root, bad = unguarded(partial(_least_stable_of, main_slow_factor), *_fields(p))
    return LeastStableMode(jnp.real(root), jnp.imag(root)), bad


@two_stage(_least_stable_mode_first, _least_stable_mode)
def least_stable_mode(p: Params) -> LeastStableMode:
    """Growth rate and frequency of the least stable mode (NaN where invalid).

    Args:
        p: parameters (:class:`Params`); fields broadcast together.

    Returns:
        ``LeastStableMode(growth_rate, frequency)``: the largest real part (1/s) and
            that mode's angular frequency |Im s| (rad/s), each of shape ``p.shape``.

    Examples:
        >>> import tetherjax as tj
        >>> mode = tj.least_stable_mode(tj.Params.paper())
        >>> print(f"growth {float(mode.growth_rate):.4e} 1/s at {float(mode.frequency):.4e} rad/s")
        growth 4.1495e-05 1/s at 2.2344e-03 rad/s
    """


def least_stable_mode_unguarded(p: Params) -> tuple[LeastStableMode, jax.Array]:
    """The main path of :func:`least_stable_mode` alone, for a caller that runs it
    again with the guard where this reports a failure (the sweep's chunks, which then
    carry no guard's temporaries): the mode, and whether any element failed (the
    modes are then not to be used)."""
    return _least_stable_mode_first(p)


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


    Args:
        p: parameters (:class:`Params`); fields broadcast together.

    Returns:
        ``(values, vectors)``: values of shape ``p.shape + (4,)`` (1/s) ordered as by
        :func:`eigenvalues`; vectors of shape ``p.shape + (4, 4)``, column j belonging to
        values[..., j], components (x, z, ẋ, ż), unit 2-norm, x real and non-negative.

    Examples:
        >>> import tetherjax as tj
        >>> values, vectors = tj.eigenmodes(tj.Params.paper())
        >>> values.shape, vectors.shape
        ((4,), (4, 4))
        >>> x, z = tj.note_mode_shape(vectors)          # Table 1's normalisation
        >>> print(f"slow mode: s = {complex(values[2]):.4e}, x = {float(x[2].real):.4f}")
        slow mode: s = 4.1495e-05+2.2344e-03j, x = 0.1315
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

    Examples:
        >>> import tetherjax as tj
        >>> _, vectors = tj.eigenmodes(tj.Params.paper())
        >>> x, z = tj.note_mode_shape(vectors)
        >>> print(f"{float(x[0].real):.4f} {complex(z[0]):.4f}")       # Table 1: 0.982, 0.0837 + 0.169i
        0.9820 0.0837+0.1692j
    """
    x = vectors[..., 0, :]
    z = vectors[..., 1, :]
    norm = jnp.sqrt(jnp.abs(x) ** 2 + jnp.abs(z) ** 2)
    return jnp.abs(x) / norm, z * _unit_phase(x) / norm.astype(z.dtype)
