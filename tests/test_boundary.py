"""The exact stability boundary in any parameter (tetherjax._boundary.search, the
``boundary`` command).

Evidence, by tier:
- an independent reference: the state matrix of Eqs. (10)-(16) rebuilt here in numpy
  straight from the Note's formulas (with l_s - l0 as printed), its LAPACK eigenvalues,
  and scipy's brentq on the sign of the largest real part; and a brute-force numpy
  count of stability changes for the flags of folded boundaries;
- the closed form λ* of ``lambda_crit`` (and its Hessian) for the λ direction;
- implicit-function-theorem gradients against central finite differences of the
  solved value, and against the derivative of Eq. (21) with the difference reported;
- batches against loops, flags and NaN on bad input, the scalar and CLI front ends.
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import tetherjax as tj
from tetherjax import BoundaryFlag
from tetherjax._cli.main import main
from tetherjax._model.params import PAPER

OTHER = {name: [f for f in tj.FIELDS if f != name] for name in tj.FIELDS}

# --------------------------------------------------------------------------------------
# Independent reference: Eqs. (10)-(16) in numpy, LAPACK eigenvalues, brentq.


def ref_state_matrix(lam, ea_m, rho_cds_m, radius, omega, omega_earth, l0):
    """State matrix of Eqs. (15)-(16) written as printed in the Note (numpy)."""
    eps = 3.0 * omega**2 * l0 / (ea_m - 3.0 * omega**2 * l0)  # Eqs. (10), (12)
    ls = l0 * (1.0 + eps)
    zs = -rho_cds_m * radius**2 * (1.0 - omega_earth / omega) ** 2 / 6.0  # Eq. (25)
    xs = -np.sqrt(ls**2 - zs**2)  # Eq. (13)
    d = ls**2 * (ls - l0)
    w = omega
    damp = -3.0 * zs / (radius * (1.0 - omega_earth / omega))
    stiff = w**2 * np.array(
        [
            [3.0 * l0 * xs**2 / d, 3.0 * l0 * xs * zs / d],
            [3.0 * zs * (xs * l0 / d + lam), 3.0 * (ls**3 - l0 * xs**2) / d],
        ]
    )
    damping = w * np.array([[damp, -2.0], [2.0, 2.0 * damp]])
    a = np.zeros((4, 4))
    a[:2, 2:] = np.eye(2)
    a[2:, :2] = -stiff
    a[2:, 2:] = -damping
    return a


def ref_growth(values: dict) -> float:
    return float(np.max(np.linalg.eigvals(ref_state_matrix(**values)).real))


def ref_boundary(values: dict, name: str, lo: float, hi: float) -> float:
    """Bisection-type reference: brentq on the sign of the LAPACK growth rate."""

    def growth(y):
        return ref_growth({**values, name: y})

    return scipy.optimize.brentq(growth, lo, hi, xtol=1e-300, rtol=4 * np.finfo(float).eps)


def paper(**kw) -> dict:
    return {**PAPER, **kw}


def params(values: dict) -> tj.Params:
    return tj.Params(**values)


# One bracket with one crossing for every field (found by scanning the domain).
CASES = [
    ("lam", paper(), 0.0, 1e-3),
    ("ea_m", paper(), 1.0, 1e4),
    ("ea_m", paper(lam=2e-5), 1.0, 1e4),
    ("rho_cds_m", paper(lam=2e-5), 1e-11, 1.5e-8),
    ("radius", paper(), 3e5, 1e7),
    ("radius", paper(lam=2e-5), 3e5, 1e7),
    ("omega", paper(), 2e-4, 5e-3),
    ("omega", paper(lam=2e-5), 2e-4, 5e-3),
    ("omega_earth", paper(), -1e-3, 1.1e-3),
    ("omega_earth", paper(lam=2e-5), -1e-3, 1.1e-3),
    ("l0", paper(lam=2e-5), 5e4, 1e6),
]
CASE_IDS = [f"{c[0]}-lam{c[1]['lam']:g}" for c in CASES]


@pytest.mark.parametrize(("name", "values", "lo", "hi"), CASES, ids=CASE_IDS)
def test_boundary_agrees_with_lapack_bisection(name, values, lo, hi):
    result = tj.find_boundary(params(values), name, lo, hi)
    assert int(result.flag) == BoundaryFlag.OK and int(result.crossings) == 1
    ref = ref_boundary(values, name, lo, hi)
    np.testing.assert_allclose(float(result.value), ref, rtol=1e-8)
    # The side reported stable is the stable side of the reference.
    y = float(result.value)
    step = 1e-6 * abs(y)
    assert (ref_growth({**values, name: y - step}) < 0) == bool(result.stable_below)
    assert (ref_growth({**values, name: y + step}) < 0) == (not bool(result.stable_below))


def test_batch_of_cases_equals_single_solves():
    """One batch holding every case of one field gives each case's own answer: points
    never influence each other (per-point freezing in the solver)."""
    lams = jnp.asarray([1.5e-4, 2e-5, 8e-5, 3e-4, 5e-5, 1e-4, 2e-4, 4e-4])
    batch = tj.find_boundary(tj.Params.paper(lam=lams), "ea_m", 1.0, 1e4)
    for i, lam in enumerate(np.asarray(lams)):
        one = tj.find_boundary(tj.Params.paper(lam=float(lam)), "ea_m", 1.0, 1e4)
        np.testing.assert_allclose(batch.value[i], one.value, rtol=1e-15)
        assert int(batch.flag[i]) == int(one.flag)


@settings(max_examples=12, deadline=None)
@given(
    lam=st.floats(3e-5, 4e-4),
    rho=st.floats(5e-10, 5e-9),
    l0=st.floats(3e4, 3e5),
)
def test_stiffness_boundary_random_points_against_lapack(lam, rho, l0):
    values = paper(lam=lam, rho_cds_m=rho, l0=l0)
    lo = 3.0 * PAPER["omega"] ** 2 * l0 * 1.5  # inside the domain for every draw
    try:
        p = params(values)
    except tj.ParameterError:  # drag trailing the subsatellite further than a short tether reaches
        assume(False)
    result = tj.find_boundary(p, "ea_m", lo, 1e5)
    assert int(result.flag) == BoundaryFlag.OK
    np.testing.assert_allclose(float(result.value), ref_boundary(values, "ea_m", lo, 1e5),
                               rtol=1e-8)  # fmt: skip


def test_lambda_boundary_equals_closed_form_over_a_batch():
    rng = np.random.default_rng(3)
    n = 200
    p = tj.Params.paper(
        ea_m=jnp.asarray(rng.uniform(5.0, 500.0, n)),
        rho_cds_m=jnp.asarray(rng.uniform(5e-10, 6e-9, n)),
        l0=jnp.asarray(rng.uniform(5e4, 2e5, n)),
    )
    result = tj.find_boundary(p, "lam", 0.0, 2e-3)
    exact = tj.lambda_crit(p)
    assert bool(jnp.all(result.ok)), np.unique(np.asarray(result.flag))
    np.testing.assert_allclose(result.value, exact, rtol=1e-12)
    assert bool(jnp.all(result.stable_below))


def test_lambda_closed_form_agrees_with_the_bracketed_solve():
    # find_boundary in λ counts the ends of the stable λ-interval in closed form; the
    # bracketed solve (grid count + Chandrupatla on Δ3) that it replaced must give the
    # same flags, crossings and sides and the same value to a few ulps, on random
    # points of the whole domain (near its edges too) and random, bad or reversed
    # brackets.
    from tetherjax._boundary import search
    from .domain import random_params

    rng = np.random.default_rng(11)
    n = 3000
    p = jax.tree.map(
        lambda a, b: np.concatenate([a, b]),
        random_params(rng, n // 2), random_params(rng, n // 2, near_edge=True),
    )  # fmt: skip
    lo = np.where(rng.random(n) < 0.3, 0.0, 10 ** rng.uniform(-8, -3, n))
    hi = lo + 10 ** rng.uniform(-7, -1, n)
    lo[:30], hi[:30] = -1e-5, 1e-3  # λ < 0: invalid
    lo[30:60], hi[30:60] = 1e-3, 1e-4  # reversed
    lo[60:90] = np.nan
    new = tj.find_boundary(p, "lam", lo, hi)
    q, lo_b, hi_b = search._broadcast_inputs(p, lo, hi)
    old = search._solve_jit(q, search._field_index("lam"), lo_b, hi_b, samples=33)
    np.testing.assert_array_equal(np.asarray(new.flag), np.asarray(old.flag))
    good = np.asarray(new.flag) != BoundaryFlag.INVALID_INPUT  # (a count of nothing there)
    np.testing.assert_array_equal(np.asarray(new.crossings)[good], np.asarray(old.crossings)[good])
    np.testing.assert_array_equal(np.asarray(new.stable_below), np.asarray(old.stable_below))
    ok = np.asarray(new.ok)
    assert 0.2 < ok.mean() < 0.9  # both kinds of outcome are exercised
    np.testing.assert_allclose(np.asarray(new.value)[ok], np.asarray(old.value)[ok], rtol=1e-14)
    assert np.isnan(np.asarray(new.value)[~ok]).all()


def test_design_search_agrees_with_find_boundary():
    for name, values, lo, hi in CASES:
        p = params(values)
        start = PAPER[name] if name != "omega_earth" else 0.5 * (lo + hi)
        newton = tj.design_search(p, name, start)
        bracketed = tj.find_boundary(p, name, lo, hi)
        assert int(newton.flag) == BoundaryFlag.OK, name
        np.testing.assert_allclose(newton.value, bracketed.value, rtol=1e-10, err_msg=name)
        assert bool(newton.stable_below) == bool(bracketed.stable_below)
    # Newton from the design value finds the boundary in every field for the stable case.
    for name in tj.FIELDS:
        result = tj.design_search(tj.Params.paper(lam=2e-5), name, PAPER[name])
        assert int(result.flag) == BoundaryFlag.OK, name


def test_design_search_rejects_a_zero_that_is_not_a_crossing():
    # No drag boundary at λ = 1.5e-4: unstable for every drag; Newton must not report one.
    result = tj.design_search(tj.Params.paper(), "rho_cds_m", 2e-9)
    assert int(result.flag) == BoundaryFlag.NOT_CONVERGED and bool(jnp.isnan(result.value))
    bad = tj.design_search(tj.Params.paper(), "ea_m", 0.1)  # no steady state at the start
    assert int(bad.flag) == BoundaryFlag.NO_STEADY_STATE


def test_scaled_boundary_function_has_the_sign_of_delta3():
    rng = np.random.default_rng(5)
    n = 500
    p = tj.Params.paper(
        lam=jnp.asarray(rng.uniform(0.0, 3e-4, n)),
        ea_m=jnp.asarray(rng.uniform(2.0, 300.0, n)),
        rho_cds_m=jnp.asarray(rng.uniform(1e-11, 8e-9, n)),
    )
    f = jax.jit(tj.boundary_function)(p)
    g = jax.jit(tj.scaled_boundary_function)(p)
    assert bool(jnp.all(jnp.isfinite(f)))
    np.testing.assert_array_equal(np.sign(f), np.sign(g))
    assert bool(jnp.all(jnp.isnan(tj.scaled_boundary_function(tj.Params.paper(rho_cds_m=0.0)))))


# --------------------------------------------------------------------------------------
# Flags and NaN.


def test_flags_in_one_batch():
    """No crossing, several, bad bracket, NaN input, no steady state and a good point,
    side by side: NaN and the right flag where it fails, the good point untouched."""
    good = tj.find_boundary(tj.Params.paper(lam=2e-5), "l0", 1.3e4, 1e6)
    assert int(good.flag) == BoundaryFlag.OK
    lam = jnp.asarray([2e-5, 1.5e-4, 1.5e-4, 2e-5, 2e-5, jnp.nan, 2e-5, 2e-5])
    ea_m = jnp.asarray([20.0, 20.0, 31.5, 20.0, 20.0, 20.0, 20.0, 20.0])
    lo = jnp.asarray([1.3e4, 1.3e4, 1.3e4, 2e5, 1.3e4, 1.3e4, 5e3, -1.0])
    hi = jnp.asarray([1e6, 1e6, 1e5, 1e5, jnp.inf, 1e6, 1e6, 1e6])
    result = tj.find_boundary(tj.Params.paper(lam=lam, ea_m=ea_m), "l0", lo, hi)
    expected = [
        BoundaryFlag.OK,
        BoundaryFlag.NO_CROSSING,  # unstable for every l0 at λ = 1.5e-4
        BoundaryFlag.SEVERAL_CROSSINGS,  # the fold of the (EA/m, l0) boundary
        BoundaryFlag.INVALID_INPUT,  # lo > hi
        BoundaryFlag.INVALID_INPUT,  # hi infinite
        BoundaryFlag.INVALID_INPUT,  # NaN λ
        BoundaryFlag.NO_STEADY_STATE,  # l0 = 5e3 m < |Z_s|: no steady state
        BoundaryFlag.INVALID_INPUT,  # l0 < 0 in the bracket
    ]
    np.testing.assert_array_equal(np.asarray(result.flag), [int(f) for f in expected])
    assert np.isnan(np.asarray(result.value)[1:]).all()
    assert not np.asarray(result.stable_below)[1:].any()
    assert float(result.value[0]) == float(good.value)
    assert int(result.crossings[2]) == 2


def test_no_drag_end_counts_as_unstable():
    """ρ_s C_D S/m = 0 is undamped (marginal), so it is a stability change from the
    damped stable side; with the documented lo > 0 the one real crossing is found."""
    p = tj.Params.paper(lam=2e-5)
    assert not bool(tj.is_stable(p.replace(rho_cds_m=0.0)))
    assert int(tj.find_boundary(p, "rho_cds_m", 0.0, 1.5e-8).flag) != BoundaryFlag.OK
    assert int(tj.find_boundary(p, "rho_cds_m", 1e-12, 1.5e-8).flag) == BoundaryFlag.OK


def test_fold_flags_against_numpy_brute_force():
    """Along the (EA/m, l0) boundary, which folds back near EA/m = 31 N/kg, every flag
    matches a dense numpy count of stability changes (LAPACK eigenvalues)."""
    ea_values = np.array([25.0, 30.0, 31.2, 31.8, 32.6, 34.0, 45.0, 60.0])
    lo, hi = 1.3e4, 1e5
    curve = tj.boundary_curve(tj.Params.paper(), "ea_m", "l0", ea_values, y_lo=lo, y_hi=hi)
    grid = np.geomspace(lo, hi, 600)
    for i, ea in enumerate(ea_values):
        stable = [ref_growth(paper(ea_m=ea, l0=y)) < 0 for y in grid]
        changes = int(np.sum(np.diff(np.asarray(stable, dtype=int)) != 0))
        expected = {0: BoundaryFlag.NO_CROSSING, 1: BoundaryFlag.OK}.get(
            changes, BoundaryFlag.SEVERAL_CROSSINGS
        )
        assert int(curve.flag[i]) == expected, (ea, changes)
        if expected == BoundaryFlag.OK:
            ref = ref_boundary(paper(ea_m=ea), "l0", lo, hi)
            np.testing.assert_allclose(float(curve.y[i]), ref, rtol=1e-8)
        else:
            assert np.isnan(float(curve.y[i]))


# --------------------------------------------------------------------------------------
# Gradients by the implicit function theorem.


def _fd_gradient(values: dict, name: str, lo, hi, rel_step=1e-4) -> dict:
    """Central differences of the solved value in every other field (step 1e-4
    relative; the root is solved to a few ulps, so the round-off part of the error is
    ~1e-11 and the truncation part ~1e-8, both far below the 1e-5 tolerance)."""
    out = {}
    for f in OTHER[name]:
        x = values[f]
        h = rel_step * abs(x) if x != 0 else rel_step * PAPER["omega"]
        up = tj.find_boundary(params({**values, f: x + h}), name, lo, hi).value
        down = tj.find_boundary(params({**values, f: x - h}), name, lo, hi).value
        out[f] = (float(up) - float(down)) / (2 * h)
    return out


@pytest.mark.parametrize(("name", "values", "lo", "hi"), CASES, ids=CASE_IDS)
def test_implicit_gradient_matches_finite_differences(name, values, lo, hi):
    p = params(values)
    grad = jax.grad(lambda q: tj.find_boundary(q, name, lo, hi).value)(p)
    fd = _fd_gradient(values, name, lo, hi)
    for f in OTHER[name]:
        np.testing.assert_allclose(float(getattr(grad, f)), fd[f], rtol=1e-5, err_msg=f)
    # The solved-for field and the bracket carry no derivative.
    assert float(getattr(grad, name)) == 0.0
    d_lo, d_hi = jax.grad(lambda a, b: tj.find_boundary(p, name, a, b).value, (0, 1))(lo, hi)
    assert float(d_lo) == 0.0 and float(d_hi) == 0.0


@pytest.mark.slow
def test_jacfwd_equals_grad_and_batched_grad_equals_loop():
    name, lo, hi = "ea_m", 1.0, 1e4
    lams = np.array([6e-5, 1.5e-4, 2.5e-4, 3e-5, 1e-4, 2e-4, 3e-4, 4e-4])
    p = tj.Params.paper(lam=jnp.asarray(lams)).broadcast()
    batch_grad = jax.grad(lambda q: jnp.sum(tj.find_boundary(q, name, lo, hi).value))(p)
    for i, lam in enumerate(lams):
        q = tj.Params.paper(lam=float(lam))
        rev = jax.grad(lambda r: tj.find_boundary(r, name, lo, hi).value)(q)
        for f in tj.FIELDS:
            np.testing.assert_allclose(getattr(batch_grad, f)[i], getattr(rev, f), rtol=1e-12)
        if i == 0:
            fwd = jax.jacfwd(lambda r: tj.find_boundary(r, name, lo, hi).value)(q)
            for f in tj.FIELDS:
                np.testing.assert_allclose(getattr(fwd, f), getattr(rev, f), rtol=1e-12)


def test_lambda_gradient_matches_closed_form():
    p = tj.Params.paper(ea_m=40.0, rho_cds_m=3e-9)
    solved = jax.grad(lambda q: tj.find_boundary(q, "lam", 0.0, 1e-3).value)(p)
    exact = jax.grad(tj.lambda_crit)(p)
    for f in tj.FIELDS:
        np.testing.assert_allclose(getattr(solved, f), getattr(exact, f), rtol=1e-10)


@pytest.mark.slow
def test_lambda_boundary_second_derivative_is_the_closed_forms():
    """In λ the value is differentiated by the implicit function theorem, which
    re-attaches itself: its second derivative equals that of the closed form."""
    p = tj.Params.paper(ea_m=40.0, rho_cds_m=3e-9)

    def solved(ea_m):
        return tj.find_boundary(p.replace(ea_m=ea_m), "lam", 0.0, 1e-3).value

    def exact(ea_m):
        return tj.lambda_crit(p.replace(ea_m=ea_m))

    for order in (jax.grad, lambda f: jax.grad(jax.grad(f))):
        np.testing.assert_allclose(float(order(solved)(40.0)), float(order(exact)(40.0)), rtol=1e-9)


@pytest.mark.slow
def test_failed_points_do_not_poison_the_gradient_of_shared_parameters():
    """A batch over λ with one point that has no crossing: masking it off (double
    where, on the input and the output) leaves d(sum of the others)/d(shared scalar) finite and equal to the sum
    of the single-point gradients."""
    lams = jnp.asarray([6e-5, 1.5e-4, 2.5e-4, 3e-5, 1e-4, 2e-4, 3e-4, 1e-9])

    ok = np.asarray(tj.find_boundary(tj.Params.paper(lam=lams), "ea_m", 1.0, 1e4).ok)
    assert ok[:-1].all() and not ok[-1]  # λ = 1e-9: stable for every EA/m in range

    def total(rho, l0):
        # Double where: the failed point's input is replaced by a good one, then
        # its output is masked (a NaN result has NaN gradients, see below).
        safe = jnp.where(ok, lams, lams[0])
        p = tj.Params.paper(lam=safe, rho_cds_m=rho, l0=l0)
        result = tj.find_boundary(p, "ea_m", 1.0, 1e4)
        return jnp.sum(jnp.where(ok, result.value, 0.0))

    d_rho, d_l0 = jax.grad(total, (0, 1))(2e-9, 1e5)
    expected = np.zeros(2)
    for lam in np.asarray(lams)[:-1]:
        g = jax.grad(lambda q: tj.find_boundary(q, "ea_m", 1.0, 1e4).value)(
            tj.Params.paper(lam=float(lam))
        )
        expected += [float(g.rho_cds_m), float(g.l0)]
    np.testing.assert_allclose([float(d_rho), float(d_l0)], expected, rtol=1e-12)


# Relative difference of the Eq. (21) derivative from the exact one at the Note's
# example (EA/m = 20 N/kg, ε = 0.021): measured values, reported in the README.
EQ21_GRADIENT_GAP = {
    "ea_m": 2.1e-3,
    "rho_cds_m": 3.0e-2,
    "radius": 2.1e-2,
    "omega": 2.6e-3,
    "omega_earth": 2.1e-2,
    "l0": 1.5e-3,
}


def test_lambda_gradient_against_eq21_derivative():
    """Eq. (21) is the ε << 1, l0/R << 1 approximation of λ*; its derivative agrees
    with the exact one to the (reported) few per cent at the Note's example."""
    p = tj.Params.paper()
    exact = jax.grad(tj.lambda_crit)(p)
    approx = jax.grad(tj.lambda_crit_approx)(p)
    gaps = {}
    for f in OTHER["lam"]:
        a, b = float(getattr(exact, f)), float(getattr(approx, f))
        gaps[f] = (b - a) / a
        assert np.sign(a) == np.sign(b)
        np.testing.assert_allclose(abs(gaps[f]), EQ21_GRADIENT_GAP[f], rtol=0.1, err_msg=f)
    assert max(abs(g) for g in gaps.values()) < 0.05
    print("relative gap of the Eq. (21) derivative of λ*:", gaps)


