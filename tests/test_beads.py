"""The flexible tether, tetherjax.models.beads: its limits (the Note, the taut string),
the convergence of λ* with the number of segments, and its refusals.

The references are independent of the engine's spectrum: numpy.linalg.eigvals of the
model's Jacobian (LAPACK), and the closed-form frequencies of a taut string and of a
uniform chain of beads."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tetherjax as tj
from .domain import random_params
from tetherjax.models import beads


def _eigvals(model, p) -> np.ndarray:
    """LAPACK eigenvalues of the model's Jacobian at its steady state (1/s)."""
    jac = np.asarray(model.jacobian(p))
    assert np.isfinite(jac).all()
    return np.linalg.eigvals(jac)


def _by_frequency(w: np.ndarray) -> np.ndarray:
    return w[np.lexsort((w.imag, np.abs(w)))]


@pytest.mark.slow
def test_one_massless_segment_is_the_note_at_random_points():
    # Points of the whole domain where the Note's model applies (l_s <= 0.05 R; beyond
    # it the bead model's Newton may not converge and says so: valid False, NaN).
    rng = np.random.default_rng(7)
    p = random_params(rng, 60)
    keep = np.asarray(tj.assumptions_hold(p))
    p = jax.tree.map(lambda v: np.asarray(v)[keep], p)
    assert keep.sum() >= 40
    m = beads(1)
    q = m.params(**{f: jnp.asarray(getattr(p, f)) for f in tj.FIELDS}, mt_m=0.0, rho_cdd_m=0.0)
    eq, note = m.equilibrium(q), tj.equilibrium(p)
    assert np.all(np.asarray(eq.valid))
    np.testing.assert_allclose(np.asarray(eq.state[:, 0]), np.asarray(note.X), rtol=1e-10)
    np.testing.assert_allclose(np.asarray(eq.state[:, 1]), np.asarray(note.Z), rtol=1e-10)
    np.testing.assert_allclose(np.asarray(eq.state[:, 2:]), 0.0, atol=1e-12)
    ours = np.asarray(np.linalg.eigvals(np.asarray(m.jacobian(q))))
    ref = np.asarray(tj.eigenvalues(p))
    for a, b in zip(ours, ref):
        radius = np.max(np.abs(b))
        np.testing.assert_allclose(np.sort_complex(a), np.sort_complex(b), rtol=0, atol=1e-10 * radius)


@pytest.mark.parametrize("n", [2, 4])
def test_a_light_drag_free_tether_keeps_the_notes_modes(n):
    # Beads of 1e-9 of the subsatellite's mass: the Note's four eigenvalues move by
    # O(1e-9) of the spectral scale; the string modes are far above them.
    for lam, rho in [(1.5e-4, 2e-9), (2e-5, 2e-9), (1.5e-4, 4e-9)]:
        p = tj.Params.paper(lam=lam, rho_cds_m=rho)
        ref = _by_frequency(np.asarray(tj.eigenvalues(p)))
        m = beads(n)
        w = _by_frequency(_eigvals(m, m.params(lam=lam, rho_cds_m=rho, mt_m=1e-9, rho_cdd_m=0.0)))
        scale = np.max(np.abs(ref))
        np.testing.assert_allclose(w[:4], ref, rtol=0, atol=1e-7 * scale)
        assert np.max(np.abs(w)) > 1e3 * scale  # the beads' own modes are fast


