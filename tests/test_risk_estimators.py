"""P(unstable): closed forms, 1-D quadrature, Monte Carlo against importance sampling,
interval coverage over seeds, bit-identity across chunk sizes, bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import tetherjax as tj
from tetherjax._risk.estimators import wilson_interval
from tetherjax._risk.intervals import clopper_pearson_interval
from tetherjax._risk.problem import make_problem, verdict
from tetherjax._risk.estimators import estimate
from tetherjax._risk.sampling import BLOCK

RNG = np.random.default_rng(14)


def lam_star(**fields):
    return float(tj.lambda_crit(tj.Params.paper(**fields)))


def test_uniform_lambda_closed_form_random_points():
    # λ ~ U[a, b], every other field fixed: P = (b - λ*)/(b - a), at random points.
    n = 2**16
    for _ in range(5):
        ea = float(np.exp(RNG.uniform(np.log(2.0), np.log(200.0))))
        rho = float(np.exp(RNG.uniform(np.log(1e-10), np.log(4e-9))))
        ls = lam_star(ea_m=ea, rho_cds_m=rho)
        a, b = ls * RNG.uniform(0.2, 0.95), ls * RNG.uniform(1.05, 3.0)
        exact = (b - ls) / (b - a)
        r = tj.risk({"lam": tj.Uniform(a, b)}, fixed={"ea_m": ea, "rho_cds_m": rho},
                    samples=n, key=jax.random.key(1), keep=1000)
        sd = np.sqrt(exact * (1 - exact) / n)
        assert abs(r.probability - exact) < 4.5 * sd
        assert r.interval_method == "wilson" and r.no_steady_state == 0.0
        # The kept margins are λ*/λ of the samples: between λ*/b and λ*/a.
        assert np.all((r.margin > ls / b * (1 - 1e-12)) & (r.margin < ls / a * (1 + 1e-12)))
        assert r.histogram.sum() == pytest.approx(1.0, abs=1e-12)


def _quadrature(mu_lam, s_lam, mu_ea, s_ea, rho, nodes=120):
    """P = ∫ f_EA(e) [1 - F_λ(λ*(e))] de by Gauss-Hermite over ln EA/m (λ, EA/m
    independent lognormals): the integrand is smooth, unlike the indicator."""
    x, w = np.polynomial.hermite_e.hermegauss(nodes)
    ea = np.exp(mu_ea + s_ea * x)
    ls = np.asarray(tj.lambda_crit(tj.Params.paper(ea_m=jnp.asarray(ea), rho_cds_m=rho)))
    tail = stats.norm.sf((np.log(ls) - mu_lam) / s_lam)
    return float(np.sum(w * tail) / np.sqrt(2 * np.pi))


@pytest.fixture(scope="module")
def lognormal_case():
    rho, mu_ea, s_ea, s_lam = 2e-9, np.log(20.0), 0.1, 0.15
    mu_lam = np.log(lam_star(ea_m=20.0, rho_cds_m=rho)) - 0.56  # P ≈ 1e-3
    return dict(rho=rho, mu_ea=mu_ea, s_ea=s_ea, s_lam=s_lam, mu_lam=mu_lam)


def _dists(c, mu_lam=None):
    return {"lam": tj.LogNormal(c["mu_lam"] if mu_lam is None else mu_lam, c["s_lam"]),
            "ea_m": tj.LogNormal(c["mu_ea"], c["s_ea"])}


@pytest.mark.slow
def test_lognormal_ea_against_quadrature_mc_and_importance(lognormal_case):
    c = lognormal_case
    exact = _quadrature(c["mu_lam"], c["s_lam"], c["mu_ea"], c["s_ea"], c["rho"])
    assert 3e-4 < exact < 3e-3
    mc = tj.risk(_dists(c), {"rho_cds_m": c["rho"]}, samples=2**19, key=jax.random.key(2),
                 keep=0)
    assert abs(mc.probability - exact) < 4.0 * np.sqrt(exact / 2**19)
    assert mc.interval[0] < exact < mc.interval[1]
    imp = tj.risk(_dists(c), {"rho_cds_m": c["rho"]}, samples=2**15, key=jax.random.key(3),
                  method="importance", keep=0)
    assert imp.interval_method == "normal"
    assert abs(imp.probability - exact) < 4.0 * imp.std_error
    assert imp.std_error < 0.05 * exact  # 32x fewer samples, 5x smaller error than MC
    assert abs(imp.probability - mc.probability) < 4.0 * np.hypot(imp.std_error, mc.std_error)
    # The design point is on the boundary: λ = λ*(EA/m) there.
    dp = imp.design_point
    assert dp["lam"] == pytest.approx(lam_star(ea_m=dp["ea_m"], rho_cds_m=c["rho"]), rel=1e-7)


@pytest.mark.slow
def test_importance_sampling_tail_1e6(lognormal_case):
    c = lognormal_case
    mu_lam = np.log(lam_star(ea_m=20.0, rho_cds_m=c["rho"])) - 0.86
    exact = _quadrature(mu_lam, c["s_lam"], c["mu_ea"], c["s_ea"], c["rho"])
    assert 1e-7 < exact < 1e-5
    imp = tj.risk(_dists(c, mu_lam), {"rho_cds_m": c["rho"]}, samples=2**15,
                  key=jax.random.key(4), method="importance", keep=0)
    assert abs(imp.probability - exact) < 4.0 * imp.std_error
    assert imp.std_error < 0.05 * exact


def test_wilson_coverage_over_seeds():
    # 400 independent seeds, n = 2000, P ≈ 0.03: the 95 % Wilson interval must cover
    # the exact P in 95 % ± 3 binomial s.d. (1.1 %) of the runs.
    ls = lam_star()
    a, b = 0.5 * ls, ls / 0.97 + 0.0
    b = ls + 0.03 * (ls - a) / 0.97
    exact = (b - ls) / (b - a)
    hits = 0
    reps = 400
    for seed in range(reps):
        r = tj.risk({"lam": tj.Uniform(a, b)}, samples=2000, key=jax.random.key(seed), keep=0)
        hits += r.interval[0] <= exact <= r.interval[1]
    cover = hits / reps
    assert 0.95 - 3 * 0.011 < cover < min(1.0, 0.95 + 3 * 0.011)


def test_wilson_interval_against_formula():
    # Wilson (1927): the interval's ends are the p with (k/n - p)² = z² p (1 - p)/n,
    # the roots of a quadratic, here solved by numpy.roots.
    for k, n, conf in ((7, 100, 0.95), (0, 50, 0.95), (3, 10**6, 0.99), (40, 41, 0.9)):
        z = stats.norm.ppf(0.5 + conf / 2)
        ph = k / n
        roots = np.sort(np.roots([1 + z * z / n, -(2 * ph + z * z / n), ph * ph]).real)
        lo, hi = wilson_interval(k, n, conf)
        np.testing.assert_allclose([float(lo), float(hi)], np.clip(roots, 0, 1),
                                   rtol=1e-10, atol=1e-15)


def test_clopper_pearson_against_beta_quantiles():
    # The ends are the α/2 quantile of Beta(k, n-k+1) and the 1-α/2 quantile of
    # Beta(k+1, n-k): scipy's beta.ppf for moderate counts; for large ones mpmath's
    # regularised incomplete beta at 30 digits at the computed ends (scipy's ppf is
    # off by up to 2e-8 there).
    for k, n in ((7, 100), (1, 2), (40, 41), (500, 1000), (0, 10), (10, 10)):
        for conf in (0.9, 0.95, 0.99):
            a = 1 - conf
            lo, hi = clopper_pearson_interval(k, n, conf)
            ref_lo = 0.0 if k == 0 else stats.beta.ppf(a / 2, k, n - k + 1)
            ref_hi = 1.0 if k == n else stats.beta.ppf(1 - a / 2, k + 1, n - k)
            np.testing.assert_allclose([lo, hi], [ref_lo, ref_hi], rtol=5e-13)
    import mpmath

    with mpmath.workdps(30):
        for k, n in ((1, 10**6), (3, 10**6), (1000, 10**7)):
            lo, hi = clopper_pearson_interval(k, n, 0.95)
            at_lo = mpmath.betainc(k, n - k + 1, 0, lo, regularized=True)
            at_hi = mpmath.betainc(k + 1, n - k, 0, hi, regularized=True)
            assert float(at_lo) == pytest.approx(0.025, rel=1e-11)
            assert float(at_hi) == pytest.approx(0.975, rel=1e-12)
    # Counts of 1e4-1e9 (mpmath takes minutes there): scipy's ppf to its own accuracy.
    for k, n in ((12345, 10**9), (10**9, 10**12)):
        lo, hi = clopper_pearson_interval(k, n, 0.95)
        np.testing.assert_allclose([lo, hi], [stats.beta.ppf(0.025, k, n - k + 1),
                                              stats.beta.ppf(0.975, k + 1, n - k)], rtol=1e-11)
    # Closed forms at the ends: (1 - p)ⁿ = α/2 for k = 0, pⁿ = α/2 for k = n.
    assert clopper_pearson_interval(0, 50, 0.95) == (0.0, pytest.approx(1 - 0.025 ** (1 / 50)))
    assert clopper_pearson_interval(50, 50, 0.95) == (pytest.approx(0.025 ** (1 / 50)), 1.0)


def test_clopper_pearson_exact_coverage_is_at_least_the_confidence():
    # Coverage computed exactly, Σ_k P(k | n, p) 1{p in CP(k)}, over a grid of p: never
    # below 95 % (Clopper & Pearson's guarantee); Wilson's dips below it somewhere.
    n = 60
    ends = [clopper_pearson_interval(k, n, 0.95) for k in range(n + 1)]
    wilson = [tuple(float(v) for v in wilson_interval(k, n, 0.95)) for k in range(n + 1)]
    pmf_k = np.arange(n + 1)
    worst_cp, worst_w = 1.0, 1.0
    for p in np.linspace(0.005, 0.995, 397):
        pmf = stats.binom.pmf(pmf_k, n, p)
        cover = sum(pmf[k] for k in range(n + 1) if ends[k][0] <= p <= ends[k][1])
        cover_w = sum(pmf[k] for k in range(n + 1) if wilson[k][0] <= p <= wilson[k][1])
        worst_cp, worst_w = min(worst_cp, cover), min(worst_w, cover_w)
    assert worst_cp >= 0.95 - 1e-12
    assert worst_w < 0.95


def test_clopper_pearson_coverage_over_seeds():
    # As the Wilson test: 400 seeds, n = 2000, P ≈ 0.03, through tj.risk; the coverage
    # must be at least 95 % - 3 binomial s.d.
    ls = lam_star()
    a = 0.5 * ls
    b = ls + 0.03 * (ls - a) / 0.97
    exact = (b - ls) / (b - a)
    hits, reps = 0, 400
    for seed in range(reps):
        r = tj.risk({"lam": tj.Uniform(a, b)}, samples=2000, key=jax.random.key(1000 + seed),
                    keep=0, interval="clopper-pearson")
        hits += r.interval[0] <= exact <= r.interval[1]
    assert r.interval_method == "clopper-pearson"
    assert hits / reps > 0.95 - 3 * 0.011


@pytest.mark.slow
def test_bit_identical_across_chunk_sizes():
    d = {"lam": tj.LogNormal(np.log(2e-5), 0.2), "ea_m": tj.Uniform(15.0, 25.0)}
    problem = make_problem(d, {"rho_cds_m": 3e-9}, correlation=[[1.0, 0.3], [0.3, 1.0]])
    key = jax.random.key(7)
    n = 5 * BLOCK + 123
    for shift in (np.zeros(2), np.array([0.8, -0.4])):
        ref = estimate(problem, key, shift, n, chunk_size=BLOCK)
        for chunk in (3 * BLOCK, 64 * BLOCK):
            out = estimate(problem, key, shift, n, chunk_size=chunk)
            for k in ref:
                assert np.array_equal(np.asarray(ref[k]), np.asarray(out[k])), (k, chunk)
    assert int(ref["count"]) <= n


def test_samples_beyond_count_are_masked():
    # n = 1 and n = BLOCK + 1: the count equals a direct classification of those samples.
    ls = lam_star()
    d = {"lam": tj.Uniform(0.5 * ls, 1.5 * ls)}
    problem = make_problem(d, {})
    key = jax.random.key(11)
    from tetherjax._risk.sampling import block_normals

    eps = np.concatenate([np.asarray(block_normals(key, j, 1)) for j in range(2)])
    lam = np.asarray(problem.inputs.transform(jnp.asarray(eps))["lam"])
    unstable = ~np.asarray(tj.is_stable(tj.Params.paper(lam=jnp.asarray(lam))))
    for n in (1, BLOCK + 1, 2 * BLOCK):
        assert int(estimate(problem, key, np.zeros(1), n)["count"]) == int(unstable[:n].sum())


def test_no_steady_state_counts_as_unstable():
    # EA/m below 3 ω² l0 = 0.41772 N/kg: no steady state, counted unstable.
    r = tj.risk({"ea_m": tj.Uniform(0.2, 0.4)}, {"lam": 1e-6}, samples=5000, keep=100)
    assert r.probability == 1.0 and r.no_steady_state == 1.0
    assert np.all(np.isnan(r.margin))


@pytest.mark.slow
def test_stiff_tethers_are_stable_not_without_steady_state():
    """Issue 27.4: EA/m in [1e298, 4e299] is stable at every point (is_stable), but λ*
    was NaN there and the NaN mark erased the packed verdict: P = 1, all "no steady
    state"."""
    r = tj.risk({"ea_m": tj.Uniform(1e298, 4e299)}, {"rho_cds_m": 2e-9, "lam": 1.5e-5},
                samples=5000, keep=100)
    assert r.probability == 0.0 and r.no_steady_state == 0.0
    assert np.all(np.isfinite(r.margin)) and np.all(r.margin > 1e280)
    # Without drag nothing is stable and λ* does not exist, but the steady state does.
    r = tj.risk({"ea_m": tj.Uniform(10.0, 30.0)}, {"rho_cds_m": 0.0, "lam": 1e-6}, samples=500)
    assert r.probability == 1.0 and r.no_steady_state == 0.0


