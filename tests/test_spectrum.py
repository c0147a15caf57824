"""The elementwise quartic spectrum kernel against LAPACK, and its derivatives."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import tetherjax as tj
from tetherjax._spectrum.quartic import Polynomial, quartic_roots

from .domain import note_groups, random_params


def _match_error(ours, ref):
    """Largest distance from each LAPACK eigenvalue to its nearest kernel eigenvalue,
    and vice versa."""
    d = np.abs(ours[:, :, None] - ref[:, None, :])
    return np.maximum(d.min(axis=1).max(axis=1), d.min(axis=2).max(axis=1))


@pytest.mark.parametrize(
    "sampler, n",
    [
        (lambda rng, n: random_params(rng, n), 20000),
        (lambda rng, n: random_params(rng, n, near_edge=True), 20000),
        (note_groups, 20000),
    ],
    ids=["whole-domain", "edges-of-domain", "note-groups"],
)
@pytest.mark.slow
def test_eigenvalues_agree_with_lapack(sampler, n):
    p = sampler(np.random.default_rng(3), n)
    ok = np.asarray(tj.equilibrium(p).valid)
    assert ok.mean() > 0.5
    ours = np.asarray(jax.jit(tj.eigenvalues)(p))[ok]
    ref = np.linalg.eigvals(np.asarray(tj.state_matrix(p))[ok])
    rel = _match_error(ours, ref) / np.abs(ref).max(axis=1)
    assert rel.max() < 1e-9
    # Conjugate pairs, the root of positive imaginary part first.
    assert np.all(ours[:, 0].imag >= 0) and np.all(ours[:, 2].imag >= 0)
    np.testing.assert_array_equal(ours[:, 1], np.conj(ours[:, 0]) * (ours[:, 0].imag != 0) + ours[:, 1] * (ours[:, 0].imag == 0))


def test_eigenvalues_near_the_stability_boundary():
    rng = np.random.default_rng(4)
    base = note_groups(rng, 3000)
    lam_star = np.asarray(tj.lambda_crit(base))
    lam = lam_star * (1 + rng.uniform(-1e-6, 1e-6, lam_star.shape))
    p = base.replace(lam=np.where(np.isfinite(lam), lam, 1e-5))
    ok = np.asarray(tj.equilibrium(p).valid)
    ours = np.asarray(tj.eigenvalues(p))[ok]
    ref = np.linalg.eigvals(np.asarray(tj.state_matrix(p))[ok])
    rel = _match_error(ours, ref) / np.abs(ref).max(axis=1)
    assert rel.max() < 1e-9


def test_growth_rate_and_least_stable_mode():
    p = tj.Params.paper()
    vals = np.linalg.eigvals(np.asarray(tj.state_matrix(p)))
    top = vals[np.argmax(vals.real)]
    assert np.isclose(tj.growth_rate(p), top.real, rtol=1e-10)
    mode = tj.least_stable_mode(p)
    assert np.isclose(mode.growth_rate, top.real, rtol=1e-10)
    assert np.isclose(mode.frequency, abs(top.imag), rtol=1e-12)


def test_eigenvectors_solve_the_eigenproblem():
    p = random_params(np.random.default_rng(5), 3000)
    ok = np.asarray(tj.equilibrium(p).valid)
    vals, vecs = (np.asarray(v)[ok] for v in tj.eigenmodes(p))
    a = np.asarray(tj.state_matrix(p))[ok]
    residual = np.abs(a @ vecs - vecs * vals[:, None, :]).max(axis=1)
    scale = np.abs(a).max(axis=(1, 2))[:, None] + np.abs(vals)
    assert np.all(residual <= 1e-8 * scale)
    np.testing.assert_allclose(np.linalg.norm(vecs, axis=1), 1.0, rtol=1e-12)
    assert np.all(np.abs(vecs[:, 0, :].imag) < 1e-12) and np.all(vecs[:, 0, :].real >= 0)


def test_growth_rate_gradient_matches_finite_differences():
    p = tj.Params.paper()
    grad = jax.grad(lambda q: tj.growth_rate(q))(p)
    for field in ("lam", "ea_m", "rho_cds_m", "l0"):
        x = getattr(p, field)
        h = 1e-6 * x
        up = float(tj.growth_rate(p.replace(**{field: x + h})))
        down = float(tj.growth_rate(p.replace(**{field: x - h})))
        fd = (up - down) / (2 * h)
        assert np.isclose(getattr(grad, field), fd, rtol=1e-5), field


def test_quartic_roots_jvp_matches_finite_differences():
    a = Polynomial(*(jnp.array(v) for v in (0.02, 150.0, -3.0, 500.0)))
    tangent = Polynomial(*(jnp.array(v) for v in (1e-3, 0.5, 0.1, -2.0)))
    _, jvp = jax.jvp(quartic_roots, tuple(a), tuple(tangent))
    h = 1e-6
    up = quartic_roots(*(x + h * t for x, t in zip(a, tangent)))
    down = quartic_roots(*(x - h * t for x, t in zip(a, tangent)))
    np.testing.assert_allclose(jvp, (up - down) / (2 * h), rtol=1e-6, atol=1e-12)


@pytest.mark.slow
def test_jit_and_vmap_agree_with_broadcasting():
    p = tj.Params.paper(lam=jnp.geomspace(1e-6, 1e-3, 9))
    direct = tj.eigenvalues(p)
    mapped = jax.vmap(lambda lam: tj.eigenvalues(tj.Params.paper().replace(lam=lam)))(p.lam)
    jitted = jax.jit(tj.eigenvalues)(p)
    np.testing.assert_allclose(direct, mapped, rtol=1e-13)
    np.testing.assert_allclose(direct, jitted, rtol=1e-14)


def test_float32_input_is_computed_in_float64():
    lam32 = np.float32(1.5e-4)
    vals = tj.eigenvalues(tj.Params.paper(lam=jnp.asarray(lam32)))
    assert vals.dtype == jnp.complex128
    ref = tj.eigenvalues(tj.Params.paper(lam=float(lam32)))
    np.testing.assert_array_equal(vals, ref)


def test_invalid_points_give_nan():
    p = tj.Params.paper(ea_m=jnp.array([20.0, -1.0, jnp.nan]))
    vals = np.asarray(tj.eigenvalues(p))
    assert np.isfinite(vals[0]).all() and np.isnan(vals[1:]).all()
    assert np.isnan(vals[1:].real).all() and np.isnan(vals[1:].imag).all()
    assert np.isnan(np.asarray(tj.least_stable_mode(p).frequency)[1:]).all()
    assert np.isnan(np.asarray(tj.growth_rate(p))[1:]).all()


@pytest.mark.parametrize("kernel", [
    lambda p: tj.growth_rate(p),
    lambda p: tj.least_stable_mode(p).frequency,
    lambda p: tj.eigenvalues(p)[..., 2].real,
])
@pytest.mark.slow
def test_derivatives_of_nan_answers_are_nan(kernel):
    """No steady state (EA/m below 3 ω² l0): the answer is NaN and so is its
    derivative in every field, forward and reverse; a valid point's derivative is
    finite and matches a central difference."""
    bad = tj.Params.paper(ea_m=jnp.asarray(0.3))
    good = tj.Params.paper(ea_m=jnp.asarray(20.0))
    for grad in (jax.grad(kernel), jax.jacfwd(kernel)):
        assert all(np.isnan(float(v)) for v in jax.tree.leaves(grad(bad)))
        assert all(np.isfinite(float(v)) for v in jax.tree.leaves(grad(good)))
    h = 1e-3
    fd = (kernel(good.replace(ea_m=20.0 + h)) - kernel(good.replace(ea_m=20.0 - h))) / (2 * h)
    np.testing.assert_allclose(float(jax.grad(kernel)(good).ea_m), float(fd), rtol=1e-5)


@pytest.mark.parametrize(
    "coeffs",
    [
        (0.0, 5.0, 0.0, 4.0),  # biquadratic: Ferrari's resolvent root m = 0
        (0.0, 2.0, 0.0, 1.0),  # double pair ±i
        (-2.0, -1.0, 2.0, 0.0),  # real roots 2, 1, 0, -1
        (0.02, 150.0, -3.0, 500.0),  # the Note's shape: weakly damped, well separated
        (0.1, 8.0, -17.7, 4.6),  # strong λ-coupling: a real unstable pair
        (1e-3, 2.0, 1e-3, 1.0 + 1e-6),  # nearly coalesced modes
    ],
)
def test_quartic_roots_on_hard_polynomials(coeffs):
    ours = np.asarray(quartic_roots(*(jnp.array(c) for c in coeffs)))[None]
    ref = np.roots([1.0, *coeffs])[None]
    scale = np.abs(ref).max()
    # Repeated roots are ill-conditioned for every method: sqrt(eps) is the limit there.
    tol = 1e-7 if coeffs[:4] == (0.0, 2.0, 0.0, 1.0) else 1e-9
    assert _match_error(ours, ref)[0] <= tol * scale


@pytest.mark.slow
def test_fallback_restart_fixes_only_the_elements_that_need_it(monkeypatch):
    """Force the guard path: with a zero tolerance every element is restarted by the
    Aberth-Ehrlich iteration, in batches of an eighth, and must still agree with
    LAPACK and with the closed-form result."""
    import tetherjax._spectrum.quartic as spectrum
    import tetherjax._spectrum.split as split

    p = note_groups(np.random.default_rng(6), 500)
    a = spectrum.dimensionless_polynomial(p)
    closed = np.asarray(quartic_roots(*a))
    monkeypatch.setattr(split, "SPLIT_TOLERANCE", -1.0)
    restarted = np.asarray(jax.jit(lambda *c: spectrum.quartic_roots(*c))(*a))
    ref = np.array([np.roots([1.0, *c]) for c in np.stack([np.asarray(x) for x in a], axis=-1)])
    ok = np.isfinite(ref).all(axis=1)
    rel = _match_error(restarted[ok], ref[ok]) / np.abs(ref[ok]).max(axis=1)
    assert rel.max() < 1e-9
    np.testing.assert_allclose(restarted[ok], closed[ok], rtol=1e-8, atol=1e-12)


def _mp_eigenvalues(p, digits=50):
    """Eigenvalues (1/s) from the Note's coefficients of Eqs. (15)-(16) in 50-digit
    arithmetic (mpmath; more where the textbook form cancels: two digits per decade of
    stiffness): steady state, the textbook monic quartic, its roots."""
    import mpmath as mp

    out = []
    fields = [np.asarray(getattr(p.broadcast(), f)).ravel() for f in tj.FIELDS]
    for values in zip(*fields):
        strain = 3 * values[4] ** 2 * values[6] / values[1]
        mp.mp.dps = digits + int(max(0.0, -2 * np.log10(strain)))
        lam, ea_m, rho, radius, omega, omega_e, l0 = (mp.mpf(float(v)) for v in values)
        load = 3 * omega**2 * l0
        l_s = l0 * ea_m / (ea_m - load)
        z = -rho * radius**2 * (1 - omega_e / omega) ** 2 / 6
        x = -mp.sqrt(l_s**2 - z**2)
        k = 3 * l0 / (l_s**2 * (l_s - l0))
        c_x = -3 * z / (radius * (1 - omega_e / omega))
        c_z = 2 * c_x
        k_xx, k_xz = k * x * x, k * x * z
        k_zx = k_xz + 3 * z * lam
        k_zz = 3 * (l_s**3 - l0 * x * x) / (l_s**2 * (l_s - l0))
        coeffs = [1, c_x + c_z, k_xx + k_zz + c_x * c_z + 4, c_x * k_zz + c_z * k_xx + 2 * (k_zx - k_xz),
                  k_xx * k_zz - k_xz * k_zx]
        roots = mp.polyroots(coeffs, maxsteps=200, extraprec=400)
        out.append([complex(r * omega) for r in roots])
    return np.array(out)


def _stiff_params(rng, n):
    """Log-uniform over a wide domain, strain from 1e-2 down to 1e-25."""
    p = random_params(rng, n)
    omega, omega_e, radius, l0 = (np.asarray(getattr(p, f)) for f in ("omega", "omega_earth", "radius", "l0"))
    load = 3 * omega**2 * l0
    ea_m = load * (1 + 10 ** rng.uniform(2.0, 25.0, n))
    l_s = l0 * ea_m / (ea_m - load)
    rho = 6 * l_s / (radius**2 * (1 - omega_e / omega) ** 2) * 10 ** rng.uniform(-8.0, -1e-6, n)
    return p.replace(ea_m=ea_m, rho_cds_m=rho, lam=10 ** rng.uniform(-9.0, 0.0, n))


def test_stiff_tethers_against_50_digit_reference():
    """Below a strain of ~1e-12 the textbook form lost the slow mode (a real pair where
    the truth is a complex one); every eigenvalue must match a 50-digit computation to
    1e-11 of the largest modulus, and the slow pair to 1e-9 of its own modulus."""
    p = _stiff_params(np.random.default_rng(21), 150)
    example = tj.Params(1.68e-4, 2.0e9, 9.7e-10, 1.73e4, 1.57e-5, 1.97e-7, 33.1)
    p = tj.Params(*(np.append(np.asarray(getattr(p, f)), getattr(example, f)) for f in tj.FIELDS))
    assert np.asarray(tj.equilibrium(p).valid).all()
    ours = np.asarray(tj.eigenvalues(p))
    ref = _mp_eigenvalues(p)
    rel = _match_error(ours, ref) / np.abs(ref).max(axis=1)
    assert rel.max() < 1e-11
    slow = ours[:, 2:]
    d = np.abs(slow[:, :, None] - ref[:, None, :]).min(axis=2)
    assert (d / np.abs(slow)).max() < 1e-9
    # The Note's example of the issue: a complex slow pair -1.3e-10 ± 2.72e-5 j.
    assert abs(ours[-1, 2].imag - 2.72e-5) < 1e-7 and ours[-1, 2].real < 0


@pytest.mark.slow
def test_extreme_inputs_are_finite_or_invalid():
    """EA/m up to 1e200 and λ up to LAM_MAX: valid points have finite growth rates that
    agree with the 50-digit reference, and is_stable does not flip among neighbours;
    beyond the representable range the points are invalid (NaN)."""
    ea = np.geomspace(1e3, 1e280, 60)
    p = tj.Params.paper(ea_m=ea)
    g = np.asarray(tj.growth_rate(p))
    valid = np.asarray(tj.equilibrium(p).valid)
    assert valid.all() and np.isfinite(g).all()
    ref = _mp_eigenvalues(tj.Params.paper(ea_m=ea[:20:4]))
    np.testing.assert_allclose(g[:20:4], ref.real.max(axis=1), rtol=1e-9)
    # Beyond ~1e20 the growth rate is that of the rigid-tether limit (to round-off).
    np.testing.assert_allclose(g[20:], g[20], rtol=1e-12)
    stable = np.asarray(tj.is_stable(p))
    assert stable.all()
    lam = np.geomspace(1e-6, 1e100, 60)
    q = tj.Params.paper(lam=lam)
    g = np.asarray(tj.growth_rate(q))
    assert np.isfinite(g).all()
    ref = _mp_eigenvalues(tj.Params.paper(lam=lam[::7]))
    np.testing.assert_allclose(g[::7], ref.real.max(axis=1), rtol=1e-9)
    beyond = tj.Params.paper(lam=np.array([1e101, 1e306, 1e-4]), ea_m=np.array([20.0, 20.0, 1.7e308]))
    assert not np.asarray(tj.equilibrium(beyond).valid).any()
    assert np.isnan(np.asarray(tj.growth_rate(beyond))).all()
    assert not np.asarray(tj.is_stable(beyond)).any()


_SHARDED_SCRIPT = r"""
import os, sys
os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
import jax, numpy as np
from jax.sharding import AxisType, NamedSharding, PartitionSpec as P
import tetherjax as tj
sys.path.insert(0, sys.argv[1])
from tests.domain import random_params

