"""Nonlinear simulation (_simulate.py): the integrator against independent references
(scipy's DOP853 on the full state, the matrix exponential of the linear system), the
growth rate it measures against the linear theory (the Note's cases and random points),
gradients against finite differences, the slack-tether event, bad input, the pictures
and the command line.

Compilation dominates the cost, so every run shares one of a few compiled kernels:
scalar runs use ``NP`` output points, the batch uses ``NP`` too (a different shape, one
more compile), and the gradient one more.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

import tetherjax as tj
from tetherjax._simulate import nonlinear as sim
from tetherjax._cli.main import main

NP = 2001  # output points of every run here (one compiled kernel per batch shape)
ORBIT = 2 * math.pi / 1.18e-3  # s


def paper(**kw) -> tj.Params:
    return tj.Params.paper(**kw)


def run(p, y0, t_final, **kw):
    return sim.simulate(p, y0, t_final, num_points=NP, **kw)


@pytest.fixture(scope="module")
def unstable_long():
    """The Note's unstable case from a 1-m swing on its least stable mode, to slack."""
    p = paper()
    return p, run(p, tj.initial_from_mode(p), 60 * ORBIT)


# ----------------------------------------------------------------- initial states


def test_initial_from_mode_has_requested_semi_major_axis():
    p = paper()
    vals, vecs = np.linalg.eig(np.asarray(tj.state_matrix(p)))
    j = int(np.argmax(vals.real))
    y0 = np.asarray(tj.initial_from_mode(p, "least_stable", 3.0))
    dy0 = y0 - np.array([float(tj.equilibrium(p).X), float(tj.equilibrium(p).Z), 0, 0])
    # Independent: the ellipse traced by Re(e^{iφ} v) from LAPACK's eigenvector, sampled.
    phases = np.linspace(0, 2 * np.pi, 20001)
    path = np.real(np.exp(1j * phases)[:, None] * vecs[:2, j][None, :])
    semi_major = np.max(np.hypot(path[:, 0], path[:, 1]))
    # dy0 lies on the mode: it is Re(c v) for some c, and its length is the semi-major axis.
    c = np.linalg.lstsq(np.stack([vecs[:, j], np.conj(vecs[:, j])], 1), dy0, rcond=None)[0]
    assert np.allclose(c[0] * vecs[:, j] + c[1] * np.conj(vecs[:, j]), dy0, rtol=1e-9)
    assert abs(np.hypot(dy0[0], dy0[1]) - 3.0) < 1e-9
    assert abs(2 * abs(c[0]) * semi_major - 3.0) < 1e-6
    amp = tj.mode_amplitude(p, jnp.asarray(dy0)[None])
    assert abs(float(amp[0]) - 3.0) < 1e-9


def test_initial_helpers_reject_bad_mode():
    with pytest.raises(ValueError, match="mode"):
        tj.initial_from_mode(paper(), "sideways")
    with pytest.raises(ValueError, match="mode"):
        tj.initial_from_mode(paper(), 7)


def test_linear_response_matches_matrix_exponential():
    p = paper(lam=2e-5)
    dy0 = np.array([0.3, -1.0, 1e-3, 2e-4])
    ts = np.array([0.0, 1234.5, 5e4])
    got = np.asarray(tj.linear_response(p, jnp.asarray(dy0), jnp.asarray(ts)))
    a = np.asarray(tj.state_matrix(p))
    want = np.stack([scipy.linalg.expm(a * t) @ dy0 for t in ts])
    assert np.allclose(got, want, rtol=1e-9, atol=1e-11)


# -------------------------------------------------- the integrator against references


def test_small_swing_follows_linear_theory():
    """At 1 mm the nonlinear terms are ~1e-8 of the linear ones: the nonlinear run must
    reproduce exp(A t) dy0 (scipy's expm) over two orbits, fast mode excited too."""
    p = paper()
    dy0 = np.array([1e-3, -5e-4, 2e-6, -1e-6])
    sol = run(p, tj.initial_from_offset(p, jnp.asarray(dy0)), 2 * ORBIT, rtol=1e-11)
    assert bool(sol.successful) and not bool(sol.slack)
    a = np.asarray(tj.state_matrix(p))
    ts = np.asarray(sol.ts)[::200]
    want = np.stack([scipy.linalg.expm(a * t) @ dy0 for t in ts])
    got = np.asarray(sol.deviation)[::200]
    scale = np.max(np.abs(want[:, :2]))
    assert np.max(np.abs(got[:, :2] - want[:, :2])) < 1e-6 * scale


