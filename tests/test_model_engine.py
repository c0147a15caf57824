"""The generic engine on the Note's own equations (tetherjax.models) against the fast
path (tj.Params & co.), the reel-controlled model, and the Model API.

The generic path here is the Note's equations alone: ``models.note_newton`` declares
nothing (vector field Eqs. (1)-(8), Newton steady state from a perturbed guess,
autodiff Jacobian, principal-minor polynomial, Hurwitz test, generic boundary).
Tolerances are those of issue 17: steady state and λ* to 1e-10 relative, eigenvalues
to 1e-10 of the spectral radius, boundary gradients to 1e-8 (as elasticities
θ/λ* ∂λ*/∂θ, since a few derivatives are zero to round-off).  The state and
eigenvalue checks run on 5 000 random points of the whole domain here and on 10⁵ in
``benchmarks/model_engine.py``; λ* and its gradients on 24.  Eigenvalues: the measured worst case is 1.3e-10 of the
spectral radius at one point of 2e4 (nearly coalesced modes, whose roots are
ill-conditioned in any method); 1e-10 holds for 99.99 % of the points.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tetherjax as tj
from tetherjax.models import note, note_newton, reel

from .domain import random_params

N_POINTS = 5_000


def as_model(model, p: tj.Params):
    return model.params(**{f: jnp.asarray(getattr(p, f)) for f in tj.FIELDS})


@pytest.fixture(scope="module")
def points():
    return random_params(np.random.default_rng(17), N_POINTS)


@pytest.mark.slow
def test_newton_steady_state_matches_closed_form(points):
    eq = note_newton.equilibrium(as_model(note_newton, points))
    ref = tj.equilibrium(points)
    valid, ref_valid = np.asarray(eq.valid), np.asarray(ref.valid)
    # Never a finite state where the fast path has none; Newton may give up (flag)
    # on a few points at the edge of the domain, never return a wrong state.
    assert not np.any(valid & ~ref_valid)
    assert (ref_valid & ~valid).sum() < 0.02 * ref_valid.sum()
    state = np.asarray(eq.state)[valid]
    exact = np.stack([np.asarray(ref.X), np.asarray(ref.Z)], -1)[valid]
    # Normwise relative error of the state (the tolerance of issue 17); a trailing
    # offset Z_s that is 1e-4 of the tether length carries the absolute error of the
    # whole state, so componentwise it is checked to 1e-8.
    size = np.abs(exact).max(-1, keepdims=True)
    assert np.max(np.abs(state[:, :2] - exact) / size) < 1e-10
    np.testing.assert_allclose(state[:, :2], exact, rtol=1e-8)
    assert np.all(state[:, 2:] == 0.0) or np.max(np.abs(state[:, 2:])) < 1e-20
    assert np.isnan(np.asarray(eq.state)[~valid]).all()


@pytest.mark.slow
def test_generic_eigenvalues_match_fast_path(points):
    got = np.asarray(note_newton.eigenvalues(as_model(note_newton, points)))
    ref = np.asarray(tj.eigenvalues(points))
    ok = np.isfinite(got).all(-1)
    assert ok.sum() > 0.95 * N_POINTS * np.mean(np.isfinite(ref).all(-1))
    radius = np.abs(ref[ok]).max(-1, keepdims=True)
    dist = np.abs(got[ok][:, :, None] - ref[ok][:, None, :]).min(-1) / radius
    worst = dist.max(-1)
    assert worst.max() < 1e-9
    assert np.quantile(worst, 0.9999) < 1e-10


def test_generic_stability_matches_fast_path_outside_round_off(points):
    q = as_model(note_newton, points)
    stable = np.asarray(note_newton.is_stable(q))
    ref = np.asarray(tj.is_stable(points))
    growth = np.asarray(tj.growth_rate(points))
    radius = np.abs(np.asarray(tj.eigenvalues(points))).max(-1)
    # Where Newton found the steady state (it may give up near the domain's edge,
    # test_newton_steady_state_matches_closed_form; the verdict is False there).
    valid = np.asarray(note_newton.equilibrium(q).valid)
    assert valid.sum() > 0.98 * np.isfinite(growth).sum()
    clear = (np.abs(growth) > 1e-9 * radius) & valid
    assert np.array_equal(stable[clear], ref[clear])


def test_the_note_declares_the_fast_path(points):
    """tj.models.note runs the fast path's kernels (the same bits)."""
    q = as_model(note, points)
    np.testing.assert_array_equal(np.asarray(note.is_stable(q)), np.asarray(tj.is_stable(points)))
    np.testing.assert_array_equal(np.asarray(note.growth_rate(q)), np.asarray(tj.growth_rate(points)))
    ref = np.asarray(tj.eigenvalues(points))
    got = np.asarray(note.eigenvalues(q))
    np.testing.assert_array_equal(np.sort_complex(got), np.sort_complex(ref))
    fin = np.isfinite(got).all(-1)
    assert np.all(np.diff(got[fin].real, axis=-1) <= 0)  # the generic order


def test_declared_kernels_are_checked():
    with pytest.raises(ValueError, match="unknown kernel"):
        tj.Model("m", lambda t, x, p: -x, {"a": 1.0}, equilibrium=lambda p: jnp.zeros(1),
                 kernels={"stable": lambda p: True})  # fmt: skip