def test_stiffness_boundary_gradient_against_eq21():
    """The minimum stiffness from Eq. (21) (solving λ = rhs of (21) for EA/m) has,
    by the implicit function theorem on λ - λ21(p) = 0, derivatives within 0.2 % of the
    exact ones except for the drag (11 %: Eq. (21)'s Z_s²/(2 l0²) term)."""
    p = tj.Params.paper()
    star = float(tj.find_boundary(p, "ea_m", 1.0, 1e4).value)
    exact = jax.grad(lambda q: tj.find_boundary(q, "ea_m", 1.0, 1e4).value)(p)
    g21 = jax.grad(lambda q: q.lam - tj.lambda_crit_approx(q))(p.replace(ea_m=star))
    gaps = {}
    for f in OTHER["ea_m"]:
        approx = -float(getattr(g21, f)) / float(g21.ea_m)
        gaps[f] = approx / float(getattr(exact, f)) - 1.0
    assert all(abs(gaps[f]) < 2e-3 for f in OTHER["ea_m"] if f != "rho_cds_m"), gaps
    assert 0.05 < abs(gaps["rho_cds_m"]) < 0.2, gaps
    print("relative gap of the Eq. (21) derivative of EA/m*:", gaps)


# --------------------------------------------------------------------------------------
# Transformations and the curve.


