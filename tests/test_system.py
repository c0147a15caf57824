"""Physical front end: System inputs, the self-consistent subsatellite altitude, the
Note's groups out, bad input, and the critical value of a physical input."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

import tetherjax as tj
from tetherjax._physics.system import EARTH_EQUATORIAL_RADIUS, MU_EARTH

NOTE_EXP = tj.ExponentialAtmosphere.note()


def offset_numpy(rho, sysm):
    """X_s from Eqs. (12), (13), (25) written out independently in numpy."""
    s = sysm.broadcast()
    m, ea, l0, r = (np.asarray(v) for v in (s.mass, s.ea, s.l0, s.radius))
    w, w_e = np.asarray(s.omega), np.asarray(s.omega_earth)
    l_s = l0 * ea / (ea - 3 * m * w**2 * l0)  # T_s/l_s = 3 m ω² with T_s = EA (l_s-l0)/l0
    z_s = -rho * np.asarray(s.cd) * np.asarray(s.area) * r**2 * (1 - w_e / w) ** 2 / (6 * m)
    with np.errstate(invalid="ignore"):  # NaN: no steady state at this density
        return -np.sqrt(l_s**2 - z_s**2)


# --- inputs ----------------------------------------------------------------------------


def test_note_hardware_gives_the_notes_per_mass_groups():
    s = tj.System.note()
    assert math.isclose(s.area, 10.0, rel_tol=1e-14)  # 2 m² + 1.2 mm × 6.667 km
    assert math.isclose(s.ea, 1e4, rel_tol=1e-14)  # E π d²/4 with E = 8.84 GPa
    assert math.isclose(s.ea_m, 20.0, rel_tol=1e-14)
    assert math.isclose(s.cds_m, 2.2 * 10 / 500, rel_tol=1e-14)
    assert math.isclose(s.radius, 6.6e6)
    assert math.isclose(s.orbital_rate, math.sqrt(MU_EARTH / 6.6e6**3), rel_tol=1e-15)
    assert abs(s.orbital_rate - 1.18e-3) < 0.005 * 1.18e-3  # Kepler gives the Note's ω


def test_alternative_inputs_agree():
    a = tj.System(altitude=300e3, mass=100.0, area=3.0, l0=2e4, ea=5e3)
    b = tj.System(radius=EARTH_EQUATORIAL_RADIUS + 300e3, mass=100.0, body_area=1.0,
                  tether_diameter=1e-3, drag_length=2e3, l0=2e4,
                  youngs_modulus=5e3 / (math.pi * 0.25e-6))
    for f in tj.System.fields:
        va, vb = getattr(a, f), getattr(b, f)
        assert (va is None and vb is None) or math.isclose(va, vb, rel_tol=1e-14), f
    c = tj.System(altitude=300e3, mass=100.0, area=3.0, l0=2e4, ea=5e3, omega=1e-3)
    assert c.orbital_rate == 1e-3


@pytest.mark.parametrize("kwargs, match", [
    (dict(mass=-1.0), "mass = -1.0 kg"),
    (dict(area=-2.0), "area = -2.0 m²"),
    (dict(body_area=-1.0), "body_area"),
    (dict(drag_length=-5.0), "drag_length"),
    (dict(tether_diameter=0.0), "tether_diameter = 0.0 m"),
    (dict(youngs_modulus=-1.0), "youngs_modulus"),
    (dict(altitude=-5.0), r"altitude = -5.0 m .* \(0, inf\)"),
    (dict(radius=6e6), "radius = 6000000.0 m"),
    (dict(l0=0.0), "l0"),
    (dict(cd=float("nan")), "cd"),
    (dict(min_altitude=-1.0), "min_altitude"),
])
def test_bad_scalar_inputs_raise_naming_the_input(kwargs, match):
    with pytest.raises(tj.ParameterError, match=match):
        tj.System.note(**kwargs)


def test_conflicting_or_missing_inputs_raise():
    with pytest.raises(tj.ParameterError, match="altitude or radius, not both"):
        tj.System.note(altitude=3e5, radius=7e6)
    with pytest.raises(tj.ParameterError, match="not both"):
        tj.System(altitude=3e5, mass=1.0, area=1.0, body_area=1.0, l0=1e4, ea=1e3)
    with pytest.raises(tj.ParameterError, match="stiffness"):
        tj.System(altitude=3e5, mass=1.0, area=1.0, l0=1e4)
    with pytest.raises(tj.ParameterError, match="orbit"):
        tj.System(mass=1.0, area=1.0, l0=1e4, ea=1e3)
    with pytest.raises(TypeError, match="unknown System input"):
        tj.System.note(diameter=1e-3)


# --- the operating point -----------------------------------------------------------------


def independent_sub_altitude(sysm, atm):
    """Root of h - h_main - X_s(ρ(h)) by scipy's brentq, with X_s from numpy."""
    h_main = float(sysm.altitude)

    def f(h):
        return h - h_main - float(offset_numpy(float(atm.sample(h).density), sysm))

    l_s = float(tj.equilibrium(tj.Params(0.0, float(sysm.ea_m), 0.0, float(sysm.radius),
                                         float(sysm.orbital_rate), float(sysm.omega_earth),
                                         float(sysm.l0))).l)
    lo = h_main - l_s
    while not np.isfinite(f(lo)):  # drag too strong low down: no steady state there
        lo += 0.01 * l_s
    return brentq(f, lo, h_main, xtol=1e-9, rtol=1e-15)