def test_matches_scipy_dop853_on_the_full_state():
    """An independent integrator on the undeviated state (X, Z, Ẋ, Ż) with the same
    vector field: the deviation form and scaled units must not change the answer."""
    p = paper()
    y0 = np.asarray(tj.initial_from_mode(p, "least_stable", 200.0))
    t_final = 1.5 * ORBIT
    sol = run(p, jnp.asarray(y0), t_final, rtol=1e-11)
    f = jax.jit(lambda y: tj.vector_field(0.0, y, p))
    ref = scipy.integrate.solve_ivp(
        lambda t, y: np.asarray(f(jnp.asarray(y))), (0.0, t_final), y0, method="DOP853",
        rtol=1e-13, atol=1e-9, t_eval=np.asarray(sol.ts)[::100],
    )
    got = np.asarray(sol.states)[::100]
    err = np.max(np.abs(got[:, :2] - ref.y.T[:, :2]))
    assert err < 1e-4  # m, on a 200-m swing about a 1e5-m state
    assert np.allclose(got[:, 2:], ref.y.T[:, 2:], atol=1e-7)
    assert int(sol.num_steps) > 0 and 0 <= int(sol.num_rejected_steps) < int(sol.num_steps)


def test_jacobi_integral_conserved_without_drag():
    """ρ_s C_D S/m = 0: Eqs. (1)-(5) conserve E = ½v² - (3/2)ω²X² + ½(EA/m)(l-l0)²/l0."""
    p = paper(rho_cds_m=0.0)
    sol = run(p, tj.initial_from_offset(p, jnp.asarray([300.0, -800.0, 0.05, -0.02])),
              3 * ORBIT, rtol=1e-10)
    energy = np.asarray(tj.jacobi_change(p, sol.deviation[None]))[0]
    assert energy[0] > 0
    assert np.max(np.abs(energy - energy[0])) < 1e-7 * energy[0]
    # The cancellation-free ΔE agrees with E(y) - E(y_s) computed directly.
    eq = tj.equilibrium(p)
    big = np.array([[3000.0, -2000.0, 0.5, -0.3]])

    def e_direct(y):
        x, z, xd, zd = y
        length = math.hypot(x, z)
        return (0.5 * (xd**2 + zd**2) - 1.5 * p.omega**2 * x**2
                + 0.5 * p.ea_m * (length - p.l0) ** 2 / p.l0)

    ys = np.array([float(eq.X), float(eq.Z), 0.0, 0.0])
    want = e_direct(ys + big[0]) - e_direct(ys)
    got = float(tj.jacobi_change(p, jnp.asarray(big)[None])[0, 0])
    assert abs(got - want) < 1e-9 * abs(want)


def test_tighter_tolerance_rerun_agrees():
    p = paper()
    y0 = tj.initial_from_mode(p)
    loose = run(p, y0, 10 * ORBIT, rtol=1e-8)
    tight = run(p, y0, 10 * ORBIT, rtol=1e-11)
    check = float(tj.tolerance_check(loose, tight))
    assert 0 < check < 1e-5
    assert int(tight.num_steps) > int(loose.num_steps)


# ------------------------------------------------------------- growth rates


@pytest.fixture(scope="module")
def batch():
    """The Note's three cases, two bad points (EA/m too weak to hold the load; λ NaN) and
    ten random points (λ, EA/m, ρ_s C_D S/m, l0 drawn around the Note's values) whose
    least stable mode is clearly unstable or clearly damped, |Re s| > 5e-7 1/s."""
    rng = np.random.default_rng(20240611)
    pool = 60
    cand = tj.Params.paper(
        lam=rng.uniform(0.0, 3e-4, pool),
        ea_m=rng.uniform(8.0, 60.0, pool),
        rho_cds_m=rng.uniform(0.5e-9, 5e-9, pool),
        l0=rng.uniform(5e4, 1.5e5, pool),
    )
    a = np.asarray(jax.jit(tj.state_matrix)(cand))
    rate = np.max(np.linalg.eigvals(a).real, axis=-1)  # LAPACK, independent of the kernel
    pick = np.flatnonzero(np.abs(rate) > 5e-7)[:10]
    assert pick.size == 10
    cols = {
        "lam": [1.5e-4, 2e-5, 1.5e-4, 1.5e-4, np.nan],
        "ea_m": [20.0, 20.0, 20.0, 0.1, 20.0],
        "rho_cds_m": [2e-9, 2e-9, 4e-9, 2e-9, 2e-9],
        "l0": [1e5] * 5,
    }
    fields = {k: jnp.asarray(np.concatenate([v, np.asarray(getattr(cand, k))[pick]]))
              for k, v in cols.items()}
    p = tj.Params.paper(**fields)
    return p, tj.compare_growth_rates(p, num_points=NP)