def test_jit_of_vmap_gives_the_batched_answer():
    lams = jnp.asarray([5e-5, 1.5e-4, 3e-4])
    p = tj.Params.paper(lam=lams).broadcast()
    batched = tj.find_boundary(p, "radius", 3e5, 1e7)
    mapped = jax.jit(jax.vmap(lambda q: tj.find_boundary(q, "radius", 3e5, 1e7)))(p)
    np.testing.assert_allclose(mapped.value, batched.value, rtol=1e-15)
    np.testing.assert_array_equal(mapped.flag, batched.flag)
    assert bool(jnp.all(batched.ok))


@pytest.mark.parametrize(
    ("x", "y", "x_values", "y_lo", "y_hi"),
    [
        ("lam", "ea_m", [3e-5, 1e-4, 3e-4], 1.0, 1e4),
        ("rho_cds_m", "lam", [1e-9, 3e-9, 6e-9], 0.0, 1e-3),
        ("l0", "omega", [6e4, 1e5, 2e5], 2e-4, 5e-3),
        ("omega_earth", "radius", [-5e-5, 0.0, 5e-5], 3e5, 1e7),
    ],
)
def test_boundary_curve_equals_pointwise_solves(x, y, x_values, y_lo, y_hi):
    curve = tj.boundary_curve(tj.Params.paper(), x, y, x_values, y_lo=y_lo, y_hi=y_hi)
    for i, xv in enumerate(x_values):
        one = tj.find_boundary(tj.Params.paper().replace(**{x: xv}), y, y_lo, y_hi)
        assert int(curve.flag[i]) == int(one.flag) == BoundaryFlag.OK
        np.testing.assert_allclose(curve.y[i], one.value, rtol=1e-14)
        assert float(curve.x[i]) == xv


