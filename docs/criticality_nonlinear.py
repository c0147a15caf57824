"""Nonlinear check of the Hopf criticality (issue 13): long runs of the full Eqs. (1)-(8)
just past and just below the exact boundary λ*, against the leading-order limit cycle
of ``tj.criticality``.  Writes OUT/criticality-nonlinear.png and prints the table the
criticality page shows (the documentation build runs it with ``--docs``).

    python docs/criticality_nonlinear.py -o results            # the full set
    python docs/criticality_nonlinear.py --docs -o results     # the build's shorter set

Runs near λ* grow slowly: the mode's rate is μ = μ' λ* δ with δ = (λ − λ*)/λ*, so each
run lasts a few 1/μ (sized from the transversality μ' of tj.criticality), up to ~1e4
orbits at δ = 1e-3.

* Supercritical case (EA/m = 2 N/kg, ρ_s C_D S/m = 4e-9 1/m, l1 < 0): for each δ two
  runs start on the linear mode at 0.6x and 1.6x the predicted cycle; both must settle
  on the same saturated swing, measured as half the peak-to-peak of x and z over the
  last 10 periods.
* Subcritical case (the Note's EA/m = 20 N/kg, 2e-9 1/m, l1 > 0): past λ* (δ = +1e-2) a
  1-m swing grows with no small cycle until the tether goes slack; below λ*
  (δ = −5e-4) a swing started at 0.75x the predicted unstable cycle decays, one at
  1.33x grows.
"""

from __future__ import annotations

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import tetherjax as tj

RTOL = 1e-9


def half_ptp(sol, last_t):
    """Half peak-to-peak of x and z (m) over output times >= last_t, per batch element."""
    t = np.asarray(sol.ts)
    d = np.asarray(sol.deviation)
    sel = t[..., :] >= last_t[..., None]
    out = []
    for k in range(d.shape[0]):
        dd = d[k][sel[k]]
        out.append(0.5 * (np.nanmax(dd[:, :2], axis=0) - np.nanmin(dd[:, :2], axis=0)))
    return np.array(out)


def run(p, starts, t_final, period, n_coarse=1500, n_fine=2000):
    t_fine0 = t_final - 10 * period
    ts = np.concatenate([np.linspace(0.0, t_fine0, n_coarse, endpoint=False),
                         np.linspace(t_fine0, t_final, n_fine)])
    y0 = jnp.stack([tj.initial_from_mode(p, amplitude=a) for a in starts])
    sol = tj.simulate(p, y0, t_final, ts=jnp.asarray(ts), rtol=RTOL, max_steps=40_000_000)
    jax.block_until_ready(sol.deviation)
    return sol, t_fine0


def supercritical(deltas):
    base = tj.Params.paper(ea_m=2.0, rho_cds_m=4e-9)
    c = tj.criticality(base, "lam", 1e-8, 1e-3)
    lam_star = float(c.value)
    k = np.asarray(c.amplitude_coefficient)[:2]
    print(f"supercritical case EA/m = 2 N/kg, rho_s C_D S/m = 4e-9 1/m: lambda* = {lam_star:.6e} 1/m, "
          f"l1 = {float(c.l1):.4e} 1/m^2, mu' = {float(c.transversality):.4e} (1/s)/(1/m), "
          f"period {float(c.period):.1f} s")
    rows = []
    for d in deltas:
        lam = lam_star * (1 + d)
        p = tj.Params.paper(ea_m=2.0, rho_cds_m=4e-9, lam=lam)
        pred = k * np.sqrt(d * lam_star)
        mu = float(c.transversality) * lam_star * d
        t_final = 2.2 / mu
        t0 = time.time()
        # A start at 1.6x would begin with a slack tether at the largest delta.
        upper = 1.6 if d < 0.05 else 1.1
        sol, tf0 = run(p, [0.6 * pred.max(), upper * pred.max()], t_final, float(c.period))
        meas = half_ptp(sol, np.full(2, tf0))
        mode_amp = np.asarray(tj.mode_amplitude(p, sol.deviation))
        rows.append(dict(delta=d, pred=pred, meas=meas, ts=np.asarray(sol.ts[0]), amp=mode_amp,
                         slack=np.asarray(sol.slack), steps=np.asarray(sol.num_steps)))
        print(f"  delta = {d:7.1e}: run {t_final:.3e} s ({t_final / 5325:.0f} orbits), "
              f"{int(sol.num_steps.max())} steps, {time.time() - t0:.0f} s wall; "
              f"x: predicted {pred[0]:9.1f} m, measured {meas[0, 0]:9.1f} / {meas[1, 0]:9.1f} m "
              f"({meas[:, 0].mean() / pred[0] - 1:+.2%}); z: predicted {pred[1]:9.1f} m, "
              f"measured {meas[0, 1]:9.1f} / {meas[1, 1]:9.1f} m ({meas[:, 1].mean() / pred[1] - 1:+.2%})"
              f"{'  SLACK' if sol.slack.any() else ''}")
        sys.stdout.flush()
    return c, rows


