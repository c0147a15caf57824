"""``Model.criticality`` (tetherjax._criticality.model): the generic engine's Hopf
boundary with its first Lyapunov coefficient, against the Note's fast path and
textbook models."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tetherjax as tj
from tetherjax._criticality.hopf import CriticalityFlag

from .test_model_boundary import BRUSSELATOR, PITCHFORK


@pytest.mark.slow
def test_brusselator_supercritical_at_b_equals_one_plus_a_squared():
    a = jnp.array([0.7, 1.0, 2.0])
    c = BRUSSELATOR.criticality(BRUSSELATOR.params(a=a), "b", 1.0, 8.0)
    np.testing.assert_allclose(c.value, 1.0 + a**2, rtol=1e-12)
    np.testing.assert_allclose(c.omega, a, rtol=1e-10)  # ω0 = a at the Hopf point
    assert bool(jnp.all(c.supercritical)) and bool(jnp.all(c.l1 < 0))
    assert bool(jnp.all(c.flag == 0))
    # the cycle exists above b*, where the steady state is unstable
    assert bool(jnp.all(c.cycle_side == 1.0))


@pytest.mark.slow
def test_gradient_of_l1_against_finite_differences():
    l1 = lambda a: BRUSSELATOR.criticality(BRUSSELATOR.params(a=a), "b", 1.0, 8.0).l1  # noqa: E731
    g = float(jax.grad(l1)(1.3))
    h = 1e-5
    fd = (float(l1(1.3 + h)) - float(l1(1.3 - h))) / (2 * h)
    assert abs(g - fd) <= 1e-6 * abs(fd)


@pytest.mark.slow
def test_no_hopf_point_is_nan_with_flag_and_nan_gradient():
    c = BRUSSELATOR.criticality(BRUSSELATOR.params(a=1.0), "b", 3.0, 8.0)  # b* = 2 is outside
    assert int(c.flag) == int(CriticalityFlag.NO_CROSSING)
    assert np.isnan(float(c.l1)) and np.isnan(float(c.value))
    g = jax.grad(lambda a: BRUSSELATOR.criticality(BRUSSELATOR.params(a=a), "b", 3.0, 8.0).l1)(1.0)
    assert np.isnan(float(g))
    fold = PITCHFORK.criticality(PITCHFORK.params(), "mu", -1.0, 1.0)  # a real root at 0
    assert int(fold.flag) == int(CriticalityFlag.NOT_HOPF)
    assert np.isnan(float(fold.l1))


@pytest.mark.slow
def test_note_model_matches_the_fast_path():
    p = tj.Params.paper(ea_m=jnp.array([2.0, 20.0]), rho_cds_m=jnp.array([4e-9, 2e-9]))
    fast = tj.criticality(p, "lam", 1e-7, 1e-3)
    m = tj.models.note
    generic = m.criticality(m.params(**{f: getattr(p, f) for f in tj.FIELDS}), "lam", 1e-7, 1e-3)
    np.testing.assert_allclose(generic.value, fast.value, rtol=1e-9)
    np.testing.assert_allclose(generic.omega, fast.omega, rtol=1e-8)
    np.testing.assert_allclose(generic.l1, fast.l1, rtol=1e-6)
    np.testing.assert_array_equal(generic.supercritical, fast.supercritical)


def _fold_model(closed_form):
    """x0' = a x0, x1' = -x1: a real root crosses zero at a = 0 (a fold, no Hopf pair)."""
    kw = ({"equilibrium": lambda p: jnp.zeros(2)} if closed_form
          else {"initial_guess": lambda p: jnp.full(2, 0.1)})  # fmt: skip
    return tj.Model(name="fold", vector_field=lambda t, x, p: jnp.stack([p["a"] * x[0], -x[1]]),
                    parameters={"a": -0.5}, **kw)  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("closed_form", [True, False], ids=["closed-form", "newton"])
def test_criticality_at_a_fold_is_a_flag_not_an_exception(closed_form):
    """Issue 27.7: the masked points were evaluated at the fold itself, where the
    Newton steady state's implicit derivative is a singular linear solve that lineax
    refuses by raising (JaxRuntimeError: CpuCallback error)."""
    model = _fold_model(closed_form)
    p = model.params()
    for hi in (1.0, 1.3):  # a = 0 on the grid, and off it
        c = model.criticality(p, "a", -1.0, hi)
        assert int(c.flag) != int(CriticalityFlag.OK) and np.isnan(float(c.l1))
        g = jax.grad(lambda q: model.criticality(q, "a", -1.0, hi).l1)(p)
        assert np.isnan(float(g["a"]))
    # Off the grid the solve finds the fold and says so.
    assert int(model.criticality(p, "a", -1.0, 1.3).flag) == int(CriticalityFlag.NOT_HOPF)
    if closed_form:
        assert int(model.criticality(p, "a", -1.0, 1.0).flag) == int(CriticalityFlag.NOT_HOPF)


@pytest.mark.slow
def test_repeated_roots_accuracy_as_documented():
    """The accuracy stated in tetherjax._spectrum.roots: an m-fold root moves by at most
    ~ρ (κ eps)^{1/m}; the Hurwitz test decides stability without that error."""
    from tetherjax._spectrum.roots import polynomial_roots

    eps = np.finfo(float).eps
    for m in (2, 3, 4):
        coeffs = np.poly(-np.ones(m))  # (s + 1)^m, exact coefficients, ρ ~ m
        err = np.abs(np.asarray(polynomial_roots(jnp.asarray(coeffs))) + 1.0).max()
        assert err < 10 * m * eps ** (1.0 / m)
        assert err > 1e-3 * eps ** (1.0 / m)  # genuinely that coarse: the bound is real
    # A critically damped oscillator (double root -1): growth -1 + O(1e-8), stable.
    crit = tj.Model(name="critical",
                    vector_field=lambda t, x, p: jnp.stack([x[1], -x[0] - p["c"] * x[1]]),
                    parameters={"c": 2.0}, equilibrium=lambda p: jnp.zeros(2))  # fmt: skip
    assert abs(float(crit.growth_rate(crit.params())) + 1.0) < 10 * 2 * eps**0.5
    assert bool(crit.is_stable(crit.params()))
    # A double root at 0 (a Jordan block): marginal, never stable; growth ~1e-30 = 0.
    jordan = tj.Model(name="jordan", vector_field=lambda t, x, p: jnp.stack([x[1], p["a"] * x[1]]),
                      parameters={"a": 0.0}, equilibrium=lambda p: jnp.zeros(2))  # fmt: skip
    assert not bool(jordan.is_stable(jordan.params()))
    assert abs(float(jordan.growth_rate(jordan.params()))) < 1e-20


@pytest.mark.slow
def test_degenerate_hopf_is_flagged_not_supercritical():
    """Issue 25.9: van der Pol as x' = y, y' = μ(1 - x²)y - x has l1 ∝ μ, zero at its
    Hopf point μ* = 0; the solve returns μ* ~ 1e-32 off the grid, and l1 ~ -1e-33 was
    reported "supercritical, OK" with an amplitude coefficient of 2.4e16.  The error
    bound (rounding of the sum, |dl1/dμ| times the boundary's tolerance) flags it; a
    genuinely small l1 (the normal form with s = -1e-30: l1 = 2s/ω, no cancellation)
    is not flagged, so the test is relative to the terms, not a fixed threshold."""
    from .test_model_boundary import HOPF_NF, VAN_DER_POL

    for lo in (-1.0, -0.7):  # μ* = 0 on the grid, and off it
        c = VAN_DER_POL.criticality(VAN_DER_POL.params(), "mu", lo, 1.0)
        assert int(c.flag) == int(CriticalityFlag.DEGENERATE)
        assert np.isnan(float(c.l1)) and np.isnan(np.asarray(c.amplitude_coefficient)).all()
        assert not bool(c.supercritical)
        assert "flag=DEGENERATE" in repr(c)
    weak = HOPF_NF.criticality(HOPF_NF.params(s=-1e-30), "mu", -0.7, 1.0)
    assert int(weak.flag) == int(CriticalityFlag.OK)
    np.testing.assert_allclose(float(weak.l1), -2e-30, rtol=1e-12)
    assert "flag=OK," in repr(weak)


@pytest.mark.slow
def test_l1_error_bound_is_rounding_sized_at_a_regular_point():
    """At a regular Hopf point the bound is a few ulps of the terms, far below |l1|
    (the Note's example and the Brusselator keep flag OK)."""
    from tetherjax._criticality.lyapunov import hopf_coefficients

    f = lambda x: jnp.stack([-x[1] - x[0] * (x[0] ** 2 + x[1] ** 2),  # noqa: E731
                             x[0] - x[1] * (x[0] ** 2 + x[1] ** 2)])  # fmt: skip
    h = hopf_coefficients(f, jnp.zeros(2))
    np.testing.assert_allclose(float(h.l1), -2.0, rtol=1e-14)
    assert 0 < float(h.l1_error) < 1e-13
    c = tj.criticality(tj.Params.paper(), "lam", 1e-7, 1e-3)
    assert int(c.flag) == 0 and "flag=OK" in repr(c)
    b = BRUSSELATOR.find_boundary(BRUSSELATOR.params(a=jnp.array([1.0, 1.0])), "b",
                                  jnp.array([0.1, 3.0]), 10.0)  # fmt: skip
    assert "flag=['OK' 'NO_CROSSING']" in repr(b) and "kind=['HOPF' 'NONE']" in repr(b)