def test_boundary_curve_default_range_and_errors():
    x_values = jnp.asarray([20.0, 50.0, 100.0])
    curve = tj.boundary_curve(tj.Params.paper(), "ea_m", "lam", x_values)
    explicit = tj.boundary_curve(tj.Params.paper(), "ea_m", "lam", x_values,
                                 y_lo=1.5e-5, y_hi=1.5e-3)  # fmt: skip
    np.testing.assert_array_equal(curve.y, explicit.y)
    np.testing.assert_allclose(curve.y, tj.lambda_crit(tj.Params.paper(ea_m=x_values)),
                               rtol=1e-12)  # fmt: skip
    with pytest.raises(ValueError, match="two different fields"):
        tj.boundary_curve(tj.Params.paper(), "lam", "lam", x_values)
    with pytest.raises(ValueError, match="unknown Params field"):
        tj.find_boundary(tj.Params.paper(), "mass", 1.0, 2.0)


# --------------------------------------------------------------------------------------
# The two worked design examples (README), each against an independent bracketing.


def test_design_example_minimum_stiffness():
    """(a) The smallest EA/m that keeps the Note's 115 km case (λ = 1.5e-4 1/m,
    ρ_s C_D S/m = 2e-9 1/m) stable."""
    values = paper()
    p = params(values)
    bracketed = tj.find_boundary(p, "ea_m", 1.0, 1e4)
    newton = tj.design_search(p, "ea_m", 20.0)
    ref = ref_boundary(values, "ea_m", 1.0, 1e4)
    for result in (bracketed, newton):
        assert int(result.flag) == BoundaryFlag.OK
        assert not bool(result.stable_below)  # stable above: a minimum stiffness
        np.testing.assert_allclose(float(result.value), ref, rtol=1e-10)
    np.testing.assert_allclose(ref, 131.723, rtol=1e-5)
    assert ref_growth({**values, "ea_m": 1.001 * ref}) < 0 < ref_growth(
        {**values, "ea_m": 0.999 * ref}
    )