@pytest.mark.parametrize("altitude", [160e3, 221.863e3, 500e3])
def test_fixed_point_residual_is_increasing_with_one_root(altitude):
    """F(h) = h - h_main - X_s(ρ(h)) over the whole bracket [h_main - l_s, h_main] in
    NRLMSIS: strictly increasing where a steady state exists (F' = 1 + λ Z²/|X| ≥ 1), one
    sign change, at the solver's root."""
    sysm = tj.System.note(altitude=altitude)
    atm = tj.MSISAtmosphere.from_preset("moderate")
    l_s = 1e5 * 20.0 / (20.0 - 3 * sysm.orbital_rate**2 * 1e5)
    h = np.linspace(altitude - l_s, altitude, 400)
    f = h - altitude - offset_numpy(np.asarray(atm.sample(h).density), sysm)
    ok = np.isfinite(f)
    assert np.all(np.diff(f[ok]) >= 0.99 * np.diff(h[ok]))
    assert np.count_nonzero(np.diff(np.sign(f[ok])) != 0) == 1
    root = float(tj.operating_point(sysm, atm).sub_altitude)
    k = np.flatnonzero(np.diff(np.sign(f[ok])))[0]
    assert h[ok][k] <= root <= h[ok][k + 1]


def test_system_is_a_pytree():
    sysm = tj.System.note(altitude=np.array([200e3, 300e3]))
    leaves, tree = jax.tree.flatten(sysm)
    again = jax.tree.unflatten(tree, leaves)
    assert isinstance(again, tj.System) and np.allclose(again.radius, sysm.radius)
    doubled = jax.tree.map(lambda v: 2 * v, sysm)
    assert np.allclose(doubled.mass, 1000.0) and doubled.omega is None  # None: Kepler


@pytest.mark.parametrize("altitude", [180e3, 221.863e3, 300e3])
def test_sub_altitude_matches_an_independent_solve(altitude):
    sysm = tj.System.note(altitude=altitude)
    op = tj.operating_point(sysm, NOTE_EXP)
    assert bool(op.valid)
    assert abs(float(op.sub_altitude) - independent_sub_altitude(sysm, NOTE_EXP)) < 1e-6


@pytest.mark.parametrize("atm", [NOTE_EXP, tj.MSISAtmosphere.from_preset("solar-max")],
                         ids=["exponential", "msis"])
def test_operating_point_is_self_consistent(atm):
    """h_s = h_main + X_s(ρ(h_s)), with ρ_s and λ the atmosphere's own at h_s."""
    alts = np.array([160e3, 221.863e3, 350e3, 700e3])
    sysm = tj.System.note(altitude=alts)
    op = tj.operating_point(sysm, atm)
    assert np.asarray(op.valid).all()
    h_s = np.asarray(op.sub_altitude)
    smp = atm.sample(h_s)
    np.testing.assert_allclose(op.density, smp.density, rtol=1e-12)
    np.testing.assert_allclose(op.params.lam, smp.lam, rtol=1e-12)
    np.testing.assert_allclose(op.params.rho_cds_m, np.asarray(smp.density) * 2.2 * 10 / 500,
                               rtol=1e-12)
    residual = h_s - alts - offset_numpy(np.asarray(smp.density), sysm)
    # exponential: f64 root (≤ 1e-8 m); NRLMSIS: float32 altitudes, ≤ 0.1 m × F'.
    tol = 1e-7 if atm is NOTE_EXP else 1.0
    assert np.abs(residual).max() < tol, residual
    np.testing.assert_allclose(op.residual, residual, atol=tol)


