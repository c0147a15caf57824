"""Boundaries of user models through the generic engine (tetherjax._boundary.model_search),
on textbook systems with closed-form bifurcation points.

- Brusselator x' = a - (b + 1) x + x² y, y' = b x - x² y: closed-form equilibrium
  (a, b/a), Hopf at b = 1 + a² (db*/da = 2a).
- Lorenz at its nontrivial equilibrium C+ (Newton from a guess): Hopf at
  r_H = σ (σ + b + 3)/(σ - b - 1), the derivatives of which are the reference gradients.
- x' = (μ - c) x - x³ at x = 0: a real root crosses zero at μ = c (fold kind).
Each value is checked against the closed form and against a bisection on LAPACK
eigenvalues; each gradient against the closed form's and central finite differences.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

import tetherjax as tj


def brusselator_field(t, x, p):
    a, b = p["a"], p["b"]
    return jnp.stack([a - (b + 1.0) * x[0] + x[0] ** 2 * x[1], b * x[0] - x[0] ** 2 * x[1]])


BRUSSELATOR = tj.Model(
    name="brusselator", vector_field=brusselator_field, parameters={"a": 1.0, "b": 1.5},
    equilibrium=lambda p: jnp.stack([p["a"], p["b"] / p["a"]]),
    ranges={"a": (0.0, np.inf, False), "b": (0.0, np.inf)}, state_names=("x", "y"),
)  # fmt: skip


def lorenz_field(t, x, p):
    return jnp.stack([
        p["sigma"] * (x[1] - x[0]),
        x[0] * (p["r"] - x[2]) - x[1],
        x[0] * x[1] - p["b"] * x[2],
    ])  # fmt: skip


def lorenz_guess(p):
    # Near C+ = (sqrt(b (r - 1)), same, r - 1), deliberately off by 10 %.
    c = jnp.sqrt(p["b"] * (p["r"] - 1.0))
    return jnp.stack([1.1 * c, 0.9 * c, 1.05 * (p["r"] - 1.0)])


LORENZ = tj.Model(
    name="lorenz", vector_field=lorenz_field,
    parameters={"sigma": 10.0, "r": 28.0, "b": 8.0 / 3.0}, initial_guess=lorenz_guess,
    ranges={"r": (1.0, np.inf, False)},
)  # fmt: skip


def r_hopf(sigma, b):
    return sigma * (sigma + b + 3.0) / (sigma - b - 1.0)


PITCHFORK = tj.Model(
    name="pitchfork",
    vector_field=lambda t, x, p: (p["mu"] - p["c"]) * x - x**3,
    parameters={"mu": -1.0, "c": 0.3},
    equilibrium=lambda p: jnp.zeros(1),
)


def lapack_bisection(model, values, name, lo, hi):
    """Reference: brentq on the sign of the largest real part of LAPACK eigenvalues
    of the model's autodiff Jacobian."""

    def growth(y):
        jac = np.asarray(model.jacobian(model.params(**{**values, name: y})))
        return float(np.max(np.linalg.eigvals(jac).real))

    return scipy.optimize.brentq(growth, lo, hi, xtol=1e-14, rtol=1e-14)


@pytest.mark.slow
@pytest.mark.parametrize("a", [0.5, 1.0, 2.0])
def test_brusselator_hopf(a):
    p = BRUSSELATOR.params(a=a)
    result = BRUSSELATOR.find_boundary(p, "b", 0.1, 10.0)
    assert bool(result.ok) and result.kind_name == "hopf" and bool(result.stable_below)
    np.testing.assert_allclose(float(result.value), 1.0 + a * a, rtol=1e-13)
    ref = lapack_bisection(BRUSSELATOR, {"a": a}, "b", 0.1, 10.0)
    np.testing.assert_allclose(float(result.value), ref, rtol=1e-10)
    grad = jax.grad(lambda q: BRUSSELATOR.find_boundary(q, "b", 0.1, 10.0).value)(p)
    np.testing.assert_allclose(float(grad["a"]), 2.0 * a, rtol=1e-10)


def test_brusselator_batch_and_curve():
    a = jnp.linspace(0.3, 2.5, 12)
    curve = BRUSSELATOR.boundary_curve(BRUSSELATOR.params(), x="a", y="b", x_values=a,
                                       y_lo=0.1, y_hi=20.0)  # fmt: skip
    np.testing.assert_allclose(np.asarray(curve.y), 1.0 + np.asarray(a) ** 2, rtol=1e-13)
    assert np.all(np.asarray(curve.kind) == tj.BoundaryKind.HOPF)


