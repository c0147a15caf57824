"""The LAPACK-free linear algebra of tetherjax._numerics.linear_solve and
_spectrum.eigenvectors (issue 27.15): the same numbers and derivatives as jnp.linalg,
and no LAPACK call left in the engine's programs, so that none can deadlock in
jaxlib's batched LAPACK kernels (two independent batched calls on a 2-thread pool)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tetherjax as tj
from tetherjax import models
from tetherjax._numerics.linear_solve import det, inv, solve
from tetherjax._spectrum.eigenvectors import eig

RNG = np.random.default_rng(27)


def _matrices(n, batch=6, complex_=False):
    a = RNG.normal(size=(batch, n, n)) + 3.0 * np.eye(n)
    if complex_:
        a = a + 1j * RNG.normal(size=(batch, n, n))
    return jnp.asarray(a)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 8])
@pytest.mark.parametrize("complex_", [False, True])
def test_solve_det_inv_equal_lapack(n, complex_):
    a = _matrices(n, complex_=complex_)
    b = jnp.asarray(RNG.normal(size=(6, n))).astype(a.dtype)
    ref = jnp.linalg.solve(a, b[..., None])[..., 0]
    np.testing.assert_allclose(solve(a, b), ref, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(solve(a, b[..., None])[..., 0], ref, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(det(a), jnp.linalg.det(a), rtol=1e-12)
    np.testing.assert_allclose(inv(a), jnp.linalg.inv(a), rtol=1e-11, atol=1e-13)


@pytest.mark.slow
@pytest.mark.parametrize("n", [2, 4, 6])
def test_derivatives_equal_lapack(n):
    a = _matrices(n)
    b = jnp.asarray(RNG.normal(size=(6, n)))

    def ours(a, b):
        return jnp.sum(jnp.sin(solve(a, b))) + jnp.sum(det(a) ** 2)

    def ref(a, b):
        return jnp.sum(jnp.sin(jnp.linalg.solve(a, b[..., None])[..., 0])) + jnp.sum(jnp.linalg.det(a) ** 2)

    for g, r in zip(jax.grad(ours, (0, 1))(a, b), jax.grad(ref, (0, 1))(a, b)):
        np.testing.assert_allclose(g, r, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(jax.jacfwd(det)(a[0]), jax.jacfwd(jnp.linalg.det)(a[0]), rtol=1e-10, atol=1e-12)


@pytest.mark.slow
def test_singular_matrices():
    # det 0 with the cofactor derivative (rank n - 1, zero pivot last), as jnp.linalg;
    # a solve with a singular matrix is not finite (callers flag it), never finite wrong.
    a = jnp.array([[1.0, 2.0, 3.0, 4.0], [2.0, 4.0, 6.0, 8.0], [1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 2.0]])
    assert float(det(a)) == 0.0
    np.testing.assert_allclose(jax.grad(det)(a), jax.grad(jnp.linalg.det)(a), atol=1e-12)
    assert not np.all(np.isfinite(solve(a, jnp.ones(4))))
    z = jnp.zeros((5, 5))
    assert float(det(z)) == 0.0 and np.all(jax.grad(det)(z) == 0.0)
    assert np.isnan(det(jnp.full((4, 4), jnp.nan)))


@pytest.mark.slow
@pytest.mark.parametrize("n", [2, 4, 5, 7])
def test_eig_gives_eigenpairs(n):
    a = jnp.asarray(RNG.normal(size=(4, n, n)))
    w, v, u = eig(a)
    ref = np.linalg.eigvals(np.asarray(a))
    gap = np.abs(np.asarray(w)[:, :, None] - ref[:, None, :])
    assert np.max(np.min(gap, axis=1)) < 1e-9 and np.max(np.min(gap, axis=2)) < 1e-9
    a = a.astype(jnp.complex128)
    av = jnp.einsum("bij,bjk->bik", a, v)
    np.testing.assert_allclose(av, v * w[:, None, :], atol=1e-9)
    ua = jnp.einsum("bij,bjk->bik", u, a)
    np.testing.assert_allclose(ua, u * w[:, :, None], atol=1e-8)
    np.testing.assert_allclose(jnp.einsum("bij,bjk->bik", u, v), np.broadcast_to(np.eye(n), (4, n, n)), atol=1e-8)


def _lapack_calls(fn, *args) -> list[str]:
    text = jax.jit(fn).lower(*args).compile().as_text()
    return [t for t in re.findall(r'custom_call_target="([^"]+)"', text) if "lapack" in t]


@pytest.mark.slow
def test_no_lapack_call_in_the_reel_programs():
    # Two independent batched LAPACK calls in one program can deadlock (issue 27.15);
    # the engine's programs have none at all, which rules that out by construction.
    reel = models.reel
    p = reel.params(lam=jnp.geomspace(1e-6, 1e-3, 8), k_v=1.0)
    assert _lapack_calls(reel.is_stable, p) == []
    assert _lapack_calls(reel.eigenvalues, p) == []
    assert _lapack_calls(lambda q: reel.find_boundary(q, "k_v", 1.0, 1000.0).value, p) == []


@pytest.mark.slow
def test_no_lapack_call_in_the_criticality_map():
    p = tj.Params.paper(ea_m=jnp.geomspace(0.5, 200.0, 4)[:, None], rho_cds_m=jnp.geomspace(1e-10, 1.5e-8, 2)[None, :])
    assert _lapack_calls(lambda q: tj.criticality(q, "lam", 1e-8, 1e-2), p) == []


WATCHDOG_S = 600


@pytest.mark.slow
def test_batched_programs_end_under_a_watchdog():
    # The sizes of the hangs that fit a CI run: a reel stability map of 2e5
    # points evaluated three times (each evaluation a fresh chance for two LAPACK calls
    # to meet on the pool) and a 1000-point reel boundary search.  On the old code the
    # child blocked for ever at 0 % CPU; the watchdog turns that into a failure.
    code = textwrap.dedent(
        """
        import jax, jax.numpy as jnp
        jax.config.update("jax_enable_x64", True)
        from tetherjax import models
        reel = models.reel
        p = reel.params(lam=jnp.geomspace(1e-6, 1e-3, 200_000), k_v=1.0)
        for _ in range(3):
            jax.block_until_ready(reel.is_stable(p))
        q = reel.params(lam=jnp.geomspace(1e-6, 1e-3, 1000))
        jax.block_until_ready(reel.find_boundary(q, "k_v", 1.0, 1000.0).value)
        print("done")
        """
    )
    env = dict(os.environ, JAX_PLATFORMS="cpu", TETHERJAX_CACHE_DIR="off")
    try:
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=WATCHDOG_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the batched reel programs did not end within {WATCHDOG_S} s (a deadlock)")
    assert out.returncode == 0 and out.stdout.strip() == "done", out.stderr[-2000:]