def test_the_notes_exponential_atmosphere_reproduces_params_paper():
    """Fed the Note's own atmosphere (ρ_s C_D S/m = 2e-9 at the subsatellite, λ = 1.5e-4)
    and rates, the front end returns Params.paper() and its published growth rate."""
    sysm = tj.System.note(omega=1.18e-3, omega_earth=7e-5)
    paper = tj.Params.paper()
    x_s = float(tj.equilibrium(paper).X)
    atm = tj.ExponentialAtmosphere(2e-9 * 500 / 22, 1 / 1.5e-4, float(sysm.altitude) + x_s)
    p = tj.params_from_system(sysm, atm)
    for f in tj.FIELDS:
        assert math.isclose(getattr(p, f), getattr(paper, f), rel_tol=1e-9), f
    assert math.isclose(float(tj.growth_rate(p)), 4.1495e-5, rel_tol=1e-4)


def test_notes_hardware_in_nrlmsis_is_of_the_notes_order():
    """At the Note's 115 km, NRLMSIS solar maximum gives ρ_s C_D S/m ≈ 2e-9 and
    λ ≈ 1.5e-4 (the Note's values) to 10 %; at its R = 6.6e6 m (the subsatellite then
    hangs at ~120 km) every activity level is within a factor 3 and unstable."""
    sub = tj.MSISAtmosphere.from_preset("solar-max").sample(115e3)
    assert abs(float(sub.density) * 0.044 / 2e-9 - 1) < 0.1
    assert abs(float(sub.lam) / 1.5e-4 - 1) < 0.1
    for preset in tj.SOLAR_ACTIVITY:
        p = tj.params_from_system(tj.System.note(), tj.MSISAtmosphere.from_preset(preset))
        assert 2e-9 / 3 < p.rho_cds_m < 3 * 2e-9
        assert 1.5e-4 / 3 < p.lam < 3 * 1.5e-4
        assert not bool(tj.is_stable(p))


def test_gradients_by_the_implicit_function_theorem_match_finite_differences():
    def sub_alt(alt, ea, mass):
        return tj.operating_point(tj.System.note(altitude=alt, ea=ea, mass=mass),
                                  NOTE_EXP).sub_altitude

    def crit(alt, ea, mass):
        p = tj.operating_point(tj.System.note(altitude=alt, ea=ea, mass=mass), NOTE_EXP).params
        return tj.lambda_crit(p)

    x = (jnp.float64(215e3), jnp.float64(1e4), jnp.float64(500.0))
    steps = (1.0, 1e-2, 1e-4)
    for fun in (sub_alt, crit):
        grads = jax.grad(fun, argnums=(0, 1, 2))(*x)
        for i, (g, d) in enumerate(zip(grads, steps)):
            up = list(x)
            dn = list(x)
            up[i] = up[i] + d
            dn[i] = dn[i] - d
            fd = (fun(*up) - fun(*dn)) / (2 * d)
            assert np.isclose(g, fd, rtol=1e-5), (fun.__name__, i, g, fd)


def test_batched_equals_loop_and_vmap():
    alts = np.array([170e3, 230e3, 400e3])
    masses = np.array([200.0, 500.0, 900.0])
    for atm in (NOTE_EXP, tj.MSISAtmosphere()):
        op = tj.operating_point(tj.System.note(altitude=alts, mass=masses), atm)
        for i in range(3):
            one = tj.params_from_system(tj.System.note(altitude=float(alts[i]),
                                                       mass=float(masses[i])), atm)
            for f in tj.FIELDS:
                assert np.isclose(np.asarray(getattr(op.params, f))[i], getattr(one, f),
                                  rtol=1e-12), f
    vm = jax.vmap(lambda a: tj.operating_point(tj.System.note(altitude=a), NOTE_EXP).params.lam)
    op = tj.operating_point(tj.System.note(altitude=alts), NOTE_EXP)
    np.testing.assert_array_equal(vm(jnp.asarray(alts)), op.params.lam)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_random_hardware_exponential(seed):
    """Over random hardware and atmospheres: valid points satisfy the fixed point and sit
    between h_main - l_s and h_main; failed points are NaN with a non-OK status."""
    rng = np.random.default_rng(seed)
    n = 16
    sysm = tj.System(altitude=rng.uniform(120e3, 800e3, n), mass=10 ** rng.uniform(1, 3.5, n),
                     cd=rng.uniform(1.5, 3.0, n), area=10 ** rng.uniform(-1, 1.5, n),
                     l0=10 ** rng.uniform(3.5, 5.2, n), ea=10 ** rng.uniform(2, 6, n))
    atm = tj.ExponentialAtmosphere(10 ** rng.uniform(-9, -6, n), rng.uniform(5e3, 6e4, n),
                                   rng.uniform(90e3, 130e3, n))
    op = tj.operating_point(sysm, atm)
    ok = np.asarray(op.valid)
    status = np.asarray(op.status)
    assert np.array_equal(ok, status == 0)
    assert np.isnan(np.asarray(op.sub_altitude)[~ok]).all()
    h_s = np.asarray(op.sub_altitude)[ok]
    h_main = np.asarray(sysm.altitude)[ok]
    rho = np.asarray(atm.sample(np.asarray(op.sub_altitude)).density)[ok]
    x = offset_numpy(rho, jax.tree.map(lambda v: np.asarray(v)[ok], sysm.broadcast()))
    assert np.all(np.abs(h_s - h_main - x) < 1e-6 * np.maximum(1.0, np.abs(x)))
    assert np.all((h_s < h_main) & (h_s >= 80e3))


