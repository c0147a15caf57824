"""Tests of the Hopf criticality (issue 13): first Lyapunov coefficient against the
normal form, textbook systems of known criticality, invariances, the limit-cycle
amplitude against a nonlinear run, gradients against finite differences, and the
Note's fast path (batch, flags).  Every generic evaluation is jitted once per system
(the parameters travel in the args pytree) to keep the suite fast."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tetherjax as tj
from tetherjax._criticality.lyapunov import bilinear, hopf_coefficients

RNG = np.random.default_rng(13)


def normal_form(t, x, args):
    """ẋ = μx − ωy + s x r², ẏ = ωx + μy + s y r²."""
    mu, w, s = args["mu"], args["w"], args["s"]
    r2 = x[0] ** 2 + x[1] ** 2
    return jnp.stack([mu * x[0] - w * x[1] + s * x[0] * r2, w * x[0] + mu * x[1] + s * x[1] * r2])


def brusselator(t, x, args):
    a, b = args["a"], args["b"]
    return jnp.stack([a - (b + 1) * x[0] + x[0] ** 2 * x[1], b * x[0] - x[0] ** 2 * x[1]])


def brusselator_eq(args):
    return jnp.stack([args["a"], args["b"] / args["a"]])


def lorenz(t, x, args):
    sigma, r, beta = args["sigma"], args["r"], args["beta"]
    return jnp.stack([sigma * (x[1] - x[0]), r * x[0] - x[1] - x[0] * x[2], x[0] * x[1] - beta * x[2]])


def lorenz_eq(args):
    c = jnp.sqrt(args["beta"] * (args["r"] - 1))
    return jnp.stack([c, c, args["r"] - 1])


@functools.partial(jax.jit, static_argnames=("system", "name"))
def crit(system, args, name, value):
    f, eq = {"normal": (normal_form, lambda a: jnp.zeros(2)), "bru": (brusselator, brusselator_eq),
             "lorenz": (lorenz, lorenz_eq)}[system]
    return tj.model_criticality(f, eq, args, name, value)


def test_normal_form_l1_and_amplitude():
    cases = [(1.0, -1.0), (1.7, 0.3)] + [(RNG.uniform(0.1, 10), RNG.uniform(-5, 5)) for _ in range(6)]
    for w, s in cases:
        h = crit("normal", {"mu": 0.0, "w": float(w), "s": float(s)}, "mu", 0.0)
        assert bool(h.hopf)
        np.testing.assert_allclose(float(h.l1), 2 * s / w, rtol=1e-12)
        np.testing.assert_allclose(float(h.omega), w, rtol=1e-12)
        np.testing.assert_allclose(float(h.transversality), 1.0, rtol=1e-12)
        # Cycle radius sqrt(-μ/s): x and y each swing with amplitude sqrt(|μ/s|).
        np.testing.assert_allclose(np.asarray(h.amplitude_coefficient), np.full(2, 1 / np.sqrt(abs(s))), rtol=1e-12)
        assert float(h.cycle_side) == -np.sign(s)
        assert bool(h.supercritical) == (s < 0)


def test_not_a_hopf_point_is_flagged():
    h = crit("normal", {"mu": 0.5, "w": 1.0, "s": -1.0}, "mu", 0.5)  # off the axis
    assert not bool(h.hopf) and np.isnan(float(h.l1)) and not bool(h.supercritical)
    h = crit("normal", {"mu": 0.0, "w": 1.0, "s": -1.0}, "mu", jnp.nan)
    assert not bool(h.hopf) and np.isnan(float(h.l1))


def test_brusselator_supercritical():
    for a in [0.5, 1.0, 2.0] + list(RNG.uniform(0.2, 5.0, 3)):
        h = crit("bru", {"a": float(a), "b": 0.0}, "b", 1 + a * a)
        assert bool(h.hopf) and bool(h.supercritical) and float(h.l1) < 0
        np.testing.assert_allclose(float(h.omega), a, rtol=1e-12)
        assert float(h.cycle_side) == 1.0  # the stable cycle exists above b = 1 + a²


def test_brusselator_amplitude_against_simulation():
    """The predicted cycle amplitude against a diffrax run just past the Hopf point."""
    import diffrax

    a, eps = 1.0, 4e-3
    h = crit("bru", {"a": a, "b": 0.0}, "b", 1 + a * a)
    pred = np.asarray(h.amplitude_coefficient) * np.sqrt(eps)
    args = {"a": a, "b": 1 + a * a + eps}
    t1 = 6.0 / (float(h.transversality) * eps)  # approach to the cycle at rate 2μ
    x0 = brusselator_eq(args) + jnp.array([0.5 * pred[0], 0.0])
    ts = jnp.linspace(t1 - 10 * float(h.period), t1, 2000)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(brusselator), diffrax.Tsit5(), 0.0, t1, 0.05, x0, args,
        saveat=diffrax.SaveAt(ts=ts), stepsize_controller=diffrax.PIDController(rtol=1e-10, atol=1e-12),
        max_steps=200_000,
    )
    ys = np.asarray(sol.ys)
    measured = 0.5 * (ys.max(axis=0) - ys.min(axis=0))
    np.testing.assert_allclose(measured, pred, rtol=0.03)


@pytest.mark.slow
def test_lorenz_subcritical():
    for sigma, beta in [(10.0, 8 / 3), (16.0, 4.0), (float(RNG.uniform(6, 20)), 2.0)]:
        r_h = sigma * (sigma + beta + 3) / (sigma - beta - 1)
        h = crit("lorenz", {"sigma": sigma, "r": 0.0, "beta": beta}, "r", r_h)
        assert bool(h.hopf) and float(h.l1) > 0 and not bool(h.supercritical)
        np.testing.assert_allclose(float(h.omega) ** 2, beta * (r_h + sigma), rtol=1e-10)
        assert float(h.cycle_side) == -1.0  # the unstable cycle lies below r_H (stable side)


@jax.jit
def _transformed(t_mat, c, a):
    """The Brusselator in y = T x, τ = c t."""
    t_inv = jnp.linalg.inv(t_mat)

    def g(tau, y, args_):
        return t_mat @ brusselator(tau, t_inv @ y, args_) / c

    return tj.model_criticality(g, lambda a_: t_mat @ brusselator_eq(a_), {"a": a, "b": 0.0}, "b", 1 + a * a)


def test_invariance_linear_change_and_time_scale():
    """y = T x, τ = c t: the sign of l1 is invariant, ω scales by 1/c, and for a
    diagonal T the amplitude coefficients scale by |T_jj| (amplitude against the
    parameter is physical)."""
    for seed in range(6):
        rng = np.random.default_rng(seed)
        a = float(rng.uniform(0.5, 2.0))
        base = crit("bru", {"a": a, "b": 0.0}, "b", 1 + a * a)
        c = float(rng.uniform(0.1, 10.0))
        diagonal = seed % 2 == 0
        t = np.diag(rng.uniform(0.2, 5.0, 2)) if diagonal else rng.normal(size=(2, 2)) + 2 * np.eye(2)
        h = _transformed(jnp.asarray(t), c, a)
        assert np.sign(float(h.l1)) == np.sign(float(base.l1))
        np.testing.assert_allclose(float(h.omega), float(base.omega) / c, rtol=1e-10)
        if diagonal:
            np.testing.assert_allclose(np.asarray(h.amplitude_coefficient),
                                       np.abs(np.diag(t)) * np.asarray(base.amplitude_coefficient), rtol=1e-9)


@pytest.mark.slow
def test_gradient_generic_vs_finite_differences():
    """jax.grad of l1 (reverse mode) for the Brusselator on its Hopf curve b = 1 + a²."""
    def l1(a):
        return crit("bru", {"a": a, "b": 0.0}, "b", 1 + a * a).l1

    for a in (0.7, 1.9):
        g = float(jax.grad(l1)(a))
        h = 1e-5 * a
        fd = (float(l1(a + h)) - float(l1(a - h))) / (2 * h)
        np.testing.assert_allclose(g, fd, rtol=1e-6)


def test_bilinear_form_against_finite_difference():
    p = tj.Params.paper(lam=2.2e-5)
    f = lambda x: tj.vector_field(0.0, x, p)  # noqa: E731
    eq = tj.equilibrium(p)
    x0 = jnp.array([eq.X, eq.Z, 0.0, 0.0])
    u = jnp.array([30.0, -20.0, 0.01, 0.02])
    v = jnp.array([-10.0, 40.0, 0.03, -0.01])
    h = 1e-3
    jac = jax.jit(jax.jacfwd(f))
    fd = (jac(x0 + h * v) - jac(x0 - h * v)) @ u / (2 * h)
    np.testing.assert_allclose(np.asarray(jax.jit(bilinear, static_argnums=0)(f, x0, u, v)),
                               np.asarray(fd), rtol=1e-6, atol=1e-14)


def _note_x0(a):
    e = tj.equilibrium(a)
    return jnp.stack([e.X, e.Z, jnp.zeros_like(e.X), jnp.zeros_like(e.X)])


@jax.jit
def _note_checks(p, value):
    """l1 from the analytic state matrix of Eqs. (15)-(16), and the generic entry
    on the SI and on the scaled (l0, 1/ω) system."""
    q = p.replace(lam=value)
    h = hopf_coefficients(lambda x: tj.vector_field(0.0, x, q), _note_x0(q), tj.state_matrix(q))
    g = tj.model_criticality(tj.vector_field, _note_x0, p, "lam", value)
    scale = jnp.stack([p.l0, p.l0, p.l0 * p.omega, p.l0 * p.omega])

    def scaled(tau, y, a):
        return tj.vector_field(0.0, y * scale, a) / (scale * p.omega)

    s = tj.model_criticality(scaled, lambda a: _note_x0(a) / scale, p, "lam", value)
    return h, g, s, scale


@pytest.mark.slow
def test_note_fast_path_against_independent_pieces():
    p = tj.Params.paper()
    c = tj.criticality(p, "lam", 1e-6, 1e-3)
    assert int(c.flag) == 0 and not bool(c.supercritical) and float(c.l1) > 0
    np.testing.assert_allclose(float(c.value), float(tj.lambda_crit(p)), rtol=1e-12)
    q = p.replace(lam=float(c.value))
    vals = np.asarray(tj.eigenvalues(q))
    np.testing.assert_allclose(float(c.omega), np.abs(vals.imag[np.argmin(np.abs(vals.real))]), rtol=1e-9)
    h, g, s, scale = _note_checks(p.broadcast(), c.value)
    np.testing.assert_allclose(float(h.l1), float(c.l1), rtol=1e-7)  # analytic A, Eqs. (15)-(16)
    np.testing.assert_allclose(float(g.l1), float(c.l1), rtol=1e-10)
    np.testing.assert_allclose(float(g.transversality), float(c.transversality), rtol=1e-10)
    # Scaled units: same sign; position amplitudes scale by 1/l0; ω by 1/ω_orbit.
    assert np.sign(float(s.l1)) == np.sign(float(c.l1))
    np.testing.assert_allclose(np.asarray(s.amplitude_coefficient),
                               np.asarray(c.amplitude_coefficient) / np.asarray(scale), rtol=1e-7)
    # Transversality: d Re s/dλ by central differences of the spectrum kernel.
    lam = float(c.value)
    grid = p.replace(lam=jnp.array([lam * (1 - 1e-4), lam * (1 + 1e-4)]))
    re = np.asarray(tj.growth_rate(grid))
    np.testing.assert_allclose(float(c.transversality), (re[1] - re[0]) / (2e-4 * lam), rtol=1e-5)


@pytest.mark.slow
def test_note_derivative_of_l1_along_boundary_vs_finite_differences():
    """Forward mode (jvp) through find_boundary's implicit derivative, against central
    differences that re-solve the boundary (jax.grad is checked on the Brusselator;
    for the Note it costs a minute of compilation)."""
    p = tj.Params.paper()

    @jax.jit
    def l1_and_jvp(q, t):
        return jax.jvp(lambda r: tj.criticality(r, "lam", 1e-6, 1e-3).l1, (q,), (t,))

    for name in ("ea_m", "rho_cds_m"):
        v = float(getattr(p, name))
        tangent = tj.Params(**{f: jnp.float64(1.0 if f == name else 0.0) for f in tj.FIELDS})
        _, d = l1_and_jvp(p.broadcast(), tangent)
        h = 1e-4 * v
        lo, hi = (float(tj.criticality(p.replace(**{name: v + s * h}), "lam", 1e-6, 1e-3).l1) for s in (-1, 1))
        np.testing.assert_allclose(float(d), (hi - lo) / (2 * h), rtol=2e-4)


@pytest.mark.slow
def test_batch_flags_and_loop():
    ea = jnp.array([2.0, 20.0, 100.0, jnp.nan, 20.0])
    hi = jnp.array([1e-3, 1e-3, 1e-3, 1e-3, 1e-5])  # last: no crossing (stable throughout)
    p = tj.Params.paper(ea_m=ea)
    c = tj.criticality(p, "lam", 1e-8, hi)
    assert c.l1.shape == (5,) and c.amplitude_coefficient.shape == (5, 4)
    np.testing.assert_array_equal(np.asarray(c.flag), [0, 0, 0, 3, 1])
    assert np.all(np.isnan(np.asarray(c.l1)[3:])) and not np.any(np.asarray(c.supercritical)[3:])
    for k in range(3):
        one = tj.criticality(tj.Params.paper(ea_m=float(ea[k])), "lam", 1e-8, 1e-3)
        # The batched and the single evaluation round differently (other vector paths,
        # another CPU): they agree within the sum of their error bounds, which grow with
        # the cancellation in l1's sum (x1.8e2 at EA/m = 2, x2.5e4 at 100), not to a
        # fixed number of digits.
        bound = float(c.l1_error[k]) + float(one.l1_error)
        assert 0 < bound < 1e-6 * abs(float(one.l1))  # l1 significant to 6+ digits
        assert abs(float(c.l1[k]) - float(one.l1)) <= bound, (k, float(c.l1[k]), float(one.l1), bound)
    assert np.all(np.isnan(np.asarray(c.l1_error)[3:]))
    # The sign changes along EA/m at the Note's drag (a Bautin point between 2 and 20).
    assert bool(c.supercritical[0]) and not bool(c.supercritical[1])