@pytest.mark.slow
def test_string_modes_converge_to_the_taut_string():
    # A light tether (m_t = 1e-3 m) under the Note's steady tension T_s: its slowest
    # transverse mode is that of a uniform chain of n - 1 beads between two fixed
    # ends (the subsatellite is 1000 times heavier), 2 sqrt(T/(m_b δl)) sin(π/2n),
    # and tends to the taut string's π/l_s sqrt(T l_s/m_t) at second order in 1/n.
    eq = tj.equilibrium(tj.Params.paper())
    tension, length, mt = float(eq.tension_m), float(eq.l), 1e-3
    string = np.pi / length * np.sqrt(tension * length / mt)
    errors = []
    for n in (4, 8, 16):
        m = beads(n)
        w = _eigvals(m, m.params(mt_m=mt, rho_cdd_m=0.0))
        freqs = np.abs(w.imag[w.imag > 0])
        chain = 2.0 * np.sqrt(tension / ((mt / n) * (length / n))) * np.sin(np.pi / (2 * n))
        found = freqs[np.argmin(np.abs(freqs - chain))]
        # The tension varies along the tether by its own load, ~ m_t/m: 2.5e-4 here.
        assert abs(found / chain - 1) < 5e-4
        errors.append(abs(found / string - 1))
    assert errors[0] > 3.5 * errors[1] > 3.5**2 * errors[2]
    assert errors[2] < 2e-3


def _lambda_crit(model, lo, hi, **values) -> float:
    """λ* by bracketing the sign change of the LAPACK growth rate on a geometric grid,
    refined three times (relative width ~1e-8)."""
    for _ in range(4):
        lams = np.geomspace(lo, hi, 48)
        w = np.linalg.eigvals(np.asarray(model.jacobian(model.params(lam=jnp.asarray(lams), **values))))
        g = np.max(w.real, axis=-1)
        change = np.nonzero((g[:-1] < 0) & (g[1:] > 0))[0]
        assert len(change) == 1, g
        lo, hi = lams[change[0]], lams[change[0] + 1]
    return float(np.sqrt(lo * hi))


@pytest.mark.slow
def test_lambda_crit_converges_with_the_number_of_segments():
    # The Note's 1.2-mm tether with its own mass (m_t/m = 0.33) and drag.
    values = dict(mt_m=0.33, rho_cdd_m=2.4e-13)
    crit = [_lambda_crit(beads(n), 3e-6, 1e-4, **values) for n in (1, 2, 4, 8)]
    steps = np.abs(np.diff(crit))
    assert steps[0] > 2 * steps[1] > 4 * steps[2]
    # The tether's own drag lowers λ* well below the Note's massless 2.2e-5.
    assert crit[-1] < 0.5 * float(tj.lambda_crit(tj.Params.paper()))


def _generic(model):
    """The same equations without the declared steady state: the engine's
    trust-region Newton on all 4n states from the straight tether."""
    return tj.Model(f"{model.name}-newton", model.vector_field, model.defaults, initial_guess=model.initial_guess,
                    units=model.units, ranges=model.ranges, check=model.check)  # fmt: skip


def _hanging_taut(n, state, note_x, l0, ea_m):
    """Rows of ``state`` with every segment in tension and every node on the Note's
    side of the orbit (the branch the declared steady state follows)."""
    px, pz = state[:, :n], state[:, n : 2 * n]
    dx = np.diff(px, axis=1, prepend=0.0)
    dz = np.diff(pz, axis=1, prepend=0.0)
    seg = l0[:, None] / n
    tension = ea_m[:, None] * (np.hypot(dx, dz) - seg) / seg
    return np.all(tension > 0, axis=1) & np.all(px / note_x[:, None] > 1e-6, axis=1)


