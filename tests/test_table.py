"""The tabulated NRLMSIS (pure JAX) against direct pymsis, and gradients through the
physical chain against finite differences of the host (pymsis) path.

References.  ρ: direct pymsis calls (at altitudes float32 represents exactly, so that
pymsis's own rounding of the altitude is not counted).  λ: a degree-6 least-squares fit
of ln ρ to 1025 direct samples over ±H/8 -- the local slope of the model itself, which
pymsis's single-precision noise (σ ≈ 1.5e-6 in ln ρ) cannot reach.
"""

import numpy as np
import pytest

import jax
import jax.numpy as jnp

import tetherjax as tj
from tetherjax._physics.atmosphere import _grid, _MSIS_FIELDS
from tetherjax._physics.table import _hermite


@pytest.fixture(autouse=True)
def private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("TETHERJAX_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "cache"))


def direct_log_density(atm, km):
    fields = {f: np.full(km.size, float(getattr(atm, f))) for f in _MSIS_FIELDS}
    return atm._log_density(km, fields)


def reference_lam(atm, h):
    lam0 = float(atm.sample(np.array([h])).lam[0])
    w = 1.0 / lam0 / 8.0
    km = _grid((h + np.linspace(-w, w, 1025)) / 1e3)
    coef = np.polynomial.polynomial.polyfit((km * 1e3 - h) / w, direct_log_density(atm, km), 6)
    return -coef[1] / w


CASES = [("solar-min", False), ("solar-max", False), ("moderate", True)]


@pytest.mark.slow
@pytest.mark.parametrize("preset, average", CASES)
def test_table_accuracy_against_direct_pymsis(preset, average):
    atm = tj.MSISAtmosphere.from_preset(preset, orbit_average=average)
    table = atm.tabulate()
    rng = np.random.default_rng(7)
    km = _grid(rng.uniform(90.0, 900.0, 400 if average else 3000))
    rho = np.exp(direct_log_density(atm, km))
    s = jax.jit(table.sample)(km * 1e3)
    assert bool(np.all(s.valid))
    err_rho = np.abs(np.asarray(s.density) / rho - 1.0)
    assert err_rho.max() <= 1e-5, err_rho.max()
    heights = np.concatenate([rng.uniform(90e3, 130e3, 8), rng.uniform(130e3, 900e3, 8)])
    if average:
        heights = heights[::4]
    err_lam = [float(table.sample(h).lam) / reference_lam(atm, h) - 1.0 for h in heights]
    assert np.max(np.abs(err_lam)) <= 1e-4, err_lam


@pytest.mark.slow
def test_table_is_traceable_and_its_lambda_is_its_own_gradient():
    table = tj.MSISAtmosphere.from_preset("moderate").tabulate()
    h = jnp.linspace(100e3, 800e3, 7)
    dlnrho = jax.vmap(jax.grad(lambda x: jnp.log(table.sample(x).density)))(h)
    np.testing.assert_allclose(-dlnrho, table.sample(h).lam, rtol=1e-12)
    # outside the table: NaN and invalid, never a finite wrong number
    out = table.sample(jnp.array([10e3, 2e6, jnp.nan]))
    assert not np.any(out.valid) and np.all(np.isnan(out.density))


def test_hermite_kernel_is_interpax_cubic_hermite():
    import interpax

    rng = np.random.default_rng(3)
    x = np.sort(rng.uniform(0, 10, 30))
    f = rng.normal(size=30)
    fx = rng.normal(size=30)
    q = rng.uniform(x[0], x[-1], 50)
    value, slope = _hermite(jnp.asarray(q), jnp.asarray(x), jnp.asarray(f)[:, None],
                            jnp.asarray(fx)[:, None])
    # interpax relies on implicit rank and dtype promotion
    with jax.numpy_rank_promotion("allow"), jax.numpy_dtype_promotion("standard"):
        ref = interpax.interp1d(jnp.asarray(q), jnp.asarray(x), jnp.asarray(f), method="cubic",
                                fx=jnp.asarray(fx))
        dref = interpax.interp1d(jnp.asarray(q), jnp.asarray(x), jnp.asarray(f),
                                 method="cubic", fx=jnp.asarray(fx), derivative=1)
    np.testing.assert_allclose(value[:, 0], ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(slope[:, 0], dref, rtol=1e-10, atol=1e-12)


def test_cache_is_keyed_and_reused(tmp_path, monkeypatch):
    monkeypatch.setenv("TETHERJAX_CACHE_DIR", str(tmp_path))
    a = tj.MSISAtmosphere.from_preset("solar-min").tabulate(altitude_range=(100e3, 300e3))
    files = sorted((tmp_path / "atmosphere").glob("*.npz"))
    assert len(files) == 1
    b = tj.MSISAtmosphere.from_preset("solar-min").tabulate(altitude_range=(100e3, 300e3))
    np.testing.assert_array_equal(a.log_density, b.log_density)
    tj.MSISAtmosphere.from_preset("solar-max").tabulate(altitude_range=(100e3, 300e3))
    assert len(list((tmp_path / "atmosphere").glob("*.npz"))) == 2
    assert not list((tmp_path / "atmosphere").glob(".*tmp*"))


def test_activity_levels_interpolate_smoothly():
    atm = tj.MSISAtmosphere(ap=15.0)
    levels = np.linspace(60.0, 260.0, 11)
    table = atm.tabulate(f107=levels, altitude_range=(100e3, 600e3))
    for f in (87.0, 163.0):
        host = tj.MSISAtmosphere(f107=f, f107a=f, ap=15.0).sample(np.array([150e3, 400e3]))
        s = table.replace(f107=f).sample(jnp.array([150e3, 400e3]))
        np.testing.assert_allclose(s.density, host.density, rtol=2e-3)
        np.testing.assert_allclose(s.lam, host.lam, rtol=2e-3)


# --------------------------------------------------------------------------- gradients


ALT = 300e3


def host_point(altitude=ALT, mass=500.0, diameter=1.2e-3, modulus=None, f107=140.0):
    modulus = tj._physics.system.NOTE_HARDWARE["youngs_modulus"] if modulus is None else modulus
    s = tj.System.note(altitude=altitude, mass=mass, tether_diameter=diameter,
                       youngs_modulus=modulus)
    return tj.operating_point(s, tj.MSISAtmosphere(f107=f107, f107a=f107, ap=15.0)).params


@pytest.fixture(scope="module")
def level_table():
    import os
    import tempfile

    os.environ.setdefault("TETHERJAX_CACHE_DIR", tempfile.mkdtemp())
    return tj.MSISAtmosphere(ap=15.0).tabulate(f107=np.linspace(80.0, 200.0, 13),
                                              altitude_range=(100e3, 500e3))


@pytest.mark.slow
def test_gradients_of_margin_and_growth_match_host_finite_differences(level_table):
    modulus = tj._physics.system.NOTE_HARDWARE["youngs_modulus"]
    x0 = jnp.array([ALT, 500.0, 1.2e-3, modulus, 140.0])

    def point(x):
        s = tj.System.note(altitude=x[0], mass=x[1], tether_diameter=x[2], youngs_modulus=x[3])
        return tj.operating_point(s, level_table.replace(f107=x[4])).params

    def outputs(x):
        p = point(x)
        return jnp.stack([tj.lambda_crit(p) / p.lam, tj.growth_rate(p)])

    jac = np.asarray(jax.jit(jax.jacfwd(outputs))(x0))
    steps = [2e3, 10.0, 0.05e-3, 0.05 * modulus, 10.0]
    for k, step in enumerate(steps):
        kw_p = dict(altitude=ALT, mass=500.0, diameter=1.2e-3, modulus=modulus, f107=140.0)
        names = ["altitude", "mass", "diameter", "modulus", "f107"]
        up = dict(kw_p, **{names[k]: kw_p[names[k]] + step})
        dn = dict(kw_p, **{names[k]: kw_p[names[k]] - step})
        pu, pd = host_point(**up), host_point(**dn)
        fd = np.array([(float(tj.lambda_crit(pu) / pu.lam) - float(tj.lambda_crit(pd) / pd.lam)),
                       float(tj.growth_rate(pu)) - float(tj.growth_rate(pd))]) / (2 * step)
        np.testing.assert_allclose(jac[:, k], fd, rtol=2e-2, err_msg=names[k])


@pytest.mark.slow
def test_gradients_of_critical_inputs_match_host_finite_differences(level_table):
    def crit_ea(x):
        return tj.critical_value(
            lambda ea: tj.System.note(altitude=x[0], mass=x[1], ea=ea),
            level_table.replace(f107=x[2]), 1e3, 1e7).value

    x0 = jnp.array([ALT, 500.0, 140.0])
    grad = np.asarray(jax.jit(jax.grad(crit_ea))(x0))
    value = float(crit_ea(x0))
    for k, step in ((0, 2e3), (2, 10.0)):  # altitude and F10.7 (mass: see above)
        vals = []
        for sign in (1, -1):
            x = [ALT, 500.0, 140.0]
            x[k] += sign * step
            atm = tj.MSISAtmosphere(f107=x[2], f107a=x[2], ap=15.0)
            c = tj.critical_input(lambda ea: tj.System.note(altitude=x[0], mass=x[1], ea=ea),
                                  atm, 3e3, 3e4, rtol=1e-7)
            vals.append(float(c.value))
        fd = (vals[0] - vals[1]) / (2 * step)
        np.testing.assert_allclose(grad[k], fd, rtol=2e-2)
    host = tj.critical_input(lambda ea: tj.System.note(altitude=ALT, mass=500.0, ea=ea),
                             tj.MSISAtmosphere(f107=140.0, f107a=140.0, ap=15.0), 3e3, 3e4,
                             rtol=1e-8)
    assert abs(value / float(host.value) - 1) < 1e-3


@pytest.mark.slow
def test_critical_diameter_gradient_is_the_implicit_one(level_table):
    """d(critical tether diameter)/d(altitude, mass, modulus, F10.7) by the implicit
    function theorem equals central differences of the same (tabulated) solve."""
    modulus = tj._physics.system.NOTE_HARDWARE["youngs_modulus"]

    def crit_d(x):
        return tj.critical_value(
            lambda d: tj.System.note(altitude=x[0], mass=x[1], tether_diameter=d,
                                     youngs_modulus=x[2]),
            level_table.replace(f107=x[3]), 2e-4, 2e-2).value

    x0 = jnp.array([ALT, 500.0, modulus, 140.0])
    steps = jnp.array([250.0, 5.0, 0.01 * modulus, 5.0])  # (1 km: 0.35 % truncation)
    f = jax.jit(jax.vmap(crit_d))
    grad = np.asarray(jax.jit(jax.grad(crit_d))(x0))
    shifts = jnp.concatenate([jnp.diag(steps), -jnp.diag(steps)])
    vals = np.asarray(f(x0[None, :] + shifts))
    fd = (vals[:4] - vals[4:]) / (2 * np.asarray(steps))
    np.testing.assert_allclose(grad, fd, rtol=2e-3)
    assert np.all(grad != 0)