def test_design_example_maximum_drag():
    """(b) The largest drag parameter tolerated at EA/m = 200 N/kg, λ = 1.5e-4 1/m."""
    values = paper(ea_m=200.0)
    p = params(values)
    bracketed = tj.find_boundary(p, "rho_cds_m", 1e-11, 1.5e-8)
    newton = tj.design_search(p, "rho_cds_m", 2e-9)
    ref = ref_boundary(values, "rho_cds_m", 1e-11, 1.5e-8)
    for result in (bracketed, newton):
        assert int(result.flag) == BoundaryFlag.OK
        assert bool(result.stable_below)  # stable below: a maximum drag
        np.testing.assert_allclose(float(result.value), ref, rtol=1e-10)
    np.testing.assert_allclose(ref, 1.27101e-8, rtol=1e-5)


# --------------------------------------------------------------------------------------
# Scalar front end and CLI.


def test_boundary_value_scalar_front_end():
    p = tj.Params.paper()
    assert isinstance(tj.boundary_value(p, "ea_m", 1.0, 1e4), float)
    with pytest.raises(tj.BoundaryError, match="no stability boundary for rho_cds_m"):
        tj.boundary_value(p, "rho_cds_m", 1e-11, 1.5e-8)
    with pytest.raises(tj.BoundaryError, match="2 crossings"):
        tj.boundary_value(tj.Params.paper(ea_m=31.5), "l0", 1.3e4, 1e5)
    with pytest.raises(tj.BoundaryError, match="bad bracket"):
        tj.boundary_value(p, "ea_m", 10.0, 1.0)
    with pytest.raises(tj.BoundaryError, match=r"steady state.*ea_m = 0\.1 N/kg"):
        tj.boundary_value(p, "ea_m", 0.1, 1e4)
    with pytest.raises(ValueError, match="scalar"):
        tj.boundary_value(tj.Params.paper(lam=jnp.ones(2)), "ea_m", 1.0, 1e4)