@pytest.mark.slow
@pytest.mark.parametrize(("sigma", "b"), [(10.0, 8.0 / 3.0), (16.0, 4.0)])
def test_lorenz_hopf_value_and_gradients(sigma, b):
    p = LORENZ.params(sigma=sigma, b=b)
    lo, hi = 2.0, 100.0
    result = LORENZ.find_boundary(p, "r", lo, hi)
    assert bool(result.ok) and result.kind_name == "hopf" and bool(result.stable_below)
    np.testing.assert_allclose(float(result.value), r_hopf(sigma, b), rtol=1e-12)
    ref = lapack_bisection(LORENZ, {"sigma": sigma, "b": b}, "r", lo, hi)
    np.testing.assert_allclose(float(result.value), ref, rtol=1e-10)

    def value(q):
        return LORENZ.find_boundary(q, "r", lo, hi).value

    grad = jax.grad(value)(p)
    exact = jax.grad(r_hopf, argnums=(0, 1))(sigma, b)
    np.testing.assert_allclose([float(grad["sigma"]), float(grad["b"])], exact, rtol=1e-9)
    h = 1e-5
    fd = (float(value(LORENZ.params(sigma=sigma + h, b=b))) - float(value(LORENZ.params(sigma=sigma - h, b=b)))) / (2 * h)
    np.testing.assert_allclose(float(grad["sigma"]), fd, rtol=1e-7)
    assert float(grad["r"]) == 0.0


def test_fold_kind_and_gradient():
    p = PITCHFORK.params(c=0.3)
    result = PITCHFORK.find_boundary(p, "mu", -1.0, 2.0)
    assert bool(result.ok) and result.kind_name == "fold" and bool(result.stable_below)
    np.testing.assert_allclose(float(result.value), 0.3, rtol=1e-14)
    grad = jax.grad(lambda q: PITCHFORK.find_boundary(q, "mu", -1.0, 2.0).value)(p)
    np.testing.assert_allclose(float(grad["c"]), 1.0, rtol=1e-12)


def test_flags_and_bad_input():
    p = BRUSSELATOR.params(a=jnp.array([1.0, 1.0, jnp.nan, -1.0]))
    r = BRUSSELATOR.find_boundary(p, "b", jnp.array([0.1, 3.0, 0.1, 0.1]), 10.0)
    assert list(np.asarray(r.flag)) == [tj.BoundaryFlag.OK, tj.BoundaryFlag.NO_CROSSING,
                                         tj.BoundaryFlag.INVALID_INPUT, tj.BoundaryFlag.INVALID_INPUT]  # fmt: skip
    assert np.isnan(np.asarray(r.value)[1:]).all()
    with pytest.raises(tj.ParameterError, match="a = -1.0"):
        BRUSSELATOR.params(a=-1.0)
    with pytest.raises(ValueError, match="unknown parameter 'q'"):
        BRUSSELATOR.find_boundary(BRUSSELATOR.params(), "q", 0.0, 1.0)


def test_lorenz_newton_flags_nonconvergence_not_a_wrong_state():
    # r < 1: C+ does not exist (sqrt of a negative in the guess): NaN and valid False.
    eq = LORENZ.equilibrium(LORENZ.params(r=jnp.array([0.5, 28.0])))
    assert list(np.asarray(eq.valid)) == [False, True]
    assert np.isnan(np.asarray(eq.state)[0]).all()
    np.testing.assert_allclose(np.asarray(eq.state)[1], [np.sqrt(8 / 3 * 27)] * 2 + [27.0], rtol=1e-13)


def hopf_normal_form(t, x, p):
    r2 = x[0] ** 2 + x[1] ** 2
    return jnp.stack([p["mu"] * x[0] - p["omega"] * x[1] + p["s"] * x[0] * r2,
                      p["omega"] * x[0] + p["mu"] * x[1] + p["s"] * x[1] * r2])  # fmt: skip


HOPF_NF = tj.Model(
    name="hopf_normal_form", vector_field=hopf_normal_form,
    parameters={"mu": -0.5, "omega": 1.0, "s": -1.0}, equilibrium=lambda p: jnp.zeros(2),
)  # fmt: skip