def test_verdict_agrees_with_is_stable_over_the_extreme_domain():
    """Sample by sample over the whole valid domain (log-uniform extremes of every
    group): the risk verdict is is_stable's, the steady state the equilibrium's, and
    ln(λ*/λ) is finite wherever λ > 0 has a stable interval."""
    from .domain import extreme_params

    for seed in range(3):
        p = extreme_params(np.random.default_rng(seed), 20000)
        v = verdict(p)
        valid = np.asarray(tj.equilibrium(p).valid)
        np.testing.assert_array_equal(np.asarray(v.unstable), ~np.asarray(tj.is_stable(p)))
        np.testing.assert_array_equal(np.asarray(v.steady), valid)
        has = np.asarray(tj.stability_interval(p).nonempty) & (np.asarray(p.lam) > 0)
        assert np.isfinite(np.asarray(v.log_margin)[has]).all()
        assert np.isnan(np.asarray(v.log_margin)[~has]).all()


def test_user_samples_and_copula():
    ls = lam_star()
    values = np.array([0.5, 0.9, 1.1, 2.0]) * ls  # two of four unstable
    r = tj.risk({"lam": values}, samples=40_000, keep=0)
    assert abs(r.probability - 0.5) < 4 * np.sqrt(0.25 / 40_000)
    # Gaussian copula: the normal scores of the samples carry the given correlation.
    problem = make_problem({"lam": tj.Normal(1e-5, 1e-6), "ea_m": tj.Normal(20.0, 1.0)}, {},
                           correlation=[[1.0, -0.7], [-0.7, 1.0]])
    eps = jax.random.normal(jax.random.key(0), (100_000, 2))
    x = problem.inputs.transform(eps)
    rho = np.corrcoef(np.asarray(x["lam"]), np.asarray(x["ea_m"]))[0, 1]
    assert rho == pytest.approx(-0.7, abs=0.01)