@pytest.mark.slow
def test_cli_json(capsys):
    argv = ["boundary", "--solve-for", "ea_m", "--lo", "1", "--hi", "1e4",
            "--ea-m", "-5", "--json"]  # fmt: skip  (the solved field's flag is ignored)
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    p = tj.Params.paper()
    assert out["solve_for"] == "ea_m" and out["stable_side"] == "above"
    np.testing.assert_allclose(out["value"], float(tj.find_boundary(p, "ea_m", 1, 1e4).value),
                               rtol=1e-14)  # fmt: skip
    grad = jax.grad(lambda q: tj.find_boundary(q, "ea_m", 1.0, 1e4).value)(p)
    assert sorted(out["gradient"]) == sorted(OTHER["ea_m"])
    for f, g in out["gradient"].items():
        np.testing.assert_allclose(g, float(getattr(grad, f)), rtol=1e-12)
    assert "ea_m" not in out["params"]


def test_cli_text(capsys):
    assert main(["boundary", "--solve-for", "lam", "--lo", "0", "--hi", "1e-3"]) == 0
    text = capsys.readouterr().out
    assert "lam* = 2.19964240894e-05 1/m" in text
    assert "Eq. (21) approximation: 2.24654e-05" in text
    for f in OTHER["lam"]:
        assert f"\n  {f} " in text


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--solve-for", "rho_cds_m", "--lo", "1e-11", "--hi", "1.5e-8"], "no stability"),
        (["--solve-for", "ea_m", "--lo", "10", "--hi", "1"], "bad bracket"),
        (["--solve-for", "ea_m", "--lo", "0.1", "--hi", "1e4"], "steady state"),
        (["--solve-for", "l0", "--lo", "1.3e4", "--hi", "1e5", "--ea-m", "31.5"], "crossings"),
        (["--solve-for", "ea_m", "--lo", "1", "--hi", "1e4", "--rho-cds-m", "-1"], "rho_cds_m"),
    ],
)
def test_cli_errors_are_one_line_exit_2(capsys, args, message):
    assert main(["boundary", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "Traceback" not in err


# --- issue 11: a NaN answer has NaN derivatives, never zeros ------------------------


def _all_nan(tree) -> bool:
    return all(bool(np.all(np.isnan(np.asarray(v)))) for v in jax.tree.leaves(tree))


@pytest.mark.parametrize("mode", ["grad", "jacfwd", "jacrev"])
@pytest.mark.parametrize(
    "lo, hi, why",
    [(1.0, 1e4, "no crossing"), (1e4, 1.0, "reversed bracket")],
)
def test_gradient_of_a_nan_boundary_is_nan(mode, lo, hi, why):
    p = tj.Params.paper(lam=1e-9)  # stable for every EA/m in [1, 1e4]: no crossing
    transform = getattr(jax, mode)
    result = tj.find_boundary(p, "ea_m", lo, hi)
    assert bool(jnp.isnan(result.value)), why
    g = transform(lambda q: tj.find_boundary(q, "ea_m", lo, hi).value)(p)
    assert _all_nan(g), (why, g)
    g_lo, g_hi = transform(lambda a, b: tj.find_boundary(p, "ea_m", a, b).value, (0, 1))(lo, hi)
    assert _all_nan((g_lo, g_hi)), why


@pytest.mark.parametrize("mode", ["grad", "jacfwd", "jacrev"])
@pytest.mark.parametrize("lo, hi, why", [(3e-5, 1e-3, "no crossing"), (1e-3, 0.0, "reversed bracket")])
def test_gradient_of_a_nan_lambda_boundary_is_nan(mode, lo, hi, why):
    """In λ (closed-form value, implicit-function-theorem derivative) as in the other
    fields: a NaN answer has NaN derivatives in every field and in lo and hi."""
    p = tj.Params.paper()  # λ* = 2.2e-5 1/m: no crossing in [3e-5, 1e-3]
    assert bool(jnp.isnan(tj.find_boundary(p, "lam", lo, hi).value)), why
    transform = getattr(jax, mode)
    assert _all_nan(transform(lambda q: tj.find_boundary(q, "lam", lo, hi).value)(p)), why
    g_lo, g_hi = transform(lambda a, b: tj.find_boundary(p, "lam", a, b).value, (0, 1))(lo, hi)
    assert _all_nan((g_lo, g_hi)), why


@pytest.mark.parametrize("mode", ["grad", "jacfwd", "jacrev"])
def test_gradient_of_lambda_crit_at_an_invalid_point_is_nan(mode):
    p = tj.Params.paper(ea_m=jnp.asarray(0.3))  # below 3 ω² l0: no steady state
    assert bool(jnp.isnan(tj.lambda_crit(p)))
    assert _all_nan(getattr(jax, mode)(tj.lambda_crit)(p))
    # and the good point next to it keeps its finite gradient
    good = getattr(jax, mode)(tj.lambda_crit)(tj.Params.paper())
    assert all(np.isfinite(float(getattr(good, f))) for f in tj.FIELDS if f != "lam")