VAN_DER_POL = tj.Model(
    name="van_der_pol",
    vector_field=lambda t, x, p: jnp.stack([x[1], p["mu"] * (1.0 - x[0] ** 2) * x[1] - x[0]]),
    parameters={"mu": -0.5}, equilibrium=lambda p: jnp.zeros(2),
)  # fmt: skip


@pytest.mark.parametrize("model", [HOPF_NF, VAN_DER_POL], ids=["hopf-normal-form", "van-der-pol"])
def test_boundary_at_a_grid_point_is_solved(model):
    """Issue 27.6: on μ ∈ [-1, 1] the uniform grid has μ = 0 as a sample, where the
    test function is exactly zero; the kind test needed a strict sign change and the
    answer was NaN with NOT_CONVERGED."""
    r = model.find_boundary(model.params(), "mu", -1.0, 1.0)
    assert int(r.flag) == tj.BoundaryFlag.OK and r.kind_name == "hopf"
    assert float(r.value) == 0.0 and bool(r.stable_below)
    # The same boundary off the grid, for comparison.
    assert abs(float(model.find_boundary(model.params(), "mu", -0.7, 1.0).value)) < 1e-15


def test_fast_path_boundary_at_a_sample_is_solved():
    """The Note's path had no such defect (its solve accepts Δ3 = 0 at an end of the
    cell): ρ_s C_D S/m = 0 is a sample, Δ3 = 0 exactly there (a3 = a1 = 0), the system
    marginal (unstable) there and stable just above at λ = 1e-5 < λ*(0+)."""
    p = tj.Params.paper(lam=1e-5)
    assert float(tj.boundary_function(p.replace(rho_cds_m=0.0))) == 0.0
    r = tj.find_boundary(p, "rho_cds_m", 0.0, 1e-10)
    assert int(r.flag) == tj.BoundaryFlag.OK and float(r.value) == 0.0
    assert not bool(r.stable_below)


def _no_boundary_kernels():
    lo, hi = 0.5, 1.0  # μ* = 0 is outside: NO_CROSSING
    return {
        "boundary": lambda q: HOPF_NF.find_boundary(q, "mu", lo, hi).value,
        "criticality": lambda q: HOPF_NF.criticality(q, "mu", lo, hi).l1,
        "curve": lambda q: HOPF_NF.boundary_curve(q, "omega", "mu", jnp.array([1.0, 2.0]),
                                                  y_lo=lo, y_hi=hi).y.sum(),
    }  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("kernel", ["boundary", "criticality", "curve"])
def test_no_boundary_has_nan_derivatives_in_every_mode(kernel):
    """Issue 27.5: jax.grad of a NaN answer (no crossing) read 0.0 in the generic
    engine: the IFT tangent's NaN was a constant, which reverse mode drops."""
    f = _no_boundary_kernels()[kernel]
    p = HOPF_NF.params()
    assert np.isnan(float(f(p)))
    names = ("mu", "s") if kernel == "curve" else ("mu", "omega", "s")  # omega: the curve's x
    for jac in (jax.grad, jax.jacfwd, jax.jacrev):
        d = jac(f)(p)
        assert all(np.isnan(float(d[n])) for n in names), (jac.__name__, d)


@pytest.mark.slow
def test_boundary_gradients_stay_finite_where_solved():
    """The NaN weights leave the derivatives of a solved boundary unchanged: the
    Brusselator's b* = 1 + a² and the normal form's l1 = 2 s/ω at μ* = 0 (on the grid)."""
    p = BRUSSELATOR.params(a=1.3)
    for jac in (jax.grad, jax.jacfwd, jax.jacrev):
        d = jac(lambda q: BRUSSELATOR.find_boundary(q, "b", 0.1, 10.0).value)(p)
        np.testing.assert_allclose(float(d["a"]), 2.6, rtol=1e-10)
        assert float(d["b"]) == 0.0
    d = jax.grad(lambda q: HOPF_NF.criticality(q, "mu", -1.0, 1.0).l1)(HOPF_NF.params())
    np.testing.assert_allclose([float(d["omega"]), float(d["s"])], [2.0, 2.0], rtol=1e-12)
    xs = jnp.array([1.0, 2.0])
    d = jax.grad(lambda x: HOPF_NF.boundary_curve(HOPF_NF.params(), "omega", "mu", x, y_lo=0.5,
                                                  y_hi=1.0).y.sum())(xs)
    assert np.isnan(np.asarray(d)).all()