@pytest.mark.slow
def test_note_cases_growth_rate_nonlinear_vs_linear(batch):
    _, c = batch
    linear, nonlinear, rel = (np.asarray(x) for x in c[:3])
    # Table 1 of the Note: 4.15e-5 (unstable), -6.42e-7 (stable, slowly damped), 8.61e-5.
    assert np.allclose(linear[:3], [4.1495e-5, -6.415e-7, 8.6063e-5], rtol=1e-3)
    assert np.all(np.asarray(c.valid)[:3])
    assert np.all(np.abs(rel[:3]) < 0.02)
    assert np.all(np.abs(rel[:3]) < 1e-4)  # what the method actually achieves
    assert nonlinear[1] < 0 < nonlinear[0]


@pytest.mark.slow
def test_random_points_growth_rate_nonlinear_vs_linear(batch):
    _, c = batch
    rel = np.asarray(c.relative_difference)[5:]
    assert np.all(np.asarray(c.valid)[5:])
    assert np.all(np.abs(rel) < 0.02)
    assert np.all(np.abs(rel) < 1e-4)
    signs = np.sign(np.asarray(c.linear)[5:])
    assert np.all(np.sign(np.asarray(c.nonlinear)[5:]) == signs)
    assert set(signs) == {-1.0, 1.0}  # both damped and growing points are covered


def test_bad_points_are_flagged_without_sinking_the_batch(batch):
    p, c = batch
    assert not np.any(np.asarray(c.valid)[3:5])
    assert np.all(np.isnan(np.asarray(c.nonlinear)[3:5]))
    y0 = tj.initial_from_mode(p, "least_stable", 0.1)
    assert np.all(np.isnan(np.asarray(y0)[3:5])) and np.all(np.isfinite(np.asarray(y0)[:3]))
    sol = sim.simulate(p, y0, c.t_final, num_points=NP, rtol=1e-10)
    valid = np.asarray(sol.valid)
    assert list(valid[:5]) == [True, True, True, False, False] and np.all(valid[5:])
    assert np.all(np.isnan(np.asarray(sol.states)[3:5]))
    assert np.all(np.isfinite(np.asarray(sol.states)[valid]))
    assert not np.any(np.asarray(sol.successful)[3:5])


def test_batch_equals_loop(batch):
    p, c = batch
    t_final = np.asarray(c.t_final)
    y0 = tj.initial_from_mode(p, "least_stable", 0.1)
    sol = sim.simulate(p, y0, c.t_final, num_points=NP, rtol=1e-10)
    pb = p.broadcast()
    for i in (0, 7):
        pi = tj.Params(**{f: float(getattr(pb, f)[i]) for f in tj.FIELDS})
        one = run(pi, y0[i], float(t_final[i]), rtol=1e-10)
        # Batched and single compilations round differently, and the adaptive steps
        # follow the rounding: agreement to integration accuracy, not bit for bit.
        got, want = np.asarray(one.deviation), np.asarray(sol.deviation)[i]
        scale = np.max(np.abs(want), axis=0)
        assert np.max(np.abs(got - want) / scale) < 1e-7


def test_peaks_method_agrees_on_note_unstable_case():
    p = paper()
    sol = run(p, tj.initial_from_mode(p), 10 * ORBIT, rtol=1e-10)
    linear = 4.149490563590e-5  # tj.growth_rate(p), checked against LAPACK in test_spectrum
    assert abs(np.max(np.linalg.eigvals(np.asarray(tj.state_matrix(p))).real) / linear - 1) < 1e-9
    for method in ("mode", "peaks"):
        fit = tj.measure_growth_rate(sol, p, method=method)
        assert bool(fit.valid)
        assert abs(float(fit.rate) / linear - 1) < 1e-3, method
    assert int(tj.measure_growth_rate(sol, p, method="peaks").count) > 20


def test_fit_log_linear_recovers_exponential():
    t = jnp.linspace(0.0, 1e4, 50)
    fit = sim.fit_log_linear(t, 2.0 * jnp.exp(3e-5 * t))
    assert abs(float(fit.rate) - 3e-5) < 1e-15 and abs(float(fit.log_a0) - math.log(2)) < 1e-12
    few = sim.fit_log_linear(t[:2], jnp.ones(2))
    assert not bool(few.valid) and math.isnan(float(few.rate))


# ---------------------------------------------------------------- gradients


