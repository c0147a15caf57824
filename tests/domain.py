"""Random parameter points over the whole valid domain, for property tests.

Fields are drawn log-uniformly over wide ranges, with EA/m and ρ_s C_D S/m placed
relative to the edges of the equilibrium domain (EA/m > 3 ω² l0, |Z_s| < l_s) so that
the edges are sampled too.
"""

import numpy as np

import tetherjax as tj

MU = 3.986004418e14


def random_params(rng: np.random.Generator, n: int, near_edge: bool = False) -> tj.Params:
    radius = rng.uniform(6.5e6, 7.5e6, n)
    omega = np.sqrt(MU / radius**3) * rng.uniform(0.9, 1.1, n)
    omega_earth = rng.uniform(0.0, 1e-4, n)
    l0 = 10 ** rng.uniform(3.0, 5.5, n)
    load = 3 * omega**2 * l0
    ea_m = load * (1 + 10 ** rng.uniform(-4.0 if near_edge else -2.0, 5.0, n))
    l_s = l0 * ea_m / (ea_m - load)
    rho_max = 6 * l_s / (radius**2 * (1 - omega_earth / omega) ** 2)
    if near_edge:
        rho = rho_max * (1 - 10 ** rng.uniform(-6.0, -1.0, n))
    else:
        rho = rho_max * 10 ** rng.uniform(-8.0, -1e-6, n)
    lam = 10 ** rng.uniform(-7.0, -2.0, n)
    return tj.Params(lam, ea_m, rho, radius, omega, omega_earth, l0)


def note_groups(rng: np.random.Generator, n: int) -> tj.Params:
    """The three swept groups around the Note's values, other fields the Note's."""
    lam = 10 ** rng.uniform(-7.0, -2.5, n)
    ea_m = 10 ** rng.uniform(np.log10(0.45), 4.0, n)
    rho = 10 ** rng.uniform(-12.0, -8.0, n)
    return tj.Params.paper(lam=lam, ea_m=ea_m, rho_cds_m=rho)


def extreme_params(rng: np.random.Generator, n: int) -> tj.Params:
    """The whole valid domain of the Note's groups, edges and extremes included: EA/m
    from 1 + 1e-15 times the load 3 ω² l0 up to 1.7e308 N/kg, ρ_s C_D S/m from 1e-290
    of its largest value up to it (and 0), λ from 1e-300 up to LAM_MAX (and 0), all
    log-uniform; orbit fields and l0 physical (1 mm to 300 km), Ω of either sign.
    (Values stay normal numbers: XLA's CPU backend flushes subnormals to zero.)"""
    u = lambda a, b: 10 ** rng.uniform(a, b, n)  # noqa: E731
    radius = rng.uniform(6.5e6, 7.5e6, n)
    omega = np.sqrt(MU / radius**3) * rng.uniform(0.9, 1.1, n)
    omega_earth = rng.uniform(-1e-4, 1e-4, n)
    l0 = u(-3.0, 5.5)
    load = 3 * omega**2 * l0
    with np.errstate(over="ignore"):
        ea_m = np.minimum(load * (1 + u(-15.0, 310.0)), 1.7e308)
    l_s = l0 * (1 + load / (ea_m - load))
    rho_max = 6 * l_s / (radius**2 * (1 - omega_earth / omega) ** 2)
    rho = rho_max * np.minimum(u(-290.0, 0.0), 1 - 1e-12)
    rho = np.where(rng.uniform(0, 1, n) < 0.05, 0.0, rho)
    lam = np.where(rng.uniform(0, 1, n) < 0.05, 0.0, u(-300.0, 100.0))
    return tj.Params(lam, ea_m, rho, radius, omega, omega_earth, l0)