def subcritical(delta_past=1e-2, delta_below=-5e-4, below_span=2.0):
    base = tj.Params.paper()
    c = tj.criticality(base, "lam", 1e-6, 1e-3)
    lam_star = float(c.value)
    k = np.asarray(c.amplitude_coefficient)[:2]
    mu1 = float(c.transversality)
    print(f"subcritical case (the Note's EA/m = 20 N/kg, 2e-9 1/m): lambda* = {lam_star:.6e} 1/m, "
          f"l1 = {float(c.l1):.4e} 1/m^2, mu' = {mu1:.4e}")
    out = {}
    # Past the boundary: from a 1-m swing.
    p = tj.Params.paper(lam=lam_star * (1 + delta_past))
    mu = mu1 * lam_star * delta_past
    t_final = 12.0 / mu
    t0 = time.time()
    sol = tj.simulate(p, tj.initial_from_mode(p, amplitude=1.0), t_final, num_points=4001,
                      rtol=RTOL, max_steps=40_000_000)
    amp = np.asarray(tj.mode_amplitude(p, sol.deviation))
    out["past"] = dict(delta=delta_past, ts=np.asarray(sol.ts), amp=amp, slack=bool(sol.slack),
                       t_slack=float(sol.t_slack))
    fin = np.isfinite(amp)
    print(f"  past lambda*, delta = {delta_past:+.0e}: mu = {mu:.3e} 1/s; from 1 m the swing reaches "
          f"{np.nanmax(amp):.3e} m; slack: {bool(sol.slack)} at t = {float(sol.t_slack):.4e} s "
          f"({time.time() - t0:.0f} s wall)")
    # Local growth rate against amplitude: subcritical => rises above mu.
    log_a = np.log(amp[fin]); tt = np.asarray(sol.ts)[fin]
    seg = np.array_split(np.arange(len(tt)), 12)
    rates = [(np.polyfit(tt[s], log_a[s], 1)[0], np.exp(log_a[s].mean())) for s in seg if len(s) > 10]
    print("    local growth rate / mu at mode amplitude: " + ", ".join(
        f"{r / mu:.2f} @ {a:.2e} m" for r, a in rates))
    out["past"]["rates"] = rates
    # Below the boundary: inside and outside the predicted unstable cycle.
    p = tj.Params.paper(lam=lam_star * (1 + delta_below))
    pred = k * np.sqrt(-delta_below * lam_star)
    mu = mu1 * lam_star * delta_below
    t_final = below_span / abs(mu)
    t0 = time.time()
    starts = [0.75 * pred.max(), 1.33 * pred.max()]
    # One run per start, each stopped where its tether goes slack (past that the model
    # of Eq. (3) would push): batched, the run that grows would go on, slack, to t_final.
    amp, slack, t_slack = [], [], []
    for start in starts:
        y0 = tj.initial_from_mode(p, amplitude=start)
        sol = tj.simulate(p, y0, t_final, num_points=4001, rtol=RTOL, max_steps=40_000_000)
        amp.append(np.asarray(tj.mode_amplitude(p, sol.deviation)))
        slack.append(bool(sol.slack))
        t_slack.append(float(sol.t_slack))
        ts = np.asarray(sol.ts)
    amp = np.array(amp)
    out["below"] = dict(delta=delta_below, ts=ts, amp=amp, pred=pred, starts=starts,
                        slack=np.array(slack))
    for j, s in enumerate(starts):
        a = amp[j][np.isfinite(amp[j])]
        print(f"  below lambda*, delta = {delta_below:+.0e}: predicted unstable cycle x {pred[0]:.1f} m, "
              f"z {pred[1]:.1f} m; start {s:.1f} m -> {a[-1]:.1f} m "
              + (f"when its tether went slack at t = {t_slack[j]:.3e} s" if slack[j]
                 else f"after {t_final:.3e} s (taut throughout)"))
    print(f"    ({time.time() - t0:.0f} s wall)")
    return c, out