@pytest.mark.slow
def test_gradient_matches_finite_difference():
    """d(final z deviation)/d(λ, EA/m) by reverse mode through diffrax (diffrax's
    RecursiveCheckpointAdjoint) against central differences of forward runs (steps
    1e-8 1/m for λ, 1e-4 N/kg for EA/m; rtol 1e-11 so that the differences are not
    integration noise), at the Note's unstable and stable λ.

    The differentiated runs use ``stop_on_slack=False`` (the event-free kernel is the
    cheaper one to compile; the event does not change a run that stays taut), which also
    checks that path's grid-based slack flag on a run that starts 2.5 km up, slack.
    The finite differences use the default kernel, with the event."""
    t_final = 1.2 * ORBIT
    taut = jnp.asarray([0.5, -2.0, 0.0, 0.0])

    def final_z(lam, ea_m, offset, stop=True):
        p = paper().replace(lam=lam, ea_m=ea_m)
        sol = run(p, tj.initial_from_offset(p, offset), t_final, rtol=1e-11,
                  stop_on_slack=stop)
        return sol.deviation[-1, 1], (sol.slack, sol.t_slack)

    # Jitted from outside too: simulate composes with jax.jit (and jax.grad).
    value_and_grad = jax.jit(jax.value_and_grad(
        lambda lam, ea, off: final_z(lam, ea, off, stop=False), argnums=(0, 1), has_aux=True))
    (_, (slack, t_slack)), _ = value_and_grad(1.5e-4, 20.0, jnp.asarray([2500.0, 0, 0, 0]))
    assert bool(slack) and float(t_slack) == 0.0
    for lam in (1.5e-4, 2e-5):
        (value, (slack, t_slack)), grads = value_and_grad(lam, 20.0, taut)
        assert not bool(slack) and math.isnan(float(t_slack))
        z = float(final_z(lam, 20.0, taut)[0])
        assert abs(float(value) - z) < 1e-9 * abs(z)  # with and without the event
        h = 1e-8
        fd_lam = (final_z(lam + h, 20.0, taut)[0] - final_z(lam - h, 20.0, taut)[0]) / (2 * h)
        fd_ea = (final_z(lam, 20.0 + 1e-4, taut)[0] - final_z(lam, 20.0 - 1e-4, taut)[0]) / 2e-4
        assert abs(float(grads[0]) - float(fd_lam)) < 1e-4 * abs(float(fd_lam))
        assert abs(float(grads[1]) - float(fd_ea)) < 1e-4 * abs(float(fd_ea))


# ------------------------------------------------------------- slack and limits


def test_unstable_case_runs_until_the_tether_goes_slack(unstable_long):
    p, sol = unstable_long
    assert bool(sol.slack) and bool(sol.successful)
    assert tj.result_message(int(sol.result)) == "event_occurred"
    t_slack = float(sol.t_slack)
    assert 40 * ORBIT < t_slack < 60 * ORBIT
    assert t_slack == float(sol.t_end)
    # The event sits on l = l0 to the root finder's accuracy.
    eq = tj.equilibrium(p)
    x, z = np.asarray(sol.deviation_end)[:2]
    assert abs(math.hypot(float(eq.X) + x, float(eq.Z) + z) / p.l0 - 1) < 1e-9
    ts = np.asarray(sol.ts)
    after = ts > t_slack
    assert after.any() and np.all(np.isnan(np.asarray(sol.states)[after]))
    assert np.all(np.isfinite(np.asarray(sol.states)[~after]))
    length = np.hypot(*np.asarray(sol.states)[~after, :2].T)
    assert np.all(length > p.l0)


def test_departure_from_linear_growth(unstable_long):
    p, sol = unstable_long
    dep = tj.linear_departure(sol, p)
    assert dep.linear_rate == pytest.approx(4.1495e-5, rel=1e-4)
    early = np.isfinite(dep.local_rate) & (np.asarray(sol.ts) < 30 * ORBIT)
    assert early.sum() > 500
    assert np.max(np.abs(dep.local_rate[early] / dep.linear_rate - 1)) < 1e-3
    # The linear picture holds far beyond the starting metre: it breaks at ~2.5e4 m
    # (about a quarter of the tether), before the tether goes slack.
    assert 1e4 < dep.amplitude_rate < 5e4
    assert dep.t_rate < float(sol.t_slack)
    assert dep.t_rate <= dep.t_ratio