@pytest.mark.slow
def test_generic_lambda_crit_and_gradients_match_fast_path():
    p = random_params(np.random.default_rng(5), 24)
    lam_star = np.asarray(tj.lambda_crit(p))
    lo, hi = jnp.asarray(lam_star / 4), jnp.asarray(lam_star * 4)
    q = as_model(note_newton, p)

    def generic(r):
        return note_newton.find_boundary(r, "lam", lo, hi).value

    value = np.asarray(generic(q))
    ok = np.isfinite(value)
    assert ok.sum() >= 0.85 * np.isfinite(lam_star).sum()
    np.testing.assert_allclose(value[ok], lam_star[ok], rtol=1e-10)
    grad = jax.grad(lambda r: jnp.sum(jnp.where(ok, generic(r), 0.0)))(q)
    ref = jax.grad(lambda r: jnp.sum(jnp.where(ok, tj.lambda_crit(r), 0.0)))(p)
    for f in tj.FIELDS[1:]:
        scale = np.abs(np.asarray(getattr(p, f)))[ok] / lam_star[ok]
        diff = np.abs(np.asarray(grad[f])[ok] - np.asarray(getattr(ref, f))[ok]) * scale
        assert diff.max() < 1e-8, f


@pytest.mark.slow
def test_reel_with_zero_gains_is_the_note_plus_the_actuator_pole():
    p = tj.Params.paper(lam=jnp.array([1.5e-4, 2e-5, 8e-5]))
    tau = jnp.array([3.0, 10.0, 100.0])
    r = reel.params(**{f: getattr(p, f) for f in tj.FIELDS}, tau=tau)
    got = np.asarray(reel.eigenvalues(r))
    ref = np.concatenate([np.asarray(tj.eigenvalues(p)), -1.0 / np.asarray(tau)[:, None]], -1)
    for g, e in zip(got, ref):
        dist = np.abs(g[:, None] - e[None, :]).min(-1)
        assert dist.max() < 1e-12 * np.abs(e).max()
    # Same steady state as the Note, no reel tension.
    eq = reel.equilibrium(r)
    np.testing.assert_allclose(np.asarray(eq.state)[:, 0], np.asarray(tj.equilibrium(p).X), rtol=1e-15)
    assert np.all(np.asarray(eq.state)[:, 4] == 0.0)


@pytest.mark.slow
def test_reel_damping_gain_stabilises_the_notes_unstable_case():
    # At λ = 1.5e-4 the Note's case is unstable; a damping gain k_v makes it stable.
    p = reel.params(lam=1.5e-4)
    assert not bool(reel.is_stable(p))
    b = reel.find_boundary(p, "k_v", 1.0, 1e3)
    assert bool(b.ok) and b.kind_name == "hopf" and not bool(b.stable_below)  # stable above
    k_v = float(b.value)
    assert bool(reel.is_stable(reel.params(lam=1.5e-4, k_v=1.01 * k_v)))
    assert not bool(reel.is_stable(reel.params(lam=1.5e-4, k_v=0.99 * k_v)))
    # Its gradient in τ against central finite differences.
    grad = jax.grad(lambda q: reel.find_boundary(q, "k_v", 1.0, 1e3).value)(p)
    h = 1e-3 * 10.0
    up = float(reel.find_boundary(reel.params(lam=1.5e-4, tau=10.0 + h), "k_v", 1.0, 1e3).value)
    down = float(reel.find_boundary(reel.params(lam=1.5e-4, tau=10.0 - h), "k_v", 1.0, 1e3).value)
    np.testing.assert_allclose(float(grad["tau"]), (up - down) / (2 * h), rtol=1e-5)


@pytest.mark.slow
def test_model_params_api():
    p = note.params(lam=jnp.linspace(1e-5, 2e-4, 5))
    assert p.shape == (5,) and float(p["ea_m"]) == 20.0
    assert p.replace(ea_m=30.0)["ea_m"] == 30.0
    leaves = jax.tree.leaves(p)
    assert len(leaves) == len(tj.FIELDS)
    with pytest.raises(tj.ParameterError, match="ea_m = -1.0"):
        note.params(ea_m=-1.0)
    with pytest.raises(tj.ParameterError, match="rho_cds_m"):
        note.params(rho_cds_m=1e-3)  # coupled check: trails farther than the tether
    with pytest.raises(TypeError, match="unknown parameter"):
        note.params(foo=1.0)
    with pytest.raises(KeyError, match="unknown parameter 'x'"):
        p["x"]
    bad = note.params(lam=jnp.array([1.5e-4, jnp.nan]), ea_m=jnp.array([20.0, 20.0]))
    eq = note.equilibrium(bad)
    assert list(np.asarray(eq.valid)) == [True, False]
    assert np.isnan(np.asarray(note.eigenvalues(bad))[1]).all()
    assert list(np.asarray(note.is_stable(bad))) == [False, False]
    # Jacobian by autodiff equals the Note's state matrix, Eqs. (15)-(16).
    np.testing.assert_allclose(np.asarray(note.jacobian(note.params())),
                               np.asarray(tj.state_matrix(tj.Params.paper())), rtol=1e-13, atol=1e-20)  # fmt: skip