def plot(c_sup, rows, c_sub, sub, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    d = np.array([r["delta"] for r in rows])
    dd = np.geomspace(d.min() / 1.5, d.max() * 1.5, 50)
    k = np.asarray(c_sup.amplitude_coefficient)[:2] * np.sqrt(float(c_sup.value))
    for j, (lab, col) in enumerate([("x", "C0"), ("z", "C1")]):
        ax1.plot(dd, k[j] * np.sqrt(dd), "-", color=col, label=f"{lab}: prediction $k\\sqrt{{\\lambda^*\\delta}}$")
        m = np.array([r["meas"][:, j] for r in rows])
        ax1.plot(d, m[:, 0], "o", color=col, mfc="none", label=f"{lab}: nonlinear, from 0.6x")
        ax1.plot(d, m[:, 1], "x", color=col, label=f"{lab}: nonlinear, from 1.6x (1.1x at 0.1)")
    ax1.set_xscale("log"); ax1.set_yscale("log")
    ax1.set_xlabel(r"$\delta = (\lambda - \lambda^*)/\lambda^*$")
    ax1.set_ylabel("saturated swing, half peak-to-peak (m)")
    ax1.set_title("supercritical: EA/m = 2 N/kg, 4e-9 1/m", fontsize=10)
    ax1.legend(fontsize=7)
    below = sub["below"]
    orbit = 2 * np.pi / 1.18e-3
    for j, (s, col) in enumerate(zip(below["starts"], ["C2", "C3"])):
        ax2.plot(below["ts"] / orbit, below["amp"][j], color=col,
                 label=f"$\\delta$ = {below['delta']:+.0e}, start {s / 1e3:.1f} km")
    ax2.axhline(below["pred"].max(), color="k", ls="--", lw=0.8, label="predicted unstable cycle (z)")
    past = sub["past"]
    ax2.plot(past["ts"] / orbit, past["amp"], color="C4",
             label=f"$\\delta$ = {past['delta']:+.0e}, start 1 m (slack: {past['slack']})")
    ax2.set_yscale("log")
    ax2.set_xlabel("orbits"); ax2.set_ylabel("mode amplitude (m)")
    ax2.set_title("subcritical: the Note's EA/m = 20 N/kg, 2e-9 1/m", fontsize=10)
    ax2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=80)


def main(argv=None):
    import argparse
    from pathlib import Path

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-o", "--output", default="results", help="folder for criticality-nonlinear.png")
    ap.add_argument("--docs", action="store_true",
                    help="the documentation build's shorter set: supercritical delta = 1e-2, 3e-2, "
                         "1e-1 and the subcritical runs below lambda* at delta = -1e-3 for 1/|mu| (the full "
                         "set adds delta = 1e-3, 3e-3 and runs below at -5e-4 for 2/|mu|; each run "
                         "lasts ~1/delta)")
    args = ap.parse_args(argv)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    if args.docs:
        c_sup, rows = supercritical([1e-2, 3e-2, 1e-1])
        c_sub, sub = subcritical(delta_below=-1e-3, below_span=1.0)
    else:
        c_sup, rows = supercritical([1e-3, 3e-3, 1e-2, 3e-2, 1e-1])
        c_sub, sub = subcritical()
    plot(c_sup, rows, c_sub, sub, out / "criticality-nonlinear.png")
    print(f"wrote {out / 'criticality-nonlinear.png'} ({time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
