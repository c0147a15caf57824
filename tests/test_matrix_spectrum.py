"""Models past the characteristic polynomial's reach (n > POLYNOMIAL_N = 12 states):
spectrum, stability and boundaries from LAPACK's eigenvalues of the Jacobian
(tetherjax._spectrum.matrix).

Evidence: numpy.linalg.eigvals of the model's own Jacobian; the boundary brackets the
sign change of numpy's growth rate, and its gradient matches central finite
differences of the solve itself.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tetherjax as tj
from tetherjax._spectrum.matrix import eigenvalue_tests
from tetherjax._spectrum.polynomial import POLYNOMIAL_N
from tetherjax.models import beads


def spread(m: tj.Model, count: int, seed: int):
    rng = np.random.default_rng(seed)
    return m.params(lam=jnp.asarray(m.defaults["lam"] * 10 ** rng.uniform(-1, 1, count)),
                    ea_m=jnp.asarray(m.defaults["ea_m"] * 10 ** rng.uniform(-1, 1, count)))  # fmt: skip


def test_eigenvalue_tests_on_known_spectra():
    w = jnp.asarray([-1.0 + 2j, -1.0 - 2j, -0.5 + 0j, -3.0 + 0j])
    stable, hopf, fold = eigenvalue_tests(w)
    assert bool(stable) and float(hopf) == pytest.approx(1 / 3) and float(fold) == pytest.approx(0.5 / 3)  # radius 3
    stable, hopf, fold = eigenvalue_tests(jnp.asarray([0.1 + 1j, 0.1 - 1j, -2.0 + 0j]))
    assert not bool(stable) and float(hopf) < 0 < float(fold)
    _, hopf, fold = eigenvalue_tests(jnp.asarray([-1.0 + 0j, 2.0 + 0j]))  # no complex pair
    assert float(hopf) == 1.0 and float(fold) < 0
    assert all(np.isnan(float(x)) for x in eigenvalue_tests(jnp.asarray([jnp.nan + 0j, 1.0 + 0j]))[1:])


@pytest.mark.parametrize("segments", [4, 8])
def test_spectrum_and_stability_are_lapacks(segments):
    m = beads(segments)
    assert m.n_states > POLYNOMIAL_N
    q = spread(m, 40, segments)
    jac = np.asarray(m.jacobian(q))
    ok = np.isfinite(jac).all((-1, -2))
    assert ok.sum() >= 35
    ref = np.linalg.eigvals(jac[ok])
    got = np.asarray(m.eigenvalues(q))[ok]
    radius = np.abs(ref).max(-1, keepdims=True)
    dist = np.abs(ref[:, :, None] - got[:, None, :]).min(-1) / radius
    assert dist.max() < 1e-12
    assert np.all(np.diff(got.real, axis=-1) <= 0)
    growth = ref.real.max(-1)
    np.testing.assert_allclose(np.asarray(m.growth_rate(q))[ok], growth, rtol=0, atol=1e-12 * radius[:, 0].max())
    np.testing.assert_array_equal(np.asarray(m.is_stable(q))[ok], growth < 0)
    assert 0 < (growth < 0).sum() < ok.sum()  # both verdicts occur
    assert not np.asarray(m.is_stable(q))[~ok].any() and np.isnan(np.asarray(m.eigenvalues(q))[~ok]).all()


@pytest.mark.slow
def test_boundary_of_a_sixteen_state_model_with_gradient():
    m = beads(4)
    b = m.find_boundary(m.params(), "lam", 1e-6, 1e-3)
    assert tj.BoundaryKind(int(b.kind)) == tj.BoundaryKind.HOPF and int(b.flag) == 0
    lam = float(b.value)
    below, above = (np.linalg.eigvals(np.asarray(m.jacobian(m.params(lam=x)))).real.max()
                    for x in (lam * (1 - 1e-7), lam * (1 + 1e-7)))  # fmt: skip
    assert below < 0 < above
    ea = m.defaults["ea_m"]
    grad = float(jax.grad(lambda e: m.find_boundary(m.params(ea_m=e), "lam", 1e-6, 1e-3).value)(ea))
    h = 1e-3 * ea
    fd = (float(m.find_boundary(m.params(ea_m=ea + h), "lam", 1e-6, 1e-3).value)
          - float(m.find_boundary(m.params(ea_m=ea - h), "lam", 1e-6, 1e-3).value)) / (2 * h)  # fmt: skip
    assert grad == pytest.approx(fd, rel=1e-5)