def test_slack_at_start_is_flagged():
    p = paper()
    # 2.5 km up shortens the tether below l0 (l_s - l0 = 2.13 km).
    y0 = tj.initial_from_offset(p, jnp.asarray([2500.0, 0.0, 0.0, 0.0]))
    sol = run(p, y0, ORBIT)
    assert bool(sol.slack) and float(sol.t_slack) == 0.0 and float(sol.t_end) == 0.0
    assert np.all(np.isfinite(np.asarray(sol.states)[0]))
    assert np.all(np.isnan(np.asarray(sol.states)[1:]))


def test_bad_scalar_input_gives_nan_and_flags():
    p = paper()
    y0 = tj.initial_from_mode(p)
    for bad_y0, t_final in ((y0.at[0].set(jnp.nan), ORBIT), (y0, -1.0)):
        sol = run(p, bad_y0, t_final)
        assert not bool(sol.valid) and not bool(sol.successful)
        assert np.all(np.isnan(np.asarray(sol.states)))
    with pytest.raises(ValueError, match="solver"):
        sim.simulate(p, y0, ORBIT, solver="euler")
    with pytest.raises(ValueError, match="shape"):
        sim.simulate(p, y0[:3], ORBIT)
    with pytest.raises(ValueError, match="non-decreasing"):
        sim.simulate(p, y0, ORBIT, ts=jnp.linspace(0.0, 2 * ORBIT, NP))
    with pytest.raises(ValueError, match="method"):
        tj.measure_growth_rate(sol, p, method="fourier")


# ------------------------------------------------------------- pictures and CLI


def test_amplitude_plot_shows_its_data():
    from tetherjax._simulate.plots import plot_amplitude, plot_locus

    ts = np.linspace(0, 5e4, 101)
    pred = np.exp(4e-5 * ts)
    fig = plot_amplitude(ts, pred * 1.01, pred, np.full(101, 4e-5), 4e-5, omega=1.18e-3,
                         t_departure=3e4, t_slack=4.5e4)
    top, bottom = fig.axes[:2]
    # A change by less than a factor 10 (here e^2) is drawn on a linear scale, so that a
    # slow change (a stable case decays by a few per cent) shows; more, on a log scale.
    assert top.get_yscale() == "linear"
    assert top.get_ylim()[0] <= 1.01 and top.get_ylim()[1] >= float(pred[-1]) * 1.01
    steep = np.exp(1e-4 * ts)
    fig_log = plot_amplitude(ts, steep, steep, np.full(101, 1e-4), 1e-4, omega=1.18e-3)
    assert fig_log.axes[0].get_yscale() == "log"
    labels = [line.get_label() for line in top.get_lines()]
    assert any(lbl.startswith("linear") for lbl in labels)
    lin = next(line for line in top.get_lines() if line.get_label().startswith("linear"))
    assert np.allclose(lin.get_ydata(), pred)
    assert np.allclose(lin.get_xdata(), ts * 1.18e-3 / (2 * np.pi))
    assert "orbits" in bottom.get_xlabel()
    dev = np.stack([np.sin(ts / 400), 8 * np.cos(ts / 400), 0 * ts, 0 * ts], 1)
    fig = plot_locus(ts, dev, dev, omega=1.18e-3, t_window=2e4)
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert len(panels) == 4
    assert all("along-track" in ax.get_xlabel() for ax in panels)
    assert all(ax.get_aspect() == 1.0 for ax in panels)  # to the same scale


def test_cli_simulate_writes_files_and_reports(unstable_long, tmp_path, capsys):
    import xarray as xr

    assert main(["simulate", "--orbits", "60", "--points", str(NP), "-o", str(tmp_path),
                 "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "TETHER SLACK" in out and "steps" in out and "rejected" in out
    assert "linear picture breaks" in out and "integration check" in out
    for name in ("locus.png", "amplitude.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 30_000
    with xr.open_dataset(tmp_path / "trajectory.nc") as ds:
        assert ds.sizes["time"] == NP
        assert ds["X"].attrs["units"] == "m"
        assert ds.attrs["slack"] == 1
        _, sol = unstable_long
        assert ds.attrs["t_slack"] == pytest.approx(float(sol.t_slack), rel=1e-9)
        assert np.allclose(ds["x"].values, np.asarray(sol.deviation)[:, 0], equal_nan=True)
        assert ds.attrs["measured_growth_rate"] == pytest.approx(4.1495e-5, rel=1e-4)


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--ea-m", "0.1"], "ea_m"),
        (["--orbits", "-2"], "--orbits"),
        (["--amplitude", "0"], "--amplitude"),
        (["--rtol", "0.5"], "--rtol"),
    ],
)
def test_cli_simulate_rejects_bad_input(args, fragment, tmp_path, capsys):
    assert main(["simulate", "-o", str(tmp_path), "--quiet", *args]) == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err