def test_distribution_maps_against_scipy():
    z = np.linspace(-5, 5, 41)
    u = stats.norm.cdf(z)
    cases = [
        (tj.Uniform(1.0, 3.0), stats.uniform(1.0, 2.0)),
        (tj.Normal(2.0, 0.5), stats.norm(2.0, 0.5)),
        (tj.LogNormal(0.3, 0.4), stats.lognorm(0.4, scale=np.exp(0.3))),
        (tj.TruncatedNormal(1.0, 2.0, 0.0, 4.0), stats.truncnorm(-0.5, 1.5, 1.0, 2.0)),
    ]
    for dist, ref in cases:
        np.testing.assert_allclose(np.asarray(dist.from_normal(jnp.asarray(z))), ref.ppf(u),
                                   rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("make, match", [
    (lambda: tj.Uniform(2.0, 1.0), "positive width"),
    (lambda: tj.Normal(1.0, -0.1), "std"),
    (lambda: tj.LogNormal(0.0, 0.0), "sigma"),
    (lambda: tj.TruncatedNormal(0.0, 1.0, 3.0, 2.0), "positive width"),
    (lambda: tj.Samples([]), "at least one sample"),
    (lambda: tj.Samples([1.0, float("nan")]), "finite"),
    (lambda: tj.risk({"lamda": tj.Uniform(1e-5, 2e-5)}), "unknown uncertain input 'lamda'"),
    (lambda: tj.risk({"lam": tj.Uniform(1e-5, 2e-5)}, {"ea": 3.0}), "unknown field 'ea'"),
    (lambda: tj.risk({"lam": tj.Uniform(1e-5, 2e-5)}, {"ea_m": -1.0}), "ea_m = -1.0"),
    (lambda: tj.risk({}), "at least one uncertain input"),
    (lambda: tj.risk({"lam": tj.Uniform(1e-5, 2e-5)}, samples=0), "samples = 0"),
    (lambda: tj.risk({"lam": tj.Uniform(1e-5, 2e-5)}, method="qmc"), "method"),
    (lambda: tj.risk({"lam": tj.Uniform(1e-5, 2e-5), "ea_m": tj.Uniform(1.0, 2.0)},
                     correlation=[[1.0, 1.5], [1.5, 1.0]]), "entries in"),
    (lambda: tj.risk({"lam": tj.Uniform(1e-5, 2e-5), "ea_m": tj.Uniform(1.0, 2.0)},
                     correlation=[[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]), "shape"),
    (lambda: tj.risk({"lam": "wide"}), "not a distribution"),
    (lambda: tj.risk({"lam": np.array([1e-5])}, method="importance"), "continuous"),
    (lambda: tj.risk({"lam": tj.Uniform(1e-5, 2e-5)}, interval="agresti"), "interval = 'agresti'"),
    (lambda: tj.risk({"lam": tj.LogNormal(-11.0, 0.2)}, method="importance",
                     interval="clopper-pearson"), "binomial count of plain Monte Carlo"),
])
def test_bad_input_refused(make, match):
    with pytest.raises(tj.RiskInputError, match=match):
        make()


def test_importance_interval_coverage_over_seeds():
    # λ lognormal alone: P = 1 - Φ((ln λ* - μ)/σ) = 1e-4 exactly; 150 seeds of 1024
    # importance samples.  The normal-approximation interval must cover P in
    # 95 % ± 3 binomial s.d. (5.3 %) of the runs.
    ls, sigma = lam_star(), 0.2
    mu = np.log(ls) - sigma * stats.norm.isf(1e-4)
    hits, reps = 0, 150
    for seed in range(reps):
        r = tj.risk({"lam": tj.LogNormal(mu, sigma)}, samples=1024, key=jax.random.key(seed),
                    method="importance", keep=0)
        hits += r.interval[0] <= 1e-4 <= r.interval[1]
    assert 0.95 - 0.053 < hits / reps <= 1.0