p = random_params(np.random.default_rng(0), 3 * 4096 + 8)
flat = {f: np.asarray(getattr(p, f)) for f in tj.FIELDS}
kernels = {"growth_rate": tj.growth_rate, "eigenvalues": tj.eigenvalues, "is_stable": tj.is_stable,
           "lambda_crit": tj.lambda_crit, "frequency": lambda q: tj.least_stable_mode(q).frequency,
           "X": lambda q: tj.equilibrium(q).X}
ref = {k: np.asarray(fn(p)) for k, fn in kernels.items()}
layouts = [(AxisType.Auto, (4,), P("a"), None), (AxisType.Auto, (2, 2), P("a", "b"), (2, -1)),
           (AxisType.Explicit, (2,), P("a"), None), (AxisType.Explicit, (2, 2), P("b", None), (4, -1))]
if True:
    for axis_type, shape, spec, reshape in layouts:
        names = ("a", "b")[: len(shape)]
        mesh = jax.make_mesh(shape, names, axis_types=(axis_type,) * len(shape), devices=jax.devices()[: int(np.prod(shape))])
        sh = NamedSharding(mesh, spec)
        q = tj.Params(**{f: jax.device_put(v.reshape(reshape) if reshape else v, sh) for f, v in flat.items()})
        with jax.set_mesh(mesh):
            for k, fn in kernels.items():
                out = np.asarray(fn(q)).reshape(ref[k].shape)
                np.testing.assert_array_equal(out, ref[k])
