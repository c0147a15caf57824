"""``Model.criticality`` (tetherjax._criticality.model): the generic engine's Hopf
boundary with its first Lyapunov coefficient, against the Note's fast path and
textbook models."""

import jax
import jax.numpy as jnp
import numpy as np

import tetherjax as tj
from tetherjax._criticality.hopf import CriticalityFlag

from .test_model_boundary import BRUSSELATOR, PITCHFORK


def test_brusselator_supercritical_at_b_equals_one_plus_a_squared():
    a = jnp.array([0.7, 1.0, 2.0])
    c = BRUSSELATOR.criticality(BRUSSELATOR.params(a=a), "b", 1.0, 8.0)
    np.testing.assert_allclose(c.value, 1.0 + a**2, rtol=1e-12)
    np.testing.assert_allclose(c.omega, a, rtol=1e-10)  # ω0 = a at the Hopf point
    assert bool(jnp.all(c.supercritical)) and bool(jnp.all(c.l1 < 0))
    assert bool(jnp.all(c.flag == 0))
    # the cycle exists above b*, where the steady state is unstable
    assert bool(jnp.all(c.cycle_side == 1.0))


def test_gradient_of_l1_against_finite_differences():
    l1 = lambda a: BRUSSELATOR.criticality(BRUSSELATOR.params(a=a), "b", 1.0, 8.0).l1  # noqa: E731
    g = float(jax.grad(l1)(1.3))
    h = 1e-5
    fd = (float(l1(1.3 + h)) - float(l1(1.3 - h))) / (2 * h)
    assert abs(g - fd) <= 1e-6 * abs(fd)


def test_no_hopf_point_is_nan_with_flag_and_nan_gradient():
    c = BRUSSELATOR.criticality(BRUSSELATOR.params(a=1.0), "b", 3.0, 8.0)  # b* = 2 is outside
    assert int(c.flag) == int(CriticalityFlag.NO_CROSSING)
    assert np.isnan(float(c.l1)) and np.isnan(float(c.value))
    g = jax.grad(lambda a: BRUSSELATOR.criticality(BRUSSELATOR.params(a=a), "b", 3.0, 8.0).l1)(1.0)
    assert np.isnan(float(g))
    fold = PITCHFORK.criticality(PITCHFORK.params(), "mu", -1.0, 1.0)  # a real root at 0
    assert int(fold.flag) == int(CriticalityFlag.NOT_HOPF)
    assert np.isnan(float(fold.l1))


def test_note_model_matches_the_fast_path():
    p = tj.Params.paper(ea_m=jnp.array([2.0, 20.0]), rho_cds_m=jnp.array([4e-9, 2e-9]))
    fast = tj.criticality(p, "lam", 1e-7, 1e-3)
    m = tj.models.note
    generic = m.criticality(m.params(**{f: getattr(p, f) for f in tj.FIELDS}), "lam", 1e-7, 1e-3)
    np.testing.assert_allclose(generic.value, fast.value, rtol=1e-9)
    np.testing.assert_allclose(generic.omega, fast.omega, rtol=1e-8)
    np.testing.assert_allclose(generic.l1, fast.l1, rtol=1e-6)
    np.testing.assert_array_equal(generic.supercritical, fast.supercritical)
