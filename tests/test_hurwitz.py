"""The generic spectrum and stability kernels on random matrices and polynomials
(tetherjax._spectrum.polynomial, _spectrum.roots, _stability.hurwitz).

Evidence: numpy.poly / LAPACK eigenvalues for the characteristic polynomial and the
roots; the Liénard-Chipart classification against the signs of the real parts of the
known roots of random polynomials of orders 2-16, disagreement allowed only inside a
stated round-off band; the roots' custom JVP against central finite differences.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tetherjax  # noqa: F401  (float64)
import mpmath as mp

import tetherjax as tj
from tetherjax._spectrum.polynomial import characteristic_polynomial, hessenberg, la_budde

from .domain import random_params
from tetherjax._spectrum.roots import polynomial_roots
from tetherjax._stability.hurwitz import hurwitz_determinants, is_hurwitz, boundary_tests

ORDERS = (*range(2, 9), 12, 16)

BAND = 1e-8
"""Round-off band of the classification: a polynomial whose closest root to the
imaginary axis has |Re s| < BAND * max |s| may be classified either way.  It is the
band of the coefficients themselves (numpy.poly of roots of moduli 0.1..10 rounds
them, which moves the roots): measured on these seeds, the widest disagreement is
at 1.1e-9 (n = 8), below 1e-11 for n <= 5."""


def random_roots(rng, n, count):
    """Roots of real polynomials of degree n: conjugate pairs and real roots, real
    parts log-uniform over 1e-12..1 in magnitude (half of them positive), moduli
    0.1..10: many polynomials are within round-off of the boundary."""
    roots = np.zeros((count, n), complex)
    for i in range(count):
        k = 0
        while k < n:
            re = 10 ** rng.uniform(-12, 0) * rng.choice([-1.0, 1.0], p=[0.7, 0.3])
            if n - k >= 2 and rng.random() < 0.6:
                im = rng.uniform(0.1, 10)
                roots[i, k : k + 2] = [re + 1j * im, re - 1j * im]
                k += 2
            else:
                roots[i, k] = re
                k += 1
    return roots


@pytest.mark.parametrize("n", [2, 5, 8])
def test_polynomial_of_random_matrices_matches_numpy_poly(n):
    rng = np.random.default_rng(n)
    a = rng.normal(size=(300, n, n)) * 10.0 ** rng.uniform(-3, 3, size=(300, 1, 1))
    ref = np.array([np.poly(m) for m in a])
    scale = np.abs(np.linalg.eigvals(a)).max(-1)[:, None] ** np.arange(n + 1)
    for method in ("berkowitz", "la_budde"):
        c = np.asarray(characteristic_polynomial(jnp.asarray(a), method))
        assert np.max(np.abs(c - ref) / scale) < 1e-12, method


def exact_polynomial(a: np.ndarray, digits: int = 50) -> list:
    """det(s I - A) of a float64 matrix in ``digits``-digit arithmetic (Berkowitz's
    recurrence, exact up to the working precision)."""
    with mp.workdps(digits):
        n = a.shape[0]
        m = [[mp.mpf(float(x)) for x in row] for row in a]
        c = [mp.mpf(1), -m[0][0]]
        for k in range(1, n):
            col, v = [mp.mpf(1), -m[k][k]], [m[i][k] for i in range(k)]
            for j in range(k):
                col.append(-mp.fsum(m[k][i] * v[i] for i in range(k)))
                if j < k - 1:
                    v = [mp.fsum(m[i][l] * v[l] for l in range(k)) for i in range(k)]
            c = [mp.fsum(col[i - j] * c[j] for j in range(max(0, i - k - 1), min(i, k) + 1))
                 for i in range(k + 2)]
        return c


@pytest.mark.parametrize("n, count", [(3, 20), (5, 20), (8, 10), (12, 4), (16, 2)])
def test_polynomial_against_mpmath(n, count):
    """The default polynomial (Berkowitz, written out for n <= 6 and rolled beyond)
    against 50 digits, normwise in the root scale ρ."""
    rng = np.random.default_rng(5 + n)
    a = rng.normal(size=(count, n, n)) * 10.0 ** rng.uniform(-3, 3, size=(count, 1, 1))
    got = np.asarray(characteristic_polynomial(jnp.asarray(a)))
    for i in range(count):
        exact = exact_polynomial(a[i])
        rho = max(float(abs(exact[k])) ** (1.0 / k) for k in range(1, n + 1))
        err = max(abs(float(exact[k]) - got[i, k]) / rho**k for k in range(n + 1))
        assert err < 1e-13, (n, i, err)


def test_polynomial_keeps_small_coefficients_of_lightly_damped_jacobians():
    """On the Note's Jacobians (damping 1e-3..1e-8 of the stiffness, random points of
    the whole domain) every coefficient keeps its relative accuracy — what the Hurwitz
    test functions of a lightly damped system need (an orthogonal reduction loses up
    to 1e-4 of Δ3 there)."""
    p = random_params(np.random.default_rng(3), 60)
    a = np.asarray(tj.state_matrix(p))
    a = a[np.isfinite(a).all((-1, -2))]
    assert len(a) > 30
    got = np.asarray(characteristic_polynomial(jnp.asarray(a)))
    for i in range(len(a)):
        exact = exact_polynomial(a[i])
        rel = [abs(float((mp.mpf(float(got[i, k])) - exact[k]) / exact[k])) for k in range(1, 5)]
        assert max(rel) < 1e-9, (i, rel)


@pytest.mark.parametrize("n", [2, 4, 6])
def test_rolled_berkowitz_equals_the_written_out_one(n):
    """The rolled loops sum the same terms as the straight-line algorithm."""
    from tetherjax._spectrum.polynomial import berkowitz, berkowitz_rolled

    rng = np.random.default_rng(40 + n)
    a = jnp.asarray(rng.normal(size=(50, n, n)) * 10.0 ** rng.uniform(-3, 3, size=(50, 1, 1)))
    full = np.asarray(jax.vmap(berkowitz)(a))
    rolled = np.asarray(jax.vmap(berkowitz_rolled)(a))
    scale = np.abs(np.linalg.eigvals(np.asarray(a))).max(-1)[:, None] ** np.arange(n + 1)
    assert np.max(np.abs(full - rolled) / scale) < 1e-14


def test_la_budde_on_hessenberg_keeps_the_spectrum():
    rng = np.random.default_rng(1)
    a = jnp.asarray(rng.normal(size=(8, 8)))
    h = np.asarray(hessenberg(a))
    assert np.max(np.abs(np.tril(h, -2))) == 0.0
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(h)),
                               np.sort_complex(np.linalg.eigvals(np.asarray(a))), atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(np.asarray(la_budde(jnp.asarray(h))), np.poly(np.asarray(a)), atol=1e-11)


@pytest.mark.parametrize("n", ORDERS)
def test_hurwitz_classification_against_roots(n):
    rng = np.random.default_rng(100 + n)
    roots = random_roots(rng, n, 2000)
    coeffs = np.real(np.array([np.poly(r) for r in roots]))
    stable = np.all(roots.real < 0, axis=-1)
    margin = np.min(np.abs(roots.real), axis=-1) / np.abs(roots).max(-1)
    got = np.asarray(is_hurwitz(jnp.asarray(coeffs)))
    wrong = got != stable
    assert not np.any(wrong & (margin > BAND)), margin[wrong].max()
    assert stable.sum() > 50 and (~stable).sum() > 100  # both classes represented (n = 16: 57 stable)


@pytest.mark.slow
@pytest.mark.parametrize("n", [3, 4, 8])
def test_roots_match_lapack(n):
    rng = np.random.default_rng(200 + n)
    a = rng.normal(size=(500, n, n))
    c = characteristic_polynomial(jnp.asarray(a))
    got = np.asarray(polynomial_roots(c))
    ref = np.linalg.eigvals(a)
    # Each reference eigenvalue has a root within 1e-10 of the spectral radius.
    dist = np.abs(ref[:, :, None] - got[:, None, :]).min(-1) / np.abs(ref).max(-1, keepdims=True)
    assert np.max(dist) < 1e-10
    assert np.all(np.diff(got.real, axis=-1) <= 1e-12 * np.abs(ref).max(-1, keepdims=True))


def test_roots_jvp_against_finite_differences():
    rng = np.random.default_rng(7)
    c = jnp.asarray(np.poly(rng.normal(size=(6, 6))))
    dc = jnp.asarray(np.concatenate([[0.0], rng.normal(size=6)]))
    _, tangent = jax.jvp(polynomial_roots, (c,), (dc,))
    h = 1e-6
    fd = (polynomial_roots(c + h * dc) - polynomial_roots(c - h * dc)) / (2 * h)
    np.testing.assert_allclose(np.asarray(tangent), np.asarray(fd), rtol=1e-6, atol=1e-8)


def test_test_functions_vanish_on_the_boundary():
    # s⁴ + ... with roots ±2i (Hopf) and -1, -3: Δ3 = 0; with a root at 0: a_n = 0.
    hopf = np.real(np.poly([2j, -2j, -1.0, -3.0]))
    fold = np.real(np.poly([0.0, -1.0, -1 + 1j, -1 - 1j]))
    h, _ = boundary_tests(jnp.asarray(hopf))
    _, f = boundary_tests(jnp.asarray(fold))
    assert abs(float(h)) < 1e-13 and abs(float(f)) < 1e-15
    d = np.asarray(hurwitz_determinants(jnp.asarray(np.real(np.poly([-1.0, -2.0, -3.0])))))
    np.testing.assert_allclose(d, [6.0, 6 * 11 - 6, 6.0 * (6 * 11 - 6)], rtol=1e-13)
