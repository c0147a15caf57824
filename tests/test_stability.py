"""Routh-Hurwitz stability, the exact λ* and Eq. (21), against LAPACK and bisection."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tetherjax as tj
from tetherjax._stability.routh_hurwitz import lambda_form, stable_in_lambda

from .domain import extreme_params, note_groups, random_params


def _lapack_growth(p):
    return np.linalg.eigvals(np.asarray(tj.state_matrix(p))).real.max(axis=-1)


@pytest.mark.parametrize("sampler", [random_params, note_groups], ids=["whole-domain", "note-groups"])
def test_routh_hurwitz_agrees_with_sign_of_growth_rate(sampler):
    p = sampler(np.random.default_rng(10), 20000)
    ok = np.asarray(tj.equilibrium(p).valid)
    stable = np.asarray(tj.is_stable(p))[ok]
    vals = np.linalg.eigvals(np.asarray(tj.state_matrix(p))[ok])
    growth = vals.real.max(axis=-1)
    scale = np.abs(vals).max(axis=-1)
    clear = np.abs(growth) > 1e-11 * scale  # outside LAPACK's round-off of the boundary
    assert clear.mean() > 0.85
    assert 0.05 < stable.mean() < 0.95  # both outcomes are exercised
    np.testing.assert_array_equal(stable[clear], growth[clear] < 0)
    # Against the kernel's own growth rate, whose real parts carry no cancellation.
    kernel = np.asarray(tj.growth_rate(p))[ok]
    clear = np.abs(kernel) > 1e-13 * scale
    assert clear.mean() > 0.95
    np.testing.assert_array_equal(stable[clear], kernel[clear] < 0)


def _bisect_lambda_crit(p, hi, iterations=80):
    """Bisection on the sign of the LAPACK growth rate, λ in [0, hi]."""
    lo = np.zeros_like(hi)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        unstable = _lapack_growth(p.replace(lam=mid)) > 0
        hi = np.where(unstable, mid, hi)
        lo = np.where(unstable, lo, mid)
    return 0.5 * (lo + hi)


def test_lambda_crit_agrees_with_bisection():
    p = note_groups(np.random.default_rng(11), 300)
    exact = np.asarray(tj.lambda_crit(p))
    ok = np.isfinite(exact)
    assert ok.mean() > 0.9
    q = tj.Params(*(np.asarray(getattr(p.broadcast(), f))[ok] for f in tj.FIELDS))
    bisected = _bisect_lambda_crit(q, hi=np.full(ok.sum(), 1.0))
    np.testing.assert_allclose(exact[ok], bisected, rtol=1e-8)


def test_paper_lambda_crit_and_eq21():
    p = tj.Params.paper()
    assert np.isclose(tj.lambda_crit_approx(p), 2.2465e-5, rtol=1e-4)  # printed: 2.25e-5
    lam_star = float(tj.lambda_crit(p))
    assert np.isclose(lam_star, float(_bisect_lambda_crit(p, np.array(1e-3))), rtol=1e-9)
    # The Note's two cases sit on either side of it.
    assert not bool(tj.is_stable(p)) and bool(tj.is_stable(p.replace(lam=2e-5)))
    assert float(tj.boundary_function(p.replace(lam=lam_star))) == pytest.approx(0.0, abs=1e-12)


def test_eq21_approaches_exact_for_small_strain_and_short_tether():
    """Eq. (21) assumes ε << 1 and l0/R << 1: its error shrinks as those shrink."""
    errors = []
    for ea_m in (5.0, 50.0, 500.0, 5000.0):
        p = tj.Params.paper(ea_m=ea_m, l0=1e4, rho_cds_m=1e-10)
        exact, approx = float(tj.lambda_crit(p)), float(tj.lambda_crit_approx(p))
        errors.append(abs(approx - exact) / exact)
    assert errors == sorted(errors, reverse=True)
    assert errors[-1] < 1e-3


def test_lambda_crit_gradients_match_finite_differences():
    p = tj.Params.paper()
    grad = jax.grad(lambda q: tj.lambda_crit(q))(p)
    assert float(grad.lam) == 0.0  # p.lam is ignored
    for field in ("ea_m", "rho_cds_m", "radius", "omega", "omega_earth", "l0"):
        x = getattr(p, field)
        h = 1e-5 * x
        fd = (float(tj.lambda_crit(p.replace(**{field: x + h}))) - float(tj.lambda_crit(p.replace(**{field: x - h})))) / (2 * h)
        assert np.isclose(getattr(grad, field), fd, rtol=1e-6), field
    # jacfwd over a batch, against the scalar gradient
    ea = jnp.array([10.0, 20.0, 40.0])
    jac = jax.jacfwd(lambda e: tj.lambda_crit(tj.Params.paper().replace(ea_m=e)))(ea)
    for i, e in enumerate(ea):
        g = jax.grad(lambda x: tj.lambda_crit(tj.Params.paper(ea_m=x)))(float(e))
        assert np.isclose(jac[i, i], g, rtol=1e-12)


def test_unstable_region_grows_as_stiffness_falls_and_drag_rises():
    """The Note's conclusion, from the exact λ*."""
    lam_ea = np.asarray(tj.lambda_crit(tj.Params.paper(ea_m=jnp.array([5.0, 10.0, 20.0, 50.0]))))
    lam_rho = np.asarray(tj.lambda_crit(tj.Params.paper(rho_cds_m=jnp.array([1e-9, 2e-9, 4e-9, 8e-9]))))
    assert np.all(np.diff(lam_ea) > 0) and np.all(np.diff(lam_rho) < 0)


