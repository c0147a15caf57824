"""Steady state, Eqs. (10)-(14), against the equations themselves and bad input."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import tetherjax as tj

from .domain import random_params


def test_paper_steady_state_satisfies_eqs_10_to_13():
    p = tj.Params.paper()
    eq = tj.equilibrium(p)
    w2 = p.omega**2
    tension_m = float(eq.tension_m)
    # (10): 3 ω² X - (T/m) X / l = 0 ; (11): (T/m) Z / l + ½ (ρ C_D S/m) ω² R² (1-Ω/ω)² = 0
    assert abs(3 * w2 * eq.X - tension_m * eq.X / eq.l) < 1e-12 * abs(3 * w2 * eq.X)
    drag = 0.5 * p.rho_cds_m * w2 * p.radius**2 * (1 - p.omega_earth / p.omega) ** 2
    assert abs(tension_m * eq.Z / eq.l + drag) < 1e-12 * drag
    # (12), (13)
    assert np.isclose(tension_m, p.ea_m * (eq.l - p.l0) / p.l0, rtol=1e-12)
    assert np.isclose(eq.l**2, eq.X**2 + eq.Z**2, rtol=1e-14)
    # (24): ε = 3 m ω² l_s / EA
    assert np.isclose(eq.strain, 3 * w2 * eq.l / p.ea_m, rtol=1e-13)
    assert bool(eq.valid) and eq.X < 0 and eq.Z < 0


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_residuals_vanish_on_random_points(seed):
    p = random_params(np.random.default_rng(seed), 64)
    eq = tj.equilibrium(p)
    ok = np.asarray(eq.valid)
    x, z, l = (np.asarray(v)[ok] for v in (eq.X, eq.Z, eq.l))
    ea, l0 = np.asarray(p.ea_m)[ok], np.asarray(p.l0)[ok]
    w = np.asarray(p.omega)[ok]
    t = ea * (l - l0) / l0
    assert np.allclose(3 * w**2 * l, t, rtol=1e-9)
    assert np.allclose(x**2 + z**2, l**2, rtol=1e-12)
    assert np.all(x < 0) and np.all(z <= 0)


def test_outside_domain_gives_nan_and_invalid():
    load = 3 * 1.18e-3**2 * 1e5
    p = tj.Params.paper(
        ea_m=jnp.array([20.0, -1.0, 0.5 * load, 20.0, 20.0, jnp.nan, 20.0, 20.0]),
        rho_cds_m=jnp.array([2e-9, 2e-9, 2e-9, 1e-6, -1e-9, 2e-9, jnp.inf, 2e-9]),
        l0=jnp.array([1e5, 1e5, 1e5, 1e5, 1e5, 1e5, 1e5, -1.0]),
    )
    eq = tj.equilibrium(p)
    assert np.asarray(eq.valid).tolist() == [True] + [False] * 7
    for field in ("X", "Z", "l", "tension_m", "strain"):
        values = np.asarray(getattr(eq, field))
        assert np.isfinite(values[0]) and np.all(np.isnan(values[1:]))


def test_jit_vmap_grad():
    p = tj.Params.paper(ea_m=jnp.linspace(5.0, 50.0, 7))
    direct = tj.equilibrium(p)
    jitted = jax.jit(tj.equilibrium)(p)
    mapped = jax.vmap(lambda e: tj.equilibrium(tj.Params.paper().replace(ea_m=e)))(p.ea_m)
    for a, b, c in zip(direct, jitted, mapped):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_allclose(a, c, rtol=1e-15)
    # dl/d(EA/m) = -l0 * 3ω² l0 / (EA/m - 3ω²l0)²
    g = jax.grad(lambda e: tj.equilibrium(tj.Params.paper(ea_m=e)).l)(20.0)
    load = 3 * 1.18e-3**2 * 1e5
    assert np.isclose(g, -1e5 * load / (20.0 - load) ** 2, rtol=1e-12)


def test_stiff_tether_keeps_its_strain_digits():
    # ε ~ 4e-8: computing l_s - l0 by subtraction would keep only ~8 digits.
    p = tj.Params.paper(ea_m=1e7)
    load = 3 * 1.18e-3**2 * 1e5
    assert np.isclose(tj.equilibrium(p).strain, load / (1e7 - load), rtol=1e-15)


# --- issue 11: the model's assumption l_s/R <= MAX_TETHER_TO_RADIUS -----------------


def test_assumptions_hold_is_the_documented_bound_on_random_points():
    rng = np.random.default_rng(11)
    l0 = 10 ** rng.uniform(3, 6.9, 400)  # 1 km .. 8000 km: both sides of the bound
    p = tj.Params.paper(l0=jnp.asarray(l0), ea_m=jnp.asarray(10 ** rng.uniform(1, 7, 400)))
    eq = tj.equilibrium(p)
    expected = np.asarray(eq.valid) & (np.asarray(eq.l) / 6.6e6 <= tj.MAX_TETHER_TO_RADIUS)
    got = np.asarray(tj.assumptions_hold(p))
    assert (got == expected).all()
    assert got.any() and (~got & np.asarray(eq.valid)).any()  # both kinds drawn
    assert bool(tj.assumptions_hold(tj.Params.paper()))
    assert not bool(tj.assumptions_hold(tj.Params.paper(l0=6.5e6, ea_m=1e6)))