@pytest.mark.parametrize("n", [1, 2, 4])
def test_declared_steady_state_is_the_generic_newtons(n):
    # Random points of the whole domain where the Note's assumptions hold, with random
    # tether mass (up to the subsatellite's) and drag (0.01-10x the Note's tether's):
    # wherever the generic Newton on the 4n states finds the taut, hanging steady
    # state, the shooting finds it too, to round-off.  (Elsewhere Newton may find a
    # slack tether in compression or one trailing horizontally, X = 0: other
    # equilibria of the same equations, not the Note's branch.)
    rng = np.random.default_rng(11 + n)
    p = random_params(rng, 300)
    keep = np.asarray(tj.assumptions_hold(p))
    p = jax.tree.map(lambda v: np.asarray(v)[keep], p)
    size = int(keep.sum())
    m = beads(n)
    q = m.params(**{f: jnp.asarray(getattr(p, f)) for f in tj.FIELDS},
                 mt_m=jnp.asarray(rng.uniform(1e-3, 1.0, size)),
                 rho_cdd_m=jnp.asarray(2.4e-13 * 10 ** rng.uniform(-2, 1, size)))  # fmt: skip
    ours, newton = m.equilibrium(q), _generic(m).equilibrium(q)
    state = np.asarray(newton.state)
    branch = np.asarray(newton.valid) & _hanging_taut(n, state, np.asarray(tj.equilibrium(p).X),
                                                      np.asarray(q["l0"]), np.asarray(q["ea_m"]))  # fmt: skip
    assert branch.sum() >= 0.4 * size
    valid = np.asarray(ours.valid)
    assert valid[branch].all()
    scale = np.max(np.abs(state[branch, : 2 * n]), axis=1, keepdims=True)
    np.testing.assert_allclose(np.asarray(ours.state)[branch] / scale, state[branch] / scale, rtol=0, atol=1e-10)
    # Every valid answer is a steady state of the vector field.
    f = jax.vmap(lambda x, r: m.vector_field(0.0, x, r))(jnp.where(ours.valid[:, None], ours.state, 0.0), q)
    accel = np.asarray(f)[valid, 2 * n :]
    load = 3 * np.asarray(q["omega"])[valid, None] ** 2 * np.abs(np.asarray(ours.state)[valid, :n]).max(1, keepdims=True)
    assert np.all(np.abs(accel) <= 1e-8 * load)


def test_declared_steady_state_gradient_is_the_implicit_function_theorems():
    # d x_s / d p of the shooting (its own 2x2 implicit function theorem) against the
    # generic Newton's (the 4n-state one) and central differences.
    m = beads(3)
    names = ("lam", "ea_m", "rho_cds_m", "l0", "mt_m", "rho_cdd_m")

    def state(model, values):
        return model.equilibrium(model.params(**dict(zip(names, values)))).state

    base = jnp.asarray([m.defaults[k] for k in names])
    ours = np.asarray(jax.jacfwd(lambda v: state(m, v))(base))
    generic = np.asarray(jax.jacfwd(lambda v: state(_generic(m), v))(base))
    rev = np.asarray(jax.jacrev(lambda v: state(m, v))(base))
    scale = np.max(np.abs(generic), axis=0, keepdims=True)
    np.testing.assert_allclose(ours / scale, generic / scale, rtol=0, atol=1e-7)
    np.testing.assert_allclose(rev / scale, ours / scale, rtol=0, atol=1e-12)
    for j in range(len(names)):
        h = 1e-6 * float(base[j])
        up, down = (np.asarray(state(m, base.at[j].add(s * h))) for s in (1, -1))
        np.testing.assert_allclose((up - down) / (2 * h) / scale[:, j], ours[:, j] / scale[:, j], rtol=0, atol=1e-5)


@pytest.mark.slow
def test_no_steady_state_is_nan_and_invalid():
    m = beads(3)
    load = 3 * tj.Params.paper().omega ** 2 * 1e5
    q = m.params(ea_m=jnp.asarray([0.5 * load, 20.0]))
    eq = m.equilibrium(q)
    assert list(np.asarray(eq.valid)) == [False, True]
    assert np.isnan(np.asarray(eq.state[0])).all()
    assert np.isnan(np.asarray(m.growth_rate(q))[0])


def test_refusals_name_the_parameter():
    with pytest.raises(ValueError, match="positive integer"):
        beads(0)
    with pytest.raises(ValueError, match="positive integer"):
        beads(2.0)
    with pytest.raises(tj.ParameterError, match="mt_m"):
        beads(2).params(mt_m=0.0)
    with pytest.raises(tj.ParameterError, match="rho_cdd_m"):
        beads(2).params(rho_cdd_m=-1e-13)
    with pytest.raises(tj.ParameterError, match="ea_m"):
        beads(2).params(ea_m=1e-3)
    assert beads(1).params(mt_m=0.0)["mt_m"] == 0.0
    assert beads(3) is beads(3)
    assert beads(2).state_names[:3] == ("X_1", "X_2", "Z_1")