# --- bad input and failures ---------------------------------------------------------------


def test_batched_bad_input_gives_nan_and_status():
    sysm = tj.System.note(altitude=np.array([220e3, 220e3, 220e3, 1200e3, 100e3, 220e3]),
                          mass=np.array([500.0, -1.0, np.nan, 500.0, 500.0, 500.0]),
                          min_altitude=np.array([80e3, 80e3, 80e3, 80e3, 80e3, 130e3]))
    op = tj.operating_point(sysm, tj.MSISAtmosphere())
    S = tj.Status
    assert np.asarray(op.status).tolist() == [S.OK, S.BAD_INPUT, S.BAD_INPUT,
                                              S.ABOVE_ATMOSPHERE, S.NO_STEADY_STATE,
                                              S.BELOW_MIN_ALTITUDE]
    assert np.isnan(np.asarray(op.params.lam)[1:]).all()
    assert np.isfinite(np.asarray(op.params.lam)[0])


@pytest.mark.parametrize("kwargs, atm, match", [
    (dict(altitude=220e3, min_altitude=130e3), "msis", r"hang at 11\d\.\d km .* below min_altitude"),
    (dict(altitude=100e3), "msis", "drag is too strong"),
    (dict(ea=150.0), "msis", "ea_m = 0.3 N/kg is outside the allowed range"),
    (dict(altitude=1200e3), "msis", "above 1000 km"),
    (dict(altitude=50e3, l0=2e5, min_altitude=0.0), "thin", "below 0 km"),
])
def test_scalar_front_end_explains_failures(kwargs, atm, match):
    atmosphere = {"msis": tj.MSISAtmosphere(),
                  "thin": tj.ExponentialAtmosphere(1e-30, 7e3, 0.0)}[atm]
    with pytest.raises(tj.ParameterError, match=match):
        tj.params_from_system(tj.System.note(**kwargs), atmosphere)
    with pytest.raises(tj.ParameterError, match=match):
        tj.System.note(**kwargs).to_params(atmosphere)


def test_scalar_front_end_returns_validated_python_floats():
    p = tj.System.note().to_params(tj.MSISAtmosphere())
    assert all(isinstance(getattr(p, f), float) for f in tj.FIELDS)
    assert 1.2e-4 < p.lam < 1.4e-4 and 8e-10 < p.rho_cds_m < 1e-9


# --- the critical value of an input ------------------------------------------------------


@pytest.mark.parametrize("atm", [NOTE_EXP, tj.MSISAtmosphere.from_preset("solar-max")],
                         ids=["exponential", "msis"])
def test_critical_stiffness_is_on_the_boundary(atm):
    alts = np.array([200e3, 300e3, 450e3])
    crit = tj.critical_input(lambda ea: tj.System.note(altitude=alts, ea=ea), atm, 1e3, 1e8)
    assert np.asarray(crit.found).all() and np.asarray(crit.stable_above).all()
    ea = np.asarray(crit.value)
    for factor, stable in ((1 + 1e-4, True), (1 - 1e-4, False)):
        op = tj.operating_point(tj.System.note(altitude=alts, ea=ea * factor), atm)
        assert (np.asarray(tj.is_stable(op.params)) == stable).all()
    # λ = λ* there, with λ and λ* both re-evaluated at the re-solved operating point.
    p = tj.operating_point(tj.System.note(altitude=alts, ea=ea), atm).params
    np.testing.assert_allclose(tj.lambda_crit(p), p.lam, rtol=1e-4)


def test_critical_input_without_a_boundary_is_nan():
    crit = tj.critical_input(lambda ea: tj.System.note(ea=ea), NOTE_EXP, 1e6, 1e8)
    assert not bool(crit.found) and np.isnan(crit.value)
    with pytest.raises(tj.ParameterError, match="bracket"):
        tj.critical_input(lambda ea: tj.System.note(ea=ea), NOTE_EXP, 1e4, 1e3)
