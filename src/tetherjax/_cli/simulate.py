"""``tetherjax simulate``: integrate the nonlinear equations from a small swing, compare
the growth with the linear theory, and draw it."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import sys

from .main import CLIError, params_from_args

def _check_args(args: argparse.Namespace) -> None:
    def positive(name, value):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise CLIError(f"--{name} = {value!r} must be a finite number > 0")

    positive("orbits", args.orbits)
    positive("amplitude", args.amplitude)
    positive("rtol", args.rtol)
    positive("atol", args.atol)
    positive("fit-max-amplitude", args.fit_max_amplitude)
    if args.rtol is not None and args.rtol >= 1e-2:
        raise CLIError(f"--rtol = {args.rtol!r} is too loose; use a value below 1e-2")
    if args.points is not None and args.points < 3:
        raise CLIError(f"--points = {args.points!r} must be at least 3")
    if args.offset is not None and not all(math.isfinite(v) for v in args.offset):
        raise CLIError(f"--offset = {args.offset!r} must be finite")


def _write_dataset(path, p, sol, dep, linear_dev, summary) -> None:
    import numpy as np
    import xarray as xr

    from .._model.params import FIELDS, LONG_NAMES, UNITS

    ts = np.asarray(sol.ts)
    states = np.asarray(sol.states)
    dev = np.asarray(sol.deviation)
    time = ("time", ts, {"units": "s", "long_name": "time"})
    data = {}
    for i, (name, unit, long) in enumerate((
        ("X", "m", "local-vertical position (up)"),
        ("Z", "m", "along-track position"),
        ("X_dot", "m/s", "local-vertical velocity"),
        ("Z_dot", "m/s", "along-track velocity"),
    )):
        data[name] = ("time", states[:, i], {"units": unit, "long_name": long})
        low = name.lower()
        data[low] = ("time", dev[:, i], {"units": unit, "long_name": f"{long}, minus steady state"})
        data[low + "_linear"] = (
            "time", np.asarray(linear_dev)[:, i],
            {"units": unit, "long_name": f"{long}, minus steady state, linear theory"},
        )
    data["mode_amplitude"] = ("time", dep.amplitude, {
        "units": "m", "long_name": "semi-major axis of the chosen linear mode in the deviation"})
    data["mode_amplitude_smoothed"] = ("time", dep.smoothed, {
        "units": "m", "long_name": "mode amplitude, geometric mean over one period"})
    data["linear_prediction"] = ("time", dep.predicted, {
        "units": "m", "long_name": "linear prediction a0 exp(Re s t) of the mode amplitude"})
    data["local_growth_rate"] = ("time", dep.local_rate, {
        "units": "1/s", "long_name": "growth rate fitted over one period of the mode"})
    attrs = {f"param_{f}": float(getattr(p, f)) for f in FIELDS}
    attrs.update({f"param_{f}_units": UNITS[f] for f in FIELDS})
    attrs.update({f"param_{f}_long_name": LONG_NAMES[f] for f in FIELDS})
    attrs.update({k: v for k, v in summary.items()})
    attrs["model"] = "Onoda & Watanabe, Eqs. (1)-(8); tetherjax.simulate"
    ds = xr.Dataset(data, coords={"time": time}, attrs=attrs)
    from .._output.atomic import write_netcdf_atomically

    write_netcdf_atomically(ds, path)


def run(args: argparse.Namespace) -> int:
    _check_args(args)
    p = params_from_args(args)

    import jax.numpy as jnp
    import numpy as np

    from .._equilibrium.steady_state import equilibrium
    from .._simulate.nonlinear import (
        initial_from_mode,
        initial_from_offset,
        linear_departure,
        linear_response,
        measure_growth_rate,
        result_message,
        simulate,
        steady_state_vector,
        tolerance_check,
        jacobi_change,
    )
    from .._simulate.plots import plot_amplitude, plot_locus
    from .._spectrum.quartic import eigenmodes

    from .._output.atomic import check_writable_folder as _writable_folder

    _writable_folder(Path(args.output), "-o/--output")  # before the run, not after
    os.makedirs(args.output, exist_ok=True)
    # diffrax's bar redraws hundreds of frames: only on a terminal, never into a log.
    show = not args.quiet and sys.stderr.isatty()
    mode = args.mode if not args.mode.isdigit() else int(args.mode)
    eq = equilibrium(p)
    orbit = 2.0 * math.pi / p.omega
    t_final = args.orbits * orbit
    points = args.points or int(round(100 * args.orbits)) + 1
    if args.offset is not None:
        y0 = initial_from_offset(p, jnp.asarray(args.offset))
        start = f"steady state + offset {tuple(args.offset)} (m, m/s)"
    else:
        y0 = initial_from_mode(p, mode, args.amplitude)
        start = f"mode {args.mode!r}, semi-major axis {args.amplitude:g} m"
    kw = dict(num_points=points, solver=args.solver)
    sol = simulate(p, y0, t_final, rtol=args.rtol, atol=args.atol, progress=show, **kw)
    if not bool(sol.valid):
        raise CLIError("the initial state is not finite or no steady state exists")

    vals, _ = eigenmodes(p)
    vals = np.asarray(vals)
    dev = np.asarray(sol.deviation)
    dev0 = np.asarray(y0 - steady_state_vector(p))
    linear_dev = np.asarray(linear_response(p, jnp.asarray(dev0), sol.ts))
    dep = linear_departure(sol, p, mode=mode)
    a0 = float(dep.amplitude[0])
    fit_max = args.fit_max_amplitude or max(100.0, 3.0 * a0)
    fit = measure_growth_rate(sol, p, mode=mode, max_amplitude=fit_max)

    lines = [
        "tetherjax simulate: nonlinear Eqs. (1)-(8), "
        + ", ".join(f"{k} = {getattr(p, k):g}" for k in ("lam", "ea_m", "rho_cds_m")),
        f"  steady state: X_s = {float(eq.X):.6g} m, Z_s = {float(eq.Z) + 0.0:.6g} m, "
        f"l_s = {float(eq.l):.6g} m",
        "  linear modes (1/s): "
        + ", ".join(f"{v.real + 0.0:.4g} {v.imag:+.4g}i" for v in vals[::2]),
        f"  start: {start} (mode amplitude {a0:.4g} m)",
        f"  integrated to t = {float(sol.t_end):.6g} s ({float(sol.t_end) / orbit:.2f} orbits) "
        f"with {args.solver}, rtol = {args.rtol:g}: {int(sol.num_steps)} steps, "
        f"{int(sol.num_rejected_steps)} rejected; result: {result_message(int(sol.result))}",
    ]
    if not bool(sol.successful):
        lines.append("  WARNING: the solver did not reach the end time "
                     f"({result_message(int(sol.result))}); the results below are partial")
    if bool(sol.slack):
        x_end, z_end = (float(v) for v in np.asarray(sol.deviation_end)[:2])
        lines.append(
            f"  TETHER SLACK at t = {float(sol.t_slack):.6g} s "
            f"({float(sol.t_slack) / orbit:.2f} orbits): l <= l0, the tension of Eq. (3) "
            "would turn into compression, where the model leaves its assumptions; the run "
            f"stopped there, at x = {x_end:.4g} m, z = {z_end:.4g} m from the steady state"
        )
    rate_text = f"{float(fit.rate):.6g}" if bool(fit.valid) else "n/a (too few samples)"
    rel = math.nan
    if bool(fit.valid) and dep.linear_rate != 0:
        rel = (float(fit.rate) - dep.linear_rate) / abs(dep.linear_rate)
    lines.append(
        f"  growth rate: linear Re s = {dep.linear_rate + 0.0:.6g} 1/s; measured (mode projection, "
        f"amplitudes <= {fit_max:.4g} m, {int(fit.count)} samples) = {rate_text} 1/s "
        f"(relative difference {rel:.2g})"
    )
    empty = not (a0 > 0) or not np.any(dev0)
    if empty:
        lines.append("  the run starts at the steady state (zero offset, no mode amplitude): "
                     "nothing moves, so there is no growth to compare with the linear one")
    elif math.isfinite(dep.t_rate):
        lines.append(
            f"  linear picture breaks (local growth rate off by > 10 %) at mode amplitude ~"
            f"{dep.amplitude_rate:.4g} m (t = {dep.t_rate:.6g} s, {dep.t_rate / orbit:.2f} orbits)"
        )
    elif dep.linear_rate == 0:
        lines.append("  neutral mode (Re s = 0): no relative growth rate to compare")
    elif not bool(sol.successful):
        lines.append(
            f"  the local growth rate stays within 10 % of the linear one up to t = "
            f"{float(sol.t_end):.6g} s ({float(sol.t_end) / orbit:.2f} orbits), where the run "
            "stopped early: no verdict on the rest of the requested time"
        )
    else:
        lines.append("  the local growth rate stays within 10 % of the linear one over the run")
    if math.isfinite(dep.t_ratio):
        lines.append(
            f"  amplitude off the linear prediction by > 10 % from {dep.amplitude_ratio:.4g} m "
            f"(t = {dep.t_ratio:.6g} s, {dep.t_ratio / orbit:.2f} orbits)"
        )
    check = math.nan
    if not args.no_check:
        tight = simulate(p, y0, t_final, rtol=args.rtol / 100,
                         atol=None if args.atol is None else args.atol / 100,
                         progress=show, **kw)
        check = float(tolerance_check(sol, tight))
        lines.append(
            f"  integration check: rerun at 100x tighter tolerances differs by {check:.2g} "
            "of the largest position deviation"
        )
    if float(p.rho_cds_m) == 0.0:
        drift = np.asarray(jacobi_change(p, sol.deviation[None]))[0]
        lines.append(
            f"  conservative limit (no drag): Jacobi integral drifts by at most "
            f"{np.nanmax(np.abs(drift - drift[0])):.3g} J/kg (start {drift[0]:.3g} J/kg)"
        )

    title = (f"λ = {p.lam:g} 1/m, EA/m = {p.ea_m:g} N/kg, ρ_s C_D S/m = {p.rho_cds_m:g} 1/m; "
             f"{start}")
    nc = os.path.join(args.output, "trajectory.nc")
    locus = os.path.join(args.output, "locus.png")
    amp_png = os.path.join(args.output, "amplitude.png")
    summary = {
        "linear_growth_rate": dep.linear_rate,
        "measured_growth_rate": float(fit.rate),
        "fit_max_amplitude": fit_max,
        "num_steps": int(sol.num_steps),
        "num_rejected_steps": int(sol.num_rejected_steps),
        "result": result_message(int(sol.result)),
        "slack": int(bool(sol.slack)),
        "t_slack": float(sol.t_slack),
        "t_end": float(sol.t_end),
        "departure_amplitude": dep.amplitude_rate,
        "departure_time": dep.t_rate,
        "tolerance_check": check,
        "rtol": args.rtol,
        "solver": args.solver,
    }
    _write_dataset(nc, p, sol, dep, linear_dev, summary)
    # A second row of the locus shows the small-amplitude part (mode amplitude up to 1 %
    # of the tether) where a long run's last loops would hide it.
    small = np.flatnonzero(dep.amplitude > 0.01 * float(eq.l))
    t_window = float(sol.ts[small[0]]) if small.size and small[0] > 0 else math.nan
    plot_locus(np.asarray(sol.ts), dev, linear_dev, omega=float(p.omega),
               t_window=t_window, title=title, path=locus)
    plot_amplitude(
        np.asarray(sol.ts), dep.amplitude, dep.predicted, dep.local_rate, dep.linear_rate,
        omega=float(p.omega), distance=np.hypot(dev[:, 0], dev[:, 1]), smoothed=dep.smoothed,
        t_departure=dep.t_rate, t_slack=float(sol.t_slack), title=title, path=amp_png,
    )
    lines.append(f"  wrote {nc}, {locus}, {amp_png}")
    print("\n".join(lines))
    return 0