def test_stability_interval_is_the_stable_set_in_lambda():
    base = note_groups(np.random.default_rng(12), 200)
    interval = tj.stability_interval(base)
    lam = jnp.geomspace(1e-8, 1e-2, 400)
    grid = base.broadcast()
    grid = tj.Params(*(getattr(grid, f)[:, None] for f in tj.FIELDS)).replace(lam=lam[None, :])
    stable = np.asarray(tj.is_stable(grid))
    inside = (np.asarray(lam)[None, :] > np.asarray(interval.lo)[:, None]) & (
        np.asarray(lam)[None, :] < np.asarray(interval.hi)[:, None]
    )
    np.testing.assert_array_equal(stable, inside)
    # at most one switch from stable to unstable along λ (an interval starting at 0)
    assert np.all(np.sum(np.diff(stable.astype(int), axis=1) != 0, axis=1) <= 1)


def test_form_based_classification_is_bit_identical_to_elementwise():
    base = note_groups(np.random.default_rng(13), 500)
    form = lambda_form(base)
    lam = np.asarray(tj.lambda_crit(base)) * np.random.default_rng(0).uniform(0.999, 1.001, 500)
    lam = np.where(np.isfinite(lam), lam, 1e-5)
    via_form = np.asarray(stable_in_lambda(form, jnp.asarray(lam)))
    direct = np.asarray(tj.is_stable(base.replace(lam=lam)))
    np.testing.assert_array_equal(via_form, direct)


def test_bad_input_is_never_stable():
    p = tj.Params.paper(
        lam=jnp.array([2e-5, jnp.nan, -1e-5, 2e-5, 2e-5, jnp.inf]),
        ea_m=jnp.array([20.0, 20.0, 20.0, -1.0, 20.0, 20.0]),
        rho_cds_m=jnp.array([2e-9, 2e-9, 2e-9, 2e-9, 0.0, 2e-9]),
    )
    assert np.asarray(tj.is_stable(p)).tolist() == [True, False, False, False, False, False]
    lam_star = np.asarray(tj.lambda_crit(p))
    assert np.isfinite(lam_star[0]) and np.isnan(lam_star[3]) and np.isnan(lam_star[4])
    assert np.isnan(np.asarray(tj.boundary_function(p))[1:4]).all()


def _interval_verdict(p):
    """Stability read off stability_interval: lo < λ < hi (λ = 0 included where lo = 0)."""
    lo, hi, nonempty = (np.asarray(x) for x in tj.stability_interval(p))
    lam = np.asarray(p.lam)
    return nonempty & ((lam > lo) | (lo == 0)) & (lam < hi), lo, hi, nonempty


@pytest.mark.slow
@settings(max_examples=12, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1))
def test_extreme_domain_lambda_crit_finite_and_agrees_with_is_stable(seed):
    """Issue 27.4: λ* was NaN from EA/m ≈ 7.5e157 up (A = -β1² underflowed) and is_stable
    wrong for drag below ~1e-160 1/m (Δ̃3 ~ c_x² underflowed).  Over the whole valid
    domain, log-uniform extremes of every group: the interval is finite where nonempty,
    λ* > 0, the verdict it implies is is_stable's at every point, and is_stable is the
    sign of the kernel's growth rate wherever that is non-zero."""
    p = extreme_params(np.random.default_rng(seed), 4000)
    valid = np.asarray(tj.equilibrium(p).valid)
    stable = np.asarray(tj.is_stable(p))
    derived, lo, hi, nonempty = _interval_verdict(p)
    assert valid.mean() > 0.8 and 0.3 < stable[valid].mean() < 0.98
    assert np.isfinite(lo[nonempty]).all() and np.isfinite(hi[nonempty]).all()
    # Wherever there is drag the point has a stable λ-interval (λ* exists).
    drag = valid & (np.asarray(p.rho_cds_m) > 0)
    assert nonempty[drag].all() and (hi[drag] > 0).all()
    np.testing.assert_array_equal(derived[valid], stable[valid])
    np.testing.assert_array_equal(np.asarray(tj.lambda_crit(p))[nonempty], hi[nonempty])
    growth = np.asarray(tj.growth_rate(p))
    assert np.isfinite(growth[valid]).all()
    clear = valid & (growth != 0)
    np.testing.assert_array_equal(stable[clear], growth[clear] < 0)


def test_stiff_tether_lambda_crit_scales_as_stiffness():
    """λ* ∝ EA/m for stiff tethers (roots of order 1/μ): finite and in proportion up
    to the domain's end (strain STRAIN_MIN), where the unscaled quadratic gave NaN from
    ~7.5e157."""
    ea = np.array([1e100, 1e158, 1e200, 1e299])
    lam_star = np.asarray(tj.lambda_crit(tj.Params.paper(ea_m=ea)))
    np.testing.assert_allclose(lam_star / ea, lam_star[0] / ea[0], rtol=1e-12)
    assert np.asarray(tj.is_stable(tj.Params.paper(ea_m=ea, lam=1e90))).all()
