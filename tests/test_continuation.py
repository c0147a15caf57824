"""Continuation of steady states (tetherjax._continuation.equilibria): folds and Hopf
points against closed forms, branches through turning points, the Note's Hopf point
against Eq. (21)'s λ* and the fast path's frequency, stability against the engine's."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import tetherjax as tj
from tetherjax.models import note


def _model(name, field, mu0, **kw):
    return tj.Model(name, lambda t, x, p: field(x, p["mu"]), {"mu": mu0}, **kw)


def test_a_fold_is_located_and_passed():
    # x' = -mu - x²: x = ±sqrt(-mu), one fold at mu = 0; stable where x > 0.
    m = _model("fold", lambda x, mu: jnp.array([-mu - x[0] ** 2]), -1.0, initial_guess=lambda p: jnp.ones(1))
    b = m.continue_equilibria(m.params(), "mu", -1.0, 1.0)
    assert b.stop == "left [lo, hi]" and len(b.folds) == 1 and not b.hopf_points and not b.branch_points
    assert abs(b.folds[0].parameter) < 1e-12 and abs(b.folds[0].state[0]) < 1e-6
    x, mu = b.state[:, 0], b.parameter
    np.testing.assert_allclose(mu, -(x**2), rtol=0, atol=1e-12)
    assert x[0] == pytest.approx(1.0) and x[-1] == pytest.approx(-1.0)  # back to mu = lo on the other side
    away = np.abs(x) > 1e-8
    np.testing.assert_array_equal(b.stable[away], (x > 0)[away])


def test_an_s_shaped_branch_passes_both_turning_points():
    # x' = mu + x - x³: mu = x³ - x, folds at x = ∓1/√3, mu = ±2/(3√3).
    m = _model("s", lambda x, mu: jnp.array([mu + x[0] - x[0] ** 3]), -1.0, initial_guess=lambda p: -jnp.ones(1))
    b = m.continue_equilibria(m.params(), "mu", -1.0, 1.0)
    c = 1.0 / math.sqrt(3.0)
    folds = sorted((f.state[0], f.parameter) for f in b.folds)
    assert len(folds) == 2
    np.testing.assert_allclose(folds[0], (-c, 2 * c / 3), atol=1e-7)
    np.testing.assert_allclose(folds[1], (c, -2 * c / 3), atol=1e-7)
    assert b.parameter[-1] == pytest.approx(1.0) and b.state[-1, 0] > 1.0
    # (At the located folds the real eigenvalue is zero to round-off: either flag.)
    away = np.abs(1 - 3 * b.state[:, 0] ** 2) > 1e-8
    np.testing.assert_array_equal(b.stable[away], (np.abs(b.state[:, 0]) > c)[away])


def test_a_fold_off_zero_is_located_to_round_off():
    # x' = mu eˣ - x: mu = x e⁻ˣ, the fold at x = 1, mu = 1/e.
    m = _model("bratu", lambda x, mu: jnp.array([mu * jnp.exp(x[0]) - x[0]]), 0.1,
               initial_guess=lambda p: jnp.full(1, 0.1))  # fmt: skip
    b = m.continue_equilibria(m.params(), "mu", 0.05, 0.5)
    (fold,) = b.folds
    assert fold.parameter == pytest.approx(1 / math.e, rel=1e-13)
    assert fold.state[0] == pytest.approx(1.0, abs=1e-7)
    np.testing.assert_allclose(b.parameter * np.exp(b.state[:, 0]), b.state[:, 0], rtol=1e-10)


@pytest.mark.parametrize("field", [lambda x, mu: jnp.array([(mu - 0.2) * x[0] - x[0] ** 3]),   # pitchfork
                                   lambda x, mu: jnp.array([(mu - 0.2) * x[0] - x[0] ** 2])])  # transcritical
def test_a_branch_point_is_located_on_the_trivial_branch(field):
    m = _model("branch", field, -1.0, initial_guess=lambda p: jnp.zeros(1))
    b = m.continue_equilibria(m.params(), "mu", -1.0, 1.0)
    (bp,) = b.branch_points
    assert bp.parameter == pytest.approx(0.2, abs=1e-12) and not b.folds and not b.hopf_points
    np.testing.assert_array_equal(b.state[:, 0], 0.0)  # straight on along x = 0
    away = np.abs(b.parameter - 0.2) > 1e-10
    np.testing.assert_array_equal(b.stable[away], (b.parameter < 0.2)[away])


def test_a_hopf_point_is_located_with_its_frequency():
    def field(x, mu):
        r2 = x[0] ** 2 + x[1] ** 2
        return jnp.array([(mu - 0.3) * x[0] - 2 * x[1] - x[0] * r2, 2 * x[0] + (mu - 0.3) * x[1] - x[1] * r2])

    m = _model("hopf", field, -1.0, equilibrium=lambda p: jnp.zeros(2))
    b = m.continue_equilibria(m.params(), "mu", -1.0, 1.0)
    (h,) = b.hopf_points
    assert h.parameter == pytest.approx(0.3, abs=1e-12) and h.omega == pytest.approx(2.0, rel=1e-12)
    assert h.l1 == pytest.approx(-1.0, rel=1e-10)  # 2s/ω with s = -1, ω = 2 (supercritical)
    away = np.abs(b.parameter - 0.3) > 1e-10
    np.testing.assert_array_equal(b.stable[away], (b.parameter < 0.3)[away])


@pytest.mark.parametrize("ea_m, rho", [(20.0, 2e-9), (3.0, 4e-9), (150.0, 1e-9)])
def test_the_notes_hopf_point_is_lambda_crit(ea_m, rho):
    p = tj.Params.paper(ea_m=ea_m, rho_cds_m=rho)
    lam_star = float(tj.lambda_crit(p))
    b = note.continue_equilibria(note.params(ea_m=ea_m, rho_cds_m=rho), "lam", lam_star / 5, lam_star * 5)
    (h,) = b.hopf_points
    assert h.parameter == pytest.approx(lam_star, rel=1e-10)
    fast = tj.criticality(p, "lam", lam_star / 5, lam_star * 5)
    assert h.omega == pytest.approx(float(fast.omega), rel=1e-8)
    assert h.l1 == pytest.approx(float(fast.l1), rel=1e-6)
    # Along the branch: the Note's closed-form steady state and its exact stability.
    q = tj.Params.paper(ea_m=ea_m, rho_cds_m=rho, lam=jnp.asarray(b.parameter))
    eq = tj.equilibrium(q)
    np.testing.assert_allclose(b.state[:, 0], np.asarray(eq.X), rtol=1e-9)
    np.testing.assert_allclose(b.state[:, 1], np.asarray(eq.Z), rtol=1e-9)
    away = np.abs(b.parameter / lam_star - 1) > 1e-6
    np.testing.assert_array_equal(b.stable[away], np.asarray(tj.is_stable(q))[away])


def test_the_branch_as_a_dataset(tmp_path):
    m = _model("fold", lambda x, mu: jnp.array([-mu - x[0] ** 2]), -1.0, initial_guess=lambda p: jnp.ones(1))
    b = m.continue_equilibria(m.params(), "mu", -1.0, 1.0)
    ds = b.to_dataset()
    assert ds.sizes["point"] == len(b.parameter) and ds.sizes["fold"] == 1 and ds.sizes["hopf"] == 0
    np.testing.assert_array_equal(ds["mu"].values, b.parameter)
    ds.to_netcdf(tmp_path / "branch.nc")
    import xarray as xr

    with xr.open_dataset(tmp_path / "branch.nc") as back:
        np.testing.assert_array_equal(back["steady_state"].values, b.state)
        assert back.attrs["stop"] == "left [lo, hi]"


def test_a_branch_that_ends_stops_there():
    # The Note's steady state exists only while the drag can be held: |Z_s| < l_s,
    # rho_cds_m < 1.58982e-8 1/m at the Note's other values, where the
    # tether lies along the track (Eqs. (13), (25)).
    b = note.continue_equilibria(note.params(lam=1e-5), "rho_cds_m", 1e-10, 1e-6)
    assert b.stop == "step too small"
    assert 1.589e-8 < b.parameter.max() < 1.5899e-8
    q = tj.Params.paper(lam=1e-5, rho_cds_m=jnp.asarray(b.parameter))
    assert np.asarray(tj.equilibrium(q).valid).all()
    np.testing.assert_allclose(b.state[:, 1], np.asarray(tj.equilibrium(q).Z), rtol=1e-8)


def test_refusals_say_what_is_wrong():
    m = _model("fold", lambda x, mu: jnp.array([-mu - x[0] ** 2]), -1.0, initial_guess=lambda p: jnp.ones(1))
    with pytest.raises(ValueError, match="lo < hi"):
        m.continue_equilibria(m.params(), "mu", 1.0, -1.0)
    with pytest.raises(ValueError, match="not a parameter"):
        m.continue_equilibria(m.params(), "nu", -1.0, 1.0)
    with pytest.raises(ValueError, match="no steady state at mu = 0.5"):
        m.continue_equilibria(m.params(), "mu", 0.5, 1.0)
    with pytest.raises(ValueError, match="scalar"):
        m.continue_equilibria(m.params(mu=jnp.array([-1.0, -0.5])), "mu", -1.0, 1.0)


def test_the_lorenz_hopf_point_is_the_closed_forms():
    # On C+: r* = σ(σ + b + 3)/(σ − b − 1), ω² = b(σ + r*) (the cubic λ³ + (σ + b + 1)λ²
    # + b(σ + r)λ + 2bσ(r − 1) at λ = iω).
    def lorenz(t, x, p):
        return jnp.stack([p["sigma"] * (x[1] - x[0]), x[0] * (p["r"] - x[2]) - x[1], x[0] * x[1] - p["b"] * x[2]])

    def near_c_plus(p):
        c = jnp.sqrt(p["b"] * (p["r"] - 1.0))
        return jnp.stack([1.1 * c, 0.9 * c, p["r"] - 1.0])

    m = tj.Model("lorenz", lorenz, {"sigma": 10.0, "r": 28.0, "b": 8 / 3}, initial_guess=near_c_plus)
    for sigma, b in [(10.0, 8 / 3), (16.0, 4.0)]:
        r_star = sigma * (sigma + b + 3) / (sigma - b - 1)
        branch = m.continue_equilibria(m.params(sigma=sigma, b=b), "r", 2.0, 1.5 * r_star)
        (h,) = branch.hopf_points
        assert h.parameter == pytest.approx(r_star, rel=1e-11)
        assert h.omega == pytest.approx(math.sqrt(b * (sigma + r_star)), rel=1e-10)
        c = np.sqrt(b * (branch.parameter - 1))
        np.testing.assert_allclose(branch.state[:, 0], c, rtol=1e-10)
        # Subcritical (the Lorenz Hopf bifurcation is), as the engine's criticality says.
        crit = m.criticality(m.params(sigma=sigma, b=b), "r", 2.0, 1.5 * r_star)
        assert h.l1 > 0 and h.l1 == pytest.approx(float(crit.l1), rel=1e-6)


@pytest.mark.slow
def test_the_reel_and_bead_models_hopf_points_are_their_boundaries():
    # Two of the engine's shipped models: the continuation's Hopf point against the
    # model's own boundary solve (grid count + Chandrupatla on the Hurwitz test).
    from tetherjax.models import beads, reel

    for m, p, name, lo, hi in [(reel, reel.params(lam=1.5e-4), "k_v", 1.0, 1000.0),
                               (beads(2), beads(2).params(), "lam", 1e-6, 1e-4)]:  # fmt: skip
        b = m.continue_equilibria(p, name, lo, hi)
        (h,) = b.hopf_points
        assert h.parameter == pytest.approx(float(m.find_boundary(p, name, lo, hi).value), rel=1e-10)
        assert np.isfinite(h.l1) and b.stable[0] != b.stable[-1]


def _bautin_normal_form():
    # ṙ = r (mu + nu r² - r⁴), θ̇ = 1: a Hopf point at mu = 0 with l1 = 2 nu/ω = 2 nu,
    # a Bautin point at nu = 0.
    def field(t, x, p):
        r2 = x[0] ** 2 + x[1] ** 2
        a = p["mu"] + p["nu"] * r2 - r2 * r2
        return jnp.array([a * x[0] - x[1], x[0] + a * x[1]])

    return tj.Model("bautin", field, {"mu": 0.0, "nu": -1.0}, equilibrium=lambda p: jnp.zeros(2))


def test_a_hopf_curve_and_its_bautin_point_in_the_normal_form():
    m = _bautin_normal_form()
    c = m.continue_hopf(m.params(), "mu", "nu", -1.0, 1.0, mu_lo=-0.5, mu_hi=0.7)
    (b,) = c.bautin
    assert abs(b.nu) < 1e-12 and abs(b.mu) < 1e-12 and b.omega == pytest.approx(1.0, rel=1e-12)
    np.testing.assert_allclose(c.mu, 0.0, atol=1e-12)
    np.testing.assert_allclose(c.l1, 2 * c.nu, rtol=1e-9, atol=1e-12)
    assert c.stop == "left the ranges" and c.nu[0] == -1.0 and c.nu[-1] > 0.9
    assert c.to_dataset().sizes["bautin"] == 1


def test_the_notes_hopf_curve_is_lambda_crit_with_its_two_bautin_points():
    # λ*(EA/m) at the Note's ρ_s C_D S/m against Eq. (21), and the Bautin points
    # against brentq on l1 of the closed-form steady state at the closed-form λ*
    # (tj.model_criticality): EA/m = 9.070330815369573 and 185.30614191029264 N/kg.
    c = note.continue_hopf(note.params(), "lam", "ea_m", 1.0, 1000.0, mu_lo=1e-7, mu_hi=1e-2)
    lam = np.asarray(tj.lambda_crit(tj.Params.paper(ea_m=jnp.asarray(c.nu))))
    np.testing.assert_allclose(c.mu, lam, rtol=1e-12)
    assert c.nu[0] == 1.0 and c.nu[-1] > 900.0
    soft, stiff = sorted(b.nu for b in c.bautin)
    assert soft == pytest.approx(9.070330815369573, rel=1e-9)
    assert stiff == pytest.approx(185.30614191029264, rel=1e-9)
    between = (c.nu > soft) & (c.nu < stiff)
    assert np.all(c.l1[between] > 0) and np.all(c.l1[~between & (np.abs(c.nu / soft - 1) > 1e-6)
                                                      & (np.abs(c.nu / stiff - 1) > 1e-6)] < 0)  # fmt: skip
    assert float(tj.criticality(tj.Params.paper(), "lam", 1e-6, 1e-4).l1) > 0  # the Note's case, in between


def test_hopf_curve_refusals():
    m = _bautin_normal_form()
    with pytest.raises(ValueError, match="no single Hopf point"):
        m.continue_hopf(m.params(), "mu", "nu", -1.0, 1.0, mu_lo=0.2, mu_hi=0.7)
    with pytest.raises(ValueError, match="two different"):
        m.continue_hopf(m.params(), "mu", "mu", -1.0, 1.0, mu_lo=-0.5, mu_hi=0.7)
    with pytest.raises(ValueError, match="not a parameter"):
        m.continue_hopf(m.params(), "mu", "q", -1.0, 1.0, mu_lo=-0.5, mu_hi=0.7)
    with pytest.raises(ValueError, match="at most 12 states"):
        tj.models.beads(4).continue_hopf(None, "lam", "ea_m", 1.0, 100.0, mu_lo=1e-7, mu_hi=1e-3)