# Any subset of the fields sharded, the others scalars or plain arrays: the same bits
# as the one-device call with the same values (each device runs the one-device
# program on its block).
mesh = jax.make_mesh((4,), ("a",), devices=jax.devices()[:4])
sh = NamedSharding(mesh, P("a"))
paper = tj.Params.paper()
rng = np.random.default_rng(5)
for trial in range(8):
    sharded = [f for f in tj.FIELDS if rng.random() < 0.5] or ["lam"]
    arrays = [f for f in tj.FIELDS if f not in sharded and rng.random() < 0.5]
    value = lambda f: flat[f] if f in sharded or f in arrays else getattr(paper, f)
    one = tj.Params(**{f: value(f) for f in tj.FIELDS})
    many = tj.Params(**{f: jax.device_put(flat[f], sh) if f in sharded else value(f) for f in tj.FIELDS})
    for k, fn in kernels.items():
        a, b = np.asarray(fn(one)), np.asarray(fn(many))
        assert np.array_equal(a, b, equal_nan=True), (k, sharded, arrays, np.mean(a != b))
print("ok")
"""


@pytest.mark.slow
def test_elementwise_kernels_on_inputs_sharded_over_devices(tmp_path):
    """growth_rate, least_stable_mode, eigenvalues, is_stable, lambda_crit and the
    equilibrium on inputs sharded over 2 and 4 forced host devices, auto and explicit
    meshes, several layouts, and with any subset of the fields sharded (the rest
    scalars or unsharded arrays): the same results as unsharded, bit for bit."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, TETHERJAX_CACHE_DIR="off")
    out = subprocess.run([sys.executable, "-c", _SHARDED_SCRIPT, str(root)], capture_output=True, text=True,
                         env=env, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip().endswith("ok")


@pytest.mark.slow
def test_eigenvalues_into_a_donated_buffer():
    """``out=``: the result is the same, bit for bit, written into the donated array's
    memory (which is then deleted); a wrong or spent ``out`` is refused by name; under
    jit or grad ``out`` is ignored."""
    p = random_params(np.random.default_rng(11), 500)
    ref = np.asarray(tj.eigenvalues(p))
    held = tj.eigenvalues(p)
    for _ in range(3):
        spent = held
        held = tj.eigenvalues(p, out=spent)
        assert spent.is_deleted()
        np.testing.assert_array_equal(np.asarray(held), ref)
    with pytest.raises(ValueError, match="out: the array has been deleted"):
        tj.eigenvalues(p, out=spent)
    for wrong in (jnp.zeros((3, 4), jnp.complex128), jnp.zeros(p.shape + (4,), jnp.float64),
                  np.zeros(p.shape + (4,), np.complex128)):
        with pytest.raises(ValueError, match=r"out: expected a jax.Array complex128\[500, 4\]"):
            tj.eigenvalues(p, out=wrong)
    traced = jax.jit(lambda q, o: tj.eigenvalues(q, out=o))(p, held)
    np.testing.assert_array_equal(np.asarray(traced), ref)
    assert not held.is_deleted()
    grad = jax.grad(lambda lam: jnp.real(tj.eigenvalues(tj.Params.paper(lam=lam, ea_m=20.0),
                                                         out=jnp.zeros((4,), jnp.complex128))[2]))(1.5e-4)
    assert np.isfinite(grad)


@pytest.mark.slow
def test_top_level_two_stage_call_matches_the_guarded_program(monkeypatch):
    """A top-level call runs the main path alone and the guarded program only where an
    element failed (split.two_stage): either way every element gets the guarded
    program's bits — here on points near the domain's edges, and with a zero split
    tolerance, where every element fails and the guard answers."""
    import tetherjax._spectrum.split as split

    p = random_params(np.random.default_rng(21), 700, near_edge=True)
    kernels = [tj.eigenvalues, tj.growth_rate, lambda q: tj.least_stable_mode(q).frequency]
    for kernel in kernels:
        np.testing.assert_array_equal(np.asarray(kernel(p)), np.asarray(jax.jit(kernel)(p)))
    monkeypatch.setattr(split, "SPLIT_TOLERANCE", -1.0)
    jax.clear_caches()
    try:
        q = random_params(np.random.default_rng(22), 333)
        valid = np.asarray(tj.equilibrium(q).valid)
        assert valid.sum() > 300
        for kernel in kernels:
            forced = np.asarray(kernel(q))
            np.testing.assert_array_equal(forced, np.asarray(jax.jit(kernel)(q)))
            assert np.isfinite(forced[valid]).all() and np.isnan(forced[~valid]).all()
        lapack = np.linalg.eigvals(np.asarray(tj.state_matrix(q))[valid])
        ours = np.asarray(tj.eigenvalues(q))[valid]
        assert (_match_error(ours, lapack) / np.abs(lapack).max(axis=1)).max() < 1e-9
    finally:
        monkeypatch.undo()
        jax.clear_caches()
