"""dP/dθ by the smoothed indicator: against the exact derivative of the 1-D quadrature,
against common-random-number finite differences, and its bias shrinking with h;
reliability design against the closed-form answer."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import tetherjax as tj

RHO = 2e-9
S_LAM, S_EA = 0.15, 0.1


def lam_star(ea):
    return np.asarray(tj.lambda_crit(tj.Params.paper(ea_m=jnp.asarray(ea), rho_cds_m=RHO)))


def quad_p(mu_lam, mu_ea, nodes=120):
    """P and dP/dmu_lam, dP/dmu_ea by Gauss-Hermite (see test_risk_estimators)."""
    x, w = np.polynomial.hermite_e.hermegauss(nodes)
    ea = np.exp(mu_ea + S_EA * x)
    t = (np.log(lam_star(ea)) - mu_lam) / S_LAM
    dlog = np.asarray(jax.vmap(jax.grad(
        lambda e: jnp.log(tj.lambda_crit(tj.Params.paper(ea_m=e, rho_cds_m=RHO)))))(
        jnp.asarray(ea)))
    p = np.sum(w * stats.norm.sf(t)) / np.sqrt(2 * np.pi)
    dmu_lam = np.sum(w * stats.norm.pdf(t) / S_LAM) / np.sqrt(2 * np.pi)
    # d/dmu_ea: ea = exp(mu_ea + ...), so dt/dmu_ea = (dln λ*/dea) ea / S_LAM.
    dmu_ea = -np.sum(w * stats.norm.pdf(t) * dlog * ea / S_LAM) / np.sqrt(2 * np.pi)
    return p, dmu_lam, dmu_ea


MU_EA = np.log(20.0)
MU_LAM = float(np.log(lam_star(20.0))) - 0.35  # P ≈ 0.03


def dists(mu_lam=MU_LAM, mu_ea=MU_EA):
    return {"lam": tj.LogNormal(mu_lam, S_LAM), "ea_m": tj.LogNormal(mu_ea, S_EA)}


@pytest.mark.slow
def test_sensitivity_against_quadrature_bias_vanishes():
    p, d_lam, d_ea = quad_p(MU_LAM, MU_EA)
    errors = []
    for h in (0.16, 0.08, 0.04):
        raw = tj.risk_sensitivity(dists(), {"rho_cds_m": RHO}, wrt=["lam.mu"],
                                  samples=2**18, key=jax.random.key(5), bandwidth=h,
                                  richardson=False)
        errors.append(raw.gradient["lam.mu"] - d_lam)
    # The raw O(h²) bias shrinks by about 4 per halving of h (measured 2.9, 3.4: the
    # h⁴ term still shows at h = 0.16) ...
    assert errors[0] > 2.5 * errors[1] > 2.5 * 2.5 * errors[2] > 0
    # ... and the Richardson-extrapolated estimate (default h = 0.02) agrees with the
    # exact derivatives within the noise.
    s = tj.risk_sensitivity(dists(), {"rho_cds_m": RHO}, wrt=["lam.mu", "ea_m.mu"],
                            samples=2**18, key=jax.random.key(5))
    se = s.std_error
    assert abs(s.gradient["lam.mu"] - d_lam) < 4 * se["lam.mu"]
    assert abs(s.gradient["ea_m.mu"] - d_ea) < 4 * se["ea_m.mu"]
    assert se["lam.mu"] < 0.03 * d_lam
    assert abs(s.probability - p) < 4 * np.sqrt(p / 2**18)


@pytest.mark.slow
def test_sensitivity_against_crn_finite_differences():
    # A fixed design field (EA/m with λ uncertain, drag uniform): central differences of
    # the exact-indicator P with the same key (common random numbers).
    d = {"lam": tj.LogNormal(np.log(1.8e-5), 0.2), "rho_cds_m": tj.Uniform(1e-9, 4e-9)}
    key = jax.random.key(6)
    n = 2**18
    s = tj.risk_sensitivity(d, {"ea_m": 20.0}, wrt=["ea_m", "rho_cds_m.high"], samples=n,
                            key=key, bandwidth=0.02)
    for name, value, step in (("ea_m", 20.0, 0.2), ("rho_cds_m.high", 4e-9, 2e-10)):
        def p_at(v):
            if name == "ea_m":
                return tj.risk(d, {"ea_m": v}, samples=n, key=key, keep=0).probability
            return tj.risk({**d, "rho_cds_m": tj.Uniform(1e-9, v)}, {"ea_m": 20.0},
                           samples=n, key=key, keep=0).probability
        fd = (p_at(value + step) - p_at(value - step)) / (2 * step)
        assert s.gradient[name] == pytest.approx(fd, rel=0.05), name


def test_design_smallest_ea_against_closed_form():
    # λ lognormal alone: P(EA/m) = 1 - Φ((ln λ*(EA/m) - μ)/σ) in closed form.
    mu, sigma = np.log(2e-5), 0.2
    n, target = 2**18, 1e-3
    key = jax.random.key(8)
    d = {"lam": tj.LogNormal(mu, sigma)}
    res = tj.risk_design(d, {"rho_cds_m": RHO}, name="ea_m", target=target, lo=10.0,
                         hi=200.0, samples=n, key=key, rtol=1e-3)
    assert res.interval[1] <= target
    # The bracket's other end misses the target, within rtol of the answer.
    assert res.below[1] > target and res.below[0] > res.value * (1 - 2e-3)
    exact_p = stats.norm.sf((np.log(lam_star(res.value)) - mu) / sigma)
    # The upper bound is above the true P: the answer's true P is below the target,
    # and not far below (n = 2^18 resolves P to ~6 % at 1e-3).
    assert 0.6 * target < exact_p < target
    assert res.iterations <= 12


def test_design_of_an_uncertain_inputs_median():
    # EA/m uniform ±10 % about its design value, λ fixed: unstable ⇔ EA/m < EA*(λ), so
    # P(θ) = clip((EA* - 0.9 θ)/(0.2 θ), 0, 1) and dP/dθ = -EA*/(0.2 θ²).
    lam = 2e-5
    ea_star = float(tj.find_boundary(tj.Params.paper(lam=lam), "ea_m", 1.0, 1e3).value)
    d = {"ea_m": tj.Uniform(18.0, 22.0)}
    theta = 1.02 * ea_star
    problem_value = (ea_star - 0.9 * theta) / (0.2 * theta)
    from tetherjax._risk.problem import make_problem
    from tetherjax._risk.sensitivity import evaluate
    s = evaluate(make_problem(d, {"lam": lam}), ("ea_m",), {"ea_m": theta}, samples=2**17,
                 key=jax.random.key(12))
    assert abs(s.probability - problem_value) < 4 * np.sqrt(0.25 / 2**17)
    assert s.gradient["ea_m"] == pytest.approx(-ea_star / (0.2 * theta**2), rel=0.03)


def test_design_and_sensitivity_refuse_bad_names():
    d = {"lam": tj.LogNormal(np.log(2e-5), 0.2)}
    with pytest.raises(tj.RiskInputError, match="design input 'lamda' must be a field"):
        tj.risk_sensitivity(d, wrt=["lamda"], samples=100)
    with pytest.raises(tj.RiskInputError, match="no differentiable parameter 'median'"):
        tj.risk_sensitivity(d, wrt=["lam.median"], samples=100)
    with pytest.raises(tj.RiskInputError, match="no ea_m in"):
        tj.risk_design(d, name="ea_m", target=1e-3, lo=1.0, hi=2.0, samples=4096)
